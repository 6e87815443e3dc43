"""Warp raytracer: Whitted ray tracing in Warp kernels on the CPU, registered as ``warp_raytracer``.

Stages, one file each: ``camera`` (rays through the shared sample positions), ``intersect``
(sphere quadratic, Moller-Trumbore, watertight Woop), ``bvh`` (the binary SAH BVH + brute
force), ``bvh_build`` (its build kernel), ``bvh_wide`` (the default accel: that tree collapsed
to 8-wide SIMD nodes), ``geometry`` (upload, wp.Mesh, scene-level closest/occluded queries: one
traversal with a static any-hit flag), ``packet`` (8-ray packets over bvh8, SIMD across rays:
the default for frames of one sample without mirrors), ``shade`` (Whitted radiance, ray
offsets), ``renderer`` (the Renderer: the one-ray and the packet kernel), ``settings`` (the
knobs). Materials, lights, textures and the uv rule, the BRDFs, light incidence, the watertight
test, Warp's start-up and the SIMD lane operations are shared with the rasterizer
(``rastray.impls.warp_common``).

Speed (issue 15; ``tests/bench/raytracer_speed.py`` for the issue's table,
``raytracer_profile.py`` stage by stage, ``raytracer_simd_micro.py`` for SIMD; Warp 1.20.1,
2 shared cores). What Warp's CPU backend does and does not do, measured:

- it compiles a kernel with the host's CPU features (clang, ``-march=native``: AVX2, and
  AVX-512VL on the Intel machine of the earlier figures), one thread = one ray, scalar C++ per ray; but the component loops of
  fixed-length vector types are vectorised: a slab test of one ray against 8 boxes held as SoA
  ``wp.types.vector(length=8, dtype=float32)`` (lo_x ... hi_z) compiles to ``vsubps``/
  ``vmulps``/``vminps`` on ymm registers and costs 0.86 ns per box against 6.7 ns for the
  scalar vec3 slab test (7.8x, ``raytracer_simd_micro.py``). So ``accel="bvh8"``: Embree's
  8-wide node layout, collapsed from the binary SAH tree (``bvh_wide``);
- vectorisation is clang's choice, not a guarantee: an 8-wide watertight triangle test
  vectorises as arithmetic (5 ns per triangle with a horizontal reduction, 1.2-1.5 ns without),
  but its per-lane decisions (sign agreement, det != 0, tmin < t < tmax, the exact-zero
  recomputation), however written (branches, 0/1 masks, ``wp.sign``), make clang scalarise the
  whole test: 10 ns per triangle against 6.7 ns for the scalar test. Selecting a packet's
  coordinates by a per-ray axis index (``pa[kx]`` on vectors) costs a vector select each. So
  bvh8's leaves hold at most 2 triangles, tested with the scalar test: the SIMD box test culls;
- length-4 vectors vectorise worse than length-8 ones (clang unrolls them and re-packs them
  with shuffles); ``wp.min``/``wp.max`` follow C ``fmin`` (NaN-aware: a compare and a blend
  more per vector op); ``and``/``or`` compile to branches; no FMA contraction is emitted (one
  operation per C++ statement), so lane-for-lane vector arithmetic gives the scalar code's
  bits. Tried on bvh8 and measured no faster (within 5%): 4-wide nodes, depth-first node order,
  one 36-byte record per leaf triangle, near/far plane rows picked per ray (no min/max per
  axis), a full insertion sort of a node's hit children, reading node fields in place;
- a thread that does nothing costs 0.2-1.7 ns; launches, the thread pool, the camera ray and
  the AOV writes together cost ~37-45 ns per pixel and core; wp.funcs are ``static`` C++
  functions that clang inlines; arrays and structs are passed by value;
- SIMD across rays: Warp has no vector compare, and a lane mask written lane by lane
  (``m |= wp.where(a[l] <= b[l], 1 << l, 0)``) makes clang keep the whole computation scalar
  (8 rays x a node's 8 boxes: 351 ns per node, against 37 ns with a vector compare;
  ``raytracer_simd_micro.py``). Small ``wp.func_native`` snippets in clang's vector
  extensions (``rastray.impls.warp_common.simd``: a compare into a bit mask, min/max without
  Warp's NaN handling, horizontal min/max, lane selects) give Warp's CPU backend those
  operations, and with them ray packets pay (``packet``): 4 x 2-pixel blocks of 8 rays, one
  node fetch and one interval test of its 8 boxes against the whole packet, then the 8-lane box
  test of the boxes it keeps, the watertight test on 8 rays at once where they share a
  permutation. Same frames to the bit (``tests/test_packets.py``). How the mask is made
  matters: a loop over the lanes compiled, inside the render kernel, to shifts and an or-tree
  (17% of a lit frame's perf samples); a vector of bools stored as 8 bits is one ``movmsk``
  (lit frames 16-18% faster). Tried and measured slower: the watertight permutation by vector
  compares (+3-4%, also before the mask fix), the hits' barycentric divisions deferred to the
  end of the traversal (+12%: three more vectors carried through the loop), a branch-free
  flip of the shading normal (same).

The BVH build is one compiled Warp kernel (``bvh_build``: 1e6 triangles in ~1.0 s, Mitsuba's
scene build ~1.1-1.5 s, same process); bvh8 builds that tree and collapses it (one more
kernel). Cold compile of a render kernel: ~4.2 s with bvh8 (its build kernels included), the
packet kernel 1-1.5 s more. Per pixel and core (1 thread, 512^2, thread CPU time,
``raytracer_profile.py --old``; one ray per thread = the bvh8 kernel before packets, one run):

=============================  =====================  ===================  =====================
ns per pixel, one ray -> 8     camera + miss + AOVs   primary traversal    shading + shadow ray
=============================  =====================  ===================  =====================
box_room (34 triangles)        38.0 -> 24.2           85.4 -> 23.2         76.8 -> 45.9
ant (914 triangles)            36.9 -> 23.8           96.8 -> 27.0         92.0 -> 56.1
icosphere 1e6                  36.4 -> 23.8           259.5 -> 136.9       175.8 -> 105.1
=============================  =====================  ===================  =====================

On the latest machine (AMD EPYC Zen 3, AVX2 only, 2 cores), per pixel and core (same
measurement, the code at the start of the last round against the code now, interleaved in one
process; ``raytracer_profile.py --old``):

=======================  =====================  ===================  =====================  ==============
ns per pixel, 1 thread   camera + miss + AOVs   primary traversal    shading + shadow ray   total lit
=======================  =====================  ===================  =====================  ==============
box_room (34 tris)       34.1 -> 26.6           23.1 -> 18.6         45.8 -> 33.4           103.0 -> 78.6
ant (914)                34.2 -> 26.6           27.8 -> 19.6         45.1 -> 34.3           107.1 -> 80.5
icosphere 1e5            34.0 -> 26.5           67.0 -> 50.4         76.5 -> 62.4           177.5 -> 139.4
icosphere 1e6            34.3 -> 26.7           120.2 -> 110.7       122.5 -> 100.4         277.1 -> 237.9
=======================  =====================  ===================  =====================  ==============

What did it, each step with frames identical to the bit (``raytracer_ab_frames.py``): the
interval test of a node's boxes (camera rays first: the miss frame 32.2 -> 25.8 ns; shadow rays
too once the masks were one instruction), the masks themselves, hit lanes updated in vectors,
a lit hit's vertices read from its leaf slot (the arrays the traversal just read) instead of
``pos[tri[idx]]``. Earlier on this machine: camera rays as lane vectors (camera + miss + AOVs
38.7 -> 32.1 ns) and each triangle's unit normal computed once at upload
(``geometry.tri_normals_kernel``, the same bits). Left per lit pixel on the ant (perf with
line tables, ``-debug-info-kind=line-tables-only`` in ``wp.config.cpu_compiler_flags``): the
camera packet's traversal 35% of samples (the closest-hit updates' two divisions 6%), the
kernel's own code 27% (camera rays, the first-hit lane loop, AOV and rgb stores), the shadow
packets 16%, the hit surface 4%.

Against the field (``raytracer_speed.py``, 512^2, one process, quiet machine, wall time, ours on
2 threads; every timed call starts on an idle process, ``tests/bench/settle.py``): lit frames
1.11x / 1.42x / 1.19x the speed of Mitsuba's ``direct`` integrator drawing rgb only (ant,
box_room, icosphere 1e5: 10.9 / 10.8 / 18.5 ms against 12.2 / 15.4 / 22.0; per core, CPU time:
0.99x / 1.35x / 1.16x); visibility 3.7x / 4.1x / 1.8x Embree's speed (ant, box_room, icosphere
1e6; embreex traces on one thread; per core 1.9x / 2.2x / 0.99x); the bvh8 build of 1e6
triangles 0.77 s against Mitsuba's scene build 0.61 s (1.27x); 2 threads against 1 (lit
box_room) 1.88-1.96x: the row bands run as ``TilePool.map`` runs items (the calling thread takes
bands too, the helper is woken off its CPU: with the caller waiting on two pool threads, Linux
often put both on one vCPU, 1.1-1.8x), heaviest band first (``renderer.BANDS_PER_THREAD``).
Earlier tables (0.40-0.51x lit) timed ours right after Mitsuba, whose Dr.Jit pool keeps
spinning 15-20 ms of CPU after ``mi.render`` returns: ours then ran on one free core.

Low-level API (stable, used by the stability suite)::

    trace(positions, indices, origins, directions, *, intersector="watertight",
          precision="float32", accel="bvh8", tmin=0.0, count_all=False) -> dict(t, prim, u, v, hits)
    trace_scene(scene, origins, directions, settings=None, *, tmin=0.0, count_all=False) -> same
    spawn_offset(p, n, d, settings) -> (N, 3) ray origins leaving a surface, as the renderer does
"""
from rastray.impls.base import register

from .renderer import WarpRaytracer
from .settings import RaytracerSettings
from .trace import spawn_offset, trace, trace_scene

register(WarpRaytracer)

__all__ = ["WarpRaytracer", "RaytracerSettings", "trace", "trace_scene", "spawn_offset"]
