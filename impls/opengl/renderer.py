"""OpenGLRenderer: the scene drawn by OpenGL 3.3 core through moderngl (registered as ``opengl``).

``setup()`` creates the headless EGL context and everything a frame uses: one interleaved vertex
buffer and one index buffer for all shapes (spheres tessellated with warp_rasterizer's icosphere;
meshes without uvs that need them de-indexed so each corner carries its barycentric uv), the
per-shape uniforms, the face-normal and image textures, the shadow-map depth textures, the planar
mirror targets and the float render targets, then draws one warm-up frame (llvmpipe compiles its
shader variants on first use: that is ``compile_s``). ``render()`` only draws, then ``finish()``
and reads back what the Frame needs; ``frame()`` flips rows and marks misses.

Per frame: each shadow face (depth only, every texel), then per sample of the shared pattern (a
jittered projection) the planar-mirror passes and the main view, accumulated with weight 1/spp;
with spp > 1 one extra pixel-centre pass draws the AOVs only.
"""
from __future__ import annotations

import time

import numpy as np

from rastray.impls.base import Capabilities, Frame, Renderer, RenderError, register
from rastray.scenes import sample_offsets
from rastray.scenes.features import ALL_FEATURES
from rastray.scenes.material import Mirror, Phong, base_texture
from rastray.scenes.mesh import Mesh
from rastray.scenes.texture import Checker, ImageTexture, VertexColors

from . import shaders
from .context import create_context, probe
from .settings import OpenGLSettings

MAX_SHAPES = 256   # per-shape uniform arrays (7 vec4 each) within llvmpipe's 4096 vectors
MAX_UNITS = 16     # texture units a GL 3.3 fragment shader is guaranteed
FIXED_UNITS = 2    # face normals, the shape's image
BLACK, PLANAR, CUBE = 0, 1, 2  # how a mirror is drawn


def _shadow_faces_of(scene, settings) -> int:
    from rastray.scenes import PointLight

    req = scene.requires
    if settings.shadows != "shadow_map" or "shadows" not in req or "direct_light" not in req:
        return 0
    return sum(6 if isinstance(li, PointLight) else 1 for li in scene.lights)


def mirror_kinds(scene, settings) -> dict[int, int]:
    """Shape index -> BLACK, PLANAR or CUBE for every mirror (warp_rasterizer's choice)."""
    out = {}
    for i, shp in enumerate(scene.shapes):
        if not isinstance(shp.material, Mirror):
            continue
        planar = isinstance(shp, Mesh) and shp.is_planar()
        kind = BLACK
        if settings.max_depth >= 1:
            if planar and settings.reflections in ("planar", "auto"):
                kind = PLANAR
            elif settings.reflections == "cube_map" or (not planar and settings.reflections == "auto"):
                kind = CUBE
        out[i] = kind
    return out


def texture_units(scene, settings) -> int:
    """Texture units a frame binds at once: face normals, image, one shadow atlas per light,
    mirror buffers (one per planar mirror, six faces per cube-mapped one)."""
    kinds = list(mirror_kinds(scene, settings).values())
    shadows = len(scene.lights) if _shadow_faces_of(scene, settings) else 0
    return FIXED_UNITS + shadows + kinds.count(PLANAR) + 6 * kinds.count(CUBE)


ATLAS = (3, 2)     # a point light's six faces in its shadow atlas: columns, rows
MAX_TEXTURE = 16384


def _jitter(ox: float, oy: float, width: int, height: int) -> np.ndarray:
    """Clip-space shift (x += sx w, y += sy w) that moves image position (x + ox, y + oy) onto
    GL's sample at the pixel centre: the shared sample pattern, exactly where our camera puts it."""
    j = np.eye(4)
    j[0, 3] = 2.0 * (0.5 - ox) / width
    j[1, 3] = 2.0 * (oy - 0.5) / height  # image y grows downward, NDC y upward
    return j


class _Draws:
    """The shapes' index ranges in the shared index buffer: one draw each (``gl_PrimitiveID``
    counts from 0 in every draw, so the shape's first prim id comes in as a uniform)."""

    def __init__(self):
        self.first: list[int] = []
        self.count: list[int] = []
        self.image: list[int] = []  # image texture index, -1 none


@register
class OpenGLRenderer(Renderer):
    """OpenGL 3.3 core rasterizer on Mesa llvmpipe via EGL (see the package docstring)."""

    name = "opengl"
    family = "rasterization"
    origin = "peer"          # a field engine: OpenGL 3.3 on Mesa llvmpipe
    Settings = OpenGLSettings

    @classmethod
    def capabilities(cls) -> Capabilities:
        return Capabilities(features=frozenset(ALL_FEATURES))

    @classmethod
    def available(cls) -> tuple[bool, str]:
        ok, why = probe()
        return (True, "") if ok else (False, why)

    def supports(self, scene) -> list[str]:
        missing = self.capabilities().missing(scene.requires)
        if len(scene.shapes) > MAX_SHAPES:
            missing.append(f"more than {MAX_SHAPES} shapes")
        units = texture_units(scene, self.settings)
        if units > MAX_UNITS:
            missing.append(f"{units} texture units (2 + a shadow atlas per light + planar mirrors "
                           f"+ 6 per cube-mapped mirror) > {MAX_UNITS}")
        if _shadow_faces_of(scene, self.settings) and ATLAS[0] * self.settings.shadow_map_size > MAX_TEXTURE:
            missing.append(f"shadow_map_size {self.settings.shadow_map_size} (the 3 x 2 face atlas "
                           f"exceeds {MAX_TEXTURE} texels)")
        return missing

    # ------------------------------------------------------------------ setup
    def setup(self, scene) -> dict[str, float]:
        import moderngl

        missing = self.supports(scene)
        if missing:
            raise RenderError(f"opengl cannot render {scene.name}: unsupported {', '.join(missing)}")
        t0 = time.perf_counter()
        s = self.settings
        self.scene = scene
        cam = scene.camera
        W, H = cam.width, cam.height
        self.ctx = ctx = create_context()
        self._mgl = moderngl
        verts, index, draws, fn, images = self._geometry(scene)
        self.draws = draws
        self.vbo = ctx.buffer(verts.tobytes())
        self.ibo = ctx.buffer(index.tobytes())
        rows = -(-len(fn) // shaders.FN_WIDTH)
        if rows > 16384:
            raise RenderError(f"{len(fn)} triangles exceed the face-normal texture "
                              f"({shaders.FN_WIDTH} x 16384)")
        fnp = np.zeros((rows * shaders.FN_WIDTH, 3), np.float32)
        fnp[:len(fn)] = fn
        self.fn_tex = ctx.texture((shaders.FN_WIDTH, rows), 3, fnp.tobytes(), dtype="f4")
        self.images = [ctx.texture((im.shape[1], im.shape[0]), 3,
                                   np.ascontiguousarray(im, np.float32).tobytes(), dtype="f4")
                       for im in images]
        self.dummy_img = ctx.texture((1, 1), 3, np.zeros(3, np.float32).tobytes(), dtype="f4")
        for t in (self.fn_tex, self.dummy_img, *self.images):
            t.filter = (moderngl.NEAREST, moderngl.NEAREST)

        # lights and shadow maps (the faces, matrices and bias inputs of warp_rasterizer)
        from rastray.impls.warp_rasterizer.shadow_map import shadow_faces
        from rastray.scenes import PointLight

        use_shadows = _shadow_faces_of(scene, s) > 0
        faces, face0 = [], []
        for li in scene.lights:
            face0.append(len(faces) if use_shadows else -1)
            if use_shadows:
                faces.extend(shadow_faces(scene, li, s.shadow_map_size))
        self.faces = faces
        sz = s.shadow_map_size
        # one depth atlas per light: a directional light's one face, a point light's six in 3 x 2
        self.sm_tex, self.face_vp, self.sm_off = [], [], []
        for li, f0 in zip(scene.lights, face0):
            nf = 6 if isinstance(li, PointLight) else 1
            size = (ATLAS[0] * sz, ATLAS[1] * sz) if nf == 6 else (sz, sz)
            t = ctx.depth_texture(size if f0 >= 0 else (1, 1))
            t.compare_func = ""  # read the stored value; the comparison is ours (bias, PCF)
            t.filter = (moderngl.NEAREST, moderngl.NEAREST)
            self.sm_tex.append(t)
            if f0 < 0:
                continue
            fbo = ctx.framebuffer(depth_attachment=t)
            for j in range(nf):
                off = ((j % ATLAS[0]) * sz, (j // ATLAS[0]) * sz)
                self.sm_off.append(off)
                self.face_vp.append((fbo, (*off, sz, sz), j == 0))

        # planar mirrors: a reflected render of the same samples to a texture each
        from rastray.impls.warp_rasterizer.reflections import mirror_centre, mirror_plane
        from rastray.impls.warp_rasterizer.vertex import cube_face_matrices, reflection

        lo, hi = scene.bounds()
        extent = float(np.linalg.norm(hi - lo)) + 1e-6
        self.planar, self.cubes = [], []
        kinds = mirror_kinds(scene, s)
        cs = s.cube_map_size
        for si in (i for i, k in kinds.items() if k == CUBE):
            c, rad = mirror_centre(scene.shapes[si])
            # a sphere hides everything closer than r; a mesh's bbox radius does not
            near = max((0.5 if hasattr(scene.shapes[si], "radius") else 0.02) * rad, 1e-4 * extent)
            far = float(np.linalg.norm(np.maximum(np.abs(hi - c), np.abs(lo - c)))) * 2.0 + near
            texs = [ctx.texture((cs, cs), 4, dtype="f4") for _ in range(6)]
            if not self.cubes:
                self.cube_z = ctx.depth_texture((cs, cs))
            self.cubes.append(dict(shape=si, centre=c, near=near, mats=cube_face_matrices(c, near, far), texs=texs,
                                   fbos=[ctx.framebuffer([t], self.cube_z) for t in texs]))
        for si in (i for i, k in kinds.items() if k == PLANAR):
            n, d = mirror_plane(scene.shapes[si])
            side = 1.0 if float(n @ np.asarray(cam.eye)) - d >= 0 else -1.0
            tex = ctx.texture((W, H), 4, dtype="f4")
            rb = ctx.depth_texture((W, H))
            eye_r = np.asarray(cam.eye) - 2.0 * (float(n @ np.asarray(cam.eye)) - d) * n
            self.planar.append(dict(shape=si, reflect=reflection(n, d), plane=(*map(float, n), float(d)),
                                    eye=eye_r,
                                    side=side, eps=1e-6 * extent, tex=tex,
                                    fbo=ctx.framebuffer([tex], rb)))
        slot = {p["shape"]: k for k, p in enumerate(self.planar)}
        slot.update({c["shape"]: -k - 2 for k, c in enumerate(self.cubes)})

        # programs
        units_sm = FIXED_UNITS
        units_pl = units_sm + (len(self.sm_tex) if faces else 0)
        units_cu = units_pl + len(self.planar)
        feats = scene.requires
        kw = dict(features=feats, nshapes=len(scene.shapes), nlights=len(scene.lights), nfaces=len(faces),
                  nplanar=len(self.planar), ncube=len(self.cubes), sm_size=sz, cube_size=cs, pcf=s.pcf)
        spp = s.spp
        self.spp = spp
        self.prog_main = ctx.program(vertex_shader=shaders.surface_vs(feats),
                                     fragment_shader=shaders.surface_fs(planar=False, aov_only=False, **kw))
        progs = [self.prog_main]
        self.prog_planar = self.prog_aov = self.prog_aux = None
        if self.cubes:
            self.prog_aux = ctx.program(vertex_shader=shaders.surface_vs(feats),
                                        fragment_shader=shaders.surface_fs(aux=True, **kw))
            progs.append(self.prog_aux)
        if self.planar:
            self.prog_planar = ctx.program(vertex_shader=shaders.surface_vs(feats),
                                           fragment_shader=shaders.surface_fs(planar=True, aov_only=False, **kw))
            progs.append(self.prog_planar)
        if spp > 1:
            self.prog_aov = ctx.program(vertex_shader=shaders.surface_vs(feats),
                                        fragment_shader=shaders.surface_fs(planar=False, aov_only=True, **kw))
            progs.append(self.prog_aov)
        layout = [(self.vbo, "3f 3f 2f 3f", "in_pos", "in_nrm", "in_uv", "in_col")]
        self.vaos = {id(p): ctx.vertex_array(p, layout, self.ibo, index_element_size=4, skip_errors=True)
                     for p in progs}
        info, mat, kd, ks, c1, tint, centre = self._shape_uniforms(scene, slot)
        for p in progs:
            self._set(p, "u_sh_info", info)
            self._set(p, "u_sh_mat", mat)
            self._set(p, "u_sh_kd", kd)
            self._set(p, "u_sh_ks", ks)
            self._set(p, "u_sh_c1", c1)
            self._set(p, "u_sh_tint", tint)
            self._set(p, "u_sh_center", centre)
            self._set(p, "u_fn", 0)
            self._set(p, "u_img", 1)
            self._set(p, "u_eye", tuple(map(float, cam.eye)))
            self._set(p, "u_cam_eye", tuple(map(float, cam.eye)))
            self._set(p, "u_fwd", tuple(map(float, cam.basis()[0])))
            if scene.lights:
                self._set(p, "u_lkind", [0 if isinstance(li, PointLight) else 1 for li in scene.lights])
                self._set(p, "u_lpos", [tuple(map(float, li.position if isinstance(li, PointLight) else li.direction))
                                        for li in scene.lights])
                self._set(p, "u_lval", [tuple(map(float, li.intensity if isinstance(li, PointLight) else li.irradiance))
                                        for li in scene.lights])
                self._set(p, "u_face0", face0)
            if faces:
                self._set(p, "u_sm_mat", [tuple(np.asarray(f["matrix"], np.float32).T.reshape(-1)) for f in faces])
                self._set(p, "u_sm_eye", [tuple(map(float, f["eye"])) for f in faces])
                self._set(p, "u_sm_fwd", [tuple(map(float, f["fwd"])) for f in faces])
                self._set(p, "u_sm_texel", [float(f["texel"]) for f in faces])
                self._set(p, "u_sm_far", [float(f["far"]) for f in faces])
                self._set(p, "u_sm_off", [tuple(o) for o in self.sm_off])
                self._set(p, "u_bias", float(s.shadow_bias))
                for i in range(len(scene.lights)):
                    self._set(p, f"u_sm{i}", units_sm + i)
            for i in range(len(self.planar)):
                self._set(p, f"u_pl{i}", units_pl + i)
            if self.cubes:
                self._set(p, "u_cube_mat", [tuple(np.asarray(m, np.float32).T.reshape(-1))
                                            for c in self.cubes for m in c["mats"]])
                self._set(p, "u_cube_center", [tuple(map(float, c["centre"])) for c in self.cubes])
                for i in range(6 * len(self.cubes)):
                    self._set(p, f"u_cu{i}", units_cu + i)
        self.prog_shadow = None
        if faces:
            self.prog_shadow = ctx.program(vertex_shader=shaders.SHADOW_VS, fragment_shader=shaders.SHADOW_FS)
            self.vao_shadow = ctx.vertex_array(self.prog_shadow, [(self.vbo, "3f 32x", "in_pos")], self.ibo,
                                               index_element_size=4)

        # the main view's targets: rgb, view depth, normal, prim_id + 1, and a float depth buffer
        self.t_rgb = ctx.texture((W, H), 4, dtype="f4")
        self.t_depth = ctx.texture((W, H), 1, dtype="f4")
        self.t_nrm = ctx.texture((W, H), 3, dtype="f4")
        self.t_prim = ctx.texture((W, H), 1, dtype="i4")
        self.zbuf = ctx.depth_texture((W, H))
        self.fbo = ctx.framebuffer([self.t_rgb, self.t_depth, self.t_nrm, self.t_prim], self.zbuf)
        # clearing float RGB(A) targets is llvmpipe's slow path (~3 ms each at 512^2, measured):
        # the main view clears only prim_id (0 = miss) and the z-buffer, and frame() zeroes rgb
        # and normal where prim_id says miss
        self.fbo_clear = ctx.framebuffer([self.t_prim], self.zbuf)
        self.t_acc = self.fbo_acc = self.fbo_sample = None
        if spp > 1:
            self.t_sample = ctx.texture((W, H), 4, dtype="f4")
            self.fbo_sample = ctx.framebuffer([self.t_sample], self.zbuf)
            self.t_acc = ctx.texture((W, H), 4, dtype="f4")
            self.fbo_acc = ctx.framebuffer([self.t_acc])
            self.prog_acc = ctx.program(vertex_shader=shaders.ACCUM_VS, fragment_shader=shaders.ACCUM_FS)
            self.prog_acc["u_src"].value = 0
            self.prog_acc["u_weight"].value = 1.0 / spp
            self.vao_acc = ctx.vertex_array(self.prog_acc, [])

        # world -> clip per sample (and the pixel centre for the AOVs)
        view_proj = cam.projection_matrix() @ cam.view_matrix()
        offs = sample_offsets(spp)
        self.sample_mats = [_jitter(ox, oy, W, H) @ view_proj for ox, oy in offs]
        self.centre_mat = _jitter(0.5, 0.5, W, H) @ view_proj

        # what each pass draws: the shapes inside its view, spheres' back faces culled
        mats = [*self.sample_mats, self.centre_mat]
        t = cam.tan_half_fov
        k_cam = float(np.sqrt(1.0 + t * t * (1.0 + cam.aspect ** 2)))  # near-plane corner / near
        self.main_list = self._draw_list(scene, mats, cam.eye, cam.near * k_cam)
        for pl in self.planar:
            pl["list"] = self._draw_list(scene, [m @ pl["reflect"] for m in mats], pl["eye"],
                                         cam.near * k_cam, plane=pl["plane"])
        for c in self.cubes:
            c["lists"] = [self._draw_list(scene, [m], c["centre"], c["near"] * 1.8, exclude=c["shape"])
                          for m in c["mats"]]
        self.face_lists = [self._draw_list(scene, [f["matrix"]], f["eye"], f["near"] * 1.8,
                                           ortho=bool(f["ortho"])) for f in faces]

        # host buffers the readback fills (allocated once)
        self.h_rgb = np.empty((H, W, 3), np.float32)
        self.h_depth = np.empty((H, W), np.float32)
        self.h_nrm = np.empty((H, W, 3), np.float32)
        self.h_prim = np.empty((H, W), np.int32)
        self.ntris = int(sum(draws.count) // 3)
        build_s = time.perf_counter() - t0
        t1 = time.perf_counter()
        self.render()  # llvmpipe JIT-compiles its shader variants at the first draw
        compile_s = time.perf_counter() - t1
        self._rendered = False
        return {"build_s": build_s, "compile_s": compile_s}  # compile_s: incl. one frame

    @staticmethod
    def _set(prog, name, value) -> None:
        """Set a uniform the linker kept (unused ones are optimised away)."""
        if name not in prog:
            return
        u = prog[name]
        if isinstance(value, list):
            arr = np.asarray(value)
            dt = "i4" if arr.dtype.kind in "iu" else "f4"
            u.write(np.ascontiguousarray(arr, dtype=dt).tobytes())
        else:
            u.value = value

    def _geometry(self, scene):
        """Interleaved vertices (pos, normal, uv, colour: 11 float32), indices (uint32), the
        draws, face normals per triangle (zero for spheres) and the image textures."""
        from rastray.impls.warp_rasterizer.vertex import icosphere

        s = self.settings
        chunks, idx, fns, images = [], [], [], []
        draws = _Draws()
        base = 0
        first = 0
        self.kinds, self.tri0, self.bounds = [], [], []
        tri0 = 0
        for shp in scene.shapes:
            tex = base_texture(shp.material)
            if isinstance(shp, Mesh):
                f = shp.indices
                nv = len(shp.positions)
                cols = [shp.positions,
                        shp.normals if shp.normals is not None else np.zeros((nv, 3)),
                        shp.uvs if shp.uvs is not None else np.zeros((nv, 2)),
                        shp.colors if shp.colors is not None else np.zeros((nv, 3))]
                if shp.uvs is None and isinstance(tex, (Checker, ImageTexture)):
                    # no uvs: the triangle's barycentric (u, v) is the uv (as Mitsuba does), so
                    # every triangle gets its own corners (0, 0), (1, 0), (0, 1)
                    flat = f.reshape(-1)
                    cols = [c[flat] for c in cols]
                    cols[2] = np.tile(np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]), (len(f), 1))
                    f = np.arange(3 * len(f)).reshape(-1, 3)
                    nv = 3 * len(shp.indices)
                fns.append(shp.face_normals())
                self.kinds.append(1 if shp.normals is not None else 0)
            else:
                v, f = icosphere(s.tessellation)
                nv = len(v)
                cols = [np.asarray(shp.center) + shp.radius * v, v, np.zeros((nv, 2)), np.zeros((nv, 3))]
                fns.append(np.zeros((len(f), 3)))
                self.kinds.append(2)
            pp = cols[0]
            cen = 0.5 * (pp.min(0) + pp.max(0))
            self.bounds.append((cen, float(np.sqrt(((pp - cen) ** 2).sum(1)).max())))
            chunks.append(np.concatenate(cols, axis=1).astype(np.float32))
            idx.append((f + base).astype(np.uint32).reshape(-1))
            draws.first.append(first)
            draws.count.append(3 * len(f))
            if isinstance(tex, ImageTexture):
                draws.image.append(len(images))
                images.append(tex.pixels)
            else:
                draws.image.append(-1)
            self.tri0.append(tri0)
            tri0 += len(f)
            first += 3 * len(f)
            base += nv
        return (np.ascontiguousarray(np.concatenate(chunks)), np.concatenate(idx), draws,
                np.concatenate(fns).astype(np.float32), images)

    def _shape_uniforms(self, scene, slot):
        info, mat, kd, ks, c1, tint, centre = [], [], [], [], [], [], []
        for si, (shp, off) in enumerate(zip(scene.shapes, scene.prim_offsets)):
            m = shp.material
            info.append((self.kinds[si], int(off), self.tri0[si], slot.get(si, -1)))
            k_kd, k_ks, k_c1, k_tint = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0)
            kind, texk = 0, 0
            if isinstance(m, Mirror):
                kind, k_tint = 2, tuple(m.tint)
            else:
                if isinstance(m, Phong):
                    kind, k_ks = 1, (*m.ks, float(m.exponent))
                t = base_texture(m)
                if isinstance(t, Checker):
                    texk, k_kd, k_c1 = 1, tuple(t.color0), (*t.color1, float(t.scale))
                elif isinstance(t, ImageTexture):
                    texk = 2
                elif isinstance(t, VertexColors):
                    texk = 3
                else:
                    k_kd = tuple(t)
            mat.append((kind, texk))
            kd.append(k_kd)
            ks.append(k_ks)
            c1.append(k_c1)
            tint.append(k_tint)
            centre.append(tuple(shp.center) if not isinstance(shp, Mesh) else (0.0, 0.0, 0.0))
        return info, mat, kd, ks, c1, tint, centre

    # ------------------------------------------------------------------ render
    @staticmethod
    def _mat(m) -> bytes:
        """A float64 row-major matrix as GLSL's column-major float32 mat4."""
        return np.ascontiguousarray(np.asarray(m, np.float64).astype(np.float32).T).tobytes()

    def _draw_list(self, scene, mats, eye, near_reach: float, *, exclude: int = -1, ortho: bool = False,
                   plane=None) -> list[tuple[int, bool]]:
        """(shape, cull back faces) for the shapes a view with world -> clip ``mats`` (the union
        of them) can show. A shape whose bounding sphere is outside one of the frustum planes is
        not drawn (the clipper would drop every triangle of it). A tessellated sphere's back faces
        are culled when the eye is outside it by more than the near plane reaches (``near_reach``)
        and no clip plane cuts it (the hidden half of a closed convex surface)."""
        eye = np.asarray(eye, np.float64)
        out = []
        for si, shp in enumerate(scene.shapes):
            if si == exclude:
                continue
            c, r = self.bounds[si]
            pad = r * 1.001 + 1e-6 * (1.0 + float(np.abs(c).max()))
            seen = False
            for M in mats:
                M = np.asarray(M, np.float64)
                planes = (M[3] + M[0], M[3] - M[0], M[3] + M[1], M[3] - M[1], M[3] + M[2], M[3] - M[2])
                inside = True
                for pl in planes:
                    nrm = float(np.linalg.norm(pl[:3]))
                    if nrm > 0 and (float(pl[:3] @ c) + pl[3]) / nrm < -pad:
                        inside = False
                        break
                if inside:
                    seen = True
                    break
            if not seen:
                continue
            cull = self.kinds[si] == 2 and (ortho or float(np.linalg.norm(c - eye)) > r * (1 + 1e-6) + near_reach)
            if plane is not None:
                cull = cull and abs(float(np.asarray(plane[:3]) @ c) - plane[3]) > r * (1 + 1e-6)
            out.append((si, bool(cull)))
        return out

    def _draw_shapes(self, vao, prog, lst, *, reflected: bool = False) -> None:
        """One draw per shape of ``lst`` (see ``_draw_list``); a reflected view flips winding."""
        d = self.draws
        mgl, ctx = self._mgl, self.ctx
        u_shape = prog["u_shape"] if "u_shape" in prog else None
        ctx.front_face = "cw" if reflected else "ccw"
        culling = False
        for si, cull in lst:
            if cull != culling:
                (ctx.enable if cull else ctx.disable)(mgl.CULL_FACE)
                culling = cull
            if u_shape is not None:
                u_shape.value = si
            if d.image[si] >= 0:
                self.images[d.image[si]].use(1)
            vao.render(mgl.TRIANGLES, vertices=d.count[si], first=d.first[si])
        if culling:
            ctx.disable(mgl.CULL_FACE)

    def _shadow_pass(self) -> None:
        p = self.prog_shadow
        sz = self.settings.shadow_map_size
        for f, (fbo, vp, first), lst in zip(self.faces, self.face_vp, self.face_lists):
            fbo.use()
            if first:  # a new atlas
                fbo.scissor = None
                fbo.clear(depth=1.0)
            self.ctx.viewport = vp
            fbo.scissor = vp  # a face never draws into its neighbours
            p["u_clip"].write(self._mat(f["matrix"]))
            p["u_ortho"].value = int(f["ortho"])
            p["u_eye"].value = tuple(map(float, f["eye"]))
            if "u_fwd" in p:
                p["u_fwd"].value = tuple(map(float, f["fwd"]))
            p["u_far"].value = float(f["far"])
            self._draw_shapes(self.vao_shadow, p, lst)
        for fbo, _, first in self.face_vp:
            if first:
                fbo.scissor = None

    def _bind_textures(self) -> None:
        self.fn_tex.use(0)
        self.dummy_img.use(1)
        ns = len(self.sm_tex) if self.faces else 0
        for i, t in enumerate(self.sm_tex[:ns]):
            t.use(FIXED_UNITS + i)
        u = FIXED_UNITS + ns
        for i, pl in enumerate(self.planar):
            pl["tex"].use(u + i)
        u += len(self.planar)
        for i, t in enumerate(t for c in self.cubes for t in c["texs"]):
            t.use(u + i)

    def _cube_passes(self) -> None:
        """Six faces per curved mirror from its centre, without the mirror, mirrors black."""
        prog = self.prog_aux
        vao = self.vaos[id(prog)]
        cs = self.settings.cube_map_size
        for c in self.cubes:
            self._set(prog, "u_eye", tuple(map(float, c["centre"])))
            for m, fbo, lst in zip(c["mats"], c["fbos"], c["lists"]):
                fbo.use()
                self.ctx.viewport = (0, 0, cs, cs)
                fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
                prog["u_clip"].write(self._mat(m))
                self._draw_shapes(vao, prog, lst)

    def _surface_pass(self, prog, fbo, clip, lst, reflected: bool = False) -> None:
        vp = (0, 0, self.scene.camera.width, self.scene.camera.height)
        if fbo is self.fbo:
            self.fbo_clear.use()
            self.ctx.viewport = vp
            self.fbo_clear.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        else:
            fbo.use()
            self.ctx.viewport = vp
            fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        fbo.use()
        self.ctx.viewport = vp
        prog["u_clip"].write(self._mat(clip))
        self._draw_shapes(self.vaos[id(prog)], prog, lst, reflected=reflected)

    def _planar_passes(self, vp) -> None:
        prog = self.prog_planar
        for pl in self.planar:
            self._set(prog, "u_plane", pl["plane"])
            self._set(prog, "u_plane_side", pl["side"])
            self._set(prog, "u_plane_eps", pl["eps"])
            self._surface_pass(prog, pl["fbo"], vp @ pl["reflect"], pl["list"], reflected=True)

    def render(self) -> None:
        """Shadow faces, then per sample the planar passes and the main view (accumulated),
        the pixel-centre AOV pass when spp > 1; finish; read back."""
        mgl = self._mgl
        ctx = self.ctx
        ctx.enable(mgl.DEPTH_TEST)
        ctx.disable(mgl.CULL_FACE | mgl.BLEND)
        ctx.depth_func = "<"
        if self.faces:
            self._shadow_pass()
        self._bind_textures()
        if self.cubes:
            self._cube_passes()
        if self.spp == 1:
            if self.planar:
                self._planar_passes(self.sample_mats[0])
            self._surface_pass(self.prog_main, self.fbo, self.sample_mats[0], self.main_list)
            rgb_fbo, rgb_att = self.fbo, 0
        else:
            self.fbo_acc.use()
            self.fbo_acc.clear(0.0, 0.0, 0.0, 0.0)
            for vp in self.sample_mats:
                ctx.disable(mgl.BLEND)
                ctx.enable(mgl.DEPTH_TEST)
                if self.planar:
                    self._planar_passes(vp)
                self._surface_pass(self.prog_main, self.fbo_sample, vp, self.main_list)
                # add this sample, weighted 1/spp
                self.fbo_acc.use()
                ctx.disable(mgl.DEPTH_TEST)
                ctx.enable(mgl.BLEND)
                ctx.blend_func = mgl.ONE, mgl.ONE
                self.t_sample.use(0)
                self.vao_acc.render(mgl.TRIANGLES, vertices=3)
                self._bind_textures()
            ctx.disable(mgl.BLEND)
            ctx.enable(mgl.DEPTH_TEST)
            self._surface_pass(self.prog_aov, self.fbo, self.centre_mat, self.main_list)
            rgb_fbo, rgb_att = self.fbo_acc, 0
        ctx.finish()
        rgb_fbo.read_into(self.h_rgb, components=3, attachment=rgb_att, dtype="f4")
        self.fbo.read_into(self.h_depth, components=1, attachment=1, dtype="f4")
        self.fbo.read_into(self.h_nrm, components=3, attachment=2, dtype="f4")
        self.fbo.read_into(self.h_prim, components=1, attachment=3, dtype="i4")
        self._rendered = True

    def frame(self) -> Frame:
        if not self._rendered:
            raise RenderError("frame() before render()")
        cam = self.scene.camera
        prim = self.h_prim[::-1] - 1  # GL rows count from the bottom; 0 was a miss
        miss = prim < 0
        depth = self.h_depth[::-1].copy()
        depth[miss] = np.inf
        normal = self.h_nrm[::-1].copy()
        normal[miss] = 0.0  # the main view does not clear its float targets (see setup)
        rgb = self.h_rgb[::-1].copy()
        if self.spp == 1:
            rgb[miss] = 0.0  # with spp > 1 rgb is the accumulation, which is cleared
        return Frame(rgb=rgb, depth=depth, normal=normal, prim_id=prim).check(cam.width, cam.height)

    def stats(self) -> dict:
        return {"triangles": getattr(self, "ntris", 0), "shadow_faces": len(getattr(self, "faces", [])),
                "planar_passes": len(getattr(self, "planar", [])),
                "cube_faces": 6 * len(getattr(self, "cubes", [])), "samples": self.settings.spp,
                "gl_renderer": self.ctx.info["GL_RENDERER"] if getattr(self, "ctx", None) else ""}

    def close(self) -> None:
        ctx = getattr(self, "ctx", None)
        if ctx is not None:
            ctx.release()
            self.ctx = None
