"""Benchmark: what a bundled scene costs before its first pixel (prints figures).

    python benchmarks/compile_time.py [--scenes default lampas ...] [--resolution 64 48] [--spp 4]
                                      [--code PATH] [--markdown]

For each bundled scene (``scenes/*.xml``, ``scenes/reference/*.xml``, ``scenes/conformance/*.xml``,
named ``default``, ``reference/lampas``, ``conformance/metal_spot``; or those named), two child
processes render it at the given
resolution and spp with ``fabric_path`` through :func:`mitsuba_fabric.jobs.render.load_scene`:

* **cold**: ``HOME`` pointing at an empty folder, so Dr.Jit's kernel cache (``~/.drjit``) is
  empty: wall time of load + render, the kernels compiled, their IR size (operations), the time
  LLVM spent on them, and the process's peak RSS;
* **warm**: the same folder again (every kernel on disk): wall time of load + render.

The compile time is cold minus warm wall time (what a user waits for compilation).

``--code PATH`` runs the children on the package found in PATH (an older checkout, for a
before/after row on one machine); the default is this checkout. ``--markdown`` prints the table
for docs/performance.md, naming the commit and CPU.
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import platform
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

CHILD = r"""
import json, resource, sys, time
t0 = time.perf_counter()
import drjit as dr
import mitsuba_fabric as mf
mi = mf.set_variant("llvm_ad_rgb")
from mitsuba_fabric.jobs import render as R
dr.set_flag(dr.JitFlag.KernelHistory, True)
scene = R.load_scene(sys.argv[1], (int(sys.argv[2]), int(sys.argv[3])))
img = mi.render(scene, spp=int(sys.argv[4]), seed=0)
dr.eval(img)
dr.sync_thread()
wall = time.perf_counter() - t0
h = [k for k in dr.kernel_history() if "hash" in k]
new = [k for k in h if not k.get("cache_hit") and not k.get("cache_disk")]
print(json.dumps({"wall_s": wall, "kernels": len(new), "launches": len(h),
                  "ir_ops": sum(int(k.get("operation_count", 0)) for k in new),
                  "llvm_s": sum(float(k.get("backend_time", 0.0)) + float(k.get("codegen_time", 0.0)) for k in new) / 1e3,
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}))
"""


def run_child(code_root: str, home: str, scene: str, res, spp: int) -> dict:
    env = dict(os.environ, HOME=home, PYTHONPATH=code_root)
    env.pop("MITSUBA_FABRIC_KERNEL_LOG", None)
    out = subprocess.run([sys.executable, "-c", CHILD, scene, str(res[0]), str(res[1]), str(spp)],
                         env=env, capture_output=True, text=True, cwd=code_root)
    if out.returncode != 0:
        raise SystemExit(f"compile_time: {os.path.basename(scene)} failed: {out.stderr.strip().splitlines()[-1]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def _git(*args, cwd=ROOT) -> str:
    try:
        return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def cpu_name() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


#: folders of bundled scenes, in the order the table lists them
SCENE_FOLDERS = ("", "reference", "conformance")


def scene_name(path: str) -> str:
    """``default`` for scenes/default.xml, ``reference/lampas`` for scenes/reference/lampas.xml."""
    rel = os.path.relpath(path, os.path.join(ROOT, "scenes"))
    return os.path.splitext(rel)[0].replace(os.sep, "/")


def bundled_scenes() -> dict:
    """Every bundled scene by name, in table order."""
    paths = [p for folder in SCENE_FOLDERS
             for p in sorted(glob.glob(os.path.join(ROOT, "scenes", folder, "*.xml")))]
    return {scene_name(p): p for p in paths}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="*", help="bundled scene names: default, reference/lampas, ... (default: all)")
    ap.add_argument("--resolution", nargs=2, type=int, default=(64, 48), metavar=("W", "H"))
    ap.add_argument("--spp", type=int, default=4)
    ap.add_argument("--code", default=ROOT, help="checkout whose package the children import")
    ap.add_argument("--markdown", action="store_true")
    a = ap.parse_args(argv)
    if a.resolution[0] < 1 or a.resolution[1] < 1 or a.spp < 1:
        raise SystemExit("compile_time: --resolution and --spp must be >= 1")
    code = os.path.abspath(a.code)
    if not os.path.isdir(os.path.join(code, "mitsuba_fabric")):
        raise SystemExit(f"compile_time: --code {a.code}: no mitsuba_fabric package there")
    known = bundled_scenes()
    paths = list(known.values())
    if a.scenes:
        missing = [s for s in a.scenes if s not in known]
        if missing:
            raise SystemExit(f"compile_time: unknown scene(s) {missing}; known: {', '.join(known)}")
        paths = [known[s] for s in a.scenes]
    commit = _git("rev-parse", "--short", "HEAD", cwd=code)
    dirty = " (uncommitted changes)" if _git("status", "--porcelain", "--untracked-files=no", cwd=code) else ""
    rows = []
    for p in paths:
        with tempfile.TemporaryDirectory(prefix="compile_time_home_") as home:
            cold = run_child(code, home, p, a.resolution, a.spp)
            warm = run_child(code, home, p, a.resolution, a.spp)
        rows.append((scene_name(p), cold, warm))
        if not a.markdown:
            print(f"{rows[-1][0]:18s} cold {cold['wall_s']:7.1f} s  {cold['kernels']:4d} kernels  "
                  f"{cold['ir_ops']:8d} IR ops  LLVM {cold['llvm_s']:6.1f} s  peak {cold['peak_rss_mb']:6.0f} MB  "
                  f"| warm {warm['wall_s']:6.1f} s ({warm['kernels']} compiled) | compile {cold['wall_s'] - warm['wall_s']:6.1f} s", flush=True)
    head = (f"code {commit}{dirty}, {cpu_name()}, {os.cpu_count()} cores; {a.resolution[0]}x{a.resolution[1]}, "
            f"{a.spp} spp, llvm_ad_rgb; `python benchmarks/compile_time.py"
            f" --resolution {a.resolution[0]} {a.resolution[1]} --spp {a.spp}"
            f"{' --scenes ' + ' '.join(a.scenes) if a.scenes else ''}"
            f"{' --code ' + a.code if code != ROOT else ''}`")
    if a.markdown:
        print(head + "\n")
        print("| scene | cold s | warm s | compile s | kernels | IR ops | LLVM s | cold peak RSS MB |")
        print("|---|---:|---:|---:|---:|---:|---:|---:|")
        for name, c, w in rows:
            print(f"| {name} | {c['wall_s']:.1f} | {w['wall_s']:.1f} | {c['wall_s'] - w['wall_s']:.1f} | "
                  f"{c['kernels']} | {c['ir_ops']} | {c['llvm_s']:.1f} | {c['peak_rss_mb']:.0f} |")
    else:
        print(head)


if __name__ == "__main__":
    main()
