"""Command line: ``mitsuba-fabric render|compare ...`` (see ``mitsuba-fabric -h``)."""
from __future__ import annotations

import argparse
import os
import sys
import time

from .jobs.arguments import positive, resolution


def _add_render(sub):
    p = sub.add_parser("render", help="render a scene to OUT.exr (+ AOV layers, variance) and OUT.png",
                       description="Render SCENE.xml in passes with a progress bar; writes OUT.exr (RGB, "
                       "per-pixel variance of the mean, AOVs depth/normal/yarn_index/component/sdf_steps "
                       "sampled at pixel centres) and an sRGB OUT.png preview, and prints the wall time.")
    p.add_argument("scene", help="Mitsuba scene XML")
    p.add_argument("-o", "--output", default="out", help="output path without extension (default: out)")
    p.add_argument("--spp", type=positive, help="samples per pixel (default: the scene's sampler)")
    p.add_argument("--passes", type=positive, help="independent passes (default: min(spp, 8)); >= 2 gives a variance layer")
    p.add_argument("--resolution", type=resolution, help="film size WxH (default: the scene's film)")
    p.add_argument("--variant", help="Mitsuba variant (default: cuda_ad_rgb if a GPU is usable, else llvm_ad_rgb)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("-D", dest="defines", action="append", default=[], metavar="NAME=VALUE",
                   help="set a scene <default> parameter, e.g. -D spp=64")
    p.set_defaults(func=cmd_render)


def _defines(items):
    out = {}
    for it in items:
        if "=" not in it:
            raise SystemExit(f"error: -D expects NAME=VALUE, got {it!r}")
        k, v = it.split("=", 1)
        out[k.strip()] = v.strip()
    return out


def cmd_render(args) -> int:
    import mitsuba_fabric as mf
    from .model.errors import FabricError
    from mitsuba_fabric.imageio import write_exr, write_png_srgb

    variant = args.variant or mf.default_variant()
    try:
        mf.set_variant(variant)
    except (FabricError, RuntimeError) as e:
        print(f"error: --variant {variant}: {e}", file=sys.stderr)
        return 2
    from .jobs import render as R

    out = args.output[:-4] if args.output.lower().endswith(".exr") else args.output
    out_dir = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(out_dir):
        print(f"error: output directory does not exist: {out_dir}", file=sys.stderr)
        return 2
    t_start = time.perf_counter()
    try:
        scene = R.load_scene(args.scene, args.resolution, **_defines(args.defines))
        spp = args.spp or scene.sensors()[0].sampler().sample_count()
        result = R.render_passes(scene, spp, args.passes, args.seed, progress=not args.no_progress)
        aovs = R.pixel_centre_aovs(scene)
    except FabricError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    wall = time.perf_counter() - t_start
    layers = {"rgb": result.rgb}
    if result.variance is not None:
        layers["variance"] = result.variance[..., :3]
    layers.update({k: v for k, v in aovs.items() if k != "exhausted"})   # unresolved rays: component 3
    steps_channel = "sdf_steps.Y" if "sdf_steps.Y" in result.channels else None
    mean_steps = float(result.layer(steps_channel).mean()) if steps_channel else float(aovs["sdf_steps"].mean())
    h, w = result.rgb.shape[:2]
    meta = {"scene": os.path.abspath(args.scene), "spp": result.spp, "passes": result.passes,
            "seed": args.seed, "variant": variant, "resolution": f"{w}x{h}",
            "render_seconds": f"{result.seconds:.3f}", "wall_seconds": f"{wall:.3f}",
            "mean_sdf_steps_per_camera_ray": f"{mean_steps:.3f}",
            "variance_dof": str(result.passes - 1),
            "unresolved_rays": " ".join(f"{k}={v}" for k, v in result.budget_exhausted.items())} | R.versions()
    write_exr(out + ".exr", layers, {k: str(v) for k, v in meta.items()})
    write_png_srgb(out + ".png", result.rgb)
    print(f"wrote {out}.exr and {out}.png ({w}x{h}, {result.spp} spp in {result.passes} passes, {variant})")
    print(f"render time {result.seconds:.2f} s (wall time {wall:.2f} s incl. loading and compilation); "
          f"mean SDF steps per camera ray {mean_steps:.2f}")
    ex = result.budget_exhausted
    print(f"rays out of step budget (unresolved, taken as passing through the fabric): camera {ex['camera']}, "
          f"bounce {ex['bounce']}, shadow {ex['shadow']}")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="mitsuba-fabric",
                                     description="Physically based reference renderer for woven fabrics.")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_render(sub)
    try:
        from mitsuba_fabric.oracle.compare import add_subparser as add_compare
        add_compare(sub)
    except ImportError:
        pass
    from .jobs.reference.cli import add_subparsers as add_reference_commands
    add_reference_commands(sub)
    from .jobs.export import add_subparser as add_export
    add_export(sub)
    from mitsuba_fabric.realtime.cli import add_subparsers as add_realtime_commands
    add_realtime_commands(sub)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
