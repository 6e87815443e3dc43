"""A renderer's lifecycle, written once: resolve -> setup -> warm-up -> timed renders -> frame -> close.

Every caller that renders (``rastray render``, the run's worker, the stability suite, tests) goes
through :func:`render`, so a renderer is set up, timed, checked and closed the same way wherever
it runs, and an unavailable or unsupported renderer is reported the same way.

    outcome = render("my_renderer", {"spp": 4}, scene, warmup=1, repeats=5)
    outcome.status    # 'ok' | 'unsupported' | 'unavailable' | 'error'
    outcome.frame     # rastray.impls.base.Frame (checked against the camera) or None
    outcome.timing    # rastray.harness.timing.Timing of the warm renders (None with repeats=0)

``resolve`` validates the renderer name and settings up front (unknown fields are named), which is
what the plan and the CLI use before anything renders.
"""
from __future__ import annotations

import time
import traceback
from dataclasses import dataclass, field


class LifecycleError(Exception):
    """A renderer that cannot start: ``status`` is 'unavailable' or 'unsupported' or 'error'."""

    def __init__(self, status: str, message: str):
        super().__init__(message)
        self.status = status
        self.message = message


@dataclass
class Outcome:
    status: str
    message: str = ""
    frame: object = None
    setup_s: float = float("nan")
    stages: dict = field(default_factory=dict)     # what setup() reported: compile_s, build_s ...
    timing: object = None                          # rastray.harness.timing.Timing
    stats: dict = field(default_factory=dict)      # the renderer's counters after the last render

    @property
    def ok(self) -> bool:
        return self.status == "ok"


def resolve(impl: str, settings: dict | None = None):
    """(renderer class, Settings instance); LifecycleError('unavailable' | 'error') otherwise."""
    from rastray.impls import base

    try:
        cls = base.get(impl)
    except KeyError as exc:
        raise LifecycleError("unavailable", str(exc.args[0] if exc.args else exc)) from None
    ok, why = cls.available()
    if not ok:
        raise LifecycleError("unavailable", why)
    try:
        s = cls.Settings.from_dict(dict(settings or {}))
    except (TypeError, ValueError) as exc:
        raise LifecycleError("error", f"{impl}: {exc}") from None
    return cls, s


def render(impl: str, settings: dict | None, scene, *, warmup: int = 0, repeats: int = 0,
           catch: bool = True, timing_kw: dict | None = None) -> Outcome:
    """Render ``scene`` once (``repeats=0``) or time it (warm-up, then calibrated repeats).

    With ``catch`` (the default) every failure becomes an Outcome with the message; without, the
    renderer's exception propagates (the worker wants the traceback in its log).
    """
    try:
        cls, s = resolve(impl, settings)
    except LifecycleError as exc:
        if not catch:
            raise
        return Outcome(exc.status, exc.message)
    r = cls(s)
    missing = r.supports(scene)
    if missing:
        return Outcome("unsupported", "missing features: " + ", ".join(missing))
    out = Outcome("ok")
    try:
        try:
            t0 = time.perf_counter()
            out.stages = {(k if k.endswith("_s") else f"{k}_s"): float(v)
                          for k, v in (r.setup(scene) or {}).items()}
            out.setup_s = time.perf_counter() - t0
            if repeats > 0:
                from rastray.harness import timing

                out.timing = timing.measure(r.render, warmup=warmup, repeats=repeats,
                                            **(timing_kw or {}))
            else:
                for _ in range(max(0, warmup)):
                    r.render()
                r.render()
            out.frame = r.frame().check(scene.camera.width, scene.camera.height)
            out.stats = dict(r.stats() or {})
        finally:
            r.close()
    except Exception as exc:
        if not catch:
            raise
        msg = traceback.format_exception_only(type(exc), exc)[-1].strip()
        return Outcome("error", msg[:500])
    return out
