"""CI gates: ``rastray gate RUN_DIR --thresholds FILE [--baseline DIR] [--update-baseline]``.

A run directory (docs/run-directory.md) and a thresholds file (TOML) give one :class:`Verdict`
per cell x rule: the same record whatever the outcome (pass, warn, fail, error, skipped), with
the numbers behind it (value, limit, worst pixel, share of pixels over the limit). Outputs: the
exit status (0 pass, 1 warnings only, 2 failure, 3 unusable input), a JUnit XML file, a Markdown
summary (worst cells first; fit for ``$GITHUB_STEP_SUMMARY``) and the verdict rows appended to
``RUN_DIR/gates.parquet``.

Thresholds file (``harness/thresholds/default.toml`` is the documented default)::

    version = 1
    extends = "rastray:default"       # optional: start from another file: a path relative to
                                      # this one, or a packaged name rastray:NAME
                                      # (harness/thresholds/NAME.toml), usable from any project
    [rules.NAME]                      # the defaults, applied to every ok cell
    kind = "metric"                   # metric | pixel | perf | perf_regression | regression
    metric = "psnr"                   # a results column; region R reads column "psnr@R"
    region = "all"                    # all | background | boundary | mirror | textured | shadow |
                                      # shadow_edge,
                                      # "~R" = outside R, "A&B" = both
    fail_below = 28.0                 # and/or warn_below, fail_above, warn_above
    enabled = true
    [[overrides]]                     # in order, later ones win
    match = { suite = "*", scene = "mirror_*", impl = "my_rasterizer", settings_label = "*" }
                                      # also impl_family ("raytracing" | "rasterization") and
                                      # impl_origin ("ours" | "peer" | "reference")
    [overrides.rules.NAME]            # keys merged into rule NAME (or a new rule)

Rule kinds:

* ``metric``: a column of results.parquet; a ``metric@region`` column that the run did not write
  (and ``flip_hdr``, too slow for every cell) is computed here from the stored frames.
* ``pixel``: per-pixel test against the Whitted reference (``ref_path``): a pixel is *over* when
  its error (max over channels of |test - ref|) exceeds ``abs + rel * |ref|``. Fails when more
  than ``fail_percent`` % of the region's pixels are over, or when more than ``max_outliers``
  pixels exceed ``hard_cap``; warns above ``warn_percent``.
* ``perf``: render_s / calib, the time in units of a calibration workload measured in the same
  run (calib = the median of the run's calib_s column, robust to one cold measurement), so a
  loaded or slower machine shifts both; fails above ``max_ratio * (1 + tolerance)``, warns above
  ``max_ratio``.
* ``perf_regression``: needs ``--baseline``; a ratio of medians (render_s is the median of the
  warm renders) now over the baseline, never a difference in seconds. Value = the smaller of the
  raw ratio and the calibration-normalised ratio ((render_s / calib) now / the same then): a
  slowdown must show in both, since machine load moves the first and a disturbed calibration
  the second (measured: calib_s varied 10x between runs on a shared 2-core machine).
  A slowdown no larger than ``noise_k`` (default 1) times the baseline renders' own spread
  (median - min of its warm renders) is not called: noise, not a regression
  (``normalise = false`` compares raw medians only). Renders whose baseline median is under
  ``min_time_s`` (default 0.005 s) get a ``skipped`` verdict saying so: at that scale run-to-run
  noise on a shared machine exceeds any useful tolerance (measured: up to 5x at 0.2 ms).
* ``regression``: needs ``--baseline``; value = metric now - metric in the baseline.

Cells that are ``unsupported`` / ``unavailable`` give one ``skipped`` verdict; ``error`` and
``timeout`` cells give an ``error`` verdict, which fails the gate.

A verdict is never vacuous:

* a rule naming an unknown metric, or a file with no enabled rule, is a thresholds error (exit 3);
* an ok cell on which no rule could be evaluated fails, with every rule's reason;
* a NaN metric fails with the reason; it is skipped only when it cannot apply (the renderer
  gives no such AOV, the scene has no such reference or region), and the verdict says which;
* an incomplete run (fewer rows than ``cells_planned``, no ``finished`` stamp, cells still
  ``running``) is unusable input (exit 3) unless ``--allow-incomplete``; so is an empty run;
* a cell whose reference failed or cannot be trusted (``ref_trusted`` false, with
  ``ref_untrusted_reason``), and a corrupt frame or reference file, are unusable input (exit 3),
  never a pass or a fail;
* an override that matches no cell of the run is a warning naming it (stderr and Markdown);
* a failing cell whose reference's absolute-coordinates self-check (``ref_abs_agreement``) shows
  float32 breaking says so: the failure names precision.

Modules: ``rules`` (the thresholds file, validation, regions), ``rundata`` (the run as the gate
reads it), ``evaluate`` (verdicts), ``outputs`` (Markdown, JUnit, gates.parquet, baselines) and
``cli`` (``rastray gate``).

``gates.parquet`` columns: the :class:`Verdict` fields (cell_id, scene, impl, settings_label,
rule, metric, region, value, limit, tier, status, worst_pixel, share_over, message) plus
gated_at (UTC), thresholds (path), thresholds_sha and baseline; every ``rastray gate`` appends.
"""
from .cli import add_cli, cmd_gate
from .evaluate import Verdicts, evaluate, exit_code, run_calibration, unmatched_overrides
from .outputs import (append_verdicts, by_cell, cell_status, update_baseline, verdict_line,
                      write_junit, write_markdown)
from .rules import _fmt  # noqa: F401  (the pytest plugin formats numbers like the gate)
from .rules import (DEFAULT_THRESHOLDS, EXIT_FAIL, EXIT_PASS, EXIT_UNUSABLE, EXIT_WARN, KINDS,
                    STATUSES, UNUSABLE, GateError, Thresholds, Verdict, check_metric_name,
                    load_thresholds, parse_region, region_mask, resolve_thresholds_path)
from .rundata import CorruptInput, _RunData  # noqa: F401
from .evaluate import _metric_value, _tiered  # noqa: F401  (tests inspect one metric's evaluation)

__all__ = ["DEFAULT_THRESHOLDS", "EXIT_FAIL", "EXIT_PASS", "EXIT_UNUSABLE", "EXIT_WARN", "KINDS",
           "STATUSES", "UNUSABLE", "CorruptInput", "GateError", "Thresholds", "Verdict", "Verdicts",
           "add_cli", "append_verdicts", "by_cell", "cell_status", "check_metric_name", "cmd_gate",
           "evaluate", "exit_code", "load_thresholds", "parse_region", "region_mask",
           "resolve_thresholds_path", "run_calibration", "unmatched_overrides", "update_baseline",
           "verdict_line", "write_junit", "write_markdown"]
