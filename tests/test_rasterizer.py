"""warp_rasterizer: visibility against Mitsuba, the fill rule, clipping, interpolation, depth
formats, shadow maps against the raytracer, mirrors, supersampling, threads. Scenes are tiny."""
from __future__ import annotations

import math

import numpy as np
import pytest

from rastray.harness.metrics import psnr
from rastray.impls.warp_rasterizer import RasterizerSettings as RS
from rastray.impls.warp_rasterizer import WarpRasterizer, rasterize
from rastray.scenes import Camera, Checker, Diffuse, Mesh, Scene
from rastray.scenes.generators import make

N = 64


def _render(scene, **settings):
    r = WarpRasterizer(RS(**settings))
    r.setup(scene)
    r.render()
    f = r.frame()
    st = r.stats()
    r.close()
    return f, st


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


def _depth_tolerance(fmt, W, near, far):
    """Resolution of a depth format at view depth W, expressed in view depth, + float32 geometry."""
    W = W.astype(np.float64)
    dWdz = W * W * (far - near) / (far * near)
    if fmt == "float32":
        z = far * (W - near) / ((far - near) * W)
        step = np.spacing(z.astype(np.float32)).astype(np.float64)
    elif fmt == "reversed_float32":
        zr = near * (far - W) / ((far - near) * W)
        step = np.spacing(zr.astype(np.float32)).astype(np.float64)
    elif fmt == "unorm24":
        step = np.full_like(W, 1.0 / (2 ** 24 - 1))
    else:
        step = np.spacing(np.ones_like(W))
    return step * dWdz + 2e-5 * W


# ---------------------------------------------------------------- visibility vs Mitsuba
@pytest.mark.parametrize("fmt", ["float32", "reversed_float32", "unorm24", "float64"])
def test_visibility_and_depth_match_mitsuba_on_mesh_scenes(fmt):
    for name in ("box_room", "procedural_mesh"):
        sc = make(name, width=N, height=N)
        assert "spheres" not in sc.requires
        f, _ = _render(sc, depth_format=fmt, shadows="none", threads=2)
        ref = _ref(sc, "visibility").frame
        inner = _interior(ref.prim_id)
        assert inner.sum() > 0.3 * inner.size, f"{name}: too few interior pixels to judge"
        agree = (f.prim_id == ref.prim_id)[inner].mean()
        assert agree >= 0.999, f"{name} {fmt}: prim_id agreement {agree:.5f} off boundaries"
        # the boundaries too: with the shared sample positions and the fill rule only samples
        # within rounding of an edge may differ (measured 0.9985-0.9998)
        assert (f.prim_id == ref.prim_id).mean() >= 0.998, (name, fmt)
        same = inner & (f.prim_id == ref.prim_id)
        err = np.abs(f.depth[same].astype(np.float64) - ref.depth[same])
        tol = _depth_tolerance(fmt, ref.depth[same], sc.camera.near, sc.camera.far)
        assert (err <= tol).mean() >= 0.999, (name, fmt, float(np.max(err / tol)))
        np.testing.assert_allclose(f.normal[same], ref.normal[same], atol=2e-3)


def test_float64_depth_keeps_float64_positions():
    # two full-screen triangles 1e-9 apart in z_ndc (float32 spacing there: 6e-8), far one first:
    # float32 positions tie (the first drawn stays), float64 ones resolve the gap everywhere
    W = H = 16
    tri = np.array([[-3.0, -3.0], [3.0, -3.0], [0.0, 3.0]])
    clip = np.concatenate([np.c_[tri, np.full(3, 0.5 + 1e-9), np.ones(3)],
                           np.c_[tri, np.full(3, 0.5), np.ones(3)]])
    idx = [(0, 1, 2), (3, 4, 5)]
    f64 = rasterize(clip, idx, W, H, RS(depth_format="float64", threads=1))
    f32 = rasterize(clip, idx, W, H, RS(depth_format="float32", threads=1))
    assert (f64.prim == 1).all() and (f32.prim == 0).all()


def test_reversed_z_is_more_precise_than_standard_float32():
    # a tiny near plane: standard float32 z loses almost all its precision, reverse-Z keeps it
    sc = make("box_room", width=N, height=N)
    sc = sc.replace(camera=sc.camera.replace(near=1e-3))
    ref = _ref(sc, "visibility").frame
    errs = {}
    for fmt in ("float32", "reversed_float32"):
        f, _ = _render(sc, depth_format=fmt, shadows="none", threads=1)
        m = (f.prim_id == ref.prim_id) & (ref.prim_id >= 0)
        errs[fmt] = float(np.median(np.abs(f.depth[m] - ref.depth[m]) / ref.depth[m]))
    assert errs["float32"] > 1e-5, errs  # visible quantisation
    assert errs["reversed_float32"] < errs["float32"] / 20, errs


@pytest.mark.parametrize("name", ["phong_spheres", "earth_sphere", "vertex_color_triangle",
                                  "procedural_mesh", "box_room"])
def test_shading_matches_mitsuba_whitted(name):
    """Lambert, normalized Phong, image texture, vertex colours, point and directional lights:
    the same radiance as Mitsuba's Whitted reference up to tessellation and shadow-map error."""
    sc = make(name, width=N, height=N)
    ref = _ref(sc, "whitted").frame.rgb
    assert ref.max() > 0.05 and ref.std() > 0.01, "reference must be non-trivial"
    f, _ = _render(sc, shadow_map_size=512, threads=2)
    # well above the default gate (psnr fails below 28, warns below 34; measured 45-145 dB)
    assert psnr(ref, f.rgb) >= 40.0, (name, psnr(ref, f.rgb))
    assert (np.abs(f.rgb - ref).max(-1) > 0.05).mean() < 0.01, name


# ---------------------------------------------------------------- fill rule
def _to_clip(pts, W, H):
    """Pixel coordinates -> clip space of an orthographic view (w = 1)."""
    pts = np.asarray(pts, np.float64)
    return np.stack([2 * pts[:, 0] / W - 1, 1 - 2 * pts[:, 1] / H, np.zeros(len(pts)),
                     np.ones(len(pts))], axis=1)


def _convex_masks(poly, W, H, offsets, margin=0.02):
    """(certainly inside, certainly outside) masks (H, W, S) of the samples for a convex polygon."""
    poly = np.asarray(poly, np.float64)
    area = 0.5 * np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])
    ys, xs = np.mgrid[0:H, 0:W]
    px = xs[..., None] + offsets[None, None, :, 0]
    py = ys[..., None] + offsets[None, None, :, 1]
    dmin = np.full(px.shape, np.inf)
    for a, b in zip(poly, np.roll(poly, -1, axis=0)):
        e = b - a
        d = (e[0] * (py - a[1]) - e[1] * (px - a[0])) / np.hypot(*e) * np.sign(area)
        dmin = np.minimum(dmin, d)
    return dmin > margin, dmin < -margin


@pytest.mark.parametrize("bits", [8, 0])
def test_fill_rule_fan_and_quad_grid_draw_every_sample_exactly_once(bits):
    from rastray.scenes import sample_offsets

    W = H = 48
    rng = np.random.default_rng(1)
    angles = [0.0, math.pi / 2, math.pi / 4] + list(rng.uniform(0, 2 * math.pi, 9))
    checked = 0
    for spp in (1, 4):
        s = RS(subpixel_bits=bits, spp=spp, threads=2)
        offs = sample_offsets(spp)
        for ang in angles:
            c, sn = math.cos(ang), math.sin(ang)
            # closed fan: 11 triangles around a centre on a pixel centre (ties on purpose)
            k = 11
            rim = [(24.5 + 19 * math.cos(ang + 2 * math.pi * i / k), 24.5 + 19 * math.sin(ang + 2 * math.pi * i / k))
                   for i in range(k)]
            pts = [(24.5, 24.5)] + rim
            fan = [(0, 1 + i, 1 + (i + 1) % k) for i in range(k)]
            # 5 x 5 grid of quads (2 triangles each), spacing 6 px, lines through pixel centres
            g = np.array([(6.0 * i, 6.0 * j) for j in range(6) for i in range(6)]) - 15.0
            gp = np.stack([24.5 + c * g[:, 0] - sn * g[:, 1], 24.5 + sn * g[:, 0] + c * g[:, 1]], 1)
            quads = []
            for j in range(5):
                for i in range(5):
                    a, b, d, e = j * 6 + i, j * 6 + i + 1, (j + 1) * 6 + i, (j + 1) * 6 + i + 1
                    quads += [(a, b, e), (a, e, d)] if (i + j) % 2 else [(a, b, d), (b, e, d)]
            corners = gp[[0, 5, 35, 30]]
            for verts, idx, outline in ((pts, fan, rim), (gp, quads, corners)):
                clip = _to_clip(verts, W, H)
                clip *= rng.uniform(0.1, 4.0, (len(clip), 1))  # per-vertex w: same projection
                res = rasterize(clip, idx, W, H, s, count_writes=True)
                inside, outside = _convex_masks(outline, W, H, offs)
                assert res.count.max() <= 1, f"overdraw at angle {ang:.3f} (bits={bits}, spp={spp})"
                holes = int((res.count[inside] != 1).sum())
                assert holes == 0, f"{holes} holes at angle {ang:.3f} (bits={bits}, spp={spp})"
                assert (res.count[outside] == 0).all()
                assert inside.sum() > 500 * spp
                checked += int(inside.sum())
    assert checked > 0


@pytest.mark.parametrize("fmt", ["float64", "float32"])
def test_fragment_weights_and_depth_match_a_float64_solve_on_every_span_length(fmt):
    """Brute force vs accelerated: raster.py computes spans of >= VEC_MIN fragments eight at a
    time (vec8 lanes, a tail of 1-7) and shorter ones in a scalar loop. Every covered sample's
    weights and stored depth must equal M^-1 (nx, ny, 1) solved per sample by numpy, whichever
    path and lane drew it: triangles in separate 4-row stripes, span lengths 1 to 60."""
    from rastray.impls.warp_rasterizer import raster

    W = H = 64
    rng = np.random.default_rng(7)
    verts, tris = [], []
    for i in range(H // 4):
        y0, x0, width = 4.0 * i + 0.2, rng.uniform(0.0, 3.0), 1.0 + 59.0 * (i / (H // 4 - 1)) ** 2
        verts += [(x0, y0), (x0 + width, y0 + 1.1), (x0 + 0.3 * width, y0 + 3.6)]
        tris.append((3 * i, 3 * i + 1, 3 * i + 2))
    clip = _to_clip(verts, W, H)
    w = rng.uniform(0.5, 3.0, len(clip))
    clip[:, 2] = rng.uniform(-0.9, 0.9, len(clip))  # z_ndc in (-1, 1), varying per vertex
    clip *= w[:, None]  # perspective: the same pixels, screen-nonlinear weights
    res = rasterize(clip, tris, W, H, RS(depth_format=fmt), count_writes=False)
    if fmt == "float32":
        clip = clip.astype(np.float32).astype(np.float64)  # what that path's kernels hold
    ys, xs = np.nonzero(res.prim[..., 0] >= 0)
    t = res.prim[ys, xs, 0]
    nx, ny = 2.0 * (xs + 0.5) / W - 1.0, 1.0 - 2.0 * (ys + 0.5) / H
    M = np.stack([clip[np.asarray(tris)[t]][:, :, k] for k in (0, 1, 3)], axis=1)  # (n, 3, 3)
    u = np.linalg.solve(M, np.stack([nx, ny, np.ones_like(nx)], 1)[..., None])[..., 0]
    beta = u / u.sum(1, keepdims=True)
    assert np.abs(res.weights[ys, xs, 0] - beta).max() < 2e-6  # stored as float32
    Z = clip[np.asarray(tris)[t]][:, :, 2]
    zw = 0.5 * (beta * Z).sum(1) / (beta * M[:, 2]).sum(1) + 0.5
    want = zw if fmt == "float64" else zw.astype(np.float32).astype(np.float64)
    tol = 1e-12 if fmt == "float64" else 1.2e-7  # float32: one rounding step at most
    assert np.abs(res.stored[ys, xs, 0] - want).max() <= tol
    # non-trivial: both paths drew many samples (row spans per stripe from 1 to 60 pixels)
    spans = np.array([np.bincount(ys[t == i]).max() if (t == i).any() else 0 for i in range(len(tris))])
    vec_min = int(raster.VEC_MIN)
    assert (spans >= vec_min + 8).sum() >= 8 and ((spans > 0) & (spans < vec_min)).sum() >= 2, spans
    assert len(ys) > 500


def test_guard_band_huge_triangle_covers_the_image_once():
    W = H = 32
    big = np.array([[-1e6, -1e6], [3e6, -1e6], [-1e6, 3e6]])
    res = rasterize(_to_clip(big, W, H), [(0, 1, 2)], W, H, RS(threads=1), count_writes=True)
    assert (res.count == 1).all()
    assert res.stats["clipped"] == 1


# ---------------------------------------------------------------- clipping
def test_triangle_behind_camera_is_clipped_like_the_reference():
    sc = make("triangle_behind_camera", width=N, height=N)
    ref = _ref(sc, "whitted")
    vis = _ref(sc, "visibility").frame
    f, st = _render(sc)
    assert st["triangles_clipped"] >= 1
    assert 0.2 < (vis.prim_id >= 0).mean() < 0.9
    assert (f.prim_id == vis.prim_id).mean() >= 0.999
    assert np.abs(f.rgb - ref.frame.rgb).max(-1).__le__(1e-3).mean() >= 0.999


def test_without_clipping_the_frame_is_wrong_but_nothing_crashes():
    sc = make("triangle_behind_camera", width=N, height=N)
    vis = _ref(sc, "visibility").frame
    f, st = _render(sc, clipping="none")  # must render (no RenderError), however wrong
    assert st["triangles_clipped"] == 0
    assert (f.prim_id == vis.prim_id).mean() < 0.9  # measured as wrong
    assert np.isfinite(f.rgb).all()
    # a vertex exactly on the eye plane (w = 0) projects to infinity: dropped and counted
    clip = np.array([[0, 0, 0.5, 1], [0.5, 0, 0.5, 1], [0.3, 0.4, 0.0, 0.0]])
    res = rasterize(clip, [(0, 1, 2)], 16, 16, RS(clipping="none", threads=1))
    assert res.stats["dropped"] == 1 and (res.prim == -1).all()
    res = rasterize(clip, [(0, 1, 2)], 16, 16, RS(clipping="near", threads=1))
    assert res.stats["clipped"] == 1 and (res.prim == 0).any()


# ---------------------------------------------------------------- interpolation
def _checker_floor(z0, z1, eye=(0.0, 0.0, 0.0), width=N):
    """Unlit checker floor y = -1 from z = -z0 to -z1 (two triangles)."""
    p = np.array([[-3, -1, -z0], [3, -1, -z0], [3, -1, -z1], [-3, -1, -z1]], float)
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    floor = Mesh(positions=p, indices=np.array([[0, 1, 2], [0, 2, 3]]), uvs=uv,
                 material=Diffuse(Checker((0.9, 0.9, 0.9), (0.1, 0.1, 0.1), scale=2)))
    zc = 0.5 * (z0 + z1)
    cam = Camera(eye=eye, target=(0, -1, -zc), fov_y=70, width=width, height=width,
                 near=0.05, far=100)
    return Scene(name="floor", camera=cam, shapes=(floor,))


def test_perspective_interpolation_matches_reference_and_affine_distorts():
    far_ratio = _checker_floor(1.0, 40.0)   # vertex depth ratio 40
    near_ratio = _checker_floor(5.5, 11.5, eye=(0.0, 15.0, -4.0))  # from above: ratio ~1.2
    bad = {}
    for label, sc in (("large", far_ratio), ("small", near_ratio)):
        ref = _ref(sc, "whitted").frame.rgb
        hit = _ref(sc, "visibility").frame.prim_id >= 0
        assert hit.sum() > 200
        for interp in ("perspective", "affine"):
            f, _ = _render(sc, interpolation=interp, threads=1)
            wrong = np.abs(f.rgb - ref).max(-1) > 0.1
            bad[label, interp] = float(wrong[hit].mean())
    assert bad["large", "perspective"] < 0.05, bad   # checker edges only
    assert bad["small", "perspective"] < 0.05, bad
    assert bad["large", "affine"] > 0.2, bad         # the known distortion
    assert bad["large", "affine"] > 5 * bad["large", "perspective"], bad
    assert bad["small", "affine"] < 0.1, bad         # small depth ratio: affine nearly right


# ---------------------------------------------------------------- shadows
def test_shadow_maps_converge_to_raytraced_shadows():
    from rastray.impls.warp_raytracer import RaytracerSettings, WarpRaytracer

    sc = make("box_room", width=N, height=N)
    assert "shadows" in sc.requires
    rt = WarpRaytracer(RaytracerSettings(threads=2))
    rt.setup(sc)
    rt.render()
    ref = rt.frame().rgb
    rt.close()
    none, _ = _render(sc, shadows="none", threads=2)
    err_none = float(np.sqrt(np.mean((none.rgb - ref) ** 2)))
    errs = []
    for size in (16, 32, 64, 128, 256):
        f, st = _render(sc, shadow_map_size=size, threads=2)
        assert st["shadow_faces"] >= 1
        errs.append(float(np.sqrt(np.mean((f.rgb - ref) ** 2))))
    assert err_none > 0.01, "the scene must have visible shadows"
    assert all(b < a for a, b in zip(errs, errs[1:])), errs
    assert errs[-1] < 0.3 * errs[0] and errs[-1] < 0.3 * err_none, (errs, err_none)


def test_shadow_maps_drawn_only_where_read_equal_full_maps():
    """Shadow faces are rasterised only where shading reads them: texel marks (few lookups per
    texel: a small image, a large map) or a rectangle per face (dense lookups, a small map).
    Either way the frame is the same as with whole faces (a margin that covers every face), over
    two frames (the marks are stamped per frame, never cleared), and texel marks rasterise far
    fewer texels."""
    for name in ("box_room", "phong_spheres"):
        sc = make(name, width=48, height=48)
        for size, texel_level in ((256, 1), (16, 0)):
            frames, frags = [], []
            for margin in (None, 1 << 20):
                r = WarpRasterizer(RS(shadow_map_size=size, pcf=3, threads=2))
                r.setup(sc)
                assert r.maps.texel_level == texel_level
                if margin is not None:
                    r.sm_margin = margin
                r.render()
                r.render()
                frames.append(r.frame())
                frags.append(r.stats()["fragments"])
                rects = r.face_rects
                r.close()
            assert any(rc is not None for rc in rects)
            for aov in ("rgb", "depth", "prim_id"):
                np.testing.assert_array_equal(getattr(frames[0], aov), getattr(frames[1], aov),
                                              err_msg=(name, size, aov))
            if texel_level:
                assert frags[0] * 3 < frags[1], (name, frags)


def test_row_run_shadow_requests_cover_the_per_sample_rectangles(monkeypatch):
    """Rectangle requests (dense reads) walk rows by runs of one triangle and project a run's
    ends (``shade.shadow_request_rows``): every face's rectangle holds the one a request per
    sample gives, and the frame is the same (point and directional lights, runs across cube
    faces, spp 4, planar passes' stencils)."""
    from rastray.impls.warp_rasterizer import renderer as R

    from rastray.scenes import DirectionalLight

    for name, settings in (("box_room", {}), ("phong_spheres", {"spp": 4}), ("planar_mirror", {})):
        sc = make(name, width=64, height=64)
        if name == "box_room":  # a point light and a directional one
            sc = sc.replace(lights=sc.lights + (DirectionalLight((0.3, -1.0, 0.2), (0.5, 0.5, 0.5)),))
        out = []
        for rows in (False, True):
            monkeypatch.setattr(R, "ROW_REQUESTS", rows)
            r = WarpRasterizer(RS(shadow_map_size=128, threads=2, **settings))
            r.setup(sc)
            if not r.maps.texel_level and any(p.kind == "shadow" for p in r.passes):
                r.render()
                out.append((r.frame(), list(r.face_rects)))
            r.close()
        assert len(out) == 2, name  # (rectangle mode: a 64^2 frame, 128^2 maps)
        (f0, rc0), (f1, rc1) = out
        assert any(rc is not None for rc in rc0), name
        for a, b in zip(rc0, rc1):
            if a is not None:
                assert b is not None and b[0] <= a[0] and b[1] <= a[1] and b[2] >= a[2] and b[3] >= a[3], (name, a, b)
        for aov in ("rgb", "depth", "normal", "prim_id"):
            np.testing.assert_array_equal(getattr(f0, aov), getattr(f1, aov), err_msg=(name, aov))


def test_cluster_culling_and_sphere_order_keep_the_frame(monkeypatch):
    """Per-pass culling of triangle clusters on the host (outside a view plane, or all back
    faces) against binning every shape whole: the same frame, with far fewer triangles binned.
    And the icosphere's coherent order is a permutation whose runs are compact patches."""
    from rastray.impls.warp_rasterizer import renderer as R
    from rastray.impls.warp_rasterizer.vertex import icosphere

    v, f = icosphere(3)
    order = R.coherent_order(len(f))
    assert sorted(order.tolist()) == list(range(len(f)))
    c = v[f[order]].mean(1)
    runs = np.linalg.norm(np.diff(c, axis=0), axis=1).mean()
    assert runs < 0.5 * np.linalg.norm(np.diff(v[f].mean(1), axis=0), axis=1).mean()

    sc = make("spheres_checker", width=32, height=32, n_spheres=2)
    out = []
    for cluster in (R.CLUSTER, 1 << 30):
        monkeypatch.setattr(R, "CLUSTER", cluster)
        r = WarpRasterizer(RS(tessellation=4, shadow_map_size=128, cube_map_size=32, threads=2))
        r.setup(sc)
        r.render()
        binned = sum(b - a for p in r.passes for a, b in p.ranges)
        out.append((r.frame(), binned))
        r.close()
    (f1, n1), (f0, n0) = out
    assert n1 < 0.8 * n0, (n1, n0)
    for aov in ("rgb", "depth", "normal", "prim_id"):
        np.testing.assert_array_equal(getattr(f1, aov), getattr(f0, aov), err_msg=aov)


def test_closed_meshes_lose_their_back_faces_not_their_pixels(monkeypatch):
    """Back-face culling of closed, outward-oriented meshes seen from outside (renderer
    ``closed_outward``): the ant is one (the box_room walls are not), and a closed mesh
    rendered with and without culling gives the same frame with fewer triangles; a camera
    inside the mesh's bounding sphere keeps every face; a reversed winding or an open mesh
    is not culled at all."""
    from rastray.impls.warp_rasterizer import renderer as R

    ant = make("pyvista_mesh", width=64, height=64, name="ant").replace(lights=())
    mesh = next(s for s in ant.shapes if isinstance(s, Mesh))
    assert R.closed_outward(mesh.positions, mesh.indices)
    assert not R.closed_outward(mesh.positions, mesh.indices[:, ::-1])  # inward
    assert not R.closed_outward(mesh.positions, mesh.indices[1:])  # a hole
    box = make("box_room", width=8, height=8)
    walls = [s for s in box.shapes if isinstance(s, Mesh) and len(s.indices) == 2]
    assert walls and not any(R.closed_outward(s.positions, s.indices) for s in walls)
    out = []
    orig = R.closed_outward
    for closed in (orig, lambda p, i: False):
        monkeypatch.setattr(R, "closed_outward", closed)
        r = WarpRasterizer(RS(shadow_map_size=128, threads=2))
        r.setup(ant)
        r.render()
        rows = r.main.rows.numpy()
        out.append((r.frame(), int((rows[:, 1] >= rows[:, 0]).sum()), r.main.cull_np.copy()))
        r.close()
    (f1, n1, c1), (f0, n0, c0) = out
    assert c1.sum() >= 1 and c0.sum() == 0
    assert n1 < 0.7 * n0, (n1, n0)  # triangles left after binning: the back faces go
    for aov in ("rgb", "depth", "normal", "prim_id"):
        np.testing.assert_array_equal(getattr(f1, aov), getattr(f0, aov), err_msg=aov)
    # the eye inside the bounding sphere: nothing is culled in the main view
    centre = np.asarray(mesh.positions).mean(0)
    inside = ant.replace(camera=Camera(eye=tuple(centre), target=tuple(centre + (0.0, 0.0, 1.0)),
                                       up=(0.0, 1.0, 0.0), fov_y=60.0, width=8, height=8))
    monkeypatch.setattr(R, "closed_outward", orig)
    r = WarpRasterizer(RS(shadow_map_size=16, threads=1))
    r.setup(inside)
    assert r.main.cull_np.sum() == 0
    r.close()


def test_pcf_and_no_shadow_pass_without_lights():
    sc = make("vertex_color_triangle", width=16, height=16)
    _, st = _render(sc)
    assert st["shadow_faces"] == 0 and st["cube_faces"] == 0 and st["planar_passes"] == 0
    sc = make("box_room", width=32, height=32)
    f1, _ = _render(sc, shadow_map_size=64, pcf=1)
    f3, _ = _render(sc, shadow_map_size=64, pcf=3)
    assert not np.array_equal(f1.rgb, f3.rgb)


# ---------------------------------------------------------------- mirrors
def test_planar_mirror_is_nearly_exact_and_cube_maps_approximate():
    sc = make("planar_mirror", width=N, height=N)
    ref = _ref(sc, "whitted").frame.rgb
    errs = {}
    for refl in ("auto", "none", "cube_map"):
        f, st = _render(sc, reflections=refl, shadow_map_size=512)
        errs[refl] = float(np.sqrt(np.mean((f.rgb - ref) ** 2)))
        if refl == "auto":
            assert st["planar_passes"] == 1
    assert errs["auto"] < 0.01, errs
    assert errs["none"] > 4 * errs["auto"], errs
    # a small mirror ball far from what it reflects: the cube map's parallax error is small
    sc = _mirror_ball_in_box()
    ref = _ref(sc, "whitted").frame.rgb
    ball = _ref(sc, "visibility").frame.prim_id == sc.prim_offsets[-1]
    assert ball.sum() > 300
    errs = {}
    for refl, size in (("auto", 16), ("auto", 128), ("none", 16)):
        f, st = _render(sc, reflections=refl, cube_map_size=size)
        inner = ball & (f.prim_id == sc.prim_offsets[-1])  # off the tessellated silhouette
        errs[refl, size] = float(np.sqrt(np.mean((f.rgb[inner] - ref[inner]) ** 2)))
        if refl == "auto":
            assert st["cube_faces"] == 6
    assert errs["auto", 128] < 0.2 * errs["none", 16], errs
    # resolution does not buy much here: parallax (the ball's size) dominates the error
    assert abs(errs["auto", 128] - errs["auto", 16]) < 0.5 * errs["auto", 16], errs


def test_recursive_planar_mirrors_match_the_raytracer_bounce_by_bounce():
    """max_depth counts bounces as the raytracer counts them (a path that needs more is black):
    two facing mirrors, where each bounce adds a smaller reflection of the other mirror inside
    the last one. At every depth the rasterizer matches the raytracer at the same depth, also
    on exactly the pixels the last bounce changed (which the previous depth gets wrong), and
    each planar pass draws only what its parent shows of its mirror (the stencil)."""
    from rastray.impls.warp_raytracer import RaytracerSettings, WarpRaytracer

    sc = make("planar_mirror", width=N, height=N, facing=True)
    ra, rt, px = {}, {}, {}
    for k in range(4):
        ra[k], st = _render(sc, max_depth=k, shadow_map_size=512)
        # one per bounce: a plane never sees itself, and passes whose mirror their parent view
        # cannot show are dropped at setup (the back mirror, behind the camera, at level 1)
        assert st["planar_passes"] == k
        px[k] = st["planar_pixels"]
        r = WarpRaytracer(RaytracerSettings(max_depth=k))
        r.setup(sc)
        r.render()
        rt[k] = r.frame()
        r.close()
    front = np.isin(ra[0].prim_id, sc.prim_offsets[1] + np.arange(2))  # the mirror the camera sees
    assert front.sum() > 1000
    assert np.all(ra[0].rgb[front] == 0) and np.all(rt[0].rgb[front] == 0)  # max_depth 0: black
    # the first level draws exactly the main view's mirror pixels; each deeper one a part of it
    assert px[1] == front.sum() and 0 < px[3] - px[2] < px[2] - px[1] < px[1]
    for k, least in ((1, 200), (2, 100), (3, 10)):
        assert psnr(rt[k].rgb, ra[k].rgb) > 45, k
        bounce = np.abs(rt[k].rgb - rt[k - 1].rgb).max(-1) > 0.02  # what bounce k adds
        assert bounce.sum() >= least, (k, bounce.sum())
        agree = np.abs(ra[k].rgb - rt[k].rgb).max(-1)[bounce] <= 0.02
        missing = np.abs(ra[k - 1].rgb - rt[k].rgb).max(-1)[bounce] <= 0.02
        assert agree.mean() > 0.98 and missing.mean() < 0.05, (k, agree.mean(), missing.mean())


def test_recursive_planar_mirrors_beside_a_cube_mapped_ball(monkeypatch):
    """With a curved mirror too (cube maps: the stage-by-stage pipeline), deeper planar bounces
    change only planar-mirror pixels: the ball keeps its one cube-map level (it is black where
    a planar pass sees it), and frames do not depend on the band count."""
    from rastray.impls.warp_rasterizer import renderer
    from rastray.scenes import Mirror, Sphere

    sc = make("planar_mirror", width=48, height=48, facing=True)
    sc = sc.replace(shapes=(*sc.shapes, Sphere(center=(0.9, 1.3, 0.9), radius=0.3, material=Mirror((1.0, 1.0, 1.0)))))
    ball = sc.prim_offsets[-1]
    f1, _ = _render(sc, max_depth=1, cube_map_size=32, shadow_map_size=256)
    monkeypatch.setattr(renderer, "BAND_US", 1e-3)  # as many bands as allowed
    frames = [_render(sc, max_depth=3, cube_map_size=32, shadow_map_size=256, threads=t) for t in (1, 2)]
    (f3, st), (f3b, _) = frames
    assert st["cube_faces"] == 6 and st["planar_passes"] == 3
    for aov in ("rgb", "depth", "normal", "prim_id"):
        np.testing.assert_array_equal(getattr(f3, aov), getattr(f3b, aov), err_msg=aov)
    on_ball = f1.prim_id == ball
    assert on_ball.sum() > 20
    np.testing.assert_array_equal(f3.rgb[on_ball], f1.rgb[on_ball])
    changed = np.abs(f3.rgb - f1.rgb).max(-1) > 0
    assert changed.sum() > 50
    assert np.isin(f3.prim_id[changed], sc.prim_offsets[1] + np.arange(2)).all()  # the front mirror


def test_planar_scissors_change_nothing_but_the_work(monkeypatch):
    """Each planar pass is culled to its mirror's projected box in its parent view: frames are
    those of whole-view passes, with a mirror floor that crosses the near plane and three
    mirrors that see each other (eleven passes at three bounces), and fewer passes are kept."""
    from rastray.impls.warp_rasterizer import renderer
    from rastray.scenes import Mirror

    sc = make("planar_mirror", width=48, height=40, facing=True)
    sc = sc.replace(shapes=(sc.shapes[0].replace(material=Mirror((0.7, 0.7, 0.7))), *sc.shapes[1:]))
    f, st = _render(sc, max_depth=3, shadow_map_size=64)
    from rastray.impls.warp_rasterizer import reflections
    monkeypatch.setattr(renderer, "planar_paths", lambda sc, planar, depth, view_proj=None:
                        reflections.planar_paths(sc, planar, depth))  # no scissors
    g, sg = _render(sc, max_depth=3, shadow_map_size=64)
    assert st["planar_passes"] == 11 < sg["planar_passes"]
    assert st["planar_pixels"] == sg["planar_pixels"] > (f.prim_id >= 0).sum()
    for aov in ("rgb", "depth", "normal", "prim_id"):
        np.testing.assert_array_equal(getattr(f, aov), getattr(g, aov), err_msg=aov)


def _mirror_ball_in_box():
    from rastray.scenes import Mirror, Sphere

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
            col = colours[len(walls)]
            mat = Diffuse(col)  # constant: the error left is parallax and resolution, not aliasing
            walls.append(Mesh(positions=p, indices=np.array([[0, 1, 2], [0, 2, 3]]),
                              uvs=np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float), material=mat))
    c = np.array([3.0, 2.0, -1.0])  # off-centre: wall edges cross the cube faces
    ball = Sphere(center=tuple(c), radius=0.5, material=Mirror((1.0, 1.0, 1.0)))
    cam = Camera(eye=tuple(c + (0.3, 0.4, 2.5)), target=tuple(c), fov_y=30, width=N, height=N, near=0.05, far=100)
    return Scene(name="ball_in_box", camera=cam, shapes=(*walls, ball))


# ---------------------------------------------------------------- sampling, threads, spheres
def test_supersampling_matches_reference_and_threads_agree():
    sc = make("box_room", width=32, height=32)
    ref = _ref(sc, "whitted", spp=4).frame.rgb
    f4, _ = _render(sc, spp=4, shadow_map_size=512, threads=2)
    f1t, _ = _render(sc, spp=4, shadow_map_size=512, threads=1)
    for aov in ("rgb", "depth", "normal", "prim_id"):
        np.testing.assert_array_equal(getattr(f4, aov), getattr(f1t, aov), err_msg=aov)
    assert float(np.sqrt(np.mean((f4.rgb - ref) ** 2))) < 0.01
    f1, _ = _render(sc, spp=1, shadow_map_size=512)
    np.testing.assert_array_equal(f1.prim_id, f4.prim_id)


def test_fused_band_jobs_keep_the_frame_stage_by_stage(monkeypatch):
    """Without cube maps a band job runs raster, shadow requests and shading of its rows for
    every view (planar passes, then the main view) without a barrier between them: frames equal
    the stage-by-stage pipeline's, with 4 bands (their count forced up) against one, for unlit
    and lit frames, dense (rectangle) and sparse (texel marks: lookups kept for shading)
    shadow requests, a planar mirror, supersampling, and facing mirrors three bounces deep
    (stencils made band by band from the pass before)."""
    from rastray.impls.warp_rasterizer import renderer

    room = make("box_room", width=48, height=40)
    cases = [(room.replace(lights=()), {}, 0, 0), (room, {"shadow_map_size": 16}, 0, 0),
             (room, {"shadow_map_size": 256, "pcf": 3}, 1, 0),
             (make("planar_mirror", width=40, height=48), {"spp": 4}, 1, 1),
             (make("planar_mirror", width=48, height=40, facing=True), {"spp": 4, "max_depth": 3}, 1, 3),
             (make("pyvista_mesh", width=48, height=48, name="ant"), {}, 1, 0)]
    for sc, st, texel_level, planar in cases:
        frames = []
        for fuse, threads in ((False, 1), (True, 2)):
            monkeypatch.setattr(renderer, "FUSE", fuse)
            monkeypatch.setattr(renderer, "BAND_US", 1e-3)  # as many bands as allowed
            r = WarpRasterizer(RS(threads=threads, **st))
            r.setup(sc)
            assert r.fused == fuse and len(r.main.bands) == (2 * renderer.BANDS_PER_THREAD if fuse else 1)
            assert r.maps.texel_level == texel_level, (sc.name, st)
            assert sum(p.kind == "planar" for p in r.passes) == planar
            r.render()
            r.render()
            frames.append(r.frame())
            r.close()
        assert (frames[0].prim_id >= 0).mean() > 0.3, sc.name
        for aov in ("rgb", "depth", "normal", "prim_id"):
            np.testing.assert_array_equal(getattr(frames[0], aov), getattr(frames[1], aov),
                                          err_msg=(sc.name, st, aov))


def test_cube_maps_drawn_only_where_read_equal_full_faces(monkeypatch):
    """Cube-map faces rasterise and shade only the texels the main view's mirrors read, and the
    raster skips a triangle whose box holds no such texel before its setup (the coarse mask
    test): the frame, and every texel it reads, equal those of faces drawn whole (every texel
    marked, so the coarse test rejects nothing), over two frames."""
    from rastray.impls.warp_rasterizer.renderer import WarpRasterizer as R

    sc = make("spheres_checker", width=40, height=40)
    orig = R._mirror_requests
    out = []
    for full in (False, True):
        if full:
            def every_texel(self, band, y0, y1):
                orig(self, band, y0, y1)
                m = self.mirrors  # (threads=1: no other band is marking now)
                m.cube_mask.fill_(1)
                m.cube_zbuf.fill_(1.0e300)
                m.cube_tbuf.fill_(-1)
            monkeypatch.setattr(R, "_mirror_requests", every_texel)
        r = WarpRasterizer(RS(cube_map_size=64, shadow_map_size=256, tessellation=4, threads=1))
        r.setup(sc)
        assert r.stats()["cube_faces"] == 6
        r.render()
        r.render()
        read = r.mirrors.cube_mask.numpy() != 0
        out.append((r.frame(), read, r.mirrors.cube_rgb.numpy().copy(), r.stats()["fragments"]))
        r.close()
    (f0, read, rgb0, frags0), (f1, read1, rgb1, frags1) = out
    assert read1.all() and 0 < read.mean() < 0.5, read.mean()  # non-trivial: most texels unread
    assert frags0 < frags1
    np.testing.assert_array_equal(rgb0[read], rgb1[read])
    for aov in ("rgb", "depth", "normal", "prim_id"):
        np.testing.assert_array_equal(getattr(f0, aov), getattr(f1, aov), err_msg=aov)


def test_tile_pool_map_runs_every_item_once_in_order_on_the_caller_too():
    """``TilePool.map`` (and ``run``, over the bands): results in item order, each item run once, by the calling thread and
    the pool's threads together (the caller takes items instead of waiting); errors propagate."""
    import threading
    import time

    from rastray.impls.tiles import TilePool

    pool = TilePool(8, 2)
    seen = []

    def job(i):
        time.sleep(0.002)  # (the GIL released: both threads take items)
        seen.append((i, threading.get_ident()))
        return i * i

    assert pool.map(job, range(12)) == [i * i for i in range(12)]
    assert sorted(i for i, _ in seen) == list(range(12))
    who = {t for _, t in seen}
    assert threading.get_ident() in who and len(who) == 2
    assert pool.map(job, []) == [] and pool.map(job, [3]) == [9]
    import os
    if hasattr(os, "sched_getaffinity"):  # the helper, kept off the caller's CPU while it works, is free after
        for tid in pool._helper_ids:
            assert os.sched_getaffinity(tid) == os.sched_getaffinity(0)

    def bad(i):
        if i == 5:
            raise ValueError("job 5")
        return i

    with pytest.raises(ValueError, match="job 5"):
        pool.map(bad, range(8))
    # run (the raytracer's bands): every band once, the caller taking bands too
    bands = []
    pool.run(lambda y0, y1: (time.sleep(0.002), bands.append((y0, y1, threading.get_ident()))))
    assert sorted((a, b) for a, b, _ in bands) == pool.bands and pool.bands[-1][1] == 8
    assert threading.get_ident() in {t for _, _, t in bands}
    pool.close()
    assert TilePool(8, 1).map(job, range(3)) == [0, 1, 4]


def test_sphere_tessellation_error_shrinks_with_level():
    sc = make("spheres_checker", width=N, height=N, n_spheres=3)
    vis = _ref(sc, "visibility").frame
    agree = []
    for level in (1, 3, 5):
        f, st = _render(sc, tessellation=level, shadows="none", reflections="none")
        assert st["triangles"] == 2 + 3 * 20 * 4 ** level
        agree.append(float((f.prim_id == vis.prim_id).mean()))
    assert agree[0] < agree[1] <= agree[2] and agree[2] > 0.998, agree


def test_settings_validation():
    with pytest.raises(ValueError, match="depth_format"):
        RS(depth_format="float16")
    with pytest.raises(ValueError, match="subpixel_bits"):
        RS(subpixel_bits=20)
    with pytest.raises(ValueError, match="pcf"):
        RS(pcf=0)
    from rastray.impls import base
    assert base.get("warp_rasterizer") is WarpRasterizer
    with pytest.raises(ValueError, match="max_depth"):
        RS(max_depth=-1)
    assert RS().max_depth == 1 and RS(max_depth=0).max_depth == 0 and RS(max_depth=5).max_depth == 5


# ---------------------------------------------------------------- the texture-coordinate rule
def test_checker_on_a_mesh_without_uvs_uses_barycentrics_like_raytracer_and_mitsuba():
    """DESIGN.md: a mesh without uvs uses the triangle's barycentric coordinates as uv (Mitsuba's
    rule). Unlit, so radiance = albedo: rasterizer == raytracer == Mitsuba off checker edges."""
    from rastray.impls.warp_raytracer import RaytracerSettings, WarpRaytracer

    pos = [[-2, -1, -2], [2, -1, -2], [2, -1, 2], [-2, -1, 2], [0, 1.5, -1.5]]
    mesh = Mesh(positions=pos, indices=[[0, 2, 1], [0, 3, 2], [0, 1, 4]],
                material=Diffuse(Checker((0.9, 0.7, 0.2), (0.1, 0.2, 0.6), scale=6)))
    sc = Scene("checker_no_uvs", Camera(eye=(0.5, 2.5, 4), target=(0, 0, -0.5), width=48, height=48),
               shapes=(mesh,))
    assert mesh.uvs is None and "checker" in sc.requires
    ref = _ref(sc, "whitted").frame.rgb
    r = WarpRaytracer(RaytracerSettings())
    r.setup(sc)
    r.render()
    rt = r.frame().rgb
    r.close()
    ra = _render(sc)[0].rgb
    vis = _ref(sc, "visibility").frame.prim_id
    inner = _interior(vis)
    # both checker colours show (the rule is exercised, not a flat colour0)
    c0 = np.abs(ref - [0.9, 0.7, 0.2]).max(-1) < 1e-3
    c1 = np.abs(ref - [0.1, 0.2, 0.6]).max(-1) < 1e-3
    assert c0[inner].mean() > 0.2 and c1[inner].mean() > 0.2
    for name, img in (("raytracer", rt), ("rasterizer", ra)):
        same = np.abs(img - ref).max(-1) < 1e-4
        assert same[inner].mean() >= 0.98, (name, same[inner].mean())  # checker edges apart
        assert psnr(ref, img) >= 28.0, (name, psnr(ref, img))          # passes the default gate


# ---------------------------------------------------------------- float64 far from the origin
def _lit_scene(res=32):
    """Phong icosphere, mirror sphere (cube map), checker floor, a point and a directional light."""
    from rastray.scenes import DirectionalLight, Mirror, Phong, PointLight, Sphere
    from rastray.scenes.generators._geometry import floor, geodesic_sphere

    p, t = geodesic_sphere(3)
    shapes = (floor(0.0, 4.0, material=Diffuse(Checker((0.8, 0.8, 0.8), (0.15, 0.15, 0.15), scale=8)), uvs=True),
              Mesh(p * 0.6 + [-0.7, 0.6, 0], t, normals=p,
                   material=Phong(kd=(0.45, 0.12, 0.1), ks=(0.35,) * 3, exponent=40)),
              Sphere((0.8, 0.55, 0.2), 0.55, material=Mirror((0.9, 0.9, 0.9))))
    cam = Camera(eye=(0, 1.6, 3.8), target=(0, 0.45, 0), fov_y=45, width=res, height=res, near=0.05, far=100)
    return Scene("lit", cam, shapes, (PointLight((-1.5, 3.0, 2.5), (14.0,) * 3),
                                      DirectionalLight((0.4, -1.0, -0.5), (0.7,) * 3)))


def test_float64_depth_format_shades_far_from_the_origin_as_at_the_origin():
    """depth_format=float64 renders camera-relative (the scene shifted by -eye in float64 on the
    host), so the float32 shading stages see small coordinates: a lit scene moved by 1e5 / 1e6
    renders as at the origin (before: 36.5 / 20.5 dB). float32 visibly fails at 1e6."""
    sc = _lit_scene()
    base64, _ = _render(sc, depth_format="float64")
    base32, _ = _render(sc)
    assert base64.rgb.std() > 0.05 and (base64.prim_id >= 0).mean() > 0.5
    for off in (1e5, 1e6):
        far = sc.translated((off, off, off))
        f, _ = _render(far, depth_format="float64")
        assert psnr(base64.rgb, f.rgb) >= 80.0, (off, psnr(base64.rgb, f.rgb))
        np.testing.assert_array_equal(f.prim_id, base64.prim_id)
        np.testing.assert_allclose(f.depth, base64.depth, rtol=1e-6)
    f32, _ = _render(sc.translated((1e6, 1e6, 1e6)))
    assert psnr(base32.rgb, f32.rgb) < 28.0  # float32 world positions: the gate would fail it


def test_vector_fragments_and_unlit_rows_keep_the_frame(monkeypatch):
    """The main view's vec8 chunks (``raster.frag_chunk8``: setup, depth test and writes as
    clang vectors) and the unlit row shading (``shade.unlit_rows_kernel``: runs of a triangle
    along a row, eight pixels at a time) against the lane loop and the per-pixel shading
    kernel: the same frames in every depth format, odd widths (chunks past a row's end, row
    tails), with near clipping (the ant's frame cut by the near plane) and several bands."""
    from rastray.impls.warp_rasterizer import raster, renderer

    monkeypatch.setattr(renderer, "BAND_US", 1e-3)  # as many bands as allowed
    rows_ok = renderer.unlit_rows_ok
    scenes = [make("box_room", width=61, height=47).replace(lights=()),
              make("pyvista_mesh", width=67, height=53, name="ant").replace(lights=())]
    near = scenes[1].replace(camera=scenes[1].camera.replace(near=0.9 * float(np.linalg.norm(
        np.asarray(scenes[1].camera.eye) - np.asarray(scenes[1].camera.target)))))
    scenes.append(near)
    for sc in scenes:
        for fmt in ("float32", "reversed_float32", "unorm24", "float64"):
            frames = []
            for fast in (False, True):
                monkeypatch.setattr(raster, "CHUNK8", fast)
                monkeypatch.setattr(renderer, "unlit_rows_ok", rows_ok if fast else
                                    (lambda *a: False))
                r = WarpRasterizer(RS(threads=2, depth_format=fmt))
                r.setup(sc)
                assert (r.main.rows_k is not None) == fast
                r.render()
                frames.append((r.frame(), r.stats()["fragments"]))
                if sc is near:
                    assert r.stats()["triangles_clipped"] > 10
                r.close()
            (f0, n0), (f1, n1) = frames
            assert n0 == n1 and (f0.prim_id >= 0).mean() > 0.2, (sc.name, fmt)
            for aov in ("rgb", "depth", "normal", "prim_id"):
                np.testing.assert_array_equal(getattr(f0, aov), getattr(f1, aov), err_msg=(sc.name, fmt, aov))
