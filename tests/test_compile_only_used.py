"""Only what a scene uses is compiled: kernel op counts prove absent features generate no code,
values (twists, counts, a cover's bandwidth, compression amounts) generate none of their own,
and a feature declared with its neutral value renders bit-identically to leaving it out."""
import numpy as np
import pytest

from mitsuba_fabric.field.fabric import FabricField
from mitsuba_fabric.model.description import FabricDescription, Layer
from mitsuba_fabric.model.yarn_type import YarnType
from scene_helpers import fabric_xml, scene_xml


def op_count(mi, yarn, layers=2):
    import drjit as dr
    desc = FabricDescription((yarn,), Layer(4, 0.5, (0,)), Layer(4, 0.5, (0,), visible=layers == 2), crimp=0.1)
    F = FabricField(desc)
    p = mi.Point3f(dr.linspace(mi.Float, -1, 1, 1000), 0.1, 0.05)
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        dr.kernel_history()                 # clear
        d = F.distance(p)
        dr.eval(d)
        hist = dr.kernel_history()
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)
    return sum(k["operation_count"] for k in hist)


BASE = dict(name="y", radius_width=0.2, radius_height=0.12, fibres=6)


def test_cover_code_only_with_a_cover(mi):
    base = op_count(mi, YarnType(**BASE))
    zero = op_count(mi, YarnType(**BASE, cover_bandwidth=0.0, cover_twist=5.0))
    cover = op_count(mi, YarnType(**BASE, cover_bandwidth=0.5, cover_twist=5.0))
    full = op_count(mi, YarnType(**BASE, cover_bandwidth=1.0, cover_twist=5.0))
    assert zero == base
    assert cover > base + 40           # twisted wedge + onion
    assert full == cover               # the bandwidth is a value: a closed tube is the same code


def test_twists_and_counts_are_values_not_code(mi):
    base = op_count(mi, YarnType(**BASE))
    assert op_count(mi, YarnType(**BASE, fibre_twist=2.0)) == base
    assert op_count(mi, YarnType(**{**BASE, "fibres": 11}, fibre_twist=-3.0)) == base
    plied = op_count(mi, YarnType(**BASE, plies=2))
    assert op_count(mi, YarnType(**BASE, plies=2, ply_twist=1.0)) == plied
    assert op_count(mi, YarnType(**BASE, plies=3, ply_twist=-0.5)) == plied


def test_one_nesting_level_without_plies(mi):
    one = op_count(mi, YarnType(**BASE))
    two = op_count(mi, YarnType(**BASE, plies=2))
    # two plies evaluate the fibre ring twice (nearest and second-nearest ply) plus the ply ring
    assert two > 1.8 * one - 200


def test_hidden_layer_is_not_compiled(mi):
    assert op_count(mi, YarnType(**BASE), layers=1) < 0.7 * op_count(mi, YarnType(**BASE), layers=2)


def render(mi, yarn_params):
    xml = scene_xml(fabric_xml({}, {"a": yarn_params}), res=(24, 24), spp=2, origin="0, -1.5, 2")
    scene = mi.load_string(xml)
    return np.array(mi.render(scene, seed=1))


@pytest.mark.parametrize("neutral", [
    {"fibre_twist": 0.0}, {"plies": 1}, {"cover_bandwidth": 0.0}, {"cover_bandwidth": 0.0, "cover_twist": 3.0},
    {"fibres": 1},
])
def test_neutral_declaration_renders_identically(mi, neutral):
    base = {"radius_width": 0.2, "radius_height": 0.12}
    a = render(mi, base)
    b = render(mi, base | neutral)
    assert np.array_equal(a, b)
    assert a[..., :3].mean() > 0.01
