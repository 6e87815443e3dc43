"""The reference as the harness sees it: a provider asked for by role, never by name (issue 11.4).

The interface (``rastray.impls.base.reference_provider``)::

    p = reference_provider(role="reference")
    p.name, p.default_max_depth
    p.identity() -> dict                      # includes source_sha256 of the reference's source
    p.render(scene, mode, spp=1, *, max_depth=None, seed=0) -> Reference
                                              # .mode .spp .frame .uv .variance .meta
    p.save(ref, path, *, key)                 # one file carrying its key and a checksum
    p.load(path, *, key=None) -> Reference    # verified; ReferenceCorrupt("PATH: reason")

Everything in ``rastray.harness`` and ``rastray.reports`` goes through this module. While
``rastray.impls.base`` does not offer ``reference_provider`` yet, :class:`_Adapter` below wraps
the reference package's functions; it is the one place in the harness that names it, and it goes
when the provider lands (the import at the bottom picks the real one first).
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

REFERENCE_FORMAT = 2  # the adapter's file format: npz + header {mode, spp, meta, key, sha256}


class _ReferenceCorrupt(Exception):
    """A stored reference that cannot be used: unreadable, truncated, empty, another key or a
    checksum that does not match. The message is one line, ``"PATH: reason"``."""


def array_checksum(arrays: dict) -> str:
    """sha256 over the arrays' names, dtypes, shapes and bytes, in name order."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def key_json(key) -> str:
    return json.dumps(key, sort_keys=True, default=str)


def _key_difference(want: dict, got) -> str:
    if not isinstance(got, dict) or not isinstance(want, dict):
        return "another key"
    diff = [k for k in sorted(set(want) | set(got)) if key_json(want.get(k)) != key_json(got.get(k))]
    shown = []
    for k in diff[:3]:
        a, b = got.get(k), want.get(k)
        if isinstance(a, dict) or isinstance(b, dict):
            shown.append(k)
        else:
            shown.append(f"{k} {a!r}, expected {b!r}")
    return "holds another reference (" + "; ".join(shown) + ")"


class _Adapter:
    """The provider interface over today's ``rastray.impls.mitsuba_reference`` functions."""

    name = "mitsuba_reference"

    def __init__(self):
        self._identity = None

    @property
    def default_max_depth(self) -> int:
        """The reference's own default (its signature: no second copy of the number here)."""
        import inspect

        return int(inspect.signature(self._package().render_reference).parameters["max_depth"].default)

    def _package(self):
        import rastray.impls.mitsuba_reference as pkg

        return pkg

    def identity(self) -> dict:
        """Mitsuba version, variant, format and the sha256 of the package's source files: a change
        to the integrator, a BSDF or the scene conversion changes every cache key."""
        if self._identity is None:
            pkg = self._package()
            h = hashlib.sha256()
            root = Path(pkg.__file__).parent
            for f in sorted(root.rglob("*.py")):
                h.update(f.relative_to(root).as_posix().encode() + b"\0")
                h.update(f.read_bytes())
            self._identity = {"name": self.name, **pkg.reference_identity(),
                              "codec": REFERENCE_FORMAT, "source_sha256": h.hexdigest()}
        return dict(self._identity)

    def render(self, scene, mode: str, spp: int = 1, *, max_depth: int | None = None, seed: int = 0):
        md = self.default_max_depth if max_depth is None else int(max_depth)
        return self._package().render_reference(scene, mode, spp, max_depth=md, seed=seed)

    def save(self, ref, path, *, key) -> Path:
        """One .npz, atomically (``.NAME.PID.tmp`` + rename), with the key and a checksum."""
        path = Path(path)
        arrays = {f"frame_{k}": v for k, v in ref.frame.arrays().items()}
        if ref.uv is not None:
            arrays["uv"] = ref.uv
        if ref.variance is not None:
            arrays["variance"] = ref.variance
        head = {"mode": ref.mode, "spp": int(ref.spp), "meta": ref.meta, "key": key,
                "format": REFERENCE_FORMAT, "sha256": array_checksum(arrays)}
        arrays["header"] = np.frombuffer(json.dumps(head, sort_keys=True, default=str).encode(),
                                         dtype=np.uint8)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        try:
            with open(tmp, "wb") as fh:
                np.savez_compressed(fh, **arrays)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
        return path

    def load(self, path, *, key=None):
        """Read and verify; ``FileNotFoundError`` when absent, ``ReferenceCorrupt`` otherwise."""
        from rastray.impls.base import Frame

        path = Path(path)
        size = path.stat().st_size  # FileNotFoundError: absent is not corrupt
        if size == 0:
            raise ReferenceCorrupt(f"{path}: empty file (0 bytes)")
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except Exception as exc:  # zipfile, zlib, ValueError, EOFError, OSError ...
            raise ReferenceCorrupt(f"{path}: unreadable ({type(exc).__name__}: {exc})") from None
        try:
            head = json.loads(bytes(arrays.pop("header")).decode())
        except (KeyError, ValueError, UnicodeDecodeError):
            raise ReferenceCorrupt(f"{path}: no reference header") from None
        if not isinstance(head, dict) or "sha256" not in head:
            raise ReferenceCorrupt(f"{path}: no checksum (written before references were verified)")
        if array_checksum(arrays) != head["sha256"]:
            raise ReferenceCorrupt(f"{path}: checksum mismatch (the arrays changed after writing)")
        if key is not None and key_json(head.get("key")) != key_json(key):
            raise ReferenceCorrupt(f"{path}: {_key_difference(key, head.get('key'))}")
        frame = Frame(**{k[6:]: v for k, v in arrays.items() if k.startswith("frame_")})
        from rastray.impls.mitsuba_reference import Reference

        meta = dict(head.get("meta") or {})
        meta.setdefault("key", head.get("key"))
        return Reference(mode=head["mode"], spp=int(head["spp"]), frame=frame,
                         uv=arrays.get("uv"), variance=arrays.get("variance"), meta=meta)


try:  # the registered provider, once rastray.impls.base offers it
    from rastray.impls.base import ReferenceCorrupt, reference_provider  # type: ignore[attr-defined]
except ImportError:
    ReferenceCorrupt = _ReferenceCorrupt
    _PROVIDER = None

    def reference_provider(role: str = "reference"):
        """The provider of ``role`` (only 'reference' exists)."""
        global _PROVIDER
        if role != "reference":
            raise KeyError(f"no reference provider for role {role!r}; known: ['reference']")
        if _PROVIDER is None:
            _PROVIDER = _Adapter()
        return _PROVIDER


def reference_meta(meta: dict | None) -> dict:
    """The trust fields a row copies from a reference's meta (NaN/True/'' where it has none)."""
    m = meta or {}
    agree = m.get("abs_agreement")
    try:
        agree = float(agree) if agree is not None else float("nan")
    except (TypeError, ValueError):
        agree = float("nan")
    trusted = m.get("trusted")
    return {"ref_abs_agreement": agree, "ref_trusted": True if trusted is None else bool(trusted),
            "ref_untrusted_reason": str(m.get("untrusted_reason") or "")}
