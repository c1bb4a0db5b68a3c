"""Rendered top views show, at every crossing centre, the yarn the weave puts on the face: for every
named weave of the library, for WIF drafts with known drawdowns, for weave images in both colour
conventions, and for inline matrices."""
import numpy as np
import pytest
from PIL import Image

from mitsuba_fabric.model.weave import WEAVES, parse_weave_spec, tile
from technique_helpers import ground_top, top_indices, top_view_xml

DATA = __import__("pathlib").Path(__file__).parent / "data"

SPECS = sorted(WEAVES) + [
    "twill(up=3, down=1, direction=S)", "twill(up=1, down=3)", "satin(n=8, step=3)", "satin(n=7, face=weft)",
    "satin(n=10)", "extended_tabby(warp_floats=(3, 1), weft_floats=(2, 2))", "natte(n=3)", "gros_de_tours(picks=3)",
    "roman_twill(n=10)", "batavia(n=3, direction=S)", "irregular_satin(n=7, steps=(3, 2))",
]


def size_for(W):
    p, e = W.shape
    return max(2 * e, 6), max(2 * p, 6)   # n_ends, n_picks: at least two repeats


@pytest.mark.parametrize("spec", SPECS)
def test_top_view_shows_the_weave(mi, spec):
    W = parse_weave_spec(spec)
    n_ends, n_picks = size_for(W)
    got = top_indices(mi, top_view_xml(n_ends, n_picks, {"weave": spec}))
    expect = ground_top(tile(W, (n_picks, n_ends)))
    assert np.array_equal(got, expect), f"{spec}: {(got != expect).sum()} crossings show the wrong yarn"


# drawdowns written out by hand from the drafts (W[pick, end] = 1: warp over)
TWILL22 = np.array([[1 if (j - i) % 4 in (0, 1) else 0 for j in range(8)] for i in range(8)], np.uint8)
SATIN5_LIFTPLAN = np.array([[0, 1, 1, 1, 1],     # pick 1 lifts shafts 2-5: end 1 stays down
                            [1, 1, 0, 1, 1],     # pick 2 lifts 1, 2, 4, 5
                            [1, 1, 1, 1, 0],
                            [1, 0, 1, 1, 1],
                            [1, 1, 1, 0, 1]], np.uint8)


@pytest.mark.parametrize("name,drawdown", [("twill22_rising.wif", TWILL22), ("twill22_sinking.wif", 1 - TWILL22),
                                           ("satin5_liftplan.wif", SATIN5_LIFTPLAN)])
def test_wif_draft_renders_its_drawdown(mi, tmp_path, name, drawdown):
    (tmp_path / name).write_bytes((DATA / name).read_bytes())     # relative to the scene file
    n_picks, n_ends = 2 * drawdown.shape[0], 2 * drawdown.shape[1]
    got = top_indices(mi, top_view_xml(n_ends, n_picks, {"weave": name}), tmp_path)
    assert np.array_equal(got, ground_top(tile(drawdown, (n_picks, n_ends))))


@pytest.mark.parametrize("convention,warp_over_is_white", [("point_paper", False), ("virtual_loom", True)])
def test_weave_image_conventions(mi, tmp_path, convention, warp_over_is_white):
    W = parse_weave_spec("twill(up=2, down=1)")
    img = (W[::-1] == (1 if warp_over_is_white else 0)).astype(np.uint8) * 255   # top row = highest pick
    Image.fromarray(img).save(tmp_path / "unit.png")
    params = {"weave": "unit.png", "weave_convention": convention}
    got = top_indices(mi, top_view_xml(6, 6, params), tmp_path)
    assert np.array_equal(got, ground_top(tile(W, (6, 6))))


def test_inline_matrix_first_row_is_the_highest_pick(mi):
    # written top row first: pick 2 = "1 0 0", pick 1 = "0 1 0", pick 0 = "0 0 1" (an S diagonal)
    got = top_indices(mi, top_view_xml(6, 6, {"weave": "1 0 0; 0 1 0; 0 0 1"}))
    W = np.array([[0, 0, 1], [0, 1, 0], [1, 0, 0]], np.uint8)
    assert np.array_equal(got, ground_top(tile(W, (6, 6))))
