"""Benchmark: the SDF fabric against the same fibres as native Mitsuba curves (prints figures).

    python benchmarks/vs_native_curves.py [--yarns 128] [--resolution 192] [--spp 16] [--repeats 3]
                                          [--samples-per-pass N] [--only fabric|curves]
                                          [--markdown] [--code PATH]

A plain weave of N x N yarns (3 plies x 6 fibres, ply orbit 0.22 mm, fibre orbit 0.09 mm, fibre
radius 0.07 mm, ply twist 0.5 turn/mm S, fibre twist 1.25 turn/mm Z, crimp 0.38 mm, spacing 1 mm),
diffuse BSDF (reflectance 0.5), constant environment (radiance 1), camera at (0, -6, 6) mm looking
at the centre, fov 40, max_depth 4, rendered

* as ``fabric`` + ``fabric_path`` (footprint 0, AOVs off), and
* as the fibres exported by ``mitsuba-fabric export`` (:mod:`mitsuba_fabric.jobs.export`), native
  ``bsplinecurve`` + ``path``,

each in its own process (peak RSS is per process), one warm-up render (kernel compilation, BVH)
then ``--repeats`` timed renders; prints the median µs per sample (wall clock, and process CPU
time over all threads: the steadier figure on a shared machine), peak RSS, the time ratios and
both image means; ``--markdown`` also prints the run as a row of the table in
docs/performance.md (the commit, CPU and load average in its first cell); ``--code PATH`` renders the
fabric side with the package of another checkout (a before row on the same machine). The images differ by the geometric difference of the two models: curves have round
sections normal to the curve (the field's sections are vertical), their radius is the equal-area
radius (no difference here: round yarns, no compression), the curve passes through the sampled
axis only to O(h^4), and the field is traced to a hit threshold; so the means agree to a few per
cent, not to noise.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time

FABRIC = """<scene version="3.0.0">
    <integrator type="{integrator}">
        <integer name="max_depth" value="4"/>
        {integrator_params}
    </integrator>
    <sensor type="perspective">
        <float name="fov" value="40"/>
        <transform name="to_world"><lookat origin="0, -6, 6" target="0, 0, 0" up="0, 0, 1"/></transform>
        <sampler type="independent"><integer name="sample_count" value="{spp}"/></sampler>
        <film type="hdrfilm"><integer name="width" value="{res}"/><integer name="height" value="{res}"/>
            <rfilter type="box"/></film>
    </sensor>
    {shape}
    <emitter type="constant"><rgb name="radiance" value="1"/></emitter>
</scene>
"""

FABRIC_SHAPE = """<shape type="fabric">
        <integer name="warp.count" value="{n}"/><float name="warp.spacing" value="1"/>
        <string name="warp.yarns" value="y"/>
        <integer name="weft.count" value="{n}"/><float name="weft.spacing" value="1"/>
        <string name="weft.yarns" value="y"/>
        <string name="weave" value="plain"/><float name="crimp" value="0.38"/>
        <float name="y.radius" value="0.38"/>
        <integer name="y.plies" value="3"/><float name="y.ply_radius" value="0.16"/>
        <float name="y.ply_twist" value="0.5"/>
        <integer name="y.fibres" value="6"/><float name="y.fibre_radius" value="0.07"/>
        <float name="y.fibre_twist" value="-1.25"/>
        <bsdf type="diffuse" name="y.bsdf"><rgb name="reflectance" value="0.5"/></bsdf>
    </shape>"""

CURVES_SHAPE = """<shape type="bsplinecurve">
        <string name="filename" value="{path}"/>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.5"/></bsdf>
    </shape>"""


def scene_text(kind, args, curves_path=None):
    if kind == "fabric":
        # (other benchmarks build this scene from a namespace of spp, resolution and yarns only)
        per_pass, wave = getattr(args, "samples_per_pass", 0), getattr(args, "wave_samples", 0)
        passes = f'<integer name="samples_per_pass" value="{per_pass}"/>' if per_pass else ""
        passes += f'<integer name="wave_samples" value="{wave}"/>' if wave else ""
        return FABRIC.format(integrator="fabric_path",
                             integrator_params='<float name="footprint" value="0"/><boolean name="aovs" value="false"/>'
                             + passes,
                             spp=args.spp, res=args.resolution, shape=FABRIC_SHAPE.format(n=args.yarns))
    return FABRIC.format(integrator="path", integrator_params="", spp=args.spp, res=args.resolution,
                         shape=CURVES_SHAPE.format(path=curves_path))


def worker(args):
    import mitsuba_fabric as mf
    mi = mf.set_variant(args.variant)
    import numpy as np
    with open(args.worker_scene) as f:
        text = f.read()
    t = time.perf_counter()
    scene = mi.load_string(text)
    load = time.perf_counter() - t
    t = time.perf_counter()
    np.array(mi.render(scene, spp=args.spp, seed=0))
    first = time.perf_counter() - t
    times, cpu, means = [], [], []
    for k in range(args.repeats):
        t, c = time.perf_counter(), time.process_time()
        img = np.array(mi.render(scene, spp=args.spp, seed=k + 1))
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
        means.append(float(img[..., :3].mean()))
    samples = args.resolution ** 2 * args.spp
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    print(json.dumps({"us_per_sample": statistics.median(times) / samples * 1e6, "times": times,
                      "cpu_us_per_sample": statistics.median(cpu) / samples * 1e6,
                      "load_s": load, "first_s": first, "peak_rss": rss, "mean": statistics.mean(means),
                      "means": means}))


def run_worker(kind, path, args):
    cmd = [sys.executable, os.path.abspath(__file__), "--worker", kind, "--worker-scene", path,
           "--spp", str(args.spp), "--resolution", str(args.resolution), "--repeats", str(args.repeats),
           "--variant", args.variant]
    # the fabric side imports the package of --code (the curves side is this checkout's, always)
    env = dict(os.environ, PYTHONPATH=args.code) if kind == "fabric" and args.code else None
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env).stdout
    # (the last JSON object: with samples_per_pass Mitsuba also logs warnings on stdout)
    line = [line for line in out.splitlines() if "{" in line][-1]
    return json.loads(line[line.index("{"):])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--yarns", type=int, default=128)
    ap.add_argument("--resolution", type=int, default=192)
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--variant", default="llvm_ad_rgb")
    ap.add_argument("--samples-per-pass", type=int, default=0,
                    help="the fabric side's integrator renders in passes of this many spp (Mitsuba's "
                         "samples_per_pass; its state is bounded by one pass); 0: one pass")
    ap.add_argument("--wave-samples", type=int, default=0,
                    help="fabric_path's wave_samples (most samples traced at once); 0: its default")
    ap.add_argument("--only", choices=["fabric", "curves"], help="run one side only")
    ap.add_argument("--markdown", action="store_true",
                    help="also print the run as a row of the table in docs/performance.md")
    ap.add_argument("--code", help="a checkout whose package renders the fabric side (an older commit, for a "
                                   "before row on the same machine); default: this checkout")
    ap.add_argument("--worker", choices=["fabric", "curves"], help=argparse.SUPPRESS)
    ap.add_argument("--worker-scene", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.code:
        args.code = os.path.abspath(args.code)
        if not os.path.isdir(os.path.join(args.code, "mitsuba_fabric")):
            raise SystemExit(f"vs_native_curves: --code {args.code}: no mitsuba_fabric package there")
    if args.worker:
        return worker(args)
    import mitsuba_fabric as mf
    with tempfile.TemporaryDirectory() as tmp:
        fabric_xml = os.path.join(tmp, "fabric.xml")
        with open(fabric_xml, "w") as f:
            f.write(scene_text("fabric", args))
        results = {}
        if args.only != "curves":
            results["fabric"] = run_worker("fabric", fabric_xml, args)
        if args.only != "fabric":
            curves = os.path.join(tmp, "fibres.txt")
            t = time.perf_counter()
            subprocess.run([sys.executable, "-m", "mitsuba_fabric.cli", "export", fabric_xml, "-o", curves],
                           check=True, capture_output=True)
            export_s = time.perf_counter() - t
            curves_xml = os.path.join(tmp, "curves.xml")
            with open(curves_xml, "w") as f:
                f.write(scene_text("curves", args, curves))
            results["curves"] = run_worker("curves", curves_xml, args)
    print(f"{args.yarns}x{args.yarns} plain weave, 3 plies x 6 fibres, {args.resolution}x{args.resolution} px, "
          f"{args.spp} spp" + (f" (fabric: passes of {args.samples_per_pass} spp)" if args.samples_per_pass else "")
          + (f" (fabric: waves of {args.wave_samples} samples)" if args.wave_samples else "")
          + f", max_depth 4, {args.variant}, median of {args.repeats} warm renders "
          f"(mitsuba-fabric {getattr(mf, '__version__', '?')})")
    names = {"fabric": "fabric + fabric_path (footprint 0, aovs off)",
             "curves": "native bsplinecurve (exported fibres) + path"}
    for k, r in results.items():
        print(f"  {names[k]:48s} {r['us_per_sample']:7.2f} us/sample ({r['cpu_us_per_sample']:7.2f} CPU)   "
              f"peak RSS {r['peak_rss'] / 1e9:5.2f} GB   "
              f"image mean {r['mean']:.4f}   (load {r['load_s']:.1f} s, first render {r['first_s']:.1f} s)")
    if len(results) == 2:
        print(f"  curves export: {export_s:.1f} s")
        f, c = results["fabric"], results["curves"]
        print(f"  time ratio fabric / curves: {f['us_per_sample'] / c['us_per_sample']:.2f}x wall, "
              f"{f['cpu_us_per_sample'] / c['cpu_us_per_sample']:.2f}x CPU time   "
              f"image mean difference {(f['mean'] - c['mean']) / c['mean'] * 100:+.2f} %")
    if args.markdown:
        print(markdown_row(args, results))


def markdown_row(args, results) -> str:
    """The run as a row of docs/performance.md's table (a side not run is a dash)."""
    from mitsuba_fabric.jobs.provenance import git_commit, machine
    options = [f"--{k.replace('_', '-')} {getattr(args, k)}" for k in ("samples_per_pass", "wave_samples")
               if getattr(args, k)] + [f"--repeats {args.repeats}"] + (["--only " + args.only] if args.only else [])
    if args.code:
        options.append("--code <before>")
        commit = subprocess.run(["git", "-C", args.code, "rev-parse", "HEAD"], capture_output=True,
                                text=True).stdout.strip() or "unknown"
    else:
        commit = git_commit() or "unknown"
    simd = _simd()
    label = (f"main at {commit[:7]}{' (uncommitted changes)' if commit.endswith('-dirty') else ''}, {machine()}"
             f"{', ' + simd if simd else ''}, load average {os.getloadavg()[0]:.1f} (`{' '.join(options)}`)")
    f, c = results.get("fabric"), results.get("curves")

    def cell(r, fmt):
        return fmt(r) if r else "–"
    times = [cell(r, lambda r: f"{r['us_per_sample']:.2f} ({r['cpu_us_per_sample']:.2f})") for r in (f, c)]
    ratio = (f"{f['us_per_sample'] / c['us_per_sample']:.2f}× ({f['cpu_us_per_sample'] / c['cpu_us_per_sample']:.2f}×)"
             if f and c else "–")
    rss = " / ".join(cell(r, lambda r: f"{r['peak_rss'] / 1e9:.2f}") for r in (f, c)) + " GB"
    means = " / ".join(cell(r, lambda r: f"{r['mean']:.4f}") for r in (f, c))
    if f and c:
        means += f" ({(f['mean'] - c['mean']) / c['mean'] * 100:+.2f} %)"
    return f"| {label} | {times[0]} | {times[1]} | {ratio} | {rss} | {means} |"


def _simd() -> str:
    """The widest x86 vector extension the CPU has (Dr.Jit's LLVM packets follow it)."""
    try:
        with open("/proc/cpuinfo") as f:
            flags = next((ln.split(":", 1)[1].split() for ln in f if ln.startswith("flags")), [])
    except OSError:
        return ""
    return "AVX-512" if "avx512f" in flags else "AVX2" if "avx2" in flags else ""


if __name__ == "__main__":
    main()
