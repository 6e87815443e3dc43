"""Exact answers the sweeps compare against, all float64 on the host: primary visibility of a
triangle scene (brute force through ``rastray.scenes.stability.exact``), direct-light visibility,
texture coordinates, and a numpy emulation of the ray-offset methods."""
from __future__ import annotations

import numpy as np

from rastray.scenes.stability import exact

RAY_EPSILON = 1e-4   # the fixed offset of the 'epsilon' method (the raytracers' usual default)


def cast(a, dtype):
    """``a`` rounded to ``dtype`` and back to float64 (the input a renderer in dtype sees)."""
    return np.asarray(a, np.float64).astype(dtype).astype(np.float64)


def offset_origin(p, n, method: str, dtype, eps: float = RAY_EPSILON):
    """Origin of a secondary ray leaving hit point ``p`` on the side of normal ``n`` (unit,
    pointing to the outgoing side), in ``dtype``: 'none' (p itself), 'epsilon' (p + eps n) or
    'scale_aware' (Wachter & Binder, Ray Tracing Gems ch. 6: a few hundred ulps of p along n,
    a fixed 1/65536 near the origin; float64 uses the same ulp count and a 2^-29 smaller fixed
    offset)."""
    dtype = np.dtype(dtype)
    p = np.asarray(p, dtype)
    n = np.asarray(n, np.float64)
    if method == "none":
        return p
    if method == "epsilon":
        return (p + (eps * n).astype(dtype)).astype(dtype)
    if method != "scale_aware":
        raise ValueError(f"unknown offset method {method!r}")
    ity = np.int32 if dtype == np.float32 else np.int64
    origin, float_scale = (1 / 32, 1 / 65536) if dtype == np.float32 else (1 / 32, 2.0 ** -45)
    of_i = (256.0 * n).astype(ity)
    pi = p.view(ity)
    pi = (pi + np.where(p < 0, -of_i, of_i)).astype(ity).view(dtype)
    return np.where(np.abs(p) < origin, (p + (float_scale * n).astype(dtype)).astype(dtype), pi)


def shape_index(scene, prim):
    """Shape index of each global prim id (-1 stays -1)."""
    offs = np.asarray(scene.prim_offsets)
    prim = np.asarray(prim)
    return np.where(prim >= 0, np.searchsorted(offs, prim, side="right") - 1, -1)


def exact_primary(scene, spp: int = 1) -> dict:
    """Float64 exact primary visibility of a triangle-only scene at the pixel centres:
    t (H, W), prim (H, W) global ids, u, v, the rays (o, d) and view depth."""
    o, d = scene.camera.rays(spp)
    H, W = d.shape[:2]
    d = d[:, :, 0, :].reshape(-1, 3)
    Ps, Is = [], []
    base = 0
    for s in scene.shapes:
        Ps.append(s.positions)
        Is.append(s.indices + base)
        base += len(s.positions)
    r = exact.intersect(np.vstack(Ps), np.vstack(Is), o, d)
    f = scene.camera.basis()[0]
    depth = r["t"] * (d @ f)
    return dict(t=r["t"].reshape(H, W), prim=r["prim"].reshape(H, W), u=r["u"].reshape(H, W),
                v=r["v"].reshape(H, W), origin=o, dirs=d.reshape(H, W, 3),
                depth=depth.reshape(H, W))


def boundary(shape_img):
    a = shape_img
    b = np.zeros(a.shape, bool)
    b[:-1] |= a[:-1] != a[1:]
    b[1:] |= a[1:] != a[:-1]
    b[:, :-1] |= a[:, :-1] != a[:, 1:]
    b[:, 1:] |= a[:, 1:] != a[:, :-1]
    return b


def nan_count(frame) -> int:
    n = 0
    for k in ("rgb", "depth", "normal"):
        a = getattr(frame, k, None)
        if a is None:
            continue
        a = np.asarray(a)
        n += int(np.isnan(a).sum())
        if k != "depth":
            n += int(np.isinf(a).sum())
    return n


def exact_shadow(scene):
    """Exact float64 direct-light visibility of the ground pixels of a ``shadow_scene``:
    (ground mask (H, W), visible (H, W) bool). The shadow ray is tested against the box only,
    so the ground cannot shadow itself (the answer an offset method should reproduce)."""
    ep = exact_primary(scene)
    ground = ep["prim"] >= 0
    ground &= shape_index(scene, ep["prim"]) == 0
    p = ep["origin"] + ep["t"][..., None] * ep["dirs"]
    wi = -np.asarray(scene.lights[0].direction)
    box = scene.shapes[1]
    pts = p[ground]
    r = exact.intersect(box.positions, box.indices, pts, np.broadcast_to(wi, pts.shape))
    vis = np.zeros(ground.shape, bool)
    vis[ground] = ~np.isfinite(r["t"])
    return ground, vis, ep


def exact_uv(scene):
    """Exact float64 uv (H, W, 2) of the floor at the pixel centres (NaN on a miss)."""
    ep = exact_primary(scene)
    m = scene.shapes[0]
    prim = ep["prim"]
    uv = np.full(prim.shape + (2,), np.nan)
    hit = prim >= 0
    tri = m.indices[prim[hit]]
    u, v = ep["u"][hit][:, None], ep["v"][hit][:, None]
    uv[hit] = (1 - u - v) * m.uvs[tri[:, 0]] + u * m.uvs[tri[:, 1]] + v * m.uvs[tri[:, 2]]
    return uv


