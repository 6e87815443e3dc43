"""Timing as pytest-benchmark does it: warm-up, calibrated rounds, GC off, median and IQR.

A round calls the function ``loops`` times and divides, so very short renders are not lost in
timer resolution; ``loops`` is calibrated from the warm-up so one round lasts at least
``min_round_s``. Only the function call is inside the timed region.
"""
from __future__ import annotations

import gc
import statistics
import time
from dataclasses import asdict, dataclass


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

    def columns(self, prefix: str = "render") -> dict:
        return {f"{prefix}_s": self.median_s, f"{prefix}_iqr_s": self.iqr_s,
                f"{prefix}_min_s": self.min_s, f"{prefix}_max_s": self.max_s,
                "repeats": self.repeats, "warmup": self.warmup, "loops": self.loops}

    def as_dict(self) -> dict:
        return asdict(self)


def iqr(values) -> float:
    v = sorted(values)
    if len(v) < 2:
        return 0.0
    q = statistics.quantiles(v, n=4, method="inclusive")
    return float(q[2] - q[0])


def measure(fn, *, warmup: int = 1, repeats: int = 5, min_round_s: float = 0.025,
            max_loops: int = 1000) -> Timing:
    """Time ``fn()``: ``warmup`` untimed calls, then ``repeats`` rounds of ``loops`` calls each."""
    if repeats < 1 or warmup < 0:
        raise ValueError(f"repeats must be >= 1 and warmup >= 0, got {repeats}, {warmup}")
    t_warm = None
    for _ in range(warmup):
        t0 = time.perf_counter()
        fn()
        t_warm = time.perf_counter() - t0
    loops = 1
    if t_warm is not None and 0 < t_warm < min_round_s:
        loops = min(max_loops, max(1, int(min_round_s / t_warm) + 1))
    samples = []
    gc_was = gc.isenabled()
    gc.disable()
    try:
        for _ in range(repeats):
            t0 = time.perf_counter()
            for _ in range(loops):
                fn()
            samples.append((time.perf_counter() - t0) / loops)
    finally:
        if gc_was:
            gc.enable()
    return Timing(median_s=float(statistics.median(samples)), iqr_s=iqr(samples),
                  min_s=float(min(samples)), max_s=float(max(samples)),
                  mean_s=float(statistics.fmean(samples)), repeats=repeats, warmup=warmup, loops=loops)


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


def calibrate(repeats: int = 7, threads: int | None = None) -> float:
    """Median time of a fixed CPU workload (~20 ms per thread), run on every core at once (the
    renderers use every core too), measured in the same process just before the cell. Gates
    divide render times by it, so they hold on a loaded or slower machine. Two untimed rounds
    first: a fresh worker's first rounds run slow (page faults, frequency ramp)."""
    import os
    from concurrent.futures import ThreadPoolExecutor

    n = threads or os.cpu_count() or 1
    if n == 1:
        return measure(_calibration_workload, warmup=2, repeats=repeats, min_round_s=0).median_s
    with ThreadPoolExecutor(n) as pool:
        def all_threads():
            list(pool.map(lambda _: _calibration_workload(), range(n)))
        return measure(all_threads, warmup=2, repeats=repeats, min_round_s=0).median_s
