"""The classic raytracing figure: spheres on a checkerboard, one of them a mirror.

==========  =====  =======  =====================================================
parameter   type   default  meaning
==========  =====  =======  =====================================================
n_spheres   int    3        spheres in all (>= 1); the first (largest) is a mirror
seed        int    0        placement, sizes and colours
width       int    256      image width
height      int    256      image height
==========  =====  =======  =====================================================

The floor is a 2-triangle quad with uvs and a Checker texture (1-unit squares); one point light
above and to the side; the camera looks slightly down. Features: shadows, mirror (curved),
checker, point light.
"""
from __future__ import annotations

import numpy as np

from ..camera import Camera
from ..errors import SceneError
from ..light import PointLight
from ..material import Diffuse, Mirror
from ..scene import Scene
from ..sphere import Sphere
from ..texture import Checker
from . import register
from ._geometry import floor


@register()
def spheres_checker(width: int = 256, height: int = 256, n_spheres: int = 3, seed: int = 0):
    if not isinstance(n_spheres, int) or n_spheres < 1 or n_spheres > 64:
        raise SceneError(f"n_spheres must be an integer in 1..64, got {n_spheres!r}",
                         source="generator spheres_checker", field="n_spheres")
    rng = np.random.default_rng(seed)
    half = 8.0
    shapes = [floor(0.0, half, material=Diffuse(Checker((0.8, 0.8, 0.8), (0.15, 0.15, 0.15),
                                                        scale=2 * half)), uvs=True)]
    placed: list[tuple[np.ndarray, float]] = []
    for i in range(n_spheres):
        for _ in range(1000):  # rejection sampling: no two spheres touch
            r = 0.7 if i == 0 else float(rng.uniform(0.25, 0.55))
            c = np.array([rng.uniform(-2.2, 2.2), r, rng.uniform(-2.2, 1.2)])
            if i == 0:
                c[0], c[2] = rng.uniform(-0.5, 0.5), -0.8
            if all(np.linalg.norm(c - c2) > r + r2 + 0.05 for c2, r2 in placed):
                break
        else:
            raise SceneError(f"cannot place {n_spheres} spheres without overlap",
                             source="generator spheres_checker", field="n_spheres")
        placed.append((c, r))
        mat = Mirror((0.9, 0.9, 0.9)) if i == 0 else Diffuse(tuple(rng.uniform(0.15, 0.85, 3)))
        shapes.append(Sphere(center=tuple(c), radius=r, material=mat,
                             name="mirror" if i == 0 else f"sphere{i}"))
    cam = Camera(eye=(0.0, 2.2, 6.0), target=(0.0, 0.4, -0.5), fov_y=40.0, width=width,
                 height=height, near=0.05, far=100.0)
    light = PointLight(position=(3.0, 6.0, 4.0), intensity=(60.0, 60.0, 60.0))
    return Scene(name="spheres_checker", camera=cam, shapes=shapes, lights=(light,))
