"""Timing as pytest-benchmark does it: warm-up, calibrated rounds, GC off, median and IQR.

A round calls the function ``loops`` times and divides, so very short renders are not lost in
timer resolution; ``loops`` is calibrated from the warm-up so one round lasts at least
``min_round_s``. Only the function call is inside the timed region.
"""
from __future__ import annotations

import dataclasses
import gc
import math
import statistics
import time
from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class TimingSettings:
    """How a run times its cells: the one place these defaults live (a suite's ``[timing]``
    table and ``rastray run --timeout/--repeats/--warmup`` override them).

    ================  =====  =======  ===========================================================
    field             type   default  what it trades
    ================  =====  =======  ===========================================================
    warmup            int    1        untimed renders before timing (caches, first-touch pages)
    repeats           int    5        timed rounds; the row reports their median and IQR
    timeout_s         float  300      limit on a cell's own work (scene set-up, calibration,
                                      ``setup()``, renders, metrics), counted from the moment
                                      the worker starts the job: worker start-up and imports are
                                      not counted. A reference render gets 4x this
    min_round_s       float  0.025    a round repeats a short render until it lasts this long,
                                      so timer resolution does not dominate
    max_loops         int    1000     cap on the renders of one round
    startup_s         float  120      limit on a worker's start-up (process spawn, imports,
                                      plugin loading) before it takes a job
    ================  =====  =======  ===========================================================
    """

    warmup: int = 1
    repeats: int = 5
    timeout_s: float = 300.0
    min_round_s: float = 0.025
    max_loops: int = 1000
    startup_s: float = 120.0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ValueError(f"timing.{f.name}: expected a number, got {v!r}")
            if f.type in ("int", int) and not float(v).is_integer():
                raise ValueError(f"timing.{f.name}: expected an integer, got {v!r}")
        if self.repeats < 1:
            raise ValueError(f"timing.repeats: must be at least 1, got {self.repeats}")
        if self.warmup < 0:
            raise ValueError(f"timing.warmup: must be >= 0, got {self.warmup}")
        for name in ("timeout_s", "startup_s"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"timing.{name}: must be a finite number of seconds > 0, got {v!r}")
        if not (math.isfinite(self.min_round_s) and self.min_round_s >= 0):
            raise ValueError(f"timing.min_round_s: must be finite and >= 0, got {self.min_round_s!r}")
        if self.max_loops < 1:
            raise ValueError(f"timing.max_loops: must be at least 1, got {self.max_loops}")

    @property
    def reference_timeout_s(self) -> float:
        return 4.0 * self.timeout_s

    @classmethod
    def from_dict(cls, values: dict | None, *, source: str = "timing") -> "TimingSettings":
        """From a mapping (a suite's [timing] table); unknown keys are named."""
        values = dict(values or {})
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise ValueError(f"{source}: unknown key(s) {unknown}; valid: {sorted(names)}")
        return cls(**values)

    def as_dict(self) -> dict:
        return asdict(self)


DEFAULTS = TimingSettings()


@dataclass
class Timing:
    median_s: float
    iqr_s: float
    min_s: float
    max_s: float
    mean_s: float
    repeats: int
    warmup: int
    loops: int
    timed_total_s: float = float("nan")   # wall time of the timed rounds together
    warmup_total_s: float = float("nan")  # wall time of the untimed warm-up calls

    def columns(self, prefix: str = "render") -> dict:
        return {f"{prefix}_s": self.median_s, f"{prefix}_iqr_s": self.iqr_s,
                f"{prefix}_min_s": self.min_s, f"{prefix}_max_s": self.max_s,
                "repeats": self.repeats, "warmup": self.warmup, "loops": self.loops,
                f"{prefix}_timed_total_s": self.timed_total_s, f"{prefix}_warmup_total_s": self.warmup_total_s}

    def as_dict(self) -> dict:
        return asdict(self)


def iqr(values) -> float:
    v = sorted(values)
    if len(v) < 2:
        return 0.0
    q = statistics.quantiles(v, n=4, method="inclusive")
    return float(q[2] - q[0])


def measure(fn, *, warmup: int = DEFAULTS.warmup, repeats: int = DEFAULTS.repeats,
            min_round_s: float = DEFAULTS.min_round_s, max_loops: int = DEFAULTS.max_loops) -> Timing:
    """Time ``fn()``: ``warmup`` untimed calls, then ``repeats`` rounds of ``loops`` calls each."""
    if repeats < 1 or warmup < 0:
        raise ValueError(f"repeats must be >= 1 and warmup >= 0, got {repeats}, {warmup}")
    t_warm = None
    warm_total = 0.0
    for _ in range(warmup):
        t0 = time.perf_counter()
        fn()
        t_warm = time.perf_counter() - t0
        warm_total += t_warm
    loops = 1
    if t_warm is not None and 0 < t_warm < min_round_s:
        loops = min(max_loops, max(1, int(min_round_s / t_warm) + 1))
    samples = []
    total = 0.0
    gc_was = gc.isenabled()
    gc.disable()
    try:
        for _ in range(repeats):
            t0 = time.perf_counter()
            for _ in range(loops):
                fn()
            dt = time.perf_counter() - t0
            total += dt
            samples.append(dt / loops)
    finally:
        if gc_was:
            gc.enable()
    return Timing(median_s=float(statistics.median(samples)), iqr_s=iqr(samples),
                  min_s=float(min(samples)), max_s=float(max(samples)),
                  mean_s=float(statistics.fmean(samples)), repeats=repeats, warmup=warmup, loops=loops,
                  timed_total_s=total, warmup_total_s=warm_total)


def _calibration_workload() -> float:
    import numpy as np

    rng = np.random.default_rng(1234)
    a = rng.random((160, 160))
    acc = 0.0
    for _ in range(4):
        a = np.tanh(a @ a.T * 1e-3)
        acc += float(a.sum())
    s = 0
    for i in range(60000):  # an interpreter-bound part too: renders are launched from Python
        s += i * i % 7
    return acc + s


_CALIBRATED = False


def calibrate(repeats: int | None = None, threads: int | None = None) -> float:
    """Median time of a fixed CPU workload (~10-20 ms a round), run on every core at once (the
    renderers use every core too), measured in the same process just before the cell. Gates
    divide render times by it, so they hold on a loaded or slower machine. A process's first
    calibration runs two untimed rounds and 7 timed ones (a fresh worker's first rounds run slow:
    page faults, frequency ramp); later ones, in a warm process, one and 3 (it runs before every
    cell: 9 rounds cost a standard run ~16 s, 4 rounds ~7 s; the median of 3 still ignores one
    disturbed round)."""
    import os
    from concurrent.futures import ThreadPoolExecutor

    global _CALIBRATED
    warm = 1 if _CALIBRATED else 2
    if repeats is None:
        repeats = 3 if _CALIBRATED else 7
    _CALIBRATED = True
    n = threads or os.cpu_count() or 1
    if n == 1:
        return measure(_calibration_workload, warmup=warm, repeats=repeats, min_round_s=0).median_s
    with ThreadPoolExecutor(n) as pool:
        def all_threads():
            list(pool.map(lambda _: _calibration_workload(), range(n)))
        return measure(all_threads, warmup=warm, repeats=repeats, min_round_s=0).median_s
