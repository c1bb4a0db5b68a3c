"""Export: the exported fibre curves are the fibre axes of the distance field (ground, supplementary
wefts, binding warps), the cover strips are its covers, and every format carries every yarn with
its attributes."""
import os
from pathlib import Path

import numpy as np
import pytest

from mitsuba_fabric.jobs import export as E
from mitsuba_fabric.field.yarn import twist_rate, type_values

SCENES = Path(__file__).resolve().parent.parent / "scenes"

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
    """Largest factor the field may divide the exact fibre distance by at a fibre axis: the
    layer's own factor times the twist factors of the levels (at most their values at the
    bounding radius)."""
    from mitsuba_fabric.field import sdf
    from mitsuba_fabric.field.yarn import BOUND_MARGIN, twist_rate
    div = 1.0
    if yarn.fibre_twist != 0.0:
        div *= sdf.twist_lipschitz(twist_rate(yarn.fibre_twist), yarn.ply_r * (1.0 + BOUND_MARGIN))
    if yarn.has_plies and yarn.ply_twist != 0.0:
        div *= sdf.twist_lipschitz(twist_rate(yarn.ply_twist), yarn.radius_width * (1.0 + BOUND_MARGIN))
    own = max(1.0, yarn.radius_width / yarn.radius_height / layer.host["min_scale"]) * sdf.shear_lipschitz(
        layer.host["slope_iso"])
    return div * own


def _points(mi, c):
    return mi.Point3f(*[mi.Float(np.ascontiguousarray(c[:, k])) for k in range(3)])


def _inner(line, values):
    """Values at a line's samples farther than its yarn's half-width from either end (the end
    cuts' planes bound the field there) and the extra samples beyond them."""
    l = line.along
    keep = np.minimum(l - l[1], l[-2] - l) > line.field_layer.max_half_width
    return values[keep]


def _axis_values(mi, field, lines=None):
    """{layer: (field value times the largest divisor, field value) over the fibre radius} at the
    exported curves' points (B-spline at its knots) away from the yarn ends: on a fibre axis (exact
    distance -r_f) the first is <= -1 and the second >= -1 (the field is a bound)."""
    lines = E.centre_lines(field) if lines is None else lines
    out = {}
    for line, pts, radii in E.fibre_curves(field, lines=lines):
        yarn = field.desc.yarn_types[line.type_id]
        c = np.concatenate([pts[:1], E.bspline_points(E._prefilter(pts)), pts[-1:]])
        d = _inner(line, np.array(field.distance(_points(mi, c)))) / yarn.fibre_r
        out.setdefault(line.layer, []).append(np.stack([d * _divisors(line.field_layer, yarn), d]))
    return {k: np.concatenate(v, axis=1) for k, v in out.items()}


def _assert_on_axes(values):
    for layer, (v_hi, v) in values.items():
        # the curve passes through the axis samples to O(h^4) and resolves the centre line to
        # CRIMP_TOLERANCE (2 %) of a fibre radius: within 3 % of the axis
        assert np.all(v_hi < -0.97), (layer, v_hi.max())
        assert np.all(v > -1.0 - 1e-3), (layer, v.min())


@pytest.mark.parametrize("compression,r2", [(0.0, 0.38), (0.3, 0.25)])
def test_exported_curves_are_fibre_axes(mi, tmp_path, compression, r2):
    field, _ = _field(mi, tmp_path, compression=compression, r2=r2)
    _assert_on_axes(_axis_values(mi, field))


def _bundled(mi, name):
    from mitsuba_fabric.jobs import render as R
    from mitsuba_fabric.tracing.registry import fabrics_in
    return fabrics_in(R.load_scene(str(SCENES / f"{name}.xml")))[0]


# espolín: discontinuous supplementary wefts on shared picks, covers; lampas: continuous ones on
# their own picks and a binding warp; damasse_metallic: own picks with compression
@pytest.mark.parametrize("name,layers", [("espolin", {"warp", "weft", "zone"}),
                                         ("lampas", {"warp", "weft", "zone", "binding"}),
                                         ("damasse_metallic", {"warp", "weft", "zone"})])
def test_bundled_scenes_export_fibre_axes(mi, name, layers):
    values = _axis_values(mi, _bundled(mi, name).field())
    assert set(values) == layers
    _assert_on_axes(values)


def test_flipped_twist_sign_is_caught(mi, tmp_path, monkeypatch):
    field, _ = _field(mi, tmp_path)
    monkeypatch.setattr(E, "twist_rate", lambda turns: -twist_rate(turns))
    v_hi, _ = _axis_values(mi, field)["warp"]
    assert np.mean(v_hi < -0.97) < 0.5


@pytest.mark.parametrize("name,layer_class,kind", [("damasse_metallic", "_ZoneLayer", "zone"),
                                                   ("lampas", "_BindingLayer", "binding")])
def test_centre_line_without_its_flat_runs_is_caught(mi, monkeypatch, name, layer_class, kind):
    """A planted defect: the export's centre lines of supplementary wefts on their own picks (or
    binding ends) blend between crossings without the level runs the field has."""
    from mitsuba_fabric.field import fabric as F
    field = _bundled(mi, name).field()
    with monkeypatch.context() as m:
        m.setattr(getattr(F, layer_class), "_blend_along", lambda self, t: F._blend(t))
        lines = [line for line in E.centre_lines(field) if line.layer == kind]
    v_hi, _ = _axis_values(mi, field, lines)[kind]
    assert np.mean(v_hi > -0.97) > 0.05


def _own_layer_distance(mi, line, c):
    return np.array(line.field_layer.evaluate(_points(mi, c)))


def _cover_probe(mi, strips, opposite):
    """The field of each exported strip's own layer at the ribbon's centre (mid-thickness, the
    band's middle) or at the point opposite it about the yarn axis (the middle of the gap between
    the band's turns), at the samples away from the yarn ends."""
    out = []
    for s in strips:
        c = 2.0 * s.line.to_fabric(0.0, 0.0) - s.centre if opposite else s.centre
        out.append(_inner(s.line, _own_layer_distance(mi, s.line, c)))
    return np.concatenate(out)


def test_cover_strips_are_the_fields_covers(mi):
    import math
    field = _bundled(mi, "espolin").field()
    strips = list(E.cover_strips(field))
    assert len(strips) > 0 and all(not s.closed for s in strips)
    # the band's centre is inside the strip, the middle of the gap between its turns outside
    assert np.all(_cover_probe(mi, strips, opposite=False) < 0.0)
    assert np.all(_cover_probe(mi, strips, opposite=True) > 0.0)
    for s in strips:
        tangent = E._unit(np.gradient(s.centre, axis=0))
        assert np.allclose(np.linalg.norm(s.normal, axis=1), 1.0, atol=1e-6)
        assert np.all(np.abs(np.sum(s.normal * tangent, axis=1)) < 1e-6)
        assert np.all(s.width > 0.0) and np.all(s.width < 2.0 * math.pi * s.line.field_layer.max_half_width)
        assert s.loops[0].shape[0] == len(s.line.along)


def test_flipped_cover_twist_is_caught(mi, monkeypatch):
    field = _bundled(mi, "espolin").field()

    def flipped(t):
        v = type_values(t)
        return v | {"c_rate": -v["c_rate"]}
    monkeypatch.setattr(E, "type_values", flipped)
    gap = _cover_probe(mi, list(E.cover_strips(field)), opposite=True)
    assert np.mean(gap > 0.0) < 0.5


def test_closed_cover_is_a_tube_in_every_format(mi, tmp_path):
    """A cover of bandwidth 1 is a closed tube: inside the field's cover all around, two loops
    (outer and inner face) in the mesh, round curves in USD's /Fabric/CoverTubes."""
    pytest.importorskip("pxr", reason="usd-core is in the test extra")
    from pxr import Usd, UsdGeom
    from mitsuba_fabric.cli import main
    path = tmp_path / "scene.xml"
    path.write_text(SCENE.format(compression=0.0, r2=0.38).replace(
        '<float name="z.fibre_twist" value="2.0"/>',
        '<float name="z.fibre_twist" value="2.0"/><float name="z.cover_bandwidth" value="1"/>'
        '<float name="z.cover_thickness" value="0.03"/>'))
    from mitsuba_fabric.jobs import render as R
    from mitsuba_fabric.tracing.registry import fabrics_in
    field = fabrics_in(R.load_scene(str(path)))[0].field()
    strips = list(E.cover_strips(field))
    assert len(strips) == 1 and strips[0].closed and len(strips[0].loops) == 2
    assert np.all(_cover_probe(mi, strips, opposite=False) < 0.0)
    assert np.all(_cover_probe(mi, strips, opposite=True) < 0.0)
    ply, usd = str(tmp_path / "f.ply"), str(tmp_path / "f.usda")
    assert main(["export", str(path), "--ply", ply, "--usd", usd]) == 0
    stage = Usd.Stage.Open(usd)
    tubes = UsdGeom.BasisCurves(stage.GetPrimAtPath("/Fabric/CoverTubes"))
    assert len(tubes.GetCurveVertexCountsAttr().Get()) == 1 and not stage.GetPrimAtPath("/Fabric/Covers")
    assert mi.load_dict({"type": "ply", "filename": ply}).face_count() > 0


def test_cli_writes_loadable_curves_and_mesh(mi, tmp_path):
    from mitsuba_fabric.cli import main
    _, scene = _field(mi, tmp_path)
    out, ply = str(tmp_path / "fibres.txt"), str(tmp_path / "fibres.ply")
    assert main(["export", scene, "-o", out, "--ply", ply]) == 0
    field, _ = _field(mi, tmp_path)
    assert E.count_control_points(field) == sum(1 for line in open(out) if line[:1] not in ("#", "\n"))
    curves = mi.load_dict({"type": "bsplinecurve", "filename": out})
    mesh = mi.load_dict({"type": "ply", "filename": ply})
    assert curves.primitive_count() > 0 and mesh.face_count() > 0
    rows = open(E.attributes_path(out)).read().splitlines()
    assert rows[0].startswith("curve,yarn_index,layer") and len(rows) - 1 == open(out).read().count("\n\n")


def test_espolin_usd_mesh_and_curves_carry_every_yarn(mi, tmp_path, capsys):
    """The espolín through every format: USD read back with pxr (counts, attributes, colours,
    ribbons), the mesh through Mitsuba's PLY reader (its attributes), the curves and their CSV."""
    pxr = pytest.importorskip("pxr", reason="usd-core is in the test extra")
    from pxr import Usd, UsdGeom
    from mitsuba_fabric.cli import main
    out, ply, usd = (str(tmp_path / n) for n in ("f.txt", "f.ply", "f.usdc"))
    assert main(["export", str(SCENES / "espolin.xml"), "-o", out, "--ply", ply, "--usd", usd]) == 0
    assert pxr is not None and "cover strips" in capsys.readouterr().out
    inst = _bundled(mi, "espolin")
    field, desc = inst.field(), inst.desc
    lines = E.centre_lines(field)
    n_fibres = sum(E._fibres_per_line(desc.yarn_types[line.type_id]) for line in lines)
    n_covers = sum(desc.yarn_types[line.type_id].has_cover for line in lines)
    stage = Usd.Stage.Open(usd)
    assert UsdGeom.GetStageMetersPerUnit(stage) == 0.001 and UsdGeom.GetStageUpAxis(stage) == "Z"
    fibres = UsdGeom.BasisCurves(stage.GetPrimAtPath("/Fabric/Fibres"))
    counts = np.array(fibres.GetCurveVertexCountsAttr().Get())
    assert len(counts) == n_fibres and counts.sum() == E.count_control_points(field, lines=lines)
    assert fibres.GetBasisAttr().Get() == "bspline" and fibres.GetTypeAttr().Get() == "cubic"
    assert len(fibres.GetWidthsAttr().Get()) == counts.sum()
    pv = UsdGeom.PrimvarsAPI(fibres)
    prim = {n: list(pv.GetPrimvar(n).Get()) for n in ("yarn_index", "layer", "zone", "yarn_type", "component")}
    assert all(len(v) == n_fibres for v in prim.values())
    assert set(prim["layer"]) == {"warp", "weft", "zone"} and set(prim["component"]) == {"fibre"}
    assert set(prim["zone"]) == {"", "petals", "leaves", "heart"}
    assert set(prim["yarn_type"]) == {t.name for t in desc.yarn_types}
    n_e, n_p = desc.warp.count, desc.weft.count
    zone_of = {z.name: k + 1 for k, z in enumerate(desc.pattern.zones)}
    for y, layer, zone in zip(prim["yarn_index"], prim["layer"], prim["zone"]):
        lo = {"warp": 0, "weft": n_e}.get(layer, n_e + n_p * zone_of.get(zone, 0))
        assert lo <= y < lo + (n_e if layer == "warp" else n_p), (y, layer, zone)
    colours = E.yarn_colours(inst)
    shown = np.array(fibres.GetDisplayColorPrimvar().Get())
    names = [t.name for t in desc.yarn_types]
    expect = np.array([colours["fibre"][names.index(t)] for t in prim["yarn_type"]])
    assert np.allclose(shown, expect, atol=1e-6) and shown.std(0).max() > 0.05
    covers = UsdGeom.BasisCurves(stage.GetPrimAtPath("/Fabric/Covers"))
    c_counts = np.array(covers.GetCurveVertexCountsAttr().Get())
    assert len(c_counts) == n_covers > 0
    assert len(covers.GetNormalsAttr().Get()) == c_counts.sum() == len(covers.GetWidthsAttr().Get())
    cpv = UsdGeom.PrimvarsAPI(covers)
    assert set(cpv.GetPrimvar("component").Get()) == {"cover"} and set(cpv.GetPrimvar("zone").Get()) == {"heart"}
    # the mesh: Mitsuba's reader finds every attribute
    mesh = mi.load_dict({"type": "ply", "filename": ply})
    for name in ("vertex_yarn_index", "vertex_layer", "vertex_yarn_type", "vertex_component", "vertex_color"):
        assert mesh.has_attribute(name), name
    assert mi.load_dict({"type": "bsplinecurve", "filename": out}).primitive_count() > 0
    # the curve file and its CSV list the fibres in the same order as USD
    import csv
    with open(E.attributes_path(out), newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))[1:]
    assert [int(r[1]) for r in rows] == prim["yarn_index"] and [r[3] for r in rows] == prim["zone"]


def test_cli_refuses_a_fabric_too_big(mi, tmp_path, monkeypatch, capsys):
    from mitsuba_fabric.cli import main
    _, scene = _field(mi, tmp_path)
    monkeypatch.setattr(E, "MAX_CONTROL_POINTS", 100)
    out = str(tmp_path / "fibres.txt")
    assert main(["export", scene, "-o", out]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: export:") and "\n" not in err and "allowed at most 100" in err
    assert not os.path.exists(out)


def test_cli_refuses_a_mesh_too_big(mi, tmp_path, monkeypatch, capsys):
    from mitsuba_fabric.cli import main
    _, scene = _field(mi, tmp_path)
    monkeypatch.setattr(E, "MAX_MESH_VERTICES", 1000)
    ply, txt = str(tmp_path / "f.ply"), str(tmp_path / "f.txt")
    assert main(["export", scene, "-o", txt, "--ply", ply]) == 1
    err = capsys.readouterr().err.strip()
    assert "allowed at most 1000 for --ply" in err and "\n" not in err
    assert not os.path.exists(ply) and not os.path.exists(txt)
    assert main(["export", scene, "-o", txt]) == 0          # curves alone are not limited by the mesh


@pytest.mark.parametrize("args,message", [([], "nothing to write"),
                                          (["--usd", "f.abc"], "allowed extensions .usda, .usdc, .usd"),
                                          (["-o", "missing/f.txt"], "output directory does not exist")])
def test_cli_refuses_bad_outputs_in_one_line(mi, tmp_path, capsys, monkeypatch, args, message):
    from mitsuba_fabric.cli import main
    _, scene = _field(mi, tmp_path)
    monkeypatch.chdir(tmp_path)
    assert main(["export", scene, *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: export:") and "\n" not in err and message in err, err
    assert sorted(os.listdir(tmp_path)) == ["scene.xml"]


def test_cli_without_usd_core_says_how_to_install(mi, tmp_path, capsys, monkeypatch):
    import sys
    from mitsuba_fabric.cli import main
    _, scene = _field(mi, tmp_path)
    monkeypatch.setitem(sys.modules, "pxr", None)
    assert main(["export", scene, "--usd", str(tmp_path / "f.usda")]) == 2
    err = capsys.readouterr().err.strip()
    assert "pip install 'mitsuba-fabric[usd]'" in err and "\n" not in err
    assert not os.path.exists(tmp_path / "f.usda")
