"""The Dask executor: jobs as Dask tasks, on a LocalCluster by default or on any scheduler.

    ex = DaskExecutor(scheduler=None, workers=2)     # a LocalCluster of 2 single-threaded workers
    ex = DaskExecutor(scheduler="tcp://host:8786")   # an existing cluster

The client (rastray.harness.run) stays the only writer of the run directory: a task returns its
result (a reference, a frame, a row's columns) and the client stores it, exactly as with the local
executor. What a task carries:

* the job itself (scene spec, renderer, settings): plain data;
* for a scene built from a file, the built scene (pickled: meshes and textures already loaded),
  so a remote worker needs neither the scene file nor its mesh files;
* for a cell, the bytes of the references and region masks it compares against (read by the
  client from the run directory), unpacked into a private temporary directory on the worker.

So a remote worker needs rastray installed (same version), nothing else: no shared filesystem.

Crash isolation: inside each Dask worker process a job runs in rastray's own worker subprocess
(the local executor's ``Worker``), so an ``abort()`` or a hang costs that cell (an ``error`` /
``timeout`` result), never the Dask worker. A Dask worker that dies mid-job (killed, OOM) is
retried once on another worker by the scheduler; if that one dies too the job's result is an
``error`` naming it.

Timing: every worker process renders one job at a time (one thread per Dask worker), and the
timed part of a cell (calibration, setup and the warm renders) holds the host's lock exclusively
while all other work of the run on that host (references, region masks, metrics, the client's
frame encoding) holds it shared (``rastray.harness.hostlock``): untimed work overlaps, a timed
render runs alone. Each cell's row records
the host that timed it (``host``, ``host_cpu``, ``host_cores``) and that host's calibration.
"""
from __future__ import annotations

import os
import tempfile
import time
import uuid
from pathlib import Path

from . import Job, JobResult

_WORKER = None          # rastray's worker subprocess inside this Dask worker process


def _timing_lock_path() -> str:
    import socket

    return str(Path(tempfile.gettempdir()) / f"rastray-timing-{socket.gethostname()}.lock")


def _run_on_worker(job: Job, files: dict, scene_blob: bytes | None, startup_s: float) -> JobResult:
    """A Dask task: run ``job`` in this process's rastray worker subprocess."""
    global _WORKER
    import pickle
    import socket

    from .local import Worker

    os.environ.setdefault("RASTRAY_TIMING_LOCK", _timing_lock_path())  # harness.hostlock
    if _WORKER is None:  # its log stays on the worker's machine; errors carry its last lines
        log = Path(tempfile.gettempdir()) / f"rastray-dask-worker-{os.getpid()}.log"
        _WORKER = Worker(log, startup_s)
    payload = dict(job.payload)
    tmp = None
    if files or scene_blob is not None:
        tmp = tempfile.TemporaryDirectory(prefix="rastray-job-")
        root = Path(tmp.name)
        for rel, data in files.items():
            p = root / rel
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_bytes(data)
        if files:
            payload["run_dir"] = str(root)
        if scene_blob is not None:
            p = root / "scene.pickle"
            p.write_bytes(scene_blob)
            payload["scene_spec"] = {**payload["scene_spec"], "pickle": str(p)}
    try:
        res = _WORKER.call(Job(job.kind, job.job_id, payload, job.timeout_s))
    finally:
        if tmp is not None:
            tmp.cleanup()
    host = socket.gethostname()
    res.worker = f"{host} pid {os.getpid()}" + (f" ({res.worker})" if res.worker else "")
    res.job = job
    return pickle.loads(pickle.dumps(res))  # fail here, not in the scheduler, if it cannot travel


class DaskExecutor:
    name = "dask"

    def __init__(self, *, scheduler: str | None = None, workers: int | None = None,
                 log_path: Path | None = None, startup_s: float = 120.0, scenes: dict | None = None):
        import dask
        from dask.distributed import Client, LocalCluster

        self.startup_s = float(startup_s)
        self.scenes = scenes or {}          # scene key -> Scene: shipped for file-based scenes
        self.cluster = None
        # rastray's worker subprocess needs a non-daemonic Dask worker process
        dask.config.set({"distributed.worker.daemon": False})
        import warnings

        # a cell carries its references' bytes on purpose (no shared filesystem needed)
        warnings.filterwarnings("ignore", message=".*Sending large graph.*")
        if scheduler:
            try:
                self.client = Client(scheduler, timeout=30)
            except (OSError, TimeoutError) as exc:
                raise RuntimeError(f"cannot reach the Dask scheduler {scheduler}: {exc}") from None
        else:
            n = int(workers or os.cpu_count() or 1)
            # the client shares this machine with the workers: its frame writing is untimed
            # work too (harness.hostlock), never beside a timed render
            os.environ.setdefault("RASTRAY_TIMING_LOCK", _timing_lock_path())
            self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                        dashboard_address=None, silence_logs=50)
            self.client = Client(self.cluster)
        self.address = self.client.scheduler.address

    def workers(self) -> dict:
        """address -> {'host', 'nthreads', 'pid'} of the cluster's workers."""
        info = self.client.scheduler_info().get("workers", {})
        pids = self.client.run(os.getpid)
        return {a: {"host": w.get("host", ""), "nthreads": w.get("nthreads"), "pid": pids.get(a)}
                for a, w in info.items()}

    def _files(self, job: Job) -> dict:
        """What a cell job reads from the run directory, as bytes (references, region masks)."""
        if job.kind not in ("cell", "regions"):
            return {}
        root = Path(job.payload.get("run_dir", "."))
        rels = list((job.payload.get("refs") or {}).values())
        if job.kind == "regions" and job.payload.get("ref"):
            rels.append(f"refs/{job.payload['ref']}.npz")
        if job.kind == "cell" and job.payload.get("regions"):
            from rastray.harness.store import REGIONS_SUFFIX

            rels.append(f"refs/{job.payload['scene_key']}{REGIONS_SUFFIX}")
        out = {}
        for rel in dict.fromkeys(rels):
            p = root / rel
            if p.is_file():
                out[rel] = p.read_bytes()
        return out

    def _scene_blob(self, job: Job) -> bytes | None:
        spec = job.payload.get("scene_spec") or {}
        sc = self.scenes.get(job.payload.get("scene_key"))
        if "file" not in spec or sc is None:
            return None
        import pickle

        return pickle.dumps(sc)

    def run(self, jobs, on_start=None):
        from dask.distributed import as_completed

        futures = {}
        for job in jobs:
            if on_start is not None:
                on_start(job)
            fut = self.client.submit(_run_on_worker, job, self._files(job), self._scene_blob(job),
                                     self.startup_s, key=f"rastray-{job.kind}-{uuid.uuid4().hex[:12]}",
                                     pure=False, retries=1)
            futures[fut] = (job, time.monotonic())
        for fut in as_completed(list(futures)):
            job, t0 = futures.pop(fut)
            try:
                res = fut.result()
            except Exception as exc:  # KilledWorker after the retry, a result that cannot travel
                res = JobResult(job, "error", f"Dask: {type(exc).__name__}: {exc} (the job's worker "
                                              f"died twice, or its result could not be sent back)",
                                time.monotonic() - t0, "dask")
            yield res

    def close(self) -> None:
        try:
            self.client.close()
        finally:
            if self.cluster is not None:
                self.cluster.close()
