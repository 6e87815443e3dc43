"""The low-level API for the stability suite: trace given rays against triangles (and spheres).

Kept stable and documented: ``trace(positions, indices, origins, directions, ...)`` and
``trace_scene(scene, origins, directions, settings)`` return numpy arrays::

    t     (N,) float64  hit distance along the given (not necessarily unit) direction, inf on a miss
    prim  (N,) int32    triangle index (trace) / global prim id (trace_scene), -1 on a miss
    u, v  (N,) float64  barycentrics of the hit, p = (1-u-v) A + u B + v C (0 for spheres)
    hits  (N,) int32    with count_all=True: how many triangles (sphere crossings) the ray
                        crosses with t > tmin, by brute force over every primitive; else -1
"""
import functools

import numpy as np
import warp as wp

from ._types import NO_ADJOINT as _NO_ADJOINT
from ._types import Types, init, named, types_for
from .geometry import counter, geom_struct, queries, upload, upload_scene


@functools.lru_cache(maxsize=None)
def _trace_kernel(T: Types, intersector: str, mode: str, tris: bool, spheres: bool, count_all: bool):
    real, vec3 = T.real, T.vec3
    G = geom_struct(T)
    closest, _ = queries(T, intersector, mode, tris, spheres)
    cnt = counter(T, intersector, tris, spheres)
    COUNT = count_all

    def k(g: G, orig: wp.array(dtype=vec3), dirs: wp.array(dtype=vec3), tmin: real,
          out_t: wp.array(dtype=real), out_k: wp.array(dtype=wp.int32),
          out_i: wp.array(dtype=wp.int32), out_u: wp.array(dtype=real), out_v: wp.array(dtype=real),
          out_n: wp.array(dtype=wp.int32)):
        tid = wp.tid()
        o = orig[tid]
        d = dirs[tid]
        t, kind, idx, u, v = closest(g, o, d, tmin, real(1.0e30))
        out_t[tid] = t
        out_k[tid] = kind
        out_i[tid] = idx
        out_u[tid] = u
        out_v[tid] = v
        if wp.static(COUNT):
            out_n[tid] = cnt(g, o, d, tmin)
        else:
            out_n[tid] = -1

    named(k, f"rt_trace_{intersector}_{mode}_{int(tris)}{int(spheres)}{int(count_all)}_{T.sfx}")
    return wp.kernel(k, module="unique", module_options=_NO_ADJOINT)


def _run(gd, origins, directions, tmin, intersector, count_all):
    T = gd.T
    d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    o = np.broadcast_to(np.asarray(origins, dtype=np.float64), d.shape) if np.ndim(origins) == 1 \
        else np.asarray(origins, dtype=np.float64).reshape(-1, 3)
    n = len(d)
    if len(o) != n:
        raise ValueError(f"{len(o)} origins for {n} directions")
    k = _trace_kernel(T, intersector, gd.mode, gd.ntri > 0, gd.nsph > 0, bool(count_all))
    dev = "cpu"
    orig = wp.array(np.ascontiguousarray(o, dtype=T.np), dtype=T.vec3, device=dev)
    dirs = wp.array(np.ascontiguousarray(d, dtype=T.np), dtype=T.vec3, device=dev)
    ot = wp.zeros(n, dtype=T.real, device=dev)
    ok_ = wp.zeros(n, dtype=wp.int32, device=dev)
    oi = wp.zeros(n, dtype=wp.int32, device=dev)
    ou = wp.zeros(n, dtype=T.real, device=dev)
    ov = wp.zeros(n, dtype=T.real, device=dev)
    on = wp.zeros(n, dtype=wp.int32, device=dev)
    wp.launch(k, dim=n, inputs=[gd.struct, orig, dirs, T.real(tmin), ot, ok_, oi, ou, ov, on], device=dev)
    wp.synchronize_device(dev)
    kind = ok_.numpy()
    t = ot.numpy().astype(np.float64)
    t[kind < 0] = np.inf
    return dict(t=t, kind=kind, idx=oi.numpy(), u=ou.numpy().astype(np.float64),
                v=ov.numpy().astype(np.float64), hits=on.numpy())


def trace(positions, indices, origins, directions, *, intersector: str = "watertight",
          precision: str = "float32", accel: str = "bvh8", tmin: float = 0.0,
          count_all: bool = False) -> dict:
    """Closest hits of rays against one triangle soup (numpy in, numpy out; see module doc).

    ``origins`` is (N, 3) or one (3,) origin for every ray. Builds the accel on each call.
    """
    init()
    T = types_for(precision)
    if accel not in ("bvh8", "bvh", "wp_mesh", "none"):
        raise ValueError(f"accel must be 'bvh8', 'bvh', 'wp_mesh' or 'none', got {accel!r}")
    tri = np.asarray(indices).reshape(-1, 3)
    gd = upload(T, intersector, accel, positions=np.asarray(positions, dtype=np.float64).reshape(-1, 3),
                triangles=tri)
    r = _run(gd, origins, directions, tmin, intersector, count_all)
    return dict(t=r["t"], prim=np.where(r["kind"] >= 0, r["idx"], -1).astype(np.int32),
                u=r["u"], v=r["v"], hits=r["hits"])


def trace_scene(scene, origins, directions, settings=None, *, tmin: float = 0.0,
                count_all: bool = False) -> dict:
    """Closest hits of rays against every shape of ``scene`` with the settings' intersector,
    accel and precision; ``prim`` is the global prim id (Scene.prim_offsets)."""
    from .settings import RaytracerSettings

    init()
    s = settings or RaytracerSettings()
    T = types_for(s.precision)
    gd, arrs = upload_scene(scene, T, s.intersector, s.accel)
    r = _run(gd, origins, directions, tmin, s.intersector, count_all)
    prim = np.full(len(r["t"]), -1, dtype=np.int32)
    tri = r["kind"] == 0
    sph = r["kind"] == 1
    if tri.any():
        prim[tri] = arrs["tri_prim"][r["idx"][tri]]
    if sph.any():
        prim[sph] = arrs["sph_prim"][r["idx"][sph]]
    u = np.where(tri, r["u"], 0.0)
    v = np.where(tri, r["v"], 0.0)
    return dict(t=r["t"], prim=prim, u=u, v=v, hits=r["hits"])


@functools.lru_cache(maxsize=None)
def _spawn_kernel(T: Types, offset: str):
    from .shade import spawn
    sp = spawn(T, offset)
    vec3, real = T.vec3, T.real

    def k(p: wp.array(dtype=vec3), n: wp.array(dtype=vec3), d: wp.array(dtype=vec3), eps: real,
          out: wp.array(dtype=vec3)):
        tid = wp.tid()
        out[tid] = sp(p[tid], n[tid], d[tid], eps)

    named(k, f"rt_spawn_kernel_{offset}_{T.sfx}")
    return wp.kernel(k, module="unique", module_options=_NO_ADJOINT)


def spawn_offset(p, n, d, settings=None) -> np.ndarray:
    """Origins (N, 3) of rays leaving points ``p`` (geometric normals ``n``) in directions ``d``,
    computed by the very function the renderer uses for shadow and mirror rays (the settings'
    ``ray_offset``, ``ray_epsilon`` and ``precision``): the origin moves to d's side of the surface."""
    from .settings import RaytracerSettings

    init()
    s = settings or RaytracerSettings()
    T = types_for(s.precision)
    p, n, d = (np.ascontiguousarray(np.asarray(a, dtype=np.float64).reshape(-1, 3), dtype=T.np)
               for a in (p, n, d))
    out = wp.zeros(len(p), dtype=T.vec3, device="cpu")
    wp.launch(_spawn_kernel(T, s.ray_offset), dim=len(p),
              inputs=[wp.array(p, dtype=T.vec3, device="cpu"), wp.array(n, dtype=T.vec3, device="cpu"),
                      wp.array(d, dtype=T.vec3, device="cpu"), T.real(s.ray_epsilon), out], device="cpu")
    wp.synchronize_device("cpu")
    return out.numpy().astype(np.float64)
