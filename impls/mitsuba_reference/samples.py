"""Our shared sample positions and primary rays (used by both the vectorised and the
``scalar_rgb`` code paths, so neither imports the other's module for them).

Primary rays are made here in float64 from our camera (``Camera.rays``) and start on the
sensor's near plane (``Built.near``), then rounded once to float32: Mitsuba's own
``sensor.sample_ray`` composes a float32 camera transform, which loses the geometry of a
telephoto view (origin 1e4 away) before any intersection test runs."""

from __future__ import annotations

import numpy as np


def film_positions(camera, spp: int) -> np.ndarray:
    """(H*W*spp, 2) film positions in [0, 1]^2 of our shared samples, pixel-major."""
    pos = camera.sample_positions(spp).reshape(-1, 2)
    return np.stack([pos[:, 0] / camera.width, pos[:, 1] / camera.height], axis=1)


def primary_rays(camera, spp: int, near: float, lo: int = 0, hi: int | None = None):
    """float64 (n, 3) origins and unit directions of our samples ``[lo:hi]`` (pixel-major), the
    origins moved from the eye to the plane at distance ``near`` along the view axis."""
    eye, d = camera.rays(spp)
    d = d.reshape(-1, 3)[lo:hi]
    f = camera.basis()[0]
    return eye + d * (near / (d @ f))[:, None], d
