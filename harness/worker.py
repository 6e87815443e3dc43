"""The work of one job, wherever an executor runs it: a reference render, a scene's region masks,
or a cell. Pure functions of a small serialisable message (scene spec, renderer, settings); they
return results and write nothing: the client (rastray.harness.run) alone writes the run directory.

``worker_main`` is the local executor's process loop (rastray.harness.executors.local). It is a
separate process so that anything a renderer or Dr.Jit does — an exception, a segfault,
``abort()``, a hang — costs one job, never the run. Protocol on the pipe: the worker says
``("ready",)`` once started (imports, plugins), then per job ``("begin",)`` when the job's own
work starts (the timeout counts from there) and ``("ok", result)`` or ``("err", message, tb)``.

Jobs read the references and region masks of the run they belong to (``run_dir``, read-only).
"""
from __future__ import annotations

import os
import sys
import time
import traceback


def _noop():
    pass


class _Scenes:
    """A few recently built scenes (a worker runs several cells of one scene in a row)."""

    def __init__(self, size: int = 8):
        self.size = size
        self.cache: dict = {}

    def get(self, spec: dict, scene_key: str):
        import json

        from rastray.harness.store import build_scene

        k = json.dumps(spec, sort_keys=True, default=str)
        if k not in self.cache:
            if len(self.cache) >= self.size:
                self.cache.pop(next(iter(self.cache)))
            self.cache[k] = build_scene(spec)
        sc = self.cache[k]
        if sc.key != scene_key:
            raise RuntimeError(f"scene {sc.name} changed between plan and run ({scene_key} -> {sc.key})")
        return sc


_RUN_DIRS: dict = {}


def _run_dir(path: str):
    """One RunDir per run directory in this process: the references a worker read (and verified)
    for one cell serve the next cells of the scene; RunDir.reference reads a file again when it
    changed on disk."""
    from rastray.harness.store import RunDir

    if path not in _RUN_DIRS:
        if len(_RUN_DIRS) >= 2:
            _RUN_DIRS.clear()
        _RUN_DIRS[path] = RunDir(path)
    return _RUN_DIRS[path]


def do_reference(job: dict, scenes: _Scenes, begin=_noop) -> dict:
    from rastray.harness.refprovider import reference_provider

    from rastray.harness import hostlock

    with hostlock.untimed():
        sc = scenes.get(job["scene_spec"], job["scene_key"])
        provider = reference_provider()
        begin()
        t0 = time.perf_counter()
        ref = provider.render(sc, job["mode"], job["spp"], max_depth=job["max_depth"])
    return {"reference": ref, "time_s": time.perf_counter() - t0}


def do_regions(job: dict, scenes: _Scenes, begin=_noop) -> dict:
    from rastray.harness.regions import region_masks
    from rastray.harness.store import RunDir

    from rastray.harness import hostlock

    with hostlock.untimed():
        sc = scenes.get(job["scene_spec"], job["scene_key"])
        begin()
        ref = RunDir(job["run_dir"]).reference(job["ref"])
        masks, notes = region_masks(ref.frame, sc)
    return {"masks": masks, "notes": notes}


def _host_columns() -> dict:
    """Who timed the cell: the worker's host, CPU, cores and load (a Dask run spans hosts)."""
    from rastray.harness import env

    fp = env.host_fingerprint()
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = float("nan")
    import json

    return {"host": fp.get("hostname", ""), "host_cpu": str(fp.get("cpu", "")),
            "host_cores": fp.get("cores", os.cpu_count()), "host_load": load,
            "host_versions": json.dumps(env.versions(), sort_keys=True)}


def do_cell(job: dict, scenes: _Scenes, begin=_noop) -> dict:
    """One cell: calibration, the renderer's lifecycle (setup, warm-up, timed renders, frame),
    metrics against the run's references. Returns the row's columns, ``frame`` and ``maps`` (the
    per-pixel FLIP and SSIM maps against the Whitted reference, when it has one)."""
    import numpy as np

    from rastray.harness import lifecycle, metrics, timing
    from rastray.harness import hostlock

    tm = job["timing"]
    with hostlock.untimed():
        sc = scenes.get(job["scene_spec"], job["scene_key"])
        row: dict = _host_columns()
    with hostlock.timed():  # alone on this host while timed (several workers may share it)
        t0 = time.perf_counter()
        row["calib_s"] = timing.calibrate()  # the harness's yardstick, not the cell's work
        row["calib_wall_s"] = time.perf_counter() - t0  # what calibrating cost the run
        begin()
        out = lifecycle.render(job["impl"], job["settings"], sc, warmup=int(tm["warmup"]),
                               repeats=int(tm["repeats"]), catch=False,
                               timing_kw={"min_round_s": float(tm["min_round_s"]),
                                          "max_loops": int(tm["max_loops"])})
    if out.status != "ok":  # unsupported at run time (catch=False raises everything else)
        return {**row, "status": out.status, "error": out.message}
    row["setup_s"] = out.setup_s
    row.update(out.stages)
    row.update(out.timing.columns("render"))
    for k, v in out.stats.items():
        if isinstance(v, (int, float, str, bool)):
            row[f"stat_{k}"] = v
    frame = out.frame
    if frame.rgb is not None:
        row["nonfinite_px"] = int((~np.isfinite(frame.rgb).all(axis=-1)).sum())
    with hostlock.untimed():
        rd = _run_dir(job["run_dir"])
        refs = {role: rd.reference(rel) for role, rel in (job.get("refs") or {}).items()}
        if "whitted" in refs:
            row["ref_path"] = job["refs"]["whitted"]
            row["ref_mode"] = f"whitted@{job['settings'].get('spp', 1)}spp"
        if refs:
            regions = None
            if job.get("regions"):
                regions = rd.regions(job["scene_key"])
            t0 = time.perf_counter()
            maps: dict = {}
            row.update(metrics.cell_metrics(refs, frame, sc, regions=regions, maps_out=maps))
            row["metrics_s"] = time.perf_counter() - t0
            if maps:  # stored with the frame: gates and reports reuse them (metrics once per frame)
                row["maps"] = {k: np.asarray(v, dtype=np.float32) for k, v in maps.items()}
    row["frame"] = frame
    return row


JOBS = {"ref": do_reference, "regions": do_regions, "cell": do_cell}


def run_job(kind: str, job: dict, scenes: _Scenes | None = None, begin=_noop):
    """Run one job in this process (what any executor's worker calls)."""
    return JOBS[kind](job, scenes if scenes is not None else _Scenes(), begin)


def _start_up() -> None:
    """Everything a job should not pay for: the environment, the metric libraries, the registry
    (entry points, RASTRAY_PLUGINS) and the renderers' modules."""
    from rastray.harness import env

    env.prepare(quiet=True)
    os.environ.setdefault("WARP_QUIET", "1")  # renderers initialise Warp themselves, quietly
    for mod in ("rastray.harness.metrics", "rastray.harness.regions", "rastray.harness.images",
                "skimage.metrics", "flip_evaluator", "OpenEXR", "PIL.Image"):
        try:  # what every cell's metrics and frame files need: imported once, outside the timeout
            __import__(mod)
        except Exception:
            pass
    from rastray.impls import base

    for n in base.names():
        try:
            base.get(n).available()
        except Exception:
            pass


def worker_main(conn, log_path: str | None = None) -> None:
    if log_path:
        fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        sys.stdout = os.fdopen(1, "w", buffering=1, closefd=False)
        sys.stderr = os.fdopen(2, "w", buffering=1, closefd=False)
    _start_up()
    conn.send(("ready",))
    scenes = _Scenes()
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            return
        kind, job = msg
        if kind == "stop":
            return
        # the log line is what tests (and people) read to know what ran, in which process
        print(f"--- {time.strftime('%H:%M:%S')} pid={os.getpid()} {kind} {job.get('job_id')}", flush=True)
        try:
            conn.send(("ok", run_job(kind, job, scenes, begin=lambda: conn.send(("begin",)))))
        except BaseException as exc:  # everything becomes a message; the process stays usable
            tb = traceback.format_exc(limit=6)
            print(tb, flush=True)
            conn.send(("err", f"{type(exc).__name__}: {exc}", tb))
            if isinstance(exc, (KeyboardInterrupt, SystemExit)):
                return
