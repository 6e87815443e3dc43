"""Headless example: ``python -m rastray.impls.opengl [WIDTH]`` draws a small lit scene (a Phong
sphere, a mirror sphere, a checkered floor: shadow maps, a cube map) with OpenGL on llvmpipe and
prints the GL renderer, stage times, warm time and pass counts (or why OpenGL is unavailable)."""
import sys
import time

from rastray.scenes import Camera, Checker, Diffuse, Mesh, Mirror, Phong, PointLight, Scene, Sphere

from . import OpenGLRenderer, OpenGLSettings


def main(width: int = 128) -> int:
    ok, why = OpenGLRenderer.available()
    if not ok:
        print(f"opengl unavailable: {why}")
        return 1
    cam = Camera(eye=(0, 1.5, 5), target=(0, 0, 0), width=width, height=width * 3 // 4)
    floor = Mesh([[-4, -1, -4], [4, -1, -4], [4, -1, 4], [-4, -1, 4]], [[0, 2, 1], [0, 3, 2]],
                 uvs=[[0, 0], [1, 0], [1, 1], [0, 1]], material=Diffuse(Checker(scale=8)))
    scene = Scene("example", cam, shapes=(floor, Sphere((0, 0, 0), 1.0, Phong()),
                                          Sphere((1.7, -0.4, 0.8), 0.6, Mirror())),
                  lights=(PointLight((2, 4, 3), (20, 20, 20)),))
    r = OpenGLRenderer(OpenGLSettings(shadow_map_size=512, cube_map_size=128))
    stages = r.setup(scene)
    r.render()
    t = time.perf_counter()
    r.render()
    warm = time.perf_counter() - t
    f = r.frame()
    st = r.stats()
    print(f"{scene.summary()}\n{st['gl_renderer']}; setup {stages}\nwarm render {warm * 1e3:.1f} ms "
          f"(incl. finish and readback), {st['triangles']} triangles, {st['shadow_faces']} shadow "
          f"faces, {st['cube_faces']} cube faces, mean rgb {f.rgb.mean(axis=(0, 1))}")
    r.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(int(sys.argv[1]) if len(sys.argv) > 1 else 128))
