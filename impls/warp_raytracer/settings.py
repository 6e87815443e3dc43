"""Settings of the Warp raytracer: the knobs, their defaults, what each one trades."""
from __future__ import annotations

from dataclasses import dataclass

from rastray.impls.base import Settings, choice


@dataclass(frozen=True)
class RaytracerSettings(Settings):
    """Settings of ``warp_raytracer`` (and of :func:`rastray.impls.warp_raytracer.trace`).

    ===========  =====  ============  ==============================================================
    field        type   default       what it trades
    ===========  =====  ============  ==============================================================
    spp          int    1             samples per pixel on the shared n x n pattern (anti-aliasing
                                      for time); AOVs come from one extra pixel-centre ray if > 1
    threads      int    0             row-band worker threads (0 = every core)
    max_depth    int    8             mirror bounces followed; a path needing more returns 0
                                      (deeper mirror-in-mirror for time)
    intersector  str    "watertight"  "watertight" (Woop et al. 2013: no ray leaks through shared
                                      edges/vertices) or "moller_trumbore" (Cramer's rule on
                                      [D, B-A, C-A]: a little cheaper, can leak on edges)
    accel        str    "bvh8"        "bvh8": the binned-SAH BVH collapsed to 8-wide nodes whose
                                      children's boxes are tested at once in SIMD (Embree's node
                                      layout), leaves of <= 2 triangles; every precision and
                                      intersector; hits identical to "bvh" and "none" (same slab
                                      and triangle tests, ties to the lower triangle index);
                                      1.04-1.6x faster than "bvh" (issue 15; a tree too deep for
                                      its 64-entry stack falls back to "bvh", stats say so);
                                      "bvh": the binary SAH BVH itself (conservative slab test:
                                      with the watertight test no ray leaks), leaves of <= 4;
                                      "wp_mesh": Warp's wp.Mesh (its BVH + Woop test; float32
                                      watertight only, other combinations use "bvh"): faster
                                      build, but its slab test is not conservative, so rays
                                      through shared vertices can leak; "none": brute force
                                      (validation, tiny scenes)
    precision    str    "float32"     "float64" computes rays, hits and shading in double: stays
                                      accurate far from the origin, at about 2x the time (the
                                      Frame is float32 either way)
    ray_offset   str    "scale_aware" how shadow/reflection rays leave a surface: "epsilon" moves
                                      the origin ``ray_epsilon`` along the normal (scale dependent:
                                      acne or light leaks); "scale_aware" moves it by a few ulps of
                                      the hit point (Wachter & Binder, Ray Tracing Gems ch. 6)
    ray_epsilon  float  1e-4          the fixed offset of ``ray_offset="epsilon"`` (world units)
    packets      bool   True          trace 4 x 2-pixel blocks as packets of 8 rays, SIMD across
                                      the rays (``packet.py``; primary and shadow rays): the same
                                      frame to the bit, 1.7-2.7x faster on one core; used with
                                      "bvh8" at spp 1 without mirrors (other frames trace one ray
                                      per Warp thread; ``stats()["packets"]`` says which)
    ===========  =====  ============  ==============================================================
    """

    max_depth: int = 8
    intersector: str = choice("watertight", {"watertight", "moller_trumbore"})
    accel: str = choice("bvh8", {"bvh8", "bvh", "wp_mesh", "none"})
    precision: str = choice("float32", {"float32", "float64"})
    ray_offset: str = choice("scale_aware", {"epsilon", "scale_aware"})
    ray_epsilon: float = 1e-4
    packets: bool = True

    def validate(self) -> None:
        super().validate()
        if self.max_depth < 0:
            raise ValueError(f"RaytracerSettings.max_depth: must be >= 0, got {self.max_depth}")
        if not self.ray_epsilon >= 0:
            raise ValueError(f"RaytracerSettings.ray_epsilon: must be >= 0, got {self.ray_epsilon}")
