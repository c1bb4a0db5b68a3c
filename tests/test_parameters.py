"""Parameters are data: a scene that differs from an earlier one only in values renders with the
kernels already compiled, and ``mi.traverse`` edits a loaded fabric (its numbers, placement and
yarn BSDFs) with the same effect as loading the edited scene."""
from __future__ import annotations

import gc
import random

import numpy as np
import pytest

from scene_helpers import fabric_xml, scene_xml

DIFFUSE = '<bsdf type="diffuse" name="a.bsdf"><rgb name="reflectance" value="0.6, 0.4, 0.2"/></bsdf>'
YARN = {"radius_width": 0.2, "radius_height": 0.14, "plies": 2, "ply_twist": 0.8, "fibres": 3,
        "fibre_twist": -1.5, "fibre_radius": 0.04, "cover_bandwidth": 0.5, "cover_twist": 1.2,
        "cover_thickness": 0.02, "bsdf": DIFFUSE}
FABRIC = {"warp.count": 4, "warp.spacing": 0.5, "weft.count": 4, "weft.spacing": 0.5,
          "crimp": 0.12, "warp.compression": 0.1, "gap": 0.01, "warp.z_offset": 0.0, "section": "x<=0.6"}

#: one edit of each kind of value: (what, XML parameter, new value)
EDITS = [
    ("twist", "a.ply_twist", 1.1), ("fibre twist", "a.fibre_twist", -2.0),
    ("section radius", "a.radius_width", 0.22), ("section ratio", "a.radius_height", 0.1),
    ("fibre count", "a.fibres", 5), ("fibre radius", "a.fibre_radius", 0.035),
    ("cover bandwidth", "a.cover_bandwidth", 0.7), ("cover twist", "a.cover_twist", -0.9),
    ("cover thickness", "a.cover_thickness", 0.03), ("yarn count", "warp.count", 6),
    ("spacing", "weft.spacing", 0.55), ("crimp", "crimp", 0.1), ("compression", "warp.compression", 0.2),
    ("gap", "gap", 0.03), ("layer offset", "warp.z_offset", 0.02), ("clip plane", "section", "x<=0.3"),
    ("colour", "a.bsdf", DIFFUSE.replace("0.6, 0.4, 0.2", "0.2, 0.5, 0.3")),
]


def _scene_text(edit=None):
    fabric, yarn = dict(FABRIC), dict(YARN)
    if edit is not None:
        key, value = edit
        if key.startswith("a."):
            yarn[key[2:]] = value
        else:
            fabric[key] = value
    return scene_xml(fabric_xml(fabric, {"a": yarn}), res=(16, 12), spp=2)


@pytest.fixture
def quiet_registry():
    """Earlier tests' garbage collected first, and no collection during the test: a BSDF
    collected between two renders changes the set of instances a symbolic call records, so the
    second render would be a new kernel for that reason alone."""
    gc.collect()
    gc.disable()
    yield
    gc.enable()


def _counted_render(mi, scene, seed):
    """Render ``scene``: (image, the kernels Dr.Jit had to compile for it: no cache hit)."""
    import drjit as dr
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        dr.kernel_history()
        image = np.array(mi.render(scene, seed=seed))
        return image, [k for k in dr.kernel_history()
                       if "hash" in k and not k.get("cache_hit") and not k.get("cache_disk")]
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)


def _compiled(mi, text):
    """The kernels compiled to render the scene ``text``."""
    return _counted_render(mi, mi.load_string(text), seed=3)[1]


def _warm_up(mi, text, renders=4):
    """Load and render ``text`` until a render compiles nothing (the scene's kernels; a second
    render adds the pending counters' sum); at most ``renders`` renders."""
    for _ in range(renders):
        if not _compiled(mi, text):
            return
    raise AssertionError(f"the unedited scene still compiles kernels after {renders} renders")


def _described(kernels):
    return [(k.get("operation_count"), str(k.get("hash"))) for k in kernels]


def test_an_edit_of_any_value_compiles_nothing(mi, monkeypatch, quiet_registry):
    _warm_up(mi, _scene_text())
    compiled = {what: _described(_compiled(mi, _scene_text((key, value)))) for what, key, value in EDITS}
    assert compiled == {what: [] for what, _, _ in EDITS}
    # the check trips on the planted defect: the field's scalars as literals of the kernel
    from mitsuba_fabric.field.backend import DrJitBackend
    monkeypatch.setattr(DrJitBackend, "param", lambda self, value, name="": self.mi.Float(float(value)))
    # (values never rendered before: Dr.Jit's disk cache keeps the literal kernels of earlier runs)
    _compiled(mi, _scene_text(("weft.spacing", 0.5 + 0.01 * random.random())))
    assert _compiled(mi, _scene_text(("weft.spacing", 0.5 + 0.01 * random.random())))


def _render(mi, scene):
    return _counted_render(mi, scene, seed=5)[0]


def test_traverse_edits_the_fabric_like_a_fresh_load(mi, quiet_registry):
    scene = mi.load_string(_scene_text())
    params = mi.traverse(scene)
    for key in ("fab.bsdf.warp.count", "fab.bsdf.weft.spacing", "fab.bsdf.crimp", "fab.bsdf.a.ply_twist",
                "fab.bsdf.a.fibres", "fab.bsdf.a.cover_bandwidth", "fab.bsdf.to_world",
                "fab.bsdf.a.bsdf.reflectance.value"):
        assert key in params, key
    before = _render(mi, scene)
    params["fab.bsdf.a.ply_twist"] = 1.1
    params["fab.bsdf.weft.count"] = 6
    params["fab.bsdf.a.bsdf.reflectance.value"] = mi.Color3f(0.2, 0.5, 0.3)
    params.update()
    edited, compiled = _counted_render(mi, scene, seed=5)
    assert compiled == []
    assert not np.allclose(edited, before)
    fresh = mi.load_string(_scene_text(("a.ply_twist", 1.1)).replace(
        '<integer name="weft.count" value="4"/>', '<integer name="weft.count" value="6"/>').replace(
        "0.6, 0.4, 0.2", "0.2, 0.5, 0.3"))
    np.testing.assert_array_equal(edited, _render(mi, fresh))


def test_traverse_fits_the_proxy_to_the_fabric(mi, monkeypatch):
    """A fabric that grows takes its proxy box and the scene's bounds with it: the render equals a
    fresh load (the environment emitter's bounding sphere included; without refreshing it, the
    check fails)."""
    scene = mi.load_string(_scene_text())
    _render(mi, scene)
    params = mi.traverse(scene)
    box = scene.bbox()
    params["fab.bsdf.warp.count"] = 6
    params.update()
    grown = scene.bbox()
    fresh = mi.load_string(_scene_text(("warp.count", 6)))
    assert grown.max.x == pytest.approx(box.max.x + 0.5, abs=1e-3)      # two more ends, 0.5 mm apart
    np.testing.assert_array_equal(np.array([grown.min, grown.max]), np.array([fresh.bbox().min, fresh.bbox().max]))
    expected = _render(mi, fresh)
    np.testing.assert_array_equal(_render(mi, scene), expected)
    # the planted defect: the emitters keep the bounding sphere of the scene as loaded
    stale = mi.load_string(_scene_text())
    _render(mi, stale)
    monkeypatch.setattr(type(stale.emitters()[0]), "set_scene", lambda self, scene: None, raising=False)
    p = mi.traverse(stale)
    p["fab.bsdf.warp.count"] = 6
    p.update()
    assert not np.array_equal(_render(mi, stale), expected)


def test_traverse_moves_the_proxy_with_to_world(mi):
    scene = mi.load_string(_scene_text())
    params = mi.traverse(scene)
    box = scene.bbox()
    params["fab.bsdf.to_world"] = mi.Transform4f().translate([0.0, 0.0, 0.3])
    params.update()
    assert abs(scene.bbox().min.z - (box.min.z + 0.3)) < 1e-4
    lifted = _render(mi, scene)
    fresh = mi.load_string(_scene_text().replace(
        "\n    \n</shape>", '\n    <transform name="to_world"><translate z="0.3"/></transform>\n</shape>'))
    np.testing.assert_array_equal(lifted, _render(mi, fresh))


def test_traverse_refuses_a_bad_value_and_keeps_the_fabric(mi):
    from mitsuba_fabric.model.errors import FabricError
    scene = mi.load_string(_scene_text())
    params = mi.traverse(scene)
    before = _render(mi, scene)
    params["fab.bsdf.a.radius_width"] = -0.1
    with pytest.raises(FabricError, match=r"'a.radius_width' = -0.1 is out of range; allowed \(0, inf\]"):
        params.update()
    assert float(params["fab.bsdf.a.radius_width"][0]) == pytest.approx(0.2)
    np.testing.assert_array_equal(_render(mi, scene), before)


def test_a_proxy_moved_behind_the_fabric_is_an_error(mi):
    from mitsuba_fabric.model.errors import FabricError
    scene = mi.load_string(_scene_text())
    params = mi.traverse(scene)
    v = np.array(params["fab.vertex_positions"])
    params["fab.vertex_positions"] = mi.Float(v + 0.5)
    params.update()
    with pytest.raises(Exception) as raised:
        mi.render(scene)
    cause = raised.value                      # mi.render wraps a plugin's error in its own
    while not isinstance(cause, FabricError) and cause.__cause__ is not None:
        cause = cause.__cause__
    assert isinstance(cause, FabricError)
    assert "proxy box was moved or resized" in str(cause) and "'fab.bsdf.to_world'" in str(cause)


def test_traverse_reaches_the_fabric_bsdfs_colours(mi, quiet_registry):
    """The ``yarn`` and ``metal_cover`` colours are textures in the parameter tree: an edit shows
    in the next render, which compiles nothing."""
    yarn = dict(YARN, bsdf='<bsdf type="yarn" name="a.bsdf"><string name="reflectance" value="#9b0c2b"/></bsdf>',
                cover_bsdf='<bsdf type="metal_cover" name="a.cover_bsdf"><string name="material" value="gilt_silver"/></bsdf>')
    scene = mi.load_string(scene_xml(fabric_xml(dict(FABRIC), {"a": yarn}), res=(16, 12), spp=2))
    params = mi.traverse(scene)
    for key in ("fab.bsdf.a.bsdf.reflectance.value", "fab.bsdf.a.cover_bsdf.tint.value",
                "fab.bsdf.a.cover_bsdf.dielectric_reflectance.value"):
        assert key in params, key
    before = _render(mi, scene)
    _render(mi, scene)
    params["fab.bsdf.a.bsdf.reflectance.value"] = mi.Color3f(0.1, 0.6, 0.2)
    tint = "fab.bsdf.a.cover_bsdf.tint.value"
    params[tint] = type(params[tint])(0.5)             # a uniform or an RGB texture: either halves it
    params.update()
    after, compiled = _counted_render(mi, scene, seed=5)
    assert compiled == []
    rgb = slice(0, 3)
    assert np.abs(after[..., rgb] - before[..., rgb]).max() > 0.05
    np.testing.assert_array_equal(after[..., 3:], before[..., 3:])      # the geometry AOVs are untouched


#: yarn keys whose upper bound depends on other values (R1, the ply radius): the table gives none
_DEPENDENT_UPPER = {"ply_radius", "fibre_radius", "cover_thickness"}


def test_the_parameter_table_and_the_parser_agree_on_ranges():
    """Every bounded number of ``model/parameters.py`` (the table behind ``mi.traverse``) is
    refused by the XML parser just outside its range, with the table's range in the message.
    The binding warp's numbers need a lampas scene and are checked by its parser tests."""
    from mitsuba_fabric.model.errors import FabricError
    from mitsuba_fabric.model.parameters import FABRIC, YARN
    from mitsuba_fabric.model.params import parse_fabric, range_text
    base = {"warp.count": 8, "warp.spacing": 1.0, "warp.yarns": "a", "weft.count": 8, "weft.spacing": 1.0,
            "weft.yarns": "a", "a.radius_width": 0.3, "a.radius_height": 0.2, "a.plies": 2, "a.ply_twist": 0.5,
            "a.fibres": 3, "a.fibre_twist": 1.0, "a.cover_bandwidth": 0.5, "a.cover_twist": 1.0}
    parse_fabric(base)
    checked = 0
    for p in YARN + FABRIC:
        key = f"a.{p.key}" if p in YARN else p.key
        if key.startswith("binding.") or key == "zones.z_offset":
            continue
        outside = []
        if p.lo is not None:
            outside.append(p.lo if p.lo_open else p.lo - (1 if p.kind is int else 1e-3))
        if p.hi is not None:
            outside.append(p.hi if p.hi_open else p.hi + (1 if p.kind is int else 1e-3))
        for v in outside:
            with pytest.raises(FabricError) as e:
                parse_fabric(dict(base, **{key: v}))
            text = range_text(p.lo, p.hi, p.lo_open, p.hi_open)
            if p.key in _DEPENDENT_UPPER:
                text = text.split(",")[0] + ","
            assert f"'{key}'" in str(e.value) and text in str(e.value), (key, v, str(e.value))
            checked += 1
    assert checked >= 25
