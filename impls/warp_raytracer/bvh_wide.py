"""The wide BVH (``accel="bvh8"``): 8-wide nodes with SoA child boxes, 4-wide triangle packets.

Embree's layout (Wald et al. 2014, "Embree: a kernel framework for efficient CPU ray tracing";
BVH8 nodes over Triangle4 leaves), written in Warp: Warp's CPU backend compiles fixed-length
vector types (``wp.types.vector(length=8, dtype=float32)``) to SIMD (clang vectorises their
component loops: ``vmulps``/``vminps`` on ymm registers), so one ray tests a node's eight
child boxes in a handful of instructions, and a leaf's four triangles in one pass of the
watertight test (``tests/bench/raytracer_simd_micro.py`` measures both against the scalar code).

Build: the binary SAH tree of ``bvh.build`` (leaves of up to ``PACKET`` = ``bvh.LEAF``
triangles), collapsed top down in one compiled Warp kernel (``_collapse``): a wide node takes its
binary node's two children and repeatedly replaces the inner child of largest surface area by
its two children, up to ``WIDTH`` (the standard collapse, Wald et al. 2008, "Getting rid of
packets"). Boxes are the binary nodes' exact boxes (they contain their triangles exactly, as in
the binary tree); every binary leaf becomes one triangle packet: the vertices of its triangles
as nine SoA vectors (padded with its last triangle) and their triangle indices.

References: an inner child is its wide node's index (>= 0); a leaf is
``-(1 + (packet << LEAF_BITS | count))``; an unused child slot has the box (+inf, +inf) (no ray
enters it: see ``_pad``) and the reference -1 (an empty leaf).

Traversal: a stack of (reference, entry distance). Closest hit: the hit children go on the stack
sorted by entry distance, nearest on top (insertion into the node's run of the stack), and a
popped entry farther than the best hit so far is skipped. Any hit (shadow rays): children in
slot order, the first triangle in (tmin, tmax) ends it. Each lane of the packet test does the
scalar watertight test's arithmetic in the same order (``warp_common.triangle``), including the
float64 recomputation of an edge function that is exactly 0, so hits, t, u, v are the same bits
as the scalar test's; ties in t between triangles go to the lower triangle index in every accel
(``bvh``, ``bvh8``, ``none``), so the three give identical hits.
"""
import functools

import numpy as np
import warp as wp

from ._types import NO_ADJOINT, Types, init, named
from .bvh import LEAF, LEAF_BITS, HostBVH, box_test, safe_inverse
from .intersect import moller_trumbore

WIDTH = 8          # children per node
PACKET = LEAF      # triangles per leaf packet (the binary tree's leaf size)
STACK = 64         # traversal stack entries; a tree that could need more uses the binary BVH


@functools.lru_cache(maxsize=None)
def vec_types(T: Types):
    """(vecW of real, vecW of int32, vecP of real, vecP of int32)."""
    return (wp.types.vector(length=WIDTH, dtype=T.real), wp.types.vector(length=WIDTH, dtype=wp.int32),
            wp.types.vector(length=PACKET, dtype=T.real), wp.types.vector(length=PACKET, dtype=wp.int32))


@functools.lru_cache(maxsize=None)
def node_struct(T: Types):
    """A wide node: its children's boxes as six SoA vectors and their references."""
    vw, vwi, _, _ = vec_types(T)

    class WideNode:
        lo_x: vw
        lo_y: vw
        lo_z: vw
        hi_x: vw
        hi_y: vw
        hi_z: vw
        child: vwi

    named(WideNode, f"RtWideNode{WIDTH}_{T.sfx}")
    return wp.struct(WideNode)


@functools.lru_cache(maxsize=None)
def packet_struct(T: Types):
    """A leaf: up to PACKET triangles' vertices a, b, c as nine SoA vectors, and their indices."""
    _, _, vp, vpi = vec_types(T)

    class TriPacket:
        ax: vp
        ay: vp
        az: vp
        bx: vp
        by: vp
        bz: vp
        cx: vp
        cy: vp
        cz: vp
        tri: vpi

    named(TriPacket, f"RtTriPacket{PACKET}_{T.sfx}")
    return wp.struct(TriPacket)


@functools.lru_cache(maxsize=None)
def _collapse():
    W = WIDTH
    vwi = wp.types.vector(length=WIDTH, dtype=wp.int32)

    def collapse(a: wp.array(dtype=wp.int32), b: wp.array(dtype=wp.int32), n: wp.array(dtype=wp.int32),
                 area: wp.array(dtype=wp.float64), child: wp.array2d(dtype=wp.int32),
                 count: wp.array(dtype=wp.int32), wide_of: wp.array(dtype=wp.int32),
                 src: wp.array(dtype=wp.int32), need: wp.array(dtype=wp.int32), info: wp.array(dtype=wp.int32)):
        # wide nodes in breadth-first order: a node's inner children get consecutive indices
        nw = int(1)
        src[0] = 0
        wide_of[0] = 0
        need[0] = 0
        most = int(0)
        w = int(0)
        while w < nw:
            node = src[w]
            ch = vwi()
            ch[0] = a[node]
            ch[1] = b[node]
            cnt = int(2)
            while cnt < W:
                best = int(-1)
                barea = wp.float64(-1.0)
                for k in range(cnt):
                    c = ch[k]
                    if n[c] == 0 and area[c] > barea:
                        best = k
                        barea = area[c]
                if best < 0:
                    break
                c = ch[best]
                ch[best] = a[c]
                ch[cnt] = b[c]
                cnt += 1
            # the traversal keeps at most cnt - 1 entries per level (the one it enters next is
            # popped) and writes up to W slots beyond them (the branch-free push)
            depth_need = need[w] + cnt - 1
            most = wp.max(most, depth_need)
            for k in range(cnt):
                c = ch[k]
                child[w, k] = c
                if n[c] == 0:
                    wide_of[c] = nw
                    src[nw] = c
                    need[nw] = depth_need
                    nw += 1
            for k in range(cnt, W):
                child[w, k] = -1
            count[w] = cnt
            w += 1
        info[0] = nw
        info[1] = most

    named(collapse, f"rt_bvh_collapse_{W}")
    return wp.kernel(collapse, module="unique", module_options=NO_ADJOINT)


def prepare() -> None:
    """Compile (or load) the collapse kernel, so a timed build does not include it."""
    global _PREPARED
    if not _PREPARED:
        z = np.zeros((3, 3))
        collapse(HostBVH(lo=z, hi=z + 1, a=np.array([1, 0, 1], np.int32), b=np.array([2, 0, 0], np.int32),
                         n=np.array([0, 1, 1], np.int32), order=np.arange(2, dtype=np.int32), depth=2))
        _PREPARED = True


_PREPARED = False


def collapse(h: HostBVH):
    """(child (NW, WIDTH) binary node ids or -1, count (NW,), wide_of (N,) wide index of each
    inner binary node, stack need) of the wide tree collapsed from ``h``. NW = 0 where the root
    is a leaf."""
    init()
    nb = h.num_nodes
    if h.n[0] > 0:
        return np.zeros((0, WIDTH), np.int32), np.zeros(0, np.int32), np.full(nb, -1, np.int32), 0
    d = np.maximum(h.hi - h.lo, 0.0)
    area = d[:, 0] * d[:, 1] + d[:, 1] * d[:, 2] + d[:, 2] * d[:, 0]
    ninner = int(np.count_nonzero(h.n == 0))
    dev = "cpu"
    child = wp.empty((ninner, WIDTH), dtype=wp.int32, device=dev)
    count = wp.empty(ninner, dtype=wp.int32, device=dev)
    wide_of = wp.full(nb, -1, dtype=wp.int32, device=dev)
    src = wp.empty(ninner, dtype=wp.int32, device=dev)
    need = wp.empty(ninner, dtype=wp.int32, device=dev)
    info = wp.zeros(2, dtype=wp.int32, device=dev)
    arr = functools.partial(wp.array, device=dev)
    wp.launch(_collapse(), dim=1, device=dev,
              inputs=[arr(h.a, dtype=wp.int32), arr(h.b, dtype=wp.int32), arr(h.n, dtype=wp.int32),
                      arr(area, dtype=wp.float64), child, count, wide_of, src, need, info])
    wp.synchronize_device(dev)
    nw, most = (int(x) for x in info.numpy())
    return child.numpy()[:nw], count.numpy()[:nw], wide_of.numpy(), most


def _pad(T: Types):
    # an unused child's box: (inf - o) * inv is +-inf on every axis with the sign of inv, so
    # tn = +inf where any inv > 0 meets tf = -inf where any inv < 0; all positive gives
    # tn = +inf > tmax, all negative tf = -inf < tmin: never entered (and its reference is an
    # empty leaf, should tmax be infinite)
    return T.np(np.inf)


def pack(h: HostBVH, leaf_v, T: Types):
    """(node records, packet records, root reference, stack need) for the kernel, from the binary
    tree ``h`` and its leaf-slot vertices ``leaf_v`` (T, 3, 3) in the kernel's dtype."""
    if int(h.n.max(initial=0)) > PACKET:
        raise ValueError(f"bvh8 needs leaves of up to {PACKET} triangles, got {int(h.n.max())}")
    if len(h.order) >= 1 << (31 - LEAF_BITS):
        raise ValueError(f"at most {1 << (31 - LEAF_BITS)} triangles, got {len(h.order)}")
    child, count, wide_of, need = collapse(h)
    leaves = np.flatnonzero(h.n > 0)
    rank = np.full(h.num_nodes, -1, np.int64)
    rank[leaves] = np.arange(len(leaves))
    # packets: lane j of leaf L is its slot a + min(j, n - 1) (padded with its last triangle)
    lane = np.minimum(np.arange(PACKET)[None, :], h.n[leaves, None] - 1)
    slot = h.a[leaves, None].astype(np.int64) + lane
    prec = np.zeros(max(len(leaves), 1), dtype=packet_struct(T).numpy_dtype())
    for vi, vname in enumerate("abc"):
        for ci, cname in enumerate("xyz"):
            prec[vname + cname][:len(leaves)] = leaf_v[slot, vi, ci]
    prec["tri"][:len(leaves)] = h.order[slot]

    def ref(c):
        c = np.asarray(c, np.int64)
        leaf = h.n[c] > 0
        return np.where(leaf, -(1 + ((rank[c] << LEAF_BITS) | h.n[c])), wide_of[c])

    nw = len(count)
    rec = np.zeros(max(nw, 1), dtype=node_struct(T).numpy_dtype())
    if nw:
        used = child >= 0
        c = np.where(used, child, 0)
        for side, box in (("lo", h.lo), ("hi", h.hi)):
            for ci, cname in enumerate("xyz"):
                rec[f"{side}_{cname}"][:nw] = np.where(used, box[c, ci], _pad(T)).astype(T.np)
        rec["child"][:nw] = np.where(used, ref(c), -1)
    else:
        for f in ("lo_x", "lo_y", "lo_z", "hi_x", "hi_y", "hi_z"):
            rec[f] = _pad(T)
        rec["child"] = -1
    return rec, prec, int(ref([0])[0]), int(need)


@functools.lru_cache(maxsize=None)
def traverse(T: Types, intersector: str, any_hit: bool):
    """wide_traverse(nodes, packets, root_lo, root_hi, root, o, d, tmin, tmax) -> (hit, t, tri, u, v).

    ``nodes``/``packets``/``root`` are :func:`pack`'s; closest hit (nearest child first, farther
    ones culled against the best hit when popped) or, with ``any_hit`` (static), the first
    triangle found in (tmin, tmax)."""
    from rastray.impls.warp_common.triangle import watertight_ray

    real, vec3 = T.real, T.vec3
    vw, vwi, vp, vpi = vec_types(T)
    Node, Packet = node_struct(T), packet_struct(T)
    box = box_test(T)
    sinv = safe_inverse(T)
    setup = watertight_ray(T)
    mt = moller_trumbore(T)
    WT = intersector == "watertight"
    F32 = T.name == "float32"
    ANY = any_hit
    BITS = LEAF_BITS
    MASK = (1 << LEAF_BITS) - 1
    W = WIDTH
    P = PACKET
    stack_i = wp.types.vector(length=STACK, dtype=wp.int32)
    stack_f = wp.types.vector(length=STACK, dtype=T.real)
    widen = 1.0 + 2.0 * (3.0 * T.eps / 2.0) / (1.0 - 3.0 * T.eps / 2.0)  # bvh.box_test's

    def pick(k: int, x: vp, y: vp, z: vp):
        if k == 0:
            return x
        if k == 1:
            return y
        return z

    pick = wp.func(named(pick, f"rt_wide_pick_{T.sfx}"))

    def fn(nodes: wp.array(dtype=Node), packets: wp.array(dtype=Packet), root_lo: vec3, root_hi: vec3,
           root: int, o: vec3, d: vec3, tmin: real, tmax: real):
        inv = sinv(d)
        kx, ky, kz, sx, sy, sz = setup(d)
        ox = vw(o[0])
        oy = vw(o[1])
        oz = vw(o[2])
        ix = vw(inv[0])
        iy = vw(inv[1])
        iz = vw(inv[2])
        okx = vp(o[kx])
        oky = vp(o[ky])
        okz = vp(o[kz])
        best = tmax
        found = int(-1)
        bu = real(0.0)
        bv = real(0.0)
        hroot, troot = box(root_lo, root_hi, o, inv, tmin, best)
        if not hroot:
            return False, best, found, bu, bv
        st_r = stack_i()  # after the root test: a missing ray does not pay the stack's zeroing
        st_t = stack_f()
        sp = int(0)
        ref = root
        while True:
            if ref >= 0:
                nd = nodes[ref]
                t0x = wp.cw_mul(nd.lo_x - ox, ix)
                t1x = wp.cw_mul(nd.hi_x - ox, ix)
                t0y = wp.cw_mul(nd.lo_y - oy, iy)
                t1y = wp.cw_mul(nd.hi_y - oy, iy)
                t0z = wp.cw_mul(nd.lo_z - oz, iz)
                t1z = wp.cw_mul(nd.hi_z - oz, iz)
                tn = wp.max(wp.max(wp.min(t0x, t1x), wp.min(t0y, t1y)), wp.min(t0z, t1z))
                tf = wp.min(wp.min(wp.max(t0x, t1x), wp.max(t0y, t1y)), wp.max(t0z, t1z)) * real(widen)
                # bvh.box_test's condition tn <= tf and tf >= tmin and tn <= best, as
                # max(tn, tmin) <= min(tf, best) (the same boxes: tmin <= best always holds
                # where a triangle could still be hit); pushed without branches: every child is
                # written, the stack pointer moves past the entered ones
                enter_lo = wp.max(tn, vw(tmin))
                enter_hi = wp.min(tf, vw(best))
                base = sp
                for k in range(wp.static(W)):
                    st_r[sp] = nd.child[k]
                    st_t[sp] = tn[k]
                    sp += wp.where(enter_lo[k] <= enter_hi[k], 1, 0)
                if wp.static(not ANY):
                    # nearest on top: one pass for the minimum of this node's run
                    if sp - base > 1:
                        m = sp - 1
                        tm = st_t[m]
                        for j in range(base, sp - 1):
                            if st_t[j] < tm:
                                m = j
                                tm = st_t[j]
                        top = sp - 1
                        if m != top:
                            rm = st_r[m]
                            st_r[m] = st_r[top]
                            st_t[m] = st_t[top]
                            st_r[top] = rm
                            st_t[top] = tm
            else:
                code = -ref - 1
                cnt = code & wp.static(MASK)
                if cnt > 0:
                    pk = packets[code >> wp.static(BITS)]
                    if wp.static(WT):
                        # the watertight test (warp_common.triangle.watertight_pre) lane by lane:
                        # (a - o)[kx] is a[kx] - o[kx], the same bits
                        akx = pick(kx, pk.ax, pk.ay, pk.az) - okx
                        aky = pick(ky, pk.ax, pk.ay, pk.az) - oky
                        akz = pick(kz, pk.ax, pk.ay, pk.az) - okz
                        bkx = pick(kx, pk.bx, pk.by, pk.bz) - okx
                        bky = pick(ky, pk.bx, pk.by, pk.bz) - oky
                        bkz = pick(kz, pk.bx, pk.by, pk.bz) - okz
                        ckx = pick(kx, pk.cx, pk.cy, pk.cz) - okx
                        cky = pick(ky, pk.cx, pk.cy, pk.cz) - oky
                        ckz = pick(kz, pk.cx, pk.cy, pk.cz) - okz
                        ax_ = akx - sx * akz
                        ay_ = aky - sy * akz
                        bx_ = bkx - sx * bkz
                        by_ = bky - sy * bkz
                        cx_ = ckx - sx * ckz
                        cy_ = cky - sy * ckz
                        eu = wp.cw_mul(cx_, by_) - wp.cw_mul(cy_, bx_)
                        ev = wp.cw_mul(ax_, cy_) - wp.cw_mul(ay_, cx_)
                        ew = wp.cw_mul(bx_, ay_) - wp.cw_mul(by_, ax_)
                        za = sz * akz
                        zb = sz * bkz
                        zc = sz * ckz
                        det = eu + ev + ew
                        num = wp.cw_mul(eu, za) + wp.cw_mul(ev, zb) + wp.cw_mul(ew, zc)
                        emin = wp.min(wp.min(eu, ev), ew)
                        emax = wp.max(wp.max(eu, ev), ew)
                        tt = wp.cw_div(num, det)  # lanes with det == 0 are masked out below
                        # lanes that pass (signs agree, det != 0, tmin < t < best), as bits, without
                        # branches; an edge function exactly 0 (float32: to be recomputed in double)
                        # sends the whole packet to the lane-by-lane path
                        hits = int(0)
                        zero = int(0)
                        for k in range(wp.static(P)):
                            # (closest hit: t == best too, a tie the triangle index decides below)
                            inside = tt[k] < best
                            if wp.static(not ANY):
                                inside = tt[k] <= best
                            ok = (emin[k] >= real(0.0) or emax[k] <= real(0.0)) and det[k] != real(0.0) \
                                and tt[k] > tmin and inside and k < cnt
                            hits = hits | (wp.where(ok, 1, 0) << k)
                            if wp.static(F32):
                                zero = zero | wp.where(eu[k] == real(0.0) or ev[k] == real(0.0) or ew[k] == real(0.0), 1, 0)
                        if zero != 0:
                            hits = 0
                            for k in range(cnt):
                                e0 = eu[k]
                                e1 = ev[k]
                                e2 = ew[k]
                                dk = det[k]
                                nk = num[k]
                                if wp.static(F32):
                                    if e0 == real(0.0) or e1 == real(0.0) or e2 == real(0.0):
                                        e0 = real(wp.float64(cx_[k]) * wp.float64(by_[k]) - wp.float64(cy_[k]) * wp.float64(bx_[k]))
                                        e1 = real(wp.float64(ax_[k]) * wp.float64(cy_[k]) - wp.float64(ay_[k]) * wp.float64(cx_[k]))
                                        e2 = real(wp.float64(bx_[k]) * wp.float64(ay_[k]) - wp.float64(by_[k]) * wp.float64(ax_[k]))
                                        dk = e0 + e1 + e2
                                        nk = e0 * za[k] + e1 * zb[k] + e2 * zc[k]
                                neg = e0 < real(0.0) or e1 < real(0.0) or e2 < real(0.0)
                                pos = e0 > real(0.0) or e1 > real(0.0) or e2 > real(0.0)
                                if not (neg and pos):
                                    if dk != real(0.0):
                                        tk = nk / dk
                                        if tk > tmin:
                                            if wp.static(ANY):
                                                if tk < tmax:
                                                    return True, tk, pk.tri[k], e1 / dk, e2 / dk
                                            else:
                                                tri = pk.tri[k]
                                                if tk < best or (tk == best and found >= 0 and tri < found):
                                                    best = tk
                                                    found = tri
                                                    bu = e1 / dk
                                                    bv = e2 / dk
                        if hits != 0:
                            for k in range(wp.static(P)):
                                if (hits >> k) & 1:
                                    tk = tt[k]
                                    if wp.static(ANY):
                                        return True, tk, pk.tri[k], ev[k] / det[k], ew[k] / det[k]
                                    else:
                                        tri = pk.tri[k]
                                        if tk < best or (tk == best and found >= 0 and tri < found):
                                            best = tk
                                            found = tri
                                            bu = ev[k] / det[k]
                                            bv = ew[k] / det[k]
                    else:
                        for k in range(cnt):
                            va = vec3(pk.ax[k], pk.ay[k], pk.az[k])
                            vb = vec3(pk.bx[k], pk.by[k], pk.bz[k])
                            vc = vec3(pk.cx[k], pk.cy[k], pk.cz[k])
                            h, tt, u, v = mt(o, d, va, vb, vc, tmin, tmax)
                            if h:
                                if wp.static(ANY):
                                    return True, tt, pk.tri[k], u, v
                                tri = pk.tri[k]
                                if tt < best or (tt == best and found >= 0 and tri < found):
                                    best = tt
                                    found = tri
                                    bu = u
                                    bv = v
            # next: the top of the stack (closest hit: skipping entries farther than the best hit)
            nxt = int(0)
            while sp > 0:
                sp -= 1
                if wp.static(ANY):
                    nxt = 1
                    break
                if st_t[sp] <= best:
                    nxt = 1
                    break
            if nxt == 0:
                break
            ref = st_r[sp]
        return found >= 0, best, found, bu, bv

    return wp.func(named(fn, f"rt_bvh{W}_{'any' if any_hit else 'closest'}_{intersector}_{T.sfx}"))
