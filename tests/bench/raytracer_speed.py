"""The raytracer-speed table (issue 15), one process, A/B interleaved, medians.

    .venv/bin/python tests/bench/raytracer_speed.py [--reps 7] [--old DIR] [--accels bvh] [--one-ray]
                                                    [--rows lit,vis,build,threads]

Rows: lit (shadow rays) ant / icosphere 1e5 / box_room against Mitsuba's ``direct`` integrator
(1 spp, one emitter sample, no BSDF sample, ``mi.render``); visibility (the scene's lights
removed: primary rays only) ant / box_room / icosphere 1e6 against Embree 4 through embreex
(its ``run`` traces the rays on one thread); the BVH build of an icosphere of 1e6 triangles
against Mitsuba's scene build (``mi.load_dict``); 2 threads against 1 (lit box_room).

``--old DIR``: DIR holds a copy of an older ``warp_raytracer`` package as ``warp_raytracer_old``
(``cp -r impls/warp_raytracer DIR/warp_raytracer_old`` before a change, then drop the
``register(...)`` line of its ``__init__``); it is timed in the same loop, round-robin with the
current one and the peer, so load on the machine hits all of them alike. Each timed call starts
on an idle process (``settle.py``: Mitsuba's pool spins for 15-20 ms of CPU after a render, and
the contender timed next lost a core to it). Not a test: speed is never asserted.

``--cpu``: CPU time instead of wall time, our renderers on one thread: CPU-seconds per frame,
which other jobs on a shared machine disturb far less than wall time (a loaded second core
makes "2 threads" meaningless). Ours and Embree run on the calling thread and are timed by its
CPU time (``time.thread_time``; ``process_time`` would also count the threads Mitsuba's pool
leaves spinning after its render); Mitsuba's ``direct`` by every thread of the process
(``time.process_time``: its workers and its per-frame JIT launch): the ratio is then work per
frame, not latency. The "threads" row is skipped.

``--one-ray``: the current package with ``packets=False`` too (``new[one-ray]``: one ray per
Warp thread, the kernel before ray packets), same round-robin.

``--accels bvh,none``: the current package under these accels too (``new[bvh]`` ...), in the
same round-robin as its default (``new``: ``accel="bvh8"``): old accel against new, one process.
The build row then times bvh8's build (the binary tree with bvh8's leaf size plus the collapse
and packing) beside the binary build.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np

from settle import settle

RES = 512


def scenes(which):
    from rastray.scenes import generators as g

    out = {}
    if which in ("lit", "vis"):
        out["ant"] = g.make("pyvista_mesh", name="ant", width=RES, height=RES)
        out["box_room"] = g.make("box_room", width=RES, height=RES)
    if which == "lit":
        out["icosphere 1e5"] = g.make("procedural_mesh", n_triangles=100_000, width=RES, height=RES)
    if which == "vis":
        out["icosphere 1e6"] = g.make("procedural_mesh", n_triangles=1_000_000, width=RES, height=RES)
    return out


CLOCK = time.perf_counter
PEER_CLOCK = {}  # --cpu: name -> clock for the peers that run threads of their own


def median_ms(fns: dict, reps: int) -> dict:
    """Round-robin: each rep times every fn once (after one warm-up each), each on an idle
    process (``settle``: Mitsuba's pool spins after its render and took a core from whoever
    ran next)."""
    for f in fns.values():
        f()
    ts = {k: [] for k in fns}
    for _ in range(reps):
        for k, f in fns.items():
            clock = PEER_CLOCK.get(k, CLOCK)
            settle()
            t0 = clock()
            f()
            ts[k].append(clock() - t0)
    return {k: 1e3 * statistics.median(v) for k, v in ts.items()}


def ours(mod, scene, **kw):
    r = mod.WarpRaytracer(mod.RaytracerSettings(**kw))
    r.setup(scene)
    return r


def mitsuba_direct(scene):
    from rastray.impls.mitsuba_reference.convert import build

    b = build(scene, integrator={"type": "direct", "emitter_samples": 1, "bsdf_samples": 0})
    import drjit as dr
    import mitsuba as mi

    def run():  # the JIT variants are lazy: evaluate and wait, as a caller reading pixels would
        img = mi.render(b.mi_scene, spp=1)
        dr.eval(img)
        dr.sync_thread()
        return img

    return run


def embree(scene):
    from embreex import rtcore_scene as rtcs
    from embreex.mesh_construction import TriangleMesh

    from rastray.impls.warp_raytracer.geometry import scene_arrays

    a = scene_arrays(scene)
    es = rtcs.EmbreeScene()
    TriangleMesh(es, a["positions"][a["triangles"]].astype(np.float32))
    o, d = scene.camera.rays(1)
    o = np.ascontiguousarray(np.broadcast_to(o, d.shape).reshape(-1, 3), dtype=np.float32)
    d = np.ascontiguousarray(d.reshape(-1, 3), dtype=np.float32)
    return lambda: es.run(o, d, output=1)


def variants(mods: dict, accels, one_ray: bool = False) -> dict:
    """name -> (package, settings overrides): every package at its defaults, the current one
    under each of ``accels``, and with ``one_ray`` the current one with ``packets=False``."""
    out = {k: (m, {}) for k, m in mods.items()}
    out.update({f"new[{a}]": (mods["new"], {"accel": a}) for a in accels})
    if one_ray:
        out["new[one-ray]"] = (mods["new"], {"packets": False})
    return out


def row(name, impls: dict, peer_name, peer, reps):
    fns = {k: r.render for k, r in impls.items()}
    if peer is not None:
        fns[peer_name] = peer
    m = median_ms(fns, reps)
    cells = "  ".join(f"{k} {v:7.1f} ms" for k, v in m.items())
    ratio = f"  ratio {m[peer_name] / m['new']:.2f}x" if peer is not None else ""
    old = f"  new/old {m['old'] / m['new']:.2f}x faster" if "old" in m else ""
    old += "".join(f"  new/{k} {m[k] / m['new']:.2f}x faster" for k in m if k.startswith("new["))
    print(f"| {name:<24} {cells}{ratio}{old}", flush=True)
    for r in impls.values():
        r.close()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--old", default=None)
    ap.add_argument("--rows", default="lit,vis,build,threads")
    ap.add_argument("--accels", default="", help="also time the current package with these accels")
    ap.add_argument("--cpu", action="store_true", help="CPU time, one thread for ours (see the docstring)")
    ap.add_argument("--one-ray", action="store_true", help="also time the current package with packets=False")
    args = ap.parse_args(argv)
    from rastray.harness import env

    env.prepare(quiet=True)
    import rastray.impls.warp_raytracer as new

    mods = {"new": new}
    if args.old:
        sys.path.insert(0, os.path.abspath(args.old))
        import warp_raytracer_old as old  # noqa: E402

        mods["old"] = old
    rows = args.rows.split(",")
    vs = variants(mods, [a for a in args.accels.split(",") if a], args.one_ray)
    global CLOCK
    if args.cpu:
        # ours (one thread) and Embree run on the calling thread: its CPU time, which the
        # threads Mitsuba's pool leaves spinning after a render do not reach; Mitsuba: every
        # thread of the process (its workers)
        CLOCK = time.thread_time
        PEER_CLOCK["mitsuba direct"] = time.process_time
        vs = {k: (m, dict(kw, threads=1)) for k, (m, kw) in vs.items()}
        rows = [r for r in rows if r != "threads"]
    import mitsuba as mi
    import warp as wp

    from rastray.impls.mitsuba_reference import _mi

    print(f"# warp {wp.__version__}, mitsuba {mi.__version__} {_mi.variant()}, {os.cpu_count()} cores,"
          f" load average {os.getloadavg()[0]:.1f}")
    print(f"# 512x512, medians of {args.reps}, round-robin; ratio = peer time / new time (>1: new is faster);"
          f" {'CPU time, ours on 1 thread' if args.cpu else 'wall time'}")
    if "lit" in rows:
        for name, sc in scenes("lit").items():
            row(f"lit, {name}", {k: ours(m, sc, **kw) for k, (m, kw) in vs.items()}, "mitsuba direct",
                mitsuba_direct(sc), args.reps)
    if "vis" in rows:
        for name, sc in scenes("vis").items():
            vis = sc.replace(lights=())
            row(f"visibility, {name}", {k: ours(m, vis, **kw) for k, (m, kw) in vs.items()}, "embree(1 thr)",
                embree(vis), args.reps)
    if "build" in rows:
        from rastray.impls.mitsuba_reference.convert import build as mi_build
        from rastray.impls.warp_raytracer.geometry import scene_arrays
        from rastray.scenes import generators as g

        sc = g.make("procedural_mesh", n_triangles=1_000_000, width=64, height=64)
        a = scene_arrays(sc)
        p, t = a["positions"].astype(np.float32), a["triangles"].astype(np.int32)
        fns = {k: (lambda m=m: m.bvh.build(p, t)) for k, m in mods.items()}
        from rastray.impls.warp_raytracer import bvh_wide
        from rastray.impls.warp_raytracer._types import F32

        bvh_wide.prepare()
        fns["new bvh8"] = lambda: bvh_wide.pack(new.bvh.build(p, t, leaf_size=bvh_wide.leaf_size(len(t))), F32,
                                                bvh_wide.leaf_size(len(t)))
        fns["mitsuba load_dict"] = lambda: mi_build(sc)
        ms = median_ms(fns, max(1, args.reps // 2))
        cells = "  ".join(f"{k} {v / 1e3:6.2f} s" for k, v in ms.items())
        print(f"| BVH build, 1e6 triangles {cells}  new/mitsuba {ms['new'] / ms['mitsuba load_dict']:.2f}x"
              f"  new bvh8/mitsuba {ms['new bvh8'] / ms['mitsuba load_dict']:.2f}x"
              + (f"  new/old {ms['old'] / ms['new']:.1f}x faster" if "old" in ms else ""), flush=True)
    if "threads" in rows:
        sc = scenes("lit")["box_room"]
        for k, (m, kw) in vs.items():
            r1, r2 = ours(m, sc, threads=1, **kw), ours(m, sc, threads=2, **kw)
            ms = median_ms({"1": r1.render, "2": r2.render}, args.reps)
            print(f"| 2 threads vs 1 ({k}), lit box_room: 1 thr {ms['1']:.1f} ms, 2 thr {ms['2']:.1f} ms,"
                  f" speed-up {ms['1'] / ms['2']:.2f}x", flush=True)
            r1.close()
            r2.close()


if __name__ == "__main__":
    main()
