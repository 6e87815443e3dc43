"""The stability suite: sweep one quantity toward its extreme, measure every renderer setting
against an exact answer, and record where it breaks.

Sweeps (grids in ``scenes/suites/stability.toml``, generators in ``rastray.scenes.stability``):

==================  ===========================  ==================================  ===============
sweep               swept parameter              error metric                        who
==================  ===========================  ==================================  ===============
leak_translate      translation (T, T, T)        leak_share (rays hitting nothing)   ray tracers
leak_scale          mesh scale                   leak_share                          ray tracers
tiny_triangles      triangle size                miss_share (rays via centroid)      ray tracers
needle_triangles    aspect ratio                 miss_share                          ray tracers
grazing             ray/surface angle (rad)      wrong_share (miss/false hit/bad t)  ray tracers
self_intersection   coordinate magnitude         rehit_share (secondary rays)        ray tracers x
                                                                                     ray offset
far                 scene translation            silhouette_shift_px                 renderers
acne_scale          scene scale                  false_shadow_share                  renderers
acne_elevation      light elevation (deg)        false_shadow_share                  renderers
peterpan_scale      scene scale                  contact_gap_share                   (same renders)
peterpan_elevation  light elevation (deg)        contact_gap_share                   (same renders)
zfight              gap / predicted resolution   wrong_order_share                   rasterizer x
                                                                                     depth format
fill_rule           rotation (deg)               fill_error_share (twice + missed)   rasterizer
near_plane          one vertex's clip w          coverage_error_share                renderers
affine              depth ratio r                uv_err_max (share of uv span)       renderers
degenerate          case index (column case)     nan_values / refusal                renderers, trace
==================  ===========================  ==================================  ===============

Renderer settings per sweep come from the suite file (``[sweep.NAME.common.renderers]``), so
this module names no renderer beyond the two low-level APIs the issue defines: "ray tracers" are
``rastray.impls.warp_raytracer.trace`` (impl ``warp_raytracer``) and the numpy float32
/ float64 emulation of the same kernels in ``rastray.scenes.stability.exact`` (impl ``numpy_emulation``:
a cross-check that runs without Warp), each over intersector x precision.

One row per (sweep, impl, settings_label, variant, param_value): ``variant`` names fixed
parameters of a sub-series (e.g. ``z=100`` in zfight, empty elsewhere). ``broken`` is
``error_value > threshold`` (NaN counts as broken); ``breaking_point`` is the first param_value
along the listed sweep direction that is broken, the same on every row of the series
(sweep, impl, settings_label, variant), NaN if it never breaks. ``status`` is ``ok``,
``unavailable`` (renderer or API missing: ``message`` says why), ``unsupported`` or ``error``.

CLI: ``rastray stability --out RUN_DIR [--size small|full] [--sweep NAME ...]`` writes
``RUN_DIR/stability.parquet`` and ``.csv`` atomically.
"""
from __future__ import annotations

import dataclasses
import math
import os
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from rastray.scenes import stability as st
from rastray.scenes.stability import exact

COLUMNS = ["sweep", "impl", "settings_label", "variant", "param", "param_value", "error_metric",
           "error_value", "threshold", "broken", "breaking_point", "status", "message"]
SERIES = ["sweep", "impl", "settings_label", "variant"]

INTERSECTORS = ("watertight", "moller_trumbore")
PRECISIONS = ("float32", "float64")
OFFSETS = ("none", "epsilon", "scale_aware")
RAY_EPSILON = 1e-4   # the raytracer's default ray_epsilon


# ------------------------------------------------------------------ ray tracers (ray-level API)
@dataclass
class Tracer:
    """``fn(positions, indices, origins, directions, tmin, count_all) -> dict(t, prim, hits)``."""

    impl: str
    intersector: str
    precision: str
    fn: Callable

    @property
    def label(self) -> str:
        return f"intersector={self.intersector},precision={self.precision}"

    @property
    def dtype(self):
        return np.float32 if self.precision == "float32" else np.float64

    def __call__(self, positions, indices, origins, directions, *, tmin=0.0, count_all=False):
        return self.fn(positions, indices, origins, directions, tmin=tmin, count_all=count_all)


def _warp_trace():
    try:
        from rastray.impls.warp_raytracer.trace import trace
        return trace, ""
    except Exception as exc:  # missing or broken: reported as 'unavailable' rows
        return None, f"rastray.impls.warp_raytracer.trace: {type(exc).__name__}: {exc}"


def tracers(impls: tuple[str, ...] = ("warp_raytracer", "numpy_emulation")) -> tuple[list, list]:
    """(available tracers, [(impl, reason)] unavailable)."""
    out, missing = [], []
    for impl in impls:
        if impl == "numpy_emulation":
            for i in INTERSECTORS:
                for p in PRECISIONS:
                    def fn(P, I, o, d, *, tmin, count_all, _i=i, _p=p):
                        return exact.intersect(P, I, o, d, method=_i, dtype=np.dtype(_p), tmin=tmin)
                    out.append(Tracer(impl, i, p, fn))
        elif impl == "warp_raytracer":
            trace, why = _warp_trace()
            if trace is None:
                missing.append((impl, why))
                continue
            for i in INTERSECTORS:
                for p in PRECISIONS:
                    def fn(P, I, o, d, *, tmin, count_all, _i=i, _p=p):
                        return trace(P, I, o, d, intersector=_i, precision=_p, accel="bvh",
                                     tmin=tmin, count_all=count_all)
                    out.append(Tracer(impl, i, p, fn))
        else:
            missing.append((impl, "not a ray-level tracer"))
    return out, missing


# ------------------------------------------------------------------ renderers (scene-level API)
@dataclass
class Setting:
    impl: str
    values: dict
    variant_label: str = ""     # extra label not in Settings (e.g. coords=camera_relative)

    @property
    def label(self) -> str:
        s = ",".join(f"{k}={v}" for k, v in self.values.items()) or "default"
        return f"{s},{self.variant_label}" if self.variant_label else s


def render(setting: Setting, scene):
    """Render ``scene`` with a registered renderer; returns (frame, status, message)."""
    from rastray.impls import base
    try:
        cls = base.get(setting.impl)
    except Exception as exc:
        return None, "unavailable", f"{type(exc).__name__}: {exc}"
    ok, why = cls.available()
    if not ok:
        return None, "unavailable", why
    names = {f.name for f in dataclasses.fields(cls.Settings)}
    unknown = sorted(set(setting.values) - names)
    if unknown:
        return None, "unavailable", f"{cls.__name__}.Settings has no field(s) {unknown}"
    try:
        r = cls(cls.Settings(**setting.values))
        missing = r.supports(scene)
        if missing:
            return None, "unsupported", "missing features: " + ", ".join(missing)
        try:
            r.setup(scene)
            r.render()
            f = r.frame()
        finally:
            r.close()
        return f, "ok", ""
    except Exception as exc:
        tb = traceback.format_exception_only(type(exc), exc)[-1].strip()
        return None, "error", tb[:300]


# ------------------------------------------------------------------ rows
def _row(sweep, impl, label, param, value, metric, err, thr, *, variant="", status="ok",
         message="", broken=None, **extra) -> dict:
    err = float(err) if err is not None else float("nan")
    if broken is None:
        broken = bool(not (err <= thr)) if status == "ok" else False
    return dict(sweep=sweep, impl=impl, settings_label=label, variant=variant, param=param,
                param_value=float(value), error_metric=metric, error_value=err,
                threshold=float(thr), broken=bool(broken), status=status, message=message, **extra)


def _cast(a, dtype):
    return np.asarray(a, np.float64).astype(dtype).astype(np.float64)


# ------------------------------------------------------------------ sweeps 1-3, 6: ray sets
def sweep_leak(spec, ctx, *, name):
    pos, idx = st.perturbed_sphere(spec["subdiv"], spec["amp"], seed=1)
    d, kind = st.leak_rays(pos, idx, spec["random_rays"], seed=2)
    rows = []
    param = "translation" if name == "leak_translate" else "scale"
    for tr in ctx["tracers"]:
        for v in spec["values"]:
            if param == "translation":
                world, o = pos + v, np.full(3, v)
            else:
                world, o = pos * v, np.zeros(3)
            r = tr(world, idx, o, d, count_all=True)
            hits = np.asarray(r["hits"])
            if hits.min() < 0:   # tracer does not count: closest hit only
                hits = np.isfinite(r["t"]).astype(int)
            leak = ~np.isfinite(r["t"])
            wn = st.winding_number(_cast(world, tr.dtype), idx, _cast(o, tr.dtype))
            rows.append(_row(name, tr.impl, tr.label, param, v, "leak_share", leak.mean(),
                             spec["threshold"], rays=len(d), leaks=int(leak.sum()),
                             double_hits=int((hits > 1).sum()),
                             leaks_random=int(leak[kind == "random"].sum()),
                             leaks_edge=int(leak[kind == "edge"].sum()),
                             leaks_vertex=int(leak[kind == "vertex"].sum()),
                             winding_number=wn))
    return rows


def sweep_small(spec, ctx, *, name):
    rows = []
    cache: dict = {}
    needle = name == "needle_triangles"
    for tr in ctx["tracers"]:
        for v in spec["values"]:
            size, aspect = (spec["size"], v) if needle else (v, 1.0)
            P, I, d = st.small_triangles(size, aspect, spec["triangles"], seed=3)
            r = tr(P, I, np.zeros(3), d)
            own = np.asarray(r["prim"]) == np.arange(len(I))
            key = (size, aspect, tr.precision)
            if key not in cache:      # float64 answer for the input rounded to the precision
                ex = exact.intersect(_cast(P, tr.dtype), I, np.zeros(3), _cast(d, tr.dtype))
                cache[key] = ex["prim"] == np.arange(len(I))
            ex_own = cache[key]
            rows.append(_row(name, tr.impl, tr.label, "aspect" if needle else "size", v,
                             "miss_share", 1.0 - own.mean(), spec["threshold"], rays=len(I),
                             hits=int(own.sum()), hit_rate_exact_input=float(ex_own.mean())))
    return rows


def sweep_grazing(spec, ctx, *, name="grazing"):
    rows = []
    for tr in ctx["tracers"]:
        for v in spec["values"]:
            P, I, o, d, should = st.grazing_rays(v, spec["rays"], seed=4)
            t_true = np.where(should, 1.0, np.inf)          # exact by construction (float64)
            ex = exact.intersect(P, I, o, d)                 # float64 cross-check of the design
            r = tr(P, I, o, d)
            t = np.asarray(r["t"], np.float64)
            hit = np.isfinite(t)
            with np.errstate(invalid="ignore"):
                terr = np.where(should & hit, np.abs(t - t_true), np.nan)
            bad_t = should & hit & (terr > spec["t_tol"])
            wrong = (should & ~hit) | (~should & hit) | bad_t
            both = should & hit
            rows.append(_row(name, tr.impl, tr.label, "angle_rad", v, "wrong_share", wrong.mean(),
                             spec["threshold"], rays=len(d), misses=int((should & ~hit).sum()),
                             false_hits=int((~should & hit).sum()), bad_t=int(bad_t.sum()),
                             t_rel_err_max=float(np.nanmax(terr)) if both.any() else np.nan,
                             t_rel_err_median=float(np.nanmedian(terr)) if both.any() else np.nan,
                             design_mismatch_f64=int((np.isfinite(ex["t"]) != should).sum())))
    return rows


def offset_origin(p, n, method: str, dtype, eps: float = RAY_EPSILON):
    """Origin of a secondary ray leaving hit point ``p`` on the side of normal ``n`` (unit,
    pointing to the outgoing side), in ``dtype``: 'none' (p itself), 'epsilon' (p + eps n) or
    'scale_aware' (Wachter & Binder, Ray Tracing Gems ch. 6: a few hundred ulps of p along n,
    a fixed 1/65536 near the origin; float64 uses the same ulp count and a 2^-29 smaller fixed
    offset)."""
    dtype = np.dtype(dtype)
    p = np.asarray(p, dtype)
    n = np.asarray(n, np.float64)
    if method == "none":
        return p
    if method == "epsilon":
        return (p + (eps * n).astype(dtype)).astype(dtype)
    if method != "scale_aware":
        raise ValueError(f"unknown offset method {method!r}")
    ity = np.int32 if dtype == np.float32 else np.int64
    origin, float_scale = (1 / 32, 1 / 65536) if dtype == np.float32 else (1 / 32, 2.0 ** -45)
    of_i = (256.0 * n).astype(ity)
    pi = p.view(ity)
    pi = (pi + np.where(p < 0, -of_i, of_i)).astype(ity).view(dtype)
    return np.where(np.abs(p) < origin, (p + (float_scale * n).astype(dtype)).astype(dtype), pi)


def sweep_selfhit(spec, ctx, *, name="self_intersection"):
    rows = []
    for v in spec["values"]:
        P, I, o, d, mag = st.scattered_triangles(spec["triangles"], v / 10 ** 0.5, v * 10 ** 0.5,
                                                 seed=5)
        tri = P.reshape(-1, 3, 3)
        ng = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        ng /= np.linalg.norm(ng, axis=1, keepdims=True)
        rng = np.random.default_rng(6)
        for tr in ctx["tracers"]:
            ft = tr.dtype
            r = tr(P, I, o, d)
            own = np.asarray(r["prim"]) == np.arange(len(I))
            t = np.where(own, np.asarray(r["t"]), 0).astype(ft)
            p = (o.astype(ft) + t[:, None] * d.astype(ft)).astype(ft)   # hit point, in precision
            side = -np.sign(np.einsum("ij,ij->i", d, ng))[:, None] * ng  # toward the viewer
            refl = d - 2 * np.einsum("ij,ij->i", d, side)[:, None] * side
            jit = refl + 0.5 * rng.normal(size=refl.shape)
            jit = np.where((np.einsum("ij,ij->i", jit, side) > 0.05)[:, None], jit, refl)
            jit /= np.linalg.norm(jit, axis=1, keepdims=True)
            for m in OFFSETS:
                o2 = offset_origin(p, side, m, ft)
                r2 = tr(P, I, o2.astype(np.float64), jit)
                rehit = own & (np.asarray(r2["prim"]) == np.arange(len(I)))
                n_ok = int(own.sum())
                # no primary hit (e.g. a determinant epsilon drops the triangles): unmeasurable
                rows.append(_row(name, tr.impl, f"{tr.label},ray_offset={m}", "magnitude", v,
                                 "rehit_share", rehit.sum() / n_ok if n_ok else np.nan,
                                 spec["threshold"], broken=bool(n_ok and rehit.sum() / n_ok >
                                                               spec["threshold"]),
                                 message="" if n_ok else "no primary ray hit its triangle",
                                 rays=n_ok, rehits=int(rehit.sum())))
    return rows


# ------------------------------------------------------------------ scene helpers
def _shape_index(scene, prim):
    """Shape index of each global prim id (-1 stays -1)."""
    offs = np.asarray(scene.prim_offsets)
    prim = np.asarray(prim)
    return np.where(prim >= 0, np.searchsorted(offs, prim, side="right") - 1, -1)


def exact_primary(scene, spp: int = 1) -> dict:
    """Float64 exact primary visibility of a triangle-only scene at the pixel centres:
    t (H, W), prim (H, W) global ids, u, v, the rays (o, d) and view depth."""
    o, d = scene.camera.rays(spp)
    H, W = d.shape[:2]
    d = d[:, :, 0, :].reshape(-1, 3)
    Ps, Is = [], []
    base = 0
    for s in scene.shapes:
        Ps.append(s.positions)
        Is.append(s.indices + base)
        base += len(s.positions)
    r = exact.intersect(np.vstack(Ps), np.vstack(Is), o, d)
    f = scene.camera.basis()[0]
    depth = r["t"] * (d @ f)
    return dict(t=r["t"].reshape(H, W), prim=r["prim"].reshape(H, W), u=r["u"].reshape(H, W),
                v=r["v"].reshape(H, W), origin=o, dirs=d.reshape(H, W, 3),
                depth=depth.reshape(H, W))


def _boundary(shape_img):
    a = shape_img
    b = np.zeros(a.shape, bool)
    b[:-1] |= a[:-1] != a[1:]
    b[1:] |= a[1:] != a[:-1]
    b[:, :-1] |= a[:, :-1] != a[:, 1:]
    b[:, 1:] |= a[:, 1:] != a[:, :-1]
    return b


def _nan_count(frame) -> int:
    n = 0
    for k in ("rgb", "depth", "normal"):
        a = getattr(frame, k, None)
        if a is None:
            continue
        a = np.asarray(a)
        n += int(np.isnan(a).sum())
        if k != "depth":
            n += int(np.isinf(a).sum())
    return n


def _unavailable_rows(name, setting, param, values, metric, thr, status, msg, variant=""):
    return [_row(name, setting.impl, setting.label, param, v, metric, np.nan, thr, variant=variant,
                 status=status, message=msg) for v in values]


# ------------------------------------------------------------------ sweep 4: far from the origin
def sweep_far(spec, ctx, *, name="far"):
    rows = []
    res = spec["res"]
    base_scene = st.far_scene(0, res)
    for s in ctx["settings"](spec):
        base, status, msg = render(s, base_scene)
        if base is None:
            rows += _unavailable_rows(name, s, "translation", spec["values"], "silhouette_shift_px",
                                      spec["threshold"], status, msg)
            continue
        sh0 = _shape_index(base_scene, base.prim_id)
        edge = max(1, int(_boundary(sh0).sum()))
        for v in spec["values"]:
            sc = st.far_scene(v, res)
            if "camera_relative" in s.variant_label:
                # camera-relative coordinates: subtract the eye in float64 on the host
                sc = sc.translated(-np.asarray(sc.camera.eye))
            f, status, msg = render(s, sc)
            if f is None:
                rows += _unavailable_rows(name, s, "translation", [v], "silhouette_shift_px",
                                          spec["threshold"], status, msg)
                continue
            sh = _shape_index(sc, f.prim_id)
            diff = int((sh != sh0).sum())
            rgb_rmse = float(np.sqrt(np.mean((np.nan_to_num(f.rgb, nan=1e3).astype(np.float64)
                                              - base.rgb) ** 2)))
            rows.append(_row(name, s.impl, s.label, "translation", v, "silhouette_shift_px",
                             diff / edge, spec["threshold"], mismatched_pixels=diff,
                             silhouette_pixels=edge, rgb_rmse=rgb_rmse, nan_values=_nan_count(f)))
    return rows


# ------------------------------------------------------------------ sweep 5: shadows
def exact_shadow(scene):
    """Exact float64 direct-light visibility of the ground pixels of a ``shadow_scene``:
    (ground mask (H, W), visible (H, W) bool). The shadow ray is tested against the box only,
    so the ground cannot shadow itself (the answer an offset method should reproduce)."""
    ep = exact_primary(scene)
    ground = ep["prim"] >= 0
    ground &= _shape_index(scene, ep["prim"]) == 0
    p = ep["origin"] + ep["t"][..., None] * ep["dirs"]
    wi = -np.asarray(scene.lights[0].direction)
    box = scene.shapes[1]
    pts = p[ground]
    r = exact.intersect(box.positions, box.indices, pts, np.broadcast_to(wi, pts.shape))
    vis = np.zeros(ground.shape, bool)
    vis[ground] = ~np.isfinite(r["t"])
    return ground, vis, ep


def sweep_shadow(spec, ctx, *, name):
    rows = []
    by_scale = name == "acne_scale"
    param = "scale" if by_scale else "elevation_deg"
    gap_name = name.replace("acne", "peterpan")
    for s in ctx["settings"](spec):
        for v in spec["values"]:
            scale, elev = (v, spec["elevation"]) if by_scale else (spec["scale"], v)
            sc = st.shadow_scene(scale, elev, spec["res"])
            f, status, msg = render(s, sc)
            if f is None:
                rows += _unavailable_rows(name, s, param, [v], "false_shadow_share",
                                          spec["threshold"], status, msg)
                rows += _unavailable_rows(gap_name, s, param, [v], "contact_gap_share",
                                          spec["gap_threshold"], status, msg)
                continue
            ground, vis, _ = exact_shadow(sc)
            lit = 0.8 * math.sin(math.radians(elev))         # albedo/pi * E * cos, E = pi
            on = ground & (_shape_index(sc, f.prim_id) == 0)
            V = np.nan_to_num(np.asarray(f.rgb, np.float64).mean(-1), nan=-1.0) / lit
            n_lit, n_sh = int((on & vis).sum()), int((on & ~vis).sum())
            false_sh = int((on & vis & (V < 0.5)).sum())
            gap = int((on & ~vis & (V > 0.5)).sum())
            common = dict(ground_pixels=int(on.sum()), lit_pixels=n_lit, shadow_pixels=n_sh,
                          falsely_shadowed=false_sh, falsely_lit=gap, nan_values=_nan_count(f))
            rows.append(_row(name, s.impl, s.label, param, v, "false_shadow_share",
                             false_sh / n_lit if n_lit else np.nan, spec["threshold"], **common))
            gshare = gap / n_sh if n_sh else np.nan
            rows.append(_row(gap_name, s.impl, s.label, param, v, "contact_gap_share", gshare,
                             spec["gap_threshold"], broken=bool(gshare > spec["gap_threshold"]),
                             **common))
    return rows


# ------------------------------------------------------------------ sweep 7: z-fighting
DEPTH_FORMATS = ("unorm24", "float32", "reversed_float32", "float64")


def sweep_zfight(spec, ctx, *, name="zfight"):
    rows = []
    near = spec["near"]
    for s in ctx["settings"](spec):
        fmt = s.values.get("depth_format", "float32")
        for z in spec["depths"]:
            far = 200.0 * z
            res_z = st.depth_resolution(fmt, z, near, far)
            variant = f"z={z:g}"
            for k in spec["values"]:
                gap = k * res_z
                wrong = None
                status, msg = "ok", ""
                for front_first in (False, True):
                    sc = st.coplanar_scene(z, gap, front_first=front_first, res=spec["res"],
                                           near=near, spread=60 * res_z, far=far)
                    f, status, msg = render(s, sc)
                    if f is None:
                        break
                    back = 0 if not front_first else 1
                    w = _shape_index(sc, f.prim_id) == back
                    wrong = w if wrong is None else (wrong | w)
                if wrong is None or status != "ok":
                    rows += _unavailable_rows(name, s, "gap_over_resolution", [k],
                                              "wrong_order_share", spec["threshold"], status, msg,
                                              variant)
                    continue
                rows.append(_row(name, s.impl, s.label, "gap_over_resolution", k,
                                 "wrong_order_share", wrong.mean(), spec["threshold"],
                                 variant=variant, depth=z, gap=gap, predicted_resolution=res_z,
                                 wrong_pixels=int(wrong.sum())))
    return rows


# ------------------------------------------------------------------ sweep 8: fill rule
def _rasterize_api():
    try:
        from rastray.impls.warp_rasterizer import rasterize
        return rasterize, ""
    except Exception as exc:
        try:
            from rastray.impls.warp_rasterizer.raster import rasterize
            return rasterize, ""
        except Exception:
            return None, f"rastray.impls.warp_rasterizer.rasterize: {type(exc).__name__}: {exc}"


def sweep_fill(spec, ctx, *, name="fill_rule"):
    rows = []
    if "warp_rasterizer" not in ctx.get("impls", ("warp_rasterizer",)):
        return rows
    rasterize, why = _rasterize_api()
    res = spec["res"]
    label = "default"
    variants = [("w=1", None, False), ("w=[0.1,4]", (0.1, 4.0), False),
                ("snapped,w=1", None, True), ("snapped,w=[0.1,4]", (0.1, 4.0), True)]
    for wlab, wr, snap in variants:
        if rasterize is None:
            rows += [_row(name, "warp_rasterizer", label, "angle_deg", v, "fill_error_share",
                          np.nan, spec["threshold"], variant=wlab, status="unavailable",
                          message=why) for v in spec["values"]]
            continue
        for v in spec["values"]:
            clip, idx, ndc = st.shared_edge_quads(v, spec["grid"], res, res, wr, seed=7, snap=snap)
            inside, ambiguous = st.generators.coverage_truth(ndc, idx, res, res)
            try:
                count = ctx["rasterize"](rasterize, clip, idx, res, res)["count"]
            except Exception as exc:
                rows.append(_row(name, "warp_rasterizer", label, "angle_deg", v,
                                 "fill_error_share", np.nan, spec["threshold"], variant=wlab,
                                 status="error", message=f"{type(exc).__name__}: {exc}"[:300]))
                continue
            twice = int((count > 1).sum())
            missed = int((inside & (count == 0)).sum())
            outside = int((~inside & ~ambiguous & (count > 0)).sum())
            n_in = max(1, int(inside.sum()))
            rows.append(_row(name, "warp_rasterizer", label, "angle_deg", v, "fill_error_share",
                             (twice + missed + outside) / n_in, spec["threshold"], variant=wlab,
                             covered_pixels=int(inside.sum()), boundary_pixels=int(ambiguous.sum()),
                             drawn_twice=twice, missed=missed, drawn_outside=outside))
    return rows


# ------------------------------------------------------------------ sweep 9: near plane
def sweep_near(spec, ctx, *, name="near_plane"):
    rows = []
    near = spec["near"]
    truth = {}
    for v in spec["values"]:
        sc = st.near_plane_scene(v, spec["res"], near)
        ep = exact_primary(sc)
        truth[v] = (sc, (ep["prim"] >= 0) & (ep["depth"] > near))
    for s in ctx["settings"](spec):
        for v in spec["values"]:
            sc, cov = truth[v]
            f, status, msg = render(s, sc)
            if f is None:
                rows += _unavailable_rows(name, s, "w", [v], "coverage_error_share",
                                          spec["threshold"], status, msg)
                continue
            got = np.asarray(f.prim_id) >= 0
            nans = _nan_count(f)
            err = 1.0 if nans else float((got != cov).mean())
            rows.append(_row(name, s.impl, s.label, "w", v, "coverage_error_share", err,
                             spec["threshold"], nan_values=nans, expected_pixels=int(cov.sum()),
                             covered_pixels=int(got.sum()), wrong_pixels=int((got != cov).sum())))
    return rows


# ------------------------------------------------------------------ sweep 10: affine
def exact_uv(scene):
    """Exact float64 uv (H, W, 2) of the floor at the pixel centres (NaN on a miss)."""
    ep = exact_primary(scene)
    m = scene.shapes[0]
    prim = ep["prim"]
    uv = np.full(prim.shape + (2,), np.nan)
    hit = prim >= 0
    tri = m.indices[prim[hit]]
    u, v = ep["u"][hit][:, None], ep["v"][hit][:, None]
    uv[hit] = (1 - u - v) * m.uvs[tri[:, 0]] + u * m.uvs[tri[:, 1]] + v * m.uvs[tri[:, 2]]
    return uv


def sweep_affine(spec, ctx, *, name="affine"):
    rows = []
    tex = st.uv_ramp_texture()
    span = st.generators.UV_HI - st.generators.UV_LO
    cache = {}
    for s in ctx["settings"](spec):
        for v in spec["values"]:
            sc = st.floor_scene(v, spec["res"], tex)
            if v not in cache:
                cache[v] = exact_uv(sc)
            uv = cache[v]
            f, status, msg = render(s, sc)
            if f is None:
                rows += _unavailable_rows(name, s, "depth_ratio", [v], "uv_err_max",
                                          spec["threshold"], status, msg)
                continue
            got = np.asarray(f.rgb, np.float64)[..., :2]
            m = np.isfinite(uv[..., 0]) & (np.asarray(f.prim_id) >= 0)
            err = np.abs(got[m] - uv[m]).max() / span if m.any() else np.nan
            rows.append(_row(name, s.impl, s.label, "depth_ratio", v, "uv_err_max", err,
                             spec["threshold"], predicted_affine=st.affine_uv_error(v),
                             pixels=int(m.sum()), nan_values=_nan_count(f)))
    return rows


# ------------------------------------------------------------------ sweep 11: degenerate input
INVALID_CASES = ("all_collinear", "nan_position", "inf_position", "nan_camera")


def degenerate_ray_cases():
    """(name, positions, indices, origins, directions): nasty rays against a unit triangle."""
    P = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float64)
    I = np.array([[0, 1, 2]])
    z = np.array([[0.25, 0.25, 1.0]])
    return [
        ("zero_direction_components", P, I, np.repeat(z, 3, 0),
         np.array([[0, 0, -1.0], [0, 0, 1.0], [1e-30, 0, -1.0]])),
        ("zero_direction", P, I, z, np.zeros((1, 3))),
        ("origin_on_surface", P, I, np.array([[0.25, 0.25, 0], [0, 0, 0], [0.5, 0, 0], [0.5, 0.5, 0]]),
         np.array([[0, 0.3, -1.0], [0.1, 0.2, 1.0], [0, 1, 0], [0.3, 0.3, 0.0]])),
        ("collinear_triangle", np.array([[0, 0, 0], [1, 1, 0], [2, 2, 0]], np.float64), I,
         np.array([[1, 1, 1.0], [0.5, 0.7, 1]]), np.array([[0, 0, -1.0], [0, 0, -1]])),
        ("nan_origin", P, I, np.array([[np.nan, 0.2, 1.0]]), np.array([[0, 0, -1.0]])),
    ]


def sweep_degenerate(spec, ctx, *, name="degenerate"):
    rows = []
    cases = st.degenerate_cases(spec["res"])
    built = []
    for i, (case, build) in enumerate(cases):
        try:
            built.append((i, case, build(), ""))
        except Exception as exc:     # SceneError expected for the invalid ones
            built.append((i, case, None, f"{type(exc).__name__}: {exc}"))
    for s in ctx["settings"](spec):
        for i, case, sc, err in built:
            invalid = case in INVALID_CASES
            common = dict(case=case, expected="refuse" if invalid else "render")
            if sc is None:
                ok = invalid and err.startswith("SceneError")
                rows.append(_row(name, s.impl, s.label, "case", i, "nan_values", 0 if ok else 1,
                                 spec["threshold"], outcome="refused", message=err[:300], **common))
                continue
            if invalid:
                rows.append(_row(name, s.impl, s.label, "case", i, "nan_values", 1,
                                 spec["threshold"], outcome="accepted", **common))
                continue
            f, status, msg = render(s, sc)
            if f is None:
                rows.append(_row(name, s.impl, s.label, "case", i, "nan_values", np.nan,
                                 spec["threshold"], status=status, message=msg, outcome=status,
                                 **common))
                continue
            rows.append(_row(name, s.impl, s.label, "case", i, "nan_values", _nan_count(f),
                             spec["threshold"], outcome="rendered", **common))
    # ray level: every tracer must return a finite t or inf, never NaN
    for tr in ctx["tracers"]:
        for j, (case, P, I, o, d) in enumerate(degenerate_ray_cases()):
            try:
                r = tr(P, I, o, d, count_all=True)
                t = np.asarray(r["t"], np.float64)
                bad = int(np.isnan(t).sum())
                rows.append(_row(name, tr.impl, tr.label, "case", len(cases) + j, "nan_values",
                                 bad, spec["threshold"], case=case, expected="no_nan",
                                 outcome="traced", hits_found=int(np.isfinite(t).sum())))
            except Exception as exc:
                rows.append(_row(name, tr.impl, tr.label, "case", len(cases) + j, "nan_values",
                                 0, spec["threshold"], case=case, expected="no_nan",
                                 outcome="refused", message=f"{type(exc).__name__}: {exc}"[:300]))
    return rows


# ------------------------------------------------------------------ registry and runner
SWEEPS: dict[str, Callable] = {
    "leak_translate": lambda s, c: sweep_leak(s, c, name="leak_translate"),
    "leak_scale": lambda s, c: sweep_leak(s, c, name="leak_scale"),
    "tiny_triangles": lambda s, c: sweep_small(s, c, name="tiny_triangles"),
    "needle_triangles": lambda s, c: sweep_small(s, c, name="needle_triangles"),
    "grazing": lambda s, c: sweep_grazing(s, c),
    "self_intersection": lambda s, c: sweep_selfhit(s, c),
    "far": lambda s, c: sweep_far(s, c),
    "acne_scale": lambda s, c: sweep_shadow(s, c, name="acne_scale"),
    "acne_elevation": lambda s, c: sweep_shadow(s, c, name="acne_elevation"),
    "zfight": lambda s, c: sweep_zfight(s, c),
    "fill_rule": lambda s, c: sweep_fill(s, c),
    "near_plane": lambda s, c: sweep_near(s, c),
    "affine": lambda s, c: sweep_affine(s, c),
    "degenerate": lambda s, c: sweep_degenerate(s, c),
}

def _default_rasterize(rasterize, clip, idx, width, height):
    """Call the rasterizer's low-level API; returns dict(count=(H, W) int coverage counts)."""
    out = rasterize(clip, idx, width, height, None, count_writes=True)
    if isinstance(out, dict):
        c = out.get("count", out.get("coverage", out.get("writes")))
    else:
        c = getattr(out, "count", None)
        if c is None:
            c = getattr(out, "coverage", None)
    if c is None:
        raise RuntimeError(f"rasterize returned {type(out).__name__} without coverage counts")
    c = np.asarray(c)
    return dict(count=c[..., 0] if c.ndim == 3 else c)


def make_context(impls: tuple[str, ...] | None = None) -> dict:
    impls = tuple(impls) if impls else ("warp_raytracer", "warp_rasterizer", "numpy_emulation")
    trs, _missing = tracers(tuple(i for i in impls if i in ("warp_raytracer", "numpy_emulation")))

    def settings(spec):
        """The suite's renderer settings of one sweep: ``renderers = { IMPL = [ {...}, ... ] }``
        (``coords`` is a harness option, not a renderer setting)."""
        out = []
        for impl, sweep in spec.get("renderers", {}).items():
            if impl not in impls:
                continue
            for values in sweep:
                values = dict(values)
                coords = values.pop("coords", "")
                out.append(Setting(impl, values, f"coords={coords}" if coords else ""))
        return out

    return {"tracers": trs, "settings": settings, "rasterize": _default_rasterize,
            "missing_tracers": _missing, "impls": impls}


def breaking_points(df):
    """Fill ``breaking_point``: per series (SERIES), the first broken param_value in row order."""
    import pandas as pd

    df = df.copy()
    bp = pd.Series(np.nan, index=df.index)
    for _, g in df.groupby(SERIES, sort=False, dropna=False):
        br = g[g["broken"].astype(bool)]
        if len(br):
            bp.loc[g.index] = br["param_value"].iloc[0]
    df["breaking_point"] = bp.astype(float)
    return df


def run(size: str = "small", sweeps=None, impls=None, ctx=None, progress=None):
    """Run the named sweeps (all by default) at ``size``; returns a pandas DataFrame."""
    import pandas as pd

    suite = st.load_suite(size)
    names = list(sweeps) if sweeps else list(SWEEPS)
    unknown = [n for n in names if n not in SWEEPS]
    if unknown:
        raise ValueError(f"unknown sweep(s) {unknown}; known: {sorted(SWEEPS)}")
    ctx = ctx or make_context(impls)
    rows: list[dict] = []
    for n in names:
        spec = suite[n]
        t0 = time.perf_counter()
        c = ctx
        if not spec.get("emulate", True):   # the numpy emulation is slow on big ray sets
            c = dict(ctx, tracers=[t for t in ctx["tracers"] if t.impl != "numpy_emulation"])
        try:
            got = SWEEPS[n](spec, c)
        except Exception as exc:
            got = [_row(n, "-", "-", "-", np.nan, "-", np.nan, spec.get("threshold", 0),
                        status="error", message="".join(traceback.format_exception_only(
                            type(exc), exc)).strip()[:500])]
        for r in got:
            r["sweep_s"] = time.perf_counter() - t0
        rows += got
        if progress:
            progress(n, got, time.perf_counter() - t0)
    for impl, why in ctx.get("missing_tracers", []):
        rows.append(_row("tracers", impl, "-", "-", np.nan, "-", np.nan, 0, status="unavailable",
                         message=why))
    df = pd.DataFrame(rows)
    for c in COLUMNS:
        if c not in df:
            df[c] = np.nan
    df = breaking_points(df)
    df["series"] = (df["impl"].astype(str) + " " + df["settings_label"].astype(str) + " "
                    + df["variant"].fillna("").astype(str)).str.strip()
    extra = [c for c in df.columns if c not in COLUMNS]
    return df[COLUMNS + extra]


def write(df, out_dir) -> tuple[Path, Path]:
    """Write ``stability.parquet`` and ``stability.csv`` atomically (temp file + rename)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    pq, csv = out / "stability.parquet", out / "stability.csv"
    df = df.copy()
    for c in df.columns:     # mixed object columns (e.g. case names with NaN) as strings
        if df[c].dtype == object:
            df[c] = df[c].map(lambda x: x if isinstance(x, str) else ("" if x is None or
                                                                      (isinstance(x, float) and
                                                                       math.isnan(x)) else str(x)))
    for path, writer in ((pq, lambda p: df.to_parquet(p, index=False)),
                         (csv, lambda p: df.to_csv(p, index=False))):
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        writer(tmp)
        os.replace(tmp, path)
    return pq, csv


def summary(df) -> list[str]:
    """One line per series: its breaking point (or 'holds')."""
    lines = []
    ok = df[df["status"] == "ok"]
    for key, g in ok.groupby(SERIES, sort=False, dropna=False):
        bp = g["breaking_point"].iloc[0]
        where = "holds" if not np.isfinite(bp) else f"breaks at {g['param'].iloc[0]}={bp:g}"
        lines.append(f"{key[0]:<18} {key[1]:<16} {key[2]:<48} {key[3]:<10} {where}")
    bad = df[df["status"] != "ok"]
    for key, g in bad.groupby(["sweep", "impl", "settings_label", "status"], sort=False):
        lines.append(f"{key[0]:<18} {key[1]:<16} {key[2]:<48} {key[3]}: {g['message'].iloc[0]}")
    return lines


# ------------------------------------------------------------------ CLI
def add_cli(subparsers) -> None:
    """Register ``rastray stability --out RUN_DIR [--size small|full] [--sweep NAME ...]``."""
    p = subparsers.add_parser("stability", help="numerical stability sweeps (breaking points)",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, metavar="RUN_DIR", help="run directory to write")
    p.add_argument("--size", choices=("small", "full"), default="full")
    p.add_argument("--sweep", action="append", choices=sorted(SWEEPS), metavar="NAME",
                   help=f"run only these sweeps (repeatable): {', '.join(SWEEPS)}")
    p.add_argument("--impl", action="append", metavar="NAME",
                   help="restrict to these renderers (warp_raytracer, warp_rasterizer, "
                        "numpy_emulation)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cli)


def _cli(args) -> int:
    from rastray.harness import env
    env.prepare(quiet=True)
    import warnings
    warnings.filterwarnings("ignore", category=RuntimeWarning)

    def progress(name, rows, dt):
        if not args.quiet:
            print(f"[stability] {name}: {len(rows)} rows in {dt:.1f} s", flush=True)

    df = run(args.size, args.sweep, args.impl, progress=progress)
    pq, csv = write(df, args.out)
    if not args.quiet:
        for line in summary(df):
            print(line)
        print(f"wrote {pq} and {csv}")
    return 0 if (df["status"] != "error").all() else 1
