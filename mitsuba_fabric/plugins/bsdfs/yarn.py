"""``<bsdf type="yarn">``: silk / cotton / wool / linen fibres.

Two models share one parameter set (colour, metallicity, roughness, anisotropy, eta):

``mode="surface"`` (default)
    The real-time "yarn shader" description turned into an energy-conserving, reciprocal
    microfacet model (BSDF-local x = fibre tangent ``sh_frame.s``):

    f = (1 - m) [ F_d(wi.h) D G / (4 cos_i cos_o)                      white dielectric GGX
                  + rho (1 - E(wi)) (1 - E(wo)) / (pi (1 - E_avg)) ]    coupled diffuse
        + m F_schlick(rho, wi.h) D G / (4 cos_i cos_o)                  tinted metal GGX

    D, G: anisotropic GGX (Smith, separable) with alpha_along = r (1 - a) along the fibre and
    alpha_across = r (1 + a) across it; F_d: exact dielectric Fresnel with ``eta``; E: the
    tabulated directional albedo of the white dielectric GGX lobe and E_avg its cosine-weighted
    mean (see ``lobes.SpecularAlbedo``). The diffuse lobe integrates to rho (1 - E(wi)), so a
    white (rho = 1) dielectric yarn reflects all energy at every angle and roughness; the
    metal lobe is single-scattering only and loses energy at high roughness (as Mitsuba's
    ``roughconductor``). One-sided (zero for wi or wo below the surface), like Mitsuba's
    native plugins; wrap in ``twosided`` if needed.

``mode="fibre"``
    Mitsuba's native ``hair`` BSDF (Chiang et al. 2016, a near-field dielectric fibre with
    R, TT, TRT and residual lobes), blended with the same metal GGX lobe by metallicity:
    f = (1 - m) f_hair + m f_metal. ``reflectance`` is converted to the fibre absorption
    sigma_a with Chiang et al.'s inversion (their eq. 9, per channel / wavelength), or
    ``sigma_a`` is given directly (units: 1 / fibre radius). Frame: hair wants its tangent on
    local y and measures the offset h = sin(gamma_i) from the normal on local z; our frame has
    the tangent on x, so directions are rotated by 90 degrees about n,
    (x, y, z)_hair = (-y, x, z)_ours (a proper rotation: hair frame = (-t, s, n)). hair derives
    h itself from wi and n (gamma_i = angle between n and wi projected into the fibre's cross
    section), which is exact when n is the normal of the hit fibre's own cylinder. Not
    reciprocal (Chiang's model; its flag is NonSymmetric); two-sided (light is scattered
    into the whole sphere). Two fixes around the native plugin (see ``_hair_sample`` and
    ``HAIR_MIN_LONGITUDINAL_ROUGHNESS``): hair 3.9.1's residual-lobe sampling bug is
    corrected, and the hair lobes' longitudinal roughness is kept >= 0.01 (float32 accuracy
    of hair's pdf).
"""
from __future__ import annotations

import math

import drjit as dr
import mitsuba as mi

from . import lobes as L
from ..create import create_plugin
from .ior import FIBRE_IOR, YARN_PRESETS
from ...variant import subclass, variant_class
from ...optics import hair, surface

MODES = ("surface", "fibre")
#: the fibre mode's surface lobes: the metal one (its dielectric part is the hair lobes)
METAL_LOBE = surface.Lobes(metal=True, glossy=False, diffuse=False)

ALLOWED = {
    "mode", "preset", "reflectance", "color", "metallicity", "roughness", "smoothness",
    "anisotropy", "eta",
    # fibre mode only
    "azimuthal_roughness", "scale_tilt", "sigma_a",
}
FIBRE_ONLY = ("azimuthal_roughness", "scale_tilt", "sigma_a")

DEFAULTS = {"eta": 1.55, "roughness": 0.3, "anisotropy": 0.0, "scale_tilt": 0.0}
DEFAULT_REFLECTANCE = 0.5
ETA_MIN, ETA_MAX = 1.0, 3.0
HAIR_MIN_LONGITUDINAL_ROUGHNESS = 0.01


def chiang_sigma_a_poly(beta_n: float) -> float:
    """Denominator of Chiang et al. 2016, eq. 9 (azimuthal roughness beta_n in [0, 1])."""
    b = beta_n
    return (5.969 - 0.215 * b + 2.532 * b ** 2 - 10.73 * b ** 3 + 5.574 * b ** 4 + 0.245 * b ** 5)


class _SigmaAImpl:
    """sigma_a = (ln(A) / poly(beta_n))^2 evaluated per channel/wavelength from a colour texture."""

    A_MIN = 1e-4  # keeps sigma_a finite for black input (transmittance ~ 1e-14 per pass)

    def __init__(self, reflectance, beta_n: float):
        self._base.__init__(self, mi.Properties())
        self.reflectance = reflectance
        self.inv_poly = 1.0 / chiang_sigma_a_poly(beta_n)

    def _sigma(self, a):
        return dr.square(dr.log(dr.clip(a, self.A_MIN, 1.0)) * self.inv_poly)

    def eval(self, si, active=True):
        return self._sigma(self.reflectance.eval(si, active))

    def eval_1(self, si, active=True):
        return self._sigma(self.reflectance.eval_1(si, active))

    def mean(self):
        return float(math.log(max(min(self.reflectance.mean(), 1.0), self.A_MIN)) ** 2 * self.inv_poly ** 2)

    def is_spatially_varying(self):
        return self.reflectance.is_spatially_varying()

    def to_string(self):
        return f"SigmaAFromReflectance[reflectance={self.reflectance}]"


def to_hair(v):
    """Our local (x = tangent, y = t, z = n) -> hair local (y = tangent, z = n)."""
    return mi.Vector3f(-v.y, v.x, v.z)


def from_hair(v):
    return mi.Vector3f(v.y, -v.x, v.z)


class _YarnImpl(L.LocalFrameBSDF):
    """``<bsdf type="yarn">``: silk, cotton, wool and linen fibres; one parameter set for two models,
    ``mode="surface"`` (an energy-conserving anisotropic microfacet model of the real-time yarn
    shader) and ``mode="fibre"`` (Mitsuba's ``hair`` blended with a metallic GGX lobe); see the
    module docstring for the formulas. BSDF-local x is the fibre tangent (``sh_frame.s``).

    .. pluginparameters::

     * - mode
       - |string|
       - ``surface``, ``fibre``
       - ``surface``
       - scattering model
     * - preset
       - |string|
       - ``none``, ``silk``, ``cotton``, ``wool``, ``linen``
       - ``none``
       - default ``eta``, ``roughness``, ``anisotropy``, ``scale_tilt`` (explicit values win)
     * - reflectance, color
       - |spectrum|
       - [0, 1]
       - 0.5
       - yarn colour; the base colour of the metallic lobe. Floats, rgb, spectra and textures are linear; a string (``"#c8a050"``, ``"0.78, 0.63, 0.31"``) or a plain 3-tuple is display-referred sRGB
     * - metallicity
       - |float|
       - [0, 1]
       - 0
       - blend from dielectric (0) to metal (1)
     * - roughness
       - |float|
       - [0.001, 1]
       - 0.3 (presets: silk 0.15, cotton 0.6, wool 0.4, linen 0.35)
       - surface mode: GGX alpha (RMS slope). Fibre mode: Chiang longitudinal roughness of the ``hair`` lobes (raised to at least 0.01) and GGX alpha of the metallic lobe
     * - smoothness
       - |float|
       - [0, 1]
       - --
       - real-time alternative to ``roughness``: roughness = max(0.001, (1 - smoothness)^2)
     * - anisotropy
       - |float|
       - [0, 1)
       - 0 (silk 0.7, cotton 0.3, wool 0.4, linen 0.5)
       - alpha_along = r (1 - a), alpha_across = r (1 + a), clamped to [1e-4, 2]: the fibres stretch the highlight across themselves
     * - eta
       - |float|
       - (1, 3] or a fibre name
       - 1.55
       - relative IOR of the fibre: ``silk`` 1.55, ``wool`` 1.55, ``cotton`` 1.55, ``linen`` 1.56
     * - azimuthal_roughness
       - |float|
       - [0.001, 1]
       - = ``roughness``
       - fibre mode only: Chiang azimuthal roughness
     * - scale_tilt
       - |float|
       - [-10, 10] degrees
       - 0 (wool 3)
       - fibre mode only: cuticle scale angle
     * - sigma_a
       - |spectrum|
       - [0, 10000] per fibre radius
       - from ``reflectance``
       - fibre mode only: absorption coefficient; replaces the one derived from the colour
    """

    def __init__(self, props):
        self._base.__init__(self, props)
        p = L.Params(props, "yarn", ALLOWED)
        preset = p.string("preset", "none", ("none",) + tuple(YARN_PRESETS))
        d = dict(DEFAULTS)
        d.update(YARN_PRESETS.get(preset, {}))
        self.preset = preset
        self.mode = p.string("mode", "surface", MODES)

        if self.mode != "fibre":
            given = [n for n in FIBRE_ONLY if p.has(n)]
            if given:
                raise p.error(f"parameter{'s' if len(given) > 1 else ''} "
                              f"{', '.join(repr(n) for n in given)} only apply to mode='fibre' "
                              f"(mode is '{self.mode}')")

        p.exclusive(("reflectance",), ("color",))
        p.exclusive(("roughness",), ("smoothness",))
        if p.has("smoothness"):
            s = p.number("smoothness", None, 0.0, 1.0)
            # real-time convention: perceptual roughness = 1 - smoothness, alpha = its square
            self.roughness = min(max((1.0 - s) ** 2, L.ROUGHNESS_MIN), L.ROUGHNESS_MAX)
        else:
            self.roughness = p.number("roughness", d["roughness"], L.ROUGHNESS_MIN, L.ROUGHNESS_MAX)
        self.metallicity = p.number("metallicity", 0.0, 0.0, 1.0)
        self.anisotropy = p.number("anisotropy", d["anisotropy"], 0.0, 1.0, hi_open=True)
        self.eta = self._parse_eta(p, d["eta"])
        cname = "color" if p.has("color") else "reflectance"
        self.reflectance = p.color(cname, DEFAULT_REFLECTANCE)

        self.alpha_u, self.alpha_v = L.anisotropic_alphas(self.roughness, self.anisotropy)
        self.distr = L.GGX(self.alpha_u, self.alpha_v)
        self.m = self.metallicity
        # every value is data (a scene that differs in values only renders with the same code);
        # the models' structure (mode, lobes) does not depend on them
        self.m_op = dr.opaque(mi.Float, self.m)
        self.eta_op = dr.opaque(mi.Float, self.eta)
        aniso_flag = mi.BSDFFlags.Anisotropic if self.alpha_u != self.alpha_v else mi.BSDFFlags.Empty

        if self.mode == "surface":
            self.albedo = L.SpecularAlbedo(self.eta, self.alpha_u, self.alpha_v)
            glossy = mi.BSDFFlags.GlossyReflection | mi.BSDFFlags.FrontSide | aniso_flag
            diffuse = mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.FrontSide
            self.m_components = [glossy, diffuse]
            self.m_flags = glossy | diffuse
        else:
            self.azimuthal_roughness = p.number("azimuthal_roughness", self.roughness,
                                                L.ROUGHNESS_MIN, L.ROUGHNESS_MAX)
            self.scale_tilt = p.number("scale_tilt", d["scale_tilt"], -10.0, 10.0, unit=" degrees")
            if p.has("sigma_a"):
                sigma_a = self._parse_sigma_a(p)
            else:
                sigma_a = sigma_a_texture_class()(self.reflectance, self.azimuthal_roughness)
            self.sigma_a = sigma_a
            # hair's pdf loses float32 accuracy for very narrow longitudinal lobes (it integrates
            # to 1.03 at roughness 3e-3 and 1.28 at 1e-3, vs 1.0002 at 1e-2): clamp the hair
            # lobes (not the metal lobe) to HAIR_MIN_LONGITUDINAL_ROUGHNESS.
            self.hair_roughness = max(self.roughness, HAIR_MIN_LONGITUDINAL_ROUGHNESS)
            # hair.cpp's longitudinal variance of the residual lobe, m_v[P_MAX] = 4 v0
            v = 4.0 * hair.constants(self.hair_roughness, self.azimuthal_roughness, self.scale_tilt)[0]
            self._v_residual = dr.opaque(mi.Float, v)
            self._exp_residual = dr.opaque(mi.Float, math.exp(-2.0 / v))
            self.hair = create_plugin(
                "hair", sigma_a=sigma_a, longitudinal_roughness=self.hair_roughness,
                azimuthal_roughness=self.azimuthal_roughness, scale_tilt=self.scale_tilt,
                int_ior=self.eta, ext_ior=1.0)
            fibre = (mi.BSDFFlags.Glossy | mi.BSDFFlags.FrontSide | mi.BSDFFlags.BackSide
                     | mi.BSDFFlags.Anisotropic | mi.BSDFFlags.NonSymmetric)
            metal = mi.BSDFFlags.GlossyReflection | mi.BSDFFlags.FrontSide | aniso_flag
            self.m_components = [fibre, metal]
            self.m_flags = fibre | metal

    # ------------------------------------------------------------------ parsing helpers
    @staticmethod
    def _parse_eta(p, default):
        if not p.has("eta"):
            return float(default)
        if p._type("eta") == mi.Properties.Type.String:
            name = str(p.raw("eta")).strip().lower()
            if name in FIBRE_IOR:
                return FIBRE_IOR[name]
            try:
                v = float(name)
            except ValueError:
                raise p.error(f"parameter 'eta' = {p.raw('eta')!r} is not a number nor a fibre "
                              f"preset; use a value in ({ETA_MIN:g}, {ETA_MAX:g}] or one of: "
                              f"{', '.join(FIBRE_IOR)}") from None
            if not (ETA_MIN < v <= ETA_MAX):
                raise p.error(f"parameter 'eta' = {v:g} is outside the allowed range "
                              f"({ETA_MIN:g}, {ETA_MAX:g}]")
            return v
        return p.number("eta", default, ETA_MIN, ETA_MAX, lo_open=True)

    @staticmethod
    def _parse_sigma_a(p):
        T = mi.Properties.Type
        t = p._type("sigma_a")
        if t in (T.Float, T.Integer):
            v = float(p.raw("sigma_a"))
            if not (math.isfinite(v) and 0 <= v <= 1e4):
                raise p.error(f"parameter 'sigma_a' = {v:g} is outside the allowed range [0, 10000] "
                              f"(1 / fibre radius)")
            return p.props.get_unbounded_texture("sigma_a")
        if t == T.Color:
            c = [float(x) for x in p.raw("sigma_a")]
            if not all(math.isfinite(x) and 0 <= x <= 1e4 for x in c):
                raise p.error(f"parameter 'sigma_a' = {tuple(c)} has a component outside the "
                              f"allowed range [0, 10000] (1 / fibre radius)")
            return p.props.get_unbounded_texture("sigma_a")
        if t == T.Spectrum:
            return p.props.get_unbounded_texture("sigma_a")
        if t == T.Object and isinstance(p.raw("sigma_a"), mi.Texture):
            return p.raw("sigma_a")
        raise p.error("parameter 'sigma_a' must be a float, rgb, spectrum or texture "
                      "(absorption per fibre radius)")

    # ------------------------------------------------------------------ common
    def _reflectance(self, si, active):
        return mi.Spectrum(self.reflectance.eval(si, active))

    # ------------------------------------------------------------------ surface mode
    def _glossy_prob(self, rho, e_wi, en_g, en_d):
        if not en_g:
            return mi.Float(0.0)
        if not en_d:
            return mi.Float(1.0)
        m = self.m_op
        w_g = m * dr.maximum(L.channel_mean(rho), 0.05) + (1.0 - m) * e_wi
        w_d = (1.0 - m) * dr.maximum(L.channel_mean(rho), 0.0) * (1.0 - e_wi)
        tot = w_g + w_d
        p = dr.select(tot > 0, w_g / dr.select(tot > 0, tot, 1.0), 1.0)
        return dr.select((w_d > 0) & (w_g > 0), dr.clip(p, 0.05, 0.95), p)

    def _surface_eval_pdf(self, ctx, si, wi, wo, active):
        en_g = ctx.is_enabled(mi.BSDFFlags.GlossyReflection, 0)
        en_d = ctx.is_enabled(mi.BSDFFlags.DiffuseReflection, 1)
        rho = self._reflectance(si, active)
        active = active & (wi.z > 0) & (wo.z > 0)
        e_wi = self.albedo.eval(wi, active)
        base, wih = L.microfacet_base(self.distr, wi, wo)
        diffuse = self.albedo.coupled_diffuse(wi, wo, e_wi, active) if en_d else 0.0
        value = mi.Spectrum(surface.yarn(rho, self.m_op, base, wih, self.eta_op, diffuse,
                                         surface.Lobes(metal=en_g, glossy=en_g, diffuse=en_d)))
        p_g = self._glossy_prob(rho, e_wi, en_g, en_d)
        pdf = mi.Float(0.0)
        if en_g:
            pdf += p_g * L.microfacet_pdf(self.distr, wi, wo)
        if en_d:
            pdf += (1.0 - p_g) * dr.maximum(wo.z, 0.0) * L.INV_PI
        value = dr.select(active, L.finite_or_zero(value), 0.0)
        pdf = dr.select(active, L.finite_or_zero(pdf), 0.0)
        return value, pdf

    def _surface_sample(self, ctx, si, wi, s1, s2, active):
        en_g = ctx.is_enabled(mi.BSDFFlags.GlossyReflection, 0)
        en_d = ctx.is_enabled(mi.BSDFFlags.DiffuseReflection, 1)
        active = active & (wi.z > 0)
        rho = self._reflectance(si, active)
        e_wi = self.albedo.eval(wi, active)
        p_g = self._glossy_prob(rho, e_wi, en_g, en_d)
        choose_g = s1 < p_g
        wo = dr.zeros(mi.Vector3f)
        if en_g:
            wo = L.microfacet_sample(self.distr, wi, s2)
        if en_d:
            wo = dr.select(choose_g, wo, mi.warp.square_to_cosine_hemisphere(s2))
        value, pdf = self._surface_eval_pdf(ctx, si, wi, wo, active)
        return L.select_sample(active & (en_g or en_d), choose_g, wo, value, pdf,
                               mi.BSDFFlags.GlossyReflection, mi.BSDFFlags.DiffuseReflection)

    # ------------------------------------------------------------------ fibre mode
    def _hair_si(self, si, wi):
        si_h = mi.SurfaceInteraction3f(si)
        si_h.wi = to_hair(wi)
        if mi.is_spectral:
            # hair weighs its lobes by luminance(a_p, wavelengths); outside the CIE range
            # (e.g. the all-zero si of mitsuba.chi2.BSDFAdapter) it returns garbage
            wl = si.wavelengths
            si_h.wavelengths = dr.clip(dr.select(dr.isfinite(wl), wl, 550.0), 360.0, 830.0)
        f = L.make_frame(si.sh_frame.n, si.sh_frame.s)
        si_h.sh_frame = mi.Frame3f(-f.t, f.s, f.n)
        return si_h

    def _fibre_eval_pdf(self, ctx, si, wi, wo, active):
        en_h = ctx.is_enabled(mi.BSDFFlags.Glossy, 0)
        en_m = ctx.is_enabled(mi.BSDFFlags.GlossyReflection, 1)
        value = dr.zeros(mi.Spectrum)
        pdf = mi.Float(0.0)
        p_h = self._hair_prob(en_h, en_m)
        if en_h:
            hv, hp = self.hair.eval_pdf(mi.BSDFContext(ctx.mode), self._hair_si(si, wi), to_hair(wo), active)
            value += (1.0 - self.m_op) * mi.Spectrum(hv)
            pdf += p_h * hp
        if en_m:
            rho = self._reflectance(si, active)
            base, wih = L.microfacet_base(self.distr, wi, wo)
            value += surface.yarn(rho, self.m_op, base, wih, self.eta_op, 0.0, METAL_LOBE)
            pdf += (1.0 - p_h) * L.microfacet_pdf(self.distr, wi, wo)
        value = dr.select(active, L.finite_or_zero(value), 0.0)
        pdf = dr.select(active, L.finite_or_zero(pdf), 0.0)
        return value, pdf

    def _hair_sample(self, ctx, si, wi, s1, s2, active):
        """hair.sample's direction (hair-local), with Mitsuba 3.9.1's residual-lobe bug fixed.

        In hair.cpp (3.9.1) ``sample`` leaves sin/cos(theta_ip) at 0 for the residual lobe
        p = P_MAX (its reframe loop runs over p < P_MAX only), so every residual sample gets
        sin(theta_o) = 0: all of them land on the fibre's normal plane, while ``pdf``/``eval``
        spread that lobe around the specular cone (Chiang/pbrt). Negligible for strongly
        absorbing hair, but not for nearly transparent fibres like silk (a chi^2 test of the
        native plugin fails for sigma_a <= 0.2). Those samples are recognised by
        sin(theta_o) == 0 exactly (other lobes hit it with probability ~0) and their
        longitudinal angle is redrawn as hair intends, from the same sample2 (u[1]);
        the azimuth (uniform for p = P_MAX) is kept. Weights are then recomputed as
        eval / pdf, so they are consistent with ``pdf``. Should hair be fixed upstream, no
        sample has sin(theta_o) == 0 and this is a no-op."""
        bs, _ = self.hair.sample(mi.BSDFContext(ctx.mode), self._hair_si(si, wi), s1, s2, active)
        wo = bs.wo
        resid = wo.y == 0.0
        v = self._v_residual
        cos_t = 1.0 + v * dr.log(s2.x + (1.0 - s2.x) * self._exp_residual)
        cos_t = dr.clip(dr.select(dr.isfinite(cos_t), cos_t, -1.0), -1.0, 1.0)
        sin_t = dr.safe_sqrt(1.0 - cos_t * cos_t)
        cos_p = dr.cos(2.0 * math.pi * s2.y)
        wi_h = to_hair(wi)
        sin_ti = dr.clip(wi_h.y, -1.0, 1.0)
        cos_ti = dr.safe_sqrt(1.0 - sin_ti * sin_ti)
        sin_to = dr.clip(-cos_t * sin_ti + sin_t * cos_p * cos_ti, -1.0, 1.0)
        cos_to = dr.safe_sqrt(1.0 - sin_to * sin_to)
        phi_o = dr.atan2(wo.z, wo.x)
        sp, cp = dr.sincos(phi_o)
        fixed = mi.Vector3f(cos_to * cp, sin_to, cos_to * sp)
        return dr.select(resid, fixed, wo)

    def _hair_prob(self, en_h, en_m):
        if en_h and en_m:
            return 1.0 - self.m_op
        return mi.Float(1.0 if en_h else 0.0)

    def _fibre_sample(self, ctx, si, wi, s1, s2, active):
        en_h = ctx.is_enabled(mi.BSDFFlags.Glossy, 0)
        en_m = ctx.is_enabled(mi.BSDFFlags.GlossyReflection, 1)
        p_h = self._hair_prob(en_h, en_m)
        choose_h = s1 < p_h
        wo = dr.zeros(mi.Vector3f)
        if en_h:
            s1h = dr.clip(s1 / dr.maximum(p_h, 1e-12), 0.0, 1.0 - 1e-7) if en_m else s1
            wo = from_hair(self._hair_sample(ctx, si, wi, s1h, s2, active))
        if en_m:
            wo_m = L.microfacet_sample(self.distr, wi, s2)
            wo = dr.select(choose_h, wo, wo_m)
            # a metal sample that leaves through the surface is a failed sample; it must not
            # be weighted by the hair lobe that happens to be non-zero there
            active = active & (choose_h | ((wi.z > 0) & (wo_m.z > 0)))
        value, pdf = self._fibre_eval_pdf(ctx, si, wi, wo, active)
        return L.select_sample(active & (en_h or en_m), choose_h, wo, value, pdf,
                               mi.BSDFFlags.Glossy, mi.BSDFFlags.GlossyReflection)

    # ------------------------------------------------------------------ BSDF interface
    def _eval_pdf_local(self, ctx, si, wi, wo, active):
        if self.mode == "surface":
            return self._surface_eval_pdf(ctx, si, wi, wo, active)
        return self._fibre_eval_pdf(ctx, si, wi, wo, active)

    def _sample_local(self, ctx, si, wi, s1, s2, active):
        if self.mode == "surface":
            return self._surface_sample(ctx, si, wi, s1, s2, active)
        return self._fibre_sample(ctx, si, wi, s1, s2, active)

    def traverse(self, callback):
        # the colour is a texture read at every evaluation (also by the fibre mode's absorption):
        # editing it through mi.traverse needs no rebuild; the numbers shape the lobes' tables
        callback.put("reflectance", self.reflectance, mi.ParamFlags.Differentiable)

    def to_string(self):
        extra = ""
        if self.mode == "fibre":
            extra = (f", azimuthal_roughness={self.azimuthal_roughness:g}, "
                     f"scale_tilt={self.scale_tilt:g}")
        return (f"YarnBSDF[mode={self.mode}, preset={self.preset}, roughness={self.roughness:g}, "
                f"anisotropy={self.anisotropy:g}, alpha_along={self.alpha_u:g}, "
                f"alpha_across={self.alpha_v:g}, metallicity={self.metallicity:g}, "
                f"eta={self.eta:g}{extra}, reflectance={self.reflectance}]")


def bsdf_class():
    """The ``yarn`` BSDF class for the current variant."""
    return variant_class("YarnBSDF", lambda: subclass("YarnBSDF", _YarnImpl, mi.BSDF))


def sigma_a_texture_class():
    return variant_class("SigmaAFromReflectance", lambda: subclass("SigmaAFromReflectance", _SigmaAImpl, mi.Texture))


def register():
    cls = bsdf_class()
    mi.register_bsdf("yarn", lambda props: cls(props))
