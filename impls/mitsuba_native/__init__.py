"""Mitsuba 3 rendering as Mitsuba runs, registered as ``mitsuba_native`` (a peer renderer).

Where ``mitsuba_reference`` builds the Whitted model from Mitsuba's primitives in a Python loop
(one kernel launch and host sync per bounce, for exactness), this renderer times Mitsuba the way
its users run it: ``mi.render`` with a registered integrator whose whole frame is one Dr.Jit
kernel. Files:

* ``whitted``: the shared Whitted model as the Mitsuba integrator ``rastray_whitted`` (a
  ``mi.SamplingIntegrator``, bounce loop a symbolic ``dr.while_loop``), with the AOVs
  (depth, normal, global prim id) of the first hit scattered out of the same kernel;
* ``sensor``: a sensor whose samples sit on our shared positions (stratified sampler without
  jitter, box filter, no border);
* ``renderer``: the Renderer (setup: scene build through ``mitsuba_reference.build``, the
  first, compiling render; render: the warm ``mi.render`` and its host copy), and
  ``render_whitted(built, scene, spp, max_depth) -> Frame`` for an already built scene (the
  compiled twin of the reference's ``whitted()``, to float rounding);
* ``tests/bench/mitsuba_native_speed.py`` (above the layers: it picks libLLVM through the harness) measures the Mitsuba columns of
  issue 13's table in one process;
* ``settings``: the knobs (``integrator``: whitted | direct | path).

The scene conversion and the Phong BSDF are the reference's (``rastray.impls.mitsuba_reference``),
as is the variant (``RASTRAY_MITSUBA_VARIANT``). Under ``scalar_rgb`` Dr.Jit compiles nothing
(the integrator would run as Python per sample): the renderer is then unavailable, with that
reason, rather than timed at a speed that is not Mitsuba's.

What the tests pin (tests/test_mitsuba_native.py): on the smoke suite the Whitted frame equals
``render_reference(scene, "whitted")`` bit for bit at 1 spp wherever the film positions coincide
(width and height powers of two: 4 of 6 scenes) and to float rounding elsewhere (max abs diff
2.5e-5, >= 141 dB; the 48-px scenes get some film positions one float32 ulp apart, see
``sensor``); one JIT kernel per frame; Mitsuba's ``direct`` equals our Whitted model on
one-light scenes without mirrors.

Measured with ``python tests/bench/mitsuba_native_speed.py`` (512^2, 1 spp, 2 shared cores, one
process, interleaved rounds): lit with shadows on the pyvista ant, whitted 28-33 ms (25-28 with
``freeze``), Mitsuba's ``direct`` alone 22 ms, ``warp_raytracer`` 104-110 ms, the reference's
Python loop (``mitsuba_reference``) 224-230 ms. The scene build of a 1e6-triangle icosphere
(Mitsuba's scene with its Embree BVH) takes 0.7-1.5 s.
"""
from rastray.impls.base import register

from .renderer import MitsubaNative, render_whitted
from .settings import NativeSettings

register(MitsubaNative)

__all__ = ["MitsubaNative", "NativeSettings", "render_whitted"]
