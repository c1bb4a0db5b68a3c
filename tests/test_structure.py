"""Cloth structure under the face: no yarn passes through another (the overlap gate of
mitsuba_fabric.field.overlap), and in a section the yarns lie in the order the technique's rules
describe (supplementary weft over the ends on the face, under the binding end at a tie, under the
ends on the back, over the end at a back tie). Field evaluations on point grids, no rendering."""
import numpy as np
import pytest

from mitsuba_fabric.field.fabric import FabricField
from mitsuba_fabric.field.overlap import gate, measure
from mitsuba_fabric.model.description import BindingWarp, FabricDescription, Layer
from mitsuba_fabric.model.yarn_type import YarnType
from mitsuba_fabric.model.pattern import (STATE_BACK, STATE_FACE, STATE_TIE_BACK, STATE_TIE_FACE, Zone,
                                          build_pattern)

N_ENDS, N_PICKS = 14, 12
WARP_S, WEFT_S = 0.4, 0.5


def disk(ci, cj, r):
    i, j = np.mgrid[0:N_PICKS, 0:N_ENDS]
    return (i - ci) ** 2 + (j - cj) ** 2 <= r * r


def brocade(pick_position="between", technique="espolin", z_offset=0.0, zone_width=0.075, compression=0.0, zones=2):
    """A tabby ground with two overlapping brocaded zones (two slots on some picks), fine enough
    that every weft fits on its own pick; the lampas (continuous pattern wefts) with a binding warp
    (one end per 3 main ends, fine enough to lie between them) in a binding weave with two rows
    per shed (so that it ties wefts on both sides of some ground picks)."""
    lampas = technique == "lampas"
    types = (YarnType("end", 0.13 if lampas else 0.17, 0.09), YarnType("pick", 0.08, 0.07),
             YarnType("a", zone_width, 0.06), YarnType("b", zone_width, 0.06), YarnType("binder", 0.065, 0.05))
    zones = [(Zone("a", 2), disk(5, 5, 4)), (Zone("b", 3), disk(6, 8, 3.5))][:zones]
    options = {"pick_position": pick_position}
    pat = build_pattern((N_PICKS, N_ENDS), technique=technique, zones=zones, options=options, z_offset=z_offset)
    binding = BindingWarp(3, 1, (4,), np.array([[1, 0], [1, 0], [0, 1], [0, 1]], np.uint8)) if lampas else None
    return FabricDescription(types, Layer(N_ENDS, WARP_S, (0,), compression=compression),
                             Layer(N_PICKS, WEFT_S, (1,), compression=compression),
                             np.array([[1, 0], [0, 1]], np.uint8), crimp=0.08, pattern=pat, binding=binding)


@pytest.mark.parametrize("technique,compression", [("espolin", 0.0), ("lampas", 0.0), ("lampas", 0.3)])
def test_own_pick_wefts_pass_the_overlap_gate(mi, technique, compression):
    desc = brocade(technique=technique, compression=compression)
    assert len(desc.pattern.slots) == 2
    r = measure(desc, window_cells=None)
    assert gate(r) == [], gate(r)
    assert r.yarn_volume > 0 and len(r.layers) == (5 if technique == "lampas" else 4)


@pytest.mark.parametrize("defect", ["weft_in_ground", "shared_pick_line", "too_wide"])
def test_overlap_gate_trips_on_planted_defects(mi, defect):
    """A supplementary weft moved down into the ground, the old shared pick line (wefts dive through
    the ground pick), and wefts too wide to lie beside the ground picks must each trip the gate."""
    desc = {"weft_in_ground": lambda: brocade(z_offset=-0.2),
            "shared_pick_line": lambda: brocade(pick_position="shared"),
            "too_wide": lambda: brocade(zone_width=0.2)}[defect]()
    assert gate(measure(desc, window_cells=None)) != []


#: The bundled scenes that keep crossing yarns apart (central 12 x 12 crossings); espolin.xml is
#: left out on purpose: it keeps the real-time viewers' geometry (wefts on the ground pick's line,
#: crimp = the layers' mean half-height), see docs/weaves_and_techniques.md.
SEPARATE_YARN_SCENES = ["default.xml", "twill.xml", "satin_damask.xml", "large_fabric.xml",
                        "damasse_metallic.xml", "espolin_section.xml", "lampas.xml",
                        "reference/plain_swatch.xml", "reference/satin_damask.xml",
                        "reference/large_fabric.xml"]


def _scene_desc(mi, name):
    import os

    from mitsuba_fabric.jobs.render import load_scene
    from mitsuba_fabric.tracing.registry import fabrics_in
    root = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "scenes")
    return fabrics_in(load_scene(os.path.join(root, name)))[0].desc


@pytest.mark.parametrize("name", SEPARATE_YARN_SCENES)
def test_bundled_scenes_pass_the_overlap_gate(mi, name):
    r = measure(_scene_desc(mi, name), window_cells=12)
    assert gate(r) == [], f"{name}: {gate(r)}"


def test_overlap_gate_trips_on_the_touching_crimp(mi):
    """Planted defect: default.xml with the crimp at which the crossing yarns only touch at the
    crossing point (the layers' mean half-height) overlaps beside the crossing and fails."""
    import dataclasses
    desc = _scene_desc(mi, "default.xml")
    half_height = lambda layer: max(desc.yarn_types[i].half_height for i in layer.yarns)  # noqa: E731
    touching = 0.5 * (half_height(desc.warp) + half_height(desc.weft))
    assert desc.crimp > 1.2 * touching
    bad = dataclasses.replace(desc, crimp=touching)
    assert gate(measure(bad, window_cells=12)) != []


# ------------------------------------------------------------------------------------------------
# Section order


def layer_centres(mi, field, x, y, z):
    """Mean height of each layer's inside samples on vertical lines (x[k], y[k]) sampled at z; NaN
    where a layer is absent from the line."""
    n, m = len(x), len(z)
    P = np.stack([np.repeat(x, m), np.repeat(y, m), np.tile(z, n)], -1).astype(np.float32)
    p = mi.Point3f(*[mi.Float(np.ascontiguousarray(P[:, k])) for k in range(3)])
    out = []
    for layer in field.layers:
        inside = (np.asarray(layer.evaluate(p)) < 0).reshape(n, m)
        cnt = inside.sum(1)
        zc = (inside * z[None, :]).sum(1) / np.maximum(cnt, 1)
        out.append(np.where(cnt > 0, zc, np.nan))
    return np.stack(out)          # (n_layers, n)


def order_problems(mi, desc, field=None):
    """Each slot's weft against the end it crosses, at every crossing it is present (row i, end j):
    above the end on the face and at a back tie, below it on the back and at a face tie. The slot's
    pick is at (s + 1) / (S + 1) of the pick spacing after the ground pick; the field evaluates
    each layer separately along the vertical line there."""
    field = field or FabricField(desc)
    pat = desc.pattern
    S = len(pat.slots)
    i, j = np.mgrid[0:N_PICKS, 0:N_ENDS]
    x = (j.ravel() - 0.5 * (N_ENDS - 1)) * WARP_S
    hz = desc.half_extents()[2]
    z = np.linspace(-hz, hz, 257)
    problems = []
    lb = pat.label_bits
    for s in range(S):
        y = (i.ravel() - 0.5 * (N_PICKS - 1)) * WEFT_S + (s + 1) * WEFT_S / (S + 1)
        c = layer_centres(mi, field, x, y, z)
        warp_z, slot_z = c[0], c[2 + s]
        code = pat.slots[s].unpack().ravel()
        present = (code & ((1 << lb) - 1)) > 0
        state = code >> lb
        above = (state == STATE_FACE) | (state == STATE_TIE_BACK)
        below = (state == STATE_BACK) | (state == STATE_TIE_FACE)
        measured = present & np.isfinite(slot_z) & np.isfinite(warp_z)
        if (present & ~measured).any():
            problems.append(f"slot {s}: {(present & ~measured).sum()} crossings without the weft or the end")
        wrong = measured & ((above & ~(slot_z > warp_z)) | (below & ~(slot_z < warp_z)))
        if wrong.any():
            k = np.flatnonzero(wrong)[0]
            problems.append(f"slot {s}: {wrong.sum()} crossings in the wrong order, first (pick {k // N_ENDS}, "
                            f"end {k % N_ENDS}) state {state[k]}")
    return problems


@pytest.mark.parametrize("technique,compression", [("espolin", 0.0), ("lampas", 0.0), ("lampas", 0.3)])
def test_section_order_matches_the_rules(mi, technique, compression):
    desc = brocade(technique=technique, compression=compression)
    states = set().union(*desc.pattern.slot_states)
    if technique == "lampas":
        assert states == {STATE_FACE, STATE_BACK}          # tied by the binding warp, not by main ends
    else:
        assert {STATE_FACE, STATE_BACK, STATE_TIE_FACE} <= states
    assert order_problems(mi, desc) == []


def test_section_order_check_trips_on_swapped_sides(mi):
    """Planted defect: the supplementary wefts drawn on the wrong side of the ends (their heights
    mirrored through the end's height), the order check must fail."""
    desc = brocade()
    field = FabricField(desc)
    for layer in field.layers[2:4]:
        layer.P.clearance = -layer.P.clearance
    assert order_problems(mi, desc, field) != []


def test_bad_pick_position_is_one_line(mi, tmp_path):
    from PIL import Image

    from mitsuba_fabric import FabricError
    from scene_helpers import fabric_xml
    from test_xml_errors import load
    mask = tmp_path / "m.png"
    Image.fromarray(np.full((4, 4), 255, np.uint8)).save(mask)
    params = {"technique": "espolin", "zones": "z", "zones.pick_position": "beside"}
    yarns = {"a": {"radius_width": 0.2, "radius_height": 0.12},
             "z": {"radius_width": 0.2, "radius_height": 0.1, "mask": str(mask)}}
    with pytest.raises(FabricError) as e:
        load(mi, tmp_path, fabric_xml(params, yarns))
    assert "'zones.pick_position'" in str(e.value) and "shared, between" in str(e.value)
    assert "\n" not in str(e.value)


def test_compressed_own_pick_wefts_are_flattened_and_bounded(mi):
    """With the weft layer's compression the supplementary wefts are flattened where they change
    side of the ends (less volume than uncompressed), and the field stays a valid bound there: no
    point within |f(p)| of p lies on the other side of the surface."""
    from test_fabric_field import pts
    plain, pressed = brocade(technique="espolin"), brocade(technique="espolin", compression=0.3)
    F0, F1 = FabricField(plain), FabricField(pressed)
    hx, hy, hz = pressed.half_extents()
    rng = np.random.default_rng(7)
    P = rng.uniform([-hx, -hy, -hz], [hx, hy, hz], (60000, 3))
    zone0 = [np.asarray(layer.evaluate(pts(mi, P))) < 0 for layer in (F0.layers[2], F1.layers[2])]
    assert zone0[1].sum() < 0.97 * zone0[0].sum()
    n, k = 500, 128
    Q0 = P[:n]
    f = np.array(F1.distance(pts(mi, Q0)))
    dirs = rng.normal(size=(n, k, 3))
    dirs /= np.linalg.norm(dirs, axis=2, keepdims=True)
    radii = np.abs(f)[:, None] * rng.uniform(0.0, 0.999, (n, k)) ** (1 / 3)
    Q = (Q0[:, None, :] + dirs * radii[..., None]).reshape(-1, 3)
    fq = np.array(F1.distance(pts(mi, Q))).reshape(n, k)
    crossed = (np.sign(fq) != np.sign(f)[:, None]) & (np.abs(fq) > 1e-6)
    assert crossed.sum() == 0
