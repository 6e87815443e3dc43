"""Whitted shading in vectorised numpy around Embree's ray queries (one ``BandTracer`` per process).

The model is the shared one (DESIGN.md, ``impls/warp_raytracer/shade.py``), step for step:

* primary hit through the shared sample positions (``Camera.rays``); miss -> 0;
* hit point on the triangle's plane, ``p = (1-u-v) A + u B + v C`` (Embree's barycentrics are
  Mitsuba's and ours); geometric normal ``ng`` from the float64 positions; shading normal the
  interpolated vertex normal where the mesh has them; uv the interpolated vertex uv, or the
  barycentric ``(u, v)`` where the mesh has none (as Mitsuba does);
* two-sided: the shading normal is flipped toward the incoming ray for shading, never in the
  normal AOV;
* mirror: ``throughput *= tint``, reflect about the shading normal, spawn, up to ``max_depth``
  bounces, 0 beyond;
* lit: per light, ``wi``, ``E`` (point: ``I / r^2``; directional: ``irradiance``), ``cos = n.wi``;
  where ``cos > 0`` a shadow ray (Embree occlusion query, origin spawned toward the light, up to
  the light for a point light) when the scene requires shadows; Lambert ``albedo / pi`` plus
  normalized Phong ``ks (e + 2) / (2 pi) max(0, r.wo)^e``, ``r = 2 (wi.n) n - wi``;
* unlit scene: the albedo (checker / image / vertex colours / constant) is the radiance.

Textures follow ``scenes/texture.py``: checker on ``frac(uv * scale)``, images bilinear on texel
centres (``p = (u W - 0.5, v H - 0.5)``) with repeat wrapping.
"""
from __future__ import annotations

import math

import numpy as np

from .packed import (MIRROR, PHONG, POINT, TEX_CHECKER, TEX_IMAGE, TEX_VERTEX_COLORS,
                     Packed)

REAL = np.float32  # shading precision: Embree's rays and hits are float32 (as warp_raytracer's default)
INV_PI = 1.0 / math.pi
INV_2PI = 0.5 / math.pi
FAR = 1e30                 # "infinite" tmax, as the Warp raytracer writes it
# scale_aware offsets (float32, as warp_raytracer's defaults): 256 ulps of the coordinate,
# or 1/65536 absolute where the coordinate is below 1/32 (ulps vanish near the origin)
ORIGIN = 1.0 / 32.0
FLOAT_SCALE = 1.0 / 65536.0
INT_SCALE = 256.0 * 2.0 ** -23


def build_embree(positions, triangles, robust: bool):
    """(EmbreeScene, mesh, device): one float32 triangle geometry, committed (the objects must
    stay alive together)."""
    from embreex import mesh_construction, rtcore, rtcore_scene

    device = rtcore.EmbreeDevice()
    scene = rtcore_scene.EmbreeScene(device, robust=robust)
    mesh = mesh_construction.TriangleMesh(
        scene, np.ascontiguousarray(positions, dtype=np.float32),
        np.ascontiguousarray(triangles, dtype=np.int32))
    # commit now (embreex commits lazily on the first run): the BVH build belongs to setup
    scene.run(np.zeros((1, 3), np.float32), np.array([[0.0, 0.0, 1.0]], np.float32), query="OCCLUDED")
    return scene, mesh, device


def trace(positions, indices, origins, directions, *, robust: bool = True) -> dict:
    """Closest hits of rays against one triangle soup through Embree (numpy in, numpy out), as
    ``rastray.impls.warp_raytracer.trace``: ``t`` (N,) float64 along the given directions, inf on
    a miss; ``prim`` (N,) int32, -1 on a miss; ``u, v`` barycentrics, p = (1-u-v) A + u B + v C.
    ``origins`` is (N, 3) or one (3,) origin for every ray. Builds the BVH on each call."""
    scene, _mesh, _dev = build_embree(np.asarray(positions, np.float64).reshape(-1, 3),
                                      np.asarray(indices).reshape(-1, 3), robust)
    d = np.ascontiguousarray(np.asarray(directions, np.float64).reshape(-1, 3), np.float32)
    o = np.ascontiguousarray(np.broadcast_to(np.asarray(origins, np.float64), d.shape)
                             if np.ndim(origins) == 1 else np.asarray(origins).reshape(-1, 3), np.float32)
    if len(o) != len(d):
        raise ValueError(f"{len(o)} origins for {len(d)} directions")
    r = scene.run(o, d, output=1)
    prim = r["primID"].astype(np.int32)
    hit = prim >= 0
    return dict(t=np.where(hit, r["tfar"].astype(np.float64), np.inf), prim=prim,
                u=np.where(hit, r["u"], 0).astype(np.float64), v=np.where(hit, r["v"], 0).astype(np.float64))


def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)


def _rows(a, index):
    """``a[index]`` for row gathers: np.take is 3-4x faster than fancy indexing (measured)."""
    return np.take(a, index, axis=0)


def bilinear_repeat(texels: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """scenes/texture.py's lookup: bilinear on texel centres, repeat wrapping. (N, 3)."""
    h, w = texels.shape[:2]
    px = uv[:, 0] * w - 0.5
    py = uv[:, 1] * h - 0.5
    x0f, y0f = np.floor(px), np.floor(py)
    fx, fy = (px - x0f)[:, None], (py - y0f)[:, None]
    x0, y0 = x0f.astype(np.int64), y0f.astype(np.int64)
    x1, y1 = (x0 + 1) % w, (y0 + 1) % h
    x0, y0 = x0 % w, y0 % h
    top = texels[y0, x0] * (1 - fx) + texels[y0, x1] * fx
    bot = texels[y1, x0] * (1 - fx) + texels[y1, x1] * fx
    return top * (1 - fy) + bot * fy


def _per_triangle(packed: Packed, attr: np.ndarray, width: int) -> np.ndarray:
    """(T, 3 * width) float32: a vertex attribute gathered at each triangle's three corners."""
    return np.ascontiguousarray(attr[packed.triangles].reshape(-1, 3 * width), dtype=REAL)


class BandTracer:
    """Renders row bands of the frame: ``render_rows(y0, y1)`` writes rgb, depth, normal and
    prim_id of rows [y0, y1) into the output arrays (plain or memory-mapped numpy) and returns
    the number of rays traced.

    Setup gathers every per-vertex attribute per triangle (corner A and the edges B-A, C-A;
    corner normals, uvs, colours), so a hit reads one row instead of three indirections."""

    def __init__(self, packed: Packed, settings: dict, dirs: np.ndarray, centre: np.ndarray | None,
                 out: dict):
        import time

        P = self.p = packed
        self.max_depth = int(settings["max_depth"])
        self.epsilon = settings["ray_offset"] == "epsilon"
        self.ray_epsilon = REAL(settings["ray_epsilon"])
        self.dirs = dirs            # (H, W, spp, 3) float32 unit directions through the samples
        self.centre = centre        # (H, W, 3) pixel-centre directions when spp > 1, else None
        self.out = out              # rgb (H, W, 3), depth (H, W), normal (H, W, 3), prim (H, W)
        self.eye = packed.eye.astype(REAL)
        self.forward = packed.forward.astype(REAL)
        self.lit = len(packed.light_kind) > 0
        self.textured = bool(np.isin(packed.texture, (TEX_CHECKER, TEX_IMAGE)).any())
        self.vcol = bool((packed.texture == TEX_VERTEX_COLORS).any())
        self.mirror = bool((packed.material == MIRROR).any())
        self.phong = bool((packed.material == PHONG).any())
        t0 = time.perf_counter()
        self.scene, self._mesh, self._device = build_embree(packed.positions, packed.triangles,
                                                            bool(settings["robust"]))
        self.build_s = time.perf_counter() - t0
        # per-triangle tables (float32)
        corners = P.positions[P.triangles]                       # (T, 3, 3) float64
        self.tri_geo = np.ascontiguousarray(np.concatenate(
            [corners[:, 0], corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]], axis=1),
            dtype=REAL)
        self.tri_ng = P.face_normals.astype(REAL)
        self.tri_shape = P.tri_shape
        self.tri_smooth = self.tri_normals = None
        if P.smooth:
            self.tri_smooth = P.has_normals[P.tri_shape]
            self.tri_normals = _per_triangle(P, P.normals, 3)
        if self.textured:
            # a mesh without uvs gets corner uvs (0,0), (1,0), (0,1): its uv is then (u, v)
            bary = np.tile(np.array([0.0, 0.0, 1.0, 0.0, 0.0, 1.0], REAL), (len(P.triangles), 1))
            self.tri_uv = np.where(P.has_uvs[P.tri_shape][:, None], _per_triangle(P, P.uvs, 2), bary)
        if self.vcol:
            self.tri_col = _per_triangle(P, P.colors, 3)
        self.images = {k: v.astype(REAL) for k, v in P.images.items()}
        self.albedo_table = P.albedo.astype(REAL)
        self.checker_table = P.checker.astype(REAL)
        self.tint = P.tint.astype(REAL)
        self.ks = P.ks.astype(REAL)
        self.exponent = P.exponent.astype(REAL)
        self.light_vec = P.light_vec.astype(REAL)
        self.light_power = P.light_power.astype(REAL)

    # ------------------------------------------------------------ queries
    def closest(self, o, d):
        """(t, prim, u, v) of float32 rays (N, 3): prim -1 and t inf on a miss."""
        r = self.scene.run(o, d, output=1)
        prim = r["primID"]
        t = r["tfar"]
        t[prim < 0] = np.inf
        return t, prim, r["u"], r["v"]

    def occluded(self, o, d, tmax):
        r = self.scene.run(np.ascontiguousarray(o, REAL), np.ascontiguousarray(d, REAL),
                           dists=np.ascontiguousarray(tmax, REAL), query="OCCLUDED")
        return r != -1

    def spawn(self, p, ng, d):
        """Origins leaving the surface at p toward d's side (warp_raytracer's ``spawn``)."""
        side = np.where(_dot(ng, d) < 0, REAL(-1), REAL(1))[:, None]
        if self.epsilon:
            return p + (self.ray_epsilon * side) * ng
        step = np.abs(p)
        step = np.where(step < ORIGIN, REAL(FLOAT_SCALE), step * REAL(INT_SCALE))
        step *= ng
        step *= side
        step += p
        return step

    # ------------------------------------------------------------ surface
    def surface(self, prim, u, v, need_p=True):
        """(p, ng, ns, uv, shape, vcol) at hits: ns unit, not flipped; p (None unless
        ``need_p``: only lights and mirrors need it), uv, vcol None where unused."""
        U, V = u[:, None], v[:, None]
        p = None
        if need_p:
            g = _rows(self.tri_geo, prim)
            p = g[:, 0:3] + U * g[:, 3:6] + V * g[:, 6:9]
        ng = _rows(self.tri_ng, prim)
        shape = self.tri_shape[prim]
        ns = ng
        W = None
        if self.tri_normals is not None:
            W = 1 - U - V
            c = _rows(self.tri_normals, prim)
            sn = W * c[:, 0:3] + U * c[:, 3:6] + V * c[:, 6:9]
            ln = np.sqrt(_dot(sn, sn))
            ok = self.tri_smooth[prim] & (ln > 0)
            ns = np.where(ok[:, None], sn / np.where(ok, ln, 1)[:, None], ng)
        uv = vcol = None
        if self.textured:
            W = 1 - U - V if W is None else W
            c = _rows(self.tri_uv, prim)
            uv = W * c[:, 0:2] + U * c[:, 2:4] + V * c[:, 4:6]
        if self.vcol:
            W = 1 - U - V if W is None else W
            c = _rows(self.tri_col, prim)
            vcol = W * c[:, 0:3] + U * c[:, 3:6] + V * c[:, 6:9]
        return p, ng, ns, uv, shape, vcol

    def albedo(self, shape, uv, vcol):
        P = self.p
        alb = _rows(self.albedo_table, shape)
        tk = P.texture[shape]
        m = tk == TEX_CHECKER
        if m.any():
            c = _rows(self.checker_table, shape[m])
            fu = uv[m, 0] * c[:, 6]
            fv = uv[m, 1] * c[:, 6]
            fu, fv = fu - np.floor(fu), fv - np.floor(fv)
            alb[m] = np.where(((fu > 0.5) == (fv > 0.5))[:, None], c[:, 0:3], c[:, 3:6])
        if self.images:
            for k, texels in self.images.items():
                m = shape == k
                if m.any():
                    alb[m] = bilinear_repeat(texels, uv[m])
        if self.vcol:
            m = tk == TEX_VERTEX_COLORS
            if m.any():
                alb[m] = vcol[m]
        return alb

    # ------------------------------------------------------------ the Whitted model
    def radiance(self, d):
        """Radiance (N, 3) of camera rays ``d`` (N, 3) float32, the first hit (t, prim,
        unflipped shading normal) for the AOVs, and the rays traced."""
        P = self.p
        n = len(d)
        L = np.zeros((n, 3), REAL)
        n0 = np.zeros((n, 3), REAL)
        ro = np.empty((n, 3), REAL)
        ro[:] = self.eye
        rd = np.ascontiguousarray(d, REAL)
        thr = None                      # throughput: None = 1 (no mirror yet)
        idx = None                      # ray -> pixel sample; None = identity
        rays = 0
        t0 = prim0 = None
        for bounce in range(self.max_depth + 1 if self.mirror else 1):
            rays += len(rd)
            t, prim, u, v = self.closest(ro, rd)
            if bounce == 0:
                t0, prim0 = t, prim
            hit = prim >= 0
            if not hit.all():
                keep = np.flatnonzero(hit)
                idx = keep if idx is None else idx[keep]
                rd, prim, u, v = _rows(rd, keep), prim[keep], u[keep], v[keep]
                thr = None if thr is None else _rows(thr, keep)
            if len(rd) == 0:
                break
            p, ng, ns, uv, shape, vcol = self.surface(prim, u, v, self.lit or self.mirror)
            if bounce == 0:
                if idx is None:
                    n0 = ns
                else:
                    n0[idx] = ns
            if self.lit or self.mirror:  # two-sided: face the incoming ray
                ns = ns * np.where(_dot(ns, rd) > 0, REAL(-1), REAL(1))[:, None]
            nxt = None
            is_mirror = P.material[shape] == MIRROR if self.mirror else None
            if is_mirror is None or not is_mirror.any():
                rays += self._shade(L, idx, thr, p, ng, ns, rd, shape, uv, vcol)
            else:
                rest = np.flatnonzero(~is_mirror)
                if len(rest):
                    rays += self._shade_subset(rest, L, idx, thr, p, ng, ns, rd, shape, uv, vcol)
                if bounce < self.max_depth:  # else the mirror paths end black
                    k = np.flatnonzero(is_mirror)
                    dm, nm = _rows(rd, k), _rows(ns, k)
                    nd = dm - 2 * _dot(dm, nm)[:, None] * nm
                    nd /= np.sqrt(_dot(nd, nd))[:, None]
                    tk = _rows(self.tint, shape[k])
                    nxt = (k if idx is None else idx[k], tk if thr is None else _rows(thr, k) * tk,
                           self.spawn(_rows(p, k), _rows(ng, k), nd), nd)
            if nxt is None:
                break
            idx, thr, ro, rd = nxt
            ro = np.ascontiguousarray(ro, REAL)
            rd = np.ascontiguousarray(rd, REAL)
        return L, t0, prim0, n0, rays

    def _shade_subset(self, k, L, idx, thr, p, ng, ns, rd, shape, uv, vcol) -> int:
        """``_shade`` of the hits ``k`` (the non-mirror ones)."""
        return self._shade(L, k if idx is None else idx[k], None if thr is None else _rows(thr, k),
                           _rows(p, k), _rows(ng, k), _rows(ns, k), _rows(rd, k), shape[k],
                           None if uv is None else _rows(uv, k), None if vcol is None else _rows(vcol, k))

    def _shade(self, L, idx, thr, p, ng, ns, rd, shape, uv, vcol) -> int:
        """Add the direct light of hits (or their albedo when unlit) to L[idx]."""
        P = self.p
        alb = self.albedo(shape, uv, vcol)
        if not self.lit:
            c = alb
        else:
            c = np.zeros_like(alb)
            rays = 0
            for li in range(len(P.light_kind)):
                point = P.light_kind[li] == POINT
                if point:
                    wi = self.light_vec[li] - p
                    dist2 = _dot(wi, wi)
                    wi *= (1 / np.sqrt(dist2))[:, None]
                else:
                    wi = np.broadcast_to(-self.light_vec[li], p.shape)
                cosl = _dot(ns, wi)
                s = np.flatnonzero(cosl > 0)
                if len(s) == 0:
                    continue
                if P.shadows:
                    wi_s = _rows(wi, s)
                    so = self.spawn(_rows(p, s), _rows(ng, s), wi_s)
                    if point:
                        dl = self.light_vec[li] - so
                        tmax = np.sqrt(_dot(dl, dl))
                    else:
                        tmax = np.full(len(so), FAR, REAL)
                    rays += len(so)
                    s = s[~self.occluded(so, wi_s, tmax)]
                # E cos V / pi as one scalar per hit (E = I / r^2 for a point light)
                g = np.zeros(len(cosl), REAL)
                g[s] = cosl[s] * REAL(INV_PI) / dist2[s] if point else cosl[s] * REAL(INV_PI)
                f = alb
                if self.phong:
                    ph = np.flatnonzero(P.material[shape] == PHONG)
                    if len(ph):
                        nph, wph = _rows(ns, ph), _rows(wi, ph)
                        r = 2 * _dot(wph, nph)[:, None] * nph - wph
                        ca = np.maximum(REAL(0), -_dot(r, _rows(rd, ph)))
                        e = self.exponent[shape[ph]]
                        f = alb.copy()  # kd + pi * (Phong lobe), times E cos V / pi below
                        f[ph] += self.ks[shape[ph]] * ((e + 2) * REAL(0.5) * ca ** e)[:, None]
                c += f * (self.light_power[li] * g[:, None])
        if thr is not None:
            c = c * thr
        if idx is None:
            L += c
        else:
            L[idx] += c
        return 0 if not self.lit else rays

    # ------------------------------------------------------------ one band
    def render_rows(self, y0: int, y1: int) -> int:
        dirs = self.dirs[y0:y1]
        h, w, spp = dirs.shape[:3]
        L, t0, prim0, n0, rays = self.radiance(dirs.reshape(-1, 3))
        out = self.out
        out["rgb"][y0:y1] = L.reshape(h, w, 3) if spp == 1 else L.reshape(h, w, spp, 3).mean(axis=2)
        if self.centre is not None:
            # AOVs at the pixel centre, comparable to the 1-spp visibility reference
            dc = self.centre[y0:y1].reshape(-1, 3)
            ro = np.empty((len(dc), 3), REAL)
            ro[:] = self.eye
            t0, prim0, u, v = self.closest(ro, np.ascontiguousarray(dc, REAL))
            rays += len(dc)
            n0 = np.zeros((len(dc), 3), REAL)
            hit = prim0 >= 0
            n0[hit] = self.surface(prim0[hit], u[hit], v[hit], need_p=False)[2]
            d0 = dc
        else:
            d0 = dirs.reshape(-1, 3)
        hit = prim0 >= 0
        depth = t0 * (d0 @ self.forward)  # inf on a miss
        out["depth"][y0:y1] = depth.reshape(h, w)
        out["normal"][y0:y1] = n0.reshape(h, w, 3)
        out["prim"][y0:y1] = prim0.reshape(h, w)
        return rays
