"""``render --ray``: shards as Ray tasks on a local Ray instance. A task whose worker is killed
mid-run is retried and the merged image equals the undisturbed result bit for bit (a
single-threaded unsplit render of the same passes); finished shards are kept (resumable);
without Ray the option says how to install it."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from mitsuba_fabric.imageio import read_exr

SCENE = str(Path(__file__).resolve().parent.parent / "scenes" / "default.xml")
ARGS = ["--spp", "8", "--passes", "4", "--resolution", "24x16", "--no-progress"]


def _cli(*args):
    return [sys.executable, "-m", "mitsuba_fabric.cli", "render", SCENE, *ARGS, *map(str, args)]


def _parent(pid: int) -> int:
    with open(f"/proc/{pid}/stat") as f:
        return int(f.read().rsplit(")", 1)[1].split()[1])


def _shard_processes(tag: str, ancestor: int):
    """(pid, parent pid) of the shard renders below process ``ancestor`` (the Ray driver: its
    local Ray instance's workers are its descendants) whose command line has ``tag``."""
    out = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                cmd = f.read().split(b"\0")
            if b"--shard" not in cmd or tag.encode() not in cmd:
                continue
            up, chain = int(pid), []
            while up > 1 and up != ancestor:
                up = _parent(up)
                chain.append(up)
            if up == ancestor:
                out.append((int(pid), chain[0]))
        except (OSError, ValueError, IndexError):
            continue
    return out


def _same(a, b):
    return sorted(a) == sorted(b) and all(np.array_equal(a[k], b[k]) for k in a)


@pytest.mark.slow      # a local Ray instance and five renders in child processes: 70-100 s
def test_killed_worker_is_retried_and_the_result_is_undisturbed(tmp_path):
    pytest.importorskip("ray", reason="Ray is in the test extra (mitsuba-fabric[cluster])")
    # the undisturbed result: every pass rendered once, single-threaded, unsplit
    one = subprocess.run(_cli("-o", tmp_path / "one", "--threads", "1"), capture_output=True, text=True,
                         timeout=600)
    assert one.returncode == 0, one.stderr[-2000:]

    driver = subprocess.Popen(_cli("-o", tmp_path / "hit", "--ray"), stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True)
    killed = []

    def kill_shard_one():
        deadline = time.time() + 300
        seen = None
        while time.time() < deadline and driver.poll() is None:
            found = _shard_processes("1/4", driver.pid)
            if found and seen is None:
                seen = time.time()
            # the shard's render and the Ray worker running its task, 1 s into the render (Mitsuba
            # imported, the scene loading or rendering)
            if found and time.time() - seen > 1.0:
                for victim in (found[0][1], found[0][0]):
                    try:
                        os.kill(victim, signal.SIGKILL)
                        killed.append(victim)
                    except ProcessLookupError:
                        pass
                return
            time.sleep(0.02)
    watcher = threading.Thread(target=kill_shard_one)
    watcher.start()
    log, _ = driver.communicate(timeout=600)
    watcher.join()
    assert killed, "the shard's processes were never seen"
    assert driver.returncode == 0, log[-3000:]
    calm_img, hit_img = read_exr(tmp_path / "one.exr"), read_exr(tmp_path / "hit.exr")
    assert _same(calm_img, hit_img)
    assert hit_img.metadata["merged_shards"] == "4" and hit_img.metadata["variance_dof"] == "3"

    # resumable: a finished shard is kept, a missing one rendered again
    os.remove(tmp_path / "hit.shards" / "shard-2-of-4.shard.npz")
    again = subprocess.run(_cli("-o", tmp_path / "hit", "--ray"), capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and "3 of 4 shards already rendered" in again.stdout, again.stdout + again.stderr
    assert "shard 2/4 done" in again.stdout and "shard 0/4 done" not in again.stdout
    assert _same(calm_img, read_exr(tmp_path / "hit.exr"))


def test_ray_missing_says_how_to_install(mi, tmp_path, monkeypatch, capsys):
    from mitsuba_fabric.cli import main
    monkeypatch.setitem(sys.modules, "ray", None)
    assert main(["render", SCENE, *ARGS, "-o", str(tmp_path / "x"), "--ray"]) == 1
    err = capsys.readouterr().err.strip()
    assert "pip install 'mitsuba-fabric[cluster]'" in err and "\n" not in err
    assert not (tmp_path / "x.exr").exists()


@pytest.mark.parametrize("args,status,words", [(["--ray", "--shard", "0/2"], 2, "give --shards N"),
                                               (["--shards", "2"], 2, "needs --ray"),
                                               (["--ray", "--shards", "9"], 1, "more shards than passes")])
def test_ray_option_errors_are_one_line(mi, tmp_path, capsys, args, status, words):
    from mitsuba_fabric.cli import main
    assert main(["render", SCENE, *ARGS, "-o", str(tmp_path / "x"), *args]) == status
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "\n" not in err and words in err, err


@pytest.mark.slow      # a local Ray instance and two reference runs: 25-30 s
def test_references_on_ray_equal_a_single_threaded_render(tmp_path):
    """``references --ray``: a reference's shards on a local Ray instance give the reference a
    single-threaded render writes, bit for bit; the shards are removed once it is written."""
    pytest.importorskip("ray", reason="Ray is in the test extra (mitsuba-fabric[cluster])")
    import json
    import shutil
    root = Path(__file__).resolve().parent.parent / "scenes" / "reference"
    shutil.copy(root / "plain_swatch_direct.xml", tmp_path / "plain_swatch_direct.xml")
    (tmp_path / "catalog.json").write_text(json.dumps({"scenes": [
        {"name": "plain_swatch_direct", "file": "plain_swatch_direct.xml", "lighting": "direct",
         "resolution": [16, 12], "spp": 8, "passes": 4, "seed": 9100}]}))
    base = [sys.executable, "-m", "mitsuba_fabric.cli", "references", "--catalog", str(tmp_path / "catalog.json"),
            "--no-progress"]
    ray = subprocess.run(base + ["--out", str(tmp_path / "ray"), "--ray"], capture_output=True, text=True,
                         timeout=600)
    assert ray.returncode == 0, ray.stdout[-2000:] + ray.stderr[-2000:]
    one = subprocess.run(base + ["--out", str(tmp_path / "one"), "--threads", "1"], capture_output=True,
                         text=True, timeout=600)
    assert one.returncode == 0, one.stderr[-2000:]
    a = read_exr(tmp_path / "ray" / "plain_swatch_direct.exr")
    b = read_exr(tmp_path / "one" / "plain_swatch_direct.exr")
    assert _same(a, b)
    assert not (tmp_path / "ray" / "plain_swatch_direct.shards").exists()
    assert json.loads((tmp_path / "ray" / "plain_swatch_direct.json").read_text())["variance_dof"] == 3
