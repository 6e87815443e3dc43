"""Scene generators of the stability sweeps (4, 5, 7, 9, 10, 11) and the clip-space quads of the
fill-rule sweep (8). Each takes the swept quantity as its first argument and returns a frozen
``Scene`` (``meta`` holds the generator name and parameters) or plain arrays."""
from __future__ import annotations

import math

import numpy as np

from ..camera import Camera
from ..errors import SceneError
from ..light import DirectionalLight, PointLight
from ..material import Diffuse, Mirror, Phong
from ..mesh import Mesh
from ..scene import Scene
from ..sphere import Sphere
from ..texture import Checker, ImageTexture
from .rays import icosphere


def _quad(corners, **kw) -> Mesh:
    return Mesh(np.asarray(corners, np.float64), np.array([[0, 1, 2], [0, 2, 3]]), **kw)


# ------------------------------------------------------------------ 4: far from the origin
def far_scene(offset: float, res: int = 32) -> Scene:
    """A tessellated sphere, an analytic sphere and a ground quad, unlit, the whole scene (camera
    included) translated by (offset, offset, offset); offset 0 is the untranslated scene."""
    pos, idx = icosphere(2)
    shapes = (
        _quad([[-2, 0, -2], [-2, 0, 2], [2, 0, 2], [2, 0, -2]], material=Diffuse((0.2, 0.6, 0.2)),
              name="ground"),
        Mesh(pos * 0.6 + [-0.55, 0.6, 0], idx, material=Diffuse((0.8, 0.2, 0.2)), name="ball"),
        Sphere((0.75, 0.5, 0.3), 0.5, material=Diffuse((0.2, 0.3, 0.9)), name="sphere"),
    )
    cam = Camera(eye=(0, 1.4, 3.6), target=(0, 0.45, 0), fov_y=40, width=res, height=res,
                 near=0.1, far=100)
    sc = Scene("stability_far", cam, shapes, meta={"generator": "far_scene", "offset": offset})
    return sc.translated((offset, offset, offset)) if offset else sc


def lit_far_scene(offset: float, res: int = 64) -> Scene:
    """The scene a user renders (issue 10.1): a smooth Phong icosphere mesh, a mirror sphere and a
    checker floor lit by two point lights (shadows, a specular highlight, a reflection), the
    whole scene (camera and lights included) translated by (offset, offset, offset). Far from the
    origin it breaks long before the unlit ``far_scene``: shading, shadow rays and the mirror
    bounce all work on world positions whose float32 spacing grows with the offset."""
    pos, idx = icosphere(3)
    ball = Mesh(pos * 0.55 + [-0.65, 0.55, 0.1], idx, normals=pos,
                material=Phong(kd=(0.7, 0.25, 0.2), ks=(0.4, 0.4, 0.4), exponent=60.0), name="ball")
    ground = Mesh(np.array([[-3, 0, 3], [3, 0, 3], [3, 0, -3], [-3, 0, -3]], np.float64),
                  np.array([[0, 1, 2], [0, 2, 3]]),
                  uvs=np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float64),
                  material=Diffuse(Checker((0.75, 0.75, 0.75), (0.15, 0.15, 0.2), scale=6.0)),
                  name="ground")
    mirror = Sphere((0.7, 0.5, -0.3), 0.5, material=Mirror((0.9, 0.9, 0.9)), name="mirror")
    lights = (PointLight((2.5, 4.0, 3.0), (30.0, 30.0, 30.0)),
              PointLight((-3.0, 3.0, 1.0), (12.0, 10.0, 8.0)))
    cam = Camera(eye=(0.3, 1.6, 3.8), target=(0, 0.45, 0), fov_y=40, width=res, height=res,
                 near=0.1, far=100)
    sc = Scene("stability_far_lit", cam, (ground, ball, mirror), lights,
               meta={"generator": "lit_far_scene", "offset": offset})
    return sc.translated((offset, offset, offset)) if offset else sc


def far_scenes(name: str, offset: float, res: int) -> Scene:
    """A scene of the ``far`` sweep by name, translated by (offset, offset, offset): ``lit``
    (:func:`lit_far_scene`), ``unlit`` (:func:`far_scene`) or any registered generator
    (``rastray.scenes.generators``, rendered res x res)."""
    if name == "lit":
        return lit_far_scene(offset, res)
    if name == "unlit":
        return far_scene(offset, res)
    from .. import generators

    sc = generators.make(name, width=res, height=res)
    return sc.translated((offset, offset, offset)) if offset else sc


# ------------------------------------------------------------------ 5: shadow acne / peter-panning
SHADOW_AZIMUTH = 215.0   # the box's shadow falls toward the camera


def _rotation(ax_deg: float, az_deg: float) -> np.ndarray:
    a, b = math.radians(ax_deg), math.radians(az_deg)
    rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    rz = np.array([[math.cos(b), -math.sin(b), 0], [math.sin(b), math.cos(b), 0], [0, 0, 1]])
    return rz @ rx


SHADOW_TILT = (23.0, 37.0)   # degrees about x, then z: no coordinate of the ground is exactly 0


def shadow_scene(scale: float, elevation_deg: float, res: int = 48, tilt=SHADOW_TILT) -> Scene:
    """A lit 8x8 ground quad and an open-bottomed unit box standing on it (its walls touch the
    ground: contact shadows), one directional light at ``elevation_deg`` above the ground's
    horizon, everything (camera included) scaled by ``scale`` and rotated by ``tilt`` (so the
    ground is not an axis plane, whose points float32 would represent exactly). Shape 0 is the
    ground (prims 0, 1)."""
    s = float(scale)
    R = _rotation(*tilt) if tilt else np.eye(3)

    def xf(p):
        return (np.asarray(p, np.float64) * s) @ R.T

    g = _quad(xf([[-4, 0, -4], [-4, 0, 4], [4, 0, 4], [4, 0, -4]]),
              material=Diffuse((0.8, 0.8, 0.8)), name="ground")
    b = xf([[-.5, 0, -.5], [.5, 0, -.5], [.5, 0, .5], [-.5, 0, .5],
            [-.5, 1, -.5], [.5, 1, -.5], [.5, 1, .5], [-.5, 1, .5]])
    box_idx = np.array([[0, 1, 5], [0, 5, 4], [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6],
                        [3, 0, 4], [3, 4, 7], [4, 5, 6], [4, 6, 7]])
    box = Mesh(b, box_idx, material=Diffuse((0.5, 0.5, 0.5)), name="box")
    e, a = math.radians(elevation_deg), math.radians(SHADOW_AZIMUTH)
    d = R @ np.array([-math.cos(e) * math.cos(a), -math.sin(e), -math.cos(e) * math.sin(a)])
    light = DirectionalLight(direction=tuple(d), irradiance=(math.pi,) * 3)
    up = R @ np.array([0.0, 1.0, 0.0])
    eye, tgt = xf([[2.6, 3.6, 4.2], [0.6, 0, 0.5]])
    cam = Camera(eye=tuple(eye), target=tuple(tgt), up=tuple(up), fov_y=45, width=res,
                 height=res, near=0.01 * s, far=100 * s)
    return Scene("stability_shadow", cam, (g, box), (light,),
                 meta={"generator": "shadow_scene", "scale": s, "elevation_deg": elevation_deg})


# ------------------------------------------------------------------ 7: coplanar surfaces
def depth_resolution(depth_format: str, z: float, near: float, far: float) -> float:
    """Predicted smallest resolvable depth step at view depth ``z`` (world units).

    Standard z (unorm24, float32 in [0, 1]): dd * z^2 (f - n) / (f n) with dd = 2^-24 (6e-8);
    reversed float32: 1.2e-7 * z (one float32 ulp, relative); float64: 2^-53 * z^2 (f - n)/(f n).
    """
    k = (far - near) / (far * near)
    if depth_format in ("unorm24", "float32"):
        return 2.0 ** -24 * z * z * k
    if depth_format == "reversed_float32":
        return 1.2e-7 * z
    if depth_format == "float64":
        return 2.0 ** -53 * z * z * k
    raise ValueError(f"unknown depth format {depth_format!r}")


def coplanar_scene(z: float, gap: float, *, front_first: bool = False, res: int = 32,
                   near: float = 0.1, spread: float = 0.0, far: float | None = None) -> Scene:
    """Two parallel quads filling the view, the front one at view depth ``z`` and the back one
    ``gap`` behind it; both tilted so the depth varies by ``spread`` (world units) from the bottom
    to the top of the image, which spreads the pixels over many depth buckets. Back quad =
    prims 0-1 unless ``front_first`` (then the front quad is shape 0)."""
    far = float(far) if far is not None else 200.0 * z
    fov = 40.0
    h = 1.3 * (z + gap + spread) * math.tan(math.radians(fov / 2))
    slope = spread / (2 * h)

    def quad(d, albedo, name):
        c = [[-h, -h, -(d - slope * h)], [h, -h, -(d - slope * h)], [h, h, -(d + slope * h)],
             [-h, h, -(d + slope * h)]]
        return _quad(c, material=Diffuse(albedo), name=name)

    back = quad(z + gap, (0.1, 0.1, 0.9), "back")
    front = quad(z, (0.9, 0.1, 0.1), "front")
    cam = Camera(eye=(0, 0, 0), target=(0, 0, -1), fov_y=fov, width=res, height=res, near=near,
                 far=far)
    shapes = (front, back) if front_first else (back, front)
    return Scene("stability_coplanar", cam, shapes,
                 meta={"generator": "coplanar_scene", "z": z, "gap": gap, "front_first": front_first})


# ------------------------------------------------------------------ 9: near plane
def near_plane_scene(w: float, res: int = 32, near: float = 0.05) -> Scene:
    """One triangle: two vertices at view depth 1.5, the third at view depth ``w`` (its clip w),
    which may be behind the near plane or behind the eye. Camera at the origin looking down -z."""
    p = [[-0.6, -0.5, -1.5], [0.6, -0.5, -1.5], [0.0, 0.3, -float(w)]]
    tri = Mesh(np.array(p), np.array([[0, 1, 2]]), material=Diffuse((0.7, 0.7, 0.7)), name="tri")
    cam = Camera(eye=(0, 0, 0), target=(0, 0, -1), fov_y=40, width=res, height=res, near=near,
                 far=10.0)
    return Scene("stability_near", cam, (tri,), meta={"generator": "near_plane_scene", "w": w})


# ------------------------------------------------------------------ 10: affine interpolation
UV_LO, UV_HI = 0.05, 0.95


def uv_ramp_texture(size: int = 512) -> ImageTexture:
    """Texels (row i, col j) = ((j + .5)/size, (i + .5)/size, 0): bilinear lookup returns (u, v)
    exactly for u, v in [0.5/size, 1 - 0.5/size], so an unlit render's rgb *is* its uv."""
    c = (np.arange(size) + 0.5) / size
    px = np.zeros((size, size, 3), np.float32)
    px[..., 0] = c[None, :]
    px[..., 1] = c[:, None]
    return ImageTexture(px)


def floor_scene(ratio: float, res: int = 64, texture: ImageTexture | None = None) -> Scene:
    """A textured floor whose near edge is at view depth 1 and far edge at ``ratio``; it projects
    to the same screen square for every ratio (only the depth changes). uv spans [0.05, 0.95]
    (v along depth). Unlit, so rgb = (u, v, 0). Predicted maximum affine uv error along a line
    from the near to the far edge: span * (sqrt(r) - 1) / (sqrt(r) + 1)."""
    t = math.tan(math.radians(20.0))
    def corner(sx, sy, z):
        return [sx * t * z, sy * t * z, -z]
    r = float(ratio)
    pos = np.array([corner(-0.8, -0.8, 1), corner(0.8, -0.8, 1), corner(0.8, 0.8, r),
                    corner(-0.8, 0.8, r)])
    uv = np.array([[UV_LO, UV_LO], [UV_HI, UV_LO], [UV_HI, UV_HI], [UV_LO, UV_HI]])
    tex = texture if texture is not None else uv_ramp_texture()
    floor = Mesh(pos, np.array([[0, 1, 2], [0, 2, 3]]), material=Diffuse(tex), uvs=uv,
                 name="floor")
    cam = Camera(eye=(0, 0, 0), target=(0, 0, -1), fov_y=40, width=res, height=res, near=0.5,
                 far=2 * r + 2)
    return Scene("stability_floor", cam, (floor,), meta={"generator": "floor_scene", "ratio": r})


def affine_uv_error(ratio: float) -> float:
    """(sqrt(r) - 1) / (sqrt(r) + 1): the largest affine error of a parameter that runs 0 -> 1
    from depth z to depth r z, as a share of its span."""
    s = math.sqrt(ratio)
    return (s - 1) / (s + 1)


# ------------------------------------------------------------------ 8: fill rule
def shared_edge_quads(angle_deg: float, n: int = 4, width: int = 48, height: int = 48,
                      w_range: tuple[float, float] | None = (0.1, 4.0), seed: int = 0,
                      snap: bool = False):
    """An n x n grid of quads (2 triangles each) sharing every inner edge, rotated by
    ``angle_deg`` about the image centre, in clip space (x, y, z, w): each vertex gets its own w
    (random in ``w_range``, or 1) and x, y, z scaled by it, so NDC positions are unchanged.
    ``snap`` moves every vertex onto a pixel centre, so many edges run exactly through pixel
    centres (the fill rule decides those). Returns (positions_clip (V, 4) float64,
    indices (T, 3), ndc (V, 2))."""
    rng = np.random.default_rng(seed)
    g = np.linspace(-0.7, 0.7, n + 1)
    gx, gy = np.meshgrid(g, g, indexing="xy")
    xy = np.column_stack([gx.ravel(), gy.ravel()])
    # jitter inner vertices so edges take many slopes (inner edges stay shared)
    inner = (np.abs(xy) < 0.69).all(axis=1)
    xy[inner] += rng.uniform(-0.3, 0.3, (inner.sum(), 2)) * (1.4 / n)
    a = math.radians(angle_deg)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    ndc = xy @ rot.T
    if snap:
        sx = np.floor((ndc[:, 0] + 1) * width / 2) + 0.5
        sy = np.floor((1 - ndc[:, 1]) * height / 2) + 0.5
        ndc = np.column_stack([2 * sx / width - 1, 1 - 2 * sy / height])
    w = rng.uniform(*w_range, len(ndc)) if w_range else np.ones(len(ndc))
    z = rng.uniform(-0.5, 0.5, len(ndc))
    clip = np.column_stack([ndc[:, 0] * w, ndc[:, 1] * w, z * w, w])
    tris = []
    for j in range(n):
        for i in range(n):
            v00, v10 = j * (n + 1) + i, j * (n + 1) + i + 1
            v01, v11 = v00 + n + 1, v10 + n + 1
            if (i + j) % 2:
                tris += [(v00, v10, v11), (v00, v11, v01)]
            else:
                tris += [(v00, v10, v01), (v10, v11, v01)]
    return clip, np.array(tris, np.int64), ndc


def coverage_truth(ndc, indices, width: int, height: int):
    """Exact (float64) coverage of a non-overlapping triangle mesh at the pixel centres:
    (inside (H, W) bool: must be drawn exactly once, ambiguous (H, W) bool: on the outer
    boundary, where the fill rule may go either way). Interior edges and vertices are inside."""
    sx = (np.asarray(ndc)[:, 0] + 1) * width / 2
    sy = (1 - np.asarray(ndc)[:, 1]) * height / 2
    P = np.column_stack([sx, sy])
    ys, xs = np.meshgrid(np.arange(height) + 0.5, np.arange(width) + 0.5, indexing="ij")
    q = np.stack([xs.ravel(), ys.ravel()], 1)
    closed = np.zeros(len(q), bool)
    for a, b, c in np.asarray(indices):
        A, B, C = P[a], P[b], P[c]
        area = (B[0] - A[0]) * (C[1] - A[1]) - (B[1] - A[1]) * (C[0] - A[0])
        if area == 0:
            continue
        e = [((V[0] - U[0]) * (q[:, 1] - U[1]) - (V[1] - U[1]) * (q[:, 0] - U[0])) * np.sign(area)
             for U, V in ((A, B), (B, C), (C, A))]
        closed |= (e[0] >= 0) & (e[1] >= 0) & (e[2] >= 0)
    idx = np.asarray(indices)
    all_e = np.sort(np.concatenate([idx[:, [0, 1]], idx[:, [1, 2]], idx[:, [2, 0]]]), axis=1)
    uniq, cnt = np.unique(all_e, axis=0, return_counts=True)
    on_outer = np.zeros(len(q), bool)
    for i, j in uniq[cnt == 1]:
        U, V = P[i], P[j]
        cr = (V[0] - U[0]) * (q[:, 1] - U[1]) - (V[1] - U[1]) * (q[:, 0] - U[0])
        dot = (q[:, 0] - U[0]) * (V[0] - U[0]) + (q[:, 1] - U[1]) * (V[1] - U[1])
        L = (V[0] - U[0]) ** 2 + (V[1] - U[1]) ** 2
        on_outer |= (np.abs(cr) <= 1e-9 * L) & (dot >= -1e-9 * L) & (dot <= L * (1 + 1e-9))
    return (closed & ~on_outer).reshape(height, width), on_outer.reshape(height, width)


# ------------------------------------------------------------------ 11: degenerate input
def degenerate_cases(res: int = 16):
    """(name, build) pairs; ``build()`` returns a Scene (valid but nasty input that must render
    without NaN) or raises ``SceneError`` (invalid input that must be refused with a message)."""
    cam = Camera(eye=(0, 0, 3), target=(0, 0, 0), fov_y=40, width=res, height=res)
    good = np.array([[-1, -1, 0], [1, -1, 0], [0, 1, 0]], np.float64)

    def mesh_scene(pos, idx, camera=cam):
        return Scene("degenerate", camera, (Mesh(np.asarray(pos, np.float64), np.asarray(idx)),))

    def collinear():
        p = np.vstack([good, [[-1, 0.5, 0], [0, 0.5, 0], [1, 0.5, 0]]])
        return mesh_scene(p, [[0, 1, 2], [3, 4, 5]])

    def duplicate():
        p = np.vstack([good, good[:1]])
        return mesh_scene(p, [[0, 1, 2], [0, 0, 1], [0, 3, 1], [3, 1, 2]])

    def all_collinear():
        return mesh_scene([[0, 0, 0], [1, 1, 1], [2, 2, 2]], [[0, 1, 2]])

    def nan_pos():
        p = good.copy()
        p[1, 0] = np.nan
        return mesh_scene(p, [[0, 1, 2]])

    def inf_pos():
        p = good.copy()
        p[2, 1] = np.inf
        return mesh_scene(p, [[0, 1, 2]])

    def nan_camera():
        return mesh_scene(good, [[0, 1, 2]], Camera(eye=(0, np.nan, 3), width=res, height=res))

    def axis_aligned():
        # an axis-aligned box seen straight down an axis: primary rays with zero components
        b = np.array([[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1],
                      [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]], np.float64) * 0.5
        idx = [[0, 1, 2], [0, 2, 3], [4, 6, 5], [4, 7, 6], [0, 4, 5], [0, 5, 1],
               [1, 5, 6], [1, 6, 2], [2, 6, 7], [2, 7, 3], [3, 7, 4], [3, 4, 0]]
        return mesh_scene(b, idx, Camera(eye=(0, 0, 3), target=(0, 0, 0), width=res + 1,
                                         height=res + 1))

    def eye_on_surface():
        # the eye lies exactly on the quad z = 0 (primary rays start on a surface)
        return Scene("degenerate", Camera(eye=(0, 0, 0), target=(0.3, 0.2, -1), width=res,
                                          height=res),
                     (_quad([[-2, -2, 0], [2, -2, 0], [2, 2, 0], [-2, 2, 0]]),
                      _quad([[-2, -2, -2], [2, -2, -2], [2, 2, -2], [-2, 2, -2]])),
                     (DirectionalLight((0.2, -0.3, -1.0)),))

    def zero_area_sliver():
        # a triangle 1e-30 thick next to a normal one
        p = np.vstack([good, [[-1, 0, 0.5], [1, 0, 0.5], [0, 1e-30, 0.5]]])
        return mesh_scene(p, [[0, 1, 2], [3, 4, 5]])

    return [("collinear_triangle", collinear), ("duplicate_vertices", duplicate),
            ("zero_area_sliver", zero_area_sliver), ("axis_aligned_rays", axis_aligned),
            ("eye_on_surface", eye_on_surface), ("all_collinear", all_collinear),
            ("nan_position", nan_pos), ("inf_position", inf_pos), ("nan_camera", nan_camera)]


__all__ = ["far_scene", "shadow_scene", "coplanar_scene", "depth_resolution", "near_plane_scene",
           "floor_scene", "uv_ramp_texture", "affine_uv_error", "shared_edge_quads", "coverage_truth",
           "degenerate_cases", "SceneError", "UV_LO", "UV_HI", "SHADOW_AZIMUTH"]
