"""``mitsuba_reference`` as a Renderer, so the harness times Mitsuba like any other renderer."""
from __future__ import annotations

import time
from dataclasses import dataclass

from rastray.impls.base import Capabilities, Frame, Renderer, RenderError, Settings, choice, register

from . import _mi
from .reference import DEFAULT_MAX_DEPTH


@dataclass(frozen=True)
class MitsubaSettings(Settings):
    """Settings of the Mitsuba reference.

    =========  =====  ========  ==============================================================
    field      type   default   what it trades
    =========  =====  ========  ==============================================================
    spp        int    1         samples per pixel: the shared n x n pattern (whitted) or
                                Mitsuba's own independent samples (path)
    threads    int    0         Dr.Jit worker threads (``dr.set_thread_count``); 0 = every core
    mode       str    whitted   ``whitted`` (deterministic direct light + mirrors) or ``path``
                                (Mitsuba's path integrator, physically based, noisy)
    max_depth  int    16        mirror bounces followed (path: Mitsuba max_depth + 2);
                                ``reference.DEFAULT_MAX_DEPTH``, the provider's default
    =========  =====  ========  ==============================================================

    Renders camera-relative, as the references do (no self-check: that is not timed work).
    """

    mode: str = choice("whitted", ("whitted", "path"))
    max_depth: int = DEFAULT_MAX_DEPTH

    def validate(self) -> None:
        super().validate()
        if self.max_depth < 0:
            raise ValueError(f"{type(self).__name__}.max_depth: must be >= 0, got {self.max_depth}")


@register
class MitsubaReference(Renderer):
    name = "mitsuba_reference"
    family = "raytracing"
    origin = "reference"
    Settings = MitsubaSettings

    @classmethod
    def capabilities(cls) -> Capabilities:
        from rastray.scenes.features import ALL_FEATURES
        return Capabilities(features=frozenset(ALL_FEATURES))

    @classmethod
    def available(cls) -> tuple[bool, str]:
        try:
            _mi.load()
        except Exception as exc:  # ImportError, or a variant this build lacks
            return False, f"mitsuba unavailable: {type(exc).__name__}: {exc}"
        return True, ""

    def setup(self, scene) -> dict[str, float]:
        from . import reference as R
        from .convert import build

        mi, dr = _mi.load()
        s = self.settings
        if _mi.is_vectorized():  # process-wide in Dr.Jit: set it for every setup
            dr.set_thread_count(s.num_threads)
        self._scene, _ = R.framed(scene)  # camera-relative, as the reference
        self._frame: Frame | None = None
        integ = R.path_integrator(s.max_depth) if s.mode == "path" else None
        self._built = build(self._scene, integrator=integ)
        t0 = time.perf_counter()
        self.render()  # warm Dr.Jit's kernel cache
        return {"build_s": self._built.build_s, "compile_s": time.perf_counter() - t0}

    def render(self) -> None:
        # Dr.Jit evaluates lazily: the host copy at the end is what forces the work, so it is
        # part of the timed render here (a numpy copy of the frame, cheap next to the tracing).
        from . import reference as R

        s = self.settings
        try:
            if s.mode == "whitted":
                self._frame, _ = R.whitted(self._built, self._scene, s.spp, s.max_depth)
            else:
                rgb, _, _ = R.path(self._built, self._scene, s.spp, seed=0)
                frame, _ = R.visibility(self._built, self._scene.camera)
                frame.rgb = rgb
                self._frame = frame
        except RenderError:
            raise
        except Exception as exc:
            raise RenderError(f"mitsuba render failed: {type(exc).__name__}: {exc}") from exc

    def frame(self) -> Frame:
        if self._frame is None:
            raise RenderError("render() has not run")
        return self._frame

    def stats(self) -> dict:
        return {"variant": _mi.variant(), "mitsuba": _mi.version()}

    def close(self) -> None:
        self._built = None
        self._frame = None
