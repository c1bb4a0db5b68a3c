"""Benchmark: render time and SDF steps of the default scene (prints figures; not a test).

    python benchmarks/default_scene.py [--repeats 3] [--spp N] [--resolution WxH]

Reports the median over repeats of the render time (kernel compilation excluded: one warm-up
render first), samples per second, and the mean sphere-tracing steps per camera ray (the
integrator's film-averaged sdf_steps channel).
"""
from __future__ import annotations

import argparse
import os
import statistics
import time

import mitsuba_fabric as mf

HERE = os.path.dirname(os.path.abspath(__file__))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", default=os.path.join(HERE, "..", "scenes", "default.xml"))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--spp", type=int)
    ap.add_argument("--resolution")
    ap.add_argument("--variant", default=None)
    args = ap.parse_args()
    variant = args.variant or mf.default_variant()
    mi = mf.set_variant(variant)
    import numpy as np

    from mitsuba_fabric.jobs.render import film_channels, load_scene
    res = tuple(int(v) for v in args.resolution.split("x")) if args.resolution else None
    scene = load_scene(args.scene, res)
    spp = args.spp or scene.sensors()[0].sampler().sample_count()
    t = time.perf_counter()
    np.array(mi.render(scene, spp=spp, seed=0))          # warm-up: compiles the kernel
    compile_and_first = time.perf_counter() - t
    times, cpu, steps = [], [], []
    for k in range(args.repeats):
        t, c = time.perf_counter(), time.process_time()
        img = np.array(mi.render(scene, spp=spp, seed=k + 1))
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
        channels = film_channels(scene)
        steps.append(float(img[..., channels.index("sdf_steps.Y")].mean()))
    w, h = scene.sensors()[0].film().crop_size()
    med = statistics.median(times)
    print(f"scene {os.path.relpath(args.scene)}  {w}x{h}  {spp} spp  variant {variant}")
    print(f"first render incl. compilation: {compile_and_first:.2f} s")
    print(f"render time (median of {args.repeats}): {med:.2f} s   [{', '.join(f'{x:.2f}' for x in times)}]")
    print(f"samples per second: {w * h * spp / med / 1e6:.3f} M")
    print(f"process CPU time per sample (median, all threads): {statistics.median(cpu) / (w * h * spp) * 1e6:.2f} us")
    print(f"mean SDF steps per camera ray: {statistics.mean(steps):.2f}")


if __name__ == "__main__":
    main()
