"""A fabric for the real-time port: the GLSL of its field, traced segment and hit description,
recorded from the same model code the Mitsuba side runs (:mod:`mitsuba_fabric.field.fabric`,
:mod:`mitsuba_fabric.tracing.segment`) with the GLSL back-end (:mod:`mitsuba_fabric.field.glsl`).

The code holds the fabric's structure only; every value is a slot of the fabric's parameter
textures (``u_{p}_params``, float, and ``u_{p}_uparams``, integer), and the weave units and
pattern grids are tables (``u_{p}_tabN``), so an edit uploads numbers and compiles nothing.
Entry points (``p`` the fabric's prefix, every argument a scalar, the results ``out``):

* ``{p}_trace(o, d, t0, t1, cone, run, locate -> hit, t, steps, exhausted, cell, o_cell)``:
  :meth:`~mitsuba_fabric.tracing.segment.Segment.trace` of a fabric-frame ray;
* ``{p}_describe(p_stop, cell, run -> moved, q, comp, index, type, tangent, gradient)``:
  :meth:`~mitsuba_fabric.tracing.segment.Segment.describe`;
* ``{p}_dist(p -> d)`` and ``{p}_surface(p -> d, comp, index, type, tangent)``: the field at a
  fabric-frame point, and ``{p}_along(p, d, cell -> bound)``: the bound a ray along ``d`` marches
  by, at a point relative to ``cell`` (probes and tests).

Port defects (for the oracle's tests only) are switched on by name in :data:`DEFECTS`: each
changes the generated code or the uploaded data the way a plausible porting bug would.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..field import glsl
from ..field.backend import GlslBackend
from ..field.fabric import FabricField
from ..field.ops import Vec3
from ..model.pattern import PackedGrid
from ..tracing.segment import Segment, segment_values

#: Planted port defects, each a bug a GLSL port could plausibly have.
DEFECTS = {
    "twist_sign": "every twist rate (ply, fibre, cover) has the opposite sign",
    "radii_swapped": "R1 and R2 (radius_width / radius_height) swapped in the section map",
    "no_cover": "the metallic cover strip is not generated",
    "weave_shift": "the weave is read one end (warp yarn) off",
    "mask_flipped": "pattern grids uploaded top row first (image order instead of pick 0 first)",
    "footprint_not_divided": "the footprint cone is not divided by the field's Lipschitz factor",
    "srgb_twice": "the shader writes sRGB-encoded colour into the linear output",
    "exposure_5": "the output radiance 5 % too bright (a wrong light unit or exposure)",
    "cast_red_5": "the red channel 5 % too bright (a colour cast)",
    "highlights_clipped": "the output radiance clipped at 1 (an LDR clamp before a linear output)",
    "no_specular": "the specular (microfacet) lobes left out",
    "no_fresnel": "every Fresnel factor taken as 1",
    "area_as_point": "an area light drawn as one point light at its centre (hard shadows, a point highlight)",
    "ambient_cosine": "ambient occlusion from cosine rays only, the same for every lobe (a glossy lobe occluded like a diffuse one)",
    "no_bounce": "no indirect light on scenes whose paths bounce (direct and ambient light only)",
}


def check_defects(defects) -> set:
    unknown = set(defects) - set(DEFECTS)
    if unknown:
        raise ValueError(f"unknown port defect(s) {sorted(unknown)}; known: {', '.join(DEFECTS)}")
    return set(defects)


@dataclass
class Texture:
    """A texture to upload: a table of the generated code, (rows, width) texels of ``kind``."""

    name: str
    data: np.ndarray
    kind: str                 # float, uint or int
    count: int = 0            # entries in use (the uniform ``{name}_n``); 0: every texel

    @property
    def entries(self) -> int:
        return self.count or int(self.data.size)

    @property
    def shape(self):
        return self.data.shape


@dataclass
class FabricCode:
    """The generated GLSL of one fabric and what it reads."""

    prefix: str
    source: str
    textures: list = field(default_factory=list)
    values: dict = field(default_factory=dict)          # the segment's host numbers (eps, grad_h, ...)
    half_extents: tuple = (0.0, 0.0, 0.0)
    parameter_slots: dict = field(default_factory=dict)  # parameter name -> [slots] (float texture)


def fabric_code(inst, prefix: str, hit_threshold: float, max_steps: int, relaxation: float,
                defects=()) -> FabricCode:
    """Record the GLSL of fabric instance ``inst`` (a registered fabric: its description and box)."""
    defects = check_defects(defects)
    rec = glsl.Recorder(prefix)
    with rec:
        ff = FabricField(inst.desc, GlslBackend(rec))
        values = segment_values(ff, inst.box_half_extents, hit_threshold, warn=False)
        seg = Segment(ff, values | {"max_steps": max_steps, "relaxation": relaxation})

        def trace(ox, oy, oz, dx, dy, dz, t0, t1, cone, run, locate):
            hit, t, steps, exhausted, cell, o_cell = seg.trace(Vec3(ox, oy, oz), Vec3(dx, dy, dz), t0, t1, cone,
                                                               run, locate)
            return hit, t, steps, exhausted, cell[0], cell[1], o_cell.x, o_cell.y, o_cell.z

        def describe(px, py, pz, cx, cy, run):
            moved, q, comp, index, type_id, tan, g = seg.describe(Vec3(px, py, pz), (cx, cy), run)
            return (moved.x, moved.y, moved.z, q.x, q.y, q.z, comp, index, type_id, tan.x, tan.y, tan.z,
                    g.x, g.y, g.z)

        def dist(x, y, z):
            return ff.distance(Vec3(x, y, z))

        def along(x, y, z, dx, dy, dz, cx, cy):
            return ff.distance(Vec3(x, y, z), Vec3(dx, dy, dz), (cx, cy))

        def surface(x, y, z):
            d, comp, index, type_id, tan = ff.surface(Vec3(x, y, z))
            return d, comp, index, type_id, tan.x, tan.y, tan.z

        F, B, I = "float", "bool", "int"
        rec.define(f"{prefix}_trace", trace, [F] * 9 + [B, B])
        rec.define(f"{prefix}_describe", describe, [F] * 3 + [I, I, B])
        rec.define(f"{prefix}_dist", dist, [F] * 3)
        rec.define(f"{prefix}_along", along, [F] * 6 + [I, I])
        rec.define(f"{prefix}_surface", surface, [F] * 3)
    _plant(rec, defects)
    pf, pu = rec.parameter_tables()
    textures = [Texture(t.name, t.texture(), t.kind, t.size) for t in [pf, pu] + rec.tables]
    slots: dict = {}
    for i, name in enumerate(rec.param_names):
        slots.setdefault(name, []).append(i)
    return FabricCode(prefix, rec.source(), textures, values, tuple(inst.box_half_extents), slots)


def _plant(rec: glsl.Recorder, defects: set) -> None:
    """Apply the data defects to the recorded parameters and tables (in place)."""
    if "twist_sign" in defects:
        for i, name in enumerate(rec.param_names):
            if name in ("p_rate", "f_rate", "c_rate"):
                rec.params[i] = -rec.params[i]
        # a flipped twist sign flips the accumulated phase too (the port negates the rate)
        for i, name in enumerate(rec.uparam_names):
            if name.startswith("ph_"):
                rec.uparams[i] = (-rec.uparams[i]) % (1 << 32)
    if "radii_swapped" in defects:
        for i, name in enumerate(rec.param_names):
            if name == "k":
                rec.params[i] = 1.0 / rec.params[i]
    if "no_cover" in defects:
        for i, name in enumerate(rec.param_names):
            if name == "c_on":
                rec.params[i] = 0.0
    for t in rec.tables:
        if "weave_shift" in defects and t.name_hint == "weave":
            p, e = t.shape_hint
            t.data = np.roll(t.data.reshape(p, e), 1, axis=1).ravel()
        if "mask_flipped" in defects and t.name_hint == "grid":
            H, W, bits = t.shape_hint
            codes = PackedGrid((H, W), bits, t.data.astype(np.uint32)).unpack()[::-1]
            t.data = PackedGrid.pack(codes, bits).words
