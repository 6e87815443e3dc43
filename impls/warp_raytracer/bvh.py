"""Our own BVH (for Moller-Trumbore and float64, where wp.Mesh does not apply) and brute force.

Build (``method="sah"``, the default): a binned surface area heuristic over all three axes, top
down in one compiled Warp kernel (``bvh_build.py``: 1e6 triangles in about 1.1 s, as fast as
Mitsuba's scene build in the same process; the numpy level-by-level build it replaced took
7-15 s). Leaves hold at most ``LEAF`` triangles; below depth ``SAH_LEVELS`` (or where every
centroid is one point) a node's triangles are halved by index, so the depth stays under the
64-entry traversal stack. ``method="median"`` keeps the numpy build: every node of a level sorts
its triangles by centroid along its longest centroid axis (one ``argsort`` for the whole level)
and splits at the object median (balanced, depth ceil(log2(T / leaf)) + 1).

Flattened nodes (HostBVH): ``lo``/``hi`` boxes (computed from the vertices as the kernel sees
them, so boxes contain their triangles exactly), ``a`` = left child or first leaf slot, ``b`` =
right child, ``n`` = number of triangles (0 for an inner node), ``order`` = leaf slots ->
triangle index. For the kernel they are packed (:func:`pack`): one record per inner node with
both children's boxes and references (a leaf child's slots and count inside the reference), so
a visited node is one read.

Traversal: nearer child first, the farther one on the stack; the slab test widens tmax by
1 + 2 gamma(3) (Ize 2013) so rounding never culls a box the ray really enters.
"""
import functools
from dataclasses import dataclass

import numpy as np
import warp as wp

from ._types import Types, named
from .bvh_build import build_sah
from .intersect import triangle_test, triangle_test_split

LEAF = 4
STACK = 64
SAH_BINS = 16
SAH_LEVELS = 40  # below this depth nodes are halved by index, so the depth stays < STACK


@dataclass
class HostBVH:
    lo: np.ndarray      # (N, 3)
    hi: np.ndarray      # (N, 3)
    a: np.ndarray       # (N,) int32
    b: np.ndarray       # (N,) int32
    n: np.ndarray       # (N,) int32
    order: np.ndarray   # (T,) int32
    depth: int

    @property
    def num_nodes(self) -> int:
        return len(self.n)


def sah_cost(h: HostBVH, c_node: float = 1.0, c_tri: float = 1.0) -> float:
    """The tree's SAH cost relative to its root box: sum over inner nodes of
    area/area(root) * c_node + over leaves area/area(root) * n * c_tri (lower is better; the
    expected work of a ray that crosses the root box, MacDonald & Booth 1990)."""
    area = _area(h.lo, h.hi) / max(float(_area(h.lo[0], h.hi[0])), 1e-300)
    leaf = h.n > 0
    return float(c_node * area[~leaf].sum() + c_tri * (area[leaf] * h.n[leaf]).sum())


def _area(lo, hi):
    d = np.maximum(hi - lo, 0.0)
    return d[..., 0] * d[..., 1] + d[..., 1] * d[..., 2] + d[..., 2] * d[..., 0]


def build(positions: np.ndarray, triangles: np.ndarray, leaf_size: int = LEAF,
          method: str = "sah") -> HostBVH:
    """BVH over triangles ``triangles`` (T, 3) of ``positions`` (V, 3) (already in the kernel's
    dtype: the boxes are computed from exactly those values). ``method``: "sah" (binned surface
    area heuristic on three axes, the Warp kernel of bvh_build.py) or "median" (object median
    in numpy: balanced, depth ceil(log2(T / leaf)) + 1)."""
    if method not in ("sah", "median"):
        raise ValueError(f"method must be 'sah' or 'median', got {method!r}")
    p = np.asarray(positions)
    tri = np.asarray(triangles, dtype=np.int64)
    v0, v1, v2 = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    tlo = np.minimum(np.minimum(v0, v1), v2).astype(np.float64)
    thi = np.maximum(np.maximum(v0, v1), v2).astype(np.float64)
    if method == "sah":
        lo, hi, a, b, n, order, depth = build_sah(tlo, thi, leaf_size, SAH_LEVELS)
        return HostBVH(lo=lo, hi=hi, a=a, b=b, n=n, order=order, depth=depth)
    return _build_levels(tlo, thi, leaf_size, method)


def _build_levels(tlo, thi, leaf_size, method):
    """The level-by-level numpy build: the median build (and, with method="sah", the 16-bin
    SAH along the longest centroid axis that bvh_build replaced, kept to compare trees)."""
    cent = 0.5 * (tlo + thi)
    ntri = len(tlo)
    perm = np.arange(ntri, dtype=np.int64)
    pc = cent.astype(np.float32)  # cent[perm]; float32 is plenty to order centroids
    sah = method == "sah"
    if sah:  # triangle boxes in the current order, for the SAH cost only
        plo, phi = tlo.astype(np.float32), thi.astype(np.float32)

    a_l, b_l, n_l, levels = [], [], [], []
    s = np.array([0], dtype=np.int64)
    e = np.array([ntri], dtype=np.int64)
    base = 0
    while len(s):
        cnt = e - s
        split = cnt > leaf_size
        k = int(split.sum())
        nxt = base + len(s)
        a = np.where(split, 0, s).astype(np.int64)
        b = np.zeros(len(s), dtype=np.int64)
        rank = np.cumsum(split) - 1
        a[split] = nxt + 2 * rank[split]
        b[split] = nxt + 2 * rank[split] + 1
        a_l.append(a)
        b_l.append(b)
        n_l.append(np.where(split, 0, cnt))
        levels.append((base, split))
        if k == 0:
            break
        # sort each splitting node's triangles along its longest centroid axis: one argsort for
        # the whole level on the key "segment + normalised coordinate"
        ss, ee = s[split], e[split]
        sc = ee - ss
        seg = np.repeat(np.arange(k), sc)
        if int(sc.sum()) == ntri:  # no leaf yet: the splitting segments tile the whole array
            slot = slice(None)
        else:
            first = np.repeat(np.cumsum(sc) - sc, sc)
            slot = np.repeat(ss, sc) + (np.arange(len(seg)) - first)
        members = perm[slot]
        c = pc[slot]  # centroids kept in the current order: sequential reads, not random ones
        starts = np.cumsum(sc) - sc
        clo = np.minimum.reduceat(c, starts, axis=0)
        chi = np.maximum.reduceat(c, starts, axis=0)
        axis = np.argmax(chi - clo, axis=1)
        lo_ax = clo[np.arange(k), axis]
        ext = chi[np.arange(k), axis] - lo_ax
        key = (np.take_along_axis(c, axis[seg][:, None], axis=1)[:, 0] - lo_ax[seg]) \
            / np.where(ext > 0, ext, 1.0)[seg]
        key = np.clip(key, 0.0, 1.0)
        order = np.argsort(seg + 0.5 * key)
        perm[slot] = members[order]
        pc[slot] = c[order]
        mid = ss + sc // 2
        if sah and len(levels) <= SAH_LEVELS:
            # binned SAH: elements are sorted by key, so bins are contiguous runs per segment
            bl = plo[slot][order]
            bh = phi[slot][order]
            plo[slot] = bl
            phi[slot] = bh
            kb = key[order]
            sg = seg  # seg is non-decreasing and unchanged by the within-segment sort
            ids = sg * SAH_BINS + np.minimum((kb * SAH_BINS).astype(np.int64), SAH_BINS - 1)
            starts_g = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])
            gid = ids[starts_g]
            glo = np.full((k * SAH_BINS, 3), np.inf, np.float32)
            ghi = np.full((k * SAH_BINS, 3), -np.inf, np.float32)
            gcnt = np.zeros(k * SAH_BINS, np.int64)
            glo[gid] = np.minimum.reduceat(bl, starts_g, axis=0)
            ghi[gid] = np.maximum.reduceat(bh, starts_g, axis=0)
            gcnt[gid] = np.diff(np.r_[starts_g, len(ids)])
            glo = glo.reshape(k, SAH_BINS, 3)
            ghi = ghi.reshape(k, SAH_BINS, 3)
            gcnt = gcnt.reshape(k, SAH_BINS)
            llo = np.minimum.accumulate(glo, axis=1)
            lhi = np.maximum.accumulate(ghi, axis=1)
            lcnt = np.cumsum(gcnt, axis=1)
            rlo = np.minimum.accumulate(glo[:, ::-1], axis=1)[:, ::-1]
            rhi = np.maximum.accumulate(ghi[:, ::-1], axis=1)[:, ::-1]
            rcnt = np.cumsum(gcnt[:, ::-1], axis=1)[:, ::-1]
            nl, nr = lcnt[:, :-1], rcnt[:, 1:]
            cost = np.where((nl > 0) & (nr > 0),
                            _area(llo[:, :-1], lhi[:, :-1]) * nl + _area(rlo[:, 1:], rhi[:, 1:]) * nr,
                            np.inf)
            best = np.argmin(cost, axis=1)
            ok = np.isfinite(cost[np.arange(k), best])
            mid = np.where(ok, ss + nl[np.arange(k), best], mid)
        s = np.stack([ss, mid], axis=1).ravel()
        e = np.stack([mid, ee], axis=1).ravel()
        base = nxt
    a = np.concatenate(a_l)
    b = np.concatenate(b_l)
    n = np.concatenate(n_l)
    # boxes bottom-up: the leaves tile [0, ntri) of the final order (one reduceat), then each
    # level's inner nodes are the union of their children
    lo = np.empty((len(n), 3))
    hi = np.empty((len(n), 3))
    leaves = np.flatnonzero(n > 0)
    leaves = leaves[np.argsort(a[leaves])]
    lo[leaves] = np.minimum.reduceat(tlo[perm], a[leaves], axis=0)
    hi[leaves] = np.maximum.reduceat(thi[perm], a[leaves], axis=0)
    for base, split in reversed(levels):
        inner = base + np.flatnonzero(split)
        if len(inner):
            lo[inner] = np.minimum(lo[a[inner]], lo[b[inner]])
            hi[inner] = np.maximum(hi[a[inner]], hi[b[inner]])
    return HostBVH(lo=lo, hi=hi, a=a.astype(np.int32), b=b.astype(np.int32), n=n.astype(np.int32),
                   order=perm.astype(np.int32), depth=len(levels))


LEAF_BITS = 4  # a leaf child reference packs its triangle count in the low bits


@functools.lru_cache(maxsize=None)
def node_struct(T: Types):
    """A packed inner node: both children's boxes in one record (one read per visited node)
    and their references: an inner child's index (>= 0) or a leaf as
    ``-(1 + (first_slot << LEAF_BITS | count))``."""
    vec3 = T.vec3

    class Node:
        lo_l: vec3
        hi_l: vec3
        lo_r: vec3
        hi_r: vec3
        left: wp.int32
        right: wp.int32

    named(Node, f"RtNode_{T.sfx}")
    return wp.struct(Node)


def pack(h: HostBVH, T: Types):
    """(numpy record array of node_struct(T), root reference) of ``h``: inner nodes only,
    renumbered in their order (the root is 0); children's boxes in the kernel's dtype."""
    if int(h.n.max(initial=0)) >= 1 << LEAF_BITS:
        raise ValueError(f"leaves of up to {(1 << LEAF_BITS) - 1} triangles, got {int(h.n.max())}")
    if len(h.order) >= 1 << (31 - LEAF_BITS):
        raise ValueError(f"at most {1 << (31 - LEAF_BITS)} triangles, got {len(h.order)}")
    inner = np.flatnonzero(h.n == 0)
    idx = np.full(len(h.n), -1, dtype=np.int64)
    idx[inner] = np.arange(len(inner))

    def ref(c):
        return np.where(h.n[c] > 0, -(1 + ((h.a[c].astype(np.int64) << LEAF_BITS) | h.n[c])), idx[c])

    rec = np.zeros(max(len(inner), 1), dtype=node_struct(T).numpy_dtype())
    left, right = h.a[inner], h.b[inner]
    for f, c, arr in (("lo_l", left, h.lo), ("hi_l", left, h.hi), ("lo_r", right, h.lo), ("hi_r", right, h.hi)):
        rec[f][:len(inner)] = arr[c].astype(T.np)
    rec["left"][:len(inner)] = ref(left)
    rec["right"][:len(inner)] = ref(right)
    return rec, int(ref(np.array([0]))[0])


@functools.lru_cache(maxsize=None)
def box_test(T: Types):
    real, vec3 = T.real, T.vec3
    widen = 1.0 + 2.0 * (3.0 * T.eps / 2.0) / (1.0 - 3.0 * T.eps / 2.0)  # 1 + 2 gamma(3)

    def fn(lo: vec3, hi: vec3, o: vec3, inv: vec3, tmin: real, tmax: real):
        t0 = wp.cw_mul(lo - o, inv)
        t1 = wp.cw_mul(hi - o, inv)
        tn = wp.max(wp.max(wp.min(t0[0], t1[0]), wp.min(t0[1], t1[1])), wp.min(t0[2], t1[2]))
        tf = wp.min(wp.min(wp.max(t0[0], t1[0]), wp.max(t0[1], t1[1])), wp.max(t0[2], t1[2]))
        tf = tf * real(widen)
        return tn <= tf and tf >= tmin and tn <= tmax, tn

    return wp.func(named(fn, f"rt_box_{T.sfx}"))


@functools.lru_cache(maxsize=None)
def safe_tiny(T: Types) -> float:
    """The magnitude :func:`safe_inverse` gives a zero (or smaller) direction component."""
    return 1e-20 if T.name == "float32" else 1e-200


def safe_inverse(T: Types):
    real, vec3 = T.real, T.vec3
    tiny = safe_tiny(T)

    def fn(d: vec3):
        # a zero component would give 0 * inf = NaN in the slab test: use a tiny one instead
        x = d[0]
        y = d[1]
        z = d[2]
        if wp.abs(x) < real(tiny):
            x = wp.where(x < real(0.0), real(-tiny), real(tiny))
        if wp.abs(y) < real(tiny):
            y = wp.where(y < real(0.0), real(-tiny), real(tiny))
        if wp.abs(z) < real(tiny):
            z = wp.where(z < real(0.0), real(-tiny), real(tiny))
        return vec3(real(1.0) / x, real(1.0) / y, real(1.0) / z)

    return wp.func(named(fn, f"rt_safe_inv_{T.sfx}"))


@functools.lru_cache(maxsize=None)
def traverse(T: Types, intersector: str, any_hit: bool):
    """bvh_traverse(v0, v1, v2, nodes, root_lo, root_hi, root, order, o, d, tmin, tmax)
    -> (hit, t, tri, u, v).

    ``nodes`` are :func:`pack`'s records, ``root`` its root reference, ``root_lo/hi`` the root
    box; ``v0/v1/v2`` the triangles' vertices in leaf-slot order (the same values as
    ``pos[tri[order[k]]]``, without the two dependent loads). One traversal, two queries
    (``any_hit`` is static): closest hit (tmax shrinks to the best hit; nearer child first) or
    any hit (shadow rays: returns at the first triangle found in (tmin, tmax), left child first;
    t, tri, u, v are then that triangle's). The triangle test's per-ray half runs once. Equal t
    on two triangles: the lower triangle index wins (as in brute force and bvh8)."""
    real, vec3 = T.real, T.vec3
    setup, tri_fn = triangle_test_split(T, intersector)
    box = box_test(T)
    sinv = safe_inverse(T)
    Node = node_struct(T)
    stack_t = wp.types.vector(length=STACK, dtype=wp.int32)
    ANY = any_hit
    BITS = LEAF_BITS
    MASK = (1 << LEAF_BITS) - 1

    def fn(v0: wp.array(dtype=vec3), v1: wp.array(dtype=vec3), v2: wp.array(dtype=vec3),
           nodes: wp.array(dtype=Node), root_lo: vec3, root_hi: vec3, root: int,
           order: wp.array(dtype=wp.int32), o: vec3, d: vec3, tmin: real, tmax: real):
        inv = sinv(d)
        kx, ky, kz, sx, sy, sz = setup(d)
        stack = stack_t()
        sp = int(0)
        ref = root
        best = tmax
        found = int(-1)
        bu = real(0.0)
        bv = real(0.0)
        hroot, troot = box(root_lo, root_hi, o, inv, tmin, best)
        if not hroot:
            return False, best, found, bu, bv
        while True:
            if ref < 0:
                code = -ref - 1
                first = code >> wp.static(BITS)
                for k in range(first, first + (code & wp.static(MASK))):
                    # tmax, not best: a tie in t goes to the lower triangle index (as in bvh8
                    # and brute force), whatever the traversal order
                    h, t, u, v = tri_fn(o, d, kx, ky, kz, sx, sy, sz, v0[k], v1[k], v2[k], tmin, tmax)
                    if h:
                        if wp.static(ANY):
                            return True, t, order[k], u, v
                        if t <= best:
                            tri = order[k]
                            if t < best or (found >= 0 and tri < found):
                                best = t
                                found = tri
                                bu = u
                                bv = v
                if sp == 0:
                    break
                sp -= 1
                ref = stack[sp]
            else:
                nd = nodes[ref]
                hl, tl = box(nd.lo_l, nd.hi_l, o, inv, tmin, best)
                hr, tr = box(nd.lo_r, nd.hi_r, o, inv, tmin, best)
                if hl and hr:
                    if wp.static(ANY):
                        stack[sp] = nd.right
                        ref = nd.left
                    else:
                        if tl <= tr:
                            stack[sp] = nd.right
                            ref = nd.left
                        else:
                            stack[sp] = nd.left
                            ref = nd.right
                    sp += 1
                elif hl:
                    ref = nd.left
                elif hr:
                    ref = nd.right
                else:
                    if sp == 0:
                        break
                    sp -= 1
                    ref = stack[sp]
        return found >= 0, best, found, bu, bv

    return wp.func(named(fn, f"rt_bvh_{'any' if any_hit else 'closest'}_{intersector}_{T.sfx}"))


@functools.lru_cache(maxsize=None)
def brute(T: Types, intersector: str, any_hit: bool):
    """brute(pos, tri, ntri, o, d, tmin, tmax) -> (hit, t, tri, u, v) over every triangle:
    closest hit, or (``any_hit``) the first triangle found."""
    real, vec3 = T.real, T.vec3
    setup, tri_fn = triangle_test_split(T, intersector)
    ANY = any_hit

    def fn(pos: wp.array(dtype=vec3), tri: wp.array(dtype=wp.vec3i), ntri: int, o: vec3, d: vec3,
           tmin: real, tmax: real):
        best = tmax
        found = int(-1)
        bu = real(0.0)
        bv = real(0.0)
        kx, ky, kz, sx, sy, sz = setup(d)
        for ti in range(ntri):
            f = tri[ti]
            h, t, u, v = tri_fn(o, d, kx, ky, kz, sx, sy, sz, pos[f[0]], pos[f[1]], pos[f[2]], tmin, best)
            if h:
                if wp.static(ANY):
                    return True, t, ti, u, v
                best = t
                found = ti
                bu = u
                bv = v
        return found >= 0, best, found, bu, bv

    return wp.func(named(fn, f"rt_brute_{'any' if any_hit else 'closest'}_{intersector}_{T.sfx}"))


@functools.lru_cache(maxsize=None)
def brute_count(T: Types, intersector: str):
    """Number of triangles the ray crosses with t > tmin (double hits on shared edges count twice)."""
    real, vec3 = T.real, T.vec3
    tri_fn = triangle_test(T, intersector)

    def fn(pos: wp.array(dtype=vec3), tri: wp.array(dtype=wp.vec3i), ntri: int, o: vec3, d: vec3,
           tmin: real):
        n = int(0)
        for ti in range(ntri):
            f = tri[ti]
            h, t, u, v = tri_fn(o, d, pos[f[0]], pos[f[1]], pos[f[2]], tmin, real(1.0e30))
            if h:
                n += 1
        return n

    return wp.func(named(fn, f"rt_brute_count_{intersector}_{T.sfx}"))
