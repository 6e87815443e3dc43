"""Ray packets over the wide BVH (``packets=True``, the default with ``accel="bvh8"``): one Warp
thread traces the 8 rays of an 8-pixel span of a row together, SIMD across the rays; then the
span's shadow rays toward each light, together.

Why: one ray per thread leaves SIMD to the node's 8 child boxes (``bvh_wide``), and the rest of a
ray's traversal (the stack, the ordering of hit children, the loop, the triangle tests) is scalar
code paid per ray. A packet of 8 coherent rays pays the control once for the 8: a node is
fetched once, each child box is tested against the 8 rays at once (the six slab planes as
vectors over the rays, the node's box broadcast), and a leaf's triangle is tested against the
8 rays at once. This is the packet traversal of Wald et al. 2001 ("Interactive rendering with
coherent ray tracing") on Embree's 8-wide nodes; Mitsuba's LLVM variants trace packets too.

What makes it pay in Warp (``rastray.impls.warp_common.simd``): the lane decisions (which rays
enter a box, which hit a triangle) are taken by vector compares into a bit mask, and min/max are
one vector op, through ``wp.func_native`` snippets. Written in Warp's language (a lane mask built
lane by lane, NaN-aware ``wp.min``), clang keeps the whole test scalar: the packet kernel was then
0.82-1.09x the one-ray kernel; with the lane operations it is 1.7-2.6x (unlit) and 1.8-2.4x
(lit) on one thread (CPU time, 512^2; ``tests/bench/raytracer_speed.py``).

A node's 8 boxes are first tested against the whole packet at once, SIMD over the children
(an interval test: Boulos et al. 2006, "Geometric and arithmetic culling methods for entire ray
packets"): bounds of each plane distance over the packet's live lanes, from the lanes' smallest
and largest inverse direction and origin per axis (camera rays share one origin). IEEE
rounding is monotone in each operand, so every lane's own (l - o) * i lies between the bounds'
products: a box the interval test rejects is entered by no lane, and only the others get the
8-lane test. A miss frame (every ray misses the root's boxes) went 32.2 -> 25.8 ns a pixel.
A triangle's hit lanes then update the packet's closest (or any) hits in vectors
(``simd.select_i``).

Exactness: every lane's box planes are the single-ray code's arithmetic (the same widened slab
test, the same operations in the same order; ``vmin``/``vmax`` differ from ``wp.min``/``wp.max``
only for NaN, and no plane distance is NaN). A leaf's triangle is tested by
``warp_common.triangle.watertight_pre``'s arithmetic lane by lane in vectors when every ray of
the packet has the same watertight permutation (kx, ky, kz; the usual case for neighbouring
pixels), else, and for lanes whose edge function is exactly 0 (recomputed in double) and for
Moller-Trumbore, by the scalar test with that lane's own ray setup: a lane computes the same
(t, u, v) for a triangle as a lone ray. Closest hit is the minimum of (t, triangle index) over
every triangle whose test succeeds (ties to the lower index, as in every accel): it does not
depend on the order nodes are visited, and the conservative box test never culls a triangle a
ray hits, so a packet gives a lone ray's hits to the bit (tests/test_raytracer.py compares whole
frames). A lane enters a node only where it entered the node's parent (the mask is carried on
the stack), so incoherent lanes cost the triangles of nodes they do enter, not their
neighbours'. Any hit (shadow rays): a lane that finds an occluder leaves the packet; the packet
ends when none is left.

Used by the render kernel (``renderer.packet_kernel``) for frames of one sample per pixel
without mirrors; frames with mirrors or several samples per pixel, and the other accels, keep
the one-ray kernel.
"""
import functools

import warp as wp

from rastray.impls.warp_common import simd
from rastray.impls.warp_common.triangle import watertight_axes

from ._types import Types, named
from .bvh import safe_tiny
from .bvh_wide import STACK, WIDTH, node_struct, vec_types
from .intersect import triangle_test_split

LANES = 8  # rays per packet (vec8 lanes: AVX2 ymm registers at float32)


@functools.lru_cache(maxsize=None)
def lane_types(T: Types):
    """(vector of LANES reals, vector of LANES int32): one value per ray of a packet."""
    return (wp.types.vector(length=LANES, dtype=T.real), wp.types.vector(length=LANES, dtype=wp.int32))


@functools.lru_cache(maxsize=None)
def lane_permute(T: Types):
    """permute(x, y, z, kx, ky, kz) -> the lane vectors of axes kx, ky, kz (one permutation for
    the whole packet)."""
    vl, _ = lane_types(T)

    def fn(x: vl, y: vl, z: vl, kx: int, ky: int, kz: int):
        return wp.where(kx == 0, x, wp.where(kx == 1, y, z)), wp.where(ky == 0, x, wp.where(ky == 1, y, z)), \
            wp.where(kz == 0, x, wp.where(kz == 1, y, z))

    return wp.func(named(fn, f"rt_packet_permute_{T.sfx}"))


@functools.lru_cache(maxsize=None)
def packet_traverse(T: Types, intersector: str, any_hit: bool, one_origin: bool = False,
                    slots: bool = False):
    """packet(v0, v1, v2, nodes, root, order, ox, oy, oz, dx, dy, dz, tmin, tmax)
    -> (found, t, u, v, slot): the wide BVH's (``bvh_wide.pack``) closest hits of 8 rays, lane by
    lane: found[l] the triangle (``order`` applied) or -1, t[l] its distance (tmax[l] on a miss),
    u, v its barycentrics, slot[l] its leaf slot (``v0[slot]`` ... are its vertices; kept with
    ``slots``, static: an unlit frame, which needs no hit point, measured 7% slower keeping it).
    A lane with tmax[l] < tmin is idle (never enters a node). With
    ``any_hit`` (static): found[l] is 1 where some triangle lies in (tmin, tmax[l]), else -1.
    ``one_origin`` (static): the caller guarantees every lane has the same origin (camera rays),
    so the interval test of a node's boxes against the whole packet needs no bounds of the
    origins."""
    real, vec3 = T.real, T.vec3
    vl, vli = lane_types(T)
    _, vwi = vec_types(T)
    Node = node_struct(T)
    setup, tri_fn = triangle_test_split(T, intersector)
    ANY = any_hit
    ONE_O = one_origin
    SLOTS = slots
    from .bvh import LEAF_BITS
    BITS = LEAF_BITS
    MASK = (1 << LEAF_BITS) - 1
    L = LANES
    ALL = (1 << LANES) - 1
    stack_i = wp.types.vector(length=STACK, dtype=wp.int32)
    stack_m = wp.types.vector(length=STACK, dtype=wp.int32)
    stack_f = wp.types.vector(length=STACK, dtype=T.real)
    widen = 1.0 + 2.0 * (3.0 * T.eps / 2.0) / (1.0 - 3.0 * T.eps / 2.0)  # bvh.box_test's
    assert WIDTH == 8 and LANES == simd.LANES
    vmin, vmax, lanes_le, lanes_lt, lanes_eq, hmin, hmax = simd.ops(T.real)
    ctz = simd.lowest_bit
    nbits = simd.bit_count
    # a node or leaf entered by at most FEW rays of the packet is tested ray by ray (the one-ray
    # node test, SIMD over the 8 children; the scalar triangle test): an 8-lane test for one or
    # two rays costs more (1 thread, 512^2: icosphere 1e6, where neighbouring pixels meet
    # different leaves, lit 115.4 -> 70.7 ms, unlit 56.0 -> 45.1 ms; the ant and box_room
    # within the noise)
    FEW = 2
    WT = intersector == "watertight"
    F32 = T.name == "float32"
    TINY = safe_tiny(T)
    _vsqrt, select = simd.lane_math(T.real)
    select_i = simd.select_i
    perm = watertight_axes(T)
    permute = lane_permute(T)

    BIG = 3.0e38 if F32 else 1.0e300  # beyond any plane distance (|1 / d| <= 1 / TINY)

    def corners_fn(lo: vl, hi: vl, ol: real, oh: real, jl: vl, jh: vl):
        # bounds of min((lo - o) i, (hi - o) i) and of max(...) over o in [ol, oh], i in [jl, jh]
        # (each a product's extremes at the corners: rounding is monotone in each factor)
        a0 = lo - vl(oh)
        a1 = lo - vl(ol)
        b0 = hi - vl(oh)
        b1 = hi - vl(ol)
        p0 = wp.cw_mul(a0, jl)
        p1 = wp.cw_mul(a0, jh)
        p2 = wp.cw_mul(a1, jl)
        p3 = wp.cw_mul(a1, jh)
        q0 = wp.cw_mul(b0, jl)
        q1 = wp.cw_mul(b0, jh)
        q2 = wp.cw_mul(b1, jl)
        q3 = wp.cw_mul(b1, jh)
        n = vmin(vmin(vmin(p0, p1), vmin(p2, p3)), vmin(vmin(q0, q1), vmin(q2, q3)))
        f = vmax(vmax(vmax(p0, p1), vmax(p2, p3)), vmax(vmax(q0, q1), vmax(q2, q3)))
        return n, f

    corners = wp.func(named(corners_fn, f"rt_packet_corners_{T.sfx}"))

    def one_origin_fn(lo: vl, hi: vl, o: real, jl: vl, jh: vl):
        # corners_fn with one origin: lo - o and hi - o are exact per box
        a0 = lo - vl(o)
        a1 = hi - vl(o)
        p0 = wp.cw_mul(a0, jl)
        q0 = wp.cw_mul(a0, jh)
        p1 = wp.cw_mul(a1, jl)
        q1 = wp.cw_mul(a1, jh)
        return vmin(vmin(p0, q0), vmin(p1, q1)), vmax(vmax(p0, q0), vmax(p1, q1))

    one_origin_planes = wp.func(named(one_origin_fn, f"rt_packet_planes_o1_{T.sfx}"))

    def fn(v0: wp.array(dtype=vec3), v1: wp.array(dtype=vec3), v2: wp.array(dtype=vec3),
           nodes: wp.array(dtype=Node), root: int, order: wp.array(dtype=wp.int32),
           ox: vl, oy: vl, oz: vl, dx: vl, dy: vl, dz: vl, tmin: real, tmax: vl):
        # the rays' setup on the 8 lanes at once: bvh.safe_inverse and the watertight shear of
        # warp_common.triangle.watertight_ray, operation for operation (the same bits)
        one = vl(real(1.0))
        vzero = vl(real(0.0))
        vtiny = vl(real(TINY))
        ix = wp.cw_div(one, select(lanes_lt(wp.abs(dx), vtiny), select(lanes_lt(dx, vzero), -vtiny, vtiny), dx))
        iy = wp.cw_div(one, select(lanes_lt(wp.abs(dy), vtiny), select(lanes_lt(dy, vzero), -vtiny, vtiny), dy))
        iz = wp.cw_div(one, select(lanes_lt(wp.abs(dz), vtiny), select(lanes_lt(dz, vzero), -vtiny, vtiny), dz))
        live = lanes_le(vl(tmin), tmax)
        lkx = vli()
        lky = vli()
        lkz = vli()
        lsx = vl()
        lsy = vl()
        lsz = vl()
        # one permutation for every live lane (the usual case for neighbouring pixels): the
        # shear and the watertight test then run on the 8 lanes at once
        shared = int(0)
        kx0 = int(0)
        ky0 = int(0)
        kz0 = int(0)
        if wp.static(WT):
            for l in range(wp.static(L)):
                kx, ky, kz = perm(vec3(dx[l], dy[l], dz[l]))
                lkx[l] = kx
                lky[l] = ky
                lkz[l] = kz
            if live != 0:
                l0 = ctz(live)
                kx0 = lkx[l0]
                ky0 = lky[l0]
                kz0 = lkz[l0]
                shared = 1
                for l in range(wp.static(L)):
                    if (live >> l) & 1 != 0:
                        if lkx[l] != kx0 or lky[l] != ky0:
                            shared = 0
            if shared != 0:
                dkx, dky, dkz = permute(dx, dy, dz, kx0, ky0, kz0)
                lsx = wp.cw_div(dkx, dkz)
                lsy = wp.cw_div(dky, dkz)
                lsz = wp.cw_div(one, dkz)
            else:
                for l in range(wp.static(L)):
                    d = vec3(dx[l], dy[l], dz[l])
                    lsx[l] = d[lkx[l]] / d[lkz[l]]
                    lsy[l] = d[lky[l]] / d[lkz[l]]
                    lsz[l] = real(1.0) / d[lkz[l]]
        okx, oky, okz = permute(ox, oy, oz, kx0, ky0, kz0)
        vz = vl(real(0.0))
        best = tmax
        found = vli()
        for l in range(wp.static(L)):
            found[l] = -1
        bu = vl()
        bv = vl()
        slot = vli()  # closest hit: the hit triangle's leaf slot (its vertices' index in v0, v1, v2)
        if live == 0:
            return found, best, bu, bv, slot
        vtmin = vl(tmin)
        # the packet's bounds for the interval test of a node (below): the live lanes' smallest
        # and largest inverse direction and (several origins: shadow rays) origin per axis
        oxl = real(0.0)
        oxh = real(0.0)
        oyl = real(0.0)
        oyh = real(0.0)
        ozl = real(0.0)
        ozh = real(0.0)
        vbig = vl(real(BIG))
        nbig = vl(real(-BIG))
        if wp.static(not ONE_O):
            oxl = hmin(select(live, ox, vbig))
            oxh = hmax(select(live, ox, nbig))
            oyl = hmin(select(live, oy, vbig))
            oyh = hmax(select(live, oy, nbig))
            ozl = hmin(select(live, oz, vbig))
            ozh = hmax(select(live, oz, nbig))
        jxl = vl(hmin(select(live, ix, vbig)))
        jxh = vl(hmax(select(live, ix, nbig)))
        jyl = vl(hmin(select(live, iy, vbig)))
        jyh = vl(hmax(select(live, iy, nbig)))
        jzl = vl(hmin(select(live, iz, vbig)))
        jzh = vl(hmax(select(live, iz, nbig)))
        st_r = stack_i()
        st_m = stack_m()
        st_t = stack_f()
        sp = int(0)
        ref = root
        msk = live
        while True:
            if ref >= 0:
                lx = nodes[ref].lo_x
                ly = nodes[ref].lo_y
                lz = nodes[ref].lo_z
                hx = nodes[ref].hi_x
                hy = nodes[ref].hi_y
                hz = nodes[ref].hi_z
                kids = nodes[ref].child
                base = sp
                if nbits(msk) <= wp.static(FEW):
                    # one or two rays left: each tests the node's 8 boxes at once (the one-ray
                    # test, SIMD over the children), and the children get their lane masks
                    cm = vwi()
                    ct = vl(real(1.0e30))
                    rest = msk
                    while rest != 0:
                        l = ctz(rest)
                        rest = rest & (rest - 1)
                        bx = vl(ox[l])
                        by = vl(oy[l])
                        bz = vl(oz[l])
                        jx = vl(ix[l])
                        jy = vl(iy[l])
                        jz = vl(iz[l])
                        t0x = wp.cw_mul(lx - bx, jx)
                        t1x = wp.cw_mul(hx - bx, jx)
                        t0y = wp.cw_mul(ly - by, jy)
                        t1y = wp.cw_mul(hy - by, jy)
                        t0z = wp.cw_mul(lz - bz, jz)
                        t1z = wp.cw_mul(hz - bz, jz)
                        tn = vmax(vmax(vmin(t0x, t1x), vmin(t0y, t1y)), vmin(t0z, t1z))
                        tf = vmin(vmin(vmax(t0x, t1x), vmax(t0y, t1y)), vmax(t0z, t1z)) * real(widen)
                        enter_lo = vmax(tn, vtmin)
                        ct = vmin(ct, enter_lo)
                        kidm = lanes_le(enter_lo, vmin(tf, vl(best[l])))
                        for c in range(wp.static(WIDTH)):
                            cm[c] = cm[c] | (((kidm >> c) & 1) << l)
                    for c in range(wp.static(WIDTH)):
                        st_r[sp] = kids[c]
                        st_m[sp] = cm[c]
                        st_t[sp] = ct[c]
                        sp += wp.where(cm[c] != 0, 1, 0)
                else:
                    # first the interval test (Boulos et al. 2006, "Geometric and arithmetic
                    # culling methods for entire ray packets"): the 8 boxes at once against
                    # bounds of the packet's plane distances, SIMD over the children. IEEE
                    # rounding is monotone, so (l - o) * i of every live lane lies between the
                    # products of the bounds of l - o and i (2 with one origin, 4 corners with
                    # several): a box the test rejects no live lane enters (a NaN never
                    # rejects), and the others get the lanes' own test below, so the hits are the
                    # same to the bit
                    if wp.static(ONE_O):
                        nx_, fx_ = one_origin_planes(lx, hx, ox[0], jxl, jxh)
                        ny_, fy_ = one_origin_planes(ly, hy, oy[0], jyl, jyh)
                        nz_, fz_ = one_origin_planes(lz, hz, oz[0], jzl, jzh)
                    else:
                        nx_, fx_ = corners(lx, hx, oxl, oxh, jxl, jxh)
                        ny_, fy_ = corners(ly, hy, oyl, oyh, jyl, jyh)
                        nz_, fz_ = corners(lz, hz, ozl, ozh, jzl, jzh)
                    tnb = vmax(vmax(nx_, ny_), nz_)
                    tfb = vmin(vmin(fx_, fy_), fz_) * real(widen)
                    cand = wp.static(ALL) ^ lanes_lt(vmin(tfb, vl(hmax(best))), vmax(tnb, vtmin))
                    while cand != 0:
                        c = ctz(cand)
                        cand = cand & (cand - 1)
                        # the child's box against the 8 rays (the single-ray test's arithmetic)
                        t0x = wp.cw_mul(vl(lx[c]) - ox, ix)
                        t1x = wp.cw_mul(vl(hx[c]) - ox, ix)
                        t0y = wp.cw_mul(vl(ly[c]) - oy, iy)
                        t1y = wp.cw_mul(vl(hy[c]) - oy, iy)
                        t0z = wp.cw_mul(vl(lz[c]) - oz, iz)
                        t1z = wp.cw_mul(vl(hz[c]) - oz, iz)
                        tn = vmax(vmax(vmin(t0x, t1x), vmin(t0y, t1y)), vmin(t0z, t1z))
                        tf = vmin(vmin(vmax(t0x, t1x), vmax(t0y, t1y)), vmax(t0z, t1z)) * real(widen)
                        enter_lo = vmax(tn, vtmin)
                        m = lanes_le(enter_lo, vmin(tf, best)) & msk
                        st_r[sp] = kids[c]
                        st_m[sp] = m
                        st_t[sp] = hmin(enter_lo)
                        sp += wp.where(m != 0, 1, 0)
                if wp.static(not ANY):
                    # nearest (by its nearest lane) on top
                    if sp - base > 1:
                        j0 = sp - 1
                        tm = st_t[j0]
                        for j in range(base, sp - 1):
                            if st_t[j] < tm:
                                j0 = j
                                tm = st_t[j]
                        top = sp - 1
                        if j0 != top:
                            rr = st_r[j0]
                            rm = st_m[j0]
                            st_r[j0] = st_r[top]
                            st_m[j0] = st_m[top]
                            st_t[j0] = st_t[top]
                            st_r[top] = rr
                            st_m[top] = rm
                            st_t[top] = tm
            else:
                code = -ref - 1
                first = code >> wp.static(BITS)
                for k in range(first, first + (code & wp.static(MASK))):
                    a = v0[k]
                    b = v1[k]
                    c3 = v2[k]
                    rest = msk
                    if shared != 0 and nbits(msk) > wp.static(FEW):
                        # watertight_pre's arithmetic, lane by lane in vectors (same bits)
                        pax = vl(a[kx0]) - okx
                        pay = vl(a[ky0]) - oky
                        paz = vl(a[kz0]) - okz
                        pbx = vl(b[kx0]) - okx
                        pby = vl(b[ky0]) - oky
                        pbz = vl(b[kz0]) - okz
                        pcx = vl(c3[kx0]) - okx
                        pcy = vl(c3[ky0]) - oky
                        pcz = vl(c3[kz0]) - okz
                        ax_ = pax - wp.cw_mul(lsx, paz)
                        ay_ = pay - wp.cw_mul(lsy, paz)
                        bx_ = pbx - wp.cw_mul(lsx, pbz)
                        by_ = pby - wp.cw_mul(lsy, pbz)
                        cx_ = pcx - wp.cw_mul(lsx, pcz)
                        cy_ = pcy - wp.cw_mul(lsy, pcz)
                        eu = wp.cw_mul(cx_, by_) - wp.cw_mul(cy_, bx_)
                        ev = wp.cw_mul(ax_, cy_) - wp.cw_mul(ay_, cx_)
                        ew = wp.cw_mul(bx_, ay_) - wp.cw_mul(by_, ax_)
                        zero = int(0)
                        if wp.static(F32):
                            # an exact-zero edge function is recomputed in double: the scalar test
                            zero = (lanes_eq(eu, vz) | lanes_eq(ev, vz) | lanes_eq(ew, vz)) & msk
                        neg = lanes_lt(eu, vz) | lanes_lt(ev, vz) | lanes_lt(ew, vz)
                        pos = lanes_lt(vz, eu) | lanes_lt(vz, ev) | lanes_lt(vz, ew)
                        det = eu + ev + ew
                        tt = wp.cw_div(wp.cw_mul(eu, wp.cw_mul(lsz, paz)) + wp.cw_mul(ev, wp.cw_mul(lsz, pbz))
                                       + wp.cw_mul(ew, wp.cw_mul(lsz, pcz)), det)
                        hm = msk & (wp.static(ALL) ^ zero) & (wp.static(ALL) ^ (neg & pos))
                        hm = hm & (wp.static(ALL) ^ lanes_eq(det, vz)) & lanes_lt(vtmin, tt) & lanes_lt(tt, tmax)
                        rest = zero
                        if hm != 0:
                            # the hit lanes' updates in vectors (the lane-by-lane rule, the same bits)
                            if wp.static(ANY):
                                found = select_i(hm, vli(1), found)
                                best = select(hm, vl(real(-1.0)), best)  # idle from now on
                                live = live & (wp.static(ALL) ^ hm)
                                msk = msk & (wp.static(ALL) ^ hm)
                            else:
                                # the new closest where nearer, or as near with a lower index
                                tri = order[k]
                                upd = hm & lanes_lt(tt, best)
                                eqm = hm & lanes_eq(tt, best)
                                while eqm != 0:
                                    l = ctz(eqm)
                                    eqm = eqm & (eqm - 1)
                                    if found[l] >= 0 and tri < found[l]:
                                        upd = upd | (1 << l)
                                if upd != 0:
                                    best = select(upd, tt, best)
                                    found = select_i(upd, vli(tri), found)
                                    if wp.static(SLOTS):
                                        slot = select_i(upd, vli(k), slot)
                                    bu = select(upd, wp.cw_div(ev, det), bu)
                                    bv = select(upd, wp.cw_div(ew, det), bv)
                    while rest != 0:
                        l = ctz(rest)
                        rest = rest & (rest - 1)
                        o = vec3(ox[l], oy[l], oz[l])
                        d = vec3(dx[l], dy[l], dz[l])
                        # tmax, not best: a tie in t goes to the lower triangle index
                        h, t, u, v = tri_fn(o, d, lkx[l], lky[l], lkz[l], lsx[l], lsy[l], lsz[l],
                                            a, b, c3, tmin, tmax[l])
                        if h:
                            if wp.static(ANY):
                                found[l] = 1
                                best[l] = real(-1.0)  # idle from now on
                                live = live & (wp.static(ALL) ^ (1 << l))
                                msk = msk & (wp.static(ALL) ^ (1 << l))
                            else:
                                if t <= best[l]:
                                    tri = order[k]
                                    if t < best[l] or (found[l] >= 0 and tri < found[l]):
                                        best[l] = t
                                        found[l] = tri
                                        if wp.static(SLOTS):
                                            slot[l] = k
                                        bu[l] = u
                                        bv[l] = v
                if wp.static(ANY):
                    if live == 0:
                        return found, best, bu, bv, slot
            # next: the top of the stack; its lanes that are still live (and, closest hit, the
            # entry is not beyond every lane's best hit)
            nxt = int(0)
            while sp > 0:
                sp -= 1
                msk = st_m[sp] & live
                if msk != 0:
                    if wp.static(ANY):
                        nxt = 1
                        break
                    if st_t[sp] <= hmax(best):
                        nxt = 1
                        break
            if nxt == 0:
                break
            ref = st_r[sp]
        return found, best, bu, bv, slot

    return wp.func(named(fn, f"rt_packet{L}_{'any' if any_hit else 'closest'}{'_o1' if one_origin else ''}{'_sl' if slots else ''}_{intersector}_{T.sfx}"))
