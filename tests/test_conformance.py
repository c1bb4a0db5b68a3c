"""The port conformance suite: ``mitsuba-fabric conformance --port COMMAND`` passes the in-tree port
(antialiased) on every conformance scene and fails each planted radiance defect on every one;
the power of its radiometric gates is checked against each reference without rendering."""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from mitsuba_fabric.jobs import conformance as CF
from mitsuba_fabric.jobs.reference import catalog as C
from mitsuba_fabric.oracle.profiles import profile_thresholds

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ENTRIES = CF.scenes()
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])
PORT = CF.IN_TREE_PORT.replace("{python}", sys.executable)


def power(layers, th) -> dict:
    """The radiometric gates' power on one reference (see oracle/profiles.py, ``conformance``):
    three standard errors of the channel means and of the highlight mean (the reference's own
    noise, from its variance of the pixel mean), and the highlight loss that clipping the
    reference's pixels at 1 makes (a lower bound of a port's clipping, which clips its subpixel
    samples before averaging them)."""
    rgb, var = layers["rgb"], layers["variance"][..., :3]
    channel_se = np.sqrt(var.reshape(-1, 3).sum(0)) / rgb.reshape(-1, 3).sum(0)
    lum, lum_var = rgb @ LUMINANCE, var @ LUMINANCE ** 2
    n = max(1, int(round(th["highlight_fraction"] * lum.size)))
    top = np.argsort(lum.ravel())[-n:]
    highlight_se = np.sqrt(lum_var.ravel()[top].sum()) / lum.ravel()[top].sum()
    clipped = np.minimum(rgb, 1.0) @ LUMINANCE
    clip_loss = 1.0 - clipped.ravel()[top].mean() / lum.ravel()[top].mean()
    return {"channel_3se": float(3 * channel_se.max()), "highlight_3se": float(3 * highlight_se),
            "clip_loss": float(clip_loss)}


def power_ok(p, th) -> list[str]:
    out = []
    if p["channel_3se"] > th["channel_ratio_dev_max"] / 5:
        out.append(f"3 standard errors of a channel mean {p['channel_3se']:.4f} > a fifth of the gate")
    if p["highlight_3se"] > th["highlight_ratio_dev_max"] / 5:
        out.append(f"3 standard errors of the highlight mean {p['highlight_3se']:.4f} > a fifth of the gate")
    if p["clip_loss"] < 2 * th["highlight_ratio_dev_max"]:
        out.append(f"clipping at 1 loses {p['clip_loss']:.3f} of the highlights < twice the gate")
    return out


def test_suite_has_its_scenes():
    assert len(ENTRIES) >= 3
    kinds = set()
    for e in ENTRIES:
        text = open(e.path).read()
        assert 'type="constant"' not in text and 'type="envmap"' not in text, e.name      # no ambient
        assert '<integer name="max_depth" value="2"/>' in text and '<rfilter type="box"/>' in text, e.name
        kinds |= {k for k in ("point", "spot", "directional") if f'<emitter type="{k}"' in text}
        w, h = e.resolution
        assert abs(w / h - 16 / 9) < 0.01, e.name
    assert kinds == {"point", "spot", "directional"}


@pytest.mark.parametrize("entry", ENTRIES, ids=[e.name for e in ENTRIES])
def test_gates_have_the_power_on_each_reference(entry):
    th = profile_thresholds("conformance")
    layers, _ = C.read_reference(entry)
    p = power(layers, th)
    print(entry.name, p)
    assert power_ok(p, th) == []


def test_power_check_fails_for_a_noisier_reference():
    th = profile_thresholds("conformance")
    layers, _ = C.read_reference(ENTRIES[0])
    noisy = dict(layers, variance=layers["variance"] * 1e4)
    assert power_ok(power(noisy, th), th)
    dim = dict(layers, rgb=layers["rgb"] * 0.3)           # highlights below 1: clipping invisible
    assert any("clipping" in m for m in power_ok(power(dim, th), th))


def _cli(*args, timeout=1200):
    return subprocess.run([sys.executable, "-m", "mitsuba_fabric.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


@pytest.fixture(scope="module")
def honest(tmp_path_factory):
    """The in-tree port through the suite's own command line; its images kept."""
    out = tmp_path_factory.mktemp("conformance")
    r = _cli("conformance", "--port", PORT, "--out", str(out), "--json", str(out / "rows.json"))
    return r, out


def test_in_tree_port_passes(honest):
    r, out = honest
    print(r.stdout)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "| scene | checks | measured | result |" in r.stdout
    assert f"{len(ENTRIES)} of {len(ENTRIES)} conformance scenes pass" in r.stdout
    assert "not run: ztest" in r.stdout                    # the profile lists what it did not run
    for e in ENTRIES:
        assert (out / f"{e.name.removeprefix(CF.PREFIX)}.exr").is_file()


def _judge(cand, entry):
    from mitsuba_fabric.oracle.compare import compare_with_profile
    ref, _ = C.read_reference(entry)
    return compare_with_profile(cand, ref, "conformance")


@pytest.mark.parametrize("defect,scale", [("exposure_5", (1.05, 1.05, 1.05)), ("cast_red_5", (1.05, 1.0, 1.0))])
def test_exposure_and_cast_fail_every_scene(honest, defect, scale):
    """The honest port's images scaled as the shader defects scale each subpixel sample (the mean
    of the samples scales with them), on every scene; the shader defects themselves run in
    test_shader_defect_fails."""
    from mitsuba_fabric.imageio import read_exr
    _, out = honest
    for e in ENTRIES:
        cand = read_exr(str(out / f"{e.name.removeprefix(CF.PREFIX)}.exr"))
        cand = dict(cand, rgb=cand["rgb"] * np.array(scale, np.float32))
        report = _judge(cand, e)
        assert not report.passed, f"{defect} passes on {e.name}"
        assert any(c.name == "channel_ratio_dev" and not c.passed for c in report.checks)


def _port_render(entry, defects):
    from mitsuba_fabric.realtime.renderer import render
    from mitsuba_fabric.realtime.scene_data import load
    _, data = load(str(entry.path), entry.resolution)
    return render(data, defects=defects, supersample=4).layers()


SHADER_DEFECTS = ["exposure_5", "cast_red_5", "highlights_clipped", "no_specular", "no_fresnel"]
# the fast suite tries each shader defect on one scene (a different one each); the slow tests on all
FAST_PAIRS = {(d, ENTRIES[k % len(ENTRIES)].name) for k, d in enumerate(SHADER_DEFECTS)}
PAIRS = [pytest.param(d, e, marks=() if (d, e.name) in FAST_PAIRS else pytest.mark.slow, id=f"{d}-{e.name}")
         for d in SHADER_DEFECTS for e in ENTRIES]


@pytest.mark.parametrize("defect,entry", PAIRS)
def test_shader_defect_fails(defect, entry):
    import mitsuba_fabric as mf
    mf.set_variant("llvm_ad_rgb")
    report = _judge(_port_render(entry, (defect,)), entry)
    print(defect, entry.name, [(c.name, round(c.value, 4)) for c in report.checks if not c.passed])
    assert not report.passed, f"{defect} passes on {entry.name}"
    assert any(c.name in ("channel_ratio_dev", "highlight_ratio_dev") and not c.passed for c in report.checks)


def test_a_png_candidate_is_judged_by_radiance_and_says_what_did_not_run(honest, tmp_path):
    from mitsuba_fabric.imageio import read_exr, read_image, write_png_srgb
    _, out = honest
    e = ENTRIES[0]
    png = tmp_path / "c.png"
    write_png_srgb(str(png), read_exr(str(out / f"{e.name.removeprefix(CF.PREFIX)}.exr"))["rgb"])
    r = _cli("compare", str(png), str(C.DEFAULT_OUT / f"{e.name}.exr"), "--profile", "conformance")
    assert "[skip] aov: the geometry checks" in r.stdout, r.stdout
    assert "highlight_ratio_dev" in r.stdout
    assert read_image(str(png)).source_format == "png"


@pytest.mark.parametrize("args,text", [
    (["--port", "true"], "must name {out}"),
    (["--port", "x {out} {res}"], "unknown placeholder"),
    (["--port", "x {out}", "--only", "nope"], "unknown reference scene(s): conformance_nope"),
    (["--port", "x {out}", "--timeout", "0"], "--timeout"),
])
def test_bad_command_lines_are_one_line(args, text):
    r = _cli("conformance", *args)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and text in lines[0], r.stderr


def test_a_failing_port_is_a_failed_row():
    r = _cli("conformance", "--port", "false {out}", "--only", ENTRIES[0].name.removeprefix(CF.PREFIX))
    assert r.returncode == 1 and "FAIL" in r.stdout and "exited with 1" in r.stdout, r.stdout
    r = _cli("conformance", "--port", "true {out}", "--only", ENTRIES[0].name.removeprefix(CF.PREFIX))
    assert r.returncode == 1 and "wrote no" in r.stdout, r.stdout
