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

    def local_lipschitz(self, r, d):
        """Lipschitz factor of the twist valid for a detailed distance ``d`` (a bound in the
        untwisted frame) at radius ``r``: see :func:`op.twist_lipschitz_local`."""
        return op.twist_lipschitz_local(self.rate, r, d, self.radius)

    def tau(self, r, d):
        """|rate| times the largest radius along a segment shorter than |d| from radius r (the
        twist's shear of a direction's axial component; see :func:`op.twist_lipschitz_local`)."""
        if self.rate == 0.0:
            return 0.0
        return abs(self.rate) * dr.minimum(r + dr.abs(d), dr.maximum(r, self.radius))

    def twist_angle(self, z, phase=None):
        if self.rate == 0.0:
            return None
        return self.rate * z if phase is None else self.rate * z + phase

    def repeat(self, x, y, z, phase=None):
        """Nearest child: (index, point relative to its centre, residual angle); one atan2 and
        one sincos (:func:`op.op_polar_repeat` of the twisted ring). A single child lies on the
        axis and is round: no rotation needed."""
        if self.count == 1:
            return 0.0, x, y, None
        i, qx, qy, res = op.op_polar_repeat(x, y, self.count, self.twist_angle(z, phase))
        return i, qx - self.orbit, qy, res

    def neighbour(self, cx, cy, residual):
        """The second-nearest child: (index offset, point relative to its centre)."""
        step, bx, by = op.polar_neighbour(cx + self.orbit, cy, residual, self.count)
        return step, bx - self.orbit, by

    def rest_bound(self, r):
        """Lower bound on the distance to every child other than the nearest two."""
        return op.polar_rest_bound(r, self.count, self.orbit, self.child_radius)


def _NO_TWIST(d):
    return 0.0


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
        i, cx, cy, _ = lv.repeat(x, y, z, ph)
        d_detail = dr.sqrt(dr.square(cx) + dr.square(cy)) - lv.child_radius   # exact, untwisted
        if lv.rate != 0.0:
            r = dr.sqrt(dr.square(x) + dr.square(y))
            d = _bounded(r - lv.radius, d_detail, lv.local_lipschitz(r, d_detail), BOUND_MARGIN * lv.radius)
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
        i0, ax, ay, res = lv.repeat(x, y, z, ph)
        step, bx, by = lv.neighbour(ax, ay, res)
        i1 = i0 + step
        da, ta = self._ply(ax, ay, z, want_tangent, phases[1])
        db, tb = self._ply(bx, by, z, want_tangent, phases[1])
        take_b = db < da
        r = dr.sqrt(dr.square(x) + dr.square(y))
        d_detail = dr.minimum(dr.minimum(da, db), lv.rest_bound(r))
        if lv.rate != 0.0:
            d = _bounded(r - lv.radius, d_detail, lv.local_lipschitz(r, d_detail), BOUND_MARGIN * lv.radius)
        else:
            d = d_detail
        tangent = None
        if want_tangent:
            idx = dr.select(take_b, i1, i0)
            t = [dr.select(take_b, b, a) for a, b in zip(ta, tb)]
            tangent = _push_tangent(x, y, z, lv.rate, idx * (2.0 * math.pi / lv.count), *t, ph)
        return d, tangent

    # ---- cover --------------------------------------------------------------------------
    def cover(self, x, y, z, want_tangent=False, ph=None, lipschitz=True):
        """Cover distance bound (``lipschitz=False``: the strip's detailed distance in its
        untwisted frame, undivided)."""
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
            detail = dr.maximum(shell, wedge)
            if not lipschitz:
                return detail, None
            lip = op.twist_lipschitz_local(self.cover_rate, r, detail, self.R + self.cover_t)
            d = _bounded(shell, detail, lip, BOUND_MARGIN * self.R)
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

    def distance_along(self, x, y, z, ref, stretch, stretch_args):
        """Like :meth:`distance`, but a bound on the free length *along a ray* (segment tracing,
        Galin et al. 2020) and already divided by every factor: ``stretch(d, tau, *stretch_args)``
        bounds how much the caller's map and then twists (summed ``tau``, see :meth:`_Level.tau`)
        stretch the ray direction along any segment shorter than |d|. A ray across a twisted
        yarn is barely stretched, whatever the twist; the full (isotropic) factor is only reached
        along the yarn. Every level takes the max with the exact distance to its bounding
        cylinder (both are bounds everywhere, the local factors being valid at any radius; no
        normals are taken from this field, so the kink of the max does not matter)."""
        r_out = self.yarn.outer_radius
        far = dr.square(x) + dr.square(y) > dr.square(r_out * (1.0 + BOUND_MARGIN))
        phases = self.phases(ref)
        present = tuple(p for p in phases if p is not None)
        n = len(present)

        def far_fn(x, y, z, *rest):
            d = dr.sqrt(dr.square(x) + dr.square(y)) - r_out
            return d / stretch(d, 0.0, *rest[n:])

        def near(x, y, z, *rest):
            it = iter(rest[:n])
            ph = tuple(None if p is None else next(it) for p in phases)
            return self._near_along(x, y, z, ph, lambda d, tau: stretch(d, tau, *rest[n:]))

        return dr.if_stmt(args=(x, y, z) + present + tuple(stretch_args), cond=far,
                          true_fn=far_fn, false_fn=near, label="yarn_far_field_along")

    def _fibres_along(self, x, y, z, ph, stretch, tau_outer, r_outer):
        """Fibres of one ply along a ray; (x, y) relative to the ply axis, ``tau_outer(d)`` the
        twists outside this ply."""
        lv = self.fibres
        _, cx, cy, _ = lv.repeat(x, y, z, ph)
        d = dr.sqrt(dr.square(cx) + dr.square(cy)) - lv.child_radius
        r = dr.sqrt(dr.square(x) + dr.square(y))
        detail = d / stretch(d, tau_outer(d) + lv.tau(r, d))
        if lv.rate == 0.0 and tau_outer is _NO_TWIST:
            return detail
        ring = r - lv.radius                          # exact in the ply frame
        return dr.maximum(ring / stretch(ring, tau_outer(ring)), detail)

    def _near_along(self, x, y, z, phases, stretch):
        if self.plies is None:
            d = self._fibres_along(x, y, z, phases[1], stretch, _NO_TWIST, None)
        else:
            lv = self.plies
            r = dr.sqrt(dr.square(x) + dr.square(y))
            _, ax, ay, res = lv.repeat(x, y, z, phases[0])
            _, bx, by = lv.neighbour(ax, ay, res)
            outer = lambda dd: lv.tau(r, dd)           # noqa: E731
            da = self._fibres_along(ax, ay, z, phases[1], stretch, outer, r)
            db = self._fibres_along(bx, by, z, phases[1], stretch, outer, r)
            rest = lv.rest_bound(r)
            d = dr.minimum(dr.minimum(da, db), rest / stretch(rest, outer(rest)))
            ring = r - lv.radius
            d = dr.maximum(ring / stretch(ring, 0.0), d)
        if self.yarn.has_cover:
            r = dr.sqrt(dr.square(x) + dr.square(y))
            shell = dr.abs(r - self.cover_rc) - 0.5 * self.cover_t
            dc = shell / stretch(shell, 0.0)
            if self.cover_half_angle < math.pi:
                dc_detail, _ = self.cover(x, y, z, ph=phases[2], lipschitz=False)
                tau = abs(self.cover_rate) * dr.minimum(r + dr.abs(dc_detail), dr.maximum(r, self.R + self.cover_t))
                dc = dr.maximum(dc, dc_detail / stretch(dc_detail, tau))
            d = dr.minimum(d, dc)
        return d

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
