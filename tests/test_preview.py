"""pyvista previews: the picture shows the geometry in its colours, the camera frustum and the
lights; the subprocess wrapper turns every failure into a reason instead of an exception."""
from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from rastray.reports.preview import frustum_lines, render_previews, preview_scene
from rastray.scenes import Camera, Diffuse, DirectionalLight, Mesh, PointLight, Scene, Sphere


def _scene():
    cam = Camera(eye=(0, 1, 5), target=(0, 0, 0), width=64, height=48)
    floor = Mesh(positions=[[-2, -1, -2], [2, -1, -2], [2, -1, 2], [-2, -1, 2]],
                 indices=[[0, 1, 2], [0, 2, 3]], material=Diffuse((0.1, 0.8, 0.1)))
    return Scene("preview-test", cam, shapes=(floor, Sphere((0, 0, 0), 0.8, Diffuse((0.9, 0.05, 0.05)))),
                 lights=(PointLight((2, 3, 2), (20, 20, 20)), DirectionalLight((0, -1, -1))))


def _share(img, rgb, tol=60):
    d = np.abs(img[..., :3].astype(int) - np.asarray(rgb)).max(axis=-1)
    return float((d < tol).mean())


def test_frustum_lines_match_the_camera():
    cam = Camera(eye=(0, 0, 5), target=(0, 0, 0), fov_y=90, width=200, height=100)
    segs = frustum_lines(cam, 5.0)
    assert segs.shape == (8, 2, 3)
    corners = segs[:4, 1]
    # at distance 5 along -z with fov_y 90: half height 5, half width 10 (aspect 2)
    assert np.allclose(sorted(set(np.round(corners[:, 0], 9))), [-10, 10])
    assert np.allclose(sorted(set(np.round(corners[:, 1], 9))), [-5, 5])
    assert np.allclose(corners[:, 2], 0)
    assert np.allclose(segs[:4, 0], cam.eye)


def test_preview_scene_draws_geometry_frustum_and_lights(tmp_path):
    out = preview_scene(_scene(), tmp_path / "p.png", size=(320, 240))
    img = np.asarray(Image.open(out).convert("RGB"))
    assert img.shape == (240, 320, 3)
    white = _share(img, (255, 255, 255), 8)
    assert 0.2 < white < 0.98                       # something drawn on the white background
    assert _share(img, (230, 15, 15), 90) > 0.003   # the red sphere (shaded)
    assert _share(img, (25, 200, 25), 90) > 0.01    # the green floor
    assert _share(img, (0x1f, 0x77, 0xb4), 50) > 0.0005  # the blue frustum lines
    assert _share(img, (0xff, 0xd6, 0x0a), 70) > 0.0002  # the yellow point light
    assert _share(img, (0xff, 0x9f, 0x1c), 70) > 0.0005  # the orange directional arrow


def test_render_previews_in_a_subprocess(tmp_path):
    jobs = [{"generator": "phong_spheres", "scene_params": '{"width": 32, "height": 24}',
             "path": str(tmp_path / "ok.png"), "size": [160, 120]},
            {"generator": "no_such_generator", "scene_params": "{}", "path": str(tmp_path / "bad.png")},
            {"generator": "file:/nonexistent/scene.toml", "scene_params": "{}", "path": str(tmp_path / "f.png")}]
    res = render_previews(jobs)
    assert [r["ok"] for r in res] == [True, False, False]
    assert (tmp_path / "ok.png").is_file() and not (tmp_path / "bad.png").exists()
    assert "no_such_generator" in res[1]["reason"]
    assert "/nonexistent/scene.toml" in res[2]["reason"] and "not found" in res[2]["reason"], res[2]


def test_render_previews_cache_hit_and_damaged_entry(tmp_path, monkeypatch):
    from rastray.reports import preview

    monkeypatch.setenv("RASTRAY_CACHE", str(tmp_path / "cache"))
    job = {"generator": "phong_spheres", "scene_params": '{"width": 32, "height": 24}',
           "path": str(tmp_path / "a.png"), "size": [120, 90], "scene_key": "k-test-1"}
    first = render_previews([job])[0]
    assert first["ok"] and not first.get("cached")
    entries = list((tmp_path / "cache" / "previews").glob("*.png"))
    assert len(entries) == 1
    again = render_previews([{**job, "path": str(tmp_path / "b.png")}])[0]
    assert again["ok"] and again.get("cached")
    assert (tmp_path / "b.png").read_bytes() == (tmp_path / "a.png").read_bytes()
    # another scene key is another entry; a damaged entry is rendered again, not used
    entries[0].write_bytes(b"\x89PNG garbage")
    third = render_previews([{**job, "path": str(tmp_path / "c.png")}])[0]
    assert third["ok"] and not third.get("cached")
    from PIL import Image

    with Image.open(tmp_path / "c.png") as im:
        assert im.size == (120, 90)
    # a timeout never reads the cache for a job without a scene key
    nokey = {k: v for k, v in job.items() if k != "scene_key"}
    assert preview._cache_key(job) != preview._cache_key({**job, "scene_key": "k-test-2"})
    assert render_previews([{**nokey, "path": str(tmp_path / "d.png")}], timeout=0.05)[0]["ok"] is False


def test_render_previews_timeout_is_a_reason(tmp_path):
    jobs = [{"generator": "phong_spheres", "scene_params": "{}", "path": str(tmp_path / "t.png")}]
    res = render_previews(jobs, timeout=0.05)
    assert res[0]["ok"] is False and "timed out" in res[0]["reason"]


def test_scene_from_row_rebuilds_generator_and_file_scenes():
    from pathlib import Path

    from rastray.reports.preview import scene_from_row
    from rastray.scenes.generators import make

    a = scene_from_row("phong_spheres", '{"width": 20, "height": 10, "exponents": [5]}')
    assert a.key == make("phong_spheres", width=20, height=10, exponents=[5]).key
    f = Path(__file__).resolve().parent.parent / "scenes" / "data" / "example_scene.toml"
    b = scene_from_row(f"file:{f}", '{"width": 20, "height": 10}')
    assert (b.camera.width, b.camera.height) == (20, 10) and b.shapes
    from rastray.scenes.errors import SceneError

    with pytest.raises(SceneError, match="no_such_generator"):
        scene_from_row("no_such_generator", "{}")
