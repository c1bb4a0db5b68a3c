"""``mitsuba-fabric import DRAFT.wif -o SCENE.xml``: a ready-to-render scene from a weaving draft.

The draft's drawdown is the weave (the scene refers to the draft file), its threads' colours (the
colour table, display sRGB) become yarn types, one per colour on each side, and its thread spacing
becomes the layers' spacing. A yarn's section is ``thickness / 2`` wide (or ``YARN_WIDTH`` of the
spacing when the draft gives no thickness) and ``SECTION_RATIO`` of that high. The camera frames
the whole fabric (``repeats`` x ``repeats`` repeats of the draft) from above the front edge, lit by
an environment and a directional light.
"""
from __future__ import annotations

import math
import os
import sys

#: spacing in mm when the draft gives none
DEFAULT_SPACING = 0.5
#: yarn half-width as a fraction of the spacing when the draft gives no thickness
YARN_WIDTH = 0.45
#: section height / width of the imported yarns (a thread flattened in the cloth)
SECTION_RATIO = 0.6
#: colours of the two sides when the draft has no colour table
PLAIN_COLOURS = {"warp": (0.78, 0.72, 0.59), "weft": (0.55, 0.48, 0.35)}
FILM = (480, 360)
FOV = 35.0          # degrees
SPP = 16


def _hex(rgb) -> str:
    return "#" + "".join(f"{round(255 * min(max(c, 0.0), 1.0)):02x}" for c in rgb)


def _side(draft, side: str, n: int):
    """(yarn-type name per thread, {name: colour}, spacing mm, half-width mm) of one side."""
    colours = getattr(draft, f"{side}_colours") or (PLAIN_COLOURS[side],) * n
    spacing = getattr(draft, f"{side}_spacing") or DEFAULT_SPACING
    thickness = getattr(draft, f"{side}_thickness")
    half_width = 0.5 * thickness if thickness else YARN_WIDTH * spacing
    names, types = [], {}
    for c in colours:
        key = _hex(c)
        if key not in types:
            types[key] = f"{side}{len(types) + 1}"
        names.append(types[key])
    return names, {name: key for key, name in types.items()}, spacing, half_width


def draft_scene(draft, weave_ref: str, repeats: int = 1) -> str:
    """Scene XML for ``draft`` (a :class:`~mitsuba_fabric.model.weave.WifDraft`); ``weave_ref`` is
    the draft's path as the scene file refers to it."""
    from xml.sax.saxutils import quoteattr
    warp_names, warp_types, s_warp, w_warp = _side(draft, "warp", draft.ends)
    weft_names, weft_types, s_weft, w_weft = _side(draft, "weft", draft.picks)
    n_ends, n_picks = draft.ends * repeats, draft.picks * repeats
    lines = [f'<integer name="warp.count" value="{n_ends}"/>', f'<float name="warp.spacing" value="{s_warp:g}"/>',
             f'<string name="warp.yarns" value="{" ".join(warp_names)}"/>',
             f'<integer name="weft.count" value="{n_picks}"/>', f'<float name="weft.spacing" value="{s_weft:g}"/>',
             f'<string name="weft.yarns" value="{" ".join(weft_names)}"/>',
             f'<string name="weave" value={quoteattr(weave_ref)}/>']
    for types, half in ((warp_types, w_warp), (weft_types, w_weft)):
        for name, colour in types.items():
            lines += [f'<float name="{name}.radius_width" value="{half:g}"/>',
                      f'<float name="{name}.radius_height" value="{SECTION_RATIO * half:g}"/>',
                      f'<bsdf type="yarn" name="{name}.bsdf"><string name="reflectance" value="{colour}"/></bsdf>']
    extent = max(n_ends * s_warp, n_picks * s_weft)
    d = 0.75 * extent / math.tan(math.radians(FOV / 2)) + 2.0 * max(w_warp, w_weft)
    body = "\n        ".join(lines)
    return f"""<scene version="3.0.0">
    <!-- imported from the weaving draft {os.path.basename(weave_ref)} -->
    <integrator type="fabric_path"><integer name="max_depth" value="4"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="{FOV:g}"/>
        <transform name="to_world"><lookat origin="0, {-0.35 * d:.4g}, {d:.4g}" target="0, 0, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="{SPP}"/></sampler>
        <film type="hdrfilm"><integer name="width" value="{FILM[0]}"/><integer name="height" value="{FILM[1]}"/>
            <rfilter type="box"/></film>
    </sensor>
    <emitter type="constant"><rgb name="radiance" value="0.4"/></emitter>
    <emitter type="directional"><vector name="direction" x="0.3" y="0.4" z="-1"/><rgb name="irradiance" value="2"/></emitter>
    <shape type="fabric" id="draft">
        {body}
    </shape>
</scene>
"""


def add_subparser(sub):
    from .arguments import positive
    p = sub.add_parser("import", help="write a ready scene from a WIF weaving draft",
                       description="Write SCENE.xml from DRAFT.wif: its drawdown as the weave, one yarn type "
                       "per thread colour on each side (the draft's colour table, sRGB), its thread spacing "
                       "and thickness, a camera framing the fabric, an environment and a directional light.")
    p.add_argument("draft", help="WIF draft")
    p.add_argument("-o", "--output", required=True, help="scene XML to write")
    p.add_argument("--repeats", type=positive, default=1, help="repeats of the draft along each side (default 1)")
    p.set_defaults(func=cmd_import)


def cmd_import(args) -> int:
    from .arguments import writable_output
    from ..imageio import atomic_write
    from ..model.weave.io import read_wif
    why = writable_output(args.output)
    if why:
        print(f"error: {why}", file=sys.stderr)
        return 2
    draft = read_wif(args.draft)
    out_dir = os.path.dirname(os.path.abspath(args.output))
    text = draft_scene(draft, os.path.relpath(os.path.abspath(args.draft), out_dir), args.repeats)
    def write(tmp):
        with open(tmp, "w") as f:
            f.write(text)
    atomic_write(args.output, write)
    print(f"wrote {args.output}: {draft.ends * args.repeats} ends x {draft.picks * args.repeats} picks, "
          f"{'colours from the draft' if draft.warp_colours else 'no colour table: two plain colours'}")
    return 0
