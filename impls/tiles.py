"""Image tiles launched from a thread pool: Warp's CPU launches run on one thread each but release
the GIL, so independent tiles use every core. Renderers share this; no renderer logic here."""
from __future__ import annotations

import itertools
from concurrent.futures import ThreadPoolExecutor


def split_rows(height: int, parts: int) -> list[tuple[int, int]]:
    """``parts`` horizontal bands [y0, y1) covering 0..height, as even as possible."""
    parts = max(1, min(parts, height))
    edges = [round(i * height / parts) for i in range(parts + 1)]
    return [(edges[i], edges[i + 1]) for i in range(parts) if edges[i + 1] > edges[i]]


class TilePool:
    """Runs ``fn(y0, y1)`` over row bands on ``threads`` threads; blocks until all are done.

    Bands are interleaved (``bands_per_thread`` per thread) so uneven image cost balances out.
    The pool is created once (setup) and reused for every render.
    """

    def __init__(self, height: int, threads: int, bands_per_thread: int = 4):
        self.threads = max(1, threads)
        self.bands = split_rows(height, self.threads * (bands_per_thread if self.threads > 1 else 1))
        self._pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None

    def run(self, fn) -> None:
        if self._pool is None:
            for y0, y1 in self.bands:
                fn(y0, y1)
            return
        futures = [self._pool.submit(fn, y0, y1) for y0, y1 in self.bands]
        for fut in futures:
            fut.result()

    def map(self, fn, items) -> list:
        """``[fn(i) for i in items]``, the items taken in order from one shared counter by the
        calling thread and ``threads - 1`` pool threads. The caller works instead of waiting:
        with every thread woken from the pool, Linux placed both workers on the vCPU the caller
        had not been busy on (measured on the 2-vCPU machine: a 2-thread frame right after
        6 ms of other work on the calling thread ran its two bands one after the other on one
        vCPU, 1.0x instead of 1.6x); a running caller keeps its vCPU and the one woken thread
        takes the other."""
        items = list(items)
        if self._pool is None or len(items) < 2:
            return [fn(i) for i in items]
        out = [None] * len(items)
        counter = itertools.count()  # next() on it is atomic under the GIL

        def drain():
            while True:
                i = next(counter)
                if i >= len(items):
                    return
                out[i] = fn(items[i])

        helpers = [self._pool.submit(drain) for _ in range(min(self.threads, len(items)) - 1)]
        try:
            drain()
        finally:
            for h in helpers:
                h.result()
        return out

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
