"""rastray.harness.metrics and rastray.harness.regions: closed forms, a published SSIM value, FLIP's input
validation, the Z-test's statistics, and region masks checked against Mitsuba's own renders."""
from __future__ import annotations

import math
import time
from types import SimpleNamespace

import numpy as np
import pytest

from rastray.harness import metrics, regions


def _img(h=16, w=16, seed=0):
    return np.random.default_rng(seed).uniform(0.05, 0.9, (h, w, 3)).astype(np.float32)


# ------------------------------------------------------------------ closed forms
def test_psnr_of_a_constant_offset():
    a = _img()
    for off, want in ((0.1, 20.0), (0.01, 40.0), (0.5, 20 * math.log10(2))):
        assert metrics.rmse(a, a + off) == pytest.approx(off, rel=1e-6)
        assert metrics.psnr(a, a + off) == pytest.approx(want, abs=1e-4)
    assert metrics.psnr(a, a) == math.inf
    assert metrics.psnr(a, a + 0.2, peak=2.0) == pytest.approx(20.0, abs=1e-4)


def test_masks_select_pixels_and_nonfinite_counts():
    a = np.zeros((4, 4, 3), np.float32)
    b = a.copy()
    b[0, 0] = 1.0
    m = np.zeros((4, 4), bool)
    m[0, 0] = True
    assert metrics.rmse(a, b, mask=m) == pytest.approx(1.0)
    assert metrics.rmse(a, b, mask=~m) == 0.0
    assert math.isnan(metrics.rmse(a, b, mask=np.zeros((4, 4), bool)))
    b[1, 1, 2] = np.nan
    assert metrics.rmse(a, b) > 100  # a NaN pixel must never pass
    assert metrics.max_error(a, b) == (pytest.approx(metrics.NONFINITE), (1, 1))
    with pytest.raises(ValueError, match="shapes differ"):
        metrics.rmse(a, a[:3])
    with pytest.raises(ValueError, match="mask shape"):
        metrics.rmse(a, a, mask=m[:3])


def test_relative_mse_and_pixel_errors_closed_form():
    a = np.ones((3, 3, 3), np.float32)
    assert metrics.relative_mse(a, a * 1.1) == pytest.approx(0.01 / 1.01, rel=1e-5)
    a[1, 2] = (0.2, 0.4, 0.1)
    b = a.copy()
    b[1, 2] = (0.2, 0.1, 0.1)
    absd, rel = metrics.pixel_errors(a, b)
    assert absd[1, 2] == pytest.approx(0.3) and rel[1, 2] == pytest.approx(0.3 / 0.4)
    assert absd.sum() == pytest.approx(0.3)
    v, px = metrics.max_error(a, b)
    assert v == pytest.approx(0.3) and px == (2, 1)  # (x, y)


def test_depth_and_normal_errors_closed_form():
    d = np.full((4, 4), 2.0, np.float32)
    d[0, 0] = np.inf
    t = d * 1.01
    med, mx = metrics.depth_rel_err(d, t)
    assert med == pytest.approx(0.01, rel=1e-5) and mx == pytest.approx(0.01, rel=1e-5)
    assert metrics.depth_abs_err(d, t)[0] == pytest.approx(0.02, rel=1e-5)
    n = np.zeros((4, 4, 3), np.float32)
    n[..., 2] = 1
    a = math.radians(10)
    r = np.zeros_like(n)
    r[..., 0], r[..., 2] = math.sin(a), math.cos(a)
    mean, mx = metrics.normal_angle_err(n, r)
    assert mean == pytest.approx(10.0, abs=1e-3) and mx == pytest.approx(10.0, abs=1e-3)
    assert metrics.normal_angle_err(n, -n)[0] == pytest.approx(180.0)  # orientation counts
    assert metrics.prim_id_agreement(np.arange(4), np.array([0, 1, 2, 9])) == 0.75


# ------------------------------------------------------------------ published values
def test_ssim_matches_the_published_ipol_value():
    """scikit-image's own test data: camera vs camera + N(0, 20), mean SSIM 0.357959 from the
    IPOL imdiff reference implementation (scikit-image PR 4913)."""
    from skimage import data

    np.random.seed(5)
    cam = data.camera()
    noisy = np.clip(cam + 20.0 * np.random.randn(*cam.shape), 0, 255).astype(cam.dtype)
    np.random.seed(None)
    v = metrics.ssim(cam, noisy, tonemapped=False, gaussian_weights=True, use_sample_covariance=False)
    assert v == pytest.approx(0.357959091663361, abs=1e-3)


def test_ssim_range_and_map():
    a = _img(32, 32)
    assert metrics.ssim(a, a) == pytest.approx(1.0)
    b = a.copy()
    b[:8, :8] = 0
    m, smap = metrics.ssim(a, b, full=True)
    assert m < 0.99 and smap.shape == (32, 32)
    assert smap[:8, :8].mean() < smap[20:, 20:].mean() == pytest.approx(1.0)
    with pytest.raises(ValueError, match="data_range"):
        metrics.ssim(a, b, tonemapped=False)


# ------------------------------------------------------------------ FLIP
def test_flip_identical_zero_and_monotone():
    a = _img(32, 32)
    assert metrics.flip(a, a) == 0.0
    e = [metrics.flip(a, np.clip(a + d, 0, None)) for d in (0.01, 0.05, 0.2)]
    assert 0 < e[0] < e[1] < e[2] < 1
    black, white = np.zeros((16, 16, 3), np.float32), np.ones((16, 16, 3), np.float32)
    assert metrics.flip(black, white) > 0.9  # maximal colour difference is near FLIP's maximum
    h = metrics.flip(a, np.clip(a + 0.05, 0, None), mode="hdr")
    assert 0 < h < 1


def test_flip_ldr_uses_the_report_tonemap():
    """LDR-FLIP on linear input equals flip-evaluator on our sRGB tone-map of it."""
    import flip_evaluator

    a = _img(32, 32, 1) * 1.5  # some values above 1: clipped by the tone-map
    b = a * 0.8
    want = flip_evaluator.evaluate(metrics._srgb(a).astype(np.float32), metrics._srgb(b).astype(np.float32),
                                   "LDR", applyMagma=False)[1]
    assert metrics.flip(a, b) == pytest.approx(want, rel=1e-6)
    from rastray.harness.images import tonemap

    assert np.abs(metrics._srgb(a) * 255 - tonemap(a)).max() <= 0.5 + 1e-6


def test_flip_validates_instead_of_exiting():
    """flip-evaluator calls sys.exit on bad input (e.g. HDR with an all-black reference): the
    wrapper must raise or return nan, and the process must survive."""
    a = _img()
    with pytest.raises(ValueError, match="mode"):
        metrics.flip(a, a, mode="hdrr")
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        metrics.flip(a[..., 0], a[..., 0])
    with pytest.raises(ValueError, match="ppd"):
        metrics.flip(a, a, ppd=-1)
    black = np.zeros_like(a)
    assert math.isnan(metrics.flip(black, a, mode="hdr"))
    bad = a.copy()
    bad[0, 0] = np.nan
    bad[1, 1] = -np.inf
    assert 0 < metrics.flip(a, bad) <= 1
    assert 0 < metrics.flip(a, bad, mode="hdr")


# ------------------------------------------------------------------ Z-test
def test_z_test_unbiased_passes_biased_fails():
    rng = np.random.default_rng(3)
    truth = rng.uniform(0.2, 0.8, (64, 64, 3))
    sigma = 0.02
    ref = truth + rng.normal(0, sigma, truth.shape)
    var = np.full(truth.shape, sigma ** 2)
    ok, alpha = metrics.z_test(ref, var, truth)
    n = truth.size
    assert alpha == pytest.approx(1 - (1 - 0.01) ** (1 / n))
    assert ok.mean() >= metrics.ZTEST_PASS_SHARE  # unbiased: passes Mitsuba's 99.75 %
    ok, _ = metrics.z_test(ref, var, truth + 8 * sigma)
    assert ok.mean() < 0.5  # an 8-sigma bias fails
    # a small local bias (one 8x8 patch, 10 sigma) drops the share below 99.75 %
    t = truth.copy()
    t[:12, :12] += 10 * sigma
    ok, _ = metrics.z_test(ref, var, t)
    assert ok.mean() < metrics.ZTEST_PASS_SHARE and not ok[:12, :12].any()


# ------------------------------------------------------------------ regions
def test_boundary_from_shape_ids_not_triangles():
    prim = np.full((6, 6), -1, np.int32)
    prim[1:5, 1:5] = 0
    prim[1:5, 3:5] = 1  # two triangles of shape 0 (mesh with 2 tris)
    ids = regions.shape_ids(prim, (0, 2))  # shape 0 owns prims 0-1, shape 1 owns prim 2+
    assert set(np.unique(ids)) == {-1, 0}
    b = regions.boundary_mask(ids)
    assert b[1, 1] and b[0, 0] and not b[2, 2] and not b[2, 3]  # no edge between the triangles
    assert b.sum() == 36 - 4  # everything but the 2x2 core


@pytest.fixture(scope="module")
def checker_scene():
    from rastray.scenes import generators

    return generators.make("spheres_checker", width=48, height=48)


@pytest.fixture(scope="module")
def checker_refs(checker_scene):
    from rastray.impls.mitsuba_reference import render_reference

    return {"visibility": render_reference(checker_scene, "visibility"),
            "whitted": render_reference(checker_scene, "whitted")}


def test_shadow_mask_agrees_with_mitsuba_whitted(checker_scene, checker_refs):
    """The numpy shadow test against Mitsuba's Whitted render of a one-light scene: shadowed
    pixels are black there; lit, light-facing pixels outside the mask are not."""
    from rastray.scenes.light import PointLight

    sc = checker_scene
    assert len(sc.lights) == 1 and isinstance(sc.lights[0], PointLight)
    vis, wh = checker_refs["visibility"].frame, checker_refs["whitted"].frame
    masks, notes = regions.region_masks(vis, sc)
    assert not notes and set(masks) == set(regions.REGIONS)
    sh = masks["shadow"]
    assert 20 < sh.sum() < 0.5 * sh.size  # non-trivial
    lum = wh.rgb.max(axis=-1)
    assert (lum[sh] == 0).mean() >= 0.97  # shadowed -> black (a few grazing edge pixels aside)
    # facing the light and not shadowed -> lit
    p, d = regions.hit_points(sc.camera, vis.depth)
    n = vis.normal.astype(np.float64)
    n = np.where((np.einsum("...k,...k", n, d) > 0)[..., None], -n, n)
    wi = np.asarray(sc.lights[0].position) - p
    facing = np.einsum("...k,...k", n, wi) > 1e-3 * np.linalg.norm(wi, axis=-1)
    lit = facing & (vis.prim_id >= 0) & ~masks["mirror"] & ~sh & ~masks["boundary"]
    assert lit.sum() > 200 and (lum[lit] > 0).mean() >= 0.99


def test_region_masks_mirror_textured_background(checker_scene, checker_refs):
    from rastray.scenes.material import Mirror

    vis = checker_refs["visibility"].frame
    masks, _ = regions.region_masks(vis, checker_scene)
    assert np.array_equal(masks["background"], vis.prim_id < 0)
    sid = regions.shape_ids(vis.prim_id, checker_scene.prim_offsets)
    floor_hit = sid == 0  # the checker floor is shape 0
    assert floor_hit.any() and np.array_equal(masks["textured"], floor_hit)
    has_mirror = any(isinstance(s.material, Mirror) for s in checker_scene.shapes)
    assert masks["mirror"].any() == has_mirror
    assert not (masks["mirror"] & masks["shadow"]).any()  # mirrors are not judged for shadows


# ------------------------------------------------------------------ cell_metrics
def _frame_from(ref):
    from rastray.impls.base import Frame

    f = ref.frame
    return Frame(rgb=None, depth=f.depth.copy(), normal=f.normal.copy(), prim_id=f.prim_id.copy())


def test_cell_metrics_columns_whole_and_per_region(checker_scene, checker_refs):
    vis, wh = checker_refs["visibility"], checker_refs["whitted"]
    fr = _frame_from(vis)
    fr.rgb = wh.frame.rgb.copy()
    out = metrics.cell_metrics(checker_refs, fr, checker_scene)
    assert all(isinstance(v, (int, float, str)) for v in out.values())
    assert out["psnr"] == math.inf and out["flip"] == 0.0 and out["ssim"] == pytest.approx(1.0)
    assert out["prim_id_agreement"] == 1.0 and out["noise_floor_rmse"] == 0.0
    for r in ("shadow", "boundary", "textured", "background"):
        assert out[f"px@{r}"] > 0 and out[f"rmse@{r}"] == 0.0
    # a fault in the shadow only shows up there
    sh = regions.cached_region_masks(vis.frame, checker_scene)[0]["shadow"]
    fr.rgb[sh] += 0.2
    out = metrics.cell_metrics(checker_refs, fr, checker_scene)
    assert out["rmse@shadow"] == pytest.approx(0.2, rel=1e-5)
    assert out["rmse@background"] == 0.0 and out["psnr@shadow"] == pytest.approx(20 * math.log10(5), abs=1e-3)
    assert out["flip@shadow"] > out["flip@background"]
    x, y = (int(t) for t in out["max_err_px"].split(","))
    assert sh[y, x]


def test_cell_metrics_path_noise_floor_and_hi():
    rng = np.random.default_rng(0)
    h = w = 24
    truth = rng.uniform(0.1, 0.6, (h, w, 3)).astype(np.float32)
    prim = np.zeros((h, w), np.int32)
    depth = np.ones((h, w), np.float32)
    normal = np.zeros((h, w, 3), np.float32)
    normal[..., 2] = 1
    sig = 0.01
    F = SimpleNamespace
    path = F(frame=F(rgb=(truth + rng.normal(0, sig, truth.shape)).astype(np.float32), depth=depth,
                     normal=normal, prim_id=prim), variance=np.full(truth.shape, sig ** 2, np.float32))
    whitted = F(frame=F(rgb=truth, depth=depth, normal=normal, prim_id=prim), variance=None)
    hi = F(frame=F(rgb=truth + 0.01, depth=depth, normal=normal, prim_id=prim), variance=None)
    fr = F(rgb=truth.copy(), depth=depth, normal=normal, prim_id=prim)
    out = metrics.cell_metrics({"whitted": whitted, "whitted_hi": hi, "path": path, "visibility": whitted}, fr)
    assert out["path_noise_rmse"] == pytest.approx(sig, rel=1e-4)
    assert out["path_rmse"] == pytest.approx(sig, rel=0.1)  # error of an exact image = the noise floor
    assert out["path_ztest_pass"] >= 0.9975 and out["path_ztest_ok"] == 1
    assert out["rmse_hi"] == pytest.approx(0.01, rel=1e-4) and out["ref_alias_rmse"] == pytest.approx(0.01, rel=1e-4)
    fr.rgb = truth + 0.1
    out = metrics.cell_metrics({"path": path}, fr)
    assert out["path_ztest_ok"] == 0 and out["path_ztest_pass"] < 0.01


def test_cell_metrics_is_fast_at_256(checker_scene):
    """< 0.3 s at 256x256 on an idle core (measured 0.12-0.15 s); asserted loosely here because
    the test machine is shared."""
    from rastray.impls.mitsuba_reference import render_reference

    sc = checker_scene.with_resolution(256, 256)
    refs = {"visibility": render_reference(sc, "visibility"), "whitted": render_reference(sc, "whitted")}
    fr = _frame_from(refs["visibility"])
    fr.rgb = np.roll(refs["whitted"].frame.rgb, 1, axis=1)
    metrics.cell_metrics(refs, fr, sc)  # regions are cached per scene
    t0 = time.process_time()
    out = metrics.cell_metrics(refs, fr, sc)
    cpu = time.process_time() - t0
    print(f"cell_metrics at 256x256: {cpu:.3f} s CPU, {len(out)} columns")
    assert cpu < 1.0 and len(out) > 40


def test_z_critical_matches_the_normal_quantiles():
    # two-sided 5 % and 1 % points of the standard normal (textbook values)
    assert metrics._z_critical(0.05) == pytest.approx(1.959964, abs=1e-5)
    assert metrics._z_critical(0.01) == pytest.approx(2.575829, abs=1e-5)
    assert math.erfc(metrics._z_critical(1e-6) / math.sqrt(2)) == pytest.approx(1e-6, rel=1e-6)


@pytest.mark.parametrize("generator", ["spheres_checker", "box_room", "phong_spheres"])
def test_shadow_mask_brute_force_equals_bvh(generator):
    """Brute force (float64 Moller-Trumbore) vs Warp's BVH any-hit query (float32) on the same
    shadow rays: the same mask but for a few grazing pixels."""
    from rastray.impls.mitsuba_reference import render_reference
    from rastray.scenes import generators

    sc = generators.make(generator, width=40, height=40)
    vis = render_reference(sc, "visibility").frame
    elig = vis.prim_id >= 0
    a = regions.shadow_mask(sc, vis.depth, vis.normal, elig, accel="brute")
    b = regions.shadow_mask(sc, vis.depth, vis.normal, elig, accel="bvh")
    assert a.sum() > 10  # non-trivial
    assert (a != b).sum() <= max(2, 0.01 * a.sum()), (a.sum(), b.sum(), (a != b).sum())
