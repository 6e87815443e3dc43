"""Settings of the OpenGL peer renderer (the parameter table is the class docstring)."""
from __future__ import annotations

from dataclasses import dataclass

from rastray.impls.base import Settings, choice


@dataclass(frozen=True)
class OpenGLSettings(Settings):
    """Knobs of ``opengl`` (``spp`` and ``threads`` come from ``rastray.impls.base.Settings``).

    The knobs it shares with ``warp_rasterizer`` keep its names, meanings and defaults, so the two
    rasterizers compare at equal settings.

    ===============  =====  ===========  ===================================================
    field            type   default      what it trades
    ===============  =====  ===========  ===================================================
    spp              int    1            samples per pixel on the shared n x n pattern: one
                                         jittered pass per sample, averaged; the AOVs come
                                         from one extra pixel-centre pass
    threads          int    0            not used: Mesa's llvmpipe picks its own threads
                                         (every core; ``LP_NUM_THREADS`` before the first
                                         context overrides it, per process)
    tessellation     int    5            icosphere subdivision level for spheres: 20 * 4^level
                                         triangles (5 -> 20480, 3 -> 1280, 0 -> 20)
    shadows          str    shadow_map   ``none`` (lights never occluded) or ``shadow_map``
    shadow_map_size  int    1024         texels per side of every shadow-map face (one float
                                         depth atlas per light; point lights: 6 faces in 3 x
                                         2, so at most 5461 here: above, ``unsupported``);
                                         every texel rendered every frame
    shadow_bias      float  1.0          in shadow-map texels, as ``warp_rasterizer``: b =
                                         bias * texel footprint * (pcf + 1) / 2 is a normal
                                         offset of the lookup and a constant + slope-scaled
                                         depth bias b (1 + min(tan theta, 10))
    pcf              int    1            percentage-closer filter width in texels (1 = off)
    reflections      str    auto         ``none`` (mirrors black), ``planar`` (planar mirrors
                                         by a reflected render to a texture; curved ones
                                         black), ``cube_map`` (every mirror by a cube map
                                         from its centre), ``auto`` (planar for planar, cube
                                         for curved)
    cube_map_size    int    256          texels per cube-map face side (six float textures
                                         per curved mirror, every texel drawn each frame)
    max_depth        int    2            mirror bounces; 0 = mirrors black. Only one level is
                                         rasterized: a mirror seen inside a reflection is black
    ===============  =====  ===========  ===================================================
    """

    tessellation: int = 5
    shadows: str = choice("shadow_map", ("none", "shadow_map"))
    shadow_map_size: int = 1024
    shadow_bias: float = 1.0
    pcf: int = 1
    reflections: str = choice("auto", ("none", "planar", "cube_map", "auto"))
    cube_map_size: int = 256
    max_depth: int = 2

    def validate(self) -> None:
        super().validate()
        name = type(self).__name__
        if not 0 <= self.tessellation <= 8:
            raise ValueError(f"{name}.tessellation: must be in 0..8, got {self.tessellation}")
        if not 4 <= self.shadow_map_size <= 16384:
            raise ValueError(f"{name}.shadow_map_size: must be in 4..16384, got {self.shadow_map_size}")
        if not 4 <= self.cube_map_size <= 8192:
            raise ValueError(f"{name}.cube_map_size: must be in 4..8192, got {self.cube_map_size}")
        if self.shadow_bias < 0:
            raise ValueError(f"{name}.shadow_bias: must be >= 0, got {self.shadow_bias}")
        if not 1 <= self.pcf <= 15:
            raise ValueError(f"{name}.pcf: must be in 1..15, got {self.pcf}")
        if self.max_depth < 0:
            raise ValueError(f"{name}.max_depth: must be >= 0, got {self.max_depth}")
