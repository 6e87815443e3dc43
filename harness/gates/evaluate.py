"""Gate evaluation: one :class:`Verdict` per cell x rule, and the run-level checks.

A verdict is never vacuous: a cell on which no rule could be evaluated fails and says why; a NaN
metric fails with the reason (it is skipped only when the renderer provably lacks the AOV or the
scene lacks the region); a cell whose reference failed or cannot be trusted, a corrupt frame or
reference, and an incomplete run are *unusable input* (exit 3), never a pass or a fail.
"""
from __future__ import annotations

import math

import numpy as np

from .rules import (EXIT_FAIL, EXIT_PASS, EXIT_UNUSABLE, EXIT_WARN, UNUSABLE, Thresholds, Verdict,
                    _fmt, load_thresholds, region_mask)
from .rundata import CorruptInput, _RunData

# A reference whose absolute-coordinates self-check agrees on fewer pixels than this was beyond
# float32 there: a renderer working in absolute float32 fails on that scene, as Mitsuba did.
ABS_AGREEMENT_OK = 0.999


class Verdicts(list):
    """The verdicts of a run, plus ``notes``: warnings about the thresholds (an override that
    matched no cell) that do not change the exit status but must be seen."""

    notes: list

    def __init__(self, items=(), notes=()):
        super().__init__(items)
        self.notes = list(notes)

def _tiered(value: float, r: dict) -> tuple[str, float, str]:
    """(status, limit, tier) for a value against fail/warn below/above limits."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "skipped", float("nan"), ""
    for tier in ("fail", "warn"):
        lo, hi = r.get(f"{tier}_below"), r.get(f"{tier}_above")
        if lo is not None and value < lo:
            return tier, float(lo), tier
        if hi is not None and value > hi:
            return tier, float(hi), tier
    for tier in ("warn", "fail"):  # passed: report the tightest limit
        for side in ("below", "above"):
            if r.get(f"{tier}_{side}") is not None:
                return "pass", float(r[f"{tier}_{side}"]), tier
    return "pass", float("nan"), ""


class _Skip(Exception):
    """The metric does not apply to this cell (the reason is the message): a legitimate skip."""


def _frame_metric(run: _RunData, row: dict, metric: str, region: str) -> tuple[float, str]:
    """A metric computed from the stored frame and reference (when the run has no column)."""
    from rastray.harness import metrics

    if not row.get("ref_path"):
        raise _Skip("no whitted reference for this cell")
    ref = run.ref(row["ref_path"]).frame.rgb
    rgb = run.frame(row).get("rgb")
    if ref is None or rgb is None:
        return float("nan"), "no rgb in the frame or reference"
    mask = None
    if region != "all":
        mask = region_mask(region, run.masks(row, ref.shape[:2]), ref.shape[:2])
        if mask is None:
            raise _Skip(f"region {region} unavailable for this scene")
        if not mask.any():
            raise _Skip(f"region {region} has no pixels in this scene")
    base = metric
    if base in ("rmse", "psnr", "rel_mse"):
        fn = {"rmse": metrics.rmse, "psnr": metrics.psnr, "rel_mse": metrics.relative_mse}[base]
        return fn(ref, rgb, mask=mask), "computed from frames"
    if base == "max_abs_err":
        return metrics.max_error(ref, rgb, mask=mask)[0], "computed from frames"
    if base in ("flip", "ssim"):  # the run stored the cell's map with its frame: a region's mean
        mp = run.maps(row).get(base)
        if mp is not None and mp.shape == ref.shape[:2]:
            return float(mp[mask].mean() if mask is not None else mp.mean()), "from the stored map"
    if base in ("flip", "flip_hdr"):
        mean, emap = metrics.flip(ref, rgb, mode="hdr" if base == "flip_hdr" else "ldr", full=True)
        return (float(emap[mask].mean()) if mask is not None else mean), "computed from frames"
    if base == "ssim":
        mean, smap = metrics.ssim(ref, rgb, full=True)
        return (float(smap[mask].mean()) if mask is not None else mean), "computed from frames"
    return float("nan"), f"the run wrote no {metric!r} and the gate cannot compute it from frames"


def _not_applicable(run, row, metric: str, region: str, col: str) -> str:
    """Why ``metric`` cannot apply to this cell ('' when it should have a value)."""
    from rastray.harness import metrics

    aov = metrics.METRIC_AOV.get(metric)
    if aov is not None and aov not in run.frame_aovs(row):
        return f"the renderer gives no {aov} AOV (its capabilities say so)"
    role = metrics.METRIC_REFERENCE.get(metric) or metrics.FRAME_ONLY_METRICS.get(metric)
    if role == "visibility" and run.visibility_ref(row) is None:
        return "no visibility reference for this scene"
    if role in ("path", "whitted_hi") and col not in run.df.columns:
        return f"no {role} reference in this run"
    if role == "path" and not any(str(k).startswith("path_") and row.get(k) is not None for k in row):
        return "no path reference for this scene"
    if role == "whitted_hi" and row.get("rmse_hi") is None:
        return "no whitted_hi reference for this cell"
    if region != "all" and "&" not in region and not region.startswith("~") and row.get(f"px@{region}") == 0:
        return f"region {region} has no pixels in this scene"
    if metric == "ssim" and min(int(row.get("width") or 7), int(row.get("height") or 7)) < 7:
        return "SSIM needs an image of at least 7 x 7 pixels"
    if metric.startswith("stat_") and col not in run.df.columns:
        return f"no renderer in this run reports {metric}"
    return ""


def _metric_value(run, row, metric, region) -> tuple[float, str, str, bool]:
    """(value, column, message, skip): ``skip`` is True when the metric legitimately does not
    apply (then the value is NaN and the message says why); a NaN with ``skip`` False is a
    failure of the cell -- a metric that should exist and does not."""
    region = region or "all"
    if "@" in metric:
        metric, region = metric.split("@", 1)
    col = metric if region == "all" else f"{metric}@{region}"
    v = row.get(col)
    if v is not None and not (isinstance(v, float) and math.isnan(v)):
        return float(v), col, "", False
    why = _not_applicable(run, row, metric, region, col)
    if why:
        return float("nan"), col, why, True
    from rastray.harness import metrics

    if region == "all" and metric in metrics.METRIC_REFERENCE and col in run.df.columns:
        # the run writes this column whenever the cell has its reference and AOV (both checked
        # above): a NaN here is a broken cell, and recomputing it would hide that
        return float("nan"), col, "the run stored NaN although the cell has its reference", False
    try:
        v, msg = _frame_metric(run, row, metric, region)
    except _Skip as exc:
        return float("nan"), col, str(exc), True
    except CorruptInput:
        raise
    except (OSError, KeyError, ValueError) as exc:
        v, msg = float("nan"), f"cannot compute {col}: {exc}"
    return float(v), col, msg, False


def _pixel_rule(run, row, r, base: Verdict) -> Verdict:
    region = r.get("region", "all")
    base.metric, base.region = "pixel_error", region
    if not row.get("ref_path") or not row.get("frame_path"):
        base.status, base.message = "skipped", "no frame or reference stored for this cell"
        return base
    try:
        ref = run.ref(row["ref_path"]).frame.rgb
        rgb = run.frame(row).get("rgb")
    except (OSError, KeyError, ValueError) as exc:
        base.status, base.message = "error", f"{UNUSABLE}cannot read frame/reference: {exc}"
        return base
    if ref is None or rgb is None:
        base.status, base.message = "skipped", "no rgb in the frame or reference"
        return base
    if ref.shape != rgb.shape:
        base.status, base.message = "fail", f"frame shape {rgb.shape} differs from the reference {ref.shape}"
        return base
    mask = region_mask(region, run.masks(row, ref.shape[:2]), ref.shape[:2])
    if mask is None:
        base.status, base.message = "skipped", f"region {region} unavailable for this scene"
        return base
    n = int(mask.sum())
    if n == 0:
        base.status, base.message = "skipped", f"region {region} has no pixels"
        return base
    err, mag = run.pixel_errors(row, row["ref_path"])
    lim = float(r.get("abs", 0.0)) + float(r.get("rel", 0.0)) * mag
    over = (err > lim) & mask
    share = 100.0 * over.sum() / n
    e = np.where(mask, err, -np.inf)
    k = int(np.argmax(e))
    y, x = divmod(k, e.shape[1])
    base.worst_pixel = f"{x},{y}={e[y, x]:.4g}"
    base.share_over = float(share)
    base.value = float(share)
    cap = r.get("hard_cap")
    n_cap = int(((err > cap) & mask).sum()) if cap is not None else 0
    allowed = int(r.get("max_outliers", 0))
    msgs = [f"{over.sum()} of {n} px over {r.get('abs', 0)}+{r.get('rel', 0)}*|ref|"]
    if cap is not None:
        msgs.append(f"{n_cap} px above hard cap {cap} (allowed {allowed})")
    if cap is not None and n_cap > allowed:
        base.status, base.tier, base.limit = "fail", "fail", float(cap)
        base.value = float(e[y, x])
        msgs.insert(0, "hard cap exceeded")
    else:
        status, limit, tier = _tiered(share, {k2.replace("_percent", "_above"): v
                                              for k2, v in r.items() if k2.endswith("_percent")})
        base.status, base.limit, base.tier = status, limit, tier
        if status == "skipped":  # only a cap, and it held
            base.status, base.limit, base.tier = "pass", float(cap), "fail"
    base.message = "; ".join(msgs)
    return base


def _norm_time(row, calib: float | None, col: str = "render_s") -> tuple[float, str]:
    t = row.get(col)
    if t is None:
        return float("nan"), f"no {col}"
    if calib is None or not calib > 0:
        return float(t), "raw seconds (no calib_s)"
    return float(t) / float(calib), ""


def _spread(row) -> float:
    """Timing noise of a cell's warm renders: median - min (interference only ever adds time,
    so the fastest render is the least disturbed; robust with 3 repeats, unlike the IQR, which
    one outlier of three sets); the IQR when the minimum is not recorded."""
    med, mn = row.get("render_s"), row.get("render_min_s")
    if med is not None and mn is not None:
        return max(float(med) - float(mn), 0.0)
    return float(row.get("render_iqr_s") or 0.0)


def run_calibration(rows: list[dict], host: str | None = None) -> float | None:
    """The run's calibration time on one host: the median of calib_s over its ok cells timed
    there (every host when ``host`` is None). Each worker measures calib_s just before its cell;
    the median is robust to one cold or disturbed measurement (a first calibration in a fresh
    worker measured 3x slower than the rest). Cells timed on different hosts (a Dask run) are
    normalised by their own host's calibration, never by another's."""
    c = [float(r["calib_s"]) for r in rows if r.get("status") == "ok" and r.get("calib_s")
         and (host is None or r.get("host") == host)]
    return float(np.median(c)) if c else None


def _calibrations(rows: list[dict]) -> dict:
    """host -> calibration; None -> the run's (one host, or rows that record none)."""
    out = {None: run_calibration(rows)}
    for h in {r.get("host") for r in rows if r.get("host")}:
        out[h] = run_calibration(rows, h)
    return out


def _noise_floor(row: dict, col: str) -> str:
    """The reference's own noise floor beside an error against the path reference."""
    if not col.startswith("path_"):
        return ""
    region = col.split("@", 1)[1] if "@" in col else ""
    f = row.get(f"path_noise_rmse@{region}" if region else "path_noise_rmse")
    return f"reference noise floor (RMS std error of its mean) {_fmt(float(f))}" if f is not None else ""


def _eval_cell(run, row, rules: dict, base_rows: dict | None, calib=({None: None}, {None: None})) -> list[Verdict]:
    ids = dict(cell_id=row["cell_id"], scene=str(row.get("scene", "")), impl=str(row.get("impl", "")),
               settings_label=str(row.get("settings_label", "default")))
    status = row.get("status")
    if status in ("unsupported", "unavailable"):
        return [Verdict(**ids, rule="cell", status="skipped", message=f"{status}: {row.get('error') or ''}")]
    if status != "ok":
        return [Verdict(**ids, rule="cell", status="error", tier="fail",
                        message=f"cell {status}: {row.get('error') or ''}".strip())]
    ref_errors = run.reference_errors(row)
    if ref_errors:
        return [Verdict(**ids, rule="reference", status="error", tier="fail",
                        message=f"{UNUSABLE}the cell's reference failed, nothing can be judged: "
                                + "; ".join(ref_errors))]
    trusted = row.get("ref_trusted")
    if trusted is not None and str(trusted).lower() in ("false", "0", "0.0"):
        return [Verdict(**ids, rule="reference", status="error", tier="fail",
                        message=f"{UNUSABLE}the reference cannot be trusted: "
                                f"{row.get('ref_untrusted_reason') or 'no reason given'}")]
    if not rules:
        return [Verdict(**ids, rule="cell", status="fail", tier="fail",
                        message="no enabled rule applies to this cell: nothing would be checked")]
    out = []
    brow = base_rows.get(row["cell_id"]) if base_rows is not None else None
    if brow is not None and brow.get("scene_key") != row.get("scene_key"):
        brow = None
    for name, r in rules.items():
        kind = r.get("kind", "metric")
        v = Verdict(**ids, rule=name, region=r.get("region", "all"))
        try:
            if kind == "metric":
                val, col, msg, skip = _metric_value(run, row, r["metric"], r.get("region"))
                v.metric = col
                v.value = val
                if math.isnan(val):
                    v.status, v.tier = ("skipped", "") if skip else ("fail", "fail")
                    v.message = msg if skip else f"{col} is NaN on an ok cell: {msg or 'the run wrote no value'}"
                else:
                    v.status, v.limit, v.tier = _tiered(val, r)
                    v.message = msg
                floor = _noise_floor(row, col)
                if floor:
                    v.message = f"{v.message}; {floor}" if v.message else floor
            elif kind == "pixel":
                v = _pixel_rule(run, row, r, v)
            elif kind == "perf":
                val, msg = _norm_time(row, calib[0].get(row.get("host"), calib[0][None]))
                v.metric, v.value = "render_s/calib_s", val
                lim = float(r["max_ratio"])
                tol = float(r.get("tolerance", 0.0))
                v.status, v.limit, v.tier = _tiered(val, {"fail_above": lim * (1 + tol), "warn_above": lim})
                v.message = msg or f"budget {lim:g} calibration units, tolerance {tol:.0%}"
            elif kind in ("perf_regression", "regression"):
                if base_rows is None:
                    v.status, v.message = "skipped", "no baseline given"
                elif brow is None:
                    v.status, v.message = "skipped", "new cell: not in the baseline"
                elif brow.get("status") != "ok":
                    v.status, v.message = "skipped", f"baseline cell is {brow.get('status')}"
                elif kind == "perf_regression":
                    raw_now, raw_then = _norm_time(row, None)[0], _norm_time(brow, None)[0]
                    raw = raw_now / raw_then if raw_then > 0 else float("nan")
                    now, m1 = _norm_time(row, calib[0].get(row.get("host"), calib[0][None]))
                    then, m2 = _norm_time(brow, calib[1].get(brow.get("host"), calib[1][None]))
                    if r.get("normalise", True) and not (m1 or m2):
                        normed = now / then if then > 0 else float("nan")
                        # called only when the slowdown shows in seconds *and* in calibration
                        # units: load shifts the first, a disturbed calibration the second
                        v.value = min(raw, normed)
                        v.metric = "render_s ratio (min of raw, calib-normalised)"
                        note = f"raw {_fmt(raw)}, normalised {_fmt(normed)}"
                    else:
                        v.value = raw
                        v.metric = "render_s ratio (raw)"
                        note = m1 or m2 or "normalise = false"
                    v.status, v.limit, v.tier = _tiered(v.value, r)
                    min_t = float(r.get("min_time_s", 0.005))
                    if raw_then < min_t:
                        # measured: sub-5 ms renders on a shared 2-core machine swing up to 5x
                        # between runs (thread-pool wake-ups, a busy sibling core): no verdict
                        v.status = "skipped"
                        note = (f"baseline render {_fmt(raw_then)} s is under min_time_s = "
                                f"{min_t:g} s, too short to judge a slowdown reliably; {note}")
                    v.message = (f"{note}; median now {_fmt(row.get('render_s'))} s (IQR "
                                 f"{_fmt(row.get('render_iqr_s'))}), baseline {_fmt(brow.get('render_s'))} s "
                                 f"(IQR {_fmt(brow.get('render_iqr_s'))})")
                    k = float(r.get("noise_k", 1.0))
                    if v.status in ("fail", "warn") and k > 0:
                        # the baseline's spread: the noise of the code known to be good (the
                        # current run's spread grows with the very slowdown being judged)
                        spread = _spread(brow)
                        if raw_now - raw_then <= k * spread:
                            v.message += (f"; slowdown within {k:g} x the renders' own spread "
                                          f"({_fmt(spread)} s): not called ({v.status} -> pass)")
                            v.status = "pass"
                    if row.get("host") and brow.get("host") and row["host"] != brow["host"]:
                        v.message += f"; different hosts ({brow['host']} -> {row['host']})"
                else:
                    now, col, msg, _ = _metric_value(run, row, r["metric"], r.get("region"))
                    b = brow.get(col)
                    v.metric = f"{col} - baseline"
                    if b is None or now is None or math.isnan(now):
                        v.status, v.message = "skipped", msg or f"{col} missing in the run or the baseline"
                    else:
                        d = float(now) - float(b)
                        if math.isinf(now) and math.isinf(b):
                            d = 0.0
                        v.value = d
                        v.status, v.limit, v.tier = _tiered(d, r)
                        v.message = f"now {now:.4g}, baseline {float(b):.4g}"
        except CorruptInput as exc:
            v.status, v.tier, v.message = "error", "fail", f"{UNUSABLE}{exc}"
        except Exception as exc:  # a broken rule or file is an error verdict, never a crash
            v.status, v.message = "error", f"{type(exc).__name__}: {exc}"
        out.append(v)
    if out and all(v.status == "skipped" for v in out):
        # never vacuous: an ok cell on which nothing could be checked is not a pass
        out.append(Verdict(**ids, rule="cell", status="fail", tier="fail",
                           message="no rule could be evaluated on this cell: "
                                   + "; ".join(f"{v.rule}: {v.message}" for v in out)))
    agr = row.get("ref_abs_agreement")
    if agr is not None and not math.isnan(float(agr)) and float(agr) < ABS_AGREEMENT_OK:
        note = (f"the scene is beyond float32 precision in absolute coordinates (reference "
                f"self-check: {float(agr):.4f} of pixels agree between absolute and camera-relative "
                f"renders): a renderer working in absolute float32 fails here; its precision "
                f"setting (float64, or camera-relative) decides")
        for v in out:
            if v.status == "fail" and v.rule != "cell":
                v.message = f"{v.message}; {note}" if v.message else note
    return out


def unmatched_overrides(th: Thresholds, rows: list[dict]) -> list[str]:
    """Warnings for the overrides that match no cell of the run (a typo in a match pattern)."""
    import fnmatch

    out = []
    for i, ov in enumerate(th.overrides):
        if not any(all(fnmatch.fnmatchcase(str(r.get(k, "")), str(p)) for k, p in ov["match"].items())
                   for r in rows):
            m = ", ".join(f"{k} = {v!r}" for k, v in ov["match"].items()) or "everything"
            out.append(f"{th.path}: overrides[{i}] (match {{{m}}}) matched no cell of this run")
    return out


def _run_verdict(rule: str, status: str, message: str) -> Verdict:
    return Verdict(cell_id="(run)", scene="", impl="", settings_label="", rule=rule, status=status,
                   tier="fail" if status == "error" else "", message=message)


def evaluate(run_dir, thresholds, baseline=None, *, allow_incomplete: bool = False) -> Verdicts:
    """Every verdict (cell x rule) of a run. ``thresholds``: a :class:`Thresholds` or a path;
    ``baseline``: an earlier run directory (for the regression rules) or None. An incomplete run
    (fewer rows than planned, no 'finished' stamp) adds an unusable-input verdict unless
    ``allow_incomplete``; the returned list's ``notes`` hold warnings about the thresholds."""
    th = thresholds if isinstance(thresholds, Thresholds) else load_thresholds(thresholds)
    run = _RunData(run_dir)
    base_rows, base_calib = None, {None: None}
    if baseline is not None:
        b = _RunData(baseline)
        brows = b.rows()
        base_rows = {r["cell_id"]: r for r in brows}
        base_calib = _calibrations(brows)
    rows = run.rows()
    calib = (_calibrations(rows), base_calib)
    verdicts = Verdicts(notes=unmatched_overrides(th, rows))
    if not rows:
        verdicts.append(_run_verdict("run_complete", "error", f"{UNUSABLE}the run has no rows: nothing to judge"))
        return verdicts
    why = run.completeness()
    if why:
        if allow_incomplete:
            verdicts.notes.append(f"incomplete run judged as it is (--allow-incomplete): {why}")
        else:
            verdicts.append(_run_verdict("run_complete", "error",
                                         f"{UNUSABLE}incomplete run: {why} (resume it with rastray run "
                                         f"--resume, or judge what is there with --allow-incomplete)"))
    for row in rows:
        verdicts.extend(_eval_cell(run, row, th.rules_for(row), base_rows, calib))
        run._frames.clear()  # a frame serves one cell; references stay cached per scene
    return verdicts


def exit_code(verdicts: list[Verdict]) -> int:
    """0 pass, 1 warnings only, 2 a failure, 3 the run could not be judged (missing files)."""
    if any(v.status == "error" and v.message.startswith(UNUSABLE) for v in verdicts):
        return EXIT_UNUSABLE
    st = {v.status for v in verdicts}
    if st & {"fail", "error"}:
        return EXIT_FAIL
    if "warn" in st:
        return EXIT_WARN
    return EXIT_PASS


