"""The render CLI: outputs, AOV layers, metadata, and clean failure on bad input."""
import os
import subprocess
import sys

import numpy as np
import pytest

from mitsuba_fabric.imageio import read_exr
from scene_helpers import fabric_xml, scene_xml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "mitsuba_fabric.cli", *args], capture_output=True, text=True,
                          cwd=cwd or ROOT, timeout=600)


def test_render_default_scene_small(tmp_path):
    out = tmp_path / "img"
    r = cli("render", "scenes/default.xml", "-o", str(out), "--spp", "4", "--passes", "2",
            "--resolution", "40x30", "--seed", "3", "--variant", "llvm_ad_rgb", "--no-progress")
    assert r.returncode == 0, r.stderr
    assert "render time" in r.stdout and "mean SDF steps per camera ray" in r.stdout
    layers = read_exr(str(out) + ".exr")
    assert layers["rgb"].shape == (30, 40, 3)
    for name in ("variance", "depth", "normal", "yarn_index", "component", "sdf_steps"):
        assert name in layers, name
    assert np.isfinite(layers["rgb"]).all() and layers["rgb"].mean() > 0.01
    assert (layers["component"] == 1).mean() > 0.3          # the swatch fills most of the view
    assert (layers["component"] == 2).any()                 # gilt strips are visible
    meta = layers.metadata
    assert meta["spp"] == "4" and meta["seed"] == "3" and meta["variant"] == "llvm_ad_rgb"
    assert os.path.getsize(str(out) + ".png") > 1000


def test_bad_parameter_fails_cleanly(tmp_path):
    scene = tmp_path / "bad.xml"
    scene.write_text(scene_xml(fabric_xml({}, {"a": {"radius_width": 0.2, "cover_bandwidth": 1.5}})))
    out = tmp_path / "never"
    r = cli("render", str(scene), "-o", str(out), "--variant", "llvm_ad_rgb", "--no-progress")
    assert r.returncode == 1
    assert "a.cover_bandwidth" in r.stderr and "[0, 1]" in r.stderr
    assert "Traceback" not in r.stderr
    assert not any(p.name.startswith("never") for p in tmp_path.iterdir())


@pytest.mark.parametrize("args,code,text", [
    (["--resolution", "40by30"], 2, "--resolution"),
    (["--spp", "0"], 2, "positive integer"),
    (["--variant", "nonsense_rgb"], 2, "unknown variant"),
])
def test_bad_command_line(tmp_path, args, code, text):
    r = cli("render", "scenes/default.xml", "-o", str(tmp_path / "x"), "--no-progress", *args)
    assert r.returncode == code
    assert text in r.stderr
    assert not (tmp_path / "x.exr").exists()
