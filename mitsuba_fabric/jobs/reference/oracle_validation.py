"""How often the oracle (``mitsuba-fabric compare``'s decision, :func:`.regression.check_images`)
fails honest renders, and whether it flags every planted defect on every reference scene.

* **False alarms**: per reference scene, ``trials`` honest re-renders of a small crop at fresh
  seeds, cycling through low sample counts (default 4, 8, 16 spp, one spp per pass so the compiled
  kernel is reused); each is compared with the committed reference exactly as ``compare`` compares
  two files. An honest renderer fails with probability <= alpha per comparison, so the count of
  failures over n trials is at most Binomial(n, alpha); the study passes when the total count does
  not exceed that distribution's 95 % quantile (:func:`binomial_upper`).
* **Planted defects** (:data:`.regression.DEFECTS`): every defect on every scene it can change,
  at one seed, with the check that flagged it and its value (largest |z| of the Z-test scales,
  AOV metrics).

``mitsuba-fabric regression --validation-report docs/validation.md`` runs both and writes the
section "Oracle: false alarms and planted defects" of that file.
"""
from __future__ import annotations

import math
import platform
import time
from pathlib import Path

import numpy as np

from . import catalog as C
from . import regression as RG
from ...oracle.multiscale import binomial_interval

SECTION = "Oracle: false alarms and planted defects"
FA_SPPS = (4, 8, 16)
CROP_SIZE = 32
DEFECT_SPP = 8
#: Passes per candidate: 2 is the fewest that give the candidate's own variance (robust mode); each
#: pass is one kernel launch, whose fixed cost dominates on a small crop.
PASSES = 2


def binomial_upper(n: int, p: float, q: float = 0.95) -> int:
    """Smallest k with P[Binomial(n, p) <= k] >= q: the most failures an honest oracle of level p
    shows in n trials, at confidence q."""
    acc = 0.0
    for k in range(n + 1):
        acc += math.comb(n, k) * p ** k * (1 - p) ** (n - k)
        if acc >= q:
            return k
    return n


def validation_crop(entry: C.SceneEntry, size: int = CROP_SIZE):
    """A size x size window centred on the catalogue's CI crop (fabric), inside the frame."""
    W, H = entry.resolution
    x, y, w, h = entry.check.crop or (0, 0, W, H)
    s = min(size, W, H)
    x0 = min(max(x + w // 2 - s // 2, 0), W - s)
    y0 = min(max(y + h // 2 - s // 2, 0), H - s)
    return (x0, y0, s, s)


def reference_ready(entry, ref_dir=C.DEFAULT_OUT) -> bool:
    """Whether ``entry``'s reference exists with the catalogue's settings and scene file."""
    try:
        _, meta = C.read_reference(entry, ref_dir)
    except Exception:  # noqa: BLE001 -- missing or being written
        return False
    return (meta.get("spp") == entry.spp and meta.get("seed") == entry.seed
            and meta.get("scene_sha256") == entry.scene_sha256())


def _wait(entry, ref_dir, deadline, log):
    """Wait (for a reference being rendered in another process) until it is ready or the deadline."""
    said = False
    while not reference_ready(entry, ref_dir):
        if deadline is not None and time.time() > deadline:
            return False
        if log and not said:
            log(f"  {entry.name}: waiting for its reference ...")
            said = True
        time.sleep(10)
    return True


def false_alarms(entries, *, trials=50, spps=FA_SPPS, passes=PASSES, crop_size=CROP_SIZE, seed0=100,
                 alpha=0.01, ref_dir=C.DEFAULT_OUT, log=None, candidates=None, deadline=None) -> dict:
    """``deadline`` (a ``time.time()`` value): scenes not started by then are listed as skipped."""
    rows = []
    for i, e in enumerate(entries):
        if not _wait(e, ref_dir, deadline, log) or (deadline is not None and time.time() > deadline):
            rows.append({"scene": e.name, "skipped": "time budget spent"})
            continue
        crop = validation_crop(e, crop_size)
        t0 = time.perf_counter()
        cand = RG.Candidate(e, crop)
        if candidates is not None:
            candidates[e.name] = cand
        fails, zmax, by, per_spp = 0, [], {}, {}
        for t in range(trials):
            spp = spps[t % len(spps)]
            seed = seed0 + 500 * i + t           # fresh seeds per scene, below REFERENCE_SEED_MIN
            if seed >= C.REFERENCE_SEED_MIN:
                raise ValueError(f"seed {seed} would reach the reference seeds: use fewer scenes or trials")
            r = RG.honest_check(e, ref_dir, seed=seed, spp=spp, passes=min(passes, spp), alpha=alpha,
                                candidate=cand)
            bad = not r["passed"]
            fails += bad
            ps = per_spp.setdefault(spp, [0, 0])
            ps[0] += bad
            ps[1] += 1
            for why in RG.flagged_by(r):
                by[why] = by.get(why, 0) + 1
            zmax.append(r["ztest"]["max_abs_z"])
        row = {"scene": e.name, "crop": list(crop), "spps": list(spps), "trials": trials, "failures": fails,
               "per_spp": {str(k): v for k, v in per_spp.items()}, "flagged_by": by,
               "max_abs_z_median": float(np.median(zmax)), "max_abs_z_max": float(np.max(zmax)),
               "allowed": binomial_upper(trials, alpha), "seconds": time.perf_counter() - t0}
        rows.append(row)
        if log:
            log(f"  {e.name:22s} {fails}/{trials} false alarms (allowed {row['allowed']}) "
                f"max|z| median {row['max_abs_z_median']:.2f} max {row['max_abs_z_max']:.2f} "
                f"{row['seconds']:.0f} s {by if by else ''}")
    done = [r for r in rows if "skipped" not in r]
    k = sum(r["failures"] for r in done)
    n = sum(r["trials"] for r in done)
    lo, hi = binomial_interval(k, n)
    allowed = binomial_upper(n, alpha)
    return {"alpha": alpha, "failures": k, "trials": n, "rate": k / n if n else 0.0, "ci95": [lo, hi],
            "allowed": allowed, "passed": k <= allowed, "scenes": rows}


def defects(entries, *, names=None, spp=DEFECT_SPP, passes=PASSES, crop_size=CROP_SIZE, seed=7, alpha=0.01,
            ref_dir=C.DEFAULT_OUT, log=None, candidates=None, deadline=None) -> dict:
    rows = []
    # image defects first (they reuse the honest renders), then the scene defects
    order = sorted(names or list(RG.DEFECTS), key=lambda n: RG.DEFECTS[n].kind != "image")
    for name in order:
        d = RG.DEFECTS[name]
        for e in entries:
            if (deadline is not None and time.time() > deadline) or not _wait(e, ref_dir, deadline, log):
                rows.append({"defect": name, "scene": e.name, "applicable": RG.applicable(d, e),
                             "skipped": "time budget spent"})
                continue
            if not RG.applicable(d, e):
                rows.append({"defect": name, "scene": e.name, "applicable": False})
                if log:
                    log(f"  {name:18s} {e.name:22s} n/a (the defect does not change this scene)")
                continue
            crop = validation_crop(e, crop_size)
            cand = (candidates or {}).get(e.name)
            r = RG.defect_check(d, e, ref_dir, seed=seed, spp=spp, passes=min(passes, spp), alpha=alpha,
                                crop=crop, candidate=cand if cand is not None and cand.crop == crop else None)
            worst = max(r["ztest"]["scales"], key=lambda s: s["max_abs_z"])
            aov = (r["aov"] or {}).get("metrics", {})
            row = {"defect": name, "scene": e.name, "applicable": True, "flagged": r["flagged"],
                   "flagged_by": r["flagged_by"], "max_abs_z": worst["max_abs_z"], "max_abs_z_scale": worst["label"],
                   "ztest_passed": r["ztest"]["passed"],
                   "coverage_iou": (aov.get("coverage") or {}).get("iou"),
                   "yarn_index_agreement": aov.get("yarn_index_agreement"),
                   "normal_p95_deg": (aov.get("normal_angle_deg") or {}).get("p95"),
                   "seconds": r["seconds"], "spp": spp, "crop": list(crop)}
            rows.append(row)
            if log:
                log(f"  {name:18s} {e.name:22s} {'flagged' if r['flagged'] else 'MISSED '} by "
                    f"{', '.join(r['flagged_by']) or '-'}; max|z| {worst['max_abs_z']:.1f} ({worst['label']}) "
                    f"{r['seconds']:.0f} s")
    app = [r for r in rows if r["applicable"] and "skipped" not in r]
    skipped = [r for r in rows if r["applicable"] and "skipped" in r]
    return {"rows": rows, "applicable": len(app), "flagged": sum(r["flagged"] for r in app),
            "skipped": len(skipped), "passed": all(r["flagged"] for r in app),
            "seconds_per_check": float(np.mean([r["seconds"] for r in app])) if app else None}


def _fmt(v, f="{:.3f}"):
    return "–" if v is None else f.format(v)


def markdown(fa: dict | None, df: dict | None, *, command: str, seconds: float) -> str:
    out = [f"## {SECTION}", "",
           "Written by `" + command + "` "
           f"({platform.machine()}, {time.strftime('%Y-%m-%d')}, {seconds / 60:.1f} min on a shared 2-core "
           "machine). The decision is the one `mitsuba-fabric compare` makes (see docs/oracle.md, "
           "\"Decision rule\"): multi-scale Z-test with the robust candidate variance, relMSE minus its "
           "noise part, non-finite values, AOV checks.", ""]
    if fa:
        out += [f"### False alarms (alpha = {fa['alpha']})", "",
                f"Honest re-renders of a {CROP_SIZE} x {CROP_SIZE} crop at fresh seeds, cycling "
                f"{', '.join(map(str, FA_SPPS))} spp in {PASSES} passes. *Allowed* = the 95 % "
                "quantile of Binomial(trials, alpha): more failures than that would mean the oracle's "
                "false-alarm rate exceeds alpha.", "",
                "| scene | crop x,y,w,h | trials | false alarms | allowed | flagged by | median max abs z | largest max abs z |",
                "|---|---|---:|---:|---:|---|---:|---:|"]
        for r in fa["scenes"]:
            if "skipped" in r:
                out.append(f"| {r['scene']} | not measured: {r['skipped']} | | | | | | |")
                continue
            by = ", ".join(f"{k} {v}" for k, v in r["flagged_by"].items()) or "–"
            out.append(f"| {r['scene']} | {','.join(map(str, r['crop']))} | {r['trials']} | {r['failures']} | "
                       f"{r['allowed']} | {by} | {r['max_abs_z_median']:.2f} | {r['max_abs_z_max']:.2f} |")
        done = [r for r in fa["scenes"] if "skipped" not in r]
        if len(done) < len(fa["scenes"]) and done:
            per = sum(r["seconds"] for r in done) / sum(r["trials"] for r in done)
            out += ["", f"Scenes not measured: the time budget of this run was spent; the measured cost is "
                    f"{per:.1f} s per trial (load and compilation included) on this shared machine."]
        out += ["", f"Total: **{fa['failures']} / {fa['trials']}** = {100 * fa['rate']:.2f} % "
                f"(95 % CI {100 * fa['ci95'][0]:.2f}–{100 * fa['ci95'][1]:.2f} %); allowed at alpha "
                f"{fa['alpha']}: {fa['allowed']} → **{'PASS' if fa['passed'] else 'FAIL'}**.", ""]
    if df:
        out += [f"### Planted defects ({DEFECT_SPP} spp in {PASSES} passes, {CROP_SIZE} x {CROP_SIZE} crop, one seed)", "",
                "Every defect of `mitsuba_fabric.jobs.reference.regression.DEFECTS` on every reference scene it "
                "changes (n/a: the scene has nothing the defect acts on, e.g. no metallic cover to remove). "
                "*max abs z*: the largest |z| over the Z-test scales (and the scale); the per-test critical "
                "value is about 5.", "",
                "| defect | scene | flagged | by | max abs z (scale) | coverage IoU | yarn index agreement |",
                "|---|---|---|---|---:|---:|---:|"]
        for r in df["rows"]:
            if not r["applicable"]:
                out.append(f"| {r['defect']} | {r['scene']} | n/a | | | | |")
                continue
            if "skipped" in r:
                out.append(f"| {r['defect']} | {r['scene']} | not measured: {r['skipped']} | | | | |")
                continue
            out.append(f"| {r['defect']} | {r['scene']} | {'yes' if r['flagged'] else '**NO**'} | "
                       f"{', '.join(r['flagged_by']) or '–'} | {r['max_abs_z']:.1f} ({r['max_abs_z_scale']}) | "
                       f"{_fmt(r['coverage_iou'], '{:.4f}')} | {_fmt(r['yarn_index_agreement'], '{:.4f}')} |")
        out += ["", f"Flagged: **{df['flagged']} / {df['applicable']}** applicable (defect, scene) pairs checked"
                + (f"; {df['skipped']} pairs not measured for lack of time (measured cost "
                   f"{df['seconds_per_check']:.0f} s per pair on this shared machine)" if df["skipped"] else "")
                + ".", ""]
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


# --------------------------------------------------------------------------------------------
# CLI: ``mitsuba-fabric regression --validation-report FILE.md``
# --------------------------------------------------------------------------------------------
def add_options(p) -> None:
    """Add --validation-report / --time-budget to the ``regression`` sub-command."""
    from ..arguments import float_in
    p.add_argument("--validation-report", metavar="FILE.md",
                   help="measure the oracle's false-alarm rate (--false-alarm trials per scene, default 50, "
                        "on small crops at 4/8/16 spp) and every planted defect on every scene, and write the "
                        f"section '{SECTION}' of FILE.md")
    p.add_argument("--time-budget", type=float_in(0.0, 1e6, "minutes"), metavar="MINUTES",
                   help="with --validation-report: start no false-alarm scene after half of it and no defect "
                        "check after all of it (the report lists what was not measured and the cost)")
    p.set_defaults(func=cmd_regression_or_report)


def cmd_regression_or_report(args) -> int:
    import sys

    from ..arguments import writable_output
    if not args.validation_report:
        return RG.cmd_regression(args)
    why = writable_output(args.validation_report, "--validation-report") or \
        (args.json and writable_output(args.json, "--json"))
    if why:
        print(f"error: {why}", file=sys.stderr)
        return 2
    entries = C.select(C.load_catalog(args.catalog), args.only)
    return _validation_report(args, entries)


def _validation_report(args, entries) -> int:
    import mitsuba_fabric as mf
    mf.set_variant(args.variant or mf.default_variant())
    log = lambda s: print(s, flush=True)  # noqa: E731
    t0 = time.perf_counter()
    cands: dict = {}
    trials = args.false_alarm or 50
    log(f"false alarms ({trials} honest re-renders per scene, alpha {args.alpha}):")
    budget = getattr(args, "time_budget", None)
    start = time.time()
    fa = false_alarms(entries, trials=trials, alpha=args.alpha, ref_dir=args.refs, log=log, candidates=cands,
                         deadline=start + 30 * budget if budget else None)
    log(f"  total {fa['failures']}/{fa['trials']} (allowed {fa['allowed']}): {'PASS' if fa['passed'] else 'FAIL'}")
    names = None
    if args.defects not in (None, "default", "all"):
        names = [n.strip() for n in args.defects.split(",") if n.strip()]
    log("planted defects (every applicable scene):")
    df = defects(entries, names=names, alpha=args.alpha, ref_dir=args.refs, log=log, candidates=cands,
                    deadline=start + 60 * budget if budget else None)
    log(f"  flagged {df['flagged']}/{df['applicable']}")
    only = f" --only {','.join(e.name for e in entries)}" if len(entries) < len(C.load_catalog(args.catalog)) else ""
    cmd = (f"mitsuba-fabric regression --validation-report {args.validation_report} --false-alarm {trials}{only}"
           + (f" --time-budget {budget:g}" if budget else ""))
    write_section(args.validation_report, markdown(fa, df, command=cmd, seconds=time.perf_counter() - t0))
    if args.json:
        RG._write_json(args.json, {"false_alarms": fa, "defects": df})
    log(f"wrote {args.validation_report}")
    return 0 if fa["passed"] and df["passed"] else 1
