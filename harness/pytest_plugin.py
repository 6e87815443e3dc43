"""pytest plugin (entry point ``pytest11: rastray``): ``pytest --rastray-suite NAME`` gates a suite.

Loaded by every pytest run in an environment where rastray is installed, so it imports nothing
heavy at import time and does nothing unless one of its options is given.
"""
from __future__ import annotations


def pytest_addoption(parser):
    g = parser.getgroup("rastray", "rastray accuracy / performance gates")
    g.addoption("--rastray-suite", default=None, metavar="NAME",
                help="run the rastray suite NAME and gate each cell (one test per cell)")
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
