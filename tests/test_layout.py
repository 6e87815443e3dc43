"""The four folders install as the ``rastray`` namespace and nothing else (issue 11, DESIGN.md)."""
import subprocess
import sys


def _py(code: str, cwd) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True,
                          timeout=120)


def test_rastray_namespace_imports_and_top_level_names_do_not(tmp_path):
    ok = _py("import rastray.scenes, rastray.impls, rastray.harness, rastray.reports; "
             "print(rastray.scenes.__name__)", tmp_path)
    assert ok.returncode == 0, ok.stderr
    assert ok.stdout.strip() == "rastray.scenes"
    for top in ("scenes", "impls", "harness", "reports"):
        r = _py(f"import {top}", tmp_path)
        assert r.returncode != 0 and "ModuleNotFoundError" in r.stderr, (top, r.stdout, r.stderr)
