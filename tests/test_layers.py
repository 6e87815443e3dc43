"""The import graph points one way (DESIGN.md): scenes < impls < harness < reports, the CLI on top.
No module imports from a higher layer, and the harness names no renderer (issue 11)."""
from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LAYER = {"scenes": 0, "impls": 1, "harness": 2, "reports": 3}
# the CLI sits above all; doctor's environment checks name the libraries they check
TOP = {"harness/cli.py"}
RENDERER_NAMES = re.compile(r"\b(warp_raytracer|warp_rasterizer|mitsuba_reference|mitsuba_native|embree|opengl)\b")


def _imports(path: Path):
    tree = ast.parse(path.read_text(), filename=str(path))
    pkg = path.relative_to(ROOT).parts
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: stays inside its own top folder
                continue
            yield node.module or "", node.lineno


def _modules():
    for top in LAYER:
        for p in sorted((ROOT / top).rglob("*.py")):
            yield top, p


def test_no_import_from_a_higher_layer():
    bad = []
    n = 0
    for top, p in _modules():
        rel = str(p.relative_to(ROOT))
        if rel in TOP:
            continue
        for mod, line in _imports(p):
            n += 1
            parts = mod.split(".")
            if parts[0] in LAYER:
                bad.append(f"{rel}:{line}: imports top-level {mod} (must be rastray.{mod})")
            if parts[0] == "rastray" and len(parts) > 1 and parts[1] in LAYER:
                if LAYER[parts[1]] > LAYER[top]:
                    bad.append(f"{rel}:{line}: {top} imports {mod}")
    assert n > 200  # the walk saw the code
    assert not bad, "\n".join(bad)


def test_harness_and_reports_name_no_renderer_and_import_no_warp():
    bad = []
    for top, p in _modules():
        if top not in ("harness", "reports"):
            continue
        rel = str(p.relative_to(ROOT))
        text = p.read_text()
        for mod, line in _imports(p):
            if mod.split(".")[0] == "warp":
                bad.append(f"{rel}:{line}: imports warp")
        if rel in TOP or rel == "harness/env.py":
            continue
        for i, ln in enumerate(text.splitlines(), 1):
            if RENDERER_NAMES.search(ln):
                bad.append(f"{rel}:{i}: names a renderer: {ln.strip()[:80]}")
    assert not bad, "\n".join(bad)
