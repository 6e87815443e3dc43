"""``rastray stability --out RUN_DIR [--size small|full] [--sweep NAME ...] [--impl NAME ...]
[--jobs N] [--isolate]``."""
from __future__ import annotations

import sys

from .runner import run, summary, write
from .subjects import EMULATION
from .sweeps import SWEEPS

DESCRIPTION = ("Numerical stability sweeps: push one quantity toward its extreme, measure every "
               "renderer that offers the entry points, record where each breaks.")


def add_cli(subparsers) -> None:
    """Register the ``stability`` subcommand."""
    p = subparsers.add_parser("stability", help="numerical stability sweeps (breaking points)",
                              description=DESCRIPTION)
    p.add_argument("--out", required=True, metavar="RUN_DIR", help="run directory to write")
    p.add_argument("--size", choices=("small", "full"), default="full")
    p.add_argument("--sweep", action="append", choices=sorted(SWEEPS), metavar="NAME",
                   help=f"run only these sweeps (repeatable): {', '.join(SWEEPS)}")
    p.add_argument("--impl", action="append", metavar="NAME",
                   help=f"restrict to these registered renderers (or {EMULATION}, the numpy "
                        "brute-force cross-check); repeatable")
    p.add_argument("--jobs", type=int, default=0, metavar="N",
                   help="processes to spread the sweeps over (default 0: every core; 1: this "
                        "process only); the results are the same for any N")
    p.add_argument("--isolate", action="store_true",
                   help="run every part in a worker process (a renderer that crashes its "
                        "process costs an error row, not the run)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cli)


def _cli(args) -> int:
    from rastray.harness import env
    from rastray.impls import base

    from pathlib import Path

    out = Path(args.out)
    if out.exists() and not out.is_dir():  # before minutes of sweeps, not after
        from rastray.scenes.errors import InputError

        raise InputError(f"--out {out}: not a directory")
    env.prepare(quiet=True)
    import warnings
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    known = set(base.names()) | {EMULATION}
    bad = sorted(set(args.impl or ()) - known)
    if bad:
        print(f"rastray stability: --impl: unknown {bad}; known: {sorted(known)}", file=sys.stderr)
        return 2

    def progress(name, rows, dt):
        if not args.quiet:
            print(f"[stability] {name}: {len(rows)} rows in {dt:.1f} s", flush=True)

    if args.jobs < 0:
        print(f"rastray stability: --jobs: must be >= 0, got {args.jobs}", file=sys.stderr)
        return 2
    df = run(args.size, args.sweep, args.impl, progress=progress, jobs=args.jobs,
             isolate=args.isolate)
    pq, csv = write(df, args.out)
    if not args.quiet:
        for line in summary(df):
            print(line)
        print(f"wrote {pq} and {csv}")
    return 0 if (df["status"] != "error").all() else 1
