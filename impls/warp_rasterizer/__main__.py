"""Headless example: ``python -m rastray.impls.warp_rasterizer [WIDTH]`` rasterizes a small lit scene (a
Phong sphere, a mirror sphere, a checkered floor: shadow maps, a cube map) and prints stage
times, warm time and pass counts."""
import sys
import time

from rastray.scenes import Camera, Checker, Diffuse, Mesh, Mirror, Phong, PointLight, Scene, Sphere

from . import RasterizerSettings, WarpRasterizer


def main(width: int = 128) -> None:
    cam = Camera(eye=(0, 1.5, 5), target=(0, 0, 0), width=width, height=width * 3 // 4)
    floor = Mesh([[-4, -1, -4], [4, -1, -4], [4, -1, 4], [-4, -1, 4]], [[0, 2, 1], [0, 3, 2]],
                 uvs=[[0, 0], [1, 0], [1, 1], [0, 1]], material=Diffuse(Checker(scale=8)))
    scene = Scene("example", cam, shapes=(floor, Sphere((0, 0, 0), 1.0, Phong()),
                                          Sphere((1.7, -0.4, 0.8), 0.6, Mirror())),
                  lights=(PointLight((2, 4, 3), (20, 20, 20)),))
    r = WarpRasterizer(RasterizerSettings(shadow_map_size=512, cube_map_size=128))
    stages = r.setup(scene)
    r.render()
    t = time.perf_counter()
    r.render()
    warm = time.perf_counter() - t
    f = r.frame()
    st = r.stats()
    print(f"{scene.summary()}\nsetup {stages}\nwarm render {warm * 1e3:.1f} ms, {st['triangles']} "
          f"triangles, {st['passes']} passes ({st['shadow_faces']} shadow faces, {st['cube_faces']} "
          f"cube faces), mean rgb {f.rgb.mean(axis=(0, 1))}")
    r.close()


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 128)
