"""The rough-fibre scattering model of Chiang et al. 2016 as Mitsuba's ``hair`` plugin evaluates
it, written in the restricted form of :mod:`mitsuba_fabric.field.ops` for the real-time port (the
reference renders Mitsuba's own plugin, which is what this is checked against).

Local frame: x = the fibre's tangent, z = the normal (the hair frame inside is (-y, x, z)). The
lobes R, TT and TRT are each a longitudinal lobe M_p (variance v0, v0 / 4, 4 v0) about a cone
tilted by the cuticle scales, times an attenuation A_p and a trimmed-logistic azimuthal lobe N_p;
the residual p >= 3 is uniform in azimuth.
"""
from __future__ import annotations

import math

from ..field import ops as O
from ..field.ops import Vec3
from . import channels, fresnel

TWO_PI = 2.0 * math.pi


def constants(longitudinal_roughness: float, azimuthal_roughness: float, scale_tilt_degrees: float):
    """(v0, s, sin of the tilts, cos of the tilts) as hair.cpp derives them: the longitudinal
    variance, the logistic scale and the sines / cosines of 1, 2 and 4 times the scale tilt."""
    r, a = longitudinal_roughness, azimuthal_roughness
    v0 = (0.726 * r + 0.812 * r ** 2 + 3.7 * r ** 20) ** 2
    s = math.sqrt(math.pi / 8.0) * (0.265 * a + 1.194 * a ** 2 + 5.372 * a ** 22)
    sn = [math.sin(math.radians(scale_tilt_degrees))]
    cs = [math.sqrt(max(0.0, 1.0 - sn[0] * sn[0]))]
    for _ in range(2):
        sk, ck = sn[-1], cs[-1]
        sn.append(2.0 * ck * sk)
        cs.append(ck * ck - sk * sk)
    return v0, s, sn, cs


def bessel_i0(x):
    """I_0(x) by its power series (10 terms, as hair.cpp)."""
    r, x2 = 1.0, x * x
    xi, den = x2, 4.0
    for i in range(1, 11):
        r = r + xi / den
        xi = xi * x2
        den = den * (4.0 * (i + 1) * (i + 1))
    return r


def log_bessel_i0(x):
    large = x + 0.5 * (O.log(1.0 / (TWO_PI * O.maximum(x, 1e-30))) + 1.0 / (8.0 * O.maximum(x, 1e-30)))
    return O.select(x > 12.0, large, O.log(bessel_i0(x)))


def longitudinal(sin_i, cos_i, sin_o, cos_o, v):
    """M_p: the rough-fibre longitudinal density (d'Eon et al. 2011), per radian of azimuth."""
    kappa = 1.0 / v
    c = sin_i * sin_o * kappa
    s = cos_i * cos_o * kappa
    narrow = O.exp(-c + log_bessel_i0(s) - kappa + 0.6931 + O.log(0.5 * kappa))
    wide = O.exp(-c) * bessel_i0(s) * kappa / (2.0 * O.sinh(O.minimum(kappa, 10.0)))
    return O.select(kappa > 10.0, narrow, wide) / TWO_PI


def azimuthal(dphi, p: int, s, gamma_i, gamma_t):
    """N_p: the trimmed logistic about the specular azimuth of lobe ``p``."""
    phi = dphi - (2.0 * p * gamma_t - 2.0 * gamma_i + p * math.pi)
    x = phi + math.pi
    phi = x - TWO_PI * O.floor(x / TWO_PI) - math.pi
    e = O.exp(-O.abs(phi) / s)
    norm = 1.0 / (1.0 + O.exp(-math.pi / s)) - 1.0 / (1.0 + O.exp(math.pi / s))
    return e / (s * (1.0 + e) * (1.0 + e)) / norm


def evaluate(wi_local: Vec3, wo_local: Vec3, sigma_a: Vec3, eta, v0, s, tilt_sin: Vec3, tilt_cos: Vec3,
             fresnel_dielectric=fresnel.dielectric) -> Vec3:
    """f cos_o of the fibre (RGB), 0 where it is not finite."""
    wi = Vec3(-wi_local.y, wi_local.x, wi_local.z)
    wo = Vec3(-wo_local.y, wo_local.x, wo_local.z)
    # the offset h = sin(gamma_i) across the fibre; angles by atan2 (GLSL's acos and asin lose
    # digits on some drivers, and atan of (0, 0) is undefined there)
    proj = O.sqrt(wi.x * wi.x + wi.z * wi.z)
    seen = proj > 0.0
    gamma_i = O.select(seen, O.atan2(-wi.x, O.select(seen, wi.z, 1.0)), 0.0)
    h = O.select(seen, -wi.x / O.select(seen, proj, 1.0), 0.0)
    sin_ti, cos_ti = wi.y, O.sqrt(O.maximum(1.0 - wi.y * wi.y, 0.0))
    sin_tt = sin_ti / eta
    cos_tt = O.sqrt(O.maximum(1.0 - sin_tt * sin_tt, 0.0))
    eta_p = O.sqrt(O.maximum(eta * eta - sin_ti * sin_ti, 0.0)) / cos_ti
    sin_gt = O.clip(h / eta_p, -1.0, 1.0)
    cos_gt = O.sqrt(O.maximum(1.0 - sin_gt * sin_gt, 0.0))
    gamma_t = O.atan2(sin_gt, cos_gt)
    T = channels(lambda sa: O.exp(-sa * (2.0 * cos_gt / cos_tt)), sigma_a)
    f = fresnel_dielectric(cos_ti * O.sqrt(O.maximum(1.0 - h * h, 0.0)), eta)
    a1 = channels(lambda t: (1.0 - f) * (1.0 - f) * t, T)
    a2 = channels(lambda a, t: a * t * f, a1, T)
    a3 = channels(lambda a, t: a * f * t / (1.0 - t * f), a2, T)
    sin_to, cos_to = wo.y, O.sqrt(O.maximum(1.0 - wo.y * wo.y, 0.0))
    dphi = O.atan2(wo.z, wo.x) - O.atan2(wi.z, wi.x)
    # the cuticle's tilt: R about -2 alpha, TT about +alpha, TRT about +4 alpha (hair.cpp's frames)
    s0, c0 = sin_ti * tilt_cos.y - cos_ti * tilt_sin.y, O.abs(cos_ti * tilt_cos.y + sin_ti * tilt_sin.y)
    s1, c1 = sin_ti * tilt_cos.x + cos_ti * tilt_sin.x, O.abs(cos_ti * tilt_cos.x - sin_ti * tilt_sin.x)
    s2, c2 = sin_ti * tilt_cos.z + cos_ti * tilt_sin.z, O.abs(cos_ti * tilt_cos.z - sin_ti * tilt_sin.z)
    w_r = longitudinal(s0, c0, sin_to, cos_to, v0) * TWO_PI * f * azimuthal(dphi, 0, s, gamma_i, gamma_t)
    w_tt = longitudinal(s1, c1, sin_to, cos_to, 0.25 * v0) * TWO_PI * azimuthal(dphi, 1, s, gamma_i, gamma_t)
    w_trt = longitudinal(s2, c2, sin_to, cos_to, 4.0 * v0) * TWO_PI * azimuthal(dphi, 2, s, gamma_i, gamma_t)
    w_res = longitudinal(sin_ti, cos_ti, sin_to, cos_to, 4.0 * v0)
    v = channels(lambda b, c, d: w_r + w_tt * b + w_trt * c + w_res * d, a1, a2, a3)
    return channels(lambda x: O.select(O.isfinite(x), x, 0.0), v)
