"""Validation of the fabric BSDFs (``yarn``, ``metal_cover``): chi^2 sampling-vs-pdf tests,
white furnace, reciprocity, robustness (no NaN/Inf) and parameter validation.

Run: ``python -m pytest tests/test_bsdfs.py`` (about 1.5 minutes on 2 shared cores).
"""
from __future__ import annotations

import math

import mitsuba_fabric  # noqa: F401  (selects a usable LLVM before drjit loads)
import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from mitsuba_fabric import FabricError
from mitsuba_fabric.plugins import bsdfs
from mitsuba_fabric.plugins.bsdfs import ior

RGB, SPEC = "llvm_ad_rgb", "llvm_ad_spectral"
WAVELENGTHS = [450.0, 520.0, 590.0, 650.0]


@pytest.fixture(scope="module", autouse=True)
def _restore_variant():
    """These tests switch between RGB and spectral variants; leave the process as found."""
    before = mi.variant()
    yield
    if before is not None:
        mi.set_variant(before)


def use(variant):
    mi.set_variant(variant)
    bsdfs.register()


def load(d):
    return mi.load_dict(dict(d))


def direction(theta_deg, phi_deg=0.0):
    t, p = math.radians(theta_deg), math.radians(phi_deg)
    return [math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), math.cos(t)]


def make_si(n, wi_local, frame=None):
    """SurfaceInteraction as the integrator builds it. Without ``frame`` the shading frame is
    left all-zero (a degenerate frame, as in mitsuba.chi2.BSDFAdapter): the BSDFs must only
    rely on the local directions."""
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    if frame is not None:
        si.sh_frame = frame
        si.n = frame.n
    si.wi = wi_local
    if mi.is_spectral:
        si.wavelengths = mi.Spectrum(WAVELENGTHS)
    return si


# ----------------------------------------------------------------------------- domains

class GnomonicDomain:
    """Zoomed chi^2 domain for very sharp lobes: the gnomonic (tangent-plane) chart around
    ``center``, w = normalize(center + x e1 + y e2), |x| <= hx, |y| <= hy. The density in
    (x, y) is pdf_omega * (w . center)^3."""

    def __init__(self, center, e1, hx, hy):
        c = np.asarray(center, float)
        c /= np.linalg.norm(c)
        e1 = np.asarray(e1, float)
        e1 = e1 - c * np.dot(c, e1)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(c, e1)
        self.c, self.e1, self.e2 = (mi.ScalarVector3f(*v) for v in (c, e1, e2))
        self.hx, self.hy = hx, hy

    def bounds(self):
        return mi.ScalarBoundingBox2f([-self.hx, -self.hy], [self.hx, self.hy])

    def aspect(self):
        return 1.0

    def map_forward(self, p):
        return dr.normalize(mi.Vector3f(self.c) + p.x * mi.Vector3f(self.e1) + p.y * mi.Vector3f(self.e2))

    def map_backward(self, w):
        cz = dr.dot(w, mi.Vector3f(self.c))
        inv = dr.select(cz > 0, dr.rcp(cz), 0.0)
        return mi.Vector2f(dr.dot(w, mi.Vector3f(self.e1)) * inv, dr.dot(w, mi.Vector3f(self.e2)) * inv)

    def inside(self, w):
        p = self.map_backward(w)
        return (dr.dot(w, mi.Vector3f(self.c)) > 0) & (dr.abs(p.x) <= self.hx) & (dr.abs(p.y) <= self.hy)

    def density_factor(self, w):
        return dr.maximum(dr.dot(w, mi.Vector3f(self.c)), 0.0) ** 3

    def fallback(self):
        return mi.Vector3f(self.c)


class BandDomain:
    """Equal-area band around the specular cone of a fibre with tangent x:
    (phi, u = w.x), u in [c - d, c + d] (Archimedes: dw = dphi du)."""

    def __init__(self, c, d):
        self.lo, self.hi = max(c - d, -1.0), min(c + d, 1.0)

    def bounds(self):
        return mi.ScalarBoundingBox2f([-math.pi, self.lo], [math.pi, self.hi])

    def aspect(self):
        return 0.5

    def map_forward(self, p):
        s = dr.safe_sqrt(1 - p.y * p.y)
        sp, cp = dr.sincos(p.x)
        return mi.Vector3f(p.y, s * cp, s * sp)

    def map_backward(self, w):
        return mi.Vector2f(dr.atan2(w.z, w.y), w.x)

    def inside(self, w):
        return (w.x >= self.lo) & (w.x <= self.hi)

    def density_factor(self, w):
        return mi.Float(1.0)

    def fallback(self):
        u = 0.5 * (self.lo + self.hi)
        return mi.Vector3f(u, math.sqrt(max(1 - u * u, 0.0)), 0.0)


class WedgeDomain:
    """Equal-area wedge (phi within +-d of phi0 about the fibre axis x, u = w.x in [-1, 1]),
    for fibre lobes that are very sharp in azimuth."""

    def __init__(self, phi0, d):
        self.phi0, self.d = phi0, d

    def bounds(self):
        return mi.ScalarBoundingBox2f([-self.d, -1.0], [self.d, 1.0])

    def aspect(self):
        return 1.0

    def map_forward(self, p):
        s = dr.safe_sqrt(1 - p.y * p.y)
        sp, cp = dr.sincos(p.x + self.phi0)
        return mi.Vector3f(p.y, s * cp, s * sp)

    def _dphi(self, w):
        d = dr.atan2(w.z, w.y) - self.phi0
        d = dr.select(d > math.pi, d - 2 * math.pi, d)
        return dr.select(d < -math.pi, d + 2 * math.pi, d)

    def map_backward(self, w):
        return mi.Vector2f(self._dphi(w), w.x)

    def inside(self, w):
        return dr.abs(self._dphi(w)) <= self.d

    def density_factor(self, w):
        return mi.Float(1.0)

    def fallback(self):
        return self.map_forward(mi.Point2f(0.0, 0.0))


def hair_r_lobe_azimuth(wi):
    """Azimuth (as WedgeDomain measures it) of the R lobe of hair for local ``wi``: hair's
    phi_o = phi_i - 2 gamma_i in hair coordinates (x_h, y_h, z_h) = (-y, x, z)."""
    xh, zh = -wi[1], wi[2]
    phi_i = math.atan2(zh, xh)
    g = math.acos(zh / math.hypot(xh, zh))
    g = g if xh < 0 else -g
    return math.pi - (phi_i - 2 * g)  # hair phi = atan2(z, -y) = pi - atan2(z, y)


def adapter(bsdf, wi_local, frame=None, domain=None):
    """(sample_func, pdf_func) for mi.chi2.ChiSquareTest, in world space when ``frame`` is
    given (directions pass through frame.to_local / to_world), optionally restricted to a
    zoomed ``domain`` (samples outside it get weight 0, the pdf gets the chart's Jacobian)."""
    ctx = mi.BSDFContext()

    def to_world(v):
        return frame.to_world(v) if frame is not None else v

    def to_local(v):
        return frame.to_local(v) if frame is not None else v

    def sample_func(sample):
        n = dr.width(sample)
        si = make_si(n, mi.Vector3f(*wi_local), frame)
        bs, weight = bsdf.sample(ctx, si, sample[0], mi.Point2f(sample[1], sample[2]))
        wo = to_world(bs.wo)
        w = dr.select(dr.all(mi.Spectrum(weight) == 0), 0.0, 1.0)
        if domain is not None:
            ins = domain.inside(wo)
            w = dr.select(ins, w, 0.0)
            wo = dr.select(ins, wo, domain.fallback())
        return wo, mi.Float(w)

    def pdf_func(wo):
        n = dr.width(wo)
        si = make_si(n, mi.Vector3f(*wi_local), frame)
        pdf = bsdf.pdf(ctx, si, to_local(wo))
        if domain is not None:
            pdf = pdf * domain.density_factor(wo)
        return pdf

    return sample_func, pdf_func


def skewed_frame():
    # a twisted fibre: tangent tilted 35 deg out of the surface and rotated; n not axis aligned
    n = dr.normalize(mi.Vector3f(0.3, -0.5, 0.81))
    tangent = mi.Vector3f(0.8, 0.45, 0.6)  # not orthogonal to n
    return bsdfs.make_frame(n, tangent)


def degenerate_frame():
    # tangent parallel to the normal -> make_frame falls back to coordinate_system(n)
    n = dr.normalize(mi.Vector3f(-0.2, 0.7, 0.4))
    return bsdfs.make_frame(n, n * 3.0)


def mirror(wi):
    return [-wi[0], -wi[1], wi[2]]


# ----------------------------------------------------------------------------- chi^2 cases
# (id, variant, bsdf dict, wi (local), frame kind, zoom spec)
# zoom: None (whole sphere), ("cap", half_x, half_y, e1) around the mirror direction, or
# ("band", half_width) around the fibre's specular cone, or ("wedge", half_angle) around the
# azimuth of the fibre's R lobe.

Y = "yarn"
YARN_CASES = [
    ("surf-r0.3-m0", RGB, dict(type=Y, roughness=0.3), direction(45), None, None),
    ("surf-r0.3-m1", RGB, dict(type=Y, roughness=0.3, metallicity=1.0, reflectance=0.9), direction(45, 20), None, None),
    ("surf-r0.3-m0.5-a0.8", RGB, dict(type=Y, roughness=0.3, metallicity=0.5, anisotropy=0.8), direction(45, 30), None, None),
    ("surf-r1-m0", RGB, dict(type=Y, roughness=1.0), direction(30), None, None),
    ("surf-r1-m1-a0.5", RGB, dict(type=Y, roughness=1.0, metallicity=1.0, anisotropy=0.5), direction(60, 70), None, None),
    ("surf-r0.1-m0.3-a0.5-grazing89", RGB, dict(type=Y, roughness=0.1, metallicity=0.3, anisotropy=0.5), direction(89, 10), None, None),
    ("surf-r1-m0-grazing89", RGB, dict(type=Y, roughness=1.0, reflectance=0.2), direction(89), None, None),
    ("surf-r1e-3-m1-zoom", RGB, dict(type=Y, roughness=1e-3, metallicity=1.0), direction(45), None, ("cap", 0.012, 0.012, [1, 0, 0])),
    ("surf-r1e-3-m0-zoom", RGB, dict(type=Y, roughness=1e-3, metallicity=0.0, reflectance=0.1), direction(30, 40), None, ("cap", 0.012, 0.012, [1, 0, 0])),
    ("surf-r1e-3-m0.5-a0.5-zoom", RGB, dict(type=Y, roughness=1e-3, metallicity=0.5, anisotropy=0.5), direction(60), None, ("cap", 0.012, 0.012, [1, 0, 0])),
    ("surf-skewed-frame", RGB, dict(type=Y, roughness=0.3, metallicity=0.5, anisotropy=0.7), direction(50, 200), "skewed", None),
    ("surf-degenerate-frame", RGB, dict(type=Y, roughness=0.2, metallicity=0.2, anisotropy=0.6), direction(35, 100), "degenerate", None),
    ("surf-smoothness-silk-preset", RGB, dict(type=Y, preset="silk", smoothness=0.6), direction(40, 80), None, None),
    ("surf-spectral-srgb-string", SPEC, dict(type=Y, roughness=0.3, metallicity=0.5, anisotropy=0.5, reflectance="#c8a050"), direction(45, 30), None, None),
    ("surf-spectral-r1-grazing89", SPEC, dict(type=Y, roughness=1.0, reflectance={"type": "rgb", "value": [0.8, 0.2, 0.1]}), direction(89, 45), None, None),
    ("fibre-r0.3-az0.8", RGB, dict(type=Y, mode="fibre", roughness=0.3, azimuthal_roughness=0.8), direction(45), None, None),
    ("fibre-r0.3", RGB, dict(type=Y, mode="fibre", roughness=0.3, reflectance=0.7), direction(45, 30), None, None),
    ("fibre-r1", RGB, dict(type=Y, mode="fibre", roughness=1.0), direction(30, 60), None, None),
    ("fibre-m0.5-a0.5", RGB, dict(type=Y, mode="fibre", roughness=0.4, metallicity=0.5, anisotropy=0.5), direction(50, 20), None, None),
    ("fibre-m1", RGB, dict(type=Y, mode="fibre", roughness=0.2, metallicity=1.0, anisotropy=0.5), direction(50, 20), None, None),
    ("fibre-grazing89", RGB, dict(type=Y, mode="fibre", roughness=0.5), direction(89, 90), None, None),
    ("fibre-wi-along-fibre", RGB, dict(type=Y, mode="fibre", roughness=0.5), direction(85, 0), None, None),
    ("fibre-wi-below-horizon", RGB, dict(type=Y, mode="fibre", roughness=0.5, reflectance=0.6), direction(120, 60), None, None),
    ("fibre-wool-preset-tilt3", RGB, dict(type=Y, mode="fibre", preset="wool", reflectance="#e0d8c0"), direction(40, 30), None, None),
    ("fibre-r1e-3-band", RGB, dict(type=Y, mode="fibre", roughness=1e-3, azimuthal_roughness=0.8), direction(40, 0), None, ("band", 0.02)),
    ("fibre-azimuthal1e-3-wedge", RGB, dict(type=Y, mode="fibre", roughness=0.5, azimuthal_roughness=1e-3), direction(60, 100), None, ("wedge", 0.01)),
    ("fibre-skewed-frame", RGB, dict(type=Y, mode="fibre", roughness=0.4, metallicity=0.2), direction(55, 140), "skewed", None),
    ("fibre-spectral", SPEC, dict(type=Y, mode="fibre", roughness=0.4, reflectance={"type": "rgb", "value": [0.7, 0.3, 0.2]}), direction(45, 30), None, None),
]

M = "metal_cover"
METAL_CASES = [
    ("gold-default-normal", RGB, dict(type=M), [0.0, 0.0, 1.0], None, None),
    ("gold-default-45", RGB, dict(type=M), direction(45, 30), None, None),
    ("gold-default-70", RGB, dict(type=M), direction(70, 100), None, None),
    ("gold-grazing89", RGB, dict(type=M, roughness_along=0.1, roughness_across=0.3), direction(89, 20), None, None),
    ("silver-iso0.3", RGB, dict(type=M, material="silver", roughness=0.3), direction(40), None, None),
    ("copper-r1", RGB, dict(type=M, material="copper", alpha_u=1.0, alpha_v=1.0), direction(60, 10), None, None),
    ("gilt-silver", RGB, dict(type=M, material="gilt_silver", roughness_along=0.1, roughness_across=0.4), direction(45, 60), None, None),
    ("gold-m0-dielectric", RGB, dict(type=M, metallicity=0.0, roughness=0.3), direction(30), None, None),
    ("gold-m0.5", RGB, dict(type=M, metallicity=0.5, roughness_along=0.2, roughness_across=0.05), direction(60, 45), None, None),
    ("gold-m0.5-r1-grazing89", RGB, dict(type=M, metallicity=0.5, roughness=1.0), direction(89, 70), None, None),
    ("gold-m0-r1-grazing89", RGB, dict(type=M, metallicity=0.0, roughness=1.0, dielectric_reflectance=0.9), direction(89), None, None),
    ("silver-r1e-3-zoom", RGB, dict(type=M, material="silver", roughness=1e-3), direction(45, 30), None, ("cap", 0.012, 0.012, [1, 0, 0])),
    ("gold-along1e-3-across0.3-zoom", RGB, dict(type=M, roughness_along=1e-3, roughness_across=0.3), direction(30), None, ("cap", 0.02, 1.2, [1, 0, 0])),
    ("gilt-m0.3-r1e-3-zoom", RGB, dict(type=M, material="gilt_silver", metallicity=0.3, roughness=1e-3), direction(50, 80), None, ("cap", 0.012, 0.012, [1, 0, 0])),
    ("gold-m0-r1e-3-zoom", RGB, dict(type=M, metallicity=0.0, roughness=1e-3), direction(20), None, ("cap", 0.012, 0.012, [1, 0, 0])),
    ("gold-skewed-frame", RGB, dict(type=M, roughness_along=0.05, roughness_across=0.25), direction(40, 250), "skewed", None),
    ("silver-degenerate-frame", RGB, dict(type=M, material="silver", metallicity=0.7, roughness_along=0.1, roughness_across=0.3), direction(50, 15), "degenerate", None),
    ("gold-tint-srgb", RGB, dict(type=M, tint="#ffe0c0", roughness_along=0.3, roughness_across=0.1), direction(35, 135), None, None),
    ("spectral-gold-45", SPEC, dict(type=M), direction(45, 30), None, None),
    ("spectral-gilt-silver", SPEC, dict(type=M, material="gilt_silver", roughness_along=0.05, roughness_across=0.3), direction(60, 10), None, None),
    ("spectral-copper-m0.5-grazing89", SPEC, dict(type=M, material="copper", metallicity=0.5, roughness=0.2), direction(89, 30), None, None),
    ("spectral-silver-r1", SPEC, dict(type=M, material="silver", roughness=1.0), direction(10), None, None),
]

N_CHI2 = len(YARN_CASES) + len(METAL_CASES)


def _frame(kind):
    if kind is None:
        return None
    return skewed_frame() if kind == "skewed" else degenerate_frame()


def run_chi2(variant, d, wi, frame_kind, zoom):
    use(variant)
    bsdf = load(d)
    frame = _frame(frame_kind)
    wi = [float(x) for x in np.asarray(wi, float) / np.linalg.norm(wi)]
    domain, res, ires, count = mi.chi2.SphericalDomain(), 101, 16, 1_000_000
    if zoom is not None and zoom[0] == "cap":
        _, hx, hy, e1 = zoom
        domain, res, ires, count = GnomonicDomain(mirror(wi), e1, hx, hy), 64, 8, 1_000_000
    elif zoom is not None and zoom[0] == "band":
        domain, res, ires, count = BandDomain(-wi[0], zoom[1]), 48, 8, 1_000_000
    elif zoom is not None and zoom[0] == "wedge":
        domain, res, ires, count = WedgeDomain(hair_r_lobe_azimuth(wi), zoom[1]), 48, 8, 1_000_000
    if zoom is None and wi[2] < 0.1:
        ires = 32  # lobes squeezed against the horizon need a finer pdf quadrature
    assert frame is None or zoom is None
    # with a frame, the histogram lives in world space (wo -> frame.to_world), as in a renderer
    sample_func, pdf_func = adapter(bsdf, wi, frame, None if zoom is None else domain)
    chi2 = mi.chi2.ChiSquareTest(domain=domain, sample_func=sample_func, pdf_func=pdf_func,
                                 sample_dim=3, sample_count=count, res=res, ires=ires)
    ok = chi2.run(significance_level=0.01, test_count=N_CHI2, quiet=True)
    assert ok, chi2.messages


@pytest.mark.parametrize("case", YARN_CASES, ids=[c[0] for c in YARN_CASES])
def test_chi2_yarn(case):
    _, variant, d, wi, frame, zoom = case
    run_chi2(variant, d, wi, frame, zoom)


@pytest.mark.parametrize("case", METAL_CASES, ids=[c[0] for c in METAL_CASES])
def test_chi2_metal_cover(case):
    _, variant, d, wi, frame, zoom = case
    run_chi2(variant, d, wi, frame, zoom)


# ----------------------------------------------------------------------------- helpers

def stratified(n, seed=0):
    rng = mi.PCG32(size=n, initstate=mi.UInt64(dr.arange(mi.UInt32, n)) + seed, initseq=mi.UInt64(7))
    return rng.next_float32(), mi.Point2f(rng.next_float32(), rng.next_float32())


def opaque_direction(wi):
    """``wi`` as data: every direction of a test shares one kernel."""
    return mi.Vector3f(*[dr.opaque(mi.Float, float(c)) for c in wi])


def channel_means(v):
    """Mean of each channel of ``v``, all channels computed by one kernel."""
    v = mi.Spectrum(v)
    dr.eval(v)
    return np.array([np.mean(v[i].numpy(), dtype=np.float64) for i in range(len(v))])


def albedo_sampled(bsdf, wi, n=1 << 18, frame=None):
    """sum over wo of f cos / pdf with the BSDF's own sampler (per channel, mean)."""
    si = make_si(n, opaque_direction(wi), frame)
    s1, s2 = stratified(n)
    _, w = bsdf.sample(mi.BSDFContext(), si, s1, s2)
    return channel_means(w)


def albedo_uniform(bsdf, wi, n=1 << 21, sphere=False):
    """Independent estimate of int eval dwo (no use of the BSDF's sampler or pdf)."""
    si = make_si(n, opaque_direction(wi))
    _, s2 = stratified(n, seed=11)
    if sphere:
        wo = mi.warp.square_to_uniform_sphere(s2)
        inv_pdf = 4 * math.pi
        v = bsdf.eval(mi.BSDFContext(), si, wo) * inv_pdf
    else:
        wo = mi.warp.square_to_uniform_hemisphere(s2)
        v = bsdf.eval(mi.BSDFContext(), si, wo) * (2 * math.pi)
    return channel_means(v)


# ----------------------------------------------------------------------------- energy

LOSSLESS_SURFACE = [
    (r, a, eta) for r in (1e-3, 0.1, 0.5, 1.0) for a in (0.0, 0.8) for eta in (1.55, 2.5)
]


@pytest.mark.parametrize("variant", [RGB, SPEC])
@pytest.mark.parametrize("r,a,eta", LOSSLESS_SURFACE)
def test_furnace_white_dielectric_yarn_is_lossless(variant, r, a, eta):
    """White (reflectance 1) dielectric surface yarn: E(wi) + (1 - E(wi)) = 1 at every angle."""
    use(variant)
    b = load(dict(type=Y, roughness=r, anisotropy=a, eta=eta, reflectance=1.0))
    for theta, phi in ((0, 0), (45, 30), (75, 60), (89, 10)):
        wi = direction(theta, phi)
        e = albedo_sampled(b, wi)
        assert np.all(np.abs(e - 1) < 0.01), (theta, e)
        if r >= 0.1:  # independent of the sampler (spiky lobes need the sampler)
            u = albedo_uniform(b, wi)
            assert np.all(np.abs(u - 1) < 0.01), (theta, u)


@pytest.mark.parametrize("variant", [RGB, SPEC])
def test_furnace_white_dielectric_metal_cover_is_lossless(variant):
    use(variant)
    for r_along, r_across in ((0.05, 0.15), (0.3, 0.3), (1.0, 0.5)):
        b = load(dict(type=M, metallicity=0.0, dielectric_reflectance=1.0,
                      roughness_along=r_along, roughness_across=r_across))
        for theta in (0, 50, 85):
            e = albedo_sampled(b, direction(theta, 20))
            assert np.all(np.abs(e - 1) < 0.01), (r_along, theta, e)


@pytest.mark.parametrize("variant", [RGB, SPEC])
def test_furnace_white_lossless_fibre(variant):
    """A non-absorbing dielectric fibre (reflectance 1 -> sigma_a = 0) scatters everything
    (into the whole sphere): checked with uniform sphere sampling, i.e. independently of the
    sampler, and with the sampler."""
    use(variant)
    for r, az in ((1e-3, 0.8), (0.3, 0.3), (0.3, 1.0), (1.0, 0.5)):
        b = load(dict(type=Y, mode="fibre", roughness=r, azimuthal_roughness=az, reflectance=1.0))
        for theta, phi in ((20, 0), (60, 45), (89, 90), (120, 30)):
            wi = direction(theta, phi)
            e = albedo_sampled(b, wi)
            assert np.all(np.abs(e - 1) < 0.01), (r, az, theta, e)
            if r >= 0.3:
                u = albedo_uniform(b, wi, sphere=True)
                assert np.all(np.abs(u - 1) < 0.015), (r, az, theta, u)


@pytest.mark.parametrize("variant", [RGB, SPEC])
def test_furnace_white_smooth_metal_is_lossless(variant):
    """Metallic yarn lobe with reflectance 1 (Schlick F = 1) at low roughness: the
    single-scattering GGX loses < 1 %."""
    use(variant)
    for r, thetas in ((1e-3, (0, 45, 75, 89)), (0.05, (0, 45, 60))):
        b = load(dict(type=Y, metallicity=1.0, roughness=r, reflectance=1.0))
        for theta in thetas:
            e = albedo_sampled(b, direction(theta, 30))
            assert np.all(np.abs(e - 1) < 0.01), (r, theta, e)


ENERGY_CASES = [
    dict(type=Y), dict(type=Y, metallicity=1.0, roughness=1.0, reflectance=1.0),
    dict(type=Y, metallicity=0.5, roughness=1.0, anisotropy=0.9, reflectance=1.0),
    dict(type=Y, roughness=1e-3, reflectance=1.0, eta=3.0),
    dict(type=Y, mode="fibre", roughness=0.2, reflectance=1.0, scale_tilt=5.0),
    dict(type=Y, mode="fibre", roughness=1.0, metallicity=0.5, reflectance=1.0),
    dict(type=M), dict(type=M, material="silver", roughness=1.0),
    dict(type=M, material="gilt_silver", roughness_along=1e-3, roughness_across=1.0),
    dict(type=M, material="copper", metallicity=0.3, dielectric_reflectance=1.0, roughness=1.0),
]


@pytest.mark.parametrize("variant", [RGB, SPEC])
@pytest.mark.parametrize("d", ENERGY_CASES, ids=lambda d: "-".join(f"{k}={v}" for k, v in d.items()))
def test_energy_never_exceeds_one(variant, d):
    use(variant)
    b = load(d)
    thetas = [0, 30, 60, 80, 89] + ([100, 150] if d.get("mode") == "fibre" else [])
    for theta in thetas:
        wi = direction(theta, 37)
        e = albedo_sampled(b, wi, n=1 << 17)
        assert np.all(e <= 1.005), (theta, e)
        assert np.all(e >= 0)


def test_metal_presets_match_mitsuba_ior_data():
    """Spectral metal_cover at roughness 1e-3 and normal incidence reflects the Fresnel
    reflectance of Mitsuba's IOR tables (gilt silver: the area mixture)."""
    use(SPEC)
    wl = np.array(WAVELENGTHS)
    expected = {m: ior.conductor_normal_reflectance(m, wl) for m in ("gold", "silver", "copper")}
    g = ior.GILT_SILVER_DEFAULT_GOLD_COVERAGE
    expected["gilt_silver"] = g * expected["gold"] + (1 - g) * expected["silver"]
    for m, ref in expected.items():
        e = albedo_sampled(load(dict(type=M, material=m, roughness=1e-3)), [0.0, 0.0, 1.0], n=1 << 14)
        assert np.allclose(e, ref, rtol=0.01, atol=0.0), (m, e, ref)
    # sanity of the data itself: gold and copper reflect red far more than blue; silver is flat
    assert expected["gold"][3] > expected["gold"][0] + 0.4
    assert expected["copper"][3] > expected["copper"][0] + 0.3
    assert np.ptp(expected["silver"]) < 0.1 and expected["silver"].min() > 0.9


def test_metal_presets_rgb_are_coloured():
    use(RGB)
    gold = albedo_sampled(load(dict(type=M, material="gold", roughness=1e-3)), [0.0, 0.0, 1.0], n=1 << 12)
    silver = albedo_sampled(load(dict(type=M, material="silver", roughness=1e-3)), [0.0, 0.0, 1.0], n=1 << 12)
    assert gold[0] > gold[1] > gold[2] and gold[2] < 0.6
    assert silver.min() > 0.85


# ----------------------------------------------------------------------------- reciprocity

RECIPROCAL_CASES = [
    dict(type=Y), dict(type=Y, roughness=0.05, metallicity=0.3, anisotropy=0.9, reflectance="#c08040"),
    dict(type=Y, roughness=1.0, metallicity=0.7, anisotropy=0.5),
    dict(type=Y, mode="fibre", metallicity=1.0, roughness=0.3, anisotropy=0.6),
    dict(type=M), dict(type=M, material="gilt_silver", metallicity=0.6, roughness_along=0.3, roughness_across=0.02),
    dict(type=M, material="copper", roughness=1.0, metallicity=0.0),
]


@pytest.mark.parametrize("variant", [RGB, SPEC])
@pytest.mark.parametrize("d", RECIPROCAL_CASES, ids=lambda d: "-".join(f"{k}={v}" for k, v in d.items()))
def test_reciprocity(variant, d):
    use(variant)
    b = load(d)
    n = 4096
    _, u1 = stratified(n, seed=3)
    _, u2 = stratified(n, seed=5)
    wa = mi.warp.square_to_uniform_hemisphere(u1)
    wb = mi.warp.square_to_uniform_hemisphere(u2)
    ctx = mi.BSDFContext()
    fab = mi.Spectrum(b.eval(ctx, make_si(n, wa), wb)) / wb.z
    fba = mi.Spectrum(b.eval(ctx, make_si(n, wb), wa)) / wa.z
    dr.eval(fab, fba)
    for i in range(len(fab)):
        x, y = fab[i].numpy(), fba[i].numpy()
        assert np.all(np.isfinite(x)) and np.any(x > 0)
        assert np.allclose(x, y, rtol=2e-3, atol=1e-5), np.max(np.abs(x - y) / (np.abs(y) + 1e-5))


def test_fibre_mode_is_not_reciprocal():
    """Documents why fibre mode is excluded above: Chiang's hair model is not reciprocal
    (h comes from wi, cuticle tilt shifts the lobes), so eval(wi, wo) != eval(wo, wi)."""
    use(RGB)
    b = load(dict(type=Y, mode="fibre", roughness=0.3, scale_tilt=3.0, reflectance=0.6))
    n = 4096
    _, u1 = stratified(n, seed=3)
    _, u2 = stratified(n, seed=5)
    wa = mi.warp.square_to_uniform_sphere(u1)
    wb = mi.warp.square_to_uniform_sphere(u2)
    ctx = mi.BSDFContext()
    fab = b.eval(ctx, make_si(n, wa), wb)[0].numpy()
    fba = b.eval(ctx, make_si(n, wb), wa)[0].numpy()
    rel = np.abs(fab - fba) / (np.maximum(fab, fba) + 1e-6)
    assert np.median(rel) > 0.01


# ----------------------------------------------------------------------------- robustness

def special_directions():
    dirs = [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1],
            [0, 0, 0], [1, 0, 1e-8], [1, 1e-8, 0], [0, 1, -1e-8], [2, 0, 0], [1e-30, 0, 1e-30],
            [float("nan"), 0, 1], [float("inf"), 0, 1], [0, 0, float("-inf")]]
    for t in (0, 30, 60, 89, 89.99, 90, 90.01, 91, 120, 179.9, 180):
        for p in (0, 45, 90, 180, 270):
            dirs.append(direction(t, p))
    return np.array(dirs, dtype=np.float64)


ROBUST_CASES = [
    dict(type=Y), dict(type=Y, roughness=1e-3, metallicity=1.0, anisotropy=0.999),
    dict(type=Y, roughness=1.0, metallicity=0.5, anisotropy=0.5, eta=3.0),
    dict(type=Y, roughness=1e-3, reflectance=0.0),
    dict(type=Y, mode="fibre"), dict(type=Y, mode="fibre", roughness=1e-3, azimuthal_roughness=1e-3, reflectance=0.0),
    dict(type=Y, mode="fibre", roughness=1.0, azimuthal_roughness=1.0, metallicity=0.5, scale_tilt=-10.0, reflectance=1.0),
    dict(type=M), dict(type=M, material="gilt_silver", roughness=1e-3, metallicity=0.5),
    dict(type=M, material="copper", roughness_along=1e-3, roughness_across=1.0, metallicity=0.0),
]


def frames(n):
    """zero frame, NaN frame, tangent-parallel-to-normal frame (make_frame fallback), skewed."""
    zero = None
    nan = mi.Frame3f(mi.Vector3f(float("nan")), mi.Vector3f(0.0), mi.Vector3f(0, 0, 1))
    return [zero, nan, degenerate_frame(), skewed_frame()]


def robustness_inputs():
    """Every pair of special directions (wi, wo) and sample values spread over [0, 1]."""
    dirs = special_directions()
    k = len(dirs)
    wi_np = np.repeat(dirs, k, axis=0)
    wo_np = np.tile(dirs, (k, 1))
    n = len(wi_np)
    wi = mi.Vector3f(*[mi.Float(wi_np[:, j].astype(np.float32)) for j in range(3)])
    wo = mi.Vector3f(*[mi.Float(wo_np[:, j].astype(np.float32)) for j in range(3)])
    ctx = mi.BSDFContext()
    u = np.linspace(0, 1, n).astype(np.float32)
    s1 = mi.Float(u)
    s2 = mi.Point2f(mi.Float(u[::-1].copy()), mi.Float(((u * 7.3) % 1.0).astype(np.float32)))
    return n, wi, wo, ctx, u, s1, s2


@pytest.mark.isolated  # a crash in the JIT-compiled code fails this case by name, not the whole run
@pytest.mark.parametrize("variant", [RGB, SPEC])
@pytest.mark.parametrize("d", ROBUST_CASES, ids=lambda d: "-".join(f"{k}={v}" for k, v in d.items()))
def test_no_nan_or_inf(variant, d):
    use(variant)
    b = load(d)
    n, wi, wo, ctx, u, s1, s2 = robustness_inputs()
    for frame in frames(n):
        si = make_si(n, wi, frame)
        if frame is None and mi.is_spectral:
            si.wavelengths = dr.zeros(mi.Spectrum, n)  # also the all-zero si of BSDFAdapter
        v, p = b.eval_pdf(ctx, si, wo)
        outs = [mi.Spectrum(v), mi.Spectrum(b.eval(ctx, si, wo)), mi.Spectrum(p), mi.Spectrum(b.pdf(ctx, si, wo))]
        bs, w = b.sample(ctx, si, s1, s2)
        outs += [mi.Spectrum(w), mi.Spectrum(bs.pdf)]
        wos = []
        for s in (0.0, 1.0):  # boundary sample values
            bs2, w2 = b.sample(ctx, si, mi.Float(np.full(n, s, np.float32)),
                               mi.Point2f(mi.Float(np.full(n, s, np.float32)), mi.Float(u)))
            outs += [mi.Spectrum(w2), mi.Spectrum(bs2.pdf)]
            wos.append(bs2.wo)
        dr.eval(outs, wos, bs.wo)        # every output of a frame from one kernel
        for wo2 in wos:
            assert np.all(np.isfinite(np.stack([wo2.x.numpy(), wo2.y.numpy(), wo2.z.numpy()])))
        for o in outs:
            arr = np.stack([o[i].numpy() for i in range(len(o))])
            assert np.all(np.isfinite(arr)), "non-finite output"
            assert np.all(arr >= 0), "negative output"
        wo_s = np.stack([bs.wo.x.numpy(), bs.wo.y.numpy(), bs.wo.z.numpy()])
        assert np.all(np.isfinite(wo_s))


TABLE_CASES = [dict(type=Y), dict(type=Y, anisotropy=0.5),
               dict(type=M, material="gilt_silver", metallicity=0.5)]  # BSDFs with an albedo table


@pytest.mark.isolated
@pytest.mark.parametrize("d", TABLE_CASES, ids=lambda d: "-".join(f"{k}={v}" for k, v in d.items()))
def test_table_lookups_stay_in_bounds(d, capfd):
    """Under Dr.Jit's debug mode every gather checks its index: a non-finite direction (a sampled
    wo of an inactive lane, a NaN wi) must never become a table index. Such an index faults on
    AVX2 and reads beside the table on AVX-512; the check catches it on any CPU."""
    use(RGB)
    b = load(d)
    n, wi, wo, ctx, u, s1, s2 = robustness_inputs()
    dr.set_flag(dr.JitFlag.Debug, True)
    try:
        for frame in frames(n):
            si = make_si(n, wi, frame)
            bs, w = b.sample(ctx, si, s1, s2)
            v, p = b.eval_pdf(ctx, si, wo)
            dr.eval(bs, w, v, p)
    finally:
        dr.set_flag(dr.JitFlag.Debug, False)
    err = capfd.readouterr().err
    assert "out-of-bounds" not in err, err[:2000]


def test_lattice_cell_of_non_finite_coordinates():
    use(RGB)
    x = mi.Float([float("nan"), float("inf"), -float("inf"), -3.0, 0.0, 2.5, 7.0, 9.0])
    from mitsuba_fabric.plugins.bsdfs.lobes import lattice_cell
    i, f = lattice_cell(x, 8)
    assert i.numpy().tolist() == [0, 0, 0, 0, 0, 2, 6, 6]
    assert np.allclose(f.numpy(), [0, 0, 0, 0, 0, 0.5, 1, 1])


# ----------------------------------------------------------------------------- frames

def test_make_frame():
    use(RGB)
    f = bsdfs.make_frame(mi.Vector3f(0, 0, 2), mi.Vector3f(1, 0, 1))  # skewed tangent
    assert np.allclose([f.s.x[0], f.s.y[0], f.s.z[0]], [1, 0, 0], atol=1e-6)
    assert np.allclose([f.t.x[0], f.t.y[0], f.t.z[0]], [0, 1, 0], atol=1e-6)
    for n, t in (([0, 0, 1], [0, 0, 5]), ([0, 0, 1], [0, 0, 0]), ([0, 0, 0], [1, 0, 0]),
                 ([float("nan"), 0, 1], [1, 0, 0]), ([0.3, 0.2, 0.9], [float("inf"), 0, 0])):
        f = bsdfs.make_frame(mi.Vector3f(*n), mi.Vector3f(*t))
        m = np.array([[v.x[0], v.y[0], v.z[0]] for v in (f.s, f.t, f.n)])
        assert np.all(np.isfinite(m)), (n, t)
        assert np.allclose(m @ m.T, np.eye(3), atol=1e-5), (n, t)
        assert np.allclose(np.cross(m[0], m[1]), m[2], atol=1e-5)


def test_fibre_mode_tangent_is_sh_frame_s():
    """Fibre mode scatters onto the specular cone of a fibre along local x (= sh_frame.s):
    wo.x ~ -wi.x, while the components across the fibre are spread."""
    use(RGB)
    b = load(dict(type=Y, mode="fibre", roughness=0.05, azimuthal_roughness=0.5, reflectance=0.8))
    wi = direction(60, 20)
    n = 1 << 16
    si = make_si(n, mi.Vector3f(*wi))
    s1, s2 = stratified(n)
    bs, w = b.sample(mi.BSDFContext(), si, s1, s2)
    x = bs.wo.x.numpy()
    y = bs.wo.y.numpy()
    assert abs(np.median(x) + wi[0]) < 0.01  # on the cone around the tangent x
    assert np.percentile(np.abs(x + wi[0]), 90) < 0.1
    assert np.std(y) > 0.2  # spread around the fibre
    # and equals native hair with the frame rotated 90 degrees about n: (x, y, z) -> (-y, x, z)
    hair = load(dict(type="hair", sigma_a={"type": "rgb", "value": [0.3, 0.3, 0.3]},
                     longitudinal_roughness=0.2, azimuthal_roughness=0.4, int_ior=1.55, ext_ior=1.0, scale_tilt=2.0))
    yarn = load(dict(type=Y, mode="fibre", roughness=0.2, azimuthal_roughness=0.4, eta=1.55,
                     scale_tilt=2.0, sigma_a={"type": "rgb", "value": [0.3, 0.3, 0.3]}))
    _, u1 = stratified(4096, seed=1)
    _, u2 = stratified(4096, seed=2)
    a = mi.warp.square_to_uniform_sphere(u1)
    c = mi.warp.square_to_uniform_sphere(u2)
    rot = lambda v: mi.Vector3f(-v.y, v.x, v.z)  # noqa: E731
    ctx = mi.BSDFContext()
    vy = yarn.eval(ctx, make_si(4096, a), c)[0].numpy()
    vh = hair.eval(ctx, make_si(4096, rot(a)), rot(c))[0].numpy()
    assert np.allclose(vy, vh, rtol=1e-4, atol=1e-6)


def test_surface_anisotropy_stretches_across_the_fibre():
    use(RGB)
    b = load(dict(type=Y, metallicity=1.0, roughness=0.2, anisotropy=0.8))
    n = 1 << 15
    si = make_si(n, mi.Vector3f(0, 0, 1))
    s1, s2 = stratified(n)
    bs, _ = b.sample(mi.BSDFContext(), si, s1, s2)
    assert np.std(bs.wo.y.numpy()) > 3 * np.std(bs.wo.x.numpy())
    # metal_cover: alpha_u along the strip (x)
    b = load(dict(type=M, roughness_along=0.02, roughness_across=0.3))
    bs, _ = b.sample(mi.BSDFContext(), si, s1, s2)
    assert np.std(bs.wo.y.numpy()) > 5 * np.std(bs.wo.x.numpy())


# ----------------------------------------------------------------------------- colours & textures

def test_srgb_strings_are_decoded_with_colour_science():
    import colour
    use(RGB)
    si = make_si(1, mi.Vector3f(0, 0, 1))
    expect = colour.cctf_decoding(np.array([200, 160, 80]) / 255.0, function="sRGB")
    for value in ("#c8a050", "200/255, 160/255, 80/255"):
        if "/" in value:
            value = ", ".join(f"{x / 255.0:.9f}" for x in (200, 160, 80))
        b = load(dict(type=Y, reflectance=value))
        got = np.array([c[0] for c in b.reflectance.eval(si)])
        assert np.allclose(got, expect, atol=1e-5), (value, got, expect)
    b = load(dict(type=Y, reflectance="#fff"))
    assert np.allclose([c[0] for c in b.reflectance.eval(si)], 1.0)
    b = load(dict(type=Y, color=[0.5, 0.5, 0.5]))  # plain tuple = display sRGB
    assert np.allclose([c[0] for c in b.reflectance.eval(si)], colour.cctf_decoding(0.5, function="sRGB"), atol=1e-5)
    b = load(dict(type=Y, reflectance={"type": "rgb", "value": [0.5, 0.5, 0.5]}))  # rgb = linear
    assert np.allclose([c[0] for c in b.reflectance.eval(si)], 0.5)


@pytest.mark.parametrize("variant", [RGB, SPEC])
def test_textured_reflectance(variant):
    """A bitmap texture drives the colour per uv in both modes (fibre mode: through sigma_a)."""
    use(variant)
    data = np.zeros((2, 2, 3), np.float32)
    data[:, 0] = [0.9, 0.9, 0.9]
    data[:, 1] = [0.05, 0.05, 0.05]
    tex = {"type": "bitmap", "bitmap": mi.Bitmap(data), "filter_type": "nearest", "raw": False}
    for mode in ("surface", "fibre"):
        b = load(dict(type=Y, mode=mode, reflectance=dict(tex)))
        n = 1 << 15
        res = []
        for u in (0.25, 0.75):
            si = make_si(n, mi.Vector3f(*direction(30)))
            si.uv = mi.Point2f(u, 0.5)
            s1, s2 = stratified(n)
            _, w = b.sample(mi.BSDFContext(), si, s1, s2)
            res.append(float(dr.mean(mi.Spectrum(w)[0])[0]))
        assert res[0] > res[1] + 0.3, (mode, res)


# ----------------------------------------------------------------------------- parameters

BAD = [
    (dict(type=Y, roughness=0.0), ["roughness", "[0.001, 1]"]),
    (dict(type=Y, roughness=1.5), ["roughness", "[0.001, 1]"]),
    (dict(type=Y, roughness="rough"), ["roughness", "number"]),
    (dict(type=Y, metallicity=1.2), ["metallicity", "[0, 1]"]),
    (dict(type=Y, metallicity=-0.1), ["metallicity", "[0, 1]"]),
    (dict(type=Y, anisotropy=1.0), ["anisotropy", "[0, 1)"]),
    (dict(type=Y, smoothness=2.0), ["smoothness", "[0, 1]"]),
    (dict(type=Y, roughness=0.3, smoothness=0.5), ["roughness", "smoothness", "exclusive"]),
    (dict(type=Y, eta=0.9), ["eta", "(1, 3]"]),
    (dict(type=Y, eta="kevlar"), ["eta", "silk"]),
    (dict(type=Y, mode="volume"), ["mode", "surface", "fibre"]),
    (dict(type=Y, preset="nylon"), ["preset", "silk", "cotton", "wool"]),
    (dict(type=Y, roughnes=0.3), ["unknown parameter", "roughnes", "roughness"]),
    (dict(type=Y, reflectance=1.5), ["reflectance", "[0, 1]"]),
    (dict(type=Y, reflectance={"type": "rgb", "value": [0.5, 1.2, 0.5]}), ["reflectance", "[0, 1]"]),
    (dict(type=Y, reflectance="#12345"), ["reflectance", "#rrggbb"]),
    (dict(type=Y, reflectance="1.2, 0, 0"), ["reflectance", "[0, 1]"]),
    (dict(type=Y, scale_tilt=2.0), ["scale_tilt", "mode='fibre'"]),
    (dict(type=Y, mode="fibre", scale_tilt=20.0), ["scale_tilt", "[-10, 10]", "degrees"]),
    (dict(type=Y, mode="fibre", azimuthal_roughness=0.0), ["azimuthal_roughness", "[0.001, 1]"]),
    (dict(type=Y, mode="fibre", sigma_a=-1.0), ["sigma_a", "[0, 10000]"]),
    (dict(type=M, material="platinum"), ["material", "gold", "silver", "copper", "gilt_silver"]),
    (dict(type=M, roughness_along=0.0), ["roughness_along", "[0.001, 1]"]),
    (dict(type=M, alpha_v=2.0), ["alpha_v", "[0.001, 1]"]),
    (dict(type=M, roughness=0.1, alpha_u=0.1), ["exclusive", "roughness", "alpha_u"]),
    (dict(type=M, metallicity=2.0), ["metallicity", "[0, 1]"]),
    (dict(type=M, gold_coverage=0.5), ["gold_coverage", "gilt_silver"]),
    (dict(type=M, material="gilt_silver", gold_coverage=1.5), ["gold_coverage", "[0, 1]"]),
    (dict(type=M, dielectric_eta=1.0), ["dielectric_eta", "(1, 3]"]),
    (dict(type=M, tint="red"), ["tint", "#rrggbb"]),
    (dict(type=M, alpha=0.1), ["unknown parameter", "'alpha'", "alpha_u"]),
]


@pytest.mark.parametrize("d,needles", BAD, ids=[str(i) for i in range(len(BAD))])
def test_bad_parameters_raise_clear_errors(d, needles):
    use(RGB)
    with pytest.raises(RuntimeError) as e:  # Mitsuba's loader wraps the plugin's FabricError
        load(d)
    msg = str(e.value)
    assert "FabricError" in msg
    for s in needles:
        assert s in msg, (s, msg)


def test_direct_construction_raises_fabric_error():
    use(RGB)
    props = mi.Properties("yarn")
    props["metallicity"] = 3.0
    with pytest.raises(FabricError, match=r"metallicity.*\[0, 1\]"):
        bsdfs.YarnBSDF(props)
    props = mi.Properties("metal_cover")
    props["material"] = "tin"
    with pytest.raises(FabricError, match="material"):
        bsdfs.MetalCoverBSDF(props)


@pytest.mark.parametrize("variant", [RGB, SPEC])
def test_xml_loading_and_native_bsdfs_still_work(variant):
    use(variant)
    b = mi.load_string("""<bsdf version="3.0.0" type="yarn">
        <string name="mode" value="fibre"/><string name="eta" value="silk"/>
        <rgb name="reflectance" value="0.6, 0.3, 0.2"/><float name="roughness" value="0.2"/>
    </bsdf>""")
    assert "mode=fibre" in b.to_string() and "eta=1.55" in b.to_string()
    b = mi.load_string("""<bsdf version="3.0.0" type="metal_cover">
        <string name="material" value="gilt_silver"/><float name="roughness_along" value="0.05"/>
        <float name="roughness_across" value="0.2"/><spectrum name="tint" value="0.9"/>
    </bsdf>""")
    assert "gilt_silver" in b.to_string()
    for native in ("diffuse", "roughconductor", "hair", "roughplastic"):
        assert mi.load_dict({"type": native}) is not None


@pytest.mark.parametrize("variant", [RGB, SPEC])
def test_render_with_native_path_integrator(variant):
    """The plugins work inside Mitsuba's own (symbolic-loop) path integrator."""
    from mitsuba_fabric.jobs import bsdf_preview as preview
    use(variant)
    for name in ("yarn_silk_surface", "yarn_silk_fibre", "metal_cover_gilt_silver"):
        bsdf, _ = preview.PRESETS[name]
        img = np.array(mi.render(mi.load_dict(preview.scene_dict(dict(bsdf), resolution=16, spp=4))))
        assert np.all(np.isfinite(img)) and img.mean() > 0.01, name
