"""pytest plugin (entry point ``pytest11: rastray``): one test per cell of a rastray suite.

    pytest --rastray-suite smoke [--rastray-only] [--rastray-thresholds FILE] [--rastray-baseline DIR]
    pytest --rastray-suite ci/suite.toml    # a suite file of the user's project
    pytest --rastray-run runs/ci            # gate an existing run directory instead

Works from any folder of any project: paths given to the options are resolved against the
folder pytest was started in, and the suite runs in a child ``python -P -m rastray.harness.cli``
(``-P``: the project's own folders, whatever their names, never shadow the installed package).

Collection plans the suite (``rastray.harness.plan``: no rendering) and yields one item per cell, marked
``rastray``; the suite runs once, when the first item runs (``rastray run --suite NAME --out
DIR``, DIR from ``--rastray-out`` or a temporary directory), and is gated with
``rastray.harness.gates.evaluate``. An item fails when its cell has a failing or erroring check, and the
failure shows the gate's numbers (value, limit, worst pixel, share of pixels over); warnings pass
and are recorded as user properties (they reach ``--junitxml``); an unsupported cell is skipped
with its reason. ``--rastray-only`` deselects every other test of the session.

Loaded by every pytest run where rastray is installed, so it imports nothing heavy at import
time and does nothing unless one of its options is given.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile

import pytest


def pytest_addoption(parser):
    g = parser.getgroup("rastray", "rastray accuracy / performance gates")
    g.addoption("--rastray-suite", default=None, metavar="NAME",
                help="run the rastray suite NAME (or a suite file) and gate each cell (one test per cell)")
    g.addoption("--rastray-run", default=None, metavar="DIR",
                help="gate an existing run directory instead of running a suite")
    g.addoption("--rastray-thresholds", default=None, metavar="FILE",
                help="thresholds TOML (default: harness/thresholds/default.toml)")
    g.addoption("--rastray-baseline", default=None, metavar="DIR",
                help="baseline run directory for speed / accuracy regressions")
    g.addoption("--rastray-out", default=None, metavar="DIR",
                help="where --rastray-suite writes its run (default: a temporary directory)")
    g.addoption("--rastray-impl", action="append", default=None, metavar="NAME",
                help="restrict the suite run to these renderers (repeatable)")
    g.addoption("--rastray-only", action="store_true", default=False,
                help="run only the rastray cell tests (deselect the rest of the session)")


def pytest_configure(config):
    config.addinivalue_line("markers", "rastray: one cell of a rastray suite, judged by rastray.harness.gates")


def _path(config, value):
    """An option's path, absolute against the folder pytest was started in (None stays None)."""
    if value is None:
        return None
    return os.path.join(str(config.invocation_params.dir), os.path.expanduser(str(value)))


def _suite_arg(config, value):
    """A suite name stays a name; a suite file becomes an absolute path."""
    if value is None:
        return None
    s = str(value)
    if "/" not in s and os.sep not in s and not s.endswith(".toml"):
        return s
    return _path(config, s)


class GateFailure(Exception):
    def __init__(self, verdicts):
        super().__init__(f"{len(verdicts)} failing checks")
        self.verdicts = verdicts


class _State:
    """The session's run directory and verdicts, produced once on first use."""

    def __init__(self, config):
        self.config = config
        self.suite = _suite_arg(config, config.getoption("rastray_suite"))
        self.run_dir = _path(config, config.getoption("rastray_run"))
        self.verdicts = None
        self.error = None

    def cells(self) -> list[dict]:
        """(cell_id, scene, impl, settings_label) of every cell, without rendering."""
        if self.run_dir:
            import pandas as pd

            df = pd.read_parquet(os.path.join(self.run_dir, "results.parquet"))
            return [dict(cell_id=r.cell_id, scene=r.scene, impl=r.impl,
                         settings_label=getattr(r, "settings_label", "default") or "default")
                    for r in df.itertuples()]
        from rastray.harness import env

        env.prepare(quiet=True)
        from rastray.harness.plan import build_plan
        from rastray.scenes.suite import load_suite

        suite = load_suite(self.suite)
        plan = build_plan(suite, self.config.getoption("rastray_impl") or None,
                          source=getattr(suite, "path", ""))
        return [dict(cell_id=c.cell_id, scene=c.scene_name, impl=c.impl, settings_label=c.settings_label)
                for c in plan.cells]

    def ensure(self):
        if self.verdicts is not None or self.error is not None:
            return
        try:
            if not self.run_dir:
                out = _path(self.config, self.config.getoption("rastray_out")) or tempfile.mkdtemp(prefix="rastray-run-")
                if os.path.exists(os.path.join(out, "manifest.json")):
                    out = tempfile.mkdtemp(prefix="rastray-run-", dir=out)
                safe = ["-P"] if sys.version_info >= (3, 11) else []
                cmd = [sys.executable, *safe, "-m", "rastray.harness.cli", "run", "--suite", self.suite,
                       "--out", out, "--no-progress"]
                for impl in self.config.getoption("rastray_impl") or []:
                    cmd += ["--impl", impl]
                r = subprocess.run(cmd, capture_output=True, text=True)
                if r.returncode != 0:
                    self.error = f"`{' '.join(cmd)}` exited {r.returncode}\n{r.stdout[-4000:]}\n{r.stderr[-4000:]}"
                    return
                self.run_dir = out
            from rastray.harness import gates

            baseline = _path(self.config, self.config.getoption("rastray_baseline"))
            th = gates.load_thresholds(_path(self.config, self.config.getoption("rastray_thresholds")))
            self.verdicts = gates.evaluate(self.run_dir, th, baseline=baseline)
            gates.write_markdown(self.verdicts, os.path.join(self.run_dir, "gate", "summary.md"))
            gates.append_verdicts(self.run_dir, self.verdicts, thresholds=th, baseline=baseline)
        except Exception as exc:  # reported by every item, never a crash of the session
            self.error = f"{type(exc).__name__}: {exc}"


class RastrayCollector(pytest.Collector):
    def collect(self):
        return []


class RastrayCell(pytest.Item):
    def __init__(self, *, cell: dict, state: _State, **kw):
        super().__init__(**kw)
        self.cell = cell
        self.state = state
        self.add_marker("rastray")

    def runtest(self):
        self.state.ensure()
        if self.state.error:
            raise RuntimeError(f"rastray: no verdicts: {self.state.error}")
        from rastray.harness import gates

        vs = [v for v in self.state.verdicts if v.cell_id == self.cell["cell_id"]]
        if not vs:
            raise RuntimeError(f"cell {self.cell['cell_id']} is not in the run {self.state.run_dir}")
        for v in vs:
            self.user_properties.append((f"{v.rule}", f"{v.status} {gates._fmt(v.value)} "
                                                       f"(limit {gates._fmt(v.limit)})"))
        bad = [v for v in vs if v.status in ("fail", "error")]
        if bad:
            raise GateFailure(bad + [v for v in vs if v.status == "warn"])
        if all(v.status == "skipped" for v in vs):
            pytest.skip("; ".join(v.message for v in vs))
        warns = [v for v in vs if v.status == "warn"]
        if warns:
            import warnings

            warnings.warn(pytest.PytestWarning(
                f"{self.cell['cell_id']}: " + "; ".join(gates.verdict_line(v) for v in warns)))

    def repr_failure(self, excinfo, style=None):
        if isinstance(excinfo.value, GateFailure):
            from rastray.harness import gates

            lines = [f"rastray gate: cell {self.cell['cell_id']} (run {self.state.run_dir})"]
            lines += ["  " + gates.verdict_line(v) for v in excinfo.value.verdicts]
            return "\n".join(lines)
        return super().repr_failure(excinfo, style=style)

    def reportinfo(self):
        return self.state.run_dir or self.state.suite or "rastray", None, f"rastray cell {self.cell['cell_id']}"


@pytest.hookimpl(trylast=True)
def pytest_collection_modifyitems(session, config, items):
    if not (config.getoption("rastray_suite") or config.getoption("rastray_run")):
        return
    state = _State(config)
    label = os.path.basename(str(state.suite or state.run_dir).rstrip("/"))
    parent = RastrayCollector.from_parent(session, name=f"rastray[{label}]", nodeid=f"rastray[{label}]")
    try:
        cells = state.cells()
    except Exception as exc:
        raise pytest.UsageError(f"rastray: cannot plan {state.suite or state.run_dir}: {exc}") from exc
    new = [RastrayCell.from_parent(parent, name=f"{c['scene']}::{c['impl']}[{c['settings_label']}]",
                                   cell=c, state=state) for c in cells]
    if config.getoption("rastray_only"):
        if items:
            config.hook.pytest_deselected(items=list(items))
        items[:] = new
    else:
        items[:0] = new
