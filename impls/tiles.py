"""Image tiles launched from a thread pool: Warp's CPU launches run on one thread each but release
the GIL, so independent tiles use every core. Renderers share this; no renderer logic here."""
from __future__ import annotations

import ctypes
import itertools
import os
import threading
from concurrent.futures import ThreadPoolExecutor


def split_rows(height: int, parts: int) -> list[tuple[int, int]]:
    """``parts`` horizontal bands [y0, y1) covering 0..height, as even as possible."""
    parts = max(1, min(parts, height))
    edges = [round(i * height / parts) for i in range(parts + 1)]
    return [(edges[i], edges[i + 1]) for i in range(parts) if edges[i + 1] > edges[i]]


def _sched_getcpu():
    """libc's sched_getcpu (the CPU the calling thread runs on), or None where there is none."""
    try:
        f = ctypes.CDLL(None).sched_getcpu
    except (AttributeError, OSError):
        return None
    f.restype = ctypes.c_int
    return f if hasattr(os, "sched_setaffinity") else None


class TilePool:
    """Runs ``fn(y0, y1)`` over row bands on ``threads`` threads; blocks until all are done.

    Bands are interleaved (``bands_per_thread`` per thread) so uneven image cost balances out.
    The pool is created once (setup) and reused for every render.
    """

    def __init__(self, height: int, threads: int, bands_per_thread: int = 4):
        self.threads = max(1, threads)
        self.bands = split_rows(height, self.threads * (bands_per_thread if self.threads > 1 else 1))
        self._pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None
        # map(): the caller and threads - 1 helpers of their own (their thread ids, for affinity)
        self._helpers = None
        self._helper_ids = []
        self._getcpu = _sched_getcpu()
        self._cpus = set(os.sched_getaffinity(0)) if self._getcpu is not None else set()

    def run(self, fn) -> None:
        """``fn(y0, y1)`` for every band, the way :meth:`map` runs items (the caller takes bands
        too; the helpers are woken off its CPU). The raytracer's lit box_room 512^2, 2 vs 1
        thread: 1.11-1.78x when the caller waited on two pool threads, 1.84-1.94x so."""
        self.map(lambda band: fn(*band), self.bands)

    def _start_helpers(self) -> None:
        n = self.threads - 1
        self._helpers = ThreadPoolExecutor(n)
        ready = threading.Barrier(n)  # each helper thread reports its id (all started at once)

        def ident():
            ready.wait()
            return threading.get_native_id()

        self._helper_ids = list(self._helpers.map(lambda _: ident(), range(n)))

    def _pin_helpers(self, away: bool) -> None:
        """away: the helpers may run on every allowed CPU but the caller's (else on all)."""
        if self._getcpu is None or len(self._cpus) < 2:
            return
        cpus = self._cpus
        if away:
            cpus = cpus - {self._getcpu()} or cpus
        for tid in self._helper_ids:
            try:
                os.sched_setaffinity(tid, cpus)
            except OSError:
                return

    def map(self, fn, items) -> list:
        """``[fn(i) for i in items]``, the items taken in order from one shared counter by the
        calling thread and ``threads - 1`` helper threads. The caller works instead of
        waiting, and the helpers are woken onto the other CPUs (their affinity: every CPU but
        the caller's, until the caller has run out of items). Measured on the 2-vCPU machine:
        a woken thread was placed on the waker's CPU (40 of 40 wake-ups after the caller had
        been busy), so with the caller waiting on two pool threads both ran on one vCPU, their
        bands one after the other (2 vs 1 thread: 1.0x), and with the caller working beside one
        unpinned helper the two shared its vCPU until the load balancer moved one."""
        items = list(items)
        if self._pool is None or len(items) < 2:
            return [fn(i) for i in items]
        if self._helpers is None:
            self._start_helpers()
        out = [None] * len(items)
        counter = itertools.count()  # next() on it is atomic under the GIL

        def drain():
            while True:
                i = next(counter)
                if i >= len(items):
                    return
                out[i] = fn(items[i])

        self._pin_helpers(True)
        helpers = [self._helpers.submit(drain) for _ in range(min(self.threads, len(items)) - 1)]
        try:
            drain()
        finally:
            self._pin_helpers(False)  # (a helper still working may move to the caller's CPU)
            for h in helpers:
                h.result()
        return out

    def close(self) -> None:
        for pool in (self._pool, self._helpers):
            if pool is not None:
                pool.shutdown(wait=True)
        self._pool = self._helpers = None
