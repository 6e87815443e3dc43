"""Scene files and mesh files.

``load_mesh(path)`` reads an OBJ file strictly (rastray.scenes.obj: every reference checked,
polygons ear-clipped) and any other mesh file trimesh reads (PLY, STL, OFF, GLB ...) into a
:class:`~rastray.scenes.mesh.Mesh`, keeping the per-vertex normals, uvs and colours the file has
(8-bit colours are taken as sRGB and decoded to linear, like image textures; a file's face
colours become per-vertex colours on vertices of their own, so each face stays flat). ``load_scene(path)`` reads a scene written by hand, TOML or JSON by extension;
``save_scene(scene, path)`` writes one back (meshes inline). ``warnings_for(scene)`` lists what
was kept but deserves a look (degenerate triangles are kept and counted, never dropped).

Every bad input raises :class:`~rastray.scenes.errors.SceneError` naming the file and the field, e.g.
``scene.toml: [shapes[1].radius] expected a finite positive number, got -1``.

The scene file format (TOML; JSON has the same structure), a complete example::

    name = "two shapes"                 # optional, default: the file's stem
    description = "free text"           # optional; kept on Scene.description, shown in the
                                        # report (not part of the scene's key)

    [camera]                            # every key optional (defaults of rastray.scenes.camera.Camera)
    eye = [0, 1, 4]
    target = [0, 0.5, 0]
    up = [0, 1, 0]
    fov_y = 40                          # degrees, vertical
    width = 256
    height = 256
    near = 0.01                         # clip planes (rasterizers only)
    far = 1000

    [[materials]]                       # named materials, referenced by shapes
    name = "red"
    type = "diffuse"                    # diffuse: albedo
    albedo = [0.8, 0.1, 0.1]            # rgb | {checker = {color0, color1, scale}}
                                        #     | {image = "tex.png", max_size = 512, srgb = true}
                                        #     | "vertex_colors"
    [[materials]]
    name = "shiny"
    type = "phong"                      # phong: kd (like albedo), ks (rgb), exponent
    kd = [0.5, 0.5, 0.5]
    ks = [0.3, 0.3, 0.3]
    exponent = 50
    [[materials]]
    name = "mirror1"
    type = "mirror"                     # mirror: tint (rgb)
    tint = [0.9, 0.9, 0.9]

    [[shapes]]
    type = "mesh"
    file = "tetra.obj"                  # relative to this file's folder; or inline:
    # positions = [[x, y, z], ...]  indices = [[i, j, k], ...]  (0-based)
    # normals = [[...]]  uvs = [[u, v], ...]  colors = [[r, g, b], ...]   (optional, per vertex)
    material = "red"                    # optional: default diffuse grey
    name = "tetra"                      # optional
    transform = {scale = 0.5, rotate = [0, 30, 0], translate = [0, 0.5, 0]}
                                        # optional; scale (number or 3), rotate (degrees about
                                        # x, then y, then z), translate; applied in that order
    [[shapes]]
    type = "sphere"
    center = [1, 0.5, 0]
    radius = 0.5
    material = "mirror1"

    [[lights]]
    type = "point"
    position = [2, 4, 3]
    intensity = [20, 20, 20]            # W/sr: irradiance I cos(theta) / r^2
    [[lights]]
    type = "directional"
    direction = [0, -1, -0.5]           # the direction the light travels
    irradiance = [1, 1, 1]

Without lights the scene is unlit: surfaces show their albedo. ``scenes/data/example_scene.toml``
is this example as a file.
"""
from __future__ import annotations

import contextlib
import json
import math
import os
from pathlib import Path

import numpy as np

from ._arrays import MAX_MAGNITUDE, show
from .camera import Camera
from .errors import SceneError
from .light import DirectionalLight, PointLight
from .material import Diffuse, Mirror, Phong
from .mesh import Mesh
from .scene import Scene
from .sphere import Sphere
from .texture import Checker, ImageTexture, VertexColors, srgb_to_linear

SCENE_KEYS = ("name", "description", "camera", "materials", "shapes", "lights")
CAMERA_KEYS = ("eye", "target", "up", "fov_y", "width", "height", "near", "far")
MATERIAL_KEYS = {"diffuse": ("name", "type", "albedo"),
                 "phong": ("name", "type", "kd", "ks", "exponent"),
                 "mirror": ("name", "type", "tint")}
SHAPE_KEYS = {"mesh": ("type", "name", "material", "file", "positions", "indices", "normals", "uvs",
                       "colors", "transform"),
              "sphere": ("type", "name", "material", "center", "radius")}
TRANSFORM_KEYS = ("scale", "rotate", "translate")
LIGHT_KEYS = {"point": ("type", "position", "intensity"),
              "directional": ("type", "direction", "irradiance")}
CHECKER_KEYS = ("color0", "color1", "scale")
IMAGE_KEYS = ("image", "max_size", "srgb")


# ---------------------------------------------------------------- meshes


def load_mesh(path, *, material=None, name: str | None = None) -> Mesh:
    """Read a mesh file: OBJ with rastray.scenes.obj (strict), anything else through trimesh (no
    processing: vertices are neither merged nor dropped).

    Keeps per-vertex normals, uvs and colours the file has; face colours become flat per-face
    colours. A file holding several meshes is concatenated (with their scene transforms). Raises
    SceneError (source = the file) for a missing or unreadable file, no triangles, non-finite or
    too large vertices, out-of-range indices (vertex, uv or normal), a truncated OBJ, or a mesh
    whose triangles all have zero area.
    """
    src = str(path)
    p = Path(path)
    if not p.is_file():
        raise SceneError("mesh file not found", source=src, field="file")
    kw = {} if material is None else {"material": material}
    if p.suffix.lower() == ".obj":
        from .obj import read_obj

        arrays = read_obj(p)
        return Mesh(**arrays, name=name if name is not None else p.stem, source=src, **kw)
    try:
        import trimesh

        obj = trimesh.load(str(p), process=False)
    except Exception as exc:  # trimesh raises many types for unreadable files
        if isinstance(exc, IndexError) and "out of bounds" in str(exc):
            # numpy's error when trimesh indexes the vertices with a face's corner
            raise SceneError(f"face index out of range ({exc})", source=src,
                             field="indices") from exc
        raise SceneError(f"cannot read mesh: {type(exc).__name__}: {exc}", source=src,
                         field="file") from exc
    parts = _trimesh_parts(obj)
    parts = [(m, hn) for m, hn in parts if len(getattr(m, "faces", ())) > 0]
    if not parts:
        raise SceneError("mesh file has no triangles", source=src, field="indices")
    pos, idx, nrm, uvs, cols, base = [], [], [], [], [], 0
    for m, has_normals in parts:
        v = np.asarray(m.vertices, dtype=np.float64)
        f = np.asarray(m.faces, dtype=np.int64)
        if f.size and (f.min() < 0 or f.max() >= len(v)):
            raise SceneError(f"face index {int(f.max() if f.max() >= len(v) else f.min())} out "
                             f"of range 0..{len(v) - 1}", source=src, field="indices")
        n = np.asarray(m.vertex_normals, dtype=np.float64) if has_normals else None
        visual = getattr(m, "visual", None)
        kind = getattr(visual, "kind", None)
        uv = getattr(visual, "uv", None) if kind == "texture" else None
        uv = np.asarray(uv, dtype=np.float64) if uv is not None and len(uv) == len(v) else None
        c = None
        if kind == "vertex":
            c = _decode_colors(np.asarray(visual.vertex_colors)[:, :3])
        elif kind == "face":
            # a colour per face: every face gets its own three vertices, so the colour stays flat
            fc = _decode_colors(np.asarray(visual.face_colors)[:, :3])
            if len(fc) != len(f):
                # trimesh splits polygon faces into triangles but keeps one colour per polygon,
                # reordered: the mapping is lost, and a wrong one would be silently wrong
                raise SceneError(f"{len(fc)} face colours for {len(f)} triangles: face colours "
                                 "of polygon faces cannot be mapped; triangulate the file",
                                 source=src, field="colors")
            corners = f.reshape(-1)
            v, f = v[corners], np.arange(len(corners), dtype=np.int64).reshape(-1, 3)
            n = None if n is None else n[corners]
            uv = None if uv is None else uv[corners]
            c = np.repeat(fc, 3, axis=0)
        pos.append(v)
        idx.append(f + base)
        base += len(v)
        nrm.append(n)
        uvs.append(uv)
        cols.append(c)

    def joined(chunks):
        return None if any(c is None for c in chunks) else np.concatenate(chunks)

    return Mesh(positions=np.concatenate(pos), indices=np.concatenate(idx), normals=joined(nrm),
                uvs=joined(uvs), colors=joined(cols), name=name if name is not None else p.stem,
                source=src, **kw)


def _decode_colors(c: np.ndarray) -> np.ndarray:
    """8-bit colours are sRGB (decoded to linear, like image textures); floats are linear."""
    return srgb_to_linear(c / 255.0) if c.dtype == np.uint8 else np.asarray(c, np.float64)


def _trimesh_parts(obj) -> list:
    """(Trimesh, has_normals_from_file) for a loaded Trimesh or each geometry of a Scene."""
    import trimesh

    def has_normals(m):
        # trimesh keeps normals read from the file in its cache; otherwise it would compute them
        return "vertex_normals" in getattr(getattr(m, "_cache", None), "cache", {})

    if isinstance(obj, trimesh.Trimesh):
        return [(obj, has_normals(obj))]
    if isinstance(obj, trimesh.Scene):
        out = []
        for node in obj.graph.nodes_geometry:
            transform, geom_name = obj.graph[node]
            g = obj.geometry[geom_name]
            if not isinstance(g, trimesh.Trimesh):
                continue
            hn = has_normals(g)
            normals = np.asarray(g.vertex_normals) if hn else None
            g = g.copy()
            g.apply_transform(transform)
            if hn:
                rot = np.asarray(transform)[:3, :3]
                g.vertex_normals = normals @ np.linalg.inv(rot)  # inverse transpose, row vectors
            out.append((g, hn))
        return out
    return []


# ---------------------------------------------------------------- scene files


def load_scene(path) -> Scene:
    """Read a scene file (``.toml`` or ``.json``); see the module docstring for the format."""
    p = Path(path)
    src = str(path)
    if not p.is_file():
        raise SceneError("scene file not found", source=src, field="file")
    ext = p.suffix.lower()
    try:
        text = p.read_text(encoding="utf-8")
        if ext == ".toml":
            import tomllib

            data = tomllib.loads(text)
        elif ext == ".json":
            data = json.loads(text)
        else:
            raise SceneError(f"unknown scene file type {ext!r}; valid: .toml, .json", source=src,
                             field="file")
    except SceneError:
        raise
    except Exception as exc:  # TOMLDecodeError, JSONDecodeError, UnicodeDecodeError
        raise SceneError(f"cannot parse: {exc}", source=src, field="file") from exc
    return _Reader(src, p.parent).scene(data, default_name=p.stem)


load = load_scene  # short alias (rastray.harness.gates calls rastray.scenes.io.load)


def warnings_for(scene: Scene) -> list[str]:
    """What a scene keeps but a user should know: degenerate (zero-area) triangles per mesh."""
    out = []
    for i, s in enumerate(scene.shapes):
        if isinstance(s, Mesh) and s.degenerate:
            where = s.source or scene.source or scene.name
            out.append(f"{where}: shapes[{i}] ({s.name or 'mesh'}): {s.degenerate} of "
                       f"{s.num_triangles} triangles are degenerate (zero area); kept")
    return out


def _strip(exc: SceneError) -> str:
    """The message of a SceneError without its 'source: [field]' prefix."""
    where = " ".join(q for q in (exc.source and f"{exc.source}:", exc.field and f"[{exc.field}]") if q)
    msg = str(exc)
    return msg[len(where):].strip() if where and msg.startswith(where) else msg


class _Reader:
    def __init__(self, source: str, folder: Path):
        self.src = source
        self.folder = folder

    def err(self, field: str, msg: str) -> SceneError:
        return SceneError(msg, source=self.src, field=field)

    @contextlib.contextmanager
    def model(self, prefix: str):
        """Re-raise the scene model's SceneErrors as this file's, at ``prefix``.<its field>."""
        try:
            yield
        except SceneError as exc:
            if exc.source == self.src:
                raise
            tail = exc.field.split(".", 1)[-1] if exc.field else ""
            if not prefix:
                field = exc.field
            else:
                field = f"{prefix}.{tail}" if tail and not prefix.endswith(tail) else prefix
            raise self.err(field, _strip(exc)) from exc

    def table(self, value, field: str) -> dict:
        if not isinstance(value, dict):
            raise self.err(field, f"expected a table, got {type(value).__name__} {value!r}")
        return value

    def keys(self, d: dict, valid, field: str) -> None:
        unknown = [k for k in d if k not in valid]
        if unknown:
            raise self.err(f"{field}.{unknown[0]}" if field else unknown[0],
                           f"unknown key {unknown[0]!r}; valid keys: {', '.join(valid)}")

    def text(self, d: dict, key: str, field: str, required=True) -> str | None:
        where = f"{field}.{key}" if field else key
        if key not in d:
            if required:
                raise self.err(where, f"missing key {key!r}")
            return None
        v = d[key]
        if not isinstance(v, str):
            raise self.err(where, f"expected a string, got {type(v).__name__} {v!r}")
        return v

    def numbers(self, value, field: str, width: int | None = None) -> np.ndarray:
        """An (N, width) array of finite numbers (booleans and strings refused)."""
        def check(v):
            if isinstance(v, bool) or not isinstance(v, (int, float, list)):
                raise self.err(field, f"expected numbers, got {type(v).__name__} {v!r}")
            if isinstance(v, list):
                for x in v:
                    check(x)
        if not isinstance(value, list):
            raise self.err(field, f"expected a list, got {type(value).__name__} {value!r}")
        check(value)
        try:
            arr = np.array(value, dtype=np.float64)
        except OverflowError as exc:  # an integer beyond float64 (JSON integers are unbounded)
            raise self.err(field, f"a number exceeds {MAX_MAGNITUDE:g} in magnitude") from exc
        except ValueError as exc:  # ragged rows
            raise self.err(field, f"rows of unequal length ({exc})") from exc
        if width is not None and (arr.ndim != 2 or arr.shape[1] != width):
            raise self.err(field, f"expected rows of {width} numbers, got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            bad = np.argwhere(~np.isfinite(arr))[0]
            raise self.err(field, f"non-finite value at {tuple(int(b) for b in bad)}")
        big = np.argwhere(np.abs(arr) > MAX_MAGNITUDE)
        if len(big):
            at = tuple(int(b) for b in big[0])
            raise self.err(field, f"{arr[at]:g} at {at} exceeds {MAX_MAGNITUDE:g} in magnitude")
        return arr

    def vec(self, value, field: str) -> tuple:
        if isinstance(value, list) and len(value) == 3:
            arr = self.numbers(value, field)
            return tuple(float(x) for x in arr)
        raise self.err(field, f"expected 3 numbers, got {value!r}")

    def number(self, value, field: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.err(field, f"expected a number, got {type(value).__name__} {show(value)}")
        if isinstance(value, float) and not math.isfinite(value):
            raise self.err(field, f"non-finite value {value!r}")
        if abs(value) > MAX_MAGNITUDE:
            raise self.err(field, f"{show(value)} exceeds {MAX_MAGNITUDE:g} in magnitude")
        return value

    # ---- sections

    def scene(self, data, default_name: str) -> Scene:
        data = self.table(data, "")
        self.keys(data, SCENE_KEYS, "")
        name = self.text(data, "name", "", required=False) or default_name
        description = self.text(data, "description", "", required=False) or ""
        camera = self.camera(data.get("camera", {}))
        mats = data.get("materials", [])
        if not isinstance(mats, list):
            raise self.err("materials", f"expected a list of tables, got {type(mats).__name__}")
        materials = {}
        for i, m in enumerate(mats):
            mname, mat = self.material(m, f"materials[{i}]")
            if mname in materials:
                raise self.err(f"materials[{i}].name", f"duplicate material name {mname!r}")
            materials[mname] = mat
        shapes_in = data.get("shapes", [])
        if not isinstance(shapes_in, list) or not shapes_in:
            raise self.err("shapes", "expected a non-empty list of shape tables")
        shapes = [self.shape(s, f"shapes[{i}]", materials) for i, s in enumerate(shapes_in)]
        lights_in = data.get("lights", [])
        if not isinstance(lights_in, list):
            raise self.err("lights", f"expected a list of tables, got {type(lights_in).__name__}")
        lights = [self.light(li, f"lights[{i}]") for i, li in enumerate(lights_in)]
        with self.model(""):
            return Scene(name=name, camera=camera, shapes=shapes, lights=lights, source=self.src,
                         meta={"file": self.src}, description=description)

    def camera(self, d) -> Camera:
        d = self.table(d, "camera")
        self.keys(d, CAMERA_KEYS, "camera")
        kw = {}
        for k, v in d.items():
            f = f"camera.{k}"
            if k in ("eye", "target", "up"):
                kw[k] = self.vec(v, f)
            elif k in ("width", "height"):
                if isinstance(v, bool) or not isinstance(v, int):
                    raise self.err(f, f"expected an integer, got {type(v).__name__} {show(v)}")
                kw[k] = v
            else:
                kw[k] = self.number(v, f)
        with self.model("camera"):
            return Camera(source=self.src, **kw)

    def albedo(self, v, field: str):
        if isinstance(v, str):
            if v == "vertex_colors":
                return VertexColors()
            raise self.err(field, f"unknown albedo {v!r}; valid: an rgb list, 'vertex_colors', "
                                  "{checker = {...}}, {image = 'path'}")
        if isinstance(v, dict):
            if "checker" in v:
                self.keys(v, ("checker",), field)
                c = self.table(v["checker"], f"{field}.checker")
                self.keys(c, CHECKER_KEYS, f"{field}.checker")
                kw = {k: (self.vec(x, f"{field}.checker.{k}") if k != "scale"
                          else self.number(x, f"{field}.checker.scale")) for k, x in c.items()}
                with self.model(f"{field}.checker"):
                    return Checker(**kw)
            if "image" in v:
                self.keys(v, IMAGE_KEYS, field)
                rel = self.text(v, "image", field)
                max_size = v.get("max_size")
                if max_size is not None and (isinstance(max_size, bool) or not isinstance(max_size, int)
                                             or max_size < 1):
                    raise self.err(f"{field}.max_size", f"expected a positive integer, got {max_size!r}")
                srgb = v.get("srgb", True)
                if not isinstance(srgb, bool):
                    raise self.err(f"{field}.srgb", f"expected true or false, got {srgb!r}")
                path = self.resolve(rel)
                if not path.is_file():
                    raise self.err(f"{field}.image", f"texture file not found: {path}")
                try:
                    return ImageTexture.from_file(str(path), max_size=max_size, srgb=srgb)
                except SceneError as exc:
                    raise self.err(f"{field}.image", f"{path}: {_strip(exc)}") from exc
            raise self.err(field, f"expected {{checker = ...}} or {{image = ...}}, got keys "
                                  f"{', '.join(v) or 'none'}")
        return self.vec(v, field)

    def material(self, d, field: str):
        d = self.table(d, field)
        mtype = self.text(d, "type", field)
        if mtype not in MATERIAL_KEYS:
            raise self.err(f"{field}.type", f"unknown material type {mtype!r}; valid: "
                                            f"{', '.join(MATERIAL_KEYS)}")
        self.keys(d, MATERIAL_KEYS[mtype], field)
        name = self.text(d, "name", field)
        with self.model(field):
            if mtype == "diffuse":
                kw = {"albedo": self.albedo(d["albedo"], f"{field}.albedo")} if "albedo" in d else {}
                return name, Diffuse(**kw)
            if mtype == "phong":
                kw = {}
                if "kd" in d:
                    kw["kd"] = self.albedo(d["kd"], f"{field}.kd")
                if "ks" in d:
                    kw["ks"] = self.vec(d["ks"], f"{field}.ks")
                if "exponent" in d:
                    kw["exponent"] = self.number(d["exponent"], f"{field}.exponent")
                return name, Phong(**kw)
            kw = {"tint": self.vec(d["tint"], f"{field}.tint")} if "tint" in d else {}
            return name, Mirror(**kw)

    def resolve(self, rel: str) -> Path:
        p = Path(os.path.expanduser(rel))
        return p if p.is_absolute() else self.folder / p

    def shape(self, d, field: str, materials: dict):
        d = self.table(d, field)
        stype = self.text(d, "type", field)
        if stype not in SHAPE_KEYS:
            raise self.err(f"{field}.type", f"unknown shape type {stype!r}; valid: "
                                            f"{', '.join(SHAPE_KEYS)}")
        self.keys(d, SHAPE_KEYS[stype], field)
        name = self.text(d, "name", field, required=False) or ""
        mname = self.text(d, "material", field, required=False)
        if mname is None:
            material = Diffuse()
        elif mname in materials:
            material = materials[mname]
        else:
            raise self.err(f"{field}.material", f"unknown material {mname!r}; defined: "
                                                f"{', '.join(materials) or 'none'}")
        if stype == "sphere":
            kw = {}
            if "center" in d:
                kw["center"] = self.vec(d["center"], f"{field}.center")
            if "radius" in d:
                kw["radius"] = self.number(d["radius"], f"{field}.radius")
            with self.model(field):
                return Sphere(material=material, name=name, **kw)
        if ("file" in d) == ("positions" in d or "indices" in d):
            raise self.err(f"{field}.file", "a mesh needs either 'file' or inline 'positions' and "
                                            "'indices', not both")
        if "file" in d:
            path = self.resolve(self.text(d, "file", field))
            for k in ("normals", "uvs", "colors"):
                if k in d:
                    raise self.err(f"{field}.{k}", f"{k!r} is for inline meshes, not with 'file'")
            try:
                mesh = load_mesh(path, material=material, name=name or Path(path).stem)
            except SceneError as exc:
                raise self.err(f"{field}.file", f"{path}: [{exc.field}] {_strip(exc)}") from exc
        else:
            if "positions" not in d or "indices" not in d:
                raise self.err(f"{field}.{'indices' if 'positions' in d else 'positions'}",
                               "an inline mesh needs both 'positions' and 'indices'")
            pos = self.numbers(d["positions"], f"{field}.positions", 3)
            idx = self.numbers(d["indices"], f"{field}.indices", 3)
            if np.any(idx != np.round(idx)):
                raise self.err(f"{field}.indices", "indices must be integers")
            extra = {k: self.numbers(d[k], f"{field}.{k}", 2 if k == "uvs" else 3)
                     for k in ("normals", "uvs", "colors") if k in d}
            with self.model(field):
                mesh = Mesh(positions=pos, indices=idx.astype(np.int64), material=material,
                            name=name, source=f"{self.src}#{field}", **extra)
        if "transform" in d:
            mesh = self.transform(mesh, d["transform"], f"{field}.transform")
        return mesh

    def transform(self, mesh: Mesh, d, field: str) -> Mesh:
        d = self.table(d, field)
        self.keys(d, TRANSFORM_KEYS, field)
        m = np.eye(3)
        if "scale" in d:
            s = d["scale"]
            sv = (np.full(3, float(self.number(s, f"{field}.scale"))) if not isinstance(s, list)
                  else np.asarray(self.vec(s, f"{field}.scale")))
            if np.any(sv == 0):
                raise self.err(f"{field}.scale", "scale must be non-zero")
            m = np.diag(sv) @ m
        if "rotate" in d:
            rx, ry, rz = (math.radians(a) for a in self.vec(d["rotate"], f"{field}.rotate"))
            cx, sx, cy, sy, cz, sz = (math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry),
                                      math.cos(rz), math.sin(rz))
            rot_x = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
            rot_y = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
            rot_z = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
            m = rot_z @ rot_y @ rot_x @ m
        t = np.asarray(self.vec(d["translate"], f"{field}.translate")) if "translate" in d else np.zeros(3)
        pos = mesh.positions @ m.T + t
        nrm = None if mesh.normals is None else mesh.normals @ np.linalg.inv(m)
        with self.model(field):
            return mesh.replace(positions=pos, normals=nrm)

    def light(self, d, field: str):
        d = self.table(d, field)
        ltype = self.text(d, "type", field)
        if ltype not in LIGHT_KEYS:
            raise self.err(f"{field}.type", f"unknown light type {ltype!r}; valid: "
                                            f"{', '.join(LIGHT_KEYS)}")
        self.keys(d, LIGHT_KEYS[ltype], field)
        kw = {k: self.vec(v, f"{field}.{k}") for k, v in d.items() if k != "type"}
        with self.model(field):
            return PointLight(**kw) if ltype == "point" else DirectionalLight(**kw)


# ---------------------------------------------------------------- writing


def scene_to_dict(scene: Scene) -> dict:
    """The scene as a file-format dict (meshes inline, materials named m0, m1 ...)."""
    cam = scene.camera
    out: dict = {"name": scene.name, **({"description": scene.description} if scene.description else {}),
                 "camera": {k: (list(getattr(cam, k)) if k in ("eye", "target", "up")
                                else getattr(cam, k)) for k in CAMERA_KEYS},
                 "materials": [], "shapes": [], "lights": []}
    names: dict[int, str] = {}

    def tex(v):
        if isinstance(v, tuple):
            return list(v)
        if isinstance(v, VertexColors):
            return "vertex_colors"
        if isinstance(v, Checker):
            return {"checker": {"color0": list(v.color0), "color1": list(v.color1), "scale": v.scale}}
        if isinstance(v, ImageTexture):
            if not v.path:
                raise SceneError("an image texture without a file cannot be saved",
                                 source=scene.name, field="materials")
            return {"image": str(Path(v.path).resolve()), "max_size": int(max(v.pixels.shape[:2]))}
        raise SceneError(f"cannot save {type(v).__name__}", source=scene.name, field="materials")

    for i, s in enumerate(scene.shapes):
        m = s.material
        if id(m) not in names:
            names[id(m)] = f"m{len(names)}"
            if isinstance(m, Diffuse):
                md = {"type": "diffuse", "albedo": tex(m.albedo)}
            elif isinstance(m, Phong):
                md = {"type": "phong", "kd": tex(m.kd), "ks": list(m.ks), "exponent": m.exponent}
            else:
                md = {"type": "mirror", "tint": list(m.tint)}
            out["materials"].append({"name": names[id(m)], **md})
        sd: dict = {"material": names[id(m)]}
        if s.name:
            sd["name"] = s.name
        if isinstance(s, Sphere):
            sd.update(type="sphere", center=list(s.center), radius=s.radius)
        else:
            sd.update(type="mesh", positions=s.positions.tolist(), indices=s.indices.tolist())
            for k in ("normals", "uvs", "colors"):
                if getattr(s, k) is not None:
                    sd[k] = getattr(s, k).tolist()
        out["shapes"].append({"type": sd.pop("type"), **sd})
    for li in scene.lights:
        if isinstance(li, PointLight):
            out["lights"].append({"type": "point", "position": list(li.position),
                                  "intensity": list(li.intensity)})
        else:
            out["lights"].append({"type": "directional", "direction": _stable_direction(li.direction),
                                  "irradiance": list(li.irradiance)})
    if not out["lights"]:
        del out["lights"]
    return out


def _stable_direction(d) -> list:
    """A vector whose normalisation (DirectionalLight re-normalises on load) gives back ``d``
    bit for bit, so a saved scene keeps its key; ``d`` itself when none is found nearby."""
    import itertools

    d = tuple(float(x) for x in d)
    for k in (1.0, 3.0, 5.0, 7.0, 10.0, 0.3):
        base = [x * k for x in d]
        for steps in itertools.product((0, 1, -1), repeat=3):
            cand = [float(np.nextafter(b, b + s * np.inf)) if s else b for b, s in zip(base, steps)]
            if DirectionalLight(direction=cand).direction == d:
                return cand
    return list(d)


def save_scene(scene: Scene, path) -> Path:
    """Write ``scene`` as TOML or JSON (by extension), meshes inline. Floats are written with
    ``repr`` so a reload has the same ``key``. Written atomically (temp file + rename)."""
    p = Path(path)
    d = scene_to_dict(scene)
    if p.suffix.lower() == ".json":
        text = json.dumps(d, indent=1)
    elif p.suffix.lower() == ".toml":
        text = _toml(d)
    else:
        raise SceneError(f"unknown scene file type {p.suffix!r}; valid: .toml, .json",
                         source=str(p), field="file")
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, p)
    return p


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        f = float(v)
        if math.isnan(f):
            return "nan"
        if math.isinf(f):
            return "inf" if f > 0 else "-inf"
        return repr(f)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _toml(d: dict) -> str:
    """A small TOML writer for the scene format: scalars, [tables] and [[arrays of tables]]."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in d.items() if not isinstance(v, (dict, list))]
    for k, v in d.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]"] + [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
        elif isinstance(v, list):
            for item in v:
                lines += ["", f"[[{k}]]"] + [f"{kk} = {_toml_value(vv)}" for kk, vv in item.items()]
    return "\n".join(lines) + "\n"
