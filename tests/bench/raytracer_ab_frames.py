"""Frames of the current raytracer against an older copy (see raytracer_speed.py's ``--old``):
every scene of a suite (plus the ant, an icosphere of 2e4 triangles and box_room) under a few
settings, rendered by both, compared array by array.

    .venv/bin/python tests/bench/raytracer_ab_frames.py --old DIR [--suite smoke] [--res 64]
    .venv/bin/python tests/bench/raytracer_ab_frames.py --save FILE.npz     (the current code's frames)
    .venv/bin/python tests/bench/raytracer_ab_frames.py --against FILE.npz  (current against saved)

Prints, per scene and settings, how many pixels differ in rgb / depth / normal / prim_id and
the largest rgb difference; exit status 1 if any differ. ``--save`` / ``--against`` compare
across a change of code that an ``--old`` copy would share (``rastray.impls.warp_common``):
save before the change, compare after it.
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

SETTINGS = [dict(), dict(intersector="moller_trumbore"), dict(precision="float64"),
            dict(accel="bvh"), dict(accel="none"), dict(spp=4), dict(ray_offset="epsilon")]


def differing(x, y) -> int:
    """Pixels where any channel differs (NaN == NaN, inf == inf)."""
    eq = (x == y) | (np.isnan(x) & np.isnan(y)) if x.dtype.kind == "f" else (x == y)
    return int(np.sum(~eq.reshape(x.shape[0], x.shape[1], -1).all(-1)))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--old", default=None)
    ap.add_argument("--save", default=None)
    ap.add_argument("--against", default=None)
    ap.add_argument("--suite", default="smoke")
    ap.add_argument("--res", type=int, default=64)
    args = ap.parse_args(argv)
    from rastray.harness import env

    env.prepare(quiet=True)
    if sum(x is not None for x in (args.old, args.save, args.against)) != 1:
        ap.error("one of --old, --save, --against")
    old = None
    if args.old:
        sys.path.insert(0, os.path.abspath(args.old))
        import warp_raytracer_old as old

    import rastray.impls.warp_raytracer as new
    saved = dict(np.load(args.against)) if args.against else None
    out = {}
    from rastray.scenes.suite import load_suite

    from rastray.scenes import generators as g

    suite = load_suite(args.suite)
    scenes = [e.scene() if callable(e.scene) else e.scene for e in suite.scenes]
    # plus meshes with real BVHs (the suite's scenes are small)
    scenes += [g.make("pyvista_mesh", name="ant"), g.make("procedural_mesh", n_triangles=20_000),
               g.make("box_room")]
    bad = 0
    for sc in scenes:
        sc = sc.with_resolution(args.res)
        for kw in SETTINGS:
            frames = []
            for m in ((old, new) if old is not None else (new,)):
                r = m.WarpRaytracer(m.RaytracerSettings(**kw))
                r.setup(sc)
                r.render()
                frames.append(r.frame())
                r.close()
            key = f"{sc.name}|{sorted(kw.items())}"
            aovs = ("rgb", "depth", "normal", "prim_id")
            if args.save:
                out.update({f"{key}|{k}": getattr(frames[0], k) for k in aovs})
                print(f"{sc.name:<28} {str(kw):<36} saved", flush=True)
                continue
            if saved is not None:
                class a:  # noqa: N801 - the saved frame, read like a Frame
                    pass
                for k in aovs:
                    setattr(a, k, saved[f"{key}|{k}"])
                b = frames[0]
            else:
                a, b = frames
            diff = {k: differing(getattr(a, k), getattr(b, k)) for k in aovs}
            n = sum(diff.values())
            bad += n > 0
            drgb = float(np.nanmax(np.abs(a.rgb - b.rgb)))
            print(f"{sc.name:<28} {str(kw):<36} differing pixels {diff}  max |drgb| {drgb:.3g}", flush=True)
    if args.save:
        np.savez_compressed(args.save, **out)
        print(f"saved {len(out)} arrays to {args.save}")
        return 0
    print("identical" if not bad else f"{bad} (scene, settings) pairs differ")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
