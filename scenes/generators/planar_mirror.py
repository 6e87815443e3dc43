"""A flat mirror quad standing behind a diffuse sphere and a box on a floor, one point light:
the scene the rasterizer's planar reflections are tested on (feature mirror_planar). With
``facing`` a second mirror stands behind the camera, parallel to the first: a mirror seen in a
mirror, down a corridor of reflections (each bounce of ``max_depth`` shows one more, smaller).

==========  =====  =======  ============
parameter   type   default  meaning
==========  =====  =======  ============
width       int    256      image width
height      int    256      image height
facing      bool   False    add the second mirror (behind the camera; the floor reaches it)
==========  =====  =======  ============
"""
from __future__ import annotations

from ..camera import Camera
from ..light import PointLight
from ..material import Diffuse, Mirror
from ..scene import Scene
from ..sphere import Sphere
from . import register
from ._geometry import box, floor, quad, rotate_y


@register()
def planar_mirror(width: int = 256, height: int = 256, facing: bool = False):
    shapes = [
        floor(0.0, 6.5 if facing else 4.0, material=Diffuse((0.6, 0.6, 0.55))),
        # slightly turned toward the camera so it shows the objects' far sides and the floor
        rotate_y(quad((-1.8, 0.05, -1.5), (3.6, 0, 0), (0, 2.2, 0), material=Mirror((0.9, 0.9, 0.9)),
                      name="mirror"), 12.0, pivot=(0, 0, -1.5)),
        Sphere(center=(-0.7, 0.5, 0.2), radius=0.5, material=Diffuse((0.75, 0.2, 0.15)), name="ball"),
        rotate_y(box((0.3, 0.0, -0.2), (1.1, 0.8, 0.6), material=Diffuse((0.15, 0.3, 0.75)),
                     name="block"), 30.0, pivot=(0.7, 0, 0.2)),
    ]
    if facing:
        shapes.append(rotate_y(quad((-3.0, 0.05, 6.0), (6.0, 0, 0), (0, 3.0, 0), material=Mirror((0.8, 0.85, 0.9)),
                                    name="mirror_back"), 12.0, pivot=(0, 0, 6.0)))
    cam = Camera(eye=(0.6, 1.7, 4.6), target=(0.0, 0.7, -0.5), fov_y=40.0, width=width,
                 height=height, near=0.05, far=100.0)
    light = PointLight(position=(2.0, 4.0, 3.0), intensity=(40.0, 40.0, 40.0))
    return Scene(name="planar_mirror", camera=cam, shapes=shapes, lights=(light,))
