"""Lampas with a separate binding warp: the face view (rendered yarn_index at every main end and
binding end on every pattern pick) against the pure-data technique (mitsuba_fabric.model.weave.lampas),
the yarn-index ranges, sections along a pick and along a binding end against the written structure,
the overlap gate with the binding warp, and the one-line errors of the binding.* parameters."""
import numpy as np
import pytest
from PIL import Image

from mitsuba_fabric import FabricError
from mitsuba_fabric.field.fabric import FabricField, _BindingLayer
from mitsuba_fabric.field.overlap import gate, measure
from mitsuba_fabric.model.weave import lampas, parse_weave_spec
from scene_helpers import fabric_xml, scene_xml
from test_structure import N_ENDS, N_PICKS, WARP_S, WEFT_S, brocade, layer_centres

N_E, N_P = 13, 8                                   # the face-view fabric
S_W, S_F = 0.4, 0.5
YARNS = {"end": {"radius_width": 0.13, "radius_height": 0.09},
         "pick": {"radius_width": 0.08, "radius_height": 0.07},
         "rose": {"radius_width": 0.075, "radius_height": 0.06},
         "vine": {"radius_width": 0.075, "radius_height": 0.06},
         "binder": {"radius_width": 0.065, "radius_height": 0.05}}


def save_mask(path, m):
    Image.fromarray((np.asarray(m)[::-1] * 255).astype(np.uint8)).save(path)


def zone_masks():
    i, j = np.mgrid[0:N_P, 0:N_E]
    rose = (i - 3.5) ** 2 + (j - 4.0) ** 2 <= 3.2 ** 2
    vine = (i - 4.0) ** 2 + (j - 8.5) ** 2 <= 2.6 ** 2
    return rose, vine


def lampas_params(binding_weave="tabby", **extra):
    p = {"warp.count": N_E, "warp.spacing": S_W, "warp.yarns": "end", "weft.count": N_P, "weft.spacing": S_F,
         "weft.yarns": "pick", "weave": "satin(n=5)", "technique": "lampas", "zones": "rose vine",
         "rose.mask": "rose.png", "vine.mask": "vine.png", "binding.yarns": "binder", "binding.ratio": 3,
         "binding.offset": 1, "binding.weave": binding_weave}
    return p | extra


def face_view_xml(params):
    """Orthographic top view: pixel column k at x = -X/2 + (k + 1) s_warp / 2 (even k: main end k/2,
    odd k: half way between main ends (k - 1)/2 and (k + 1)/2), pixel row r (from the bottom) at
    y = -Y/2 + (r + 1/2) s_weft / 3 (r = 3 i + 1: ground pick i, 3 i + 2 and 3 i + 3: its two
    pattern picks; the last row's pattern picks lie beyond y = Y/2)."""
    X, Y = N_E * S_W, N_P * S_F
    w, h = 2 * N_E, 3 * N_P + 3
    sx, sy = 0.5 * X, 0.5 * (Y + S_F) * w / h
    o = 0.25 * S_W
    return f'''<scene version="3.0.0">
<integrator type="fabric_path"/>
<sensor type="orthographic">
  <transform name="to_world"><lookat origin="0, 0, 20" target="0, 0, 0" up="0, 1, 0"/><scale x="{sx!r}" y="{sy!r}"/><translate x="{o!r}" y="{0.5 * S_F!r}"/></transform>
  <sampler type="independent"><integer name="sample_count" value="1"/></sampler>
  <film type="hdrfilm"><integer name="width" value="{w}"/><integer name="height" value="{h}"/>
    <rfilter type="box"/></film>
</sensor>
{fabric_xml(params, YARNS)}
</scene>'''


def render_face(mi, tmp_path, params):
    from mitsuba_fabric.jobs.render import load_scene, pixel_centre_aovs
    rose, vine = zone_masks()
    save_mask(tmp_path / "rose.png", rose)
    save_mask(tmp_path / "vine.png", vine)
    path = tmp_path / "face.xml"
    path.write_text(face_view_xml(params))
    aov = pixel_centre_aovs(load_scene(str(path)))
    return np.rint(aov["yarn_index"][::-1]).astype(np.int64)        # row 0 = lowest y


def expected_face(binding_weave="tabby"):
    """Yarn on top on every pattern pick (picks x (2 ends - 1) columns), from the pure-data
    lampas: at a main end, a weft on the face covers it, a weft on the back lies under it; at a
    binding end, the binding end covers the weft where the binding weave raises it over the
    weft's row, the weft covers the binding end elsewhere (on whichever face the weft lies).
    Where the zones overlap the zone listed last is on the face (the other passes on the back)."""
    rose, vine = zone_masks()
    wefts = lampas([rose & ~vine, vine], binding_weave=binding_weave, ratio=3, offset=1)
    n_b = len(wefts[0].binding_left)
    out = {}
    for k, w in enumerate(wefts):                                   # continuous runs: slot k = zone k
        top = np.full((N_P, 2 * N_E - 1), -1, np.int64)
        i = np.arange(N_P)[:, None]
        weft = N_E + N_P * (1 + k) + i
        top[:, 0::2] = np.where(w.face, weft, np.arange(N_E)[None, :])
        for b, jl in enumerate(w.binding_left):
            top[:, 2 * jl + 1] = np.where(w.binding_over[:, b], N_E + 3 * N_P + b, weft[:, 0])
        out[k] = top
    return out, n_b


def test_face_view_matches_the_technique(mi, tmp_path):
    got = render_face(mi, tmp_path, lampas_params())
    expect, n_b = expected_face()
    binding_cols = [2 * jl + 1 for jl in lampas([zone_masks()[0]], ratio=3, offset=1)[0].binding_left]
    checked = 0
    for k in (0, 1):
        rows = got[3 * np.arange(N_P) + 2 + k]                      # pattern pick k of each row
        cols = sorted(set(range(0, 2 * N_E - 1, 2)) | set(binding_cols))
        bad = rows[:, cols] != expect[k][:, cols]
        assert not bad.any(), f"pattern pick {k}: {bad.sum()} crossings differ, first {np.argwhere(bad)[0].tolist()}"
        checked += bad.size
    # not vacuous: both wefts on the face, the binding warp seen over them, wefts seen over it
    b_idx = N_E + 3 * N_P + np.arange(n_b)
    assert np.isin(got, b_idx).sum() > 10
    for k in (0, 1):
        assert np.isin(got, np.arange(N_E + N_P * (1 + k), N_E + N_P * (2 + k))).sum() > 10
    assert checked == 2 * N_P * (N_E + 4)


def test_face_view_check_trips_on_the_wrong_binding_weave(mi, tmp_path):
    """Planted defect: the binding ends rendered in the other phase of tabby; the check must fail."""
    got = render_face(mi, tmp_path, lampas_params(binding_weave="1 0; 0 1"))     # first row = highest pick
    expect, _ = expected_face()
    rows = got[3 * np.arange(N_P) + 2]
    cols = [3, 9, 15, 21]                                          # the binding ends
    assert (rows[:, cols] != expect[0][:, cols]).sum() > 5


def test_yarn_index_ranges(mi, tmp_path):
    """ends 0..n_ends-1, ground picks, every zone's picks, then the binding ends: the documented
    ranges, and every index seen lies in one of them."""
    got = render_face(mi, tmp_path, lampas_params())
    n_b = len(lampas([zone_masks()[0]], ratio=3, offset=1)[0].binding_left)
    assert n_b == 4                                      # between main ends 1|2, 4|5, 7|8, 10|11
    seen = set(np.unique(got).tolist()) - {-1}
    ranges = [range(0, N_E), range(N_E, N_E + N_P), range(N_E + N_P, N_E + 2 * N_P), range(N_E + 2 * N_P, N_E + 3 * N_P),
              range(N_E + 3 * N_P, N_E + 3 * N_P + n_b)]
    assert all(any(v in r for r in ranges) for v in seen), sorted(seen)
    assert all(seen & set(r) for r in ranges)           # each range is seen
    assert max(seen) == N_E + 3 * N_P + n_b - 1


# ------------------------------------------------------------------------------------------------
# Sections (field evaluations on vertical lines, no rendering)


def _binding_x(jl):
    return (jl + 0.5 - 0.5 * (N_ENDS - 1)) * WARP_S


def section_problems(mi, desc, field=None):
    """On a cut along each pattern pick: where the pick's weft passes a binding end, the binding
    end lies over it where the binding weave raises the binding end over that row, under it
    elsewhere. On a cut along each binding end: at a ground pick whose neighbouring pattern picks
    both have the binding end over a face weft, the binding end passes over the ground pick; where
    both have it under a back weft, under it."""
    field = field or FabricField(desc)
    pat, bw = desc.pattern, desc.binding
    S = len(pat.slots)
    lb = pat.label_bits
    left = bw.left_ends(N_ENDS)
    B = bw.weave
    hz = desc.half_extents()[2]
    z = np.linspace(-hz, hz, 401)
    codes = [s.unpack() for s in pat.slots]
    labels = [c & ((1 << lb) - 1) for c in codes]
    states = [c >> lb for c in codes]
    problems = []
    i = np.arange(N_PICKS)
    over = np.array([[B[r % B.shape[0], b % B.shape[1]] == 1 for b in range(len(left))] for r in i])
    # knot kinds at binding end b: (row, slot) -> +1 over a face weft, -1 under a back weft, 0 else
    kind = np.zeros((N_PICKS, S, len(left)), int)
    counts = [0, 0, 0]
    for s in range(S):
        for b, jl in enumerate(left):
            there = (labels[s][:, jl] > 0) & (labels[s][:, jl] == labels[s][:, jl + 1])
            face = there & (states[s][:, jl] == 1) & (states[s][:, jl + 1] == 1)
            back = there & (states[s][:, jl] == 0) & (states[s][:, jl + 1] == 0)
            kind[:, s, b] = np.where(face & over[:, b], 1, np.where(back & ~over[:, b], -1, 0))
            y = (i - 0.5 * (N_PICKS - 1)) * WEFT_S + (s + 1) * WEFT_S / (S + 1)
            c = layer_centres(mi, field, np.full(N_PICKS, _binding_x(jl)), y, z)
            bz, wz = c[-1], c[2 + s]
            ok = np.isfinite(bz) & np.isfinite(wz)
            if (there & ~ok).any():
                problems.append(f"pick cut, slot {s}, binding end {b}: weft or binding end missing")
            wrong = there & ok & np.where(over[:, b], ~(bz > wz), ~(bz < wz))
            counts[0] += int((there & ok).sum())
            if wrong.any():
                problems.append(f"pick cut, slot {s}, binding end {b}: wrong order on rows {np.flatnonzero(wrong).tolist()}")
    for b, jl in enumerate(left):
        y = (i - 0.5 * (N_PICKS - 1)) * WEFT_S
        c = layer_centres(mi, field, np.full(N_PICKS, _binding_x(jl)), y, z)
        bz, wz = c[-1], c[1]
        prev = np.concatenate([[0], kind[:-1, S - 1, b]])
        nxt = kind[:, 0, b]
        up, down = (prev == 1) & (nxt == 1), (prev == -1) & (nxt == -1)
        counts[1] += int(up.sum())
        counts[2] += int(down.sum())
        wrong = (up & ~(bz > wz)) | (down & ~(bz < wz))
        if wrong.any():
            problems.append(f"end cut, binding end {b}: wrong side of the ground pick on rows {np.flatnonzero(wrong).tolist()}")
    return problems, counts


@pytest.mark.parametrize("zones", [2, 1])
def test_sections_match_the_structure(mi, zones):
    desc = brocade(technique="lampas", zones=zones)
    problems, counts = section_problems(mi, desc)
    assert problems == []
    assert counts[0] > 40 * zones and counts[1] + counts[2] > 0, counts      # not vacuous
    if zones == 1:
        assert counts[1] > 0 and counts[2] > 0, counts


@pytest.mark.parametrize("defect", ["binding_weave_inverted", "ground_side_flipped"])
def test_section_check_trips_on_planted_defects(mi, defect, monkeypatch):
    """The binding end over the wefts it should pass under (weave inverted in the kernel), and the
    binding end passing the ground picks on the wrong side: each must fail the section check."""
    import drjit as dr
    desc = brocade(technique="lampas", zones=1)
    field = FabricField(desc)
    layer = field.layers[-1]
    assert isinstance(layer, _BindingLayer)
    if defect == "binding_weave_inverted":
        layer.binding_weave.table = field.backend.table(1 - np.ascontiguousarray(desc.binding.weave, np.uint32).ravel(),
                                                        "uint")
    else:
        orig = _BindingLayer._ground_knot

        def flipped(self, jl, i, before, after):
            h = orig(self, jl, i, before, after)
            weft = self.weft_paths
            o0, t0 = weft._over(i, jl)
            o1, t1 = weft._over(i, jl + 1.0)
            mid = 0.5 * (weft._height_of(o0, t0) + weft._height_of(o1, t1))
            return 2.0 * mid - h + dr.zeros(type(h), 1)
        monkeypatch.setattr(_BindingLayer, "_ground_knot", flipped)
    problems, _ = section_problems(mi, desc, field)
    assert problems != []


def test_binding_warp_passes_the_overlap_gate(mi):
    desc = brocade(technique="lampas")
    r = measure(desc, window_cells=None)
    assert "binding warp" in r.layers
    assert gate(r) == [], gate(r)


@pytest.mark.parametrize("defect", ["sunk_into_ground", "own_half_height_forgotten"])
def test_overlap_gate_trips_on_binding_defects(mi, defect, monkeypatch):
    """The binding warp moved down into the ground, and binding ends placed against the wefts
    without their own half-height (centre line on the weft's surface), must each trip the gate."""
    import dataclasses
    from mitsuba_fabric.model.description import FabricDescription
    desc = brocade(technique="lampas")
    if defect == "sunk_into_ground":
        desc = dataclasses.replace(desc, binding=dataclasses.replace(desc.binding, z_offset=-0.12))
    else:
        levels = FabricDescription.levels
        monkeypatch.setattr(FabricDescription, "levels",
                            lambda self: dataclasses.replace(levels(self), binding_half_height=0.0))
    assert gate(measure(desc, window_cells=None)) != []


def test_compile_out_without_binding_warp(mi):
    """A hidden binding warp generates no code: the same kernel as no binding warp at all; a
    visible one compiles another kernel."""
    import dataclasses
    from test_fabric_features import kernels
    desc = brocade(technique="lampas")
    none = dataclasses.replace(desc, binding=None)
    hidden = dataclasses.replace(desc, binding=dataclasses.replace(desc.binding, visible=False))
    assert kernels(mi, hidden) == kernels(mi, none)
    assert kernels(mi, desc)[1] != kernels(mi, none)[1]


# ------------------------------------------------------------------------------------------------
# Parameters


@pytest.mark.parametrize("params,expect", [
    ({"binding.ratio": 1}, "'binding.ratio' = 1 is out of range; allowed [2, 64]"),
    ({"binding.offset": 3}, "'binding.offset' = 3 is out of range; allowed [0, 2]"),
    ({"binding.yarns": None}, "'binding.yarns' is required with a binding warp"),
    ({"binding.yarns": None, "binding.ratio": None, "binding.offset": None, "binding.weave": None},
     "zones.binding = binding_warp (the lampas default) needs a binding warp: 'binding.yarns'"),
    ({"zones.pick_position": "shared"}, "a binding warp needs the pattern wefts on their own picks"),
    ({"technique": "espolin"}, "'binding.*' (a binding warp) needs 'zones' bound by it"),
    ({"binding.colour": 1}, "unknown parameter 'binding.colour'; allowed binding.{offset, ratio"),
    ({"binding.weave": "weird(3)"}, "'binding.weave' = 'weird(3)'"),
    ({"binder.radius_width": 0.09}, "binding ends (0.18 mm wide) do not fit between the main ends"),
])
def test_bad_binding_parameter_is_one_line(mi, tmp_path, params, expect):
    from mitsuba_fabric.jobs.render import load_scene
    rose, vine = zone_masks()
    save_mask(tmp_path / "rose.png", rose)
    save_mask(tmp_path / "vine.png", vine)
    yarns = {k: dict(v) for k, v in YARNS.items()}
    p = lampas_params()
    for k, v in params.items():
        if k.startswith("binder."):
            yarns["binder"][k.split(".", 1)[1]] = v
        else:
            p[k] = v
    if p.get("binding.yarns") is None:
        yarns.pop("binder")
    path = tmp_path / "s.xml"
    path.write_text(scene_xml(fabric_xml(p, yarns)))
    with pytest.raises(FabricError) as e:
        load_scene(str(path))
    assert expect in str(e.value), str(e.value)
    assert "\n" not in str(e.value)


def test_binding_weave_default_is_tabby():
    wefts = lampas([np.ones((4, 8), bool)], ratio=3)
    assert np.array_equal(wefts[0].binding_over[:2, :2], parse_weave_spec("tabby").astype(bool))
