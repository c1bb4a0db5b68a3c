"""Field precision at the far corner of a large fabric (prints figures; not a test).

    python benchmarks/far_cell_precision.py [--cases A,B] [--points N] [--truth RES]

For each stability case, its yarns in the suite's 8192 x 5346 fabric: N random points q in the
cell around the centre crossing (ja, ia) and the same local points around the crossing (jb, ib) a
whole number of repeats away near the far corner (weave, yarn sequences and twist periods, as the
translation check picks it). The exact positions A(j, i) + q are formed in float64 and the field is
evaluated

* **absolute**: at the float32 rounding of the fabric-frame positions (the field before
  cell-local coordinates);
* **rounding only**: at the centre, displaced by the rounding error the far position has -- what
  the float32 position alone costs, without any error of the field's own reduction to its cell;
* **cell-local**: at the float32 local offsets q with the crossing as an integer anchor
  (``FabricField.distance(q, cell=...)``).

Differences are |f_a - f_b| x L (the field's Lipschitz factor L, so in the units of a true
distance) in finest features, over the points within half a feature of a surface, and the share
of those points where the sign (inside/outside) differs. ``twist phase`` gives, for the shift the
translation check used before twist periods counted, how far the helices are out of phase (turns).

``--truth RES`` (e.g. 16x12): also the brute-force truth at both patches of the translation check
(truth vs truth) and the tracer against the truth at each (slow).
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import time
from fractions import Fraction

import numpy as np

import mitsuba_fabric as mf

BIG_CASES = ["twist_radius_10", "fibre_twist_radius_10", "ply4_fibre_m20", "fibres_1", "fibres_64",
             "flat_ribbon", "cover_bandwidth_0", "cover_bandwidth_0.5", "cover_bandwidth_1", "fibre_closeup"]


def _cells(S, case, inst):
    lx, ly = S._period(inst)
    ja, ia = S.BIG[0] // 2, S.BIG[1] // 2
    m = case.view.margin
    return (ja, ia), (ja + ((S.BIG[0] - 1 - m - ja) // lx) * lx, ia + ((S.BIG[1] - 1 - m - ia) // ly) * ly)


def _phase_offsets(desc, shift):
    """Twist phase mismatch (turns, mod 1, the larger side) of each twist for a shift (ends, picks)."""
    out = []
    for layer, other, n in ((desc.warp, desc.weft, shift[1]), (desc.weft, desc.warp, shift[0])):
        for k in sorted(set(layer.yarns)):
            t = desc.yarn_types[k]
            for turns in [t.fibre_twist] + ([t.ply_twist] if t.has_plies else []):
                q = Fraction(repr(float(turns))) * Fraction(repr(float(other.spacing))) * n
                out.append(float(q - math.floor(q)))
    return max(min(x, 1.0 - x) for x in out) if out else 0.0


def field_row(S, name, n_points, rng):
    import mitsuba as mi
    case = S.CASES_BY_NAME[name]
    scene = S.load(S.scene_xml(case, S.fabric_xml(case, S.BIG), [((0, -3, 3), (0, 0, 0), (0, 0, 1), 30)]))
    inst = S._desc_from(scene)
    ff = inst.field()
    desc = inst.desc
    (ja, ia), (jb, ib) = _cells(S, case, inst)
    s = case.spacing
    hz = float(inst.box_half_extents[2])
    q = np.stack([rng.uniform(-s, s, n_points), rng.uniform(-s, s, n_points), rng.uniform(-hz, hz, n_points)], 1)
    q = q.astype(np.float32).astype(np.float64)

    def centre(j, i):
        return np.array([(j + 0.5) * s - 0.5 * S.BIG[0] * s, (i + 0.5) * s - 0.5 * S.BIG[1] * s, 0.0])

    def pts(P):
        return mi.Point3f(*[mi.Float(np.ascontiguousarray(P[:, k], dtype=np.float32)) for k in range(3)])

    def absolute(P):
        return np.array(ff.distance(pts(P)), np.float64)

    def local(j, i):
        c = mi.Point2i(mi.Int32(np.full(n_points, j, np.int32)), mi.Int32(np.full(n_points, i, np.int32)))
        return np.array(ff.distance(pts(q), cell=c), np.float64)

    pa, pb = centre(ja, ia) + q, centre(jb, ib) + q
    fa, fb = absolute(pa), absolute(pb)
    rounding = pb.astype(np.float32).astype(np.float64) - pb
    fr = absolute(pa + rounding)
    la, lb = local(ja, ia), local(jb, ib)
    feat, L = float(ff.feature_size), float(ff.lipschitz)
    near = np.minimum(np.abs(fa), np.abs(la)) * L < 0.5 * feat

    def stats(x, y):
        dd = np.abs(x - y)[near] * L / feat
        return (float(np.percentile(dd, 99)), float(dd.max()), float((np.sign(x) != np.sign(y))[near].mean()))
    lx0 = math.lcm(desc.weave.shape[1], len(desc.warp.yarns))
    ly0 = math.lcm(desc.weave.shape[0], len(desc.weft.yarns))
    ja0, ia0 = S.BIG[0] // 2, S.BIG[1] // 2
    m = case.view.margin
    old_shift = (((S.BIG[0] - 1 - m - ja0) // lx0) * lx0, ((S.BIG[1] - 1 - m - ia0) // ly0) * ly0)
    return {"case": name, "far_x": float(pb[:, 0].max()), "ulp": float(np.spacing(np.float32(pb[:, 0].max()))),
            "near": int(near.sum()), "absolute": stats(fa, fb), "rounding": stats(fa, fr),
            "local": stats(la, lb), "phase_old_shift": _phase_offsets(desc, old_shift),
            "phase_new_shift": _phase_offsets(desc, (jb - ja, ib - ia))}


def truth_row(S, name, res):
    case = dataclasses.replace(S.CASES_BY_NAME[name], res=res)
    s = case.spacing
    probe = S.load(S.scene_xml(case, S.fabric_xml(case, S.BIG), [((0, -3, 3), (0, 0, 0), (0, 0, 1), 30)]))
    (ja, ia), (jb, ib) = _cells(S, case, S._desc_from(probe))
    pa, pb = (*S._crossing_xy(ja, ia, S.BIG, s), 0.0), (*S._crossing_xy(jb, ib, S.BIG, s), 0.0)
    scene = S.load(S.scene_xml(case, S.fabric_xml(case, S.BIG), list(S.translated_cameras(case.view, pa, pb)),
                               near_clip=S.TRANSLATED_NEAR_CLIP))
    truths = [S.truth_trace(scene, k) for k in (0, 1)]
    aov = [{"component": t["hit"].astype(float), "depth": t["depth"], "normal": t["normal"]} for t in truths]
    tt = S.compare_aovs(aov[0], aov[1])
    vs = [S.compare_to_truth(S.trace_aovs(scene, k, **S.TIGHT_TRACER), truths[k]) for k in (0, 1)]
    return tt, vs


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", default=",".join(BIG_CASES))
    ap.add_argument("--points", type=int, default=200000)
    ap.add_argument("--truth", metavar="WxH")
    args = ap.parse_args()
    mf.set_variant(mf.default_variant())
    from mitsuba_fabric.jobs.reference import stability as S
    names = [n for n in args.cases.split(",") if n]
    t0 = time.perf_counter()
    rng = np.random.default_rng(1)
    print(f"Field at the centre crossing vs the far crossing, {args.points} points per case; "
          "|df| x L in finest features (p99 / max) and sign disagreement, over points within half a feature "
          "of a surface:\n")
    print("| case | far x (mm) | float32 ulp there (mm) | absolute | rounding of the far position only | "
          "cell-local | twist phase off (turns): former shift / now |")
    print("|---|---|---|---|---|---|---|")
    for name in names:
        r = field_row(S, name, args.points, rng)

        def cell(st):
            return f"{st[0]:.2g} / {st[1]:.2g}, sign {100 * st[2]:.2f} %"
        print(f"| {name} | {r['far_x']:.0f} | {r['ulp']:.1e} | {cell(r['absolute'])} | {cell(r['rounding'])} | "
              f"{cell(r['local'])} | {r['phase_old_shift']:.2f} / {r['phase_new_shift']:.2f} |", flush=True)
    if args.truth:
        res = tuple(int(v) for v in args.truth.split("x"))
        print(f"\nTranslation check views at {res[0]}x{res[1]}: brute-force truth at the centre patch vs the far "
              "patch, and the tracer against the truth at each:\n")
        print("| case | truth vs truth: IoU, depth rel p99, normal p95 (°) | tracer vs truth, centre: missed / "
              "phantom, depth p99 (features), normal p95 (°) | same, far patch |")
        print("|---|---|---|---|")
        for name in names:
            tt, vs = truth_row(S, name, res)
            c = [f"{v['missed']} / {v['phantom']}, {v['depth_p99_features']:.2g}, {v['normal_p95_deg']:.2f}"
                 for v in vs]
            print(f"| {name} | {tt['iou']:.4f}, {tt['depth_rel_p99']:.1e}, {tt['normal_deg_p95']:.2f} | "
                  f"{c[0]} | {c[1]} |", flush=True)
    print(f"\n({time.perf_counter() - t0:.0f} s on a shared 2-core machine)")


if __name__ == "__main__":
    main()
