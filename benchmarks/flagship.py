"""Benchmark: the flagship -- an 8192 x 5346-yarn espolín with metallic covers, 1280 x 720 px, seen
whole and in close-up: time to reach relMSE 1e-2 against the converged image, and peak memory
(prints tables; not a test).

    python benchmarks/flagship.py [--res 1280x720] [--views whole,close] [--passes 8] [--spp 1]
                                  [--check-res 320x180] [--check-views whole,close]
                                  [--check-spp 1,2,4] [--size 8192x5346] [--out DIR]
    python benchmarks/flagship.py --analyse DIR      # the tables again from the renders saved in DIR
    python benchmarks/flagship.py --estimator-study  # the estimator on synthetic images (numpy only)

The fabric is ``espolin_scene``'s espolín (the one of ``fabric_scale.py``: a satin damask ground
with full-size masks, weft ``silk silk silk gilt`` and a brocaded ``dot`` zone, both with metallic
covers) traced with exact geometry (``fabric_path`` at its default footprint 0, ``max_depth`` 3,
AOVs off). Views: ``whole`` -- the entire fabric in the frame (fov 40 degrees on the shorter
side); ``close`` -- a 3 mm wide patch seen from 4.3 mm across the edge of the brocaded dot nearest
the fabric's centre (metallic-cover yarns of the dot and of the ground's gilt picks, single fibres
several pixels wide at 1280 px).

Each view runs in a fresh process (peak RSS is per process) with an empty Dr.Jit kernel cache (so
it compiles) and renders ``--passes`` independent whole images of ``--spp``
samples per pixel (seeds ``pass_seed(SEED, k)``). Reported per view: the wall and process CPU
time (all threads) per spp of a whole render, the median over passes 2..P (the first render
compiles the kernel: its excess over that median is the compile time), the peak RSS, the image
mean, the share of pixel centres whose camera ray hits a yarn (and a metallic cover) and the
sphere-tracing budget counts.

**relMSE against the converged image, without rendering it.** relMSE(I, R) = mean over pixels
and channels of (I - R)^2 / (R^2 + eps), eps = 1e-2 (``mitsuba_fabric.oracle.metrics.relmse``).
The renderer is unbiased against its own converged image at the same settings, so an N-spp
image has E[relMSE] = mean(sigma1^2 / (R^2 + eps)) / N = C / N (no bias term), sigma1^2 being a
pixel's variance per sample. C is estimated from the passes (P passes of n spp each, mean mu)
as mean(n s^2 / (mu^2 + eps)), s^2 the unbiased variance of the pass images; that ratio is biased
at O(1/P) (mu is noisy and, for skewed sample distributions, correlated with s^2), and a jackknife
over the passes removes that term and gives the standard error. What it cannot see: a pixel whose
rare, large samples did not occur in any of the P n samples. Reported: C, the spp N = C / 1e-2 that reach relMSE 1e-2, and the time N x (time per spp).
Second check, on the same passes: the relMSE between the mean of the first and of the second half
of the passes, expected 2 C / (spp of a half) (both halves are noisy).

**Validation** (``--check-views``, at ``--check-res`` of the same views): the same P passes feed
the estimate, and independently a reference of 16 x max(``--check-spp``) spp (16 passes) and
6 x max(``--check-spp``) fresh 1-spp images are rendered; an n-spp candidate is the mean of n fresh images (the sampler
is ``independent``, so that is an n-spp render). The direct relMSE of the candidates against the
reference, with the reference's own noise subtracted (mean of ((c - R)^2 - var_R) / (R^2 - var_R
+ eps)), and its standard error over the candidates are compared with C / n: |z| <= 3 agrees.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.dirname(HERE))
import espolin_scene as S  # noqa: E402  (the shared fabric and scene text)
from mitsuba_fabric.oracle.metrics import relmse  # noqa: E402

#: relMSE's epsilon (the project's metric's default), and the level whose time is reported
RELMSE_EPS = 1e-2
TARGET_RELMSE = 1e-2
#: |z| above which the direct and the estimated relMSE disagree (3 standard errors, fixed before any run)
Z_AGREE = 3.0
#: a converged reference has at least this many times the candidate's samples
REFERENCE_FACTOR = 16
REFERENCE_PASSES = 16
#: candidates of the largest validation spp (more at the smaller ones, from the same fresh images)
CANDIDATES_AT_TOP = 6
SEED = 20260
#: renders of a scene that compile (the first; the rest come from the kernel cache)
COMPILING_RENDERS = 1
MAX_DEPTH = 3
CLOSE_DISTANCE = 2.5        # mm: camera offset along x, y and z from the target (4.3 mm away)
WHOLE_MARGIN = 1.25         # the whole view's frame, relative to the fabric's larger side


# ------------------------------------------------------------------------------------------------
# The estimator (numpy only)
# ------------------------------------------------------------------------------------------------
def _ratio_estimate(s1, s2, count, spp_per_pass, eps):
    """mean(n s^2 / (mu^2 + eps)) from the sum and sum of squares of ``count`` pass images."""
    mu = s1 / count
    var_pass = np.maximum(s2 - count * mu * mu, 0.0) / (count - 1)     # unbiased variance of a pass
    return float(np.mean(var_pass * spp_per_pass / (mu * mu + eps)))


def relmse_coefficient(passes, spp_per_pass: int, eps: float = RELMSE_EPS) -> tuple[float, float]:
    """(C, standard error of C) such that an N-spp render's expected relMSE against the converged
    image is C / N, estimated from independent pass images (P, H, W, C) of ``spp_per_pass`` spp
    each. The ratio mean(n s^2 / (mu^2 + eps)) is biased at O(1/P) (mu is noisy and correlated with
    s^2); the jackknife over the passes removes that term (Quenouille: P C - (P - 1) mean of the
    leave-one-out estimates) and gives the standard error. P >= 3."""
    x = np.asarray(passes, dtype=np.float64)
    p = x.shape[0]
    if p < 3:
        raise ValueError(f"{p} passes: the estimate needs at least 3")
    s1, s2 = x.sum(0), np.square(x).sum(0)
    c = _ratio_estimate(s1, s2, p, spp_per_pass, eps)
    loo = np.array([_ratio_estimate(s1 - x[k], s2 - np.square(x[k]), p - 1, spp_per_pass, eps) for k in range(p)])
    se = float(np.sqrt((p - 1) / p * np.sum(np.square(loo - loo.mean()))))
    return float(p * c - (p - 1) * loo.mean()), se


def direct_relmse(fresh, spp: int, reference, reference_var, eps: float = RELMSE_EPS) -> tuple[float, float, int, float]:
    """relMSE of ``spp``-spp candidates (means of ``spp`` consecutive 1-spp images of ``fresh``)
    against a reference with per-pixel variance ``reference_var`` (of its mean), that variance
    subtracted: (mean, standard error over the candidates, number of candidates, raw relMSE mean
    without the subtraction)."""
    f = np.asarray(fresh, dtype=np.float64)
    k = f.shape[0] // spp
    if k < 2:
        raise ValueError(f"{f.shape[0]} fresh images make fewer than 2 candidates of {spp} spp")
    r = np.asarray(reference, dtype=np.float64)
    v = np.asarray(reference_var, dtype=np.float64)
    den = np.maximum(r * r - v, 0.0) + eps
    cands = f[:k * spp].reshape((k, spp) + f.shape[1:]).mean(1)
    d = np.array([np.mean((np.square(c - r) - v) / den) for c in cands])
    raw = float(np.mean([relmse(c, r, eps) for c in cands]))
    return float(d.mean()), float(d.std(ddof=1) / np.sqrt(k)), k, raw


def agreement(direct: float, direct_se: float, estimate: float, estimate_se: float,
              z_max: float = Z_AGREE) -> tuple[float, bool]:
    """(z, agrees): the difference in units of the combined standard error."""
    se = float(np.hypot(direct_se, estimate_se))
    z = (direct - estimate) / se if se > 0 else (0.0 if direct == estimate else float("inf"))
    return float(z), bool(abs(z) <= z_max)


def half_split(passes) -> float:
    """relMSE between the mean of the first and the mean of the second half of the passes."""
    x = np.asarray(passes, dtype=np.float64)
    h = x.shape[0] // 2
    return relmse(x[:h].mean(0), x[h:2 * h].mean(0), RELMSE_EPS)


def two_valued_samples(rng, r, p: float, high: float, count: int):
    """``count`` 1-spp images whose sample is ``high`` x R with probability ``p``, else the value that
    keeps the mean R (a bright rare event: a highlight, a lit metal patch)."""
    low = r * (1 - p * high) / (1 - p)
    return np.where(rng.random((count,) + r.shape) < p, r * high, low)


def estimator_study(reps: int = 3, seed: int = 5):
    """Rows (distribution, P, estimated C / true C (mean over ``reps``), relative jackknife error)
    on synthetic 64 x 96 images with a known per-sample distribution."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.05, 1.0, (64, 96, 3))
    r[:8, :8] = 0.01                                    # a dark corner, where eps dominates
    cases = [("Gaussian, sd 0.1-0.6 x R", None, None)] + [
        (f"two-valued, {high:g} x R with probability {p:g}", p, high)
        for p, high in ((0.5, 1.8), (0.3, 3.0), (0.1, 5.0), (0.05, 10.0), (0.02, 20.0))]
    sd = r * rng.uniform(0.1, 0.6, r.shape)
    rows = []
    for name, p, high in cases:
        if p is None:
            true = float(np.mean(sd ** 2 / (r * r + RELMSE_EPS)))
        else:
            low = r * (1 - p * high) / (1 - p)
            true = float(np.mean((p * (r * high) ** 2 + (1 - p) * low ** 2 - r * r) / (r * r + RELMSE_EPS)))
        for count in (8, 16, 32):
            est = []
            for _ in range(reps):
                x = (r + sd * rng.standard_normal((count,) + r.shape)) if p is None else \
                    two_valued_samples(rng, r, p, high, count)
                est.append(relmse_coefficient(x, 1))
            rows.append((name, count, float(np.mean([e[0] for e in est])) / true,
                         float(np.mean([e[1] / e[0] for e in est]))))
    return rows


# ------------------------------------------------------------------------------------------------
# The views and the measuring process
# ------------------------------------------------------------------------------------------------
def close_target(n_ends: int, n_picks: int) -> tuple[float, float]:
    """(x, y) of the edge (+x side) of the brocaded dot nearest the fabric's centre."""
    centres, radius = S.dot_centres(n_ends, n_picks)
    j, i = min(centres, key=lambda c: (c[0] - 0.5 * n_ends) ** 2 + (c[1] - 0.5 * n_picks) ** 2)
    return S.crossing_position(n_ends, n_picks, j + radius, i)


def sensor_xml(view: str, n_ends: int, n_picks: int) -> str:
    if view == "close":
        tx, ty = close_target(n_ends, n_picks)
        d = CLOSE_DISTANCE
        return S.perspective_xml((tx - d, ty - d, d), (tx, ty, 0.0))
    X, Y = S.extent(n_ends, n_picks)
    dist = WHOLE_MARGIN * max(X, Y) / (2 * np.tan(np.radians(20.0)))
    return S.perspective_xml((0.0, -0.5 * dist, dist), (0.0, 0.0, 0.0), fov_axis="smaller")


def peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def render_images(mi, scene, count: int, spp: int, seed: int, pass_seed, label=""):
    """``count`` independent renders of ``spp`` spp: (images (count, H, W, 3) float32, wall s, CPU s)."""
    imgs, wall, cpu = [], [], []
    for k in range(count):
        if label:
            print(f"{label}: render {k + 1}/{count} ({spp} spp)", file=sys.stderr, flush=True)
        w0, c0 = time.perf_counter(), time.process_time()
        img = np.array(mi.render(scene, spp=spp, seed=pass_seed(seed, k)), dtype=np.float32)[..., :3]
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
        if label:
            print(f"{label}:   {wall[-1]:.1f} s wall, {cpu[-1]:.1f} s CPU", file=sys.stderr, flush=True)
        imgs.append(img)
    return np.stack(imgs), wall, cpu


def child(args):
    """One view at one resolution, in its own process."""
    n_ends, n_picks = args.size
    width, height = args.res
    import mitsuba_fabric as mf
    mi = mf.set_variant(args.variant or mf.default_variant())
    from mitsuba_fabric.jobs.render import load_scene, pass_seed, pixel_centre_aovs
    out = {"view": args.view, "res": [width, height], "passes": args.passes, "spp": args.spp,
           "base_rss_mb": S.rss_mb()}
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        S.draw_masks(tmp, n_ends, n_picks)
        out["masks_s"] = time.perf_counter() - t0
        path = os.path.join(tmp, "scene.xml")
        with open(path, "w") as f:
            f.write(S.scene_xml(S.shape_xml(n_ends, n_picks, "espolin"), sensor_xml(args.view, n_ends, n_picks),
                                width, height, args.spp, MAX_DEPTH))
        t0 = time.perf_counter()
        scene = load_scene(path)
        out["load_s"] = time.perf_counter() - t0
    integrator = scene.integrator()
    integrator.reset_budget_counts()
    label = f"{args.view} {width}x{height}"
    passes, wall, cpu = render_images(mi, scene, args.passes, args.spp, SEED, pass_seed, label)
    out["peak_rss_mb"] = peak_mb()
    out["budget_exhausted"] = integrator.budget_exhausted
    out["pass_wall_s"], out["pass_cpu_s"] = wall, cpu
    t0 = time.perf_counter()
    aov = pixel_centre_aovs(scene)
    out["aov_s"] = time.perf_counter() - t0
    comp = aov["component"]
    out["yarn_share"] = float(np.mean((comp == 1) | (comp == 2)))
    out["metal_share"] = float(np.mean(comp == 2))
    out["unresolved_share"] = float(np.mean(aov["exhausted"]))
    stem = os.path.join(args.out, f"flagship_{args.view}_{width}x{height}") if args.out else None
    if stem:
        np.save(stem + "_passes.npy", passes)
        from mitsuba_fabric.imageio import write_png_srgb
        write_png_srgb(stem + ".png",
                       passes.astype(np.float64).mean(0).astype(np.float32))
    if args.validate:
        top = max(args.check_spp)
        ref_spp = REFERENCE_FACTOR * top
        ref, rw, _ = render_images(mi, scene, REFERENCE_PASSES, ref_spp // REFERENCE_PASSES, SEED + 2, pass_seed,
                                  label + " reference")
        ref = ref.astype(np.float64)
        ref_mean, ref_var = ref.mean(0), ref.var(0, ddof=1) / REFERENCE_PASSES
        fresh, _, _ = render_images(mi, scene, CANDIDATES_AT_TOP * top, 1, SEED + 1, pass_seed, label + " fresh")
        if stem:
            np.save(stem + "_reference_passes.npy", ref.astype(np.float32))
            np.save(stem + "_fresh.npy", fresh)
        out["check"] = {"reference_spp": ref_spp, "reference_wall_s": float(np.sum(rw)),
                        "fresh_images": int(fresh.shape[0]), "check_spp": args.check_spp}
    out["end_peak_rss_mb"] = peak_mb()
    if stem:                            # the raw figures, for --analyse
        with open(stem + ".json", "w") as f:
            json.dump(out, f, indent=1)
    analyse(out, passes, (ref_mean, ref_var, fresh) if args.validate else None)
    print(json.dumps(out))


def analyse(out: dict, passes, check=None) -> dict:
    """The statistics of one view from its renders, into ``out``: image mean, C and its error, the
    half-split check and (``check`` = (reference mean, reference variance, fresh 1-spp images))
    the validation rows."""
    spp = out["spp"]
    for kind in ("wall", "cpu"):
        t = out[f"pass_{kind}_s"]
        warm = float(np.median(t[COMPILING_RENDERS:]))
        out[f"{kind}_per_spp_s"] = warm / spp
        out[f"compile_{kind}_s"] = max(sum(t[:COMPILING_RENDERS]) - COMPILING_RENDERS * warm, 0.0)
    out["mean_rgb"] = [float(v) for v in np.asarray(passes, np.float64).mean((0, 1, 2))]
    out["finite"] = bool(np.all(np.isfinite(passes)))
    c, se = relmse_coefficient(passes, spp)
    out["C"], out["C_se"] = c, se
    out["half_split_relmse"] = half_split(passes)
    out["half_split_expected"] = 2.0 * c / (spp * (len(passes) // 2))
    if check is not None:
        ref_mean, ref_var, fresh = check
        rows = []
        for n in out["check"]["check_spp"]:
            d, dse, k, raw = direct_relmse(fresh, n, ref_mean, ref_var)
            z, ok = agreement(d, dse, c / n, se / n)
            rows.append({"spp": n, "candidates": k, "direct_raw": raw, "direct": d, "direct_se": dse,
                         "estimate": c / n, "estimate_se": se / n, "z": z, "agrees": ok})
        out["check"]["rows"] = rows
    return out


def reanalyse(folder: str) -> tuple[list, list]:
    """(views, checks) recomputed from the renders and timings a run saved with ``--out``."""
    rows, checks = [], []
    for name in sorted(os.listdir(folder)):
        if not (name.startswith("flagship_") and name.endswith(".json")):
            continue
        with open(os.path.join(folder, name)) as f:
            out = json.load(f)
        stem = os.path.join(folder, name[:-len(".json")])
        passes = np.load(stem + "_passes.npy")
        check = None
        if "check" in out:
            out["check"].setdefault("check_spp", [r["spp"] for r in out["check"].get("rows", [])])
            ref = np.load(stem + "_reference_passes.npy").astype(np.float64)
            check = (ref.mean(0), ref.var(0, ddof=1) / ref.shape[0], np.load(stem + "_fresh.npy"))
        (checks if check is not None else rows).append(analyse(out, passes, check))
    order = {"whole": 0, "close": 1}
    return sorted(rows, key=lambda r: order[r["view"]]), sorted(checks, key=lambda r: order[r["view"]])


# ------------------------------------------------------------------------------------------------
# Driver and tables
# ------------------------------------------------------------------------------------------------
def _fmt_time(s: float) -> str:
    return f"{s:.0f} s" if s < 600 else (f"{s / 60:.1f} min" if s < 7200 else f"{s / 3600:.1f} h")


def run_child(args, view, res, check_spp):
    cmd = [sys.executable, os.path.abspath(__file__), "--child", "--view", view, "--res", f"{res[0]}x{res[1]}",
           "--size", f"{args.size[0]}x{args.size[1]}", "--passes", str(args.passes), "--spp", str(args.spp)]
    if check_spp:
        cmd += ["--validate", "--check-spp", ",".join(str(v) for v in check_spp)]
    if args.out:
        cmd += ["--out", args.out]
    if args.variant:
        cmd += ["--variant", args.variant]
    env = dict(os.environ)
    with tempfile.TemporaryDirectory() as cache:
        if not check_spp and not args.warm_cache:     # the measured views compile from an empty cache
            env["DRJIT_CACHE_DIR"] = cache
        proc = subprocess.run(cmd, stdout=subprocess.PIPE, text=True, env=env)     # progress on stderr
    label = f"{view} {res[0]}x{res[1]}"
    if proc.returncode != 0:
        print(f"{label}: failed (exit status {proc.returncode})", file=sys.stderr)
        return None
    print(f"done {label}", file=sys.stderr)
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    if args.out:
        with open(os.path.join(args.out, f"flagship_{view}_{res[0]}x{res[1]}.json"), "w") as f:
            json.dump(out, f, indent=1)
    return out


def print_tables(args, rows, checks):
    n_ends, n_picks = args.size
    print(f"\nespolín {n_ends} x {n_picks} yarns, fabric_path (footprint 0, max_depth {MAX_DEPTH}), "
          f"{args.passes} passes x {args.spp} spp per view; relMSE eps {RELMSE_EPS:g}, target {TARGET_RELMSE:g}\n")
    print("| view | resolution | compile wall (CPU) | time per spp wall (CPU) | µs/sample wall (CPU) | peak RSS "
          "| image mean (R, G, B) | pixels on yarn (metal) | C = relMSE x spp | spp to 1e-2 | time to 1e-2 wall (CPU) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        w, h = r["res"]
        n = max(1, int(np.ceil(r["C"] / TARGET_RELMSE)))
        us_w = 1e6 * r["wall_per_spp_s"] / (w * h)
        us_c = 1e6 * r["cpu_per_spp_s"] / (w * h)
        m = ", ".join(f"{v:.4f}" for v in r["mean_rgb"])
        print(f"| {r['view']} | {w}x{h} | {r['compile_wall_s']:.0f} s ({r['compile_cpu_s']:.0f} s) "
              f"| {r['wall_per_spp_s']:.1f} s ({r['cpu_per_spp_s']:.1f} s) | {us_w:.1f} ({us_c:.1f}) "
              f"| {r['peak_rss_mb'] / 1024:.2f} GB | {m} | {100 * r['yarn_share']:.1f} % ({100 * r['metal_share']:.1f} %) "
              f"| {r['C']:.3f} ± {r['C_se']:.3f} | {n} | {_fmt_time(n * r['wall_per_spp_s'])} "
              f"({_fmt_time(n * r['cpu_per_spp_s'])}) |")
    print("\nSecond check: relMSE between the means of the two halves of the passes, against 2 C / (spp of a half):\n")
    print("| view | resolution | relMSE(half 1, half 2) | expected 2 C / spp | ratio | budget spent (camera, bounce, shadow) |")
    print("|---|---|---|---|---|---|")
    for r in rows + checks:
        w, h = r["res"]
        b = r["budget_exhausted"]
        print(f"| {r['view']} | {w}x{h} | {r['half_split_relmse']:.4g} | {r['half_split_expected']:.4g} "
              f"| {r['half_split_relmse'] / r['half_split_expected']:.3f} | {b['camera']}, {b['bounce']}, {b['shadow']} |")
    if checks:
        print(f"\nValidation: direct relMSE against a reference of {REFERENCE_FACTOR} x the largest candidate spp "
              f"(its noise subtracted) vs the estimate C / spp from {args.passes} passes x {args.spp} spp; "
              f"agree = |z| <= {Z_AGREE:g}\n")
        print("| view | resolution | reference spp | candidate spp | candidates | direct relMSE raw | direct, noise "
              "subtracted | estimate C / spp | z | agree |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        for r in checks:
            w, h = r["res"]
            for c in r["check"]["rows"]:
                print(f"| {r['view']} | {w}x{h} | {r['check']['reference_spp']} | {c['spp']} | {c['candidates']} "
                      f"| {c['direct_raw']:.4g} | {c['direct']:.4g} ± {c['direct_se']:.2g} "
                      f"| {c['estimate']:.4g} ± {c['estimate_se']:.2g} | {c['z']:+.2f} | {'yes' if c['agrees'] else 'NO'} |")
        print("\n| view | resolution | time per spp wall (CPU) | image mean (R, G, B) | pixels on yarn (metal) | C |")
        print("|---|---|---|---|---|---|")
        for r in checks:
            w, h = r["res"]
            m = ", ".join(f"{v:.4f}" for v in r["mean_rgb"])
            print(f"| {r['view']} | {w}x{h} | {r['wall_per_spp_s']:.2f} s ({r['cpu_per_spp_s']:.2f} s) | {m} "
                  f"| {100 * r['yarn_share']:.1f} % ({100 * r['metal_share']:.1f} %) | {r['C']:.3f} ± {r['C_se']:.3f} |")


def spp_list(text: str) -> list[int]:
    try:
        v = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated positive integers, got {text!r}") from None
    if not v or min(v) < 1 or max(v) > 64:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers in [1, 64], got {text!r}")
    return sorted(set(v))


def views(text: str) -> list[str]:
    v = [t.strip() for t in text.split(",") if t.strip()]
    bad = [t for t in v if t not in ("whole", "close")]
    if bad:
        raise argparse.ArgumentTypeError(f"views are whole and close, got {', '.join(bad)}")
    return v


def fabric_size(text: str) -> tuple[int, int]:
    from mitsuba_fabric.jobs.arguments import int_in
    parts = text.lower().split("x")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"must look like 8192x5346, got {text!r}")
    count = int_in(16, 65536, "a yarn count")
    return count(parts[0]), count(parts[1])


def main():
    from mitsuba_fabric.jobs.arguments import OneLineParser, int_in, resolution
    ap = OneLineParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", type=fabric_size, default=(8192, 5346), help="ends x picks (default 8192x5346)")
    ap.add_argument("--res", type=resolution, default=(1280, 720), help="film of the measured views (1280x720)")
    ap.add_argument("--views", type=views, default=["whole", "close"], help="measured views ('' for none)")
    ap.add_argument("--passes", type=int_in(8, 256, "a pass count"), default=8, help="independent passes (>= 8)")
    ap.add_argument("--spp", type=int_in(1, 1024, "an spp"), default=1, help="spp per pass")
    ap.add_argument("--check-res", type=resolution, default=(320, 180), help="film of the validation (320x180)")
    ap.add_argument("--check-views", type=views, default=["whole", "close"],
                    help="views validated against a rendered reference ('' for none)")
    ap.add_argument("--check-spp", type=spp_list, default=[1, 2, 4], help="candidate spp of the validation")
    ap.add_argument("--out", default=None, help="folder for the renders (.npy), mean images (.png) and figures (.json) of every view")
    ap.add_argument("--analyse", metavar="DIR", default=None,
                    help="print the tables again from the renders a run saved with --out DIR (current estimator)")
    ap.add_argument("--estimator-study", action="store_true",
                    help="print the estimator's bias on synthetic images with known variance (numpy only)")
    ap.add_argument("--warm-cache", action="store_true",
                    help="the measured views use the user's kernel cache too (the compile time then shows its hits)")
    ap.add_argument("--variant", default=None)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--view", help=argparse.SUPPRESS)
    ap.add_argument("--validate", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.out and not os.path.isdir(args.out):
        ap.error(f"--out {args.out}: not a folder")
    if args.estimator_study:
        print("\nEstimated C / true C on synthetic 64 x 96 images (1-spp passes, mean of 3 estimates), "
              "relative jackknife error\n")
        print("| sample distribution | passes | estimate / truth | jackknife error |")
        print("|---|---|---|---|")
        for name, count, ratio, err in estimator_study():
            print(f"| {name} | {count} | {ratio:.3f} | {100 * err:.1f} % |")
        return
    if args.analyse:
        if not os.path.isdir(args.analyse):
            ap.error(f"--analyse {args.analyse}: not a folder")
        rows, checks = reanalyse(args.analyse)
        if not rows and not checks:
            ap.error(f"--analyse {args.analyse}: no flagship_*.json there")
        args.passes, args.spp = (rows or checks)[0]["passes"], (rows or checks)[0]["spp"]
        print_tables(args, rows, checks)
        return
    if args.child:
        child(args)
        return
    rows = [r for r in (run_child(args, v, args.res, []) for v in args.views) if r]
    checks = [r for r in (run_child(args, v, args.check_res, args.check_spp) for v in args.check_views) if r]
    if args.out:
        with open(os.path.join(args.out, "flagship.json"), "w") as f:
            json.dump({"views": rows, "checks": checks}, f, indent=1)
    print_tables(args, rows, checks)
    if len(rows) < len(args.views) or len(checks) < len(args.check_views):
        sys.exit(1)


if __name__ == "__main__":
    main()
