"""A worker process of the stability runner: ``python -m rastray.harness.stability.worker``.

Started with ``subprocess``, not ``multiprocessing``: it imports no caller's ``__main__`` (a
script without a main guard would run again in every worker) and it may be started from a
daemonic process (the harness runs cells in those). It reads pickled requests on stdin and
answers each on its own copy of stdout; what renderers print goes to stderr (fd 1 is pointed
there first, so no print can corrupt the replies). End of file on stdin (the parent is gone, or
done) ends it.

Requests: ``("init", warnings_filters, impls)`` once, then ``("part", size, impls, Part)`` answered by
:func:`rastray.harness.stability.runner.worker_part`'s reply.
"""
from __future__ import annotations

import os
import pickle
import sys


def main() -> int:
    reply = os.fdopen(os.dup(1), "wb")     # the protocol's stream
    os.dup2(2, 1)                          # fd 1 (prints, native code) -> stderr
    sys.stdout = os.fdopen(1, "w", buffering=1, closefd=False)
    requests = sys.stdin.buffer
    from . import runner

    while True:
        try:
            msg = pickle.load(requests)
        except EOFError:
            return 0
        if msg[0] == "init":
            try:
                runner.init_worker(*msg[1:])
            except Exception:            # answered per part instead (worker_part resolves again)
                pass
            continue
        if msg[0] != "part":
            return 2
        try:
            out = runner.worker_part(*msg[1:])
        except Exception as exc:              # e.g. the registry fails to load here
            out = ("failed", f"in the worker: {type(exc).__name__}: {exc}"[:500])
        pickle.dump(out, reply, protocol=pickle.HIGHEST_PROTOCOL)
        reply.flush()


if __name__ == "__main__":
    sys.exit(main())
