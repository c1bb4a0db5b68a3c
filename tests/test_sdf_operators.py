"""SDF primitives and operators: exactness where claimed, Lipschitz factors where claimed."""
import math

import numpy as np
import pytest

from mitsuba_fabric.field import sdf as op


@pytest.fixture(scope="module")
def F(mi):
    import drjit as dr
    return dr, mi


def rand_points(n, scale, seed=0):
    return np.random.default_rng(seed).uniform(-scale, scale, (n, 3)).astype(np.float32)


def vec3(mi, P):
    return mi.Vector3f(*[mi.Float(P[:, i]) for i in range(3)])


def test_circle_capsule_exact(F):
    dr, mi = F
    P = rand_points(2000, 2.0)
    p = vec3(mi, P)
    d = np.array(op.sd_circle(mi.Vector2f(p.x, p.y), 0.5))
    assert np.allclose(d, np.hypot(P[:, 0], P[:, 1]) - 0.5, atol=1e-6)
    a, b = mi.Vector3f(-0.5, 0.1, 0.0), mi.Vector3f(0.7, -0.2, 0.3)
    d = np.array(op.sd_capsule(p, a, b, 0.25))
    A, B = np.array([-0.5, 0.1, 0.0]), np.array([0.7, -0.2, 0.3])
    h = np.clip(((P - A) @ (B - A)) / ((B - A) @ (B - A)), 0, 1)
    ref = np.linalg.norm(P - (A + h[:, None] * (B - A)), axis=1) - 0.25
    assert np.allclose(d, ref, atol=1e-5)
    d = np.array(op.sd_segment_z(p, 0.4, 0.1))
    z = P[:, 2] - np.clip(P[:, 2], -0.4, 0.4)
    assert np.allclose(d, np.sqrt(P[:, 0] ** 2 + P[:, 1] ** 2 + z ** 2) - 0.1, atol=1e-5)


@pytest.mark.parametrize("half_angle", [0.2, 1.0, math.pi / 2, 2.5, math.pi])
def test_wedge_exact(F, half_angle):
    dr, mi = F
    P = rand_points(3000, 1.0, seed=3)[:, :2]
    d = np.array(op.sd_wedge(mi.Vector2f(mi.Float(P[:, 0]), mi.Float(P[:, 1])), half_angle))
    # brute force: distance to the two boundary rays, sign from the angle
    ref = []
    for x, y in P:
        best = np.inf
        for s in (1, -1):
            u = np.array([math.cos(s * half_angle), math.sin(s * half_angle)])
            t = max(0.0, x * u[0] + y * u[1])
            best = min(best, math.hypot(x - t * u[0], y - t * u[1]))
        inside = abs(math.atan2(y, x)) <= half_angle
        ref.append(-best if inside else best)
    assert np.allclose(d, ref, atol=2e-5)


def test_onion_and_booleans(F):
    dr, mi = F
    P = rand_points(1000, 2.0, seed=1)
    p = vec3(mi, P)
    r = np.linalg.norm(P, axis=1)
    sphere = dr.norm(p) - 1.0
    assert np.allclose(np.array(op.op_onion(sphere, 0.2)), np.abs(r - 1.0) - 0.1, atol=1e-6)
    a, b = dr.norm(p) - 1.0, p.x
    assert np.allclose(np.array(op.op_union(a, b)), np.minimum(r - 1, P[:, 0]))
    assert np.allclose(np.array(op.op_intersection(a, b)), np.maximum(r - 1, P[:, 0]))
    assert np.allclose(np.array(op.op_subtraction(a, b)), np.maximum(r - 1, -P[:, 0]))


@pytest.mark.parametrize("rate,radius", [(1.0, 1.0), (10.0, 1.0), (25.0, 0.4), (-7.0, 2.0)])
def test_twist_lipschitz_factor_bounds_the_stretch(F, rate, radius):
    """|q(p1) - q(p2)| <= L(k, r) |p1 - p2| for nearby point pairs inside the cylinder of radius r,
    and the bound is tight (some pair gets close to it)."""
    dr, mi = F
    rng = np.random.default_rng(7)
    n = 20000
    rr = radius * np.sqrt(rng.uniform(0, 1, n))
    th = rng.uniform(0, 2 * np.pi, n)
    P = np.stack([rr * np.cos(th), rr * np.sin(th), rng.uniform(-1, 1, n)], 1).astype(np.float32)
    D = rng.normal(size=(n, 3)).astype(np.float32)
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    h = 1e-3 * radius
    q1 = mi.Vector3f(*op.op_twist(vec3(mi, P), rate))
    q2 = mi.Vector3f(*op.op_twist(vec3(mi, P + h * D), rate))
    stretch = np.array(dr.norm(q2 - q1)) / h
    L = op.twist_lipschitz(rate, radius * (1 + 1e-3))
    assert stretch.max() <= L * 1.001
    assert stretch.max() >= 0.9 * op.twist_lipschitz(rate, radius)


def test_polar_repeat_exact_for_cylinders(F):
    """Nearest polar copy by angle = nearest copy: matches brute force over all copies."""
    dr, mi = F
    P = rand_points(4000, 1.5, seed=2)[:, :2]
    n, orbit, rc = 7, 0.8, 0.2
    ang = 2 * np.pi * np.arange(n) / n
    sector = float(2 * np.pi / n)
    for turn in (None, 0.7, -23.0):
        _, qx, qy, _ = op.op_polar_repeat(mi.Float(P[:, 0]), mi.Float(P[:, 1]), 1 / sector, sector, turn or 0.0)
        d = np.array(dr.sqrt(dr.square(qx - orbit) + dr.square(qy)) - rc)
        C = orbit * np.stack([np.cos(ang + (turn or 0.0)), np.sin(ang + (turn or 0.0))], 1)
        dist = np.linalg.norm(P[:, None, :] - C[None], axis=2) - rc
        assert np.allclose(d, dist.min(1), atol=1e-5)
        # the neighbour is the second nearest; the rest bound is below every other copy
        _, _, _, res = op.op_polar_repeat(mi.Float(P[:, 0]), mi.Float(P[:, 1]), 1 / sector, sector, turn or 0.0)
        _, bx, by = op.polar_neighbour(qx, qy, res, float(np.cos(sector)), float(np.sin(sector)))
        db = np.array(dr.sqrt(dr.square(bx - orbit) + dr.square(by)) - rc)
        assert np.allclose(db, np.sort(dist, 1)[:, 1], atol=1e-5)
        rest = np.array(op.polar_rest_bound(mi.Float(np.linalg.norm(P, axis=1)), float(np.cos(min(sector, np.pi))), orbit, rc))
        assert np.all(rest <= np.sort(dist, 1)[:, 2] + 1e-5)


def test_limited_repeat_brackets_and_clamps(F):
    dr, mi = F
    x = mi.Float([-3.0, 0.1, 0.74, 1.26, 2.6, 50.0])
    i0, i1 = op.op_limited_repeat(x, 0.5, 0.0, 5.0)
    assert list(np.array(i0)) == [0, 0, 0, 2, 4, 5]
    assert list(np.array(i1)) == [0, 0, 1, 3, 5, 5]
    assert op.limited_repeat_rest_bound(0.5, 0.2) == pytest.approx(0.3)
