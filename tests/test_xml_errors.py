"""Bad scene input gets a clear error naming the parameter and its allowed range."""
import pytest

from mitsuba_fabric import FabricError
from mitsuba_fabric.jobs.render import load_scene
from scene_helpers import fabric_xml, scene_xml

Y = {"radius_width": 0.2, "radius_height": 0.12}


def load(mi, tmp_path, fabric):
    path = tmp_path / "s.xml"
    path.write_text(scene_xml(fabric))
    return load_scene(str(path))


@pytest.mark.parametrize("params,yarn,expect", [
    ({}, Y | {"radius_width": -0.1}, "'a.radius_width' = -0.1 is out of range; allowed (0"),
    ({}, Y | {"radius_height": 0.0}, "'a.radius_height' = 0.0 is out of range"),
    ({}, Y | {"cover_bandwidth": 1.5}, "'a.cover_bandwidth' = 1.5 is out of range; allowed [0, 1]"),
    ({}, Y | {"cover_bandwidth": -0.2}, "'a.cover_bandwidth' = -0.2"),
    ({}, Y | {"fibres": 0}, "'a.fibres' = 0 is out of range; allowed [1, 1024]"),
    ({}, Y | {"plies": 0}, "'a.plies' = 0 is out of range; allowed [1, 64]"),
    ({"warp.count": 0}, Y, "'warp.count' = 0 is out of range; allowed [1,"),
    ({"weft.spacing": -1.0}, Y, "'weft.spacing' = -1.0 is out of range"),
    ({}, Y | {"colour": "red"}, "unknown parameter 'a.colour'"),
    ({"wrap.count": 3}, Y, "'wrap.*' describe yarn type 'wrap'"),
    ({"shininess": 3.0}, Y, "unknown parameter 'shininess'"),
    ({"warp.spacing": 0.2}, Y, "not less than twice 'warp.spacing'"),
    ({}, Y | {"ply_twist": 1.0}, "'a.ply_twist' = 1.0 has no effect with 'a.plies' = 1"),
    ({}, Y | {"fibres": 2.5}, "'a.fibres' must be an integer"),
    ({"weave": "satin(n=4)"}, Y, "'weave' = 'satin(n=4)'"),
    ({"weave": "nonexistent.wif"}, Y, "file not found"),
    ({"warp.yarns": None}, Y, "'warp.yarns' is required"),
    ({}, {"radius_height": 0.1}, "needs 'a.radius'"),
])
def test_bad_fabric_parameter(mi, tmp_path, params, yarn, expect):
    with pytest.raises(FabricError) as e:
        load(mi, tmp_path, fabric_xml(params, {"a": yarn}))
    assert expect in str(e.value)


def test_error_points_at_the_line(mi, tmp_path):
    with pytest.raises(FabricError, match=r"line \d+"):
        load(mi, tmp_path, fabric_xml({}, {"a": Y | {"radius_width": -1.0}}))


@pytest.mark.parametrize("prop,expect", [
    ('<integer name="max_steps" value="0"/>', "'max_steps' = 0 is out of range"),
    ('<float name="relaxation" value="1.5"/>', "'relaxation' = 1.5 is out of range"),
    ('<float name="hit_treshold" value="0.1"/>', "unknown parameter 'hit_treshold'"),
    ('<integer name="max_depth" value="0"/>', "'max_depth' = 0 renders nothing"),
])
def test_bad_integrator_parameter(mi, tmp_path, prop, expect):
    path = tmp_path / "s.xml"
    path.write_text(scene_xml(fabric_xml({}), integrator=f'<integrator type="fabric_path">{prop}</integrator>'))
    with pytest.raises(FabricError) as e:
        load_scene(str(path))
    assert expect in str(e.value)


def test_malformed_xml_and_missing_file(mi, tmp_path):
    with pytest.raises(FabricError, match="not found"):
        load_scene(str(tmp_path / "missing.xml"))
    path = tmp_path / "bad.xml"
    path.write_text("<scene version='3.0.0'><shape type='fabric'>")
    with pytest.raises(FabricError, match="malformed XML"):
        load_scene(str(path))


def test_load_dict_spelling(mi):
    """mi.load_dict forbids dots in keys: 'warp__count' is accepted for 'warp.count'."""
    scene = mi.load_dict({"type": "scene", "f": {
        "type": "fabric", "warp__count": 3, "warp__spacing": 0.5, "warp__yarns": "a",
        "weft__count": 3, "weft__spacing": 0.5, "weft__yarns": "a", "a__radius": 0.2}})
    assert len(scene.shapes()) == 1


def _commented(text: str) -> str:
    """The same scene behind an XML declaration and comments (several lines, one inside)."""
    text = text.replace('<scene version="3.0.0">',
                        '<?xml version="1.0"?>\n<!-- a comment\n     over two lines -->\n<scene version="3.0.0">\n'
                        '    <!-- the camera and the light -->', 1)
    return text.replace('<shape type="fabric"', '<!-- the fabric -->\n<shape type="fabric"', 1)


@pytest.mark.parametrize("resolution", [None, (8, 6)])
def test_error_line_is_the_users_line_in_a_commented_scene(mi, tmp_path, resolution):
    """Comments and the declaration are dropped when a scene is edited before loading (here: the
    resolution override); the reported line is still the one in the user's file."""
    text = _commented(scene_xml(fabric_xml({}, {"a": Y | {"radius_width": -1.0}})))
    path = tmp_path / "commented.xml"
    path.write_text(text)
    line = next(i + 1 for i, ln in enumerate(text.splitlines()) if '<shape type="fabric"' in ln)
    assert line > 8
    with pytest.raises(FabricError) as e:
        load_scene(str(path), resolution)
    assert f", line {line}" in str(e.value) and "'a.radius_width' = -1.0" in str(e.value), str(e.value)
