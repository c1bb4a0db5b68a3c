"""Yarn model: fibres -> plies -> yarn, with an optional flat metallic cover (gilt strip).

Geometry (millimetres) is defined in the yarn's *circular frame* ``c = (x, y, z)``: z along the yarn,
x across it in the cloth plane, y perpendicular to the cloth, *before* compression. The yarn
section is a circle of radius R1 (``radius_width``); the caller maps the fabric point into this
frame by scaling the perpendicular axis by R1/R2, so the final section is an ellipse R1 x R2.

Construction (the model of the real-time viewers, evaluated exactly or as a stated bound):

* ``plies`` ply cylinders of radius ``r_p`` on a circle of radius ``R1 - r_p`` (polar repetition),
  twisted about the yarn axis by ``ply_twist`` turns/mm. With ``plies == 1`` the ply *is* the
  yarn and this level is not generated at all.
* inside each ply, ``fibres`` fibre cylinders of radius ``r_f`` on a circle of radius ``r_p - r_f``,
  twisted about the ply axis by ``fibre_twist`` turns/mm. One fibre = a solid ply.
* twist sign: S > 0, Z < 0 (an S-twisted yarn is a left-handed helix).
* metallic cover: a "spring" -- a capsule twisted about a far axis, which in the limit of a far
  axis is a wedge of half-angle ``bandwidth * pi`` twisted at ``cover_twist`` turns/mm -- intersected
  with an onion (hollow cylinder) of thickness ``cover_thickness`` lying on the core (centre radius
  ``R1 + t/2``). The result is a flat helical strip covering the fraction ``bandwidth`` of the
  surface (1 = a closed metal tube hiding the core; 0 = no cover, no code generated).

Distances returned here are valid lower bounds in the circular frame; their Lipschitz factors are
accounted for inside, so only the caller's own maps (compression, crimp shear) remain to divide by.
"""
from __future__ import annotations

import math

import drjit as dr

from ..model.yarn_type import COMPONENT_COVER, COMPONENT_FIBRE, YarnType
from . import sdf as op

# How far outside a twisted group's bounding cylinder the detailed field is still evaluated (as a
# fraction of the cylinder radius). Beyond it the exact bounding distance is returned instead, which
# keeps the twist's Lipschitz factor finite.
BOUND_MARGIN = 0.25


def twist_rate(turns_per_mm: float) -> float:
    """Signed rotation rate (rad/mm) for :func:`op.op_twist` from a textile twist (S > 0, Z < 0).
    ``op_twist`` with a positive rate makes a right-handed (Z) helix, hence the minus sign."""
    return -2.0 * math.pi * turns_per_mm


# --------------------------------------------------------------------------------------------
# Field evaluation


def _push_tangent(px, py, pz, rate, angle, tx, ty, tz, phase=None):
    """Push a tangent (tx, ty, tz) from a child frame out through a polar-sector rotation by
    ``angle`` and a twist of ``rate``, at the parent point p. Parent from child:
    p_xy = Rot(rate z) (Rot(angle) q_xy + orbit), so along a curve
    v_xy = Rot(rate z + angle) v'_xy + rate v_z perp(p_xy). ``phase``: the twist angle already
    accumulated before z = 0 (see :class:`YarnField`)."""
    total = angle + rate * pz if rate != 0.0 else angle
    if phase is not None and rate != 0.0:
        total = total + phase
    vx, vy = op.rotate2(tx, ty, total)
    if rate != 0.0:
        vx = vx - rate * tz * py
        vy = vy + rate * tz * px
    return vx, vy, tz


class _Level:
    """One twisted ring of identical children (plies in a yarn, or fibres in a ply)."""

    def __init__(self, count, radius, child_radius, turns_per_mm):
        self.count = count
        self.radius = radius
        self.child_radius = child_radius
        self.orbit = radius - child_radius if count > 1 else 0.0
        self.turns = turns_per_mm
        self.rate = twist_rate(turns_per_mm)
        self.lipschitz = op.twist_lipschitz(self.rate, radius * (1.0 + BOUND_MARGIN))

    def untwist(self, x, y, z, phase=None):
        if self.rate == 0.0:
            return x, y
        angle = self.rate * z if phase is None else self.rate * z + phase
        return op.rotate2(x, y, -angle)

    def child(self, x, y, index):
        """Point in the frame of child ``index`` (centre at the origin)."""
        if self.count == 1:
            return x, y
        cx, cy = op.rotate2(x, y, -index * (2.0 * math.pi / self.count))
        return cx - self.orbit, cy

    def nearest(self, x, y):
        if self.count == 1:
            return 0.0
        return dr.round(dr.atan2(y, x) * (self.count / (2.0 * math.pi)))

    def second(self, x, y, index):
        sector = 2.0 * math.pi / self.count
        return index + dr.select(dr.atan2(y, x) >= index * sector, 1.0, -1.0)

    def rest_bound(self, x, y, index):
        """Lower bound on the distance to every child other than ``index`` and :meth:`second`:
        their centres are at least one sector away in angle, and the distance to a centre on the
        orbit grows with the angle between them."""
        r = dr.sqrt(dr.square(x) + dr.square(y))
        dtheta = min(2.0 * math.pi / self.count, math.pi)
        # distance from the point to a centre at angle offset dtheta (law of cosines), minimised
        chord = dr.sqrt(dr.maximum(r * r + self.orbit ** 2 - 2.0 * r * self.orbit * math.cos(dtheta), 0.0))
        return chord - self.child_radius


def _bounded(ring_distance, detail, lipschitz, margin):
    """Combine an exact bounding distance with a detailed field valid (after dividing by its
    Lipschitz factor) only within ``margin`` of the bounding surface. Both pieces are lower bounds,
    so the switch may jump but never overestimates; no max() with the bound is taken because its
    kink where the two touch would tilt normals computed by finite differences."""
    return dr.select(ring_distance > margin, ring_distance, detail / lipschitz)


class YarnField:
    """Distance field of one :class:`YarnType` in its circular frame; code generated per type so
    that absent features (plies, twist, cover) are not in the kernel.

    Precision: :meth:`distance` and :meth:`surface` take an optional ``ref``, a callable
    ``turns_per_mm -> angle`` returning the twist angle ``-2 pi turns z_ref`` (reduced mod 2 pi)
    accumulated up to a reference point z_ref on the yarn axis; ``z`` is then measured from that
    point. Callers far from the yarn's origin (a big fabric) pass a cell-local z and an exactly
    reduced phase, so that no large angle is formed in float32. Without ``ref`` the angles are
    ``rate * z`` (no extra code)."""

    def __init__(self, yarn: YarnType):
        self.yarn = yarn
        self.R = yarn.radius_width
        self.plies = _Level(yarn.plies, self.R, yarn.ply_r, yarn.ply_twist) if yarn.has_plies else None
        self.fibres = _Level(yarn.fibres, yarn.ply_r, yarn.fibre_r, yarn.fibre_twist)
        if yarn.has_cover:
            self.cover_t = yarn.cover_t
            self.cover_rc = self.R + 0.5 * self.cover_t
            self.cover_rate = twist_rate(yarn.cover_twist)
            self.cover_half_angle = yarn.cover_bandwidth * math.pi
            self.cover_lipschitz = op.twist_lipschitz(self.cover_rate, (self.R + self.cover_t) * (1.0 + BOUND_MARGIN))

    @property
    def lipschitz(self) -> float:
        """Largest factor this field divides by (product over its twisted levels)."""
        core = 1.0
        if self.plies is not None and self.plies.rate != 0.0:
            core *= self.plies.lipschitz
        if self.fibres.rate != 0.0:
            core *= self.fibres.lipschitz
        cover = self.cover_lipschitz if self.yarn.has_cover and self.cover_half_angle < math.pi else 1.0
        return max(core, cover)

    # ---- core ---------------------------------------------------------------------------
    def phases(self, ref):
        """(ply, fibre, cover) twist phases for ``ref`` (None where absent or untwisted)."""
        if ref is None:
            return (None, None, None)
        ply = ref(self.plies.turns) if self.plies is not None and self.plies.rate != 0.0 else None
        fibre = ref(self.fibres.turns) if self.fibres.rate != 0.0 else None
        cover = ref(self.yarn.cover_twist) if self.yarn.has_cover and self.cover_rate != 0.0 else None
        return (ply, fibre, cover)

    def _ply(self, x, y, z, want_tangent, ph=None):
        """Fibres of one ply; (x, y) relative to the ply axis. Returns (d, tangent or None)."""
        lv = self.fibres
        ux, uy = lv.untwist(x, y, z, ph)
        i = lv.nearest(ux, uy)
        cx, cy = lv.child(ux, uy, i)
        d_detail = dr.sqrt(dr.square(cx) + dr.square(cy)) - lv.child_radius   # exact, untwisted
        if lv.rate != 0.0:
            ring = dr.sqrt(dr.square(x) + dr.square(y)) - lv.radius
            d = _bounded(ring, d_detail, lv.lipschitz, BOUND_MARGIN * lv.radius)
        else:
            d = d_detail
        tangent = None
        if want_tangent:
            tangent = _push_tangent(x, y, z, lv.rate, i * (2.0 * math.pi / lv.count), 0.0, 0.0, 1.0, ph)
        return d, tangent

    def core(self, x, y, z, want_tangent=False, phases=(None, None, None)):
        if self.plies is None:
            return self._ply(x, y, z, want_tangent, phases[1])
        lv = self.plies
        ph = phases[0]
        ux, uy = lv.untwist(x, y, z, ph)
        i0 = lv.nearest(ux, uy)
        i1 = lv.second(ux, uy, i0)
        ax, ay = lv.child(ux, uy, i0)
        bx, by = lv.child(ux, uy, i1)
        da, ta = self._ply(ax, ay, z, want_tangent, phases[1])
        db, tb = self._ply(bx, by, z, want_tangent, phases[1])
        take_b = db < da
        d_detail = dr.minimum(dr.minimum(da, db), lv.rest_bound(ux, uy, i0))
        ring = dr.sqrt(dr.square(x) + dr.square(y)) - lv.radius
        if lv.rate != 0.0:
            d = _bounded(ring, d_detail, lv.lipschitz, BOUND_MARGIN * lv.radius)
        else:
            d = d_detail
        tangent = None
        if want_tangent:
            idx = dr.select(take_b, i1, i0)
            t = [dr.select(take_b, b, a) for a, b in zip(ta, tb)]
            tangent = _push_tangent(x, y, z, lv.rate, idx * (2.0 * math.pi / lv.count), *t, ph)
        return d, tangent

    # ---- cover --------------------------------------------------------------------------
    def cover(self, x, y, z, want_tangent=False, ph=None):
        r = dr.sqrt(dr.square(x) + dr.square(y))
        shell = dr.abs(r - self.cover_rc) - 0.5 * self.cover_t        # exact onion, twist-invariant
        if self.cover_half_angle < math.pi:
            if self.cover_rate != 0.0:
                angle = self.cover_rate * z if ph is None else self.cover_rate * z + ph
                ux, uy = op.rotate2(x, y, -angle)
            else:
                ux, uy = x, y
            r_ = dr.maximum(r, 1e-30)
            delta = dr.abs(dr.atan2(uy, ux)) - self.cover_half_angle
            wedge = dr.sign(delta) * r_ * dr.sin(dr.minimum(dr.abs(delta), 0.5 * math.pi))
            d = _bounded(shell, dr.maximum(shell, wedge), self.cover_lipschitz, BOUND_MARGIN * self.R)
        else:
            d = shell
        tangent = None
        if want_tangent:
            tangent = _push_tangent(x, y, z, self.cover_rate, 0.0, 0.0, 0.0, 1.0, ph)
        return d, tangent

    # ---- whole yarn ---------------------------------------------------------------------
    def distance(self, x, y, z, ref=None):
        """Distance bound in the circular frame. Away from the yarn's bounding cylinder only the
        exact cylinder distance is computed: a real branch (symbolic conditional), so packets of
        rays far from this yarn skip the fibre-level work entirely."""
        r_out = self.yarn.outer_radius
        far = dr.square(x) + dr.square(y) > dr.square(r_out * (1.0 + BOUND_MARGIN))
        phases = self.phases(ref)
        present = tuple(p for p in phases if p is not None)

        def near(x, y, z, *given):
            it = iter(given)
            ph = tuple(None if p is None else next(it) for p in phases)
            return self._near_distance(x, y, z, ph)

        return dr.if_stmt(
            args=(x, y, z) + present, cond=far,
            true_fn=lambda x, y, z, *_: dr.sqrt(dr.square(x) + dr.square(y)) - r_out,
            false_fn=near,
            label="yarn_far_field")

    def _near_distance(self, x, y, z, phases=(None, None, None)):
        d, _ = self.core(x, y, z, phases=phases)
        if self.yarn.has_cover:
            d = dr.minimum(d, self.cover(x, y, z, ph=phases[2])[0])
        return d

    def surface(self, x, y, z, ref=None):
        """(distance, component id, tangent (x, y, z) in the circular frame, unnormalised)."""
        phases = self.phases(ref)
        d, t = self.core(x, y, z, want_tangent=True, phases=phases)
        comp = dr.full(type(d), COMPONENT_FIBRE, dr.width(d))
        if self.yarn.has_cover:
            dc, tc = self.cover(x, y, z, want_tangent=True, ph=phases[2])
            on_cover = dc < d
            d = dr.minimum(d, dc)
            comp = dr.select(on_cover, COMPONENT_COVER, comp)
            t = tuple(dr.select(on_cover, b, a) for a, b in zip(t, tc))
        t = tuple(dr.zeros(type(d), dr.width(d)) + c for c in t)
        return d, comp, t
