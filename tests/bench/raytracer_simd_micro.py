"""What SIMD Warp's CPU backend gives, measured (issue 15): one ray per thread, against primitives
that stay in cache, scalar code against the SoA vector form the wide BVH (``bvh_wide.py``) uses.

    .venv/bin/python tests/bench/raytracer_simd_micro.py [--reps 7] [--rays 262144]

1. Box test: one ray against 512 boxes, ``bvh.box_test`` (vec3 slab test, one box at a time)
   against 64 x 8 boxes held as SoA ``vector(length=8)`` (lo_x ... hi_z), the very arithmetic of
   the wide traversal (same t values per lane, same widened condition): the number of boxes hit
   per ray must be equal, and is asserted.
2. Packet box test (issue 15's finding): 8 rays (one packet per
   thread) against the same 64 x 8 boxes, each box broadcast against the rays as vectors over
   the 8 rays and the rays entering it taken as a bit mask: written in Warp's language (the mask
   built lane by lane, ``wp.min``/``wp.max``) against ``warp_common.simd``'s native lane
   operations (``lanes_le``, ``vmin``/``vmax``, ``hmin``). Hits asserted equal to the scalar
   test's.
3. Triangle test: one ray against 64 triangles, the scalar watertight test
   (``warp_common.triangle``, per-ray half hoisted as the traversals do) against 16 packets of 4
   (8 packets of 8) through ``bvh_wide.packet_test``: closest t and triangle per ray asserted identical.

Warp compiles a kernel with the host's CPU features (clang, -march=native here); clang
vectorises the component loops of fixed-length vector types (``vmulps``/``vminps`` on ymm for
length 8, xmm for 4: check with ``objdump -d`` on the kernel's .o in the Warp cache). Scalar
code is not vectorised across rays (one thread = one ray). Times are the launching thread's CPU
time (``time.thread_time``: a CPU launch runs on it), robust to other jobs on a shared machine.
Not a test: speed is never asserted.
(No ``from __future__ import annotations``: Warp reads the kernels' annotations.)
"""
import argparse
import functools
import statistics
import time

import numpy as np
import warp as wp

NB = 64  # 8-box groups (512 boxes); also 64 triangles (8 packets of P)
P = 8    # triangle packet lanes


@wp.func_native("return __builtin_popcount((unsigned)m);")
def popcount(m: int) -> int: ...


@functools.lru_cache(maxsize=None)
def packet_struct(T):
    """Up to P triangles' vertices a, b, c as nine SoA vectors, and their indices."""
    from rastray.impls.warp_raytracer._types import named

    vp = wp.types.vector(length=P, dtype=T.real)
    vpi = wp.types.vector(length=P, dtype=wp.int32)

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

    named(TriPacket, f"SimdMicroTriPacket{P}")
    return wp.struct(TriPacket)


def packet_ray(T):
    """packet_ray(o, d) -> (op, oq, oz, sp, sq, sz, sgn, kz): the per-ray half of the packet test.

    The scalar test (``warp_common.triangle.watertight_ray``) permutes the axes so that the ray
    runs along +z: kz = the largest |d| axis, (kx, ky) = (p, q) = (kz+1, kz+2) mod 3, swapped
    where d[kz] < 0. Selecting a packet's coordinates by a per-ray axis index costs a vector
    select each (9 per packet: measured slower than the scalar test), so the packet test is
    written once per kz (a static branch, taken the same way by every packet of a ray) on the
    unswapped axes p, q, and the swap becomes a sign: swapping kx and ky negates each edge
    function, ``a * b - c * d`` for ``c * d - a * b``, exactly (round to nearest is symmetric;
    Warp emits no FMA contraction here: one operation per C++ statement), except that an exact
    0 stays +0, and a packet with an edge function of 0 goes lane by lane through the scalar
    test anyway. ``op/oq/oz``: o[p], o[q], o[kz] splatted; ``sp, sq, sz`` = d[p]/d[kz],
    d[q]/d[kz], 1/d[kz] (the scalar test's sx, sy, sz, swapped with kx, ky); sgn = -1 where
    swapped."""
    from rastray.impls.warp_raytracer._types import named

    real, vec3 = T.real, T.vec3
    vp = wp.types.vector(length=P, dtype=T.real)

    def fn(o: vec3, d: vec3):
        ax = wp.abs(d[0])
        ay = wp.abs(d[1])
        az = wp.abs(d[2])
        kz = int(2)
        if ax > ay and ax > az:
            kz = 0
        elif ay > az:
            kz = 1
        p = kz + 1
        if p == 3:
            p = 0
        q = p + 1
        if q == 3:
            q = 0
        sgn = real(1.0)
        if d[kz] < real(0.0):
            sgn = real(-1.0)
        return vp(o[p]), vp(o[q]), vp(o[kz]), d[p] / d[kz], d[q] / d[kz], real(1.0) / d[kz], sgn, kz

    return wp.func(named(fn, "simd_micro_packet_ray"))


def packet_test(T, Packet, arithmetic_only: bool):
    """packet_test(pk, op, oq, oz, sp, sq, sz, sgn, kz, cnt, tmin, tmax) ->
    (hits, exact, t, ev, ew, det): the watertight test (``warp_common.triangle.watertight_pre``)
    on the first ``cnt`` triangles of packet ``pk`` at once, lane for lane the scalar test's
    arithmetic in its order (the per-ray arguments: :func:`packet_ray`). ``hits``: bit k set
    where lane k's triangle is hit with tmin < t <= tmax; then u = ev / det, v = ew / det.
    ``exact`` != 0 where an edge function is exactly 0 in some lane: the scalar test recomputes
    it in double (float32), so the caller tests the packet lane by lane with the scalar test
    (hits is then 0). ``arithmetic_only``: no lane decisions (hits = any t > 0)."""
    from rastray.impls.warp_raytracer._types import named

    real = T.real
    vp = wp.types.vector(length=P, dtype=T.real)
    INCL = True
    ONLY = arithmetic_only

    def core(ap0: vp, aq0: vp, az0: vp, bp0: vp, bq0: vp, bz0: vp, cp0: vp, cq0: vp, cz0: vp,
             op: vp, oq: vp, oz: vp, sp: real, sq: real, sz: real, sgn: real, cnt: int, tmin: real,
             tmax: real):
        ap = ap0 - op
        aq = aq0 - oq
        az = az0 - oz
        bp = bp0 - op
        bq = bq0 - oq
        bz = bz0 - oz
        cp = cp0 - op
        cq = cq0 - oq
        cz = cz0 - oz
        au = ap - sp * az
        aw = aq - sq * az
        bu = bp - sp * bz
        bw = bq - sq * bz
        cu = cp - sp * cz
        cw = cq - sq * cz
        eu = sgn * (wp.cw_mul(cu, bw) - wp.cw_mul(cw, bu))
        ev = sgn * (wp.cw_mul(au, cw) - wp.cw_mul(aw, cu))
        ew = sgn * (wp.cw_mul(bu, aw) - wp.cw_mul(bw, au))
        det = eu + ev + ew
        num = wp.cw_mul(eu, sz * az) + wp.cw_mul(ev, sz * bz) + wp.cw_mul(ew, sz * cz)
        emin = wp.min(wp.min(eu, ev), ew)
        emax = wp.max(wp.max(eu, ev), ew)
        t = wp.cw_div(num, det)  # lanes with det == 0 are masked out below
        # "signs agree" (not (some e < 0 and some e > 0)) is emin >= 0 or emax <= 0; the lane
        # conditions as 0/1 ints combined with | and &, not ``and``/``or`` (which Warp emits as
        # branches: 5 per lane, unpredictable)
        hits = int(0)
        exact = int(0)
        if wp.static(ONLY):  # the arithmetic alone, the lanes' t summed: what vectorises
            return int(wp.max(t) > real(0.0)), 0, t, ev, ew, det
        for k in range(wp.static(P)):
            inside = wp.where(t[k] < tmax, 1, 0)
            if wp.static(INCL):
                inside = wp.where(t[k] <= tmax, 1, 0)
            ok = (wp.where(emin[k] >= real(0.0), 1, 0) | wp.where(emax[k] <= real(0.0), 1, 0)) \
                & wp.where(det[k] != real(0.0), 1, 0) & wp.where(t[k] > tmin, 1, 0) & inside
            hits = hits | (ok << k)
            z = wp.where(eu[k] == real(0.0), 1, 0) | wp.where(ev[k] == real(0.0), 1, 0) \
                | wp.where(ew[k] == real(0.0), 1, 0)
            exact = exact | (z << k)
        lanes = (1 << cnt) - 1
        hits = hits & lanes
        exact = exact & lanes
        if exact != 0:
            hits = 0
        return hits, exact, t, ev, ew, det

    core = wp.func(named(core, f"simd_micro_packet_core_{int(ONLY)}"))

    def fn(pk: Packet, op: vp, oq: vp, oz: vp, sp: real, sq: real, sz: real, sgn: real, kz: int,
           cnt: int, tmin: real, tmax: real):
        # (p, q, kz) = (x, y, z), (y, z, x) or (z, x, y): one static copy of the test each
        if kz == 2:
            return core(pk.ax, pk.ay, pk.az, pk.bx, pk.by, pk.bz, pk.cx, pk.cy, pk.cz,
                        op, oq, oz, sp, sq, sz, sgn, cnt, tmin, tmax)
        if kz == 0:
            return core(pk.ay, pk.az, pk.ax, pk.by, pk.bz, pk.bx, pk.cy, pk.cz, pk.cx,
                        op, oq, oz, sp, sq, sz, sgn, cnt, tmin, tmax)
        return core(pk.az, pk.ax, pk.ay, pk.bz, pk.bx, pk.by, pk.cz, pk.cx, pk.cy,
                    op, oq, oz, sp, sq, sz, sgn, cnt, tmin, tmax)

    return wp.func(named(fn, f"simd_micro_packet_test_{int(ONLY)}"))



def kernels():
    from rastray.impls.warp_raytracer import bvh, bvh_wide
    from rastray.impls.warp_raytracer._types import F32, NO_ADJOINT, named
    from rastray.impls.warp_common.triangle import watertight_pre, watertight_ray

    vw, _ = bvh_wide.vec_types(F32)
    vp = wp.types.vector(length=P, dtype=wp.float32)
    Packet = packet_struct(F32)
    box = bvh.box_test(F32)
    sinv = bvh.safe_inverse(F32)
    setup, tri = watertight_ray(F32), watertight_pre(F32)
    ptest = packet_test(F32, Packet, False)
    parith = packet_test(F32, Packet, True)
    pray = packet_ray(F32)
    widen = 1.0 + 2.0 * (3.0 * F32.eps / 2.0) / (1.0 - 3.0 * F32.eps / 2.0)

    def ray(tid: int):
        o = wp.vec3f(0.1, -0.2, -5.0)
        d = wp.normalize(wp.vec3f(float(tid % 512) / 512.0 - 0.5, float(tid / 512) / 512.0 - 0.5, 1.0))
        return o, d

    ray = wp.func(named(ray, "simd_micro_ray"))

    def box_scalar(lo: wp.array(dtype=wp.vec3f), hi: wp.array(dtype=wp.vec3f), out: wp.array(dtype=wp.int32)):
        tid = wp.tid()
        o, d = ray(tid)
        inv = sinv(d)
        n = int(0)
        for i in range(lo.shape[0]):
            h, tn = box(lo[i], hi[i], o, inv, 0.0, 1.0e30)
            if h:
                n += 1
        out[tid] = n

    def box_wide(lx: wp.array(dtype=vw), ly: wp.array(dtype=vw), lz: wp.array(dtype=vw),
                 hx: wp.array(dtype=vw), hy: wp.array(dtype=vw), hz: wp.array(dtype=vw),
                 out: wp.array(dtype=wp.int32)):
        tid = wp.tid()
        o, d = ray(tid)
        inv = sinv(d)
        ox = vw(o[0])
        oy = vw(o[1])
        oz = vw(o[2])
        ix = vw(inv[0])
        iy = vw(inv[1])
        iz = vw(inv[2])
        n = int(0)
        for i in range(lx.shape[0]):  # bvh_wide.traverse's node test
            t0x = wp.cw_mul(lx[i] - ox, ix)
            t1x = wp.cw_mul(hx[i] - ox, ix)
            t0y = wp.cw_mul(ly[i] - oy, iy)
            t1y = wp.cw_mul(hy[i] - oy, iy)
            t0z = wp.cw_mul(lz[i] - oz, iz)
            t1z = wp.cw_mul(hz[i] - oz, iz)
            tn = wp.max(wp.max(wp.min(t0x, t1x), wp.min(t0y, t1y)), wp.min(t0z, t1z))
            tf = wp.min(wp.min(wp.max(t0x, t1x), wp.max(t0y, t1y)), wp.max(t0z, t1z)) * float(widen)
            lo_ = wp.max(tn, vw(0.0))
            hi_ = wp.min(tf, vw(1.0e30))
            for k in range(8):
                n += wp.where(lo_[k] <= hi_[k], 1, 0)
        out[tid] = n

    def tri_scalar(a: wp.array(dtype=wp.vec3f), b: wp.array(dtype=wp.vec3f), c: wp.array(dtype=wp.vec3f),
                   out_t: wp.array(dtype=wp.float32), out_i: wp.array(dtype=wp.int32)):
        tid = wp.tid()
        o, d = ray(tid)
        kx, ky, kz, sx, sy, sz = setup(d)
        best = float(1.0e30)
        found = int(-1)
        for i in range(a.shape[0]):
            h, t, u, v = tri(o, kx, ky, kz, sx, sy, sz, a[i], b[i], c[i], 0.0, best)
            if h:
                best = t
                found = i
        out_t[tid] = best
        out_i[tid] = found

    def tri_packet(pks: wp.array(dtype=Packet), out_t: wp.array(dtype=wp.float32), out_i: wp.array(dtype=wp.int32)):
        tid = wp.tid()
        o, d = ray(tid)
        kx, ky, kz, sx, sy, sz = setup(d)
        op, oq, oz, sp, sq, sz2, sgn, pkz = pray(o, d)
        best = float(1.0e30)
        found = int(-1)
        for i in range(pks.shape[0]):
            pk = pks[i]
            hits, exact, t, ev, ew, det = ptest(pk, op, oq, oz, sp, sq, sz2, sgn, pkz, P, 0.0, best)
            if exact != 0:  # an edge function exactly 0: lane by lane, as bvh_wide.traverse does
                for k in range(P):
                    h, tk, u, v = tri(o, kx, ky, kz, sx, sy, sz, wp.vec3f(pk.ax[k], pk.ay[k], pk.az[k]),
                                      wp.vec3f(pk.bx[k], pk.by[k], pk.bz[k]),
                                      wp.vec3f(pk.cx[k], pk.cy[k], pk.cz[k]), 0.0, best)
                    if h:
                        best = tk
                        found = pk.tri[k]
            for k in range(P):
                if (hits >> k) & 1:
                    if t[k] < best:
                        best = t[k]
                        found = pk.tri[k]
        out_t[tid] = best
        out_i[tid] = found

    def tri_arith(pks: wp.array(dtype=Packet), out_t: wp.array(dtype=wp.float32), out_i: wp.array(dtype=wp.int32)):
        tid = wp.tid()
        o, d = ray(tid)
        op, oq, oz, sp, sq, sz2, sgn, pkz = pray(o, d)
        n = int(0)
        for i in range(pks.shape[0]):
            hits, exact, t, ev, ew, det = parith(pks[i], op, oq, oz, sp, sq, sz2, sgn, pkz, P, 0.0, 1.0e30)
            n += hits
        out_i[tid] = n

    from rastray.impls.warp_common import simd
    vmin, vmax, lanes_le, _lt, _eq, hmin, _hmax = simd.ops(wp.float32)

    def packet_rays(t: int):
        """The 8 rays of packet t (rays 8t ... 8t+7 of ``ray``) as vectors over the lanes."""
        ox = vp()
        oy = vp()
        oz = vp()
        ix = vp()
        iy = vp()
        iz = vp()
        for l in range(8):
            o, d = ray(t * 8 + l)
            inv = sinv(d)
            ox[l] = o[0]
            oy[l] = o[1]
            oz[l] = o[2]
            ix[l] = inv[0]
            iy[l] = inv[1]
            iz[l] = inv[2]
        return ox, oy, oz, ix, iy, iz

    packet_rays = wp.func(named(packet_rays, "simd_micro_packet_rays"))

    def pbox_warp(lx: wp.array(dtype=vw), ly: wp.array(dtype=vw), lz: wp.array(dtype=vw),
                  hx: wp.array(dtype=vw), hy: wp.array(dtype=vw), hz: wp.array(dtype=vw),
                  out: wp.array(dtype=wp.int32)):
        t = wp.tid()
        ox, oy, oz, ix, iy, iz = packet_rays(t)
        n = int(0)
        for i in range(lx.shape[0]):
            bx0 = lx[i]
            by0 = ly[i]
            bz0 = lz[i]
            bx1 = hx[i]
            by1 = hy[i]
            bz1 = hz[i]
            for c in range(8):
                t0x = wp.cw_mul(vp(bx0[c]) - ox, ix)
                t1x = wp.cw_mul(vp(bx1[c]) - ox, ix)
                t0y = wp.cw_mul(vp(by0[c]) - oy, iy)
                t1y = wp.cw_mul(vp(by1[c]) - oy, iy)
                t0z = wp.cw_mul(vp(bz0[c]) - oz, iz)
                t1z = wp.cw_mul(vp(bz1[c]) - oz, iz)
                tn = wp.max(wp.max(wp.min(t0x, t1x), wp.min(t0y, t1y)), wp.min(t0z, t1z))
                tf = wp.min(wp.min(wp.max(t0x, t1x), wp.max(t0y, t1y)), wp.max(t0z, t1z)) * float(widen)
                lo_ = wp.max(tn, vp(0.0))
                hi_ = wp.min(tf, vp(1.0e30))
                m = int(0)
                for l in range(8):
                    m = m | wp.where(lo_[l] <= hi_[l], 1 << l, 0)
                n += popcount(m)
        out[t] = n

    def pbox_native(lx: wp.array(dtype=vw), ly: wp.array(dtype=vw), lz: wp.array(dtype=vw),
                    hx: wp.array(dtype=vw), hy: wp.array(dtype=vw), hz: wp.array(dtype=vw),
                    out: wp.array(dtype=wp.int32)):
        t = wp.tid()
        ox, oy, oz, ix, iy, iz = packet_rays(t)
        n = int(0)
        for i in range(lx.shape[0]):
            bx0 = lx[i]
            by0 = ly[i]
            bz0 = lz[i]
            bx1 = hx[i]
            by1 = hy[i]
            bz1 = hz[i]
            for c in range(8):
                t0x = wp.cw_mul(vp(bx0[c]) - ox, ix)
                t1x = wp.cw_mul(vp(bx1[c]) - ox, ix)
                t0y = wp.cw_mul(vp(by0[c]) - oy, iy)
                t1y = wp.cw_mul(vp(by1[c]) - oy, iy)
                t0z = wp.cw_mul(vp(bz0[c]) - oz, iz)
                t1z = wp.cw_mul(vp(bz1[c]) - oz, iz)
                tn = vmax(vmax(vmin(t0x, t1x), vmin(t0y, t1y)), vmin(t0z, t1z))
                tf = vmin(vmin(vmax(t0x, t1x), vmax(t0y, t1y)), vmax(t0z, t1z)) * float(widen)
                lo_ = vmax(tn, vp(0.0))
                n += popcount(lanes_le(lo_, vmin(tf, vp(1.0e30))))
        out[t] = n

    out = {}
    for f in (box_scalar, box_wide, tri_scalar, tri_packet, tri_arith, pbox_warp, pbox_native):
        named(f, f"simd_micro_{f.__name__}")
        out[f.__name__.replace("simd_micro_", "")] = wp.kernel(f, module="unique", module_options=NO_ADJOINT)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--rays", type=int, default=512 * 512)
    args = ap.parse_args(argv)
    from rastray.impls.warp_raytracer import bvh_wide
    from rastray.impls.warp_raytracer._types import F32, init

    init()
    dev = "cpu"
    N = args.rays
    rng = np.random.default_rng(0)
    k = kernels()
    arr = lambda x, t: wp.array(np.ascontiguousarray(x), dtype=t, device=dev)  # noqa: E731
    vw, _ = bvh_wide.vec_types(F32)

    c = rng.uniform(-1, 1, (NB * 8, 3)).astype(np.float32)
    c[:, 2] += 2
    lo, hi = c - 0.3, c + 0.3
    n_s, n_w = (wp.zeros(N, dtype=wp.int32, device=dev) for _ in range(2))
    soa = [arr(x[:, j].reshape(NB, 8), vw) for x in (lo, hi) for j in range(3)]
    # triangles: small, in front of the camera; packets of P consecutive triangles
    nt = NB
    tv = (rng.uniform(-0.8, 0.8, (nt, 1, 3)) + rng.normal(0, 0.25, (nt, 3, 3))).astype(np.float32)
    tv[..., 2] += 1.0
    PK = packet_struct(F32)
    pk = np.zeros(nt // P, dtype=PK.numpy_dtype())
    g = tv.reshape(nt // P, P, 3, 3)
    for vi, vn in enumerate("abc"):
        for ci, cn in enumerate("xyz"):
            pk[vn + cn] = g[:, :, vi, ci]
    pk["tri"] = np.arange(nt).reshape(-1, P)
    t_s, t_p = (wp.zeros(N, dtype=wp.float32, device=dev) for _ in range(2))
    i_s, i_p = (wp.zeros(N, dtype=wp.int32, device=dev) for _ in range(2))
    runs = {
        "box scalar (vec3)": (k["box_scalar"], [arr(lo, wp.vec3f), arr(hi, wp.vec3f), n_s], NB * 8),
        "box SoA vec8": (k["box_wide"], soa + [n_w], NB * 8),
        "watertight scalar": (k["tri_scalar"], [arr(tv[:, 0], wp.vec3f), arr(tv[:, 1], wp.vec3f),
                                                arr(tv[:, 2], wp.vec3f), t_s, i_s], nt),
        f"watertight packet of {P}": (k["tri_packet"], [wp.array(pk, dtype=PK, device=dev), t_p, i_p], nt),
        f"  its arithmetic alone": (k["tri_arith"], [wp.array(pk, dtype=PK, device=dev), t_p,
                                                      wp.zeros(N, dtype=wp.int32, device=dev)], nt),
    }
    n_pw, n_pn = (wp.zeros(N // 8, dtype=wp.int32, device=dev) for _ in range(2))
    runs["packet box, Warp lanes"] = (k["pbox_warp"], soa + [n_pw], NB * 8)
    runs["packet box, simd ops"] = (k["pbox_native"], soa + [n_pn], NB * 8)
    dims = {name: (N // 8 if name.startswith("packet") else N) for name in runs}
    ts = {name: [] for name in runs}
    for name, (kern, inputs, _) in runs.items():  # compile / warm up
        wp.launch(kern, dim=dims[name], inputs=inputs, device=dev)
    for _ in range(args.reps):
        for name, (kern, inputs, _) in runs.items():
            t0 = time.thread_time()  # CPU time of this thread: a CPU launch runs on it
            wp.launch(kern, dim=dims[name], inputs=inputs, device=dev)
            wp.synchronize_device(dev)
            ts[name].append(time.thread_time() - t0)
    assert np.array_equal(n_s.numpy(), n_w.numpy()), "box tests disagree"
    assert n_s.numpy().mean() > 1, "boxes: non-trivial data"
    per_packet = n_s.numpy()[: N // 8 * 8].reshape(-1, 8).sum(1)
    assert np.array_equal(n_pw.numpy(), per_packet) and np.array_equal(n_pn.numpy(), per_packet), \
        "packet box tests disagree with the scalar one"
    assert np.array_equal(i_s.numpy(), i_p.numpy()) and np.array_equal(t_s.numpy(), t_p.numpy()), \
        "triangle tests disagree"
    assert 0.05 < (i_s.numpy() >= 0).mean() < 0.95, "triangles: non-trivial data"
    print(f"# warp {wp.__version__}, {N} rays, one thread, {args.reps} reps; ns per primitive test "
          f"(min / median); boxes hit per ray {n_s.numpy().mean():.1f}, rays hitting a triangle "
          f"{(i_s.numpy() >= 0).mean():.2f}")
    per = {}
    for name, (_, _, count) in runs.items():
        per[name] = [1e9 * x / N / count for x in (min(ts[name]), statistics.median(ts[name]))]
        print(f"{name:<24} {per[name][0]:6.2f} / {per[name][1]:6.2f} ns")
    b = per["box scalar (vec3)"][0] / per["box SoA vec8"][0]
    t = per["watertight scalar"][0] / per[f"watertight packet of {P}"][0]
    a = per["watertight scalar"][0] / per["  its arithmetic alone"][0]
    print(f"SoA vec8 box test {b:.2f}x the scalar one; packet watertight test {t:.2f}x, its arithmetic"
          f" alone {a:.2f}x (min times)")
    pw, pn = per["packet box, Warp lanes"][0], per["packet box, simd ops"][0]
    print(f"packet box test (per ray and box): Warp lanes {pw:.2f} ns, simd ops {pn:.2f} ns ({pw / pn:.1f}x);"
          f" per node of 8 boxes and packet of 8 rays: {64 * pw:.0f} vs {64 * pn:.0f} ns")


if __name__ == "__main__":
    main()
