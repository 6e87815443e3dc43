"""Warp raytracer: Whitted ray tracing in Warp kernels on the CPU, registered as ``warp_raytracer``.

Stages, one file each: ``camera`` (rays through the shared sample positions), ``intersect``
(sphere quadratic, Moller-Trumbore, watertight Woop), ``bvh`` (our BVH + brute force),
``geometry`` (upload, wp.Mesh, scene-level closest/occluded queries: one BVH traversal with a
static any-hit flag), ``shade`` (Whitted radiance, ray offsets), ``renderer`` (the Renderer),
``settings`` (the knobs). Materials, lights, textures and the uv rule, the BRDFs, light
incidence, the watertight test and Warp's start-up are shared with the rasterizer
(``rastray.impls.warp_common``).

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
