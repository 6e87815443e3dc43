"""The Mitsuba reference as a provider: what the harness asks for by role (``reference``)
through ``rastray.impls.base.reference_provider`` (entry-point group ``rastray.references``).

The harness never names Mitsuba: it asks the provider for its ``identity()`` (cache key part),
``render``s missing references, and ``save``s / ``load``s them through the one codec.
"""
from __future__ import annotations

from pathlib import Path

from . import codec
from .identity import identity
from .reference import DEFAULT_MAX_DEPTH, MODES, Reference, render_reference


class MitsubaReferenceProvider:
    """Mitsuba 3 references (visibility, whitted, path), camera-relative, self-checked."""

    name = "mitsuba_reference"
    modes = MODES
    #: mirror bounces of the Whitted reference (Mitsuba path: + 2); a suite file may override it
    default_max_depth: int = DEFAULT_MAX_DEPTH

    def identity(self) -> dict:
        """Mitsuba version, variant, codec format, frame and ``source_sha256`` (imports no
        Mitsuba)."""
        return identity()

    def render(self, scene, mode: str, spp: int = 1, *, max_depth: int | None = None,
               seed: int = 0) -> Reference:
        return render_reference(scene, mode, spp,
                                max_depth=self.default_max_depth if max_depth is None else max_depth,
                                seed=seed)

    def save(self, ref: Reference, path, *, key: str) -> Path:
        return codec.save(ref, path, key=key)

    def load(self, path, *, key: str | None = None) -> Reference:
        return codec.load(path, key=key)

    def __repr__(self) -> str:
        return f"<reference provider {self.name}>"


PROVIDER = MitsubaReferenceProvider()
