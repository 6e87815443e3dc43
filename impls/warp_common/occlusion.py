"""Segment occlusion over a scene's meshes: does anything lie between o and o + t w, 0 < t < tmax?

The harness's shadow region masks ask this for many pixels at once (harness/regions.py: a
numpy brute force for small scenes, this BVH query above its threshold). It is a Warp query, so
it lives here, below the harness: ``wp.Mesh`` (Warp's BVH with its Woop test, float32), any-hit.
"""
from __future__ import annotations

import numpy as np

from .runtime import init

_KERNEL = None


def _kernel():
    global _KERNEL
    if _KERNEL is None:
        import warp as wp

        @wp.kernel(enable_backward=False)
        def occluded(mesh: wp.uint64, orig: wp.array(dtype=wp.vec3), dirs: wp.array(dtype=wp.vec3),
                     tmax: wp.array(dtype=wp.float32), out: wp.array(dtype=wp.int32)):
            tid = wp.tid()
            if wp.mesh_query_ray_anyhit(mesh, orig[tid], dirs[tid], tmax[tid]):
                out[tid] = 1

        _KERNEL = occluded
    return _KERNEL


def segments_blocked(meshes, origins, directions, tmax) -> np.ndarray:
    """(N,) bool: segment i, from ``origins[i]`` along unit ``directions[i]`` up to ``tmax[i]``
    (``inf`` allowed), is blocked by a triangle of ``meshes`` (``rastray.scenes.Mesh`` objects,
    or (positions, indices) pairs). Float32 (Warp's BVH), any-hit."""
    init()
    import warp as wp

    pts, idx, k = [], [], 0
    for m in meshes:
        p, f = (m.positions, m.indices) if hasattr(m, "positions") else m
        pts.append(np.asarray(p, np.float64))
        idx.append(np.asarray(f, np.int64) + k)
        k += len(pts[-1])
    o = np.asarray(origins, np.float64).reshape(-1, 3)
    n = len(o)
    if n == 0 or not pts:
        return np.zeros(n, dtype=bool)
    dev = "cpu"
    mesh = wp.Mesh(points=wp.array(np.concatenate(pts).astype(np.float32), dtype=wp.vec3, device=dev),
                   indices=wp.array(np.concatenate(idx).astype(np.int32).ravel(), dtype=wp.int32, device=dev))
    out = wp.zeros(n, dtype=wp.int32, device=dev)
    tm = np.minimum(np.asarray(tmax, np.float64).reshape(-1), 3.0e38).astype(np.float32)
    wp.launch(_kernel(), dim=n, inputs=[
        mesh.id, wp.array(o.astype(np.float32), dtype=wp.vec3, device=dev),
        wp.array(np.asarray(directions, np.float64).reshape(-1, 3).astype(np.float32), dtype=wp.vec3, device=dev),
        wp.array(tm, dtype=wp.float32, device=dev), out], device=dev)
    return out.numpy().astype(bool)
