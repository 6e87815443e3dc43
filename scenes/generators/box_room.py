"""A box room, open toward the camera (floor, ceiling, back and side walls as 2-triangle quads;
red and green side walls as in the Cornell box) with two blocks and a point light below the
ceiling: shadows on many planes, every visible pixel lit or shadowed by a nearby light.

==========  =====  =======  ============
parameter   type   default  meaning
==========  =====  =======  ============
width       int    256      image width
height      int    256      image height
==========  =====  =======  ============
"""
from __future__ import annotations

from ..camera import Camera
from ..light import PointLight
from ..material import Diffuse
from ..scene import Scene
from . import register
from ._geometry import box, quad, rotate_y


@register()
def box_room(width: int = 256, height: int = 256):
    s = 2.0  # the room spans [-s, s] x [0, 2s] x [-s, s]
    white, red, green = Diffuse((0.75, 0.75, 0.75)), Diffuse((0.7, 0.12, 0.1)), Diffuse((0.12, 0.6, 0.15))
    shapes = [
        quad((-s, 0, s), (2 * s, 0, 0), (0, 0, -2 * s), material=white, name="floor"),
        quad((-s, 2 * s, -s), (2 * s, 0, 0), (0, 0, 2 * s), material=white, name="ceiling"),
        quad((-s, 0, -s), (2 * s, 0, 0), (0, 2 * s, 0), material=white, name="back_wall"),
        quad((-s, 0, s), (0, 0, -2 * s), (0, 2 * s, 0), material=red, name="left_wall"),
        quad((s, 0, -s), (0, 0, 2 * s), (0, 2 * s, 0), material=green, name="right_wall"),
        rotate_y(box((-1.3, 0, -1.2), (-0.3, 2.2, -0.2), material=Diffuse((0.7, 0.7, 0.6)),
                     name="tall_block"), 18.0, pivot=(-0.8, 0, -0.7)),
        rotate_y(box((0.2, 0, 0.0), (1.2, 1.0, 1.0), material=Diffuse((0.6, 0.65, 0.75)),
                     name="short_block"), -17.0, pivot=(0.7, 0, 0.5)),
    ]
    cam = Camera(eye=(0.0, s, 3.4 * s), target=(0.0, s * 0.9, 0.0), fov_y=40.0, width=width,
                 height=height, near=0.05, far=100.0)
    light = PointLight(position=(0.3, 2 * s - 0.25, 0.4), intensity=(12.0, 11.0, 9.0))
    return Scene(name="box_room", camera=cam, shapes=shapes, lights=(light,))
