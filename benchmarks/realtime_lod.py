"""Error against frame time of the real-time port on a fabric seen whole, with and without the
prefiltered far field (LOD), against a path-traced exact-geometry reference.

Usage: python benchmarks/realtime_lod.py [--scene scenes/large_fabric.xml] [--resolution 80x60]
                                          [--spp 64] [--frames 3]

Reference: the scene with the integrator set to direct light (max_depth 2, as the port) and exact
geometry (footprint 0), rendered by Mitsuba at --spp samples per pixel (box-filtered pixel
averages: the yarns are far below a pixel, so the truth is their average). Port: one ray per pixel
at exact geometry (footprint 0), AO 8, with LOD off and on. Prints FLIP (LDR), mean CIEDE2000
and the median ms per frame (after a warm-up frame), and the Markdown table.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
import xml.etree.ElementTree as ET

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def direct_exact(path: str) -> str:
    tree = ET.parse(path)
    root = tree.getroot()
    integ = root.find("integrator")
    for el in list(integ):
        if el.get("name") in ("max_depth", "footprint"):
            integ.remove(el)
    ET.SubElement(integ, "integer", {"name": "max_depth", "value": "2"})
    ET.SubElement(integ, "float", {"name": "footprint", "value": "0"})
    for f in root.iter("rfilter"):
        f.set("type", "box")
    out = os.path.join(os.path.dirname(path), f".lod_ref_{os.getpid()}_{os.path.basename(path)}")
    tree.write(out)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default=os.path.join(ROOT, "scenes", "large_fabric.xml"))
    ap.add_argument("--resolution", default="80x60")
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--frames", type=int, default=3)
    args = ap.parse_args(argv)
    w, h = (int(x) for x in args.resolution.split("x"))
    import mitsuba_fabric as mf
    mf.set_variant("llvm_ad_rgb")
    import mitsuba as mi
    from mitsuba_fabric.jobs import render as R
    from mitsuba_fabric.oracle import metrics as M
    from mitsuba_fabric.realtime import scene_data
    from mitsuba_fabric.realtime.renderer import create_context, render

    path = direct_exact(args.scene)
    try:
        scene = R.load_scene(path, (w, h))
        t0 = time.perf_counter()
        ref = np.array(mi.render(scene, spp=args.spp, seed=3), np.float32)[..., :3]
        ref_s = time.perf_counter() - t0
        data = scene_data.extract(scene)
    finally:
        os.unlink(path)
    print(f"reference: Mitsuba, direct light, footprint 0, {args.spp} spp, {w}x{h}: {ref_s:.1f} s "
          "(shared 2-CPU machine)")
    ctx = create_context()
    rows = []
    for lod in (False, True):
        fr = render(data, frames=args.frames + 1, footprint=0.0, ctx=ctx, lod=lod)
        ms = sorted(fr.ms[1:])[len(fr.ms[1:]) // 2]
        c, r = np.clip(fr.rgb, 0, 1), np.clip(ref, 0, 1)
        _, flip = M.flip_map(c, r, "LDR")
        de = float(M.delta_e2000_map(c, r).mean())
        rows.append(("on" if lod else "off", ms, flip, de))
        print(f"LOD {'on ' if lod else 'off'}: {ms:9.1f} ms/frame  FLIP {flip:.4f}  mean dE2000 {de:.2f}", flush=True)
    print()
    print(f"| LOD | ms / frame ({ctx.info['GL_RENDERER']}, {w}x{h}) | FLIP mean | CIEDE2000 mean |")
    print("|---|---|---|---|")
    for lod, ms, flip, de in rows:
        print(f"| {lod} | {ms:.1f} | {flip:.4f} | {de:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
