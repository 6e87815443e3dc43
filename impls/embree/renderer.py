"""``EmbreeRenderer``: the Renderer (rastray.impls.base protocol) around Embree 4 and numpy.

setup() packs the scene (packed.py), computes the camera rays through the shared samples once
(``Camera.rays``), and either builds the Embree BVH here (``threads=1``) or starts the worker
processes that each build one (pool.py). render() only traces and shades: it tells the workers
to go and waits for them. frame() copies the buffers.

Stage times from setup(): ``build_s`` (Embree BVH build and commit; the slowest worker's, as they
build at once), ``prepare_s`` (packing the scene, the camera rays), ``workers_s`` (starting the
processes and sending them the scene, beyond their build).
"""
from __future__ import annotations

import numpy as np

from rastray.impls.base import Capabilities, Frame, Renderer, RenderError

from .settings import EmbreeSettings

# everything of the shared model except analytic spheres (Embree would need them tessellated,
# which would be a different scene: spheres are "unsupported", never approximated in secret)
FEATURES = frozenset({
    "visibility", "meshes", "unlit", "direct_light", "point_light", "directional_light", "shadows",
    "phong", "mirror", "mirror_planar", "mirror_curved", "checker", "image_texture",
    "vertex_colors", "smooth_normals", "textures",
})


class EmbreeRenderer(Renderer):
    """Whitted ray tracing with Embree 4's queries and numpy shading (see the package docstring)."""

    name = "embree"
    Settings = EmbreeSettings
    family = "raytracing"
    origin = "peer"          # a field engine: Embree 4 (embreex), shading in numpy

    def __init__(self, settings=None):
        super().__init__(settings)
        self._ready = False
        self._rendered = False
        self._pool = None
        self._tracer = None

    @classmethod
    def capabilities(cls) -> Capabilities:
        return Capabilities(features=FEATURES)

    @classmethod
    def available(cls):
        try:
            from embreex import rtcore_scene  # noqa: F401
        except Exception as exc:  # depends on the machine
            return False, f"embreex not importable: {type(exc).__name__}: {exc}"
        return True, ""

    def setup(self, scene) -> dict:
        import time

        from .packed import pack
        from .pool import WorkerPool, split_bands
        from .trace import BandTracer

        self.close()
        missing = self.supports(scene)
        if missing:
            raise RenderError(f"embree: unsupported features {missing}")
        s = self.settings
        cam = scene.camera
        H, W, spp = cam.height, cam.width, s.spp
        self.scene = scene
        t0 = time.perf_counter()
        packed = pack(scene, s.origin)
        _, d = cam.rays(spp)
        dirs = d.astype(np.float32)
        centre = cam.rays(1)[1][:, :, 0].astype(np.float32) if spp > 1 else None
        prepare_s = time.perf_counter() - t0
        workers = s.num_threads
        bands = split_bands(H, W, spp, workers * 4 if workers > 1 else 1)
        knobs = {"max_depth": s.max_depth, "ray_offset": s.ray_offset,
                 "ray_epsilon": s.ray_epsilon, "robust": s.robust}
        t0 = time.perf_counter()
        if workers > 1:
            self._pool = WorkerPool(packed, knobs, (H, W, spp), dirs, centre, bands, workers)
            self._out = self._pool.buffers
            build_s = self._pool.build_s
        else:
            self._out = {"rgb": np.zeros((H, W, 3), np.float32),
                         "depth": np.zeros((H, W), np.float32),
                         "normal": np.zeros((H, W, 3), np.float32),
                         "prim": np.zeros((H, W), np.int32)}
            self._tracer = BandTracer(packed, knobs, dirs, centre, self._out)
            self._bands = bands
            build_s = self._tracer.build_s
        start_s = time.perf_counter() - t0
        self._ready = True
        self._rendered = False
        self._rays = 0
        return {"build_s": build_s, "prepare_s": prepare_s, "workers_s": start_s - build_s}

    def render(self) -> None:
        if not self._ready:
            raise RenderError("embree: render() before setup()")
        if self._pool is not None:
            self._rays = self._pool.render()
        else:
            self._rays = sum(self._tracer.render_rows(y0, y1) for y0, y1 in self._bands)
        self._rendered = True

    def frame(self) -> Frame:
        if not self._ready or not self._rendered:
            raise RenderError("embree: frame() before render()")
        c = self.scene.camera
        o = self._out
        return Frame(rgb=np.array(o["rgb"], dtype=np.float32),
                     depth=np.array(o["depth"], dtype=np.float32),
                     normal=np.array(o["normal"], dtype=np.float32),
                     prim_id=np.array(o["prim"], dtype=np.int32)).check(c.width, c.height)

    def stats(self) -> dict:
        if not self._ready or not self._rendered:
            return {}
        return {"rays": int(self._rays),
                "workers": len(self._pool.procs) if self._pool is not None else 1,
                "parallel": "processes" if self._pool is not None else "none"}

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool = None
        self._tracer = None
        self._ready = False
