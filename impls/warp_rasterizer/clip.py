"""Clip stage: Sutherland-Hodgman in homogeneous clip space, before the divide by w.

Planes (inside when the distance is >= 0): 0 near ``z + w`` (OpenGL: z_ndc >= -1, i.e. view depth
>= near), 1..4 the guard band ``gx w -+ x``, ``gy w -+ y``. The guard band is wide (GUARD_PX
pixels beyond each image edge), so it clips only triangles whose projection would be huge; that
keeps every snapped coordinate below 2^24 (sub-pixel units), where the float64 edge functions of
raster.py are exact integers. A polygon has at most 3 + 5 = 8 vertices.

The new vertex on an edge is always interpolated from its inside end toward its outside end, so
the two triangles that share an edge produce bit-identical vertices (no cracks along clip edges).
"""
from __future__ import annotations

import warp as wp

GUARD_PX = 8192.0
vec9 = wp.types.vector(length=9, dtype=wp.float32)


@wp.func
def plane_dist(k: int, x: float, y: float, z: float, w: float, gx: float, gy: float) -> float:
    if k == 0:
        return z + w
    if k == 1:
        return gx * w - x
    if k == 2:
        return gx * w + x
    if k == 3:
        return gy * w - y
    return gy * w + y


@wp.func
def needs_clip(k: int, x: vec9, y: vec9, z: vec9, w: vec9, n: int, gx: float, gy: float) -> int:
    out = int(0)
    for j in range(n):
        if plane_dist(k, x[j], y[j], z[j], w[j], gx, gy) < 0.0:
            out = 1
    return out


@wp.func
def all_outside(k: int, x: vec9, y: vec9, z: vec9, w: vec9, gx: float, gy: float) -> int:
    """1 when all three triangle vertices are outside plane k (trivial reject)."""
    out = int(1)
    for j in range(3):
        if plane_dist(k, x[j], y[j], z[j], w[j], gx, gy) >= 0.0:
            out = 0
    return out


@wp.func
def clip_polygon(k: int, x: vec9, y: vec9, z: vec9, w: vec9, n: int, gx: float, gy: float):
    """Clip the convex polygon (n vertices) against plane k; returns (x, y, z, w, n)."""
    ox = vec9()
    oy = vec9()
    oz = vec9()
    ow = vec9()
    m = int(0)
    for j in range(n):
        jn = j + 1
        if jn == n:
            jn = 0
        dj = plane_dist(k, x[j], y[j], z[j], w[j], gx, gy)
        dn = plane_dist(k, x[jn], y[jn], z[jn], w[jn], gx, gy)
        if dj >= 0.0:
            ox[m] = x[j]
            oy[m] = y[j]
            oz[m] = z[j]
            ow[m] = w[j]
            m += 1
        if (dj >= 0.0) != (dn >= 0.0):
            a = j  # inside end
            b = jn
            da = dj
            db = dn
            if dj < 0.0:
                a = jn
                b = j
                da = dn
                db = dj
            t = da / (da - db)
            ox[m] = x[a] + t * (x[b] - x[a])
            oy[m] = y[a] + t * (y[b] - y[a])
            oz[m] = z[a] + t * (z[b] - z[a])
            ow[m] = w[a] + t * (w[b] - w[a])
            m += 1
    return ox, oy, oz, ow, m
