"""Ray-primitive tests, one factory per precision: sphere (quadratic), Moller-Trumbore and
watertight (Woop, Benthin & Wald 2013, shared: ``rastray.impls.warp_common.triangle``)
ray-triangle tests.

Every test takes a ray (o, d), an open interval (tmin, tmax) and returns ``(hit, t, u, v)``;
triangle barycentrics follow Mitsuba: p = (1 - u - v) A + u B + v C.

No ``from __future__ import annotations`` here: Warp reads the annotations, and the factory's
types are closure variables.
"""
import functools

import warp as wp

from rastray.impls.warp_common.triangle import watertight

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


def triangle_test(T: Types, intersector: str):
    if intersector == "moller_trumbore":
        return moller_trumbore(T)
    if intersector == "watertight":
        return watertight(T)
    raise ValueError(f"intersector must be 'watertight' or 'moller_trumbore', got {intersector!r}")
