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
* Over-relaxation: steps of ``OVER_RELAXATION * f`` as long as the free spheres of consecutive
  points overlap (so the segment between them is free); when they do not, the ray goes back to the
  plain step from the previous point, and over-relaxes again from there.
* Step budget: a ray that exhausts ``max_steps`` is declared a hit where it stands (it has been
  creeping along a surface: grazing incidence) -- the ``sdf_steps`` AOV shows where that happens.
"""
from __future__ import annotations

import drjit as dr


#: Over-relaxed sphere tracing (Keinert et al. 2014, "Enhanced sphere tracing"): steps of
#: ``omega * f`` while consecutive free spheres overlap. Approaching a surface head-on through a
#: field divided by L the overlap holds for omega <= 2 L / (L + 1), so 1.6 is safe from L ~ 4 up
#: and the approach needs about half the steps of omega ~ 1.
OVER_RELAXATION = 1.6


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
def sphere_trace(distance, o, d, t_start, t_end, eps_abs, cone, max_steps, relaxation, active,
                 over_relaxation=None):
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
    omega = dr.full(type(t), OVER_RELAXATION if over_relaxation is None else over_relaxation, dr.width(t))
    f_prev = dr.zeros(type(t), dr.width(t))
    relaxed_step = dr.zeros(type(t), dr.width(t))       # > 0: the last step was over-relaxed
    while active:
        f = side * distance(o + d * t)
        eps = eps_abs + cone * t
        # an over-relaxed step is certified when the free spheres at both ends overlap; else go
        # back to the plain step from the previous point (the next step is plain; keeping
        # omega = 1 for the rest of the ray, as Keinert et al. do, loses the gain here because the
        # piecewise bound jumps where the detailed field takes over)
        failed = (relaxed_step > 0.0) & ((f < 0.0) | (f + f_prev < relaxed_step))
        t = dr.select(failed, t - relaxed_step + relaxation * f_prev, t)
        relaxed_step = dr.select(failed, 0.0, relaxed_step)
        escaped |= ~failed & (f > 2.0 * eps)
        close = ~failed & (f < eps) & escaped
        hit |= close
        # before escaping, creep out at least eps per step (the band is 2 eps thick)
        # (an uncertified step never leaves the span: near its end take the plain step)
        relaxed = ~failed & escaped & (omega > relaxation) & (t + omega * f <= t_end)
        step = dr.select(relaxed, omega * f, dr.select(escaped, relaxation * f, dr.maximum(f, eps)))
        f_prev = dr.select(failed, f_prev, f)
        relaxed_step = dr.select(relaxed, step, 0.0)
        t = dr.select(close | failed, t, t + step)
        steps += 1
        active &= ~close & (t <= t_end)
        budget_spent = active & (steps >= max_steps)
        hit |= budget_spent
        active &= ~budget_spent
    return hit, t, steps
