"""fabric_path against Mitsuba's path on scenes without yarns (per-pixel Z-test, as Mitsuba's
test_renders does), proxies invisible to camera and shadow rays, yarns casting shadows, AOVs."""
import warnings

import numpy as np
import pytest

from mitsuba_fabric.model.errors import FabricWarning
from mitsuba_fabric.oracle import ztest
from mitsuba_fabric.jobs.render import render_passes
from scene_helpers import fabric_xml, scene_xml

EMITTERS = '''
<emitter type="constant"><rgb name="radiance" value="0.2, 0.25, 0.3"/></emitter>
<emitter type="point"><point name="position" x="1.5" y="-1" z="2.5"/><rgb name="intensity" value="4"/></emitter>
<emitter type="spot"><transform name="to_world"><lookat origin="-1.5, -1, 2" target="0, 0, 0"/></transform>
  <rgb name="intensity" value="6"/><float name="cutoff_angle" value="30"/></emitter>
<emitter type="directional"><vector name="direction" x="0.3" y="0.5" z="-1"/><rgb name="irradiance" value="0.8"/></emitter>
<shape type="rectangle"><transform name="to_world"><scale value="0.5"/><lookat origin="0, 1.5, 2" target="0, 0, 0"/></transform>
  <emitter type="area"><rgb name="radiance" value="5"/></emitter></shape>
'''

OBJECTS = '''
<shape type="rectangle"><transform name="to_world"><scale value="3"/><translate z="-0.3"/></transform>
  <bsdf type="diffuse"><rgb name="reflectance" value="0.6, 0.5, 0.4"/></bsdf></shape>
<shape type="sphere"><point name="center" x="0.0" y="0.0" z="0.0"/><float name="radius" value="0.25"/>
  <bsdf type="roughconductor"><float name="alpha" value="0.2"/></bsdf></shape>
<shape type="cube"><transform name="to_world"><scale value="0.2"/><translate x="-0.7" y="0.4" z="-0.1"/></transform>
  <bsdf type="roughplastic"><rgb name="diffuse_reflectance" value="0.1, 0.4, 0.2"/></bsdf></shape>
'''

# a fabric whose proxy box encloses the sphere and overlaps the light paths, with no visible layer
HIDDEN_FABRIC = fabric_xml({"warp.visible": False, "weft.visible": False, "warp.count": 4, "weft.count": 4,
                            "warp.spacing": 0.3, "weft.spacing": 0.3})


def rendered(mi, xml, spp=256, passes=16, seed=0):
    scene = mi.load_string(xml)
    r = render_passes(scene, spp, passes, seed, progress=False)
    return r.rgb, r.variance[..., :3], passes - 1


def assert_same(a, b):
    (ma, va, da), (mb, vb, db) = a, b
    result = ztest(ma, mb, vb, va, alpha=0.01, reference_dof=db, candidate_dof=da)
    assert result.passed, f"Z-test failed: min p = {result.p_value_min:.3g}, {result.details}"


@pytest.mark.parametrize("max_depth", [2, 5])
def test_matches_path_without_fabric(mi, max_depth):
    body = EMITTERS + OBJECTS
    ref = rendered(mi, scene_xml(body, f'<integrator type="path"><integer name="max_depth" value="{max_depth}"/></integrator>',
                                 res=(40, 30), emitters=""), seed=1)
    ours = rendered(mi, scene_xml(body, f'<integrator type="fabric_path"><integer name="max_depth" value="{max_depth}"/></integrator>',
                                  res=(40, 30), emitters=""), seed=2)
    assert_same(ours, ref)


def test_matches_path_with_hide_emitters(mi):
    body = EMITTERS + OBJECTS
    ref = rendered(mi, scene_xml(body, '<integrator type="path"><boolean name="hide_emitters" value="true"/></integrator>',
                                 res=(32, 24), emitters="", origin="0, -3, 2.5"), seed=3)
    ours = rendered(mi, scene_xml(body, '<integrator type="fabric_path"><boolean name="hide_emitters" value="true"/></integrator>',
                                  res=(32, 24), emitters="", origin="0, -3, 2.5"), seed=4)
    assert_same(ours, ref)


def test_detects_a_real_difference(mi):
    """The comparison has power: the point light at half intensity is flagged."""
    body = EMITTERS + OBJECTS
    ref = rendered(mi, scene_xml(body, '<integrator type="path"/>', res=(32, 24), emitters=""), seed=5)
    dim = rendered(mi, scene_xml(body.replace('value="4"/></emitter>', 'value="2"/></emitter>'),
                                 '<integrator type="fabric_path"/>', res=(32, 24), emitters=""), seed=6)
    (ma, va, da), (mb, vb, db) = dim, ref
    assert not ztest(ma, mb, vb, va, alpha=0.01, reference_dof=db, candidate_dof=da).passed


def test_proxies_are_invisible_to_camera_and_shadow_rays(mi):
    """A fabric with no visible layer around the sphere: identical (statistically) to no fabric."""
    ref = rendered(mi, scene_xml(EMITTERS + OBJECTS, '<integrator type="path"/>', res=(40, 30), emitters=""), seed=7)
    ours = rendered(mi, scene_xml(EMITTERS + OBJECTS + HIDDEN_FABRIC, '<integrator type="fabric_path"/>',
                                  res=(40, 30), emitters=""), seed=8)
    assert_same(ours, ref)


def test_yarns_cast_shadows_and_are_seen(mi):
    """A swatch above the floor under a point light darkens the floor below it."""
    fab = fabric_xml({"warp.count": 8, "weft.count": 8, "warp.spacing": 0.4, "weft.spacing": 0.4},
                     {"a": {"radius_width": 0.19, "radius_height": 0.1}},
                     to_world='<transform name="to_world"><translate z="0.6"/></transform>')
    light = '<emitter type="point"><point name="position" x="0" y="0" z="4"/><rgb name="intensity" value="20"/></emitter>'
    floor = '''<shape type="rectangle"><transform name="to_world"><scale value="4"/></transform>
      <bsdf type="diffuse"/></shape>'''
    # camera looks at the floor from below the swatch's level, sideways, so it sees the shadow
    xml = scene_xml(fab + floor, '<integrator type="fabric_path"><integer name="max_depth" value="2"/></integrator>',
                    res=(48, 32), spp=16, origin="0, -5, 0.3", target="0, 0, 0", fov=50, emitters=light)
    scene = mi.load_string(xml)
    img = np.array(mi.render(scene, seed=0))
    no_fab = np.array(mi.render(mi.load_string(xml.replace(fab, "")), seed=0))
    lum, lum0 = img[..., :3].mean(-1), no_fab[..., :3].mean(-1)
    comp = img[..., 8]                           # component AOV (R, G, B, depth, nx, ny, nz, yarn, comp, steps)
    floor_px = (comp == 0) & (lum0 > 0)
    assert (comp > 0).mean() > 0.05              # the yarns are visible
    # directly below the swatch (centre of the image's lower half) the floor is in shadow
    h, w = lum.shape
    centre = floor_px[h // 2:, w // 3: 2 * w // 3]
    assert lum[h // 2:, w // 3: 2 * w // 3][centre].mean() < 0.8 * lum0[h // 2:, w // 3: 2 * w // 3][centre].mean()


def test_several_fabrics_each_with_its_transform(mi):
    a = fabric_xml({}, fid="left", to_world='<transform name="to_world"><translate x="-1.8"/></transform>')
    b = fabric_xml({"weave": "plain"}, {"b": {"radius_width": 0.15, "radius_height": 0.1, "fibres": 5,
                                          "fibre_twist": 2.0}},
                   fid="right", to_world='<transform name="to_world"><rotate z="1" angle="45"/><translate x="1.8"/></transform>')
    b = b.replace('value="a"', 'value="b"')
    xml = scene_xml(a + b, res=(64, 24), spp=1, origin="0, -4, 3", fov=65)
    img = np.array(mi.render(mi.load_string(xml)))
    comp = img[..., 8]
    assert (comp[:, :24] > 0).mean() > 0.05 and (comp[:, 40:] > 0).mean() > 0.05
    assert (comp[:, 30:34] == 0).all()           # nothing between the two swatches
    assert np.isfinite(img).all()


def test_aov_channels(mi):
    xml = scene_xml(fabric_xml({}), res=(24, 24), spp=2, origin="0, -0.2, 3")
    scene = mi.load_string(xml)
    img = np.array(mi.render(scene))
    assert img.shape[-1] == 3 + 7
    depth, n, yarn, comp, steps = img[..., 3], img[..., 4:7], img[..., 7], img[..., 8], img[..., 9]
    yarn_px = comp > 0.99
    assert yarn_px.mean() > 0.3
    assert np.all((depth[yarn_px] > 2.6) & (depth[yarn_px] < 3.4))   # camera 3 mm above a 2 mm swatch
    assert np.all(steps[yarn_px] >= 1)
    assert np.all(yarn[~(comp > 0)] <= -0.99)
    # normals are film-filtered (averaged over a pixel's samples): unit length away from edges
    assert np.median(np.abs(np.linalg.norm(n[yarn_px], axis=-1) - 1)) < 0.01


def test_another_integrator_is_warned_about_the_proxy(mi):
    """Rendered by Mitsuba's ``path`` a fabric would show as its proxy box: a FabricWarning names
    the fabric and ``fabric_path``. Rendered by ``fabric_path``, nothing is said."""
    text = scene_xml(fabric_xml({}, fid="swatch"), res=(8, 6), spp=1)
    own = mi.load_string(text)
    with warnings.catch_warnings():
        warnings.simplefilter("error", FabricWarning)
        np.array(mi.render(own))
    foreign = mi.load_string(text.replace('<integrator type="fabric_path"/>', '<integrator type="path"/>'))
    with pytest.warns(FabricWarning, match=r'swatch: .*other than .fabric_path.*<integrator type="fabric_path">'):
        np.array(mi.render(foreign))
