"""``mitsuba-fabric realtime`` (headless render with the GLSL port) and ``mitsuba-fabric viewer``
(self-contained WebGL2 page)."""
from __future__ import annotations

import argparse
import os
import sys

from .glsl_field import DEFECTS


def _resolution(text):
    from ..jobs.arguments import resolution
    return resolution(text)


def _frames(text):
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--frames must be an integer in [1, 10000], got {text!r}")
    if not 1 <= v <= 10000:
        raise argparse.ArgumentTypeError(f"--frames must be an integer in [1, 10000], got {v}")
    return v


def _footprint(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--footprint must be a number in [0, 16], got {text!r}")
    if not 0.0 <= v <= 16.0:
        raise argparse.ArgumentTypeError(f"--footprint must be a number in [0, 16], got {v}")
    return v


def _ao_rays(text):
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--ao-rays must be an integer in [0, 64], got {text!r}")
    if not 0 <= v <= 64:
        raise argparse.ArgumentTypeError(f"--ao-rays must be an integer in [0, 64], got {v}")
    return v


def add_subparsers(sub):
    p = sub.add_parser("realtime", help="render SCENE.xml with the GLSL real-time port (headless OpenGL)",
                       description="Render the scene's own sensor with the generated GLSL sphere tracer "
                       "(OpenGL 3.3 through EGL; Mesa llvmpipe without a GPU). Writes OUT.exr (rgb, depth, "
                       "normal, yarn_index, component, sdf_steps) and OUT.png; prints ms per frame (median).")
    p.add_argument("scene", help="Mitsuba scene XML")
    p.add_argument("-o", "--output", default="out", help="output path without extension (default: out)")
    p.add_argument("--resolution", type=_resolution, help="film size WxH (default: the scene's film)")
    p.add_argument("--frames", type=_frames, default=1, help="frames to draw (timing: median; default 1)")
    p.add_argument("--footprint", type=_footprint, default=None,
                   help="pixel-footprint factor of the hit test, divided by the field's Lipschitz factor "
                        "(default: the scene integrator's 'footprint'; 0 = exact geometry)")
    p.add_argument("--ao-rays", type=_ao_rays, default=None,
                   help="ambient-occlusion rays per shaded point, 0-64 (default 8)")
    p.add_argument("--defect", action="append", default=[], choices=sorted(DEFECTS),
                   help="plant a port defect (for testing the oracle)")
    p.add_argument("-D", dest="defines", action="append", default=[], metavar="NAME=VALUE",
                   help="set a scene <default> parameter")
    p.set_defaults(func=cmd_realtime)
    try:
        from .viewer import add_subparser as add_viewer
        add_viewer(sub)
    except ImportError:
        pass


def cmd_realtime(args) -> int:
    from .. import FabricError
    from ..imageio import write_exr, write_png_srgb
    out = args.output[:-4] if args.output.lower().endswith(".exr") else args.output
    out_dir = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(out_dir):
        print(f"error: output directory does not exist: {out_dir}", file=sys.stderr)
        return 2
    try:
        from .scene_data import load
        _, data = load(args.scene, args.resolution, args.defines)
        from .renderer import render
        frame = render(data, frames=args.frames, defects=args.defect, footprint=args.footprint,
                       ao_rays=args.ao_rays)
    except FabricError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    h, w = frame.rgb.shape[:2]
    fp = data.footprint if args.footprint is None else args.footprint
    meta = {"scene": os.path.abspath(args.scene), "renderer": f"mitsuba-fabric realtime ({frame.renderer})",
            "resolution": f"{w}x{h}", "frames": str(len(frame.ms)), "ms_per_frame_median": f"{frame.ms_median:.3f}",
            "footprint": f"{fp:g}", "defects": ",".join(args.defect) or "none"}
    write_exr(out + ".exr", frame.layers(), meta)
    write_png_srgb(out + ".png", frame.rgb)
    print(f"wrote {out}.exr and {out}.png ({w}x{h}, {frame.renderer})")
    print(f"{frame.ms_median:.2f} ms per frame (median of {len(frame.ms)})")
    return 0
