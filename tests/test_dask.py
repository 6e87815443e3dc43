"""``rastray run --executor dask`` (issue 12), on a real Dask LocalCluster: the same rows and
images as the local executor, crash isolation, a Dask worker killed mid-cell, and resume across
executors. Tiny scenes (24 px): the cost is the cluster's start-up."""
from __future__ import annotations

import glob
import json
import os
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest


SUITE = textwrap.dedent("""
    name = "dask_tiny"
    [timing]
    warmup = 0
    repeats = 1
    [[scene]]
    generator = "box_room"
    params = { width = 24, height = 24 }
    [[scene]]
    generator = "intersecting_triangles"
    params = { width = 24, height = 24 }
    """)
DETERMINISTIC = ("warp_raytracer", "warp_rasterizer")


PLUGINS = {"RASTRAY_PLUGINS": "rastray_testplugins"}   # test_abort, test_slow (tests/plugins)


def _cmd(*args) -> list[str]:
    return [sys.executable, "-m", "rastray.harness.cli", *args]


def _run(*args, env=None, timeout=600) -> subprocess.CompletedProcess:
    return subprocess.run(_cmd(*args), capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, **PLUGINS, **(env or {})})


def _rows(run: Path) -> pd.DataFrame:
    return pd.read_parquet(run / "results.parquet").set_index("cell_id").sort_index()


def _cells_started(run: Path) -> list[str]:
    """Cell ids in the order worker logs say they started (the local executor's worker.log)."""
    log = run / "worker.log"
    return [ln.split()[-1] for ln in log.read_text().splitlines() if " cell " in ln] if log.exists() else []


@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    p = tmp_path_factory.mktemp("dask") / "suite.toml"
    p.write_text(SUITE)
    return p


def test_dask_run_equals_local_run_and_resumes_locally(suite, tmp_path):
    impls = [a for n in (*DETERMINISTIC, "test_abort") for a in ("--impl", n)]
    local, dask = tmp_path / "local", tmp_path / "dask"
    r1 = _run("run", "--suite", str(suite), "--out", str(local), "--no-progress", *impls)
    r2 = _run("run", "--suite", str(suite), "--out", str(dask), "--no-progress", "--executor", "dask",
              "--workers", "2", *impls)
    assert r1.returncode == 0, r1.stderr
    assert r2.returncode == 0, r2.stderr
    a, b = _rows(local), _rows(dask)
    assert list(a.index) == list(b.index) and len(a) == 6
    assert (a["status"] == b["status"]).all()
    # an abort in a renderer under Dask is one error row; the Dask workers and the run live on
    ab = b[b["impl"] == "test_abort"]
    assert (ab["status"] == "error").all() and ab["error"].str.contains("SIGABRT").all(), ab["error"]
    ok = a[a["status"] == "ok"].index
    for col in ("psnr", "prim_id_agreement", "depth_rel_err", "flip", "ssim"):
        np.testing.assert_allclose(a.loc[ok, col].astype(float), b.loc[ok, col].astype(float), equal_nan=True)
    for cid in ok:  # deterministic renderers: bit for bit
        with np.load(local / a.loc[cid, "frame_path"]) as fa, np.load(dask / b.loc[cid, "frame_path"]) as fb:
            assert fa.files == fb.files
            for k in fa.files:
                np.testing.assert_array_equal(fa[k], fb[k], err_msg=f"{cid} {k}")
    # every row says which host and worker timed it
    assert b.loc[ok, "host"].notna().all() and b.loc[ok, "worker"].str.contains("pid").all()
    assert (b.loc[ok, "host_cores"] > 0).all() and b.loc[ok, "calib_s"].notna().all()
    m = json.loads((dask / "manifest.json").read_text())
    assert m["executor"] == "dask" and m["executor_address"].startswith(("tcp://", "inproc://"))
    # a dask run resumed locally: nothing to redo, nothing duplicated
    r3 = _run("run", "--suite", str(suite), "--out", str(dask), "--no-progress", "--resume", *impls)
    assert r3.returncode == 0, r3.stderr
    assert "cells run 0" in r3.stdout, r3.stdout
    assert list(_rows(dask).index) == list(b.index)


def test_killed_dask_worker_loses_no_row(suite, tmp_path):
    """A Dask worker killed by its pid while it renders a cell: the scheduler retries the cell
    on another worker, and every planned row is there at the end."""
    run = tmp_path / "run"
    tmp = Path(tempfile.gettempdir())
    before = set(glob.glob(str(tmp / "rastray-dask-worker-*.log")))
    p = subprocess.Popen(_cmd("run", "--suite", str(suite), "--out", str(run), "--no-progress",
                              "--executor", "dask", "--workers", "2", "--impl", "test_slow",
                              "--impl", "warp_raytracer"),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env={**os.environ, **PLUGINS, "RASTRAY_TEST_SLOW_S": "6"})
    killed = None
    deadline = time.monotonic() + 240
    while killed is None and time.monotonic() < deadline and p.poll() is None:
        for log in set(glob.glob(str(tmp / "rastray-dask-worker-*.log"))) - before:
            text = Path(log).read_text(errors="replace")
            if "test_slow" in text.splitlines()[-1:][0] if text.strip() else False:
                killed = int(Path(log).stem.rsplit("-", 1)[1])
                os.kill(killed, signal.SIGKILL)
                break
        time.sleep(0.2)
    out, err = p.communicate(timeout=400)
    assert killed is not None, "no Dask worker was seen rendering the slow cell\n" + err
    assert p.returncode in (0, 3, 4), err
    rows = _rows(run)
    assert len(rows) == 4 and rows.index.is_unique, rows[["status", "error"]]
    assert set(rows["status"]) <= {"ok", "error"}
    slow = rows[rows["impl"] == "test_slow"]
    # retried on another worker (ok), or recorded with the reason: never lost
    assert all(s == "ok" or "died" in str(e) or "Killed" in str(e) for s, e in zip(slow["status"], slow["error"]))
    assert (rows[rows["impl"] == "warp_raytracer"]["status"] == "ok").all()


def test_killed_local_run_resumes_under_dask(suite, tmp_path):
    """kill -9 of a local run after its first cell, then --resume with Dask: no duplicate, no
    loss, and the cells the local run finished are not rerun."""
    run = tmp_path / "run"
    p = subprocess.Popen(_cmd("run", "--suite", str(suite), "--out", str(run), "--no-progress",
                              "--impl", "test_slow", "--impl", "warp_raytracer"),
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
                         env={**os.environ, **PLUGINS, "RASTRAY_TEST_SLOW_S": "3"})
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline:
        done = [json.loads(f.read_text()) for f in (run / "cells").glob("*.json")] if (run / "cells").exists() else []
        if any(r.get("status") == "ok" for r in done):
            break
        time.sleep(0.2)
    os.killpg(p.pid, signal.SIGKILL)
    p.wait()
    finished = {r["cell_id"] for r in (json.loads(f.read_text()) for f in (run / "cells").glob("*.json"))
                if r.get("status") == "ok"}
    assert finished, "the local run finished no cell before it was killed"
    r = _run("run", "--suite", str(suite), "--out", str(run), "--no-progress", "--resume",
             "--executor", "dask", "--workers", "2", "--impl", "test_slow", "--impl", "warp_raytracer",
             env={"RASTRAY_TEST_SLOW_S": "0"})
    assert r.returncode == 0, r.stderr
    rows = _rows(run)
    assert len(rows) == 4 and rows.index.is_unique and set(rows["status"]) == {"ok"}
    assert f"cells run {4 - len(finished)}" in r.stdout, r.stdout


def test_doctor_lists_the_workers_of_a_scheduler():
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=50) as cluster:
        r = _run("doctor", "--scheduler", cluster.scheduler_address, timeout=120)
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stdout.splitlines() if ln.strip().startswith("worker")]
    assert len(lines) == 1 and "1 thread" in lines[0], r.stdout
    assert any(ln.startswith("dask ") and ln.split()[1][0].isdigit() for ln in r.stdout.splitlines())
    bad = _run("doctor", "--scheduler", "tcp://127.0.0.1:9", timeout=120)
    assert bad.returncode == 3 and len(bad.stderr.strip().splitlines()) == 1, bad.stderr
