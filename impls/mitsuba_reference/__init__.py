"""The Mitsuba 3 reference (DESIGN.md, "The reference (Mitsuba 3)").

Public API::

    render_reference(scene, mode, spp=1, *, max_depth=16, seed=0) -> Reference
    Reference(mode, spp, frame, uv, variance, meta)
    reference_identity() -> dict            # mitsuba version + variant, for cache keys
    save_reference(ref, path) / load_reference(path)   # one .npz
    MitsubaReference                        # the Renderer "mitsuba_reference"
    build(scene) -> Built                   # the Mitsuba scene (convert.py)

Mitsuba is imported lazily (first render), never at import; the variant is
``RASTRAY_MITSUBA_VARIANT`` (``rastray.harness.env.prepare()`` sets it) or ``scalar_rgb``.
"""
from .convert import Built, build
from .reference import (MODES, Reference, film_positions, load_reference, reference_identity,
                        render_reference, sample_rays, save_reference)
from .renderer import MitsubaReference, MitsubaSettings

__all__ = ["MODES", "Built", "build", "Reference", "film_positions", "load_reference",
           "reference_identity", "render_reference", "sample_rays", "save_reference",
           "MitsubaReference", "MitsubaSettings"]
