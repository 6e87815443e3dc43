"""Warp raytracer: Whitted ray tracing in Warp kernels on the CPU, registered as ``warp_raytracer``.

Stages, one file each: ``camera`` (rays through the shared sample positions), ``intersect``
(sphere quadratic, Moller-Trumbore, watertight Woop), ``bvh`` (our BVH + brute force),
``geometry`` (upload, wp.Mesh, scene-level closest/occluded queries: one BVH traversal with a
static any-hit flag), ``shade`` (Whitted radiance, ray offsets), ``renderer`` (the Renderer),
``settings`` (the knobs). Materials, lights, textures and the uv rule, the BRDFs, light
incidence, the watertight test and Warp's start-up are shared with the rasterizer
(``rastray.impls.warp_common``).

Speed (issue 15; measured with ``tests/bench/raytracer_speed.py`` and ``raytracer_profile.py``,
Warp 1.20.1, 2 shared cores): the BVH build is one compiled Warp kernel (``bvh_build``: 1e6
triangles in ~1.1 s, Mitsuba's scene build ~1.06 s, same process); traversal reads one packed
record per inner node (both children's boxes), leaf triangles straight from leaf-slot vertex
arrays, and the watertight test's per-ray half (axis permutation, shear: 3 divisions) once per
ray. What Warp's CPU backend does and does not do, measured (``tests/bench/raytracer_micro.py``:
one ray per thread, 64 cache-resident primitives; ``raytracer_profile.py``: stage by stage):

- a thread that does nothing costs 0.2-1.7 ns; launches, the thread pool, the camera ray and
  the AOV writes together cost ~40-55 ns per pixel: fixed costs are not what limits us;
- it compiles each thread's code as scalar C++ (clang -O2, -march=native; -O3 measured no
  faster): no SIMD across rays or across a node's boxes, so a slab test costs ~5-6 ns, a
  watertight triangle test ~6 ns and Moller-Trumbore ~4.5 ns on this machine, and a primary ray in box_room (5 inner
  nodes, 7.5 triangle tests per ray) ~170-250 ns on one core. Embree's 4/8-wide nodes test
  several boxes in one instruction; that is the gap to it (0.5-0.75x on visibility) and to
  Mitsuba's LLVM variant (packets of 8 rays, 0.2-0.26x lit), and no scalar layout closes it;
- a vector indexed by a variable (``pa[kx]``) is kept in memory, but reading the nine
  coordinates from a flat array instead measured 3-9% slower (more address arithmetic), so
  the vec3 form stays; wp.funcs are ``static`` C++ functions that clang inlines; arrays and
  structs are passed by value (a Geom struct copy per call: a few ns, not the bottleneck).

Low-level API (stable, used by the stability suite)::

    trace(positions, indices, origins, directions, *, intersector="watertight",
          precision="float32", accel="bvh", tmin=0.0, count_all=False) -> dict(t, prim, u, v, hits)
    trace_scene(scene, origins, directions, settings=None, *, tmin=0.0, count_all=False) -> same
    spawn_offset(p, n, d, settings) -> (N, 3) ray origins leaving a surface, as the renderer does
"""
from rastray.impls.base import register

from .renderer import WarpRaytracer
from .settings import RaytracerSettings
from .trace import spawn_offset, trace, trace_scene

register(WarpRaytracer)

__all__ = ["WarpRaytracer", "RaytracerSettings", "trace", "trace_scene", "spawn_offset"]
