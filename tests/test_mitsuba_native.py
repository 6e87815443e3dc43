"""mitsuba_native (Mitsuba as Mitsuba runs) against the reference, closed forms and itself.

The compiled Whitted integrator must reproduce ``render_reference(scene, "whitted")`` to float
rounding on the smoke suite (bit for bit where the film positions coincide), its AOVs the
visibility reference, Mitsuba's own ``direct`` our Whitted model where the two models agree, and
the whole frame must be one Dr.Jit kernel. Scenes are tiny (<= 64 px).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from rastray.impls.base import RenderError
from rastray.impls.mitsuba_native import MitsubaNative, NativeSettings
from rastray.impls.mitsuba_native.sensor import film_position_ulps
from rastray.impls.mitsuba_reference import _mi, render_reference
from rastray.scenes import (Camera, Diffuse, DirectionalLight, Mesh, Mirror, Phong, PointLight, Scene,
                            Sphere)


@pytest.fixture(scope="module", autouse=True)
def _need_jit_variant():
    if not _mi.is_vectorized():
        pytest.skip(f"mitsuba_native needs a JIT (llvm) variant; this machine has {_mi.variant()}")
    ok, why = MitsubaNative.available()
    assert ok, why  # mitsuba is a dependency of the project: its absence is a failure


def render(scene, **kw):
    r = MitsubaNative(NativeSettings(**kw))
    assert not r.supports(scene), r.supports(scene)
    stages = r.setup(scene)
    r.render()
    f = r.frame().check(scene.camera.width, scene.camera.height)
    r.close()
    return f, stages


def psnr(ref, test):
    """PSNR in dB: the project's one definition (linear radiance, peak 1.0)."""
    from rastray.harness.metrics import psnr as _metrics_psnr

    return _metrics_psnr(np.asarray(ref, np.float64), np.asarray(test, np.float64))


def quad(z=0.0, half=2.0, material=None):
    p = [[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]]
    return Mesh(positions=p, indices=[[0, 1, 2], [0, 2, 3]],
                uvs=[[0, 0], [1, 0], [1, 1], [0, 1]], material=material or Diffuse((0.5, 0.6, 0.7)))


def smoke_scenes():
    from rastray.scenes.suite import load_suite
    return [s.scene for s in load_suite("smoke").scenes]


# ------------------------------------------------------------------ against the reference
@pytest.fixture(scope="module")
def smoke():
    return smoke_scenes()


@pytest.fixture(scope="module")
def visibility(smoke):
    return {sc.key: render_reference(sc, "visibility").frame for sc in smoke}


def check_aovs(f, vis, what):
    """AOVs against the visibility reference (the pixel-centre ray); returns the misses."""
    agree = np.mean(f.prim_id == vis.prim_id)
    assert agree >= 0.999, f"{what}: prim agreement {agree:.4f}"
    both = (f.prim_id >= 0) & (vis.prim_id >= 0)
    assert both.sum() > 50
    np.testing.assert_array_equal(np.isinf(f.depth), f.prim_id == -1)
    rel = np.abs(f.depth[both] - vis.depth[both]) / vis.depth[both]
    assert rel.max() < 1e-5, f"{what}: depth {rel.max():.3g}"
    assert np.abs(f.normal[both] - vis.normal[both]).max() < 1e-4
    assert not f.normal[f.prim_id == -1].any()
    return int((vis.prim_id == -1).sum())


@pytest.mark.parametrize("spp", [1, 4])
def test_whitted_matches_the_reference_to_float_rounding(smoke, visibility, spp):
    """rgb against the whitted reference; AOVs (first hit at 1 spp, the AOV pass at 4) against
    the visibility reference."""
    exact = misses = 0
    for sc in smoke:
        # the same frame as Mitsuba as it runs: world coordinates (the run's reference is
        # camera-relative; that one is compared below, to a looser bound)
        ref = render_reference(sc, "whitted", spp, frame="absolute", check=False).frame
        f, _ = render(sc, spp=spp)
        peak = float(ref.rgb.max())
        assert peak > 0.05, f"{sc.name}: reference is black (trivial test data)"
        err = np.abs(f.rgb.astype(np.float64) - ref.rgb)
        assert err.max() <= 1e-4 * peak, f"{sc.name} spp={spp}: max abs diff {err.max():.3g}"
        # rounding relative to the image's own peak (not the report's peak-1.0 dB)
        from rastray.harness.metrics import psnr as psnr_peak
        rel_db = psnr_peak(ref.rgb, f.rgb, peak=peak)
        assert rel_db >= 120, f"{sc.name} spp={spp}: {rel_db:.1f} dB relative to the peak"
        # the reference builds its primary rays in float64 (camera.rays), Mitsuba's sensor in
        # float32: the same Mitsuba calls after that, so float rounding and nothing more
        exact += int(np.array_equal(f.rgb, ref.rgb))
        cr = render_reference(sc, "whitted", spp, check=False).frame  # the run's camera-relative one
        # a silhouette sample may fall on the other side in float32 world coordinates (measured
        # 51 dB on spheres at 4 spp): far above the gate, far below rounding
        assert psnr(cr.rgb, f.rgb) >= 45, f"{sc.name} spp={spp}: {psnr(cr.rgb, f.rgb):.1f} dB vs camera-relative"
        misses += check_aovs(f, visibility[sc.key], f"{sc.name} spp={spp}")
    assert misses > 100  # the miss convention is exercised


def test_render_whitted_on_a_built_scene_is_the_renderer(smoke):
    from rastray.impls.mitsuba_native import render_whitted
    from rastray.impls.mitsuba_reference import build
    sc = smoke[0]
    f, _ = render(sc, spp=4, max_depth=3)
    g = render_whitted(build(sc), sc, spp=4, max_depth=3)
    for aov in ("rgb", "depth", "normal", "prim_id"):
        np.testing.assert_array_equal(getattr(f, aov), getattr(g, aov), err_msg=aov)


def test_path_aovs_match_the_visibility_reference(smoke, visibility):
    sc = smoke[0]
    f, _ = render(sc, integrator="path")
    check_aovs(f, visibility[sc.key], "path")


def test_global_prim_ids_two_meshes_and_a_sphere():
    cam = Camera(eye=(0.0, 0.0, 8.0), target=(0.0, 0.0, 0.0), fov_y=40.0, width=32, height=32)
    left, right = quad(half=1.0), quad(half=1.0)
    left = left.replace(positions=left.positions + [-1.6, 0, 0])
    right = right.replace(positions=right.positions + [1.6, 0, 0])
    scene = Scene("ids", cam, (left, Sphere(center=(0.0, 1.6, 0.0), radius=0.5), right),
                  (PointLight((0, 0, 5), (10, 10, 10)),))
    f, _ = render(scene)
    assert scene.prim_offsets == (0, 2, 3)
    assert set(np.unique(f.prim_id)) == {-1, 0, 1, 2, 3, 4}
    assert f.prim_id[16, 3] in (0, 1) and f.prim_id[16, 28] in (3, 4) and f.prim_id[5, 16] == 2


# ------------------------------------------------------------------ closed forms
def test_point_light_on_a_diffuse_plane_closed_form():
    cam = Camera(eye=(0.5, -3.0, 4.0), target=(0.0, 0.0, 0.0), fov_y=45.0, width=32, height=32)
    albedo, lp, inten = np.array([0.5, 0.6, 0.7]), np.array([0.7, 0.4, 2.0]), np.array([9.0, 7.0, 5.0])
    scene = Scene("pl", cam, (quad(half=6.0, material=Diffuse(tuple(albedo))),),
                  (PointLight(tuple(lp), tuple(inten)),))
    f, _ = render(scene)
    eye, d = cam.rays()
    d = d[:, :, 0]
    p = eye + (-eye[2] / d[..., 2])[..., None] * d
    wi = lp - p
    r2 = np.sum(wi * wi, axis=-1)
    want = albedo / math.pi * inten * (wi[..., 2] / np.sqrt(r2) / r2)[..., None]
    assert want.min() > 1e-3 and np.ptp(want[..., 0]) > 0.1  # lit everywhere, falls off
    np.testing.assert_allclose(f.rgb, want, rtol=1e-4)
    np.testing.assert_allclose(f.depth, (p - eye) @ cam.basis()[0], rtol=1e-5)


def test_directional_light_and_phong_closed_form():
    cam = Camera(eye=(0.0, -2.5, 3.0), target=(0.0, 0.0, 0.0), fov_y=40.0, width=32, height=32)
    kd, ks, e, E = np.array([0.4, 0.3, 0.2]), np.array([0.3, 0.3, 0.3]), 20.0, np.array([2.0, 3.0, 4.0])
    wi = np.array([0.2, -0.4, 1.0])
    wi /= np.linalg.norm(wi)
    scene = Scene("ph", cam, (quad(half=6.0, material=Phong(tuple(kd), tuple(ks), e)),),
                  (DirectionalLight(tuple(-wi), tuple(E)),))
    f, _ = render(scene)
    eye, d = cam.rays()
    d = d[:, :, 0]
    n = np.array([0, 0, 1.0])
    wo = -d
    refl = 2 * (wi @ n) * n - wi
    ca = np.maximum(0.0, wo @ refl)[..., None]
    want = (kd / math.pi + ks * (e + 2) / (2 * math.pi) * ca ** e) * E * (wi @ n)
    assert np.ptp(ca) > 0.5  # the highlight is in the picture
    np.testing.assert_allclose(f.rgb, want, rtol=2e-4)


def test_mirror_depth_zero_and_one():
    # a 45-degree mirror sends the centre ray to +x, onto a lit wall the eye cannot see
    cam = Camera(eye=(0.0, 0.0, 5.0), target=(0.0, 0.0, 0.0), fov_y=20.0, width=17, height=17)
    a = math.radians(45)
    rot = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    mirror = quad(half=1.0, material=Mirror((0.5, 0.5, 0.5)))
    mirror = mirror.replace(positions=mirror.positions @ rot.T)
    wall = Mesh(positions=[[4, -3, -3], [4, 3, -3], [4, 3, 3], [4, -3, 3]],
                indices=[[0, 1, 2], [0, 2, 3]], material=Diffuse((0.8, 0.8, 0.8)))
    scene = Scene("pm", cam, (mirror, wall), (PointLight((2.0, 0.0, 0.0), (4.0, 4.0, 4.0)),))
    f1, _ = render(scene, max_depth=1)
    f0, _ = render(scene, max_depth=0)
    want = 0.5 * 0.8 / math.pi * 4.0 / 4.0  # tint * albedo/pi * I cos / r^2 at (4, 0, 0)
    np.testing.assert_allclose(f1.rgb[8, 8], want, rtol=1e-4)
    assert np.all(f0.rgb[8, 8] == 0) and f1.prim_id[8, 8] in (0, 1)


def test_unlit_scene_shows_the_albedo():
    cam = Camera(eye=(0.0, -1.0, 4.0), target=(0.0, 0.0, 0.0), width=16, height=16)
    f, _ = render(Scene("unlit", cam, (quad(half=5.0, material=Diffuse((0.2, 0.4, 0.8))),)))
    np.testing.assert_allclose(f.rgb, np.broadcast_to([0.2, 0.4, 0.8], f.rgb.shape), rtol=1e-6)


# ------------------------------------------------------------------ Mitsuba's own integrators
def _one_light_phong_scene(size=32):
    from rastray.scenes.generators import make
    room = make("box_room", width=size, height=size)
    ball = Sphere(center=(0.0, 0.6, 0.0), radius=0.5, material=Phong((0.5, 0.4, 0.3), (0.4, 0.4, 0.4), 30.0))
    return Scene("room_phong", room.camera, room.shapes + (ball,), room.lights)


def test_direct_integrator_agrees_with_whitted_without_mirrors():
    from rastray.scenes.generators import make
    for sc in (_one_light_phong_scene(), make("pyvista_mesh", width=32, height=32)):
        assert {"mirror", "unlit"}.isdisjoint(sc.requires) and len(sc.lights) == 1
        w, _ = render(sc)
        d, _ = render(sc, integrator="direct")
        assert w.rgb.max() > 0.05
        # one delta light: Mitsuba's emitter sample is ours, its BSDF sample finds no emitter
        assert psnr(w.rgb, d.rgb) >= 100, f"{sc.name}: {psnr(w.rgb, d.rgb):.1f} dB"
        np.testing.assert_array_equal(w.prim_id, d.prim_id)


def test_direct_declares_what_it_cannot_model():
    from rastray.scenes.generators import make
    direct = MitsubaNative(NativeSettings(integrator="direct"))
    assert "mirror" in direct.supports(make("spheres_checker", width=16, height=16))
    assert "several_lights" in direct.supports(make("phong_spheres", width=16, height=16))
    cam = Camera(width=8, height=8)
    assert direct.supports(Scene("u", cam, (Sphere(),))) == ["unlit"]
    assert MitsubaNative(NativeSettings()).supports(make("spheres_checker", width=16, height=16)) == []


def test_path_integrator_is_seeded_and_close_to_whitted_on_a_lit_plane():
    cam = Camera(eye=(0.0, -2.0, 4.0), target=(0.0, 0.0, 0.0), width=16, height=16)
    scene = Scene("pl", cam, (quad(half=30.0, material=Diffuse((0.5, 0.5, 0.5))),),
                  (PointLight((0.0, 0.0, 2.0), (8.0, 8.0, 8.0)),))
    w, _ = render(scene)
    p1, _ = render(scene, integrator="path", spp=16)
    p2, _ = render(scene, integrator="path", spp=16)
    np.testing.assert_array_equal(p1.rgb, p2.rgb)
    # one plane, one point light: no interreflection, so path == whitted up to pixel footprint
    assert abs(p1.rgb.mean() / w.rgb.mean() - 1) < 0.02


# ------------------------------------------------------------------ as Mitsuba runs
def test_the_frame_is_one_compiled_kernel():
    """The bounce loop is symbolic: one JIT kernel over every pixel traces all 16 bounces."""
    from rastray.scenes.generators import make
    mi, dr = _mi.load()
    sc = make("spheres_checker", width=24, height=20)
    assert "mirror" in sc.requires
    r = MitsubaNative(NativeSettings(max_depth=16))
    r.setup(sc)
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        dr.kernel_history()  # clears it
        r.render()
        hist = dr.kernel_history()
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)
        r.close()
    jit = [k for k in hist if k["type"] == dr.KernelType.JIT and k["size"] == 24 * 20]
    assert len(jit) == 1, [(k["type"], k["size"]) for k in hist]
    assert jit[0]["operation_count"] > 300  # the whole Whitted model, not a film copy


def test_frozen_frames_replay_the_same_frame():
    from rastray.scenes.generators import make
    sc = make("spheres_checker", width=24, height=20)
    plain, _ = render(sc, spp=4)
    r = MitsubaNative(NativeSettings(spp=4, freeze=True))
    r.setup(sc)
    for _ in range(3):
        r.render()
        f = r.frame()
        for aov in ("rgb", "depth", "normal", "prim_id"):
            np.testing.assert_array_equal(getattr(f, aov), getattr(plain, aov), err_msg=aov)
    assert r._pipeline._passes.n_recordings <= 2  # replayed, not re-traced, once set up
    r.close()


def test_setup_reports_build_and_compile_and_render_is_deterministic():
    from rastray.scenes.generators import make
    sc = make("box_room", width=24, height=24)
    r = MitsubaNative(NativeSettings())
    stages = r.setup(sc)
    assert set(stages) == {"build_s", "compile_s"} and all(v > 0 for v in stages.values())
    r.render()
    a = r.frame().rgb.copy()
    r.render()
    np.testing.assert_array_equal(a, r.frame().rgb)
    r.close()
    with pytest.raises(RenderError, match="render"):
        MitsubaNative(NativeSettings()).frame()


def test_scalar_variant_is_unavailable_with_the_reason(monkeypatch):
    monkeypatch.setenv("RASTRAY_MITSUBA_VARIANT", "scalar_rgb")
    ok, why = MitsubaNative.available()
    assert not ok and "scalar_rgb" in why and "JIT" in why


def test_settings_validate():
    with pytest.raises(ValueError, match="integrator"):
        NativeSettings(integrator="bdpt")
    with pytest.raises(ValueError, match="max_depth"):
        NativeSettings(max_depth=-1)


def test_film_position_rounding_is_counted():
    assert film_position_ulps(64) == 0 and film_position_ulps(512) == 0
    assert film_position_ulps(48) > 0  # 1/48 is inexact in float32
