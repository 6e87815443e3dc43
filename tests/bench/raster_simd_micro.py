"""Does Warp's CPU backend vectorise? Eight pixels per thread as fixed-length vectors (issue 14).

    python tests/bench/raster_simd_micro.py [--reps 5]

Warp compiles CPU kernels with clang for the host's features (AVX2 / AVX-512VL here); a
``wp.types.vector(length=8, ...)`` is a fixed-length array whose element-wise operators are
unrolled loops that clang turns into ymm/zmm instructions (``vmulpd``, ``vdivpd``, ``vsqrtpd``,
``vcmpnleps`` in the kernel's object file in the Warp kernel cache). Scalar kernel code is not
auto-vectorised across threads: one CPU launch is a serial loop over ``tid`` calling the kernel
body. Measured here, per pixel, on a 512 x 512 grid of one thread per pixel (scalar) or per
8-pixel span (vec8), in one process:

* edge functions: three of them, the inside test and a count, for 16 triangles per pixel:
  scalar float64 (the rasterizer's exact snapped form), scalar float32, vec8 float32 and vec8
  float64 (a span's values f + m d stepped from one evaluation, as the rasterizer's row walk);
* perspective setup per fragment (the main raster's per-sample work: u = M^-1 (nx, ny, 1),
  normalised weights, 1/w, z_ndc, z from w; 9 float64 divides): scalar float64 (and in
  ``raster.frag_weights``' form with 2 divides), scalar float32, vec8 float64, vec8 float32;
* a shadow-map texel's distance (two screen-linear planes, a square root and a divide):
  scalar float64 vs vec8 float64.

Medians of ``--reps``; the machine is shared, quote ratios.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

os.environ.setdefault("WARP_QUIET", "1")

import numpy as np  # noqa: E402
import warp as wp  # noqa: E402

vec8f = wp.types.vector(length=8, dtype=wp.float32)
vec8d = wp.types.vector(length=8, dtype=wp.float64)
LANES8F = vec8f(0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0)
LANES8D = vec8d(0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0)
NT = 16  # triangles per pixel (edge functions)
W = 512


@wp.kernel(enable_backward=False)
def edge_scalar64(e: wp.array(dtype=wp.vec3d), d: wp.array(dtype=wp.vec3d), out: wp.array(dtype=wp.int32)):
    tid = wp.tid()
    x = wp.float64(tid % W)
    n = int(0)
    for t in range(NT):
        f = e[t] + d[t] * x
        if f[0] >= wp.float64(0.0) and f[1] >= wp.float64(0.0) and f[2] >= wp.float64(0.0):
            n += 1
    out[tid] = n


@wp.kernel(enable_backward=False)
def edge_scalar32(e: wp.array(dtype=wp.vec3), d: wp.array(dtype=wp.vec3), out: wp.array(dtype=wp.int32)):
    tid = wp.tid()
    x = float(tid % W)
    n = int(0)
    for t in range(NT):
        f = e[t] + d[t] * x
        if f[0] >= 0.0 and f[1] >= 0.0 and f[2] >= 0.0:
            n += 1
    out[tid] = n


@wp.kernel(enable_backward=False)
def edge_vec8f(e: wp.array(dtype=wp.vec3), d: wp.array(dtype=wp.vec3), out: wp.array(dtype=wp.int32)):
    tid = wp.tid()  # one thread per 8 pixels of a row
    x0 = float((tid * 8) % W)
    xs = LANES8F + vec8f(x0, x0, x0, x0, x0, x0, x0, x0)
    n = vec8f()
    for t in range(NT):
        a = e[t]
        b = d[t]
        f0 = xs * b[0] + vec8f(a[0], a[0], a[0], a[0], a[0], a[0], a[0], a[0])
        f1 = xs * b[1] + vec8f(a[1], a[1], a[1], a[1], a[1], a[1], a[1], a[1])
        f2 = xs * b[2] + vec8f(a[2], a[2], a[2], a[2], a[2], a[2], a[2], a[2])
        m = wp.min(wp.min(f0, f1), f2)  # inside: the smallest edge value >= 0
        for k in range(8):
            if m[k] >= 0.0:
                n[k] = n[k] + 1.0
    for k in range(8):
        out[tid * 8 + k] = int(n[k])


@wp.kernel(enable_backward=False)
def edge_vec8d(e: wp.array(dtype=wp.vec3d), d: wp.array(dtype=wp.vec3d), out: wp.array(dtype=wp.int32)):
    tid = wp.tid()
    x0 = wp.float64((tid * 8) % W)
    xs = LANES8D + vec8d(x0, x0, x0, x0, x0, x0, x0, x0)
    n = vec8d()
    for t in range(NT):
        a = e[t]
        b = d[t]
        f0 = xs * b[0] + vec8d(a[0], a[0], a[0], a[0], a[0], a[0], a[0], a[0])
        f1 = xs * b[1] + vec8d(a[1], a[1], a[1], a[1], a[1], a[1], a[1], a[1])
        f2 = xs * b[2] + vec8d(a[2], a[2], a[2], a[2], a[2], a[2], a[2], a[2])
        m = wp.min(wp.min(f0, f1), f2)
        for k in range(8):
            if m[k] >= wp.float64(0.0):
                n[k] = n[k] + wp.float64(1.0)
    for k in range(8):
        out[tid * 8 + k] = int(n[k])


@wp.kernel(enable_backward=False)
def persp_scalar64(minv: wp.mat33d, out: wp.array(dtype=wp.float64)):
    tid = wp.tid()
    px = tid % W
    py = tid / W
    far = wp.float64(100.0)
    near = wp.float64(0.1)
    nx = wp.float64(2.0) * (wp.float64(px) + wp.float64(0.5)) / wp.float64(W) - wp.float64(1.0)
    ny = wp.float64(1.0) - wp.float64(2.0) * (wp.float64(py) + wp.float64(0.5)) / wp.float64(W)
    u = wp.mul(minv, wp.vec3d(nx, ny, wp.float64(1.0)))
    s = u[0] + u[1] + u[2]
    beta = u / s
    beta = wp.vec3d(wp.max(beta[0], wp.float64(0.0)), wp.max(beta[1], wp.float64(0.0)), wp.max(beta[2], wp.float64(0.0)))
    beta = beta / (beta[0] + beta[1] + beta[2])
    Wp = beta[0] * wp.float64(1.0) + beta[1] * wp.float64(2.0) + beta[2] * wp.float64(3.0)
    zn = (far + near) / (far - near) - wp.float64(2.0) * far * near / ((far - near) * Wp)
    out[tid] = wp.float64(wp.float32(zn * wp.float64(0.5) + wp.float64(0.5))) + beta[1]


@wp.kernel(enable_backward=False)
def persp_scalar64_2div(minv: wp.mat33d, out: wp.array(dtype=wp.float64)):
    # raster.frag_weights' form: 1/s and 1/w the only divides
    tid = wp.tid()
    px = tid % W
    py = tid / W
    far = wp.float64(100.0)
    near = wp.float64(0.1)
    s2 = wp.float64(2.0) / wp.float64(W)
    nx = (wp.float64(px) + wp.float64(0.5)) * s2 - wp.float64(1.0)
    ny = wp.float64(1.0) - (wp.float64(py) + wp.float64(0.5)) * s2
    u0 = minv[0, 0] * nx + minv[0, 1] * ny + minv[0, 2]
    u1 = minv[1, 0] * nx + minv[1, 1] * ny + minv[1, 2]
    u2 = minv[2, 0] * nx + minv[2, 1] * ny + minv[2, 2]
    rs = wp.float64(1.0) / (u0 + u1 + u2)
    b1 = u1 * rs
    Wp = u0 * rs + b1 * wp.float64(2.0) + u2 * rs * wp.float64(3.0)
    zn = (far + near) / (far - near) - wp.float64(2.0) * far * near / (far - near) * (wp.float64(1.0) / Wp)
    out[tid] = wp.float64(wp.float32(zn * wp.float64(0.5) + wp.float64(0.5))) + b1


@wp.kernel(enable_backward=False)
def persp_scalar32(minv: wp.mat33, out: wp.array(dtype=wp.float64)):
    tid = wp.tid()
    px = tid % W
    py = tid / W
    far = 100.0
    near = 0.1
    nx = 2.0 * (float(px) + 0.5) / float(W) - 1.0
    ny = 1.0 - 2.0 * (float(py) + 0.5) / float(W)
    u = wp.mul(minv, wp.vec3(nx, ny, 1.0))
    beta = u / (u[0] + u[1] + u[2])
    beta = wp.vec3(wp.max(beta[0], 0.0), wp.max(beta[1], 0.0), wp.max(beta[2], 0.0))
    beta = beta / (beta[0] + beta[1] + beta[2])
    Wp = beta[0] + beta[1] * 2.0 + beta[2] * 3.0
    zn = (far + near) / (far - near) - 2.0 * far * near / ((far - near) * Wp)
    out[tid] = wp.float64(zn * 0.5 + 0.5) + wp.float64(beta[1])


@wp.func
def bc8d(v: wp.float64):
    return vec8d(v, v, v, v, v, v, v, v)


@wp.kernel(enable_backward=False)
def persp_vec8d(minv: wp.mat33d, out: wp.array(dtype=wp.float64)):
    tid = wp.tid()
    px = (tid * 8) % W
    py = (tid * 8) / W
    far = wp.float64(100.0)
    near = wp.float64(0.1)
    zero = bc8d(wp.float64(0.0))
    nx = (LANES8D + bc8d(wp.float64(px) + wp.float64(0.5))) * wp.float64(2.0) / wp.float64(W) - bc8d(wp.float64(1.0))
    ny = wp.float64(1.0) - wp.float64(2.0) * (wp.float64(py) + wp.float64(0.5)) / wp.float64(W)
    u0 = nx * minv[0, 0] + bc8d(minv[0, 1] * ny + minv[0, 2])
    u1 = nx * minv[1, 0] + bc8d(minv[1, 1] * ny + minv[1, 2])
    u2 = nx * minv[2, 0] + bc8d(minv[2, 1] * ny + minv[2, 2])
    s = u0 + u1 + u2
    b0 = wp.max(wp.cw_div(u0, s), zero)
    b1 = wp.max(wp.cw_div(u1, s), zero)
    b2 = wp.max(wp.cw_div(u2, s), zero)
    bs = b0 + b1 + b2
    b0 = wp.cw_div(b0, bs)
    b1 = wp.cw_div(b1, bs)
    b2 = wp.cw_div(b2, bs)
    Wp = b0 + b1 * wp.float64(2.0) + b2 * wp.float64(3.0)
    zn = bc8d((far + near) / (far - near)) - wp.cw_div(bc8d(wp.float64(2.0) * far * near / (far - near)), Wp)
    zw = zn * wp.float64(0.5) + bc8d(wp.float64(0.5))
    for k in range(8):
        out[tid * 8 + k] = wp.float64(wp.float32(zw[k])) + b1[k]


@wp.func
def bc8f(v: float):
    return vec8f(v, v, v, v, v, v, v, v)


@wp.kernel(enable_backward=False)
def persp_vec8f(minv: wp.mat33, out: wp.array(dtype=wp.float64)):
    tid = wp.tid()
    px = (tid * 8) % W
    py = (tid * 8) / W
    far = 100.0
    near = 0.1
    zero = bc8f(0.0)
    nx = (LANES8F + bc8f(float(px) + 0.5)) * (2.0 / float(W)) - bc8f(1.0)
    ny = 1.0 - 2.0 * (float(py) + 0.5) / float(W)
    u0 = nx * minv[0, 0] + bc8f(minv[0, 1] * ny + minv[0, 2])
    u1 = nx * minv[1, 0] + bc8f(minv[1, 1] * ny + minv[1, 2])
    u2 = nx * minv[2, 0] + bc8f(minv[2, 1] * ny + minv[2, 2])
    s = u0 + u1 + u2
    b0 = wp.max(wp.cw_div(u0, s), zero)
    b1 = wp.max(wp.cw_div(u1, s), zero)
    b2 = wp.max(wp.cw_div(u2, s), zero)
    bs = b0 + b1 + b2
    b0 = wp.cw_div(b0, bs)
    b1 = wp.cw_div(b1, bs)
    b2 = wp.cw_div(b2, bs)
    Wp = b0 + b1 * 2.0 + b2 * 3.0
    zn = bc8f((far + near) / (far - near)) - wp.cw_div(bc8f(2.0 * far * near / (far - near)), Wp)
    zw = zn * 0.5 + bc8f(0.5)
    for k in range(8):
        out[tid * 8 + k] = wp.float64(zw[k]) + wp.float64(b1[k])


@wp.kernel(enable_backward=False)
def texel_scalar64(pl: wp.vec3d, zl: wp.vec3d, out: wp.array(dtype=wp.float32)):
    tid = wp.tid()
    px = tid % W
    py = tid / W
    d = wp.float64(2.0) / wp.float64(W)
    ny = wp.float64(1.0) - d * (wp.float64(py) + wp.float64(0.5))
    ny2 = wp.float64(1.0) + ny * ny
    nx = d * (wp.float64(px) + wp.float64(0.5)) - wp.float64(1.0)
    zn = zl[0] * nx + zl[1] * ny + zl[2]
    q = wp.float32(0.0)
    if zn >= wp.float64(-1.0) and zn <= wp.float64(1.0):
        s = pl[0] * nx + pl[1] * ny + pl[2]
        q = wp.float32(wp.sqrt(ny2 + nx * nx) / s)
    if q < out[tid]:
        out[tid] = q


@wp.func
def sqrt8d(v: vec8d):
    # no vector overload of wp.sqrt: a fixed 8-lane loop (clang's SLP vectoriser packs it)
    r = vec8d()
    for k in range(8):
        r[k] = wp.sqrt(v[k])
    return r


@wp.kernel(enable_backward=False)
def texel_vec8d(pl: wp.vec3d, zl: wp.vec3d, out: wp.array(dtype=wp.float32)):
    tid = wp.tid()
    px = (tid * 8) % W
    py = (tid * 8) / W
    d = wp.float64(2.0) / wp.float64(W)
    ny = wp.float64(1.0) - d * (wp.float64(py) + wp.float64(0.5))
    ny2 = wp.float64(1.0) + ny * ny
    nx = (LANES8D + bc8d(wp.float64(px) + wp.float64(0.5))) * d - bc8d(wp.float64(1.0))
    zn = nx * zl[0] + bc8d(zl[1] * ny + zl[2])
    s = nx * pl[0] + bc8d(pl[1] * ny + pl[2])
    D = wp.cw_div(sqrt8d(wp.cw_mul(nx, nx) + bc8d(ny2)), s)
    for k in range(8):
        q = wp.float32(0.0)
        if zn[k] >= wp.float64(-1.0) and zn[k] <= wp.float64(1.0):
            q = wp.float32(D[k])
        i = tid * 8 + k
        if q < out[i]:
            out[i] = q


def timed(kernel, dim, inputs, reps):
    wp.launch(kernel, dim=dim, inputs=inputs)  # compile + warm
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        wp.launch(kernel, dim=dim, inputs=inputs)
        wp.synchronize()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=5)
    a = ap.parse_args(argv)
    wp.config.quiet = True
    wp.init()
    N = W * W
    rng = np.random.default_rng(0)
    e = rng.uniform(-300, 300, (NT, 3))
    d = rng.uniform(-2, 2, (NT, 3))
    out_i = wp.zeros(N, dtype=wp.int32)
    rows = []
    ref = None
    for name, k, dim, args in (
            ("edge functions, scalar float64", edge_scalar64, N, [wp.array(e, dtype=wp.vec3d), wp.array(d, dtype=wp.vec3d)]),
            ("edge functions, scalar float32", edge_scalar32, N, [wp.array(e.astype(np.float32), dtype=wp.vec3), wp.array(d.astype(np.float32), dtype=wp.vec3)]),
            ("edge functions, vec8 float32", edge_vec8f, N // 8, [wp.array(e.astype(np.float32), dtype=wp.vec3), wp.array(d.astype(np.float32), dtype=wp.vec3)]),
            ("edge functions, vec8 float64", edge_vec8d, N // 8, [wp.array(e, dtype=wp.vec3d), wp.array(d, dtype=wp.vec3d)])):
        t = timed(k, dim, args + [out_i], a.reps)
        got = out_i.numpy().copy()
        if ref is None:
            ref = got
        rows.append((name, t, int((got != ref).sum())))
    m = np.array([[0.3, 0.1, 0.2], [0.05, 0.4, 0.1], [0.2, 0.2, 0.5]])
    out_d = wp.zeros(N, dtype=wp.float64)
    ref = None
    for name, k, dim, args in (("perspective setup, scalar float64", persp_scalar64, N, [wp.mat33d(*m.reshape(-1))]),
                               ("  same, 2 divides (frag_weights)", persp_scalar64_2div, N, [wp.mat33d(*m.reshape(-1))]),
                               ("perspective setup, scalar float32", persp_scalar32, N, [wp.mat33(*m.reshape(-1))]),
                               ("perspective setup, vec8 float64", persp_vec8d, N // 8, [wp.mat33d(*m.reshape(-1))]),
                               ("perspective setup, vec8 float32", persp_vec8f, N // 8, [wp.mat33(*m.reshape(-1))])):
        t = timed(k, dim, args + [out_d], a.reps)
        got = out_d.numpy().copy()
        if ref is None:
            ref = got
        rows.append((name, t, int((got != ref).sum())))
    out_f = wp.zeros(N, dtype=wp.float32)
    pl, zl = wp.vec3d(0.01, 0.02, 0.5), wp.vec3d(0.1, 0.2, 0.3)
    ref = None
    for name, k, dim in (("shadow texel, scalar float64", texel_scalar64, N), ("shadow texel, vec8 float64", texel_vec8d, N // 8)):
        out_f.fill_(1.0e30)
        wp.launch(k, dim=dim, inputs=[pl, zl, out_f])
        got = out_f.numpy().copy()
        t = timed(k, dim, [pl, zl, out_f], a.reps)
        if ref is None:
            ref = got
        rows.append((name, t, int((got != ref).sum())))
    print(f"{'kernel (512 x 512 pixels)':36s} {'ms':>7s} {'ns/px':>7s}  differs from the scalar float64")
    for name, t, diff in rows:
        print(f"{name:36s} {t * 1e3:7.2f} {t / N * 1e9:7.2f}  {diff} px")
    return 0


if __name__ == "__main__":
    sys.exit(main())
