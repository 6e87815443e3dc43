"""Per-stage profile of ``warp_rasterizer`` frames (issue 14): where a frame's time goes.

    python tests/bench/raster_profile.py [--reps 7] [--threads N] [--cpu] [--scene NAME ...]

Each ``render()`` is a sequence of stages, each stage one ``_run`` (a batch of launches on the
thread pool, ending in a barrier). The renderer's ``_run`` is wrapped to time each stage (wall
time, barrier included); what is left of the frame is host work between stages. The steps
inside stages (a fused band job runs raster, requests and shading) are timed too, in thread
CPU time summed over the threads: the indented rows. Medians over
``--reps`` warm frames. ``--baseline PKG``: a copy of an older package profiled alongside
(frames interleaved, so the load of a shared machine falls on both alike). Scenes: box_room and the pyvista ant at 512^2 (lit and unlit) and the
smoke suite's scenes at their own size. ``--cpu`` (with ``--threads 1``: every launch then runs
on the calling thread) times the thread's CPU time instead of wall time, so time other jobs
of a shared machine take the core away is not counted: the steadiest A/B.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import threading
import time
from collections import defaultdict

os.environ.setdefault("WARP_QUIET", "1")


# the renderer's per-band / per-pass steps, timed inside the stages (indented rows)
STEPS = ("_transform", "_bin", "_stencil", "_raster", "_requests", "_mirror_requests", "_cube_requests", "_tile_lists",
         "_shadow", "_shade", "_cube_shade")


def scenes(names=None):
    from rastray.scenes import generators
    from rastray.scenes.suite import load_suite

    out = {}
    out["box_room_512"] = lambda: generators.make("box_room", width=512, height=512)
    out["box_room_512_unlit"] = lambda: generators.make("box_room", width=512, height=512).replace(lights=())
    out["ant_512"] = lambda: generators.make("pyvista_mesh", width=512, height=512, name="ant")
    out["ant_512_unlit"] = lambda: generators.make("pyvista_mesh", width=512, height=512, name="ant").replace(lights=())
    out["icosphere_1e5_512_unlit"] = lambda: generators.make("procedural_mesh", width=512, height=512,
                                                            n_triangles=100_000).replace(lights=())
    out["icosphere_1e6_512_unlit"] = lambda: generators.make("procedural_mesh", width=512, height=512,
                                                            n_triangles=1_000_000).replace(lights=())
    out["spheres_checker_256"] = lambda: generators.make("spheres_checker", width=256, height=256)
    out["planar_mirror_256"] = lambda: generators.make("planar_mirror", width=256, height=256)
    for sc in load_suite("smoke").scenes:
        out[f"smoke_{sc.scene.name}"] = (lambda s=sc.scene: s)
    if names:
        out = {k: v for k, v in out.items() if any(n in k for n in names)}
    else:
        out.pop("icosphere_1e6_512_unlit")  # (its setup takes a while: name it to profile it)
    return out


def _label(fn, jobs) -> str:
    name = getattr(fn, "__name__", str(fn)).lstrip("_")
    if name == "call":  # jobs of several kinds in one stage: (fn, pass, ...)
        name = "+".join(sorted({j[0].__name__.lstrip("_") for j in jobs}))
        jobs = [j[1:] for j in jobs]
    if name == "band" and jobs:  # fused band jobs: (band, raster, requests, shade)
        return "band(" + "+".join(w for w, on in zip(("raster", "requests", "shade"), jobs[0][1:]) if on) + ")"
    kinds = sorted({j[0].kind for j in jobs if j and hasattr(j[0], "kind")})
    return f"{name}[{','.join(kinds)}]" if kinds else name


class Profiler:
    """One renderer on one scene whose ``_run`` is timed per stage; ``frame()`` renders once."""

    def __init__(self, scene, cls=None, settings=None, threads: int = 0, cpu: bool = False):
        if cls is None:
            from rastray.impls.warp_rasterizer import WarpRasterizer as cls
        self.clock = clock = time.thread_time if cpu else time.perf_counter
        self.r = r = cls(settings or cls.Settings(threads=threads))
        r.setup(scene)
        r.render()  # warm
        self.rec = defaultdict(float)
        self.per_stage = defaultdict(list)
        self.totals = []
        orig = r._run

        def timed(fn, jobs, serial):
            t = clock()
            orig(fn, jobs, serial)
            self.rec[_label(fn, jobs)] += clock() - t

        r._run = timed
        # the steps inside stages (a fused band job runs several): thread CPU time per call,
        # summed over the threads (so with 2 threads they add up to more than the wall time)
        self.steps = defaultdict(float)
        lock = threading.Lock()
        for step in STEPS:
            f = getattr(r, step, None)
            if f is not None:
                setattr(r, step, self._timed_step(step, f, lock))

    def _timed_step(self, step, f, lock):
        def run(*a):
            t = time.thread_time()
            f(*a)
            dt = time.thread_time() - t
            kind = getattr(a[0], "kind", None) if a else None
            with lock:
                self.steps[f"  {step.lstrip('_')}" + (f"[{kind}]" if kind else "")] += dt
        run.__name__ = step
        return run

    def frame(self):
        self.rec.clear()
        self.steps.clear()
        t = self.clock()
        self.r.render()
        total = self.clock() - t
        self.totals.append(total)
        for k, v in self.rec.items():
            self.per_stage[k].append(v)
        self.per_stage["host (between stages)"].append(total - sum(self.rec.values()))
        for k, v in self.steps.items():
            self.per_stage[k].append(v)

    def result(self):
        st = self.r.stats()
        self.r.close()
        return (statistics.median(self.totals),
                {k: statistics.median(v) for k, v in self.per_stage.items()}, st)


def profile(scene, reps: int = 7, threads: int = 0, settings=None, classes=(None,), cpu: bool = False):
    """Per-stage medians of ``reps`` warm frames, one Profiler per class, frames interleaved."""
    ps = [Profiler(scene, c, settings, threads, cpu) for c in classes]
    for _ in range(reps):
        for p in ps:
            p.frame()
    out = [p.result() for p in ps]
    return out if len(classes) > 1 else out[0]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--scene", nargs="*", default=None)
    ap.add_argument("--cpu", action="store_true", help="thread CPU time (needs --threads 1)")
    ap.add_argument("--baseline", default=None,
                    help="folder of an older copy of the package: profiled alongside, interleaved")
    a = ap.parse_args(argv)
    if a.cpu and a.threads != 1:
        ap.error("--cpu times the calling thread: it needs --threads 1")
    from rastray.harness import env

    env.prepare(quiet=True)
    from rastray.impls.warp_rasterizer import WarpRasterizer

    classes, names = [WarpRasterizer], ["now"]
    if a.baseline:
        import importlib
        sys.path.insert(0, os.path.dirname(os.path.abspath(a.baseline)))
        classes.insert(0, importlib.import_module(os.path.basename(os.path.abspath(a.baseline))).WarpRasterizer)
        names.insert(0, "before")
    for name, mk in scenes(a.scene).items():
        sc = mk()
        res = profile(sc, a.reps, a.threads, classes=classes, cpu=a.cpu)
        res = res if len(classes) > 1 else [res]
        st = res[-1][2]
        print(f"\n{name}: {sc.camera.width}x{sc.camera.height}, {st['triangles']} triangles, "
              f"{st['passes']} passes ({st['shadow_faces']} shadow faces, {st['cube_faces']} cube faces, "
              f"{st['planar_passes']} planar); fragments " + ", ".join(f"{n} {r[2]['fragments']}" for n, r in zip(names, res)))
        keys = sorted(set().union(*[r[1] for r in res]),
                      key=lambda k: (k.startswith(" "), -res[-1][1].get(k, 0.0)))
        print(f"  {'stage (indented: steps, thread CPU)':32s} " + " ".join(f"{n:>9s}" for n in names))
        print(f"  {'frame':32s} " + " ".join(f"{r[0] * 1e3:6.2f} ms" for r in res))
        for k in keys:
            print(f"  {k:32s} " + " ".join(f"{r[1].get(k, 0.0) * 1e3:6.2f} ms" for r in res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
