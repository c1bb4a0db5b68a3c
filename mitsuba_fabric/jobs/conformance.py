"""``mitsuba-fabric conformance --port "COMMAND"``: a real-time port's own command line run on each
conformance scene (``scenes/conformance/``, catalogue entries ``conformance_*``), each output
judged by ``compare --profile conformance`` against the scene's reference, a table printed and
the exit code 1 on any failure (what a conformance test suite is for a driver).

``COMMAND`` is a shell command line with placeholders: ``{scene}`` (the scene XML, absolute
path), ``{width}`` and ``{height}`` (the reference's size) and ``{out}`` (the image the port must
write; ``.exr`` or ``.png`` by ``--format``). An EXR may carry the AOV layers ``depth``,
``normal``, ``yarn_index``, ``component`` (the ``render`` conventions): then the geometry is
judged too; a PNG is judged by its radiance only, and the report says which checks did not run.
The in-tree port::

    mitsuba-fabric conformance --port "mitsuba-fabric realtime {scene} --resolution {width}x{height} --supersample 4 -o {out}"
"""
from __future__ import annotations

import json
import os
import shlex
import signal
import string
import subprocess
import sys
import tempfile

from ..model.errors import FabricError

PREFIX = "conformance_"
PLACEHOLDERS = ("scene", "width", "height", "out")
#: the in-tree port's command (CI runs it through the suite)
IN_TREE_PORT = ("{python} -m mitsuba_fabric.cli realtime {scene} --resolution {width}x{height} "
                "--supersample 4 -o {out}")
#: the numbers the table shows for each scene (the report has every metric)
SHOWN = (("channel_ratio_dev", "mean"), ("highlight_ratio_dev", "highlights"), ("deltae2000_mean", "dE"),
         ("flip_mean", "FLIP"), ("coverage_iou", "IoU"), ("yarn_index_agreement", "index"))


def check_command(command: str) -> None:
    """The port's command line names ``{out}`` and only the known placeholders."""
    try:
        fields = {f for _, f, _, _ in string.Formatter().parse(command) if f is not None}
    except ValueError as e:
        raise FabricError(f"conformance: --port: malformed placeholder ({e})") from None
    unknown = fields - set(PLACEHOLDERS)
    if unknown:
        raise FabricError(f"conformance: --port: unknown placeholder(s) {', '.join('{' + u + '}' for u in sorted(unknown))}; "
                          f"allowed: {', '.join('{' + p + '}' for p in PLACEHOLDERS)}")
    if "out" not in fields:
        raise FabricError("conformance: --port must name {out}, the image the port writes")


def scenes(catalog=None, only=None):
    from .reference import catalog as C
    entries = [e for e in C.load_catalog(catalog or C.DEFAULT_CATALOG) if e.name.startswith(PREFIX)]
    if not entries:
        raise FabricError("conformance: the catalogue has no conformance_* scenes")
    # a scene is named with or without the conformance_ prefix
    names = [n.strip() for item in only or () for n in str(item).split(",") if n.strip()]
    try:
        return C.select(entries, [n if n.startswith(PREFIX) else PREFIX + n for n in names])
    except FabricError as e:
        raise FabricError(f"conformance: {e}") from None


def run_scene(command: str, entry, out_path: str, refs_dir, timeout: float) -> dict:
    """Run the port on one scene and judge its image: a row of the table."""
    from ..imageio import ImageIOError, read_image
    from ..oracle.compare import CompareInputError, compare_with_profile
    from .reference import catalog as C
    w, h = entry.resolution
    line = command.format(scene=shlex.quote(str(entry.path)), width=w, height=h, out=shlex.quote(out_path))
    row = {"scene": entry.name.removeprefix(PREFIX), "command": line, "passed": False, "checks": [], "skipped": {}}
    if os.path.exists(out_path):
        os.remove(out_path)
    # the port in its own process group: a timeout ends everything it started, not only the shell
    p = subprocess.Popen(line, shell=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    try:
        stdout, stderr = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
        row["error"] = f"the port ran past {timeout:g} s"
        return row
    if p.returncode != 0:
        last = (stderr.strip() or stdout.strip() or "(no output)").splitlines()[-1]
        row["error"] = f"the port exited with {p.returncode}: {last}"
        return row
    if not os.path.isfile(out_path):
        row["error"] = f"the port wrote no {os.path.basename(out_path)}"
        return row
    try:
        cand = read_image(out_path)
        ref, _ = C.read_reference(entry, refs_dir or C.DEFAULT_OUT)
        report = compare_with_profile(cand, ref, "conformance")
    except (ImageIOError, CompareInputError, FabricError) as e:
        row["error"] = str(e).splitlines()[0]
        return row
    row["passed"] = report.passed
    row["checks"] = [{"name": c.name, "value": c.value, "op": c.op, "threshold": c.threshold, "passed": c.passed}
                     for c in report.checks]
    row["skipped"] = dict(report.skipped)
    return row


def measured(row, shown=SHOWN) -> str:
    """A row's measured values (``shown``: (check, label) pairs), or its error."""
    if "error" in row:
        return row["error"]
    by = {c["name"]: c for c in row["checks"]}
    return ", ".join(f"{label} {by[k]['value']:.3g}" for k, label in shown if k in by)


def failed_checks(row) -> list[str]:
    return [c["name"] for c in row["checks"] if not c["passed"]]


def table(rows) -> str:
    """scene | checks | measured values | PASS/FAIL (failed checks named), then what did not run."""
    out = ["| scene | checks | measured | result |", "|---|---|---|---|"]
    for r in rows:
        verdict = "PASS" if r["passed"] else "FAIL" + (f" ({', '.join(failed_checks(r))})" if failed_checks(r) else "")
        out.append(f"| {r['scene']} | {len(r['checks'])} | {measured(r)} | {verdict} |")
    skipped = {k: why for r in rows for k, why in r.get("skipped", {}).items()}
    for k, why in skipped.items():
        out.append(f"not run: {k}: {why}")
    return "\n".join(out)


def add_subparser(sub):
    p = sub.add_parser("conformance", help="run a real-time port on the conformance scenes and judge each image",
                       description="Run COMMAND (placeholders {scene}, {width}, {height}, {out}) on each conformance "
                       "scene, judge its image with compare --profile conformance against the reference, print a "
                       "table; exit 1 on any failure.")
    p.add_argument("--port", required=True, metavar="COMMAND", help="the port's command line (a shell command)")
    p.add_argument("--format", choices=["exr", "png"], default="exr", help="what {out} is (default exr)")
    p.add_argument("--only", action="append", metavar="NAME[,NAME]", help="scenes (default: all)")
    p.add_argument("--out", help="folder for the port's images (default: a temporary folder)")
    p.add_argument("--timeout", type=float, default=600.0, help="seconds per scene (default 600)")
    p.add_argument("--json", metavar="FILE", help="also write the rows as JSON")
    p.add_argument("--catalog", help="scene catalogue JSON (default: the checkout's)")
    p.add_argument("--references", help="reference folder (default: reference_images/)")
    p.set_defaults(func=cmd_conformance)


def cmd_conformance(args) -> int:
    from ..imageio import atomic_write
    from .reference import catalog as C
    if not args.timeout > 0:
        print(f"error: --timeout must be > 0, got {args.timeout}", file=sys.stderr)
        return 2
    for opt in ("json", "out"):
        v = getattr(args, opt)
        d = os.path.dirname(os.path.abspath(v)) if v else None
        if d and not os.path.isdir(d):
            print(f"error: --{opt} {v}: directory '{d}' does not exist", file=sys.stderr)
            return 2
    try:
        check_command(args.port)
        entries = scenes(args.catalog, args.only)
        refs = args.references or C.DEFAULT_OUT
        for e in entries:                  # every reference there before any port runs
            if not e.exr(refs).is_file():
                raise FabricError(f"conformance: no reference for {e.name} in {refs}; render it with "
                                  f"mitsuba-fabric references --only {e.name}")
    except FabricError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="mitsuba-fabric-conformance-") as tmp:
        out_dir = args.out or tmp
        os.makedirs(out_dir, exist_ok=True)
        rows = []
        for e in entries:
            out_path = os.path.abspath(os.path.join(out_dir, f"{e.name.removeprefix(PREFIX)}.{args.format}"))
            rows.append(run_scene(args.port, e, out_path, refs, args.timeout))
            r = rows[-1]
            print(f"{r['scene']}: {'PASS' if r['passed'] else 'FAIL'}" + (f" ({r['error']})" if "error" in r else ""),
                  flush=True)
    print(table(rows))
    if args.json:
        text = json.dumps(rows, indent=2) + "\n"

        def write(tmp):
            with open(tmp, "w") as f:
                f.write(text)
        atomic_write(args.json, write)
    failed = sum(not r["passed"] for r in rows)
    print(f"{len(rows) - failed} of {len(rows)} conformance scenes pass")
    return 1 if failed else 0
