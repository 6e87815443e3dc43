"""WarpRasterizer: the pipeline put together (registered as ``warp_rasterizer``).

Per frame, ``render()`` only launches (each pass = vertex stage; binning, i.e. each triangle's row
range, in triangle chunks on the thread pool; then row bands on the pool; bands never share a
pixel, so there are no write races), in this order: raster of the views (the main view, the
planar-reflection passes inside their stencils, cube maps of curved mirrors); requests (the
cube-map texels the main view's mirrors read; the shadow-map texels the shaded samples read
(stamped marks, tiles, lists of marked tiles per row of tiles) or, with dense lookups, a texel
rectangle per face, from runs of one triangle along rows); shadow maps (depth only, only there); shading of the cube maps (marked
texels only), the planar passes (deepest first), the main view. Passes exist only when the
scene requires them (no shadow pass without lights and occluders, no reflection pass without
mirrors), and the kernels are specialised on ``scene.requires``. The per-frame work is decided
on the device except the face rectangles, which are merged on the host (a few ints) to split
each face's rows over the threads, and the planar stencils' boxes (read from host memory).

Stages and barriers: without cube maps, one job per band (``_band``) runs the band's raster,
shadow requests and shading for every view, so an unlit frame is transforms, bins (both on the
calling thread for small geometry) and one stage of band jobs; with shadows, the faces' stages
sit between a band stage of raster + requests and one of shading. Planar passes (one per path
of mirrors, ``reflections.planar_paths``) use the main view's bands: a band's raster runs the
main view, then each pass's stencil (from its parent's samples of the same rows) and raster
inside it; its shading runs the deepest passes first (a mirror's sample reads its pass's).
Bands: their number from the frame's work (``BAND_US``), their rows from the warm-up frame's
coverage (``_balance_bands``).
"""
from __future__ import annotations

import time

import numpy as np
import warp as wp

from rastray.impls.base import Capabilities, Frame, Renderer, RenderError, register
from rastray.impls.tiles import TilePool, split_rows
from rastray.scenes import sample_offsets
from rastray.scenes.features import ALL_FEATURES
from rastray.impls.warp_common import F32, init
from rastray.impls.warp_common.materials import make_lights, make_materials
from rastray.scenes.material import Mirror
from rastray.scenes.mesh import Mesh

from .interpolate import DEPTH_CODES
from .raster import RasterTarget, bin_kernel, raster_kernel, replay, shadow_kernel
from .reflections import (MIRROR_BLACK, MIRROR_CUBE, MIRROR_PLANAR, Mirrors, mirror_centre, planar_paths,
                          stencil)
from .settings import RasterizerSettings
from .shade import (FLAT_MESH, SMOOTH_MESH, SPHERE, Geometry, mirror_request_kernel, shade_kernel,
                    shadow_request_kernel, shadow_request_rows, unlit_rows_kernel, unlit_rows_ok)
from .shadow_map import TILE, ShadowMaps, shadow_faces, tile_lists
from .vertex import cube_face_matrices, icosphere, transform_vertices, transform_vertices64

MAX_SAMPLES = 1 << 26  # samples in one visibility buffer (~1.3 GB): beyond, a RenderError
# row bands of the main view (and planar passes) per frame: est_us = samples * PX_US +
# visible triangles * TRI_US, one band per BAND_US of it, at most BANDS_PER_THREAD per thread
# (measured at 512^2, 2 threads: 1, 2 and 4 within 10% of each other, 2 the best on lit frames;
# each band re-walks its triangles and costs launches: 8 bands cost 3-4% more CPU than 2)
BANDS_PER_THREAD = 2
PX_US = 0.012
TRI_US = 0.05
BAND_US = 250.0
COVERED_COST = 4.0  # a covered sample's cost / an empty one's (unlit; lit frames: _LIT)
COVERED_COST_LIT = 12.0
SERIAL_VERTS = 65536  # below (vertices x passes): transforms on the calling thread
SERIAL_TRIS = 16384  # below (visible triangles of the views): bins on the calling thread
TEXEL_MARKS = 4.0  # texel marks while lookups x this <= texels of the maps, else rectangles
SHADE_SPLIT = 2  # lit frames: each band is shaded in this many parts (jobs from the queue)
ROW_REQUESTS = True  # rectangle requests by runs along rows (False: a thread per sample)
FUSE = True  # band jobs that run several stages (False: stage by stage, the tests' reference)
CLUSTER = 256  # triangles per cluster culled on the host per pass (shapes of >= 8 clusters)


def coherent_order(n: int) -> np.ndarray:
    """A permutation of ``vertex.icosphere``'s faces that keeps each base face's descendants
    together, recursively (its faces are ordered child-major: index = child * F + parent), so
    runs of consecutive triangles are compact patches of the sphere (clusters)."""
    i = np.arange(n)
    digits = [i % 20]
    q = i // 20
    while (20 * 4 ** (len(digits) - 1)) < n:
        digits.append(q % 4)
        q //= 4
    return np.lexsort(digits[::-1])

def closed_outward(positions, indices) -> bool:
    """A closed, consistently oriented triangle mesh whose faces (p1 - p0) x (p2 - p0) point
    outward: every directed edge occurs once and its reverse once, and the signed volume is
    positive (bin_kernel's back-face test then culls exactly the faces turned away)."""
    f = np.asarray(indices, np.int64).reshape(-1, 3)
    if len(f) < 4:
        return False
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    n = int(e.max()) + 1
    key = np.unique(e[:, 0] * n + e[:, 1])
    if len(key) != len(e) or not np.array_equal(key, np.unique(e[:, 1] * n + e[:, 0])):
        return False
    p = np.asarray(positions, np.float64)
    p = p - 0.5 * (p.min(0) + p.max(0))  # centred: the sum is exact enough far from the origin
    vol = np.einsum("ij,ij->i", p[f[:, 0]], np.cross(p[f[:, 1]], p[f[:, 2]])).sum()
    return bool(vol > 1e-9 * float(np.abs(p).max()) ** 3)


def _arr(a, dtype, empty_shape=1):
    a = np.asarray(a)
    if a.size == 0:
        return wp.zeros(empty_shape, dtype=dtype)
    return wp.array(np.ascontiguousarray(a), dtype=dtype)


class _Pass:
    """One view: a world -> clip matrix, its clip-space vertices and its visibility buffer."""

    def __init__(self, kind, matrix, width, height, offsets, near, far, *, eye, shade=None,
                 ortho=0, exclude_shape=-2, plane=None, zbuf=None, nverts=1, f64=False, vis=None):
        self.kind = kind  # 'shadow', 'aux', 'planar', 'main'
        self.matrix = wp.mat44(*np.asarray(matrix, np.float64).astype(np.float32).reshape(-1))
        self.matrix_np = np.asarray(matrix, np.float64)
        self.width, self.height = width, height
        self.near, self.far = float(near), float(far)
        self.eye = wp.vec3(*[float(v) for v in eye])
        self.ortho = ortho
        self.exclude_shape = exclude_shape
        self.plane = plane  # (n, d, side) for planar passes
        self.mask0 = -1  # cube-map faces: offset in Mirrors.cube_mask (planar passes: 0 in mask)
        self.node = 0  # Mirrors.child's view node (planar pass k: k + 1)
        self.level = 0  # planar passes: mirrors on the path
        self.scissor = None  # planar passes: the pixels (x0, y0, x1, y1) its mirror may cover
        self.centred = int(np.array_equal(offsets, [[0.5, 0.5]]))  # one sample, at the centre
        self.clip = wp.empty(nverts, dtype=wp.vec4)
        # depth_format='float64': the views rasterise float64 clip positions (rclip)
        self.matrix64 = wp.mat44d(*np.asarray(matrix, np.float64).reshape(-1))
        self.clip64 = wp.empty(nverts, dtype=wp.vec4d) if (f64 and kind != "shadow") else None
        self.rclip = self.clip64 if self.clip64 is not None else self.clip
        self.rows = None  # per-triangle row range, allocated by the renderer
        # shadow faces: a float32 depth map (a slice of the lights' maps), no visibility buffer
        self.zbuf = zbuf
        # vis: (zbuf, tbuf) slices the target uses (cube-map faces: the mirror requests clear them)
        kw = {} if vis is None else {"zbuf": vis[0], "tbuf": vis[1], "bbuf": vis[2]}
        self.target = None if kind == "shadow" else RasterTarget(width, height, offsets, **kw)
        if self.target is not None:
            self.target.cmds = {}  # the renderer replays recorded launches
        self.shade = shade
        self.bands = []


@register
class WarpRasterizer(Renderer):
    """Triangle rasterizer in Warp kernels on the CPU (see the package docstring)."""

    name = "warp_rasterizer"
    family = "rasterization"
    Settings = RasterizerSettings

    @classmethod
    def capabilities(cls) -> Capabilities:
        from rastray.impls.base import EntryPoint
        return Capabilities(features=frozenset(ALL_FEATURES),
                            rasterize=EntryPoint("rastray.impls.warp_rasterizer.raster:rasterize"))

    @classmethod
    def available(cls) -> tuple[bool, str]:
        try:
            import warp  # noqa: F401
        except Exception as exc:  # pragma: no cover - depends on the install
            return False, f"warp not importable: {exc}"
        return True, ""

    # ------------------------------------------------------------------ setup
    def setup(self, scene) -> dict[str, float]:
        init()
        t0 = time.perf_counter()
        s = self.settings
        if DEPTH_CODES[s.depth_format] == DEPTH_CODES["float64"]:
            # camera-relative: the whole scene moved by -eye in float64 on the host, so the
            # float32 stages after the float64 raster (shading positions, lights, shadow maps)
            # hold coordinates relative to the eye, precise wherever the scene is. Depth, normals,
            # prim ids and radiance are invariant under the shift.
            scene = scene.translated(-np.asarray(scene.camera.eye, np.float64))
        self.scene = scene
        cam = scene.camera
        req = set(scene.requires)
        self._build_geometry(scene)
        self._build_materials(scene)
        W, H = cam.width, cam.height
        spp = s.spp
        offs = sample_offsets(spp)
        if spp > 1:  # one extra centre sample for the AOVs
            offs = np.concatenate([offs, [[0.5, 0.5]]])
        self.spp, self.S = spp, len(offs)
        if W * H * self.S > MAX_SAMPLES:
            raise RenderError(f"visibility buffer of {W}x{H}x{self.S} samples exceeds {MAX_SAMPLES} "
                              "(20 bytes each): lower the resolution or spp")
        self.aov_slot = self.S - 1 if spp > 1 else 0
        lo, hi = scene.bounds()
        extent = float(np.linalg.norm(hi - lo)) + 1e-6
        self.code = DEPTH_CODES[s.depth_format]
        self.f64 = f64 = self.code == DEPTH_CODES["float64"]
        affine = s.interpolation == "affine"
        kr = raster_kernel(self.code, affine, s.subpixel_bits, s.clipping == "near", False, f64)
        ks = shadow_kernel(s.subpixel_bits, s.clipping == "near")
        nv = self.nverts
        self.passes = []
        self.cmds = {}  # recorded launches, replayed every frame (raster.replay)

        # shadow maps
        use_shadows = s.shadows == "shadow_map" and "shadows" in req and "direct_light" in req
        faces = []
        face0 = []
        for li in scene.lights:
            if use_shadows:
                face0.append(len(faces))
                faces.extend(shadow_faces(scene, li, s.shadow_map_size))
            else:
                face0.append(-1)
        sz = s.shadow_map_size
        sm_depth = wp.empty(max(1, len(faces)) * sz * sz, dtype=wp.float32)
        one = np.array([[0.5, 0.5]])
        for i, f in enumerate(faces):
            p = _Pass("shadow", f["matrix"], sz, sz, one, f["near"], f["far"], eye=f["eye"],
                      ortho=f["ortho"], zbuf=sm_depth[i * sz * sz:(i + 1) * sz * sz], nverts=nv)
            p.fwd = f["fwd"]
            p.raster_k = ks
            p.face = i
            self.passes.append(p)
        self._build_lights(scene, faces, face0, sm_depth)
        feats = set(req)
        if faces:
            feats.add("shadow_map")

        # mirrors
        mirror_kind, mirror_slot = [], []
        planar_list, cube_list = [], []
        refl = s.reflections
        for si, shp in enumerate(scene.shapes):
            if not isinstance(shp.material, Mirror):
                continue
            planar = isinstance(shp, Mesh) and shp.is_planar()
            kind = MIRROR_BLACK
            if s.max_depth >= 1:
                if planar and refl in ("planar", "auto"):
                    kind = MIRROR_PLANAR
                elif refl == "cube_map" or (not planar and refl == "auto"):
                    kind = MIRROR_CUBE
            mirror_kind.append(kind)
            if kind == MIRROR_PLANAR:
                mirror_slot.append(len(planar_list))
                planar_list.append(si)
            elif kind == MIRROR_CUBE:
                mirror_slot.append(len(cube_list))
                cube_list.append(si)
            else:
                mirror_slot.append(0)
        if planar_list or cube_list:
            feats.add("mirror_lookup")
        aux_feats = frozenset(feats)
        shade_aux = (aux_feats, "aux", False, self.code, False)  # shade_kernel's arguments
        cs = s.cube_map_size
        cube_rgb = wp.zeros(max(1, len(cube_list)) * 6 * cs * cs, dtype=wp.vec3)
        # the faces' visibility buffers in one piece: the mirror requests clear the texels they
        # mark, so a cube map costs the texels read, not its resolution (no per-frame clear)
        cube_zbuf = wp.empty(cube_rgb.shape[0], dtype=wp.float64)
        cube_tbuf = wp.empty(cube_rgb.shape[0], dtype=wp.int32)
        cube_bbuf = wp.empty(cube_rgb.shape[0], dtype=wp.vec2)  # (the listed texels' shading reads all three whole)
        cube_mats, cube_centres = [], []
        for ci, si in enumerate(cube_list):
            c, r = mirror_centre(scene.shapes[si])
            # a sphere hides everything closer than r; a mesh's bbox radius does not
            near = max((0.5 if hasattr(scene.shapes[si], "radius") else 0.02) * r, 1e-4 * extent)
            far = float(np.linalg.norm(np.maximum(np.abs(hi - c), np.abs(lo - c)))) * 2.0 + near
            for fi, m in enumerate(cube_face_matrices(c, near, far)):
                o = (ci * 6 + fi) * cs * cs
                p = _Pass("aux", m, cs, cs, one, near, far, eye=c, exclude_shape=si, nverts=nv, f64=f64,
                          vis=(cube_zbuf[o:o + cs * cs], cube_tbuf[o:o + cs * cs], cube_bbuf[o:o + cs * cs]))
                p.raster_k, p.shade_spec = kr, shade_aux
                p.rgb = cube_rgb[o:o + cs * cs]
                p.mask0 = o
                cube_mats.append(m)
                cube_centres.append(c)
                self.passes.append(p)
        npix = W * H * self.S
        view_proj = cam.projection_matrix() @ cam.view_matrix()
        nodes = planar_paths(scene, planar_list, s.max_depth, view_proj if s.clipping == "near" else None)
        planar_rgb = wp.zeros(max(1, len(nodes)) * npix if nodes else 1, dtype=wp.vec3)
        shade_planar = (aux_feats, "planar", False, self.code, True)
        mirror_index = {si: k for k, si in enumerate(
            [si for si, shp in enumerate(scene.shapes) if isinstance(shp.material, Mirror)])}
        child = np.full((1 + len(nodes), max(1, len(mirror_kind))), -1, np.int32)
        planar = []
        for pi, nd in enumerate(nodes):
            p = _Pass("planar", view_proj @ nd.matrix, W, H, offs, cam.near, cam.far,
                      eye=nd.eye, plane=nd.plane, nverts=nv, f64=f64)
            p.raster_k, p.shade_spec = kr, shade_planar
            p.rgb = wp.empty(W * H, dtype=wp.vec3)
            p.srgb = planar_rgb[pi * npix:(pi + 1) * npix]
            p.plane_eps = 1e-6 * extent
            p.node, p.level, p.mirror_shape = pi + 1, nd.level, nd.shape
            p.mask = wp.empty(W * H, dtype=wp.int32)  # the stencil (reflections.stencil)
            p.mask0 = 0
            p.live = {}  # per band: the stencil's box (y0, y1, x0, x1) this frame, None: empty
            p.parent = nd.parent
            p.scissor = nd.scissor
            child[nd.parent, mirror_index[nd.shape]] = pi
            planar.append(p)
            self.passes.append(p)
        self.levels = max([nd.level for nd in nodes], default=0)
        m = Mirrors()
        m.kind = _arr(np.array(mirror_kind, np.int32), wp.int32)
        m.slot = _arr(np.array(mirror_slot, np.int32), wp.int32)
        m.count = child.shape[1]
        m.child = _arr(child.reshape(-1), wp.int32)
        m.npix = npix
        m.planar_rgb = planar_rgb
        m.cube_rgb = cube_rgb
        m.cube_mat = _arr(np.array(cube_mats, np.float32).reshape(-1, 4, 4), wp.mat44)
        m.cube_center = _arr(np.array(cube_centres, np.float32).reshape(-1, 3), wp.vec3)
        m.cube_size = cs
        m.cube_mask = wp.zeros(cube_rgb.shape[0], dtype=wp.int32)
        m.cube_zbuf = cube_zbuf
        m.cube_tbuf = cube_tbuf
        self.cube_bbuf = cube_bbuf
        # the mirror requests' lists of marked texels, one per main-view band (set in setup once
        # the bands are known: _cube_lists)
        m.cube_list = wp.zeros(1, dtype=wp.int32)
        m.cube_count = wp.zeros(1, dtype=wp.int32)
        m.list_cap = 0
        self.cube_list = cube_list
        self.mirrors = m

        # the main view
        main = _Pass("main", view_proj, W, H, offs, cam.near, cam.far, eye=cam.eye, nverts=nv, f64=f64)
        main.raster_k = kr
        main.shade_spec = (frozenset(feats), "main", affine, self.code, False)
        main.request_k = mirror_request_kernel(frozenset(feats))
        main.rgb = wp.empty(W * H, dtype=wp.vec3)
        self.depth = wp.empty(W * H, dtype=wp.float32)
        self.normal = wp.empty(W * H, dtype=wp.vec3)
        self.prim = wp.empty(W * H, dtype=wp.int32)
        self.passes.append(main)
        self.main = main
        main.node = 0
        for p in planar:
            p.parent = main if p.parent == 0 else planar[p.parent - 1]
        # shadow marks per texel (cost per texel marked) while the lookups touch a small part of
        # the maps, else per tile (cost per tile; each marked tile then rasterised whole)
        # (a cube map shades only the texels its mirrors read: at most 16 per main sample)
        # (each level of planar passes draws at most the main view's samples: their stencils
        # split the samples on mirrors among the paths)
        views = W * H * spp * (1 + self.levels)
        # (measured: texel marks at 512^2, the ant and box_room, made requests 2.4-2.9x and the
        # frame 1.05-1.2x slower; the texel-mark raster walks every texel of a marked tile)
        looks = (views + len(cube_list) * min(6 * cs * cs, 16 * W * H * spp)) * (s.pcf + 2) ** 2
        self.maps.texel_level = int(TEXEL_MARKS * looks <= len(faces) * sz * sz)
        if self.maps.texel_level:
            # texels marked: exactly each lookup's own footprint (the requests run the lookup
            # and shading reuses its result, so both read the same texels)
            self.sm_margin = 0
        else:
            # around a point's own texel: the normal offset (bias * (pcf + 1) / 2 texel
            # footprints; x4 for the foreshortening at a face's edge and rounding) + PCF
            self.sm_margin = 4 * int(np.ceil(s.shadow_bias * (s.pcf + 1) / 2)) + s.pcf + 4
        # (a margin >= shadow_map_size marks whole faces: the tests' full maps)
        self.request_k = shadow_request_kernel(frozenset(feats), bool(self.maps.texel_level))
        # texel marks: the requests run each sample's lookups and keep them (per sample and
        # light) for shading, which then only tests them (shadow_map.shadow_depth)
        looked = bool(self.maps.texel_level) and bool(faces)
        nl = max(1, len(scene.lights))
        self.dummy_look = wp.zeros(1, dtype=wp.vec4)
        # the cube maps' lookups in one piece (their listed texels are shaded all faces at once)
        self.cube_look = wp.zeros(self.mirrors.cube_rgb.shape[0] * nl if looked else 1, dtype=wp.vec4)
        for p in self.passes:
            if p.kind != "shadow":
                p.shade_k = shade_kernel(*p.shade_spec, looked=looked, pcf=s.pcf)
                feats_p, mode_p, affine_p, code_p = p.shade_spec[:4]
                p.rows_k = unlit_rows_kernel(code_p) if unlit_rows_ok(feats_p, mode_p, affine_p, self.spp) else None
                p.look = (wp.zeros(p.width * p.height * p.target.S * nl, dtype=wp.vec4) if looked
                          else self.dummy_look)
                if p.kind == "aux" and looked:
                    p.look = self.cube_look[p.mask0 * nl:(p.mask0 + p.width * p.height) * nl]
        n2, t = sz * sz, self.maps.tiles
        if self.maps.texel_level:  # the marks exist only where they are used (as large as the maps)
            self.maps.texel_mark = wp.zeros(self.maps.sm_depth.shape[0], dtype=wp.int32)
            self.maps.row_mark = wp.zeros(max(1, len(faces)) * sz * t, dtype=wp.int32)
        for p in self.passes:
            if p.kind == "shadow":  # this face's slices of the marks
                i = p.face
                p.texel_mark = self.maps.texel_mark[i * n2:(i + 1) * n2] if self.maps.texel_level else self.maps.texel_mark
                p.row_mark = self.maps.row_mark[i * sz * t:(i + 1) * sz * t] if self.maps.texel_level else self.maps.row_mark
                p.tile_mark = self.maps.tile_mark[i * t * t:(i + 1) * t * t]
                p.tile_list = self.tile_list[i * t * t:(i + 1) * t * t]
                p.tile_count = self.tile_count[i * t:(i + 1) * t]
        self.features = frozenset(feats)

        threads = s.num_threads
        self.pool = TilePool(H, threads)
        for p in self.passes:
            p.bin_k = bin_kernel(s.clipping == "near", p.clip64 is not None)
        self._cull_flags(scene)
        T = self.ntris
        for p in self.passes:
            p.rows = wp.empty(T, dtype=wp.vec4i)
            p.ranges = self._visible_ranges(scene, p, s.clipping == "near")
            p.ntris = sum(b - a for a, b in p.ranges)
        self._prune_planar(planar, child)
        for p in self.passes:
            # the vertices a pass transforms: those of the shapes its binned triangles belong to
            # (nothing else reads its clip positions; a shadow face that sees only the floor
            # transformed every sphere's 10^4 vertices)
            used = [si for si, (a, b) in enumerate(self.shape_tris)
                    if any(t0 < b and a < t1 for t0, t1 in p.ranges)]
            p.vranges = []
            for si in used:
                v0, v1 = self.shape_verts[si]
                if p.vranges and p.vranges[-1][1] == v0:
                    p.vranges[-1] = (p.vranges[-1][0], v1)
                elif v1 > v0:
                    p.vranges.append((v0, v1))
        # bands of the main view (and of the planar passes, cut alike: a fused band job does
        # the same rows of each): as many as the frame's work pays for (a band re-walks its
        # pass's triangles, and each job costs launches and a share of a barrier), up to
        # BANDS_PER_THREAD per thread, taken from the pool's queue (uneven bands balance out)
        per = BANDS_PER_THREAD if threads > 1 else 1
        est_us = W * H * self.S * PX_US + main.ntris * TRI_US
        view_parts = max(1, min(threads * per, round(est_us / BAND_US)))
        nb = 0
        for p in self.passes:
            # cube-map faces (six of them) are jobs enough: one band each
            parts = 1 if p.kind == "aux" else view_parts
            p.bands = [(nb + i, y0, y1) for i, (y0, y1) in enumerate(split_rows(p.height, parts))]
            nb += len(p.bands)
        # shadow faces are rasterised per frame in row bands of the texels shading reads
        nf = sum(p.kind == "shadow" for p in self.passes)
        self.nfaces = max(nf, 1)
        self.shadow_parts = threads * per
        self.shadow_band0 = nb
        self.rects = wp.empty(max(1, nb * nf), dtype=wp.vec4i)  # per view band and face
        self.face_rects = [None] * nf
        self.stats_arr = wp.zeros(4 * (nb + nf * self.shadow_parts), dtype=wp.int32)
        for p in self.passes:
            # bin chunks: the visible ranges cut into about threads * 2 pieces
            n = p.ntris
            step = max(1, -(-n // (threads * 2))) if threads > 1 else max(n, 1)
            p.chunks = [(c, min(c + step, b)) for a, b in p.ranges for c in range(a, b, step)]
        # small geometry: vertex transforms and bins run on the calling thread (a pool stage
        # costs a barrier, 40-120 us, more than its work)
        views = [p for p in self.passes if p.kind != "shadow"]
        self.serial_tf = sum(v1 - v0 for p in self.passes for v0, v1 in p.vranges) * (1 + f64) < SERIAL_VERTS
        self.serial_bin = sum(p.ntris for p in views) < SERIAL_TRIS
        # (the faces' tile lists cost a pass over each face's tiles: those stay on the pool)
        self.serial_shadow_bin = (sum(p.ntris for p in self.passes if p.kind == "shadow") < SERIAL_TRIS
                                  and not self.maps.texel_level)
        for p in self.passes:  # bins on the calling thread: one launch per range, not per chunk
            if self.serial_bin if p.kind != "shadow" else self.serial_shadow_bin:
                p.chunks = list(p.ranges)
        # fused band jobs: the main view and the planar passes (parents before children), band
        # by band (a band's stencils and shading read only its own rows of every view); cube
        # maps read across bands (no fusion)
        self.band_views = [main] + [p for p in self.passes if p.kind == "planar"]
        self.sbox = wp.zeros(max(1, nb), dtype=wp.vec4i)  # per pass band: its stencil's box
        self.sbox_np = self.sbox.numpy()  # a view on the CPU: the host reads the boxes here
        self.fused = FUSE and not cube_list
        self.shade_split = SHADE_SPLIT if threads > 1 else 1
        self.dummy_f = wp.zeros(1, dtype=wp.float32)
        self.dummy_v = wp.zeros(1, dtype=wp.vec3)
        self.dummy_i = wp.zeros(1, dtype=wp.int32)
        build_s = time.perf_counter() - t0

        # compile: one serial warm-up frame loads every kernel this scene uses (the module hash
        # is final only after the first launch, and loading from one thread avoids a race)
        t1 = time.perf_counter()
        self._cube_lists()
        self.render(serial=True)
        if self._balance_bands():
            self._cube_lists()
            self.render(serial=True)  # records the launches of the new bands
        compile_s = time.perf_counter() - t1
        self._rendered = False
        return {"build_s": build_s, "compile_s": compile_s}  # compile_s: incl. one frame

    def _prune_planar(self, planar: list, child: np.ndarray) -> None:
        """Planar passes whose mirror no triangle of the parent view can show (none of them is
        binned there: outside its frustum or scissor, behind its clip plane) are dropped with their
        children, their readers black (they never read them); the others keep the list of
        their mirror's triangles the parent bins (``reflections.stencil`` scans only where
        the parent's bins put them)."""
        dead = set()
        for p in planar:  # parents first
            a, b = self.shape_tris[p.mirror_shape]
            tris = [t for t0, t1 in p.parent.ranges for t in range(max(a, t0), min(b, t1))]
            if id(p.parent) in dead or not tris:
                dead.add(id(p))
                child[p.parent.node, child[p.parent.node] == p.node - 1] = -1
                continue
            p.mirror_tris = wp.array(np.array(tris, np.int32), dtype=wp.int32)
        if dead:
            self.mirrors.child = _arr(child.reshape(-1), wp.int32)
            self.passes = [p for p in self.passes if id(p) not in dead]

    def _balance_bands(self) -> bool:
        """Bands by work, not rows: the scene (camera included) is fixed at setup, so the
        warm-up frame says where the work is. Their count: setup estimated it from the triangles
        binned, but each band re-walks them (~8 ns a triangle), so it is recounted from the
        triangles the warm-up bins kept (a 48^2 frame of three tessellated spheres: 742 of
        38146; four bands made its raster 3x the CPU time of one). Their rows: the coverage per
        row (a covered sample costs its raster and shading, COVERED_COST times an empty one's
        clear and shading) cut into equal shares. The main view's and the planar passes' bands
        alike. Returns whether any band changed (then recorded launches are dropped)."""
        main = self.main
        n = len(main.bands)
        if n < 2:
            return False
        W, H, S = main.width, main.height, main.target.S
        rows_np = main.rows.numpy()
        live = sum(int((rows_np[a:b, 1] >= rows_np[a:b, 0]).sum()) for a, b in main.ranges)
        n = max(1, min(n, round((W * H * S * PX_US + live * TRI_US) / BAND_US)))
        covered = (main.target.tbuf.numpy()[:W * H * S].reshape(H, W * S) >= 0).sum(1)
        k = COVERED_COST_LIT if "direct_light" in self.features else COVERED_COST
        cum = np.cumsum(W * S + k * covered.astype(np.float64))
        edges = [0] + [int(np.searchsorted(cum, cum[-1] * i / n)) + 1 for i in range(1, n)] + [H]
        for i in range(1, n + 1):  # at least one row each
            edges[i] = min(max(edges[i], edges[i - 1] + 1), H - (n - i))
        rows = [(edges[i], edges[i + 1]) for i in range(n)]
        if rows == [(b[1], b[2]) for b in main.bands]:
            return False
        for p in self.band_views:
            p.bands = [(b[0], y0, y1) for b, (y0, y1) in zip(p.bands, rows)]
            if p.kind == "planar":
                p.live = {}  # (the stencil boxes of the bands before: a band dropped keeps none)
        self.cmds.clear()
        for p in self.band_views:
            p.target.cmds.clear()
        return True

    def _visible_ranges(self, scene, p: _Pass, clip_near: bool) -> list[tuple[int, int]]:
        """Triangle ranges (per cluster, merged) of the clusters that may show in pass p: a
        cluster (a whole shape, or CLUSTER consecutive triangles of a large one) whose bounding
        sphere is outside one of the view's x, y or near planes has every vertex outside it, so
        the bin would drop each of its triangles anyway (its outcode test); in a planar pass, one
        wholly behind the mirror's plane would lose every fragment to the clip plane. Per pass on the
        host, once: a 90-degree cube-map or shadow-map face bins about a sixth of a sphere."""
        M = p.matrix_np
        planes = np.array([M[3] + M[0], M[3] - M[0], M[3] + M[1], M[3] - M[1], M[3] + M[2]], np.float64)
        if p.scissor is not None:
            # a planar pass draws inside its scissor only: its edges as the x and y planes
            x0, y0, x1, y1 = p.scissor
            if x0 > x1 or y0 > y1:
                return []
            W, H = p.width, p.height
            nx0, nx1 = 2.0 * x0 / W - 1.0, 2.0 * (x1 + 1) / W - 1.0
            ny0, ny1 = 1.0 - 2.0 * (y1 + 1) / H, 1.0 - 2.0 * y0 / H
            planes = np.array([M[0] - nx0 * M[3], nx1 * M[3] - M[0], M[1] - ny0 * M[3], ny1 * M[3] - M[1],
                               M[3] + M[2]], np.float64)
        cl = [k for k in self.clusters if k[2] > k[1] and k[0] != p.exclude_shape]
        if not cl:
            return []
        # vectorised over clusters (this ran per cluster in Python: seconds of setup for the
        # sphere scenes' thousands of clusters x passes); the same float64 tests
        si = np.array([k[0] for k in cl])
        t0s = np.array([k[1] for k in cl])
        t1s = np.array([k[2] for k in cl])
        hidden = np.zeros(len(cl), bool)
        cull = np.asarray(p.cull_np, bool)[si]
        if cull.any():
            bf = self._back_facing_all(p)
            front = np.concatenate([[0], np.cumsum(~bf)])  # front-or-edge-on triangles so far
            hidden |= cull & (front[t1s] - front[t0s] == 0)
        C = np.array([k[3] for k in cl], np.float64).reshape(-1, 3)
        R = np.array([k[4] for k in cl], np.float64)
        slack = R * 1.001 + 1e-6 * (1 + np.abs(C).max(axis=1))
        if p.plane is not None:
            # a planar pass keeps fragments on one side of its mirror's plane only
            n, d, side = p.plane
            hidden |= (C @ np.asarray(n, np.float64) - d) * side < -slack
        if clip_near:
            for pl in planes:
                nrm = float(np.linalg.norm(pl[:3]))
                if nrm > 0:
                    hidden |= (C @ pl[:3] + pl[3]) / nrm < -slack
        out = []
        for (_, t0, t1, _, _), h in zip(cl, hidden):
            if h:
                continue
            if out and out[-1][1] == t0:
                out[-1] = (out[-1][0], t1)
            else:
                out.append((t0, t1))
        return out

    def _back_facing_all(self, p: _Pass) -> np.ndarray:
        """Per triangle: a back face bin_kernel culls in pass p (the test of _back_facing, for
        every triangle at once)."""
        if getattr(self, "_tri_geom", None) is None:  # pass-independent: once per setup
            q = self.pos_np[self.tri_np]
            self._tri_geom = (np.cross(q[:, 1] - q[:, 0], q[:, 2] - q[:, 0]), (q[:, 0] + q[:, 1] + q[:, 2]) / 3.0)
        nrm, centroid = self._tri_geom
        if p.ortho:
            v = np.broadcast_to(np.array([p.cull_fwd[0], p.cull_fwd[1], p.cull_fwd[2]], np.float64), nrm.shape)
        else:
            v = centroid - np.array([p.cull_eye[0], p.cull_eye[1], p.cull_eye[2]], np.float64)
        dv = (nrm * v).sum(1)
        return (dv > 0) & (dv * dv > 1e-4 * (nrm * nrm).sum(1) * (v * v).sum(1))

    def _cull_flags(self, scene) -> None:
        """Per pass, the shapes whose back faces may be culled: a tessellated sphere, or a mesh
        that is closed and oriented outward (``closed_outward``), seen from outside its bounding
        sphere so that no near plane cuts it and, in a planar pass, not crossing the mirror's
        plane (the user clip plane would open it). A ray from outside a closed surface enters
        it through a front face before it can meet a back face, so a back face never shows."""
        from rastray.scenes import Sphere

        cam = self.scene.camera
        t = np.tan(np.radians(cam.fov_y) * 0.5)
        main_k = float(np.sqrt(1.0 + t * t * (1.0 + (cam.width / cam.height) ** 2)))
        for p in self.passes:
            eye = np.array([p.eye[0], p.eye[1], p.eye[2]], np.float64)
            fwd = np.zeros(3)
            if p.kind == "shadow" and p.ortho:
                fwd = np.asarray(p.fwd, np.float64)
            if p.plane is not None:
                n, d, _ = p.plane
                eye = eye - 2.0 * (float(n @ eye) - d) * np.asarray(n, np.float64)
            # how far from the eye the near plane can cut, inside the view's frustum
            k = main_k if p.kind in ("main", "planar") else float(np.sqrt(3.0))
            flags = np.zeros(max(1, len(scene.shapes)), np.int32)
            for si, shp in enumerate(scene.shapes):
                if isinstance(shp, Sphere):
                    c, radius = np.asarray(shp.center, np.float64), float(shp.radius)
                elif self._closed[si]:
                    c, radius = np.asarray(self.shape_bounds[si][0], np.float64), float(self.shape_bounds[si][1])
                else:
                    continue
                if self.settings.clipping != "near":
                    continue  # clipping='none' shows what w <= 0 does to every face: keep them
                ok = p.ortho == 1 or np.linalg.norm(c - eye) > radius * (1 + 1e-6) + p.near * k
                if p.plane is not None:
                    n, d, _ = p.plane
                    ok = ok and abs(float(n @ c) - d) > radius * (1 + 1e-6)
                flags[si] = int(ok)
            p.cull = wp.array(flags, dtype=wp.int32)
            p.cull_np = flags
            p.cull_eye = wp.vec3(*[float(v) for v in eye])
            p.cull_fwd = wp.vec3(*[float(v) for v in fwd])

    def _build_geometry(self, scene) -> None:
        s = self.settings
        pos, nrm, uv, col, tri, tshape, tprim, tfn = [], [], [], [], [], [], [], []
        kind, has_uv, centre, mirror_of = [], [], [], []
        bounds, ntri = [], []  # per shape: bounding sphere, triangle count
        clusters = []  # (shape, t0, t1, centre, radius) in triangle order
        shape_verts = []  # per shape: its vertex range (v0, v1)
        base = 0
        mirror_i = 0
        self._materials = []
        for si, (shp, off) in enumerate(zip(scene.shapes, scene.prim_offsets)):
            if isinstance(shp, Mesh):
                p = shp.positions
                f = shp.indices
                nv = len(p)
                pos.append(p)
                nrm.append(shp.normals if shp.normals is not None else np.zeros((nv, 3)))
                uv.append(shp.uvs if shp.uvs is not None else np.zeros((nv, 2)))
                col.append(shp.colors if shp.colors is not None else np.zeros((nv, 3)))
                tprim.append(off + np.arange(len(f)))
                tfn.append(shp.face_normals())
                kind.append(SMOOTH_MESH if shp.normals is not None else FLAT_MESH)
                has_uv.append(int(shp.uvs is not None))
                centre.append((0.0, 0.0, 0.0))
            else:
                v, f = icosphere(s.tessellation)
                f = f[coherent_order(len(f))]
                nv = len(v)
                pos.append(np.asarray(shp.center) + shp.radius * v)
                nrm.append(v)
                uv.append(np.zeros((nv, 2)))
                col.append(np.zeros((nv, 3)))
                tprim.append(np.full(len(f), off))
                tfn.append(np.zeros((len(f), 3)))
                kind.append(SPHERE)
                has_uv.append(0)
                centre.append(shp.center)
            tri.append(f + base)
            tshape.append(np.full(len(f), si))
            pp = pos[-1]
            lo_, hi_ = pp.min(0), pp.max(0)
            cen = 0.5 * (lo_ + hi_)
            bounds.append((cen, float(np.sqrt(((pp - cen) ** 2).sum(1)).max()) if len(pp) else 0.0))
            # clusters of CLUSTER consecutive triangles, each with its bounding sphere
            t_at = sum(ntri)
            if len(f) >= 8 * CLUSTER:
                for a in range(0, len(f), CLUSTER):
                    q = pp[np.unique(f[a:a + CLUSTER])]
                    qc = 0.5 * (q.min(0) + q.max(0))
                    clusters.append((si, t_at + a, t_at + min(a + CLUSTER, len(f)), qc,
                                     float(np.sqrt(((q - qc) ** 2).sum(1)).max())))
            else:
                clusters.append((si, t_at, t_at + len(f), cen, bounds[-1][1]))
            ntri.append(len(f))
            shape_verts.append((base, base + nv))
            base += nv
            if isinstance(shp.material, Mirror):
                mirror_of.append(mirror_i)
                mirror_i += 1
            else:
                mirror_of.append(-1)
        g = Geometry()
        g.pos = _arr(np.concatenate(pos).astype(np.float32), wp.vec3)
        self.pos64 = _arr(np.concatenate(pos).astype(np.float64), wp.vec3d)
        g.nrm = _arr(np.concatenate(nrm).astype(np.float32), wp.vec3)
        g.uv = _arr(np.concatenate(uv).astype(np.float32), wp.vec2)
        g.col = _arr(np.concatenate(col).astype(np.float32), wp.vec3)
        g.tri = _arr(np.concatenate(tri).astype(np.int32), wp.vec3i)
        g.tri_shape = _arr(np.concatenate(tshape).astype(np.int32), wp.int32)
        g.tri_prim = _arr(np.concatenate(tprim).astype(np.int32), wp.int32)
        g.tri_fn = _arr(np.concatenate(tfn).astype(np.float32), wp.vec3)
        g.shape_kind = _arr(np.array(kind, np.int32), wp.int32)
        g.shape_has_uv = _arr(np.array(has_uv, np.int32), wp.int32)
        g.shape_center = _arr(np.array(centre, np.float32), wp.vec3)
        g.shape_mirror = _arr(np.array(mirror_of, np.int32), wp.int32)
        self.geo = g
        self.shape_bounds = bounds
        self._closed = [isinstance(shp, Mesh) and closed_outward(shp.positions, shp.indices)
                        for shp in scene.shapes]
        self.clusters = clusters
        self.pos_np = np.concatenate(pos).astype(np.float32).astype(np.float64)  # as the device has them
        self._tri_geom = None  # per-triangle normals and centroids, made on first use
        self.tri_np = np.concatenate(tri).astype(np.int64)
        ends = np.cumsum([0] + ntri)
        self.shape_tris = [(int(a), int(b)) for a, b in zip(ends[:-1], ends[1:])]
        self.nverts = base
        self.shape_verts = shape_verts
        self.ntris = int(g.tri.shape[0])

    def _build_materials(self, scene) -> None:
        self.mats = make_materials(F32, scene)  # the shared table: row i = shape i

    def _build_lights(self, scene, faces, face0, sm_depth) -> None:
        s = self.settings
        self.lights = make_lights(F32, scene)
        sm = ShadowMaps()
        sm.face0 = _arr(np.array(face0, np.int32), wp.int32)
        sm.sm_mat = _arr(np.array([f["matrix"] for f in faces], np.float32).reshape(-1, 4, 4), wp.mat44)
        sm.sm_eye = _arr(np.array([f["eye"] for f in faces], np.float32).reshape(-1, 3), wp.vec3)
        sm.sm_fwd = _arr(np.array([f["fwd"] for f in faces], np.float32).reshape(-1, 3), wp.vec3)
        sm.sm_texel = _arr(np.array([f["texel"] for f in faces], np.float32), wp.float32)
        sm.sm_size = s.shadow_map_size
        sm.sm_depth = sm_depth
        sm.bias = float(s.shadow_bias)
        sm.pcf = int(s.pcf)
        nf = max(1, len(faces))
        sm.tiles = tiles = -(-s.shadow_map_size // TILE)
        sm.stamp = wp.zeros(1, dtype=wp.int32)
        sm.texel_mark = wp.zeros(1, dtype=wp.int32)  # allocated once texel marks are chosen
        sm.row_mark = wp.zeros(1, dtype=wp.int32)
        sm.tile_mark = wp.zeros(nf * tiles * tiles, dtype=wp.int32)
        self.tile_list = wp.zeros(nf * tiles * tiles, dtype=wp.int32)
        self.tile_count = wp.zeros(nf * tiles, dtype=wp.int32)
        sm.face_full = wp.zeros(nf, dtype=wp.int32)
        self.maps = sm
        self.stamp_np = sm.stamp.numpy()  # a view on the CPU: the host counts frames here
        self.face_full_np = sm.face_full.numpy()

    # ------------------------------------------------------------------ render
    def _bin(self, p: _Pass, t0: int, t1: int, rect=None) -> None:
        g = self.geo
        rect = rect if rect is not None else p.scissor
        x0, y0, x1, y1 = rect if rect is not None else (0, 0, p.width - 1, p.height - 1)
        replay(self.cmds, ("bin", id(p), t0, t1, x0, y0, x1, y1), p.bin_k, t1 - t0, lambda: [
            p.rclip, g.tri, g.tri_shape, int(p.exclude_shape), p.width, p.height, int(x0), int(y0),
            int(x1), int(y1), g.pos, p.cull, p.cull_eye, p.ortho, p.cull_fwd, p.centred, int(t0),
            p.rows])

    def _stencil(self, p: _Pass, i: int) -> None:
        """Band i of planar pass p's stencil (``reflections.stencil``): the pixels where its
        parent's samples lie on its mirror, and their box (``p.live``; None: nothing of p, nor
        of its children, shows in the band)."""
        q = p.parent
        b, y0, y1 = p.bands[i]
        qb = q.bands[i][0]
        if q.kind == "planar" and q.live.get(qb) is None:
            p.live[b] = None
            return
        replay(self.cmds, ("stencil", id(p), b), stencil, 1, lambda: [
            q.target.tbuf, q.mask if q.kind == "planar" else self.dummy_i, self.sbox,
            qb if q.kind == "planar" else -1, q.rows, p.mirror_tris, self.geo.tri_shape,
            int(p.mirror_shape), p.target.S, self.spp, p.width, y0, y1, p.mask, p.target.zbuf,
            p.target.tbuf, b])
        by0, by1, bx0, bx1 = (int(v) for v in self.sbox_np[b])
        p.live[b] = (by0, by1 + 1, bx0, bx1) if by0 <= by1 else None

    def _live_rows(self, p: _Pass, band, y0: int, y1: int):
        """Rows [y0, y1) of a band of p that its later launches cover: all for the main view and
        cube-map faces; for a planar pass those inside its stencil's box (None: no row)."""
        if p.kind != "planar":
            return y0, y1
        box = p.live.get(band if isinstance(band, int) else band[0])
        if box is None or max(y0, box[0]) >= min(y1, box[1]):
            return None
        return max(y0, box[0]), min(y1, box[1])

    def _raster(self, p: _Pass, band: int, y0: int, y1: int) -> None:
        g = self.geo
        tgt = p.target
        if p.plane is not None:
            # the stencil cleared the pixels it marked (the only ones drawn and read)
            box = p.live.get(band)
            if box is None:
                return
            n, d, side = p.plane
            tgt.raster(p.raster_k, p.rclip, g.tri, p.rows, g.pos, box[0], box[1], near=p.near,
                       far=p.far, stats=self.stats_arr, band=band, zfromw=1, plane=(*n, d),
                       plane_side=side, plane_eps=p.plane_eps, ranges=p.ranges, mask=p.mask,
                       mask0=0, cols=box[2:])
            return
        if p.kind != "aux":  # cube-map texels: cleared by the mirror requests that mark them
            tgt.clear(y0, y1)
        tgt.raster(p.raster_k, p.rclip, g.tri, p.rows, g.pos, y0, y1, near=p.near, far=p.far,
                   stats=self.stats_arr, band=band, zfromw=1, ranges=p.ranges,
                   mask=self.mirrors.cube_mask, mask0=p.mask0,
                   bary=int(p.kind != "main" or p.rows_k is None))  # (the row shading reads no weights)

    def _requests(self, p: _Pass, band: int, y0: int, y1: int) -> None:
        tgt = p.target
        rows = self._live_rows(p, band, y0, y1)
        if rows is None:
            return
        y0, y1 = rows
        if not self.maps.texel_level and ROW_REQUESTS:  # rectangles: a thread per row, by runs
            spp = self.spp if p.kind != "aux" else 1
            replay(self.cmds, ("rreq", id(p), band, self.sm_margin, y0, y1), shadow_request_rows, (y1 - y0) * spp, lambda: [
                self.geo, self.lights, self.maps, tgt.tbuf, tgt.bbuf, tgt.S, spp, p.width, y0,
                self.sm_margin, band, self.nfaces, self.rects,
                p.mask if p.kind == "planar" else self.mirrors.cube_mask, p.mask0 if p.kind == "planar" else -1])
            return
        replay(self.cmds, ("req", id(p), band, self.sm_margin, y0, y1), self.request_k, (y1 - y0) * p.width, lambda: [
            self.geo, self.mats, self.lights, self.maps, tgt.tbuf, tgt.bbuf, tgt.S,
            self.spp if p.kind != "aux" else 1, p.width, y0, self.sm_margin, band, self.nfaces,
            self.rects, p.mask if p.kind == "planar" else self.mirrors.cube_mask, p.mask0, p.look, 0])

    def _mirror_requests(self, band: int, y0: int, y1: int) -> None:
        p = self.main
        tgt = p.target
        slot = [b[0] for b in p.bands].index(band)  # its list of marked texels
        replay(self.cmds, ("mreq", band), p.request_k, (y1 - y0) * p.width, lambda: [
            self.geo, self.mats, self.mirrors, tgt.tbuf, tgt.bbuf, tgt.S, self.spp, p.width, y0,
            p.eye, slot])

    def _cube_lists(self) -> None:
        """One list of marked cube-map texels per main-view band (``Mirrors.cube_list``): a
        band marks at most 16 texels per sample (``reflections.cube_request``) and each texel
        once, so list_cap bounds it."""
        m = self.mirrors
        if not self.cube_list:
            return
        n = len(self.main.bands)
        most = max(y1 - y0 for _, y0, y1 in self.main.bands) * self.main.width * self.spp
        m.list_cap = int(min(m.cube_rgb.shape[0], 16 * most))
        m.cube_list = wp.zeros(n * m.list_cap, dtype=wp.int32)
        m.cube_count = wp.zeros(n, dtype=wp.int32)
        self.cube_count_np = m.cube_count.numpy()  # a view on the CPU: the host reads counts
        self.cmds.clear()  # (the recorded launches hold the Mirrors struct)
        self.main.target.cmds.clear()
        for p in self.passes:
            if p.target is not None:
                p.target.cmds.clear()

    def _cube_requests(self, slot: int) -> None:
        """The shadow requests of the cube maps' texels in list ``slot``: a thread each."""
        m = self.mirrors
        aux = [p for p in self.passes if p.kind == "aux"]
        rect_slot = aux[slot % len(aux)].bands[0][0]  # (a face's band: its rectangle row)
        replay(self.cmds, ("creq", slot, self.sm_margin), self.request_k, int(self.cube_count_np[slot]), lambda: [
            self.geo, self.mats, self.lights, self.maps, m.cube_tbuf, self.cube_bbuf, 1, 1,
            m.cube_size, 0, self.sm_margin, rect_slot, self.nfaces, self.rects, m.cube_list,
            slot * m.list_cap, self.cube_look, 1], dim_varies=True)

    def _cube_shade(self, slot: int) -> None:
        """Shading of the cube maps' texels in list ``slot``, every face at once."""
        m = self.mirrors
        p = next(q for q in self.passes if q.kind == "aux")  # (one shading kernel for all faces)
        replay(self.cmds, ("cshade", slot), p.shade_k, int(self.cube_count_np[slot]), lambda: [
            self.geo, self.mats, self.lights, self.maps, m, m.cube_zbuf, m.cube_tbuf, self.cube_bbuf,
            p.clip, 1, 1, 0, m.cube_size, 0, p.eye, wp.vec4(0.0, 0.0, 0.0, 0.0), p.near, p.far,
            m.cube_rgb, self.dummy_v, self.dummy_f, self.dummy_v, self.dummy_i, m.cube_list,
            slot * m.list_cap, self.cube_look, 0], dim_varies=True)

    def _shadow(self, p: _Pass, band: int, rect, y0: int, y1: int, full: int) -> None:
        w = p.width
        m = self.maps
        if full:  # every texel may be read; otherwise the requests cleared those read
            p.zbuf[y0 * w:y1 * w].fill_(float("inf"))
        for t0, t1 in p.ranges:
            replay(self.cmds, ("shadow", id(p), band, rect, y0, y1, t0, full), p.raster_k, t1 - t0, lambda: [
                p.clip, self.geo.tri, p.rows, w, p.height, int(rect[0]), int(rect[2]), y0, y1,
                p.near, p.far, p.ortho, p.zbuf, self.stats_arr, band, int(t0), p.texel_mark, p.row_mark,
                p.tile_list, p.tile_count, m.stamp, int(full), m.tiles])

    def _shade(self, p: _Pass, band, y0: int, y1: int) -> None:
        g = self.geo
        tgt = p.target
        rows = self._live_rows(p, band, y0, y1)
        if rows is None:
            return
        y0, y1 = rows
        main = p.kind == "main"
        plane = wp.vec4(0.0, 0.0, 0.0, 0.0)
        if p.plane is not None:
            n, d, _ = p.plane
            plane = wp.vec4(float(n[0]), float(n[1]), float(n[2]), float(d))
        S = tgt.S
        if main and p.rows_k is not None:  # unlit flat meshes: a thread per row (shade.py)
            replay(self.cmds, ("shade", id(p), band, y0, y1), p.rows_k, y1 - y0, lambda: [
                g, self.mats, tgt.zbuf, tgt.tbuf, p.width, y0, p.near, p.far, p.rgb, self.depth,
                self.normal, self.prim])
            return
        replay(self.cmds, ("shade", id(p), band, y0, y1), p.shade_k, (y1 - y0) * p.width, lambda: [
            g, self.mats, self.lights, self.maps, self.mirrors, tgt.zbuf, tgt.tbuf, tgt.bbuf, p.clip,
            S, self.spp if p.kind != "aux" else 1, self.aov_slot if main else 0, p.width, y0,
            p.eye, plane, p.near, p.far, p.rgb,
            p.srgb if p.kind == "planar" else self.dummy_v,
            self.depth if main else self.dummy_f, self.normal if main else self.dummy_v,
            self.prim if main else self.dummy_i,
            p.mask if p.kind == "planar" else self.mirrors.cube_mask, p.mask0, p.look, p.node])

    def _tile_lists(self, p: _Pass) -> None:
        m = self.maps
        replay(self.cmds, ("tiles", id(p)), tile_lists, m.tiles, lambda: [
            p.tile_mark, m.stamp, m.tiles, p.tile_list, p.tile_count])

    @staticmethod
    def _call(fn, *args) -> None:
        fn(*args)

    def _transform(self, p: _Pass) -> None:
        for v0, v1 in p.vranges:  # the vertices of the shapes its triangles use
            replay(self.cmds, ("tf", id(p), v0), transform_vertices, v1 - v0,
                   lambda: [self.geo.pos, p.matrix, p.clip, int(v0)])
            if p.clip64 is not None:
                replay(self.cmds, ("tf64", id(p), v0), transform_vertices64, v1 - v0,
                       lambda: [self.pos64, p.matrix64, p.clip64, int(v0)])

    def _run(self, fn, jobs, serial: bool) -> None:
        if serial or len(jobs) == 1:
            for j in jobs:
                fn(*j)
        elif jobs:
            self.pool.map(lambda j: fn(*j), jobs)

    def _raster_views(self, i: int) -> None:
        """Band i of every band view, rasterised: the main view, then each planar pass inside
        its stencil (made from its parent's samples of the same rows: parents come first)."""
        for p in self.band_views:
            if p.kind == "planar":
                self._stencil(p, i)
            self._raster(p, *p.bands[i])

    def _band(self, i: int, raster: bool, requests: bool, shade: bool) -> None:
        """Band i of every band view (the main view and the planar passes) in one job: raster
        (clear and stencils included), shadow requests, shading (deepest planar passes first,
        the main view last: a mirror's sample reads its pass's), as asked; no barrier between
        them (a band reads and writes only its own rows of each view)."""
        if raster:
            self._raster_views(i)
        if requests:
            for p in self.band_views:
                self._requests(p, *p.bands[i])
        if shade:
            for p in reversed(self.band_views):
                self._shade(p, *p.bands[i])

    def _shade_rows(self, i: int, h: int) -> None:
        """Part h of ``shade_split`` of band i, shaded for every band view (deepest first)."""
        for p in reversed(self.band_views):
            b, y0, y1 = p.bands[i]
            rows = split_rows(y1 - y0, self.shade_split)
            if h < len(rows):
                self._shade(p, (b, h), y0 + rows[h][0], y0 + rows[h][1])

    def render(self, serial: bool = False) -> None:
        """Views first (raster only; the main view before the cube-map faces, which draw only
        the texels its mirrors read), then each shadow-map face only inside the texels their
        samples can look up, then shading: cube-map faces and planar passes, the main view.
        Without cube maps the views go band by band (``_band``): without shadows too, a band
        is rasterised and shaded in one job (one stage for the whole frame after the bins)."""
        self._run(self._transform, [(p,) for p in self.passes if p.vranges], serial or self.serial_tf)
        self.stats_arr.zero_()
        views = [p for p in self.passes if p.kind != "shadow"]
        shadows = [p for p in self.passes if p.kind == "shadow"]
        self._run(self._bin, [(p, *c) for p in views for c in p.chunks], serial or self.serial_bin)
        nbands = len(self.main.bands)
        if self.fused and not shadows:
            self._run(self._band, [(i, True, False, True) for i in range(nbands)], serial)
            self._rendered = True
            return
        if shadows:
            self.rects.fill_(wp.vec4i(1 << 30, 1 << 30, -1, -1))
            self.stamp_np[0] += 1  # this frame's marks (stamps: nothing to clear)
        if self.fused:
            self._run(self._band, [(i, True, True, False) for i in range(nbands)], serial)
        elif self.cube_list:
            # the main view first: the cube-map texels its mirrors read are the only ones the
            # cube-map faces rasterise and shade
            self._run(self._raster_views, [(i,) for i in range(nbands)], serial)
            self.mirrors.cube_mask.zero_()
            self.mirrors.cube_count.zero_()
            self._run(self._mirror_requests, self.main.bands, serial)
            aux = [p for p in views if p.kind == "aux"]
            self._run(self._raster, [(p, *b) for p in aux for b in p.bands], serial)
        else:
            self._run(self._raster_views, [(i,) for i in range(nbands)], serial)
        if shadows:
            if not self.fused:
                jobs = [(self._requests, p, *b) for p in views if p.kind != "aux" for b in p.bands]
                jobs += [(self._cube_requests, i) for i in range(len(self.cube_count_np) if self.cube_list else 0)]
                self._run(self._call, jobs, serial)
            r = self.rects.numpy().reshape(-1, len(shadows), 4)
            lo, hi = r[..., :2].min(0), r[..., 2:].max(0)
            self.face_rects = [(int(lo[f, 0]), int(lo[f, 1]), int(hi[f, 0]), int(hi[f, 1]))
                               if hi[f, 0] >= 0 else None for f in range(len(shadows))]
            live = [(p, rc) for p, rc in zip(shadows, self.face_rects) if rc is not None]
            # one stage: the faces' bins and (texel marks) their lists of marked tiles
            jobs = [(self._bin, p, *c, rc) for p, rc in live for c in p.chunks]
            if self.maps.texel_level:
                jobs += [(self._tile_lists, p) for p, _ in live]
            self._run(self._call, jobs, serial or self.serial_shadow_bin)
            jobs = []
            total = sum(rc[3] + 1 - rc[1] for _, rc in live)
            stamp = int(self.stamp_np[0])
            for fi, (p, rc) in enumerate(zip(shadows, self.face_rects)):
                if rc is None:
                    continue
                # dense reads: whole faces inside the rectangle (no marks)
                full = int(self.face_full_np[fi] == stamp or not self.maps.texel_level)
                # about threads * per jobs over all faces, by rows (each re-walks the triangles)
                parts = min(self.shadow_parts, max(1, round(self.shadow_parts * (rc[3] + 1 - rc[1]) / total)))
                for i, (a, b) in enumerate(split_rows(rc[3] + 1 - rc[1], parts)):
                    jobs.append((p, self.shadow_band0 + fi * self.shadow_parts + i, rc,
                                 rc[1] + a, rc[1] + b, full))
            self._run(self._shadow, jobs, serial)
        if self.fused:
            # shading alone: finer bands from the queue (no per-band triangle walk here)
            self._run(self._shade_rows, [(i, h) for i in range(nbands) for h in range(self.shade_split)], serial)
        else:
            # cube-map faces with the deepest planar passes, then each shallower level (a
            # level's mirrors read the next level's passes), then the main view
            # (never the main view with them: its mirrors read what they write)
            jobs = [(self._cube_shade, i) for i in range(len(self.cube_count_np) if self.cube_list else 0)]
            for level in range(self.levels, 0, -1):
                jobs += [(self._shade, p, *b) for p in self.band_views if p.level == level for b in p.bands]
                self._run(self._call, jobs, serial)
                jobs = []
            self._run(self._call, jobs, serial)
            self._run(self._shade, [(self.main, *b) for b in self.main.bands], serial)
        self._rendered = True

    def frame(self) -> Frame:
        if not self._rendered:
            raise RenderError("frame() before render()")
        cam = self.scene.camera
        H, W = cam.height, cam.width
        return Frame(rgb=self.main.rgb.numpy().reshape(H, W, 3).astype(np.float32),
                     depth=self.depth.numpy().reshape(H, W).astype(np.float32),
                     normal=self.normal.numpy().reshape(H, W, 3).astype(np.float32),
                     prim_id=self.prim.numpy().reshape(H, W).astype(np.int32)).check(W, H)

    def stats(self) -> dict:
        st = self.stats_arr.numpy().reshape(-1, 4).sum(0) if self._rendered else np.zeros(4, int)
        return {"triangles": self.ntris, "passes": len(self.passes),
                "shadow_faces": sum(p.kind == "shadow" for p in self.passes),
                "cube_faces": sum(p.kind == "aux" for p in self.passes),
                "planar_passes": sum(p.kind == "planar" for p in self.passes),
                "planar_pixels": self._planar_pixels() if self._rendered else 0,
                "triangles_clipped": int(st[0]), "triangles_dropped": int(st[1]),
                "fragments": int(st[2]), "features": sorted(self.features)}

    def _planar_pixels(self) -> int:
        """Pixels the planar passes drew in the last frame: their stencils' marks."""
        n = 0
        for p in self.band_views[1:]:
            m = p.mask.numpy()
            n += sum(int(m[box[0] * p.width:box[1] * p.width].sum()) for box in p.live.values() if box)
        return n

    def close(self) -> None:
        pool = getattr(self, "pool", None)
        if pool is not None:
            pool.close()
            self.pool = None
