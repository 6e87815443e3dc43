"""Test set-up: choose the Mitsuba variant (and libLLVM) before anything imports drjit."""
import os

os.environ.setdefault("WARP_QUIET", "1")

from harness import env  # noqa: E402

ENV = env.prepare(quiet=True)

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def mitsuba_env():
    return ENV
