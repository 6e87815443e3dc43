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

AOVs (film channels after the colour, first hit of the camera ray): ``depth`` (view-space z,
0 on a miss: the host turns it into ``inf``), ``nx ny nz`` (``si.sh_frame.n``, not flipped),
``prim`` (global primitive id as a float, -1 on a miss; exact below 2^24 primitives).

=============  =====  =======  ====================================================
property       type   default  meaning
=============  =====  =======  ====================================================
max_depth      int    16       mirror bounces followed
shade          bool   true     false: only the AOVs (the colour is 0), no shading
aovs           bool   true     write the five AOV channels
=============  =====  =======  ====================================================

Python attributes set after construction (:func:`configure`): ``eye`` and ``forward`` (the
sensor's position and axis in Mitsuba's world), ``offsets`` (``mi.UInt32`` table: a shape's
registry id -> its first global primitive id), ``lit`` (the scene has lights).
"""
from __future__ import annotations

NAME = "rastray_whitted"
AOV_NAMES = ("depth", "nx", "ny", "nz", "prim")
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

        def aov_names(self):
            return list(AOV_NAMES) if self.with_aovs else []

        def sample(self, scene, sampler, ray, medium=None, active=True):
            primary = mi.Ray3f(ray)
            si0 = scene.ray_intersect(primary, active)
            L = self._trace(scene, primary, si0, active) if self.shade else mi.Spectrum(0.0)
            aovs = []
            if self.with_aovs:
                hit0 = si0.is_valid()
                # Mitsuba starts camera rays on the near plane: measure t from the eye
                t_eye = si0.t + dr.norm(primary.o - self.eye)
                z = dr.select(hit0, t_eye * dr.dot(primary.d, self.forward), 0.0)
                n = dr.select(hit0, si0.sh_frame.n, 0.0)
                sid = dr.reinterpret_array(mi.UInt32, si0.shape)
                first = dr.gather(mi.UInt32, self.offsets, sid, hit0)
                prim = dr.select(hit0, mi.Float(first + si0.prim_index), -1.0)
                aovs = [z, n.x, n.y, n.z, prim]
            return L, mi.Bool(True), aovs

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
