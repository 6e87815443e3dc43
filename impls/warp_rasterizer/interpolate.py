"""Interpolation: barycentric weights of a fragment with respect to the *original* triangle.

Perspective-correct weights come from the homogeneous 2D form (Olano & Greer 1997): with M the
3x3 matrix whose columns are the vertices' clip (x, y, w), the weights of the point of the
triangle's plane seen through NDC position (nx, ny) are ``M^-1 (nx, ny, 1)``, normalised to sum
1. That is exactly "interpolate a/w and 1/w in screen space", works for clipped pieces (their
pixels are still on the original plane) and needs no per-vertex attributes after clipping.
Affine weights are the screen-space barycentrics of the (clipped) sub-triangle, mapped back to the
original triangle through the weights of the sub-triangle's vertices: what a naive rasterizer
does. The depth *test* always uses z_ndc = Z/W, which is screen-affine, so it is the same for both.

Depth formats (what the z-buffer stores, as a float64 that orders like the format: smaller is
nearer): 0 float32 window z = 0.5 z_ndc + 0.5 rounded to float32; 1 reversed_float32, 1 - z
computed from W (n (f - W) / ((f - n) W)) rounded to float32 and negated; 2 unorm24,
round(z (2^24 - 1)); 3 float64 z; 4 linear float32 view depth (shadow maps). ``decode_depth``
turns a stored value back into view depth (the depth AOV), so the AOV shows the format's
resolution.
"""
from __future__ import annotations

import warp as wp

DEPTH_CODES = {"float32": 0, "reversed_float32": 1, "unorm24": 2, "float64": 3, "linear": 4}
UNORM24 = float(2 ** 24 - 1)


@wp.func
def inverse33(m: wp.mat33d):
    """(inverse, det) of a 3x3 float64 matrix; inverse is zero when det == 0."""
    c00 = m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1]
    c01 = m[1, 2] * m[2, 0] - m[1, 0] * m[2, 2]
    c02 = m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0]
    det = m[0, 0] * c00 + m[0, 1] * c01 + m[0, 2] * c02
    inv = wp.mat33d()
    if det != wp.float64(0.0):
        r = wp.float64(1.0) / det
        inv = wp.mat33d(
            c00 * r, (m[0, 2] * m[2, 1] - m[0, 1] * m[2, 2]) * r, (m[0, 1] * m[1, 2] - m[0, 2] * m[1, 1]) * r,
            c01 * r, (m[0, 0] * m[2, 2] - m[0, 2] * m[2, 0]) * r, (m[0, 2] * m[1, 0] - m[0, 0] * m[1, 2]) * r,
            c02 * r, (m[0, 1] * m[2, 0] - m[0, 0] * m[2, 1]) * r, (m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]) * r)
    return inv, det


@wp.func
def persp_weights(minv: wp.mat33d, hx: wp.float64, hy: wp.float64, hw: wp.float64) -> wp.vec3d:
    """Weights of the homogeneous 2D point (hx, hy, hw) (NDC times any scale), summing to 1."""
    u = wp.mul(minv, wp.vec3d(hx, hy, hw))
    s = u[0] + u[1] + u[2]
    if s == wp.float64(0.0):
        return wp.vec3d(wp.float64(-1.0), wp.float64(-1.0), wp.float64(-1.0))
    return u / s


@wp.func
def encode_depth(code: int, zw: wp.float64, W: wp.float64, near: wp.float64, far: wp.float64) -> wp.float64:
    """Stored z-buffer value (smaller = nearer) of window depth zw / view depth W, per format."""
    if code == 0:
        return wp.float64(wp.float32(zw))
    if code == 1:
        zr = near * (far - W) / ((far - near) * W)
        return -wp.float64(wp.float32(zr))
    if code == 2:
        return wp.floor(zw * wp.float64(UNORM24) + wp.float64(0.5))
    if code == 3:
        return zw
    return wp.float64(wp.float32(W))


@wp.func
def decode_depth(code: int, q: wp.float64, near: wp.float64, far: wp.float64) -> wp.float64:
    """View depth of a stored z-buffer value (inverse of encode_depth)."""
    if code == 1:
        return near * far / (-q * (far - near) + near)
    if code == 4:
        return q
    zw = q
    if code == 2:
        zw = q / wp.float64(UNORM24)
    return far * near / (far - zw * (far - near))


def decode_np(code: int, q, near: float, far: float):
    """numpy twin of decode_depth (host side: tests, the low-level API)."""
    import numpy as np

    q = np.asarray(q, np.float64)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if code == 1:
            return near * far / (-q * (far - near) + near)
        if code == 4:
            return q
        zw = q / UNORM24 if code == 2 else q
        return far * near / (far - zw * (far - near))
