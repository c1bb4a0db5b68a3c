"""Shards and merge: the shards of a render, merged in any order, equal the unsplit render bit for
bit (single-threaded, where Mitsuba's film accumulation is deterministic); windows are stitched
into a film beyond the single-render limit; shards of different renders and incomplete sets are
refused with one line."""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from mitsuba_fabric.imageio import read_exr

SCENE = str(Path(__file__).resolve().parent.parent / "scenes" / "default.xml")
RENDER = ["--spp", "7", "--passes", "3", "--resolution", "24x16", "--no-progress"]


@pytest.fixture
def one_thread(mi):
    """Mitsuba's LLVM film accumulates samples with atomic adds whose order varies with thread
    timing (renders of one seed differ by ~1 ulp); one thread makes a render reproducible."""
    import drjit as dr
    n = dr.thread_count()
    dr.set_thread_count(1)
    yield
    dr.set_thread_count(n)


def _run(*args):
    from mitsuba_fabric.cli import main
    return main([str(a) for a in args])


def _shards(tmp_path, n, extra=(), scene=SCENE, tag="s"):
    paths = []
    for i in range(n):
        out = tmp_path / f"{tag}{i}of{n}"
        assert _run("render", scene, "-o", out, *RENDER, "--shard", f"{i}/{n}", *extra) == 0
        paths.append(str(out) + ".shard.npz")
    return paths


def _assert_identical(a, b):
    assert sorted(a) == sorted(b)
    for k in a:
        assert a[k].dtype == b[k].dtype and np.array_equal(a[k], b[k]), k
    for k in ("spp", "passes", "variance_dof", "seed", "scene_sha256", "renderer_sources_sha256"):
        assert a.metadata[k] == b.metadata[k], k


def test_merged_shards_equal_the_unsplit_render(mi, tmp_path, one_thread):
    assert _run("render", SCENE, "-o", tmp_path / "full", *RENDER) == 0
    full = read_exr(tmp_path / "full.exr")
    assert full.metadata["variance_dof"] == "2" and "variance" in full
    two, three = _shards(tmp_path, 2), _shards(tmp_path, 3)
    for order in (two[::-1], [three[2], three[0], three[1]]):
        assert _run("merge", tmp_path / "merged", *order) == 0
        merged = read_exr(tmp_path / "merged.exr")
        _assert_identical(full, merged)
        assert merged.metadata["merged_shards"] == str(len(order))
    # a planted defect: a pass rendered with another seed (as a shard of a different render) changes
    # the merged image, which the comparison sees
    other = _shards(tmp_path, 2, extra=("--seed", "1"), tag="seed1")
    assert _run("merge", tmp_path / "other", two[0], other[1]) == 1
    assert _run("merge", tmp_path / "other", *other) == 0
    assert not np.array_equal(read_exr(tmp_path / "other.exr")["rgb"], full["rgb"])


def test_shard_seeds_are_the_unsplit_passes(mi, tmp_path, one_thread):
    from mitsuba_fabric.jobs import render as R
    paths = _shards(tmp_path, 3)
    data = [np.load(p) for p in paths]
    metas = [json.loads(bytes(d["meta"]).decode()) for d in data]
    assert [m["pass_indices"] for m in metas] == [[0], [1], [2]]
    assert [m["pass_spp"] for m in metas] == [[3], [2], [2]]
    # pass 1 is Mitsuba's own render of 2 spp with the unsplit render's seed for pass 1
    scene = R.load_scene(SCENE, (24, 16))
    own = np.array(mi.render(scene, spp=2, seed=R.pass_seed(0, 1)), np.float32)
    assert np.array_equal(own, data[1]["pass_1"])


def _tile_args(x, y, w, h):
    return ("--crop", f"{x},{y},{w},{h}")


def test_windows_stitch_into_a_film_beyond_the_render_limit(mi, tmp_path, monkeypatch, capsys):
    from mitsuba_fabric.jobs import render as R
    monkeypatch.setattr(R, "MAX_PIXELS", 200)            # the 24x16 film is over the limit, a 12x16 window not
    assert _run("render", SCENE, "-o", tmp_path / "full", *RENDER) == 2
    assert "at most 200" in capsys.readouterr().err
    left = _shards(tmp_path, 2, extra=_tile_args(0, 0, 12, 16), tag="left")
    right = _shards(tmp_path, 2, extra=_tile_args(12, 0, 12, 16), tag="right")
    assert _run("merge", tmp_path / "stitched", right[1], *left, right[0]) == 0
    stitched = read_exr(tmp_path / "stitched.exr")
    assert stitched["rgb"].shape == (16, 24, 3) and stitched.metadata["resolution"] == "24x16"
    for name, paths, x in (("left", left, 0), ("right", right, 12)):
        assert _run("merge", tmp_path / name, *paths) == 0
        tile = read_exr(tmp_path / f"{name}.exr")
        for k in tile:
            assert np.array_equal(stitched[k][:, x:x + 12], tile[k]), (name, k)
    # each window is at its place in the film: its pixel-centre depth is the whole film's there
    monkeypatch.setattr(R, "MAX_PIXELS", 1 << 24)
    whole = R.pixel_centre_aovs(R.load_scene(SCENE, (24, 16)))
    assert np.allclose(stitched["depth"], whole["depth"], rtol=1e-5, atol=1e-6)
    # windows that overlap or leave a gap are refused
    assert _run("merge", tmp_path / "bad", *left, *right, *_shards(tmp_path, 1, extra=_tile_args(6, 0, 12, 16),
                                                                     tag="mid")) == 1
    assert "overlap" in capsys.readouterr().err
    part = _shards(tmp_path, 1, extra=_tile_args(12, 0, 6, 16), tag="part")
    assert _run("merge", tmp_path / "bad", *left, *part) == 1
    assert "uncovered" in capsys.readouterr().err
    assert not (tmp_path / "bad.exr").exists()


def _one_line_error(capsys, *words):
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "\n" not in err, err
    for w in words:
        assert w in err, err


def test_merge_refuses_shards_of_different_renders(mi, tmp_path, capsys):
    base = _shards(tmp_path, 2)
    assert _run("merge", tmp_path / "m", base[0]) == 1
    _one_line_error(capsys, "passes [1, 2] missing")
    assert _run("merge", tmp_path / "m", base[0], base[0], base[1]) == 1
    _one_line_error(capsys, "given twice")
    edited = tmp_path / "edited.xml"
    edited.write_text(Path(SCENE).read_text().replace("<scene", "<!-- edited -->\n<scene", 1))
    os.symlink(Path(SCENE).parent / "masks", tmp_path / "masks")
    other_scene = _shards(tmp_path, 2, scene=str(edited), tag="edited")
    assert _run("merge", tmp_path / "m", base[0], other_scene[1]) == 1
    _one_line_error(capsys, "different renders", "scene_sha256")
    other_spp = []
    for i in range(2):
        out = tmp_path / f"spp{i}"
        assert _run("render", SCENE, "-o", out, "--spp", "8", *RENDER[2:], "--shard", f"{i}/2") == 0
        other_spp.append(str(out) + ".shard.npz")
    assert _run("merge", tmp_path / "m", base[0], other_spp[1]) == 1
    _one_line_error(capsys, "different renders", "spp")
    # a shard whose renderer sources differ (as if rendered by another checkout)
    data = dict(np.load(base[1]))
    meta = json.loads(bytes(data["meta"]).decode()) | {"renderer_sources_sha256": "0" * 64}
    data["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    np.savez(tmp_path / "stale.shard.npz", **data)
    assert _run("merge", tmp_path / "m", base[0], tmp_path / "stale.shard.npz") == 1
    _one_line_error(capsys, "renderer_sources_sha256")
    (tmp_path / "junk.shard.npz").write_bytes(b"not a shard")
    assert _run("merge", tmp_path / "m", base[0], tmp_path / "junk.shard.npz") == 1
    _one_line_error(capsys, "not a shard file")
    whole = Path(base[1]).read_bytes()
    (tmp_path / "cut.shard.npz").write_bytes(whole[:len(whole) // 2])          # a copy cut short
    assert _run("merge", tmp_path / "m", base[0], tmp_path / "cut.shard.npz") == 1
    _one_line_error(capsys, "not a shard file")
    data = dict(np.load(base[1]))
    data["pass_1"] = data["pass_1"][:, :-1]                                    # a pass of the wrong size
    np.savez(tmp_path / "bad.shard.npz", **data)
    assert _run("merge", tmp_path / "m", base[0], tmp_path / "bad.shard.npz") == 1
    _one_line_error(capsys, "damaged shard")
    assert not (tmp_path / "m.exr").exists()


@pytest.mark.parametrize("args,status,words", [
    (["--shard", "2/2"], 2, ["0 <= I < N"]),
    (["--shard", "x"], 2, ["I/N"]),
    (["--shard", "0/4"], 1, ["more shards than passes"]),
    (["--crop", "1,2,3"], 2, ["X,Y,W,H"]),
    (["--crop", "20,0,8,8"], 1, ["crop window", "size(24, 16)"]),      # Mitsuba's film says it
])
def test_bad_shard_and_crop_options_are_one_line(mi, tmp_path, capsys, args, status, words):
    assert _run("render", SCENE, "-o", tmp_path / "x", *RENDER, *args) == status
    _one_line_error(capsys, *words)
    assert os.listdir(tmp_path) == []
