"""One codec for references: a single ``.npz`` that verifies itself on read.

Layout (format 2): arrays ``frame_rgb``, ``frame_depth``, ``frame_normal``, ``frame_prim_id``
(those present), ``uv``, ``variance`` (path), and ``header``: UTF-8 JSON bytes holding
``format``, ``key`` (the caller's cache key), ``mode``, ``spp``, ``meta`` and ``sha256``, a
checksum over every array (name, dtype, shape, bytes; sorted by name) and the rest of the header.

:func:`save` writes a temp file beside the target, fsyncs it and renames it over the target: a
reader sees the old file or the new one, never half of one, and a hard link to the old file is
left untouched (the rename makes a new inode). :func:`load` raises
``ReferenceCorrupt("PATH: reason")`` for a 0-byte, truncated or garbage file, an unknown
format, a checksum mismatch, arrays that break the Frame contract, or an entry stored under
another key. A missing file is ``FileNotFoundError``.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from rastray.impls.base import Frame, ReferenceCorrupt

from .identity import FORMAT
from .reference import Reference


def _checksum(arrays: dict[str, np.ndarray], head: dict) -> str:
    h = hashlib.sha256(b"rastray-reference-npz-v2")
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    h.update(json.dumps({k: v for k, v in head.items() if k != "sha256"}, sort_keys=True).encode())
    return h.hexdigest()


def _arrays(ref: Reference) -> dict[str, np.ndarray]:
    arrays = {f"frame_{k}": v for k, v in ref.frame.arrays().items()}
    if ref.uv is not None:
        arrays["uv"] = ref.uv
    if ref.variance is not None:
        arrays["variance"] = ref.variance
    return arrays


def save(ref: Reference, path, *, key: str) -> Path:
    """Write ``ref`` to ``path`` under ``key`` (atomic; see the module docstring)."""
    if not isinstance(key, str) or not key:
        raise ValueError(f"{path}: a reference is saved under a non-empty str key, got {key!r}")
    path = Path(path)
    arrays = _arrays(ref)
    head = {"format": FORMAT, "key": key, "mode": ref.mode, "spp": int(ref.spp), "meta": ref.meta}
    head["sha256"] = _checksum(arrays, head)
    arrays["header"] = np.frombuffer(json.dumps(head, sort_keys=True).encode(), dtype=np.uint8)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def load(path, *, key: str | None = None) -> Reference:
    """Read and verify a reference; ``key`` (when given) must equal the stored key."""
    path = Path(path)
    size = path.stat().st_size  # FileNotFoundError for a missing file: not corrupt, absent
    if size == 0:
        raise ReferenceCorrupt(f"{path}: empty file (0 bytes)")
    try:
        with np.load(path, allow_pickle=False) as z:
            files = set(z.files)
            if "header" not in files:
                raise ReferenceCorrupt(f"{path}: no header (not a rastray reference, or format 1)")
            arrays = {k: z[k] for k in files if k != "header"}
            raw = bytes(z["header"])
    except ReferenceCorrupt:
        raise
    except Exception as exc:  # BadZipFile, zlib/CRC errors, pickled or garbage data, EOF
        raise ReferenceCorrupt(f"{path}: unreadable ({size} bytes): {type(exc).__name__}: {exc}") from exc
    try:
        head = json.loads(raw.decode())
        if not isinstance(head, dict):
            raise ValueError("header is not an object")
    except (UnicodeDecodeError, ValueError) as exc:
        raise ReferenceCorrupt(f"{path}: header is not JSON: {exc}") from exc
    fmt = head.get("format")
    if fmt != FORMAT:
        raise ReferenceCorrupt(f"{path}: format {fmt!r}, this reader reads format {FORMAT}")
    if head.get("sha256") != _checksum(arrays, head):
        raise ReferenceCorrupt(f"{path}: checksum mismatch (the arrays or header changed after "
                               f"writing)")
    if key is not None and head.get("key") != key:
        raise ReferenceCorrupt(f"{path}: stored under key {head.get('key')!r}, expected {key!r} "
                               f"(an entry of another scene or setting)")
    frame = Frame(**{k[6:]: v for k, v in arrays.items() if k.startswith("frame_")})
    try:
        if frame.depth is None:
            raise ValueError("no depth")
        h, w = frame.depth.shape
        frame.check(w, h)
    except Exception as exc:
        raise ReferenceCorrupt(f"{path}: arrays break the Frame contract: {exc}") from exc
    return Reference(mode=head.get("mode"), spp=head.get("spp"), frame=frame,
                     uv=arrays.get("uv"), variance=arrays.get("variance"),
                     meta=head.get("meta") or {})
