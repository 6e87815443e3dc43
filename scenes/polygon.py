"""Triangulating a polygon face of a mesh file: ear clipping in the polygon's own plane.

A fan from the first corner is right only for convex polygons; a concave one (an L, an arrow)
gets triangles outside its outline. Ear clipping (Meisters 1975; Eberly, "Triangulation by Ear
Clipping") is right for every simple polygon: project onto the plane of the Newell normal, then
repeatedly cut off a convex corner whose triangle holds no other corner. O(n^2) per polygon,
which is nothing for the faces of mesh files (usually 4 to 8 corners).
"""
from __future__ import annotations

import numpy as np


def newell_normal(points: np.ndarray) -> np.ndarray:
    """The (unnormalised) Newell normal of a polygon (n, 3): robust for non-planar outlines."""
    p, q = points, np.roll(points, -1, axis=0)
    return np.array([np.sum((p[:, 1] - q[:, 1]) * (p[:, 2] + q[:, 2])),
                     np.sum((p[:, 2] - q[:, 2]) * (p[:, 0] + q[:, 0])),
                     np.sum((p[:, 0] - q[:, 0]) * (p[:, 1] + q[:, 1]))])


def _cross2(o, a, b) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def triangulate(points) -> list[tuple[int, int, int]]:
    """Triangles (indices into ``points``, the polygon's winding kept) covering the polygon.

    ``points`` is (n, 3), n >= 3, in order around the outline. A degenerate polygon (no area)
    and one that is not simple (ear clipping finds no ear) fall back to a fan, so every corner
    is still used; the loader counts zero-area triangles as degenerate.
    """
    pts = np.asarray(points, dtype=np.float64)
    n = len(pts)
    fan = [(0, i, i + 1) for i in range(1, n - 1)]
    if n == 3:
        return fan
    normal = newell_normal(pts - pts.mean(axis=0))
    length = np.linalg.norm(normal)
    if length == 0 or not np.isfinite(length):
        return fan
    normal /= length
    # an orthonormal basis (u, v) of the plane with u x v = normal: the outline is CCW in 2D
    helper = np.eye(3)[int(np.argmin(np.abs(normal)))]
    u = np.cross(helper, normal)
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    xy = np.stack([(pts - pts[0]) @ u, (pts - pts[0]) @ v], axis=1)
    scale = float(np.ptp(xy, axis=0).max()) or 1.0
    eps = 1e-12 * scale * scale
    left = list(range(n))
    out: list[tuple[int, int, int]] = []
    while len(left) > 3:
        m = len(left)
        for k in range(m):
            i, j, l = left[k - 1], left[k], left[(k + 1) % m]
            a, b, c = xy[i], xy[j], xy[l]
            if _cross2(a, b, c) <= eps:
                continue  # reflex (or flat) corner: not an ear
            inside = False
            for o in left:
                if o in (i, j, l):
                    continue
                p = xy[o]
                if (_cross2(a, b, p) >= -eps and _cross2(b, c, p) >= -eps
                        and _cross2(c, a, p) >= -eps):
                    inside = True
                    break
            if not inside:
                out.append((i, j, l))
                del left[k]
                break
        else:
            return fan  # not a simple polygon (self-intersecting) or numerically flat
    out.append((left[0], left[1], left[2]))
    return out
