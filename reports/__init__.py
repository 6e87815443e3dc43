"""How a run is shown: run directory -> report/index.html (+ summary.md).

``build_report(run_dir, *, out=None, against=None) -> Path`` writes the self-contained HTML page
and the Markdown summary; ``rastray.reports.cli.add_cli(subparsers)`` registers ``rastray report``;
``rastray.reports.preview.preview_scene(scene, path)`` draws a scene in 3D with pyvista. Heavy imports
(pyvista, plotly, matplotlib) happen only when those are called.
"""
from __future__ import annotations


def build_report(run_dir, *, out=None, against=None, **kw):
    from .build import build_report as _build

    return _build(run_dir, out=out, against=against, **kw)


__all__ = ["build_report"]
