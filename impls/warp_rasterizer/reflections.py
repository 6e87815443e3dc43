"""Mirrors, the rasterizer's way.

* planar mirror (a planar mesh): the scene is rendered again with every vertex reflected across
  the mirror's plane (same camera, same samples), keeping only fragments on the camera's side of
  the plane (a user clip plane). The reflected ray of a primary sample on the mirror passes
  through the same sample of that render, so the result is exact up to resolution and sampling;
  the shading of those fragments uses the un-reflected point and the mirrored view direction.
  Recursively, to ``max_depth`` bounces (the raytracer's count: a path needing more is black):
  a pass for the path of mirrors a, b, ... renders the scene moved by R_a R_b ... (each R a
  reflection), clipped by the last mirror's plane alone (a straight line crosses it once, so
  everything nearer than that mirror on the virtual ray is on the other side), seen from the
  virtual eye (R_b R_a)(eye) for culling and shading; a mirror seen in a pass of depth k reads
  the pass of its path extended by itself at the same sample (``Mirrors.child``). Each pass is
  drawn only where its parent's samples hit its mirror: ``stencil`` marks those pixels per
  row band (the pass's per-pixel mask, the stencil, and its bounding box, the scissor), the
  raster writes only masked pixels inside the box, shading and shadow requests run on the
  box's rows and skip unmasked pixels, and a band whose box is empty does nothing for the
  pass or its children. At setup each pass gets a static scissor, its mirror's projected box
  in the parent's (``mirror_rect``): clusters and bins outside it are culled, and a
  pass whose mirror the parent cannot show is dropped with its children. So a level costs
  the pixels and triangles the mirrors before it show of it.
* curved mirror (a sphere or a non-planar mesh): an environment cube map (6 x cube_map_size^2,
  1 sample per texel) rendered from the mirror's centre without the mirror itself, looked up
  bilinearly (per face, clamped) in the reflected direction. It ignores parallax: the error
  grows with the mirror's size relative to the distance of what it reflects. That is the point.
  Only one level, from the main view: a mirror seen in a cube map, and a curved mirror seen in
  a planar reflection, render black (a cube map per reflected view is not done).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from rastray.impls.base import RenderError

from .vertex import reflection

# planar passes (paths of mirrors) one frame may need: each holds a full visibility buffer, so
# beyond this (mirrors that see each other, a large max_depth) setup fails rather than swap
MAX_PLANAR_PASSES = 64

MIRROR_BLACK, MIRROR_PLANAR, MIRROR_CUBE = 0, 1, 2  # Mirrors.kind: how a mirror is drawn


@wp.struct
class Mirrors:
    kind: wp.array(dtype=wp.int32)        # per mirror: MIRROR_BLACK | MIRROR_PLANAR | MIRROR_CUBE
    slot: wp.array(dtype=wp.int32)        # cube-map index (MIRROR_CUBE)
    count: int                            # mirrors in the scene
    child: wp.array(dtype=wp.int32)       # [node * count + mirror]: the planar buffer a sample of
                                          # view node (0 main, 1 + k planar pass k) on that
                                          # mirror reads, -1: black (depth exhausted)
    npix: int                             # samples per planar buffer (H * W * S)
    planar_rgb: wp.array(dtype=wp.vec3)   # planar buffers, per sample of the main view
    cube_rgb: wp.array(dtype=wp.vec3)     # cube maps, 6 faces of size * size each
    cube_mat: wp.array(dtype=wp.mat44)    # world -> clip per face
    cube_center: wp.array(dtype=wp.vec3)
    cube_size: int
    cube_mask: wp.array(dtype=wp.int32)   # per texel: 1 when a lookup of this frame reads it
    cube_zbuf: wp.array(dtype=wp.float64) # the faces' visibility buffers (cleared where marked)
    cube_tbuf: wp.array(dtype=wp.int32)
    # the texels marked this frame, listed per band of the mirror requests (cube_request): the
    # cube maps' shadow requests and shading run a thread per listed texel, not per texel
    cube_list: wp.array(dtype=wp.int32)   # band b's k-th mark: [b * list_cap + k] (texel index)
    cube_count: wp.array(dtype=wp.int32)  # per band: its marks (the host zeroes them per frame)
    list_cap: int                         # per band: >= its marks (16 per sample, or every texel)


def mirror_plane(mesh) -> tuple[np.ndarray, float]:
    """(unit normal, d) of a planar mesh's plane dot(n, x) = d."""
    fn = mesh.face_normals()
    n = fn[np.argmax(np.linalg.norm(fn, axis=1))]
    return n, float(n @ mesh.positions.mean(axis=0))


def mirror_centre(shape) -> tuple[np.ndarray, float]:
    """(centre, radius) a cube map is rendered from: a sphere's centre, or a mesh's bbox centre."""
    if hasattr(shape, "radius"):
        return np.asarray(shape.center, np.float64), float(shape.radius)
    lo, hi = shape.bounds()
    return 0.5 * (lo + hi), 0.5 * float(np.linalg.norm(hi - lo))


@dataclass(frozen=True)
class PlanarPath:
    """One planar pass: the path of mirrors (shape indices) a ray takes to reach what it draws."""
    path: tuple          # mirror shapes, in the order the ray meets them
    parent: int          # the view whose samples on path[-1] read this pass: 0 main, k: pass k - 1
    matrix: np.ndarray   # world -> the pass's world: R_path[0] ... R_path[-1] (4 x 4)
    eye: np.ndarray      # the parent's virtual eye (the camera seen through path[:-1])
    veye: np.ndarray     # this pass's virtual eye: eye reflected across path[-1]
    plane: tuple         # (n, d, side): path[-1]'s plane and the side fragments are kept on
    scissor: tuple       # pixels (x0, y0, x1, y1) the parent can show path[-1] in; None: all

    @property
    def level(self) -> int:
        return len(self.path)

    @property
    def shape(self) -> int:
        return self.path[-1]


def mirror_rect(corners, clip_matrix, width: int, height: int, limit):
    """The pixels (x0, y0, x1, y1) where a view (world -> clip ``clip_matrix``) can show the
    triangles ``corners`` (T, 3, 3): their clip-space corners clipped to the near plane
    (z + w >= 0, Sutherland-Hodgman), projected, boxed with a 2-pixel margin, inside ``limit``
    (None: the view). Empty (x0 > x1) when nothing is in front of the near plane."""
    c = np.concatenate([corners, np.ones(corners.shape[:2] + (1,))], -1) @ np.asarray(clip_matrix).T
    pts = []
    for tri in c:
        d = tri[:, 2] + tri[:, 3]
        for i in range(3):
            j = (i + 1) % 3
            if d[i] >= 0:
                pts.append(tri[i])
            if (d[i] >= 0) != (d[j] >= 0):
                pts.append(tri[i] + (tri[j] - tri[i]) * (d[i] / (d[i] - d[j])))
    pts = np.array([v for v in pts if v[3] > 0])
    if not len(pts):
        return (1, 1, 0, 0)
    W, H = width, height
    x = np.clip((pts[:, 0] / pts[:, 3] * 0.5 + 0.5) * W, -4, W + 4)
    y = np.clip((0.5 - 0.5 * pts[:, 1] / pts[:, 3]) * H, -4, H + 4)
    lim = limit if limit is not None else (0, 0, W - 1, H - 1)
    return (max(int(np.floor(x.min())) - 2, lim[0]), max(int(np.floor(y.min())) - 2, lim[1]),
            min(int(np.floor(x.max())) + 2, lim[2]), min(int(np.floor(y.max())) + 2, lim[3]))


def planar_paths(scene, planar: list, max_depth: int, view_proj=None) -> list:
    """The planar passes for ``max_depth`` bounces, breadth first (the first level in the order
    of ``planar``, the mirrors drawn as planar): each pass's path extended by every other planar
    mirror that has a point on its kept side (one a pass clips away entirely is never seen in
    it; a plane never sees itself). Kept side: the virtual eye's (the reflected ray arrives from
    it: it lies on the ray's line before the mirror, which the line crosses once). With the
    camera's ``view_proj`` (near-plane clipping), each pass gets its scissor (``mirror_rect``
    of its mirror in the parent pass, inside the parent's), and a mirror the parent cannot show
    (empty scissor) gets no pass, nor its children."""
    if max_depth < 1 or not planar:
        return []
    cam = scene.camera
    eye = np.asarray(cam.eye, np.float64)
    planes = {si: mirror_plane(scene.shapes[si]) for si in planar}
    # as the device holds them (float32)
    corners = {si: np.asarray(scene.shapes[si].positions, np.float32).astype(np.float64)[
        np.asarray(scene.shapes[si].indices)] for si in planar}

    def path(prefix, parent, matrix, e, si, limit):
        rect = None
        if view_proj is not None:
            rect = mirror_rect(corners[si], view_proj @ matrix, cam.width, cam.height, limit)
            if rect[0] > rect[2] or rect[1] > rect[3]:
                return None
        n, d = planes[si]
        side = 1.0 if float(n @ e) - d >= 0 else -1.0
        r = reflection(n, d)
        return PlanarPath(prefix + (si,), parent, matrix @ r, e, r[:3, :3] @ e + r[:3, 3], (n, d, side),
                          rect)

    out = [nd for nd in (path((), 0, np.eye(4), eye, si, None) for si in planar) if nd is not None]
    level = list(range(len(out)))
    for _ in range(1, max_depth):
        nxt = []
        for q in level:
            a = out[q]
            n, d, side = a.plane
            for si in planar:
                if si == a.shape or float(((scene.shapes[si].positions @ n - d) * side).max()) <= 0.0:
                    continue
                nd = path(a.path, q + 1, a.matrix, a.veye, si, a.scissor)
                if nd is None:
                    continue
                out.append(nd)
                nxt.append(len(out) - 1)
                if len(out) > MAX_PLANAR_PASSES:
                    raise RenderError(
                        f"max_depth={max_depth}: the planar mirrors need more than {MAX_PLANAR_PASSES} "
                        f"reflection passes (paths of up to {a.level + 1} mirrors): lower max_depth")
        level = nxt
    return out


@wp.func
def cube_texel(m: Mirrors, slot: int, r: wp.vec3):
    """Where direction r is read: (first texel of its face, x, y of the bilinear footprint's
    top-left texel (unclamped), fx, fy)."""
    ax = int(0)
    if wp.abs(r[1]) > wp.abs(r[0]):
        ax = 1
    if wp.abs(r[2]) > wp.abs(r[ax]):
        ax = 2
    face = 2 * ax
    if r[ax] < 0.0:
        face = face + 1
    q = m.cube_center[slot] + r
    c = wp.mul(m.cube_mat[slot * 6 + face], wp.vec4(q[0], q[1], q[2], 1.0))
    size = m.cube_size
    fs = float(size)
    tx = (c[0] / c[3] * 0.5 + 0.5) * fs - 0.5
    ty = (0.5 - 0.5 * c[1] / c[3]) * fs - 0.5
    x0 = int(wp.floor(tx))
    y0 = int(wp.floor(ty))
    fx = tx - float(x0)
    fy = ty - float(y0)
    base = (slot * 6 + face) * size * size
    return base, x0, y0, fx, fy


@wp.func
def cube_lookup(m: Mirrors, slot: int, r: wp.vec3) -> wp.vec3:
    base, x0, y0, fx, fy = cube_texel(m, slot, r)
    size = m.cube_size
    xa = wp.clamp(x0, 0, size - 1)
    xb = wp.clamp(x0 + 1, 0, size - 1)
    ya = wp.clamp(y0, 0, size - 1)
    yb = wp.clamp(y0 + 1, 0, size - 1)
    top = (1.0 - fx) * m.cube_rgb[base + ya * size + xa] + fx * m.cube_rgb[base + ya * size + xb]
    bot = (1.0 - fx) * m.cube_rgb[base + yb * size + xa] + fx * m.cube_rgb[base + yb * size + xb]
    return (1.0 - fy) * top + fy * bot


@wp.func
def cube_request(m: Mirrors, slot: int, r: wp.vec3, band: int):
    """Mark the texels cube_lookup(m, slot, r) reads (and one around, for safety) as needed, and
    list each new mark in the band's list (a band's launch is serial: a texel is listed once
    per band; two bands may both list it, and both then shade it alike)."""
    base, x0, y0, fx, fy = cube_texel(m, slot, r)
    size = m.cube_size
    for dy in range(-1, 3):
        for dx in range(-1, 3):
            X = wp.clamp(x0 + dx, 0, size - 1)
            Y = wp.clamp(y0 + dy, 0, size - 1)
            i = base + Y * size + X
            if m.cube_mask[i] == 0:
                # first mark this frame: clear the texel (benign race: same values written)
                m.cube_mask[i] = 1
                m.cube_zbuf[i] = wp.float64(1.0e300)  # raster.FAR
                m.cube_tbuf[i] = -1
                k = m.cube_count[band]
                if k < m.list_cap:
                    m.cube_list[band * m.list_cap + k] = i
                    m.cube_count[band] = k + 1


@wp.kernel(enable_backward=False, module="unique")
def stencil(ptbuf: wp.array(dtype=wp.int32), pmask: wp.array(dtype=wp.int32),
            boxes: wp.array(dtype=wp.vec4i), pslot: int, prows: wp.array(dtype=wp.vec4i),
            tris: wp.array(dtype=wp.int32), tri_shape: wp.array(dtype=wp.int32),
            shape: int, S: int, spp: int, width: int, y0: int, y1: int,
            mask: wp.array(dtype=wp.int32), zbuf: wp.array(dtype=wp.float64),
            tbuf: wp.array(dtype=wp.int32), slot: int):
    """One row band of a planar pass's stencil (launched with dim 1: a CPU launch is serial).
    A pixel is marked where a shaded sample of the parent view (ptbuf) lies on the pass's mirror
    ``shape``; the parent is the main view (pslot < 0: every pixel valid) or a planar pass
    (valid only in its box ``boxes[pslot]`` and mask ``pmask``); only where the parent's bins
    (``prows``) put the mirror's triangles ``tris`` is scanned. Writes the mask on every row
    scanned (the rows the pass's later launches may cover), clears the
    marked pixels' visibility samples (nothing else of the pass is read) and stores the marked
    pixels' bounding box (y_lo, y_hi, x_lo, x_hi; empty: y_lo > y_hi) in boxes[slot]."""
    ya = y0
    yb = y1 - 1
    xa = int(0)
    xb = width - 1
    if pslot >= 0:
        pb = boxes[pslot]
        ya = wp.max(ya, pb[0])
        yb = wp.min(yb, pb[1])
        xa = pb[2]
        xb = pb[3]
    # where the parent may show the mirror: its triangles' rows and columns from the bin
    ry0 = int(1 << 30)
    ry1 = int(-1)
    rx0 = int(1 << 30)
    rx1 = int(-1)
    for i in range(tris.shape[0]):
        r = prows[tris[i]]
        if r[1] >= r[0]:
            ry0 = wp.min(ry0, r[0])
            ry1 = wp.max(ry1, r[1])
            rx0 = wp.min(rx0, r[3] & 65535)
            rx1 = wp.max(rx1, r[3] >> 16)
    ya = wp.max(ya, ry0)
    yb = wp.min(yb, ry1)
    xa = wp.max(xa, rx0)
    xb = wp.min(xb, rx1)
    by0 = int(1 << 30)
    by1 = int(-1)
    bx0 = int(1 << 30)
    bx1 = int(-1)
    for y in range(ya, yb + 1):
        for x in range(width):
            pix = y * width + x
            hit = int(0)
            if x >= xa and x <= xb:
                if pslot < 0 or pmask[pix] == 1:
                    for k in range(spp):
                        t = ptbuf[pix * S + k]
                        if t >= 0:
                            if tri_shape[t] == shape:
                                hit = 1
            mask[pix] = hit
            if hit == 1:
                by0 = wp.min(by0, y)
                by1 = wp.max(by1, y)
                bx0 = wp.min(bx0, x)
                bx1 = wp.max(bx1, x)
                for k in range(S):
                    zbuf[pix * S + k] = wp.float64(1.0e300)  # raster.FAR
                    tbuf[pix * S + k] = -1
    boxes[slot] = wp.vec4i(by0, by1, bx0, bx1)
