"""Clip plane of a fabric (section views): plain data and its scene parameters.

A clip plane keeps the half-space ``dot(p - point, normal) <= 0`` of the fabric frame (mm) and
removes the side the normal points to, so that the yarns it cuts show their cut faces.

Scene parameters (one of):

* ``section`` = ``"x=c"``, ``"x<=c"``, ``"x>=c"`` (also ``y``, ``z``): keep the part of the fabric
  on that side of the plane ``x = c``; ``"x=c"`` is ``"x<=c"`` (the cut face looks towards +x).
  A cut ``y = c`` through a pick centre ``y_i`` shows that pick along its length with the ends
  it crosses in section; ``x = c`` through an end shows the end and the picks in section.
* ``clip.point`` and ``clip.normal``: any plane, as ``<point>`` / ``<vector>`` or strings
  ``"a, b, c"``; the normal (non-zero, normalised here) points to the removed side.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

from .errors import FabricError

CLIP_KEYS = ("clip.normal", "clip.point")
SECTION_SYNTAX = "'x=c', 'x<=c', 'x>=c' (or y, z) with c in mm"


@dataclass(frozen=True)
class ClipPlane:
    """Keep ``dot(p - point, normal) <= 0``; ``normal`` is a unit vector."""

    point: tuple[float, float, float]
    normal: tuple[float, float, float]

    def signed(self, x, y, z):
        """Signed distance to the plane (positive on the removed side); works on numbers, numpy and
        Dr.Jit arrays alike (exact, Lipschitz 1)."""
        (px, py, pz), (nx, ny, nz) = self.point, self.normal
        return (x - px) * nx + (y - py) * ny + (z - pz) * nz

    def to_dict(self) -> dict:
        return {"point": list(self.point), "normal": list(self.normal),
                "keeps": "dot(p - point, normal) <= 0"}


def parse_section(value) -> ClipPlane:
    if not isinstance(value, str):
        raise FabricError(f"fabric: 'section' must be a string, {SECTION_SYNTAX}; got {value!r}")
    m = re.fullmatch(r"\s*([xyz])\s*(<=|>=|=)\s*([-+0-9.eE]+)\s*", value)
    c = None
    if m:
        try:
            c = float(m.group(3))
        except ValueError:
            c = None
    if c is None or not math.isfinite(c):
        raise FabricError(f"fabric: 'section' = {value!r}; allowed {SECTION_SYNTAX}")
    axis = "xyz".index(m.group(1))
    sign = -1.0 if m.group(2) == ">=" else 1.0
    point, normal = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
    point[axis], normal[axis] = c, sign
    return ClipPlane(tuple(point), tuple(normal))


def _vector(value, key) -> tuple[float, float, float]:
    if isinstance(value, str):
        parts = [s for s in re.split(r"[\s,]+", value.strip()) if s]
        try:
            v = [float(s) for s in parts]
        except ValueError:
            v = []
    else:
        try:
            v = [float(value[i]) for i in range(3)]
        except (TypeError, IndexError, ValueError):
            v = []
    if len(v) != 3 or not all(math.isfinite(a) for a in v):
        raise FabricError(f"fabric: '{key}' must be three finite numbers (mm), e.g. \"0, 0.2, 0\"; got {value!r}")
    return (v[0], v[1], v[2])


def parse_clip(props, keys) -> ClipPlane | None:
    """``section`` or ``clip.point`` + ``clip.normal`` -> ClipPlane, or None when absent."""
    clip_keys = [k for k in keys if k.startswith("clip.")]
    for k in clip_keys:
        if k not in CLIP_KEYS:
            raise FabricError(f"fabric: unknown parameter '{k}'; allowed clip.{{normal, point}}")
    if "section" in keys and clip_keys:
        raise FabricError("fabric: give 'section' or 'clip.point' + 'clip.normal', not both")
    if "section" in keys:
        return parse_section(props["section"])
    if not clip_keys:
        return None
    if len(clip_keys) != 2:
        missing = "clip.normal" if "clip.point" in clip_keys else "clip.point"
        raise FabricError(f"fabric: '{clip_keys[0]}' needs '{missing}' (the clip plane is a point and a normal)")
    point = _vector(props["clip.point"], "clip.point")
    n = _vector(props["clip.normal"], "clip.normal")
    norm = math.sqrt(sum(a * a for a in n))
    if norm < 1e-12:
        raise FabricError("fabric: 'clip.normal' must be non-zero (it points to the removed side)")
    return ClipPlane(point, tuple(a / norm for a in n))
