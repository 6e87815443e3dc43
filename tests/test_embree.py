"""embree (Embree 4 through embreex, numpy shading): the Mitsuba visibility and whitted references,
closed forms, agreement with warp_raytracer, worker processes, unsupported and unavailable rows.
Scenes are tiny (<= 64 x 48), meshes only, built from the scene model."""
import multiprocessing as mp
import os
import sys

import numpy as np
import pytest

from rastray.impls import base
from rastray.impls.embree import EmbreeRenderer, EmbreeSettings
from rastray.scenes import (Camera, Checker, Diffuse, DirectionalLight, ImageTexture, Mesh, Mirror,
                            Phong, PointLight, Scene, VertexColors)


def render(scene, name="embree", **kw):
    cls = base.get(name)
    if name == "embree":
        kw.setdefault("threads", 1)
    r = cls(cls.Settings(**kw))
    stages = r.setup(scene)
    r.render()
    f = r.frame()
    stats = r.stats()
    r.close()
    return f, stages, stats


def psnr(ref, test):
    """PSNR in dB: the project's one definition (linear radiance, peak 1.0)."""
    from rastray.harness.metrics import psnr as _metrics_psnr

    return _metrics_psnr(np.asarray(ref, np.float64), np.asarray(test, np.float64))


def icosphere(subdiv=2, radius=1.0, center=(0, 0, 0)):
    import trimesh
    m = trimesh.creation.icosphere(subdivisions=subdiv, radius=radius)
    return np.asarray(m.vertices) * 1.0 + center, np.asarray(m.faces)


def ball(center, radius, material, subdiv=3, smooth=True, **kw):
    pos, tri = icosphere(subdiv, radius, center)
    nrm = (pos - np.asarray(center)) / radius if smooth else None
    return Mesh(pos, tri, normals=nrm, material=material, **kw)


def plane(y=-1.0, half=3.0, material=None, uvs=True):
    pos = [[-half, y, -half], [half, y, -half], [half, y, half], [-half, y, half]]
    return Mesh(positions=pos, indices=[[0, 2, 1], [0, 3, 2]],
                uvs=[[0, 0], [1, 0], [1, 1], [0, 1]] if uvs else None,
                material=material or Diffuse((0.6, 0.6, 0.6)))


# ------------------------------------------------------------------ scenes (meshes only)
def _visibility_scene():
    import pyvista as pv

    ant = pv.examples.load_ant().triangulate()
    pts = np.asarray(ant.points, dtype=np.float64)
    pts = (pts - pts.mean(0)) / np.ptp(pts, axis=0).max() * 2.2
    faces = np.asarray(ant.faces).reshape(-1, 4)[:, 1:]
    pos, tri = icosphere(3, 0.6, (1.2, 0.3, -0.5))
    cam = Camera(eye=(0.4, 2.0, 3.5), target=(0, 0, 0), fov_y=45, width=64, height=48)
    return Scene("vis", cam, shapes=(Mesh(pts, faces), Mesh(pos, tri), plane(-0.8)))


def _lit_scene(w=64, h=48):
    """Checker floor, a smooth Phong ball, a curved mirror ball, a faceted diffuse ball; a point
    and a directional light: shadows, Phong, checker, mirror, smooth normals."""
    cam = Camera(eye=(0, 1.5, 5), target=(0, 0, 0), width=w, height=h)
    return Scene("lit", cam, shapes=(
        plane(-1.0, 3.0, Diffuse(Checker((0.8, 0.8, 0.8), (0.1, 0.2, 0.1), scale=4))),
        ball((0, 0, 0), 1.0, Phong(kd=(0.6, 0.3, 0.2), ks=(0.4, 0.4, 0.4), exponent=20)),
        ball((1.6, -0.4, 0.8), 0.6, Mirror((0.9, 0.8, 0.7))),
        ball((-1.7, -0.3, 0.5), 0.5, Diffuse((0.2, 0.3, 0.8)), subdiv=2, smooth=False)),
        lights=(PointLight((2, 4, 3), (20, 20, 20)), DirectionalLight((0.3, -1, -0.2), (0.5, 0.4, 0.3))))


def _textured_scene():
    """Image texture on a floor with uvs and on a ball without (barycentric uv), vertex colours."""
    rng = np.random.default_rng(6)
    tex = ImageTexture(rng.uniform(0, 1, (8, 6, 3)).astype(np.float32))
    pos, tri = icosphere(2, 0.8, (0.9, 0.0, 0.0))
    nrm = (pos - [0.9, 0, 0]) / 0.8
    cam = Camera(eye=(0, 1.0, 4.5), target=(0, -0.2, 0), width=64, height=48)
    return Scene("tex", cam, shapes=(
        plane(-1.0, 3.0, Diffuse(tex)),
        ball((-1.0, 0.0, 0.0), 0.7, Diffuse(tex), subdiv=2, smooth=False),
        Mesh(pos, tri, normals=nrm, colors=np.abs(nrm), material=Diffuse(VertexColors())),
        Mesh(pos + [0, 0, -1.5], tri, normals=nrm, material=Phong((0.5, 0.5, 0.2), (0.5,) * 3, 30.0))),
        lights=(PointLight((1, 3, 3), (15, 15, 15)),))


def _checker_without_uvs():
    cam = Camera(eye=(0, 2.0, 3.0), target=(0, -1, 0), width=48, height=32)
    return Scene("checker_bary", cam, shapes=(
        plane(-1.0, 2.0, Diffuse(Checker((0.9, 0.5, 0.1), (0.1, 0.1, 0.6), scale=5)), uvs=False),
        ball((0.0, -0.4, 0.0), 0.5, Diffuse((0.7, 0.7, 0.7)))),
        lights=(DirectionalLight((0.2, -1.0, -0.3), (1.0, 1.0, 1.0)),))


def _mirror_box():
    """Two facing planar mirrors with a lit diffuse ball between them: deep bounces."""
    cam = Camera(eye=(0, 0.3, 2.5), target=(0, 0, -1), width=48, height=32)
    m1 = Mesh([[-2, -1, -1.5], [2, -1, -1.5], [2, 1.5, -1.5], [-2, 1.5, -1.5]], [[0, 1, 2], [0, 2, 3]],
              material=Mirror((0.9, 0.9, 0.9)))
    m2 = Mesh([[-2, -1, 3.0], [2, -1, 3.0], [2, 1.5, 3.0], [-2, 1.5, 3.0]], [[0, 2, 1], [0, 3, 2]],
              material=Mirror((0.8, 0.9, 0.9)))
    return Scene("mbox", cam, shapes=(m1, m2, plane(-1.0, 3.0, Diffuse(Checker(scale=6))),
                                      ball((0.3, -0.2, 0.4), 0.4, Diffuse((0.9, 0.4, 0.1)))),
                 lights=(PointLight((0, 1.2, 0.5), (6, 6, 6)),))


def _unlit_scene():
    return _textured_scene().replace(lights=())


# ------------------------------------------------------------------ registry, settings, rows
def test_registered_meshes_only_and_available():
    assert base.get("embree") is EmbreeRenderer
    assert (EmbreeRenderer.family, EmbreeRenderer.origin) == ("raytracing", "peer")
    feats = EmbreeRenderer.capabilities().features
    assert "spheres" not in feats
    assert {"meshes", "shadows", "phong", "mirror_curved", "image_texture", "vertex_colors",
            "smooth_normals", "unlit"} <= feats
    assert EmbreeRenderer.available() == (True, "")


def test_settings_defaults_and_validation():
    s = EmbreeSettings()
    assert (s.spp, s.threads, s.max_depth, s.robust, s.ray_offset, s.ray_epsilon, s.origin) == \
        (1, 0, 8, True, "scale_aware", 1e-4, "world")
    for bad in (dict(ray_offset="none"), dict(max_depth=-1), dict(spp=3), dict(ray_epsilon=-1.0),
                dict(robust=1), dict(threads=-1), dict(origin="eye")):
        with pytest.raises(ValueError):
            EmbreeSettings(**bad)


def test_spheres_are_an_unsupported_row():
    from rastray.harness import lifecycle
    from rastray.scenes.generators import make

    sc = make("spheres_checker", width=16, height=16, n_spheres=2)
    assert EmbreeRenderer().supports(sc) == ["spheres"]
    out = lifecycle.render("embree", {}, sc)
    assert out.status == "unsupported" and "spheres" in out.message
    with pytest.raises(base.RenderError, match="spheres"):  # never tessellated in secret
        EmbreeRenderer().setup(sc)


def test_unavailable_without_embreex(monkeypatch):
    from rastray.harness import lifecycle

    monkeypatch.setitem(sys.modules, "embreex", None)
    monkeypatch.setitem(sys.modules, "embreex.rtcore_scene", None)
    ok, why = EmbreeRenderer.available()
    assert not ok and "embreex" in why
    out = lifecycle.render("embree", {}, _checker_without_uvs())
    assert out.status == "unavailable" and "embreex" in out.message


# ------------------------------------------------------------------ Embree vs brute force
def test_closest_hits_match_the_exact_brute_force():
    from rastray.impls.embree import trace
    from rastray.scenes.stability.exact import intersect

    rng = np.random.default_rng(3)
    c = rng.uniform(-1, 1, (1500, 1, 3))
    pos, tri = (c + rng.normal(0, 0.15, (1500, 3, 3))).reshape(-1, 3), np.arange(4500).reshape(-1, 3)
    o = rng.uniform(-3, 3, (3000, 3))
    d = -o / np.linalg.norm(o, axis=1, keepdims=True) + 0.35 * rng.normal(size=(3000, 3))
    a = trace(pos, tri, o, d)
    b = intersect(pos, tri, o, d, method="watertight")          # float64, every triangle
    hit = b["prim"] >= 0
    assert 0.3 < hit.mean() < 0.95
    assert (a["prim"] == b["prim"]).mean() >= 0.999
    both = hit & (a["prim"] == b["prim"])
    # float32 error is relative to the coordinates' size (|o| ~ 3), not to t
    scale = np.linalg.norm(o[both], axis=1) + b["t"][both]
    assert np.max(np.abs(a["t"][both] - b["t"][both]) / scale) < 1e-6
    # Embree's barycentrics are ours and Mitsuba's: p = (1-u-v) A + u B + v C
    assert np.max(np.abs(a["u"][both] - b["u"][both])) < 1e-4
    assert np.max(np.abs(a["v"][both] - b["v"][both])) < 1e-4
    assert np.all(np.isinf(a["t"][a["prim"] < 0]))


@pytest.mark.parametrize("robust", [True, False])
def test_robust_leaks_no_ray_through_shared_edges_and_vertices(robust):
    """What the ``robust`` knob trades: without RTC_SCENE_FLAG_ROBUST rays aimed exactly at
    shared vertices and edges slip through the closed mesh (800 of 10248 measured)."""
    from rastray.impls.embree import trace

    pos, tri = icosphere(3)
    pos = pos * np.array([1.0, 0.7, 1.3]) + np.array([0.1, -0.2, 0.3])
    edges = np.unique(np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), axis=1), axis=0)
    targets = np.concatenate([pos, 0.5 * (pos[edges[:, 0]] + pos[edges[:, 1]])])
    origins = np.array([[0.1, -0.2, 0.3], [0.3, 0.1, 0.2], [-0.25, -0.3, 0.5], [0.0, 0.0, 0.0]])
    o = np.repeat(origins, len(targets), axis=0)
    d = np.tile(targets, (len(origins), 1)) - o   # rays aimed exactly at vertices and edges
    r = trace(pos, tri, o, d, robust=robust)
    assert len(o) > 3000
    leaks = int(np.count_nonzero(r["prim"] < 0))
    print(f"embree robust={robust}: {leaks} leaks of {len(o)} rays")
    if robust:
        assert leaks == 0
    else:
        assert leaks > 0


# ------------------------------------------------------------------ against Mitsuba
@pytest.fixture(scope="module")
def visibility_case():
    from rastray.impls.mitsuba_reference import render_reference

    sc = _visibility_scene()
    return sc, render_reference(sc, "visibility").frame


@pytest.mark.parametrize("robust", [True, False])
def test_visibility_matches_mitsuba_ray_intersect(visibility_case, robust):
    from rastray.harness.regions import boundary_mask, shape_ids

    sc, ref = visibility_case
    f, _, _ = render(sc, robust=robust)
    shape = shape_ids(ref.prim_id, sc.prim_offsets)
    inner = ~boundary_mask(shape) & (shape >= 0)
    assert inner.sum() > 1200 and len(np.unique(ref.prim_id[inner])) > 50  # non-trivial
    same = f.prim_id == ref.prim_id
    print(f"embree visibility robust={robust}: prim agreement {same[inner].mean():.5f} off boundaries")
    assert same[inner].mean() >= 0.999
    assert (f.prim_id < 0)[inner].sum() == 0  # no ray leaks through the meshes' shared edges
    both = (f.prim_id >= 0) & (ref.prim_id >= 0)
    rel = np.abs(f.depth[both & inner] - ref.depth[both & inner]) / ref.depth[both & inner]
    assert rel.max() <= 1e-5
    assert np.all(np.isinf(f.depth[f.prim_id < 0])) and np.all(f.normal[f.prim_id < 0] == 0)
    cos = np.sum(f.normal * ref.normal, axis=-1)   # face normals, not flipped
    assert cos[inner & same].min() > 1 - 1e-5


@pytest.mark.parametrize("name,make,kw,spp,max_depth", [
    ("lit", _lit_scene, {}, 1, 8),
    ("lit_epsilon", _lit_scene, dict(ray_offset="epsilon"), 1, 8),
    ("lit_camera_origin", _lit_scene, dict(origin="camera"), 1, 8),
    ("lit_aa", _lit_scene, {}, 4, 8),
    ("textures", _textured_scene, {}, 1, 8),
    ("checker_without_uvs", _checker_without_uvs, {}, 1, 8),
    ("unlit", _unlit_scene, {}, 1, 8),
    ("mirrors_d0", _mirror_box, {}, 1, 0),
    ("mirrors_d3", _mirror_box, {}, 1, 3),
])
def test_whitted_matches_mitsuba(name, make, kw, spp, max_depth):
    from rastray.impls.mitsuba_reference import render_reference

    sc = make()
    assert "spheres" not in sc.requires
    ref = render_reference(sc, "whitted", spp, max_depth=max_depth).frame
    f, _, _ = render(sc, spp=spp, max_depth=max_depth, **kw)
    assert ref.rgb.max() > 0.1 and np.std(ref.rgb) > 0.02  # non-trivial image
    value = psnr(ref.rgb, f.rgb)
    print(f"embree whitted {name}: PSNR {value:.1f} dB")
    assert value >= 50, f"{name}: PSNR {value:.1f} dB"
    both = (f.prim_id >= 0) & (ref.prim_id >= 0)
    assert (f.prim_id == ref.prim_id).mean() >= 0.995
    assert np.max(np.abs(f.depth[both] - ref.depth[both]) / ref.depth[both]) < 1e-5
    same = both & (f.prim_id == ref.prim_id)
    assert np.sum(f.normal * ref.normal, axis=-1)[same].min() > 1 - 1e-4  # interpolated, not flipped


# ------------------------------------------------------------------ against warp_raytracer
@pytest.mark.parametrize("make", [_lit_scene, _textured_scene, _mirror_box])
def test_agrees_with_warp_raytracer(make):
    sc = make()
    fe, _, se = render(sc)
    fw, _, sw = render(sc, "warp_raytracer")
    value = psnr(fw.rgb, fe.rgb)
    print(f"embree vs warp_raytracer {sc.name}: PSNR {value:.1f} dB, rays {se['rays']} vs {sw['rays']}")
    assert value >= 60
    assert (fe.prim_id == fw.prim_id).mean() >= 0.999
    # same model, same rays: the ray counts agree to the odd shadow ray at a grazing light
    assert abs(se["rays"] - sw["rays"]) <= 0.001 * sw["rays"]


# ------------------------------------------------------------------ far from the origin
def test_camera_relative_origin_keeps_far_scenes_exact():
    """float32 Embree 1e5 from the origin: "world" degrades as warp_raytracer's float32 does;
    "camera" (shifted by -eye in float64 first) renders what it renders at the origin."""
    sc = _lit_scene()
    near, _, _ = render(sc)
    far = sc.translated((1e5, 1e5, 1e5))
    world, _, _ = render(far)
    camera, _, _ = render(far, origin="camera")
    warp, _, _ = render(far, "warp_raytracer")
    print(f"1e5 from the origin: world {psnr(near.rgb, world.rgb):.1f} dB, camera "
          f"{psnr(near.rgb, camera.rgb):.1f} dB, warp_raytracer float32 {psnr(near.rgb, warp.rgb):.1f} dB")
    assert psnr(near.rgb, camera.rgb) >= 100 and np.array_equal(camera.prim_id, near.prim_id)
    assert psnr(near.rgb, world.rgb) < 40
    np.testing.assert_allclose(camera.depth[near.prim_id >= 0], near.depth[near.prim_id >= 0], rtol=1e-5)


# ------------------------------------------------------------------ closed forms
def _hit_points(sc, f):
    _, d = sc.camera.rays(1)
    d = d[:, :, 0]
    fwd = sc.camera.basis()[0]
    t = f.depth / (d @ fwd)
    return np.asarray(sc.camera.eye) + t[..., None] * d, d


@pytest.mark.parametrize("light", ["point", "directional"])
def test_lit_plane_closed_form(light):
    """One Lambert + Phong plane (no shadows needed): L = (kd/pi + ks (e+2)/(2 pi) cos^e a) E cos."""
    kd, ks, e = np.array([0.5, 0.4, 0.3]), np.array([0.3, 0.3, 0.3]), 12.0
    li = PointLight((0.5, 2.0, 0.3), (8, 6, 4)) if light == "point" else \
        DirectionalLight((0.3, -1.0, 0.2), (1.0, 0.8, 0.6))
    cam = Camera(eye=(0, 1.5, 3.0), target=(0, -1, 0), width=40, height=30)
    sc = Scene("plane", cam, shapes=(plane(-1.0, 2.5, Phong(tuple(kd), tuple(ks), e)),), lights=(li,))
    assert "shadows" not in sc.requires
    f, _, _ = render(sc)
    hit = f.prim_id >= 0
    assert 0.3 < hit.mean() < 1.0
    p, d = _hit_points(sc, f)
    p, d = p[hit], d[hit]
    n = np.array([0.0, 1.0, 0.0])
    if light == "point":
        dl = np.asarray(li.position) - p
        r2 = np.sum(dl * dl, axis=-1, keepdims=True)
        wi, E = dl / np.sqrt(r2), np.asarray(li.intensity) / r2
    else:
        wi = np.broadcast_to(-np.asarray(li.direction), p.shape)
        E = np.asarray(li.irradiance)
    cos = np.clip(np.sum(wi * n, axis=-1, keepdims=True), 0, None)
    r = 2 * cos * n - wi
    ca = np.clip(np.sum(r * -d, axis=-1, keepdims=True), 0, None)
    want = (kd / np.pi + ks * (e + 2) / (2 * np.pi) * ca ** e) * E * cos
    np.testing.assert_allclose(f.rgb[hit], want, rtol=2e-4, atol=1e-6)
    assert np.all(f.rgb[~hit] == 0)
    assert np.allclose(f.normal[hit], n)


def test_unlit_shows_albedo_and_mirror_multiplies_by_tint():
    f, _, _ = render(_checker_without_uvs().replace(lights=()))
    hit = f.prim_id >= 0
    albedos = np.array([(0.9, 0.5, 0.1), (0.1, 0.1, 0.6), (0.7, 0.7, 0.7)], np.float32)
    which = np.all(f.rgb[hit][:, None, :] == albedos[None], axis=-1)  # the albedos, exactly
    assert which.any(axis=1).all() and which.any(axis=0).all()
    assert np.all(f.rgb[~hit] == 0)
    # a planar mirror in front of a lit plane: each channel scales by the tint exactly
    def scene(tint):
        cam = Camera(eye=(0, 0.5, 3.0), target=(0, 0, 0), width=32, height=24)
        mirror = Mesh([[-1, -1, -0.5], [1, -1, -0.5], [1, 1, -0.5], [-1, 1, -0.5]], [[0, 1, 2], [0, 2, 3]],
                      material=Mirror(tint))
        return Scene("m", cam, shapes=(mirror, plane(-1.0, 4.0, Diffuse(Checker(scale=6)))),
                     lights=(DirectionalLight((0.0, -1.0, -0.3), (1.0, 1.0, 1.0)),))
    a, _, _ = render(scene((1.0, 1.0, 1.0)))
    b, _, _ = render(scene((0.5, 0.25, 0.75)))
    m = (a.prim_id >= 0) & (a.prim_id <= 1) & (a.rgb.max(axis=-1) > 0.01)
    assert m.sum() > 50
    np.testing.assert_allclose(b.rgb[m], a.rgb[m] * [0.5, 0.25, 0.75], rtol=1e-6)


def test_max_depth_cuts_mirror_paths_to_black():
    sc = _mirror_box()
    f0, _, s0 = render(sc, max_depth=0)
    f3, _, s3 = render(sc, max_depth=3)
    mirror = (f0.prim_id >= 0) & (f0.prim_id <= 3)  # prim ids 0..3: the two mirrors
    assert mirror.sum() > 100
    assert np.all(f0.rgb[mirror] == 0) and f3.rgb[mirror].max() > 0.05
    assert s3["rays"] > s0["rays"]


# ------------------------------------------------------------------ processes
def test_worker_processes_give_the_in_process_frame_and_clean_up():
    sc = _lit_scene(48, 40)
    one, _, s1 = render(sc, threads=1, spp=4)
    r = EmbreeRenderer(EmbreeSettings(threads=2, spp=4))
    stages = r.setup(sc)
    pool = r._pool
    assert stages["build_s"] > 0 and len(pool.procs) == 2
    r.render()
    two = r.frame()
    stats = r.stats()
    r.close()
    assert stats["parallel"] == "processes" and stats["rays"] == s1["rays"]
    for aov in base.AOVS:
        np.testing.assert_array_equal(getattr(one, aov), getattr(two, aov), err_msg=aov)
    # close() removes the buffers and keeps the processes for the next cell's pool
    assert not os.path.exists(pool.folder)
    from rastray.impls.embree import pool as pool_mod

    kept = [p.pid for p in pool.procs]
    assert all(p.poll() is None for p in pool.procs) and {p.pid for p in pool_mod._IDLE} >= set(kept)
    # the next pool takes them: another scene, the same processes, the frame of a fresh start
    sc2 = _mirror_box()
    fresh, _, _ = render(sc2, threads=1)
    r2 = EmbreeRenderer(EmbreeSettings(threads=2))
    r2.setup(sc2)
    assert sorted(p.pid for p in r2._pool.procs) == sorted(kept) and r2._pool.reused == 2
    r2.render()
    again = r2.frame()
    r2.close()
    for aov in base.AOVS:
        np.testing.assert_array_equal(getattr(fresh, aov), getattr(again, aov), err_msg=aov)
    procs = list(pool_mod._IDLE)
    pool_mod._close_idle()  # what the process's exit does
    assert procs and all(p.poll() is not None for p in procs) and not pool_mod._IDLE


def _render_in_daemon(q):
    from rastray.harness import lifecycle

    out = lifecycle.render("embree", {"threads": 2}, _mirror_box())
    q.put((out.status, out.message, out.stats.get("parallel"), float(out.frame.rgb.sum())
           if out.frame is not None else None))


def test_runs_inside_a_daemonic_worker_like_the_harness():
    """The run's cells live in daemonic processes, which multiprocessing forbids children:
    the pool starts its workers with subprocess, so Embree still gets both cores there."""
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(target=_render_in_daemon, args=(q,), daemon=True)
    p.start()
    status, msg, parallel, total = q.get(timeout=120)
    p.join(timeout=30)
    assert status == "ok", msg
    assert parallel == "processes" and total > 0


def _alive(pid) -> bool:
    try:
        with open(f"/proc/{pid}/status") as fh:
            return "(zombie)" not in fh.read()
    except FileNotFoundError:
        return False


def test_workers_exit_and_buffers_go_when_the_parent_is_killed():
    """A cell killed on timeout runs no close(): its workers see end-of-file and clean up."""
    import subprocess
    import time

    code = ("from rastray.scenes.generators import make\n"
            "from rastray.impls.embree import EmbreeRenderer, EmbreeSettings\n"
            "r = EmbreeRenderer(EmbreeSettings(threads=2))\n"
            "r.setup(make('box_room', width=16, height=16))\n"
            "r.render()\n"
            "print(r._pool.folder, *[p.pid for p in r._pool.procs], flush=True)\n"
            "import time; time.sleep(60)\n")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    folder, *pids = p.stdout.readline().split()
    assert os.path.isdir(folder) and len(pids) == 2 and all(_alive(q) for q in pids)
    p.kill()
    p.wait()
    deadline = time.time() + 20
    while time.time() < deadline and (os.path.exists(folder) or any(_alive(q) for q in pids)):
        time.sleep(0.05)
    assert not os.path.exists(folder) and not any(_alive(q) for q in pids)


def test_a_worker_error_is_a_render_error_and_the_pool_stays_in_step():
    r = EmbreeRenderer(EmbreeSettings(threads=2))
    r.setup(_mirror_box())
    r.render()
    good = r.frame()
    victim = r._pool.procs[1]
    victim.kill()
    victim.wait()
    with pytest.raises(base.RenderError, match="exited"):
        r.render()
    r.close()
    assert good.rgb.max() > 0
