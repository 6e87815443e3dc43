"""Headless example: ``python -m rastray.impls.warp_raytracer [WIDTH]`` renders a small lit scene (a
Phong sphere, a mirror sphere, a checkered floor) and prints stage times, warm time and rays."""
import sys
import time

from rastray.scenes import Camera, Checker, Diffuse, Mesh, Mirror, Phong, PointLight, Scene, Sphere

from . import RaytracerSettings, WarpRaytracer


def main(width: int = 128) -> None:
    cam = Camera(eye=(0, 1.5, 5), target=(0, 0, 0), width=width, height=width * 3 // 4)
    floor = Mesh([[-4, -1, -4], [4, -1, -4], [4, -1, 4], [-4, -1, 4]], [[0, 2, 1], [0, 3, 2]],
                 uvs=[[0, 0], [1, 0], [1, 1], [0, 1]], material=Diffuse(Checker(scale=8)))
    scene = Scene("example", cam, shapes=(floor, Sphere((0, 0, 0), 1.0, Phong()),
                                          Sphere((1.7, -0.4, 0.8), 0.6, Mirror())),
                  lights=(PointLight((2, 4, 3), (20, 20, 20)),))
    r = WarpRaytracer(RaytracerSettings())
    stages = r.setup(scene)
    r.render()
    t = time.perf_counter()
    r.render()
    warm = time.perf_counter() - t
    f = r.frame()
    print(f"{scene.summary()}\nsetup {stages}\nwarm render {warm * 1e3:.1f} ms, {r.stats()['rays']} rays, "
          f"mean rgb {f.rgb.mean(axis=(0, 1))}")
    r.close()


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 128)
