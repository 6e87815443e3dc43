"""Worker processes that trace row bands into shared (memory-mapped) frame buffers.

embreex's ``run`` is a Cython loop that holds the GIL, so threads cannot use a second core;
processes can. They are started with ``subprocess`` (``python -m rastray.impls.embree._worker``),
not ``multiprocessing``: the harness runs cells in daemonic processes, which may not have
multiprocessing children. Each worker receives the packed scene once (pickled on its stdin),
builds its own Embree BVH, maps the buffers (files under /dev/shm) and then answers one
"render" message per frame by writing its bands; a frame costs one small message each way.
A worker whose parent dies sees end-of-file on stdin and exits.
"""
from __future__ import annotations

import os
import pickle
import shutil
import subprocess
import sys
import tempfile
import weakref

import numpy as np

from rastray.impls.base import RenderError

BUFFERS = {  # name -> (dtype, trailing shape given (H, W, spp))
    "dirs": (np.float32, lambda h, w, s: (h, w, s, 3)),
    "centre": (np.float32, lambda h, w, s: (h, w, 3)),
    "rgb": (np.float32, lambda h, w, s: (h, w, 3)),
    "depth": (np.float32, lambda h, w, s: (h, w)),
    "normal": (np.float32, lambda h, w, s: (h, w, 3)),
    "prim": (np.int32, lambda h, w, s: (h, w)),
}


def split_bands(height: int, width: int, spp: int, parts: int, max_rays: int = 1 << 16):
    """Row bands [y0, y1): at least ``parts`` (whole multiples of it, for balance) and none
    holding more than ``max_rays`` camera rays (bounds the numpy temporaries)."""
    rows = max(1, max_rays // max(1, width * spp))
    n = max(parts, -(-height // rows))
    n = min(height, -(-n // parts) * parts)
    edges = [round(i * height / n) for i in range(n + 1)]
    return [(edges[i], edges[i + 1]) for i in range(n) if edges[i + 1] > edges[i]]


def open_buffers(folder: str, shape: tuple, mode: str, names=BUFFERS) -> dict:
    h, w, s = shape
    out = {}
    for name in names:
        dtype, shp = BUFFERS[name]
        out[name] = np.memmap(os.path.join(folder, name), dtype=dtype, mode=mode, shape=shp(h, w, s))
    return out


def _send(stream, obj) -> None:
    pickle.dump(obj, stream, protocol=pickle.HIGHEST_PROTOCOL)
    stream.flush()


def _receive(proc):
    try:
        msg = pickle.load(proc.stdout)
    except EOFError:
        code = proc.wait(timeout=5)
        raise RenderError(f"embree worker {proc.pid} exited (status {code})") from None
    if msg[0] == "error":
        raise RenderError(f"embree worker {proc.pid}: {msg[1]}")
    return msg


def _receive_all(procs) -> list:
    """Every worker's reply (read them all, so the pipes stay in step), then the first error."""
    out, first = [], None
    for p in procs:
        try:
            out.append(_receive(p))
        except RenderError as exc:
            first = first or exc
    if first is not None:
        raise first
    return out


def _shutdown(procs, folder) -> None:
    for p in procs:
        try:
            _send(p.stdin, ("close",))
            p.stdin.close()
        except (OSError, ValueError):
            pass
    for p in procs:
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
    if folder:
        shutil.rmtree(folder, ignore_errors=True)


#: started worker processes whose pool was closed: the next pool in this process takes them
#: (a cell's setup then costs a scene message and a BVH build, not a Python start-up and the
#: embreex import: ~0.3-0.5 s a cell measured on the standard suite)
_IDLE: list = []
_MAX_IDLE = 8


def _take_idle(n: int) -> list:
    _IDLE[:] = [p for p in _IDLE if p.poll() is None]
    got = _IDLE[:n]
    del _IDLE[:n]
    return got


def _release(procs, folder) -> None:
    """Keep live workers for the next pool (the rest are shut down); remove the buffers."""
    for p in procs:
        if p.poll() is None and len(_IDLE) < _MAX_IDLE:
            _IDLE.append(p)
        else:
            _shutdown([p], None)
    if folder:
        shutil.rmtree(folder, ignore_errors=True)


def _close_idle() -> None:
    procs = list(_IDLE)
    _IDLE.clear()
    _shutdown(procs, None)


import atexit  # noqa: E402

atexit.register(_close_idle)


class WorkerPool:
    """``workers`` processes, each owning every ``workers``-th band (interleaved for balance).
    Processes of a closed pool are reused by the next one (``_IDLE``)."""

    def __init__(self, packed, settings: dict, shape: tuple, dirs, centre, bands, workers: int):
        base = "/dev/shm" if os.path.isdir("/dev/shm") and os.access("/dev/shm", os.W_OK) else None
        self.folder = tempfile.mkdtemp(prefix="rastray-embree-", dir=base)
        names = [n for n in BUFFERS if n != "centre" or centre is not None]
        self.buffers = open_buffers(self.folder, shape, "w+", names)
        self.buffers["dirs"][:] = dirs
        if centre is not None:
            self.buffers["centre"][:] = centre
        for n in ("dirs", "centre"):
            if n in self.buffers:
                self.buffers[n].flush()
        self.procs = []
        self._finalizer = weakref.finalize(self, _shutdown, self.procs, self.folder)
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in [*sys.path, env.get("PYTHONPATH", "")] if p)
        self.procs.extend(_take_idle(workers))
        self.reused = len(self.procs)
        for k in range(workers - self.reused):
            self.procs.append(subprocess.Popen(
                [sys.executable, "-m", "rastray.impls.embree._worker"], stdin=subprocess.PIPE,
                stdout=subprocess.PIPE, env=env))
        for k, p in enumerate(self.procs):
            _send(p.stdin, {"packed": packed, "settings": settings, "shape": shape,
                            "folder": self.folder, "centre": centre is not None,
                            "bands": bands[k::workers]})
        self.build_s = max(msg[1] for msg in _receive_all(self.procs))

    def render(self) -> int:
        sent, lost = [], None
        for p in self.procs:
            try:
                _send(p.stdin, ("render",))
                sent.append(p)
            except OSError:  # the worker is gone (killed, crashed)
                lost = lost or RenderError(f"embree worker {p.pid} exited (status {p.poll()})")
        rays = sum(msg[1] for msg in _receive_all(sent))
        if lost is not None:
            raise lost
        return rays

    def close(self) -> None:
        if self._finalizer.detach() is not None:  # not closed yet: keep the workers for reuse
            _release(self.procs, self.folder)
