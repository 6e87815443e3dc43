"""Seeded fuzzing of the loaders (issue 10.5): a scene file or a mesh file either loads into a
scene every later stage can use, or raises SceneError naming the file. Never another exception
(the fuzzer of the issue found OverflowError, IndexError in the BVH, a math domain error, and
files loaded with faces silently dropped).

hypothesis draws the cases from a fixed seed (``derandomize``), so a run is reproducible and a
failure prints the smallest case it found."""
from __future__ import annotations

import copy
import json

import hypothesis
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rastray.scenes import SceneError, io


def fuzz(n: int):
    """Seeded (derandomized), no example database, no deadline: ``n`` cases, the same every run."""
    return settings(max_examples=n, derandomize=True, deadline=None, database=None,
                    print_blob=False, suppress_health_check=list(HealthCheck))

BASE = {
    "name": "fuzz",
    "description": "a scene to mutate",
    "camera": {"eye": [0, 1, 4], "target": [0, 0.5, 0], "up": [0, 1, 0], "fov_y": 40,
               "width": 8, "height": 6, "near": 0.01, "far": 100},
    "materials": [
        {"name": "d", "type": "diffuse", "albedo": [0.8, 0.2, 0.1]},
        {"name": "c", "type": "diffuse", "albedo": {"checker": {"color0": [0, 0, 0],
                                                               "color1": [1, 1, 1], "scale": 4}}},
        {"name": "p", "type": "phong", "kd": [0.5, 0.5, 0.5], "ks": [0.3, 0.3, 0.3], "exponent": 20},
        {"name": "m", "type": "mirror", "tint": [0.9, 0.9, 0.9]},
        {"name": "v", "type": "diffuse", "albedo": "vertex_colors"},
    ],
    "shapes": [
        {"type": "mesh", "name": "tri", "material": "v",
         "positions": [[-1, 0, -1], [1, 0, -1], [0, 0, 1], [0, 1, 0]],
         "indices": [[0, 1, 2], [0, 1, 3]], "uvs": [[0, 0], [1, 0], [0, 1], [1, 1]],
         "normals": [[0, 1, 0], [0, 1, 0], [0, 1, 0], [0, 0, 1]],
         "colors": [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]],
         "transform": {"scale": 0.5, "rotate": [0, 30, 0], "translate": [0, 0.1, 0]}},
        {"type": "sphere", "center": [0.5, 0.5, 0], "radius": 0.3, "material": "m"},
        {"type": "sphere", "center": [-0.5, 0.5, 0], "radius": 0.2, "material": "c"},
        {"type": "sphere", "center": [0, 0.2, 0.5], "radius": 0.1, "material": "p"},
    ],
    "lights": [{"type": "point", "position": [2, 4, 3], "intensity": [20, 20, 20]},
               {"type": "directional", "direction": [0, -1, -0.5], "irradiance": [1, 1, 1]}],
}

NASTY = st.one_of(
    st.sampled_from([1e308, -1e308, 1e-308, 5e-324, 0, -1, 0.0, -0.0, 1, 2, 3, 16384, 65536,
                     10 ** 400, -(10 ** 400), 2 ** 63, True, False, None, "", "x", "vertex_colors",
                     "phong", "mesh", "d", [], {}, [0, 0, 0], [1e308, 0, 0], [0, 0, 10 ** 30],
                     [[0, 0, 0]], [[0, 1, 2]], [[0, 1, 99]], [[0, 1]], [1, 2], [1, "a", 3],
                     {"checker": {}}, {"image": "nope.png"}, {"scale": 0}, {"nope": 1}]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10 ** 30), max_value=10 ** 30),
    # plausible values too, so that a share of the mutated scenes loads and is used
    st.floats(-10, 10), st.integers(1, 64),
    st.lists(st.floats(-2, 2), min_size=3, max_size=3),
    st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), max_size=4),
)


def _paths(node, prefix=()):
    """Every (path) to a value inside the dict, containers included."""
    out = [prefix] if prefix else []
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _paths(v, prefix + (i,))
    return out


def _mutate(d, data):
    paths = _paths(d)
    path = data.draw(st.sampled_from(paths), label="path")
    parent = d
    for k in path[:-1]:
        parent = parent[k]
    key = path[-1]
    op = data.draw(st.sampled_from(["set", "set", "set", "delete", "unknown_key"]), label="op")
    if op == "set":
        parent[key] = data.draw(NASTY, label="value")
    elif op == "delete":
        del parent[key]
    elif isinstance(parent, dict):
        parent[data.draw(st.sampled_from(["colour", "power", "extra", "Width"]))] = 1


OUTCOMES: dict = {}  # loader -> {"loaded": n, "error": n}, for the non-triviality check below


def _event(name: str, loader: str) -> None:
    """Counted here and by ``pytest --hypothesis-show-statistics`` (which fields fail)."""
    from hypothesis.control import currently_in_test_context

    if currently_in_test_context():
        hypothesis.event(name)
        c = OUTCOMES.setdefault(loader, {"loaded": 0, "error": 0})
        c["loaded" if name == "loaded" else "error"] += 1


def _usable(scene):
    """What later stages do with a loaded scene must not raise either."""
    assert scene.key and isinstance(scene.requires, frozenset)
    lo, hi = scene.bounds()
    assert np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))
    for f in scene.camera.basis():
        assert np.all(np.isfinite(f))
    if scene.camera.width * scene.camera.height <= 4096:
        _, d = scene.camera.rays(1)
        assert np.all(np.isfinite(d))
    for m in scene.meshes:
        assert np.all(np.isfinite(m.triangle_areas()))
        assert m.indices.min() >= 0 and m.indices.max() < len(m.positions)


def _loads_or_names_the_file(p):
    try:
        scene = io.load_scene(p)
    except SceneError as exc:
        _event(f"SceneError [{exc.field}]", p.suffix)
        assert str(p) in str(exc), str(exc)
        return None
    _event("loaded", p.suffix)
    _usable(scene)
    return scene


def test_fuzz_base_scene_is_valid(tmp_path):
    p = tmp_path / "base.json"
    p.write_text(json.dumps(BASE))
    sc = _loads_or_names_the_file(p)
    assert sc is not None and len(sc.shapes) == 4 and len(sc.lights) == 2  # the seed loads


@fuzz(300)
@given(data=st.data())
def test_fuzz_scene_files(tmp_path_factory, data):
    d = copy.deepcopy(BASE)
    for _ in range(data.draw(st.integers(1, 3), label="mutations")):
        _mutate(d, data)
    p = tmp_path_factory.mktemp("fz") / "scene.json"
    p.write_text(json.dumps(d))  # NaN / Infinity are written as JSON's extensions, and read back
    _loads_or_names_the_file(p)


EXAMPLE_TOML = (io.Path(io.__file__).parent / "data" / "example_scene.toml").read_text()
TOKENS = ["1e308", "-1e308", "1e400", "nan", "inf", "0", "-1", "99999999999999999999", '"x"',
          "[]", "[0, 0, 0]", "true", "{}", "[[0, 1, 2]]"]


@fuzz(120)
@given(data=st.data())
def test_fuzz_scene_file_text(tmp_path_factory, data):
    """Text edits of the example TOML: a value replaced, a span cut out, the file truncated."""
    import re

    text = EXAMPLE_TOML
    values = [m.span() for m in re.finditer(r"(?<== )[^\n#]+", text)]
    for _ in range(data.draw(st.integers(1, 3), label="edits")):
        kind = data.draw(st.sampled_from(["value", "cut", "truncate"]), label="edit")
        if kind == "value" and values:
            a, b = data.draw(st.sampled_from(values), label="span")
            text = text[:a] + data.draw(st.sampled_from(TOKENS), label="token") + text[b:]
            values = [m.span() for m in re.finditer(r"(?<== )[^\n#]+", text)]
        elif kind == "cut":
            a = data.draw(st.integers(0, len(text)), label="at")
            text = text[:a] + text[a + data.draw(st.integers(1, 40), label="len"):]
        else:
            text = text[:data.draw(st.integers(0, len(text)), label="at")]
    root = tmp_path_factory.mktemp("fzt")
    (root / "tetra.obj").write_text((io.Path(io.__file__).parent / "data" / "tetra.obj").read_text())
    p = root / "scene.toml"
    p.write_text(text)
    _loads_or_names_the_file(p)


# ------------------------------------------------------------------ mesh files

GOOD_NUM = st.floats(-10, 10, allow_nan=False).map(lambda x: repr(round(x, 3)))
BAD_NUM = st.sampled_from(["nan", "inf", "-inf", "1e308", "1e400", "x", "1e15", "1e16", "1.5.2"])
NUM = st.one_of(*[GOOD_NUM] * 7, BAD_NUM)  # PLY rows: mostly good numbers


@st.composite
def obj_text(draw):
    """A valid OBJ (vertices, uvs, normals, faces of 3-7 corners in one corner form), then
    0-3 corruptions: a bad number, a bad or out-of-range reference, a short line, garbage, a
    cut. About half the cases load, so the face count of loaded meshes is checked too."""
    nv, nt, nn = draw(st.integers(3, 8)), draw(st.integers(0, 4)), draw(st.integers(0, 3))
    v = [[draw(GOOD_NUM) for _ in range(3)] for _ in range(nv)]
    vt = [[draw(GOOD_NUM) for _ in range(2)] for _ in range(nt)]
    vn = [[draw(GOOD_NUM) for _ in range(3)] for _ in range(nn)]
    forms = ["{v}"] + (["{v}/{t}"] if nt else []) + (["{v}//{n}"] if nn else []) + \
            (["{v}/{t}/{n}"] if nt and nn else [])
    form = draw(st.sampled_from(forms))

    def ref(count, i=None):
        if not count:
            return "1"
        i = draw(st.integers(1, count)) if i is None else i
        return str(i if draw(st.integers(0, 3)) else i - count - 1)  # 1-based or negative

    faces = []
    for _ in range(draw(st.integers(1, 5))):  # distinct corners: a face with area, mostly
        corners = draw(st.permutations(range(1, nv + 1)))[:draw(st.integers(3, nv))]
        faces.append([form.format(v=ref(nv, c), t=ref(nt), n=ref(nn)) for c in corners])
    for _ in range(draw(st.integers(0, 3))):
        kind = draw(st.sampled_from(["number", "ref", "short", "garbage", "extra"]))
        if kind == "number":
            row = draw(st.sampled_from([v, vt, vn] if vt and vn else [v]))
            draw(st.sampled_from(row))[draw(st.integers(0, 1))] = draw(BAD_NUM)
        elif kind == "ref":
            f = draw(st.sampled_from(faces))
            f[draw(st.integers(0, len(f) - 1))] = draw(st.sampled_from(
                ["0", str(nv + 1), str(-nv - 1), "99", f"1/{nt + 1}", f"1//{nn + 1}", "1/", "/", "a"]))
        elif kind == "short":
            f = draw(st.sampled_from(faces))
            del f[2:]
        elif kind == "garbage":
            faces.append(draw(st.sampled_from([["\x00"], ["1", "2", "3", "4/5/6/7"]])))
        else:
            v.append([draw(GOOD_NUM) for _ in range(draw(st.sampled_from([2, 4, 6, 7])))])
    lines = ["o fuzz"] + ["v " + " ".join(r) for r in v] + ["vt " + " ".join(r) for r in vt]
    lines += ["vn " + " ".join(r) for r in vn] + ["s 1", "usemtl red"]
    lines += ["f " + " ".join(f) for f in faces]
    text = "\n".join(lines) + "\n"
    if draw(st.integers(0, 3)) == 0:
        text = text[:draw(st.integers(0, len(text)))]
    return text


@st.composite
def ply_text(draw):
    nv, nf = draw(st.sampled_from([3, 4, 5, 5, 0, 1])), draw(st.sampled_from([1, 2, 3, 0]))
    vcol, fcol = draw(st.booleans()), draw(st.booleans())
    hv = nv + draw(st.sampled_from([0] * 6 + [1, -1]))  # a header that disagrees, sometimes
    hf = nf + draw(st.sampled_from([0] * 6 + [1]))
    num = NUM if draw(st.integers(0, 3)) == 0 else GOOD_NUM
    head = ["ply", "format ascii 1.0", f"element vertex {hv}", "property float x",
            "property float y", "property float z"]
    head += ["property uchar red", "property uchar green", "property uchar blue"] if vcol else []
    head += [f"element face {hf}", "property list uchar int vertex_indices"]
    head += ["property uchar red", "property uchar green", "property uchar blue"] if fcol else []
    body = []
    for _ in range(nv):
        row = [draw(num) for _ in range(3)]
        row += [str(draw(st.integers(-5, 300))) for _ in range(3)] if vcol else []
        body.append(" ".join(row))
    for _ in range(nf):
        k = draw(st.sampled_from([3, 3, 3, 4, 1, 5]))
        ids = list(draw(st.permutations(range(max(nv, 1))))) * 5
        if draw(st.integers(0, 4)) == 0:
            ids[draw(st.integers(0, k - 1))] = draw(st.sampled_from([-1, nv, 99]))
        row = [str(k)] + [str(i) for i in ids[:k]]
        row += [str(draw(st.integers(-5, 300))) for _ in range(3)] if fcol else []
        body.append(" ".join(row))
    text = "\n".join(head + ["end_header"] + body) + "\n"
    if draw(st.booleans()):
        text = text[:draw(st.integers(0, len(text)))]
    return text


def _mesh_loads_or_names_the_file(p):
    try:
        m = io.load_mesh(p)
    except SceneError as exc:
        _event(f"SceneError [{exc.field}]", p.suffix)
        assert str(p) in str(exc), str(exc)
        return None
    _event("loaded", p.suffix)
    assert m.num_triangles >= 1 and m.indices.max() < len(m.positions)
    assert np.all(np.isfinite(m.positions)) and np.all(np.isfinite(m.triangle_areas()))
    return m


@fuzz(150)
@given(text=obj_text())
def test_fuzz_obj_files(tmp_path_factory, text):
    root = tmp_path_factory.mktemp("fzo")
    p = root / "m.obj"
    p.write_text(text, encoding="utf-8", errors="surrogateescape")
    m = _mesh_loads_or_names_the_file(p)
    if m is not None:  # a loaded mesh keeps every face the file states (none dropped)
        faces = [ln.split()[1:] for ln in text.splitlines() if ln.startswith("f ")]
        assert m.num_triangles == sum(len(f) - 2 for f in faces)
    # through a scene file, the error names the scene file (and the mesh file inside it)
    s = root / "s.toml"
    s.write_text('[[shapes]]\ntype = "mesh"\nfile = "m.obj"\n')
    try:
        io.load_scene(s)
    except SceneError as exc:
        assert str(exc).startswith(f"{s}: [shapes[0].file]") and str(p) in str(exc), str(exc)


@fuzz(100)
@given(text=ply_text())
def test_fuzz_ply_files(tmp_path_factory, text):
    p = tmp_path_factory.mktemp("fzp") / "m.ply"
    p.write_text(text)
    _mesh_loads_or_names_the_file(p)


@fuzz(40)
@given(blob=st.binary(max_size=300), ext=st.sampled_from(["stl", "off", "ply", "glb", "obj"]))
def test_fuzz_binary_mesh_files(tmp_path_factory, blob, ext):
    p = tmp_path_factory.mktemp("fzb") / f"m.{ext}"
    p.write_bytes(blob)
    _mesh_loads_or_names_the_file(p)


def test_fuzz_cases_are_not_all_errors():
    """The fuzzers above exercise both outcomes: a share of the cases loads (and is checked as
    usable), the rest are errors (measured: 8-18 % load)."""
    if len(OUTCOMES) < 4:
        pytest.skip("needs the fuzz tests above in the same session")
    for loader in (".json", ".toml", ".obj", ".ply"):
        c = OUTCOMES[loader]
        assert c["loaded"] >= 0.05 * (c["loaded"] + c["error"]) and c["error"] > 0, (loader, c)
