"""Top-view scenes for technique tests: an orthographic camera straight down with one pixel per
crossing, so pixel_centre_aovs' yarn_index is the yarn seen on the face at each crossing centre."""
from __future__ import annotations

import numpy as np

from scene_helpers import fabric_xml


def top_view_xml(n_ends, n_picks, params: dict, yarns: dict | None = None, s_warp=0.5, s_weft=0.5,
                 integrator='<integrator type="fabric_path"/>') -> str:
    """Scene XML: a fabric of n_ends x n_picks seen from +z by an orthographic camera whose pixel
    (column c, row r) centre lies on the crossing of end c and pick n_picks - 1 - r."""
    X = n_ends * s_warp
    p = {"warp.count": n_ends, "warp.spacing": s_warp, "weft.count": n_picks, "weft.spacing": s_weft}
    p.update(params)
    fab = fabric_xml(p, yarns)
    # Mitsuba's orthographic film spans [-sx, sx] x [-sy H/W, sy H/W]
    sx, sy = 0.5 * X, 0.5 * n_ends * s_weft
    return f'''<scene version="3.0.0">
{integrator}
<sensor type="orthographic">
  <transform name="to_world"><lookat origin="0, 0, 20" target="0, 0, 0" up="0, 1, 0"/><scale x="{sx!r}" y="{sy!r}"/></transform>
  <sampler type="independent"><integer name="sample_count" value="1"/></sampler>
  <film type="hdrfilm"><integer name="width" value="{n_ends}"/><integer name="height" value="{n_picks}"/>
    <rfilter type="box"/></film>
</sensor>
{fab}
</scene>'''


def top_indices(mi, xml: str, tmp_path=None) -> np.ndarray:
    """yarn_index at every crossing centre as an int array (n_picks, n_ends), row 0 = pick 0."""
    from mitsuba_fabric.jobs.render import load_scene, pixel_centre_aovs
    if tmp_path is not None:
        path = tmp_path / "top.xml"
        path.write_text(xml)
        scene = load_scene(str(path))
    else:
        scene = mi.load_string(xml)
    aov = pixel_centre_aovs(scene)
    return np.rint(aov["yarn_index"][::-1]).astype(np.int64)


def ground_top(W_full: np.ndarray) -> np.ndarray:
    """Yarn index on top of a plain two-layer fabric whose per-crossing weave is W_full (picks, ends)."""
    n_picks, n_ends = W_full.shape
    i, j = np.mgrid[0:n_picks, 0:n_ends]
    return np.where(W_full == 1, j, n_ends + i)
