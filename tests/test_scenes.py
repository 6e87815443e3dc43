"""Scene generators, the scene file format, mesh loading and suites.

Geometry claims are checked with a brute-force float64 ray caster written here (every ray
against every triangle / sphere), not with any renderer under test.
"""
from __future__ import annotations

import inspect
import json
import math
import textwrap
from pathlib import Path

import numpy as np
import pytest

from rastray.scenes import (Checker, DirectionalLight, ImageTexture, Mesh, Mirror, Phong, PointLight,
                    SceneError, Sphere, VertexColors, generators, io)
from rastray.scenes.generators._geometry import geodesic_sphere
from rastray.scenes.suite import Suite, SuiteScene, list_suites, load_suite

DATA = Path(__file__).resolve().parent.parent / "scenes" / "data"
TETRA = DATA / "tetra.obj"


def gen_kwargs(name: str) -> dict:
    return {"path": str(TETRA)} if name == "mesh_file" else {}


_CACHE: dict = {}


def built(name: str, res: int = 32):
    """Each generator's default scene at res x res, built once per test session."""
    if (name, res) not in _CACHE:
        _CACHE[name, res] = generators.make(name, width=res, height=res, **gen_kwargs(name))
    return _CACHE[name, res]


# ------------------------------------------------------------------ brute-force ray casting


def shape_t(shape, o, d) -> np.ndarray:
    """Distance along each unit ray (N, 3) from o to ``shape``; inf on a miss (float64)."""
    o = np.broadcast_to(np.asarray(o, np.float64), d.shape)
    if isinstance(shape, Sphere):
        oc = o - np.asarray(shape.center)
        b = np.einsum("ij,ij->i", oc, d)
        c = np.einsum("ij,ij->i", oc, oc) - shape.radius ** 2
        disc = b * b - c
        sq = np.sqrt(np.maximum(disc, 0))
        t0, t1 = -b - sq, -b + sq
        t = np.where(t0 > 1e-9, t0, np.where(t1 > 1e-9, t1, np.inf))
        return np.where(disc >= 0, t, np.inf)
    p, idx = shape.positions, shape.indices
    a, e1, e2 = p[idx[:, 0]], p[idx[:, 1]] - p[idx[:, 0]], p[idx[:, 2]] - p[idx[:, 0]]
    out = np.full(len(d), np.inf)
    for s in range(0, len(d), 128):
        dd, oo = d[s:s + 128, None], o[s:s + 128, None]
        pv = np.cross(dd, e2[None])
        det = np.einsum("ijk,jk->ij", pv, e1)
        ok = np.abs(det) > 1e-300
        inv = 1.0 / np.where(ok, det, 1.0)
        tv = oo - a[None]
        u = np.einsum("ijk,ijk->ij", tv, pv) * inv
        q = np.cross(tv, e1[None])
        v = np.einsum("ijk,ijk->ij", dd, q) * inv
        t = np.einsum("jk,ijk->ij", e2, q) * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9)
        out[s:s + 128] = np.where(hit, t, np.inf).min(axis=1)
    return out


def cast(scene):
    """Per-shape distances (S, H*W) of the 1-spp primary rays and the closest shape (-1: miss)."""
    o, d = scene.camera.rays(1)
    d = d.reshape(-1, 3)
    ts = np.stack([shape_t(s, o, d) for s in scene.shapes])
    closest = np.where(np.isfinite(ts.min(axis=0)), ts.argmin(axis=0), -1)
    return ts, closest


# ------------------------------------------------------------------ generators

EXPECTED_FEATURES = {
    "spheres_checker": {"visibility", "meshes", "spheres", "direct_light", "point_light", "shadows",
                        "mirror", "mirror_curved", "checker", "textures"},
    "vertex_color_triangle": {"visibility", "meshes", "unlit", "vertex_colors", "textures"},
    "intersecting_triangles": {"visibility", "meshes", "unlit"},
    "box_room": {"visibility", "meshes", "direct_light", "point_light", "shadows"},
    "phong_spheres": {"visibility", "meshes", "spheres", "direct_light", "point_light",
                      "directional_light", "shadows", "phong"},
    "mesh_file": {"visibility", "meshes", "direct_light", "point_light", "shadows"},
    "pyvista_mesh": {"visibility", "meshes", "direct_light", "point_light", "shadows"},
    "procedural_mesh": {"visibility", "meshes", "direct_light", "point_light", "shadows"},
    "earth_sphere": {"visibility", "spheres", "direct_light", "directional_light", "image_texture",
                     "textures"},
    "planar_mirror": {"visibility", "meshes", "spheres", "direct_light", "point_light", "shadows",
                      "mirror", "mirror_planar"},
    "triangle_behind_camera": {"visibility", "meshes", "unlit"},
}


def test_registry_is_complete():
    assert set(generators.GENERATORS) == set(EXPECTED_FEATURES)


@pytest.mark.parametrize("name", sorted(EXPECTED_FEATURES))
def test_generator_builds_with_meta(name):
    sc = built(name)
    assert sc.camera.width == 32 and sc.camera.height == 32
    assert sc.meta["generator"] == name
    sig = inspect.signature(generators.GENERATORS[name])
    assert set(sc.meta["params"]) == set(sig.parameters)
    for k, p in sig.parameters.items():
        if p.default is not inspect.Parameter.empty and k not in ("width", "height"):
            want = list(p.default) if isinstance(p.default, tuple) else p.default
            assert sc.meta["params"][k] == want, k
    json.dumps(sc.meta)  # meta is plain data (stored with results)
    assert sc.name and len(sc.name) <= 40 and " " not in sc.name


@pytest.mark.parametrize("name", sorted(EXPECTED_FEATURES))
def test_generator_features_exact(name):
    assert set(built(name).requires) == EXPECTED_FEATURES[name]


@pytest.mark.parametrize("name", sorted(EXPECTED_FEATURES))
def test_generator_deterministic(name):
    a = built(name)
    b = generators.make(name, width=32, height=32, **gen_kwargs(name))
    assert a.key == b.key
    assert a.with_resolution(33).key != a.key


@pytest.mark.parametrize("name,params", [("spheres_checker", {}), ("intersecting_triangles", {}),
                                         ("procedural_mesh", {}),
                                         ("procedural_mesh", {"kind": "terrain"})])
def test_seed_changes_the_scene(name, params):
    a = generators.make(name, width=16, height=16, seed=0, **params)
    b = generators.make(name, width=16, height=16, seed=1, **params)
    assert a.key != b.key
    assert generators.make(name, width=16, height=16, seed=1, **params).key == b.key


@pytest.mark.parametrize("name", sorted(EXPECTED_FEATURES))
def test_generator_frames_its_content(name):
    """The camera sees the scene: a good share of primary rays hit, and several shapes show."""
    sc = built(name, 24)
    ts, closest = cast(sc)
    hit = np.mean(closest >= 0)
    assert 0.15 <= hit <= 1.0, hit
    visible = set(np.unique(closest[closest >= 0]).tolist())
    assert len(visible) >= min(2, len(sc.shapes)), visible
    if name in ("mesh_file", "pyvista_mesh", "procedural_mesh"):
        assert np.mean(closest == 0) > 0.03  # the subject itself, not only the floor


def test_unknown_generator_and_parameter():
    with pytest.raises(SceneError) as e:
        generators.make("no_such_generator")
    assert "no_such_generator" in str(e.value) and "spheres_checker" in str(e.value)
    with pytest.raises(SceneError) as e:
        generators.make("spheres_checker", n_sphere=3)
    msg = str(e.value)
    assert "n_sphere" in msg and "n_spheres" in msg and "seed" in msg and "spheres_checker" in msg
    with pytest.raises(SceneError) as e:
        generators.make("mesh_file")
    assert "path" in str(e.value)
    with pytest.raises(SceneError, match="kind"):
        generators.make("procedural_mesh", kind="torus")
    with pytest.raises(SceneError, match="airplane"):
        generators.make("pyvista_mesh", name="bunny")


def test_spheres_checker_layout():
    sc = generators.make("spheres_checker", n_spheres=6, seed=3, width=16, height=16)
    spheres = sc.spheres
    assert len(spheres) == 6
    assert sum(isinstance(s.material, Mirror) for s in spheres) == 1
    for i, s in enumerate(spheres):
        assert s.center[1] == pytest.approx(s.radius)  # resting on the floor y = 0
        for s2 in spheres[i + 1:]:
            assert np.linalg.norm(np.subtract(s.center, s2.center)) > s.radius + s2.radius
    floor = sc.meshes[0]
    assert isinstance(floor.material.albedo, Checker) and floor.uvs is not None
    f, _, _ = sc.camera.basis()
    assert -0.6 < f[1] < -0.05  # looking slightly down


def test_vertex_color_triangle_colours():
    m = built("vertex_color_triangle").meshes[0]
    assert isinstance(m.material.albedo, VertexColors)
    np.testing.assert_array_equal(m.colors, np.eye(3))


def test_intersecting_triangles_defeat_a_painters_sort():
    """Brute force: stick i+1 is in front of stick i wherever they overlap (a cycle), and each
    of the two piercing triangles is in front of the other somewhere."""
    for seed in (0, 1):
        sc = generators.make("intersecting_triangles", width=64, height=64, seed=seed)
        ts, _ = cast(sc)
        for i in range(3):
            j = (i + 1) % 3
            both = np.isfinite(ts[i]) & np.isfinite(ts[j])
            assert both.sum() >= 3, (seed, i)
            assert np.all(ts[j][both] < ts[i][both]), (seed, i)
        both = np.isfinite(ts[3]) & np.isfinite(ts[4])
        assert (ts[3][both] < ts[4][both]).sum() >= 3 and (ts[4][both] < ts[3][both]).sum() >= 3


def test_triangle_behind_camera_crosses_the_eye_plane():
    sc = built("triangle_behind_camera")
    f, _, _ = sc.camera.basis()
    z = (sc.meshes[0].positions - np.asarray(sc.camera.eye)) @ f
    assert (z < 0).sum() == 1 and (z > sc.camera.near).sum() == 2


def test_box_room_structure():
    sc = built("box_room")
    planes = [m for m in sc.meshes if m.num_triangles == 2]
    blocks = [m for m in sc.meshes if m.num_triangles == 12]
    assert len(planes) == 5 and len(blocks) == 2 and all(m.is_planar() for m in planes)
    lo, hi = sc.bounds()
    lp = np.asarray(sc.lights[0].position)
    assert np.all(lp > lo) and np.all(lp < hi)  # inside the room, below the ceiling
    assert lp[1] < hi[1]


def test_phong_spheres_exponents():
    sc = generators.make("phong_spheres", exponents=(2, 20, 200), width=16, height=16)
    assert [s.material.exponent for s in sc.spheres] == [2, 20, 200]
    assert all(isinstance(s.material, Phong) for s in sc.spheres)
    kinds = {type(li) for li in sc.lights}
    assert kinds == {PointLight, DirectionalLight}


def test_planar_mirror_is_planar_and_behind():
    sc = built("planar_mirror")
    mirrors = [s for s in sc.shapes if isinstance(s.material, Mirror)]
    assert len(mirrors) == 1 and isinstance(mirrors[0], Mesh) and mirrors[0].is_planar()
    f, _, _ = sc.camera.basis()
    eye = np.asarray(sc.camera.eye)
    mirror_depth = ((mirrors[0].positions - eye) @ f).mean()
    others = [s for s in sc.shapes[2:]]
    assert all(((np.mean(s.bounds(), axis=0) - eye) @ f) < mirror_depth for s in others)


def test_earth_sphere_texture():
    sc = built("earth_sphere")
    tex = sc.spheres[0].material.albedo
    assert isinstance(tex, ImageTexture) and tex.pixels.shape == (512, 1024, 3)
    assert 0 <= tex.pixels.min() and tex.pixels.max() <= 1 and tex.pixels.std() > 0.02
    small = generators.make("earth_sphere", texture_size=64, width=8, height=8)
    assert small.spheres[0].material.albedo.pixels.shape == (32, 64, 3)
    assert small.camera.up == (0.0, 0.0, 1.0)  # Mitsuba's sphere has its poles on z


@pytest.mark.parametrize("kind", ["icosphere", "terrain"])
@pytest.mark.parametrize("n", [1000, 10_000, 100_000])
def test_procedural_mesh_triangle_count(kind, n):
    sc = generators.make("procedural_mesh", n_triangles=n, kind=kind, width=8, height=8)
    got = sc.meta["n_triangles"]
    assert got == sc.meshes[0].num_triangles
    assert abs(got - n) <= 0.25 * n
    assert sc.meshes[0].degenerate == 0
    assert np.ptp(sc.meshes[0].positions, axis=0).min() > 0.1  # really displaced / 3-D


def test_procedural_mesh_million_and_floor_option():
    sc = generators.make("procedural_mesh", n_triangles=1_000_000, kind="terrain", width=8, height=8)
    assert abs(sc.meta["n_triangles"] - 1e6) <= 0.25e6
    assert len(generators.make("procedural_mesh", n_triangles=500, floor=False).shapes) == 1
    assert len(generators.make("procedural_mesh", n_triangles=500, floor=True).shapes) == 2


@pytest.mark.parametrize("k", [1, 2, 5, 9])
def test_geodesic_sphere_is_closed(k):
    pos, idx = geodesic_sphere(k)
    assert len(idx) == 20 * k * k and len(pos) == 10 * k * k + 2  # Euler: V - E + F = 2
    np.testing.assert_allclose(np.linalg.norm(pos, axis=1), 1.0, atol=1e-12)
    edges = np.sort(np.concatenate([idx[:, [0, 1]], idx[:, [1, 2]], idx[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert np.all(counts == 2)  # every edge shared by exactly two triangles
    a, b, c = pos[idx[:, 0]], pos[idx[:, 1]], pos[idx[:, 2]]
    assert np.all(np.einsum("ij,ij->i", np.cross(b - a, c - a), a + b + c) > 0)  # outward


def test_mesh_file_normalised_and_up_axis():
    sc = generators.make("mesh_file", path=str(TETRA), width=16, height=16)
    lo, hi = sc.meshes[0].bounds()
    assert max(hi - lo) == pytest.approx(1.0) and lo[1] == pytest.approx(0.0)
    assert (lo[0] + hi[0]) / 2 == pytest.approx(0.0) and (lo[2] + hi[2]) / 2 == pytest.approx(0.0)
    plane = generators.make("pyvista_mesh", name="airplane", width=16, height=16)
    ext = np.ptp(plane.meshes[0].positions, axis=0)
    assert ext[1] < 0.3 * ext.max()  # the file's z is its up axis: a flat airplane after rotation
    smooth = generators.make("mesh_file", path=str(TETRA), smooth_normals=True, width=8, height=8)
    assert smooth.meshes[0].normals is not None and "smooth_normals" in smooth.requires
    for material, cls in (("phong", Phong), ("mirror", Mirror)):
        assert isinstance(generators.make("mesh_file", path=str(TETRA), material=material)
                          .meshes[0].material, cls)
    with pytest.raises(SceneError, match="vertex colours"):
        generators.make("mesh_file", path=str(TETRA), material="vertex_colors")


def test_pyvista_meshes_load_whole():
    counts = {"ant": 912, "airplane": 2452, "nut": 1046}
    for name, n in counts.items():
        sc = generators.make("pyvista_mesh", name=name, width=8, height=8)
        assert sc.meshes[0].num_triangles == n == sc.meta["n_triangles"]


# ------------------------------------------------------------------ mesh loading


def write(path: Path, text: str) -> Path:
    path.write_text(textwrap.dedent(text).lstrip())
    return path


def test_load_mesh_obj_with_uvs():
    m = io.load_mesh(TETRA)
    assert m.num_triangles == 4 and m.uvs is not None and m.uvs.shape == (len(m.positions), 2)
    # each corner keeps its own vt: the apex (0, 1, 0) has uv (0.5, 1)
    apex = np.argmax(m.positions[:, 1])
    np.testing.assert_allclose(m.uvs[apex], [0.5, 1.0])
    assert m.normals is None and m.colors is None


def test_load_mesh_obj_normals_kept(tmp_path):
    p = write(tmp_path / "n.obj", """
        v 0 0 0
        v 1 0 0
        v 0 1 0
        vn 0 0.6 0.8
        f 1//1 2//1 3//1
    """)
    m = io.load_mesh(p)
    np.testing.assert_allclose(m.normals, [[0, 0.6, 0.8]] * 3)


def test_load_mesh_ply_colours_and_pyvista_ply(tmp_path):
    p = write(tmp_path / "c.ply", """
        ply
        format ascii 1.0
        element vertex 3
        property float x
        property float y
        property float z
        property uchar red
        property uchar green
        property uchar blue
        element face 1
        property list uchar int vertex_indices
        end_header
        0 0 0 255 0 0
        1 0 0 0 255 0
        0 1 0 0 0 188
        3 0 1 2
    """)
    m = io.load_mesh(p)
    srgb188 = ((188 / 255 + 0.055) / 1.055) ** 2.4  # 8-bit colours are sRGB, decoded to linear
    np.testing.assert_allclose(m.colors, [[1, 0, 0], [0, 1, 0], [0, 0, srgb188]], atol=1e-12)
    import pyvista

    ant = pyvista.read(generators.mesh_file.pyvista_path("ant"))
    m = io.load_mesh(generators.mesh_file.pyvista_path("ant"))
    assert m.num_triangles == ant.n_cells and len(m.positions) == ant.n_points
    np.testing.assert_allclose(m.positions, np.asarray(ant.points), rtol=1e-6)


def test_load_mesh_stl_and_off(tmp_path):
    import trimesh

    tm = trimesh.creation.box()
    for ext in ("stl", "off"):
        p = tmp_path / f"box.{ext}"
        tm.export(p)
        m = io.load_mesh(p)
        assert m.num_triangles == 12
        np.testing.assert_allclose(m.bounds()[0], [-0.5] * 3)


def test_load_mesh_degenerate_kept(tmp_path):
    p = write(tmp_path / "d.obj", """
        v 0 0 0
        v 1 0 0
        v 0 1 0
        v 2 0 0
        f 1 2 3
        f 1 2 4
    """)
    m = io.load_mesh(p)
    assert m.num_triangles == 2 and m.degenerate == 1


BAD_MESHES = {
    "nan.obj": ("v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n", "positions"),
    "inf.obj": ("v 0 0 0\nv inf 0 0\nv 0 1 0\nf 1 2 3\n", "positions"),
    "range.obj": ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 5\n", "indices"),
    "empty.obj": ("", "indices"),
    "garbage.obj": ("this is not\na mesh file\n", "indices"),
    "zero.obj": ("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n", "indices"),
    "broken.ply": ("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nbroken", "file"),
    "missing.obj": (None, "file"),
}


@pytest.mark.parametrize("fname", sorted(BAD_MESHES))
def test_load_mesh_bad_files(tmp_path, fname):
    text, field = BAD_MESHES[fname]
    p = tmp_path / fname
    if text is not None:
        p.write_text(text)
    with pytest.raises(SceneError) as e:
        io.load_mesh(p)
    assert str(p) in str(e.value) and e.value.field == field, str(e.value)


# ------------------------------------------------------------------ scene files


def test_example_scene_loads():
    sc = io.load_scene(DATA / "example_scene.toml")
    assert sc.name == "example" and len(sc.shapes) == 4 and len(sc.lights) == 2
    assert set(sc.requires) >= {"meshes", "spheres", "mirror", "checker", "phong", "shadows"}
    assert io.warnings_for(sc) == []
    # the tetra's transform: scale 0.6, rotate 30 deg about y, translate (-0.9, 0.2, 0)
    raw = io.load_mesh(TETRA)
    a = math.radians(30)
    ry = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    np.testing.assert_allclose(sc.shapes[1].positions, 0.6 * raw.positions @ ry.T + [-0.9, 0.2, 0],
                               atol=1e-12)


def test_docstring_example_is_valid(tmp_path):
    """The format's documented example (scenes/io.py docstring) loads as written."""
    doc = io.__doc__
    start = doc.index('    name = "two shapes"')
    end = doc.index("Without lights")
    text = textwrap.dedent(doc[start:end])
    (tmp_path / "tetra.obj").write_text(TETRA.read_text())
    sc = io.load_scene(write(tmp_path / "doc.toml", text))
    assert len(sc.shapes) == 2 and len(sc.lights) == 2


@pytest.mark.parametrize("name", sorted(EXPECTED_FEATURES))
def test_save_load_round_trip_keeps_key(tmp_path, name):
    sc = built(name, 16)
    for ext in ("toml", "json"):
        back = io.load_scene(io.save_scene(sc, tmp_path / f"s.{ext}"))
        assert back.key == sc.key and back.requires == sc.requires


BASE = """
name = "t"
[camera]
eye = [0, 1, 4]
target = [0, 0, 0]
width = 8
height = 8
[[materials]]
name = "red"
type = "diffuse"
albedo = [0.8, 0.1, 0.1]
"""
TRI = """
[[shapes]]
type = "mesh"
positions = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]
indices = [[0, 1, 2]]
"""

# (file text, field the error must name)
BAD_SCENES = {
    "top_key": ('colour = "red"\n' + BASE + TRI, "colour"),
    "camera_key": (BASE.replace("width = 8", "fov = 30") + TRI, "camera.fov"),
    "camera_type": (BASE.replace("width = 8", 'width = "big"') + TRI, "camera.width"),
    "camera_vec": (BASE.replace("eye = [0, 1, 4]", "eye = [0, 1]") + TRI, "camera.eye"),
    "camera_value": (BASE.replace("eye = [0, 1, 4]", "eye = [0, 0, 0]") + TRI, "camera.target"),
    "material_key": (BASE.replace('albedo = [0.8', 'roughness = 1\nalbedo = [0.8') + TRI,
                     "materials[0].roughness"),
    "material_type": (BASE.replace('type = "diffuse"', 'type = "glass"') + TRI, "materials[0].type"),
    "material_value": (BASE.replace("[0.8, 0.1, 0.1]", "[0.8, -0.1, 0.1]") + TRI,
                       "materials[0].albedo"),
    "albedo_kind": (BASE.replace("[0.8, 0.1, 0.1]", '"plaid"') + TRI, "materials[0].albedo"),
    "checker_key": (BASE.replace("[0.8, 0.1, 0.1]", "{checker = {size = 3}}") + TRI,
                    "materials[0].albedo.checker.size"),
    "image_missing": (BASE.replace("[0.8, 0.1, 0.1]", '{image = "nope.png"}') + TRI,
                      "materials[0].albedo.image"),
    "material_dup": (BASE + BASE[BASE.index("[[materials]]"):] + TRI, "materials[1].name"),
    "materials_type": (BASE.replace("[[materials]]", "[materials_x]") + TRI, "materials_x"),
    "unknown_material": (BASE + TRI + 'material = "blue"\n', "shapes[0].material"),
    "shape_key": (BASE + TRI + "radius = 1\n", "shapes[0].radius"),
    "shape_type": (BASE + TRI.replace('"mesh"', '"cone"'), "shapes[0].type"),
    "no_shapes": (BASE, "shapes"),
    "nan_vertex": (BASE + TRI.replace("[1, 0, 0]", "[nan, 0, 0]"), "shapes[0].positions"),
    "inf_vertex": (BASE + TRI.replace("[1, 0, 0]", "[1, inf, 0]"), "shapes[0].positions"),
    "index_range": (BASE + TRI.replace("[[0, 1, 2]]", "[[0, 1, 3]]"), "shapes[0].indices"),
    "index_float": (BASE + TRI.replace("[[0, 1, 2]]", "[[0, 1, 1.5]]"), "shapes[0].indices"),
    "empty_mesh": (BASE + TRI.replace("[[0, 0, 0], [1, 0, 0], [0, 1, 0]]", "[]"),
                   "shapes[0].positions"),
    "zero_area": (BASE + TRI.replace("[0, 1, 0]]", "[2, 0, 0]]"), "shapes[0].indices"),
    "vertex_type": (BASE + TRI.replace("[1, 0, 0]", '[1, "a", 0]'), "shapes[0].positions"),
    "uv_rows": (BASE + TRI + "uvs = [[0, 0], [1, 0]]\n", "shapes[0].uvs"),
    "both_sources": (BASE + TRI + 'file = "tetra.obj"\n', "shapes[0].file"),
    "mesh_missing": (BASE + '[[shapes]]\ntype = "mesh"\nfile = "nope.obj"\n', "shapes[0].file"),
    "mesh_bad": (BASE + '[[shapes]]\ntype = "mesh"\nfile = "bad.obj"\n', "shapes[0].file"),
    "transform_key": (BASE + TRI + "transform = {shear = 1}\n", "shapes[0].transform.shear"),
    "transform_scale": (BASE + TRI + "transform = {scale = 0}\n", "shapes[0].transform.scale"),
    "sphere_radius": (BASE + '[[shapes]]\ntype = "sphere"\nradius = -1\n', "shapes[0].radius"),
    "sphere_type": (BASE + '[[shapes]]\ntype = "sphere"\nradius = "x"\n', "shapes[0].radius"),
    "sphere_center": (BASE + '[[shapes]]\ntype = "sphere"\ncenter = [0, 0]\n', "shapes[0].center"),
    "light_key": (BASE + TRI + '[[lights]]\ntype = "point"\npower = 3\n', "lights[0].power"),
    "light_type": (BASE + TRI + '[[lights]]\ntype = "area"\n', "lights[0].type"),
    "light_value": (BASE + TRI + '[[lights]]\ntype = "directional"\ndirection = [0, 0, 0]\n',
                    "lights[0].direction"),
    "light_negative": (BASE + TRI + '[[lights]]\ntype = "point"\nintensity = [1, -1, 1]\n',
                       "lights[0].intensity"),
    "name_type": (BASE.replace('name = "t"', "name = 5") + TRI, "name"),
    "syntax": (BASE + TRI + "[[shapes\n", "file"),
}


@pytest.mark.parametrize("case", sorted(BAD_SCENES))
def test_bad_scene_file_names_file_and_field(tmp_path, case):
    text, field = BAD_SCENES[case]
    (tmp_path / "tetra.obj").write_text(TETRA.read_text())
    (tmp_path / "bad.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n")
    good = tmp_path / "good.toml"
    good.write_text(BASE + TRI)
    io.load_scene(good)  # the base is valid: the error below is the one edit's
    p = tmp_path / "scene.toml"
    p.write_text(text)
    with pytest.raises(SceneError) as e:
        io.load_scene(p)
    msg = str(e.value)
    assert e.value.source == str(p) and msg.startswith(f"{p}: [{field}]"), msg


def test_unknown_key_lists_valid_keys(tmp_path):
    p = write(tmp_path / "s.toml", BASE.replace("width = 8", "fov = 30") + TRI)
    with pytest.raises(SceneError) as e:
        io.load_scene(p)
    assert "fov_y" in str(e.value) and "eye" in str(e.value)


def test_json_scene_and_errors(tmp_path):
    import tomllib

    d = tomllib.loads(BASE + TRI)
    d["shapes"][0]["material"] = "red"
    p = tmp_path / "s.json"
    p.write_text(json.dumps(d))
    sc = io.load_scene(p)
    assert sc.shapes[0].material.albedo == (0.8, 0.1, 0.1)
    d["lights"] = [{"type": "point", "position": [0, 1, 0], "intensity": "bright"}]
    p.write_text(json.dumps(d))
    with pytest.raises(SceneError) as e:
        io.load_scene(p)
    assert str(e.value).startswith(f"{p}: [lights[0].intensity]")
    p.write_text("{not json")
    with pytest.raises(SceneError, match=r"\[file\]"):
        io.load_scene(p)
    with pytest.raises(SceneError, match="not found"):
        io.load_scene(tmp_path / "absent.toml")
    q = tmp_path / "s.yaml"
    q.write_text("x")
    with pytest.raises(SceneError, match="unknown scene file type"):
        io.load_scene(q)


def test_degenerate_triangles_kept_and_reported(tmp_path):
    p = write(tmp_path / "s.toml", BASE + """
        [[shapes]]
        type = "mesh"
        name = "sliver"
        positions = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0]]
        indices = [[0, 1, 2], [0, 1, 3]]
    """)
    sc = io.load_scene(p)
    assert sc.shapes[0].num_triangles == 2 and sc.shapes[0].degenerate == 1
    w = io.warnings_for(sc)
    assert len(w) == 1 and str(p) in w[0] and "1 of 2" in w[0] and "sliver" in w[0]


def test_scene_file_textures(tmp_path):
    from PIL import Image

    Image.fromarray(np.full((4, 8, 3), 128, np.uint8)).save(tmp_path / "t.png")
    p = write(tmp_path / "s.toml", BASE.replace("[0.8, 0.1, 0.1]", '{image = "t.png"}') + TRI
              + 'material = "red"\nuvs = [[0, 0], [1, 0], [0, 1]]\n')
    tex = io.load_scene(p).shapes[0].material.albedo
    assert isinstance(tex, ImageTexture) and tex.pixels.shape == (4, 8, 3)
    assert tex.pixels[0, 0, 0] == pytest.approx(((128 / 255 + 0.055) / 1.055) ** 2.4, rel=1e-6)
    p = write(tmp_path / "v.toml", BASE.replace("[0.8, 0.1, 0.1]", '"vertex_colors"') + TRI
              + 'material = "red"\ncolors = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n')
    assert isinstance(io.load_scene(p).shapes[0].material.albedo, VertexColors)


# ------------------------------------------------------------------ suites


def test_list_suites():
    names = list_suites()
    assert "smoke" in names and "standard" in names
    assert "stability" not in names  # the stability grids are not a run suite


def test_smoke_suite_is_small_and_covers():
    s = load_suite("smoke")
    assert isinstance(s, Suite) and s.name == "smoke" and all(isinstance(x, SuiteScene) for x in s.scenes)
    assert 4 <= len(s.scenes) <= 6
    for x in s.scenes:
        assert 32 <= x.scene.camera.width <= 64 and 32 <= x.scene.camera.height <= 64
        assert x.scene.num_triangles <= 100
    assert sum(x.scene.camera.width * x.scene.camera.height for x in s.scenes) <= 6 * 64 * 64
    features = set().union(*(x.scene.requires for x in s.scenes))
    assert {"meshes", "spheres", "mirror", "checker", "vertex_colors", "shadows"} <= features
    assert any(x.scene.meshes and x.scene.spheres for x in s.scenes)
    assert s.timing == {"warmup": 1, "repeats": 3, "timeout_s": 120}
    assert s.reference["hi_spp"] == 0 and s.reference["path_spp"] == 0
    files = [x for x in s.scenes if x.file]
    assert files and files[0].generator is None and Path(files[0].file).is_file()


def test_standard_suite():
    s = load_suite("standard")
    names = [x.scene.name for x in s.scenes]
    assert len(names) == len(set(names)) and 15 <= len(names) <= 30
    assert set(generators.GENERATORS) <= {x.generator for x in s.scenes}
    for x in s.scenes:
        assert 128 <= x.scene.camera.width <= 512
        if x.generator:
            assert x.params == x.scene.meta["params"]
        if x.generator == "pyvista_mesh":
            assert x.scene.camera.width == x.scene.camera.height == 512
    ico = sorted(x.params["n_triangles"] for x in s.scenes
                 if x.generator == "procedural_mesh" and x.params["kind"] == "icosphere")
    assert ico == [1000, 10000, 100000]
    res = sorted(x.scene.camera.width for x in s.scenes if x.generator == "box_room")
    assert res == [128, 256, 512]
    rt, ra = s.renderers["warp_raytracer"], s.renderers["warp_rasterizer"]
    assert {} in rt and {"spp": 4} in rt and {"precision": "float64"} in rt
    assert {"intersector": "moller_trumbore"} in rt and not any(c.get("accel") == "none" for c in rt)
    assert {"shadows": "shadow_map", "shadow_map_size": 256} in ra and {"interpolation": "affine"} in ra
    assert {c.get("tessellation") for c in ra} >= {2, 4, 6}
    assert s.renderers["mitsuba_reference"] == ()  # run = false: the reference is not a contender
    assert set(s.reference["path_scenes"]) <= set(names)
    pixels = sum(x.scene.camera.width * x.scene.camera.height for x in s.scenes)
    assert pixels <= 2.5e6  # keep the standard run modest


def suite_file(tmp_path, text: str) -> Path:
    return write(tmp_path / "suite.toml", text)


def test_suite_grids_and_sweeps(tmp_path):
    p = suite_file(tmp_path, """
        name = "g"
        [[scene]]
        generator = "spheres_checker"
        name = "sp"
        params = { width = 16, height = 16 }
        grid = { n_spheres = [2, 3], seed = [0, 1] }
        [[scene]]
        generator = "box_room"
        grid = { resolution = [8, 12] }
        [[scene]]
        file = "example_scene.toml"
        [renderers.warp_raytracer]
        sweep = [ {}, { spp = 4 } ]
        grid = { spp = [1, 4], precision = ["float32", "float64"] }
        [renderers.other]
        grid = { threads = [1, 2] }
    """)
    (tmp_path / "example_scene.toml").write_text((DATA / "example_scene.toml").read_text())
    (tmp_path / "tetra.obj").write_text(TETRA.read_text())
    s = load_suite(p)
    names = [x.scene.name for x in s.scenes]
    assert names == ["sp-n_spheres2-seed0", "sp-n_spheres2-seed1", "sp-n_spheres3-seed0",
                     "sp-n_spheres3-seed1", "box_room-res8", "box_room-res12", "example"]
    assert len(s.scenes[3].scene.spheres) == 3 and s.scenes[3].params["seed"] == 1
    assert len({x.scene.key for x in s.scenes}) == 7
    assert s.scenes[5].scene.camera.width == s.scenes[5].scene.camera.height == 12
    assert s.scenes[6].params == {} and s.scenes[6].generator is None
    assert s.scenes[6].file == str((tmp_path / "example_scene.toml").resolve())
    assert s.scenes[6].scene.key == io.load_scene(s.scenes[6].file).key  # what the harness rebuilds
    rt = s.renderers["warp_raytracer"]
    assert rt == ({}, {"spp": 4}, {"spp": 1, "precision": "float32"}, {"spp": 1, "precision": "float64"},
                  {"spp": 4, "precision": "float32"}, {"spp": 4, "precision": "float64"})
    assert s.renderers["other"] == ({"threads": 1}, {"threads": 2})
    # a suite holds what its file says; the defaults live with their owners (TimingSettings,
    # the reference provider) and the plan fills them in
    assert s.timing == {} and s.reference == {"path_scenes": []}
    from rastray.harness.plan import build_plan
    from rastray.harness.timing import TimingSettings

    plan = build_plan(s, ["warp_raytracer"])
    assert plan.timing == TimingSettings().as_dict() and plan.reference["max_depth"] is None


BAD_SUITES = {
    "top_key": ('scenes = 1\n[[scene]]\ngenerator = "box_room"\n', "scenes"),
    "scene_key": ('[[scene]]\ngenerator = "box_room"\nsize = 3\n', "scene[0].size"),
    "no_scene": ('name = "x"\n', "scene"),
    "both": ('[[scene]]\ngenerator = "box_room"\nfile = "a.toml"\n', "scene[0].generator"),
    "generator": ('[[scene]]\ngenerator = "teapot"\n', "scene[0].generator"),
    "param": ('[[scene]]\ngenerator = "box_room"\nparams = { colour = 1 }\n', "scene[0].params"),
    "grid": ('[[scene]]\ngenerator = "box_room"\ngrid = { width = 8 }\n', "scene[0].grid.width"),
    "file": ('[[scene]]\nfile = "nope.toml"\n', "scene[0].file"),
    "file_param": ('[[scene]]\nfile = "nope.toml"\nparams = { width = 8 }\n', "scene[0].params"),
    "duplicate": ('[[scene]]\ngenerator = "box_room"\n[[scene]]\ngenerator = "box_room"\n', "scene"),
    "timing_key": ('[timing]\nwarm = 1\n[[scene]]\ngenerator = "box_room"\n', "timing.warm"),
    "timing_value": ('[timing]\nrepeats = "5"\n[[scene]]\ngenerator = "box_room"\n', "timing.repeats"),
    "reference_key": ('[reference]\nspp = 4\n[[scene]]\ngenerator = "box_room"\n', "reference.spp"),
    "hi_spp": ('[reference]\nhi_spp = 8\n[[scene]]\ngenerator = "box_room"\n', "reference.hi_spp"),
    "path_scenes": ('[reference]\npath_scenes = ["room"]\n[[scene]]\ngenerator = "box_room"\n',
                    "reference.path_scenes"),
    "renderer_key": ('[[scene]]\ngenerator = "box_room"\n[renderers.r]\nsweeps = [{}]\n',
                     "renderers.r.sweeps"),
    "sweep_type": ('[[scene]]\ngenerator = "box_room"\n[renderers.r]\nsweep = [1]\n',
                   "renderers.r.sweep"),
}


@pytest.mark.parametrize("case", sorted(BAD_SUITES))
def test_bad_suite_names_file_and_key(tmp_path, case):
    text, field = BAD_SUITES[case]
    p = tmp_path / "suite.toml"
    p.write_text(text)
    with pytest.raises(SceneError) as e:
        load_suite(p)
    assert str(e.value).startswith(f"{p}: [{field}]"), str(e.value)


def test_unknown_suite_name():
    with pytest.raises(SceneError) as e:
        load_suite("no_such_suite")
    assert "no_such_suite" in str(e.value) and "smoke" in str(e.value)


@pytest.mark.parametrize("name", sorted(EXPECTED_FEATURES))
def test_brute_force_agrees_with_mitsuba_visibility(mitsuba_env, name):
    """Cross-check of the scenes (as Mitsuba builds them) and of this file's ray caster: the
    shape hit by each primary ray agrees with Mitsuba's ray_intersect."""
    from rastray.impls.mitsuba_reference.reference import render_reference

    sc = built(name, 24)
    pid = render_reference(sc, "visibility").frame.prim_id.reshape(-1)
    offs = np.array(sc.prim_offsets + (sc.num_prims,))
    shape_of = np.where(pid >= 0, np.searchsorted(offs, pid, side="right") - 1, -1)
    _, closest = cast(sc)
    assert np.mean(closest >= 0) > 0.15
    assert np.count_nonzero(shape_of != closest) <= 1  # at most one pixel on a silhouette edge


@pytest.mark.parametrize("suite", ["smoke", "standard"])
def test_suite_scenes_rebuild_from_their_spec(suite):
    """The harness stores (generator, params) or file and rebuilds the scene in a worker: the
    rebuilt scene must have the same key."""
    for x in load_suite(suite).scenes:
        again = (generators.make(x.generator, **json.loads(json.dumps(x.params))) if x.generator
                 else io.load_scene(x.file))
        assert again.key == x.scene.key, x.scene.name


# ------------------------------------------------------------------ loader gaps (issue 10.5)

_JSON_BASE = {"camera": {"width": 8, "height": 8, "eye": [0, 1, 4], "target": [0, 0, 0]},
              "materials": [{"name": "p", "type": "phong"}],
              "shapes": [{"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": "p"},
                         {"type": "mesh", "positions": [[0, 0, 0], [1, 0, 0], [0, 1, 0]],
                          "indices": [[0, 1, 2]]}],
              "lights": [{"type": "point", "position": [2, 4, 3], "intensity": [20, 20, 20]}]}
HUGE_INT = 10 ** 400  # JSON integers are unbounded; float(HUGE_INT) is an OverflowError

# (path in the scene dict, value, field the error must name): each failed before with
# OverflowError, IndexError (BVH), a math domain error, or was accepted
OVERFLOW_CASES = {
    "fov_int": (("camera", "fov_y"), HUGE_INT, "camera.fov_y"),
    "radius_int": (("shapes", 0, "radius"), HUGE_INT, "shapes[0].radius"),
    "center_int": (("shapes", 0, "center"), [HUGE_INT, 0, 0], "shapes[0].center"),
    "rotate_int": (("shapes", 1, "transform"), {"rotate": [HUGE_INT, 0, 0]}, "shapes[1].transform.rotate"),
    "scale_1e308": (("shapes", 1, "transform"), {"scale": 1e308}, "shapes[1].transform.scale"),
    "positions_1e308": (("shapes", 1, "positions"), [[0, 0, 0], [1e308, 0, 0], [0, 1e308, 0]],
                        "shapes[1].positions"),
    "index_int": (("shapes", 1, "indices"), [[0, 1, HUGE_INT]], "shapes[1].indices"),
    "eye_1e308": (("camera", "eye"), [0, 0, 1e308], "camera.eye"),
    "radius_1e308": (("shapes", 0, "radius"), 1e308, "shapes[0].radius"),
    "intensity_1e308": (("lights", 0, "intensity"), [1e308] * 3, "lights[0].intensity"),
    "far_1e308": (("camera", "far"), 1e308, "camera.far"),
    "exponent_1e308": (("materials", 0, "exponent"), 1e308, "materials[0].exponent"),
    "width_int": (("camera", "width"), HUGE_INT, "camera.width"),
}


def _json_scene(tmp_path, path=(), value=None, name="s.json"):
    import copy

    d = copy.deepcopy(_JSON_BASE)
    if path:
        node = d
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = value
    p = tmp_path / name
    p.write_text(json.dumps(d))
    return p


@pytest.mark.parametrize("case", sorted(OVERFLOW_CASES))
def test_huge_numbers_are_scene_errors_naming_file_and_field(tmp_path, case):
    path, value, field = OVERFLOW_CASES[case]
    io.load_scene(_json_scene(tmp_path, name="good.json"))  # the base is valid
    p = _json_scene(tmp_path, path, value)
    with pytest.raises(SceneError) as e:
        io.load_scene(p)
    msg = str(e.value)
    assert msg.startswith(f"{p}: [{field}]"), msg
    assert len(msg) < 300  # a 401-digit integer is not printed whole


def test_magnitude_limit_is_inclusive_and_scenes_at_it_work(tmp_path):
    from rastray.scenes._arrays import MAX_MAGNITUDE

    sc = io.load_scene(_json_scene(tmp_path, ("shapes", 0, "center"), [MAX_MAGNITUDE, 0, 0]))
    assert sc.shapes[0].center[0] == MAX_MAGNITUDE
    lo, hi = sc.bounds()
    assert np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and sc.key
    with pytest.raises(SceneError, match="exceeds"):
        Sphere(center=(np.nextafter(MAX_MAGNITUDE, np.inf), 0, 0), radius=1)


def test_zero_up_is_named_zero_not_parallel(tmp_path):
    p = _json_scene(tmp_path, ("camera", "up"), [0, 0, 0])
    with pytest.raises(SceneError) as e:
        io.load_scene(p)
    assert str(e.value).startswith(f"{p}: [camera.up] up is zero"), str(e.value)
    p = _json_scene(tmp_path, ("camera", "up"), [0, 2, 8])  # along eye -> target
    with pytest.raises(SceneError, match="parallel"):
        io.load_scene(p)


def test_image_too_large_for_memory_is_refused_with_the_number(tmp_path):
    from rastray.scenes import Camera
    from rastray.scenes.camera import MAX_FRAME_PIXELS

    d = {"width": 16384, "height": 16384}
    p = _json_scene(tmp_path, ("camera",), {**_JSON_BASE["camera"], **d})
    with pytest.raises(SceneError) as e:
        io.load_scene(p)
    msg = str(e.value)
    assert msg.startswith(f"{p}: [camera.width] 16384x16384 needs about 8.0 GiB"), msg
    assert "limit is 2 GiB" in msg
    assert Camera(width=8192, height=8192).width * 8192 == MAX_FRAME_PIXELS  # at the limit: ok
    with pytest.raises(SceneError, match="GiB"):
        Camera(width=8192, height=8193)


def test_description_is_kept_saved_and_not_in_the_key(tmp_path):
    p = write(tmp_path / "d.toml", 'description = "two shapes, one light"\n' + BASE + TRI)
    sc = io.load_scene(p)
    assert sc.description == "two shapes, one light"
    assert sc.key == io.load_scene(write(tmp_path / "n.toml", BASE + TRI)).key
    back = io.load_scene(io.save_scene(sc, tmp_path / "back.toml"))
    assert back.description == sc.description and back.key == sc.key


OBJ4 = ("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0 0\nv 2 1 0\n"
        "v 0 0 1\nv 0 0 2\nv 0 0 3\nv 1 0 3\nv 1 1 3\nv 0 1 3\n"
        "f 1 2 3\nf 1 3 4\nf 2 5 6\nf 12 11 10\n")


def test_truncated_obj_never_drops_faces_silently(tmp_path):
    # the file: cut inside the second face ("f 1 "); trimesh loaded 1 of 4 faces
    p = tmp_path / "cut.obj"
    p.write_text(OBJ4[:OBJ4.index("f 1 3 4") + 4])
    with pytest.raises(SceneError) as e:
        io.load_mesh(p)
    assert str(p) in str(e.value) and "truncated" in str(e.value) and e.value.field == "indices"
    # every cut inside a line: an error naming the file, or every complete face it still holds
    checked = 0
    for n in range(1, len(OBJ4)):
        if OBJ4[n - 1] == "\n" or OBJ4[n] == "\n":
            continue  # a cut at a line break leaves a valid, shorter file
        text = OBJ4[:n]
        p.write_text(text)
        faces = sum(1 for ln in text.splitlines() if ln.startswith("f ") and len(ln.split()) >= 4)
        try:
            m = io.load_mesh(p)
        except SceneError as exc:
            assert str(p) in str(exc)
            continue
        assert m.num_triangles == faces, (text, m.num_triangles)
        checked += 1
    assert checked >= 1  # "f 12 11 1" (a cut inside the last index) loads: not all errors


@pytest.mark.parametrize("text,field", [
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/5 3/1\n", "uvs"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//9 3//1\n", "normals"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/0 2/1 3/1\n", "uvs"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -4\n", "indices"),
    ("v 0 0 0\nv 1 0\nv 0 1 0\nf 1 2 3\n", "positions"),
    ("v 0 0 0\nv 1 0 x\nv 0 1 0\nf 1 2 3\n", "positions"),
])
def test_obj_references_out_of_range_are_errors(tmp_path, text, field):
    p = tmp_path / "r.obj"
    p.write_text(text)
    with pytest.raises(SceneError) as e:
        io.load_mesh(p)
    assert str(e.value).startswith(f"{p}: [{field}] line "), str(e.value)


def test_obj_negative_references_and_mixed_corners(tmp_path):
    p = write(tmp_path / "neg.obj", """
        v 0 0 0
        v 1 0 0
        v 0 1 0
        vt 0 0
        vt 1 0
        vt 0 1
        f -3/-3 -2/-2 -1/-1
    """)
    m = io.load_mesh(p)
    np.testing.assert_allclose(m.uvs, [[0, 0], [1, 0], [0, 1]])
    assert m.indices.tolist() == [[0, 1, 2]]


def _inside_polygon(pt, poly) -> bool:
    """Even-odd rule, brute force (written here, not the loader's code)."""
    x, y = pt
    inside = False
    for (x0, y0), (x1, y1) in zip(poly, np.roll(poly, -1, axis=0)):
        if (y0 > y) != (y1 > y) and x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
            inside = not inside
    return inside


CONCAVE = {
    "arrow": [(0, 0), (2, 0), (2, 2), (1, 0.5), (0, 2)],
    "L": [(2, 0), (2, 1), (1, 1), (1, 2), (0, 2), (0, 0)],  # a fan from (0, 0) would be right
    "star": [(np.cos(a) * r, np.sin(a) * r) for a, r in
             zip(np.linspace(0, 2 * np.pi, 10, endpoint=False), [2, 0.8] * 5)],
    "comb": [(0, 0), (5, 0), (5, 3), (4, 3), (4, 1), (3, 1), (3, 3), (2, 3), (2, 1), (1, 1),
             (1, 3), (0, 3)],
}


@pytest.mark.parametrize("name", sorted(CONCAVE))
def test_concave_obj_polygons_cover_exactly_their_outline(tmp_path, name):
    poly2 = np.asarray(CONCAVE[name], dtype=np.float64)
    # in a tilted plane, so the triangulation must work in the polygon's own plane
    rot = np.linalg.qr(np.array([[0.3, 1.2, -0.4], [0.9, -0.2, 0.5], [0.1, 0.4, 1.1]]))[0]
    pts3 = np.c_[poly2, np.zeros(len(poly2))] @ rot.T + (1.0, 2.0, 3.0)
    p = tmp_path / f"{name}.obj"
    p.write_text("".join(f"v {float(x)!r} {float(y)!r} {float(z)!r}\n" for x, y, z in pts3)
                 + "f " + " ".join(str(i + 1) for i in range(len(pts3))) + "\n")
    m = io.load_mesh(p)
    assert m.num_triangles == len(poly2) - 2
    # back to the polygon's plane: every triangle keeps the polygon's winding
    flat = (m.positions - (1.0, 2.0, 3.0)) @ rot
    assert np.abs(flat[:, 2]).max() < 1e-9
    tri2 = flat[m.indices][:, :, :2]
    e1, e2 = tri2[:, 1] - tri2[:, 0], tri2[:, 2] - tri2[:, 0]
    assert (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] > 0).all()
    # brute force on a grid: inside the outline <=> inside exactly one triangle
    lo, hi = poly2.min(axis=0), poly2.max(axis=0)
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], 41)[1:-1] + 1e-3, np.linspace(lo[1], hi[1], 41)[1:-1] + 2e-3)
    wrong = 0
    for q in np.c_[gx.ravel(), gy.ravel()]:
        d = tri2 - q
        c = [d[:, k, 0] * d[:, (k + 1) % 3, 1] - d[:, k, 1] * d[:, (k + 1) % 3, 0] for k in range(3)]
        hits = int(np.count_nonzero((c[0] > 0) & (c[1] > 0) & (c[2] > 0)))
        wrong += hits != int(_inside_polygon(q, poly2))
    assert wrong == 0
    # the fan the loader used before covers points outside the outline (the test can fail)
    fan = np.array([[0, i, i + 1] for i in range(1, len(poly2) - 1)])
    def area2(a, b, c):
        (ux, uy), (vx, vy) = poly2[b] - poly2[a], poly2[c] - poly2[a]
        return abs(ux * vy - uy * vx) / 2

    fan_area = sum(area2(a, b, c) for a, b, c in fan)
    x, y = poly2[:, 0], poly2[:, 1]
    area = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    assert fan_area > area * 1.01


def test_ply_face_colours_are_read_flat_per_face(tmp_path):
    p = write(tmp_path / "fc.ply", """
        ply
        format ascii 1.0
        element vertex 4
        property float x
        property float y
        property float z
        element face 2
        property list uchar int vertex_indices
        property uchar red
        property uchar green
        property uchar blue
        end_header
        0 0 0
        1 0 0
        0 1 0
        1 1 0
        3 0 1 2 255 0 0
        3 1 3 2 0 188 0
    """)
    m = io.load_mesh(p)
    assert m.colors is not None and m.num_triangles == 2
    srgb188 = ((188 / 255 + 0.055) / 1.055) ** 2.4
    corner_colours = m.colors[m.indices]  # (2 faces, 3 corners, rgb)
    np.testing.assert_allclose(corner_colours[0], [[1, 0, 0]] * 3, atol=1e-12)
    np.testing.assert_allclose(corner_colours[1], [[0, srgb188, 0]] * 3, atol=1e-12)
    np.testing.assert_allclose(m.positions[m.indices[1]], [[1, 0, 0], [1, 1, 0], [0, 1, 0]])
    sc = generators.make("mesh_file", path=str(p), material="vertex_colors", width=8, height=8)
    assert "vertex_colors" in sc.requires


def test_obj_reader_agrees_with_trimesh_on_valid_files(tmp_path):
    """On a valid triangle file the strict reader gives trimesh's triangles, uvs and normals
    corner for corner (the vertex order may differ), in each corner form."""
    import trimesh

    tm = trimesh.creation.icosphere(subdivisions=2)
    rng = np.random.default_rng(3)
    uv, nrm = rng.random((len(tm.vertices), 2)), tm.vertex_normals
    # vt / vn numbered in reverse, so a reader mixing up the columns fails
    rev = len(tm.vertices) - np.arange(len(tm.vertices))
    forms = {"v": "{v}", "vt": "{v}/{t}", "vtn": "{v}/{t}/{n}", "vn": "{v}//{n}"}
    for name, form in forms.items():
        lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in tm.vertices.tolist()]
        lines += [f"vt {u!r} {w!r}" for u, w in uv[::-1].tolist()]
        lines += [f"vn {x!r} {y!r} {z!r}" for x, y, z in nrm[::-1].tolist()]
        lines += ["f " + " ".join(form.format(v=i + 1, t=rev[i], n=rev[i]) for i in f)
                  for f in tm.faces.tolist()]
        p = tmp_path / f"{name}.obj"
        p.write_text("\n".join(lines) + "\n")
        m = io.load_mesh(p)
        np.testing.assert_allclose(m.positions[m.indices], tm.vertices[tm.faces], atol=1e-12)
        if "t" in name:
            np.testing.assert_allclose(m.uvs[m.indices], uv[tm.faces], atol=1e-12)
        else:
            assert m.uvs is None
        if "n" in name[1:]:
            np.testing.assert_allclose(m.normals[m.indices], nrm[tm.faces], atol=1e-9)
        else:
            assert m.normals is None
    assert len(tm.faces) == 320


def test_obj_quads_split_inside_the_quad(tmp_path):
    # a convex quad and a dart (reflex corner 3): the diagonal used lies inside each
    p = write(tmp_path / "q.obj", """
        v 0 0 0
        v 2 0 0
        v 2 2 0
        v 0 2 0
        v 10 0 0
        v 12 1 0
        v 10 2 0
        v 10.5 1 0
        f 1 2 3 4
        f 5 6 7 8
    """)
    m = io.load_mesh(p)
    assert m.num_triangles == 4
    area = m.triangle_areas()
    assert area[:2].sum() == pytest.approx(4.0) and area[2:].sum() == pytest.approx(1.5)
    assert (m.face_normals()[:, 2] > 0.99).all()  # the file's winding (+z) kept


def test_suite_can_turn_a_renderer_off(tmp_path):
    """``run = false`` leaves a registered renderer out of the suite's plan, unless --impl names
    it; with a sweep it is refused, naming the field."""
    from rastray.harness.plan import build_plan
    from rastray.scenes.errors import SceneError
    from rastray.scenes.suite import load_suite

    p = tmp_path / "s.toml"
    p.write_text('name = "s"\n[[scene]]\ngenerator = "phong_spheres"\nparams = { width = 16, height = 16 }\n'
                 '[renderers.mitsuba_reference]\nrun = false\n')
    plan = build_plan(load_suite(str(p)))
    impls = {c.impl for c in plan.cells}
    assert "mitsuba_reference" not in impls and {"warp_raytracer", "warp_rasterizer"} <= impls
    named = build_plan(load_suite(str(p)), impls=["mitsuba_reference"])
    assert {c.impl for c in named.cells} == {"mitsuba_reference"} and len(named.cells) == 1
    assert "mitsuba_reference" not in {c.impl for c in build_plan(load_suite("standard")).cells}
    p.write_text('name = "s"\n[[scene]]\ngenerator = "phong_spheres"\n'
                 '[renderers.mitsuba_reference]\nrun = false\nsweep = [ {} ]\n')
    with pytest.raises(SceneError, match=r"renderers\.mitsuba_reference\.run"):
        load_suite(str(p))
    p.write_text('name = "s"\n[[scene]]\ngenerator = "phong_spheres"\n[renderers.warp_raytracer]\nrun = "no"\n')
    with pytest.raises(SceneError, match=r"renderers\.warp_raytracer\.run"):
        load_suite(str(p))
