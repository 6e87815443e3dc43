"""Triangle meshes: positions, indices, optional per-vertex normals, uvs and colours.

Arrays are validated once here and frozen (read-only). Degenerate (zero-area) triangles are kept
and counted in ``degenerate`` so a loader or the plan can report them; a mesh made only of
degenerate triangles is refused.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._arrays import frozen_array
from .errors import SceneError
from .material import Diffuse, Material
from .texture import VertexColors


@dataclass(frozen=True, eq=False)
class Mesh:
    positions: np.ndarray
    indices: np.ndarray
    material: Material = field(default_factory=Diffuse)
    normals: np.ndarray | None = None
    uvs: np.ndarray | None = None
    colors: np.ndarray | None = None
    name: str = ""
    source: str = field(default="", compare=False)

    def __post_init__(self):
        src = self.source or self.name
        pos = frozen_array(self.positions, np.float64, (3,), source=src, field="positions")
        if len(pos) == 0:
            raise SceneError("mesh has no vertices", source=src, field="positions")
        try:
            idx_raw = np.asarray(self.indices)
        except Exception as exc:
            raise SceneError(f"cannot read indices: {exc}", source=src, field="indices") from exc
        if idx_raw.size and idx_raw.dtype.kind == "f":
            if not np.all(np.isfinite(idx_raw)) or np.any(idx_raw != np.round(idx_raw)):
                raise SceneError("indices must be integers", source=src, field="indices")
        idx = frozen_array(idx_raw, np.int64, (3,), source=src, field="indices")
        if len(idx) == 0:
            raise SceneError("mesh has no triangles", source=src, field="indices")
        bad = (idx < 0) | (idx >= len(pos))
        if bad.any():
            row = int(np.argwhere(bad)[0][0])
            raise SceneError(f"index {int(idx[bad][0])} out of range 0..{len(pos) - 1} "
                             f"(triangle {row})", source=src, field="indices")
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "indices", idx)
        n = len(pos)
        for name, width in (("normals", 3), ("uvs", 2), ("colors", 3)):
            val = getattr(self, name)
            if val is None:
                continue
            arr = frozen_array(val, np.float64, (width,), source=src, field=name)
            if len(arr) != n:
                raise SceneError(f"{len(arr)} rows for {n} vertices", source=src, field=name)
            if name == "normals":
                lens = np.linalg.norm(arr, axis=1)
                if np.any(lens == 0):
                    raise SceneError(f"zero-length normal at vertex {int(np.argmin(lens))}",
                                     source=src, field=name)
                arr = arr / lens[:, None]
                arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        tex = getattr(self.material, "albedo", None) or getattr(self.material, "kd", None)
        if isinstance(tex, VertexColors) and self.colors is None:
            raise SceneError("material uses vertex colours but the mesh has none", source=src,
                             field="colors")
        area = self.triangle_areas()
        # relative to the mesh's size, so a tiny but valid mesh is not called degenerate
        scale = float(np.ptp(pos, axis=0).max()) or 1.0
        degenerate = int(np.count_nonzero(area <= (scale * 1e-12) ** 2))
        if degenerate == len(idx):
            raise SceneError(f"all {len(idx)} triangles have zero area", source=src, field="indices")
        object.__setattr__(self, "degenerate", degenerate)

    @property
    def num_triangles(self) -> int:
        return len(self.indices)

    def triangle_areas(self) -> np.ndarray:
        p = self.positions
        a, b, c = p[self.indices[:, 0]], p[self.indices[:, 1]], p[self.indices[:, 2]]
        return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)

    def face_normals(self) -> np.ndarray:
        p = self.positions
        a, b, c = p[self.indices[:, 0]], p[self.indices[:, 1]], p[self.indices[:, 2]]
        n = np.cross(b - a, c - a)
        ln = np.linalg.norm(n, axis=1, keepdims=True)
        return n / np.where(ln == 0, 1, ln)

    def is_planar(self, tol: float = 1e-9) -> bool:
        fn = self.face_normals()
        ok = np.linalg.norm(fn, axis=1) > 0.5
        fn = fn[ok]
        if len(fn) == 0:
            return True
        n0 = fn[0]
        if np.any(np.abs(np.abs(fn @ n0) - 1) > 1e-9):
            return False
        d = self.positions @ n0
        scale = float(np.ptp(self.positions, axis=0).max()) or 1.0
        return float(np.ptp(d)) <= tol * scale

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.positions.min(axis=0), self.positions.max(axis=0)

    def replace(self, **changes) -> "Mesh":
        from dataclasses import replace
        return replace(self, **changes)
