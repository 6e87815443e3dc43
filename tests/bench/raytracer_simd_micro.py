"""What SIMD Warp's CPU backend gives, measured (issue 15): one ray per thread, against primitives
that stay in cache, scalar code against the SoA vector form the wide BVH (``bvh_wide.py``) uses.

    .venv/bin/python tests/bench/raytracer_simd_micro.py [--reps 7] [--rays 262144]

1. Box test: one ray against 512 boxes, ``bvh.box_test`` (vec3 slab test, one box at a time)
   against 64 x 8 boxes held as SoA ``vector(length=8)`` (lo_x ... hi_z), the very arithmetic of
   the wide traversal (same t values per lane, same widened condition): the number of boxes hit
   per ray must be equal, and is asserted.
2. Triangle test: one ray against 64 triangles, the scalar watertight test
   (``warp_common.triangle``, per-ray half hoisted as the traversals do) against 16 packets of 4
   (8 packets of 8) through ``bvh_wide.packet_test``: closest t and triangle per ray asserted identical.

Warp compiles a kernel with the host's CPU features (clang, -march=native here); clang
vectorises the component loops of fixed-length vector types (``vmulps``/``vminps`` on ymm for
length 8, xmm for 4: check with ``objdump -d`` on the kernel's .o in the Warp cache). Scalar
code is not vectorised across rays (one thread = one ray). Not a test: speed is never asserted.
(No ``from __future__ import annotations``: Warp reads the kernels' annotations.)
"""
import argparse
import statistics
import time

import numpy as np
import warp as wp

NB = 64  # 8-box groups (512 boxes); also 64 triangles (packets of bvh_wide.PACKET)


def kernels():
    from rastray.impls.warp_raytracer import bvh, bvh_wide
    from rastray.impls.warp_raytracer._types import F32, NO_ADJOINT, named
    from rastray.impls.warp_common.triangle import watertight_pre, watertight_ray

    vw, _, vp, _ = bvh_wide.vec_types(F32)
    Packet = bvh_wide.packet_struct(F32)
    box = bvh.box_test(F32)
    sinv = bvh.safe_inverse(F32)
    setup, tri = watertight_ray(F32), watertight_pre(F32)
    ptest = bvh_wide.packet_test(F32, inclusive=True)
    pray = bvh_wide.packet_ray(F32)
    widen = 1.0 + 2.0 * (3.0 * F32.eps / 2.0) / (1.0 - 3.0 * F32.eps / 2.0)
    P = bvh_wide.PACKET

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

    out = {}
    for f in (box_scalar, box_wide, tri_scalar, tri_packet):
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
    vw, _, _, _ = bvh_wide.vec_types(F32)

    c = rng.uniform(-1, 1, (NB * 8, 3)).astype(np.float32)
    c[:, 2] += 2
    lo, hi = c - 0.3, c + 0.3
    n_s, n_w = (wp.zeros(N, dtype=wp.int32, device=dev) for _ in range(2))
    soa = [arr(x[:, j].reshape(NB, 8), vw) for x in (lo, hi) for j in range(3)]
    # triangles: small, in front of the camera; packets of 4 consecutive triangles
    nt = NB
    tv = (rng.uniform(-0.8, 0.8, (nt, 1, 3)) + rng.normal(0, 0.25, (nt, 3, 3))).astype(np.float32)
    tv[..., 2] += 1.0
    pk = np.zeros(nt // bvh_wide.PACKET, dtype=bvh_wide.packet_struct(F32).numpy_dtype())
    g = tv.reshape(nt // bvh_wide.PACKET, bvh_wide.PACKET, 3, 3)
    for vi, vn in enumerate("abc"):
        for ci, cn in enumerate("xyz"):
            pk[vn + cn] = g[:, :, vi, ci]
    pk["tri"] = np.arange(nt).reshape(-1, bvh_wide.PACKET)
    t_s, t_p = (wp.zeros(N, dtype=wp.float32, device=dev) for _ in range(2))
    i_s, i_p = (wp.zeros(N, dtype=wp.int32, device=dev) for _ in range(2))
    runs = {
        "box scalar (vec3)": (k["box_scalar"], [arr(lo, wp.vec3f), arr(hi, wp.vec3f), n_s], NB * 8),
        "box SoA vec8": (k["box_wide"], soa + [n_w], NB * 8),
        "watertight scalar": (k["tri_scalar"], [arr(tv[:, 0], wp.vec3f), arr(tv[:, 1], wp.vec3f),
                                                arr(tv[:, 2], wp.vec3f), t_s, i_s], nt),
        f"watertight packet of {bvh_wide.PACKET}": (k["tri_packet"], [wp.array(pk, dtype=bvh_wide.packet_struct(F32), device=dev), t_p, i_p], nt),
    }
    ts = {name: [] for name in runs}
    for name, (kern, inputs, _) in runs.items():  # compile / warm up
        wp.launch(kern, dim=N, inputs=inputs, device=dev)
    for _ in range(args.reps):
        for name, (kern, inputs, _) in runs.items():
            t0 = time.perf_counter()
            wp.launch(kern, dim=N, inputs=inputs, device=dev)
            wp.synchronize_device(dev)
            ts[name].append(time.perf_counter() - t0)
    assert np.array_equal(n_s.numpy(), n_w.numpy()), "box tests disagree"
    assert n_s.numpy().mean() > 1, "boxes: non-trivial data"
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
    t = per["watertight scalar"][0] / per[f"watertight packet of {bvh_wide.PACKET}"][0]
    print(f"SoA vec8 box test {b:.2f}x the scalar one; packet watertight test {t:.2f}x (min times)")


if __name__ == "__main__":
    main()
