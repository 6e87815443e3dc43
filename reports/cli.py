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
    p.set_defaults(func=run)


def run(args) -> int:
    from .build import DEFAULT_TARGET_PSNR, build_report

    try:
        path = build_report(args.run_dir, out=args.out, against=args.against,
                            target_psnr=args.target_psnr if args.target_psnr is not None else DEFAULT_TARGET_PSNR,
                            previews=not args.no_preview)
    except FileNotFoundError as exc:
        print(f"rastray report: {exc}", file=sys.stderr)
        return 3
    print(f"report: {path}")
    print(f"summary: {path.with_name('summary.md')}")
    return 0


def main(argv=None) -> int:
    import argparse

    from rastray.harness import env

    env.prepare(quiet=True)
    ap = argparse.ArgumentParser(prog="python -m rastray.reports.cli")
    sub = ap.add_subparsers(dest="command", required=True)
    add_cli(sub)
    a = ap.parse_args(argv)
    return a.func(a)


if __name__ == "__main__":
    sys.exit(main())
