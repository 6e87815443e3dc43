"""Headless example: ``python -m rastray.impls.embree [WIDTH]`` renders a small lit mesh scene (a
smooth Phong ball, a mirror ball, a checkered floor) with Embree and prints stage times, warm
time and rays, in one process and in two worker processes."""
import sys
import time

import numpy as np

from rastray.scenes import Camera, Checker, Diffuse, Mesh, Mirror, Phong, PointLight, Scene

from . import EmbreeRenderer, EmbreeSettings


def _ball(center, radius, material):
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    v = np.asarray(m.vertices)
    return Mesh(v + center, np.asarray(m.faces), normals=v / radius, material=material)


def main(width: int = 128) -> None:
    cam = Camera(eye=(0, 1.5, 5), target=(0, 0, 0), width=width, height=width * 3 // 4)
    floor = Mesh([[-4, -1, -4], [4, -1, -4], [4, -1, 4], [-4, -1, 4]], [[0, 2, 1], [0, 3, 2]],
                 uvs=[[0, 0], [1, 0], [1, 1], [0, 1]], material=Diffuse(Checker(scale=8)))
    scene = Scene("example", cam, shapes=(floor, _ball((0, 0, 0), 1.0, Phong()),
                                          _ball((1.7, -0.4, 0.8), 0.6, Mirror())),
                  lights=(PointLight((2, 4, 3), (20, 20, 20)),))
    print(scene.summary())
    for threads in (1, 2):
        r = EmbreeRenderer(EmbreeSettings(threads=threads))
        stages = r.setup(scene)
        r.render()
        t = time.perf_counter()
        r.render()
        warm = time.perf_counter() - t
        f = r.frame()
        st = r.stats()
        print(f"threads={threads} ({st['parallel']}): setup {stages}\n  warm render {warm * 1e3:.1f} ms, "
              f"{st['rays']} rays, mean rgb {f.rgb.mean(axis=(0, 1))}")
        r.close()


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 128)
