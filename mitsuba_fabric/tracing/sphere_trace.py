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

One loop evaluates the field once per iteration, whatever a lane is doing: the first iteration
takes the field's sign at the start (the first step's own point), the marching lanes step, and the
lanes that bracketed a crossing probe it -- so the field's code appears once in the tracer, and
lanes at different stages share a SIMD packet's evaluation. Written in the restricted form of
:mod:`mitsuba_fabric.field.ops` (Dr.Jit and GLSL from this one source).
"""
from __future__ import annotations

from ..field import ops
from ..field.ops import Vec3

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
    t_near = t_far = None
    for oc, dc, h in zip((o.x, o.y, o.z), (d.x, d.y, d.z), half_extents):
        inv = 1.0 / dc
        ta, tb = (-h - oc) * inv, (h - oc) * inv
        lo, hi = ops.minimum(ta, tb), ops.maximum(ta, tb)
        t_near = lo if t_near is None else ops.maximum(t_near, lo)
        t_far = hi if t_far is None else ops.minimum(t_far, hi)
    return t_near, t_far


def sphere_trace(distance, o, d, t_start, t_end, eps_abs, cone, max_steps, relaxation, active,
                 lipschitz=1.0, march_step=None, over_relaxation=None, locate=True):
    """March along ``o + t d`` (``d`` unit) from ``t_start`` to ``t_end``.

    ``distance`` is a callable ``point -> distance``: a lower bound of the distance, divided by
    ``lipschitz``; ``o``, ``d`` anything with ``.x``, ``.y``, ``.z``. A ``march_step`` (> 0; a
    number or data) enables the sign-march fallback after ``max_steps``; the numbers may be Python
    numbers or data (the code is then the same for any of them). ``locate`` (a bool or a mask)
    asks for the crossing itself, not only the bracket.
    Returns ``(hit, t, steps, exhausted)``: ``steps`` counts sphere and sign-march steps;
    ``exhausted`` marks rays that spent every budget without a resolved answer (never hits)."""
    o, d = Vec3(o.x, o.y, o.z), Vec3(d.x, d.y, d.z)
    sign_march = march_step is not None
    t0 = t_start + 0.0 * t_end
    zero = 0.0 * t0
    false = zero > 1.0
    cone_l = cone / lipschitz                     # footprint band on the bound: true band = cone * t
    band = (zero + cone_l) > 0.0                  # footprint band: stop in it, no confirming
    omega0 = OVER_RELAXATION if over_relaxation is None else over_relaxation
    tol = 0.0 if march_step is None else march_step * BISECTION_TOLERANCE
    f_tol = ROOT_TOLERANCE * eps_abs
    want_root = (zero < 1.0) & locate

    def probe_point(t, t_in, t_out, f_out, f_in, locating):
        # a locating lane probes its bracket (Illinois regula falsi: the probe interpolates the
        # field's values at the bracket's ends; a probe at an end gains nothing: the midpoint)
        w = t_in - t_out
        frac = f_out / ops.maximum(f_out - f_in, 1e-30)
        frac = ops.select((frac > 0.0) & (frac < 1.0), frac, 0.5)
        mid = ops.maximum(ops.minimum(t_out + w * frac, t_in), t_out)
        return ops.select(locating, mid, t)

    def cond(t, steps, hit, exhausted, side, escaped, active, marching, out_of_budget, t_out, t_in,
             bracketed, omega, f_prev, f_in, relaxed_step, last_step, locating, it, f_out,
             kept_in, kept_out):
        return active | locating

    def body(t, steps, hit, exhausted, side, escaped, active, marching, out_of_budget, t_out, t_in,
             bracketed, omega, f_prev, f_in, relaxed_step, last_step, locating, it, f_out,
             kept_in, kept_out):
        q = probe_point(t, t_in, t_out, f_out, f_in, locating)
        raw = distance(o + d * q)                 # the field, once per iteration
        # ---- the first iteration (no step yet): the sign at the start (its point is the first
        # step's own); only a ray that starts inside the box (t_start = 0) can start on a surface
        # (``first`` comes from the step count: kept as a loop-state flag set to a constant it
        # went wrong under Dr.Jit's loop optimisation, OptimizeLoops, on width-1 inputs)
        first = steps == 0
        side = ops.select(first, ops.select(raw < 0.0, -1.0, 1.0), side)
        escaped = ops.select(first, (t0 > 0.0) | (ops.abs(raw) > 2.0 * (eps_abs + cone_l * t0)), escaped)
        f = side * raw

        # ---- locating lanes: one probe of the bracket t_out (origin's side) < root <= t_in; the
        # probe's sign replaces one end, an end kept twice in a row has its value halved
        past = f < 0.0
        loc = locating
        t_in_l = ops.select(past, q, t_in)
        t_out_l = ops.select(past, t_out, q)
        f_out_l = ops.select(past, ops.select(kept_out, 0.5 * f_out, f_out), f)
        f_in_l = ops.select(past, f, ops.select(kept_in, 0.5 * f_in, f_in))
        located = ~past & (f < f_tol)
        it_l = it + 1
        still = ~located & (it_l < BISECTION_STEPS) & (t_in_l - t_out_l > tol)

        # ---- marching lanes: a sphere-tracing or sign-march step
        eps = eps_abs + cone_l * t
        # an over-relaxed step is certified when the free spheres at both ends overlap; else go
        # back to the plain step from the previous point (and over-relax again from there:
        # keeping omega = 1 for the rest of the ray, as Keinert et al. do, loses the gain because
        # the piecewise bound jumps where the detailed field takes over)
        failed = (relaxed_step > 0.0) & ((f < 0.0) | (f + f_prev < relaxed_step))
        t_m = ops.select(failed, t - relaxed_step + relaxation * f_prev, t)
        relaxed_m = ops.select(failed, 0.0, relaxed_step)
        omega_m = ops.select(failed, 1.0 + OVER_RELAXATION_BACKOFF * (omega - 1.0), omega)
        escaped_m = escaped | (~failed & (f > 2.0 * eps))
        close = ~failed & ~marching & (f < eps) & escaped_m
        hit_m, marching_m = hit, marching
        if sign_march:
            # without a footprint band, a ray within the hit floor confirms the surface by the
            # sign march (a graze that does not enter the yarn goes on): hits are sign changes
            hit_m = hit | (close & band)
            marching_m = marching | ((close | (~failed & escaped_m & (relaxation * f < SIGN_MARCH_FROM * march_step)))
                                     & ~band)
            close = close & band
        else:
            hit_m = hit | close
        crossed = ~failed & marching_m & (f < 0.0)  # the sign march went through a surface
        bracketed_m = bracketed | crossed
        t_in_m = ops.select(crossed, t_m, t_in)
        f_in_m = ops.select(crossed, f, f_in)
        t_out_m = ops.select(crossed, t_out, t_m)
        if sign_march:
            # a ray that started the sign march near a surface and came clear of it (a graze)
            # goes back to sphere tracing; one out of its sphere-tracing budget marches to the end
            marching_m = marching_m & ~(~failed & ~crossed & ~out_of_budget & (f > SIGN_MARCH_UNTIL * march_step))
        # before escaping, creep out at least eps per step (the band is 2 eps thick)
        step = ops.select(escaped_m, relaxation * f, ops.maximum(f, eps))
        if sign_march:
            step = ops.select(marching_m, ops.maximum(step, ops.maximum(march_step, MARCH_MIN_ULPS * ULP * ops.abs(t_m))),
                              step)
        # the relaxation from the field's slope along the ray since the previous point (the
        # fixed omega at the first step and after a failure); its cap shrinks with omega's
        # backoff (not in a footprint band: a ray stops at the first point inside the band,
        # which depends on the steps taken, and a real-time port matched there takes the fixed
        # omega); an uncertified step never leaves the span: near its end take the plain step
        slope = (f - f_prev) / ops.maximum(last_step, 1e-30)
        w_slope = SLOPE_SAFETY * 2.0 / (1.0 - ops.clip(slope, -1.0, SLOPE_CLAMP))
        cap = 1.0 + (omega_m - 1.0) * ((SLOPE_MAX_OMEGA - 1.0) / (OVER_RELAXATION - 1.0))
        w = ops.select((last_step > 0.0) & ~band, ops.clip(w_slope, 1.0, cap), omega_m)
        relaxed = ~failed & ~marching_m & escaped_m & (w > 1.0) & (t_m + w * f <= t_end)
        step = ops.select(relaxed, w * f, step)
        f_prev_m = ops.select(failed | crossed, f_prev, f)
        relaxed_m = ops.select(relaxed, step, 0.0)
        t_next = ops.select(close | crossed | failed, t_m, t_m + step)
        last_m = t_next - t_m
        steps_m = steps + 1
        active_m = ~close & ~crossed & (t_next <= t_end)
        spent = active_m & ~marching_m & (steps_m >= max_steps)
        exhausted_m, budget_m = exhausted, out_of_budget
        if sign_march:
            marching_m = marching_m | spent
            budget_m = out_of_budget | spent
        else:
            exhausted_m = exhausted | spent
            active_m = active_m & ~spent
        out_of_march = active_m & (steps_m >= max_steps + SIGN_MARCH_BUDGET)
        exhausted_m = exhausted_m | out_of_march
        active_m = active_m & ~out_of_march
        # a lane that bracketed a crossing locates it next (if asked and the bracket is wide)
        start_loc = crossed & want_root & (t_in_m - t_out_m > tol)

        # ---- each lane keeps the updates of what it was doing
        m = active
        return (ops.select(loc, t, ops.select(m, t_next, t)),
                ops.select(m, steps_m, steps),
                ops.select(m, hit_m, hit),
                ops.select(m, exhausted_m, exhausted),
                side,
                ops.select(m, escaped_m, escaped),
                m & active_m,
                ops.select(m, marching_m, marching),
                ops.select(m, budget_m, out_of_budget),
                ops.select(loc, t_out_l, ops.select(m, t_out_m, t_out)),
                ops.select(loc, t_in_l, ops.select(m, t_in_m, t_in)),
                ops.select(m, bracketed_m, bracketed),
                ops.select(m, omega_m, omega),
                ops.select(m, f_prev_m, f_prev),
                ops.select(loc, f_in_l, ops.select(m, f_in_m, f_in)),
                ops.select(m, relaxed_m, relaxed_step),
                ops.select(m, last_m, last_step),
                (loc & still) | (m & start_loc),
                ops.select(loc, it_l, it),
                ops.select(loc, f_out_l, ops.select(m & start_loc, ops.maximum(f_prev_m, 0.0), f_out)),
                ops.select(loc, ~past, kept_in),
                ops.select(loc, past, kept_out))

    uzero = ops.full("uint", 0, zero)
    run = false | active
    run = run & (t0 <= t_end)
    state = (t0, uzero, false, false, zero + 1.0, false, run, false, false, t0, t_end + zero, false,
             zero + omega0, zero, zero, zero, zero, false, uzero, zero, false, false)
    (t, steps, hit, exhausted, side, escaped, active, marching, out_of_budget, t_out, t_in, bracketed,
     omega, f_prev, f_in, relaxed_step, last_step, locating, it, f_out, kept_in,
     kept_out) = ops.while_loop(state, cond, body, label="sphere_trace")
    t = ops.select(bracketed, t_out, t)
    return hit | bracketed, t, steps, exhausted


#: The tetrahedron's vertices (Quilez): a gradient from four evaluations of the field.
TETRAHEDRON = ((1.0, -1.0, -1.0), (-1.0, -1.0, 1.0), (-1.0, 1.0, -1.0), (1.0, 1.0, 1.0))


def _vertex(k):
    """Vertex k of :data:`TETRAHEDRON` (k = 1..4; 0: the centre)."""
    x = ops.select((k == 1) | (k == 4), 1.0, ops.select(k == 0, 0.0, -1.0))
    y = ops.select(k >= 3, 1.0, ops.select(k == 0, 0.0, -1.0))
    z = ops.select((k == 2) | (k == 4), 1.0, ops.select(k == 0, 0.0, -1.0))
    return Vec3(x, y, z)


def project_to_surface(distance, p, h, tol, l2, max_steps, active):
    """Move a stop point onto the surface by Newton steps ``p -= f grad / |grad|^2`` on the
    field, with the gradient's magnitude: on a field divided by its Lipschitz factor L a unit
    step along the normalised gradient under-shoots by up to L. Iterates (at most ``max_steps``)
    until ``|f|`` is below ``tol``; each step is clamped to ``l2 |f|`` (l2 = L^2: the bound on the
    true distance), so that a flat gradient cannot throw the point onto another yarn.

    Returns ``(p, g)``: the projected point and the field's gradient there (tetrahedron
    differences of step ``h``, unnormalised: 4 h times the gradient). One loop evaluates the field
    once per iteration -- at p, or at one of the tetrahedron's vertices around it -- so the
    field's code appears once."""
    p = Vec3(p.x, p.y, p.z)
    zero = p.x * 0.0
    uzero = ops.full("uint", 0, zero)
    false = zero > 1.0
    # k: 0 evaluates d(p), 1..4 the gradient's vertices; final: the gradient is the last one
    state = (p.x, p.y, p.z, uzero, uzero, zero, zero, zero, zero, false | active, false)

    def cond(px, py, pz, k, it, d, gx, gy, gz, running, final):
        return running

    def body(px, py, pz, k, it, d, gx, gy, gz, running, final):
        e = _vertex(k)
        f = distance(Vec3(px, py, pz) + e * h)
        at_p = k == 0
        # at p: keep projecting, or take the final gradient
        d = ops.select(at_p, f, d)
        more = at_p & (ops.abs(f) > tol) & (it < max_steps)
        final = final | (at_p & ~more)
        # a vertex: accumulate
        gx = ops.select(at_p, 0.0, gx + e.x * f)
        gy = ops.select(at_p, 0.0, gy + e.y * f)
        gz = ops.select(at_p, 0.0, gz + e.z * f)
        last = k == 4
        # after the fourth vertex: a Newton step (then d at the new point), or done
        step_now = last & ~final
        g = Vec3(gx, gy, gz) / (4.0 * h)
        g2 = ops.maximum(ops.dot(g, g), 1e-30)
        step = g * (d / g2)
        limit = l2 * ops.abs(d)
        n = ops.norm(step)
        step = ops.vselect(n > limit, step * (limit / ops.maximum(n, 1e-30)), step)
        px = ops.select(step_now, px - step.x, px)
        py = ops.select(step_now, py - step.y, py)
        pz = ops.select(step_now, pz - step.z, pz)
        it = ops.select(step_now, it + 1, it)
        k = ops.select(last, uzero, k + 1)
        running = ~(last & final)
        return px, py, pz, k, it, d, gx, gy, gz, running, final

    px, py, pz, _, _, _, gx, gy, gz, _, _ = ops.while_loop(state, cond, body, label="project_to_surface")
    return Vec3(px, py, pz), Vec3(gx, gy, gz)
