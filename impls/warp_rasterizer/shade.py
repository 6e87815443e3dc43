"""Shade stage: one thread per pixel of a row band reads the visibility buffer, rebuilds the
surface point from the stored barycentric weights (world position, shading normal, uv, colour)
and evaluates the shared Whitted model: Lambert / normalized Phong from delta lights with shadow
maps as visibility, mirrors from planar reflections or cube maps, albedo in unlit scenes.

Spheres are tessellated, but their normal (and uv) are the analytic ones at the direction of the
interpolated point from the centre. The kernel is specialised (``wp.static``) on the scene's
features and on the pass: ``main`` (writes the AOVs, looks mirrors up), ``planar`` (a reflected
pass: the view direction is mirrored back), ``aux`` (cube-map faces: mirrors are black).
"""
from __future__ import annotations

from functools import lru_cache

import warp as wp

from .interpolate import decode_depth
from .reflections import Mirrors, cube_lookup, cube_request
from .shadow_map import Lights, shadow_visibility

INV_PI = 0.3183098861837907


@wp.struct
class Geometry:
    pos: wp.array(dtype=wp.vec3)
    nrm: wp.array(dtype=wp.vec3)
    uv: wp.array(dtype=wp.vec2)
    col: wp.array(dtype=wp.vec3)
    tri: wp.array(dtype=wp.vec3i)
    tri_shape: wp.array(dtype=wp.int32)
    tri_prim: wp.array(dtype=wp.int32)
    tri_fn: wp.array(dtype=wp.vec3)
    shape_kind: wp.array(dtype=wp.int32)    # 0 flat mesh, 1 smooth mesh, 2 tessellated sphere
    shape_mat: wp.array(dtype=wp.int32)
    shape_center: wp.array(dtype=wp.vec3)
    shape_mirror: wp.array(dtype=wp.int32)  # mirror index, -1 if not a mirror


@wp.struct
class Materials:
    kind: wp.array(dtype=wp.int32)     # 0 diffuse, 1 phong, 2 mirror
    kd: wp.array(dtype=wp.vec3)        # albedo / kd constant (checker: color0)
    ks: wp.array(dtype=wp.vec3)
    exponent: wp.array(dtype=wp.float32)
    tint: wp.array(dtype=wp.vec3)
    tex: wp.array(dtype=wp.int32)      # 0 constant, 1 checker, 2 image, 3 vertex colours
    c1: wp.array(dtype=wp.vec3)        # checker color1
    scale: wp.array(dtype=wp.float32)  # checker scale
    img: wp.array(dtype=wp.vec3i)      # image: texel offset, width, height
    texels: wp.array(dtype=wp.vec3)


@wp.func
def sphere_uv(d: wp.vec3) -> wp.vec2:
    u = wp.atan2(d[1], d[0]) * (0.5 * float(INV_PI))
    if u < 0.0:
        u = u + 1.0
    v = wp.acos(wp.clamp(d[2], -1.0, 1.0)) * float(INV_PI)
    return wp.vec2(u, v)


@wp.func
def image_lookup(mats: Materials, m: int, uv: wp.vec2) -> wp.vec3:
    im = mats.img[m]
    w = im[1]
    h = im[2]
    x = uv[0] * float(w) - 0.5
    y = uv[1] * float(h) - 0.5
    fx0 = wp.floor(x)
    fy0 = wp.floor(y)
    fx = x - fx0
    fy = y - fy0
    x0 = int(fx0) % w
    y0 = int(fy0) % h
    if x0 < 0:
        x0 += w
    if y0 < 0:
        y0 += h
    x1 = (x0 + 1) % w
    y1 = (y0 + 1) % h
    o = im[0]
    top = (1.0 - fx) * mats.texels[o + y0 * w + x0] + fx * mats.texels[o + y0 * w + x1]
    bot = (1.0 - fx) * mats.texels[o + y1 * w + x0] + fx * mats.texels[o + y1 * w + x1]
    return (1.0 - fy) * top + fy * bot


@wp.func
def checker(mats: Materials, m: int, uv: wp.vec2) -> wp.vec3:
    s = mats.scale[m]
    a = uv[0] * s
    b = uv[1] * s
    if ((a - wp.floor(a)) > 0.5) == ((b - wp.floor(b)) > 0.5):
        return mats.kd[m]
    return mats.c1[m]


@lru_cache(maxsize=None)
def surface_func(UVS: bool, SMOOTH: bool, SPHERES: bool):
    """The surface point of a visibility-buffer sample: (position, normal, uv, shape)."""

    @wp.func
    def surface(geo: Geometry, t: int, b: wp.vec2):
        iv = geo.tri[t]
        w0 = 1.0 - b[0] - b[1]
        p = w0 * geo.pos[iv[0]] + b[0] * geo.pos[iv[1]] + b[1] * geo.pos[iv[2]]
        s = geo.tri_shape[t]
        kind = geo.shape_kind[s]
        n = geo.tri_fn[t]
        uv = wp.vec2()
        if wp.static(UVS):
            uv = w0 * geo.uv[iv[0]] + b[0] * geo.uv[iv[1]] + b[1] * geo.uv[iv[2]]
        if wp.static(SMOOTH):
            if kind == 1:
                n = wp.normalize(w0 * geo.nrm[iv[0]] + b[0] * geo.nrm[iv[1]] + b[1] * geo.nrm[iv[2]])
        if wp.static(SPHERES):
            if kind == 2:
                n = wp.normalize(p - geo.shape_center[s])
                uv = sphere_uv(n)
        return p, n, uv, s

    return surface


@lru_cache(maxsize=None)
def shade_kernel(features: frozenset, mode: str, affine: bool, depth_code: int, per_sample: bool):
    """Shading kernel for a scene's features and a pass mode ('main', 'planar', 'aux')."""
    LIGHTS = "direct_light" in features
    SHADOWS = "shadow_map" in features          # the renderer adds it when maps are rendered
    PHONG = "phong" in features
    MIRRORS = "mirror" in features and mode == "main" and "mirror_lookup" in features
    CHECKER = "checker" in features
    IMAGE = "image_texture" in features
    VCOLOR = "vertex_colors" in features
    SMOOTH = "smooth_normals" in features
    SPHERES = "spheres" in features
    UVS = CHECKER or IMAGE
    MAIN = mode == "main"
    PLANAR = mode == "planar"

    surface = surface_func(UVS, SMOOTH, SPHERES)

    @wp.func
    def radiance(geo: Geometry, mats: Materials, lights: Lights, mirrors: Mirrors, t: int,
                 b: wp.vec2, idx: int, eye: wp.vec3, plane: wp.vec4) -> wp.vec3:
        if t < 0:
            return wp.vec3(0.0)
        p, n, uv, s = surface(geo, t, b)
        wo = wp.normalize(eye - p)
        if wp.static(PLANAR):
            # the point is seen through the mirror: view direction of its mirror image, reflected
            pn = wp.vec3(plane[0], plane[1], plane[2])
            pm = p - 2.0 * (wp.dot(pn, p) - plane[3]) * pn
            wm = wp.normalize(eye - pm)
            wo = wm - 2.0 * wp.dot(wm, pn) * pn
        if wp.dot(n, wo) < 0.0:
            n = -n
        m = geo.shape_mat[s]
        mk = mats.kind[m]
        if mk == 2:
            out = wp.vec3(0.0)
            if wp.static(MIRRORS):
                mi = geo.shape_mirror[s]
                kind = mirrors.kind[mi]
                if kind == 1:
                    out = wp.cw_mul(mats.tint[m], mirrors.planar_rgb[mirrors.slot[mi] * mirrors.npix + idx])
                if kind == 2:
                    d = -wo
                    r = d - 2.0 * wp.dot(d, n) * n
                    out = wp.cw_mul(mats.tint[m], cube_lookup(mirrors, mirrors.slot[mi], r))
            return out
        alb = mats.kd[m]
        tex = mats.tex[m]
        if wp.static(CHECKER):
            if tex == 1:
                alb = checker(mats, m, uv)
        if wp.static(IMAGE):
            if tex == 2:
                alb = image_lookup(mats, m, uv)
        if wp.static(VCOLOR):
            if tex == 3:
                iv = geo.tri[t]
                alb = (1.0 - b[0] - b[1]) * geo.col[iv[0]] + b[0] * geo.col[iv[1]] + b[1] * geo.col[iv[2]]
        if wp.static(not LIGHTS):
            return alb
        L = wp.vec3(0.0)
        for li in range(lights.count):
            wi = wp.vec3(0.0)
            E = wp.vec3(0.0)
            if lights.kind[li] == 0:
                dv = lights.pos[li] - p
                r2 = wp.dot(dv, dv)
                wi = dv / wp.sqrt(r2)
                E = lights.value[li] / r2
            else:
                wi = -lights.pos[li]
                E = lights.value[li]
            c = wp.dot(n, wi)
            if c <= 0.0:
                continue
            V = float(1.0)
            if wp.static(SHADOWS):
                if lights.face0[li] >= 0:
                    V = shadow_visibility(lights, li, p, n, c)
            f = alb * float(INV_PI)
            if wp.static(PHONG):
                if mk == 1:
                    e = mats.exponent[m]
                    rr = 2.0 * c * n - wi
                    f = f + mats.ks[m] * ((e + 2.0) * 0.5 * float(INV_PI) * wp.pow(wp.max(wp.dot(rr, wo), 0.0), e))
            L = L + wp.cw_mul(f, E) * (c * V)
        return L

    @wp.kernel(enable_backward=False, module="unique")
    def shade(geo: Geometry, mats: Materials, lights: Lights, mirrors: Mirrors,
              zbuf: wp.array(dtype=wp.float64), tbuf: wp.array(dtype=wp.int32),
              bbuf: wp.array(dtype=wp.vec2), clip: wp.array(dtype=wp.vec4),
              S: int, spp: int, aov_slot: int, width: int, y0: int, eye: wp.vec3, plane: wp.vec4,
              near: wp.float64, far: wp.float64,
              rgb: wp.array(dtype=wp.vec3), srgb: wp.array(dtype=wp.vec3),
              depth: wp.array(dtype=wp.float32), normal: wp.array(dtype=wp.vec3),
              prim: wp.array(dtype=wp.int32), mask: wp.array(dtype=wp.int32), mask0: int):
        tid = wp.tid()
        pix = y0 * width + tid
        if wp.static(mode == "aux"):
            if mask[mask0 + pix] == 0:
                return  # a cube-map texel no lookup of this frame reads
        acc = wp.vec3(0.0)
        for k in range(spp):
            idx = pix * S + k
            L = radiance(geo, mats, lights, mirrors, tbuf[idx], bbuf[idx], idx, eye, plane)
            if wp.static(per_sample):
                srgb[idx] = L
            acc = acc + L
        rgb[pix] = acc / float(spp)
        if wp.static(MAIN):
            idx = pix * S + aov_slot
            t = tbuf[idx]
            if t < 0:
                depth[pix] = wp.inf
                normal[pix] = wp.vec3(0.0)
                prim[pix] = -1
            else:
                b = bbuf[idx]
                p, n, uv, s = surface(geo, t, b)
                normal[pix] = n
                prim[pix] = geo.tri_prim[t]
                if wp.static(affine):
                    iv = geo.tri[t]
                    depth[pix] = (1.0 - b[0] - b[1]) * clip[iv[0]][3] + b[0] * clip[iv[1]][3] + b[1] * clip[iv[2]][3]
                else:
                    depth[pix] = wp.float32(decode_depth(depth_code, zbuf[idx], near, far))

    return shade


@lru_cache(maxsize=None)
def mirror_request_kernel(features: frozenset):
    """Per main-view sample on a cube-mapped mirror, mark the cube-map texels its lookup reads
    (Mirrors.cube_mask): the cube-map passes shade only those. The reflected direction is the
    one ``radiance`` computes."""
    surface = surface_func("checker" in features or "image_texture" in features,
                           "smooth_normals" in features, "spheres" in features)

    @wp.kernel(enable_backward=False, module="unique")
    def mirror_requests(geo: Geometry, mats: Materials, mirrors: Mirrors,
                        tbuf: wp.array(dtype=wp.int32), bbuf: wp.array(dtype=wp.vec2), S: int,
                        spp: int, width: int, y0: int, eye: wp.vec3):
        tid = wp.tid()
        pix = y0 * width + tid
        for k in range(spp):
            idx = pix * S + k
            t = tbuf[idx]
            if t < 0:
                continue
            p, n, uv, s = surface(geo, t, bbuf[idx])
            if mats.kind[geo.shape_mat[s]] != 2:
                continue
            mi = geo.shape_mirror[s]
            if mirrors.kind[mi] != 2:
                continue
            wo = wp.normalize(eye - p)
            if wp.dot(n, wo) < 0.0:
                n = -n
            d = -wo
            cube_request(mirrors, mirrors.slot[mi], d - 2.0 * wp.dot(d, n) * n)

    return mirror_requests
