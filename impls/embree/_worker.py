"""Worker process of ``rastray.impls.embree.pool``: one Embree scene at a time, bands written to
the shared buffers on each "render" message; a new job dict replaces the scene (a reused
process). Protocol: pickles on stdin / stdout (see pool.py)."""
from __future__ import annotations

import os
import pickle
import sys
import traceback


def main() -> int:
    import signal

    # Ctrl-C goes to the whole process group: the parent handles it, and its exit (end of file
    # on stdin) ends this worker
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # the protocol owns the real stdout; anything printed (Python or C) goes to stderr instead
    chan = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    inp = sys.stdin.buffer

    def reply(*msg):
        pickle.dump(msg, chan, protocol=pickle.HIGHEST_PROTOCOL)
        chan.flush()

    def init(job):
        from .pool import open_buffers
        from .trace import BandTracer

        names = ["dirs", "rgb", "depth", "normal", "prim"] + (["centre"] if job["centre"] else [])
        buf = open_buffers(job["folder"], job["shape"], "r+", names)
        return BandTracer(job["packed"], job["settings"], buf["dirs"], buf.get("centre"), buf)

    try:
        job = pickle.load(inp)
        tracer = init(job)
    except Exception:
        reply("error", traceback.format_exc(limit=4))
        return 1
    reply("ready", tracer.build_s)
    while True:
        try:
            msg = pickle.load(inp)
        except EOFError:  # the parent is gone (killed: no close() ran): remove the buffers too
            import shutil
            shutil.rmtree(job["folder"], ignore_errors=True)
            return 0
        if isinstance(msg, dict):  # the next cell's scene: this process is reused (pool.py)
            tracer = None
            try:
                job = msg
                tracer = init(job)
            except Exception:
                reply("error", traceback.format_exc(limit=4))
                continue
            reply("ready", tracer.build_s)
            continue
        if msg[0] == "close":
            return 0
        try:
            if tracer is None:
                raise RuntimeError("no scene: the last scene message failed")
            # MAP_SHARED pages are coherent between processes: no msync needed per frame
            rays = sum(tracer.render_rows(y0, y1) for y0, y1 in job["bands"])
        except Exception:
            reply("error", traceback.format_exc(limit=4))
            continue
        reply("done", rays)


if __name__ == "__main__":
    sys.exit(main())
