"""Multi-scale Z-test of a Monte Carlo candidate against a reference.

The per-pixel test (:func:`mitsuba_fabric.oracle.ztest`, Mitsuba's test_renders method) can only
flag a bias where it exceeds about 5 sigma of *one pixel*: a 5 % colour shift in a 16-spp render
is invisible to it. Averaging both images over b x b blocks divides the noise by b while a global
or regional bias stays, so the same test on block means at several scales gains the power the
per-pixel test lacks, and the per-pixel scale still locates small defects.

Validity: block means are only as Gaussian as the pixel means are, and the variance of a block mean
is the sum of the pixel variances / n^2 only if the pixels are *independent*. That holds with a box
reconstruction filter (``<rfilter type="box"/>``) and the independent sampler, which every reference
scene uses; with a wider filter neighbouring pixels share samples, the block variance is
underestimated, and :func:`multiscale_ztest` must be called with ``scales=(1,)``.

Degrees of freedom: a pixel's variance estimate has ``dof`` degrees of freedom (passes - 1); the
variance of a block mean is a sum of such estimates, whose effective dof follows
Welch-Satterthwaite: nu = (sum v_i)^2 / sum(v_i^2 / nu_i). The family-wise level ``alpha`` is split
over the scales by Šidák, and each scale's test is Šidák-corrected over its own tests.
"""
from __future__ import annotations

import math

import numpy as np

from ...oracle import sidak_alpha, ztest

#: Default block sizes: 1 = per pixel, 0 = the whole image (one block).
DEFAULT_SCALES = (1, 2, 4, 8, 16, 0)


def _blocks(a: np.ndarray, b: int) -> np.ndarray:
    """Sum over b x b blocks (b = 0: the whole image); incomplete edge blocks are dropped."""
    if b == 0:
        return a.sum(axis=(0, 1), keepdims=True)
    h, w = a.shape[0] // b * b, a.shape[1] // b * b
    a = a[:h, :w]
    return a.reshape(h // b, b, w // b, b, *a.shape[2:]).sum(axis=(1, 3))


def pool(mean, var, dof, b: int):
    """Block means, the variance of each block mean, and its Welch-Satterthwaite dof.
    ``dof`` None = known variance (normal)."""
    mean = np.asarray(mean, np.float64)
    var = np.asarray(var, np.float64)
    n = mean.shape[0] * mean.shape[1] if b == 0 else b * b
    m = _blocks(mean, b) / n
    v = _blocks(var, b) / (n * n)
    if dof is None:
        return m, v, None
    d = np.broadcast_to(np.asarray(dof, np.float64), var.shape)
    num = _blocks(var, b) ** 2
    den = _blocks(np.where(var > 0, var * var / d, 0.0), b)
    with np.errstate(divide="ignore", invalid="ignore"):
        nu = np.where(den > 0, num / den, np.inf)
    return m, v, nu


def multiscale_ztest(candidate, reference, reference_variance, reference_dof=None,
                     candidate_variance=None, candidate_dof=None, *, scales=DEFAULT_SCALES,
                     alpha: float = 0.01, rel_tol: float = 1e-3, abs_var_floor: float = 1e-10,
                     pixel_max_fail_fraction: float = 0.0) -> dict:
    """Z-tests of ``candidate`` against ``reference`` (H x W x C) on pixels and on block means.

    Variances are those *of the pixel means*. The candidate passes when every scale passes; the
    family-wise false-alarm probability is at most ``alpha`` (under the Gaussian approximation).
    ``pixel_max_fail_fraction`` tolerates that fraction of failed per-pixel tests (scale 1 only).
    Returns ``{"passed", "alpha", "scales": [{scale, n_tests, n_failed, max_abs_z, worst,
    passed, failed_map}]}``; ``failed_map`` is an H' x W' bool array per scale.
    """
    c = np.asarray(candidate, np.float64)
    r = np.asarray(reference, np.float64)
    if c.shape != r.shape:
        raise ValueError(f"candidate shape {c.shape} != reference shape {r.shape}")
    scales = [int(s) for s in scales]
    scales = [s for s in scales if s == 0 or (s <= c.shape[0] and s <= c.shape[1])]
    a_scale = sidak_alpha(alpha, len(scales))
    vc = np.zeros_like(r) if candidate_variance is None else np.broadcast_to(
        np.asarray(candidate_variance, np.float64), r.shape)
    out = []
    passed = True
    for b in scales:
        rm, rv, rnu = pool(r, reference_variance, reference_dof, b)
        cm, cv, cnu = pool(c, vc, candidate_dof, b)
        res = ztest(cm, rm, rv, cv if candidate_variance is not None else None, alpha=a_scale,
                    reference_dof=None if rnu is None else np.maximum(rnu, 1.0),
                    candidate_dof=None if cnu is None or candidate_variance is None else np.maximum(cnu, 1.0),
                    max_fail_fraction=pixel_max_fail_fraction if b == 1 else 0.0,
                    rel_tol=rel_tol, abs_var_floor=abs_var_floor / max(1, (b * b if b else c.shape[0] * c.shape[1])))
        d = res.details
        ok = bool(res.passed)
        passed &= ok
        worst = d.get("worst")
        out.append({"scale": b, "label": "image" if b == 0 else f"{b}x{b}", "n_tests": d["n_tests"],
                    "n_failed": d["n_failed"], "allowed_failures": d["allowed_failures"],
                    "alpha_per_test": d["alpha_per_test"], "max_abs_z": d["max_abs_z"],
                    "p_value_min": res.p_value_min, "worst": worst, "passed": ok,
                    "failed_map": d["failed"].any(axis=-1) if d["failed"].ndim == 3 else d["failed"]})
    return {"passed": bool(passed), "alpha": alpha, "alpha_per_scale": a_scale, "scales": out}


def summary_line(result: dict) -> str:
    parts = []
    for s in result["scales"]:
        mark = "ok" if s["passed"] else "FAIL"
        parts.append(f"{s['label']}: {s['n_failed']}/{s['n_tests']} failed, max|z| {s['max_abs_z']:.2f} {mark}")
    return ("PASS" if result["passed"] else "FAIL") + " | " + "; ".join(parts)


def binomial_interval(k: int, n: int, conf: float = 0.95) -> tuple[float, float]:
    """Clopper-Pearson interval for a rate k / n (by bisection on the binomial tail)."""
    if n <= 0:
        return 0.0, 1.0
    a = 1.0 - conf

    def tail_ge(p, k):   # P[X >= k]
        return 1.0 - sum(math.comb(n, i) * p ** i * (1 - p) ** (n - i) for i in range(k))

    def tail_le(p, k):   # P[X <= k]
        return sum(math.comb(n, i) * p ** i * (1 - p) ** (n - i) for i in range(k + 1))

    def solve(f, target, increasing):
        lo, hi = 0.0, 1.0
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if (f(mid) < target) == increasing:
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)

    lower = 0.0 if k == 0 else solve(lambda p: tail_ge(p, k), a / 2, True)
    upper = 1.0 if k == n else solve(lambda p: tail_le(p, k), a / 2, False)
    return lower, upper
