"""Procedural meshes whose triangle count is a parameter, for cost scaling from 1e3 to 1e6:

* ``kind="icosphere"``: a geodesic sphere (20 k^2 triangles, k = round(sqrt(n / 20))) displaced
  along its normals by a seeded sum of smooth waves, standing on an optional floor;
* ``kind="terrain"``: a height field on an m x m grid (2 m^2 triangles, m = round(sqrt(n / 2))).

The exact count is ``meta["n_triangles"]`` (within 25 % of ``n_triangles`` for n >= 100).

============  =====  ============  ===========================================
parameter     type   default       meaning
============  =====  ============  ===========================================
n_triangles   int    10000         wanted triangles of the procedural mesh
seed          int    0             the displacement / height waves
kind          str    "icosphere"   icosphere | terrain
floor         bool   True          a floor under the icosphere (not terrain)
width         int    256           image width
height        int    256           image height
============  =====  ============  ===========================================
"""
from __future__ import annotations

import math

import numpy as np

from ..errors import SceneError
from ..light import PointLight
from ..material import Diffuse
from ..mesh import Mesh
from ..scene import Scene
from . import register
from ._geometry import floor as make_floor
from ._geometry import frame, geodesic_sphere

KINDS = ("icosphere", "terrain")


def _waves(rng, n: int, dim: int, freq: tuple[float, float]):
    dirs = rng.normal(size=(n, dim))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    k = rng.uniform(*freq, size=n)
    phase = rng.uniform(0, 2 * math.pi, size=n)
    amp = 1.0 / k
    amp /= amp.sum()
    return lambda p: (np.sin((p @ dirs.T) * k + phase) * amp).sum(axis=1)


@register()
def procedural_mesh(width: int = 256, height: int = 256, n_triangles: int = 10000, seed: int = 0,
                    kind: str = "icosphere", floor: bool = True):
    src = "generator procedural_mesh"
    if isinstance(n_triangles, bool) or not isinstance(n_triangles, int) or not 20 <= n_triangles <= 20_000_000:
        raise SceneError(f"n_triangles must be an integer in 20..2e7, got {n_triangles!r}",
                         source=src, field="n_triangles")
    if kind not in KINDS:
        raise SceneError(f"unknown kind {kind!r}; valid: {', '.join(KINDS)}", source=src,
                         field="kind")
    rng = np.random.default_rng(seed)
    if kind == "icosphere":
        k = max(1, round(math.sqrt(n_triangles / 20)))
        pos, idx = geodesic_sphere(k)
        disp = _waves(rng, 12, 3, (2.0, 9.0))
        pos = pos * (1.0 + 0.15 * disp(pos))[:, None]
        pos = pos * 0.5 + np.array([0.0, 0.5 - pos[:, 1].min() * 0.5, 0.0])  # rests on y = 0
        mesh = Mesh(positions=pos, indices=idx, material=Diffuse((0.65, 0.55, 0.4)),
                    name="displaced_icosphere")
        shapes = [mesh] + ([make_floor(0.0, 3.0, material=Diffuse((0.5, 0.5, 0.5)))] if floor else [])
        lo, hi = mesh.bounds()
        cam = frame(lo, hi, direction=(0.4, 0.5, 1.0), fov_y=40.0, width=width, height=height)
        light = PointLight(position=(2.0, 3.5, 2.5), intensity=(20.0, 20.0, 20.0))
    else:
        m = max(2, round(math.sqrt(n_triangles / 2)))
        g = np.linspace(-1.0, 1.0, m + 1)
        xx, zz = np.meshgrid(g, g, indexing="xy")
        xz = np.stack([xx.ravel(), zz.ravel()], axis=1)
        hgt = _waves(rng, 16, 2, (2.0, 14.0))(xz)
        pos = np.stack([xz[:, 0], 0.25 * hgt, xz[:, 1]], axis=1)
        i = np.arange(m)
        a = (i[None, :] + (m + 1) * i[:, None]).ravel()   # lower-left corner of each cell
        b, c, d = a + 1, a + m + 1, a + m + 2
        idx = np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)])
        mesh = Mesh(positions=pos, indices=idx, material=Diffuse((0.45, 0.55, 0.3)), name="terrain")
        shapes = [mesh]
        lo, hi = mesh.bounds()
        cam = frame(lo, hi, direction=(0.3, 0.8, 1.0), fov_y=40.0, width=width, height=height,
                    margin=0.9)
        light = PointLight(position=(-1.0, 2.5, 1.5), intensity=(10.0, 10.0, 10.0))
    scene = Scene(name=f"procedural_{kind}", camera=cam, shapes=shapes, lights=(light,))
    return scene, {"n_triangles": mesh.num_triangles}
