"""Benchmark: sphere-tracing steps per camera ray on the stiff cases of the stability suite
(prints figures; not a test).

    python benchmarks/stiff_steps.py [CASE ...]      # default: twist_radius_10 fibres_64 flat_ribbon

For each case's own small scene and view (``mitsuba_fabric.jobs.reference.stability``), the
pixel-centre ``sdf_steps`` AOV of the camera rays at the integrator's default settings and with
no pixel footprint (exact hits only): mean,
99th percentile, max, the fraction of rays that spent the sphere-tracing budget (``max_steps``;
the tracer then sign-marches where it has that fallback) and of unresolved rays.
"""
from __future__ import annotations

import sys

import numpy as np

# the ``component`` AOV of a camera ray that spent every budget without an answer (where the
# tracer reports such rays; never a yarn component)
COMPONENT_UNRESOLVED = 3


def main(names):
    import mitsuba_fabric as mf
    mf.set_variant("llvm_ad_rgb")
    try:
        from mitsuba_fabric.jobs.reference import stability as S
        from mitsuba_fabric.plugins.integrator import tracer_settings
        budget = None
    except ImportError:                      # older layout
        from mitsuba_fabric.reference import stability as S
        tracer_settings, budget = None, 512
    for name in names:
        case = S.CASES_BY_NAME[name]
        cam = S._cam(case.view, (0.0, 0.0, 0.0))
        scene = S.load(S.scene_xml(case, S.fabric_xml(case, case.counts), [cam]))
        max_steps = budget or tracer_settings(scene).max_steps
        for label, settings in (("default settings", {}), ("footprint 0", {"footprint": 0.0})):
            aovs = S.trace_aovs(scene, **settings)
            steps, hit = aovs["sdf_steps"], aovs["yarn_index"] >= 0
            unresolved = np.mean(aovs["component"] == COMPONENT_UNRESOLVED) * 100
            print(f"{name:18s} {label:17s} {case.res[0]}x{case.res[1]} px  steps/camera ray mean "
                  f"{steps.mean():6.1f}  p99 {np.percentile(steps, 99):6.0f}  max {steps.max():6.0f}  "
                  f"sphere-tracing budget ({max_steps}) spent {np.mean(steps >= max_steps) * 100:.2f} %  "
                  f"unresolved {unresolved:.2f} %  yarn coverage {hit.mean() * 100:.0f} %", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:] or ["twist_radius_10", "fibres_64", "flat_ribbon"])
