"""``WarpRaytracer``: the Renderer (rastray.impls.base protocol) around the stage kernels.

setup() uploads the scene, builds the accel (build_s), creates the kernel for this scene's
specialisation and forces its compile with one 1x1 launch (compile_s, with the BVH build
kernel's first compile of the process), allocates the frame
buffers and records one launch per row band (rastray.impls.tiles.TilePool). render() only replays
those launches on the pool (Warp releases the GIL, so bands run on every core).
"""
import functools
import math
import time

import numpy as np
import warp as wp

from rastray.impls.base import Capabilities, Frame, Renderer, RenderError

from ._types import NO_ADJOINT as _NO_ADJOINT
from ._types import Types, init, named, types_for
from .camera import cam_struct, make_cam, offsets_array, primary_ray
from .geometry import geom_struct, queries, upload_scene
from .settings import RaytracerSettings
from .shade import (Spec, attributes_struct, lights_struct, make_attributes, make_lights, make_materials,
                    materials_struct, radiance_func, surface_func)


@functools.lru_cache(maxsize=None)
def render_kernel(spec: Spec):
    T = spec.T
    real, vec3 = T.real, T.vec3
    G, M, A, LS, C = geom_struct(T), materials_struct(T), attributes_struct(T), lights_struct(T), cam_struct(T)
    ray = primary_ray(T)
    radiance = radiance_func(spec)
    closest, _ = queries(T, spec.intersector, spec.mode, spec.tris, spec.spheres)
    surface = surface_func(spec)
    MULTI = spec.multi

    def k(g: G, m: M, a: A, lights: LS, cam: C, offs: wp.array(dtype=T.vec2), spp: int, max_depth: int,
          eps: real, y0: int, rgb: wp.array2d(dtype=wp.vec3f), depth: wp.array2d(dtype=wp.float32),
          normal: wp.array2d(dtype=wp.vec3f), prim: wp.array2d(dtype=wp.int32),
          rays: wp.array2d(dtype=wp.int32)):
        i, j = wp.tid()
        y = i + y0
        x = j
        acc = vec3(real(0.0), real(0.0), real(0.0))
        nr = int(0)
        t0 = real(1.0e30)
        kind0 = int(-1)
        idx0 = int(-1)
        n0 = vec3(real(0.0), real(0.0), real(0.0))
        d0 = cam.fwd
        for s in range(spp):
            off = offs[s]
            d = ray(cam, real(x) + off[0], real(y) + off[1])
            L, t, kind, idx, n, r = radiance(g, m, a, lights, cam.eye, d, max_depth, eps)
            acc = acc + L
            nr += r
            if wp.static(not MULTI):
                t0 = t
                kind0 = kind
                idx0 = idx
                n0 = n
                d0 = d
        if wp.static(MULTI):
            # AOVs at the pixel centre, comparable to the 1-spp visibility reference
            d0 = ray(cam, real(x) + real(0.5), real(y) + real(0.5))
            nr += 1
            tc, kc, ic, uc, vc = closest(g, cam.eye, d0, real(0.0), real(1.0e30))
            t0 = tc
            kind0 = kc
            idx0 = ic
            if kc >= 0:
                p, ng, ns, uv, shape, vcol = surface(g, a, kc, ic, uc, vc, cam.eye, d0, tc)
                n0 = ns
        acc = acc / real(spp)
        rgb[y, x] = wp.vec3f(wp.float32(acc[0]), wp.float32(acc[1]), wp.float32(acc[2]))
        rays[y, x] = nr
        if kind0 < 0:
            depth[y, x] = wp.inf
            normal[y, x] = wp.vec3f(0.0, 0.0, 0.0)
            prim[y, x] = -1
        else:
            depth[y, x] = wp.float32(t0 * wp.dot(d0, cam.fwd))
            normal[y, x] = wp.vec3f(wp.float32(n0[0]), wp.float32(n0[1]), wp.float32(n0[2]))
            if kind0 == 0:
                prim[y, x] = g.tri_prim[idx0]
            else:
                prim[y, x] = g.sphere_prim[idx0]

    named(k, f"rt_render_{spec.tag}")
    return wp.kernel(k, module="unique", module_options=_NO_ADJOINT)


# a packet's pixels: a block of PACKET_W x (LANES / PACKET_W). 4 x 2 measured 1.05-1.13x faster
# than 8 x 1 (a rounder block's rays stay together deeper in the tree: icosphere 1e6 unlit
# 61.0 -> 53.3 ms, box_room lit 24.7 -> 22.4 ms; 1 thread, 512^2)
# row bands per thread, taken heaviest first (setup times them on a warm-up frame): the ant at
# 512^2 costs 1.0-5.3 ms a band of 64 rows (the sky is cheap); 2 threads against 1, wall, one
# quiet run of 31 frames each: 8 bands in row order / 16 heaviest first: ant 2.05 / 2.04x,
# box_room 1.96 / 1.95x, icosphere 1e5 1.98 / 2.06x (within the noise but for the icosphere)
BANDS_PER_THREAD = 8
PACKET_W = 4


def packet_ok(spec: Spec) -> bool:
    """Whether the packet kernel renders this specialisation: bvh8, one sample, no mirror."""
    return spec.mode == "bvh8" and spec.tris and not spec.multi and not spec.mirror


@functools.lru_cache(maxsize=None)
def packet_kernel(spec: Spec):
    """The render kernel with 8-ray packets (``packet``): one thread per 8-pixel span of a row,
    the primary rays traced together, then per light the span's shadow rays together; shading
    per lane with the one-ray kernel's functions, so the frame is the one-ray kernel's to the bit."""
    from .packet import LANES, lane_types, packet_traverse
    from .geometry import sphere_test
    from .shade import spawn
    from rastray.impls.warp_common import shading, simd
    from rastray.impls.warp_common.materials import POINT
    from .shade import spawn_constants as shade_offsets

    T = spec.T
    real, vec3 = T.real, T.vec3
    vl, vli = lane_types(T)
    G, M, A, LS, C = geom_struct(T), materials_struct(T), attributes_struct(T), lights_struct(T), cam_struct(T)
    surface = surface_func(spec, spec.lit)  # lit: vertices from the hit's leaf slot
    pclosest = packet_traverse(T, spec.intersector, False, True, spec.lit)  # camera rays: one origin
    pany = packet_traverse(T, spec.intersector, True)
    sph = sphere_test(T)
    sp = spawn(T, spec.offset)
    albedo = shading.albedo(T, spec.checker, spec.image, spec.vcol)
    brdf = shading.brdf(T, spec.phong)
    incidence = shading.incidence(T, spec.point)
    LIT, SHADOWS, SPH, POINTL, PHONG = spec.lit, spec.shadows, spec.spheres, spec.point, spec.phong
    EPSOFF = spec.offset == "epsilon"
    FSCALE, ISCALE, ORIGIN = shade_offsets(T)
    INV_PI = shading._INV_PI
    vsqrt, select = simd.lane_math(T.real)
    _, _, _, lanes_lt, _, _, _ = simd.ops(T.real)
    ctz = simd.lowest_bit
    NL = LANES
    PW = PACKET_W
    PH = LANES // PACKET_W

    def k(g: G, m: M, a: A, lights: LS, cam: C, offs: wp.array(dtype=T.vec2), spp: int, max_depth: int,
          eps: real, y0: int, nrow: int, rgb: wp.array2d(dtype=wp.vec3f), depth: wp.array2d(dtype=wp.float32),
          normal: wp.array2d(dtype=wp.vec3f), prim: wp.array2d(dtype=wp.int32),
          rays: wp.array2d(dtype=wp.int32)):
        i, jj = wp.tid()
        # the first-hit lane loop (surface, albedo, AOVs) and the light loops' lane loops stay
        # loops: unrolled, the first-hit one compiled 1-1.5 s (~20%) slower per specialisation at
        # the same speed, the light loops' were 2-3% faster for 1-1.5 s more compile; the camera
        # loop is unrolled (as a loop it compiled no faster)
        nld = int(wp.static(NL))
        yb = y0 + i * wp.static(PH)
        x0 = jj * wp.static(PW)
        off = offs[0]
        ox = vl(cam.eye[0])
        oy = vl(cam.eye[1])
        oz = vl(cam.eye[2])
        spx = vl()
        spy = vl()
        tmx = vl()
        for l in range(wp.static(NL)):
            spx[l] = real(x0 + l % wp.static(PW)) + off[0]
            spy[l] = real(yb + l / wp.static(PW)) + off[1]
            ok = x0 + l % wp.static(PW) < cam.width and yb + l / wp.static(PW) < y0 + nrow
            tmx[l] = wp.where(ok, real(1.0e30), real(-1.0))
        # camera.primary_ray on the 8 lanes at once, operation for operation (the same bits;
        # wp.normalize: the length's square summed x, y, z, one sqrt, three divisions, 0 where
        # the length is not > 0)
        cnx = (real(2.0) * spx / real(cam.width) - vl(real(1.0))) * cam.sx
        cny = (vl(real(1.0)) - real(2.0) * spy / real(cam.height)) * cam.sy
        vx = vl(cam.fwd[0]) + cnx * cam.right[0] + cny * cam.up[0]
        vy = vl(cam.fwd[1]) + cnx * cam.right[1] + cny * cam.up[1]
        vz0 = vl(cam.fwd[2]) + cnx * cam.right[2] + cny * cam.up[2]
        vlen = vsqrt(wp.cw_mul(vx, vx) + wp.cw_mul(vy, vy) + wp.cw_mul(vz0, vz0))
        pos_len = lanes_lt(vl(real(0.0)), vlen)
        dx = select(pos_len, wp.cw_div(vx, vlen), vl(real(0.0)))
        dy = select(pos_len, wp.cw_div(vy, vlen), vl(real(0.0)))
        dz = select(pos_len, wp.cw_div(vz0, vlen), vl(real(0.0)))
        found, tt, tu, tv, tslot = pclosest(g.leaf_v0, g.leaf_v1, g.leaf_v2, g.wnodes, g.wroot, g.leaf_tri,
                                     ox, oy, oz, dx, dy, dz, real(0.0), tmx)
        # per lane: the hit's surface (stashed for the lights), the AOVs
        px = vl()
        py = vl()
        pz = vl()
        gx = vl()
        gy = vl()
        gz = vl()
        nx = vl()
        ny = vl()
        nz = vl()
        ar = vl()
        ag = vl()
        ab = vl()
        shp = vli()
        hit = int(0)
        lr = vl()
        lg = vl()
        lb = vl()
        for l in range(nld):
            x = x0 + l % wp.static(PW)
            y = yb + l / wp.static(PW)
            if x < cam.width and y < y0 + nrow:
                d = vec3(dx[l], dy[l], dz[l])
                t = tt[l]
                kind = int(-1)
                idx = found[l]
                if idx >= 0:
                    kind = 0
                if wp.static(SPH):
                    for s in range(g.nspheres):
                        h, ts = sph(g.sphere_center[s], g.sphere_radius[s], cam.eye, d, real(0.0), t)
                        if h:
                            t = ts
                            kind = 1
                            idx = s
                if kind < 0:
                    depth[y, x] = wp.inf
                    normal[y, x] = wp.vec3f(0.0, 0.0, 0.0)
                    prim[y, x] = -1
                else:
                    if wp.static(LIT):
                        p, ng, ns, uv, shape, vcol = surface(g, a, kind, idx, tslot[l], tu[l], tv[l], cam.eye, d, t)
                    else:
                        p, ng, ns, uv, shape, vcol = surface(g, a, kind, idx, tu[l], tv[l], cam.eye, d, t)
                    depth[y, x] = wp.float32(t * wp.dot(d, cam.fwd))
                    normal[y, x] = wp.vec3f(wp.float32(ns[0]), wp.float32(ns[1]), wp.float32(ns[2]))
                    if kind == 0:
                        prim[y, x] = g.tri_prim[idx]
                    else:
                        prim[y, x] = g.sphere_prim[idx]
                    if wp.dot(ns, d) > real(0.0):
                        ns = -ns
                    alb = albedo(m, shape, uv, vcol)
                    if wp.static(not LIT):
                        lr[l] = alb[0]
                        lg[l] = alb[1]
                        lb[l] = alb[2]
                    else:
                        hit = hit | (1 << l)
                        px[l] = p[0]
                        py[l] = p[1]
                        pz[l] = p[2]
                        gx[l] = ng[0]
                        gy[l] = ng[1]
                        gz[l] = ng[2]
                        nx[l] = ns[0]
                        ny[l] = ns[1]
                        nz[l] = ns[2]
                        ar[l] = alb[0]
                        ag[l] = alb[1]
                        ab[l] = alb[2]
                        shp[l] = shape
        nr = vli()
        vz = vl(real(0.0))
        vorg = vl(real(ORIGIN))
        if wp.static(LIT):
            if hit != 0:
                for li in range(lights.count):
                    # the light's incidence, the cosine and the shadow rays' origins on the 8 lanes
                    # at once: warp_common.shading.incidence and shade.spawn operation for
                    # operation (the same bits), then the span's shadow rays traced together
                    sdx = vl(-lights.direction[li][0])
                    sdy = vl(-lights.direction[li][1])
                    sdz = vl(-lights.direction[li][2])
                    ex = vl(lights.irradiance[li][0])
                    ey = vl(lights.irradiance[li][1])
                    ez = vl(lights.irradiance[li][2])
                    point = int(0)
                    if wp.static(POINTL):
                        if lights.kind[li] == POINT:
                            point = 1
                            lp = lights.position[li]
                            dlx = vl(lp[0]) - px
                            dly = vl(lp[1]) - py
                            dlz = vl(lp[2]) - pz
                            d2 = wp.cw_mul(dlx, dlx) + wp.cw_mul(dly, dly) + wp.cw_mul(dlz, dlz)
                            sq = vsqrt(d2)
                            sdx = wp.cw_div(dlx, sq)
                            sdy = wp.cw_div(dly, sq)
                            sdz = wp.cw_div(dlz, sq)
                            ex = wp.cw_div(vl(lights.intensity[li][0]), d2)
                            ey = wp.cw_div(vl(lights.intensity[li][1]), d2)
                            ez = wp.cw_div(vl(lights.intensity[li][2]), d2)
                    cv = wp.cw_mul(nx, sdx) + wp.cw_mul(ny, sdy) + wp.cw_mul(nz, sdz)
                    lit = lanes_lt(vz, cv) & hit
                    if lit == 0:
                        continue
                    occm = int(0)
                    if wp.static(SHADOWS):
                        # spawn: the geometric normal turned to the light's side, then the offset
                        flip = lanes_lt(wp.cw_mul(gx, sdx) + wp.cw_mul(gy, sdy) + wp.cw_mul(gz, sdz), vz)
                        fx = select(flip, -gx, gx)
                        fy = select(flip, -gy, gy)
                        fz = select(flip, -gz, gz)
                        if wp.static(EPSOFF):
                            sox = px + eps * fx
                            soy = py + eps * fy
                            soz = pz + eps * fz
                        else:
                            qx = wp.abs(px)
                            qy = wp.abs(py)
                            qz = wp.abs(pz)
                            sox = select(lanes_lt(qx, vorg), px + fx * real(FSCALE), px + wp.cw_mul(qx * real(ISCALE), fx))
                            soy = select(lanes_lt(qy, vorg), py + fy * real(FSCALE), py + wp.cw_mul(qy * real(ISCALE), fy))
                            soz = select(lanes_lt(qz, vorg), pz + fz * real(FSCALE), pz + wp.cw_mul(qz * real(ISCALE), fz))
                        smax = vl(real(1.0e30))
                        if point != 0:
                            lp = lights.position[li]
                            tx = vl(lp[0]) - sox
                            ty = vl(lp[1]) - soy
                            tz = vl(lp[2]) - soz
                            smax = vsqrt(wp.cw_mul(tx, tx) + wp.cw_mul(ty, ty) + wp.cw_mul(tz, tz))
                        smax = select(lit, smax, vl(real(-1.0)))
                        for l in range(wp.static(NL)):
                            nr[l] = nr[l] + ((lit >> l) & 1)
                        if wp.static(SPH):
                            rest = lit
                            while rest != 0:
                                l = ctz(rest)
                                rest = rest & (rest - 1)
                                so = vec3(sox[l], soy[l], soz[l])
                                wi = vec3(sdx[l], sdy[l], sdz[l])
                                for s in range(g.nspheres):
                                    h, ts = sph(g.sphere_center[s], g.sphere_radius[s], so, wi, real(0.0), smax[l])
                                    if h:
                                        occm = occm | (1 << l)
                            smax = select(occm, vl(real(-1.0)), smax)
                        tri_occ, _t, _u, _v, _s = pany(g.leaf_v0, g.leaf_v1, g.leaf_v2, g.wnodes, g.wroot, g.leaf_tri,
                                                   sox, soy, soz, sdx, sdy, sdz, real(0.0), smax)
                        for l in range(wp.static(NL)):
                            occm = occm | wp.where(tri_occ[l] > 0, 1 << l, 0)
                    vis = select(occm, vz, vl(real(1.0)))
                    if wp.static(not PHONG):
                        # Lambert: f = alb / pi; L += (f * E) * (cos * vis), lane by lane in vectors
                        w = wp.cw_mul(cv, vis)
                        lr = select(lit, lr + wp.cw_mul(wp.cw_mul(ar * real(INV_PI), ex), w), lr)
                        lg = select(lit, lg + wp.cw_mul(wp.cw_mul(ag * real(INV_PI), ey), w), lg)
                        lb = select(lit, lb + wp.cw_mul(wp.cw_mul(ab * real(INV_PI), ez), w), lb)
                    else:
                        rest = lit
                        while rest != 0:
                            l = ctz(rest)
                            rest = rest & (rest - 1)
                            ns = vec3(nx[l], ny[l], nz[l])
                            wi = vec3(sdx[l], sdy[l], sdz[l])
                            E = vec3(ex[l], ey[l], ez[l])
                            wo = -vec3(dx[l], dy[l], dz[l])
                            f = brdf(m, shp[l], vec3(ar[l], ag[l], ab[l]), ns, wi, wo)
                            c = wp.cw_mul(f, E) * (cv[l] * vis[l])
                            lr[l] = lr[l] + c[0]
                            lg[l] = lg[l] + c[1]
                            lb[l] = lb[l] + c[2]
        for l in range(wp.static(NL)):
            x = x0 + l % wp.static(PW)
            y = yb + l / wp.static(PW)
            if x < cam.width and y < y0 + nrow:
                # one sample (packet_ok): the one-ray kernel's "/ spp" divides by 1, which is exact
                rgb[y, x] = wp.vec3f(wp.float32(lr[l]), wp.float32(lg[l]), wp.float32(lb[l]))
                rays[y, x] = nr[l] + 1

    named(k, f"rt_render_packet{PW}x{PH}_{spec.tag}")
    return wp.kernel(k, module="unique", module_options=_NO_ADJOINT)


class WarpRaytracer(Renderer):
    """Whitted raytracer in Warp kernels on the CPU (see the package docstring)."""

    name = "warp_raytracer"
    family = "raytracing"
    Settings = RaytracerSettings

    def __init__(self, settings=None):
        super().__init__(settings)
        self._ready = False
        self._pool = None

    @classmethod
    def capabilities(cls) -> Capabilities:
        from rastray.scenes.features import ALL_FEATURES
        from rastray.impls.base import EntryPoint
        return Capabilities(features=frozenset(ALL_FEATURES), trace=EntryPoint(
            "rastray.impls.warp_raytracer.trace:trace",
            (("intersector", ("watertight", "moller_trumbore")), ("precision", ("float32", "float64")))))

    @classmethod
    def available(cls):
        try:
            import warp  # noqa: F401
        except Exception as exc:  # pragma: no cover - depends on the machine
            return False, f"warp-lang not importable: {exc}"
        return True, ""

    def setup(self, scene) -> dict:
        from rastray.impls.tiles import TilePool

        init()
        self.close()
        s = self.settings
        T = types_for(s.precision)
        cam = scene.camera
        W, H = cam.width, cam.height
        self.scene = scene
        self.geom, arrs = upload_scene(scene, T, s.intersector, s.accel)
        self.spec = Spec.of(scene, T, s.intersector, self.geom.mode, s.ray_offset, s.spp)
        self.mats = make_materials(T, scene)
        self.attrs = make_attributes(T, scene, arrs)
        self.lights = make_lights(T, scene)
        self.cam = make_cam(T, cam)
        self.offs = offsets_array(T, s.spp)
        dev = "cpu"
        self.rgb = wp.zeros((H, W), dtype=wp.vec3f, device=dev)
        self.depth = wp.zeros((H, W), dtype=wp.float32, device=dev)
        self.normal = wp.zeros((H, W), dtype=wp.vec3f, device=dev)
        self.prim = wp.zeros((H, W), dtype=wp.int32, device=dev)
        self.rays = wp.zeros((H, W), dtype=wp.int32, device=dev)
        self.packets = bool(s.packets) and packet_ok(self.spec)
        self.kernel = packet_kernel(self.spec) if self.packets else render_kernel(self.spec)
        from .packet import LANES

        def inputs(y0, y1=1):
            band = [y0, y1 - y0] if self.packets else [y0]
            return [self.geom.struct, self.mats, self.attrs, self.lights, self.cam, self.offs, s.spp, s.max_depth,
                    T.real(s.ray_epsilon), *band, self.rgb, self.depth, self.normal, self.prim, self.rays]

        def dim(y0, y1):
            if not self.packets:
                return (y1 - y0, W)
            ph = LANES // PACKET_W
            return ((y1 - y0 + ph - 1) // ph, (W + PACKET_W - 1) // PACKET_W)

        t0 = time.perf_counter()
        wp.launch(self.kernel, dim=(1, 1), inputs=inputs(0), device=dev)  # compiles (or loads) it
        wp.synchronize_device(dev)
        compile_s = time.perf_counter() - t0 + self.geom.compile_s
        self._pool = TilePool(H, s.num_threads, BANDS_PER_THREAD)
        self._cmds = {(y0, y1): wp.launch(self.kernel, dim=dim(y0, y1), inputs=inputs(y0, y1), device=dev,
                                          record_cmd=True)
                      for y0, y1 in self._pool.bands}
        self._bands = list(self._pool.bands)
        if self._pool.threads > 1:
            # heaviest band first (the longest-processing-time rule): the threads take bands in
            # this order, so the last ones taken are light and the threads finish together. A
            # warm-up frame times each band (its thread's CPU time); the scene is fixed at setup.
            def timed(band):
                t = time.thread_time()
                self._cmds[band].launch()
                return time.thread_time() - t

            cost = dict(zip(self._bands, self._pool.map(timed, self._bands)))
            self._bands.sort(key=lambda b: -cost[b])
        self._ready = True
        self._rendered = False
        return {"compile_s": compile_s, "build_s": self.geom.build_s}

    def render(self) -> None:
        if not self._ready:
            raise RenderError("warp_raytracer: render() before setup()")
        cmds = self._cmds
        self._pool.map(lambda band: cmds[band].launch(), self._bands)
        wp.synchronize_device("cpu")
        self._rendered = True

    def frame(self) -> Frame:
        if not self._ready or not self._rendered:
            raise RenderError("warp_raytracer: frame() before render()")
        c = self.scene.camera
        return Frame(rgb=self.rgb.numpy().reshape(c.height, c.width, 3).astype(np.float32),
                     depth=self.depth.numpy().astype(np.float32),
                     normal=self.normal.numpy().reshape(c.height, c.width, 3).astype(np.float32),
                     prim_id=self.prim.numpy().astype(np.int32)).check(c.width, c.height)

    def stats(self) -> dict:
        if not self._ready or not self._rendered:
            return {}
        return {"rays": int(self.rays.numpy().astype(np.int64).sum()), "accel": self.geom.mode,
                "bvh_depth": self.geom.bvh_depth, "kernel": self.kernel.key,
                "packets": self.packets}

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool = None
        self._ready = False
