"""The run end to end: plan, references, worker processes, failures, resume, locks, timeouts, the
verified reference cache, exit statuses, and the run directory read back through its one owner.

These tests run the real CLI (`python -m rastray.harness.cli`) in subprocesses on tiny suites, with the
real Mitsuba reference and, for the failure paths, test-only renderers that abort, raise, hang or
cannot run. What ran is read from the worker log (one ``--- TIME pid=N KIND ID`` line per job),
never from the records a rerun would rewrite.
"""
from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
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


def popen_rastray(*args, env=None):
    e = dict(os.environ, RASTRAY_PLUGINS="rastray_testplugins", **(env or {}))
    return subprocess.Popen([sys.executable, "-m", "rastray.harness.cli", *args], cwd=ROOT, env=e,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def write_suite(tmp_path, body: str, name="t") -> Path:
    p = tmp_path / f"{name}.toml"
    p.write_text(textwrap.dedent(body))
    return p


def jobs_run(run_dir: Path, kind: str = "cell") -> list[str]:
    """Ids of the jobs of ``kind`` the workers started, in order, from worker.log."""
    log = run_dir / "worker.log"
    text = log.read_text() if log.exists() else ""
    return re.findall(rf"^--- \S+ pid=\d+ {kind} (\S+)$", text, flags=re.M)


def strays(run_dir: Path) -> list[Path]:
    return [p for p in run_dir.rglob(".*") if ".tmp" in p.name]


def wait_for(cond, timeout=300, what=""):
    deadline = time.time() + timeout
    while time.time() < deadline:
        v = cond()
        if v:
            return v
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


def records(run_dir: Path) -> dict:
    out = {}
    for f in (run_dir / "cells").glob("*.json"):
        try:
            r = json.loads(f.read_text())
        except ValueError:
            continue
        out[r["cell_id"]] = r
    return out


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
#: TINY with its first scene only (the failure paths need no second one)
TINY1 = TINY.replace("""[[scene]]
generator = "spheres_checker"
params = {{ width = 16, height = 16, n_spheres = 2 }}
""", "")


# ------------------------------------------------------------------------------ plan
def test_plan_rows_unsupported_unavailable_and_bad_settings(tmp_path):
    from rastray.harness.plan import build_plan
    from rastray.scenes.suite import load_suite

    import rastray_testplugins  # noqa: F401  (registers the test renderers in this process)

    suite = load_suite(write_suite(tmp_path, TINY.format(name="plan")))
    plan = build_plan(suite, ["test_constant", "test_nomirror", "test_unavailable"])
    by = {(c.scene_name, c.impl, c.settings_label): c for c in plan.cells}
    assert len(plan.cells) == 2 * (2 + 1 + 1)
    mirror_scene = [s.scene.name for s in suite.scenes if "mirror" in s.scene.requires][0]
    c = by[(mirror_scene, "test_nomirror", "default")]
    assert c.planned_status == "unsupported" and "mirror" in c.reason
    u = [c for c in plan.cells if c.impl == "test_unavailable"]
    assert len(u) == 2 and all(c.planned_status == "unavailable" and "deliberately" in c.reason for c in u)
    # references: visibility + whitted@1 per scene; the max depth is the suite's
    assert {(r.mode, r.spp) for r in plan.refs} == {("visibility", 1), ("whitted", 1)}
    assert plan.reference["max_depth"] == 4 and plan.timing["repeats"] == 2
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


def test_timing_settings_are_the_one_place_of_the_defaults():
    from rastray.harness.timing import DEFAULTS, TimingSettings, measure

    assert (DEFAULTS.warmup, DEFAULTS.repeats, DEFAULTS.timeout_s) == (1, 5, 300.0)
    assert measure.__kwdefaults__["repeats"] == DEFAULTS.repeats
    assert measure.__kwdefaults__["min_round_s"] == DEFAULTS.min_round_s
    assert TimingSettings(timeout_s=2).reference_timeout_s == 8.0
    for bad in (0, -1, math.nan, math.inf):
        with pytest.raises(ValueError, match="timeout_s"):
            TimingSettings(timeout_s=bad)
    with pytest.raises(ValueError, match="repeats"):
        TimingSettings(repeats=0)
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['repeat'\]"):
        TimingSettings.from_dict({"repeat": 3}, source="s.toml [timing]")


def test_timing_statistics():
    from rastray.harness.timing import iqr, measure

    calls = []
    t = measure(lambda: calls.append(1), warmup=2, repeats=5)
    assert t.repeats == 5 and t.loops >= 1 and len(calls) == 2 + 5 * t.loops
    assert t.min_s <= t.median_s <= t.max_s
    assert iqr([1, 2, 3, 4, 5]) == 2.0
    with pytest.raises(ValueError):
        measure(lambda: None, repeats=0)


# ------------------------------------------------------------------------------ failures, retry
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
    impls = ["--impl", "test_constant", "--impl", "test_abort", "--impl", "test_raise",
             "--impl", "test_hang", "--impl", "test_nomirror", "--impl", "test_unavailable"]
    r = rastray("run", "--suite", str(suite), "--out", str(out), "--no-progress", "--timeout", "3", *impls)
    df = pd.read_parquet(out / "results.parquet")
    assert len(df) == 2 * 7, r.stdout
    assert df.cell_id.is_unique
    st = df.set_index(["scene", "impl", "settings_label"]).status
    for scene in df.scene.unique():
        assert st[(scene, "test_constant", "default")] == "ok"
        assert st[(scene, "test_constant", "value=0.5")] == "ok"
        assert st[(scene, "test_abort", "default")] == "error"
        assert st[(scene, "test_raise", "default")] == "error"
        assert st[(scene, "test_hang", "default")] == "timeout"
        assert st[(scene, "test_unavailable", "default")] == "unavailable"
    err = df.set_index("impl").error
    assert "SIGABRT" in err["test_abort"].iloc[0]
    assert "deliberate failure" in err["test_raise"].iloc[0]
    assert "timed out after 3 s" in err["test_hang"].iloc[0]
    assert (df[df.impl == "test_unavailable"].error == "deliberately unavailable (test plugin)").all()
    assert set(df[df.impl == "test_nomirror"].status) == {"ok", "unsupported"}
    assert df[df.status == "unsupported"].error.str.contains("mirror").all()
    ok = df[df.status == "ok"]
    # the constant renderer's psnr against the real Mitsuba reference is finite and frames exist
    assert ok.render_s.gt(0).all() and ok.setup_s.notna().all() and ok.calib_s.gt(0).all()
    assert ok.psnr.notna().all() and (ok.ref_mode == "whitted@1spp").all()
    assert (ok.ref_missing == "").all() and ok.ref_trusted.astype(bool).all()
    assert "ref_abs_agreement" in df.columns and "ref_untrusted_reason" in df.columns
    for p in ok.frame_path:
        assert (out / p).exists()
    for p in ok.png_path:
        assert (out / p).exists()
    m = json.loads((out / "manifest.json").read_text())
    assert m["suite"] == "fail" and m["cells_planned"] == 14 and m["host"]["cores"] >= 1
    assert m["env"]["variant"] in ("llvm_ad_rgb", "scalar_rgb") and "finished" in m
    assert m["timing"]["timeout_s"] == 3 and m["reference"]["max_depth"] == 4
    assert len(m["reference"]["provider"]["source_sha256"]) == 64
    assert (out / "results.csv").exists()
    # the refs are in the run, and so are the region masks, once per scene
    assert len(list((out / "refs").glob("*-*spp.npz"))) == 4
    assert len(list((out / "refs").glob("*.regions.npz"))) == 2
    assert sorted(jobs_run(out, "regions")) == sorted(df.scene_key.unique())
    assert strays(out) == []
    # a run directory is never overwritten
    r2 = rastray("run", "--suite", str(suite), "--out", str(out), "--impl", "test_constant", check=False)
    assert r2.returncode == 2 and "--resume" in r2.stderr

    # --resume reruns nothing; --retry-failed reruns exactly the failed cells it plans
    n = len(jobs_run(out))
    rastray("run", "--suite", str(suite), "--out", str(out), "--no-progress", "--resume", *impls)
    assert len(jobs_run(out)) == n
    rastray("run", "--suite", str(suite), "--out", str(out), "--no-progress", "--resume", "--retry-failed",
            "--impl", "test_constant", "--impl", "test_raise")
    again = jobs_run(out)[n:]
    assert sorted(again) == sorted(df[df.impl == "test_raise"].cell_id)
    df2 = pd.read_parquet(out / "results.parquet")
    assert len(df2) == len(df) and (df2[df2.impl == "test_raise"].status == "error").all()


def test_exit_status_when_every_cell_fails(tmp_path):
    suite = write_suite(tmp_path, TINY1.format(name="allfail").replace(
        "[renderers.test_constant]\nsweep = [ {}, { value = 0.5 } ]", "[renderers.test_raise]\nsweep = [ {} ]"))
    r = rastray("run", "--suite", str(suite), "--out", str(tmp_path / "run"), "--no-progress",
                "--impl", "test_raise", check=False)
    assert r.returncode == 4, r.stderr
    assert "no cell was measured" in r.stderr
    r = rastray("run", "--help")
    assert "exit status" in r.stdout and "4 no cell was measured" in " ".join(r.stdout.split())


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf", "abc"])
def test_invalid_timeout_is_refused_with_one_line(tmp_path, value):
    suite = write_suite(tmp_path, TINY.format(name="to"))
    r = rastray("run", "--suite", str(suite), "--out", str(tmp_path / "run"), "--no-progress",
                "--impl", "test_constant", f"--timeout={value}", check=False)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--timeout" in lines[0] and value in lines[0], r.stderr
    assert not (tmp_path / "run").exists()


def test_timeout_counts_the_cells_work_not_the_worker_start_up(tmp_path):
    """--timeout 1: a hanging cell times out after 1 s, and the cells after it (each on a freshly
    started worker, whose start-up takes longer than 1 s here) are measured."""
    suite = write_suite(tmp_path, TINY1.format(name="t1") + "[renderers.test_hang]\nsweep = [ {} ]\n")
    out = tmp_path / "run"
    t0 = time.monotonic()
    rastray("run", "--suite", str(suite), "--out", str(out), "--no-progress", "--timeout", "1",
            "--impl", "test_hang", "--impl", "test_constant")
    df = pd.read_parquet(out / "results.parquet").set_index("cell_id")
    hang, const = df[df.impl == "test_hang"], df[df.impl == "test_constant"]
    assert (hang.status == "timeout").all() and hang.error.str.contains("timed out after 1 s").all()
    assert (const.status == "ok").all(), const.error.tolist()
    assert const.psnr.notna().all()
    # every constant cell after a hang ran in a new worker process
    pids = dict(re.findall(r"^--- \S+ pid=(\d+) cell (\S+)$", (out / "worker.log").read_text(), re.M))
    assert len(set(pids)) >= 2 and len(hang) == 1 and len(const) == 2
    assert time.monotonic() - t0 < 120


# ------------------------------------------------------------------------------ resume, locks
def test_resume_after_kill_loses_duplicates_and_reruns_nothing(tmp_path):
    body = TINY.format(name="resume").replace("sweep = [ {}, { value = 0.5 } ]",
                                               "grid = { value = [0.1, 0.2, 0.3, 0.4] }")
    # test_slow cells (the constant renderer, 1.5 s in setup()): 12 s for the run, so it is still
    # running when the second process below has started up and been refused, however long that
    # takes (in a cold fresh clone it once outlasted a whole run of fast cells); the kill then
    # follows the second finished cell at once
    body = body.replace("[renderers.test_constant]", "[renderers.test_slow]")
    suite = write_suite(tmp_path, body)
    out = tmp_path / "run"
    slow = {"RASTRAY_TEST_SLOW_S": "1.5"}
    args = ["run", "--suite", str(suite), "--out", str(out), "--impl", "test_slow", "--no-progress"]
    p = popen_rastray(*args, env=slow)
    wait_for(lambda: records(out) if out.exists() else None, timeout=120, what="a cell record")
    # while it runs, a second process on the same run directory is refused with one line
    r = rastray(*args, "--resume", check=False)
    assert r.returncode == 2 and f"in use by pid {p.pid}" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 2  # the plan line, then the refusal
    wait_for(lambda: sum(r["status"] == "ok" for r in records(out).values()) >= 2, what="2 finished cells")
    os.killpg(p.pid, signal.SIGKILL)  # the whole process group: parent and worker
    p.wait()
    before = {cid: r["status"] for cid, r in records(out).items()}
    ran_before = jobs_run(out)
    assert 2 <= sum(s == "ok" for s in before.values()) < 8, before
    # what a kill leaves: a lock file (not held), temp files of interrupted writes
    assert (out / ".lock").exists()
    for stray in (out / ".results.999999.tmp.parquet", out / "refs" / ".x-whitted-1spp.npz.999999.tmp",
                  out / "cells" / ".c.json.999999.tmp"):
        stray.write_bytes(b"partial")
    rastray(*args, "--resume", env=slow)
    df = pd.read_parquet(out / "results.parquet")
    assert len(df) == 8 and df.cell_id.is_unique and (df.status == "ok").all()
    ran_after = jobs_run(out)[len(ran_before):]
    finished_before = {cid for cid, s in before.items() if s == "ok"}
    assert not finished_before & set(ran_after), "resume reran finished cells"
    assert sorted(ran_after) == sorted(set(df.cell_id) - finished_before), "each unfinished cell once"
    assert strays(out) == []
    m = json.loads((out / "manifest.json").read_text())
    assert len(m["resumed"]) == 1 and m["cells_run"] == len(ran_after)


def test_killed_reference_render_leaves_cells_that_resume_measures(tmp_path):
    """A worker killed during a reference render: that reference failed (exit 3), its cells are
    rows without the metrics it gives and say which reference they miss; --resume renders it and
    reruns exactly those cells (exit 0)."""
    suite = write_suite(tmp_path, TINY.format(name="refkill").replace(
        "sweep = [ {}, { value = 0.5 } ]", "sweep = [ {} ]"))
    out = tmp_path / "run"
    env = {"RASTRAY_CACHE": str(tmp_path / "cache")}
    args = ["run", "--suite", str(suite), "--out", str(out), "--impl", "test_constant", "--no-progress"]
    p = popen_rastray(*args, env=env)
    log = out / "worker.log"
    pid = wait_for(lambda: re.search(r"pid=(\d+) ref ", log.read_text()) if log.exists() else None,
                   what="a reference job")
    os.kill(int(pid.group(1)), signal.SIGKILL)
    _, err = p.communicate(timeout=600)
    assert p.returncode == 3, err
    m = json.loads((out / "manifest.json").read_text())
    assert m["reference_errors"] and "worker died" in m["reference_errors"][0]["message"]
    assert "reference failed" in err or "failed:" in err
    df = pd.read_parquet(out / "results.parquet")
    lacking = df[df.ref_missing.fillna("") != ""]
    assert len(lacking) >= 1 and (lacking.status == "ok").all()
    if "whitted" in ",".join(lacking.ref_missing):
        assert lacking[lacking.ref_missing.str.contains("whitted")].psnr.isna().all()
    n = len(jobs_run(out))
    r = rastray(*args, "--resume", env=env)
    assert r.returncode == 0
    assert sorted(jobs_run(out)[n:]) == sorted(lacking.cell_id)
    df2 = pd.read_parquet(out / "results.parquet")
    assert (df2.ref_missing.fillna("") == "").all() and df2.psnr.notna().all()
    assert json.loads((out / "manifest.json").read_text())["reference_errors"] == []


# ------------------------------------------------------------------------------ the reference cache
def _corrupt_checksum(path: Path) -> None:
    """Rewrite an entry with one pixel changed and the old header: a valid npz whose arrays no
    longer match its checksum."""
    with np.load(path) as z:
        arr = {k: z[k].copy() for k in z.files}
    name = next(k for k in arr if k.startswith("frame_") and arr[k].dtype.kind == "f")
    a = arr[name]
    a.flat[int(np.flatnonzero(np.isfinite(a))[0])] += 1.0  # depth is inf on a miss: change a hit
    with open(path, "wb") as fh:
        np.savez_compressed(fh, **arr)


def test_reference_cache_is_verified_copied_and_never_trusted(tmp_path):
    suite = write_suite(tmp_path, TINY.format(name="cache").replace(
        "sweep = [ {}, { value = 0.5 } ]", "sweep = [ {} ]"))
    cache = tmp_path / "cache"
    env = {"RASTRAY_CACHE": str(cache)}

    def run(name):
        r = rastray("run", "--suite", str(suite), "--out", str(tmp_path / name), "--impl", "test_constant",
                    "--no-progress", env=env)
        return r, json.loads((tmp_path / name / "manifest.json").read_text()), \
            pd.read_parquet(tmp_path / name / "results.parquet").set_index("cell_id")

    r1, m1, a = run("a")
    r2, m2, b = run("b")
    assert m1["refs_rendered"] == 4 and m1["refs_cached"] == 0, r1.stderr
    assert m2["refs_rendered"] == 0 and m2["refs_cached"] == 4, r2.stderr
    assert (a.psnr == b.psnr.loc[a.index]).all() and a.psnr.notna().all()
    entries = sorted((cache / "refs").glob("*.npz"))
    assert len(entries) == 4
    # the run holds copies: truncating a cache entry cannot reach into a run directory
    for ref in (tmp_path / "b" / "refs").glob("*spp.npz"):
        assert ref.stat().st_nlink == 1
    before = {p.name: p.read_bytes() for p in (tmp_path / "b" / "refs").glob("*.npz")}
    victim = entries[0]
    keep = victim.read_bytes()
    with open(victim, "r+b") as fh:
        fh.truncate(100)
    assert {p.name: p.read_bytes() for p in (tmp_path / "b" / "refs").glob("*.npz")} == before
    victim.write_bytes(keep)

    # four bad entries, four ways: truncated, garbage, empty, another scene's valid entry
    by_scene: dict = {}
    for e in entries:
        by_scene.setdefault(e.name.split("-")[0], []).append(e)
    (s1a, s1b), (s2a, s2b) = by_scene.values()  # per scene: visibility, whitted
    s1a.write_bytes(s1a.read_bytes()[: s1a.stat().st_size // 2])
    s1b.write_bytes(b"this is not a reference" * 40)
    s2b.write_bytes(b"")
    # the visibility entry of the other scene (same 16x16 size, valid) in place of this one's
    s2a.write_bytes((tmp_path / "a" / "refs" / f"{s1a.name.rsplit('-', 1)[0]}.npz").read_bytes())
    r3, m3, c = run("c")
    assert m3["refs_rendered"] == 4 and m3["refs_cached"] == 0
    warn = [ln for ln in r3.stderr.splitlines() if "warning" in ln]
    assert len(warn) == 4, r3.stderr
    for e, why in ((s1a, "unreadable"), (s1b, "unreadable"), (s2b, "empty file"), (s2a, "stored under key")):
        line = next(ln for ln in warn if str(e) in ln)
        assert why in line and "moved aside" in line
        assert list(e.parent.glob(e.name + ".corrupt-*")), "moved aside, not deleted"
    assert (c.psnr == a.psnr.loc[c.index]).all()
    assert m3["cache_warnings"] and len(m3["cache_warnings"]) == 4

    # an entry whose arrays changed after writing: the checksum says so
    _corrupt_checksum(s1a)
    r4, m4, d = run("d")
    assert m4["refs_rendered"] == 1 and m4["refs_cached"] == 3
    assert "checksum mismatch" in r4.stderr and str(s1a) in r4.stderr
    assert (d.psnr == a.psnr.loc[d.index]).all()

    # and a run's own copy is verified on --resume too
    own = next((tmp_path / "d" / "refs").glob("*-whitted-1spp.npz"))
    own.write_bytes(b"")
    r5 = rastray("run", "--suite", str(suite), "--out", str(tmp_path / "d"), "--impl", "test_constant",
                 "--no-progress", "--resume", env=env)
    assert "empty file" in r5.stderr and str(own) in r5.stderr
    assert own.stat().st_size > 0


def test_cache_key_holds_the_reference_source_and_every_entry_its_key(tmp_path):
    from types import SimpleNamespace

    from rastray.harness.plan import RefJob
    from rastray.harness.refprovider import ReferenceCorrupt, reference_provider
    from rastray.harness.run import reference_key
    from rastray.impls.base import Frame

    p = reference_provider()
    ident = p.identity()
    assert "source_sha256" in ident and len(ident["source_sha256"]) == 64 and p.name
    job = RefJob("abc", "s", {}, "whitted", 1, "whitted")
    k = reference_key(ident, job, 4)
    assert k["provider"]["source_sha256"] == ident["source_sha256"] and k["max_depth"] == 4
    assert reference_key({**ident, "source_sha256": "0" * 64}, job, 4) != k
    rgb = np.random.default_rng(1).random((4, 5, 3)).astype(np.float32)
    ref = SimpleNamespace(mode="whitted", spp=1, frame=Frame(rgb=rgb, depth=np.ones((4, 5), np.float32)), uv=None, variance=None, meta={"x": 1})
    from rastray.harness.refprovider import key_json

    f = p.save(ref, tmp_path / "r.npz", key=key_json(k))   # the run stores canonical JSON keys
    back = p.load(f, key=key_json(k))
    assert np.array_equal(back.frame.rgb, rgb) and back.meta["x"] == 1
    with pytest.raises(ReferenceCorrupt, match=r"r\.npz: stored under key .*max_depth.: 4.*expected .*max_depth.: 5"):
        p.load(f, key=key_json({**k, "max_depth": 5}))
    with pytest.raises(FileNotFoundError):
        p.load(tmp_path / "absent.npz")


# ------------------------------------------------------------------------------ scene files, progress
SCENE_FILE = """
name = "file_quad"
[camera]
eye = [0, 0, 3]
target = [0, 0, 0]
up = [0, 1, 0]
fov_y = 40
width = 16
height = 12
[[materials]]
name = "grey"
type = "diffuse"
albedo = [0.6, 0.6, 0.6]
[[shapes]]
type = "mesh"
material = "grey"
positions = [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]]
indices = [[0, 1, 2], [0, 2, 3]]
[[lights]]
type = "point"
position = [0, 1, 3]
intensity = [5, 5, 5]
"""


def test_run_scene_file_with_progress_bar(tmp_path):
    from rastray.harness.store import RunDir

    scene = tmp_path / "quad.toml"
    scene.write_text(SCENE_FILE)
    out = tmp_path / "run"
    r = rastray("run", "--scene", str(scene), "--out", str(out), "--impl", "test_constant")
    # the progress bar (enabled by default) shows both stages with their counts
    assert re.search(r"references .*4/4|references .*2/2", r.stderr), r.stderr
    assert re.search(r"cells .*1/1", r.stderr), r.stderr
    rd = RunDir(out)
    (row,) = rd.rows()
    assert row["status"] == "ok" and row["generator"] == f"file:{scene}" and row["scene"] == "file_quad"
    assert json.loads(row["scene_spec"])["file"] == str(scene)
    assert rd.scene(row).key == row["scene_key"]
    assert row["psnr"] is not None and row["width"] == 16 and row["height"] == 12
    assert rd.read_manifest()["suite"] == "files"


# ------------------------------------------------------------------------------ the smoke run
def test_smoke_run_is_complete_and_reads_back_without_warp(smoke_run):
    """The session's smoke run: every renderer, exit 0, every cell measured against verified
    references; and a finished run is read back (rows, scenes, frames, references, region masks)
    in a process that never imports Warp or Mitsuba."""
    assert smoke_run.returncode == 0, smoke_run.stderr[-3000:]
    df = pd.read_parquet(smoke_run.path / "results.parquet")
    assert len(df) >= 12 and set(df.status) <= {"ok", "unsupported"}
    ok = df[df.status == "ok"]
    assert (ok.ref_missing == "").all() and ok.psnr.notna().all()
    assert ok.impl.nunique() >= 2
    probe = textwrap.dedent(f"""
        import json, sys
        import numpy as np
        from rastray.harness.store import RunDir
        rd = RunDir({str(smoke_run.path)!r})
        out = {{"rows": 0, "scenes": 0, "frames": 0, "refs": 0, "regions": 0}}
        for row in rd.rows():
            out["rows"] += 1
            if row["status"] != "ok":
                continue
            sc = rd.scene(row)
            assert sc is not None and sc.key == row["scene_key"], row["cell_id"]
            out["scenes"] += 1
            f = rd.frame(row)
            assert f.rgb.shape == (row["height"], row["width"], 3)
            out["frames"] += 1
            ref = rd.reference(row["ref_path"])
            assert ref.frame.rgb.shape == f.rgb.shape
            out["refs"] += 1
            masks, notes = rd.regions(row["scene_key"])
            assert masks["background"].shape == f.rgb.shape[:2]
            assert rd.visibility_ref(row) is not None
            out["regions"] += 1
        out["heavy"] = sorted(m for m in ("warp", "mitsuba", "drjit") if m in sys.modules)
        print(json.dumps(out))
    """)
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    seen = json.loads(r.stdout.strip().splitlines()[-1])
    assert seen["heavy"] == [], "reading a finished run imported " + ", ".join(seen["heavy"])
    assert seen["scenes"] == seen["frames"] == seen["refs"] == seen["regions"] == len(ok)


def test_smoke_regions_are_stored_once_and_equal_a_fresh_computation(smoke_run):
    from rastray.harness.regions import region_masks
    from rastray.harness.store import RunDir

    rd = RunDir(smoke_run.path)
    rows = [r for r in rd.rows() if r["status"] == "ok"]
    keys = sorted({r["scene_key"] for r in rows})
    assert sorted(p.name for p in rd.refs.glob("*.regions.npz")) == sorted(f"{k}.regions.npz" for k in keys)
    from collections import Counter

    assert set(Counter(re.findall(r" regions (\S+)$", (rd.path / "worker.log").read_text(), re.M)).values()) == {1}
    nontrivial = 0
    for k in keys:
        row = next(r for r in rows if r["scene_key"] == k)
        stored, _ = rd.regions(k)
        fresh, _ = region_masks(rd.visibility_ref(row).frame, rd.scene(row))
        assert stored.keys() == fresh.keys()
        for name in fresh:
            assert np.array_equal(stored[name], fresh[name]), (k, name)
        nontrivial += sum(0 < m.sum() < m.size for m in fresh.values())
    assert nontrivial >= len(keys)  # masks that select something, not everything


def test_smoke_exr_frames_open_in_openexr(smoke_run):
    import OpenEXR

    df = pd.read_parquet(smoke_run.path / "results.parquet")
    ok = df[(df.status == "ok")]
    exrs = [smoke_run.path / p.replace(".npz", ".exr") for p in ok.frame_path]
    assert exrs and all(p.is_file() for p in exrs)
    for p, (_, row) in zip(exrs, ok.iterrows()):
        with OpenEXR.File(str(p)) as f:
            ch = f.channels()
            rgb = np.asarray(ch["RGB"].pixels)
        assert rgb.shape == (row.height, row.width, 3) and rgb.dtype == np.float32
        frame = np.load(smoke_run.path / row.frame_path)["rgb"]
        assert np.array_equal(rgb, frame)
    assert max(float(np.asarray(OpenEXR.File(str(p)).channels()["RGB"].pixels).max()) for p in exrs) > 0.1


def test_smoke_frames_carry_their_metric_maps(smoke_run):
    """Metrics once per frame: the FLIP and SSIM maps the worker computed are stored with the
    frame and reproduce the row's per-region columns exactly and its whole-image FLIP (the
    library's own float32 mean) to float32 summation error."""
    from rastray.harness.store import RunDir

    rd = RunDir(smoke_run.path)
    rows = [r for r in rd.rows() if r["status"] == "ok" and r.get("flip") is not None]
    assert len(rows) >= 10
    regional = 0
    for row in rows:
        maps = rd.frame_maps(row)
        assert set(maps) == {"flip", "ssim"}, row["cell_id"]
        assert maps["flip"].shape == (row["height"], row["width"]) and maps["flip"].dtype == np.float32
        # the whole-image value is flip-evaluator's own mean, which it sums in float32: it agrees
        # with the map's float64 mean to float32 summation error (measured 1.2e-6 relative on a
        # smoke frame, 3.1e-6 at 512^2), so not to the bit
        assert float(maps["flip"].mean(dtype=np.float64)) == pytest.approx(row["flip"], rel=2e-5, abs=1e-9)
        # (the whole-image SSIM is scikit-image's mean without the border, so only regions here)
        masks = rd.masks(row, maps["flip"].shape)
        for name, m in masks.items():
            for metric in ("flip", "ssim"):
                if m.any() and row.get(f"{metric}@{name}") is not None:
                    assert float(maps[metric][m].mean()) == pytest.approx(row[f"{metric}@{name}"], rel=1e-6,
                                                                          abs=1e-9), (row["cell_id"], metric, name)
                    regional += 1
    assert regional >= 10
    assert any(float(rd.frame_maps(r)["flip"].max()) > 0 for r in rows)  # not all-zero maps


def test_results_table_is_rebuilt_from_newer_records(tmp_path):
    """results.parquet is written every RESULTS_EVERY_S during a run; a record written after it
    (a run killed in between) is still what readers see."""
    import os

    from rastray.harness.store import RunDir

    rd = RunDir(tmp_path / "r").create()
    rd.write_record({"cell_id": "a", "scene": "s", "impl": "i", "settings_label": "default", "status": "ok"})
    rd.write_results()
    assert not rd.results_stale()
    rd.write_record({"cell_id": "b", "scene": "s", "impl": "j", "settings_label": "default", "status": "error"})
    st = (rd.path / "results.parquet").stat()
    os.utime(rd.record_path("b"), ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))
    assert rd.results_stale()
    assert sorted(RunDir(rd.path).table()["cell_id"]) == ["a", "b"]
    rd.write_results()
    assert not rd.results_stale() and len(RunDir(rd.path).table()) == 2


# ------------------------------------------------------------------------------ the seams
def test_local_executor_times_the_job_not_the_start_up(tmp_path):
    """The executor interface the run is a client of: a fresh worker's start-up (seconds) is not
    the job's time; a raising job is an error result and the worker stays usable."""
    from rastray.harness.executors import Job, get_executor

    ex = get_executor("local", log_path=tmp_path / "worker.log", startup_s=120)
    spec = {"generator": "vertex_color_triangle", "params": {"width": 8, "height": 8}}
    from rastray.harness.store import build_scene

    key = build_scene(spec).key
    env_before = os.environ.get("RASTRAY_PLUGINS")
    os.environ["RASTRAY_PLUGINS"] = "rastray_testplugins"  # the spawned worker registers them
    try:
        timing = {"warmup": 0, "repeats": 1, "min_round_s": 0.0, "max_loops": 1}
        jobs = [Job("cell", f"c{i}", {"cell_id": f"c{i}", "scene_spec": spec, "scene_key": key, "impl": impl,
                                      "settings": {}, "refs": {}, "regions": False, "timing": timing,
                                      "run_dir": str(tmp_path)}, 0.5)
                for i, impl in enumerate(("test_constant", "test_raise", "test_constant"))]
        started = []
        t0 = time.monotonic()
        res = list(ex.run(jobs, on_start=lambda j: started.append(j.job_id)))
        total = time.monotonic() - t0
    finally:
        ex.close()
        if env_before is None:
            os.environ.pop("RASTRAY_PLUGINS", None)
        else:
            os.environ["RASTRAY_PLUGINS"] = env_before
    assert started == ["c0", "c1", "c2"]
    assert [r.status for r in res] == ["ok", "error", "ok"], [r.value for r in res]
    assert "deliberate failure" in res[1].value
    assert res[0].value["frame"].rgb.shape == (8, 8, 3) and res[0].wall_s < 0.5
    assert total > res[0].wall_s + res[1].wall_s + res[2].wall_s  # start-up took the rest
    assert len({r.worker for r in res}) == 1  # an exception does not cost the worker


def test_run_modules_name_no_renderer():
    """The run, its worker, store, plan, timing and executors ask for the reference by role and
    renderers by the plan's names: none is named in their code."""
    names = ("warp_raytracer", "warp_rasterizer", "mitsuba", "import warp")
    files = [ROOT / "harness" / f for f in ("run.py", "worker.py", "store.py", "plan.py", "timing.py")]
    files += sorted((ROOT / "harness" / "executors").glob("*.py"))
    for f in files:
        text = f.read_text().lower()
        for n in names:
            assert n not in text, f"{f.name} names {n}"
