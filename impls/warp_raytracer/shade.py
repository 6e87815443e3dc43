"""Shading (Whitted model, the shared conventions of the suite) and the render kernel factory.

At the primary hit p with shading normal n flipped toward the viewer (two-sided surfaces):
Lambert f = albedo/pi, normalized Phong f = kd/pi + ks (e+2)/(2 pi) max(0, r.wo)^e with
r = reflect(-wi, n); L = sum_lights f E V (point: E = I max(0, n.wi)/|lp-p|^2, directional:
E = irradiance max(0, n.wi)); V = shadow ray visibility. Unlit scene: L = albedo. Mirror:
L = tint L(reflected ray), up to ``max_depth`` bounces, 0 beyond. Miss: 0.

The kernel is specialised (``wp.static``) on the scene's features: no lights -> no light loop or
shadow rays, no mirror -> no bounce, no texture -> constant albedo only, no vertex normals ->
face normals only, and on the knobs (precision, intersector, accel, ray offset, spp > 1).

Materials, lights, textures, the uv rule, the BRDFs and light evaluation are the shared ones
(``rastray.impls.warp_common``); what is the raytracer's own here is the traversal of mirror
bounces, shadow rays and the ray offset.
"""
import functools
from dataclasses import dataclass

import numpy as np
import warp as wp

from rastray.impls.warp_common import shading
from rastray.impls.warp_common.materials import (MIRROR, POINT, lights_struct, make_lights,  # noqa: F401
                                                 make_materials, materials_struct)

from ._types import Types, named
from .geometry import geom_struct, queries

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
def attributes_struct(T: Types):
    """What the hit point's shading reads besides its material: per merged vertex the normals,
    uvs and colours of its mesh, per shape whether those exist, and the shape of each primitive."""
    vec3, vec2 = T.vec3, T.vec2

    class Attributes:
        has_normals: wp.array(dtype=wp.int32)   # per shape
        has_uvs: wp.array(dtype=wp.int32)       # per shape
        normals: wp.array(dtype=vec3)           # per merged vertex
        uvs: wp.array(dtype=vec2)
        colors: wp.array(dtype=vec3)
        tri_shape: wp.array(dtype=wp.int32)     # per merged triangle: its shape
        sphere_shape: wp.array(dtype=wp.int32)  # per sphere slot: its shape

    named(Attributes, f"RtAttributes_{T.sfx}")
    return wp.struct(Attributes)


def _a(x, dtype):
    return wp.array(x, dtype=dtype, device="cpu")


def make_attributes(T: Types, scene, arrs: dict):
    from rastray.scenes import Mesh

    ns = len(scene.shapes)
    has_n = np.zeros(ns, np.int32)
    has_uv = np.zeros(ns, np.int32)
    nv = len(arrs["positions"]) if "positions" in arrs else 0
    nrm = np.zeros((max(nv, 1), 3)); uv = np.zeros((max(nv, 1), 2)); col = np.zeros((max(nv, 1), 3))
    vbase = 0
    for k, s in enumerate(scene.shapes):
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
    A = attributes_struct(T)()
    f = T.np
    A.has_normals = _a(has_n, wp.int32)
    A.has_uvs = _a(has_uv, wp.int32)
    A.normals = _a(nrm.astype(f), T.vec3)
    A.uvs = _a(uv.astype(f), T.vec2)
    A.colors = _a(col.astype(f), T.vec3)
    A.tri_shape = _a(arrs.get("tri_shape", np.zeros(1)).astype(np.int32), wp.int32)
    A.sphere_shape = _a(arrs.get("sph_shape", np.zeros(1)).astype(np.int32), wp.int32)
    return A


def spawn_constants(T: Types) -> tuple[float, float, float]:
    """(float_scale, int_scale, origin) of the "scale_aware" offset (see :func:`spawn`)."""
    float_scale = 1.0 / 65536.0 if T.name == "float32" else 1.0 / 65536.0 * 2.0 ** -29
    return float_scale, 256.0 * T.eps, 1.0 / 32.0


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
    float_scale, int_scale, origin = spawn_constants(T)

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
def surface_func(spec: Spec, slots: bool = False):
    """surface(g, a, kind, idx, u, v, o, d, t) -> (p, ng, ns, uv, shape, vcol): hit point,
    geometric and shading normals (unit, not flipped), texture uv (the shared uv rule), shape
    index, vertex colour. ``slots`` (ray packets): ``surface(g, a, kind, idx, slot, u, v, o, d,
    t)``, a triangle's vertices read from its leaf slot (``g.leaf_v0[slot]`` ..., the arrays the
    traversal has just read: the same values as ``g.pos[g.tri[idx][i]]``, without the two
    dependent loads)."""
    T = spec.T
    real, vec3, vec2 = T.real, T.vec3, T.vec2
    G, A = geom_struct(T), attributes_struct(T)
    SMOOTH, UV, VCOL = spec.smooth, spec.checker or spec.image, spec.vcol
    TRIS, SPH = spec.tris, spec.spheres
    SLOTS = slots
    mesh_uv, sphere_uv = shading.mesh_uv(T), shading.sphere_uv(T)

    def body(g: G, a: A, kind: int, idx: int, slot: int, u: real, v: real, o: vec3, d: vec3, t: real):
        p = o + t * d
        ng = vec3(real(0.0), real(0.0), real(1.0))
        ns = ng
        uv = vec2(real(0.0), real(0.0))
        vcol = vec3(real(0.0), real(0.0), real(0.0))
        shape = int(0)
        if wp.static(TRIS):
            if kind == 0:
                f = wp.vec3i(0, 0, 0)
                if wp.static(SLOTS):
                    pa = g.leaf_v0[slot]
                    pb = g.leaf_v1[slot]
                    pc = g.leaf_v2[slot]
                    if wp.static(SMOOTH or UV or VCOL):
                        f = g.tri[idx]
                else:
                    f = g.tri[idx]
                    pa = g.pos[f[0]]
                    pb = g.pos[f[1]]
                    pc = g.pos[f[2]]
                w = real(1.0) - u - v
                # on the triangle's plane (more precise than o + t d far from the origin)
                p = w * pa + u * pb + v * pc
                ng = g.tri_ng[idx]  # normalize(cross(pb - pa, pc - pa)), per triangle at upload
                ns = ng
                shape = a.tri_shape[idx]
                if wp.static(SMOOTH):
                    if a.has_normals[shape] != 0:
                        sn = w * a.normals[f[0]] + u * a.normals[f[1]] + v * a.normals[f[2]]
                        if wp.length(sn) > real(0.0):
                            ns = wp.normalize(sn)
                if wp.static(UV):
                    uv = mesh_uv(a.uvs, f, a.has_uvs[shape], u, v)
                if wp.static(VCOL):
                    vcol = w * a.colors[f[0]] + u * a.colors[f[1]] + v * a.colors[f[2]]
        if wp.static(SPH):
            if kind == 1:
                cen = g.sphere_center[idx]
                r = g.sphere_radius[idx]
                ln = wp.normalize(p - cen)
                p = cen + r * ln
                ng = ln
                ns = ln
                shape = a.sphere_shape[idx]
                if wp.static(UV):
                    uv = sphere_uv(ln)
        return p, ng, ns, uv, shape, vcol

    b = wp.func(named(body, f"rt_surface_body{'_slots' if slots else ''}_{spec.tag}"))
    if slots:
        def fn(g: G, a: A, kind: int, idx: int, slot: int, u: real, v: real, o: vec3, d: vec3, t: real):
            return b(g, a, kind, idx, slot, u, v, o, d, t)
    else:
        def fn(g: G, a: A, kind: int, idx: int, u: real, v: real, o: vec3, d: vec3, t: real):
            return b(g, a, kind, idx, 0, u, v, o, d, t)

    return wp.func(named(fn, f"rt_surface{'_slots' if slots else ''}_{spec.tag}"))


@functools.lru_cache(maxsize=None)
def radiance_func(spec: Spec):
    """radiance(g, m, a, lights, o, d, max_depth, eps) -> (L, t0, kind0, idx0, n0, rays):
    the Whitted radiance of one camera ray, its first hit (for AOVs) and the rays it traced.
    Materials, textures, BRDFs and lights come from ``rastray.impls.warp_common``."""
    T = spec.T
    real, vec3 = T.real, T.vec3
    G, M, A, LS = geom_struct(T), materials_struct(T), attributes_struct(T), lights_struct(T)
    closest, occluded = queries(T, spec.intersector, spec.mode, spec.tris, spec.spheres)
    surface = surface_func(spec)
    sp = spawn(T, spec.offset)
    albedo = shading.albedo(T, spec.checker, spec.image, spec.vcol)
    brdf = shading.brdf(T, spec.phong)
    incidence = shading.incidence(T, spec.point)
    reflect = shading.reflect(T)
    LIT, SHADOWS, MIRROR_ = spec.lit, spec.shadows, spec.mirror

    def fn(g: G, m: M, a: A, lights: LS, o: vec3, d: vec3, max_depth: int, eps: real):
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
            p, ng, ns, uv, shape, vcol = surface(g, a, kind, idx, u, v, ro, rd, t)
            if bounce == 0:
                t0 = t
                kind0 = kind
                idx0 = idx
                n0 = ns
            if wp.dot(ns, rd) > real(0.0):
                ns = -ns
            if wp.static(MIRROR_):
                if m.kind[shape] == MIRROR:
                    if bounce >= max_depth:
                        break
                    thr = wp.cw_mul(thr, m.tint[shape])
                    rd = wp.normalize(reflect(rd, ns))
                    ro = sp(p, ng, rd, eps)
                    continue
            alb = albedo(m, shape, uv, vcol)
            if wp.static(not LIT):
                L = L + wp.cw_mul(thr, alb)
            else:
                wo = -rd
                for li in range(lights.count):
                    wi, E = incidence(lights, li, p)
                    cosl = wp.dot(ns, wi)
                    if cosl > real(0.0):
                        vis = real(1.0)
                        if wp.static(SHADOWS):
                            so = sp(p, ng, wi, eps)
                            tmax = real(1.0e30)
                            if lights.kind[li] == POINT:
                                tmax = wp.length(lights.position[li] - so)
                            rays += 1
                            if occluded(g, so, wi, real(0.0), tmax):
                                vis = real(0.0)
                        f = brdf(m, shape, alb, ns, wi, wo)
                        L = L + wp.cw_mul(thr, wp.cw_mul(f, E) * (cosl * vis))
            break
        return L, t0, kind0, idx0, n0, rays

    return wp.func(named(fn, f"rt_radiance_{spec.tag}"))
