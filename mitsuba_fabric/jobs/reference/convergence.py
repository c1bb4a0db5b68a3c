"""``mitsuba-fabric convergence SCENE``: error against run time, and a tracer-settings sweep.

**Convergence.** At 1, 2, 4, ... ``max_spp`` samples per pixel the scene is rendered whole, in one
``mi.render`` call (after a warm-up call at the same spp that compiles its kernel; compilation is
reported apart), and the *wall time of that render* is the time axis -- not a sum of 1-spp passes,
which would make the time slope equal the spp slope by construction and hide any cost that is not
linear in spp. Each image is compared with a reference of at least ``REFERENCE_FACTOR`` (16) x
``max_spp`` samples: relMSE (``mean((c - r)^2 / (r^2 + eps))``,
eps = 0.01), the same with the reference's own noise subtracted (``relmse_corrected =
mean(((c - r)^2 - var_r) / (r^2 + eps))``, an unbiased estimate of the candidate's relMSE against
the *expected* image), HDR-FLIP and PSNR. The slope of log(relMSE) against log(time) is fitted by
least squares: -1 for an unbiased Monte Carlo estimator whose cost is linear in spp; flatter
when a bias (or the reference's noise) dominates. A level whose corrected relMSE is <= 0 (below the
reference's noise) cannot enter a log fit: it is listed in ``excluded_from_fit`` with the reason,
printed and plotted hollow, never silently dropped.

**Sweep** (``--sweep``): tracer settings (``hit_threshold``, ``max_steps``, ``relaxation`` and the
pixel ``footprint``, one at a time around the defaults) against a *conservative exact-geometry*
reference (hit_threshold 1e-4, relaxation 0.5, max_steps 8192, footprint 0) at 16 x the largest
sweep spp. Each setting is rendered at ``spp / 4`` and ``spp`` (error against time per setting: the
bias does not shrink with spp, the noise does). Reported per setting and spp: wall time of the
render, mean sphere-tracing steps of the camera rays, the
image bias (noise-corrected relMSE, relative difference of the image mean with its z-score, the
multi-scale Z-test verdict) and the geometric bias of the pixel-centre AOVs (coverage IoU,
fraction of missed hits, depth and normal errors).

Outputs: ``OUT/NAME_convergence.csv|png|json`` and ``OUT/NAME_sweep.csv|json``.
"""
from __future__ import annotations

import csv
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from ...model.errors import FabricError
from ...model.settings import TracerSettings
from . import catalog as C
from ..arguments import resolution as resolution_arg
from .scene_edit import SceneDoc

RELMSE_EPS = 0.01
#: A convergence reference has at least this many times the largest candidate spp, so that its own
#: noise is <= 1/16 of the candidate's at every level.
REFERENCE_FACTOR = 16
# the reference: smaller hit threshold and steps, a large budget; the default pixel footprint
# (part of the model: cone tracing)
CONSERVATIVE = {"hit_threshold": 1e-4, "relaxation": 0.5, "max_steps": 8192, "footprint": TracerSettings().footprint}
SWEEP = {
    "hit_threshold": [3e-4, 1e-3, 3e-3, 1e-2, 3e-2],
    "max_steps": [16, 32, 64, 128, 512],
    "relaxation": [0.6, 0.8, 0.95, 1.0],
    "footprint": [0.0, 0.25, 0.5, 1.0],
}
DEFAULTS = {k: v for k, v in TracerSettings().as_dict().items() if k in SWEEP}


def relmse(c, r, var_r=None, var_c=None, eps=RELMSE_EPS) -> float:
    d2 = (np.asarray(c, np.float64) - r) ** 2
    if var_r is not None:
        d2 = d2 - var_r
    if var_c is not None:
        d2 = d2 - var_c
    return float(np.mean(d2 / (np.asarray(r, np.float64) ** 2 + eps)))


def fit_slope(x, y) -> float | None:
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = (x > 0) & (y > 0) & np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 2:
        return None
    return float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0])


def _doc_for(scene_arg: str, catalog_path) -> tuple[SceneDoc, C.SceneEntry | None, str]:
    try:
        entries = {e.name: e for e in C.load_catalog(catalog_path)}
    except FabricError:
        entries = {}
    if scene_arg in entries:
        e = entries[scene_arg]
        return SceneDoc(e.path), e, e.name
    if not os.path.isfile(scene_arg):
        raise FabricError(f"'{scene_arg}' is neither a reference scene name ({', '.join(entries)}) nor a file")
    return SceneDoc(scene_arg), None, Path(scene_arg).stem


def _load(doc: SceneDoc, resolution, settings=None):
    d = doc.copy()
    if resolution:
        d.set_resolution(*resolution)
    d.set_integrator_param("aovs", False)
    for k, v in (settings or {}).items():
        d.set_integrator_param(k, v)
    t0 = time.perf_counter()
    scene = d.load()
    return scene, time.perf_counter() - t0


def render_reference(doc, resolution, spp, passes=16, seed=8001, settings=None, progress=False):
    from .. import render as R
    scene, _ = _load(doc, resolution, settings)
    res = R.render_passes(scene, spp, passes, seed, progress=progress)
    return res.rgb.astype(np.float64), res.variance[..., :3].astype(np.float64), res.seconds, scene


def whole_renders(scene, levels, seed: int):
    """Yield (spp, wall seconds of one whole render at that spp, image, compile seconds) for each
    spp in ``levels``: a warm-up render at the same spp compiles the kernel, then a render with a
    fresh seed is timed (including the read-back of the image)."""
    import mitsuba as mi

    from ..render import pass_seed
    for i, spp in enumerate(levels):
        t0 = time.perf_counter()
        np.asarray(mi.render(scene, spp=spp, seed=pass_seed(seed, 0x80000000 + i)))
        compile_s = time.perf_counter() - t0
        t = time.perf_counter()
        img = np.asarray(mi.render(scene, spp=spp, seed=pass_seed(seed, i)), dtype=np.float64)[..., :3]
        yield spp, time.perf_counter() - t, img, compile_s


def _fit_with_exclusions(rows, xkey, ykey):
    """Slope of log y vs log x over the rows with y > 0, and the rows left out, with the reason."""
    excluded = [{"spp": r["spp"], "value": r[ykey], "reason": f"{ykey} <= 0 (below the reference's noise)"}
                for r in rows if not r[ykey] > 0]
    return fit_slope([r[xkey] for r in rows], [r[ykey] for r in rows]), excluded


def convergence(doc, name, *, ref_rgb, ref_var, resolution, max_spp=64, seed=1, out_dir=".",
                ref_label="", ref_spp=None, log=print) -> dict:
    """``ref_spp``: the reference's sample count; it must be >= REFERENCE_FACTOR x max_spp."""
    from ...oracle.metrics import flip_map, psnr
    if ref_spp is not None and ref_spp < REFERENCE_FACTOR * max_spp:
        raise FabricError(f"the reference has {ref_spp} spp: a convergence curve to {max_spp} spp needs "
                          f">= {REFERENCE_FACTOR * max_spp} ({REFERENCE_FACTOR} x)")
    scene, load_s = _load(doc, resolution)
    rows = []
    noise_floor = float(np.mean(ref_var / (ref_rgb ** 2 + RELMSE_EPS)))
    levels = [2 ** i for i in range(int(math.log2(max_spp)) + 1)]
    for spp, secs, img, comp in whole_renders(scene, levels, seed):
        _, fmean = flip_map(img, ref_rgb, "HDR")
        row = {"spp": spp, "seconds": secs, "compile_seconds": comp, "relmse": relmse(img, ref_rgb),
               "relmse_corrected": relmse(img, ref_rgb, ref_var), "flip_hdr": fmean,
               "psnr": psnr(img, ref_rgb), "reference_noise_relmse": noise_floor}
        rows.append(row)
        log(f"  {spp:5d} spp {secs:8.2f} s  relMSE {row['relmse']:.4g} (corrected {row['relmse_corrected']:.4g})"
            f"  FLIP {fmean:.4f}  PSNR {row['psnr']:.2f} dB")
    slope_t, excluded = _fit_with_exclusions(rows, "seconds", "relmse_corrected")
    slope_spp, _ = _fit_with_exclusions(rows, "spp", "relmse_corrected")
    for x in excluded:
        log(f"  {x['spp']} spp left out of the fit: {x['reason']} ({x['value']:.3g})")
    slope_raw = fit_slope([r["seconds"] for r in rows], [r["relmse"] for r in rows])
    slope_flip = fit_slope([r["seconds"] for r in rows], [r["flip_hdr"] for r in rows])
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with open(out_dir / f"{name}_convergence.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    summary = {"scene": name, "resolution": list(resolution), "reference": ref_label, "reference_spp": ref_spp,
               "load_seconds": load_s, "time_axis": "wall time of one whole render at that spp (kernel compiled)",
               "excluded_from_fit": excluded,
               "slope_relmse_corrected_vs_time": slope_t, "slope_relmse_corrected_vs_spp": slope_spp,
               "slope_relmse_raw_vs_time": slope_raw, "slope_flip_vs_time": slope_flip,
               "reference_noise_relmse": noise_floor, "rows": rows}
    (out_dir / f"{name}_convergence.json").write_text(json.dumps(summary, indent=2) + "\n")
    plot(rows, summary, out_dir / f"{name}_convergence.png")
    log(f"  slope of log relMSE (corrected) vs log time: {slope_t:.3f}  (vs spp {slope_spp:.3f}; raw "
        f"{slope_raw:.3f}; FLIP {slope_flip:.3f})")
    return summary


def plot(rows, summary, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    t = np.array([r["seconds"] for r in rows])
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.6))
    ax[0].loglog(t, [r["relmse"] for r in rows], "o-", label="relMSE")
    corr = np.array([r["relmse_corrected"] for r in rows])
    ok = corr > 0
    ax[0].loglog(t[ok], corr[ok], "s-", label="relMSE - ref. noise")
    if (~ok).any():     # below the reference's noise: drawn hollow at the noise floor, not dropped
        ax[0].loglog(t[~ok], np.full((~ok).sum(), summary["reference_noise_relmse"]), "s", mfc="none",
                     color="C1", label="corrected <= 0")
    if summary["slope_relmse_corrected_vs_time"] is not None and ok.sum() >= 2:
        k = np.exp(np.mean(np.log(corr[ok]) - summary["slope_relmse_corrected_vs_time"] * np.log(t[ok])))
        ax[0].loglog(t, k * t ** summary["slope_relmse_corrected_vs_time"], "k--", lw=0.8,
                     label=f"fit slope {summary['slope_relmse_corrected_vs_time']:.2f}")
    ax[0].axhline(summary["reference_noise_relmse"], color="grey", lw=0.8, ls=":", label="ref. noise")
    ax[0].set_xlabel("render time [s]")
    ax[0].set_ylabel("relMSE")
    ax[0].legend(fontsize=7)
    ax[1].loglog(t, [r["flip_hdr"] for r in rows], "o-", color="C2")
    ax[1].set_xlabel("render time [s]")
    ax[1].set_ylabel("HDR-FLIP (mean)")
    for a, r in ((ax[0], rows), (ax[1], rows)):
        for x, row in zip(t, r):
            a.annotate(str(row["spp"]), (x, row["relmse"] if a is ax[0] else row["flip_hdr"]), fontsize=6)
    fig.suptitle(f"{summary['scene']}: error vs time ({summary['resolution'][0]}x{summary['resolution'][1]})",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def sweep(doc, name, *, resolution, spp=16, passes=8, ref_spp=None, seed=1, out_dir=".", log=print,
          params=None) -> dict:
    """Every setting of ``params`` (default :data:`SWEEP`) at ``spp // 4`` and ``spp`` against the
    exact-geometry :data:`CONSERVATIVE` reference at ``ref_spp`` (default 16 x spp)."""
    from .. import render as R
    from ...oracle import compare_images
    from .stats import model_ztest
    ref_spp = ref_spp or REFERENCE_FACTOR * spp
    levels = sorted({max(spp // 4, passes), spp}) if spp >= 2 * passes else [spp]
    log(f"  exact-geometry reference {CONSERVATIVE} at {ref_spp} spp ...")
    t0 = time.perf_counter()
    r, rv, ref_secs, ref_scene = render_reference(doc, resolution, ref_spp, 16, 8002, CONSERVATIVE)
    ref_aov = R.pixel_centre_aovs(ref_scene)
    log(f"    {time.perf_counter() - t0:.1f} s (render {ref_secs:.1f} s)")
    settings = [("default", dict(DEFAULTS))]
    for p, values in (params or SWEEP).items():
        for v in values:
            if v == DEFAULTS[p]:
                continue
            settings.append((f"{p}={v}", DEFAULTS | {p: v}))
    rows = []
    for label, s in settings:
        scene, _ = _load(doc, resolution, s)
        aov = R.pixel_centre_aovs(scene)
        keys = ("depth", "normal", "yarn_index", "component")
        for lv in levels:
            t = time.perf_counter()
            # warm-up: one pass with the same spp per pass compiles the kernel that is timed below
            R.render_passes(scene, lv // passes, 1, seed + 500, progress=False)
            compile_s = time.perf_counter() - t
            t = time.perf_counter()
            res = R.render_passes(scene, lv, passes, seed, progress=False)
            wall = time.perf_counter() - t
            c, cv = res.rgb.astype(np.float64), res.variance[..., :3].astype(np.float64)
            mean_c, mean_r = c.mean(), r.mean()
            var_mean = (cv.sum() + rv.sum()) / c.size ** 2
            z_mean = (mean_c - mean_r) / math.sqrt(var_mean) if var_mean > 0 else 0.0
            # the verdict `compare` gives (robust candidate variance: the reference's, scaled to
            # this spp, or the candidate's own where larger, with the reference's dof)
            zt = model_ztest(c, r, rv, 15, mode="robust", reference_spp=ref_spp, candidate_spp=lv,
                             own_variance=cv, own_dof=passes - 1)
            rep = compare_images({"rgb": c} | {k: aov[k] for k in keys}, {"rgb": r} | {k: ref_aov[k] for k in keys},
                                 metrics=["aov"])
            am = rep.metrics["aov"]
            missed = float(((ref_aov["component"] > 0) & (aov["component"] == 0)).mean())
            spurious = float(((ref_aov["component"] == 0) & (aov["component"] > 0)).mean())
            row = {"setting": label, **s, "spp": lv, "render_seconds": wall, "compile_seconds": compile_s,
                   "mean_steps": float(aov["sdf_steps"].mean()),
                   "relmse": relmse(c, r), "relmse_bias": relmse(c, r, rv, cv), "mean_rel_diff": mean_c / mean_r - 1.0,
                   "mean_z": z_mean, "ztest_passed": zt["passed"],
                   "coverage_iou": am["coverage"]["iou"], "missed_px": missed, "spurious_px": spurious,
                   "depth_rel_p95": am.get("depth_rel_error", {}).get("p95"),
                   "normal_deg_p95": am.get("normal_angle_deg", {}).get("p95")}
            rows.append(row)
            log(f"  {label:20s} {lv:4d} spp {wall:7.2f} s  relMSE {row['relmse']:.3e} bias {row['relmse_bias']:+.2e}"
                f"  mean {100 * row['mean_rel_diff']:+.2f} % (z {z_mean:+.1f})  Z-test {'pass' if zt['passed'] else 'FAIL'}"
                f"  IoU {row['coverage_iou']:.4f}  missed {100 * missed:.2f} %  spurious {100 * spurious:.2f} %")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with open(out_dir / f"{name}_sweep.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    summary = {"scene": name, "resolution": list(resolution), "spp_levels": levels, "passes": passes,
               "reference": CONSERVATIVE | {"spp": ref_spp, "render_seconds": ref_secs}, "rows": rows}
    (out_dir / f"{name}_sweep.json").write_text(json.dumps(summary, indent=2, default=float) + "\n")
    return summary


def _fmt_slope(v) -> str:
    return "n/a" if v is None else f"{v:.2f}"


def sweep_markdown(conv: dict | None, sw: dict | None, command: str) -> str:
    """The tables of docs/validation.md "Error against render time" from a run's summaries."""
    out = ["## Error against render time", "", f"Written by `{command}` on a shared 2-core machine "
           "(wall times include the other jobs' load).", ""]
    if conv:
        out += [f"### Convergence: {conv['scene']} at {conv['resolution'][0]} x {conv['resolution'][1]}", "",
                f"Reference: {conv['reference']}. Time = wall time of one whole render at that spp (its "
                "kernel compiled beforehand).", "",
                "| spp | render time [s] | relMSE | relMSE − reference noise | HDR-FLIP | PSNR [dB] |",
                "|---:|---:|---:|---:|---:|---:|"]
        for r in conv["rows"]:
            out.append(f"| {r['spp']} | {r['seconds']:.3f} | {r['relmse']:.4g} | {r['relmse_corrected']:.4g} | "
                       f"{r['flip_hdr']:.4f} | {r['psnr']:.2f} |")
        fit_t = _fmt_slope(conv["slope_relmse_corrected_vs_time"])
        fit_s = _fmt_slope(conv["slope_relmse_corrected_vs_spp"])
        out += ["", f"Slope of log(relMSE − reference noise) against log(time): {fit_t} (against log spp: {fit_s})."
                + ("" if not conv["excluded_from_fit"] else " Left out of the fit: " + "; ".join(
                    f"{x['spp']} spp ({x['reason']})" for x in conv["excluded_from_fit"])), ""]
    if sw:
        ref = sw["reference"]
        out += [f"### Tracer settings against exact geometry: {sw['scene']} at {sw['resolution'][0]} x "
                f"{sw['resolution'][1]}", "",
                f"Reference: hit_threshold {ref['hit_threshold']}, relaxation {ref['relaxation']}, max_steps "
                f"{ref['max_steps']}, footprint {ref['footprint']} at {ref['spp']} spp. Each setting at "
                f"{' and '.join(map(str, sw['spp_levels']))} spp in {sw['passes']} passes. *bias* = relMSE minus "
                "the noise of both images (≈ 0 for an unbiased setting).", "",
                "| setting | spp | render time [s] | relMSE | bias (relMSE) | image mean | z of mean | coverage IoU | missed px | spurious px |",
                "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for r in sw["rows"]:
            out.append(f"| {r['setting']} | {r['spp']} | {r['render_seconds']:.2f} | {r['relmse']:.3e} | "
                       f"{r['relmse_bias']:+.2e} | {100 * r['mean_rel_diff']:+.2f} % | {r['mean_z']:+.1f} | "
                       f"{r['coverage_iou']:.4f} | {100 * r['missed_px']:.2f} % | {100 * r['spurious_px']:.2f} % |")
        out.append("")
    return "\n".join(out) + "\n"


def add_subparser(sub):
    from ..arguments import seed as _seed
    from ..arguments import spp as _spp
    p = sub.add_parser("convergence", help="relMSE/FLIP against render time, and a tracer-settings sweep",
                       description="Render SCENE (a reference-catalogue name or an XML file) progressively "
                       "to --max-spp and report relMSE, noise-corrected relMSE, HDR-FLIP and PSNR against a "
                       "reference vs render time (CSV, log-log PNG, fitted slope). With --sweep, also vary "
                       "hit_threshold, max_steps and relaxation and report bias vs time.")
    p.add_argument("scene")
    p.add_argument("--out", default="convergence", help="output folder (default: ./convergence)")
    p.add_argument("--max-spp", type=_spp, default=64, help="largest spp (a power of two; default 64)")
    p.add_argument("--resolution", type=resolution_arg, help="WxH (default: the catalogue's, else the scene's)")
    p.add_argument("--reference", help="reference EXR (rgb + variance); default: the committed reference if the "
                   "resolution matches, else one rendered at --reference-spp")
    p.add_argument("--reference-spp", type=_spp, help="render a fresh reference with this many spp (16 passes)")
    p.add_argument("--seed", type=_seed, default=1)
    p.add_argument("--sweep", action="store_true", help="also run the tracer-settings sweep")
    p.add_argument("--sweep-only", action="store_true", help="only the sweep")
    p.add_argument("--sweep-spp", type=_spp, default=16, help="largest sweep spp (also rendered at a quarter)")
    p.add_argument("--sweep-param", action="append", default=[], metavar="NAME=V1,V2",
                   help="sweep only these values (repeatable; NAME one of " + ", ".join(SWEEP) + ")")
    p.add_argument("--write-docs", metavar="FILE.md", help="write the section 'Error against render time' "
                   "of FILE.md from this run")
    p.add_argument("--catalog", default=str(C.DEFAULT_CATALOG))
    p.add_argument("--refs", default=str(C.DEFAULT_OUT))
    p.add_argument("--variant")
    p.set_defaults(func=cmd_convergence)


def cmd_convergence(args) -> int:
    import mitsuba_fabric as mf
    from ...imageio import read_exr
    if args.max_spp < 1 or args.max_spp & (args.max_spp - 1):
        print("error: --max-spp must be a power of two", file=sys.stderr)
        return 2
    try:
        doc, entry, name = _doc_for(args.scene, args.catalog)
    except FabricError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    mf.set_variant(args.variant or mf.default_variant())
    resolution = args.resolution or (entry.resolution if entry else doc.film_size())
    conv = sw = None
    params = None
    if args.sweep_param:
        params = {}
        for item in args.sweep_param:
            k, _, vals = item.partition("=")
            if k not in SWEEP or not vals:
                print(f"error: --sweep-param {item!r}: expected NAME=V1,V2 with NAME in {', '.join(SWEEP)}",
                      file=sys.stderr)
                return 2
            try:
                params[k] = [type(DEFAULTS[k])(float(v)) for v in vals.split(",")]
            except ValueError:
                print(f"error: --sweep-param {item!r}: values must be numbers", file=sys.stderr)
                return 2
    if args.write_docs:
        from ..arguments import writable_output
        why = writable_output(args.write_docs, "--write-docs")
        if why:
            print(f"error: {why}", file=sys.stderr)
            return 2
    try:
        if not args.sweep_only:
            print(f"convergence of {name} at {resolution[0]}x{resolution[1]}:")
            ref_path = args.reference
            if ref_path is None and args.reference_spp is None and entry is not None \
                    and entry.exr(args.refs).is_file() and tuple(entry.resolution) == tuple(resolution) \
                    and entry.spp >= REFERENCE_FACTOR * args.max_spp:
                ref_path = str(entry.exr(args.refs))
            if ref_path:
                L = read_exr(ref_path)
                if "variance" not in L:
                    print(f"error: {ref_path} has no variance layer", file=sys.stderr)
                    return 2
                ref_rgb = np.asarray(L["rgb"], np.float64)[..., :3]
                ref_var = np.asarray(L["variance"], np.float64)
                ref_spp = int(float(L.metadata.get("spp", 0))) or None
                label = f"{ref_path} ({ref_spp} spp)"
                if ref_spp is None or ref_spp < REFERENCE_FACTOR * args.max_spp:
                    print(f"error: reference {ref_path} has {ref_spp} spp; --max-spp {args.max_spp} needs >= "
                          f"{REFERENCE_FACTOR * args.max_spp} (give --reference-spp to render one)", file=sys.stderr)
                    return 2
                if ref_rgb.shape[:2] != (resolution[1], resolution[0]):
                    print(f"error: reference {ref_path} is {ref_rgb.shape[1]}x{ref_rgb.shape[0]}, "
                          f"not {resolution[0]}x{resolution[1]}", file=sys.stderr)
                    return 2
            else:
                ref_spp = args.reference_spp or REFERENCE_FACTOR * args.max_spp
                print(f"  rendering a reference at {ref_spp} spp ...")
                ref_rgb, ref_var, secs, _ = render_reference(doc, resolution, ref_spp)
                label = f"rendered here, {ref_spp} spp in 16 passes, {secs:.1f} s"
            print(f"  reference: {label}")
            conv = convergence(doc, name, ref_rgb=ref_rgb, ref_var=ref_var, resolution=resolution,
                               max_spp=args.max_spp, seed=args.seed, out_dir=args.out, ref_label=label,
                               ref_spp=ref_spp)
        if args.sweep or args.sweep_only:
            print(f"tracer-settings sweep of {name} at {resolution[0]}x{resolution[1]}, {args.sweep_spp} spp:")
            sw = sweep(doc, name, resolution=resolution, spp=args.sweep_spp, seed=args.seed, out_dir=args.out,
                       params=params)
        if args.write_docs:
            from .oracle_validation import write_section
            cmd = "mitsuba-fabric convergence " + " ".join(getattr(args, "argv", []) or [name])
            write_section(args.write_docs, sweep_markdown(conv, sw, cmd), "Error against render time")
            print(f"wrote {args.write_docs}")
    except FabricError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0
