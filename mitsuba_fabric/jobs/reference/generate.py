"""``mitsuba-fabric references``: render every catalogue scene into ``reference_images/``.

Per scene ``NAME``:

* ``NAME.exr`` -- ``rgb`` (float32, mean of all samples), ``variance`` (float32, variance of the
  pixel mean from the spread of ``passes`` independent passes; ``variance_dof = passes - 1`` in
  the header), and the pixel-centre AOVs ``depth`` (float32), ``yarn_index`` (float32),
  ``normal``, ``component``, ``sdf_steps`` (float16: unit vectors and small integers are exact
  enough). ZIP compressed.
* ``NAME.json`` -- spp, passes, seed, resolution, variant, versions, wall/render time, SHA-256 of
  the scene file and of the renderer sources, image statistics.
* ``NAME.png`` -- sRGB preview.

``index.json`` lists every reference with its size.
"""
from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from ...model.errors import FabricError
from . import catalog as C
from .scene_edit import SceneDoc


def render_entry(entry: C.SceneEntry, *, spp=None, passes=None, seed=None, resolution=None, crop=None,
                 doc: SceneDoc | None = None, progress=False, integrator_aovs=False, pass_range=None):
    """Render a catalogue scene (or an edited copy ``doc`` of it; ``pass_range``: only those
    passes, a shard). Returns (RenderResult, pixel-centre AOVs dict, seconds including loading
    and compilation)."""
    from .. import render as R
    t0 = time.perf_counter()
    doc = (doc or SceneDoc(entry.path)).copy()
    w, h = resolution or entry.resolution
    doc.set_resolution(w, h)
    if crop is not None:
        doc.set_crop(*crop)
    if not integrator_aovs:
        doc.set_integrator_param("aovs", False)
    scene = doc.load()
    result = R.render_passes(scene, spp or entry.spp, passes or entry.passes,
                             entry.seed if seed is None else seed, progress=progress, pass_range=pass_range)
    aovs = R.pixel_centre_aovs(scene)
    return result, aovs, time.perf_counter() - t0


def reference_layers(result, aovs) -> dict:
    layers = {"rgb": result.rgb.astype(np.float32)}
    if result.variance is not None:
        layers["variance"] = result.variance[..., :3].astype(np.float32)
    layers["depth"] = aovs["depth"].astype(np.float32)
    layers["normal"] = aovs["normal"].astype(np.float16)
    layers["yarn_index"] = aovs["yarn_index"].astype(np.float32)
    layers["component"] = aovs["component"].astype(np.float16)
    layers["sdf_steps"] = aovs["sdf_steps"].astype(np.float16)
    return layers


def entry_identity(e: C.SceneEntry, variant: str) -> dict:
    """What a shard of ``e``'s reference must share with the others (see :mod:`..shards`)."""
    from .. import render as R
    w, h = e.resolution
    return {"scene_sha256": e.scene_sha256(), "assets_sha256": json.dumps(C.scene_assets(str(e.path))),
            "defines": "{}", "spp": e.spp, "passes": e.passes, "seed": e.seed, "variant": variant,
            "film_size": [w, h], "crop": [0, 0, w, h], "reconstruction_filter": "box",
            "renderer_sources_sha256": C.renderer_sources_sha256()} | R.versions()


def render_shard(e: C.SceneEntry, shard: tuple[int, int], out_base: str, variant: str, progress=False) -> str:
    """``references --only NAME --shard I/N -o BASE``: one shard of ``e``'s reference."""
    from .. import shards as S
    result, aovs, _ = render_entry(e, progress=progress, pass_range=S.shard_passes(e.passes, *shard))
    path = out_base + S.SHARD_SUFFIX
    S.write_shard(path, entry_identity(e, variant) | {"shard": list(shard)}, result, aovs)
    return path


def _render_on_ray(e: C.SceneEntry, out_dir: Path, variant: str, catalog, address, count, log):
    """``e``'s reference as Ray tasks (:mod:`..cluster`): (RenderResult, AOVs); the shards stay in
    ``OUT/NAME.shards/`` until the reference is written (a re-run keeps those finished)."""
    from .. import cluster
    from .. import shards as S
    command = ["references", "--catalog", os.path.abspath(catalog), "--only", e.name, "--variant", variant]
    S.shard_passes(e.passes, 0, count or e.passes)             # more shards than passes: one line
    cuda = variant.startswith("cuda")
    if not cuda:
        command += ["--threads", "1"]
    paths = cluster.run(command, str(out_dir / e.name), count or e.passes, entry_identity(e, variant), address,
                        cuda, log=lambda m: log(f"[{e.name}] {m}"))
    result, aovs, _, _ = S.merge_shards(paths)
    return result, aovs


def generate(entries, out_dir=C.DEFAULT_OUT, *, variant: str, progress=True, log=print,
             command_line: str = "", ray=None, shards=None, catalog=C.DEFAULT_CATALOG) -> list[dict]:
    """Render and write each entry's reference (``ray``: an address, "" for a local Ray instance,
    None without Ray; ``shards`` per reference with Ray, default one per pass)."""
    import shutil
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    t_all = time.perf_counter()
    for e in entries:
        log(f"[{e.name}] {e.path.name}: {e.resolution[0]}x{e.resolution[1]}, {e.spp} spp in "
            f"{e.passes} passes, seed {e.seed}" + ("" if ray is None else f", on Ray ({ray or 'local'})"))
        t0 = time.perf_counter()
        if ray is None:
            result, aovs, _ = render_entry(e, progress=progress)
        else:
            result, aovs = _render_on_ray(e, out_dir, variant, catalog, ray or None, shards, log)
        rows.append(write_reference(e, result, aovs, time.perf_counter() - t0, out_dir, variant, command_line,
                                    log))
        if ray is not None:
            shutil.rmtree(out_dir / f"{e.name}.shards", ignore_errors=True)
    write_index(out_dir)
    log(f"all: {time.perf_counter() - t_all:.1f} s")
    return rows


def write_reference(e: C.SceneEntry, result, aovs, wall: float, out_dir: Path, variant: str, command_line: str,
                    log=print) -> dict:
    """Write ``NAME.exr``, ``NAME.png`` and ``NAME.json`` of a rendered reference; its metadata."""
    from .. import render as R
    from ...imageio import write_exr, write_png_srgb
    from ..provenance import git_commit, llvm_version, machine
    layers = reference_layers(result, aovs)
    rgb, var = layers["rgb"], layers["variance"]
    fabric = aovs["component"] > 0
    rel_sigma = (np.sqrt(var) / np.maximum(np.abs(rgb), 1e-3))[fabric if fabric.any() else slice(None)]
    meta = {
        "name": e.name, "scene": os.path.relpath(e.path, C.REPO_ROOT), "lighting": e.lighting,
        "spp": result.spp, "passes": result.passes, "seed": e.seed,
        "resolution": list(e.resolution), "variant": variant,
        "variance_dof": result.passes - 1, "reconstruction_filter": "box",
        "render_seconds": round(result.seconds, 3), "wall_seconds": round(wall, 3),
        "scene_sha256": e.scene_sha256(), "assets_sha256": C.scene_assets(str(e.path)),
        "renderer_sources_sha256": C.renderer_sources_sha256(), "git_commit": git_commit() or "none",
        "command_line": command_line, "llvm": llvm_version(),
        "machine": {"platform": platform.platform(), "cpu": machine(), "cpu_count": os.cpu_count()},
        "stats": {
            "rgb_mean": [float(x) for x in rgb.reshape(-1, 3).mean(0)],
            "median_relative_sigma_on_fabric": float(np.median(rel_sigma)),
            "p95_relative_sigma_on_fabric": float(np.percentile(rel_sigma, 95)),
            "coverage": float((aovs["component"] > 0).mean()),
            "mean_sdf_steps": float(aovs["sdf_steps"].mean()),
            "nonfinite": int((~np.isfinite(result.mean)).sum()),
        },
    } | R.versions()
    header = {("scene_name" if k == "name" else k): (json.dumps(v) if isinstance(v, (dict, list)) else str(v))
              for k, v in meta.items()}
    write_exr(e.exr(out_dir), layers, header)
    write_png_srgb(e.png(out_dir), rgb)
    meta["files"] = {p.name: p.stat().st_size for p in (e.exr(out_dir), e.png(out_dir))}
    tmp = e.meta(out_dir).with_suffix(".json.tmp")
    tmp.write_text(json.dumps(meta, indent=2) + "\n")
    os.replace(tmp, e.meta(out_dir))
    log(f"[{e.name}] {wall:.1f} s (render {result.seconds:.1f} s), median pixel sigma "
        f"{100 * meta['stats']['median_relative_sigma_on_fabric']:.2f} % on the fabric, "
        f"EXR {meta['files'][e.exr(out_dir).name] / 1024:.0f} KiB")
    return meta


def write_index(out_dir=C.DEFAULT_OUT) -> dict:
    out_dir = Path(out_dir)
    entries = []
    total = 0
    for meta_path in sorted(out_dir.glob("*.json")):
        if meta_path.name == "index.json":
            continue
        m = json.loads(meta_path.read_text())
        size = sum(m.get("files", {}).values()) + meta_path.stat().st_size
        total += size
        entries.append({"name": m["name"], "scene": m["scene"], "spp": m["spp"], "passes": m["passes"],
                        "resolution": m["resolution"], "wall_seconds": m["wall_seconds"], "bytes": size})
    index = {"total_bytes": total, "total_wall_seconds": round(sum(e["wall_seconds"] for e in entries), 1),
             "references": entries}
    (out_dir / "index.json").write_text(json.dumps(index, indent=2) + "\n")
    return index


#: What a converged reference is: >= 256 x 192 pixels with a median relative sigma <= 2 % on fabric.
TARGET_RESOLUTION = (256, 192)
TARGET_SIGMA = 0.02


def cost_markdown(entries, out_dir=C.DEFAULT_OUT) -> str:
    """Per reference: its settings and measured cost, and the cost of a converged one at
    TARGET_RESOLUTION and TARGET_SIGMA extrapolated from it (sigma ~ 1/sqrt(spp), time ~ spp x
    pixels at the same machine load)."""
    tw, th = TARGET_RESOLUTION
    rows = ["## Reference images: settings and the cost of converged ones", "",
            "Written by `mitsuba-fabric references --cost-table FILE.md` from the metadata of the committed "
            "references (rendered with exact geometry, footprint 0, on a shared 2-core machine: the times "
            f"include the load of other jobs). *spp for 2 %* = spp x (sigma / 2 %)^2; *time at {tw} x {th}* = "
            f"render time x (spp for 2 % / spp) x ({tw} x {th}) / pixels; *CPU h* = render time x the "
            "machine's cores (the LLVM back-end keeps every core busy). Each reference's passes are its "
            "shards' unit: `references --ray` (or `--shard I/N`) splits them over up to that many tasks.", "",
            "| reference | resolution | spp | passes | render time [s] | CPU h | median relative sigma on fabric | "
            f"spp for 2 % | time at {tw} x {th}, 2 % [min] |", "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    total_now = total_target = total_cpu = 0.0
    missing = []
    commits, machines = set(), set()
    for e in entries:
        try:
            m = json.loads(e.meta(out_dir).read_text())
        except (OSError, json.JSONDecodeError):
            missing.append(e.name)
            continue
        w, h = m["resolution"]
        s = m["stats"]["median_relative_sigma_on_fabric"]
        spp2 = m["spp"] * (s / TARGET_SIGMA) ** 2
        t2 = m["render_seconds"] * max(spp2, m["spp"]) / m["spp"] * (tw * th) / (w * h)
        cores = m.get("machine", {}).get("cpu_count") or 1
        cpu_h = m["render_seconds"] * cores / 3600
        total_now += m["render_seconds"]
        total_target += t2
        total_cpu += cpu_h
        commits.add(str(m.get("git_commit", "not recorded"))[:10])
        machines.add(str(m.get("machine", {}).get("cpu", "not recorded")))
        rows.append(f"| {e.name} | {w} x {h} | {m['spp']} | {m['passes']} | {m['render_seconds']:.0f} | "
                    f"{cpu_h:.2f} | {100 * s:.2f} % | {spp2:.0f} | {t2 / 60:.0f} |")
    rows += ["", f"Total render time of these references: {total_now / 60:.0f} min ({total_cpu:.1f} CPU h); "
             f"converged references at {tw} x {th} and 2 %: about {total_target / 3600:.1f} h on this machine. "
             f"Rendered on commit(s) {', '.join(sorted(commits))}; {', '.join(sorted(machines))}."]
    if missing:
        rows.append(f"No reference yet: {', '.join(missing)}.")
    return "\n".join(rows) + "\n"


def add_subparser(sub):
    p = sub.add_parser("references", help="(re)render the reference images of scenes/reference/catalog.json",
                       description="Render every reference scene (or --only some) into OUT/NAME.exr "
                       "(rgb, variance of the pixel mean, pixel-centre AOVs), NAME.json (metadata) and "
                       "NAME.png, and update OUT/index.json.")
    p.add_argument("--only", action="append", default=[], metavar="NAME[,NAME]", help="scene names")
    p.add_argument("--out", default=str(C.DEFAULT_OUT), help="output folder (default: reference_images/)")
    p.add_argument("--catalog", default=str(C.DEFAULT_CATALOG), help="scene catalogue JSON")
    p.add_argument("--variant", help="Mitsuba variant (default: cuda_ad_rgb if available, else llvm_ad_rgb)")
    p.add_argument("--list", action="store_true", help="list the scenes and exit")
    p.add_argument("--cost-table", metavar="FILE.md", help="write the section 'Reference images: settings and "
                   "the cost of converged ones' of FILE.md from the committed references' metadata, and exit")
    p.add_argument("--check", action="store_true", help="exit 1, naming them, when references are missing or "
                   "were rendered from another scene, scene file (masks, images) or rendering path than the "
                   "checkout's (except where the catalogue waives a renderer change with its reason); "
                   "renders nothing")
    from ..shards import add_options as add_shard_options
    add_shard_options(p, "each reference (--shard: of one, --only NAME)")
    p.add_argument("-o", "--output", help="with --shard: the shard file's path without .shard.npz")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_references)


def check_references(entries, out_dir) -> int:
    """``references --check``: one line per stale or missing reference; 0 when there is none."""
    import sys
    bad = 0
    for e in entries:
        if not e.exr(out_dir).is_file() or not e.meta(out_dir).is_file():
            why = [f"missing ({e.exr(out_dir)})"]
        else:
            why = C.stale_reasons(e, json.loads(e.meta(out_dir).read_text()))
        if why:
            bad += 1
            print(f"stale: {e.name}: {'; '.join(why)}", file=sys.stderr)
    if bad:
        print(f"{bad} of {len(entries)} references are stale or missing: re-render them with "
              f"mitsuba-fabric references --only NAME (or waive a renderer change in the catalogue)",
              file=sys.stderr)
        return 1
    print(f"all {len(entries)} references match the checkout's scenes, scene files and rendering path")
    return 0


def cmd_references(args) -> int:
    import sys

    import mitsuba_fabric as mf
    try:
        entries = C.select(C.load_catalog(args.catalog), args.only)
    except FabricError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.cost_table:
        from ..arguments import writable_output
        from .oracle_validation import write_section
        why = writable_output(args.cost_table, "--cost-table")
        if why:
            print(f"error: {why}", file=sys.stderr)
            return 2
        text = cost_markdown(entries, args.out)
        write_section(args.cost_table, text, "Reference images: settings and the cost of converged ones")
        print(text)
        return 0
    if args.list:
        for e in entries:
            print(f"{e.name:24s} {e.lighting:6s} {e.resolution[0]}x{e.resolution[1]} {e.spp:5d} spp "
                  f"{e.passes:3d} passes  {os.path.relpath(e.path)}")
        return 0
    if args.check:
        return check_references(entries, args.out)
    if args.shard is not None and (len(entries) != 1 or not args.output or args.ray is not None):
        print("error: --shard I/N renders one reference: give --only NAME and -o OUT (and not --ray)",
              file=sys.stderr)
        return 2
    if (args.shards is not None and args.ray is None) or (args.output and args.shard is None):
        print("error: --shards needs --ray, -o needs --shard", file=sys.stderr)
        return 2
    variant = args.variant or mf.default_variant()
    mf.set_variant(variant)
    if args.threads:
        import drjit as dr
        dr.set_thread_count(args.threads)
    try:
        if args.shard is not None:
            from ..shards import parse_shard
            try:
                shard = parse_shard(args.shard)
            except ValueError as e:
                print(f"error: {e}", file=sys.stderr)
                return 2
            print(f"wrote {render_shard(entries[0], shard, args.output, variant, not args.no_progress)}")
            return 0
        generate(entries, args.out, variant=variant, progress=not args.no_progress,
                 command_line=" ".join(["mitsuba-fabric", args.command, *args.argv]), ray=args.ray,
                 shards=args.shards, catalog=args.catalog)
    except FabricError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0
