"""``mitsuba_native``: the Renderer around ``mi.render``."""
from __future__ import annotations

import time

import numpy as np

from rastray.impls.base import Capabilities, Frame, Renderer, RenderError
from rastray.impls.mitsuba_reference import _mi

from .settings import NativeSettings


def _load():
    mi, dr = _mi.load()
    from . import whitted
    whitted.register(mi, dr)
    return mi, dr


class MitsubaNative(Renderer):
    name = "mitsuba_native"
    Settings = NativeSettings

    def __init__(self, settings: NativeSettings | None = None):
        super().__init__(settings)
        self._built = self._integ = self._aov_integ = None
        self._sensor = self._aov_sensor = None
        self._frame: Frame | None = None

    @classmethod
    def capabilities(cls) -> Capabilities:
        from rastray.scenes.features import ALL_FEATURES
        return Capabilities(features=frozenset(ALL_FEATURES))

    @classmethod
    def available(cls) -> tuple[bool, str]:
        # the variant first: loading Mitsuba would switch the process-wide variant
        if not _mi.is_vectorized():
            return False, (f"Mitsuba variant {_mi.variant()} is not a JIT variant: Dr.Jit would "
                           "run the integrator in Python per sample, not at Mitsuba's speed "
                           "(needs llvm_ad_rgb: libLLVM >= 17, see `rastray doctor`)")
        try:
            _load()
        except Exception as exc:  # ImportError, or a variant this build lacks
            return False, f"mitsuba unavailable: {type(exc).__name__}: {exc}"
        return True, ""

    def supports(self, scene) -> list[str]:
        missing = super().supports(scene)
        if self.settings.integrator == "direct":
            req = scene.requires
            missing += [f for f in ("mirror", "unlit") if f in req]
            if len(scene.lights) > 1:
                missing.append("several_lights")  # direct picks one at random: not Whitted
        return sorted(set(missing))

    # ------------------------------------------------------------ setup
    def setup(self, scene) -> dict[str, float]:
        from rastray.impls.mitsuba_reference import build
        from rastray.impls.mitsuba_reference.reference import path_integrator

        from . import whitted
        from .sensor import sensor_for

        mi, dr = _load()
        s = self.settings
        dr.set_thread_count(s.num_threads)  # process-wide in Dr.Jit: set it for every setup
        self._scene = scene
        self._frame = None
        t0 = time.perf_counter()
        self._built = built = build(scene)
        lit = bool(scene.lights)

        def ours(**props):
            integ = mi.load_dict({"type": whitted.NAME, **props})
            whitted.configure(integ, built, mi, dr, lit=lit)
            return integ

        if s.integrator == "whitted":
            self._integ = ours(max_depth=s.max_depth, aovs=s.spp == 1)
        elif s.integrator == "direct":
            self._integ = mi.load_dict({"type": "direct"})
        else:
            self._integ = mi.load_dict(path_integrator(s.max_depth))
        # the AOV pass: one pixel-centre sample, first hit only (whitted at 1 spp has them)
        self._aov_integ = None if (s.integrator == "whitted" and s.spp == 1) else \
            ours(shade=False)
        self._sensor = sensor_for(built, mi, sampler="independent" if s.integrator == "path"
                                  else "stratified")
        self._aov_sensor = self._sensor if s.spp == 1 and s.integrator != "path" else \
            sensor_for(built, mi, sampler="stratified")
        build_s = time.perf_counter() - t0
        t1 = time.perf_counter()
        self.render()  # trace + JIT-compile the kernel(s); later renders hit Dr.Jit's cache
        return {"build_s": build_s, "compile_s": time.perf_counter() - t1}

    # ------------------------------------------------------------ render
    def render(self) -> None:
        from .whitted import aov_arrays

        mi, dr = _mi.load()
        s = self.settings
        cam = self._scene.camera
        try:
            img = mi.render(self._built.mi_scene, sensor=self._sensor, integrator=self._integ,
                            spp=s.spp, seed=0)
            aov_integ = self._integ if self._aov_integ is None else self._aov_integ
            if self._aov_integ is not None:
                mi.render(self._built.mi_scene, sensor=self._aov_sensor, integrator=aov_integ,
                          spp=1, seed=0)
            # the host copies force Dr.Jit's evaluation: they belong to the timed frame
            rgb = np.asarray(img, dtype=np.float32)[..., :3]
            depth, normal, prim = aov_arrays(aov_integ, cam.width, cam.height, dr)
        except RenderError:
            raise
        except Exception as exc:
            raise RenderError(f"mitsuba render failed: {type(exc).__name__}: {exc}") from exc
        self._frame = Frame(rgb=np.ascontiguousarray(rgb), depth=depth, normal=normal,
                            prim_id=prim)

    def frame(self) -> Frame:
        if self._frame is None:
            raise RenderError("render() has not run")
        return self._frame

    def stats(self) -> dict:
        return {"variant": _mi.variant(), "mitsuba": _mi.version(),
                "integrator": self.settings.integrator}

    def close(self) -> None:
        self._built = self._integ = self._aov_integ = None
        self._sensor = self._aov_sensor = None
        self._frame = None
