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
was kept in before). Per frame only the texels a lookup reads are rasterised, so a map costs in
proportion to the texels read, whatever its resolution: the request kernel
(``shade.shadow_request_kernel``) runs :func:`shadow_lookup` -- the lookup's own arithmetic --
for every sample that will be shaded, keeps its result (:func:`shadow_depth`: shading then
only tests it, :func:`shadow_test`, so both read the same texels and no margin is needed) and
marks its ``pcf x pcf`` texels with the frame's stamp, clearing their depth;
``raster.shadow_kernel`` then skips rows of tiles, tiles, texel rows of a tile (``row_mark``)
and texels without this frame's stamp. Stamps instead of flags:
nothing has to be cleared per frame. The renderer also keeps one rectangle per face around the
marked texels for binning and row bands (a face nobody reads is skipped), and a point whose
texel is undefined marks its whole face. Dense reads (``texel_level`` 0) keep only the
rectangles, requested by runs of one triangle along rows from the runs' ends
(:func:`shadow_request_run`, ``shade.shadow_request_rows``). The result equals a full map.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
import warp as wp

from rastray.impls.warp_common import F32
from rastray.impls.warp_common.materials import POINT, lights_struct

from .vertex import CUBE_FACES, cube_face_matrices, look_at, orthographic

Lights = lights_struct(F32)  # the shared light table (rastray.impls.warp_common.materials)
TILE = wp.constant(8)  # texels per side of a shadow-map tile (the raster skips tiles nobody reads)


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
    # what this frame reads (issue 14): marks hold the frame's stamp, so nothing is cleared
    stamp: wp.array(dtype=wp.int32)       # [0]: this frame's stamp (the host counts frames)
    texel_mark: wp.array(dtype=wp.int32)  # per texel: read this frame (its depth then cleared)
    tile_mark: wp.array(dtype=wp.int32)   # per TILE x TILE tile of a face: holds a marked texel
    row_mark: wp.array(dtype=wp.int32)    # per texel row and tile column: holds a marked texel
    face_full: wp.array(dtype=wp.int32)   # per face: every texel may be read (the host clears it)
    tiles: int                            # tiles per face side: ceil(sm_size / TILE)
    texel_level: int                      # 1: texel marks; 0: a rectangle per face (dense reads)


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
def cube_face(d: wp.vec3) -> int:
    """The cube face of direction d: 2 * its major axis (the first of equal ones), + 1 where
    that component is negative. Written with selects, not branches (they mispredict along a
    face's edge; with a fixed face the ant's shading was 20% faster) nor ``d[ax]`` (an indexed
    vector goes through memory): the same face."""
    a0 = wp.abs(d[0])
    a1 = wp.abs(d[1])
    c1 = a1 > a0
    m = wp.where(c1, a1, a0)
    dm = wp.where(c1, d[1], d[0])
    ax = wp.where(c1, 2, 0)
    c2 = wp.abs(d[2]) > m
    ax = wp.where(c2, 4, ax)
    dm = wp.where(c2, d[2], dm)
    return ax + wp.where(dm < 0.0, 1, 0)


@wp.func
def shadow_face(lights: Lights, maps: ShadowMaps, li: int, p0: wp.vec3) -> int:
    """The map face a point is looked up in (point lights: the major axis of p - light)."""
    face = maps.face0[li]
    if lights.kind[li] == POINT:
        face = face + cube_face(p0 - lights.position[li])
    return face


@wp.func
def shadow_lookup(lights: Lights, maps: ShadowMaps, li: int, p0: wp.vec3, n: wp.vec3,
                  cos_theta: float):
    """Where the lookup of p0 (normal n, facing the light) reads: (face, offset point p, its
    clip position, texel coordinates tx, ty, depth bias). Shared by the lookup and the request
    that marks what it reads, so both agree on the texel."""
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
    fs = float(maps.sm_size)
    tx = (c[0] / c[3] * 0.5 + 0.5) * fs
    ty = (0.5 - 0.5 * c[1] / c[3]) * fs
    return face, p, c, tx, ty, bias


@wp.func
def shadow_depth(lights: Lights, maps: ShadowMaps, li: int, face: int, p: wp.vec3, tx: float,
                 ty: float, bias: float) -> wp.vec4:
    """What a lookup tests, from shadow_lookup's output: (biased depth D - b, face, ix, iy),
    (ix, iy) the first texel of its pcf x pcf footprint (before clamping). The requests store
    it per sample and light, so shading does not redo the lookup (``shadow_test``)."""
    pcf = maps.pcf
    D = wp.dot(p - maps.sm_eye[face], maps.sm_fwd[face])
    if lights.kind[li] == POINT:
        D = wp.length(p - lights.position[li])
    ix = int(wp.floor(tx)) - pcf / 2
    iy = int(wp.floor(ty)) - pcf / 2
    return wp.vec4(D - bias, float(face), float(ix), float(iy))


@wp.func
def pcf_fraction(maps: ShadowMaps, base: int, ix: int, iy: int, Db: float, pcf: int) -> float:
    """The fraction of the pcf x pcf texels from (ix, iy) (clamped to the face whose texels
    start at ``base``) whose stored depth is >= Db: lit."""
    size = maps.sm_size
    lit = float(0.0)
    for dy in range(pcf):
        for dx in range(pcf):
            X = wp.clamp(ix + dx, 0, size - 1)
            Y = wp.clamp(iy + dy, 0, size - 1)
            if Db <= maps.sm_depth[base + Y * size + X]:
                lit += 1.0
    return lit / float(pcf * pcf)


@wp.func
def shadow_test(maps: ShadowMaps, look: wp.vec4) -> float:
    """The fraction of the pcf x pcf texels (clamped to the face) at which a lookup
    (``shadow_depth``) is lit."""
    size = maps.sm_size
    return pcf_fraction(maps, int(look[1]) * size * size, int(look[2]), int(look[3]), look[0], maps.pcf)


@wp.func
def shadow_visibility(lights: Lights, maps: ShadowMaps, li: int, p0: wp.vec3, n: wp.vec3,
                      cos_theta: float) -> float:
    # shadow_test(shadow_depth(...)) written out: as two calls (a vec4 round trip, the maps
    # struct passed twice) a lit pixel's shading took 8% longer (the ant at 512^2)
    face, p, c, tx, ty, bias = shadow_lookup(lights, maps, li, p0, n, cos_theta)
    size = maps.sm_size
    pcf = maps.pcf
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


@lru_cache(maxsize=None)
def visibility_func(point: bool | None, pcf: int | None):
    """``shadow_visibility`` specialised (``wp.static``) on the scene's light kinds (``point``:
    True only point lights, False only directional ones, None both) and the PCF width (None:
    read ``maps.pcf``): the same arithmetic, less of it (the other light kind's branches and
    depth, the PCF loop's bounds, the average over one texel: lit / 1 is lit)."""
    PCF = pcf

    @wp.func
    def face_of(lights: Lights, maps: ShadowMaps, li: int, p0: wp.vec3) -> int:
        face = maps.face0[li]
        is_point = True
        if wp.static(point is None):
            is_point = lights.kind[li] == POINT
        if wp.static(point is not False):
            if is_point:
                face = face + cube_face(p0 - lights.position[li])
        return face

    @wp.func
    def visibility(lights: Lights, maps: ShadowMaps, li: int, p0: wp.vec3, n: wp.vec3,
                   cos_theta: float) -> float:
        is_point = wp.static(point is True)
        if wp.static(point is None):
            is_point = lights.kind[li] == POINT
        face = face_of(lights, maps, li, p0)
        # shadow_lookup
        texel = maps.sm_texel[face]
        if wp.static(point is not False):
            if is_point:
                texel = texel * wp.dot(p0 - maps.sm_eye[face], maps.sm_fwd[face])
        cs = wp.max(cos_theta, 1.0e-4)
        tan_t = wp.min(wp.sqrt(wp.max(1.0 - cs * cs, 0.0)) / cs, 10.0)
        pcf = maps.pcf
        if wp.static(PCF is not None):
            pcf = wp.static(PCF)
        scale = maps.bias * texel * float(pcf + 1) * 0.5
        p = p0 + n * scale
        bias = scale * (1.0 + tan_t)
        c = wp.mul(maps.sm_mat[face], wp.vec4(p[0], p[1], p[2], 1.0))
        size = maps.sm_size
        fs = float(size)
        tx = (c[0] / c[3] * 0.5 + 0.5) * fs
        ty = (0.5 - 0.5 * c[1] / c[3]) * fs
        # the test (shadow_visibility)
        D = float(0.0)
        if wp.static(point is True):
            D = wp.length(p - lights.position[li])
        elif wp.static(point is False):
            D = wp.dot(p - maps.sm_eye[face], maps.sm_fwd[face])
        else:
            D = wp.dot(p - maps.sm_eye[face], maps.sm_fwd[face])
            if is_point:
                D = wp.length(p - lights.position[li])
        ix = int(wp.floor(tx)) - pcf / 2
        iy = int(wp.floor(ty)) - pcf / 2
        base = face * size * size
        Db = D - bias
        lit = float(0.0)
        if wp.static(PCF == 1):
            X = wp.clamp(ix, 0, size - 1)
            Y = wp.clamp(iy, 0, size - 1)
            if Db <= maps.sm_depth[base + Y * size + X]:
                lit = 1.0
        else:
            lit = pcf_fraction(maps, base, ix, iy, Db, pcf)
        return lit

    return visibility


@wp.func
def mark_rect(maps: ShadowMaps, face: int, r: wp.vec4i, slot: int, nfaces: int,
              rects: wp.array(dtype=wp.vec4i)):
    """Grow this band's rectangle of the face by r, written only when it grows: threads of
    other bands share its cache line (as they share the marks': every mark is read first)."""
    j = slot * nfaces + face
    o = rects[j]
    if r[0] < o[0] or r[1] < o[1] or r[2] > o[2] or r[3] > o[3]:
        rects[j] = wp.vec4i(wp.min(o[0], r[0]), wp.min(o[1], r[1]), wp.max(o[2], r[2]), wp.max(o[3], r[3]))


@wp.func
def shadow_request(lights: Lights, maps: ShadowMaps, li: int, p0: wp.vec3, n: wp.vec3,
                   cos_theta: float, margin: int, slot: int, nfaces: int,
                   rects: wp.array(dtype=wp.vec4i)) -> wp.vec4:
    """Texel marks (``texel_level``): mark the texels the lookup of (p0, n) reads (its pcf x
    pcf footprint grown by ``margin``, clamped as the lookup clamps) with this frame's stamp,
    clear their depth, mark their tile and their row of it, grow the band's rectangle. A point
    whose texel is undefined (behind the face, non-finite) or a margin as large as the map
    marks the whole face (``face_full``). Returns the lookup's ``shadow_depth``."""
    face, p, c, tx, ty, bias = shadow_lookup(lights, maps, li, p0, n, cos_theta)
    size = maps.sm_size
    stamp = maps.stamp[0]
    look = shadow_depth(lights, maps, li, face, p, tx, ty, bias)
    r = wp.vec4i(0, 0, size - 1, size - 1)
    if c[3] > 0.0 and wp.abs(tx) < 1.0e8 and wp.abs(ty) < 1.0e8 and margin < size:
        pcf = maps.pcf
        ix = int(wp.floor(tx)) - pcf / 2
        iy = int(wp.floor(ty)) - pcf / 2
        xa = wp.clamp(ix - margin, 0, size - 1)
        xb = wp.clamp(ix + pcf - 1 + margin, 0, size - 1)
        ya = wp.clamp(iy - margin, 0, size - 1)
        yb = wp.clamp(iy + pcf - 1 + margin, 0, size - 1)
        tiles = maps.tiles
        base = face * size * size
        for Y in range(ya, yb + 1):
            for X in range(xa, xb + 1):
                i = base + Y * size + X
                if maps.texel_mark[i] != stamp:
                    # benign race: bands on other threads write the same values
                    maps.texel_mark[i] = stamp
                    maps.sm_depth[i] = wp.inf
                    maps.tile_mark[(face * tiles + Y / TILE) * tiles + X / TILE] = stamp
                    maps.row_mark[(face * size + Y) * tiles + X / TILE] = stamp
        r = wp.vec4i(xa, ya, xb, yb)
    else:
        maps.face_full[face] = stamp
    mark_rect(maps, face, r, slot, nfaces, rects)
    return look


@wp.func
def shadow_request_rect(lights: Lights, maps: ShadowMaps, li: int, p0: wp.vec3, margin: int,
                        slot: int, nfaces: int, rects: wp.array(dtype=wp.vec4i)):
    """Dense reads (``texel_level`` 0): only the band's rectangle grows, by p0's own texel and
    a ``margin`` that covers the normal offset and the PCF footprint (no normal needed); the
    face is then rasterised whole inside the rectangle. Per sample this is a third of the cost
    of texel marks, which at one sample per few texels no longer pay (measured: the marking
    loop doubled this stage on the ant and box_room at 512^2; and running the whole lookup
    here, kept for shading as texel marks do, made this stage 1.9x slower for a shading 1.6x
    faster: a loss on the ant, 2% on box_room)."""
    face = shadow_face(lights, maps, li, p0)
    size = maps.sm_size
    fs = float(size)
    c = wp.mul(maps.sm_mat[face], wp.vec4(p0[0], p0[1], p0[2], 1.0))
    tx = (c[0] / c[3] * 0.5 + 0.5) * fs
    ty = (0.5 - 0.5 * c[1] / c[3]) * fs
    r = wp.vec4i(0, 0, size - 1, size - 1)  # unsure where: the whole face
    if c[3] > 0.0 and wp.abs(tx) < 1.0e8 and wp.abs(ty) < 1.0e8:
        ix = int(wp.floor(tx))
        iy = int(wp.floor(ty))
        r = wp.vec4i(wp.max(ix - margin, 0), wp.max(iy - margin, 0),
                     wp.min(ix + margin, size - 1), wp.min(iy + margin, size - 1))
    mark_rect(maps, face, r, slot, nfaces, rects)


@wp.func
def face_sure(lights: Lights, li: int, p0: wp.vec3) -> int:
    """1 when p0's face (``shadow_face``) is sure: a directional light's one map, or a point
    light's major axis of p0 - light unique by 1% (every point near p0 picks the same face)."""
    if lights.kind[li] != POINT:
        return 1
    d = p0 - lights.position[li]
    a0 = wp.abs(d[0])
    a1 = wp.abs(d[1])
    a2 = wp.abs(d[2])
    m = wp.max(a0, wp.max(a1, a2)) * 0.99
    k = int(0)
    if a0 > m:
        k += 1
    if a1 > m:
        k += 1
    if a2 > m:
        k += 1
    return int(k == 1)


@wp.func
def shadow_request_run(lights: Lights, maps: ShadowMaps, li: int, pa: wp.vec3, pb: wp.vec3,
                       margin: int, slot: int, nfaces: int, rects: wp.array(dtype=wp.vec4i)) -> int:
    """Dense reads: the rectangle of a run of samples of one triangle along a row (points on
    the segment pa-pb, its end samples) from its two ends: when both ends are surely on one
    face (``face_sure``: a face's cone is convex, so is the segment) in front of it, the
    segment's texels lie between the ends' (a perspective or orthographic map of a segment
    is monotone in x and y), so the ends' box grown by ``margin`` + 1 (the rounding of the
    samples between) holds every sample's ``shadow_request_rect``. Returns 0 (nothing done)
    where that is not sure: the caller requests each sample."""
    fa = shadow_face(lights, maps, li, pa)
    if fa != shadow_face(lights, maps, li, pb):
        return 0
    if face_sure(lights, li, pa) == 0 or face_sure(lights, li, pb) == 0:
        return 0
    size = maps.sm_size
    fs = float(size)
    ca = wp.mul(maps.sm_mat[fa], wp.vec4(pa[0], pa[1], pa[2], 1.0))
    cb = wp.mul(maps.sm_mat[fa], wp.vec4(pb[0], pb[1], pb[2], 1.0))
    if ca[3] <= 0.0 or cb[3] <= 0.0:
        return 0
    txa = (ca[0] / ca[3] * 0.5 + 0.5) * fs
    tya = (0.5 - 0.5 * ca[1] / ca[3]) * fs
    txb = (cb[0] / cb[3] * 0.5 + 0.5) * fs
    tyb = (0.5 - 0.5 * cb[1] / cb[3]) * fs
    if wp.abs(txa) >= 1.0e7 or wp.abs(tya) >= 1.0e7 or wp.abs(txb) >= 1.0e7 or wp.abs(tyb) >= 1.0e7:
        return 0
    m = margin + 1
    ixa = int(wp.floor(txa))
    iya = int(wp.floor(tya))
    ixb = int(wp.floor(txb))
    iyb = int(wp.floor(tyb))
    r = wp.vec4i(wp.max(wp.min(ixa, ixb) - m, 0), wp.max(wp.min(iya, iyb) - m, 0),
                 wp.min(wp.max(ixa, ixb) + m, size - 1), wp.min(wp.max(iya, iyb) + m, size - 1))
    mark_rect(maps, fa, r, slot, nfaces, rects)
    return 1


@wp.kernel(enable_backward=False)
def tile_lists(tile_mark: wp.array(dtype=wp.int32), stamp: wp.array(dtype=wp.int32), tiles: int,
               tile_list: wp.array(dtype=wp.int32), tile_count: wp.array(dtype=wp.int32)):
    """Per row of tiles of one face, the columns of its tiles marked this frame, in order (the
    shadow raster walks these instead of every tile of a triangle's row)."""
    ty = wp.tid()
    st = stamp[0]
    n = int(0)
    for tx in range(tiles):
        if tile_mark[ty * tiles + tx] == st:
            tile_list[ty * tiles + n] = tx
            n += 1
    tile_count[ty] = n
