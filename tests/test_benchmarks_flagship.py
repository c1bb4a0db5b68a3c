"""The flagship benchmark's relMSE estimator (benchmarks/flagship.py) on synthetic images with a
known converged image and known per-sample variance: it agrees with the direct relMSE, and the
agreement check fails on dependent passes and on a biased candidate."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def flagship():
    spec = importlib.util.spec_from_file_location("flagship_benchmark", REPO / "benchmarks" / "flagship.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


SHAPE = (48, 64, 3)


def truth(rng):
    """Converged image R and per-sample standard deviation sigma1 (relative noise 0.1 to 0.6 and
    a dark corner where eps dominates)."""
    r = rng.uniform(0.05, 1.0, SHAPE)
    r[:8, :8] = 0.01
    sigma1 = r * rng.uniform(0.1, 0.6, SHAPE) + 0.01
    return r, sigma1


def renders(rng, r, sigma1, count, spp):
    """``count`` independent ``spp``-spp images (Gaussian per-pixel noise of variance sigma1^2 / spp)."""
    return r + sigma1 / np.sqrt(spp) * rng.standard_normal((count,) + SHAPE)


def analytic_c(r, sigma1, eps=1e-2):
    return float(np.mean(sigma1 ** 2 / (r * r + eps)))


def test_estimate_matches_the_analytic_relmse(flagship):
    rng = np.random.default_rng(1)
    r, s = truth(rng)
    c, se = flagship.relmse_coefficient(renders(rng, r, s, 8, 2), 2)
    assert 0 < se < 0.05 * c
    assert abs(c - analytic_c(r, s)) < 4 * se


def test_jackknife_error_matches_the_spread_of_estimates(flagship):
    rng = np.random.default_rng(2)
    r, s = truth(rng)
    est = [flagship.relmse_coefficient(renders(rng, r, s, 8, 1), 1) for _ in range(60)]
    spread = np.std([e[0] for e in est], ddof=1)
    mean_se = np.mean([e[1] for e in est])
    assert 0.6 < mean_se / spread < 1.6


def validation(flagship, rng, r, s, passes, fresh, spp):
    """The benchmark's validation on synthetic images: estimate from ``passes`` (1 spp each; 16, as
    the estimator's remaining bias at 8 passes, O(1/P^2), is a few per cent here), direct
    relMSE of ``spp``-spp candidates made of ``fresh`` against a 16 x 64-spp reference."""
    ref_passes = renders(rng, r, s, 16, 64)
    ref_mean, ref_var = ref_passes.mean(0), ref_passes.var(0, ddof=1) / 16
    c, c_se = flagship.relmse_coefficient(passes, 1)
    d, d_se, k, raw = flagship.direct_relmse(fresh, spp, ref_mean, ref_var)
    return flagship.agreement(d, d_se, c / spp, c_se / spp), d, c / spp, raw


@pytest.mark.parametrize("spp", [1, 2, 4])
def test_direct_and_estimated_relmse_agree(flagship, spp):
    rng = np.random.default_rng(10 + spp)
    r, s = truth(rng)
    (z, ok), d, est, raw = validation(flagship, rng, r, s, renders(rng, r, s, 16, 1), renders(rng, r, s, 24, 1), spp)
    assert ok, (z, d, est)
    assert abs(d - analytic_c(r, s) / spp) < 0.1 * d
    assert raw > d           # the reference's own noise (1/1024 of a sample's) is in the raw figure


def test_dependent_passes_are_caught(flagship):
    """Passes sharing most of their noise (a seed reused): the spread of the passes understates
    the noise of an image."""
    rng = np.random.default_rng(20)
    r, s = truth(rng)
    shared = renders(rng, r, s, 1, 1)
    passes = shared + 0.2 * (renders(rng, r, s, 16, 1) - r)
    (z, ok), d, est, _ = validation(flagship, rng, r, s, passes, renders(rng, r, s, 24, 1), 2)
    assert not ok and z > 0, (z, d, est)


def test_biased_candidate_is_caught(flagship):
    """Candidates 10 % too bright (e.g. rendered with other settings than the passes): the direct
    relMSE has a bias term the variance estimate does not."""
    rng = np.random.default_rng(21)
    r, s = truth(rng)
    fresh = renders(rng, r * 1.10, s, 24, 1)
    (z, ok), d, est, _ = validation(flagship, rng, r, s, renders(rng, r, s, 16, 1), fresh, 4)
    assert not ok and z > 0, (z, d, est)


def test_half_split_is_twice_the_relmse_of_a_half(flagship):
    rng = np.random.default_rng(30)
    r, s = truth(rng)
    passes = renders(rng, r, s, 8, 4)
    c, _ = flagship.relmse_coefficient(passes, 4)
    ratio = flagship.half_split(passes) / (2 * c / 16)
    assert 0.85 < ratio < 1.25


def test_close_view_looks_at_the_edge_of_a_metallic_dot(flagship):
    import espolin_scene as S
    n_ends, n_picks = 1024, 672          # the same construction as 8192 x 5346, smaller masks
    x, y = flagship.close_target(n_ends, n_picks)
    j = (x + 0.5 * n_ends * S.WARP_SPACING) / S.WARP_SPACING - 0.5
    i = (y + 0.5 * n_picks * S.WEFT_SPACING) / S.WEFT_SPACING - 0.5
    dot = S.masks(n_ends, n_picks)["dot"]
    inside = dot[int(i), int(j) - 10]
    outside = dot[int(i), int(j) + 10]
    assert inside and not outside
