"""The visibility and whitted modes in the ``scalar_rgb`` variant: the same Mitsuba calls as
reference.py, one ray at a time in a Python loop (slow: ~10-50 us per call; for machines where
no LLVM variant works). Same conventions, same sample positions, same AOV rules.
"""
from __future__ import annotations

import numpy as np

from rastray.impls.base import Frame

from . import _mi
from .samples import primary_rays


def _shape_index(shape) -> int:
    return int(shape.id().split("_")[-1])  # convert.build names shapes shape_00000, ...


def _trace(ms, ray, max_depth: int, lit: bool):
    mi, dr = _mi.load()
    ctx = mi.BSDFContext()
    L = np.zeros(3)
    beta = np.ones(3)
    first = None
    for depth in range(max_depth + 1):
        si = ms.ray_intersect(ray)
        if first is None:
            first = si
        if not si.is_valid():
            break
        bsdf = si.bsdf(ray)
        if not mi.has_flag(bsdf.flags(), mi.BSDFFlags.Delta):
            if lit:
                for em in ms.emitters():
                    ds, spec = em.sample_direction(si, mi.Point2f(0.5, 0.5))
                    if ms.ray_test(si.spawn_ray_to(ds.p)):
                        continue
                    f = bsdf.eval(ctx, si, si.to_local(ds.d))
                    L += beta * np.asarray(f, np.float64) * np.asarray(spec, np.float64)
            else:
                L += beta * np.asarray(bsdf.eval_diffuse_reflectance(si), np.float64)
            break
        if depth == max_depth:
            break
        bs, w = bsdf.sample(ctx, si, 0.5, mi.Point2f(0.5, 0.5))
        beta = beta * np.asarray(w, np.float64)
        if not beta.any():
            break
        ray = si.spawn_ray(si.to_world(bs.wo))
    return L, first


def _aov(built, ray, si, out, i):
    depth, normal, pid, uv = out
    if not si.is_valid():
        return
    o = np.asarray(ray.o, np.float64)
    d = np.asarray(ray.d, np.float64)
    t = float(si.t) + float(np.linalg.norm(o - built.eye))
    depth[i] = t * float(d @ built.forward)
    normal[i] = np.asarray(si.sh_frame.n, np.float64)
    uv[i] = np.asarray(si.uv, np.float64)
    pid[i] = built.prim_offsets[_shape_index(si.shape)] + int(si.prim_index)


def _camera_ray(mi, o, d):
    return mi.Ray3f(mi.Point3f(*(float(x) for x in o)), mi.Vector3f(*(float(x) for x in d)))


def _frame(out, cam, rgb=None):
    depth, normal, pid, uv = out
    h, w = cam.height, cam.width
    frame = Frame(rgb=rgb, depth=depth.reshape(h, w).astype(np.float32),
                  normal=normal.reshape(h, w, 3).astype(np.float32),
                  prim_id=pid.reshape(h, w).astype(np.int32))
    return frame, uv.reshape(h, w, 2).astype(np.float32)


def _empty(n):
    return (np.full(n, np.inf), np.zeros((n, 3)), np.full(n, -1, np.int64), np.zeros((n, 2)))


def visibility_scalar(built, camera):
    mi, dr = _mi.load()
    n = camera.height * camera.width
    out = _empty(n)
    for i, (o, d) in enumerate(zip(*primary_rays(camera, 1, built.near))):
        ray = _camera_ray(mi, o, d)
        _aov(built, ray, built.mi_scene.ray_intersect(ray), out, i)
    return _frame(out, camera)


def whitted_scalar(built, scene, spp: int, max_depth: int):
    mi, dr = _mi.load()
    cam = scene.camera
    n = cam.height * cam.width
    out = _empty(n)
    o, d = primary_rays(cam, spp, built.near)
    o, d = o.reshape(n, spp, 3), d.reshape(n, spp, 3)
    acc = np.zeros((n, 3))
    lit = bool(scene.lights)
    for i in range(n):
        for k in range(spp):
            ray = _camera_ray(mi, o[i, k], d[i, k])
            L, si = _trace(built.mi_scene, ray, max_depth, lit)
            acc[i] += L
            if spp == 1:
                _aov(built, ray, si, out, i)
    rgb = (acc / spp).reshape(cam.height, cam.width, 3).astype(np.float32)
    if spp == 1:
        frame, uv = _frame(out, cam, rgb)
    else:
        frame, uv = visibility_scalar(built, cam)
        frame.rgb = rgb
    return frame, uv
