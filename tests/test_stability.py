"""Stability suite: stiff / extreme yarns, views and scales.

Fast (CI): a subset of the cases, plus checks that each stability check can fail (an overshooting
tracer is caught, a translation by a non-period is caught, the S/Z test needs the mirror).
``-m slow``: every case of ``mitsuba_fabric.jobs.reference.stability.CASES``.
"""
from __future__ import annotations

import numpy as np
import pytest

from mitsuba_fabric.jobs.reference import stability as S

# fast (CI) cases and the checks run on them; the slow tests run every check on every case
FAST = {"fibres_1": ("finite_missed", "translation"),          # mirror: test_mirror_check_needs_the_mirror
        "cover_bandwidth_1": ("finite_missed",),
        "far_corner": ("finite_missed", "translation"),
        "scale_tiny": ("scale",)}
# Cases that fail on the current core; each reason is a finding reported in docs/validation.md.
KNOWN = {
    "twist_radius_10": "translation: float32 twist phase at ~2000 mm from the fabric centre",
    "flat_ribbon": "translation: field differs by up to 20 % of R2 at the far corner",
    "fibres_64": "translation: fibre radius 4.7 um is 20 ulps of the far-corner coordinates",
    "fibre_closeup": "translation: depth differs by ~1 % at fibre scale near the far corner",
}


@pytest.mark.parametrize("name", list(FAST))
def test_fast_case(mi, name):
    r = S.run_case(S.CASES_BY_NAME[name], checks=FAST[name])
    failed = {k: v for k, v in r.items() if isinstance(v, dict) and not v.get("passed", True)}
    assert r["passed"], failed


@pytest.mark.slow
@pytest.mark.parametrize("name", [c.name for c in S.CASES])
def test_slow_case(mi, name, request):
    if name in KNOWN:
        request.applymarker(pytest.mark.xfail(reason=KNOWN[name], strict=False))
    r = S.run_case(S.CASES_BY_NAME[name])
    failed = {k: v for k, v in r.items() if isinstance(v, dict) and not v.get("passed", True)}
    assert r["passed"], failed


def test_bandwidth_0_cover_is_no_cover(mi):
    case = S.CASES_BY_NAME["cover_bandwidth_0"]
    bare = {k: v for k, v in case.yarn.items() if not k.startswith("cover")}
    cam = S._cam(case.view, (0.0, 0.0, 0.0))
    a = S.trace_aovs(S.load(S.scene_xml(case, S.fabric_xml(case, case.counts), [cam])))
    b = S.trace_aovs(S.load(S.scene_xml(case, S.fabric_xml(case, case.counts, yarn=bare), [cam])))
    for k in ("depth", "normal", "component", "yarn_index"):
        assert np.array_equal(a[k], b[k]), k


def test_missed_hit_check_catches_an_overshooting_tracer(mi):
    case = S.CASES_BY_NAME["fibres_1"]
    scene = S.load(S.scene_xml(case, S.fabric_xml(case, case.counts), [S._cam(case.view, (0, 0, 0))]))
    feature = S._feature(S._desc_from(scene))
    cons = S.trace_aovs(scene, **S.CONSERVATIVE_TRACER)
    ok = S.missed_hits(S.trace_aovs(scene), cons, feature)
    bad = S.missed_hits(S.trace_aovs(scene, relaxation=4.0), cons, feature)
    assert ok["missed"] + ok["stepped_through"] == 0
    assert bad["missed"] + bad["stepped_through"] > 20, bad


def test_translation_check_sees_a_one_yarn_offset(mi):
    """Shifting the far-corner camera by one yarn (not a weave period) must break the agreement."""
    case = S.CASES_BY_NAME["fibres_1"]
    s = case.spacing
    ja, ia = S.BIG[0] // 2, S.BIG[1] // 2
    pa = (*S._crossing_xy(ja, ia, S.BIG, s), 0.0)
    pb = (*S._crossing_xy(S.BIG[0] - 11, ia + 1000, S.BIG, s), 0.0)      # odd end offset: plain weave inverts
    scene = S.load(S.scene_xml(case, S.fabric_xml(case, S.BIG), [S._cam(case.view, pa), S._cam(case.view, pb)]))
    r = S.compare_aovs(S.trace_aovs(scene, 0, **S.TIGHT_TRACER), S.trace_aovs(scene, 1, **S.TIGHT_TRACER))
    assert r["normal_deg_p95"] > 10 * S.TOL["translation_normal_p95_deg_max"] or r["iou"] < 0.9, r


def test_mirror_check_needs_the_mirror(mi):
    r = S.check_mirror(S.CASES_BY_NAME["fibres_1"])
    assert r["passed"]
    assert r["unmirrored_normal_deg_p95"] > 20.0, "S and Z yarns look alike: the S/Z check would be vacuous"
