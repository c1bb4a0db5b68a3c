"""Regression checks against the committed references (``mitsuba-fabric regression``).

* **Honest check**: re-render a catalogue scene at low spp (optionally only a crop window), test it
  against ``reference_images/NAME.exr`` with the multi-scale Z-test (:mod:`.stats`) and the AOV
  checks of the oracle (pixel-centre depth / normal / yarn index / coverage), and require no
  NaN/Inf. An honest renderer passes with probability >= 1 - alpha (measured: see
  ``false_alarm_rate``).
* **Planted defects** (:data:`DEFECTS`): bugs a real-time port typically has, planted in the scene
  (twist sign, R1/R2, missing cover, weave off by one yarn, half-pixel camera) or in the image
  (5 % colour shift, sRGB/linear mix-up). Each must be flagged.

Variance of the candidate (``mode``): :func:`mitsuba_fabric.oracle.multiscale.candidate_variance`,
the same model ``mitsuba-fabric compare`` uses (default ``"robust"``: the larger of the reference's
variance scaled by spp and the candidate's own pass variance).
"""
from __future__ import annotations

import json
import math
import sys
import time

import numpy as np

from ...model.errors import FabricError
from . import catalog as C
from .scene_edit import SceneDoc, image_colour_shift, image_srgb_as_linear
from ...oracle.multiscale import (DEFAULT_SCALES, VARIANCE_MODES as MODES, binomial_interval,
                                 summary_line)


# --------------------------------------------------------------------------------------------
# Defects
# --------------------------------------------------------------------------------------------
class Defect:
    def __init__(self, name, kind, apply, description, scenes, needs=None):
        self.name, self.kind, self.apply, self.description = name, kind, apply, description
        self.scenes = scenes          # catalogue scenes the defect is checked on; the first in CI
        self.needs = needs            # doc -> bool: whether the defect can change this scene at all


def _interlaced(doc: SceneDoc) -> bool:
    """Some fabric has both layers visible with >= 2 yarns each (else the weave is invisible)."""
    for shape in doc.fabrics():
        p = SceneDoc.fabric_params(shape)
        counts = [int(doc._value(p[f"{lay}.count"].get("value"))) for lay in ("warp", "weft")]
        visible = [p.get(f"{lay}.visible") is None or p[f"{lay}.visible"].get("value") != "false"
                   for lay in ("warp", "weft")]
        if min(counts) >= 2 and all(visible):
            return True
    return False


DEFECTS = {d.name: d for d in [
    Defect("twist_flipped", "scene", lambda doc: doc.flip_twist(),
           "every ply/fibre/cover twist negated (S <-> Z)", ["yarn_closeup_direct", "yarn_closeup"]),
    Defect("radii_swapped", "scene", lambda doc: doc.swap_radii(),
           "R1 (radius_width) and R2 (radius_height) swapped", ["yarn_closeup_direct", "plain_swatch_direct"]),
    Defect("cover_removed", "scene", lambda doc: doc.remove_cover(),
           "metallic cover dropped (cover_bandwidth 0)", ["metal_thread_direct", "metal_thread"]),
    Defect("weave_shifted", "scene", lambda doc: doc.shift_weave(1),
           "weave unit shifted by one warp end", ["satin_damask_direct", "plain_swatch_direct"], _interlaced),
    Defect("half_pixel_shift", "scene", lambda doc: doc.shift_camera(0.5, 0.0),
           "camera shifted by half a pixel (principal point)", ["plain_swatch_direct", "satin_damask"]),
    Defect("colour_shift_5pct", "image", lambda rgb: image_colour_shift(rgb, (1.05, 1.0, 1.0)),
           "red channel x 1.05", ["satin_damask_direct", "plain_swatch_direct"]),
    Defect("srgb_linear_mixup", "image", image_srgb_as_linear,
           "sRGB-encoded values written as linear", ["metal_thread_direct", "large_fabric"]),
]}


def applicable(defect: Defect, entry: C.SceneEntry) -> bool:
    """Whether a scene defect changes this scene (e.g. no cover to remove)."""
    if defect.kind == "image":
        return True
    try:
        doc = SceneDoc(entry.path)
        if defect.needs is not None and not defect.needs(doc):
            return False
        defect.apply(doc)
        return True
    except FabricError:
        return False


# --------------------------------------------------------------------------------------------
# Rendering a candidate
# --------------------------------------------------------------------------------------------
class Candidate:
    """A loaded candidate scene (catalogue scene, optional edit, optional crop) that can be
    rendered with different seeds without reloading (the compiled kernel is reused)."""

    def __init__(self, entry: C.SceneEntry, crop=None, doc: SceneDoc | None = None):
        doc = (doc or SceneDoc(entry.path)).copy()
        doc.set_resolution(*entry.resolution)
        if crop is not None:
            doc.set_crop(*crop)
        doc.set_integrator_param("aovs", False)
        self.entry, self.crop, self.doc = entry, crop, doc
        t0 = time.perf_counter()
        self.scene = doc.load()
        self.load_seconds = time.perf_counter() - t0
        self._aovs = None

    def aovs(self):
        from .. import render as R
        if self._aovs is None:
            self._aovs = R.pixel_centre_aovs(self.scene)
        return self._aovs

    def render(self, spp: int, seed: int, passes: int = 1):
        from .. import render as R
        if seed >= C.REFERENCE_SEED_MIN:
            raise FabricError(f"candidate seed {seed} collides with the reference seed range (>= {C.REFERENCE_SEED_MIN})")
        return R.render_passes(self.scene, spp, passes, seed, progress=False)

    def render_reference(self, seed: int):
        """An independent reference of this window: the catalogue entry's spp and passes at a
        seed of the reference range other than the committed reference's own."""
        from .. import render as R
        if seed < C.REFERENCE_SEED_MIN or seed == self.entry.seed:
            raise FabricError(f"independent reference seed {seed}: must be >= {C.REFERENCE_SEED_MIN} and not "
                              f"the committed reference's ({self.entry.seed})")
        return R.render_passes(self.scene, self.entry.spp, self.entry.passes, seed, progress=False)


def _crop(a, crop):
    if crop is None:
        return a
    x, y, w, h = crop
    return a[y:y + h, x:x + w]


CANDIDATE_PASSES = 8     # candidate passes for its own variance (robust mode)


def check_images(cand_rgb, ref_layers, ref_meta, *, cand_spp, crop=None, cand_aovs=None,
                 cand_variance=None, cand_dof=None, mode="robust", alpha=0.01,
                 scales=DEFAULT_SCALES, pixel_max_fail_fraction=0.0) -> dict:
    """Test a candidate image (already cropped) against a reference (full frame, cropped here)
    with :func:`mitsuba_fabric.oracle.compare_images`, the decision ``mitsuba-fabric compare``
    makes on the same files: multi-scale Z-test with the candidate-variance ``mode``, noise-corrected
    relMSE, non-finite values, and the AOV checks when ``cand_aovs`` is given."""
    from ...imageio import Layers
    from ...oracle import CompareInputError, compare_images
    r = _crop(np.asarray(ref_layers["rgb"], np.float64)[..., :3], crop)
    rv = _crop(np.asarray(ref_layers["variance"], np.float64), crop)
    rdof = ref_meta.get("variance_dof", ref_layers.metadata.get("variance_dof"))
    c = np.asarray(cand_rgb, np.float64)[..., :3]
    keys = ("depth", "normal", "yarn_index", "component")
    cl = {"rgb": c}
    if cand_variance is not None:
        cl["variance"] = np.asarray(cand_variance, np.float64)[..., :3]
    rl = {"rgb": r, "variance": rv}
    if cand_aovs is not None:
        cl |= {k: cand_aovs[k] for k in keys}
        rl |= {k: _crop(np.asarray(ref_layers[k], np.float32), crop) for k in keys}
    cmeta = {"spp": str(cand_spp), "reconstruction_filter": "box"}
    if cand_dof:
        cmeta["variance_dof"] = str(cand_dof)
    rmeta = {"spp": str(ref_meta["spp"]), "reconstruction_filter": ref_meta.get("reconstruction_filter", "box")}
    if rdof:
        rmeta["variance_dof"] = str(rdof)
    try:
        rep = compare_images(Layers(cl, metadata=cmeta), Layers(rl, metadata=rmeta),
                             thresholds={"ztest_alpha": alpha, "ztest_max_fail_fraction": pixel_max_fail_fraction},
                             variance_mode=mode, scales=scales)
    except CompareInputError as e:
        raise FabricError(str(e)) from None
    z = rep.metrics["ztest"]
    failed = [ch.name for ch in rep.failed_checks]
    aov_failed = [n for n in failed if not n.startswith(("ztest", "candidate_nonfinite", "relmse"))]
    out = {"ztest": {"passed": z["passed"], "alpha": z["alpha"], "mode": z["variance_mode"],
                     "scales": z["scales"], "max_abs_z": z["max_abs_z"]},
           "nonfinite": rep.metrics["candidate_nonfinite"],
           "relmse_excess": rep.metrics.get("relmse_excess"),
           "aov": None if cand_aovs is None else {
               "passed": not aov_failed, "failed": aov_failed,
               "metrics": json.loads(json.dumps(rep.to_dict()["metrics"].get("aov", {})))},
           "failed_checks": failed, "passed": rep.passed}
    return out


def flagged_by(result: dict) -> list[str]:
    why = []
    if not result["ztest"]["passed"]:
        why += [f"ztest[{s['label']}]" for s in result["ztest"]["scales"] if not s["passed"]]
    if result["nonfinite"]:
        why.append("nonfinite")
    if "relmse_excess" in result.get("failed_checks", []):
        why.append("relmse_excess")
    if result["aov"] is not None and not result["aov"]["passed"]:
        why += [f"aov:{n}" for n in result["aov"]["failed"]]
    return why


# --------------------------------------------------------------------------------------------
# Drivers
# --------------------------------------------------------------------------------------------
def _settings(entry, full: bool, spp=None):
    crop = None if full else entry.check.crop
    return crop, spp or (entry.check.spp if full or crop is None else entry.check.crop_spp)


def honest_check(entry, ref_dir=C.DEFAULT_OUT, *, full=False, seed=1, spp=None, mode="robust",
                 alpha=0.01, passes=None, candidate: Candidate | None = None, reference=None, **kw) -> dict:
    """An honest render judged against the committed reference, or ``reference`` = (layers,
    metadata), full-frame layers such as :func:`.oracle_validation.independent_references` makes."""
    layers, meta = reference or C.read_reference(entry, ref_dir)
    crop, spp = _settings(entry, full, spp)
    if candidate is not None:
        crop = candidate.crop
    cand = candidate or Candidate(entry, crop)
    passes = passes or (1 if mode in ("reference", "none") else min(CANDIDATE_PASSES, spp))
    t0 = time.perf_counter()
    res = cand.render(spp, seed, passes)
    seconds = time.perf_counter() - t0
    var = res.variance
    out = check_images(res.rgb, layers, meta, cand_spp=spp, crop=crop, cand_aovs=cand.aovs(),
                       cand_variance=var, cand_dof=passes - 1, mode=mode, alpha=alpha, **kw)
    out |= {"scene": entry.name, "seed": seed, "spp": spp, "crop": crop, "render_seconds": seconds,
            "stale": C.stale_reasons(entry, meta)}
    return out


def defect_check(defect: Defect, entry, ref_dir=C.DEFAULT_OUT, *, full=False, seed=1, spp=None,
                 alpha=0.01, mode="robust", crop=None, passes=None, candidate: Candidate | None = None,
                 **kw) -> dict:
    """Plant ``defect`` in ``entry`` and check it. ``crop`` overrides the catalogue's CI crop;
    ``candidate`` (an honest :class:`Candidate` with that crop) is reused for image defects."""
    layers, meta = C.read_reference(entry, ref_dir)
    crop0, spp = _settings(entry, full, spp)
    crop = crop if crop is not None else crop0
    passes = passes or (1 if mode in ("reference", "none") else min(CANDIDATE_PASSES, spp))
    t0 = time.perf_counter()
    if defect.kind == "image" and candidate is not None:
        cand = candidate
        crop = cand.crop
    else:
        doc = defect.apply(SceneDoc(entry.path)) if defect.kind == "scene" else None
        cand = Candidate(entry, crop, doc)
    res = cand.render(spp, seed, passes)
    rgb, aovs, var = res.rgb, cand.aovs(), res.variance
    if defect.kind == "image":
        # the defect acts on every pass alike: transform the mean and the pass spread consistently
        rgb_d = defect.apply(res.rgb)
        if var is not None:
            eps = 1e-3 * np.maximum(np.abs(res.rgb[..., :3]), 1e-4)
            slope = (defect.apply(res.rgb[..., :3] + eps) - rgb_d[..., :3]) / eps
            var = var[..., :3] * slope ** 2
        rgb = rgb_d
    out = check_images(rgb, layers, meta, cand_spp=spp, crop=crop, cand_aovs=aovs, alpha=alpha,
                       cand_variance=var, cand_dof=passes - 1, mode=mode, **kw)
    out |= {"scene": entry.name, "defect": defect.name, "seed": seed, "spp": spp, "crop": crop,
            "seconds": time.perf_counter() - t0, "flagged": not out["passed"], "flagged_by": flagged_by(out)}
    return out


def false_alarm_rate(entries, ref_dir=C.DEFAULT_OUT, *, trials=20, full=False, seed0=1, alpha=0.01,
                     log=None, **kw) -> dict:
    """Render ``trials`` reseeded honest candidates of each scene; count the failed checks."""
    rows = []
    for e in entries:
        crop, spp = _settings(e, full)
        cand = Candidate(e, crop)
        fails = {"any": 0, "ztest": 0, "aov": 0, "nonfinite": 0}
        per_scale: dict[str, int] = {}
        zmax = []
        t0 = time.perf_counter()
        for t in range(trials):
            r = honest_check(e, ref_dir, full=full, seed=seed0 + t, alpha=alpha, candidate=cand, **kw)
            fails["any"] += not r["passed"]
            fails["ztest"] += not r["ztest"]["passed"]
            fails["aov"] += r["aov"] is not None and not r["aov"]["passed"]
            fails["nonfinite"] += r["nonfinite"] > 0
            for s in r["ztest"]["scales"]:
                per_scale[s["label"]] = per_scale.get(s["label"], 0) + (not s["passed"])
            zmax.append(max(s["max_abs_z"] for s in r["ztest"]["scales"]))
        row = {"scene": e.name, "trials": trials, "spp": spp, "crop": crop, "failures": fails,
               "per_scale_failures": per_scale, "max_abs_z_median": float(np.median(zmax)),
               "seconds": time.perf_counter() - t0}
        rows.append(row)
        if log:
            log(f"  {e.name:22s} {fails['any']:2d}/{trials} failed (ztest {fails['ztest']}, aov {fails['aov']}, "
                f"nonfinite {fails['nonfinite']}) {row['seconds']:.0f} s")
    k = sum(r["failures"]["any"] for r in rows)
    n = sum(r["trials"] for r in rows)
    lo, hi = binomial_interval(k, n)
    return {"alpha": alpha, "failed": k, "trials": n, "rate": k / n if n else 0.0,
            "ci95": [lo, hi], "scenes": rows}


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------
def add_subparser(sub):
    from ..arguments import float_in, int_in
    from ..arguments import seed as _seed
    p = sub.add_parser("regression", help="check low-spp re-renders and planted defects against the references",
                       description="Re-render reference scenes at low spp and test them against the "
                       "committed references (multi-scale Z-test + AOV checks); plant defects and check "
                       "that they are flagged; measure the false-alarm rate over reseeded honest renders.")
    p.add_argument("--only", action="append", default=[], metavar="NAME[,NAME]", help="scene names (default: all)")
    p.add_argument("--refs", default=str(C.DEFAULT_OUT), help="reference folder")
    p.add_argument("--catalog", default=str(C.DEFAULT_CATALOG))
    p.add_argument("--full", action="store_true", help="full frame at check.spp (default: the CI crop at check.crop_spp)")
    p.add_argument("--honest", action="store_true", help="one honest re-render per scene")
    p.add_argument("--defects", nargs="?", const="default", metavar="all|default|NAME[,NAME]",
                   help="planted defects: 'default' = each on its own scenes, 'all' = every defect on every scene")
    p.add_argument("--false-alarm", type=int_in(1, 100000, "a trial count"), metavar="TRIALS",
                   help="reseeded honest renders per scene")
    p.add_argument("--alpha", type=float_in(0.0, 1.0, "a significance level"), default=0.01)
    p.add_argument("--mode", choices=MODES, default="robust", help="candidate variance (see the module doc)")
    p.add_argument("--seed", type=_seed, default=1, help=f"first candidate seed, below the reference seeds "
                   f"({C.REFERENCE_SEED_MIN})")
    p.add_argument("--json", help="write the full report here")
    p.add_argument("--variant")
    p.set_defaults(func=cmd_regression)
    return p


def cmd_regression(args) -> int:
    import mitsuba_fabric as mf
    try:
        entries = C.select(C.load_catalog(args.catalog), args.only)
    except FabricError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    from ..arguments import writable_output
    if args.json and writable_output(args.json, "--json"):
        print(f"error: {writable_output(args.json, '--json')}", file=sys.stderr)
        return 2
    last_seed = args.seed + (args.false_alarm or 1) - 1
    if last_seed >= C.REFERENCE_SEED_MIN:
        print(f"error: --seed {args.seed}: candidate seeds (up to {last_seed}) must stay below the reference "
              f"seeds, i.e. < {C.REFERENCE_SEED_MIN}", file=sys.stderr)
        return 2
    if not (args.honest or args.defects or args.false_alarm):
        args.honest = True
    mf.set_variant(args.variant or mf.default_variant())
    report = {"full": args.full, "alpha": args.alpha, "mode": args.mode}
    ok = True
    log = lambda s: print(s, flush=True)  # noqa: E731
    if args.honest:
        log("honest re-renders:")
        rows = []
        for e in entries:
            r = honest_check(e, args.refs, full=args.full, seed=args.seed, alpha=args.alpha, mode=args.mode)
            ok &= r["passed"]
            log(f"  {e.name:22s} {'PASS' if r['passed'] else 'FAIL'} {r['spp']} spp "
                f"{'crop ' + str(list(r['crop'])) if r['crop'] else 'full'} {r['render_seconds']:.1f} s | "
                f"{summary_line(r['ztest'])}" + (f" | aov failed {r['aov']['failed']}" if r['aov'] and not r['aov']['passed'] else ""))
            for why in r["stale"]:
                log(f"    note: reference may be stale: {why}")
            rows.append(_slim(r))
        report["honest"] = rows
    if args.defects:
        log("planted defects:")
        by_name = {e.name: e for e in entries}
        if args.defects in ("default", "all"):
            names = list(DEFECTS)
        else:
            names = [n.strip() for n in args.defects.split(",") if n.strip()]
            bad = [n for n in names if n not in DEFECTS]
            if bad:
                print(f"error: unknown defect(s) {bad}; known: {', '.join(DEFECTS)}", file=sys.stderr)
                return 2
        rows = []
        for n in names:
            d = DEFECTS[n]
            targets = entries if args.defects == "all" else [by_name[s] for s in d.scenes if s in by_name]
            for e in targets:
                if not applicable(d, e):
                    log(f"  {n:18s} {e.name:22s} n/a")
                    continue
                r = defect_check(d, e, args.refs, full=args.full, seed=args.seed, alpha=args.alpha, mode=args.mode)
                ok &= r["flagged"]
                log(f"  {n:18s} {e.name:22s} {'flagged' if r['flagged'] else 'MISSED '} by "
                    f"{', '.join(r['flagged_by']) or '-'}")
                rows.append(_slim(r))
        report["defects"] = rows
    if args.false_alarm:
        log(f"false-alarm rate ({args.false_alarm} reseeded honest renders per scene, alpha {args.alpha}, "
            f"mode {args.mode}):")
        fa = false_alarm_rate(entries, args.refs, trials=args.false_alarm, full=args.full,
                              alpha=args.alpha, seed0=args.seed, log=log, mode=args.mode)
        log(f"  total: {fa['failed']}/{fa['trials']} = {100 * fa['rate']:.1f} % "
            f"(95 % CI {100 * fa['ci95'][0]:.1f}-{100 * fa['ci95'][1]:.1f} %)")
        report["false_alarm"] = fa
    if args.json:
        _write_json(args.json, report)
    return 0 if ok else 1


def _write_json(path, obj) -> None:
    """Write JSON under a temporary name, then rename: never a half-written report."""
    import os
    tmp = f"{path}.part{os.getpid()}"
    try:
        with open(tmp, "w") as f:
            json.dump(obj, f, indent=2, default=_json_default)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _json_default(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        v = float(o)
        return v if math.isfinite(v) else None
    if isinstance(o, np.ndarray):
        return None
    return str(o)


def _slim(r: dict) -> dict:
    """Drop the per-pixel maps from a result for JSON."""
    out = dict(r)
    out["ztest"] = dict(r["ztest"])
    out["ztest"]["scales"] = [{k: v for k, v in s.items() if k != "failed_map"} for s in r["ztest"]["scales"]]
    return out
