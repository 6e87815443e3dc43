"""A row of normalized-Phong spheres, one per exponent, on a diffuse floor, lit by a point light
and a directional light: highlights from broad (exponent 1) to needle-sharp (1000).

==========  =====  ====================  ==============================
parameter   type   default               meaning
==========  =====  ====================  ==============================
exponents   tuple  (1, 10, 100, 1000)    one sphere per Phong exponent
width       int    256                   image width
height      int    256                   image height
==========  =====  ====================  ==============================
"""
from __future__ import annotations

from ..camera import Camera
from ..errors import SceneError
from ..light import DirectionalLight, PointLight
from ..material import Diffuse, Phong
from ..scene import Scene
from ..sphere import Sphere
from . import register
from ._geometry import floor


@register()
def phong_spheres(width: int = 256, height: int = 256, exponents=(1, 10, 100, 1000)):
    exps = list(exponents) if isinstance(exponents, (list, tuple)) else [exponents]
    if not exps or len(exps) > 16:
        raise SceneError(f"expected 1..16 exponents, got {exponents!r}",
                         source="generator phong_spheres", field="exponents")
    n = len(exps)
    r, gap = 0.5, 0.25
    span = n * 2 * r + (n - 1) * gap
    shapes = [floor(0.0, max(4.0, span), material=Diffuse((0.5, 0.5, 0.5)))]
    for i, e in enumerate(exps):
        x = -span / 2 + r + i * (2 * r + gap)
        try:
            mat = Phong(kd=(0.45, 0.12, 0.1), ks=(0.35, 0.35, 0.35), exponent=e)
        except SceneError as exc:
            raise SceneError(str(exc), source="generator phong_spheres",
                             field=f"exponents[{i}]") from exc
        shapes.append(Sphere(center=(x, r, 0.0), radius=r, material=mat, name=f"phong{e}"))
    dist = max(3.5, span * 1.25)
    cam = Camera(eye=(0.0, 1.6, dist), target=(0.0, 0.45, 0.0), fov_y=40.0, width=width,
                 height=height, near=0.05, far=100.0)
    lights = (PointLight(position=(-1.5, 3.0, 2.5), intensity=(12.0, 12.0, 12.0)),
              DirectionalLight(direction=(0.4, -1.0, -0.5), irradiance=(0.6, 0.6, 0.6)))
    return Scene(name="phong_spheres", camera=cam, shapes=shapes, lights=lights)
