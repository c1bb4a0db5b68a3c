"""Write the reference-scene table of docs/realtime.md: the in-tree port (``mitsuba-fabric
realtime``, antialiased with ``--supersample 2``, its default light and ambient rays) on every
reference scene of the catalogue (the lit, path-traced ones and the direct-light ones), at the
reference's resolution, judged against the committed reference by ``mitsuba-fabric compare
--profile realtime``.

Resumable: each scene's result is a part file ``docs/data/realtime_references/SCENE.json`` naming the
commit it ran on, the SHA-256 of what the port draws (its generated shader and the data it
reads, :func:`shader_hashes.shader_digest`) and of the reference image. A part whose two digests
match the checkout's is kept (the same program on the same data judged against the same image
measures the same), others are measured again (``--fresh`` measures all). The table is
written from the parts.

Usage: python scripts/realtime_reference_table.py [--only NAME ...] [--fresh] [--write-only] [--doc docs/realtime.md]
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from doc_section import replace_section  # noqa: E402
from shader_hashes import shader_digest  # noqa: E402
BEGIN, END = "<!-- reference scenes table: begin -->", "<!-- reference scenes table: end -->"
PARTS = os.path.join(ROOT, "docs", "data", "realtime_references")
SUPERSAMPLE = 2
SHOWN = ("deltae2000_mean", "deltae2000_p95", "flip_mean", "coverage_iou", "yarn_index_agreement")


def reference_scenes() -> list[dict]:
    with open(os.path.join(ROOT, "scenes", "reference", "catalog.json")) as f:
        return json.load(f)["scenes"]


def file_digest(path: str) -> str:
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def digests(entry: dict) -> dict:
    """What a part's figures depend on: the port's program and the reference it is judged by."""
    scene = os.path.join(ROOT, "scenes", "reference", entry["file"])
    return {"shader_sha256": shader_digest(scene, entry["resolution"]),
            "reference_sha256": file_digest(os.path.join(ROOT, "reference_images", entry["name"] + ".exr"))}


def measure(entry: dict, tmp: str, commit: str, keys: dict) -> dict:
    w, h = entry["resolution"]
    scene = os.path.join(ROOT, "scenes", "reference", entry["file"])
    out = os.path.join(tmp, entry["name"])
    exe = [os.path.join(os.path.dirname(sys.executable), "mitsuba-fabric")]
    t0 = time.time()
    run = subprocess.run(exe + ["realtime", scene, "-o", out, "--resolution", f"{w}x{h}",
                                "--supersample", str(SUPERSAMPLE)], capture_output=True, text=True)
    if run.returncode != 0:
        raise SystemExit(f"{entry['name']}: realtime failed: {(run.stderr or run.stdout).strip()}")
    wall = time.time() - t0
    report = os.path.join(tmp, entry["name"] + ".json")
    ref = os.path.join(ROOT, "reference_images", entry["name"] + ".exr")
    cmp_ = subprocess.run(exe + ["compare", out + ".exr", ref, "--profile", "realtime", "--json", report, "--quiet"],
                          capture_output=True, text=True)
    if cmp_.returncode not in (0, 1):
        raise SystemExit(f"{entry['name']}: compare failed: {(cmp_.stderr or cmp_.stdout).strip()}")
    with open(report) as f:
        rep = json.load(f)
    values = {c["name"]: c["value"] for c in rep["checks"] if c["name"] in SHOWN}
    return {"scene": entry["name"], "lighting": entry["lighting"], "commit": commit, "resolution": [w, h], "supersample": SUPERSAMPLE,
            "passed": cmp_.returncode == 0, "failed": rep.get("failed", []), "values": values,
            "wall_s": round(wall, 1)} | keys


def _catalog_lighting(name: str) -> str:
    return next(e["lighting"] for e in reference_scenes() if e["name"] == name)


def row(p: dict) -> str:
    v = p["values"]
    verdict = "PASS" if p["passed"] else "FAIL: " + ", ".join(p["failed"])
    lighting = p.get("lighting") or _catalog_lighting(p["scene"])
    return (f"| {p['scene']} | {lighting} | {p['resolution'][0]}x{p['resolution'][1]} | {v['deltae2000_mean']:.2f} | "
            f"{v['deltae2000_p95']:.1f} | {v['flip_mean']:.3f} | {v['coverage_iou']:.3f} | "
            f"{v['yarn_index_agreement']:.3f} | {p['wall_s']:.0f} | {verdict} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--doc", default=os.path.join(ROOT, "docs", "realtime.md"))
    ap.add_argument("--only", nargs="+", default=None, help="scene names (default: every reference scene)")
    ap.add_argument("--fresh", action="store_true", help="measure again even where a part of the same shader and reference exists")
    ap.add_argument("--write-only", action="store_true", help="measure nothing: write the table from the parts")
    a = ap.parse_args(argv)
    from mitsuba_fabric.jobs.provenance import git_commit
    commit = git_commit() or "unknown"
    if commit.endswith("-dirty"):
        print("warning: the checkout has uncommitted changes; the parts name a dirty commit", file=sys.stderr)
    os.makedirs(PARTS, exist_ok=True)
    entries = reference_scenes()
    known = {e["name"] for e in entries}
    for name in a.only or []:
        if name not in known:
            raise SystemExit(f"unknown reference scene {name!r}; allowed: {', '.join(sorted(known))}")
    with tempfile.TemporaryDirectory() as tmp:
        for e in entries:
            if a.write_only or (a.only and e["name"] not in a.only):
                continue
            path = os.path.join(PARTS, e["name"] + ".json")
            keys = digests(e)
            if not a.fresh and os.path.exists(path):
                with open(path) as f:
                    old = json.load(f)
                if all(old.get(k) == v for k, v in keys.items()):
                    continue
            part = measure(e, tmp, commit, keys)
            with open(path + ".tmp", "w") as f:
                json.dump(part, f, indent=1)
            os.replace(path + ".tmp", path)
            print(row(part), flush=True)
    parts = []
    for e in entries:
        path = os.path.join(PARTS, e["name"] + ".json")
        if os.path.exists(path):
            with open(path) as f:
                parts.append(json.load(f))
    commits = sorted({p["commit"][:12] for p in parts})
    lines = [f"Written by `python scripts/realtime_reference_table.py` from `docs/data/realtime_references/` (commit "
             f"{', '.join(commits)}); `realtime --supersample {SUPERSAMPLE}` at the reference's resolution, "
             "default light and ambient rays, against the committed reference:", "",
             "| scene | lighting | size | CIEDE2000 mean | CIEDE2000 p95 | FLIP mean | coverage IoU | yarn index | port wall (s) | result |",
             "|---|---|---|---|---|---|---|---|---|---|"] + [row(p) for p in parts]
    missing = sorted(known - {p["scene"] for p in parts})
    if missing:
        lines += ["", "Not measured: " + ", ".join(missing) + "."]
    replace_section(a.doc, BEGIN, END, lines)
    print(f"wrote the reference-scene table of {a.doc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
