"""The run end to end: plan, references, worker processes, failures, resume, the reference cache.

These tests run the real CLI (`python -m rastray.harness.cli`) in subprocesses on tiny suites, with the
real Mitsuba reference and, for the failure paths, test-only renderers that abort, raise or hang.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parent.parent


def rastray(*args, env=None, timeout=600, check=True):
    e = dict(os.environ, RASTRAY_PLUGINS="rastray_testplugins", **(env or {}))
    r = subprocess.run([sys.executable, "-m", "rastray.harness.cli", *args], cwd=ROOT, env=e,
                       capture_output=True, text=True, timeout=timeout)
    if check and r.returncode != 0:
        raise AssertionError(f"rastray {' '.join(args)} -> {r.returncode}\n{r.stdout}\n{r.stderr}")
    return r


def write_suite(tmp_path, body: str, name="t") -> Path:
    p = tmp_path / f"{name}.toml"
    p.write_text(textwrap.dedent(body))
    return p


TINY = """
name = "{name}"
description = "harness test suite"
[timing]
warmup = 1
repeats = 2
timeout_s = 60
[reference]
max_depth = 4
[[scene]]
generator = "vertex_color_triangle"
params = {{ width = 16, height = 16 }}
[[scene]]
generator = "spheres_checker"
params = {{ width = 16, height = 16, n_spheres = 2 }}
[renderers.test_constant]
sweep = [ {{}}, {{ value = 0.5 }} ]
"""


def test_plan_rows_unsupported_and_bad_settings(tmp_path):
    from rastray.harness.plan import build_plan
    from rastray.scenes.suite import load_suite

    import rastray_testplugins  # noqa: F401  (registers the test renderers in this process)

    suite = load_suite(write_suite(tmp_path, TINY.format(name="plan")))
    plan = build_plan(suite, ["test_constant", "test_nomirror"])
    by = {(c.scene_name, c.impl, c.settings_label): c for c in plan.cells}
    assert len(plan.cells) == 2 * (2 + 1)
    mirror_scene = [s.scene.name for s in suite.scenes if "mirror" in s.scene.requires][0]
    c = by[(mirror_scene, "test_nomirror", "default")]
    assert c.planned_status == "unsupported" and "mirror" in c.reason
    # references: visibility + whitted@1 per scene
    assert {(r.mode, r.spp) for r in plan.refs} == {("visibility", 1), ("whitted", 1)}
    # a scene marked sweep = false runs each renderer at its defaults only
    nosweep = write_suite(tmp_path, TINY.format(name="nosweep").replace(
        'generator = "vertex_color_triangle"', 'generator = "vertex_color_triangle"\nsweep = false'), "nosweep")
    p2 = build_plan(load_suite(nosweep), ["test_constant"])
    labels = sorted((c.scene_name, c.settings_label) for c in p2.cells)
    tri = [sc.scene.name for sc in load_suite(nosweep).scenes if sc.generator == "vertex_color_triangle"][0]
    assert [lab for n, lab in labels if n == tri] == ["default"]
    assert len(p2.cells) == 3
    bad = write_suite(tmp_path, TINY.format(name="bad").replace("value = 0.5", "valu = 0.5"), "bad")
    with pytest.raises(ValueError, match="valu"):
        build_plan(load_suite(bad), ["test_constant"])


def test_run_failures_become_rows_and_the_run_goes_on(tmp_path):
    suite = write_suite(tmp_path, TINY.format(name="fail") + """
[renderers.test_abort]
sweep = [ {} ]
[renderers.test_raise]
sweep = [ {} ]
[renderers.test_hang]
sweep = [ {} ]
""")
    out = tmp_path / "run"
    r = rastray("run", "--suite", str(suite), "--out", str(out), "--no-progress", "--timeout", "8",
                "--impl", "test_constant", "--impl", "test_abort", "--impl", "test_raise",
                "--impl", "test_hang", "--impl", "test_nomirror")
    df = pd.read_parquet(out / "results.parquet")
    assert len(df) == 2 * 6, r.stdout
    assert df.cell_id.is_unique
    st = df.set_index(["scene", "impl", "settings_label"]).status
    for scene in df.scene.unique():
        assert st[(scene, "test_constant", "default")] == "ok"
        assert st[(scene, "test_constant", "value=0.5")] == "ok"
        assert st[(scene, "test_abort", "default")] == "error"
        assert st[(scene, "test_raise", "default")] == "error"
        assert st[(scene, "test_hang", "default")] == "timeout"
    err = df.set_index("impl").error
    assert "SIGABRT" in err["test_abort"].iloc[0]
    assert "deliberate failure" in err["test_raise"].iloc[0]
    assert "timed out" in err["test_hang"].iloc[0]
    assert set(df[df.impl == "test_nomirror"].status) == {"ok", "unsupported"}
    assert df[df.status == "unsupported"].error.str.contains("mirror").all()
    ok = df[df.status == "ok"]
    # the constant renderer's psnr against the real Mitsuba reference is finite and frames exist
    assert ok.render_s.gt(0).all() and ok.setup_s.notna().all() and ok.calib_s.gt(0).all()
    assert ok.psnr.notna().all() and (ok.ref_mode == "whitted@1spp").all()
    for p in ok.frame_path:
        assert (out / p).exists()
    for p in ok.png_path:
        assert (out / p).exists()
    m = json.loads((out / "manifest.json").read_text())
    assert m["suite"] == "fail" and m["cells_planned"] == 12 and m["host"]["cores"] >= 1
    assert m["env"]["variant"] in ("llvm_ad_rgb", "scalar_rgb") and "finished" in m
    assert (out / "results.csv").exists()
    # the refs are in the run
    assert len(list((out / "refs").glob("*.npz"))) == 4
    # a run directory is never overwritten
    r2 = rastray("run", "--suite", str(suite), "--out", str(out), "--impl", "test_constant", check=False)
    assert r2.returncode == 2 and "--resume" in r2.stderr


def test_resume_after_kill_loses_and_duplicates_nothing(tmp_path):
    body = TINY.format(name="resume").replace("sweep = [ {}, { value = 0.5 } ]",
                                               "grid = { value = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6] }")
    body = body.replace("repeats = 2", "repeats = 40")
    suite = write_suite(tmp_path, body)
    out = tmp_path / "run"
    e = dict(os.environ, RASTRAY_PLUGINS="rastray_testplugins")
    p = subprocess.Popen([sys.executable, "-m", "rastray.harness.cli", "run", "--suite", str(suite), "--out",
                          str(out), "--impl", "test_constant", "--no-progress"], cwd=ROOT, env=e,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 300
    while time.time() < deadline:
        done = [json.loads(f.read_text()) for f in (out / "cells").glob("*.json")] if (out / "cells").exists() else []
        if sum(d["status"] == "ok" for d in done) >= 3:
            break
        time.sleep(0.2)
    os.killpg(p.pid, signal.SIGKILL)  # the whole process group: parent and worker
    p.wait()
    before = {json.loads(f.read_text())["cell_id"]: json.loads(f.read_text())["status"]
              for f in (out / "cells").glob("*.json")}
    assert 3 <= sum(s == "ok" for s in before.values()) < 12, before
    rastray("run", "--suite", str(suite), "--out", str(out), "--impl", "test_constant", "--resume",
            "--no-progress")
    df = pd.read_parquet(out / "results.parquet")
    assert len(df) == 12 and df.cell_id.is_unique and (df.status == "ok").all()
    # cells finished before the kill were not rerun
    for cid, s in before.items():
        if s == "ok":
            row = df[df.cell_id == cid].iloc[0]
            rec = json.loads((out / "cells" / f"{cid}.json").read_text())
            assert rec["finished"] == row.finished
    m = json.loads((out / "manifest.json").read_text())
    assert len(m["resumed"]) == 1


def test_reference_cache_is_used_on_a_second_run(tmp_path):
    suite = write_suite(tmp_path, TINY.format(name="cache"))
    env = {"RASTRAY_CACHE": str(tmp_path / "cache")}
    r1 = rastray("run", "--suite", str(suite), "--out", str(tmp_path / "a"), "--impl", "test_constant",
                 "--no-progress", env=env)
    r2 = rastray("run", "--suite", str(suite), "--out", str(tmp_path / "b"), "--impl", "test_constant",
                 "--no-progress", env=env)
    m1 = json.loads((tmp_path / "a" / "manifest.json").read_text())
    m2 = json.loads((tmp_path / "b" / "manifest.json").read_text())
    assert m1["refs_rendered"] == 4 and m1["refs_cached"] == 0, r1.stderr
    assert m2["refs_rendered"] == 0 and m2["refs_cached"] == 4, r2.stderr
    a = pd.read_parquet(tmp_path / "a" / "results.parquet").set_index("cell_id")
    b = pd.read_parquet(tmp_path / "b" / "results.parquet").set_index("cell_id")
    assert (a.psnr == b.psnr.loc[a.index]).all()


def test_timing_statistics():
    from rastray.harness.timing import iqr, measure

    calls = []
    t = measure(lambda: calls.append(1), warmup=2, repeats=5)
    assert t.repeats == 5 and t.loops >= 1 and len(calls) == 2 + 5 * t.loops
    assert t.min_s <= t.median_s <= t.max_s
    assert iqr([1, 2, 3, 4, 5]) == 2.0
    with pytest.raises(ValueError):
        measure(lambda: None, repeats=0)
