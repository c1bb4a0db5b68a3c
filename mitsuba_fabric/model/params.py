"""Parameters of a ``fabric`` (a plain mapping with dotted keys) -> a :class:`FabricDescription`, and
the one set of validation helpers every plugin uses (numbers with ranges, booleans, strings, choices).

Nothing here imports Mitsuba: file names are resolved and nested objects (BSDFs) recognised by
callables the caller passes, so the parser runs and is tested on plain data.
"""
from __future__ import annotations

import math
import os
import re
from typing import Any, Callable, Mapping

import numpy as np

from .clip import CLIP_KEYS, parse_clip  # noqa: F401  (CLIP_KEYS: part of the accepted-key set this module exposes)
from .description import BindingWarp, FabricDescription, Layer
from .errors import FabricError
from .pattern import TECHNIQUE_ALIASES, TECHNIQUES, ZONE_OPTIONS, Zone, build_pattern, fit_masks
from .yarn_type import YarnType

LAYER_KEYS = {"count", "spacing", "density", "yarns", "visible", "crimp", "compression", "z_offset"}
YARN_KEYS = {"radius", "radius_width", "radius_height", "plies", "ply_twist", "ply_radius", "fibres",
             "fibre_twist", "fibre_radius", "cover_bandwidth", "cover_twist", "cover_thickness",
             "bsdf", "cover_bsdf"}
ZONE_TYPE_KEYS = {"mask"}                          # <zone>.mask, besides the yarn-type keys
ZONE_LAYER_KEYS = {"visible", "z_offset"} | set(ZONE_OPTIONS)
FABRIC_KEYS = {"to_world", "gap", "crimp", "weave", "weave_convention", "weave_threshold", "compression",
               "technique", "background", "figure_weave", "mask_fit", "zones", "section"}
BINDING_KEYS = {"ratio", "offset", "yarns", "weave", "visible", "z_offset"}
RESERVED_NAMES = ("warp", "weft", "zones", "clip", "binding")
MAX_YARNS_PER_LAYER = 1 << 24     # yarn indices stay exact in float32
MAX_YARN_INDEX = 1 << 24          # n_ends + n_picks * (1 + zones): the yarn_index AOV is float32
# a 'to_world' whose linear part has a smaller |determinant| is singular for the tracer's
# inverse transform (float32: lengths below ~1e-10 mm)
MIN_TRANSFORM_DETERMINANT = 1e-30


# --------------------------------------------------------------------------------------------
# Validation helpers (``owner`` is the plugin name that starts every message)


def _bound(x) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


def range_text(lo, hi, lo_open=False, hi_open=False) -> str:
    """``[lo, hi]`` / ``(lo, hi]`` ... as every error message writes a range (None: unbounded)."""
    return (f"{'(' if lo_open else '['}{'-inf' if lo is None else _bound(lo)}, "
            f"{'inf' if hi is None else _bound(hi)}{')' if hi_open else ']'}")


def number(v, key, kind=float, lo=None, hi=None, lo_open=False, hi_open=False, owner="fabric", unit=""):
    """``v`` as ``kind`` (int or float), finite and inside the range, else FabricError
    ``owner: 'key' = v is out of range; allowed [lo, hi]unit``."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise FabricError(f"{owner}: '{key}' must be {'an integer' if kind is int else 'a number'}, got {v!r}")
    if kind is int:
        if not math.isfinite(float(v)) or float(v) != int(v):
            raise FabricError(f"{owner}: '{key}' must be an integer, got {v}")
        v = int(v)
    else:
        v = float(v)
        if not math.isfinite(v):
            raise FabricError(f"{owner}: '{key}' must be finite, got {v}")
    bad = (lo is not None and (v < lo or (lo_open and v == lo))) or \
          (hi is not None and (v > hi or (hi_open and v == hi)))
    if bad:
        raise FabricError(f"{owner}: '{key}' = {v} is out of range; allowed {range_text(lo, hi, lo_open, hi_open)}{unit}")
    return v


def boolean(v, key, owner="fabric") -> bool:
    if not isinstance(v, bool):
        raise FabricError(f"{owner}: '{key}' must be a boolean, got {v!r}")
    return v


def string(v, key, owner="fabric") -> str:
    if not isinstance(v, str):
        raise FabricError(f"{owner}: '{key}' must be a string, got {v!r}")
    return v.strip()


def choice(v, key, choices, aliases=None, owner="fabric") -> str:
    s = string(v, key, owner).lower()
    s = (aliases or {}).get(s, s)
    if s not in choices:
        raise FabricError(f"{owner}: '{key}' = {v!r}; allowed: {', '.join(choices)}")
    return s


def unknown_keys(keys, allowed, owner) -> None:
    """FabricError naming the first key not in ``allowed`` and listing the allowed ones."""
    for k in keys:
        if k not in allowed:
            raise FabricError(f"{owner}: unknown parameter '{k}'; allowed: {', '.join(sorted(allowed))}")


# the fabric parser's shorthands: a value taken from the mapping by key
def _num(props, key, kind=float, lo=None, hi=None, lo_open=False, hi_open=False):
    return number(props[key], key, kind, lo, hi, lo_open, hi_open)


def _string(props, key) -> str:
    return string(props[key], key)


def _choice(props, key, choices, aliases=None) -> str:
    return choice(props[key], key, choices, aliases)


def _bool(props, key) -> bool:
    return boolean(props[key], key)


def _sequence(props, key) -> list[str]:
    v = props[key]
    if not isinstance(v, str):
        raise FabricError(f"fabric: '{key}' must be a string of yarn-type names, got {v!r}")
    names = [n for n in re.split(r"[\s,]+", v.strip()) if n]
    if not names:
        raise FabricError(f"fabric: '{key}' lists no yarn type")
    for n in names:
        if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", n) or n in RESERVED_NAMES:
            raise FabricError(f"fabric: '{key}': invalid yarn-type name '{n}' (letters, digits, _; not "
                              "warp/weft/zones)")
    return names


def _plain_path(value: str) -> str:
    return value


def _resolve_file(value, key, resolve) -> str:
    resolved = str(resolve(str(value)))
    if not os.path.isfile(resolved):
        raise FabricError(f"fabric: '{key}' = {value!r}: file not found (searched relative to the scene)")
    return resolved


def _load_mask(props, key, resolve) -> np.ndarray:
    """A mask image (8-bit; inside where the grey value > 127; top row = highest pick) at its size."""
    from .weave import load_mask
    value = _string(props, key)
    path = _resolve_file(value, key, resolve)
    try:
        return load_mask(path)
    except (ValueError, OSError) as e:
        raise FabricError(f"fabric: '{key}' = {value!r}: {e}") from e


def parse_weave(value, key="weave", convention="point_paper", threshold=None, resolve=_plain_path) -> np.ndarray:
    """The weave matrix for the ``weave`` property: a named weave (``"satin(n=8)"``), inline matrix
    text (``"1 0; 0 1"``) or a file (.wif, .txt, image) found through ``resolve`` (the plugin passes
    Mitsuba's file resolver: relative to the scene file). See the weave module for names and formats.
    Images are read with ``convention`` (``point_paper``: black = warp over; ``virtual_loom``: white =
    warp over) and ``threshold`` (None: pure black/white only)."""
    from .weave import resolve_weave
    text = str(value).strip()
    if os.path.splitext(text)[1] and "\n" not in text and ";" not in text:
        text = _resolve_file(text, key, resolve)
    try:
        return resolve_weave(text, convention=convention, threshold=threshold)
    except (ValueError, OSError) as e:
        raise FabricError(f"fabric: '{key}' = {value!r}: {e}") from e


def parse_fabric(props: Mapping[str, Any], resolve: Callable[[str], str] = _plain_path,
                 is_bsdf: Callable[[Any], bool] = lambda obj: True
                 ) -> tuple[FabricDescription, dict, dict, np.ndarray]:
    """Parameters (a mapping with dotted keys; ``to_world`` a 4x4 matrix) -> (description, fibre
    BSDFs by type name, cover BSDFs by type name, to_world as a 4x4 float64 matrix).

    ``resolve`` maps a file name in the scene to a path; ``is_bsdf`` tells a nested BSDF object."""
    keys = list(props.keys())
    by_prefix: dict[str, dict[str, str]] = {}
    for k in keys:
        if "." in k:
            prefix, name = k.split(".", 1)
            by_prefix.setdefault(prefix, {})[name] = k
        elif k not in FABRIC_KEYS:
            if k.startswith("_arg_"):
                raise FabricError("fabric: nested objects need a name, e.g. <bsdf type=\"diffuse\" "
                                  "name=\"silk.bsdf\"/> (yarn type 'silk')")
            raise FabricError(f"fabric: unknown parameter '{k}'; allowed: {', '.join(sorted(FABRIC_KEYS))}, "
                              "warp.*/weft.* (" + ", ".join(sorted(LAYER_KEYS)) + "), zones.* ("
                              + ", ".join(sorted(ZONE_LAYER_KEYS)) + "), binding.* (" + ", ".join(sorted(BINDING_KEYS))
                              + "), clip.{normal, point} and <yarn>.* ("
                              + ", ".join(sorted(YARN_KEYS)) + "; zones also mask)")

    # ---- layers ---------------------------------------------------------------------------
    layers = {}
    for lname in ("warp", "weft"):
        lk = by_prefix.get(lname, {})
        for k in lk:
            if k not in LAYER_KEYS:
                raise FabricError(f"fabric: unknown parameter '{lname}.{k}'; allowed {lname}.{{"
                                  + ", ".join(sorted(LAYER_KEYS)) + "}")
        if "count" not in lk:
            raise FabricError(f"fabric: '{lname}.count' is required (number of {lname} yarns, >= 1)")
        count = _num(props, f"{lname}.count", int, 1, MAX_YARNS_PER_LAYER)
        if ("spacing" in lk) == ("density" in lk):
            raise FabricError(f"fabric: give exactly one of '{lname}.spacing' (mm) or '{lname}.density' (yarns/cm)")
        if "spacing" in lk:
            spacing = _num(props, f"{lname}.spacing", float, 0.0, None, lo_open=True)
        else:
            spacing = 10.0 / _num(props, f"{lname}.density", float, 0.0, None, lo_open=True)
        seq = _sequence(props, f"{lname}.yarns") if "yarns" in lk else None
        visible = _bool(props, f"{lname}.visible") if "visible" in lk else True
        extra = {
            "crimp": _num(props, f"{lname}.crimp", float, 0.0, None) if "crimp" in lk else None,
            "compression": (_num(props, f"{lname}.compression", float, 0.0, 1.0, hi_open=True) if "compression" in lk
                            else (_num(props, "compression", float, 0.0, 1.0, hi_open=True)
                                  if "compression" in keys else 0.0)),
            "z_offset": _num(props, f"{lname}.z_offset", float) if "z_offset" in lk else 0.0,
        }
        layers[lname] = (count, spacing, seq, visible, extra)

    # ---- zones (pictorial supplementary wefts) ---------------------------------------------
    zone_names = _sequence(props, "zones") if "zones" in keys else []
    if len(set(zone_names)) != len(zone_names):
        raise FabricError(f"fabric: 'zones' = {props['zones']!r} names a zone twice")
    zk = by_prefix.get("zones", {})
    for k in zk:
        if k not in ZONE_LAYER_KEYS:
            raise FabricError(f"fabric: unknown parameter 'zones.{k}'; allowed zones.{{"
                              + ", ".join(sorted(ZONE_LAYER_KEYS)) + "}")
    if zk and not zone_names:
        raise FabricError(f"fabric: 'zones.{next(iter(zk))}' given but no 'zones' (the list of pictorial zones)")

    # ---- binding warp (lampas) ----------------------------------------------------------------
    bk = by_prefix.get("binding", {})
    for k in bk:
        if k not in BINDING_KEYS:
            raise FabricError(f"fabric: unknown parameter 'binding.{k}'; allowed binding.{{"
                              + ", ".join(sorted(BINDING_KEYS)) + "}")
    if bk and "yarns" not in bk:
        raise FabricError("fabric: 'binding.yarns' is required with a binding warp: the repeating sequence of its "
                          "yarn types, e.g. \"binder\"")
    binding_seq = _sequence(props, "binding.yarns") if bk else []

    # ---- yarn types -------------------------------------------------------------------------
    used = []
    for lname in ("warp", "weft"):
        for n in layers[lname][2] or []:
            if n not in used:
                used.append(n)
    for n in binding_seq:
        if n not in used:
            used.append(n)
    for n in zone_names:
        if n not in used:
            used.append(n)
    declared = [p for p in by_prefix if p not in RESERVED_NAMES]
    for p in declared:
        if p not in used:
            raise FabricError(f"fabric: parameters '{p}.*' describe yarn type '{p}', which neither "
                              f"'warp.yarns', 'weft.yarns', 'binding.yarns' nor 'zones' uses (they use: {', '.join(used) or 'none'})")
    for lname in ("warp", "weft"):
        if layers[lname][2] is None:
            raise FabricError(f"fabric: '{lname}.yarns' is required: the repeating sequence of yarn "
                              "types, e.g. \"silk\" or \"silk silk gilt\"")

    types, fibre_bsdfs, cover_bsdfs = [], {}, {}
    for ti, name in enumerate(used):
        yk = dict(by_prefix.get(name, {}))
        allowed = YARN_KEYS | (ZONE_TYPE_KEYS if name in zone_names else set())
        for k in yk:
            if k not in allowed:
                hint = " ('mask' only for yarn types named in 'zones')" if k in ZONE_TYPE_KEYS else ""
                raise FabricError(f"fabric: unknown parameter '{name}.{k}'; allowed {name}.{{"
                                  + ", ".join(sorted(allowed)) + "}" + hint)
        for k in ZONE_TYPE_KEYS:
            yk.pop(k, None)
        q = lambda k: f"{name}.{k}"
        if "radius" in yk and ("radius_width" in yk or "radius_height" in yk):
            raise FabricError(f"fabric: give '{q('radius')}' or '{q('radius_width')}'/'{q('radius_height')}', not both")
        if "radius" in yk:
            r1 = r2 = _num(props, q("radius"), float, 0.0, None, lo_open=True)
        elif "radius_width" in yk:
            r1 = _num(props, q("radius_width"), float, 0.0, None, lo_open=True)
            r2 = _num(props, q("radius_height"), float, 0.0, None, lo_open=True) if "radius_height" in yk else r1
        else:
            raise FabricError(f"fabric: yarn type '{name}' needs '{q('radius')}' (mm, > 0) or "
                              f"'{q('radius_width')}' (R1, mm) [+ '{q('radius_height')}' (R2, mm)]")
        g = lambda k, *a, **kw: _num(props, q(k), *a, **kw) if k in yk else None
        plies = g("plies", int, 1, 64) or 1
        fibres = g("fibres", int, 1, 1024) or 1
        ply_twist = g("ply_twist", float, -1e4, 1e4) or 0.0
        if plies == 1 and ply_twist != 0.0:
            raise FabricError(f"fabric: '{q('ply_twist')}' = {ply_twist} has no effect with '{q('plies')}' = 1; "
                              f"set plies >= 2 or use '{q('fibre_twist')}'")
        ply_radius = g("ply_radius", float, 0.0, r1, lo_open=True) or 0.0
        if ply_radius and plies == 1:
            raise FabricError(f"fabric: '{q('ply_radius')}' needs '{q('plies')}' >= 2")
        yarn = YarnType(
            name=name, radius_width=r1, radius_height=r2, plies=plies, ply_twist=ply_twist,
            ply_radius=ply_radius, fibres=fibres,
            fibre_twist=g("fibre_twist", float, -1e4, 1e4) or 0.0,
            cover_bandwidth=g("cover_bandwidth", float, 0.0, 1.0) or 0.0,
            cover_twist=g("cover_twist", float, -1e4, 1e4) or 0.0,
            bsdf=ti, cover_bsdf=ti)
        fr = g("fibre_radius", float, 0.0, yarn.ply_r, lo_open=True)
        if fr:
            yarn = YarnType(**(yarn.to_dict() | {"fibre_radius": fr}))
        if "cover_thickness" in yk:
            ct = _num(props, q("cover_thickness"), float, 0.0, r1, lo_open=True)
            if not yarn.has_cover:
                raise FabricError(f"fabric: '{q('cover_thickness')}' needs '{q('cover_bandwidth')}' > 0")
            yarn = YarnType(**(yarn.to_dict() | {"cover_thickness": ct}))
        types.append(yarn)
        for slot, store in (("bsdf", fibre_bsdfs), ("cover_bsdf", cover_bsdfs)):
            if slot in yk:
                obj = props[q(slot)]
                if not is_bsdf(obj):
                    raise FabricError(f"fabric: '{q(slot)}' must be a nested <bsdf name=\"{q(slot)}\">")
                store[name] = obj
        if "cover_bsdf" in yk and not yarn.has_cover:
            raise FabricError(f"fabric: '{q('cover_bsdf')}' given but yarn type '{name}' has no cover "
                              f"('{q('cover_bandwidth')}' = 0)")

    index = {n: i for i, n in enumerate(used)}
    built = {}
    for lname in ("warp", "weft"):
        count, spacing, seq, visible, extra = layers[lname]
        widest = max(types[index[n]].half_width for n in seq)
        if widest >= spacing:
            raise FabricError(f"fabric: yarns of the {lname} are {2 * widest:.4g} mm wide (2 x radius_width "
                              f"incl. cover), which is not less than twice '{lname}.spacing' = {spacing:.4g} mm; "
                              f"yarns may overlap their neighbours at most up to the next yarn's centre")
        built[lname] = (count, spacing, tuple(index[n] for n in seq), visible, extra)
    if zone_names:
        widest = max(types[index[n]].half_width for n in zone_names)
        if widest >= layers["weft"][1]:
            raise FabricError(f"fabric: the supplementary wefts of 'zones' are {2 * widest:.4g} mm wide, which is "
                              f"not less than twice 'weft.spacing' = {layers['weft'][1]:.4g} mm (they lie on the picks)")

    gap = _num(props, "gap", float, 0.0, None) if "gap" in keys else 0.0
    convention = _choice(props, "weave_convention", ("point_paper", "virtual_loom")) \
        if "weave_convention" in keys else "point_paper"
    threshold = _num(props, "weave_threshold", int, 0, 254) if "weave_threshold" in keys else None
    weave_args = {"convention": convention, "threshold": threshold, "resolve": resolve}
    weave = parse_weave(props["weave"], **weave_args) if "weave" in keys else parse_weave("plain")
    warp_h = max(types[i].half_height for i in built["warp"][2])
    weft_h = max(types[i].half_height for i in built["weft"][2])
    crimp = _num(props, "crimp", float, 0.0, None) if "crimp" in keys else 0.5 * (warp_h + weft_h)

    def make_layer(lname, offset):
        count, spacing, seq, visible, extra = built[lname]
        return Layer(count, spacing, seq, offset, visible, extra["crimp"], extra["compression"], extra["z_offset"])

    pattern = _parse_technique(props, keys, zone_names, index, (built["weft"][0], built["warp"][0]),
                               weave_args)
    binding = _parse_binding(props, bk, pattern, [types[index[n]] for n in binding_seq],
                             tuple(index[n] for n in binding_seq), built["warp"], types, weave_args)
    desc = FabricDescription(
        yarn_types=tuple(types), warp=make_layer("warp", 0.5 * gap), weft=make_layer("weft", -0.5 * gap),
        weave=weave, crimp=crimp, pattern=pattern, clip=parse_clip(props, keys), binding=binding)
    if binding is not None and desc.binding_index_offset + binding.count(desc.warp.count) > MAX_YARN_INDEX:
        raise FabricError(f"fabric: {desc.binding_index_offset + binding.count(desc.warp.count)} yarn indices with the "
                          f"binding warp; at most {MAX_YARN_INDEX} (float32 yarn_index AOV)")
    to_world = np.eye(4)
    if "to_world" in keys:
        to_world = np.array(props["to_world"], dtype=np.float64)
        if to_world.shape != (4, 4) or not np.isfinite(to_world).all() \
                or abs(np.linalg.det(to_world[:3, :3])) < MIN_TRANSFORM_DETERMINANT:
            raise FabricError("fabric: 'to_world' must be an invertible, finite transform")
    return desc, fibre_bsdfs, cover_bsdfs, to_world


def _parse_binding(props, bk, pattern, btypes, seq, warp, types, weave_args):
    """binding.* -> BindingWarp or None; present exactly when the zones are bound by a binding warp
    (``zones.binding = binding_warp``, the lampas default)."""
    wants = pattern is not None and pattern.zones and pattern.options.get("binding") == "binding_warp"
    if not bk:
        if wants:
            raise FabricError("fabric: zones.binding = binding_warp (the lampas default) needs a binding warp: "
                              "'binding.yarns' (its yarn types) [+ binding.ratio, binding.offset, binding.weave]")
        return None
    if not wants:
        raise FabricError("fabric: 'binding.*' (a binding warp) needs 'zones' bound by it: technique = lampas, or "
                          "zones.binding = binding_warp")
    if pattern.options.get("pick_position") != "between":
        raise FabricError("fabric: a binding warp needs the pattern wefts on their own picks: zones.pick_position = "
                          "\"between\" (the lampas default); got \"shared\"")
    ratio = _num(props, "binding.ratio", int, 2, 64) if "ratio" in bk else 4
    offset = _num(props, "binding.offset", int, 0, ratio - 1) if "offset" in bk else 0
    B = parse_weave(props["binding.weave"], key="binding.weave", **weave_args) if "weave" in bk \
        else parse_weave("tabby")
    visible = _bool(props, "binding.visible") if "visible" in bk else True
    z_offset = _num(props, "binding.z_offset", float) if "z_offset" in bk else 0.0
    count, spacing, wseq = warp[0], warp[1], warp[2]
    b = BindingWarp(ratio, offset, seq, B, visible, z_offset)
    if b.count(count) < 1:
        raise FabricError(f"fabric: 'binding.offset' = {offset} leaves no binding end between the {count} main ends "
                          f"(warp.count); allowed [0, {max(count - 2, 0)}]")
    hw_main = max(types[i].half_width for i in wseq)
    hw_bind = max(t.half_width for t in btypes)
    if hw_main + hw_bind > 0.5 * spacing:
        raise FabricError(f"fabric: binding ends ({2 * hw_bind:.4g} mm wide) do not fit between the main ends: main "
                          f"half-width + binding half-width = {hw_main + hw_bind:.4g} mm; allowed [0, "
                          f"{0.5 * spacing:.4g}] (warp.spacing / 2)")
    return b


def _parse_technique(props, keys, zone_names, index, fabric_shape, weave_args):
    """technique / background / figure_weave / mask_fit / zones.* / <zone>.mask -> FabricPattern or None."""
    resolve = weave_args["resolve"]
    technique = _choice(props, "technique", tuple(TECHNIQUES), TECHNIQUE_ALIASES) if "technique" in keys else "none"
    need_bg, need_zones, _ = TECHNIQUES[technique]
    has_bg = "background" in keys
    if need_bg == "forbidden" and has_bg:
        raise FabricError(f"fabric: 'background' (a damask background mask) needs technique = damask, espolin, "
                          f"lampas, damasse_metallic or freestyle; technique = {technique}")
    if need_bg == "required" and not has_bg:
        raise FabricError(f"fabric: technique = {technique} needs 'background' (mask image: base weave inside, "
                          "its inverse outside)")
    if need_zones == "forbidden" and zone_names:
        raise FabricError(f"fabric: 'zones' (pictorial supplementary wefts) needs technique = espolin, lampas, "
                          f"damasse_metallic or freestyle; technique = {technique}")
    if need_zones == "required" and not zone_names:
        raise FabricError(f"fabric: technique = {technique} needs 'zones' (names of the pictorial zones, each "
                          "a yarn type with a '<zone>.mask')")
    if "figure_weave" in keys and not has_bg:
        raise FabricError("fabric: 'figure_weave' needs a 'background' mask (it is the weave outside it)")
    if technique == "none":
        for k in ("mask_fit",):
            if k in keys:
                raise FabricError(f"fabric: '{k}' needs masks (technique with 'background' or 'zones')")
        return None
    fit = _choice(props, "mask_fit", ("exact", "nearest", "tile")) if "mask_fit" in keys else "exact"
    masks = {}
    if has_bg:
        masks[f"'background' = {props['background']!r}"] = _load_mask(props, "background", resolve)
    zone_keys = {}
    for z in zone_names:
        key = f"{z}.mask"
        if key in keys:
            label = f"'{key}' = {props[key]!r}"
            masks[label] = _load_mask(props, key, resolve)
            zone_keys[z] = label
        elif technique != "damasse_metallic":
            raise FabricError(f"fabric: zone '{z}' needs '{key}' (mask image of the zone)")
    fitted = fit_masks(masks, fabric_shape, fit)
    options = {}
    for name, (_, kind, lo) in ZONE_OPTIONS.items():
        key = f"zones.{name}"
        if key not in keys:
            continue
        if isinstance(kind, tuple):
            options[name] = _choice(props, key, kind)
        elif kind is int:
            options[name] = _num(props, key, int, lo)
        else:
            options[name] = _bool(props, key)
    visible = _bool(props, "zones.visible") if "zones.visible" in keys else True
    z_offset = _num(props, "zones.z_offset", float) if "zones.z_offset" in keys else 0.0
    figure = parse_weave(props["figure_weave"], key="figure_weave", **weave_args) if "figure_weave" in keys else None
    bg = fitted.get(f"'background' = {props['background']!r}") if has_bg else None
    zones = [(Zone(z, index[z], str(props.get(f"{z}.mask", ""))), fitted.get(zone_keys[z]) if z in zone_keys else None)
             for z in zone_names]
    pattern = build_pattern(fabric_shape, technique=technique, fit=fit, background=bg, figure=figure, zones=zones,
                            options=options, visible=visible, z_offset=z_offset)
    if pattern is not None:
        n_picks, n_ends = fabric_shape
        top = n_ends + n_picks * (1 + len(pattern.zones))
        if top > MAX_YARN_INDEX:
            raise FabricError(f"fabric: {n_ends} ends + {n_picks} picks x (1 + {len(pattern.zones)} zones) = {top} "
                              f"yarn indices; at most {MAX_YARN_INDEX} (float32 yarn_index AOV)")
    return pattern
