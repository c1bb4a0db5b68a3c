"""Render the docs gallery: every named weave, every weaving technique and the stiff cases.

    python scripts/gallery.py [--out docs/images] [--only weaves,techniques,stiff] [--spp 4]

Writes three montages (small PNGs with the tile labels stored in a ``labels`` text chunk, so a test
can check coverage without rendering):

* ``gallery_weaves.png``: each weave of the library (``mitsuba_fabric.model.weave.weave_names()``),
  with its default parameters or those of :data:`WEAVE_EXAMPLES`, on one scene template (a 16 x 16 swatch, two yarn colours so that warp
  floats and weft floats are told apart, seen from above, direct lighting);
* ``gallery_techniques.png``: the example scene of each technique (damask, espolín, lampas,
  damassé with metallic weft, freestyle), re-rendered small with direct lighting;
* ``gallery_stiff.png``: each case of the stability suite, rendered as the suite's truth check
  sees it (its yarn, fabric, view and scale).

Every tile is ``--size`` pixels square (default 96) at ``--spp`` samples (default 4), lit by a
point light and a constant environment with ``max_depth`` 2 (camera hit, shadow ray, no
interreflection): a picture of the geometry, not a reference.
"""
from __future__ import annotations

import argparse
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SCENES = REPO / "scenes"

#: Weaves shown with textile parameters other than their defaults, where the default form would
#: repeat another tile (extended tabby (1, 1) is tabby) or hide what the weave is known for.
WEAVE_EXAMPLES = {
    "extended_tabby": "extended_tabby(warp_floats=(3, 1), weft_floats=(2, 2))",
    "gros_weft": "gros_weft(n=3, m=1)",
    "twill": "twill(up=3, down=1, direction=Z)",
    "satin": "satin(n=8, step=3)",
}

#: Direct lighting only: camera hit plus next-event estimation, enough to show structure cheaply.
GALLERY_MAX_DEPTH = 2

#: Technique tiles: (label, scene file, text substitutions that turn it into the shown technique).
TECHNIQUES = [
    ("damask", "satin_damask.xml", []),
    ("espolin", "espolin.xml", []),
    ("lampas", "lampas.xml", []),
    ("damasse_metallic", "damasse_metallic.xml", []),
    # freestyle: the espolín's zones as continuous (lancé) wefts that are never tied
    ("freestyle", "espolin.xml", [
        (r'(<string name="technique" value=")espolin("/>)', r"\1freestyle\2"
         '\n        <string name="zones.runs" value="continuous"/>'),
        (r'\s*<integer name="zones\.binding_(step|shift|offset)" value="[^"]*"/>', ""),
    ]),
]

WEAVE_TEMPLATE = """<scene version="3.0.0">
  <integrator type="fabric_path"><integer name="max_depth" value="{max_depth}"/>
    <float name="footprint" value="0"/></integrator>
  <sensor type="perspective">
    <float name="fov" value="34"/>
    <transform name="to_world"><lookat origin="0, -3.2, 12.5" target="0, 0, 0" up="0, 1, 0"/></transform>
    <sampler type="independent"><integer name="sample_count" value="{spp}"/></sampler>
    <film type="hdrfilm"><integer name="width" value="{size}"/><integer name="height" value="{size}"/>
      <rfilter type="box"/></film>
  </sensor>
  <emitter type="constant"><rgb name="radiance" value="0.35"/></emitter>
  <emitter type="point"><point name="position" x="-8" y="-12" z="30"/>
    <rgb name="intensity" value="900"/></emitter>
  <shape type="fabric">
    <integer name="warp.count" value="16"/> <float name="warp.spacing" value="0.45"/>
    <string name="warp.yarns" value="red"/>
    <integer name="weft.count" value="16"/> <float name="weft.spacing" value="0.45"/>
    <string name="weft.yarns" value="straw"/>
    <string name="weave" value="{weave}"/>
    <float name="red.radius_width" value="0.2"/> <float name="red.radius_height" value="0.1"/>
    <integer name="red.plies" value="2"/> <float name="red.ply_twist" value="0.8"/>
    <bsdf type="diffuse" name="red.bsdf"><rgb name="reflectance" value="0.62, 0.06, 0.08"/></bsdf>
    <float name="straw.radius_width" value="0.2"/> <float name="straw.radius_height" value="0.1"/>
    <integer name="straw.plies" value="2"/> <float name="straw.ply_twist" value="-0.8"/>
    <bsdf type="diffuse" name="straw.bsdf"><rgb name="reflectance" value="0.75, 0.62, 0.3"/></bsdf>
  </shape>
</scene>
"""


def _to_srgb8(rgb: np.ndarray) -> np.ndarray:
    rgb = np.clip(np.nan_to_num(rgb[..., :3]), 0.0, 1.0)
    srgb = np.where(rgb <= 0.0031308, 12.92 * rgb, 1.055 * np.power(rgb, 1 / 2.4) - 0.055)
    return (srgb * 255 + 0.5).astype(np.uint8)


def _render(mi, scene, spp: int) -> np.ndarray:
    return _to_srgb8(np.asarray(mi.render(scene, spp=spp, seed=1), dtype=np.float32))


def montage(tiles: list[tuple[str, np.ndarray]], path: Path, columns: int) -> None:
    """Tiles in a grid with their label under each; the labels also go into a PNG text chunk."""
    from PIL import Image, ImageDraw, ImageFont
    from PIL.PngImagePlugin import PngInfo
    th, tw = tiles[0][1].shape[:2]
    label_h = 12
    rows = -(-len(tiles) // columns)
    sheet = Image.new("RGB", (columns * tw, rows * (th + label_h)), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    font = ImageFont.load_default()
    for k, (label, img) in enumerate(tiles):
        x, y = (k % columns) * tw, (k // columns) * (th + label_h)
        sheet.paste(Image.fromarray(img), (x, y))
        text = label if draw.textlength(label, font=font) <= tw - 2 else label[: max(1, tw // 6 - 1)] + "."
        draw.text((x + 2, y + th), text, fill=(0, 0, 0), font=font)
    info = PngInfo()
    info.add_text("labels", "\n".join(label for label, _ in tiles))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.png")
    # 64 colours keep a montage at a few tens of kB; the tiles are low-spp previews anyway
    sheet = sheet.quantize(colors=64, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    sheet.save(tmp, pnginfo=info, optimize=True)
    tmp.replace(path)


def montage_labels(path: Path) -> list[str]:
    """The tile labels stored in a gallery montage."""
    from PIL import Image
    with Image.open(path) as im:
        text = im.text.get("labels", "")
    return [s for s in text.split("\n") if s]


def render_weaves(mi, size: int, spp: int, log) -> list[tuple[str, np.ndarray]]:
    from mitsuba_fabric.model.weave import weave_names
    tiles = []
    for name in weave_names():
        t0 = time.perf_counter()
        spec = WEAVE_EXAMPLES.get(name, name)
        scene = mi.load_string(WEAVE_TEMPLATE.format(weave=spec, size=size, spp=spp,
                                                     max_depth=GALLERY_MAX_DEPTH))
        tiles.append((name, _render(mi, scene, spp)))
        log(f"weave {spec}: {time.perf_counter() - t0:.1f} s")
    return tiles


def _small_scene_text(text: str, size: int, spp: int) -> str:
    text = re.sub(r'(<default name="resx" value=")[^"]*', rf"\g<1>{size}", text)
    text = re.sub(r'(<default name="resy" value=")[^"]*', rf"\g<1>{size}", text)
    text = re.sub(r'(<default name="spp" value=")[^"]*', rf"\g<1>{spp}", text)
    text, n = re.subn(r'(<integer name="max_depth" value=")[^"]*"/>',
                      rf'\g<1>{GALLERY_MAX_DEPTH}"/><float name="footprint" value="0"/>', text, count=1)
    if n != 1:
        raise SystemExit("gallery: a technique scene has no fabric_path max_depth to set")
    return text


def load_technique_scene(mi, fname: str, subs, size: int, spp: int):
    """The technique's example scene, edited: small, direct light only, plus ``subs``."""
    text = _small_scene_text((SCENES / fname).read_text(), size, spp)
    for pattern, repl in subs:
        text, n = re.subn(pattern, repl, text)
        if n == 0:
            raise SystemExit(f"gallery: {fname} no longer contains {pattern!r}")
    # The scenes name their masks relative to scenes/: load the edited copy from beside them.
    fd, tmp = tempfile.mkstemp(dir=SCENES, prefix=".gallery_", suffix=".xml")
    try:
        with open(fd, "w") as f:
            f.write(text)
        return mi.load_file(tmp)
    finally:
        Path(tmp).unlink()


def render_techniques(mi, size: int, spp: int, log) -> list[tuple[str, np.ndarray]]:
    tiles = []
    for label, fname, subs in TECHNIQUES:
        t0 = time.perf_counter()
        scene = load_technique_scene(mi, fname, subs, size, spp)
        tiles.append((label, _render(mi, scene, spp)))
        log(f"technique {label}: {time.perf_counter() - t0:.1f} s")
    return tiles


def stiff_scene_xml(case, size: int, spp: int) -> str:
    """The scene of the stability suite's finite check for ``case``, at ``size`` x ``size`` px."""
    import dataclasses
    from mitsuba_fabric.jobs.reference import stability as st
    s = case.spacing
    if case.main == "small":
        counts, centre = case.counts, np.zeros(3)
    elif case.main == "big_centre":      # the crossing at the centre of the big fabric
        counts = st.BIG
        centre = np.array([(st.BIG[0] // 2 + 0.5 - 0.5 * st.BIG[0]) * s,
                           (st.BIG[1] // 2 + 0.5 - 0.5 * st.BIG[1]) * s, 0.0])
    else:                                # the far corner of the big fabric
        counts = st.BIG
        centre = np.array([0.5 * st.BIG[0] * s, 0.5 * st.BIG[1] * s, 0.0])
    v = case.view
    cam = (tuple(centre + v.eye), tuple(centre + v.look), tuple(v.up), v.fov)
    small = dataclasses.replace(case, res=(size, size))
    return st.scene_xml(small, st.fabric_xml(small, counts), [cam], max_depth=GALLERY_MAX_DEPTH,
                        tracer={"footprint": 0.0}, spp=spp)


def render_stiff(mi, size: int, spp: int, log) -> list[tuple[str, np.ndarray]]:
    from mitsuba_fabric.jobs.reference import stability as st
    tiles = []
    for case in st.CASES:
        t0 = time.perf_counter()
        scene = mi.load_string(stiff_scene_xml(case, size, spp))
        tiles.append((case.name, _render(mi, scene, spp)))
        log(f"stiff {case.name}: {time.perf_counter() - t0:.1f} s")
    return tiles


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(REPO / "docs" / "images"))
    ap.add_argument("--only", default="weaves,techniques,stiff")
    ap.add_argument("--size", type=int, default=96)
    ap.add_argument("--spp", type=int, default=4)
    ap.add_argument("--variant", default="llvm_ad_rgb")
    args = ap.parse_args(argv)
    parts = [p for p in args.only.split(",") if p]
    bad = [p for p in parts if p not in ("weaves", "techniques", "stiff")]
    if bad or not 16 <= args.size <= 512 or not 1 <= args.spp <= 1024:
        print("gallery: --only takes weaves,techniques,stiff; --size 16..512; --spp 1..1024", file=sys.stderr)
        return 2
    import mitsuba_fabric as mf
    mi = mf.set_variant(args.variant)
    out = Path(args.out)

    def log(msg):
        print(msg, flush=True)
    jobs = {"weaves": (render_weaves, 5), "techniques": (render_techniques, 5), "stiff": (render_stiff, 6)}
    for part in parts:
        t0 = time.perf_counter()
        fn, cols = jobs[part]
        montage(fn(mi, args.size, args.spp, log), out / f"gallery_{part}.png", cols)
        log(f"wrote {out / f'gallery_{part}.png'} ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
