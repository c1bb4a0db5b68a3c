"""``mitsuba-fabric import``: a draft written the way weaving programs write them (a 16-bit colour
table, per-thread colours, spacing and thickness in two units, spaced keys) becomes a scene whose
yarn types carry the draft's colours and whose top view shows the warp on top exactly where the
draft's drawdown says."""
from __future__ import annotations

import re

import numpy as np

from mitsuba_fabric.cli import main
from mitsuba_fabric.model.weave import tile
from mitsuba_fabric.model.weave.io import read_wif
from technique_helpers import ground_top, top_indices

# 2/1 twill on 3 shafts, 6 ends x 6 picks; colours on a 0..65535 scale; warp in cm, weft in inches
DRAFT = """; written like the drafts of desktop weaving programs
[WIF]
Version = 1.1
Date = December 24, 2026
Developers = mitsuba-fabric tests
Source Program = a weaving program
[CONTENTS]
COLOR PALETTE = true
COLOR TABLE = true
WEAVING = true
WARP = true
WEFT = true
WARP COLORS = true
THREADING = true
TIEUP = true
TREADLING = true
[COLOR PALETTE]
Entries = 3
Range = 0,65535
[COLOR TABLE]
1 = 65535,65535,65535
2 = 52428,13107,0
3 = 0,0,32768
[WEAVING]
Shafts = 3
Treadles = 3
Rising Shed = true
[WARP]
Threads = 6
Units = centimeters
Spacing = 0.05
Thickness = 0.04
Color = 1
[WEFT]
Threads = 6
Units = inches
Spacing = 0.02
Thickness = 0.016
Color = 3
[WARP COLORS]
3 = 2
6 = 2
[THREADING]
1 = 1
2 = 2
3 = 3
4 = 1
5 = 2
6 = 3
[TIEUP]
1 = 1,2
2 = 2,3
3 = 3,1
[TREADLING]
1 = 1
2 = 2
3 = 3
4 = 1
5 = 2
6 = 3
"""


def _attr(text, name):
    return re.search(rf'name="{re.escape(name)}" value="([^"]*)"', text).group(1)


def test_a_draft_becomes_a_scene_with_its_colours_sizes_and_drawdown(mi, tmp_path):
    draft = tmp_path / "twill.wif"
    draft.write_text(DRAFT)
    d = read_wif(draft)
    assert d.warp_colours[2] == (0.8, 0.2, 0.0) and d.weft_colours[0] == (0.0, 0.0, 32768 / 65535)
    assert abs(d.warp_spacing - 0.5) < 1e-12 and abs(d.weft_spacing - 0.508) < 1e-12
    scene_path = tmp_path / "scene.xml"
    assert main(["import", str(draft), "-o", str(scene_path), "--repeats", "2"]) == 0
    text = scene_path.read_text()
    assert _attr(text, "warp.yarns") == "warp1 warp1 warp2 warp1 warp1 warp2"
    assert _attr(text, "weft.yarns") == " ".join(["weft1"] * 6)
    assert re.search(r'name="warp2.bsdf"><string name="reflectance" value="#cc3300"/>', text)
    assert re.search(r'name="weft1.bsdf"><string name="reflectance" value="#000080"/>', text)
    assert float(_attr(text, "warp1.radius_width")) == 0.2 and float(_attr(text, "weft1.radius_width")) == 0.2032
    assert (_attr(text, "warp.count"), _attr(text, "weft.count")) == ("12", "12")
    from mitsuba_fabric.jobs.render import load_scene
    scene = load_scene(str(scene_path), (48, 36))
    assert np.array(mi.render(scene, spp=1)).mean() > 0.01
    # the top view of the imported fabric shows the drawdown
    shape = re.search(r'<shape type="fabric".*?</shape>', text, re.S).group(0)
    s_warp, s_weft = float(_attr(text, "warp.spacing")), float(_attr(text, "weft.spacing"))
    top = f'''<scene version="3.0.0"><integrator type="fabric_path"/>
<sensor type="orthographic">
  <transform name="to_world"><lookat origin="0, 0, 20" target="0, 0, 0" up="0, 1, 0"/>
    <scale x="{0.5 * 12 * s_warp!r}" y="{0.5 * 12 * s_weft!r}"/></transform>
  <sampler type="independent"><integer name="sample_count" value="1"/></sampler>
  <film type="hdrfilm"><integer name="width" value="12"/><integer name="height" value="12"/><rfilter type="box"/></film>
</sensor>
{shape}
</scene>'''
    got = top_indices(mi, top, tmp_path)
    assert np.array_equal(got, ground_top(tile(d.drawdown, (12, 12))))


def test_bad_drafts_are_one_line(tmp_path, capsys):
    for bad, message in [(DRAFT.replace("3 = 0,0,32768", "3 = 0,0,70000"), r"\[COLOR TABLE\] key '3' .*\[0, 65535\]"),
                         (DRAFT.replace("Color = 3", "Color = 4"), r"\[WEFT\] key 'Color' .*colour 4 is not in"),
                         (DRAFT.replace("Units = inches", "Units = furlongs"), r"\[WEFT\] key 'Units'.*furlongs")]:
        draft = tmp_path / "bad.wif"
        draft.write_text(bad)
        assert main(["import", str(draft), "-o", str(tmp_path / "s.xml")]) == 1
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and re.search(message, err), err
        assert not (tmp_path / "s.xml").exists()


def test_drafts_written_by_pyweaving_read_and_import(mi, tmp_path, monkeypatch):
    """Drafts written by another library (PyPI ``pyweaving``: ``key = value``, ``Rising Shed =
    True``, colour tables, ``Units = Inches`` without a spacing; its lift-plan draft declares
    ``Treadles = 0``) read to the drawdown pyweaving itself computes, and import."""
    import builtins

    import pyweaving.wif as pw
    from pyweaving import WarpThread
    from pyweaving.generators.twill import twill
    # pyweaving 0.0.7 opens its output in binary mode (Python 2): give its writer a text file
    monkeypatch.setattr(pw, "open", lambda f, mode="r": builtins.open(f, mode.replace("b", "")), raising=False)
    draft = twill(2, warp_color=(200, 30, 30), weft_color=(20, 20, 120))
    own = np.array([[isinstance(draft.compute_drawdown_at((end, pick)), WarpThread) for end in range(len(draft.warp))]
                    for pick in range(len(draft.weft))], np.uint8)
    for name, liftplan in (("treadled.wif", False), ("liftplan.wif", True)):
        pw.WIFWriter(draft).write(str(tmp_path / name), liftplan=liftplan)
        d = read_wif(tmp_path / name)
        assert np.array_equal(d.drawdown, own), name
        assert d.warp_colours[0] == (200 / 255, 30 / 255, 30 / 255) and d.weft_colours[0] == (20 / 255, 20 / 255, 120 / 255)
        assert (d.treadles is None) == liftplan
        assert main(["import", str(tmp_path / name), "-o", str(tmp_path / f"{name}.xml")]) == 0
    text = (tmp_path / "liftplan.wif.xml").read_text()
    assert re.search(r'name="warp1.bsdf"><string name="reflectance" value="#c81e1e"/>', text)
