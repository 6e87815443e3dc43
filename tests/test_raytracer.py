"""warp_raytracer: closed forms, brute force vs BVH, watertightness, precision, and the Mitsuba
visibility / whitted references. Scenes are tiny (<= 64 x 64) and built from the scene model."""
import math

import numpy as np
import pytest

from rastray.impls import base
from rastray.impls.warp_raytracer import RaytracerSettings, WarpRaytracer, spawn_offset, trace, trace_scene
from rastray.impls.warp_raytracer import bvh as bvh_mod
from rastray.impls.warp_raytracer import bvh_wide
from rastray.scenes import (Camera, Checker, Diffuse, DirectionalLight, ImageTexture, Mesh, Mirror, Phong,
                    PointLight, Scene, Sphere, VertexColors)
from rastray.scenes.features import ALL_FEATURES

COMBOS = [dict(intersector=i, precision=p) for i in ("watertight", "moller_trumbore")
          for p in ("float32", "float64")]


def render(scene, **kw):
    r = WarpRaytracer(RaytracerSettings(**kw))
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
    return np.asarray(m.vertices) + center, np.asarray(m.faces)


def random_soup(rng, n=2000, size=0.15):
    c = rng.uniform(-1, 1, (n, 1, 3))
    return (c + rng.normal(0, size, (n, 3, 3))).reshape(-1, 3), np.arange(3 * n).reshape(-1, 3)


def rays_at_box(rng, n, spread=0.35):
    o = rng.uniform(-3, 3, (n, 3))
    d = -o / np.linalg.norm(o, axis=1, keepdims=True) + spread * rng.normal(size=(n, 3))
    return o, d / np.linalg.norm(d, axis=1, keepdims=True)


def plane(y=-1.0, half=3.0, material=None, uvs=True):
    pos = [[-half, y, -half], [half, y, -half], [half, y, half], [-half, y, half]]
    return Mesh(positions=pos, indices=[[0, 2, 1], [0, 3, 2]],
                uvs=[[0, 0], [1, 0], [1, 1], [0, 1]] if uvs else None,
                material=material or Diffuse((0.6, 0.6, 0.6)))


# ------------------------------------------------------------------ registry and settings
def test_registered_with_every_feature():
    assert base.get("warp_raytracer") is WarpRaytracer
    assert WarpRaytracer.capabilities().features == ALL_FEATURES
    assert WarpRaytracer.available() == (True, "")


def test_settings_defaults_and_validation():
    s = RaytracerSettings()
    assert (s.spp, s.max_depth, s.intersector, s.accel, s.precision, s.ray_offset, s.ray_epsilon) == \
        (1, 8, "watertight", "bvh8", "float32", "scale_aware", 1e-4)
    for bad in (dict(intersector="plucker"), dict(accel="kd"), dict(precision="half"),
                dict(ray_offset="none"), dict(max_depth=-1), dict(spp=3), dict(ray_epsilon=-1.0)):
        with pytest.raises(ValueError):
            RaytracerSettings(**bad)
    assert RaytracerSettings.from_dict({"ray_epsilon": 1}).ray_epsilon == 1.0


# ------------------------------------------------------------------ BVH
@pytest.mark.parametrize("method", ["sah", "median"])
def test_bvh_build_is_a_valid_hierarchy(method):
    rng = np.random.default_rng(1)
    pos, tri = random_soup(rng, 5000)
    pos[:2000] *= [6.0, 0.2, 0.2]  # clustered and stretched: SAH and median differ
    h = bvh_mod.build(pos.astype(np.float32), tri, method=method)
    leaves = h.n > 0
    # every triangle in exactly one leaf slot; the depth fits the traversal stack
    assert sorted(h.order.tolist()) == list(range(len(tri)))
    assert h.n[leaves].sum() == len(tri) and np.all(h.n[leaves] <= bvh_mod.LEAF)
    if method == "median":
        assert h.depth == math.ceil(math.log2(len(tri) / bvh_mod.LEAF)) + 1
    assert h.depth <= bvh_mod.STACK
    p = pos.astype(np.float32).astype(np.float64)
    for i in np.flatnonzero(leaves):
        t = h.order[h.a[i]:h.a[i] + h.n[i]]
        v = p[tri[t]].reshape(-1, 3)
        assert np.all(v >= h.lo[i]) and np.all(v <= h.hi[i])
    inner = np.flatnonzero(~leaves)
    for c in (h.a[inner], h.b[inner]):
        assert np.all(h.lo[c] >= h.lo[inner]) and np.all(h.hi[c] <= h.hi[inner])


def test_sah_build_tree_is_no_worse_than_the_numpy_build():
    # the Warp kernel (3 axes) against the numpy level build it replaced (longest axis), same
    # 16 bins: its SAH cost must not be higher, and both beat the object median clearly
    rng = np.random.default_rng(4)
    pos, tri = random_soup(rng, 4000)
    pos[:3000] *= [5.0, 0.3, 0.3]
    p = pos.astype(np.float32)
    v = p[tri]
    tlo, thi = v.min(axis=1).astype(np.float64), v.max(axis=1).astype(np.float64)
    new = bvh_mod.build(p, tri)
    old = bvh_mod._build_levels(tlo, thi, bvh_mod.LEAF, "sah")
    med = bvh_mod.build(p, tri, method="median")
    c_new, c_old, c_med = (bvh_mod.sah_cost(h) for h in (new, old, med))
    assert c_new <= c_old * 1.001, (c_new, c_old)
    assert c_new < 0.8 * c_med, (c_new, c_med)


def test_sah_build_coincident_centroids_and_one_leaf():
    # 300 copies of one triangle (no SAH split exists: halved by index) among random ones,
    # and a tree that is a single leaf: valid trees, traversal still equals brute force
    rng = np.random.default_rng(5)
    pos, tri = random_soup(rng, 200)
    same = np.tile(np.array([[-0.5, -0.5, 0.0], [0.5, -0.5, 0.0], [0.0, 0.5, 0.0]]), (300, 1))
    pos = np.vstack([pos, same])
    tri = np.arange(len(pos)).reshape(-1, 3)
    h = bvh_mod.build(pos.astype(np.float32), tri)
    leaves = h.n > 0
    assert sorted(h.order.tolist()) == list(range(len(tri)))
    assert np.all(h.n[leaves] <= bvh_mod.LEAF) and h.depth <= bvh_mod.SAH_LEVELS
    o, d = rays_at_box(rng, 2000, spread=0.1)
    for soup in ((pos, tri), (pos[:9], tri[:3])):
        a = trace(*soup, o, d, accel="bvh")
        b = trace(*soup, o, d, accel="none")
        assert (b["prim"] >= 0).mean() > 0.002  # non-trivial: some rays hit
        np.testing.assert_array_equal(a["t"], b["t"])


def test_packed_nodes_encode_the_host_tree():
    rng = np.random.default_rng(6)
    pos, tri = random_soup(rng, 500)
    h = bvh_mod.build(pos.astype(np.float32), tri)
    from rastray.impls.warp_raytracer._types import F32
    rec, root = bvh_mod.pack(h, F32)
    inner = np.flatnonzero(h.n == 0)
    assert root == 0 and len(rec) == len(inner)
    for i, node in enumerate(inner):
        for side, child in (("l", h.a[node]), ("r", h.b[node])):
            ref = int(rec["left" if side == "l" else "right"][i])
            np.testing.assert_array_equal(rec[f"lo_{side}"][i], h.lo[child].astype(np.float32))
            np.testing.assert_array_equal(rec[f"hi_{side}"][i], h.hi[child].astype(np.float32))
            if h.n[child] > 0:  # a leaf: its first slot and count in the reference
                code = -ref - 1
                assert (code >> bvh_mod.LEAF_BITS, code & ((1 << bvh_mod.LEAF_BITS) - 1)) == \
                    (h.a[child], h.n[child])
            else:
                assert inner[ref] == child
    with pytest.raises(ValueError, match="leaves of up to"):
        bvh_mod.pack(bvh_mod.build(pos.astype(np.float32), tri, leaf_size=16), F32)


@pytest.mark.parametrize("combo", [dict(intersector="moller_trumbore", precision="float32"),
                                   dict(intersector="moller_trumbore", precision="float64"),
                                   dict(intersector="watertight", precision="float64")])
def test_bvh_matches_brute_force_exactly(combo):
    rng = np.random.default_rng(2)
    for n in (1, 7, 3000):
        pos, tri = random_soup(rng, n, size=0.3 if n < 10 else 0.15)
        o, d = rays_at_box(rng, 3000, spread=0.2 if n < 10 else 0.35)
        a = trace(pos, tri, o, d, accel="bvh", **combo)
        b = trace(pos, tri, o, d, accel="none", **combo)
        hit = b["prim"] >= 0
        assert 0.002 < hit.mean() < 0.95, hit.mean()  # non-trivial data
        np.testing.assert_array_equal(a["prim"], b["prim"])
        np.testing.assert_array_equal(a["t"], b["t"])
        np.testing.assert_array_equal(a["u"], b["u"])


@pytest.mark.parametrize("combo", COMBOS, ids=lambda c: "-".join(c.values()))
def test_bvh8_bvh_and_brute_force_give_identical_hits(combo):
    # same slab and triangle tests, ties to the lower triangle index: t, u, v to the bit
    rng = np.random.default_rng(12)
    for n in (1, 5, 2500):
        pos, tri = random_soup(rng, n, size=0.3 if n < 10 else 0.15)
        o, d = rays_at_box(rng, 2500, spread=0.2 if n < 10 else 0.35)
        r = {a: trace(pos, tri, o, d, accel=a, **combo) for a in ("bvh8", "bvh", "none")}
        hit = r["none"]["prim"] >= 0
        assert 0.002 < hit.mean() < 0.95, hit.mean()  # non-trivial data
        for a in ("bvh8", "bvh"):
            for k in ("prim", "t", "u", "v"):
                np.testing.assert_array_equal(r[a][k], r["none"][k], err_msg=f"{a} {k} n={n}")


def test_bvh8_big_mesh_leaves_give_the_same_hits(monkeypatch):
    """Meshes of BIG_MESH triangles or more get leaves of BIG_LEAF (a speed choice only): the
    same hits as the small-leaf tree and brute force, to the bit."""
    from rastray.impls.warp_raytracer import bvh_wide

    rng = np.random.default_rng(21)
    pos, tri = random_soup(rng, 3000, size=0.15)
    o, d = rays_at_box(rng, 2500, spread=0.35)
    small = trace(pos, tri, o, d, accel="bvh8")
    assert bvh_wide.leaf_size(len(tri)) == bvh_wide.BUILD_LEAF
    monkeypatch.setattr(bvh_wide, "BIG_MESH", 1000)
    assert bvh_wide.leaf_size(len(tri)) == bvh_wide.BIG_LEAF > bvh_wide.BUILD_LEAF
    big = trace(pos, tri, o, d, accel="bvh8")
    brute = trace(pos, tri, o, d, accel="none")
    assert 0.002 < (brute["prim"] >= 0).mean() < 0.95
    for k in ("prim", "t", "u", "v"):
        np.testing.assert_array_equal(big[k], small[k], err_msg=k)
        np.testing.assert_array_equal(big[k], brute[k], err_msg=k)


def test_equal_t_goes_to_the_lower_triangle_index_in_every_accel():
    # one quad drawn twice (triangles 0-1 and 2-3, same vertices in the same order: the same t
    # to the bit) and a far one: every ray that hits the quad hits two triangles at equal t,
    # whatever order the traversal visits them in
    quad = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], float)
    pos = np.vstack([quad, quad, quad + [0, 0, -2.0]])
    tri = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7], [8, 9, 10], [8, 10, 11]])
    tri = np.vstack([tri, tri + 12])  # 12 triangles: a real tree for bvh and bvh8
    pos = np.vstack([pos, pos + [5.0, 0, 0]])
    rng = np.random.default_rng(13)
    o = np.column_stack([rng.uniform(-0.9, 0.9, 500), rng.uniform(-0.9, 0.9, 500), np.full(500, 3.0)])
    d = np.tile([0.0, 0.0, -1.0], (500, 1))
    for combo in COMBOS:
        for a in ("bvh8", "bvh", "none"):
            r = trace(pos, tri, o, d, accel=a, **combo)
            assert np.all(np.isin(r["prim"], [0, 1])), (combo, a, np.unique(r["prim"]))
            assert len(np.unique(r["prim"])) == 2  # non-trivial: both triangles of the quad


def _wide_walk(rec, root, h):
    """Triangle slots reached from ``root`` and the checks of every wide node on the way."""
    slots = []
    stack = [(root, h.lo[0], h.hi[0])]
    while stack:
        ref, lo, hi = stack.pop()
        if ref < 0:
            code = -ref - 1
            first, cnt = code >> bvh_mod.LEAF_BITS, code & ((1 << bvh_mod.LEAF_BITS) - 1)
            slots.extend(range(first, first + cnt))
            continue
        node = rec[ref]
        for k in range(bvh_wide.WIDTH):
            clo = np.array([node["lo_x"][k], node["lo_y"][k], node["lo_z"][k]], np.float64)
            chi = np.array([node["hi_x"][k], node["hi_y"][k], node["hi_z"][k]], np.float64)
            if node["child"][k] == -1:  # unused slot: the never-entered box
                assert np.all(np.isposinf(clo)) and np.all(np.isposinf(chi))
                continue
            assert np.all(clo >= lo) and np.all(chi <= hi)  # nested in its parent's box
            stack.append((int(node["child"][k]), clo, chi))
    return slots


def test_wide_nodes_collapse_the_binary_tree():
    from rastray.impls.warp_raytracer._types import F32
    rng = np.random.default_rng(14)
    pos, tri = random_soup(rng, 3000)
    p = pos.astype(np.float32)
    h = bvh_mod.build(p, tri, leaf_size=bvh_wide.BUILD_LEAF)
    rec, root, need = bvh_wide.pack(h, F32)
    child, count, wide_of, first, tcount, _ = bvh_wide.collapse(h)
    assert root == 0 and len(rec) == len(count) and 2 <= count.min() and count.max() == bvh_wide.WIDTH
    assert count.mean() > 3  # wide, not a binary tree in disguise
    # every triangle slot reached exactly once; leaves hold at most LEAF_MAX triangles and
    # contain their triangles (boxes are the binary tree's exact boxes)
    slots = _wide_walk(rec, root, h)
    assert sorted(slots) == list(range(len(tri)))
    for w in range(len(count)):
        for c in child[w, :count[w]]:
            if wide_of[c] < 0:
                assert tcount[c] <= bvh_wide.LEAF_MAX
                v = p[tri[h.order[first[c]:first[c] + tcount[c]]]].reshape(-1, 3).astype(np.float64)
                assert np.all(v >= h.lo[c]) and np.all(v <= h.hi[c])
    assert need + bvh_wide.WIDTH <= bvh_wide.STACK
    # a tree that is one leaf, and leaf_max bounds
    rec1, root1, need1 = bvh_wide.pack(bvh_mod.build(p[:6], tri[:2]), F32)
    assert root1 < 0 and need1 == 0
    with pytest.raises(ValueError, match="leaf_max"):
        bvh_wide.collapse(h, leaf_max=16)


def test_bvh8_falls_back_to_the_binary_bvh_where_its_stack_could_overflow(monkeypatch):
    sc = _visibility_scene().with_resolution(24)
    assert render(sc)[2]["accel"] == "bvh8"
    monkeypatch.setattr(bvh_wide, "STACK", bvh_wide.WIDTH)  # no room for a tree of two levels
    f, _, stats = render(sc)
    assert stats["accel"] == "bvh"
    monkeypatch.undo()
    g, _, _ = render(sc)
    for name in ("rgb", "depth", "normal", "prim_id"):
        np.testing.assert_array_equal(getattr(f, name), getattr(g, name))


def test_wp_mesh_watertight_matches_our_brute_force():
    rng = np.random.default_rng(3)
    pos, tri = random_soup(rng, 3000)
    o, d = rays_at_box(rng, 4000)
    a = trace(pos, tri, o, d, intersector="watertight", accel="wp_mesh")
    b = trace(pos, tri, o, d, intersector="watertight", accel="none")  # our Woop kernel
    hit = b["prim"] >= 0
    assert 0.3 < hit.mean() < 0.95
    assert (a["prim"] == b["prim"]).mean() >= 0.999
    both = hit & (a["prim"] == b["prim"])
    assert np.max(np.abs(a["t"][both] - b["t"][both]) / b["t"][both]) < 1e-5
    assert np.max(np.abs(a["u"][both] - b["u"][both])) < 1e-4
    # barycentrics follow Mitsuba: p = (1-u-v) A + u B + v C
    v = pos[tri[a["prim"][both]]]
    w = (1 - a["u"][both] - a["v"][both])[:, None]
    p = w * v[:, 0] + a["u"][both][:, None] * v[:, 1] + a["v"][both][:, None] * v[:, 2]
    np.testing.assert_allclose(p, o[both] + a["t"][both][:, None] * d[both], atol=1e-5)


# ------------------------------------------------------------------ intersectors
def test_moller_trumbore_and_watertight_agree_away_from_edges():
    rng = np.random.default_rng(4)
    pos, tri = random_soup(rng, 3000)
    o, d = rays_at_box(rng, 4000)
    wt = trace(pos, tri, o, d, intersector="watertight", accel="none")
    mt = trace(pos, tri, o, d, intersector="moller_trumbore", accel="none")
    inner = (wt["prim"] >= 0) & (np.minimum(np.minimum(wt["u"], wt["v"]), 1 - wt["u"] - wt["v"]) > 1e-4)
    assert inner.sum() > 1500
    np.testing.assert_array_equal(mt["prim"][inner], wt["prim"][inner])
    # float32 error is relative to the coordinates' size (|o| ~ 3), not to t
    scale = np.linalg.norm(o[inner], axis=1) + wt["t"][inner]
    assert np.max(np.abs(mt["t"][inner] - wt["t"][inner]) / scale) < 1e-6
    assert (mt["prim"] == wt["prim"]).mean() > 0.995


def _edge_and_vertex_rays(pos, tri, origins):
    """Rays from interior points aimed exactly at every vertex and at edge midpoints."""
    edges = np.unique(np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), axis=1), axis=0)
    targets = np.concatenate([pos, 0.5 * (pos[edges[:, 0]] + pos[edges[:, 1]])])
    o = np.repeat(origins, len(targets), axis=0)
    d = np.tile(targets, (len(origins), 1)) - o
    return o, d


def test_wp_mesh_is_used_only_where_it_applies():
    sc = Scene("one", Camera(width=8, height=8), shapes=(plane(-1.0),))
    assert render(sc, accel="wp_mesh")[2]["accel"] == "mesh"
    assert render(sc, accel="wp_mesh", precision="float64")[2]["accel"] == "bvh"
    assert render(sc, accel="wp_mesh", intersector="moller_trumbore")[2]["accel"] == "bvh"


@pytest.mark.parametrize("precision,accel", [("float32", "bvh8"), ("float32", "bvh"), ("float32", "none"),
                                             ("float64", "bvh8"), ("float64", "bvh")])
def test_watertight_leaks_no_ray_through_shared_edges_and_vertices(precision, accel):
    pos, tri = icosphere(3)
    pos = pos * np.array([1.0, 0.7, 1.3]) + np.array([0.1, -0.2, 0.3])
    origins = np.array([[0.1, -0.2, 0.3], [0.3, 0.1, 0.2], [-0.25, -0.3, 0.5], [0.0, 0.0, 0.0]])
    o, d = _edge_and_vertex_rays(pos, tri, origins)
    r = trace(pos, tri, o, d, intersector="watertight", precision=precision, accel=accel,
              count_all=accel == "none")
    assert len(o) > 3000
    assert int(np.count_nonzero(r["prim"] < 0)) == 0  # no leak
    if accel == "none":
        assert np.all(r["hits"] >= 1)
        assert np.count_nonzero(r["hits"] > 1) > 0  # rays through a shared vertex hit several triangles
    # the same rays with Moller-Trumbore (no assertion: leaks are what it may do; recorded)
    mt = trace(pos, tri, o, d, intersector="moller_trumbore", precision=precision, accel=accel)
    print(f"moller_trumbore {precision}/{accel}: {np.count_nonzero(mt['prim'] < 0)} of {len(o)} leak")
    if precision == "float32" and accel == "bvh":  # Warp's wp.Mesh: recorded, not asserted
        wm = trace(pos, tri, o, d, intersector="watertight", accel="wp_mesh")
        print(f"wp.Mesh: {np.count_nonzero(wm['prim'] < 0)} of {len(o)} leak")


def test_sphere_quadratic_is_careful_far_away():
    # a tiny sphere seen from far: b^2 - ac cancels in float32, the careful form does not
    sc = Scene("far", Camera(eye=(0, 0, 0), target=(0, 0, -1)),
               shapes=(Sphere((0, 0, -1000.0), 0.05),))
    d = np.array([[0.0, 0.0, -1.0], [0.0, 3e-5, -1.0], [0.0, 0.0, 1.0]])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = trace_scene(sc, np.zeros(3), d, RaytracerSettings())
    assert r["prim"].tolist() == [0, 0, -1]
    assert abs(r["t"][0] - 999.95) / 999.95 < 1e-6
    b = d[1] @ np.array([0, 0, -1000.0])
    t_exact = b - math.sqrt(b * b - (1000.0 ** 2 - 0.05 ** 2))
    assert abs(r["t"][1] - t_exact) / t_exact < 1e-6


# ------------------------------------------------------------------ closed forms
@pytest.mark.parametrize("combo", COMBOS)
def test_sphere_depth_and_normal_closed_form(combo):
    cam = Camera(eye=(0.3, 0.2, 5.0), target=(0.3, 0.2, 0.0), fov_y=35, width=33, height=33)
    c, rad = np.array([0.3, 0.2, 0.0]), 1.2
    sc = Scene("s", cam, shapes=(Sphere(tuple(c), rad),))
    f, _, _ = render(sc, **combo)
    # the centre pixel looks straight at the sphere: depth 5 - r, normal +z
    assert abs(f.depth[16, 16] - (5.0 - rad)) < 1e-5
    np.testing.assert_allclose(f.normal[16, 16], [0, 0, 1], atol=1e-6)
    o, dirs = cam.rays(1)
    dirs = dirs[:, :, 0]
    oc = o - c
    b = dirs @ oc
    disc = b * b - (oc @ oc - rad * rad)
    hit = disc > 0
    t = -b - np.sqrt(np.where(hit, disc, 0))
    fwd = cam.basis()[0]
    depth = np.where(hit, t * (dirs @ fwd), np.inf)
    n = (o + t[..., None] * dirs - c) / rad
    assert 0.2 < hit.mean() < 0.9
    inner = hit & (disc > 1e-3)  # off the silhouette
    np.testing.assert_array_equal(f.prim_id[inner], 0)
    np.testing.assert_array_equal(f.prim_id[disc < -1e-3], -1)
    assert np.all(np.isinf(f.depth[disc < -1e-3]))
    f32 = combo["precision"] == "float32"
    tol = 1e-5 if f32 else 1.2e-7  # the Frame stores float32: half an ulp in float64 mode
    assert np.max(np.abs(f.depth[inner] - depth[inner]) / depth[inner]) < tol
    assert np.max(np.abs(f.normal[inner] - n[inner])) < (2e-5 if f32 else 1e-6)
    # the float64 hit distance itself (trace_scene keeps float64)
    r = trace_scene(sc, o, dirs[inner], RaytracerSettings(**combo))
    assert np.max(np.abs(r["t"] - t[inner]) / t[inner]) < (1e-5 if f32 else 1e-13)


def _plane_hits(cam, y):
    o, d = cam.rays(1)
    d = d[:, :, 0]
    t = (y - o[1]) / d[..., 1]
    return o + t[..., None] * d, t


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_lit_plane_irradiance_closed_form(precision):
    cam = Camera(eye=(0.0, 4.0, 3.0), target=(0.0, -1.0, 0.0), fov_y=40, width=40, height=30)
    alb = np.array([0.8, 0.5, 0.25])
    lp, I = np.array([0.5, 1.5, -0.3]), np.array([10.0, 7.0, 3.0])
    dl, E = np.array([0.3, -1.0, 0.2]), np.array([0.4, 0.6, 0.9])
    sc = Scene("lit", cam, shapes=(plane(-1.0, 20.0, Diffuse(tuple(alb))),),
               lights=(PointLight(tuple(lp), tuple(I)), DirectionalLight(tuple(dl), tuple(E))))
    f, _, stats = render(sc, precision=precision)
    p, t = _plane_hits(cam, -1.0)
    assert np.all(t > 0) and np.all(f.prim_id >= 0)
    wl = lp - p
    r2 = np.sum(wl * wl, axis=-1)
    cos_p = wl[..., 1] / np.sqrt(r2)
    wi = -dl / np.linalg.norm(dl)
    expect = alb / math.pi * (I * (cos_p / r2)[..., None] + E * wi[1])
    assert expect.min() > 0.01 and np.ptp(expect) > 0.1  # non-trivial
    rel = np.abs(f.rgb - expect) / expect
    assert rel.max() < (2e-5 if precision == "float32" else 1.2e-7)  # frame is float32
    # a single planar mesh cannot shadow itself: no shadow rays are traced at all
    assert "shadows" not in sc.requires and stats["rays"] == cam.width * cam.height


def test_unlit_surface_shows_its_albedo_and_miss_is_black():
    cam = Camera(eye=(0, 0, 5), target=(0, 0, 0), width=24, height=24)
    f, _, stats = render(Scene("u", cam, shapes=(Sphere((0, 0, 0), 1.0, Diffuse((0.2, 0.4, 0.6))),)))
    hit = f.prim_id == 0
    assert 0.1 < hit.mean() < 0.9
    np.testing.assert_allclose(f.rgb[hit], np.broadcast_to([0.2, 0.4, 0.6], f.rgb[hit].shape), rtol=1e-6)
    assert np.all(f.rgb[~hit] == 0) and np.all(f.normal[~hit] == 0)
    assert stats["rays"] == 24 * 24


def test_shadow_of_a_sphere_on_a_plane():
    cam = Camera(eye=(0, 5, 0.01), target=(0, 0, 0), up=(0, 0, -1), fov_y=60, width=32, height=32)
    dl = np.array([1.0, -1.0, 0.3]) / np.linalg.norm([1.0, -1.0, 0.3])
    sc = Scene("sh", cam, shapes=(plane(-1.0, 5.0), Sphere((0, 0, 0), 0.5)),
               lights=(DirectionalLight(tuple(dl), (1, 1, 1)),))
    f, _, _ = render(sc)
    p, _ = _plane_hits(cam, -1.0)
    on_plane = f.prim_id <= 1
    # closed form: p is in shadow when the line p + s (-dl) passes within r of the centre
    cp = -p
    proj = cp @ -dl
    dist = np.sqrt(np.maximum(np.sum(cp * cp, axis=-1) - proj ** 2, 0))
    shadowed = on_plane & (proj > 0) & (dist < 0.49)
    lit = on_plane & (dist > 0.51)
    assert shadowed.sum() > 10 and lit.sum() > 100
    assert np.all(f.rgb[shadowed] == 0)
    np.testing.assert_allclose(f.rgb[lit], 0.6 / math.pi * -dl[1], rtol=1e-5)  # plane() albedo 0.6


def test_spp_is_the_mean_of_shifted_cameras_and_aovs_stay_at_the_centre():
    cam = Camera(eye=(0, 0, 4), target=(0, 0, 0), width=16, height=16)
    sc = Scene("aa", cam, shapes=(Sphere((0, 0, 0), 1.0, Diffuse(Checker(scale=6))),))
    f1, _, _ = render(sc)
    f4, _, s4 = render(sc, spp=4)
    edge = (f4.rgb != f1.rgb).any(axis=2)
    assert edge.sum() > 10
    for name in ("depth", "normal", "prim_id"):
        np.testing.assert_array_equal(getattr(f4, name), getattr(f1, name))
    assert s4["rays"] == 16 * 16 * 5


def test_threads_give_identical_frames():
    sc = _whitted_scene(32, 24)
    a, _, _ = render(sc, threads=1)
    b, _, _ = render(sc, threads=2)
    for name in ("rgb", "depth", "normal", "prim_id"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_setup_reports_compile_and_build_times():
    f, stages, stats = render(_whitted_scene(16, 16), intersector="moller_trumbore")
    assert set(stages) == {"compile_s", "build_s"} and stages["compile_s"] > 0
    assert stats["accel"] == "bvh8" and stats["rays"] > 16 * 16


@pytest.mark.parametrize("mode", ["epsilon", "scale_aware"])
def test_spawn_offset_moves_to_the_outgoing_side(mode):
    rng = np.random.default_rng(5)
    p = rng.uniform(-1, 1, (200, 3)) * np.array([[1], [1e3], [1e-3], [1e5]]).repeat(50, 0)
    n = rng.normal(size=(200, 3)); n /= np.linalg.norm(n, axis=1, keepdims=True)
    d = rng.normal(size=(200, 3))
    s = RaytracerSettings(ray_offset=mode, ray_epsilon=1e-3, precision="float64")
    q = spawn_offset(p, n, d, s)
    side = np.sign(np.sum(d * n, axis=1))
    off = q - p
    assert np.all(np.sign(np.sum(off * n, axis=1)) == side)
    if mode == "epsilon":
        np.testing.assert_allclose(off, 1e-3 * side[:, None] * n, atol=1e-9)
    else:  # a few hundred ulps of the point itself: tiny near the origin, large far away
        big = (np.abs(p) > 1 / 32) & (np.abs(n) > 0.1)  # (q - p) itself is exact to 1 ulp of p
        rel = np.abs(off[big]) / (np.abs(p[big]) * np.abs(n[big]))
        np.testing.assert_allclose(rel, 256 * 2.0 ** -52, rtol=0.05)
        small = (np.abs(p) < 1 / 32) & (np.abs(n) > 0.1)
        np.testing.assert_allclose(np.abs(off[small]) / np.abs(n[small]), 2.0 ** -45, rtol=1e-3)


# ------------------------------------------------------------------ precision
def test_float64_stays_accurate_far_from_the_origin():
    cam = Camera(eye=(0, 1, 4), target=(0, 0, 0), width=32, height=32)
    pos, tri = icosphere(2, 0.8, (0.5, 0.0, 0.0))
    sc = Scene("far", cam, shapes=(plane(-1.0), Sphere((-0.8, 0, 0), 0.6), Mesh(pos, tri)))
    near, _, _ = render(sc, precision="float64")
    far = sc.translated((1e6, -1e6, 1e6))
    f64, _, _ = render(far, precision="float64")
    f32, _, _ = render(far, precision="float32")
    hit = near.prim_id >= 0
    assert hit.mean() > 0.5
    agree64 = (f64.prim_id == near.prim_id).mean()
    agree32 = (f32.prim_id == near.prim_id).mean()
    err64 = np.max(np.abs(f64.depth[hit] - near.depth[hit]) / near.depth[hit])
    err32 = np.nanmax(np.abs(f32.depth[hit] - near.depth[hit]) / near.depth[hit])
    assert agree64 == 1.0 and err64 < 1e-6, (agree64, err64)
    assert agree32 < 0.9 or err32 > 1e-2, (agree32, err32)  # float32 visibly fails here


def test_float64_shading_far_from_the_origin_matches_the_origin():
    """Lit: Phong, mirror, checker, point + directional light, shadows (measured 181 / 162 dB
    at 1e5 / 1e6 at 64 px); float32 fails the default gate there."""
    from rastray.harness.metrics import psnr as psnr1  # peak 1, as the gate
    from rastray.scenes.generators._geometry import floor, geodesic_sphere

    p, t = geodesic_sphere(3)
    shapes = (floor(0.0, 4.0, material=Diffuse(Checker((0.8, 0.8, 0.8), (0.15, 0.15, 0.15), scale=8)), uvs=True),
              Mesh(p * 0.6 + [-0.7, 0.6, 0], t, normals=p,
                   material=Phong(kd=(0.45, 0.12, 0.1), ks=(0.35,) * 3, exponent=40)),
              Sphere((0.8, 0.55, 0.2), 0.55, material=Mirror((0.9, 0.9, 0.9))))
    cam = Camera(eye=(0, 1.6, 3.8), target=(0, 0.45, 0), fov_y=45, width=32, height=32, near=0.05, far=100)
    sc = Scene("lit", cam, shapes, (PointLight((-1.5, 3.0, 2.5), (14.0,) * 3),
                                    DirectionalLight((0.4, -1.0, -0.5), (0.7,) * 3)))
    base, _, _ = render(sc, precision="float64")
    assert base.rgb.std() > 0.05
    for off in (1e5, 1e6):
        f, _, _ = render(sc.translated((off, off, off)), precision="float64")
        assert psnr1(base.rgb, f.rgb) >= 120.0, (off, psnr1(base.rgb, f.rgb))
        np.testing.assert_array_equal(f.prim_id, base.prim_id)
    f32, _, _ = render(sc.translated((1e6, 1e6, 1e6)), precision="float32")
    assert psnr1(base.rgb, f32.rgb) < 28.0


# ------------------------------------------------------------------ Mitsuba references
def _shape_of(scene, prim):
    offs = np.asarray(scene.prim_offsets)
    return np.where(prim >= 0, np.searchsorted(offs, prim, side="right") - 1, -1)


def _interior(shape_map):
    """Pixels whose 3x3 neighbourhood shows one object (off object boundaries)."""
    h, w = shape_map.shape
    pad = np.pad(shape_map, 1, mode="edge")
    same = np.ones((h, w), bool)
    for dy in range(3):
        for dx in range(3):
            same &= pad[dy:dy + h, dx:dx + w] == shape_map
    return same


def _visibility_scene():
    import pyvista as pv

    ant = pv.examples.load_ant().triangulate()
    pts = np.asarray(ant.points, dtype=np.float64)
    pts = (pts - pts.mean(0)) / np.ptp(pts, axis=0).max() * 2.2
    faces = np.asarray(ant.faces).reshape(-1, 4)[:, 1:]
    pos, tri = icosphere(3, 0.6, (1.2, 0.3, -0.5))
    cam = Camera(eye=(0.4, 2.0, 3.5), target=(0, 0, 0), fov_y=45, width=64, height=48)
    return Scene("vis", cam, shapes=(Mesh(pts, faces), Sphere((-1.1, 0.2, -0.3), 0.45),
                                     Mesh(pos, tri), plane(-0.8)))


# every intersector x precision through the default bvh8; the binary BVH, brute force and
# wp.Mesh in float32
VIS = [dict(c, accel="bvh8") for c in COMBOS] + [
    dict(intersector="watertight", precision="float32", accel="bvh"),
    dict(intersector="watertight", precision="float32", accel="none"),
    dict(intersector="moller_trumbore", precision="float32", accel="none"),
    dict(intersector="watertight", precision="float32", accel="wp_mesh")]


@pytest.mark.parametrize("combo", VIS, ids=lambda c: "-".join(c.values()))
def test_visibility_matches_mitsuba_ray_intersect(combo):
    from rastray.impls.mitsuba_reference import render_reference

    sc = _visibility_scene()
    ref = render_reference(sc, "visibility").frame
    f, _, _ = render(sc, **combo)
    shape = _shape_of(sc, ref.prim_id)
    inner = _interior(shape) & (shape >= 0)
    assert inner.sum() > 1200 and len(np.unique(ref.prim_id[inner])) > 50
    same = f.prim_id == ref.prim_id
    assert same[inner].mean() >= 0.999
    both = (f.prim_id >= 0) & (ref.prim_id >= 0)
    rel = np.abs(f.depth[both & inner] - ref.depth[both & inner]) / ref.depth[both & inner]
    print(f"{combo}: prim agreement {same[inner].mean():.5f} off boundaries, max depth rel {rel.max():.2e}")
    assert rel.max() <= 1e-5  # differing prim ids (shared edges) included
    assert np.all(np.isinf(f.depth[f.prim_id < 0]))
    # normals: face normals (meshes), radial (sphere)
    cos = np.sum(f.normal * ref.normal, axis=-1)
    assert cos[inner & same].min() > 1 - 1e-5


def _whitted_scene(w=64, h=48):
    cam = Camera(eye=(0, 1.5, 5), target=(0, 0, 0), width=w, height=h)
    return Scene("whitted", cam, shapes=(
        plane(-1.0, 3.0, Diffuse(Checker((0.8, 0.8, 0.8), (0.1, 0.2, 0.1), scale=4))),
        Sphere((0, 0, 0), 1.0, Phong(kd=(0.6, 0.3, 0.2), ks=(0.4, 0.4, 0.4), exponent=20)),
        Sphere((1.6, -0.4, 0.8), 0.6, Mirror((0.9, 0.8, 0.7))),
        Sphere((-1.7, -0.3, 0.5), 0.5, Diffuse((0.2, 0.3, 0.8)))),
        lights=(PointLight((2, 4, 3), (20, 20, 20)), DirectionalLight((0.3, -1, -0.2), (0.5, 0.4, 0.3))))


def _textured_scene():
    rng = np.random.default_rng(6)
    tex = ImageTexture(rng.uniform(0, 1, (8, 6, 3)).astype(np.float32))
    pos, tri = icosphere(2, 0.8, (0.9, 0.0, 0.0))
    nrm = (pos - [0.9, 0, 0]) / 0.8
    col = np.abs(nrm)
    cam = Camera(eye=(0, 1.0, 4.5), target=(0, -0.2, 0), width=64, height=48)
    return Scene("tex", cam, shapes=(
        plane(-1.0, 3.0, Diffuse(tex)),
        Sphere((-1.0, 0.0, 0.0), 0.7, Diffuse(tex)),
        Mesh(pos, tri, normals=nrm, colors=col, material=Diffuse(VertexColors())),
        Mesh(pos + [0, 0, -1.5], tri, normals=nrm, material=Phong((0.5, 0.5, 0.2), (0.5,) * 3, 30.0))),
        lights=(PointLight((1, 3, 3), (15, 15, 15)),))


def _mirror_box():
    """Two facing mirrors with a lit diffuse sphere between them: deep bounces."""
    cam = Camera(eye=(0, 0.3, 2.5), target=(0, 0, -1), width=48, height=32)
    m1 = Mesh([[-2, -1, -1.5], [2, -1, -1.5], [2, 1.5, -1.5], [-2, 1.5, -1.5]], [[0, 1, 2], [0, 2, 3]],
              material=Mirror((0.9, 0.9, 0.9)))
    m2 = Mesh([[-2, -1, 3.0], [2, -1, 3.0], [2, 1.5, 3.0], [-2, 1.5, 3.0]], [[0, 2, 1], [0, 3, 2]],
              material=Mirror((0.8, 0.9, 0.9)))
    return Scene("mbox", cam, shapes=(m1, m2, plane(-1.0, 3.0, Diffuse(Checker(scale=6))),
                                      Sphere((0.3, -0.2, 0.4), 0.4, Diffuse((0.9, 0.4, 0.1)))),
                 lights=(PointLight((0, 1.2, 0.5), (6, 6, 6)),))


def _far_reflection():
    """A mirror close to the camera reflecting a plane far away, lit by a directional light
    whose occluder sits far above: secondary rays longer than the primary ones (regression:
    Warp's shared captured constant once clipped them to the primary hit distance)."""
    cam = Camera(eye=(0, 0.6, 3.0), target=(0, 0.2, 0), width=48, height=36)
    return Scene("far_refl", cam, shapes=(
        Sphere((0.0, 0.3, 1.4), 0.5, Mirror((0.9, 0.9, 0.9))),
        plane(-1.0, 12.0, Diffuse(Checker(scale=24))),
        Sphere((-3.0, 6.0, -4.0), 2.0, Diffuse((0.5, 0.5, 0.5)))),
        lights=(DirectionalLight((0.3, -1.0, -0.4), (1.0, 0.9, 0.8)),))


def _unlit_scene():
    s = _textured_scene()
    return s.replace(lights=())


@pytest.mark.parametrize("name,make,kw,spp,max_depth", [
    ("spheres", _whitted_scene, {}, 1, 8),
    ("spheres_mt64", _whitted_scene, dict(intersector="moller_trumbore", precision="float64"), 1, 8),
    ("spheres_eps", _whitted_scene, dict(ray_offset="epsilon"), 1, 8),
    ("spheres_aa", _whitted_scene, {}, 4, 8),
    ("textures", _textured_scene, {}, 1, 8),
    ("unlit", _unlit_scene, {}, 1, 8),
    ("mirrors_d0", _mirror_box, {}, 1, 0),
    ("mirrors_d3", _mirror_box, {}, 1, 3),
    ("far_reflection_f32", _far_reflection, {}, 1, 8),
    ("far_reflection_f64", _far_reflection, dict(precision="float64"), 1, 8),
    ("far_reflection_mt64_aa", _far_reflection, dict(precision="float64", intersector="moller_trumbore"), 4, 8),
])
def test_whitted_matches_mitsuba(name, make, kw, spp, max_depth):
    from rastray.impls.mitsuba_reference import render_reference

    sc = make()
    ref = render_reference(sc, "whitted", spp, max_depth=max_depth).frame
    f, _, _ = render(sc, spp=spp, max_depth=max_depth, **kw)
    assert ref.rgb.max() > 0.1 and np.std(ref.rgb) > 0.02  # non-trivial image
    value = psnr(ref.rgb, f.rgb)
    print(f"whitted {name}: PSNR {value:.1f} dB")
    assert value >= 50, f"{name}: PSNR {value:.1f} dB"
    both = (f.prim_id >= 0) & (ref.prim_id >= 0)
    assert (f.prim_id == ref.prim_id).mean() >= 0.995
    assert np.max(np.abs(f.depth[both] - ref.depth[both]) / ref.depth[both]) < 1e-5
    # shading normals as the geometry defines them (interpolated where smooth), not flipped
    same = both & (f.prim_id == ref.prim_id)
    assert np.sum(f.normal * ref.normal, axis=-1)[same].min() > 1 - 1e-4


def test_max_depth_cuts_mirror_paths_to_black():
    sc = _mirror_box()
    f0, _, s0 = render(sc, max_depth=0)
    f3, _, s3 = render(sc, max_depth=3)
    mirror = f0.prim_id <= 3  # prim ids 0..3: the two mirrors
    assert mirror.sum() > 100
    assert np.all(f0.rgb[mirror] == 0) and f3.rgb[mirror].max() > 0.05
    assert s3["rays"] > s0["rays"]



@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_per_triangle_normals_are_the_hit_shading_normal(precision):
    """geometry.upload stores each triangle's unit normal (tri_normals_kernel) for the hit
    shading: it is normalize(cross(b - a, c - a)) of the triangle as uploaded (numpy in float64
    agrees to the precision's rounding), for every triangle of a non-trivial mesh, degenerate
    ones (zero area: the zero vector, as wp.normalize gives) included."""
    from rastray.impls.warp_raytracer._types import types_for
    from rastray.impls.warp_raytracer.geometry import upload

    rng = np.random.default_rng(7)
    pos = rng.normal(size=(60, 3)) * 10
    tri = rng.integers(0, 60, size=(200, 3))
    tri[0] = (3, 3, 5)  # degenerate
    T = types_for(precision)
    g = upload(T, "watertight", "bvh8", pos, tri)
    ng = g.struct.tri_ng.numpy().astype(np.float64)
    p = pos.astype(T.np).astype(np.float64)
    c = np.cross(p[tri[:, 1]] - p[tri[:, 0]], p[tri[:, 2]] - p[tri[:, 0]])
    n = np.linalg.norm(c, axis=1)
    ok = n > 0
    assert ok.sum() >= 190 and not ok[0]
    tol = 2e-6 if precision == "float32" else 1e-14
    np.testing.assert_allclose(ng[ok], c[ok] / n[ok, None], atol=tol)
    np.testing.assert_array_equal(ng[0], 0.0)
