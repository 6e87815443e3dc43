"""An analytic sphere wearing pyvista's ``2k_earth_daymap.jpg`` (shipped with pyvista, no
download), lit by one directional light. The sphere's uv is Mitsuba's (scenes/sphere.py): poles on
z, so the camera's up is +z and the north pole (texel row 0, v = 0) is at the top.

=============  =====  =======  ===============================================
parameter      type   default  meaning
=============  =====  =======  ===============================================
texture_size   int    1024     the texture's longer side after downscaling
width          int    256      image width
height         int    256      image height
=============  =====  =======  ===============================================
"""
from __future__ import annotations

import os

from ..camera import Camera
from ..errors import SceneError
from ..light import DirectionalLight
from ..material import Diffuse
from ..scene import Scene
from ..sphere import Sphere
from ..texture import ImageTexture
from . import register


def earth_texture_path() -> str:
    import pyvista.examples

    return os.path.join(os.path.dirname(pyvista.examples.__file__), "2k_earth_daymap.jpg")


@register()
def earth_sphere(width: int = 256, height: int = 256, texture_size: int = 1024):
    if isinstance(texture_size, bool) or not isinstance(texture_size, int) or texture_size < 2:
        raise SceneError(f"texture_size must be an integer >= 2, got {texture_size!r}",
                         source="generator earth_sphere", field="texture_size")
    tex = ImageTexture.from_file(earth_texture_path(), max_size=texture_size)
    earth = Sphere(center=(0.0, 0.0, 0.0), radius=1.0, material=Diffuse(tex), name="earth")
    cam = Camera(eye=(0.0, -3.6, 0.9), target=(0.0, 0.0, 0.0), up=(0.0, 0.0, 1.0), fov_y=40.0,
                 width=width, height=height, near=0.05, far=50.0)
    sun = DirectionalLight(direction=(-0.6, 0.7, -0.2), irradiance=(3.0, 3.0, 3.0))
    return Scene(name="earth_sphere", camera=cam, shapes=(earth,), lights=(sun,))
