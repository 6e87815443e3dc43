"""Settings of ``mitsuba_native``: which Mitsuba integrator runs, and how deep."""
from __future__ import annotations

from dataclasses import dataclass

from rastray.impls.base import Settings, choice

INTEGRATORS = ("whitted", "direct", "path")


@dataclass(frozen=True)
class NativeSettings(Settings):
    """Settings of ``mitsuba_native`` (Mitsuba 3 rendering as Mitsuba runs: ``mi.render``).

    ==========  =====  =========  ==============================================================
    field       type   default    what it trades
    ==========  =====  =========  ==============================================================
    spp         int    1          samples per pixel. whitted / direct: the shared n x n pattern
                                  (Mitsuba's ``stratified`` sampler, no jitter); path: Mitsuba's
                                  own ``independent`` samples. AOVs come from one extra
                                  pixel-centre pass if > 1
    threads     int    0          Dr.Jit worker threads (``dr.set_thread_count``, process-wide);
                                  0 = every core
    integrator  str    "whitted"  "whitted": the shared Whitted model (delta lights with shadow
                                  rays, perfect mirrors to ``max_depth``) as a registered
                                  Mitsuba integrator whose bounce loop is one Dr.Jit symbolic
                                  loop (one compiled kernel); "direct": Mitsuba's own ``direct``
                                  integrator (1 emitter + 1 BSDF sample: no mirror bounces, one
                                  light at random, so scenes with mirrors, several lights or no
                                  light are unsupported); "path": Mitsuba's ``path`` integrator
                                  (physically based, noisy; unlit scenes render black)
    max_depth   int    16         mirror bounces followed (whitted); path: Mitsuba's
                                  ``max_depth`` = this + 2 (it counts path vertices); unused by
                                  direct
    freeze      bool   False      ``dr.freeze`` the frame: the first render records its kernel
                                  launches, later ones replay them without re-tracing the Python
                                  integrator and Python BSDFs (as our Warp renderers replay
                                  recorded launches): 38 -> 1.3 ms a frame on a 64-px Phong
                                  scene, ~10 % at 512^2, but ~0.5 s more setup. False: every
                                  frame is ``mi.render`` as a user calls it
    ==========  =====  =========  ==============================================================
    """

    integrator: str = choice("whitted", INTEGRATORS)
    max_depth: int = 16
    freeze: bool = False

    def validate(self) -> None:
        super().validate()
        if self.max_depth < 0:
            raise ValueError(f"{type(self).__name__}.max_depth: must be >= 0, got {self.max_depth}")
