"""``references --check``: passes on the committed references, and names a reference whose scene,
scene files (masks) or rendering path differ from the checkout's; a catalogue waiver naming both
renderer hashes, with its reason, keeps one; the renderer hash ignores docstrings and comments."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from mitsuba_fabric.jobs import provenance as PV
from mitsuba_fabric.jobs.reference import catalog as C

ROOT = Path(__file__).resolve().parent.parent


def _check(*args):
    from mitsuba_fabric.cli import main
    return main(["references", "--check", *map(str, args)])


def test_committed_references_are_current(capsys):
    assert _check() == 0, capsys.readouterr().err


@pytest.fixture
def copy(tmp_path):
    """A catalogue of one scene (lampas: it names two masks) with its reference, in tmp_path."""
    scenes = tmp_path / "scenes"
    (scenes / "reference").mkdir(parents=True)
    shutil.copytree(ROOT / "scenes" / "masks", scenes / "masks")
    shutil.copy(ROOT / "scenes" / "reference" / "lampas.xml", scenes / "reference" / "lampas.xml")
    cat = json.loads((ROOT / "scenes" / "reference" / "catalog.json").read_text())
    cat["scenes"] = [s for s in cat["scenes"] if s["name"] == "lampas"]
    (scenes / "reference" / "catalog.json").write_text(json.dumps(cat))
    refs = tmp_path / "refs"
    refs.mkdir()
    for ext in ("exr", "json", "png"):
        shutil.copy(ROOT / "reference_images" / f"lampas.{ext}", refs)
    return scenes / "reference" / "catalog.json", refs


def _args(copy):
    return "--catalog", copy[0], "--out", copy[1]


def test_check_passes_on_an_unchanged_copy(copy, capsys):
    assert _check(*_args(copy)) == 0, capsys.readouterr().err


def test_an_edited_scene_is_stale(copy, capsys):
    scene = copy[0].parent / "lampas.xml"
    scene.write_text(scene.read_text().replace('value="0.4"', 'value="0.41"', 1))
    assert _check(*_args(copy)) == 1
    assert "stale: lampas: scene file lampas.xml changed" in capsys.readouterr().err


def test_an_edited_mask_is_stale(copy, capsys):
    mask = copy[0].parent.parent / "masks" / "lampas_rose.png"
    mask.write_bytes(mask.read_bytes() + b"\0")
    assert _check(*_args(copy)) == 1
    assert "../masks/lampas_rose.png changed" in capsys.readouterr().err


def test_a_missing_reference_is_named(copy, capsys):
    (copy[1] / "lampas.exr").unlink()
    assert _check(*_args(copy)) == 1
    assert "stale: lampas: missing" in capsys.readouterr().err


def test_a_renderer_change_is_stale_unless_waived_for_both_hashes(copy, capsys, monkeypatch):
    monkeypatch.setattr(C, "renderer_sources_sha256", lambda: "f" * 64)
    assert _check(*_args(copy)) == 1
    assert "rendering path" in capsys.readouterr().err
    recorded = json.loads((copy[1] / "lampas.json").read_text())["renderer_sources_sha256"]
    cat = json.loads(copy[0].read_text())
    cat["scenes"][0]["waivers"] = [{"renderer_sources_sha256": recorded, "checked_with": "f" * 64,
                                    "reason": "a refactor: the same kernels (test)"}]
    copy[0].write_text(json.dumps(cat))
    assert _check(*_args(copy)) == 0
    # the next change of the rendering path needs a new waiver
    monkeypatch.setattr(C, "renderer_sources_sha256", lambda: "e" * 64)
    assert _check(*_args(copy)) == 1


def test_the_renderer_hash_covers_every_module_the_rendering_path_imports(monkeypatch):
    """A module the BSDFs or the tracer import is hashed with them. Planted: the rendering path
    without mitsuba_fabric/optics, which the BSDFs import."""
    assert PV.imports_outside_rendering_path() == []
    monkeypatch.setattr(PV, "RENDERING_PATH", tuple(s for s in PV.RENDERING_PATH if s != "optics"))
    missed = PV.imports_outside_rendering_path()
    assert "plugins/bsdfs/yarn.py -> optics/surface.py" in missed, missed


def test_renderer_hash_ignores_docstrings_and_comments_not_code(tmp_path):
    for sub in PV.RENDERING_PATH + ("jobs",):
        (tmp_path / sub).mkdir()
    (tmp_path / "jobs" / "render.py").write_text("SEED = 1\n")
    module = tmp_path / "field" / "m.py"
    module.write_text('"""Doc."""\n\ndef f(x):\n    """Doc."""\n    return x + 1  # one\n')
    h0 = PV.renderer_sources_sha256(tmp_path)
    module.write_text('"""Other doc."""\n# a comment\n\ndef f(x):\n    """Changed."""\n    return x + 1\n')
    assert PV.renderer_sources_sha256(tmp_path) == h0
    module.write_text('"""Doc."""\n\ndef f(x):\n    return x + 2\n')
    assert PV.renderer_sources_sha256(tmp_path) != h0
    module.write_text('"""Doc."""\n\ndef f(x):\n    return (x +\n            2)  # the same tokens\n')
    h1 = PV.renderer_sources_sha256(tmp_path)
    (tmp_path / "jobs" / "j.py").write_text("x = 1\n")            # not the rendering path
    assert PV.renderer_sources_sha256(tmp_path) == h1
    (tmp_path / "jobs" / "render.py").write_text("SEED = 2\n")   # the passes' seeds: the rendering path
    assert PV.renderer_sources_sha256(tmp_path) != h1
