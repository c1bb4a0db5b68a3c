"""The real-time port's fragment shader, generated from a loaded scene.

One GLSL body compiles as ``#version 330 core`` (desktop / Mesa llvmpipe) and as WebGL2
``#version 300 es``; only :func:`prelude` differs. Per pixel:

1. the camera ray of the scene's perspective sensor through the pixel centre;
2. analytic ray / rectangle tests for the boards, a slab test against each fabric's bounding box
   (the proxy) and, inside it, the reference tracer's own traced segment
   (:meth:`mitsuba_fabric.tracing.segment.Segment.trace`, recorded as GLSL by
   :mod:`mitsuba_fabric.realtime.fabric_code`): without a footprint, hits confirmed by the sign
   march and located; with one, a stop in the band ``footprint * pixel angle / L``;
3. at a yarn hit the reference's hit description (:meth:`~mitsuba_fabric.tracing.segment.Segment.describe`:
   the projection onto the surface, the yarn's component, index, type, tangent and normal);
4. shading (see :mod:`mitsuba_fabric.realtime.shading`): direct light with shadows by secondary
   sphere traces, ambient light occluded by a few traced rays that also gather one bounce.

Render targets: ``o_rgb`` (linear radiance), ``o_aux`` = (depth, yarn_index, component,
sphere-tracing steps), ``o_normal`` (world shading normal; w = 1 where the fragment ran to the
end, 0 where the driver's loop limit cut it short) -- the AOV conventions of ``render``.
"""
from __future__ import annotations

import math
from dataclasses import replace
from types import SimpleNamespace

import numpy as np

from . import shading
from ..field.glsl import fl
from ..model.clip import ClipPlane
from .fabric_code import check_defects, fabric_code

#: ambient-occlusion rays per shaded point (cosine-distributed, rotated per pixel)
AO_RAYS = 8
#: shadow rays per area light and shaded point (a lattice over the rectangle, rotated per pixel)
LIGHT_SAMPLES = 8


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


def far_clip_plane(half_extents) -> ClipPlane:
    """A clip plane beyond a fabric's box: it removes nothing (the field is max(d, plane) with
    the plane's distance below -1.5 box widths everywhere in the box)."""
    return ClipPlane((4.0 * max(half_extents) + 1.0, 0.0, 0.0), (1.0, 0.0, 0.0))


def with_clip_plane(inst):
    """``inst`` with a clip plane in its field's structure: its own, or one that removes nothing,
    so that a section control moves the plane by data (its point and normal are parameters)."""
    if inst.desc.clip is not None:
        return inst
    return SimpleNamespace(desc=replace(inst.desc, clip=far_clip_plane(inst.box_half_extents)),
                           box_half_extents=inst.box_half_extents)


def _yarn_hit(k: int, indent: str) -> str:
    """GLSL: fill Hit h from fabric k's located hit (pl, cl) of the ray (ow, dw)."""
    return "\n".join(indent + line for line in (
        "vec3 pw, nw, sw; uint comp; float index; int tid; float off;",
        f"f{k}_interaction(pl, cl, dw, pw, nw, sw, comp, index, tid, off);",
        "h.valid = true; h.yarn = true; h.p = pw; h.n = nw; h.s = sw; h.comp = comp; h.index = index;",
        f"h.type_id = tid; h.fabric = {k}; h.rect = -1; h.dist = length(pw - ow); h.offset = off;"))


class ShaderSource:
    """Generated fragment shader body plus the textures it needs."""

    def __init__(self, data, defects=(), ao_rays: int = AO_RAYS, footprint: float | None = None,
                 lod: bool = False, section: bool = False, light_samples: int = LIGHT_SAMPLES,
                 lod_max_side: int | None = None):
        self.data = data
        self.lod = lod
        self.lod_max_side = lod_max_side
        self.section = section
        self.defects = check_defects(defects)
        self.ao_rays = ao_rays
        self.light_samples = light_samples
        self.footprint = data.footprint if footprint is None else footprint
        self.textures = []
        self.body = self._build()

    def uniforms(self) -> dict:
        """The values the program reads as uniforms besides the camera's (name -> number or
        tuple, matrices column major): each fabric's placement, box and spawn offset, and each
        texture's entry count."""
        out = {}
        for k, (fd, code) in enumerate(zip(self.data.fabrics, self.fields)):
            m = np.asarray(fd.to_world, np.float64)
            inv = np.linalg.inv(m)
            p = f"f{k}"
            out[f"{p}_TW"] = tuple(float(x) for x in m.T.ravel())
            out[f"{p}_TL"] = tuple(float(x) for x in inv.T.ravel())
            out[f"{p}_TN"] = tuple(float(x) for x in inv[:3, :3].ravel())    # inverse transpose
            out[f"u_{p}_box"] = tuple(float(h) for h in code.half_extents)
            out[f"u_{p}_spawn"] = float(code.values["spawn_offset"])
        for t in self.textures:
            out[f"{t.name}_n"] = t.entries
        out.update(self.lod_uniforms)
        if self.lod:
            out["u_lod"] = 1.0
        return out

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
        o("uniform int u_view;          // 0 radiance, 1 normals, 4 and 5 picking (yarn index; component, type, fabric)")
        o("uniform int u_display;       // 1: write display-encoded sRGB (viewer canvas)")
        o("layout(location = 0) out vec4 o_rgb;")
        o("layout(location = 1) out vec4 o_aux;")
        o("layout(location = 2) out vec4 o_normal;")
        o(f"const float BIG = {fl(1e30)};")
        o(f"const float PI = {fl(math.pi)};")
        # fabrics: field, traced segment and hit description from the reference's own source
        self.fields = []
        for k, fd in enumerate(d.fabrics):
            inst = with_clip_plane(fd.inst) if self.section else fd.inst
            code = fabric_code(inst, f"f{k}", d.hit_threshold, d.max_steps, d.relaxation, self.defects)
            self.fields.append(code)
            self.textures += code.textures
            o(code.source)
        bsdf_code, bsdf_values = shading.glsl_bsdfs(d.bsdfs, self.defects)
        self.textures.append(bsdf_values)
        o(bsdf_code)
        o(self._tracer())
        self.lod_textures, self.lod_uniforms = [], {}
        if self.lod:
            from . import lod
            o("uniform float u_lod;         // 1: the far field where a pixel spans whole crossings, 0: off")
            for k, fd in enumerate(d.fabrics):
                tex, scale, tiled = lod.statistics(fd, d.bsdfs, max_side=self.lod_max_side or lod.MAX_SIDE)
                self.lod_textures.append((f"u_f{k}_lod", tex[..., :4], tiled))
                self.lod_textures.append((f"u_f{k}_lodn", tex[..., 4:7], tiled))
                self.lod_uniforms.update(lod.uniforms(k, fd, tex.shape[:2], scale))
                o(lod.glsl(k))
        o(self._scene())
        o(shading.glsl_lighting(d, self.ao_rays, self.light_samples, self.defects))
        o(self._main())
        return "\n".join(out) + "\n"

    def _tracer(self) -> str:
        """Per fabric: its placement, the slab test against its box and the calls of its traced
        segment and hit description (world <-> fabric frame)."""
        out = []
        o = out.append
        for k, code in enumerate(self.fields):
            p = f"f{k}"
            # the footprint band is divided by the field's Lipschitz factor inside the traced
            # segment; the defect multiplies it back
            cone = f"cone * {fl(code.values['lipschitz'])}" if "footprint_not_divided" in self.defects else "cone"
            o(f"uniform mat4 {p}_TW;        // fabric to world")
            o(f"uniform mat4 {p}_TL;        // world to fabric")
            o(f"uniform mat3 {p}_TN;        // normals, fabric to world")
            o(f"uniform vec3 u_{p}_box;     // half extents of the fabric's box (fabric frame, mm)")
            o(f"uniform float u_{p}_spawn;  // the segment's spawn offset (fabric frame, mm)")
            o(f"""
// a world ray through fabric {k}: the slab test, then its traced segment (Segment.trace)
bool {p}_trace_world(vec3 ow, vec3 dw, float tmax_w, float cone, bool locate, out float t_w, out vec3 pl,
                     out ivec2 cell, out int steps) {{
  vec3 o = ({p}_TL * vec4(ow, 1.0)).xyz;
  vec3 dd = mat3({p}_TL) * dw;
  float scale = length(dd);
  vec3 d = dd / scale;
  vec3 dsafe = vec3(abs(d.x) > 1e-30 ? d.x : 1e-30, abs(d.y) > 1e-30 ? d.y : 1e-30, abs(d.z) > 1e-30 ? d.z : 1e-30);
  vec3 inv = 1.0 / dsafe;
  vec3 ta = (-u_{p}_box - o) * inv, tb = (u_{p}_box - o) * inv;
  vec3 tmn = min(ta, tb), tmx = max(ta, tb);
  float t0 = max(max(max(tmn.x, tmn.y), tmn.z), 0.0);
  float t1 = min(min(min(tmx.x, tmx.y), tmx.z), tmax_w * scale);
  steps = 0; t_w = 0.0; pl = o; cell = ivec2(0);
  if (!(t0 <= t1)) return false;
  bool hit, ex; float t; uint st; int cx, cy; float ox, oy, oz;
  {p}_trace(o.x, o.y, o.z, d.x, d.y, d.z, t0, t1, {cone}, true, locate, hit, t, st, ex, cx, cy, ox, oy, oz);
  steps = int(st); t_w = t / scale; cell = ivec2(cx, cy);
  pl = vec3(ox, oy, oz) + d * t;
  return hit;
}}
// the hit described (Segment.describe), then in the world
void {p}_interaction(vec3 pl, ivec2 cell, vec3 dw, out vec3 pw, out vec3 nw, out vec3 sw, out uint comp,
                     out float index, out int type_id, out float offset_w) {{
  float mx, my, mz, qx, qy, qz, cf, tf, tx, ty, tz, gx, gy, gz;
  {p}_describe(pl.x, pl.y, pl.z, cell.x, cell.y, true, mx, my, mz, qx, qy, qz, cf, index, tf, tx, ty, tz, gx, gy, gz);
  comp = uint(cf); type_id = int(tf);
  nw = normalize({p}_TN * vec3(gx, gy, gz));
  vec3 s = mat3({p}_TW) * vec3(tx, ty, tz);
  s -= nw * dot(s, nw);
  if (dot(s, s) < 1e-12) {{
    s = abs(nw.x) > abs(nw.y) ? vec3(-nw.z, 0.0, nw.x) / sqrt(nw.x * nw.x + nw.z * nw.z)
                              : vec3(0.0, nw.z, -nw.y) / sqrt(nw.y * nw.y + nw.z * nw.z);
  }}
  sw = normalize(s);
  pw = ({p}_TW * vec4(qx, qy, qz, 1.0)).xyz;
  offset_w = u_{p}_spawn / length(mat3({p}_TL) * dw);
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
    float tw; vec3 pl; ivec2 cl; int st;
    bool hit = f{k}_trace_world(ow, dw, h.dist, cone, true, tw, pl, cl, st);
    h.steps += st;
    if (hit) {{
{_yarn_hit(k, "      ")}
    }}
  }}""")
        o("  if (h.valid && !h.yarn) h.p = ow + dw * h.dist;")
        o("  return h;")
        o("}")
        # the shading's one traced query: occlusion only (any hit below maxt) or, with
        # ``describe``, the nearest hit below maxt described
        o("bool scene_probe(vec3 ow, vec3 dw, float maxt, bool describe, out Hit h) {")
        o("  h.valid = false; h.yarn = false; h.p = vec3(0.0); h.n = vec3(0.0); h.s = vec3(1.0, 0.0, 0.0);")
        o("  h.far = false; h.stat = vec4(0.0); h.mn = vec3(0.0);")
        o("  h.comp = 0u; h.index = -1.0; h.type_id = -1; h.fabric = -1; h.rect = -1; h.dist = maxt; h.offset = 0.0; h.steps = 0;")
        o("  float tw, tr; vec3 pl; ivec2 cl; int st;")
        for r in range(len(d.rects)):
            o(f"  tr = R{r}_hit(ow, dw);")
            o(f"  if (tr < h.dist) {{ if (!describe) return true; h.dist = tr; h.rect = {r}; h.valid = true; h.n = R{r}_N; }}")
        for k in range(len(d.fabrics)):
            o(f"""  if (f{k}_trace_world(ow, dw, h.dist, 0.0, describe, tw, pl, cl, st)) {{
    if (!describe) return true;
{_yarn_hit(k, "    ")}
  }}""")
        o("  if (h.valid && !h.yarn) h.p = ow + dw * h.dist;")
        o("  return h.valid;")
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
  {'rgb *= 1.05;' if 'exposure_5' in self.defects else ''}
  {'rgb.r *= 1.05;' if 'cast_red_5' in self.defects else ''}
  {'rgb = min(rgb, vec3(1.0));' if 'highlights_clipped' in self.defects else ''}
  o_rgb = vec4(rgb, 1.0);
  o_aux = vec4(h.valid ? h.dist : 0.0, h.yarn ? h.index : -1.0, float(h.comp), float(h.steps));
  // llvmpipe ends every loop once a fragment has run 65535 loop iterations in all (its loop
  // limiter), silently: a last two-iteration loop that stops early says the queries were cut
  int loop_probe = 0;
  for (int i = 0; i < 2 + int(u_res.x < 0.0); i++) loop_probe++;
  o_normal = vec4(h.valid ? h.n : vec3(0.0), loop_probe == 2 ? 1.0 : 0.0);
  if (u_view == 1) o_rgb = vec4(0.5 + 0.5 * o_normal.xyz, 1.0);
  if (u_display == 1) o_rgb = vec4(srgb_encode(o_rgb.rgb), 1.0);
  // picking (the viewer): the yarn index + 1 in 24 bits, then component, yarn type and fabric
  if (u_view == 4) {{
    uint id = h.yarn ? uint(h.index + 1.0) : 0u;
    o_rgb = vec4(float(id & 255u), float((id >> 8) & 255u), float((id >> 16) & 255u), 255.0) / 255.0;
  }}
  if (u_view == 5) o_rgb = vec4(float(h.comp), float(max(h.type_id, 0)), float(max(h.fabric, 0)), 255.0) / 255.0;
}}
"""
