"""The Mitsuba 3 reference (DESIGN.md, "The reference (Mitsuba 3)").

Public API::

    PROVIDER                                # registered as the "reference" provider
      .name, .default_max_depth, .identity() -> dict (no Mitsuba import),
      .render(scene, mode, spp=1, *, max_depth=None, seed=0) -> Reference,
      .save(ref, path, *, key), .load(path, *, key=None)   # ReferenceCorrupt on a bad file
    render_reference(scene, mode, spp=1, *, max_depth=None, seed=0, frame="camera_relative",
                     check=True) -> Reference
    Reference(mode, spp, frame, uv, variance, meta)   # meta: identity, frame, self-check, trusted
    reference_identity() / save_reference(ref, path, key=None) / load_reference(path, key=None)
                                            # thin aliases of the provider's methods
    MitsubaReference                        # the Renderer "mitsuba_reference"
    build(scene) -> Built                   # the Mitsuba scene (convert.py)

Modules: convert (scene -> Mitsuba), reference (the three modes, frames, self-check), scalar
(the scalar_rgb loop), trust (when a reference is trusted), codec (the .npz), identity (cache
key, source hash), provider, renderer, phong (the BSDF), samples (our sample positions).

Mitsuba is imported lazily (first render), never at import; the variant is
``RASTRAY_MITSUBA_VARIANT`` (``rastray.harness.env.prepare()`` sets it) or ``scalar_rgb``.
"""
from .codec import load as _load
from .codec import save as _save
from .convert import Built, build
from .identity import source_sha256
from .provider import PROVIDER, MitsubaReferenceProvider
from .reference import (DEFAULT_MAX_DEPTH, FRAMES, MODES, Reference, film_positions,
                        reference_identity, render_reference, sample_rays)
from .renderer import MitsubaReference, MitsubaSettings
from .trust import POLICY, TrustPolicy


def save_reference(ref: Reference, path, key: str | None = None):
    """Alias of ``PROVIDER.save``; ``key`` defaults to the reference's scene key."""
    return _save(ref, path, key=key or str(ref.meta.get("scene_key") or ref.mode))


def load_reference(path, key: str | None = None) -> Reference:
    """Alias of ``PROVIDER.load`` (verifies; ``ReferenceCorrupt`` on a bad file)."""
    return _load(path, key=key)


__all__ = ["DEFAULT_MAX_DEPTH", "FRAMES", "MODES", "POLICY", "PROVIDER", "Built", "build",
           "MitsubaReference", "MitsubaReferenceProvider", "MitsubaSettings", "Reference",
           "TrustPolicy", "film_positions", "load_reference", "reference_identity",
           "render_reference", "sample_rays", "save_reference", "source_sha256"]
