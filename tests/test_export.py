"""Fibre export: the exported centre lines are the fibre axes of the distance field."""
import os

import numpy as np
import pytest

from mitsuba_fabric.jobs import export as E
from mitsuba_fabric.field.yarn import twist_rate

SCENE = """<scene version="3.0.0">
    <integrator type="fabric_path"/>
    <sensor type="perspective"><film type="hdrfilm"><integer name="width" value="8"/>
        <integer name="height" value="8"/></film></sensor>
    <shape type="fabric">
        <integer name="warp.count" value="3"/><float name="warp.spacing" value="1"/>
        <string name="warp.yarns" value="y"/>
        <integer name="weft.count" value="2"/><float name="weft.spacing" value="0.9"/>
        <string name="weft.yarns" value="y z"/>
        <string name="weave" value="plain"/><float name="crimp" value="0.3"/>
        <float name="weft.compression" value="{compression}"/>
        <float name="y.radius_width" value="0.38"/><float name="y.radius_height" value="{r2}"/>
        <integer name="y.plies" value="3"/><float name="y.ply_radius" value="0.16"/>
        <float name="y.ply_twist" value="0.5"/><integer name="y.fibres" value="6"/>
        <float name="y.fibre_radius" value="0.07"/><float name="y.fibre_twist" value="-1.25"/>
        <float name="z.radius" value="0.3"/><integer name="z.fibres" value="5"/>
        <float name="z.fibre_twist" value="2.0"/>
    </shape>
</scene>"""


def _field(mi, tmp_path, compression=0.0, r2=0.38):
    from mitsuba_fabric.jobs import render as R
    from mitsuba_fabric.tracing.registry import fabrics_in
    path = tmp_path / "scene.xml"
    path.write_text(SCENE.format(compression=compression, r2=r2))
    return fabrics_in(R.load_scene(str(path)))[0].field(), str(path)


def _divisors(layer, yarn):
    """(largest, smallest) factor the field may divide the exact fibre distance by at a fibre
    axis: the layer's own factor times the twist factors of the levels (at most their values at
    the bounding radius, at least 1: the field may use local factors in between)."""
    from mitsuba_fabric.field import sdf
    from mitsuba_fabric.field.yarn import BOUND_MARGIN, twist_rate
    div = 1.0
    if yarn.fibre_twist != 0.0:
        div *= sdf.twist_lipschitz(twist_rate(yarn.fibre_twist), yarn.ply_r * (1.0 + BOUND_MARGIN))
    if yarn.has_plies and yarn.ply_twist != 0.0:
        div *= sdf.twist_lipschitz(twist_rate(yarn.ply_twist), yarn.radius_width * (1.0 + BOUND_MARGIN))
    own = max(1.0, yarn.radius_width / yarn.radius_height / layer.host["min_scale"]) * sdf.shear_lipschitz(
        layer.host["slope_iso"])
    return div * own, own


def _axis_values(mi, field):
    """Field value at the exported curves' points (B-spline at its knots) over the fibre radius,
    times the largest and the smallest divisor: on a fibre axis (exact distance -r_f) the first
    is <= -1 and the second >= -1."""
    layers = [lay for lay in field.layers if lay.kind in ("warp", "weft")]
    out = []
    for yarn_index, pts, radii in E.fibre_curves(field):
        layer = layers[0] if yarn_index < field.desc.warp.count else layers[1]
        j = yarn_index if yarn_index < field.desc.warp.count else yarn_index - field.desc.warp.count
        yarn = field.desc.yarn_types[int(layer.seq[j % len(layer.seq)])]
        c = E.bspline_points(E._prefilter(pts))[2:-2]          # away from the cut yarn ends
        p = mi.Point3f(*[mi.Float(c[:, k]) for k in range(3)])
        d = np.array(field.distance(p))
        hi, lo = _divisors(layer, yarn)
        out.append(d[None, :] * np.array([[hi], [lo]]) / yarn.fibre_r)
    return np.concatenate(out, axis=1)


@pytest.mark.parametrize("compression,r2", [(0.0, 0.38), (0.3, 0.25)])
def test_exported_curves_are_fibre_axes(mi, tmp_path, compression, r2):
    field, _ = _field(mi, tmp_path, compression=compression, r2=r2)
    v_hi, v_lo = _axis_values(mi, field)
    # on a fibre axis the exact distance in the yarn's circular frame is -r_f (the field divides
    # it by known factors); the curve passes through the axis samples to O(h^4)
    assert np.all(v_hi < -0.97), v_hi.max()
    assert np.all(v_lo > -1.0 - 1e-3), v_lo.min()


def test_flipped_twist_sign_is_caught(mi, tmp_path, monkeypatch):
    field, _ = _field(mi, tmp_path)
    monkeypatch.setattr(E, "twist_rate", lambda turns: -twist_rate(turns))
    v_hi, _ = _axis_values(mi, field)
    assert np.mean(v_hi < -0.97) < 0.5


def test_cli_writes_loadable_curves_and_mesh(mi, tmp_path):
    from mitsuba_fabric.cli import main
    _, scene = _field(mi, tmp_path)
    out, ply = str(tmp_path / "fibres.txt"), str(tmp_path / "fibres.ply")
    assert main(["export", scene, "-o", out, "--ply", ply]) == 0
    field, _ = _field(mi, tmp_path)
    assert E.count_control_points(field.desc) == sum(1 for line in open(out) if line[:1] not in ("#", "\n"))
    curves = mi.load_dict({"type": "bsplinecurve", "filename": out})
    mesh = mi.load_dict({"type": "ply", "filename": ply})
    assert curves.primitive_count() > 0 and mesh.face_count() > 0


def test_cli_refuses_a_fabric_too_big(mi, tmp_path, monkeypatch, capsys):
    from mitsuba_fabric.cli import main
    _, scene = _field(mi, tmp_path)
    monkeypatch.setattr(E, "MAX_CONTROL_POINTS", 100)
    out = str(tmp_path / "fibres.txt")
    assert main(["export", scene, "-o", out]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: export:") and "\n" not in err and "allowed at most 100" in err
    assert not os.path.exists(out)
