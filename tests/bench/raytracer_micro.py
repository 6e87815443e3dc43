"""What Warp's CPU backend costs per primitive test (issue 15): one ray per thread (512 x 512),
each against the same 64 cache-resident triangles / boxes, the raytracer's own wp.funcs.

    .venv/bin/python tests/bench/raytracer_micro.py [--opt 2]

Prints ns per thread for an empty kernel (launch and per-thread overhead) and ns per test for
the watertight and Moller-Trumbore triangle tests and the widened slab test. ``--opt`` is
Warp's CPU optimization level (its default for CPU is 2).
"""
# no "from __future__ import annotations": Warp reads the kernels' annotations

import argparse
import time

import numpy as np

NT = 64
N = 512 * 512


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--opt", type=int, default=2)
    ap.add_argument("--reps", type=int, default=5)
    args = ap.parse_args(argv)
    import warp as wp

    from rastray.impls.warp_common import F32, NO_ADJOINT, init
    from rastray.impls.warp_raytracer.bvh import box_test
    from rastray.impls.warp_raytracer.intersect import triangle_test_split

    init()
    opts = dict(NO_ADJOINT, optimization_level=args.opt)
    setup, wt = triangle_test_split(F32, "watertight")
    _, mt = triangle_test_split(F32, "moller_trumbore")
    box = box_test(F32)
    V = wp.array(dtype=wp.vec3f)
    I = wp.array(dtype=wp.int32)

    def make(test):
        def k(v0: V, v1: V, v2: V, out: I):
            tid = wp.tid()
            o = wp.vec3f(0.0, 0.0, -5.0)
            d = wp.normalize(wp.vec3f(float(tid % 512) / 512.0 - 0.5, float(tid / 512) / 512.0 - 0.5, 1.0))
            kx, ky, kz, sx, sy, sz = setup(d)
            inv = wp.cw_div(wp.vec3f(1.0, 1.0, 1.0), d)
            n = int(0)
            for i in range(NT):
                if wp.static(test == "box"):
                    h, t = box(v0[i], v1[i], o, inv, 0.0, 1.0e30)
                elif wp.static(test == "watertight"):
                    h, t, u, v = wt(o, d, kx, ky, kz, sx, sy, sz, v0[i], v1[i], v2[i], 0.0, 1.0e30)
                else:
                    h, t, u, v = mt(o, d, kx, ky, kz, sx, sy, sz, v0[i], v1[i], v2[i], 0.0, 1.0e30)
                if h:
                    n += 1
            out[tid] = n

        k.__name__ = k.__qualname__ = f"rt_micro_{test}_{args.opt}"
        return wp.kernel(k, module="unique", module_options=opts)

    def empty(v0: V, v1: V, v2: V, out: I):
        tid = wp.tid()
        out[tid] = tid

    empty.__name__ = empty.__qualname__ = f"rt_micro_empty_{args.opt}"
    kernels = {"empty": wp.kernel(empty, module="unique", module_options=opts)}
    kernels.update({t: make(t) for t in ("watertight", "moller_trumbore", "box")})
    rng = np.random.default_rng(0)
    c = rng.uniform(-1, 1, (NT, 3)).astype(np.float32)
    arrs = [wp.array(c + rng.uniform(-0.3, 0.3, (NT, 3)).astype(np.float32), dtype=wp.vec3f) for _ in range(3)]
    out = wp.zeros(N, dtype=wp.int32)
    for k in kernels.values():
        wp.launch(k, dim=N, inputs=[*arrs, out])
    wp.synchronize()
    ts = {name: [] for name in kernels}
    for _ in range(args.reps):  # round-robin, so machine load hits every kernel alike
        for name, k in kernels.items():
            t0 = time.perf_counter()
            wp.launch(k, dim=N, inputs=[*arrs, out])
            wp.synchronize()
            ts[name].append(time.perf_counter() - t0)
    for name, v in ts.items():
        m = float(np.median(v))
        per = 1e9 * m / N / (1 if name == "empty" else NT)
        print(f"{name:16s} {1e3 * m:7.2f} ms  {per:6.2f} ns per {'thread' if name == 'empty' else 'test'}")


if __name__ == "__main__":
    main()
