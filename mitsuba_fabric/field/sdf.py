"""Signed-distance primitives and operators (after Inigo Quilez's catalogue), in Dr.Jit.

Every function works on Dr.Jit arrays of any backend (``Float``, ``Array2f``/``Array3f`` or the
Mitsuba variant's ``Vector2f``/``Vector3f``) and on Python scalars where it makes sense.

Conventions
-----------
* A *distance* ``d`` is negative inside.
* **exact** means ``d`` is the Euclidean distance to the surface (outside and inside);
  **bound** means ``|d|`` never exceeds the true distance (safe for sphere tracing) while ``d`` has
  the right sign; the **Lipschitz factor** ``L`` of a domain operator is the largest stretch of the
  map ``p -> q``: evaluating an exact field at ``q(p)`` and dividing by ``L`` gives a bound.
"""
from __future__ import annotations

import math

import drjit as dr

# --------------------------------------------------------------------------------------------
# Primitives (all exact)


def sd_circle(p2, radius):
    """2D circle (= infinite cylinder along z when applied to ``p.xy``). Exact."""
    return dr.norm(p2) - radius


def sd_capsule(p3, a, b, radius):
    """Capsule around the segment a-b. Exact."""
    pa, ba = p3 - a, b - a
    h = dr.clip(dr.dot(pa, ba) / dr.dot(ba, ba), 0.0, 1.0)
    return dr.norm(pa - ba * h) - radius


def sd_segment_z(p3, half_length, radius):
    """Capsule along z from -half_length to +half_length. Exact."""
    z = p3.z - dr.clip(p3.z, -half_length, half_length)
    return dr.sqrt(dr.square(p3.x) + dr.square(p3.y) + dr.square(z)) - radius


def sd_slab(x, half_width):
    """Slab |x| <= half_width (1D). Exact."""
    return dr.abs(x) - half_width


def sd_box_bound(p3, half):
    """Box with half extents ``half``: max of the three slab distances. A bound (exact inside
    and on faces, underestimates near edges and corners); Lipschitz 1."""
    q = dr.abs(p3) - half
    return dr.maximum(dr.maximum(q.x, q.y), q.z)


def sd_wedge(p2, half_angle):
    """Infinite 2D wedge |atan2(y, x)| <= half_angle (apex at the origin, opening along +x),
    half_angle in [0, pi]. Exact: the distance to the nearer boundary ray."""
    r = dr.norm(p2)
    delta = dr.abs(dr.atan2(p2.y, p2.x)) - half_angle  # > 0 outside
    # Beyond a right angle the nearest boundary point is the apex.
    return dr.sign(delta) * r * dr.sin(dr.minimum(dr.abs(delta), 0.5 * math.pi))


# --------------------------------------------------------------------------------------------
# Boolean operators on distances


def op_union(a, b):
    """Exact outside when both inputs are exact; a bound inside. Lipschitz max(La, Lb)."""
    return dr.minimum(a, b)


def op_intersection(a, b):
    """A bound (exact inside); Lipschitz max(La, Lb)."""
    return dr.maximum(a, b)


def op_subtraction(a, b):
    """a minus b. A bound; Lipschitz max(La, Lb)."""
    return dr.maximum(a, -b)


def op_onion(d, thickness):
    """Hollow shell of total ``thickness`` centred on the surface of ``d``. Exact if d is exact."""
    return dr.abs(d) - 0.5 * thickness


# --------------------------------------------------------------------------------------------
# Domain operators


def rotate2(x, y, angle):
    """Rotate (x, y) by ``angle`` (counter-clockwise)."""
    c, s = dr.cos(angle), dr.sin(angle)
    return c * x - s * y, s * x + c * y


def op_twist(p3, rate):
    """Twist about z: the point is rotated by ``-rate * z`` so that a shape defined in the
    returned frame turns by ``+rate`` radians per unit length (right-handed / S twist for rate > 0).

    Not distance preserving: see :func:`twist_lipschitz`.
    """
    x, y = rotate2(p3.x, p3.y, -rate * p3.z)
    return type(p3)(x, y, p3.z)


def twist_lipschitz(rate, radius):
    """Lipschitz factor of :func:`op_twist` inside the cylinder of ``radius``:
    ``L = k r / 2 + sqrt(1 + (k r / 2)^2)`` (largest singular value of the twist's Jacobian,
    ``[[1, 0, -k y], [0, 1, k x], [0, 0, 1]]`` rotated, at ``|(x, y)| = r``). Python floats."""
    h = 0.5 * abs(rate) * radius
    return h + math.sqrt(1.0 + h * h)


def twist_lipschitz_local(rate, r, d, radius):
    """Lipschitz factor of :func:`op_twist` that makes ``d / L`` a bound at a point of radius
    ``r``, where ``d`` is a bound in the twisted frame of a shape lying within ``radius`` (Dr.Jit
    arrays; ``rate``, ``radius`` Python floats). A surface point at distance ``delta`` lies within
    radius ``min(r + delta, max(r, radius))`` along the segment to it, so ``|d| <= L(r + delta) delta``;
    with ``L`` evaluated at ``r + |d|`` (an upper bound for ``r + delta`` wherever ``delta < |d|``)
    no surface is nearer than ``|d| / L``. Never larger than ``twist_lipschitz(rate, max(r, radius))``."""
    h = 0.5 * abs(rate) * dr.minimum(r + dr.abs(d), dr.maximum(r, radius))
    return h + dr.sqrt(1.0 + h * h)


def shear_lipschitz(slope):
    """Lipschitz factor of the shear ``z -> z - h(x)`` with ``|h'| <= slope`` (same form as the twist)."""
    h = 0.5 * abs(slope)
    return h + math.sqrt(1.0 + h * h)


def shear_lipschitz_local(slope, curvature, d, max_slope):
    """Lipschitz factor of the shear ``z -> z - h(x)`` along any segment shorter than ``|d|``
    from a point where ``h' = slope``, with ``|h''| <= curvature`` (Dr.Jit arrays ``slope``, ``d``;
    Python floats): ``|h'| <= |slope| + curvature |d|`` there. Never above
    ``shear_lipschitz(max_slope)``. As with :func:`twist_lipschitz_local`, ``d / L`` is then a
    bound whenever ``d`` is one in the sheared frame."""
    h = 0.5 * dr.minimum(dr.abs(slope) + curvature * dr.abs(d), max_slope)
    return h + dr.sqrt(1.0 + h * h)


def op_polar_repeat(x, y, count, angle=None):
    """Polar repetition: ``count`` copies around the origin, copy 0 centred on +x, all turned by
    ``angle`` (a twist: ``rate * z + phase``; None = 0), in one atan2 and one sincos.

    Returns ``(index, qx, qy, residual)``: ``q`` the point in the frame of the nearest copy by
    angle (rotated by ``-(angle + index * sector)``), ``residual`` its angle in that frame (in
    [-sector/2, sector/2]), ``index`` an integer-valued Float (the copy is ``index mod count``).
    For parallel copies of one exact *convex, axis-symmetric* shape centred on a circle (a
    cylinder), the nearest copy by angle is the nearest one, so the result is exact; for other
    shapes also evaluate :func:`polar_neighbour`. Exact (a rotation), Lipschitz 1 (the twist's
    own factor: :func:`twist_lipschitz`)."""
    sector = 2.0 * math.pi / count
    theta = dr.atan2(y, x) if angle is None else dr.atan2(y, x) - angle
    index = dr.round(theta * (1.0 / sector))
    turn = index * sector if angle is None else index * sector + angle
    qx, qy = rotate2(x, y, -turn)
    return index, qx, qy, theta - index * sector


def polar_neighbour(qx, qy, residual, count):
    """The second-nearest copy of :func:`op_polar_repeat` (on the side of the residual angle):
    ``(index offset +-1, point in its frame)``, by a constant rotation of the nearest copy's frame."""
    step = dr.select(residual >= 0.0, 1.0, -1.0)
    c, s = math.cos(2.0 * math.pi / count), math.sin(2.0 * math.pi / count)
    return step, c * qx + step * (s * qy), c * qy - step * (s * qx)


def polar_rest_bound(r, count, orbit, child_radius):
    """Lower bound on the distance (at radius ``r``) to every copy other than the nearest two of
    circles of ``child_radius`` on a ring of ``orbit``: their centres are at least one sector away
    in angle, and the distance to a centre on the orbit grows with the angle between them."""
    dtheta = min(2.0 * math.pi / count, math.pi)
    chord = dr.sqrt(dr.maximum(r * r + orbit ** 2 - 2.0 * r * orbit * math.cos(dtheta), 0.0))
    return chord - child_radius


def op_limited_repeat(x, spacing, first, last):
    """Limited 1D repetition of cells of width ``spacing`` centred at ``(i + 0.5) * spacing`` for
    ``i`` in [first, last]. Returns ``(i0, i1)``: the two cells bracketing ``x`` (clamped), which a
    caller evaluates and combines with :func:`limited_repeat_rest_bound` for a valid bound."""
    u = x / spacing - 0.5
    i0 = dr.clip(dr.floor(u), first, last)
    i1 = dr.clip(dr.floor(u) + 1.0, first, last)
    return i0, i1


def limited_repeat_rest_bound(spacing, half_extent):
    """Lower bound on the distance to every cell other than the two bracketing ones: the point is
    at least one ``spacing`` away (across the repetition axis) from their centre lines, and each
    cell's contents lie within ``half_extent`` of its centre line."""
    return spacing - half_extent
