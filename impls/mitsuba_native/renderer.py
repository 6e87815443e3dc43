"""``mitsuba_native``: the Renderer around ``mi.render``, and :func:`render_whitted`."""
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


class Pipeline:
    """The integrators and sensors of one built scene; :meth:`render` gives the Frame.

    The colour pass is ``mi.render`` with the chosen integrator at ``spp``. The AOVs come from
    the first hit of one pixel-centre ray: out of the colour pass itself for whitted at 1 spp,
    else from a second ``mi.render`` of ``rastray_whitted`` with ``shade=False`` at 1 spp.
    """

    def __init__(self, built, scene, settings: NativeSettings):
        from rastray.impls.mitsuba_reference.reference import path_integrator

        from . import whitted
        from .sensor import sensor_for

        mi, dr = _load()
        s = self.settings = settings
        self.built, self.camera = built, scene.camera
        lit = bool(scene.lights)

        def ours(**props):
            integ = mi.load_dict({"type": whitted.NAME, **props})
            whitted.configure(integ, built, mi, dr, lit=lit)
            return integ

        if s.integrator == "whitted":
            self.integ = ours(max_depth=s.max_depth, aovs=s.spp == 1)
        elif s.integrator == "direct":
            self.integ = mi.load_dict({"type": "direct"})
        else:
            self.integ = mi.load_dict(path_integrator(s.max_depth))
        one_pass = s.integrator == "whitted" and s.spp == 1
        self.aov_integ = None if one_pass else ours(shade=False)
        self.sensor = sensor_for(built, mi, sampler="independent" if s.integrator == "path"
                                 else "stratified")
        self.aov_sensor = self.sensor if s.spp == 1 and s.integrator != "path" else \
            sensor_for(built, mi, sampler="stratified")
        # dr.freeze records the passes' kernel launches on the first call and replays them
        # after (what our Warp renderers do with recorded launches): no Python re-tracing of
        # the integrator and its Python BSDFs per frame
        self._passes = dr.freeze(self._trace_passes) if s.freeze else self._trace_passes

    def _trace_passes(self, scene, sensor, integ, aov_sensor, aov_integ, aov_float, aov_prim):
        mi, dr = _mi.load()
        img = mi.render(scene, sensor=sensor, integrator=integ, spp=self.settings.spp, seed=0)
        if aov_integ is not integ:
            mi.render(scene, sensor=aov_sensor, integrator=aov_integ, spp=1, seed=0)
        dr.eval(img, aov_float, aov_prim)
        return img, aov_float, aov_prim

    def render(self) -> Frame:
        from .whitted import aov_arrays

        mi, dr = _mi.load()
        aov_integ = self.integ if self.aov_integ is None else self.aov_integ
        img, aov_integ.aov_float, aov_integ.aov_prim = self._passes(
            self.built.mi_scene, self.sensor, self.integ, self.aov_sensor, aov_integ,
            aov_integ.aov_float, aov_integ.aov_prim)
        # the host copies wait for Dr.Jit's work: they belong to the frame's time
        rgb = np.asarray(img, dtype=np.float32)[..., :3]
        depth, normal, prim = aov_arrays(aov_integ, self.camera.width, self.camera.height, dr)
        return Frame(rgb=np.ascontiguousarray(rgb), depth=depth, normal=normal, prim_id=prim)


def render_whitted(built, scene, spp: int = 1, max_depth: int = 16) -> Frame:
    """The Whitted frame of ``scene`` already built by ``mitsuba_reference.build``: the
    compiled equivalent of the reference's ``whitted()`` (to float rounding; bit for bit at
    1 spp where the film positions coincide, see ``sensor``), e.g. for the whitted references."""
    return Pipeline(built, scene, NativeSettings(spp=spp, max_depth=max_depth,
                                                 freeze=False)).render()


class MitsubaNative(Renderer):
    name = "mitsuba_native"
    family = "raytracing"
    origin = "peer"          # a field engine: Mitsuba as Mitsuba runs (one compiled kernel)
    Settings = NativeSettings

    def __init__(self, settings: NativeSettings | None = None):
        super().__init__(settings)
        self._pipeline: Pipeline | None = None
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

    def setup(self, scene) -> dict[str, float]:
        from rastray.impls.mitsuba_reference import build

        mi, dr = _load()
        dr.set_thread_count(self.settings.num_threads)  # process-wide in Dr.Jit: every setup
        self._frame = None
        t0 = time.perf_counter()
        try:
            self._pipeline = Pipeline(build(scene), scene, self.settings)
        except Exception as exc:
            raise RenderError(f"mitsuba scene build failed: {type(exc).__name__}: {exc}") from exc
        build_s = time.perf_counter() - t0
        t1 = time.perf_counter()
        self.render()  # trace + JIT-compile the kernel(s); later renders hit Dr.Jit's cache
        if self.settings.freeze:
            self.render()  # the second call records again (its inputs are the first's outputs)
        return {"build_s": build_s, "compile_s": time.perf_counter() - t1}

    def render(self) -> None:
        if self._pipeline is None:
            raise RenderError("setup() has not run")
        try:
            self._frame = self._pipeline.render()
        except Exception as exc:
            raise RenderError(f"mitsuba render failed: {type(exc).__name__}: {exc}") from exc

    def frame(self) -> Frame:
        if self._frame is None:
            raise RenderError("render() has not run")
        return self._frame

    def stats(self) -> dict:
        return {"variant": _mi.variant(), "mitsuba": _mi.version(),
                "integrator": self.settings.integrator}

    def close(self) -> None:
        self._pipeline = None
        self._frame = None
