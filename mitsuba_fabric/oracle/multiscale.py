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

Sub-pixel shifts: a candidate displaced by a fraction of a pixel (a camera or sampling offset)
differs from the reference by about ``delta . grad(reference)``: positive on one side of every
edge, negative on the other, so block means cancel it and a pixel's difference stays inside its
noise. The *gradient* test projects the difference onto the reference's own image gradient
(central differences, per axis and channel, summed over pixels), ``T = sum (c - r) g / sqrt(sum
g^2 v)`` with ``v`` the pixels' variance of the difference, and tests the projections (x and y,
per channel: a pixel's channels share paths, so their noise is correlated) as one more scale. Under the null hypothesis its mean is zero even though ``g`` carries the
reference's noise, because ``g`` at a pixel holds only its neighbours' noise; the products of
neighbouring reference noises cancel in the sum (central differences telescope) up to the border,
and ``sum g^2 v`` over-estimates its variance by ``sum v_r(x) (v_r(x-1) + v_r(x+1)) / 4``
(conservative). Where a few pixels carry the sums (a bright edge or spot) the projection is a mean
of few skewed samples, so its dof are capped by the effective pixel count times the spp, as the
blocks' are (:data:`SKEW_NOTE`). It needs independent pixels, as the block scales do.

Degrees of freedom: a pixel's variance estimate has ``dof`` degrees of freedom (passes - 1); the
variance of a block mean is a sum of such estimates, whose effective dof follows
Welch-Satterthwaite: nu = (sum v_i)^2 / sum(v_i^2 / nu_i). The family-wise level ``alpha`` is split
over the scales by Šidák, and each scale's test is Šidák-corrected over its own tests.

Variance of the candidate (:func:`candidate_variance`, ``mode``):

* ``"reference"``: ``reference_variance * reference_spp / candidate_spp`` -- exact in expectation
  for an honest re-render of the same estimator, with the reference's degrees of freedom. Fragile
  against *fireflies*: a pixel whose rare bright paths the reference's passes did not sample gets
  a too small variance, and one such sample in the candidate fails the image.
* ``"robust"`` (default): per value the larger of that and the candidate's own variance of the mean
  (from the spread of its passes), kept at the reference's dof. A single outlying sample inflates
  its own pass's spread, which caps its t-value at about sqrt(passes - 1), while a bias present in
  every pass keeps the small variance and is still found. The statistic is never larger in
  magnitude than the ``"reference"`` one, whose null distribution is Student's t with the
  reference's dof, so the false-alarm rate stays <= alpha.
* ``"own"``: the candidate's pass variance alone, with its dof (Welch).
* ``"none"``: the candidate is treated as noise-free (a deterministic port).
"""
from __future__ import annotations

import math

import numpy as np

from .ztest import sidak_alpha, ztest

#: Default block sizes: 1 = per pixel, 0 = the whole image (one block).
DEFAULT_SCALES = (1, 2, 4, 8, 16, 0)
#: Label of the gradient (sub-pixel shift) test among the scales.
GRADIENT = "gradient"


def independent_pixels(scales) -> bool:
    """Whether a Z-test over these scales treats pixels as independent (block means, and then the
    gradient test too): anything beyond the per-pixel scale alone (which a caller asks for when
    the reconstruction filter correlates neighbouring pixels)."""
    return tuple(int(b) for b in scales) != (1,)


def family_size(scales, gradient: bool) -> int:
    """Members of the multi-scale family the level ``alpha`` is split over (Šidák)."""
    return len(scales) + (1 if gradient else 0)
VARIANCE_MODES = ("robust", "reference", "own", "none")

#: Why the degrees of freedom are capped by the sample count.
SKEW_NOTE = """Monte Carlo radiance samples are skewed (a mean of few exponential-like samples has a
long upper tail), and the Sidak levels sit 5 sigma out, where a mean of 4 samples is far from
Gaussian: with the reference's variance alone (31 dof), 4-spp honest renders with exponential
samples failed 7 of 40 comparisons at alpha = 0.05. Referring a block mean of N samples to Student's
t with at most N - 1 dof widens the per-pixel tails at low spp (a heuristic bound: t with n - 1 dof
has heavier tails than a mean of n exponential samples at these levels) and leaves pooled blocks,
which hold hundreds of samples, nearly untouched."""


def candidate_variance(mode, reference_variance, reference_dof=None, *, reference_spp=None,
                       candidate_spp=None, own_variance=None, own_dof=None):
    """Variance of the candidate pixel means and its dof, ``(variance or None, dof or None)``,
    for the variance ``mode`` (see the module docstring). ``reference_spp / candidate_spp`` scales
    the reference's variance to the candidate's sample count; ``own_variance`` is the candidate's
    variance of the mean from its passes, ``own_dof`` = passes - 1."""
    if mode not in VARIANCE_MODES:
        raise ValueError(f"unknown variance mode '{mode}' ({', '.join(VARIANCE_MODES)})")
    if mode == "none":
        return None, None
    if mode in ("robust", "own") and own_variance is None:
        raise ValueError(f"variance mode '{mode}' needs the candidate's own variance (render with passes >= 2)")
    if mode == "own":
        return np.asarray(own_variance, np.float64), own_dof
    if reference_spp is None or candidate_spp is None:
        raise ValueError(f"variance mode '{mode}' needs the sample counts of both images (spp metadata)")
    scaled = np.asarray(reference_variance, np.float64) * (float(reference_spp) / float(candidate_spp))
    if mode == "reference":
        return scaled, reference_dof
    return np.maximum(scaled, np.asarray(own_variance, np.float64)), reference_dof


def model_ztest(candidate, reference, reference_variance, reference_dof=None, *, mode="robust",
                reference_spp=None, candidate_spp=None, own_variance=None, own_dof=None,
                extra_variance=None, scales=DEFAULT_SCALES, gradient: bool | None = None, alpha: float = 0.01,
                rel_tol: float = 1e-3, abs_var_floor: float = 1e-10, pixel_max_fail_fraction: float = 0.0) -> dict:
    """:func:`multiscale_ztest` with the candidate's variance from :func:`candidate_variance`.

    In the ``"reference"`` and ``"robust"`` modes the candidate's variance is an estimate made from
    the *reference's* passes, so reference and candidate variance are one estimate with the
    reference's dof (added before the test, not combined by Welch as if independent).
    ``extra_variance`` is a known variance (e.g. 8-bit quantisation) added to the candidate's. The
    result carries ``"mode"``."""
    vc, cdof = candidate_variance(mode, reference_variance, reference_dof, reference_spp=reference_spp,
                                  candidate_spp=candidate_spp, own_variance=own_variance, own_dof=own_dof)
    kw = dict(scales=scales, gradient=gradient, alpha=alpha, rel_tol=rel_tol, abs_var_floor=abs_var_floor,
              pixel_max_fail_fraction=pixel_max_fail_fraction,
              sample_count=None if candidate_spp is None or mode == "none" else candidate_spp)
    rv = np.asarray(reference_variance, np.float64)
    if mode in ("reference", "robust"):
        res = multiscale_ztest(candidate, reference, rv + vc, reference_dof, extra_variance, None, **kw)
    elif mode == "own":
        v = vc if extra_variance is None else vc + extra_variance
        res = multiscale_ztest(candidate, reference, rv, reference_dof, v, cdof, **kw)
    else:
        res = multiscale_ztest(candidate, reference, rv, reference_dof, extra_variance, None, **kw)
    res["mode"] = mode
    return res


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
                     gradient: bool | None = None, alpha: float = 0.01, rel_tol: float = 1e-3, abs_var_floor: float = 1e-10,
                     pixel_max_fail_fraction: float = 0.0, sample_count: float | None = None) -> dict:
    """Z-tests of ``candidate`` against ``reference`` (H x W x C) on pixels and on block means.

    Variances are those *of the pixel means*. The candidate passes when every scale passes; the
    family-wise false-alarm probability is at most ``alpha`` (under the Gaussian approximation).
    ``pixel_max_fail_fraction`` tolerates that fraction of failed per-pixel tests (scale 1 only).
    ``sample_count`` (the candidate's spp): the statistic of a b x b block is referred to Student's
    t with at most ``b^2 * sample_count - 1`` degrees of freedom (see :data:`SKEW_NOTE`).
    ``gradient``: also the gradient test of sub-pixel shifts (see the module docstring; labelled
    :data:`GRADIENT`, x and y per channel), one more member of the family; None: with independent
    pixels (:func:`independent_pixels`).
    Returns ``{"passed", "alpha", "scales": [{scale, n_tests, n_failed, max_abs_z, worst,
    passed, failed_map}]}``; ``failed_map`` is an H' x W' bool array per scale.
    """
    c = np.asarray(candidate, np.float64)
    r = np.asarray(reference, np.float64)
    if c.shape != r.shape:
        raise ValueError(f"candidate shape {c.shape} != reference shape {r.shape}")
    scales = [int(s) for s in scales]
    gradient = independent_pixels(scales) if gradient is None else bool(gradient)
    scales = [s for s in scales if s == 0 or (s <= c.shape[0] and s <= c.shape[1])]
    gradient = gradient and min(c.shape[0], c.shape[1]) >= 3
    a_scale = sidak_alpha(alpha, family_size(scales, gradient))
    vc = np.zeros_like(r) if candidate_variance is None else np.broadcast_to(
        np.asarray(candidate_variance, np.float64), r.shape)
    out = []
    passed = True
    for b in scales:
        rm, rv, rnu = pool(r, reference_variance, reference_dof, b)
        cm, cv, cnu = pool(c, vc, candidate_dof, b)
        if sample_count is not None:
            n = (c.shape[0] * c.shape[1] if b == 0 else b * b) * float(sample_count)
            cap = max(n - 1.0, 1.0)
            rnu = np.full(rm.shape, cap) if rnu is None else np.minimum(rnu, cap)
            if cnu is not None:
                cnu = np.minimum(cnu, cap)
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
    if gradient:
        res = gradient_test(c, r, reference_variance, reference_dof, vc if candidate_variance is not None else None,
                            candidate_dof, alpha=a_scale, rel_tol=rel_tol, abs_var_floor=abs_var_floor,
                            sample_count=sample_count)
        passed &= res["passed"]
        out.append(res)
    return {"passed": bool(passed), "alpha": alpha, "alpha_per_scale": a_scale, "scales": out}


def _central_gradient(a: np.ndarray, axis: int) -> np.ndarray:
    """Half the difference of the two neighbours along ``axis`` (0 at the first and last row or
    column, which have one neighbour only)."""
    g = np.zeros_like(a)
    inner = [slice(None)] * a.ndim
    inner[axis] = slice(1, -1)
    hi, lo = list(inner), list(inner)
    hi[axis], lo[axis] = slice(2, None), slice(None, -2)
    g[tuple(inner)] = 0.5 * (a[tuple(hi)] - a[tuple(lo)])
    return g


def gradient_test(candidate, reference, reference_variance, reference_dof=None, candidate_variance=None,
                  candidate_dof=None, *, alpha: float, rel_tol: float = 1e-3, abs_var_floor: float = 1e-10,
                  sample_count: float | None = None) -> dict:
    """The gradient test of a sub-pixel shift (see the module docstring): the difference projected
    onto the reference's central-difference gradient along x and along y, per channel, each
    divided by its standard deviation: 2 x channels tests, Šidák-corrected at ``alpha``; the variance is that of the
    per-pixel test (both images' variances and the same floors), its dof by Welch-Satterthwaite
    over the pixels. ``sample_count`` (the candidate's spp): the dof are at most ``n * spp - 1`` with
    n the effective number of pixels in the sum, ``(sum w)^2 / sum w^2`` of the weights w = g^2 v:
    where a few pixels dominate (a bright edge, a reference firefly) the projection is a mean of
    few skewed samples (see :data:`SKEW_NOTE`). Returns an entry of :func:`multiscale_ztest`'s
    ``scales``."""
    c = np.asarray(candidate, np.float64)
    r = np.asarray(reference, np.float64)
    vr = np.broadcast_to(np.asarray(reference_variance, np.float64), r.shape)
    vc = np.zeros_like(r) if candidate_variance is None else np.broadcast_to(
        np.asarray(candidate_variance, np.float64), r.shape)
    floor = (rel_tol * np.abs(r)) ** 2 + abs_var_floor
    e = c - r
    # per channel: the channels of a pixel share their paths, so their noise is correlated and a
    # sum over channels would have more variance than the sum of theirs; pixels are independent
    axes = (0, 1)
    num, var, dof = [], [], []
    for axis in (1, 0):                           # x (columns), then y (rows)
        g = _central_gradient(r, axis)
        g2 = g * g
        num.append(np.sum(e * g, axis=axes))
        parts = [(g2 * vr, reference_dof), (g2 * vc, candidate_dof), (g2 * floor, None)]
        w = sum(p for p, _ in parts)              # each pixel's share of the projection's variance
        v = np.sum(w, axis=axes)
        den = sum(np.sum(p * p / np.broadcast_to(np.asarray(d, np.float64), r.shape), axis=axes)
                  for p, d in parts if d is not None)
        var.append(v)
        with np.errstate(divide="ignore", invalid="ignore"):
            nu = np.where(den > 0, v * v / np.where(den > 0, den, 1.0), np.inf)
            if sample_count is not None:
                sw2 = np.sum(w * w, axis=axes)
                n_eff = np.where(sw2 > 0, np.sum(w, axis=axes) ** 2 / np.where(sw2 > 0, sw2, 1.0), 1.0)
                nu = np.minimum(nu, np.maximum(n_eff * float(sample_count) - 1.0, 1.0))
        dof.append(nu)
    num, var = np.array(num), np.array(var)
    res = ztest(num, np.zeros_like(num), var, None, alpha=alpha,
                reference_dof=np.maximum(np.array(dof), 1.0), rel_tol=0.0, abs_var_floor=0.0)
    d = res.details
    return {"scale": GRADIENT, "label": GRADIENT, "n_tests": d["n_tests"], "n_failed": d["n_failed"],
            "allowed_failures": d["allowed_failures"], "alpha_per_test": d["alpha_per_test"],
            "max_abs_z": d["max_abs_z"], "p_value_min": res.p_value_min, "worst": d["worst"],
            "passed": bool(res.passed), "z": np.asarray(d["z"]).tolist(), "failed_map": None}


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
