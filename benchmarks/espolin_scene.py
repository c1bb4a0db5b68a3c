"""The benchmark fabrics of ``fabric_scale.py`` and ``flagship.py``: masks and scene text (and the
process memory reading both report).

``satin`` -- an 8-end satin (step 3), silk warp (2 plies x 7 fibres), weft ``silk silk silk
gilt`` (every fourth pick a metallic-cover yarn), no masks. ``espolin`` -- the same yarns as a
damask ground (the satin inverted outside a background mask) with two brocaded zones, ``ring``
(7-fibre yarns) and ``dot`` (5-fibre yarns under a metallic cover), all three masks one pixel
per crossing (``mask_fit`` exact), drawn procedurally at the fabric's size.

The fabric is centred on the origin in the z = 0 plane; crossing (end j, pick i) lies at
x = -X/2 + (j + 1/2) WARP_SPACING, y = -Y/2 + (i + 1/2) WEFT_SPACING.
"""
from __future__ import annotations

import os

WARP_SPACING = 0.1      # mm between ends
WEFT_SPACING = 0.15     # mm between picks


def extent(n_ends: int, n_picks: int) -> tuple[float, float]:
    """Width (warp direction, x) and height (y) of the fabric in mm."""
    return n_ends * WARP_SPACING, n_picks * WEFT_SPACING


def mask_period(n_ends: int, n_picks: int) -> float:
    """Repeat of the mask motifs, in crossings (four motifs across the shorter side)."""
    return max(16.0, min(n_ends, n_picks) / 4.0)


def masks(n_ends: int, n_picks: int) -> dict:
    """Boolean (n_picks, n_ends) arrays, row i = pick i: ``bg`` (outside a lattice of lozenges,
    the figure), ``ring`` and ``dot`` (rings and dots centred on the lattice's nodes, outside the
    figure)."""
    import numpy as np
    i = np.arange(n_picks, dtype=np.float32)[:, None]
    j = np.arange(n_ends, dtype=np.float32)[None, :]
    period = mask_period(n_ends, n_picks)
    u = (j % period) / period - 0.5
    v = (i % period) / period - 0.5
    figure = np.abs(u) + np.abs(v) <= 0.35
    r = np.hypot(((j + period / 2) % period) / period - 0.5, ((i + period / 2) % period) / period - 0.5)
    ring = (r <= 0.3) & (r >= 0.18)
    dot = r <= 0.1
    return {"bg": ~figure, "ring": ring & ~figure, "dot": dot & ~figure}


def dot_centres(n_ends: int, n_picks: int) -> tuple[list[tuple[float, float]], float]:
    """Centres (j, i) of the ``dot`` zones (the lattice's nodes, in crossings) and their radius (in
    crossings, along either axis), as drawn by :func:`masks`."""
    period = mask_period(n_ends, n_picks)
    nodes = [(a * period, b * period) for a in range(int(n_ends // period) + 1)
             for b in range(int(n_picks // period) + 1)]
    return [(j, i) for j, i in nodes if j < n_ends and i < n_picks], 0.1 * period


def crossing_position(n_ends: int, n_picks: int, j: float, i: float) -> tuple[float, float]:
    """(x, y) in mm of crossing (end j, pick i)."""
    X, Y = extent(n_ends, n_picks)
    return -0.5 * X + (j + 0.5) * WARP_SPACING, -0.5 * Y + (i + 0.5) * WEFT_SPACING


def draw_masks(folder, n_ends, n_picks):
    """Write bg.png, ring.png and dot.png (white = in the mask; the image's top row is the last
    pick) into ``folder``; returns their names."""
    import numpy as np
    from PIL import Image
    rows = []
    for name, m in masks(n_ends, n_picks).items():
        Image.fromarray((m[::-1] * np.uint8(255)).astype(np.uint8), mode="L").save(os.path.join(folder, name + ".png"))
        rows.append(name)
    return rows


def shape_xml(n_ends: int, n_picks: int, config: str) -> str:
    """The ``<shape type="fabric">`` of configuration ``satin`` or ``espolin`` (masks bg.png,
    ring.png, dot.png next to the scene file)."""
    tech = ""
    zone_yarns = ""
    if config == "espolin":
        tech = '''<string name="technique" value="espolin"/>
  <string name="background" value="bg.png"/>
  <string name="zones" value="ring dot"/>
  <string name="ring.mask" value="ring.png"/><string name="dot.mask" value="dot.png"/>'''
        zone_yarns = '''<float name="ring.radius_width" value="0.07"/><float name="ring.radius_height" value="0.025"/>
  <integer name="ring.fibres" value="7"/><float name="ring.fibre_twist" value="0.5"/>
  <float name="dot.radius_width" value="0.07"/><float name="dot.radius_height" value="0.025"/>
  <integer name="dot.fibres" value="5"/><float name="dot.cover_bandwidth" value="0.8"/>
  <float name="dot.cover_twist" value="4"/>'''
    return f'''<shape type="fabric">
  <integer name="warp.count" value="{n_ends}"/><float name="warp.spacing" value="{WARP_SPACING}"/><string name="warp.yarns" value="silk"/>
  <integer name="weft.count" value="{n_picks}"/><float name="weft.spacing" value="{WEFT_SPACING}"/><string name="weft.yarns" value="silk silk silk gilt"/>
  <string name="weave" value="satin(n=8, step=3)"/>
  {tech}
  <float name="silk.radius_width" value="0.048"/><float name="silk.radius_height" value="0.025"/>
  <integer name="silk.plies" value="2"/><float name="silk.ply_twist" value="1.5"/>
  <integer name="silk.fibres" value="7"/><float name="silk.fibre_twist" value="-3"/>
  <float name="gilt.radius_width" value="0.06"/><float name="gilt.radius_height" value="0.03"/>
  <integer name="gilt.fibres" value="5"/><float name="gilt.cover_bandwidth" value="0.8"/><float name="gilt.cover_twist" value="6"/>
  {zone_yarns}
</shape>'''


def perspective_xml(origin, target, fov: float = 40.0, fov_axis: str = "x") -> str:
    """The opening of a ``<sensor type="perspective">`` looking from ``origin`` at ``target`` (z up);
    :func:`scene_xml` adds the sampler and film and closes it."""
    o = ", ".join(f"{c:.9g}" for c in origin)
    t = ", ".join(f"{c:.9g}" for c in target)
    return f'''<sensor type="perspective"><float name="fov" value="{fov}"/><string name="fov_axis" value="{fov_axis}"/>
  <transform name="to_world"><lookat origin="{o}" target="{t}" up="0, 0, 1"/></transform>'''


def scene_xml(shape: str, sensor: str, width: int, height: int, spp: int, max_depth: int = 3,
              integrator_params: str = "") -> str:
    """A scene with ``fabric_path`` (AOVs off), the sensor (from :func:`perspective_xml`) with an
    independent sampler and a box-filtered ``width`` x ``height`` film, a constant environment
    (0.5) and a directional light (irradiance 2), and ``shape``."""
    return f'''<scene version="3.0.0">
<integrator type="fabric_path"><integer name="max_depth" value="{max_depth}"/><boolean name="aovs" value="false"/>{integrator_params}</integrator>
{sensor}
  <sampler type="independent"><integer name="sample_count" value="{spp}"/></sampler>
  <film type="hdrfilm"><integer name="width" value="{width}"/><integer name="height" value="{height}"/><rfilter type="box"/></film>
</sensor>
<emitter type="constant"><rgb name="radiance" value="0.5"/></emitter>
<emitter type="directional"><vector name="direction" x="0.3" y="0.4" z="-1"/><rgb name="irradiance" value="2"/></emitter>
{shape}
</scene>'''


def rss_mb() -> float:
    """This process's resident memory now (MB), from /proc/self/status."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")
