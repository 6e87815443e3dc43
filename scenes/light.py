"""Delta lights. A point light of intensity I gives irradiance I cos(theta) / r^2; a directional
light gives ``irradiance`` cos(theta) on a surface facing it. ``direction`` is the direction the
light travels (from the light toward the scene)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._arrays import vec3
from .errors import SceneError


@dataclass(frozen=True, eq=False)
class PointLight:
    position: tuple = (0.0, 5.0, 0.0)
    intensity: tuple = (10.0, 10.0, 10.0)

    def __post_init__(self):
        object.__setattr__(self, "position", vec3(self.position, field="light.position"))
        object.__setattr__(self, "intensity", vec3(self.intensity, field="light.intensity"))
        if min(self.intensity) < 0:
            raise SceneError("intensity must be non-negative", field="light.intensity")


@dataclass(frozen=True, eq=False)
class DirectionalLight:
    direction: tuple = (0.0, -1.0, 0.0)
    irradiance: tuple = (1.0, 1.0, 1.0)

    def __post_init__(self):
        d = np.asarray(vec3(self.direction, field="light.direction"))
        n = np.linalg.norm(d)
        if n == 0:
            raise SceneError("direction must be non-zero", field="light.direction")
        # an exactly unit vector is kept bit for bit (re-normalising can change the last bit)
        object.__setattr__(self, "direction", tuple(float(x) for x in (d if n == 1.0 else d / n)))
        object.__setattr__(self, "irradiance", vec3(self.irradiance, field="light.irradiance"))
        if min(self.irradiance) < 0:
            raise SceneError("irradiance must be non-negative", field="light.irradiance")


Light = PointLight | DirectionalLight
