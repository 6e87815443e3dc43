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
def smoke_run(smoke_run):
    """The session's one smoke run (tests/conftest.py), as (run directory, the CLI's result)."""
    assert smoke_run.returncode == 0, smoke_run.stdout + smoke_run.stderr
    return smoke_run.path, smoke_run


def test_smoke_run_has_a_row_per_planned_cell(smoke_run):
    from rastray.harness.plan import build_plan
    from rastray.scenes.suite import load_suite

    out, r = smoke_run
    plan = build_plan(load_suite("smoke"))  # every registered renderer, as the run
    df = pd.read_parquet(out / "results.parquet")
    assert sorted(df.cell_id) == sorted(c.cell_id for c in plan.cells)
    assert len(df) >= 15
    # every cell ran, except where a renderer declares a feature it cannot model (embree: spheres)
    from rastray.impls import base

    bad = df[df.status != "ok"]
    for _, r in bad.iterrows():
        missing = {f.strip() for f in str(r.error).split(":", 1)[-1].split(",")}
        assert r.status == "unsupported" and not missing & base.get(r.impl).capabilities().features, \
            bad[["scene", "impl", "status", "error"]].to_string()
    # the documented columns are all there
    for col in ("scene", "scene_key", "features", "impl", "settings", "status", "error", "compile_s",
                "setup_s", "render_s", "render_iqr_s", "repeats", "ref_mode", "rmse", "psnr",
                "prim_id_agreement", "depth_rel_err", "spp"):
        assert col in df.columns, col
    ran = df[df.status == "ok"]
    assert (ran.render_s > 0).all() and (ran.setup_s > 0).all()
    assert df.settings.map(json.loads).map(lambda d: "spp" in d).all()


def test_smoke_renderers_agree_with_mitsuba(smoke_run):
    out, _ = smoke_run
    df = pd.read_parquet(out / "results.parquet")
    rt = df[df.impl == "warp_raytracer"]
    # the raytracer models the same physics as the whitted reference: deterministic agreement
    # (measured 100-150 dB; float32 rounding alone is ~140 dB), and its visibility is exact
    assert (rt.psnr >= 80).all(), rt[["scene", "psnr"]].to_string()
    assert (rt.prim_id_agreement == 1.0).all(), rt[["scene", "prim_id_agreement"]].to_string()
    assert (rt.depth_rel_err <= 1e-6).all()
    ra = df[df.impl == "warp_rasterizer"]
    # no looser than the default gate (fail below 28 dB, warn below 99.5% prim agreement)
    assert (ra.prim_id_agreement >= 0.995).all(), ra[["scene", "prim_id_agreement"]].to_string()
    assert (ra.psnr >= 28).all(), ra[["scene", "psnr"]].to_string()
    # mitsuba against itself is exact
    mi = df[df.impl == "mitsuba_reference"]
    assert np.isinf(mi.psnr).all()


def test_smoke_run_passes_the_default_gate(smoke_run):
    out, _ = smoke_run
    r = rastray("gate", str(out), "--no-append", "--quiet", "--junit", str(out.parent / "j.xml"),
                "--markdown", str(out.parent / "g.md"), timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    df = pd.read_parquet(out / "results.parquet")
    n, skipped = len(df), int((df.status == "unsupported").sum())
    assert "PASS" in r.stdout and f"{n - skipped} pass" in r.stdout, r.stdout
    assert f"{skipped} skipped" in r.stdout or not skipped, r.stdout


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
    # beside the PNG, the linear EXR: radiance and view-space depth (inf on a miss)
    from rastray.harness.images import read_exr

    exr = read_exr(png.with_suffix(".exr"))
    rgb, z = exr["RGB"], exr["Z"]
    assert rgb.shape == (24, 32, 3) and z.shape == (24, 32)
    assert np.isfinite(rgb).all() and rgb.min() >= 0 and rgb.max() > 0.05
    hit = np.isfinite(z)
    assert 0.2 < hit.mean() < 1.0 and (z[hit] > 0).all()  # the floor and spheres, and the sky
    # a brighter linear pixel is a brighter PNG pixel (the preview is a monotone tone map)
    lum, png_lum = rgb.sum(axis=2).ravel(), img.astype(float).sum(axis=2).ravel()
    order = np.argsort(lum)
    assert png_lum[order[-10:]].mean() > png_lum[order[:10]].mean() + 30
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


# ------------------------------------------------------------------ one-line errors (issue 10.5)

BAD_SCENE = '[camera]\nup = [0, 0, 0]\n[[shapes]]\ntype = "sphere"\n'


def _one_line(capsys, argv, code, *needles):
    """``rastray ARGV`` in process: exit ``code``, exactly one line on stderr naming ``needles``."""
    from rastray.harness.cli import main

    rc = main(list(argv))
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("Warp CUDA warning")]
    assert rc == code, (rc, err)
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"rastray {argv[0]}: "), lines[0]
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


@pytest.fixture
def bad_files(tmp_path):
    (tmp_path / "bad.toml").write_text(BAD_SCENE)
    (tmp_path / "ok.toml").write_text('[camera]\nwidth = 8\nheight = 8\n[[shapes]]\ntype = "sphere"\n')
    corrupt = tmp_path / "corrupt_run"
    corrupt.mkdir()
    (corrupt / "results.parquet").write_bytes(b"PAR1 this is not a parquet file")
    (tmp_path / "empty_run").mkdir()
    (tmp_path / "a_file").write_text("x")
    return tmp_path


@pytest.mark.parametrize("case", [
    "render_scene", "render_missing", "render_impl", "render_set", "render_set_syntax",
    "render_param", "render_generator", "render_both", "preview_scene", "preview_generator",
    "scenes_suite", "report_not_dir", "report_corrupt", "report_empty", "report_against",
    "report_target"])
def test_every_command_prints_one_line_and_its_exit_code(capsys, bad_files, case):
    t = bad_files
    out = str(t / "o.png")
    bad, ok = str(t / "bad.toml"), str(t / "ok.toml")
    argv, code, needles = {
        "render_scene": (["render", "--scene", bad, "--impl", "warp_raytracer", "--out", out], 2,
                         [bad, "[camera.up]", "up is zero"]),
        "render_missing": (["render", "--scene", str(t / "nope.toml"), "--impl", "warp_raytracer",
                            "--out", out], 2, ["nope.toml", "[file]", "not found"]),
        "render_impl": (["render", "--scene", ok, "--impl", "no_such_renderer", "--out", out], 2,
                        ["--impl", "no_such_renderer", "warp_raytracer"]),
        "render_set": (["render", "--scene", ok, "--impl", "warp_raytracer", "--set", "spp=3",
                        "--out", out], 2, ["--set", "spp", "perfect square"]),
        "render_set_syntax": (["render", "--scene", ok, "--impl", "warp_raytracer", "--set", "spp",
                               "--out", out], 2, ["--set", "key=value", "'spp'"]),
        "render_param": (["render", "--generator", "spheres_checker", "--param", "width=abc",
                          "--impl", "warp_raytracer", "--out", out], 2,
                         ["generator spheres_checker", "[camera.width]", "'abc'"]),
        "render_generator": (["render", "--generator", "no_such_gen", "--impl", "warp_raytracer",
                              "--out", out], 2, ["[generator]", "no_such_gen", "spheres_checker"]),
        "render_both": (["render", "--generator", "spheres_checker", "--scene", ok, "--impl",
                         "warp_raytracer", "--out", out], 2, ["not both"]),
        "preview_scene": (["preview", "--scene", bad, "--out", out], 2, [bad, "[camera.up]"]),
        "preview_generator": (["preview", "--generator", "spheres_checker", "--param", "nope=1",
                               "--out", out], 2, ["generator spheres_checker", "[nope]"]),
        "scenes_suite": (["scenes", "--suite", "no_such_suite"], 2, ["no_such_suite", "[suite]"]),
        "report_not_dir": (["report", str(t / "a_file")], 2, ["a_file", "not a directory"]),
        "report_corrupt": (["report", str(t / "corrupt_run"), "--no-preview"], 3,
                           ["corrupt_run", "results.parquet", "unreadable"]),
        "report_empty": (["report", str(t / "empty_run"), "--no-preview"], 3,
                         ["empty_run", "no results"]),
        "report_against": (["report", str(t / "corrupt_run"), "--against", str(t / "nowhere")], 2,
                           ["--against", "nowhere"]),
        "report_target": (["report", str(t / "empty_run"), "--target-psnr", "-1"], 2,
                          ["--target-psnr"]),
    }[case]
    _one_line(capsys, argv, code, *needles)


def test_stability_bad_out_is_one_line(capsys, bad_files, monkeypatch):
    """The stability command's bad --out: one line, exit 2 (the sweep itself is stubbed: the
    error is the CLI's, not the sweep's)."""
    import pandas as pd

    from rastray.harness import stability

    monkeypatch.setattr(stability, "run", lambda *a, **k: pd.DataFrame(
        {"sweep": ["far"], "impl": ["x"], "settings_label": ["d"], "status": ["ok"], "message": [""]}))
    _one_line(capsys, ["stability", "--out", str(bad_files / "a_file"), "--quiet"], 2, "a_file")


def test_internal_errors_are_one_line_exit_4_and_debug_shows_the_traceback(capsys, monkeypatch):
    from rastray.harness import cli

    def boom(args):
        raise ZeroDivisionError("a bug\nover two lines")

    monkeypatch.setattr(cli, "cmd_scenes", boom)
    line = _one_line(capsys, ["scenes"], 4, "internal error", "ZeroDivisionError", "--debug")
    assert "a bug over two lines" in line
    rc = cli.main(["scenes", "--debug"])
    err = capsys.readouterr().err
    assert rc == 4 and "Traceback" in err and "ZeroDivisionError" in err


def test_debug_flag_anywhere_and_exit_codes_in_help(tmp_path):
    (tmp_path / "bad.toml").write_text(BAD_SCENE)
    r = rastray("--debug", "preview", "--scene", str(tmp_path / "bad.toml"), "--out", str(tmp_path / "p.png"),
                timeout=120)
    assert r.returncode == 2 and "Traceback" in r.stderr and "SceneError" in r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith("rastray preview: ")
    r = rastray("preview", "--scene", str(tmp_path / "bad.toml"), "--out", str(tmp_path / "p.png"),
                timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    r = rastray("--help", timeout=120)
    assert r.returncode == 0
    for code in ("2  bad input", "3  unusable data", "4  an internal error", "--debug"):
        assert code in r.stdout, code
