"""Scalar/vector types of one precision, shared by every factory of both Warp renderers.

Kernels and functions are built by factories keyed by these (``F32`` or ``F64``), so one source
serves both precisions. Constants inside kernels are written ``real(...)`` because Warp does not
mix float32 literals with float64 values.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp


@dataclass(frozen=True)
class Types:
    name: str          # "float32" | "float64"
    sfx: str           # "f" | "d" (suffix of generated function names)
    real: type
    vec2: type
    vec3: type
    np: type
    eps: float         # machine epsilon (2^-23 / 2^-52)
    big: float         # "infinite" tmax: kernels write it as the literal real(1.0e30), see below


F32 = Types("float32", "f", wp.float32, wp.vec2f, wp.vec3f, np.float32, 2.0 ** -23, 1e30)
F64 = Types("float64", "d", wp.float64, wp.vec2d, wp.vec3d, np.float64, 2.0 ** -52, 1e30)

# Warp pitfall (1.19, found here): ``x = real(CLOSURE_CONSTANT)`` binds x to the function's one
# shared variable for that captured constant; when x is then reassigned inside a dynamic loop,
# every later use of the constant in that function sees the new value (a float64 mirror bounce
# traced with tmax = the previous hit's t). Kernels therefore write loop-carried initial values
# and "infinite" distances as literals (``real(1.0e30)``), never as captured constants.


def types_for(precision: str) -> Types:
    if precision == "float32":
        return F32
    if precision == "float64":
        return F64
    raise ValueError(f"precision must be 'float32' or 'float64', got {precision!r}")


def named(fn, name: str):
    """Give a factory-made function, struct or kernel a unique name (Warp keys them by
    qualified name)."""
    fn.__name__ = name
    fn.__qualname__ = name
    return fn
