"""Weaving techniques in the renderer: rendered top views against the pure-data techniques of
mitsuba_fabric.model.weave (damask, espolín; the lampas in test_lampas.py), mask fitting, the pictorial-zone rules (later zone on
top, back passes, ties), and the XML errors of the technique parameters."""
import os

import numpy as np
import pytest
from PIL import Image

from mitsuba_fabric import FabricError
from mitsuba_fabric.jobs.render import load_scene
from mitsuba_fabric.model.weave import damask, espolin, load_mask, parse_weave_spec, tile
from conftest import VIRTUAL_LOOM_ESPOLIN
from scene_helpers import fabric_xml, scene_xml
from technique_helpers import ground_top, top_indices, top_view_xml

ESPOLIN_DIR = str(VIRTUAL_LOOM_ESPOLIN)
GROUND = {"radius_width": 0.2, "radius_height": 0.12}
ZONE = {"radius_width": 0.22, "radius_height": 0.1}


def save_mask(path, m):
    """bool (picks, ends) -> 8-bit PNG, top row = highest pick."""
    Image.fromarray((np.asarray(m)[::-1] * 255).astype(np.uint8)).save(path)


def disk(shape, ci, cj, r):
    i, j = np.mgrid[0:shape[0], 0:shape[1]]
    return (i - ci) ** 2 + (j - cj) ** 2 <= r * r


def expected_with_zones(W_ground, wefts, n_ends):
    """Top view from per-zone data of mitsuba_fabric.model.weave (espolin / lampas results): a later zone's
    weft wins where zones overlap; face -> that weft, face tie -> the binding warp end."""
    n_picks = W_ground.shape[0]
    i, j = np.mgrid[0:n_picks, 0:n_ends]
    top = ground_top(W_ground)
    winner = np.full(W_ground.shape, -1)
    for k, w in enumerate(wefts):
        winner[w.present & w.zone] = k
    for k, w in enumerate(wefts):
        mine = winner == k
        top = np.where(mine & w.face, n_ends + n_picks * (1 + k) + i, top)
        top = np.where(mine & w.tie & w.zone, j, top)
    return top


# ------------------------------------------------------------------------------------------------
# Espolín on Virtual Loom's real 450 x 300 zone masks


@pytest.mark.virtual_loom
def test_espolin_virtual_loom_zones(mi, tmp_path):
    names = [f"zone{k}" for k in range(1, 9)]
    paths = {n: os.path.abspath(os.path.join(ESPOLIN_DIR, n + ".png")) for n in names}
    n_ends, n_picks = 450, 300
    offset = (-2 * (n_picks - 1)) % 6                    # Virtual Loom's (column + 2 row_top) % 6
    params = {"weave": "satin(n=5)", "technique": "espolin", "zones": " ".join(names),
              "background": os.path.abspath(os.path.join(ESPOLIN_DIR, "background.png")),
              "zones.binding_step": 6, "zones.binding_shift": 2, "zones.binding_offset": offset}
    yarns = {"ground": GROUND}
    params.update({"warp.yarns": "ground", "weft.yarns": "ground"})
    for n in names:
        params[f"{n}.mask"] = paths[n]
        yarns[n] = ZONE
    got = top_indices(mi, top_view_xml(n_ends, n_picks, params, yarns), tmp_path)

    zones = [load_mask(paths[n]) for n in names]
    wefts = espolin(zones, binding_step=6, binding_shift=2, binding_offset=offset)
    W = tile(parse_weave_spec("satin(n=5)"), (n_picks, n_ends))
    expect = expected_with_zones(W, wefts, n_ends)
    bad = got != expect
    assert bad.sum() == 0, f"{bad.sum()} of {bad.size} crossings differ, e.g. {np.argwhere(bad)[:5].tolist()}"
    # the test is not vacuous: each zone's weft is seen, ties are seen, and the ground shows through holes
    for k in range(8):
        assert (got == n_ends + n_picks * (1 + k) + np.arange(n_picks)[:, None]).sum() > 50
    in_zone = np.any(np.stack(zones), axis=0)
    ties = in_zone & (got < n_ends)
    assert ties.sum() > 500


# ------------------------------------------------------------------------------------------------
# Espolín rules on small synthetic masks


def test_espolin_runs_holes_overlaps_and_ties(mi, tmp_path):
    n_ends, n_picks = 24, 16
    ring = disk((n_picks, n_ends), 7.5, 11.5, 6.5) & ~disk((n_picks, n_ends), 7.5, 11.5, 3.0)   # a hole
    leaf = disk((n_picks, n_ends), 7.5, 3.0, 2.5) | disk((n_picks, n_ends), 7.5, 20.0, 2.5)    # two motifs
    over = disk((n_picks, n_ends), 12.0, 11.5, 2.0)                                             # overlaps ring
    for n, m in (("ring", ring), ("leaf", leaf), ("over", over)):
        save_mask(tmp_path / f"{n}.png", m)
    params = {"weave": "tabby", "technique": "espolin", "zones": "ring leaf over",
              "ring.mask": "ring.png", "leaf.mask": "leaf.png", "over.mask": "over.png",
              "zones.binding_step": 4, "zones.binding_shift": 1}
    yarns = {"a": GROUND, "ring": ZONE, "leaf": ZONE, "over": ZONE}
    got = top_indices(mi, top_view_xml(n_ends, n_picks, params, yarns), tmp_path)
    wefts = espolin([ring, leaf, over], binding_step=4, binding_shift=1)
    expect = expected_with_zones(tile(parse_weave_spec("tabby"), (n_picks, n_ends)), wefts, n_ends)
    assert np.array_equal(got, expect)
    # the leaf weft spans both leaves and passes on the back between them (under the ring)
    i = 7
    row = got[i]
    assert (row == n_ends + n_picks * 2 + i).sum() > 0
    assert wefts[1].present[i, 8:15].all() and not (row[8:15] == n_ends + n_picks * 2 + i).any()
    # where 'over' overlaps the ring, 'over' (listed later) is on top
    both = ring & over & ~wefts[2].tie
    assert both.any() and np.all(got[both] == (n_ends + n_picks * 3 + np.mgrid[0:n_picks, 0:n_ends][0])[both])


def test_freestyle_continuous_without_binding(mi, tmp_path):
    n_ends, n_picks = 16, 12
    m = disk((n_picks, n_ends), 5.5, 7.5, 4.0)
    save_mask(tmp_path / "m.png", m)
    params = {"weave": "satin(n=5)", "technique": "freestyle", "zones": "fig", "fig.mask": "m.png",
              "zones.runs": "continuous"}
    got = top_indices(mi, top_view_xml(n_ends, n_picks, params, {"a": GROUND, "fig": ZONE}), tmp_path)
    i = np.mgrid[0:n_picks, 0:n_ends][0]
    expect = np.where(m, n_ends + n_picks + i, ground_top(tile(parse_weave_spec("satin(n=5)"), (n_picks, n_ends))))
    assert np.array_equal(got, expect)      # no ties at all; outside the zone the weft is on the back


# ------------------------------------------------------------------------------------------------
# Damask, damassé with metallic weft, lampas


def test_damask_inverts_outside_the_background(mi, tmp_path):
    n_ends, n_picks = 20, 20
    bg = ~disk((n_picks, n_ends), 9.5, 9.5, 6.0)
    save_mask(tmp_path / "bg.png", bg)
    params = {"weave": "satin(n=5)", "technique": "damask", "background": "bg.png"}
    got = top_indices(mi, top_view_xml(n_ends, n_picks, params), tmp_path)
    assert np.array_equal(got, ground_top(damask("satin(n=5)", bg)))
    # damassé with another figure weave
    params["figure_weave"] = "twill(up=1, down=2)"
    got = top_indices(mi, top_view_xml(n_ends, n_picks, params), tmp_path)
    assert np.array_equal(got, ground_top(damask("satin(n=5)", bg, figure="twill(up=1, down=2)")))


def test_damasse_metallic_figure_weft(mi, tmp_path):
    n_ends, n_picks = 18, 12
    bg = ~disk((n_picks, n_ends), 5.5, 8.5, 4.5)
    save_mask(tmp_path / "bg.png", bg)
    params = {"weave": "satin(n=5)", "technique": "damasse_metallic", "background": "bg.png", "zones": "gilt"}
    gilt = dict(ZONE, cover_bandwidth=1.0)
    got = top_indices(mi, top_view_xml(n_ends, n_picks, params, {"a": GROUND, "gilt": gilt}), tmp_path)
    fig = ~bg
    i, j = np.mgrid[0:n_picks, 0:n_ends]
    tie_pos = (j - 2 * i) % 6 == 0                     # default diagonal binding: step 6, shift 2
    expect = ground_top(damask("satin(n=5)", bg))
    expect = np.where(fig, n_ends + n_picks + i, expect)
    expect = np.where(fig & tie_pos, j, expect)          # face tie: the binding end over the gilt weft
    # back tie (tie_faces = both): the end passes under the gilt weft on the back, so under the ground weft
    expect = np.where(~fig & tie_pos, n_ends + i, expect)
    assert np.array_equal(got, expect)


# ------------------------------------------------------------------------------------------------
# Masks: fit modes


def test_mask_fit_modes(mi, tmp_path):
    small = np.zeros((6, 10), bool)
    small[1:4, 2:7] = True
    save_mask(tmp_path / "m.png", ~small)
    base = {"weave": "satin(n=5)", "technique": "damask", "background": "m.png"}
    with pytest.raises(FabricError, match=r"mask .*10 x 6 pixels.*20 x 12 crossings.*mask_fit"):
        load_scene_xml(tmp_path, top_view_xml(20, 12, base))
    # nearest: the mask stretched over the yarn counts, exactly as load_mask(..., shape) samples it
    got = top_indices(mi, top_view_xml(20, 12, base | {"mask_fit": "nearest"}), tmp_path)
    bg = load_mask(tmp_path / "m.png", shape=(12, 20))
    assert np.array_equal(got, ground_top(damask("satin(n=5)", bg)))
    # tile: the mask repeated
    got = top_indices(mi, top_view_xml(20, 12, base | {"mask_fit": "tile"}), tmp_path)
    bg = np.tile(~small, (2, 2))
    assert np.array_equal(got, ground_top(damask("satin(n=5)", bg)))


def load_scene_xml(tmp_path, xml):
    path = tmp_path / "s.xml"
    path.write_text(xml)
    return load_scene(str(path))


# ------------------------------------------------------------------------------------------------
# XML errors of the technique parameters


@pytest.fixture
def masks(tmp_path):
    save_mask(tmp_path / "m.png", disk((4, 4), 1.5, 1.5, 1.2))
    save_mask(tmp_path / "big.png", disk((5, 4), 1.5, 1.5, 1.2))
    return tmp_path


Z = {"a": GROUND, "z": ZONE}


@pytest.mark.parametrize("params,yarns,expect", [
    ({"background": "m.png"}, None, "'background' (a damask background mask) needs technique"),
    ({"technique": "damask"}, None, "technique = damask needs 'background'"),
    ({"technique": "espolin"}, None, "technique = espolin needs 'zones'"),
    ({"technique": "brocatelle"}, None, "'technique' = 'brocatelle'; allowed: none, damask"),
    ({"technique": "espolin", "zones": "z"}, Z, "zone 'z' needs 'z.mask'"),
    ({"technique": "espolin", "zones": "z", "z.mask": "big.png"}, Z, "mask 'z.mask' = 'big.png' is 4 x 5 pixels"),
    ({"technique": "espolin", "zones": "z", "z.mask": "none.png"}, Z, "'z.mask' = 'none.png': file not found"),
    ({"technique": "espolin", "zones": "z", "z.mask": "m.png", "zones.runs": "partly"}, Z,
     "'zones.runs' = 'partly'; allowed: brocaded, continuous"),
    ({"technique": "espolin", "zones": "z", "z.mask": "m.png", "zones.binding_step": 1}, Z,
     "'zones.binding_step' = 1 is out of range; allowed [2, inf]"),
    ({"technique": "espolin", "zones": "z", "z.mask": "m.png", "zones.colour": 1}, Z, "unknown parameter 'zones.colour'"),
    ({"technique": "espolin", "zones": "z z", "z.mask": "m.png"}, Z, "names a zone twice"),
    ({"technique": "damask", "background": "m.png", "mask_fit": "stretch"}, None,
     "'mask_fit' = 'stretch'; allowed: exact, nearest, tile"),
    ({"a.mask": "m.png"}, None, "unknown parameter 'a.mask'"),
    ({"zones.visible": False}, None, "'zones.visible' given but no 'zones'"),
    ({"technique": "espolin", "zones": "z", "z.mask": "m.png"}, {"a": GROUND, "z": {"radius_width": 0.6}},
     "supplementary wefts of 'zones' are 1.2 mm wide"),
    ({"compression": 1.0}, None, "'compression' = 1.0 is out of range; allowed [0, 1)"),
    ({"warp.compression": -0.1}, None, "'warp.compression' = -0.1 is out of range"),
    ({"weft.crimp": -0.1}, None, "'weft.crimp' = -0.1 is out of range"),
    ({"weave_convention": "inverted"}, None, "'weave_convention' = 'inverted'; allowed: point_paper, virtual_loom"),
    ({"figure_weave": "tabby"}, None, "'figure_weave' needs a 'background'"),
])
def test_bad_technique_parameter(mi, masks, params, yarns, expect):
    p = {"warp.count": 4, "weft.count": 4} | params
    with pytest.raises(FabricError) as e:
        load_scene_xml(masks, scene_xml(fabric_xml(p, yarns)))
    assert expect in str(e.value)
