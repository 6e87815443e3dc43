"""Reference renders from Mitsuba 3: ``visibility``, ``whitted`` and ``path`` (DESIGN.md).

* **visibility**: ``scene.ray_intersect`` on the pixel-centre rays -> depth (view-space z),
  shading normal (``si.sh_frame.n``, not flipped), global prim id, uv. ``rgb`` is None.
* **whitted**: the shared Whitted model (impls contract) built from Mitsuba's primitives: primary
  hit, every delta emitter's ``sample_direction`` with a shadow ray (``spawn_ray_to`` +
  ``ray_test``, any shape blocks), ``bsdf.eval`` through the ``twosided`` wrappers (``eval``
  includes the cosine), mirror bounces from the conductor's ``sample`` up to ``max_depth`` (a ray
  that would need more returns 0); an unlit scene shows ``eval_diffuse_reflectance``. Rays go
  through exactly our sample positions (``sensor.sample_ray`` at ``(sx/W, sy/H)``); rgb is the
  plain mean over the shared ``spp`` samples; AOVs come from the pixel-centre ray.
  Deterministic: no random numbers are drawn.
* **path**: Mitsuba's ``path`` integrator, ``mi.render`` in ``batches`` independent batches
  (seeds ``(seed * 1000 + b) * 1000 + pass``; a batch is split into passes of at most
  ``MAX_LANES`` samples) on Mitsuba's own (independent, uniform) sample positions with a box
  filter. Returns the mean and the per-pixel variance *of that mean* (sample variance of the batch
  means / batches). Mitsuba's ``max_depth`` counts path vertices, so ours (mirror bounces) maps to
  ``max_depth + 2`` (k bounces, then the lit surface and its light); ``meta['mitsuba_max_depth']``
  records it. AOVs as in visibility. An unlit scene is black here (nothing emits).
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rastray.impls.base import Frame

from . import _mi
from .convert import Built, build

MODES = ("visibility", "whitted", "path")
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
    """What a cached reference depends on besides the scene and mode: Mitsuba and its variant."""
    return {"renderer": "mitsuba_reference", "mitsuba": _mi.version(), "variant": _mi.variant(),
            "format": 1}


# ------------------------------------------------------------------ rays
def film_positions(camera, spp: int) -> np.ndarray:
    """(H*W*spp, 2) film positions in [0, 1]^2 of our shared samples, pixel-major."""
    pos = camera.sample_positions(spp).reshape(-1, 2)
    return np.stack([pos[:, 0] / camera.width, pos[:, 1] / camera.height], axis=1)


def sample_rays(built: Built, camera, spp: int, lo: int = 0, hi: int | None = None):
    """Mitsuba rays through exactly our sample positions ``[lo:hi]`` (one wide Dr.Jit array)."""
    mi, dr = _mi.load()
    fp = film_positions(camera, spp)[lo:hi]
    n = len(fp)
    film = mi.Point2f(mi.Float(fp[:, 0].astype(np.float32)), mi.Float(fp[:, 1].astype(np.float32)))
    ray, _ = built.sensor.sample_ray(dr.zeros(mi.Float, n), dr.full(mi.Float, 0.5, n), film,
                                     dr.full(mi.Point2f, 0.5, n))
    return ray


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
        from .scalar import visibility_scalar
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
        from .scalar import whitted_scalar
        return whitted_scalar(built, scene, spp, max_depth)
    cam = scene.camera
    total = cam.width * cam.height * spp
    step = max(1, MAX_LANES // spp) * spp  # whole pixels per chunk
    parts = []
    for lo in range(0, total, step):
        ray = sample_rays(built, cam, spp, lo, min(total, lo + step))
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


# ------------------------------------------------------------------ entry point
def render_reference(scene, mode: str, spp: int = 1, *, max_depth: int = 16,
                     seed: int = 0) -> Reference:
    """Render the reference of ``scene`` in ``mode`` (see the module docstring)."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    if mode == "visibility":
        spp = 1
    if mode != "path":
        n = math.isqrt(spp) if spp >= 1 else 0
        if n * n != spp:
            raise ValueError(f"spp must be a perfect square for {mode}, got {spp}")
    elif spp < 1:
        raise ValueError(f"spp must be >= 1, got {spp}")
    t0 = time.perf_counter()
    integ = path_integrator(max_depth) if mode == "path" else None
    built = build(scene, integrator=integ)
    meta = {**reference_identity(), "max_depth": int(max_depth), "mode": mode}
    variance = None
    if mode == "visibility":
        frame, uv = visibility(built, scene.camera)
    elif mode == "whitted":
        frame, uv = whitted(built, scene, spp, max_depth)
    else:
        rgb, variance, total = path(built, scene, spp, seed)
        frame, uv = visibility(built, scene.camera)
        frame.rgb = rgb
        meta.update(seed=int(seed), batches=path_batches(spp)[0], spp_total=int(total),
                    mitsuba_max_depth=path_integrator(max_depth)["max_depth"],
                    sample_positions="mitsuba independent sampler, box filter")
        spp = total
    meta["time_s"] = time.perf_counter() - t0
    frame.check(scene.camera.width, scene.camera.height)
    return Reference(mode=mode, spp=int(spp), frame=frame, uv=uv, variance=variance, meta=meta)


# ------------------------------------------------------------------ storage
def save_reference(ref: Reference, path) -> Path:
    """Write one .npz (atomic: temp file + rename)."""
    path = Path(path)
    arrays = {f"frame_{k}": v for k, v in ref.frame.arrays().items()}
    if ref.uv is not None:
        arrays["uv"] = ref.uv
    if ref.variance is not None:
        arrays["variance"] = ref.variance
    head = {"mode": ref.mode, "spp": ref.spp, "meta": ref.meta}
    arrays["header"] = np.frombuffer(json.dumps(head, sort_keys=True).encode(), dtype=np.uint8)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)
    tmp.replace(path)
    return path


def load_reference(path) -> Reference:
    with np.load(Path(path), allow_pickle=False) as z:
        head = json.loads(bytes(z["header"]).decode())
        frame = Frame(**{k[6:]: z[k] for k in z.files if k.startswith("frame_")})
        uv = z["uv"] if "uv" in z.files else None
        var = z["variance"] if "variance" in z.files else None
    return Reference(mode=head["mode"], spp=head["spp"], frame=frame, uv=uv, variance=var,
                     meta=head["meta"])
