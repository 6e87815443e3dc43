"""Shading (Whitted model, the shared conventions of the suite) and the render kernel factory.

At the primary hit p with shading normal n flipped toward the viewer (two-sided surfaces):
Lambert f = albedo/pi, normalized Phong f = kd/pi + ks (e+2)/(2 pi) max(0, r.wo)^e with
r = reflect(-wi, n); L = sum_lights f E V (point: E = I max(0, n.wi)/|lp-p|^2, directional:
E = irradiance max(0, n.wi)); V = shadow ray visibility. Unlit scene: L = albedo. Mirror:
L = tint L(reflected ray), up to ``max_depth`` bounces, 0 beyond. Miss: 0.

The kernel is specialised (``wp.static``) on the scene's features: no lights -> no light loop or
shadow rays, no mirror -> no bounce, no texture -> constant albedo only, no vertex normals ->
face normals only, and on the knobs (precision, intersector, accel, ray offset, spp > 1).
"""
import functools
import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from ._types import Types, named
from .camera import cam_struct, primary_ray
from .geometry import geom_struct, queries

DIFFUSE, PHONG, MIRROR = 0, 1, 2
TEX_CONST, TEX_CHECKER, TEX_IMAGE, TEX_VCOL = 0, 1, 2, 3
POINT, DIRECTIONAL = 0, 1


@dataclass(frozen=True)
class Spec:
    """Everything a render kernel is specialised on (the cache key of the factory)."""
    T: Types
    intersector: str
    mode: str            # accel mode: mesh | bvh | none
    offset: str          # epsilon | scale_aware
    tris: bool
    spheres: bool
    lit: bool
    point: bool
    directional: bool
    shadows: bool
    phong: bool
    mirror: bool
    checker: bool
    image: bool
    vcol: bool
    smooth: bool
    multi: bool          # spp > 1: AOVs from an extra pixel-centre ray

    @classmethod
    def of(cls, scene, T, intersector, mode, offset, spp):
        r = scene.requires
        return cls(T=T, intersector=intersector, mode=mode, offset=offset, tris="meshes" in r,
                   spheres="spheres" in r, lit="direct_light" in r, point="point_light" in r,
                   directional="directional_light" in r, shadows="shadows" in r, phong="phong" in r,
                   mirror="mirror" in r, checker="checker" in r, image="image_texture" in r,
                   vcol="vertex_colors" in r, smooth="smooth_normals" in r, multi=spp > 1)

    @property
    def tag(self) -> str:
        flags = "".join(str(int(getattr(self, f))) for f in (
            "tris", "spheres", "lit", "point", "directional", "shadows", "phong", "mirror",
            "checker", "image", "vcol", "smooth", "multi"))
        return f"{self.intersector}_{self.mode}_{self.offset}_{flags}_{self.T.sfx}"


@functools.lru_cache(maxsize=None)
def mats_struct(T: Types):
    vec3, vec2, real = T.vec3, T.vec2, T.real

    class Mats:
        mtype: wp.array(dtype=wp.int32)     # per shape
        kd: wp.array(dtype=vec3)
        ks: wp.array(dtype=vec3)
        expo: wp.array(dtype=real)
        tint: wp.array(dtype=vec3)
        tkind: wp.array(dtype=wp.int32)
        c0: wp.array(dtype=vec3)
        c1: wp.array(dtype=vec3)
        cscale: wp.array(dtype=real)
        toff: wp.array(dtype=wp.int32)
        tw: wp.array(dtype=wp.int32)
        th: wp.array(dtype=wp.int32)
        has_n: wp.array(dtype=wp.int32)
        has_uv: wp.array(dtype=wp.int32)
        nrm: wp.array(dtype=vec3)           # per merged vertex
        uv: wp.array(dtype=vec2)
        col: wp.array(dtype=vec3)
        texels: wp.array(dtype=vec3)        # every image texture, row-major, concatenated
        tri_shape: wp.array(dtype=wp.int32)
        sph_shape: wp.array(dtype=wp.int32)

    named(Mats, f"RtMats_{T.sfx}")
    return wp.struct(Mats)


@functools.lru_cache(maxsize=None)
def lights_struct(T: Types):
    vec3 = T.vec3

    class Lights:
        n: int
        kind: wp.array(dtype=wp.int32)
        vec: wp.array(dtype=vec3)      # position (point) or travel direction (directional)
        power: wp.array(dtype=vec3)    # intensity (point) or irradiance (directional)

    named(Lights, f"RtLights_{T.sfx}")
    return wp.struct(Lights)


def _a(x, dtype):
    return wp.array(x, dtype=dtype, device="cpu")


def make_mats(T: Types, scene, arrs: dict):
    from rastray.scenes import Checker, ImageTexture, Mesh, Mirror, Phong, VertexColors
    from rastray.scenes.material import base_texture

    ns = len(scene.shapes)
    mtype = np.zeros(ns, np.int32)
    kd = np.zeros((ns, 3)); ks = np.zeros((ns, 3)); expo = np.ones(ns); tint = np.zeros((ns, 3))
    tkind = np.zeros(ns, np.int32); c0 = np.zeros((ns, 3)); c1 = np.zeros((ns, 3)); cs = np.ones(ns)
    toff = np.zeros(ns, np.int32); tw = np.ones(ns, np.int32); th = np.ones(ns, np.int32)
    has_n = np.zeros(ns, np.int32); has_uv = np.zeros(ns, np.int32)
    nv = len(arrs["positions"]) if "positions" in arrs else 0
    nrm = np.zeros((max(nv, 1), 3)); uv = np.zeros((max(nv, 1), 2)); col = np.zeros((max(nv, 1), 3))
    texels = [np.zeros((1, 3))]
    ntex = 1
    vbase = 0
    for k, s in enumerate(scene.shapes):
        m = s.material
        if isinstance(m, Mirror):
            mtype[k] = MIRROR
            tint[k] = m.tint
        elif isinstance(m, Phong):
            mtype[k] = PHONG
            ks[k] = m.ks
            expo[k] = m.exponent
        tex = base_texture(m)
        if isinstance(tex, tuple):
            kd[k] = tex
        elif isinstance(tex, Checker):
            tkind[k] = TEX_CHECKER
            c0[k], c1[k], cs[k] = tex.color0, tex.color1, tex.scale
        elif isinstance(tex, ImageTexture):
            tkind[k] = TEX_IMAGE
            h, w = tex.pixels.shape[:2]
            toff[k], tw[k], th[k] = ntex, w, h
            texels.append(tex.pixels.reshape(-1, 3).astype(np.float64))
            ntex += w * h
        elif isinstance(tex, VertexColors):
            tkind[k] = TEX_VCOL
        if isinstance(s, Mesh):
            n = len(s.positions)
            if s.normals is not None:
                has_n[k] = 1
                nrm[vbase:vbase + n] = s.normals
            if s.uvs is not None:
                has_uv[k] = 1
                uv[vbase:vbase + n] = s.uvs
            if s.colors is not None:
                col[vbase:vbase + n] = s.colors
            vbase += n
    M = mats_struct(T)()
    f = T.np
    M.mtype = _a(mtype, wp.int32); M.kd = _a(kd.astype(f), T.vec3); M.ks = _a(ks.astype(f), T.vec3)
    M.expo = _a(expo.astype(f), T.real); M.tint = _a(tint.astype(f), T.vec3)
    M.tkind = _a(tkind, wp.int32); M.c0 = _a(c0.astype(f), T.vec3); M.c1 = _a(c1.astype(f), T.vec3)
    M.cscale = _a(cs.astype(f), T.real); M.toff = _a(toff, wp.int32); M.tw = _a(tw, wp.int32)
    M.th = _a(th, wp.int32); M.has_n = _a(has_n, wp.int32); M.has_uv = _a(has_uv, wp.int32)
    M.nrm = _a(nrm.astype(f), T.vec3); M.uv = _a(uv.astype(f), T.vec2); M.col = _a(col.astype(f), T.vec3)
    M.texels = _a(np.concatenate(texels).astype(f), T.vec3)
    M.tri_shape = _a(arrs.get("tri_shape", np.zeros(1)).astype(np.int32), wp.int32)
    M.sph_shape = _a(arrs.get("sph_shape", np.zeros(1)).astype(np.int32), wp.int32)
    return M


def make_lights(T: Types, scene):
    from rastray.scenes import PointLight

    n = len(scene.lights)
    kind = np.zeros(max(n, 1), np.int32); vec = np.zeros((max(n, 1), 3)); power = np.zeros((max(n, 1), 3))
    for i, li in enumerate(scene.lights):
        if isinstance(li, PointLight):
            kind[i], vec[i], power[i] = POINT, li.position, li.intensity
        else:
            kind[i], vec[i], power[i] = DIRECTIONAL, li.direction, li.irradiance
    L = lights_struct(T)()
    L.n = n
    L.kind = _a(kind, wp.int32)
    L.vec = _a(vec.astype(T.np), T.vec3)
    L.power = _a(power.astype(T.np), T.vec3)
    return L


@functools.lru_cache(maxsize=None)
def spawn(T: Types, offset: str):
    """spawn(p, ng, d, eps) -> origin of a ray leaving the surface at p (geometric normal ng)
    in direction d: moved to d's side of the surface.

    "epsilon": p + eps * n. "scale_aware": Wachter & Binder (Ray Tracing Gems ch. 6): each
    component moves by a fixed number of ulps of itself (256 ulps), or by a small absolute amount
    near the origin where ulps vanish; written with float arithmetic (Warp has no bit casts), so
    the step is 256 * eps * |p_i| instead of exactly 256 ulps."""
    real, vec3 = T.real, T.vec3
    EPS = offset == "epsilon"
    origin = 1.0 / 32.0
    float_scale = 1.0 / 65536.0 if T.name == "float32" else 1.0 / 65536.0 * 2.0 ** -29
    int_scale = 256.0 * T.eps

    def fn(p: vec3, ng: vec3, d: vec3, eps: real):
        n = ng
        if wp.dot(ng, d) < real(0.0):
            n = -ng
        if wp.static(EPS):
            return p + eps * n
        else:
            out = p
            for i in range(3):
                a = wp.abs(p[i])
                if a < real(origin):
                    out[i] = p[i] + real(float_scale) * n[i]
                else:
                    out[i] = p[i] + real(int_scale) * a * n[i]
            return out

    return wp.func(named(fn, f"rt_spawn_{offset}_{T.sfx}"))


@functools.lru_cache(maxsize=None)
def texture_funcs(T: Types):
    real, vec3, vec2 = T.real, T.vec3, T.vec2
    M = mats_struct(T)

    def checker(c0: vec3, c1: vec3, scale: real, uv: vec2):
        fu = uv[0] * scale
        fv = uv[1] * scale
        fu = fu - wp.floor(fu)
        fv = fv - wp.floor(fv)
        if (fu > real(0.5)) == (fv > real(0.5)):
            return c0
        return c1

    def texel(m: M, off: int, w: int, h: int, x: int, y: int):
        xx = ((x % w) + w) % w
        yy = ((y % h) + h) % h
        return m.texels[off + yy * w + xx]

    texel = wp.func(named(texel, f"rt_texel_{T.sfx}"))

    def bilinear(m: M, off: int, w: int, h: int, uv: vec2):
        px = uv[0] * real(w) - real(0.5)
        py = uv[1] * real(h) - real(0.5)
        x0f = wp.floor(px)
        y0f = wp.floor(py)
        fx = px - x0f
        fy = py - y0f
        x0 = int(x0f)
        y0 = int(y0f)
        a = texel(m, off, w, h, x0, y0) * (real(1.0) - fx) + texel(m, off, w, h, x0 + 1, y0) * fx
        b = texel(m, off, w, h, x0, y0 + 1) * (real(1.0) - fx) + texel(m, off, w, h, x0 + 1, y0 + 1) * fx
        return a * (real(1.0) - fy) + b * fy

    return (wp.func(named(checker, f"rt_checker_{T.sfx}")),
            wp.func(named(bilinear, f"rt_bilinear_{T.sfx}")))


@functools.lru_cache(maxsize=None)
def surface_func(spec: Spec):
    """surface(g, m, kind, idx, u, v, o, d, t) -> (p, ng, ns, uv, shape, vcol): hit point,
    geometric and shading normals (unit, not flipped), texture uv, shape index, vertex colour."""
    T = spec.T
    real, vec3, vec2 = T.real, T.vec3, T.vec2
    G, M = geom_struct(T), mats_struct(T)
    SMOOTH, UV, VCOL = spec.smooth, spec.checker or spec.image, spec.vcol
    TRIS, SPH = spec.tris, spec.spheres
    inv2pi = 1.0 / (2.0 * math.pi)
    invpi = 1.0 / math.pi

    def fn(g: G, m: M, kind: int, idx: int, u: real, v: real, o: vec3, d: vec3, t: real):
        p = o + t * d
        ng = vec3(real(0.0), real(0.0), real(1.0))
        ns = ng
        uv = vec2(real(0.0), real(0.0))
        vcol = vec3(real(0.0), real(0.0), real(0.0))
        shape = int(0)
        if wp.static(TRIS):
            if kind == 0:
                f = g.tri[idx]
                a = g.pos[f[0]]
                b = g.pos[f[1]]
                c = g.pos[f[2]]
                w = real(1.0) - u - v
                # on the triangle's plane (more precise than o + t d far from the origin)
                p = w * a + u * b + v * c
                ng = wp.normalize(wp.cross(b - a, c - a))
                ns = ng
                shape = m.tri_shape[idx]
                if wp.static(SMOOTH):
                    if m.has_n[shape] != 0:
                        sn = w * m.nrm[f[0]] + u * m.nrm[f[1]] + v * m.nrm[f[2]]
                        if wp.length(sn) > real(0.0):
                            ns = wp.normalize(sn)
                if wp.static(UV):
                    uv = vec2(u, v)
                    if m.has_uv[shape] != 0:
                        uv = w * m.uv[f[0]] + u * m.uv[f[1]] + v * m.uv[f[2]]
                if wp.static(VCOL):
                    vcol = w * m.col[f[0]] + u * m.col[f[1]] + v * m.col[f[2]]
        if wp.static(SPH):
            if kind == 1:
                cen = g.sph_c[idx]
                r = g.sph_r[idx]
                ln = wp.normalize(p - cen)
                p = cen + r * ln
                ng = ln
                ns = ln
                shape = m.sph_shape[idx]
                if wp.static(UV):
                    su = wp.atan2(ln[1], ln[0]) * real(inv2pi)
                    if su < real(0.0):
                        su = su + real(1.0)
                    sv = wp.acos(wp.clamp(ln[2], real(-1.0), real(1.0))) * real(invpi)
                    uv = vec2(su, sv)
        return p, ng, ns, uv, shape, vcol

    return wp.func(named(fn, f"rt_surface_{spec.tag}"))


@functools.lru_cache(maxsize=None)
def radiance_func(spec: Spec):
    """radiance(g, m, lights, o, d, max_depth, eps) -> (L, t0, kind0, idx0, n0, rays):
    the Whitted radiance of one camera ray, its first hit (for AOVs) and the rays it traced."""
    T = spec.T
    real, vec3 = T.real, T.vec3
    G, M, LS = geom_struct(T), mats_struct(T), lights_struct(T)
    closest, occluded = queries(T, spec.intersector, spec.mode, spec.tris, spec.spheres)
    surface = surface_func(spec)
    sp = spawn(T, spec.offset)
    checker, bilinear = texture_funcs(T)
    LIT, SHADOWS, PHONG_, MIRROR_ = spec.lit, spec.shadows, spec.phong, spec.mirror
    CHECKER, IMAGE, VCOL = spec.checker, spec.image, spec.vcol
    POINT_, DIR_ = spec.point, spec.directional
    invpi = 1.0 / math.pi
    inv2pi = 1.0 / (2.0 * math.pi)

    def fn(g: G, m: M, lights: LS, o: vec3, d: vec3, max_depth: int, eps: real):
        L = vec3(real(0.0), real(0.0), real(0.0))
        thr = vec3(real(1.0), real(1.0), real(1.0))
        t0 = real(1.0e30)
        kind0 = int(-1)
        idx0 = int(-1)
        n0 = vec3(real(0.0), real(0.0), real(0.0))
        rays = int(0)
        ro = o
        rd = d
        nb = int(1)
        if wp.static(MIRROR_):
            nb = max_depth + 1
        for bounce in range(nb):
            rays += 1
            t, kind, idx, u, v = closest(g, ro, rd, real(0.0), real(1.0e30))
            if kind < 0:
                break
            p, ng, ns, uv, shape, vcol = surface(g, m, kind, idx, u, v, ro, rd, t)
            if bounce == 0:
                t0 = t
                kind0 = kind
                idx0 = idx
                n0 = ns
            if wp.dot(ns, rd) > real(0.0):
                ns = -ns
            mt = m.mtype[shape]
            if wp.static(MIRROR_):
                if mt == 2:
                    if bounce >= max_depth:
                        break
                    thr = wp.cw_mul(thr, m.tint[shape])
                    rd = wp.normalize(rd - real(2.0) * wp.dot(rd, ns) * ns)
                    ro = sp(p, ng, rd, eps)
                    continue
            alb = m.kd[shape]
            if wp.static(CHECKER or IMAGE or VCOL):
                tk = m.tkind[shape]
                if wp.static(CHECKER):
                    if tk == 1:
                        alb = checker(m.c0[shape], m.c1[shape], m.cscale[shape], uv)
                if wp.static(IMAGE):
                    if tk == 2:
                        alb = bilinear(m, m.toff[shape], m.tw[shape], m.th[shape], uv)
                if wp.static(VCOL):
                    if tk == 3:
                        alb = vcol
            if wp.static(not LIT):
                L = L + wp.cw_mul(thr, alb)
            else:
                wo = -rd
                for li in range(lights.n):
                    lk = lights.kind[li]
                    wi = -lights.vec[li]
                    E = lights.power[li]
                    tmax = real(1.0e30)
                    cosl = real(0.0)
                    if wp.static(POINT_):
                        if lk == 0:
                            dl = lights.vec[li] - p
                            dist2 = wp.dot(dl, dl)
                            wi = dl / wp.sqrt(dist2)
                            E = E / dist2
                    cosl = wp.dot(ns, wi)
                    if cosl > real(0.0):
                        vis = real(1.0)
                        if wp.static(SHADOWS):
                            so = sp(p, ng, wi, eps)
                            if lk == 0:
                                tmax = wp.length(lights.vec[li] - so)
                            rays += 1
                            if occluded(g, so, wi, real(0.0), tmax):
                                vis = real(0.0)
                        f = alb * real(invpi)
                        if wp.static(PHONG_):
                            if mt == 1:
                                r = real(2.0) * wp.dot(wi, ns) * ns - wi
                                ca = wp.max(real(0.0), wp.dot(r, wo))
                                e = m.expo[shape]
                                f = f + m.ks[shape] * ((e + real(2.0)) * real(inv2pi) * wp.pow(ca, e))
                        L = L + wp.cw_mul(thr, wp.cw_mul(f, E) * (cosl * vis))
            break
        return L, t0, kind0, idx0, n0, rays

    return wp.func(named(fn, f"rt_radiance_{spec.tag}"))
