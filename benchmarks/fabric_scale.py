"""Benchmark: memory and time per sample against the yarn count (prints a table; not a test).

    python benchmarks/fabric_scale.py [--sizes 64x64,450x300,2048x2048,8192x5346] [--spp 4]
                                      [--res 64] [--configs satin,espolin]

For every fabric size (ends x picks) and configuration, a fresh subprocess builds the scene and
renders two views with fabric_path (max_depth 3): ``close`` -- a 3 mm patch at the far corner of
the fabric seen from 4 mm (fibre-level detail; the cost should not depend on the yarn count) and
``whole`` -- the entire fabric in view. It reports

* ``pattern``: bytes of every table the kernel gathers (weave unit, yarn-type sequences, packed
  pattern textures) -- the only memory that grows with the yarn count;
* ``RSS``: the subprocess's resident memory just after importing Mitsuba (``base``), after both
  renders (``end``) and at its peak (``peak``: Python + Mitsuba + LLVM compiling the kernels + the
  scene, including the numpy temporaries of building the pattern); every run starts with an empty
  Dr.Jit kernel cache (``DRJIT_CACHE_DIR``), so it compiles;
* ``load``: scene loading (mask images, pattern textures), ``compile``: the first render of each
  view minus a second, timed one (kernel compilation), and the time per sample (wall time of the
  timed render / (pixels x spp)) of each view.

Configurations: ``satin`` -- an 8-end satin, no masks; ``espolin`` -- a damask ground (satin
inverted outside a background mask) with two brocaded zones, all three masks one pixel per crossing
(mask_fit = exact), drawn procedurally at the fabric's size.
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

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import espolin_scene as S  # noqa: E402  (the shared fabric and scene text)


def scene_xml(n_ends, n_picks, config, view, res, spp):
    X, Y = S.extent(n_ends, n_picks)
    if view == "close":
        tx, ty = 0.5 * X - 1.5, 0.5 * Y - 1.5                 # 3 mm patch at the far corner
        sensor = S.perspective_xml((tx - 2.5, ty - 2.5, 2.5), (tx, ty, 0))
    else:
        dist = 1.25 * max(X, Y) / (2 * 0.36)
        sensor = S.perspective_xml((0, -0.5 * dist, dist), (0, 0, 0))
    return S.scene_xml(S.shape_xml(n_ends, n_picks, config), sensor, res, res, spp)


def child(args):
    """One measurement (in its own process, for an honest peak RSS)."""
    n_ends, n_picks = args.size
    import mitsuba_fabric as mf
    mi = mf.set_variant(args.variant or mf.default_variant())
    from mitsuba_fabric.tracing.registry import fabrics_in
    from mitsuba_fabric.jobs.render import load_scene
    base = S.rss_mb()
    out = {"ends": n_ends, "picks": n_picks, "config": args.config, "base_mb": base}
    with tempfile.TemporaryDirectory() as tmp:
        if args.config == "espolin":
            S.draw_masks(tmp, n_ends, n_picks)
        for view in ("close", "whole"):
            path = os.path.join(tmp, f"{view}.xml")
            with open(path, "w") as f:
                f.write(scene_xml(n_ends, n_picks, args.config, view, args.res, args.spp))
            t0 = time.perf_counter()
            scene = load_scene(path)
            t_load = time.perf_counter() - t0
            inst = fabrics_in(scene)[0]
            field = inst.field()
            t0 = time.perf_counter()
            img = mi.render(scene, spp=args.spp, seed=0)
            mi.Float(img.array).numpy()
            t_first = time.perf_counter() - t0
            t0 = time.perf_counter()
            img = mi.render(scene, spp=args.spp, seed=1)
            mi.Float(img.array).numpy()
            t_timed = time.perf_counter() - t0
            out[view] = {"load_s": t_load, "compile_s": max(t_first - t_timed, 0.0),
                         "us_per_sample": 1e6 * t_timed / (args.res * args.res * args.spp)}
            out["pattern_bytes"] = field.texture_bytes
            del scene, inst, field
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    out["end_rss_mb"] = S.rss_mb()
    print(json.dumps(out))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="64x64,450x300,2048x2048,8192x5346")
    ap.add_argument("--configs", default="satin,espolin")
    ap.add_argument("--spp", type=int, default=4)
    ap.add_argument("--res", type=int, default=64)
    ap.add_argument("--variant", default=None)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--size", help=argparse.SUPPRESS)
    ap.add_argument("--config", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        args.size = tuple(int(v) for v in args.size.split("x"))
        child(args)
        return
    rows = []
    for config in args.configs.split(","):
        for size in args.sizes.split(","):
            cmd = [sys.executable, os.path.abspath(__file__), "--child", "--size", size, "--config", config,
                   "--spp", str(args.spp), "--res", str(args.res)] + (["--variant", args.variant] if args.variant else [])
            with tempfile.TemporaryDirectory() as cache:       # a fresh kernel cache: every run compiles
                env = dict(os.environ, DRJIT_CACHE_DIR=cache)
                res = subprocess.run(cmd, capture_output=True, text=True, env=env)
            if res.returncode != 0:
                print(f"{config} {size}: failed\n{res.stderr[-2000:]}", file=sys.stderr)
                continue
            rows.append(json.loads(res.stdout.strip().splitlines()[-1]))
            r = rows[-1]
            print(f"done {config} {size}", file=sys.stderr)
    print(f"\nfabric_path, {args.res}x{args.res} px, {args.spp} spp, max_depth 3; time per sample = timed render "
          f"(after a compiling one) / samples\n")
    print("| config | yarns (ends x picks) | crossings | pattern textures | RSS base / end / peak | load (close) "
          "| compile (close) | us/sample close-up | us/sample whole |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        n = r["ends"] * r["picks"]
        pb = r["pattern_bytes"]
        pat = f"{pb / 1e6:.2f} MB" if pb >= 1e5 else f"{pb / 1e3:.1f} kB"
        print(f"| {r['config']} | {r['ends']} x {r['picks']} | {n / 1e6:.3g} M | {pat} | {r['base_mb']:.0f} / "
              f"{r['end_rss_mb']:.0f} / {r['peak_rss_mb']:.0f} MB | {r['close']['load_s']:.2f} s | {r['close']['compile_s']:.1f} s "
              f"| {r['close']['us_per_sample']:.2f} | {r['whole']['us_per_sample']:.2f} |")


if __name__ == "__main__":
    main()
