"""Our own BVH (for Moller-Trumbore and float64, where wp.Mesh does not apply) and brute force.

Build: on the host in numpy, level by level (no per-triangle Python loop): every node of a level
sorts its triangles by centroid along its longest centroid axis (one ``argsort`` for the whole
level, keyed by node + normalised coordinate) and splits where a 16-bin surface area heuristic
is lowest (object median where SAH cannot split, and below depth 40, so the depth stays under
the 64-entry traversal stack); boxes are then reduced bottom-up.

Flattened nodes: ``lo``/``hi`` boxes (in the kernel's precision, computed from the vertices as
the kernel sees them, so boxes contain their triangles exactly), ``a`` = left child or first leaf
slot, ``b`` = right child, ``n`` = number of triangles (0 for an inner node), ``order`` = leaf
slots -> triangle index.

Traversal: nearer child first, the farther one on the stack; the slab test widens tmax by
1 + 2 gamma(3) (Ize 2013) so rounding never culls a box the ray really enters.
"""
import functools
from dataclasses import dataclass

import numpy as np
import warp as wp

from ._types import Types, named
from .intersect import triangle_test

LEAF = 4
STACK = 64
SAH_BINS = 16
SAH_LEVELS = 40  # below this depth splits are object medians, so the depth stays < STACK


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


def _area(lo, hi):
    d = np.maximum(hi - lo, 0.0)
    return d[..., 0] * d[..., 1] + d[..., 1] * d[..., 2] + d[..., 2] * d[..., 0]


def build(positions: np.ndarray, triangles: np.ndarray, leaf_size: int = LEAF,
          method: str = "sah") -> HostBVH:
    """BVH over triangles ``triangles`` (T, 3) of ``positions`` (V, 3) (already in the kernel's
    dtype: the boxes are computed from exactly those values). ``method``: "sah" (binned surface
    area heuristic along the longest centroid axis, object median when it cannot split) or
    "median" (object median: balanced, depth ceil(log2(T / leaf)) + 1)."""
    if method not in ("sah", "median"):
        raise ValueError(f"method must be 'sah' or 'median', got {method!r}")
    p = np.asarray(positions)
    tri = np.asarray(triangles, dtype=np.int64)
    v0, v1, v2 = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    tlo = np.minimum(np.minimum(v0, v1), v2).astype(np.float64)
    thi = np.maximum(np.maximum(v0, v1), v2).astype(np.float64)
    cent = 0.5 * (tlo + thi)
    ntri = len(tri)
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
def safe_inverse(T: Types):
    real, vec3 = T.real, T.vec3
    tiny = 1e-20 if T.name == "float32" else 1e-200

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
    """bvh_traverse(pos, tri, lo, hi, a, b, n, order, o, d, tmin, tmax) -> (hit, t, tri, u, v).

    One traversal, two queries (``any_hit`` is static): closest hit (tmax shrinks to the best
    hit; nearer child first) or any hit (shadow rays: returns at the first triangle found in
    (tmin, tmax), left child first; t, tri, u, v are then that triangle's)."""
    real, vec3 = T.real, T.vec3
    tri_fn = triangle_test(T, intersector)
    box = box_test(T)
    sinv = safe_inverse(T)
    stack_t = wp.types.vector(length=STACK, dtype=wp.int32)
    ANY = any_hit

    def fn(pos: wp.array(dtype=vec3), tri: wp.array(dtype=wp.vec3i), lo: wp.array(dtype=vec3),
           hi: wp.array(dtype=vec3), na: wp.array(dtype=wp.int32), nb: wp.array(dtype=wp.int32),
           nn: wp.array(dtype=wp.int32), order: wp.array(dtype=wp.int32), o: vec3, d: vec3,
           tmin: real, tmax: real):
        inv = sinv(d)
        stack = stack_t()
        sp = int(0)
        node = int(0)
        best = tmax
        found = int(-1)
        bu = real(0.0)
        bv = real(0.0)
        hroot, troot = box(lo[0], hi[0], o, inv, tmin, best)
        if not hroot:
            return False, best, found, bu, bv
        while True:
            cnt = nn[node]
            if cnt > 0:
                first = na[node]
                for k in range(first, first + cnt):
                    ti = order[k]
                    f = tri[ti]
                    h, t, u, v = tri_fn(o, d, pos[f[0]], pos[f[1]], pos[f[2]], tmin, best)
                    if h:
                        if wp.static(ANY):
                            return True, t, ti, u, v
                        best = t
                        found = ti
                        bu = u
                        bv = v
                if sp == 0:
                    break
                sp -= 1
                node = stack[sp]
            else:
                left = na[node]
                right = nb[node]
                hl, tl = box(lo[left], hi[left], o, inv, tmin, best)
                hr, tr = box(lo[right], hi[right], o, inv, tmin, best)
                if hl and hr:
                    if wp.static(ANY):
                        stack[sp] = right
                        node = left
                    else:
                        if tl <= tr:
                            stack[sp] = right
                            node = left
                        else:
                            stack[sp] = left
                            node = right
                    sp += 1
                elif hl:
                    node = left
                elif hr:
                    node = right
                else:
                    if sp == 0:
                        break
                    sp -= 1
                    node = stack[sp]
        return found >= 0, best, found, bu, bv

    return wp.func(named(fn, f"rt_bvh_{'any' if any_hit else 'closest'}_{intersector}_{T.sfx}"))


@functools.lru_cache(maxsize=None)
def brute(T: Types, intersector: str, any_hit: bool):
    """brute(pos, tri, ntri, o, d, tmin, tmax) -> (hit, t, tri, u, v) over every triangle:
    closest hit, or (``any_hit``) the first triangle found."""
    real, vec3 = T.real, T.vec3
    tri_fn = triangle_test(T, intersector)
    ANY = any_hit

    def fn(pos: wp.array(dtype=vec3), tri: wp.array(dtype=wp.vec3i), ntri: int, o: vec3, d: vec3,
           tmin: real, tmax: real):
        best = tmax
        found = int(-1)
        bu = real(0.0)
        bv = real(0.0)
        for ti in range(ntri):
            f = tri[ti]
            h, t, u, v = tri_fn(o, d, pos[f[0]], pos[f[1]], pos[f[2]], tmin, best)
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
