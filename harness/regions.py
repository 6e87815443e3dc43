"""Region masks: where in the image a renderer loses accuracy.

Every mask is a bool (H, W) array derived from the *reference's* own AOVs (the visibility
reference at pixel centres) and the scene, never from the renderer under test, so every renderer
is judged on the same pixels.

==========  ====================================================================================
region      pixels
==========  ====================================================================================
all         every pixel
background  the primary ray misses (reference prim_id == -1)
boundary    the shape hit (or miss) changes within 1 px: some 8-neighbour sees another shape;
            triangle edges inside one mesh are not boundaries (prim_id -> shape via
            ``Scene.prim_offsets``)
mirror      the primary hit is on a mirror material
textured    the primary hit is on a checker / image / vertex-colour material
shadow      a lit, non-mirror surface point that faces at least one light (``dot(n, wi) > 0``,
            n flipped toward the viewer) which is blocked: a shadow ray to it hits a shape
shadow_edge a hit pixel whose shadow state changes within 1 px (either side of a shadow's
            outline: where shadow maps and shadow rays disagree first)
==========  ====================================================================================

The shadow test uses the scene's geometry in numpy (choice documented here): the hit point is
rebuilt from the reference depth along the pixel-centre ray, offset along the flipped reference
normal, and tested against every sphere analytically and every triangle (Moller-Trumbore) after a
per-mesh bounding-box cull. This is exact for the reference's own hit points (unlike comparing the
Whitted image against an unshadowed estimate, which needs every texture re-evaluated). Brute force
costs O(pixels x triangles) (2e7 tests/s measured); above ``BRUTE_FORCE_TESTS`` per light the
triangles go into a ``wp.Mesh`` BVH and Warp's any-hit ray query answers instead
(``rastray.impls.warp_common.occlusion``, float32; the two agree on the test scenes,
tests/test_metrics.py and tests/test_warp_common.py). Masks are cached per (scene key, reference).
"""
from __future__ import annotations

import numpy as np

REGIONS = ("background", "boundary", "mirror", "textured", "shadow", "shadow_edge")
BRUTE_FORCE_TESTS = 2e6  # ray x triangle tests per light above which Warp's BVH is used

_CACHE: dict = {}


def shape_ids(prim_id: np.ndarray, prim_offsets) -> np.ndarray:
    """Shape index (H, W) int32 of every pixel's primitive, -1 on a miss."""
    prim = np.asarray(prim_id)
    off = np.asarray(prim_offsets if prim_offsets is not None else [0], dtype=np.int64)
    sid = np.searchsorted(off, prim, side="right") - 1
    return np.where(prim < 0, -1, sid).astype(np.int32)


def boundary_mask(ids: np.ndarray) -> np.ndarray:
    """Pixels whose id differs from any of their 8 neighbours (edges clamp)."""
    ids = np.asarray(ids)
    p = np.pad(ids, 1, mode="edge")
    h, w = ids.shape
    out = np.zeros(ids.shape, dtype=bool)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dy or dx:
                out |= p[1 + dy:1 + dy + h, 1 + dx:1 + dx + w] != ids
    return out


def hit_points(camera, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World-space points (H, W, 3) of the pixel-centre rays at view-space ``depth``, and the ray
    directions. Misses (non-finite depth) give non-finite points."""
    eye, d = camera.rays(1)
    d = d[:, :, 0, :]
    fwd = camera.basis()[0]
    t = np.asarray(depth, dtype=np.float64) / (d @ fwd)
    return eye + d * t[..., None], d


def _segment_blocked_spheres(o, w, tmax, spheres) -> np.ndarray:
    hit = np.zeros(len(o), dtype=bool)
    for s in spheres:
        oc = o - np.asarray(s.center)
        b = np.einsum("ij,ij->i", oc, w)
        c = np.einsum("ij,ij->i", oc, oc) - s.radius ** 2
        disc = b * b - c
        ok = disc >= 0
        sq = np.sqrt(np.where(ok, disc, 0))
        t0, t1 = -b - sq, -b + sq
        t = np.where(t0 > 0, t0, t1)
        hit |= ok & (t > 0) & (t < tmax)
    return hit


def _segment_blocked_mesh(o, w, tmax, mesh, chunk=2048) -> np.ndarray:
    hit = np.zeros(len(o), dtype=bool)
    lo, hi = mesh.bounds()
    pad = 1e-6 * (float(np.max(hi - lo)) + 1.0)
    lo, hi = lo - pad, hi + pad
    # slab test against the mesh's bounding box first
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / w
        ta, tb = (lo - o) * inv, (hi - o) * inv
    tn = np.nanmax(np.minimum(ta, tb), axis=1)
    tf = np.nanmin(np.maximum(ta, tb), axis=1)
    cand = np.flatnonzero((tf >= np.maximum(tn, 0)) & (tn < tmax))
    if cand.size == 0:
        return hit
    p = mesh.positions
    a, b, c = p[mesh.indices[:, 0]], p[mesh.indices[:, 1]], p[mesh.indices[:, 2]]
    e1, e2 = b - a, c - a
    rows = max(1, int(chunk * 256 // max(len(a), 1)))
    for s in range(0, cand.size, rows):
        idx = cand[s:s + rows]
        oo, ww, tm = o[idx][:, None, :], w[idx][:, None, :], tmax[idx][:, None]
        pv = np.cross(ww, e2[None])
        det = np.einsum("rtk,tk->rt", pv, e1)
        ok = np.abs(det) > 1e-14
        inv_det = 1.0 / np.where(ok, det, 1.0)
        tv = oo - a[None]
        u = np.einsum("rtk,rtk->rt", tv, pv) * inv_det
        qv = np.cross(tv, e1[None])
        v = np.einsum("rtk,rtk->rt", ww, qv) * inv_det
        t = np.einsum("rtk,tk->rt", qv, e2) * inv_det
        blk = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0) & (t < tm)
        hit[idx] = blk.any(axis=1)
    return hit


def _segment_blocked_bvh(o, w, tmax, meshes) -> np.ndarray:
    """Warp's BVH any-hit query (``rastray.impls.warp_common.occlusion``; Warp imported only
    when a scene needs it)."""
    from rastray.impls.warp_common.occlusion import segments_blocked

    return segments_blocked(meshes, o, w, tmax)


def shadow_mask(scene, depth: np.ndarray, normal: np.ndarray, eligible: np.ndarray, *,
                accel: str = "auto") -> np.ndarray:
    """Pixels (inside ``eligible``) facing a light that a shadow ray finds blocked. ``accel``:
    'auto' (brute force for small scenes, Warp BVH above ``BRUTE_FORCE_TESTS``), 'brute', 'bvh'."""
    from rastray.scenes.light import DirectionalLight
    from rastray.scenes.mesh import Mesh
    from rastray.scenes.sphere import Sphere

    h, w = depth.shape
    out = np.zeros((h, w), dtype=bool)
    sel = eligible & np.isfinite(depth)
    if not scene.lights or not sel.any():
        return out
    ntri = sum(m.num_triangles for m in scene.shapes if isinstance(m, Mesh))
    use_bvh = accel == "bvh" or (accel == "auto" and int(sel.sum()) * ntri > BRUTE_FORCE_TESTS)
    pts, dirs = hit_points(scene.camera, depth)
    p = pts[sel]
    n = np.asarray(normal, dtype=np.float64)[sel]
    d = dirs[sel]
    n = np.where((np.einsum("ij,ij->i", n, d) > 0)[:, None], -n, n)  # two-sided: face the viewer
    lo, hi = scene.bounds()
    eps = 1e-4 * (float(np.max(hi - lo)) + 1.0)
    origin = p + n * eps
    spheres = [s for s in scene.shapes if isinstance(s, Sphere)]
    meshes = [s for s in scene.shapes if isinstance(s, Mesh)]
    blocked_any = np.zeros(len(p), dtype=bool)
    for li in scene.lights:
        if isinstance(li, DirectionalLight):
            wi = -np.asarray(li.direction, dtype=np.float64)
            wi = np.broadcast_to(wi / np.linalg.norm(wi), p.shape)
            tmax = np.full(len(p), np.inf)
        else:
            v = np.asarray(li.position, dtype=np.float64) - origin
            dist = np.linalg.norm(v, axis=1)
            wi = v / np.maximum(dist, 1e-300)[:, None]
            tmax = dist * (1 - 1e-7)
        facing = np.einsum("ij,ij->i", n, wi) > 0
        idx = np.flatnonzero(facing & ~blocked_any)
        if idx.size == 0:
            continue
        o, ww, tm = origin[idx], np.ascontiguousarray(wi[idx]), tmax[idx]
        blk = _segment_blocked_spheres(o, ww, tm, spheres)
        rest = np.flatnonzero(~blk)
        if use_bvh and meshes and rest.size:
            blk[rest] |= _segment_blocked_bvh(o[rest], ww[rest], tm[rest], meshes)
        else:
            for m in meshes:
                rest = np.flatnonzero(~blk)
                if rest.size == 0:
                    break
                blk[rest] |= _segment_blocked_mesh(o[rest], ww[rest], tm[rest], m)
        blocked_any[idx] |= blk
    out[sel] = blocked_any
    return out


def region_masks(vis_frame, scene=None) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """Masks (name -> bool (H, W)) from a reference frame's AOVs (prim_id, depth, normal) and
    ``scene``; and notes (name -> why a region is absent). Without a scene only ``background``
    and a prim_id-based ``boundary`` exist."""
    from rastray.scenes.material import Mirror, base_texture
    from rastray.scenes.texture import Checker, ImageTexture, VertexColors

    prim = vis_frame.prim_id
    if prim is None:
        return {}, {r: "reference has no prim_id" for r in REGIONS}
    prim = np.asarray(prim)
    masks: dict[str, np.ndarray] = {"background": prim < 0}
    notes: dict[str, str] = {}
    if scene is None:
        masks["boundary"] = boundary_mask(prim)
        for r in ("mirror", "textured", "shadow", "shadow_edge"):
            notes[r] = "no scene given"
        return masks, notes
    sid = shape_ids(prim, scene.prim_offsets)
    masks["boundary"] = boundary_mask(sid)
    mirror_s = np.array([isinstance(s.material, Mirror) for s in scene.shapes] + [False])
    tex_s = np.array([isinstance(base_texture(s.material), (Checker, ImageTexture, VertexColors))
                      for s in scene.shapes] + [False])
    masks["mirror"] = mirror_s[sid]  # index -1 (miss) lands on the trailing False
    masks["textured"] = tex_s[sid]
    if vis_frame.depth is None or vis_frame.normal is None:
        notes["shadow"] = notes["shadow_edge"] = "reference has no depth/normal"
    else:
        sh = shadow_mask(scene, np.asarray(vis_frame.depth), np.asarray(vis_frame.normal),
                         (prim >= 0) & ~masks["mirror"])
        masks["shadow"] = sh
        masks["shadow_edge"] = boundary_mask(sh.astype(np.int8)) & (prim >= 0)
    return masks, notes


def cached_region_masks(vis_frame, scene=None) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """:func:`region_masks`, memoised per (scene key, reference prim_id bytes hash)."""
    if vis_frame.prim_id is None:
        return region_masks(vis_frame, scene)
    import hashlib

    h = hashlib.sha1(np.ascontiguousarray(vis_frame.prim_id).tobytes())
    if vis_frame.depth is not None:
        h.update(np.ascontiguousarray(vis_frame.depth).tobytes())
    key = (getattr(scene, "key", None), h.hexdigest())
    if key not in _CACHE:
        if len(_CACHE) > 64:
            _CACHE.clear()
        _CACHE[key] = region_masks(vis_frame, scene)
    return _CACHE[key]
