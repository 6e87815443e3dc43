"""The stability suite at its small size: the known behaviour of every sweep, plus unit checks of
the exact answers the sweeps compare against (closed forms, brute force, non-trivial data).

One module-scoped run of every sweep (``rastray.harness.stability.run("small")``, ~25 s in one
process)
feeds the behavioural tests; a renderer that is missing makes its rows 'unavailable', and the
tests that need it fail (they do not skip: the renderers are part of this project)."""
from __future__ import annotations

import argparse
import math

import numpy as np
import pytest

from rastray.harness import stability as S
from rastray.scenes import stability as st
from rastray.scenes.stability import exact

INTERSECTORS = ("watertight", "moller_trumbore")
PRECISIONS = ("float32", "float64")


# ------------------------------------------------------------------ exact answers (no renderer)
def test_intersect_closed_form_and_methods_agree():
    rng = np.random.default_rng(0)
    P = np.array([[0.3, -0.2, 1.1], [1.7, 0.1, 0.4], [0.2, 1.4, 0.9]])
    I = np.array([[0, 1, 2]])
    b = rng.dirichlet([3, 3, 3], 200)                       # interior points (away from edges)
    tgt = b @ P
    o = tgt + rng.normal(size=(200, 3)) * 2
    d = tgt - o
    t_true = np.ones(200)                                    # tgt = o + 1 * d
    for m in exact.METHODS:
        for dt, tol in ((np.float64, 1e-12), (np.float32, 1e-5)):
            r = exact.intersect(P, I, o, d, method=m, dtype=dt)
            assert (r["prim"] == 0).all(), (m, dt)
            np.testing.assert_allclose(r["t"], t_true, rtol=tol)
            np.testing.assert_allclose(r["u"], b[:, 1], atol=1e3 * tol)
            np.testing.assert_allclose(r["v"], b[:, 2], atol=1e3 * tol)
    # rays aimed outside the triangle miss
    out = P[0] + 1.5 * (P[1] - P[0])
    r = exact.intersect(P, I, out + [0, 0, 1], np.array([[0, 0, -1.0]]))
    assert r["prim"][0] == -1 and np.isinf(r["t"][0])


def test_perturbed_sphere_closed_star_shaped_and_leak_rays():
    P, I = st.perturbed_sphere(2, 0.25, seed=1)
    e = np.sort(np.concatenate([I[:, [0, 1]], I[:, [1, 2]], I[:, [2, 0]]]), axis=1)
    _, cnt = np.unique(e, axis=0, return_counts=True)
    assert (cnt == 2).all()                                  # closed, manifold
    assert abs(st.winding_number(P, I, [0, 0, 0]) - 1) < 1e-9
    assert abs(st.winding_number(P, I, [3, 0, 0])) < 1e-9
    d, kind = st.leak_rays(P, I, 50, seed=2)
    assert (kind == "edge").sum() == len(cnt) and (kind == "vertex").sum() == len(P)
    # every ray from the centre crosses the star-shaped surface exactly once (float64 exact)
    r = exact.intersect(P, I, np.zeros(3), d[kind == "random"])
    assert (r["hits"] == 1).all()
    # rays aimed exactly at a vertex really pass through it
    t = np.linalg.norm(P, axis=1)
    np.testing.assert_allclose(d[kind == "vertex"] * t[:, None], P, atol=1e-12)


def test_offset_origin_moves_by_ulps():
    p = np.array([[1e4, -3.0, 1e-3]], np.float32)
    n = np.array([[0.0, 0.0, 1.0]])
    q = S.offset_origin(p, n, "scale_aware", np.float32)
    assert q[0, 0] == p[0, 0] and q[0, 1] == p[0, 1] and q[0, 2] > p[0, 2]
    q = S.offset_origin(np.array([[1e4, 0, 5.0]], np.float32), np.array([[1.0, 0, 0]]),
                        "scale_aware", np.float32)
    steps = (q[0, 0].view(np.int32) - np.float32(1e4).view(np.int32))
    assert steps == 256                                      # int_scale ulps along the normal
    e = S.offset_origin(np.zeros((1, 3)), n, "epsilon", np.float64)
    assert e[0, 2] == pytest.approx(S.RAY_EPSILON)


def test_coverage_truth_non_trivial_on_snapped_grid():
    clip, idx, ndc = st.shared_edge_quads(0.0, 4, 48, 48, None, seed=7, snap=True)
    inside, amb = st.generators.coverage_truth(ndc, idx, 48, 48)
    assert inside.sum() > 500 and amb.sum() > 20
    # pixel centres exactly on an interior edge exist (the fill rule is exercised)
    sx = (ndc[:, 0] + 1) * 24
    assert np.allclose(sx - np.floor(sx), 0.5)


def test_predicted_affine_error_closed_form():
    # r = 4: e(s) = s - s / (4 - 3 s) peaks at s = 2/3 with 1/3
    assert st.affine_uv_error(4.0) == pytest.approx(1 / 3)
    s = np.linspace(0, 1, 100001)
    for r in (2.0, 10.0, 100.0):
        e = s - s / (r * (1 - s) + s)
        assert e.max() == pytest.approx(st.affine_uv_error(r), rel=1e-6)


def test_breaking_points_first_broken_along_sweep_order():
    import pandas as pd

    rows = [S.row("x", "a", "l", "p", v, "m", e, 0.1) for v, e in
            ((1e4, 0.0), (1e-4, 0.5), (1e2, 0.0), (1e-6, 0.9))]
    rows += [S.row("x", "b", "l", "p", v, "m", 0.0, 0.1) for v in (1.0, 2.0)]
    df = S.breaking_points(pd.DataFrame(rows).assign(variant=""))
    a = df[df.impl == "a"]
    assert (a["breaking_point"] == 1e-4).all()               # first in order, not the smallest
    assert df[df.impl == "b"]["breaking_point"].isna().all()
    assert S.row("x", "a", "l", "p", 1, "m", float("nan"), 0.1)["broken"]


# ------------------------------------------------------------------ the suite at small size
@pytest.fixture(scope="module")
def df():
    d = S.run("small")
    assert len(d) > 500
    errors = d[d.status == "error"]
    assert errors.empty, errors[["sweep", "impl", "settings_label", "message"]].to_string()
    return d


def _series(df, sweep, impl, label, variant=""):
    g = df[(df.sweep == sweep) & (df.impl == impl) & (df.settings_label == label)
           & (df.variant == variant)]
    assert len(g), f"no rows for {sweep} {impl} {label} {variant}"
    bad = g[g.status != "ok"]
    assert bad.empty, bad[["status", "message"]].iloc[0].to_dict()
    return g


def test_no_renderer_unavailable(df):
    bad = df[df.status == "unavailable"]
    assert bad.empty, bad[["sweep", "impl", "settings_label", "message"]].drop_duplicates().to_string()
    # unsupported only where the renderer declares the missing feature (embree: analytic spheres)
    from rastray.impls import base

    for _, r in df[df.status == "unsupported"].drop_duplicates(["impl", "message"]).iterrows():
        missing = {f.strip() for f in str(r.message).split(":", 1)[-1].split(",") if f.strip()}
        assert missing and not (missing & set(base.get(r.impl).capabilities().features)), r.message
    # found through capabilities: the ray-level and raster-level entry points of both renderers
    assert {"warp_raytracer", "numpy_emulation"} <= set(df[df.sweep == "grazing"].impl)
    assert "warp_rasterizer" in set(df[df.sweep == "fill_rule"].impl)


@pytest.mark.parametrize("impl", ["warp_raytracer", "numpy_emulation"])
@pytest.mark.parametrize("sweep", ["leak_translate", "leak_scale"])
def test_watertight_never_leaks_and_mt_is_reported(df, sweep, impl):
    for p in PRECISIONS:
        g = _series(df, sweep, impl, f"intersector=watertight,precision={p}")
        assert (g.leaks == 0).all(), g[["param_value", "leaks"]]
        assert np.isnan(g.breaking_point).all()
        # non-trivial: edge and vertex rays are there, and many hit two triangles at once
        assert (g.rays > 900).all() and (g.double_hits > 0).all()
        assert (abs(g.winding_number - 1) < 1e-6).all()      # the rounded mesh still encloses
        mt = _series(df, sweep, impl, f"intersector=moller_trumbore,precision={p}")
        assert len(mt) == len(g) and (mt.leaks >= 0).all()   # reported, whatever it is


def test_far_lit_float64_holds_where_float32_breaks(df):
    thr = S.sweeps.gate_threshold("psnr")
    assert thr == 28.0                                       # harness/thresholds/default.toml
    f32 = _series(df, "far", "warp_raytracer", "precision=float32", "scene=lit")
    f64 = _series(df, "far", "warp_raytracer", "precision=float64", "scene=lit")
    rel = _series(df, "far", "warp_raytracer", "precision=float32,coords=camera_relative",
                  "scene=lit")
    assert (f32.error_metric == "psnr_db").all() and (f32.threshold == thr).all()
    bp = f32.breaking_point.iloc[0]
    # a lit scene breaks two to three decades before the unlit silhouettes did (1e7)
    assert np.isfinite(bp) and 1e3 <= bp <= 1e5, f32[["param_value", "error_value"]]
    assert f32[f32.param_value == bp].error_value.iloc[0] < thr
    assert (f32[f32.param_value < bp].error_value >= thr).all()
    assert np.isnan(f64.breaking_point).all() and (f64.error_value > 100).all()
    assert np.isnan(rel.breaking_point).all() and (rel.error_value > 40).all()
    # far from the origin float32 falls apart (< 20 dB), and the data is non-trivial
    assert f32[f32.param_value == 1e7].error_value.iloc[0] < 20
    assert (f32.silhouette_pixels > 200).all() and (f32.pixels >= 128 * 128).all()
    ras = _series(df, "far", "warp_rasterizer", "default", "scene=lit")
    assert np.isfinite(ras.breaking_point.iloc[0])


def test_far_sweeps_every_renderer_that_supports_the_scene(df):
    from rastray.impls import base

    sc = st.lit_far_scene(0, 8)
    want = {n for n in base.names() if base.get(n).available()[0]
            and not base.get(n)().supports(sc)}
    assert {"warp_raytracer", "warp_rasterizer"} <= want
    got = df[(df.sweep == "far") & (df.status == "ok")]
    assert want <= set(got.impl), (want, set(got.impl))


def _user_scene(res: int):
    """A user's lit scene, built apart from the sweep's: a Phong box, a Phong ball and a mirror
    sphere on a 10 x 10 checker floor, two point lights, another camera."""
    from rastray.scenes import Camera, Checker, Diffuse, Mesh, Mirror, Phong, PointLight, Scene
    from rastray.scenes import Sphere
    from rastray.scenes.generators._geometry import box, floor, rotate_y

    b = rotate_y(box((-0.5, 0, -0.5), (0.5, 1.0, 0.5)), 30.0)
    shapes = (floor(0.0, 5.0, material=Diffuse(Checker((0.8, 0.8, 0.8), (0.1, 0.1, 0.1),
                                                         scale=10.0)), uvs=True),
              Mesh(b.positions + [-1.0, 0, -0.6], b.indices, name="box",
                   material=Phong((0.2, 0.4, 0.7), (0.5, 0.5, 0.5), 40.0)),
              Sphere((0.9, 0.6, 0.2), 0.6, material=Mirror((0.85, 0.85, 0.85)), name="mirror"),
              Sphere((0.0, 0.3, 1.2), 0.3, material=Phong((0.8, 0.7, 0.2), (0.3, 0.3, 0.3), 100.0),
                     name="ball"))
    lights = (PointLight((-2, 5, 4), (50, 50, 50)), PointLight((4, 3, -1), (15, 15, 20)))
    cam = Camera(eye=(-0.5, 2.5, 5.5), target=(0, 0.4, 0), fov_y=45, width=res, height=res,
                 near=0.05, far=200)
    return Scene("user_lit", cam, shapes, lights)


@pytest.mark.parametrize("impl,settings,label", [
    ("warp_raytracer", {"precision": "float32"}, "precision=float32"),
    ("warp_rasterizer", {}, "default"),
])
def test_far_breaking_point_predicts_a_user_scene(df, impl, settings, label):
    """Issue 10.1: translate a user-like lit scene, find where float32 first falls below the
    default gate's PSNR threshold against its untranslated render: the sweep predicts it within
    2x (same offsets as the sweep, so both round up to the same grid)."""
    from rastray.harness import lifecycle
    from rastray.harness.metrics import psnr

    thr = S.sweeps.gate_threshold("psnr")
    spec = st.load_suite("small")["far"]
    user = _user_scene(spec["res"])
    settings = S.subjects._one_thread(impl, settings)        # as the sweep renders
    base = lifecycle.render(impl, settings, user)
    assert base.ok, base.message
    assert base.frame.rgb.mean() > 0.05                      # lit, not black
    curve = []
    for v in spec["values"]:
        f = lifecycle.render(impl, settings, user.translated((v, v, v)))
        assert f.ok, f.message
        curve.append((v, psnr(base.frame.rgb, f.frame.rgb)))
        if curve[-1][1] < thr:                               # the first broken value is all
            break                                            # the comparison needs
    user_bp = next((v for v, p in curve if p < thr), np.nan)
    sweep_bp = _series(df, "far", impl, label, "scene=lit").breaking_point.iloc[0]
    assert np.isfinite(user_bp), curve                        # float32 does break in range
    assert 0.5 <= sweep_bp / user_bp <= 2.0, (sweep_bp, user_bp, curve)


@pytest.mark.parametrize("fmt", ["unorm24", "float32", "reversed_float32"])
def test_zfight_onset_matches_predicted_resolution(df, fmt):
    for z in (1.0, 100.0, 1e4):
        g = _series(df, "zfight", "warp_rasterizer", f"depth_format={fmt}", f"z={z:g}")
        bp = g.breaking_point.iloc[0]
        assert 0.5 <= bp <= 2.0, (fmt, z, g[["param_value", "error_value"]].to_string())
        assert g[g.param_value >= 4].error_value.max() == 0   # clearly resolvable gaps are clean
        assert g[g.param_value == 0.25].error_value.iloc[0] > 0.5


def test_affine_error_matches_formula(df):
    aff = _series(df, "affine", "warp_rasterizer", "interpolation=affine")
    big = aff[aff.param_value >= 2]
    assert len(big) >= 3
    ratio = big.error_value / big.predicted_affine
    assert (abs(ratio - 1) < 0.10).all(), big[["param_value", "error_value", "predicted_affine"]]
    assert aff[aff.param_value == 1].error_value.iloc[0] < 1e-3
    persp = _series(df, "affine", "warp_rasterizer", "interpolation=perspective")
    assert (persp.error_value < 1e-4).all() and (persp.pixels > 1000).all()
    rt = _series(df, "affine", "warp_raytracer", "default")
    assert (rt.error_value < 1e-4).all()


def test_degenerate_input_never_reaches_an_image(df):
    g = df[df.sweep == "degenerate"]
    assert len(g) > 20
    assert (g.status == "ok").all(), g[g.status != "ok"][["impl", "case", "message"]]
    assert (g.error_value == 0).all(), g[g.error_value != 0][["impl", "case", "outcome"]]
    refused = g[g.expected == "refuse"]
    assert (refused.outcome == "refused").all() and len(refused) >= 4 * 3
    assert refused.message.str.contains(r"SceneError: \[").all()   # names the field at fault
    rendered = g[g.expected == "render"]
    assert (rendered.outcome.isin(["rendered", "traced"])).all()


def test_grazing_float64_exact_float32_breaks(df):
    for impl in ("warp_raytracer", "numpy_emulation"):
        for i in INTERSECTORS:
            g64 = _series(df, "grazing", impl, f"intersector={i},precision=float64")
            assert (g64.error_value == 0).all() and (g64.false_hits == 0).all()
            assert (g64.design_mismatch_f64 == 0).all()
            g32 = _series(df, "grazing", impl, f"intersector={i},precision=float32")
            assert 1e-7 <= g32.breaking_point.iloc[0] <= 1e-3
            assert g32[g32.param_value >= 1e-2].error_value.max() == 0


def test_tiny_and_needle_triangles(df):
    for sweep in ("tiny_triangles", "needle_triangles"):
        g = _series(df, sweep, "warp_raytracer", "intersector=watertight,precision=float64")
        assert (g.error_value == 0).all()
        g = _series(df, sweep, "warp_raytracer", "intersector=watertight,precision=float32")
        assert g.iloc[0].error_value == 0 and np.isfinite(g.breaking_point.iloc[0])
    # an absolute determinant epsilon (the numpy emulation's classic 1e-8) drops small triangles
    mt = _series(df, "tiny_triangles", "numpy_emulation",
                 "intersector=moller_trumbore,precision=float64")
    assert mt.breaking_point.iloc[0] >= 1e-5


def test_self_intersection_offsets(df):
    for impl in ("warp_raytracer", "numpy_emulation"):
        for i in INTERSECTORS:
            for p in PRECISIONS:
                base = f"intersector={i},precision={p}"
                sa = _series(df, "self_intersection", impl, base + ",ray_offset=scale_aware")
                assert (sa.rehits == 0).all() and np.isnan(sa.breaking_point).all()
                none = _series(df, "self_intersection", impl, base + ",ray_offset=none")
                assert none.error_value.max() > 0.2          # about half re-hit without offset
        eps = _series(df, "self_intersection", impl,
                      "intersector=watertight,precision=float32,ray_offset=epsilon")
        assert eps.breaking_point.iloc[0] == 1e4             # 1e-4 < one float32 ulp of 1e4


def test_shadow_offsets(df):
    sa = _series(df, "acne_scale", "warp_raytracer", "ray_offset=scale_aware")
    assert np.isnan(sa.breaking_point).all() and (sa.lit_pixels > 500).all()
    eps = _series(df, "acne_scale", "warp_raytracer", "ray_offset=epsilon")
    assert eps.breaking_point.iloc[0] >= 1e2                 # acne once 1e-4 < ulp(scene)
    pp = _series(df, "peterpan_scale", "warp_raytracer", "ray_offset=epsilon")
    assert pp[pp.param_value == 1e-4].error_value.iloc[0] > 0.5   # the offset spans the box
    assert (pp.shadow_pixels > 50).all()


def test_fill_rule_and_near_plane(df):
    for variant in ("w=1", "w=[0.1,4]", "snapped,w=1", "snapped,w=[0.1,4]"):
        g = _series(df, "fill_rule", "warp_rasterizer", "default", variant)
        assert (g.error_value == 0).all() and (g.covered_pixels > 300).all()
    clip = _series(df, "near_plane", "warp_rasterizer", "clipping=near")
    assert np.isnan(clip.breaking_point).all() and (clip.nan_values == 0).all()
    assert (clip.expected_pixels > 20).all() and clip.expected_pixels.max() > 500
    rt = _series(df, "near_plane", "warp_raytracer", "default")
    assert np.isnan(rt.breaking_point).all()
    none = _series(df, "near_plane", "warp_rasterizer", "clipping=none")
    assert none.error_value.max() > 0.01                     # without clipping, w <= 0 breaks
    assert none.breaking_point.iloc[0] < 0.05                # ... only once w passes the near plane


def test_cli_writes_parquet_and_csv_atomically(tmp_path):
    import pandas as pd

    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers()
    S.add_cli(sub)
    out = tmp_path / "run"
    args = ap.parse_args(["stability", "--out", str(out), "--size", "small", "--sweep", "grazing",
                          "--impl", "numpy_emulation", "--quiet"])
    assert args.func(args) == 0
    t = pd.read_parquet(out / "stability.parquet")
    c = pd.read_csv(out / "stability.csv")
    assert len(t) == len(c) == 4 * len(st.load_suite("small")["grazing"]["values"])
    assert set(S.COLUMNS) <= set(t.columns)
    assert t.groupby("series").breaking_point.nunique(dropna=False).max() == 1
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]
    with pytest.raises(SystemExit):
        ap.parse_args(["stability", "--out", str(out), "--sweep", "nonsense"])
    bad = ap.parse_args(["stability", "--out", str(out), "--impl", "no_such_renderer", "--quiet"])
    assert bad.func(bad) == 2                               # one line naming it, no traceback


def test_suite_sizes_are_declared():
    small, full = st.load_suite("small"), st.load_suite("full")
    assert set(small) == set(full) == set(S.SWEEPS)
    assert full["far"]["res"] >= 256 and small["far"]["res"] >= 128   # realistic resolutions
    for name in S.SWEEPS:
        assert "threshold" in small[name] and small[name]["description"]
        assert len(full[name]["values"]) >= len(small[name]["values"])
    assert math.isclose(st.depth_resolution("unorm24", 10, 0.1, 1e9), 2 ** -24 * 100 / 0.1,
                        rel_tol=1e-6)


def test_exact_truth_agrees_with_mitsuba_visibility():
    """The float64 brute-force truth the sweeps use agrees with Mitsuba's ray_intersect."""
    from rastray.impls.mitsuba_reference import render_reference

    for sc in (st.shadow_scene(1.0, 30.0, 32), st.near_plane_scene(0.5, 32),
               st.floor_scene(10.0, 32)):
        ep = S.exact_primary(sc)
        ref = render_reference(sc, "visibility", 1)
        hit = ep["prim"] >= 0
        assert hit.sum() > 100
        np.testing.assert_array_equal(ref.frame.prim_id >= 0, hit)
        # prim ids may differ only on edges shared by two triangles (both are right)
        same_shape = S.shape_index(sc, ref.frame.prim_id) == S.shape_index(sc, ep["prim"])
        assert same_shape.all() and (ref.frame.prim_id == ep["prim"]).mean() > 0.98, sc.name
        np.testing.assert_allclose(ref.frame.depth[hit], ep["depth"][hit], rtol=1e-4)
        if sc.name == "stability_floor":
            uv = S.exact_uv(sc)
            np.testing.assert_allclose(np.asarray(ref.uv)[hit], uv[hit], atol=1e-4)


# ------------------------------------------------------------------ renderers by capability
def test_harness_names_no_renderer_and_imports_no_warp():
    from pathlib import Path

    root = Path(S.__file__).parent
    files = sorted(root.glob("*.py"))
    assert len(files) >= 6                                   # the package, one concept per file
    for p in files:
        text = p.read_text()
        for word in ("warp_raytracer", "warp_rasterizer", "mitsuba", "import warp"):
            assert word not in text, f"{p.name} names {word!r}"


def test_entry_points_declared_and_loadable():
    from rastray.impls import base

    ep = base.EntryPoint("m.n:f", {"a": (1, 2), "b": ("x",)})
    assert ep.combinations() == [{"a": 1, "b": "x"}, {"a": 2, "b": "x"}]
    assert base.EntryPoint("m:f").combinations() == [{}]
    with pytest.raises(ValueError, match="module:function"):
        base.EntryPoint("no_colon")
    sub = S.discover(["warp_raytracer"])
    assert len([t for t in sub.tracers if t.impl == "warp_raytracer"]) == 4
    assert sub.rasterizers == [] and sub.renderers == ["warp_raytracer"]


def test_broken_entry_point_is_an_unavailable_row(monkeypatch):
    from rastray.impls import base

    class Broken(base.get("warp_raytracer")):
        name = "test_broken_entry"

        @classmethod
        def capabilities(cls):
            return base.Capabilities(features=frozenset(), trace=base.EntryPoint("no_such_mod:f"))

    base.names()
    monkeypatch.setitem(base._REGISTRY, Broken.name, Broken)
    df = S.run("small", ["grazing"], [Broken.name])
    bad = df[df.impl == Broken.name]
    assert len(bad) == 1 and bad.status.iloc[0] == "unavailable"
    assert "no_such_mod" in bad.message.iloc[0]


def test_third_renderer_from_a_plugin_joins_the_suite(tmp_path):
    """tests/plugins/rastray_stability_plugin.py registers a renderer with both entry points;
    ``rastray stability`` measures it with no edit anywhere else."""
    import os
    import subprocess
    import sys

    import pandas as pd

    out = tmp_path / "run"
    env = dict(os.environ, RASTRAY_PLUGINS="rastray_stability_plugin")
    cmd = [sys.executable, "-m", "rastray.harness.cli", "stability", "--out", str(out), "--size",
           "small", "--impl", "test_stability_numpy", "--quiet"]
    for sweep in ("grazing", "fill_rule", "near_plane", "far"):
        cmd += ["--sweep", sweep]
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    t = pd.read_parquet(out / "stability.parquet")
    assert set(t.impl) == {"test_stability_numpy"}
    g = t[(t.sweep == "grazing") & (t.settings_label == "precision=float64")]
    assert len(g) >= 5 and (g.status == "ok").all() and (g.error_value == 0).all()
    g32 = t[(t.sweep == "grazing") & (t.settings_label == "precision=float32")]
    assert np.isfinite(g32.breaking_point.iloc[0])            # float32 breaks, as the emulation
    fill = t[t.sweep == "fill_rule"]
    assert len(fill) >= 20 and (fill.status == "ok").all() and (fill.error_value == 0).all()
    assert (fill.covered_pixels > 300).all()
    near = t[t.sweep == "near_plane"]
    assert (near.status == "ok").all() and np.isnan(near.breaking_point).all()
    far = t[t.sweep == "far"]
    assert (far.status == "unsupported").all() and far.message.str.contains("phong").all()


def test_every_declared_entry_point_keeps_its_signature():
    """An invariant over every registered renderer that declares an entry point: a closed-form
    ray set (t = 1 by construction, one miss) and a full-screen quad (every pixel once)."""
    subs = S.discover()
    assert subs.tracers and subs.rasterizers
    P = np.array([[0.3, -0.2, 1.1], [1.7, 0.1, 0.4], [0.2, 1.4, 0.9]])
    I = np.array([[0, 1, 2]])
    tgt = np.array([[1 / 3, 1 / 3, 1 / 3], [0.2, 0.5, 0.3]]) @ P
    o = tgt + [[0.1, 0.2, 1.5], [-0.3, 0.1, 2.0]]
    o = np.vstack([o, [[5.0, 5.0, 5.0]]])
    d = np.vstack([tgt - o[:2], [[1.0, 0.0, 0.0]]])
    for tr in subs.tracers:
        r = tr(P, I, o, d, count_all=True)
        np.testing.assert_allclose(np.asarray(r["t"])[:2], 1.0, rtol=1e-5, err_msg=tr.impl)
        assert np.isinf(r["t"][2]) and list(np.asarray(r["prim"])) == [0, 0, -1], tr.impl
        assert list(np.asarray(r["hits"])) in ([1, 1, 0], [-1, -1, -1]), tr.impl
    clip = np.array([[-1, -1, 0, 1], [1, -1, 0, 1], [1, 1, 0, 1], [-1, 1, 0, 1]], np.float64)
    for ras in subs.rasterizers:
        c = ras.count(clip, np.array([[0, 1, 2], [0, 2, 3]]), 12, 8)
        assert c.shape == (8, 12) and (c == 1).all(), (ras.impl, ras.label)
