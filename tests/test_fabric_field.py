"""The fabric distance field is a valid lower bound (the sphere-tracing contract) on stiff inputs,
reports fibre tangents lying in the surface, and mirrors S into Z twist."""
import numpy as np
import pytest

from mitsuba_fabric.field.fabric import FabricField
from mitsuba_fabric.model.description import FabricDescription, Layer
from mitsuba_fabric.field.yarn import YarnField
from mitsuba_fabric.model.yarn_type import YarnType

STIFF = {
    "high_twist": YarnType("y", 0.2, 0.12, plies=2, ply_twist=4.0, fibres=7, fibre_twist=-20.0),  # k r >= 10
    "many_fibres": YarnType("y", 0.2, 0.12, plies=3, ply_twist=1.0, fibres=64, fibre_twist=2.0),
    "one_fibre": YarnType("y", 0.2, 0.12, fibres=1),
    "flat": YarnType("y", 0.2, 0.02, plies=2, ply_twist=2.0, fibres=5, fibre_twist=3.0),           # R2/R1 = 0.1
    "cover": YarnType("y", 0.18, 0.12, fibres=6, fibre_twist=2.0, cover_bandwidth=0.6, cover_twist=-6.0),
    "full_cover": YarnType("y", 0.18, 0.12, fibres=6, cover_bandwidth=1.0, cover_twist=3.0),
}


def field_for(yarn):
    desc = FabricDescription((yarn,), Layer(3, 0.5, (0,)), Layer(3, 0.5, (0,)), crimp=yarn.half_height)
    return desc, FabricField(desc)


def pts(mi, P):
    return mi.Point3f(*[mi.Float(np.ascontiguousarray(P[:, i], dtype=np.float32)) for i in range(3)])


@pytest.mark.parametrize("case", sorted(STIFF))
def test_ball_of_radius_f_is_empty(mi, case):
    """For random p, no point within |f(p)| of p lies on the other side of the surface."""
    desc, F = field_for(STIFF[case])
    hx, hy, hz = desc.half_extents()
    rng = np.random.default_rng(11)
    n, k = 600, 256
    P = rng.uniform([-hx, -hy, -hz * 1.5], [hx, hy, hz * 1.5], (n, 3))
    f = np.array(F.distance(pts(mi, P)))
    dirs = rng.normal(size=(n, k, 3))
    dirs /= np.linalg.norm(dirs, axis=2, keepdims=True)
    radii = np.abs(f)[:, None] * rng.uniform(0.0, 0.999, (n, k)) ** (1 / 3)
    Q = (P[:, None, :] + dirs * radii[..., None]).reshape(-1, 3)
    fq = np.array(F.distance(pts(mi, Q))).reshape(n, k)
    same_side = np.sign(fq) == np.sign(f)[:, None]
    tol = 1e-6  # float32 noise right at the surface
    violations = (~same_side) & (np.abs(fq) > tol)
    assert violations.sum() == 0, f"{violations.sum()} samples cross the surface inside the safe ball"
    # the bound is not vacuous: a good share of points sees a step of a meaningful size
    assert np.median(np.abs(f)) > 1e-3


@pytest.mark.parametrize("case", sorted(STIFF))
def test_sampled_gradient_within_bound(mi, case):
    """|grad f| <= 1 (the field's stated Lipschitz factor after the divisions) at random points, by
    central differences. The field is a piecewise bound: where a difference straddles a switch
    between pieces (detected as disagreement between steps h and h/4) it is a jump, not a slope,
    and such samples are excluded -- they must stay rare."""
    desc, F = field_for(STIFF[case])
    hx, hy, hz = desc.half_extents()
    rng = np.random.default_rng(5)
    P = rng.uniform([-hx, -hy, -hz], [hx, hy, hz], (20000, 3))

    def grad(h):
        g = np.zeros((len(P), 3))
        for axis in range(3):
            e = np.zeros(3)
            e[axis] = h
            g[:, axis] = (np.array(F.distance(pts(mi, P + e))) - np.array(F.distance(pts(mi, P - e)))) / (2 * h)
        return g

    g1, g2 = grad(1e-4), grad(2.5e-5)
    smooth = np.linalg.norm(g1 - g2, axis=1) < 0.05
    assert smooth.mean() > 0.95
    norm = np.linalg.norm(g2[smooth], axis=1)
    assert norm.max() <= 1.03, f"max |grad f| = {norm.max():.3f}"


def test_s_twist_is_mirrored_z_twist(mi):
    s = YarnType("s", 0.2, 0.2, plies=2, ply_twist=1.5, fibres=5, fibre_twist=-3.0,
                 cover_bandwidth=0.4, cover_twist=2.0)
    z = YarnType("z", 0.2, 0.2, plies=2, ply_twist=-1.5, fibres=5, fibre_twist=3.0,
                 cover_bandwidth=0.4, cover_twist=-2.0)
    rng = np.random.default_rng(2)
    P = rng.uniform(-0.3, 0.3, (5000, 3)).astype(np.float32)
    fs = np.array(YarnField(s).distance(mi.Float(P[:, 0]), mi.Float(P[:, 1]), mi.Float(P[:, 2])))
    fz = np.array(YarnField(z).distance(mi.Float(P[:, 0]), mi.Float(-P[:, 1]), mi.Float(P[:, 2])))
    assert np.allclose(fs, fz, atol=1e-6)
    fz_unmirrored = np.array(YarnField(z).distance(mi.Float(P[:, 0]), mi.Float(P[:, 1]), mi.Float(P[:, 2])))
    assert not np.allclose(fs, fz_unmirrored, atol=1e-3)


def test_s_twist_is_a_left_handed_helix(mi):
    """Textile convention: S twist = left-handed helix (fibre angle decreases with z)."""
    y = YarnType("s", 0.2, 0.2, fibres=5, fibre_twist=1.0)    # one turn per mm
    f = YarnField(y)
    r = 0.2 - y.fibre_r
    # the fibre that sits at angle 0 at z=0 sits at angle -90 degrees at z = 0.25 mm (not +90)
    d = np.array(f.distance(mi.Float([r, 0.0, 0.0]), mi.Float([0.0, -r, r]), mi.Float([0.0, 0.25, 0.25])))
    assert d[0] < 0 and d[1] < 0, "fibre centre line must be inside the fibre"
    assert d[2] > 0, "the right-handed position must be outside (between fibres)"


@pytest.mark.parametrize("case", ["high_twist", "many_fibres", "cover", "flat"])
def test_tangent_lies_in_surface(mi, case):
    """Near the surface, the reported fibre/strip tangent is perpendicular to the SDF normal."""
    import drjit as dr
    desc, F = field_for(STIFF[case])
    hx, hy, hz = desc.half_extents()
    rng = np.random.default_rng(9)
    P = rng.uniform([-hx * 0.8, -hy * 0.8, -hz], [hx * 0.8, hy * 0.8, hz], (20000, 3))
    p = pts(mi, P)
    # project onto the surface with a few Newton steps along the gradient
    for _ in range(16):
        g = mi.Vector3f(*F.gradient(p, 1e-5))
        gn = dr.normalize(g)
        p = p - gn * F.distance(p)
        dr.eval(p)      # one small kernel per step, not one huge one
    f = np.array(F.distance(p))
    _, comp, _, _, tangent = F.surface(p)
    n = np.array(dr.normalize(mi.Vector3f(*F.gradient(p, 1e-5)))).T
    t = np.array(dr.normalize(mi.Vector3f(*tangent))).T
    on = (np.abs(f) < 1e-5) & (np.array(comp) > 0)
    on &= np.isfinite(t).all(1)
    assert on.sum() > 500
    cosines = np.abs((n[on] * t[on]).sum(1))
    assert np.median(cosines) < 0.02
    assert np.percentile(cosines, 90) < 0.15


@pytest.mark.parametrize("case", sorted(STIFF))
def test_segment_of_length_f_along_the_direction_is_empty(mi, case):
    """With a direction, |f(p, d)| is a free length along the line through p (both ways): no
    point of that segment lies on the other side of the surface; and it is never shorter than
    the free radius."""
    desc, F = field_for(STIFF[case])
    hx, hy, hz = desc.half_extents()
    rng = np.random.default_rng(12)
    n, k = 3000, 64
    P = rng.uniform([-hx, -hy, -hz * 1.5], [hx, hy, hz * 1.5], (n, 3))
    D = rng.normal(size=(n, 3))
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    f = np.array(F.distance(pts(mi, P), pts(mi, D)))
    f_iso = np.array(F.distance(pts(mi, P)))
    assert np.all(np.sign(f) == np.sign(f_iso))
    assert np.mean(np.abs(f) >= np.abs(f_iso) * (1 - 1e-5)) > 0.99
    s = np.linspace(-0.999, 0.999, k)
    Q = (P[:, None, :] + (np.abs(f)[:, None] * s)[..., None] * D[:, None, :]).reshape(-1, 3)
    fq = np.array(F.distance(pts(mi, Q))).reshape(n, k)
    violations = (np.sign(fq) != np.sign(f)[:, None]) & (np.abs(fq) > 1e-6)
    assert violations.sum() == 0, f"{violations.any(1).sum()} segments cross the surface"
    # the directional bound is worth having: a good share of points sees a longer free length
    assert np.median(np.abs(f) / np.maximum(np.abs(f_iso), 1e-12)) > 1.2
