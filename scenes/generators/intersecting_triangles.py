"""Triangles a painter's sort gets wrong, unlit flat colours:

* three sticks (2-triangle quads) in a pinwheel that overlap cyclically: stick i+1 lies in front
  of stick i where they cross, and stick 0 in front of stick 2, so no back-to-front order exists;
* two triangles that interpenetrate: each is in front of the other on one side of their
  intersection line.

==========  =====  =======  =========================================
parameter   type   default  meaning
==========  =====  =======  =========================================
seed        int    0        rotation, tilt and colours (small jitter)
width       int    256      image width
height      int    256      image height
==========  =====  =======  =========================================
"""
from __future__ import annotations

import math

import numpy as np

from ..camera import Camera
from ..material import Diffuse
from ..mesh import Mesh
from ..scene import Scene
from . import register


@register()
def intersecting_triangles(width: int = 256, height: int = 256, seed: int = 0):
    rng = np.random.default_rng(seed)
    phase = float(rng.uniform(0, 2 * math.pi / 3))
    h, slope, w = 0.35, float(rng.uniform(0.25, 0.4)), 0.12
    centre = np.array([0.0, 0.45, 0.0])
    shapes = []
    for i in range(3):
        a = phase + 2 * math.pi * i / 3
        rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        # stick along local x at y = -h; depth z = -slope * s: its +s end is far, its -s end near,
        # so where stick i (at s = +sqrt(3) h) meets stick i+1 (at s = -sqrt(3) h), i+1 is in front
        corners = []
        for s, dy in ((-1.0, -w), (1.0, -w), (1.0, w), (-1.0, w)):
            x, y = rot @ np.array([s, -h + dy])
            corners.append([x, y, -slope * s])
        pos = np.array(corners) + centre
        colour = tuple(np.clip(np.eye(3)[i] * 0.8 + rng.uniform(0.0, 0.15, 3), 0, 1))
        shapes.append(Mesh(positions=pos, indices=np.array([[0, 1, 2], [0, 2, 3]]),
                           material=Diffuse(colour), name=f"stick{i}"))
    # interpenetrating pair below the pinwheel: planes z = +t x and z = -t x cross at x = 0
    t = float(rng.uniform(0.5, 0.8))
    base = np.array([0.0, -1.0, 0.0])
    for k, (sign, colour) in enumerate(((1.0, (0.9, 0.8, 0.1)), (-1.0, (0.1, 0.8, 0.9)))):
        pos = np.array([[-0.9, -0.35 * sign, -0.9 * t * sign], [0.9, -0.35 * sign, 0.9 * t * sign],
                        [0.0, 0.35 * sign, 0.0]]) + base
        shapes.append(Mesh(positions=pos, indices=np.array([[0, 1, 2]]), material=Diffuse(colour),
                           name=f"pierce{k}"))
    cam = Camera(eye=(0.0, -0.2, 5.0), target=(0.0, -0.2, 0.0), fov_y=40.0, width=width,
                 height=height, near=0.1, far=20.0)
    return Scene(name="intersecting_triangles", camera=cam, shapes=shapes)
