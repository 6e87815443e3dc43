"""The wide BVH (``accel="bvh8"``): 8-wide nodes whose children's boxes are tested at once (SIMD).

Warp's CPU backend compiles fixed-length vector types (``wp.types.vector(length=8,
dtype=float32)``) to SIMD: clang vectorises their component loops (``vsubps``/``vmulps`` on ymm
registers, AVX2/AVX-512VL here), so one ray tests a node's eight child boxes held as six SoA
vectors (lo_x ... hi_z) in a handful of instructions: 0.9 ns per box against 6.8 ns for the
scalar vec3 slab test (``tests/bench/raytracer_simd_micro.py``). This is Embree's node layout
(Wald et al. 2014, "Embree: a kernel framework for efficient CPU ray tracing").

Why 8 and not 4: 4-wide nodes measured about the same on the ant and the icosphere 1e6 and
slower on box_room (length-4 vectors compile worse: clang re-packs them with shuffles).

Leaves are the binary tree's leaves (``BUILD_LEAF`` triangles at most) and are tested with the
scalar watertight test on the leaf-slot vertex arrays, exactly as in the binary BVH: an 8-wide
watertight test vectorises as arithmetic (1.2-5 ns per triangle), but its per-lane decisions
(sign agreement, det != 0, tmin < t < tmax, the exact-zero recomputation) make clang scalarise
the whole test (10 ns per triangle against 6.7 ns scalar; the micro-benchmark keeps it), so
small leaves instead (a binary subtree of at most ``LEAF_MAX`` triangles is one leaf; 2
measured best: 4 was 1.4x slower on box_room, the same elsewhere): the SIMD box test culls
triangles almost for free.

Build: the binary SAH tree of ``bvh.build``, collapsed top down in one compiled Warp kernel
(``_collapse``): a wide node takes its binary node's two children and repeatedly replaces the
inner child of largest surface area by its two children, up to ``WIDTH`` (the standard collapse,
Wald et al. 2008, "Getting rid of packets"). Boxes are the binary nodes' exact boxes (they
contain their triangles exactly, as in the binary tree).

References: an inner child is its wide node's index (>= 0); a leaf is
``-(1 + (first_slot << LEAF_BITS | count))`` as in ``bvh.pack``; an unused child slot has the box
(+inf, +inf) (no ray enters it: see ``_PAD``) and the reference -1 (an empty leaf).

Traversal: a stack of (reference, entry distance), children pushed without branches (every
slot written, the stack pointer advanced by the hit flag). Closest hit: the nearest hit child is
moved to the top and entered next; a popped entry farther than the best hit so far is skipped.
Any hit (shadow rays): the first triangle found in (tmin, tmax) ends it. The box condition is
``bvh.box_test``'s (the same widened slab test), the triangle test the scalar one, and ties in t
go to the lower triangle index in every accel (``bvh``, ``bvh8``, ``none``): the three give
identical hits (t, u, v to the bit).
"""
import functools

import numpy as np
import warp as wp

from ._types import NO_ADJOINT, Types, init, named
from .bvh import LEAF_BITS, HostBVH, box_test, safe_inverse
from .intersect import triangle_test_split

WIDTH = 8          # children per node
BUILD_LEAF = 2     # the binary tree's leaf size for bvh8 (the box test culls, leaves stay small)
LEAF_MAX = 2       # a binary subtree of at most this many triangles is one wide leaf
# large meshes are memory-bound: bigger leaves halve the nodes a ray fetches. Measured (1 thread,
# 512^2, thread CPU time, leaves 2 -> 4): icosphere 1e6 visibility 102.8 -> 78.2 ms, lit 137.7
# -> 133.0, build 1.44 -> 1.08 s; at 1e5-3e5 triangles within +-8% either way; box_room (34
# triangles) 32.2 -> 42.9 ms. With ray packets (packet.py: a leaf's triangle tested against the
# packet's rays at once), leaves 4 -> 8 on the icosphere 1e6: visibility 44.0 -> 41.5 ms, lit
# 68.1 -> 59.3 (one ray per thread: 84.0 -> 77.3 and 123.5 -> 125.0); smaller meshes keep 2
# (box_room with packets: 12.8 ms at 2, 18.1 at 4). Hits are the same at any leaf size (ties go
# to the lower index).
BIG_MESH = 500_000  # triangles from which bvh8 builds leaves of BIG_LEAF
BIG_LEAF = 8


def leaf_size(ntri: int) -> int:
    """The leaf size bvh8 builds for ``ntri`` triangles (binary leaves and wide leaves alike)."""
    return BIG_LEAF if ntri >= BIG_MESH else BUILD_LEAF
STACK = 64         # traversal stack entries; a tree that could need more uses the binary BVH


@functools.lru_cache(maxsize=None)
def vec_types(T: Types):
    """(vector of WIDTH reals, vector of WIDTH int32)."""
    return (wp.types.vector(length=WIDTH, dtype=T.real), wp.types.vector(length=WIDTH, dtype=wp.int32))


@functools.lru_cache(maxsize=None)
def node_struct(T: Types):
    """A wide node: its children's boxes as six SoA vectors and their references."""
    vw, vwi = vec_types(T)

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
def _collapse():
    W = WIDTH
    vwi = wp.types.vector(length=WIDTH, dtype=wp.int32)

    def collapse(a: wp.array(dtype=wp.int32), b: wp.array(dtype=wp.int32), n: wp.array(dtype=wp.int32),
                 area: wp.array(dtype=wp.float64), leaf_max: int, first: wp.array(dtype=wp.int32),
                 tcount: wp.array(dtype=wp.int32), child: wp.array2d(dtype=wp.int32),
                 count: wp.array(dtype=wp.int32), wide_of: wp.array(dtype=wp.int32),
                 src: wp.array(dtype=wp.int32), need: wp.array(dtype=wp.int32), info: wp.array(dtype=wp.int32)):
        # every subtree's slot range (children have higher indices than their parent, and a
        # subtree's slots are contiguous, the left child's first): a subtree of at most
        # leaf_max triangles becomes one leaf of the wide tree
        for r in range(a.shape[0]):
            i = a.shape[0] - 1 - r
            if n[i] > 0:
                first[i] = a[i]
                tcount[i] = n[i]
            else:
                first[i] = first[a[i]]
                tcount[i] = tcount[a[i]] + tcount[b[i]]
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
                    if tcount[c] > leaf_max and n[c] == 0 and area[c] > barea:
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
                if tcount[c] > leaf_max and n[c] == 0:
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
                         n=np.array([0, 1, 1], np.int32), order=np.arange(2, dtype=np.int32), depth=2),
                 leaf_max=1)
        _PREPARED = True


_PREPARED = False


def collapse(h: HostBVH, leaf_max: int = None):
    """(child (NW, WIDTH) binary node ids or -1, count (NW,), wide_of (N,) wide index of each
    binary node that is a wide node (else -1), first (N,) and tcount (N,) each binary subtree's
    slot range, stack need: the most entries the traversal's stack holds) of the wide tree
    collapsed from ``h``: a binary subtree of at most ``leaf_max`` (default ``LEAF_MAX``)
    triangles is a leaf. NW = 0 where the root is a leaf."""
    init()
    leaf_max = LEAF_MAX if leaf_max is None else int(leaf_max)
    if not 1 <= leaf_max < 1 << LEAF_BITS:
        raise ValueError(f"leaf_max must be in [1, {(1 << LEAF_BITS) - 1}], got {leaf_max}")
    nb = h.num_nodes
    inner = np.flatnonzero(h.n == 0)
    if np.any(h.a[inner] <= inner) or np.any(h.b[inner] <= inner):
        raise ValueError("collapse needs children numbered after their parent")
    if h.n[0] > 0 or len(h.order) <= leaf_max:
        z = np.zeros(nb, np.int32)
        z[0] = len(h.order)
        return (np.zeros((0, WIDTH), np.int32), np.zeros(0, np.int32), np.full(nb, -1, np.int32),
                np.zeros(nb, np.int32), z, 0)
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
    first = wp.empty(nb, dtype=wp.int32, device=dev)
    tcount = wp.empty(nb, dtype=wp.int32, device=dev)
    arr = functools.partial(wp.array, device=dev)
    wp.launch(_collapse(), dim=1, device=dev,
              inputs=[arr(h.a, dtype=wp.int32), arr(h.b, dtype=wp.int32), arr(h.n, dtype=wp.int32),
                      arr(area, dtype=wp.float64), leaf_max, first, tcount, child, count, wide_of, src,
                      need, info])
    wp.synchronize_device(dev)
    nw, most = (int(x) for x in info.numpy())
    return child.numpy()[:nw], count.numpy()[:nw], wide_of.numpy(), first.numpy(), tcount.numpy(), most


# an unused child's box is (+inf, +inf): (inf - o) * inv is +-inf on every axis with the sign
# of inv, so tn = +inf where any inv > 0 meets tf = -inf where any inv < 0; all positive gives
# tn = +inf > tmax, all negative tf = -inf < tmin: never entered (and its reference is an empty
# leaf, should tmax be infinite)
_PAD = np.inf


def pack(h: HostBVH, T: Types, leaf_max: int | None = None):
    """(node records, root reference, stack need) for the kernel, from the binary tree ``h``
    (leaf references address ``h``'s leaf slots, as ``bvh.pack``'s do); ``leaf_max`` as in
    :func:`collapse`."""
    if int(h.n.max(initial=0)) >= 1 << LEAF_BITS:
        raise ValueError(f"leaves of up to {(1 << LEAF_BITS) - 1} triangles, got {int(h.n.max())}")
    if len(h.order) >= 1 << (31 - LEAF_BITS):
        raise ValueError(f"at most {1 << (31 - LEAF_BITS)} triangles, got {len(h.order)}")
    child, count, wide_of, first, tcount, need = collapse(h, leaf_max)

    def ref(c):
        c = np.asarray(c, np.int64)
        return np.where(wide_of[c] < 0, -(1 + ((first[c].astype(np.int64) << LEAF_BITS) | tcount[c])),
                        wide_of[c])

    nw = len(count)
    rec = np.zeros(max(nw, 1), dtype=node_struct(T).numpy_dtype())
    if nw:
        used = child >= 0
        c = np.where(used, child, 0)
        for side, box in (("lo", h.lo), ("hi", h.hi)):
            for ci, cname in enumerate("xyz"):
                rec[f"{side}_{cname}"][:nw] = np.where(used, box[c, ci], _PAD).astype(T.np)
        rec["child"][:nw] = np.where(used, ref(c), -1)
    else:
        for f in ("lo_x", "lo_y", "lo_z", "hi_x", "hi_y", "hi_z"):
            rec[f] = _PAD
        rec["child"] = -1
    return rec, int(ref([0])[0]), int(need)


@functools.lru_cache(maxsize=None)
def traverse(T: Types, intersector: str, any_hit: bool):
    """wide_traverse(v0, v1, v2, nodes, root_lo, root_hi, root, order, o, d, tmin, tmax)
    -> (hit, t, tri, u, v), the arguments of ``bvh.traverse`` with :func:`pack`'s nodes and root:
    closest hit, or with ``any_hit`` (static) the first triangle found in (tmin, tmax)."""
    real, vec3 = T.real, T.vec3
    vw, _ = vec_types(T)
    Node = node_struct(T)
    box = box_test(T)
    sinv = safe_inverse(T)
    setup, tri_fn = triangle_test_split(T, intersector)
    ANY = any_hit
    BITS = LEAF_BITS
    MASK = (1 << LEAF_BITS) - 1
    W = WIDTH
    stack_i = wp.types.vector(length=STACK, dtype=wp.int32)
    stack_f = wp.types.vector(length=STACK, dtype=T.real)
    widen = 1.0 + 2.0 * (3.0 * T.eps / 2.0) / (1.0 - 3.0 * T.eps / 2.0)  # bvh.box_test's

    def fn(v0: wp.array(dtype=vec3), v1: wp.array(dtype=vec3), v2: wp.array(dtype=vec3),
           nodes: wp.array(dtype=Node), root_lo: vec3, root_hi: vec3, root: int,
           order: wp.array(dtype=wp.int32), o: vec3, d: vec3, tmin: real, tmax: real):
        inv = sinv(d)
        kx, ky, kz, sx, sy, sz = setup(d)
        best = tmax
        found = int(-1)
        bu = real(0.0)
        bv = real(0.0)
        hroot, troot = box(root_lo, root_hi, o, inv, tmin, best)
        if not hroot:
            return False, best, found, bu, bv
        ox = vw(o[0])
        oy = vw(o[1])
        oz = vw(o[2])
        ix = vw(inv[0])
        iy = vw(inv[1])
        iz = vw(inv[2])
        st_r = stack_i()  # after the root test: a missing ray does not pay the stack's zeroing
        st_t = stack_f()
        sp = int(0)
        ref = root
        while True:
            if ref >= 0:
                # field by field (``nd = nodes[ref]`` copies the whole 224-byte record first)
                t0x = wp.cw_mul(nodes[ref].lo_x - ox, ix)
                t1x = wp.cw_mul(nodes[ref].hi_x - ox, ix)
                t0y = wp.cw_mul(nodes[ref].lo_y - oy, iy)
                t1y = wp.cw_mul(nodes[ref].hi_y - oy, iy)
                t0z = wp.cw_mul(nodes[ref].lo_z - oz, iz)
                t1z = wp.cw_mul(nodes[ref].hi_z - oz, iz)
                kids = nodes[ref].child
                tn = wp.max(wp.max(wp.min(t0x, t1x), wp.min(t0y, t1y)), wp.min(t0z, t1z))
                tf = wp.min(wp.min(wp.max(t0x, t1x), wp.max(t0y, t1y)), wp.max(t0z, t1z)) * real(widen)
                # bvh.box_test's condition tn <= tf and tf >= tmin and tn <= best, as
                # max(tn, tmin) <= min(tf, best) (the same boxes: tmin <= best always holds
                # where a triangle could still be hit)
                enter_lo = wp.max(tn, vw(tmin))
                enter_hi = wp.min(tf, vw(best))
                base = sp
                for k in range(wp.static(W)):
                    st_r[sp] = kids[k]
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
                first = code >> wp.static(BITS)
                for k in range(first, first + (code & wp.static(MASK))):
                    # tmax, not best: a tie in t goes to the lower triangle index (bvh.traverse's rule)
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
