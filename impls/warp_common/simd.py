"""Lane operations Warp's language lacks, for fixed-length vectors on the CPU (``wp.func_native``).

Warp compiles a CPU kernel with clang for the host (AVX2 / AVX-512VL here), and clang vectorises
the component loops of a ``wp.types.vector(length=8, ...)`` — until a per-lane decision needs a
scalar: Warp has no vector compare, so a lane mask is written ``m |= wp.where(a[l] <= b[l], 1 << l, 0)``
over the lanes, and ``wp.min``/``wp.max`` follow C ``fmin``/``fmax`` (a NaN operand is ignored:
two compares and two blends per lane op). Measured (``tests/bench/raytracer_simd_micro.py``,
one thread): eight rays against a wide node's eight boxes (the six slab planes as vectors over
the rays, the mask of the rays entering each box) cost 351 ns per node when written in Warp's
language (clang then keeps the whole test scalar: 5.5 ns per ray and box), and 37 ns with
:func:`lanes_le` (one vector compare into a bit mask), :func:`vmin`/:func:`vmax` (one vector op
each) and :func:`hmin`: 0.58 ns per ray and box, 9.4x. The ray packets of
``rastray.impls.warp_raytracer.packet`` rest on them.

How a mask is made matters as much as having one: written as ``r |= (m[i] & 1) << i`` over the
lanes, the compare's bit mask compiled to one ``vmovmskps`` in a small kernel but, inlined in
the raytracer's render kernel, to per-lane shifts and an or-tree (perf with line tables:
``lanes_lt``/``lanes_eq``/``lanes_le`` 17% of a lit frame's samples). Converting the compare to
a vector of bools (``ext_vector_type``) and storing its 8 bits gives the one instruction
everywhere: the raytracer's lit frames 1 thread 16-18% faster (ant 94.8 -> 79.1 ns a pixel,
box_room 93.5 -> 76.6, icosphere 1e5 163 -> 139), the same frames (both renderers).

The functions are clang vector-extension snippets (``__attribute__((vector_size))``, element-wise
compares and ``?:``, ``__builtin_shufflevector``): no intrinsics, so they compile for any x86 or
ARM host clang targets; on a host without 256-bit vectors clang splits them. CPU only (the
project's renderers run on the CPU).

Semantics differ from Warp's built-ins only for NaN: ``vmin(a, b)`` is ``a < b ? a : b`` lane by
lane (a NaN in ``a`` gives ``b``, a NaN in ``b`` gives ``b``), so callers use them where no lane
can be NaN (the slab test with ``bvh.safe_inverse``: every plane distance is finite or +-inf).
"""
import warp as wp

LANES = 8


def _ctype(real) -> tuple[str, int]:
    if real == wp.float32:
        return "float", 4
    if real == wp.float64:
        return "double", 8
    raise TypeError(f"simd: float32 or float64 lanes, got {real}")


def _head(real, names) -> str:
    c, size = _ctype(real)
    nb = LANES * size
    lines = [f"typedef {c} vr __attribute__((vector_size({nb})));"]
    for n in names:
        lines += [f"vr v{n};", f"__builtin_memcpy(&v{n}, &{n}, {nb});"]
    return "\n".join(lines) + "\n"


def _snippets(real) -> dict:
    c, size = _ctype(real)
    nb = LANES * size
    out = f"wp::vec_t<{LANES}, wp::{'float32' if size == 4 else 'float64'}> out;\n" \
          f"__builtin_memcpy(&out, &r, {nb});\nreturn out;\n"
    itype = "int" if size == 4 else "long long"
    # the compare's lanes as a vector of bools, stored as LANES bits: clang lowers it to one
    # movmsk (x86; the loop ``r |= (m[i] & 1) << i`` became shifts and an or-tree inside the
    # render kernel: 17% of a lit frame's samples)
    mask = (f"typedef {itype} vm __attribute__((vector_size({nb})));\n"
            f"typedef bool vbits __attribute__((ext_vector_type({LANES})));\n"
            "vm m = va OP vb;\n"
            "vbits bits = __builtin_convertvector(m, vbits);\n"
            "unsigned char r;\n__builtin_memcpy(&r, &bits, 1);\nreturn (int)r;\n")
    shuf = []
    step = LANES // 2
    while step >= 1:
        idx = ", ".join(str(i ^ step) for i in range(LANES))
        shuf.append(f"vr s{step} = __builtin_shufflevector(va, va, {idx});\nva = va OP s{step} ? va : s{step};")
        step //= 2
    red = "\n".join(shuf) + "\nreturn va[0];\n"
    return {"vmin": _head(real, "ab") + "vr r = va < vb ? va : vb;\n" + out,
            "vmax": _head(real, "ab") + "vr r = va > vb ? va : vb;\n" + out,
            "le": _head(real, "ab") + mask.replace("OP", "<="),
            "lt": _head(real, "ab") + mask.replace("OP", "<"),
            "eq": _head(real, "ab") + mask.replace("OP", "=="),
            "sqrt": _head(real, "a") + f"vr r;\nfor (int i = 0; i < {LANES}; ++i) r[i] = "
                    + ("__builtin_sqrtf" if size == 4 else "__builtin_sqrt") + "(va[i]);\n" + out,
            "select": (_head(real, "ab") + f"typedef {itype} vm __attribute__((vector_size({nb})));\n"
                       "vm bits = {" + ", ".join(str(1 << i) for i in range(LANES)) + "};\n"
                       f"vm sel = bits & ({itype})m;\nvr r = sel != 0 ? va : vb;\n" + out),
            "hmin": _head(real, "a") + red.replace("OP", "<"),
            "hmax": _head(real, "a") + red.replace("OP", ">")}


# Warp resolves a native stub's annotations in its module's globals: the stubs live here
V8F = wp.types.vector(length=LANES, dtype=wp.float32)
V8D = wp.types.vector(length=LANES, dtype=wp.float64)
_SF, _SD = _snippets(wp.float32), _snippets(wp.float64)


@wp.func_native(_SF["vmin"])
def vmin_f(a: V8F, b: V8F) -> V8F: ...
@wp.func_native(_SF["vmax"])
def vmax_f(a: V8F, b: V8F) -> V8F: ...
@wp.func_native(_SF["le"])
def lanes_le_f(a: V8F, b: V8F) -> int: ...
@wp.func_native(_SF["lt"])
def lanes_lt_f(a: V8F, b: V8F) -> int: ...
@wp.func_native(_SF["eq"])
def lanes_eq_f(a: V8F, b: V8F) -> int: ...
@wp.func_native(_SF["sqrt"])
def vsqrt_f(a: V8F) -> V8F: ...
@wp.func_native(_SF["select"])
def select_f(m: int, a: V8F, b: V8F) -> V8F: ...
@wp.func_native(_SF["hmin"])
def hmin_f(a: V8F) -> wp.float32: ...
@wp.func_native(_SF["hmax"])
def hmax_f(a: V8F) -> wp.float32: ...
@wp.func_native(_SD["vmin"])
def vmin_d(a: V8D, b: V8D) -> V8D: ...
@wp.func_native(_SD["vmax"])
def vmax_d(a: V8D, b: V8D) -> V8D: ...
@wp.func_native(_SD["le"])
def lanes_le_d(a: V8D, b: V8D) -> int: ...
@wp.func_native(_SD["lt"])
def lanes_lt_d(a: V8D, b: V8D) -> int: ...
@wp.func_native(_SD["eq"])
def lanes_eq_d(a: V8D, b: V8D) -> int: ...
@wp.func_native(_SD["sqrt"])
def vsqrt_d(a: V8D) -> V8D: ...
@wp.func_native(_SD["select"])
def select_d(m: int, a: V8D, b: V8D) -> V8D: ...
@wp.func_native(_SD["hmin"])
def hmin_d(a: V8D) -> wp.float64: ...
@wp.func_native(_SD["hmax"])
def hmax_d(a: V8D) -> wp.float64: ...


V8I = wp.types.vector(length=LANES, dtype=wp.int32)


@wp.func_native("typedef int vi __attribute__((vector_size(32)));\n"
                "vi va, vb;\n__builtin_memcpy(&va, &a, 32);\n__builtin_memcpy(&vb, &b, 32);\n"
                "vi bits = {" + ", ".join(str(1 << i) for i in range(LANES)) + "};\n"
                "vi r = (bits & m) != 0 ? va : vb;\n"
                "wp::vec_t<8, wp::int32> out;\n__builtin_memcpy(&out, &r, 32);\nreturn out;\n")
def select_i(m: int, a: V8I, b: V8I) -> V8I:
    """Lane l of a where bit l of m is set, else of b (vectors of LANES int32)."""
    ...


@wp.func_native("return __builtin_ctz((unsigned)m);")
def lowest_bit(m: int) -> int: ...


@wp.func_native("return __builtin_popcount((unsigned)m);")
def bit_count(m: int) -> int: ...


def lane_math(real=wp.float32):
    """(vsqrt, select) for vectors of LANES ``real``s: the lane-wise square root (correctly
    rounded, as ``wp.sqrt``) and ``select(m, a, b)``: lane l of a where bit l of m is set, else of b."""
    return (vsqrt_f, select_f) if _ctype(real)[1] == 4 else (vsqrt_d, select_d)


def ops(real=wp.float32):
    """(vmin, vmax, lanes_le, lanes_lt, lanes_eq, hmin, hmax) for vectors of LANES ``real``s:

    - ``vmin(a, b)``, ``vmax(a, b)``: lane-wise ``a < b ? a : b`` / ``a > b ? a : b``;
    - ``lanes_le(a, b)``, ``lanes_lt(a, b)``, ``lanes_eq(a, b)``: int, bit l set where
      ``a[l] <= b[l]`` (``<``, ``==``; IEEE: false where a lane is NaN);
    - ``hmin(a)``, ``hmax(a)``: the smallest / largest lane (a tree of shuffles).
    ``lowest_bit(m)``, ``bit_count(m)`` (module level): the index of m's lowest set bit
    (m != 0), the number of set bits."""
    _ctype(real)
    if real == wp.float32:
        return vmin_f, vmax_f, lanes_le_f, lanes_lt_f, lanes_eq_f, hmin_f, hmax_f
    return vmin_d, vmax_d, lanes_le_d, lanes_lt_d, lanes_eq_d, hmin_d, hmax_d
