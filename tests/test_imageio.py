"""Tests for mitsuba_fabric.imageio (EXR/PNG round trips, naming, atomicity, error messages)."""
from __future__ import annotations

import os

import numpy as np
import pytest

import OpenEXR
import PIL  # noqa: F401  (hard dependency: fail, do not skip, when missing)

from mitsuba_fabric import imageio as mio  # noqa: E402


def _layers(h=6, w=9, seed=0):
    rng = np.random.default_rng(seed)
    return {
        "rgb": rng.random((h, w, 3), dtype=np.float32) * 4.0,
        "variance": rng.random((h, w, 3), dtype=np.float32) * 1e-3,
        "normal": rng.normal(size=(h, w, 3)).astype(np.float32),
        "depth": rng.random((h, w), dtype=np.float32) * 10,
        "yarn_index": (np.arange(h * w).reshape(h, w) % 7 - 1).astype(np.float32),
        "component": (np.arange(h * w).reshape(h, w) % 3).astype(np.uint32),
    }


def test_exr_roundtrip_layers_names_metadata(tmp_path):
    p = tmp_path / "a.exr"
    layers = _layers()
    mio.write_exr(p, layers, {"spp": "64", "scene": "satin.xml", "variance_dof": 7})
    names = set(OpenEXR.File(str(p), separate_channels=True).channels())
    assert names == {"R", "G", "B", "variance.R", "variance.G", "variance.B", "normal.X",
                     "normal.Y", "normal.Z", "depth.Y", "yarn_index.Y", "component.Y"}
    back = mio.read_exr(p)
    assert set(back) == set(layers)
    for k, v in layers.items():
        assert back[k].shape == v.shape, k
        np.testing.assert_array_equal(back[k], v, err_msg=k)
    assert back["component"].dtype == np.uint32
    assert back.metadata == {"spp": "64", "scene": "satin.xml", "variance_dof": "7"}
    assert back.source_format == "exr" and back.shape == (6, 9)
    # metadata survives a second round trip unchanged
    mio.write_exr(p, back, back.metadata)
    assert mio.read_exr(p).metadata == back.metadata


def test_exr_naming_rules(tmp_path):
    p = tmp_path / "b.exr"
    h, w = 3, 4
    mio.write_exr(p, {"": np.zeros((h, w, 4), np.float32), "uv": np.zeros((h, w, 2), np.float32),
                      "albedo": np.zeros((h, w, 3), np.float32), "feat": np.zeros((h, w, 5), np.float32),
                      "depth.Z": np.ones((h, w), np.float32), "mask": np.ones((h, w), bool),
                      "half": np.ones((h, w), np.float16)})
    names = set(OpenEXR.File(str(p), separate_channels=True).channels())
    assert names == {"R", "G", "B", "A", "uv.X", "uv.Y", "albedo.R", "albedo.G", "albedo.B",
                     "feat.0", "feat.1", "feat.2", "feat.3", "feat.4", "depth.Z", "mask.Y", "half.Y"}
    back = mio.read_exr(p)
    assert back["rgb"].shape == (h, w, 4) and back["feat"].shape == (h, w, 5)
    assert back["depth"].shape == (h, w) and back["half"].dtype == np.float32
    assert mio.layer_channel_names("sh_normal", 3) == ["sh_normal.X", "sh_normal.Y", "sh_normal.Z"]


def test_exr_reads_foreign_root_channels(tmp_path):
    p = str(tmp_path / "y.exr")
    y = np.full((2, 3), 0.5, np.float32)
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION}, {"Y": y, "Z": y * 2}).write(p)
    back = mio.read_exr(p)
    assert back["rgb"].shape == (2, 3) and np.all(back["Z"] == 1.0)


def test_exr_write_errors(tmp_path):
    p = tmp_path / "bad.exr"
    with pytest.raises(mio.ImageIOError, match="other layers"):
        mio.write_exr(p, {"rgb": np.zeros((4, 4, 3)), "depth": np.zeros((4, 5))})
    with pytest.raises(mio.ImageIOError, match="no layers"):
        mio.write_exr(p, {})
    with pytest.raises(mio.ImageIOError, match="does not exist"):
        mio.write_exr(tmp_path / "nodir" / "x.exr", {"rgb": np.zeros((2, 2, 3))})
    with pytest.raises(mio.ImageIOError, match="reserved"):
        mio.write_exr(p, {"rgb": np.zeros((2, 2, 3))}, {"compression": "x"})
    with pytest.raises(mio.ImageIOError, match="str"):
        mio.write_exr(p, {"rgb": np.zeros((2, 2, 3))}, {"k": [1, 2]})
    with pytest.raises(mio.ImageIOError, match="rgb"):
        mio.write_exr(p, {"rgb": np.zeros((2, 2, 2))})
    assert not p.exists()
    assert os.listdir(tmp_path) == []          # no temp files left behind


def test_exr_write_is_atomic(tmp_path, monkeypatch):
    p = tmp_path / "keep.exr"
    mio.write_exr(p, {"rgb": np.ones((4, 4, 3), np.float32)})
    before = p.read_bytes()

    class Boom(Exception):
        pass

    def failing_replace(src, dst):
        raise Boom("simulated crash before rename")

    monkeypatch.setattr(mio.os, "replace", failing_replace)
    with pytest.raises(Boom):
        mio.write_exr(p, {"rgb": np.zeros((8, 8, 3), np.float32)})
    monkeypatch.undo()
    assert p.read_bytes() == before             # old file intact
    assert sorted(os.listdir(tmp_path)) == ["keep.exr"]   # temp file removed
    umask = os.umask(0)
    os.umask(umask)
    assert (os.stat(p).st_mode & 0o777) == 0o666 & ~umask     # not mkstemp's 0600


def test_read_errors_name_file(tmp_path):
    missing = tmp_path / "missing.exr"
    with pytest.raises(mio.ImageIOError, match=r"missing\.exr: file not found"):
        mio.read_image(missing)
    empty = tmp_path / "empty.exr"
    empty.write_bytes(b"")
    with pytest.raises(mio.ImageIOError, match=r"empty\.exr: file is empty"):
        mio.read_image(empty)
    junk = tmp_path / "junk.exr"
    junk.write_bytes(b"hello world, not an image")
    with pytest.raises(mio.ImageIOError, match=r"junk\.exr: not an OpenEXR file"):
        mio.read_exr(junk)
    with pytest.raises(mio.ImageIOError, match=r"junk\.exr: unrecognised image format"):
        mio.read_image(junk)
    # truncated: valid header, missing pixel data
    good = tmp_path / "good.exr"
    mio.write_exr(good, {"rgb": np.random.default_rng(1).random((64, 64, 3), dtype=np.float32)},
                  compression="none")
    trunc = tmp_path / "trunc.exr"
    trunc.write_bytes(good.read_bytes()[:-5000])
    with pytest.raises(mio.ImageIOError, match=r"trunc\.exr: malformed or truncated"):
        mio.read_image(trunc)
    png = tmp_path / "trunc.png"
    mio.write_png_srgb(tmp_path / "ok.png", np.random.default_rng(2).random((32, 32, 3)))
    png.write_bytes((tmp_path / "ok.png").read_bytes()[:200])
    with pytest.raises(mio.ImageIOError, match=r"trunc\.png: malformed or truncated PNG"):
        mio.read_image(png)
    with pytest.raises(mio.ImageIOError, match="is a directory"):
        mio.read_image(tmp_path)


def test_png_srgb_roundtrip_and_encoding(tmp_path):
    p = tmp_path / "c.png"
    lin = np.linspace(0.0, 1.0, 256 * 3, dtype=np.float32).reshape(16, 16, 3)
    lin[0, 0] = [np.nan, -1.0, 7.0]   # NaN -> 0, clipped below and above
    mio.write_png_srgb(p, lin)
    from PIL import Image
    raw = np.asarray(Image.open(p))
    assert raw.dtype == np.uint8 and raw.shape == (16, 16, 3)
    assert list(raw[0, 0]) == [0, 0, 255]
    # sRGB OETF: linear 0.5 -> 0.7354 -> code 188 ; linear 0.0031308 -> 0.04045 -> code 10
    assert int(np.round(mio.srgb_oetf(0.5) * 255)) == 188
    assert int(np.round(mio.srgb_oetf(0.0031308) * 255)) == 10
    back = mio.read_image(p)
    assert back.source_format == "png" and back["rgb"].dtype == np.float32
    ref = np.clip(np.nan_to_num(lin, nan=0.0), 0, 1)
    # one 8-bit code is at most ~1/255/12.92*... in linear: the sRGB slope is <= 2.4*1.055/1.055
    step = mio.srgb_eotf(np.minimum(mio.srgb_oetf(ref) + 0.5 / 255, 1)) - ref
    assert np.all(np.abs(back["rgb"] - ref) <= step + 1e-6)
    np.testing.assert_allclose(mio.srgb_eotf(mio.srgb_oetf(ref)), ref, atol=1e-12)


def test_png_grey_alpha_and_16bit(tmp_path):
    from PIL import Image
    g = tmp_path / "g.png"
    Image.fromarray(np.full((4, 5), 255, np.uint8), "L").save(g)
    back = mio.read_image(g)
    assert back["rgb"].shape == (4, 5, 3) and np.all(back["rgb"] == 1.0)
    a = tmp_path / "a.png"
    mio.write_png_srgb(a, np.zeros((4, 5, 3)), alpha=np.full((4, 5), 0.5))
    back = mio.read_image(a)
    assert back["alpha"].shape == (4, 5) and np.allclose(back["alpha"], 128 / 255)
    s16 = tmp_path / "s16.png"
    Image.fromarray(np.full((4, 5), 1000, np.uint16)).save(s16)
    with pytest.raises(mio.ImageIOError, match=r"s16\.png: .*only 8-bit"):
        mio.read_image(s16)
