"""Test set-up, before anything imports rastray or drjit:

* a private cache (``RASTRAY_CACHE``) for the whole test session, never the user's: references
  rendered by the tests land there and go with the session. One session directory serves the
  controller and every pytest-xdist worker (they inherit the environment), so a reference is
  rendered once per session;
* the Mitsuba variant (and libLLVM);
* the test-only renderers (tests/plugins/rastray_testplugins.py);
* ``smoke_run``: ``rastray run --suite smoke`` once per session, shared by every test that reads
  a real run (across xdist workers too: the first one runs it under a file lock).
"""
import atexit
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("WARP_QUIET", "1")
if not os.environ.get("RASTRAY_TEST_SESSION_DIR"):
    _SESSION = tempfile.mkdtemp(prefix="rastray-tests-")
    os.environ["RASTRAY_TEST_SESSION_DIR"] = _SESSION
    atexit.register(shutil.rmtree, _SESSION, True)  # the process that made it removes it
SESSION_DIR = Path(os.environ["RASTRAY_TEST_SESSION_DIR"])
os.environ["RASTRAY_CACHE"] = str(SESSION_DIR / "cache")

# test-only renderers (tests/plugins/rastray_testplugins.py) register through RASTRAY_PLUGINS;
# PYTHONPATH carries the folder to worker processes and CLI subprocesses.
_PLUGINS = str(Path(__file__).parent / "plugins")
sys.path.insert(0, _PLUGINS)
os.environ["PYTHONPATH"] = os.pathsep.join(
    p for p in dict.fromkeys([_PLUGINS, *(os.environ.get("PYTHONPATH") or "").split(os.pathsep)]) if p)

from rastray.harness import env  # noqa: E402

ENV = env.prepare(quiet=True)

import pytest  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def mitsuba_env():
    return ENV


class SmokeRun:
    """The session's smoke run: its directory and what ``rastray run`` said."""

    def __init__(self, path: Path, returncode: int, stdout: str, stderr: str):
        self.path, self.returncode, self.stdout, self.stderr = path, returncode, stdout, stderr


@pytest.fixture(scope="session")
def smoke_run() -> SmokeRun:
    """``rastray run --suite smoke`` once per test session (every renderer, the real reference).
    Tests read it; none may write into it (copy it first)."""
    from filelock import FileLock

    out = SESSION_DIR / "smoke"
    log = SESSION_DIR / "smoke.log"
    with FileLock(str(SESSION_DIR / "smoke.lock")):
        if not (out / "manifest.json").exists():
            r = subprocess.run([sys.executable, "-m", "rastray.harness.cli", "run", "--suite", "smoke",
                                "--out", str(out), "--no-progress", "--exr"], cwd=ROOT, capture_output=True,
                               text=True, timeout=1500)
            log.write_text(f"{r.returncode}\n{r.stdout}\n\x00\n{r.stderr}")
        code, rest = log.read_text().split("\n", 1)
        stdout, stderr = rest.split("\n\x00\n", 1)
    return SmokeRun(out, int(code), stdout, stderr)
