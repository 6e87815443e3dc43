"""A third renderer, registered by a test plugin and named nowhere else, appears in run, gate,
report and stability (issue 11): the harness knows renderers only through the registry."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pandas as pd

PLUGIN = "rastray_stability_plugin"
NAME = "test_stability_numpy"


def _rastray(*args, cwd, env) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rastray.harness.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


def test_plugin_renderer_in_run_gate_report_and_stability(tmp_path):
    env = {**os.environ, "RASTRAY_PLUGINS": PLUGIN}
    (tmp_path / "suite.toml").write_text(textwrap.dedent("""
        name = "plugin"
        [timing]
        warmup = 0
        repeats = 1
        [[scene]]
        generator = "intersecting_triangles"
        params = { width = 32, height = 32 }
        """))
    run = tmp_path / "run"
    r = _rastray("run", "--suite", str(tmp_path / "suite.toml"), "--out", str(run), "--impl", NAME,
                 "--impl", "warp_raytracer", "--no-progress", cwd=tmp_path, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    df = pd.read_parquet(run / "results.parquet")
    mine = df[df["impl"] == NAME]
    assert len(mine) == 1 and mine["status"].iloc[0] == "ok", df[["impl", "status", "error"]]
    assert mine["prim_id_agreement"].iloc[0] > 0.99   # judged against the reference like ours
    g = _rastray("gate", str(run), cwd=tmp_path, env=env)
    assert g.returncode in (0, 1, 2), g.stdout + g.stderr
    gates = pd.read_parquet(run / "gates.parquet")
    assert (gates["impl"] == NAME).sum() >= 3          # its cell was checked, rule by rule
    rep = _rastray("report", str(run), "--no-preview", cwd=tmp_path, env=env)
    assert rep.returncode == 0, rep.stdout + rep.stderr
    page = (run / "report" / "index.html").read_text()
    assert NAME in page.split('id="overview"', 1)[1]
    st = _rastray("stability", "--out", str(run), "--size", "small", "--sweep", "leak_translate", "--impl", NAME,
                  cwd=tmp_path, env=env)
    assert st.returncode == 0, st.stdout + st.stderr
    sdf = pd.read_parquet(run / "stability.parquet")
    assert NAME in set(sdf["impl"]) and (sdf[sdf["impl"] == NAME]["status"] == "ok").all()
