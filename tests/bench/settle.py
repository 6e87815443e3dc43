"""Between two timed renders of a benchmark: wait until the process's own threads are idle.

Dr.Jit's thread pool (Mitsuba's LLVM variants) keeps spinning after ``mi.render`` returns:
measured on the 2-core machine, 15-20 ms of CPU time in the 20-500 ms after a 512^2 ``direct``
render, i.e. one of the two cores for about as long as one of our frames takes. In a round-robin
the contender timed next ran with one core (our 2-thread raytracer: as slow as on 1 thread). The
benchmarks call :func:`settle` before every timed call, outside the timing, so each contender
starts on an idle process, whoever ran before it."""
from __future__ import annotations

import time


def settle(max_s: float = 0.3, window_s: float = 0.004, idle_share: float = 0.1) -> float:
    """Sleep until a ``window_s`` window in which the process used under ``idle_share`` of one
    core (the calling thread sleeps, so that is everyone else's CPU), at most ``max_s``; returns
    the time waited."""
    t_end = time.perf_counter() + max_s
    t0 = time.perf_counter()
    while time.perf_counter() < t_end:
        c0 = time.process_time()
        time.sleep(window_s)
        if time.process_time() - c0 < idle_share * window_s:
            break
    return time.perf_counter() - t0
