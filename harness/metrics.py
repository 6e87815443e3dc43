"""Accuracy metrics: pure functions over arrays, reference first (scikit-image style).

``cell_metrics`` is what the run calls for every finished cell; it returns flat columns.
"""
from __future__ import annotations

import numpy as np


def _check_pair(ref: np.ndarray, test: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    if ref is None or test is None:
        raise ValueError(f"{name}: missing image")
    ref = np.asarray(ref)
    test = np.asarray(test)
    if ref.shape != test.shape:
        raise ValueError(f"{name}: shapes differ, reference {ref.shape} vs test {test.shape}")
    return ref, test


def rmse(image_true: np.ndarray, image_test: np.ndarray) -> float:
    """Root mean squared error on linear radiance (non-finite test pixels count as error 1e3)."""
    a, b = _check_pair(image_true, image_test, "rmse")
    b = np.where(np.isfinite(b), b, 1e3).astype(np.float64)
    return float(np.sqrt(np.mean((a.astype(np.float64) - b) ** 2)))


def psnr(image_true: np.ndarray, image_test: np.ndarray, *, peak: float = 1.0) -> float:
    """Peak signal-to-noise ratio in dB on linear radiance; inf for identical images."""
    e = rmse(image_true, image_test)
    return float("inf") if e == 0 else float(20.0 * np.log10(peak / e))


def prim_id_agreement(prim_true: np.ndarray, prim_test: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Share of pixels (inside ``mask``) whose primitive id equals the reference's."""
    a, b = _check_pair(prim_true, prim_test, "prim_id_agreement")
    eq = a == b
    if mask is not None:
        eq = eq[mask]
    return float(eq.mean()) if eq.size else float("nan")


def depth_rel_err(depth_true: np.ndarray, depth_test: np.ndarray) -> tuple[float, float]:
    """(median, max) relative depth error over pixels that both hit (finite depth)."""
    a, b = _check_pair(depth_true, depth_test, "depth_rel_err")
    both = np.isfinite(a) & np.isfinite(b) & (a > 0)
    if not both.any():
        return float("nan"), float("nan")
    r = np.abs(b[both].astype(np.float64) - a[both]) / a[both]
    return float(np.median(r)), float(r.max())


def cell_metrics(refs: dict, frame, scene=None) -> dict:
    """Metric columns of one cell. ``refs`` maps a reference name ('visibility', 'whitted',
    'whitted_hi', 'path') to an ``impls.mitsuba_reference.Reference``; ``frame`` is the cell's
    ``impls.base.Frame``. Keys absent from ``refs`` produce no columns."""
    out: dict = {}
    img_ref = refs.get("whitted")
    if img_ref is not None and frame.rgb is not None and img_ref.frame.rgb is not None:
        out["rmse"] = rmse(img_ref.frame.rgb, frame.rgb)
        out["psnr"] = psnr(img_ref.frame.rgb, frame.rgb)
    vis = refs.get("visibility")
    if vis is not None:
        if frame.prim_id is not None:
            out["prim_id_agreement"] = prim_id_agreement(vis.frame.prim_id, frame.prim_id)
        if frame.depth is not None:
            med, mx = depth_rel_err(vis.frame.depth, frame.depth)
            out["depth_rel_err"] = med
            out["depth_rel_err_max"] = mx
    return out
