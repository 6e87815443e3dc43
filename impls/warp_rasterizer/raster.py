"""Raster stage: triangle setup, edge functions with the top-left fill rule, z-buffer.

One kernel thread per triangle (one CPU launch runs serially, so the read-compare-write of the
z-buffer has no race); the renderer launches it once per screen row band [y0, y1), bands on
different threads, each triangle touching only the rows of its band. Per triangle:

1. clip (clip.py) against the near plane (``clipping='near'``) and, when needed, the guard band;
   ``clipping='none'`` divides by w as is (a vertex behind the eye folds onto the image; a
   triangle with non-finite or huge coordinates is dropped and counted);
2. fan-triangulate the polygon; per sub-triangle: snap to 1/2^bits pixel (``subpixel_bits`` > 0:
   edge functions are then exact integers held in float64) or keep float32 (bits 0); orient it so
   the area is positive; bounding box capped to the image and the band;
3. a sample is inside when each edge function is > 0, or == 0 on a top or left edge. Edge
   functions are evaluated with the endpoints in a canonical order, so the two triangles that
   share an edge get exactly opposite values: every sample on a shared edge belongs to one.
   Snapped, they are integers: per row and sample they are evaluated once and then stepped by
   an exact integer per pixel, over the row's span (solved when the box is wider than
   ``SPAN_SOLVE`` pixels, else walked; then trimmed by the exact test);
4. visibility buffer per sample: stored depth (interpolate.py), triangle index, and the two
   barycentric weights (perspective or affine) of the original triangle. A fragment's setup
   (``frag_weights``: weights, w, z_ndc, z from w) costs two float64 divides; spans of at
   least ``VEC_MIN`` fragments compute it sixteen or eight at a time. In the main view (one
   sample, no mask, no clip plane, no write counter) ``frag_chunk16`` / ``frag_chunk8`` do a
   chunk's setup, depth test and writes in one function of clang vector code (C snippets,
   ``wp.func_native``: the same operations lane by lane, contraction off, so the same values;
   lane masks by one movmsk, blend stores inside the thread's own row, no bbuf where nothing
   reads it: ``View.bary``); elsewhere, or where a lane needs ``frag_weights``'s clamp, as
   ``vec8d`` in Warp's language (``encode_depth8``), then test and write lane by lane. The
   span's exact ends are found four steps at a time (``trim_lo`` / ``trim_hi``); the shadow
   raster does the same for its depth planes. A kernel thread takes ``TRI_CHUNK_N``
   triangles.

Why (``tests/bench/raster_simd_micro.py``, issue 14): a fragment's cost was a dependency
chain -- nine float64 divides and a matrix carried from fragment to fragment -- not the edge
functions (already stepped per span, so free inside it). Fewer divides, M^-1 out of the loop
and vec8 lanes made the raster stage 1.5x faster at 512^2 (box_room, the ant), frames
bit-identical; the clang vector chunks and trims another 2x (package docstring).

Masked views (cube-map faces: the texels lookups read this frame; planar passes: the stencil)
skip a triangle whose bin box (rows and columns, bin_kernel's ``r[3]``) holds no masked pixel
before its setup (``masked_box``: each pixel's mark read, for boxes up to ``COARSE_MAX``) and
trim each span to its first and last masked pixel; the shadow raster tests its texel marks the
same way (tiles for larger boxes). Only triangles and fragments that would write nothing are
skipped, so the frames are the same.

``bin_kernel`` does the per-pass culling first (outcodes, back faces of spheres and closed meshes, boxes that hold no
pixel centre, the scissor) and flags triangles that need no clipping. ``shadow_kernel`` is the
depth-only variant for shadow maps. With ``depth_format='float64'`` the kernels take float64
clip positions (``f64``): clipping and the divide by w run in float64 as well.
"""

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
import warp as wp

from rastray.impls.warp_common import init, named

from .clip import GUARD_PX, clip_funcs
from .interpolate import DEPTH_CODES, encode_depth, inverse33, persp_weights
from .shadow_map import TILE

FAR = 1.0e300  # the cleared z-buffer value
TRI_CHUNK_N = 16  # triangles per raster thread (kernel-thread entry costs: package docstring)


@wp.func
def edge_fn(ax: Any, ay: Any, bx: Any, by: Any, px: Any, py: Any):
    # (b - a) x (p - a) with the endpoints in canonical order: shared edges give exact negatives
    if ax < bx or (ax == bx and ay < by):
        return (bx - ax) * (py - ay) - (by - ay) * (px - ax)
    return -((ax - bx) * (py - by) - (ay - by) * (px - bx))


@wp.func
def top_left(ax: Any, ay: Any, bx: Any, by: Any) -> int:
    # y points down; with positive area the interior is on the side where edge_fn > 0
    dy = by - ay
    if dy < ay - ay:
        return 1  # left edge
    if dy == ay - ay and bx > ax:
        return 1  # top edge
    return 0


@wp.func
def inside(e: Any, tl: int) -> int:
    if e > e - e:
        return 1
    if e == e - e and tl == 1:
        return 1
    return 0


vec8d = wp.types.vector(length=8, dtype=wp.float64)
vec8f = wp.types.vector(length=8, dtype=wp.float32)
VEC_MIN = wp.constant(4)  # fragments in a span from which the raster's vec8 path pays
SPAN_SOLVE = wp.constant(8)  # box widths (pixels) above which a row's span is solved, not walked
LANES8 = vec8d(0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0)


_TRIM = """#pragma clang fp contract(off)
typedef double v4 __attribute__((vector_size(32)));
typedef long long l4 __attribute__((vector_size(32)));
typedef bool vb __attribute__((ext_vector_type(4)));
const v4 steps = {0.0, 1.0, 2.0, 3.0};
const v4 zero = {0.0, 0.0, 0.0, 0.0};
const l4 t0 = (l4){} + (tl0 == 1 ? -1LL : 0LL);
const l4 t1 = (l4){} + (tl1 == 1 ? -1LL : 0LL);
const l4 t2 = (l4){} + (tl2 == 1 ? -1LL : 0LL);
while (HI > LO) {
    v4 m = (double)START DIR steps;
    v4 e0 = f0 + m * d0;
    v4 e1 = f1 + m * d1;
    v4 e2 = f2 + m * d2;
    l4 in = ((e0 > zero) | ((e0 == zero) & t0)) & ((e1 > zero) | ((e1 == zero) & t1)) & ((e2 > zero) | ((e2 == zero) & t2));
    vb b = __builtin_convertvector(in, vb);
    unsigned char bits = 0;
    __builtin_memcpy(&bits, &b, 1);
    int room = HI - LO;  // positions left to test
    bits &= (unsigned char)(room >= 4 ? 15 : (1 << room) - 1);
    if (bits != 0) return START DIR __builtin_ctz(bits);
    if (room <= 4) return DONE;
    START = START DIR 4;
}
return START;
"""


@wp.func_native(_TRIM.replace("HI", "(hi + 1)").replace("LO", "lo").replace("START", "lo").replace("DIR", "+")
                .replace("DONE", "hi + 1"))
def trim_lo(f0: wp.float64, d0: wp.float64, tl0: int, f1: wp.float64, d1: wp.float64, tl1: int,
            f2: wp.float64, d2: wp.float64, tl2: int, lo: int, hi: int) -> int:
    """``while lo <= hi and not inside(lo): lo += 1`` (the span's exact left end), four steps
    at a time in clang vector code (the loop's branches on each edge's sign mispredicted)."""
    ...


@wp.func_native(_TRIM.replace("HI", "hi").replace("LO", "lo").replace("START", "hi").replace("DIR", "-")
                .replace("DONE", "lo"))
def trim_hi(f0: wp.float64, d0: wp.float64, tl0: int, f1: wp.float64, d1: wp.float64, tl1: int,
            f2: wp.float64, d2: wp.float64, tl2: int, lo: int, hi: int) -> int:
    """``while hi > lo and not inside(hi): hi -= 1``, four steps at a time."""
    ...


PF = 64  # samples ahead that a chunk prefetches (zbuf, tbuf)


def _chunk_src(n: int) -> str:
    """frag_chunk8 / frag_chunk16: the C (clang vector extensions) of n lanes."""
    lanes = ", ".join(f"{l}.0" for l in range(n))
    bits = ", ".join(str(1 << l) for l in range(n))
    bits2 = ", ".join(str(1 << (l // 2)) for l in range(2 * n))
    inter = ", ".join(f"{l}, {l + n}" for l in range(n))
    PF_ = PF
    return f"""#pragma clang fp contract(off)
typedef double vd __attribute__((vector_size({8 * n})));
typedef long long vl __attribute__((vector_size({8 * n})));
typedef float vf __attribute__((vector_size({4 * n})));
typedef float vf2 __attribute__((vector_size({8 * n})));
typedef int vi __attribute__((vector_size({4 * n})));
typedef int vi2 __attribute__((vector_size({8 * n})));
typedef bool vbits __attribute__((ext_vector_type({n})));
const vd lanes = {{{lanes}}};
const vd zero = (vd){{}} + 0.0;
const vd one = zero + 1.0;
vd nx = ((lanes + X) + ox) * sxn - 1.0;
vd u0 = (nx * minv.data[0][0] + minv.data[0][1] * ny) + minv.data[0][2];
vd u1 = (nx * minv.data[1][0] + minv.data[1][1] * ny) + minv.data[1][2];
vd u2 = (nx * minv.data[2][0] + minv.data[2][1] * ny) + minv.data[2][2];
vd s = (u0 + u1) + u2;
vd rs = one / s;
vd g0 = u0 * rs;
vd g1 = u1 * rs;
vd g2 = u2 * rs;
vd W = ((g0 * Ws.c[0]) + (g1 * Ws.c[1])) + (g2 * Ws.c[2]);
vd iW = one / W;
// zsafe: every lane of the chunk is in the depth range (below), so z_ndc is not needed there
vd zn = zero;
if (zsafe == 0 || zfromw != 1) zn = (((g0 * Zs.c[0]) + (g1 * Zs.c[1])) + (g2 * Zs.c[2])) * iW;
vd zs = zn;
if (zfromw == 1) zs = (zero + zA) - iW * zK;
vd zh = (zero + 0.5) + zs * 0.5;
// clamp(zh, 0, 1): wp.min / wp.max are C fmin / fmax, which differ from these only where zh
// is NaN, whose lane is out of the depth range (zn is NaN too): never written
vd zw = zh > zero ? zh : zero;
zw = zw < one ? zw : one;
vd q;
if (code == 0) {{
    q = __builtin_convertvector(__builtin_convertvector(zw, vf), vd);
}} else if (code == 1) {{
    vd zr = ((zero + far) - W) * near / (W * (far - near));
    q = -__builtin_convertvector(__builtin_convertvector(zr, vf), vd);
}} else if (code == 2) {{
    vd e = zw * 16777215.0 + 0.5;
    for (int l = 0; l < {n}; ++l) q[l] = __builtin_floor(e[l]);
}} else {{
    q = zw;
}}
#define BITS(v, out) {{ vbits b_ = __builtin_convertvector(v, vbits); out = 0; __builtin_memcpy(&out, &b_, {n // 8}); }}
unsigned bits;
vl slow = s == zero;
// min(g0, g1, g2) < 0 (fmin: a NaN operand ignored) is any g < 0
if (clip == 1) slow = slow | (g0 < zero) | (g1 < zero) | (g2 < zero);
BITS(slow, bits);
unsigned valid = (1u << nv) - 1u;
if ((bits & valid) != 0) return -1;
unsigned inr = valid;
if (zsafe == 0) {{
    vl in = ((zero - 1.000001) <= zn) & (zn <= (zero + 1.000001));
    BITS(in, bits);
    inr = bits & valid;
}}
double* zp = zbuf.data + i;
__builtin_prefetch(zp + {PF_}, 1);
__builtin_prefetch(tbuf.data + i + {PF_}, 1);
vd zo = zero;
if (inrow == 1) {{
    __builtin_memcpy(&zo, zp, {8 * n});
}} else {{
    for (int l = 0; l < nv; ++l) zo[l] = zp[l];
}}
vl pass = q < zo;
BITS(pass, bits);
unsigned m = bits & inr;
#undef BITS
if (m != 0) {{
    vi tv = (vi){{}} + t;
    int* tp = tbuf.data + i;
    float* bp = (float*)(bbuf.data + i);
    vf f1 = __builtin_convertvector(g1, vf);
    vf f2 = __builtin_convertvector(g2, vf);
    vf2 bb = __builtin_shufflevector(f1, f2, {inter});
    if (inrow == 0) {{
        for (int l = 0; l < nv; ++l) {{
            if ((m >> l) & 1) {{
                zp[l] = q[l];
                tp[l] = t;
                if (bary == 1) {{
                    bp[2 * l] = f1[l];
                    bp[2 * l + 1] = f2[l];
                }}
            }}
        }}
    }} else if (m == {(1 << n) - 1}u) {{
        __builtin_memcpy(zp, &q, {8 * n});
        __builtin_memcpy(tp, &tv, {4 * n});
        if (bary == 1) __builtin_memcpy(bp, &bb, {8 * n});
    }} else {{
        const vl bl = {{{bits}}};
        vl sl = (bl & (long long)m) != 0;
        vd zn2 = sl ? q : zo;
        __builtin_memcpy(zp, &zn2, {8 * n});
        const vi bi = {{{bits}}};
        vi si = (bi & (int)m) != 0;
        vi to;
        __builtin_memcpy(&to, tp, {4 * n});
        vi tn = si ? tv : to;
        __builtin_memcpy(tp, &tn, {4 * n});
        if (bary == 1) {{
            const vi2 b2 = {{{bits2}}};
            vi2 s2 = (b2 & (int)m) != 0;
            vf2 bo;
            __builtin_memcpy(&bo, bp, {8 * n});
            vf2 bn = s2 ? bb : bo;
            __builtin_memcpy(bp, &bn, {8 * n});
        }}
    }}
}}
return __builtin_popcount(inr);
"""


@wp.func_native(_chunk_src(8))
def frag_chunk8(zbuf: wp.array(dtype=wp.float64), tbuf: wp.array(dtype=wp.int32),
                bbuf: wp.array(dtype=wp.vec2), i: int, nv: int, inrow: int, t: int, X: wp.float64,
                ox: wp.float64, sxn: wp.float64, minv: wp.mat33d, ny: wp.float64, Ws: wp.vec3d,
                Zs: wp.vec3d, zA: wp.float64, zK: wp.float64, zfromw: int, near: wp.float64,
                far: wp.float64, code: int, clip: int, bary: int, zsafe: int) -> int:
    """Eight fragments of a span, samples i..i+7 of one row (S == 1, no mask or clip plane),
    lanes [0, nv) covered (``inrow``: all eight in the row, which only this thread writes, so
    the other lanes are rewritten with their values; else lane by lane): the vec8 span path's setup, depth test and writes in one function
    of clang vector code (the same operations lane by lane as ``frag_weights``, no
    contraction). Returns the lanes in the depth range (the fragments counted), or -1 when a
    covered lane needs ``frag_weights``'s clamp (nothing written: the caller's lane loop)."""
    ...


@wp.func_native(_chunk_src(16))
def frag_chunk16(zbuf: wp.array(dtype=wp.float64), tbuf: wp.array(dtype=wp.int32),
                bbuf: wp.array(dtype=wp.vec2), i: int, nv: int, inrow: int, t: int, X: wp.float64,
                ox: wp.float64, sxn: wp.float64, minv: wp.mat33d, ny: wp.float64, Ws: wp.vec3d,
                Zs: wp.vec3d, zA: wp.float64, zK: wp.float64, zfromw: int, near: wp.float64,
                far: wp.float64, code: int, clip: int, bary: int, zsafe: int) -> int:
    """frag_chunk8 for sixteen lanes (two chunks: their chains of divides overlap)."""
    ...


@wp.func
def bc8(v: wp.float64):
    return vec8d(v, v, v, v, v, v, v, v)


@wp.func
def sqrt8(v: vec8d):
    # wp.sqrt has no vector overload: a fixed 8-lane loop (clang's SLP vectoriser packs it)
    r = vec8d()
    for k in range(8):
        r[k] = wp.sqrt(v[k])
    return r


@wp.func
def span_lo(f: wp.float64, d: wp.float64, lo: int) -> int:
    if d > wp.float64(0.0) and f < wp.float64(0.0):
        return wp.max(lo, int(wp.floor(wp.min(-f / d, wp.float64(1.0e9)))) - 1)
    return lo


@wp.func
def span_hi(f: wp.float64, d: wp.float64, hi: int) -> int:
    if d < wp.float64(0.0):
        if f < wp.float64(0.0):
            return -1
        return wp.min(hi, int(wp.floor(wp.min(f / -d, wp.float64(1.0e9)))) + 1)
    if d == wp.float64(0.0) and f < wp.float64(0.0):
        return -1
    return hi


@wp.func
def row_span(f0: wp.float64, f1: wp.float64, f2: wp.float64, d0: wp.float64, d1: wp.float64,
             d2: wp.float64, n: int):
    """Steps m in [lo, hi] (within [0, n]) where f + m d >= 0 may hold for all three edges, with
    one step of margin each side (exact tests decide)."""
    lo = span_lo(f2, d2, span_lo(f1, d1, span_lo(f0, d0, 0)))
    hi = span_hi(f2, d2, span_hi(f1, d1, span_hi(f0, d0, n)))
    return lo, hi


@wp.struct
class View:
    """What the raster kernel writes and how: one view's visibility buffer (per sample: stored
    depth, triangle, weights, write count), its sample pattern, depth decoding, and the
    optional user clip plane (planar reflections), texel / pixel mask (cube-map faces, the
    planar passes' stencil) and column scissor."""
    offsets: wp.array(dtype=wp.vec2)    # the S sample offsets within a pixel
    S: int
    width: int
    height: int
    near: wp.float64
    far: wp.float64
    ortho: int                          # 1: orthographic projection
    zfromw: int                         # 1: window z from w (standard perspective matrix)
    use_plane: int                      # 1: keep fragments on plane_side of plane only
    plane: wp.vec4                      # (n, d): dot(n, p) = d
    plane_side: float
    plane_eps: float
    zbuf: wp.array(dtype=wp.float64)
    tbuf: wp.array(dtype=wp.int32)
    bbuf: wp.array(dtype=wp.vec2)
    cnt: wp.array(dtype=wp.int32)
    mask: wp.array(dtype=wp.int32)      # cube-map texels read this frame / the stencil (mask0 >= 0)
    mask0: int
    x0: int                             # the columns drawn: [x0, x1] (the scissor; rows: the launch's)
    x1: int
    bary: int                           # 1: write bbuf (0: no reader: unlit flat meshes' rows)


@lru_cache(maxsize=None)
def prologue_func(f64: bool, subpixel_bits: int, clip_near: bool):
    """The triangle prologue both raster kernels share (the main/view raster and the depth-only
    shadow raster): clip-space vertices -> (ok, n, x, y, w, sx, sy): near-plane / guard-band
    clipping (``clip_near``, skipped when bin_kernel found nothing to clip: ``noclip``), then the
    divide by w to pixel coordinates of the n polygon vertices. ok == 0: nothing to draw
    (trivially rejected, clipped away, or, with clipping='none', coordinates too large: counted
    in stats). ``f64``: float64 clip positions (depth_format='float64'; the shadow raster is
    float32)."""
    F = wp.float64 if f64 else wp.float32
    V4 = wp.vec4d if f64 else wp.vec4
    plane_dist_, needs_clip_, all_outside_, clip_polygon_, V9 = clip_funcs(F)
    SCALE = float(2 ** subpixel_bits)
    # largest |coordinate| accepted without clipping: keeps snapped values below 2^24 units
    SAFE = float(2 ** 24) / SCALE if subpixel_bits > 0 else 1.0e7

    def clip_triangle(x: V9, y: V9, z: V9, w: V9, gx: F, gy: F, stats: wp.array(dtype=wp.int32),
                      band: int):
        # its own function: the clipped polygons' temporaries (zero-initialised, as every
        # Warp local) cost only the triangles that need clipping, not every triangle
        n = int(3)
        ok = int(1)
        # trivial reject: the whole triangle outside one plane
        for k in range(5):
            if all_outside_(k, x, y, z, w, gx, gy) == 1:
                ok = 0
        if ok == 1:
            clipped = int(0)
            for k in range(5):
                if n >= 3:
                    if needs_clip_(k, x, y, z, w, n, gx, gy) == 1:
                        x, y, z, w, n = clip_polygon_(k, x, y, z, w, n, gx, gy)
                        clipped = 1
            if clipped == 1:
                stats[band * 4 + 0] += 1
            if n < 3:
                ok = 0
        return ok, n, x, y, z, w

    clip_triangle = wp.func(named(clip_triangle, f"raster_clip_{int(f64)}_{subpixel_bits}"))

    def prologue(c0: V4, c1: V4, c2: V4, W: float, H: float, noclip: int,
                 stats: wp.array(dtype=wp.int32), band: int):
        gx = F(1.0) + F(2.0 * GUARD_PX) / F(W)
        gy = F(1.0) + F(2.0 * GUARD_PX) / F(H)
        x = V9()
        y = V9()
        z = V9()
        w = V9()
        x[0] = c0[0]
        x[1] = c1[0]
        x[2] = c2[0]
        y[0] = c0[1]
        y[1] = c1[1]
        y[2] = c2[1]
        z[0] = c0[2]
        z[1] = c1[2]
        z[2] = c2[2]
        w[0] = c0[3]
        w[1] = c1[3]
        w[2] = c2[3]
        n = int(3)
        ok = int(1)
        if wp.static(clip_near):
            if noclip == 0:  # bin_kernel found something to clip
                ok, n, x, y, z, w = clip_triangle(x, y, z, w, gx, gy, stats, band)
        # project (the divide by w)
        sx = V9()
        sy = V9()
        if ok == 1:
            for j in range(n):
                iw = F(1.0) / w[j]
                fx = (x[j] * iw * F(0.5) + F(0.5)) * F(W)
                fy = (F(0.5) - F(0.5) * y[j] * iw) * F(H)
                if not (wp.abs(fx) < F(SAFE) and wp.abs(fy) < F(SAFE)):
                    ok = 0
                sx[j] = fx
                sy[j] = fy
            if ok == 0:
                stats[band * 4 + 1] += 1  # only reachable with clipping='none'
        return ok, n, x, y, w, sx, sy

    return wp.func(named(prologue, f"raster_prologue_{int(f64)}_{subpixel_bits}_{int(clip_near)}"))


CHUNK8 = True  # the main view's vec8 chunks in frag_chunk8 (False: the lane loop; tests compare)


def raster_kernel(depth_code: int, affine: bool, subpixel_bits: int, clip_near: bool,
                  count: bool, f64: bool = False):
    """The raster kernel specialised on the settings that change its code. ``f64``: clip-space
    positions (wp.vec4d), clipping and the divide by w in float64 (depth_format='float64')."""
    return _raster_kernel(depth_code, affine, subpixel_bits, clip_near, count, f64, CHUNK8)


@lru_cache(maxsize=None)
def _raster_kernel(depth_code: int, affine: bool, subpixel_bits: int, clip_near: bool,
                   count: bool, f64: bool, chunk8: bool):
    F = wp.float64 if f64 else wp.float32
    V4 = wp.vec4d if f64 else wp.vec4
    prologue = prologue_func(f64, subpixel_bits, clip_near)
    CT = wp.float64 if subpixel_bits > 0 else wp.float32
    SCALE = float(2 ** subpixel_bits)
    INV_SCALE = 1.0 / SCALE
    # the vec8 span path: perspective weights, exact (snapped) spans, a visibility buffer
    VEC = (not affine) and subpixel_bits > 0 and depth_code != DEPTH_CODES["linear"]
    CLIP = int(clip_near)

    @wp.func
    def encode_depth8(zw8: vec8d, W8: vec8d, near: wp.float64, far: wp.float64):
        """encode_depth of eight lanes (the same operations per lane)."""
        if wp.static(depth_code == 0):
            return vec8d(vec8f(zw8))
        if wp.static(depth_code == 1):
            zr8 = wp.cw_div((bc8(far) - W8) * near, W8 * (far - near))
            return -vec8d(vec8f(zr8))
        if wp.static(depth_code == 3):
            return zw8
        q8 = vec8d()
        for kk in range(8):
            q8[kk] = encode_depth(depth_code, zw8[kk], W8[kk], near, far)
        return q8

    @wp.func
    def frag_weights(minv: wp.mat33d, nx: wp.float64, ny: wp.float64, Ws: wp.vec3d, Zs: wp.vec3d,
                     zA: wp.float64, zK: wp.float64):
        """A fragment's perspective weights beta = M^-1 (nx, ny, 1) / sum, its w = beta . Ws,
        z_ndc = beta . Zs / w and z_ndc from w (zA - zK / w): (ok, beta, w, z_ndc, z from w).
        Two float64 divides, not nine: the divides' latency chain was most of a fragment's
        cost. ok == 0: clamped to nothing (clipping='near')."""
        u0 = minv[0, 0] * nx + minv[0, 1] * ny + minv[0, 2]
        u1 = minv[1, 0] * nx + minv[1, 1] * ny + minv[1, 2]
        u2 = minv[2, 0] * nx + minv[2, 1] * ny + minv[2, 2]
        s = u0 + u1 + u2
        beta = wp.vec3d(wp.float64(-1.0), wp.float64(-1.0), wp.float64(-1.0))
        if s != wp.float64(0.0):
            rs = wp.float64(1.0) / s
            beta = wp.vec3d(u0 * rs, u1 * rs, u2 * rs)
        ok = int(1)
        if wp.static(clip_near):
            # a covered sample is inside: clamp what rounding (or a nearly edge-on triangle's
            # ill-conditioned M) pushes outside
            zero = wp.float64(0.0)
            if beta[0] < zero or beta[1] < zero or beta[2] < zero:
                beta = wp.vec3d(wp.max(beta[0], zero), wp.max(beta[1], zero), wp.max(beta[2], zero))
                bs = beta[0] + beta[1] + beta[2]
                if bs == zero:
                    ok = 0
                else:
                    beta = beta / bs
        Wp = beta[0] * Ws[0] + beta[1] * Ws[1] + beta[2] * Ws[2]
        iW = wp.float64(1.0) / Wp
        zn = (beta[0] * Zs[0] + beta[1] * Zs[1] + beta[2] * Zs[2]) * iW
        # standard perspective: z_ndc is a function of W alone, and W (view depth) is the
        # better-conditioned of the two float32 inputs
        return ok, beta, Wp, zn, zA - zK * iW

    @wp.func
    def raster_tri(t: int, iv: wp.vec3i, c0: V4, c1: V4, c2: V4, world: wp.array(dtype=wp.vec3),
                   view: View, y0: int, y1: int, stats: wp.array(dtype=wp.int32), band: int,
                   noclip: int):
        # the heavy part in its own function: its locals exist only for triangles that reach it
        W = float(view.width)
        H = float(view.height)
        width = view.width
        offsets = view.offsets
        S = view.S
        near = view.near
        far = view.far
        ortho = view.ortho
        zfromw = view.zfromw
        use_plane = view.use_plane
        plane = view.plane
        plane_side = view.plane_side
        plane_eps = view.plane_eps
        zbuf = view.zbuf
        tbuf = view.tbuf
        bbuf = view.bbuf
        cnt = view.cnt
        mask = view.mask
        mask0 = view.mask0
        cx0 = view.x0
        cx1 = view.x1
        bary = view.bary
        ok, n, x, y, w, sx, sy = prologue(c0, c1, c2, W, H, noclip, stats, band)
        if ok == 0:
            return
        # triangle setup in float64: M^-1 of the original triangle's (x, y, w) columns
        m = wp.mat33d(wp.float64(c0[0]), wp.float64(c1[0]), wp.float64(c2[0]),
                      wp.float64(c0[1]), wp.float64(c1[1]), wp.float64(c2[1]),
                      wp.float64(c0[3]), wp.float64(c1[3]), wp.float64(c2[3]))
        # M^-1 is computed at the first covered sample (most small triangles cover none)
        minv = wp.mat33d()
        det = wp.float64(0.0)
        ready = int(0)
        Zs = wp.vec3d(wp.float64(c0[2]), wp.float64(c1[2]), wp.float64(c2[2]))
        Ws = wp.vec3d(wp.float64(c0[3]), wp.float64(c1[3]), wp.float64(c2[3]))
        # zsafe: every vertex in the depth range (w > 0, |z| <= w). A chunk lane not sent to
        # frag_weights has weights >= 0 (clip_near) summing to 1, so its z_ndc, a mean of the
        # vertices' z / w weighted by g w > 0, is in [-1, 1] up to rounding (~1e-15, the test's
        # slack is 1e-6): frag_chunk skips computing and testing it
        zsafe = int(0)
        if wp.static(clip_near):
            if Ws[0] > wp.float64(0.0) and Ws[1] > wp.float64(0.0) and Ws[2] > wp.float64(0.0):
                if wp.abs(Zs[0]) <= Ws[0] and wp.abs(Zs[1]) <= Ws[1] and wp.abs(Zs[2]) <= Ws[2]:
                    zsafe = 1
        # world positions: only for the user clip plane and linear depth (each load of a
        # small triangle's vertices is a likely cache miss)
        p0 = wp.vec3()
        p1 = wp.vec3()
        p2 = wp.vec3()
        if use_plane == 1 or wp.static(depth_code == 4):
            p0 = world[iv[0]]
            p1 = world[iv[1]]
            p2 = world[iv[2]]
        sxn = wp.float64(2.0) / wp.float64(W)  # NDC per pixel
        syn = wp.float64(2.0) / wp.float64(H)
        zA = (far + near) / (far - near)  # z_ndc = zA - zK / w (zfromw)
        zK = wp.float64(2.0) * far * near / (far - near)
        frags = int(0)
        # the vector test and write (S == 1, no mask, no clip plane: the main view's)
        fast = int(0)
        if wp.static(chunk8 and not count):
            if mask0 < 0 and use_plane == 0 and S == 1:
                fast = 1
        for j in range(1, n - 1):
            a0 = CT(sx[0])
            b0 = CT(sy[0])
            a1 = CT(sx[j])
            b1 = CT(sy[j])
            a2 = CT(sx[j + 1])
            b2 = CT(sy[j + 1])
            # clip-space (x, y, w) of the sub-triangle's vertices, for affine weights
            h0 = wp.vec3d(wp.float64(x[0]), wp.float64(y[0]), wp.float64(w[0]))
            h1 = wp.vec3d(wp.float64(x[j]), wp.float64(y[j]), wp.float64(w[j]))
            h2 = wp.vec3d(wp.float64(x[j + 1]), wp.float64(y[j + 1]), wp.float64(w[j + 1]))
            if wp.static(subpixel_bits > 0):
                a0 = wp.floor(a0 * CT(SCALE) + CT(0.5))
                b0 = wp.floor(b0 * CT(SCALE) + CT(0.5))
                a1 = wp.floor(a1 * CT(SCALE) + CT(0.5))
                b1 = wp.floor(b1 * CT(SCALE) + CT(0.5))
                a2 = wp.floor(a2 * CT(SCALE) + CT(0.5))
                b2 = wp.floor(b2 * CT(SCALE) + CT(0.5))
            area = edge_fn(a0, b0, a1, b1, a2, b2)
            if area == CT(0.0):
                continue
            if area < CT(0.0):
                ta = a1
                tb = b1
                a1 = a2
                b1 = b2
                a2 = ta
                b2 = tb
                th = h1
                h1 = h2
                h2 = th
                area = -area
            tl0 = top_left(a1, b1, a2, b2)
            tl1 = top_left(a2, b2, a0, b0)
            tl2 = top_left(a0, b0, a1, b1)
            inv_scale = float(INV_SCALE)
            xmin = float(wp.min(wp.min(a0, a1), a2)) * inv_scale
            xmax = float(wp.max(wp.max(a0, a1), a2)) * inv_scale
            ymin = float(wp.min(wp.min(b0, b1), b2)) * inv_scale
            ymax = float(wp.max(wp.max(b0, b1), b2)) * inv_scale
            # a sample x + o (0 < o < 1) inside [xmin, xmax] needs floor(xmin) <= x <= floor(xmax)
            # (snapped values / 2^bits are exact in float32: < 2^24 sub-pixel units)
            ix0 = wp.max(int(wp.floor(xmin)), cx0)
            ix1 = wp.min(int(wp.floor(xmax)), cx1)
            iy0 = wp.max(int(wp.floor(ymin)), y0)
            iy1 = wp.min(int(wp.floor(ymax)), y1 - 1)
            B0 = wp.vec3d()
            B1 = wp.vec3d()
            B2 = wp.vec3d()
            bready = int(0)
            farea = wp.float64(area)
            # snapped: a sample's edge functions step by an exact integer from pixel to pixel,
            # so each (row, sample) visits only its span, solved and then trimmed exactly
            cz = CT(0.0)
            d0 = edge_fn(a1, b1, a2, b2, CT(SCALE), cz) - edge_fn(a1, b1, a2, b2, cz, cz)
            d1 = edge_fn(a2, b2, a0, b0, CT(SCALE), cz) - edge_fn(a2, b2, a0, b0, cz, cz)
            d2 = edge_fn(a0, b0, a1, b1, CT(SCALE), cz) - edge_fn(a0, b0, a1, b1, cz, cz)
            nspan = ix1 - ix0
            for py in range(iy0, iy1 + 1):
                for k in range(S):
                    o = offsets[k]
                    qy = CT(float(py) + o[1])
                    qx0 = CT(float(ix0) + o[0])
                    if wp.static(subpixel_bits > 0):
                        qy = wp.floor(qy * CT(SCALE) + CT(0.5))
                        qx0 = wp.floor(qx0 * CT(SCALE) + CT(0.5))
                    f0 = edge_fn(a1, b1, a2, b2, qx0, qy)
                    f1 = edge_fn(a2, b2, a0, b0, qx0, qy)
                    f2 = edge_fn(a0, b0, a1, b1, qx0, qy)
                    lo = int(0)
                    hi = nspan
                    if wp.static(subpixel_bits > 0):
                        if nspan > SPAN_SOLVE:
                            # a wide box: solve the span (divides), then trim it exactly
                            lo, hi = row_span(f0, f1, f2, d0, d1, d2, nspan)
                        lo = trim_lo(f0, d0, tl0, f1, d1, tl1, f2, d2, tl2, lo, hi)
                        hi = trim_hi(f0, d0, tl0, f1, d1, tl1, f2, d2, tl2, lo, hi)
                    if mask0 >= 0:
                        # masked views: the span's ends moved in to its first and last masked
                        # pixels (a large triangle of a cube-map face that few lookups read
                        # computed every fragment of its spans for the mask to drop)
                        mrow = mask0 + py * width + ix0
                        while lo <= hi and mask[mrow + lo] == 0:
                            lo += 1
                        while hi > lo and mask[mrow + hi] == 0:
                            hi -= 1
                    if ready == 0 and lo <= hi:
                        # M^-1 once per triangle, out of the fragment loop (no loop-carried
                        # matrix: the loop's iterations overlap)
                        minv, det = inverse33(m)
                        ready = 1
                    if wp.static(VEC) and hi - lo >= VEC_MIN - 1:
                        # eight fragments at a time: the float64 setup of a span's fragments as
                        # vec8 (independent lanes: the divides' latency overlaps; clang emits
                        # packed AVX code), then per lane the tests and writes. The same
                        # operations as frag_weights, lane by lane, so the same values. Short
                        # spans (small triangles) take the scalar loop below
                        if det == wp.float64(0.0):
                            for mm in range(lo, hi + 1):  # the scalar path's exit: first covered sample
                                px = ix0 + mm
                                if mask0 >= 0:
                                    if mask[mask0 + py * width + px] == 0:
                                        continue
                                if wp.static(count):
                                    cnt[(py * width + px) * S + k] = cnt[(py * width + px) * S + k] + 1
                                return
                            continue
                        ny = wp.float64(1.0) - (wp.float64(py) + wp.float64(o[1])) * syn
                        cy0 = bc8(minv[0, 1] * ny)
                        cy1 = bc8(minv[1, 1] * ny)
                        cy2 = bc8(minv[2, 1] * ny)
                        cc0 = bc8(minv[0, 2])
                        cc1 = bc8(minv[1, 2])
                        cc2 = bc8(minv[2, 2])
                        ox = bc8(wp.float64(o[0]))
                        skip = int(0)
                        for base in range(lo, hi + 1, 8):
                            if skip == 1:  # (done by frag_chunk16 with the chunk before)
                                skip = 0
                                continue
                            if fast == 1:
                                # the main view's chunks: setup, test and writes in clang vector
                                # code (frag_chunk8/16); -1: a lane for frag_weights (below)
                                if hi + 1 - base > 8:
                                    nf = frag_chunk16(zbuf, tbuf, bbuf, py * width + ix0 + base, wp.min(16, hi + 1 - base),
                                                      int(ix0 + base + 16 <= width), t, wp.float64(ix0 + base), wp.float64(o[0]), sxn,
                                                      minv, ny, Ws, Zs, zA, zK, zfromw, near, far, depth_code, CLIP, bary, zsafe)
                                    if nf >= 0:
                                        frags += nf
                                        skip = 1
                                        continue
                                nf = frag_chunk8(zbuf, tbuf, bbuf, py * width + ix0 + base, wp.min(8, hi + 1 - base),
                                                 int(ix0 + base + 8 <= width), t, wp.float64(ix0 + base), wp.float64(o[0]), sxn,
                                                 minv, ny, Ws, Zs, zA, zK, zfromw, near, far, depth_code, CLIP, bary, zsafe)
                                if nf >= 0:
                                    frags += nf
                                    continue
                            nx8 = wp.cw_mul(LANES8 + bc8(wp.float64(ix0 + base)) + ox, bc8(sxn)) - bc8(wp.float64(1.0))
                            u0 = nx8 * minv[0, 0] + cy0 + cc0
                            u1 = nx8 * minv[1, 0] + cy1 + cc1
                            u2 = nx8 * minv[2, 0] + cy2 + cc2
                            s8 = u0 + u1 + u2
                            rs = wp.cw_div(bc8(wp.float64(1.0)), s8)
                            g0 = wp.cw_mul(u0, rs)
                            g1 = wp.cw_mul(u1, rs)
                            g2 = wp.cw_mul(u2, rs)
                            W8 = g0 * Ws[0] + g1 * Ws[1] + g2 * Ws[2]
                            iW8 = wp.cw_div(bc8(wp.float64(1.0)), W8)
                            zn8 = wp.cw_mul(g0 * Zs[0] + g1 * Zs[1] + g2 * Zs[2], iW8)
                            zf8 = bc8(zA) - iW8 * zK
                            # the stored depth of the eight lanes, as vec8 too (the lane loop
                            # below then only tests and writes): the same operations as the
                            # scalar path, lane by lane (clamp = min(max())), so the same values
                            zs8 = zn8
                            if zfromw == 1:
                                zs8 = zf8
                            q8 = encode_depth8(wp.min(wp.max(bc8(wp.float64(0.5)) + zs8 * wp.float64(0.5), bc8(wp.float64(0.0))), bc8(wp.float64(1.0))), W8, near, far)
                            lo8 = wp.min(wp.min(g0, g1), g2)
                            for kk in range(wp.min(8, hi + 1 - base)):
                                px = ix0 + base + kk
                                if mask0 >= 0:
                                    if mask[mask0 + py * width + px] == 0:
                                        continue  # a cube-map texel no lookup reads this frame
                                idx = (py * width + px) * S + k
                                if wp.static(count):
                                    cnt[idx] = cnt[idx] + 1
                                lw0 = g0[kk]
                                lw1 = g1[kk]
                                lw2 = g2[kk]
                                q = q8[kk]
                                zq = zn8[kk]
                                slow = int(s8[kk] == wp.float64(0.0))
                                if wp.static(clip_near):
                                    if lo8[kk] < wp.float64(0.0):
                                        slow = 1
                                if slow == 1:  # clamped or degenerate: frag_weights decides
                                    ok, beta, Wq, zq, zr = frag_weights(minv, nx8[kk], ny, Ws, Zs, zA, zK)
                                    if ok == 0:
                                        continue
                                    zd = zq
                                    if zfromw == 1:
                                        zd = zr
                                    zw = wp.clamp(wp.float64(0.5) * zd + wp.float64(0.5), wp.float64(0.0), wp.float64(1.0))
                                    q = encode_depth(depth_code, zw, Wq, near, far)
                                    lw0 = beta[0]
                                    lw1 = beta[1]
                                    lw2 = beta[2]
                                if not (zq >= wp.float64(-1.000001) and zq <= wp.float64(1.000001)):
                                    continue  # depth clip (far plane; near with clipping='none')
                                if use_plane == 1:
                                    pw = wp.vec3(float(lw0), float(lw1), float(lw2))
                                    pp = pw[0] * p0 + pw[1] * p1 + pw[2] * p2
                                    sd = wp.dot(wp.vec3(plane[0], plane[1], plane[2]), pp) - plane[3]
                                    if sd * plane_side <= plane_eps:
                                        continue
                                frags += 1
                                if q < zbuf[idx]:
                                    zbuf[idx] = q
                                    tbuf[idx] = t
                                    if bary == 1:
                                        bbuf[idx] = wp.vec2(float(lw1), float(lw2))
                        continue
                    for mm in range(lo, hi + 1):
                        px = ix0 + mm
                        e0 = f0 + CT(mm) * d0
                        e1 = f1 + CT(mm) * d1
                        e2 = f2 + CT(mm) * d2
                        if wp.static(subpixel_bits == 0):
                            qx = CT(float(px) + o[0])
                            e0 = edge_fn(a1, b1, a2, b2, qx, qy)
                            e1 = edge_fn(a2, b2, a0, b0, qx, qy)
                            e2 = edge_fn(a0, b0, a1, b1, qx, qy)
                            if inside(e0, tl0) + inside(e1, tl1) + inside(e2, tl2) != 3:
                                continue
                        if mask0 >= 0:
                            if mask[mask0 + py * width + px] == 0:
                                continue  # a cube-map texel no lookup reads this frame
                        idx = (py * width + px) * S + k
                        if wp.static(count):
                            cnt[idx] = cnt[idx] + 1
                        nx = (wp.float64(px) + wp.float64(o[0])) * sxn - wp.float64(1.0)
                        ny = wp.float64(1.0) - (wp.float64(py) + wp.float64(o[1])) * syn
                        if det == wp.float64(0.0):
                            return  # (at the first covered sample, as before the hoist)
                        if wp.static(affine):
                            if bready == 0:
                                B0 = persp_weights(minv, h0[0], h0[1], h0[2])
                                B1 = persp_weights(minv, h1[0], h1[1], h1[2])
                                B2 = persp_weights(minv, h2[0], h2[1], h2[2])
                                bready = 1
                        ok, beta, Wp, zn, zf = frag_weights(minv, nx, ny, Ws, Zs, zA, zK)
                        if ok == 0:
                            continue
                        if not (zn >= wp.float64(-1.000001) and zn <= wp.float64(1.000001)):
                            continue  # depth clip (far plane; near with clipping='none')
                        if zfromw == 1:
                            zn = zf
                        zw = wp.clamp(wp.float64(0.5) * zn + wp.float64(0.5), wp.float64(0.0), wp.float64(1.0))
                        if wp.static(depth_code == 4):
                            if ortho == 1:
                                Wp = near + zw * (far - near)  # directional: depth along the light
                            else:
                                # point light: distance to the light (plane.xyz), so the bias's
                                # slope term is the angle to the light ray, on every cube face
                                bw = wp.vec3(float(beta[0]), float(beta[1]), float(beta[2]))
                                pl = bw[0] * p0 + bw[1] * p1 + bw[2] * p2
                                Wp = wp.float64(wp.length(pl - wp.vec3(plane[0], plane[1], plane[2])))
                        q = encode_depth(depth_code, zw, Wp, near, far)
                        if use_plane == 1:
                            pw = wp.vec3(float(beta[0]), float(beta[1]), float(beta[2]))
                            pp = pw[0] * p0 + pw[1] * p1 + pw[2] * p2
                            sd = wp.dot(wp.vec3(plane[0], plane[1], plane[2]), pp) - plane[3]
                            if sd * plane_side <= plane_eps:
                                continue
                        frags += 1
                        if q < zbuf[idx]:
                            zbuf[idx] = q
                            if wp.static(depth_code == 4):
                                continue  # shadow maps keep depth only
                            tbuf[idx] = t
                            if wp.static(affine):
                                l0 = wp.float64(e0) / farea
                                l1 = wp.float64(e1) / farea
                                l2 = wp.float64(e2) / farea
                                beta = l0 * B0 + l1 * B1 + l2 * B2
                            if bary == 1:
                                bbuf[idx] = wp.vec2(float(beta[1]), float(beta[2]))
        if frags > 0:
            stats[band * 4 + 2] += frags

    @wp.kernel(enable_backward=False, module="unique")
    def raster(clip: wp.array(dtype=V4), tri: wp.array(dtype=wp.vec3i),
               rows: wp.array(dtype=wp.vec4i), world: wp.array(dtype=wp.vec3), view: View,
               y0: int, y1: int, stats: wp.array(dtype=wp.int32), band: int, start: int,
               end: int, chunk: int):
        # a thread per `chunk` triangles (kernel-thread entry costs: package docstring)
        t0 = start + wp.tid() * chunk
        for t in range(t0, wp.min(t0 + chunk, end)):
            r = rows[t]  # from bin_kernel: the rows this triangle may touch
            if r[1] < y0 or r[0] >= y1:
                continue
            if view.mask0 >= 0:
                # masked views (cube-map texels read this frame, a planar pass's stencil): a
                # triangle whose box (bin_kernel's rows and columns) holds no masked pixel
                # would write nothing; skip it before its setup
                if masked_box(view.mask, view.mask0, view.width, wp.max(r[0], y0), wp.min(r[1], y1 - 1),
                              wp.max(r[3] & 0xFFFF, view.x0), wp.min(r[3] >> 16, view.x1), 0) == 0:
                    continue
            iv = tri[t]
            raster_tri(t, iv, clip[iv[0]], clip[iv[1]], clip[iv[2]], world, view, y0, y1, stats, band, r[2])

    return raster



COARSE_MAX = wp.constant(64)  # box sizes (pixels) up to which the coarse test reads each mark


@wp.func
def masked_box(mask: wp.array(dtype=wp.int32), mask0: int, width: int, ya: int, yb: int, xa: int,
               xb: int, stamp: int) -> int:
    """1 when a pixel of rows [ya, yb] x columns [xa, xb] is marked (mask[mask0 + y * width + x]
    != 0, or == stamp when stamp != 0), or when the box is larger than COARSE_MAX (not tested:
    the per-fragment tests decide); 0 when none is (the triangle there can write nothing)."""
    if (yb - ya + 1) * (xb - xa + 1) > COARSE_MAX:
        return 1
    for py in range(ya, yb + 1):
        row = mask0 + py * width
        for px in range(xa, xb + 1):
            m = mask[row + px]
            if stamp == 0:
                if m != 0:
                    return 1
            elif m == stamp:
                return 1
    return 0


@wp.func
def first_tile(tile_list: wp.array(dtype=wp.int32), start: int, count: int, col: int) -> int:
    """Binary search of a row of tiles' sorted list (shadow_map.tile_lists): the first k in
    [0, count) whose column is >= col (count if none). A linear scan cost O(marked tiles)
    per row of tiles of every triangle."""
    lo = int(0)
    hi = count
    while lo < hi:
        mid = (lo + hi) / 2
        if tile_list[start + mid] < col:
            lo = mid + 1
        else:
            hi = mid
    return lo


@wp.func
def depth_planes(m: wp.mat33d, Zs: wp.vec3d):
    """The shadow raster's two screen-linear planes of a triangle: u = M^-1 (nx, ny, 1) sums to
    1/w and dots with the clip z's to z_ndc. Returns (det, sX, sY, sC, zX, zY, zC)."""
    minv, det = inverse33(m)
    one = wp.vec3d(wp.float64(1.0), wp.float64(1.0), wp.float64(1.0))
    cx = wp.vec3d(minv[0, 0], minv[1, 0], minv[2, 0])
    cy = wp.vec3d(minv[0, 1], minv[1, 1], minv[2, 1])
    cc = wp.vec3d(minv[0, 2], minv[1, 2], minv[2, 2])
    return det, wp.dot(cx, one), wp.dot(cy, one), wp.dot(cc, one), wp.dot(cx, Zs), wp.dot(cy, Zs), wp.dot(cc, Zs)


@wp.func
def plane_depth(nx: wp.float64, ny: wp.float64, ny2: wp.float64, sX: wp.float64, sY: wp.float64,
                sC: wp.float64, zX: wp.float64, zY: wp.float64, zC: wp.float64, ortho: int,
                near: wp.float64, far: wp.float64):
    """(hit, stored distance) of a shadow texel from the depth planes: 0 outside the depth range."""
    zn = zX * nx + zY * ny + zC
    if not (zn >= wp.float64(-1.000001) and zn <= wp.float64(1.000001)):
        return 0, wp.float64(0.0)
    if ortho == 1:
        zw = wp.clamp(wp.float64(0.5) * zn + wp.float64(0.5), wp.float64(0.0), wp.float64(1.0))
        return 1, near + zw * (far - near)
    s = sX * nx + sY * ny + sC  # 1/w
    if s <= wp.float64(0.0):
        return 0, wp.float64(0.0)
    return 1, wp.sqrt(ny2 + nx * nx) / s


@lru_cache(maxsize=None)
def shadow_kernel(subpixel_bits: int, clip_near: bool):
    """The depth-only raster kernel of shadow-map faces (one sample per texel, at its centre).

    Same coverage as ``raster_kernel`` (clipping, snapping, orientation, top-left rule, exact
    edge tests), but cheap per texel: the edge functions step along a row (exact: snapped
    values are integers held in float64), each row visits only its span [first, last] solved
    from the edge functions (then tested exactly), and depth comes from two screen-linear planes
    (1/w and z_ndc, from M^-1 of interpolate.py) instead of perspective weights. Stored depth
    (float32): distance to the light (point lights: w sqrt(1 + x_ndc^2 + y_ndc^2) on a 90-degree
    face), or depth along the light (directional). Writes only texels of columns [x0, x1]
    and rows [y0, y1) (the scissor of the texels shading will read) and, unless ``full``,
    only texels stamped this frame: rows of tiles, tiles and texels without the stamp are
    skipped (texel marks, shadow_map.py), so the cost follows the texels read."""
    CT = wp.float64 if subpixel_bits > 0 else wp.float32
    SCALE = float(2 ** subpixel_bits)
    INV_SCALE = 1.0 / SCALE
    SNAP = subpixel_bits > 0
    prologue = prologue_func(False, subpixel_bits, clip_near)

    @wp.func
    def snap(v: float) -> CT:
        q = CT(v)
        if wp.static(SNAP):
            q = wp.floor(q * CT(SCALE) + CT(0.5))
        return q

    @wp.func
    def shadow_tri(c0: wp.vec4, c1: wp.vec4, c2: wp.vec4, W: float, H: float, width: int,
                   x0: int, x1: int, y0: int, y1: int, near: wp.float64, far: wp.float64,
                   ortho: int, zbuf: wp.array(dtype=wp.float32), stats: wp.array(dtype=wp.int32),
                   band: int, noclip: int, texel_mark: wp.array(dtype=wp.int32),
                   row_mark: wp.array(dtype=wp.int32),
                   tile_list: wp.array(dtype=wp.int32), tile_count: wp.array(dtype=wp.int32),
                   stamp: int, full: int, tiles: int):
        ok, n, x, y, w, sx, sy = prologue(c0, c1, c2, W, H, noclip, stats, band)
        if ok == 0:
            return
        m = wp.mat33d(wp.float64(c0[0]), wp.float64(c1[0]), wp.float64(c2[0]),
                      wp.float64(c0[1]), wp.float64(c1[1]), wp.float64(c2[1]),
                      wp.float64(c0[3]), wp.float64(c1[3]), wp.float64(c2[3]))
        Zs = wp.vec3d(wp.float64(c0[2]), wp.float64(c1[2]), wp.float64(c2[2]))
        # the depth planes are set up at the first covered texel (most small triangles cover none)
        ready = int(0)
        sX = wp.float64(0.0)
        sY = wp.float64(0.0)
        sC = wp.float64(0.0)
        zX = wp.float64(0.0)
        zY = wp.float64(0.0)
        zC = wp.float64(0.0)
        dnx = wp.float64(2.0) / wp.float64(W)
        dny = wp.float64(2.0) / wp.float64(H)
        frags = int(0)
        for j in range(1, n - 1):
            a0 = snap(sx[0])
            b0 = snap(sy[0])
            a1 = snap(sx[j])
            b1 = snap(sy[j])
            a2 = snap(sx[j + 1])
            b2 = snap(sy[j + 1])
            area = edge_fn(a0, b0, a1, b1, a2, b2)
            if area == CT(0.0):
                continue
            if area < CT(0.0):
                ta = a1
                tb = b1
                a1 = a2
                b1 = b2
                a2 = ta
                b2 = tb
            tl0 = top_left(a1, b1, a2, b2)
            tl1 = top_left(a2, b2, a0, b0)
            tl2 = top_left(a0, b0, a1, b1)
            inv_scale = float(INV_SCALE)
            xmin = float(wp.min(wp.min(a0, a1), a2)) * inv_scale
            xmax = float(wp.max(wp.max(a0, a1), a2)) * inv_scale
            ymin = float(wp.min(wp.min(b0, b1), b2)) * inv_scale
            ymax = float(wp.max(wp.max(b0, b1), b2)) * inv_scale
            ix0 = wp.max(int(wp.floor(xmin)), x0)
            ix1 = wp.min(int(wp.floor(xmax)), x1)
            iy0 = wp.max(int(wp.floor(ymin)), y0)
            iy1 = wp.min(int(wp.floor(ymax)), y1 - 1)
            if ix0 > ix1:
                continue
            qx0 = snap(float(ix0) + 0.5)
            step = CT(SCALE)
            if wp.static(not SNAP):
                step = CT(1.0)
            # per-texel increments of the three edge functions along a row (exact integers)
            d0 = edge_fn(a1, b1, a2, b2, qx0 + step, CT(0.0)) - edge_fn(a1, b1, a2, b2, qx0, CT(0.0))
            d1 = edge_fn(a2, b2, a0, b0, qx0 + step, CT(0.0)) - edge_fn(a2, b2, a0, b0, qx0, CT(0.0))
            d2 = edge_fn(a0, b0, a1, b1, qx0 + step, CT(0.0)) - edge_fn(a0, b0, a1, b1, qx0, CT(0.0))
            nspan = ix1 - ix0
            if full == 0:
                # texel marks: the marked tiles of each row of tiles (the face's list, in column
                # order) that meet the bounding box, and in them the marked texels, each tested
                # exactly (the same integer edge values as the row walk below)
                for ty in range(iy0 / TILE, iy1 / TILE + 1):
                    for k in range(first_tile(tile_list, ty * tiles, tile_count[ty], ix0 / TILE), tile_count[ty]):
                        tc = tile_list[ty * tiles + k]
                        if tc > ix1 / TILE:
                            break
                        ma = wp.max(0, tc * TILE - ix0)
                        mb = wp.min(nspan, tc * TILE + TILE - 1 - ix0)
                        for py in range(wp.max(iy0, ty * TILE), wp.min(iy1, ty * TILE + TILE - 1) + 1):
                            if row_mark[py * tiles + tc] != stamp:
                                continue  # no marked texel in this row of the tile
                            qy = snap(float(py) + 0.5)
                            f0 = edge_fn(a1, b1, a2, b2, qx0, qy)
                            f1 = edge_fn(a2, b2, a0, b0, qx0, qy)
                            f2 = edge_fn(a0, b0, a1, b1, qx0, qy)
                            ny = wp.float64(1.0) - dny * (wp.float64(py) + wp.float64(0.5))
                            ny2 = wp.float64(1.0) + ny * ny
                            row = py * width + ix0
                            for mm in range(ma, mb + 1):
                                if texel_mark[row + mm] != stamp:
                                    continue
                                px = ix0 + mm
                                if wp.static(SNAP):
                                    if inside(f0 + CT(mm) * d0, tl0) + inside(f1 + CT(mm) * d1, tl1) + inside(f2 + CT(mm) * d2, tl2) != 3:
                                        continue
                                else:
                                    qx = CT(float(px) + 0.5)
                                    if inside(edge_fn(a1, b1, a2, b2, qx, qy), tl0) + inside(edge_fn(a2, b2, a0, b0, qx, qy), tl1) + inside(edge_fn(a0, b0, a1, b1, qx, qy), tl2) != 3:
                                        continue
                                if ready == 0:
                                    det, sX, sY, sC, zX, zY, zC = depth_planes(m, Zs)
                                    if det == wp.float64(0.0):
                                        return
                                    ready = 1
                                nx = dnx * (wp.float64(px) + wp.float64(0.5)) - wp.float64(1.0)
                                hit, D = plane_depth(nx, ny, ny2, sX, sY, sC, zX, zY, zC, ortho, near, far)
                                if hit == 0:
                                    continue
                                frags += 1
                                q = wp.float32(D)
                                i = row + mm
                                if q < zbuf[i]:
                                    zbuf[i] = q
                continue
            for py in range(iy0, iy1 + 1):
                qy = snap(float(py) + 0.5)
                f0 = edge_fn(a1, b1, a2, b2, qx0, qy)
                f1 = edge_fn(a2, b2, a0, b0, qx0, qy)
                f2 = edge_fn(a0, b0, a1, b1, qx0, qy)
                # the row's span, solved from the edge functions with a margin of one texel
                # (the exact test below decides)
                lo = int(0)
                hi = nspan
                if wp.static(SNAP):
                    lo, hi = row_span(f0, f1, f2, d0, d1, d2, nspan)
                if lo > hi:
                    continue
                if wp.static(SNAP):
                    # the exact ends of the span (a convex row: everything between is inside)
                    lo = trim_lo(f0, d0, tl0, f1, d1, tl1, f2, d2, tl2, lo, hi)
                    hi = trim_hi(f0, d0, tl0, f1, d1, tl1, f2, d2, tl2, lo, hi)
                if lo > hi:
                    continue
                if ready == 0:
                    det, sX, sY, sC, zX, zY, zC = depth_planes(m, Zs)
                    if det == wp.float64(0.0):
                        return
                    ready = 1
                ny = wp.float64(1.0) - dny * (wp.float64(py) + wp.float64(0.5))
                ny2 = wp.float64(1.0) + ny * ny
                row = py * width + ix0
                if wp.static(SNAP):
                    # eight texels at a time (plane_depth's operations as vec8: the square
                    # root's and divide's latency overlap), then per texel the test and write
                    cz = bc8(zY * ny)
                    cs = bc8(sY * ny)
                    for base in range(lo, hi + 1, 8):
                        nx8 = wp.cw_mul(bc8(dnx), LANES8 + bc8(wp.float64(ix0 + base) + wp.float64(0.5))) - bc8(wp.float64(1.0))
                        zn8 = nx8 * zX + cz + bc8(zC)
                        s8 = nx8 * sX + cs + bc8(sC)
                        D8 = wp.cw_div(sqrt8(bc8(ny2) + wp.cw_mul(nx8, nx8)), s8)
                        for kk in range(wp.min(8, hi + 1 - base)):
                            zn = zn8[kk]
                            if not (zn >= wp.float64(-1.000001) and zn <= wp.float64(1.000001)):
                                continue
                            D = D8[kk]
                            if ortho == 1:
                                zw = wp.clamp(wp.float64(0.5) * zn + wp.float64(0.5), wp.float64(0.0), wp.float64(1.0))
                                D = near + zw * (far - near)
                            elif s8[kk] <= wp.float64(0.0):
                                continue
                            frags += 1
                            q = wp.float32(D)
                            i = row + base + kk
                            if q < zbuf[i]:
                                zbuf[i] = q
                    continue
                for mm in range(lo, hi + 1):
                    px = ix0 + mm
                    if wp.static(not SNAP):
                        qx = CT(float(px) + 0.5)
                        e0 = edge_fn(a1, b1, a2, b2, qx, qy)
                        e1 = edge_fn(a2, b2, a0, b0, qx, qy)
                        e2 = edge_fn(a0, b0, a1, b1, qx, qy)
                        if inside(e0, tl0) + inside(e1, tl1) + inside(e2, tl2) != 3:
                            continue
                    nx = dnx * (wp.float64(px) + wp.float64(0.5)) - wp.float64(1.0)
                    hit, D = plane_depth(nx, ny, ny2, sX, sY, sC, zX, zY, zC, ortho, near, far)
                    if hit == 0:
                        continue
                    frags += 1
                    q = wp.float32(D)
                    i = row + mm
                    if q < zbuf[i]:
                        zbuf[i] = q
        if frags > 0:
            stats[band * 4 + 2] += frags

    @wp.kernel(enable_backward=False, module="unique")
    def shadow_raster(clip: wp.array(dtype=wp.vec4), tri: wp.array(dtype=wp.vec3i),
                      rows: wp.array(dtype=wp.vec4i), width: int, height: int, x0: int, x1: int,
                      y0: int, y1: int, near: wp.float64, far: wp.float64, ortho: int,
                      zbuf: wp.array(dtype=wp.float32), stats: wp.array(dtype=wp.int32), band: int,
                      start: int, texel_mark: wp.array(dtype=wp.int32), row_mark: wp.array(dtype=wp.int32),
                      tile_list: wp.array(dtype=wp.int32), tile_count: wp.array(dtype=wp.int32),
                      stamp: wp.array(dtype=wp.int32), full: int, tiles: int):
        t = start + wp.tid()
        r = rows[t]
        if r[1] < y0 or r[0] >= y1:
            return
        if full == 0:
            # coarse rejection: no marked texel in the triangle's box (bin_kernel's rows and
            # columns): a small box tests its texels' marks, a large one the marked tiles
            ya = wp.max(r[0], y0)
            yb = wp.min(r[1], y1 - 1)
            xa = wp.max(r[3] & 0xFFFF, x0)
            xb = wp.min(r[3] >> 16, x1)
            st = stamp[0]
            if (yb - ya + 1) * (xb - xa + 1) <= COARSE_MAX:
                # the rows' marks per tile column first (a load per row and tile: most boxes
                # end there), then each texel's
                if masked_box(row_mark, 0, tiles, ya, yb, xa / TILE, xb / TILE, st) == 0:
                    return
                if masked_box(texel_mark, 0, width, ya, yb, xa, xb, st) == 0:
                    return
            else:
                ca = (r[3] & 0xFFFF) / TILE
                cb = (r[3] >> 16) / TILE
                hit = int(0)
                for ty in range(ya / TILE, yb / TILE + 1):
                    k = first_tile(tile_list, ty * tiles, tile_count[ty], ca)
                    if k < tile_count[ty]:
                        if tile_list[ty * tiles + k] <= cb:
                            hit = 1
                            break
                if hit == 0:
                    return
        iv = tri[t]
        shadow_tri(clip[iv[0]], clip[iv[1]], clip[iv[2]], float(width), float(height), width,
                   x0, x1, y0, y1, near, far, ortho, zbuf, stats, band, r[2], texel_mark, row_mark,
                   tile_list, tile_count, stamp[0], full, tiles)

    return shadow_raster


@lru_cache(maxsize=None)
def bin_kernel(clip_near: bool, f64: bool = False):
    """Per triangle, the image rows it may touch (empty when culled): computed once per pass so
    that each row band skips the triangles of other bands for the price of one load. Triangles
    outside the scissor [x0, x1] x [y0, y1] (inclusive pixels) are culled. ``f64``: float64
    clip-space positions (the clipping predicate is then evaluated in float64, as raster's)."""
    F = wp.float64 if f64 else wp.float32
    V4 = wp.vec4d if f64 else wp.vec4
    plane_dist_ = clip_funcs(F)[0]

    @wp.kernel(enable_backward=False, module="unique")
    def bin_rows(clip: wp.array(dtype=V4), tri: wp.array(dtype=wp.vec3i),
                 tri_shape: wp.array(dtype=wp.int32), exclude_shape: int, width: int, height: int,
                 x0: int, y0: int, x1: int, y1: int, world: wp.array(dtype=wp.vec3),
                 cull: wp.array(dtype=wp.int32), eye: wp.vec3, ortho: int, fwd: wp.vec3,
                 centred: int, start: int, rows: wp.array(dtype=wp.vec4i)):
        t = start + wp.tid()
        empty = wp.vec4i(1, -1, 0, 0)  # r[1] < every y0: skipped by every band
        sh = tri_shape[t]
        if sh == exclude_shape:
            rows[t] = empty
            return
        iv = tri[t]
        g0 = clip[iv[0]]
        g1 = clip[iv[1]]
        g2 = clip[iv[2]]
        c0 = wp.vec4(float(g0[0]), float(g0[1]), float(g0[2]), float(g0[3]))
        c1 = wp.vec4(float(g1[0]), float(g1[1]), float(g1[2]), float(g1[3]))
        c2 = wp.vec4(float(g2[0]), float(g2[1]), float(g2[2]), float(g2[3]))
        if wp.static(clip_near):
            # outcodes: all three vertices outside one frustum plane -> nothing to draw
            if (c0[2] < -c0[3] and c1[2] < -c1[3] and c2[2] < -c2[3]) or (
                    c0[0] > c0[3] and c1[0] > c1[3] and c2[0] > c2[3]) or (
                    c0[0] < -c0[3] and c1[0] < -c1[3] and c2[0] < -c2[3]) or (
                    c0[1] > c0[3] and c1[1] > c1[3] and c2[1] > c2[3]) or (
                    c0[1] < -c0[3] and c1[1] < -c1[3] and c2[1] < -c2[3]):
                rows[t] = empty
                return
        if cull[sh] == 1:
            # back face of a closed convex shape seen from outside (the renderer decides when):
            # a front face is nearer on every ray through it, so it can never show
            p0 = world[iv[0]]
            nrm = wp.cross(world[iv[1]] - p0, world[iv[2]] - p0)
            v = fwd
            if ortho == 0:
                v = (p0 + world[iv[1]] + world[iv[2]]) / 3.0 - eye
            dv = wp.dot(nrm, v)
            if dv > 0.0 and dv * dv > 1.0e-6 * wp.dot(nrm, nrm) * wp.dot(v, v):
                rows[t] = empty
                return
        rows[t] = wp.vec4i(y0, y1, 0, x0 | (x1 << 16))  # conservative: needs clipping (or w <= 0)
        if c0[3] > 0.0 and c1[3] > 0.0 and c2[3] > 0.0:
            H = float(height)
            W = float(width)
            ya = (0.5 - 0.5 * c0[1] / c0[3]) * H
            yb = (0.5 - 0.5 * c1[1] / c1[3]) * H
            yc = (0.5 - 0.5 * c2[1] / c2[3]) * H
            xa = (c0[0] / c0[3] * 0.5 + 0.5) * W
            xb = (c1[0] / c1[3] * 0.5 + 0.5) * W
            xc = (c2[0] / c2[3] * 0.5 + 0.5) * W
            lo = wp.min(wp.min(ya, yb), yc)
            hi = wp.max(wp.max(ya, yb), yc)
            xl = wp.min(wp.min(xa, xb), xc)
            xh = wp.max(wp.max(xa, xb), xc)
            if centred == 1 and hi - lo < 1.0e6 and xh - xl < 1.0e6:
                # one sample per pixel at its centre: a bounding box between two centres (in x
                # or y) covers none (eps >> snapping (1/512 px) and float32 rounding)
                eps = 0.01 + 1.0e-6 * (wp.abs(xl) + wp.abs(xh) + wp.abs(lo) + wp.abs(hi))
                if wp.ceil(xl - 0.5 - eps) > wp.floor(xh - 0.5 + eps) or wp.ceil(lo - 0.5 - eps) > wp.floor(hi - 0.5 + eps):
                    rows[t] = empty
                    return
            # outside the scissor [x0, x1] x [y0, y1] (pixels; a margin of one for rounding)
            if hi < float(y0) - 1.0 or lo > float(y1) + 2.0 or wp.max(wp.max(xa, xb), xc) < float(x0) - 1.0 or wp.min(wp.min(xa, xb), xc) > float(x1) + 2.0:
                rows[t] = empty
            elif hi - lo < 1.0e6:
                # r[2] = 1: no vertex outside the near plane or the guard band, so the raster
                # kernels skip clipping (the same test as theirs, clip.py)
                inside = int(1)
                if wp.static(clip_near):
                    gx = F(1.0) + F(2.0 * GUARD_PX) / F(W)
                    gy = F(1.0) + F(2.0 * GUARD_PX) / F(H)
                    for k in range(5):
                        if plane_dist_(k, g0[0], g0[1], g0[2], g0[3], gx, gy) < F(0.0) or plane_dist_(
                                k, g1[0], g1[1], g1[2], g1[3], gx, gy) < F(0.0) or plane_dist_(
                                k, g2[0], g2[1], g2[2], g2[3], gx, gy) < F(0.0):
                            inside = 0
                # r[3]: the columns it may touch, packed (x_lo | x_hi << 16; widths < 2^15)
                # (clamped as floats first: no int overflow); used by the shadow raster
                cxa = wp.clamp(int(wp.floor(wp.clamp(xl, float(x0) - 2.0, float(x1) + 2.0))) - 1, x0, x1)
                cxb = wp.clamp(int(wp.floor(wp.clamp(xh, float(x0) - 2.0, float(x1) + 2.0))) + 1, x0, x1)
                rows[t] = wp.vec4i(wp.max(int(wp.floor(lo)) - 1, y0), wp.min(int(wp.floor(hi)) + 1, y1), inside,
                                   cxa | (cxb << 16))

    return bin_rows


def replay(cmds, key, kernel, dim: int, inputs, dim_varies: bool = False) -> None:
    """wp.launch, recorded once per key in ``cmds`` (a dict) and replayed after: packing the
    arguments of a launch costs tens of microseconds with the GIL held, a replay a few, which is
    what lets many small per-band launches run in parallel. ``inputs`` is a function returning
    the argument list; the key must name everything that varies but, with ``dim_varies``, the
    launch's size (set on the recorded launch when it changes; 0: nothing is launched).
    ``cmds=None``: plain launch."""
    if dim_varies and dim <= 0:
        return
    if cmds is None:
        wp.launch(kernel, dim=dim, inputs=inputs())
        return
    cmd = cmds.get(key)
    if cmd is None:
        cmd = wp.launch(kernel, dim=dim, inputs=inputs(), record_cmd=True)
        cmd.rastray_dim = dim
        cmds[key] = cmd
    elif dim_varies and cmd.rastray_dim != dim:
        cmd.set_dim(dim)
        cmd.rastray_dim = dim
    cmd.launch()


class RasterTarget:
    """The visibility buffer of one view: per sample stored depth, triangle index, weights
    (and a write counter when ``count``). Allocated once; ``band`` clears and rasterises rows."""

    def __init__(self, width: int, height: int, offsets: np.ndarray, *, count: bool = False,
                 depth_only: bool = False, zbuf=None, tbuf=None, bbuf=None):
        self.width, self.height = int(width), int(height)
        self.S = len(offsets)
        n = self.width * self.height * self.S
        self.offsets = wp.array(np.asarray(offsets, np.float32), dtype=wp.vec2)
        self.zbuf = zbuf if zbuf is not None else wp.empty(n, dtype=wp.float64)
        self.tbuf = tbuf if tbuf is not None else wp.empty(1 if depth_only else n, dtype=wp.int32)
        self.bbuf = bbuf if bbuf is not None else wp.empty(1 if depth_only else n, dtype=wp.vec2)
        self.cnt = wp.zeros(n if count else 1, dtype=wp.int32)
        # the raster's vector path loads and stores eight consecutive samples
        assert all(a.is_contiguous for a in (self.zbuf, self.tbuf, self.bbuf))
        self.depth_only = depth_only
        self.cmds = None  # a dict: launches recorded and replayed (``replay``)
        self._clears = {}  # (y0, y1) -> the buffers' views of those rows

    def clear(self, y0: int, y1: int) -> None:
        # Warp's native fill (a C loop, the GIL released): 0.11 ms for both buffers at 512^2,
        # a kernel with a thread per sample took 0.29 ms
        views = self._clears.get((y0, y1))
        if views is None:
            per_row = self.width * self.S
            a, b = y0 * per_row, y1 * per_row
            views = self._clears[(y0, y1)] = (self.zbuf[a:b], None if self.depth_only else self.tbuf[a:b])
        views[0].fill_(FAR)
        if views[1] is not None:
            views[1].fill_(-1)

    def raster(self, kernel, clip, tri, rows, world, y0: int, y1: int, *, near: float,
               far: float, stats, band: int, ortho: int = 0, zfromw: int = 0,
               plane=(0.0, 0.0, 0.0, 0.0), plane_side: float = 0.0, plane_eps: float = 0.0,
               ranges=None, mask=None, mask0: int = -1, cols=None, bary: int = 1) -> None:
        if mask is None:
            mask = self.cnt  # unused when mask0 < 0
        x0, x1 = cols if cols is not None else (0, self.width - 1)

        def view():
            v = View()
            v.offsets, v.S, v.width, v.height = self.offsets, self.S, self.width, self.height
            v.near, v.far, v.ortho, v.zfromw = float(near), float(far), int(ortho), int(zfromw)
            v.use_plane = int(plane_side != 0.0)
            v.plane = wp.vec4(*[float(x) for x in plane])
            v.plane_side, v.plane_eps = float(plane_side), float(plane_eps)
            v.zbuf, v.tbuf, v.bbuf, v.cnt, v.mask, v.mask0 = self.zbuf, self.tbuf, self.bbuf, self.cnt, mask, int(mask0)
            v.x0, v.x1 = int(x0), int(x1)
            v.bary = int(bary)
            return v

        for t0, t1 in ranges if ranges is not None else [(0, tri.shape[0])]:
            # a target belongs to one view: the key is what varies between its launches
            replay(self.cmds, ("raster", id(kernel), y0, y1, x0, x1, band, t0, t1), kernel, -(-(t1 - t0) // TRI_CHUNK_N), lambda: [
                clip, tri, rows, world, view(), int(y0), int(y1), stats, int(band), int(t0), int(t1), TRI_CHUNK_N])


@dataclass
class RasterResult:
    """What :func:`rasterize` returns; arrays are (H, W, S) with S samples per pixel."""

    count: np.ndarray | None   # fragments generated per sample (coverage writes), int32
    depth: np.ndarray          # view depth decoded from the z-buffer (inf: nothing drawn)
    stored: np.ndarray         # the raw stored z-buffer values (format-ordered float64)
    prim: np.ndarray           # index of the triangle kept per sample, -1 if none
    weights: np.ndarray        # (H, W, S, 3) barycentric weights of that triangle
    stats: dict


def rasterize(positions_clip, indices, width: int, height: int, settings=None, *,
              count_writes: bool = True, near: float = 0.01, far: float = 1000.0,
              threads: int | None = None, z_from_w: bool = False) -> RasterResult:
    """Rasterise triangles given in clip space (OpenGL convention, (N, 4) positions, (T, 3)
    indices) into a width x height image with the samples of ``settings.spp`` (shared pattern),
    honouring ``depth_format`` (``float64``: the positions stay float64 through clipping and
    setup), ``interpolation``, ``subpixel_bits``, ``clipping``.
    ``near``/``far`` are the projection's planes (to decode depth). ``z_from_w``: the positions
    come from the standard perspective matrix with these planes, so window z is computed from w
    (as the renderer does: better conditioned than the float32 clip z). The stability suite
    relies on this signature: keep it."""
    from concurrent.futures import ThreadPoolExecutor

    from rastray.scenes import sample_offsets

    from .interpolate import decode_np
    from .settings import RasterizerSettings

    init()
    s = settings if settings is not None else RasterizerSettings()
    code = DEPTH_CODES[s.depth_format]
    f64 = code == DEPTH_CODES["float64"]  # float64 depth: float64 positions all the way
    pc = np.ascontiguousarray(np.asarray(positions_clip, np.float64 if f64 else np.float32).reshape(-1, 4))
    idx = np.ascontiguousarray(np.asarray(indices, np.int32).reshape(-1, 3))
    if len(idx) and (idx.min() < 0 or idx.max() >= len(pc)):
        raise ValueError("indices out of range")
    offs = sample_offsets(s.spp)
    tgt = RasterTarget(width, height, offs, count=count_writes)
    code = DEPTH_CODES[s.depth_format]
    kern = raster_kernel(code, s.interpolation == "affine", s.subpixel_bits,
                         s.clipping == "near", bool(count_writes), f64)
    clip = wp.array(pc, dtype=wp.vec4d if f64 else wp.vec4)
    tri = wp.array(idx, dtype=wp.vec3i)
    shape = wp.zeros(len(idx), dtype=wp.int32)
    world = wp.zeros(len(pc), dtype=wp.vec3)
    from .. import tiles
    nthreads = threads or s.num_threads
    bands = tiles.split_rows(height, nthreads * (4 if nthreads > 1 else 1))
    stats = wp.zeros(4 * len(bands), dtype=wp.int32)

    rows = wp.empty(max(1, len(idx)), dtype=wp.vec4i)

    def job(i):
        y0, y1 = bands[i]
        tgt.clear(y0, y1)
        tgt.raster(kern, clip, tri, rows, world, y0, y1, near=near, far=far, stats=stats, band=i,
                   zfromw=int(z_from_w))

    if len(idx):
        wp.launch(bin_kernel(s.clipping == "near", f64), dim=len(idx),
                  inputs=[clip, tri, shape, -2, width, height, 0, 0, width - 1, height - 1, world,
                          wp.zeros(1, dtype=wp.int32), wp.vec3(), 0, wp.vec3(),
                          int(np.array_equal(offs, [[0.5, 0.5]])), 0, rows])
        job(0)  # first launch from one thread: the kernel's module loads (compiles) once
        with ThreadPoolExecutor(nthreads) as ex:
            list(ex.map(job, range(1, len(bands))))
    else:
        for y0, y1 in bands:
            tgt.clear(y0, y1)
    S = tgt.S
    shp = (height, width, S)
    stored = tgt.zbuf.numpy().reshape(shp)
    prim = tgt.tbuf.numpy().reshape(shp)
    b = np.where((prim >= 0)[..., None], tgt.bbuf.numpy().reshape(shp + (2,)), 0.0)
    weights = np.concatenate([1.0 - b.sum(-1, keepdims=True), b], axis=-1)
    depth = np.where(stored >= FAR, np.inf, decode_np(code, np.minimum(stored, 1.0), near, far))
    st = stats.numpy().reshape(-1, 4).sum(0)
    return RasterResult(count=tgt.cnt.numpy().reshape(shp) if count_writes else None,
                        depth=depth, stored=stored, prim=prim, weights=weights,
                        stats={"clipped": int(st[0]), "dropped": int(st[1]), "fragments": int(st[2])})
