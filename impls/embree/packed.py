"""A scene flattened into the arrays the numpy shader reads (picklable: sent to worker processes).

All meshes are merged into one triangle soup in scene order, so a triangle's index in the soup
is its global prim id (``Scene.prim_offsets``: meshes only, spheres are unsupported here).
Per-vertex attributes are merged the same way; a mesh without an attribute gets zeros and a
per-shape flag saying so.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

DIFFUSE, PHONG, MIRROR = 0, 1, 2
TEX_CONSTANT, TEX_CHECKER, TEX_IMAGE, TEX_VERTEX_COLORS = 0, 1, 2, 3
POINT, DIRECTIONAL = 0, 1


@dataclass
class Packed:
    positions: np.ndarray        # (V, 3) float64, every mesh's vertices
    triangles: np.ndarray        # (T, 3) int64 into positions
    face_normals: np.ndarray     # (T, 3) float64 unit geometric normals (zero if degenerate)
    tri_shape: np.ndarray        # (T,) int32 shape index of each triangle
    normals: np.ndarray          # (V, 3) vertex normals (zeros where the mesh has none)
    uvs: np.ndarray              # (V, 2)
    colors: np.ndarray           # (V, 3)
    has_normals: np.ndarray      # (S,) bool
    has_uvs: np.ndarray          # (S,) bool
    material: np.ndarray         # (S,) int32: DIFFUSE | PHONG | MIRROR
    texture: np.ndarray          # (S,) int32: TEX_*
    albedo: np.ndarray           # (S, 3) constant albedo / kd
    ks: np.ndarray               # (S, 3) Phong specular
    exponent: np.ndarray         # (S,) Phong exponent
    tint: np.ndarray             # (S, 3) mirror tint
    checker: np.ndarray          # (S, 7) color0, color1, scale
    images: dict = field(default_factory=dict)   # shape index -> (H, W, 3) float32 linear texels
    light_kind: np.ndarray = None    # (L,) int32: POINT | DIRECTIONAL
    light_vec: np.ndarray = None     # (L, 3) position (point) or travel direction (directional)
    light_power: np.ndarray = None   # (L, 3) intensity (point) or irradiance (directional)
    shadows: bool = False            # the scene requires shadow rays (scenes.features)
    smooth: bool = False
    eye: np.ndarray = None           # (3,) float64, in the packed (possibly shifted) coordinates
    forward: np.ndarray = None       # (3,) float64
    shift: np.ndarray = None         # (3,) what was subtracted from every position (0 or the eye)


def pack(scene, origin: str = "world") -> Packed:
    """``origin="camera"``: every position (vertices, point lights, the eye) is shifted by -eye in
    float64 here, before anything is rounded to float32."""
    from rastray.scenes import Checker, ImageTexture, Mesh, Mirror, Phong, PointLight, VertexColors
    from rastray.scenes.material import base_texture

    meshes = [s for s in scene.shapes if isinstance(s, Mesh)]
    if len(meshes) != len(scene.shapes):
        raise ValueError("embree renders meshes only (the scene has analytic spheres)")
    ns = len(meshes)
    pos, tri, tshape, nrm, uvs, col = [], [], [], [], [], []
    has_n = np.zeros(ns, bool)
    has_uv = np.zeros(ns, bool)
    mat = np.zeros(ns, np.int32)
    tex = np.zeros(ns, np.int32)
    albedo = np.zeros((ns, 3)); ks = np.zeros((ns, 3)); expo = np.ones(ns); tint = np.zeros((ns, 3))
    checker = np.zeros((ns, 7))
    images = {}
    base = 0
    for k, m in enumerate(meshes):
        nv = len(m.positions)
        pos.append(m.positions)
        tri.append(m.indices + base)
        tshape.append(np.full(m.num_triangles, k, np.int32))
        nrm.append(m.normals if m.normals is not None else np.zeros((nv, 3)))
        uvs.append(m.uvs if m.uvs is not None else np.zeros((nv, 2)))
        col.append(m.colors if m.colors is not None else np.zeros((nv, 3)))
        has_n[k], has_uv[k] = m.normals is not None, m.uvs is not None
        base += nv
        mt = m.material
        if isinstance(mt, Mirror):
            mat[k], tint[k] = MIRROR, mt.tint
        elif isinstance(mt, Phong):
            mat[k], ks[k], expo[k] = PHONG, mt.ks, mt.exponent
        t = base_texture(mt)
        if isinstance(t, tuple):
            albedo[k] = t
        elif isinstance(t, Checker):
            tex[k] = TEX_CHECKER
            checker[k] = (*t.color0, *t.color1, t.scale)
        elif isinstance(t, ImageTexture):
            tex[k] = TEX_IMAGE
            images[k] = np.asarray(t.pixels, dtype=np.float32)
        elif isinstance(t, VertexColors):
            tex[k] = TEX_VERTEX_COLORS
    shift = np.asarray(scene.camera.eye, np.float64) if origin == "camera" else np.zeros(3)
    positions = np.concatenate(pos) - shift
    triangles = np.concatenate(tri).astype(np.int64)
    a, b, c = (positions[triangles[:, i]] for i in range(3))
    fn = np.cross(b - a, c - a)
    ln = np.linalg.norm(fn, axis=1, keepdims=True)
    fn = fn / np.where(ln == 0, 1.0, ln)
    nl = len(scene.lights)
    lk = np.zeros(nl, np.int32); lv = np.zeros((nl, 3)); lp = np.zeros((nl, 3))
    for i, li in enumerate(scene.lights):
        if isinstance(li, PointLight):
            lk[i], lv[i], lp[i] = POINT, np.asarray(li.position) - shift, li.intensity
        else:
            lk[i], lv[i], lp[i] = DIRECTIONAL, li.direction, li.irradiance
    fwd, _, _ = scene.camera.basis()
    return Packed(positions=positions, triangles=triangles, face_normals=fn,
                  tri_shape=np.concatenate(tshape), normals=np.concatenate(nrm),
                  uvs=np.concatenate(uvs), colors=np.concatenate(col), has_normals=has_n,
                  has_uvs=has_uv, material=mat, texture=tex, albedo=albedo, ks=ks, exponent=expo,
                  tint=tint, checker=checker, images=images, light_kind=lk, light_vec=lv,
                  light_power=lp, shadows="shadows" in scene.requires,
                  smooth=bool(has_n.any()),
                  eye=np.asarray(scene.camera.eye, dtype=np.float64) - shift, forward=fwd, shift=shift)
