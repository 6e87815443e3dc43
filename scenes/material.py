"""Materials. Every surface is two-sided: shading uses the normal flipped toward the incoming ray.

Radiometry (DESIGN.md): Lambert f = albedo / pi; normalized Phong
f = kd / pi + ks (n + 2) / (2 pi) cos^n(alpha), alpha the angle between the mirrored light
direction and the view direction; a mirror returns the reflected radiance times ``tint``.
In an unlit scene (no lights) a diffuse or Phong surface shows its albedo (kd) as radiance.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Union

from ._arrays import finite_positive, vec3
from .errors import SceneError
from .texture import Checker, ImageTexture, VertexColors

Albedo = Union[tuple, Checker, ImageTexture, VertexColors]


def _albedo(value, field: str):
    if isinstance(value, (Checker, ImageTexture, VertexColors)):
        return value
    rgb = vec3(value, field=field)
    if min(rgb) < 0:
        raise SceneError(f"reflectance must be non-negative, got {rgb}", field=field)
    return rgb


@dataclass(frozen=True, eq=False)
class Diffuse:
    albedo: Albedo = (0.7, 0.7, 0.7)

    def __post_init__(self):
        object.__setattr__(self, "albedo", _albedo(self.albedo, "material.albedo"))


@dataclass(frozen=True, eq=False)
class Phong:
    kd: Albedo = (0.5, 0.5, 0.5)
    ks: tuple = (0.3, 0.3, 0.3)
    exponent: float = 32.0

    def __post_init__(self):
        object.__setattr__(self, "kd", _albedo(self.kd, "material.kd"))
        object.__setattr__(self, "ks", _albedo(self.ks, "material.ks"))
        if not isinstance(self.ks, tuple):
            raise SceneError("ks must be a constant colour", field="material.ks")
        object.__setattr__(self, "exponent", finite_positive(self.exponent, field="material.exponent"))


@dataclass(frozen=True, eq=False)
class Mirror:
    tint: tuple = (0.9, 0.9, 0.9)

    def __post_init__(self):
        object.__setattr__(self, "tint", _albedo(self.tint, "material.tint"))
        if not isinstance(self.tint, tuple):
            raise SceneError("mirror tint must be a constant colour", field="material.tint")


Material = Union[Diffuse, Phong, Mirror]


def base_texture(material: Material):
    """The albedo-like slot of a material (diffuse albedo, Phong kd), or None for mirrors."""
    if isinstance(material, Diffuse):
        return material.albedo
    if isinstance(material, Phong):
        return material.kd
    return None
