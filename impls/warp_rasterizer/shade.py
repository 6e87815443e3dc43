"""Shade stage: one thread per pixel of a row band reads the visibility buffer, rebuilds the
surface point from the stored barycentric weights (world position, shading normal, uv, colour)
and evaluates the shared Whitted model (materials, textures and the uv rule, BRDFs, light
incidence: ``rastray.impls.warp_common``): Lambert / normalized Phong from delta lights with shadow
maps as visibility, mirrors from planar reflections or cube maps, albedo in unlit scenes.

Spheres are tessellated, but their normal (and uv) are the analytic ones at the direction of the
interpolated point from the centre. The kernel is specialised (``wp.static``) on the scene's
features and on the pass: ``main`` (writes the AOVs, looks mirrors up), ``planar`` (a reflected
pass: the view direction is mirrored back; its planar mirrors read the next level's pass, its
curved ones are black; only the stencil's pixels are shaded), ``aux`` (cube-map faces: mirrors
are black; a thread per texel listed as read this frame, for every face at once).

The main view of an unlit scene of flat meshes without textures, vertex colours or mirrors
at one sample per pixel (``unlit_rows_ok``: its pixels depend on their triangle and stored
depth only) is shaded by ``unlit_rows_kernel`` instead: a thread per row, eight pixels at a
time in clang vector code (``unlit8``), each triangle's lookups made once per run of it.
"""
from __future__ import annotations

from functools import lru_cache

import warp as wp

from rastray.impls.warp_common import F32, shading
from rastray.impls.warp_common.materials import MIRROR, lights_struct, materials_struct

from .interpolate import decode_depth
from .reflections import MIRROR_CUBE, MIRROR_PLANAR, Mirrors, cube_lookup, cube_request
from .shadow_map import (ShadowMaps, shadow_request, shadow_request_rect, shadow_request_run, shadow_test,
                         visibility_func)

# the shared tables (rastray.impls.warp_common), in the rasterizer's precision (float32)
Materials = materials_struct(F32)
Lights = lights_struct(F32)
mesh_uv = shading.mesh_uv(F32)
sphere_uv = shading.sphere_uv(F32)
reflect = shading.reflect(F32)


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
    shape_kind: wp.array(dtype=wp.int32)    # FLAT_MESH | SMOOTH_MESH | SPHERE
    shape_has_uv: wp.array(dtype=wp.int32)  # 1: the mesh has vertex uvs (else uv = barycentrics)
    shape_center: wp.array(dtype=wp.vec3)
    shape_mirror: wp.array(dtype=wp.int32)  # mirror index, -1 if not a mirror


FLAT_MESH, SMOOTH_MESH, SPHERE = 0, 1, 2  # Geometry.shape_kind


@lru_cache(maxsize=None)
def surface_func(UVS: bool, SMOOTH: bool, SPHERES: bool):
    """The surface point of a visibility-buffer sample: (position, normal, uv, shape). uv follows
    the shared rule (warp_common.shading): vertex uvs, else the barycentrics; spheres analytic."""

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
            uv = mesh_uv(geo.uv, iv, geo.shape_has_uv[s], b[0], b[1])
        if wp.static(SMOOTH):
            if kind == SMOOTH_MESH:
                n = wp.normalize(w0 * geo.nrm[iv[0]] + b[0] * geo.nrm[iv[1]] + b[1] * geo.nrm[iv[2]])
        if wp.static(SPHERES):
            if kind == SPHERE:
                n = wp.normalize(p - geo.shape_center[s])
                uv = sphere_uv(n)
        return p, n, uv, s

    return surface


@lru_cache(maxsize=None)
def shade_kernel(features: frozenset, mode: str, affine: bool, depth_code: int, per_sample: bool,
                 looked: bool = False, pcf: int | None = None):
    """Shading kernel for a scene's features and a pass mode ('main', 'planar', 'aux').
    ``looked``: the shadow requests (texel marks) stored each sample's lookups in ``look``
    (``shadow_map.shadow_depth``), so shading only tests them."""
    LIGHTS = "direct_light" in features
    SHADOWS = "shadow_map" in features          # the renderer adds it when maps are rendered
    PHONG = "phong" in features
    MIRRORS = "mirror" in features and mode in ("main", "planar") and "mirror_lookup" in features
    ANY_MIRROR = "mirror" in features
    CHECKER = "checker" in features
    IMAGE = "image_texture" in features
    VCOLOR = "vertex_colors" in features
    SMOOTH = "smooth_normals" in features
    SPHERES = "spheres" in features
    UVS = CHECKER or IMAGE
    MAIN = mode == "main"
    PLANAR = mode == "planar"
    LOOKED = looked and SHADOWS
    # the shadow lookup specialised on the light kinds and the PCF width (same arithmetic)
    POINTS = "point_light" in features
    DIRS = "directional_light" in features
    visibility = visibility_func(None if POINTS == DIRS else POINTS, pcf)

    surface = surface_func(UVS, SMOOTH, SPHERES)
    albedo = shading.albedo(F32, CHECKER, IMAGE, VCOLOR)
    brdf = shading.brdf(F32, PHONG)
    incidence = shading.incidence(F32, True)

    @wp.func
    def radiance(geo: Geometry, mats: Materials, lights: Lights, maps: ShadowMaps, mirrors: Mirrors,
                 t: int, b: wp.vec2, idx: int, eye: wp.vec3, plane: wp.vec4, p: wp.vec3,
                 n: wp.vec3, uv: wp.vec2, s: int, look: wp.array(dtype=wp.vec4), node: int) -> wp.vec3:
        # (p, n, uv, s): surface(geo, t, b), computed by the caller (the AOVs reuse it)
        if t < 0:
            return wp.vec3(0.0)
        wo = wp.normalize(eye - p)
        if wp.static(PLANAR):
            # the point is seen through the mirror: view direction of its mirror image, reflected
            pn = wp.vec3(plane[0], plane[1], plane[2])
            pm = p - 2.0 * (wp.dot(pn, p) - plane[3]) * pn
            wm = wp.normalize(eye - pm)
            wo = wm - 2.0 * wp.dot(wm, pn) * pn
        if wp.dot(n, wo) < 0.0:
            n = -n
        m = s  # the shared material table's row i is shape i (warp_common.materials)
        if wp.static(ANY_MIRROR):  # (a scene without mirrors skips the material-kind load)
            if mats.kind[m] == MIRROR:
                out = wp.vec3(0.0)
                if wp.static(MIRRORS):
                    mi = geo.shape_mirror[s]
                    kind = mirrors.kind[mi]
                    if kind == MIRROR_PLANAR:
                        # the pass of this view's path extended by this mirror, at the same sample
                        pass_k = mirrors.child[node * mirrors.count + mi]
                        if pass_k >= 0:
                            out = wp.cw_mul(mats.tint[m], mirrors.planar_rgb[pass_k * mirrors.npix + idx])
                    if wp.static(MAIN):
                        if kind == MIRROR_CUBE:
                            out = wp.cw_mul(mats.tint[m], cube_lookup(mirrors, mirrors.slot[mi], reflect(-wo, n)))
                return out
        vcol = wp.vec3(0.0)
        if wp.static(VCOLOR):
            iv = geo.tri[t]
            vcol = (1.0 - b[0] - b[1]) * geo.col[iv[0]] + b[0] * geo.col[iv[1]] + b[1] * geo.col[iv[2]]
        alb = albedo(mats, m, uv, vcol)
        if wp.static(not LIGHTS):
            return alb
        L = wp.vec3(0.0)
        for li in range(lights.count):
            wi, E = incidence(lights, li, p)
            c = wp.dot(n, wi)
            if c <= 0.0:
                continue
            V = float(1.0)
            if wp.static(SHADOWS):
                if maps.face0[li] >= 0:
                    if wp.static(LOOKED):
                        # the request computed this lookup (same point, normal, light: the
                        # same values); a sample it did not reach computes its own
                        lk = look[idx * lights.count + li]
                        if lk[1] >= 0.0:
                            V = shadow_test(maps, lk)
                        else:
                            V = visibility(lights, maps, li, p, n, c)
                    else:
                        V = visibility(lights, maps, li, p, n, c)
            f = brdf(mats, m, alb, n, wi, wo)
            L = L + wp.cw_mul(f, E) * (c * V)
        return L

    @wp.kernel(enable_backward=False, module="unique")
    def shade(geo: Geometry, mats: Materials, lights: Lights, maps: ShadowMaps, mirrors: Mirrors,
              zbuf: wp.array(dtype=wp.float64), tbuf: wp.array(dtype=wp.int32),
              bbuf: wp.array(dtype=wp.vec2), clip: wp.array(dtype=wp.vec4),
              S: int, spp: int, aov_slot: int, width: int, y0: int, eye: wp.vec3, plane: wp.vec4,
              near: wp.float64, far: wp.float64,
              rgb: wp.array(dtype=wp.vec3), srgb: wp.array(dtype=wp.vec3),
              depth: wp.array(dtype=wp.float32), normal: wp.array(dtype=wp.vec3),
              prim: wp.array(dtype=wp.int32), mask: wp.array(dtype=wp.int32), mask0: int,
              look: wp.array(dtype=wp.vec4), node: int):
        tid = wp.tid()
        pix = y0 * width + tid
        if wp.static(mode == "aux"):
            # a listed cube-map texel (Mirrors.cube_list: every face of every cube map, the
            # buffers whole), seen from its cube map's centre
            pix = mask[mask0 + tid]
            eye = mirrors.cube_center[pix / (mirrors.cube_size * mirrors.cube_size)]
        if wp.static(mode == "planar"):
            if mask[mask0 + pix] == 0:
                return  # a pixel outside the pass's stencil
        if wp.static(MAIN):
            if spp == 1:
                if tbuf[pix * S] < 0:
                    # an empty pixel: what the loop below gives (radiance 0, the AOVs' miss)
                    # without it (its set-up was most of an empty pixel's 6 ns)
                    rgb[pix] = wp.vec3(0.0)
                    depth[pix] = wp.inf
                    normal[pix] = wp.vec3(0.0)
                    prim[pix] = -1
                    return
        acc = wp.vec3(0.0)
        na = wp.vec3(0.0)  # the AOV sample's surface normal, when it is a shaded sample
        for k in range(spp):
            idx = pix * S + k
            t = tbuf[idx]
            b = bbuf[idx]
            p = wp.vec3(0.0)
            n = wp.vec3(0.0)
            uv = wp.vec2(0.0)
            s = int(0)
            if t >= 0:
                p, n, uv, s = surface(geo, t, b)
            if k == aov_slot:
                na = n
            L = radiance(geo, mats, lights, maps, mirrors, t, b, idx, eye, plane, p, n, uv, s, look, node)
            if wp.static(per_sample):
                srgb[idx] = L
            acc = acc + L
        if spp == 1:
            rgb[pix] = acc  # (acc / 1 exactly, without three divides)
        else:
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
                if aov_slot >= spp:  # the extra centre sample (spp > 1): not shaded above
                    p, n, uv, s = surface(geo, t, b)
                    na = n
                normal[pix] = na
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
                        spp: int, width: int, y0: int, eye: wp.vec3, band: int):
        tid = wp.tid()
        pix = y0 * width + tid
        for k in range(spp):
            idx = pix * S + k
            t = tbuf[idx]
            if t < 0:
                continue
            p, n, uv, s = surface(geo, t, bbuf[idx])
            if mats.kind[s] != MIRROR:
                continue
            mi = geo.shape_mirror[s]
            if mirrors.kind[mi] != MIRROR_CUBE:
                continue
            wo = wp.normalize(eye - p)
            if wp.dot(n, wo) < 0.0:
                n = -n
            cube_request(mirrors, mirrors.slot[mi], reflect(-wo, n), band)

    return mirror_requests


@lru_cache(maxsize=None)
def shadow_request_kernel(features: frozenset, texel_level: bool):
    """Per sample of a row band that will be shaded, mark the shadow-map texels its lookups read
    (``shadow_map.shadow_request``): the surface point and normal are ``radiance``'s, and the
    normal a lookup uses is the one facing the light (``radiance`` flips n toward the viewer and
    looks up only when that n faces the light), so the viewer is not needed. Mirrors do no
    lookup; a planar pass's pixels only where its stencil ``mask`` is set (``mask0`` >= 0), the
    cube maps' texels only as listed (``listed``: thread k takes texel ``mask[mask0 + k]`` of
    the cube maps' whole buffers, ``Mirrors.cube_list``). Without
    ``texel_level`` only a rectangle per face grows (``shadow_map.shadow_request_rect``: no
    normal needed, a margin covers it; the renderer requests those by runs along rows,
    ``shadow_request_rows``, unless ``renderer.ROW_REQUESTS`` is off). With it, each lookup's result
    (``shadow_map.shadow_depth``) is kept in ``look`` (per sample and light; face -1: none),
    and shading tests it instead of redoing the lookup (a third of a lit pixel's shading)."""
    surface = surface_func(False, "smooth_normals" in features, "spheres" in features)
    incidence = shading.incidence(F32, True)

    @wp.kernel(enable_backward=False, module="unique")
    def shadow_requests(geo: Geometry, mats: Materials, lights: Lights, maps: ShadowMaps,
                        tbuf: wp.array(dtype=wp.int32), bbuf: wp.array(dtype=wp.vec2), S: int,
                        spp: int, width: int, y0: int, margin: int, slot: int, nfaces: int,
                        rects: wp.array(dtype=wp.vec4i), mask: wp.array(dtype=wp.int32), mask0: int,
                        look: wp.array(dtype=wp.vec4), listed: int):
        tid = wp.tid()
        pix = y0 * width + tid
        if listed == 1:
            pix = mask[mask0 + tid]  # a listed cube-map texel (Mirrors.cube_list)
        elif mask0 >= 0:
            if mask[mask0 + pix] == 0:
                return  # a pixel outside a planar pass's stencil
        for k in range(spp):
            idx = pix * S + k
            t = tbuf[idx]
            if t < 0:
                continue
            if wp.static(not texel_level):
                iv = geo.tri[t]
                b = bbuf[idx]
                p = (1.0 - b[0] - b[1]) * geo.pos[iv[0]] + b[0] * geo.pos[iv[1]] + b[1] * geo.pos[iv[2]]
                for li in range(lights.count):
                    if maps.face0[li] >= 0:
                        shadow_request_rect(lights, maps, li, p, margin, slot, nfaces, rects)
                continue
            p, n, uv, s = surface(geo, t, bbuf[idx])
            if wp.static("mirror" in features):
                if mats.kind[s] == MIRROR:
                    continue
            for li in range(lights.count):
                lk = wp.vec4(0.0, -1.0, 0.0, 0.0)  # no lookup
                if maps.face0[li] >= 0:
                    wi, E = incidence(lights, li, p)
                    c = wp.dot(n, wi)
                    nl = n
                    if c < 0.0:
                        nl = -n
                        c = wp.dot(nl, wi)
                    if c > 0.0:
                        lk = shadow_request(lights, maps, li, p, nl, c, margin, slot, nfaces, rects)
                look[idx * lights.count + li] = lk

    return shadow_requests


RUN_PIECE = wp.constant(8)  # samples per piece of a run that its ends did not settle


@wp.func
def run_point(geo: Geometry, iv: wp.vec3i, b: wp.vec2) -> wp.vec3:
    """A sample's surface point, as ``shadow_requests`` computes it (rectangle mode)."""
    return (1.0 - b[0] - b[1]) * geo.pos[iv[0]] + b[0] * geo.pos[iv[1]] + b[1] * geo.pos[iv[2]]


@wp.func
def request_run(geo: Geometry, lights: Lights, maps: ShadowMaps, bbuf: wp.array(dtype=wp.vec2),
                t: int, ia: int, ib: int, S: int, margin: int, slot: int, nfaces: int,
                rects: wp.array(dtype=wp.vec4i)):
    """The rectangles of one run (samples ia, ia + S, ..., ib of triangle t along a row):
    from its ends (``shadow_map.shadow_request_run``) or, where that is not sure, per sample
    (``shadow_request_rect``, as ``shadow_requests``)."""
    iv = geo.tri[t]
    pa = run_point(geo, iv, bbuf[ia])
    pb = run_point(geo, iv, bbuf[ib])
    for li in range(lights.count):
        if maps.face0[li] >= 0:
            done = int(0)
            if ib > ia:
                done = shadow_request_run(lights, maps, li, pa, pb, margin, slot, nfaces, rects)
            if done == 0:
                # (a run across faces: by pieces of RUN_PIECE samples, then per sample)
                for c0 in range(ia, ib + 1, RUN_PIECE * S):
                    c1 = wp.min(c0 + (RUN_PIECE - 1) * S, ib)
                    done = 0
                    if c1 > c0:
                        done = shadow_request_run(lights, maps, li, run_point(geo, iv, bbuf[c0]),
                                                  run_point(geo, iv, bbuf[c1]), margin, slot, nfaces, rects)
                    if done == 0:
                        for j in range(c0, c1 + 1, S):
                            shadow_request_rect(lights, maps, li, run_point(geo, iv, bbuf[j]), margin,
                                                slot, nfaces, rects)


@wp.kernel(enable_backward=False)
def shadow_request_rows(geo: Geometry, lights: Lights, maps: ShadowMaps,
                        tbuf: wp.array(dtype=wp.int32), bbuf: wp.array(dtype=wp.vec2), S: int,
                        spp: int, width: int, y0: int, margin: int, slot: int, nfaces: int,
                        rects: wp.array(dtype=wp.vec4i), mask: wp.array(dtype=wp.int32), mask0: int):
    """Rectangle requests (dense reads, ``shadow_request_kernel`` without texel marks) walked
    along rows: a thread per row and sample slot (< spp) of a band splits its samples into
    runs of one triangle (a planar pass's pixels outside its stencil end a run) and requests
    each run from its ends (``request_run``): a sample costs a load and a compare, a run two
    lookups' projections (the ant at 512^2: 215k samples, 4.6k runs)."""
    tid = wp.tid()
    row = tid / spp
    k = tid - row * spp
    base = (y0 + row) * width
    cur = int(-1)
    ia = int(0)
    ib = int(0)
    for x in range(width):
        idx = (base + x) * S + k
        t = tbuf[idx]
        if mask0 >= 0:
            if mask[mask0 + base + x] == 0:
                t = -1
        if t != cur:
            if cur >= 0:
                request_run(geo, lights, maps, bbuf, cur, ia, ib, S, margin, slot, nfaces, rects)
            cur = t
            ia = idx
        ib = idx
    if cur >= 0:
        request_run(geo, lights, maps, bbuf, cur, ia, ib, S, margin, slot, nfaces, rects)


UNLIT_ROW_FEATURES = frozenset(("meshes", "unlit", "visibility"))


def unlit_rows_ok(features: frozenset, mode: str, affine: bool, spp: int) -> bool:
    """Whether ``unlit_rows_kernel`` shades this pass: the main view of an unlit scene of flat
    meshes without textures, vertex colours or mirrors, one sample per pixel, perspective
    weights (a pixel's outputs then depend on its triangle and stored depth only)."""
    return mode == "main" and not affine and spp == 1 and features <= UNLIT_ROW_FEATURES


_UNLIT8 = """#pragma clang fp contract(off)
typedef double vd __attribute__((vector_size(64)));
typedef float vf __attribute__((vector_size(32)));
typedef int vi __attribute__((vector_size(32)));
typedef long long vl __attribute__((vector_size(64)));
typedef bool vbits __attribute__((ext_vector_type(8)));
vi tv;
__builtin_memcpy(&tv, tbuf.data + i, 32);
vi eq = tv == t;
vbits eb = __builtin_convertvector(eq, vbits);
unsigned char bits;
__builtin_memcpy(&bits, &eb, 1);
float ra[24], na[24];
int pa[8];
// the eight stored depths decoded (interpolate.decode_depth's operations)
auto decoded = [&]() -> vf {
    vd q;
    __builtin_memcpy(&q, zbuf.data + i, 64);
    vd r;
    if (code == 1) {
        r = (near * far) / ((-q) * (far - near) + near);
    } else {
        vd zw = q;
        if (code == 2) zw = q / 16777215.0;
        r = (far * near) / (far - zw * (far - near));
    }
    return __builtin_convertvector(r, vf);
};
if (bits == 255) {
    vf d;
    if (t < 0) {
        d = (vf){} + __builtin_inff();
    } else {
        d = decoded();
    }
    for (int l = 0; l < 8; ++l) {
        ra[3 * l] = alb.c[0]; ra[3 * l + 1] = alb.c[1]; ra[3 * l + 2] = alb.c[2];
        na[3 * l] = nrm.c[0]; na[3 * l + 1] = nrm.c[1]; na[3 * l + 2] = nrm.c[2];
        pa[l] = pid;
    }
    __builtin_memcpy(rgb.data + i, ra, 96);
    __builtin_memcpy(normal.data + i, na, 96);
    __builtin_memcpy(depth.data + i, &d, 32);
    __builtin_memcpy(prim.data + i, pa, 32);
    return t;
}
{
    // a triangle changes in these eight: its lookups, lane by lane (t < 0: empty)
    float a0 = alb.c[0], a1 = alb.c[1], a2 = alb.c[2];
    float n0 = nrm.c[0], n1 = nrm.c[1], n2 = nrm.c[2];
    int cur = t, p = pid;
    for (int l = 0; l < 8; ++l) {
        int tl = tv[l];
        if (tl != cur) {
            cur = tl;
            if (tl < 0) {
                a0 = a1 = a2 = n0 = n1 = n2 = 0.0f;
                p = -1;
            } else {
                int sh = tri_shape.data[tl];
                a0 = 0.0f + kd.data[sh].c[0]; a1 = 0.0f + kd.data[sh].c[1]; a2 = 0.0f + kd.data[sh].c[2];
                n0 = tri_fn.data[tl].c[0]; n1 = tri_fn.data[tl].c[1]; n2 = tri_fn.data[tl].c[2];
                p = tri_prim.data[tl];
            }
        }
        ra[3 * l] = a0; ra[3 * l + 1] = a1; ra[3 * l + 2] = a2;
        na[3 * l] = n0; na[3 * l + 1] = n1; na[3 * l + 2] = n2;
        pa[l] = p;
    }
    vi empty = tv < 0;
    vf inf = (vf){} + __builtin_inff();
    vf d = decoded();
    d = empty ? inf : d;
    __builtin_memcpy(depth.data + i, &d, 32);
}
__builtin_memcpy(rgb.data + i, ra, 96);
__builtin_memcpy(normal.data + i, na, 96);
__builtin_memcpy(prim.data + i, pa, 32);
return tv[7];
"""


@wp.func_native(_UNLIT8)
def unlit8(zbuf: wp.array(dtype=wp.float64), tbuf: wp.array(dtype=wp.int32), rgb: wp.array(dtype=wp.vec3),
           depth: wp.array(dtype=wp.float32), normal: wp.array(dtype=wp.vec3), prim: wp.array(dtype=wp.int32),
           kd: wp.array(dtype=wp.vec3), tri_shape: wp.array(dtype=wp.int32), tri_fn: wp.array(dtype=wp.vec3),
           tri_prim: wp.array(dtype=wp.int32), i: int, t: int, alb: wp.vec3, nrm: wp.vec3, pid: int,
           code: int, near: wp.float64, far: wp.float64) -> int:
    """Pixels i..i+7 shaded as ``shade_kernel`` shades an unlit flat mesh's, in clang vector
    code: rgb = 0 + albedo (``Materials.kd``: no textures), normal = the face normal, prim, depth
    decoded (``interpolate.decode_depth``, the same operations); inf, zeros and -1 where empty.
    (alb, nrm, pid): the lookups of triangle t, the pixel before's, reused while the triangle
    is the same. Returns the last pixel's triangle."""
    ...


@lru_cache(maxsize=None)
def unlit_rows_kernel(depth_code: int):
    """The main view's shading where ``unlit_rows_ok``: a thread per row, eight pixels at a
    time (``unlit8``), each triangle's lookups (albedo, face normal, primitive id) made once
    per run of it along the row (a 512^2 frame of large triangles: 7-8 runs a row) and the
    outputs written as vectors; the steps are fixed (no address waits on the visibility
    buffer's contents). The same values as ``shade_kernel``'s (rgb = 0 + albedo, its AOVs)."""
    assert depth_code in (0, 1, 2, 3)  # (unlit8 decodes the main view's formats)
    albedo = shading.albedo(F32, False, False, False)

    @wp.func
    def lookups(geo: Geometry, mats: Materials, t: int):
        alb = wp.vec3(0.0)
        nrm = wp.vec3(0.0)
        pid = int(-1)
        if t >= 0:
            alb = wp.vec3(0.0) + albedo(mats, geo.tri_shape[t], wp.vec2(), wp.vec3(0.0))
            nrm = geo.tri_fn[t]
            pid = geo.tri_prim[t]
        return alb, nrm, pid

    @wp.kernel(enable_backward=False, module="unique")
    def shade_unlit_rows(geo: Geometry, mats: Materials, zbuf: wp.array(dtype=wp.float64),
                         tbuf: wp.array(dtype=wp.int32), width: int, y0: int, near: wp.float64,
                         far: wp.float64, rgb: wp.array(dtype=wp.vec3), depth: wp.array(dtype=wp.float32),
                         normal: wp.array(dtype=wp.vec3), prim: wp.array(dtype=wp.int32)):
        pix0 = (y0 + wp.tid()) * width
        tp = int(-1)
        alb = wp.vec3(0.0)
        nrm = wp.vec3(0.0)
        pid = int(-1)
        w8 = width - width % 8
        for x in range(0, w8, 8):
            t = unlit8(zbuf, tbuf, rgb, depth, normal, prim, mats.kd, geo.tri_shape, geo.tri_fn, geo.tri_prim,
                       pix0 + x, tp, alb, nrm, pid, depth_code, near, far)
            if t != tp:
                tp = t
                alb, nrm, pid = lookups(geo, mats, t)
        for x in range(w8, width):
            pix = pix0 + x
            t = tbuf[pix]
            if t != tp:
                tp = t
                alb, nrm, pid = lookups(geo, mats, t)
            rgb[pix] = alb
            normal[pix] = nrm
            prim[pix] = pid
            if t < 0:
                depth[pix] = wp.inf
            else:
                depth[pix] = wp.float32(decode_depth(depth_code, zbuf[pix], near, far))

    return shade_unlit_rows
