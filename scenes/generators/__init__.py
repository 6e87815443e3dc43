"""Scene generators: deterministic functions ``name(width=256, height=256, **params) -> Scene``,
registered by name and built from a dict by name (Mitsuba's plugin style)::

    from rastray.scenes import generators
    scene = generators.make("spheres_checker", n_spheres=4, width=64, height=64)

Every generator lives in its own module (one concept per file), takes ``width`` and ``height``
plus its own parameters, all with defaults, is seeded where it is random, and stores
``meta = {"generator": name, "params": {every parameter after defaults}}`` (plus facts such as the
exact triangle count) in the Scene it returns. Unknown generators or parameters raise
:class:`~rastray.scenes.errors.SceneError` naming them and listing the valid ones.
"""
from __future__ import annotations

import functools
import inspect
from typing import Callable

import numpy as np

from ..errors import SceneError
from ..scene import Scene

GENERATORS: dict[str, Callable[..., Scene]] = {}


def _plain(value):
    """Parameters as JSON/TOML-friendly values (tuples -> lists, numpy scalars -> Python)."""
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, np.generic):
        return value.item()
    return value


def register(name: str | None = None):
    """Decorator: register ``fn`` under ``name`` (default: the function's name).

    The wrapped generator binds its arguments (keyword only), fills in defaults and records
    them in ``scene.meta``. A generator may return ``(scene, extra_meta)`` to add facts to meta.
    """

    def deco(fn):
        key = name or fn.__name__
        sig = inspect.signature(fn)
        params = sig.parameters
        if "width" not in params or "height" not in params:
            raise TypeError(f"generator {key} must take width and height")

        @functools.wraps(fn)
        def wrapper(**kwargs) -> Scene:
            unknown = sorted(set(kwargs) - set(params))
            if unknown:
                raise SceneError(f"unknown parameter(s) {', '.join(unknown)}; valid: "
                                 f"{', '.join(params)}", source=f"generator {key}",
                                 field=unknown[0])
            missing = [p for p, v in params.items() if v.default is inspect.Parameter.empty
                       and p not in kwargs]
            if missing:
                raise SceneError(f"missing required parameter(s) {', '.join(missing)}",
                                 source=f"generator {key}", field=missing[0])
            bound = sig.bind(**kwargs)
            bound.apply_defaults()
            out = fn(**bound.arguments)
            scene, extra = out if isinstance(out, tuple) else (out, {})
            meta = {"generator": key, "params": _plain(dict(bound.arguments)), **_plain(extra)}
            return scene.replace(meta=meta)

        wrapper.generator_name = key
        GENERATORS[key] = wrapper
        return wrapper

    return deco


def make(generator: str, **params) -> Scene:
    """Build the scene of the generator named ``generator`` with ``params``."""
    if generator not in GENERATORS:
        raise SceneError(f"unknown generator {generator!r}; valid: {', '.join(sorted(GENERATORS))}",
                         source="generators", field="generator")
    return GENERATORS[generator](**params)


def parameters(generator: str) -> dict:
    """Default parameters of a generator (``inspect.Parameter.empty`` for required ones)."""
    if generator not in GENERATORS:
        raise SceneError(f"unknown generator {generator!r}; valid: {', '.join(sorted(GENERATORS))}",
                         source="generators", field="generator")
    return {k: v.default for k, v in inspect.signature(GENERATORS[generator]).parameters.items()}


# one module per concept; importing them fills GENERATORS
from . import (box_room, earth_sphere, intersecting_triangles, mesh_file, phong_spheres,  # noqa: E402
               planar_mirror, procedural_mesh, spheres_checker, triangle_behind_camera,
               vertex_color_triangle)

__all__ = ["GENERATORS", "register", "make", "parameters"]
