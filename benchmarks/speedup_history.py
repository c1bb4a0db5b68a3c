"""Measure the plain-weave benchmark scene of ``vs_native_curves.py`` at several git commits, one
process per commit (prints a table: mean sphere-tracing steps per camera ray, warm µs/sample).

    python benchmarks/speedup_history.py COMMIT[=LABEL] ... [--resolution 96] [--spp 4] [--repeats 3]

Each commit is checked out into a temporary worktree and imported from there (first on sys.path,
the editable install's import hook removed), with this checkout's Python environment. The scene is the same for every commit (written by this
checkout's ``vs_native_curves.scene_text`` with 128 x 128 yarns); timings are only comparable
within one run on an otherwise idle machine.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

# import the package from the worktree: first on sys.path, and without the editable install's
# import hook (which would map the name back to this checkout)
PRELUDE = r"""
import sys
sys.path.insert(0, sys.argv.pop(1))
sys.meta_path = [f for f in sys.meta_path if "editable" not in (getattr(f, "__module__", "") or "").lower()
                 and "editable" not in type(f).__name__.lower()]
"""

MEASURE = PRELUDE + r"""
import json, statistics, sys, time
import numpy as np
import mitsuba_fabric as mf
mi = mf.set_variant("llvm_ad_rgb")
text, aov_text, spp, repeats, res = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
s_aov = mi.load_string(aov_text)
img = np.array(mi.render(s_aov, spp=spp, seed=0))
steps = float(img[..., -1].mean())
scene = mi.load_string(text)
mi.render(scene, spp=spp, seed=0)
ts, cs = [], []
for k in range(repeats):
    t, c = time.perf_counter(), time.process_time()
    img = np.array(mi.render(scene, spp=spp, seed=k + 1))
    ts.append(time.perf_counter() - t); cs.append(time.process_time() - c)
print(json.dumps({"file": mf.__file__, "steps": steps, "us": statistics.median(ts) / (res * res * spp) * 1e6,
                  "cpu_us": statistics.median(cs) / (res * res * spp) * 1e6,
                  "mean": float(img[..., :3].mean())}))
"""


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("commits", nargs="+")
    ap.add_argument("--resolution", type=int, default=96)
    ap.add_argument("--spp", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    sys.path.insert(0, HERE)
    import vs_native_curves as bench
    ns = argparse.Namespace(spp=args.spp, resolution=args.resolution, yarns=128)
    text = bench.scene_text("fabric", ns)
    aov_text = text.replace('<boolean name="aovs" value="false"/>', "")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for item in args.commits:
            commit, _, label = item.partition("=")
            wt = os.path.join(tmp, commit)
            subprocess.run(["git", "-C", ROOT, "worktree", "add", "--detach", wt, commit], check=True,
                           capture_output=True)
            try:
                out = subprocess.run([sys.executable, "-c", MEASURE, wt, text, aov_text, str(args.spp),
                                      str(args.repeats), str(args.resolution)], check=True,
                                     capture_output=True, text=True).stdout
                r = json.loads(out.strip().splitlines()[-1])
                assert r["file"].startswith(wt), r["file"]
            finally:
                subprocess.run(["git", "-C", ROOT, "worktree", "remove", "--force", wt], capture_output=True)
            rows.append((commit, label or commit, r))
            print(f"{label or commit:60s} steps/camera ray {r['steps']:6.1f}   {r['us']:7.2f} us/sample "
                  f"({r['cpu_us']:7.2f} CPU)   "
                  f"image mean {r['mean']:.4f}", flush=True)
    base = rows[0][2]
    print(f"\n{args.resolution}x{args.resolution} px, {args.spp} spp, max_depth 4, 128x128 plain weave; "
          "median of %d warm renders" % args.repeats)
    print("| step | commit | steps / camera ray | µs / sample (wall) | CPU µs / sample | CPU speed-up vs first |")
    print("|---|---|---|---|---|---|")
    for commit, label, r in rows:
        print(f"| {label} | {commit} | {r['steps']:.1f} | {r['us']:.1f} | {r['cpu_us']:.1f} | "
              f"{base['cpu_us'] / r['cpu_us']:.2f}× |")


if __name__ == "__main__":
    main()
