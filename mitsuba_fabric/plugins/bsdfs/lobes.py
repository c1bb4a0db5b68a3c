"""Private building blocks shared by the ``yarn`` and ``metal_cover`` BSDFs.

Everything here works in BSDF-local coordinates: x = fibre tangent / strip direction
(``sh_frame.s``), y = ``sh_frame.t``, z = normal. Eval values follow Mitsuba's convention
(``eval`` returns f(wi, wo) * |cos theta_o|).
"""
from __future__ import annotations

import functools
import math
import re

import drjit as dr
import mitsuba as mi
import numpy as np

from ..create import create_plugin

from ...field.ops import Vec3
from ...optics import microfacet, surface

from ...model.errors import FabricError
from ...model.params import choice, number, range_text, unknown_keys

ROUGHNESS_MIN = 1e-3
ROUGHNESS_MAX = 1.0
INV_PI = 1.0 / math.pi


# --------------------------------------------------------------------------------------
# Parameter parsing
# --------------------------------------------------------------------------------------

class Params:
    """Validating wrapper around ``mi.Properties`` (the value checks and messages are
    :mod:`mitsuba_fabric.model.params`', as for every plugin).

    Every key is checked against ``allowed`` up front (a typo raises a ``FabricError`` that
    lists the allowed names) and then marked as queried, so Mitsuba never complains about
    unqueried properties.
    """

    def __init__(self, props, plugin: str, allowed):
        self.props = props
        self.plugin = plugin
        keys = list(props.keys())
        unknown_keys(keys, allowed, plugin)
        for k in keys:
            props.mark_queried(k)

    def has(self, name: str) -> bool:
        return name in self.props

    def error(self, msg: str) -> FabricError:
        return FabricError(f"{self.plugin}: {msg}")

    def _type(self, name):
        return self.props.type(name)

    def number(self, name: str, default: float | None, lo: float, hi: float,
               lo_open: bool = False, hi_open: bool = False, unit: str = "") -> float:
        if name in self.props:
            T = mi.Properties.Type
            if self._type(name) not in (T.Float, T.Integer):
                raise self.error(f"'{name}' must be a number in "
                                 f"{range_text(lo, hi, lo_open, hi_open)}{unit}, "
                                 f"got {self.props.as_string(name)!r}")
            v = float(self.props[name])
        else:
            v = default
        if v is None:
            return None
        return number(v, name, float, lo, hi, lo_open, hi_open, owner=self.plugin, unit=unit)

    def string(self, name: str, default: str, choices=None) -> str:
        if name in self.props:
            if self._type(name) != mi.Properties.Type.String:
                raise self.error(f"parameter '{name}' must be a string"
                                 + (f" (one of {', '.join(choices)})" if choices else ""))
            v = str(self.props[name])
        else:
            v = default
        if choices is not None:
            return choice(v, name, choices, owner=self.plugin)
        return v

    def raw(self, name: str):
        return self.props[name]

    def exclusive(self, *groups):
        """Raise if parameters from more than one group are given."""
        given = [g for g in groups if any(n in self.props for n in g)]
        if len(given) > 1:
            names = [n for g in given for n in g if n in self.props]
            raise self.error(f"parameters {', '.join(repr(n) for n in names)} are mutually "
                             f"exclusive; give only one of: "
                             + " or ".join("/".join(g) for g in groups))

    def color(self, name: str, default, lo: float = 0.0, hi: float = 1.0):
        """A colour input as an ``mi.Texture``.

        Accepted: a float; ``<rgb>``/``{'type': 'rgb'}`` (linear, as everywhere in Mitsuba);
        ``<spectrum>`` or any texture plugin; or display-referred sRGB given as a string
        (``"#c8a050"``, ``"#ca5"``, ``"0.78, 0.63, 0.31"``) or a plain 3-tuple, which is decoded
        to linear with colour-science's sRGB transfer function.
        """
        if name not in self.props:
            return constant_texture(default)
        T = mi.Properties.Type
        t = self._type(name)
        rng = f"[{lo:g}, {hi:g}]"
        if t in (T.Float, T.Integer):
            v = float(self.props[name])
            if not (math.isfinite(v) and lo <= v <= hi):
                raise self.error(f"parameter '{name}' = {v:g} is outside the allowed range {rng}")
            return constant_texture(v)
        if t == T.Color:
            c = [float(x) for x in self.props[name]]
            if not all(math.isfinite(x) and lo <= x <= hi for x in c):
                raise self.error(f"parameter '{name}' = {tuple(c)} has a component outside the "
                                 f"allowed range {rng}")
            return self.props.get_texture(name)
        if t == T.Spectrum:
            tex = self.props.get_texture(name)
            _check_texture_max(self, name, tex, hi)
            return tex
        if t == T.Object:
            obj = self.props[name]
            if not isinstance(obj, mi.Texture):
                raise self.error(f"parameter '{name}' must be a colour, spectrum or texture, "
                                 f"got {type(obj).__name__}")
            _check_texture_max(self, name, obj, hi)
            return obj
        if t in (T.String, T.Vector):
            enc = parse_srgb(self.props[name] if t == T.String else tuple(self.props[name]),
                             f"{self.plugin}: parameter '{name}'")
            return constant_texture(tuple(float(x) for x in srgb_to_linear(enc)))
        raise self.error(f"parameter '{name}' must be a colour, spectrum, texture or sRGB "
                         f"string, got a {t.name}")


def _check_texture_max(params: Params, name: str, tex, hi: float):
    try:
        mx = float(tex.max())
    except Exception:  # some textures do not implement max(); nothing to check then
        return
    if mx > hi * (1 + 1e-4):
        raise params.error(f"parameter '{name}' has values up to {mx:g}; the allowed range "
                           f"is [0, {hi:g}] (a reflectance)")


_HEX = re.compile(r"^#?([0-9a-fA-F]{3}|[0-9a-fA-F]{6})$")


def parse_srgb(value, what: str = "colour") -> tuple[float, float, float]:
    """Parse display-referred sRGB: '#rrggbb', '#rgb' or 'r, g, b' / (r, g, b) in [0, 1]."""
    if isinstance(value, str):
        s = value.strip()
        m = _HEX.match(s)
        if m:
            h = m.group(1)
            if len(h) == 3:
                h = "".join(c * 2 for c in h)
            return tuple(int(h[i:i + 2], 16) / 255.0 for i in (0, 2, 4))
        parts = [p for p in re.split(r"[,\s]+", s) if p]
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            vals = []
        if len(vals) != 3:
            raise FabricError(f"{what} = {value!r} is not a colour; use '#rrggbb', '#rgb' or "
                              f"'r, g, b' with sRGB components in [0, 1]")
    else:
        vals = [float(x) for x in value]
        if len(vals) != 3:
            raise FabricError(f"{what} needs 3 components, got {len(vals)}")
    if not all(math.isfinite(v) and 0.0 <= v <= 1.0 for v in vals):
        raise FabricError(f"{what} = {value!r}: sRGB components must be in [0, 1]")
    return tuple(vals)


def srgb_to_linear(rgb) -> np.ndarray:
    """Decode display sRGB (IEC 61966-2-1 transfer function) to linear sRGB with colour-science."""
    import colour  # lazy: colour-science takes a moment to import
    return np.clip(np.asarray(colour.cctf_decoding(np.asarray(rgb, dtype=np.float64),
                                                   function="sRGB"), dtype=np.float64), 0.0, 1.0)


def constant_texture(value):
    """A bounded (reflectance) texture: float -> uniform, 3-tuple of linear sRGB -> srgb."""
    if isinstance(value, (int, float)):
        return create_plugin("uniform", value=float(value))
    return create_plugin("srgb", color=mi.ScalarColor3f(*[float(v) for v in value]))


# --------------------------------------------------------------------------------------
# Small vector helpers
# --------------------------------------------------------------------------------------

def sanitize(v):
    """Normalise a direction; zero/NaN/Inf vectors become +z and are reported invalid."""
    v = mi.Vector3f(v)
    ok = dr.all(dr.isfinite(v)) & (dr.squared_norm(v) > 1e-20)
    safe = dr.select(ok, v, mi.Vector3f(0, 0, 1))
    return dr.normalize(safe), ok


class LocalFrameBSDF:
    """The ``mi.BSDF`` interface of a BSDF written in its local frame. A subclass provides
    ``_eval_pdf_local(ctx, si, wi, wo, active) -> (value, pdf)`` and
    ``_sample_local(ctx, si, wi, s1, s2, active) -> (BSDFSample3f, weight)``; directions and
    sample numbers are checked here, once: a zero or non-finite direction or sample makes its lane
    inactive (zero value, pdf and weight), so no NaN reaches the image."""

    def _eval_pdf(self, ctx, si, wo, active):
        wi, ok_i = sanitize(si.wi)
        wo, ok_o = sanitize(wo)
        return self._eval_pdf_local(ctx, si, wi, wo, mi.Bool(active) & ok_i & ok_o)

    def eval(self, ctx, si, wo, active=True):
        return self._eval_pdf(ctx, si, wo, active)[0]

    def pdf(self, ctx, si, wo, active=True):
        return self._eval_pdf(ctx, si, wo, active)[1]

    def eval_pdf(self, ctx, si, wo, active=True):
        return self._eval_pdf(ctx, si, wo, active)

    def sample(self, ctx, si, sample1, sample2, active=True):
        wi, ok_i = sanitize(si.wi)
        active = mi.Bool(active) & ok_i & dr.isfinite(sample1) & dr.all(dr.isfinite(sample2))
        # the samplers map [0, 1) only: clamp below 1 so that a sample of exactly 1 stays inside
        s1 = dr.clip(dr.select(dr.isfinite(sample1), sample1, 0.0), 0.0, 1.0 - 1e-7)
        s2 = dr.clip(dr.select(dr.isfinite(sample2), sample2, 0.0), 0.0, 1.0 - 1e-7)
        return self._sample_local(ctx, si, wi, s1, s2, active)


def channel_mean(spec):
    """Mean over the colour channels / wavelength samples of a spectrum (a robust 'luminance')."""
    n = len(spec)
    acc = spec[0]
    for i in range(1, n):
        acc = acc + spec[i]
    return acc / n


def finite_or_zero(x):
    """Non-finite -> 0 and negative -> 0 (BSDF values and densities are never negative)."""
    return dr.select(dr.isfinite(x), dr.maximum(x, 0), 0)


def make_frame(n, tangent) -> mi.Frame3f:
    """The integrator contract's shading frame, robust to degenerate input.

    ``n`` is normalised (zero/NaN -> +z); ``s`` = ``tangent`` orthogonalised against ``n``
    (tangent zero, NaN or parallel to ``n`` -> ``mi.coordinate_system(n)``); ``t = cross(n, s)``.
    """
    n = mi.Vector3f(n)
    tangent = mi.Vector3f(tangent)
    n_ok = dr.all(dr.isfinite(n)) & (dr.squared_norm(n) > 1e-20)
    n = dr.normalize(dr.select(n_ok, n, mi.Vector3f(0, 0, 1)))
    t_ok = dr.all(dr.isfinite(tangent))
    tangent = dr.select(t_ok, tangent, mi.Vector3f(0))
    s = tangent - n * dr.dot(n, tangent)
    s_len2 = dr.squared_norm(s)
    s_ok = t_ok & (s_len2 > 1e-12 * dr.maximum(dr.squared_norm(tangent), 1e-30)) & (s_len2 > 1e-30)
    s_fb, _ = mi.coordinate_system(n)
    s = dr.normalize(dr.select(s_ok, s, s_fb))
    t = dr.cross(n, s)
    return mi.Frame3f(s, t, n)


# --------------------------------------------------------------------------------------
# Microfacet lobes (anisotropic GGX, x = along the fibre / strip)
# --------------------------------------------------------------------------------------

def anisotropic_alphas(roughness: float, anisotropy: float) -> tuple[float, float]:
    """(alpha_along, alpha_across) = roughness * (1 -/+ anisotropy) (Kulla & Conty 2017).

    Grooves/fibres along x spread the microfacet normals across the fibre, so the roughness
    *along* the fibre shrinks and the roughness across it grows. Clamped to [1e-4, 2]."""
    au = max(roughness * (1.0 - anisotropy), 1e-4)
    av = min(max(roughness * (1.0 + anisotropy), 1e-4), 2.0)
    return au, av


class GGX:
    """The alphas of an anisotropic GGX lobe, as data (a roughness edit compiles nothing). The
    lobe itself is :mod:`mitsuba_fabric.optics.microfacet`, the port's too."""

    def __init__(self, alpha_u: float, alpha_v: float):
        self.alpha_u = dr.opaque(mi.Float, alpha_u)
        self.alpha_v = dr.opaque(mi.Float, alpha_v)


def _vec(v) -> Vec3:
    return Vec3(v.x, v.y, v.z)


def microfacet_base(distr: GGX, wi, wo):
    """D G / (4 cos_i) (= f * cos_o without Fresnel) and cos(wi, h); reflection only."""
    base, wih = microfacet.reflection(_vec(wi), _vec(wo), distr.alpha_u, distr.alpha_v)
    return finite_or_zero(base), wih


def microfacet_pdf(distr: GGX, wi, wo):
    """Solid-angle pdf of reflecting wi about a visible-normal (VNDF) sample."""
    return finite_or_zero(microfacet.reflection_pdf(_vec(wi), _vec(wo), distr.alpha_u, distr.alpha_v))


def microfacet_sample(distr: GGX, wi, sample2):
    wo = microfacet.sample_reflection(_vec(wi), distr.alpha_u, distr.alpha_v, sample2.x, sample2.y)
    return mi.Vector3f(wo.x, wo.y, wo.z)


def lattice_cell(x, n: int):
    """Cell index in [0, n - 2] and fraction in [0, 1] of a coordinate ``x`` on a lattice of ``n``
    nodes, for table lookups; a non-finite ``x`` maps to cell 0, fraction 0.

    ``dr.clip`` keeps a NaN (Dr.Jit's minimum/maximum propagate it) and a float-to-integer
    conversion of NaN is undefined: on AVX2 it yields 2^31, an address 8 GiB before the table
    (a segmentation fault), on AVX-512 0xFFFFFFFF, 4 bytes before it (a silent bad read). See
    docs/bsdfs.md, "Table lookups and non-finite directions"."""
    finite = dr.isfinite(x)
    x = dr.select(finite, dr.clip(x, 0.0, n - 1.0), 0.0)
    i = dr.minimum(dr.floor(x), n - 2.0)
    return mi.UInt32(i), x - i


# --------------------------------------------------------------------------------------
# Directional albedo of the white GGX dielectric reflection lobe (for the coupled diffuse)
# --------------------------------------------------------------------------------------

class SpecularAlbedo:
    """Tabulated E(w) = int f_spec(w, wo) cos_o dwo of the white dielectric GGX lobe.

    Table axes: t = sqrt(cos theta) on ``N_T`` nodes (dense near grazing) and, for anisotropic
    roughness, the folded azimuth phi' = atan2(|y|, |x|) in [0, pi/2] on ``N_P`` nodes (GGX and
    Fresnel are symmetric under x -> -x and y -> -y). Entries are estimated at construction
    with 64x64 stratified VNDF samples (weight F * G1(wo)); lookups are bilinear.
    ``E_avg`` = (1/pi) int E cos dw of *the interpolant*, so the coupled diffuse lobe
    ``(1 - E(wi)) (1 - E(wo)) / (pi (1 - E_avg))`` integrates to exactly ``1 - E(wi)``.
    """

    N_T = 64
    N_P_ANISO = 33
    SPP_SIDE = 64

    def __init__(self, eta: float, alpha_u: float, alpha_v: float):
        self.eta = eta
        # the azimuth axis always (also for an isotropic lobe, where it is constant): the lookup
        # is then the same code for any roughness and anisotropy
        self.n_p = self.N_P_ANISO
        table = _albedo_table(float(eta), float(alpha_u), float(alpha_v), self.n_p)
        self.table_np = table
        self.e_avg = _albedo_average(table)
        self.table = mi.Float(table.ravel().astype(np.float32))
        self.inv_norm = dr.opaque(mi.Float, 1.0 / (math.pi * (1.0 - self.e_avg)))

    def eval(self, w, active=True):
        """E at the local direction(s) ``w`` (assumed normalised; w.z <= 0 -> value at grazing).
        Lanes that are not ``active`` read no memory and return 0."""
        nt, npp = self.N_T, self.n_p
        i0, ft = lattice_cell(dr.sqrt(dr.clip(w.z, 0.0, 1.0)) * (nt - 1), nt)
        if npp == 1:
            e0 = dr.gather(mi.Float, self.table, i0, active)
            e1 = dr.gather(mi.Float, self.table, i0 + 1, active)
            return dr.lerp(e0, e1, ft)
        j0, fp = lattice_cell(dr.atan2(dr.abs(w.y), dr.abs(w.x)) * ((npp - 1) / (0.5 * math.pi)), npp)
        base = i0 * npp + j0
        e00 = dr.gather(mi.Float, self.table, base, active)
        e01 = dr.gather(mi.Float, self.table, base + 1, active)
        e10 = dr.gather(mi.Float, self.table, base + npp, active)
        e11 = dr.gather(mi.Float, self.table, base + npp + 1, active)
        return dr.lerp(dr.lerp(e00, e01, fp), dr.lerp(e10, e11, fp), ft)

    def coupled_diffuse(self, wi, wo, e_wi=None, active=True):
        """(1 - E(wi)) (1 - E(wo)) cos_o / (pi (1 - E_avg)) for wi, wo in the upper hemisphere."""
        if e_wi is None:
            e_wi = self.eval(wi, active)
        e_wo = self.eval(wo, active)
        v = surface.coupled_diffuse(e_wi, e_wo, dr.maximum(wo.z, 0.0), self.inv_norm)
        return dr.select((wi.z > 0) & (wo.z > 0), v, 0.0)


@functools.lru_cache(maxsize=256)
def _albedo_table(eta: float, alpha_u: float, alpha_v: float, n_p: int) -> np.ndarray:
    nt, s = SpecularAlbedo.N_T, SpecularAlbedo.SPP_SIDE
    spp = s * s
    idx = dr.arange(mi.UInt32, nt * n_p * spp)
    node = idx // spp
    k = idx - node * spp
    i_t = node // n_p
    i_p = node - i_t * n_p
    t = mi.Float(i_t) / (nt - 1)
    mu = dr.maximum(t * t, 1e-4)
    phi = mi.Float(i_p) * ((0.5 * math.pi) / max(n_p - 1, 1))
    sin_t = dr.safe_sqrt(1.0 - mu * mu)
    sp, cp = dr.sincos(phi)
    wi = mi.Vector3f(sin_t * cp, sin_t * sp, mu)
    rng = mi.PCG32(size=nt * n_p * spp, initstate=mi.UInt64(idx), initseq=mi.UInt64(0x9E3779B9))
    kx = k % s
    ky = k // s
    u = mi.Point2f((mi.Float(kx) + rng.next_float32()) / s, (mi.Float(ky) + rng.next_float32()) / s)
    distr = mi.MicrofacetDistribution(mi.MicrofacetType.GGX, alpha_u, alpha_v, True)
    m, pdf = distr.sample(wi, u)
    wo = mi.reflect(wi, m)
    F = mi.fresnel(dr.dot(wi, m), eta)[0]
    w = dr.select((wo.z > 0) & (pdf > 0), F * distr.smith_g1(wo, m), 0.0)
    w = dr.select(dr.isfinite(w), w, 0.0)
    e = dr.block_sum(w, spp) / spp
    return np.clip(e.numpy().astype(np.float64).reshape(nt, n_p), 0.0, 1.0)


def _albedo_average(table: np.ndarray) -> float:
    """(1/pi) int E_interp(w) cos dw, integrating the bilinear interpolant on a fine grid."""
    nt, n_p = table.shape
    nmu = 4096
    mu = (np.arange(nmu) + 0.5) / nmu
    t = np.sqrt(mu) * (nt - 1)
    i0 = np.clip(np.floor(t), 0, nt - 2).astype(int)
    ft = t - i0
    if n_p == 1:
        e = table[i0, 0] * (1 - ft) + table[i0 + 1, 0] * ft
        return float(np.sum(e * 2 * mu) / nmu)
    nphi = 256
    p = (np.arange(nphi) + 0.5) / nphi * (n_p - 1)
    j0 = np.clip(np.floor(p), 0, n_p - 2).astype(int)
    fp = p - j0
    I0, J0 = np.meshgrid(i0, j0, indexing="ij")
    FT, FP = np.meshgrid(ft, fp, indexing="ij")
    e = ((table[I0, J0] * (1 - FP) + table[I0, J0 + 1] * FP) * (1 - FT)
         + (table[I0 + 1, J0] * (1 - FP) + table[I0 + 1, J0 + 1] * FP) * FT)
    return float(np.sum(e.mean(axis=1) * 2 * mu) / nmu)


# --------------------------------------------------------------------------------------
# Glossy + coupled-diffuse mixture sampling (used by the surface models)
# --------------------------------------------------------------------------------------

def select_sample(active, choose_glossy, wo, value, pdf, glossy_type, diffuse_type):
    bs = dr.zeros(mi.BSDFSample3f)
    ok = active & (pdf > 0) & dr.all(dr.isfinite(wo))
    bs.wo = dr.select(ok, wo, mi.Vector3f(0.0))  # failed samples: zero direction, pdf and weight
    bs.pdf = dr.select(ok, pdf, 0.0)
    bs.eta = 1.0
    bs.sampled_component = dr.select(choose_glossy, mi.UInt32(0), mi.UInt32(1))
    bs.sampled_type = dr.select(choose_glossy, mi.UInt32(int(glossy_type)), mi.UInt32(int(diffuse_type)))
    weight = dr.select(ok, value / dr.select(ok, pdf, 1.0), 0.0)
    weight = dr.select(dr.isfinite(weight), weight, 0.0)
    return bs, weight
