"""Yarn interpenetration per technique scene: volume where two different yarns overlap (% of the
yarn volume) and crossing cells where a yarn passes through another yarn's core, sampled on a grid
of the cloth volume (see mitsuba_fabric.field.overlap). Prints a Markdown table; exit code 1 when
a scene misses the goal (<= 1 % overlap, 0 core crossings) and --gate is given.

    python benchmarks/overlap.py [--cells 24] [--gate] [--crimp-scale F] [scenes/lampas.xml ...]

``--crimp-scale F`` measures an option that is not the scenes' geometry: every layer's crimp
(``warp.crimp`` / ``weft.crimp`` or the fabric's ``crimp``) multiplied by F.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
SCENES = ["default.xml", "twill.xml", "satin_damask.xml", "large_fabric.xml", "damasse_metallic.xml", "espolin.xml",
          "lampas.xml", "espolin_section.xml", "lampas_section.xml", "reference/plain_swatch.xml",
          "reference/satin_damask.xml", "reference/large_fabric.xml"]
SCENE_DIR = os.path.join(HERE, "..", "scenes")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenes", nargs="*", help="scene files (default: the technique scenes in scenes/)")
    ap.add_argument("--cells", type=int, default=24, help="window of N x N crossings at the centre (0: all)")
    ap.add_argument("--gate", action="store_true", help="exit 1 when a scene misses the goal")
    ap.add_argument("--crimp-scale", type=float, default=1.0, help="multiply every layer's crimp (an option, "
                    "not the scene's geometry); > 0")
    args = ap.parse_args(argv)
    if not args.crimp_scale > 0.0:
        ap.error(f"--crimp-scale = {args.crimp_scale}; allowed (0, inf)")
    import dataclasses
    import mitsuba_fabric
    mitsuba_fabric.set_variant("llvm_ad_rgb")
    from mitsuba_fabric.field.overlap import format_table, gate, measure
    from mitsuba_fabric.jobs.render import load_scene
    from mitsuba_fabric.tracing.registry import fabrics_in
    paths = args.scenes or [os.path.join(SCENE_DIR, s) for s in SCENES]
    rows, failed = [], []
    for path in paths:
        t0 = time.perf_counter()
        desc = fabrics_in(load_scene(path))[0].desc
        if args.crimp_scale != 1.0:
            desc = dataclasses.replace(desc, **{
                name: dataclasses.replace(lay, crimp=args.crimp_scale * desc.layer_crimp(lay))
                for name, lay in (("warp", desc.warp), ("weft", desc.weft))})
        r = measure(desc, window_cells=args.cells or None)
        rel = os.path.relpath(os.path.abspath(path), os.path.abspath(SCENE_DIR))
        name = os.path.basename(path) if rel.startswith("..") else rel
        rows.append((name, r))
        problems = gate(r)
        if problems:
            failed.append(name)
        print(f"{name}: {time.perf_counter() - t0:.1f} s; layers {', '.join(r.layers)}; "
              + ("; ".join(problems) if problems else "meets the goal"), file=sys.stderr)
        for (a, b), v in sorted(r.pair_volume.items()):
            print(f"    {a} / {b}: {v:.4f} mm3", file=sys.stderr)
        sides = [k for k, v in r.side_overlap.items() if v]
        if sides:
            print(f"    parallel neighbours touching side by side in: {', '.join(sides)}", file=sys.stderr)
    print(format_table(rows))
    return 1 if (args.gate and failed) else 0


if __name__ == "__main__":
    sys.exit(main())
