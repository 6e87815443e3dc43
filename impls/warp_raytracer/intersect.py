"""Ray-primitive tests, one factory per precision: sphere (quadratic), Moller-Trumbore and
watertight (Woop, Benthin & Wald 2013) ray-triangle tests.

Every test takes a ray (o, d), an open interval (tmin, tmax) and returns ``(hit, t, u, v)``;
triangle barycentrics follow Mitsuba: p = (1 - u - v) A + u B + v C.

No ``from __future__ import annotations`` here: Warp reads the annotations, and the factory's
types are closure variables.
"""
import functools

import warp as wp

from ._types import Types, named


@functools.lru_cache(maxsize=None)
def sphere_test(T: Types):
    real, vec3 = T.real, T.vec3

    def fn(c: vec3, r: real, o: vec3, d: vec3, tmin: real, tmax: real):
        # Ray Tracing Gems ch. 7: r^2 - |oc - (b/a) d|^2 instead of b^2 - ac (no cancellation
        # for far or grazing rays), and the root pair from q = -(b + sign(b) sqrt(.)) so the
        # smaller root is never a difference of nearly equal numbers.
        oc = o - c
        a = wp.dot(d, d)
        b = wp.dot(oc, d)
        l = oc - (b / a) * d
        disc = r * r - wp.dot(l, l)
        hit = False
        t = real(0.0)
        if disc >= real(0.0):
            cc = wp.dot(oc, oc) - r * r
            sq = wp.sqrt(a * disc)
            q = -b + sq
            if b >= real(0.0):
                q = -b - sq
            t0 = q / a
            t1 = t0
            if q != real(0.0):
                t1 = cc / q
            ta = wp.min(t0, t1)
            tb = wp.max(t0, t1)
            if ta > tmin and ta < tmax:
                hit = True
                t = ta
            elif tb > tmin and tb < tmax:
                hit = True
                t = tb
        return hit, t

    return wp.func(named(fn, f"rt_sphere_{T.sfx}"))


@functools.lru_cache(maxsize=None)
def sphere_crossings(T: Types):
    """Number of sphere surface crossings with t > tmin (0, 1 or 2), for double-hit counts."""
    real, vec3 = T.real, T.vec3

    def fn(c: vec3, r: real, o: vec3, d: vec3, tmin: real):
        oc = o - c
        a = wp.dot(d, d)
        b = wp.dot(oc, d)
        l = oc - (b / a) * d
        disc = r * r - wp.dot(l, l)
        n = int(0)
        if disc > real(0.0):
            cc = wp.dot(oc, oc) - r * r
            sq = wp.sqrt(a * disc)
            q = -b + sq
            if b >= real(0.0):
                q = -b - sq
            t0 = q / a
            t1 = t0
            if q != real(0.0):
                t1 = cc / q
            if t0 > tmin:
                n += 1
            if t1 > tmin:
                n += 1
        return n

    return wp.func(named(fn, f"rt_sphere_cross_{T.sfx}"))


@functools.lru_cache(maxsize=None)
def moller_trumbore(T: Types):
    real, vec3 = T.real, T.vec3

    def fn(o: vec3, d: vec3, a: vec3, b: vec3, c: vec3, tmin: real, tmax: real):
        # Cramer's rule on [-D, B-A, C-A] (Moller & Trumbore 1997), no back-face culling.
        e1 = b - a
        e2 = c - a
        pv = wp.cross(d, e2)
        det = wp.dot(e1, pv)
        hit = False
        t = real(0.0)
        u = real(0.0)
        v = real(0.0)
        if det != real(0.0):
            inv = real(1.0) / det
            tv = o - a
            u = wp.dot(tv, pv) * inv
            if u >= real(0.0) and u <= real(1.0):
                qv = wp.cross(tv, e1)
                v = wp.dot(d, qv) * inv
                if v >= real(0.0) and u + v <= real(1.0):
                    t = wp.dot(e2, qv) * inv
                    if t > tmin and t < tmax:
                        hit = True
        return hit, t, u, v

    return wp.func(named(fn, f"rt_moller_trumbore_{T.sfx}"))


@functools.lru_cache(maxsize=None)
def watertight(T: Types):
    real, vec3 = T.real, T.vec3
    F32 = T.name == "float32"

    def fn(o: vec3, d: vec3, a: vec3, b: vec3, c: vec3, tmin: real, tmax: real):
        # Woop, Benthin & Wald 2013: shear/scale so the ray is +z, then 2D edge functions.
        # An edge function that is exactly 0 is recomputed in double (float32 only), and a ray
        # through a shared edge/vertex is accepted when all signs agree (or are zero): no leaks.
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
        sx = d[kx] / d[kz]
        sy = d[ky] / d[kz]
        sz = real(1.0) / d[kz]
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

    return wp.func(named(fn, f"rt_watertight_{T.sfx}"))


def triangle_test(T: Types, intersector: str):
    if intersector == "moller_trumbore":
        return moller_trumbore(T)
    if intersector == "watertight":
        return watertight(T)
    raise ValueError(f"intersector must be 'watertight' or 'moller_trumbore', got {intersector!r}")
