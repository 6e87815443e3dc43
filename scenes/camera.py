"""Pinhole camera and the shared sample pattern (DESIGN.md, "Contracts every renderer keeps").

Conventions every renderer and the Mitsuba reference follow:

* right-handed world; ``forward = normalize(target - eye)``, ``right = normalize(forward x up)``,
  ``up' = right x forward``; the vertical field of view ``fov_y`` is in degrees.
* pixel (x, y) covers [x, x+1) x [y, y+1); row 0 is the top of the image.
* a sample at image position (sx, sy) looks along
  ``forward + (2 sx / W - 1) tan(fov_y/2) (W/H) right + (1 - 2 sy / H) tan(fov_y/2) up'``.
* ``spp`` must be a square n*n; sample k of every pixel sits at the centre of stratum
  (k % n, k // n) of an n x n grid, so 1 spp is the pixel centre. All pixels share the pattern,
  so renderers differ in algorithm, never in sample positions. The pixel value is the plain mean
  (a box filter).
* depth is view-space z: the distance along ``forward`` (t * dot(dir, forward)).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ._arrays import finite_positive, show, vec3
from .errors import SceneError

# One frame's AOVs (rgb and normal 3 x float32, depth float32, prim_id int32) are 32 bytes a
# pixel; the reference, the metrics and the frame store hold several such frames at once. A
# camera whose single frame needs more than MAX_FRAME_BYTES is refused up front, with the
# number, rather than failing with MemoryError (or swapping) in the middle of a run.
FRAME_BYTES_PER_PIXEL = 32
MAX_FRAME_BYTES = 2 * 2**30
MAX_FRAME_PIXELS = MAX_FRAME_BYTES // FRAME_BYTES_PER_PIXEL


def sample_offsets(spp: int) -> np.ndarray:
    """Offsets in [0, 1)^2 of the ``spp`` shared samples inside a pixel, shape (spp, 2), float64."""
    n = math.isqrt(int(spp))
    if spp < 1 or n * n != spp:
        raise ValueError(f"spp must be a perfect square (1, 4, 9, 16, ...), got {spp}")
    i = np.arange(spp)
    return np.stack([(i % n + 0.5) / n, (i // n + 0.5) / n], axis=1).astype(np.float64)


@dataclass(frozen=True, eq=False)
class Camera:
    """A pinhole camera. ``near``/``far`` matter only to rasterizers (clip planes)."""

    eye: tuple = (0.0, 0.0, 5.0)
    target: tuple = (0.0, 0.0, 0.0)
    up: tuple = (0.0, 1.0, 0.0)
    fov_y: float = 40.0
    width: int = 256
    height: int = 256
    near: float = 0.01
    far: float = 1000.0
    source: str = field(default="", compare=False)

    def __post_init__(self):
        src = self.source
        object.__setattr__(self, "eye", vec3(self.eye, source=src, field="camera.eye"))
        object.__setattr__(self, "target", vec3(self.target, source=src, field="camera.target"))
        object.__setattr__(self, "up", vec3(self.up, source=src, field="camera.up"))
        fov = finite_positive(self.fov_y, source=src, field="camera.fov_y")
        if fov >= 180:
            raise SceneError(f"fov_y must be below 180 degrees, got {fov}", source=src,
                             field="camera.fov_y")
        object.__setattr__(self, "fov_y", fov)
        for name in ("width", "height"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1 or v > 16384:
                raise SceneError(f"expected an integer in 1..16384, got {show(v)}", source=src,
                                 field=f"camera.{name}")
            object.__setattr__(self, name, int(v))
        need = self.width * self.height * FRAME_BYTES_PER_PIXEL
        if need > MAX_FRAME_BYTES:
            raise SceneError(f"{self.width}x{self.height} needs about {need / 2**30:.1f} GiB per "
                             f"frame ({FRAME_BYTES_PER_PIXEL} bytes a pixel: rgb, depth, normal, "
                             f"prim_id); the limit is {MAX_FRAME_BYTES / 2**30:.0f} GiB "
                             f"({MAX_FRAME_PIXELS} pixels, e.g. 8192x8192)", source=src,
                             field="camera.width")
        near = finite_positive(self.near, source=src, field="camera.near")
        far = finite_positive(self.far, source=src, field="camera.far")
        if far <= near:
            raise SceneError(f"far ({far}) must exceed near ({near})", source=src, field="camera.far")
        object.__setattr__(self, "near", near)
        object.__setattr__(self, "far", far)
        fwd = np.subtract(self.target, self.eye)
        if np.linalg.norm(fwd) == 0:
            raise SceneError("eye and target coincide", source=src, field="camera.target")
        if not any(self.up):
            raise SceneError("up is zero; give a direction, e.g. [0, 1, 0]", source=src,
                             field="camera.up")
        if np.linalg.norm(np.cross(fwd, self.up)) <= 1e-12 * np.linalg.norm(fwd) * np.linalg.norm(self.up):
            raise SceneError("up is parallel to the viewing direction", source=src, field="camera.up")

    @property
    def aspect(self) -> float:
        return self.width / self.height

    @property
    def tan_half_fov(self) -> float:
        return math.tan(math.radians(self.fov_y) * 0.5)

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(forward, right, up') as float64 unit vectors."""
        eye = np.asarray(self.eye)
        f = np.asarray(self.target) - eye
        f = f / np.linalg.norm(f)
        r = np.cross(f, np.asarray(self.up))
        r = r / np.linalg.norm(r)
        u = np.cross(r, f)
        return f, r, u

    def sample_positions(self, spp: int = 1) -> np.ndarray:
        """Image-plane positions (H, W, spp, 2) of every sample, in pixels (x right, y down)."""
        off = sample_offsets(spp)
        ys, xs = np.meshgrid(np.arange(self.height), np.arange(self.width), indexing="ij")
        px = xs[..., None] + off[None, None, :, 0]
        py = ys[..., None] + off[None, None, :, 1]
        return np.stack([px, py], axis=-1)

    def rays(self, spp: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """float64 origins (3,) and unit directions (H, W, spp, 3) through the shared samples."""
        f, r, u = self.basis()
        pos = self.sample_positions(spp)
        t = self.tan_half_fov
        ndc_x = (2.0 * pos[..., 0] / self.width - 1.0) * t * self.aspect
        ndc_y = (1.0 - 2.0 * pos[..., 1] / self.height) * t
        d = f + ndc_x[..., None] * r + ndc_y[..., None] * u
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        return np.asarray(self.eye, dtype=np.float64), d

    def view_matrix(self) -> np.ndarray:
        """World -> view (4x4, float64): x right, y up, z backwards (OpenGL style, looking down -z)."""
        f, r, u = self.basis()
        m = np.eye(4)
        m[0, :3], m[1, :3], m[2, :3] = r, u, -f
        m[:3, 3] = -m[:3, :3] @ np.asarray(self.eye)
        return m

    def projection_matrix(self) -> np.ndarray:
        """View -> clip (4x4, float64), OpenGL convention: NDC z in [-1, 1], w = -z_view = depth."""
        t = self.tan_half_fov
        n, fa = self.near, self.far
        p = np.zeros((4, 4))
        p[0, 0] = 1.0 / (t * self.aspect)
        p[1, 1] = 1.0 / t
        p[2, 2] = -(fa + n) / (fa - n)
        p[2, 3] = -2.0 * fa * n / (fa - n)
        p[3, 2] = -1.0
        return p

    def replace(self, **changes) -> "Camera":
        from dataclasses import replace
        return replace(self, **changes)
