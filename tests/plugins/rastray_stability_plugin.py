"""A third renderer for the stability suite, registered by a test plugin
(``RASTRAY_PLUGINS=rastray_stability_plugin``) and known to the harness only through its
capabilities: a float64 numpy ray caster (scene level: unlit triangle meshes), a ray-level entry
point (brute force in float64) and a raster-level entry point (a numpy edge-function rasterizer
with 8 sub-pixel bits and a consistent tie rule, so shared edges are drawn exactly once). Nothing outside this module
mentions it."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rastray.impls.base import Capabilities, EntryPoint, Frame, Renderer, Settings, register
from rastray.scenes.mesh import Mesh
from rastray.scenes.stability import exact

NAME = "test_stability_numpy"
SUBPIXEL = 256


@dataclass(frozen=True)
class NumpySettings(Settings):
    """==========  =====  =========  =======================================================
    field       type   default    what it trades
    ==========  =====  =========  =======================================================
    precision   str    "float64"  the float type of the brute-force intersection
    ==========  =====  =========  ======================================================="""
    precision: str = "float64"


def trace(positions, indices, origins, directions, *, tmin=0.0, count_all=False,
          precision="float64"):
    """The ray-level entry point (signature of ``Capabilities.trace``)."""
    r = exact.intersect(positions, indices, origins, directions, dtype=np.dtype(precision),
                        tmin=tmin)
    return dict(t=r["t"], prim=r["prim"], hits=r["hits"] if count_all else np.full(len(r["t"]), -1))


def rasterize(positions_clip, indices, width, height, settings=None, *, count_writes=True):
    """The raster-level entry point: fragments per pixel centre, float64 edge functions; a centre
    exactly on an edge belongs to the triangle whose edge (in positive orientation) points down,
    or left when horizontal: the two triangles of a shared edge see it in opposite directions,
    so exactly one draws it."""
    pc = np.asarray(positions_clip, np.float64).reshape(-1, 4)
    idx = np.asarray(indices, np.int64).reshape(-1, 3)
    count = np.zeros((height, width), np.int32)
    py, px = np.mgrid[0:height, 0:width] + 0.5
    for tri in idx:
        v = pc[tri]
        if (v[:, 3] <= 0).any():
            continue                       # no clipping here: the fill-rule quads have w > 0
        # snapped to 1/256 pixel, as hardware does: exact edge functions, so a vertex computed
        # from NDC lands on the same point for every triangle that shares it
        sx = np.round((v[:, 0] / v[:, 3] + 1) * 0.5 * width * SUBPIXEL) / SUBPIXEL
        sy = np.round((1 - v[:, 1] / v[:, 3]) * 0.5 * height * SUBPIXEL) / SUBPIXEL
        area = (sx[1] - sx[0]) * (sy[2] - sy[0]) - (sx[2] - sx[0]) * (sy[1] - sy[0])
        if area == 0:
            continue
        order = (0, 1, 2) if area > 0 else (0, 2, 1)
        inside = np.ones((height, width), bool)
        for i in range(3):
            a, b = order[i], order[(i + 1) % 3]
            dx, dy = sx[b] - sx[a], sy[b] - sy[a]
            e = dx * (py - sy[a]) - dy * (px - sx[a])
            owns = dy > 0 or (dy == 0 and dx < 0)
            inside &= (e > 0) | ((e == 0) & owns)
        count += inside
    return dict(count=count)


class NumpyCaster(Renderer):
    """Primary visibility by brute force (one ray per pixel centre, clipped at the near plane);
    radiance = the albedo of an unlit diffuse mesh."""

    name = NAME
    Settings = NumpySettings

    @classmethod
    def capabilities(cls):
        return Capabilities(
            features=frozenset({"visibility", "meshes", "unlit"}),
            aovs=frozenset({"rgb", "depth", "prim_id"}),
            trace=EntryPoint(f"{__name__}:trace", {"precision": ("float32", "float64")}),
            rasterize=EntryPoint(f"{__name__}:rasterize"))

    def setup(self, scene):
        self.scene = scene
        return {}

    def render(self):
        sc, cam = self.scene, self.scene.camera
        o, d = cam.rays(1)
        d = d[:, :, 0, :].reshape(-1, 3)
        f = cam.basis()[0]
        d = d / (d @ f)[:, None]                 # t = view depth, so tmin = near clips
        P, I, albedo, base = [], [], [], 0
        for s in sc.shapes:
            if not isinstance(s, Mesh):
                raise ValueError("meshes only")
            P.append(s.positions)
            I.append(s.indices + base)
            base += len(s.positions)
            albedo.append(np.broadcast_to(np.asarray(s.material.albedo, np.float64),
                                          (len(s.indices), 3)))
        r = exact.intersect(np.vstack(P), np.vstack(I), o, d,
                            dtype=np.dtype(self.settings.precision), tmin=cam.near)
        H, W = cam.height, cam.width
        hit = r["prim"] >= 0
        rgb = np.zeros((len(d), 3))
        rgb[hit] = np.vstack(albedo)[r["prim"][hit]]
        self.out = Frame(rgb=rgb.reshape(H, W, 3).astype(np.float32),
                         depth=np.where(hit, r["t"], np.inf).reshape(H, W).astype(np.float32),
                         prim_id=r["prim"].reshape(H, W).astype(np.int32))

    def frame(self):
        return self.out


register(NumpyCaster)
