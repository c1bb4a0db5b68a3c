"""The real-time port on the lit reference scenes (an area light, a constant sky, paths of up to
eight vertices), judged against the committed references by ``compare --profile realtime`` with
the profile's thresholds unchanged, in a window of the reference at its own resolution
(``realtime --crop``, antialiased with ``--supersample 2``). The whole frames are in
docs/realtime.md (``python scripts/realtime_reference_table.py``). Needs an OpenGL 3.3 context (EGL,
Mesa llvmpipe)."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

import moderngl  # noqa: F401  (a hard dependency: the port cannot run without it)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SUPERSAMPLE = 2
#: the window of the default scene the fast suite judges: its centre, 64 x 48 of 256 x 192
#: (silk, the gilt strip and the shadows between yarns)
DEFAULT_WINDOW = (96, 72, 64, 48)


def _catalog() -> dict:
    with open(os.path.join(ROOT, "scenes", "reference", "catalog.json")) as f:
        return {e["name"]: e for e in json.load(f)["scenes"]}


LIT = sorted(n for n, e in _catalog().items() if e["lighting"] == "path")




def judge_window(ctx, name, window, defects=()):
    """The port's render of ``window`` of the reference scene ``name`` at the reference's
    resolution, compared with the same window of the committed reference."""
    from mitsuba_fabric.imageio import Layers, read_image
    from mitsuba_fabric.oracle.compare import compare_with_profile
    from mitsuba_fabric.realtime.renderer import render
    from mitsuba_fabric.realtime.scene_data import load
    entry = _catalog()[name]
    _, data = load(os.path.join(ROOT, "scenes", "reference", entry["file"]), tuple(entry["resolution"]))
    frame = render(data, defects=defects, supersample=SUPERSAMPLE, crop=window, ctx=ctx)
    ref = read_image(os.path.join(ROOT, "reference_images", f"{name}.exr"))
    return compare_with_profile(Layers(frame.layers()), ref, "realtime", crop=window)


def test_port_passes_the_profile_on_the_lit_default_scene(gl_ctx):
    rep = judge_window(gl_ctx, "default", DEFAULT_WINDOW)
    print(rep.summary())
    assert rep.passed, rep.summary()


@pytest.mark.parametrize("defect", ["no_bounce", pytest.param("ambient_cosine", marks=pytest.mark.slow)])
def test_lit_scene_defect_is_flagged(gl_ctx, defect):
    """Light the port leaves out or occludes wrongly fails the profile on the same window:
    no indirect light; ambient occlusion by cosine rays for the glossy lobes too (the port's
    former ambient model)."""
    rep = judge_window(gl_ctx, "default", DEFAULT_WINDOW, (defect,))
    print(f"{defect}: " + ", ".join(f"{c.name} = {c.value:.3g}" for c in rep.failed_checks))
    assert not rep.passed, f"{defect} not flagged:\n" + rep.summary()


@pytest.mark.slow
@pytest.mark.parametrize("name", LIT)
def test_port_passes_the_profile_in_each_lit_scenes_ci_window(gl_ctx, name):
    """Every lit scene, in the window its regression check renders (the catalogue's CI crop)."""
    x, y, w, h = _catalog()[name]["check"]["crop"]
    rep = judge_window(gl_ctx, name, (x, y, w, h))
    print(name, rep.summary())
    assert rep.passed, rep.summary()


def test_light_samples_converge_the_area_light(gl_ctx):
    """``--light-samples N`` reaches the shading: against 32 shadow rays per area light, 8 rays
    leave much less error than 1 (a stratified lattice: at least the 1/sqrt(N) of independent
    samples, 0.35, expected; gated at 0.7). Planted: an area light drawn as its centre point
    gives the same image for every N."""
    import numpy as np
    from mitsuba_fabric.realtime.renderer import render
    from mitsuba_fabric.realtime.scene_data import load
    entry = _catalog()["default"]
    _, data = load(os.path.join(ROOT, "scenes", "reference", entry["file"]), tuple(entry["resolution"]))
    window = (112, 84, 16, 12)

    def rgb(n, defects=()):
        return np.asarray(render(data, defects=defects, ao_rays=0, light_samples=n, crop=window,
                                 ctx=gl_ctx).layers()["rgb"], np.float64)

    truth = rgb(32)
    err = [np.sqrt(np.mean((rgb(n) - truth) ** 2)) for n in (1, 8)]
    print("rms error at 1 and 8 light samples:", err)
    assert err[1] < 0.7 * err[0]
    one, eight = rgb(1, ("area_as_point",)), rgb(8, ("area_as_point",))
    assert np.sqrt(np.mean((eight - one) ** 2)) < 0.1 * err[0]


def test_fragments_the_loop_limit_cut_short_are_counted(gl_ctx, tmp_path):
    """llvmpipe ends every loop of a fragment once it has run 65535 loop iterations in all, so
    a pixel with many queries silently loses the light of its last ones. The shader's last loop
    detects it: ``Frame.cut_short`` counts those fragments, which ``mitsuba-fabric realtime``
    prints as a warning and records in the EXR header. Planted: 32 ambient rays on the metal
    strip of espolin_section's section window, where 24 of the 64 pixels are cut short on
    llvmpipe; at the default 8 the same window has none."""
    from mitsuba_fabric.realtime.renderer import render
    from mitsuba_fabric.realtime.scene_data import load
    if "llvmpipe" not in gl_ctx.info.get("GL_RENDERER", ""):
        pytest.skip("a driver without llvmpipe's loop limit")
    entry = _catalog()["espolin_section"]
    scene = os.path.join(ROOT, "scenes", "reference", entry["file"])
    _, data = load(scene, tuple(entry["resolution"]))
    window = (120, 100, 8, 8)
    assert render(data, crop=window, ctx=gl_ctx).cut_short == 0
    many = render(data, ao_rays=32, crop=window, ctx=gl_ctx)
    assert many.cut_short > 0 and "loop limit" in many.cut_short_warning()
    # the CLI: one warning line naming the count, and the count in the EXR header
    out = tmp_path / "cut"
    r = subprocess.run([sys.executable, "-m", "mitsuba_fabric.cli", "realtime", scene, "-o", str(out),
                        "--resolution", "x".join(map(str, entry["resolution"])), "--ao-rays", "32",
                        "--crop", ",".join(map(str, window))], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    warnings = [line for line in r.stderr.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and f"{many.cut_short} of {many.fragments} fragments" in warnings[0]
    from mitsuba_fabric.imageio import read_exr
    assert read_exr(str(out) + ".exr").metadata["fragments_cut_short"] == str(many.cut_short)
