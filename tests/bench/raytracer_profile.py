"""Where the raytracer's time goes per ray (issue 15), by difference of whole renders.

    .venv/bin/python tests/bench/raytracer_profile.py [--reps 7] [--threads 1] [--scenes box_room,ico1e6]
                                                      [--old DIR]   (and an older copy, same loop)
                                                      [--accels bvh] (the current package under
                                                      other accels too, same loop)

Warp's CPU kernels cannot be sampled from Python, so each stage is the difference between two
renders of the same frame that differ in that stage only (medians, round-robin)::

    camera + AOVs    the shapes moved behind the camera: every ray misses the root box (this
                     includes the launches, the thread pool and the band barrier)
    traversal+tests  visibility (lights removed) minus the above
    shading+shadow   lit minus visibility (one shadow ray per light, BRDF, texture)
    triangle test    (accel=none minus bvh) / (triangles - tests per ray with the BVH), box_room

and the BVH build's stages (triangle boxes in numpy, the Warp kernel, the exact box reduction).
One thread by default: ns per ray and core, timed as the thread's CPU time (``time.thread_time``:
with one thread the launches run on the calling thread), which other jobs on a shared machine
disturb far less than wall time; with --threads > 1, wall time. Scenes: box_room, ant, ico1e5,
ico1e6.
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

RES = 512


def med(fns: dict, reps: int, clock=time.perf_counter) -> dict:
    for f in fns.values():
        f()
    ts = {k: [] for k in fns}
    for _ in range(reps):
        for k, f in fns.items():
            t0 = clock()
            f()
            ts[k].append(clock() - t0)
    return {k: statistics.median(v) for k, v in ts.items()}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--scenes", default="box_room,ico1e6")
    ap.add_argument("--old", default=None, help="DIR with warp_raytracer_old (see raytracer_speed.py)")
    ap.add_argument("--accels", default="", help="also profile the current package with these accels")
    args = ap.parse_args(argv)
    from rastray.harness import env

    env.prepare(quiet=True)
    import rastray.impls.warp_raytracer as new

    pkgs = {"new": new}
    if args.old:
        import os
        import sys

        sys.path.insert(0, os.path.abspath(args.old))
        import warp_raytracer_old as old

        pkgs["old"] = old
    from rastray.scenes import generators as g

    # version name -> (package, settings overrides)
    versions = {k: (m, {}) for k, m in pkgs.items()}
    versions.update({f"new[{a}]": (new, {"accel": a}) for a in args.accels.split(",") if a})
    clock = time.thread_time if args.threads == 1 else time.perf_counter

    def setup(pkg, sc, **kw):
        r = pkg.WarpRaytracer(pkg.RaytracerSettings(threads=args.threads, **kw))
        r.setup(sc)
        return r

    makers = {"box_room": lambda: g.make("box_room", width=RES, height=RES),
              "ant": lambda: g.make("pyvista_mesh", name="ant", width=RES, height=RES),
              "ico1e5": lambda: g.make("procedural_mesh", n_triangles=100_000, width=RES, height=RES),
              "ico1e6": lambda: g.make("procedural_mesh", n_triangles=1_000_000, width=RES, height=RES)}

    n = RES * RES
    for name in args.scenes.split(","):
        sc = makers[name]()
        fwd = sc.camera.basis()[0]
        lo, hi = sc.bounds()
        behind = sc.translated(-fwd * (2.0 * float(np.linalg.norm(hi - lo)) + 1e3)).replace(camera=sc.camera)
        rs = {}
        for v, (pkg, kw) in versions.items():  # every stage of every version in one round-robin
            rs.update({(v, "lit"): setup(pkg, sc, **kw), (v, "vis"): setup(pkg, sc.replace(lights=()), **kw),
                       (v, "miss"): setup(pkg, behind.replace(lights=()), **kw)})
            if name == "box_room":
                rs[(v, "none")] = setup(pkg, sc.replace(lights=()), accel="none")
        m = med({k: r.render for k, r in rs.items()}, args.reps, clock)
        for v in versions:
            ns = {k: 1e9 * m[(v, k)] / n for k in ("lit", "vis", "miss", "none") if (v, k) in m}
            rays = rs[(v, "lit")].stats()["rays"] / n
            print(f"## {name} ({sc.num_triangles} triangles), {v}, {args.threads} thread(s), ns per pixel:")
            print(f"  camera ray + miss + AOV writes + launch: {ns['miss']:7.1f}")
            print(f"  traversal + triangle tests (primary):    {ns['vis'] - ns['miss']:7.1f}")
            print(f"  shading + shadow rays ({rays - 1:.2f}/pixel):     {ns['lit'] - ns['vis']:7.1f}")
            print(f"  total lit:                               {ns['lit']:7.1f}")
            if "none" in ns:
                print(f"  brute force visibility ({sc.num_triangles} tests/ray): {ns['none'] - ns['miss']:7.1f}"
                      f"  -> {(ns['none'] - ns['miss']) / sc.num_triangles:.1f} ns per triangle test")
        for r in rs.values():
            r.close()
    # BVH build stages
    from rastray.impls.warp_raytracer.geometry import scene_arrays

    a = scene_arrays(g.make("procedural_mesh", n_triangles=1_000_000, width=64, height=64))
    p, t = a["positions"].astype(np.float32), a["triangles"].astype(np.int64)
    if args.old:
        t0 = time.perf_counter()
        pkgs["old"].bvh.build(p, t)
        print(f"## BVH build, {len(t)} triangles (old): {time.perf_counter() - t0:.3f} s")
    from rastray.impls.warp_raytracer import bvh_build

    t0 = time.perf_counter()
    v0, v1, v2 = p[t[:, 0]], p[t[:, 1]], p[t[:, 2]]
    tlo = np.minimum(np.minimum(v0, v1), v2).astype(np.float64)
    thi = np.maximum(np.maximum(v0, v1), v2).astype(np.float64)
    t1 = time.perf_counter()
    import warp as wp

    launch, spent = wp.launch, {}

    def timed(*x, **k):
        s = time.perf_counter()
        r = launch(*x, **k)
        wp.synchronize_device("cpu")
        spent["kernel"] = time.perf_counter() - s
        return r

    bvh_build.build_sah(tlo, thi, 4, 40)  # compile / load
    wp.launch = timed
    t2 = time.perf_counter()
    bvh_build.build_sah(tlo, thi, 4, 40)
    t3 = time.perf_counter()
    wp.launch = launch
    print(f"## BVH build, {len(t)} triangles: triangle boxes {t1 - t0:.3f} s, Warp SAH kernel "
          f"{spent['kernel']:.3f} s, uploads + exact node boxes {t3 - t2 - spent['kernel']:.3f} s")


if __name__ == "__main__":
    main()
