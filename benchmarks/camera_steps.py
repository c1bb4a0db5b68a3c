"""Benchmark: mean sphere-tracing steps per camera ray on the scene of ``vs_native_curves.py``
(prints figures; not a test). The step count is the machine-independent part of the tracing cost;
the CPU time per sample (median of 3 warm renders with AOVs off, process CPU time of all threads)
is the rest of it, field evaluations of the hits included.

    python benchmarks/camera_steps.py [--res 64] [--spp 4] [--omegas 0.95,1.6]

``--omegas`` sets the tracer's over-relaxation factor for each run (module constant
``OVER_RELAXATION``; a value <= the relaxation 0.95 turns it off), where the tracer has one.
"""
from __future__ import annotations

import argparse
import os
import statistics
import time
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))


def main():
    import mitsuba_fabric as mf
    mi = mf.set_variant("llvm_ad_rgb")
    import vs_native_curves as bench
    ap = argparse.ArgumentParser()
    ap.add_argument("--res", type=int, default=64)
    ap.add_argument("--spp", type=int, default=4)
    ap.add_argument("--omegas", default="1.6")
    a = ap.parse_args()
    try:
        import mitsuba_fabric.tracing.sphere_trace as st
    except ImportError:
        st = None
    text = bench.scene_text("fabric", argparse.Namespace(spp=a.spp, resolution=a.res, yarns=128))
    aov = text.replace('<boolean name="aovs" value="false"/>', "")
    for om in [float(x) for x in a.omegas.split(",")]:
        if st is not None and hasattr(st, "OVER_RELAXATION"):
            st.OVER_RELAXATION = om
        scene = mi.load_string(text)
        mi.render(scene, spp=a.spp, seed=0)       # kernel compilation
        cpu = []
        for k in range(3):
            c = time.process_time()
            mi.render(scene, spp=a.spp, seed=k + 1)
            cpu.append(time.process_time() - c)
        us = statistics.median(cpu) / (a.res * a.res * a.spp) * 1e6
        img = np.array(mi.render(mi.load_string(aov), spp=a.spp, seed=0))
        steps = img[..., -1]
        print(f"omega {om}: camera steps mean {steps.mean():.1f} max {steps.max():.0f} "
              f"img mean {img[..., :3].mean():.4f}   {us:.2f} CPU us/sample", flush=True)


if __name__ == "__main__":
    main()
