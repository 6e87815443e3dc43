"""Gate rules: the thresholds file, its validation, regions and the tiers of a limit.

Everything here is pure (no run directory is read): ``load_thresholds`` turns a TOML file into
validated :class:`Thresholds`; ``Thresholds.rules_for(row)`` gives the rules of one cell.
A rule that could never evaluate anything -- an unknown metric name, an empty rule set -- is an
error here (exit 3), so a typo can never make a gate pass by skipping every check.
"""
from __future__ import annotations

import copy
import fnmatch
import hashlib
import math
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
MATCH_KEYS = ("suite", "scene", "impl", "settings_label", "impl_family", "impl_origin")
THRESHOLDS_DIR = Path(__file__).resolve().parent.parent / "thresholds"
DEFAULT_THRESHOLDS = THRESHOLDS_DIR / "default.toml"
PACKAGED_PREFIX = "rastray:"   # extends = "rastray:default" names a packaged thresholds file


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


def _fmt(x) -> str:
    if isinstance(x, float):
        if math.isnan(x):
            return ""
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return f"{x:.4g}"
    return str(x)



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
    if kind in ("metric", "regression"):
        check_metric_name(r["metric"], f"{src}: rule {name}")
    if kind in ("metric", "regression", "perf_regression") and not any(
            k in r for k in ("fail_below", "warn_below", "fail_above", "warn_above")):
        raise GateError(f"{src}: rule {name}: needs a limit (fail_below/warn_below/fail_above/warn_above)")
    if kind == "pixel" and not any(k in r for k in ("fail_percent", "warn_percent", "hard_cap")):
        raise GateError(f"{src}: rule {name}: needs fail_percent, warn_percent or hard_cap")
    if kind == "perf" and "max_ratio" not in r:
        raise GateError(f"{src}: rule {name}: needs max_ratio")
    if "region" in r:
        parse_region(r["region"], src=f"{src}: rule {name}")


# Numeric run columns a rule may name besides the metrics (docs/run-directory.md).
RUN_COLUMNS = frozenset({
    "render_s", "render_iqr_s", "render_min_s", "render_max_s", "render_mean_s", "setup_s",
    "compile_s", "build_s", "calib_s", "cell_wall_s", "metrics_s", "nonfinite_px",
    "degenerate_triangles", "ref_abs_agreement", "noise_floor_rmse", "pixels", "num_triangles"})


def check_metric_name(metric: str, src: str) -> None:
    """A metric a rule names must be one the run writes (``rastray.harness.metrics``), one the
    gate computes from frames, a run column, or a renderer counter (``stat_*``): a typo would
    otherwise skip the rule on every cell and the gate would pass having checked nothing."""
    from rastray.harness import metrics

    base, _, region = str(metric).partition("@")
    if region:
        parse_region(region, src=f"{src}: metric {metric!r}")
    known = set(metrics.METRIC_REFERENCE) | set(metrics.FRAME_ONLY_METRICS) | RUN_COLUMNS
    if base in known or base.startswith("stat_") or base.startswith("px"):
        return
    import difflib

    near = difflib.get_close_matches(base, sorted(known), n=3)
    hint = f"; did you mean {' or '.join(near)}?" if near else ""
    raise GateError(f"{src}: unknown metric {base!r}{hint} (known: see rastray.harness.metrics."
                    f"METRIC_REFERENCE, run columns {sorted(RUN_COLUMNS)} and stat_*)")


def resolve_thresholds_path(name, base_dir: Path | None = None) -> Path:
    """A thresholds file: a path (relative to ``base_dir`` for ``extends``) or a packaged name
    ``rastray:NAME`` (harness/thresholds/NAME.toml), so another project can extend ours."""
    name = str(name)
    if name.startswith(PACKAGED_PREFIX):
        stem = name[len(PACKAGED_PREFIX):].removesuffix(".toml")
        p = THRESHOLDS_DIR / f"{stem}.toml"
        if not p.is_file():
            have = sorted(f.stem for f in THRESHOLDS_DIR.glob("*.toml"))
            raise GateError(f"thresholds {name!r}: no packaged file {stem}.toml; packaged: "
                            + ", ".join(PACKAGED_PREFIX + h for h in have))
        return p.resolve()
    p = Path(name)
    if base_dir is not None and not p.is_absolute():
        p = base_dir / p
    return p.resolve()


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
        if not isinstance(data["extends"], str):
            raise GateError(f"{path}: extends must be a string (a path or rastray:NAME), got {data['extends']!r}")
        base = _read_toml(resolve_thresholds_path(data["extends"], path.parent), (*seen, path))
        rules = copy.deepcopy(base.get("rules", {}))
        for name, r in data.get("rules", {}).items():
            rules[name] = {**rules.get(name, {}), **r}
        data = {"rules": rules, "overrides": base.get("overrides", []) + data.get("overrides", [])}
    return data


def load_thresholds(path=None) -> Thresholds:
    """Read and validate a thresholds TOML file (default: the packaged default.toml)."""
    path = resolve_thresholds_path(path) if path else DEFAULT_THRESHOLDS
    data = _read_toml(path)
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
    active = th.rules_for({})  # validate the defaults
    added = {n for ov in overrides for n, r in ov["rules"].items() if r.get("enabled", True)}
    if not active and not added:
        raise GateError(f"{path}: no enabled rule: a gate with nothing to check would pass every run")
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


