"""Test set-up: choose the Mitsuba variant (and libLLVM) before anything imports drjit."""
import os

import sys
from pathlib import Path

os.environ.setdefault("WARP_QUIET", "1")
# test-only renderers (tests/plugins/rastray_testplugins.py) register through RASTRAY_PLUGINS;
# PYTHONPATH carries the folder to worker processes and CLI subprocesses.
_PLUGINS = str(Path(__file__).parent / "plugins")
sys.path.insert(0, _PLUGINS)
os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (_PLUGINS, os.environ.get("PYTHONPATH")) if p)

from rastray.harness import env  # noqa: E402

ENV = env.prepare(quiet=True)

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def mitsuba_env():
    return ENV
