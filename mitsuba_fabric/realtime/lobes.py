"""The BSDF lobes of :mod:`mitsuba_fabric.optics` (the reference's own functions) recorded as
GLSL, behind the vector signatures the port's shading code calls."""
from __future__ import annotations

import re

from ..field.glsl import Recorder
from ..field.ops import Vec3
from ..optics import channels, fresnel, hair, microfacet, surface

_SIZES = {"float": 1, "vec2": 2, "vec3": 3}
_SIGNATURE = re.compile(r"^\s*(float|vec3)\s+(\w+)\s*\((.*)\)\s*$")


def vector_entry(rec: Recorder, signature: str, fn) -> str:
    """A GLSL function with vector types around ``fn`` recorded on scalars, e.g. for
    ``"vec3 schlick(vec3 f0, float c)"``: ``fn`` gets a ``float`` as an :class:`Expr`, a ``vec3``
    as a :class:`Vec3` of them and a ``vec2`` as two of them, and
    returns the result and then each ``out`` parameter (a ``vec3`` as a ``Vec3``). The body is
    recorded as ``{prefix}_{name}`` (scalar arguments and results); the returned text is the
    wrapper that the hand-written shading code calls."""
    m = _SIGNATURE.match(signature)
    if m is None:
        raise ValueError(f"GLSL entry signature {signature!r}: expected 'float|vec3 name(params)'")
    result, name, plist = m.groups()
    params = []
    for item in (x.strip() for x in plist.split(",") if x.strip()):
        words = item.split()
        out = words[0] == "out"
        kind, pname = words[1:] if out else words
        if kind not in _SIZES:
            raise ValueError(f"GLSL entry {name}: parameter type {kind!r}; allowed: float, vec2, vec3")
        params.append((out, kind, pname))
    ins = [(k, n) for out, k, n in params if not out]
    outs = [(result, None)] + [(k, n) for out, k, n in params if out]

    def flat(*a):
        it = iter(a)
        vals = []
        for kind, _ in ins:
            if kind == "vec3":
                vals.append(Vec3(next(it), next(it), next(it)))
            else:
                vals.extend(next(it) for _ in range(_SIZES[kind]))
        res = fn(*vals)
        res = res if isinstance(res, tuple) else (res,)
        if len(res) != len(outs):
            raise ValueError(f"GLSL entry {name}: {len(res)} results for {len(outs)}")
        return tuple(c for r, (kind, _) in zip(res, outs) for c in (tuple(r) if kind == "vec3" else (r,)))

    inner = f"{rec.prefix}_{name}"
    rec.define(inner, flat, ["float"] * sum(_SIZES[k] for k, _ in ins))
    comps = {"float": ("",), "vec2": (".x", ".y"), "vec3": (".x", ".y", ".z")}
    args = [n + c for k, n in ins for c in comps[k]]
    temps, lines = [], []
    for i, (kind, pname) in enumerate(outs):
        names = [f"r{i}{c.replace('.', '_')}" for c in comps[kind]]
        temps += names
        value = names[0] if kind == "float" else f"vec3({', '.join(names)})"
        lines.append(f"  return {value};" if pname is None else f"  {pname} = {value};")
    body = [f"  float {', '.join(temps)};", f"  {inner}({', '.join(args + temps)});"] + lines[1:] + lines[:1]
    return signature.strip() + " {\n" + "\n".join(body) + "\n}\n"


def surface_entry(kind: str, lobes: surface.Lobes) -> str:
    """The GLSL name of :func:`.surface.yarn` (``kind`` "yarn") or :func:`.surface.dielectric_layer`
    ("layer") with the lobes ``lobes``: one function per structure a scene uses."""
    return f"surface_{kind}_" + "".join(c if on else "0" for c, on in zip("mgd", (lobes.metal, lobes.glossy, lobes.diffuse)))


def glsl_lobes(fibre: bool, no_fresnel: bool = False, surfaces=()) -> str:
    """``mf_base``, ``fresnel_diel``, ``schlick``, ``fresnel_cond``, ``ggx_sample_visible``,
    ``ggx_pdf_visible``, ``coupled_diffuse``, the compositions ``surfaces`` ((kind, Lobes) pairs,
    named by :func:`surface_entry`: ``vec3 NAME(vec3 rho, float m, float base, float wih, float eta,
    float diffuse)``) and, where a yarn is in fibre mode, ``hair_eval``. ``no_fresnel``: the
    planted port defect of a Fresnel factor of 1."""
    def per_channel(f):
        return lambda *a: channels(f, *a)

    def one(*_):
        return 1.0

    dielectric = one if no_fresnel else fresnel.dielectric
    conductor = one if no_fresnel else fresnel.conductor
    schlick = one if no_fresnel else fresnel.schlick
    rec = Recorder("lobe")
    with rec:
        wrappers = [
            vector_entry(rec, "float mf_base(vec3 wi, vec3 wo, float au, float av, out float wih)",
                         microfacet.reflection),
            vector_entry(rec, "float fresnel_diel(float ci, float eta)", dielectric),
            vector_entry(rec, "vec3 schlick(vec3 f0, float c)", per_channel(schlick)),
            vector_entry(rec, "vec3 fresnel_cond(float ci, vec3 eta, vec3 k)", per_channel(conductor)),
            vector_entry(rec, "vec3 ggx_sample_visible(vec3 wi, float au, float av, vec2 u)",
                         microfacet.visible_normal),
            vector_entry(rec, "float ggx_pdf_visible(vec3 wi, vec3 wo, float au, float av)",
                         microfacet.reflection_pdf),
            vector_entry(rec, "float coupled_diffuse(float e_wi, float e_wo, float cos_o, float inv_norm)",
                         surface.coupled_diffuse),
        ]
        for kind, lobes in sorted(set(surfaces), key=lambda kl: surface_entry(*kl)):
            fn = {"yarn": lambda *a, lobes=lobes: surface.yarn(*a, lobes, dielectric, schlick),
                  "layer": lambda *a, lobes=lobes: surface.dielectric_layer(*a, lobes, dielectric)}[kind]
            wrappers.append(vector_entry(
                rec, f"vec3 {surface_entry(kind, lobes)}(vec3 rho, float m, float base, float wih, float eta, float diffuse)",
                per_channel(fn)))
        if fibre:
            wrappers.append(vector_entry(
                rec, "vec3 hair_eval(vec3 wi, vec3 wo, vec3 sigma_a, float eta, float v0, float s, vec3 sn, vec3 cs)",
                lambda *a: hair.evaluate(*a, fresnel_dielectric=dielectric)))
    return "\n\n".join(rec.functions.values()) + "\n" + "".join(wrappers)
