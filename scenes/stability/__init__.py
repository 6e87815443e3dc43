"""Stability sweeps: scenes and ray sets that push one quantity toward its extreme.

``rays`` holds ray sets with exact float64 answers (closed-mesh leaks, tiny/needle triangles,
grazing rays, secondary-ray self-intersection); ``generators`` holds scenes (far from the origin,
shadow acne, coplanar quads, near plane, affine floor, degenerate input) and the clip-space quads
of the fill-rule sweep; ``exact`` is the brute-force numpy intersector (float64 answers and a
float32 emulation of Moller-Trumbore and watertight). The sweep grids live in
``scenes/suites/stability.toml``; ``rastray.harness.stability`` runs them. Imports nothing from ``impls``
or ``harness``.
"""
from . import exact, generators, rays
from .exact import intersect, winding_number
from .generators import (affine_uv_error, coplanar_scene, degenerate_cases, depth_resolution,
                         far_scene, far_scenes, floor_scene, lit_far_scene, near_plane_scene, shadow_scene, shared_edge_quads,
                         uv_ramp_texture)
from .rays import (grazing_rays, icosphere, leak_rays, perturbed_sphere, scattered_triangles,
                   small_triangles)


def load_suite(size: str = "small") -> dict:
    """The sweep grids of ``scenes/suites/stability.toml`` for ``size`` ('small' | 'full'):
    {sweep name: {"description": ..., **params}}."""
    import tomllib
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "suites" / "stability.toml"
    data = tomllib.loads(path.read_text())
    out = {}
    for name, spec in data.get("sweep", {}).items():
        if size not in spec:
            raise ValueError(f"{path}: sweep {name!r} has no [{size}] grid")
        out[name] = {"description": spec.get("description", ""), **spec.get("common", {}),
                     **spec[size]}
    return out


__all__ = ["exact", "generators", "rays", "intersect", "winding_number", "affine_uv_error",
           "coplanar_scene", "degenerate_cases", "depth_resolution", "far_scene", "floor_scene",
           "lit_far_scene", "far_scenes",
           "near_plane_scene", "shadow_scene", "shared_edge_quads", "uv_ramp_texture",
           "grazing_rays", "icosphere", "leak_rays", "perturbed_sphere", "scattered_triangles",
           "small_triangles", "load_suite"]
