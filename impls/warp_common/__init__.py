"""The Warp layer both Warp renderers shade through (``warp_raytracer``, ``warp_rasterizer``).

One file per concept:

* ``runtime``   -- :func:`init`: Warp started once, quietly, for every Warp user (renderers,
  the stability suite's low-level calls, the region masks' occlusion query);
* ``types``     -- :class:`Types`: the scalar/vector types of one precision (float32/float64);
* ``materials`` -- the per-shape material table and the light table (structs with named fields,
  named constants for the kinds), built from a ``Scene`` on the host;
* ``shading``   -- textures and the texture-coordinate rule (a mesh without uvs uses the
  triangle's barycentric coordinates as uv, as Mitsuba does), the BRDFs (Lambert, normalized
  Phong, mirror tint), light evaluation (incidence and irradiance of a delta light);
* ``triangle``  -- the watertight ray-triangle test (Woop, Benthin & Wald 2013);
* ``occlusion`` -- segment occlusion queries over a scene's meshes (the harness's shadow masks).

Idiom: **factories** (``functools.lru_cache`` functions keyed by hashable, frozen arguments such
as :class:`Types` and feature flags) that return ``wp.func`` / ``wp.struct`` / ``wp.kernel``
objects with unique names (:func:`named`). Module-level kernels would be the Warp examples' way
(STYLE.md), but both renderers specialise every kernel on compile-time values Warp's generic
``Any`` cannot carry: the precision (the raytracer's float64 mode needs float64 structs and
literals) and the scene's features (``wp.static`` branches on closure constants, so a scene pays
only for what it requires). A factory is a module-level definition called with those constants;
its product is cached, so each specialisation compiles once. The rule for both renderers: what a
scene or a setting specialises is made by a factory; the few kernels nothing specialises
(clearing a band, vertex transforms, shadow-map requests) stay plain module-level definitions,
since a factory without arguments would be the same thing.

Bit-for-bit: the formulas here are the raytracer's as they were (its frames are unchanged); the
rasterizer's shading now rounds as the raytracer does (ulp-level differences, see the report).
"""
from .runtime import NO_ADJOINT, init
from .types import F32, F64, Types, named, types_for

__all__ = ["init", "NO_ADJOINT", "Types", "F32", "F64", "types_for", "named"]
