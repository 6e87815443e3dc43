"""The watertight ray-triangle test (Woop, Benthin & Wald 2013), one factory per precision.

``watertight(T)(o, d, a, b, c, tmin, tmax) -> (hit, t, u, v)`` on the open interval
(tmin, tmax); barycentrics follow Mitsuba: p = (1 - u - v) A + u B + v C. No ray leaks through
a shared edge or vertex: an edge function that is exactly 0 is recomputed in double (float32),
and a ray through a shared edge is accepted when all signs agree (or are zero).

It comes in two halves as well, for traversals: ``watertight_ray`` once per ray (the axis
permutation and shear, three divisions), ``watertight_pre`` once per triangle.

No ``from __future__ import annotations`` here: Warp reads the annotations, and the factory's
types are closure variables.
"""
import functools

import warp as wp

from .types import Types, named


@functools.lru_cache(maxsize=None)
def watertight_axes(T: Types):
    """``(d) -> (kx, ky, kz)``: the axis permutation of :func:`watertight_ray` (kz the dominant
    axis of d, kx and ky swapped where d[kz] < 0 to keep the winding); ray packets use it alone
    and compute the shear on their lanes at once."""
    real, vec3 = T.real, T.vec3

    def fn(d: vec3):
        ax = wp.abs(d[0])
        ay = wp.abs(d[1])
        az = wp.abs(d[2])
        kz = int(2)
        if ax > ay and ax > az:
            kz = 0
        elif ay > az:
            kz = 1
        kx = kz + 1
        if kx == 3:
            kx = 0
        ky = kx + 1
        if ky == 3:
            ky = 0
        if d[kz] < real(0.0):
            tmp = kx
            kx = ky
            ky = tmp
        return kx, ky, kz

    return wp.func(named(fn, f"wc_watertight_axes_{T.sfx}"))


@functools.lru_cache(maxsize=None)
def watertight_ray(T: Types):
    """The per-ray half of the watertight test: ``(d) -> (kx, ky, kz, sx, sy, sz)``, the axis
    permutation that makes the ray +z and the shear. A traversal computes it once per ray and
    passes it to :func:`watertight_pre` for every triangle (the same arithmetic as
    :func:`watertight`, so the same bits: only the three divisions per triangle are saved)."""
    real, vec3 = T.real, T.vec3
    axes = watertight_axes(T)

    def fn(d: vec3):
        kx, ky, kz = axes(d)
        sx = d[kx] / d[kz]
        sy = d[ky] / d[kz]
        sz = real(1.0) / d[kz]
        return kx, ky, kz, sx, sy, sz

    return wp.func(named(fn, f"wc_watertight_ray_{T.sfx}"))


@functools.lru_cache(maxsize=None)
def watertight_pre(T: Types):
    """The per-triangle half: ``(o, kx, ky, kz, sx, sy, sz, a, b, c, tmin, tmax) -> (hit, t, u, v)``."""
    real, vec3 = T.real, T.vec3
    F32 = T.name == "float32"

    def fn(o: vec3, kx: int, ky: int, kz: int, sx: real, sy: real, sz: real, a: vec3, b: vec3,
           c: vec3, tmin: real, tmax: real):
        pa = a - o
        pb = b - o
        pc = c - o
        ax_ = pa[kx] - sx * pa[kz]
        ay_ = pa[ky] - sy * pa[kz]
        bx_ = pb[kx] - sx * pb[kz]
        by_ = pb[ky] - sy * pb[kz]
        cx_ = pc[kx] - sx * pc[kz]
        cy_ = pc[ky] - sy * pc[kz]
        eu = cx_ * by_ - cy_ * bx_
        ev = ax_ * cy_ - ay_ * cx_
        ew = bx_ * ay_ - by_ * ax_
        if wp.static(F32):
            if eu == real(0.0) or ev == real(0.0) or ew == real(0.0):
                eu = real(wp.float64(cx_) * wp.float64(by_) - wp.float64(cy_) * wp.float64(bx_))
                ev = real(wp.float64(ax_) * wp.float64(cy_) - wp.float64(ay_) * wp.float64(cx_))
                ew = real(wp.float64(bx_) * wp.float64(ay_) - wp.float64(by_) * wp.float64(ax_))
        hit = False
        t = real(0.0)
        u = real(0.0)
        v = real(0.0)
        neg = eu < real(0.0) or ev < real(0.0) or ew < real(0.0)
        pos = eu > real(0.0) or ev > real(0.0) or ew > real(0.0)
        if not (neg and pos):
            det = eu + ev + ew
            if det != real(0.0):
                tt = (eu * (sz * pa[kz]) + ev * (sz * pb[kz]) + ew * (sz * pc[kz])) / det
                if tt > tmin and tt < tmax:
                    hit = True
                    t = tt
                    u = ev / det
                    v = ew / det
        return hit, t, u, v

    return wp.func(named(fn, f"wc_watertight_pre_{T.sfx}"))


@functools.lru_cache(maxsize=None)
def watertight(T: Types):
    """The whole test for one ray and one triangle (both halves above)."""
    vec3, real = T.vec3, T.real
    setup, test = watertight_ray(T), watertight_pre(T)

    def fn(o: vec3, d: vec3, a: vec3, b: vec3, c: vec3, tmin: real, tmax: real):
        # Woop, Benthin & Wald 2013: shear/scale so the ray is +z, then 2D edge functions.
        # An edge function that is exactly 0 is recomputed in double (float32 only), and a ray
        # through a shared edge/vertex is accepted when all signs agree (or are zero): no leaks.
        kx, ky, kz, sx, sy, sz = setup(d)
        return test(o, kx, ky, kz, sx, sy, sz, a, b, c, tmin, tmax)

    return wp.func(named(fn, f"wc_watertight_{T.sfx}"))
