"""Section-view scenes for tests: an orthographic camera looking at the cut face of a fabric clipped
along a pick (plane y = c, camera on +y) with one pixel column per end and chosen pixel rows (z)."""
from __future__ import annotations

import numpy as np

from scene_helpers import fabric_xml

CAMERA_DISTANCE = 20.0   # mm from the cut plane


def pick_section_xml(n_ends, n_picks, params: dict, yarns: dict | None, c: float, z_half: float, rows: int,
                     s_warp=0.5, s_weft=0.5) -> str:
    """Fabric cut by ``section = "y=c"`` seen from +y. Pixel column k is centred on end
    ``n_ends - 1 - k`` (the camera looks along -y, so +x runs to the left of the image), row r on
    ``z = z_half - (r + 1/2) * 2 z_half / rows``."""
    X = n_ends * s_warp
    p = {"warp.count": n_ends, "warp.spacing": s_warp, "weft.count": n_picks, "weft.spacing": s_weft}
    p.update(params)
    fab = fabric_xml(p, yarns)
    sx = 0.5 * X
    sy = z_half * n_ends / rows          # orthographic film spans [-sx, sx] x [-sy H/W, sy H/W]
    o = c + CAMERA_DISTANCE
    return f'''<scene version="3.0.0">
<integrator type="fabric_path"/>
<sensor type="orthographic">
  <transform name="to_world"><lookat origin="0, {o!r}, 0" target="0, {c!r}, 0" up="0, 0, 1"/><scale x="{sx!r}" y="{sy!r}"/></transform>
  <sampler type="independent"><integer name="sample_count" value="1"/></sampler>
  <film type="hdrfilm"><integer name="width" value="{n_ends}"/><integer name="height" value="{rows}"/>
    <rfilter type="box"/></film>
</sensor>
{fab}
</scene>'''


def row_heights(z_half: float, rows: int) -> np.ndarray:
    return z_half - (np.arange(rows) + 0.5) * 2.0 * z_half / rows


def section_aovs(mi, xml: str, tmp_path) -> dict[str, np.ndarray]:
    """Pixel-centre AOVs with columns reordered so that column j is end j, and ``origin_y``: where
    the camera rays start (the orthographic sensor starts them at its near clip plane)."""
    from mitsuba_fabric.jobs.render import load_scene, pixel_centre_aovs
    path = tmp_path / "section.xml"
    path.write_text(xml)
    scene = load_scene(str(path))
    aov = {k: v[:, ::-1] for k, v in pixel_centre_aovs(scene).items()}
    ray, _ = scene.sensors()[0].sample_ray_differential(0.0, 0.5, mi.Point2f(0.5, 0.5), mi.Point2f(0.5, 0.5))
    aov["origin_y"] = float(ray.o.y[0])
    return aov
