"""Stability suite (``mitsuba-fabric stability``): stiff and extreme inputs.

Every case (:data:`CASES`) is a small scene built here, rendered and traced with pixel-centre
rays, and checked four ways:

1. **finite** -- a direct-lighting render (``max_depth`` 3: camera hit, shadow rays, one bounce)
   and the pixel-centre AOVs contain no NaN/Inf.
2. **missed hits** -- the default tracer against a *conservative* one (``relaxation`` 0.25,
   ``max_steps`` 65536, no pixel footprint, ``hit_threshold`` 1e-5), which stops on the first true
   surface crossing. Because every field is a lower bound, a correct tracer with a larger hit
   threshold must stop at or before that crossing: a pixel the conservative tracer finds a yarn in
   but the default tracer misses, or where the default tracer stops more than half the finest
   feature *beyond* it (it stepped through a fibre), is a missed hit. Pixels where only the default
   tracer reports a hit are counted as ``footprint_only`` (rays that pass within the pixel-footprint
   hit threshold of a silhouette: cone tracing, not an error) and those that spent the whole step
   budget as ``budget_spent``.
3. **translation invariance** -- the case's yarns in an 8192 x 5346-yarn fabric; the same view of
   a patch at the fabric centre and of the patch at the far corner that is a whole number of weave
   and yarn-sequence repeats away must give the same AOVs (coverage, component, depth, normal; the
   yarn index offset by the shift). Float32 coordinates near the corner are ~2000 mm, so positions
   carry an error of about one ulp (2.4e-4 mm); the tolerances say how much of that is allowed.
4. **S/Z mirror** -- the case's yarn alone (one warp end, no crimp): the image of the yarn with every
   twist negated, seen by the camera mirrored through the cloth plane (z -> -z, a symmetry of the
   ply/fibre rings for any count), must be the horizontally flipped image of the original
   (normals mirrored).

Scales: ``scale_tiny`` and ``scale_huge`` put the fabric under ``to_world`` = scale 1e-3 / 1e3 (the
camera scaled with it) and also compare with the unscaled image (depth / scale).
"""
from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from ...model.errors import FabricError
from ...model.settings import SETTINGS

BIG = (8192, 5346)
#: The conservative reference tracer: quarter steps, a huge budget, no pixel footprint and a tiny
#: hit threshold, so it stops (practically) on the true first surface crossing.
CONSERVATIVE_TRACER = {"relaxation": 0.25, "max_steps": 65536, "footprint": 0.0, "hit_threshold": 1e-5}
#: The invariance checks compare *geometry*: default steps and budget, but no pixel footprint and a
#: tiny hit threshold. (With the default footprint the hit band is up to half a pixel thick; which
#: step of a ray that grazes a silhouette lands in it is chaotic under float rounding, so those
#: pixels differ between any two nearly equal ray sets; the report gives those numbers too.)
TIGHT_TRACER = {"footprint": 0.0, "hit_threshold": 1e-5}

BASE_YARN = {"radius_width": 0.2, "radius_height": 0.12, "plies": 2, "ply_twist": 1.0,
             "fibres": 9, "fibre_twist": -2.0}

# Tolerances (see the module docstring); fractions are of the covered pixels.
TOL = {
    "missed_max": 0,                    # missed hits allowed (pixels)
    "translation_iou_min": 0.99,
    "translation_component_min": 0.99,
    "translation_depth_rel_p99_max": 1e-3,
    "translation_normal_p95_deg_max": 5.0,
    "mirror_iou_min": 0.999,
    "mirror_depth_rel_p99_max": 1e-4,
    "mirror_normal_p99_deg_max": 2.0,
    "scale_iou_min": 0.995,
    "scale_depth_rel_p99_max": 1e-3,
}


@dataclass
class View:
    """Camera relative to a patch centre p (fabric frame, mm): origin p + eye, target p + look."""
    eye: tuple
    look: tuple = (0.0, 0.0, 0.0)
    up: tuple = (0.0, 0.0, 1.0)
    fov: float = 30.0
    margin: int = 8            # yarns between the far-corner patch and the fabric edge


@dataclass
class Case:
    name: str
    description: str
    yarn: dict
    view: View
    spacing: float = 0.5
    counts: tuple = (5, 5)             # the small fabric of the finite / missed-hit checks
    weave: str = "plain"
    scale: float = 1.0
    main: str = "small"                # "small": the small fabric; "big_centre": centre of BIG;
                                       # "big_corner": the corner of BIG itself
    res: tuple = (48, 36)
    slow: bool = False
    extra: dict = field(default_factory=dict)


def _yarn(**kw):
    y = dict(BASE_YARN)
    y.update(kw)
    return {k: v for k, v in y.items() if v is not None}


CLOSE = View(eye=(0.6, -1.4, 1.6), look=(0.0, 0.0, 0.0), fov=30)
CASES = [
    Case("twist_radius_10", "ply twist x R1 = 10 (40 turns/mm, R1 0.25 mm, 3 plies) and fibre twist x "
         "ply radius ~ 7: helix angles above 85 degrees, twist Lipschitz factors ~ 60",
         _yarn(radius_width=0.25, radius_height=0.25, plies=3, ply_twist=40.0, fibres=6,
               fibre_twist=-60.0), CLOSE, spacing=0.6),
    Case("fibres_1", "one fibre per ply (solid plies), 3 plies", _yarn(plies=3, fibres=1, fibre_twist=None), CLOSE),
    Case("fibres_64", "64 fibres per ply (fibre radius 4.7 um), fibre-scale view",
         _yarn(plies=2, fibres=64, fibre_twist=-3.0),
         View(eye=(0.05, -0.25, 0.35), look=(0.0, 0.0, 0.08), fov=25)),
    Case("flat_ribbon", "R2 / R1 = 0.1 (R1 0.3 mm, R2 0.03 mm): compression factor 10",
         _yarn(radius_width=0.3, radius_height=0.03, plies=2, ply_twist=0.5, fibres=7, fibre_twist=-1.0),
         CLOSE, spacing=0.7),
    Case("cover_bandwidth_0", "metallic cover with bandwidth 0 (must equal no cover)",
         _yarn(plies=1, ply_twist=None, fibres=7, fibre_twist=1.0, cover_bandwidth=0.0, cover_twist=2.0),
         CLOSE),
    Case("cover_bandwidth_1", "metallic cover with bandwidth 1 (a closed tube hiding the core)",
         _yarn(plies=1, ply_twist=None, fibres=7, fibre_twist=1.0, cover_bandwidth=1.0, cover_twist=2.0,
               cover_thickness=0.02), CLOSE),
    Case("grazing_89", "89 degree grazing view over a large fabric (rays 1 degree above the cloth)",
         _yarn(), View(eye=(4.0, 4.0, 0.8), look=(4.0 - 0.7071 * 45.8, 4.0 - 0.7071 * 45.8, 0.0), fov=20,
                       margin=12),
         main="big_centre"),
    Case("far_corner", "the far corner of an 8192 x 5346 fabric (x ~ 2048 mm, y ~ 1337 mm)",
         _yarn(), View(eye=(1.5, -2.5, 3.0), look=(0.0, 0.0, 0.0), fov=30), main="big_corner"),
    Case("fibre_closeup", "fibre-scale close-up: field of view 0.15 mm, 9-fibre plies (fibre radius 19 um)",
         _yarn(), View(eye=(0.03, -0.15, 0.3), look=(0.0, 0.0, 0.1), fov=25)),
    Case("scale_tiny", "whole scene under to_world scale 1e-3 (fabric in micrometres)", _yarn(), CLOSE,
         scale=1e-3),
    Case("scale_huge", "whole scene under to_world scale 1e3", _yarn(), CLOSE, scale=1e3),
]
CASES_BY_NAME = {c.name: c for c in CASES}


# --------------------------------------------------------------------------------------------
# Scene construction
# --------------------------------------------------------------------------------------------
def _prop(name, value):
    if isinstance(value, bool):
        return f'<boolean name="{name}" value="{str(value).lower()}"/>'
    if isinstance(value, int):
        return f'<integer name="{name}" value="{value}"/>'
    if isinstance(value, float):
        return f'<float name="{name}" value="{value!r}"/>'
    return f'<string name="{name}" value="{value}"/>'


def fabric_xml(case: Case, counts, yarn: dict | None = None, weft_visible=True, crimp=None, fid="fab") -> str:
    y = dict(case.yarn if yarn is None else yarn)
    lines = [_prop("warp.count", int(counts[0])), _prop("warp.spacing", float(case.spacing)),
             _prop("warp.yarns", "y"), _prop("weft.count", int(counts[1])),
             _prop("weft.spacing", float(case.spacing)), _prop("weft.yarns", "y"),
             _prop("weave", case.weave)]
    if not weft_visible:
        lines.append(_prop("weft.visible", False))
    if crimp is not None:
        lines.append(_prop("crimp", float(crimp)))
    for k, v in y.items():
        lines.append(_prop(f"y.{k}", float(v) if isinstance(v, float) else v))
    lines.append('<bsdf type="diffuse" name="y.bsdf"><rgb name="reflectance" value="0.6, 0.3, 0.2"/></bsdf>')
    if y.get("cover_bandwidth", 0.0) > 0.0:
        lines.append('<bsdf type="roughconductor" name="y.cover_bsdf"><string name="material" value="Au"/>'
                     '<float name="alpha" value="0.15"/></bsdf>')
    if case.scale != 1.0:
        lines.append(f'<transform name="to_world"><scale value="{case.scale!r}"/></transform>')
    body = "\n    ".join(lines)
    return f'<shape type="fabric" id="{fid}">\n    {body}\n</shape>'


def _fmt(v):
    return ", ".join(repr(float(x)) for x in v)


def scene_xml(case: Case, fabric: str, cameras: list[tuple], max_depth=3, tracer=None, spp=4) -> str:
    s = case.scale
    sensors = []
    for origin, target, up, fov in cameras:
        sensors.append(f'''<sensor type="perspective">
  <float name="fov" value="{fov!r}"/>
  <float name="near_clip" value="{1e-4 * s!r}"/>
  <float name="far_clip" value="{1e5 * s!r}"/>
  <transform name="to_world"><lookat origin="{_fmt(np.multiply(origin, s))}" target="{_fmt(np.multiply(target, s))}" up="{_fmt(up)}"/></transform>
  <sampler type="independent"><integer name="sample_count" value="{spp}"/></sampler>
  <film type="hdrfilm"><integer name="width" value="{case.res[0]}"/><integer name="height" value="{case.res[1]}"/>
    <rfilter type="box"/></film>
</sensor>''')
    tr = "".join(_prop(k, v) for k, v in (tracer or {}).items())
    light = [float(v) * s for v in (3.0, -2.0, 6.0)]
    return f'''<scene version="3.0.0">
<integrator type="fabric_path"><integer name="max_depth" value="{max_depth}"/>{tr}</integrator>
{"".join(sensors)}
<emitter type="constant"><rgb name="radiance" value="0.3"/></emitter>
<emitter type="point"><point name="position" x="{light[0]!r}" y="{light[1]!r}" z="{light[2]!r}"/>
  <rgb name="intensity" value="{40.0 * s * s!r}"/></emitter>
{fabric}
</scene>'''


def load(xml: str):
    from ..render import load_scene_string
    return load_scene_string(xml, source="stability case")


def trace_aovs(scene, sensor_index=0, **tracer):
    """Pixel-centre AOVs (depth, normal, yarn_index, component, sdf_steps) through sensor
    ``sensor_index``, with tracer settings from the integrator changed by ``tracer``; depth and
    normal are those of yarn hits only (0 elsewhere)."""
    from ..render import pixel_centre_aovs
    aovs = {k: np.asarray(v, np.float64) for k, v in pixel_centre_aovs(scene, sensor_index, **tracer).items()}
    off = aovs["yarn_index"] < 0
    aovs["depth"][off] = 0.0
    aovs["normal"][off] = 0.0
    return aovs


def render_rgb(scene, spp=4, seed=3, sensor_index=0):
    import mitsuba as mi
    return np.asarray(mi.render(scene, spp=spp, seed=seed, sensor=sensor_index), dtype=np.float64)[..., :3]


# --------------------------------------------------------------------------------------------
# Comparisons
# --------------------------------------------------------------------------------------------
def _angle_deg(a, b):
    na = np.linalg.norm(a, axis=-1)
    nb = np.linalg.norm(b, axis=-1)
    cos = np.sum(a * b, -1) / np.maximum(na * nb, 1e-30)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def _pct(x, q):
    return float(np.percentile(x, q)) if x.size else 0.0


def compare_aovs(a: dict, b: dict, *, index_offsets=None) -> dict:
    """Agreement of two AOV sets of the same view (b possibly translated / mirrored back)."""
    ca, cb = a["component"] > 0, b["component"] > 0
    union = (ca | cb).sum()
    both = ca & cb
    iou = float(both.sum() / union) if union else 1.0
    comp = float((a["component"][both] == b["component"][both]).mean()) if both.any() else 1.0
    da, db = a["depth"][both], b["depth"][both]
    drel = np.abs(da - db) / np.maximum(np.abs(da), 1e-30)
    ang = _angle_deg(a["normal"][both], b["normal"][both])
    out = {"iou": iou, "component_agreement": comp, "depth_rel_p99": _pct(drel, 99),
           "depth_rel_max": float(drel.max()) if drel.size else 0.0,
           "normal_deg_p95": _pct(ang, 95), "normal_deg_p99": _pct(ang, 99), "covered_px": int(both.sum())}
    if index_offsets is not None:
        diff = b["yarn_index"][both] - a["yarn_index"][both]
        out["yarn_index_consistent"] = float(np.isin(diff, list(index_offsets)).mean()) if diff.size else 1.0
    return out


def missed_hits(default: dict, conservative: dict, feature_world: float,
                max_steps: int = SETTINGS["max_steps"].default) -> dict:
    cd, cc = default["component"] > 0, conservative["component"] > 0
    missed_px = cc & ~cd
    both = cd & cc
    farther = both & (default["depth"] - conservative["depth"] > 0.5 * feature_world)
    spurious = cd & ~cc
    return {"covered_px": int(cc.sum()), "missed": int(missed_px.sum()), "stepped_through": int(farther.sum()),
            "footprint_only": int(spurious.sum()), "budget_spent": int((default["sdf_steps"] >= max_steps).sum()),
            "depth_before_true_p50": _pct((conservative["depth"] - default["depth"])[both], 50) if both.any() else 0.0,
            "default_steps_max": float(default["sdf_steps"].max()),
            "default_steps_mean": float(default["sdf_steps"].mean()),
            "conservative_steps_max": float(conservative["sdf_steps"].max())}


# --------------------------------------------------------------------------------------------
# The checks of one case
# --------------------------------------------------------------------------------------------
def _period(inst):
    desc = inst.desc
    W = np.asarray(desc.weave)
    p, e = W.shape
    lx = math.lcm(e, len(desc.warp.yarns))
    ly = math.lcm(p, len(desc.weft.yarns))
    return lx, ly


def _feature(inst):
    return float(inst.field().feature_size)


def _cam(view: View, centre):
    c = np.asarray(centre, float)
    return (tuple(c + view.eye), tuple(c + view.look), tuple(view.up), view.fov)


def _crossing_xy(j, i, counts, s):
    X, Y = counts[0] * s, counts[1] * s
    return (j + 0.5) * s - 0.5 * X, (i + 0.5) * s - 0.5 * Y


def check_finite_and_missed(case: Case, log=None) -> dict:
    if case.main == "small":
        counts, centre = case.counts, (0.0, 0.0, 0.0)
    elif case.main == "big_centre":
        counts = BIG
        centre = (*_crossing_xy(BIG[0] // 2, BIG[1] // 2, BIG, case.spacing), 0.0)
    else:  # the corner of BIG itself
        counts = BIG
        centre = (0.5 * BIG[0] * case.spacing, 0.5 * BIG[1] * case.spacing, 0.0)
    cam = _cam(case.view, centre)
    scene = load(scene_xml(case, fabric_xml(case, counts), [cam]))
    inst = _desc_from(scene)
    feature = _feature(inst) * case.scale
    t0 = time.perf_counter()
    rgb = render_rgb(scene)
    t_render = time.perf_counter() - t0
    d = trace_aovs(scene)
    t0 = time.perf_counter()
    c = trace_aovs(scene, **CONSERVATIVE_TRACER)
    t_cons = time.perf_counter() - t0
    nonfinite = int((~np.isfinite(rgb)).sum()) + sum(int((~np.isfinite(v)).sum()) for v in d.values())
    from ...plugins.integrator import tracer_settings
    m = missed_hits(d, c, feature, tracer_settings(scene).max_steps)
    ok = nonfinite == 0 and m["missed"] + m["stepped_through"] <= TOL["missed_max"]
    return {"passed": bool(ok), "nonfinite": nonfinite, "coverage": float((d["component"] > 0).mean()),
            "rgb_mean": float(rgb.mean()), "render_seconds": t_render, "conservative_seconds": t_cons,
            **m}


def _desc_from(scene):
    from ...tracing.registry import fabrics_in
    return fabrics_in(scene)[0]


def check_translation(case: Case) -> dict:
    """Centre patch vs the far-corner patch a whole number of repeats away, same relative view."""
    s = case.spacing
    probe = load(scene_xml(case, fabric_xml(case, BIG), [((0, -3, 3), (0, 0, 0), (0, 0, 1), 30)]))
    inst = _desc_from(probe)
    lx, ly = _period(inst)
    ja, ia = BIG[0] // 2, BIG[1] // 2
    m = case.view.margin
    jb = ja + ((BIG[0] - 1 - m - ja) // lx) * lx
    ib = ia + ((BIG[1] - 1 - m - ia) // ly) * ly
    pa = (*_crossing_xy(ja, ia, BIG, s), 0.0)
    pb = (*_crossing_xy(jb, ib, BIG, s), 0.0)
    scene = load(scene_xml(case, fabric_xml(case, BIG), [_cam(case.view, pa), _cam(case.view, pb)]))
    a = trace_aovs(scene, 0, **TIGHT_TRACER)
    b = trace_aovs(scene, 1, **TIGHT_TRACER)
    r = compare_aovs(a, b, index_offsets=(jb - ja, ib - ia))
    r["default_tracer"] = compare_aovs(trace_aovs(scene, 0), trace_aovs(scene, 1), index_offsets=(jb - ja, ib - ia))
    ok = (r["iou"] >= TOL["translation_iou_min"] and r["component_agreement"] >= TOL["translation_component_min"]
          and r["depth_rel_p99"] <= TOL["translation_depth_rel_p99_max"]
          and r["normal_deg_p95"] <= TOL["translation_normal_p95_deg_max"]
          and r.get("yarn_index_consistent", 1.0) >= TOL["translation_component_min"])
    far = max(abs(pb[0]), abs(pb[1])) * case.scale
    return {"passed": bool(ok), "shift_yarns": [jb - ja, ib - ia], "patch_b_mm": [pb[0], pb[1]],
            "ulp_at_patch_b": float(np.spacing(np.float32(far))), **r}


def _negate_twists(yarn: dict) -> dict:
    return {k: (-v if k in ("ply_twist", "fibre_twist", "cover_twist") else v) for k, v in yarn.items()}


def check_mirror(case: Case) -> dict:
    """S-twist yarn vs its z-mirror (Z-twist yarn seen by the mirrored camera), flipped back."""
    counts = (1, 1)
    c = Case(**{**case.__dict__, "spacing": max(case.spacing, 2.5 * case.yarn["radius_width"] + 0.1)})
    centre = (0.0, 0.0, 0.0)
    o, t, u, fov = _cam(case.view, centre)
    mo, mt, mu = (o[0], o[1], -o[2]), (t[0], t[1], -t[2]), (u[0], u[1], -u[2])
    # one warp end; weft.count x weft.spacing sets its length: long, so the view never reaches the cut ends
    fab_a = _set_prop(fabric_xml(c, counts, weft_visible=False, crimp=0.0), "weft.spacing", 12.0)
    fab_b = _set_prop(fabric_xml(c, counts, yarn=_negate_twists(c.yarn), weft_visible=False, crimp=0.0),
                      "weft.spacing", 12.0)
    sa = load(scene_xml(c, fab_a, [(o, t, u, fov)]))
    sb = load(scene_xml(c, fab_b, [(mo, mt, mu, fov)]))
    def flip(b):
        bf = {k: v[:, ::-1] for k, v in b.items()}
        bf["normal"] = bf["normal"] * np.array([1.0, 1.0, -1.0])
        return bf
    a = trace_aovs(sa, **TIGHT_TRACER)
    r = compare_aovs(a, flip(trace_aovs(sb, **TIGHT_TRACER)))
    r["default_tracer"] = compare_aovs(trace_aovs(sa), flip(trace_aovs(sb)))
    ok = (r["iou"] >= TOL["mirror_iou_min"] and r["depth_rel_p99"] <= TOL["mirror_depth_rel_p99_max"]
          and r["normal_deg_p99"] <= TOL["mirror_normal_p99_deg_max"])
    twisted = any(c.yarn.get(k, 0.0) for k in ("ply_twist", "fibre_twist", "cover_twist"))
    # the mirror must matter: without it (Z-twist seen by the same camera) the images differ
    sz = load(scene_xml(c, fab_b, [(o, t, u, fov)]))
    rz = compare_aovs(a, trace_aovs(sz, **TIGHT_TRACER))
    r["unmirrored_normal_deg_p95"] = rz["normal_deg_p95"]
    r["twisted"] = bool(twisted)
    return {"passed": bool(ok), **r}


def _set_prop(xml: str, name: str, value: float) -> str:
    import re
    return re.sub(rf'<float name="{re.escape(name)}" value="[^"]*"/>', f'<float name="{name}" value="{value!r}"/>', xml)


def check_scale(case: Case) -> dict:
    """The scaled scene against the unscaled one (depth / scale, same normals)."""
    unscaled = Case(**{**case.__dict__, "scale": 1.0})
    cam = _cam(case.view, (0.0, 0.0, 0.0))
    a = trace_aovs(load(scene_xml(unscaled, fabric_xml(unscaled, case.counts), [cam])), **TIGHT_TRACER)
    b = trace_aovs(load(scene_xml(case, fabric_xml(case, case.counts), [cam])), **TIGHT_TRACER)
    b = dict(b)
    b["depth"] = b["depth"] / case.scale
    r = compare_aovs(a, b)
    ok = r["iou"] >= TOL["scale_iou_min"] and r["depth_rel_p99"] <= TOL["scale_depth_rel_p99_max"]
    return {"passed": bool(ok), **r}


def run_case(case: Case, checks=("finite_missed", "translation", "mirror", "scale"), log=None) -> dict:
    out = {"case": case.name, "description": case.description}
    t0 = time.perf_counter()
    fns = {"finite_missed": check_finite_and_missed, "translation": check_translation,
           "mirror": check_mirror, "scale": check_scale}
    for name in checks:
        if name == "scale" and case.scale == 1.0:
            continue
        t = time.perf_counter()
        try:
            res = fns[name](case)
        except FabricError as e:
            res = {"passed": False, "error": str(e)}
        res["seconds"] = time.perf_counter() - t
        out[name] = res
        if log:
            log(f"  {case.name:18s} {name:13s} {'PASS' if res['passed'] else 'FAIL'}  {_brief(name, res)}")
    out["passed"] = all(out[k]["passed"] for k in checks if k in out)
    out["seconds"] = time.perf_counter() - t0
    return out


def _brief(name, r):
    if "error" in r:
        return r["error"]
    if name == "finite_missed":
        return (f"nonfinite {r['nonfinite']}, covered {r['covered_px']} px, missed {r['missed']}, stepped "
                f"through {r['stepped_through']}, footprint-only {r['footprint_only']}, budget spent {r['budget_spent']}, steps mean/max "
                f"{r['default_steps_mean']:.0f}/{r['default_steps_max']:.0f}")
    s = (f"IoU {r['iou']:.4f}, component {r['component_agreement']:.4f}, depth rel p99 {r['depth_rel_p99']:.2e}, "
         f"normal p95/p99 {r['normal_deg_p95']:.2f}/{r['normal_deg_p99']:.2f} deg")
    if "default_tracer" in r:
        d = r["default_tracer"]
        s += f" [default tracer: IoU {d['iou']:.4f}, normal p95 {d['normal_deg_p95']:.2f} deg]"
    if name == "translation":
        s += f", index {r.get('yarn_index_consistent', 1.0):.4f}, shift {r['shift_yarns']}, ulp {r['ulp_at_patch_b']:.1e} mm"
    if name == "mirror":
        s += f" (unmirrored: {r['unmirrored_normal_deg_p95']:.1f} deg)"
    return s


def run(cases=None, log=print, checks=None) -> dict:
    cases = cases or CASES
    rows = []
    for c in cases:
        rows.append(run_case(c, checks or ("finite_missed", "translation", "mirror", "scale"), log=log))
    return {"passed": all(r["passed"] for r in rows), "tolerances": TOL, "cases": rows}


def add_subparser(sub):
    p = sub.add_parser("stability", help="stability suite: stiff / extreme yarns, views and scales",
                       description="Run the stability cases (twist x radius 10, 1 and 64 fibres, R2/R1 0.1, "
                       "cover bandwidth 0 and 1, 89-degree views, the far corner of an 8192x5346 fabric, "
                       "fibre-scale close-ups, scales 1e-3 and 1e3): no NaN/Inf, no missed hits against a "
                       "conservative tracer, translation invariance, S-twist = mirrored Z-twist.")
    p.add_argument("--only", action="append", default=[], metavar="CASE[,CASE]")
    p.add_argument("--list", action="store_true")
    p.add_argument("--json", help="write the report here")
    p.add_argument("--variant")
    p.set_defaults(func=cmd_stability)


def cmd_stability(args) -> int:
    import mitsuba_fabric as mf
    if args.list:
        for c in CASES:
            print(f"{c.name:18s} {c.description}")
        return 0
    names = [n.strip() for item in args.only for n in item.split(",") if n.strip()]
    bad = [n for n in names if n not in CASES_BY_NAME]
    if bad:
        print(f"error: unknown case(s) {bad}; known: {', '.join(CASES_BY_NAME)}", file=sys.stderr)
        return 2
    mf.set_variant(args.variant or mf.default_variant())
    t0 = time.perf_counter()
    rep = run([CASES_BY_NAME[n] for n in names] if names else None)
    print(f"stability: {'PASS' if rep['passed'] else 'FAIL'} "
          f"({sum(r['passed'] for r in rep['cases'])}/{len(rep['cases'])} cases) in {time.perf_counter() - t0:.0f} s")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rep, f, indent=2, default=float)
    return 0 if rep["passed"] else 1
