"""The report: figure data on known inputs (Pareto front, slope fits, crossover, run comparison,
region split), a synthetic run directory in the documented format (docs/run-directory.md) built
into a report, escaping of run text, and the page opened in headless Chromium — against the
synthetic run and against a real ``rastray run --suite smoke``."""
from __future__ import annotations

import html
import json
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rastray.reports import analysis
from rastray.reports.build import build_report, md_escape
from rastray.reports.rundir import gate_status, load_run

ROOT = Path(__file__).resolve().parent.parent
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
XSS = "<script>alert(1)</script>"


# ------------------------------------------------------------------------ figure data, known inputs
def test_pareto_front_known_points():
    # (cost, error): (1,5) (2,3) (3,3) (4,1) (2.5,4) (5,0.5) (0.5,9) (6,6)
    cost = [1, 2, 3, 4, 2.5, 5, 0.5, 6]
    err = [5, 3, 3, 1, 4, 0.5, 9, 6]
    front = analysis.pareto_front(cost, err)
    assert front.tolist() == [True, True, False, True, False, True, True, False]


def test_pareto_front_brute_force_random():
    rng = np.random.default_rng(3)
    c, e = rng.random(60), rng.random(60)
    c[5], e[5] = np.nan, 0.0  # non-finite never on the front
    front = analysis.pareto_front(c, e)
    for i in range(60):
        dominated = any((c[j] <= c[i] and e[j] <= e[i] and (c[j] < c[i] or e[j] < e[i]))
                        for j in range(60) if j != i and np.isfinite(c[j]))
        assert front[i] == (np.isfinite(c[i]) and not dominated)
    assert 2 <= front.sum() < 60


def test_pareto_front_keeps_duplicates_and_checks_shapes():
    assert analysis.pareto_front([1, 1, 2], [1, 1, 0]).tolist() == [True, True, True]
    with pytest.raises(ValueError):
        analysis.pareto_front([1, 2], [1])


def test_cheapest_reaching_target():
    df = pd.DataFrame({"impl": ["a", "a", "a", "b", "b"], "render_s": [1.0, 2.0, 4.0, 0.5, 3.0],
                       "psnr": [25, 31, 40, 20, 29], "settings_label": ["s1", "s4", "s16", "x", "y"]})
    best = analysis.cheapest_reaching(df, quality="psnr", target=30)
    assert best["impl"].tolist() == ["a"] and best["settings_label"].tolist() == ["s4"]
    best = analysis.cheapest_reaching(df, quality="psnr", target=20)
    assert dict(zip(best["impl"], best["settings_label"])) == {"a": "s1", "b": "x"}


def test_fit_loglog_recovers_power_law():
    x = np.array([10, 100, 1000, 1e4])
    fit = analysis.fit_loglog(x, 3e-4 * x ** 0.75)
    assert fit.slope == pytest.approx(0.75, abs=1e-12)
    assert 10 ** fit.intercept == pytest.approx(3e-4, rel=1e-9)
    assert fit.r2 == pytest.approx(1.0) and fit.n == 4
    rng = np.random.default_rng(0)
    noisy = analysis.fit_loglog(x, 2.0 * x ** 1.2 * np.exp(rng.normal(0, 0.01, 4)))
    assert abs(noisy.slope - 1.2) < 0.03 and noisy.r2 > 0.99
    assert analysis.fit_loglog([5, 5, 5], [1, 2, 3]) is None          # one distinct x
    assert analysis.fit_loglog([1, 10, -3], [1, 10, 3]).n == 2         # non-positive dropped


def test_crossover_of_two_fits():
    x = np.geomspace(100, 1e6, 6)
    rt = analysis.fit_loglog(x, 1e-3 * x ** 0.3)      # raytracer: BVH, grows slowly
    ra = analysis.fit_loglog(x, 1e-5 * x ** 1.0)      # rasterizer: linear in triangles
    xc = analysis.crossover(rt, ra)
    # 1e-3 x^0.3 = 1e-5 x  ->  x^0.7 = 100  ->  x = 100^(1/0.7)
    assert xc == pytest.approx(100 ** (1 / 0.7), rel=1e-9)
    far = analysis.fit_loglog(x, 1e-9 * x ** 1.0)
    assert analysis.crossover(rt, far) is None        # they would cross beyond the measured range
    assert analysis.crossover(rt, rt) is None


def test_compare_runs_ratio_and_spread():
    old = pd.DataFrame({"cell_id": ["c1", "c2", "c3", "c4"], "scene": "s", "impl": "i", "settings_label": "d",
                        "render_s": [1.0, 1.0, 1.0, 1.0], "render_iqr_s": [0.02, 0.02, 0.3, 0.02],
                        "psnr": [30.0, 30.0, 30.0, 30.0]})
    new = old.assign(render_s=[0.5, 1.03, 1.25, 2.0], psnr=[30.05, 28.0, 31.0, 30.0])
    d = analysis.compare_runs(new, old).set_index("cell_id")
    assert d.loc["c1", "time_ratio"] == pytest.approx(0.5)
    assert d["time_verdict"].to_dict() == {"c1": "faster", "c2": "within spread",
                                           "c3": "within spread", "c4": "slower"}
    assert d.loc["c3", "time_spread"] == pytest.approx(0.3)
    assert d["quality_verdict"].to_dict() == {"c1": "within spread", "c2": "worse", "c3": "better",
                                              "c4": "within spread"}
    other = analysis.compare_runs(new, old, same_host=False)
    assert set(other["time_verdict"]) == {"different host"} and other["time_ratio"].isna().all()


def test_region_split_from_columns():
    # 100 px; worse has SE 1.0 total of which 0.8 in shadow (20 px); better has SE 0.1, 0 in shadow
    worse = {"rmse": math.sqrt(1.0 / 100), "psnr": 20.0, "px@shadow": 20, "rmse@shadow": math.sqrt(0.8 / 20),
             "px@boundary": 10, "rmse@boundary": math.sqrt(0.15 / 10)}
    better = {"rmse": math.sqrt(0.1 / 100), "psnr": 30.0, "px@shadow": 20, "rmse@shadow": 0.0,
              "px@boundary": 10, "rmse@boundary": math.sqrt(0.06 / 10)}
    t = analysis.region_table(worse, ["shadow", "boundary"], pixels=100).set_index("region")
    assert t.loc["shadow", "error_share"] == pytest.approx(0.8)
    assert t.loc["boundary", "pixel_share"] == pytest.approx(0.1)
    sp = analysis.excess_split(worse, better, ["shadow", "boundary"], pixels=100)
    assert sp["db"] == pytest.approx(10.0)
    assert sp["shares"]["shadow"] == pytest.approx(0.8 / 0.9)
    assert sp["shares"]["boundary"] == pytest.approx(0.09 / 0.9)


def test_growth_series_holds_the_other_axis():
    rows = []
    for n in (10, 100, 1000):
        rows.append({"scene": f"t{n}", "impl": "a", "num_triangles": n, "pixels": 1024, "render_s": n * 1e-4})
    rows.append({"scene": "big", "impl": "a", "num_triangles": 10, "pixels": 4096, "render_s": 1.0})
    df = pd.DataFrame(rows).assign(status="ok", settings_label="default")
    g = analysis.growth_series(df, "num_triangles", hold="pixels")
    assert g["scene"].tolist() == ["t10", "t100", "t1000"]
    assert analysis.growth_series(df, "pixels", hold="num_triangles")["scene"].tolist() == ["t10", "big"]


def test_growth_series_splits_other_parameters():
    # icosphere series 1e3..1e5 and a lone terrain at 1e4, same generator and resolution
    rows = []
    for n, t in ((1000, 0.001), (10000, 0.002), (100000, 0.004)):
        rows.append({"scene": f"ico{n}", "scene_params": json.dumps({"n_triangles": n}), "render_s": t,
                     "num_triangles": n})
    rows.append({"scene": "terrain", "scene_params": json.dumps({"kind": "terrain", "n_triangles": 10000}),
                 "render_s": 1.0, "num_triangles": 10000})
    df = pd.DataFrame(rows).assign(status="ok", settings_label="default", impl="a", pixels=65536,
                                   generator="procedural_mesh")
    g = analysis.growth_series(df, "num_triangles", hold="pixels")
    assert g["scene"].tolist() == ["ico1000", "ico10000", "ico100000"]
    fit = analysis.fit_loglog(g["num_triangles"], g["render_s"])
    assert fit.slope == pytest.approx(math.log10(4) / 2)


def test_stability_breaking_point_forms():
    from rastray.reports.figures import breaking_point

    num = pd.DataFrame({"param_value": [1, 10, 100], "breaking_point": [10.0, 10.0, 10.0]})
    assert breaking_point(num) == 10.0
    flags = pd.DataFrame({"param_value": [1, 10, 100], "breaking_point": [False, False, True]})
    assert breaking_point(flags) == 100.0
    never = pd.DataFrame({"param_value": [1, 10], "breaking_point": [np.nan, np.nan]})
    assert breaking_point(never) is None


def test_md_escape():
    s = md_escape("a|b <x> *y*")
    assert "|" not in s.replace("\\|", "") and "<" not in s and "\\*y\\*" in s


# ------------------------------------------------------------------------ a synthetic run directory
IMPLS = ("warp_raytracer", "warp_rasterizer")


def _write_npz(path: Path, **arrays):
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays)


def _image_cols(ref_rgb, rgb, masks) -> dict:
    from rastray.harness import metrics

    out = {"rmse": metrics.rmse(ref_rgb, rgb), "psnr": metrics.psnr(ref_rgb, rgb),
           "ssim": metrics.ssim(ref_rgb, rgb), "flip": metrics.flip(ref_rgb, rgb)}
    for r, m in masks.items():
        out[f"px@{r}"] = int(m.sum())
        if m.any():
            e = metrics.rmse(ref_rgb, rgb, mask=m)
            out[f"rmse@{r}"] = e
            out[f"psnr@{r}"] = metrics.psnr_from_rmse(e)
    return out


def make_synthetic_run(path: Path, *, time_scale: float = 1.0, host: str = "hostA", stability=True,
                       gates=True) -> Path:
    """A run directory in the documented format: three rendered scenes (one named like a script
    tag) with frames and references, a triangle-count and a pixel-count series of timed cells
    without frames, an unsupported and an error cell, gates.parquet and stability.parquet."""
    from types import SimpleNamespace

    from rastray.harness.refprovider import reference_provider
    from rastray.harness.regions import region_masks
    from rastray.harness.store import RunDir
    from rastray.impls.base import Frame
    from rastray.scenes.generators import make

    provider = reference_provider()
    path.mkdir(parents=True)
    rng = np.random.default_rng(7)
    rows = []
    scenes = [("phong_spheres", {"width": 32, "height": 24, "exponents": [1, 100]}, "phong_spheres"),
              ("phong_spheres", {"width": 24, "height": 24, "exponents": [10]}, XSS)]
    for gen, params, name in scenes:
        sc = make(gen, **params)
        key = sc.key + ("x" if name == XSS else "")
        h, w = params["height"], params["width"]
        yy, xx = np.mgrid[0:h, 0:w]
        prim = np.where((xx > 4) & (xx < w - 4) & (yy > 3), (xx // 8).astype(np.int32), -1).astype(np.int32)
        depth = np.where(prim >= 0, 3.0 + 0.01 * xx, np.inf).astype(np.float32)
        normal = np.zeros((h, w, 3), np.float32)
        normal[prim >= 0] = (0, 0, 1)
        ref_rgb = np.stack([0.2 + 0.6 * xx / w, 0.3 + 0.5 * yy / h, 0.4 * np.ones_like(xx, float)], -1)
        ref_rgb = np.where(prim[..., None] >= 0, ref_rgb, 0).astype(np.float32)
        # references through the provider's codec, as a run stores them (verified on read)
        for mode, frame in (("whitted", Frame(rgb=ref_rgb, depth=depth, normal=normal, prim_id=prim)),
                            ("visibility", Frame(depth=depth, normal=normal, prim_id=prim))):
            ref = SimpleNamespace(mode=mode, spp=1, frame=frame, uv=None, variance=None, meta={})
            provider.save(ref, path / "refs" / f"{key}-{mode}-1spp.npz",
                          key=json.dumps({"scene_key": key, "mode": mode, "spp": 1}, sort_keys=True))
        masks, notes = region_masks(Frame(depth=depth, normal=normal, prim_id=prim), None)
        RunDir(path).write_regions(key, masks, notes)
        for impl, noise, t in ((IMPLS[0], 0.01, 0.004), (IMPLS[1], 0.05, 0.001)):
            for spp in ((1, 4) if impl == IMPLS[1] else (1,)):
                nz = noise / spp
                rgb = np.clip(ref_rgb + rng.normal(0, nz, ref_rgb.shape) * (1 + masks["boundary"][..., None] * 3),
                              0, None).astype(np.float32)
                label = "default" if spp == 1 else f"spp={spp}"
                cid = f"{re.sub('[^A-Za-z0-9]+', '_', name)}--{impl}--{spp}"
                _write_npz(path / "frames" / f"{cid}.npz", rgb=rgb, depth=depth, prim_id=prim)
                rows.append({"cell_id": cid, "scene": name, "scene_key": key, "generator": gen,
                             "scene_params": json.dumps(params), "features": ",".join(sorted(sc.requires)),
                             "width": w, "height": h, "pixels": w * h, "num_triangles": sc.num_triangles,
                             "num_spheres": len(sc.spheres), "num_lights": len(sc.lights), "impl": impl,
                             "settings": json.dumps({"spp": spp}), "settings_label": label, "spp": spp,
                             "status": "ok", "error": None, "compile_s": 0.5, "build_s": 0.01,
                             "setup_s": 0.6, "render_s": t * spp * time_scale, "render_iqr_s": t * 0.02,
                             "repeats": 5, "warmup": 1, "ref_mode": "whitted@1spp",
                             "ref_path": f"refs/{key}-whitted-1spp.npz", "frame_path": f"frames/{cid}.npz",
                             "host": host, **_image_cols(ref_rgb, rgb, masks)})
    # cost growth: raytracer ~ N^0.3, rasterizer ~ N^1 at 64x64; then pixels at 2 triangles
    for n in (100, 1000, 10000, 100000):
        for impl, t in ((IMPLS[0], 1e-3 * n ** 0.3), (IMPLS[1], 1e-5 * n)):
            rows.append({"cell_id": f"tri{n}--{impl}", "scene": f"tris_{n}", "generator": "no_such_generator",
                         "scene_params": "{}", "pixels": 4096, "width": 64, "height": 64,
                         "num_triangles": n, "impl": impl, "settings_label": "default", "status": "ok",
                         "render_s": t * time_scale, "render_iqr_s": 0.01 * t, "setup_s": 1e-4 * n ** 0.9 + 0.5,
                         "compile_s": 0.5, "build_s": 1e-4 * n ** 0.9, "host": host})
    for px in (1024, 8192, 65536):
        for impl, t in ((IMPLS[0], 2e-6 * px), (IMPLS[1], 1e-6 * px + 0.001)):
            rows.append({"cell_id": f"px{px}--{impl}", "scene": f"px_{px}", "generator": "no_such_generator",
                         "scene_params": "{}", "pixels": px, "num_triangles": 2, "impl": impl,
                         "settings_label": "default", "status": "ok", "render_s": t * time_scale,
                         "render_iqr_s": 0.01 * t, "setup_s": 0.5, "host": host})
    rows.append({"cell_id": "phong--unsup", "scene": "phong_spheres", "impl": "toy_renderer",
                 "settings_label": "default", "status": "unsupported", "error": "missing features: phong",
                 "generator": "phong_spheres", "scene_params": "{}", "host": host})
    rows.append({"cell_id": "xss--err", "scene": XSS, "impl": "toy_renderer", "settings_label": "default",
                 "status": "error", "error": f"RenderError: {XSS} & friends", "generator": "phong_spheres",
                 "scene_params": "{}", "host": host})
    df = pd.DataFrame(rows)
    df.to_parquet(path / "results.parquet")
    df.to_csv(path / "results.csv", index=False)
    manifest = {"rastray_format": 1, "suite": "synthetic", "command": ["rastray", "run", "--suite", "synthetic"],
                "versions": {"warp-lang": "1.19", "mitsuba": "3.9"},
                "host": {"hostname": host, "cpu": "Test CPU", "cores": 2},
                "git": {"revision": "abc123", "dirty": False}, "started": "2026-01-01T00:00:00Z",
                "cells_planned": len(df)}
    (path / "manifest.json").write_text(json.dumps(manifest))
    if gates:
        g = pd.DataFrame([{"cell_id": r["cell_id"], "rule": "psnr_min", "metric": "psnr", "region": "all",
                           "value": r.get("psnr"), "limit": 30.0, "tier": "default",
                           "status": "pass" if r.get("psnr", 0) >= 30 else "warn"}
                          for r in rows if r["status"] == "ok" and "psnr" in r])
        g.to_parquet(path / "gates.parquet")
    if stability:
        st = []
        for impl, bp in ((IMPLS[0], 1e6), (IMPLS[1], 1e3)):
            for v in (1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7):
                st.append({"sweep": "distance from origin", "param": "offset", "param_value": v, "impl": impl,
                           "error_metric": "depth_rel_err", "error_value": 1e-7 * v if v < bp else 0.5,
                           "breaking_point": bp})
        pd.DataFrame(st).to_parquet(path / "stability.parquet")
    return path


@pytest.fixture(scope="module")
def synthetic_report(tmp_path_factory):
    run = make_synthetic_run(tmp_path_factory.mktemp("runs") / "run-a")
    index = build_report(run)
    return run, index


def test_synthetic_run_is_non_trivial(synthetic_report):
    run, _ = synthetic_report
    r = load_run(run)
    assert len(r.results) >= 20 and r.results["psnr"].notna().sum() >= 6
    assert r.results["psnr"].dropna().between(15, 60).all()
    st = gate_status(r)
    assert set(st) >= {"pass", "warn", "unsupported", "error"}


def test_report_contents(synthetic_report):
    run, index = synthetic_report
    assert index == run / "report" / "index.html"
    page = index.read_text()
    r = load_run(run)
    # one overview row per cell: defaults first, every sweep point in the folded table after them
    body = page.split('id="overview-table"', 1)[1].split("</table>", 1)[0]
    folded = page.split('id="overview-sweeps-table"', 1)[1].split("</table>", 1)[0] \
        if 'id="overview-sweeps-table"' in page else ""
    assert body.count("<tr data-cell=") + folded.count("<tr data-cell=") == len(r.results)
    assert body.count("<tr data-cell=") == (r.results["settings_label"] == "default").sum()
    # the scene named like a script tag is text, nowhere markup
    assert XSS not in page
    assert html.escape(XSS) in page
    assert "alert(1)" in page
    # the machine, the command
    assert "Test CPU" in page and "rastray run --suite synthetic" in page
    # per-scene numbers and where the error is: the rasterizer loses dB, mostly on boundaries
    m = re.search(r"warp_rasterizer loses ([0-9.]+) dB against warp_raytracer, (\d+)% of it in boundary pixels", page)
    assert m, "region sentence missing"
    assert float(m.group(1)) > 5 and int(m.group(2)) > 30
    # cost growth: fitted slopes as constructed (0.3 and 1.0) in the fit table (not anywhere in
    # the page: the inlined plotly.js contains both strings), and the crossover 100^(1/0.7)
    fits = re.findall(r'<tr><td>(warp_ra\w+)</td><td class="n">([0-9.]+)</td><td class="n">([0-9.]+)</td>', page)
    slopes = {(impl, slope) for impl, slope, _ in fits}
    assert ("warp_raytracer", "0.30") in slopes and ("warp_rasterizer", "1.00") in slopes, fits
    assert "warp_rasterizer and warp_raytracer cross at 720 triangles" in page
    # stability: breaking points of both renderers
    stab = page.split('id="stability"', 1)[1]
    assert re.search(r"<td>warp_rasterizer</td><td class=\"n\">1000</td>", stab)
    assert re.search(r"<td>warp_raytracer</td><td class=\"n\">1e\+06</td>", stab)
    assert "no stability results" not in stab
    # preview: real scenes rendered, the unknown generator says why not
    assert "preview unavailable" in page and "no_such_generator" in page
    # plotly inlined exactly once, no external resources
    assert page.count("<script type=\"text/javascript\">") == 1
    head, rest = page.split('<script type="text/javascript">', 1)
    outside = head + rest.split("</script>", 1)[1]  # the page without plotly.js itself
    assert not re.search(r"""(src|href)=["']https?://""", outside)
    assert "plotly.com" not in outside.replace("displaylogo", "")
    summary = (run / "report" / "summary.md").read_text()
    assert "&lt;script&gt;" in summary and XSS not in summary
    assert summary.count("\n| ") == len(r.results) + 1


def test_report_images_exist_and_decode(synthetic_report):
    from PIL import Image

    _, index = synthetic_report
    page = index.read_text()
    srcs = re.findall(r'<img[^>]*src="([^"]+)"', page)
    assert len(srcs) >= 12
    kinds = {re.sub(r"^img/\d+-|\.png$", "", s) for s in srcs}
    assert {"ref", "frame", "abserr", "flip", "regions", "preview", "colorbar"} <= kinds
    for s in srcs:
        with Image.open(index.parent / s) as im:
            im.load()
            assert im.size[0] > 0
    # tone mapping: the reference picture is rastray.harness.images.tonemap of the linear reference
    from rastray.harness.images import tonemap

    ref_png = next(s for s in srcs if s.endswith("-ref.png"))
    ref = np.load(next((index.parent.parent / "refs").glob("*-whitted-1spp.npz")))
    with Image.open(index.parent / ref_png) as im:
        shown = np.asarray(im)
    candidates = [tonemap(np.load(p)["frame_rgb"]) for p in (index.parent.parent / "refs").glob("*-whitted-*.npz")]
    assert any(c.shape == shown.shape and np.array_equal(c, shown) for c in candidates)
    assert ref["frame_rgb"].max() > 0.5


def test_compare_two_runs(tmp_path):
    a = make_synthetic_run(tmp_path / "new", time_scale=0.5, stability=False, gates=False)
    b = make_synthetic_run(tmp_path / "old", time_scale=1.0, stability=False, gates=False)
    index = build_report(a, against=b, previews=False)
    page = index.read_text()
    sec = page.split('id="compare"', 1)[1]
    assert "faster" in sec and "0.500" in sec and "slower" not in sec
    assert "different hosts" not in sec
    c = make_synthetic_run(tmp_path / "other-host", host="hostB", stability=False, gates=False)
    page = build_report(a, against=c, previews=False, out=tmp_path / "rep2").read_text()
    assert "different hosts: timings are not compared" in page


def test_report_against_from_the_command_line(tmp_path):
    a = make_synthetic_run(tmp_path / "new", time_scale=0.5, stability=False, gates=False)
    b = make_synthetic_run(tmp_path / "old", time_scale=1.0, stability=False, gates=False)
    r = subprocess.run([sys.executable, "-m", "rastray.harness.cli", "report", str(a), "--against", str(b),
                        "--no-preview", "--out", str(tmp_path / "out")], capture_output=True, text=True,
                       cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    sec = (tmp_path / "out" / "index.html").read_text().split('id="compare"', 1)[1]
    assert "faster" in sec and "0.500" in sec and "slower" not in sec
    bad = subprocess.run([sys.executable, "-m", "rastray.harness.cli", "report", str(a), "--against",
                          str(tmp_path / "missing"), "--no-preview", "--out", str(tmp_path / "o2")],
                         capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert bad.returncode == 2 and "missing" in bad.stderr  # a path that is no run: input (2)


def test_report_reads_references_through_the_verified_codec(tmp_path):
    """A corrupt reference is absent to the report, never shown as if it were the reference."""
    from rastray.reports.rundir import load_arrays

    run = make_synthetic_run(tmp_path / "run", stability=False, gates=False)
    ref = sorted((run / "refs").glob("*-whitted-1spp.npz"))[0]
    good = load_arrays(ref)
    assert good["rgb"].max() > 0.5 and good["prim_id"].min() == -1
    _arr = dict(np.load(ref))
    _arr["frame_rgb"] = _arr["frame_rgb"] * 0.5  # changed after writing: the checksum no longer holds
    np.savez_compressed(ref, **_arr)
    assert load_arrays(ref) == {}
    r = load_run(run)
    masks, notes = r.regions(r.results.dropna(subset=["scene_key"]).iloc[0]["scene_key"])
    assert "background" in masks and masks["background"].any()


def test_report_cli(tmp_path):
    run = make_synthetic_run(tmp_path / "run", stability=False, gates=False)
    r = subprocess.run([sys.executable, "-m", "rastray.reports.cli", "report", str(run), "--no-preview",
                        "--out", str(tmp_path / "out")], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "out" / "index.html").is_file() and "report:" in r.stdout
    bad = subprocess.run([sys.executable, "-m", "rastray.reports.cli", "report", str(tmp_path / "nope")],
                         capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert bad.returncode == 2 and "nope" in bad.stderr  # no such directory: input (2)


# ------------------------------------------------------------------------ in a real browser
_CHECK_JS = """
<script>
window.addEventListener("load", function () {
  setTimeout(function () {
    var imgs = Array.prototype.slice.call(document.images);
    var broken = imgs.filter(function (i) { return !(i.complete && i.naturalWidth > 0); })
                     .map(function (i) { return i.getAttribute("src"); });
    var rows = document.querySelectorAll("#overview-table tbody tr, #overview-sweeps-table tbody tr").length;
    var plots = document.querySelectorAll(".js-plotly-plot").length;
    var alerts = window.__alerts || 0;
    console.log("RASTRAY_CHECK " + JSON.stringify({images: imgs.length, broken: broken, rows: rows,
                                                   plots: plots, alerts: alerts}));
  }, 500);
});
</script>
"""
_TRAP_JS = "<script>window.__alerts = 0; window.alert = function () { window.__alerts++; };</script>"


def open_in_chromium(index: Path, screenshot: Path) -> tuple[dict, list[str]]:
    """Load a copy of the page (beside it, so relative links resolve) with a check script added;
    return what the check saw and every other console line Chromium printed."""
    page = index.read_text()
    probe = index.with_name("_browser_check.html")
    probe.write_text(page.replace("<head>", "<head>" + _TRAP_JS, 1).replace("</body>", _CHECK_JS + "</body>", 1))
    try:
        cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--enable-logging=stderr", "--v=0",
               "--hide-scrollbars", "--window-size=1400,2400",
               "--host-resolver-rules=MAP * ~NOTFOUND",  # offline: any network fetch fails
               "--virtual-time-budget=15000",
               f"--screenshot={screenshot}", probe.as_uri()]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    finally:
        probe.unlink(missing_ok=True)
    console = [ln for ln in r.stderr.splitlines() if ":CONSOLE" in ln]
    checks = [ln for ln in console if "RASTRAY_CHECK" in ln]
    noise = ("dbus", "vaapi", "sandbox_linux", "idle_linux")
    said = "\n".join(ln for ln in r.stderr.splitlines() if not any(n in ln for n in noise))
    assert checks, f"the page never reported back; chromium said:\n{said[-3000:]}"
    data = json.loads(re.search(r"RASTRAY_CHECK (\{.*?\})\"", checks[-1]).group(1).replace('\\"', '"'))
    return data, [ln for ln in console if "RASTRAY_CHECK" not in ln]


def _assert_page_ok(index: Path, n_cells: int, shot: Path):
    data, others = open_in_chromium(index, shot)
    assert others == [], f"console messages: {others}"
    assert data["broken"] == [] and data["images"] >= 3
    assert data["rows"] == n_cells
    assert data["plots"] >= 1
    assert data["alerts"] == 0
    assert shot.is_file() and shot.stat().st_size > 10_000


@pytest.mark.skipif(not os.path.exists(CHROMIUM), reason="Debian chromium is not installed (make system)")
def test_report_in_chromium_synthetic(synthetic_report):
    run, index = synthetic_report
    _assert_page_ok(index, len(load_run(run).results), run / "report" / "screenshot.png")


@pytest.mark.slow
@pytest.mark.skipif(not os.path.exists(CHROMIUM), reason="Debian chromium is not installed (make system)")
def test_report_of_real_smoke_run_in_chromium(tmp_path, smoke_run):
    assert smoke_run.returncode == 0, smoke_run.stdout[-2000:] + smoke_run.stderr[-2000:]
    out = tmp_path / "smoke"
    shutil.copytree(smoke_run.path, out)  # the session's run is shared: write into a copy
    th = ROOT / "harness" / "thresholds" / "default.toml"
    if th.is_file():  # verdicts for the status column (exit status says pass/warn/fail: not ours)
        subprocess.run([sys.executable, "-m", "rastray.harness.cli", "gate", str(out), "--thresholds", str(th)],
                       capture_output=True, text=True, cwd=ROOT, timeout=300)
    r = subprocess.run([sys.executable, "-m", "rastray.harness.cli", "report", str(out)], capture_output=True,
                       text=True, cwd=ROOT, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    index = out / "report" / "index.html"
    assert str(index) in r.stdout
    results = load_run(out).results
    assert len(results) >= 2 and (results["status"] == "ok").any()
    _assert_page_ok(index, len(results), out / "report" / "screenshot.png")
    page = index.read_text()
    if (out / "gates.parquet").is_file():
        assert '<span class="status st-pass">pass</span>' in page
    # the run against itself: every common cell has ratio 1 and nothing changed
    same = build_report(out, against=out, out=tmp_path / "self", previews=False).read_text()
    sec = same.split('id="compare"', 1)[1]
    n_ok = int((results["status"] == "ok").sum())
    assert sec.count("<td>within spread</td>") >= n_ok and "faster" not in sec and "slower" not in sec
    keep = os.environ.get("RASTRAY_SCREENSHOT_DIR")  # where a person wants to look at it
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
        shutil.copy(out / "report" / "screenshot.png", Path(keep) / "smoke-report.png")


def test_report_of_a_run_where_nothing_finished(tmp_path):
    """Only error / unsupported rows, no manifest, no frames: the page still builds and says so."""
    run = tmp_path / "broken"
    (run / "cells").mkdir(parents=True)
    for i, (st, msg) in enumerate((("error", "RenderError: boom"), ("unsupported", "missing: mirror"),
                                   ("timeout", "cell timed out after 120 s"))):
        (run / "cells" / f"c{i}.json").write_text(json.dumps(
            {"cell_id": f"c{i}", "scene": f"s{i % 2}", "impl": "warp_raytracer", "status": st, "error": msg}))
    index = build_report(run, previews=False)
    page = index.read_text()
    body = page.split('id="overview-table"', 1)[1].split("</table>", 1)[0]
    assert body.count("<tr data-cell=") == 3
    assert "RenderError: boom" in page and "cell timed out" in page
    assert "no finished cell with a PSNR" in page and "no stability results" in page
    with pytest.raises(FileNotFoundError):
        build_report(tmp_path / "empty-dir-that-does-not-exist")


def test_report_is_bit_identical_on_rebuild(synthetic_report, tmp_path):
    run, _ = synthetic_report
    a = build_report(run, out=tmp_path / "a", previews=False).parent
    b = build_report(run, out=tmp_path / "b", previews=False).parent
    fa = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert fa == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file()) and len(fa) > 10
    for rel in fa:
        assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel


def test_field_and_overhead_tables_of_the_smoke_run(smoke_run, capsys):
    """``rastray report RUN --field`` and ``--overhead`` read the run and print their tables; the
    overhead parts add up to at most the cells' own wall time, timed rendering included."""
    from rastray.harness.cli import main

    assert main(["report", str(smoke_run.path), "--field"]) == 0
    out = capsys.readouterr().out
    assert "ratio to fastest peer" in out and "warp_raytracer" in out and "x vs " in out
    run0 = load_run(smoke_run.path)
    longest = max(run0.results["scene"].astype(str), key=len)
    assert longest in out  # whole scene names, never cut
    run = load_run(smoke_run.path)
    o = analysis.overhead(run.results, run.manifest)
    assert o["cells"] >= 10 and o["cell_wall_s"] > 0 and o["run_wall_s"] >= o["cell_wall_s"] * 0.5
    parts = [o[c] for c, _ in analysis.OVERHEAD_PARTS]
    assert all(np.isfinite(v) and v >= 0 for v in parts)
    assert o["render_timed_total_s"] > 0 and o["metrics_s"] > 0 and o["frame_write_s"] > 0
    assert sum(parts) <= o["cell_wall_s"] * 1.001 and 0 < o["timed_share"] < 1
    assert {b["impl"] for b in o["by_impl"]} >= {"warp_raytracer", "warp_rasterizer"}
    assert main(["report", str(smoke_run.path), "--overhead"]) == 0
    txt = capsys.readouterr().out
    assert "timed rendering / cells' wall time:" in txt and "%" in txt and "warp_rasterizer" in txt
    assert not (smoke_run.path / "report").exists()  # printed, no report written
