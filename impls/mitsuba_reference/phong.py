"""Normalized Phong as a Mitsuba BSDF written in Python (registered as ``rastray_phong``).

``f = kd / pi + ks (e + 2) / (2 pi) max(0, dot(reflect(-wo, n), wi))^e``, with Mitsuba's naming:
``si.wi`` points to the viewer, ``wo`` to the light (local shading frame, n = +z). ``eval``
returns ``f cos(theta_o)`` as every Mitsuba BSDF does. One-sided (front side); the reference
wraps it in ``twosided`` like every other BSDF. Sampling is cosine-weighted (unbiased, not
importance-sampling the lobe: fine for a path-traced reference at high spp).

=========  =======  =========  ==============================================
parameter  type     default    meaning
=========  =======  =========  ==============================================
kd         texture  0.5        diffuse albedo (any Mitsuba texture)
ks         texture  0.3        specular colour
exponent   float    32         Phong exponent e
=========  =======  =========  ==============================================
"""
from __future__ import annotations

NAME = "rastray_phong"
_REGISTERED: set = set()


def register(mi, dr) -> None:
    if mi.variant() in _REGISTERED:
        return
    _REGISTERED.add(mi.variant())

    class PhongBSDF(mi.BSDF):
        def __init__(self, props):
            mi.BSDF.__init__(self, props)
            self.kd = props.get_texture("kd", 0.5)
            self.ks = props.get_texture("ks", 0.3)
            self.exponent = float(props.get("exponent", 32.0))
            flags = (mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.GlossyReflection
                     | mi.BSDFFlags.FrontSide)
            self.m_components = [flags]
            self.m_flags = flags

        def _f(self, si, wo, active):
            e = self.exponent
            cos_i = mi.Frame3f.cos_theta(si.wi)
            cos_o = mi.Frame3f.cos_theta(wo)
            # dot(reflect(-wo, n), wi) in the local frame
            cos_a = dr.maximum(-wo.x * si.wi.x - wo.y * si.wi.y + wo.z * si.wi.z, 0.0)
            kd = self.kd.eval(si, active)
            ks = self.ks.eval(si, active)
            f = kd * dr.inv_pi + ks * ((e + 2.0) * 0.5 * dr.inv_pi) * dr.power(cos_a, e)
            ok = active & (cos_i > 0.0) & (cos_o > 0.0)
            return dr.select(ok, f * cos_o, 0.0), ok, cos_o

        def eval(self, ctx, si, wo, active=True):
            return self._f(si, wo, active)[0]

        def pdf(self, ctx, si, wo, active=True):
            cos_i = mi.Frame3f.cos_theta(si.wi)
            cos_o = mi.Frame3f.cos_theta(wo)
            ok = active & (cos_i > 0.0) & (cos_o > 0.0)
            return dr.select(ok, cos_o * dr.inv_pi, 0.0)

        def eval_pdf(self, ctx, si, wo, active=True):
            val, ok, cos_o = self._f(si, wo, active)
            return val, dr.select(ok, cos_o * dr.inv_pi, 0.0)

        def sample(self, ctx, si, sample1, sample2, active=True):
            wo = mi.warp.square_to_cosine_hemisphere(sample2)
            bs = mi.BSDFSample3f()
            bs.wo = wo
            bs.pdf = mi.warp.square_to_cosine_hemisphere_pdf(wo)
            bs.eta = 1.0
            bs.sampled_type = mi.UInt32(+mi.BSDFFlags.GlossyReflection)
            bs.sampled_component = mi.UInt32(0)
            val, ok, _ = self._f(si, wo, active)
            weight = dr.select(ok & (bs.pdf > 0.0), val / dr.maximum(bs.pdf, 1e-30), 0.0)
            return bs, weight

        def eval_diffuse_reflectance(self, si, active=True):
            return self.kd.eval(si, active)

        def to_string(self):
            return f"PhongBSDF[exponent={self.exponent}]"

    mi.register_bsdf(NAME, lambda props: PhongBSDF(props))
