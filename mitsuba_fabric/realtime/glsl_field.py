"""GLSL code generation of a fabric's distance field, from the same :class:`FabricField` the
Mitsuba kernel evaluates (its constants -- Lipschitz factors, levels, twist phases -- are read off
the Python objects, so the two cannot drift apart).

Generated per fabric, like the Dr.Jit kernel: only the levels, twists, covers, compression,
ties, zone slots and texture lookups the fabric uses appear in the source. Everything is plain
GLSL that compiles as ``#version 330 core`` and as WebGL2 ``#version 300 es``.

Textures (all ``usampler2D``, one ``R32UI`` texel per 32-bit word; a flat word array of length n
is laid out row by row in a texture of width ``min(n, TEX_WIDTH)``):

* ``u_f{k}_weave`` -- the weave unit, ``p x e`` words (row = pick mod p, column = end mod e);
* ``u_f{k}_figure`` -- the figure weave unit (damask), when the pattern has one;
* ``u_f{k}_ground`` -- the pattern's packed ground grid words (:class:`~mitsuba_fabric.model.pattern.PackedGrid`);
* ``u_f{k}_slot{s}`` -- each supplementary-weft slot's packed grid words.

Port defects (for the oracle's tests only) are switched on by name in :data:`DEFECTS`; each one
changes the generated code or the uploaded data the way a plausible porting bug would.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..field.fabric import BIG, MIN_DIRECTION, _BindingLayer, _GroundLayer, _ZoneLayer
from ..model.errors import FabricError
from ..model.pattern import STATE_BACK, STATE_FACE, STATE_TIE_BACK, STATE_TIE_FACE
from ..model.pattern import TIE_BACK, TIE_FACE
from ..field.yarn import BOUND_MARGIN, COMPONENT_COVER, COMPONENT_FIBRE

# Flat word arrays wrap into rows of this many texels (within every GL / WebGL2 limit).
TEX_WIDTH = 4096

#: Planted port defects, each a bug a GLSL port could plausibly have.
DEFECTS = {
    "twist_sign": "every twist rate (ply, fibre, cover) has the opposite sign",
    "radii_swapped": "R1 and R2 (radius_width / radius_height) swapped in the section map",
    "no_cover": "the metallic cover strip is not generated",
    "weave_shift": "the weave is read one end (warp yarn) off",
    "mask_flipped": "pattern grids uploaded top row first (image order instead of pick 0 first)",
    "footprint_not_divided": "the footprint cone is not divided by the field's Lipschitz factor",
    "srgb_twice": "the shader writes sRGB-encoded colour into the linear output",
}


def fl(x: float) -> str:
    """A GLSL float literal."""
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"non-finite constant {x} in generated GLSL")
    s = repr(x)
    if "e" in s or "E" in s:
        m, e = s.lower().split("e")
        if "." not in m:
            m += ".0"
        return f"{m}e{e}"
    if "." not in s:
        s += ".0"
    return s


def words_texture(words: np.ndarray) -> tuple[np.ndarray, int, int]:
    """Flat uint32 words -> (2-D array (rows, width), width, rows), zero padded."""
    w = np.asarray(words, np.uint32).ravel()
    n = max(w.size, 1)
    width = min(n, TEX_WIDTH)
    rows = -(-n // width)
    out = np.zeros(rows * width, np.uint32)
    out[:w.size] = w
    return out.reshape(rows, width), width, rows


@dataclass
class Texture:
    name: str
    data: np.ndarray          # (rows, width) uint32

    @property
    def shape(self):
        return self.data.shape


@dataclass
class FieldCode:
    """Generated source of one fabric's field and the textures it reads."""

    prefix: str
    source: str
    textures: list[Texture] = field(default_factory=list)
    half_extents: tuple[float, float, float] = (0.0, 0.0, 0.0)
    eps_abs: float = 0.0
    grad_h: float = 0.0
    lipschitz: float = 1.0


class _Emitter:
    def __init__(self):
        self.lines: list[str] = []

    def __call__(self, s: str = ""):
        self.lines.append(s)

    def text(self):
        return "\n".join(self.lines)


class FieldGenerator:
    """Writes GLSL for a :class:`~mitsuba_fabric.field.fabric.FabricField`."""

    def __init__(self, ff, prefix: str, hit_threshold: float = 1e-3, defects=()):
        self.ff = ff
        self.desc = ff.desc
        self.p = prefix
        self.defects = set(defects)
        unknown = self.defects - set(DEFECTS)
        if unknown:
            raise ValueError(f"unknown port defect(s) {sorted(unknown)}; known: {', '.join(DEFECTS)}")
        self.hit_threshold = hit_threshold
        self.textures: list[Texture] = []
        self.out = _Emitter()

    # ---- helpers -------------------------------------------------------------------------
    def rate(self, r: float) -> float:
        return -r if "twist_sign" in self.defects else r

    def tex_fetch_fn(self, name: str, words: np.ndarray, flip_rows_of: tuple[int, int, int] | None = None):
        """Register a word texture and emit ``uint NAME_word(uint idx)``."""
        data, width, _ = words_texture(words)
        self.textures.append(Texture(name, data))
        o = self.out
        o(f"uniform highp usampler2D {name};")
        o(f"uint {name}_word(uint e) {{ return texelFetch({name}, ivec2(int(e % {width}u), int(e / {width}u)), 0).r; }}")

    # ---- whole fabric --------------------------------------------------------------------
    def generate(self) -> FieldCode:
        ff, desc, o, p = self.ff, self.desc, self.out, self.p
        if desc.own_pick_position and desc.weft.compression > 0.0:
            raise FabricError("realtime: compressed supplementary wefts on their own picks are not ported "
                              "(zones.pick_position = \"between\" with weft.compression > 0); allowed: compression 0")
        o(f"// ---- fabric {p}: {desc.warp.count} ends x {desc.weft.count} picks")
        # local Lipschitz factor of a twist / shear (sdf.twist_lipschitz_local, shear_lipschitz_local)
        o(f"float {p}_twl(float rate, float r, float d, float radius) {{"
          " float h = 0.5 * abs(rate) * min(r + abs(d), max(r, radius)); return h + sqrt(1.0 + h * h); }")
        o(f"float {p}_shl(float slope, float curvature, float d, float max_slope) {{"
          " float h = 0.5 * min(abs(slope) + curvature * abs(d), max_slope); return h + sqrt(1.0 + h * h); }")
        # weave unit
        pw, ew = desc.weave.shape
        self.weave_shape = (pw, ew)
        if pw * ew > 1:
            self.tex_fetch_fn(f"u_{p}_weave", np.ascontiguousarray(desc.weave, np.uint32).ravel())
        pat = desc.pattern
        if pat is not None and pat.figure is not None:
            self.tex_fetch_fn(f"u_{p}_figure", np.ascontiguousarray(pat.figure, np.uint32).ravel())
        if ff.ground is not None:
            self.grid_fn(f"{p}_ground", pat.ground, pat.tile)
        own_pick = desc.own_pick_position and hasattr(ff, "warp_paths")
        for s in range(len(pat.slots) if pat is not None else 0):
            if own_pick or any(isinstance(x, _ZoneLayer) and x.slot == s for x in ff.layers):
                self.grid_fn(f"{p}_slot{s}", pat.slots[s], pat.tile)
        if own_pick:
            # supplementary wefts on their own picks lie against the warp ends (visible or not)
            self.over_height_fns(f"{p}_wP", ff.warp_paths)
            zone_paths = getattr(ff, "zone_paths", None) or [x for x in ff.layers if isinstance(x, _ZoneLayer)]
            for zl in zone_paths:
                self.placed_fn(zl)
        if hasattr(ff, "weft_paths"):
            self.over_height_fns(f"{p}_fP", ff.weft_paths)
        # layers
        names = []
        for li, layer in enumerate(ff.layers):
            lname = f"{p}_L{li}"
            names.append(lname)
            if isinstance(layer, _GroundLayer):
                self.ground_layer(lname, layer)
            elif isinstance(layer, _BindingLayer):
                self.binding_layer(lname, layer)
            else:
                self.zone_layer(lname, layer)
        # viewer controls: u_hide (warp, weft, zones) hides a kind of layer, u_explode moves it
        # along z (mm); both zero = the fabric as described (the uniforms' default values)
        kinds = [0 if (isinstance(l, _GroundLayer) and l.is_warp) or isinstance(l, _BindingLayer)
                 else (1 if isinstance(l, _GroundLayer) else 2) for l in ff.layers]
        xyz = "xyz"
        o(f"float {p}_dist(vec3 p) {{")
        o(f"  float d = {fl(BIG)};")
        for n, k in zip(names, kinds):
            o(f"  if (u_hide.{xyz[k]} == 0) d = min(d, {n}_dist(p - vec3(0.0, 0.0, u_explode.{xyz[k]})));")
        o("  return d;")
        o("}")
        # free length along a (local, unit) ray direction: FabricField.distance(p, direction)
        o(f"float {p}_dista(vec3 p, vec3 dir) {{")
        o(f"  float d = {fl(BIG)};")
        for n, k in zip(names, kinds):
            o(f"  if (u_hide.{xyz[k]} == 0) d = min(d, {n}_dista(p - vec3(0.0, 0.0, u_explode.{xyz[k]}), dir));")
        o("  return d;")
        o("}")
        o(f"void {p}_surface(vec3 p, out float best, out uint comp, out float index, out int type_id, out vec3 tan) {{")
        o(f"  best = {fl(BIG)}; comp = 0u; index = 0.0; type_id = -1; tan = vec3(0.0);")
        for n, k in zip(names, kinds):
            o(f"  if (u_hide.{xyz[k]} == 0) {n}_surf(p - vec3(0.0, 0.0, u_explode.{xyz[k]}), best, comp, index, type_id, tan);")
        o("}")
        extent = max(desc.half_extents())
        eps_abs = max(self.hit_threshold * ff.feature_size / ff.lipschitz, 8.0 * 2.0 ** -23 * extent)
        grad_h = max(1e-3 * ff.feature_size, 16.0 * 2.0 ** -23 * extent)
        return FieldCode(p, o.text(), self.textures, desc.half_extents(), eps_abs, grad_h, ff.lipschitz)

    def grid_fn(self, name, grid, tile):
        """``uint NAME(float pick, float end)``: one code of a packed grid (as ``_Grid``)."""
        o = self.out
        H, W = grid.shape
        words = grid.words
        if "mask_flipped" in self.defects:
            codes = grid.unpack()[::-1]
            from ..model.pattern import PackedGrid
            words = PackedGrid.pack(codes, grid.bits).words
        self.tex_fetch_fn(f"u_{name}", words)
        per = 32 // grid.bits
        log_per = int(math.log2(per))
        mask = (1 << grid.bits) - 1
        o(f"uint {name}(float pick, float end) {{")
        o("  uint i = uint(pick), j = uint(end);")
        if tile:
            o(f"  i = i % {H}u; j = j % {W}u;")
        else:
            o(f"  i = min(i, {H - 1}u); j = min(j, {W - 1}u);")
        o(f"  uint e = i * {W}u + j;")
        if per == 1:
            o(f"  return u_{name}_word(e);")
        else:
            o(f"  uint w = u_{name}_word(e >> {log_per}u);")
            o(f"  return (w >> ((e & {per - 1}u) * {grid.bits}u)) & {mask}u;")
        o("}")

    # ---- yarn field (circular frame) -------------------------------------------------------
    def phase_consts(self, layer, turns):
        """A, B of ``_PhaseRef``: angle = float(index * A - B) * (-2 pi / 2^32)."""
        sign = layer.z_sign
        a = (sign * turns * layer.s_c) % 1.0
        b = (sign * turns * layer.s_c * layer.c_c) % 1.0
        A = int(round(a * 2.0 ** 32)) % (1 << 32)
        B = int(round(b * 2.0 ** 32)) % (1 << 32)
        return A, B

    def yarn_fns(self, name, f, layer):
        """Emit ``float NAME_d(x, y, z, ref)`` and ``float NAME_s(x, y, z, ref, out comp, out t)``
        for YarnField ``f`` used by ``layer`` (the phase constants belong to the layer)."""
        o = self.out
        yarn = f.yarn
        # twist phases (only twisted levels)
        ph = {}
        levels = []
        if f.plies is not None and f.plies.rate != 0.0:
            levels.append(("ply", f.plies.turns))
        if f.fibres.rate != 0.0:
            levels.append(("fib", f.fibres.turns))
        has_cover = yarn.has_cover and "no_cover" not in self.defects
        if has_cover and f.cover_rate != 0.0:
            levels.append(("cov", yarn.cover_twist))
        for key, turns in levels:
            # a flipped twist sign flips the accumulated phase too (the port negates the rate)
            A, B = self.phase_consts(layer, -turns if "twist_sign" in self.defects else turns)
            ph[key] = (A, B)
        K = fl(-2.0 * math.pi / 2.0 ** 32)

        def phase_lines():
            out = []
            for key, (A, B) in ph.items():
                out.append(f"  float ph_{key} = float(ref * {A}u - {B}u) * {K};")
            return out

        def twist_lines(rate, phase):
            """(ux, uy): the section point untwisted by the level's rotation rate * z + phase."""
            out = ["  float ux = x, uy = y;"]
            if rate != 0.0:
                out.append(f"  {{ float a = {fl(rate)} * z + {phase}; float c = cos(a), s = sin(a);"
                           " ux = c * x + s * y; uy = -s * x + c * y; }")
            return out

        def ring_bound_lines(lv, rate, out, dd):
            """``out``: the level's distance from ``dd``, its children's union; a twisted level is
            bounded by its ring far from it and divided by the local twist Lipschitz factor near it."""
            if rate == 0.0:
                return [f"  float {out} = {dd};"]
            return [f"  float ring = sqrt(x * x + y * y) - {fl(lv.radius)};",
                    f"  float {out} = ring > {fl(BOUND_MARGIN * lv.radius)} ? ring :"
                    f" {dd} / {self.p}_twl({fl(lv.rate)}, sqrt(x * x + y * y), {dd}, {fl(lv.radius)});"]

        def ply_body(want_t):
            lv = f.fibres
            rate = self.rate(lv.rate)
            L = twist_lines(rate, "ph_fib")
            if lv.count > 1:
                sector = 2.0 * math.pi / lv.count
                L.append(f"  float i = roundEven(atan(uy, ux) * {fl(lv.count / (2.0 * math.pi))});")
                L.append(f"  float ca = cos(i * {fl(sector)}), sa = sin(i * {fl(sector)});")
                L.append(f"  float cx = ca * ux + sa * uy - {fl(lv.orbit)}, cy = -sa * ux + ca * uy;")
            else:
                L.append("  float i = 0.0; float cx = ux, cy = uy;")
            L.append(f"  float dd = sqrt(cx * cx + cy * cy) - {fl(lv.child_radius)};")
            L += ring_bound_lines(lv, rate, "d", "dd")
            if want_t:
                sector = 2.0 * math.pi / lv.count
                L.append(push_tangent(rate, f"i * {fl(sector)}", "vec3(0.0, 0.0, 1.0)", "ph_fib" if rate != 0.0 else None))
            return L

        def push_tangent(rate, angle, tvec, phase):
            s = [f"  {{ vec3 tt = {tvec}; float tot = {angle};"]
            if rate != 0.0:
                s.append(f" tot += {fl(rate)} * z;")
                if phase:
                    s.append(f" tot += {phase};")
            s.append(" float c = cos(tot), sn = sin(tot); vec3 v = vec3(c * tt.x - sn * tt.y, sn * tt.x + c * tt.y, tt.z);")
            if rate != 0.0:
                s.append(f" v.x -= {fl(rate)} * tt.z * y; v.y += {fl(rate)} * tt.z * x;")
            s.append(" t = v; }")
            return "".join(s)

        # ply (fibres of one ply) functions
        for want_t in (False, True):
            sig = f"float {name}_ply{'T' if want_t else ''}(float x, float y, float z, float ph_fib" + \
                  (", out vec3 t)" if want_t else ")")
            o(sig + " {")
            for ln in ply_body(want_t):
                o(ln)
            o("  return d;")
            o("}")

        def core_lines(want_t):
            L = []
            fib_arg = "ph_fib" if "fib" in ph else "0.0"
            if f.plies is None:
                if want_t:
                    L.append(f"  vec3 tc; float dcore = {name}_plyT(x, y, z, {fib_arg}, tc);")
                else:
                    L.append(f"  float dcore = {name}_ply(x, y, z, {fib_arg});")
                return L
            lv = f.plies
            rate = self.rate(lv.rate)
            sector = 2.0 * math.pi / lv.count
            L += twist_lines(rate, "ph_ply")
            L.append("  float th = atan(uy, ux);")
            L.append(f"  float i0 = roundEven(th * {fl(lv.count / (2.0 * math.pi))});")
            L.append(f"  float i1 = i0 + (th >= i0 * {fl(sector)} ? 1.0 : -1.0);")
            L.append(f"  float c0 = cos(i0 * {fl(sector)}), s0 = sin(i0 * {fl(sector)});")
            L.append(f"  float c1 = cos(i1 * {fl(sector)}), s1 = sin(i1 * {fl(sector)});")
            L.append(f"  float ax = c0 * ux + s0 * uy - {fl(lv.orbit)}, ay = -s0 * ux + c0 * uy;")
            L.append(f"  float bx = c1 * ux + s1 * uy - {fl(lv.orbit)}, by = -s1 * ux + c1 * uy;")
            if want_t:
                L.append(f"  vec3 ta, tb; float da = {name}_plyT(ax, ay, z, {fib_arg}, ta);"
                         f" float db = {name}_plyT(bx, by, z, {fib_arg}, tb);")
            else:
                L.append(f"  float da = {name}_ply(ax, ay, z, {fib_arg}); float db = {name}_ply(bx, by, z, {fib_arg});")
            dtheta = min(2.0 * math.pi / lv.count, math.pi)
            L.append("  float r = sqrt(ux * ux + uy * uy);")
            L.append(f"  float rest = sqrt(max(r * r + {fl(lv.orbit ** 2)} - {fl(2.0 * lv.orbit * math.cos(dtheta))} * r, 0.0))"
                     f" - {fl(lv.child_radius)};")
            L.append("  float dd = min(min(da, db), rest);")
            L += ring_bound_lines(lv, rate, "dcore", "dd")
            if want_t:
                L.append("  bool tb_ = db < da; float idx = tb_ ? i1 : i0; vec3 tsel = tb_ ? tb : ta; vec3 tc;")
                L.append(push_tangent(rate, f"idx * {fl(sector)}", "tsel", "ph_ply" if rate != 0.0 else None)
                         .replace(" t = v; }", " tc = v; }"))
            return L

        def cover_lines(want_t):
            if not has_cover:
                return []
            rate = self.rate(f.cover_rate)
            L = ["  float rr = sqrt(x * x + y * y);",
                 f"  float shell = abs(rr - {fl(f.cover_rc)}) - {fl(0.5 * f.cover_t)};"]
            if f.cover_half_angle < math.pi:
                if rate != 0.0:
                    L.append(f"  float ca_ = {fl(rate)} * z + ph_cov; float cc = cos(ca_), cs = sin(ca_);"
                             " float vx = cc * x + cs * y, vy = -cs * x + cc * y;")
                else:
                    L.append("  float vx = x, vy = y;")
                L.append(f"  float delta = abs(atan(vy, vx)) - {fl(f.cover_half_angle)};")
                L.append(f"  float wedge = sign(delta) * max(rr, 1e-30) * sin(min(abs(delta), {fl(0.5 * math.pi)}));")
                L.append(f"  float cdet = max(shell, wedge); float dcov = shell > {fl(BOUND_MARGIN * f.R)} ? shell :"
                         f" cdet / {self.p}_twl({fl(f.cover_rate)}, rr, cdet, {fl(f.R + f.cover_t)});")
            else:
                L.append("  float dcov = shell;")
            if want_t:
                L.append("  vec3 tcov;")
                L.append(push_tangent(rate, "0.0", "vec3(0.0, 0.0, 1.0)", "ph_cov" if rate != 0.0 else None)
                         .replace(" t = v; }", " tcov = v; }"))
            return L

        r_out = yarn.outer_radius
        o(f"float {name}_d(float x, float y, float z, uint ref) {{")
        o("  float r2 = x * x + y * y;")
        o(f"  if (r2 > {fl((r_out * (1.0 + BOUND_MARGIN)) ** 2)}) return sqrt(r2) - {fl(r_out)};")
        for ln in phase_lines() + core_lines(False) + cover_lines(False):
            o(ln)
        o("  return " + ("min(dcore, dcov);" if has_cover else "dcore;"))
        o("}")
        o(f"float {name}_s(float x, float y, float z, uint ref, out uint comp, out vec3 t) {{")
        for ln in phase_lines() + core_lines(True) + cover_lines(True):
            o(ln)
        o(f"  comp = {COMPONENT_FIBRE}u; t = tc; float d = dcore;")
        if has_cover:
            o(f"  if (dcov < d) {{ d = dcov; comp = {COMPONENT_COVER}u; t = tcov; }}")
        o("  return d;")
        o("}")
        if layer.curvature is not None:
            self.yarn_along_fns(name, f, layer, has_cover, ph, phase_lines)

    def yarn_along_fns(self, name, f, layer, has_cover, ph, phase_lines):
        """Emit ``float NAME_da(x, y, z, ref, vec4 sa)``: :meth:`YarnField.distance_along`, a bound
        on the free length along a ray (already divided), with the layer's stretch of the ray
        direction ``sa = (|d_across|, |d_along|, |d_z|, dh)`` (``_LayerBase._yarn``)."""
        o = self.out
        yarn = f.yarn
        k = yarn.radius_width / yarn.radius_height
        if "radii_swapped" in self.defects:
            k = 1.0 / k
        o(f"float {name}_st(float d, float tau, vec4 sa) {{")
        o(f"  float slope = min(abs(sa.w) + {fl(layer.curvature)} * abs(d), {fl(layer.max_slope)});")
        o(f"  float q = {fl(k)} * (sa.z + slope * sa.y); float m = sqrt(sa.x * sa.x + q * q);")
        o("  return sqrt((m + tau * sa.y) * (m + tau * sa.y) + sa.y * sa.y);")
        o("}")
        fib = f.fibres
        frate = abs(fib.rate)
        plies = f.plies
        orate = abs(plies.rate) if plies is not None else 0.0

        def tau(rate, r, d, radius):
            return "0.0" if rate == 0.0 else f"{fl(rate)} * min({r} + abs({d}), max({r}, {fl(radius)}))"

        # fibres of one ply along the ray (YarnField._fibres_along); rout: radius in the yarn
        o(f"float {name}_plyA(float x, float y, float z, float ph_fib, vec4 sa, float rout) {{")
        rate = self.rate(fib.rate)
        o("  float ux = x, uy = y;")
        if rate != 0.0:
            o(f"  {{ float a = {fl(rate)} * z + ph_fib; float c = cos(a), s = sin(a);"
              " ux = c * x + s * y; uy = -s * x + c * y; }")
        if fib.count > 1:
            sector = 2.0 * math.pi / fib.count
            o(f"  float i = roundEven(atan(uy, ux) * {fl(fib.count / (2.0 * math.pi))});")
            o(f"  float ca = cos(i * {fl(sector)}), sa_ = sin(i * {fl(sector)});")
            o(f"  float cx = ca * ux + sa_ * uy - {fl(fib.orbit)}, cy = -sa_ * ux + ca * uy;")
        else:
            o("  float cx = ux, cy = uy;")
        o(f"  float dd = sqrt(cx * cx + cy * cy) - {fl(fib.child_radius)};")
        o("  float r = sqrt(x * x + y * y);")
        to = "0.0" if plies is None else tau(orate, "rout", "dd", plies.radius)
        o(f"  float det = dd / {name}_st(dd, {to} + {tau(frate, 'r', 'dd', fib.radius)}, sa);")
        if fib.rate == 0.0 and plies is None:
            o("  return det;")
        else:
            o(f"  float ring = r - {fl(fib.radius)};")
            tor = "0.0" if plies is None else tau(orate, "rout", "ring", plies.radius)
            o(f"  return max(ring / {name}_st(ring, {tor}, sa), det);")
        o("}")
        r_out = yarn.outer_radius
        o(f"float {name}_da(float x, float y, float z, uint ref, vec4 sa) {{")
        o("  float r2 = x * x + y * y;")
        o(f"  if (r2 > {fl((r_out * (1.0 + BOUND_MARGIN)) ** 2)}) {{ float d = sqrt(r2) - {fl(r_out)};"
          f" return d / {name}_st(d, 0.0, sa); }}")
        for ln in phase_lines():
            o(ln)
        fib_arg = "ph_fib" if "fib" in ph else "0.0"
        if plies is None:
            o(f"  float dcore = {name}_plyA(x, y, z, {fib_arg}, sa, 0.0);")
        else:
            lv = plies
            prate = self.rate(lv.rate)
            sector = 2.0 * math.pi / lv.count
            o("  float ux = x, uy = y;")
            if prate != 0.0:
                o(f"  {{ float a = {fl(prate)} * z + ph_ply; float c = cos(a), s = sin(a);"
                  " ux = c * x + s * y; uy = -s * x + c * y; }")
            o("  float th = atan(uy, ux);")
            o(f"  float i0 = roundEven(th * {fl(lv.count / (2.0 * math.pi))});")
            o(f"  float i1 = i0 + (th >= i0 * {fl(sector)} ? 1.0 : -1.0);")
            o(f"  float c0 = cos(i0 * {fl(sector)}), s0 = sin(i0 * {fl(sector)});")
            o(f"  float c1 = cos(i1 * {fl(sector)}), s1 = sin(i1 * {fl(sector)});")
            o(f"  float ax = c0 * ux + s0 * uy - {fl(lv.orbit)}, ay = -s0 * ux + c0 * uy;")
            o(f"  float bx = c1 * ux + s1 * uy - {fl(lv.orbit)}, by = -s1 * ux + c1 * uy;")
            o("  float r = sqrt(x * x + y * y);")
            o(f"  float da = {name}_plyA(ax, ay, z, {fib_arg}, sa, r), db = {name}_plyA(bx, by, z, {fib_arg}, sa, r);")
            dtheta = min(2.0 * math.pi / lv.count, math.pi)
            o(f"  float rest = sqrt(max(r * r + {fl(lv.orbit ** 2)} - {fl(2.0 * lv.orbit * math.cos(dtheta))} * r, 0.0))"
              f" - {fl(lv.child_radius)};")
            o(f"  float dcore = min(min(da, db), rest / {name}_st(rest, {tau(orate, 'r', 'rest', lv.radius)}, sa));")
            o(f"  float ring = r - {fl(lv.radius)};")
            o(f"  dcore = max(ring / {name}_st(ring, 0.0, sa), dcore);")
        if has_cover:
            crate = self.rate(f.cover_rate)
            o("  float rr = sqrt(x * x + y * y);")
            o(f"  float shell = abs(rr - {fl(f.cover_rc)}) - {fl(0.5 * f.cover_t)};")
            o(f"  float dcov = shell / {name}_st(shell, 0.0, sa);")
            if f.cover_half_angle < math.pi:
                if crate != 0.0:
                    o(f"  float ca_ = {fl(crate)} * z + ph_cov; float cc = cos(ca_), cs = sin(ca_);"
                      " float vx = cc * x + cs * y, vy = -cs * x + cc * y;")
                else:
                    o("  float vx = x, vy = y;")
                o(f"  float delta = abs(atan(vy, vx)) - {fl(f.cover_half_angle)};")
                o(f"  float wedge = sign(delta) * max(rr, 1e-30) * sin(min(abs(delta), {fl(0.5 * math.pi)}));")
                o("  float cdet = max(shell, wedge);")
                o(f"  dcov = max(dcov, cdet / {name}_st(cdet, {tau(abs(f.cover_rate), 'rr', 'cdet', f.R + f.cover_t)}, sa));")
            o("  return min(dcore, dcov);")
        else:
            o("  return dcore;")
        o("}")

    def yarn_call(self, name, f, layer, want_surface, sfac, ds, target):
        """GLSL statements for ``_LayerBase._yarn``: needs v, w, zloc, ref, dh[, cut] in scope and
        writes the candidate distance into ``target`` (and comp_, tan_ when want_surface)."""
        yarn = f.yarn
        R1, R2 = yarn.radius_width, yarn.radius_height
        k = R1 / R2
        if "radii_swapped" in self.defects:
            k = R2 / R1
        hh = yarn.half_height
        sf = "1.0" if sfac is None else sfac
        margin = BOUND_MARGIN * yarn.half_width
        lip = max(1.0, (R1 / R2) / layer._min_scale) * layer.slope_l
        cy = f"w * {fl(k)}" if sfac is None else f"w * ({fl(k)} / {sfac})"
        if want_surface == "along":
            # _LayerBase._yarn with a direction: the box as two slabs, each a free length along
            # the ray, and the yarn's own free length (sd = |direction| in the layer's axes)
            mn = fl(MIN_DIRECTION)
            return [f"  {{ float detail = {name}_da(v, {cy}, zloc, ref, vec4(sd, dh));",
                    f"    float box_along = max((abs(v) - {fl(yarn.half_width)}) / max(sd.x, {mn}),"
                    f" (abs(w) - {fl(hh)}) / max(sd.z + {fl(layer.max_slope)} * sd.y, {mn}));",
                    f"    {target} = max(max(box_along, detail), cut / max(sd.y, {mn})); }}"]
        L = [f"  {{ float box = max(abs(v) - {fl(yarn.half_width)}, (abs(w) - {fl(hh)} * {sf}) / {fl(layer.box_l)});"]
        if not want_surface:
            if layer.curvature is not None and layer.max_slope > 0.0:
                # the shear's factor along the segment to the nearest surface (shorter than |dy|)
                kk = max(1.0, (R1 / R2) / layer._min_scale)
                L.append("    float dd = box;")
                L.append(f"    if (!(box > {fl(margin)})) {{ float dy = {name}_d(v, {cy}, zloc, ref);"
                         f" dd = dy / ({fl(kk)} * {self.p}_shl(dh, {fl(layer.curvature)}, dy, {fl(layer.max_slope)})); }}")
            else:
                L.append(f"    float dd = box > {fl(margin)} ? box : {name}_d(v, {cy}, zloc, ref) / {fl(lip)};")
            L.append(f"    {target} = max(dd, cut); }}")
            return L
        L.append(f"    uint cc; vec3 tt; float ds_ = {name}_s(v, {cy}, zloc, ref, cc, tt);")
        L.append(f"    float braw = max(abs(v) - {fl(yarn.half_width)}, abs(w) - {fl(hh)} * {sf});")
        L.append(f"    {target} = max(box > {fl(margin)} ? braw : ds_ / {fl(lip)}, cut);")
        L.append(f"    float dl = {fl(layer.z_sign)} * tt.z;")
        L.append(f"    float dz = tt.y * ({sf} / {fl(k)}) + dh * dl;")
        if sfac is not None:
            L.append(f"    dz += (w / {sfac}) * {ds} * dl;")
        L.append("    comp_ = cc; tan_ = " + ("vec3(tt.x, dl, dz);" if layer.warp_like else "vec3(dl, tt.x, dz);") + " }")
        return L

    # ---- ground layers -------------------------------------------------------------------------
    def over_height_fns(self, lname, layer: _GroundLayer):
        """``bool NAME_over(j, i, out tie)`` and ``float NAME_height(over, tie)``: _GroundLayer's
        _over and _height_of."""
        o, desc, p = self.out, self.desc, self.p
        pw, ew = self.weave_shape
        shift = 1 if "weave_shift" in self.defects else 0
        pat = desc.pattern
        # _over(j, i) -> (over, tie)
        o(f"bool {lname}_over(float j, float i, out uint tie) {{")
        o("  tie = 0u;")
        pick, end = ("i", "j") if layer.is_warp else ("j", "i")
        o(f"  uint ii = uint({pick}), jj = uint({end});")
        if pw * ew == 1:
            o(f"  bool w = {'true' if bool(desc.weave[0, 0]) else 'false'};")
        else:
            o(f"  bool w = u_{p}_weave_word((ii % {pw}u) * {ew}u + ((jj + {shift}u) % {ew}u)) > 0u;")
        if layer.ground is not None:
            o(f"  uint g = {p}_ground(float(ii), float(jj));")
            if layer.has_bg:
                if pat.figure is None:
                    o("  bool wf = !w;")
                else:
                    fp, fe = pat.figure.shape
                    o(f"  bool wf = u_{p}_figure_word((ii % {fp}u) * {fe}u + (jj % {fe}u)) > 0u;")
                o("  w = (g & 1u) > 0u ? w : wf;")
            if pat.face_ties or pat.back_ties:
                o("  tie = g >> 1u;")
                if pat.face_ties:
                    o(f"  w = w || (tie == {TIE_FACE}u);")
                if pat.back_ties:
                    o(f"  w = w && (tie != {TIE_BACK}u);")
        o("  return " + ("w;" if layer.is_warp else "!w;"))
        o("}")
        o(f"float {lname}_height(bool over, uint tie) {{")
        o(f"  float h = over ? {fl(layer.h_over)} : {fl(layer.h_under)};")
        if layer.face_ties:
            o(f"  h = tie == {TIE_FACE}u ? {fl(layer.h_tie_face)} : h;")
        if layer.back_ties:
            o(f"  h = tie == {TIE_BACK}u ? {fl(layer.h_tie_back)} : h;")
        o("  return h;")
        o("}")

    def placed_fn(self, zl: _ZoneLayer):
        """``float P_placed{slot}(i, j, code)``: _ZoneLayer._placed (own pick position)."""
        o, p = self.out, self.p
        lb = zl.label_bits
        lmask = (1 << lb) - 1
        o(f"float {p}_placed{zl.slot}(float i, float j, uint code) {{")
        o(f"  uint t0, t1; bool o0 = {p}_wP_over(j, i, t0); bool o1 = {p}_wP_over(j, min(i + 1.0, {fl(zl.n_a - 1.0)}), t1);")
        o(f"  float h0 = {p}_wP_height(o0, t0);")
        o(f"  float h_end = h0 + ({p}_wP_height(o1, t1) - h0) * {fl(zl.end_blend)};")
        o(f"  uint state = code >> {lb}u;")
        o("  float rank = 0.0;")
        for s2 in range(len(zl.all_grids)):
            if s2 == zl.slot:
                continue
            o(f"  {{ uint c = {p}_slot{s2}(i, j); uint st = c >> {lb}u; bool there = (c & {lmask}u) != 0u;")
            o(f"    bool tie_back = there && st == {STATE_TIE_BACK}u, tie_face = there && st == {STATE_TIE_FACE}u,"
              f" back = there && st == {STATE_BACK}u;")
            below_me = "true" if s2 < zl.slot else "false"
            o(f"    bool below_me = {below_me};")
            o(f"    rank += (state == {STATE_FACE}u && tie_back) ? 1.0 : 0.0;")
            o(f"    rank += (state == {STATE_TIE_BACK}u && tie_back && below_me) ? 1.0 : 0.0;")
            o(f"    rank += (state == {STATE_BACK}u && (tie_face || (back && below_me))) ? 1.0 : 0.0; }}")
        o(f"  bool above = state == {STATE_FACE}u || state == {STATE_TIE_BACK}u;")
        o(f"  float offset = {fl(zl.clearance)} + rank * {fl(zl.hz2)};")
        o("  return h_end + (above ? offset : -offset);")
        o("}")

    def ground_layer(self, lname, layer: _GroundLayer):
        for ci, f in enumerate(layer.fields):
            self.yarn_fns(f"{lname}_c{ci}", f, layer)
        self.over_height_fns(lname, layer)
        self._warp_like_evals(lname, layer)

    def _warp_like_evals(self, lname, layer):
        """The yarn-type sequence constants and the three evaluators (distance, surface, along a
        direction) of a ground or binding layer, whose height functions are already emitted."""
        o = self.out
        seq = [int(t) for t in layer.seq]
        multi_cls = len(layer.fields) > 1
        if len(seq) > 1:
            o(f"const int {lname}_seq[{len(seq)}] = int[{len(seq)}]({', '.join(str(t) for t in seq)});")
        if multi_cls:
            cls = [layer.class_of[t] for t in seq]
            o(f"const int {lname}_cls[{len(seq)}] = int[{len(seq)}]({', '.join(str(c) for c in cls)});")
        for want_surface in (False, True, "along"):
            self._ground_eval(lname, layer, want_surface, seq, multi_cls)

    def _ground_eval(self, lname, layer, want_surface, seq, multi_cls):
        o = self.out
        along = want_surface == "along"
        want_surface = bool(want_surface) and not along
        if want_surface:
            o(f"void {lname}_surf(vec3 p, inout float cand, inout uint comp, inout float index, inout int type_id, inout vec3 tan) {{")
        elif along:
            o(f"float {lname}_dista(vec3 p, vec3 dir) {{")
        else:
            o(f"float {lname}_dist(vec3 p) {{")
        a, l = ("p.x", "p.y") if layer.warp_like else ("p.y", "p.x")
        o(f"  float a = {a}, l = {l};")
        if along:
            o(f"  vec3 sd = abs(vec3({a.replace('p.', 'dir.')}, {l.replace('p.', 'dir.')}, dir.z));")
        o(f"  float z = p.z - {fl(layer.z_offset)};")
        na, sa, ca = layer.n_a, layer.s_a, layer.c_a
        nc, sc, cc = layer.n_c, layer.s_c, layer.c_c
        o(f"  float fa = floor(a / {fl(sa)} + {fl(ca)});")
        o(f"  float j0 = clamp(fa, 0.0, {fl(na - 1)}), j1 = clamp(fa + 1.0, 0.0, {fl(na - 1)});")
        o(f"  float x0 = (j0 - {fl(ca)}) * {fl(sa)}, x1 = (j1 - {fl(ca)}) * {fl(sa)};")
        if not want_surface:
            o(f"  float left = j0 > 0.0 ? a - (x0 - {fl(sa)}) : {fl(BIG)};")
            o(f"  float right = j1 < {fl(na - 1)} ? (x1 + {fl(sa)}) - a : {fl(BIG)};")
            o(f"  float best = min(left, right) - {fl(layer.max_half_width)};")
            if along:
                o(f"  best /= max(sd.x, {fl(MIN_DIRECTION)});")
        o(f"  float fc = floor(l / {fl(sc)} + {fl(cc)});")
        o(f"  float i0 = clamp(fc, 0.0, {fl(nc - 1)}), i1 = clamp(fc + 1.0, 0.0, {fl(nc - 1)});")
        o(f"  float y0 = (i0 - {fl(cc)}) * {fl(sc)};")
        o(f"  float t = clamp((l - y0) / {fl(sc)}, 0.0, 1.0);")
        o(f"  float zloc = {fl(layer.z_sign)} * (l - y0);")
        o("  uint ref = uint(i0);")
        o(f"  float cut = abs(l) - {fl(layer.half_len)};")
        binding = isinstance(layer, _BindingLayer)
        self.blend_lines(layer.flat if binding else 0.0)
        c = layer.compression
        if c > 0.0:
            o(f"  float g0 = 0.5 + 0.5 * cos({fl(2 * math.pi)} * t), dg0 = -{fl(math.pi)} * sin({fl(2 * math.pi)} * t) / {fl(sc)};")
            o("  bool near0 = t < 0.5;")
        if want_surface:
            o(f"  uint offset = {layer.index_offset}u;")
        o("  for (int k = 0; k < 2; k++) {")
        o("    float j = k == 0 ? j0 : j1; float xj = k == 0 ? x0 : x1;")
        o("    float v = a - xj;")
        if binding:
            o(f"    float h, dh; {lname}_centre(j, i0, i1, blend, dblend, h, dh);")
        else:
            o("    uint t0, t1; bool o0 = false, o1 = false;")
        if not binding and (layer.varies or c > 0.0):
            o(f"    o0 = {lname}_over(j, i0, t0); o1 = {lname}_over(j, i1, t1);")
        if binding:
            pass
        elif layer.varies:
            o(f"    float h0 = {lname}_height(o0, t0), h1 = {lname}_height(o1, t1);")
            o(f"    float h = h0 + (h1 - h0) * blend; float dh = (h1 - h0) * dblend / {fl(sc)};")
        else:
            o(f"    float h = {fl(layer.constant_height)}; float dh = 0.0;")
        sfac = ds = None
        if c > 0.0:
            o("    uint tx;")
            o(f"    bool p0 = (o0 != {lname}_over(j, max(i0 - 1.0, 0.0), tx)) || (o0 != {lname}_over(j, min(i0 + 1.0, {fl(nc - 1)}), tx));")
            o(f"    bool p1 = (o1 != {lname}_over(j, max(i1 - 1.0, 0.0), tx)) || (o1 != {lname}_over(j, min(i1 + 1.0, {fl(nc - 1)}), tx));")
            o("    bool pressed = near0 ? p0 : p1;")
            o("    float sigma = (near0 ? o0 : o1) ? 1.0 : -1.0;")
            o("    float g = pressed ? g0 : 0.0, dg = pressed ? dg0 : 0.0;")
            o(f"    float sfac = 1.0 - {fl(c)} * g, dsf = -{fl(c)} * dg;")
            sfac, ds = "sfac", "dsf"
        if len(seq) > 1:
            o(f"    int tj = {lname}_seq[int(uint(j) % {len(seq)}u)];")
        else:
            o(f"    int tj = {layer.type_ids[0]};")
        if multi_cls:
            o(f"    int clsj = {lname}_cls[int(uint(j) % {len(seq)}u)];")
        for ci, f in enumerate(layer.fields):
            o("    {")
            if c > 0.0:
                hh = f.yarn.half_height
                o(f"      float hc = h - sigma * ({fl(c)} * g) * {fl(hh)}; float dhc = dh - sigma * ({fl(c)} * dg) * {fl(hh)};")
            else:
                o("      float hc = h, dhc = dh;")
            o("      float w = z - hc;")
            o("      float dsel;")
            if want_surface:
                o("      uint comp_; vec3 tan_;")
                body = self.yarn_call(f"{lname}_c{ci}", f, layer, True, sfac, ds, "dsel")
            else:
                mode = "along" if along and layer.curvature is not None else False
                body = self.yarn_call(f"{lname}_c{ci}", f, layer, mode, sfac, ds, "dsel")
            for ln in body:
                o("    " + ln.replace("dh *", "dhc *"))
            if multi_cls:
                o(f"      if (clsj != {ci}) dsel = {fl(BIG)};")
            if want_surface:
                o("      if (dsel < cand) { cand = dsel; comp = comp_; index = j + float(offset); type_id = tj; tan = tan_; }")
            else:
                o("      best = min(best, dsel);")
            o("    }")
        o("  }")
        if not want_surface:
            o("  return best;")
        o("}")

    def blend_lines(self, flat):
        """``blend``, ``dblend`` of the half cosine at ``t`` (level over ``flat`` of the cell at each
        end: _ZoneLayer / _BindingLayer)."""
        o = self.out
        if flat > 0.0:
            squeeze = 1.0 / (1.0 - 2.0 * flat)
            o(f"  float tb = clamp((t - {fl(flat)}) * {fl(squeeze)}, 0.0, 1.0);")
            o(f"  float blend = 0.5 - 0.5 * cos({fl(math.pi)} * tb), dblend = {fl(0.5 * math.pi)} * sin({fl(math.pi)} * tb)"
              f" * {fl(squeeze)};")
        else:
            o(f"  float blend = 0.5 - 0.5 * cos({fl(math.pi)} * t), dblend = {fl(0.5 * math.pi)} * sin({fl(math.pi)} * t);")

    # ---- binding warp --------------------------------------------------------------------------
    def binding_layer(self, lname, layer: _BindingLayer):
        """_BindingLayer: its knots (_pattern_knot, _ground_knot, _centre_line), then the ground
        layer's evaluation."""
        o, p = self.out, self.p
        for ci, f in enumerate(layer.fields):
            self.yarn_fns(f"{lname}_c{ci}", f, layer)
        bw = self.desc.binding
        pb, eb = bw.weave.shape
        if pb * eb > 1:
            self.tex_fetch_fn(f"u_{lname}_bweave", np.ascontiguousarray(bw.weave, np.uint32).ravel())
            o(f"bool {lname}_bover(float i, float b) {{ return u_{lname}_bweave_word((uint(i) % {pb}u) * {eb}u"
              f" + (uint(b) % {eb}u)) > 0u; }}")
        else:
            o(f"bool {lname}_bover(float i, float b) {{ return {'true' if bool(bw.weave[0, 0]) else 'false'}; }}")
        S = layer.S
        for s in range(S):
            zl = layer.zone_paths[s]
            lmask = (1 << zl.label_bits) - 1
            o(f"float {lname}_pk{s}(float b, float jl, float i) {{")
            o(f"  uint c0 = {p}_slot{s}(i, jl), c1 = {p}_slot{s}(i, jl + 1.0);")
            o(f"  uint k0 = c0 & {lmask}u; bool present = (k0 != 0u) && (k0 == (c1 & {lmask}u));")
            o(f"  float z0 = {p}_placed{s}(i, jl, c0), z1 = {p}_placed{s}(i, jl + 1.0, c1);")
            reach = fl(layer.hz + layer.hb)
            o(f"  float h = {lname}_bover(i, b) ? max(z0, z1) + {reach} : min(z0, z1) - {reach};")
            o(f"  return present ? h : {fl(layer.neutral)};")
            o("}")
        o(f"float {lname}_gk(float jl, float i, float before, float after) {{")
        o(f"  uint t0, t1; bool o0 = {p}_fP_over(i, jl, t0); bool o1 = {p}_fP_over(i, jl + 1.0, t1);")
        o(f"  float h0 = {p}_fP_height(o0, t0), h1 = {p}_fP_height(o1, t1);")
        o("  float hi = max(h0, h1), lo = min(h0, h1);")
        reach = fl(layer.hf + layer.hb)
        o(f"  return before + after >= hi + lo ? hi + {reach} : lo - {reach};")
        o("}")
        last = fl(layer.n_rows - 1.0)
        o(f"void {lname}_centre(float j, float i0, float i1, float blend, float dblend, out float h, out float dh) {{")
        o(f"  float r = floor(i0 / {fl(S + 1)}); float q = i0 - r * {fl(S + 1)};")
        o(f"  float jl = j * {fl(layer.ratio)} + {fl(layer.offset)};")
        for s in range(S):
            o(f"  float P{s} = {lname}_pk{s}(j, jl, r);")
        o(f"  float before = r > 0.0 ? {lname}_pk{S - 1}(j, jl, max(r - 1.0, 0.0)) : P0;")
        o(f"  float after = {lname}_pk0(j, jl, min(r + 1.0, {last}));")
        o(f"  float g_here = {lname}_gk(jl, r, before, P0);")
        o(f"  float g_next = {lname}_gk(jl, min(r + 1.0, {last}), P{S - 1}, after);")
        o("  float h0 = g_here, h1 = P0;")
        for s in range(S):
            nxt = f"P{s + 1}" if s + 1 < S else "g_next"
            o(f"  h0 = q == {fl(s + 1)} ? P{s} : h0; h1 = q == {fl(s + 1)} ? {nxt} : h1;")
        o("  h1 = i1 == i0 ? h0 : h1;")
        o(f"  h = h0 + (h1 - h0) * blend; dh = (h1 - h0) * dblend / {fl(layer.s_c)};")
        o("}")
        self._warp_like_evals(lname, layer)

    # ---- zone layers ---------------------------------------------------------------------------
    def zone_layer(self, lname, layer: _ZoneLayer):
        o, desc = self.out, self.desc
        for ci, f in enumerate(layer.fields):
            self.yarn_fns(f"{lname}_c{ci}", f, layer)
        pat = desc.pattern
        zt = [0] + [z.type_id for z in pat.zones]
        zc = [0] + [layer.class_of[z.type_id] for z in pat.zones]
        o(f"const int {lname}_ztype[{len(zt)}] = int[{len(zt)}]({', '.join(map(str, zt))});")
        o(f"const int {lname}_zcls[{len(zc)}] = int[{len(zc)}]({', '.join(map(str, zc))});")
        o(f"float {lname}_h(uint state) {{")
        states = layer.states
        o(f"  float h = {fl(layer.heights[states[0]]) if states else '0.0'};")
        for s in states[1:]:
            o(f"  h = state == {s}u ? {fl(layer.heights[s])} : h;")
        o("  return h;")
        o("}")
        for want_surface in (False, True, "along"):
            self._zone_eval(lname, layer, want_surface)

    def _zone_eval(self, lname, layer, want_surface):
        o = self.out
        grid = f"{self.p}_slot{layer.slot}"
        along = want_surface == "along"
        want_surface = bool(want_surface) and not along
        if want_surface:
            o(f"void {lname}_surf(vec3 p, inout float cand, inout uint comp, inout float index, inout int type_id, inout vec3 tan) {{")
        elif along:
            o(f"float {lname}_dista(vec3 p, vec3 dir) {{")
            o("  vec3 sd = abs(vec3(dir.y, dir.x, dir.z));")
        else:
            o(f"float {lname}_dist(vec3 p) {{")
        o("  float a = p.y, l = p.x;")
        if layer.own_pick:
            o(f"  a = a - {fl(layer.pick_shift)};")
        o(f"  float z = p.z - {fl(layer.z_offset)};")
        na, sa, ca = layer.n_a, layer.s_a, layer.c_a
        nc, sc, cc = layer.n_c, layer.s_c, layer.c_c
        o(f"  float fa = floor(a / {fl(sa)} + {fl(ca)});")
        o(f"  float i0 = clamp(fa, 0.0, {fl(na - 1)}), i1 = clamp(fa + 1.0, 0.0, {fl(na - 1)});")
        o(f"  float y0 = (i0 - {fl(ca)}) * {fl(sa)}, y1 = (i1 - {fl(ca)}) * {fl(sa)};")
        o(f"  float fc = floor(l / {fl(sc)} + {fl(cc)});")
        o(f"  float j0 = clamp(fc, 0.0, {fl(nc - 1)}), j1 = clamp(fc + 1.0, 0.0, {fl(nc - 1)});")
        o(f"  float x0 = (j0 - {fl(cc)}) * {fl(sc)}, x1 = (j1 - {fl(cc)}) * {fl(sc)};")
        half = 0.5 * sc
        if not want_surface:
            o(f"  float left = i0 > 0.0 ? a - (y0 - {fl(sa)}) : {fl(BIG)};")
            o(f"  float right = i1 < {fl(na - 1)} ? (y1 + {fl(sa)}) - a : {fl(BIG)};")
            o(f"  float best = min(left, right) - {fl(layer.max_half_width)};")
            o(f"  float lc = j0 > 0.0 ? l - (x0 - {fl(half)}) : {fl(BIG)};")
            o(f"  float rc = j1 < {fl(nc - 1)} ? (x1 + {fl(half)}) - l : {fl(BIG)};")
            if along:
                o(f"  best = min(best / max(sd.x, {fl(MIN_DIRECTION)}), min(lc, rc) / max(sd.y, {fl(MIN_DIRECTION)}));")
            else:
                o("  best = min(best, min(lc, rc));")
        o(f"  float t = clamp((l - x0) / {fl(sc)}, 0.0, 1.0);")
        self.blend_lines(layer.flat)
        o("  float zloc = l - x0;")
        o("  uint ref = uint(j0);")
        o(f"  float end_cut = abs(l) - {fl(layer.half_len)};")
        lmask = (1 << layer.label_bits) - 1
        o("  for (int k = 0; k < 2; k++) {")
        o("    float i = k == 0 ? i0 : i1; float yi = k == 0 ? y0 : y1;")
        o("    float v = a - yi;")
        o(f"    uint c0 = {grid}(i, j0), c1 = {grid}(i, j1);")
        o(f"    uint k0 = c0 & {lmask}u, k1 = c1 & {lmask}u;")
        if layer.own_pick:
            o(f"    float h0 = {self.p}_placed{layer.slot}(i, j0, c0), h1 = {self.p}_placed{layer.slot}(i, j1, c1);")
        else:
            o(f"    float h0 = {lname}_h(c0 >> {layer.label_bits}u), h1 = {lname}_h(c1 >> {layer.label_bits}u);")
        o("    bool same = k1 == k0;")
        o("    float hA1 = same ? h1 : h0;")
        o("    for (int q = 0; q < 2; q++) {")
        o("      bool valid = q == 0 ? (k0 != 0u) : ((k1 != 0u) && !same);")
        o("      uint label = q == 0 ? k0 : k1;")
        o("      float h = q == 0 ? h0 + (hA1 - h0) * blend : h1;")
        o(f"      float dh = q == 0 ? (hA1 - h0) * dblend / {fl(sc)} : 0.0;")
        o(f"      float cut = q == 0 ? max(end_cut, same ? -{fl(BIG)} : l - (x0 + {fl(half)})) : max(end_cut, (x1 - {fl(half)}) - l);")
        o("      float w = z - h;")
        if len(layer.fields) > 1:
            o(f"      int cls = {lname}_zcls[int(label)];")
        for ci, f in enumerate(layer.fields):
            o("      {")
            o("        float dsel;")
            if want_surface:
                o("        uint comp_; vec3 tan_;")
            mode = "along" if along and layer.curvature is not None else want_surface
            for ln in self.yarn_call(f"{lname}_c{ci}", f, layer, mode, None, None, "dsel"):
                o("      " + ln)
            ok = "valid" if len(layer.fields) == 1 else f"valid && cls == {ci}"
            o(f"        if (!({ok})) dsel = {fl(BIG)};")
            if want_surface:
                o(f"        if (dsel < cand) {{ cand = dsel; comp = comp_; index = float(label) * {fl(layer.n_picks)} + i + {fl(layer.n_ends)};"
                  f" type_id = {lname}_ztype[int(label)]; tan = tan_; }}")
            else:
                o("        best = min(best, dsel);")
            o("      }")
        o("    }")
        o("  }")
        if not want_surface:
            o("  return best;")
        o("}")
