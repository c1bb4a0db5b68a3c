"""Yarn model: fibres -> plies -> yarn, with an optional flat metallic cover (gilt strip).

Geometry (millimetres) is defined in the yarn's *circular frame* ``c = (x, y, z)``: z along the yarn,
x across it in the cloth plane, y perpendicular to the cloth, *before* compression. The yarn
section is a circle of radius R1 (``radius_width``); the caller maps the fabric point into this
frame by scaling the perpendicular axis by R1/R2, so the final section is an ellipse R1 x R2.

Construction (the model of the real-time viewers, evaluated exactly or as a stated bound):

* ``plies`` ply cylinders of radius ``r_p`` on a circle of radius ``R1 - r_p`` (polar repetition),
  twisted about the yarn axis by ``ply_twist`` turns/mm. Without a ply level (every yarn type of
  the structure has ``plies == 1``) the ply *is* the yarn and this level is not generated at all.
* inside each ply, ``fibres`` fibre cylinders of radius ``r_f`` on a circle of radius ``r_p - r_f``,
  twisted about the ply axis by ``fibre_twist`` turns/mm. One fibre = a solid ply.
* twist sign: S > 0, Z < 0 (an S-twisted yarn is a left-handed helix).
* metallic cover: a "spring" -- a capsule twisted about a far axis, which in the limit of a far
  axis is a wedge of half-angle ``bandwidth * pi`` twisted at ``cover_twist`` turns/mm -- intersected
  with an onion (hollow cylinder) of thickness ``cover_thickness`` lying on the core (centre radius
  ``R1 + t/2``). The result is a flat helical strip covering the fraction ``bandwidth`` of the
  surface (1 = a closed metal tube hiding the core; no yarn type with a cover: no code generated).

Structure and values: :class:`YarnStructure` says which levels exist (a ply level, a cover); it is
code. Every number -- counts, radii, twists, the derived orbits, sectors and Lipschitz factors --
is a parameter of the yarn's type (:func:`type_values`), read through a view ``Y`` of
:class:`~mitsuba_fabric.field.backend.TypeParams`; a type with ``plies == 1`` in a structure with
a ply level is a ring of one ply on the axis (the same surface), a type without a cover in a
structure with one has its cover switched off by ``c_on = 0``.

Distances returned here are valid lower bounds in the circular frame; their Lipschitz factors are
accounted for inside, so only the caller's own maps (compression, crimp shear) remain to divide by.
Written in the restricted form of :mod:`.ops` (Dr.Jit and GLSL from this one source).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..model.yarn_type import COMPONENT_COVER, COMPONENT_FIBRE, YarnType
from . import ops
from . import sdf as op
from .ops import Vec3

# How far outside a twisted group's bounding cylinder the detailed field is still evaluated (as a
# fraction of the cylinder radius). Beyond it the exact bounding distance is returned instead, which
# keeps the twist's Lipschitz factor finite.
BOUND_MARGIN = 0.25
BIG = 1e30


def twist_rate(turns_per_mm: float) -> float:
    """Signed rotation rate (rad/mm) for :func:`op.op_twist` from a textile twist (S > 0, Z < 0).
    ``op_twist`` with a positive rate makes a right-handed (Z) helix, hence the minus sign."""
    return -2.0 * math.pi * turns_per_mm


# ------------------------------------------------------------------------------------------------
# Structure and values


@dataclass(frozen=True)
class YarnStructure:
    """Which levels the yarn types of one code path have: a ply level, a metal cover."""

    plies: bool
    cover: bool

    @classmethod
    def of(cls, types) -> "YarnStructure":
        types = list(types)
        return cls(any(t.has_plies for t in types), any(t.has_cover for t in types))


def _level_values(prefix: str, count: int, radius: float, child_radius: float, turns: float) -> dict:
    sector = 2.0 * math.pi / count
    rate = twist_rate(turns)
    return {
        f"{prefix}_count": float(count),
        f"{prefix}_child": child_radius,
        f"{prefix}_orbit": radius - child_radius if count > 1 else 0.0,
        f"{prefix}_rate": rate,
        f"{prefix}_inv_sector": 1.0 / sector,
        f"{prefix}_sector": sector,
        f"{prefix}_cos": math.cos(sector),
        f"{prefix}_sin": math.sin(sector),
        f"{prefix}_rest_cos": math.cos(min(sector, math.pi)),
        # one child has no others: the bound on the rest is switched off (a ring of one ply in a
        # structure with a ply level)
        f"{prefix}_rest_add": 0.0 if count > 1 else BIG,
        f"{prefix}_margin": BOUND_MARGIN * radius,
    }


def type_values(t: YarnType) -> dict:
    """Every parameter a yarn type's field reads, from its plain data (host floats)."""
    R = t.radius_width
    # (the outer radius is the half-width across the cloth; a level's radius is its parent's
    # child radius: R for the ply level, the ply radius for the fibre level)
    v = {"R": R, "k": t.radius_width / t.radius_height, "outer": t.outer_radius,
         "far2": (t.outer_radius * (1.0 + BOUND_MARGIN)) ** 2, "half_height": t.half_height}
    v.update(_level_values("p", t.plies, R, t.ply_r, t.ply_twist if t.has_plies else 0.0))
    v.update(_level_values("f", t.fibres, t.ply_r, t.fibre_r, t.fibre_twist))
    ct = t.cover_t
    half_angle = t.cover_bandwidth * math.pi
    v.update({"c_on": 1.0 if t.has_cover else 0.0, "c_rc": R + 0.5 * ct, "c_half_t": 0.5 * ct,
              "c_rate": twist_rate(t.cover_twist) if t.has_cover else 0.0, "c_half_angle": half_angle,
              "c_full": 1.0 if half_angle >= math.pi else 0.0, "c_outer": R + ct,
              "c_margin": BOUND_MARGIN * R})
    return v


def twist_turns(t: YarnType) -> tuple[float, float, float]:
    """(ply, fibre, cover) twists in turns/mm (0 where the level is absent): the phases' rates."""
    return (t.ply_twist if t.has_plies else 0.0, t.fibre_twist, t.cover_twist if t.has_cover else 0.0)


def type_lipschitz(t: YarnType) -> float:
    """Largest factor the field of type ``t`` divides by (product over its twisted levels)."""
    core = 1.0
    if t.has_plies and t.ply_twist != 0.0:
        core *= op.twist_lipschitz(twist_rate(t.ply_twist), t.radius_width * (1.0 + BOUND_MARGIN))
    if t.fibre_twist != 0.0:
        core *= op.twist_lipschitz(twist_rate(t.fibre_twist), t.ply_r * (1.0 + BOUND_MARGIN))
    cover = 1.0
    if t.has_cover and t.cover_bandwidth < 1.0 and t.cover_twist != 0.0:
        cover = op.twist_lipschitz(twist_rate(t.cover_twist), (t.radius_width + t.cover_t) * (1.0 + BOUND_MARGIN))
    return max(core, cover)


# ------------------------------------------------------------------------------------------------
# Field evaluation


def _push_tangent(px, py, pz, rate, angle, t: Vec3, phase) -> Vec3:
    """Push a tangent from a child frame out through a polar-sector rotation by ``angle`` and a
    twist of ``rate``, at the parent point p. Parent from child:
    p_xy = Rot(rate z + phase) (Rot(angle) q_xy + orbit), so along a curve
    v_xy = Rot(rate z + phase + angle) v'_xy + rate v_z perp(p_xy)."""
    vx, vy = op.rotate2(t.x, t.y, angle + rate * pz + phase)
    return Vec3(vx - rate * t.z * py, vy + rate * t.z * px, t.z)


class _Level:
    """One twisted ring of identical children (plies in a yarn, or fibres in a ply): the values of
    the yarn type's level ``prefix`` ("p" or "f") read from the view ``Y``."""

    def __init__(self, Y, prefix: str):
        g = lambda n: getattr(Y, f"{prefix}_{n}")  # noqa: E731
        self.count, self.child = g("count"), g("child")
        self.radius = Y.R if prefix == "p" else Y.p_child
        self.orbit, self.rate = g("orbit"), g("rate")
        self.sector, self.inv_sector = g("sector"), g("inv_sector")
        self.cos, self.sin, self.rest_cos, self.margin = g("cos"), g("sin"), g("rest_cos"), g("margin")
        self.rest_add = g("rest_add")

    def local_lipschitz(self, r, d):
        """Lipschitz factor of the twist valid for a detailed distance ``d`` at radius ``r``
        (:func:`op.twist_lipschitz_local`)."""
        return op.twist_lipschitz_local(self.rate, r, d, self.radius)

    def tau(self, r, d):
        """|rate| times the largest radius along a segment shorter than |d| from radius r."""
        return ops.abs(self.rate) * ops.minimum(r + ops.abs(d), ops.maximum(r, self.radius))

    def repeat(self, x, y, z, phase):
        """Nearest child: (index, point relative to its centre, residual angle)."""
        i, qx, qy, res = op.op_polar_repeat(x, y, self.inv_sector, self.sector, self.rate * z + phase)
        return i, qx - self.orbit, qy, res

    def neighbour(self, cx, cy, residual):
        """The second-nearest child: (index offset, point relative to its centre)."""
        step, bx, by = op.polar_neighbour(cx + self.orbit, cy, residual, self.cos, self.sin)
        return step, bx - self.orbit, by

    def rest_bound(self, r):
        """Lower bound on the distance to every child other than the nearest two."""
        return op.polar_rest_bound(r, self.rest_cos, self.orbit, self.child) + self.rest_add


def _bounded(ring_distance, detail, lipschitz, margin):
    """Combine an exact bounding distance with a detailed field valid (after dividing by its
    Lipschitz factor) only within ``margin`` of the bounding surface. Both pieces are lower bounds,
    so the switch may jump but never overestimates; no max() with the bound is taken because its
    kink where the two touch would tilt normals computed by finite differences."""
    return ops.select(ring_distance > margin, ring_distance, detail / lipschitz)


def _radius(x, y):
    return ops.sqrt(x * x + y * y)


class YarnKernel:
    """Distance field of the yarn types of one :class:`YarnStructure` in their circular frame.
    Methods take ``Y``, a view of one type's parameters (scalars, or gathered by the type index),
    and ``phases`` = (ply, fibre, cover) twist angles accumulated up to the reference point
    ``z = 0`` on the yarn axis (the caller passes a cell-local z and exactly reduced phases, so that
    no large angle is formed in float32 far from the fabric's origin)."""

    def __init__(self, structure: YarnStructure):
        self.structure = structure

    # ---- core ---------------------------------------------------------------------------
    def _ply(self, Y, x, y, z, want_tangent, phase):
        """Fibres of one ply; (x, y) relative to the ply axis. Returns (d, tangent or None)."""
        lv = _Level(Y, "f")
        i, cx, cy, _ = lv.repeat(x, y, z, phase)
        d_detail = _radius(cx, cy) - lv.child                            # exact, untwisted
        r = _radius(x, y)
        d = _bounded(r - lv.radius, d_detail, lv.local_lipschitz(r, d_detail), lv.margin)
        tangent = None
        if want_tangent:
            tangent = _push_tangent(x, y, z, lv.rate, i * lv.sector, Vec3(0.0, 0.0, 1.0), phase)
        return d, tangent

    def core(self, Y, x, y, z, want_tangent, phases):
        if not self.structure.plies:
            return self._ply(Y, x, y, z, want_tangent, phases[1])
        lv = _Level(Y, "p")
        i0, ax, ay, res = lv.repeat(x, y, z, phases[0])
        step, bx, by = lv.neighbour(ax, ay, res)
        da, ta = self._ply(Y, ax, ay, z, want_tangent, phases[1])
        db, tb = self._ply(Y, bx, by, z, want_tangent, phases[1])
        r = _radius(x, y)
        d_detail = ops.minimum(ops.minimum(da, db), lv.rest_bound(r))
        d = _bounded(r - lv.radius, d_detail, lv.local_lipschitz(r, d_detail), lv.margin)
        tangent = None
        if want_tangent:
            take_b = db < da
            idx = ops.select(take_b, i0 + step, i0)
            tangent = _push_tangent(x, y, z, lv.rate, idx * lv.sector, ops.vselect(take_b, tb, ta), phases[0])
        return d, tangent

    # ---- cover --------------------------------------------------------------------------
    def _cover_detail(self, Y, x, y, z, phase, r):
        """The strip's shell (exact onion, twist-invariant) and its detailed distance in the
        untwisted frame (the wedge cut; a closed tube, ``c_full``, is the shell alone)."""
        shell = ops.abs(r - Y.c_rc) - Y.c_half_t
        ux, uy = op.rotate2(x, y, -(Y.c_rate * z + phase))
        wedge = op.sd_wedge_xy(ux, uy, Y.c_half_angle, ops.maximum(r, 1e-30))
        detail = ops.select(Y.c_full > 0.0, shell, ops.maximum(shell, wedge))
        return shell, detail

    def cover(self, Y, x, y, z, want_tangent, phase):
        """Cover distance bound (BIG where the type has no cover) and its tangent."""
        r = _radius(x, y)
        shell, detail = self._cover_detail(Y, x, y, z, phase, r)
        lip = op.twist_lipschitz_local(Y.c_rate, r, detail, Y.c_outer)
        d = ops.select(Y.c_full > 0.0, shell, _bounded(shell, detail, lip, Y.c_margin))
        d = ops.select(Y.c_on > 0.0, d, BIG)
        tangent = None
        if want_tangent:
            tangent = _push_tangent(x, y, z, Y.c_rate, 0.0, Vec3(0.0, 0.0, 1.0), phase)
        return d, tangent

    # ---- whole yarn ---------------------------------------------------------------------
    def distance(self, Y, x, y, z, phases):
        """Distance bound in the circular frame. Away from the yarn's bounding cylinder only the
        exact cylinder distance is computed: a real branch, so packets of rays far from this
        yarn skip the fibre-level work entirely."""
        far = x * x + y * y > Y.far2

        def near(x, y, z, p0, p1, p2):
            d, _ = self.core(Y, x, y, z, False, (p0, p1, p2))
            if self.structure.cover:
                d = ops.minimum(d, self.cover(Y, x, y, z, False, p2)[0])
            return d

        return ops.if_stmt((x, y, z) + tuple(phases), far,
                           lambda x, y, z, *_: _radius(x, y) - Y.outer, near, label="yarn_far_field")

    def distance_along(self, Y, x, y, z, phases, stretch, stretch_args):
        """Like :meth:`distance`, but a bound on the free length *along a ray* (segment tracing,
        Galin et al. 2020) and already divided by every factor: ``stretch(d, tau, *stretch_args)``
        bounds how much the caller's map and then twists (summed ``tau``, see :meth:`_Level.tau`)
        stretch the ray direction along any segment shorter than |d|. A ray across a twisted
        yarn is barely stretched, whatever the twist; the full (isotropic) factor is only reached
        along the yarn. Every level takes the max with the exact distance to its bounding
        cylinder (both are bounds everywhere, the local factors being valid at any radius; no
        normals are taken from this field, so the kink of the max does not matter)."""
        far = x * x + y * y > Y.far2
        n = len(stretch_args)

        def far_fn(x, y, z, p0, p1, p2, *sa):
            d = _radius(x, y) - Y.outer
            return d / stretch(d, 0.0, *sa)

        def near(x, y, z, p0, p1, p2, *sa):
            return self._near_along(Y, x, y, z, (p0, p1, p2), lambda d, tau: stretch(d, tau, *sa))

        assert n > 0
        return ops.if_stmt((x, y, z) + tuple(phases) + tuple(stretch_args), far, far_fn, near,
                           label="yarn_far_field_along")

    def _fibres_along(self, Y, x, y, z, phase, stretch, tau_outer):
        """Fibres of one ply along a ray; (x, y) relative to the ply axis, ``tau_outer(d)`` the
        twists outside this ply (None: none)."""
        lv = _Level(Y, "f")
        _, cx, cy, _ = lv.repeat(x, y, z, phase)
        d = _radius(cx, cy) - lv.child
        r = _radius(x, y)
        outer = (lambda dd: 0.0) if tau_outer is None else tau_outer
        detail = d / stretch(d, outer(d) + lv.tau(r, d))
        ring = r - lv.radius                          # exact in the ply frame
        return ops.maximum(ring / stretch(ring, outer(ring)), detail)

    def _near_along(self, Y, x, y, z, phases, stretch):
        if not self.structure.plies:
            d = self._fibres_along(Y, x, y, z, phases[1], stretch, None)
        else:
            lv = _Level(Y, "p")
            r = _radius(x, y)
            _, ax, ay, res = lv.repeat(x, y, z, phases[0])
            _, bx, by = lv.neighbour(ax, ay, res)
            outer = lambda dd: lv.tau(r, dd)           # noqa: E731
            da = self._fibres_along(Y, ax, ay, z, phases[1], stretch, outer)
            db = self._fibres_along(Y, bx, by, z, phases[1], stretch, outer)
            rest = lv.rest_bound(r)
            d = ops.minimum(ops.minimum(da, db), rest / stretch(rest, outer(rest)))
            ring = r - lv.radius
            d = ops.maximum(ring / stretch(ring, 0.0), d)
        if self.structure.cover:
            r = _radius(x, y)
            shell, detail = self._cover_detail(Y, x, y, z, phases[2], r)
            dc = shell / stretch(shell, 0.0)
            tau = ops.abs(Y.c_rate) * ops.minimum(r + ops.abs(detail), ops.maximum(r, Y.c_outer))
            dc = ops.select(Y.c_full > 0.0, dc, ops.maximum(dc, detail / stretch(detail, tau)))
            d = ops.minimum(d, ops.select(Y.c_on > 0.0, dc, BIG))
        return d

    def surface(self, Y, x, y, z, phases):
        """(distance, component id, tangent Vec3 in the circular frame, unnormalised)."""
        d, t = self.core(Y, x, y, z, True, phases)
        comp = ops.full("float", COMPONENT_FIBRE, d)
        if self.structure.cover:
            dc, tc = self.cover(Y, x, y, z, True, phases[2])
            on_cover = dc < d
            d = ops.minimum(d, dc)
            comp = ops.select(on_cover, float(COMPONENT_COVER), comp)
            t = ops.vselect(on_cover, tc, t)
        return d, comp, t


class YarnField:
    """The field of one yarn type alone, in its circular frame (tests, previews): the type's
    values as parameters of a back-end (default: Dr.Jit in the current Mitsuba variant) and the
    :class:`YarnKernel` of its structure. Phases default to 0 (the yarn's reference at z = 0)."""

    def __init__(self, yarn: YarnType, backend=None):
        from .backend import DrJitBackend, Params
        self.yarn = yarn
        self.backend = DrJitBackend() if backend is None else backend
        self.Y = Params(self.backend, type_values(yarn))
        self.kernel = YarnKernel(YarnStructure.of([yarn]))

    def _phases(self, x, phases):
        return tuple(0.0 * x + p for p in (phases or (0.0, 0.0, 0.0)))

    def distance(self, x, y, z, phases=None):
        return self.kernel.distance(self.Y, x, y, z, self._phases(x, phases))

    def surface(self, x, y, z, phases=None):
        return self.kernel.surface(self.Y, x, y, z, self._phases(x, phases))

    @property
    def lipschitz(self) -> float:
        return type_lipschitz(self.yarn)
