"""How often the oracle (``mitsuba-fabric compare``'s decision, :func:`.regression.check_images`)
fails honest renders, and whether it flags every planted defect on every reference scene.

Per reference scene, in this order:

1. **Settings from a power estimate** (:func:`colour_shift_power`, :func:`detection_settings`),
   made from the committed reference alone, before anything is rendered. The weakest planted
   defect is the 5 % red-channel shift; its expected |z| on a block of n pixels is
   ``0.05 * sum(r) / sqrt(sum(v_r * (1 + k(P) * spp_r / spp)) + floor)`` (the reference's variance
   of the mean v_r; the candidate's, var_r * spp_r / spp, inflated by the robust mode's
   max(scaled, own) with P passes, k(P) = E[max(1, chi2_{P-1} / (P-1))]). The crop (the
   catalogue's CI window, then larger squares that contain it, then the full frame:
   :func:`detection_windows`) and the detection spp (16, then the reference's) are the cheapest
   pair whose best block clears the critical value of its scale by :data:`POWER_MARGIN`.
2. **False alarms**: ``trials`` honest re-renders of that crop at fresh seeds, cycling 4, 8, 16 spp
   and the reference's spp (the detection spp is one of them), ``min(spp, 8)`` passes as
   ``mitsuba-fabric render`` does; the scene is loaded and compiled once and re-rendered with new
   seeds (every trial is an independent render). The trials cycle over ``references``
   references of the crop (:func:`independent_references`): the committed one and independent
   renders of the crop at the catalogue's spp and passes, so that they do not all share one
   reference's error; the report gives the false alarms per reference and the references'
   agreement with each other. Each trial is compared with its reference exactly as ``compare``
   compares two files. An honest renderer fails with probability <= alpha
   per comparison, so the count over n trials is at most Binomial(n, alpha); the study passes
   when the total does not exceed that distribution's 95 % quantile (:func:`binomial_upper`).
3. **Planted defects** (:data:`.regression.DEFECTS`): every defect on the scene if it can change
   it, at the detection settings, one seed, with the check that flagged it and its value; a defect
   the image's Z-test did not flag there (the AOV checks alone, or nothing) is tried again on the
   full frame at the same spp and seed, since a port's image is judged at its full frame too.

``mitsuba-fabric regression --validation-report docs/validation.md`` runs it and writes the section
"Oracle: false alarms and planted defects" of that file; ``--json`` keeps a part's results and
``--merge-json`` writes the section from several parts (e.g. two processes split with ``--only``).
"""
from __future__ import annotations

import json
import math
import platform
import subprocess
import time
from pathlib import Path

import numpy as np

from . import catalog as C
from . import regression as RG
from ...oracle.multiscale import DEFAULT_SCALES, binomial_interval, family_size, independent_pixels, pool
from ...oracle.ztest import DEFAULT_ABS_VAR_FLOOR, DEFAULT_REL_TOL, sidak_alpha, student_t_two_sided_p

SECTION = "Oracle: false alarms and planted defects"
#: Honest candidates' sample counts (the reference's own spp is added per scene): the issue's
#: promise is "any spp >= 4", 16 spp and the reference's spp.
FA_SPPS = (4, 8, 16)
#: ``mitsuba-fabric render``'s default pass count, min(spp, 8): the candidates a user compares.
MAX_PASSES = 8
#: Square sides tried for detection after the catalogue's CI window, smallest (cheapest) first,
#: each only where it contains that window; 0 = the whole frame.
CROP_LADDER = (48, 64, 96, 128, 0)
#: Detection spp tried: 16 (the issue's check spp), then the reference's own spp.
DETECT_SPP = 16
#: The weakest image defect, ``colour_shift_5pct`` (red x 1.05): its relative shift.
COLOUR_SHIFT = 0.05
#: Required expected |z| above the critical value: Phi(3.09) = 0.999, so a scene's 5 % shift is
#: missed with probability <= 0.1 % (<= 1.5 % over 15 scenes) if the variance model holds.
POWER_MARGIN = 3.09
#: References the false-alarm trials cycle over (the committed one and independent renders).
REFERENCES = 4
#: Seed of independent reference k of a scene: the catalogue seed + k x this (the reference seed
#: range, apart from every catalogue entry's own seed).
REFERENCE_SEED_STRIDE = 1000
DEFECT_SEED = 7
SEED0 = 100
#: Trial seeds of catalogue index i: SEED0 + i x SEED_STRIDE + t, so that split runs draw the same
#: seeds as one run; below the reference seeds (REFERENCE_SEED_MIN) for up to 29 scenes of up to
#: SEED_STRIDE trials each.
SEED_STRIDE = 300


def binomial_upper(n: int, p: float, q: float = 0.95) -> int:
    """Smallest k with P[Binomial(n, p) <= k] >= q: the most failures an honest oracle of level p
    shows in n trials, at confidence q."""
    acc = 0.0
    for k in range(n + 1):
        acc += math.comb(n, k) * p ** k * (1 - p) ** (n - k)
        if acc >= q:
            return k
    return n


def validation_crop(entry: C.SceneEntry, size: int = 32):
    """A size x size window centred on the catalogue's CI crop (fabric), inside the frame;
    ``size`` 0 = the whole frame."""
    W, H = entry.resolution
    if size == 0:
        return (0, 0, W, H)
    x, y, w, h = entry.check.crop or (0, 0, W, H)
    s = min(size, W, H)
    x0 = min(max(x + w // 2 - s // 2, 0), W - s)
    y0 = min(max(y + h // 2 - s // 2, 0), H - s)
    return (x0, y0, s, s)


def contains(outer, inner) -> bool:
    """Whether the window ``outer`` (x, y, w, h) contains the window ``inner``."""
    ox, oy, ow, oh = outer
    ix, iy, iw, ih = inner
    return ox <= ix and oy <= iy and ix + iw <= ox + ow and iy + ih <= oy + oh


def detection_windows(entry: C.SceneEntry) -> list[tuple]:
    """The windows :func:`detection_settings` tries, cheapest first: the catalogue's CI window,
    then the squares of :data:`CROP_LADDER` centred on it that contain it, then the whole frame.
    Every one contains the CI window because that window is placed on what a scene is about (a
    metal cover, a pictorial zone): a smaller window centred in it can miss every yarn a local
    defect changes, however much power it has for a colour shift."""
    W, H = entry.resolution
    ci = tuple(entry.check.crop or (0, 0, W, H))
    out = [ci]
    for size in CROP_LADDER:
        c = validation_crop(entry, size)
        if contains(c, ci) and c not in out:
            out.append(c)
    return out


def passes_for(spp: int) -> int:
    return min(spp, MAX_PASSES)


def _chi2_cdf(x: float, nu: float) -> float:
    """P[chi2_nu <= x]: the regularised lower incomplete gamma P(nu/2, x/2) by its series."""
    a, h = nu / 2.0, x / 2.0
    if h <= 0:
        return 0.0
    term = total = 1.0 / a
    n = 0
    while term > 1e-17 * total and n < 10000:
        n += 1
        term *= h / (a + n)
        total += term
    return min(1.0, math.exp(a * math.log(h) - h - math.lgamma(a)) * total)


def _chi2_pdf(x: np.ndarray, nu: float) -> np.ndarray:
    return np.exp((nu / 2 - 1) * np.log(x) - x / 2 - (nu / 2) * math.log(2.0) - math.lgamma(nu / 2))


def robust_inflation(passes: int, reference_dof=None, own_scale: float = 1.0) -> float:
    """k = E[max(A, s B)]: the robust mode's candidate variance, max(scaled reference variance, own
    pass variance), in units of the true variance. B = chi2_nu / nu, nu = passes - 1, is the own
    estimate, s = ``own_scale`` what a defect does to it (a gain g scales it by g^2); A = chi2_m / m,
    m = ``reference_dof``, the reference's (1 when it is taken as exact, ``reference_dof`` None).
    E[max(a, s B)] = a P[chi2_nu <= a nu / s] + s P[chi2_{nu+2} > a nu / s], averaged over A by
    quadrature. 1 for one pass (no own variance)."""
    nu = passes - 1
    if nu < 1:
        return 1.0

    def e_max(a: float) -> float:
        t = a * nu / own_scale
        return a * _chi2_cdf(t, nu) + own_scale * (1.0 - _chi2_cdf(t, nu + 2))

    if not reference_dof or not math.isfinite(float(reference_dof)):
        return e_max(1.0)
    m = float(reference_dof)
    x = np.linspace(max(1e-6, m - 12 * math.sqrt(2 * m)), m + 12 * math.sqrt(2 * m), 801)
    w = _chi2_pdf(x, m)
    vals = np.array([e_max(xi / m) for xi in x])
    return float(np.sum(w * vals) / np.sum(w))


def t_critical(level: float, dof) -> np.ndarray:
    """|t| whose two-sided p-value is ``level`` for Student's t with ``dof`` (inf = normal)."""
    dof = np.asarray(dof, np.float64)
    lo, hi = np.zeros(dof.shape), np.full(dof.shape, 1e4)
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        big = student_t_two_sided_p(mid, dof) > level
        lo, hi = np.where(big, mid, lo), np.where(big, hi, mid)
    return 0.5 * (lo + hi)


def colour_shift_power(ref_layers, ref_meta, crop, spp: int, passes: int, *, alpha=0.01,
                       scales=DEFAULT_SCALES, shift=COLOUR_SHIFT, channel=0) -> dict:
    """Expected |z| of a relative ``shift`` of one channel in an honest ``spp``-sample candidate of
    the window ``crop`` (x, y, w, h), per Z-test scale, from the reference's mean and variance of
    the mean (the same variance, dof cap and floors the oracle uses; see the module docstring).
    Returns per scale the best block's expected |z|, its critical value and their difference, and
    the best scale's ``margin``."""
    x, y, w, h = crop
    r = np.asarray(ref_layers["rgb"], np.float64)[y:y + h, x:x + w, channel:channel + 1]
    v = np.asarray(ref_layers["variance"], np.float64)[y:y + h, x:x + w, channel:channel + 1]
    spp_r = float(ref_meta["spp"])
    dof_r = ref_meta.get("variance_dof")
    k = robust_inflation(passes, dof_r, (1.0 + shift) ** 2)
    vt = v * (1.0 + k * spp_r / spp)
    used = [int(s) for s in scales if s == 0 or (s <= h and s <= w)]
    # (the oracle's family: these scales and, with independent pixels, its gradient test)
    a_scale = sidak_alpha(alpha, family_size(used, independent_pixels(scales) and min(w, h) >= 3))
    out = []
    for b in used:
        rm, vm, nu = pool(r, vt, dof_r, b)
        n = w * h if b == 0 else b * b
        cap = max(n * spp - 1.0, 1.0)
        nu = np.full(rm.shape, cap) if nu is None else np.maximum(np.minimum(nu, cap), 1.0)
        var = vm + (DEFAULT_REL_TOL * rm) ** 2 + DEFAULT_ABS_VAR_FLOOR / n
        z = shift * np.abs(rm) / np.sqrt(var)
        n_tests = rm.size * 3                          # the oracle tests every channel
        crit = t_critical(sidak_alpha(a_scale, n_tests), nu)
        i = int(np.argmax(z - crit))
        out.append({"label": "image" if b == 0 else f"{b}x{b}", "z": float(z.flat[i]),
                    "crit": float(crit.flat[i]), "margin": float((z - crit).flat[i])})
    best = max(out, key=lambda s: s["margin"])
    return {"spp": spp, "passes": passes, "crop": list(crop), "inflation": k, "scales": out,
            "best_scale": best["label"], "z": best["z"], "crit": best["crit"], "margin": best["margin"],
            "image_z": next((s["z"] for s in out if s["label"] == "image"), None)}


def detection_settings(entry: C.SceneEntry, ref_layers, ref_meta, *, alpha=0.01) -> dict:
    """The cheapest (fewest samples) crop x spp, from :func:`detection_windows` x {16, reference spp},
    whose expected 5 % colour-shift |z| clears its critical value by :data:`POWER_MARGIN`; if none
    does, the most powerful one, marked ``reached: False``."""
    spps = sorted({DETECT_SPP, int(ref_meta["spp"])})
    options = []
    for crop in detection_windows(entry):
        for s in spps:
            options.append((crop[2] * crop[3] * s, crop, s))
    seen, tried = set(), []
    for samples, crop, s in sorted(options, key=lambda o: (o[0], o[2])):
        if (crop, s) in seen:
            continue
        seen.add((crop, s))
        p = colour_shift_power(ref_layers, ref_meta, crop, s, passes_for(s), alpha=alpha)
        tried.append(p)
        if p["margin"] >= POWER_MARGIN:
            return {"crop": tuple(crop), "spp": s, "passes": passes_for(s), "power": p, "reached": True,
                    "tried": tried}
    p = max(tried, key=lambda q: q["margin"])
    return {"crop": tuple(p["crop"]), "spp": p["spp"], "passes": p["passes"], "power": p, "reached": False,
            "tried": tried}


def reference_ready(entry, ref_dir=C.DEFAULT_OUT) -> bool:
    """Whether ``entry``'s reference exists with the catalogue's settings and scene file."""
    try:
        _, meta = C.read_reference(entry, ref_dir)
    except Exception:  # noqa: BLE001 -- missing or being written
        return False
    return (meta.get("spp") == entry.spp and meta.get("seed") == entry.seed
            and meta.get("scene_sha256") == entry.scene_sha256())


def code_version() -> str:
    """The git commit of the working tree the study runs on (+dirty when it has changes)."""
    root = Path(__file__).resolve().parents[3]
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "--short=10", "HEAD"], capture_output=True,
                              text=True, timeout=30).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=30).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return (head or "unknown") + ("+dirty" if dirty else "")


def _defect_row(name, r, power=None) -> dict:
    worst = max(r["ztest"]["scales"], key=lambda s: s["max_abs_z"])
    image = next((s for s in r["ztest"]["scales"] if s["label"] == "image"), None)
    aov = (r["aov"] or {}).get("metrics", {})
    return {"defect": name, "scene": r["scene"], "applicable": True, "flagged": r["flagged"],
            "flagged_by": r["flagged_by"], "max_abs_z": worst["max_abs_z"], "max_abs_z_scale": worst["label"],
            "image_z": None if image is None else image["max_abs_z"], "predicted": power,
            "ztest_passed": r["ztest"]["passed"],
            "coverage_iou": (aov.get("coverage") or {}).get("iou"),
            "yarn_index_agreement": aov.get("yarn_index_agreement"),
            "normal_p95_deg": (aov.get("normal_angle_deg") or {}).get("p95"),
            "seconds": r["seconds"], "spp": r["spp"], "crop": list(r["crop"])}


def full_frame_check(defect, entry, layers, ref_dir=C.DEFAULT_OUT, *, seed, spp, passes, alpha=0.01) -> dict:
    """``defect`` checked on the whole frame of the reference ``layers`` (a window of the frame's
    size), at the given spp, passes and seed."""
    height, width = np.asarray(layers["rgb"]).shape[:2]
    return RG.defect_check(defect, entry, ref_dir, crop=(0, 0, width, height), seed=seed, spp=spp, passes=passes,
                           alpha=alpha)


def independent_references(entry, cand, layers, meta, count: int, *, alpha=0.01, log=None):
    """``count`` references of the window ``cand.crop``: the committed one and ``count - 1``
    independent renders of the window (the catalogue's spp and passes, seeds
    :data:`REFERENCE_SEED_STRIDE` apart), each as full-frame layers (the committed one's with the
    window replaced, so that every reference is judged alike). Returns the list of (layers,
    metadata) and, per independent reference, its agreement with the committed one: the oracle's
    decision on the two (each with its own pass variance) and the largest relative difference of
    their channel means over the window."""
    from ...imageio import Layers
    x, y, w, h = cand.crop
    refs, spread = [(layers, meta)], []
    old_mean = np.asarray(layers["rgb"], np.float64)[y:y + h, x:x + w, :3].reshape(-1, 3).mean(0)
    for k in range(1, count):
        seed = entry.seed + REFERENCE_SEED_STRIDE * k
        t0 = time.perf_counter()
        res = cand.render_reference(seed)
        new = Layers({n: np.array(v, copy=True) for n, v in layers.items()}, metadata=dict(layers.metadata))
        new["rgb"][y:y + h, x:x + w, :3] = res.rgb[..., :3]
        new["variance"][y:y + h, x:x + w, :3] = res.variance[..., :3]
        refs.append((new, meta))
        r = RG.check_images(res.rgb, layers, meta, cand_spp=entry.spp, crop=cand.crop, cand_variance=res.variance,
                            cand_dof=entry.passes - 1, mode="robust", alpha=alpha)
        new_mean = np.asarray(res.rgb, np.float64)[..., :3].reshape(-1, 3).mean(0)
        spread.append({"seed": seed, "passed": r["passed"], "max_abs_z": r["ztest"]["max_abs_z"],
                       "mean_rel_diff": float(np.max(np.abs(new_mean / np.maximum(old_mean, 1e-12) - 1.0))),
                       "seconds": time.perf_counter() - t0})
        if log:
            log(f"  {entry.name}: independent reference {k} (seed {seed}, {entry.spp} spp in {entry.passes} passes) "
                f"{'agrees with' if r['passed'] else 'DIFFERS from'} the committed one: max|z| "
                f"{spread[-1]['max_abs_z']:.2f}, channel means within {100 * spread[-1]['mean_rel_diff']:.2f} %, "
                f"{spread[-1]['seconds']:.0f} s")
    return refs, spread


def study_scene(entry, index: int, *, trials=50, alpha=0.01, names=None, ref_dir=C.DEFAULT_OUT,
                log=None, references: int = REFERENCES) -> dict:
    """Settings, false alarms and planted defects of one scene (see the module docstring).
    ``index``: the scene's catalogue position, which fixes its seeds."""
    layers, meta = C.read_reference(entry, ref_dir)
    st = detection_settings(entry, layers, meta, alpha=alpha)
    crop, dspp, dpasses = st["crop"], st["spp"], st["passes"]
    if log:
        p = st["power"]
        log(f"  {entry.name}: crop {list(crop)} at {dspp} spp in {dpasses} passes: 5 % shift expected |z| "
            f"{p['z']:.1f} ({p['best_scale']}) vs critical {p['crit']:.1f}"
            + ("" if st["reached"] else f" -- below the {POWER_MARGIN} margin at every setting tried"))
    spps = list(FA_SPPS) + ([int(meta["spp"])] if int(meta["spp"]) not in FA_SPPS else [])
    last_seed = SEED0 + SEED_STRIDE * index + trials - 1
    if last_seed >= C.REFERENCE_SEED_MIN or trials > SEED_STRIDE:
        # refused before anything is rendered
        raise ValueError(f"seed {last_seed} would reach the reference seeds or another scene's: use fewer trials")
    t0 = time.perf_counter()
    cand = RG.Candidate(entry, crop)
    load_s = time.perf_counter() - t0
    refs, spread = independent_references(entry, cand, layers, meta, references, alpha=alpha, log=log)
    fails, zmax, by, per_spp, secs = 0, [], {}, {}, []
    per_ref = [[0, 0, []] for _ in refs]          # failures, trials, max |z| per reference
    for t in range(trials):
        spp = spps[t % len(spps)]
        seed = SEED0 + SEED_STRIDE * index + t
        ts = time.perf_counter()
        which = t % len(refs)
        r = RG.honest_check(entry, ref_dir, seed=seed, spp=spp, passes=passes_for(spp), alpha=alpha,
                            candidate=cand, reference=refs[which])
        secs.append(time.perf_counter() - ts)
        bad = not r["passed"]
        fails += bad
        per_ref[which][0] += bad
        per_ref[which][1] += 1
        per_ref[which][2].append(r["ztest"]["max_abs_z"])
        ps = per_spp.setdefault(str(spp), [0, 0])
        ps[0] += bad
        ps[1] += 1
        for why in RG.flagged_by(r):
            by[why] = by.get(why, 0) + 1
        zmax.append(r["ztest"]["max_abs_z"])
    fa = {"scene": entry.name, "crop": list(crop), "spps": spps, "trials": trials, "failures": fails,
          "per_spp": per_spp, "flagged_by": by, "max_abs_z_median": float(np.median(zmax)),
          "max_abs_z_max": float(np.max(zmax)), "allowed": binomial_upper(trials, alpha),
          "references": len(refs), "reference_spread": spread,
          "per_reference": [{"failures": f, "trials": n, "max_abs_z_median": float(np.median(z)) if z else None}
                            for f, n, z in per_ref],
          "load_seconds": load_s, "first_trial_seconds": secs[0],
          "trial_seconds_median": float(np.median(secs[1:] if len(secs) > 1 else secs)),
          "seconds": time.perf_counter() - t0}
    if log:
        log(f"  {entry.name:22s} {fails}/{trials} false alarms (allowed {fa['allowed']}) "
            f"max|z| median {fa['max_abs_z_median']:.2f} max {fa['max_abs_z_max']:.2f}; first trial "
            f"{secs[0]:.1f} s, then {fa['trial_seconds_median']:.2f} s median {by if by else ''}")
    rows = []
    order = sorted(names or list(RG.DEFECTS), key=lambda n: RG.DEFECTS[n].kind != "image")
    for name in order:
        d = RG.DEFECTS[name]
        if not RG.applicable(d, entry):
            rows.append({"defect": name, "scene": entry.name, "applicable": False})
            continue
        r = RG.defect_check(d, entry, ref_dir, seed=DEFECT_SEED + SEED_STRIDE * index, spp=dspp, passes=dpasses,
                            alpha=alpha, crop=crop, candidate=cand)
        rows.append(_defect_row(name, r, st["power"] if name == "colour_shift_5pct" else None))
        if log:
            row = rows[-1]
            log(f"  {name:18s} {entry.name:22s} {'flagged' if r['flagged'] else 'MISSED '} by "
                f"{', '.join(r['flagged_by']) or '-'}; max|z| {row['max_abs_z']:.1f} ({row['max_abs_z_scale']}) "
                f"{r['seconds']:.0f} s")
        if not by_image(r):
            # the image missed it in the window: a port's image is judged at its full frame too
            rf = full_frame_check(d, entry, layers, ref_dir, seed=DEFECT_SEED + SEED_STRIDE * index, spp=dspp,
                                  passes=dpasses, alpha=alpha)
            rows[-1]["full_frame"] = _defect_row(name, rf)
            if log:
                log(f"  {name:18s} {entry.name:22s} full frame {rf['crop']}: "
                    f"{'flagged by the image' if by_image(rf) else 'not by the image'} "
                    f"({', '.join(rf['flagged_by']) or '-'}); max|z| {rows[-1]['full_frame']['max_abs_z']:.1f} "
                    f"{rf['seconds']:.0f} s")
    settings = {k: st[k] for k in ("crop", "spp", "passes", "reached")} | {"power": st["power"],
                                                                            "reference_spp": int(meta["spp"])}
    return {"scene": entry.name, "settings": settings, "false_alarms": fa, "defects": rows,
            "commit": code_version(), "seconds": time.perf_counter() - t0}


def summarise(results: list[dict], alpha: float) -> dict:
    fa = [r["false_alarms"] for r in results]
    k = sum(r["failures"] for r in fa)
    n = sum(r["trials"] for r in fa)
    lo, hi = binomial_interval(k, n)
    app = [d for r in results for d in r["defects"] if d["applicable"]]
    return {"alpha": alpha, "failures": k, "trials": n, "rate": k / n if n else 0.0, "ci95": [lo, hi],
            "allowed": binomial_upper(n, alpha), "fa_passed": k <= binomial_upper(n, alpha),
            "scenes_over_allowance": [r["scene"] for r in fa if r["failures"] > r["allowed"]],
            "applicable": len(app), "flagged": sum(d["flagged"] for d in app),
            "missed": [(d["defect"], d["scene"]) for d in app if not d["flagged"]],
            "by_image": sum(by_image(d) for d in app),
            "aov_only": [(d["defect"], d["scene"]) for d in app if d["flagged"] and not by_image(d)],
            "by_image_full_frame": [(d["defect"], d["scene"]) for d in app
                                    if not by_image(d) and "full_frame" in d and by_image(d["full_frame"])],
            "not_by_image": [(d["defect"], d["scene"]) for d in app
                             if not by_image(d) and "full_frame" in d and not by_image(d["full_frame"])],
            # (a part written before the study retried on the full frame)
            "not_retried": [(d["defect"], d["scene"]) for d in app if not by_image(d) and "full_frame" not in d],
            "defects_passed": all(d["flagged"] for d in app),
            # every defect in the list is one a port can make, and a port need not deliver AOVs
            "image_passed": all(by_image(d) or ("full_frame" in d and by_image(d["full_frame"])) for d in app)}


def by_image(defect_result: dict) -> bool:
    """Whether the image's Z-test (some scale of it) flagged the defect, without the AOV checks:
    what a port that delivers no AOVs is judged by."""
    return any(check.startswith("ztest") for check in defect_result["flagged_by"])


def _fmt(v, f="{:.3f}"):
    return "–" if v is None else f.format(v)


def markdown(results: list[dict], skipped: list[dict], *, alpha: float, parts: list[dict]) -> str:
    """The report section from per-scene results (:func:`study_scene`) of one or more runs."""
    s = summarise(results, alpha)
    runs = "; ".join(f"`{p['command']}` (commit {p['commit']}, {p['seconds'] / 60:.1f} min)" for p in parts)
    out = [f"## {SECTION}", "",
           f"Written by {runs}, on {platform.machine()}, {time.strftime('%Y-%m-%d')}, a 2-core machine shared "
           "with other jobs (times include their load). The decision is the one `mitsuba-fabric compare` makes "
           "(see docs/oracle.md, \"Decision rule\"): multi-scale Z-test with the robust candidate variance, "
           "relMSE minus its noise part, non-finite values, AOV checks.", "",
           "### Settings: from a power estimate, before rendering", "",
           "The weakest planted defect is the 5 % red shift (`colour_shift_5pct`). Its expected |z| on a "
           "block of n pixels is 0.05 · Σr / sqrt(Σ v_r (1 + k · spp_ref / spp) + floor), from the committed "
           "reference's mean r and variance of the mean v_r (k = E[max(χ²_m/m, g² χ²_ν/ν)], m the reference's "
           "dof, ν = passes − 1, g = 1.05: the robust mode's max(scaled reference variance, own pass "
           "variance); a part run on older code used k = E[max(1, χ²_ν/ν)], and the last column re-derives "
           "its settings with this report's k), against the critical value of its "
           "scale (Šidák over scales and blocks, Student's t with the oracle's dof cap). Per scene the crop "
           "(the catalogue's CI window, then the squares of "
           f"{', '.join(str(c) for c in CROP_LADDER if c)} px centred on it that contain it, then the whole "
           f"frame: a window smaller than the CI window can miss the yarns a local defect changes) and spp "
           f"({DETECT_SPP}, then the reference's) are "
           f"the cheapest pair whose best block clears its critical value by {POWER_MARGIN} (detection "
           "probability ≥ 99.9 %), in min(spp, 8) passes as `mitsuba-fabric render` uses. The false-alarm "
           "trials use the same crop, at 4, 8, 16 spp and the reference's spp (the detection spp is one of "
           "them).", "",
           "| scene | reference spp | crop x,y,w,h | detection spp (passes) | expected abs z (best scale) | "
           "critical | margin | expected abs z, image scale | this report's model |",
           "|---|---:|---|---:|---:|---:|---:|---:|---|"]
    for r in results:
        st, p = r["settings"], r["settings"]["power"]
        now = r.get("settings_now")
        if now is None:
            same = "–"
        elif list(now["crop"]) == list(st["crop"]) and now["spp"] == st["spp"]:
            same = f"same settings (margin {now['margin']:.1f})"
        else:
            same = f"**would choose** {','.join(map(str, now['crop']))} at {now['spp']} spp"
        out.append(f"| {r['scene']} | {st['reference_spp']} | "
                   f"{','.join(map(str, st['crop']))} | {st['spp']} ({st['passes']}) | {p['z']:.1f} ({p['best_scale']}) | "
                   f"{p['crit']:.1f} | {p['margin']:.1f}{'' if st['reached'] else ' **below target**'} | "
                   f"{_fmt(p['image_z'], '{:.1f}')} | {same} |")
    out += ["", f"### False alarms (alpha = {alpha})", "",
            "Honest re-renders at fresh seeds; each scene is loaded and compiled once and re-rendered "
            "(every trial is an independent render). *Allowed* = the 95 % quantile of Binomial(trials, "
            "alpha). *Cost*: median seconds per trial after the first (render + comparison), and the first "
            "trial (the first render of the scene compiles its kernels: with independent references, "
            "theirs).", "",
            "| scene | crop x,y,w,h | spp cycled | trials | false alarms (per spp) | allowed | flagged by | "
            "median max abs z | largest max abs z | cost per trial [s] | first trial [s] |",
            "|---|---|---|---:|---|---:|---|---:|---:|---:|---:|"]
    for r in results:
        f = r["false_alarms"]
        per = ", ".join(f"{k}: {v[0]}/{v[1]}" for k, v in f["per_spp"].items())
        by = ", ".join(f"{k} {v}" for k, v in f["flagged_by"].items()) or "–"
        out.append(f"| {f['scene']} | {','.join(map(str, f['crop']))} | {', '.join(map(str, f['spps']))} | "
                   f"{f['trials']} | {f['failures']} ({per}) | {f['allowed']} | {by} | {f['max_abs_z_median']:.2f} | "
                   f"{f['max_abs_z_max']:.2f} | {f['trial_seconds_median']:.2f} | {f['first_trial_seconds']:.1f} |")
    for sk in skipped:
        out.append(f"| {sk['scene']} | not measured: {sk['skipped']} | | | | | | | | | |")
    out += ["", "### Independent references", "",
            "The trials of a scene cycle over its references: the committed one (0) and independent renders "
            "of the crop (1, 2, ...) at the catalogue's spp and passes, seeds "
            f"{REFERENCE_SEED_STRIDE} apart, so that the trials do not all share one reference's error. Per "
            "reference: false alarms / trials and the median max abs z of its trials; each independent "
            "reference judged against the committed one by the same decision (both with their pass "
            "variances), and the largest difference of their channel means over the crop.", "",
            "| scene | references | false alarms per reference | median max abs z per reference | "
            "independent vs committed: max abs z (decision) | channel means differ by at most | "
            "render of the independent references [s] |",
            "|---|---:|---|---|---|---:|---:|"]
    for r in results:
        f = r["false_alarms"]
        if "per_reference" not in f:
            out.append(f"| {f['scene']} | 1 | (measured before independent references: every trial against the "
                       "committed one) | | | | |")
            continue
        per = ", ".join(f"{k}: {p['failures']}/{p['trials']}" for k, p in enumerate(f["per_reference"]))
        med = ", ".join(f"{k}: {_fmt(p['max_abs_z_median'], '{:.2f}')}" for k, p in enumerate(f["per_reference"]))
        sp = f["reference_spread"]
        vs = ", ".join(f"{k + 1}: {x['max_abs_z']:.2f} ({'pass' if x['passed'] else '**FAIL**'})" for k, x in enumerate(sp))
        diff = f"{100 * max(x['mean_rel_diff'] for x in sp):.2f} %" if sp else "–"
        out.append(f"| {f['scene']} | {f['references']} | {per} | {med} | {vs or '–'} | {diff} | "
                   f"{sum(x['seconds'] for x in sp):.0f} |")
    out += ["", f"Total: **{s['failures']} / {s['trials']}** = {100 * s['rate']:.2f} % (95 % CI "
            f"{100 * s['ci95'][0]:.2f}–{100 * s['ci95'][1]:.2f} %); allowed at alpha {alpha}: {s['allowed']} → "
            f"**{'PASS' if s['fa_passed'] else 'FAIL'}**"
            + (f"; scenes over their own allowance: {', '.join(s['scenes_over_allowance'])}"
               if s["scenes_over_allowance"] else "; no scene over its own allowance") + ".", ""]
    out += ["### Planted defects (detection settings above, one seed)", "",
            "Every defect of `mitsuba_fabric.jobs.reference.regression.DEFECTS` on every reference scene it "
            "changes (n/a: the scene has nothing the defect acts on, e.g. no metallic cover to remove). "
            "*max abs z*: the largest |z| over the Z-test scales (and the scale); *image z*: the whole-crop "
            "scale's |z|, with the power estimate's expectation for the colour shift.", "",
            "| defect | scene | flagged | by | max abs z (scale) | image z (expected) | coverage IoU | "
            "yarn index agreement |",
            "|---|---|---|---|---:|---:|---:|---:|"]
    rows = [d for r in results for d in r["defects"]]
    order = {n: i for i, n in enumerate(sorted(RG.DEFECTS, key=lambda n: RG.DEFECTS[n].kind != "image"))}
    for d in sorted(rows, key=lambda d: order.get(d["defect"], 99)):
        if not d["applicable"]:
            out.append(f"| {d['defect']} | {d['scene']} | n/a | | | | | |")
            continue
        pred = d.get("predicted")
        iz = _fmt(d.get("image_z"), "{:.1f}") + (f" ({pred['image_z']:.1f})" if pred and pred.get("image_z") else "")
        full = d.get("full_frame")
        by = (", ".join(d["flagged_by"]) or "–") + (
            f"; full frame: {', '.join(full['flagged_by']) or '–'} (max abs z {full['max_abs_z']:.1f}, "
            f"{full['max_abs_z_scale']})" if full else "")
        out.append(f"| {d['defect']} | {d['scene']} | {'yes' if d['flagged'] else '**NO**'} | "
                   f"{by} | {d['max_abs_z']:.1f} ({d['max_abs_z_scale']}) | {iz} | "
                   f"{_fmt(d['coverage_iou'], '{:.4f}')} | {_fmt(d['yarn_index_agreement'], '{:.4f}')} |")
    for sk in skipped:
        out.append(f"| (every defect) | {sk['scene']} | not measured: {sk['skipped']} | | | | | |")
    app = [d for d in rows if d["applicable"]]
    out += ["", f"Flagged: **{s['flagged']} / {s['applicable']}** applicable (defect, scene) pairs"
            + (f"; missed: {', '.join(f'{a} on {b}' for a, b in s['missed'])}" if s["missed"] else "")
            + f"; by the image alone (the Z-test, without the AOV checks): **{s['by_image']} / {s['applicable']}**"
            + (f"; by the AOV checks only: {', '.join(f'{a} on {b}' for a, b in s['aov_only'])}"
               if s["aov_only"] else "")
            + (f". Tried again at the full frame (same spp and seed), the image flags "
               f"{', '.join(f'{a} on {b}' for a, b in s['by_image_full_frame']) or 'none of them'}"
               if s["by_image_full_frame"] or s["not_by_image"] else "")
            + (f"; not by the image even there: {', '.join(f'{a} on {b}' for a, b in s['not_by_image'])}"
               if s["not_by_image"] else "")
            + (f"; not tried at the full frame (parts from code without that retry): "
               f"{', '.join(f'{a} on {b}' for a, b in s['not_retried'])}" if s["not_retried"] else "")
            + f". Detection by the image alone (in the window or on the full frame), required of every "
            f"defect since a port need not deliver AOVs: **{'PASS' if s['image_passed'] else 'FAIL'}**"
            + (f". Median cost {np.median([d['seconds'] for d in app]):.0f} s per pair (a scene defect "
               "loads and compiles its own scene)." if app else "."), ""]
    return "\n".join(out) + "\n"


def write_section(path, text: str, title: str = SECTION) -> None:
    """Replace the ``## title`` section of a markdown file (up to the next ``## ``) or append it."""
    path = Path(path)
    doc = path.read_text() if path.is_file() else "# Validation\n\n"
    lines = doc.splitlines(keepends=True)
    start = next((i for i, ln in enumerate(lines) if ln.strip() == f"## {title}"), None)
    if start is None:
        new = doc.rstrip("\n") + "\n\n" + text
    else:
        end = next((j for j in range(start + 1, len(lines)) if lines[j].startswith("## ")), len(lines))
        new = "".join(lines[:start]) + text + ("\n" if end < len(lines) else "") + "".join(lines[end:])
    tmp = path.with_suffix(path.suffix + ".part")
    tmp.write_text(new)
    tmp.replace(path)


def merge_parts(parts: list[dict], catalog_names: list[str]) -> tuple[list[dict], list[dict]]:
    """Per-scene results and skipped scenes of several runs, in catalogue order; a scene measured
    by two runs is an error (which one would the report show?)."""
    results, skipped, seen = [], [], {}
    for p in parts:
        for r in p["results"]:
            if r["scene"] in seen:
                raise ValueError(f"scene '{r['scene']}' is in two parts ({seen[r['scene']]} and {p['command']})")
            seen[r["scene"]] = p["command"]
            results.append(r)
        skipped += p.get("skipped", [])
    skipped = [s for s in skipped if s["scene"] not in seen]
    listed = seen.keys() | {s["scene"] for s in skipped}
    skipped += [{"scene": n, "skipped": "in none of the merged parts"} for n in catalog_names if n not in listed]
    rank = {n: i for i, n in enumerate(catalog_names)}
    results.sort(key=lambda r: rank.get(r["scene"], len(rank)))
    return results, skipped


def recheck_settings(results, entries_by_name, ref_dir, alpha) -> None:
    """Re-derive each scene's settings with this module's power estimate (parts may come from
    older code) and store them as ``settings_now``: the report says where they would differ."""
    for r in results:
        e = entries_by_name.get(r["scene"])
        try:
            layers, meta = C.read_reference(e, ref_dir)
        except Exception:  # noqa: BLE001 -- no reference here: nothing to compare with
            continue
        st = detection_settings(e, layers, meta, alpha=alpha)
        r["settings_now"] = {"crop": list(st["crop"]), "spp": st["spp"], "margin": st["power"]["margin"]}


# --------------------------------------------------------------------------------------------
# CLI: ``mitsuba-fabric regression --validation-report FILE.md``
# --------------------------------------------------------------------------------------------
def add_options(p) -> None:
    """Add --validation-report / --merge-json / --time-budget to the ``regression`` sub-command."""
    from ..arguments import float_in, int_in
    p.add_argument("--validation-report", metavar="FILE.md",
                   help="per scene: choose crop and spp from a power estimate, measure the oracle's false-alarm "
                        "rate (--false-alarm trials, default 50, at 4/8/16 spp and the reference's) and every "
                        f"planted defect, and write the section '{SECTION}' of FILE.md (scenes in --only order)")
    p.add_argument("--merge-json", action="extend", nargs="+", default=[], metavar="PART.json",
                   help="with --validation-report: render nothing, write the section from the --json files of "
                        "earlier runs (e.g. two processes split with --only)")
    p.add_argument("--references", type=int_in(1, 16, "a reference count"), default=REFERENCES, metavar="N",
                   help="with --validation-report: the false-alarm trials cycle over N references of the crop, the "
                        f"committed one and N - 1 independent renders of it (default {REFERENCES})")
    p.add_argument("--time-budget", type=float_in(0.0, 1e6, "minutes"), metavar="MINUTES",
                   help="with --validation-report: start no scene after this many minutes (the report lists "
                        "the scenes not measured)")
    p.set_defaults(func=cmd_regression_or_report)


def cmd_regression_or_report(args) -> int:
    import sys

    from ..arguments import writable_output
    if not args.validation_report:
        if args.merge_json:
            print("error: --merge-json needs --validation-report FILE.md", file=sys.stderr)
            return 2
        return RG.cmd_regression(args)
    why = writable_output(args.validation_report, "--validation-report") or \
        (args.json and writable_output(args.json, "--json"))
    if why:
        print(f"error: {why}", file=sys.stderr)
        return 2
    names = [e.name for e in C.load_catalog(args.catalog)]
    if args.merge_json:
        parts = []
        for f in args.merge_json:
            try:
                parts.append(json.loads(Path(f).read_text()))
                parts[-1]["results"]
            except (OSError, ValueError, KeyError, TypeError) as e:
                print(f"error: --merge-json {f}: not a validation-report part ({type(e).__name__}: {e})",
                      file=sys.stderr)
                return 2
        try:
            results, skipped = merge_parts(parts, names)
        except ValueError as e:
            print(f"error: --merge-json: {e}", file=sys.stderr)
            return 2
        alpha = parts[0]["alpha"]
        recheck_settings(results, {e.name: e for e in C.load_catalog(args.catalog)}, args.refs, alpha)
        write_section(args.validation_report, markdown(results, skipped, alpha=alpha, parts=parts))
        s = summarise(results, alpha)
        print(f"wrote {args.validation_report}: {s['failures']}/{s['trials']} false alarms (allowed {s['allowed']}), "
              f"flagged {s['flagged']}/{s['applicable']}, {len(skipped)} scenes not measured")
        return 0 if s["fa_passed"] and s["defects_passed"] and s["image_passed"] and not skipped else 1
    try:
        entries = C.select(C.load_catalog(args.catalog), args.only)
    except Exception as e:  # noqa: BLE001 -- FabricError: unknown scene names
        print(f"error: {e}", file=sys.stderr)
        return 2
    return _validation_report(args, entries, names)


def _validation_report(args, entries, names) -> int:
    import mitsuba_fabric as mf
    mf.set_variant(args.variant or mf.default_variant())
    log = lambda s: print(s, flush=True)  # noqa: E731
    t0 = time.perf_counter()
    trials = args.false_alarm or 50
    budget = getattr(args, "time_budget", None)
    deadline = time.time() + 60 * budget if budget else None
    defects = None
    if args.defects not in (None, "default", "all"):
        defects = [n.strip() for n in args.defects.split(",") if n.strip()]
    results, skipped = [], []
    commit = code_version()
    only = f" --only {','.join(e.name for e in entries)}" if len(entries) < len(names) else ""
    cmd = (f"mitsuba-fabric regression --validation-report {args.validation_report} --false-alarm {trials}"
           f" --references {args.references}{only}"
           + (f" --time-budget {budget:g}" if budget else ""))
    log(f"oracle validation, commit {commit}: {trials} honest re-renders per scene, alpha {args.alpha}")
    for i, e in enumerate(entries):
        if deadline is not None and time.time() > deadline:
            skipped.append({"scene": e.name, "skipped": "time budget spent"})
            continue
        results.append(study_scene(e, names.index(e.name), trials=trials, alpha=args.alpha, names=defects,
                                   ref_dir=args.refs, log=log, references=args.references))
        if args.json and i + 1 < len(entries):
            # after every scene: a part stopped early still leaves the scenes it finished
            left = [{"scene": x.name, "skipped": "run stopped before this scene"} for x in entries[i + 1:]]
            RG._write_json(args.json, {"command": cmd, "commit": commit, "alpha": args.alpha,
                                       "seconds": time.perf_counter() - t0, "results": results,
                                       "skipped": skipped + left})
    part = {"command": cmd, "commit": commit, "alpha": args.alpha, "seconds": time.perf_counter() - t0,
            "results": results, "skipped": skipped}
    write_section(args.validation_report, markdown(results, skipped, alpha=args.alpha, parts=[part]))
    if args.json:
        RG._write_json(args.json, part)
    s = summarise(results, args.alpha)
    log(f"total {s['failures']}/{s['trials']} false alarms (allowed {s['allowed']}); flagged "
        f"{s['flagged']}/{s['applicable']}; wrote {args.validation_report}")
    return 0 if s["fa_passed"] and s["defects_passed"] and s["image_passed"] and not skipped else 1
