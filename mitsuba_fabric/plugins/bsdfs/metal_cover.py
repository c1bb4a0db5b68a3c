"""``<bsdf type="metal_cover">``: the flat gilt / silver / copper strip wound around a core yarn.

Model (BSDF-local x = strip direction ``sh_frame.s``):

    f = m * f_metal + (1 - m) * f_dielectric

f_metal
    Mitsuba's native ``roughconductor`` (anisotropic GGX with visible-normal sampling,
    alpha_u = ``roughness_along`` the strip, alpha_v = ``roughness_across``, exact conductor
    Fresnel from Mitsuba's spectral IOR tables, ``specular_reflectance`` = ``tint``).
    ``material="gilt_silver"`` (silver-gilt thread) is an area mixture of two such
    conductors, ``c * f_Au + (1 - c) * f_Ag`` with c = ``gold_coverage``: the gold layer of
    silver-gilt strips (0.1-1 um) is far thicker than gold's optical penetration depth
    (~15-50 nm in the visible), so where it is intact the strip reflects like bulk gold, and
    where it is worn through like bulk silver; thin-film interference is negligible.
f_dielectric
    For a tarnished / non-metallic strip surface: the same white dielectric GGX lobe
    (``dielectric_eta``) plus energy-coupled diffuse (``dielectric_reflectance``) as the
    yarn BSDF's surface mode, with the same anisotropic roughness.

Energy: single-scattering microfacet model, <= 1 (the conductor part loses energy at high
roughness; the dielectric part with white diffuse is lossless). Reciprocal. One-sided.
"""
from __future__ import annotations

import drjit as dr
import mitsuba as mi

from . import lobes as L
from ..create import create_plugin
from .ior import CONDUCTORS, GILT_SILVER_DEFAULT_GOLD_COVERAGE, METAL_PRESETS
from ...optics import surface
from ...variant import subclass, variant_class

ALLOWED = {
    "material", "gold_coverage", "roughness", "roughness_along", "roughness_across",
    "alpha_u", "alpha_v", "tint", "metallicity", "dielectric_reflectance", "dielectric_eta",
}

DEFAULT_ALONG = 0.05
DEFAULT_ACROSS = 0.15
DEFAULT_DIELECTRIC_REFLECTANCE = 0.5
DEFAULT_DIELECTRIC_ETA = 1.5


class _MetalCoverImpl(L.LocalFrameBSDF):
    """``<bsdf type="metal_cover">``: the flat gilt / silver / copper strip wound around a core
    yarn, f = m f_conductor + (1 - m) f_dielectric (see the module docstring). BSDF-local x is the
    strip direction (``sh_frame.s``).

    .. pluginparameters::

     * - material
       - |string|
       - ``gold``, ``silver``, ``copper``, ``gilt_silver``
       - ``gold``
       - conductor preset (Mitsuba's own spectral IOR data ``Au``, ``Ag``, ``Cu``)
     * - gold_coverage
       - |float|
       - [0, 1]
       - 0.85
       - ``gilt_silver`` only: area fraction of the strip where the gold layer is intact
     * - roughness_along, alpha_u
       - |float|
       - [0.001, 1]
       - 0.05
       - GGX alpha along the strip (local x)
     * - roughness_across, alpha_v
       - |float|
       - [0.001, 1]
       - 0.15
       - GGX alpha across the strip
     * - roughness
       - |float|
       - [0.001, 1]
       - --
       - isotropic shorthand: sets both
     * - tint
       - |spectrum|
       - [0, 1]
       - 1
       - multiplies the conductor reflectance (``specular_reflectance``); an sRGB string is accepted
     * - metallicity
       - |float|
       - [0, 1]
       - 1
       - 1 = bare metal; lower values blend towards a dielectric (tarnish, lost gilding, a membrane substrate)
     * - dielectric_reflectance
       - |spectrum|
       - [0, 1]
       - 0.5
       - diffuse colour of the dielectric part
     * - dielectric_eta
       - |float|
       - (1, 3]
       - 1.5
       - IOR of the dielectric part
    """

    def __init__(self, props):
        self._base.__init__(self, props)
        p = L.Params(props, "metal_cover", ALLOWED)
        self.material = p.string("material", "gold", METAL_PRESETS)
        if self.material == "gilt_silver":
            self.gold_coverage = p.number("gold_coverage", GILT_SILVER_DEFAULT_GOLD_COVERAGE, 0.0, 1.0)
        else:
            if p.has("gold_coverage"):
                raise p.error("parameter 'gold_coverage' only applies to material='gilt_silver' "
                              f"(material is '{self.material}')")
            self.gold_coverage = None

        p.exclusive(("roughness",), ("roughness_along", "roughness_across"), ("alpha_u", "alpha_v"))
        rmin, rmax = L.ROUGHNESS_MIN, L.ROUGHNESS_MAX
        if p.has("roughness"):
            r = p.number("roughness", None, rmin, rmax)
            self.alpha_u = self.alpha_v = r
        else:
            if p.has("alpha_u") or p.has("alpha_v"):
                nu, nv = "alpha_u", "alpha_v"
            else:
                nu, nv = "roughness_along", "roughness_across"
            self.alpha_u = p.number(nu, DEFAULT_ALONG, rmin, rmax)
            self.alpha_v = p.number(nv, DEFAULT_ACROSS, rmin, rmax)

        self.metallicity = p.number("metallicity", 1.0, 0.0, 1.0)
        self.m = self.metallicity
        self.m_op = dr.opaque(mi.Float, self.m)
        self.tint = p.color("tint", 1.0)
        self.dielectric_reflectance = p.color("dielectric_reflectance", DEFAULT_DIELECTRIC_REFLECTANCE)
        self.dielectric_eta = p.number("dielectric_eta", DEFAULT_DIELECTRIC_ETA, 1.0, 3.0, lo_open=True)

        self.dielectric_eta_op = dr.opaque(mi.Float, self.dielectric_eta)
        self.distr = L.GGX(self.alpha_u, self.alpha_v)
        # every value is data: both metals of a gilt silver strip and the dielectric part are in
        # the code whatever their weights (a weight of 0 contributes nothing)
        self.conductors = []  # (weight, roughconductor)
        if self.material == "gilt_silver":
            parts = [("Au", self.gold_coverage), ("Ag", 1.0 - self.gold_coverage)]
        else:
            parts = [(CONDUCTORS[self.material], 1.0)]
        for name, w in parts:
            self.conductors.append((dr.opaque(mi.Float, w), create_plugin(
                "roughconductor", material=name, distribution="ggx",
                alpha_u=self.alpha_u, alpha_v=self.alpha_v, sample_visible=True,
                specular_reflectance=self.tint)))
        self.albedo = L.SpecularAlbedo(self.dielectric_eta, self.alpha_u, self.alpha_v)

        aniso = mi.BSDFFlags.Anisotropic if self.alpha_u != self.alpha_v else mi.BSDFFlags.Empty
        glossy = mi.BSDFFlags.GlossyReflection | mi.BSDFFlags.FrontSide | aniso
        diffuse = mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.FrontSide
        self.m_components = [glossy, diffuse]
        self.m_flags = glossy | diffuse

    def _glossy_prob(self, rho_d, e_wi, en_g, en_d):
        if not en_g:
            return mi.Float(0.0)
        if not en_d:
            return mi.Float(1.0)
        m = self.m_op
        w_g = m + (1.0 - m) * e_wi
        w_d = (1.0 - m) * dr.maximum(L.channel_mean(rho_d), 0.0) * (1.0 - e_wi)
        tot = w_g + w_d
        p = dr.select(tot > 0, w_g / dr.select(tot > 0, tot, 1.0), 1.0)
        return dr.select((w_d > 0) & (w_g > 0), dr.clip(p, 0.05, 0.95), p)

    def _flags(self, ctx):
        en_g = ctx.is_enabled(mi.BSDFFlags.GlossyReflection, 0)
        en_d = ctx.is_enabled(mi.BSDFFlags.DiffuseReflection, 1)
        return en_g, en_d

    def _eval_pdf_local(self, ctx, si, wi, wo, active):
        en_g, en_d = self._flags(ctx)
        active = active & (wi.z > 0) & (wo.z > 0)
        value = dr.zeros(mi.Spectrum)
        pdf = mi.Float(0.0)
        rho_d = mi.Spectrum(self.dielectric_reflectance.eval(si, active))
        e_wi = self.albedo.eval(wi, active)
        if en_g:
            if self.conductors:
                si_c = mi.SurfaceInteraction3f(si)
                si_c.wi = wi
                cctx = mi.BSDFContext(ctx.mode)
                for w, c in self.conductors:
                    value += (self.m_op * w) * c.eval(cctx, si_c, wo, active)
        base, wih = L.microfacet_base(self.distr, wi, wo)
        diffuse = self.albedo.coupled_diffuse(wi, wo, e_wi, active) if en_d else 0.0
        value += surface.dielectric_layer(rho_d, self.m_op, base, wih, self.dielectric_eta_op, diffuse,
                                          surface.Lobes(metal=False, glossy=en_g, diffuse=en_d))
        p_g = self._glossy_prob(rho_d, e_wi, en_g, en_d)
        if en_g:
            pdf += p_g * L.microfacet_pdf(self.distr, wi, wo)
        if en_d:
            pdf += (1.0 - p_g) * dr.maximum(wo.z, 0.0) * L.INV_PI
        value = dr.select(active, L.finite_or_zero(value), 0.0)
        pdf = dr.select(active, L.finite_or_zero(pdf), 0.0)
        return value, pdf

    def _sample_local(self, ctx, si, wi, s1, s2, active):
        active = active & (wi.z > 0)
        en_g, en_d = self._flags(ctx)
        rho_d = mi.Spectrum(self.dielectric_reflectance.eval(si, active))
        e_wi = self.albedo.eval(wi, active)
        p_g = self._glossy_prob(rho_d, e_wi, en_g, en_d)
        choose_g = s1 < p_g
        wo = dr.zeros(mi.Vector3f)
        if en_g:
            wo = L.microfacet_sample(self.distr, wi, s2)
        if en_d:
            wo = dr.select(choose_g, wo, mi.warp.square_to_cosine_hemisphere(s2))
        value, pdf = self._eval_pdf_local(ctx, si, wi, wo, active)
        return L.select_sample(active & (en_g or en_d), choose_g, wo, value, pdf,
                               mi.BSDFFlags.GlossyReflection, mi.BSDFFlags.DiffuseReflection)

    def traverse(self, callback):
        # textures read at every evaluation (the tint also by the conductor lobes): editable in place
        callback.put("tint", self.tint, mi.ParamFlags.Differentiable)
        callback.put("dielectric_reflectance", self.dielectric_reflectance, mi.ParamFlags.Differentiable)

    def to_string(self):
        g = f", gold_coverage={self.gold_coverage:g}" if self.gold_coverage is not None else ""
        return (f"MetalCoverBSDF[material={self.material}{g}, roughness_along={self.alpha_u:g}, "
                f"roughness_across={self.alpha_v:g}, metallicity={self.metallicity:g}, "
                f"dielectric_eta={self.dielectric_eta:g}, tint={self.tint}]")


def bsdf_class():
    """The ``metal_cover`` BSDF class for the current variant (mi.BSDF is variant-specific)."""
    return variant_class("MetalCoverBSDF", lambda: subclass("MetalCoverBSDF", _MetalCoverImpl, mi.BSDF))


def register():
    cls = bsdf_class()
    mi.register_bsdf("metal_cover", lambda props: cls(props))
