"""Textures: what a diffuse albedo (or a Phong kd) can be besides a constant colour.

Conventions (shared with the Mitsuba reference):

* ``Checker(color0, color1, scale)``: at uv, ``color0`` where ``(frac(u*scale) > 0.5) ==
  (frac(v*scale) > 0.5)`` and ``color1`` elsewhere (Mitsuba's ``checkerboard`` with
  ``to_uv = scale``).
* ``ImageTexture``: linear RGB texels (H, W, 3) float32, decoded from sRGB files at load time;
  texel (row 0, col 0) is at uv (0, 0) corner; lookup is bilinear on texel centres,
  ``p = (u * W - 0.5, v * H - 0.5)``, wrapping (repeat) in both axes (Mitsuba's ``bitmap``
  with ``filter_type='bilinear'``, ``wrap_mode='repeat'``, ``raw=True`` on our linear data).
* ``VertexColors``: the mesh's per-vertex linear colours, interpolated barycentrically.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._arrays import finite_positive, vec3
from .errors import SceneError


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


@dataclass(frozen=True, eq=False)
class Checker:
    color0: tuple = (0.8, 0.8, 0.8)
    color1: tuple = (0.1, 0.1, 0.1)
    scale: float = 8.0

    def __post_init__(self):
        object.__setattr__(self, "color0", vec3(self.color0, field="checker.color0"))
        object.__setattr__(self, "color1", vec3(self.color1, field="checker.color1"))
        object.__setattr__(self, "scale", finite_positive(self.scale, field="checker.scale"))


@dataclass(frozen=True, eq=False)
class ImageTexture:
    """Linear texels ``pixels`` (H, W, 3) float32. Build from a file with :meth:`from_file`."""

    pixels: np.ndarray
    path: str = field(default="", compare=False)

    def __post_init__(self):
        px = np.array(self.pixels, dtype=np.float32, copy=True, order="C")
        if px.ndim != 3 or px.shape[2] != 3 or px.shape[0] < 1 or px.shape[1] < 1:
            raise SceneError(f"texture must be (H, W, 3), got {px.shape}", source=self.path,
                             field="texture")
        if not np.all(np.isfinite(px)):
            raise SceneError("texture has non-finite texels", source=self.path, field="texture")
        px.setflags(write=False)
        object.__setattr__(self, "pixels", px)

    @classmethod
    def from_file(cls, path: str, *, max_size: int | None = None, srgb: bool = True) -> "ImageTexture":
        """Read an 8-bit image (PNG/JPEG/...) with imageio, optionally downscale, decode sRGB."""
        import imageio.v3 as iio

        try:
            img = iio.imread(path)
        except FileNotFoundError as exc:
            raise SceneError("texture file not found", source=str(path), field="texture") from exc
        except Exception as exc:  # imageio raises many types for unreadable files
            raise SceneError(f"cannot read texture: {exc}", source=str(path), field="texture") from exc
        if img.ndim == 2:
            img = np.repeat(img[..., None], 3, axis=2)
        img = img[..., :3]
        scale = 255.0 if img.dtype == np.uint8 else (65535.0 if img.dtype == np.uint16 else 1.0)
        if max_size and max(img.shape[:2]) > max_size:
            from PIL import Image

            h, w = img.shape[:2]
            k = max_size / max(h, w)
            img = np.asarray(Image.fromarray(img).resize((max(1, round(w * k)), max(1, round(h * k))),
                                                         Image.Resampling.LANCZOS))
        c = img.astype(np.float64) / scale
        lin = srgb_to_linear(c) if srgb else c
        return cls(pixels=lin.astype(np.float32), path=str(path))


@dataclass(frozen=True, eq=False)
class VertexColors:
    """Marker: use the mesh's ``colors`` as the albedo."""
