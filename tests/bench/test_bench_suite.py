"""Benchmarks: every cell of the suite's warm render, and the metrics the harness runs per cell."""
from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.bench


def test_render(benchmark, cell, bench_plan):
    from rastray.impls import base

    scene = bench_plan.scenes[cell.scene_key]
    cls = base.get(cell.impl)
    r = cls(cls.Settings.from_dict(cell.settings))
    try:
        stages = r.setup(scene) or {}
        benchmark.extra_info.update(scene_key=cell.scene_key, features=",".join(sorted(scene.requires)),
                                    pixels=scene.camera.width * scene.camera.height,
                                    settings=cell.settings_label,
                                    **{k: float(v) for k, v in stages.items() if isinstance(v, (int, float))})
        benchmark.pedantic(r.render, warmup_rounds=1, rounds=5, iterations=1)
        frame = r.frame().check(scene.camera.width, scene.camera.height)
        assert frame.rgb is None or np.isfinite(frame.rgb).all()  # timed something real
    finally:
        r.close()


@pytest.fixture(scope="module")
def refs256():
    from rastray.impls.mitsuba_reference import render_reference
    from rastray.scenes import generators

    sc = generators.make("spheres_checker", width=256, height=256)
    return sc, {"visibility": render_reference(sc, "visibility"), "whitted": render_reference(sc, "whitted")}


def test_cell_metrics_256(benchmark, refs256):
    from rastray.harness.metrics import cell_metrics
    from rastray.impls.base import Frame

    sc, refs = refs256
    v = refs["visibility"].frame
    fr = Frame(rgb=np.roll(refs["whitted"].frame.rgb, 1, axis=1), depth=v.depth, normal=v.normal, prim_id=v.prim_id)
    out = benchmark(cell_metrics, refs, fr, sc)
    assert out["psnr"] < 60


@pytest.mark.parametrize("mode", ["ldr", "hdr"])
def test_flip_256(benchmark, refs256, mode):
    from rastray.harness.metrics import flip

    ref = refs256[1]["whitted"].frame.rgb
    out = benchmark(flip, ref, np.roll(ref, 1, axis=1), mode=mode)
    assert 0 < out < 1


def test_region_masks_256(benchmark, refs256):
    from rastray.harness.regions import region_masks

    sc, refs = refs256
    masks, notes = benchmark(region_masks, refs["visibility"].frame, sc)
    assert masks["shadow"].any() and not notes
