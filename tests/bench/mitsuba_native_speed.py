"""``python -m rastray.impls.mitsuba_native [--size 512] [--repeats 7]``: the Mitsuba columns of
issue 13's table, measured in one process.

Lit with shadows at 1 spp on the pyvista ant, box_room and a 1e5-triangle icosphere: this
renderer's Whitted integrator (also with ``freeze``) and Mitsuba's ``direct``, beside ``warp_raytracer`` and
``mitsuba_reference`` (the reference's Python loop), each the median of ``repeats`` warm
``render()`` calls after one warm-up (a render is the whole frame: rgb and the AOVs), the
renderers of a scene timed in interleaved rounds (fair on a shared machine).
``direct mi.render`` is Mitsuba's ``direct`` alone (no AOV pass). Then the scene build and the
first (compiling) render for a 1e6-triangle icosphere. Prints a Markdown table.
"""
from __future__ import annotations

import argparse
import os
import statistics
import time


def _median_ms(fn, repeats: int) -> float:
    fn()  # warm-up
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts) * 1e3


def _interleaved_ms(fns: dict, repeats: int) -> dict:
    """Median ms of each callable, timed in interleaved rounds (one call of each per round), so
    that load from other processes on a shared machine falls on all of them alike."""
    for fn in fns.values():
        fn()  # warm-up
    ts: dict = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            ts[k].append(time.perf_counter() - t0)
    return {k: statistics.median(v) * 1e3 for k, v in ts.items()}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(prog="python tests/bench/mitsuba_native_speed.py")
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--build-triangles", type=int, default=1_000_000)
    args = ap.parse_args(argv)
    # a script sits above the layers, as the CLI does: the harness picks the variant and libLLVM
    from rastray.harness import env
    info = env.prepare(quiet=True)
    from rastray.impls.mitsuba_reference import _mi
    from rastray.scenes.generators import make

    n = args.size
    scenes = {"ant": make("pyvista_mesh", width=n, height=n),
              "box_room": make("box_room", width=n, height=n),
              "icosphere 1e5": make("procedural_mesh", width=n, height=n, n_triangles=100_000)}
    cols = [("mitsuba_native whitted", "mitsuba_native", {}),
            ("whitted freeze", "mitsuba_native", {"freeze": True}),
            ("mitsuba_native direct", "mitsuba_native", {"integrator": "direct"}),
            ("warp_raytracer", "warp_raytracer", {}),
            ("mitsuba_reference", "mitsuba_reference", {})]
    print(f"{n}x{n}, 1 spp, median of {args.repeats}, {os.cpu_count()} cores, "
          f"Mitsuba {_mi.version()} {info.variant}")
    print("| lit with shadows | " + " | ".join(c[0] for c in cols) + " | direct mi.render |")
    print("|---|" + "---:|" * (len(cols) + 1))
    from rastray.impls import base
    for label, sc in scenes.items():
        fns, opened = {}, []
        for col, name, settings in cols:
            cls = base.get(name)
            if not cls.available()[0]:
                continue
            r = cls(cls.Settings.from_dict(settings))
            r.setup(sc)
            opened.append(r)
            fns[col] = r.render
            if settings.get("integrator") == "direct":
                mi, _ = _mi.load()
                p = r._pipeline
                fns["direct mi.render"] = (lambda p=p: mi.render(
                    p.built.mi_scene, sensor=p.sensor, integrator=p.integ, spp=1, seed=0).numpy())
        ms = _interleaved_ms(fns, args.repeats)
        for r in opened:
            r.close()
        row = [f"{ms[c]:.1f} ms" if c in ms else "n/a" for c in [c[0] for c in cols] + ["direct mi.render"]]
        print(f"| {label} ({sc.num_prims} prims) | " + " | ".join(row) + " |")

    big = make("procedural_mesh", width=n, height=n, n_triangles=args.build_triangles)
    from rastray.impls.mitsuba_native import MitsubaNative, NativeSettings
    r = MitsubaNative(NativeSettings())
    t0 = time.perf_counter()
    stages = r.setup(big)
    setup_s = time.perf_counter() - t0
    ms = _median_ms(r.render, 3)
    r.close()
    print(f"\nicosphere {big.num_prims} triangles: build_s {stages['build_s']:.2f} s, "
          f"compile_s (first render) {stages['compile_s']:.2f} s, setup {setup_s:.2f} s, "
          f"warm whitted render {ms:.1f} ms (median of 3)")


if __name__ == "__main__":
    main()
