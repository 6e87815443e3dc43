"""Lazy access to Mitsuba / Dr.Jit: the variant comes from ``RASTRAY_MITSUBA_VARIANT`` (set by
``rastray.harness.env.prepare()`` before drjit is imported); unset, ``scalar_rgb`` (never aborts).

Importing this module imports nothing heavy; :func:`load` does, once.
"""
from __future__ import annotations

import os

DEFAULT_VARIANT = "scalar_rgb"
_STATE: dict = {}


def variant() -> str:
    return os.environ.get("RASTRAY_MITSUBA_VARIANT") or DEFAULT_VARIANT


def load():
    """(mi, dr) with our variant set and the Python Phong BSDF registered."""
    want = variant()
    if _STATE.get("variant") == want:
        mi = _STATE["mi"]
        if mi.variant() != want:  # someone else switched the process-wide variant
            mi.set_variant(want)
        return mi, _STATE["dr"]
    import drjit as dr
    import mitsuba as mi

    mi.set_variant(want)
    from .phong import register
    register(mi, dr)
    _STATE.update(mi=mi, dr=dr, variant=want)
    return mi, dr


def is_vectorized() -> bool:
    """True for the JIT (llvm/cuda) variants, whose arrays hold many rays at once."""
    v = variant()
    return not v.startswith("scalar")


def version() -> str:
    try:
        from importlib.metadata import version as v
        return v("mitsuba")
    except Exception:
        return "missing"
