"""Clip stage: Sutherland-Hodgman in homogeneous clip space, before the divide by w.

Planes (inside when the distance is >= 0): 0 near ``z + w`` (OpenGL: z_ndc >= -1, i.e. view depth
>= near), 1..4 the guard band ``gx w -+ x``, ``gy w -+ y``. The guard band is wide (GUARD_PX
pixels beyond each image edge), so it clips only triangles whose projection would be huge; that
keeps every snapped coordinate below 2^24 (sub-pixel units), where the float64 edge functions of
raster.py are exact integers. A polygon has at most 3 + 5 = 8 vertices.

The new vertex on an edge is always interpolated from its inside end toward its outside end, so
the two triangles that share an edge produce bit-identical vertices (no cracks along clip edges).
"""
from functools import lru_cache

import warp as wp

GUARD_PX = 8192.0
vec9 = wp.types.vector(length=9, dtype=wp.float32)
vec9d = wp.types.vector(length=9, dtype=wp.float64)


@lru_cache(maxsize=None)
def clip_funcs(F=wp.float32):
    """The clip stage in scalar type F (float32, or float64 for depth_format='float64'):
    (plane_dist, needs_clip, all_outside, clip_polygon, the 9-vector type)."""
    V9 = vec9d if F is wp.float64 else vec9

    @wp.func
    def plane_dist(k: int, x: F, y: F, z: F, w: F, gx: F, gy: F) -> F:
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
    def needs_clip(k: int, x: V9, y: V9, z: V9, w: V9, n: int, gx: F, gy: F) -> int:
        out = int(0)
        for j in range(n):
            if plane_dist(k, x[j], y[j], z[j], w[j], gx, gy) < F(0.0):
                out = 1
        return out

    @wp.func
    def all_outside(k: int, x: V9, y: V9, z: V9, w: V9, gx: F, gy: F) -> int:
        """1 when all three triangle vertices are outside plane k (trivial reject)."""
        out = int(1)
        for j in range(3):
            if plane_dist(k, x[j], y[j], z[j], w[j], gx, gy) >= F(0.0):
                out = 0
        return out

    @wp.func
    def clip_polygon(k: int, x: V9, y: V9, z: V9, w: V9, n: int, gx: F, gy: F):
        """Clip the convex polygon (n vertices) against plane k; returns (x, y, z, w, n)."""
        ox = V9()
        oy = V9()
        oz = V9()
        ow = V9()
        m = int(0)
        for j in range(n):
            jn = j + 1
            if jn == n:
                jn = 0
            dj = plane_dist(k, x[j], y[j], z[j], w[j], gx, gy)
            dn = plane_dist(k, x[jn], y[jn], z[jn], w[jn], gx, gy)
            if dj >= F(0.0):
                ox[m] = x[j]
                oy[m] = y[j]
                oz[m] = z[j]
                ow[m] = w[j]
                m += 1
            if (dj >= F(0.0)) != (dn >= F(0.0)):
                a = j  # inside end
                b = jn
                da = dj
                db = dn
                if dj < F(0.0):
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

    return plane_dist, needs_clip, all_outside, clip_polygon, V9


plane_dist, needs_clip, all_outside, clip_polygon, _ = clip_funcs(wp.float32)
