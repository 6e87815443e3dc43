"""The run: plan -> references -> cells, each in a worker process, one row per cell.

Per cell (rastray.harness.worker): calibration workload, ``setup()`` timed as setup_s (the renderer
reports compile_s and build_s inside it), warm-up renders, then timed repeats (median, IQR), the
frame written to frames/, metrics against the references. A crash, abort or timeout becomes a row
with status ``error``/``timeout`` and the message; the run goes on with a fresh worker.
References are rendered once per (scene, mode, spp) and cached on disk by (scene key, mode, spp,
max depth, Mitsuba version, variant), so a second run with a warm cache renders none.
"""
from __future__ import annotations

import multiprocessing as mp
import os
import shutil
import signal
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from rastray.harness import env
from rastray.harness.plan import Cell, Plan, RefJob
from rastray.harness.store import FINAL, RunDir, git_revision, now_utc


class RunError(RuntimeError):
    """The run cannot start (bad arguments, an existing run directory ...)."""


def _signal_name(code: int | None) -> str:
    if code is None:
        return "unknown"
    if code < 0:
        try:
            return signal.Signals(-code).name
        except ValueError:
            return f"signal {-code}"
    return f"exit code {code}"


class Worker:
    """One worker process and its pipe; restarted after a crash or timeout."""

    def __init__(self, log_path: Path):
        self.log_path = log_path
        self.proc = None
        self.conn = None

    def start(self):
        from rastray.harness.worker import worker_main

        ctx = mp.get_context("spawn")
        parent, child = ctx.Pipe()
        self.proc = ctx.Process(target=worker_main, args=(child, str(self.log_path)), daemon=True)
        self.proc.start()
        child.close()
        self.conn = parent

    def call(self, kind: str, job: dict, timeout_s: float) -> tuple[str, object]:
        """("ok", result) | ("error", message) | ("timeout", message)."""
        if self.proc is None or not self.proc.is_alive():
            self.start()
        try:
            self._log_start = self.log_path.stat().st_size
        except OSError:
            self._log_start = 0
        try:
            self.conn.send((kind, job))
        except (BrokenPipeError, OSError):
            self.kill()
            self.start()
            self.conn.send((kind, job))
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                self.kill()
                return "timeout", f"timed out after {timeout_s:.0f} s (worker killed)"
            try:
                ready = self.conn.poll(min(0.25, left))
            except (EOFError, OSError):
                ready = False
            if ready:
                try:
                    msg = self.conn.recv()
                except (EOFError, OSError):
                    msg = None
                if msg is not None:
                    if msg[0] == "ok":
                        return "ok", msg[1]
                    return "error", msg[1]
            if not self.proc.is_alive():
                self.proc.join(1)
                code = self.proc.exitcode
                self.proc = None
                tail = self._log_tail()
                return "error", f"worker died ({_signal_name(code)})" + (f": {tail}" if tail else "")

    def _log_tail(self) -> str:
        try:
            with open(self.log_path, "rb") as fh:
                fh.seek(getattr(self, "_log_start", 0))
                text = fh.read().decode(errors="replace")
        except OSError:
            return ""
        lines = [ln for ln in text.splitlines() if ln.strip()]
        lines = [ln for ln in lines if not ln.startswith("--- ")]
        return " | ".join(lines[-2:])[-300:]

    def kill(self):
        if self.proc is not None and self.proc.is_alive():
            self.proc.kill()
            self.proc.join(5)
        self.proc = None

    def stop(self):
        if self.proc is not None and self.proc.is_alive():
            try:
                self.conn.send(("stop", {}))
                self.proc.join(10)
            except (BrokenPipeError, OSError):
                pass
        self.kill()


def _reference_identity() -> str:
    """Cache-key part of the reference renderer (Mitsuba version, variant, reference format).
    Asked without importing Mitsuba in this process."""
    try:
        from rastray.impls.mitsuba_reference import reference_identity
        ident = reference_identity()
    except ImportError as exc:
        return f"unavailable-{type(exc).__name__}"
    return f"mi{ident['mitsuba']}-{ident['variant']}-f{ident.get('format', 0)}"


def ref_cache_dir() -> Path:
    d = env.cache_dir() / "refs"
    d.mkdir(parents=True, exist_ok=True)
    return d


def _place(src: Path, dst: Path) -> None:
    """Copy a cached reference into the run (hard link where possible), atomically."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(f".{dst.name}.{os.getpid()}.tmp")
    try:
        os.link(src, tmp)
    except OSError:
        shutil.copyfile(src, tmp)
    os.replace(tmp, dst)


def _base_row(cell: Cell, scene, suite_name: str) -> dict:
    import json

    spec = cell.scene_spec
    row = {
        "cell_id": cell.cell_id, "suite": suite_name, "scene": cell.scene_name,
        "scene_key": cell.scene_key,
        "generator": spec.get("generator") or f"file:{spec.get('file')}",
        "scene_params": json.dumps(spec.get("params", {}), sort_keys=True, default=str),
        "features": ",".join(sorted(scene.requires)), "scene_description": scene.description,
        "width": scene.camera.width, "height": scene.camera.height,
        "pixels": scene.camera.width * scene.camera.height,
        "num_triangles": scene.num_triangles, "num_spheres": len(scene.spheres),
        "num_lights": len(scene.lights), "degenerate_triangles": scene.degenerate_triangles,
        "impl": cell.impl, "settings": json.dumps(cell.settings, sort_keys=True),
        "settings_label": cell.settings_label, "status": cell.planned_status,
        "error": cell.reason or None, "host": env.host_fingerprint()["hostname"],
    }
    for k, v in cell.settings.items():
        row[k] = v
    return row


@dataclass
class RunSummary:
    run_dir: str
    cells: int
    by_status: dict
    refs_rendered: int
    refs_cached: int
    ref_errors: list
    elapsed_s: float

    def exit_code(self) -> int:
        return 0


def run_plan(plan: Plan, out, *, resume: bool = False, retry_failed: bool = False,
             command: list[str] | None = None, timeout_s: float | None = None,
             progress: bool = True, suite_path: str = "") -> RunSummary:
    info = env.prepare(quiet=True)
    t_start = time.monotonic()
    rd = RunDir(out)
    if rd.manifest_path.exists() and not resume:
        raise RunError(f"{rd.path} already holds a run; use --resume to continue it or choose "
                       f"another --out (results are never overwritten)")
    if resume and rd.manifest_path.exists():
        old = rd.read_manifest()
        if old.get("suite") != plan.suite_name:
            raise RunError(f"--resume: {rd.path} holds suite {old.get('suite')!r}, not {plan.suite_name!r}")
    rd.create()
    timeout_s = float(timeout_s or plan.timing.get("timeout_s", 300))
    manifest = rd.read_manifest() if resume else {}
    manifest.update({
        "rastray_format": 1, "suite": plan.suite_name, "suite_path": suite_path,
        "command": command or sys.argv, "versions": env.versions(), "host": env.host_fingerprint(),
        "git": git_revision(), "env": asdict(info), "reference": plan.reference,
        "timing": {**plan.timing, "timeout_s": timeout_s}, "cells_planned": len(plan.cells),
        "refs_planned": len(plan.refs),
    })
    manifest.setdefault("started", now_utc())
    manifest.setdefault("resumed", [])
    if resume:
        manifest["resumed"].append(now_utc())
    manifest.pop("finished", None)
    rd.write_manifest(manifest)

    records = {r["cell_id"]: r for r in rd.read_records()}
    done = {cid for cid, r in records.items() if r.get("status") in FINAL}
    if retry_failed:
        done -= {cid for cid, r in records.items() if r.get("status") in ("error", "timeout")}
    # planned outcomes (unsupported / unavailable) are rows too
    for c in plan.cells:
        if c.planned_status != "ok" and c.cell_id not in done:
            rd.write_record({**_base_row(c, plan.scenes[c.scene_key], plan.suite_name), "started": now_utc()})
            done.add(c.cell_id)
    todo = [c for c in plan.cells if c.cell_id not in done]
    rd.write_results()

    worker = Worker(rd.path / "worker.log")
    ident = _reference_identity()
    max_depth = int(plan.reference.get("max_depth", 16))
    needed_scenes = {c.scene_key for c in todo}
    ref_paths: dict[str, str] = {}     # ref_id -> path relative to the run
    ref_errors: list = list(manifest.get("reference_errors", []))
    n_rendered = n_cached = 0
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    cols = [TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
            TimeElapsedColumn(), TextColumn("{task.fields[current]}")]
    jobs = [j for j in plan.refs if j.scene_key in needed_scenes]
    uniq_jobs: dict[str, RefJob] = {}
    for j in jobs:
        uniq_jobs.setdefault(j.ref_id, j)
    try:
        with Progress(*cols, disable=not progress, transient=False) as bar:
            t_refs = bar.add_task("references", total=len(uniq_jobs), current="")
            for ref_id, j in uniq_jobs.items():
                bar.update(t_refs, current=f"{j.scene_name} {j.mode}@{j.spp}spp")
                cached = ref_cache_dir() / f"{ref_id}-d{max_depth}-{ident}.npz"
                dst = rd.refs / f"{ref_id}.npz"
                if not cached.exists():
                    job = {**asdict(j), "ref_id": ref_id, "max_depth": max_depth,
                           "path": str(cached.with_name(f".{cached.name}.{os.getpid()}.tmp.npz"))}
                    status, res = worker.call("ref", job, timeout_s * 4)
                    if status == "ok":
                        os.replace(job["path"], cached)
                        n_rendered += 1
                    else:
                        ref_errors.append({"ref": ref_id, "scene": j.scene_name, "status": status,
                                           "message": str(res)})
                        rd.update_manifest(reference_errors=ref_errors)
                        bar.advance(t_refs)
                        continue
                else:
                    n_cached += 1
                _place(cached, dst)
                ref_paths[ref_id] = f"refs/{ref_id}.npz"
                bar.advance(t_refs)

            t_cells = bar.add_task("cells", total=len(plan.cells), completed=len(plan.cells) - len(todo),
                                   current="")
            for c in todo:
                sc = plan.scenes[c.scene_key]
                row = _base_row(c, sc, plan.suite_name)
                row.update(status="running", started=now_utc())
                rd.write_record(row)  # stored before the cell runs: evidence if the run dies
                bar.update(t_cells, current=f"{c.scene_name} / {c.impl} / {c.settings_label}")
                refs = {role: ref_paths[j.ref_id] for role, j in plan.refs_for(c.scene_key, c.spp).items()
                        if j.ref_id in ref_paths}
                job = {"cell_id": c.cell_id, "scene_spec": c.scene_spec, "scene_key": c.scene_key,
                       "impl": c.impl, "settings": c.settings, "refs": refs,
                       "warmup": int(plan.timing.get("warmup", 1)),
                       "repeats": int(plan.timing.get("repeats", 5)),
                       "frames_dir": str(rd.frames), "run_dir": str(rd.path)}
                t0 = time.monotonic()
                status, res = worker.call("cell", job, timeout_s)
                row["cell_wall_s"] = time.monotonic() - t0
                if status == "ok":
                    row.update(res)
                    row["status"] = "ok"
                    row["error"] = None
                else:
                    row["status"] = status
                    row["error"] = str(res)
                row["finished"] = now_utc()
                rd.write_record(row)
                rd.write_results()
                bar.advance(t_cells)
    finally:
        worker.stop()
    df = rd.write_results()
    by_status = df["status"].value_counts().to_dict() if len(df) else {}
    elapsed = time.monotonic() - t_start
    rd.update_manifest(finished=now_utc(), elapsed_s=elapsed, by_status=by_status,
                       reference_errors=ref_errors, refs_rendered=n_rendered, refs_cached=n_cached)
    return RunSummary(str(rd.path), len(df), by_status, n_rendered, n_cached, ref_errors, elapsed)
