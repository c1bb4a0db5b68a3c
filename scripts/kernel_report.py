"""Summarise a kernel log written by the test suite (MITSUBA_FABRIC_KERNEL_LOG=FILE pytest ...):
where the suite's time and its kernel compilations go, by test file and by test.

    python scripts/kernel_report.py FILE [--top 30] [--summary]
"""
from __future__ import annotations

import argparse
import collections
import json


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log")
    ap.add_argument("--top", type=int, default=30)
    ap.add_argument("--summary", action="store_true", help="the totals line only")
    a = ap.parse_args(argv)
    rows = [json.loads(line) for line in open(a.log) if line.strip()]
    by_file = collections.defaultdict(lambda: [0.0, 0, 0.0, 0])
    for r in rows:
        f = by_file[r["nodeid"].split("::")[0]]
        f[0] += r["wall_s"]
        f[1] += r["kernels"]
        f[2] += r["backend_s"] + r["codegen_s"]
        f[3] += 1
    tot = [sum(v[i] for v in by_file.values()) for i in range(4)]
    print(f"{tot[3]} test records, {tot[0]:.0f} s in tests, {tot[1]} kernels compiled, "
          f"{tot[2]:.0f} s compiling")
    if a.summary:
        return
    print(f"\n{'file':48s} {'tests':>5s} {'wall s':>8s} {'kernels':>8s} {'compile s':>9s}")
    for name, v in sorted(by_file.items(), key=lambda kv: -kv[1][0]):
        print(f"{name:48s} {v[3]:5d} {v[0]:8.1f} {v[1]:8d} {v[2]:9.1f}")
    print(f"\n{'test':90s} {'wall s':>7s} {'kernels':>7s} {'compile s':>9s}")
    for r in sorted(rows, key=lambda r: -r["wall_s"])[:a.top]:
        print(f"{r['nodeid'][:90]:90s} {r['wall_s']:7.1f} {r['kernels']:7d} {r['backend_s'] + r['codegen_s']:9.1f}")


if __name__ == "__main__":
    main()
