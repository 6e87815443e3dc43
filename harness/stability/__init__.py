"""The stability suite: sweep one quantity toward its extreme, measure every renderer that offers
the entry points against an exact answer, and record where it breaks.

One concept per module: ``sweeps`` (the sweep definitions and their registry ``SWEEPS``),
``subjects`` (who is measured, found through capabilities), ``truth`` (exact float64 answers),
``rows`` (the row schema and breaking points), ``runner`` (run, write, summary), ``worker``
(a worker process of the runner), ``cli``.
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

How it runs (cheap enough for ``make report``): a sweep's outermost loop is over *units* (a
tracer, a renderer setting, a (scene, setting) pair in far) whose rows depend on no other unit,
so each unit is a *part*; ``--jobs N`` (default: every core) spreads the parts over this process
and N - 1 worker processes (``python -m rastray.harness.stability.worker``), costliest first, and
puts the rows back in serial order: the table, the breaking points and the progress lines are
the same for any N. Each scene-level render runs on one thread (``threads = 1``, the shared
Settings field, unless the suite sets it): the suite measures numbers, not speed, and a
per-render thread or process pool costs more than a stability frame. A part that raises, or
whose worker dies, is an ``error`` row naming its unit; ``--isolate`` runs every part in a worker,
so a renderer that aborts its process never ends the run. Scenes and exact answers that several
units need are built once per process.

CLI: ``rastray stability --out RUN_DIR [--size small|full] [--sweep NAME ...] [--impl NAME ...]
[--jobs N] [--isolate]`` writes ``RUN_DIR/stability.parquet`` and ``.csv`` atomically.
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
