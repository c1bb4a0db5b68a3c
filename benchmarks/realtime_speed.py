"""Frame time of the real-time GLSL port (headless OpenGL; Mesa llvmpipe without a GPU).

Usage: python benchmarks/realtime_speed.py [--frames N] [--sizes 320x240,1280x720] [--markdown]

Scenes: scenes/default.xml; scenes/large_fabric.xml (a whole 8192 x 5346 damask); and a whole
8192 x 5346 espolin: scenes/espolin.xml with the fabric scaled to 8192 x 5346 yarns (masks
resampled, mask_fit = nearest) and the camera moved back to see it whole. Prints the median ms
per frame of N frames (after one warm-up frame: shader compilation excluded) and fps.
"""
from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def espolin_whole() -> str:
    """scenes/espolin.xml grown to 8192 x 5346 yarns, seen whole (written next to the original
    so that its relative mask paths resolve)."""
    src = open(os.path.join(ROOT, "scenes", "espolin.xml")).read()
    ends, picks = 8192, 5346
    m_e = re.search(r'name="warp.count" value="(\d+)"', src)
    m_p = re.search(r'name="weft.count" value="(\d+)"', src)
    sp_e = float(re.search(r'name="warp.spacing" value="([\d.]+)"', src).group(1))
    sp_p = float(re.search(r'name="weft.spacing" value="([\d.]+)"', src).group(1))
    src = src.replace(m_e.group(0), f'name="warp.count" value="{ends}"')
    src = src.replace(m_p.group(0), f'name="weft.count" value="{picks}"')
    if 'name="mask_fit"' in src:
        src = re.sub(r'name="mask_fit" value="\w+"', 'name="mask_fit" value="nearest"', src)
    else:
        src = src.replace('<string name="technique"', '<string name="mask_fit" value="nearest"/>\n        <string name="technique"', 1)
    size = max(ends * sp_e, picks * sp_p)
    dist = 1.4 * size
    src = re.sub(r'<lookat[^>]*/>', f'<lookat origin="0, {-0.5 * dist:.1f}, {dist:.1f}" target="0, 0, 0" up="0, 0, 1"/>', src)
    fd, path = tempfile.mkstemp(prefix=".espolin_whole_", suffix=".xml", dir=os.path.join(ROOT, "scenes"))
    with os.fdopen(fd, "w") as f:
        f.write(src)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--sizes", default="320x240,1280x720")
    ap.add_argument("--scenes", default="default,large_fabric,espolin_whole")
    ap.add_argument("--ao-rays", default="8,0", help="ambient-occlusion ray counts to time (8 = the oracle's)")
    ap.add_argument("--footprint", type=float, default=None,
                    help="pixel-footprint factor of the hit test (default: the scene's; 0 = exact geometry)")
    ap.add_argument("--lod", default="0", help="far-field modes to time: 0 off, 1 on (e.g. 0,1)")
    ap.add_argument("--light-samples", default=None,
                    help="shadow rays per area light to time, e.g. 1,8 (default: the port's default)")
    args = ap.parse_args(argv)
    import mitsuba_fabric as mf
    mf.set_variant("llvm_ad_rgb")
    from mitsuba_fabric.jobs import render as R
    from mitsuba_fabric.realtime import scene_data
    from mitsuba_fabric.realtime.renderer import create_context, render
    from mitsuba_fabric.realtime.shader import LIGHT_SAMPLES
    light_counts = [int(x) for x in args.light_samples.split(",")] if args.light_samples else [LIGHT_SAMPLES]

    sizes = [tuple(int(x) for x in s.split("x")) for s in args.sizes.split(",")]
    ctx = create_context()
    from mitsuba_fabric.jobs.provenance import git_commit
    print(f"commit {git_commit() or 'unknown'}; device: {ctx.info['GL_RENDERER']} ({ctx.info['GL_VERSION']}); "
          f"{os.cpu_count()} CPUs; footprint {'the scene' if args.footprint is None else args.footprint}; "
          f"command: {' '.join(['python benchmarks/realtime_speed.py'] + list(argv if argv is not None else sys.argv[1:]))}")
    rows = []
    tmp = None
    for name in args.scenes.split(","):
        if name == "espolin_whole":
            tmp = path = espolin_whole()
            label = "espolin 8192 x 5346, whole"
        else:
            path = os.path.join(ROOT, "scenes", f"{name}.xml")
            label = name
        try:
            for (w, h) in sizes:
                t0 = time.perf_counter()
                data = scene_data.extract(R.load_scene(path, (w, h)))
                load_s = time.perf_counter() - t0
                for ao in (int(a) for a in args.ao_rays.split(",")):
                    for ls in light_counts:
                        for lod in (bool(int(x)) for x in args.lod.split(",")):
                            fr = render(data, frames=args.frames + 1, ctx=ctx, ao_rays=ao, lod=lod,
                                        footprint=args.footprint, light_samples=ls)
                            ms = sorted(fr.ms[1:])
                            med = ms[len(ms) // 2]
                            rows.append((label, f"{w}x{h}", ao, ls, "on" if lod else "off", med, 1000.0 / med, load_s))
                            print(f"{label:30s} {w}x{h:<5d} AO {ao:2d} light {ls:3d} LOD {'on ' if lod else 'off'} "
                                  f"{med:10.1f} ms/frame  {1000.0 / med:7.3f} fps  (scene load + pattern {load_s:.1f} s)",
                                  flush=True)
        finally:
            if tmp:
                os.unlink(tmp)
                tmp = None
    print()
    print("| scene | resolution | AO rays | light samples | LOD | ms / frame (median) | fps |")
    print("|---|---|---|---|---|---|---|")
    for label, res, ao, ls, lod, med, fps, _ in rows:
        print(f"| {label} | {res} | {ao} | {ls} | {lod} | {med:.1f} | {fps:.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
