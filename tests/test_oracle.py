"""Tests for the regression oracle (mitsuba_fabric.oracle): Z-test calibration and power,
metrics against hand-computed values, AOV checks, the compare CLI and its exit codes."""
from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

import colour  # noqa: F401  (hard dependencies: fail, do not skip, when missing)
import flip_evaluator
import OpenEXR  # noqa: F401

from mitsuba_fabric import imageio as mio  # noqa: E402
from mitsuba_fabric.imageio import Layers  # noqa: E402
from mitsuba_fabric.oracle import compare as C  # noqa: E402
from mitsuba_fabric.oracle import metrics as M  # noqa: E402
from mitsuba_fabric.oracle.ztest import (  # noqa: E402
    _betainc_reg, normal_critical_value, normal_two_sided_p, sidak_alpha,
    student_t_two_sided_p, variance_of_mean_from_moments, variance_of_mean_from_passes, ztest)

H, W = 48, 64


# --------------------------------------------------------------------------------------------
# Synthetic "fabric": smooth warp/weft yarn profiles (period 8 px), per-yarn colours and a thin
# bright (HDR) specular stripe.  Point-sampled analytically so it can be shifted by sub-pixels.
# --------------------------------------------------------------------------------------------
def fabric(dx: float = 0.0, stripe: bool = True) -> np.ndarray:
    y, x = np.mgrid[0:H, 0:W].astype(np.float64) + 0.5
    x = x + dx
    warp = 0.5 + 0.5 * np.cos(2 * np.pi * x / 8.0)
    weft = 0.5 + 0.5 * np.cos(2 * np.pi * y / 8.0)
    over = (np.floor(x / 8) + np.floor(y / 8)) % 2          # which yarn is on top
    prof = np.where(over > 0, warp, weft)
    base = np.where(over[..., None] > 0, [0.55, 0.30, 0.12], [0.20, 0.28, 0.50])
    img = base * (0.15 + 0.85 * prof[..., None] ** 1.5)
    if stripe:
        img = img + 2.0 * np.exp(-((x - 37.0) / 1.2) ** 2)[..., None] * np.array([1.0, 0.95, 0.85])
    return img


def noisy(truth, rel, rng, abs_=1e-3):
    """Gaussian pixel noise with sigma = rel*value + abs_; returns (image, variance)."""
    sig = rel * np.abs(truth) + abs_
    return truth + rng.normal(size=truth.shape) * sig, sig ** 2


REL_REF, REL_CAND = 0.003, 0.006     # a high-spp reference, a moderate-spp candidate


def _pair(rng, cand_truth=None):
    t = fabric()
    r, rv = noisy(t, REL_REF, rng)
    c, cv = noisy(t if cand_truth is None else cand_truth, REL_CAND, rng)
    return c, cv, r, rv


# --------------------------------------------------------------------------------------------
# Distribution helpers
# --------------------------------------------------------------------------------------------
def test_sidak_and_critical_values():
    assert sidak_alpha(0.01, 1) == pytest.approx(0.01)
    a = sidak_alpha(0.01, 10_000)
    assert (1 - a) ** 10_000 == pytest.approx(0.99, rel=1e-9)
    assert normal_critical_value(0.05) == pytest.approx(1.959963985, abs=1e-8)
    assert normal_two_sided_p(np.array([1.959963985]))[0] == pytest.approx(0.05, rel=1e-8)
    assert normal_two_sided_p(np.array([10.0]))[0] == pytest.approx(1.523970e-23, rel=1e-5)


def test_student_t_pvalues_match_scipy_and_fallback():
    from scipy import stats
    t = np.array([0.0, 0.5, 2.0, 5.0, 10.0, 40.0])
    nu = np.array([1.0, 3.0, 7.5, 15.0, 63.0, 200.0])
    ref = 2 * stats.t.sf(t, nu)
    np.testing.assert_allclose(student_t_two_sided_p(t, nu), ref, rtol=1e-9)
    # the numpy continued-fraction path used when scipy is absent
    np.testing.assert_allclose(_betainc_reg(nu / 2, 0.5, nu / (nu + t * t)), ref, rtol=1e-8)
    assert student_t_two_sided_p(np.array([3.0]), np.array([np.inf]))[0] == \
        pytest.approx(2 * stats.norm.sf(3.0), rel=1e-12)


def test_pvalues_without_scipy(monkeypatch):
    """The pure-numpy fallbacks (used when scipy is not installed) give the same p-values."""
    t = np.array([0.3, 2.5, 6.0, 12.0])
    nu = np.array([2.0, 7.0, 30.5, np.inf])
    with_scipy_t = student_t_two_sided_p(t, nu)
    with_scipy_n = normal_two_sided_p(t)
    monkeypatch.setitem(sys.modules, "scipy.special", None)   # makes the import fail
    np.testing.assert_allclose(student_t_two_sided_p(t, nu), with_scipy_t, rtol=1e-8)
    np.testing.assert_allclose(normal_two_sided_p(t), with_scipy_n, rtol=1e-12)


def test_variance_helpers():
    rng = np.random.default_rng(3)
    passes = rng.normal(2.0, 0.5, size=(16, 4, 5))
    m, v, dof = variance_of_mean_from_passes(passes)
    assert dof == 15
    np.testing.assert_allclose(m, passes.mean(0))
    np.testing.assert_allclose(v, passes.var(0, ddof=1) / 16)
    samples = rng.exponential(size=(64, 4, 5))
    v2 = variance_of_mean_from_moments(samples.mean(0), (samples ** 2).mean(0), 64)
    np.testing.assert_allclose(v2, samples.var(0, ddof=1) / 64, rtol=1e-10)
    with pytest.raises(ValueError):
        variance_of_mean_from_moments(samples.mean(0), (samples ** 2).mean(0), 1)


# --------------------------------------------------------------------------------------------
# Z-test calibration: honest renders pass at the expected false-alarm rate
# --------------------------------------------------------------------------------------------
def test_ztest_false_alarm_rate_known_variance():
    rng = np.random.default_rng(20240501)
    fails = {0.01: 0, 0.5: 0}
    for _ in range(50):
        c, cv, r, rv = _pair(rng)
        for a in fails:
            ok, pmin, d = ztest(c, r, rv, cv, alpha=a, rel_tol=0.0, abs_var_floor=0.0)
            fails[a] += not ok
            assert 0.0 <= pmin <= 1.0 and d["n_tests"] == H * W * 3
    # alpha is the family-wise false-alarm rate: ~0.5 of 50 expected at 0.01 ...
    assert fails[0.01] <= 3
    # ... and ~25 of 50 at 0.5, which shows the correction is calibrated, not just conservative.
    assert 14 <= fails[0.5] <= 36


def test_ztest_estimated_variance_needs_dof():
    """8-pass variance estimates: Student-t (dof=7) keeps alpha; a naive normal Z does not."""
    rng = np.random.default_rng(7)
    t = fabric()
    P = 8
    with_dof = without = 0
    for _ in range(50):
        rp = t + rng.normal(size=(P,) + t.shape) * (REL_REF * t + 1e-3) * math.sqrt(P)
        cp = t + rng.normal(size=(P,) + t.shape) * (REL_CAND * t + 1e-3) * math.sqrt(P)
        rm, rv, rd = variance_of_mean_from_passes(rp)
        cm, cv, cd = variance_of_mean_from_passes(cp)
        with_dof += not ztest(cm, rm, rv, cv, reference_dof=rd, candidate_dof=cd,
                              rel_tol=0, abs_var_floor=0).passed
        without += not ztest(cm, rm, rv, cv, rel_tol=0, abs_var_floor=0).passed
    assert with_dof <= 3
    assert without >= 25


def test_ztest_skewed_monte_carlo_samples_from_moments():
    """Exponentially distributed samples (skewed, like MC radiance), variance from moments.

    Skewness makes the far tails heavier than normal, so the false-alarm rate exceeds alpha a
    little (measured ~3.7 % over 300 trials at these settings, nominal 1 %); see docs/oracle.md.
    """
    rng = np.random.default_rng(11)
    t = 0.05 + fabric()[:12, :12]
    rs, cs = 2048, 512                  # reference and candidate spp
    fails = 0
    for _ in range(50):
        r = rng.exponential(size=(rs,) + t.shape) * t
        c = rng.exponential(size=(cs,) + t.shape) * t
        rm, cm = r.mean(0), c.mean(0)
        rv = variance_of_mean_from_moments(rm, (r * r).mean(0), rs)
        cv = variance_of_mean_from_moments(cm, (c * c).mean(0), cs)
        fails += not ztest(cm, rm, rv, cv, reference_dof=rs - 1, candidate_dof=cs - 1,
                           rel_tol=0, abs_var_floor=0).passed
    assert fails <= 5
    # the same samples with a 3 % bias are caught
    assert not ztest(cm * 1.03, rm, rv, cv, reference_dof=rs - 1, candidate_dof=cs - 1).passed


# --------------------------------------------------------------------------------------------
# Z-test power: planted defects are flagged (while the honest pair in the same setting passes)
# --------------------------------------------------------------------------------------------
DEFECTS = {
    "colour_shift_5pct": lambda: fabric() * np.array([1.05, 1.0, 1.0]),
    "srgb_linear_mixup": lambda: mio.srgb_oetf(fabric()),      # encoded values written as linear
    "half_pixel_shift": lambda: fabric(dx=0.5),
    "removed_bright_stripe": lambda: fabric(stripe=False),
}


def test_honest_pair_passes_everything():
    rng = np.random.default_rng(1)
    c, cv, r, rv = _pair(rng)
    assert ztest(c, r, rv, cv).passed
    rep = C.compare_images({"rgb": c, "variance": cv}, {"rgb": r, "variance": rv})
    assert rep.passed, rep.summary()
    assert {ch.name for ch in rep.checks} >= {"ztest_p_value_min", "ztest_image_p_value_min"}
    # with the Z-test deciding, the noise-sensitive metrics are reported, not gated
    assert {r["name"] for r in rep.metrics["reported_not_gated"]} >= {"psnr", "relmse", "relmse_excess",
                                                                     "deltae2000_mean", "flip_mean"}


@pytest.mark.parametrize("defect", sorted(DEFECTS))
def test_planted_defect_flagged(defect):
    rng = np.random.default_rng(2)
    c, cv, r, rv = _pair(rng, cand_truth=DEFECTS[defect]())
    ok, pmin, d = ztest(c, r, rv, cv)
    assert not ok and pmin < d["alpha_per_test"] and d["n_failed"] >= 1
    rep = C.compare_images({"rgb": c, "variance": cv}, {"rgb": r, "variance": rv})
    assert not rep.passed
    assert "ztest_p_value_min" in [ch.name for ch in rep.failed_checks]
    if defect == "removed_bright_stripe":     # the failures are where the stripe was
        cols = np.nonzero(d["failed"].any(axis=(0, 2)))[0]
        assert cols.min() >= 33 and cols.max() <= 41


def test_ztest_nonfinite_candidate_and_input_errors():
    rng = np.random.default_rng(4)
    c, cv, r, rv = _pair(rng)
    c[3, 4, 1] = np.nan
    ok, pmin, d = ztest(c, r, rv, cv)
    assert not ok and pmin == 0.0 and d["n_nonfinite_candidate"] == 1
    with pytest.raises(ValueError, match="shape"):
        ztest(c[:-1], r, rv)
    with pytest.raises(ValueError, match="negative"):
        ztest(r, r, -rv)
    bad = r.copy()
    bad[0, 0, 0] = np.inf
    with pytest.raises(ValueError, match="reference has 1 non-finite"):
        ztest(r, bad, rv)


def test_ztest_deterministic_pixels_and_tolerance():
    r = fabric()
    zero = np.zeros_like(r)
    assert ztest(r, r, zero).passed                         # identical, zero variance
    assert ztest(r * (1 + 1e-4), r, zero).passed             # float-rounding-level difference
    assert not ztest(r * 1.01, r, zero).passed               # 1 % bias, deterministic
    assert not ztest(r * (1 + 1e-4), r, zero, rel_tol=0, abs_var_floor=0).passed
    # max_fail_fraction tolerates a few outliers (Mitsuba-style), but not many
    c = r.copy()
    c[0, :3, 0] += 1.0
    assert not ztest(c, r, zero + 1e-6).passed
    assert ztest(c, r, zero + 1e-6, max_fail_fraction=0.0025).passed
    assert not ztest(r * 1.1, r, zero + 1e-6, max_fail_fraction=0.0025).passed


# --------------------------------------------------------------------------------------------
# Metrics against hand-computed values
# --------------------------------------------------------------------------------------------
def test_psnr_relmse_hand_values():
    r = np.full((4, 4, 3), 0.5)
    c = r + 0.1
    assert M.mse(c, r) == pytest.approx(0.01)
    assert M.psnr(c, r) == pytest.approx(20.0)
    assert M.psnr(c, r, peak=2.0) == pytest.approx(20.0 + 20 * math.log10(2.0))
    assert M.relmse(c, r) == pytest.approx(0.01 / (0.25 + 0.01))
    assert M.relmse(c, r, eps=0.0) == pytest.approx(0.04)
    c2 = r.copy()
    c2[0, 0, 0] = 1.5                          # one value off by 1 out of 48
    assert M.mse(c2, r) == pytest.approx(1 / 48)
    assert M.psnr(c2, r) == pytest.approx(10 * math.log10(48))
    assert M.psnr(r, r) == math.inf and M.relmse(r, r) == 0.0


def test_delta_e2000():
    r = fabric()
    assert np.all(M.delta_e2000_map(r, r) == 0.0)
    black, white = np.zeros((2, 2, 3)), np.ones((2, 2, 3))
    # L* 0 vs 100 at mean L* 50: S_L = 1, so CIEDE2000 = 100
    np.testing.assert_allclose(M.delta_e2000_map(black, white), 100.0, atol=0.02)
    grey = np.full((1, 1, 3), 0.18)
    assert 0.3 < M.delta_e2000_map(grey * 1.02, grey)[0, 0] < 1.5


def test_flip_zero_iff_identical_and_black_reference_safe():
    r = fabric()
    for mode in ("LDR", "HDR"):
        fmap, mean = M.flip_map(r, r, mode)
        assert mean == 0.0 and fmap.shape == (H, W)
        _, mean2 = M.flip_map(r * np.array([1.05, 1, 1]), r, mode)
        assert mean2 > 0.0
    black = np.zeros_like(r)
    # flip-evaluator exits the process on an all-black HDR reference; we must not crash
    assert M.flip_map(black, black, "HDR")[1] == 0.0
    assert M.flip_map(r, black, "HDR")[1] > 0.0
    # matches flip-evaluator's own exposure selection on an ordinary image
    _, auto_mean, _ = flip_evaluator.evaluate(r.astype(np.float32), (r * 1.05).astype(np.float32),
                                              "HDR", applyMagma=False)
    assert M.flip_map(r * 1.05, r, "HDR")[1] == pytest.approx(auto_mean, rel=1e-4)


def test_aov_metrics_hand_values():
    a = np.zeros((4, 4), bool)
    b = np.zeros((4, 4), bool)
    a[:2] = True             # 8 px
    b[1:3] = True            # 8 px, overlap 4
    assert M.coverage_iou(a, b) == pytest.approx(4 / 12)
    assert M.coverage_iou(np.zeros((2, 2), bool), np.zeros((2, 2), bool)) == 1.0
    n1 = np.zeros((2, 2, 3)); n1[..., 2] = 1
    n2 = np.zeros((2, 2, 3)); n2[..., 0] = 3           # unnormalised, 90 degrees away
    np.testing.assert_allclose(M.normal_angle_error_deg(n1, n2, np.ones((2, 2), bool)), 90.0)
    d = M.depth_error(np.full((2, 2), 2.2), np.full((2, 2), 2.0), np.ones((2, 2), bool))
    np.testing.assert_allclose(d, 0.1)
    yi = np.array([[0, 1], [2, -1]], float)
    assert M.index_agreement(yi, np.array([[0, 1], [3, -1]]), yi >= 0) == pytest.approx(2 / 3)
    assert np.array_equal(M.coverage_mask({"yarn_index": yi}, "yarn_index"), yi >= 0)
    u = np.array([[0, 0xFFFFFFFF]], np.uint32)
    assert M.coverage_mask({"yarn_index": u}, "yarn_index").tolist() == [[True, False]]


def _aovs(dx=0.0):
    y, x = np.mgrid[0:H, 0:W] + 0.5
    x = x + dx
    yarn = (np.floor(x / 8) + 100 * np.floor(y / 8)).astype(np.float32)
    gap = (x % 8 < 1.0)                      # background gaps between warp yarns
    yarn[gap] = -1
    comp = np.where(gap, 0, 1 + (np.floor(x / 8) + np.floor(y / 8)) % 2).astype(np.float32)
    depth = np.where(gap, np.inf, 5.0 + 0.1 * x).astype(np.float32)
    normal = np.dstack([np.sin(x / 3), np.zeros_like(x), np.cos(x / 3)]).astype(np.float32)
    return {"yarn_index": yarn, "component": comp, "depth": depth, "normal": normal}


def test_compare_aov_checks():
    rng = np.random.default_rng(5)
    c, cv, r, rv = _pair(rng)
    ref = {"rgb": r, "variance": rv, **_aovs()}
    same = C.compare_images({"rgb": c, "variance": cv, **_aovs()}, ref, metrics=["aov"])
    assert same.passed
    aov = same.metrics["aov"]
    assert aov["coverage"]["iou"] == 1.0 and aov["yarn_index_agreement"] == 1.0
    assert aov["depth_rel_error"]["max"] == 0.0 and aov["normal_angle_deg"]["max"] == 0.0
    # geometry shifted by 3 px: coverage, yarn ids, depth and normals all disagree
    moved = C.compare_images({"rgb": c, **_aovs(dx=3.0)}, ref, metrics=["aov"])
    failed = {ch.name for ch in moved.failed_checks}
    assert failed == {"coverage_iou", "yarn_index_agreement", "depth_rel_p95",
                      "normal_angle_p95_deg"}, moved.summary()
    with pytest.raises(C.CompareInputError, match="aov"):
        C.compare_images({"rgb": c}, {"rgb": r}, metrics=["aov"])


# --------------------------------------------------------------------------------------------
# compare_images: inputs, thresholds, PNG candidates
# --------------------------------------------------------------------------------------------
def test_thresholds_parsing(tmp_path):
    th = C.parse_thresholds(["psnr_min=25,flip_mean_max=off", "relmse_eps=0.1"])
    assert th["psnr_min"] == 25.0 and th["flip_mean_max"] is None and th["relmse_eps"] == 0.1
    assert th["relmse_max"] == C.DEFAULT_THRESHOLDS["relmse_max"]
    f = tmp_path / "t.json"
    f.write_text(json.dumps({"deltae_mean_max": 2.5}))
    assert C.parse_thresholds([str(f)])["deltae_mean_max"] == 2.5
    for bad in (["nosuch=1"], ["psnr_min=abc"], ["ztest_alpha=1.5"], ["ztest_alpha=off"],
                ["psnr_min=1,oops"],
                [str(tmp_path / "missing.json")]):
        with pytest.raises(C.CompareInputError):
            C.parse_thresholds(bad)


def test_disabled_gate_is_reported_not_checked():
    rng = np.random.default_rng(6)
    c, cv, r, rv = _pair(rng, cand_truth=fabric() * 1.3)
    rep = C.compare_images({"rgb": c}, {"rgb": r}, thresholds={
        "psnr_min": None, "relmse_max": None, "deltae_mean_max": None, "deltae_p95_max": None,
        "flip_mean_max": None})
    assert rep.passed and "psnr" in rep.metrics and "ztest" in rep.skipped
    assert [ch.name for ch in rep.checks] == ["candidate_nonfinite"]


def test_compare_resolution_and_missing_inputs():
    r = fabric()
    with pytest.raises(C.CompareInputError, match="resolution mismatch.*64x48.*63x48"):
        C.compare_images({"rgb": r}, {"rgb": r[:, :-1]})
    with pytest.raises(C.CompareInputError, match="no 'rgb' layer"):
        C.compare_images({"depth": r[..., 0]}, {"rgb": r})
    with pytest.raises(C.CompareInputError, match="ztest.*variance"):
        C.compare_images({"rgb": r}, {"rgb": r}, metrics=["ztest"])
    with pytest.raises(C.CompareInputError, match="unknown metric"):
        C.compare_images({"rgb": r}, {"rgb": r}, metrics=["ssim"])


def test_compare_nonfinite_candidate_fails():
    rng = np.random.default_rng(8)
    c, cv, r, rv = _pair(rng)
    c[1, 1] = np.inf
    rep = C.compare_images({"rgb": c, "variance": cv}, {"rgb": r, "variance": rv})
    assert "candidate_nonfinite" in [ch.name for ch in rep.failed_checks]
    assert rep.metrics["candidate_nonfinite"] == 3


def test_moments_layer_with_spp_metadata():
    rng = np.random.default_rng(9)
    t = 0.05 + fabric()[:16, :16]
    spp = 1024

    def render(n):
        s = rng.exponential(size=(n,) + t.shape) * t
        return s.mean(0), (s * s).mean(0)

    rm, rm2 = render(spp)
    ref = Layers({"rgb": rm, "m2": rm2}, metadata={"spp": str(spp)})
    # deterministic candidate (e.g. a noise-free port) equal to the expected value: passes
    rep = C.compare_images({"rgb": t}, ref, metrics=["ztest"])
    assert rep.passed and "moments" in rep.metrics["ztest"]["reference_variance"]
    assert not C.compare_images({"rgb": t * 1.05}, ref, metrics=["ztest"]).passed
    # a noisy candidate needs its own variance: with it it passes, without it it must fail
    cm, cm2 = render(spp)
    cand = Layers({"rgb": cm, "m2": cm2}, metadata={"spp": str(spp)})
    assert C.compare_images(cand, ref, metrics=["ztest"]).passed
    assert not C.compare_images({"rgb": cm}, ref, metrics=["ztest"]).passed
    with pytest.raises(C.CompareInputError, match="spp"):
        C.compare_images({"rgb": cm}, Layers({"rgb": rm, "m2": rm2}), metrics=["ztest"])


def test_png_candidate_quantisation_and_mixup(tmp_path):
    """An honest 8-bit PNG of a deterministic port passes; a linear/sRGB mix-up fails."""
    rng = np.random.default_rng(10)
    t = np.clip(fabric(), 0, 1)       # LDR scene so PNG clipping is not an issue
    r, rv = noisy(t, 0.0005, rng, abs_=1e-5)   # very low-noise reference: 8-bit steps dominate
    mio.write_exr(tmp_path / "ref.exr", {"rgb": r, "variance": rv})
    mio.write_png_srgb(tmp_path / "good.png", t)
    # mix-up: linear values written straight into the PNG bytes (no OETF)
    mio.write_png_uint8(tmp_path / "mixup.png", np.round(t * 255).astype(np.uint8))
    ref = mio.read_image(tmp_path / "ref.exr")
    good = C.compare_images(mio.read_image(tmp_path / "good.png"), ref)
    assert good.dynamic_range == "LDR" and good.passed, good.summary()
    assert good.metrics["ztest"]["quantisation_variance"] is True
    bad = C.compare_images(mio.read_image(tmp_path / "mixup.png"), ref)
    assert "ztest_p_value_min" in {c.name for c in bad.failed_checks}
    outside = {r["name"] for r in bad.metrics["reported_not_gated"] if not r["within"]}
    assert {"deltae2000_mean", "psnr"} <= outside


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------
@pytest.fixture
def files(tmp_path):
    rng = np.random.default_rng(12)
    c, cv, r, rv = _pair(rng)
    bad, _ = noisy(DEFECTS["removed_bright_stripe"](), REL_CAND, rng)
    mio.write_exr(tmp_path / "ref.exr", {"rgb": r, "variance": rv, **_aovs()}, {"spp": "4096"})
    mio.write_exr(tmp_path / "cand.exr", {"rgb": c, "variance": cv, **_aovs()})
    mio.write_exr(tmp_path / "bad.exr", {"rgb": bad, "variance": cv})
    mio.write_exr(tmp_path / "small.exr", {"rgb": r[:-2]})
    return tmp_path


def test_cli_pass_writes_json_and_heatmap(files, capsys):
    rc = C.main([str(files / "cand.exr"), str(files / "ref.exr"), "--json",
                 str(files / "r.json"), "--heatmap", str(files / "h.png")])
    assert rc == 0
    assert "RESULT: PASS" in capsys.readouterr().out
    rep = json.loads((files / "r.json").read_text())
    assert rep["passed"] is True and rep["failed"] == []
    assert rep["resolution"] == {"width": W, "height": H}
    assert rep["metrics"]["ztest"]["scales"][0]["n_tests"] == H * W * 3
    assert rep["metrics"]["heatmap"]["kind"] == "flip"
    assert set(rep["thresholds"]) == set(C.DEFAULT_THRESHOLDS)
    heat = mio.read_image(files / "h.png")
    assert heat["rgb"].shape == (H, W, 3)


def test_cli_fail_and_ztest_heatmap(files, capsys):
    rc = C.main([str(files / "bad.exr"), str(files / "ref.exr"), "--json", "-",
                 "--heatmap", str(files / "z.png"), "--heatmap-kind", "ztest"])
    assert rc == 1
    rep = json.loads(capsys.readouterr().out)
    assert rep["passed"] is False and "ztest_p_value_min" in rep["failed"]
    from PIL import Image
    z = np.asarray(Image.open(files / "z.png"))
    red = (z[..., 0] == 255) & (z[..., 1] == 0)
    assert red.any() and np.nonzero(red.any(axis=0))[0].min() >= 33
    assert "aov" in rep["skipped"]


def test_cli_thresholds_and_metric_selection(files):
    # only PSNR, with an impossible threshold -> fail; a lax one -> pass
    args = [str(files / "cand.exr"), str(files / "ref.exr"), "-q", "--metric", "psnr"]
    assert C.main(args + ["--thresholds", "psnr_min=200"]) == 1
    assert C.main(args + ["-t", "psnr_min=10"]) == 0
    # options may also come before the positionals
    assert C.main(["-t", "psnr_min=200", "-m", "psnr", "-q", *args[:2]]) == 1


@pytest.mark.parametrize("argv, message", [
    (["missing.exr", "ref.exr"], "missing.exr: file not found"),
    (["small.exr", "ref.exr"], "resolution mismatch"),
    (["cand.exr", "ref.exr", "-t", "bogus=1"], "unknown threshold 'bogus'"),
    (["cand.exr", "ref.exr", "-m", "ztest,nope"], "unknown metric 'nope'"),
    (["small.exr", "small.exr", "-m", "ztest"], "requested"),
    (["cand.exr", "ref.exr", "--json", "nodir/r.json"], "does not exist"),
])
def test_cli_input_errors_exit_2(files, capsys, argv, message):
    argv = [str(files / a) if a.endswith(".exr") else a for a in argv]
    argv = [str(files / a) if a.startswith("nodir") else a for a in argv]
    assert C.main(argv) == 2
    assert message in capsys.readouterr().err


def test_cli_usage_error_exit_2_and_subparser(files):
    import argparse
    with pytest.raises(SystemExit) as e:
        C.main([str(files / "cand.exr")])             # missing REFERENCE
    assert e.value.code == 2
    parser = argparse.ArgumentParser(prog="mitsuba-fabric")
    sub = parser.add_subparsers(dest="command")
    C.add_subparser(sub)
    args = parser.parse_args(["compare", str(files / "cand.exr"), str(files / "ref.exr"), "-q"])
    assert args.func is C.run and args.func(args) == 0


def test_python_m_entry_point(files):
    p = subprocess.run([sys.executable, "-m", "mitsuba_fabric.oracle.compare",
                        str(files / "bad.exr"), str(files / "ref.exr"), "-q"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 1 and p.stdout.strip() == "FAIL"
    assert "RuntimeWarning" not in p.stderr


# --------------------------------------------------------------------------------------------
# Decision rule: candidate-variance model, multi-scale pooling, noise-aware gates
# --------------------------------------------------------------------------------------------
def _mc_render(truth, spp, passes, rng, firefly=None):
    """Monte Carlo-like render: exponential per-sample values (skewed) with mean ``truth``,
    ``passes`` passes; returns Layers with rgb, variance of the mean, spp and dof metadata."""
    per = spp // passes
    pm = np.stack([(rng.exponential(size=(per,) + truth.shape) * truth).mean(0) for _ in range(passes)])
    if firefly is not None:                   # one huge sample in one pass
        pm[0][firefly] += 200.0 / per
    _, var, dof = variance_of_mean_from_passes(pm)
    return Layers({"rgb": pm.mean(0), "variance": var},
                  metadata={"spp": str(spp), "variance_dof": str(dof), "reconstruction_filter": "box"})


def test_honest_low_spp_candidate_passes_where_raw_gates_would_fail():
    """A 4-spp honest render against a 1024-spp reference: the noise trips FLIP/dE/relMSE, which
    are therefore reported, not gated; the noise-aware decision passes it."""
    rng = np.random.default_rng(21)
    t = 0.05 + fabric()[:32, :32]
    ref = _mc_render(t, 1024, 32, rng)
    cand = _mc_render(t, 4, 2, rng)
    rep = C.compare_images(cand, ref)
    assert rep.passed, rep.summary()
    assert rep.metrics["ztest"]["variance_mode"] == "robust"
    outside = {r["name"] for r in rep.metrics["reported_not_gated"] if not r["within"]}
    assert {"relmse", "flip_mean"} & outside, rep.metrics["reported_not_gated"]
    # the same comparison gated on the raw metrics (no variance at all) fails: what the rule fixes
    raw = C.compare_images({"rgb": cand["rgb"]}, {"rgb": ref["rgb"]})
    assert not raw.passed and {"relmse", "flip_mean"} & {c.name for c in raw.failed_checks}


def test_honest_false_alarm_rate_at_4_spp_is_within_alpha():
    """40 honest 4-spp candidates (skewed samples) against one reference: at most the binomial
    95 % quantile for alpha = 0.05 (4 of 40) fail."""
    rng = np.random.default_rng(22)
    t = 0.05 + fabric()[:24, :24]
    ref = _mc_render(t, 1024, 32, rng)
    fails = sum(not C.compare_images(_mc_render(t, 4, 2, rng), ref, metrics=["ztest", "relmse"],
                                     thresholds={"ztest_alpha": 0.05}).passed for _ in range(40))
    assert fails <= 4, fails


def test_regional_bias_found_only_by_block_scales():
    """A 10 % brightening of a 16x16 region at 16 spp is far below one pixel's noise (25 %); the
    pooled scales find it, the per-pixel scale alone does not."""
    rng = np.random.default_rng(23)
    t = 0.05 + fabric()[:32, :32]
    biased = t.copy()
    biased[0:16, 0:16] *= 1.10
    ref = _mc_render(t, 1024, 32, rng)
    cand = _mc_render(biased, 16, 4, rng)
    rep = C.compare_images(cand, ref, metrics=["ztest"])
    assert not rep.passed
    failed = {c.name for c in rep.failed_checks}
    assert "ztest_p_value_min" not in failed and failed & {"ztest_8x8_p_value_min", "ztest_16x16_p_value_min",
                                                           "ztest_image_p_value_min"}, failed
    assert C.compare_images(cand, ref, metrics=["ztest"], scales=(1,)).passed


def test_robust_variance_survives_a_firefly_the_reference_mode_fails_on():
    rng = np.random.default_rng(24)
    t = 0.05 + fabric()[:16, :16]
    ref = _mc_render(t, 1024, 32, rng)
    cand = _mc_render(t, 16, 4, rng, firefly=(5, 5, 0))
    assert C.compare_images(cand, ref, metrics=["ztest"]).passed
    assert not C.compare_images(cand, ref, metrics=["ztest"], variance_mode="reference").passed


def test_relmse_excess_is_near_zero_for_noise_and_large_for_a_bias():
    rng = np.random.default_rng(25)
    t = 0.05 + fabric()[:32, :32]
    ref = _mc_render(t, 1024, 32, rng)
    honest = C.compare_images(_mc_render(t, 4, 2, rng), ref, metrics=["relmse", "ztest"])
    assert abs(honest.metrics["relmse_excess"]) < 0.2 * honest.metrics["relmse"]
    biased = C.compare_images(_mc_render(t * 1.2, 4, 2, rng), ref, metrics=["relmse", "ztest"])
    assert biased.metrics["relmse_excess"] > 0.01 and not biased.passed


def test_non_box_filter_tests_pixels_only():
    rng = np.random.default_rng(26)
    t = 0.05 + fabric()[:16, :16]
    ref = _mc_render(t, 1024, 32, rng)
    cand = _mc_render(t, 16, 4, rng)
    cand.metadata["reconstruction_filter"] = "gaussian"
    rep = C.compare_images(cand, ref, metrics=["ztest"])
    assert [s["scale"] for s in rep.metrics["ztest"]["scales"]] == [1]
    assert any("pixel only" in n or "per pixel only" in n for n in rep.notes)


# --------------------------------------------------------------------------------------------
# A candidate at the port's resolution: integer multiples (box-downsampled) and windows (--crop)
# --------------------------------------------------------------------------------------------
def _fine(truth, rel, rng, k=2):
    """A k-times finer candidate whose k x k block means have the noise of ``noisy(truth, rel)``:
    (image, variance of each fine pixel)."""
    sig = k * (rel * np.abs(truth) + 1e-3)
    fine_truth = np.kron(truth, np.ones((k, k, 1)))
    fine_sig = np.kron(sig, np.ones((k, k, 1)))
    return fine_truth + rng.normal(size=fine_truth.shape) * fine_sig, fine_sig ** 2


def test_an_integer_multiple_candidate_is_box_downsampled():
    rng = np.random.default_rng(31)
    r, rv = noisy(fabric(), REL_REF, rng)
    ref = Layers({"rgb": r, "variance": rv}, metadata={"reconstruction_filter": "box"})
    for k in (2, 3):
        c, cv = _fine(fabric(), REL_CAND, rng, k)
        rep = C.compare_images(Layers({"rgb": c, "variance": cv, "depth": np.zeros(c.shape[:2])}), ref)
        assert rep.passed and rep.shape == (H, W), rep.summary()
        assert any(f"box-downsampled {k}x" in n and "depth" in n for n in rep.notes), rep.notes
    shifted, sv = _fine(fabric(dx=0.5), REL_CAND, rng)            # half a reference pixel
    assert not C.compare_images(Layers({"rgb": shifted, "variance": sv}), ref).passed
    c, cv = _fine(fabric(), REL_CAND, rng)
    with pytest.raises(C.CompareInputError, match=r"resolution mismatch: .* is 127x96, .* integer multiple"):
        C.compare_images({"rgb": c[:, :-1]}, ref)
    gauss = Layers(dict(ref), metadata={"reconstruction_filter": "gaussian"})
    with pytest.raises(C.CompareInputError, match="reconstruction filter is 'gaussian'"):
        C.compare_images({"rgb": c, "variance": cv}, gauss)


def test_a_window_of_the_reference_is_compared_with_crop():
    rng = np.random.default_rng(32)
    r, rv = noisy(fabric(), REL_REF, rng)
    ref = {"rgb": r, "variance": rv}
    c, cv = noisy(fabric()[8:32, 16:48], REL_CAND, rng)
    rep = C.compare_images({"rgb": c, "variance": cv}, ref, crop=(16, 8, 32, 24))
    assert rep.passed and rep.shape == (24, 32), rep.summary()
    assert not C.compare_images({"rgb": c, "variance": cv}, ref, crop=(20, 8, 32, 24)).passed   # the wrong window
    fc, fcv = _fine(fabric()[8:32, 16:48], REL_CAND, rng)                                       # and 2x finer
    assert C.compare_images({"rgb": fc, "variance": fcv}, ref, crop=(16, 8, 32, 24)).passed
    with pytest.raises(C.CompareInputError, match=r"--crop 40,8,32,24 is outside the reference \(64x48\)"):
        C.compare_images({"rgb": c}, ref, crop=(40, 8, 32, 24))


def test_cli_crop_and_a_finer_candidate(files, tmp_path, capsys):
    """``compare --crop``: a window of the reference passes, with its AOVs; a 2x finer window
    is downsampled to it; a malformed window is one line, exit 2."""
    rng = np.random.default_rng(33)
    win = (slice(8, 32), slice(16, 48))
    c, cv = noisy(fabric()[win], REL_CAND, rng)
    mio.write_exr(tmp_path / "win.exr", {"rgb": c, "variance": cv, **{k: v[win] for k, v in _aovs().items()}})
    assert C.main([str(tmp_path / "win.exr"), str(files / "ref.exr"), "--crop", "16,8,32,24", "-q"]) == 0
    assert C.main([str(tmp_path / "win.exr"), str(files / "ref.exr"), "--crop", "20,8,32,24", "-q"]) == 1
    fc, fcv = _fine(fabric()[win], REL_CAND, rng)
    mio.write_exr(tmp_path / "fine.exr", {"rgb": fc, "variance": fcv})
    capsys.readouterr()
    assert C.main([str(tmp_path / "fine.exr"), str(files / "ref.exr"), "--crop", "16,8,32,24", "--json", "-"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["resolution"] == {"width": 32, "height": 24}
    assert any("box-downsampled 2x" in n for n in rep["notes"]) and any("window" in n for n in rep["notes"])
    from mitsuba_fabric.cli import main as cli_main
    with pytest.raises(SystemExit) as e:
        cli_main(["compare", str(tmp_path / "win.exr"), str(files / "ref.exr"), "--crop", "16,8"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "X,Y,W,H" in err, err


def test_subpixel_shift_found_by_the_gradient_test():
    """A candidate shifted by a quarter of a pixel (a camera or sampling offset) differs from the
    reference by opposite signs on the two sides of every edge: block means cancel it and one
    pixel's difference stays in its noise, the projection on the reference's gradient finds it."""
    rng = np.random.default_rng(27)
    t = 0.05 + fabric()[:32, :32]
    ref = _mc_render(t, 1024, 32, rng)
    shifted = _mc_render(0.05 + fabric(dx=0.25)[:32, :32], 16, 4, rng)
    rep = C.compare_images(shifted, ref, metrics=["ztest"])
    failed = {c.name for c in rep.failed_checks}
    assert failed == {"ztest_gradient_p_value_min"}, failed
    assert C.compare_images(_mc_render(t, 16, 4, rng), ref, metrics=["ztest"]).passed
    # without the gradient test (per-pixel scale only, as for a non-box filter) it goes through
    assert C.compare_images(shifted, ref, metrics=["ztest"], scales=(1,)).passed


def _gradient_z(rng, trials, *, drop_candidate_variance=False):
    """The gradient test's statistics over honest synthetic pairs: skewed 16-spp candidates, a
    256-spp reference, every channel the same noise (a pixel's channels share paths)."""
    from mitsuba_fabric.oracle.multiscale import gradient_test
    t = 0.05 + fabric()[:24, :24, :1]
    zs = []
    for _ in range(trials):
        ref, cand = _mc_render(t, 256, 16, rng), _mc_render(t, 16, 4, rng)
        rgb = lambda a: np.repeat(a, 3, axis=-1)  # noqa: E731
        vc = None if drop_candidate_variance else rgb(np.maximum(cand["variance"], ref["variance"] * 16))
        res = gradient_test(rgb(cand["rgb"]), rgb(ref["rgb"]), rgb(ref["variance"]), 15, vc, 15, alpha=0.01)
        zs += np.ravel(res["z"])[::3].tolist()            # one channel per pair: the others repeat it
    return np.array(zs)


def test_gradient_test_is_calibrated_and_its_planted_defect_is_not():
    """Honest pairs: the projections are centred and their spread at most 1 (the estimated variance
    over-covers the gradient's own noise); with the candidate's variance left out of the
    denominator (the planted defect) the spread is far above 1."""
    rng = np.random.default_rng(28)
    z = _gradient_z(rng, 150)
    assert abs(z.mean()) < 4 * 1.0 / math.sqrt(len(z)) and 0.8 < z.std() < 1.08, (z.mean(), z.std())
    planted = _gradient_z(rng, 150, drop_candidate_variance=True)
    assert planted.std() > 1.5, planted.std()


def _bright_spot_failures(rng, trials, sample_count):
    """Gradient-test failures (alpha 0.002 per family) of honest 4-spp candidates of a dark image
    with one bright pixel, whose four neighbours dominate the projections' sums."""
    from mitsuba_fabric.oracle.multiscale import gradient_test
    t = np.full((16, 16, 1), 0.1)
    t[8, 8, 0] = 20.0
    fails = 0
    for _ in range(trials):
        ref = (rng.exponential(size=(256,) + t.shape) * t).mean(0)
        cand = (rng.exponential(size=(4,) + t.shape) * t).mean(0)
        res = gradient_test(cand, ref, t ** 2 / 256, None, t ** 2 / 4, None, alpha=0.002, sample_count=sample_count)
        fails += not res["passed"]
    return fails


def test_gradient_test_caps_its_dof_where_few_pixels_dominate():
    """Where a few pixels carry the sums, the projection is a mean of a few skewed samples: the dof
    cap from the effective pixel count keeps the false alarms at most alpha (Binomial(2500, 0.002):
    95 % quantile 9); without it (the planted defect) the normal tail is too thin and they exceed it."""
    rng = np.random.default_rng(29)
    assert _bright_spot_failures(rng, 2500, 4) <= 9
    assert _bright_spot_failures(rng, 2500, None) > 9
