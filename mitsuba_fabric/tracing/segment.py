"""One fabric's traced segment and hit description, written once for both back-ends.

A ray that enters a fabric's bounding box is traced in the fabric frame (mm) from the box entry to
its exit or to the nearest other surface (:meth:`Segment.trace`), and a hit is described where the
field is exact (:meth:`Segment.describe`): re-anchored at its own crossing, projected onto the
surface, with its component, yarn index, yarn type, fibre tangent and the field's gradient. The
scene tracer (Dr.Jit, :mod:`.scene_tracer`) and the real-time port (GLSL,
:mod:`mitsuba_fabric.realtime`) both run these two functions -- the numbers they use
(:func:`segment_values`) are parameters of the back-end, so an edit changes no code -- and only
their surroundings differ: the placement transform, the slab test against the box and what the
hit becomes (a Mitsuba surface interaction, a shaded pixel).
"""
from __future__ import annotations

import warnings

import numpy as np

from ..field.backend import Params
from ..field.ops import Vec3
from .sphere_trace import ULP, project_to_surface, sphere_trace

#: Normals are central differences with a step of 1e-3 of the finest normal scale (see
#: :func:`normal_scale`), taken in coordinates local to the crossing at the hit, so never below 16
#: float32 ulps of a crossing cell (not of the fabric's extent); beyond a tenth of the normal scale
#: they average over the fibres' curvature and creases, and the tracer warns (a precision limit of
#: coarse cells with very fine detail).
NORMAL_STEP_LIMIT = 0.1
#: Floors of the hit threshold and of the normal step, in float32 ulps (of the extent; of a cell).
EPS_ULPS = 8.0
GRAD_ULPS = 16.0
#: Newton iterations of the projection onto the surface: from inside the hit floor one or two
#: suffice; from a footprint band of a few pixels at most ~6 on the stiffest fields measured.
PROJECTION_STEPS = 8
#: Sign-march step (after the sphere-tracing budget, and to confirm a hit), in units of the finest
#: feature. Stiff twisted yarns have fins far thinner than a fibre radius: against a 1/1024
#: brute-force march, on a fibre twist x ply radius = 10 yarn a step of 1/64 went past the first
#: crossing on 25 % of the pixels, 1/128 on 7.6 %, 1/256 on 1.6 %. The cost is small (+15 % steps
#: there): such rays spend most of their steps in the sphere-tracing budget first.
MARCH_STEP_FRACTION = 1.0 / 256.0


class FabricPrecisionWarning(UserWarning):
    """Crossing cells too coarse for float32 normals of the finest detail (see NORMAL_STEP_LIMIT)."""


def normal_scale(desc, feature_size):
    """Finest scale a normal must resolve (mm): the field's finest feature, or, where smaller, the
    axial distance between neighbouring children of a twisted ring, ``1 / (count |turns|)``. At
    helix angles near 90 degrees the fibres of a ring wind almost across the axis and the creases
    between them are that far apart, far closer than a fibre radius: on a 9-fibre ply at 50
    turns/mm (2.2 um apart against a 51 um fibre radius) a step of 1e-3 fibre radius left S/Z-mirrored
    normals 2.9 degrees apart at p99, 1e-3 of this scale 0.18 degrees."""
    scale = float(feature_size)
    for t in desc.yarn_types:
        levels = [(t.fibres, t.fibre_twist)] + ([(t.plies, t.ply_twist)] if t.has_plies else [])
        for count, turns in levels:
            if count > 1 and turns != 0.0:
                scale = min(scale, 1.0 / (count * abs(turns)))
    return scale


def segment_values(field, half_extents, hit_threshold: float, warn: bool = True) -> dict:
    """The tracer's numbers for ``field`` in a box of ``half_extents`` (host floats)."""
    desc = field.desc
    # geometric hit floor: a fraction of the finest feature, divided by the field's Lipschitz
    # factor (so the true stopping distance stays ~ hit_threshold * feature), and never below a
    # few float ulps of the extent. (Rays march in coordinates local to a crossing, which round
    # far finer on a large fabric; the floor only decides where a ray starts confirming a hit
    # by the sign march -- hits are sign changes -- and a floor tied to the ray's own reach
    # took 9 % more steps on a 128-yarn fabric seen close up.)
    extent = max(half_extents)
    eps_hit = hit_threshold * field.feature_size / field.lipschitz
    eps_abs = max(eps_hit, EPS_ULPS * ULP * extent)
    # a hit is re-anchored at its own crossing: coordinates there reach at most about a cell
    cell = max(desc.warp.spacing, desc.weft.spacing, half_extents[2])
    eps_cell = max(eps_hit, EPS_ULPS * ULP * cell)
    # normal by central differences: small against the finest normal scale, large against
    # float ulps of the cell-local coordinates
    scale = normal_scale(desc, field.feature_size)
    grad_h = max(1e-3 * scale, GRAD_ULPS * ULP * cell)
    if warn and grad_h > NORMAL_STEP_LIMIT * scale:
        warnings.warn(FabricPrecisionWarning(
            f"fabric: crossing cells of {cell:.3g} mm: float32 positions within a cell are "
            f"{float(np.spacing(np.float32(cell))):.1e} mm apart, so normals are finite "
            f"differences over {grad_h / scale:.0%} of the finest normal scale "
            f"({scale:.3g} mm: fibre radius, or the axial spacing of twisted fibres) "
            f"and are unreliable; use a finer yarn spacing, less twist or a coarser finest "
            f"feature"), stacklevel=3)
    return {
        "eps_hit": eps_hit, "eps_abs": eps_abs, "eps_cell": eps_cell, "normal_scale": scale, "grad_h": grad_h,
        # secondary rays leave a yarn hit from this far off the surface (local mm), not from a
        # |p|-relative ray epsilon, which in a metre-scale scene exceeds a fibre; tied to the
        # finest feature, not to the (possibly much finer) normal scale, so that it stays well
        # above the hit floor; and above the ulps of the extent, since the secondary ray starts
        # from the (float32, fabric-frame) world position of the hit
        "spawn_offset": 2.0 * max(1e-3 * field.feature_size, GRAD_ULPS * ULP * extent),
        # sign-march step once the sphere-tracing budget is spent: a fraction of the finest feature
        "march_step": MARCH_STEP_FRACTION * field.feature_size,
        "lipschitz": field.lipschitz, "lipschitz2": field.lipschitz ** 2,
        "tol_projection": 0.1 * eps_cell,
    }


class Segment:
    """:meth:`trace` and :meth:`describe` of one fabric field on its back-end; ``values`` from
    :func:`segment_values` plus the tracer settings ``max_steps`` and ``relaxation``."""

    def __init__(self, field, values: dict):
        self.field = field
        self.values = dict(values)
        self.P = Params(field.backend, self.values, uints=("max_steps",))

    def trace(self, o, d, t0, t1, cone, run, locate):
        """Trace fabric-frame ray ``o + t d`` (``d`` unit) over [t0, t1]. The ray marches in
        coordinates relative to the crossing nearest to its entry (once per ray): its points then
        round at the ulps of its reach from there, not of the fabric's extent (2.4e-4 mm at
        2048 mm), and the field finds its cells from the integer anchor. Returns (hit, t, steps,
        exhausted, cell, o relative to the cell)."""
        field, P = self.field, self.P
        o, d = Vec3(o.x, o.y, o.z), Vec3(d.x, d.y, d.z)
        cell = field.cell_of(o + d * t0)
        o_cell = field.to_cell(o, cell)
        hit, t, steps, exhausted = sphere_trace(
            lambda p: field.distance(p, d, cell), o_cell, d, t0, t1, P.eps_abs, cone, P.max_steps,
            P.relaxation, run, lipschitz=P.lipschitz, march_step=P.march_step, locate=locate)
        return hit, t, steps, exhausted, cell, o_cell

    def describe(self, p_stop, cell, run):
        """A hit at ``p_stop`` (relative to ``cell``): re-anchored at its own crossing (so the
        normal's step is small against the fibres anywhere on the fabric), projected onto the
        surface to a tenth of the hit floor, its attributes and the field's gradient there.
        Returns (the projection's move, the fabric-frame point, component, yarn index, yarn type
        (integer-valued floats), tangent, gradient (unnormalised))."""
        field, P = self.field, self.P
        cell, p_hit = field.cell_step(Vec3(p_stop.x, p_stop.y, p_stop.z), cell)
        p_local, g = project_to_surface(lambda q: field.distance(q, cell=cell), p_hit, P.grad_h,
                                        P.tol_projection, P.lipschitz2, PROJECTION_STEPS, run)
        _, comp, index, type_id, tangent = field.surface(p_local, cell)
        return p_local - p_hit, field.from_cell(p_local, cell), comp, index, type_id, tangent, g
