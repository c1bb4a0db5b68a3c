"""Exact geometry figures (prints them; not a test): what the former footprint rule did to the
images, and what the step-budget fallback resolves.

    python benchmarks/exact_geometry.py [--only fattening,large,budget] [--stability-json FILE]

* **fattening**: pixel-centre yarn masks of ``scenes/default.xml`` and of a gappy, stiff plain weave
  traced with exact geometry (the default, footprint 0) against the former rule (a 0.5-pixel band
  on the *bound* f, i.e. not divided by the Lipschitz factor L: emulated exactly as footprint
  0.5 x L, since the band is now divided by L) and against the opt-in 0.5-pixel band (divided by
  L). Reports yarn pixels, their excess over exact, and the IoU with the exact mask.
* **large**: image mean of ``scenes/large_fabric.xml`` (8192 x 5346 yarns seen whole) with the
  former rule and with exact geometry, at a reduced resolution.
* **budget**: the stability suite's twist_radius_10 and ply4_fibre_m20 yarns at 96 x 64, exact
  geometry: camera rays that spend the 512-step sphere-tracing budget (formerly shaded as a hit
  where they stopped), how many of those the brute-force truth says miss every yarn (the former
  phantom hits), and how many remain unresolved after the sign march (now: never hits).
* ``--stability-json FILE [FILE ...]``: formats the reports of ``mitsuba-fabric stability --json
  FILE`` as the stability table (markdown, in the suite's case order); a case in a later file
  replaces the same case of an earlier one (a rerun, or a run split over several processes).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time

import numpy as np

import mitsuba_fabric as mf

HERE = os.path.dirname(os.path.abspath(__file__))
SCENES = os.path.join(HERE, "..", "scenes")
OLD_FOOTPRINT = 0.5          # the former default band, in pixels


def _mask(aovs):
    return aovs["yarn_index"] >= 0


def _row(name, mask, exact):
    n, n0 = int(mask.sum()), int(exact.sum())
    iou = (mask & exact).sum() / max((mask | exact).sum(), 1)
    return f"| {name} | {n} | {100.0 * (n - n0) / max(n0, 1):+.1f} % | {iou:.3f} |"


def _lipschitz(scene):
    from mitsuba_fabric.tracing.registry import fabrics_in
    return max(f.field().lipschitz for f in fabrics_in(scene))


def fattening(res_default=(192, 144)):
    from mitsuba_fabric.jobs.reference import stability as S
    from mitsuba_fabric.jobs.render import load_scene
    scenes = [("scenes/default.xml", load_scene(os.path.join(SCENES, "default.xml"), res_default))]
    # a gappy plain weave of a stiff yarn: spacing 2.2 yarn widths, ply twist 3, fibre twist -16
    case = S.Case("gappy", "", {"radius_width": 0.15, "radius_height": 0.1, "plies": 2, "ply_twist": 3.0,
                                "fibres": 7, "fibre_twist": -16.0},
                  S.View(eye=(0.0, -1.6, 3.2), fov=30), spacing=0.66, counts=(8, 8), res=(160, 120))
    scenes.append(("gappy stiff plain weave (spacing 0.66 mm, R1 0.15 mm, L "
                   "{L:.0f})", S.load(S.scene_xml(case, S.fabric_xml(case, case.counts), [S._cam(case.view, (0, 0, 0))]))))
    print("| scene / rule | yarn pixels | vs exact | IoU vs exact |")
    print("|---|---|---|---|")
    for name, scene in scenes:
        L = _lipschitz(scene)
        w, h = scene.sensors()[0].film().crop_size()
        exact = _mask(S.trace_aovs(scene, footprint=0.0))
        old = _mask(S.trace_aovs(scene, footprint=OLD_FOOTPRINT * L))
        band = _mask(S.trace_aovs(scene, footprint=OLD_FOOTPRINT))
        print(f"| **{name.format(L=L)}**, {w}x{h}, L = {L:.1f} | | | |")
        print(_row(f"former default: {OLD_FOOTPRINT} px band on the bound", old, exact))
        print(_row(f"opt-in footprint {OLD_FOOTPRINT} (band / L)", band, exact))
        print(_row("exact (default, footprint 0)", exact, exact))


def large(res=(320, 180), spp=4):
    import mitsuba as mi
    from mitsuba_fabric.jobs.render import load_scene
    path = os.path.join(SCENES, "large_fabric.xml")
    print(f"| scenes/large_fabric.xml, {res[0]}x{res[1]}, {spp} spp | image mean | seconds |")
    print("|---|---|---|")
    for name, fp in (("former default (0.5 px band on the bound)", None), ("exact (default)", 0.0)):
        scene = load_scene(path, res)
        integ = scene.integrator()
        L = _lipschitz(scene)
        integ.settings = integ.settings.replace(footprint=OLD_FOOTPRINT * L if fp is None else fp)
        integ._tracer = None
        t = time.perf_counter()
        img = np.asarray(mi.render(scene, spp=spp, seed=1), dtype=np.float64)[..., :3]
        print(f"| {name} | {img.mean():.4f} | {time.perf_counter() - t:.0f} |")


def budget(res=(96, 64)):
    from mitsuba_fabric.jobs.reference import stability as S
    from mitsuba_fabric.model.settings import TracerSettings
    budget_steps = TracerSettings().max_steps
    print(f"| case, {res[0]}x{res[1]}, exact geometry | pixels | spent the {budget_steps}-step budget (formerly "
          "hits where they stopped) | of those, truth misses (former phantoms) | unresolved now | missed / "
          "phantom vs truth now |")
    print("|---|---|---|---|---|---|")
    for name in ("twist_radius_10", "ply4_fibre_m20"):
        case = dataclasses.replace(S.CASES_BY_NAME[name], res=res)
        counts, centre = S._main_view(case)
        scene = S.load(S.scene_xml(case, S.fabric_xml(case, counts), [S._cam(case.view, centre)]))
        d = S.trace_aovs(scene)
        truth = S.truth_trace(scene)
        spent = d["sdf_steps"] >= budget_steps
        r = S.compare_to_truth(d, truth, int(d["exhausted"].sum()))
        print(f"| {name} | {res[0] * res[1]} | {int(spent.sum())} | {int((spent & ~truth['hit']).sum())} | "
              f"{int(d['exhausted'].sum())} | {r['missed']} / {r['phantom']} |")


def verdict(t):
    v = "pass" if t["passed"] else "FAIL " + ",".join(t["failed_gates"])
    return v + (" (normal not gated: precision limit warned)" if t.get("precision_limit") else "")


def stability_table(paths):
    # a case in a later file replaces the same case of an earlier one (a rerun), in place
    cases = {}
    for p in paths:
        for c in json.load(open(p))["cases"]:
            cases[c["case"]] = c
    from mitsuba_fabric.jobs.reference.stability import CASES
    order = {c.name: k for k, c in enumerate(CASES)}
    rep = {"cases": sorted(cases.values(), key=lambda c: order.get(c["case"], len(order)))}
    print("| case | truth px | missed | phantom | depth p99 (features) | normal p95 (°) | exhausted | "
          "NaN/Inf | past sphere budget | steps mean | truth | other checks |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for c in rep["cases"]:
        t = c.get("truth")
        other = ", ".join(f"{k} {'pass' if c[k]['passed'] else 'FAIL'}"
                          + (" (normal not gated: precision limit warned)" if c[k].get("precision_limit") else "")
                          + (f" (depth rel p99 {c[k]['depth_rel_p99']:.1e})" if not c[k]["passed"]
                             and "depth_rel_p99" in c[k] else "")
                          for k in ("translation", "mirror", "scale") if k in c)
        if t is None or "error" in t:
            print(f"| {c['case']} | {t.get('error') if t else '-'} |" + " |" * 10 + f" {other} |")
            continue
        print(f"| {c['case']} | {t['truth_px']} | {t['missed']} | {t['phantom']} | {t['depth_p99_features']:.2g} | "
              f"{t['normal_p95_deg']:.2f} | {t['exhausted']} | {t['nonfinite']} | {t['past_sphere_budget']} | "
              f"{t['steps_mean']:.0f} | {verdict(t)} | {other} |")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--only", default="fattening,large,budget")
    ap.add_argument("--large-resolution", default="320x180")
    ap.add_argument("--stability-json", nargs="+", metavar="FILE")
    args = ap.parse_args()
    if args.stability_json:
        stability_table(args.stability_json)
        return
    mf.set_variant(mf.default_variant())
    parts = args.only.split(",")
    t0 = time.perf_counter()
    if "fattening" in parts:
        fattening()
        print()
    if "large" in parts:
        large(tuple(int(v) for v in args.large_resolution.split("x")))
        print()
    if "budget" in parts:
        budget()
        print()
    print(f"({time.perf_counter() - t0:.0f} s on a shared 2-core machine)")


if __name__ == "__main__":
    main()
