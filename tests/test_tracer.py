"""Sphere tracer against a brute-force dense march on stiff fabrics: no missed hits, no early stops."""
import dataclasses
import re

import numpy as np
import pytest

from mitsuba_fabric.field.fabric import FabricField
from mitsuba_fabric.model.description import FabricDescription, Layer
from mitsuba_fabric.tracing.sphere_trace import slab_interval, sphere_trace
from mitsuba_fabric.model.yarn_type import YarnType

CASES = {
    # twist * radius >= 10 at the fibre level, and a steep ply twist
    "high_twist": YarnType("y", 0.2, 0.12, plies=2, ply_twist=3.0, fibres=7, fibre_twist=-16.0),
    "flat_covered": YarnType("y", 0.2, 0.04, fibres=9, fibre_twist=4.0, cover_bandwidth=0.5, cover_twist=8.0,
                             cover_thickness=0.01),
}


def vec(mi, A, T=None):
    T = T or mi.Vector3f
    return T(*[mi.Float(np.ascontiguousarray(A[:, i], dtype=np.float32)) for i in range(3)])


@pytest.mark.parametrize("case,omega,along", [(c, None, a) for c in sorted(CASES) for a in (False, True)]
                         + [("high_twist", 1.95, True)])
def test_no_missed_hits_against_dense_march(mi, case, omega, along):
    """Default over-relaxation, and an aggressive one (uncertified steps on most rays: each must
    be caught by the free-sphere overlap test or the ray tunnels); the field's free radius, and
    its free length along the ray (what the scene tracer marches)."""
    import drjit as dr
    yarn = CASES[case]
    desc = FabricDescription((yarn,), Layer(3, 0.45, (0,)), Layer(3, 0.45, (0,)), crimp=yarn.half_height)
    F = FabricField(desc)
    half = tuple(h * 1.01 for h in desc.half_extents())
    rng = np.random.default_rng(3)
    n = 384
    # rays from above at random angles (down to grazing 80 degrees) aimed into the fabric
    target = rng.uniform([-0.5, -0.5, -0.05], [0.5, 0.5, 0.05], (n, 3))
    theta = np.radians(rng.uniform(0, 80, n))
    phi = rng.uniform(0, 2 * np.pi, n)
    D = -np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], 1)
    O = target - 3.0 * D
    o, d = vec(mi, O, mi.Point3f), vec(mi, D)
    t0, t1 = slab_interval(o, d, half)
    eps = 1e-5
    distance = (lambda p: F.distance(p, d)) if along else F.distance
    hit, t_hit, steps, _ = sphere_trace(distance, o, d, dr.maximum(t0, 0.0), t1, eps, 0.0, 4096, 0.95, True,
                                     over_relaxation=omega)
    hit, t_hit, t0n, t1n = (np.array(x) for x in (hit, t_hit, t0, t1))

    # dense march: first sign change at a step far below the finest feature
    dt = 0.05 * yarn.fibre_r if case == "high_twist" else 0.2 * yarn.cover_t
    m = int(np.ceil((t1n - t0n).max() / dt)) + 1
    first = np.full(n, np.inf)
    for k0 in range(0, m, 400):
        ks = np.arange(k0, min(m, k0 + 400))
        T = t0n[:, None] + ks[None] * dt
        P = O[:, None, :] + T[..., None] * D[:, None, :]
        f = np.array(F.distance(vec(mi, P.reshape(-1, 3), mi.Point3f))).reshape(n, -1)
        f[T > t1n[:, None]] = 1.0
        inside = f < 0
        idx = np.where(inside.any(1), inside.argmax(1), -1)
        new = (idx >= 0) & ~np.isfinite(first)
        first[new] = T[new, idx[new]]
    dense_hit = np.isfinite(first)
    assert dense_hit.sum() > 0.5 * n
    missed = dense_hit & ~hit
    assert missed.sum() == 0, f"{missed.sum()} rays miss a surface the dense march finds"
    # the tracer never stops beyond the true crossing (it would have tunnelled)
    late = dense_hit & (t_hit > first + dt)
    assert late.sum() == 0
    # Stops before the dense crossing are grazes: the ray passed within the hit threshold of a
    # surface and met the surface itself further on. |f| < eps bounds the true distance by about
    # L^2 eps (L = the factor the field divides by): check a surface really lies that close.
    early = np.where(dense_hit & (t_hit < first - dt))[0]
    radius = F.lipschitz ** 2 * eps * 1.05
    for i in early[:40]:
        p = O[i] + t_hit[i] * D[i]
        B = rng.normal(size=(4096, 3))
        B *= (radius * rng.uniform(0, 1, 4096) ** (1 / 3) / np.linalg.norm(B, axis=1))[:, None]
        assert (np.array(F.distance(vec(mi, p + B, mi.Point3f))) < 0).any(), \
            f"ray {i} stopped {first[i] - t_hit[i]:.4g} mm early with no surface within {radius:.3g} mm"
    # and where it reports a hit without the dense march seeing one, it is a graze closer than dt
    spurious = hit & ~dense_hit
    if spurious.any():
        P = O[spurious] + t_hit[spurious, None] * D[spurious]
        assert np.all(np.array(F.distance(vec(mi, P, mi.Point3f))) < 2 * eps)
    assert np.array(steps).max() < 4096


def test_rays_starting_inside_find_the_exit(mi):
    """Transmission: a ray starting inside a fibre traces -f and stops at the far side."""
    yarn = YarnType("y", 0.2, 0.2)                # one solid cylinder along the yarn
    desc = FabricDescription((yarn,), Layer(1, 0.5, (0,)), Layer(1, 0.5, (0,)), crimp=0.0)
    F = FabricField(desc)
    F.layers = F.layers[:1]                       # warp only: a cylinder along y through the origin
    o = mi.Point3f(0.0, 0.0, 0.0)
    d = mi.Vector3f(1.0, 0.0, 0.0)
    hit, t, _, _ = sphere_trace(F.distance, o, d, mi.Float(0.0), mi.Float(1.0), 1e-6, 0.0, 1000, 0.95, True)
    assert bool(hit[0]) and abs(float(t[0]) - 0.2) < 1e-4


def test_no_self_intersection_leaving_a_surface(mi):
    """A ray spawned on a surface point going outwards is not stopped by that surface."""
    yarn = YarnType("y", 0.2, 0.2)
    desc = FabricDescription((yarn,), Layer(1, 0.5, (0,)), Layer(1, 0.5, (0,)), crimp=0.0)
    F = FabricField(desc)
    F.layers = F.layers[:1]
    ang = np.radians(np.linspace(0, 88, 45))       # leaving at up to 88 degrees from the normal
    o = mi.Point3f(0.2 + 2e-6, 0.0, 0.0)
    d = mi.Vector3f(mi.Float(np.cos(ang).astype(np.float32)), 0.0, mi.Float(np.sin(ang).astype(np.float32)))
    hit, t, _, _ = sphere_trace(F.distance, o, d, mi.Float(0.0), mi.Float(0.5), 1e-6, 0.0, 4096, 0.95, True)
    assert not np.array(hit).any()


def test_over_relaxed_steps_do_not_tunnel_through_a_thin_slab(mi):
    """Rays head-on at a slab 1e-3 thick (exact distance): a step of 1.95 f jumps over the slab
    unless the free-sphere overlap test sends the ray back."""
    import drjit as dr
    n = 256
    z0 = np.linspace(0.3, 0.9, n)

    def distance(p):
        return dr.abs(p.z - mi.Float(z0.astype(np.float32))) - 5e-4

    o = mi.Point3f(0.0, 0.0, 0.0)
    d = mi.Vector3f(0.0, 0.0, 1.0)
    hit, t, _, _ = sphere_trace(distance, o, d, mi.Float(0.0) + dr.zeros(mi.Float, n), mi.Float(2.0), 1e-6,
                             0.0, 4096, 0.95, True, over_relaxation=1.95)
    assert np.all(np.array(hit))
    assert np.allclose(np.array(t), z0 - 5e-4, atol=1e-5)


# ---- exact geometry: footprint bound, sign-march fallback, projection onto the surface --------
def _ellipse_field(mi, a=0.3, b=0.1):
    """One straight, untwisted warp yarn of elliptical section (R1 = a, R2 = b) along y through the
    origin: its field is the circle's distance after compressing z by a / b, divided by L = a / b."""
    yarn = YarnType("y", a, b)
    desc = FabricDescription((yarn,), Layer(1, 1.0, (0,)), Layer(1, 1.0, (0,), visible=False), crimp=0.0)
    F = FabricField(desc)
    assert abs(F.lipschitz - a / b) < 1e-9
    return F, desc


def _ellipse_distance(x, z, a, b, n=200001):
    """True (Euclidean) distance of section points (x, z) to the ellipse x^2/a^2 + z^2/b^2 = 1, by
    dense sampling of the boundary (independent of the field)."""
    th = np.linspace(0.0, 2.0 * np.pi, n)
    ex, ez = a * np.cos(th), b * np.sin(th)
    out = np.empty(len(x))
    for i in range(len(x)):
        out[i] = np.sqrt(np.min((ex - x[i]) ** 2 + (ez - z[i]) ** 2))
    return out


def _rays_at_ellipse(mi, rng, n, a, b, dist=3.0):
    # aim at points in and around the section (many rays graze the silhouette), from every side above
    target = np.stack([rng.uniform(-1.3 * a, 1.3 * a, n), rng.uniform(-0.3, 0.3, n),
                       rng.uniform(-1.3 * b, 1.3 * b, n)], 1)
    theta = np.radians(rng.uniform(0, 85, n))
    phi = rng.uniform(0, 2 * np.pi, n)
    D = -np.stack([np.sin(theta) * np.cos(phi), 0.2 * np.sin(theta) * np.sin(phi), np.cos(theta)], 1)
    D /= np.linalg.norm(D, axis=1)[:, None]
    return target - dist * D, D


def _footprint_stops(mi, F, desc, O, D, cone, lipschitz):
    import drjit as dr
    o, d = vec(mi, O, mi.Point3f), vec(mi, D)
    t0, t1 = slab_interval(o, d, desc.half_extents())
    hit, t, _, exhausted = sphere_trace(F.distance, o, d, dr.maximum(t0, 0.0), t1, 1e-6, cone, 4096, 0.95,
                                        True, lipschitz=lipschitz)
    return np.array(hit), np.array(t, dtype=np.float64), np.array(exhausted)


def test_footprint_bounds_the_true_stopping_distance(mi):
    """With a footprint band, the true distance of the stop point to the surface is at most
    footprint * cone * t (+ the hit floor): the band is divided by the field's Lipschitz factor.
    Planted defect: the band not divided by L (lipschitz=1) stops rays up to L = 3 times too far."""
    a, b = 0.3, 0.1
    F, desc = _ellipse_field(mi, a, b)
    rng = np.random.default_rng(11)
    O, D = _rays_at_ellipse(mi, rng, 300, a, b)
    cone = 0.01                                      # band 0.03 mm at t = 3 mm: 30 % of R2
    floor = 1e-6 * F.lipschitz + 2e-5                # hit floor (on the bound) + boundary sampling

    def excess(lipschitz):
        hit, t, exhausted = _footprint_stops(mi, F, desc, O, D, cone, lipschitz)
        assert not exhausted.any()
        P = O + t[:, None] * D
        true = _ellipse_distance(P[hit, 0], P[hit, 2], a, b)
        inside = (P[hit, 0] / a) ** 2 + (P[hit, 2] / b) ** 2 < 1.0
        assert not inside.any(), "a stop point lies inside the yarn"
        return hit.sum(), true / (cone * t[hit] + floor)
    n_hit, ratio = excess(F.lipschitz)
    assert n_hit > 100
    assert ratio.max() <= 1.0, f"true stopping distance up to {ratio.max():.3f} x footprint * cone * t"
    assert ratio.max() > 0.5, "no ray stopped in the band: the test would not see a bad band"
    _, bad = excess(1.0)
    assert bad.max() > 1.5, f"planted defect (band not divided by L) not caught: max ratio {bad.max():.3f}"


def _dense_first_crossing(mi, F, O, D, t0n, t1n, dt):
    """Brute force: first sign change of the field along each ray at a fixed step dt (numpy loop
    over chunks), independent of step budgets and Lipschitz factors."""
    n = len(O)
    m = int(np.ceil((t1n - t0n).max() / dt)) + 1
    first = np.full(n, np.inf)
    for k0 in range(0, m, 400):
        ks = np.arange(k0, min(m, k0 + 400))
        T = t0n[:, None] + ks[None] * dt
        P = O[:, None, :] + T[..., None] * D[:, None, :]
        f = np.array(F.distance(vec(mi, P.reshape(-1, 3), mi.Point3f))).reshape(n, -1)
        f[T > t1n[:, None]] = 1.0
        inside = f < 0
        idx = np.where(inside.any(1), inside.argmax(1), -1)
        new = (idx >= 0) & ~np.isfinite(first)
        first[new] = T[new, idx[new]]
    return first


def test_budget_exhausted_rays_are_resolved_by_the_sign_march_never_silent_hits(mi):
    """A stiff yarn (ply twist 4, fibre twist -20 turns/mm: L ~ 170) spends small sphere-tracing
    budgets on most rays. Without the sign march those rays are reported *exhausted*, never hits;
    with it they are resolved, and agree with a dense brute-force march."""
    import drjit as dr
    yarn = YarnType("y", 0.2, 0.12, plies=2, ply_twist=4.0, fibres=9, fibre_twist=-20.0)
    desc = FabricDescription((yarn,), Layer(3, 0.45, (0,)), Layer(3, 0.45, (0,)), crimp=yarn.half_height)
    F = FabricField(desc)
    half = tuple(h * 1.01 for h in desc.half_extents())
    rng = np.random.default_rng(5)
    n = 256
    target = rng.uniform([-0.5, -0.5, -0.05], [0.5, 0.5, 0.05], (n, 3))
    theta = np.radians(rng.uniform(0, 70, n))
    phi = rng.uniform(0, 2 * np.pi, n)
    D = -np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], 1)
    O = target - 3.0 * D
    o, d = vec(mi, O, mi.Point3f), vec(mi, D)
    t0, t1 = slab_interval(o, d, half)
    t0 = dr.maximum(t0, 0.0)
    budget = 32
    # fallback off: spent rays are exhausted and not hits
    hit, t, steps, ex = (np.array(x) for x in sphere_trace(F.distance, o, d, t0, t1, 1e-5, 0.0, budget, 0.95,
                                                           True))
    assert ex.sum() > 0.3 * n, ex.sum()
    assert not (hit & ex).any()
    # fallback on: every ray resolved, matching the dense march
    from mitsuba_fabric.tracing.segment import MARCH_STEP_FRACTION
    march = MARCH_STEP_FRACTION * F.feature_size
    hit, t, steps, ex = (np.array(x) for x in sphere_trace(F.distance, o, d, t0, t1, 1e-5, 0.0, budget, 0.95,
                                                           True, lipschitz=F.lipschitz, march_step=march))
    assert ex.sum() == 0
    dt = F.feature_size / 1024.0
    first = _dense_first_crossing(mi, F, O, D, np.array(t0), np.array(t1), dt)
    dense = np.isfinite(first)
    assert dense.sum() > 0.5 * n
    # a sign march of step 1/256 feature can step over a fin thinner than that: allow 1 % of rays
    assert (dense & ~hit).sum() <= 0.01 * n, (dense & ~hit).sum()
    both = dense & hit
    err = np.abs(t[both] - first[both])
    assert np.percentile(err, 99) <= dt + 1e-4, np.percentile(err, 99)


def test_normals_at_footprint_hits_are_those_of_the_true_surface(mi):
    """Hits of a straight elliptical yarn with a 4-pixel footprint band (stop points far off the
    surface): the interaction point lies on the ellipse and its normal is the analytic one.
    Planted defect: the former projection (two unit steps along the normalised gradient, which
    under-shoot by up to L = 3) leaves points off the surface and normals off by degrees."""
    from mitsuba_fabric.jobs.reference import stability as S

    a, b = 0.3, 0.1
    case = S.Case("ellipse", "", {"radius_width": a, "radius_height": b}, S.View(eye=(0.4, -0.6, 0.5)),
                  spacing=1.0, res=(40, 30))
    fab = S._set_prop(S.fabric_xml(case, (1, 1), weft_visible=False, crimp=0.0), "weft.spacing", 4.0)
    scene = S.load(S.scene_xml(case, fab, [S._cam(case.view, (0.0, 0.0, 0.0))]))

    def errors():
        r = S.trace_aovs(scene, footprint=4.0, hit_threshold=1e-4, keep_points=True)
        m = r["component"] > 0
        P, n = r["position"][m], r["normal"][m]
        level = np.abs(np.sqrt((P[:, 0] / a) ** 2 + (P[:, 2] / b) ** 2) - 1.0) * b
        na = np.stack([P[:, 0] / a ** 2, np.zeros(len(P)), P[:, 2] / b ** 2], 1)
        ang = S._angle_deg(n, na)
        return m.sum(), level.max(), np.percentile(ang, 99)
    n_px, off, ang = errors()
    assert n_px > 200
    assert off < 1e-4 and ang < 0.2, (off, ang)

    from mitsuba_fabric.field.ops import Vec3
    from mitsuba_fabric.tracing import segment, sphere_trace

    def old_projection(distance, p, h, tol, l2, max_steps, active):
        # two unit steps along the normalised gradient (then the gradient at the result)
        def grad(p):
            g = None
            for e in sphere_trace.TETRAHEDRON:
                e = Vec3(*e)
                t = e * distance(p + e * h)
                g = t if g is None else g + t
            return g
        p = Vec3(p.x, p.y, p.z)
        g = grad(p)
        for _ in range(2):
            p = p - g * (distance(p) / ops_norm(g))
        return p, grad(p)

    def ops_norm(v):
        from mitsuba_fabric.field import ops
        return ops.norm(v)
    orig = segment.project_to_surface
    segment.project_to_surface = old_projection
    try:
        _, off_bad, ang_bad = errors()
    finally:
        segment.project_to_surface = orig
    assert off_bad > 1e-3 or ang_bad > 1.0, (off_bad, ang_bad)


def test_unresolved_rays_are_counted_in_the_render_summary(mi, tmp_path, monkeypatch, capsys):
    """With both budgets forced tiny, rays through the fabric are unresolved: counted by kind in the
    render summary line, ``component`` 3 in the pixel-centre AOVs, and not shaded as yarn. With the
    default budgets the same scene has none."""
    from mitsuba_fabric import cli
    from mitsuba_fabric.jobs.reference import stability as S
    from mitsuba_fabric.tracing import sphere_trace as ST
    case = dataclasses.replace(S.CASES_BY_NAME["fibres_1"], res=(12, 9))
    xml = S.scene_xml(case, S.fabric_xml(case, case.counts), [S._cam(case.view, (0, 0, 0))], max_depth=3)
    scene_path = tmp_path / "s.xml"
    scene_path.write_text(xml)

    def render(out):
        assert cli.main(["render", str(scene_path), "--spp", "2", "--passes", "1", "-o", str(tmp_path / out),
                         "--no-progress"]) == 0
        line = [ln for ln in capsys.readouterr().out.splitlines() if "out of step budget" in ln]
        assert len(line) == 1, line
        return {k: int(v) for k, v in re.findall(r"(camera|bounce|shadow) (\d+)", line[0])}
    assert render("ok") == {"camera": 0, "bounce": 0, "shadow": 0}
    monkeypatch.setattr(ST, "SIGN_MARCH_BUDGET", 0)
    scene_path.write_text(xml.replace('<integer name="max_depth" value="3"/>',
                                      '<integer name="max_depth" value="3"/><integer name="max_steps" value="1"/>'))
    counts = render("lost")
    assert counts["camera"] > 0, counts
    aovs = S.trace_aovs(S.load(scene_path.read_text()))
    assert aovs["exhausted"].any() and (aovs["yarn_index"][aovs["exhausted"]] < 0).all()
    # every camera ray through the box is unresolved: 2 spp per such pixel
    assert counts["camera"] == 2 * int(aovs["exhausted"].sum()), (counts, int(aovs["exhausted"].sum()))


def test_unresolved_shadow_and_bounce_rays_are_counted(mi, tmp_path, monkeypatch, capsys):
    """A floor under the fabric, seen by a camera between the two (camera rays never enter the
    fabric's box) and lit by a point light above the fabric: the floor's shadow rays and its bounce
    rays cross the fabric. With both budgets forced tiny those, and only those, are unresolved and
    counted by kind in the render summary; with the default budgets none are."""
    from mitsuba_fabric import cli
    from mitsuba_fabric.jobs.reference import stability as S
    from mitsuba_fabric.tracing import sphere_trace as ST
    case = S.CASES_BY_NAME["fibres_1"]
    fabric = S.fabric_xml(case, case.counts)

    def xml(extra=""):
        return f'''<scene version="3.0.0">
<integrator type="fabric_path"><integer name="max_depth" value="3"/>{extra}</integrator>
<sensor type="perspective"><float name="fov" value="40"/>
  <transform name="to_world"><lookat origin="0, 0, -0.8" target="0, 0, -2" up="0, 1, 0"/></transform>
  <sampler type="independent"><integer name="sample_count" value="2"/></sampler>
  <film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="6"/></film>
</sensor>
<emitter type="point"><point name="position" x="0.2" y="0.1" z="6"/><rgb name="intensity" value="40"/></emitter>
<shape type="rectangle"><transform name="to_world"><scale value="3"/><translate z="-2"/></transform>
  <bsdf type="diffuse"/></shape>
{fabric}
</scene>'''
    scene_path = tmp_path / "s.xml"

    def render(out, text):
        scene_path.write_text(text)
        assert cli.main(["render", str(scene_path), "--spp", "2", "--passes", "1", "-o", str(tmp_path / out),
                         "--no-progress"]) == 0
        line = [ln for ln in capsys.readouterr().out.splitlines() if "out of step budget" in ln]
        assert len(line) == 1, line
        return {k: int(v) for k, v in re.findall(r"(camera|bounce|shadow) (\d+)", line[0])}
    assert render("ok", xml()) == {"camera": 0, "bounce": 0, "shadow": 0}
    monkeypatch.setattr(ST, "SIGN_MARCH_BUDGET", 0)
    counts = render("lost", xml('<integer name="max_steps" value="1"/>'))
    assert counts["camera"] == 0, counts
    # every pixel sees the floor and its shadow ray to the light crosses the fabric's box
    assert counts["shadow"] > 0 and counts["bounce"] > 0, counts


def test_yarn_hit_depth_is_the_distance_from_the_camera_on_translated_fabrics(mi):
    """The depth of a yarn hit is formed from cell-local vectors (world positions are coarse far
    out); on fabrics whose to_world translates them (scenes/reference/exploded.xml: two fabrics
    at x = -2.1 and +2.1 mm, raised by 0.6 and 0.3 mm) it must still equal the distance of the hit
    point from the camera. A translation applied to that vector (as to a point) breaks it by
    up to 4 % on this view."""
    import os
    from mitsuba_fabric.jobs import render as R
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    scene = R.load_scene(os.path.join(root, "scenes", "reference", "exploded.xml"), (48, 36))
    a = R.pixel_centre_aovs(scene, keep_points=True)
    yarn = np.asarray(a["yarn_index"]) >= 0
    assert yarn.sum() > 200
    # the origins of the pixel-centre rays (the camera's, moved to its near plane)
    w, h = 48, 36
    idx = np.arange(w * h)
    pos = mi.Point2f(mi.Float((idx % w + 0.5) / w), mi.Float((idx // w + 0.5) / h))
    ray, _ = scene.sensors()[0].sample_ray_differential(0.0, 0.5, pos, mi.Point2f(0.5, 0.5))
    origin = np.stack([np.asarray(c) for c in (ray.o.x, ray.o.y, ray.o.z)], -1).reshape(h, w, 3)
    expected = np.linalg.norm(np.asarray(a["position"])[yarn] - origin[yarn], axis=-1)
    rel = np.abs(np.asarray(a["depth"])[yarn] - expected) / expected
    assert rel.max() < 1e-4, f"depth off the hit's distance by up to {rel.max():.2%}"
