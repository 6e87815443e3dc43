"""Embree peer renderer: Whitted ray tracing with Embree 4 (through ``embreex``) and shading in
vectorised numpy, registered as ``embree``.

Embree answers the ray queries -- closest hits for camera and mirror rays, occlusion queries for
shadow rays -- on one float32 triangle BVH of every mesh (``RTC_SCENE_FLAG_ROBUST`` by default);
numpy shades under the shared Whitted model (trace.py's docstring), with the Warp raytracer's ray
offsets and the scene model's sample positions and texture conventions. Meshes only: a scene
with analytic spheres is ``unsupported`` (they are never tessellated in secret). Embree is
float32 only; ``origin="camera"`` shifts the scene by -eye in float64 first (as the reference
does), which keeps a scene 1e5 from the origin at 117 dB against itself at the origin (30.8 dB
in world coordinates, the same as warp_raytracer's float32).

Both cores, by processes: embreex's ``run`` is a single-threaded Cython loop that keeps the GIL
(measured: two threads over halves of 4e5 rays take 1.0x the wall time of one, at 1.2x the
CPU time), so ``threads`` counts worker *processes* (pool.py), each with its own BVH, started
in setup() and fed one message per frame; ``threads=1`` renders in the calling process.

Low-level API (the stability suite's ray-level entry point, like warp_raytracer's)::

    trace(positions, indices, origins, directions, *, robust=True) -> dict(t, prim, u, v)

Files: ``settings`` (the knobs), ``packed`` (scene -> arrays), ``trace`` (queries + shading of
row bands), ``pool`` / ``_worker`` (the processes), ``renderer`` (the Renderer).
"""
from rastray.impls.base import register

from .renderer import EmbreeRenderer
from .settings import EmbreeSettings
from .trace import trace

register(EmbreeRenderer)

__all__ = ["EmbreeRenderer", "EmbreeSettings", "trace"]
