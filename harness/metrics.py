"""Accuracy metrics: pure functions over arrays, reference first (scikit-image style).

Image metrics work on linear radiance unless named otherwise; every one takes an optional bool
``mask`` (H, W) so the same function gives the whole-image and the per-region value
(``rastray.harness.regions``). A non-finite test pixel is an error of ``NONFINITE`` (it must never pass).

==========================  ==========================================================================
function                    measures
==========================  ==========================================================================
rmse, psnr                  root mean squared error; PSNR = 20 log10(peak / rmse), peak 1.0
relative_mse                mean over pixels and channels of (test - ref)^2 / (ref^2 + eps)
ssim                        SSIM (scikit-image) on tone-mapped sRGB in [0, 1]; ``full`` gives the map
flip                        NVIDIA FLIP (flip-evaluator): 'ldr' on tone-mapped sRGB, 'hdr' on linear;
                            inputs validated first (its API calls ``sys.exit`` on bad input)
max_error                   largest per-pixel error (max over channels of |test - ref|) and its pixel
pixel_errors                per-pixel absolute and relative error maps (what per-pixel gates read)
prim_id_agreement           share of pixels with the reference's primitive id
depth_abs_err/rel_err       median and max depth error over pixels both hit
normal_angle_err            mean and max angle (degrees) between normals over pixels both hit
z_test                      per-pixel two-sided Z-test against a noisy reference (Mitsuba's render
                            tests: Sidak-corrected alpha, 99.75 % of pixels must pass)
==========================  ==========================================================================

``cell_metrics`` is what the run calls for every finished cell; it returns flat columns
(``metric`` whole image, ``metric@region`` per region, ``px@region`` region sizes).
"""
from __future__ import annotations

import math

import numpy as np

NONFINITE = 1e3  # error value of a NaN / inf test pixel


def _check_pair(ref: np.ndarray, test: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    if ref is None or test is None:
        raise ValueError(f"{name}: missing image")
    ref = np.asarray(ref)
    test = np.asarray(test)
    if ref.shape != test.shape:
        raise ValueError(f"{name}: shapes differ, reference {ref.shape} vs test {test.shape}")
    return ref, test


def _check_mask(mask, shape, name: str):
    if mask is None:
        return None
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != tuple(shape[:2]):
        raise ValueError(f"{name}: mask shape {mask.shape} does not match image {shape[:2]}")
    return mask


def _sanitize(test: np.ndarray) -> np.ndarray:
    return np.where(np.isfinite(test), test, NONFINITE).astype(np.float64)


def _masked(x: np.ndarray, mask) -> np.ndarray:
    return x if mask is None else x[mask]


def rmse(image_true: np.ndarray, image_test: np.ndarray, *, mask: np.ndarray | None = None) -> float:
    """Root mean squared error on linear radiance (non-finite test pixels count as error 1e3);
    nan for an empty mask."""
    a, b = _check_pair(image_true, image_test, "rmse")
    mask = _check_mask(mask, a.shape, "rmse")
    d = _masked((a.astype(np.float64) - _sanitize(b)) ** 2, mask)
    return float(np.sqrt(np.mean(d))) if d.size else float("nan")


def psnr(image_true: np.ndarray, image_test: np.ndarray, *, peak: float = 1.0,
         mask: np.ndarray | None = None) -> float:
    """Peak signal-to-noise ratio in dB on linear radiance; inf for identical images."""
    e = rmse(image_true, image_test, mask=mask)
    if math.isnan(e):
        return e
    return float("inf") if e == 0 else float(20.0 * np.log10(peak / e))


def psnr_from_rmse(e: float, peak: float = 1.0) -> float:
    if math.isnan(e):
        return e
    return float("inf") if e == 0 else float(20.0 * math.log10(peak / e))


def relative_mse(image_true: np.ndarray, image_test: np.ndarray, *, eps: float = 1e-2,
                 mask: np.ndarray | None = None) -> float:
    """Mean of (test - ref)^2 / (ref^2 + eps) over pixels and channels (relMSE, as in the
    denoising literature); ``eps`` keeps black reference pixels finite."""
    a, b = _check_pair(image_true, image_test, "relative_mse")
    mask = _check_mask(mask, a.shape, "relative_mse")
    a = a.astype(np.float64)
    r = ((_sanitize(b) - a) ** 2) / (a * a + eps)
    r = _masked(r, mask)
    return float(np.mean(r)) if r.size else float("nan")


def pixel_errors(image_true: np.ndarray, image_test: np.ndarray, *, rel_floor: float = 1e-2
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel (absolute, relative) error maps (H, W): max over channels of |test - ref|, and
    that divided by max(max-channel |ref|, ``rel_floor``)."""
    a, b = _check_pair(image_true, image_test, "pixel_errors")
    a = a.astype(np.float64)
    d = np.abs(_sanitize(b) - a)
    if d.ndim == 3:
        d = d.max(axis=-1)
        mag = np.abs(a).max(axis=-1)
    else:
        mag = np.abs(a)
    return d, d / np.maximum(mag, rel_floor)


def max_error(image_true: np.ndarray, image_test: np.ndarray, *, mask: np.ndarray | None = None
              ) -> tuple[float, tuple[int, int] | None]:
    """(largest per-pixel absolute error, its pixel (x, y)) inside ``mask``; (nan, None) if empty."""
    d, _ = pixel_errors(image_true, image_test)
    mask = _check_mask(mask, d.shape, "max_error")
    if mask is not None:
        d = np.where(mask, d, -np.inf)
    if d.size == 0 or not np.isfinite(d).any():
        return float("nan"), None
    k = int(np.argmax(d))
    y, x = divmod(k, d.shape[1])
    return float(d[y, x]), (x, y)


def _srgb(rgb: np.ndarray) -> np.ndarray:
    """Linear -> sRGB in [0, 1] as float: the same operator as rastray.harness.images.tonemap (clip to
    [0, 1], NaN black, +inf white, sRGB OETF), without the 8-bit rounding."""
    from rastray.harness.images import linear_to_srgb

    return linear_to_srgb(rgb)


def ssim(image_true: np.ndarray, image_test: np.ndarray, *, tonemapped: bool = True,
         data_range: float | None = None, full: bool = False, **kwargs):
    """Structural similarity (scikit-image ``structural_similarity``).

    ``tonemapped`` (default) compares the sRGB tone-mapped images (what a viewer sees, range 1);
    otherwise the arrays as given with ``data_range`` (required for float input). Colour images
    (H, W, 3) use ``channel_axis=-1``. Extra keywords go to scikit-image (e.g.
    ``gaussian_weights``). With ``full`` returns (mean, map (H, W)); the map lets a region mean
    be taken."""
    from skimage.metrics import structural_similarity

    a, b = _check_pair(image_true, image_test, "ssim")
    if tonemapped:
        a, b, data_range = _srgb(a), _srgb(b), 1.0
    elif a.dtype.kind == "f" and data_range is None:
        raise ValueError("ssim: data_range is required for float images that are not tone-mapped")
    if min(a.shape[:2]) < 7:
        raise ValueError(f"ssim: images must be at least 7x7, got {a.shape[:2]}")
    kw = dict(data_range=data_range, **kwargs)
    if a.ndim == 3:
        kw["channel_axis"] = -1
    if full:
        m, smap = structural_similarity(a, b, full=True, **kw)
        if smap.ndim == 3:
            smap = smap.mean(axis=-1)
        return float(m), smap
    return float(structural_similarity(a, b, **kw))


def _flip_validate(a: np.ndarray, b: np.ndarray, mode: str) -> None:
    if mode not in ("ldr", "hdr"):
        raise ValueError(f"flip: mode must be 'ldr' or 'hdr', got {mode!r}")
    if a.ndim != 3 or a.shape[2] != 3 or a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"flip: expected (H, W, 3) images, got {a.shape}")


def flip(image_true: np.ndarray, image_test: np.ndarray, *, mode: str = "ldr", ppd: float | None = None,
         full: bool = False):
    """NVIDIA FLIP mean error (0 = identical, 1 = maximal) between linear radiance images.

    'ldr' tone-maps both with :func:`_srgb` (the report's operator) and runs LDR-FLIP on sRGB;
    'hdr' runs HDR-FLIP on linear radiance (negative and non-finite values are clamped first).
    flip-evaluator calls ``sys.exit`` on input it dislikes, so everything is validated here: an
    all-black reference has no HDR exposure range and yields nan. ``ppd`` (pixels per degree)
    defaults to FLIP's own (67.02: a 0.7 m viewing distance on a 4K 0.7 m wide monitor). With
    ``full`` returns
    (mean, error map (H, W))."""

    a, b = _check_pair(image_true, image_test, "flip")
    mode = str(mode).lower()
    _flip_validate(a, b, mode)
    if ppd is not None and not (isinstance(ppd, (int, float)) and ppd > 0 and math.isfinite(ppd)):
        raise ValueError(f"flip: ppd must be a positive number, got {ppd!r}")
    if mode == "ldr":
        return _flip_ldr_srgb(_srgb(a), _srgb(b), ppd=ppd, full=full)
    else:
        ra = np.ascontiguousarray(np.clip(np.nan_to_num(a, nan=0.0, posinf=NONFINITE), 0, None),
                                  dtype=np.float32)
        tb = np.ascontiguousarray(np.clip(np.nan_to_num(b, nan=NONFINITE, posinf=NONFINITE,
                                                        neginf=0.0), 0, None), dtype=np.float32)
        if not float(ra.max()) > 1e-12:  # flip's automatic exposure needs a non-black reference
            nan = float("nan")
            return (nan, np.full(a.shape[:2], nan, np.float32)) if full else nan
    return _flip_eval(ra, tb, mode, ppd, full)


def _flip_ldr_srgb(sa: np.ndarray, sb: np.ndarray, *, ppd=None, full: bool = False):
    """LDR-FLIP of two float sRGB images in [0, 1] (what :func:`flip` 'ldr' runs after tone
    mapping; the cell metrics tone-map once for FLIP and SSIM)."""
    return _flip_eval(np.ascontiguousarray(sa, dtype=np.float32), np.ascontiguousarray(sb, dtype=np.float32),
                      "ldr", ppd, full)


def _flip_eval(ra, tb, mode, ppd, full):
    import flip_evaluator

    emap, mean, _ = flip_evaluator.evaluate(ra, tb, mode.upper(), inputsRGB=(mode == "ldr"),
                                            applyMagma=False, computeMeanError=True,
                                            parameters={} if ppd is None else {"ppd": float(ppd)})
    emap = np.asarray(emap, dtype=np.float32).reshape(ra.shape[:2])
    return (float(mean), emap) if full else float(mean)


def prim_id_agreement(prim_true: np.ndarray, prim_test: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Share of pixels (inside ``mask``) whose primitive id equals the reference's."""
    a, b = _check_pair(prim_true, prim_test, "prim_id_agreement")
    eq = a == b
    if mask is not None:
        eq = eq[mask]
    return float(eq.mean()) if eq.size else float("nan")


def _both_hit(depth_true, depth_test, mask):
    a, b = _check_pair(depth_true, depth_test, "depth")
    both = np.isfinite(a) & np.isfinite(b) & (a > 0)
    if mask is not None:
        both &= mask
    return a, b, both


def _depth_maps(depth_true, depth_test):
    """(both hit (H, W) bool, |test - ref| float64, |test - ref| / ref): computed once per frame,
    then read per region."""
    a, b, both = _both_hit(depth_true, depth_test, None)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        absd = np.abs(b.astype(np.float64) - a)
        rel = absd / a
    return both, absd, rel


def _median_max(values: np.ndarray, both: np.ndarray, mask) -> tuple[float, float]:
    sel = both if mask is None else both & mask
    if not sel.any():
        return float("nan"), float("nan")
    r = values[sel]
    return float(np.median(r)), float(r.max())


def depth_rel_err(depth_true: np.ndarray, depth_test: np.ndarray, mask: np.ndarray | None = None
                  ) -> tuple[float, float]:
    """(median, max) relative depth error over pixels that both hit (finite depth)."""
    both, _, rel = _depth_maps(depth_true, depth_test)
    return _median_max(rel, both, mask)


def depth_abs_err(depth_true: np.ndarray, depth_test: np.ndarray, mask: np.ndarray | None = None
                  ) -> tuple[float, float]:
    """(median, max) absolute depth error (scene units) over pixels that both hit."""
    both, absd, _ = _depth_maps(depth_true, depth_test)
    return _median_max(absd, both, mask)


def _normal_angles(normal_true, normal_test) -> tuple[np.ndarray, np.ndarray]:
    """(pixels where both normals are non-zero, angle map in degrees (NaN elsewhere))."""
    a, b = _check_pair(normal_true, normal_test, "normal_angle_err")
    a = a.astype(np.float64)
    b = np.nan_to_num(b.astype(np.float64))
    la, lb = np.linalg.norm(a, axis=-1), np.linalg.norm(b, axis=-1)
    both = (la > 0.5) & (lb > 0)
    ang = np.full(la.shape, np.nan)
    c = np.einsum("ij,ij->i", a[both], b[both]) / (la[both] * lb[both])
    ang[both] = np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))
    return both, ang


def _mean_max(values: np.ndarray, both: np.ndarray, mask) -> tuple[float, float]:
    sel = both if mask is None else both & mask
    if not sel.any():
        return float("nan"), float("nan")
    v = values[sel]
    return float(v.mean()), float(v.max())


def normal_angle_err(normal_true: np.ndarray, normal_test: np.ndarray, mask: np.ndarray | None = None
                     ) -> tuple[float, float]:
    """(mean, max) angle in degrees between the normals over pixels where both are non-zero.
    Orientation counts: the Frame's normal is the geometry's, not flipped toward the viewer."""
    both, ang = _normal_angles(normal_true, normal_test)
    return _mean_max(ang, both, mask)


def z_test(ref_mean: np.ndarray, ref_var: np.ndarray, image_test: np.ndarray, *,
           test_var: np.ndarray | None = None, significance: float = 0.01,
           var_floor: float = 1e-8) -> tuple[np.ndarray, float]:
    """Per-pixel two-sided Z-test of ``image_test`` against a noisy reference mean.

    ``ref_var`` (and ``test_var``) are variances *of the mean* per pixel and channel. z =
    |test - ref| / sqrt(var_ref + var_test) (variance floored at ``var_floor``); p = 2 (1 - Phi(z)).
    As in Mitsuba's render tests the per-pixel level is Sidak-corrected for the number of
    pixel-channels n: alpha = 1 - (1 - significance)^(1/n), and a pixel-channel passes when
    p >= alpha. Returns (pass map (H, W) bool: every channel passes, alpha)."""
    a, b = _check_pair(ref_mean, image_test, "z_test")
    v = np.asarray(ref_var, dtype=np.float64)
    if v.shape != a.shape:
        raise ValueError(f"z_test: variance shape {v.shape} differs from the image {a.shape}")
    if test_var is not None:
        v = v + np.asarray(test_var, dtype=np.float64)
    v = np.maximum(np.nan_to_num(v, nan=var_floor), var_floor)
    z = np.abs(_sanitize(b) - a.astype(np.float64)) / np.sqrt(v)
    n = max(int(a.size), 1)
    alpha = 1.0 - (1.0 - significance) ** (1.0 / n)
    ok = z <= _z_critical(alpha)  # same as p = erfc(z / sqrt 2) >= alpha, without scipy
    if ok.ndim == 3:
        ok = ok.all(axis=-1)
    return ok, float(alpha)


def _z_critical(alpha: float) -> float:
    """z with erfc(z / sqrt(2)) = alpha (two-sided), by bisection on math.erfc."""
    lo, hi = 0.0, 40.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if math.erfc(mid / math.sqrt(2.0)) > alpha:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


ZTEST_PASS_SHARE = 0.9975

# The metric columns ``cell_metrics`` writes (each also as ``NAME@REGION``), with the reference
# each compares against, and the ones a gate computes from stored frames on demand. A gate rule
# naming a metric outside these (or the run's other numeric columns) is a thresholds error.
METRIC_REFERENCE = {
    **{m: "whitted" for m in ("rmse", "psnr", "rel_mse", "ssim", "flip", "max_abs_err")},
    **{m: "whitted_hi" for m in ("rmse_hi", "psnr_hi", "ref_alias_rmse")},
    **{m: "path" for m in ("path_rmse", "path_psnr", "path_rel_mse", "path_noise_rmse",
                           "path_ztest_pass", "path_ztest_ok", "path_ztest_alpha")},
    **{m: "visibility" for m in ("prim_id_agreement", "depth_rel_err", "depth_rel_err_max",
                                 "depth_abs_err", "depth_abs_err_max", "normal_angle_err",
                                 "normal_angle_err_max")},
}
FRAME_ONLY_METRICS = {"flip_hdr": "whitted"}   # computed by the gate from the frames (too slow per cell)
# The frame AOV a visibility metric needs: without it the renderer cannot be judged on it.
METRIC_AOV = {"prim_id_agreement": "prim_id", "depth_rel_err": "depth", "depth_rel_err_max": "depth",
              "depth_abs_err": "depth", "depth_abs_err_max": "depth", "normal_angle_err": "normal",
              "normal_angle_err_max": "normal"}
  # Mitsuba's render tests: 99.75 % of the pixels must pass


# ------------------------------------------------------------------------------ cell metrics
def _region_items(masks: dict):
    yield "", None
    for name, m in masks.items():
        yield f"@{name}", m


_POOL = None


def _pool():
    global _POOL
    if _POOL is None:
        from concurrent.futures import ThreadPoolExecutor

        _POOL = ThreadPoolExecutor(max_workers=1, thread_name_prefix="rastray-metrics")
    return _POOL


def _image_columns(out: dict, prefix: str, ref_rgb, rgb, masks: dict, *, with_perceptual: bool,
                   maps_out: dict | None = None) -> None:
    """rmse/psnr/rel_mse/max error (+ ssim, flip) whole and per region, keys prefixed."""
    a = np.asarray(ref_rgb, dtype=np.float64)
    b = _sanitize(np.asarray(rgb))
    sq = ((a - b) ** 2).mean(axis=-1)
    rel = (((a - b) ** 2) / (a * a + 1e-2)).mean(axis=-1)
    absd = np.abs(a - b).max(axis=-1)
    maps = {}
    if with_perceptual:
        # FLIP and SSIM release the GIL in their native code: FLIP runs on a second thread while
        # SSIM and the per-region columns run here (1.8x on 2 cores, measured at 512 px)
        _check_pair(ref_rgb, rgb, "flip")
        _flip_validate(a, b, "ldr")
        sa, sb = _srgb(ref_rgb), _srgb(rgb)  # one tone mapping for both (what each would do)
        fut = _pool().submit(_flip_ldr_srgb, sa, sb, full=True)
        try:
            if min(a.shape[:2]) >= 7:
                out[f"{prefix}ssim"], maps["ssim"] = ssim(sa, sb, tonemapped=False, data_range=1.0, full=True)
        finally:
            out[f"{prefix}flip"], maps["flip"] = fut.result()
        if maps_out is not None:
            maps_out.update(maps)
    for suffix, m in _region_items(masks):
        if m is not None and not m.any():
            continue  # empty region: no columns (px@region says 0)
        s = sq if m is None else sq[m]
        e = float(np.sqrt(s.mean()))
        if suffix:
            out[f"{prefix}rmse{suffix}"] = e
        else:
            out[f"{prefix}rmse"] = e
        out[f"{prefix}psnr{suffix}"] = psnr_from_rmse(e)
        out[f"{prefix}rel_mse{suffix}"] = float((rel if m is None else rel[m]).mean())
        d = absd if m is None else np.where(m, absd, -np.inf)
        k = int(np.argmax(d))
        y, x = divmod(k, d.shape[1])
        out[f"{prefix}max_abs_err{suffix}"] = float(d[y, x])
        out[f"{prefix}max_err_px{suffix}"] = f"{x},{y}"
        if suffix:
            for name, mp in maps.items():
                out[f"{prefix}{name}{suffix}"] = float(mp[m].mean())


def cell_metrics(refs: dict, frame, scene=None, *, regions=None, maps_out: dict | None = None) -> dict:
    """Metric columns of one cell. ``refs`` maps a reference name ('visibility', 'whitted',
    'whitted_hi', 'path') to a ``Reference`` of the reference provider; ``frame`` is the cell's
    ``rastray.impls.base.Frame``. Keys absent from ``refs`` produce no columns.

    Cost at 256x256 (measured): LDR-FLIP 0.06 s, SSIM 0.03 s, regions 0.03 s (once per scene),
    the rest < 0.02 s. HDR-FLIP runs one LDR-FLIP per exposure (22 on a dark image: 1.2 s), so
    it is not a column: ``rastray.harness.gates`` computes ``flip_hdr`` from the frames when a rule asks.

    Columns: against 'whitted' ``rmse psnr rel_mse ssim flip max_abs_err max_err_px``
    (``x,y``) and per region ``rmse@R psnr@R rel_mse@R max_abs_err@R ssim@R flip@R``; region sizes
    ``px@R``; against 'visibility' ``prim_id_agreement depth_abs_err(_max) depth_rel_err(_max)
    normal_angle_err(_max)`` (+ ``@R``); against 'whitted_hi' ``rmse_hi psnr_hi`` and the
    reference's own aliasing floor ``ref_alias_rmse`` (whitted vs whitted_hi); against 'path'
    ``path_rmse path_psnr path_rel_mse`` beside the reference's noise floor ``path_noise_rmse``
    (RMS standard error of its mean) and the Z-test ``path_ztest_pass`` (share of pixels) and
    ``path_ztest_ok`` (1 when >= 99.75 %), each also per region. ``regions``: the scene's
    (masks, notes) as the run stored them (``RunDir.regions``); computed here when None.
    ``maps_out``: a dict that receives the per-pixel maps against 'whitted' (``flip``, ``ssim``:
    float (H, W)), which the run stores with the frame so that gates and reports take any region's
    mean without computing FLIP or SSIM again (metrics once per frame)."""
    from rastray.harness.regions import REGIONS, cached_region_masks

    out: dict = {}
    vis = refs.get("visibility")
    img_ref = refs.get("whitted")
    region_src = vis if vis is not None else img_ref
    masks: dict = {}
    if region_src is not None:
        masks, notes = regions if regions is not None else cached_region_masks(region_src.frame, scene)
        for r in REGIONS:
            if r in masks:
                out[f"px@{r}"] = int(masks[r].sum())
        if notes:
            out["region_notes"] = "; ".join(f"{k}: {v}" for k, v in sorted(notes.items()))
    rgb = frame.rgb
    if img_ref is not None and rgb is not None and img_ref.frame.rgb is not None:
        _image_columns(out, "", img_ref.frame.rgb, rgb, masks, with_perceptual=True, maps_out=maps_out)
        out["noise_floor_rmse"] = 0.0  # the Whitted reference is deterministic
    hi = refs.get("whitted_hi")
    if hi is not None and rgb is not None and hi.frame.rgb is not None:
        out["rmse_hi"] = rmse(hi.frame.rgb, rgb)
        out["psnr_hi"] = psnr_from_rmse(out["rmse_hi"])
        if img_ref is not None and img_ref.frame.rgb is not None:
            out["ref_alias_rmse"] = rmse(hi.frame.rgb, img_ref.frame.rgb)
    path = refs.get("path")
    if path is not None and rgb is not None and path.frame.rgb is not None:
        sub: dict = {}
        _image_columns(sub, "path_", path.frame.rgb, rgb, masks, with_perceptual=False)
        out.update({k: v for k, v in sub.items() if not k.startswith("path_max_")})
        var = getattr(path, "variance", None)
        if var is not None:
            var = np.asarray(var, dtype=np.float64)
            if var.ndim == 2:
                var = np.repeat(var[..., None], 3, axis=-1)
            vmean = var.mean(axis=-1)
            ok, alpha = z_test(path.frame.rgb, var, rgb)
            out["path_ztest_alpha"] = alpha
            for suffix, m in _region_items(masks):
                if m is not None and not m.any():
                    continue
                out[f"path_noise_rmse{suffix}"] = float(np.sqrt(vmean.mean() if m is None else vmean[m].mean()))
                share = float(ok.mean() if m is None else ok[m].mean())
                out[f"path_ztest_pass{suffix}"] = share
            out["path_ztest_ok"] = int(out["path_ztest_pass"] >= ZTEST_PASS_SHARE)
    if vis is not None:
        vf = vis.frame
        # each error map once per frame, then its statistics per region
        has_prim = frame.prim_id is not None and vf.prim_id is not None
        has_depth = frame.depth is not None and vf.depth is not None
        has_normal = frame.normal is not None and vf.normal is not None
        if has_prim:
            pa, pb = _check_pair(vf.prim_id, frame.prim_id, "prim_id_agreement")
            eq = pa == pb
        if has_depth:
            dboth, dabs, drel = _depth_maps(vf.depth, frame.depth)
        if has_normal:
            nboth, ang = _normal_angles(vf.normal, frame.normal)
        for suffix, m in _region_items({k: v for k, v in masks.items() if k != "background"}):
            if m is not None and not m.any():
                continue
            if has_prim:
                e = eq if m is None else eq[m]
                out[f"prim_id_agreement{suffix}"] = float(e.mean()) if e.size else float("nan")
            if has_depth:
                out[f"depth_rel_err{suffix}"], out[f"depth_rel_err_max{suffix}"] = _median_max(drel, dboth, m)
                out[f"depth_abs_err{suffix}"], out[f"depth_abs_err_max{suffix}"] = _median_max(dabs, dboth, m)
            if has_normal:
                out[f"normal_angle_err{suffix}"], out[f"normal_angle_err_max{suffix}"] = _mean_max(ang, nboth, m)
    return out
