"""Small helpers the scene dataclasses share: frozen float arrays and vectors, checked once."""
from __future__ import annotations

import numpy as np

from .errors import SceneError


def vec3(value, *, source: str = "", field: str = "") -> tuple[float, float, float]:
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise SceneError(f"expected 3 numbers, got {value!r}", source=source, field=field) from exc
    if arr.shape != (3,):
        raise SceneError(f"expected 3 numbers, got {value!r}", source=source, field=field)
    if not np.all(np.isfinite(arr)):
        raise SceneError(f"non-finite value {value!r}", source=source, field=field)
    return (float(arr[0]), float(arr[1]), float(arr[2]))


def frozen_array(value, dtype, shape_tail: tuple[int, ...], *, source: str, field: str,
                 finite: bool = True) -> np.ndarray:
    """A read-only C-contiguous copy of ``value`` shaped (N, *shape_tail)."""
    try:
        arr = np.array(value, dtype=dtype, copy=True, order="C")
    except (TypeError, ValueError) as exc:
        raise SceneError(f"cannot read as {np.dtype(dtype).name} array: {exc}", source=source,
                         field=field) from exc
    if arr.ndim != 1 + len(shape_tail) or tuple(arr.shape[1:]) != shape_tail:
        raise SceneError(f"expected shape (N, {', '.join(map(str, shape_tail))}), got {arr.shape}",
                         source=source, field=field)
    if finite and arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise SceneError(f"non-finite value {arr[tuple(bad)]} at row {bad[0]}", source=source,
                         field=field)
    arr.setflags(write=False)
    return arr


def finite_positive(value, *, source: str = "", field: str = "", allow_zero=False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise SceneError(f"expected a number, got {value!r}", source=source, field=field) from exc
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise SceneError(f"expected a finite {'non-negative' if allow_zero else 'positive'} number,"
                         f" got {value!r}", source=source, field=field)
    return v
