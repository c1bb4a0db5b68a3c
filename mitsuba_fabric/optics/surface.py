"""The surface models' composition of lobes, written once for the reference BSDFs (Dr.Jit) and
the port (GLSL): which lobes a yarn or a metal strip sums and with which weights.

Every value is ``f * cos_o`` in the local frame. ``base`` = D G / (4 cos_i) and ``wih`` = wi.h
come from :func:`.microfacet.reflection`; ``diffuse`` from :func:`coupled_diffuse` with the
albedo ``E`` each back-end tabulates. Only arithmetic touches ``rho``, so it may be one colour
channel (the port records each channel) or a whole spectrum (the reference). Which lobes exist
is structure (:class:`Lobes`), their weights are data.
"""
from __future__ import annotations

from dataclasses import dataclass

from ..field import ops as O
from . import fresnel


@dataclass(frozen=True)
class Lobes:
    """The lobes a surface evaluates: the Schlick metal lobe of a yarn (``metal``), the dielectric
    glossy lobe (``glossy``) and the coupled diffuse lobe under it (``diffuse``). A lobe left out
    is left out of the code (the port drops those a metallicity of 0 or 1 weighs by 0)."""
    metal: bool = True
    glossy: bool = True
    diffuse: bool = True


def coupled_diffuse(e_wi, e_wo, cos_o, inv_norm):
    """(1 - E(wi)) (1 - E(wo)) cos_o / (pi (1 - E_avg)), ``inv_norm`` = 1 / (pi (1 - E_avg)): the
    light the white dielectric glossy lobe does not reflect, diffused (Kelemen and Szirmay-Kalos
    2001), so that glossy + diffuse conserves energy."""
    return O.maximum((1.0 - e_wi) * (1.0 - e_wo) * cos_o * inv_norm, 0.0)


def dielectric_layer(rho, m, base, wih, eta, diffuse, lobes: Lobes, fresnel_dielectric=fresnel.dielectric):
    """(1 - m) [F_d(wi.h) D G / (4 cos_i) + rho diffuse]: the dielectric (silk, lacquer) part."""
    value = 0.0
    if lobes.glossy:
        value = value + (1.0 - m) * fresnel_dielectric(wih, eta) * base
    if lobes.diffuse:
        value = value + rho * ((1.0 - m) * diffuse)
    return value


def yarn(rho, m, base, wih, eta, diffuse, lobes: Lobes, fresnel_dielectric=fresnel.dielectric,
         fresnel_schlick=fresnel.schlick):
    """A yarn's surface model: m F_schlick(rho, wi.h) D G / (4 cos_i) + the dielectric layer.
    (The Fresnel functions are parameters for the port's planted defect of a Fresnel factor 1.)"""
    value = dielectric_layer(rho, m, base, wih, eta, diffuse, lobes, fresnel_dielectric)
    if lobes.metal:
        value = value + m * fresnel_schlick(rho, wih) * base
    return value
