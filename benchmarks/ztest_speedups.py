"""Image-preservation gate for speed-ups: render a fixed set of small scenes and Z-test them
against renders saved before a change (the project's oracle, mitsuba_fabric.oracle.ztest).

    python benchmarks/ztest_speedups.py --save DIR        # before the change
    python benchmarks/ztest_speedups.py --against DIR     # after: exit 1 if any scene fails
    python benchmarks/ztest_speedups.py --against DIR --planted-defect   # must fail
    python benchmarks/ztest_speedups.py --compare DIR_BEFORE DIR_AFTER    # two saved sets

Each scene is rendered in PASSES independent passes (seed ``--seed``; use another seed after the
change so that the two estimates are independent); the per-pixel variance of each mean comes
from the spread of its passes (Student's t with passes - 1 dof, Šidák-corrected over all pixels
and channels, family-wise alpha 1e-3 per scene). ``--planted-defect`` thickens every fibre by 3 %
in the candidate renders: a change of that size must be detected.

Power: a per-pixel test only sees a bias of ~5 sigma of one pixel, and a 3 % radius change moves
the mean of ``plain_3x6`` by ~0.6 % (0.3016 vs 0.3035 at 2 spp x 16 passes, where it went
undetected). That scene has a box filter (independent pixels), so it is also tested on 8 x 8
block means and on the whole-image mean (:func:`mitsuba_fabric.oracle.multiscale.multiscale_ztest`,
alpha split over the three scales) and rendered at PLAIN_SPP_PER_PASS: with a per-sample standard
deviation of ~0.25 the image-mean difference of two such renders has a standard error of
~0.25 * sqrt(2 / (40 * 40 * 64 * 16)) = 2.8e-4, so the defect's 1.9e-3 is ~6.8 sigma against a
critical value of ~3.7 (alpha 3.3e-4 for the image scale). ``default`` and ``espolin`` have a
Gaussian filter (neighbouring pixels share samples, block variances would be underestimated):
per-pixel only, at SPP_PER_PASS.
"""
from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

PASSES = 16
SPP_PER_PASS = 2
#: the box-filtered comparison scene: enough samples for the planted defect (see the docstring)
PLAIN_SPP_PER_PASS = 64
PLAIN_SCALES = (1, 8, 0)
ALPHA = 1e-3


def scenes(tmp):
    """(name, xml path, resolution) of the fixed set."""
    import vs_native_curves as bench
    a = argparse.Namespace(spp=SPP_PER_PASS, resolution=40, yarns=24)
    path = os.path.join(tmp, "plain.xml")
    with open(path, "w") as f:
        f.write(bench.scene_text("fabric", a).replace('<boolean name="aovs" value="false"/>', ""))
    root = os.path.join(HERE, "..", "scenes")
    return [("plain_3x6", path, (40, 40), PLAIN_SPP_PER_PASS, PLAIN_SCALES),
            ("default", os.path.join(root, "default.xml"), (48, 36), SPP_PER_PASS, (1,)),
            ("espolin", os.path.join(root, "espolin.xml"), (48, 36), SPP_PER_PASS, (1,))]


def _thicken(xml_path, tmp):
    """The planted defect: every explicit radius +3 % (yarn radii and fibre radii)."""
    text = open(xml_path).read()

    def bump(m):
        return f'{m.group(1)}{float(m.group(2)) * 1.03:.6g}"'
    text = re.sub(r'(name="[\w]+\.(?:radius|radius_width|radius_height|fibre_radius|ply_radius)" value=")'
                  r'([0-9.eE+-]+)"', bump, text)
    _beside(xml_path, tmp)
    out = os.path.join(tmp, "defect_" + os.path.basename(xml_path))
    with open(out, "w") as f:
        f.write(text)
    return out


def _beside(xml_path, tmp):
    """Files the scene names relative to itself (masks) stay reachable from its edited copy."""
    for name in os.listdir(os.path.dirname(os.path.abspath(xml_path))):
        src = os.path.join(os.path.dirname(os.path.abspath(xml_path)), name)
        dst = os.path.join(tmp, name)
        if os.path.isdir(src) and not os.path.exists(dst):
            os.symlink(src, dst)


def _with_footprint(xml_path, tmp, footprint):
    """The scene with the fabric_path integrator's footprint set (replacing any given)."""
    text = open(xml_path).read()
    text = re.sub(r'<float name="footprint" value="[^"]*"/>', "", text)
    text = re.sub(r'(<integrator type="fabric_path"[^>]*?)(/?)>',
                  lambda m: m.group(1) + ">" + f'<float name="footprint" value="{footprint!r}"/>'
                  + ("</integrator>" if m.group(2) else ""), text, count=1)
    _beside(xml_path, tmp)
    out = os.path.join(tmp, "fp_" + os.path.basename(xml_path))
    with open(out, "w") as f:
        f.write(text)
    return out


def render(path, res, seed, spp):
    import mitsuba as mi

    try:
        from mitsuba_fabric.jobs.render import load_scene
    except ImportError:                      # older layout
        from mitsuba_fabric.render import load_scene
    scene = load_scene(path, res)
    imgs = [np.array(mi.render(scene, spp=spp, seed=seed * 1000 + k), np.float64)[..., :3]
            for k in range(PASSES)]
    p = np.stack(imgs)
    return p.mean(0), p.var(0, ddof=1) / PASSES


def gate(mean, var, ref_mean, ref_var, scales):
    """Z-test of a candidate (mean, variance of the mean) against a reference, on ``scales``."""
    from mitsuba_fabric.oracle.multiscale import multiscale_ztest
    return multiscale_ztest(mean, ref_mean, ref_var, PASSES - 1, var, PASSES - 1, scales=scales, alpha=ALPHA)


def _report(name, r, mean, ref_mean):
    parts = "  ".join(f"{s['label']}: failed {s['n_failed']}/{s['n_tests']} max |z| {s['max_abs_z']:.2f}"
                      for s in r["scales"])
    print(f"{name}: {'pass' if r['passed'] else 'FAIL'}  {parts}  "
          f"mean {mean.mean():.4f} vs {ref_mean.mean():.4f}", flush=True)
    return bool(r["passed"])


def main():
    ap = argparse.ArgumentParser()
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--save")
    g.add_argument("--against")
    g.add_argument("--compare", nargs=2, metavar=("REFERENCE_DIR", "CANDIDATE_DIR"),
                   help="Z-test two saved sets (saved with different seeds) without rendering")
    ap.add_argument("--seed", type=int)
    ap.add_argument("--planted-defect", action="store_true")
    ap.add_argument("--only", help="comma-separated scene names")
    ap.add_argument("--footprint", type=float, help="set the integrator's footprint in every scene")
    args = ap.parse_args()
    if args.compare:
        ok = True
        scales = {name: sc for name, _, _, _, sc in scenes(tempfile.mkdtemp())}
        for name in sorted(f[:-4] for f in os.listdir(args.compare[0]) if f.endswith(".npz")):
            ref = np.load(os.path.join(args.compare[0], name + ".npz"))
            cand = np.load(os.path.join(args.compare[1], name + ".npz"))
            ok &= _report(name, gate(cand["mean"], cand["var"], ref["mean"], ref["var"], scales.get(name, (1,))),
                          cand["mean"], ref["mean"])
        return 0 if ok else 1
    import mitsuba_fabric as mf
    mf.set_variant("llvm_ad_rgb")
    seed = args.seed if args.seed is not None else (0 if args.save else 1)
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        for name, path, res, spp, scales in scenes(tmp):
            if args.only and name not in args.only.split(","):
                continue
            if args.planted_defect:
                path = _thicken(path, tmp)
            if args.footprint is not None:
                path = _with_footprint(path, tmp, args.footprint)
            mean, var = render(path, res, seed, spp)
            if args.save:
                os.makedirs(args.save, exist_ok=True)
                np.savez(os.path.join(args.save, name + ".npz"), mean=mean, var=var)
                print(f"{name}: saved (mean {mean.mean():.4f})")
                continue
            ref = np.load(os.path.join(args.against, name + ".npz"))
            ok &= _report(name, gate(mean, var, ref["mean"], ref["var"], scales), mean, ref["mean"])
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
