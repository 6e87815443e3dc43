"""CI gates: ``rastray gate RUN_DIR --thresholds FILE [--baseline DIR] [--update-baseline]``.

A run directory (docs/run-directory.md) and a thresholds file (TOML) give one :class:`Verdict`
per cell x rule: the same record whatever the outcome (pass, warn, fail, error, skipped), with
the numbers behind it (value, limit, worst pixel, share of pixels over the limit). Outputs: the
exit status (0 pass, 1 warnings only, 2 failure, 3 unusable input), a JUnit XML file, a Markdown
summary (worst cells first; fit for ``$GITHUB_STEP_SUMMARY``) and the verdict rows appended to
``RUN_DIR/gates.parquet``.

Thresholds file (``harness/thresholds/default.toml`` is the documented default)::

    version = 1
    extends = "default.toml"          # optional: start from another file (relative path)
    [rules.NAME]                      # the defaults, applied to every ok cell
    kind = "metric"                   # metric | pixel | perf | perf_regression | regression
    metric = "psnr"                   # a results column; region R reads column "psnr@R"
    region = "all"                    # all | background | boundary | mirror | textured | shadow |
                                      # shadow_edge,
                                      # "~R" = outside R, "A&B" = both
    fail_below = 28.0                 # and/or warn_below, fail_above, warn_above
    enabled = true
    [[overrides]]                     # in order, later ones win
    match = { suite = "*", scene = "mirror_*", impl = "warp_rasterizer", settings_label = "*" }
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

``gates.parquet`` columns: the :class:`Verdict` fields (cell_id, scene, impl, settings_label,
rule, metric, region, value, limit, tier, status, worst_pixel, share_over, message) plus
gated_at (UTC), thresholds (path), thresholds_sha and baseline; every ``rastray gate`` appends.
"""
from __future__ import annotations

import copy
import fnmatch
import hashlib
import json
import math
import os
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

EXIT_PASS, EXIT_WARN, EXIT_FAIL, EXIT_UNUSABLE = 0, 1, 2, 3
STATUSES = ("pass", "warn", "fail", "error", "skipped")
_RANK = {"error": 4, "fail": 3, "warn": 2, "skipped": 1, "pass": 0}
KINDS = ("metric", "pixel", "perf", "perf_regression", "regression")
RULE_KEYS = {
    "metric": {"metric", "region", "fail_below", "warn_below", "fail_above", "warn_above"},
    "pixel": {"region", "abs", "rel", "fail_percent", "warn_percent", "hard_cap", "max_outliers"},
    "perf": {"max_ratio", "tolerance", "metric"},
    "perf_regression": {"fail_above", "warn_above", "normalise", "noise_k", "min_time_s", "metric"},
    "regression": {"metric", "region", "fail_below", "warn_below", "fail_above", "warn_above"},
}
MATCH_KEYS = ("suite", "scene", "impl", "settings_label")
DEFAULT_THRESHOLDS = Path(__file__).with_name("thresholds") / "default.toml"


UNUSABLE = "unusable input: "  # message prefix of an error verdict that makes the exit status 3


class GateError(Exception):
    """Unusable input: a missing run directory, an unreadable or invalid thresholds file."""


@dataclass
class Verdict:
    cell_id: str
    scene: str
    impl: str
    settings_label: str
    rule: str
    metric: str = ""
    region: str = "all"
    value: float = float("nan")
    limit: float = float("nan")
    tier: str = ""              # the tier whose limit is reported: 'fail' or 'warn'
    status: str = "pass"        # pass | warn | fail | error | skipped
    worst_pixel: str = ""       # "x,y=error" for pixel rules
    share_over: float = float("nan")  # percent of the region's pixels over the limit
    message: str = ""

    def row(self) -> dict:
        return asdict(self)


@dataclass
class Thresholds:
    rules: dict
    overrides: list = field(default_factory=list)
    path: str = ""
    sha: str = ""

    def rules_for(self, row: dict) -> dict:
        """The rules that apply to a results row: defaults, then each matching override."""
        rules = copy.deepcopy(self.rules)
        for ov in self.overrides:
            if all(fnmatch.fnmatchcase(str(row.get(k, "")), str(pat)) for k, pat in ov["match"].items()):
                for name, changes in ov["rules"].items():
                    rules[name] = {**rules.get(name, {}), **changes}
        out = {}
        for name, r in rules.items():
            if r.get("enabled", True):
                _check_rule(name, r, self.path)
                out[name] = r
        return out


# ------------------------------------------------------------------------------ thresholds
def _check_rule(name: str, r: dict, src: str) -> None:
    kind = r.get("kind", "metric")
    if kind not in KINDS:
        raise GateError(f"{src}: rule {name}: kind {kind!r} is not one of {list(KINDS)}")
    unknown = set(r) - RULE_KEYS[kind] - {"kind", "enabled"}
    if unknown:
        raise GateError(f"{src}: rule {name}: unknown key(s) {sorted(unknown)} for kind {kind!r}; "
                        f"valid: {sorted(RULE_KEYS[kind] | {'kind', 'enabled'})}")
    for k, v in r.items():
        if k in ("kind", "metric", "region"):
            if not isinstance(v, str):
                raise GateError(f"{src}: rule {name}: {k} must be a string, got {v!r}")
        elif k in ("enabled", "normalise"):
            if not isinstance(v, bool):
                raise GateError(f"{src}: rule {name}: {k} must be true or false, got {v!r}")
        elif not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
            raise GateError(f"{src}: rule {name}: {k} must be a finite number, got {v!r}")
    if kind in ("metric", "regression") and "metric" not in r:
        raise GateError(f"{src}: rule {name}: needs 'metric'")
    if kind in ("metric", "regression", "perf_regression") and not any(
            k in r for k in ("fail_below", "warn_below", "fail_above", "warn_above")):
        raise GateError(f"{src}: rule {name}: needs a limit (fail_below/warn_below/fail_above/warn_above)")
    if kind == "pixel" and not any(k in r for k in ("fail_percent", "warn_percent", "hard_cap")):
        raise GateError(f"{src}: rule {name}: needs fail_percent, warn_percent or hard_cap")
    if kind == "perf" and "max_ratio" not in r:
        raise GateError(f"{src}: rule {name}: needs max_ratio")
    if "region" in r:
        parse_region(r["region"], src=f"{src}: rule {name}")


def _read_toml(path: Path, seen=()) -> dict:
    import tomllib

    if path in seen:
        raise GateError(f"{path}: 'extends' cycle")
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError as exc:
        raise GateError(f"thresholds file not found: {path}") from exc
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise GateError(f"{path}: not valid TOML: {exc}") from exc
    if data.get("version", 1) != 1:
        raise GateError(f"{path}: unsupported thresholds version {data.get('version')!r} (expected 1)")
    unknown = set(data) - {"version", "extends", "rules", "overrides"}
    if unknown:
        raise GateError(f"{path}: unknown top-level key(s) {sorted(unknown)}; valid: extends, "
                        f"overrides, rules, version")
    if "extends" in data:
        base = _read_toml((path.parent / data["extends"]).resolve(), (*seen, path))
        rules = copy.deepcopy(base.get("rules", {}))
        for name, r in data.get("rules", {}).items():
            rules[name] = {**rules.get(name, {}), **r}
        data = {"rules": rules, "overrides": base.get("overrides", []) + data.get("overrides", [])}
    return data


def load_thresholds(path=None) -> Thresholds:
    """Read and validate a thresholds TOML file (default: the packaged default.toml)."""
    path = Path(path) if path else DEFAULT_THRESHOLDS
    data = _read_toml(path.resolve())
    rules = data.get("rules", {})
    if not isinstance(rules, dict) or not all(isinstance(v, dict) for v in rules.values()):
        raise GateError(f"{path}: [rules.NAME] must be tables")
    overrides = []
    for i, ov in enumerate(data.get("overrides", [])):
        m = ov.get("match", {})
        bad = set(m) - set(MATCH_KEYS)
        if bad or not isinstance(m, dict):
            raise GateError(f"{path}: overrides[{i}].match: unknown key(s) {sorted(bad)}; valid: {list(MATCH_KEYS)}")
        extra = set(ov) - {"match", "rules"}
        if extra:
            raise GateError(f"{path}: overrides[{i}]: unknown key(s) {sorted(extra)}")
        overrides.append({"match": dict(m), "rules": dict(ov.get("rules", {}))})
    th = Thresholds(rules=rules, overrides=overrides, path=str(path),
                    sha=hashlib.sha256(path.read_bytes()).hexdigest()[:16])
    th.rules_for({})  # validate the defaults
    for ov in overrides:  # and every override, merged
        tmp = Thresholds(rules={**copy.deepcopy(rules)}, overrides=[{"match": {}, "rules": ov["rules"]}],
                         path=str(path))
        tmp.rules_for({})
    return th


# ------------------------------------------------------------------------------ regions
def parse_region(expr: str, *, src: str = "") -> list[tuple[bool, str]]:
    """'~boundary&~mirror' -> [(True, 'boundary'), (True, 'mirror')] (negated, name)."""
    from rastray.harness.regions import REGIONS

    terms = []
    for t in str(expr).split("&"):
        t = t.strip()
        neg = t.startswith("~")
        name = t[1:] if neg else t
        if name not in (*REGIONS, "all"):
            raise GateError(f"{src}: region {expr!r}: {name!r} is not one of {['all', *REGIONS]}")
        terms.append((neg, name))
    return terms


def region_mask(expr: str, masks: dict, shape) -> np.ndarray | None:
    """The bool mask of a region expression, or None when a region it names is unavailable."""
    out = np.ones(shape, dtype=bool)
    for neg, name in parse_region(expr):
        if name == "all":
            m = np.ones(shape, dtype=bool)
        elif name in masks:
            m = masks[name]
        else:
            return None
        out &= ~m if neg else m
    return out


# ------------------------------------------------------------------------------ run access
def _is_missing(v) -> bool:
    return v is None or (isinstance(v, float) and math.isnan(v))


_FLOAT_WORDS = {"inf": math.inf, "-inf": -math.inf, "Infinity": math.inf, "-Infinity": -math.inf}


def _cell_value(v):
    """A results value as the gate reads it: NaN -> None, 'inf' strings (JSON records) -> float."""
    if isinstance(v, str) and v in _FLOAT_WORDS:
        return _FLOAT_WORDS[v]
    if isinstance(v, np.generic):
        v = v.item()
    return None if _is_missing(v) else v


class _RunData:
    """A run directory's results, frames and references, loaded lazily and cached."""

    def __init__(self, run_dir):
        import pandas as pd

        self.path = Path(run_dir)
        p = self.path / "results.parquet"
        if not self.path.is_dir():
            raise GateError(f"run directory not found: {self.path}")
        try:
            self.df = pd.read_parquet(p)
        except FileNotFoundError as exc:
            raise GateError(f"{self.path}: no results.parquet (not a finished run?)") from exc
        except Exception as exc:  # pyarrow raises several types for a damaged file
            raise GateError(f"{p}: unreadable: {exc}") from exc
        need = {"cell_id", "scene", "impl", "status"}
        if not need <= set(self.df.columns):
            raise GateError(f"{p}: missing column(s) {sorted(need - set(self.df.columns))}")
        try:
            self.manifest = json.loads((self.path / "manifest.json").read_text())
        except (FileNotFoundError, ValueError):
            self.manifest = {}
        self._frames: dict = {}
        self._refs: dict = {}
        self._masks: dict = {}
        self._scenes: dict = {}

    def rows(self) -> list[dict]:
        rows = []
        for r in self.df.to_dict(orient="records"):
            r = {k: _cell_value(v) for k, v in r.items()}
            r.setdefault("suite", self.manifest.get("suite", ""))
            if r.get("suite") is None:
                r["suite"] = self.manifest.get("suite", "")
            r["settings_label"] = r.get("settings_label") or "default"
            rows.append(r)
        return rows

    def frame(self, row):
        rel = row.get("frame_path")
        if not rel:
            raise FileNotFoundError("no frame_path in the results row")
        if rel not in self._frames:
            with np.load(self.path / rel) as z:
                self._frames[rel] = {k: z[k] for k in z.files}
        return self._frames[rel]

    def ref(self, rel):
        if rel not in self._refs:
            from types import SimpleNamespace

            with np.load(self.path / rel, allow_pickle=False) as z:
                arr = {k[6:] if k.startswith("frame_") else k: z[k] for k in z.files if k != "header"}
            self._refs[rel] = SimpleNamespace(frame=SimpleNamespace(
                rgb=arr.get("rgb"), depth=arr.get("depth"), normal=arr.get("normal"),
                prim_id=arr.get("prim_id")), variance=arr.get("variance"))
        return self._refs[rel]

    def visibility_ref(self, row):
        key = row.get("scene_key")
        cands = sorted((self.path / "refs").glob(f"{key}-visibility-*.npz")) if key else []
        return self.ref(str(cands[0].relative_to(self.path))) if cands else None

    def scene(self, row):
        """Rebuild the cell's scene from its generator and parameters (None if impossible)."""
        key = row.get("scene_key")
        if key in self._scenes:
            return self._scenes[key]
        sc = None
        gen = row.get("generator") or ""
        try:
            params = json.loads(row.get("scene_params") or "{}")
            if gen and not gen.startswith("file:"):
                from rastray.scenes import generators
                sc = generators.make(gen, **params)
            elif gen.startswith("file:"):
                from rastray.scenes import io as scene_io
                sc = scene_io.load(gen[5:])
            if sc is not None and "width" in row and row.get("width") and (
                    sc.camera.width, sc.camera.height) != (row["width"], row["height"]):
                sc = sc.with_resolution(int(row["width"]), int(row["height"]))
            if sc is not None and key and sc.key != key:
                sc = None  # the generator changed since the run: its regions would be wrong
        except Exception:
            sc = None
        self._scenes[key] = sc
        return sc

    def masks(self, row, shape) -> dict:
        key = row.get("scene_key")
        if key not in self._masks:
            from rastray.harness.regions import region_masks

            vis = self.visibility_ref(row)
            src = vis if vis is not None else (self.ref(row["ref_path"]) if row.get("ref_path") else None)
            m = region_masks(src.frame, self.scene(row))[0] if src is not None else {}
            self._masks[key] = {k: v for k, v in m.items() if v.shape == tuple(shape)}
        return self._masks[key]


# ------------------------------------------------------------------------------ evaluation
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


def _frame_metric(run: _RunData, row: dict, metric: str, region: str) -> tuple[float, str]:
    """A metric computed from the stored frame and reference (when the run has no column)."""
    from rastray.harness import metrics

    if not row.get("ref_path"):
        return float("nan"), "no reference for this cell"
    ref = run.ref(row["ref_path"]).frame.rgb
    rgb = run.frame(row).get("rgb")
    if ref is None or rgb is None:
        return float("nan"), "no rgb in the frame or reference"
    mask = None
    if region != "all":
        mask = region_mask(region, run.masks(row, ref.shape[:2]), ref.shape[:2])
        if mask is None:
            return float("nan"), f"region {region} unavailable for this scene"
        if not mask.any():
            return float("nan"), f"region {region} is empty"
    base = metric
    if base in ("rmse", "psnr", "rel_mse"):
        fn = {"rmse": metrics.rmse, "psnr": metrics.psnr, "rel_mse": metrics.relative_mse}[base]
        return fn(ref, rgb, mask=mask), "computed from frames"
    if base == "max_abs_err":
        return metrics.max_error(ref, rgb, mask=mask)[0], "computed from frames"
    if base in ("flip", "flip_hdr"):
        mean, emap = metrics.flip(ref, rgb, mode="hdr" if base == "flip_hdr" else "ldr", full=True)
        return (float(emap[mask].mean()) if mask is not None else mean), "computed from frames"
    if base == "ssim":
        mean, smap = metrics.ssim(ref, rgb, full=True)
        return (float(smap[mask].mean()) if mask is not None else mean), "computed from frames"
    return float("nan"), f"metric {metric!r} is not in the results"


def _metric_value(run, row, metric, region):
    region = region or "all"
    if "@" in metric:
        metric, region = metric.split("@", 1)
    col = metric if region == "all" else f"{metric}@{region}"
    if col in row and row[col] is not None:
        return float(row[col]), col, ""
    if col in row and row[col] is None and region == "all" and metric in run.df.columns:
        return float("nan"), col, f"{col} is empty for this cell (renderer lacks the AOV?)"
    try:
        v, msg = _frame_metric(run, row, metric, region)
    except (OSError, KeyError, ValueError) as exc:
        v, msg = float("nan"), f"cannot compute {col}: {exc}"
    return v, col, msg


def _pixel_rule(run, row, r, base: Verdict) -> Verdict:
    from rastray.harness import metrics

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
    err, _ = metrics.pixel_errors(ref, rgb)
    mag = np.abs(ref.astype(np.float64)).max(axis=-1)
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


def run_calibration(rows: list[dict]) -> float | None:
    """The run's calibration time: the median of calib_s over its ok cells. Each worker measures
    calib_s just before its cell; the median over the run is robust to one cold or disturbed
    measurement (a first calibration in a fresh worker measured 3x slower than the rest)."""
    c = [float(r["calib_s"]) for r in rows if r.get("status") == "ok" and r.get("calib_s")]
    return float(np.median(c)) if c else None


def _noise_floor(row: dict, col: str) -> str:
    """The reference's own noise floor beside an error against the path reference."""
    if not col.startswith("path_"):
        return ""
    region = col.split("@", 1)[1] if "@" in col else ""
    f = row.get(f"path_noise_rmse@{region}" if region else "path_noise_rmse")
    return f"reference noise floor (RMS std error of its mean) {_fmt(float(f))}" if f is not None else ""


def _eval_cell(run, row, rules: dict, base_rows: dict | None, calib=(None, None)) -> list[Verdict]:
    ids = dict(cell_id=row["cell_id"], scene=str(row.get("scene", "")), impl=str(row.get("impl", "")),
               settings_label=str(row.get("settings_label", "default")))
    status = row.get("status")
    if status in ("unsupported", "unavailable"):
        return [Verdict(**ids, rule="cell", status="skipped", message=f"{status}: {row.get('error') or ''}")]
    if status != "ok":
        return [Verdict(**ids, rule="cell", status="error", tier="fail",
                        message=f"cell {status}: {row.get('error') or ''}".strip())]
    out = []
    brow = base_rows.get(row["cell_id"]) if base_rows is not None else None
    if brow is not None and brow.get("scene_key") != row.get("scene_key"):
        brow = None
    for name, r in rules.items():
        kind = r.get("kind", "metric")
        v = Verdict(**ids, rule=name, region=r.get("region", "all"))
        try:
            if kind == "metric":
                val, col, msg = _metric_value(run, row, r["metric"], r.get("region"))
                v.metric = col
                v.value = val
                v.status, v.limit, v.tier = _tiered(val, r)
                v.message = msg
                floor = _noise_floor(row, col)
                if floor:
                    v.message = f"{v.message}; {floor}" if v.message else floor
            elif kind == "pixel":
                v = _pixel_rule(run, row, r, v)
            elif kind == "perf":
                val, msg = _norm_time(row, calib[0])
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
                    now, m1 = _norm_time(row, calib[0])
                    then, m2 = _norm_time(brow, calib[1])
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
                    now, col, msg = _metric_value(run, row, r["metric"], r.get("region"))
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
        except Exception as exc:  # a broken rule or file is an error verdict, never a crash
            v.status, v.message = "error", f"{type(exc).__name__}: {exc}"
        out.append(v)
    return out


def evaluate(run_dir, thresholds, baseline=None) -> list[Verdict]:
    """Every verdict (cell x rule) of a run. ``thresholds``: a :class:`Thresholds` or a path;
    ``baseline``: an earlier run directory (for the regression rules) or None."""
    th = thresholds if isinstance(thresholds, Thresholds) else load_thresholds(thresholds)
    run = _RunData(run_dir)
    base_rows, base_calib = None, None
    if baseline is not None:
        b = _RunData(baseline)
        brows = b.rows()
        base_rows = {r["cell_id"]: r for r in brows}
        base_calib = run_calibration(brows)
    rows = run.rows()
    calib = (run_calibration(rows), base_calib)
    verdicts: list[Verdict] = []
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


# ------------------------------------------------------------------------------ outputs
def _excess(v: Verdict) -> float:
    """How far past its limit a verdict is (relative), for ordering worst first."""
    if math.isnan(v.value) or math.isnan(v.limit):
        return 0.0
    return abs(v.value - v.limit) / (abs(v.limit) + 1e-12) if v.status in ("fail", "warn") else 0.0


def by_cell(verdicts: list[Verdict]) -> list[tuple[str, list[Verdict]]]:
    """Verdicts grouped per cell, worst cell first (status, then how far past the limit)."""
    groups: dict[str, list[Verdict]] = {}
    for v in verdicts:
        groups.setdefault(v.cell_id, []).append(v)
    def key(item):
        vs = item[1]
        return (-max(_RANK[v.status] for v in vs), -max(_excess(v) for v in vs), item[0])
    return sorted(groups.items(), key=key)


def cell_status(vs: list[Verdict]) -> str:
    worst = max(vs, key=lambda v: _RANK[v.status]).status
    if worst == "skipped" and any(v.status == "pass" for v in vs):
        return "pass"
    return worst


def _fmt(x) -> str:
    if isinstance(x, float):
        if math.isnan(x):
            return ""
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return f"{x:.4g}"
    return str(x)


def _metric_at(v) -> str:
    """'metric@region', once (metrics computed per region already carry it)."""
    m = v.metric or "-"
    return m if m.endswith(f"@{v.region}") else f"{m}@{v.region}"


def verdict_line(v: Verdict) -> str:
    side = ""
    if v.status in ("fail", "warn") and not math.isnan(v.limit):
        side = f" (limit {_fmt(v.limit)}, {v.tier})"
    px = f", worst pixel {v.worst_pixel}" if v.worst_pixel else ""
    sh = f", {_fmt(v.share_over)} % px over" if not math.isnan(v.share_over) else ""
    return (f"{v.status.upper()} {v.rule}: {_metric_at(v)} = {_fmt(v.value)}{side}{sh}{px}"
            f"{'; ' + v.message if v.message else ''}")


def write_markdown(verdicts: list[Verdict], path, *, title: str = "rastray gate", max_rows: int = 200) -> str:
    """Markdown summary (worst cells first) written to ``path`` (None: only returned)."""
    counts = {s: sum(v.status == s for v in verdicts) for s in STATUSES}
    cells = by_cell(verdicts)
    cst = {s: sum(cell_status(vs) == s for _, vs in cells) for s in STATUSES}
    code = exit_code(verdicts)
    head = {0: "PASS", 1: "WARN", 2: "FAIL", 3: "UNUSABLE INPUT"}[code]
    lines = [f"## {title}: {head}", "",
             f"{len(cells)} cells: " + ", ".join(f"{cst[s]} {s}" for s in STATUSES if cst[s]) +
             f" | {len(verdicts)} checks: " + ", ".join(f"{counts[s]} {s}" for s in STATUSES if counts[s]), ""]
    bad = [v for _, vs in cells for v in sorted(vs, key=lambda v: (-_RANK[v.status], -_excess(v)))
           if v.status in ("fail", "error", "warn")]
    if bad:
        lines += ["| status | cell | rule | metric @ region | value | limit | tier | share over % | worst pixel | note |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for v in bad[:max_rows]:
            note = v.message.replace("|", "\\|")
            lines.append(f"| **{v.status}** | `{v.cell_id}` | {v.rule} | {_metric_at(v)} | {_fmt(v.value)} | "
                         f"{_fmt(v.limit)} | {v.tier} | {_fmt(v.share_over)} | {v.worst_pixel} | {note} |")
        if len(bad) > max_rows:
            lines.append(f"\n... and {len(bad) - max_rows} more (see gates.parquet)")
        lines.append("")
    lines += ["<details><summary>every cell</summary>", "",
              "| cell | scene | impl | settings | status | checks | worst check |", "|---|---|---|---|---|---|---|"]
    for cid, vs in cells:
        ran = [v for v in vs if v.status != "skipped"] or vs
        w = max(ran, key=lambda v: (_RANK[v.status], _excess(v),
                                    -abs(v.value - v.limit) / (abs(v.limit) + 1e-12)
                                    if not (math.isnan(v.value) or math.isnan(v.limit)) else -math.inf))
        lines.append(f"| `{cid}` | {w.scene} | {w.impl} | {w.settings_label} | {cell_status(vs)} | {len(vs)} | "
                     f"{w.rule} = {_fmt(w.value)} (limit {_fmt(w.limit)}) |")
    lines += ["", "</details>", ""]
    text = "\n".join(lines)
    if path is not None:
        _atomic_write(Path(path), text)
    return text


def write_junit(verdicts: list[Verdict], path, *, suite: str = "rastray-gate") -> str:
    """JUnit XML: one testcase per cell (classname = suite.scene, name = impl[settings]); failing
    and erroring checks become <failure>/<error> with their numbers, warnings go to system-out."""
    import xml.etree.ElementTree as ET

    cells = by_cell(verdicts)
    root = ET.Element("testsuites")
    ts = ET.SubElement(root, "testsuite", name=suite, tests=str(len(cells)))
    nf = ne = ns = 0
    for cid, vs in cells:
        v0 = vs[0]
        tc = ET.SubElement(ts, "testcase", classname=f"{suite}.{v0.scene}",
                           name=f"{v0.impl}[{v0.settings_label}]", time="0")
        st = cell_status(vs)
        fails = [v for v in vs if v.status == "fail"]
        errs = [v for v in vs if v.status == "error"]
        if errs:
            ne += 1
            el = ET.SubElement(tc, "error", message="; ".join(f"{v.rule}: {v.message}" for v in errs)[:500])
            el.text = "\n".join(verdict_line(v) for v in errs + fails)
        elif fails:
            nf += 1
            el = ET.SubElement(tc, "failure", message="; ".join(
                f"{v.rule} {_metric_at(v)}={_fmt(v.value)} limit {_fmt(v.limit)}" for v in fails)[:500])
            el.text = "\n".join(verdict_line(v) for v in fails)
        elif st == "skipped":
            ns += 1
            ET.SubElement(tc, "skipped", message="; ".join(v.message for v in vs)[:500])
        out = ET.SubElement(tc, "system-out")
        out.text = f"cell {cid}\n" + "\n".join(verdict_line(v) for v in vs)
    ts.set("failures", str(nf))
    ts.set("errors", str(ne))
    ts.set("skipped", str(ns))
    text = ET.tostring(root, encoding="unicode")
    text = '<?xml version="1.0" encoding="utf-8"?>\n' + text + "\n"
    if path is not None:
        _atomic_write(Path(path), text)
    return text


def _atomic_write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def append_verdicts(run_dir, verdicts: list[Verdict], *, thresholds: Thresholds | None = None,
                    baseline=None) -> Path:
    """Append the verdict rows to RUN_DIR/gates.parquet (read, concatenate, atomic rewrite)."""
    import pandas as pd

    path = Path(run_dir) / "gates.parquet"
    stamp = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    new = pd.DataFrame([{**v.row(), "gated_at": stamp,
                         "thresholds": thresholds.path if thresholds else "",
                         "thresholds_sha": thresholds.sha if thresholds else "",
                         "baseline": str(baseline) if baseline else ""} for v in verdicts])
    if path.exists():
        new = pd.concat([pd.read_parquet(path), new], ignore_index=True)
    tmp = path.with_name(f".gates.{os.getpid()}.tmp.parquet")
    new.to_parquet(tmp, index=False)
    os.replace(tmp, path)
    return path


# ------------------------------------------------------------------------------ baselines
def update_baseline(run_dir, baseline_dir, verdicts: list[Verdict]) -> dict:
    """Rewrite in ``baseline_dir`` only the entries of cells that failed or are new (not in the
    baseline): their cells/ record, frames and references, then its results table. A missing
    baseline directory becomes a copy of the run. Returns {'updated': [...], 'added': [...]}."""
    import shutil

    import pandas as pd

    run, bdir = Path(run_dir), Path(baseline_dir)
    cur = pd.read_parquet(run / "results.parquet")
    if not (bdir / "results.parquet").exists():
        shutil.copytree(run, bdir, dirs_exist_ok=True, ignore=shutil.ignore_patterns("gates.parquet", "report"))
        return {"updated": [], "added": sorted(cur["cell_id"].astype(str))}
    base = pd.read_parquet(bdir / "results.parquet")
    known = set(base["cell_id"].astype(str))
    failing = {v.cell_id for v in verdicts if v.status in ("fail", "error")}
    added = sorted(set(cur["cell_id"].astype(str)) - known)
    updated = sorted(failing & known)
    todo = set(added) | set(updated)
    if not todo:
        return {"updated": [], "added": []}
    rows = cur[cur["cell_id"].astype(str).isin(todo)]
    for _, r in rows.iterrows():
        cid = str(r["cell_id"])
        for sub, pattern in (("cells", f"{cid}.json"), ("frames", f"{cid}.*")):
            for src in (run / sub).glob(pattern):
                (bdir / sub).mkdir(parents=True, exist_ok=True)
                shutil.copy2(src, bdir / sub / src.name)
        for col in ("ref_path",):
            rel = r.get(col)
            if isinstance(rel, str) and rel and (run / rel).exists() and not (bdir / rel).exists():
                (bdir / rel).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(run / rel, bdir / rel)
    merged = pd.concat([base[~base["cell_id"].astype(str).isin(todo)], rows], ignore_index=True)
    merged = merged.sort_values([c for c in ("scene", "impl", "settings_label") if c in merged.columns],
                                kind="stable").reset_index(drop=True)
    for name, writer in (("results.parquet", lambda p: merged.to_parquet(p, index=False)),
                         ("results.csv", lambda p: merged.to_csv(p, index=False))):
        tmp = bdir / f".{name}.{os.getpid()}.tmp"
        writer(tmp)
        os.replace(tmp, bdir / name)
    return {"updated": updated, "added": added}


# ------------------------------------------------------------------------------ CLI
def add_cli(subparsers) -> None:
    """Register ``rastray gate`` on the main CLI's subparsers."""
    g = subparsers.add_parser("gate", help="check a run against thresholds: exit 0 pass, 1 warn, 2 fail, 3 unusable",
                              description=__doc__.split("\n\n")[0])
    g.add_argument("run_dir", metavar="RUN_DIR", help="run directory (rastray run --out)")
    g.add_argument("--thresholds", metavar="FILE", default=None,
                   help=f"thresholds TOML (default: {DEFAULT_THRESHOLDS})")
    g.add_argument("--baseline", metavar="RUN_DIR", default=None,
                   help="earlier run to compare speed and accuracy against")
    g.add_argument("--update-baseline", action="store_true",
                   help="with --baseline: rewrite the baseline's failing and new entries from this run")
    g.add_argument("--junit", metavar="FILE", default=None, help="JUnit XML (default: RUN_DIR/gate/junit.xml)")
    g.add_argument("--markdown", metavar="FILE", default=None, help="Markdown summary (default: RUN_DIR/gate/summary.md)")
    g.add_argument("--no-append", action="store_true", help="do not append the verdicts to RUN_DIR/gates.parquet")
    g.add_argument("--quiet", action="store_true", help="print only the verdict line")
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
        verdicts = evaluate(run_dir, th, baseline=baseline)
    except GateError as exc:
        print(f"rastray gate: unusable input: {exc}", file=sys.stderr)
        return EXIT_UNUSABLE
    except Exception as exc:  # never exit 1 (= "warnings only") on a crash
        import traceback

        traceback.print_exc()
        print(f"rastray gate: unusable input ({type(exc).__name__}: {exc})", file=sys.stderr)
        return EXIT_UNUSABLE
    code = exit_code(verdicts)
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
