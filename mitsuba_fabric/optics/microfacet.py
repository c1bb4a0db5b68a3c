"""The anisotropic GGX microfacet lobe (Trowbridge-Reitz; Smith separable masking), written once
in the restricted form of :mod:`mitsuba_fabric.field.ops`: the real-time port records it as GLSL,
the reference BSDFs evaluate it on Dr.Jit, and that evaluation is checked against Mitsuba's
``MicrofacetDistribution`` (``tests/test_optics.py``).

Local frame: x = along the fibre / strip, z = the normal. Roughnesses ``au`` (along x) and ``av``
(along y) are GGX alphas. Reflection only: every function returns 0 where either direction is
below the surface or the half vector faces away from one of them.
"""
from __future__ import annotations

import math

from ..field import ops as O
from ..field.ops import Vec3

INV_PI = 1.0 / math.pi


def distribution(h: Vec3, au, av):
    """D(h) of a unit half vector with h.z > 0."""
    x, y = h.x / au, h.y / av
    q = x * x + y * y + h.z * h.z
    return INV_PI / (au * av * q * q)


def masking(v: Vec3, h: Vec3, au, av):
    """Smith's G1(v, h); 0 where v sees the back of the microfacet."""
    xy = O.square(au * v.x) + O.square(av * v.y)
    g = 2.0 / (1.0 + O.sqrt(1.0 + xy / O.maximum(v.z * v.z, 1e-30)))
    return O.select(O.dot(v, h) * v.z > 0.0, g, 0.0)


def half_vector(wi: Vec3, wo: Vec3):
    """The unit half vector of a reflection and whether it exists (wi + wo not 0)."""
    h = wi + wo
    l2 = O.dot(h, h)
    ok = l2 > 1e-12
    inv = 1.0 / O.sqrt(O.select(ok, l2, 1.0))
    return O.vselect(ok, h * inv, Vec3(0.0, 0.0, 1.0)), ok


def _reflects(wi: Vec3, wo: Vec3, h: Vec3, ok):
    return ok & (wi.z > 0.0) & (wo.z > 0.0) & (O.dot(wi, h) > 0.0) & (O.dot(wo, h) > 0.0)


def reflection(wi: Vec3, wo: Vec3, au, av):
    """(D G / (4 cos_i), cos(wi, h)): f cos_o of the lobe without its Fresnel factor, and the
    cosine the Fresnel factor takes."""
    h, ok = half_vector(wi, wo)
    valid = _reflects(wi, wo, h, ok)
    g = masking(wi, h, au, av) * masking(wo, h, au, av)
    base = distribution(h, au, av) * g / (4.0 * O.maximum(wi.z, 1e-12))
    return O.select(valid, base, 0.0), O.maximum(O.dot(wi, h), 0.0)


def visible_normal(wi: Vec3, au, av, u1, u2) -> Vec3:
    """A microfacet normal drawn from the distribution of normals visible from wi (wi.z > 0),
    by Heitz 2018's hemisphere projection, from two numbers in [0, 1)."""
    vh = Vec3(au * wi.x, av * wi.y, wi.z)
    vh = vh * (1.0 / O.norm(vh))
    l2 = vh.x * vh.x + vh.y * vh.y
    inv_l = 1.0 / O.sqrt(O.select(l2 > 0.0, l2, 1.0))
    t1 = O.vselect(l2 > 0.0, Vec3(-vh.y * inv_l, vh.x * inv_l, 0.0), Vec3(1.0, 0.0, 0.0))
    t2 = Vec3(vh.y * t1.z - vh.z * t1.y, vh.z * t1.x - vh.x * t1.z, vh.x * t1.y - vh.y * t1.x)
    r = O.sqrt(u1)
    s, c = O.sincos(2.0 * math.pi * u2)
    p1, p2 = r * c, r * s
    blend = 0.5 * (1.0 + vh.z)
    p2 = (1.0 - blend) * O.sqrt(O.maximum(1.0 - p1 * p1, 0.0)) + blend * p2
    pz = O.sqrt(O.maximum(1.0 - p1 * p1 - p2 * p2, 0.0))
    n = t1 * p1 + t2 * p2 + vh * pz
    m = Vec3(au * n.x, av * n.y, O.maximum(n.z, 1e-6))
    return m * (1.0 / O.norm(m))


def sample_reflection(wi: Vec3, au, av, u1, u2) -> Vec3:
    """wi reflected about a visible normal (:func:`visible_normal`)."""
    m = visible_normal(wi, au, av, u1, u2)
    return m * (2.0 * O.dot(wi, m)) - wi


def reflection_pdf(wi: Vec3, wo: Vec3, au, av):
    """The solid-angle density of wo under :func:`sample_reflection`."""
    h, ok = half_vector(wi, wo)
    pdf = masking(wi, h, au, av) * distribution(h, au, av) / (4.0 * O.maximum(wi.z, 1e-12))
    return O.select(_reflects(wi, wo, h, ok), pdf, 0.0)
