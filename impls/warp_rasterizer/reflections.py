"""Mirrors, the rasterizer's way.

* planar mirror (a planar mesh): the scene is rendered again with every vertex reflected across
  the mirror's plane (same camera, same samples), keeping only fragments on the camera's side of
  the plane (a user clip plane). The reflected ray of a primary sample on the mirror passes
  through the same sample of that render, so the result is exact up to resolution and sampling;
  the shading of those fragments uses the un-reflected point and the mirrored view direction.
* curved mirror (a sphere or a non-planar mesh): an environment cube map (6 x cube_map_size^2,
  1 sample per texel) rendered from the mirror's centre without the mirror itself, looked up
  bilinearly (per face, clamped) in the reflected direction. It ignores parallax: the error
  grows with the mirror's size relative to the distance of what it reflects. That is the point.

Only one level is rasterized: a mirror seen inside a reflection renders black.
"""
from __future__ import annotations

import numpy as np
import warp as wp


MIRROR_BLACK, MIRROR_PLANAR, MIRROR_CUBE = 0, 1, 2  # Mirrors.kind: how a mirror is drawn


@wp.struct
class Mirrors:
    kind: wp.array(dtype=wp.int32)        # per mirror: MIRROR_BLACK | MIRROR_PLANAR | MIRROR_CUBE
    slot: wp.array(dtype=wp.int32)        # planar buffer or cube-map index
    npix: int                             # samples per planar buffer (H * W * S)
    planar_rgb: wp.array(dtype=wp.vec3)   # planar buffers, per sample of the main view
    cube_rgb: wp.array(dtype=wp.vec3)     # cube maps, 6 faces of size * size each
    cube_mat: wp.array(dtype=wp.mat44)    # world -> clip per face
    cube_center: wp.array(dtype=wp.vec3)
    cube_size: int
    cube_mask: wp.array(dtype=wp.int32)   # per texel: 1 when a lookup of this frame reads it
    cube_zbuf: wp.array(dtype=wp.float64) # the faces' visibility buffers (cleared where marked)
    cube_tbuf: wp.array(dtype=wp.int32)


def mirror_plane(mesh) -> tuple[np.ndarray, float]:
    """(unit normal, d) of a planar mesh's plane dot(n, x) = d."""
    fn = mesh.face_normals()
    n = fn[np.argmax(np.linalg.norm(fn, axis=1))]
    return n, float(n @ mesh.positions.mean(axis=0))


def mirror_centre(shape) -> tuple[np.ndarray, float]:
    """(centre, radius) a cube map is rendered from: a sphere's centre, or a mesh's bbox centre."""
    if hasattr(shape, "radius"):
        return np.asarray(shape.center, np.float64), float(shape.radius)
    lo, hi = shape.bounds()
    return 0.5 * (lo + hi), 0.5 * float(np.linalg.norm(hi - lo))


@wp.func
def cube_texel(m: Mirrors, slot: int, r: wp.vec3):
    """Where direction r is read: (first texel of its face, x, y of the bilinear footprint's
    top-left texel (unclamped), fx, fy)."""
    ax = int(0)
    if wp.abs(r[1]) > wp.abs(r[0]):
        ax = 1
    if wp.abs(r[2]) > wp.abs(r[ax]):
        ax = 2
    face = 2 * ax
    if r[ax] < 0.0:
        face = face + 1
    q = m.cube_center[slot] + r
    c = wp.mul(m.cube_mat[slot * 6 + face], wp.vec4(q[0], q[1], q[2], 1.0))
    size = m.cube_size
    fs = float(size)
    tx = (c[0] / c[3] * 0.5 + 0.5) * fs - 0.5
    ty = (0.5 - 0.5 * c[1] / c[3]) * fs - 0.5
    x0 = int(wp.floor(tx))
    y0 = int(wp.floor(ty))
    fx = tx - float(x0)
    fy = ty - float(y0)
    base = (slot * 6 + face) * size * size
    return base, x0, y0, fx, fy


@wp.func
def cube_lookup(m: Mirrors, slot: int, r: wp.vec3) -> wp.vec3:
    base, x0, y0, fx, fy = cube_texel(m, slot, r)
    size = m.cube_size
    xa = wp.clamp(x0, 0, size - 1)
    xb = wp.clamp(x0 + 1, 0, size - 1)
    ya = wp.clamp(y0, 0, size - 1)
    yb = wp.clamp(y0 + 1, 0, size - 1)
    top = (1.0 - fx) * m.cube_rgb[base + ya * size + xa] + fx * m.cube_rgb[base + ya * size + xb]
    bot = (1.0 - fx) * m.cube_rgb[base + yb * size + xa] + fx * m.cube_rgb[base + yb * size + xb]
    return (1.0 - fy) * top + fy * bot


@wp.func
def cube_request(m: Mirrors, slot: int, r: wp.vec3):
    """Mark the texels cube_lookup(m, slot, r) reads (and one around, for safety) as needed."""
    base, x0, y0, fx, fy = cube_texel(m, slot, r)
    size = m.cube_size
    for dy in range(-1, 3):
        for dx in range(-1, 3):
            X = wp.clamp(x0 + dx, 0, size - 1)
            Y = wp.clamp(y0 + dy, 0, size - 1)
            i = base + Y * size + X
            if m.cube_mask[i] == 0:
                # first mark this frame: clear the texel (benign race: same values written)
                m.cube_mask[i] = 1
                m.cube_zbuf[i] = wp.float64(1.0e300)  # raster.FAR
                m.cube_tbuf[i] = -1
