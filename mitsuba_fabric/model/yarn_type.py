"""Plain-data description of a yarn type (fibres -> plies -> yarn, optional metallic cover) and the
surface-component codes every port shares. The geometry built from it is in
:mod:`mitsuba_fabric.field.yarn`, whose docstring describes the construction.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

# surface components (the ``component`` AOV): off yarns / native shape, fibre, metal cover
COMPONENT_NONE = 0
COMPONENT_FIBRE = 1
COMPONENT_COVER = 2


def ring_child_radius(radius: float, count: int) -> float:
    """Radius of ``count`` equal circles packed on a ring inside a circle of ``radius``, each touching
    its two neighbours and the enclosing circle."""
    if count == 1:
        return radius
    s = math.sin(math.pi / count)
    return radius * s / (1.0 + s)


@dataclass(frozen=True)
class YarnType:
    """Plain-data description of one yarn type (all lengths in mm, twists in turns/mm)."""

    name: str
    radius_width: float                # R1: half-width in the cloth plane
    radius_height: float               # R2: half-height perpendicular to the cloth
    plies: int = 1
    ply_twist: float = 0.0             # S > 0, Z < 0
    ply_radius: float = 0.0            # 0: derived (plies touching on a ring)
    fibres: int = 1                    # per ply
    fibre_twist: float = 0.0
    fibre_radius: float = 0.0          # 0: derived (fibres touching on a ring)
    cover_bandwidth: float = 0.0       # [0, 1]
    cover_twist: float = 0.0
    cover_thickness: float = 0.0       # 0: derived (R1 / 8) when a cover exists
    bsdf: int = 0                      # index into the fabric's BSDF list
    cover_bsdf: int = 0

    # ---- derived geometry ---------------------------------------------------------------
    @property
    def has_plies(self) -> bool:
        return self.plies > 1

    @property
    def has_cover(self) -> bool:
        return self.cover_bandwidth > 0.0

    @property
    def ply_r(self) -> float:
        if not self.has_plies:
            return self.radius_width
        return self.ply_radius or ring_child_radius(self.radius_width, self.plies)

    @property
    def fibre_r(self) -> float:
        return self.fibre_radius or ring_child_radius(self.ply_r, self.fibres)

    @property
    def cover_t(self) -> float:
        if not self.has_cover:
            return 0.0
        return self.cover_thickness or self.radius_width / 8.0

    @property
    def outer_radius(self) -> float:
        """Radius of the circular frame's bounding cylinder (core + cover)."""
        return self.radius_width + self.cover_t

    @property
    def half_width(self) -> float:
        """Extent across the yarn in the cloth plane (mm)."""
        return self.outer_radius

    @property
    def half_height(self) -> float:
        """Extent perpendicular to the cloth (mm), after compression."""
        return self.outer_radius * self.radius_height / self.radius_width

    def to_dict(self) -> dict:
        return asdict(self)
