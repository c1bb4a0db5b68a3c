"""Sphere tracer against a brute-force dense march on stiff fabrics: no missed hits, no early stops."""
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


@pytest.mark.parametrize("case", sorted(CASES))
def test_no_missed_hits_against_dense_march(mi, case):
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
    hit, t_hit, steps = sphere_trace(F.distance, o, d, dr.maximum(t0, 0.0), t1, eps, 0.0, 4096, 0.95, True)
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
    hit, t, _ = sphere_trace(F.distance, o, d, mi.Float(0.0), mi.Float(1.0), 1e-6, 0.0, 1000, 0.95, True)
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
    hit, t, _ = sphere_trace(F.distance, o, d, mi.Float(0.0), mi.Float(0.5), 1e-6, 0.0, 4096, 0.95, True)
    assert not np.array(hit).any()
