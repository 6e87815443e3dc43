"""``rastray gate``: the command line over rules, evaluation and outputs."""
from __future__ import annotations

import os
import sys
from pathlib import Path

from .evaluate import evaluate, exit_code
from .outputs import (append_verdicts, by_cell, cell_status, update_baseline, verdict_line,
                      write_junit, write_markdown)
from .rules import DEFAULT_THRESHOLDS, EXIT_UNUSABLE, STATUSES, GateError, load_thresholds

DESCRIPTION = ("Check a run against a thresholds file. Exit status: 0 pass, 1 warnings only, 2 a "
               "check failed, 3 unusable input (a thresholds error such as an unknown metric or no "
               "enabled rule; an incomplete run; a corrupt frame or reference; a reference that "
               "failed or cannot be trusted).")

def add_cli(subparsers) -> None:
    """Register ``rastray gate`` on the main CLI's subparsers."""
    g = subparsers.add_parser("gate", help="check a run against thresholds: exit 0 pass, 1 warn, 2 fail, 3 unusable",
                              description=DESCRIPTION)
    g.add_argument("run_dir", metavar="RUN_DIR", help="run directory (rastray run --out)")
    g.add_argument("--thresholds", metavar="FILE", default=None,
                   help=f"thresholds TOML, a path or a packaged name such as rastray:default "
                        f"(default: {DEFAULT_THRESHOLDS})")
    g.add_argument("--baseline", metavar="RUN_DIR", default=None,
                   help="earlier run to compare speed and accuracy against")
    g.add_argument("--update-baseline", action="store_true",
                   help="with --baseline: rewrite the baseline's failing and new entries from this run")
    g.add_argument("--junit", metavar="FILE", default=None, help="JUnit XML (default: RUN_DIR/gate/junit.xml)")
    g.add_argument("--markdown", metavar="FILE", default=None, help="Markdown summary (default: RUN_DIR/gate/summary.md)")
    g.add_argument("--no-append", action="store_true", help="do not append the verdicts to RUN_DIR/gates.parquet")
    g.add_argument("--quiet", action="store_true", help="print only the verdict line")
    g.add_argument("--allow-incomplete", action="store_true",
                   help="judge a run that has fewer rows than planned or no 'finished' stamp "
                        "(otherwise exit 3)")
    g.set_defaults(func=cmd_gate)


def cmd_gate(args) -> int:
    run_dir = Path(args.run_dir)
    try:
        th = load_thresholds(args.thresholds)
        if args.update_baseline and not args.baseline:
            raise GateError("--update-baseline needs --baseline RUN_DIR")
        baseline = args.baseline
        if baseline and args.update_baseline and not (Path(baseline) / "results.parquet").exists():
            baseline = None  # a new baseline: everything is new
        verdicts = evaluate(run_dir, th, baseline=baseline, allow_incomplete=args.allow_incomplete)
    except GateError as exc:
        print(f"rastray gate: unusable input: {exc}", file=sys.stderr)
        return EXIT_UNUSABLE
    except Exception as exc:  # never exit 1 (= "warnings only") on a crash
        if getattr(args, "debug", False):
            import traceback

            traceback.print_exc()
        print(f"rastray gate: unusable input ({type(exc).__name__}: {exc})", file=sys.stderr)
        return EXIT_UNUSABLE
    code = exit_code(verdicts)
    for note in verdicts.notes:
        print(f"rastray gate: warning: {note}", file=sys.stderr)
    junit = Path(args.junit) if args.junit else run_dir / "gate" / "junit.xml"
    md_path = Path(args.markdown) if args.markdown else run_dir / "gate" / "summary.md"
    write_junit(verdicts, junit)
    md = write_markdown(verdicts, md_path)
    summary = os.environ.get("GITHUB_STEP_SUMMARY")
    if summary:
        with open(summary, "a", encoding="utf-8") as fh:
            fh.write(md + "\n")
    if not args.no_append:
        append_verdicts(run_dir, verdicts, thresholds=th, baseline=args.baseline)
    if not args.quiet:
        for _, vs in by_cell(verdicts):
            for v in vs:
                if v.status in ("fail", "error", "warn"):
                    print(f"{v.cell_id}: {verdict_line(v)}")
    if args.update_baseline:
        res = update_baseline(run_dir, args.baseline, verdicts)
        for k in ("updated", "added"):
            for cid in res[k]:
                print(f"baseline {k}: {cid}")
        print(f"rastray gate: baseline {args.baseline}: {len(res['updated'])} updated, {len(res['added'])} added")
    cells = by_cell(verdicts)
    n = {s: sum(cell_status(vs) == s for _, vs in cells) for s in STATUSES}
    print(f"rastray gate: {['PASS', 'WARN', 'FAIL', 'UNUSABLE INPUT'][code]}: {len(cells)} cells ("
          + ", ".join(f"{n[s]} {s}" for s in STATUSES if n[s]) + f"); junit {junit}, summary {md_path}")
    return code

