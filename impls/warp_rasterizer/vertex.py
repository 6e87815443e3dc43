"""Vertex stage: model -> view -> clip space, plus the host-side pieces it needs (matrices of the
camera, of shadow-map and cube-map faces, of a mirror's reflection, and sphere tessellation)."""
from __future__ import annotations

from functools import lru_cache

import numpy as np
import warp as wp


@wp.kernel
def transform_vertices(pos: wp.array(dtype=wp.vec3), m: wp.mat44, out: wp.array(dtype=wp.vec4), start: int):
    """Vertices start, start + 1, ... (a pass transforms only the shapes its triangles use)."""
    tid = start + wp.tid()
    p = pos[tid]
    out[tid] = wp.mul(m, wp.vec4(p[0], p[1], p[2], 1.0))


def look_at(eye, target, up) -> np.ndarray:
    """World -> view, the same convention as ``scenes.Camera.view_matrix`` (looking down -z)."""
    eye = np.asarray(eye, np.float64)
    f = np.asarray(target, np.float64) - eye
    f /= np.linalg.norm(f)
    r = np.cross(f, np.asarray(up, np.float64))
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = r, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def perspective(fov_y_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    """View -> clip, OpenGL convention, the same as ``scenes.Camera.projection_matrix``."""
    t = np.tan(np.radians(fov_y_deg) * 0.5)
    p = np.zeros((4, 4))
    p[0, 0] = 1.0 / (t * aspect)
    p[1, 1] = 1.0 / t
    p[2, 2] = -(far + near) / (far - near)
    p[2, 3] = -2.0 * far * near / (far - near)
    p[3, 2] = -1.0
    return p


def orthographic(half_w: float, half_h: float, near: float, far: float) -> np.ndarray:
    """View -> clip for a box [-hw, hw] x [-hh, hh] x depth [near, far]; w = 1, NDC z in [-1, 1]."""
    p = np.eye(4)
    p[0, 0] = 1.0 / half_w
    p[1, 1] = 1.0 / half_h
    p[2, 2] = -2.0 / (far - near)
    p[2, 3] = -(far + near) / (far - near)
    return p


def reflection(normal, d: float) -> np.ndarray:
    """Affine reflection across the plane dot(normal, x) = d (normal unit)."""
    n = np.asarray(normal, np.float64)
    m = np.eye(4)
    m[:3, :3] -= 2.0 * np.outer(n, n)
    m[:3, 3] = 2.0 * d * n
    return m


# Cube faces: (forward, up), in the order +x, -x, +y, -y, +z, -z (face = 2 * axis + (sign < 0)).
CUBE_FACES = (((1, 0, 0), (0, -1, 0)), ((-1, 0, 0), (0, -1, 0)), ((0, 1, 0), (0, 0, 1)),
              ((0, -1, 0), (0, 0, -1)), ((0, 0, 1), (0, -1, 0)), ((0, 0, -1), (0, -1, 0)))


def cube_face_matrices(center, near: float, far: float) -> list[np.ndarray]:
    """World -> clip of the six 90-degree faces seen from ``center``."""
    c = np.asarray(center, np.float64)
    proj = perspective(90.0, 1.0, near, far)
    return [proj @ look_at(c, c + np.asarray(f, np.float64), up) for f, up in CUBE_FACES]


@lru_cache(maxsize=None)
def icosphere(level: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere: (vertices (V, 3) float64 on the sphere, faces (20 * 4**level, 3) int64),
    counter-clockwise seen from outside."""
    t = (1.0 + 5 ** 0.5) / 2.0
    v = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
                  [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], float)
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
                  [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
                  [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]], np.int64)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    for _ in range(level):
        edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
        key = np.sort(edges, axis=1)
        uniq, inv = np.unique(key, axis=0, return_inverse=True)
        mid = v[uniq[:, 0]] + v[uniq[:, 1]]
        mid /= np.linalg.norm(mid, axis=1, keepdims=True)
        m = inv.reshape(3, -1) + len(v)  # midpoint ids of edges 01, 12, 20 for each face
        a, b, c = f[:, 0], f[:, 1], f[:, 2]
        m01, m12, m20 = m[0], m[1], m[2]
        f = np.concatenate([np.stack([a, m01, m20], 1), np.stack([b, m12, m01], 1),
                            np.stack([c, m20, m12], 1), np.stack([m01, m12, m20], 1)])
        v = np.concatenate([v, mid])
    v.setflags(write=False)
    f.setflags(write=False)
    return v, f


@wp.kernel
def transform_vertices64(pos: wp.array(dtype=wp.vec3d), m: wp.mat44d, out: wp.array(dtype=wp.vec4d),
                         start: int):
    """transform_vertices in float64 (depth_format='float64': nothing rounded to float32)."""
    tid = start + wp.tid()
    p = pos[tid]
    out[tid] = wp.mul(m, wp.vec4d(p[0], p[1], p[2], wp.float64(1.0)))
