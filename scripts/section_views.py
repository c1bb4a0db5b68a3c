"""Render the section-view montages of the docs: for each section scene, a top view, a cut along a
supplementary pick (``section = "y<=c"``, seen from +y) and a cut along an end (``"x<=c"``, seen
from +x; with a binding warp, along the binding end nearest that end), as small PNG montages in
docs/images (``section_<scene>.png``).

    python scripts/section_views.py [--out docs/images] [--size 160] [--spp 8]

Lighting and tile format are the gallery's (scripts/gallery.py): direct lighting, a picture of the
geometry, not a reference.
"""
from __future__ import annotations

import argparse
import re
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SCENES = REPO / "scenes"
sys.path.insert(0, str(Path(__file__).resolve().parent))

#: scene file -> (row of the cut pick, end of the cut): near the middle of the motif
SECTION_SCENES = {"lampas_section.xml": (16, 24), "espolin_section.xml": (18, 24)}
#: camera distance from the cut (mm) and field of view (degrees): a few crossings across
VIEW_DISTANCE, VIEW_FOV = 5.0, 32.0


def cut_positions(desc, row: int, end: int) -> tuple[float, float, str]:
    """(y of slot 0's pick in ``row``, x of ``end`` -- or of the binding end nearest it --, what the
    end cut shows) in the fabric frame."""
    s_f, s_w = desc.weft.spacing, desc.warp.spacing
    slots = len(desc.pattern.slots) if desc.pattern is not None else 0
    shift = s_f / (slots + 1) if desc.own_pick_position else 0.0
    y = (row - 0.5 * (desc.weft.count - 1)) * s_f + shift
    what = "end"
    if desc.binding is not None:
        left = desc.binding.left_ends(desc.warp.count)
        b = int(abs(left + 0.5 - end).argmin())
        end, what = left[b] + 0.5, "binding end"
    x = (end - 0.5 * (desc.warp.count - 1)) * s_w
    return y, x, what


def _with(text: str, section: str | None, origin: str | None, target: str | None) -> str:
    if section is not None:
        text, n = re.subn(r'(<shape type="fabric"[^>]*>)', rf'\1\n        <string name="section" value="{section}"/>',
                          text, count=1)
        assert n == 1
    if origin is not None:
        text, n = re.subn(r'<lookat origin="[^"]*" target="[^"]*"', f'<lookat origin="{origin}" target="{target}"',
                          text, count=1)
        assert n == 1
        text = re.sub(r'(<float name="fov" value=")[^"]*', rf"\g<1>{VIEW_FOV}", text, count=1)
    return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(REPO / "docs" / "images"))
    ap.add_argument("--size", type=int, default=160)
    ap.add_argument("--spp", type=int, default=8)
    args = ap.parse_args(argv)
    import mitsuba_fabric
    mi = mitsuba_fabric.set_variant("llvm_ad_rgb")
    from gallery import _render, _small_scene_text, montage
    from mitsuba_fabric.jobs.render import load_scene
    from mitsuba_fabric.tracing.registry import fabrics_in
    for fname, (row, end) in SECTION_SCENES.items():
        base = (SCENES / fname).read_text()
        desc = fabrics_in(load_scene(str(SCENES / fname)))[0].desc
        y, x, what = cut_positions(desc, row, end)
        d = VIEW_DISTANCE
        views = [("top", None, None, None),
                 (f"pick cut y={y:.3f}", f"y<={y:.4f}", f"{0.4 * d:.3f}, {y + d:.4f}, {0.6 * d:.3f}", f"0, {y:.4f}, 0"),
                 (f"{what} cut x={x:.3f}", f"x<={x:.4f}", f"{x + d:.4f}, {0.4 * d:.3f}, {0.6 * d:.3f}", f"{x:.4f}, 0, 0")]
        tiles = []
        for label, section, origin, target in views:
            t0 = time.perf_counter()
            text = _small_scene_text(_with(base, section, origin, target), args.size, args.spp)
            fd, tmp = tempfile.mkstemp(dir=SCENES, prefix=".sections_", suffix=".xml")
            try:
                with open(fd, "w") as f:
                    f.write(text)
                scene = mi.load_file(tmp)
            finally:
                Path(tmp).unlink()
            tiles.append((label, _render(mi, scene, args.spp)))
            print(f"{fname} {label}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
        montage(tiles, Path(args.out) / f"section_{Path(fname).stem}.png", columns=3)
    return 0


if __name__ == "__main__":
    sys.exit(main())
