"""Analytic spheres. Their uv follows Mitsuba's sphere: with the local point p = (x, y, z) on the
unit sphere, u = atan2(y, x) / (2 pi) wrapped to [0, 1) and v = acos(z) / pi (poles on z)."""
from __future__ import annotations

from dataclasses import dataclass, field

from ._arrays import finite_positive, vec3
from .material import Diffuse, Material


@dataclass(frozen=True, eq=False)
class Sphere:
    center: tuple = (0.0, 0.0, 0.0)
    radius: float = 1.0
    material: Material = field(default_factory=Diffuse)
    name: str = ""

    def __post_init__(self):
        src = self.name
        object.__setattr__(self, "center", vec3(self.center, source=src, field="sphere.center"))
        object.__setattr__(self, "radius", finite_positive(self.radius, source=src, field="sphere.radius"))

    def bounds(self):
        import numpy as np
        c = np.asarray(self.center)
        return c - self.radius, c + self.radius

    def replace(self, **changes) -> "Sphere":
        from dataclasses import replace
        return replace(self, **changes)
