"""A sensor whose ``mi.render`` samples sit exactly on our shared sample positions.

``mi.render`` (``SamplingIntegrator::render``) gives each pixel ``spp`` consecutive lanes and
puts sample ``k`` of pixel (x, y) at film position ``((x, y) + sampler.next_2d()) / (W, H)``.
Mitsuba's ``stratified`` sampler with ``jitter = false`` returns the centres of an n x n grid
of strata for ``spp = n^2`` (in a per-pixel permuted order): the set of positions is exactly
ours (``scenes/camera.py``: stratum centres, the pixel centre at 1 spp). A ``box`` filter of
radius 0.5 and ``sample_border = false`` splat every sample into its own pixel with weight 1,
so the pixel value is the plain mean, as ours. The Whitted integrator draws nothing else from
the sampler (the perspective camera needs no aperture sample, no shutter time).

Only the sampler differs from the reference's sensor: the camera itself (``to_world``,
``x_fov``, clip range, film size) is copied from ``built.sensor``, so whatever frame the
reference's conversion builds (world or camera-relative) this sensor shares it.

One rounding difference remains: Mitsuba computes the film position as ``(x + 0.5) * (1/W)``
in float32, the reference as ``(x + 0.5) / W`` rounded once; the two differ by one ulp for some
x when W is not a power of two (``film_position_ulps`` counts them), i.e. ~1e-7 of the field.
"""
from __future__ import annotations

import numpy as np


def _matrix(transform) -> np.ndarray:
    m = np.asarray(transform.matrix, dtype=np.float64)
    return m.reshape(4, 4) if m.size == 16 else m[..., 0].reshape(4, 4)


def sensor_for(built, mi, *, sampler: str = "stratified"):
    """A ``perspective`` sensor equal to ``built.sensor`` but with ``sampler``:
    ``stratified`` (no jitter: our positions) or ``independent`` (Mitsuba's own)."""
    src = built.sensor
    p = mi.traverse(src)
    x_fov = float(np.asarray(p["x_fov"]).ravel()[0])
    w, h = (int(v) for v in src.film().size())
    samp = ({"type": "stratified", "jitter": False} if sampler == "stratified"
            else {"type": "independent"})
    return mi.load_dict({
        "type": "perspective", "fov": x_fov, "fov_axis": "x",
        "near_clip": float(src.near_clip()), "far_clip": float(src.far_clip()),
        "to_world": mi.ScalarTransform4f(_matrix(src.world_transform())),
        "sampler": samp,
        "film": {"type": "hdrfilm", "width": w, "height": h, "pixel_format": "rgb",
                 "sample_border": False, "rfilter": {"type": "box"}}})


def film_position_ulps(width: int) -> int:
    """How many pixel columns of a ``width``-pixel film get a film position one float32 ulp
    away from the reference's (Mitsuba multiplies by 1/W, the reference divides by W)."""
    x = np.arange(width, dtype=np.float64) + 0.5
    ours = (x / width).astype(np.float32)
    mitsuba = (x.astype(np.float32) * np.float32(1.0 / width)).astype(np.float32)
    return int(np.count_nonzero(ours != mitsuba))
