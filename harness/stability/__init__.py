"""The stability suite: sweep one quantity toward its extreme, measure every renderer that offers
the entry points against an exact answer, and record where it breaks.

One concept per module: ``sweeps`` (the sweep definitions and their registry ``SWEEPS``),
``subjects`` (who is measured, found through capabilities), ``truth`` (exact float64 answers),
``rows`` (the row schema and breaking points), ``runner`` (run, write, summary), ``cli``.
Grids live in ``scenes/suites/stability.toml``, generators in ``rastray.scenes.stability``.

==================  ===========================  ==================================  ===============
sweep               swept parameter              error metric                        who
==================  ===========================  ==================================  ===============
leak_translate      translation (T, T, T)        leak_share (rays hitting nothing)   tracers
leak_scale          mesh scale                   leak_share                          tracers
tiny_triangles      triangle size                miss_share (rays via centroid)      tracers
needle_triangles    aspect ratio                 miss_share                          tracers
grazing             ray/surface angle (rad)      wrong_share (miss/false hit/bad t)  tracers
self_intersection   coordinate magnitude         rehit_share (secondary rays)        tracers x
                                                                                     ray offset
far                 lit scene translation        psnr_db against the untranslated    renderers
                                                 render, broken below the gate's
                                                 PSNR threshold (default.toml)
acne_scale          scene scale                  false_shadow_share                  renderers
acne_elevation      light elevation (deg)        false_shadow_share                  renderers
peterpan_scale      scene scale                  contact_gap_share                   (same renders)
peterpan_elevation  light elevation (deg)        contact_gap_share                   (same renders)
zfight              gap / predicted resolution   wrong_order_share                   renderers x
                                                                                     depth format
fill_rule           rotation (deg)               fill_error_share (twice + missed)   rasterizers
near_plane          one vertex's clip w          coverage_error_share                renderers
affine              depth ratio r                uv_err_max (share of uv span)       renderers
degenerate          case index (column case)     nan_values / refusal                renderers,
                                                                                     tracers
==================  ===========================  ==================================  ===============

Who (``subjects``): "tracers" are the ray-level entry points renderers declare in
``capabilities().trace`` (one per combination of the settings they declare) plus
``numpy_emulation`` (``rastray.scenes.stability.exact``, float64 and emulated float32: a
cross-check that runs without any renderer); "rasterizers" are the ``capabilities().rasterize``
entry points; "renderers" are every registered, available renderer, with the settings the suite
file lists for it or its defaults, rendered through ``rastray.harness.lifecycle``. Nothing here
names a renderer.

One row per (sweep, impl, settings_label, variant, param_value): ``variant`` names fixed
parameters of a sub-series (e.g. ``z=100`` in zfight, empty elsewhere). ``broken`` is
``error_value > threshold`` (``psnr_db < threshold`` in far; NaN counts as broken);
``breaking_point`` is the first param_value along the listed sweep direction that is broken, the
same on every row of the series, NaN if it never breaks. ``status`` is ``ok``, ``unavailable``
(renderer or entry point missing: ``message`` says why), ``unsupported`` or ``error``.

CLI: ``rastray stability --out RUN_DIR [--size small|full] [--sweep NAME ...] [--impl NAME ...]``
writes ``RUN_DIR/stability.parquet`` and ``.csv`` atomically.
"""
from .cli import add_cli
from .rows import COLUMNS, SERIES, breaking_points, row
from .runner import run, summary, write
from .subjects import EMULATION, Subjects, discover
from .sweeps import SWEEPS
from .truth import RAY_EPSILON, exact_primary, exact_uv, offset_origin, shape_index

__all__ = ["add_cli", "COLUMNS", "SERIES", "breaking_points", "row", "run", "summary", "write",
           "EMULATION", "Subjects", "discover", "SWEEPS", "RAY_EPSILON", "exact_primary",
           "exact_uv", "offset_origin", "shape_index"]
