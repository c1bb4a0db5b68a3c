"""The real-time port's fragment shader, generated from a loaded scene.

One GLSL body compiles as ``#version 330 core`` (desktop / Mesa llvmpipe) and as WebGL2
``#version 300 es``; only :func:`prelude` differs. Per pixel:

1. the camera ray of the scene's perspective sensor through the pixel centre;
2. analytic ray / rectangle tests for the boards, a slab test against each fabric's bounding box
   (the proxy) and, inside it, sphere tracing of the fabric field exactly as
   :func:`mitsuba_fabric.tracing.sphere_trace.sphere_trace` does: the field's free length along
   the ray, over-relaxed steps, the same hit floor, relaxation, step budget and escape logic;
   without a footprint, hits confirmed by the sign march and bisected; with one, a stop in the
   band ``footprint * pixel angle / L`` (L: each fabric's Lipschitz factor);
3. at a yarn hit the same projection onto the surface as the reference tracer (Newton steps
   on the tetrahedron gradient), then the yarn's component, index, type and tangent;
4. shading by direct light (see :mod:`mitsuba_fabric.realtime.shading`), shadows by a secondary
   sphere trace towards each light, ambient light occluded by a few traced rays.

Render targets: ``o_rgb`` (linear radiance), ``o_aux`` = (depth, yarn_index, component,
sphere-tracing steps), ``o_normal`` (world shading normal) -- the AOV conventions of ``render``.
"""
from __future__ import annotations

import math

import numpy as np

from . import shading
from ..tracing import sphere_trace as ST
from ..tracing.segment import MARCH_STEP_FRACTION, PROJECTION_STEPS
from .glsl_field import DEFECTS, FieldGenerator, fl

#: ambient-occlusion rays per shaded point (cosine-distributed, rotated per pixel)
AO_RAYS = 8


def prelude(target: str) -> str:
    if target == "gl330":
        return "#version 330 core\n"
    if target == "webgl2":
        return ("#version 300 es\nprecision highp float;\nprecision highp int;\n"
                "precision highp usampler2D;\n")
    raise ValueError(f"unknown GLSL target {target!r}; allowed: gl330, webgl2")


VERTEX_BODY = """
in vec2 in_pos;
void main() { gl_Position = vec4(in_pos, 0.0, 1.0); }
"""


def _mat4(m) -> str:
    """GLSL mat4 (column major) from a row-major 4x4."""
    a = np.asarray(m, np.float64)
    return "mat4(" + ", ".join(fl(a[r, c]) for c in range(4) for r in range(4)) + ")"


def _vec3(v) -> str:
    return "vec3(" + ", ".join(fl(x) for x in v) + ")"


class ShaderSource:
    """Generated fragment shader body plus the textures it needs."""

    def __init__(self, data, defects=(), ao_rays: int = AO_RAYS, footprint: float | None = None,
                 lod: bool = False):
        self.data = data
        self.lod = lod
        self.defects = set(defects)
        unknown = self.defects - set(DEFECTS)
        if unknown:
            raise ValueError(f"unknown port defect(s) {sorted(unknown)}; known: {', '.join(DEFECTS)}")
        self.ao_rays = ao_rays
        self.footprint = data.footprint if footprint is None else footprint
        self.textures = []
        self.body = self._build()

    def fragment(self, target: str) -> str:
        return prelude(target) + self.body

    def vertex(self, target: str) -> str:
        return prelude(target) + VERTEX_BODY

    # ------------------------------------------------------------------------------------------
    def _build(self) -> str:
        d = self.data
        out = []
        o = out.append
        o("uniform vec2 u_res;          // film size (pixels)")
        o("uniform mat4 u_cam;          // camera to world (Mitsuba: +z forward, +x left, +y up)")
        o("uniform float u_tanx;        // tan(fov_x / 2)")
        o("uniform vec2 u_offset;       // pixel offset of this tile")
        o("uniform int u_view;          // 0 radiance, 1 normals, 2 yarn index, 3 depth")
        o("uniform vec3 u_explode;      // z offsets (warp, weft, zones) of the exploded view (mm)")
        o("uniform ivec3 u_hide;        // warp, weft, zones hidden (1)")
        o("uniform int u_display;       // 1: write display-encoded sRGB (viewer canvas)")
        o("layout(location = 0) out vec4 o_rgb;")
        o("layout(location = 1) out vec4 o_aux;")
        o("layout(location = 2) out vec4 o_normal;")
        o(f"const float BIG = {fl(1e30)};")
        o(f"const float PI = {fl(math.pi)};")
        # fields
        self.fields = []
        for k, fd in enumerate(d.fabrics):
            ff = fd.inst.field()
            gen = FieldGenerator(ff, f"f{k}", d.hit_threshold, self.defects)
            code = gen.generate()
            self.fields.append(code)
            self.textures += code.textures
            o(code.source)
        o(shading.glsl_bsdfs(d.bsdfs, self.defects))
        o(self._tracer())
        self.lod_textures = []
        if self.lod:
            from . import lod
            for k, fd in enumerate(d.fabrics):
                tex, scale, tiled = lod.statistics(fd, d.bsdfs)
                self.lod_textures.append((f"u_f{k}_lod", tex[..., :4], tiled))
                self.lod_textures.append((f"u_f{k}_lodn", tex[..., 4:7], tiled))
                o(lod.glsl(k, fd, tex.shape[:2], scale, tiled))
        o(self._scene())
        o(shading.glsl_lighting(d, self.ao_rays, self.defects))
        o(self._main())
        return "\n".join(out) + "\n"

    def _tracer(self) -> str:
        d = self.data
        out = []
        o = out.append
        for k, (fd, code) in enumerate(zip(d.fabrics, self.fields)):
            m = np.asarray(fd.to_world, np.float64)
            inv = np.linalg.inv(m)
            hx, hy, hz = (h + fd.inst.margin for h in code.half_extents)
            p = f"f{k}"
            o(f"const mat4 {p}_TW = {_mat4(m)};")
            o(f"const mat4 {p}_TL = {_mat4(inv)};")
            o(f"const mat3 {p}_TN = {('mat3(' + ', '.join(fl(inv.T[r, c]) for c in range(3) for r in range(3)) + ')')};")
            o(f"const vec3 {p}_H = {_vec3((hx, hy, hz))};")
            o(f"const float {p}_EPS = {fl(code.eps_abs)};")
            o(f"const float {p}_GH = {fl(code.grad_h)};")
            o(f"const float {p}_LIP = {fl(code.lipschitz)};")
            lipdiv = "1.0" if "footprint_not_divided" in self.defects else f"{p}_LIP"
            omega, relax, backoff = fl(ST.OVER_RELAXATION), fl(d.relaxation), fl(ST.OVER_RELAXATION_BACKOFF)
            max_steps, budget, bisect = d.max_steps, ST.SIGN_MARCH_BUDGET, ST.BISECTION_STEPS
            march = fl(MARCH_STEP_FRACTION * fd.inst.field().feature_size)
            min_ulps, bis_tol = fl(ST.MARCH_MIN_ULPS * ST.ULP), fl(ST.BISECTION_TOLERANCE)
            o(f"""
// sphere tracing of fabric {k} along a world ray, as mitsuba_fabric.tracing.sphere_trace.sphere_trace
bool {p}_trace(vec3 ow, vec3 dw, float tmax_w, float cone, bool locate, out float t_w, out vec3 pl, out int steps) {{
  vec3 o = ({p}_TL * vec4(ow, 1.0)).xyz;
  vec3 dd = mat3({p}_TL) * dw;
  float scale = length(dd);
  vec3 d = dd / scale;
  vec3 dsafe = vec3(abs(d.x) > 1e-30 ? d.x : 1e-30, abs(d.y) > 1e-30 ? d.y : 1e-30, abs(d.z) > 1e-30 ? d.z : 1e-30);
  vec3 inv = 1.0 / dsafe;
  vec3 hb = {p}_H + vec3(0.0, 0.0, max(max(abs(u_explode.x), abs(u_explode.y)), abs(u_explode.z)));
  vec3 ta = (-hb - o) * inv, tb = (hb - o) * inv;
  vec3 tmn = min(ta, tb), tmx = max(ta, tb);
  float t0 = max(max(max(tmn.x, tmn.y), tmn.z), 0.0);
  float t1 = min(min(min(tmx.x, tmx.y), tmx.z), tmax_w * scale);
  steps = 0; t_w = 0.0; pl = o;
  if (!(t0 <= t1)) return false;
  // the field is the free length along the ray (both ways), divided by its Lipschitz factor;
  // the footprint band on it is cone * t / L, so that the true band is cone * t
  float cone_l = cone / {lipdiv};
  float t = t0;
  float f0 = {p}_dista(o + d * t, d);
  float side = f0 < 0.0 ? -1.0 : 1.0;
  bool escaped = (t0 > 0.0) || (abs(f0) > 2.0 * ({p}_EPS + cone_l * t));
  bool band = cone_l > 0.0;      // footprint band: stop in it; else confirm by the sign march
  bool hit = false, marching = false, bracketed = false;
  float t_out = t, t_in = t1;
  float omega = {omega}, f_prev = 0.0, relaxed_step = 0.0;
  for (int s = 0; s < {max_steps} + {budget}; s++) {{
    float f = side * {p}_dista(o + d * t, d);
    float eps = {p}_EPS + cone_l * t;
    // an over-relaxed step is certified when the free spheres at both ends overlap; else back to
    // the plain step from the previous point
    bool failed = relaxed_step > 0.0 && (f < 0.0 || f + f_prev < relaxed_step);
    if (failed) {{ t = t - relaxed_step + {relax} * f_prev; relaxed_step = 0.0; omega = 1.0 + {backoff} * (omega - 1.0); }}
    escaped = escaped || (!failed && f > 2.0 * eps);
    bool close = !failed && !marching && (f < eps) && escaped;
    steps += 1;
    if (close && band) {{ hit = true; break; }}
    marching = marching || close;
    bool crossed = !failed && marching && (f < 0.0);
    if (crossed) {{ bracketed = true; t_in = t; break; }}
    t_out = t;
    float stp = escaped ? {relax} * f : max(f, eps);
    if (marching) stp = max(stp, max({march}, {min_ulps} * abs(t)));
    bool relaxed = !failed && !marching && escaped && omega > 1.0 && t + omega * f <= t1;
    if (relaxed) stp = omega * f;
    if (!failed) f_prev = f;
    relaxed_step = relaxed ? stp : 0.0;
    if (!failed) t += stp;
    if (t > t1) break;
    if (!marching && steps >= {max_steps}) marching = true;   // sphere-tracing budget spent
  }}
  if (bracketed) {{
    // bisect the bracketed crossing t_out < root <= t_in (a yes/no query needs only the bracket)
    for (int it = 0; it < {bisect}; it++) {{
      if (!locate || !(t_in - t_out > {march} * {bis_tol})) break;
      float mid = 0.5 * (t_out + t_in);
      bool past = side * {p}_dista(o + d * mid, d) < 0.0;
      if (past) t_in = mid; else t_out = mid;
    }}
    t = t_out; hit = true;
  }}
  t_w = t / scale; pl = o + d * t;
  return hit;
}}
vec3 {p}_grad(vec3 p) {{
  float h = {p}_GH;
  return vec3(1.0, -1.0, -1.0) * {p}_dist(p + vec3(1.0, -1.0, -1.0) * h)
       + vec3(-1.0, -1.0, 1.0) * {p}_dist(p + vec3(-1.0, -1.0, 1.0) * h)
       + vec3(-1.0, 1.0, -1.0) * {p}_dist(p + vec3(-1.0, 1.0, -1.0) * h)
       + vec3(1.0, 1.0, 1.0) * {p}_dist(p + vec3(1.0, 1.0, 1.0) * h);
}}
// hit refinement and attributes, as SceneTracer._yarn_interaction
void {p}_interaction(vec3 pl, vec3 dw, out vec3 pw, out vec3 nw, out vec3 sw, out uint comp,
                     out float index, out int type_id, out float offset_w) {{
  // projection onto the surface, as SceneTracer._project: Newton steps p -= f g / |g|^2 with
  // the gradient's magnitude, each clamped to L^2 |f|, until |f| < eps / 10
  float dcur = {p}_dist(pl);
  for (int it = 0; it < {PROJECTION_STEPS}; it++) {{
    if (abs(dcur) <= 0.1 * {p}_EPS) break;
    vec3 gg = {p}_grad(pl) / (4.0 * {p}_GH);
    vec3 stp = gg * (dcur / max(dot(gg, gg), 1e-30));
    float lim = {p}_LIP * {p}_LIP * abs(dcur);
    float nn = length(stp);
    if (nn > lim) stp *= lim / max(nn, 1e-30);
    pl -= stp;
    dcur = {p}_dist(pl);
  }}
  vec3 g;
  float best; vec3 tan;
  {p}_surface(pl, best, comp, index, type_id, tan);
  g = {p}_grad(pl);
  nw = normalize({p}_TN * g);
  vec3 s = mat3({p}_TW) * tan;
  s -= nw * dot(s, nw);
  if (dot(s, s) < 1e-12) {{
    s = abs(nw.x) > abs(nw.y) ? vec3(-nw.z, 0.0, nw.x) / sqrt(nw.x * nw.x + nw.z * nw.z)
                              : vec3(0.0, nw.z, -nw.y) / sqrt(nw.y * nw.y + nw.z * nw.z);
  }}
  sw = normalize(s);
  pw = ({p}_TW * vec4(pl, 1.0)).xyz;
  offset_w = 2.0 * {p}_GH / length(mat3({p}_TL) * dw);
}}""")
        return "\n".join(out)

    def _scene(self) -> str:
        """Scene queries: nearest hit and occlusion over rectangles and fabrics."""
        d = self.data
        out = []
        o = out.append
        for r, rect in enumerate(d.rects):
            m = np.asarray(rect.to_world, np.float64)
            inv = np.linalg.inv(m)
            n = inv.T[:3, :3] @ np.array([0.0, 0.0, 1.0])
            n = n / np.linalg.norm(n)
            o(f"const mat4 R{r}_TL = {_mat4(inv)};")
            o(f"const vec3 R{r}_N = {_vec3(n)};")
            o(f"const vec3 R{r}_RHO = {_vec3(rect.reflectance)};")
            o(f"float R{r}_hit(vec3 ow, vec3 dw) {{")
            o(f"  vec3 o = (R{r}_TL * vec4(ow, 1.0)).xyz; vec3 dd = mat3(R{r}_TL) * dw;")
            o("  if (abs(dd.z) < 1e-20) return BIG;")
            o("  float t = -o.z / dd.z; vec3 q = o + dd * t;")
            o("  return (t > 0.0 && abs(q.x) <= 1.0 && abs(q.y) <= 1.0) ? t : BIG;")
            o("}")
        # nearest hit
        o("""
struct Hit { bool valid; bool yarn; vec3 p; vec3 n; vec3 s; uint comp; float index; int type_id;
             int fabric; int rect; float dist; float offset; int steps; bool far; vec4 stat; vec3 mn; };
float g_pix;    // pixel angle of the camera ray (radians), for the far field
Hit scene_intersect(vec3 ow, vec3 dw, float cone) {
  Hit h; h.valid = false; h.yarn = false; h.p = vec3(0.0); h.n = vec3(0.0); h.s = vec3(1.0, 0.0, 0.0);
  h.far = false; h.stat = vec4(0.0); h.mn = vec3(0.0);
  h.comp = 0u; h.index = -1.0; h.type_id = -1; h.fabric = -1; h.rect = -1; h.dist = BIG; h.offset = 0.0; h.steps = 0;
  float tr;""")
        for r in range(len(d.rects)):
            o(f"  tr = R{r}_hit(ow, dw); if (tr < h.dist) {{ h.dist = tr; h.rect = {r}; h.valid = true; h.n = R{r}_N; }}")
        for k in range(len(d.fabrics)):
            if self.lod:
                o(f"""  {{
    float tw; vec3 pw, nw, mn; vec4 stat;
    if (cone >= 0.0 && f{k}_far(ow, dw, g_pix, h.dist, tw, pw, nw, stat, mn)) {{
      h.valid = true; h.yarn = true; h.far = true; h.stat = stat; h.mn = mn; h.p = pw; h.n = nw; h.comp = 1u;
      h.index = -1.0; h.fabric = {k}; h.rect = -1; h.dist = tw; h.offset = 0.0;
    }}
  }}""")
            o(f"""  if (!h.far) {{
    float tw; vec3 pl; int st;
    bool hit = f{k}_trace(ow, dw, h.dist, cone, true, tw, pl, st);
    h.steps += st;
    if (hit) {{
      vec3 pw, nw, sw; uint comp; float index; int tid; float off;
      f{k}_interaction(pl, dw, pw, nw, sw, comp, index, tid, off);
      h.valid = true; h.yarn = true; h.p = pw; h.n = nw; h.s = sw; h.comp = comp; h.index = index;
      h.type_id = tid; h.fabric = {k}; h.rect = -1; h.dist = length(pw - ow); h.offset = off;
    }}
  }}""")
        o("  if (h.valid && !h.yarn) h.p = ow + dw * h.dist;")
        o("  return h;")
        o("}")
        o("bool scene_occluded(vec3 ow, vec3 dw, float maxt) {")
        o("  float tw; vec3 pl; int st;")
        for r in range(len(d.rects)):
            o(f"  if (R{r}_hit(ow, dw) < maxt) return true;")
        for k in range(len(d.fabrics)):
            o(f"  if (f{k}_trace(ow, dw, maxt, 0.0, false, tw, pl, st)) return true;")
        o("  return false;")
        o("}")
        return "\n".join(out)

    def _main(self) -> str:
        fp = self.footprint
        srgb = "srgb_twice" in self.defects
        return f"""
vec3 camera_dir(vec2 px) {{
  float tany = u_tanx * u_res.y / u_res.x;
  vec2 uv = px / u_res;
  vec3 dl = vec3(-(2.0 * uv.x - 1.0) * u_tanx, -(2.0 * uv.y - 1.0) * tany, 1.0);
  return normalize(mat3(u_cam) * dl);
}}
vec3 srgb_encode(vec3 c) {{
  c = clamp(c, 0.0, 1.0);
  return mix(12.92 * c, 1.055 * pow(c, vec3(1.0 / 2.4)) - 0.055, step(vec3(0.0031308), c));
}}
void main() {{
  // pixel (x, y) with y = 0 the top row (Mitsuba's film order)
  vec2 px = vec2(gl_FragCoord.x + u_offset.x, u_res.y - (gl_FragCoord.y + u_offset.y));
  vec3 ow = u_cam[3].xyz;
  vec3 dw = camera_dir(px);
  vec3 dx = camera_dir(px + vec2(1.0, 0.0));
  g_pix = length(dx - dw);
  float cone = {fl(fp)} * length(dx - dw);   // each fabric divides it by its own L
  Hit h = scene_intersect(ow, dw, cone);
  vec3 rgb = shade(h, ow, dw, px);
  {'rgb = srgb_encode(rgb);' if srgb else ''}
  o_rgb = vec4(rgb, 1.0);
  o_aux = vec4(h.valid ? h.dist : 0.0, h.yarn ? h.index : -1.0, float(h.comp), float(h.steps));
  o_normal = vec4(h.valid ? h.n : vec3(0.0), 1.0);
  if (u_view == 1) o_rgb = vec4(0.5 + 0.5 * o_normal.xyz, 1.0);
  if (u_display == 1) o_rgb = vec4(srgb_encode(o_rgb.rgb), 1.0);
}}
"""
