"""Brute-force ray/triangle intersection in numpy, in a chosen float type: the exact float64
answers the stability sweeps compare against, and a float32 *emulation* of the two classic
kernels (numpy rounds every float32 operation, no fused multiply-add), so a sweep can be checked
without any renderer.

``intersect(positions, indices, origins, directions, method=..., dtype=...)`` tests every ray
against every triangle (chunked) and returns the closest hit beyond ``tmin`` plus the number of
triangles hit (``hits``, for double-hit counts). Methods:

* ``watertight``: Woop, Benthin and Wald (JCGT 2013): shear into ray space, edge functions U, V, W
  (recomputed in float64 when one is exactly zero, as the paper does); a ray never slips between
  two triangles that share an edge with identical vertices.
* ``moller_trumbore``: Moller and Trumbore (1997) with the classic determinant test
  ``|det| < det_eps`` (absolute, 1e-8): it drops small or grazing triangles.
"""
from __future__ import annotations

import numpy as np

METHODS = ("watertight", "moller_trumbore")


def _as(a, dtype):
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64).astype(dtype))


def _cross(a, b):
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def _dot(a, b):
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def _mt(v0, v1, v2, o, d, tmin, det_eps):
    e1 = (v1 - v0)[None]                       # (1, T, 3)
    e2 = (v2 - v0)[None]
    dd = d[:, None, :]                         # (R, 1, 3)
    p = _cross(dd, e2)
    det = _dot(e1, p)
    ok = np.abs(det) >= det.dtype.type(det_eps)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        inv = det.dtype.type(1) / det
        s = o[:, None, :] - v0[None]
        u = _dot(s, p) * inv
        q = _cross(s, e1)
        v = _dot(dd, q) * inv
        t = _dot(e2, q) * inv
        ok &= (u >= 0) & (u <= 1) & (v >= 0) & (u + v <= 1) & (t > tmin) & np.isfinite(t)
    return ok, t, u, v


def _wt(v0, v1, v2, o, d, tmin):
    ft = d.dtype.type
    kz = np.argmax(np.abs(d), axis=1)
    kx = (kz + 1) % 3
    ky = (kx + 1) % 3
    neg = d[np.arange(len(d)), kz] < 0
    kx, ky = np.where(neg, ky, kx), np.where(neg, kx, ky)
    r = np.arange(len(d))
    dz = d[r, kz]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        sx = (d[r, kx] / dz)[:, None]
        sy = (d[r, ky] / dz)[:, None]
        sz = (ft(1) / dz)[:, None]

        ox, oy, oz = o[r, kx][:, None], o[r, ky][:, None], o[r, kz][:, None]

        def rel(v):
            # the vertex relative to the origin in the ray's permuted axes, (R, T) each: the
            # same per-component differences as (v - o)[..., k], without an (R, T, 3) gather
            ax, ay, az = v[:, kx].T - ox, v[:, ky].T - oy, v[:, kz].T - oz
            return ax - sx * az, ay - sy * az, sz * az

        ax, ay, az = rel(v0)
        bx, by, bz = rel(v1)
        cx, cy, cz = rel(v2)
        U = cx * by - cy * bx
        V = ax * cy - ay * cx
        W = bx * ay - by * ax
        if d.dtype != np.float64:
            zero = (U == 0) | (V == 0) | (W == 0)
            if zero.any():
                f = np.float64
                U = np.where(zero, (cx.astype(f) * by - cy.astype(f) * bx).astype(U.dtype), U)
                V = np.where(zero, (ax.astype(f) * cy - ay.astype(f) * cx).astype(V.dtype), V)
                W = np.where(zero, (bx.astype(f) * ay - by.astype(f) * ax).astype(W.dtype), W)
        ok = ~(((U < 0) | (V < 0) | (W < 0)) & ((U > 0) | (V > 0) | (W > 0)))
        det = U + V + W
        ok &= det != 0
        T = U * az + V * bz + W * cz
        t = T / det
        u = V / det
        v = W / det
    ok &= (t > tmin) & np.isfinite(t)
    return ok, t, u, v


def intersect(positions, indices, origins, directions, *, method: str = "watertight",
              dtype=np.float64, tmin: float = 0.0, det_eps: float = 1e-8,
              chunk_pairs: int = 1_000_000) -> dict:
    """Closest hit of every ray against every triangle, computed in ``dtype``.

    Returns ``dict(t, prim, u, v, hits)``: t (R,) float64 (inf on a miss), prim (R,) int64
    (-1 on a miss), barycentrics u, v of vertices 1 and 2, hits (R,) the number of triangles the
    ray hits beyond ``tmin``.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    dtype = np.dtype(dtype)
    p = _as(positions, dtype)
    idx = np.asarray(indices, dtype=np.int64).reshape(-1, 3)
    v0, v1, v2 = p[idx[:, 0]], p[idx[:, 1]], p[idx[:, 2]]
    o = _as(np.broadcast_to(origins, np.shape(directions)), dtype).reshape(-1, 3)
    d = _as(directions, dtype).reshape(-1, 3)
    n = len(d)
    out = dict(t=np.full(n, np.inf), prim=np.full(n, -1, np.int64), u=np.zeros(n), v=np.zeros(n),
               hits=np.zeros(n, np.int64))
    step = max(1, chunk_pairs // max(1, len(idx)))
    tm = dtype.type(tmin)
    for s in range(0, n, step):
        sl = slice(s, min(n, s + step))
        if method == "watertight":
            ok, t, u, v = _wt(v0, v1, v2, o[sl], d[sl], tm)
        else:
            ok, t, u, v = _mt(v0, v1, v2, o[sl], d[sl], tm, det_eps)
        tt = np.where(ok, t.astype(np.float64), np.inf)
        k = np.argmin(tt, axis=1)
        r = np.arange(len(k))
        best = tt[r, k]
        hit = np.isfinite(best)
        out["t"][sl] = best
        out["prim"][sl] = np.where(hit, k, -1)
        out["u"][sl] = np.where(hit, u[r, k].astype(np.float64), 0)
        out["v"][sl] = np.where(hit, v[r, k].astype(np.float64), 0)
        out["hits"][sl] = ok.sum(axis=1)
    return out


def winding_number(positions, indices, point) -> float:
    """Generalised winding number of a closed triangle mesh about ``point`` (float64, Van
    Oosterom-Strackee solid angles): 1 inside, 0 outside, fractional on the surface."""
    p = np.asarray(positions, np.float64) - np.asarray(point, np.float64)
    idx = np.asarray(indices).reshape(-1, 3)
    a, b, c = p[idx[:, 0]], p[idx[:, 1]], p[idx[:, 2]]
    la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
    num = _dot(a, _cross(b, c))
    den = la * lb * lc + _dot(a, b) * lc + _dot(b, c) * la + _dot(c, a) * lb
    return float(np.sum(2 * np.arctan2(num, den)) / (4 * np.pi))


def distance_to_mesh(positions, indices, point) -> float:
    """Smallest distance (float64) from ``point`` to the triangles (vertex/edge/face regions)."""
    q = np.asarray(point, np.float64)
    p = np.asarray(positions, np.float64)
    idx = np.asarray(indices).reshape(-1, 3)
    a, b, c = p[idx[:, 0]], p[idx[:, 1]], p[idx[:, 2]]
    best = np.inf
    # face interior
    n = _cross(b - a, c - a)
    ln = np.linalg.norm(n, axis=1)
    good = ln > 0
    nn = n[good] / ln[good, None]
    dist = _dot(q - a[good], nn)
    proj = q - dist[:, None] * nn
    def inside(pt, a_, b_, c_, n_):
        return ((_dot(_cross(b_ - a_, pt - a_), n_) >= 0) & (_dot(_cross(c_ - b_, pt - b_), n_) >= 0)
                & (_dot(_cross(a_ - c_, pt - c_), n_) >= 0))
    ins = inside(proj, a[good], b[good], c[good], nn)
    if ins.any():
        best = min(best, float(np.abs(dist[ins]).min()))
    for e0, e1 in ((a, b), (b, c), (c, a)):
        e = e1 - e0
        le = np.maximum(_dot(e, e), 1e-300)
        t = np.clip(_dot(q - e0, e) / le, 0, 1)
        best = min(best, float(np.linalg.norm(e0 + t[:, None] * e - q, axis=1).min()))
    return best
