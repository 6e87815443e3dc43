"""The Scene: camera, shapes (meshes and analytic spheres), lights. Frozen; ``key`` is a content
hash (sha256 over every number that affects a render, not the name), so caches and result rows
can tell two scenes apart even when their names agree.

Global primitive ids (the ``prim_id`` AOV) number the shapes in order: a mesh contributes one id
per triangle, a sphere one id.
"""
from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .camera import Camera
from .errors import SceneError
from .light import DirectionalLight, PointLight
from .mesh import Mesh
from .sphere import Sphere


def _feed(h, obj) -> None:
    """Canonical bytes of a scene value, recursing through dataclasses, arrays and containers."""
    if dataclasses.is_dataclass(obj):
        h.update(type(obj).__name__.encode())
        for f in dataclasses.fields(obj):
            if f.compare is False or f.name in ("name",):
                continue
            h.update(f.name.encode())
            _feed(h, getattr(obj, f.name))
    elif isinstance(obj, np.ndarray):
        a = np.ascontiguousarray(obj)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    elif isinstance(obj, (tuple, list)):
        h.update(f"[{len(obj)}".encode())
        for v in obj:
            _feed(h, v)
    elif isinstance(obj, float):
        h.update(np.float64(obj).tobytes())
    elif obj is None:
        h.update(b"None")
    else:
        h.update(repr(obj).encode())


@dataclass(frozen=True, eq=False)
class Scene:
    name: str
    camera: Camera
    shapes: tuple = ()
    lights: tuple = ()
    meta: dict = field(default_factory=dict, compare=False)  # generator name and parameters
    source: str = field(default="", compare=False)
    description: str = field(default="", compare=False)  # free text; not part of ``key``

    def __post_init__(self):
        object.__setattr__(self, "shapes", tuple(self.shapes))
        object.__setattr__(self, "lights", tuple(self.lights))
        if not self.shapes:
            raise SceneError("scene has no shapes", source=self.source or self.name, field="shapes")
        for i, s in enumerate(self.shapes):
            if not isinstance(s, (Mesh, Sphere)):
                raise SceneError(f"shape {i} is a {type(s).__name__}, not Mesh or Sphere",
                                 source=self.source or self.name, field=f"shapes[{i}]")
        for i, li in enumerate(self.lights):
            if not isinstance(li, (PointLight, DirectionalLight)):
                raise SceneError(f"light {i} is a {type(li).__name__}",
                                 source=self.source or self.name, field=f"lights[{i}]")

    def __hash__(self):
        return hash(self.key)

    def __eq__(self, other):
        return isinstance(other, Scene) and other.key == self.key

    @cached_property
    def key(self) -> str:
        h = hashlib.sha256(b"rastray-scene-v1")
        _feed(h, self.camera)
        _feed(h, self.shapes)
        _feed(h, self.lights)
        return h.hexdigest()[:16]

    @cached_property
    def requires(self) -> frozenset[str]:
        from .features import derive
        return derive(self)

    @cached_property
    def prim_offsets(self) -> tuple[int, ...]:
        """First global primitive id of each shape."""
        out, k = [], 0
        for s in self.shapes:
            out.append(k)
            k += s.num_triangles if isinstance(s, Mesh) else 1
        return tuple(out)

    @property
    def num_prims(self) -> int:
        last = self.shapes[-1]
        return self.prim_offsets[-1] + (last.num_triangles if isinstance(last, Mesh) else 1)

    @property
    def num_triangles(self) -> int:
        return sum(s.num_triangles for s in self.shapes if isinstance(s, Mesh))

    @property
    def meshes(self) -> list[Mesh]:
        return [s for s in self.shapes if isinstance(s, Mesh)]

    @property
    def spheres(self) -> list[Sphere]:
        return [s for s in self.shapes if isinstance(s, Sphere)]

    @property
    def degenerate_triangles(self) -> int:
        return sum(m.degenerate for m in self.meshes)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.min([s.bounds()[0] for s in self.shapes], axis=0)
        hi = np.max([s.bounds()[1] for s in self.shapes], axis=0)
        return lo, hi

    def replace(self, **changes) -> "Scene":
        return dataclasses.replace(self, **changes)

    def with_resolution(self, width: int, height: int | None = None) -> "Scene":
        return self.replace(camera=self.camera.replace(width=width, height=height or width))

    def translated(self, offset) -> "Scene":
        """The same scene (camera and lights included) moved by ``offset``."""
        o = np.asarray(offset, dtype=np.float64)
        shapes = []
        for s in self.shapes:
            if isinstance(s, Mesh):
                shapes.append(s.replace(positions=s.positions + o))
            else:
                shapes.append(s.replace(center=tuple(np.asarray(s.center) + o)))
        lights = [li if isinstance(li, DirectionalLight)
                  else dataclasses.replace(li, position=tuple(np.asarray(li.position) + o))
                  for li in self.lights]
        cam = self.camera.replace(eye=tuple(np.asarray(self.camera.eye) + o),
                                  target=tuple(np.asarray(self.camera.target) + o))
        return self.replace(camera=cam, shapes=tuple(shapes), lights=tuple(lights))

    def summary(self) -> str:
        return (f"{self.name} [{self.key}] {self.camera.width}x{self.camera.height}, "
                f"{len(self.shapes)} shapes, {self.num_triangles} triangles, {len(self.lights)} "
                f"lights; requires {', '.join(sorted(self.requires))}")
