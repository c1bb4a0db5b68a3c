"""Section views: a clip plane removes one side of the fabric and the cut faces are rendered with
the yarn they cut (yarn_index, component, normal of the plane), at the plane's position."""
import numpy as np
import pytest

from mitsuba_fabric import FabricError
from mitsuba_fabric.field.fabric import FabricField
from mitsuba_fabric.model.description import FabricDescription, Layer
from mitsuba_fabric.model.yarn_type import COMPONENT_FIBRE, YarnType
from mitsuba_fabric.model.clip import ClipPlane, parse_clip
from section_helpers import pick_section_xml, row_heights, section_aovs
from test_xml_errors import load
from scene_helpers import fabric_xml

YARN = {"radius_width": 0.2, "radius_height": 0.12}
N = 8                    # ends = picks
S = 0.5                  # spacing (mm)
CRIMP = 0.12             # default crimp: (0.12 + 0.12) / 2


def pts(mi, P):
    return mi.Point3f(*[mi.Float(np.ascontiguousarray(P[:, i], dtype=np.float32)) for i in range(3)])


def test_field_is_cut_at_the_plane(mi):
    """Inside the kept half-space the field is unchanged; beyond the plane nothing is inside."""
    y = YarnType("a", 0.2, 0.12)
    base = FabricDescription((y,), Layer(N, S, (0,)), Layer(N, S, (0,)), crimp=CRIMP)
    plane = ClipPlane((0.0, -0.25, 0.0), (0.0, 1.0, 0.0))
    cut = FabricDescription((y,), Layer(N, S, (0,)), Layer(N, S, (0,)), crimp=CRIMP, clip=plane)
    F0, F1 = FabricField(base), FabricField(cut)
    rng = np.random.default_rng(3)
    P = rng.uniform([-2, -2, -0.3], [2, 2, 0.3], (40000, 3))
    d0, d1 = np.array(F0.distance(pts(mi, P))), np.array(F1.distance(pts(mi, P)))
    kept = P[:, 1] < -0.25 - 1e-3
    gone = P[:, 1] > -0.25 + 1e-3
    assert (d0[kept] < 0).mean() > 0.2                        # the sample sees yarn interiors
    assert np.array_equal(d0[kept] < 0, d1[kept] < 0)
    assert not (d1[gone] < 0).any()
    assert np.all(d1 >= d0 - 1e-7)                            # a lower bound of the clipped fabric


def expected_pick_section(W, i):
    """Yarn at (x_j, +crimp) and (x_j, -crimp) of a cut through the centre of pick i, from the weave."""
    n_ends = N
    j = np.arange(n_ends)
    over = W[i % W.shape[0], j % W.shape[1]] == 1             # warp end over pick i
    top = np.where(over, j, n_ends + i)
    bottom = np.where(over, n_ends + i, j)
    return np.stack([top, bottom])


def section_problems(aov, i, W, c):
    """Mismatches of a rendered pick section against the weave (empty = correct)."""
    problems = []
    expect = expected_pick_section(W, i)
    got = np.rint(aov["yarn_index"]).astype(int)
    if not np.array_equal(got, expect):
        problems.append(f"yarn order {got.tolist()} != {expect.tolist()}")
    depth_err = np.abs(aov["depth"] - (aov["origin_y"] - c))
    if depth_err.max() > 1e-3:
        problems.append(f"cut face not at y = {c}: depth off by up to {depth_err.max():.3g} mm")
    if not np.all(aov["component"] == COMPONENT_FIBRE):
        problems.append(f"component {np.unique(aov['component']).tolist()}")
    ny = aov["normal"][..., 1]
    if ny.min() < 0.999:
        problems.append(f"normal not the plane's (+y): min n_y {ny.min():.3f}")
    return problems


@pytest.mark.parametrize("pick", [3, 4])
def test_pick_section_shows_the_weave(mi, tmp_path, pick):
    c = (pick - 0.5 * (N - 1)) * S
    xml = pick_section_xml(N, N, {"section": f"y={c}"}, {"a": YARN}, c, 2 * CRIMP, 2)
    assert np.allclose(row_heights(2 * CRIMP, 2), [CRIMP, -CRIMP])
    aov = section_aovs(mi, xml, tmp_path)
    W = np.array([[1, 0], [0, 1]])
    assert section_problems(aov, pick, W, c) == []


@pytest.mark.parametrize("section", [None, "y>={c}"])
def test_wrong_clip_is_detected(mi, tmp_path, section):
    """Planted defects: clip ignored, or the other half kept -- the check above must fail."""
    pick = 3
    c = (pick - 0.5 * (N - 1)) * S
    params = {} if section is None else {"section": section.format(c=c)}
    xml = pick_section_xml(N, N, params, {"a": YARN}, c, 2 * CRIMP, 2)
    aov = section_aovs(mi, xml, tmp_path)
    assert section_problems(aov, pick, np.array([[1, 0], [0, 1]]), c) != []


def test_clip_point_normal_equals_section(mi):
    a = parse_clip({"section": "x>=0.3"}, ["section"])
    b = parse_clip({"clip.point": "0.3, 5, 0", "clip.normal": "-2, 0, 0"}, ["clip.point", "clip.normal"])
    assert a.normal == b.normal == (-1.0, 0.0, 0.0)
    assert a.signed(1.0, 0.0, 0.0) == b.signed(1.0, 0.0, 0.0) == -0.7


@pytest.mark.parametrize("params,expect", [
    ({"section": "w=1"}, "'section' = 'w=1'; allowed 'x=c', 'x<=c', 'x>=c' (or y, z)"),
    ({"section": "x=abc"}, "'section' = 'x=abc'; allowed"),
    ({"section": "x=nan"}, "'section' = 'x=nan'; allowed"),
    ({"clip.point": "0, 0, 0"}, "'clip.point' needs 'clip.normal'"),
    ({"clip.point": "0, 0", "clip.normal": "0, 1, 0"}, "'clip.point' must be three finite numbers"),
    ({"clip.point": "0, 0, 0", "clip.normal": "0, 0, 0"}, "'clip.normal' must be non-zero"),
    ({"clip.width": 1.0}, "unknown parameter 'clip.width'; allowed clip.{normal, point}"),
    ({"section": "x=0", "clip.point": "0, 0, 0", "clip.normal": "1, 0, 0"}, "not both"),
])
def test_bad_clip_parameter(mi, tmp_path, params, expect):
    with pytest.raises(FabricError) as e:
        load(mi, tmp_path, fabric_xml(params, {"a": YARN}))
    assert expect in str(e.value)
    assert "\n" not in str(e.value)
