"""Settings of the Warp rasterizer (the parameter table is the class docstring)."""
from __future__ import annotations

from dataclasses import dataclass

from rastray.impls.base import Settings, choice

DEPTH_FORMATS = ("float32", "reversed_float32", "unorm24", "float64")


@dataclass(frozen=True)
class RasterizerSettings(Settings):
    """Knobs of ``warp_rasterizer`` (``spp`` and ``threads`` come from ``rastray.impls.base.Settings``).

    ===============  =====  ===========  ===================================================
    field            type   default      what it trades
    ===============  =====  ===========  ===================================================
    depth_format     str    float32      z-buffer format: ``float32`` (window z in [0, 1], D3D
                                         style), ``reversed_float32`` (1 - z: reverse-Z),
                                         ``unorm24`` (24-bit fixed point), ``float64`` (clip
                                         positions, clipping and setup in float64 too, so
                                         nothing is rounded to float32 on the way). The
                                         depth AOV is decoded from the stored value, so its
                                         error *is* the format's resolution
    interpolation    str    perspective  ``perspective`` (correct) or ``affine`` (screen-space
                                         linear, the naive rasterizer's distortion) for depth
                                         AOV, colours, uvs and normals
    subpixel_bits    int    8            vertices and samples snapped to 1/2^bits pixel and
                                         edge functions evaluated exactly; 0 = float32 edge
                                         functions (no snapping)
    clipping         str    near         ``near``: homogeneous near-plane clipping (+ guard
                                         band); ``none``: divide by w blindly (shows what
                                         breaks: triangles behind the eye fold onto the image)
    tessellation     int    5            icosphere subdivision level for spheres: 20 * 4^level
                                         triangles (5 -> 20480, 3 -> 1280, 0 -> 20)
    shadows          str    shadow_map   ``none`` (lights never occluded) or ``shadow_map``
    shadow_map_size  int    1024         texels per side of every shadow map (point lights: 6
                                         cube faces of this size; float32 depth; per frame
                                         only the texels shading can read are rasterised)
    shadow_bias      float  1.0          in shadow-map texels: b = bias * texel footprint at the
                                         point * (pcf + 1) / 2 (world units) is both a normal
                                         offset of the lookup and a constant + slope-scaled
                                         depth bias b (1 + min(tan theta, 10)); shadow_map.py
    pcf              int    1            percentage-closer filter width in texels (1 = off)
    reflections      str    auto         ``none`` (mirrors black), ``planar`` (planar mirrors
                                         by a reflected render; curved ones black),
                                         ``cube_map`` (every mirror by a cube map from its
                                         centre), ``auto`` (planar for planar, cube for curved)
    cube_map_size    int    256          texels per cube-map face side
    max_depth        int    1            mirror bounces followed, counted as the raytracer
                                         counts them: a path that needs more is black (0:
                                         mirrors black). Planar mirrors: a reflected pass per
                                         path of mirrors up to this length, each drawn only
                                         inside its mirror's samples of the pass before (a
                                         stencil), so a level costs what it shows; at most
                                         ``reflections.MAX_PLANAR_PASSES`` passes. Curved
                                         mirrors: one cube-map level from the main view
                                         (>= 1); a curved mirror seen in any reflection is
                                         black
    ===============  =====  ===========  ===================================================
    """

    depth_format: str = choice("float32", DEPTH_FORMATS)
    interpolation: str = choice("perspective", ("perspective", "affine"))
    subpixel_bits: int = 8
    clipping: str = choice("near", ("near", "none"))
    tessellation: int = 5
    shadows: str = choice("shadow_map", ("none", "shadow_map"))
    shadow_map_size: int = 1024
    shadow_bias: float = 1.0
    pcf: int = 1
    reflections: str = choice("auto", ("none", "planar", "cube_map", "auto"))
    cube_map_size: int = 256
    max_depth: int = 1

    def validate(self) -> None:
        super().validate()
        name = type(self).__name__
        if not 0 <= self.subpixel_bits <= 12:
            raise ValueError(f"{name}.subpixel_bits: must be in 0..12 (0 = float), got {self.subpixel_bits}")
        if not 0 <= self.tessellation <= 8:
            raise ValueError(f"{name}.tessellation: must be in 0..8, got {self.tessellation}")
        if not 4 <= self.shadow_map_size <= 16384:
            raise ValueError(f"{name}.shadow_map_size: must be in 4..16384, got {self.shadow_map_size}")
        if not 4 <= self.cube_map_size <= 8192:
            raise ValueError(f"{name}.cube_map_size: must be in 4..8192, got {self.cube_map_size}")
        if self.shadow_bias < 0:
            raise ValueError(f"{name}.shadow_bias: must be >= 0, got {self.shadow_bias}")
        if self.max_depth < 0:
            raise ValueError(f"{name}.max_depth: must be >= 0, got {self.max_depth}")
        if not 1 <= self.pcf <= 15:
            raise ValueError(f"{name}.pcf: must be in 1..15, got {self.pcf}")
