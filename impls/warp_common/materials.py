"""The material table (one row per shape) and the light table, as Warp structs of one precision.

Both renderers index materials by shape (``Scene.shapes[i]`` -> row i) and build them here from
the scene, so "what a surface is" is read from the scene once, the same way for both.
"""

import functools

import numpy as np
import warp as wp

from .types import Types, named

# material kinds (Materials.kind)
DIFFUSE, PHONG, MIRROR = 0, 1, 2
# what the albedo (or Phong kd) is (Materials.texture)
TEX_CONST, TEX_CHECKER, TEX_IMAGE, TEX_VCOL = 0, 1, 2, 3
# light kinds (Lights.kind)
POINT, DIRECTIONAL = 0, 1


@functools.lru_cache(maxsize=None)
def materials_struct(T: Types):
    vec3, real = T.vec3, T.real

    class Materials:
        kind: wp.array(dtype=wp.int32)           # DIFFUSE | PHONG | MIRROR
        kd: wp.array(dtype=vec3)                 # constant albedo / Phong kd (TEX_CONST)
        ks: wp.array(dtype=vec3)                 # Phong specular colour
        exponent: wp.array(dtype=real)           # Phong exponent
        tint: wp.array(dtype=vec3)               # mirror tint
        texture: wp.array(dtype=wp.int32)        # TEX_CONST | TEX_CHECKER | TEX_IMAGE | TEX_VCOL
        checker0: wp.array(dtype=vec3)           # Checker.color0
        checker1: wp.array(dtype=vec3)           # Checker.color1
        checker_scale: wp.array(dtype=real)      # Checker.scale
        image_offset: wp.array(dtype=wp.int32)   # first texel of the shape's image in texels
        image_width: wp.array(dtype=wp.int32)
        image_height: wp.array(dtype=wp.int32)
        texels: wp.array(dtype=vec3)             # every image, row-major, concatenated (linear)

    named(Materials, f"WcMaterials_{T.sfx}")
    return wp.struct(Materials)


@functools.lru_cache(maxsize=None)
def lights_struct(T: Types):
    vec3 = T.vec3

    class Lights:
        count: int
        kind: wp.array(dtype=wp.int32)       # POINT | DIRECTIONAL
        position: wp.array(dtype=vec3)       # point light position (0 for directional)
        direction: wp.array(dtype=vec3)      # directional light travel direction (0 for point)
        intensity: wp.array(dtype=vec3)      # point light intensity (W/sr per channel)
        irradiance: wp.array(dtype=vec3)     # directional light irradiance

    named(Lights, f"WcLights_{T.sfx}")
    return wp.struct(Lights)


def _a(x, dtype):
    return wp.array(x, dtype=dtype, device="cpu")


def make_materials(T: Types, scene):
    """The Materials struct of ``scene`` (row i = shape i)."""
    from rastray.scenes import Checker, ImageTexture, Mirror, Phong, VertexColors
    from rastray.scenes.material import base_texture

    ns = len(scene.shapes)
    kind = np.zeros(ns, np.int32)
    kd = np.zeros((ns, 3)); ks = np.zeros((ns, 3)); expo = np.ones(ns); tint = np.zeros((ns, 3))
    tex = np.zeros(ns, np.int32); c0 = np.zeros((ns, 3)); c1 = np.zeros((ns, 3)); cs = np.ones(ns)
    ioff = np.zeros(ns, np.int32); iw = np.ones(ns, np.int32); ih = np.ones(ns, np.int32)
    texels = [np.zeros((1, 3))]  # texel 0: a dummy, so the array is never empty
    ntex = 1
    for k, s in enumerate(scene.shapes):
        m = s.material
        if isinstance(m, Mirror):
            kind[k] = MIRROR
            tint[k] = m.tint
            continue
        if isinstance(m, Phong):
            kind[k] = PHONG
            ks[k] = m.ks
            expo[k] = m.exponent
        t = base_texture(m)
        if isinstance(t, Checker):
            tex[k] = TEX_CHECKER
            c0[k], c1[k], cs[k] = t.color0, t.color1, t.scale
        elif isinstance(t, ImageTexture):
            tex[k] = TEX_IMAGE
            h, w = t.pixels.shape[:2]
            ioff[k], iw[k], ih[k] = ntex, w, h
            texels.append(t.pixels.reshape(-1, 3).astype(np.float64))
            ntex += w * h
        elif isinstance(t, VertexColors):
            tex[k] = TEX_VCOL
        else:
            kd[k] = t
    M = materials_struct(T)()
    f = T.np
    M.kind = _a(kind, wp.int32)
    M.kd = _a(kd.astype(f), T.vec3)
    M.ks = _a(ks.astype(f), T.vec3)
    M.exponent = _a(expo.astype(f), T.real)
    M.tint = _a(tint.astype(f), T.vec3)
    M.texture = _a(tex, wp.int32)
    M.checker0 = _a(c0.astype(f), T.vec3)
    M.checker1 = _a(c1.astype(f), T.vec3)
    M.checker_scale = _a(cs.astype(f), T.real)
    M.image_offset = _a(ioff, wp.int32)
    M.image_width = _a(iw, wp.int32)
    M.image_height = _a(ih, wp.int32)
    M.texels = _a(np.concatenate(texels).astype(f), T.vec3)
    return M


def make_lights(T: Types, scene, origin=None):
    """The Lights struct of ``scene``; positions relative to ``origin`` (float64 on the host:
    camera-relative shading) when given."""
    from rastray.scenes import PointLight

    n = len(scene.lights)
    m = max(n, 1)
    kind = np.zeros(m, np.int32)
    pos = np.zeros((m, 3)); dirn = np.zeros((m, 3)); inten = np.zeros((m, 3)); irr = np.zeros((m, 3))
    o = np.zeros(3) if origin is None else np.asarray(origin, np.float64)
    for i, li in enumerate(scene.lights):
        if isinstance(li, PointLight):
            kind[i], pos[i], inten[i] = POINT, np.asarray(li.position, np.float64) - o, li.intensity
        else:
            kind[i], dirn[i], irr[i] = DIRECTIONAL, li.direction, li.irradiance
    L = lights_struct(T)()
    L.count = n
    L.kind = _a(kind, wp.int32)
    f = T.np
    L.position = _a(pos.astype(f), T.vec3)
    L.direction = _a(dirn.astype(f), T.vec3)
    L.intensity = _a(inten.astype(f), T.vec3)
    L.irradiance = _a(irr.astype(f), T.vec3)
    return L
