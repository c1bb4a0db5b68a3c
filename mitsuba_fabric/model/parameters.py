"""The fabric's editable numbers: one table of every numeric parameter a ``<shape type="fabric">``
takes (key, kind, allowed range, unit, what it is), read by the Mitsuba parameter interface
(``mi.traverse``: :mod:`mitsuba_fabric.plugins.fabric_params`) and by the real-time viewer's
controls. The XML parser (:mod:`.params`) checks the same ranges (a test holds the two together).

Keys are those of the scene XML: ``warp.count``, ``crimp``, ``<y>.ply_twist`` for each yarn type
``y``, ... Every value here is data of the renderer's kernels: changing one compiles nothing,
except where it switches a feature on or off (a cover's bandwidth from or to 0, plies from or to
1, a layer's compression from or to 0), which is structure.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .params import MAX_YARNS_PER_LAYER


@dataclass(frozen=True)
class Parameter:
    """One numeric parameter: ``key`` (``<y>`` stands for a yarn type's name), ``kind`` (int or
    float), the closed range [lo, hi] (None: unbounded; ``lo_open`` / ``hi_open``: the end is
    excluded), its unit and meaning, and the group the viewer shows it in."""

    key: str
    kind: type
    lo: float | None
    hi: float | None
    unit: str
    doc: str
    group: str
    lo_open: bool = False
    hi_open: bool = False

    def allows(self, v) -> bool:
        if not math.isfinite(v):
            return False
        if self.lo is not None and (v < self.lo or (self.lo_open and v == self.lo)):
            return False
        return not (self.hi is not None and (v > self.hi or (self.hi_open and v == self.hi)))


def _p(key, kind, lo, hi, unit, doc, group, **kw) -> Parameter:
    return Parameter(key, kind, lo, hi, unit, doc, group, **kw)


#: The fabric's own and its layers' numbers.
FABRIC = (
    _p("warp.count", int, 1, MAX_YARNS_PER_LAYER, "", "warp ends", "warp"),
    _p("warp.spacing", float, 0.0, None, "mm", "distance between neighbouring ends", "warp", lo_open=True),
    _p("warp.crimp", float, 0.0, None, "mm", "crimp amplitude of the warp", "warp"),
    _p("warp.compression", float, 0.0, 1.0, "", "flattening of the warp at interlacings", "warp", hi_open=True),
    _p("warp.z_offset", float, None, None, "mm", "rigid z displacement of the warp", "warp"),
    _p("weft.count", int, 1, MAX_YARNS_PER_LAYER, "", "weft picks", "weft"),
    _p("weft.spacing", float, 0.0, None, "mm", "distance between neighbouring picks", "weft", lo_open=True),
    _p("weft.crimp", float, 0.0, None, "mm", "crimp amplitude of the weft", "weft"),
    _p("weft.compression", float, 0.0, 1.0, "", "flattening of the weft at interlacings", "weft", hi_open=True),
    _p("weft.z_offset", float, None, None, "mm", "rigid z displacement of the weft", "weft"),
    _p("crimp", float, 0.0, None, "mm", "crimp amplitude of both layers (where a layer gives none)", "fabric"),
    _p("gap", float, 0.0, None, "mm", "extra separation between warp and weft layers", "fabric"),
    _p("zones.z_offset", float, None, None, "mm", "rigid z displacement of the supplementary wefts", "zones"),
    _p("binding.ratio", int, 2, 64, "", "main ends per binding end", "binding"),
    _p("binding.offset", int, 0, 63, "", "first binding end after this main end (< ratio)", "binding"),
    _p("binding.z_offset", float, None, None, "mm", "rigid z displacement of the binding warp", "binding"),
)

#: Each yarn type's numbers (``<y>.key``).
YARN = (
    _p("radius_width", float, 0.0, None, "mm", "R1: half-width in the cloth plane", "yarn", lo_open=True),
    _p("radius_height", float, 0.0, None, "mm", "R2: half-height perpendicular to the cloth", "yarn", lo_open=True),
    _p("plies", int, 1, 64, "", "plies twisted into the yarn", "yarn"),
    _p("ply_twist", float, -1e4, 1e4, "turns/mm", "ply twist (S > 0); needs plies >= 2", "yarn"),
    _p("ply_radius", float, 0.0, None, "mm", "radius of each ply, <= R1 (0 in a description: the touching ring)",
       "yarn", lo_open=True),
    _p("fibres", int, 1, 1024, "", "fibres per ply", "yarn"),
    _p("fibre_twist", float, -1e4, 1e4, "turns/mm", "fibre twist (S > 0)", "yarn"),
    _p("fibre_radius", float, 0.0, None, "mm", "radius of each fibre, <= the ply's (0 in a description: the "
       "touching ring)", "yarn", lo_open=True),
    _p("cover_bandwidth", float, 0.0, 1.0, "", "share of the surface the metal strip covers", "yarn"),
    _p("cover_twist", float, -1e4, 1e4, "turns/mm", "winding of the strip (S > 0)", "yarn"),
    _p("cover_thickness", float, 0.0, None, "mm", "strip thickness, <= R1 (0 in a description: R1 / 8)", "yarn",
       lo_open=True),
)

#: YarnType field of each yarn key (the description's names).
YARN_FIELDS = {"radius_width": "radius_width", "radius_height": "radius_height", "plies": "plies",
               "ply_twist": "ply_twist", "ply_radius": "ply_radius", "fibres": "fibres",
               "fibre_twist": "fibre_twist", "fibre_radius": "fibre_radius",
               "cover_bandwidth": "cover_bandwidth", "cover_twist": "cover_twist",
               "cover_thickness": "cover_thickness"}


def yarn_parameter(name: str) -> Parameter:
    return next(p for p in YARN if p.key == name)


def fabric_parameter(key: str) -> Parameter:
    return next(p for p in FABRIC if p.key == key)
