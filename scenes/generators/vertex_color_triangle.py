"""One triangle with red, green and blue vertex colours, unlit: the barycentric interpolation
test (radiance = the interpolated colour).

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
from ..texture import VertexColors
from . import register


@register()
def vertex_color_triangle(width: int = 256, height: int = 256):
    tri = Mesh(positions=np.array([[-1.0, -0.8, 0.0], [1.0, -0.8, 0.0], [0.0, 0.9, 0.0]]),
               indices=np.array([[0, 1, 2]]),
               colors=np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),
               material=Diffuse(VertexColors()), name="rgb_triangle")
    cam = Camera(eye=(0.0, 0.0, 3.0), target=(0.0, 0.0, 0.0), fov_y=45.0, width=width,
                 height=height, near=0.1, far=10.0)
    return Scene(name="vertex_color_triangle", camera=cam, shapes=(tri,))
