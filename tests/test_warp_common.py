"""rastray.impls.warp_common, the layer both Warp renderers shade through: the BRDFs and light
evaluation against their closed forms in both precisions, the uv rule, the occlusion query
against brute force, and both renderers giving the same radiance where their visibility agrees."""
import math

import numpy as np
import pytest
import warp as wp

from rastray.impls.warp_common import F32, F64, init, named, shading
from rastray.impls.warp_common.materials import (DIRECTIONAL, PHONG, POINT, make_lights, make_materials,
                                                 materials_struct, lights_struct)
from rastray.scenes import Camera, Checker, Diffuse, DirectionalLight, Mesh, Phong, PointLight, Scene

init()


def _brdf_kernel(T):
    M = materials_struct(T)
    brdf = shading.brdf(T, True)

    def k(m: M, shape: wp.array(dtype=wp.int32), n: wp.array(dtype=T.vec3), wi: wp.array(dtype=T.vec3),
          wo: wp.array(dtype=T.vec3), out: wp.array(dtype=T.vec3)):
        i = wp.tid()
        s = shape[i]
        out[i] = brdf(m, s, m.kd[s], n[i], wi[i], wo[i])

    return wp.kernel(named(k, f"test_brdf_{T.sfx}"), module="unique")


def _unit(rng, n):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


@pytest.mark.parametrize("T", [F32, F64], ids=["float32", "float64"])
def test_brdf_is_lambert_plus_normalized_phong(T):
    sc = Scene("m", Camera(), shapes=(
        Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], material=Diffuse((0.6, 0.3, 0.1))),
        Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]],
             material=Phong(kd=(0.4, 0.2, 0.1), ks=(0.3, 0.5, 0.2), exponent=20.0))))
    mats = make_materials(T, sc)
    assert mats.kind.numpy().tolist() == [0, PHONG]
    rng = np.random.default_rng(1)
    n = 256
    nn = np.tile([0.0, 0.0, 1.0], (n, 1))
    wi = np.abs(_unit(rng, n))  # upper hemisphere
    wo = 2 * wi[:, 2:3] * nn - wi + 0.3 * rng.normal(size=(n, 3))  # near the mirror direction
    wo[:, 2] = np.abs(wo[:, 2])
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    shape = np.arange(n, dtype=np.int32) % 2
    out = wp.zeros(n, dtype=T.vec3)
    a = lambda x: wp.array(np.ascontiguousarray(x, dtype=T.np), dtype=T.vec3)  # noqa: E731
    wp.launch(_brdf_kernel(T), dim=n, inputs=[mats, wp.array(shape, dtype=wp.int32), a(nn), a(wi), a(wo), out])
    got = out.numpy()
    kd = np.array([[0.6, 0.3, 0.1], [0.4, 0.2, 0.1]])[shape]
    r = 2 * wi[:, 2:3] * nn - wi
    lobe = (20 + 2) / (2 * math.pi) * np.maximum(0, np.sum(r * wo, 1)) ** 20
    want = kd / math.pi + (shape == 1)[:, None] * np.array([0.3, 0.5, 0.2]) * lobe[:, None]
    assert np.ptp(lobe[shape == 1]) > 1.0  # the data exercises the lobe
    np.testing.assert_allclose(got, want, rtol=1e-5 if T is F32 else 1e-12, atol=1e-7 if T is F32 else 1e-15)


def _incidence_kernel(T):
    L = lights_struct(T)
    inc = shading.incidence(T, True)

    def k(lights: L, p: wp.array(dtype=T.vec3), wi_out: wp.array2d(dtype=T.vec3), e_out: wp.array2d(dtype=T.vec3)):
        i = wp.tid()
        for li in range(lights.count):
            wi, E = inc(lights, li, p[i])
            wi_out[i, li] = wi
            e_out[i, li] = E

    return wp.kernel(named(k, f"test_incidence_{T.sfx}"), module="unique")


@pytest.mark.parametrize("T", [F32, F64], ids=["float32", "float64"])
def test_light_incidence_is_inverse_square_and_directional(T):
    lp, I, d, Ed = np.array([1.0, 3.0, -2.0]), np.array([5.0, 6.0, 7.0]), np.array([0.0, -1.0, 0.0]), (0.5, 0.25, 1.0)
    sc = Scene("l", Camera(), shapes=(Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]]),),
               lights=(PointLight(tuple(lp), tuple(I)), DirectionalLight(tuple(d), Ed)))
    lights = make_lights(T, sc)
    assert lights.kind.numpy().tolist() == [POINT, DIRECTIONAL]
    p = np.random.default_rng(2).uniform(-2, 2, (64, 3))
    wi = wp.zeros((64, 2), dtype=T.vec3)
    E = wp.zeros((64, 2), dtype=T.vec3)
    wp.launch(_incidence_kernel(T), dim=64, inputs=[lights, wp.array(p.astype(T.np), dtype=T.vec3), wi, E])
    v = lp - p
    r2 = np.sum(v * v, 1, keepdims=True)
    tol = 1e-5 if T is F32 else 1e-12
    np.testing.assert_allclose(wi.numpy()[:, 0], v / np.sqrt(r2), rtol=tol, atol=tol)
    np.testing.assert_allclose(E.numpy()[:, 0], I / r2, rtol=tol)
    np.testing.assert_allclose(wi.numpy()[:, 1], np.tile(-d, (64, 1)))
    np.testing.assert_allclose(E.numpy()[:, 1], np.tile(Ed, (64, 1)))


def test_uv_rule_barycentrics_without_uvs():
    uv_of = shading.mesh_uv(F64)

    @wp.kernel
    def k(uvs: wp.array(dtype=wp.vec2d), has: int, bary: wp.array(dtype=wp.vec2d), out: wp.array(dtype=wp.vec2d)):
        i = wp.tid()
        out[i] = uv_of(uvs, wp.vec3i(0, 1, 2), has, bary[i][0], bary[i][1])

    b = np.random.default_rng(3).dirichlet([1, 1, 1], 50)[:, 1:]
    uvs = np.array([[0.2, 0.1], [0.9, 0.3], [0.4, 0.8]])
    out = wp.zeros(50, dtype=wp.vec2d)
    for has in (0, 1):
        wp.launch(k, dim=50, inputs=[wp.array(uvs, dtype=wp.vec2d), has, wp.array(b, dtype=wp.vec2d), out])
        want = b if has == 0 else (1 - b.sum(1, keepdims=True)) * uvs[0] + b[:, :1] * uvs[1] + b[:, 1:] * uvs[2]
        np.testing.assert_allclose(out.numpy(), want, rtol=1e-12)


def test_occlusion_query_matches_brute_force():
    from rastray.harness import regions
    from rastray.impls.warp_common.occlusion import segments_blocked
    from rastray.scenes.generators import make

    sc = make("box_room", width=8, height=8)
    meshes = [m for m in sc.shapes if isinstance(m, Mesh)]
    rng = np.random.default_rng(4)
    lo, hi = sc.bounds()
    o = rng.uniform(lo, hi, (3000, 3))
    w = _unit(rng, 3000)
    tmax = rng.uniform(0.1, 3.0, 3000)
    got = segments_blocked(meshes, o, w, tmax)
    want = np.zeros(3000, bool)
    for m in meshes:
        want |= regions._segment_blocked_mesh(o, w, tmax, m)
    assert 0.1 < want.mean() < 0.9  # non-trivial
    assert (got == want).mean() >= 0.999  # float32 BVH vs float64 brute force: grazing cases only


def _lit_plane(uvs):
    """A Phong square (checker kd) under a point and a directional light, seen from above."""
    pos = [[-1, 0, -1], [1, 0, -1], [1, 0, 1], [-1, 0, 1]]
    mat = Phong(kd=Checker((0.7, 0.5, 0.3), (0.1, 0.2, 0.4), scale=4), ks=(0.3, 0.3, 0.3), exponent=30)
    m = Mesh(pos, [[0, 2, 1], [0, 3, 2]], uvs=[[0, 0], [1, 0], [1, 1], [0, 1]] if uvs else None, material=mat)
    cam = Camera(eye=(0.3, 2.0, 1.2), target=(0, 0, 0), fov_y=50, width=40, height=40)
    return Scene("lit_plane", cam, shapes=(m,), lights=(PointLight((0.5, 1.5, 0.5), (3, 3, 3)),
                                                         DirectionalLight((0.3, -1.0, 0.2), (0.4, 0.4, 0.4))))


@pytest.mark.parametrize("uvs", [True, False], ids=["uvs", "no_uvs"])
def test_both_renderers_shade_the_same(uvs):
    """Where both see the same triangle (interior pixels), the radiance is the same function
    of the same point: the shared BRDF, texture rule and lights (float32 rounding apart)."""
    from rastray.impls.warp_rasterizer import RasterizerSettings, WarpRasterizer
    from rastray.impls.warp_raytracer import RaytracerSettings, WarpRaytracer

    sc = _lit_plane(uvs)
    frames = []
    for cls, s in ((WarpRaytracer, RaytracerSettings()), (WarpRasterizer, RasterizerSettings(shadows="none"))):
        r = cls(s)
        r.setup(sc)
        r.render()
        frames.append(r.frame())
        r.close()
    a, b = frames
    hit = (a.prim_id >= 0) & (a.prim_id == b.prim_id)
    assert hit.mean() > 0.5 and a.rgb[hit].std() > 0.05  # non-trivial: checker + highlight
    # checker edges: a sample a few ulps either side of an edge may take the other colour
    close = np.abs(a.rgb - b.rgb).max(-1) <= 2e-4 * np.maximum(a.rgb.max(-1), 1.0)
    assert close[hit].mean() >= 0.99, close[hit].mean()


def test_warp_is_started_in_one_place():
    """One quiet start-up for every Warp user: no ``wp.init()`` outside warp_common.runtime,
    and no Warp kernel in the harness."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    inits = [str(p.relative_to(root)) for d in ("impls", "harness", "scenes", "reports")
             for p in (root / d).rglob("*.py") if "wp.init()" in p.read_text()]
    assert inits == ["impls/warp_common/runtime.py"], inits
    assert not [p for p in (root / "harness").rglob("*.py") if "@wp.kernel" in p.read_text()]
