"""Explicit geometry of a fabric for other tools: every fibre's centre line as a cubic B-spline,
every metal cover strip as a ribbon, each with its yarn's attributes, written as Mitsuba curves
(``bsplinecurve`` text), a mesh (binary PLY) and USD ``BasisCurves``.

The centre lines are the inverse of the maps the distance field applies (``FabricField``): the
yarn's centre-line height taken from the field's own layer code (half-cosine crimp between
crossings, compression shift, ``z_offset``; for a supplementary weft its run's heights and flat
cuts, for a binding end its knots), the section scale R1/R2 (and 1 - compression) of the axis
perpendicular to the cloth, the ply ring (orbit ``R1 - r_p``, ``ply_twist`` with its sign) and the
fibre ring (orbit ``r_p - r_f``, ``fibre_twist``). A supplementary weft is one curve per run (the
crossings of one pick row where its zone's weft is present, cut flat half a spacing beyond the
last), so a zone's weft is as discontinuous as the brocade's.

A metal cover is the field's strip: the band of angles ``cover_twist z +- bandwidth pi`` between
the radii R1 and R1 + thickness of the (scaled) section. The mesh holds it exactly (a closed
band, to its tessellation); the USD file holds it as a ribbon (a curve with normals): its centre
line at mid-thickness, its normal the section's outward normal there, its width the band's width
across the ribbon (the section's arc times the cosine of the helix angle), flat across its width.
Mitsuba's curves are round, so the curve file holds fibres only (the command says so when the
fabric has covers).

Approximations (what a curve renderer cannot represent): a curve's section is round, so a fibre's
radius is ``r_f sqrt(s)`` with ``s`` the section scale (same area as the field's ellipse
``r_f x s r_f``); the field's sections are vertical, a curve's are normal to the curve. Sampling:
``CONTROL_POINTS_PER_MM`` samples per mm along the yarn (more for fast twists:
``SAMPLES_PER_RADIAN``), turned into B-spline control points by the inverse of the B-spline's
[1 4 1]/6 smoothing (to second order), so that the curve passes through the samples to O(h^4)
instead of shrinking helices by ~h^2 curvature / 6.

Attributes (per curve in USD and the curve file's CSV companion, per vertex in the PLY): the yarn
index (the ``yarn_index`` AOV's numbering), its layer (``warp``, ``weft``, ``zone``, ``binding``),
zone name, yarn type name, component (``fibre``, ``cover``) and colour (linear sRGB albedo at
normal incidence of the component's BSDF).
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from ..field.yarn import twist_rate, type_values
from ..imageio import atomic_write

CONTROL_POINTS_PER_MM = 10.0
# ... and at least this many per radian of the fastest turning of a fibre about the yarn axis:
# the curve then misses the helix by ~ (1/2)^4 / 36 of its orbit (0.2 %)
SAMPLES_PER_RADIAN = 2.0
# a curve file is ~60 bytes per control point and a renderer's BVH some 100 bytes more: 20 M
# control points is a few GB, beyond which exporting explicit fibres is the wrong tool
MAX_CONTROL_POINTS = 20_000_000
# how far the exported centre line may miss the field's, as a fraction of the fibre radius
CRIMP_TOLERANCE = 0.02
# a PLY vertex is 40 bytes and the export holds the mesh in memory (about 3 copies while writing):
# 30 M vertices is a few GB
MAX_MESH_VERTICES = 30_000_000
# vertices per ring of a fibre's tube in the mesh
TUBE_SIDES = 6
# vertices per full turn of a cover's band in the mesh (at least 2 across any band)
COVER_SIDES = 24

LAYERS = ("warp", "weft", "zone", "binding")
COMPONENTS = ("fibre", "cover")
USD_SUFFIXES = (".usda", ".usdc", ".usd")


class ExportError(ValueError):
    """A fabric that cannot be exported (one line, names the problem and the allowed range)."""


@dataclass
class CentreLine:
    """One yarn's (or one run of a supplementary weft's) centre line, sampled along it with one
    sample beyond each end: ``along`` the fabric coordinate along the yarn (x for weft-like, y for
    warp-like yarns), ``height`` the centre line's z (``z_offset`` included), ``scale`` the section
    height scale (1 - compression where pressed), ``across`` the axis's position across the yarns."""

    yarn_index: int
    layer: str                    # one of LAYERS
    zone: str                     # the zone's name ("" outside zones)
    type_id: int
    warp_like: bool
    across: float
    along: np.ndarray
    height: np.ndarray
    scale: np.ndarray
    yarn_k: float                 # the yarn type's R1 / R2
    field_layer: object = None    # the FabricField layer it came from

    def to_fabric(self, cx, cy):
        """Fabric-frame points (n, 3) of circular-frame offsets (cx across, cy up) from the axis;
        the perpendicular axis scaled by s / k as in the field."""
        a = self.across + np.broadcast_to(cx, self.along.shape)
        z = self.height + np.broadcast_to(cy, self.along.shape) * self.scale / self.yarn_k
        return np.stack([a, self.along, z], 1) if self.warp_like else np.stack([self.along, a, z], 1)

    @property
    def axial(self):
        """Circular-frame coordinate along the yarn (the twist phases' argument)."""
        return -self.along if self.warp_like else self.along


def _density(types, per_mm):
    """Samples per mm along the yarns of a layer of these yarn types."""
    rate = 0.0
    for t in types:
        p = abs(twist_rate(t.ply_twist)) if t.has_plies else 0.0
        f = twist_rate(t.fibre_twist) + (twist_rate(t.ply_twist) if t.has_plies else 0.0)
        c = abs(twist_rate(t.cover_twist)) if t.has_cover else 0.0
        rate = max(rate, p, abs(f), c)
    return max(per_mm, SAMPLES_PER_RADIAN * rate)


def _crimp_density(layer):
    """Samples per mm that resolve a layer's centre line: the spline through the samples misses a
    curvature jump of 2 kappa (a float meeting a crimp) by about kappa h^2 / 36 in height, which is
    R1 / R2 times as much in the yarn's circular frame; held below CRIMP_TOLERANCE of the fibre
    radius (kappa the layer's largest curvature, the least favourable yarn type)."""
    tol = min(t.fibre_r * t.radius_height / t.radius_width for t in layer.yarns)
    return math.sqrt(layer.host["curvature"] / (36.0 * CRIMP_TOLERANCE * tol))


def _samples(lo, hi, per_mm):
    """Samples from lo to hi at ``per_mm`` or more, and one beyond each end."""
    m = int(math.ceil((hi - lo) * per_mm)) + 1
    h = (hi - lo) / (m - 1)
    return lo + h * np.arange(-1, m + 1)


def _as_numpy(x, n):
    return np.array(x + 0.0 * n, dtype=np.float64)


def _layer_lines(mi, layer, per_mm):
    """Centre lines of a warp, weft or binding layer (every yarn runs the fabric's length)."""
    from ..field import ops
    H = layer.host
    n_a = int(H["n_a"])
    l = _samples(-H["half_len"], H["half_len"], max(_density(layer.yarns, per_mm), _crimp_density(layer)))
    n = len(l)
    L = mi.Float(np.tile(l, n_a))
    js = mi.Float(np.repeat(np.arange(n_a, dtype=np.float64), n))
    P = layer.P
    i0, i1, y0, _ = layer._bracket(L, P.c_last, P.s_c, P.inv_s_c, P.c_c)
    t = ops.clip((L - y0) * P.inv_s_c, 0.0, 1.0)
    blend, dblend = layer._blend_along(t)
    h, _, press = layer._centre_line(js, i0, i1, blend, dblend, *layer._flattening(t))
    h = _as_numpy(h, L).reshape(n_a, n)
    shift = np.zeros((n_a, n)) if press is None else _as_numpy(press[2], L).reshape(n_a, n)
    scale = np.ones((n_a, n)) if press is None else _as_numpy(press[0], L).reshape(n_a, n)
    name = {"warp": "warp", "weft": "weft", "binding warp": "binding"}[layer.kind]
    desc = layer.desc
    for j in range(n_a):
        t_id = int(layer.seq[j % len(layer.seq)])
        yarn = desc.yarn_types[t_id]
        yield CentreLine(layer.index_offset + j, name, "", t_id, layer.warp_like, (j - H["c_a"]) * H["s_a"],
                         l, h[j] - shift[j] * yarn.half_height + H["z_offset"], scale[j],
                         yarn.radius_width / yarn.radius_height, layer)


def _zone_lines(mi, layer, per_mm):
    """Centre lines of one supplementary-weft slot: a curve per run of a zone's weft in a row."""
    from ..field import ops
    desc = layer.desc
    pat = desc.pattern
    H = layer.host
    P = layer.P
    n_rows, n_ends = int(H["n_a"]), int(H["n_c"])
    lmask = (1 << layer.label_bits) - 1
    rows = np.repeat(np.arange(n_rows, dtype=np.float64), n_ends)
    ends = np.tile(np.arange(n_ends, dtype=np.float64), n_rows)
    labels = (np.array(layer.grid(mi.Float(rows), mi.Float(ends)), dtype=np.int64) & lmask).reshape(n_rows, n_ends)
    density = max(_density(layer.yarns, per_mm), _crimp_density(layer))
    half, s_c = H["half"], H["s_c"]
    runs = []
    for i in range(n_rows):
        j = 0
        while j < n_ends:
            k = labels[i, j]
            if k == 0:
                j += 1
                continue
            j1 = j
            while j1 + 1 < n_ends and labels[i, j1 + 1] == k:
                j1 += 1
            lo = max((j - H["c_c"]) * s_c - half, -H["half_len"])
            hi = min((j1 - H["c_c"]) * s_c + half, H["half_len"])
            runs.append((i, int(k), _samples(lo, hi, density)))
            j = j1 + 1
    if not runs:
        return
    L_np = np.concatenate([r[2] for r in runs])
    I = mi.Float(np.concatenate([np.full(len(r[2]), float(r[0])) for r in runs]))
    L = mi.Float(L_np)
    j0, j1, x0, x1 = layer._bracket(L, P.c_last, P.s_c, P.inv_s_c, P.c_c)
    t = ops.clip((L - x0) * P.inv_s_c, 0.0, 1.0)
    blend, dblend = layer._blend_along(t)
    cands, press = layer.row_candidates(I, L, j0, j1, x0, x1, t, blend, dblend, layer._end_cut(L, None))
    (_, label_a, h_a, _, _), (_, _, h_b, _, _) = cands
    label_a = np.array(label_a, dtype=np.int64)
    h_a, h_b = _as_numpy(h_a, L), _as_numpy(h_b, L)
    shift = np.zeros(len(L_np)) if press is None else _as_numpy(press[2], L)
    scale = np.ones(len(L_np)) if press is None else _as_numpy(press[0], L)
    pick_shift = H.get("pick_shift", 0.0)
    start = 0
    for i, k, l in runs:
        sl = slice(start, start + len(l))
        start += len(l)
        # the run's own weft: candidate A where it crosses the nearer end on the left, else B
        h = np.where(label_a[sl] == k, h_a[sl], h_b[sl])
        zone = pat.zones[k - 1]
        yarn = desc.yarn_types[zone.type_id]
        yield CentreLine(desc.warp.count + k * desc.weft.count + i, "zone", zone.name, zone.type_id, False,
                         (i - H["c_a"]) * H["s_a"] + pick_shift, l,
                         h - shift[sl] * yarn.half_height + H["z_offset"], scale[sl],
                         yarn.radius_width / yarn.radius_height, layer)


def centre_lines(field, per_mm=CONTROL_POINTS_PER_MM) -> list[CentreLine]:
    """Every yarn's centre line in ``field`` (a :class:`~mitsuba_fabric.field.fabric.FabricField`):
    the ground layers, the supplementary wefts' runs and the binding warp, fabric frame (mm)."""
    import mitsuba as mi
    out = []
    for layer in field.layers:
        out += _zone_lines(mi, layer, per_mm) if layer.kind == "zones" else _layer_lines(mi, layer, per_mm)
    return out


def _fibres_per_line(yarn):
    return (yarn.plies if yarn.has_plies else 1) * yarn.fibres


def count_control_points(field, per_mm=CONTROL_POINTS_PER_MM, lines=None) -> int:
    """Fibre control points an export of ``field`` writes."""
    lines = centre_lines(field, per_mm) if lines is None else lines
    return sum(len(line.along) * _fibres_per_line(field.desc.yarn_types[line.type_id]) for line in lines)


def check_exportable(field, per_mm=CONTROL_POINTS_PER_MM, lines=None, mesh=False):
    lines = centre_lines(field, per_mm) if lines is None else lines
    n = count_control_points(field, per_mm, lines)
    if n > MAX_CONTROL_POINTS:
        raise ExportError(f"export: the fabric has {n} fibre control points; allowed at most "
                          f"{MAX_CONTROL_POINTS} (export a smaller piece)")
    if mesh:
        v = TUBE_SIDES * (n - 2 * sum(_fibres_per_line(field.desc.yarn_types[line.type_id]) for line in lines))
        v += sum(2 * (COVER_SIDES + 2) * len(line.along) for line in lines
                 if field.desc.yarn_types[line.type_id].has_cover)
        if v > MAX_MESH_VERTICES:
            raise ExportError(f"export: the mesh would have about {v} vertices; allowed at most "
                              f"{MAX_MESH_VERTICES} for --ply (export a smaller piece, or curves only)")


def _prefilter(samples):
    """Control points whose uniform cubic B-spline passes through ``samples`` (axis 0) to
    second order: P_i = S_i - (S_{i-1} - 2 S_i + S_{i+1}) / 6; the first and last sample are
    kept as end control points (the curve spans the samples 1 .. n-2)."""
    p = samples.copy()
    p[1:-1] -= (samples[:-2] - 2.0 * samples[1:-1] + samples[2:]) / 6.0
    return p


def bspline_points(control):
    """Points of the uniform cubic B-spline at its knots: (P_{i-1} + 4 P_i + P_{i+1}) / 6."""
    return (control[:-2] + 4.0 * control[1:-1] + control[2:]) / 6.0


def fibre_curves(field, per_mm=CONTROL_POINTS_PER_MM, lines=None):
    """Yield ``(centre line, samples (n, 3), radii (n,))`` for every fibre of ``field``, fabric
    frame (mm). The samples lie on the fibre axis at ``per_mm`` per mm along the yarn, one extra
    beyond each end of the yarn."""
    lines = centre_lines(field, per_mm) if lines is None else lines
    check_exportable(field, per_mm, lines)
    for line in lines:
        yarn = field.desc.yarn_types[line.type_id]
        v = type_values(yarn)
        zc = line.axial
        plies = [(0.0, 0.0)] if not yarn.has_plies else \
            [(v["p_orbit"], i * v["p_sector"] + twist_rate(yarn.ply_twist) * zc) for i in range(yarn.plies)]
        for orbit_p, angle_p in plies:
            for q in range(yarn.fibres):
                angle_f = q * v["f_sector"] + twist_rate(yarn.fibre_twist) * zc
                # fibre centre in the ply frame, then the ply frame in the circular frame
                fx, fy = v["f_orbit"] * np.cos(angle_f) + orbit_p, v["f_orbit"] * np.sin(angle_f)
                cx = np.cos(angle_p) * fx - np.sin(angle_p) * fy
                cy = np.sin(angle_p) * fx + np.cos(angle_p) * fy
                yield line, line.to_fabric(cx, cy), v["f_child"] * np.sqrt(line.scale / v["k"])


@dataclass
class CoverStrip:
    """One cover's band along a centre line: ``sections`` (n, m, 3) the outer and inner arcs of
    the band's section (or, for a closed tube, ``tubes`` = (outer rings, inner rings)), and the
    ribbon: ``centre`` (n, 3) at mid-thickness, ``normal`` (n, 3), ``width`` (n,)."""

    line: CentreLine
    centre: np.ndarray
    normal: np.ndarray
    width: np.ndarray
    closed: bool
    loops: list


def _unit(v):
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-30)


def cover_strips(field, per_mm=CONTROL_POINTS_PER_MM, lines=None):
    """Yield a :class:`CoverStrip` for every centre line whose yarn type has a cover."""
    lines = centre_lines(field, per_mm) if lines is None else lines
    for line in lines:
        yarn = field.desc.yarn_types[line.type_id]
        if not yarn.has_cover:
            continue
        v = type_values(yarn)
        theta = v["c_rate"] * line.axial
        r_in, r_mid, r_out = v["R"], v["c_rc"], v["c_outer"]
        closed = v["c_full"] > 0.0
        ha = math.pi if closed else v["c_half_angle"]
        m = max(2, int(math.ceil(COVER_SIDES * ha / math.pi)) + 1)
        u = np.linspace(-1.0, 1.0, m) if not closed else np.linspace(-1.0, 1.0, m + 1)[:-1]
        phi = theta[:, None] + ha * u[None, :]

        def ring(r, phi):
            pts = [line.to_fabric(r * np.cos(phi[:, c]), r * np.sin(phi[:, c])) for c in range(phi.shape[1])]
            return np.stack(pts, 1)

        mid = ring(r_mid, phi)
        arc = np.linalg.norm(np.diff(mid, axis=1), axis=2).sum(1)
        if closed:
            arc = arc + np.linalg.norm(mid[:, 0] - mid[:, -1], axis=1)
        centre = line.to_fabric(r_mid * np.cos(theta), r_mid * np.sin(theta))
        tangent = _unit(np.gradient(centre, axis=0))
        axis = _unit(np.gradient(line.to_fabric(0.0, 0.0), axis=0))
        width = arc * np.abs(np.sum(tangent * axis, axis=1))
        # outward normal of the scaled section at the band's centre, made normal to the ribbon
        k = line.yarn_k
        nc = line.to_fabric(np.cos(theta), np.sin(theta) * k * k / line.scale ** 2) - \
            line.to_fabric(0.0, 0.0)
        normal = _unit(nc - np.sum(nc * tangent, axis=1, keepdims=True) * tangent)
        if closed:
            loops = [ring(r_out, phi), ring(r_in, phi[:, ::-1])]
        else:
            loops = [np.concatenate([ring(r_out, phi), ring(r_in, phi[:, ::-1])], axis=1)]
        yield CoverStrip(line, centre, normal, width, closed, loops)


# ------------------------------------------------------------------------------------------------
# attributes


@dataclass(frozen=True)
class Attributes:
    """The attributes of one curve (or one mesh part)."""

    yarn_index: int
    layer: str
    zone: str
    type_id: int
    yarn_type: str
    component: str
    colour: tuple

    @classmethod
    def of(cls, desc, colours, line, component):
        return cls(line.yarn_index, line.layer, line.zone, line.type_id, desc.yarn_types[line.type_id].name,
                   component, colours[component][line.type_id])


#: BSDF samples per estimate of a colour (its noise is about 0.5 % of the albedo)
COLOUR_SAMPLES = 1 << 16


def normal_incidence_albedo(bsdf) -> tuple:
    """Directional albedo of any Mitsuba BSDF lit along the normal (linear RGB): the mean sample
    weight of ``COLOUR_SAMPLES`` BSDF samples with a fixed seed, tangent along +x."""
    import drjit as dr
    import mitsuba as mi
    n = COLOUR_SAMPLES
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.n = mi.Normal3f(0.0, 0.0, 1.0)
    si.sh_frame = mi.Frame3f(mi.Vector3f(1.0, 0.0, 0.0), mi.Vector3f(0.0, 1.0, 0.0), mi.Vector3f(0.0, 0.0, 1.0))
    si.dp_du, si.dp_dv = mi.Vector3f(1.0, 0.0, 0.0), mi.Vector3f(0.0, 1.0, 0.0)
    si.wi = mi.Vector3f(0.0, 0.0, 1.0)
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(0, n)
    _, weight = bsdf.sample(mi.BSDFContext(), si, sampler.next_1d(), sampler.next_2d())
    return tuple(float(c) for c in np.array(mi.Color3f(weight)).reshape(3, n).mean(axis=1))


def yarn_colours(instance) -> dict:
    """{component: [linear sRGB per yarn type]}: the albedo at normal incidence of each yarn
    type's fibre and cover BSDF (``instance`` a registered fabric)."""
    fibre = [normal_incidence_albedo(b) for b in instance.fibre_bsdfs]
    cover = [normal_incidence_albedo(c) if c is not None else fibre[i] for i, c in enumerate(instance.cover_bsdfs)]
    return {"fibre": fibre, "cover": cover}


# ------------------------------------------------------------------------------------------------
# writers


class _Mesh:
    """Triangles swept along rings (closed loops of vertices per sample), with per-vertex
    attributes; written as binary PLY."""

    def __init__(self):
        self.vertices, self.faces, self.attrs, self.n = [], [], [], 0

    def add_sweep(self, rings, attributes: Attributes):
        """``rings`` (n, k, 3): consecutive closed loops joined by quads."""
        n, k = rings.shape[:2]
        self.vertices.append(rings.reshape(-1, 3).astype(np.float32))
        i = np.arange(n - 1)[:, None] * k
        c = np.arange(k)[None, :]
        a, b = i + c, i + (c + 1) % k
        quads = np.stack([a, b, b + k, a, b + k, a + k], -1).reshape(-1, 3) + self.n
        self.faces.append(quads.astype(np.int32))
        self.attrs.append((n * k, attributes))
        self.n += n * k

    def add_tube(self, pts, radii, attributes: Attributes):
        tan = _unit(np.gradient(pts, axis=0))
        ref = np.where(np.abs(tan[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
        u = _unit(np.cross(tan, ref))
        w = np.cross(tan, u)
        ang = np.arange(TUBE_SIDES) * (2.0 * math.pi / TUBE_SIDES)
        ring = (pts[:, None, :] + radii[:, None, None] *
                (np.cos(ang)[None, :, None] * u[:, None, :] + np.sin(ang)[None, :, None] * w[:, None, :]))
        self.add_sweep(ring, attributes)

    def write(self, path):
        v = np.concatenate(self.vertices)
        f = np.concatenate(self.faces)
        # Mitsuba's PLY reader takes float properties named PREFIX_LETTER (one letter per channel)
        # as mesh attributes: vertex_yarn_index, vertex_layer, vertex_yarn_type, vertex_component,
        # and red, green, blue as vertex_color (linear sRGB in [0, 1])
        fields = ["yarn_index_x", "layer_x", "yarn_type_x", "component_x", "red", "green", "blue"]
        vert = np.zeros(len(v), dtype=[("p", "<f4", 3)] + [(n, "<f4") for n in fields])
        vert["p"] = v
        start = 0
        names = {}
        for count, a in self.attrs:
            names[a.type_id] = a.yarn_type
            sl = slice(start, start + count)
            start += count
            vert["yarn_index_x"][sl] = a.yarn_index
            vert["layer_x"][sl] = LAYERS.index(a.layer)
            vert["yarn_type_x"][sl] = a.type_id
            vert["component_x"][sl] = COMPONENTS.index(a.component) + 1
            vert["red"][sl], vert["green"][sl], vert["blue"][sl] = a.colour
        header = ["ply", "format binary_little_endian 1.0",
                  "comment mitsuba-fabric export: millimetres, fabric frame",
                  "comment layer: " + " ".join(f"{i}={n}" for i, n in enumerate(LAYERS)),
                  "comment component: " + " ".join(f"{i + 1}={n}" for i, n in enumerate(COMPONENTS)),
                  "comment yarn_type: " + " ".join(f"{i}={n}" for i, n in sorted(names.items())),
                  "comment red green blue: linear sRGB albedo at normal incidence",
                  f"element vertex {len(v)}", "property float x", "property float y", "property float z",
                  *[f"property float {n}" for n in fields],
                  f"element face {len(f)}", "property list uchar int vertex_indices", "end_header", ""]
        rec = np.zeros(len(f), dtype=[("n", "u1"), ("i", "<i4", 3)])
        rec["n"], rec["i"] = 3, f

        def write(tmp):
            with open(tmp, "wb") as out:
                out.write("\n".join(header).encode())
                out.write(vert.tobytes())
                out.write(rec.tobytes())
        atomic_write(path, write)


class _Usd:
    """USD stage: ``/Fabric/Fibres`` (cubic B-spline BasisCurves, round) and ``/Fabric/Covers``
    (ribbons: B-spline curves with normals), per-curve primvars."""

    def __init__(self):
        self.parts = {"Fibres": [], "Covers": [], "CoverTubes": []}

    def add(self, part, control, widths, attributes: Attributes, normals=None):
        self.parts[part].append((control, widths, normals, attributes))

    def write(self, path):
        try:
            from pxr import Sdf, Usd, UsdGeom, Vt
        except ImportError:
            raise ExportError("export: writing USD needs usd-core (pip install 'mitsuba-fabric[usd]')") from None

        def write(tmp):
            stage = Usd.Stage.CreateNew(tmp)
            UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
            UsdGeom.SetStageMetersPerUnit(stage, 0.001)
            root = UsdGeom.Xform.Define(stage, "/Fabric")
            stage.SetDefaultPrim(root.GetPrim())
            for part, curves in self.parts.items():
                if not curves:
                    continue
                prim = UsdGeom.BasisCurves.Define(stage, f"/Fabric/{part}")
                prim.CreateTypeAttr(UsdGeom.Tokens.cubic)
                prim.CreateBasisAttr(UsdGeom.Tokens.bspline)
                prim.CreateWrapAttr(UsdGeom.Tokens.nonperiodic)
                pts = np.concatenate([c[0] for c in curves]).astype(np.float32)
                widths = np.concatenate([c[1] for c in curves]).astype(np.float32)
                prim.CreateCurveVertexCountsAttr(Vt.IntArray([len(c[0]) for c in curves]))
                prim.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(pts))
                prim.CreateWidthsAttr(Vt.FloatArray.FromNumpy(widths))
                prim.SetWidthsInterpolation(UsdGeom.Tokens.vertex)
                if curves[0][2] is not None:
                    normals = np.concatenate([c[2] for c in curves]).astype(np.float32)
                    prim.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(normals))
                    prim.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
                lo, hi = pts.min(0) - widths.max() / 2, pts.max(0) + widths.max() / 2
                prim.CreateExtentAttr(Vt.Vec3fArray.FromNumpy(np.stack([lo, hi]).astype(np.float32)))
                attrs = [c[3] for c in curves]
                pv = UsdGeom.PrimvarsAPI(prim)
                uniform = UsdGeom.Tokens.uniform
                pv.CreatePrimvar("yarn_index", Sdf.ValueTypeNames.IntArray, uniform).Set(
                    Vt.IntArray([a.yarn_index for a in attrs]))
                for name in ("layer", "zone", "yarn_type", "component"):
                    pv.CreatePrimvar(name, Sdf.ValueTypeNames.TokenArray, uniform).Set(
                        Vt.TokenArray([getattr(a, name) for a in attrs]))
                prim.CreateDisplayColorPrimvar(uniform).Set(
                    Vt.Vec3fArray.FromNumpy(np.array([a.colour for a in attrs], np.float32)))
            stage.GetRootLayer().Save()
        atomic_write(path, write)


def _write_attributes(path, attrs):
    import csv
    with open(path, "w", newline="", encoding="utf-8") as f:
        out = csv.writer(f)
        out.writerow(["curve", "yarn_index", "layer", "zone", "yarn_type", "component", "red", "green", "blue"])
        for n, a in enumerate(attrs):
            out.writerow([n, a.yarn_index, a.layer, a.zone, a.yarn_type, a.component,
                          *(f"{c:.6f}" for c in a.colour)])


def attributes_path(curves_path: str) -> str:
    """The CSV companion of a curve file: one row of attributes per curve, in file order."""
    return os.path.splitext(curves_path)[0] + ".attributes.csv"


@dataclass
class ExportSummary:
    fibres: int = 0
    control_points: int = 0
    covers: int = 0


def write_exports(field, colours, curves_path=None, ply_path=None, usd_path=None,
                  per_mm=CONTROL_POINTS_PER_MM) -> ExportSummary:
    """Write the fabric's fibres (and covers, to the mesh and USD) to each path given: Mitsuba
    curve text (``x y z radius`` per control point, an empty line between curves) with its
    attribute CSV (:func:`attributes_path`), a binary PLY mesh, a USD file. ``colours``: see
    :func:`yarn_colours`. Every file is written whole or not at all."""
    desc = field.desc
    lines = centre_lines(field, per_mm)
    check_exportable(field, per_mm, lines, mesh=bool(ply_path))
    mesh = _Mesh() if ply_path else None
    usd = _Usd() if usd_path else None
    summary = ExportSummary()
    text, attrs = [], []
    for line, pts, radii in fibre_curves(field, per_mm, lines):
        a = Attributes.of(desc, colours, line, "fibre")
        control = _prefilter(pts)
        rc = _prefilter(radii[:, None])[:, 0]
        if curves_path:
            text.append(np.column_stack([control, rc]))
            attrs.append(a)
        if usd is not None:
            usd.add("Fibres", control, 2.0 * rc, a)
        if mesh is not None:
            mesh.add_tube(pts[1:-1], radii[1:-1], a)
        summary.fibres += 1
        summary.control_points += len(control)
    for strip in cover_strips(field, per_mm, lines):
        a = Attributes.of(desc, colours, strip.line, "cover")
        summary.covers += 1
        if mesh is not None:
            for loop in strip.loops:
                mesh.add_sweep(loop[1:-1], a)
        if usd is not None:
            if strip.closed:
                yarn = desc.yarn_types[strip.line.type_id]
                r = yarn.outer_radius * np.sqrt(strip.line.scale / strip.line.yarn_k)
                axis = strip.line.to_fabric(0.0, 0.0)
                usd.add("CoverTubes", _prefilter(axis), 2.0 * _prefilter(r[:, None])[:, 0], a)
            else:
                usd.add("Covers", _prefilter(strip.centre), _prefilter(strip.width[:, None])[:, 0], a,
                        normals=strip.normal)
    if curves_path:
        def write_text(tmp):
            with open(tmp, "w") as out:
                for block in text:
                    np.savetxt(out, block, fmt="%.6f")
                    out.write("\n")
        atomic_write(curves_path, write_text)
        atomic_write(attributes_path(curves_path), lambda tmp: _write_attributes(tmp, attrs))
    if mesh is not None:
        mesh.write(ply_path)
    if usd is not None:
        usd.write(usd_path)
    return summary


# ------------------------------------------------------------------------------------------------
# command line


def add_subparser(sub):
    p = sub.add_parser("export", help="write the fibres and metal covers of a fabric as curves, a mesh or USD",
                       description="Export the first fabric in SCENE.xml, fabric frame (mm): every fibre's "
                       f"centre line as a cubic B-spline ({CONTROL_POINTS_PER_MM:g} control points/mm or more "
                       "for fast twists), every metal cover as its strip; supplementary wefts as one curve per "
                       "run, binding warps included. Formats: -o Mitsuba 'bsplinecurve' text (x y z radius per "
                       "line, an empty line between fibres; fibres only, curves being round) with its "
                       "attribute CSV; --ply a binary PLY mesh (fibre tubes and cover bands, per-vertex "
                       "attributes); --usd USD BasisCurves (.usda, .usdc or .usd; needs usd-core). "
                       f"Fabrics above {MAX_CONTROL_POINTS} fibre control points are refused.")
    p.add_argument("scene", help="Mitsuba scene XML with a fabric")
    p.add_argument("-o", "--output", help="Mitsuba curve file to write (e.g. fibres.txt; attributes go to "
                   "fibres.attributes.csv)")
    p.add_argument("--ply", help="binary PLY mesh to write (fibre tubes, cover bands)")
    p.add_argument("--usd", help="USD file to write (.usda, .usdc or .usd)")
    p.add_argument("-D", dest="defines", action="append", default=[], metavar="NAME=VALUE",
                   help="set a scene <default> parameter")
    p.set_defaults(func=cmd_export)


def _check_outputs(args):
    outs = [x for x in (args.output, args.ply, args.usd) if x]
    if not outs:
        raise ExportError("export: nothing to write; give at least one of -o CURVES.txt, --ply MESH.ply, "
                          "--usd FILE.usda|.usdc|.usd")
    if args.usd and os.path.splitext(args.usd)[1].lower() not in USD_SUFFIXES:
        raise ExportError(f"export: --usd {args.usd}: allowed extensions {', '.join(USD_SUFFIXES)}")
    if args.usd:
        try:
            import pxr  # noqa: F401
        except ImportError:
            raise ExportError("export: writing USD needs usd-core (pip install 'mitsuba-fabric[usd]')") from None
    for out in outs + ([attributes_path(args.output)] if args.output else []):
        d = os.path.dirname(os.path.abspath(out))
        if not os.path.isdir(d):
            raise ExportError(f"export: output directory does not exist: {d}")


def cmd_export(args) -> int:
    import sys

    import mitsuba_fabric as mf
    from mitsuba_fabric import FabricError
    try:
        _check_outputs(args)
    except ExportError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    mf.set_variant(mf.default_variant())
    from mitsuba_fabric.jobs import render as R
    from mitsuba_fabric.jobs.arguments import scene_defines
    from mitsuba_fabric.tracing.registry import fabrics_in
    try:
        scene = R.load_scene(args.scene, None, **scene_defines(args.defines))
        fabrics = fabrics_in(scene)
        if not fabrics:
            raise ExportError(f"export: {args.scene} contains no fabric")
        s = write_exports(fabrics[0].field(), yarn_colours(fabrics[0]), args.output, args.ply, args.usd)
    except (FabricError, ExportError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    written = ", ".join(x for x in (args.output and f"{args.output} (+ {attributes_path(args.output)})",
                                    args.ply, args.usd) if x)
    print(f"wrote {written}: {s.fibres} fibres, {s.control_points} control points, {s.covers} cover strips")
    if s.covers and args.output and not (args.ply or args.usd):
        print(f"note: the {s.covers} cover strips are not in {args.output} (Mitsuba curves are round); "
              "add --ply or --usd for them")
    return 0
