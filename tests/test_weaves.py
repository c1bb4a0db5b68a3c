"""Tests for mitsuba_fabric.model.weave: named weave units, parsers (text, image, WIF), techniques."""
from __future__ import annotations

from math import gcd
from pathlib import Path

import numpy as np
import pytest

from conftest import VIRTUAL_LOOM_ESPOLIN

from mitsuba_fabric import FabricError
from mitsuba_fabric.model.errors import FabricWarning
from mitsuba_fabric.model.weave import (SATIN_DEFAULT_STEPS, WEAVES, WeaveError, connected_components,
                                        damask, espolin, face_of, float_lengths, format_matrix_text,
                                        format_wif, get_weave_spec, lampas, load_mask, load_weave,
                                        load_weave_image, load_wif, parse_matrix_text, parse_weave_spec,
                                        parse_wif, read_wif, satin_default_step, resolve_weave,
                                        satin_valid_steps, save_weave_image, tile, weave_unit)

DATA = Path(__file__).parent / "data"
ESPOLIN = VIRTUAL_LOOM_ESPOLIN

from PIL import Image


# ------------------------------------------------------------------------------------------------
# helpers
# ------------------------------------------------------------------------------------------------

def runs(line) -> list[tuple[int, int]]:
    """Cyclic run-length encoding [(value, length), ...] starting at a value change (line not constant)."""
    line = np.asarray(line)
    k = int(np.flatnonzero(line != line[-1])[0])  # first element differing from the last -> run start
    r = np.roll(line, -k)
    out = []
    for v in r:
        if out and out[-1][0] == v:
            out[-1][1] += 1
        else:
            out.append([int(v), 1])
    return [tuple(x) for x in out]


def binding_points(W, value=0):
    return {(int(i), int(j)) for i, j in np.argwhere(W == value)}


def all_units():
    """A wide sample of every registry entry with its parameters."""
    out = []
    for name in WEAVES:
        out.append((name, {}))
    out += [("twill", dict(up=u, down=d, direction=s)) for u in range(1, 5) for d in range(1, 5)
            if u + d >= 3 for s in "ZS"]
    out += [("twill", dict(floats=(2, 1, 1, 2))), ("batavia", dict(n=3, direction="S")),
            ("roman_twill", dict(n=10, direction="S", face="weft"))]
    out += [("satin", dict(n=n, step=k, face=f)) for n in (5, 7, 8, 9, 10, 11, 12, 16)
            for k in satin_valid_steps(n) for f in ("warp", "weft")]
    out += [("irregular_satin", dict(n=7, steps=(3, 2))), ("irregular_satin", dict(n=7, steps=(3, 2, 3))),
            ("gros_warp", dict(n=3, m=2)), ("gros_weft", dict(n=4, m=2)), ("natte", dict(n=3)),
            ("extended_tabby", dict(warp_floats=(4, 1, 1, 2, 1, 1), weft_floats=(3, 3))),
            ("queen_satin", dict(face="weft")), ("crowfoot_satin", dict(face="weft"))]
    return out


# ------------------------------------------------------------------------------------------------
# registry and generic properties
# ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name,params", all_units(), ids=lambda x: str(x))
def test_every_unit_is_valid_and_interlaces(name, params):
    W = weave_unit(name, **params)
    assert W.dtype == np.uint8 and W.ndim == 2 and W.flags.c_contiguous
    assert set(np.unique(W)) <= {0, 1}
    # every pick and every end interlaces at least once in the repeat (no endless float)
    assert (W.min(axis=1) == 0).all() and (W.max(axis=1) == 1).all()
    assert (W.min(axis=0) == 0).all() and (W.max(axis=0) == 1).all()
    # the unit is minimal along neither axis only when intended: tiling preserves it
    assert np.array_equal(tile(W, (2 * W.shape[0], 3 * W.shape[1]))[W.shape[0]:2 * W.shape[0], :W.shape[1]], W)


def test_aliases_and_normalisation():
    assert np.array_equal(weave_unit("plain"), weave_unit("tabby"))
    assert np.array_equal(weave_unit("Natté"), weave_unit("natte"))
    assert np.array_equal(weave_unit("Gros de Tours"), weave_unit("gros_de_tours"))
    assert np.array_equal(weave_unit("regular-satin", n=8), weave_unit("satin", n=8))
    assert np.array_equal(weave_unit("cannele", warp_floats=(2, 1)), weave_unit("extended_tabby", warp_floats=(2, 1)))
    for spec in WEAVES.values():
        for a in spec.aliases:
            assert get_weave_spec(a) is spec


def test_registry_errors_name_the_parameter():
    with pytest.raises(WeaveError, match="unknown weave 'sattin'.*satin"):
        weave_unit("sattin")
    with pytest.raises(WeaveError, match="unknown parameter 'stepp'.*n, step, face"):
        weave_unit("satin", stepp=3)
    with pytest.raises(WeaveError, match=r"'step' = 4 is not coprime with n = 8; allowed steps for n = 8: 3, 5"):
        weave_unit("satin", n=8, step=4)
    with pytest.raises(WeaveError, match=r"'step' = 6 must satisfy 1 < step < n-1"):
        weave_unit("satin", n=7, step=6)
    with pytest.raises(WeaveError, match=r"'step' = 1"):
        weave_unit("satin", n=7, step=1)
    with pytest.raises(WeaveError, match=r"'n' = 6 has no regular satin"):
        weave_unit("satin", n=6)
    with pytest.raises(WeaveError, match=r"'n' = 4 is out of range; allowed: n >= 5"):
        weave_unit("satin", n=4)
    with pytest.raises(WeaveError, match=r"'direction' = 'X' is invalid; allowed: Z, S"):
        weave_unit("twill", direction="X")
    with pytest.raises(WeaveError, match=r"'up' must be an integer"):
        weave_unit("twill", up=2.5)
    with pytest.raises(WeaveError, match=r"'down' = 0 is out of range"):
        weave_unit("twill", up=2, down=0)
    with pytest.raises(WeaveError, match=r"must be >= 3 \(1/1 is tabby\)"):
        weave_unit("twill", up=1, down=1)
    with pytest.raises(WeaveError, match=r"either 'up'/'down' or 'floats'"):
        weave_unit("twill", up=3, floats=(1, 2))
    with pytest.raises(WeaveError, match=r"'n' = 7 must be even"):
        weave_unit("roman_twill", n=7)
    with pytest.raises(WeaveError, match=r"'face' = 'back' is invalid; allowed: warp, weft"):
        weave_unit("satin", face="back")
    with pytest.raises(WeaveError, match=r"'steps\[1\]' = 1 is out of range"):
        weave_unit("irregular_satin", n=6, steps=(3, 1))
    with pytest.raises(WeaveError, match=r"give a unit of 3 ends, not a multiple of n = 6"):
        weave_unit("irregular_satin", n=6, steps=(2, 2, 2))
    with pytest.raises(WeaveError, match=r"bind picks unevenly .*unbound picks: \[1, 3, 5\]"):
        weave_unit("irregular_satin", n=6, steps=(2, 2, 2, 2, 2, 2))
    with pytest.raises(WeaveError, match=r"'warp_floats\[0\]' = 0"):
        weave_unit("extended_tabby", warp_floats=(0, 1))
    # WeaveError is the project's FabricError, itself a ValueError
    assert issubclass(WeaveError, FabricError) and issubclass(WeaveError, ValueError)


def test_parse_weave_spec():
    assert np.array_equal(parse_weave_spec("satin(n=8, step=5, face=weft)"), weave_unit("satin", n=8, step=5, face="weft"))
    assert np.array_equal(parse_weave_spec("twill(up=3, down=1, direction=s)"), weave_unit("twill", up=3, down=1, direction="S"))
    assert np.array_equal(parse_weave_spec("irregular_satin(n=7, steps=[3,2,3])"),
                          weave_unit("irregular_satin", n=7, steps=(3, 2, 3)))
    assert np.array_equal(parse_weave_spec("extended tabby(warp_floats=4/1, weft_floats=(2,2))"),
                          weave_unit("extended_tabby", warp_floats=(4, 1), weft_floats=(2, 2)))
    assert np.array_equal(parse_weave_spec(" gros de Tours "), weave_unit("gros_de_tours"))
    with pytest.raises(WeaveError, match="argument 'n' must be key=value"):
        parse_weave_spec("satin(n)")
    with pytest.raises(WeaveError, match="'n' must be an integer"):
        parse_weave_spec("satin(n=eight)")


# ------------------------------------------------------------------------------------------------
# the tabby family
# ------------------------------------------------------------------------------------------------

def test_tabby_is_the_checkerboard():
    W = weave_unit("tabby")
    assert W.tolist() == [[1, 0], [0, 1]]
    big = tile(W, (7, 9))
    i, j = np.indices(big.shape)
    assert np.array_equal(big, ((i + j) % 2 == 0).astype(np.uint8))


@pytest.mark.parametrize("picks", [2, 3])
def test_gros_de_tours_rows_grouped(picks):
    W = weave_unit("gros_de_tours", picks=picks)
    assert W.shape == (2 * picks, 2)
    for g in range(2):
        rows = W[g * picks:(g + 1) * picks]
        assert (rows == rows[0]).all()                       # picks of one group in the same shed
    assert np.array_equal(W[0], 1 - W[picks])                # the two sheds are opposite
    assert (W.sum(axis=1) == 1).all()                        # each row is a tabby row
    assert float_lengths(W) == (picks, 1)


def test_gros_warp_and_weft():
    W = weave_unit("gros_warp", n=3, m=2)
    assert W.shape == (5, 2)
    assert sorted(length for _, length in runs(W[:, 0])) == [2, 3]
    assert float_lengths(W) == (3, 1)
    assert np.array_equal(weave_unit("gros_warp", n=2), weave_unit("gros_de_tours"))
    for n, m in [(3, 2), (4, 2), (3, 3), (5, 2)]:
        assert np.array_equal(weave_unit("gros_weft", n=n, m=m), weave_unit("gros_warp", n=n, m=m).T)
    G = weave_unit("gros_weft", n=4, m=2)
    assert G.shape == (2, 6) and float_lengths(G) == (1, 4)


@pytest.mark.parametrize("n", [2, 3, 4])
def test_natte_blocks(n):
    W = weave_unit("natte", n=n)
    assert W.shape == (2 * n, 2 * n)
    blocks = W.reshape(2, n, 2, n).transpose(0, 2, 1, 3)
    for a in range(2):
        for b in range(2):
            assert (blocks[a, b] == (1 if (a + b) % 2 == 0 else 0)).all()
    assert float_lengths(W) == (n, n) and face_of(W) == "even"


def test_louisine_is_2_ends_by_1_pick():
    W = weave_unit("louisine")
    assert W.tolist() == [[1, 1, 0, 0], [0, 0, 1, 1]]
    assert float_lengths(W) == (1, 2)


def test_extended_tabby_floats():
    wf = (4, 1, 1, 2, 1, 1)
    assert weave_unit("extended_tabby", warp_floats=wf, weft_floats=(3,)).shape == (10, 6)  # (3,) -> (3, 3)
    assert weave_unit("extended_tabby", warp_floats=(2, 1, 3)).shape == (12, 2)           # doubled
    W = weave_unit("extended_tabby", warp_floats=wf, weft_floats=(3, 1))
    assert W.shape == (10, 4)
    assert W[0, 0] == 1                                          # group (0, 0) is warp over
    for j in range(W.shape[1]):
        assert [length for _, length in runs(W[:, j])] in (list(wf), list(wf[1:] + wf[:1]), list(wf[-1:] + wf[:-1]))
    for i in range(W.shape[0]):
        assert sorted(length for _, length in runs(W[i])) == [1, 3]
    assert np.array_equal(weave_unit("extended_tabby"), weave_unit("tabby"))
    assert np.array_equal(weave_unit("extended_tabby", warp_floats=(2, 2)), weave_unit("gros_de_tours"))
    assert np.array_equal(weave_unit("extended_tabby", weft_floats=(2, 2)), weave_unit("louisine"))


# ------------------------------------------------------------------------------------------------
# twills
# ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("up,down", [(1, 2), (2, 1), (2, 2), (3, 1), (1, 3), (3, 2), (4, 4)])
@pytest.mark.parametrize("direction", ["Z", "S"])
def test_twill_structure_and_direction(up, down, direction):
    W = weave_unit("twill", up=up, down=down, direction=direction)
    n = up + down
    assert W.shape == (n, n)
    assert (W.sum(axis=1) == up).all() and (W.sum(axis=0) == up).all()
    assert runs(W[0]) in ([(1, up), (0, down)], [(0, down), (1, up)])
    assert W[0, :up].all()                                   # row 0 starts with the warp float at end 0
    s = 1 if direction == "Z" else -1
    for i in range(n):                                       # over-positions move +1 (Z) / -1 (S) end per pick
        assert np.array_equal(W[(i + 1) % n], np.roll(W[i], s))
    assert face_of(W) == ("warp" if up > down else "weft" if up < down else "even")
    assert float_lengths(W) == (up, down)
    # the other direction is the mirror image: mirrored rows move the opposite way
    O = weave_unit("twill", up=up, down=down, direction="S" if direction == "Z" else "Z")
    M = W[:, ::-1]
    for i in range(n):
        assert np.array_equal(M[(i + 1) % n], np.roll(M[i], -s))
        assert np.array_equal(O[(i + 1) % n], np.roll(O[i], -s))


def test_twill_direction_as_seen_in_text():
    # Text shows the top (highest) pick first: a Z twill's diagonal rises to the right, like "/".
    assert format_matrix_text(weave_unit("twill", up=1, down=2, direction="Z")) == "001\n010\n100"
    assert format_matrix_text(weave_unit("twill", up=1, down=2, direction="S")) == "010\n001\n100"


def test_multiple_twill_floats():
    W = weave_unit("twill", floats=(2, 1, 1, 2))
    assert W.shape == (6, 6)
    assert W[0].tolist() == [1, 1, 0, 1, 0, 0]
    for i in range(6):
        assert np.array_equal(W[(i + 1) % 6], np.roll(W[i], 1))


@pytest.mark.parametrize("n", [2, 3, 4])
def test_batavia_even_sided(n):
    W = weave_unit("batavia", n=n)
    assert np.array_equal(W, weave_unit("twill", up=n, down=n))
    assert face_of(W) == "even" and float_lengths(W) == (n, n)
    assert np.array_equal(weave_unit("batavia", n=n, direction="S"), weave_unit("twill", up=n, down=n, direction="S"))


@pytest.mark.parametrize("n", [6, 8, 10])
def test_roman_twill(n):
    W = weave_unit("roman_twill", n=n)
    assert W.shape == (n, n)
    expected = [1, 0] * (n // 2 - 2) + [1, 1, 1, 0]
    assert W[0].tolist() == expected
    for i in range(n):
        assert np.array_equal(W[(i + 1) % n], np.roll(W[i], 1))
    assert int(W.sum()) == n * (n // 2 + 1) and face_of(W) == "warp"
    assert float_lengths(W) == (3, 1)
    assert np.array_equal(weave_unit("roman_twill", n=n, face="weft"), 1 - W)


# ------------------------------------------------------------------------------------------------
# satins
# ------------------------------------------------------------------------------------------------

def _no_touching(points, shape):
    p, e = shape
    for (i, j) in points:
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                if (di, dj) != (0, 0) and (((i + di) % p, (j + dj) % e) in points):
                    return False
    return True


@pytest.mark.parametrize("n", [5, 7, 8, 9, 10, 11, 12, 13, 16])
def test_regular_satins(n):
    for k in satin_valid_steps(n):
        assert gcd(k, n) == 1 and 1 < k < n - 1
        W = weave_unit("satin", n=n, step=k)
        assert W.shape == (n, n)
        assert ((W == 0).sum(axis=1) == 1).all() and ((W == 0).sum(axis=0) == 1).all()
        pts = binding_points(W)
        assert pts == {(i, (k * i) % n) for i in range(n)}
        assert _no_touching(pts, W.shape)
        assert float_lengths(W) == (n - 1, 1) and face_of(W) == "warp"
        V = weave_unit("satin", n=n, step=k, face="weft")
        assert np.array_equal(V, 1 - W)
        assert ((V == 1).sum(axis=1) == 1).all() and ((V == 1).sum(axis=0) == 1).all()
        # steps k and n - k are mirror images
        M = weave_unit("satin", n=n, step=n - k)
        assert np.array_equal(M, np.roll(W[:, ::-1], 1, axis=1))


def test_satin_default_table():
    assert SATIN_DEFAULT_STEPS == {5: 2, 7: 2, 8: 3, 9: 2, 10: 3, 11: 3, 12: 5, 13: 5, 14: 3, 15: 4, 16: 3}
    for n, k in SATIN_DEFAULT_STEPS.items():
        assert satin_default_step(n) == k
        assert np.array_equal(weave_unit("satin", n=n), weave_unit("satin", n=n, step=k))
    assert satin_valid_steps(8) == [3, 5] and satin_valid_steps(6) == [] and satin_valid_steps(4) == []


def test_queen_satin():
    W = weave_unit("queen_satin")
    assert W.shape == (6, 6)
    assert ((W == 0).sum(axis=1) == 1).all() and ((W == 0).sum(axis=0) == 1).all()
    picks = [int(np.flatnonzero(W[:, j] == 0)[0]) for j in range(6)]
    assert [(picks[(j + 1) % 6] - picks[j]) % 6 for j in range(6)] == [2, 3, 4, 4, 3, 2]
    assert _no_touching(binding_points(W), W.shape)
    assert np.array_equal(weave_unit("queen_satin", face="weft"), 1 - W)


def test_crowfoot_satin():
    W = weave_unit("crowfoot_satin")
    assert W.shape == (4, 4)
    assert binding_points(W) == {(0, 0), (1, 1), (2, 3), (3, 2)}
    assert float_lengths(W) == (3, 1)
    assert weave_unit("crowfoot_satin", face="weft").sum() == 4


@pytest.mark.parametrize("n,steps,ends", [(6, (4, 3), 12), (7, (3, 2), 14), (7, (3, 2, 3), 21), (8, (3,), 8)])
def test_irregular_satin_rectangular_units(n, steps, ends):
    W = weave_unit("irregular_satin", n=n, steps=steps)
    assert W.shape == (n, ends)
    assert ((W == 0).sum(axis=0) == 1).all()                 # one binding point per end
    assert ((W == 0).sum(axis=1) == ends // n).all()         # every pick bound equally often
    picks = [int(np.flatnonzero(W[:, j] == 0)[0]) for j in range(ends)]
    assert picks[0] == 0
    assert [(picks[(j + 1) % ends] - picks[j]) % n for j in range(ends)] == [steps[j % len(steps)] for j in range(ends)]
    assert _no_touching(binding_points(W), W.shape)


def test_irregular_satin_constant_step_is_regular_satin_along_ends():
    # per-end step 3 on 8 picks = per-pick step 3^-1 mod 8 = 3
    assert np.array_equal(weave_unit("irregular_satin", n=8, steps=(3,)), weave_unit("satin", n=8, step=3))
    assert np.array_equal(weave_unit("irregular_satin", n=7, steps=(3,)), weave_unit("satin", n=7, step=5))


# ------------------------------------------------------------------------------------------------
# inline text
# ------------------------------------------------------------------------------------------------

def test_inline_formats_and_flip():
    a = parse_matrix_text("1 0 1 0; 0 1 0 1")
    b = parse_matrix_text("1010\n0101\n")
    c = parse_matrix_text("\n  1,0,1,0 ;\n 0,1,0,1\n")
    assert np.array_equal(a, b) and np.array_equal(a, c)
    assert a.dtype == np.uint8 and a.shape == (2, 4)
    # first written row is the highest pick
    assert a[1].tolist() == [1, 0, 1, 0] and a[0].tolist() == [0, 1, 0, 1]
    W = parse_matrix_text("100\n000\n000")
    assert W[2, 0] == 1 and W.sum() == 1


@pytest.mark.parametrize("name,params", all_units()[:40], ids=lambda x: str(x))
def test_inline_round_trip(name, params):
    W = weave_unit(name, **params)
    assert np.array_equal(parse_matrix_text(format_matrix_text(W)), W)
    assert np.array_equal(parse_matrix_text(format_matrix_text(W, row_sep="; ", col_sep=" ")), W)


def test_inline_errors():
    with pytest.raises(WeaveError, match=r"line 2, column 3: unexpected character 'x'"):
        parse_matrix_text("1010\n01x1")
    with pytest.raises(WeaveError, match=r"line 1, column 10: unexpected character '2'"):
        parse_matrix_text("1 0 1 0; 2 1 0 1")
    with pytest.raises(WeaveError, match=r"row 2 \(line 1, column 10\) has 3 entries, but row 1 has 4"):
        parse_matrix_text("1 0 1 0; 0 1 0")
    with pytest.raises(WeaveError, match="no matrix rows"):
        parse_matrix_text(" ;\n ")
    with pytest.raises(WeaveError, match=r"my_prop: line 1, column 2"):
        parse_matrix_text("1.0", source="my_prop")


# ------------------------------------------------------------------------------------------------
# images
# ------------------------------------------------------------------------------------------------

def test_image_conventions_and_flip(tmp_path):
    # 3 x 2 image, top row first: black pixel at top-left
    px = np.array([[0, 255, 255], [255, 255, 255]], dtype=np.uint8)
    p = tmp_path / "w.png"
    Image.fromarray(px, "L").save(p)
    W = load_weave_image(p)                                # point paper: black = warp over
    assert W.shape == (2, 3)
    assert W.tolist() == [[0, 0, 0], [1, 0, 0]]            # top image row = highest pick i = 1
    V = load_weave_image(p, convention="virtual_loom")     # white = warp over
    assert np.array_equal(V, 1 - W)


@pytest.mark.parametrize("convention", ["point_paper", "virtual_loom"])
def test_image_round_trip(tmp_path, convention):
    for k, (name, params) in enumerate(all_units()[::7]):
        W = weave_unit(name, **params)
        p = tmp_path / f"{k}.png"
        save_weave_image(W, p, convention=convention)
        assert np.array_equal(load_weave_image(p, convention=convention), W)
        assert np.array_equal(load_weave(p, convention=convention), W)


def test_image_modes(tmp_path):
    W = weave_unit("twill", up=2, down=1)
    px = np.where(W[::-1] == 1, 0, 255).astype(np.uint8)
    Image.fromarray(px, "L").convert("1").save(tmp_path / "a.png")
    Image.fromarray(np.stack([px] * 3, -1), "RGB").save(tmp_path / "b.png")
    Image.fromarray(px, "L").convert("P").save(tmp_path / "c.png")
    rgba = np.dstack([px, px, px, np.full_like(px, 255)])
    Image.fromarray(rgba, "RGBA").save(tmp_path / "d.png")
    for f in "abcd":
        assert np.array_equal(load_weave_image(tmp_path / f"{f}.png"), W), f


def test_image_errors(tmp_path):
    grey = np.array([[0, 255], [128, 0]], dtype=np.uint8)
    Image.fromarray(grey, "L").save(tmp_path / "g.png")
    with pytest.raises(WeaveError, match=r"g.png: 1 pixel\(s\) are neither black.*\(x=0, y=1\) = 128.*threshold"):
        load_weave_image(tmp_path / "g.png")
    W = load_weave_image(tmp_path / "g.png", threshold=127)   # 128 > 127 -> light -> weft over
    assert W.tolist() == [[0, 1], [1, 0]]
    W = load_weave_image(tmp_path / "g.png", threshold=200)   # 128 <= 200 -> dark -> warp over
    assert W.tolist() == [[1, 1], [1, 0]]
    col = np.zeros((2, 2, 3), dtype=np.uint8)
    col[0, 1] = (255, 0, 0)
    Image.fromarray(col, "RGB").save(tmp_path / "c.png")
    with pytest.raises(WeaveError, match=r"pixel \(x=1, y=0\) has colour \(255, 0, 0\)"):
        load_weave_image(tmp_path / "c.png")
    rgba = np.zeros((2, 2, 4), dtype=np.uint8)
    rgba[..., 3] = 255
    rgba[1, 0, 3] = 10
    Image.fromarray(rgba, "RGBA").save(tmp_path / "t.png")
    with pytest.raises(WeaveError, match=r"pixel \(x=0, y=1\) is not opaque"):
        load_weave_image(tmp_path / "t.png")
    with pytest.raises(WeaveError, match="'convention' = 'vl' is invalid; allowed: point_paper, virtual_loom"):
        load_weave_image(tmp_path / "g.png", convention="vl")
    with pytest.raises(WeaveError, match="'threshold' = 255 is invalid"):
        load_weave_image(tmp_path / "g.png", threshold=255)
    with pytest.raises(WeaveError, match="file not found"):
        load_weave_image(tmp_path / "missing.png")
    (tmp_path / "junk.png").write_bytes(b"not a png")
    with pytest.raises(WeaveError, match="cannot read image"):
        load_weave_image(tmp_path / "junk.png")


# ------------------------------------------------------------------------------------------------
# WIF
# ------------------------------------------------------------------------------------------------

TWILL_22_DRAWDOWN = np.array([  # pick 1 first (bottom), end 1 first (left), rising shed
    [1, 1, 0, 0, 1, 1, 0, 0],
    [0, 1, 1, 0, 0, 1, 1, 0],
    [0, 0, 1, 1, 0, 0, 1, 1],
    [1, 0, 0, 1, 1, 0, 0, 1],
] * 2, dtype=np.uint8)


def test_wif_twill_rising_shed():
    d = read_wif(DATA / "twill22_rising.wif")
    assert (d.shafts, d.treadles, d.ends, d.picks, d.rising_shed) == (4, 4, 8, 8, True)
    assert d.tieup[4] == (1, 4)
    W = d.drawdown
    assert np.array_equal(W, TWILL_22_DRAWDOWN)
    assert np.array_equal(W, tile(weave_unit("twill", up=2, down=2, direction="Z"), (8, 8)))
    assert np.array_equal(load_weave(DATA / "twill22_rising.wif"), W)


def test_wif_sinking_shed_inverts():
    W = load_wif(DATA / "twill22_sinking.wif")
    assert np.array_equal(W, 1 - TWILL_22_DRAWDOWN)


def test_wif_liftplan_satin():
    d = read_wif(DATA / "satin5_liftplan.wif")
    assert d.tieup is None and d.liftplan is not None
    assert np.array_equal(d.drawdown, weave_unit("satin", n=5, step=2))


@pytest.mark.parametrize("name,params", all_units()[::5], ids=lambda x: str(x))
def test_wif_round_trip(name, params):
    W = weave_unit(name, **params)
    assert np.array_equal(parse_wif(format_wif(W)).drawdown, W)


def _wif_variant(tmp_path, replace: dict[str, str], name="bad.wif") -> Path:
    text = (DATA / "twill22_rising.wif").read_text()
    for a, b in replace.items():
        assert a in text, a
        text = text.replace(a, b)
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("replace,message", [
    ({"[WEFT]\nThreads=8\n": "", "WEFT=yes\n": ""}, r"bad.wif: missing section \[WEFT\]"),
    ({"[WEFT]\nThreads=8\n": ""}, r"bad.wif: \[CONTENTS\] key 'weft' \(line \d+\) says section \[WEFT\] is present"),
    ({"Shafts=4": "Shafts=four"}, r"bad.wif: \[WEAVING\] key 'Shafts' \(line \d+\): expected an integer >= 1, got 'four'"),
    ({"Shafts=4\n": ""}, r"bad.wif: \[WEAVING\] missing key 'Shafts'"),
    ({"6=2\n7=3": "6=2\n7=9"}, r"bad.wif: \[THREADING\] key '7' \(line \d+\): shaft 9 exceeds the number of shafts = 4"),
    ({"8=4\n\n[TIEUP]": "8=4\n9=1\n\n[TIEUP]"}, r"\[THREADING\] key '9' \(line \d+\): warp thread 9 exceeds \[WARP\] Threads = 8"),
    ({"4=4,1": "4=4,x"}, r"\[TIEUP\] key '4' \(line \d+\): expected an integer >= 0, got 'x'"),
    ({"[TREADLING]\n1=1": "[TREADLING]\n1=5"}, r"\[TREADLING\] key '1' \(line \d+\): treadle 5 exceeds"),
    ({"Rising Shed=yes": "Rising Shed=maybe"}, r"\[WEAVING\] key 'Rising Shed' \(line \d+\): expected yes/no"),
    ({"Version=1.1": "Version=2.0"}, r"\[WIF\] key 'Version': unsupported version '2.0'"),
    ({"[TIEUP]\n1=1,2\n": "[TIEUP]\n1=1,2\n1=3\n"}, r"\[TIEUP\] key '1' \(line \d+\) is given twice"),
    ({"[TIEUP]\n1=1,2\n": "[TIEUP]\n1 1,2\n"}, r"\[TIEUP\] line \d+: expected 'key=value', got '1 1,2'"),
    ({"; 2/2 twill": "Version=1.1\n; 2/2 twill"}, r"line 1: 'Version=1.1' appears before any \[SECTION\]"),
    ({"[TREADLING]": "[TREADLINGX]"}, r"\[CONTENTS\] key 'treadling' .* section \[TREADLING\] is present, but it is missing"),
    ({"[WEAVING]": "[WIF]"}, r"section \[WIF\] appears twice"),
])
def test_wif_malformed(tmp_path, replace, message):
    p = _wif_variant(tmp_path, replace)
    with pytest.raises(WeaveError, match=message):
        read_wif(p)


def test_wif_missing_shedding(tmp_path):
    text = (DATA / "twill22_rising.wif").read_text()
    text = text.split("[TIEUP]")[0].replace("TIEUP=yes\nTREADLING=yes\n", "")
    with pytest.raises(WeaveError, match=r"x.wif: missing section \[LIFTPLAN\] or \[TIEUP\] \+ \[TREADLING\]"):
        parse_wif(text, source="x.wif")
    with pytest.raises(WeaveError, match="WIF file not found"):
        read_wif(tmp_path / "nope.wif")


def test_wif_as_weaving_programs_write_it(tmp_path):
    """What drafts from other programs contain, where the meaning is unambiguous: spaces around
    '=', other boolean spellings, a liftplan-only draft declaring Treadles=0."""
    spaced = _wif_variant(tmp_path, {"Shafts=4": "Shafts = 4", "Rising Shed=yes": "Rising Shed = true",
                                     "[TIEUP]\n1=1,2": "[TIEUP]\n1 = 1, 2"}, name="spaced.wif")
    assert np.array_equal(read_wif(spaced).drawdown, TWILL_22_DRAWDOWN)
    text = (DATA / "satin5_liftplan.wif").read_text()
    assert "Treadles" not in text
    d = parse_wif(text.replace("[WEAVING]\n", "[WEAVING]\nTreadles=0\n"), source="liftplan.wif")
    assert d.treadles is None and np.array_equal(d.drawdown, weave_unit("satin", n=5, step=2))
    with pytest.raises(WeaveError, match=r"\[WEAVING\] key 'Treadles' \(line \d+\): expected an integer >= 0, got '-1'"):
        parse_wif(text.replace("[WEAVING]\n", "[WEAVING]\nTreadles=-1\n"), source="liftplan.wif")


def test_wif_tieup_above_the_declared_treadles_raises_the_count(tmp_path):
    """Online collections' drafts often tie treadles above [WEAVING] Treadles: the tie-up lines say
    which treadles exist, so they are used, with a warning naming both counts."""
    p = _wif_variant(tmp_path, {"Treadles=4": "Treadles=3"}, name="tied.wif")
    with pytest.warns(FabricWarning, match=r"tied.wif: \[TIEUP\] ties treadles up to 4, above \[WEAVING\] "
                                           r"Treadles = 3; using 4 treadles"):
        d = read_wif(p)
    assert d.treadles == 4 and np.array_equal(d.drawdown, TWILL_22_DRAWDOWN)
    # a treadling that uses a treadle nothing ties is still an error
    with pytest.warns(FabricWarning), \
            pytest.raises(WeaveError, match=r"\[TREADLING\] key '1' \(line \d+\): treadle 5 exceeds"):
        read_wif(_wif_variant(tmp_path, {"Treadles=4": "Treadles=3", "[TREADLING]\n1=1": "[TREADLING]\n1=5"}))


def test_wif_unlisted_threads_and_comments():
    text = """[WIF]
Version=1.1
[WEAVING]
Shafts=2
Rising Shed=yes
[WARP]
Threads=3
[WEFT]
Threads=2
[THREADING]
; end 3 is unthreaded
1=1
2=2
[LIFTPLAN]
1=1
2=
"""
    W = parse_wif(text).drawdown
    assert W.tolist() == [[1, 0, 0], [0, 0, 0]]


# ------------------------------------------------------------------------------------------------
# load_weave dispatch
# ------------------------------------------------------------------------------------------------

def test_load_weave_dispatch(tmp_path):
    assert np.array_equal(load_weave("1 0; 0 1"), weave_unit("tabby")[::-1])
    assert np.array_equal(load_weave("satin(n=7, step=3)"), weave_unit("satin", n=7, step=3))
    (tmp_path / "m.txt").write_text("110\n011\n101\n")
    assert np.array_equal(load_weave(tmp_path / "m.txt"), parse_matrix_text("110\n011\n101"))
    with pytest.raises(WeaveError, match="unknown weave file type '.xyz'"):
        load_weave(tmp_path / "m.xyz")


def test_resolve_weave_for_scene_properties(tmp_path):
    assert np.array_equal(resolve_weave("plain"), weave_unit("tabby"))
    assert np.array_equal(resolve_weave("twill(up=3, down=1, direction=S)"),
                          weave_unit("twill", up=3, down=1, direction="S"))
    assert np.array_equal(resolve_weave("1 1 0; 0 1 1; 1 0 1"), parse_matrix_text("110\n011\n101"))
    assert np.array_equal(resolve_weave([[1, 0], [0, 1]]), weave_unit("tabby"))
    assert np.array_equal(resolve_weave("twill22_rising.wif", base_dir=DATA), TWILL_22_DRAWDOWN)
    W = weave_unit("satin", n=8)
    save_weave_image(W, tmp_path / "s.png", convention="virtual_loom")
    assert np.array_equal(resolve_weave("s.png", base_dir=tmp_path, convention="virtual_loom"), W)
    assert np.array_equal(resolve_weave(str(tmp_path / "s.png")), 1 - W)   # default point-paper colours
    with pytest.raises(ValueError, match="unknown weave 'velvet'"):
        resolve_weave("velvet")
    with pytest.raises(ValueError, match="values must be 0 or 1"):
        resolve_weave([[2, 0]])
    with pytest.raises(ValueError, match="empty value"):
        resolve_weave("  ")
    with pytest.raises(ValueError, match="WIF file not found"):
        resolve_weave("missing.wif", base_dir=tmp_path)


# ------------------------------------------------------------------------------------------------
# masks and techniques
# ------------------------------------------------------------------------------------------------

def _save_mask(path, rows_top_first):
    Image.fromarray(np.asarray(rows_top_first, dtype=np.uint8), "L").save(path)


def test_load_mask_threshold_flip_resample(tmp_path):
    _save_mask(tmp_path / "m.png", [[255, 127, 128, 0],
                                    [0, 0, 0, 0],
                                    [0, 0, 0, 200]])
    m = load_mask(tmp_path / "m.png")
    assert m.dtype == bool and m.shape == (3, 4)
    assert m[2].tolist() == [True, False, True, False]         # top image row = highest pick
    assert m[0].tolist() == [False, False, False, True]
    assert np.array_equal(load_mask(tmp_path / "m.png", shape=(3, 4), resample="error"), m)
    up = load_mask(tmp_path / "m.png", shape=(6, 8))
    assert np.array_equal(up, np.repeat(np.repeat(m, 2, axis=0), 2, axis=1))
    down = load_mask(tmp_path / "m.png", shape=(3, 2))        # centres of ends 0..1 sample columns 1, 3
    assert np.array_equal(down, m[:, [1, 3]])
    with pytest.raises(WeaveError, match=r"m.png: image is 4 x 3 pixels \(ends x picks\) but the fabric is 8 x 6"):
        load_mask(tmp_path / "m.png", shape=(6, 8), resample="error")
    with pytest.raises(WeaveError, match="'resample' = 'bilinear' is invalid"):
        load_mask(tmp_path / "m.png", resample="bilinear")
    rgba = np.zeros((1, 2, 4), dtype=np.uint8)
    rgba[0, :, :3] = 255
    rgba[0, :, 3] = (255, 0)                                   # transparent = outside
    Image.fromarray(rgba, "RGBA").save(tmp_path / "a.png")
    assert load_mask(tmp_path / "a.png").tolist() == [[True, False]]


def test_damask_inside_base_outside_inverse():
    base = weave_unit("satin", n=5)
    bg = np.ones((10, 15), dtype=bool)
    bg[3:7, 4:11] = False                                      # the figure
    D = damask(base, bg)
    T = tile(base, bg.shape)
    assert np.array_equal(D[bg], T[bg]) and np.array_equal(D[~bg], 1 - T[~bg])
    F = weave_unit("twill", up=1, down=3)
    D2 = damask(base, bg, figure=F)
    assert np.array_equal(D2[~bg], tile(F, bg.shape)[~bg])
    assert np.array_equal(damask("satin(n=5)", bg), D)
    with pytest.raises(WeaveError, match="background mask: expected a non-empty 2-D"):
        damask(base, np.ones(5, dtype=bool))


def test_espolin_synthetic():
    z = np.zeros((4, 20), dtype=bool)
    z[1, 3:6] = True
    z[1, 10:15] = True                                         # a hole 6..9 in row 1
    z[3, 0:20] = True
    (w,) = espolin(z, binding_step=4, binding_shift=1)
    assert w.first.tolist() == [-1, 3, -1, 0] and w.last.tolist() == [-1, 14, -1, 19]
    assert not w.present[0].any() and not w.present[2].any()
    assert np.flatnonzero(w.present[1]).tolist() == list(range(3, 15))
    # ties where (j - 1 * i) % 4 == 0 inside the zone: row 1 -> j = 5, 13 (9 is in the hole)
    assert np.flatnonzero(w.tie[1]).tolist() == [5, 13]
    assert np.flatnonzero(w.tie[3]).tolist() == [3, 7, 11, 15, 19]
    assert not w.face[1, 6:10].any()                           # hole: on the back
    assert np.array_equal(w.face, z & ~w.tie)
    assert not (w.face & w.tie).any() and not ((w.face | w.tie) & ~w.present).any()
    (w2,) = espolin(z, binding_step=4, binding_shift=1, margin=1, min_length=13)
    assert w2.first.tolist() == [-1, 2, -1, 0] and w2.last.tolist() == [-1, 15, -1, 19]
    (w3,) = espolin(z, binding_step=4, binding_shift=1, min_length=13)
    assert w3.first[1] == -1 and not w3.present[1].any()
    parts = espolin({"m": z}, split_components=True)
    assert [p.name for p in parts] == ["m#0", "m#1", "m#2"]
    assert np.flatnonzero(parts[0].present[1]).tolist() == [3, 4, 5]
    with pytest.raises(WeaveError, match=r"'binding_step' = 1 is invalid; allowed: integer >= 2"):
        espolin(z, binding_step=1)
    with pytest.raises(WeaveError, match=r"zone mask 'zone1': shape \(4, 19\) differs from \(4, 20\)"):
        espolin([z, z[:, :19]])


def test_connected_components_8_connectivity():
    m = np.zeros((4, 6), dtype=bool)
    m[0, 0] = m[1, 1] = True        # diagonal contact -> one component
    m[3, 4:6] = True
    comps = connected_components(m)
    assert len(comps) == 2
    assert comps[0].sum() == 2 and comps[1].sum() == 2
    assert np.array_equal(comps[0] | comps[1], m)


def test_lampas_synthetic():
    z = np.zeros((4, 9), dtype=bool)
    z[:, 2:6] = True
    (w,) = lampas(z, binding_weave="tabby", ratio=4, offset=1)
    # binding ends half way between main ends 1|2 and 5|6 (one per 4 main ends, as many as fit)
    assert w.binding_left.tolist() == [1, 5]
    assert w.present.all() and np.array_equal(w.face, z)
    B = weave_unit("tabby")
    for i in range(4):
        for b, jl in enumerate([1, 5]):
            over = B[i % 2, b % 2] == 1
            assert w.binding_over[i, b] == over
            face = z[i, jl] and z[i, jl + 1]
            assert w.face_at_binding[i, b] == face
            assert w.tie_face[i, b] == (face and over) and w.tie_back[i, b] == (not face and not over)
    # binding end 0 lies between main end 1 (back) and 2 (face): the weft is not on the face there
    assert not w.face_at_binding[:, 0].any() and w.face_at_binding[:, 1].tolist() == [False] * 4
    (c,) = lampas(np.ones((4, 9), bool), ratio=3, offset=0)
    assert c.binding_left.tolist() == [0, 3, 6] and c.face_at_binding.all()
    assert c.tie_face.tolist() == (c.binding_over).tolist() and not c.tie_back.any()
    (b,) = lampas(z, ratio=3, offset=2, continuous=False, binding_weave=weave_unit("twill", up=1, down=3))
    assert b.first.tolist() == [2] * 4 and b.last.tolist() == [5] * 4
    assert not b.present[:, [0, 1, 6, 7, 8]].any()
    assert b.binding_left.tolist() == [2, 5] and not b.at_binding[:, 1].any()     # run ends at main end 5
    with pytest.raises(WeaveError, match="'ratio' = 1 is invalid"):
        lampas(z, ratio=1)
    with pytest.raises(WeaveError, match=r"'offset' = 4 is invalid; allowed: integer in \[0, 3\]"):
        lampas(z, ratio=4, offset=4)


# ------------------------------------------------------------------------------------------------
# espolín on the real Virtual Loom masks (external example data; see conftest.py)
# ------------------------------------------------------------------------------------------------

@pytest.mark.virtual_loom
def test_espolin_real_masks():
    zones = {f"zone{k}": load_mask(ESPOLIN / f"zone{k}.png", shape=(300, 450), resample="error") for k in range(1, 9)}
    bg = load_mask(ESPOLIN / "background.png", shape=(300, 450), resample="error")
    assert bg.all()
    shares = {"zone1": 0.011, "zone7": 0.214, "zone8": 0.031}
    for k, s in shares.items():
        assert abs(zones[k].mean() - s) < 0.001, k
    step, shift = 6, 2
    wefts = espolin(zones, binding_step=step, binding_shift=shift)
    assert [w.name for w in wefts] == list(zones)
    jj = np.arange(450)
    for w in wefts:
        z = zones[w.name]
        assert w.present.shape == (300, 450)
        for i in range(300):
            cols = np.flatnonzero(z[i])
            if cols.size == 0:
                assert not w.present[i].any() and w.first[i] == w.last[i] == -1
                continue
            # present exactly between the first and last zone pixel of the row
            assert np.array_equal(np.flatnonzero(w.present[i]), np.arange(cols[0], cols[-1] + 1))
            assert (w.first[i], w.last[i]) == (cols[0], cols[-1])
            ties = (jj - shift * i) % step == 0
            # on the face inside the zone except at the binding points
            assert np.array_equal(w.face[i], z[i] & ~ties)
            assert np.array_equal(w.tie[i], z[i] & ties)
        # tie positions shift by binding_shift per pick
        i_nz = [i for i in range(299) if w.tie[i].any() and w.tie[i + 1].any()]
        for i in i_nz[:5]:
            a = int(np.flatnonzero(w.tie[i])[0]) % step
            b = int(np.flatnonzero(w.tie[i + 1])[0]) % step
            assert (b - a) % step == shift
    # gold zone 7: large motif: long floats, ties roughly every 6th crossing
    w7 = wefts[6]
    assert 0.12 < w7.tie[zones["zone7"]].mean() < 0.22
    # damask over the real background is the plain base weave (background is all white)
    assert np.array_equal(damask(weave_unit("satin", n=8), bg), tile(weave_unit("satin", n=8), bg.shape))
