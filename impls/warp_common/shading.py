"""Shading functions both renderers call: textures, the texture-coordinate rule, the BRDFs and
light evaluation (the radiometry of DESIGN.md, written once).

* uv rule: a mesh vertex uv is interpolated barycentrically; a mesh **without uvs uses the hit's
  barycentric coordinates (u, v)** as uv, p = (1 - u - v) A + u B + v C (Mitsuba's rule); a
  sphere uses (atan2(y, x) / 2pi wrapped to [0, 1), acos(z) / pi) of its unit normal.
* Checker: color0 where (frac(u s) > 1/2) == (frac(v s) > 1/2), else color1. Image: bilinear on
  texel centres, repeat-wrapped (scenes/texture.py).
* Lambert f = albedo / pi; normalized Phong f = kd / pi + ks (e + 2) / (2 pi) max(0, r.wo)^e,
  r = 2 (n.wi) n - wi; mirror: tint times the reflected radiance.
* Point light: wi = (lp - p) / |lp - p|, E = I / |lp - p|^2; directional: wi = -direction,
  E = irradiance. The caller multiplies by max(0, n.wi) and its own visibility.

Every function is made by a factory keyed by :class:`~.types.Types` (and ``wp.static`` flags
for what a scene may lack), returning a uniquely named ``wp.func``.
"""

import functools
import math

import warp as wp

from .materials import MIRROR, PHONG, POINT, TEX_CHECKER, TEX_IMAGE, TEX_VCOL, lights_struct, materials_struct
from .types import Types, named

_INV_PI = 1.0 / math.pi
_INV_2PI = 1.0 / (2.0 * math.pi)


@functools.lru_cache(maxsize=None)
def checker(T: Types):
    """checker(color0, color1, scale, uv) -> albedo."""
    real, vec3, vec2 = T.real, T.vec3, T.vec2

    def fn(c0: vec3, c1: vec3, scale: real, uv: vec2):
        fu = uv[0] * scale
        fv = uv[1] * scale
        fu = fu - wp.floor(fu)
        fv = fv - wp.floor(fv)
        if (fu > real(0.5)) == (fv > real(0.5)):
            return c0
        return c1

    return wp.func(named(fn, f"wc_checker_{T.sfx}"))


@functools.lru_cache(maxsize=None)
def image_bilinear(T: Types):
    """image_bilinear(mats, shape, uv) -> albedo: bilinear on texel centres, repeat-wrapped."""
    real, vec2 = T.real, T.vec2
    M = materials_struct(T)

    def texel(m: M, off: int, w: int, h: int, x: int, y: int):
        xx = ((x % w) + w) % w
        yy = ((y % h) + h) % h
        return m.texels[off + yy * w + xx]

    texel = wp.func(named(texel, f"wc_texel_{T.sfx}"))

    def fn(m: M, shape: int, uv: vec2):
        off = m.image_offset[shape]
        w = m.image_width[shape]
        h = m.image_height[shape]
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

    return wp.func(named(fn, f"wc_image_bilinear_{T.sfx}"))


@functools.lru_cache(maxsize=None)
def mesh_uv(T: Types):
    """mesh_uv(uvs, face, has_uvs, u, v) -> uv of a triangle hit at barycentrics (u, v): the
    interpolated vertex uvs, or (u, v) itself for a mesh without uvs (the uv rule)."""
    real, vec2 = T.real, T.vec2

    def fn(uvs: wp.array(dtype=vec2), f: wp.vec3i, has_uvs: int, u: real, v: real):
        if has_uvs != 0:
            w = real(1.0) - u - v
            return w * uvs[f[0]] + u * uvs[f[1]] + v * uvs[f[2]]
        return vec2(u, v)

    return wp.func(named(fn, f"wc_mesh_uv_{T.sfx}"))


@functools.lru_cache(maxsize=None)
def sphere_uv(T: Types):
    """sphere_uv(n) -> uv of a sphere point with unit normal n."""
    real, vec3, vec2 = T.real, T.vec3, T.vec2

    def fn(n: vec3):
        su = wp.atan2(n[1], n[0]) * real(_INV_2PI)
        if su < real(0.0):
            su = su + real(1.0)
        sv = wp.acos(wp.clamp(n[2], real(-1.0), real(1.0))) * real(_INV_PI)
        return vec2(su, sv)

    return wp.func(named(fn, f"wc_sphere_uv_{T.sfx}"))


@functools.lru_cache(maxsize=None)
def albedo(T: Types, checkers: bool, images: bool, vertex_colors: bool):
    """albedo(mats, shape, uv, vcol) -> the diffuse albedo (Phong kd) at a surface point;
    ``vcol`` is the interpolated vertex colour (read only for TEX_VCOL). The flags compile out
    the texture kinds a scene lacks."""
    vec3, vec2 = T.vec3, T.vec2
    M = materials_struct(T)
    chk = checker(T)
    img = image_bilinear(T)
    ANY = checkers or images or vertex_colors

    def fn(m: M, shape: int, uv: vec2, vcol: vec3):
        alb = m.kd[shape]
        if wp.static(ANY):
            tk = m.texture[shape]
            if wp.static(checkers):
                if tk == TEX_CHECKER:
                    alb = chk(m.checker0[shape], m.checker1[shape], m.checker_scale[shape], uv)
            if wp.static(images):
                if tk == TEX_IMAGE:
                    alb = img(m, shape, uv)
            if wp.static(vertex_colors):
                if tk == TEX_VCOL:
                    alb = vcol
        return alb

    return wp.func(named(fn, f"wc_albedo_{int(checkers)}{int(images)}{int(vertex_colors)}_{T.sfx}"))


@functools.lru_cache(maxsize=None)
def brdf(T: Types, phong: bool):
    """brdf(mats, shape, alb, n, wi, wo) -> f: Lambert alb / pi, plus the normalized Phong lobe
    for PHONG materials (``phong`` False compiles it out). n faces the viewer, wi the light."""
    real, vec3 = T.real, T.vec3
    M = materials_struct(T)

    def fn(m: M, shape: int, alb: vec3, n: vec3, wi: vec3, wo: vec3):
        f = alb * real(_INV_PI)
        if wp.static(phong):
            if m.kind[shape] == PHONG:
                r = real(2.0) * wp.dot(wi, n) * n - wi
                ca = wp.max(real(0.0), wp.dot(r, wo))
                e = m.exponent[shape]
                f = f + m.ks[shape] * ((e + real(2.0)) * real(_INV_2PI) * wp.pow(ca, e))
        return f

    return wp.func(named(fn, f"wc_brdf_{int(phong)}_{T.sfx}"))


@functools.lru_cache(maxsize=None)
def is_mirror(T: Types):
    M = materials_struct(T)

    def fn(m: M, shape: int):
        return m.kind[shape] == MIRROR

    return wp.func(named(fn, f"wc_is_mirror_{T.sfx}"))


@functools.lru_cache(maxsize=None)
def reflect(T: Types):
    """reflect(d, n) -> d mirrored about the plane of unit normal n (d - 2 (d.n) n)."""
    real, vec3 = T.real, T.vec3

    def fn(d: vec3, n: vec3):
        return d - real(2.0) * wp.dot(d, n) * n

    return wp.func(named(fn, f"wc_reflect_{T.sfx}"))


@functools.lru_cache(maxsize=None)
def incidence(T: Types, point_lights: bool):
    """incidence(lights, li, p) -> (wi, E): unit direction from p toward light li and the
    irradiance it delivers on a surface facing it (the caller applies cos and visibility).
    ``point_lights`` False compiles the point-light branch out (directional lights only)."""
    vec3 = T.vec3
    L = lights_struct(T)

    def fn(lights: L, li: int, p: vec3):
        wi = -lights.direction[li]
        E = lights.irradiance[li]
        if wp.static(point_lights):
            if lights.kind[li] == POINT:
                dl = lights.position[li] - p
                dist2 = wp.dot(dl, dl)
                wi = dl / wp.sqrt(dist2)
                E = lights.intensity[li] / dist2
        return wi, E

    return wp.func(named(fn, f"wc_incidence_{int(point_lights)}_{T.sfx}"))
