"""Explicit fibre geometry of a fabric: every fibre's centre line as a cubic B-spline (Mitsuba's
``bsplinecurve`` text format) and optionally a tube mesh (PLY), for other renderers and for the
comparison against native curves.

The centre lines are the inverse of the maps the distance field applies (``FabricField``): the
layer's centre-line height (half-cosine crimp between crossings, compression shift, ``z_offset``),
the section scale R1/R2 (and 1 - compression) of the axis perpendicular to the cloth, the ply ring
(orbit ``R1 - r_p``, ``ply_twist`` with its sign) and the fibre ring (orbit ``r_p - r_f``,
``fibre_twist``). The centre-line heights come from the field's own layer code.

Approximations (what a curve renderer cannot represent): a curve's section is round, so the
radius written is ``r_f sqrt(s)`` with ``s`` the section scale (same area as the field's ellipse
``r_f x s r_f``); the field's sections are vertical, a curve's are normal to the curve; metallic
covers and supplementary wefts are not exported (refused). Sampling: ``CONTROL_POINTS_PER_MM``
samples per mm along the yarn (more for fast twists: ``SAMPLES_PER_RADIAN``), turned into B-spline control points by the inverse of the
B-spline's [1 4 1]/6 smoothing (to second order), so that the curve passes through the samples to
O(h^4) instead of shrinking helices by ~h^2 curvature / 6.
"""
from __future__ import annotations

import math

import numpy as np

from ..field.yarn import twist_rate

CONTROL_POINTS_PER_MM = 10.0
# ... and at least this many per radian of the fastest turning of a fibre about the yarn axis:
# the curve then misses the helix by ~ (1/2)^4 / 36 of its orbit (0.2 %)
SAMPLES_PER_RADIAN = 2.0
# a curve file is ~60 bytes per control point and a renderer's BVH some 100 bytes more: 20 M
# control points is a few GB, beyond which exporting explicit fibres is the wrong tool
MAX_CONTROL_POINTS = 20_000_000
# vertices per ring of the PLY tube mesh
TUBE_SIDES = 6


class ExportError(ValueError):
    """A fabric that cannot be exported (one line, names the problem and the allowed range)."""


def _samples_per_yarn(length, per_mm):
    return int(math.ceil(length * per_mm)) + 1


def _density(types, per_mm):
    """Samples per mm along the yarns of a layer of these yarn types."""
    rate = 0.0
    for t in types:
        p = abs(twist_rate(t.ply_twist)) if t.has_plies else 0.0
        f = twist_rate(t.fibre_twist) + (twist_rate(t.ply_twist) if t.has_plies else 0.0)
        rate = max(rate, p, abs(f))
    return max(per_mm, SAMPLES_PER_RADIAN * rate)


def count_control_points(desc, per_mm=CONTROL_POINTS_PER_MM) -> int:
    """Control points an export of ``desc`` writes (two extra per curve beyond the samples)."""
    n = 0
    for layer, length in ((desc.warp, desc.size[1]), (desc.weft, desc.size[0])):
        if not layer.visible:
            continue
        per_yarn = _samples_per_yarn(length, _density(desc.layer_types(layer), per_mm)) + 2
        for j in range(layer.count):
            t = desc.yarn_types[layer.yarns[j % len(layer.yarns)]]
            n += per_yarn * (t.plies if t.has_plies else 1) * t.fibres
    return n


def check_exportable(desc, per_mm=CONTROL_POINTS_PER_MM):
    if desc.pattern is not None and desc.pattern.visible and desc.pattern.slots:
        raise ExportError("export: supplementary wefts (zones) cannot be exported; allowed: ground weaves")
    if desc.binding is not None and desc.binding.visible:
        raise ExportError("export: a binding warp cannot be exported; allowed: ground weaves")
    n = count_control_points(desc, per_mm)
    if n > MAX_CONTROL_POINTS:
        raise ExportError(f"export: the fabric has {n} fibre control points; allowed at most "
                          f"{MAX_CONTROL_POINTS} (export a smaller piece)")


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


def _layer_centre_lines(mi, layer, l):
    """Per yarn j of ``layer`` (a ground layer of a FabricField) at positions ``l`` along it:
    (height of the centre line per yarn type of the layer, section scale), as numpy arrays."""
    from ..field.fabric import _blend
    from ..field import ops
    H = layer.host
    n_a = int(H["n_a"])
    n = len(l)
    js = np.repeat(np.arange(n_a, dtype=np.float64), n)
    L = mi.Float(np.tile(l, n_a))
    P = layer.P
    i0, i1, y0, _ = layer._bracket(L, P.c_last, P.s_c, P.inv_s_c, P.c_c)
    t = ops.clip((L - y0) * P.inv_s_c, 0.0, 1.0)
    blend, dblend = _blend(t)
    h, _, press = layer._centre_line(mi.Float(js), i0, i1, blend, dblend, *layer._flattening(t))
    heights = {}
    for t_id, yarn in zip(layer.type_ids, layer.yarns):
        hc = h if press is None else h - press[2] * yarn.half_height
        heights[t_id] = np.array(hc + 0.0 * L).reshape(n_a, n)
    s = np.ones((n_a, n)) if press is None else np.array(press[0] + 0.0 * L).reshape(n_a, n)
    return heights, s


def fibre_curves(field, per_mm=CONTROL_POINTS_PER_MM):
    """Yield ``(yarn_index, samples (n, 3), radii (n,))`` for every fibre of ``field`` (a
    :class:`~mitsuba_fabric.field.fabric.FabricField`), fabric frame (mm). The samples lie on the
    fibre axis at ``per_mm`` per mm along the yarn, one extra beyond each end of the yarn."""
    import mitsuba as mi

    from ..field.yarn import type_values
    desc = field.desc
    check_exportable(desc, per_mm)
    for layer in field.layers:
        if not hasattr(layer, "is_warp"):
            continue
        H = layer.host
        length = 2.0 * H["half_len"]
        m = _samples_per_yarn(length, _density(layer.yarns, per_mm))
        h = length / (m - 1)
        l = -H["half_len"] + h * np.arange(-1, m + 1)
        heights, scale = _layer_centre_lines(mi, layer, l)
        zc = layer.z_sign * l                         # circular-frame coordinate along the yarn
        for j in range(int(H["n_a"])):
            t = int(layer.seq[j % len(layer.seq)])
            yarn = desc.yarn_types[t]
            v = type_values(yarn)
            k = v["k"]
            xj = (j - H["c_a"]) * H["s_a"]
            plies = [(0.0, 0.0)] if not yarn.has_plies else \
                [(v["p_orbit"], i * v["p_sector"] + twist_rate(yarn.ply_twist) * zc) for i in range(yarn.plies)]
            for orbit_p, angle_p in plies:
                for q in range(yarn.fibres):
                    angle_f = q * v["f_sector"] + twist_rate(yarn.fibre_twist) * zc
                    # fibre centre in the ply frame, then the ply frame in the circular frame
                    fx, fy = v["f_orbit"] * np.cos(angle_f) + orbit_p, v["f_orbit"] * np.sin(angle_f)
                    cx = np.cos(angle_p) * fx - np.sin(angle_p) * fy
                    cy = np.sin(angle_p) * fx + np.cos(angle_p) * fy
                    s = scale[j]
                    z = heights[t][j] + cy * s / k + H["z_offset"]
                    a = xj + cx
                    pts = np.stack([a, l, z], 1) if layer.is_warp else np.stack([l, a, z], 1)
                    yield layer.index_offset + j, pts, v["f_child"] * np.sqrt(s / k)


def write_curves(field, path, per_mm=CONTROL_POINTS_PER_MM, ply_path=None):
    """Write every fibre to ``path`` (Mitsuba curve text: ``x y z radius`` per control point, an
    empty line between curves), optionally a tube mesh to ``ply_path``. Returns (curves, points)."""
    n_curves = n_points = 0
    tube = _TubeMesh() if ply_path else None
    with open(path + ".part", "w") as out:
        for _, pts, radii in fibre_curves(field, per_mm):
            control = _prefilter(pts)
            rc = _prefilter(radii[:, None])[:, 0]
            np.savetxt(out, np.column_stack([control, rc]), fmt="%.6f")
            out.write("\n")
            n_curves += 1
            n_points += len(control)
            if tube is not None:
                tube.add(pts[1:-1], radii[1:-1])
    import os
    os.replace(path + ".part", path)
    if tube is not None:
        tube.write(ply_path)
    return n_curves, n_points


class _TubeMesh:
    """Tube of ``TUBE_SIDES`` vertices per sample around a centre line (binary PLY)."""

    def __init__(self):
        self.vertices, self.faces, self.n = [], [], 0

    def add(self, pts, radii):
        tan = np.gradient(pts, axis=0)
        tan /= np.linalg.norm(tan, axis=1, keepdims=True)
        ref = np.where(np.abs(tan[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
        u = np.cross(tan, ref)
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        w = np.cross(tan, u)
        ang = np.arange(TUBE_SIDES) * (2.0 * math.pi / TUBE_SIDES)
        ring = (pts[:, None, :] + radii[:, None, None] *
                (np.cos(ang)[None, :, None] * u[:, None, :] + np.sin(ang)[None, :, None] * w[:, None, :]))
        self.vertices.append(ring.reshape(-1, 3).astype(np.float32))
        n = len(pts)
        i = np.arange(n - 1)[:, None] * TUBE_SIDES
        k = np.arange(TUBE_SIDES)[None, :]
        a, b = i + k, i + (k + 1) % TUBE_SIDES
        c, d = a + TUBE_SIDES, b + TUBE_SIDES
        quads = np.stack([a, b, d, a, d, c], -1).reshape(-1, 3) + self.n
        self.faces.append(quads.astype(np.int32))
        self.n += n * TUBE_SIDES

    def write(self, path):
        v = np.concatenate(self.vertices)
        f = np.concatenate(self.faces)
        header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(v)}\n"
                  "property float x\nproperty float y\nproperty float z\n"
                  f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n")
        rec = np.zeros(len(f), dtype=[("n", "u1"), ("i", "<i4", 3)])
        rec["n"], rec["i"] = 3, f
        with open(path + ".part", "wb") as out:
            out.write(header.encode())
            out.write(v.astype("<f4").tobytes())
            out.write(rec.tobytes())
        import os
        os.replace(path + ".part", path)


# ------------------------------------------------------------------------------------------------
# command line


def add_subparser(sub):
    p = sub.add_parser("export", help="write every fibre's centre line as Mitsuba curves (+ PLY tubes)",
                       description="Export the fibres of the first fabric in SCENE.xml as cubic B-spline "
                       f"centre lines ({CONTROL_POINTS_PER_MM:g} control points/mm, Mitsuba 'bsplinecurve' text "
                       "format: x y z radius per line, an empty line between fibres), in the fabric frame (mm). "
                       f"Fabrics above {MAX_CONTROL_POINTS} control points and supplementary wefts are refused.")
    p.add_argument("scene", help="Mitsuba scene XML with a fabric")
    p.add_argument("-o", "--output", required=True, help="curve file to write (e.g. fibres.txt)")
    p.add_argument("--ply", help="also write a tube mesh (binary PLY) of the fibres")
    p.add_argument("-D", dest="defines", action="append", default=[], metavar="NAME=VALUE",
                   help="set a scene <default> parameter")
    p.set_defaults(func=cmd_export)


def cmd_export(args) -> int:
    import os
    import sys

    import mitsuba_fabric as mf
    from mitsuba_fabric import FabricError
    for out in [args.output] + ([args.ply] if args.ply else []):
        d = os.path.dirname(os.path.abspath(out))
        if not os.path.isdir(d):
            print(f"error: output directory does not exist: {d}", file=sys.stderr)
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
        field = fabrics[0].field()
        n_curves, n_points = write_curves(field, args.output, ply_path=args.ply)
    except (FabricError, ExportError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(f"wrote {args.output}: {n_curves} fibres, {n_points} control points"
          + (f"; {args.ply}" if args.ply else ""))
    return 0
