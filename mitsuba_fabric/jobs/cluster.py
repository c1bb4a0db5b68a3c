"""Shards of a render as Ray tasks (``render --ray [ADDRESS]``): a local Ray instance when no
address is given, else the cluster at ADDRESS. Each task runs ``render --shard I/N`` in a child
process on one core (``--threads 1``: Ray schedules the cores, and a pass rendered by one thread
is reproducible) or one GPU on a CUDA variant, and returns the shard file's bytes through
Ray's object store; the driver writes them to ``OUT.shards/`` and merges. A shard already there
from an earlier run of the same render is not rendered again (the run is resumable); a task whose
worker or child process dies is retried by Ray, and since its passes have fixed seeds the merged
image is the one an undisturbed run gives.

The nodes must see the scene and the files it names at the same path (a shared file system, or
the same checkout on every node).
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile

from ..imageio import atomic_write
from ..model.errors import FabricError
from . import shards as S

#: times Ray re-runs a shard whose worker died or whose render failed
MAX_RETRIES = 3
#: the settings a shard on disk must share with this render to be reused: what merge checks, and
#: its window and index
RESUME_KEYS = S.IDENTITY + ("crop", "shard")


def _ray():
    try:
        import ray
    except ImportError:
        raise FabricError("--ray needs Ray: pip install 'mitsuba-fabric[cluster]'") from None
    return ray


def render_shard_bytes(command: list[str], index: int, count: int) -> bytes:
    """Run ``mitsuba-fabric COMMAND -o BASE --shard I/N`` (``render`` or ``references``) in a
    child process; the shard file's bytes. Raises RuntimeError (one line: the command's error)
    when the render fails."""
    with tempfile.TemporaryDirectory(prefix="mitsuba-fabric-shard-") as tmp:
        base = os.path.join(tmp, "shard")
        cmd = [sys.executable, "-m", "mitsuba_fabric.cli", *command, "-o", base,
               "--shard", f"{index}/{count}", "--no-progress"]
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            lines = (r.stderr or r.stdout).strip().splitlines()
            raise RuntimeError(f"shard {index}/{count}: {lines[-1] if lines else f'exit status {r.returncode}'}")
        with open(base + S.SHARD_SUFFIX, "rb") as f:
            return f.read()


def _write_bytes(path: str, data: bytes) -> None:
    with open(path, "wb") as f:
        f.write(data)


def shard_path(out: str, index: int, count: int) -> str:
    return os.path.join(out + ".shards", f"shard-{index}-of-{count}{S.SHARD_SUFFIX}")


def _reusable(path: str, identity: dict) -> bool:
    """Is ``path`` a complete shard of this very render (same scene, files, settings, renderer)?"""
    if not os.path.isfile(path):
        return False
    try:
        meta = S.Shard(path).meta
    except FabricError:
        return False                     # damaged or foreign: rendered again
    return all(meta.get(k) == identity.get(k) for k in RESUME_KEYS if k in identity)


def run(command: list[str], out: str, count: int, identity: dict, address: str | None, cuda: bool,
        log=print) -> list[str]:
    """Render ``count`` shards of ``command`` (see :func:`render_shard_bytes`) on Ray into
    ``OUT.shards/`` (those already there are kept); their paths. ``identity``: the render's
    settings (RESUME_KEYS but ``shard``)."""
    ray = _ray()
    os.makedirs(out + ".shards", exist_ok=True)
    paths = [shard_path(out, i, count) for i in range(count)]
    todo = [i for i in range(count) if not _reusable(paths[i], identity | {"shard": [i, count]})]
    if len(todo) < count:
        log(f"{count - len(todo)} of {count} shards already rendered in {out}.shards/ (kept)")
    if not todo:
        return paths
    try:
        ray.init(address=address, ignore_reinit_error=True, log_to_driver=False,
                 runtime_env={"env_vars": {"PYTHONPATH": os.pathsep.join(sys.path)}} if address else None)
    except Exception as e:  # noqa: BLE001 (Ray raises ConnectionError, RuntimeError, ValueError ...)
        raise FabricError(f"--ray {address or '(local)'}: cannot start or reach Ray: "
                          f"{str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__}") from None
    task = ray.remote(num_cpus=0 if cuda else 1, num_gpus=1 if cuda else 0, max_retries=MAX_RETRIES,
                      retry_exceptions=True)(render_shard_bytes)
    pending = {task.remote(command, i, count): i for i in todo}
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            i = pending.pop(ready[0])
            try:
                data = ray.get(ready[0])
            except Exception as e:  # noqa: BLE001 (the task failed after its retries)
                text = str(getattr(e, "cause", None) or e).strip().splitlines()
                raise FabricError(f"--ray: shard {i}/{count} failed after {MAX_RETRIES} retries: "
                                  f"{text[-1] if text else type(e).__name__}") from None
            atomic_write(paths[i], lambda tmp: _write_bytes(tmp, data))
            log(f"shard {i}/{count} done ({count - len(pending)} of {count})")
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
    return paths
