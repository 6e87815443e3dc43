"""When a reference can be trusted: the self-check every reference carries (DESIGN.md).

Mitsuba's variants are float32. References render *camera-relative* (the scene shifted by -eye
in float64 on the host, so the eye sits at the origin and float32 spends its precision where the
camera looks). Each reference also records how the same scene would have fared in absolute
coordinates, and whether the camera-relative frame is itself stable:

``abs_agreement``    fraction of pixels whose prim id agrees between the absolute and the
                     camera-relative render. Low means "beyond float32 in absolute coordinates:
                     a renderer working in absolute float32 fails here, as Mitsuba did". It does
                     not make the reference untrusted.
``abs_psnr``         whitted only (JIT variants, where it is cheap): PSNR (peak 1) of the absolute
                     render against the camera-relative one; None elsewhere.
``shift_agreement``  prim-id agreement between the reference and a re-render with the
                     frame moved by an extra shift as large as the coordinates it already holds
                     (``shift_fraction`` x the median distance of the visible hits from the
                     frame's origin, along a fixed skew direction). In exact arithmetic nothing
                     changes; in float32 the shifted render's error is about twice the
                     reference's, so agreement bounds the reference's own error. (A *tiny* shift
                     does not: float32 error that depends on the magnitude of the coordinates
                     barely changes under it; measured, a sphere 1e7 in front of the eye kept
                     141 dB under a 1e-3 shift while 21 dB from a float64 raytracer.)
``shift_psnr``       whitted (JIT variants): PSNR of that shifted re-render's radiance against
                     the reference; None elsewhere. Measured: 75-120 dB on ordinary and telephoto
                     scenes, 39.6 dB with the eye 1e6 from the sphere it looks at (the
                     reference 41.7 dB from a float64 raytracer), 18.6 dB at 1e7 (21.4 dB).
``path_rse``         path only: relative standard error of the image, sqrt(mean variance of the
                     mean) / mean radiance.

A reference is **untrusted** (``trusted`` False, ``untrusted_reason`` one line) when any of:

* its radiance, depth or normals hold non-finite values (a miss has depth ``inf``: allowed);
* ``shift_agreement < min_shift_agreement`` or ``shift_psnr < min_shift_psnr``: the
  camera-relative frame is unstable;
* path mode: no variance estimate (one batch), or ``path_rse > max_path_rse``. A path
  reference's role is to show what the Whitted model leaves out, judged with its variance
  (z-tests); beyond a quarter of the mean signal the noise, not the physics, is what it shows.
  Measured (16 px mixed scene: mirror, Phong, checker): 0.76 at 4 spp, 0.39 at 16, 0.19 at
  64, 0.085 at 256; a lit diffuse plane 0.004 at 256 spp.

The gate treats an untrusted reference as unusable input: its cells neither pass nor fail.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

SHIFT_DIRECTION = np.array([0.48, -0.6, 0.64]) / np.linalg.norm([0.48, -0.6, 0.64])


@dataclass(frozen=True)
class TrustPolicy:
    """Thresholds of the reference self-check.

    ===================  =====  =======  ========================================================
    field                type   default  what it decides
    ===================  =====  =======  ========================================================
    min_shift_agreement  float  0.99     prim-id agreement under the extra shift below which
                                         the camera-relative frame is unstable (untrusted); edge
                                         pixels may flip, whole regions may not
    min_shift_psnr       float  36.0     whitted: PSNR (peak 1) of the shifted re-render against
                                         the reference below which it is untrusted. The shifted
                                         frame's coordinates are ~2x the reference's, so its
                                         error dominates: the reference itself is then good to
                                         ~40 dB, well clear of a 28-34 dB gate
    shift_fraction       float  1.0      the extra shift, as a fraction of the median distance
                                         of the visible hits from the frame's origin
    shift_radiance       bool   True     whitted (JIT variants): re-render radiance, not only
                                         visibility, under the shift (one more whitted render)
    max_path_rse         float  0.25     largest relative standard error of a path reference
    abs_psnr             bool   True     also render whitted in absolute coordinates (doubles a
                                         whitted reference's cost; JIT variants only)
    ===================  =====  =======  ========================================================
    """

    min_shift_agreement: float = 0.99
    min_shift_psnr: float = 36.0
    shift_fraction: float = 1.0
    shift_radiance: bool = True
    max_path_rse: float = 0.25
    abs_psnr: bool = True


POLICY = TrustPolicy()


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    """PSNR in dB with peak 1.0 (the project's one definition); inf for identical images."""
    d = np.asarray(a, np.float64) - np.asarray(b, np.float64)
    d = np.where(np.isfinite(d), d, 1e3)
    mse = float(np.mean(d * d))
    return math.inf if mse == 0 else 10.0 * math.log10(1.0 / mse)


def agreement(a: np.ndarray, b: np.ndarray) -> float:
    """Fraction of pixels whose prim ids agree."""
    return float(np.mean(np.asarray(a) == np.asarray(b)))


def shift_vector(depth: np.ndarray, camera, fraction: float) -> np.ndarray:
    """The extra shift of the stability check (float64 (3,)): ``fraction`` x the median distance
    from the frame's origin of the visible hit points (the coordinates float32 holds), along a
    fixed skew direction."""
    eye, d = camera.rays(1)
    d = d[:, :, 0]
    hit = np.isfinite(depth)
    if not hit.any():
        return SHIFT_DIRECTION * fraction
    t = depth[hit] / (d[hit] @ camera.basis()[0])
    p = eye + d[hit] * t[:, None]
    return SHIFT_DIRECTION * fraction * max(float(np.median(np.linalg.norm(p, axis=1))), 1e-6)


def nonfinite(frame) -> str:
    """'' when every value is finite (depth inf on a miss allowed), else what is not."""
    bad = []
    if frame.rgb is not None and not np.isfinite(frame.rgb).all():
        bad.append(f"radiance in {int((~np.isfinite(frame.rgb).all(-1)).sum())} px")
    if frame.depth is not None and (np.isnan(frame.depth).any() or np.isneginf(frame.depth).any()):
        bad.append(f"depth in {int((np.isnan(frame.depth) | np.isneginf(frame.depth)).sum())} px")
    if frame.normal is not None and not np.isfinite(frame.normal).all():
        bad.append(f"normal in {int((~np.isfinite(frame.normal).all(-1)).sum())} px")
    return ", ".join(bad)


def path_rse(rgb: np.ndarray, variance: np.ndarray | None) -> float:
    """sqrt(mean variance of the mean) / mean radiance; nan without a variance; 0 for black."""
    if variance is None:
        return math.nan
    noise = math.sqrt(max(float(np.mean(variance)), 0.0))
    mean = float(np.mean(rgb))
    if mean <= 0.0:
        return 0.0 if noise == 0.0 else math.inf
    return noise / mean


def verdict(meta: dict, frame, policy: TrustPolicy = POLICY) -> tuple[bool, str]:
    """(trusted, one-line reason) from the self-check figures in ``meta`` and the frame."""
    reasons = []
    bad = nonfinite(frame)
    if bad:
        reasons.append(f"non-finite values ({bad})")
    sa = meta.get("shift_agreement")
    if sa is not None and sa < policy.min_shift_agreement:
        reasons.append(f"camera-relative frame unstable: prim ids agree on {sa:.4f} of pixels "
                       f"under an extra shift of the frame (need >= {policy.min_shift_agreement})")
    sp = meta.get("shift_psnr")
    if sp is not None and sp < policy.min_shift_psnr:
        reasons.append(f"camera-relative frame unstable: radiance under an extra shift of the frame is "
                       f"{sp:.1f} dB from the reference (need >= {policy.min_shift_psnr} dB)")
    if meta.get("mode") == "path":
        rse = meta.get("path_rse")
        if rse is None or math.isnan(rse):
            reasons.append("path noise unknown (one batch: no variance estimate)")
        elif rse > policy.max_path_rse:
            reasons.append(f"path noise too high: relative standard error {rse:.3g} > "
                           f"{policy.max_path_rse} (render more samples)")
    return (not reasons), "; ".join(reasons)
