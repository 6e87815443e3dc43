"""The gate, tested like any other code.

The centre is a mutation test: a real passing run (the real CLI, warp_raytracer against real
Mitsuba references), then known faults injected into copies of it -- a one-pixel shift, a blanked
8x8 region, a gamma change, a dropped light, a 2x slowdown -- and the gate must fail each, while
the untouched copy and a real clean rerun must not fail (no false alarm). The table of faults and
verdicts is printed into the test output.
"""
from __future__ import annotations

import json
import os
import shutil
import textwrap
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rastray.harness import gates

SUITE = """
name = "gate_mutation"
description = "gate mutation test: shadows, a checker texture, two lights, Phong"
[timing]
warmup = 1
repeats = 5
timeout_s = 120
[[scene]]
generator = "spheres_checker"
params = { width = 64, height = 64 }
[[scene]]
generator = "phong_spheres"
params = { width = 64, height = 64 }
"""


def _rastray(*argv) -> int:
    from rastray.harness.cli import main

    return main(list(argv))


LOADS: list[float] = []  # load averages seen while the two runs were made


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two real runs of the smoke suite with both Warp renderers (the second is the clean rerun).
    The rasterizer's slower cells take long enough (5-15 ms) for a slowdown verdict; the
    raytracer's sub-millisecond ones are skipped by the speed rule's min_time_s, and say so."""
    d = tmp_path_factory.mktemp("gate")
    out = []
    LOADS.append(os.getloadavg()[0])
    for name in ("run1", "run2"):
        code = _rastray("run", "--suite", "smoke", "--out", str(d / name), "--impl", "warp_raytracer",
                        "--impl", "warp_rasterizer", "--no-progress")
        assert code == 0
        out.append(d / name)
        LOADS.append(os.getloadavg()[0])
    df = pd.read_parquet(out[0] / "results.parquet")
    assert set(df["status"]) == {"ok"} and len(df) >= 6, df[["cell_id", "status", "error"]]
    assert {"spheres", "phong"} <= set(df["scene"])
    return out


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def _cell(run: Path, scene: str, impl: str = "warp_raytracer") -> dict:
    df = pd.read_parquet(run / "results.parquet")
    return df[(df["scene"] == scene) & (df["impl"] == impl)].iloc[0].to_dict()


def _edit_frame(run: Path, scene: str, fn) -> None:
    """Replace a cell's stored frame by ``fn(arrays)`` and recompute its metric columns exactly
    as the run does (rastray.harness.metrics.cell_metrics against the run's references), as if the
    renderer had produced the faulty frame."""
    from rastray.harness.metrics import cell_metrics
    from rastray.impls.base import Frame
    from rastray.impls.mitsuba_reference import load_reference
    from rastray.scenes import generators

    row = _cell(run, scene)
    p = run / row["frame_path"]
    with np.load(p) as z:
        arrays = {k: z[k].copy() for k in z.files}
    arrays = fn(arrays)
    np.savez(p, **arrays)
    sc = generators.make(row["generator"], **json.loads(row["scene_params"]))
    refs = {"whitted": load_reference(run / row["ref_path"]),
            "visibility": load_reference(next((run / "refs").glob(f"{row['scene_key']}-visibility-*.npz")))}
    frame = Frame(**{k: arrays[k] for k in ("rgb", "depth", "normal", "prim_id") if k in arrays})
    cols = cell_metrics(refs, frame, sc)
    df = pd.read_parquet(run / "results.parquet")
    sel = df["cell_id"] == row["cell_id"]
    for k, v in cols.items():
        if isinstance(v, str):
            df[k] = df[k].astype(object) if k in df.columns else None
        else:
            df[k] = pd.to_numeric(df[k], errors="coerce") if k in df.columns else np.nan
        df.loc[sel, k] = v
    df.to_parquet(run / "results.parquet", index=False)


def _edit_results(run: Path, fn) -> None:
    df = fn(pd.read_parquet(run / "results.parquet"))
    df.to_parquet(run / "results.parquet", index=False)


# ------------------------------------------------------------------ the faults
def shift_one_pixel(a):
    return {k: np.roll(v, 1, axis=1) for k, v in a.items()}


def blank_8x8(a):
    rgb = a["rgb"]
    lum = rgb.mean(axis=-1)
    # the brightest 8x8 block (a blank in the dark background would be invisible to any metric)
    s = np.lib.stride_tricks.sliding_window_view(lum, (8, 8)).mean(axis=(-1, -2))
    y, x = np.unravel_index(np.argmax(s), s.shape)
    rgb[y:y + 8, x:x + 8] = 0
    a["rgb"] = rgb
    a["_blank_at"] = np.array([x, y])
    return a


def gamma(a):
    a["rgb"] = np.power(np.clip(a["rgb"], 0, None), 1 / 2.2).astype(np.float32)  # encoded twice
    return a


def slowdown(df):
    for c in ("render_s", "render_iqr_s", "render_min_s", "render_max_s"):
        if c in df.columns:
            df[c] = df[c] * 2.0
    return df


def dropped_light_rgb(run: Path, scene_name: str) -> np.ndarray:
    """The Whitted image of the scene without its weaker light (Mitsuba), as a renderer that
    forgot a light would show it."""
    from rastray.impls.mitsuba_reference import render_reference
    from rastray.scenes import generators

    row = _cell(run, scene_name)
    sc = generators.make(row["generator"], **json.loads(row["scene_params"]))
    assert sc.key == row["scene_key"] and len(sc.lights) == 2
    sc = sc.replace(lights=sc.lights[:1])  # phong_spheres: keep the point light, drop the sun
    return render_reference(sc, "whitted").frame.rgb


def _fails(vs, cell_sub):
    return [v for v in vs if cell_sub in v.cell_id and v.status in ("fail", "error")]


def _row(fault, vs, cell_sub):
    bad = _fails(vs, cell_sub) + [v for v in vs if cell_sub in v.cell_id and v.status == "warn"]
    code = gates.exit_code(vs)
    what = "; ".join(f"{v.status} {v.rule}={gates._fmt(v.value)} (limit {gates._fmt(v.limit)}"
                     + (f", worst {v.worst_pixel}" if v.worst_pixel else "") + ")" for v in bad[:5])
    return f"| {fault:<16} | {cell_sub:<16} | {code} | {len(_fails(vs, cell_sub))} | {what or '-'} |"


def test_mutations_fail_and_clean_reruns_pass(runs, tmp_path, capsys):
    run1, run2 = runs
    th = gates.load_thresholds()
    table = ["| fault            | cell             | exit | failed rules | numbers |",
             "|---|---|---|---|---|"]
    results = {}

    # clean: the untouched copy against itself as baseline, and the real rerun against run1
    vs = gates.evaluate(_copy(run1, tmp_path / "clean"), th, baseline=run1)
    table.append(_row("none (copy)", vs, "spheres"))
    results["clean_copy"] = vs
    vs = gates.evaluate(run2, th, baseline=run1)
    table.append(_row("none (rerun)", vs, "spheres"))
    results["clean_rerun"] = vs

    faults = {
        "1px shift": ("spheres", lambda d: _edit_frame(d, "spheres", shift_one_pixel)),
        "blank 8x8": ("spheres", lambda d: _edit_frame(d, "spheres", blank_8x8)),
        "gamma 1/2.2": ("spheres", lambda d: _edit_frame(d, "spheres", gamma)),
        "dropped light": ("phong", lambda d: _edit_frame(
            d, "phong", lambda a: {**a, "rgb": dropped_light_rgb(d, "phong")})),
        "2x slowdown": ("phong", lambda d: _edit_results(d, slowdown)),
    }
    for i, (name, (scene, inject)) in enumerate(faults.items()):
        d = _copy(run1, tmp_path / f"fault{i}")
        inject(d)
        vs = gates.evaluate(d, th, baseline=run1)
        results[name] = vs
        table.append(_row(name, vs, scene))
    with capsys.disabled():
        print("\n\ninjected faults and the gate's verdicts (default thresholds, baseline = the clean run)")
        print("\n".join(table) + "\n")

    perf = {"speed_regression"}
    for clean in ("clean_copy", "clean_rerun"):
        vs = results[clean]
        bad = [gates.verdict_line(v) for v in vs if v.status in ("fail", "error") and v.rule not in perf]
        assert not bad, (clean, bad)
        assert sum(v.status == "pass" for v in vs) >= 16  # the rules really ran, not all skipped
    # Timing of a real rerun can only be asserted on a machine that is not saturated by others
    # (measured on the shared 2-core box: a 1 ms render swung 5x between runs at load 4+).
    # the busiest moment of the two runs and of now decides: a burst from a parallel test
    # during run2 is as disturbing as one now
    load, cores = max(LOADS + [os.getloadavg()[0]]), os.cpu_count() or 1
    rerun_perf = [v for v in results["clean_rerun"] if v.rule in perf]
    if load < 0.75 * cores:
        assert all(v.status != "fail" for v in rerun_perf), [gates.verdict_line(v) for v in rerun_perf]
    else:
        with capsys.disabled():
            print(f"clean rerun: speed not asserted (load average {load:.1f} on {cores} cores): "
                  + "; ".join(gates.verdict_line(v) for v in rerun_perf))
    assert gates.exit_code(results["clean_copy"]) == gates.EXIT_PASS
    for name, (scene, _) in faults.items():
        assert gates.exit_code(results[name]) == gates.EXIT_FAIL, name
        assert _fails(results[name], scene), name
    # every fault is caught for the right reason
    rules = {n: {v.rule for v in _fails(results[n], s)} for n, (s, _) in faults.items()}
    assert "pixels" in rules["1px shift"]
    assert "pixels" in rules["blank 8x8"]
    assert {"psnr", "pixels"} <= rules["gamma 1/2.2"]
    assert "pixels" in rules["dropped light"] or "psnr" in rules["dropped light"]
    assert rules["2x slowdown"] == {"speed_regression"}
    slow = [v for v in results["2x slowdown"] if v.rule == "speed_regression"]
    assert all(abs(v.value - 2.0) < 1e-6 for v in slow)  # a ratio of medians, calibration-normalised
    assert any(v.status == "fail" for v in slow)
    assert all(v.status == "skipped" and "min_time_s" in v.message for v in slow if v.status != "fail")


def test_blank_region_worst_pixel_is_reported_inside_it(runs, tmp_path):
    d = _copy(runs[0], tmp_path / "blank")
    _edit_frame(d, "spheres", blank_8x8)
    with np.load(d / _cell(d, "spheres")["frame_path"]) as z:
        bx, by = z["_blank_at"]
    vs = gates.evaluate(d, gates.load_thresholds())
    v = next(v for v in vs if v.rule == "pixels" and "spheres" in v.cell_id and "raytracer" in v.cell_id)
    assert v.status == "fail" and "hard cap" in v.message
    x, y = (int(t) for t in v.worst_pixel.split("=")[0].split(","))
    assert bx <= x < bx + 8 and by <= y < by + 8
    assert v.share_over > 0


def test_cli_outputs_exit_codes_junit_markdown_parquet(runs, tmp_path, monkeypatch):
    d = _copy(runs[0], tmp_path / "cli")
    junit, md = tmp_path / "j.xml", tmp_path / "s.md"
    summary = tmp_path / "step_summary.md"
    monkeypatch.setenv("GITHUB_STEP_SUMMARY", str(summary))
    assert _rastray("gate", str(d), "--junit", str(junit), "--markdown", str(md)) == 0
    _edit_frame(d, "spheres", gamma)
    assert _rastray("gate", str(d), "--junit", str(junit), "--markdown", str(md)) == 2
    root = ET.fromstring(junit.read_text())
    ts = root.find("testsuite")
    assert int(ts.get("tests")) >= 6 and ts.get("failures") == "1"
    failing = [tc for tc in ts.iter("testcase") if tc.find("failure") is not None]
    assert len(failing) == 1 and "spheres" in failing[0].get("classname")
    assert "psnr" in failing[0].find("failure").get("message")
    text = md.read_text()
    assert text.startswith("## rastray gate: FAIL")
    first = next(line for line in text.splitlines() if line.startswith("| **"))
    assert "spheres" in first and "fail" in first  # worst cell first
    assert "worst pixel" in text and "share over" in text
    assert summary.read_text().count("## rastray gate") == 2
    g = pd.read_parquet(d / "gates.parquet")
    assert len(g) == 2 * len(gates.evaluate(d, gates.load_thresholds()))  # appended, not replaced
    assert set(g["status"]) >= {"pass", "fail"} and g["thresholds_sha"].nunique() == 1
    # unusable input
    assert _rastray("gate", str(tmp_path / "nope")) == 3
    bad = tmp_path / "bad.toml"
    bad.write_text("[rules.psnr]\nmetric = 'psnr'\nfail_belw = 3\n")
    assert _rastray("gate", str(d), "--thresholds", str(bad)) == 3
    bad.write_text("[rules.psnr\n")
    assert _rastray("gate", str(d), "--thresholds", str(bad)) == 3
    (d / _cell(d, "room")["frame_path"]).unlink()  # a run that lost a frame cannot be judged
    assert _rastray("gate", str(d), "--no-append") == 3


def test_warn_tier_exits_1(runs, tmp_path):
    th = tmp_path / "t.toml"
    th.write_text("version = 1\n[rules.psnr]\nmetric = 'psnr'\nfail_below = 10\nwarn_below = 1000\n")
    assert _rastray("gate", str(runs[0]), "--thresholds", str(th), "--no-append") == 1
    vs = gates.evaluate(runs[0], th)
    finite = [v for v in vs if np.isfinite(v.value)]
    assert len(finite) >= 4 and all(v.status == "warn" and v.tier == "warn" and v.limit == 1000 for v in finite)
    assert all(v.status == "pass" for v in vs if v.value == np.inf)  # bit-exact cells: inf dB


def test_overrides_per_scene_renderer_settings(runs, tmp_path):
    th = tmp_path / "t.toml"
    th.write_text(textwrap.dedent("""
        version = 1
        [rules.psnr]
        metric = "psnr"
        fail_below = 1000
        [[overrides]]
        match = { scene = "phon*", impl = "warp_*" }
        [overrides.rules.psnr]
        fail_below = 20
        [[overrides]]
        match = { suite = "smoke", settings_label = "default" }
        [overrides.rules.shadow_psnr]
        metric = "psnr"
        region = "shadow"
        fail_below = 20
        [[overrides]]
        match = { impl = "someone_else" }
        [overrides.rules.psnr]
        enabled = false
    """))
    vs = gates.evaluate(runs[0], th)
    by = {(v.scene, v.rule): v for v in vs}
    assert by[("spheres", "psnr")].status == "fail"
    assert by[("phong", "psnr")].status == "pass" and by[("phong", "psnr")].limit == 20
    sh = by[("spheres", "shadow_psnr")]
    assert sh.metric == "psnr@shadow" and sh.status == "pass"


def test_region_rule_computed_from_frames_matches_column(runs):
    """A metric@region the run did not store is computed from the frames; where the run did store
    it, both ways agree."""
    run = gates._RunData(runs[0])
    row = next(r for r in run.rows() if r["scene"] == "spheres")
    stored = row["rmse@shadow"]
    row2 = {k: v for k, v in row.items() if k != "rmse@shadow"}
    v, col, msg, skip = gates._metric_value(run, row2, "rmse", "shadow")
    assert not skip
    assert col == "rmse@shadow" and msg == "computed from frames"
    assert v == pytest.approx(stored, rel=1e-6, abs=1e-9)
    v, _, msg, _ = gates._metric_value(run, row, "flip_hdr", "~boundary&~background")
    assert np.isfinite(v) and v >= 0 and msg == "computed from frames"


def test_update_baseline_rewrites_only_failing_and_new(runs, tmp_path, capsys):
    base = _copy(runs[0], tmp_path / "base")
    cur = _copy(runs[0], tmp_path / "cur")
    new_id = _cell(cur, "spheres")["cell_id"]
    # one cell regresses (2x slower): the slowest other one, which must be long enough for the
    # speed rule to judge (min_time_s, 5 ms; the rasterizer's smoke frames, once ~50 ms, now take
    # 5-15 ms, and the phong cell this test used to pick was sometimes under 5 ms: skipped, exit 0)
    df0 = pd.read_parquet(cur / "results.parquet")
    cand = df0[(df0["status"] == "ok") & (df0["cell_id"] != new_id)].sort_values("render_s")
    slow_id = cand.iloc[-1]["cell_id"]
    assert cand.iloc[-1]["render_s"] >= 2 * 0.005, cand[["cell_id", "render_s"]]
    def slow_one(df):
        sel = df["cell_id"] == slow_id
        for c in ("render_s", "render_iqr_s", "render_min_s", "render_max_s"):
            df.loc[sel, c] = df.loc[sel, c] * 2.0
        return df
    _edit_results(cur, slow_one)
    # ... and the baseline lacks the other one (a new entry)
    _edit_results(base, lambda df: df[df["cell_id"] != new_id].reset_index(drop=True))
    before = pd.read_parquet(base / "results.parquet")
    code = _rastray("gate", str(cur), "--baseline", str(base), "--update-baseline", "--no-append")
    out = capsys.readouterr().out
    assert code == 2
    assert f"baseline updated: {slow_id}" in out and f"baseline added: {new_id}" in out
    after = pd.read_parquet(base / "results.parquet").set_index("cell_id")
    all_ids = set(pd.read_parquet(cur / "results.parquet")["cell_id"])
    assert set(after.index) == all_ids and len(all_ids) >= 6
    b = before.set_index("cell_id")
    assert after.loc[slow_id, "render_s"] == pytest.approx(2 * b.loc[slow_id, "render_s"])
    for cid in all_ids - {slow_id, new_id}:  # untouched entries stay as they were
        assert f"baseline updated: {cid}" not in out and f"baseline added: {cid}" not in out
        assert after.loc[cid, "render_s"] == b.loc[cid, "render_s"]
    # now the regressed run passes against the updated baseline, and nothing more is rewritten
    assert _rastray("gate", str(cur), "--baseline", str(base), "--update-baseline", "--no-append") == 0
    out = capsys.readouterr().out
    assert "0 updated, 0 added" in out


def test_error_and_unsupported_cells(tmp_path):
    """Rows that did not render: error/timeout fail the gate, unsupported is skipped."""
    d = tmp_path / "run"
    d.mkdir()
    pd.DataFrame([
        {"cell_id": "a--x--1", "scene": "a", "impl": "x", "settings_label": "default", "status": "error",
         "error": "boom"},
        {"cell_id": "b--x--1", "scene": "b", "impl": "x", "settings_label": "default", "status": "unsupported",
         "error": "mirror"},
    ]).to_parquet(d / "results.parquet")
    (d / "manifest.json").write_text(json.dumps({"cells_planned": 2, "finished": "2026-01-01T00:00:00Z"}))
    vs = gates.evaluate(d, gates.load_thresholds())
    assert [(v.cell_id, v.status) for v in vs] == [("a--x--1", "error"), ("b--x--1", "skipped")]
    assert gates.exit_code(vs) == gates.EXIT_FAIL
    xml = gates.write_junit(vs, None)
    assert "<error" in xml and "<skipped" in xml


def test_thresholds_validation_names_the_problem(tmp_path):
    p = tmp_path / "t.toml"
    cases = {
        "[rules.a]\nkind = 'pixle'\n": "kind 'pixle'",
        "[rules.a]\nmetric = 'psnr'\n": "needs a limit",
        "[rules.a]\nmetric = 'psnr'\nfail_below = 'x'\n": "finite number",
        "[rules.a]\nkind = 'pixel'\nregion = 'shadows'\nfail_percent = 1\n": "'shadows' is not one of",
        "[[overrides]]\nmatch = { renderer = 'x' }\n": "unknown key(s) ['renderer']",
        "version = 2\n": "unsupported thresholds version",
        "[rule.a]\n": "unknown top-level key(s) ['rule']",
    }
    for body, want in cases.items():
        p.write_text(body)
        with pytest.raises(gates.GateError, match=None) as e:
            gates.load_thresholds(p)
        assert want in str(e.value), (body, str(e.value))
    # extends: the CI example starts from the defaults and adds its own rules
    ci = gates.load_thresholds(gates.DEFAULT_THRESHOLDS.parent / "ci-example.toml")
    assert {"psnr", "pixels", "speed_budget"} <= set(ci.rules) and ci.rules["psnr"]["fail_below"] == 30.0
    assert ci.rules["psnr"]["warn_below"] == 34.0  # inherited


def test_tiers_closed_form():
    r = {"fail_below": 10.0, "warn_below": 20.0}
    assert gates._tiered(5.0, r) == ("fail", 10.0, "fail")
    assert gates._tiered(15.0, r) == ("warn", 20.0, "warn")
    assert gates._tiered(25.0, r) == ("pass", 20.0, "warn")
    assert gates._tiered(float("nan"), r)[0] == "skipped"
    assert gates._tiered(0.2, {"fail_above": 0.1})[0] == "fail"
    assert gates.region_mask("~boundary&~mirror", {"boundary": np.array([[True, False]]),
                                                   "mirror": np.array([[False, True]])}, (1, 2)).tolist() == [[False, False]]


# ------------------------------------------------------------------ the pytest plugin
def _pytest(args, cwd):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-q", *args],
                          cwd=cwd, capture_output=True, text=True, timeout=600)


def test_pytest_plugin_one_test_per_cell_with_gate_numbers(runs, tmp_path):
    """`pytest --rastray-run DIR` (entry point plugin): one test per cell, failures show the
    gate's numbers, warnings and verdicts reach --junitxml."""
    bad = _copy(runs[0], tmp_path / "bad")
    _edit_frame(bad, "spheres", gamma)
    junit = tmp_path / "p.xml"
    r = _pytest(["--rastray-run", str(bad), "--rastray-only", f"--junitxml={junit}"], tmp_path)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "1 failed, 11 passed" in r.stdout
    assert "rastray gate: cell spheres-" in r.stdout and "FAIL psnr: psnr@all = " in r.stdout
    assert "limit 28, fail" in r.stdout
    cases = ET.parse(junit).getroot().find("testsuite").findall("testcase")
    assert len(cases) == 12 and any(c.find("properties") is not None for c in cases)
    r = _pytest(["--rastray-run", str(runs[0]), "--rastray-only"], tmp_path)
    assert r.returncode == 0 and "12 passed" in r.stdout, r.stdout + r.stderr
    # without its options the plugin does nothing
    (tmp_path / "test_x.py").write_text("def test_x():\n    pass\n")
    r = _pytest([str(tmp_path / "test_x.py")], tmp_path)
    assert r.returncode == 0 and "1 passed" in r.stdout


def test_pytest_plugin_runs_a_suite(tmp_path):
    """`pytest --rastray-suite FILE`: collection plans the cells (no rendering), the first item
    runs the suite once, each cell is one test."""
    suite = tmp_path / "s.toml"
    suite.write_text(SUITE.replace("phong_spheres", "vertex_color_triangle").replace("64", "32"))
    r = _pytest(["--rastray-suite", str(suite), "--rastray-impl", "warp_raytracer", "--rastray-only",
                 "--collect-only"], tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "rastray[s.toml]::spheres_checker::warp_raytracer[default]" in r.stdout
    assert "rastray[s.toml]::vertex_color_triangle::warp_raytracer[default]" in r.stdout
    assert not (tmp_path / "out").exists()
    out = tmp_path / "out"
    r = _pytest(["--rastray-suite", str(suite), "--rastray-impl", "warp_raytracer", "--rastray-only",
                 "--rastray-out", str(out), "-rA"], tmp_path)
    assert r.returncode == 0 and "2 passed" in r.stdout, r.stdout + r.stderr
    assert (out / "gates.parquet").exists() and (out / "gate" / "summary.md").exists()


@pytest.mark.slow
def test_default_thresholds_pass_a_clean_smoke_run_of_the_rasterizer(tmp_path):
    """The shipped defaults must not fail a shipped renderer on the smoke suite: the rasterizer's
    cube-map mirrors and shadow maps are judged by their own region rules (default.toml), and
    everywhere else it is held to the raytracer's limits."""
    out = tmp_path / "r"
    assert _rastray("run", "--suite", "smoke", "--out", str(out), "--impl", "warp_rasterizer", "--no-progress") == 0
    vs = gates.evaluate(out, gates.load_thresholds())
    bad = [f"{v.cell_id}: {gates.verdict_line(v)}" for v in vs if v.status in ("fail", "error")]
    assert not bad, bad
    rules = {v.rule for v in vs if v.status == "pass"}
    assert {"pixels", "pixels_mirror", "psnr_mirror", "pixels_shadow_edge"} <= rules  # really judged


def test_path_reference_z_test_rule_reports_the_noise_floor(tmp_path):
    """A suite with a path-traced reference: the run keeps its variance, cell_metrics writes the
    Z-test share and the noise floor, and an enabled path_ztest rule reports the floor beside
    the error. (A Whitted renderer at 1 spp vs a path-traced, pixel-integrated reference is
    expected to fail the Z-test: no interreflection, no anti-aliasing.)"""
    suite = tmp_path / "p.toml"
    suite.write_text(textwrap.dedent("""
        name = "path_validation"
        [timing]
        warmup = 1
        repeats = 2
        [reference]
        path_spp = 64
        [[scene]]
        generator = "spheres_checker"
        params = { width = 24, height = 24 }
    """))
    out = tmp_path / "r"
    assert _rastray("run", "--suite", str(suite), "--out", str(out), "--impl", "warp_raytracer", "--no-progress") == 0
    row = pd.read_parquet(out / "results.parquet").iloc[0]
    assert 0 < row["path_noise_rmse"] < row["path_rmse"] and 0 <= row["path_ztest_pass"] <= 1
    assert row["path_ztest_alpha"] == pytest.approx(1 - 0.99 ** (1 / (24 * 24 * 3)))
    th = tmp_path / "t.toml"
    th.write_text("version = 1\n[rules.z]\nmetric = 'path_ztest_pass'\nfail_below = 0.9975\n"
                  "[rules.p]\nmetric = 'path_rmse'\nregion = 'shadow'\nfail_above = 10\n")
    vs = {v.rule: v for v in gates.evaluate(out, th)}
    assert vs["z"].status == "fail" and "noise floor" in vs["z"].message
    assert vs["p"].status == "pass" and vs["p"].metric == "path_rmse@shadow"
    assert f"{row['path_noise_rmse@shadow']:.4g}" in vs["p"].message


def test_update_baseline_creates_a_missing_baseline(runs, tmp_path, capsys):
    base = tmp_path / "new_base"
    assert _rastray("gate", str(runs[0]), "--baseline", str(base), "--update-baseline", "--no-append") == 0
    out = capsys.readouterr().out
    ids = set(pd.read_parquet(runs[0] / "results.parquet")["cell_id"])
    assert set(pd.read_parquet(base / "results.parquet")["cell_id"]) == ids
    assert all(f"baseline added: {cid}" in out for cid in ids)
    assert _rastray("gate", str(runs[0]), "--baseline", str(base), "--no-append") == 0


# ------------------------------------------------------------------ never vacuous (issue 10.3)
def _gate_cli(*argv, capsys=None) -> tuple[int, str]:
    code = _rastray("gate", *argv, "--no-append")
    out = ""
    if capsys is not None:
        c = capsys.readouterr()
        out = c.out + c.err
    return code, out


def _set_cell(run: Path, scene: str, **cols) -> None:
    row = _cell(run, scene)

    def fn(df):
        sel = df["cell_id"] == row["cell_id"]
        for k, v in cols.items():
            if k not in df.columns:
                df[k] = None if isinstance(v, (str, bool)) else np.nan
            if isinstance(v, (str, bool)):
                df[k] = df[k].astype(object)
            df.loc[sel, k] = v
        return df
    _edit_results(run, fn)


def _manifest(run: Path, **changes) -> None:
    m = json.loads((run / "manifest.json").read_text())
    for k, v in changes.items():
        if v is None:
            m.pop(k, None)
        else:
            m[k] = v
    (run / "manifest.json").write_text(json.dumps(m))


def test_vacuous_and_unusable_inputs_never_pass(runs, tmp_path, capsys):
    """Each input that used to PASS (exit 0) or give the wrong code, measured before the fix:
    a typo in a metric name, an empty thresholds file, every reference failed, a run killed at 5
    of its cells, a NaN PSNR, a corrupt reference / frame, a cell nothing could be checked on, an
    untrusted reference. Each now gets the code the README documents, with the reason."""
    run1 = runs[0]
    table = ["| input | exit | reason (first line) |", "|---|---|---|"]
    seen = {}

    def case(name, want, d, *extra, expect=""):
        code, out = _gate_cli(str(d), *extra, capsys=capsys)
        line = next((ln for ln in out.splitlines() if expect and expect in ln), out.strip().splitlines()[-1])
        table.append(f"| {name} | {code} | {line[:110]} |")
        seen[name] = (code, want, out, expect)

    typo = tmp_path / "typo.toml"
    typo.write_text("[rules.psnr]\nmetric = 'psnrr'\nfail_below = 28.0\n")
    case("metric name typo", 3, _copy(run1, tmp_path / "a"), "--thresholds", str(typo),
         expect="unknown metric 'psnrr'")
    empty = tmp_path / "empty.toml"
    empty.write_text("version = 1\n")
    case("empty thresholds", 3, _copy(run1, tmp_path / "b"), "--thresholds", str(empty), expect="no enabled rule")
    off = tmp_path / "off.toml"
    off.write_text("extends = 'rastray:default'\n" + "".join(
        f"[rules.{n}]\nenabled = false\n" for n in gates.load_thresholds().rules))
    case("every default rule disabled", 2, _copy(run1, tmp_path / "b2"), "--thresholds", str(off),
         expect="no enabled rule applies")

    d = _copy(run1, tmp_path / "c")
    keys = sorted({_cell(d, s)["scene_key"] for s in ("spheres", "phong")})
    _manifest(d, reference_errors=[{"ref": f"{k}-whitted-1", "scene": "", "status": "error",
                                    "message": "worker died"} for k in keys])
    case("every reference failed", 3, d, expect="reference failed")

    d = _copy(run1, tmp_path / "e")
    _edit_results(d, lambda df: df.iloc[:5].reset_index(drop=True))
    _manifest(d, finished=None)
    case("run killed after 5 cells", 3, d, expect="incomplete run")
    seen_allow = _gate_cli(str(d), "--allow-incomplete", capsys=capsys)

    d = _copy(run1, tmp_path / "f")
    _set_cell(d, "spheres", psnr=float("nan"))
    case("NaN psnr", 2, d, expect="NaN")

    d = _copy(run1, tmp_path / "g")
    ref = d / _cell(d, "spheres")["ref_path"]
    ref.write_bytes(ref.read_bytes()[:100])
    case("truncated reference", 3, d, expect="unreadable")
    d = _copy(run1, tmp_path / "h")
    (d / _cell(d, "phong")["frame_path"]).write_bytes(b"garbage")
    case("garbage frame", 3, d, expect="unreadable frame")

    path_only = tmp_path / "path_only.toml"
    path_only.write_text("[rules.path]\nmetric = 'path_psnr'\nfail_below = 20.0\n")
    case("no rule evaluable", 2, _copy(run1, tmp_path / "i"), "--thresholds", str(path_only),
         expect="no rule could be evaluated")

    d = _copy(run1, tmp_path / "j")
    _set_cell(d, "phong", ref_trusted=False, ref_untrusted_reason="path noise 12 % above its role's limit")
    case("untrusted reference", 3, d, expect="cannot be trusted")

    d = _copy(run1, tmp_path / "k")
    _edit_frame(d, "spheres", gamma)
    _set_cell(d, "spheres", ref_abs_agreement=0.62)
    case("fails far from origin", 2, d, expect="float32 precision")

    ov = tmp_path / "ov.toml"
    ov.write_text("extends = 'rastray:default'\n[[overrides]]\nmatch = { impl = 'warp_raytracr' }\n"
                  "[overrides.rules.psnr]\nfail_below = 10.0\n")
    case("override matches nothing", 0, _copy(run1, tmp_path / "l"), "--thresholds", str(ov),
         expect="matched no cell")

    with capsys.disabled():
        print("\n\ninputs that must never pass, and the gate's exit status")
        print("\n".join(table) + "\n")
    for name, (code, want, out, expect) in seen.items():
        assert code == want, (name, out)
        assert expect in out, (name, expect, out)
    # with --allow-incomplete the 5 rows are judged (and pass): the incompleteness is a warning
    assert seen_allow[0] == 0 and "incomplete run judged" in seen_allow[1]


def test_thresholds_extend_a_packaged_file_from_another_project(runs, tmp_path, monkeypatch):
    """A project keeps its own thresholds beside its code and extends ours by name."""
    proj = tmp_path / "otherproject" / "ci"
    proj.mkdir(parents=True)
    (proj / "gate.toml").write_text("extends = 'rastray:default'\n[rules.psnr]\nfail_below = 30.0\n")
    monkeypatch.chdir(tmp_path)
    th = gates.load_thresholds(proj / "gate.toml")
    assert th.rules["psnr"] == {"metric": "psnr", "fail_below": 30.0, "warn_below": 34.0}
    assert "pixels" in th.rules and th.overrides  # inherited rules and overrides
    assert gates.load_thresholds("rastray:ci-example").rules["psnr"]["fail_below"] == 30.0
    with pytest.raises(gates.GateError, match="no packaged file nope.toml"):
        gates.load_thresholds("rastray:nope")
    (proj / "bad.toml").write_text("extends = 'rastray:nope'\n")
    with pytest.raises(gates.GateError, match="packaged: rastray:ci-example, rastray:default"):
        gates.load_thresholds(proj / "bad.toml")
    assert gates.exit_code(gates.evaluate(runs[0], th)) in (gates.EXIT_PASS, gates.EXIT_WARN)


def test_metric_names_are_checked_against_what_the_run_writes():
    for ok in ("psnr", "psnr@mirror", "prim_id_agreement@~boundary", "flip_hdr", "path_ztest_pass",
               "render_s", "stat_rays"):
        gates.check_metric_name(ok, "t")
    for bad, hint in (("psnrr", "did you mean psnr"), ("psnr@mirrors", "'mirrors' is not one of"),
                      ("ssmi", "did you mean ssim")):
        with pytest.raises(gates.GateError, match=None) as e:
            gates.check_metric_name(bad, "t")
        assert hint in str(e.value), (bad, str(e.value))
