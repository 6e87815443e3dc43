"""Building blocks the generators share: quads, boxes, geodesic spheres, camera framing."""
from __future__ import annotations

import math

import numpy as np

from ..camera import Camera
from ..material import Diffuse
from ..mesh import Mesh


def quad(origin, edge_u, edge_v, *, material=None, uvs: bool = False, name: str = "") -> Mesh:
    """The parallelogram origin + s edge_u + t edge_v, s, t in [0, 1]: two triangles.
    With ``uvs`` the corners get uv (s, t), so a Checker of scale k shows k x k squares."""
    o, u, v = (np.asarray(a, dtype=np.float64) for a in (origin, edge_u, edge_v))
    pos = np.stack([o, o + u, o + u + v, o + v])
    idx = np.array([[0, 1, 2], [0, 2, 3]])
    uv = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]) if uvs else None
    return Mesh(positions=pos, indices=idx, uvs=uv, material=material or Diffuse(), name=name)


def floor(y: float = 0.0, half: float = 4.0, *, center=(0.0, 0.0), material=None, uvs=False,
          name: str = "floor") -> Mesh:
    """A horizontal square of side 2 * half at height y (normal +y)."""
    cx, cz = center
    return quad((cx - half, y, cz + half), (2 * half, 0, 0), (0, 0, -2 * half),
                material=material, uvs=uvs, name=name)


def box(lo, hi, *, material=None, name: str = "box") -> Mesh:
    """An axis-aligned box as 12 outward-facing triangles (8 shared corners, flat shading)."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    c = np.array([[x, y, z] for z in (lo[2], hi[2]) for y in (lo[1], hi[1]) for x in (lo[0], hi[0])])
    # corner k = x + 2 y + 4 z (bits)
    faces = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    idx = []
    for a, b, cc, d in faces:
        idx += [(a, b, cc), (a, cc, d)]
    return Mesh(positions=c, indices=np.array(idx), material=material or Diffuse(), name=name)


def rotate_y(mesh: Mesh, degrees: float, pivot=(0.0, 0.0, 0.0)) -> Mesh:
    a = math.radians(degrees)
    r = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    p = np.asarray(pivot, dtype=np.float64)
    pos = (mesh.positions - p) @ r.T + p
    nrm = None if mesh.normals is None else mesh.normals @ r.T
    return mesh.replace(positions=pos, normals=nrm)



def icosahedron() -> tuple[np.ndarray, np.ndarray]:
    """Unit icosahedron: 12 vertices, 20 outward (counter-clockwise) faces."""
    t = (1 + 5 ** 0.5) / 2
    v = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
                  [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]],
                 dtype=np.float64)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
                  [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
                  [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]])
    return v, f


def geodesic_sphere(frequency: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit geodesic sphere: every icosahedron edge split into ``frequency`` segments, points
    pushed onto the sphere; 20 * frequency**2 triangles, shared vertices merged."""
    k = int(frequency)
    v, f = icosahedron()
    # barycentric lattice (i, j) with i + j <= k on one face; local index of (i, j)
    ii, jj = np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")
    keep = ii + jj <= k
    ii, jj = ii[keep], jj[keep]
    local = -np.ones((k + 1, k + 1), dtype=np.int64)
    local[ii, jj] = np.arange(len(ii))
    tris = []
    for i in range(k):
        for j in range(k - i):
            tris.append((local[i, j], local[i + 1, j], local[i, j + 1]))
            if i + j + 1 < k:
                tris.append((local[i + 1, j], local[i + 1, j + 1], local[i, j + 1]))
    tris = np.array(tris, dtype=np.int64)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]          # (20, 3)
    wi, wj = ii / k, jj / k
    pts = (a[:, None] * (1 - wi - wj)[None, :, None] + b[:, None] * wi[None, :, None]
           + c[:, None] * wj[None, :, None])               # (20, P, 3)
    pts = pts.reshape(-1, 3)
    pts /= np.linalg.norm(pts, axis=1, keepdims=True)
    faces = (tris[None] + (np.arange(20) * len(ii))[:, None, None]).reshape(-1, 3)
    # merge the copies of edge/corner points (exact up to rounding)
    key = np.round(pts * (8.0 * k), 0).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return pts[first], inverse.reshape(-1)[faces]


def frame(lo, hi, *, direction, fov_y: float, width: int, height: int, up=(0.0, 1.0, 0.0),
          margin: float = 1.1, **camera_kw) -> Camera:
    """A camera looking at the centre of the box [lo, hi] from ``direction`` (from the target
    toward the eye), far enough that the box's bounding sphere fits the narrower field of view."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    c = (lo + hi) / 2
    r = float(np.linalg.norm(hi - lo) / 2) * margin
    t = math.tan(math.radians(fov_y) / 2)
    half = math.atan(t * min(1.0, width / height))
    dist = r / math.sin(half)
    d = np.asarray(direction, dtype=np.float64)
    d /= np.linalg.norm(d)
    eye = c + d * dist
    return Camera(eye=tuple(eye), target=tuple(c), up=up, fov_y=fov_y, width=width,
                  height=height, near=max(1e-3, (dist - r) * 0.1), far=(dist + r) * 4, **camera_kw)
