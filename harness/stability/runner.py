"""The runner: resolve who is measured, run the named sweeps, fill breaking points, write
``stability.parquet`` and ``.csv`` atomically, summarise one line per series.

A sweep runs as parts, one per unit (:class:`.sweeps.Sweep`: a tracer, a setting, ...). With
``jobs > 1`` the parts are spread over the calling process and ``jobs - 1`` worker processes
(:mod:`.worker`, each resolving the registry itself), costliest first, one part at a time to
whichever process is free; the rows are put back in the order of the serial run, so the table,
its breaking points and the progress lines are the same whatever ``jobs`` is. A part that
raises, or whose worker dies, is an ``error`` row naming the unit; the run goes on. A worker
that resolves a different unit than the parent (a renderer registered only in the parent)
hands the part back, and the parent runs it."""
from __future__ import annotations

import math
import os
import threading
import time
import traceback
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rastray.scenes import stability as st

from .rows import COLUMNS, SERIES, breaking_points, row
from .subjects import discover
from .sweeps import SWEEPS, unit_key


@dataclass(frozen=True)
class Part:
    """One unit of one sweep: ``part`` indexes ``SWEEPS[sweep].units`` (None: the whole sweep,
    when its units could not be listed: running it gives the error row)."""

    index: int                  # position in the serial run
    sweep: str
    part: int | None
    key: tuple                  # unit_key of the unit, as the parent resolved it
    cost: float


def _error_rows(name, spec, key, exc) -> list[dict]:
    impl, label, variant = key
    msg = "".join(traceback.format_exception_only(type(exc), exc)).strip()[:500]
    return [row(name, impl, label, "-", np.nan, "-", np.nan, spec.get("threshold", 0),
                variant=variant, status="error", message=msg)]


def _subjects_for(spec, ctx):
    return ctx if spec.get("emulate", True) else ctx.without_emulation()  # emulation: slow


def _run_part(spec, ctx, p: Part) -> list[dict]:
    try:
        return SWEEPS[p.sweep](spec, _subjects_for(spec, ctx), p.part)
    except Exception as exc:
        return _error_rows(p.sweep, spec, p.key, exc)


def plan(suite: dict, names, ctx) -> list[Part]:
    """Every part of the named sweeps, in the order of the serial run."""
    parts = []
    for n in names:
        spec = suite[n]
        try:
            units = SWEEPS[n].units(spec, _subjects_for(spec, ctx))
        except Exception:
            units = None
        if units is None:
            parts.append(Part(len(parts), n, None, unit_key(None), SWEEPS[n].cost))
            continue
        for k, u in enumerate(units):
            parts.append(Part(len(parts), n, k, unit_key(u), SWEEPS[n].cost))
    return parts


# ------------------------------------------------------------------ worker processes
_WORKER: dict = {}


def init_worker(filters: bytes | None, impls=None) -> None:
    """Set a worker process up as its parent: Mitsuba's variant (if the parent chose it), the
    parent's warning filters (pickled), and who is measured (resolved now, while the parent
    does the same)."""
    import pickle
    import warnings

    if os.environ.get("RASTRAY_ENV_DONE") == "1":   # the parent chose Mitsuba's variant
        from rastray.harness import env

        env.prepare(quiet=True)
    try:
        warnings.filters[:] = pickle.loads(filters) if filters else warnings.filters
    except Exception:        # a category this process cannot import: keep the defaults
        pass
    _WORKER.update(ctx=discover(impls), impls=impls, suite={})


def worker_part(size: str, impls, p: Part):
    """Run one part in a worker: ('ok', rows, seconds, (pid, start)) or ('foreign', why) when
    this process resolves a different unit than the parent did."""
    t0, start = time.perf_counter(), time.time()
    if "ctx" not in _WORKER or _WORKER["impls"] != impls:
        _WORKER.update(ctx=discover(impls), impls=impls, suite={})
    if size not in _WORKER["suite"]:
        _WORKER["suite"][size] = st.load_suite(size)
    spec, ctx = _WORKER["suite"][size][p.sweep], _WORKER["ctx"]
    if p.part is not None:
        try:
            units = SWEEPS[p.sweep].units(spec, _subjects_for(spec, ctx))
            got = unit_key(units[p.part]) if p.part < len(units) else None
        except Exception as exc:
            got = f"{type(exc).__name__}: {exc}"
        if got != p.key:
            return ("foreign", f"worker resolved {got}, parent {p.key}")
    return ("ok", _run_part(spec, ctx, p), time.perf_counter() - t0, (os.getpid(), start))


class WorkerDied(RuntimeError):
    """A worker process ended while running a part (a renderer aborted or crashed it)."""


class _Worker:
    """One worker process (:mod:`.worker`), started by :meth:`start` or on its first part."""

    def __init__(self, impls=None):
        self.proc = None
        self.impls = impls

    def start(self) -> "_Worker":
        import pickle
        import subprocess
        import sys
        import warnings

        env = dict(os.environ)   # the parent's modules (plugins, tests) importable there too
        env["PYTHONPATH"] = os.pathsep.join(
            p for p in dict.fromkeys([*sys.path, *env.get("PYTHONPATH", "").split(os.pathsep)])
            if p)
        self.proc = subprocess.Popen([sys.executable, "-m", "rastray.harness.stability.worker"],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env)
        try:
            filters = pickle.dumps(list(warnings.filters))
        except Exception:            # a filter that does not pickle: the worker keeps its own
            filters = None
        pickle.dump(("init", filters, self.impls), self.proc.stdin)
        self.proc.stdin.flush()
        return self

    def call(self, *request):
        """The worker's reply; :class:`WorkerDied` if it dies on the way (the next call starts
        a new one)."""
        import pickle

        if self.proc is None:
            self.start()
        try:
            pickle.dump(("part", *request), self.proc.stdin, protocol=pickle.HIGHEST_PROTOCOL)
            self.proc.stdin.flush()
            return pickle.load(self.proc.stdout)
        except (EOFError, OSError, pickle.UnpicklingError):
            code = self.proc.wait()
            self.proc = None
            raise WorkerDied(f"worker process died (exit status {code})") from None

    def close(self):
        if self.proc is not None:
            self.proc.stdin.close()          # end of file: the worker returns
            try:
                self.proc.wait(timeout=30)
            except Exception:
                self.proc.kill()
                self.proc.wait()
            self.proc = None


def _execute(parts, size, impls, suite, ctx, workers, local, done) -> dict:
    """Run ``parts`` in the ``workers`` (:class:`_Worker`) and, with ``local``, here too;
    ``done(part, rows, seconds)`` is called once per part, from this thread for parts run here,
    else from a dispatcher thread (one per worker process). Returns where the parts ran."""
    queue = deque(sorted(parts, key=lambda p: (-p.cost, p.index)))
    lock = threading.Lock()
    handed_back: list = []
    where = {"local": 0, "worker": 0, "handed_back": 0, "worker_deaths": 0, "timeline": []}
    t_run = time.time()

    def take():
        with lock:
            return queue.popleft() if queue else None

    def run_here(p):
        t0, start = time.perf_counter(), time.time()
        rows = _run_part(suite[p.sweep], ctx, p)
        done(p, rows, time.perf_counter() - t0)
        with lock:
            where["local"] += 1
            where["timeline"].append((p.sweep, p.key, os.getpid(), start - t_run,
                                      time.perf_counter() - t0))

    def dispatch(w):
        try:
            while (p := take()) is not None:
                t0 = time.perf_counter()
                try:
                    out = w.call(size, impls, p)
                except Exception as exc:     # it died (a renderer crashed it), or a bad reply
                    with lock:
                        where["worker_deaths"] += isinstance(exc, WorkerDied)
                    done(p, _error_rows(p.sweep, suite[p.sweep], p.key, exc),
                         time.perf_counter() - t0)
                    continue
                if out[0] == "foreign":
                    with lock:
                        handed_back.append(p)
                        where["handed_back"] += 1
                elif out[0] == "failed":
                    done(p, _error_rows(p.sweep, suite[p.sweep], p.key, RuntimeError(out[1])),
                         time.perf_counter() - t0)
                else:
                    done(p, out[1], out[2])
                    with lock:
                        where["worker"] += 1
                        where["timeline"].append((p.sweep, p.key, out[3][0], out[3][1] - t_run,
                                                  out[2]))
        finally:
            w.close()

    threads = [threading.Thread(target=dispatch, args=(w,), daemon=True) for w in workers]
    for t in threads:
        t.start()
    while local and (p := take()) is not None:
        run_here(p)
    for t in threads:
        t.join()
    for p in handed_back:
        run_here(p)
    return where


#: Where the parts of this process's last :func:`run` ran: counts {"local", "worker",
#: "handed_back", "worker_deaths"} and "timeline", one (sweep, unit key, pid, start s after the
#: run began, seconds) per part (diagnostics: the rows never depend on it).
last_run: dict = {}


def run(size: str = "small", sweeps=None, impls=None, ctx=None, progress=None, jobs: int = 1,
        isolate: bool = False):
    """Run the named sweeps (all by default) at ``size`` over every renderer the registry offers
    (or only ``impls``); returns a pandas DataFrame (one row per measurement, COLUMNS first).

    ``jobs``: processes to spread the sweeps' parts over (0: every core): this one and
    ``jobs - 1`` workers; the result is the same for any value. ``isolate``: run every part in
    ``jobs`` worker processes and none here, so a renderer that kills its process (an abort, a
    segfault) costs that part an error row, never the run. A caller-built ``ctx``
    (:class:`.subjects.Subjects`) runs here alone.
    ``progress(name, rows, seconds)`` is called per sweep, in sweep order; ``seconds`` (also the
    ``sweep_s`` column) is the time its parts took, summed over processes."""
    import pandas as pd

    suite = st.load_suite(size)
    names = list(sweeps) if sweeps else list(SWEEPS)
    unknown = [n for n in names if n not in SWEEPS]
    if unknown:
        raise ValueError(f"unknown sweep(s) {unknown}; known: {sorted(SWEEPS)}")
    jobs = max(1, int(jobs) or (os.cpu_count() or 1))
    if ctx is not None:
        jobs, isolate = 1, False     # its subjects live in this process only
    key = frozenset(impls) if impls else None
    # started before this process resolves the registry: they do the same meanwhile
    workers = [_Worker(key).start() for _ in range(jobs if isolate else jobs - 1)]
    try:
        ctx = ctx or discover(impls)
        parts = plan(suite, names, ctx)
    except BaseException:
        for w in workers:
            w.close()
        raise
    keep = max(0, len(parts) - (0 if isolate else 1))     # no more processes than parts
    for w in workers[keep:]:
        w.close()
    workers = workers[:keep]
    got: dict[int, tuple] = {}
    pending = {n: sum(p.sweep == n for p in parts) for n in names}
    reported = [0]
    lock, report_lock = threading.Lock(), threading.Lock()

    def done(p, rows, dt):
        with lock:
            got[p.index] = (rows, dt)
            pending[p.sweep] -= 1

    def report():            # progress lines in sweep order, as soon as a prefix is complete
        while reported[0] < len(names) and pending[names[reported[0]]] == 0:
            n = names[reported[0]]
            rows, dt = _sweep_rows(n)
            if progress:
                progress(n, rows, dt)
            reported[0] += 1

    def _sweep_rows(n):
        mine = [got[p.index] for p in parts if p.sweep == n]
        return [r for rows, _ in mine for r in rows], sum(dt for _, dt in mine)

    def done_and_report(p, rows, dt):
        done(p, rows, dt)
        with report_lock:    # whichever thread completes a sweep's last part prints it
            report()

    last_run.clear()
    last_run.update(_execute(parts, size, key, suite, ctx, workers, not isolate,
                             done_and_report))
    report()
    rows: list[dict] = []
    for n in names:
        got_rows, dt = _sweep_rows(n)
        for r in got_rows:
            r["sweep_s"] = dt
        rows += got_rows
    for impl, why in ctx.missing:
        rows.append(row("renderers", impl, "-", "-", np.nan, "-", np.nan, 0,
                        status="unavailable", message=why))
    df = pd.DataFrame(rows)
    for c in COLUMNS:
        if c not in df:
            df[c] = np.nan
    df = breaking_points(df)
    df["series"] = (df["impl"].astype(str) + " " + df["settings_label"].astype(str) + " "
                    + df["variant"].fillna("").astype(str)).str.strip()
    extra = [c for c in df.columns if c not in COLUMNS]
    return df[COLUMNS + extra]


def write(df, out_dir) -> tuple[Path, Path]:
    """Write ``stability.parquet`` and ``stability.csv`` atomically (temp file + rename)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    pq, csv = out / "stability.parquet", out / "stability.csv"
    df = df.copy()
    for c in df.columns:     # mixed object columns (e.g. case names with NaN) as strings
        if df[c].dtype == object:
            df[c] = df[c].map(lambda x: x if isinstance(x, str) else ("" if x is None or
                                                                      (isinstance(x, float) and
                                                                       math.isnan(x)) else str(x)))
    for path, writer in ((pq, lambda p: df.to_parquet(p, index=False)),
                         (csv, lambda p: df.to_csv(p, index=False))):
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        writer(tmp)
        os.replace(tmp, path)
    return pq, csv


def summary(df) -> list[str]:
    """One line per series: its breaking point (or 'holds')."""
    lines = []
    ok = df[df["status"] == "ok"]
    for key, g in ok.groupby(SERIES, sort=False, dropna=False):
        bp = g["breaking_point"].iloc[0]
        where = "holds" if not np.isfinite(bp) else f"breaks at {g['param'].iloc[0]}={bp:g}"
        lines.append(f"{key[0]:<18} {key[1]:<16} {key[2]:<48} {key[3]:<10} {where}")
    bad = df[df["status"] != "ok"]
    for key, g in bad.groupby(["sweep", "impl", "settings_label", "status"], sort=False):
        lines.append(f"{key[0]:<18} {key[1]:<16} {key[2]:<48} {key[3]}: {g['message'].iloc[0]}")
    return lines
