"""Upload: a scene's shapes as flat device arrays (one ``Geom`` struct per precision), the
acceleration structure for the chosen knobs, and the scene-level ``closest`` / ``occluded``
queries (triangles through the chosen accel + intersector, spheres brute force: few of them).

Accel modes (``accel_mode``): "mesh" = wp.Mesh (its BVH and its Woop test, float32 watertight
only: settings accel="wp_mesh"), "bvh" = our binary BVH (bvh.py), "bvh8" = the wide BVH collapsed
from it (bvh_wide.py; a tree whose traversal could overflow its stack keeps "bvh"), "none" =
brute force.
"""
import functools
import time
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from . import bvh as bvh_mod
from . import bvh_build, bvh_wide
from ._types import NO_ADJOINT, Types, named
from .intersect import sphere_test


def accel_mode(T: Types, intersector: str, accel: str) -> str:
    if accel == "none":
        return "none"
    if accel == "wp_mesh" and intersector == "watertight" and T.name == "float32":
        return "mesh"
    if accel == "bvh8":
        return "bvh8"
    return "bvh"


@functools.lru_cache(maxsize=None)
def geom_struct(T: Types):
    vec3, real = T.vec3, T.real
    Node = bvh_mod.node_struct(T)
    WNode = bvh_wide.node_struct(T)

    class Geom:
        pos: wp.array(dtype=vec3)
        tri: wp.array(dtype=wp.vec3i)
        tri_prim: wp.array(dtype=wp.int32)
        tri_ng: wp.array(dtype=vec3)         # per triangle: its unit geometric normal (tri_normals)
        ntri: int
        mesh: wp.uint64
        root_lo: vec3                        # the BVH's root box
        root_hi: vec3
        root: int                            # its root reference (bvh.pack)
        nodes: wp.array(dtype=Node)          # packed inner nodes (bvh.pack)
        leaf_tri: wp.array(dtype=wp.int32)   # leaf slot -> triangle
        leaf_v0: wp.array(dtype=vec3)        # leaf slot -> the triangle's vertices (BVH only)
        leaf_v1: wp.array(dtype=vec3)
        leaf_v2: wp.array(dtype=vec3)
        wnodes: wp.array(dtype=WNode)        # the wide BVH's nodes (bvh_wide.pack)
        wroot: int                           # its root reference
        sphere_center: wp.array(dtype=vec3)
        sphere_radius: wp.array(dtype=real)
        sphere_prim: wp.array(dtype=wp.int32)
        nspheres: int

    named(Geom, f"RtGeom_{T.sfx}")
    return wp.struct(Geom)


@functools.lru_cache(maxsize=None)
def tri_normals_kernel(T: Types):
    """out[i] = the unit geometric normal of triangle i: the expression the hit shading used per
    pixel (``normalize(cross(b - a, c - a))``), once per triangle at upload. Warp's CPU kernels
    emit no FMA, so it is the same bits; per pixel it was a cross product, a square root and
    three divisions (``wp.normalize``) after the three vertex loads: 7-8 ns of the 30 ns of a
    box_room visibility pixel on one thread (lit 120.6 -> 108.3 ns)."""
    vec3 = T.vec3

    def k(pos: wp.array(dtype=vec3), tri: wp.array(dtype=wp.vec3i), out: wp.array(dtype=vec3)):
        i = wp.tid()
        f = tri[i]
        pa = pos[f[0]]
        pb = pos[f[1]]
        pc = pos[f[2]]
        out[i] = wp.normalize(wp.cross(pb - pa, pc - pa))

    named(k, f"rt_tri_normals_{T.sfx}")
    return wp.kernel(k, module="unique", module_options=NO_ADJOINT)


@dataclass
class GeomData:
    """Host side of an upload: the struct, the arrays it points to (kept alive) and timings."""
    T: Types
    mode: str
    struct: object
    keep: list = field(default_factory=list)
    build_s: float = 0.0
    compile_s: float = 0.0   # the BVH build kernel's compile/load (first upload of a process)
    ntri: int = 0
    nsph: int = 0
    bvh_depth: int = 0


def _arr(a, dtype, device="cpu"):
    return wp.array(a, dtype=dtype, device=device)


def upload(T: Types, intersector: str, accel: str, positions=None, triangles=None, tri_prim=None,
           centers=None, radii=None, sph_prim=None) -> GeomData:
    """Upload triangles (positions (V,3), triangles (T,3), global prim ids (T,)) and spheres
    (centers (S,3), radii (S,), prim ids (S,)); build the accel the knobs ask for."""
    mode = accel_mode(T, intersector, accel)
    G = geom_struct(T)()
    keep = []
    ntri = 0 if triangles is None else len(triangles)
    nsph = 0 if centers is None else len(centers)
    if ntri:
        pos = np.ascontiguousarray(positions, dtype=T.np)
        tri = np.ascontiguousarray(triangles, dtype=np.int32)
        prim = np.ascontiguousarray(tri_prim if tri_prim is not None else np.arange(ntri), dtype=np.int32)
    else:  # dummies: Warp structs want real arrays
        pos = np.zeros((3, 3), dtype=T.np)
        tri = np.array([[0, 1, 2]], dtype=np.int32)
        prim = np.zeros(1, dtype=np.int32)
    G.pos = _arr(pos, T.vec3)
    G.tri = _arr(tri, wp.vec3i)
    G.tri_prim = _arr(prim, wp.int32)
    G.tri_ng = wp.empty(len(tri), dtype=T.vec3, device="cpu")
    nk = tri_normals_kernel(T)
    t0 = time.perf_counter()
    wp.load_module(nk.module, device="cpu")
    normals_compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    wp.launch(nk, dim=len(tri), inputs=[G.pos, G.tri, G.tri_ng], device="cpu")
    normals_s = time.perf_counter() - t0
    G.ntri = ntri
    G.mesh = wp.uint64(0)
    t0 = time.perf_counter()
    if ntri and mode in ("bvh", "bvh8"):
        bvh_build.prepare()  # the build kernels' compile counts as compile_s, not build_s
    if ntri and mode == "bvh8":
        bvh_wide.prepare()
    compile_s = time.perf_counter() - t0 + normals_compile_s
    t0 = time.perf_counter()
    depth = 0
    host = None
    if ntri and mode == "mesh":
        m = wp.Mesh(points=G.pos, indices=_arr(tri.ravel(), wp.int32))
        keep.append(m)
        G.mesh = m.id
    elif ntri and mode in ("bvh", "bvh8"):
        host = bvh_mod.build(pos, tri, leaf_size=bvh_wide.leaf_size(ntri) if mode == "bvh8" else bvh_mod.LEAF)
        depth = host.depth
    wide = None
    if ntri and mode == "bvh8":
        wide = bvh_wide.pack(host, T, bvh_wide.leaf_size(ntri))
        if wide[2] + bvh_wide.WIDTH > bvh_wide.STACK:  # too deep for the wide traversal's stack
            mode, wide = "bvh", None
    build_s = time.perf_counter() - t0 + normals_s
    if host is None:
        host = bvh_mod.HostBVH(lo=np.zeros((1, 3)), hi=np.zeros((1, 3)), a=np.zeros(1, np.int32),
                               b=np.zeros(1, np.int32), n=np.ones(1, np.int32),
                               order=np.zeros(1, np.int32), depth=0)
    rec, root = bvh_mod.pack(host, T)
    G.nodes = wp.array(rec, dtype=bvh_mod.node_struct(T), device="cpu")
    G.root = root
    G.root_lo = T.vec3(*host.lo[0].astype(T.np))
    G.root_hi = T.vec3(*host.hi[0].astype(T.np))
    G.leaf_tri = _arr(host.order, wp.int32)
    if ntri and mode in ("bvh", "bvh8"):
        lv = pos[tri[host.order]]  # (T, 3, 3) in leaf-slot order, the kernel's dtype
    else:
        lv = np.zeros((1, 3, 3), dtype=T.np)
    G.leaf_v0, G.leaf_v1, G.leaf_v2 = (_arr(np.ascontiguousarray(lv[:, i]), T.vec3) for i in range(3))
    if wide is None:
        wide = bvh_wide.pack(host, T, bvh_wide.leaf_size(ntri))
    G.wnodes = wp.array(wide[0], dtype=bvh_wide.node_struct(T), device="cpu")
    G.wroot = wide[1]
    if nsph:
        c = np.ascontiguousarray(centers, dtype=T.np).reshape(-1, 3)
        r = np.ascontiguousarray(radii, dtype=T.np).ravel()
        sp = np.ascontiguousarray(sph_prim if sph_prim is not None else np.arange(nsph), dtype=np.int32)
    else:
        c, r, sp = np.zeros((1, 3), T.np), np.ones(1, T.np), np.zeros(1, np.int32)
    G.sphere_center = _arr(c, T.vec3)
    G.sphere_radius = _arr(r, T.real)
    G.sphere_prim = _arr(sp, wp.int32)
    G.nspheres = nsph
    keep.append(G.pos)
    return GeomData(T=T, mode=mode, struct=G, keep=keep, build_s=build_s, compile_s=compile_s,
                    ntri=ntri, nsph=nsph, bvh_depth=depth)


def scene_arrays(scene):
    """Merged host arrays of a scene: triangles with global prim ids, spheres with theirs."""
    from rastray.scenes import Mesh, Sphere

    offs = scene.prim_offsets
    pos, tri, tprim, tshape = [], [], [], []
    cen, rad, sprim, sshape = [], [], [], []
    vbase = 0
    for k, s in enumerate(scene.shapes):
        if isinstance(s, Mesh):
            pos.append(s.positions)
            tri.append(s.indices + vbase)
            tprim.append(offs[k] + np.arange(s.num_triangles))
            tshape.append(np.full(s.num_triangles, k))
            vbase += len(s.positions)
        elif isinstance(s, Sphere):
            cen.append(s.center)
            rad.append(s.radius)
            sprim.append(offs[k])
            sshape.append(k)
    out = {}
    if tri:
        out.update(positions=np.concatenate(pos), triangles=np.concatenate(tri),
                   tri_prim=np.concatenate(tprim), tri_shape=np.concatenate(tshape))
    if cen:
        out.update(centers=np.array(cen, dtype=np.float64), radii=np.array(rad, dtype=np.float64),
                   sph_prim=np.array(sprim), sph_shape=np.array(sshape))
    return out


def upload_scene(scene, T: Types, intersector: str, accel: str) -> tuple[GeomData, dict]:
    arrs = scene_arrays(scene)
    g = upload(T, intersector, accel, positions=arrs.get("positions"), triangles=arrs.get("triangles"),
               tri_prim=arrs.get("tri_prim"), centers=arrs.get("centers"), radii=arrs.get("radii"),
               sph_prim=arrs.get("sph_prim"))
    return g, arrs


@functools.lru_cache(maxsize=None)
def queries(T: Types, intersector: str, mode: str, tris: bool, spheres: bool):
    """(closest, occluded) wp.funcs for one specialisation.

    closest(g, o, d, tmin, tmax) -> (t, kind, idx, u, v): kind 0 triangle (idx = merged
    triangle), 1 sphere (idx = sphere slot), -1 miss. occluded(g, o, d, tmin, tmax) -> bool.
    """
    real, vec3 = T.real, T.vec3
    G = geom_struct(T)
    sph = sphere_test(T)
    walk = {"bvh": bvh_mod.traverse, "bvh8": bvh_wide.traverse}.get(mode, bvh_mod.brute)
    tri_closest, tri_any = walk(T, intersector, False), walk(T, intersector, True)
    MESH = mode == "mesh"
    BVH = mode == "bvh"
    WIDE = mode == "bvh8"
    TRIS = tris
    SPH = spheres
    tag = f"{intersector}_{mode}_{int(tris)}{int(spheres)}_{T.sfx}"

    def closest(g: G, o: vec3, d: vec3, tmin: real, tmax: real):
        best = tmax
        kind = int(-1)
        idx = int(-1)
        bu = real(0.0)
        bv = real(0.0)
        if wp.static(TRIS):
            if wp.static(MESH):
                # wp.Mesh has no tmin: start the query at o + tmin d. Its (u, v) weight A and B.
                q = wp.mesh_query_ray(g.mesh, o + tmin * d, d, best - tmin)
                if q.result:
                    best = q.t + tmin
                    kind = 0
                    idx = q.face
                    bu = q.v
                    bv = real(1.0) - q.u - q.v
            elif wp.static(BVH):
                h, t, f, u, v = tri_closest(g.leaf_v0, g.leaf_v1, g.leaf_v2, g.nodes, g.root_lo, g.root_hi, g.root, g.leaf_tri,
                                            o, d, tmin, best)
                if h:
                    best = t
                    kind = 0
                    idx = f
                    bu = u
                    bv = v
            elif wp.static(WIDE):
                h, t, f, u, v = tri_closest(g.leaf_v0, g.leaf_v1, g.leaf_v2, g.wnodes, g.root_lo, g.root_hi, g.wroot, g.leaf_tri,
                                            o, d, tmin, best)
                if h:
                    best = t
                    kind = 0
                    idx = f
                    bu = u
                    bv = v
            else:
                h, t, f, u, v = tri_closest(g.pos, g.tri, g.ntri, o, d, tmin, best)
                if h:
                    best = t
                    kind = 0
                    idx = f
                    bu = u
                    bv = v
        if wp.static(SPH):
            for s in range(g.nspheres):
                h, t = sph(g.sphere_center[s], g.sphere_radius[s], o, d, tmin, best)
                if h:
                    best = t
                    kind = 1
                    idx = s
        return best, kind, idx, bu, bv

    def occluded(g: G, o: vec3, d: vec3, tmin: real, tmax: real):
        if wp.static(SPH):
            for s in range(g.nspheres):
                h, t = sph(g.sphere_center[s], g.sphere_radius[s], o, d, tmin, tmax)
                if h:
                    return True
        if wp.static(TRIS):
            if wp.static(MESH):
                return wp.mesh_query_ray_anyhit(g.mesh, o + tmin * d, d, tmax - tmin)
            elif wp.static(BVH):
                h, t, f, u, v = tri_any(g.leaf_v0, g.leaf_v1, g.leaf_v2, g.nodes, g.root_lo, g.root_hi, g.root, g.leaf_tri, o, d, tmin, tmax)
                return h
            elif wp.static(WIDE):
                h, t, f, u, v = tri_any(g.leaf_v0, g.leaf_v1, g.leaf_v2, g.wnodes, g.root_lo, g.root_hi, g.wroot, g.leaf_tri,
                            o, d, tmin, tmax)
                return h
            else:
                h, t, f, u, v = tri_any(g.pos, g.tri, g.ntri, o, d, tmin, tmax)
                return h
        return False

    return (wp.func(named(closest, f"rt_closest_{tag}")),
            wp.func(named(occluded, f"rt_occluded_{tag}")))


@functools.lru_cache(maxsize=None)
def counter(T: Types, intersector: str, tris: bool, spheres: bool):
    """count(g, o, d, tmin) -> int: every crossing with t > tmin (brute force)."""
    real, vec3 = T.real, T.vec3
    G = geom_struct(T)
    cnt = bvh_mod.brute_count(T, intersector)
    from .intersect import sphere_crossings
    scnt = sphere_crossings(T)
    TRIS, SPH = tris, spheres

    def count(g: G, o: vec3, d: vec3, tmin: real):
        n = int(0)
        if wp.static(TRIS):
            n += cnt(g.pos, g.tri, g.ntri, o, d, tmin)
        if wp.static(SPH):
            for s in range(g.nspheres):
                n += scnt(g.sphere_center[s], g.sphere_radius[s], o, d, tmin)
        return n

    return wp.func(named(count, f"rt_count_{intersector}_{int(tris)}{int(spheres)}_{T.sfx}"))
