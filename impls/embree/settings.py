"""Settings of the Embree peer renderer: the knobs, their defaults, what each one trades."""
from __future__ import annotations

from dataclasses import dataclass

from rastray.impls.base import Settings, choice


@dataclass(frozen=True)
class EmbreeSettings(Settings):
    """Settings of ``embree`` (Embree 4 through embreex, shading in numpy).

    ===========  =====  ============  ==============================================================
    field        type   default       what it trades
    ===========  =====  ============  ==============================================================
    spp          int    1             samples per pixel on the shared n x n pattern (anti-aliasing
                                      for time); AOVs come from one extra pixel-centre ray if > 1
    threads      int    0             worker *processes* tracing row bands (0 = every core; 1 =
                                      trace in the calling process). Processes, not threads:
                                      embreex's ``run`` holds the GIL (measured: two threads take
                                      the wall time of one), so only processes use both cores
    max_depth    int    8             mirror bounces followed; a path needing more returns 0
                                      (deeper mirror-in-mirror for time)
    robust       bool   True          Embree's ``RTC_SCENE_FLAG_ROBUST``: traversal without the
                                      fast paths that let rays slip through shared edges and
                                      vertices (watertight, like our default intersector);
                                      False is a little faster but leaks (measured: 800 of
                                      10248 rays aimed at an icosphere's vertices and edges)
    ray_offset   str    "scale_aware" how shadow/reflection rays leave a surface, as in
                                      ``warp_raytracer``: "epsilon" moves the origin
                                      ``ray_epsilon`` along the geometric normal; "scale_aware"
                                      moves each coordinate by 256 float32 ulps of itself (1/65536
                                      near 0; Wachter & Binder, Ray Tracing Gems ch. 6)
    ray_epsilon  float  1e-4          the fixed offset of ``ray_offset="epsilon"`` (world units)
    origin       str    "world"       where Embree's float32 coordinates are centred: "world"
                                      (the scene as given, like warp_raytracer's float32: far
                                      from the origin hits lose precision) or "camera" (the scene
                                      is shifted by -eye in float64 before Embree sees it, as the
                                      Mitsuba reference is: accurate wherever the scene sits)
    ===========  =====  ============  ==============================================================

    Embree traces in float32 only: there is no precision knob (``origin="camera"`` is the remedy
    for scenes far from the origin).
    """

    max_depth: int = 8
    robust: bool = True
    ray_offset: str = choice("scale_aware", {"epsilon", "scale_aware"})
    ray_epsilon: float = 1e-4
    origin: str = choice("world", {"world", "camera"})

    def validate(self) -> None:
        super().validate()
        if self.max_depth < 0:
            raise ValueError(f"EmbreeSettings.max_depth: must be >= 0, got {self.max_depth}")
        if not self.ray_epsilon >= 0:
            raise ValueError(f"EmbreeSettings.ray_epsilon: must be >= 0, got {self.ray_epsilon}")
