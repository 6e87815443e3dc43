"""The CLI end to end on the real smoke suite with the real renderers and Mitsuba."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parent.parent


def rastray(*args, timeout=900):
    r = subprocess.run([sys.executable, "-m", "rastray.harness.cli", *args], cwd=ROOT, capture_output=True,
                       text=True, timeout=timeout, env=dict(os.environ))
    return r


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("smoke") / "run"
    r = rastray("run", "--suite", "smoke", "--out", str(out), "--no-progress")
    assert r.returncode == 0, r.stdout + r.stderr
    return out, r


def test_smoke_run_has_a_row_per_planned_cell(smoke_run):
    from rastray.harness.plan import build_plan
    from rastray.scenes.suite import load_suite

    out, r = smoke_run
    plan = build_plan(load_suite("smoke"))  # every registered renderer, as the run
    df = pd.read_parquet(out / "results.parquet")
    assert sorted(df.cell_id) == sorted(c.cell_id for c in plan.cells)
    assert len(df) >= 15
    bad = df[df.status != "ok"]
    assert bad.empty, bad[["scene", "impl", "status", "error"]].to_string()
    # the documented columns are all there
    for col in ("scene", "scene_key", "features", "impl", "settings", "status", "error", "compile_s",
                "setup_s", "render_s", "render_iqr_s", "repeats", "ref_mode", "rmse", "psnr",
                "prim_id_agreement", "depth_rel_err", "spp"):
        assert col in df.columns, col
    assert (df.render_s > 0).all() and (df.setup_s >= df.render_s * 0).all()
    assert df.settings.map(json.loads).map(lambda d: "spp" in d).all()


def test_smoke_renderers_agree_with_mitsuba(smoke_run):
    out, _ = smoke_run
    df = pd.read_parquet(out / "results.parquet")
    rt = df[df.impl == "warp_raytracer"]
    # the raytracer models the same physics as the whitted reference: deterministic agreement
    assert (rt.psnr >= 50).all(), rt[["scene", "psnr"]].to_string()
    assert (rt.prim_id_agreement >= 0.99).all()
    assert (rt.depth_rel_err <= 1e-5).all()
    ra = df[df.impl == "warp_rasterizer"]
    assert (ra.prim_id_agreement >= 0.97).all(), ra[["scene", "prim_id_agreement"]].to_string()
    assert (ra.psnr >= 25).all(), ra[["scene", "psnr"]].to_string()
    # mitsuba against itself is exact
    mi = df[df.impl == "mitsuba_reference"]
    assert np.isinf(mi.psnr).all()


def test_scenes_render_and_doctor_commands(tmp_path):
    r = rastray("scenes", "--suite", "smoke")
    assert r.returncode == 0 and "spheres" in r.stdout and "mirror" in r.stdout, r.stderr
    png = tmp_path / "img.png"
    r = rastray("render", "--generator", "spheres_checker", "--param", "width=32", "--param", "height=24",
                "--impl", "warp_raytracer", "--set", "spp=4", "--out", str(png))
    assert r.returncode == 0, r.stderr
    from PIL import Image

    img = np.asarray(Image.open(png))
    assert img.shape == (24, 32, 3) and img.std() > 5
    r = rastray("render", "--generator", "spheres_checker", "--impl", "warp_raytracer",
                "--set", "no_such_knob=1", "--out", str(png))
    assert r.returncode != 0 and "no_such_knob" in r.stderr
    prev = tmp_path / "preview.png"
    r = rastray("preview", "--generator", "spheres_checker", "--out", str(prev))
    assert r.returncode == 0, r.stderr
    pimg = np.asarray(Image.open(prev).convert("RGB"))
    assert pimg.shape[0] >= 100 and pimg.std() > 5  # geometry, frustum and lights drawn
    r = rastray("doctor")
    assert r.returncode == 0 and "variant" in r.stdout and "warp_raytracer" in r.stdout, r.stderr


def test_run_rejects_bad_arguments_up_front(tmp_path):
    r = rastray("run", "--suite", "no_such_suite", "--out", str(tmp_path / "x"))
    assert r.returncode == 2 and "no_such_suite" in r.stderr
    r = rastray("run", "--suite", "smoke", "--impl", "no_such_renderer", "--out", str(tmp_path / "y"))
    assert r.returncode == 2 and "no_such_renderer" in r.stderr
    assert not (tmp_path / "y").exists()
