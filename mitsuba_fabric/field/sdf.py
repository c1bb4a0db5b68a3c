"""Signed-distance primitives and operators (after Inigo Quilez's catalogue), in the restricted
form of :mod:`.ops`: each works on Dr.Jit arrays and on the GLSL recorder's values alike (vectors
as anything with ``.x``, ``.y``, ``.z``), and the host-side factors on Python floats.

Conventions
-----------
* A *distance* ``d`` is negative inside.
* **exact** means ``d`` is the Euclidean distance to the surface (outside and inside);
  **bound** means ``|d|`` never exceeds the true distance (safe for sphere tracing) while ``d`` has
  the right sign; the **Lipschitz factor** ``L`` of a domain operator is the largest stretch of the
  map ``p -> q``: evaluating an exact field at ``q(p)`` and dividing by ``L`` gives a bound.
* Counts, radii and rates that a scene sets are values (parameters), so the operators take the
  derived numbers they need (a sector's angle, its cosine) as arguments instead of forming them.
"""
from __future__ import annotations

import math

from . import ops
from .ops import Vec3

# --------------------------------------------------------------------------------------------
# Primitives (all exact)


def sd_circle(p2, radius):
    """2D circle (= infinite cylinder along z when applied to ``p.xy``). Exact."""
    return ops.sqrt(p2.x * p2.x + p2.y * p2.y) - radius


def sd_capsule(p3, a, b, radius):
    """Capsule around the segment a-b. Exact."""
    pa, ba = Vec3(*p3) - Vec3(*a), Vec3(*b) - Vec3(*a)
    h = ops.clip(ops.dot(pa, ba) / ops.dot(ba, ba), 0.0, 1.0)
    return ops.norm(pa - ba * h) - radius


def sd_segment_z(p3, half_length, radius):
    """Capsule along z from -half_length to +half_length. Exact."""
    z = p3.z - ops.clip(p3.z, -half_length, half_length)
    return ops.sqrt(p3.x * p3.x + p3.y * p3.y + z * z) - radius


def sd_slab(x, half_width):
    """Slab |x| <= half_width (1D). Exact."""
    return ops.abs(x) - half_width


def sd_box_bound(p3, half):
    """Box with half extents ``half``: max of the three slab distances. A bound (exact inside
    and on faces, underestimates near edges and corners); Lipschitz 1."""
    return ops.maximum(ops.maximum(ops.abs(p3.x) - half[0], ops.abs(p3.y) - half[1]), ops.abs(p3.z) - half[2])


def sd_wedge_xy(x, y, half_angle, r):
    """Infinite 2D wedge |atan2(y, x)| <= half_angle (apex at the origin, opening along +x),
    half_angle in [0, pi], at a point of radius ``r`` = |(x, y)| (passed in: callers have it).
    Exact: the distance to the nearer boundary ray (beyond a right angle, to the apex)."""
    delta = ops.abs(ops.atan2(y, x)) - half_angle  # > 0 outside
    return ops.sign(delta) * r * ops.sin(ops.minimum(ops.abs(delta), 0.5 * math.pi))


def sd_wedge(p2, half_angle):
    """:func:`sd_wedge_xy` of a 2D point. Exact."""
    return sd_wedge_xy(p2.x, p2.y, half_angle, ops.sqrt(p2.x * p2.x + p2.y * p2.y))


# --------------------------------------------------------------------------------------------
# Boolean operators on distances


def op_union(a, b):
    """Exact outside when both inputs are exact; a bound inside. Lipschitz max(La, Lb)."""
    return ops.minimum(a, b)


def op_intersection(a, b):
    """A bound (exact inside); Lipschitz max(La, Lb)."""
    return ops.maximum(a, b)


def op_subtraction(a, b):
    """a minus b. A bound; Lipschitz max(La, Lb)."""
    return ops.maximum(a, -b)


def op_onion(d, thickness):
    """Hollow shell of total ``thickness`` centred on the surface of ``d``. Exact if d is exact."""
    return ops.abs(d) - 0.5 * thickness


# --------------------------------------------------------------------------------------------
# Domain operators


def rotate2(x, y, angle):
    """Rotate (x, y) by ``angle`` (counter-clockwise)."""
    s, c = ops.sincos(angle)
    return c * x - s * y, s * x + c * y


def op_twist(p3, rate):
    """Twist about z: the point is rotated by ``-rate * z`` so that a shape defined in the
    returned frame turns by ``+rate`` radians per unit length (right-handed / S twist for rate > 0).

    Not distance preserving: see :func:`twist_lipschitz`.
    """
    x, y = rotate2(p3.x, p3.y, -rate * p3.z)
    return Vec3(x, y, p3.z)


def twist_lipschitz(rate, radius):
    """Lipschitz factor of :func:`op_twist` inside the cylinder of ``radius``:
    ``L = k r / 2 + sqrt(1 + (k r / 2)^2)`` (largest singular value of the twist's Jacobian,
    ``[[1, 0, -k y], [0, 1, k x], [0, 0, 1]]`` rotated, at ``|(x, y)| = r``). Python floats."""
    h = 0.5 * abs(rate) * radius
    return h + math.sqrt(1.0 + h * h)


def twist_lipschitz_local(rate, r, d, radius):
    """Lipschitz factor of :func:`op_twist` that makes ``d / L`` a bound at a point of radius
    ``r``, where ``d`` is a bound in the twisted frame of a shape lying within ``radius``. A surface
    point at distance ``delta`` lies within radius ``min(r + delta, max(r, radius))`` along the
    segment to it, so ``|d| <= L(r + delta) delta``; with ``L`` evaluated at ``r + |d|`` (an upper
    bound for ``r + delta`` wherever ``delta < |d|``) no surface is nearer than ``|d| / L``. Never
    larger than ``twist_lipschitz(rate, max(r, radius))``; 1 for an untwisted shape."""
    h = 0.5 * ops.abs(rate) * ops.minimum(r + ops.abs(d), ops.maximum(r, radius))
    return h + ops.sqrt(1.0 + h * h)


def shear_lipschitz(slope):
    """Lipschitz factor of the shear ``z -> z - h(x)`` with ``|h'| <= slope`` (same form as the twist)."""
    h = 0.5 * abs(slope)
    return h + math.sqrt(1.0 + h * h)


def shear_lipschitz_local(slope, curvature, d, max_slope):
    """Lipschitz factor of the shear ``z -> z - h(x)`` along any segment shorter than ``|d|``
    from a point where ``h' = slope``, with ``|h''| <= curvature``: ``|h'| <= |slope| + curvature
    |d|`` there. Never above ``shear_lipschitz(max_slope)``. As with :func:`twist_lipschitz_local`,
    ``d / L`` is then a bound whenever ``d`` is one in the sheared frame."""
    h = 0.5 * ops.minimum(ops.abs(slope) + curvature * ops.abs(d), max_slope)
    return h + ops.sqrt(1.0 + h * h)


def op_polar_repeat(x, y, inv_sector, sector, angle):
    """Polar repetition: copies every ``sector`` radians around the origin (``inv_sector`` =
    1 / sector: count / 2 pi), copy 0 centred on +x, all turned by ``angle`` (a twist:
    ``rate * z + phase``), in one atan2 and one sincos.

    Returns ``(index, qx, qy, residual)``: ``q`` the point in the frame of the nearest copy by
    angle (rotated by ``-(angle + index * sector)``), ``residual`` its angle in that frame (in
    [-sector/2, sector/2]), ``index`` an integer-valued Float (the copy is ``index mod count``).
    For parallel copies of one exact *convex, axis-symmetric* shape centred on a circle (a
    cylinder), the nearest copy by angle is the nearest one, so the result is exact; for other
    shapes also evaluate :func:`polar_neighbour`. One copy (sector 2 pi) is the shape itself,
    turned. Exact (a rotation), Lipschitz 1 (the twist's own factor: :func:`twist_lipschitz`)."""
    theta = ops.atan2(y, x) - angle
    index = ops.round(theta * inv_sector)
    qx, qy = rotate2(x, y, -(index * sector + angle))
    return index, qx, qy, theta - index * sector


def polar_neighbour(qx, qy, residual, cos_sector, sin_sector):
    """The second-nearest copy of :func:`op_polar_repeat` (on the side of the residual angle):
    ``(index offset +-1, point in its frame)``, by a constant rotation of the nearest copy's frame
    (``cos_sector``, ``sin_sector`` of the sector angle)."""
    step = ops.select(residual >= 0.0, 1.0, -1.0)
    return step, cos_sector * qx + step * (sin_sector * qy), cos_sector * qy - step * (sin_sector * qx)


def polar_rest_bound(r, rest_cos, orbit, child_radius):
    """Lower bound on the distance (at radius ``r``) to every copy other than the nearest two of
    circles of ``child_radius`` on a ring of ``orbit``: their centres are at least one sector away
    in angle (``rest_cos`` = cos(min(sector, pi))), and the distance to a centre on the orbit grows
    with the angle between them."""
    chord = ops.sqrt(ops.maximum(r * r + orbit * orbit - 2.0 * r * orbit * rest_cos, 0.0))
    return chord - child_radius


def op_limited_repeat(x, spacing, first, last):
    """Limited 1D repetition of cells of width ``spacing`` centred at ``(i + 0.5) * spacing`` for
    ``i`` in [first, last]. Returns ``(i0, i1)``: the two cells bracketing ``x`` (clamped), which a
    caller evaluates and combines with :func:`limited_repeat_rest_bound` for a valid bound."""
    u = x / spacing - 0.5
    i0 = ops.clip(ops.floor(u), first, last)
    i1 = ops.clip(ops.floor(u) + 1.0, first, last)
    return i0, i1


def limited_repeat_rest_bound(spacing, half_extent):
    """Lower bound on the distance to every cell other than the two bracketing ones: the point is
    at least one ``spacing`` away (across the repetition axis) from their centre lines, and each
    cell's contents lie within ``half_extent`` of its centre line."""
    return spacing - half_extent
