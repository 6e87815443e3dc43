"""Camera rays in the kernel, per scenes/camera.py: a sample at image position (sx, sy) looks
along forward + (2 sx/W - 1) tan(fov/2) (W/H) right + (1 - 2 sy/H) tan(fov/2) up', normalised.
The basis is computed on the host in float64 and handed over in the kernel's precision."""
import functools

import numpy as np
import warp as wp

from ._types import Types, named


@functools.lru_cache(maxsize=None)
def cam_struct(T: Types):
    vec3, real = T.vec3, T.real

    class Cam:
        eye: vec3
        fwd: vec3
        right: vec3
        up: vec3
        sx: real      # tan(fov/2) * aspect
        sy: real      # tan(fov/2)
        width: int
        height: int

    named(Cam, f"RtCam_{T.sfx}")
    return wp.struct(Cam)


def make_cam(T: Types, camera):
    f, r, u = camera.basis()
    c = cam_struct(T)()
    c.eye = T.vec3(*[T.np(x) for x in camera.eye])
    c.fwd = T.vec3(*[T.np(x) for x in f])
    c.right = T.vec3(*[T.np(x) for x in r])
    c.up = T.vec3(*[T.np(x) for x in u])
    c.sx = T.real(camera.tan_half_fov * camera.aspect)
    c.sy = T.real(camera.tan_half_fov)
    c.width = camera.width
    c.height = camera.height
    return c


@functools.lru_cache(maxsize=None)
def primary_ray(T: Types):
    """primary_ray(cam, px, py) -> unit direction through image position (px, py) in pixels."""
    real, vec3 = T.real, T.vec3
    C = cam_struct(T)

    def fn(cam: C, px: real, py: real):
        nx = (real(2.0) * px / real(cam.width) - real(1.0)) * cam.sx
        ny = (real(1.0) - real(2.0) * py / real(cam.height)) * cam.sy
        return wp.normalize(cam.fwd + nx * cam.right + ny * cam.up)

    return wp.func(named(fn, f"rt_primary_ray_{T.sfx}"))


def offsets_array(T: Types, spp: int):
    from rastray.scenes.camera import sample_offsets
    return wp.array(sample_offsets(spp).astype(T.np), dtype=T.vec2, device="cpu")
