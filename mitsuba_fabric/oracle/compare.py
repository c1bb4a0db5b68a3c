"""``mitsuba-fabric compare CANDIDATE REFERENCE``: the regression-oracle comparison tool.

Python API: :func:`compare_images` (layer dicts in, :class:`Report` out), :func:`compare_files`,
:func:`write_heatmap`.  CLI glue: :func:`add_subparser` / :func:`run` (for ``mitsuba_fabric.cli``)
and :func:`main` (``python -m mitsuba_fabric.oracle.compare A B``).

Exit codes: 0 = all checks pass, 1 = at least one check failed, 2 = usage or input error
(missing/malformed file, resolution mismatch, unknown threshold, requested metric not computable).

See ``docs/oracle.md`` for the layer conventions, metric definitions and default thresholds.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping

import numpy as np

from .. import imageio as mio
from . import metrics as M
from .multiscale import DEFAULT_SCALES, VARIANCE_MODES, candidate_variance, independent_pixels, model_ztest
from .ztest import variance_of_mean_from_moments

__all__ = [
    "DEFAULT_THRESHOLDS", "METRICS", "Check", "Report", "CompareInputError", "compare_images", "compare_with_profile",
    "compare_files", "write_heatmap", "parse_thresholds", "add_subparser", "run", "main",
]

#: Metric groups selectable with ``--metric``.
METRICS = ("ztest", "flip", "psnr", "relmse", "deltae", "radiometry", "aov")

#: Default thresholds and parameters.  A gate set to None is computed and reported but not checked.
DEFAULT_THRESHOLDS: dict[str, float | None] = {
    # Z-test (statistical): pass iff <= max_fail_fraction of tests have p < Sidak(alpha)
    "ztest_alpha": 0.01,
    "ztest_max_fail_fraction": 0.0,
    "ztest_rel_tol": 1e-3,          # parameter: sigma floor relative to |reference|
    "ztest_abs_var_floor": 1e-10,   # parameter: absolute variance floor
    # perceptual / numeric error gates
    "flip_mean_max": 0.05,
    "flip_ppd": 67.0,               # parameter: pixels per degree (FLIP default ~67)
    "psnr_min": 30.0,               # dB
    "psnr_peak": 1.0,               # parameter: peak value for PSNR (linear)
    "relmse_max": 0.01,
    "relmse_excess_max": 0.01,      # relMSE minus its expected noise part (reported when the Z-test runs)
    "relmse_eps": 0.01,             # parameter
    "deltae_mean_max": 1.0,         # CIEDE2000
    "deltae_p95_max": 3.0,
    # radiometry: mean radiance per channel over the image, and luminance over the reference's
    # brightest pixels (relative deviations of candidate / reference; see radiometry())
    "channel_ratio_dev_max": None,
    "highlight_ratio_dev_max": None,
    "highlight_fraction": 0.01,     # parameter: the brightest fraction of the reference's pixels
    # AOV gates (only when both images carry the layers)
    "coverage_iou_min": 0.95,
    "depth_rel_p95_max": 0.01,
    "normal_p95_deg_max": 10.0,
    "yarn_index_agreement_min": 0.95,
    # sanity
    "nonfinite_max": 0,             # non-finite candidate values allowed
}
_PARAMETERS = {"ztest_alpha", "ztest_max_fail_fraction", "ztest_rel_tol", "ztest_abs_var_floor",
               "flip_ppd", "psnr_peak", "relmse_eps", "highlight_fraction"}


class CompareInputError(ValueError):
    """Invalid comparison input (exit code 2): the message says which image and what is wrong."""


@dataclass
class Check:
    name: str
    value: float | None
    op: str               # "<=", ">=" or "=="
    threshold: float | None
    passed: bool

    def to_dict(self) -> dict:
        return {"name": self.name, "value": _clean(self.value), "op": self.op,
                "threshold": _clean(self.threshold), "passed": self.passed}


@dataclass
class Report:
    """Result of a comparison.  ``passed`` is True iff every check passed."""
    passed: bool
    checks: list[Check]
    metrics: dict[str, Any]
    skipped: dict[str, str]
    thresholds: dict[str, float | None]
    shape: tuple[int, int]
    dynamic_range: str
    candidate: str | None = None
    reference: str | None = None
    notes: list[str] = field(default_factory=list)
    maps: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    @property
    def failed_checks(self) -> list[Check]:
        return [c for c in self.checks if not c.passed]

    def to_dict(self) -> dict:
        return _clean({
            "passed": self.passed, "candidate": self.candidate, "reference": self.reference,
            "resolution": {"width": self.shape[1], "height": self.shape[0]},
            "dynamic_range": self.dynamic_range,
            "checks": [c.to_dict() for c in self.checks],
            "failed": [c.name for c in self.failed_checks],
            "metrics": self.metrics, "skipped": self.skipped, "thresholds": self.thresholds,
            "notes": self.notes,
        })

    def to_json(self, indent: int = 2) -> str:
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    def summary(self) -> str:
        lines = [f"compare: {self.candidate or 'candidate'} vs {self.reference or 'reference'} "
                 f"({self.shape[1]}x{self.shape[0]}, {self.dynamic_range})"]
        for c in self.checks:
            v = "n/a" if c.value is None else f"{c.value:.6g}"
            t = "" if c.threshold is None else f" {c.op} {c.threshold:.6g}"
            lines.append(f"  [{'PASS' if c.passed else 'FAIL'}] {c.name} = {v}{t}")
        for r in self.metrics.get("reported_not_gated", []):
            v = "n/a" if r["value"] is None else f"{r['value']:.6g}"
            lines.append(f"  [info] {r['name']} = {v} (reported, not gated)")
        for k, why in self.skipped.items():
            lines.append(f"  [skip] {k}: {why}")
        for n in self.notes:
            lines.append(f"  note: {n}")
        lines.append("RESULT: " + ("PASS" if self.passed else
                                   "FAIL (" + ", ".join(c.name for c in self.failed_checks) + ")"))
        return "\n".join(lines)


def _clean(x):
    """JSON-safe copy: numpy scalars -> Python, non-finite floats -> None, arrays dropped."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items() if not isinstance(v, np.ndarray)}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(float(x)) else None
    return x


# --------------------------------------------------------------------------------------------
# Thresholds
# --------------------------------------------------------------------------------------------
def parse_thresholds(items: Iterable[str] | Mapping[str, Any] | None) -> dict[str, float | None]:
    """Merge overrides into :data:`DEFAULT_THRESHOLDS`.

    ``items`` is a mapping, or strings each ``KEY=VALUE[,KEY=VALUE...]`` (VALUE a number, or
    ``none``/``off`` to disable a gate) or the path of a JSON file holding such a mapping.  Unknown keys raise
    :class:`CompareInputError`.
    """
    out = dict(DEFAULT_THRESHOLDS)
    if items is None:
        return out
    pairs: list[tuple[str, Any]] = []
    if isinstance(items, Mapping):
        pairs = list(items.items())
    else:
        if isinstance(items, str):
            items = [items]
        for it in items:
            if "=" in it:
                for kv in it.split(","):
                    if not kv.strip():
                        continue
                    if "=" not in kv:
                        raise CompareInputError(f"threshold '{kv}': expected KEY=VALUE")
                    k, v = kv.split("=", 1)
                    pairs.append((k.strip(), v.strip()))
            elif it.endswith(".json") or os.path.exists(it):
                try:
                    with open(it) as f:
                        data = json.load(f)
                except FileNotFoundError:
                    raise CompareInputError(f"{it}: thresholds file not found") from None
                except (OSError, json.JSONDecodeError) as e:
                    raise CompareInputError(f"{it}: cannot read thresholds JSON ({e})") from None
                if not isinstance(data, dict):
                    raise CompareInputError(f"{it}: thresholds JSON must be an object")
                pairs.extend(data.items())
            else:
                raise CompareInputError(f"threshold '{it}': expected KEY=VALUE or a JSON file")
    for k, v in pairs:
        if k not in DEFAULT_THRESHOLDS:
            raise CompareInputError(f"unknown threshold '{k}'; known: "
                                    + ", ".join(sorted(DEFAULT_THRESHOLDS)))
        if v is None or (isinstance(v, str) and v.lower() in ("none", "off", "null", "")):
            if k in _PARAMETERS:
                raise CompareInputError(f"threshold '{k}' is a parameter and cannot be disabled")
            out[k] = None
            continue
        try:
            fv = float(v)
        except (TypeError, ValueError):
            raise CompareInputError(f"threshold '{k}': '{v}' is not a number") from None
        if math.isnan(fv):
            raise CompareInputError(f"threshold '{k}' must not be NaN")
        out[k] = fv
    a = out["ztest_alpha"]
    if not 0 < a < 1:
        raise CompareInputError(f"ztest_alpha must be in (0, 1), got {a}")
    if not 0 <= out["ztest_max_fail_fraction"] < 1:
        raise CompareInputError("ztest_max_fail_fraction must be in [0, 1)")
    for k in ("flip_ppd", "psnr_peak", "relmse_eps"):
        if not out[k] > 0:
            raise CompareInputError(f"{k} must be > 0")
    for k in ("ztest_rel_tol", "ztest_abs_var_floor"):
        if out[k] < 0:
            raise CompareInputError(f"{k} must be >= 0")
    if not 0 < out["highlight_fraction"] <= 1:
        raise CompareInputError(f"highlight_fraction must be in (0, 1], got {out['highlight_fraction']}")
    return out


def _parse_metrics(metrics: Iterable[str] | None) -> tuple[list[str], bool]:
    if not metrics:
        return list(METRICS), False
    names: list[str] = []
    for m in metrics:
        for n in str(m).split(","):
            n = n.strip().lower()
            if not n:
                continue
            if n == "all":
                names.extend(METRICS)
            elif n in METRICS:
                names.append(n)
            else:
                raise CompareInputError(f"unknown metric '{n}'; choose from {', '.join(METRICS)}, all")
    return list(dict.fromkeys(names)), True


# --------------------------------------------------------------------------------------------
# Layer access
# --------------------------------------------------------------------------------------------
def _meta(layers) -> dict:
    return dict(getattr(layers, "metadata", {}) or {})


def _name(layers, default: str) -> str:
    return getattr(layers, "path", None) or default


def _rgb(layers, who: str) -> np.ndarray:
    if "rgb" not in layers:
        raise CompareInputError(f"{_name(layers, who)}: has no 'rgb' layer (channels R,G,B); "
                                f"layers present: {', '.join(sorted(layers)) or 'none'}")
    try:
        return M.as_rgb(layers["rgb"])
    except ValueError as e:
        raise CompareInputError(f"{_name(layers, who)}: layer 'rgb': {e}") from None


def _pixel_variance(layers, who: str, shape) -> tuple[np.ndarray | None, float | None, str | None]:
    """(variance of the pixel mean (H,W,3), dof or None, description) from layers/metadata."""
    meta = _meta(layers)
    name = _name(layers, who)
    if "variance" in layers:
        try:
            v = M.as_rgb(layers["variance"])
        except ValueError as e:
            raise CompareInputError(f"{name}: layer 'variance': {e}") from None
        if v.shape != shape:
            raise CompareInputError(f"{name}: layer 'variance' is {v.shape[1]}x{v.shape[0]}, "
                                    f"'rgb' is {shape[1]}x{shape[0]}")
        if not np.all(np.isfinite(v)) or np.any(v < 0):
            raise CompareInputError(f"{name}: layer 'variance' has negative or non-finite values")
        dof = None
        if "variance_dof" in meta:
            try:
                dof = float(meta["variance_dof"])
            except ValueError:
                raise CompareInputError(f"{name}: metadata variance_dof='{meta['variance_dof']}' "
                                        "is not a number") from None
            if not dof > 0:
                raise CompareInputError(f"{name}: metadata variance_dof must be > 0")
        return v, dof, "layer 'variance'" + (f" (dof {dof:g})" if dof else "")
    if "m2" in layers:
        if "spp" not in meta:
            raise CompareInputError(f"{name}: layer 'm2' needs metadata 'spp' (sample count)")
        try:
            spp = int(meta["spp"])
        except ValueError:
            raise CompareInputError(f"{name}: metadata spp='{meta['spp']}' is not an integer") from None
        if spp < 2:
            raise CompareInputError(f"{name}: metadata spp must be >= 2 to derive a variance")
        m2 = M.as_rgb(layers["m2"])
        if m2.shape != shape:
            raise CompareInputError(f"{name}: layer 'm2' size differs from 'rgb'")
        return (variance_of_mean_from_moments(M.as_rgb(layers["rgb"]), m2, spp), float(spp - 1),
                f"moments 'm2' with spp={spp}")
    return None, None, None


def _spp(layers, who) -> float | None:
    meta = _meta(layers)
    if "spp" not in meta:
        return None
    try:
        v = float(meta["spp"])
    except ValueError:
        raise CompareInputError(f"{_name(layers, who)}: metadata spp='{meta['spp']}' is not a number") from None
    if not v >= 1:
        raise CompareInputError(f"{_name(layers, who)}: metadata spp must be >= 1, got {meta['spp']}")
    return v


def _variance_mode(requested, rv, cv, r_spp, c_spp) -> str | None:
    """The candidate-variance mode to use (None: no Z-test possible)."""
    if requested not in ("auto", *VARIANCE_MODES):
        raise CompareInputError(f"variance mode must be auto or one of {', '.join(VARIANCE_MODES)}, "
                                f"got '{requested}'")
    if requested != "auto":
        if rv is None and requested != "own":
            raise CompareInputError(f"variance mode '{requested}' needs a reference variance layer")
        return requested
    if rv is None:
        return "own" if cv is not None else None
    if r_spp is not None and c_spp is not None:
        return "robust" if cv is not None else "reference"
    return "own" if cv is not None else "none"


def _candidate_variance_text(mode, chow, r_spp, c_spp) -> str:
    if mode == "none":
        return "none (candidate treated as noise-free)"
    scaled = f"reference variance x {r_spp:g}/{c_spp:g} spp" if r_spp and c_spp else ""
    if mode == "reference":
        return scaled
    if mode == "own":
        return chow or "none"
    return f"max({scaled}, {chow})"


def _scales(scales, cand, ref) -> tuple[int, ...]:
    if scales is not None:
        sc = tuple(int(s) for s in scales)
        if not sc or any(s < 0 for s in sc):
            raise CompareInputError("scales must be block sizes >= 1, or 0 for the whole image")
        return sc
    for layers in (cand, ref):
        f = str(_meta(layers).get("reconstruction_filter", "box")).lower()
        if f != "box":
            return (1,)
    return DEFAULT_SCALES


def fit_to_reference(cand, ref, crop=None):
    """(candidate, reference, notes) of one size. ``crop`` = (x, y, width, height) in reference
    pixels: the candidate shows that window of the reference, which is cut to it. A candidate
    k times the (cut) reference's size in both directions is box-downsampled by k: its pixel
    means averaged over k x k blocks, their variances summed and divided by k^4, its spp times
    k^2. That is exactly what a k times coarser film gives when the reference's reconstruction
    filter is a box (refused otherwise). The candidate's AOV layers are not compared then (ids and
    depths do not average)."""
    notes = []
    if crop is not None:
        x, y, w, h = (int(v) for v in crop)
        H, W = ref.shape
        problem = mio.window_problem(crop, W, H, "reference")
        if problem:
            raise CompareInputError(problem)
        ref = mio.Layers({k: np.asarray(v)[y:y + h, x:x + w] for k, v in ref.items()}, metadata=_meta(ref),
                         path=getattr(ref, "path", None), source_format=getattr(ref, "source_format", None))
        notes.append(f"reference cut to the window x={x}, y={y}, {w}x{h}")
    (H, W), (Hc, Wc) = ref.shape, cand.shape
    if (Hc, Wc) == (H, W):
        return cand, ref, notes
    k = Hc // H
    if k < 2 or Hc != k * H or Wc != k * W:
        raise CompareInputError(
            f"resolution mismatch: candidate {_name(cand, 'candidate')} is {Wc}x{Hc}, reference "
            f"{_name(ref, 'reference')} is {W}x{H} (WxH); a candidate may be the same size or an integer "
            f"multiple of it (2x, 3x, ...) in both directions, and --crop X,Y,W,H compares a window")
    filt = str(_meta(ref).get("reconstruction_filter", "box")).lower()
    if filt != "box":
        raise CompareInputError(f"reference {_name(ref, 'reference')}: its reconstruction filter is '{filt}'; "
                                f"a {Wc}x{Hc} candidate can be box-downsampled exactly only to a box-filtered reference")

    def blocks(a):
        a = np.asarray(a, np.float64)
        return a.reshape(H, k, W, k, *a.shape[2:])
    out = mio.Layers({"rgb": blocks(cand["rgb"]).mean(axis=(1, 3))}, metadata=dict(_meta(cand)),
                     path=getattr(cand, "path", None), source_format=getattr(cand, "source_format", None))
    if "variance" in cand:
        out["variance"] = blocks(cand["variance"]).sum(axis=(1, 3)) / k ** 4
    if "spp" in out.metadata:
        out.metadata["spp"] = str(int(float(out.metadata["spp"])) * k * k)
    dropped = sorted(set(cand) - {"rgb", "variance", "alpha"})
    notes.append(f"candidate box-downsampled {k}x (from {Wc}x{Hc})"
                 + (f"; its AOV layers ({', '.join(dropped)}) are not compared" if dropped else ""))
    return out, ref, notes


def _quantisation_variance(rgb_linear: np.ndarray) -> np.ndarray:
    """Variance of uniform 8-bit sRGB quantisation error, mapped to linear (width^2/12)."""
    code = np.round(mio.srgb_oetf(rgb_linear) * 255.0)
    lo = mio.srgb_eotf(np.maximum(code - 0.5, 0.0) / 255.0)
    hi = mio.srgb_eotf(np.minimum(code + 0.5, 255.0) / 255.0)
    return (hi - lo) ** 2 / 12.0


def _layer2d(layers, key, who, shape):
    a = np.asarray(layers[key])
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if a.shape[:2] != shape[:2]:
        raise CompareInputError(f"{_name(layers, who)}: layer '{key}' size {a.shape[:2]} differs "
                                f"from 'rgb' {shape[:2]}")
    return a


# --------------------------------------------------------------------------------------------
# The comparison
# --------------------------------------------------------------------------------------------
def compare_images(cand: Mapping[str, np.ndarray], ref: Mapping[str, np.ndarray],
                   thresholds: Mapping[str, Any] | Iterable[str] | None = None,
                   metrics: Iterable[str] | None = None, *, dynamic_range: str = "auto",
                   variance_mode: str = "auto", scales: Iterable[int] | None = None,
                   crop: tuple[int, int, int, int] | None = None) -> Report:
    """Compare a candidate image against a reference.

    Parameters
    ----------
    cand, ref:
        Layer dicts as returned by :func:`mitsuba_fabric.imageio.read_image` (``"rgb"``
        required; optional ``"variance"`` / ``"m2"``, ``"depth"``, ``"normal"``,
        ``"yarn_index"``, ``"component"``).  ``.metadata`` (``variance_dof``, ``spp``) and
        ``.source_format`` (``"png"`` marks 8-bit sRGB) are used when present.
    thresholds:
        Overrides of :data:`DEFAULT_THRESHOLDS` (mapping or ``KEY=VALUE`` strings).
    metrics:
        Subset of :data:`METRICS`.  None = all, and metrics that cannot be computed (no
        variance, no AOVs) are skipped; metrics named explicitly must be computable, else
        :class:`CompareInputError`.
    dynamic_range:
        ``"auto"`` (LDR if either image is an 8-bit PNG, else HDR), ``"ldr"`` or ``"hdr"``.
        In LDR mode both images are clipped to [0, 1] (linear) before every colour metric.
    variance_mode:
        How the candidate's variance is modelled (:func:`.multiscale.candidate_variance`):
        ``"auto"`` = ``"robust"`` when the reference has a variance and both images carry ``spp``
        metadata and the candidate its own variance, ``"reference"`` without the candidate's own
        variance, ``"own"`` without the spp of both, ``"none"`` (noise-free candidate) when only
        the reference has a variance.
    scales:
        Block sizes of the multi-scale Z-test (1 = pixels, 0 = whole image). None = the
        default scales, or pixels only when either image's metadata names a reconstruction
        filter other than ``box``.
    """
    th = parse_thresholds(thresholds)
    wanted, explicit = _parse_metrics(metrics)
    _rgb(cand, "candidate"), _rgb(ref, "reference")
    if not isinstance(cand, mio.Layers):
        cand = mio.Layers(cand)
    if not isinstance(ref, mio.Layers):
        ref = mio.Layers(ref)
    cand, ref, fit_notes = fit_to_reference(cand, ref, crop)
    c_rgb = _rgb(cand, "candidate")
    r_rgb = _rgb(ref, "reference")
    cname, rname = _name(cand, "candidate"), _name(ref, "reference")
    if c_rgb.shape != r_rgb.shape:
        raise CompareInputError(
            f"resolution mismatch: candidate {cname} is {c_rgb.shape[1]}x{c_rgb.shape[0]}, "
            f"reference {rname} is {r_rgb.shape[1]}x{r_rgb.shape[0]} (WxH)")
    shape = c_rgb.shape
    n_bad_ref = int(np.count_nonzero(~np.isfinite(r_rgb)))
    if n_bad_ref:
        raise CompareInputError(f"reference {rname}: {n_bad_ref} non-finite values in 'rgb'")

    c_png = getattr(cand, "source_format", None) == "png"
    r_png = getattr(ref, "source_format", None) == "png"
    dr = dynamic_range.lower()
    if dr == "auto":
        dr = "ldr" if (c_png or r_png) else "hdr"
    if dr not in ("ldr", "hdr"):
        raise CompareInputError(f"dynamic_range must be auto, ldr or hdr, got '{dynamic_range}'")

    checks: list[Check] = []
    mets: dict[str, Any] = {}
    skipped: dict[str, str] = {}
    notes: list[str] = list(fit_notes)
    maps: dict[str, np.ndarray] = {}
    reported: list[dict] = []

    def gate(name, value, op, key, decides=True):
        t = th[key]
        if t is None:
            return
        if not decides:
            reported.append({"name": name, "value": value, "op": op, "threshold": t,
                             "within": bool(value is not None and (value <= t if op == "<=" else value >= t))})
            return
        if value is None or (isinstance(value, float) and math.isnan(value)):
            ok = False
        elif op == "<=":
            ok = value <= t
        else:
            ok = value >= t
        checks.append(Check(name, value, op, t, bool(ok)))

    def unavailable(metric, why):
        if explicit:
            raise CompareInputError(f"metric '{metric}' was requested but {why}")
        skipped[metric] = why

    # non-finite candidate values: always checked, then zeroed for the other metrics
    bad_c = ~np.isfinite(c_rgb)
    n_bad_c = int(np.count_nonzero(bad_c))
    mets["candidate_nonfinite"] = n_bad_c
    if th["nonfinite_max"] is not None:
        checks.append(Check("candidate_nonfinite", n_bad_c, "<=", th["nonfinite_max"],
                            n_bad_c <= th["nonfinite_max"]))
    c_clean = np.where(bad_c, 0.0, c_rgb)

    if dr == "ldr":
        c_cmp, r_cmp = np.clip(c_clean, 0.0, 1.0), np.clip(r_rgb, 0.0, 1.0)
        if np.any(r_rgb > 1.0) or np.any(c_clean > 1.0):
            notes.append("LDR comparison: values above 1 were clipped")
    else:
        c_cmp, r_cmp = c_clean, r_rgb
    absdiff = np.abs(c_cmp - r_cmp)
    maps["abs"] = absdiff.mean(axis=2)
    mets["mean_abs_error"] = float(absdiff.mean())
    mets["max_abs_error"] = float(absdiff.max())

    # --- Z-test (multi-scale, candidate variance from the noise model)
    z_decides = False
    if "ztest" in wanted:
        rv, rdof, rhow = _pixel_variance(ref, "reference", shape)
        cv, cdof, chow = _pixel_variance(cand, "candidate", shape)
        r_spp, c_spp = _spp(ref, "reference"), _spp(cand, "candidate")
        mode = _variance_mode(variance_mode, rv, cv, r_spp, c_spp)
        if mode is None:
            unavailable("ztest", "neither image has a 'variance' layer (or 'm2' + spp metadata)")
        else:
            c_z = c_rgb if dr == "hdr" else np.where(bad_c, np.nan, c_cmp)
            c_z = np.where(np.isfinite(c_z), c_z, 0.0)
            r_z = r_cmp
            qv = np.zeros(shape)
            if c_png:
                qv = qv + _quantisation_variance(c_cmp)
            if r_png:
                qv = qv + _quantisation_variance(r_cmp)
            sc = _scales(scales, cand, ref)
            try:
                ms = model_ztest(c_z, r_z, rv if rv is not None else np.zeros(shape), rdof, mode=mode,
                                 reference_spp=r_spp, candidate_spp=c_spp, own_variance=cv, own_dof=cdof,
                                 extra_variance=qv if (c_png or r_png) else None, scales=sc,
                                 gradient=independent_pixels(sc),
                                 alpha=th["ztest_alpha"], rel_tol=th["ztest_rel_tol"],
                                 abs_var_floor=th["ztest_abs_var_floor"],
                                 pixel_max_fail_fraction=th["ztest_max_fail_fraction"])
            except ValueError as e:
                raise CompareInputError(str(e)) from None
            z_decides = True
            # expected noise of (c - r)^2 for relmse_excess: the unbiased model where it exists (the
            # robust maximum over-estimates it), else the chosen one
            noise_mode = "reference" if mode == "robust" else mode
            vc_model, _ = candidate_variance(noise_mode, rv if rv is not None else np.zeros(shape), rdof,
                                             reference_spp=r_spp, candidate_spp=c_spp, own_variance=cv,
                                             own_dof=cdof)
            noise_var = (rv if rv is not None else 0.0) + (vc_model if vc_model is not None else 0.0) + qv
            per_scale = []
            for s in ms["scales"]:
                name = "ztest_p_value_min" if s["scale"] == 1 else f"ztest_{s['label']}_p_value_min"
                checks.append(Check(name, s["p_value_min"], ">=", s["alpha_per_test"], s["passed"]))
                per_scale.append({k: v for k, v in s.items() if k != "failed_map"})
            px = next(s for s in ms["scales"] if s["scale"] == 1)
            mets["ztest"] = {
                "passed": ms["passed"], "alpha": ms["alpha"], "alpha_per_scale": ms["alpha_per_scale"],
                "variance_mode": mode, "scales": per_scale,
                "p_value_min": min(s["p_value_min"] for s in ms["scales"]),
                "max_abs_z": max(s["max_abs_z"] for s in ms["scales"]),
                "reference_variance": rhow or "none (treated as exact)",
                "candidate_variance": _candidate_variance_text(mode, chow, r_spp, c_spp),
                "quantisation_variance": bool(c_png or r_png),
            }
            if th["ztest_max_fail_fraction"] > 0:
                notes.append(f"per-pixel Z-test tolerates {px['allowed_failures']} failed tests")
            if not independent_pixels(sc):
                notes.append("Z-test per pixel only: a reconstruction filter other than box correlates "
                             "neighbouring pixels, so block means cannot be pooled nor the gradient test run")
            maps["ztest_failed"] = px["failed_map"]

    # --- numeric and perceptual metrics. With the Z-test available they are reported but do not
    # decide (noise alone moves them: their value for an honest 4-spp render says nothing), except
    # relMSE whose expected noise part is subtracted (relmse_excess, an unbiased bias estimate).
    decides = not z_decides
    if "psnr" in wanted:
        m = M.mse(c_cmp, r_cmp)
        mets["mse"] = m
        mets["psnr"] = M.psnr(c_cmp, r_cmp, peak=th["psnr_peak"])
        gate("psnr", mets["psnr"], ">=", "psnr_min", decides)
    if "relmse" in wanted:
        mets["relmse"] = M.relmse(c_cmp, r_cmp, eps=th["relmse_eps"])
        gate("relmse", mets["relmse"], "<=", "relmse_max", decides)
        if z_decides:
            mets["relmse_noise"] = float(np.mean(noise_var / (r_cmp ** 2 + th["relmse_eps"])))
            mets["relmse_excess"] = mets["relmse"] - mets["relmse_noise"]
            gate("relmse_excess", mets["relmse_excess"], "<=", "relmse_excess_max", False)
    if "deltae" in wanted:
        de = M.delta_e2000_map(c_cmp, r_cmp)
        maps["deltae"] = de
        s = M.summarize(de)
        mets["deltae2000"] = s
        gate("deltae2000_mean", s["mean"], "<=", "deltae_mean_max", decides)
        gate("deltae2000_p95", s["p95"], "<=", "deltae_p95_max", decides)
    if "flip" in wanted:
        fmap, fmean = M.flip_map(c_cmp, r_cmp, "LDR" if dr == "ldr" else "HDR", ppd=th["flip_ppd"])
        maps["flip"] = fmap
        mets["flip"] = {"mean": fmean, "p95": float(np.percentile(fmap, 95)),
                        "max": float(fmap.max()), "mode": dr.upper(), "ppd": th["flip_ppd"]}
        gate("flip_mean", fmean, "<=", "flip_mean_max", decides)
    if "radiometry" in wanted:
        r = radiometry(c_cmp, r_cmp, th["highlight_fraction"])
        mets["radiometry"] = r
        gate("channel_ratio_dev", r["channel_ratio_dev"], "<=", "channel_ratio_dev_max")
        if dr == "ldr" and th["highlight_ratio_dev_max"] is not None:
            # both images clipped to [0, 1]: a clipped highlight looks like the reference's
            skipped["highlight_ratio_dev"] = ("an 8-bit (LDR) comparison clips both images at 1, where the "
                                              "highlights are judged; give the candidate as EXR")
        else:
            gate("highlight_ratio_dev", r["highlight_ratio_dev"], "<=", "highlight_ratio_dev_max")
    if z_decides and any(m in wanted for m in ("psnr", "relmse", "deltae", "flip")):
        notes.append("the Z-test decides: PSNR, relMSE (and relMSE minus its expected noise), CIEDE2000 "
                     "and FLIP are reported, not gated")

    # --- AOVs
    if "aov" in wanted:
        _aov_checks(cand, ref, shape, th, mets, gate, unavailable)

    if reported:
        mets["reported_not_gated"] = reported
    passed = all(c.passed for c in checks)
    return Report(passed=passed, checks=checks, metrics=mets, skipped=skipped, thresholds=th,
                  shape=(shape[0], shape[1]), dynamic_range=dr.upper(),
                  candidate=getattr(cand, "path", None), reference=getattr(ref, "path", None),
                  notes=notes, maps=maps)


def compare_with_profile(cand, ref, profile: str, thresholds=None, metrics=None, **kw) -> Report:
    """:func:`compare_images` under a named profile (``oracle/profiles.py``): its thresholds (or
    ``thresholds``, already merged with it), its metrics for these images (or ``metrics``), and
    every check it does not run listed in the report's ``skipped`` with the reason."""
    from .profiles import profile_metrics, profile_skips, profile_thresholds
    th = profile_thresholds(profile) if thresholds is None else thresholds
    report = compare_images(cand, ref, th, metrics or profile_metrics(profile, cand, ref), **kw)
    if not metrics:
        report.skipped.update(profile_skips(profile, cand, ref))
    return report


def radiometry(c_rgb: np.ndarray, r_rgb: np.ndarray, highlight_fraction: float) -> dict:
    """Whole-image radiometric agreement, blind to where the light falls: per channel, the mean
    radiance of the candidate over the reference's (an exposure error or a colour cast moves these
    ratios by its size); and the mean luminance over the reference's brightest
    ``highlight_fraction`` of pixels (a missing, clipped or misplaced specular lobe moves this).
    ``*_dev`` are the largest deviations from 1."""
    ref_mean = r_rgb.reshape(-1, 3).mean(axis=0)
    cand_mean = c_rgb.reshape(-1, 3).mean(axis=0)
    # a channel black in both images agrees; black in the reference only is an infinite ratio
    ratios = np.where(ref_mean > 0, cand_mean / np.maximum(ref_mean, 1e-30), np.where(cand_mean > 0, np.inf, 1.0))
    lum_r, lum_c = (x @ np.array([0.2126, 0.7152, 0.0722]) for x in (r_rgb, c_rgb))
    n = max(1, int(round(highlight_fraction * lum_r.size)))
    top = np.argsort(lum_r.ravel())[-n:]
    h_ref, h_cand = float(lum_r.ravel()[top].mean()), float(lum_c.ravel()[top].mean())
    h_ratio = h_cand / h_ref if h_ref > 0 else (1.0 if h_cand == 0 else float("inf"))
    return {"channel_ratios": [float(x) for x in ratios], "channel_ratio_dev": float(np.max(np.abs(ratios - 1.0))),
            "highlight_pixels": n, "highlight_ratio": h_ratio, "highlight_ratio_dev": abs(h_ratio - 1.0)}


def _aov_checks(cand, ref, shape, th, mets, gate, unavailable):
    both = [k for k in ("component", "yarn_index", "depth", "normal", "sh_normal")
            if k in cand and k in ref]
    if not both:
        unavailable("aov", "the images do not both carry any of the layers component, "
                           "yarn_index, depth, normal")
        return
    aov: dict[str, Any] = {}
    mask = None
    src = next((k for k in ("component", "yarn_index", "depth") if k in both), None)
    if src is not None:
        mc = M.coverage_mask({src: _layer2d(cand, src, "candidate", shape)}, src)
        mr = M.coverage_mask({src: _layer2d(ref, src, "reference", shape)}, src)
        iou = M.coverage_iou(mc, mr)
        aov["coverage"] = {"layer": src, "iou": iou,
                           "candidate_fraction": float(mc.mean()), "reference_fraction": float(mr.mean())}
        gate("coverage_iou", iou, ">=", "coverage_iou_min")
        mask = mc & mr
    if mask is None:
        mask = np.ones(shape[:2], bool)
    if "depth" in both:
        e = M.depth_error(_layer2d(cand, "depth", "candidate", shape),
                          _layer2d(ref, "depth", "reference", shape), mask)
        s = M.summarize(e)
        aov["depth_rel_error"] = s
        if s["count"]:
            gate("depth_rel_p95", s["p95"], "<=", "depth_rel_p95_max")
    nk = "normal" if "normal" in both else ("sh_normal" if "sh_normal" in both else None)
    if nk:
        nc, nr = np.asarray(cand[nk]), np.asarray(ref[nk])
        if nc.shape != (*shape[:2], 3) or nr.shape != (*shape[:2], 3):
            raise CompareInputError(f"layer '{nk}' must be {shape[1]}x{shape[0]}x3 in both images, "
                                    f"got {nc.shape} and {nr.shape}")
        s = M.summarize(M.normal_angle_error_deg(nc, nr, mask))
        s["layer"] = nk
        aov["normal_angle_deg"] = s
        if s["count"]:
            gate("normal_angle_p95_deg", s["p95"], "<=", "normal_p95_deg_max")
    if "yarn_index" in both:
        yc = _layer2d(cand, "yarn_index", "candidate", shape)
        yr = _layer2d(ref, "yarn_index", "reference", shape)
        m = mask & M.coverage_mask({"yarn_index": yc}, "yarn_index") \
            & M.coverage_mask({"yarn_index": yr}, "yarn_index")
        agr = M.index_agreement(yc, yr, m)
        aov["yarn_index_agreement"] = agr
        if agr is not None:
            gate("yarn_index_agreement", agr, ">=", "yarn_index_agreement_min")
    mets["aov"] = aov


def compare_files(candidate: str, reference: str, thresholds=None, metrics=None, *,
                  dynamic_range: str = "auto") -> Report:
    """:func:`compare_images` on two files read with :func:`mitsuba_fabric.imageio.read_image`."""
    c = mio.read_image(candidate)
    r = mio.read_image(reference)
    return compare_images(c, r, thresholds, metrics, dynamic_range=dynamic_range)


# --------------------------------------------------------------------------------------------
# Heatmap
# --------------------------------------------------------------------------------------------
HEATMAP_KINDS = ("auto", "flip", "abs", "deltae", "ztest")


def write_heatmap(report: Report, path: str, kind: str = "auto",
                  reference_rgb: np.ndarray | None = None) -> dict:
    """Write a per-pixel error heatmap PNG (native resolution); returns its description.

    * ``flip``: FLIP map, magma colormap, fixed scale [0, 1].
    * ``abs``: mean absolute error over channels, viridis, scale [0, p99] (written in the result).
    * ``deltae``: CIEDE2000, viridis, scale [0, 10].
    * ``ztest``: the reference's luminance dimmed to 25 % grey, pixels failing the Z-test red.
    * ``auto``: flip if computed, else ztest if computed, else abs.
    """
    import matplotlib
    matplotlib.use("Agg", force=False)
    from matplotlib import colormaps

    if kind not in HEATMAP_KINDS:
        raise CompareInputError(f"heatmap kind must be one of {', '.join(HEATMAP_KINDS)}")
    if kind == "auto":
        kind = "flip" if "flip" in report.maps else ("ztest" if "ztest_failed" in report.maps else "abs")
    if kind == "ztest":
        if "ztest_failed" not in report.maps:
            raise CompareInputError("heatmap kind 'ztest' needs the Z-test to have run")
        failed = report.maps["ztest_failed"]
        if reference_rgb is not None:
            grey = mio.srgb_oetf(M.luminance(reference_rgb)) * 0.25
        else:
            grey = np.zeros(failed.shape)
        img = np.repeat(grey[:, :, None], 3, axis=2)
        img[failed] = (1.0, 0.0, 0.0)
        mio.write_png_uint8(path, np.round(img * 255).astype(np.uint8))
        return {"kind": "ztest", "failed_pixels": int(failed.sum())}
    key = {"flip": "flip", "abs": "abs", "deltae": "deltae"}[kind]
    if key not in report.maps:
        raise CompareInputError(f"heatmap kind '{kind}' needs that metric to have been computed")
    m = report.maps[key]
    if kind == "flip":
        vmax, cmap = 1.0, "magma"
    elif kind == "deltae":
        vmax, cmap = 10.0, "viridis"
    else:
        vmax, cmap = float(np.percentile(m, 99)) or float(m.max()) or 1.0, "viridis"
    rgba = colormaps[cmap](np.clip(m / vmax, 0.0, 1.0))
    mio.write_png_uint8(path, np.round(rgba[:, :, :3] * 255).astype(np.uint8))
    return {"kind": kind, "colormap": cmap, "vmin": 0.0, "vmax": vmax}


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------
_DESCRIPTION = """Compare a candidate render (EXR or 8-bit sRGB PNG) against a reference EXR:
per-pixel Z-test against the reference variance (Sidak-corrected), FLIP, PSNR, relMSE,
CIEDE2000 and AOV checks (coverage IoU, depth, normals, yarn index).
Exit status: 0 pass, 1 fail, 2 usage or input error."""


def _crop_window(text: str) -> tuple[int, int, int, int]:
    try:
        return mio.parse_window(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _threshold_help() -> str:
    return ", ".join(f"{k}={v}" for k, v in DEFAULT_THRESHOLDS.items())


def _configure(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    p.add_argument("candidate", help="candidate image (.exr, or 8-bit sRGB .png)")
    p.add_argument("reference", help="reference image (.exr with optional 'variance' layer)")
    p.add_argument("--json", metavar="REPORT.json", help="write the JSON report here ('-' = stdout)")
    p.add_argument("--heatmap", metavar="HEAT.png", help="write an error heatmap PNG")
    p.add_argument("--heatmap-kind", choices=HEATMAP_KINDS, default="auto",
                   help="heatmap content (default: auto = flip, else ztest, else abs)")
    p.add_argument("--thresholds", "-t", action="append", metavar="KEY=VALUE[,KEY=VALUE...]|FILE.json",
                   help="override thresholds; repeatable, comma-separated, or a JSON file "
                        "(VALUE 'off' disables a gate). Defaults: " + _threshold_help())
    p.add_argument("--metric", "-m", action="append", metavar="NAME",
                   help=f"metric(s) to evaluate, repeatable or comma-separated: {', '.join(METRICS)}, "
                        "all (default: all that the inputs allow)")
    p.add_argument("--dynamic-range", choices=("auto", "ldr", "hdr"), default="auto",
                   help="auto: LDR when either image is a PNG, else HDR")
    p.add_argument("--variance-mode", choices=("auto", *VARIANCE_MODES), default="auto",
                   help="candidate variance model (default auto: robust = max(reference variance x "
                        "ref spp / cand spp, candidate's own pass variance); see docs/oracle.md)")
    p.add_argument("--crop", type=_crop_window, metavar="X,Y,W,H",
                   help="the candidate shows this window of the reference (reference pixels); a candidate "
                        "an integer multiple of the (window's) size is box-downsampled to it")
    p.add_argument("--quiet", "-q", action="store_true", help="print only the final result line")
    p.add_argument("--profile", default="default", help="threshold profile: default, realtime "
                   "(see mitsuba_fabric.oracle.profiles); --thresholds override it")
    return p


def add_subparser(subparsers) -> argparse.ArgumentParser:
    """Add the ``compare`` subcommand to an argparse ``subparsers`` object; sets ``func=run``."""
    p = subparsers.add_parser("compare", help="compare a render against a reference (oracle)",
                              description=_DESCRIPTION,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    _configure(p)
    p.set_defaults(func=run)
    return p


def _err(msg: str) -> int:
    print(f"mitsuba-fabric compare: error: {msg}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    """Execute a parsed ``compare`` command; returns the exit code (0 pass, 1 fail, 2 error)."""
    for opt in ("json", "heatmap"):
        out = getattr(args, opt, None)
        if out and out != "-":
            d = os.path.dirname(os.path.abspath(out))
            if not os.path.isdir(d):
                return _err(f"--{opt} {out}: directory '{d}' does not exist")
    try:
        cand = mio.read_image(args.candidate)
        ref = mio.read_image(args.reference)
        from .profiles import PROFILES, with_overrides
        profile = getattr(args, "profile", "default")
        if profile not in PROFILES:
            return _err(f"--profile {profile}: unknown; allowed: {', '.join(PROFILES)}")
        th = with_overrides(profile, args.thresholds, parse_thresholds)
        # (fitted first: the profile's metrics depend on the layers that remain)
        cand, ref, fit_notes = fit_to_reference(cand, ref, getattr(args, "crop", None))
        report = compare_with_profile(cand, ref, profile, th, args.metric, dynamic_range=args.dynamic_range,
                                      variance_mode=getattr(args, "variance_mode", "auto"))
        report.notes[:0] = fit_notes
        report.candidate, report.reference = args.candidate, args.reference
        if args.heatmap:
            info = write_heatmap(report, args.heatmap, args.heatmap_kind,
                                 reference_rgb=M.as_rgb(ref["rgb"]))
            info["path"] = args.heatmap
            report.metrics["heatmap"] = info
        if args.json:
            text = report.to_json()
            if args.json == "-":
                print(text)
            else:
                _write_text_atomic(args.json, text + "\n")
    except (mio.ImageIOError, CompareInputError) as e:
        return _err(str(e))
    except OSError as e:
        return _err(f"{getattr(e, 'filename', '') or ''}: {e.strerror or e}")
    if args.quiet:
        print("PASS" if report.passed else "FAIL")
    elif args.json != "-":
        print(report.summary())
    return 0 if report.passed else 1


def _write_text_atomic(path: str, text: str) -> None:
    def _w(tmp):
        with open(tmp, "w") as f:
            f.write(text)
    mio.atomic_write(path, _w)


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry point: ``python -m mitsuba_fabric.oracle.compare CANDIDATE REFERENCE``."""
    p = argparse.ArgumentParser(prog="python -m mitsuba_fabric.oracle.compare",
                                description=_DESCRIPTION,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    _configure(p)
    return run(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
