"""End to end, far from the origin (issue 10.1): a lit scene translated by 1e5. The camera-relative
reference holds there, so the gate judges the renderers, not Mitsuba's float32: the raytracer in
float64 passes the default gate, in float32 it fails, and the failure names precision."""
from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pandas as pd

OFFSET = 1e5


def _scene_toml(offset: float) -> str:
    o = offset

    def p(x, y, z):
        return f"[{x + o!r}, {y + o!r}, {z + o!r}]"
    return textwrap.dedent(f"""
        name = "far_lit"
        description = "a Phong block, a mirror sphere and a checker floor, two lights, moved by {o:g}"
        [camera]
        eye = {p(0.0, 1.2, 4.0)}
        target = {p(0.0, 0.4, 0.0)}
        fov_y = 40
        width = 48
        height = 48
        [[materials]]
        name = "floor"
        type = "diffuse"
        albedo = {{checker = {{color0 = [0.8, 0.8, 0.8], color1 = [0.2, 0.2, 0.25], scale = 4}}}}
        [[materials]]
        name = "shiny"
        type = "phong"
        kd = [0.6, 0.3, 0.2]
        ks = [0.3, 0.3, 0.3]
        exponent = 30
        [[materials]]
        name = "mirror"
        type = "mirror"
        tint = [0.9, 0.9, 0.9]
        [[shapes]]
        type = "mesh"
        material = "floor"
        positions = [{p(-3, 0, -3)}, {p(3, 0, -3)}, {p(3, 0, 3)}, {p(-3, 0, 3)}]
        indices = [[0, 2, 1], [0, 3, 2]]
        uvs = [[0, 0], [1, 0], [1, 1], [0, 1]]
        [[shapes]]
        type = "mesh"
        material = "shiny"
        positions = [{p(-1.2, 0, -0.4)}, {p(-0.4, 0, -0.4)}, {p(-0.8, 0, 0.4)}, {p(-0.8, 1.0, 0.0)}]
        indices = [[0, 1, 2], [0, 1, 3], [1, 2, 3], [2, 0, 3]]
        [[shapes]]
        type = "sphere"
        center = {p(0.7, 0.5, 0.0)}
        radius = 0.5
        material = "mirror"
        [[lights]]
        type = "point"
        position = {p(2.0, 4.0, 3.0)}
        intensity = [30, 30, 30]
        [[lights]]
        type = "point"
        position = {p(-3.0, 3.0, 1.0)}
        intensity = [10, 10, 12]
        """)


def _rastray(*args, cwd) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rastray.harness.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=600)


def test_far_scene_float64_passes_the_default_gate_float32_fails_naming_precision(tmp_path):
    (tmp_path / "far.toml").write_text(_scene_toml(OFFSET))
    (tmp_path / "suite.toml").write_text(textwrap.dedent("""
        name = "far_gate"
        [timing]
        warmup = 0
        repeats = 1
        [[scene]]
        file = "far.toml"
        [renderers.warp_raytracer]
        sweep = [{ precision = "float32" }, { precision = "float64" }]
        """))
    run = tmp_path / "run"
    r = _rastray("run", "--suite", str(tmp_path / "suite.toml"), "--out", str(run), "--impl",
                 "warp_raytracer", "--no-progress", cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    df = pd.read_parquet(run / "results.parquet").set_index("precision")
    assert set(df["status"]) == {"ok"}, df[["status", "error"]]
    # the reference knows it is beyond float32 in absolute coordinates, and is trusted
    assert df["ref_abs_agreement"].max() < 0.999
    assert all(str(t).lower() in ("true", "1", "1.0") for t in df["ref_trusted"])
    assert df.loc["float64", "psnr"] > 40 > 28 > df.loc["float32", "psnr"], df["psnr"]
    g = _rastray("gate", str(run), "--no-append", cwd=tmp_path)
    assert g.returncode == 2, g.stdout + g.stderr
    lines = [ln for ln in g.stdout.splitlines() if ln.startswith(df.loc["float32", "cell_id"])]
    assert lines and any("float32 precision" in ln for ln in lines), g.stdout
    assert not any(ln.startswith(df.loc["float64", "cell_id"]) and ("FAIL" in ln or "ERROR" in ln)
                   for ln in g.stdout.splitlines()), g.stdout
