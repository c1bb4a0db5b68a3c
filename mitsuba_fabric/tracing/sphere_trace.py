"""Ray/field intersection in the fabric frame (mm): sphere tracing with a sign-march fallback.

The tracer marches ``t <- t + relaxation * |f(o + t d)|`` inside ``[t_start, t_end]`` (the ray's
span inside the fabric's bounding box, from a slab test). Every field in this package is a lower
bound of the true distance (its Lipschitz factor L divided out), so a step never crosses a surface.

* Hit test: ``|f| < eps(t) = eps_abs + cone * t / L``. ``eps_abs`` is a geometric floor (a fraction
  of the finest feature over L, never below a few float ulps of the fabric's extent). ``cone * t``
  is an optional pixel-footprint band (cone tracing, for matching a real-time port; 0 by default):
  it is divided by the same L as ``f`` so that the *true* stopping distance, not the bound, stays
  within ``cone * t``.
* Rays that start on or inside a surface (secondary rays, transmission through a fibre) trace
  ``s * f`` with ``s`` the sign at the origin, so they find the surface that bounds their side; hits
  only count once the ray has *escaped* the origin's threshold band (no self-intersection); rays
  entering the box from outside start escaped.
* Exact hits (no footprint band): a ray that comes within the hit floor, or whose sphere step falls
  below ``SIGN_MARCH_FROM`` march steps, switches to the sign march described next, so a hit is a
  sign change of the field, located in its bracket; a ray that only grazes a yarn goes on, and
  sphere-traces again once its bound exceeds ``SIGN_MARCH_UNTIL`` march steps.
* Over-relaxation: steps of ``OVER_RELAXATION * f`` as long as the free spheres of consecutive
  points overlap (so the segment between them is free); when they do not, the ray goes back to the
  plain step from the previous point, and over-relaxes again from there. The sign march is never
  over-relaxed.
* Step budget: a ray that spends ``max_steps`` sphere-tracing steps (it creeps along a surface at
  grazing incidence, or through a stiff field whose bound is far below the distance) is not a hit.
  It continues with a *sign march*: steps of ``max(march_step, relaxation * |f|)`` -- never shorter
  than a fixed fraction of the finest feature, never longer than the safe sphere step -- until the
  sign of the field (exact, unlike its magnitude) flips; the crossing is then located inside its
  bracket (Illinois regula falsi: every probe's sign keeps the bracket, the field's values only
  place the probe, so a crossing is never left, and a smooth crossing takes two or three probes
  where bisection takes twelve). A ray that
  also spends the sign march's budget (``SIGN_MARCH_BUDGET`` steps) is *unresolved*: reported as
  such (``exhausted``), never as a hit.
"""
from __future__ import annotations

import drjit as dr

#: Sign-march steps allowed after the sphere-tracing budget. At a step of 1/256 of the finest
#: feature this crosses 64 features (a 9-fibre yarn seen edge-on is ~40), and a ray far from every
#: surface takes the longer sphere step, so only rays that creep along a surface for tens of fibre
#: widths exhaust it.
SIGN_MARCH_BUDGET = 16384
#: The sign-march step is never below this many float32 ulps of t: far from the origin (a fabric
#: 800 mm wide seen from 1.5 m) a fraction of a fibre is below t's resolution and t + step == t.
MARCH_MIN_ULPS = 4.0
ULP = 2.0 ** -23
#: Location of a bracketed crossing stops when the bracket is below this fraction of the march step
#: (~6e-5 of the finest feature: far below any pixel) or after BISECTION_STEPS probes (float ulps)...
BISECTION_TOLERANCE = 2.0 ** -12
BISECTION_STEPS = 24
#: ... or at a probe on the origin's side whose |f| is below this fraction of the hit floor: the
#: scene tracer's projection onto the surface stops at the same level, so probing further is wasted.
ROOT_TOLERANCE = 0.1


#: Over-relaxed sphere tracing (Keinert et al. 2014, "Enhanced sphere tracing"): steps of
#: ``omega * f`` while consecutive free spheres overlap. Approaching a surface head-on through a
#: field divided by L the overlap holds for omega <= 2 L / (L + 1), so 1.6 is safe from L ~ 4 up
#: and the approach needs about half the steps of omega ~ 1.
OVER_RELAXATION = 1.6
#: After a failed over-relaxed step the ray's excess omega - 1 shrinks by this factor: rays in a
#: stiff field (where omega = 1.6 keeps failing) settle near plain steps, the others keep 1.6.
OVER_RELAXATION_BACKOFF = 0.8
#: Step relaxation from the field's slope along the ray (Bán and Valasek 2023, "Automatic step
#: size relaxation in sphere tracing"): where the bound grows at slope m per unit length (m from
#: the last two points), a step s keeps the free spheres of both ends overlapping while
#: f + (f + m s) >= s, i.e. s <= 2 f / (1 - m); the ray takes SLOPE_SAFETY of that, between 1 and
#: SLOPE_MAX_OMEGA times f (times the backed-off cap after failures). Only a prediction: the
#: overlap is still checked after every step, and a step that fails it is undone as above. Exact
#: hits only (no footprint band).
SLOPE_SAFETY = 0.95
SLOPE_MAX_OMEGA = 4.0
#: Slopes above this are taken as this (a bound cannot grow faster than the distance, slope 1).
SLOPE_CLAMP = 0.95
#: Without a footprint band, a ray whose plain sphere step falls below this fraction of the march
#: step starts the sign march there instead of creeping on: near a surface of a stiff field (twist
#: factors in the hundreds) the bound shrinks slowly, while the march crosses in a few fixed steps.
#: These are the steps that confirm every hit anyway (crossings are found to the march step), so
#: hits stay sign changes. Measured: camera-ray steps on ``twist_radius_10`` 69.3 at 0 (march only
#: from the hit floor), 53.6 at 0.1, 48.3 at 0.25, 46.0 at 1; evaluations per sample on the
#: comparison scene 495.8, 493.7, 492.4, 524.4 (grazing secondary rays march too long at 1).
SIGN_MARCH_FROM = 0.25
#: ... and such a ray (not one out of budget) goes back to sphere tracing once its bound exceeds
#: this many march steps: it grazed the surface. (Twice the entry level and more: no flipping.)
SIGN_MARCH_UNTIL = 2.0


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
                 lipschitz=1.0, march_step=None, over_relaxation=None, locate=True):
    """March along ``o + t d`` (``d`` unit) from ``t_start`` to ``t_end``.

    ``distance`` is a callable ``Point -> Float``: a lower bound of the distance, divided by
    ``lipschitz``. A ``march_step`` (> 0; a number or data) enables the sign-march fallback after
    ``max_steps``; the numbers may be Python floats or opaque Dr.Jit values (the kernel is then
    the same for any of them).
    ``locate`` (a bool or a mask) asks for the crossing itself, not only the bracket.
    Returns ``(hit, t, steps, exhausted)``: ``steps`` counts sphere and sign-march steps;
    ``exhausted`` marks rays that spent every budget without a resolved answer (never hits)."""
    Float = type(t_start)
    Bool = dr.mask_t(Float)
    t = Float(t_start)
    steps = dr.zeros(dr.uint32_array_t(Float), dr.width(t))
    hit = dr.zeros(Bool, dr.width(t))
    exhausted = dr.zeros(Bool, dr.width(t))
    cone_l = cone / lipschitz                     # footprint band on the bound: true band = cone * t
    f0 = distance(o + d * t)
    side = dr.select(f0 < 0.0, -1.0, 1.0)
    # only a ray that starts inside the box (t_start = 0) can start on a surface
    escaped = (t_start > 0.0) | (dr.abs(f0) > 2.0 * (eps_abs + cone_l * t))
    active = Bool(active) & (t_start <= t_end)
    marching = dr.zeros(Bool, dr.width(t))
    out_of_budget = dr.zeros(Bool, dr.width(t))     # spent max_steps: sign march to the end
    t_out = Float(t)                              # last point on the origin's side
    t_in = Float(t_end)                           # first point past a crossing (sign march)
    bracketed = dr.zeros(Bool, dr.width(t))
    band = dr.zeros(Bool, dr.width(t)) | (cone_l > 0.0)   # footprint band: stop in it, no confirming
    omega = dr.full(Float, OVER_RELAXATION if over_relaxation is None else over_relaxation, dr.width(t))
    f_prev = dr.zeros(Float, dr.width(t))
    f_in = dr.zeros(Float, dr.width(t))               # field at t_in (f_prev then holds it at t_out)
    relaxed_step = dr.zeros(Float, dr.width(t))        # > 0: the last step was over-relaxed
    last_step = dr.zeros(Float, dr.width(t))           # distance from the previous point
    while active:
        f = side * distance(o + d * t)
        eps = eps_abs + cone_l * t
        # an over-relaxed step is certified when the free spheres at both ends overlap; else go
        # back to the plain step from the previous point (and over-relax again from there:
        # keeping omega = 1 for the rest of the ray, as Keinert et al. do, loses the gain because
        # the piecewise bound jumps where the detailed field takes over)
        failed = (relaxed_step > 0.0) & ((f < 0.0) | (f + f_prev < relaxed_step))
        t = dr.select(failed, t - relaxed_step + relaxation * f_prev, t)
        relaxed_step = dr.select(failed, 0.0, relaxed_step)
        omega = dr.select(failed, 1.0 + OVER_RELAXATION_BACKOFF * (omega - 1.0), omega)
        escaped |= ~failed & (f > 2.0 * eps)
        close = ~failed & ~marching & (f < eps) & escaped
        if march_step is not None:
            # without a footprint band, a ray within the hit floor confirms the surface by the
            # sign march (a graze that does not enter the yarn goes on): hits are sign changes
            hit |= close & band
            marching |= (close | (~failed & escaped & (relaxation * f < SIGN_MARCH_FROM * march_step))) & ~band
            close &= band
        else:
            hit |= close
        crossed = ~failed & marching & (f < 0.0)  # the sign march went through a surface
        bracketed |= crossed
        t_in = dr.select(crossed, t, t_in)
        f_in = dr.select(crossed, f, f_in)
        t_out = dr.select(crossed, t_out, t)
        # a ray that started the sign march near a surface and came clear of it (a graze) goes
        # back to sphere tracing; one out of its sphere-tracing budget marches to the end
        if march_step is not None:
            marching &= ~(~failed & ~crossed & ~out_of_budget & (f > SIGN_MARCH_UNTIL * march_step))
        # before escaping, creep out at least eps per step (the band is 2 eps thick)
        step = dr.select(escaped, relaxation * f, dr.maximum(f, eps))
        if march_step is not None:
            step = dr.select(marching, dr.maximum(step, dr.maximum(march_step, MARCH_MIN_ULPS * ULP * dr.abs(t))), step)
        # (an uncertified step never leaves the span: near its end take the plain step)
        # the relaxation from the field's slope along the ray since the previous point (the
        # fixed omega at the first step and after a failure); its cap shrinks with omega's backoff
        slope = (f - f_prev) / dr.maximum(last_step, 1e-30)
        w_slope = SLOPE_SAFETY * 2.0 / (1.0 - dr.clip(slope, -1.0, SLOPE_CLAMP))
        cap = 1.0 + (omega - 1.0) * ((SLOPE_MAX_OMEGA - 1.0) / (OVER_RELAXATION - 1.0))
        # (not in a footprint band: a ray stops at the first point inside the band, which depends
        # on the steps taken, and a real-time port matched there takes the fixed omega)
        w = dr.select((last_step > 0.0) & ~band, dr.clip(w_slope, 1.0, cap), omega)
        relaxed = ~failed & ~marching & escaped & (w > 1.0) & (t + w * f <= t_end)
        step = dr.select(relaxed, w * f, step)
        f_prev = dr.select(failed | crossed, f_prev, f)
        relaxed_step = dr.select(relaxed, step, 0.0)
        t_before = t
        t = dr.select(close | crossed | failed, t, t + step)
        last_step = t - t_before
        steps += 1
        active &= ~close & ~crossed & (t <= t_end)
        spent = active & ~marching & (steps >= max_steps)
        if march_step is not None:
            marching |= spent
            out_of_budget |= spent
        else:
            exhausted |= spent
            active &= ~spent
        out_of_march = active & (steps >= max_steps + SIGN_MARCH_BUDGET)
        exhausted |= out_of_march
        active &= ~out_of_march
    # locate the bracketed crossings, t_out (origin's side) < root <= t_in, by Illinois regula
    # falsi: the probe interpolates the field's values at the bracket's ends, the probe's sign
    # replaces one end, and an end kept twice in a row has its value halved (so both ends converge)
    it = dr.zeros(dr.uint32_array_t(Float), dr.width(t))
    tol = 0.0 if march_step is None else march_step * BISECTION_TOLERANCE
    f_tol = ROOT_TOLERANCE * eps_abs
    f_out = dr.maximum(f_prev, 0.0)               # (values only place the probe; signs decide)
    f_in = dr.minimum(f_in, 0.0)
    kept_in = dr.zeros(Bool, dr.width(t))         # the last probe replaced t_out (t_in was kept)
    kept_out = dr.zeros(Bool, dr.width(t))
    located = dr.zeros(Bool, dr.width(t))
    # (``locate`` False, for every lane or per lane: a yes/no query such as a shadow ray needs the
    # bracket, not the root)
    to_locate = bracketed & locate
    while to_locate & ~located & (it < BISECTION_STEPS) & (t_in - t_out > tol):
        w = t_in - t_out
        frac = f_out / dr.maximum(f_out - f_in, 1e-30)
        # a probe at an end gains nothing: fall back to the midpoint there
        frac = dr.select((frac > 0.0) & (frac < 1.0), frac, 0.5)
        mid = dr.maximum(dr.minimum(t_out + w * frac, t_in), t_out)
        fm = side * distance(o + d * mid)
        past = fm < 0.0
        t_in = dr.select(past, mid, t_in)
        t_out = dr.select(past, t_out, mid)
        f_out = dr.select(past, dr.select(kept_out, 0.5 * f_out, f_out), fm)
        f_in = dr.select(past, fm, dr.select(kept_in, 0.5 * f_in, f_in))
        kept_out = past
        kept_in = ~past
        located = ~past & (fm < f_tol)
        it += 1
    t = dr.select(bracketed, t_out, t)
    hit |= bracketed
    return hit, t, steps, exhausted
