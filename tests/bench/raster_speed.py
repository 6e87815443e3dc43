"""The table of issue 14: ``warp_rasterizer`` against its peers, same process, same scenes.

    python tests/bench/raster_speed.py [--reps 7] [--baseline PKG] [--big] [--no-raytracer]

Rows: visibility (unlit) of the pyvista ant, box_room and displaced icospheres (1e5, ``--big``
adds 1e6) at 512^2 against Mesa llvmpipe (moderngl, EGL: a minimal depth-test + primitive-id
pass and its readback, which is what the rasterizer's visibility frame also delivers); lit ant
and box_room at 512^2 and spheres_checker at 256^2 against ``warp_raytracer``; 2 threads vs 1
(before and after with ``--baseline``); the smoke suite's tiny frames (fixed costs per frame).
``--baseline PKG`` adds the rasterizer from a copy of an older package (a folder whose last part
is the package name, e.g. ``/tmp/old/warp_rasterizer_old``): before/after in one process.
Renders are interleaved (one frame of each contender per round) and medians are reported, so
load on a shared machine hits every column alike; ratios are what to quote.
"""
from __future__ import annotations

import argparse
import importlib
import os
import statistics
import sys
import time

import numpy as np

from settle import settle

os.environ.setdefault("WARP_QUIET", "1")


class Llvmpipe:
    """Depth test + gl_PrimitiveID into an R32I target, read back: Mesa's CPU rasteriser."""

    name = "llvmpipe"

    def __init__(self):
        import moderngl

        self.ctx = moderngl.create_standalone_context(backend="egl")
        self.renderer = self.ctx.info.get("GL_RENDERER", "?")
        self.prog = self.ctx.program(vertex_shader="""
            #version 330
            in vec3 in_pos;
            uniform mat4 mvp;
            void main() { gl_Position = mvp * vec4(in_pos, 1.0); }""", fragment_shader="""
            #version 330
            out int prim;
            void main() { prim = gl_PrimitiveID + 1; }""")

    def setup(self, scene):
        from rastray.scenes.mesh import Mesh

        tris = [s.positions[s.indices] for s in scene.shapes if isinstance(s, Mesh)]
        if len(tris) != len(scene.shapes):
            raise ValueError("llvmpipe peer: meshes only")
        v = np.concatenate(tris).astype("f4").reshape(-1, 3)
        cam = scene.camera
        self.W, self.H = cam.width, cam.height
        mvp = (cam.projection_matrix() @ cam.view_matrix()).astype("f4")
        self.prog["mvp"].write(mvp.T.tobytes())
        self.vbo = self.ctx.buffer(v.tobytes())
        self.vao = self.ctx.vertex_array(self.prog, [(self.vbo, "3f", "in_pos")])
        self.fbo = self.ctx.framebuffer([self.ctx.renderbuffer((self.W, self.H), 1, dtype="i4")],
                                        self.ctx.depth_renderbuffer((self.W, self.H)))
        self.render()

    def render(self):
        import moderngl

        self.fbo.use()
        self.ctx.enable(moderngl.DEPTH_TEST)
        self.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        self.vao.render(moderngl.TRIANGLES)
        self.prim = np.frombuffer(self.fbo.read(components=1, dtype="i4"), np.int32)

    def close(self):
        for o in ("vao", "vbo", "fbo"):
            getattr(self, o).release()


class Ours:
    def __init__(self, cls, name, **settings):
        self.cls, self.name, self.settings = cls, name, settings

    def setup(self, scene):
        self.r = self.cls(self.cls.Settings.from_dict(self.settings))
        self.r.setup(scene)

    def render(self):
        self.r.render()

    def close(self):
        self.r.close()


def scenes(big: bool):
    from rastray.scenes import generators as g

    def unlit(sc):
        return sc.replace(lights=())

    vis = [("ant", lambda: unlit(g.make("pyvista_mesh", width=512, height=512, name="ant"))),
           ("box_room", lambda: unlit(g.make("box_room", width=512, height=512))),
           ("icosphere 1e5", lambda: unlit(g.make("procedural_mesh", width=512, height=512, n_triangles=100_000)))]
    if big:
        vis.append(("icosphere 1e6", lambda: unlit(g.make("procedural_mesh", width=512, height=512,
                                                          n_triangles=1_000_000))))
    lit = [("ant", lambda: g.make("pyvista_mesh", width=512, height=512, name="ant")),
           ("box_room", lambda: g.make("box_room", width=512, height=512)),
           ("spheres_checker 256^2", lambda: g.make("spheres_checker", width=256, height=256))]
    return vis, lit


def race(scene, contenders, reps):
    for c in contenders:
        c.setup(scene)
    times = {c.name: [] for c in contenders}
    for _ in range(reps):
        for c in contenders:
            settle()  # an idle process for each contender (see settle.py)
            t = time.perf_counter()
            c.render()
            times[c.name].append(time.perf_counter() - t)
    for c in contenders:
        c.close()
    return {k: statistics.median(v) * 1e3 for k, v in times.items()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--baseline", default=None, help="folder of an older copy of the package")
    ap.add_argument("--big", action="store_true", help="add the 1e6-triangle icosphere")
    ap.add_argument("--no-raytracer", action="store_true")
    a = ap.parse_args(argv)
    from rastray.harness import env

    env.prepare(quiet=True)
    from rastray.impls.warp_rasterizer import WarpRasterizer

    old = None
    if a.baseline:
        sys.path.insert(0, os.path.dirname(os.path.abspath(a.baseline)))
        old = importlib.import_module(os.path.basename(os.path.abspath(a.baseline))).WarpRasterizer

    def ours(**kw):
        out = [Ours(WarpRasterizer, "after", **kw)]
        if old is not None:
            out.insert(0, Ours(old, "before", **kw))
        return out

    vis, lit = scenes(a.big)
    gl = Llvmpipe()
    print(f"peer: {gl.renderer}; {os.cpu_count()} cores; medians of {a.reps}, interleaved")
    cols = (["before"] if old else []) + ["after"]
    print(f"| work | {' | '.join(cols)} | peer | ratio (peer / after) |" + (" before -> after |" if old else ""))
    print("|---|" + "---:|" * (len(cols) + 2 + bool(old)))

    def row(label, t, peer):
        cells = " | ".join(f"{t[c]:.1f} ms" for c in cols)
        extra = f" {t['before'] / t['after']:.2f}x |" if old else ""
        print(f"| {label} | {cells} | {peer}: {t[peer]:.1f} ms | {t[peer] / t['after']:.2f}x |{extra}", flush=True)

    for label, mk in vis:
        t = race(mk(), ours() + [gl], a.reps)
        row(f"visibility, {label}", t, "llvmpipe")
    for label, mk in lit:
        peers = []
        if not a.no_raytracer:
            from rastray.impls.warp_raytracer import WarpRaytracer
            peers = [Ours(WarpRaytracer, "raytracer")]
        t = race(mk(), ours() + peers, a.reps)
        if peers:
            row(f"lit, {label}", t, "raytracer")
        else:
            print(f"| lit, {label} | " + " | ".join(f"{t[c]:.1f} ms" for c in cols) + " | | |")
    for label, mk in (("visibility, ant", vis[0][1]), ("visibility, box_room", vis[1][1]),
                      ("lit, ant", lit[0][1]), ("lit, box_room", lit[1][1])):
        sc = mk()
        cs = [Ours(WarpRasterizer, "1 thread", threads=1), Ours(WarpRasterizer, "2 threads", threads=2)]
        if old is not None:
            cs += [Ours(old, "before 1", threads=1), Ours(old, "before 2", threads=2)]
        t = race(sc, cs, a.reps)
        extra = f" before: {t['before 1'] / t['before 2']:.2f}x |" if old is not None else ""
        print(f"| 2 threads vs 1, {label} | 1: {t['1 thread']:.1f} ms | 2: {t['2 threads']:.1f} ms | "
              f"{t['1 thread'] / t['2 threads']:.2f}x |{extra}", flush=True)
    # fixed costs: the smoke suite's tiny frames (the issue: 42-57 ms a frame at 32-64 px)
    from rastray.scenes.suite import load_suite

    for sc in [s.scene for s in load_suite("smoke").scenes]:
        t = race(sc, ours(), a.reps)
        cells = " | ".join(f"{t[c]:.2f} ms" for c in cols)
        extra = f" {t['before'] / t['after']:.2f}x |" if old else ""
        print(f"| smoke {sc.name} {sc.camera.width}x{sc.camera.height} | {cells} | | |{extra}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
