"""Scene -> Mitsuba scene, built from dicts and arrays (no files).

=================  ===========================================================================
ours               Mitsuba
=================  ===========================================================================
Camera             ``perspective``, ``fov_axis='y'``, ``look_at(eye, target, up)``, ``hdrfilm``
                   with a ``box`` filter; near/far are set from the scene bounds (not ours)
Mesh               ``mi.Mesh`` from arrays: vertex_positions, faces, vertex_normals,
                   vertex_texcoords; colours as the ``vertex_color`` attribute
Sphere             analytic ``sphere`` (center, radius): its uv is scenes/sphere.py's
Diffuse            ``twosided(diffuse)``
Phong              ``twosided(rastray_phong)`` (phong.py, Python BSDF)
Mirror             ``twosided(conductor, material='none', specular_reflectance=tint)``
constant colour    ``rgb``
Checker            ``checkerboard`` (color0, color1, to_uv = scale)
ImageTexture       ``bitmap`` from our linear texels: raw, bilinear, repeat
VertexColors       ``mesh_attribute`` ``vertex_color``
PointLight         ``point`` (intensity)
DirectionalLight   ``directional`` (direction, irradiance)
=================  ===========================================================================

Every conversion is checked against the scene model's conventions in tests/test_reference.py.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rastray.scenes import (Checker, Diffuse, DirectionalLight, ImageTexture, Mesh, Mirror, Phong,
                    PointLight, Sphere, VertexColors)

from . import _mi


@dataclass
class Built:
    """A Mitsuba scene and what maps its answers back to ours."""

    mi_scene: object
    sensor: object
    shape_ids: np.ndarray       # registry id of each of our shapes (Mitsuba ShapePtr as UInt32)
    prim_offsets: np.ndarray    # Scene.prim_offsets, int64
    eye: np.ndarray             # float64 (3,)
    forward: np.ndarray         # float64 (3,)
    near: float = 0.0           # where primary rays start (distance along forward)
    build_s: float = 0.0


def _rgb(c) -> dict:
    v = [float(x) for x in c]
    if max(v) <= 1.0:
        return {"type": "rgb", "value": v}
    # Mitsuba refuses reflectances above 1; the scene model allows them (non-physical)
    return {"type": "srgb", "color": v, "unbounded": True}


def texture_dict(tex) -> dict:
    mi, _ = _mi.load()
    if isinstance(tex, tuple):
        return _rgb(tex)
    if isinstance(tex, Checker):
        return {"type": "checkerboard", "color0": _rgb(tex.color0), "color1": _rgb(tex.color1),
                "to_uv": mi.ScalarTransform3f().scale([tex.scale, tex.scale])}
    if isinstance(tex, ImageTexture):
        return {"type": "bitmap", "data": mi.TensorXf(np.ascontiguousarray(tex.pixels)),
                "raw": True, "filter_type": "bilinear", "wrap_mode": "repeat"}
    if isinstance(tex, VertexColors):
        return {"type": "mesh_attribute", "name": "vertex_color"}
    raise TypeError(f"unknown texture {type(tex).__name__}")


def bsdf_dict(material) -> dict:
    from .phong import NAME
    if isinstance(material, Diffuse):
        inner = {"type": "diffuse", "reflectance": texture_dict(material.albedo)}
    elif isinstance(material, Phong):
        inner = {"type": NAME, "kd": texture_dict(material.kd), "ks": _rgb(material.ks),
                 "exponent": float(material.exponent)}
    elif isinstance(material, Mirror):
        inner = {"type": "conductor", "material": "none",
                 "specular_reflectance": _rgb(material.tint)}
    else:
        raise TypeError(f"unknown material {type(material).__name__}")
    return {"type": "twosided", "bsdf": inner}


def mesh_object(mesh: Mesh, name: str):
    mi, dr = _mi.load()
    props = mi.Properties()
    props["bsdf"] = mi.load_dict(bsdf_dict(mesh.material))
    m = mi.Mesh(name, len(mesh.positions), mesh.num_triangles, props,
                mesh.normals is not None, mesh.uvs is not None)
    p = mi.traverse(m)
    # the buffer types differ between variants (mi.Float in llvm, dynamic arrays in scalar)
    fbuf, ubuf = type(p["vertex_positions"]), type(p["faces"])
    p["vertex_positions"] = fbuf(mesh.positions.astype(np.float32).ravel())
    p["faces"] = ubuf(mesh.indices.astype(np.uint32).ravel())
    if mesh.normals is not None:
        p["vertex_normals"] = fbuf(mesh.normals.astype(np.float32).ravel())
    if mesh.uvs is not None:
        p["vertex_texcoords"] = fbuf(mesh.uvs.astype(np.float32).ravel())
    p.update()
    if mesh.colors is not None:
        m.add_attribute("vertex_color", 3, fbuf(mesh.colors.astype(np.float32).ravel()))
    return m


def sphere_dict(sphere: Sphere) -> dict:
    return {"type": "sphere", "center": [float(x) for x in sphere.center],
            "radius": float(sphere.radius), "bsdf": bsdf_dict(sphere.material)}


def light_dict(light) -> dict:
    if isinstance(light, PointLight):
        return {"type": "point", "position": [float(x) for x in light.position],
                "intensity": _rgb(light.intensity)}
    if isinstance(light, DirectionalLight):
        return {"type": "directional", "direction": [float(x) for x in light.direction],
                "irradiance": _rgb(light.irradiance)}
    raise TypeError(f"unknown light {type(light).__name__}")


def clip_range(scene) -> tuple[float, float]:
    """Near/far for Mitsuba's sensor: generous around the scene (ours are for rasterizers)."""
    lo, hi = scene.bounds()
    eye = np.asarray(scene.camera.eye)
    far_pt = np.maximum(np.abs(lo - eye), np.abs(hi - eye))
    extent = float(np.linalg.norm(far_pt)) + float(np.linalg.norm(hi - lo))
    far = max(4.0 * extent, 1e-3)
    near = min(scene.camera.near, far * 1e-6)
    # Mitsuba starts camera rays on the near plane. A camera far outside the scene's box (a
    # telephoto view) gets its near plane moved up to the box, so primary rays start near the
    # geometry: float32 sphere and triangle tests lose the object otherwise (|o - c|^2 ~ 1e8
    # swallows r^2 at 1e4). No point of the box lies before it (cos of the half-diagonal fov).
    gap = float(np.linalg.norm(np.maximum(np.maximum(lo - eye, eye - hi), 0.0)))
    box = float(np.linalg.norm(hi - lo))
    if gap > 2.0 * box:
        cam = scene.camera
        t = np.tan(np.radians(cam.fov_y) / 2.0)
        cos_half_diag = 1.0 / np.sqrt(1.0 + t * t * (1.0 + (cam.width / cam.height) ** 2))
        near = max(near, (gap - box) * cos_half_diag)
    return near, far


def sensor_dict(scene) -> dict:
    mi, _ = _mi.load()
    cam = scene.camera
    near, far = clip_range(scene)
    return {"type": "perspective", "fov": float(cam.fov_y), "fov_axis": "y",
            "near_clip": near, "far_clip": far,
            "to_world": mi.ScalarTransform4f().look_at(origin=list(cam.eye), target=list(cam.target),
                                                       up=list(cam.up)),
            "sampler": {"type": "independent"},
            "film": {"type": "hdrfilm", "width": cam.width, "height": cam.height,
                     "pixel_format": "rgb", "rfilter": {"type": "box"}}}


def build(scene, *, integrator: dict | None = None) -> Built:
    """The Mitsuba scene for ``scene`` (shapes keyed ``shape_00000``... in our order)."""
    import time
    t0 = time.perf_counter()
    mi, dr = _mi.load()
    d: dict = {"type": "scene", "sensor": sensor_dict(scene)}
    if integrator is not None:
        d["integrator"] = integrator
    keys = []
    for i, s in enumerate(scene.shapes):
        key = f"shape_{i:05d}"
        keys.append(key)
        d[key] = mesh_object(s, key) if isinstance(s, Mesh) else sphere_dict(s)
    for j, li in enumerate(scene.lights):
        d[f"light_{j:05d}"] = light_dict(li)
    ms = mi.load_dict(d)
    by_id = {s.id(): s for s in ms.shapes()}
    ids = np.empty(len(keys), dtype=np.int64)
    for i, key in enumerate(keys):
        if key not in by_id:
            raise RuntimeError(f"Mitsuba lost shape {key} (has {sorted(by_id)})")
        ids[i] = _shape_registry_id(mi, dr, by_id[key])
    f, _, _ = scene.camera.basis()
    return Built(mi_scene=ms, sensor=ms.sensors()[0], shape_ids=ids,
                 prim_offsets=np.asarray(scene.prim_offsets, dtype=np.int64),
                 eye=np.asarray(scene.camera.eye, dtype=np.float64), forward=f,
                 near=clip_range(scene)[0], build_s=time.perf_counter() - t0)


def _shape_registry_id(mi, dr, shape) -> int:
    if _mi.is_vectorized():
        return int(dr.reinterpret_array(mi.UInt32, mi.ShapePtr(shape))[0])
    return id(shape)
