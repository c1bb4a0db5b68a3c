"""An independent geometry truth through the whole integrator: a straight, untwisted, round yarn of
one fibre (no crimp, no compression) is a cylinder, so ``fabric`` + ``fabric_path`` must render it
as Mitsuba renders its native ``cylinder`` (same BSDF, lights, camera), judged by the multi-scale
Z-test; the same yarn 1 % thicker is flagged. The truth shares no code with the field: Mitsuba
intersects its cylinder analytically and shades it with its own normals."""
from __future__ import annotations

import numpy as np

from mitsuba_fabric.jobs.render import render_passes
from mitsuba_fabric.oracle.multiscale import multiscale_ztest, summary_line
from scene_helpers import scene_xml

RADIUS = 0.3                  # mm
LENGTH = 20.0                 # mm: the yarn's cut ends (and the cylinder's open ones) lie far outside the view
SPP, PASSES = 256, 16

EMITTERS = """<emitter type="constant"><rgb name="radiance" value="0.3"/></emitter>
<emitter type="point"><point name="position" x="2.5" y="0" z="1.2"/><rgb name="intensity" value="6"/></emitter>
<shape type="rectangle"><transform name="to_world"><scale value="4"/><translate z="-0.8"/></transform>
  <bsdf type="diffuse"><rgb name="reflectance" value="0.2"/></bsdf></shape>"""

CYLINDER = f"""<shape type="cylinder"><float name="radius" value="{RADIUS}"/>
  <point name="p0" x="0" y="{-LENGTH / 2}" z="0"/><point name="p1" x="0" y="{LENGTH / 2}" z="0"/>
  <bsdf type="diffuse"><rgb name="reflectance" value="0.7, 0.5, 0.3"/></bsdf></shape>"""

# one warp end along y; the hidden weft only sets its length (count x spacing)
FABRIC = """<shape type="fabric">
  <integer name="warp.count" value="1"/><float name="warp.spacing" value="1"/><string name="warp.yarns" value="c"/>
  <integer name="weft.count" value="40"/><float name="weft.spacing" value="{spacing}"/><string name="weft.yarns" value="c"/>
  <boolean name="weft.visible" value="false"/><float name="crimp" value="0"/>
  <float name="c.radius_width" value="{radius}"/><float name="c.radius_height" value="{radius}"/>
  <bsdf type="diffuse" name="c.bsdf"><rgb name="reflectance" value="0.7, 0.5, 0.3"/></bsdf>
</shape>"""


def _render(mi, integrator, yarn, seed):
    xml = scene_xml(yarn, f'<integrator type="{integrator}"><integer name="max_depth" value="3"/></integrator>',
                    res=(64, 48), spp=SPP, origin="2.6, 0, 0.8", fov=22, emitters=EMITTERS)
    scene = mi.load_string(xml)
    r = render_passes(scene, SPP, PASSES, seed, progress=False)
    return r.rgb, r.variance[..., :3]


def _judge(candidate, truth):
    (c, cv), (t, tv) = candidate, truth
    return multiscale_ztest(c, t, tv, PASSES - 1, cv, PASSES - 1, alpha=0.01, sample_count=SPP)


def test_a_round_yarn_is_mitsubas_cylinder(mi):
    truth = _render(mi, "path", CYLINDER, seed=1)
    yarn = _render(mi, "fabric_path", FABRIC.format(spacing=LENGTH / 40, radius=RADIUS), seed=2)
    assert truth[0].mean() > 0.05 and np.abs(yarn[0] - truth[0]).max() > 0   # lit, and two renders
    honest = _judge(yarn, truth)
    assert honest["passed"], summary_line(honest)
    # the planted defect: the yarn 1 % thicker than the cylinder
    thick = _render(mi, "fabric_path", FABRIC.format(spacing=LENGTH / 40, radius=1.01 * RADIUS), seed=2)
    flagged = _judge(thick, truth)
    assert not flagged["passed"], summary_line(flagged)
