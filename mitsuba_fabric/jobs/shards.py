"""Renders split into shards and merged: ``render --shard I/N`` renders the I-th of N contiguous
blocks of a render's passes (pass k has the seed ``pass_seed(seed, k)`` whichever shard renders
it, so shards never share a seed) and writes their images, unaveraged, to ``OUT.shard.npz``;
``merge OUT SHARD...`` adds every pass in pass order with the render's own accumulator, so the
mean, the variance of the mean and ``variance_dof`` are bit-identical to one unsplit render of the
same passes, whatever the order the shards are given in. Shards of film windows (``--crop``) are
stitched into the whole film, which may exceed the single-render size limit (the shards of one
window alone give that window's image).

Every shard records what it was rendered from: the scene's SHA-256 and those of the files it
references, the ``-D`` values, spp, passes, seed, variant, film size, the renderer's sources and
the Mitsuba / Dr.Jit versions; ``merge`` refuses shards that differ in any of them, with one line.
"""
from __future__ import annotations

import json
import os
import re
import sys

import numpy as np

from ..imageio import atomic_write
from ..model.errors import FabricError

SHARD_FORMAT = "mitsuba-fabric shard 1"
SHARD_SUFFIX = ".shard.npz"
#: metadata every shard of one merge must share
IDENTITY = ("scene_sha256", "assets_sha256", "defines", "spp", "passes", "seed", "variant", "film_size",
            "reconstruction_filter", "channels", "renderer_sources_sha256", "mitsuba", "drjit")
#: largest side of a merged (stitched) film
MAX_FILM_SIDE = 65536


def parse_shard(text: str) -> tuple[int, int]:
    """``I/N`` with 0 <= I < N (the shard index is 0-based, as Slurm array task ids)."""
    m = re.fullmatch(r"\s*(\d+)\s*/\s*(\d+)\s*", text)
    if not m or int(m.group(2)) < 1 or int(m.group(1)) >= int(m.group(2)):
        raise ValueError(f"--shard {text!r}: must be I/N with 0 <= I < N (e.g. 0/4)")
    return int(m.group(1)), int(m.group(2))


def shard_passes(passes: int, index: int, count: int) -> range:
    """The contiguous block of passes shard ``index`` of ``count`` renders (sizes differ by at
    most one); FabricError when there are more shards than passes."""
    if count > passes:
        raise FabricError(f"--shard {index}/{count}: more shards than passes ({passes}); use N <= {passes} "
                          "or more --passes")
    lo = index * passes // count
    return range(lo, (index + 1) * passes // count)


# ------------------------------------------------------------------------------------------------
# shard files


def write_shard(path: str, meta: dict, result, aovs: dict) -> None:
    """One shard: its passes' images, the pixel-centre AOVs of its window, its metadata."""
    arrays = {f"pass_{k}": img for k, _, img in result.pass_images}
    arrays.update({f"aov_{name}": np.asarray(v) for name, v in aovs.items()})
    meta = dict(meta, format=SHARD_FORMAT, pass_spp=[n for _, n, _ in result.pass_images],
                pass_indices=[k for k, _, _ in result.pass_images], channels=result.channels,
                render_seconds=result.seconds, budget_exhausted=result.budget_exhausted)
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)

    def write(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
    atomic_write(path, write)


class Shard:
    """A shard file: its metadata, checked on reading; the pass images and AOVs are read when
    asked for, each time from a file opened and closed again (a merge of thousands of shards
    holds no file open)."""

    def __init__(self, path: str):
        import zipfile
        self.path = path
        try:
            with np.load(path, allow_pickle=False) as data:
                self.meta = json.loads(bytes(data["meta"]).decode())
                self.files = set(data.files)
        except (OSError, ValueError, KeyError, json.JSONDecodeError, EOFError, zipfile.BadZipFile) as e:
            raise FabricError(f"merge: {path}: not a shard file ({type(e).__name__}: {e})") from None
        m = self.meta
        if not isinstance(m, dict) or m.get("format") != SHARD_FORMAT:
            raise FabricError(f"merge: {path}: not a shard file (format {m.get('format') if isinstance(m, dict) else m!r}, "
                              f"expected {SHARD_FORMAT!r})")
        try:
            fw, fh = (int(v) for v in m["film_size"])
            x, y, w, h = (int(v) for v in m["crop"])
            ok = (len(m["pass_indices"]) == len(m["pass_spp"]) and 0 < fw <= MAX_FILM_SIDE and 0 < fh <= MAX_FILM_SIDE
                  and 0 <= x and 0 <= y and w > 0 and h > 0 and x + w <= fw and y + h <= fh
                  and all(f"pass_{k}" in self.files for k in m["pass_indices"]))
        except (KeyError, TypeError, ValueError):
            ok = False
        if not ok:
            raise FabricError(f"merge: {path}: damaged shard (its window, film size (sides <= {MAX_FILM_SIDE}) "
                              "or passes are inconsistent)")
        self.shape = (h, w, len(m["channels"]))

    @property
    def crop(self) -> tuple[int, int, int, int]:
        return tuple(self.meta["crop"])

    def passes(self):
        with np.load(self.path, allow_pickle=False) as data:
            for k, n in zip(self.meta["pass_indices"], self.meta["pass_spp"]):
                img = data[f"pass_{k}"]
                if img.shape != self.shape or img.dtype != np.float32:
                    raise FabricError(f"merge: {self.path}: pass {k} is {img.shape} {img.dtype}, expected "
                                      f"{self.shape} float32 (a damaged shard)")
                yield k, n, img

    def aovs(self) -> dict:
        with np.load(self.path, allow_pickle=False) as data:
            return {name[4:]: data[name] for name in data.files if name.startswith("aov_")}


def _check_same(shards):
    first = shards[0]
    for s in shards[1:]:
        for key in IDENTITY:
            if s.meta.get(key) != first.meta.get(key):
                raise FabricError(f"merge: {s.path} and {first.path} are shards of different renders: "
                                  f"{key} differs ({str(s.meta.get(key))[:60]!r} vs {str(first.meta.get(key))[:60]!r})")


def merge_shards(paths):
    """(RenderResult of the whole film, pixel-centre AOVs, metadata) from shard files."""
    from .render import PassAccumulator, RenderResult
    if not paths:
        raise FabricError("merge: no shard files given")
    shards = [Shard(p) for p in paths]
    _check_same(shards)
    meta = shards[0].meta
    spp, passes = meta["spp"], meta["passes"]
    fw, fh = meta["film_size"]
    tiles = {}
    for s in shards:
        tiles.setdefault(s.crop, []).append(s)
    window = None
    if len(tiles) == 1:                  # one window: its own image (as render --crop writes it)
        window = next(iter(tiles))
        tiles = {(0, 0, window[2], window[3]): next(iter(tiles.values()))}
        if list(window) == [0, 0, fw, fh]:
            window = None
        fw, fh = window[2:] if window else (fw, fh)
    covered = np.zeros((fh, fw), np.int32)
    mean = variance = None
    aovs = {}
    seconds, exhausted = 0.0, {"camera": 0, "bounce": 0, "shadow": 0}
    for crop, group in sorted(tiles.items()):
        x, y, w, h = crop
        group.sort(key=lambda s: s.meta["pass_indices"][0] if s.meta["pass_indices"] else -1)
        have = [k for s in group for k in s.meta["pass_indices"]]
        if have != list(range(passes)):
            missing = sorted(set(range(passes)) - set(have))
            extra = sorted(k for k in set(have) if have.count(k) > 1)
            what = f"passes {missing} missing" if missing else f"passes {extra} given twice"
            raise FabricError(f"merge: window {x},{y},{w},{h}: {what} (need each of the {passes} passes once)")
        acc = PassAccumulator(spp, passes)
        for s in group:
            for _, n, img in s.passes():
                acc.add(n, img)
            seconds += s.meta["render_seconds"]
            for k, v in s.meta["budget_exhausted"].items():
                exhausted[k] += v
        m, v = acc.result()
        if mean is None:
            mean = np.zeros((fh, fw, m.shape[-1]), np.float32)
            variance = None if v is None else np.zeros_like(mean)
        mean[y:y + h, x:x + w] = m
        if v is not None:
            variance[y:y + h, x:x + w] = v
        for name, a in group[0].aovs().items():
            if name not in aovs:
                aovs[name] = np.zeros((fh, fw) + a.shape[2:], a.dtype)
            aovs[name][y:y + h, x:x + w] = a
        covered[y:y + h, x:x + w] += 1
    if covered.min() != 1 or covered.max() != 1:
        bad = "overlap" if covered.max() > 1 else "leave pixels uncovered"
        raise FabricError(f"merge: the shards' windows {bad} of the {fw}x{fh} film (give windows that tile it)")
    result = RenderResult(mean, variance, meta["channels"], spp, passes, seconds, [], exhausted)
    extra = {"film_size": [fw, fh]}
    if window is not None:               # as render --crop records it
        extra |= {"crop_of_film": ",".join(map(str, window)), "whole_film_size": "x".join(map(str, meta["film_size"]))}
    return result, aovs, meta | extra, len(shards)


def merged_header(meta: dict, n: int) -> dict:
    """The EXR header of a merge: the shards' shared metadata (not their own passes and timing)."""
    own = ("format", "pass_spp", "pass_indices", "channels", "budget_exhausted", "render_seconds", "crop",
           "shard", "film_size")
    fw, fh = meta["film_size"]
    out = {k: v for k, v in meta.items() if k not in own}
    out["shard_command_line"] = out.pop("command_line", "")
    return out | {"merged_shards": str(n), "resolution": f"{fw}x{fh}"}


# ------------------------------------------------------------------------------------------------
# command line


def add_options(p, what: str = "the render") -> None:
    """The options that split ``what`` into shards, run them on Ray, or pin its thread count
    (``render`` and ``references`` take the same ones)."""
    from .arguments import positive
    p.add_argument("--shard", metavar="I/N", help=f"render only the I-th (0-based) of N contiguous blocks of the "
                   f"passes of {what} and write their images to OUT{SHARD_SUFFIX} (-o OUT) for `mitsuba-fabric "
                   "merge` (the seeds are the unsplit render's, so shards never share one)")
    p.add_argument("--ray", nargs="?", const="", metavar="ADDRESS", help=f"render the shards of {what} as Ray "
                   "tasks, on a local Ray instance or the cluster at ADDRESS (pip install "
                   "'mitsuba-fabric[cluster]'); finished shards are kept (resumable), then merged")
    p.add_argument("--shards", type=positive, help="with --ray: number of shards (default: one per pass)")
    p.add_argument("--threads", type=positive, help="CPU threads of an LLVM variant (default: every core); with 1 "
                   "a render is reproducible bit for bit (the film's atomic adds then have one order)")



def add_subparser(sub):
    p = sub.add_parser("merge", help="merge shard files (render --shard I/N) into OUT.exr and OUT.png",
                       description="Merge the shards of one render (render --shard I/N, any order; shards of "
                       "--crop windows are stitched into the whole film) into OUT.exr and OUT.png, exactly as "
                       "one unsplit render of the same passes would write them. Shards of different scenes, "
                       "assets, settings or renderer sources are refused.")
    p.add_argument("output", help="output path (OUT or OUT.exr)")
    p.add_argument("shards", nargs="+", help=f"shard files (*{SHARD_SUFFIX})")
    p.set_defaults(func=cmd_merge)


def cmd_merge(args) -> int:
    from .arguments import writable_output
    from .render import write_render
    out = args.output[:-4] if args.output.lower().endswith(".exr") else args.output
    for path in (out + ".exr", out + ".png"):
        why = writable_output(path)
        if why:
            print(f"error: {why}", file=sys.stderr)
            return 2
    for p in args.shards:
        if not os.path.isfile(p):
            print(f"error: merge: shard file not found: {p}", file=sys.stderr)
            return 2
    try:
        result, aovs, meta, n = merge_shards(args.shards)
        fw, fh = meta["film_size"]
        if fw > MAX_FILM_SIDE or fh > MAX_FILM_SIDE:
            raise FabricError(f"merge: film {fw}x{fh}: each side must be at most {MAX_FILM_SIDE}")
        write_render(out, result, aovs, merged_header(meta, n) | {
            "command_line": " ".join(["mitsuba-fabric", args.command, *args.argv])})
    except FabricError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(f"wrote {out}.exr and {out}.png ({fw}x{fh}, {result.spp} spp in {result.passes} passes from {n} shards)")
    return 0
