"""The run: plan -> references -> region masks -> cells, one row per cell; the one writer of the
run directory (rastray.harness.store.RunDir) and the client of an executor
(rastray.harness.executors) that carries the jobs out.

Per cell (rastray.harness.worker): calibration workload, the renderer's lifecycle (``setup()``
timed as setup_s, warm-up, timed repeats: median, IQR), the frame, metrics against the run's
references with the scene's region masks. A crash, abort or timeout becomes a row with status
``error``/``timeout`` and the message; the run goes on with a fresh worker.

References come from the reference provider (rastray.harness.refprovider), rendered once per
(scene, mode, spp) and cached on disk under a key of the provider's identity (its version,
variant and source hash), scene key, mode, spp and max depth. Every cached or stored entry is
read back through the provider's codec with its key before it is used; a bad one (empty,
truncated, garbage, a checksum or key that does not match) is named in a warning, moved aside
and re-rendered. The run directory gets its own copy. Region masks are computed once per scene
and stored beside the references.

Only one process works on a run directory at a time (a lock that a killed process does not
leave behind); temp files of interrupted writes are removed at the start and the end.
"""
from __future__ import annotations

import hashlib
import json
import math
import sys
import time
from dataclasses import dataclass, field

from rastray.harness import env
from rastray.harness import hostlock
from rastray.harness.executors import Job, get_executor
from rastray.harness.plan import Cell, Plan, RefJob
from rastray.harness.refprovider import ReferenceCorrupt, key_json, reference_meta, reference_provider
from rastray.harness.store import (FINAL, RunDir, RunDirError, RunDirLocked, git_revision, move_aside, now_utc,
                                   remove_stray_temp)
from rastray.harness.timing import TimingSettings

#: exit statuses of ``rastray run`` (also in its --help and the README)
EXIT_OK = 0              # finished: every reference rendered, at least one cell measured
EXIT_USAGE = 2           # bad arguments or input, an existing run without --resume, a locked run
EXIT_REFERENCE_FAILED = 3  # finished, but a reference failed: its cells have no metrics
EXIT_NOTHING_MEASURED = 4  # finished, but no cell gave a result (every cell failed or could not run)
#: results.parquet/.csv are rewritten at most this often during a run (every cell's record is
#: written at once; a reader of a run that is still going, or was killed, builds the table from
#: the records when they are newer: RunDir.results_stale)
RESULTS_EVERY_S = 20.0
EXIT_HELP = """exit status: 0 the run finished, every reference rendered and at least one cell measured;
2 bad arguments or input, an existing run directory without --resume, or a run directory in use;
3 a reference failed (its cells have no metrics; --resume renders it and reruns them);
4 no cell was measured (every cell failed, timed out or could not run)"""


class RunError(RuntimeError):
    """The run cannot start (bad arguments, an existing or locked run directory ...)."""


def ref_cache_dir():
    d = env.cache_dir() / "refs"
    d.mkdir(parents=True, exist_ok=True)
    return d


def reference_key(identity: dict, job: RefJob, max_depth: int) -> dict:
    """What a reference depends on: who renders it (with its source hash), what and how."""
    return {"provider": identity, "scene_key": job.scene_key, "mode": job.mode, "spp": int(job.spp),
            "max_depth": int(max_depth)}


def cache_file(ref_id: str, key: str):
    return ref_cache_dir() / f"{ref_id}-{hashlib.sha256(key_json(key).encode()).hexdigest()[:16]}.npz"


def check_timeout(value) -> float | None:
    """--timeout: None (the suite's) or a finite number of seconds > 0."""
    if value is None:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise RunError(f"--timeout: expected a number of seconds, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise RunError(f"--timeout: must be a finite number of seconds > 0, got {value!r}")
    return v


def _impl_roles(impl: str) -> dict:
    """The renderer's declared family and origin (class attributes, never its name)."""
    from rastray.impls import base

    try:
        cls = base.get(impl)
    except KeyError:
        return {"impl_family": "", "impl_origin": ""}
    return {"impl_family": getattr(cls, "family", ""), "impl_origin": getattr(cls, "origin", "ours")}


def _base_row(cell: Cell, scene, suite_name: str) -> dict:
    spec = cell.scene_spec
    row = {
        "cell_id": cell.cell_id, "suite": suite_name, "scene": cell.scene_name,
        "scene_key": cell.scene_key, "scene_spec": json.dumps(spec, sort_keys=True, default=str),
        "generator": spec.get("generator") or f"file:{spec.get('file')}",
        "scene_params": json.dumps(spec.get("params", {}), sort_keys=True, default=str),
        "features": ",".join(sorted(scene.requires)), "scene_description": scene.description,
        "width": scene.camera.width, "height": scene.camera.height,
        "pixels": scene.camera.width * scene.camera.height,
        "num_triangles": scene.num_triangles, "num_spheres": len(scene.spheres),
        "num_lights": len(scene.lights), "degenerate_triangles": scene.degenerate_triangles,
        "impl": cell.impl, **_impl_roles(cell.impl),
        "settings": json.dumps(cell.settings, sort_keys=True),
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
    cells_run: int = 0
    warnings: list = field(default_factory=list)

    @property
    def exit_status(self) -> int:
        if not self.by_status.get("ok"):
            return EXIT_NOTHING_MEASURED
        if self.ref_errors:
            return EXIT_REFERENCE_FAILED
        return EXIT_OK


def _warn(msg: str) -> None:
    print(f"rastray: warning: {msg}", file=sys.stderr, flush=True)


class _References:
    """The run's references: verified where stored, rendered where missing or bad."""

    def __init__(self, rd: RunDir, plan: Plan, provider, max_depth: int, warn):
        self.rd, self.plan, self.provider, self.max_depth, self.warn = rd, plan, provider, max_depth, warn
        self.identity = provider.identity()
        self.meta: dict[str, dict] = {}       # ref_id -> the reference's meta (available refs)
        self.errors: list[dict] = []
        self.warnings: list[str] = []
        self.changed: set[str] = set()        # scenes whose references were (re)placed in the run
        self.rendered = self.cached = 0

    def key(self, job: RefJob) -> str:
        """The cache key as the codec stores it: canonical JSON of :func:`reference_key`."""
        return key_json(reference_key(self.identity, job, self.max_depth))

    def _bad(self, exc, path) -> None:
        moved = move_aside(path)
        msg = f"{exc}; moved aside to {moved.name}, rendering it again"
        self.warnings.append(msg)
        self.warn(msg)

    def resolve(self, job: RefJob) -> bool:
        """True when the run holds a verified copy (its own, or one from the cache)."""
        key = self.key(job)
        dst = self.rd.ref_path(job.ref_id)
        if dst.exists():
            try:
                self.meta[job.ref_id] = dict(self.rd.reference(job.ref_id, key=key).meta)
                return True
            except ReferenceCorrupt as exc:
                self._bad(exc, dst)
        cached = cache_file(job.ref_id, key)
        if cached.exists():
            try:
                ref = self.provider.load(cached, key=key)
            except ReferenceCorrupt as exc:
                self._bad(exc, cached)
            else:
                self.rd.place_reference(cached, job.ref_id)
                self.meta[job.ref_id] = dict(ref.meta)
                self.changed.add(job.scene_key)
                self.cached += 1
                return True
        return False

    def job(self, j: RefJob, timing: TimingSettings) -> Job:
        return Job("ref", j.ref_id, {"scene_spec": j.scene_spec, "scene_key": j.scene_key, "mode": j.mode,
                                     "spp": j.spp, "max_depth": self.max_depth, "scene_name": j.scene_name},
                   timing.reference_timeout_s)

    def store(self, j: RefJob, res) -> None:
        if res.status == "ok":
            ref = res.value["reference"]
            key = self.key(j)
            cached = cache_file(j.ref_id, key)
            self.provider.save(ref, cached, key=key)
            self.rd.place_reference(cached, j.ref_id)
            self.meta[j.ref_id] = dict(ref.meta)
            self.changed.add(j.scene_key)
            self.rendered += 1
        else:
            e = {"ref": j.ref_id, "scene": j.scene_name, "status": res.status, "message": str(res.value)}
            self.errors.append(e)
            self.warn(f"reference {j.ref_id} ({j.scene_name} {j.mode}@{j.spp}spp) failed: {res.value}")


def run_plan(plan: Plan, out, *, resume: bool = False, retry_failed: bool = False,
             command: list[str] | None = None, timeout_s: float | None = None,
             progress: bool = True, suite_path: str = "", executor: str = "local",
             executor_options: dict | None = None, exr: bool = False,
             warn=_warn) -> RunSummary:
    timeout_s = check_timeout(timeout_s)
    try:
        timing = TimingSettings.from_dict({**plan.timing, **({"timeout_s": timeout_s} if timeout_s else {})})
    except ValueError as exc:
        raise RunError(str(exc)) from None
    rd = RunDir(out)
    if rd.manifest_path.exists() and not resume:
        raise RunError(f"{rd.path} already holds a run; use --resume to continue it or choose "
                       f"another --out (results are never overwritten)")
    try:
        rd.lock()
    except RunDirLocked as exc:
        raise RunError(str(exc)) from None
    try:
        return _run_locked(plan, rd, timing, resume=resume, retry_failed=retry_failed, command=command,
                           progress=progress, suite_path=suite_path, executor=executor, warn=warn,
                           executor_options=executor_options or {}, exr=bool(exr))
    except RunDirError as exc:  # e.g. a damaged manifest.json on --resume
        raise RunError(str(exc)) from None
    finally:
        rd.clean_temp()
        rd.unlock()


def _run_locked(plan: Plan, rd: RunDir, timing: TimingSettings, *, resume, retry_failed, command,
                progress, suite_path, executor, warn, executor_options, exr) -> RunSummary:
    info = env.prepare(quiet=True)
    t_start = time.monotonic()
    if resume and rd.manifest_path.exists():
        old = rd.read_manifest()
        if old.get("suite") != plan.suite_name:
            raise RunError(f"--resume: {rd.path} holds suite {old.get('suite')!r}, not {plan.suite_name!r}")
    rd.create()
    rd.clean_temp()
    remove_stray_temp(ref_cache_dir(), only_dead=True)
    provider = reference_provider()
    md = plan.reference.get("max_depth")
    max_depth = provider.default_max_depth if md is None else int(md)
    manifest = rd.read_manifest() if resume else {}
    manifest.update({
        "rastray_format": 1, "suite": plan.suite_name, "suite_path": suite_path,
        "command": command or sys.argv, "versions": env.versions(), "host": env.host_fingerprint(),
        "git": git_revision(), "env": env_dict(info),
        "reference": {**plan.reference, "max_depth": max_depth, "provider": provider.identity()},
        "timing": timing.as_dict(), "executor": executor, "cells_planned": len(plan.cells),
        "refs_planned": len({j.ref_id for j in plan.refs}), "frames_exr": bool(exr),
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
    rd.write_results()

    try:
        ex = get_executor(executor, log_path=rd.path / "worker.log", startup_s=timing.startup_s,
                          scenes=plan.scenes, **executor_options)
    except (RuntimeError, OSError, ValueError) as exc:
        raise RunError(f"--executor {executor}: {exc}") from None
    if executor != "local":
        manifest["executor_address"] = getattr(ex, "address", "")
        rd.write_manifest(manifest)
    refs = _References(rd, plan, provider, max_depth, warn)
    runnable = [c for c in plan.cells if c.planned_status == "ok"]
    scenes_with_cells = {c.scene_key for c in runnable}
    uniq: dict[str, RefJob] = {}
    for j in plan.refs:
        if j.scene_key in scenes_with_cells:
            uniq.setdefault(j.ref_id, j)
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    cols = [TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
            TimeElapsedColumn(), TextColumn("{task.fields[current]}")]
    n_run = 0
    t_table = time.monotonic()
    try:
        with Progress(*cols, disable=not progress, transient=False, console=Console(stderr=True)) as bar:
            # ---- references: every one the runnable cells need, verified or rendered
            t_refs = bar.add_task("references", total=len(uniq), current="")
            render = []
            for j in uniq.values():
                if refs.resolve(j):
                    bar.advance(t_refs)
                else:
                    render.append(j)
            by_id = {j.ref_id: j for j in render}
            for res in ex.run((refs.job(j, timing) for j in render),
                              on_start=lambda job: bar.update(t_refs, current=job.job_id)):
                refs.store(by_id[res.job.job_id], res)
                bar.advance(t_refs)
            rd.update_manifest(reference_errors=refs.errors, cache_warnings=refs.warnings)

            # ---- which cells run: new ones, and measured ones whose reference was missing then
            todo = []
            for c in runnable:
                rec = records.get(c.cell_id) or {}
                if c.cell_id not in done:
                    todo.append(c)
                elif rec.get("status") == "ok" and rec.get("ref_missing"):
                    missing = [plan.refs_for(c.scene_key, c.spp).get(role) for role in
                               str(rec["ref_missing"]).split(",")]
                    if any(m is not None and m.ref_id in refs.meta for m in missing):
                        todo.append(c)

            # ---- region masks: once per scene, stored beside its references
            region_jobs = []
            for key in sorted({c.scene_key for c in todo}):
                if key not in refs.changed:  # masks of the very references the run holds
                    try:
                        rd.regions(key)
                        continue
                    except Exception:  # absent or unreadable: computed (again)
                        pass
                src = next((j for j in uniq.values() if j.scene_key == key and j.mode == "visibility"
                            and j.ref_id in refs.meta), None) or next(
                    (j for j in uniq.values() if j.scene_key == key and j.ref_id in refs.meta), None)
                if src is not None:
                    region_jobs.append(Job("regions", key, {"scene_spec": src.scene_spec, "scene_key": key,
                                                            "ref": src.ref_id, "run_dir": str(rd.path)},
                                           timing.reference_timeout_s))
            for res in ex.run(region_jobs):
                if res.status == "ok":
                    rd.write_regions(res.job.job_id, res.value["masks"], res.value["notes"],
                                     source=res.job.payload["ref"])
                else:  # the cells compute their own masks then: slower, same result
                    warn(f"region masks of scene {res.job.job_id} failed: {res.value}")

            # ---- cells
            t_cells = bar.add_task("cells", total=len(plan.cells), completed=len(plan.cells) - len(todo),
                                   current="")
            rows: dict[str, dict] = {}
            cells = {c.cell_id: c for c in todo}

            def cell_job(c: Cell) -> Job:
                roles = plan.refs_for(c.scene_key, c.spp)
                have = {role: f"refs/{j.ref_id}.npz" for role, j in roles.items() if j.ref_id in refs.meta}
                row = _base_row(c, plan.scenes[c.scene_key], plan.suite_name)
                trust = next((refs.meta[roles[r].ref_id] for r in ("whitted", "visibility")
                              if r in roles and roles[r].ref_id in refs.meta), None)
                row.update(reference_meta(trust))
                row["ref_missing"] = ",".join(sorted(set(roles) - set(have)))
                rows[c.cell_id] = row
                return Job("cell", c.cell_id, {
                    "cell_id": c.cell_id, "scene_spec": c.scene_spec, "scene_key": c.scene_key,
                    "impl": c.impl, "settings": c.settings, "refs": have,
                    "regions": rd.regions_path(c.scene_key).exists(), "timing": timing.as_dict(),
                    "run_dir": str(rd.path)}, timing.timeout_s)

            def started(job: Job) -> None:
                row = rows[job.job_id]
                row.update(status="running", started=now_utc())
                rd.write_record(row)  # stored before the cell runs: evidence if the run dies
                c = cells[job.job_id]
                bar.update(t_cells, current=f"{c.scene_name} / {c.impl} / {c.settings_label}")

            for res in ex.run((cell_job(c) for c in todo), on_start=started):
                row = rows[res.job.job_id]
                row["cell_wall_s"] = res.wall_s
                row["worker"] = res.worker
                if res.status == "ok":
                    value = dict(res.value)
                    frame = value.pop("frame", None)
                    maps = value.pop("maps", None)
                    status = value.pop("status", "ok")
                    row["error"] = value.pop("error", None)
                    row.update(value)
                    if frame is not None:
                        t0 = time.perf_counter()
                        with hostlock.untimed():  # never beside a timed render on this host
                            row.update(rd.write_frame(res.job.job_id, frame, maps=maps, exr=exr))
                        row["frame_write_s"] = time.perf_counter() - t0
                    row["status"] = status
                else:
                    row["status"] = res.status
                    row["error"] = str(res.value)
                row["finished"] = now_utc()
                rd.write_record(row)  # the record is the result; the table is its copy
                if time.monotonic() - t_table > RESULTS_EVERY_S:
                    rd.write_results()
                    t_table = time.monotonic()
                n_run += 1
                bar.advance(t_cells)
    except BaseException:  # an interrupted run's table still holds every record written
        try:
            rd.write_results()
        except Exception:
            pass
        raise
    finally:
        ex.close()
    df = rd.write_results()
    by_status = {str(k): int(v) for k, v in df["status"].value_counts().items()} if len(df) else {}
    elapsed = time.monotonic() - t_start
    rd.update_manifest(finished=now_utc(), elapsed_s=elapsed, by_status=by_status,
                       reference_errors=refs.errors, cache_warnings=refs.warnings,
                       refs_rendered=refs.rendered, refs_cached=refs.cached, cells_run=n_run)
    return RunSummary(str(rd.path), len(df), by_status, refs.rendered, refs.cached, refs.errors, elapsed,
                      n_run, refs.warnings)


def env_dict(info) -> dict:
    from dataclasses import asdict, is_dataclass

    return asdict(info) if is_dataclass(info) else dict(info or {})
