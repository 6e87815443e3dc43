"""The local executor: one worker process (``rastray.harness.worker.worker_main``) on this
machine, jobs one at a time, the worker restarted after a crash or a timeout.

Timeouts: a fresh worker has ``startup_s`` to say it is ready (spawn, imports, plugins) and a job
``startup_s`` more to begin its own work (scene build); from the worker's ``begin`` the job has
its ``timeout_s``. So ``--timeout 1`` limits what the cell does, not how long Python takes to
start.
"""
from __future__ import annotations

import multiprocessing as mp
import signal
import time
from pathlib import Path

from . import Job, JobResult


def _signal_name(code: int | None) -> str:
    if code is None:
        return "unknown"
    if code < 0:
        try:
            return signal.Signals(-code).name
        except ValueError:
            return f"signal {-code}"
    return f"exit code {code}"


class _Died(Exception):
    pass


class Worker:
    """One worker process and its pipe."""

    def __init__(self, log_path: Path | None, startup_s: float):
        self.log_path = Path(log_path) if log_path else None
        self.startup_s = float(startup_s)
        self.proc = None
        self.conn = None
        self._log_start = 0

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc is not None else None

    def start(self) -> None:
        from rastray.harness.worker import worker_main

        ctx = mp.get_context("spawn")
        parent, child = ctx.Pipe()
        self.proc = ctx.Process(target=worker_main, args=(child, str(self.log_path) if self.log_path else None),
                                daemon=True)
        self.proc.start()
        child.close()
        self.conn = parent
        msg = self._wait(time.monotonic() + self.startup_s)
        if msg is None:
            self.kill()
            raise TimeoutError(f"worker start-up took longer than {self.startup_s:g} s (worker killed)")
        if msg[0] != "ready":
            self.kill()
            raise RuntimeError(f"worker start-up failed: {msg}")

    def _wait(self, deadline: float):
        """The next message before ``deadline`` (None on timeout); _Died if the process ends."""
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            try:
                ready = self.conn.poll(min(0.1, left))
            except (EOFError, OSError):
                ready = False
            if ready:
                try:
                    return self.conn.recv()
                except (EOFError, OSError):
                    pass
            if not self.proc.is_alive():
                # a message sent just before exiting is still in the pipe
                try:
                    if self.conn.poll(0):
                        return self.conn.recv()
                except (EOFError, OSError):
                    pass
                self.proc.join(1)
                code = self.proc.exitcode
                self.proc = None
                tail = self._log_tail()
                raise _Died(f"worker died ({_signal_name(code)})" + (f": {tail}" if tail else ""))

    def call(self, job: Job) -> JobResult:
        who = ""
        try:
            if self.proc is None or not self.proc.is_alive():
                self.start()
            who = f"pid {self.pid}"
            self._log_start = self._log_size()
            self.conn.send((job.kind, {**job.payload, "job_id": job.job_id}))
            msg = self._wait(time.monotonic() + self.startup_s)
            if msg is None:
                self.kill()
                return JobResult(job, "timeout", f"the job did not start within {self.startup_s:g} s "
                                                 f"(worker killed)", worker=who)
            t_begin = time.monotonic()
            if msg[0] == "begin":
                msg = self._wait(t_begin + job.timeout_s)
            wall = time.monotonic() - t_begin
            if msg is None:
                self.kill()
                return JobResult(job, "timeout", f"timed out after {job.timeout_s:g} s (worker killed)",
                                 wall, who)
            if msg[0] == "ok":
                return JobResult(job, "ok", msg[1], wall, who)
            return JobResult(job, "error", str(msg[1]), wall, who)
        except _Died as exc:
            return JobResult(job, "error", str(exc), worker=who)
        except (TimeoutError, RuntimeError, BrokenPipeError, OSError) as exc:
            self.kill()
            return JobResult(job, "error", str(exc), worker=who)

    def _log_size(self) -> int:
        try:
            return self.log_path.stat().st_size if self.log_path else 0
        except OSError:
            return 0

    def _log_tail(self) -> str:
        if not self.log_path:
            return ""
        try:
            with open(self.log_path, "rb") as fh:
                fh.seek(self._log_start)
                text = fh.read().decode(errors="replace")
        except OSError:
            return ""
        lines = [ln for ln in text.splitlines() if ln.strip() and not ln.startswith("--- ")]
        return " | ".join(lines[-2:])[-300:]

    def kill(self) -> None:
        if self.proc is not None and self.proc.is_alive():
            self.proc.kill()
            self.proc.join(5)
        self.proc = None

    def stop(self) -> None:
        if self.proc is not None and self.proc.is_alive():
            try:
                self.conn.send(("stop", {}))
                self.proc.join(10)
            except (BrokenPipeError, OSError):
                pass
        self.kill()


class LocalExecutor:
    name = "local"

    def __init__(self, *, log_path: Path | None = None, startup_s: float = 120.0):
        self.worker = Worker(log_path, startup_s)

    def run(self, jobs, on_start=None):
        for job in jobs:
            if on_start is not None:
                on_start(job)
            yield self.worker.call(job)

    def close(self) -> None:
        self.worker.stop()
