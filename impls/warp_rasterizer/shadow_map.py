"""Shadow mapping: depth maps rendered from each light, looked up per shaded point.

* directional light: one orthographic map whose box bounds the whole scene, seen along the
  light's direction; stored depth = distance along that direction from the box's eye;
* point light: a cube of six 90-degree perspective faces at the light (the face is picked by the
  major axis of p - light); stored depth = distance to the light, so the slope term below is the
  angle to the light ray on every face.

With ``b = shadow_bias * footprint * (pcf + 1) / 2`` (``footprint`` the world size of one texel
at p, so ``shadow_bias`` is in texels), the lookup point is p moved by b along the normal
(normal offset: fixes acne and concave corners), and it is lit by a texel when
``depth(p') - b (1 + min(tan theta, 10)) <= stored`` (constant + slope-scaled bias). Both shrink
with the texel, so the shadows converge as the map resolution grows. PCF averages the binary test
over ``pcf x pcf`` texels around p's texel (clamped at the map's edges).

Storage: float32 (the format of the stored distance; nothing is lost against the float64 it
was kept in before). Per frame only the texels a lookup can read are rasterised:
``shadow_requests`` grows each shaded point's texel by a margin that covers the normal offset and
the PCF footprint, the renderer merges those into one rectangle per face, and ``raster.
shadow_kernel`` draws inside it (a face nobody reads is skipped), so the result equals a full map.
"""
from __future__ import annotations

import numpy as np
import warp as wp

from rastray.impls.warp_common import F32
from rastray.impls.warp_common.materials import POINT, lights_struct

from .vertex import CUBE_FACES, cube_face_matrices, look_at, orthographic

Lights = lights_struct(F32)  # the shared light table (rastray.impls.warp_common.materials)


@wp.struct
class ShadowMaps:
    """Every light's shadow-map faces (light li's first face is ``face0[li]``)."""
    face0: wp.array(dtype=wp.int32)       # per light: first shadow-map face, -1 without one
    sm_mat: wp.array(dtype=wp.mat44)      # world -> clip per face
    sm_eye: wp.array(dtype=wp.vec3)
    sm_fwd: wp.array(dtype=wp.vec3)
    sm_texel: wp.array(dtype=wp.float32)  # texel footprint: per unit depth (point) or absolute
    sm_size: int
    sm_depth: wp.array(dtype=wp.float32)  # all faces, size * size each (inf: empty)
    bias: float
    pcf: int


def shadow_faces(scene, light, size: int) -> list[dict]:
    """The depth-map views of one light: dicts with matrix, eye, fwd, texel, ortho, near, far."""
    from rastray.scenes import PointLight

    lo, hi = scene.bounds()
    centre = 0.5 * (lo + hi)
    radius = float(np.linalg.norm(hi - lo)) * 0.5 + 1e-6
    if isinstance(light, PointLight):
        lp = np.asarray(light.position, np.float64)
        far = float(np.linalg.norm(lp - centre)) + 2.0 * radius
        near = max(far * 1e-5, 1e-4)
        mats = cube_face_matrices(lp, near, far)
        return [dict(matrix=m, eye=lp, fwd=np.asarray(f, np.float64), texel=2.0 / size, ortho=0,
                     near=near, far=far) for m, (f, _) in zip(mats, CUBE_FACES)]
    d = np.asarray(light.direction, np.float64)
    eye = centre - d * (2.0 * radius)
    up = (0.0, 1.0, 0.0) if abs(d[1]) < 0.9 else (1.0, 0.0, 0.0)
    near, far = radius * 0.5, radius * 3.5
    m = orthographic(radius, radius, near, far) @ look_at(eye, centre, up)
    return [dict(matrix=m, eye=eye, fwd=d, texel=2.0 * radius / size, ortho=1, near=near, far=far)]


@wp.func
def shadow_face(lights: Lights, maps: ShadowMaps, li: int, p0: wp.vec3) -> int:
    """The map face a point is looked up in (point lights: the major axis of p - light)."""
    face = maps.face0[li]
    if lights.kind[li] == POINT:
        d = p0 - lights.position[li]
        ax = int(0)
        if wp.abs(d[1]) > wp.abs(d[0]):
            ax = 1
        if wp.abs(d[2]) > wp.abs(d[ax]):
            ax = 2
        face = face + 2 * ax
        if d[ax] < 0.0:
            face = face + 1
    return face


@wp.func
def shadow_visibility(lights: Lights, maps: ShadowMaps, li: int, p0: wp.vec3, n: wp.vec3,
                      cos_theta: float) -> float:
    face = shadow_face(lights, maps, li, p0)
    # world size of a texel at p (perspective faces: grows with depth)
    texel = maps.sm_texel[face]
    if lights.kind[li] == POINT:
        texel = texel * wp.dot(p0 - maps.sm_eye[face], maps.sm_fwd[face])
    cs = wp.max(cos_theta, 1.0e-4)
    tan_t = wp.min(wp.sqrt(wp.max(1.0 - cs * cs, 0.0)) / cs, 10.0)
    pcf = maps.pcf
    scale = maps.bias * texel * float(pcf + 1) * 0.5
    # normal offset (one bias footprint along the normal), then a constant + slope depth bias
    p = p0 + n * scale
    bias = scale * (1.0 + tan_t)
    c = wp.mul(maps.sm_mat[face], wp.vec4(p[0], p[1], p[2], 1.0))
    size = maps.sm_size
    fs = float(size)
    tx = (c[0] / c[3] * 0.5 + 0.5) * fs
    ty = (0.5 - 0.5 * c[1] / c[3]) * fs
    D = wp.dot(p - maps.sm_eye[face], maps.sm_fwd[face])
    if lights.kind[li] == POINT:
        D = wp.length(p - lights.position[li])
    ix = int(wp.floor(tx)) - pcf / 2
    iy = int(wp.floor(ty)) - pcf / 2
    lit = float(0.0)
    base = face * size * size
    Db = D - bias
    for dy in range(pcf):
        for dx in range(pcf):
            X = wp.clamp(ix + dx, 0, size - 1)
            Y = wp.clamp(iy + dy, 0, size - 1)
            if Db <= maps.sm_depth[base + Y * size + X]:
                lit += 1.0
    return lit / float(pcf * pcf)


@wp.kernel(enable_backward=False)
def shadow_requests(lights: Lights, maps: ShadowMaps, tri: wp.array(dtype=wp.vec3i), pos: wp.array(dtype=wp.vec3),
                    tbuf: wp.array(dtype=wp.int32), bbuf: wp.array(dtype=wp.vec2), S: int,
                    spp: int, width: int, y0: int, margin: int, slot: int, nfaces: int,
                    rects: wp.array(dtype=wp.vec4i), mask: wp.array(dtype=wp.int32), mask0: int):
    """Per shaded sample of a row band, the texel rectangle of each light's map face that its
    lookup can read: the texel of the point itself grown by ``margin`` (which covers the normal
    offset and the PCF footprint); cube-map texels only where ``mask`` is set (``mask0`` >= 0).
    One slot per band (launches on different threads never share
    one); the renderer merges the slots and rasterises each face only inside its rectangle."""
    tid = wp.tid()
    pix = y0 * width + tid
    if mask0 >= 0:
        if mask[mask0 + pix] == 0:
            return  # a cube-map texel that is not shaded this frame
    size = maps.sm_size
    fs = float(size)
    for k in range(spp):
        idx = pix * S + k
        t = tbuf[idx]
        if t < 0:
            continue
        b = bbuf[idx]
        iv = tri[t]
        p = (1.0 - b[0] - b[1]) * pos[iv[0]] + b[0] * pos[iv[1]] + b[1] * pos[iv[2]]
        for li in range(lights.count):
            if maps.face0[li] < 0:
                continue
            face = shadow_face(lights, maps, li, p)
            c = wp.mul(maps.sm_mat[face], wp.vec4(p[0], p[1], p[2], 1.0))
            tx = (c[0] / c[3] * 0.5 + 0.5) * fs
            ty = (0.5 - 0.5 * c[1] / c[3]) * fs
            r = wp.vec4i(0, 0, size - 1, size - 1)  # unsure where: the whole face
            if c[3] > 0.0 and wp.abs(tx) < 1.0e8 and wp.abs(ty) < 1.0e8:
                ix = int(wp.floor(tx))
                iy = int(wp.floor(ty))
                r = wp.vec4i(wp.max(ix - margin, 0), wp.max(iy - margin, 0),
                             wp.min(ix + margin, size - 1), wp.min(iy + margin, size - 1))
            j = slot * nfaces + face
            o = rects[j]
            rects[j] = wp.vec4i(wp.min(o[0], r[0]), wp.min(o[1], r[1]), wp.max(o[2], r[2]),
                                wp.max(o[3], r[3]))
