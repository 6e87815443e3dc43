"""Frames of ``warp_rasterizer`` on the smoke suite and a few sweeps, saved or compared: the
check that a speed change leaves the output identical (issue 14).

    python tests/bench/raster_frames.py save DIR [--package PATH] [--big]  # e.g. a copy of the old package
    python tests/bench/raster_frames.py compare DIR [--big]                # this checkout against DIR

``--package`` imports ``WarpRasterizer`` from a copy of the package (a folder holding a package
whose name is the folder's last part), so frames of the code before a change can be kept.
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys

import numpy as np

os.environ.setdefault("WARP_QUIET", "1")

SWEEPS = [{}, {"threads": 1}, {"pcf": 3}, {"shadow_map_size": 64}, {"shadow_bias": 3.0},
          {"spp": 4}, {"interpolation": "affine"}, {"depth_format": "unorm24"},
          {"depth_format": "reversed_float32"}, {"depth_format": "float64"},
          {"reflections": "cube_map", "cube_map_size": 32}, {"reflections": "planar"},
          {"tessellation": 2}, {"subpixel_bits": 0}]


def big_cases():
    """512^2 / 256^2 frames (several bands per view, both shadow-request modes)."""
    from rastray.scenes import generators

    scenes = [generators.make("pyvista_mesh", width=512, height=512, name="ant"),
              generators.make("box_room", width=512, height=512),
              generators.make("planar_mirror", width=256, height=256),
              generators.make("spheres_checker", width=256, height=256)]
    scenes += [sc.replace(lights=()) for sc in scenes[:2]]
    for i, sc in enumerate(scenes):
        for j, st in enumerate(({}, {"threads": 1}, {"spp": 4, "shadow_map_size": 256})):
            yield f"big{i:02d}_{sc.name}{'' if sc.lights else '_unlit'}_{j:02d}", sc, st


def cases():
    from rastray.scenes import generators
    from rastray.scenes.suite import load_suite

    scenes = [s.scene for s in load_suite("smoke").scenes]
    scenes += [generators.make("box_room", width=96, height=80),
               generators.make("pyvista_mesh", width=96, height=96, name="ant"),
               generators.make("planar_mirror", width=64, height=64),
               generators.make("spheres_checker", width=64, height=48),
               generators.make("earth_sphere", width=48, height=48, texture_size=64)]
    for i, sc in enumerate(scenes):
        sweeps = SWEEPS if i < 6 or i == len(scenes) - 2 else SWEEPS[:3]
        for j, st in enumerate(sweeps):
            yield f"{i:02d}_{sc.name}_{j:02d}", sc, st


def render(cls, sc, st):
    r = cls(cls.Settings.from_dict(st))
    try:
        r.setup(sc)
        r.render()
        r.render()  # a second frame: per-frame state (masks, stamps) must not leak
        f = r.frame()
        return {"rgb": f.rgb, "depth": f.depth, "normal": f.normal, "prim": f.prim_id}
    finally:
        r.close()


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("mode", choices=("save", "compare"))
    ap.add_argument("dir")
    ap.add_argument("--package", default=None)
    ap.add_argument("--big", action="store_true", help="also 512^2 / 256^2 frames (slower)")
    a = ap.parse_args(argv)
    from rastray.harness import env

    env.prepare(quiet=True)
    if a.package:
        sys.path.insert(0, os.path.dirname(os.path.abspath(a.package)))
        cls = importlib.import_module(os.path.basename(os.path.abspath(a.package))).WarpRasterizer
    else:
        from rastray.impls.warp_rasterizer import WarpRasterizer as cls
    os.makedirs(a.dir, exist_ok=True)
    bad = 0
    n = 0
    import itertools

    for name, sc, st in itertools.chain(cases(), big_cases() if a.big else ()):
        f = render(cls, sc, st)
        path = os.path.join(a.dir, name + ".npz")
        if a.mode == "save":
            np.savez(path, **f)
            continue
        ref = np.load(path)
        n += 1
        diffs = []
        for k, v in f.items():
            r = ref[k]
            same = np.array_equal(v, r, equal_nan=True) if v.dtype.kind == "f" else np.array_equal(v, r)
            if not same:
                d = np.abs(np.nan_to_num(v.astype(np.float64), posinf=1e30) - np.nan_to_num(r.astype(np.float64), posinf=1e30))
                diffs.append(f"{k}: {int((d > 0).sum() if d.ndim < 3 else (d > 0).any(-1).sum())} px, max {d.max():.3g}")
        if diffs:
            bad += 1
            print(f"DIFF {name} {st}: {'; '.join(diffs)}")
    if a.mode == "compare":
        print(f"{n - bad}/{n} frames identical")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
