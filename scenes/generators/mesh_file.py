"""Any mesh file, normalised into a unit box, standing on a floor, framed by the camera, lit by
one point light; and the meshes pyvista ships (``pyvista_mesh``: ant, airplane, nut).

``mesh_file`` parameters:

==============  =====  ===========  ===================================================
parameter       type   default      meaning
==============  =====  ===========  ===================================================
path            str    (required)   the mesh file (OBJ, PLY, STL, OFF ... via trimesh)
material        str    "diffuse"    diffuse | phong | mirror | vertex_colors (file's)
color           tuple  (.7,.6,.45)  albedo (diffuse) or kd (phong)
up              str    "y"          the file's up axis: x | y | z | -x | -y | -z
floor           bool   True         a grey floor under the mesh (adds shadows)
smooth_normals  bool   False        compute area-weighted vertex normals if the file
                                    has none (a file's own normals are always kept)
width, height   int    256          image size
==============  =====  ===========  ===================================================

The mesh is scaled so its largest extent is 1, centred on x/z and put on y = 0.
"""
from __future__ import annotations

import os

import numpy as np

from ..errors import SceneError
from ..light import PointLight
from ..material import Diffuse, Mirror, Phong
from ..scene import Scene
from ..texture import VertexColors
from . import register
from ._geometry import floor as make_floor
from ._geometry import frame

MATERIALS = ("diffuse", "phong", "mirror", "vertex_colors")
_UP = {"x": (0, 1), "y": None, "z": (2, 1), "-x": (0, -1), "-y": (1, -1), "-z": (2, -1)}

# pyvista ships these without a download; up axes chosen so each stands upright
PYVISTA_MESHES = {"ant": "y", "airplane": "z", "nut": "y"}


def _material(name: str, color, gen: str):
    if name == "diffuse":
        return Diffuse(tuple(color))
    if name == "phong":
        return Phong(kd=tuple(color), ks=(0.3, 0.3, 0.3), exponent=40.0)
    if name == "mirror":
        return Mirror((0.9, 0.9, 0.9))
    if name == "vertex_colors":
        return Diffuse(VertexColors())
    raise SceneError(f"unknown material {name!r}; valid: {', '.join(MATERIALS)}",
                     source=f"generator {gen}", field="material")


def _up_rotation(up: str, gen: str) -> np.ndarray:
    """Rotation taking the file's ``up`` axis to +y."""
    if up not in _UP:
        raise SceneError(f"unknown up axis {up!r}; valid: {', '.join(_UP)}",
                         source=f"generator {gen}", field="up")
    axis = np.zeros(3)
    i, sign = _UP[up] if _UP[up] else (1, 1)
    axis[i] = sign
    y = np.array([0.0, 1.0, 0.0])
    v, c = np.cross(axis, y), float(axis @ y)
    if np.allclose(v, 0):
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + k + k @ k / (1 + c)


def vertex_normals(positions: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals (a vertex on no triangle or on cancelling ones gets +y)."""
    a, b, c = (positions[indices[:, k]] for k in range(3))
    fn = np.cross(b - a, c - a)
    n = np.zeros_like(positions)
    for k in range(3):
        np.add.at(n, indices[:, k], fn)
    ln = np.linalg.norm(n, axis=1)
    n[ln == 0] = (0.0, 1.0, 0.0)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def build(path, *, gen: str, name: str, material: str, color, up: str, floor: bool,
          smooth_normals: bool, width: int, height: int):
    from ..io import load_mesh

    mat = _material(material, color, gen)
    mesh = load_mesh(path, material=mat, name=name)
    rot = _up_rotation(up, gen)
    pos = mesh.positions @ rot.T
    lo, hi = pos.min(axis=0), pos.max(axis=0)
    size = float((hi - lo).max())
    centre = np.array([(lo[0] + hi[0]) / 2, lo[1], (lo[2] + hi[2]) / 2])
    pos = (pos - centre) / size
    normals = None if mesh.normals is None else mesh.normals @ rot.T
    if normals is None and smooth_normals:
        normals = vertex_normals(pos, mesh.indices)
    mesh = mesh.replace(positions=pos, normals=normals)
    shapes = [mesh]
    if floor:
        shapes.append(make_floor(0.0, 3.0, material=Diffuse((0.55, 0.55, 0.55))))
    lo, hi = mesh.bounds()
    cam = frame(lo, hi, direction=(0.55, 0.6, 1.0), fov_y=40.0, width=width, height=height)
    top = hi[1]
    light = PointLight(position=(1.5, top + 2.5, 2.0), intensity=(15.0, 15.0, 15.0))
    scene = Scene(name=name, camera=cam, shapes=shapes, lights=(light,), source=str(path))
    return scene, {"n_triangles": mesh.num_triangles, "degenerate": mesh.degenerate}


@register()
def mesh_file(path: str, width: int = 256, height: int = 256, material: str = "diffuse",
              color=(0.7, 0.6, 0.45), up: str = "y", floor: bool = True,
              smooth_normals: bool = False):
    if not isinstance(path, (str, os.PathLike)):
        raise SceneError(f"expected a file path, got {path!r}", source="generator mesh_file",
                         field="path")
    stem = os.path.splitext(os.path.basename(str(path)))[0]
    return build(path, gen="mesh_file", name=stem, material=material, color=color, up=up,
                 floor=floor, smooth_normals=smooth_normals, width=width, height=height)


def pyvista_path(name: str) -> str:
    import pyvista.examples

    return os.path.join(os.path.dirname(pyvista.examples.__file__), f"{name}.ply")


@register()
def pyvista_mesh(width: int = 256, height: int = 256, name: str = "ant",
                 material: str = "diffuse", smooth_normals: bool = False):
    """One of the meshes pyvista ships (``name``: ant | airplane | nut), as ``mesh_file``."""
    if name not in PYVISTA_MESHES:
        raise SceneError(f"unknown pyvista mesh {name!r}; valid: {', '.join(PYVISTA_MESHES)}",
                         source="generator pyvista_mesh", field="name")
    return build(pyvista_path(name), gen="pyvista_mesh", name=name, material=material,
                 color=(0.7, 0.6, 0.45), up=PYVISTA_MESHES[name], floor=True,
                 smooth_normals=smooth_normals, width=width, height=height)
