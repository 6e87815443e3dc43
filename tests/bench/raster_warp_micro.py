"""What Warp's CPU backend can and cannot do, measured (issue 14): the costs the rasterizer's
pipeline is built around.

    python tests/bench/raster_warp_micro.py [--reps 9]

* a launch: ``wp.launch`` (argument packing, with the GIL) vs a recorded command replayed;
* a stage barrier: ``ThreadPoolExecutor.map`` over four empty jobs;
* per kernel thread: an empty body, a float64 multiply-add chain, a float64 division chain;
* two threads vs one: a latency-bound (one multiply-add chain), a throughput-bound (eight
  independent chains) and a memory-bound kernel split in two launches on a pool (one CPU launch
  runs on one thread; native calls release the GIL). Two vCPUs that are one core's hyper-
  threads scale the first, not the second;
* kernel-thread entry: a pixel per thread vs a span of pixels per thread, with the shading
  kernel's struct arguments;
* the raster kernel's cost per triangle on grids of 2-, 8- and 32-pixel triangles.
Medians of ``--reps``; on a shared machine quote the ratios.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from concurrent.futures import ThreadPoolExecutor

os.environ.setdefault("WARP_QUIET", "1")

import warp as wp  # noqa: E402


@wp.kernel(enable_backward=False)
def k_empty(out: wp.array(dtype=wp.float32)):
    tid = wp.tid()
    if tid < 0:
        out[0] = 1.0


@wp.kernel(enable_backward=False)
def k_fma(out: wp.array(dtype=wp.float64), start: int, n: int):
    tid = start + wp.tid()
    x = wp.float64(tid) * wp.float64(1.0e-6)
    for i in range(n):
        x = x * wp.float64(0.999999) + wp.float64(1.0e-7)
    out[tid] = x


vec8d = wp.types.vector(length=8, dtype=wp.float64)


@wp.kernel(enable_backward=False)
def k_fma8(out: wp.array(dtype=wp.float64), start: int, n: int):
    # eight independent chains: throughput-bound (the core's FMA ports), not latency-bound
    tid = start + wp.tid()
    x = vec8d()
    for j in range(8):
        x[j] = wp.float64(tid + j) * wp.float64(1.0e-6)
    for i in range(n):
        for j in range(8):
            x[j] = x[j] * wp.float64(0.999999) + wp.float64(1.0e-7)
    out[tid] = x[0] + x[7]


@wp.kernel(enable_backward=False)
def k_div(out: wp.array(dtype=wp.float64), start: int, n: int):
    tid = start + wp.tid()
    x = wp.float64(tid) * wp.float64(1.0e-6) + wp.float64(1.0)
    for i in range(n):
        x = wp.float64(1.0) + wp.float64(1.0) / x
    out[tid] = x


@wp.kernel(enable_backward=False)
def k_copy(src: wp.array(dtype=wp.float32), dst: wp.array(dtype=wp.float32), start: int):
    tid = start + wp.tid()
    dst[tid] = src[tid] * 2.0


@wp.struct
class Tables:
    """Shading-sized struct arguments (the shade kernel passes five structs of 4-13 arrays)."""
    pos: wp.array(dtype=wp.vec3)
    nrm: wp.array(dtype=wp.vec3)
    tri: wp.array(dtype=wp.vec3i)
    shape: wp.array(dtype=wp.int32)
    kind: wp.array(dtype=wp.int32)
    albedo: wp.array(dtype=wp.vec3)
    a6: wp.array(dtype=wp.vec3)
    a7: wp.array(dtype=wp.vec3)
    a8: wp.array(dtype=wp.int32)
    a9: wp.array(dtype=wp.int32)
    a10: wp.array(dtype=wp.int32)
    a11: wp.array(dtype=wp.vec3)
    a12: wp.array(dtype=wp.int32)


@wp.func
def shade_px(g: Tables, tb: wp.array(dtype=wp.int32), bb: wp.array(dtype=wp.vec2), pix: int,
             rgb: wp.array(dtype=wp.vec3), nout: wp.array(dtype=wp.vec3), prim: wp.array(dtype=wp.int32)):
    t = tb[pix]
    if t < 0:
        rgb[pix] = wp.vec3(0.0)
        nout[pix] = wp.vec3(0.0)
        prim[pix] = -1
        return
    b = bb[pix]
    iv = g.tri[t]
    w0 = 1.0 - b[0] - b[1]
    n = wp.normalize(w0 * g.nrm[iv[0]] + b[0] * g.nrm[iv[1]] + b[1] * g.nrm[iv[2]])
    p = w0 * g.pos[iv[0]] + b[0] * g.pos[iv[1]] + b[1] * g.pos[iv[2]]
    s = g.shape[t]
    rgb[pix] = g.albedo[s] * wp.max(wp.dot(n, wp.normalize(wp.vec3(1.0, 2.0, 3.0) - p)), 0.0)
    nout[pix] = n
    prim[pix] = t


@wp.kernel(enable_backward=False)
def k_shade_pixel(g: Tables, h: Tables, tb: wp.array(dtype=wp.int32), bb: wp.array(dtype=wp.vec2),
                  rgb: wp.array(dtype=wp.vec3), nout: wp.array(dtype=wp.vec3), prim: wp.array(dtype=wp.int32)):
    shade_px(g, tb, bb, wp.tid(), rgb, nout, prim)


@wp.kernel(enable_backward=False)
def k_shade_span(g: Tables, h: Tables, tb: wp.array(dtype=wp.int32), bb: wp.array(dtype=wp.vec2),
                 rgb: wp.array(dtype=wp.vec3), nout: wp.array(dtype=wp.vec3), prim: wp.array(dtype=wp.int32),
                 span: int, n: int):
    p0 = wp.tid() * span
    for pix in range(p0, wp.min(p0 + span, n)):
        shade_px(g, tb, bb, pix, rgb, nout, prim)


@wp.kernel(enable_backward=False)
def k_copy_span(src: wp.array(dtype=wp.float32), dst: wp.array(dtype=wp.float32), span: int):
    p0 = wp.tid() * span
    for i in range(p0, p0 + span):
        dst[i] = src[i] * 2.0


def thread_entry(R):
    """A pixel per kernel thread vs a span of pixels per thread (thread CPU time)."""
    import numpy as np

    rng = np.random.default_rng(1)
    N = 1 << 18
    T = 1000

    def tables():
        g = Tables()
        for name, var in Tables.vars.items():
            dt = var.type.dtype
            n = T if name in ("tri", "shape") else 3 * T
            if dt == wp.vec3i:
                setattr(g, name, wp.array(rng.integers(0, 3 * T, (n, 3)).astype(np.int32), dtype=dt))
            elif dt == wp.int32:
                setattr(g, name, wp.array(rng.integers(0, 4, n).astype(np.int32), dtype=dt))
            else:
                setattr(g, name, wp.array(rng.random((n, 3)).astype(np.float32), dtype=dt))
        return g

    g, h = tables(), tables()
    tb = wp.array(np.where(rng.random(N) < 0.8, rng.integers(0, T, N), -1).astype(np.int32), dtype=wp.int32)
    bb = wp.array((rng.random((N, 2)) * 0.5).astype(np.float32), dtype=wp.vec2)
    out = [wp.zeros(N, dtype=wp.vec3), wp.zeros(N, dtype=wp.vec3), wp.zeros(N, dtype=wp.int32)]

    def cpu(cmd):
        cmd.launch()
        ts = []
        for _ in range(R):
            t = time.thread_time()
            cmd.launch()
            ts.append(time.thread_time() - t)
        return statistics.median(ts) / N * 1e9

    one = cpu(wp.launch(k_shade_pixel, dim=N, inputs=[g, h, tb, bb, *out], record_cmd=True))
    row = "shading-like kernel (two structs of 13 arrays, 80% covered): a pixel per thread " \
          f"{one:.2f} ns a pixel"
    for span in (8, 64, 512):
        t = cpu(wp.launch(k_shade_span, dim=N // span, inputs=[g, h, tb, bb, *out, span, N], record_cmd=True))
        row += f", a span of {span} {t:.2f}"
    print(row)
    src, dst = wp.zeros(N, dtype=wp.float32), wp.zeros(N, dtype=wp.float32)
    one = cpu(wp.launch(k_copy, dim=N, inputs=[src, dst, 0], record_cmd=True))
    sp = cpu(wp.launch(k_copy_span, dim=N // 64, inputs=[src, dst, 64], record_cmd=True))
    print(f"trivial kernel (dst = 2 src): a pixel per thread {one:.2f} ns, a span of 64 {sp:.2f} ns "
          "(the thread loop is vectorised across threads; the span loop's stores may alias, so not)")


def triangle_cost(R):
    """The raster kernel on a 512^2 grid of quads of cell x cell pixels (two triangles each):
    thread CPU time per triangle, clear excluded."""
    import numpy as np

    from rastray.impls.warp_rasterizer.raster import RasterTarget, bin_kernel, raster_kernel

    W = H = 512
    for cell in (2, 4, 8):
        n = W // cell
        xs = np.arange(n + 1) * cell + 0.37  # no vertex on a pixel centre
        X, Y = np.meshgrid(xs, xs)
        P = np.stack([X.ravel() / W * 2 - 1, 1 - Y.ravel() / H * 2, np.full(X.size, 0.5),
                      np.ones(X.size)], 1).astype(np.float32)
        i = (np.arange(n)[:, None] * (n + 1) + np.arange(n)[None, :]).ravel()
        T = np.concatenate([np.stack([i, i + 1, i + n + 1], 1), np.stack([i + 1, i + n + 2, i + n + 1], 1)])
        tgt = RasterTarget(W, H, np.array([[0.5, 0.5]]))
        kern = raster_kernel(0, False, 8, True, False, False)
        clip, tri = wp.array(P, dtype=wp.vec4), wp.array(T.astype(np.int32), dtype=wp.vec3i)
        rows, stats = wp.empty(len(T), dtype=wp.vec4i), wp.zeros(4, dtype=wp.int32)
        world = wp.zeros(len(P), dtype=wp.vec3)
        wp.launch(bin_kernel(True, False), dim=len(T), inputs=[
            clip, tri, wp.zeros(len(T), dtype=wp.int32), -2, W, H, 0, 0, W - 1, H - 1, world,
            wp.zeros(1, dtype=wp.int32), wp.vec3(), 0, wp.vec3(), 1, 0, rows])

        def cpu(fn):
            fn()
            ts = []
            for _ in range(R):
                t = time.thread_time()
                fn()
                ts.append(time.thread_time() - t)
            return statistics.median(ts)

        clear = cpu(lambda: tgt.clear(0, H))
        both = cpu(lambda: (tgt.clear(0, H), tgt.raster(kern, clip, tri, rows, world, 0, H, near=0.1,
                                                         far=100.0, stats=stats, band=0)))
        print(f"raster, {len(T)} triangles of {cell * cell // 2} pixels: "
              f"{(both - clear) / len(T) * 1e9:.0f} ns a triangle")


def med(fn, reps):
    fn()
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=9)
    a = ap.parse_args(argv)
    from rastray.impls.warp_common import init

    init()
    R = a.reps
    small = wp.zeros(1, dtype=wp.float32)
    n_launch = 200
    t = med(lambda: [wp.launch(k_empty, dim=1, inputs=[small]) for _ in range(n_launch)], R) / n_launch
    cmd = wp.launch(k_empty, dim=1, inputs=[small], record_cmd=True)
    t2 = med(lambda: [cmd.launch() for _ in range(n_launch)], R) / n_launch
    print(f"launch, dim 1: wp.launch {t * 1e6:.1f} us, recorded replay {t2 * 1e6:.1f} us")
    pool = ThreadPoolExecutor(2)
    tb = med(lambda: list(pool.map(lambda _: None, range(4))), R * 10)
    print(f"stage barrier (pool.map over 4 empty jobs): {tb * 1e6:.0f} us")
    N = 1 << 20
    big = wp.zeros(N, dtype=wp.float64)
    te = med(lambda: wp.launch(k_empty, dim=N, inputs=[small]), R) / N
    steps = 64
    tf = med(lambda: wp.launch(k_fma, dim=N // 16, inputs=[big, 0, steps]), R) / (N // 16 * steps)
    td = med(lambda: wp.launch(k_div, dim=N // 16, inputs=[big, 0, steps]), R) / (N // 16 * steps)
    print(f"per kernel thread: empty {te * 1e9:.2f} ns; per dependent float64 op: multiply-add "
          f"{tf * 1e9:.2f} ns, division {td * 1e9:.2f} ns")
    M = N // 4

    def split(kernel, inputs_of, n, parts):
        step = n // parts
        cmds = [wp.launch(kernel, dim=step, inputs=inputs_of(i * step), record_cmd=True) for i in range(parts)]
        if parts == 1:
            return lambda: cmds[0].launch()
        return lambda: list(pool.map(lambda c: c.launch(), cmds))

    one = med(split(k_fma, lambda s: [big, s, steps], M, 1), R)
    two = med(split(k_fma, lambda s: [big, s, steps], M, 2), R)
    print(f"compute-bound ({M} threads x {steps} multiply-adds): 1 thread {one * 1e3:.2f} ms, "
          f"2 threads {two * 1e3:.2f} ms: {one / two:.2f}x")
    one = med(split(k_fma8, lambda s: [big, s, steps], M // 8, 1), R)
    two = med(split(k_fma8, lambda s: [big, s, steps], M // 8, 2), R)
    print(f"throughput-bound ({M // 8} threads x 8 independent chains x {steps} multiply-adds): "
          f"1 thread {one * 1e3:.2f} ms, 2 threads {two * 1e3:.2f} ms: {one / two:.2f}x")
    K = 1 << 23
    src = wp.zeros(K, dtype=wp.float32)
    dst = wp.zeros(K, dtype=wp.float32)
    one = med(split(k_copy, lambda s: [src, dst, s], K, 1), R)
    two = med(split(k_copy, lambda s: [src, dst, s], K, 2), R)
    print(f"memory-bound (copy {K * 8 >> 20} MB): 1 thread {one * 1e3:.2f} ms, 2 threads "
          f"{two * 1e3:.2f} ms: {one / two:.2f}x")
    pool.shutdown()
    thread_entry(R)
    triangle_cost(R)
    return 0


if __name__ == "__main__":
    sys.exit(main())
