"""Write the conformance table of docs/oracle.md: the in-tree port through
``mitsuba-fabric conformance`` on every conformance scene, honest and with each planted radiance
defect (``realtime --defect``), one row per (port, scene).

Usage: python scripts/conformance_table.py [--doc docs/oracle.md]
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from doc_section import replace_section  # noqa: E402
BEGIN, END = "<!-- conformance table: begin -->", "<!-- conformance table: end -->"
DEFECTS = ["exposure_5", "cast_red_5", "highlights_clipped", "no_specular", "no_fresnel"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--doc", default=os.path.join(ROOT, "docs", "oracle.md"))
    a = ap.parse_args(argv)
    from mitsuba_fabric.jobs import conformance as CF
    from mitsuba_fabric.jobs.provenance import git_commit
    port = CF.IN_TREE_PORT.replace("{python}", sys.executable)
    lines = [f"Written by `python scripts/conformance_table.py` on commit {(git_commit() or 'unknown')[:12]}:", "",
             "| port | scene | measured (deviations of means; CIEDE2000, FLIP means) | result |", "|---|---|---|---|"]
    with tempfile.TemporaryDirectory() as tmp:
        for defect in [None] + DEFECTS:
            cmd = port + (f" --defect {defect}" if defect else "")
            for e in CF.scenes():
                r = CF.run_scene(cmd, e, os.path.join(tmp, "out.exr"), None, 600.0)
                verdict = "PASS" if r["passed"] else ("FAIL: " + ", ".join(CF.failed_checks(r))).rstrip(": ")
                lines.append(f"| {defect or 'honest'} | {r['scene']} | {CF.measured(r, CF.SHOWN[:4])} | {verdict} |")
                print(lines[-1], flush=True)
    replace_section(a.doc, BEGIN, END, lines)
    print(f"wrote the conformance table of {a.doc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
