"""The Mitsuba 3 reference against closed forms, brute force in numpy and the scene conventions;
its camera-relative frame far from the origin, its self-check and trust verdict, the codec, the
identity and the provider.

Scenes are tiny (<= 64 px) and built with the scene model directly. Expected values are computed
by hand in float64 numpy from our own camera rays (``Camera.rays``), so every check ties Mitsuba's
answer to the conventions in scenes/ (camera, texture, sphere uv, prim ids, radiometry).

The closed-form tests run in every variant (``RASTRAY_MITSUBA_VARIANT=scalar_rgb`` included:
~25 s there); only tests that need wide Dr.Jit arrays or the LLVM variant skip, saying why. The
closed forms use ``render`` (no self-check: it leaves the arrays unchanged and is tested below).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from rastray.scenes import (Camera, Checker, Diffuse, DirectionalLight, ImageTexture, Mesh, Mirror, Phong,
                    PointLight, Scene, Sphere, VertexColors)

from rastray.impls.base import ReferenceCorrupt
from rastray.impls.mitsuba_reference import (PROVIDER, MitsubaReference, build, load_reference,
                                             reference_identity, render_reference, sample_rays,
                                             save_reference, source_sha256)
from rastray.impls.mitsuba_reference import _mi

needs_llvm = pytest.mark.skipif(not _mi.is_vectorized(),
                                reason="needs a JIT (llvm) variant: wide Dr.Jit arrays")


@pytest.fixture(scope="module", autouse=True)
def _need_mitsuba():
    ok, why = MitsubaReference.available()
    assert ok, why  # mitsuba is a dependency of the project: its absence is a failure


def render(scene, mode, spp=1, **kw):
    """render_reference without the self-check (the closed forms test the arrays)."""
    return render_reference(scene, mode, spp, check=False, **kw)


# ------------------------------------------------------------------ helpers
def quad(z=0.0, half=2.0, material=None, uv_lo=(0.0, 0.0), uv_hi=(1.0, 1.0), name="quad"):
    """Square in the plane z = const, counter-clockwise seen from +z (normal +z)."""
    p = [[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]]
    (u0, v0), (u1, v1) = uv_lo, uv_hi
    uv = [[u0, v0], [u1, v0], [u1, v1], [u0, v1]]
    return Mesh(positions=p, indices=[[0, 1, 2], [0, 2, 3]], uvs=uv,
                material=material or Diffuse((0.5, 0.6, 0.7)), name=name)


def plane_hits(cam: Camera, z: float = 0.0, spp: int = 1):
    """Our pixel-centre rays against the plane z = const: (hit points (H, W, 3), t (H, W))."""
    eye, d = cam.rays(spp)
    d = d[:, :, 0] if spp == 1 else d
    t = (z - eye[2]) / d[..., 2]
    return eye + t[..., None] * d, t


def lambert_point(p, n, albedo, lp, intensity):
    wi = np.asarray(lp) - p
    r2 = np.sum(wi * wi, axis=-1)
    cos = np.maximum(0.0, np.sum(wi * n, axis=-1) / np.sqrt(r2))
    return np.asarray(albedo) / math.pi * (np.asarray(intensity) * (cos / r2)[..., None])


def bilinear_repeat(tex: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """scenes/texture.py: bilinear on texel centres, p = (u W - 0.5, v H - 0.5), repeat."""
    h, w = tex.shape[:2]
    x = uv[..., 0] * w - 0.5
    y = uv[..., 1] * h - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = (x - x0)[..., None], (y - y0)[..., None]
    x0, y0 = x0.astype(int), y0.astype(int)

    def at(yy, xx):
        return tex[np.mod(yy, h), np.mod(xx, w)].astype(np.float64)

    return ((1 - fx) * (1 - fy) * at(y0, x0) + fx * (1 - fy) * at(y0, x0 + 1)
            + (1 - fx) * fy * at(y0 + 1, x0) + fx * fy * at(y0 + 1, x0 + 1))


def rel_err(a, b):
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return np.abs(a - b) / np.maximum(np.abs(b), 1e-12)


# ------------------------------------------------------------------ camera / rays
@needs_llvm
@pytest.mark.parametrize("spp", [1, 4])
def test_rays_match_camera_convention(spp):
    cam = Camera(eye=(1.0, 2.0, 5.0), target=(0.0, 0.3, -0.2), up=(0.1, 1.0, 0.0), fov_y=35.0,
                 width=24, height=16)
    scene = Scene("rays", cam, (Sphere(),))
    ray = sample_rays(build(scene), cam, spp)
    o = np.asarray(ray.o, np.float64).T
    d = np.asarray(ray.d, np.float64).T
    eye, want = cam.rays(spp)
    want = want.reshape(-1, 3)
    assert d.shape == want.shape == (24 * 16 * spp, 3)
    assert np.abs(d - want).max() < 1e-6
    # origins lie on our rays (Mitsuba starts them on its near plane)
    t = np.linalg.norm(o - eye, axis=1)
    assert np.abs(o - (eye + t[:, None] * want)).max() < 1e-5
    # the rays really differ (non-trivial pattern): x right, y down
    assert want[1, 0] > want[0, 0] and want[24 * spp, 1] < want[0, 1]


# ------------------------------------------------------------------ visibility
def test_sphere_depth_and_normal_at_centre():
    cam = Camera(eye=(0.3, 0.4, 6.0), target=(0.3, 0.4, 0.0), fov_y=30.0, width=33, height=33)
    c, r = (0.3, 0.4, 0.0), 1.25
    ref = render(Scene("s", cam, (Sphere(center=c, radius=r),)), "visibility")
    f = ref.frame
    assert ref.frame.rgb is None and ref.mode == "visibility" and ref.spp == 1
    assert abs(f.depth[16, 16] - (6.0 - r)) < 1e-5
    assert np.abs(f.normal[16, 16] - [0, 0, 1]).max() < 1e-5
    assert f.prim_id[16, 16] == 0 and f.prim_id[0, 0] == -1
    assert np.isinf(f.depth[0, 0]) and not f.normal[0, 0].any()
    # every pixel: depth = view-space z of the analytic hit
    eye, d = cam.rays()
    d = d[:, :, 0]
    oc = eye - np.asarray(c)
    b = d @ oc
    disc = b * b - (oc @ oc - r * r)
    hit = disc > 1e-3
    t = -b - np.sqrt(np.where(hit, disc, 0))
    z = t * (d @ cam.basis()[0])
    assert hit.sum() > 200 and (~hit).sum() > 200
    assert np.array_equal(hit, np.isfinite(f.depth)) or np.mean(hit != np.isfinite(f.depth)) < 0.01
    assert rel_err(f.depth[hit], z[hit]).max() < 1e-5
    n_want = (eye + t[..., None] * d - np.asarray(c)) / r
    assert np.abs(f.normal[hit] - n_want[hit]).max() < 1e-4


def test_sphere_uv_follows_scene_convention():
    cam = Camera(eye=(0.0, -5.0, 1.0), target=(0.0, 0.0, 0.0), up=(0, 0, 1), fov_y=30.0,
                 width=32, height=32)
    c, r = np.array([0.2, 0.1, -0.1]), 1.0
    ref = render(Scene("uv", cam, (Sphere(center=tuple(c), radius=r),)), "visibility")
    hit = np.isfinite(ref.frame.depth)
    eye, d = cam.rays()
    d = d[:, :, 0]
    t = ref.frame.depth / (d @ cam.basis()[0])
    p = (eye + t[..., None] * d - c) / r
    u = np.mod(np.arctan2(p[..., 1], p[..., 0]) / (2 * np.pi), 1.0)
    v = np.arccos(np.clip(p[..., 2], -1, 1)) / np.pi
    assert hit.sum() > 200
    du = np.abs(ref.uv[..., 0] - u)
    du = np.minimum(du, 1 - du)  # the seam
    assert du[hit].max() < 1e-4 and np.abs(ref.uv[..., 1] - v)[hit].max() < 1e-4
    assert np.ptp(u[hit]) > 0.2 and np.ptp(v[hit]) > 0.2


def _brute_force_ids(scene: Scene):
    """Nearest hit of every pixel-centre ray over every triangle and sphere: (prim_id, depth)."""
    cam = scene.camera
    eye, d = cam.rays()
    d = d[:, :, 0].reshape(-1, 3)
    best = np.full(len(d), np.inf)
    ids = np.full(len(d), -1)
    for s, off in zip(scene.shapes, scene.prim_offsets):
        if isinstance(s, Mesh):
            for k, (a, b, c) in enumerate(s.positions[s.indices]):
                e1, e2 = b - a, c - a
                pv = np.cross(d, e2)
                det = pv @ e1
                inv = 1.0 / np.where(np.abs(det) < 1e-15, np.nan, det)
                tv = eye - a
                u = (pv @ tv) * inv
                qv = np.cross(tv, e1)
                v = (d @ qv) * inv
                t = (qv @ e2) * inv
                ok = (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0) & (t < best)
                best[ok], ids[ok] = t[ok], off + k
        else:
            oc = eye - np.asarray(s.center)
            b = d @ oc
            disc = b * b - (oc @ oc - s.radius ** 2)
            t = -b - np.sqrt(np.maximum(disc, 0))
            ok = (disc >= 0) & (t > 0) & (t < best)
            best[ok], ids[ok] = t[ok], off
    h, w = cam.height, cam.width
    return ids.reshape(h, w), (best * (d @ cam.basis()[0])).reshape(h, w)


def test_prim_ids_two_meshes_and_a_sphere():
    cam = Camera(eye=(0.0, 0.0, 6.0), target=(0.0, 0.0, 0.0), fov_y=40.0, width=48, height=32)
    left = Mesh(positions=[[-2.5, -1, 0], [-0.8, -1, 0], [-0.8, 1, 0], [-2.5, 1, 0]],
                indices=[[0, 1, 2], [0, 2, 3]], name="left")
    right = Mesh(positions=[[0.8, -1, 0.2], [2.5, -1, 0.2], [2.5, 1, 0.2], [0.8, 1, 0.2],
                            [1.6, 1.4, 0.2]],
                 indices=[[0, 1, 2], [0, 2, 3], [3, 2, 4]], name="right")
    ball = Sphere(center=(0.0, 0.0, 0.5), radius=0.7)
    scene = Scene("ids", cam, (left, ball, right))
    assert scene.prim_offsets == (0, 2, 3)
    f = render(scene, "visibility").frame
    want, depth = _brute_force_ids(scene)
    assert set(np.unique(want)) == {-1, 0, 1, 2, 3, 4, 5}  # every prim is visible: non-trivial
    agree = np.mean(f.prim_id == want)
    assert agree > 0.99, agree  # only edge pixels may differ (float32 vs float64)
    assert f.prim_id[16, 24] == 2                            # the sphere, centre
    hit = (want >= 0) & (f.prim_id == want)
    assert rel_err(f.depth[hit], depth[hit]).max() < 1e-5


# ------------------------------------------------------------------ whitted: closed forms
def test_point_light_on_diffuse_plane():
    cam = Camera(eye=(0.5, -3.0, 4.0), target=(0.0, 0.0, 0.0), fov_y=45.0, width=40, height=32)
    albedo, lp, inten = (0.5, 0.6, 0.7), (0.7, 0.4, 2.0), (9.0, 7.0, 5.0)
    scene = Scene("pl", cam, (quad(half=6.0, material=Diffuse(albedo)),),
                  (PointLight(lp, inten),))
    ref = render(scene, "whitted")
    p, _ = plane_hits(cam)
    want = lambert_point(p, np.array([0, 0, 1.0]), albedo, lp, inten)
    assert ref.frame.rgb.shape == (32, 40, 3) and want.min() > 1e-3
    assert rel_err(ref.frame.rgb, want).max() < 1e-4
    assert rel_err(ref.frame.rgb[16, 20], want[16, 20]).max() < 1e-4
    assert np.ptp(want[..., 0]) > 0.1  # falls off across the image: non-trivial


def test_point_light_below_a_two_sided_plane():
    # seen and lit from below (-z side): two-sided shading, normal AOV not flipped
    cam = Camera(eye=(0.0, -2.0, -4.0), target=(0.0, 0.0, 0.0), fov_y=40.0, width=24, height=24)
    scene = Scene("under", cam, (quad(half=5.0, material=Diffuse((0.8, 0.8, 0.8))),),
                  (PointLight((0.3, 0.0, -1.5), (4.0, 4.0, 4.0)),))
    ref = render(scene, "whitted")
    p, _ = plane_hits(cam)
    want = lambert_point(p, np.array([0, 0, -1.0]), (0.8, 0.8, 0.8), (0.3, 0.0, -1.5), (4, 4, 4))
    assert rel_err(ref.frame.rgb, want).max() < 1e-4
    assert np.allclose(ref.frame.normal, [0, 0, 1], atol=1e-6)


def test_light_behind_the_surface_gives_black():
    cam = Camera(eye=(0.0, -2.0, 4.0), target=(0.0, 0.0, 0.0), width=16, height=16)
    scene = Scene("behind", cam, (quad(half=5.0),), (PointLight((0.0, 0.0, -1.0), (5, 5, 5)),))
    rgb = render(scene, "whitted").frame.rgb
    assert np.all(rgb == 0)


def test_directional_light_on_tilted_plane():
    cam = Camera(eye=(0.0, -4.0, 4.0), target=(0.0, 0.0, 0.0), fov_y=40.0, width=32, height=32)
    # the plane z = 0 rotated about x by 20 degrees
    a = math.radians(20)
    rot = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    q = quad(half=5.0, material=Diffuse((0.3, 0.5, 0.9)))
    tilted = q.replace(positions=q.positions @ rot.T)
    n = rot @ [0, 0, 1.0]
    light = DirectionalLight(direction=(0.3, 0.2, -1.0), irradiance=(2.0, 3.0, 4.0))
    ref = render(Scene("dir", cam, (tilted,), (light,)), "whitted")
    wi = -np.asarray(light.direction)
    want = np.array([0.3, 0.5, 0.9]) / math.pi * np.array([2.0, 3.0, 4.0]) * max(0.0, n @ wi)
    hit = np.isfinite(ref.frame.depth)
    assert hit.all()
    assert rel_err(ref.frame.rgb.reshape(-1, 3), want).max() < 1e-4


def _phong_expected(p, n, eye, lp, inten, kd, ks, e):
    wi = np.asarray(lp) - p
    r2 = np.sum(wi * wi, axis=-1, keepdims=True)
    wi = wi / np.sqrt(r2)
    wo = np.asarray(eye) - p
    wo = wo / np.linalg.norm(wo, axis=-1, keepdims=True)
    cos = np.maximum(0.0, wi @ n)[..., None]
    refl = 2 * (wi @ n)[..., None] * n - wi  # reflect(-wi, n)
    ca = np.maximum(0.0, np.sum(refl * wo, axis=-1, keepdims=True))
    f = np.asarray(kd) / math.pi + np.asarray(ks) * (e + 2) / (2 * math.pi) * ca ** e
    return f * np.asarray(inten) * cos / r2


def test_phong_plane_closed_form():
    cam = Camera(eye=(0.0, -2.5, 3.0), target=(0.0, 0.0, 0.0), fov_y=40.0, width=33, height=33)
    kd, ks, e = (0.4, 0.3, 0.2), (0.5, 0.5, 0.6), 20.0
    lp, inten = (0.0, 1.2, 2.0), (6.0, 6.0, 6.0)
    scene = Scene("phong", cam, (quad(half=6.0, material=Phong(kd, ks, e)),),
                  (PointLight(lp, inten),))
    rgb = render(scene, "whitted").frame.rgb
    p, _ = plane_hits(cam)
    want = _phong_expected(p, np.array([0, 0, 1.0]), cam.eye, lp, inten, kd, ks, e)
    assert rel_err(rgb, want).max() < 1e-3
    # a visible highlight: the peak is several times the diffuse level
    diffuse = lambert_point(p, np.array([0, 0, 1.0]), kd, lp, inten)
    assert (want / diffuse).max() > 5


def test_phong_at_the_mirror_direction():
    # light and eye on the normal through the centre pixel: cos(alpha) = 1 there
    cam = Camera(eye=(0.0, 0.0, 4.0), target=(0.0, 0.0, 0.0), fov_y=30.0, width=17, height=17)
    kd, ks, e = (0.3, 0.3, 0.3), (0.6, 0.5, 0.4), 50.0
    scene = Scene("peak", cam, (quad(half=4.0, material=Phong(kd, ks, e)),),
                  (PointLight((0.0, 0.0, 2.0), (2.0, 2.0, 2.0)),))
    rgb = render(scene, "whitted").frame.rgb
    f = np.asarray(kd) / math.pi + np.asarray(ks) * (e + 2) / (2 * math.pi)
    assert rel_err(rgb[8, 8], f * 2.0 / 4.0).max() < 1e-4


@needs_llvm
def test_phong_bsdf_energy_and_sampling():
    """At normal incidence the normalized lobe reflects exactly kd + ks (quadrature over the
    hemisphere); pdf integrates to 1; sample() weight = eval / pdf."""
    mi, dr = _mi.load()
    kd, ks, e = 0.25, 0.5, 16.0
    bsdf = mi.load_dict({"type": "rastray_phong", "kd": {"type": "rgb", "value": [kd] * 3},
                         "ks": {"type": "rgb", "value": [ks] * 3}, "exponent": e})
    nt, nphi = 4000, 8
    th = (np.arange(nt) + 0.5) / nt * (np.pi / 2)
    ph = (np.arange(nphi) + 0.5) / nphi * 2 * np.pi
    T, P = np.meshgrid(th, ph, indexing="ij")
    wo = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], -1).reshape(-1, 3)
    n = len(wo)
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.wi = mi.Vector3f(0, 0, 1)
    si.sh_frame = mi.Frame3f(mi.Vector3f(0, 0, 1))
    ctx = mi.BSDFContext()
    w = mi.Vector3f(*[mi.Float(wo[:, i].astype(np.float32)) for i in range(3)])
    val = np.asarray(bsdf.eval(ctx, si, w), np.float64).T[:, 0]
    pdf = np.asarray(bsdf.pdf(ctx, si, w), np.float64)
    dw = np.sin(T).reshape(-1) * (np.pi / 2 / nt) * (2 * np.pi / nphi)
    assert abs(np.sum(val * dw) - (kd + ks)) < 2e-3
    assert abs(np.sum(pdf * dw) - 1.0) < 1e-3
    # sampling: weight == eval / pdf at the sampled direction, and the mean weight ~ kd + ks
    m = 1 << 14
    rng = np.random.default_rng(1)
    s2 = mi.Point2f(*[mi.Float(rng.random(m).astype(np.float32)) for _ in range(2)])
    si2 = dr.zeros(mi.SurfaceInteraction3f, m)
    si2.wi = mi.Vector3f(0, 0, 1)
    si2.sh_frame = mi.Frame3f(mi.Vector3f(0, 0, 1))
    bs, weight = bsdf.sample(ctx, si2, dr.zeros(mi.Float, m), s2)
    wt = np.asarray(weight, np.float64).T[:, 0]
    ev = np.asarray(bsdf.eval(ctx, si2, bs.wo), np.float64).T[:, 0]
    pd = np.asarray(bs.pdf, np.float64)
    assert np.allclose(wt, ev / pd, rtol=1e-4, atol=1e-7)
    assert abs(wt.mean() - (kd + ks)) < 5 * wt.std() / math.sqrt(m)


# ------------------------------------------------------------------ textures (unlit: albedo)
def test_vertex_colour_triangle_centre_is_the_mean_colour():
    cam = Camera(eye=(0.0, 0.0, 3.0), target=(0.0, 0.0, 0.0), fov_y=60.0, width=33, height=33)
    pos = np.array([[-1.0, -0.8, 0.0], [1.2, -0.6, 0.0], [-0.2, 1.4, 0.0]])
    pos -= pos.mean(axis=0)  # centroid on the centre ray
    cols = np.array([[1.0, 0.1, 0.0], [0.0, 0.9, 0.2], [0.1, 0.3, 1.0]])
    tri = Mesh(positions=pos, indices=[[0, 1, 2]], colors=cols, material=Diffuse(VertexColors()))
    rgb = render(Scene("vc", cam, (tri,)), "whitted").frame.rgb
    assert np.abs(rgb[16, 16] - cols.mean(axis=0)).max() < 1e-5
    assert np.ptp(rgb[np.isfinite(rgb).all(-1) & (rgb.sum(-1) > 0)], axis=0).min() > 0.3


def _unlit_plane(material, uv_lo, uv_hi, size=40):
    cam = Camera(eye=(0.2, -1.0, 3.0), target=(0.0, 0.0, 0.0), fov_y=50.0, width=size, height=size)
    half = 3.0
    scene = Scene("tex", cam, (quad(half=half, material=material, uv_lo=uv_lo, uv_hi=uv_hi),))
    p, _ = plane_hits(cam)
    s = (p[..., :2] + half) / (2 * half)
    uv = np.asarray(uv_lo) + s * (np.asarray(uv_hi) - np.asarray(uv_lo))
    return scene, uv


def test_checker_texture_convention():
    chk = Checker(color0=(0.9, 0.2, 0.1), color1=(0.05, 0.3, 0.8), scale=3.0)
    scene, uv = _unlit_plane(Diffuse(chk), (0.0, 0.0), (2.0, 1.5))
    ref = render(scene, "whitted")
    assert np.abs(ref.uv - uv).max() < 1e-4  # our uv on the plane
    fu, fv = np.mod(uv[..., 0] * 3.0, 1.0), np.mod(uv[..., 1] * 3.0, 1.0)
    want = np.where(((fu > 0.5) == (fv > 0.5))[..., None], chk.color0, chk.color1)
    # away from cell edges (float32 uv may land on either side there)
    safe = np.min(np.abs(np.stack([fu, fv]) [..., None] - [0.0, 0.5, 1.0]), axis=(0, -1)) > 2e-3
    assert safe.mean() > 0.9
    assert np.abs(ref.frame.rgb - want)[safe].max() < 1e-6
    assert (want[safe][:, 0] > 0.5).mean() > 0.2 and (want[safe][:, 0] < 0.5).mean() > 0.2


def test_image_texture_convention_bilinear_repeat():
    rng = np.random.default_rng(7)
    tex = rng.random((5, 4, 3)).astype(np.float32)  # non-square: catches transposes
    tex[0, 0] = (1.0, 0.0, 0.0)                      # and a marked corner texel (row 0, col 0)
    scene, uv = _unlit_plane(Diffuse(ImageTexture(tex)), (-0.5, -0.25), (1.5, 1.25))
    rgb = render(scene, "whitted").frame.rgb
    want = bilinear_repeat(tex, uv)
    assert np.abs(rgb - want).max() < 2e-4
    # flipping v would be wrong: the test can tell
    flipped = bilinear_repeat(tex[::-1], uv)
    assert np.abs(rgb - flipped).max() > 0.1


def test_unlit_phong_shows_kd():
    cam = Camera(eye=(0.0, -1.0, 3.0), target=(0, 0, 0), width=16, height=16)
    scene = Scene("kd", cam, (quad(half=5.0, material=Phong(kd=(0.2, 0.4, 0.6))),))
    rgb = render(scene, "whitted").frame.rgb
    assert np.allclose(rgb, (0.2, 0.4, 0.6), atol=1e-6)


def test_smooth_normals_interpolate():
    cam = Camera(eye=(0.0, 0.0, 3.0), target=(0.0, 0.0, 0.0), fov_y=60.0, width=33, height=33)
    pos = np.array([[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [0.0, 2.0, 0.0]])
    pos -= pos.mean(axis=0)
    nrm = np.array([[-0.5, 0.0, 1.0], [0.5, 0.1, 1.0], [0.0, 0.6, 1.0]])
    tri = Mesh(positions=pos, indices=[[0, 1, 2]], normals=nrm)
    f = render(Scene("sn", cam, (tri,)), "visibility").frame
    nn = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
    want = nn.mean(axis=0)
    want /= np.linalg.norm(want)
    assert np.abs(f.normal[16, 16] - want).max() < 1e-5


# ------------------------------------------------------------------ mirrors and shadows
def test_mirror_sphere_reflects_lit_floor_brute_force():
    cam = Camera(eye=(0.0, 0.6, 5.0), target=(0.0, -0.2, 0.0), fov_y=30.0, width=48, height=48)
    tint = np.array([0.9, 0.8, 0.7])
    alb = np.array([0.6, 0.5, 0.4])
    lp, inten = np.array([1.0, 4.0, 2.0]), np.array([20.0, 20.0, 20.0])
    floor_y = -1.2
    floor = Mesh(positions=[[-30, floor_y, -30], [30, floor_y, -30], [30, floor_y, 30],
                            [-30, floor_y, 30]], indices=[[0, 2, 1], [0, 3, 2]],
                 material=Diffuse(tuple(alb)))
    ball = Sphere(center=(0.0, 0.0, 0.0), radius=1.0, material=Mirror(tuple(tint)))
    scene = Scene("mirror", cam, (floor, ball), (PointLight(tuple(lp), tuple(inten)),))
    rgb = render(scene, "whitted", max_depth=4).frame.rgb

    # numpy: primary -> sphere (mirror) -> reflected -> floor -> point light with a shadow ray
    eye, d = cam.rays()
    d = d[:, :, 0]
    b = d @ eye
    disc = b * b - (eye @ eye - 1.0)
    on_ball = disc > 0
    t = -b - np.sqrt(np.maximum(disc, 0))
    p = eye + t[..., None] * d
    n = p
    r = d - 2 * np.sum(d * n, -1, keepdims=True) * n
    tf = (floor_y - p[..., 1]) / r[..., 1]
    q = p + tf[..., None] * r
    inside = np.max(np.abs(q[..., [0, 2]]), axis=-1)
    sees_floor = on_ball & (tf > 0) & (inside < 30)
    lit = lambert_point(q, np.array([0, 1.0, 0]), alb, lp, inten)
    # shadow of the ball on the floor: does q -> light pass through the unit sphere?
    ld = lp - q
    ll = np.linalg.norm(ld, axis=-1, keepdims=True)
    ld = ld / ll
    bb = np.sum(ld * q, -1)
    cc = np.sum(q * q, -1) - 1.0
    dd = bb * bb - cc
    shadowed = (dd > 0) & (-bb - np.sqrt(np.maximum(dd, 0)) > 0)
    want = np.where((sees_floor & ~shadowed)[..., None], tint * lit, 0.0)
    # safe pixels: clear of the silhouette and of the shadow boundary
    safe = on_ball & (disc > 0.02) & (np.abs(dd) > 0.02) & (np.abs(inside - 30) > 0.5)
    assert safe.sum() > 150 and (want[safe].sum(-1) > 0).sum() > 50
    assert np.abs(rgb[safe] - want[safe]).max() < 1e-3 * want.max() + 1e-6
    # with no bounce allowed the mirror is black (a ray needing more returns 0)
    rgb0 = render(scene, "whitted", max_depth=0).frame.rgb
    assert np.all(rgb0[on_ball & (disc > 0.02)] == 0)


def test_planar_mirror_bounce_depth():
    # a 45-degree mirror sends the centre ray to +x, onto a lit diffuse wall the eye cannot see
    cam = Camera(eye=(0.0, 0.0, 5.0), target=(0.0, 0.0, 0.0), fov_y=20.0, width=17, height=17)
    a = math.radians(45)
    rot = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    mirror = quad(half=1.0, material=Mirror((0.5, 0.5, 0.5)))
    mirror = mirror.replace(positions=mirror.positions @ rot.T)
    wall = Mesh(positions=[[4, -3, -3], [4, 3, -3], [4, 3, 3], [4, -3, 3]],
                indices=[[0, 1, 2], [0, 2, 3]], material=Diffuse((0.8, 0.8, 0.8)))
    scene = Scene("pm", cam, (mirror, wall), (PointLight((2.0, 0.0, 0.0), (4.0, 4.0, 4.0)),))
    n = rot @ [0, 0, 1.0]
    r = np.array([0, 0, -1.0]) - 2 * np.dot([0, 0, -1.0], n) * n
    assert np.allclose(r, [1, 0, 0], atol=1e-9)
    f1 = render(scene, "whitted", max_depth=1).frame
    f0 = render(scene, "whitted", max_depth=0).frame
    assert f1.prim_id[8, 8] in (0, 1)
    e = 0.8 / math.pi * 4.0 * 1.0 / 4.0  # hit (4, 0, 0): cos = 1, r^2 = 4
    assert rel_err(f1.rgb[8, 8], 0.5 * e).max() < 1e-4
    assert np.all(f0.rgb[8, 8] == 0)


def _shadow_scene(light):
    cam = Camera(eye=(0.0, -4.0, 4.0), target=(0.0, 0.0, 0.0), fov_y=40.0, width=33, height=33)
    plane = quad(half=5.0, material=Diffuse((0.7, 0.7, 0.7)))
    occ = Sphere(center=(0.0, 0.0, 1.5), radius=0.5)
    return Scene("shadow", cam, (plane, occ), (light,))


@pytest.mark.parametrize("light", [DirectionalLight((0.0, 0.0, -1.0), (3.0, 3.0, 3.0)),
                                   PointLight((0.0, 0.0, 4.0), (20.0, 20.0, 20.0))])
def test_shadowed_pixel_is_black(light):
    scene = _shadow_scene(light)
    f = render(scene, "whitted").frame
    assert f.prim_id[16, 16] in (0, 1)      # the plane at the origin, under the occluder
    assert np.all(f.rgb[16, 16] == 0)
    # the same pixel without the occluder is lit (so the 0 above is the shadow)
    lit = render(scene.replace(shapes=scene.shapes[:1]), "whitted").frame.rgb
    assert lit[16, 16].min() > 0.1
    assert np.count_nonzero(f.rgb.sum(-1) == 0) > 4


# ------------------------------------------------------------------ anti-aliasing, determinism
def test_whitted_spp_is_mean_of_shared_samples_and_aovs_at_centre():
    cam = Camera(eye=(0.5, -3.0, 4.0), target=(0.0, 0.0, 0.0), fov_y=45.0, width=16, height=12)
    scene = Scene("aa", cam, (quad(half=6.0),), (PointLight((0.7, 0.4, 2.0), (9, 7, 5)),))
    ref = render(scene, "whitted", spp=4)
    p, _ = plane_hits(cam, spp=4)
    want = lambert_point(p, np.array([0, 0, 1.0]), (0.5, 0.6, 0.7), (0.7, 0.4, 2.0),
                         (9, 7, 5)).mean(axis=2)
    assert ref.spp == 4 and rel_err(ref.frame.rgb, want).max() < 1e-4
    centre = render(scene, "visibility")
    assert np.array_equal(ref.frame.depth, centre.frame.depth)
    assert np.array_equal(ref.frame.prim_id, centre.frame.prim_id)


def _mixed_scene(size=32):
    cam = Camera(eye=(0.0, 1.0, 5.0), target=(0.0, 0.0, 0.0), fov_y=40.0, width=size, height=size)
    floor = Mesh(positions=[[-5, -1, -5], [5, -1, -5], [5, -1, 5], [-5, -1, 5]],
                 indices=[[0, 2, 1], [0, 3, 2]], uvs=[[0, 0], [1, 0], [1, 1], [0, 1]],
                 material=Diffuse(Checker(scale=4.0)))
    return Scene("mixed", cam, (floor, Sphere((-0.8, 0, 0), 0.7, Mirror()),
                                Sphere((0.8, 0, 0), 0.7, Phong())),
                 (PointLight((2.0, 3.0, 3.0), (15, 15, 15)),
                  DirectionalLight((0.2, -1.0, -0.3), (0.5, 0.5, 0.5))))


def test_determinism_bit_identical():
    scene = _mixed_scene()
    for mode in ("visibility", "whitted"):
        a, b = render(scene, mode), render(scene, mode)
        for k, v in a.frame.arrays().items():
            assert np.array_equal(v, getattr(b.frame, k), equal_nan=True), (mode, k)
        assert np.array_equal(a.uv, b.uv)
    assert render(scene, "whitted").frame.rgb.max() > 0.1


def test_path_agrees_with_whitted_on_a_lit_plane():
    cam = Camera(eye=(0.5, -3.0, 4.0), target=(0.0, 0.0, 0.0), fov_y=45.0, width=16, height=16)
    for mat in (Diffuse((0.5, 0.6, 0.7)), Phong((0.3, 0.3, 0.3), (0.4, 0.4, 0.4), 8.0)):
        scene = Scene("pp", cam, (quad(half=6.0, material=mat),),
                      (PointLight((0.7, 0.4, 2.0), (9.0, 7.0, 5.0)),))
        path = render(scene, "path", spp=256, seed=3)
        wh = render(scene, "whitted", spp=64)  # the pixel-area mean, stratified
        assert path.variance is not None and path.variance.shape == (16, 16, 3)
        assert np.all(path.variance > 0)
        sigma = np.sqrt(path.variance)
        z = np.abs(path.frame.rgb - wh.frame.rgb) / (sigma + 1e-3 * wh.frame.rgb)
        assert np.mean(z < 4) > 0.99, np.max(z)
        assert path.meta["batches"] == 8 and path.meta["spp_total"] == 256
        assert path.frame.prim_id is not None and path.uv is not None


def test_path_is_reproducible_and_seeded():
    scene = _mixed_scene(16)
    a = render(scene, "path", spp=16, seed=1)
    b = render(scene, "path", spp=16, seed=1)
    c = render(scene, "path", spp=16, seed=2)
    assert np.array_equal(a.frame.rgb, b.frame.rgb)
    assert not np.array_equal(a.frame.rgb, c.frame.rgb)


# ------------------------------------------------------------------ storage, identity, renderer
def test_save_load_roundtrip(tmp_path):
    ref = render_reference(_mixed_scene(16), "path", spp=16)
    path = PROVIDER.save(ref, tmp_path / "refs" / "x.npz", key="k-path-16")
    back = PROVIDER.load(path, key="k-path-16")
    assert back.mode == "path" and back.spp == ref.spp and back.meta == ref.meta
    for k, v in ref.frame.arrays().items():
        got = getattr(back.frame, k)
        assert got.dtype == v.dtype and np.array_equal(got, v)
    assert np.array_equal(back.uv, ref.uv) and np.array_equal(back.variance, ref.variance)
    vis = load_reference(save_reference(render_reference(_mixed_scene(16), "visibility"),
                                        tmp_path / "v.npz"))
    assert vis.frame.rgb is None and vis.variance is None


def test_identity_names_version_and_variant():
    ident = reference_identity()
    assert ident == PROVIDER.identity()
    assert ident["variant"] == _mi.variant() and ident["mitsuba"].startswith("3.")
    assert ident["frame"] == "camera_relative" and ident["format"] == 2
    assert len(ident["source_sha256"]) == 64


def test_renderer_protocol_matches_render_reference():
    from rastray.impls import base
    from rastray.scenes.features import ALL_FEATURES

    cls = base.get("mitsuba_reference")
    assert cls is MitsubaReference
    assert cls.capabilities().features == ALL_FEATURES
    with pytest.raises(ValueError):
        cls.Settings(mode="nope")
    scene = _mixed_scene(24)
    r = cls(cls.Settings(spp=4, mode="whitted", max_depth=3, threads=2))
    assert r.supports(scene) == []
    stages = r.setup(scene)
    assert "compile_s" in stages
    r.render()
    frame = r.frame().check(24, 24)
    ref = render(scene, "whitted", spp=4, max_depth=3)
    for k, v in ref.frame.arrays().items():
        assert np.array_equal(getattr(frame, k), v), k
    r.close()
    p = cls(cls.Settings(spp=16, mode="path"))
    p.setup(scene)
    p.render()
    fr = p.frame().check(24, 24)
    assert fr.rgb.max() > 0.05 and np.isfinite(fr.rgb).all()


_SCALAR_SCRIPT = r"""
import sys
from rastray.harness import env; env.prepare(quiet=True)
sys.path.insert(0, sys.argv[1])
from test_reference import _mixed_scene
from rastray.impls.mitsuba_reference import render_reference, save_reference, _mi
assert _mi.variant() == "scalar_rgb", _mi.variant()
save_reference(render_reference(_mixed_scene(12), "whitted", 4, max_depth=3), sys.argv[2])
"""


@pytest.mark.skipif(not _mi.is_vectorized(), reason="compares scalar_rgb with the llvm variant")
def test_scalar_variant_agrees_with_llvm(tmp_path):
    """The scalar_rgb fallback (per-ray loop) gives the LLVM variant's answers."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    out = tmp_path / "scalar.npz"
    env = dict(os.environ, RASTRAY_MITSUBA_VARIANT="scalar_rgb")
    env.pop("RASTRAY_ENV_DONE", None)
    r = subprocess.run([sys.executable, "-c", _SCALAR_SCRIPT, str(Path(__file__).parent), str(out)],
                       env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    s = load_reference(out)
    v = render(_mixed_scene(12), "whitted", 4, max_depth=3)
    assert s.meta["variant"] == "scalar_rgb" and v.meta["variant"] != "scalar_rgb"
    assert np.array_equal(s.frame.prim_id, v.frame.prim_id)
    assert np.abs(s.frame.rgb - v.frame.rgb).max() < 1e-4 * max(1.0, float(v.frame.rgb.max()))
    assert v.frame.rgb.max() > 0.1
    fin = np.isfinite(v.frame.depth)
    assert np.array_equal(fin, np.isfinite(s.frame.depth))
    assert rel_err(s.frame.depth[fin], v.frame.depth[fin]).max() < 1e-5


def test_albedo_above_one_is_rendered_not_refused():
    # the scene model allows non-physical albedo > 1; Mitsuba's plain 'rgb' would refuse it
    cam = Camera(eye=(0.0, -1.0, 3.0), target=(0, 0, 0), width=16, height=16)
    alb = (1.5, 0.5, 2.0)
    unlit = Scene("hi", cam, (quad(half=5.0, material=Diffuse(alb)),))
    assert np.allclose(render(unlit, "whitted").frame.rgb, alb, atol=1e-6)
    lit = unlit.replace(lights=(PointLight((0.2, 0.1, 1.0), (3.0, 3.0, 3.0)),))
    p, _ = plane_hits(cam)
    want = lambert_point(p, np.array([0, 0, 1.0]), alb, (0.2, 0.1, 1.0), (3, 3, 3))
    assert rel_err(render(lit, "whitted").frame.rgb, want).max() < 1e-4


# ------------------------------------------------------------------ far from the origin (issue 10.1)
def _icosphere(subdiv=1, radius=0.8, center=(0.9, -0.2, 0.3)):
    """An icosahedron subdivided ``subdiv`` times (numpy only), with smooth normals."""
    t = (1.0 + 5 ** 0.5) / 2
    v = [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t],
         [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]]
    f = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
         [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9],
         [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    v = [np.asarray(p, float) / np.linalg.norm(p) for p in v]
    for _ in range(subdiv):
        mid, nf = {}, []

        def m(a, b):
            k = (min(a, b), max(a, b))
            if k not in mid:
                p = v[a] + v[b]
                v.append(p / np.linalg.norm(p))
                mid[k] = len(v) - 1
            return mid[k]

        for a, b, c in f:
            ab, bc, ca = m(a, b), m(b, c), m(c, a)
            nf += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
        f = nf
    n = np.asarray(v)
    return n * radius + np.asarray(center), np.asarray(f), n


def lit_scene(size=32):
    """Phong mesh, mirror sphere, checker floor, two point lights (issue 10.1's scene kind)."""
    cam = Camera(eye=(0.3, 1.6, 5.0), target=(0.0, 0.0, 0.0), fov_y=40.0, width=size, height=size)
    floor = Mesh(positions=[[-6, -1, -6], [6, -1, -6], [6, -1, 6], [-6, -1, 6]],
                 indices=[[0, 2, 1], [0, 3, 2]], uvs=[[0, 0], [1, 0], [1, 1], [0, 1]],
                 material=Diffuse(Checker((0.8, 0.8, 0.8), (0.1, 0.1, 0.1), scale=6.0)), name="floor")
    pos, tri, nrm = _icosphere()
    blob = Mesh(positions=pos, indices=tri, normals=nrm, name="blob",
                material=Phong((0.5, 0.2, 0.15), (0.4, 0.4, 0.4), 24.0))
    ball = Sphere(center=(-1.0, -0.1, -0.2), radius=0.9, material=Mirror((0.9, 0.9, 0.9)))
    return Scene("lit", cam, (floor, blob, ball),
                 (PointLight((2.0, 4.0, 3.0), (30.0, 30.0, 30.0)),
                  PointLight((-3.0, 3.0, 1.0), (12.0, 10.0, 8.0))))


def _gate_psnr() -> float:
    import tomllib
    from importlib.resources import files

    rules = tomllib.loads(files("rastray.harness").joinpath("thresholds/default.toml").read_text())
    return float(rules["rules"]["psnr"]["fail_below"])


def _warp(scene, precision):
    from rastray.impls.warp_raytracer import RaytracerSettings, WarpRaytracer

    r = WarpRaytracer(RaytracerSettings(precision=precision, max_depth=16))
    try:
        r.setup(scene)
        r.render()
        return r.frame()
    finally:
        r.close()


@pytest.fixture(scope="module")
def near_ref():
    return render_reference(lit_scene(), "whitted")


@pytest.fixture(scope="module")
def near_truth():
    """The high-quality answer both sides are compared with: the float64 raytracer, untranslated."""
    return _warp(lit_scene(), "float64").rgb


@pytest.mark.parametrize("offset", [1e5, 1e6])
def test_camera_relative_reference_holds_far_from_origin(near_ref, near_truth, offset):
    from rastray.harness.metrics import psnr

    scene = lit_scene()
    far = scene.translated((offset, offset, offset))
    ref = render_reference(far, "whitted")
    old = render(far, "whitted", frame="absolute")  # what the reference was before issue 10
    base = near_ref.frame.rgb
    assert base.max() > 1.0 and np.ptp(near_ref.frame.prim_id) > 50  # lit, many prims: non-trivial
    p_new, p_old = psnr(base, ref.frame.rgb), psnr(base, old.frame.rgb)
    print(f"offset {offset:g}: camera-relative {p_new:.1f} dB, absolute {p_old:.1f} dB "
          f"(self-check {ref.meta['self_check_s']:.2f} s vs render {ref.meta['time_s']:.2f} s)")
    assert p_new >= 60.0
    assert p_old < 30.0  # the float32 failure this guards against is real at this offset
    # against one high-quality answer (float64 raytracer, untranslated): within 1 dB
    assert abs(psnr(near_truth, ref.frame.rgb) - psnr(near_truth, base)) <= 1.0
    # depth, prim ids and normals are invariant under the shift
    assert np.mean(ref.frame.prim_id == near_ref.frame.prim_id) >= 0.999
    hit = np.isfinite(near_ref.frame.depth) & (ref.frame.prim_id == near_ref.frame.prim_id)
    assert rel_err(ref.frame.depth[hit], near_ref.frame.depth[hit]).max() < 1e-4
    assert np.abs(ref.frame.normal[hit] - near_ref.frame.normal[hit]).max() < 1e-3
    # provenance and self-check: beyond float32 in absolute coordinates, still trusted
    assert ref.meta["frame"] == "camera_relative" and near_ref.meta["frame"] == "camera_relative"
    assert ref.meta["scene_key"] == far.key and np.allclose(ref.meta["frame_offset"], -np.asarray(far.camera.eye))
    assert near_ref.meta["abs_agreement"] == 1.0 and ref.meta["abs_agreement"] < 1.0
    assert ref.meta["trusted"] and near_ref.meta["trusted"], ref.meta["untrusted_reason"]
    assert ref.meta["shift_agreement"] >= 0.99
    if _mi.is_vectorized():  # radiance checks run in JIT variants (trust.py)
        assert ref.meta["abs_psnr"] < 30.0 and near_ref.meta["abs_psnr"] > 60.0
        assert ref.meta["shift_psnr"] >= 60.0
    # the float64 raytracer passes the default gate against it; float32 does not
    gate = _gate_psnr()
    f64, f32 = _warp(far, "float64").rgb, _warp(far, "float32").rgb
    print(f"  raytracer float64 {psnr(ref.frame.rgb, f64):.1f} dB, float32 "
          f"{psnr(ref.frame.rgb, f32):.1f} dB (gate {gate})")
    assert psnr(ref.frame.rgb, f64) >= gate > psnr(ref.frame.rgb, f32)


def _far_eye_scene(distance, size=24):
    """The eye ``distance`` from a unit Phong sphere it looks at, inside a floor's box."""
    w = 4 * distance
    cam = Camera(eye=(0.0, 0.5, distance), target=(0.0, 0.0, 0.0), width=size, height=size,
                 fov_y=math.degrees(2 * math.atan(2.0 / distance)), near=distance / 2,
                 far=2 * distance)
    floor = Mesh(positions=[[-w, -1, -w], [w, -1, -w], [w, -1, w], [-w, -1, w]],
                 indices=[[0, 2, 1], [0, 3, 2]], material=Diffuse((0.6, 0.6, 0.6)))
    ball = Sphere((0.0, 0.0, 0.0), 1.0, Phong((0.5, 0.2, 0.1), (0.4, 0.4, 0.4), 20.0))
    return Scene("far-eye", cam, (floor, ball), (PointLight((2.0, 4.0, 3.0), (30.0, 30.0, 30.0)),))


@pytest.mark.skipif(not _mi.is_vectorized(),
                    reason="the radiance shift check runs in JIT variants only (trust.py)")
def test_unstable_camera_relative_frame_is_untrusted():
    # the eye 1e7 from the sphere: float32 cannot hold it even camera-relative (measured 21 dB
    # from a float64 raytracer); prim ids barely tell, radiance under the shift does
    bad = render_reference(_far_eye_scene(1e7), "whitted")
    good = render_reference(_far_eye_scene(1e2), "whitted")
    assert good.meta["trusted"] and good.meta["untrusted_reason"] == ""
    assert good.meta["shift_psnr"] > 80.0
    assert bad.frame.rgb.max() > 0.5  # it rendered something: the verdict is about precision
    assert not bad.meta["trusted"]
    assert "unstable" in bad.meta["untrusted_reason"] and "\n" not in bad.meta["untrusted_reason"]
    assert bad.meta["shift_psnr"] < 36.0


def test_trust_verdict_rules():
    from rastray.impls.base import Frame
    from rastray.impls.mitsuba_reference import trust

    ok = Frame(rgb=np.full((4, 4, 3), 0.5, np.float32), depth=np.full((4, 4), np.inf, np.float32),
               normal=np.zeros((4, 4, 3), np.float32), prim_id=np.full((4, 4), -1, np.int32))
    assert trust.verdict({"mode": "whitted", "shift_agreement": 1.0}, ok) == (True, "")
    nan = Frame(rgb=ok.rgb.copy(), depth=ok.depth, normal=ok.normal, prim_id=ok.prim_id)
    nan.rgb[1, 2] = np.nan
    t, why = trust.verdict({"mode": "whitted"}, nan)
    assert not t and "non-finite" in why and "1 px" in why
    # a low abs_agreement alone does not make a reference untrusted
    assert trust.verdict({"mode": "whitted", "abs_agreement": 0.2}, ok)[0]
    assert not trust.verdict({"mode": "visibility", "shift_agreement": 0.9}, ok)[0]
    assert not trust.verdict({"mode": "path", "path_rse": 0.5}, ok)[0]
    assert not trust.verdict({"mode": "path", "path_rse": None}, ok)[0]
    assert trust.verdict({"mode": "path", "path_rse": 0.01}, ok)[0]
    assert trust.psnr(np.zeros(3), np.full(3, 0.1)) == pytest.approx(20.0)


def test_path_noise_decides_trust():
    cam = Camera(eye=(0.5, -3.0, 4.0), target=(0.0, 0.0, 0.0), fov_y=45.0, width=12, height=12)
    scene = Scene("pn", cam, (quad(half=6.0),), (PointLight((0.7, 0.4, 2.0), (9.0, 7.0, 5.0)),))
    calm = render_reference(scene, "path", spp=64)
    assert calm.meta["trusted"] and 0 < calm.meta["path_rse"] < 0.05, calm.meta
    noisy = render_reference(_mixed_scene(12), "path", spp=4)   # mirror + Phong at 4 spp
    assert not noisy.meta["trusted"] and "relative standard error" in noisy.meta["untrusted_reason"]
    one = render_reference(scene, "path", spp=1)
    assert not one.meta["trusted"] and "no variance" in one.meta["untrusted_reason"]


# ------------------------------------------------------------------ the codec (issue 10.2)
@pytest.fixture(scope="module")
def small_ref():
    return render_reference(_mixed_scene(12), "visibility")


def test_codec_roundtrip_atomic_and_not_written_through_links(tmp_path, small_ref):
    import os

    p = PROVIDER.save(small_ref, tmp_path / "a.npz", key="scene-a")
    back = PROVIDER.load(p, key="scene-a")
    assert back.meta == small_ref.meta and back.meta["trusted"] in (True, False)
    assert np.array_equal(back.frame.prim_id, small_ref.frame.prim_id)
    assert PROVIDER.load(p).mode == "visibility"  # no key: verified, any key
    assert [q.name for q in tmp_path.iterdir()] == ["a.npz"]  # no temp file left behind
    link = tmp_path / "link.npz"
    os.link(p, link)
    other = render(_mixed_scene(12).translated((0.3, 0, 0)), "visibility")
    PROVIDER.save(other, p, key="scene-a2")  # rewrite: a new inode, the link keeps the old one
    assert PROVIDER.load(link, key="scene-a").meta == small_ref.meta
    assert PROVIDER.load(p, key="scene-a2").meta["scene_key"] != small_ref.meta["scene_key"]


def _corruptions(good: Path, other: Path):
    data = good.read_bytes()
    yield "empty", b"", "0 bytes"
    yield "truncated", data[: len(data) // 2], "unreadable"
    yield "garbage", bytes(np.random.default_rng(3).integers(0, 256, len(data), dtype=np.uint8)), "unreadable"
    yield "other-key", other.read_bytes(), "key"


def test_codec_refuses_bad_files_naming_them(tmp_path, small_ref):
    good = PROVIDER.save(small_ref, tmp_path / "good.npz", key="scene-a")
    other = PROVIDER.save(small_ref, tmp_path / "other.npz", key="scene-b")  # valid, another key
    for name, data, why in _corruptions(good, other):
        bad = tmp_path / f"{name}.npz"
        bad.write_bytes(data)
        with pytest.raises(ReferenceCorrupt) as e:
            PROVIDER.load(bad, key="scene-a")
        msg = str(e.value)
        assert msg.startswith(str(bad)) and why in msg and "\n" not in msg, (name, msg)
    # checksum: a valid zip whose array changed after writing
    with np.load(good) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["frame_prim_id"] = arrays["frame_prim_id"].copy()
    arrays["frame_prim_id"][0, 0] += 1
    flipped = tmp_path / "flipped.npz"
    np.savez_compressed(flipped, **arrays)
    with pytest.raises(ReferenceCorrupt, match="checksum"):
        PROVIDER.load(flipped, key="scene-a")
    # a format-1 entry (no key, no checksum) is refused, not trusted
    old = tmp_path / "old.npz"
    np.savez_compressed(old, frame_depth=arrays["frame_depth"],
                        header=np.frombuffer(b'{"mode": "visibility", "spp": 1, "meta": {}}', np.uint8))
    with pytest.raises(ReferenceCorrupt, match="format"):
        load_reference(old)
    with pytest.raises(FileNotFoundError):
        PROVIDER.load(tmp_path / "missing.npz")


# ------------------------------------------------------------------ identity and provider (issue 11)
def test_source_hash_follows_the_reference_source(tmp_path):
    import shutil

    from rastray.impls.mitsuba_reference import identity

    pkg = Path(identity.__file__).parent
    copy = tmp_path / "pkg"
    shutil.copytree(pkg, copy, ignore=shutil.ignore_patterns("__pycache__"))
    assert source_sha256(copy) == source_sha256() == PROVIDER.identity()["source_sha256"]
    before = source_sha256(copy)
    phong = copy / "phong.py"
    phong.write_text(phong.read_text().replace("(e + 2.0) * 0.5", "(e + 1.0) * 0.5"))
    assert source_sha256(copy) != before
    (copy / "phong.py").write_text((pkg / "phong.py").read_text())
    assert source_sha256(copy) == before
    (copy / "extra.py").write_text("# a new module counts too\n")
    assert source_sha256(copy) != before


_IDENTITY_SCRIPT = r"""
import sys
from rastray.impls.base import reference_provider
p = reference_provider("reference")
ident = p.identity()
assert p.name == "mitsuba_reference" and ident["source_sha256"], ident
assert "drjit" not in sys.modules and "mitsuba" not in sys.modules, "identity imported Mitsuba"
print(p.default_max_depth)
"""


def test_provider_is_registered_and_identity_is_light():
    import subprocess
    import sys

    from rastray.impls import base
    from rastray.impls.mitsuba_reference import DEFAULT_MAX_DEPTH, MitsubaSettings

    assert base.reference_provider() is PROVIDER
    with pytest.raises(KeyError, match="no reference provider"):
        base.reference_provider("nope")
    r = subprocess.run([sys.executable, "-c", _IDENTITY_SCRIPT], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    # the reference's max_depth default lives in one place
    assert int(r.stdout.strip()) == PROVIDER.default_max_depth == DEFAULT_MAX_DEPTH
    assert MitsubaSettings().max_depth == DEFAULT_MAX_DEPTH


def test_provider_render_uses_its_default_depth():
    cam = Camera(eye=(0.0, 0.0, 5.0), target=(0.0, 0.0, 0.0), fov_y=20.0, width=9, height=9)
    scene = Scene("d", cam, (quad(half=4.0, material=Mirror()),), (PointLight((0, 0, 3), (1, 1, 1)),))
    ref = PROVIDER.render(scene, "whitted")
    assert ref.meta["max_depth"] == PROVIDER.default_max_depth
    assert PROVIDER.render(scene, "whitted", max_depth=2).meta["max_depth"] == 2


def test_no_import_cycle_between_reference_and_scalar():
    import ast

    from rastray.impls.mitsuba_reference import scalar

    def imported(mod):
        tree = ast.parse(Path(mod.__file__).read_text())
        return {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.level == 1}

    assert "reference" not in imported(scalar)


def test_telephoto_view_from_afar_holds():
    # the eye 1e4 in front of the lit scene with a narrow lens: with the origin at the eye and
    # Mitsuba's float32 camera rays this reference was 25 dB from a float64 raytracer; the frame
    # origin at the scene's box and float64 primary rays bring it to the float32 floor
    from rastray.harness.metrics import psnr

    scene = lit_scene()
    cam = scene.camera
    dist = 1e4
    f = cam.basis()[0]
    near_dist = float(np.linalg.norm(np.asarray(cam.eye) - cam.target))
    fov = math.degrees(2 * math.atan(math.tan(math.radians(cam.fov_y) / 2) * near_dist / dist))
    tele = scene.replace(camera=cam.replace(eye=tuple(np.asarray(cam.target) - f * dist), fov_y=fov,
                                            near=dist / 2, far=2 * dist))
    ref = render_reference(tele, "whitted")
    lo, hi = tele.bounds()
    assert np.allclose(ref.meta["frame_offset"], -np.clip(tele.camera.eye, lo, hi))
    truth = _warp(tele, "float64")
    assert truth.rgb.max() > 1.0 and np.ptp(truth.prim_id) > 50
    assert psnr(truth.rgb, ref.frame.rgb) >= 60.0, psnr(truth.rgb, ref.frame.rgb)
    assert np.mean(truth.prim_id == ref.frame.prim_id) >= 0.995
    assert ref.meta["trusted"], ref.meta["untrusted_reason"]


@needs_llvm  # the chunking is the vectorised path's (scalar_rgb traces ray by ray)
def test_whitted_in_chunks_equals_one_launch(monkeypatch):
    from rastray.impls.mitsuba_reference import reference as R

    scene = _mixed_scene(12)
    whole = render(scene, "whitted", spp=4, max_depth=3)
    monkeypatch.setattr(R, "MAX_LANES", 64)  # 16 whole pixels per launch: 9 launches
    parts = render(scene, "whitted", spp=4, max_depth=3)
    assert whole.frame.rgb.max() > 0.1
    assert np.array_equal(whole.frame.rgb, parts.frame.rgb)
    assert np.array_equal(whole.frame.prim_id, parts.frame.prim_id)
