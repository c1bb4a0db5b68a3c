"""The multi-scale Z-test of the regression checks (pure numpy, synthetic data)."""
from __future__ import annotations

import numpy as np
import pytest

from mitsuba_fabric.jobs.reference.convergence import fit_slope, relmse
from mitsuba_fabric.jobs.reference.stats import binomial_interval, multiscale_ztest, pool


def _pair(rng, shape=(48, 64, 3), passes=32, spp_ratio=8.0, sigma=0.05):
    """A reference (pass variance, dof passes-1) and an honest candidate of the same expectation,
    as the regression check builds them (candidate variance = reference variance x ratio)."""
    mu = np.full(shape, 0.5)
    passes_img = mu + sigma * rng.standard_normal((passes, *shape))
    ref = passes_img.mean(0)
    var = passes_img.var(0, ddof=1) / passes
    cand = mu + np.sqrt(spp_ratio) * sigma / np.sqrt(passes) * rng.standard_normal(shape)
    return cand, ref, var, passes - 1


def _test(cand, ref, var, dof, ratio=8.0, **kw):
    return multiscale_ztest(cand, ref, var * (1.0 + ratio), dof, **kw)


def test_false_alarm_rate_is_about_alpha():
    rng = np.random.default_rng(1)
    fails = sum(not _test(*_pair(rng))["passed"] for _ in range(300))
    lo, hi = binomial_interval(fails, 300)
    assert fails <= 9, f"{fails}/300 honest candidates failed at alpha = 1 % (95 % CI {lo:.3f}-{hi:.3f})"


def test_pooling_finds_a_5_percent_colour_shift_the_pixel_test_misses():
    rng = np.random.default_rng(2)
    cand, ref, var, dof = _pair(rng, sigma=0.1)
    cand = cand * np.array([1.05, 1.0, 1.0])
    r = _test(cand, ref, var, dof)
    by = {s["label"]: s for s in r["scales"]}
    assert not r["passed"]
    assert by["1x1"]["passed"], "the per-pixel test alone should not see a 5 % shift at this noise level"
    assert not by["image"]["passed"] and not by["16x16"]["passed"]


def test_per_pixel_scale_locates_a_small_defect():
    rng = np.random.default_rng(3)
    cand, ref, var, dof = _pair(rng, sigma=0.02)
    cand[10, 20] += 0.5
    r = _test(cand, ref, var, dof)
    px = r["scales"][0]
    assert not px["passed"] and px["worst"]["index"][:2] == [10, 20]


def test_pooled_variance_and_dof():
    var = np.full((4, 4, 1), 2.0)
    m, v, nu = pool(np.ones((4, 4, 1)), var, 7.0, 2)
    assert m.shape == (2, 2, 1) and np.allclose(v, 2.0 / 4) and np.allclose(nu, 4 * 7.0)
    m, v, nu = pool(np.arange(16.0).reshape(4, 4, 1), var, None, 0)
    assert m.shape == (1, 1, 1) and np.isclose(m[0, 0, 0], 7.5) and np.isclose(v[0, 0, 0], 2.0 / 16) and nu is None


def test_scales_larger_than_the_image_are_skipped():
    rng = np.random.default_rng(4)
    cand, ref, var, dof = _pair(rng, shape=(8, 8, 3))
    labels = [s["label"] for s in _test(cand, ref, var, dof)["scales"]]
    assert labels == ["1x1", "2x2", "4x4", "8x8", "image", "gradient"]


@pytest.mark.parametrize("k,n", [(0, 20), (1, 20), (5, 100), (20, 20)])
def test_binomial_interval_contains_the_rate(k, n):
    lo, hi = binomial_interval(k, n)
    assert 0.0 <= lo <= k / n <= hi <= 1.0
    if k == 0:
        assert lo == 0.0 and abs(hi - (1 - 0.025 ** (1 / n))) < 1e-6


def test_relmse_and_slope():
    r = np.full((4, 4, 3), 0.5)
    c = r + 0.1
    assert np.isclose(relmse(c, r), 0.01 / 0.26)
    assert np.isclose(relmse(c, r, var_r=np.full_like(r, 0.01)), 0.0)
    t = np.array([1.0, 2.0, 4.0, 8.0])
    assert np.isclose(fit_slope(t, 3.0 / t), -1.0)
    assert fit_slope([1.0], [1.0]) is None
