"""Sphere tracing of a fabric's distance field, in the fabric frame (mm).

The tracer marches ``t <- t + relaxation * |f(o + t d)|`` inside ``[t_start, t_end]`` (the ray's
span inside the fabric's bounding box, from a slab test). Because every field in this package is a
lower bound of the true distance (Lipschitz factors divided out), a step never crosses a surface.

* Hit test: ``|f| < eps(t) = eps_abs + cone * t``: a geometric floor (a fraction of the finest
  feature, never below a few float ulps of the fabric's extent) plus the pixel footprint.
* Rays that start on or inside a surface (secondary rays, transmission through a fibre) trace
  ``s * f`` with ``s`` the sign at the origin, so they find the surface that bounds their side; hits
  only count once the ray has *escaped* the origin's threshold band (no self-intersection); rays
  entering the box from outside start escaped.
* Step budget: a ray that exhausts ``max_steps`` is declared a hit where it stands (it has been
  creeping along a surface: grazing incidence) -- the ``sdf_steps`` AOV shows where that happens.
"""
from __future__ import annotations

import drjit as dr


def slab_interval(o, d, half_extents):
    """Ray/box slab test in the fabric frame: returns (t_near, t_far) for the box
    ``|p| <= half_extents`` (t_near > t_far means a miss). Exact, division-safe."""
    hx, hy, hz = half_extents
    inv = dr.rcp(d)
    t_a = (type(o)(-hx, -hy, -hz) - o) * inv
    t_b = (type(o)(hx, hy, hz) - o) * inv
    t_min = dr.minimum(t_a, t_b)
    t_max = dr.maximum(t_a, t_b)
    return dr.max(t_min), dr.min(t_max)


@dr.syntax
def sphere_trace(distance, o, d, t_start, t_end, eps_abs, cone, max_steps, relaxation, active):
    """March along ``o + t d`` (``d`` unit) from ``t_start`` to ``t_end``.

    Returns ``(hit, t, steps)``; ``distance`` is a callable ``Point -> Float`` (a lower bound)."""
    t = type(t_start)(t_start)
    steps = dr.zeros(dr.uint32_array_t(type(t)), dr.width(t))
    hit = dr.zeros(dr.mask_t(type(t)), dr.width(t))
    f0 = distance(o + d * t)
    side = dr.select(f0 < 0.0, -1.0, 1.0)
    # only a ray that starts inside the box (t_start = 0) can start on a surface
    escaped = (t_start > 0.0) | (dr.abs(f0) > 2.0 * (eps_abs + cone * t))
    active = dr.mask_t(type(t))(active) & (t_start <= t_end)
    while active:
        f = side * distance(o + d * t)
        eps = eps_abs + cone * t
        escaped |= f > 2.0 * eps
        close = (f < eps) & escaped
        hit |= close
        # before escaping, creep out at least eps per step (the band is 2 eps thick)
        step = dr.select(escaped, relaxation * f, dr.maximum(f, eps))
        t = dr.select(close, t, t + step)
        steps += 1
        active &= ~close & (t <= t_end)
        budget_spent = active & (steps >= max_steps)
        hit |= budget_spent
        active &= ~budget_spent
    return hit, t, steps
