"""docs/scene_reference.md is rendered from the plugins' ``.. pluginparameters::`` tables: it is up
to date, a planted drift is caught, and every table lists exactly the parameters the plugin accepts."""
from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location("plugin_docs", ROOT / "scripts" / "plugin_docs.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


PD = _script()


def _documented(rel: str, name: str) -> set[str]:
    return {n for row in PD.table(PD.docstring(ROOT / rel, name)) for n in PD.names(row)}


def test_scene_reference_is_up_to_date():
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "plugin_docs.py"), "--check"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_a_planted_extra_parameter_is_detected():
    rel = "mitsuba_fabric/plugins/bsdfs/metal_cover.py"
    src = (ROOT / rel).read_text()
    anchor = "    .. pluginparameters::\n\n"
    assert anchor in src
    planted = src.replace(anchor, anchor + "     * - sheen\n       - |float|\n       - [0, 1]\n       - 0\n"
                                           "       - a parameter the code does not have\n", 1)
    text = PD.render(sources={rel: planted})
    assert "`sheen`" in text
    assert text != (ROOT / "docs" / "scene_reference.md").read_text()
    # ... and the name check below would reject it
    names = {n for row in PD.table(PD.docstring(ROOT / rel, "_MetalCoverImpl", planted)) for n in PD.names(row)}
    from mitsuba_fabric.plugins.bsdfs.metal_cover import ALLOWED
    assert names - ALLOWED == {"sheen"}


def test_a_malformed_entry_is_an_error():
    doc = "Text.\n\n.. pluginparameters::\n\n * - a\n   - |int|\n   - [0, 1]\n"
    with pytest.raises(ValueError, match="entry 'a' has 3 cells"):
        PD.table(doc)


def test_fabric_table_lists_exactly_the_accepted_parameters():
    from mitsuba_fabric.model import params as P
    expected = set(P.FABRIC_KEYS)
    expected |= {f"{layer}.{k}" for layer in ("warp", "weft") for k in P.LAYER_KEYS}
    expected |= {f"<y>.{k}" for k in P.YARN_KEYS} | {f"<zone>.{k}" for k in P.ZONE_TYPE_KEYS}
    expected |= {f"zones.{k}" for k in P.ZONE_LAYER_KEYS} | set(P.CLIP_KEYS)
    expected |= {f"binding.{k}" for k in P.BINDING_KEYS}
    assert _documented("mitsuba_fabric/plugins/shape.py", "create_fabric") == expected


def test_integrator_table_lists_exactly_the_accepted_parameters(mi):
    from mitsuba_fabric.model.settings import SETTINGS
    from mitsuba_fabric.plugins import integrator as I
    expected = set(I.PARAMS) | set(SETTINGS) | set(I.MITSUBA_PARAMS)
    assert _documented("mitsuba_fabric/plugins/integrator.py", "_FabricPath") == expected


def test_bsdf_tables_list_exactly_the_accepted_parameters(mi):
    from mitsuba_fabric.plugins.bsdfs import metal_cover, yarn
    assert _documented("mitsuba_fabric/plugins/bsdfs/yarn.py", "_YarnImpl") == yarn.ALLOWED
    assert _documented("mitsuba_fabric/plugins/bsdfs/metal_cover.py", "_MetalCoverImpl") == metal_cover.ALLOWED


def _value(text: str) -> float:
    return float(eval(text.replace("^", "**"), {"__builtins__": {}}))


def _row_matches(row, setting) -> bool:
    _, _, rng, default, _ = row
    lo, hi = (_value(x) for x in rng.strip("[]").split(","))
    return (lo, hi) == (setting.lo, setting.hi) and _value(default) == setting.default


def test_tracer_settings_rows_match_their_defaults_and_ranges():
    """The integrator's table states each tracer setting's default and range as model/settings.py
    has them (change a default there and this fails until the docstring and the docs follow)."""
    from mitsuba_fabric.model.settings import SETTINGS, Setting
    rows = {PD.names(r)[0]: r for r in PD.table(PD.docstring(ROOT / "mitsuba_fabric/plugins/integrator.py",
                                                              "_FabricPath"))}
    for name, s in SETTINGS.items():
        assert _row_matches(rows[name], s), (name, rows[name])
    # planted drift: a changed default or range is caught
    fp = SETTINGS["footprint"]
    assert not _row_matches(rows["footprint"], Setting(fp.default + 0.25, fp.kind, fp.lo, fp.hi, fp.reason))
    assert not _row_matches(rows["footprint"], Setting(fp.default, fp.kind, fp.lo, fp.hi * 2, fp.reason))
