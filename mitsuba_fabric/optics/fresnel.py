"""Fresnel reflectances, written once in the restricted form of :mod:`mitsuba_fabric.field.ops`
for the port (GLSL) and the reference BSDFs (Dr.Jit; the conductor lobes there are Mitsuba's
``roughconductor``), checked on Dr.Jit against Mitsuba's ``fresnel`` and ``fresnel_conductor``.
Cosines are of the incident direction with the (micro)surface normal, in [0, 1]; light arrives
from the outside (index 1)."""
from __future__ import annotations

from ..field import ops as O


def dielectric(cos_i, eta):
    """Unpolarised reflectance of a dielectric of relative index ``eta`` (1 where light is totally
    reflected, which an index below 1 allows)."""
    sin_t2 = (1.0 - cos_i * cos_i) / (eta * eta)
    total = sin_t2 >= 1.0
    cos_t = O.sqrt(O.maximum(1.0 - sin_t2, 0.0))
    rs = (cos_i - eta * cos_t) / O.maximum(cos_i + eta * cos_t, 1e-30)
    rp = (eta * cos_i - cos_t) / O.maximum(eta * cos_i + cos_t, 1e-30)
    return O.select(total, 1.0, 0.5 * (rs * rs + rp * rp))


def conductor(cos_i, eta, k):
    """Unpolarised reflectance of a conductor of complex index ``eta + i k`` (one channel), the
    exact formula (as Mitsuba's ``fresnel_conductor``)."""
    c2 = cos_i * cos_i
    s2 = 1.0 - c2
    e2, k2 = eta * eta, k * k
    t0 = e2 - k2 - s2
    a2b2 = O.sqrt(t0 * t0 + 4.0 * e2 * k2)
    a = O.sqrt(O.maximum(0.5 * (a2b2 + t0), 0.0))
    t1 = a2b2 + c2
    t2 = 2.0 * a * cos_i
    rs = (t1 - t2) / O.maximum(t1 + t2, 1e-30)
    t3 = c2 * a2b2 + s2 * s2
    t4 = t2 * s2
    rp = rs * (t3 - t4) / O.maximum(t3 + t4, 1e-30)
    return 0.5 * (rs + rp)


def schlick(f0, cos_i):
    """Schlick's approximation from the reflectance at normal incidence ``f0`` (a scalar or a
    spectrum: only arithmetic touches it)."""
    m = O.clip(1.0 - cos_i, 0.0, 1.0)
    m2 = m * m
    return f0 + (1.0 - f0) * (m2 * m2 * m)
