"""Plain-data description of a fabric: warp and weft layers of yarn types interlaced by a weave
matrix, optional technique data (a :class:`~mitsuba_fabric.model.pattern.FabricPattern`), and the
centre-line levels derived from them. The frame and conventions are described in
:mod:`mitsuba_fabric.field.fabric`, which evaluates the distance field of a description.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .clip import ClipPlane
from .pattern import STATE_BACK, STATE_FACE, STATE_TIE_BACK, STATE_TIE_FACE, FabricPattern
from .yarn_type import YarnType


@dataclass(frozen=True)
class Layer:
    """One yarn layer (warp or weft)."""

    count: int                    # number of yarns
    spacing: float                # mm between neighbouring yarn centres
    yarns: tuple[int, ...]        # repeating sequence of yarn-type indices (warping plan / weft order)
    offset: float = 0.0           # z offset of the layer's mid-plane (mm); the gap splits symmetrically
    visible: bool = True
    crimp: float | None = None    # crimp amplitude of this layer (mm); None: the fabric's ``crimp``
    compression: float = 0.0      # [0, 1): flattening at interlacing points
    z_offset: float = 0.0         # rigid z displacement of the whole layer (mm, exploded views)


# fraction of a weft's half-width over which a binding end stays level at a pick, and the most of a
# knot spacing that may take on each side (what is left is where it changes height)
BINDING_TRANSITION_FLAT = 0.8
BINDING_MAX_FLAT = 0.4


@dataclass(frozen=True, eq=False)
class BindingWarp:
    """A lampas's binding warp: a second warp, one end per ``ratio`` main ends, that interlaces
    with the supplementary (pattern) wefts only. Binding end ``b`` runs along +y half way between
    main ends ``b * ratio + offset`` and ``+ 1`` (see
    :func:`mitsuba_fabric.model.weave.binding_ends`); it passes over the pattern wefts of pick row
    ``i`` where ``weave[i mod p, b mod e] = 1`` and under them elsewhere, and over or under each
    ground pick on the side its neighbouring pattern picks put it (it does not weave the ground).
    Needs the pattern wefts on their own picks (``zones.pick_position = "between"``)."""

    ratio: int                    # main ends per binding end (>= 2)
    offset: int                   # first binding end after main end ``offset`` (0 <= offset < ratio)
    yarns: tuple[int, ...]        # repeating sequence of yarn-type indices
    weave: np.ndarray             # binding weave unit (picks x binding ends), 1 = binding end over
    visible: bool = True
    z_offset: float = 0.0         # rigid z displacement (mm, exploded views)

    def left_ends(self, n_ends: int) -> np.ndarray:
        from .weave.techniques import binding_ends
        return binding_ends(n_ends, self.ratio, self.offset)

    def count(self, n_ends: int) -> int:
        return len(self.left_ends(n_ends))

    def to_dict(self) -> dict:
        return {"ratio": self.ratio, "offset": self.offset, "yarns": list(self.yarns), "weave": self.weave.tolist(),
                "visible": self.visible, "z_offset": self.z_offset}


@dataclass(frozen=True)
class Levels:
    """Centre-line heights (mm, before ``z_offset``) of the technique geometry."""

    warp_over: float
    warp_under: float
    weft_over: float
    weft_under: float
    top: float                    # top of the ground (highest yarn surface)
    bottom: float
    zone_half_height: float
    zone_face: float              # a supplementary weft on the face lies on the ground
    zone_tie_face: float          # ... at a tie: pressed onto the ground weft, under the tying main end
    warp_tie_face: float          # the tying main end over it
    zone_back: tuple[float, ...]  # per slot, under the ground
    warp_tie_back: float          # the tying main end under every back slot
    warp_half_width: float = 0.0  # widest warp yarn (own pick position: where wefts pass the ends)
    zone_clearance: float = 0.0   # own pick position: centre-line distance of a weft from an end
    weft_half_height: float = 0.0     # binding warp: it passes this far plus its own half-height from
    binding_half_height: float = 0.0  # a ground weft's centre line (zone_half_height for a pattern weft)
    binding_flat: float = 0.0         # binding warp: level over this fraction of a knot spacing each side


@dataclass(frozen=True, eq=False)
class FabricDescription:
    """Everything needed to evaluate a fabric: plain parameters, a weave matrix and optional
    technique data (``pattern``)."""

    yarn_types: tuple[YarnType, ...]
    warp: Layer
    weft: Layer
    weave: np.ndarray = field(default_factory=lambda: np.array([[1, 0], [0, 1]], np.uint8))
    crimp: float = 0.0            # crimp amplitude (mm): centre-line offset from the layer plane
    pattern: FabricPattern | None = None
    clip: ClipPlane | None = None  # section view: the part beyond this plane is removed
    binding: BindingWarp | None = None  # lampas: the separate binding warp

    @property
    def size(self) -> tuple[float, float]:
        return self.warp.count * self.warp.spacing, self.weft.count * self.weft.spacing

    def layer_types(self, layer: Layer) -> list[YarnType]:
        return [self.yarn_types[t] for t in sorted(set(layer.yarns))]

    def layer_crimp(self, layer: Layer) -> float:
        return self.crimp if layer.crimp is None else layer.crimp

    def binding_types(self) -> list[YarnType]:
        if self.binding is None:
            return []
        return [self.yarn_types[t] for t in sorted(set(self.binding.yarns))]

    def binding_heights(self) -> tuple[float, float]:
        """Lowest and highest centre-line height of the binding warp (before z_offset): over the
        highest face weft, under the lowest back weft or the ground weft."""
        lv = self.levels()
        hb, hf, hz = lv.binding_half_height, lv.weft_half_height, lv.zone_half_height
        hi = max(lv.zone_face + hz + hb, lv.weft_over + hf + hb)
        lo = min(lv.zone_back[-1] - hz - hb if lv.zone_back else lv.bottom, lv.weft_under - hf - hb)
        return lo, hi

    @property
    def binding_index_offset(self) -> int:
        """yarn_index of binding end 0: after the ground and every zone's picks."""
        n_zones = len(self.pattern.zones) if self.pattern is not None else 0
        return self.warp.count + self.weft.count * (1 + n_zones)

    def zone_types(self) -> list[YarnType]:
        if self.pattern is None:
            return []
        return [self.yarn_types[t] for t in sorted({z.type_id for z in self.pattern.zones})]

    def levels(self) -> Levels:
        hw = max(t.half_height for t in self.layer_types(self.warp))
        hf = max(t.half_height for t in self.layer_types(self.weft))
        cw, cf = self.layer_crimp(self.warp), self.layer_crimp(self.weft)
        wo, wu = self.warp.offset + cw, self.warp.offset - cw
        fo, fu = self.weft.offset + cf, self.weft.offset - cf
        top = max(wo + hw, fo + hf)
        bottom = min(wu - hw, fu - hf)
        zt = self.zone_types()
        hz = max((t.half_height for t in zt), default=0.0)
        n_slots = len(self.pattern.slots) if self.pattern is not None else 0
        back = tuple(bottom - (2 * s + 1) * hz for s in range(n_slots))
        if self.own_pick_position:
            # supplementary picks between the ground picks, placed against the warp end they cross
            # (see mitsuba_fabric.field.fabric): the binding ends keep the ground's heights; these
            # are the extremes
            stack = 2 * (n_slots - 1) * hz
            back = tuple(wu - hw - (2 * s + 1) * hz for s in range(n_slots))
            half_width = max(t.half_width for t in self.layer_types(self.warp))
            hb = flat = 0.0
            if self.binding is not None:
                hb = max(t.half_height for t in self.binding_types())
                # the binding end stays level over the middle of each pick's weft (TRANSITION_FLAT of
                # the widest weft's half-width) and changes height in the gaps between picks
                widest = max(t.half_width for t in self.layer_types(self.weft) + zt)
                flat = min(BINDING_MAX_FLAT, BINDING_TRANSITION_FLAT * widest * (n_slots + 1) / self.weft.spacing)
            return Levels(wo, wu, fo, fu, top, bottom, hz, wo + hw + hz + stack, wo - hw - hz, wo, back, wu,
                          half_width, hw + hz, hf, hb, flat)
        zone_tie = fu + hf + hz
        return Levels(wo, wu, fo, fu, top, bottom, hz, top + hz, zone_tie, zone_tie + hz + hw, back,
                      (back[-1] if back else bottom) - hz - hw)

    @property
    def own_pick_position(self) -> bool:
        """Supplementary wefts on their own pick positions between their row's ground pick and the
        next: slot s of S at ``(s + 1) / (S + 1)`` of the pick spacing (``zones.pick_position =
        "between"``)."""
        return self.pattern is not None and self.pattern.options.get("pick_position") == "between"

    def zone_height(self, slot: int, state: int) -> float:
        lv = self.levels()
        return {STATE_FACE: lv.zone_face, STATE_TIE_FACE: lv.zone_tie_face,
                STATE_BACK: lv.zone_back[slot], STATE_TIE_BACK: lv.zone_back[slot]}[state]

    def warp_heights(self) -> list[float]:
        """Centre-line heights the warp can take at a crossing (before z_offset)."""
        lv = self.levels()
        h = [lv.warp_over, lv.warp_under]
        if self.pattern is not None and self.pattern.face_ties:
            h.append(lv.warp_tie_face)
        if self.pattern is not None and self.pattern.back_ties:
            h.append(lv.warp_tie_back)
        return h

    def half_extents(self) -> tuple[float, float, float]:
        """Half extents of the fabric's bounding box (mm), yarn ends and crimp included."""
        X, Y = self.size
        lv = self.levels()
        hw = max(t.half_height for t in self.layer_types(self.warp))
        hf = max(t.half_height for t in self.layer_types(self.weft))
        zs = [max(self.warp_heights()) + hw + self.warp.z_offset, min(self.warp_heights()) - hw + self.warp.z_offset,
              lv.weft_over + hf + self.weft.z_offset, lv.weft_under - hf + self.weft.z_offset]
        if self.pattern is not None and self.pattern.slots:
            zo, hz = self.pattern.z_offset, lv.zone_half_height
            zs += [lv.zone_face + hz + zo, lv.zone_back[-1] - hz + zo]
        if self.binding is not None:
            lo, hi = self.binding_heights()
            zs += [hi + max(t.half_height for t in self.binding_types()) + self.binding.z_offset,
                   lo - max(t.half_height for t in self.binding_types()) + self.binding.z_offset]
        if self.own_pick_position:
            Y += self.weft.spacing                   # the last supplementary pick lies on the edge
        return 0.5 * X, 0.5 * Y, max(abs(z) for z in zs)

    def to_dict(self) -> dict:
        """JSON-friendly plain data (for ports and metadata): everything the field evaluates,
        including the packed pattern textures."""
        def layer(lay):
            return lay.__dict__ | {"yarns": list(lay.yarns), "crimp": self.layer_crimp(lay)}
        return {
            "yarn_types": [t.to_dict() for t in self.yarn_types],
            "warp": layer(self.warp),
            "weft": layer(self.weft),
            "weave": self.weave.tolist(),
            "crimp": self.crimp,
            "levels": self.levels().__dict__ | {"zone_back": list(self.levels().zone_back)},
            "pattern": None if self.pattern is None else self.pattern.to_dict(),
            "clip": None if self.clip is None else self.clip.to_dict(),
            "binding": None if self.binding is None else self.binding.to_dict(),
            "yarn_index": "warp j -> j; weft i -> n_ends + i; zone k pick i -> n_ends + n_picks * (1 + k) + i; "
                          "binding end b -> n_ends + n_picks * (1 + n_zones) + b",
        }
