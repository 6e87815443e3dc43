"""What Warp's CPU backend can and cannot do, measured (issue 14): the costs the rasterizer's
pipeline is built around.

    python tests/bench/raster_warp_micro.py [--reps 9]

* a launch: ``wp.launch`` (argument packing, with the GIL) vs a recorded command replayed;
* a stage barrier: ``ThreadPoolExecutor.map`` over four empty jobs;
* per kernel thread: an empty body, a float64 multiply-add chain, a float64 division chain;
* two threads vs one: a compute-bound and a memory-bound kernel split in two launches on a pool
  (one CPU launch runs on one thread; native calls release the GIL).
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
    K = 1 << 23
    src = wp.zeros(K, dtype=wp.float32)
    dst = wp.zeros(K, dtype=wp.float32)
    one = med(split(k_copy, lambda s: [src, dst, s], K, 1), R)
    two = med(split(k_copy, lambda s: [src, dst, s], K, 2), R)
    print(f"memory-bound (copy {K * 8 >> 20} MB): 1 thread {one * 1e3:.2f} ms, 2 threads "
          f"{two * 1e3:.2f} ms: {one / two:.2f}x")
    pool.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
