"""Small helpers the scene dataclasses share: frozen float arrays and vectors, checked once.

Every number of a scene is finite and at most ``MAX_MAGNITUDE`` in absolute value. The bound is
what the renderers can carry: their float32 paths square lengths (r^2 of a light, |d|^2 of a
ray), and 1e15 squared (1e30) still fits float32 (max 3.4e38), while 1e308 overflows float64
itself in a cross product. A number beyond it is an input error naming the field, never an
overflow deep in a BVH build or a light's falloff.
"""
from __future__ import annotations

import numpy as np

from .errors import SceneError

MAX_MAGNITUDE = 1e15


def show(value, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters (an integer of 400 digits stays readable)."""
    text = repr(value)
    if isinstance(value, int) and not isinstance(value, bool) and len(text) > limit:
        return f"an integer of {len(text.lstrip('-'))} digits"
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _too_big(arr: np.ndarray) -> tuple | None:
    """Index of the first entry beyond MAX_MAGNITUDE, or None."""
    big = np.abs(arr) > MAX_MAGNITUDE
    return tuple(int(i) for i in np.argwhere(big)[0]) if big.any() else None


def vec3(value, *, source: str = "", field: str = "") -> tuple[float, float, float]:
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError, OverflowError) as exc:
        raise SceneError(f"expected 3 numbers, got {show(value)}", source=source, field=field) from exc
    if arr.shape != (3,):
        raise SceneError(f"expected 3 numbers, got {show(value)}", source=source, field=field)
    if not np.all(np.isfinite(arr)):
        raise SceneError(f"non-finite value {show(value)}", source=source, field=field)
    if _too_big(arr) is not None:
        raise SceneError(f"{show(value)} exceeds {MAX_MAGNITUDE:g} in magnitude", source=source,
                         field=field)
    return (float(arr[0]), float(arr[1]), float(arr[2]))


def frozen_array(value, dtype, shape_tail: tuple[int, ...], *, source: str, field: str,
                 finite: bool = True) -> np.ndarray:
    """A read-only C-contiguous copy of ``value`` shaped (N, *shape_tail)."""
    try:
        arr = np.array(value, dtype=dtype, copy=True, order="C")
    except (TypeError, ValueError, OverflowError) as exc:
        raise SceneError(f"cannot read as {np.dtype(dtype).name} array: {exc}", source=source,
                         field=field) from exc
    if arr.ndim != 1 + len(shape_tail) or tuple(arr.shape[1:]) != shape_tail:
        raise SceneError(f"expected shape (N, {', '.join(map(str, shape_tail))}), got {arr.shape}",
                         source=source, field=field)
    if finite and arr.dtype.kind == "f":
        if not np.all(np.isfinite(arr)):
            bad = np.argwhere(~np.isfinite(arr))[0]
            raise SceneError(f"non-finite value {arr[tuple(bad)]} at row {bad[0]}", source=source,
                             field=field)
        bad = _too_big(arr)
        if bad is not None:
            raise SceneError(f"value {arr[bad]:g} at row {bad[0]} exceeds {MAX_MAGNITUDE:g} in "
                             "magnitude", source=source, field=field)
    arr.setflags(write=False)
    return arr


def finite_positive(value, *, source: str = "", field: str = "", allow_zero=False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError) as exc:
        raise SceneError(f"expected a number, got {show(value)}", source=source, field=field) from exc
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise SceneError(f"expected a finite {'non-negative' if allow_zero else 'positive'} number,"
                         f" got {show(value)}", source=source, field=field)
    if v > MAX_MAGNITUDE:
        raise SceneError(f"{show(value)} exceeds {MAX_MAGNITUDE:g}", source=source, field=field)
    return v
