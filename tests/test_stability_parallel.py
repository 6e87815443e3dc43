"""The stability runner's parts and processes: the same table whatever ``jobs`` is, one thread
per render changes no frame, a worker that dies costs its part an error row, and a part a worker
cannot resolve (a renderer registered only in the parent) runs in the parent."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from rastray.harness import lifecycle
from rastray.harness import stability as S
from rastray.harness.stability import runner
from rastray.impls import base
from rastray.scenes import stability as st

CHEAP = ["grazing", "self_intersection", "near_plane", "degenerate", "zfight"]
IMPLS = ["warp_raytracer", "warp_rasterizer", "numpy_emulation"]


def _same(a: pd.DataFrame, b: pd.DataFrame) -> None:
    assert list(a.columns) == list(b.columns)
    cols = [c for c in a.columns if c != "sweep_s"]       # the time it took, not a measurement
    pd.testing.assert_frame_equal(a[cols].reset_index(drop=True),
                                  b[cols].reset_index(drop=True), check_exact=True)


def test_parts_concatenate_to_the_whole_sweep():
    """Each sweep's parts, in order, are its serial rows (the runner relies on it)."""
    suite = st.load_suite("small")
    for name in ("grazing", "near_plane", "degenerate", "far"):
        # far's units are (scene, setting): the raytracer's four settings keep it cheap
        ctx = S.discover(["warp_raytracer"] if name == "far" else IMPLS)
        spec = suite[name]
        units = S.SWEEPS[name].units(spec, ctx)
        assert len(units) >= 2, name                         # non-trivial: really split
        whole = pd.DataFrame(S.SWEEPS[name](spec, ctx))
        parts = pd.DataFrame([r for k in range(len(units))
                              for r in S.SWEEPS[name](spec, ctx, k)])
        pd.testing.assert_frame_equal(whole, parts, check_exact=True)
        # every part measures the one unit it names
        keys = {S.sweeps.unit_key(u)[:2] for u in units}
        assert set(zip(whole.impl, whole.settings_label)) <= keys


def test_parallel_run_equals_serial():
    lines = {1: [], 2: []}
    got = {}
    for jobs in (1, 2):
        got[jobs] = S.run("small", CHEAP, IMPLS, jobs=jobs,
                          progress=lambda n, rows, dt, j=jobs: lines[j].append((n, len(rows))))
        where = dict(runner.last_run)
        if jobs == 1:
            assert where["worker"] == 0
        else:                                                # both processes did work
            assert where["worker"] > 0 and where["local"] > 0 and where["handed_back"] == 0
    a, b = got[1], got[2]
    assert len(a) > 300 and (a.status == "ok").all()
    assert {"warp_raytracer", "warp_rasterizer", "numpy_emulation"} <= set(a.impl)
    _same(a, b)
    assert lines[1] == lines[2] and [n for n, _ in lines[1]] == CHEAP   # sweep order kept
    assert a.breaking_point.notna().any()                    # breaking points were found


@pytest.mark.parametrize("impl,settings", [
    ("warp_raytracer", {"precision": "float32"}),
    ("warp_rasterizer", {}),
    ("embree", {}),
])
def test_one_thread_renders_the_same_frame(impl, settings):
    """The suite renders on one thread (subjects._one_thread): the frame is bit-identical to
    the default thread count's, on a lit scene with shadows and a mirror (embree: its
    worker processes against tracing in the calling process)."""
    sc = st.shadow_scene(1e2, 30.0, 48) if impl == "embree" else st.lit_far_scene(1e4, 48)
    a = lifecycle.render(impl, {**settings, "threads": 2}, sc)
    b = lifecycle.render(impl, S.subjects._one_thread(impl, settings), sc)
    assert a.ok and b.ok, (a.message, b.message)
    assert S.subjects._one_thread(impl, settings)["threads"] == 1
    assert a.frame.rgb.mean() > 0.01 and (a.frame.prim_id >= 0).mean() > 0.3   # non-trivial
    for k in ("rgb", "depth", "normal", "prim_id"):
        np.testing.assert_array_equal(getattr(a.frame, k), getattr(b.frame, k), err_msg=k)
    assert S.subjects._one_thread(impl, {"threads": 3})["threads"] == 3      # the suite's own


@pytest.fixture
def test_renderers(monkeypatch):
    """tests/plugins/rastray_testplugins.py's renderers, here (restored afterwards: other tests
    of this process must not meet them) and in worker processes (RASTRAY_PLUGINS)."""
    base.names()                                             # load the real registry first
    monkeypatch.setattr(base, "_REGISTRY", dict(base._REGISTRY))
    import rastray_testplugins as tp

    for cls in (tp.AbortRenderer, tp.ConstantRenderer):
        base._REGISTRY[cls.name] = cls
    monkeypatch.setenv("RASTRAY_PLUGINS", "rastray_testplugins")
    return tp


def test_a_worker_that_dies_is_an_error_row(test_renderers):
    """``test_abort`` calls os.abort() in render(): isolated, its part is one error row that
    says the worker died, and the next part (another worker) runs."""
    df = S.run("small", ["far"], ["test_abort", "test_constant"], jobs=1, isolate=True)
    assert runner.last_run["worker_deaths"] == 1 and runner.last_run["local"] == 0
    dead = df[df.impl == "test_abort"]
    assert len(dead) == 1 and dead.status.iloc[0] == "error"
    assert "worker process died" in dead.message.iloc[0]
    ok = df[df.impl == "test_constant"]
    assert len(ok) == len(st.load_suite("small")["far"]["values"]) and (ok.status == "ok").all()
    assert np.isinf(ok.error_value).all()                    # a constant image: PSNR inf


def test_a_part_only_the_parent_resolves_runs_in_the_parent(test_renderers, monkeypatch):
    """A renderer registered in this process alone: the worker hands its part back."""
    class Local(test_renderers.ConstantRenderer):
        name = "test_parent_only"

    base._REGISTRY[Local.name] = Local
    impls = ["test_constant", Local.name]
    serial = S.run("small", ["far"], impls, jobs=1)
    iso = S.run("small", ["far"], impls, jobs=1, isolate=True)
    assert runner.last_run["handed_back"] == 1 and runner.last_run["worker"] == 1
    assert set(iso.impl) == set(impls) and (iso.status == "ok").all()
    _same(serial, iso)


def test_a_script_without_main_guard_runs_once(tmp_path):
    """Workers are ``python -m rastray.harness.stability.worker``, not multiprocessing children:
    a caller's unguarded script is not run again in them."""
    import os
    import subprocess
    import sys

    script = tmp_path / "unguarded.py"
    script.write_text("from rastray.harness import stability as S\n"
                      "from rastray.harness.stability import runner\n"
                      "df = S.run('small', ['grazing'], ['numpy_emulation'], jobs=2, isolate=True)\n"
                      "print('ROWS', len(df), runner.last_run['worker'])\n")
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                       timeout=120, env=dict(os.environ))
    assert r.returncode == 0, r.stderr[-2000:]
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("ROWS")]
    n = 4 * len(st.load_suite("small")["grazing"]["values"])
    assert len(lines) == 1 and lines[0].split()[1] == str(n), r.stdout
    assert int(lines[0].split()[2]) > 0                      # a worker did run parts
