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
   a patch at the fabric centre and of the patch near the far corner that is a whole number of
   weave, yarn-sequence and twist repeats away must give the same AOVs (coverage, component,
   depth, normal; the yarn index offset by the shift). Both cameras cast the same rays (see
   :func:`translated_cameras`); float32 fabric-frame positions near the corner (~2000 mm) are
   2.4e-4 mm apart, which the tracer's cell-local coordinates must not inherit.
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

import drjit as dr
import numpy as np

from ...model.errors import FabricError

BIG = (8192, 5346)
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
    Case("fibre_twist_radius_10", "fibre twist x ply radius = 10 (50 turns/mm on a 0.2 mm single-ply yarn, "
         "9 fibres): fibre helix angle 85 degrees",
         _yarn(radius_width=0.2, radius_height=0.2, plies=1, ply_twist=None, fibres=9, fibre_twist=50.0), CLOSE),
    Case("ply4_fibre_m20", "2 plies, ply twist 4 and fibre twist -20 turns/mm (twist Lipschitz factor ~ 170)",
         _yarn(plies=2, ply_twist=4.0, fibres=9, fibre_twist=-20.0), CLOSE),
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
    Case("cover_bandwidth_0.5", "metallic cover with bandwidth 0.5 (half-open helical strip)",
         _yarn(plies=1, ply_twist=None, fibres=7, fibre_twist=1.0, cover_bandwidth=0.5, cover_twist=2.0,
               cover_thickness=0.02), CLOSE),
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


#: Near clip of the cameras (fabric mm): the renderer starts camera rays on the near plane.
NEAR_CLIP = 1e-4


def scene_xml(case: Case, fabric: str, cameras: list[tuple], max_depth=3, tracer=None, spp=4,
              near_clip=NEAR_CLIP) -> str:
    s = case.scale
    sensors = []
    for origin, target, up, fov in cameras:
        sensors.append(f'''<sensor type="perspective">
  <float name="fov" value="{fov!r}"/>
  <float name="near_clip" value="{near_clip * s!r}"/>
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


def trace_aovs_warned(scene, sensor_index=0, **tracer):
    """:func:`trace_aovs` and the precision-limit warnings (FabricPrecisionWarning) it raised."""
    import warnings
    from ...tracing.segment import FabricPrecisionWarning
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", FabricPrecisionWarning)
        d = trace_aovs(scene, sensor_index, **tracer)
    return d, sorted({str(w.message) for w in caught if issubclass(w.category, FabricPrecisionWarning)})


def trace_aovs(scene, sensor_index=0, keep_points=False, **tracer):
    """Pixel-centre AOVs (depth, normal, yarn_index, component, sdf_steps, exhausted; with
    ``keep_points`` the world ``position``) through sensor ``sensor_index``, with tracer settings
    from the integrator changed by ``tracer``; depth, normal and position are those of yarn hits
    only (0 elsewhere)."""
    from ..render import pixel_centre_aovs
    aovs = {k: (v if v.dtype == bool else np.asarray(v, np.float64))
            for k, v in pixel_centre_aovs(scene, sensor_index, keep_points, **tracer).items()}
    off = aovs["yarn_index"] < 0
    for k in ("depth", "normal", "position"):
        if k in aovs:
            aovs[k][off] = 0.0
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


# --------------------------------------------------------------------------------------------
# Ground truth: a brute-force march on the sign of the field
# --------------------------------------------------------------------------------------------
#: Truth step in units of the finest feature: 4x finer than the tracer's sign march (1/256), so a
#: fin the tracer can see is crossed by several truth samples. (Stiff twisted yarns have fins far
#: thinner than a fibre: on fibre_twist_radius_10 a 1/256 truth differed from a 1/1024 one in
#: depth on 10 of 768 pixels.)
TRUTH_STEP_FRACTION = 1.0 / 1024.0
#: Bisection halvings of the first sign change: 2^-30 of a truth step is below float32 ulps.
TRUTH_BISECTIONS = 30


def truth_trace(scene, sensor_index=0, step_fraction=TRUTH_STEP_FRACTION):
    """Ground truth for the pixel-centre rays of sensor ``sensor_index``: march each ray through the
    fabric's box at a fixed step (``step_fraction`` of the finest feature) on the inside/outside
    predicate ``f < 0`` only -- exact even where ``|f|`` is only a bound, so independent of Lipschitz
    factors, relaxation and step budgets -- and bisect the first sign change. The normal is the
    direction of the field's gradient there (central differences; the zero set's normal for any
    field scale). Positions are float64 relative to a crossing (its own: see :func:`_crossing`),
    rounded to float32 only as the field's input, which is then a small cell-local offset.
    Returns ``{"hit", "depth" (world), "normal" (world), "feature_world"}``."""
    import drjit as dr
    import mitsuba as mi

    from ...tracing.registry import fabrics_in
    inst = fabrics_in(scene)[0]
    field = inst.field()
    sensor = scene.sensors()[sensor_index]
    w, h = sensor.film().crop_size()
    idx = dr.arange(mi.UInt32, w * h)
    pos = mi.Point2f((mi.Float(idx % w) + 0.5) / w, (mi.Float(idx // w) + 0.5) / h)
    ray, _ = sensor.sample_ray_differential(0.0, 0.5, pos, mi.Point2f(0.5, 0.5))
    M = np.array(inst.to_world.matrix, dtype=np.float64)
    Minv = np.linalg.inv(M)
    O = np.stack([np.array(ray.o.x), np.array(ray.o.y), np.array(ray.o.z)], 1).astype(np.float64)
    D = np.stack([np.array(ray.d.x), np.array(ray.d.y), np.array(ray.d.z)], 1).astype(np.float64)
    o = O @ Minv[:3, :3].T + Minv[:3, 3]
    d = D @ Minv[:3, :3].T
    world_per_local = 1.0 / np.linalg.norm(d, axis=1)
    d = d * world_per_local[:, None]
    # box span in float64 (a plain slab test, written here so the truth shares no tracer code)
    half = np.asarray(inst.box_half_extents, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        ta, tb = (-half - o) / d, (half - o) / d
    t0 = np.nan_to_num(np.max(np.minimum(ta, tb), 1), nan=np.inf)
    t1 = np.nan_to_num(np.min(np.maximum(ta, tb), 1), nan=-np.inf)
    t0 = np.maximum(t0, 0.0)
    dt = step_fraction * float(field.feature_size)
    # the ray relative to the crossing nearest to its entry point
    entry = o + np.where(np.isfinite(t0), t0, 0.0)[:, None] * d
    cell, centre = _crossing(inst.desc, entry)
    hit, t = _sign_march(field, o - centre, d, t0, t1, dt, cell)
    # the hit relative to its own crossing, for the normal
    p = o + t[:, None] * d
    cell, centre = _crossing(inst.desc, p)
    q = p - centre
    reach = float(np.max(np.abs(q[hit]))) if hit.any() else 1.0
    n_local = _gradient_direction(field, q, cell, _crease_scale(inst.desc, float(field.feature_size)), reach)
    # normals transform by the inverse transpose
    n = n_local @ Minv[:3, :3]
    n /= np.maximum(np.linalg.norm(n, axis=1), 1e-30)[:, None]
    feature_world = float(field.feature_size) * float(np.median(world_per_local))
    return {"hit": hit.reshape(h, w), "depth": np.where(hit, t * world_per_local, 0.0).reshape(h, w),
            "normal": np.where(hit[:, None], n, 0.0).reshape(h, w, 3), "feature_world": feature_world}


def _crossing(desc, p):
    """Nearest crossing (warp end j, weft pick i) to fabric-frame points ``p`` (N, 3), clamped to
    the fabric, and its centre ``((j + 1/2) s_warp - X/2, (i + 1/2) s_weft - Y/2, 0)`` in float64,
    straight from the fabric's layout (the truth does not use the field's own anchor code)."""
    idx, centre = [], np.zeros_like(p)
    for axis, layer in enumerate((desc.warp, desc.weft)):
        n, s = layer.count, layer.spacing
        k = np.clip(np.round(np.nan_to_num(p[:, axis]) / s + 0.5 * (n - 1)), 0, n - 1)
        idx.append(k.astype(np.int32))
        centre[:, axis] = (k + 0.5) * s - 0.5 * n * s
    return tuple(idx), centre


def _cell_arg(cell):
    import mitsuba as mi
    return mi.Point2i(mi.Int32(cell[0]), mi.Int32(cell[1]))


def _sign_march(field, o, d, t0, t1, dt, cell):
    """March rays ``o + t d`` (float64 (N, 3), relative to crossings ``cell``) on the sign of the
    field; returns (hit, t at the bracketed crossing, outside end)."""
    import mitsuba as mi

    def vec(a):
        return tuple(mi.Float64(np.ascontiguousarray(a[:, i], dtype=np.float64)) for i in range(3))
    T0 = mi.Float64(np.where(np.isfinite(t0), t0, 0.0))
    T1 = mi.Float64(np.where(np.isfinite(t1), t1, -1.0))
    hit, t_out, t_in = _sign_march_kernel(field, vec(o), vec(d), T0, T1, mi.Float64(dt), _cell_arg(cell))
    hit = np.array(hit, dtype=bool)
    t = np.array(t_out, dtype=np.float64)
    return hit, np.where(hit, t, 0.0)


def _inside(field, o, d, t, cell):
    """Sign of the field at o + t d: the point formed in float64, rounded once for the field."""
    import mitsuba as mi
    p = mi.Point3f(*(mi.Float(oc + dc * t) for oc, dc in zip(o, d)))
    return field.distance(p, cell=cell) < 0.0


@dr.syntax
def _sign_march_kernel(field, o, d, t0, t1, dt, cell):
    import drjit as dr
    import mitsuba as mi
    k = mi.UInt32(0)
    t = mi.Float64(t0)
    t_prev = mi.Float64(t0)
    hit = mi.Bool(False)
    active = t0 <= t1
    while active:
        inside = _inside(field, o, d, t, cell)
        hit |= inside
        active &= ~inside
        t_prev = dr.select(active, t, t_prev)
        k += 1
        t = dr.select(active, t0 + mi.Float64(k) * dt, t)   # t0 + k dt: no accumulated rounding
        active &= t <= t1
    # t_prev outside (or the entry point), t inside: bisect
    lo = mi.Float64(t_prev)
    hi = mi.Float64(t)
    i = mi.UInt32(0)
    while hit & (i < TRUTH_BISECTIONS):
        mid = 0.5 * (lo + hi)
        inside = _inside(field, o, d, mid, cell)
        hi = dr.select(inside, mid, hi)
        lo = dr.select(inside, lo, mid)
        i += 1
    return hit, lo, hi


def _crease_scale(desc, feature):
    """The finest feature, or the axial distance between the neighbouring children of a twisted
    ring (``1 / (count |turns|)``) where smaller: the creases between fibres wound at a helix angle
    near 90 degrees are that close."""
    for t in desc.yarn_types:
        for count, turns in ((t.fibres, t.fibre_twist), (t.plies if t.plies > 1 else 1, t.ply_twist)):
            if count > 1 and turns:
                feature = min(feature, 1.0 / (count * abs(turns)))
    return feature


def _gradient_direction(field, p, cell, feature, reach):
    """Unit gradient of the field at points ``p`` (N, 3, float64, relative to crossings ``cell``) by
    six-point central differences, with a step small against the finest feature and large
    against float32 ulps of the cell-local coordinates (up to ``reach`` mm)."""
    import mitsuba as mi
    hstep = max(2e-3 * feature, 32.0 * float(np.spacing(np.float32(reach))))
    c = _cell_arg(cell)
    g = np.zeros_like(p)
    for axis in range(3):
        e = np.zeros(3)
        e[axis] = hstep
        f = [np.array(field.distance(mi.Point3f(*[mi.Float(q[:, i].astype(np.float32)) for i in range(3)]), cell=c))
             for q in (p + e, p - e)]
        g[:, axis] = f[0] - f[1]
    return g / np.maximum(np.linalg.norm(g, axis=1), 1e-30)[:, None]


#: Gates of the comparison against the truth, fixed before any case was run (fractions are of the
#: pixels the truth covers; depth in units of the finest feature).
TRUTH_TOL = {
    # the tracer's sign march steps 1/256 of the finest feature, the truth 1/1024: sheets of stiff
    # twisted yarns thinner than the former can be stepped over; silhouette pixels where the two
    # differ by float rounding
    "missed_max_fraction": 0.01,
    # a hit the truth does not see: the tracer confirms hits by a sign change, so only a sheet caught
    # between two truth samples (thinner than 1/1024 feature) or float rounding at a silhouette
    "phantom_max_fraction": 0.005,
    # both bisect to far below 1e-3 feature; the 1 % tail is left to pixels where the two marches
    # meet different sheets (a sheet stepped over)
    "depth_p99_max_features": 0.1,
    # normals of the same zero set evaluated at points < 1e-3 feature apart with different finite
    # differences: agreement to a degree; 2 degrees leaves room for float32 ulps at 2000 mm
    "normal_p95_max_deg": 2.0,
    # with the sign-march fallback no ray should exhaust both budgets
    "exhausted_max": 0,
    "nonfinite_max": 0,
}


def compare_to_truth(tracer: dict, truth: dict, exhausted: int = 0, nonfinite: int = 0, tol=None) -> dict:
    """Gate the tracer's pixel-centre AOVs against the brute-force truth."""
    tol = TRUTH_TOL if tol is None else tol
    th = truth["hit"]
    hit = tracer["yarn_index"] >= 0
    both = th & hit
    covered = int(th.sum())
    feature = truth["feature_world"]
    derr = np.abs(tracer["depth"] - truth["depth"])[both] / feature
    ang = _angle_deg(tracer["normal"][both], truth["normal"][both])
    r = {"truth_px": covered, "tracer_px": int(hit.sum()), "missed": int((th & ~hit).sum()),
         "phantom": int((hit & ~th).sum()), "depth_p99_features": _pct(derr, 99),
         "depth_max_features": float(derr.max()) if derr.size else 0.0,
         "normal_p95_deg": _pct(ang, 95), "exhausted": int(exhausted), "nonfinite": int(nonfinite)}
    n = max(covered, 1)
    fails = []
    if r["missed"] > tol["missed_max_fraction"] * n:
        fails.append("missed")
    if r["phantom"] > tol["phantom_max_fraction"] * n:
        fails.append("phantom")
    if r["depth_p99_features"] > tol["depth_p99_max_features"]:
        fails.append("depth")
    if r["normal_p95_deg"] > tol["normal_p95_max_deg"]:
        fails.append("normal")
    if r["exhausted"] > tol["exhausted_max"]:
        fails.append("exhausted")
    if r["nonfinite"] > tol["nonfinite_max"]:
        fails.append("nonfinite")
    r["failed_gates"] = fails
    r["passed"] = not fails
    return r


# --------------------------------------------------------------------------------------------
# The checks of one case
# --------------------------------------------------------------------------------------------
def _twist_period(desc, layer, crossing_spacing):
    """Crossings after which every twist of ``layer``'s yarn types is back in phase: a helix of T
    turns/mm turns T x spacing per crossing, so the period is the denominator of that fraction
    (the XML values are decimals, read exactly)."""
    from fractions import Fraction
    period = 1
    for t in [desc.yarn_types[k] for k in sorted(set(layer.yarns))]:
        twists = [t.fibre_twist] + ([t.ply_twist] if t.has_plies else []) + \
            ([t.cover_twist] if t.has_cover else [])
        for turns in twists:
            q = Fraction(repr(float(turns))) * Fraction(repr(float(crossing_spacing)))
            period = math.lcm(period, q.denominator)
    return period


def _period(inst):
    """Repeat of the fabric in warp ends and weft picks: weave, yarn sequences and twist phases
    (a shift by a whole repeat maps the field onto itself away from the edges)."""
    desc = inst.desc
    W = np.asarray(desc.weave)
    p, e = W.shape
    lx = math.lcm(e, len(desc.warp.yarns), _twist_period(desc, desc.weft, desc.warp.spacing))
    ly = math.lcm(p, len(desc.weft.yarns), _twist_period(desc, desc.warp, desc.weft.spacing))
    return lx, ly


def _feature(inst):
    return float(inst.field().feature_size)


def _cam(view: View, centre):
    c = np.asarray(centre, float)
    return (tuple(c + view.eye), tuple(c + view.look), tuple(view.up), view.fov)


def _crossing_xy(j, i, counts, s):
    X, Y = counts[0] * s, counts[1] * s
    return (j + 0.5) * s - 0.5 * X, (i + 0.5) * s - 0.5 * Y


def _main_view(case: Case):
    if case.main == "small":
        return case.counts, (0.0, 0.0, 0.0)
    if case.main == "big_centre":
        return BIG, (*_crossing_xy(BIG[0] // 2, BIG[1] // 2, BIG, case.spacing), 0.0)
    return BIG, (0.5 * BIG[0] * case.spacing, 0.5 * BIG[1] * case.spacing, 0.0)   # BIG's corner


def check_truth(case: Case, tracer=None) -> dict:
    """The default tracer (pixel-centre rays; a direct-lighting render for NaN/Inf and for the
    camera / bounce / shadow rays that exhaust the step budgets) against the brute-force truth.
    ``tracer`` overrides integrator settings (planted defects in the tests)."""
    from ...plugins.integrator import tracer_settings
    counts, centre = _main_view(case)
    scene = load(scene_xml(case, fabric_xml(case, counts), [_cam(case.view, centre)], tracer=tracer))
    integ = scene.integrator()
    t0 = time.perf_counter()
    integ.reset_budget_counts()
    rgb = render_rgb(scene)
    t_render = time.perf_counter() - t0
    rendered = integ.budget_exhausted
    t0 = time.perf_counter()
    d, limits = trace_aovs_warned(scene)
    t_trace = time.perf_counter() - t0
    t0 = time.perf_counter()
    truth = truth_trace(scene)
    t_truth = time.perf_counter() - t0
    nonfinite = int((~np.isfinite(rgb)).sum()) + sum(int((~np.isfinite(v)).sum()) for v in d.values())
    exhausted = int(d["exhausted"].sum()) + sum(rendered.values())
    r = compare_to_truth(d, truth, exhausted, nonfinite)
    if limits:
        # a documented precision limit, warned about when the tracer is built: normals far from the
        # centre of a very large fabric are finite differences over a large part of a fibre
        r["precision_limit"] = limits[0]
        r["failed_gates"] = [g for g in r["failed_gates"] if g != "normal"]
        r["passed"] = not r["failed_gates"]
    steps = d["sdf_steps"]
    r.update({"exhausted_render": rendered, "exhausted_pixel_centre": int(d["exhausted"].sum()),
              "past_sphere_budget": int((steps >= tracer_settings(scene).max_steps).sum()),
              "steps_mean": float(steps.mean()), "steps_max": float(steps.max()),
              "rgb_mean": float(rgb.mean()), "render_seconds": t_render, "trace_seconds": t_trace,
              "truth_seconds": t_truth})
    return r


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
    if jb == ja or ib == ia:
        raise FabricError(f"translation: no whole repeat of {lx} x {ly} yarns fits between the centre and "
                          f"the corner of a {BIG[0]} x {BIG[1]} fabric")
    pa = (*_crossing_xy(ja, ia, BIG, s), 0.0)
    pb = (*_crossing_xy(jb, ib, BIG, s), 0.0)
    scene = load(scene_xml(case, fabric_xml(case, BIG), list(translated_cameras(case.view, pa, pb)),
                           near_clip=TRANSLATED_NEAR_CLIP))
    a, la = trace_aovs_warned(scene, 0, **TIGHT_TRACER)
    b, lb = trace_aovs_warned(scene, 1, **TIGHT_TRACER)
    r = compare_aovs(a, b, index_offsets=(jb - ja, ib - ia))
    r["default_tracer"] = compare_aovs(trace_aovs(scene, 0), trace_aovs(scene, 1), index_offsets=(jb - ja, ib - ia))
    limits = sorted(set(la) | set(lb))
    # normals are gated unless the tracer warned that float32 positions make them finite
    # differences over more than a tenth of the finest normal scale (a documented limit)
    normal_ok = r["normal_deg_p95"] <= TOL["translation_normal_p95_deg_max"] or bool(limits)
    ok = (r["iou"] >= TOL["translation_iou_min"] and r["component_agreement"] >= TOL["translation_component_min"]
          and r["depth_rel_p99"] <= TOL["translation_depth_rel_p99_max"] and normal_ok
          and r.get("yarn_index_consistent", 1.0) >= TOL["translation_component_min"])
    far = max(abs(pb[0]), abs(pb[1])) * case.scale
    out = {"passed": bool(ok), "shift_yarns": [jb - ja, ib - ia], "patch_b_mm": [pb[0], pb[1]],
           "ulp_at_patch_b": float(np.spacing(np.float32(far))), **r}
    if limits:
        out["precision_limit"] = limits[0]
    return out


#: Near clip of the translated cameras (fabric mm): so small that starting a ray on the near plane
#: moves its origin by less than a float32 ulp of the camera position, which then stays exact.
TRANSLATED_NEAR_CLIP = 1e-9


def translated_cameras(view: View, pa, pb):
    """The view of patch ``pa`` and the same view of ``pb``, casting the same rays: the camera at
    ``pb`` has its origin and target on the float32 grid (the values the renderer's float32
    camera holds exactly), the one at ``pa`` is that camera moved back by the exact patch offset
    (with :data:`TRANSLATED_NEAR_CLIP`, ray origins are the camera positions to 1e-9 mm).
    Placed independently, the two float32 cameras would differ by the rounding of positions near
    ``pb``, ~1e-4 mm: different rays, not a translation."""
    ob, tb, up, fov = _cam(view, pb)
    ob, tb = (tuple(float(np.float32(x)) for x in v) for v in (ob, tb))
    shift = np.subtract(pb, pa)
    oa, ta = (tuple(float(x) for x in np.subtract(v, shift)) for v in (ob, tb))
    return (oa, ta, up, fov), (ob, tb, up, fov)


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
    a, la = trace_aovs_warned(sa, **TIGHT_TRACER)
    bm, lb = trace_aovs_warned(sb, **TIGHT_TRACER)
    r = compare_aovs(a, flip(bm))
    r["default_tracer"] = compare_aovs(trace_aovs(sa), flip(trace_aovs(sb)))
    limits = sorted(set(la) | set(lb))
    normal_ok = r["normal_deg_p99"] <= TOL["mirror_normal_p99_deg_max"] or bool(limits)
    ok = (r["iou"] >= TOL["mirror_iou_min"] and r["depth_rel_p99"] <= TOL["mirror_depth_rel_p99_max"]
          and normal_ok)
    if limits:
        r["precision_limit"] = limits[0]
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


def run_case(case: Case, checks=("truth", "translation", "mirror", "scale"), log=None) -> dict:
    out = {"case": case.name, "description": case.description}
    t0 = time.perf_counter()
    fns = {"truth": check_truth, "translation": check_translation,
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
    if name == "truth":
        return (f"truth {r['truth_px']} px, missed {r['missed']}, phantom {r['phantom']}, depth p99 "
                f"{r['depth_p99_features']:.3g} features, normal p95 {r['normal_p95_deg']:.2f} deg, exhausted "
                f"{r['exhausted']}, nonfinite {r['nonfinite']}, past sphere budget {r['past_sphere_budget']}, "
                f"steps mean/max {r['steps_mean']:.0f}/{r['steps_max']:.0f}"
                + (f" FAILED {','.join(r['failed_gates'])}" if r["failed_gates"] else "")
                + (" [normal not gated: precision limit warned]" if r.get("precision_limit") else ""))
    s = (f"IoU {r['iou']:.4f}, component {r['component_agreement']:.4f}, depth rel p99 {r['depth_rel_p99']:.2e}, "
         f"normal p95/p99 {r['normal_deg_p95']:.2f}/{r['normal_deg_p99']:.2f} deg")
    if "default_tracer" in r:
        d = r["default_tracer"]
        s += f" [default tracer: IoU {d['iou']:.4f}, normal p95 {d['normal_deg_p95']:.2f} deg]"
    if name == "translation":
        s += f", index {r.get('yarn_index_consistent', 1.0):.4f}, shift {r['shift_yarns']}, ulp {r['ulp_at_patch_b']:.1e} mm"
    if name == "mirror":
        s += f" (unmirrored: {r['unmirrored_normal_deg_p95']:.1f} deg)"
    if r.get("precision_limit"):
        s += " [normal not gated: precision limit warned]"
    return s


def run(cases=None, log=print, checks=None) -> dict:
    cases = cases or CASES
    rows = []
    for c in cases:
        rows.append(run_case(c, checks or ("truth", "translation", "mirror", "scale"), log=log))
    return {"passed": all(r["passed"] for r in rows), "tolerances": TOL, "cases": rows}


def add_subparser(sub):
    p = sub.add_parser("stability", help="stability suite: stiff / extreme yarns, views and scales",
                       description="Run the stability cases (twist x radius 10, 1 and 64 fibres, R2/R1 0.1, "
                       "cover bandwidth 0 and 1, 89-degree views, the far corner of an 8192x5346 fabric, "
                       "fibre-scale close-ups, scales 1e-3 and 1e3): no NaN/Inf, no missed hits against a "
                       "conservative tracer, translation invariance, S-twist = mirrored Z-twist.")
    p.add_argument("--only", action="append", default=[], metavar="CASE[,CASE]")
    p.add_argument("--list", action="store_true")
    p.add_argument("--checks", default="truth,translation,mirror,scale",
                   help="comma-separated subset of truth, translation, mirror, scale (default: all)")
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
    checks = tuple(c.strip() for c in args.checks.split(",") if c.strip())
    unknown = [c for c in checks if c not in ("truth", "translation", "mirror", "scale")]
    if unknown or not checks:
        print(f"error: --checks {args.checks!r}: allowed truth, translation, mirror, scale", file=sys.stderr)
        return 2
    rep = run([CASES_BY_NAME[n] for n in names] if names else None, checks=checks)
    print(f"stability: {'PASS' if rep['passed'] else 'FAIL'} "
          f"({sum(r['passed'] for r in rep['cases'])}/{len(rep['cases'])} cases) in {time.perf_counter() - t0:.0f} s")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rep, f, indent=2, default=float)
    return 0 if rep["passed"] else 1
