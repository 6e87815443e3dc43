"""What a cached reference depends on besides the scene, mode and samples: Mitsuba's version and
variant, the codec's format, the frame, and a hash of this package's own source, so a change to
the Whitted integrator, the Phong BSDF or the scene conversion invalidates cached references.

Cheap and light: reads files and package metadata, never imports Mitsuba or Dr.Jit.
"""
from __future__ import annotations

import hashlib
from pathlib import Path

from . import _mi

FORMAT = 2                 # the .npz codec (codec.py); 1 had no key and no checksum
FRAME = "camera_relative"  # references render with the scene shifted by -eye (reference.py)
PACKAGE_DIR = Path(__file__).resolve().parent


def source_sha256(folder: str | Path = PACKAGE_DIR) -> str:
    """sha256 over every ``.py`` file under ``folder`` (sorted relative paths, then contents)."""
    folder = Path(folder)
    h = hashlib.sha256(b"rastray-reference-source-v1")
    for p in sorted(folder.rglob("*.py")):
        if "__pycache__" in p.parts:
            continue
        rel = p.relative_to(folder).as_posix().encode()
        h.update(len(rel).to_bytes(4, "little") + rel)
        data = p.read_bytes()
        h.update(len(data).to_bytes(8, "little") + data)
    return h.hexdigest()


def identity() -> dict:
    """JSON-able identity of the reference implementation (for cache keys and provenance)."""
    return {"renderer": "mitsuba_reference", "mitsuba": _mi.version(), "variant": _mi.variant(),
            "format": FORMAT, "frame": FRAME, "source_sha256": source_sha256()}
