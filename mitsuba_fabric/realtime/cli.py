"""``mitsuba-fabric realtime`` (headless render with the GLSL port) and ``mitsuba-fabric viewer``
(self-contained WebGL2 page)."""
from __future__ import annotations

import os
import sys

from ..jobs.arguments import float_in, int_in, resolution
from ..model.settings import SETTINGS
from .fabric_code import DEFECTS


#: Frames one ``realtime`` call may time (a median of more says nothing new; bounds a typo's run time).
MAX_FRAMES = 10000
#: Ambient-occlusion rays per shaded point (beyond 64 the estimate's noise is below 8-bit steps).
MAX_AO_RAYS = 64
#: shadow rays per area light at most (beyond 256 the lattice's error is below the references' noise)
MAX_LIGHT_SAMPLES = 256
#: subpixel samples per axis at most (K x K per pixel)
MAX_SUPERSAMPLE = 16
_FOOTPRINT = SETTINGS["footprint"]      # the same range as the integrator's parameter


def add_subparsers(sub):
    p = sub.add_parser("realtime", help="render SCENE.xml with the GLSL real-time port (headless OpenGL)",
                       description="Render the scene's own sensor with the generated GLSL sphere tracer "
                       "(OpenGL 3.3 through EGL; Mesa llvmpipe without a GPU). Writes OUT.exr (rgb, depth, "
                       "normal, yarn_index, component, sdf_steps) and OUT.png; prints ms per frame (median).")
    p.add_argument("scene", help="Mitsuba scene XML")
    p.add_argument("-o", "--output", default="out", help="output path without extension (default: out)")
    p.add_argument("--resolution", type=resolution, help="film size WxH (default: the scene's film)")
    p.add_argument("--crop", metavar="X,Y,W,H", help="render only this window of the film (pixels; "
                   "y = 0 the top row), for a comparison with compare --crop")
    p.add_argument("--frames", type=int_in(1, MAX_FRAMES, "a frame count"), default=1, help="frames to draw (timing: median; default 1)")
    p.add_argument("--footprint", type=float_in(_FOOTPRINT.lo, _FOOTPRINT.hi, "a footprint factor", closed=True), default=None,
                   help="pixel-footprint factor of the hit test, divided by the field's Lipschitz factor "
                        "(default: the scene integrator's 'footprint'; 0 = exact geometry)")
    p.add_argument("--supersample", type=int_in(1, MAX_SUPERSAMPLE, "a subpixel count per axis"), default=1,
                   help="K: antialias with K x K subpixel samples per pixel (the box filter; AOVs stay pixel centres)")
    p.add_argument("--ao-rays", type=int_in(0, MAX_AO_RAYS, "a ray count"), default=None,
                   help="ambient-occlusion rays per shaded point, 0-64 (default 8)")
    p.add_argument("--light-samples", type=int_in(1, MAX_LIGHT_SAMPLES, "a shadow-ray count"), default=None,
                   help="shadow rays per area light and shaded point, 1-256 (default 8)")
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
    from ..imageio import parse_window
    try:
        crop = parse_window(args.crop) if args.crop else None
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    try:
        from .scene_data import load
        _, data = load(args.scene, args.resolution, args.defines)
        from .renderer import render
        frame = render(data, frames=args.frames, defects=args.defect, footprint=args.footprint,
                       ao_rays=args.ao_rays, supersample=args.supersample,
                       light_samples=args.light_samples, crop=crop)
    except FabricError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    h, w = frame.rgb.shape[:2]
    fp = data.footprint if args.footprint is None else args.footprint
    meta = {"scene": os.path.abspath(args.scene), "renderer": f"mitsuba-fabric realtime ({frame.renderer})",
            "resolution": f"{w}x{h}", "frames": str(len(frame.ms)), "ms_per_frame_median": f"{frame.ms_median:.3f}",
            "footprint": f"{fp:g}", "defects": ",".join(args.defect) or "none",
            "supersample": str(args.supersample), "crop": args.crop or "none"}
    meta["fragments_cut_short"] = str(frame.cut_short)
    write_exr(out + ".exr", frame.layers(), meta)
    write_png_srgb(out + ".png", frame.rgb)
    print(f"wrote {out}.exr and {out}.png ({w}x{h}, {frame.renderer})")
    if frame.cut_short:
        print(f"warning: realtime: {frame.cut_short_warning()}", file=sys.stderr)
    print(f"{frame.ms_median:.2f} ms per frame (median of {len(frame.ms)})")
    return 0
