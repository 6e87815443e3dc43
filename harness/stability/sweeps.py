"""The sweep definitions: each pushes one quantity toward its extreme and returns rows
(:func:`rastray.harness.stability.rows.row`). ``SWEEPS[name](spec, subjects) -> list[dict]``:
``spec`` is the sweep's grid from ``scenes/suites/stability.toml`` (common + size), ``subjects``
the tracers, rasterizers and scene-level settings to measure (:mod:`.subjects`). No sweep names a
renderer: what it measures is whatever the registry offers.

Each sweep's outermost loop runs over its *units* (:attr:`Sweep.units`: tracers, settings, ...),
and a unit's rows depend on nothing another unit computes, so ``SWEEPS[name](spec, subjects,
part=k)`` gives the k-th unit's rows alone and the parts, concatenated in order, are the whole
sweep's rows: the runner spreads parts over processes (:mod:`.runner`). What several units of a
process would compute again (scenes, exact answers) is cached per process (``_cached``)."""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from rastray.scenes import stability as st
from rastray.scenes.stability import exact

from .rows import failed_rows, row
from .subjects import Setting, render
from .truth import (boundary, cast, exact_primary, exact_shadow, exact_uv, nan_count,
                    offset_origin, shape_index)

OFFSETS = ("none", "epsilon", "scale_aware")

# Per-process caches of what every unit of a sweep builds alike: scenes are frozen and the exact
# answers are read only, so sharing them changes no row. Keyed by the generator's arguments.
_cached = functools.lru_cache(maxsize=256)
_far_scene = _cached(st.far_scenes)


@_cached
def _shadow_truth(scale, elev, res):
    sc = st.shadow_scene(scale, elev, res)
    return sc, exact_shadow(sc)


@_cached
def _near_truth(v, res, near):
    sc = st.near_plane_scene(v, res, near)
    ep = exact_primary(sc)
    return sc, (ep["prim"] >= 0) & (ep["depth"] > near)


@_cached
def _affine_truth(v, res):
    sc = st.floor_scene(v, res, _uv_ramp())
    return sc, exact_uv(sc)


@_cached
def _uv_ramp():
    return st.uv_ramp_texture()


# ------------------------------------------------------------------ sweeps 1-3, 6: ray sets
def sweep_leak(spec, ctx, units, *, name):
    pos, idx = st.perturbed_sphere(spec["subdiv"], spec["amp"], seed=1)
    d, kind = st.leak_rays(pos, idx, spec["random_rays"], seed=2)
    rows = []
    param = "translation" if name == "leak_translate" else "scale"
    for tr in units:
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
            wn = st.winding_number(cast(world, tr.dtype), idx, cast(o, tr.dtype))
            rows.append(row(name, tr.impl, tr.label, param, v, "leak_share", leak.mean(),
                            spec["threshold"], rays=len(d), leaks=int(leak.sum()),
                            double_hits=int((hits > 1).sum()),
                            leaks_random=int(leak[kind == "random"].sum()),
                            leaks_edge=int(leak[kind == "edge"].sum()),
                            leaks_vertex=int(leak[kind == "vertex"].sum()),
                            winding_number=wn))
    return rows


def sweep_small(spec, ctx, units, *, name):
    rows = []
    cache: dict = {}
    needle = name == "needle_triangles"
    for tr in units:
        for v in spec["values"]:
            size, aspect = (spec["size"], v) if needle else (v, 1.0)
            P, I, d = st.small_triangles(size, aspect, spec["triangles"], seed=3)
            r = tr(P, I, np.zeros(3), d)
            own = np.asarray(r["prim"]) == np.arange(len(I))
            key = (size, aspect, tr.precision)
            if key not in cache:      # float64 answer for the input rounded to the precision
                ex = exact.intersect(cast(P, tr.dtype), I, np.zeros(3), cast(d, tr.dtype))
                cache[key] = ex["prim"] == np.arange(len(I))
            ex_own = cache[key]
            rows.append(row(name, tr.impl, tr.label, "aspect" if needle else "size", v,
                            "miss_share", 1.0 - own.mean(), spec["threshold"], rays=len(I),
                            hits=int(own.sum()), hit_rate_exact_input=float(ex_own.mean())))
    return rows


def sweep_grazing(spec, ctx, units, *, name="grazing"):
    rows = []
    for tr in units:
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
            rows.append(row(name, tr.impl, tr.label, "angle_rad", v, "wrong_share", wrong.mean(),
                            spec["threshold"], rays=len(d), misses=int((should & ~hit).sum()),
                            false_hits=int((~should & hit).sum()), bad_t=int(bad_t.sum()),
                            t_rel_err_max=float(np.nanmax(terr)) if both.any() else np.nan,
                            t_rel_err_median=float(np.nanmedian(terr)) if both.any() else np.nan,
                            design_mismatch_f64=int((np.isfinite(ex["t"]) != should).sum())))
    return rows


def sweep_selfhit(spec, ctx, units, *, name="self_intersection"):
    """One unit: the jitter of the secondary rays is drawn per value, tracer after tracer."""
    rows = []
    for v in spec["values"]:
        P, I, o, d, mag = st.scattered_triangles(spec["triangles"], v / 10 ** 0.5, v * 10 ** 0.5,
                                                 seed=5)
        tri = P.reshape(-1, 3, 3)
        ng = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        ng /= np.linalg.norm(ng, axis=1, keepdims=True)
        rng = np.random.default_rng(6)
        for tr in ctx.tracers:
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
                rows.append(row(name, tr.impl, f"{tr.label},ray_offset={m}", "magnitude", v,
                                "rehit_share", rehit.sum() / n_ok if n_ok else np.nan,
                                spec["threshold"], broken=bool(n_ok and rehit.sum() / n_ok >
                                                                spec["threshold"]),
                                message="" if n_ok else "no primary ray hit its triangle",
                                rays=n_ok, rehits=int(rehit.sum())))
    return rows


# ------------------------------------------------------------------ sweep 4: far from the origin
def gate_threshold(rule: str = "psnr", bound: str = "fail_below", gate: str = "default") -> float:
    """A bound of the gate's thresholds file (``harness/thresholds/GATE.toml``), so a sweep
    breaks exactly where ``rastray gate`` would fail the same image."""
    import tomllib
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "thresholds" / f"{gate}.toml"
    try:
        return float(tomllib.loads(path.read_text())["rules"][rule][bound])
    except (OSError, KeyError, TypeError, ValueError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"{path}: rules.{rule}.{bound}: cannot read it ({exc})") from None


def sweep_far(spec, ctx, units, *, name="far"):
    """Each of the sweep's ``scenes`` (default ``lit``: ``lit_far_scene``, a Phong mesh, a mirror
    sphere, a checker floor, two point lights, shadows) translated by (T, T, T), against the same
    renderer's untranslated render: PSNR (peak 1, NaN counts as error), broken below the gate's
    PSNR threshold; ``variant`` is ``scene=NAME``. Also records the silhouette shift (pixels whose
    shape changed, per silhouette pixel)."""
    from rastray.harness.metrics import psnr

    rows = []
    res = spec["res"]
    thr = gate_threshold(spec.get("gate_rule", "psnr"))
    metric = "psnr_db"
    for scene_name, s in units:      # (scene, setting): the untranslated render once per unit
        variant = f"scene={scene_name}"
        base_scene = _far_scene(scene_name, 0, res)
        base, status, msg = render(s, base_scene)
        if base is None:
            rows += failed_rows(name, s.impl, s.label, "translation", spec["values"], metric,
                                thr, status, msg, variant)
            continue
        ref = np.asarray(base.rgb, np.float64)
        sh0 = shape_index(base_scene, base.prim_id) if base.prim_id is not None else None
        edge = max(1, int(boundary(sh0).sum())) if sh0 is not None else 0
        for v in spec["values"]:
            sc = _far_scene(scene_name, v, res)
            f, status, msg = render(s, sc)
            if f is None:
                rows += failed_rows(name, s.impl, s.label, "translation", [v], metric, thr,
                                    status, msg, variant)
                continue
            rgb = np.nan_to_num(np.asarray(f.rgb, np.float64), nan=1e3, posinf=1e3,
                                neginf=1e3)
            p = psnr(ref, rgb)
            extra = dict(rgb_rmse=float(np.sqrt(np.mean((rgb - ref) ** 2))),
                         nan_values=nan_count(f), pixels=int(ref.shape[0] * ref.shape[1]))
            if sh0 is not None and f.prim_id is not None:
                diff = int((shape_index(sc, f.prim_id) != sh0).sum())
                extra.update(mismatched_pixels=diff, silhouette_pixels=edge,
                             silhouette_shift_px=diff / edge)
            rows.append(row(name, s.impl, s.label, "translation", v, metric, p, thr,
                            variant=variant, broken=bool(not (p >= thr)), **extra))
    return rows


# ------------------------------------------------------------------ sweep 5: shadows
def sweep_shadow(spec, ctx, units, *, name):
    rows = []
    by_scale = name == "acne_scale"
    param = "scale" if by_scale else "elevation_deg"
    gap_name = name.replace("acne", "peterpan")
    for s in units:
        for v in spec["values"]:
            scale, elev = (v, spec["elevation"]) if by_scale else (spec["scale"], v)
            sc, (ground, vis, _) = _shadow_truth(scale, elev, spec["res"])
            f, status, msg = render(s, sc)
            if f is None:
                rows += failed_rows(name, s.impl, s.label, param, [v], "false_shadow_share",
                                    spec["threshold"], status, msg)
                rows += failed_rows(gap_name, s.impl, s.label, param, [v], "contact_gap_share",
                                    spec["gap_threshold"], status, msg)
                continue
            lit = 0.8 * math.sin(math.radians(elev))         # albedo/pi * E * cos, E = pi
            on = ground & (shape_index(sc, f.prim_id) == 0)
            V = np.nan_to_num(np.asarray(f.rgb, np.float64).mean(-1), nan=-1.0) / lit
            n_lit, n_sh = int((on & vis).sum()), int((on & ~vis).sum())
            false_sh = int((on & vis & (V < 0.5)).sum())
            gap = int((on & ~vis & (V > 0.5)).sum())
            common = dict(ground_pixels=int(on.sum()), lit_pixels=n_lit, shadow_pixels=n_sh,
                          falsely_shadowed=false_sh, falsely_lit=gap, nan_values=nan_count(f))
            rows.append(row(name, s.impl, s.label, param, v, "false_shadow_share",
                            false_sh / n_lit if n_lit else np.nan, spec["threshold"], **common))
            gshare = gap / n_sh if n_sh else np.nan
            rows.append(row(gap_name, s.impl, s.label, param, v, "contact_gap_share", gshare,
                            spec["gap_threshold"], broken=bool(gshare > spec["gap_threshold"]),
                            **common))
    return rows


# ------------------------------------------------------------------ sweep 7: z-fighting
DEPTH_FORMATS = ("unorm24", "float32", "reversed_float32", "float64")


def sweep_zfight(spec, ctx, units, *, name="zfight"):
    rows = []
    near = spec["near"]
    for s in units:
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
                    w = shape_index(sc, f.prim_id) == back
                    wrong = w if wrong is None else (wrong | w)
                if wrong is None or status != "ok":
                    rows += failed_rows(name, s.impl, s.label, "gap_over_resolution", [k],
                                        "wrong_order_share", spec["threshold"], status, msg,
                                        variant)
                    continue
                rows.append(row(name, s.impl, s.label, "gap_over_resolution", k,
                                "wrong_order_share", wrong.mean(), spec["threshold"],
                                variant=variant, depth=z, gap=gap, predicted_resolution=res_z,
                                wrong_pixels=int(wrong.sum())))
    return rows


# ------------------------------------------------------------------ sweep 8: fill rule
FILL_VARIANTS = (("w=1", None, False), ("w=[0.1,4]", (0.1, 4.0), False),
                 ("snapped,w=1", None, True), ("snapped,w=[0.1,4]", (0.1, 4.0), True))


def sweep_fill(spec, ctx, units, *, name="fill_rule"):
    """Every raster-level entry point on quads sharing edges: drawn twice, missed, outside."""
    rows = []
    res = spec["res"]
    for ras in units:
        for wlab, wr, snap in FILL_VARIANTS:
            for v in spec["values"]:
                clip, idx, ndc = st.shared_edge_quads(v, spec["grid"], res, res, wr, seed=7,
                                                      snap=snap)
                inside, ambiguous = st.generators.coverage_truth(ndc, idx, res, res)
                try:
                    count = ras.count(clip, idx, res, res)
                except Exception as exc:
                    rows.append(row(name, ras.impl, ras.label, "angle_deg", v,
                                    "fill_error_share", np.nan, spec["threshold"], variant=wlab,
                                    status="error", message=f"{type(exc).__name__}: {exc}"[:300]))
                    continue
                twice = int((count > 1).sum())
                missed = int((inside & (count == 0)).sum())
                outside = int((~inside & ~ambiguous & (count > 0)).sum())
                n_in = max(1, int(inside.sum()))
                rows.append(row(name, ras.impl, ras.label, "angle_deg", v, "fill_error_share",
                                (twice + missed + outside) / n_in, spec["threshold"],
                                variant=wlab, covered_pixels=int(inside.sum()),
                                boundary_pixels=int(ambiguous.sum()), drawn_twice=twice,
                                missed=missed, drawn_outside=outside))
    return rows


# ------------------------------------------------------------------ sweep 9: near plane
def sweep_near(spec, ctx, units, *, name="near_plane"):
    rows = []
    near = spec["near"]
    for s in units:
        for v in spec["values"]:
            sc, cov = _near_truth(v, spec["res"], near)
            f, status, msg = render(s, sc)
            if f is None:
                rows += failed_rows(name, s.impl, s.label, "w", [v], "coverage_error_share",
                                    spec["threshold"], status, msg)
                continue
            got = np.asarray(f.prim_id) >= 0
            nans = nan_count(f)
            err = 1.0 if nans else float((got != cov).mean())
            rows.append(row(name, s.impl, s.label, "w", v, "coverage_error_share", err,
                            spec["threshold"], nan_values=nans, expected_pixels=int(cov.sum()),
                            covered_pixels=int(got.sum()), wrong_pixels=int((got != cov).sum())))
    return rows


# ------------------------------------------------------------------ sweep 10: affine
def sweep_affine(spec, ctx, units, *, name="affine"):
    rows = []
    span = st.generators.UV_HI - st.generators.UV_LO
    for s in units:
        for v in spec["values"]:
            sc, uv = _affine_truth(v, spec["res"])
            f, status, msg = render(s, sc)
            if f is None:
                rows += failed_rows(name, s.impl, s.label, "depth_ratio", [v], "uv_err_max",
                                    spec["threshold"], status, msg)
                continue
            got = np.asarray(f.rgb, np.float64)[..., :2]
            m = np.isfinite(uv[..., 0]) & (np.asarray(f.prim_id) >= 0)
            err = np.abs(got[m] - uv[m]).max() / span if m.any() else np.nan
            rows.append(row(name, s.impl, s.label, "depth_ratio", v, "uv_err_max", err,
                            spec["threshold"], predicted_affine=st.affine_uv_error(v),
                            pixels=int(m.sum()), nan_values=nan_count(f)))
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


def sweep_degenerate(spec, ctx, units, *, name="degenerate"):
    """Units: the scene-level settings (scene cases), then the tracers (ray cases)."""
    rows = []
    cases = st.degenerate_cases(spec["res"])
    built = []
    for i, (case, build) in enumerate(cases):
        try:
            built.append((i, case, build(), ""))
        except Exception as exc:     # SceneError expected for the invalid ones
            built.append((i, case, None, f"{type(exc).__name__}: {exc}"))
    for s in (u for u in units if isinstance(u, Setting)):
        for i, case, sc, err in built:
            invalid = case in INVALID_CASES
            common = dict(case=case, expected="refuse" if invalid else "render")
            if sc is None:
                ok = invalid and err.startswith("SceneError")
                rows.append(row(name, s.impl, s.label, "case", i, "nan_values", 0 if ok else 1,
                                spec["threshold"], outcome="refused", message=err[:300], **common))
                continue
            if invalid:
                rows.append(row(name, s.impl, s.label, "case", i, "nan_values", 1,
                                spec["threshold"], outcome="accepted", **common))
                continue
            f, status, msg = render(s, sc)
            if f is None:
                rows.append(row(name, s.impl, s.label, "case", i, "nan_values", np.nan,
                                spec["threshold"], status=status, message=msg, outcome=status,
                                **common))
                continue
            rows.append(row(name, s.impl, s.label, "case", i, "nan_values", nan_count(f),
                            spec["threshold"], outcome="rendered", **common))
    # ray level: every tracer must return a finite t or inf, never NaN
    for tr in (u for u in units if not isinstance(u, Setting)):
        for j, (case, P, I, o, d) in enumerate(degenerate_ray_cases()):
            try:
                r = tr(P, I, o, d, count_all=True)
                t = np.asarray(r["t"], np.float64)
                bad = int(np.isnan(t).sum())
                rows.append(row(name, tr.impl, tr.label, "case", len(cases) + j, "nan_values",
                                bad, spec["threshold"], case=case, expected="no_nan",
                                outcome="traced", hits_found=int(np.isfinite(t).sum())))
            except Exception as exc:
                rows.append(row(name, tr.impl, tr.label, "case", len(cases) + j, "nan_values",
                                0, spec["threshold"], case=case, expected="no_nan",
                                outcome="refused", message=f"{type(exc).__name__}: {exc}"[:300]))
    return rows


@dataclass(frozen=True)
class Sweep:
    """A sweep: ``fn(spec, subjects, units, name=)`` over ``units(spec, subjects)``, its
    outermost loop (in row order); ``cost`` is a rough relative cost of one unit at the small
    size, for scheduling only (the costliest parts start first)."""

    name: str
    fn: Callable
    units: Callable
    cost: float = 1.0

    def __call__(self, spec, ctx, part: int | None = None) -> list[dict]:
        units = self.units(spec, ctx)
        return self.fn(spec, ctx, units if part is None else [units[part]], name=self.name)


def _tracers(spec, ctx):
    return list(ctx.tracers)


def _settings(spec, ctx):
    return ctx.settings(spec)


def _far_units(spec, ctx):
    return [(n, s) for n in spec.get("scenes", ["lit"]) for s in ctx.settings(spec)]


SWEEPS: dict[str, Sweep] = {s.name: s for s in (
    Sweep("leak_translate", sweep_leak, _tracers, 0.1),
    Sweep("leak_scale", sweep_leak, _tracers, 0.1),
    Sweep("tiny_triangles", sweep_small, _tracers, 0.05),
    Sweep("needle_triangles", sweep_small, _tracers, 0.05),
    Sweep("grazing", sweep_grazing, _tracers, 0.02),
    Sweep("self_intersection", sweep_selfhit, lambda spec, ctx: [None], 1.0),
    Sweep("far", sweep_far, _far_units, 3.0),
    Sweep("acne_scale", sweep_shadow, _settings, 0.3),
    Sweep("acne_elevation", sweep_shadow, _settings, 0.2),
    Sweep("zfight", sweep_zfight, _settings, 0.6),
    Sweep("fill_rule", sweep_fill, lambda spec, ctx: list(ctx.rasterizers), 0.2),
    Sweep("near_plane", sweep_near, _settings, 0.2),
    Sweep("affine", sweep_affine, _settings, 0.3),
    Sweep("degenerate", sweep_degenerate,
          lambda spec, ctx: ctx.settings(spec) + list(ctx.tracers), 0.1),
)}


def unit_key(unit) -> tuple:
    """(impl, settings label, variant) of a unit: who it measures (error rows, and the check that
    a worker process resolved the same unit as the parent)."""
    if unit is None:
        return ("-", "-", "")
    if isinstance(unit, tuple):                  # far: (scene, setting)
        return (unit[1].impl, unit[1].label, f"scene={unit[0]}")
    return (unit.impl, unit.label, "")
