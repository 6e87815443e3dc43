"""The shared Whitted model as a Mitsuba integrator (registered as ``rastray_whitted``).

The same model, and the same Mitsuba calls in the same order, as the reference's
``trace_whitted`` (``rastray.impls.mitsuba_reference.reference``), but as Mitsuba runs it: a
``mi.SamplingIntegrator`` whose bounce loop is a Dr.Jit symbolic loop (``dr.while_loop``), so
``mi.render`` traces the whole frame, every bounce, in one compiled kernel (the reference
unrolls a Python loop over depth, one kernel launch and one host sync per bounce).

Per bounce: every delta emitter's ``sample_direction`` with a shadow ray (``spawn_ray_to`` +
``ray_test``), ``bsdf.eval`` (cosine included) through the ``twosided`` wrappers, and for a
delta (mirror) BSDF its ``sample`` and one more bounce, up to ``max_depth`` (a path that would
need more returns 0). An unlit scene shows ``eval_diffuse_reflectance``. No random number is
drawn: with the ``stratified`` sampler without jitter the frame is deterministic.

AOVs, from the first hit of the camera ray, at 1 spp: ``dr.scatter``-ed by lane (= pixel) into
two buffers the integrator holds, ``aov_float`` (depth as view-space z, 0 on a miss: the host
turns it into ``inf``; ``si.sh_frame.n``, not flipped) and ``aov_prim`` (global primitive id,
-1 on a miss). They leave the kernel as side effects of the same kernel, not as film
channels: Mitsuba's film costs ~2.5x a primary ray for five more channels (measured: a
constant-AOV integrator at 512^2 took longer than one that intersects every pixel).

=============  =====  =======  ====================================================
property       type   default  meaning
=============  =====  =======  ====================================================
max_depth      int    16       mirror bounces followed
shade          bool   true     false: only the AOVs (the colour is 0), no shading
aovs           bool   true     write the AOV buffers (the render must be 1 spp)
=============  =====  =======  ====================================================

Python attributes set after construction (:func:`configure`): ``eye`` and ``forward`` (the
sensor's position and axis in Mitsuba's world), ``offsets`` (``mi.UInt32`` table: a shape's
registry id -> its first global primitive id), ``lit`` (the scene has lights), the AOV buffers
(``aov_float``: 4 floats a pixel, ``aov_prim``: one int a pixel).
"""
from __future__ import annotations

NAME = "rastray_whitted"
AOV_FLOATS = 4  # depth, nx, ny, nz
_REGISTERED: set = set()


def register(mi, dr) -> None:
    """Register ``rastray_whitted`` for the current variant (once)."""
    if mi.variant() in _REGISTERED:
        return
    _REGISTERED.add(mi.variant())

    class WhittedIntegrator(mi.SamplingIntegrator):
        def __init__(self, props):
            mi.SamplingIntegrator.__init__(self, props)
            self.max_depth = int(props.get("max_depth", 16))
            self.shade = bool(props.get("shade", True))
            self.with_aovs = bool(props.get("aovs", True))
            self.eye = mi.ScalarPoint3f(0.0)
            self.forward = mi.ScalarVector3f(0.0, 0.0, 1.0)
            self.offsets = mi.UInt32(0)
            self.lit = True
            self.aov_float = mi.Float(0.0)
            self.aov_prim = mi.Int32(0)

        def aov_names(self):
            return []  # the AOVs bypass the film (see the module docstring)

        def sample(self, scene, sampler, ray, medium=None, active=True):
            primary = mi.Ray3f(ray)
            # camera rays are coherent (as in Mitsuba's own integrators): a hint to Embree
            si0 = scene.ray_intersect(primary, mi.RayFlags.All, mi.Bool(True), active)
            L = self._trace(scene, primary, si0, active) if self.shade else mi.Spectrum(0.0)
            if self.with_aovs:
                self._write_aovs(primary, si0)
            return L, mi.Bool(True), []

        def _write_aovs(self, primary, si0):
            n = dr.width(si0.t)
            if n != dr.width(self.aov_prim):
                raise RuntimeError(f"rastray_whitted: {n} lanes for {dr.width(self.aov_prim)} "
                                   "pixels (the AOV pass must be 1 spp)")
            lane = dr.arange(mi.UInt32, n)  # mi.render's lane order: pixel-major, row by row
            hit = si0.is_valid()
            # Mitsuba starts camera rays on the near plane: measure t from the eye
            t_eye = si0.t + dr.norm(primary.o - self.eye)
            z = dr.select(hit, t_eye * dr.dot(primary.d, self.forward), 0.0)
            nrm = dr.select(hit, si0.sh_frame.n, 0.0)
            dr.scatter(self.aov_float, mi.Vector4f(z, nrm.x, nrm.y, nrm.z), lane)
            sid = dr.reinterpret_array(mi.UInt32, si0.shape)
            first = dr.gather(mi.UInt32, self.offsets, sid, hit)
            dr.scatter(self.aov_prim, dr.select(hit, mi.Int32(first + si0.prim_index), -1), lane)

        def _direct(self, L, scene, si, bsdf, beta, diffuse, ctx, half):
            """``L`` plus the light reaching ``si`` from every delta emitter (unrolled: one
            block per emitter, summed in the reference's order)."""
            if not self.lit:
                return L + dr.select(diffuse, beta * bsdf.eval_diffuse_reflectance(si, diffuse), 0.0)
            for em in scene.emitters():
                ds, spec = em.sample_direction(si, half, diffuse)
                vis = diffuse & ~scene.ray_test(si.spawn_ray_to(ds.p), diffuse)
                f = bsdf.eval(ctx, si, si.to_local(ds.d), vis)
                L += dr.select(vis, beta * f * spec, 0.0)
            return L

        def _trace(self, scene, ray, si, active):
            """Whitted radiance of ``ray`` (whose first hit is ``si``): one symbolic loop."""
            ctx = mi.BSDFContext()
            half = mi.Point2f(0.5)
            max_depth = self.max_depth

            def bounce(ray, si, L, beta, depth, alive):
                hit = si.is_valid()
                bsdf = si.bsdf(ray)
                delta = mi.has_flag(bsdf.flags(), mi.BSDFFlags.Delta)
                L = self._direct(L, scene, si, bsdf, beta, hit & ~delta, ctx, half)
                mirror = hit & delta & (depth < max_depth)
                bs, weight = bsdf.sample(ctx, si, mi.Float(0.5), half, mirror)
                beta = dr.select(mirror, beta * weight, 0.0)
                ray = si.spawn_ray(si.to_world(bs.wo))
                alive = mirror & ((beta.x > 0.0) | (beta.y > 0.0) | (beta.z > 0.0))
                si = scene.ray_intersect(ray, alive)
                return ray, si, L, beta, depth + 1, alive

            state = (mi.Ray3f(ray), mi.SurfaceInteraction3f(si), mi.Spectrum(0.0),
                     mi.Spectrum(1.0), mi.UInt32(0), mi.Bool(active))
            # symbolic (the default mode): traced once, compiled into the frame's one kernel
            state = dr.while_loop(state, lambda *st: st[-1], bounce, mode="symbolic",
                                  labels=("ray", "si", "L", "beta", "depth", "alive"),
                                  label="rastray_whitted")
            return state[2]

        def to_string(self):
            return f"WhittedIntegrator[max_depth={self.max_depth}, shade={self.shade}]"

    mi.register_integrator(NAME, lambda props: WhittedIntegrator(props))


def configure(integrator, built, mi, dr, *, lit: bool) -> None:
    """Give an ``rastray_whitted`` instance what maps its hits to our AOVs (see the docstring)."""
    import numpy as np

    m = np.asarray(built.sensor.world_transform().matrix, dtype=np.float64)
    m = m.reshape(4, 4) if m.size == 16 else m[..., 0].reshape(4, 4)
    integrator.eye = mi.ScalarPoint3f(*m[:3, 3])
    fwd = m[:3, 2] / np.linalg.norm(m[:3, 2])
    integrator.forward = mi.ScalarVector3f(*fwd)
    ids = np.asarray(built.shape_ids, dtype=np.int64)
    table = np.zeros(int(ids.max(initial=0)) + 1, dtype=np.uint32)
    table[ids] = np.asarray(built.prim_offsets[:len(ids)], dtype=np.uint32)
    integrator.offsets = mi.UInt32(table)
    integrator.lit = bool(lit)
    if integrator.with_aovs:
        w, h = (int(v) for v in built.sensor.film().size())
        integrator.aov_float = dr.zeros(mi.Float, AOV_FLOATS * w * h)
        integrator.aov_prim = dr.zeros(mi.Int32, w * h)
        # materialised now: a scatter into a still-literal buffer is evaluated as a kernel of its
        # own (recomputing the hit), not as a side effect of the frame's kernel
        dr.eval(integrator.aov_float, integrator.aov_prim)


def aov_arrays(integrator, width: int, height: int, dr):
    """(depth (H, W) with inf on a miss, normal (H, W, 3), prim_id (H, W)) from the buffers."""
    import numpy as np

    dr.eval(integrator.aov_float, integrator.aov_prim)
    f = np.asarray(integrator.aov_float, dtype=np.float32).reshape(height, width, AOV_FLOATS)
    prim = np.asarray(integrator.aov_prim, dtype=np.int32).reshape(height, width)
    miss = prim < 0
    depth = f[..., 0].copy()
    depth[miss] = np.inf
    return depth, np.ascontiguousarray(f[..., 1:4]), prim.copy()
