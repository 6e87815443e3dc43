"""rastray inside a user's project (issue 10.6): a project with its own scenes/, harness/, impls/,
reports/ and even rastray/ folders (each raising if imported) runs ``pytest --rastray-suite FILE``
green from its own folder, and ``rastray report`` of that run shows the scene file's description.

The project's pytest runs as the console script does (``python -P -m pytest``: the project is
not first on sys.path at start-up, so the plugin itself loads); its test collection then puts
the project first on sys.path, and the suite's child process starts in the project's folder: without
``python -P`` that child imported the project's rastray/ instead of the installed package."""
from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap

import pytest

SUITE = """
name = "tiny"
description = "two 16 px scenes of a user's project"

[timing]
warmup = 0
repeats = 1
timeout_s = 120

[[scene]]
generator = "spheres_checker"
name = "spheres16"
params = { width = 16, height = 16, n_spheres = 2 }

[[scene]]
file = "../scenes/lit.toml"
"""

SCENE = """
name = "lit"
description = "a lit triangle and sphere from the user's own scenes folder"
[camera]
eye = [0, 1, 4]
target = [0, 0.4, 0]
width = 16
height = 16
[[shapes]]
type = "mesh"
positions = [[-1, 0, -1], [1, 0, -1], [0, 0, 1]]
indices = [[0, 1, 2]]
[[shapes]]
type = "sphere"
center = [0, 0.5, 0]
radius = 0.4
[[lights]]
type = "point"
position = [1, 3, 2]
intensity = [10, 10, 10]
"""


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    root = tmp_path_factory.mktemp("user_project")
    for pkg in ("scenes", "harness", "impls", "reports", "rastray"):
        (root / pkg).mkdir()
        (root / pkg / "__init__.py").write_text(
            f"raise ImportError('the user project\\'s own {pkg}/ was imported instead of rastray')\n")
    (root / "scenes" / "lit.toml").write_text(textwrap.dedent(SCENE).lstrip())
    (root / "ci").mkdir()
    (root / "ci" / "tiny.toml").write_text(textwrap.dedent(SUITE).lstrip())
    (root / "test_mine.py").write_text("def test_the_users_own_test():\n    assert 1 + 1 == 2\n")
    return root


def _env():
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)  # nothing of this checkout on the path: only the installed package
    return env


@pytest.fixture(scope="module")
def user_run(project):
    r = subprocess.run([sys.executable, "-P", "-m", "pytest", "-q", "-p", "no:cacheprovider",
                        "--rastray-suite", "ci/tiny.toml", "--rastray-impl", "warp_raytracer",
                        "--rastray-out", "out"], cwd=project, env=_env(), capture_output=True,
                       text=True, timeout=300)
    return r, r.stdout + r.stderr


def test_pytest_plugin_runs_green_inside_a_project_with_clashing_folders(project, user_run):
    r, out = user_run
    assert r.returncode == 0, out[-4000:]
    # the clash is real: from the project's folder, `import scenes` / `rastray` finds the project's
    for pkg in ("scenes", "rastray"):
        probe = subprocess.run([sys.executable, "-c", f"import {pkg}"], cwd=project, env=_env(),
                               capture_output=True, text=True)
        assert f"the user project's own {pkg}/" in probe.stderr
    # two scenes x one renderer = two cell tests, plus the user's own test, all passed
    m = re.search(r"(\d+) passed", out)
    assert m and int(m.group(1)) == 3, out[-2000:]
    assert not re.search(r"\d+ (failed|error)", out), out[-2000:]
    assert (project / "out" / "results.parquet").is_file()


def test_report_of_the_users_run_shows_the_scene_description(project, user_run):
    assert user_run[0].returncode == 0, user_run[1][-2000:]
    r = subprocess.run([sys.executable, "-P", "-m", "rastray.harness.cli", "report", "out",
                        "--no-preview"], cwd=project, env=_env(), capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    html = (project / "out" / "report" / "index.html").read_text(encoding="utf-8")
    assert "a lit triangle and sphere from the user&#39;s own scenes folder" in html
