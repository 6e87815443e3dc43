"""Honest timings on a shared machine: a readers-writer lock per host.

When several executor workers share one machine (a Dask LocalCluster, or two Dask workers on one
node), the timed part of a cell -- calibration, ``setup()`` and the warm renders -- must not run
beside anything else of the run. ``timed()`` takes the host's lock exclusively; every other
piece of work (scene building, reference renders, region masks, metrics, the client's frame
encoding) takes it shared, so untimed work overlaps freely and a timed render waits until the
machine is quiet and keeps it quiet. The lock is a file (``RASTRAY_TIMING_LOCK``, set by the Dask
executor; unset: no locking, as for the local executor, which runs one job at a time anyway).
"""
from __future__ import annotations

import os

ENV = "RASTRAY_TIMING_LOCK"


class _HostLock:
    def __init__(self, exclusive: bool):
        self.exclusive = exclusive
        self.fd = None

    def __enter__(self):
        path = os.environ.get(ENV)
        if path:
            import fcntl

            self.fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
            fcntl.flock(self.fd, fcntl.LOCK_EX if self.exclusive else fcntl.LOCK_SH)
        return self

    def __exit__(self, *exc):
        if self.fd is not None:
            import fcntl

            fcntl.flock(self.fd, fcntl.LOCK_UN)
            os.close(self.fd)
            self.fd = None
        return False


def timed() -> _HostLock:
    """Held around calibration, setup and the timed renders: nothing else of the run on this host."""
    return _HostLock(True)


def untimed() -> _HostLock:
    """Held around untimed work: overlaps other untimed work, never a timed render."""
    return _HostLock(False)
