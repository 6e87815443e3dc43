"""Executors: where jobs run. The run (rastray.harness.run) is their one client and the only
writer of the run directory; an executor only carries jobs out and brings results back.

    ex = get_executor("local", log_path=RUN_DIR / "worker.log", startup_s=120)
    for res in ex.run(jobs, on_start=callback):    # results as jobs finish
        res.job, res.status, res.value, res.wall_s  # status: ok | error | timeout
    ex.close()

A :class:`Job` is a plain, serialisable message: ``kind`` ('ref' | 'regions' | 'cell', the
functions of rastray.harness.worker), ``payload`` (scene spec, renderer, settings ...) and its
``timeout_s``, which counts the job's own work from the moment a worker starts it, never the
worker's start-up. ``on_start(job)`` is called when a job is handed to a worker (the client
stores the cell's ``running`` record then). A job that crashes or hangs costs its own result
(``error`` / ``timeout`` with the reason), never the executor.

``local``: one worker process, restarted after a crash or timeout (the default). ``dask``: Dask
distributed, a LocalCluster of single-threaded workers or any scheduler (``executors.dask``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterable, Iterator, Protocol


@dataclass(frozen=True)
class Job:
    kind: str                  # ref | regions | cell
    job_id: str                # ref id, scene key or cell id
    payload: dict = field(hash=False, compare=False, default_factory=dict)
    timeout_s: float = 300.0


@dataclass
class JobResult:
    job: Job
    status: str                # ok | error | timeout
    value: object = None       # the worker's result (ok) or the message (error / timeout)
    wall_s: float = float("nan")   # the job's own time, from the worker's start of it
    worker: str = ""           # which worker ran it (pid, host)


class Executor(Protocol):
    name: str

    def run(self, jobs: Iterable[Job], on_start: Callable[[Job], None] | None = None
            ) -> Iterator[JobResult]: ...

    def close(self) -> None: ...


EXECUTORS = ("local", "dask")


def get_executor(name: str = "local", **kw) -> Executor:
    if name == "local":
        from .local import LocalExecutor

        kw.pop("scheduler", None), kw.pop("workers", None), kw.pop("scenes", None)
        return LocalExecutor(**kw)
    if name == "dask":
        from .dask import DaskExecutor

        return DaskExecutor(**kw)
    raise ValueError(f"unknown executor {name!r}; known: {list(EXECUTORS)}")
