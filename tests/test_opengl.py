"""opengl (moderngl on Mesa llvmpipe via EGL): visibility against Mitsuba, depth against closed
forms, shading against warp_rasterizer (same model and settings) and Mitsuba's Whitted reference,
the shared sample positions, uvs of meshes without uvs, unsupported and unavailable cases.
Scenes are tiny."""
from __future__ import annotations


import numpy as np
import pytest

from rastray.impls import base
from rastray.impls.opengl import OpenGLRenderer, OpenGLSettings
from rastray.scenes import Camera, Checker, Diffuse, Mesh, PointLight, Scene, Sphere, sample_offsets
from rastray.scenes.generators import make

N = 48

ok, why = OpenGLRenderer.available()
pytestmark = pytest.mark.skipif(not ok, reason=f"opengl unavailable: {why}")  # EGL is an optional system library


def _render(scene, cls=OpenGLRenderer, **settings):
    r = cls(cls.Settings(**settings))
    r.setup(scene)
    r.render()
    f = r.frame()
    r.close()
    return f


def _ref(scene, mode, spp=1):
    from rastray.impls.mitsuba_reference import render_reference

    return render_reference(scene, mode, spp, max_depth=2)


def _interior(prim):
    """Pixels whose 3x3 neighbourhood in the reference shows one primitive (off boundaries)."""
    p = np.pad(prim, 1, mode="edge")
    same = np.ones(prim.shape, bool)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            same &= p[1 + dy:1 + dy + prim.shape[0], 1 + dx:1 + dx + prim.shape[1]] == prim
    return same & (prim >= 0)


def _psnr(ref, test):
    """PSNR in dB: the project's one definition (linear radiance, peak 1.0)."""
    from rastray.harness.metrics import psnr as _metrics_psnr

    return _metrics_psnr(np.asarray(ref, np.float64), np.asarray(test, np.float64))


def test_registered_with_an_honest_context():
    assert "opengl" in base.names(), base.broken()
    from rastray.impls.opengl.context import probe

    good, info = probe()
    assert good and "GL" in info, info


# ---------------------------------------------------------------- visibility vs Mitsuba
@pytest.mark.parametrize("name", ["box_room", "procedural_mesh"])
def test_visibility_matches_mitsuba(name):
    sc = make(name, width=N, height=N)
    assert "spheres" not in sc.requires
    f = _render(sc, shadows="none")
    ref = _ref(sc, "visibility").frame
    inner = _interior(ref.prim_id)
    assert inner.sum() > 0.3 * inner.size, "too few interior pixels to judge"
    agree = (f.prim_id == ref.prim_id)[inner].mean()
    assert agree >= 0.999, f"{name}: prim_id agreement {agree:.5f} off boundaries"
    assert (f.prim_id == ref.prim_id).mean() >= 0.99
    np.testing.assert_array_equal(np.isinf(f.depth), ref.prim_id < 0)
    same = inner & (f.prim_id == ref.prim_id)
    rel = np.abs(f.depth[same].astype(np.float64) - ref.depth[same]) / ref.depth[same]
    assert rel.max() < 1e-4, float(rel.max())
    np.testing.assert_allclose(f.normal[same], ref.normal[same], atol=2e-3)


# ---------------------------------------------------------------- depth: closed forms
def test_depth_of_a_tilted_plane_is_the_ray_plane_distance():
    cam = Camera(eye=(0.3, 0.2, 4.0), target=(0.0, 0.0, 0.0), fov_y=40, width=40, height=32, near=0.1, far=50)
    n = np.array([0.2, 0.3, 1.0])
    n /= np.linalg.norm(n)
    u = np.cross(n, [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    quad = np.array([-3 * u - 3 * v, 3 * u - 3 * v, 3 * u + 3 * v, -3 * u + 3 * v]) + 0.1 * n
    sc = Scene(name="plane", camera=cam, shapes=(Mesh(positions=quad, indices=[[0, 1, 2], [0, 2, 3]]),))
    f = _render(sc)
    o, d = cam.rays(1)
    d = d[:, :, 0]
    t = (0.1 - n @ o) / (d @ n)
    want = t * (d @ cam.basis()[0])
    assert np.isfinite(f.depth).all()
    np.testing.assert_allclose(f.depth, want, rtol=2e-6)
    np.testing.assert_allclose(np.abs(f.normal @ n), 1.0, atol=1e-6)


def _plane_distances(level):
    """Distance of each face plane of the unit icosphere from its centre."""
    from rastray.impls.warp_rasterizer.vertex import icosphere

    v, f = icosphere(level)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return np.abs(np.einsum("ij,ij->i", n, a))


def test_depth_of_a_sphere_is_the_inscribed_tessellation_of_the_closed_form():
    cam = Camera(eye=(0.0, 0.0, 5.0), target=(0.0, 0.0, 0.0), fov_y=30, width=N, height=N, near=0.1, far=50)
    r = 1.0
    sc = Scene(name="ball", camera=cam, shapes=(Sphere(center=(0.0, 0.0, 0.0), radius=r),))
    o, d = cam.rays(1)
    d = d[:, :, 0]
    b = d @ o
    disc = b * b - (o @ o - r * r)
    hit = disc > 0
    t = -b - np.sqrt(np.where(hit, disc, 0.0))
    want = t * (d @ cam.basis()[0])
    cos = -np.einsum("ijk,ijk->ij", d, (o + t[..., None] * d) / r)
    errs = []
    for level in (3, 5):
        f = _render(sc, tessellation=level)
        both = hit & (f.prim_id == 0) & (cos > 0.5)
        assert both.sum() > 0.2 * both.size
        e = f.depth[both] - want[both]
        # the icosphere is inscribed: never in front of the sphere; behind it by at most the
        # deepest cap over a face, over the cosine of incidence (< 2 here)
        sagitta = r * (1 - _plane_distances(level).min())  # deepest cap over one face
        assert e.min() > -1e-5 and e.max() < 2.2 * sagitta, (level, e.min(), e.max(), sagitta)
        errs.append(float(np.abs(e).mean()))
    assert errs[1] < errs[0] / 4, errs  # the tessellation knob does what it says


# ---------------------------------------------------------------- shading
@pytest.mark.parametrize("name,params", [
    ("box_room", {}), ("phong_spheres", {}), ("earth_sphere", {}), ("planar_mirror", {}),
    ("spheres_checker", {"n_spheres": 3}), ("vertex_color_triangle", {})])
def test_lit_matches_warp_rasterizer_at_the_same_settings(name, params):
    """The same Whitted model, shadow-map faces, bias, PCF, mirrors and samples: the images
    differ only by float32 rounding and rasterizer rounding at a few edges."""
    sc = make(name, width=N, height=N, **params)
    common = dict(shadow_map_size=256, pcf=3, spp=1)
    g = _render(sc, **common)
    w = _render(sc, cls=base.get("warp_rasterizer"), threads=1, **common)
    assert w.rgb.max() > 0.05 and w.rgb.std() > 0.01, "the image must be non-trivial"
    p = _psnr(w.rgb, g.rgb)
    assert p >= 60, f"{name}: {p:.1f} dB against warp_rasterizer"
    assert (g.prim_id == w.prim_id).mean() >= 0.999


@pytest.mark.parametrize("name", ["box_room", "phong_spheres", "earth_sphere", "planar_mirror"])
def test_lit_matches_mitsuba_whitted(name):
    sc = make(name, width=N, height=N)
    ref = _ref(sc, "whitted").frame.rgb
    assert ref.max() > 0.05 and ref.std() > 0.01, "reference must be non-trivial"
    f = _render(sc, shadow_map_size=512)
    err = float(np.sqrt(np.mean((f.rgb - ref) ** 2)))
    assert err < 0.01 * max(1.0, float(ref.max())), (name, err)
    assert (np.abs(f.rgb - ref).max(-1) > 0.05).mean() < 0.01, name


def test_supersampling_matches_the_antialiased_reference():
    sc = make("box_room", width=32, height=32)
    ref = _ref(sc, "whitted", spp=4).frame.rgb
    f4 = _render(sc, spp=4, shadow_map_size=512)
    f1 = _render(sc, spp=1, shadow_map_size=512)
    assert float(np.sqrt(np.mean((f4.rgb - ref) ** 2))) < 0.01
    for aov in ("depth", "normal", "prim_id"):
        np.testing.assert_array_equal(getattr(f1, aov), getattr(f4, aov), err_msg=aov)


# ---------------------------------------------------------------- sample positions
@pytest.mark.parametrize("spp", [1, 4, 9])
def test_ssaa_samples_sit_on_the_shared_pattern(spp):
    """An unlit white triangle with slanted edges: each pixel's value is exactly the fraction of
    the shared samples (x + ox, y + oy) inside it (no sample lies on an edge)."""
    W, H = 24, 20
    cam = Camera(eye=(0.0, 0.0, 0.0), target=(0.0, 0.0, -1.0), fov_y=50, width=W, height=H, near=0.1, far=10)
    img = np.array([[3.37, 1.21], [21.13, 5.53], [7.71, 18.29]])  # image positions, px
    t = cam.tan_half_fov
    world = np.stack([(2 * img[:, 0] / W - 1) * t * cam.aspect, (1 - 2 * img[:, 1] / H) * t,
                      -np.ones(3)], axis=1)
    sc = Scene(name="tri", camera=cam,
               shapes=(Mesh(positions=world, indices=[[0, 1, 2]], material=Diffuse((1.0, 1.0, 1.0))),))
    f = _render(sc, spp=spp)
    off = sample_offsets(spp)
    ys, xs = np.mgrid[0:H, 0:W]
    px = xs[..., None] + off[:, 0]
    py = ys[..., None] + off[:, 1]
    inside = np.ones(px.shape, bool)
    for a, b in ((0, 1), (1, 2), (2, 0)):
        e = (img[b, 0] - img[a, 0]) * (py - img[a, 1]) - (img[b, 1] - img[a, 1]) * (px - img[a, 0])
        assert np.abs(e).min() > 1e-3  # no sample on an edge: the expectation is exact
        inside &= e > 0
    want = inside.mean(-1)
    assert 0 < (want == 1).sum() and ((want > 0) & (want < 1)).sum() > (10 if spp > 1 else -1)
    np.testing.assert_allclose(f.rgb[..., 0], want, atol=1e-6)
    centre = (px[..., 0] * 0 + xs + 0.5, ys + 0.5)
    ins_c = np.ones((H, W), bool)
    for a, b in ((0, 1), (1, 2), (2, 0)):
        ins_c &= (img[b, 0] - img[a, 0]) * (centre[1] - img[a, 1]) - (img[b, 1] - img[a, 1]) * (centre[0] - img[a, 0]) > 0
    np.testing.assert_array_equal(f.prim_id == 0, ins_c)  # AOVs: the pixel centre


def test_mesh_without_uvs_uses_barycentric_uv_as_mitsuba():
    cam = Camera(eye=(0.0, 0.0, 3.0), target=(0.0, 0.0, 0.0), fov_y=40, width=N, height=N, near=0.1, far=10)
    quad = np.array([[-1.0, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]])
    chk = Checker((0.9, 0.8, 0.7), (0.1, 0.2, 0.3), scale=4.0)
    sc = Scene(name="nouv", camera=cam, shapes=(Mesh(positions=quad, indices=[[0, 1, 2], [0, 2, 3]],
                                                     material=Diffuse(chk)),))
    f = _render(sc)
    ref = _ref(sc, "visibility")
    u, v = ref.uv[..., 0] * 4.0, ref.uv[..., 1] * 4.0
    fu, fv = u - np.floor(u), v - np.floor(v)
    want = np.where(((fu > 0.5) == (fv > 0.5))[..., None], chk.color0, chk.color1)
    far_from_edge = (np.abs(fu - 0.5) > 0.05) & (np.abs(fv - 0.5) > 0.05) & (fu > 0.05) & (fv > 0.05) \
        & (fu < 0.95) & (fv < 0.95) & (ref.frame.prim_id >= 0)
    assert far_from_edge.sum() > 0.2 * far_from_edge.size
    assert len(np.unique(f.rgb[far_from_edge].round(3), axis=0)) == 2  # both checker colours show
    np.testing.assert_allclose(f.rgb[far_from_edge], want[far_from_edge], atol=1e-6)


# ---------------------------------------------------------------- unsupported, unavailable
def test_what_gl_cannot_hold_is_unsupported_and_named():
    sc = make("box_room", width=16, height=16)
    many = sc.replace(lights=tuple(PointLight(position=(0.05 * i, 1.5, 0.4)) for i in range(15)))
    r = OpenGLRenderer()
    missing = r.supports(many)  # 2 + 15 shadow atlases > 16 texture units
    assert missing and "texture units" in missing[0], missing
    with pytest.raises(base.RenderError, match="texture units"):
        r.setup(many)
    assert not OpenGLRenderer(OpenGLSettings(shadows="none")).supports(many)
    big = OpenGLRenderer(OpenGLSettings(shadow_map_size=8192))  # a 3 x 2 atlas of 24576 x 16384
    assert any("shadow_map_size" in m for m in big.supports(sc)), big.supports(sc)
    assert not OpenGLRenderer(OpenGLSettings(shadow_map_size=4096)).supports(sc)


def _mirror_ball_in_box():
    """A mirror ball off-centre in a box of six constant-colour unlit walls: a cube map from
    the ball's centre sees what the ball reflects, up to parallax at the wall edges."""
    from rastray.scenes import Mirror

    walls = []
    colours = [(0.9, 0.2, 0.2), (0.2, 0.9, 0.2), (0.2, 0.2, 0.9), (0.9, 0.9, 0.2), (0.2, 0.9, 0.9),
               (0.9, 0.2, 0.9)]
    h = 10.0
    for axis in range(3):
        for sign in (1.0, -1.0):
            u, v = [a for a in range(3) if a != axis]
            p = np.zeros((4, 3))
            p[:, axis] = sign * h
            p[:, u] = [-h, h, h, -h]
            p[:, v] = [-h, -h, h, h]
            walls.append(Mesh(positions=p, indices=[[0, 1, 2], [0, 2, 3]], material=Diffuse(colours[len(walls)])))
    c = np.array([3.0, 2.0, -1.0])
    ball = Sphere(center=tuple(c), radius=0.5, material=Mirror((1.0, 1.0, 1.0)))
    cam = Camera(eye=tuple(c + (0.3, 0.4, 2.5)), target=tuple(c), fov_y=30, width=N, height=N, near=0.05, far=100)
    return Scene(name="ball_in_box", camera=cam, shapes=(*walls, ball))


def test_curved_mirrors_use_cube_maps_and_black_without_reflections():
    sc = _mirror_ball_in_box()
    assert "mirror_curved" in sc.requires
    ref = _ref(sc, "whitted").frame.rgb
    ball = _ref(sc, "visibility").frame.prim_id == sc.prim_offsets[-1]
    assert ball.sum() > 150
    errs = {}
    for refl in ("auto", "cube_map", "none"):
        r = OpenGLRenderer(OpenGLSettings(reflections=refl, cube_map_size=64))
        r.setup(sc)
        r.render()
        f, st = r.frame(), r.stats()
        r.close()
        inner = ball & (f.prim_id == sc.prim_offsets[-1])  # off the tessellated silhouette
        errs[refl] = float(np.sqrt(np.mean((f.rgb[inner] - ref[inner]) ** 2)))
        assert st["cube_faces"] == (0 if refl == "none" else 6)
        if refl == "none":
            assert f.rgb[inner].max() == 0.0
    assert errs["auto"] == errs["cube_map"]
    assert errs["auto"] < 0.2 * errs["none"], errs


def test_unavailable_without_moderngl(monkeypatch):
    import sys

    from rastray.impls.opengl import context

    monkeypatch.setattr(context, "_PROBE", None)
    monkeypatch.setitem(sys.modules, "moderngl", None)  # import raises ImportError
    good, why = OpenGLRenderer.available()
    assert not good and "moderngl" in why
    monkeypatch.setattr(context, "_PROBE", None)  # the next caller probes again
