"""Reference renders from Mitsuba 3: ``visibility``, ``whitted`` and ``path`` (DESIGN.md).

* **visibility**: ``scene.ray_intersect`` on the pixel-centre rays -> depth (view-space z),
  shading normal (``si.sh_frame.n``, not flipped), global prim id, uv. ``rgb`` is None.
* **whitted**: the shared Whitted model (impls contract) built from Mitsuba's primitives: primary
  hit, every delta emitter's ``sample_direction`` with a shadow ray (``spawn_ray_to`` +
  ``ray_test``, any shape blocks), ``bsdf.eval`` through the ``twosided`` wrappers (``eval``
  includes the cosine), mirror bounces from the conductor's ``sample`` up to ``max_depth`` (a ray
  that would need more returns 0); an unlit scene shows ``eval_diffuse_reflectance``. Rays go
  through exactly our sample positions (made in float64 from ``Camera.rays``, starting on the
  sensor's near plane: samples.py); rgb is the plain mean over the shared ``spp`` samples; AOVs
  come from the pixel-centre ray.
  Deterministic: no random numbers are drawn.
* **path**: Mitsuba's ``path`` integrator, ``mi.render`` in ``batches`` independent batches
  (seeds ``(seed * 1000 + b) * 1000 + pass``; a batch is split into passes of at most
  ``MAX_LANES`` samples) on Mitsuba's own (independent, uniform) sample positions with a box
  filter. Returns the mean and the per-pixel variance *of that mean* (sample variance of the batch
  means / batches). Mitsuba's ``max_depth`` counts path vertices, so ours (mirror bounces) maps to
  ``max_depth + 2`` (k bounces, then the lit surface and its light); ``meta['mitsuba_max_depth']``
  records it. AOVs as in visibility. An unlit scene is black here (nothing emits).

**Frame.** Mitsuba's variants are float32, so every mode renders *camera-relative*: the scene
(camera, meshes, spheres, lights) is shifted on the host in float64 by -eye (by -the nearest
point of the scene's box when the camera is far outside it) before Mitsuba sees it
(:func:`framed`). Depth, normals, prim ids, uv and radiance are invariant under the shift.
``meta['frame']`` and ``meta['frame_offset']`` record it; ``frame="absolute"`` renders where the
scene is (for measurements). **Self-check** (trust.py): ``meta['abs_agreement']``,
``abs_psnr``, ``shift_agreement``, ``shift_psnr``, ``path_rse``, ``self_check_s``, and the
verdict ``meta['trusted']`` / ``meta['untrusted_reason']``.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from rastray.impls.base import Frame

from . import _mi, trust
from .convert import Built, build
from .identity import FRAME, identity
from .samples import film_positions, primary_rays  # noqa: F401  (film_positions: re-exported)
from .scalar import visibility_scalar, whitted_scalar

MODES = ("visibility", "whitted", "path")
FRAMES = ("camera_relative", "absolute")
DEFAULT_MAX_DEPTH = 16  # mirror bounces: the one default (the provider's, the renderer's)
PATH_BATCHES = 8
MAX_LANES = 1 << 19  # rays (whitted) or samples (path) per Dr.Jit launch: bounds memory


@dataclass
class Reference:
    mode: str
    spp: int
    frame: Frame
    uv: np.ndarray | None = None          # (H, W, 2) float32 at the pixel centre
    variance: np.ndarray | None = None    # (H, W, 3) float32, variance of the mean (path only)
    meta: dict = field(default_factory=dict)


def reference_identity() -> dict:
    """Alias of ``PROVIDER.identity()`` (identity.py)."""
    return identity()


# ------------------------------------------------------------------ rays

def sample_rays(built: Built, camera, spp: int, lo: int = 0, hi: int | None = None):
    """Mitsuba rays through exactly our sample positions ``[lo:hi]`` (one wide Dr.Jit array),
    made in float64 (samples.primary_rays) and starting on the near plane."""
    return mi_rays(*primary_rays(camera, spp, built.near, lo, hi))


def mi_rays(o: np.ndarray, d: np.ndarray):
    """A wide Mitsuba ray from float64 (n, 3) origins and directions (rounded once to float32)."""
    mi, dr = _mi.load()

    def vec(a, cls):
        return cls(*[mi.Float(np.ascontiguousarray(a[:, i], dtype=np.float32)) for i in range(3)])

    return mi.Ray3f(vec(o, mi.Point3f), vec(d, mi.Vector3f))


def ray_arrays(ray) -> tuple[np.ndarray, np.ndarray]:
    """float64 (n, 3) origins and directions of a Dr.Jit ray."""
    return (np.asarray(ray.o, dtype=np.float64).T.copy(),
            np.asarray(ray.d, dtype=np.float64).T.copy())


# ------------------------------------------------------------------ visibility
def _aovs(built: Built, ray, si, camera) -> tuple[Frame, np.ndarray]:
    mi, dr = _mi.load()
    h, w = camera.height, camera.width
    valid = np.asarray(si.is_valid(), dtype=bool)
    o, d = ray_arrays(ray)
    t = np.asarray(si.t, dtype=np.float64)
    # Mitsuba starts camera rays on the near plane: measure t from the eye
    t_eye = np.where(valid, t, 0.0) + np.linalg.norm(o - built.eye, axis=1)
    depth = np.where(valid, t_eye * (d @ built.forward), np.inf).astype(np.float32)
    normal = np.where(valid[:, None], np.asarray(si.sh_frame.n, dtype=np.float64).T, 0.0)
    uv = np.where(valid[:, None], np.asarray(si.uv, dtype=np.float64).T, 0.0)
    shape = np.asarray(dr.reinterpret_array(mi.UInt32, si.shape), dtype=np.int64)
    prim = np.asarray(si.prim_index, dtype=np.int64)
    pid = np.full(len(valid), -1, dtype=np.int64)
    for i, sid in enumerate(built.shape_ids):
        m = valid & (shape == sid)
        pid[m] = built.prim_offsets[i] + prim[m]
    frame = Frame(rgb=None, depth=depth.reshape(h, w),
                  normal=normal.astype(np.float32).reshape(h, w, 3),
                  prim_id=pid.astype(np.int32).reshape(h, w))
    return frame, uv.astype(np.float32).reshape(h, w, 2)


def visibility(built: Built, camera) -> tuple[Frame, np.ndarray]:
    """Frame (rgb None) and uv from the pixel-centre rays."""
    if not _mi.is_vectorized():
        return visibility_scalar(built, camera)
    ray = sample_rays(built, camera, 1)
    si = built.mi_scene.ray_intersect(ray)
    return _aovs(built, ray, si, camera)


# ------------------------------------------------------------------ whitted
def trace_whitted(built: Built, ray, max_depth: int, lit: bool):
    """Radiance (Color3f) of each ray under the shared Whitted model, and the primary hit."""
    mi, dr = _mi.load()
    ms = built.mi_scene
    ctx = mi.BSDFContext()
    emitters = list(ms.emitters())
    n = dr.width(ray.o)
    L = dr.zeros(mi.Color3f, n)
    beta = dr.full(mi.Color3f, 1.0, n)
    active = dr.full(mi.Bool, True, n)
    half = dr.full(mi.Point2f, 0.5, n)
    si0 = None
    for depth in range(max_depth + 1):
        si = ms.ray_intersect(ray, active)
        if si0 is None:
            si0 = si
        hit = active & si.is_valid()
        bsdf = si.bsdf(ray)
        delta = mi.has_flag(bsdf.flags(), mi.BSDFFlags.Delta)
        shade = hit & ~delta
        if lit:
            for em in emitters:
                ds, spec = em.sample_direction(si, half, shade)
                vis = shade & ~ms.ray_test(si.spawn_ray_to(ds.p), shade)
                f = bsdf.eval(ctx, si, si.to_local(ds.d), vis)
                L += dr.select(vis, beta * f * spec, 0.0)
        else:
            L += dr.select(shade, beta * bsdf.eval_diffuse_reflectance(si, shade), 0.0)
        mirror = hit & delta
        if depth == max_depth:
            break
        bs, weight = bsdf.sample(ctx, si, dr.full(mi.Float, 0.5, n), half, mirror)
        beta = dr.select(mirror, beta * weight, 0.0)
        ray = si.spawn_ray(si.to_world(bs.wo))
        active = mirror & ((beta.x > 0.0) | (beta.y > 0.0) | (beta.z > 0.0))
        dr.eval(L, beta, ray, active)
        if not dr.any(active):
            break
    dr.eval(L)
    return L, si0


def whitted(built: Built, scene, spp: int, max_depth: int):
    """(Frame with rgb and AOVs, uv)."""
    if not _mi.is_vectorized():
        return whitted_scalar(built, scene, spp, max_depth)
    cam = scene.camera
    total = cam.width * cam.height * spp
    step = max(1, MAX_LANES // spp) * spp  # whole pixels per chunk
    o, d = primary_rays(cam, spp, built.near)  # once: the chunks slice it
    parts = []
    for lo in range(0, total, step):
        ray = mi_rays(o[lo:lo + step], d[lo:lo + step])
        L, si0 = trace_whitted(built, ray, max_depth, bool(scene.lights))
        parts.append(np.asarray(L, dtype=np.float64).T)
    rgb = np.concatenate(parts).reshape(cam.height, cam.width, spp, 3).mean(axis=2)
    if spp == 1 and len(parts) == 1:
        frame, uv = _aovs(built, ray, si0, cam)
    else:
        frame, uv = visibility(built, cam)
    frame.rgb = rgb.astype(np.float32)
    return frame, uv


# ------------------------------------------------------------------ path
def path_integrator(max_depth: int) -> dict:
    return {"type": "path", "max_depth": -1 if max_depth < 0 else int(max_depth) + 2}


def path_batches(spp: int, batches: int = PATH_BATCHES) -> tuple[int, int]:
    """(batches, spp per batch) with batches * per >= spp."""
    b = max(1, min(batches, spp))
    return b, math.ceil(spp / b)


def path(built: Built, scene, spp: int, seed: int, batches: int = PATH_BATCHES):
    """(mean rgb (H,W,3) float32, variance of the mean or None, total spp)."""
    mi, dr = _mi.load()
    nb, per = path_batches(spp, batches)
    cam = scene.camera
    per_pass = max(1, MAX_LANES // (cam.width * cam.height))
    imgs = []
    for b in range(nb):
        acc, done, j = 0.0, 0, 0
        while done < per:  # a batch in passes of at most MAX_LANES samples
            k = min(per_pass, per - done)
            img = mi.render(built.mi_scene, spp=k, seed=(seed * 1000 + b) * 1000 + j)
            acc = acc + np.asarray(img, dtype=np.float64)[..., :3] * k
            done, j = done + k, j + 1
        imgs.append(acc / per)
    stack = np.stack(imgs)
    mean = stack.mean(axis=0)
    var = stack.var(axis=0, ddof=1) / nb if nb > 1 else None
    return mean.astype(np.float32), None if var is None else var.astype(np.float32), nb * per


# ------------------------------------------------------------------ frames
def frame_origin(scene) -> np.ndarray:
    """Where the camera-relative frame puts its origin: the eye, or, for a camera far outside
    the scene's box (a telephoto view), the point of the box nearest the eye, so that the
    geometry the camera sees has small coordinates (measured on a lit scene 1e4 in front of a
    telephoto camera: 25 dB with the origin at the eye, 60+ dB at the box)."""
    eye = np.asarray(scene.camera.eye, dtype=np.float64)
    lo, hi = scene.bounds()
    return np.clip(eye, lo, hi) if float(np.linalg.norm(np.clip(eye, lo, hi) - eye)) > float(
        np.linalg.norm(hi - lo)) else eye


def framed(scene, frame: str = FRAME, extra=None):
    """(the scene as Mitsuba sees it, the offset applied): ``camera_relative`` shifts everything
    by -eye in float64 on the host (then float32 holds what the camera sees, wherever the scene
    is); ``absolute`` leaves it where it is (what a float32 renderer in world space sees).
    ``extra`` adds a further shift (the self-check's). Depth, normals, prim ids, uv and radiance
    are invariant under the shift."""
    if frame not in FRAMES:
        raise ValueError(f"frame must be one of {FRAMES}, got {frame!r}")
    off = np.zeros(3) if frame == "absolute" else -frame_origin(scene)
    if extra is not None:
        off = off + np.asarray(extra, dtype=np.float64)
    return (scene.translated(off) if off.any() else scene), off


def self_check(scene, work, frame_name: str, mode: str, spp: int, max_depth: int, frame: Frame,
               variance, policy: trust.TrustPolicy = trust.POLICY) -> dict:
    """The self-check figures of a reference (trust.py says what each means)."""
    t0 = time.perf_counter()
    out: dict = {"abs_psnr": None}
    if frame_name == "absolute":
        out["abs_agreement"] = 1.0
    else:
        absb = build(scene)
        if mode == "whitted" and policy.abs_psnr and _mi.is_vectorized():
            af, _ = whitted(absb, scene, spp, max_depth)
            out["abs_psnr"] = trust.psnr(frame.rgb, af.rgb)
        else:
            af, _ = visibility(absb, scene.camera)
        out["abs_agreement"] = trust.agreement(af.prim_id, frame.prim_id)
    delta = trust.shift_vector(frame.depth, work.camera, policy.shift_fraction)
    shifted = work.translated(delta)
    out["shift_psnr"] = None
    if mode == "whitted" and policy.shift_radiance and _mi.is_vectorized():
        sf, _ = whitted(build(shifted), shifted, spp, max_depth)
        out["shift_psnr"] = trust.psnr(frame.rgb, sf.rgb)
    else:
        sf, _ = visibility(build(shifted), shifted.camera)
    out["shift_agreement"] = trust.agreement(sf.prim_id, frame.prim_id)
    out["shift"] = [float(x) for x in delta]
    if mode == "path":
        rse = trust.path_rse(frame.rgb, variance)
        out["path_rse"] = None if math.isnan(rse) else rse
    out["self_check_s"] = time.perf_counter() - t0
    return out


# ------------------------------------------------------------------ entry point
def render_reference(scene, mode: str, spp: int = 1, *, max_depth: int | None = None,
                     seed: int = 0, frame: str = FRAME, check: bool = True) -> Reference:
    """Render the reference of ``scene`` in ``mode`` (see the module docstring).

    ``max_depth`` None is ``DEFAULT_MAX_DEPTH``. ``frame`` is ``camera_relative`` (references)
    or ``absolute`` (what Mitsuba in world space gives; for measurements). ``check`` runs the
    self-check (trust.py) and sets ``meta['trusted']`` / ``meta['untrusted_reason']``.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    max_depth = DEFAULT_MAX_DEPTH if max_depth is None else int(max_depth)
    if max_depth < 0:
        raise ValueError(f"max_depth must be >= 0, got {max_depth}")
    if mode == "visibility":
        spp = 1
    if mode != "path":
        n = math.isqrt(spp) if spp >= 1 else 0
        if n * n != spp:
            raise ValueError(f"spp must be a perfect square for {mode}, got {spp}")
    elif spp < 1:
        raise ValueError(f"spp must be >= 1, got {spp}")
    t0 = time.perf_counter()
    work, off = framed(scene, frame)
    integ = path_integrator(max_depth) if mode == "path" else None
    built = build(work, integrator=integ)
    meta = {**identity(), "frame": frame, "frame_offset": [float(x) for x in off],
            "scene_key": scene.key, "max_depth": max_depth, "mode": mode}
    variance = None
    if mode == "visibility":
        fr, uv = visibility(built, work.camera)
    elif mode == "whitted":
        fr, uv = whitted(built, work, spp, max_depth)
    else:
        rgb, variance, total = path(built, work, spp, seed)
        fr, uv = visibility(built, work.camera)
        fr.rgb = rgb
        meta.update(seed=int(seed), batches=path_batches(spp)[0], spp_total=int(total),
                    mitsuba_max_depth=path_integrator(max_depth)["max_depth"],
                    sample_positions="mitsuba independent sampler, box filter")
        spp = total
    meta["time_s"] = time.perf_counter() - t0
    fr.check(scene.camera.width, scene.camera.height)
    if check:
        meta.update(self_check(scene, work, frame, mode, spp if mode != "path" else 1, max_depth,
                               fr, variance))
    if mode == "path":
        meta.setdefault("path_rse", None if variance is None else
                        trust.path_rse(fr.rgb, variance))
    ok, why = trust.verdict(meta, fr)
    meta.update(trusted=ok, untrusted_reason=why)
    return Reference(mode=mode, spp=int(spp), frame=fr, uv=uv, variance=variance, meta=meta)
