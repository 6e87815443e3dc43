"""Who the stability suite measures, found through capabilities, never by name.

* **Tracers** (ray-level sweeps): every registered renderer whose ``capabilities().trace`` is an
  :class:`rastray.impls.base.EntryPoint`, once per combination of the settings it declares; plus
  ``numpy_emulation``, the project's brute-force intersector (``rastray.scenes.stability.exact``:
  float64 answers and a float32 emulation of both classic triangle tests), which runs without any
  renderer as a cross-check.
* **Rasterizers** (raster-level sweeps): every renderer whose ``capabilities().rasterize`` is set.
* **Scene settings** (scene-level sweeps): every registered, available renderer: the settings the
  suite file lists for it (``[sweep.NAME.common.renderers]``), else its defaults; a sweep with
  ``listed_only = true`` measures only the renderers it lists. Each scene renders through
  :func:`rastray.harness.lifecycle.render`, so a renderer that does not support a scene gives an
  'unsupported' row naming the features.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from rastray.scenes.stability import exact

EMULATION = "numpy_emulation"
EMULATED = (("intersector", exact.METHODS), ("precision", ("float32", "float64")))


def _label(values: dict) -> str:
    return ",".join(f"{k}={v}" for k, v in values.items()) or "default"


@dataclass
class Tracer:
    """A ray-level entry point with one settings combination: ``tracer(positions, indices,
    origins, directions, tmin=, count_all=) -> dict(t, prim, hits)``."""

    impl: str
    values: dict
    fn: Callable

    @property
    def label(self) -> str:
        return _label(self.values)

    @property
    def precision(self) -> str:
        return str(self.values.get("precision", "float32"))

    @property
    def dtype(self):
        return np.float64 if self.precision == "float64" else np.float32

    def __call__(self, positions, indices, origins, directions, *, tmin=0.0, count_all=False):
        return self.fn(positions, indices, origins, directions, tmin=tmin, count_all=count_all,
                       **self.values)


@dataclass
class Rasterizer:
    """A raster-level entry point with one settings combination; ``count(clip, idx, w, h)`` is the
    (H, W) fragment count of the first sample."""

    impl: str
    values: dict
    fn: Callable
    settings: object = None

    @property
    def label(self) -> str:
        return _label(self.values)

    def count(self, clip, idx, width: int, height: int) -> np.ndarray:
        out = self.fn(clip, idx, width, height, self.settings, count_writes=True)
        c = out.get("count") if isinstance(out, dict) else getattr(out, "count", None)
        if c is None:
            raise RuntimeError(f"{self.impl}: rasterize returned {type(out).__name__} "
                               "without 'count'")
        c = np.asarray(c)
        return c[..., 0] if c.ndim == 3 else c


@dataclass
class Setting:
    """One renderer configuration of a scene-level sweep (``coords`` is a harness option: the
    scene is moved by -eye in float64 before the renderer sees it)."""

    impl: str
    values: dict
    coords: str = ""

    @property
    def label(self) -> str:
        s = _label(self.values) if self.values else "default"
        return f"{s},coords={self.coords}" if self.coords else s


def _emulation(P, I, o, d, *, tmin=0.0, count_all=False, intersector="watertight",
               precision="float64"):
    return exact.intersect(P, I, o, d, method=intersector, dtype=np.dtype(precision), tmin=tmin)


@dataclass
class Subjects:
    """Everything a sweep measures, resolved once per run."""

    tracers: list = field(default_factory=list)
    rasterizers: list = field(default_factory=list)
    renderers: list = field(default_factory=list)       # registered, available renderer names
    missing: list = field(default_factory=list)         # [(impl, reason)]: cannot run here
    only: frozenset | None = None                       # the run's --impl restriction

    def settings(self, spec: dict) -> list[Setting]:
        """The scene-level configurations of one sweep (see the module doc). A renderer the
        suite lists that is not registered or cannot run here still gets its configurations:
        the lifecycle turns them into 'unavailable' rows with the reason."""
        listed = spec.get("renderers", {})
        names = [n for n in self.renderers if n in listed or not spec.get("listed_only", False)]
        names += [n for n in listed if n not in names and (self.only is None or n in self.only)]
        out = []
        for impl in names:
            for values in listed.get(impl, [{}]):
                values = dict(values)
                coords = values.pop("coords", "")
                out.append(Setting(impl, values, coords))
        return out

    def without_emulation(self) -> "Subjects":
        return Subjects([t for t in self.tracers if t.impl != EMULATION], self.rasterizers,
                        self.renderers, self.missing, self.only)


def discover(impls=None) -> Subjects:
    """Resolve the registry into :class:`Subjects`, restricted to ``impls`` when given (names of
    renderers, or ``numpy_emulation``)."""
    from rastray.impls import base

    want = frozenset(impls) if impls else None
    sub = Subjects(only=want)
    for name in base.names():
        if want is not None and name not in want:
            continue
        cls = base.get(name)
        ok, why = cls.available()
        if not ok:
            sub.missing.append((name, why))
            continue
        sub.renderers.append(name)
        caps = cls.capabilities()
        for kind in ("trace", "rasterize"):
            ep = getattr(caps, kind, None)
            if ep is None:
                continue
            try:
                fn = ep.load()
            except Exception as exc:      # a broken entry point: 'unavailable' rows, not a crash
                sub.missing.append((name, f"{ep.target}: {type(exc).__name__}: {exc}"))
                continue
            for values in ep.combinations():
                if kind == "trace":
                    sub.tracers.append(Tracer(name, values, fn))
                else:
                    try:
                        s = cls.Settings.from_dict(values)
                    except (TypeError, ValueError) as exc:
                        sub.missing.append((name, f"{ep.target}: {exc}"))
                        continue
                    sub.rasterizers.append(Rasterizer(name, values, fn, s))
    if want is None or EMULATION in want:
        keys = [k for k, _ in EMULATED]
        import itertools

        for vals in itertools.product(*(v for _, v in EMULATED)):
            sub.tracers.append(Tracer(EMULATION, dict(zip(keys, vals)), _emulation))
    return sub


def _one_thread(impl: str, values: dict) -> dict:
    """``values`` with ``threads = 1`` where the renderer's Settings has the shared ``threads``
    field and the suite does not set it: the suite measures numbers, not speed, so each render
    runs on one thread and the runner spreads the sweeps over the cores instead (a thread or
    worker-process pool per render costs more than a small stability frame; the frames are the
    same for any thread count: tests/test_stability_parallel.py)."""
    if "threads" in values:
        return values
    from rastray.impls import base

    try:
        fields = {f.name for f in dataclasses.fields(base.get(impl).Settings)}
    except (KeyError, TypeError):        # unregistered: the lifecycle says so
        return values
    return {"threads": 1, **values} if "threads" in fields else values


def render(setting: Setting, scene):
    """Render ``scene`` once through the lifecycle (on one thread, see :func:`_one_thread`);
    returns (frame, status, message)."""
    from rastray.harness import lifecycle

    if setting.coords == "camera_relative":
        scene = scene.translated(-np.asarray(scene.camera.eye, np.float64))
    out = lifecycle.render(setting.impl, _one_thread(setting.impl, setting.values), scene)
    return out.frame, out.status, out.message
