"""Invariants over every registered renderer (pbrt-v4 style): the Frame contract, determinism,
settings documentation, and agreement of AOVs across sample counts. A new renderer registered
through the entry point runs these without writing a test."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rastray.impls import base
from rastray.scenes.features import ALL_FEATURES

REAL = [n for n in base.names() if not n.startswith("test_")]


def _scenes():
    from rastray.scenes.generators import make

    return [make("spheres_checker", width=24, height=20, n_spheres=2),
            make("vertex_color_triangle", width=20, height=20),
            make("pyvista_mesh", width=24, height=20)]  # meshes only: every renderer models it


@pytest.fixture(scope="module")
def scenes():
    return _scenes()


def test_the_real_renderers_are_registered():
    assert {"warp_raytracer", "warp_rasterizer", "mitsuba_reference"} <= set(REAL), base.broken()


@pytest.mark.parametrize("name", REAL)
def test_settings_are_documented_and_validated(name):
    cls = base.get(name)
    s = cls.Settings()
    doc = cls.Settings.__doc__ or ""
    for f in dataclasses.fields(s):
        assert f.name in doc, f"{name}.Settings docstring does not document {f.name!r}"
    with pytest.raises(ValueError, match="nonexistent_knob"):
        cls.Settings.from_dict({"nonexistent_knob": 1})
    with pytest.raises(ValueError, match="spp"):
        cls.Settings.from_dict({"spp": 3})
    caps = cls.capabilities()
    assert caps.features <= ALL_FEATURES and "visibility" in caps.features
    assert caps.aovs <= set(base.AOVS)


@pytest.mark.parametrize("name", REAL)
def test_frame_contract_and_determinism(name, scenes):
    cls = base.get(name)
    ok, why = cls.available()
    if not ok:  # e.g. mitsuba_native where only scalar_rgb is usable: said, not silently passed
        pytest.skip(f"{name} is unavailable here: {why}")
    ran = 0
    for sc in scenes:
        r = cls(cls.Settings())
        missing = r.supports(sc)
        if missing:  # declared (e.g. a meshes-only renderer and analytic spheres): its row says so
            assert set(missing) <= set(sc.requires) and set(missing) - set(cls.capabilities().features)
            continue
        ran += 1
        r.setup(sc)
        r.render()
        f1 = r.frame().check(sc.camera.width, sc.camera.height)
        r.render()
        f2 = r.frame()
        r.close()
        for aov in cls.capabilities().aovs:
            a = getattr(f1, aov)
            assert a is not None, f"{name} claims {aov} but returned None"
            np.testing.assert_array_equal(a, getattr(f2, aov), err_msg=f"{name} {aov} not deterministic")
        if f1.prim_id is not None and f1.depth is not None:
            miss = f1.prim_id == -1
            assert 0 < miss.sum() < miss.size, "test scene must have hits and misses"
            assert np.isinf(f1.depth[miss]).all() and np.isfinite(f1.depth[~miss]).all()
            assert (f1.depth[~miss] > 0).all()
            assert f1.prim_id.max() < sc.num_prims
        if f1.normal is not None and f1.prim_id is not None:
            hit = f1.prim_id >= 0
            n = np.linalg.norm(f1.normal[hit], axis=-1)
            np.testing.assert_allclose(n, 1.0, atol=1e-3)
        if f1.rgb is not None:
            assert np.isfinite(f1.rgb).all() and (f1.rgb >= 0).all()
            assert f1.rgb.max() > 0
    assert ran >= 2, f"{name} supports fewer than two of the invariant scenes"


@pytest.mark.parametrize("name", REAL)
def test_aovs_do_not_depend_on_spp(name, scenes):
    """With spp > 1 the AOVs are those of the pixel centre: comparable to the 1-spp reference."""
    cls = base.get(name)
    sc = next(s for s in scenes if not cls(cls.Settings()).supports(s) and s.num_triangles > 1)
    frames = []
    for spp in (1, 4):
        r = cls(cls.Settings.from_dict({"spp": spp}))
        r.setup(sc)
        r.render()
        frames.append(r.frame())
        r.close()
    a, b = frames
    for aov in ("prim_id", "depth", "normal"):
        # the contract: one extra pixel-centre ray (fragment) gives the AOVs, so they are exact
        if getattr(a, aov) is not None:
            np.testing.assert_array_equal(getattr(a, aov), getattr(b, aov), err_msg=f"{name} {aov}")
    if a.rgb is not None:
        assert not np.array_equal(a.rgb, b.rgb), "4 spp should anti-alias edges"
        assert abs(float(a.rgb.mean()) - float(b.rgb.mean())) < 0.05 * max(float(a.rgb.mean()), 1e-3) + 0.01
