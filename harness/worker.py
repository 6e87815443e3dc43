"""The worker process: runs one job at a time (a reference render or a cell) for the parent.

It is a separate process so that anything a renderer or Dr.Jit does — an exception, a segfault,
``abort()``, a hang — costs one cell, never the run. The parent (rastray.harness.run) kills it on timeout
and starts a fresh one. Scenes are rebuilt here from their spec (generator + params, or a file),
so a job is a small, serialisable message.
"""
from __future__ import annotations

import os
import sys
import time
import traceback


def _build_scene(spec: dict, cache: dict):
    key = repr(sorted((k, repr(v)) for k, v in spec.items()))
    if key not in cache:
        if "file" in spec:
            from rastray.scenes.io import load_scene
            sc = load_scene(spec["file"])
            over = spec.get("params") or {}
            if over:
                cam = sc.camera
                sc = sc.replace(camera=cam.replace(width=over.get("width", cam.width),
                                                   height=over.get("height", cam.height)))
            cache[key] = sc
        else:
            from rastray.scenes.generators import make
            cache[key] = make(spec["generator"], **spec.get("params", {}))
        if len(cache) > 8:
            cache.pop(next(iter(cache)))
    return cache[key]


def do_reference(job: dict, scenes: dict) -> dict:
    from rastray.impls.mitsuba_reference import render_reference, save_reference

    sc = _build_scene(job["scene_spec"], scenes)
    if sc.key != job["scene_key"]:
        raise RuntimeError(f"scene {sc.name} changed between plan and run ({job['scene_key']} -> {sc.key})")
    t0 = time.perf_counter()
    ref = render_reference(sc, job["mode"], job["spp"], max_depth=job["max_depth"])
    dt = time.perf_counter() - t0
    save_reference(ref, job["path"])
    return {"time_s": dt}


def do_cell(job: dict, scenes: dict) -> dict:
    import numpy as np

    from rastray.harness import images, metrics, timing
    from rastray.impls import base

    row: dict = {}
    sc = _build_scene(job["scene_spec"], scenes)
    if sc.key != job["scene_key"]:
        raise RuntimeError(f"scene {sc.name} changed between plan and run ({job['scene_key']} -> {sc.key})")
    cls = base.get(job["impl"])
    settings = cls.Settings.from_dict(job["settings"])
    row["calib_s"] = timing.calibrate()
    r = cls(settings)
    try:
        t0 = time.perf_counter()
        stages = r.setup(sc) or {}
        row["setup_s"] = time.perf_counter() - t0
        for k, v in stages.items():
            row[k if k.endswith("_s") else f"{k}_s"] = float(v)
        t = timing.measure(r.render, warmup=job["warmup"], repeats=job["repeats"])
        row.update(t.columns("render"))
        frame = r.frame().check(sc.camera.width, sc.camera.height)
        for k, v in (r.stats() or {}).items():
            if isinstance(v, (int, float, str, bool)):
                row[f"stat_{k}"] = v
    finally:
        r.close()
    if frame.rgb is not None:
        bad = ~np.isfinite(frame.rgb).all(axis=-1)
        row["nonfinite_px"] = int(bad.sum())
    paths = images.save_frame(os.path.join(job["frames_dir"], job["cell_id"]), frame)
    row.update({k: f"frames/{v}" for k, v in paths.items()})
    refs = {}
    if job.get("refs"):
        from rastray.impls.mitsuba_reference import load_reference

        for role, rel in job["refs"].items():
            p = os.path.join(job["run_dir"], rel)
            if os.path.exists(p):
                refs[role] = load_reference(p)
    if "whitted" in job.get("refs", {}):
        row["ref_path"] = job["refs"]["whitted"]
        row["ref_mode"] = f"whitted@{job['settings'].get('spp', 1)}spp"
    if refs:
        t0 = time.perf_counter()
        row.update(metrics.cell_metrics(refs, frame, sc))
        row["metrics_s"] = time.perf_counter() - t0
    return row


def worker_main(conn, log_path: str | None = None) -> None:
    if log_path:
        fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        sys.stdout = os.fdopen(1, "w", buffering=1, closefd=False)
        sys.stderr = os.fdopen(2, "w", buffering=1, closefd=False)
    from rastray.harness import env

    env.prepare(quiet=True)
    try:
        import warp as wp

        wp.config.quiet = True
        wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
    except Exception:
        pass
    scenes: dict = {}
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            return
        kind, job = msg
        if kind == "stop":
            return
        print(f"--- {time.strftime('%H:%M:%S')} {kind} {job.get('cell_id') or job.get('ref_id')}", flush=True)
        try:
            fn = do_reference if kind == "ref" else do_cell
            conn.send(("ok", fn(job, scenes)))
        except BaseException as exc:  # everything becomes a message; the process stays usable
            tb = traceback.format_exc(limit=6)
            print(tb, flush=True)
            conn.send(("err", f"{type(exc).__name__}: {exc}", tb))
            if isinstance(exc, (KeyboardInterrupt, SystemExit)):
                return
