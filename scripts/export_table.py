"""Export bundled scenes in every format and write what came out (fibres, control points, cover
strips, file sizes, wall time and peak memory of the command) into docs/export.md, between the
``<!-- export-table -->`` markers, naming the commit it ran on.

    python scripts/export_table.py [--scenes espolin lampas twill]
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "export.md"
MARK = "<!-- export-table -->"
SUMMARY = re.compile(r"(\d+) fibres, (\d+) control points, (\d+) cover strips")


def _mb(path):
    return f"{os.path.getsize(path) / 1e6:.1f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=["twill", "espolin", "lampas"])
    args = ap.parse_args(argv)
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True).stdout.strip() or "unknown"
    dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--", "mitsuba_fabric"],
                           capture_output=True, text=True).stdout.strip()
    rows = ["| scene | fibres | control points | cover strips | curves MB | PLY MB | USDC MB | wall s | peak GB |",
            "|---|---|---|---|---|---|---|---|---|"]
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.scenes:
            out = {ext: os.path.join(tmp, f"{name}.{ext}") for ext in ("txt", "ply", "usdc")}
            cmd = [sys.executable, "-m", "mitsuba_fabric.cli", "export", str(ROOT / "scenes" / f"{name}.xml"),
                   "-o", out["txt"], "--ply", out["ply"], "--usd", out["usdc"]]
            log = os.path.join(tmp, "log")
            t = time.perf_counter()
            with open(log, "w") as f:
                p = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, cwd=ROOT)
                _, status, usage = os.wait4(p.pid, 0)
            wall = time.perf_counter() - t
            peak = usage.ru_maxrss / 1e6                       # kB -> GB
            text = open(log).read()
            m = SUMMARY.search(text)
            if status != 0 or m is None:
                print(f"error: export of {name} failed: {text.strip()}", file=sys.stderr)
                return 1
            fibres, points, covers = m.groups()
            rows.append(f"| {name} | {fibres} | {points} | {covers} | {_mb(out['txt'])} | {_mb(out['ply'])} | "
                        f"{_mb(out['usdc'])} | {wall:.1f} | {peak:.2f} |")
            print(rows[-1])
    cpu = next((ln.split(":", 1)[1].strip() for ln in open("/proc/cpuinfo") if ln.startswith("model name")), "?")
    table = (f"{MARK}\nWritten by `python scripts/export_table.py` on commit {commit}"
             f"{' (with uncommitted changes to the package)' if dirty else ''}, {cpu}, {os.cpu_count()} cores "
             f"(peak: the export process's largest resident set):\n\n"
             + "\n".join(rows) + f"\n{MARK}")
    text = DOC.read_text()
    a, b = text.index(MARK), text.rindex(MARK) + len(MARK)
    DOC.write_text(text[:a] + table + text[b:])
    print(f"wrote {DOC.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
