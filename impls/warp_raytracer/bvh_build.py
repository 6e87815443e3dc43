"""The binned SAH build as one compiled Warp kernel (Wald 2007, "On fast construction of
SAH-based bounding volume hierarchies"): top down, a work stack instead of recursion, one thread.

Why one Warp thread and not numpy: the level-by-level numpy build (``bvh.build(method="median")``
keeps it) pays a whole-array argsort and a dozen fancy-indexed gathers per level; at 1e6
triangles that was 10-14 s. Compiled scalar code touches each triangle twice per level (binning,
in-place partition) and needs no sort.

Per node: one pass bins the centroids on all three axes at once (``BINS`` bins, each bin the
float32 box of its triangles and a count); sweeps pick the plane of lowest
``area(L) * n(L) + area(R) * n(R)``; a second pass partitions the node's slots in place (two
pointers) and accumulates both children's exact boxes (float64 of the kernel's vertices: boxes
contain their triangles exactly) and centroid bounds. A node with at most ``leaf_size``
triangles is a leaf. Where SAH cannot split (every centroid in one point) or below
``sah_levels`` the slots are halved by index, so the depth stays <= sah_levels + log2(T / leaf).

Nodes come out in depth-first order, the left child right after its parent (better locality
in traversal than the level order of the numpy build).
"""
import functools

import numpy as np
import warp as wp

from ._types import NO_ADJOINT, init

BINS = 16


@functools.lru_cache(maxsize=None)
def _kernel():
    NB = BINS

    def sah_build(cent: wp.array(dtype=wp.vec3f), blo: wp.array(dtype=wp.vec3f),
                  bhi: wp.array(dtype=wp.vec3f), order: wp.array(dtype=wp.int32),
                  leaf_size: int, sah_levels: int,
                  cmin_n: wp.array(dtype=wp.vec3f), cmax_n: wp.array(dtype=wp.vec3f),
                  na: wp.array(dtype=wp.int32), nb: wp.array(dtype=wp.int32),
                  nn: wp.array(dtype=wp.int32), nd: wp.array(dtype=wp.int32),
                  st_s: wp.array(dtype=wp.int32), st_e: wp.array(dtype=wp.int32),
                  st_node: wp.array(dtype=wp.int32),
                  bin_lo: wp.array(dtype=wp.vec3f), bin_hi: wp.array(dtype=wp.vec3f),
                  bin_n: wp.array(dtype=wp.int32), right_area: wp.array(dtype=wp.float32),
                  info: wp.array(dtype=wp.int32)):
        # cent/blo/bhi/order are slot arrays: the partition moves the data with the index, so
        # every pass reads memory in order instead of gathering through ``order``
        ntri = order.shape[0]
        big = wp.float32(3.0e38)
        cmn = wp.vec3f(big, big, big)
        cmx = -cmn
        for k in range(ntri):
            cmn = wp.min(cmn, cent[k])
            cmx = wp.max(cmx, cent[k])
        cmin_n[0] = cmn
        cmax_n[0] = cmx
        nd[0] = 1
        nodes = int(1)
        maxdepth = int(0)
        sp = int(1)
        st_s[0] = 0
        st_e[0] = ntri
        st_node[0] = 0
        while sp > 0:
            sp -= 1
            s = st_s[sp]
            e = st_e[sp]
            node = st_node[sp]
            depth = nd[node]
            maxdepth = wp.max(maxdepth, depth)
            cnt = e - s
            if cnt <= leaf_size:
                na[node] = s
                nb[node] = 0
                nn[node] = cnt
                continue
            cmn = cmin_n[node]
            cmx = cmax_n[node]
            ext = cmx - cmn
            best_axis = int(-1)
            best_bin = int(0)
            scale = wp.vec3f(0.0, 0.0, 0.0)
            if depth < sah_levels and (ext[0] > 0.0 or ext[1] > 0.0 or ext[2] > 0.0):
                for ax in range(3):
                    if ext[ax] > 0.0:
                        scale[ax] = wp.float32(NB) * 0.99999 / ext[ax]
                for q in range(3 * NB):
                    bin_lo[q] = wp.vec3f(big, big, big)
                    bin_hi[q] = wp.vec3f(-big, -big, -big)
                    bin_n[q] = 0
                for k in range(s, e):
                    c = cent[k]
                    bl = blo[k]
                    bh = bhi[k]
                    for ax in range(3):
                        bi = wp.min(int((c[ax] - cmn[ax]) * scale[ax]), NB - 1)
                        q = ax * NB + bi
                        bin_lo[q] = wp.min(bin_lo[q], bl)
                        bin_hi[q] = wp.max(bin_hi[q], bh)
                        bin_n[q] = bin_n[q] + 1
                best = big
                for ax in range(3):
                    if ext[ax] > 0.0:
                        # right-to-left: area of bins i..NB-1 in right_area[i]
                        rl = wp.vec3f(big, big, big)
                        rh = wp.vec3f(-big, -big, -big)
                        for i in range(NB - 1, 0, -1):
                            q = ax * NB + i
                            rl = wp.min(rl, bin_lo[q])
                            rh = wp.max(rh, bin_hi[q])
                            dd = wp.max(rh - rl, wp.vec3f(0.0, 0.0, 0.0))
                            right_area[i] = dd[0] * dd[1] + dd[1] * dd[2] + dd[2] * dd[0]
                        ll = wp.vec3f(big, big, big)
                        lh = wp.vec3f(-big, -big, -big)
                        nl = int(0)
                        for i in range(NB - 1):
                            q = ax * NB + i
                            ll = wp.min(ll, bin_lo[q])
                            lh = wp.max(lh, bin_hi[q])
                            nl += bin_n[q]
                            nr = cnt - nl
                            if nl > 0 and nr > 0:
                                dd = wp.max(lh - ll, wp.vec3f(0.0, 0.0, 0.0))
                                al = dd[0] * dd[1] + dd[1] * dd[2] + dd[2] * dd[0]
                                cost = al * wp.float32(nl) + right_area[i + 1] * wp.float32(nr)
                                if cost < best:
                                    best = cost
                                    best_axis = ax
                                    best_bin = i
            # partition [s, e) in place (left = bins <= best_bin on best_axis; else the first
            # half by index) and the children's centroid bounds on the way
            mid = s + cnt // 2
            lmn = wp.vec3f(big, big, big)
            lmx = -lmn
            rmn = wp.vec3f(big, big, big)
            rmx = -rmn
            if best_axis >= 0:
                i = s
                j = e - 1
                while i <= j:
                    c = cent[i]
                    bi = wp.min(int((c[best_axis] - cmn[best_axis]) * scale[best_axis]), NB - 1)
                    if bi <= best_bin:
                        lmn = wp.min(lmn, c)
                        lmx = wp.max(lmx, c)
                        i += 1
                    else:
                        rmn = wp.min(rmn, c)
                        rmx = wp.max(rmx, c)
                        ti = order[i]
                        bl = blo[i]
                        bh = bhi[i]
                        order[i] = order[j]
                        cent[i] = cent[j]
                        blo[i] = blo[j]
                        bhi[i] = bhi[j]
                        order[j] = ti
                        cent[j] = c
                        blo[j] = bl
                        bhi[j] = bh
                        j -= 1
                mid = i
            else:
                for k in range(s, mid):
                    lmn = wp.min(lmn, cent[k])
                    lmx = wp.max(lmx, cent[k])
                for k in range(mid, e):
                    rmn = wp.min(rmn, cent[k])
                    rmx = wp.max(rmx, cent[k])
            left = nodes
            right = nodes + 1
            nodes += 2
            na[node] = left
            nb[node] = right
            nn[node] = 0
            nd[left] = depth + 1
            nd[right] = depth + 1
            cmin_n[left] = lmn
            cmax_n[left] = lmx
            cmin_n[right] = rmn
            cmax_n[right] = rmx
            # right pushed first: the left child is built next, so it follows its parent
            st_s[sp] = mid
            st_e[sp] = e
            st_node[sp] = right
            st_s[sp + 1] = s
            st_e[sp + 1] = mid
            st_node[sp + 1] = left
            sp += 2
        info[0] = nodes
        info[1] = maxdepth

    sah_build.__name__ = sah_build.__qualname__ = f"rt_sah_build_{NB}"
    return wp.kernel(sah_build, module="unique", module_options=NO_ADJOINT)


def prepare() -> None:
    """Compile (or load from Warp's cache) the build kernel, so a timed build does not include it."""
    global _PREPARED
    if not _PREPARED:  # one tiny build: the launch path itself (Module.load alone loaded it twice)
        box = np.zeros((2, 3))
        build_sah(box, box + 1.0, 1, 1)
        _PREPARED = True


_PREPARED = False


def build_sah(tlo: np.ndarray, thi: np.ndarray, leaf_size: int, sah_levels: int):
    """(lo, hi, a, b, n, order, depth) of a binned-SAH BVH over triangle boxes ``tlo``/``thi``
    (T, 3) float64 (exact boxes of the kernel's vertices).

    The kernel prices splits with float32 boxes; the node boxes are then reduced here, exactly,
    from ``tlo``/``thi``: leaves in one ``reduceat`` over the final order, inner nodes level by
    level from the deepest up (children always have higher indices and depths than parents)."""
    init()
    ntri = len(tlo)
    dev = "cpu"
    cap = max(1, 2 * ntri - 1)
    arr = functools.partial(wp.array, device=dev)
    order = arr(np.arange(ntri, dtype=np.int32), dtype=wp.int32)
    out = {k: wp.empty(cap, dtype=wp.int32, device=dev) for k in ("a", "b", "n", "d")}
    cmin_n = wp.empty(cap, dtype=wp.vec3f, device=dev)
    cmax_n = wp.empty(cap, dtype=wp.vec3f, device=dev)
    # the stack holds one pending sibling per level, plus the pair just pushed
    sdepth = sah_levels + 2 * int(np.ceil(np.log2(max(ntri, 2)))) + 4
    st = [wp.empty(sdepth, dtype=wp.int32, device=dev) for _ in range(3)]
    info = wp.zeros(2, dtype=wp.int32, device=dev)
    cent = arr((0.5 * (tlo + thi)).astype(np.float32), dtype=wp.vec3f)
    blo = arr(tlo.astype(np.float32), dtype=wp.vec3f)  # rounded boxes are good enough to price
    bhi = arr(thi.astype(np.float32), dtype=wp.vec3f)
    wp.launch(_kernel(), dim=1, device=dev,
              inputs=[cent, blo, bhi, order, int(leaf_size), int(sah_levels), cmin_n, cmax_n,
                      out["a"], out["b"], out["n"], out["d"], *st,
                      wp.empty(3 * BINS, dtype=wp.vec3f, device=dev),
                      wp.empty(3 * BINS, dtype=wp.vec3f, device=dev),
                      wp.empty(3 * BINS, dtype=wp.int32, device=dev),
                      wp.empty(BINS, dtype=wp.float32, device=dev), info])
    wp.synchronize_device(dev)
    nodes, depth = (int(x) for x in info.numpy())
    a, b, n, d = (out[k].numpy()[:nodes] for k in ("a", "b", "n", "d"))
    perm = order.numpy()
    lo = np.empty((nodes, 3))
    hi = np.empty((nodes, 3))
    leaves = np.flatnonzero(n > 0)
    leaves = leaves[np.argsort(a[leaves], kind="stable")]
    lo[leaves] = np.minimum.reduceat(tlo[perm], a[leaves], axis=0)
    hi[leaves] = np.maximum.reduceat(thi[perm], a[leaves], axis=0)
    inner = np.flatnonzero(n == 0)
    inner = inner[np.argsort(-d[inner], kind="stable")]
    bounds = np.flatnonzero(np.r_[True, d[inner][1:] != d[inner][:-1], True])
    for i0, i1 in zip(bounds[:-1], bounds[1:]):
        lvl = inner[i0:i1]
        lo[lvl] = np.minimum(lo[a[lvl]], lo[b[lvl]])
        hi[lvl] = np.maximum(hi[a[lvl]], hi[b[lvl]])
    return lo, hi, a, b, n, perm, depth
