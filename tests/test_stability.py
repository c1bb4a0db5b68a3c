"""Stability suite: stiff / extreme yarns, views and scales against a brute-force truth.

Fast (CI): a few cases at small images, the truth checked against an analytic surface, and each gate
of the truth comparison tripped by a planted defect. ``-m slow``: every case of
``mitsuba_fabric.jobs.reference.stability.CASES``, every check, no expected failures.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mitsuba_fabric.jobs.reference import stability as S

SMALL = (16, 12)
# fast (CI) cases and the checks run on them (the stiff ply4_fibre_m20 case is the planted-defect
# fixture below); the slow tests run every check on every case at the case's own image size
FAST = {"fibres_1": ("truth",),
        "cover_bandwidth_1": ("truth",)}


def small(name, res=SMALL):
    return dataclasses.replace(S.CASES_BY_NAME[name], res=res)


@pytest.mark.parametrize("name", list(FAST))
def test_fast_case(mi, name):
    r = S.run_case(small(name), checks=FAST[name])
    failed = {k: v for k, v in r.items() if isinstance(v, dict) and not v.get("passed", True)}
    assert r["passed"], failed


@pytest.mark.slow
@pytest.mark.parametrize("name", [c.name for c in S.CASES])
def test_slow_case(mi, name):
    r = S.run_case(S.CASES_BY_NAME[name])
    failed = {k: v for k, v in r.items() if isinstance(v, dict) and not v.get("passed", True)}
    assert r["passed"], failed


# ---- the truth itself --------------------------------------------------------------------------
def _ellipse_scene(a=0.3, b=0.1, res=(32, 24)):
    case = S.Case("ellipse", "", {"radius_width": a, "radius_height": b}, S.View(eye=(0.4, -0.6, 0.5)),
                  spacing=1.0, res=res)
    fab = S._set_prop(S.fabric_xml(case, (1, 1), weft_visible=False, crimp=0.0), "weft.spacing", 4.0)
    cam = S._cam(case.view, (0.0, 0.0, 0.0))
    return S.load(S.scene_xml(case, fab, [cam])), cam


def test_truth_matches_an_analytic_elliptic_cylinder(mi):
    """The brute-force truth of a straight elliptical yarn (x^2/a^2 + z^2/b^2 = 1, along y) against
    the analytic ray/cylinder intersection (a quadratic) and the analytic normal."""
    import drjit as dr
    a, b = 0.3, 0.1
    scene, _ = _ellipse_scene(a, b)
    truth = S.truth_trace(scene)
    sensor = scene.sensors()[0]
    w, h = sensor.film().crop_size()
    idx = dr.arange(mi.UInt32, w * h)
    pos = mi.Point2f((mi.Float(idx % w) + 0.5) / w, (mi.Float(idx // w) + 0.5) / h)
    ray, _ = sensor.sample_ray_differential(0.0, 0.5, pos, mi.Point2f(0.5, 0.5))
    O = np.stack([np.array(ray.o.x), np.array(ray.o.y), np.array(ray.o.z)], 1).astype(np.float64)
    D = np.stack([np.array(ray.d.x), np.array(ray.d.y), np.array(ray.d.z)], 1).astype(np.float64)
    A = (D[:, 0] / a) ** 2 + (D[:, 2] / b) ** 2
    B = 2 * (O[:, 0] * D[:, 0] / a ** 2 + O[:, 2] * D[:, 2] / b ** 2)
    C = (O[:, 0] / a) ** 2 + (O[:, 2] / b) ** 2 - 1
    disc = B * B - 4 * A * C
    t = (-B - np.sqrt(np.maximum(disc, 0))) / (2 * A)
    P = O + t[:, None] * D
    hit = (disc > 0) & (np.abs(P[:, 1]) < 1.9)              # the yarn runs 4 mm along y
    th = truth["hit"].ravel()
    # pixels within a grazing 1e-4 of the silhouette may differ by float rounding
    graze = (disc > 0) & (disc < 1e-4 * B * B)
    assert ((th != hit) & ~graze).sum() == 0
    both = th & hit
    assert both.sum() > 100
    assert np.abs(truth["depth"].ravel()[both] - t[both]).max() < 1e-4 * b
    na = np.stack([P[:, 0] / a ** 2, np.zeros(len(P)), P[:, 2] / b ** 2], 1)
    assert np.percentile(S._angle_deg(truth["normal"].reshape(-1, 3)[both], na[both]), 99) < 0.05


# ---- each gate fails on a planted defect -------------------------------------------------------
@pytest.fixture(scope="module")
def stiff(mi):
    """The stiff ply-4 / fibre-(-20) case at a small image: scene, default tracer AOVs, truth."""
    case = small("ply4_fibre_m20", res=(24, 18))
    counts, centre = S._main_view(case)
    scene = S.load(S.scene_xml(case, S.fabric_xml(case, counts), [S._cam(case.view, centre)]))
    good = S.trace_aovs(scene)
    truth = S.truth_trace(scene)
    r = S.compare_to_truth(good, truth, int(good["exhausted"].sum()), _nonfinite(good))
    assert r["passed"], r
    return scene, good, truth


def _nonfinite(aovs):
    return sum(int((~np.isfinite(v)).sum()) for v in aovs.values() if v.dtype != bool)


def test_missed_gate_catches_a_tracer_without_the_inside_predicate(stiff, monkeypatch):
    """An unsigned distance (|f|) loses inside/outside: over-relaxed steps that land inside a yarn
    go on through it, and the sign march never sees a crossing."""
    from mitsuba_fabric.field import ops
    from mitsuba_fabric.tracing import segment
    real = segment.sphere_trace

    def unsigned(distance, o, d, t0, t1, eps, cone, max_steps, relaxation, active, lipschitz=1.0, march_step=None, **kw):
        return real(lambda p: ops.abs(distance(p)), o, d, t0, t1, eps, cone, max_steps, 1.5, active,
                    lipschitz=lipschitz, march_step=march_step, **kw)
    monkeypatch.setattr(segment, "sphere_trace", unsigned)
    scene, _, truth = stiff
    bad = S.trace_aovs(scene)
    r = S.compare_to_truth(bad, truth, int(bad["exhausted"].sum()), _nonfinite(bad))
    assert "missed" in r["failed_gates"], r


def test_overshooting_steps_are_caught_by_the_depth_gate(stiff):
    scene, _, truth = stiff
    bad = S.trace_aovs(scene, relaxation=4.0)       # steps four times the safe distance
    r = S.compare_to_truth(bad, truth, int(bad["exhausted"].sum()), _nonfinite(bad))
    assert "depth" in r["failed_gates"], r


def _budget_as_hit(monkeypatch, budget):
    """The former rule: a ray that spends ``max_steps`` is a hit where it stands (no sign march)."""
    from mitsuba_fabric.tracing import segment
    real = segment.sphere_trace

    def legacy(distance, o, d, t0, t1, eps, cone, max_steps, relaxation, active, lipschitz=1.0, march_step=None, **kw):
        hit, t, steps, exhausted = real(distance, o, d, t0, t1, eps, cone, budget, relaxation, active,
                                        lipschitz=lipschitz, march_step=None, **kw)
        return hit | exhausted, t, steps, exhausted & False
    monkeypatch.setattr(segment, "sphere_trace", legacy)


def test_phantom_gate_catches_budget_as_hit(stiff, monkeypatch):
    scene, _, truth = stiff
    _budget_as_hit(monkeypatch, 24)
    bad = S.trace_aovs(scene)
    r = S.compare_to_truth(bad, truth, int(bad["exhausted"].sum()), _nonfinite(bad))
    assert "phantom" in r["failed_gates"], r


def test_exhausted_gate_catches_unresolved_rays(stiff, monkeypatch):
    """Sign march disabled and a small budget: rays are reported exhausted (not hits) and gated."""
    from mitsuba_fabric.tracing import segment
    real = segment.sphere_trace

    def no_march(distance, o, d, t0, t1, eps, cone, max_steps, relaxation, active, lipschitz=1.0, march_step=None, **kw):
        return real(distance, o, d, t0, t1, eps, cone, 24, relaxation, active, lipschitz=lipschitz, march_step=None,
                    **kw)
    monkeypatch.setattr(segment, "sphere_trace", no_march)
    scene, _, truth = stiff
    bad = S.trace_aovs(scene)
    assert bad["exhausted"].sum() > 0
    # every unresolved camera ray is labelled so in the AOVs (whatever it met behind that segment)
    from mitsuba_fabric.tracing.scene_tracer import COMPONENT_UNRESOLVED
    assert (bad["component"][bad["exhausted"]] == COMPONENT_UNRESOLVED).all()
    r = S.compare_to_truth(bad, truth, int(bad["exhausted"].sum()), _nonfinite(bad))
    assert "exhausted" in r["failed_gates"], r


def test_depth_gate_catches_a_shifted_truth_and_a_footprint_band(stiff):
    scene, good, truth = stiff
    shifted = dict(truth, depth=truth["depth"] + 0.5 * truth["feature_world"] * truth["hit"])
    assert "depth" in S.compare_to_truth(good, shifted)["failed_gates"]
    band = S.trace_aovs(scene, footprint=8.0)       # stops up to 8 pixel footprints early
    assert "depth" in S.compare_to_truth(band, truth)["failed_gates"]


def test_normal_gate_catches_a_rotated_truth(stiff):
    _, good, truth = stiff
    n = truth["normal"]
    c, s = np.cos(np.radians(5.0)), np.sin(np.radians(5.0))
    rot = np.stack([c * n[..., 0] - s * n[..., 1], s * n[..., 0] + c * n[..., 1], n[..., 2]], -1)
    r = S.compare_to_truth(good, dict(truth, normal=rot))
    assert r["failed_gates"] == ["normal"], r


def test_nonfinite_gate_catches_a_degenerate_gradient(stiff, monkeypatch):
    from mitsuba_fabric.field.ops import Vec3
    from mitsuba_fabric.tracing import segment
    scene, _, truth = stiff
    real = segment.project_to_surface

    def zero_gradient(*args):
        p, g = real(*args)
        return p, Vec3(0.0 * g.x, 0.0 * g.y, 0.0 * g.z)
    monkeypatch.setattr(segment, "project_to_surface", zero_gradient)
    bad = S.trace_aovs(scene)
    r = S.compare_to_truth(bad, truth, int(bad["exhausted"].sum()), _nonfinite(bad))
    assert "nonfinite" in r["failed_gates"], r


# ---- the other checks ------------------------------------------------------------------------
@pytest.mark.slow
def test_bandwidth_0_cover_is_no_cover(mi):
    case = small("cover_bandwidth_0")
    bare = {k: v for k, v in case.yarn.items() if not k.startswith("cover")}
    cam = S._cam(case.view, (0.0, 0.0, 0.0))
    a = S.trace_aovs(S.load(S.scene_xml(case, S.fabric_xml(case, case.counts), [cam])))
    b = S.trace_aovs(S.load(S.scene_xml(case, S.fabric_xml(case, case.counts, yarn=bare), [cam])))
    for k in ("depth", "normal", "component", "yarn_index"):
        assert np.array_equal(a[k], b[k]), k


@pytest.mark.slow
def test_translation_check_sees_a_one_yarn_offset(mi):
    """Shifting the far-corner camera by one yarn (not a weave period) must break the agreement."""
    case = small("fibres_1")
    s = case.spacing
    ja, ia = S.BIG[0] // 2, S.BIG[1] // 2
    pa = (*S._crossing_xy(ja, ia, S.BIG, s), 0.0)
    pb = (*S._crossing_xy(S.BIG[0] - 11, ia + 1000, S.BIG, s), 0.0)      # odd end offset: plain weave inverts
    scene = S.load(S.scene_xml(case, S.fabric_xml(case, S.BIG), [S._cam(case.view, pa), S._cam(case.view, pb)]))
    r = S.compare_aovs(S.trace_aovs(scene, 0, **S.TIGHT_TRACER), S.trace_aovs(scene, 1, **S.TIGHT_TRACER))
    assert r["normal_deg_p95"] > 10 * S.TOL["translation_normal_p95_deg_max"] or r["iou"] < 0.9, r


@pytest.mark.slow
def test_mirror_check_needs_the_mirror(mi):
    r = S.check_mirror(small("fibres_1"))
    assert r["passed"]
    assert r["unmirrored_normal_deg_p95"] > 20.0, "S and Z yarns look alike: the S/Z check would be vacuous"


def _precision_warnings(case, counts):
    """FabricPrecisionWarning messages raised when the tracer for ``case``'s yarns in a fabric of
    ``counts`` is built (no kernel is compiled)."""
    import warnings
    from mitsuba_fabric.tracing.registry import fabrics_in
    from mitsuba_fabric.tracing.scene_tracer import SceneTracer
    from mitsuba_fabric.tracing.segment import FabricPrecisionWarning
    scene = S.load(S.scene_xml(case, S.fabric_xml(case, counts), [S._cam(case.view, (0, 0, 0))]))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", FabricPrecisionWarning)
        SceneTracer(fabrics_in(scene))
    return [str(w.message) for w in caught if issubclass(w.category, FabricPrecisionWarning)]


@pytest.mark.parametrize("name", ["far_corner", "twist_radius_10", "fibre_twist_radius_10", "fibres_64"])
def test_large_fabrics_need_no_precision_warning(mi, name):
    """Normals are taken in coordinates local to the crossing at the hit, so their step depends on
    the cell, not on the fabric's extent: the stiff and fine yarns warn neither in the 8192 x 5346
    fabric nor in a 5 x 5 one (their normal gates apply everywhere)."""
    case = S.CASES_BY_NAME[name]
    assert _precision_warnings(case, S.BIG) == []
    assert _precision_warnings(case, case.counts) == []


def test_precision_limit_is_warned_where_cells_are_coarse_for_the_detail(mi):
    """The warning follows the numerics: the normal step is 1e-3 of the normal scale but at least 16
    float32 ulps of the crossing cell (0.5 mm here), and it warns beyond a tenth of the normal
    scale -- 64 fibres at 2000 turns/mm (creases 7.8e-6 mm apart) warn, at 200 turns/mm not."""
    base = S.CASES_BY_NAME["fibres_64"]
    fine = dataclasses.replace(base, yarn={**base.yarn, "fibre_twist": 2000.0})
    coarse = dataclasses.replace(base, yarn={**base.yarn, "fibre_twist": 200.0})
    w = _precision_warnings(fine, fine.counts)
    assert len(w) == 1 and "crossing cells" in w[0] and "unreliable" in w[0] and "normal scale" in w[0], w
    assert _precision_warnings(coarse, coarse.counts) == []


def test_translation_check_fails_with_absolute_coordinates(mi, monkeypatch):
    """Planted defect: the tracer marches in fabric-frame coordinates again (anchored at the centre
    crossing, no re-anchoring at the hit). At x ~ 2000 mm its points round to 1.2e-4 mm, coarser
    than the 2.2 um creases of the stiff yarn and than its normal step: the translation check fails."""
    from mitsuba_fabric.field.fabric import FabricField

    def centre_cell(self, p):
        import mitsuba as mi
        zero = 0 * mi.Int32(p.x)
        return (zero + self.desc.warp.count // 2, zero + self.desc.weft.count // 2)
    monkeypatch.setattr(FabricField, "cell_of", centre_cell)
    monkeypatch.setattr(FabricField, "cell_step", lambda self, p, cell: (cell, p))
    r = S.check_translation(small("fibre_twist_radius_10", res=(12, 9)))
    assert not r["passed"], r
    assert r["normal_deg_p95"] > S.TOL["translation_normal_p95_deg_max"] or \
        r["depth_rel_p99"] > S.TOL["translation_depth_rel_p99_max"], r


def test_translation_check_passes_on_the_stiff_yarn(mi):
    """The same check without the defect (cell-local coordinates): the far patch is the centre
    patch, up to float32 round-off of the local coordinates."""
    r = S.check_translation(small("fibre_twist_radius_10", res=(12, 9)))
    assert r["passed"] and "precision_limit" not in r, r
