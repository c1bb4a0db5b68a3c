"""How many fragments of each lit reference scene the driver's loop limit cuts short: the port
(``mitsuba-fabric realtime``, its default light and ambient rays, one sample per pixel) at the
reference's resolution. llvmpipe ends every loop of a fragment after 65535 loop iterations in
all; such a pixel lacks the light of its last queries (see docs/realtime.md, "Use").

Usage: python scripts/realtime_loop_limit.py [--only NAME ...] [--all]   (--all: the direct-light scenes too)
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", nargs="+", default=None, help="scene names (default: every lit reference scene)")
    ap.add_argument("--all", action="store_true", help="the direct-light scenes too")
    args = ap.parse_args(argv)
    from mitsuba_fabric.realtime.renderer import create_context, render
    from mitsuba_fabric.realtime.scene_data import load
    with open(os.path.join(ROOT, "scenes", "reference", "catalog.json")) as f:
        scenes = json.load(f)["scenes"]
    ctx = create_context()
    print("| scene | size | fragments cut short | of | port wall (s) |")
    print("|---|---|---|---|---|")
    for e in sorted(scenes, key=lambda e: e["name"]):
        if (args.only and e["name"] not in args.only) or (not args.all and e["lighting"] != "path"):
            continue
        _, data = load(os.path.join(ROOT, "scenes", "reference", e["file"]), tuple(e["resolution"]))
        t0 = time.time()
        frame = render(data, ctx=ctx)
        print(f"| {e['name']} | {e['resolution'][0]}x{e['resolution'][1]} | {frame.cut_short} | {frame.fragments} | "
              f"{time.time() - t0:.0f} |", flush=True)
    print(f"driver: {ctx.info.get('GL_RENDERER', 'unknown')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
