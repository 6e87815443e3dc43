"""``rastray report RUN_DIR [--against RUN_B] [--out DIR]``: write the HTML/Markdown report."""
from __future__ import annotations

import sys


def add_cli(subparsers) -> None:
    p = subparsers.add_parser("report", help="write the HTML/Markdown speed/quality report of a run")
    p.add_argument("run_dir", metavar="RUN_DIR", help="run directory written by 'rastray run'")
    p.add_argument("--against", metavar="RUN_B", help="compare with this (older) run directory")
    p.add_argument("--out", metavar="DIR", help="output folder (default RUN_DIR/report)")
    p.add_argument("--target-psnr", type=float, default=None, metavar="DB",
                   help="quality the 'cheapest setting' table asks for (default 30 dB)")
    p.add_argument("--no-preview", action="store_true", help="skip the pyvista 3D previews")
    p.add_argument("--field", action="store_true",
                   help="print the field table (scene x renderer at default settings: median ms, "
                        "IQR, ratio to the fastest peer of the family) and write no report")
    p.add_argument("--overhead", action="store_true",
                   help="print where the run's time went (timed rendering, warm-up, setup, metrics, "
                        "calibration, frame files) and write no report")
    p.set_defaults(func=run)


def check_run_dir(path, flag: str = "RUN_DIR", *, load: bool = True) -> None:
    """Refuse a run directory the report cannot use, in the CLI's error taxonomy: a path that is
    not a directory is bad input (exit 2); a directory without readable results is unusable
    data (exit 3), named with the file that failed."""
    from pathlib import Path

    from rastray.scenes.errors import InputError, UnusableData

    from .rundir import load_run

    if not Path(path).is_dir():
        raise InputError(f"{flag} {path}: not a directory")
    if not load:
        return
    try:
        load_run(path)
    except FileNotFoundError as exc:
        raise UnusableData(str(exc)) from exc
    except Exception as exc:  # pyarrow, pandas and json raise many types for a corrupt table
        text = " ".join(str(exc).split())
        raise UnusableData(f"{path}: unreadable run directory: {type(exc).__name__}: {text}") from exc


def run(args) -> int:
    from .build import DEFAULT_TARGET_PSNR, build_report

    if args.target_psnr is not None and not (0 < args.target_psnr < float("inf")):
        from rastray.scenes.errors import InputError

        raise InputError(f"--target-psnr: expected a positive number of dB, got {args.target_psnr}")
    runs = [(args.run_dir, "RUN_DIR")] + ([(args.against, "--against")] if args.against is not None else [])
    for path, flag in runs:  # bad input (exit 2) before unusable data (exit 3)
        check_run_dir(path, flag, load=False)
    for path, flag in runs:
        check_run_dir(path, flag)
    if args.field:
        from .analysis import field_table, format_field_table
        from .rundir import load_run

        print(format_field_table(field_table(load_run(args.run_dir).results)))
        return 0
    if args.overhead:
        from .analysis import format_overhead, overhead
        from .rundir import load_run

        run = load_run(args.run_dir)
        print(format_overhead(overhead(run.results, run.manifest)))
        return 0
    path = build_report(args.run_dir, out=args.out, against=args.against,
                        target_psnr=args.target_psnr if args.target_psnr is not None else DEFAULT_TARGET_PSNR,
                        previews=not args.no_preview)
    print(f"report: {path}")
    print(f"summary: {path.with_name('summary.md')}")
    return 0


def main(argv=None) -> int:
    """``python -m rastray.reports.cli report RUN_DIR ...``: as ``rastray report``, with the same
    one-line errors for the taxonomy's errors (rastray.scenes.errors)."""
    import argparse

    from rastray.harness import env
    from rastray.scenes.errors import RastrayError

    env.prepare(quiet=True)
    ap = argparse.ArgumentParser(prog="python -m rastray.reports.cli")
    sub = ap.add_subparsers(dest="command", required=True)
    add_cli(sub)
    a = ap.parse_args(argv)
    try:
        return a.func(a)
    except RastrayError as exc:
        print(f"rastray report: {exc}", file=sys.stderr)
        return exc.exit_code


if __name__ == "__main__":
    sys.exit(main())
