"""pytest-benchmark benchmarks over a rastray suite (not part of the default test run: pyproject's
norecursedirs skips tests/bench). Run them explicitly::

    pytest tests/bench --benchmark-only [--bench-suite smoke] [--benchmark-json out.json]

One benchmark per planned cell (scene x renderer x settings): setup (upload, BVH, kernel compile)
happens outside the timed region, as in ``rastray run``; pytest-benchmark calibrates the rounds,
turns the GC off while timing and reports min / median / IQR. Plus the metrics' own cost.
"""
from __future__ import annotations

import pytest


def pytest_addoption(parser):
    parser.addoption("--bench-suite", default="smoke", metavar="NAME",
                     help="rastray suite whose cells tests/bench times (default: smoke)")
    parser.addoption("--bench-impl", action="append", default=None, metavar="NAME",
                     help="only these renderers (repeatable)")


def _plan(config):
    from rastray.harness import env

    env.prepare(quiet=True)
    from rastray.harness.plan import build_plan
    from rastray.scenes.suite import load_suite

    suite = load_suite(config.getoption("bench_suite"))
    return build_plan(suite, config.getoption("bench_impl") or None, source=getattr(suite, "path", ""))


def pytest_generate_tests(metafunc):
    if "cell" in metafunc.fixturenames:
        plan = _plan(metafunc.config)
        metafunc.config._rastray_bench_plan = plan
        cells = [c for c in plan.cells if c.planned_status == "ok"]
        metafunc.parametrize("cell", cells, ids=[f"{c.scene_name}-{c.impl}-{c.settings_label}" for c in cells])


@pytest.fixture(scope="session")
def bench_plan(request):
    plan = getattr(request.config, "_rastray_bench_plan", None)
    return plan if plan is not None else _plan(request.config)
