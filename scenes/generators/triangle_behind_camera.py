"""A large ground triangle with one vertex behind the camera, unlit: a rasterizer must clip
it against the near plane (a naive perspective divide flips the vertex across the image).

==========  =====  =======  ============
parameter   type   default  meaning
==========  =====  =======  ============
width       int    256      image width
height      int    256      image height
==========  =====  =======  ============
"""
from __future__ import annotations

import numpy as np

from ..camera import Camera
from ..material import Diffuse
from ..mesh import Mesh
from ..scene import Scene
from . import register


@register()
def triangle_behind_camera(width: int = 256, height: int = 256):
    # camera at the origin looking down -z; the third vertex is 3 units behind it (z = +3)
    tri = Mesh(positions=np.array([[-3.0, -1.0, -6.0], [3.0, -1.0, -6.0], [0.4, -1.0, 3.0]]),
               indices=np.array([[0, 1, 2]]), material=Diffuse((0.9, 0.5, 0.1)),
               name="ground_triangle")
    cam = Camera(eye=(0.0, 0.0, 0.0), target=(0.0, -0.25, -1.0), fov_y=60.0, width=width,
                 height=height, near=0.1, far=50.0)
    return Scene(name="triangle_behind_camera", camera=cam, shapes=(tri,))
