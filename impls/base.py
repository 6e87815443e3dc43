"""The renderer interface: ``Frame``, ``Settings``, ``Renderer`` and the registry.

A renderer is a class with a ``name``, a frozen ``Settings`` dataclass (its docstring is the
parameter table; the defaults live there and nowhere else) and four steps::

    r = Renderer(settings)     # cheap; validates settings
    stages = r.setup(scene)    # allocate, upload, build BVH, compile kernels; returns stage times
    r.render()                 # launches only, blocks until done: this is what is timed
    frame = r.frame()          # host copy of the last render, outside the timed region
    r.close()

The harness never branches on a renderer's name: what a renderer can do is in
``capabilities()``, whether it can run here in ``available()``.

Frame contract (DESIGN.md): ``rgb`` float32 (H, W, 3) linear radiance; ``depth`` float32 (H, W)
view-space z, ``inf`` on a miss; ``normal`` float32 (H, W, 3) world-space shading normal as the
geometry defines it (not flipped toward the viewer), zero on a miss; ``prim_id`` int32 (H, W)
global primitive index (``Scene.prim_offsets``), -1 on a miss. With several samples per pixel
``rgb`` is the box-filtered mean of the shared samples and the AOVs come from one extra
pixel-centre ray (or fragment), so they always compare with the 1-spp visibility reference.
An AOV a renderer cannot produce is ``None``.

Renderers register with :func:`register`; third-party packages add theirs through the
``rastray.renderers`` entry point group; ``RASTRAY_PLUGINS=mod1,mod2`` imports extra modules
(tests use it to register test-only renderers in worker processes).
"""
from __future__ import annotations

import dataclasses
import importlib
import json
import os
import typing
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

AOVS = ("rgb", "depth", "normal", "prim_id")


class RenderError(RuntimeError):
    """A renderer could not produce a frame for this scene/settings (recorded as an error row)."""


@dataclass
class Frame:
    rgb: np.ndarray | None = None
    depth: np.ndarray | None = None
    normal: np.ndarray | None = None
    prim_id: np.ndarray | None = None

    def check(self, width: int, height: int) -> "Frame":
        """Validate shapes and dtypes against the contract; returns self."""
        want = {"rgb": ((height, width, 3), np.float32), "depth": ((height, width), np.float32),
                "normal": ((height, width, 3), np.float32), "prim_id": ((height, width), np.int32)}
        for name, (shape, dtype) in want.items():
            a = getattr(self, name)
            if a is None:
                continue
            if not isinstance(a, np.ndarray) or a.shape != shape or a.dtype != dtype:
                got = (getattr(a, "shape", None), getattr(a, "dtype", type(a)))
                raise RenderError(f"Frame.{name}: expected {shape} {np.dtype(dtype).name}, got {got}")
        return self

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in AOVS if getattr(self, k) is not None}


@dataclass(frozen=True)
class Settings:
    """Settings every renderer shares.

    ==========  =====  =======  ===========================================================
    field       type   default  what it trades
    ==========  =====  =======  ===========================================================
    spp         int    1        samples per pixel (a square: 1, 4, 9, 16 ...) on the shared
                                stratified pattern; anti-aliasing for time
    threads     int    0        worker threads for tiles; 0 = every core
    ==========  =====  =======  ===========================================================
    """

    spp: int = 1
    threads: int = 0

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        """Check every field's type and range; raise ``ValueError`` naming the field."""
        hints = typing.get_type_hints(type(self))
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            t = hints.get(f.name)
            choices = f.metadata.get("choices")
            if choices is not None and v not in choices:
                raise ValueError(f"{type(self).__name__}.{f.name}: {v!r} is not one of {sorted(choices)}")
            if t is int and (not isinstance(v, int) or isinstance(v, bool)):
                raise ValueError(f"{type(self).__name__}.{f.name}: expected int, got {v!r}")
            if t is float and (not isinstance(v, (int, float)) or isinstance(v, bool)):
                raise ValueError(f"{type(self).__name__}.{f.name}: expected float, got {v!r}")
            if t is str and not isinstance(v, str):
                raise ValueError(f"{type(self).__name__}.{f.name}: expected str, got {v!r}")
            if t is bool and not isinstance(v, bool):
                raise ValueError(f"{type(self).__name__}.{f.name}: expected bool, got {v!r}")
        import math
        n = math.isqrt(self.spp) if self.spp >= 1 else 0
        if n * n != self.spp:
            raise ValueError(f"{type(self).__name__}.spp: must be a perfect square >= 1, got {self.spp}")
        if self.threads < 0:
            raise ValueError(f"{type(self).__name__}.threads: must be >= 0, got {self.threads}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, values: dict | None, *, source: str = "") -> "Settings":
        """Build from a mapping; an unknown field is an error that names it and the valid ones."""
        values = dict(values or {})
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            where = f"{source}: " if source else ""
            raise ValueError(f"{where}unknown setting(s) {unknown} for {cls.__name__}; "
                             f"valid: {sorted(names)}")
        hints = typing.get_type_hints(cls)
        for k, v in list(values.items()):
            if hints.get(k) is float and isinstance(v, int) and not isinstance(v, bool):
                values[k] = float(v)
        return cls(**values)

    def label(self, defaults: "Settings | None" = None) -> str:
        """Short text naming the fields that differ from the defaults ('default' if none)."""
        base = defaults if defaults is not None else type(self)()
        diff = [f"{f.name}={getattr(self, f.name)}" for f in dataclasses.fields(self)
                if getattr(self, f.name) != getattr(base, f.name)]
        return ",".join(diff) or "default"

    @property
    def num_threads(self) -> int:
        return self.threads or (os.cpu_count() or 1)


def choice(default, choices, **kw):
    """A settings field restricted to ``choices`` (checked by ``Settings.validate``)."""
    return dataclasses.field(default=default, metadata={"choices": frozenset(choices)}, **kw)


@dataclass(frozen=True)
class EntryPoint:
    """A low-level function a renderer offers the stability suite, named ``"module:function"``
    and imported only when called (so ``capabilities()`` stays cheap and a broken import becomes
    an 'unavailable' row, not a crash).

    ``settings`` names the renderer settings the function honours, each with the values the
    stability suite measures: ``(("intersector", ("watertight", "moller_trumbore")),
    ("precision", ("float32", "float64")))`` (a dict is accepted). The suite sweeps every
    combination, labelled ``intersector=watertight,precision=float32`` in that order. A declared
    ``precision`` ("float32" | "float64") is how the suite knows which float type the function
    computes in (rounding the exact answers it compares with); undeclared means float32.

    Two kinds, each with a fixed signature (the suite calls nothing else):

    ``Capabilities.trace`` (ray level)::

        fn(positions, indices, origins, directions, *, tmin=0.0, count_all=False, **settings)
            positions (N, 3) float64, indices (T, 3) int, origins (R, 3) or one (3,), directions
            (R, 3) float64 (not necessarily unit); settings as keyword arguments.
            -> dict(t (R,) float64 distance along the given direction, inf on a miss;
                    prim (R,) int triangle index, -1 on a miss;
                    hits (R,) int triangles crossed beyond tmin with count_all, else -1)

    ``Capabilities.rasterize`` (raster level)::

        fn(positions_clip, indices, width, height, settings, *, count_writes=True)
            positions_clip (N, 4) OpenGL clip space (x_ndc = x / w, y up), indices (T, 3);
            settings is the renderer's Settings built from one combination (None: defaults).
            -> an object or dict whose ``count`` is (H, W) or (H, W, S) int: the fragments
               generated per pixel sample (1 where a closed surface is drawn once)
    """

    target: str
    settings: tuple = ()

    def __post_init__(self):
        if ":" not in self.target:
            raise ValueError(f"EntryPoint.target: expected 'module:function', got {self.target!r}")
        items = self.settings.items() if isinstance(self.settings, dict) else self.settings
        object.__setattr__(self, "settings", tuple((str(k), tuple(v)) for k, v in items))

    def load(self):
        """The function itself (ImportError / AttributeError when it cannot be imported)."""
        module, _, attr = self.target.partition(":")
        return getattr(importlib.import_module(module), attr)

    def combinations(self) -> list[dict]:
        """Every combination of the declared settings values ([{}] when none are declared)."""
        import itertools

        keys = [k for k, _ in self.settings]
        return [dict(zip(keys, vals)) for vals in itertools.product(*(v for _, v in self.settings))]


@dataclass(frozen=True)
class Capabilities:
    """What a renderer can model: scene features (``rastray.scenes.features``) and AOVs it fills,
    and the low-level entry points it offers the stability suite (:class:`EntryPoint`: ``trace``
    at ray level, ``rasterize`` at raster level; None when it offers none)."""

    features: frozenset
    aovs: frozenset = frozenset(AOVS)
    trace: EntryPoint | None = None
    rasterize: EntryPoint | None = None

    def missing(self, required) -> list[str]:
        return sorted(set(required) - set(self.features))


class Renderer(ABC):
    name: ClassVar[str] = ""
    Settings: ClassVar[type] = Settings
    # What the report compares: the visibility algorithm ('raytracing' | 'rasterization') and
    # who wrote the renderer: 'ours' (this project's), 'peer' (a field engine: Embree, Mitsuba as
    # Mitsuba runs, OpenGL) or 'reference' (timed for the record, never a speed contender).
    family: ClassVar[str] = ""
    origin: ClassVar[str] = "ours"

    def __init__(self, settings: Settings | None = None):
        self.settings = settings if settings is not None else self.Settings()
        if not isinstance(self.settings, self.Settings):
            raise TypeError(f"{self.name}: settings must be {self.Settings.__name__}")

    @classmethod
    @abstractmethod
    def capabilities(cls) -> Capabilities: ...

    @classmethod
    def available(cls) -> tuple[bool, str]:
        """(True, '') when the renderer can run here, else (False, reason)."""
        return True, ""

    def supports(self, scene) -> list[str]:
        """Missing features (empty when this renderer with these settings can render ``scene``)."""
        return self.capabilities().missing(scene.requires)

    @abstractmethod
    def setup(self, scene) -> dict[str, float]:
        """Allocate, upload, build, compile. Returns stage times in seconds, e.g.
        {'compile_s': .., 'build_s': ..}; the harness times the whole call as setup_s."""

    @abstractmethod
    def render(self) -> None:
        """Render the scene given to setup; launches only and blocks until the frame is done."""

    @abstractmethod
    def frame(self) -> Frame:
        """The last render as host arrays (not timed)."""

    def stats(self) -> dict:
        """Optional counters after a render (e.g. rays traced, triangles rasterised)."""
        return {}

    def close(self) -> None:
        pass


# ---------------------------------------------------------------- registry
_REGISTRY: dict[str, type[Renderer]] = {}
_LOADED = False


def register(cls: type[Renderer]) -> type[Renderer]:
    if not cls.name:
        raise ValueError(f"{cls.__name__} has no name")
    prev = _REGISTRY.get(cls.name)
    if prev is not None and prev is not cls and prev.__qualname__ != cls.__qualname__:
        raise ValueError(f"renderer name {cls.name!r} registered twice ({prev} and {cls})")
    _REGISTRY[cls.name] = cls
    return cls


_BROKEN: dict[str, str] = {}


def _load() -> None:
    global _LOADED
    if _LOADED:
        return
    _LOADED = True
    from importlib.metadata import entry_points

    for ep in entry_points(group="rastray.renderers"):
        try:
            cls = ep.load()
            register(cls)
        except Exception as exc:  # a broken plugin is reported, not fatal
            _BROKEN[ep.name] = f"{type(exc).__name__}: {exc}"
    for mod in filter(None, os.environ.get("RASTRAY_PLUGINS", "").split(",")):
        try:
            importlib.import_module(mod.strip())
        except Exception as exc:
            _BROKEN[mod] = f"{type(exc).__name__}: {exc}"


def names() -> list[str]:
    _load()
    return sorted(_REGISTRY)


def get(name: str) -> type[Renderer]:
    _load()
    if name not in _REGISTRY:
        extra = f" ({_BROKEN[name]})" if name in _BROKEN else ""
        raise KeyError(f"unknown renderer {name!r}{extra}; registered: {names()}")
    return _REGISTRY[name]


def broken() -> dict[str, str]:
    """Plugins that failed to load, with the reason."""
    _load()
    return dict(_BROKEN)


# ---------------------------------------------------------------- reference providers
class ReferenceCorrupt(Exception):
    """A stored reference failed verification: empty, truncated or garbage file, checksum
    mismatch, or an entry stored under another key. The message starts with the file's path.
    Callers move the entry aside and render it again; it is never used."""


_PROVIDERS: dict[str, object] = {}


def register_reference(role: str, provider) -> None:
    """Register a reference provider under ``role`` (entry points do this for installed ones)."""
    _PROVIDERS[role] = provider


def reference_provider(role: str = "reference"):
    """The reference provider registered under ``role`` in the ``rastray.references`` entry-point
    group (or by :func:`register_reference`). It offers ``name``, ``default_max_depth``,
    ``identity()``, ``render(scene, mode, spp=1, *, max_depth=None, seed=0)``,
    ``save(ref, path, *, key)`` and ``load(path, *, key=None)`` (``ReferenceCorrupt`` on a bad
    file). Loading it imports no renderer backend (Mitsuba loads on the first render)."""
    if role not in _PROVIDERS:
        from importlib.metadata import entry_points

        eps = {ep.name: ep for ep in entry_points(group="rastray.references")}
        if role not in eps:
            _load()  # RASTRAY_PLUGINS may register test providers (this imports the renderers)
        if role not in _PROVIDERS:
            if role not in eps:
                raise KeyError(f"no reference provider {role!r}; registered: "
                               f"{sorted(set(eps) | set(_PROVIDERS))}")
            _PROVIDERS[role] = eps[role].load()
    return _PROVIDERS[role]
