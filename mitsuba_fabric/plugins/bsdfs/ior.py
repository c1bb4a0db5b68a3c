"""Index-of-refraction and material presets for the fabric BSDFs.

Conductors
    The metal presets map to Mitsuba's own spectral complex-IOR tables (``mitsuba/data/ior/
    <X>.eta.spd`` and ``<X>.k.spd``), which its ``conductor``/``roughconductor`` plugins load
    for ``material="Au"`` etc. Nothing is hand-typed: in spectral variants Mitsuba
    interpolates the tables at the traced wavelengths; in RGB variants it integrates them to
    linear sRGB itself. :func:`conductor_ior` reads the same files (for docs and tests).

Fibres
    Textile fibres are weakly birefringent dielectrics; the presets are the mean of the
    refractive indices parallel and perpendicular to the fibre axis from standard
    fibre-microscopy tables (silk ~1.59/1.54, wool ~1.55/1.54, cotton ~1.58/1.53,
    flax ~1.60/1.53), rounded; dispersion is ignored (a real, wavelength-independent IOR).
"""
from __future__ import annotations

import os

import numpy as np

#: metal_cover ``material`` presets -> Mitsuba IOR table name (gilt_silver is a mixture, see below)
CONDUCTORS = {"gold": "Au", "silver": "Ag", "copper": "Cu"}

#: every allowed metal_cover ``material``
METAL_PRESETS = ("gold", "silver", "copper", "gilt_silver")

#: gilt silver (silver-gilt thread): area fraction of the strip still covered by the gold layer
GILT_SILVER_DEFAULT_GOLD_COVERAGE = 0.85

#: relative IOR presets for yarn fibres (``eta="silk"`` etc.)
FIBRE_IOR = {"silk": 1.55, "wool": 1.55, "cotton": 1.55, "linen": 1.56}

#: yarn ``preset`` defaults (starting points chosen by eye for typical yarns, not measurements);
#: explicitly given parameters override them.
YARN_PRESETS = {
    # reeled silk: smooth, highly aligned filaments -> sharp, strongly anisotropic sheen
    "silk":   {"eta": FIBRE_IOR["silk"],   "roughness": 0.15, "anisotropy": 0.7, "scale_tilt": 0.0},
    # cotton: short twisted, convoluted staple fibres -> broad, weakly anisotropic highlight
    "cotton": {"eta": FIBRE_IOR["cotton"], "roughness": 0.6,  "anisotropy": 0.3, "scale_tilt": 0.0},
    # wool: cuticle scales tilt the highlight (hair-like, ~3 degrees)
    "wool":   {"eta": FIBRE_IOR["wool"],   "roughness": 0.4,  "anisotropy": 0.4, "scale_tilt": 3.0},
    # linen (flax): straight stiff fibres, moderately glossy
    "linen":  {"eta": FIBRE_IOR["linen"],  "roughness": 0.35, "anisotropy": 0.5, "scale_tilt": 0.0},
}


def mitsuba_ior_dir() -> str:
    import mitsuba as mi
    return os.path.join(os.path.dirname(mi.__file__), "data", "ior")


def _read_spd(path: str) -> tuple[np.ndarray, np.ndarray]:
    wl, val = [], []
    with open(path) as f:
        for line in f:
            line = line.split("#", 1)[0].strip()
            if not line:
                continue
            a, b = line.split()[:2]
            wl.append(float(a))
            val.append(float(b))
    return np.asarray(wl), np.asarray(val)


def conductor_ior(material: str, wavelengths_nm) -> tuple[np.ndarray, np.ndarray]:
    """(eta, k) of a conductor preset ('gold', 'silver', 'copper' or a Mitsuba name like 'Au')
    at the given wavelengths, linearly interpolated from Mitsuba's own tables."""
    name = CONDUCTORS.get(material, material)
    d = mitsuba_ior_dir()
    wl_e, eta = _read_spd(os.path.join(d, f"{name}.eta.spd"))
    wl_k, k = _read_spd(os.path.join(d, f"{name}.k.spd"))
    w = np.asarray(wavelengths_nm, dtype=np.float64)
    return np.interp(w, wl_e, eta), np.interp(w, wl_k, k)


def conductor_normal_reflectance(material: str, wavelengths_nm) -> np.ndarray:
    """Fresnel reflectance of a smooth conductor at normal incidence, ((n-1)^2+k^2)/((n+1)^2+k^2)."""
    n, k = conductor_ior(material, wavelengths_nm)
    return ((n - 1) ** 2 + k ** 2) / ((n + 1) ** 2 + k ** 2)
