"""Real-time shading of the port: direct light, ambient light with BSDF-weighted occlusion and,
where the scene's paths bounce, one bounce of indirect light.

BSDFs (local frame: x = fibre / strip tangent, z = shading normal; all values are f * cos_o):

``yarn`` (surface model, exactly the reference's formula)
    (1 - m) [F_d(wi.h) D G / (4 cos_i) + rho (1 - E(wi)) (1 - E(wo)) cos_o / (pi (1 - E_avg))]
    + m F_schlick(rho, wi.h) D G / (4 cos_i), anisotropic GGX (Smith separable G). E is the
    reference's own tabulated albedo of the white dielectric lobe, *averaged over azimuth*
    (one 64-node curve instead of the 64 x 33 table: the approximation of the port).
``yarn`` ``mode="fibre"``
    (1 - m) f_hair + m F_schlick(rho, wi.h) D G / (4 cos_i): f_hair is the reference's
    Chiang et al. 2016 model as Mitsuba's ``hair`` evaluates it (hair frame = (-t, s, n), offset
    h = sin(gamma_i) from wi and n): the R, TT and TRT lobes, each a rough-fibre longitudinal
    lobe M_p (variance v0, v0 / 4, 4 v0) about the cone tilted by 2 alpha, -alpha, -4 alpha
    (cuticle scales), times the attenuation A_p (dielectric Fresnel at cos theta_i cos gamma_i,
    absorption exp(-sigma_a 2 cos gamma_t / cos theta_t)) and the trimmed-logistic azimuthal
    lobe N_p about the specular azimuth; plus the residual lobe (p >= 3, uniform in azimuth).
    Light only reaches the side of the tangent plane that faces it (the delta lights' wl.z > 0
    test): the fibre's own body shadows light from behind it in the reference too. Ambient
    albedo: the reference BSDF's own albedo into the front hemisphere wo.z > 0 (the yarn's body
    blocks the rest), tabulated on 16 x 32 (sqrt cos theta_i, phi_i) nodes, bilinear.
``metal_cover``
    m sum_c w_c tint F_conductor(eta_c, k_c; wi.h) D G / (4 cos_i) + (1 - m) (dielectric
    part as above), with the RGB complex IORs Mitsuba's ``roughconductor`` itself uses.
``diffuse`` (boards)
    rho cos_o / pi.

Lights: point, spot and directional exactly (delta lights, traced shadow); rectangle area
lights by ``light_samples`` shadow rays on a lattice over the rectangle (rotated per pixel).
Constant / envmap light (its mean) as ambient: L_env * albedo(wi) * V, with albedo(wi) the BSDF's
directional albedo (exact for the dielectric and diffuse parts from the same table; the metal
parts use F(cos_i) in place of the rough-conductor albedo) and V the BSDF-weighted visibility
from ``ao_rays`` traced rays: half sample the microfacet lobe (visible normals), half the
cosine, each weighted by f cos over the two strategies' summed density (balance heuristic), so
a glossy lobe is occluded where its own directions are. Where the scene's integrator bounces
(``max_depth`` > 2) an ambient ray that meets a surface brings one bounce of indirect light:
that surface's BSDF times one light sample there (with its own shadow ray) plus its ambient term,
seen where one cosine ray from it escapes; where that ray meets a surface q instead, q's albedo
lit by the ambient as the shaded point sees it (a second bounce where ``max_depth`` > 3, its
occlusion approximated by the shaded point's). Per-pixel rotated stratified directions give a little deterministic noise
instead of the reference's Monte Carlo noise.
"""
from __future__ import annotations

import math

import numpy as np

from ..field.glsl import Table, fl
from ..optics import surface
from .lobes import glsl_lobes, surface_entry
from .scene_data import FIBRE_ALBEDO_NODES


def _vec3(v):
    return "vec3(" + ", ".join(fl(x) for x in v) + ")"


class BsdfValues:
    """The numbers of the BSDFs' GLSL: slots of one float texture (``u_bsdf_values``), so that a
    colour, roughness or index edit uploads numbers and compiles nothing. :meth:`f` and
    :meth:`vec3` return the GLSL that reads a value's slots, :meth:`array` the first slot of a
    run of values."""

    NAME = "u_bsdf_values"

    def __init__(self):
        self.values: list[float] = []

    def array(self, values) -> int:
        first = len(self.values)
        self.values += [float(x) for x in values]
        return first

    def f(self, x) -> str:
        return f"bsdf_value({self.array([x])})"

    def vec3(self, v) -> str:
        i = self.array(list(v)[:3])
        return f"vec3(bsdf_value({i}), bsdf_value({i + 1}), bsdf_value({i + 2}))"

    def _table(self) -> Table:
        return Table(None, self.NAME, np.asarray(self.values, np.float32), "float")

    def declaration(self) -> str:
        return self._table().declaration() + f"\nfloat bsdf_value(int i) {{ return {self.NAME}_at(uint(i)); }}"

    def texture(self):
        from .fabric_code import Texture
        table = self._table()
        return Texture(self.NAME, table.texture(), "float", table.size)


def glsl_bsdfs(bsdfs, defects=()) -> str:
    out = []
    o = out.append
    # planted port defect "no_fresnel": F = 1 everywhere
    def composition(p):
        """The surface composition of a yarn (kind 0; in fibre mode, kind 3, its metal lobe only:
        the hair lobes are its dielectric part) or a strip's dielectric part (kind 1): which lobes
        exist is code (a metallicity of 0 or 1 drops one), their weights are data."""
        dielectric = p.metallicity < 1.0 and p.kind != 3
        lobes = surface.Lobes(metal=p.kind in (0, 3) and p.metallicity > 0.0, glossy=dielectric, diffuse=dielectric)
        return ("layer" if p.kind == 1 else "yarn"), lobes

    used = [c for c in (composition(p) for p in bsdfs if p.kind in (0, 1, 3))
            if c[1].metal or c[1].glossy or c[1].diffuse]
    o(glsl_lobes(fibre=any(p.kind == 3 for p in bsdfs), no_fresnel="no_fresnel" in defects, surfaces=used))
    V = BsdfValues()
    for b, p in enumerate(bsdfs):
        if p.kind in (0, 1):
            e = V.array(p.albedo)
            o(f"float B{b}_alb(float c) {{ float t = sqrt(clamp(c, 0.0, 1.0)) * 63.0;"
              f" int i = int(clamp(floor(t), 0.0, 62.0)); float f = t - float(i);"
              f" return mix(bsdf_value({e} + i), bsdf_value({e} + i + 1), f); }}")
        if p.kind == 3:
            nu, nv = FIBRE_ALBEDO_NODES
            fa = V.array(p.fibre_albedo[:3 * nu * nv])
            o(f"vec3 B{b}_FA(int i) {{ return vec3(bsdf_value({fa} + 3 * i), bsdf_value({fa} + 3 * i + 1),"
              f" bsdf_value({fa} + 3 * i + 2)); }}")
            o(f"vec3 B{b}_fibre_alb(vec3 w) {{"
              f" float u = sqrt(clamp(w.z, 0.0, 1.0)) * {fl(nu - 1)}; int i = int(clamp(floor(u), 0.0, {fl(nu - 2)}));"
              f" float fu = u - float(i);"
              f" float v = fract(atan(w.y, w.x) / (2.0 * PI)) * {fl(nv)}; int j = int(floor(v)) % {nv}; float fv = v - floor(v);"
              f" int j1 = (j + 1) % {nv};"
              f" return mix(mix(B{b}_FA(i * {nv} + j), B{b}_FA(i * {nv} + j1), fv),"
              f" mix(B{b}_FA((i + 1) * {nv} + j), B{b}_FA((i + 1) * {nv} + j1), fv), fu); }}")

    spec = "0.0 * " if "no_specular" in defects else ""      # planted port defect: no microfacet lobe

    def hair_args(p):
        return (f"{V.vec3(p.sigma_a)}, {V.f(p.eta)}, {V.f(p.hair_v)}, {V.f(p.hair_s)}, "
                f"{V.vec3(p.tilt_sin)}, {V.vec3(p.tilt_cos)}")

    # eval and albedo dispatch; which lobes exist is code (a metallicity of 0 or 1 drops one),
    # their numbers are slots of the value texture
    o("vec3 bsdf_eval(int b, vec3 wi, vec3 wo) {")
    o("  if (wi.z <= 0.0 || wo.z <= 0.0) return vec3(0.0);")
    o("  float wih; vec3 v = vec3(0.0);")
    for b, p in enumerate(bsdfs):
        o(f"  if (b == {b}) {{")
        rho = V.vec3(p.rho)
        m = p.metallicity
        if p.kind == 2:
            o(f"    return {rho} * (wo.z / PI);")
        elif p.kind == 3:
            if m < 1.0:
                o(f"    v += {V.f(1.0 - m)} * hair_eval(wi, wo, {hair_args(p)});")
            if m > 0.0:
                o(f"    float base = {spec}mf_base(wi, wo, {V.f(p.alpha_u)}, {V.f(p.alpha_v)}, wih);")
                o(f"    v += {surface_entry(*composition(p))}({rho}, {V.f(m)}, base, wih, 1.0, 0.0);")
            o("    return v;")
        else:
            o(f"    float base = {spec}mf_base(wi, wo, {V.f(p.alpha_u)}, {V.f(p.alpha_v)}, wih);")
            if p.kind == 1:
                for w, eta, k, tint in p.conductors:
                    o(f"    v += {V.f(m * w)} * {V.vec3(tint)} * fresnel_cond(wih, {V.vec3(eta)}, {V.vec3(k)}) * base;")
            kind, lobes = composition(p)
            if lobes.metal or lobes.glossy or lobes.diffuse:
                diffuse = "0.0"
                if lobes.diffuse:
                    inv = 1.0 / (math.pi * (1.0 - p.e_avg))
                    diffuse = f"coupled_diffuse(B{b}_alb(wi.z), B{b}_alb(wo.z), wo.z, {V.f(inv)})"
                o(f"    v += {surface_entry(kind, lobes)}({rho}, {V.f(m)}, base, wih, {V.f(p.eta)}, {diffuse});")
            o("    return v;")
        o("  }")
    o("  return v;")
    o("}")
    o("bool bsdf_lobe(int b, out float au, out float av) {   // the microfacet lobe ambient rays sample")
    o("  au = 1.0; av = 1.0;")
    for b, p in enumerate(bsdfs):
        if p.kind in (0, 1):
            o(f"  if (b == {b}) {{ au = {V.f(p.alpha_u)}; av = {V.f(p.alpha_v)}; return true; }}")
    o("  return false;")
    o("}")
    o("vec3 bsdf_albedo(int b, vec3 wi) {")
    o("  float ci = wi.z;")
    o("  if (ci <= 0.0) return vec3(0.0);")
    for b, p in enumerate(bsdfs):
        rho = V.vec3(p.rho)
        m = p.metallicity
        o(f"  if (b == {b}) {{")
        if p.kind == 2:
            o(f"    return {rho};")
        elif p.kind == 3:
            o(f"    return B{b}_fibre_alb(wi);")
        else:
            o("    vec3 a = vec3(0.0);")
            if p.kind == 0 and m > 0.0:
                o(f"    a += {V.f(m)} * schlick({rho}, ci);")
            if p.kind == 1:
                for w, eta, k, tint in p.conductors:
                    o(f"    a += {V.f(m * w)} * {V.vec3(tint)} * fresnel_cond(ci, {V.vec3(eta)}, {V.vec3(k)});")
            if m < 1.0:
                o(f"    float e = B{b}_alb(ci); a += {V.f(1.0 - m)} * (e + {rho} * (1.0 - e));")
            o("    return a;")
        o("  }")
    o("  return vec3(0.0);")
    o("}")
    return V.declaration() + "\n" + "\n".join(out), V.texture()


def glsl_lighting(data, ao_rays: int, light_samples: int, defects=()) -> str:
    """``shade(hit)``: the lights, the ambient light and, where the scene's paths bounce
    (``max_depth`` > 2), one bounce of indirect light, with every traced query (shadow rays,
    ambient rays, the ambient rays' own shadow rays) through one call of ``scene_probe`` in one
    loop: the traced segment's code appears once (a software rasteriser such as SwiftShader
    inlines every call site)."""
    out = []
    o = out.append
    for k, fd in enumerate(data.fabrics):
        o(f"const int F{k}_FIB[{len(fd.fibre_bsdf)}] = int[{len(fd.fibre_bsdf)}]({', '.join(map(str, fd.fibre_bsdf))});")
        o(f"const int F{k}_COV[{len(fd.cover_bsdf)}] = int[{len(fd.cover_bsdf)}]({', '.join(map(str, fd.cover_bsdf))});")
    o("int hit_bsdf(Hit h) {")
    for k in range(len(data.fabrics)):
        o(f"  if (h.fabric == {k}) {{ int t = max(h.type_id, 0); return h.comp == 2u ? F{k}_COV[t] : F{k}_FIB[t]; }}")
    o("  return -1;")
    o("}")
    o("vec3 rect_rho(int r) {")
    for r in range(len(data.rects)):
        o(f"  if (r == {r}) return R{r}_RHO;")
    o("  return vec3(0.0);")
    o("}")
    o(f"const vec3 AMBIENT = {_vec3(data.ambient)};")
    o("""float hash12(vec2 p) {
  vec3 p3 = fract(vec3(p.xyx) * 0.1031);
  p3 += dot(p3, p3.yzx + 33.33);
  return fract((p3.x + p3.y) * p3.z);
}
// the shading frame of a hit seen along dw: (s, t, n), n facing the viewer
void shading_frame(Hit h, vec3 dw, out vec3 s, out vec3 t, out vec3 n) {
  n = h.n;
  s = h.s;
  // one sample per pixel: a silhouette normal facing away from the camera (the reference
  // averages such pixels with their neighbours) is bent to face it slightly
  float cv = dot(-dw, n);
  if (h.yarn && cv < 0.05) { n = normalize(n + (0.05 - cv) * (-dw)); s = normalize(s - n * dot(s, n)); }
  if (!h.yarn) s = abs(n.x) > 0.9 ? normalize(cross(n, vec3(0.0, 1.0, 0.0))) : normalize(cross(n, vec3(1.0, 0.0, 0.0)));
  t = cross(n, s);
}
// a direction between world space and the shading frame (s, t, n)
vec3 to_local(vec3 v, vec3 s, vec3 t, vec3 n) { return vec3(dot(v, s), dot(v, t), dot(v, n)); }
vec3 to_world(vec3 v, vec3 s, vec3 t, vec3 n) { return normalize(s * v.x + t * v.y + n * v.z); }
// the cosine-weighted hemisphere direction (local frame) of u in [0, 1) at azimuth phi
vec3 cosine_direction(float u, float phi) {
  float r = sqrt(u);
  return vec3(r * cos(phi), r * sin(phi), sqrt(max(1.0 - u, 0.0)));
}
// the step of the R2 low-discrepancy sequence, the 2-D lattice of light and lobe samples
const vec2 R2 = vec2(0.7548776662, 0.5698402910);
// where a ray leaving a hit starts: yarn hits from a feature-scaled offset along n, boards from
// a small one
vec3 spawn_point(Hit h, vec3 n) { return h.p + n * (h.yarn ? h.offset : 1e-4 * max(1.0, h.dist)); }
// the shadow ray from so towards a light sample seen from p along dir at distance dist (BIG:
// directional): its direction and the length it may travel, stopping short of the light
void shadow_ray(vec3 p, vec3 so, vec3 dir, float dist, out vec3 sd, out float maxt) {
  vec3 to = p + dist * dir - so;
  maxt = dist < BIG ? length(to) * (1.0 - 1e-4) : BIG;
  sd = dist < BIG ? normalize(to) : dir;
}
// f cos of a hit's BSDF (yarn table entry b, or a board's diffuse rho)
vec3 hit_eval(Hit h, int b, vec3 rho, vec3 wi, vec3 wo) {
  if (!h.yarn) return wo.z > 0.0 && wi.z > 0.0 ? rho * (wo.z / PI) : vec3(0.0);
  return bsdf_eval(b, wi, wo);
}""")
    lights = data.lights
    n = len(lights)
    # the light queries: one per delta light, ``light_samples`` per area light (stratified over
    # the rectangle, the lattice rotated per pixel)
    query_light = [i for i, lt in enumerate(lights) for _ in range(light_samples if lt.kind == "area" else 1)]
    query_sample = [k for lt in lights for k in range(light_samples if lt.kind == "area" else 1)]
    n_lights = len(query_light)
    amb = any(a > 0.0 for a in data.ambient)
    # paths of three vertices or more: indirect light
    paths_bounce = data.max_depth > 2 and n > 0 and "no_bounce" not in defects
    n_ao = ao_rays if (amb or paths_bounce) and ao_rays > 0 else 0
    bounce = paths_bounce and n_ao > 0          # the bounce's rays are the ambient rays
    twice = bounce and data.max_depth > 3       # paths long enough for a second bounce
    if n:
        kinds = {"point": 0, "spot": 1, "area": 2, "directional": 3}
        o(f"const int LK[{n}] = int[{n}]({', '.join(str(kinds[lt.kind]) for lt in lights)});")
        axes = [lt.axes if lt.kind == "area" else [[0.0] * 3] * 2 for lt in lights]
        for name, vals in (("LP", [lt.position for lt in lights]), ("LD", [lt.direction for lt in lights]),
                           ("LE", [lt.value for lt in lights]), ("LX", [a[0] for a in axes]), ("LY", [a[1] for a in axes])):
            o(f"const vec3 {name}[{n}] = vec3[{n}]({', '.join(_vec3(v) for v in vals)});")
        for name, vals in (("LCUT", [lt.cos_cutoff for lt in lights]), ("LBEAM", [lt.cos_beam for lt in lights]),
                           ("LACUT", [math.acos(max(-1.0, min(1.0, lt.cos_cutoff))) for lt in lights]),
                           ("LWID", [max(math.acos(max(-1.0, min(1.0, lt.cos_cutoff)))
                                         - math.acos(max(-1.0, min(1.0, lt.cos_beam))), 1e-6) for lt in lights]),
                           ("LAREA", [lt.intensity_scale() for lt in lights])):
            o(f"const float {name}[{n}] = float[{n}]({', '.join(fl(v) for v in vals)});")
        # planted defect area_as_point: every sample at the rectangle's centre
        on_area = "" if "area_as_point" in defects else "\n  if (kind == 2) lp += LX[l] * (2.0 * uv.x - 1.0) + LY[l] * (2.0 * uv.y - 1.0);"
        o("""// a sample of light l seen from p: direction, distance (BIG: directional) and the irradiance
// it brings per unit cos, for one of `count` samples at lattice point uv of an area light
void light_sample(int l, vec3 p, vec2 uv, float count, out vec3 dir, out float dist, out vec3 E) {
  int kind = LK[l];
  vec3 lp = LP[l];""" + on_area + """
  if (kind == 3) { dir = -LD[l]; dist = BIG; E = LE[l]; }
  else { vec3 dv = lp - p; dist = length(dv); dir = dv / dist; E = LE[l] / (dist * dist); }
  if (kind == 1) { float ct = dot(-dir, LD[l]);
    E *= ct >= LBEAM[l] ? 1.0 : (ct <= LCUT[l] ? 0.0 : (LACUT[l] - acos(ct)) / LWID[l]); }
  if (kind == 2) E *= max(dot(-dir, LD[l]), 0.0) * LAREA[l] / count;
}""")
    o("vec3 shade_far(Hit h, vec3 dw);")
    o("""vec3 shade(Hit h, vec3 ow, vec3 dw, vec2 px) {
  if (!h.valid) return AMBIENT;
  if (h.far) return shade_far(h, dw);
  vec3 s, t, n;
  shading_frame(h, dw, s, t, n);
  vec3 wiw = -dw;
  vec3 wi = to_local(wiw, s, t, n);
  if (wi.z <= 0.0) return vec3(0.0);
  int b = hit_bsdf(h);
  vec3 rho = h.yarn ? vec3(0.0) : rect_rho(h.rect);
  vec3 so_h = spawn_point(h, n);
  vec3 L = vec3(0.0);
  vec3 dir, E; float dist;""")
    if n_lights:
        o(f"  const int QL[{n_lights}] = int[{n_lights}]({', '.join(map(str, query_light))});")
        o(f"  const int QK[{n_lights}] = int[{n_lights}]({', '.join(map(str, query_sample))});")
        o("  vec2 lrot = vec2(hash12(px + vec2(17.0, 59.0)), hash12(px + vec2(83.0, 31.0)));")
    if n_ao:
        # ambient rays: half sample the microfacet lobe (visible normals), half the cosine; each
        # ray's weight is f cos over the two strategies' summed density (balance heuristic). The
        # visible share of the weights scales the albedo (the ambient term); with bounces, an
        # ambient ray that meets a surface brings that surface's light: one light sample there
        # (its shadow ray is the next query) and its ambient term, seen if its own cosine ray
        # (the query after) escapes, or else the albedo of what that ray meets lit by this
        # point's ambient
        o("  float lau = 1.0, lav = 1.0;")
        cosine_only = "ambient_cosine" in defects       # planted defect: no lobe-weighted visibility
        o(f"  int n_spec = h.yarn && bsdf_lobe(b, lau, lav) ? {0 if cosine_only else n_ao // 2} : 0;")
        o(f"  float n_cos = float({n_ao} - n_spec);")
        o("  vec3 w_all = vec3(0.0), w_vis = vec3(0.0), w_k = vec3(0.0);")
        o("  float rot = 2.0 * PI * hash12(px);")
        o("  vec2 srot = vec2(hash12(px + vec2(41.0, 7.0)), hash12(px + vec2(5.0, 97.0)));")
        if bounce:
            o("  vec3 bounced = vec3(0.0), bounced_alb = vec3(0.0), g_fo = vec3(0.0), g_so = vec3(0.0), g_sd = vec3(0.0, 0.0, 1.0);")
            o("  float g_maxt = BIG;")
            o("  bool g_lit = false, g_met = false;")
            o("  vec3 g_alb = vec3(0.0), g_ao = vec3(0.0, 0.0, 1.0), twice_bounced_alb = vec3(0.0);")
    steps = n_ao * 3 if bounce else n_ao
    o(f"  for (int q = 0; q < {n_lights + steps}; q++) {{")
    o("    vec3 so = so_h, sd; float maxt = BIG; vec3 fo = vec3(0.0);")
    o("    bool describe = false;")
    if n_lights:
        o(f"    if (q < {n_lights}) {{")
        o("      light_sample(QL[q], h.p, fract(lrot + float(QK[q]) * R2),"
          f" {fl(light_samples)}, dir, dist, E);")
        o("      vec3 wl = to_local(dir, s, t, n);")
        o("      if (wl.z > 0.0 && dot(E, E) > 0.0) fo = hit_eval(h, b, rho, wi, wl);")
        o("      if (dot(fo, fo) <= 0.0) continue;")
        o("      shadow_ray(h.p, so, dir, dist, sd, maxt);")
        o("      fo *= E;")
        o("    }")
    if n_ao:
        o(f"    int k = q - {n_lights};")
        if bounce:
            o("    bool shadow_of_bounce = k >= 0 && k % 3 == 1, sky_of_bounce = k >= 0 && k % 3 == 2;")
            o("    k = k >= 0 ? k / 3 : k;")
            o("    if (shadow_of_bounce) {")
            o("      // the shadow ray of the surface the previous ambient ray met (g_*)")
            o("      if (!g_lit) continue;")
            o("      so = g_so; sd = g_sd; maxt = g_maxt; fo = g_fo;")
            o("    } else if (sky_of_bounce) {")
            o("      // one cosine ray of that surface: does it see the sky (its own ambient visibility)")
            o("      if (!g_met) continue;")
            o(f"      so = g_so; sd = g_ao; maxt = BIG;{' describe = true;' if twice else ''}")
            o("    } else")
        o("    if (k >= 0) {")
        o("      vec3 dl;")
        o("      if (k < n_spec) {")
        o("        vec2 uv = fract(srot + float(k) * R2);")
        o("        dl = reflect(-wi, ggx_sample_visible(wi, lau, lav, uv));")
        o("      } else {")
        o("        int kc = k - n_spec;")
        o("        dl = cosine_direction((float(kc) + 0.5) / n_cos, rot + 2.0 * PI * fract(float(kc) * 0.6180339887));")
        o("      }")
        if bounce:
            o("      g_lit = false; g_met = false;")
        o("      if (dl.z <= 0.0) continue;")
        o("      float dens = n_cos * dl.z / PI + (n_spec > 0 ? float(n_spec) * ggx_pdf_visible(wi, dl, lau, lav) : 0.0);")
        o("      w_k = hit_eval(h, b, rho, wi, dl) / max(dens, 1e-20);")
        o(f"      w_all += {'1.0' if cosine_only else 'w_k'};")
        o("      sd = to_world(dl, s, t, n);")
        if bounce:
            o("      describe = true;")
        o("    }")
    o("    Hit g;")
    o("    bool blocked = scene_probe(so, sd, maxt, describe, g);")
    if n_lights:
        o(f"    if (q < {n_lights}) {{ if (!blocked) L += fo; continue; }}")
    if n_ao:
        if bounce:
            o("    if (shadow_of_bounce) { if (!blocked) bounced += fo; continue; }")
            o("    if (sky_of_bounce) {")
            o("      if (!blocked) { bounced_alb += g_alb; continue; }")
            if twice:
                o("      // blocked: the probe described the surface q it met (in g); q's albedo lit by the")
                o("      // ambient as this point sees it (a second bounce)")
                o("      vec3 qs, qt, qn; shading_frame(g, sd, qs, qt, qn);")
                o("      vec3 qwi = to_local(-sd, qs, qt, qn);")
                o("      if (qwi.z > 0.0) twice_bounced_alb += g_alb * (g.yarn ? bsdf_albedo(hit_bsdf(g), qwi) : rect_rho(g.rect));")
            o("      continue;")
            o("    }")
        o(f"    if (!blocked) {{ w_vis += {'1.0' if cosine_only else 'w_k'}; continue; }}")
        if bounce:
            o("    // the ambient ray met g: its light sample (one light, chosen by the ray) and albedo")
            o("    vec3 gs, gt, gn;")
            o("    shading_frame(g, sd, gs, gt, gn);")
            o("    vec3 gwi = to_local(-sd, gs, gt, gn);")
            o("    if (!(gwi.z > 0.0)) continue;   // also where its frame is not finite (a degenerate normal)")
            o("    int gb = hit_bsdf(g);")
            o("    vec3 grho = g.yarn ? vec3(0.0) : rect_rho(g.rect);")
            o(f"    int gl = k % {n};")
            o(f"    light_sample(gl, g.p, fract(lrot + float(k) * R2.yx), 1.0, dir, dist, E);")
            o("    vec3 gwl = to_local(dir, gs, gt, gn);")
            o(f"    g_fo = gwl.z > 0.0 ? w_k * hit_eval(g, gb, grho, gwi, gwl) * E * {fl(float(n))} : vec3(0.0);")
            o("    g_alb = w_k * (g.yarn ? bsdf_albedo(gb, gwi) : grho);")
            o("    g_met = true;")
            o("    vec2 gu = fract(srot.yx + float(k) * R2.yx);")
            o("    g_ao = to_world(cosine_direction(gu.x, 2.0 * PI * gu.y), gs, gt, gn);")
            o("    g_lit = dot(g_fo, g_fo) > 0.0;")
            o("    g_so = spawn_point(g, gn);")
            o("    shadow_ray(g.p, g_so, dir, dist, g_sd, g_maxt);")
    o("  }")
    if n_ao:
        o("  vec3 alb = h.yarn ? bsdf_albedo(b, wi) : rho;")
        o("  vec3 vis = vec3(w_all.x > 0.0 ? w_vis.x / w_all.x : 0.0, w_all.y > 0.0 ? w_vis.y / w_all.y : 0.0,"
          " w_all.z > 0.0 ? w_vis.z / w_all.z : 0.0);")
        o("  L += AMBIENT * alb * vis;")
        if bounce:
            o(f"  L += bounced + AMBIENT * (bounced_alb{' + twice_bounced_alb * vis' if twice else ''});")
    elif amb:
        o("  L += AMBIENT * (h.yarn ? bsdf_albedo(b, wi) : rho);   // no ambient rays: unoccluded ambient")
    o("  return L;")
    o("}")
    o(_far_shading(data))
    return "\n".join(out)


def _far_shading(data) -> str:
    """A far-field sheet: diffuse with the mean albedo over the covered fraction and the cosine
    term of the mean yarn normal (h.mn, unnormalised: the mean of n . l over the crossing), lit by
    the lights (an area light from its centre; shadowed by the boards only: a flat sheet does not
    shadow itself) and the ambient light unoccluded; the boards behind show through the gaps,
    lit through them."""
    n = len(data.lights)
    out = []
    o = out.append
    o("vec3 shade_far(Hit h, vec3 dw) {")
    o("  vec3 n = h.n; vec3 rho = h.stat.rgb; float cov = h.stat.a;")
    o("  vec3 L = AMBIENT * rho;")
    o("  vec3 so = h.p + n * 1e-4 * max(1.0, h.dist);")
    o("  vec3 dir, E; float dist;")
    if n:          # light_sample exists where the scene has lights
        o(f"  for (int l = 0; l < {n}; l++) {{")
        o("    light_sample(l, h.p, vec2(0.5), 1.0, dir, dist, E);")
        o("    bool lit = dot(dir, n) > 0.0;")
        for r in range(len(data.rects)):
            o(f"    lit = lit && !(R{r}_hit(so, dir) < dist);")
        o("    if (lit) L += rho * (max(dot(dir, h.mn), 0.0) / PI) * E;")
        o("  }")
    o("  vec3 behind = vec3(0.0); float tb = BIG; vec3 nb = vec3(0.0); vec3 rb = vec3(0.0);")
    for r in range(len(data.rects)):
        o(f"  {{ float t = R{r}_hit(h.p + dw * 1e-4 * max(1.0, h.dist), dw); if (t < tb) {{ tb = t; nb = R{r}_N; rb = R{r}_RHO; }} }}")
    o("  if (tb < BIG) {")
    o("    vec3 pb = h.p + dw * tb; if (dot(nb, dw) > 0.0) nb = -nb;")
    o("    behind = AMBIENT * rb * (1.0 - cov);")
    if n:
        o(f"    for (int l = 0; l < {n}; l++) {{")
        o("      light_sample(l, pb, vec2(0.5), 1.0, dir, dist, E);")
        o("      behind += rb * (max(dot(dir, nb), 0.0) / PI) * E * (1.0 - cov);")
        o("    }")
    o("  } else behind = AMBIENT;")
    o("  return cov * L + (1.0 - cov) * behind;")
    o("}")
    return "\n".join(out)
