"""The one error type of scene input: it always names the file and the field."""
from __future__ import annotations


class SceneError(ValueError):
    """Bad scene input. ``source`` is the file (or generator) and ``field`` the key at fault."""

    def __init__(self, message: str, *, source: str = "", field: str = ""):
        self.source = source
        self.field = field
        where = " ".join(p for p in (source and f"{source}:", field and f"[{field}]") if p)
        super().__init__(f"{where} {message}".strip())
