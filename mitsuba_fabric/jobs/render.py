"""Rendering jobs: scene loading with overrides, multi-pass rendering (progress, per-pixel variance
of the mean) and a pixel-centre AOV pass. Used by the CLI and the reference-image tools."""
from __future__ import annotations

import math
import os
import re
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np

from ..model.errors import FabricError


def _set_int(parent, name, value):
    for el in parent.findall("integer"):
        if el.get("name") == name:
            el.set("value", str(value))
            return
    ET.SubElement(parent, "integer", {"name": name, "value": str(value)})


def load_scene(path: str, resolution: tuple[int, int] | None = None, **defaults):
    """Load a scene XML; ``resolution`` = (width, height) overrides every film's size.
    Raises FabricError with the parser's message on failure."""
    import mitsuba as mi

    if not os.path.isfile(path):
        raise FabricError(f"scene file not found: {path}")
    try:
        tree = ET.parse(path)
    except ET.ParseError as e:
        raise FabricError(f"{path}: malformed XML: {e}") from e
    root = tree.getroot()
    if resolution is not None:
        films = root.iter("film")
        n = 0
        for film in films:
            _set_int(film, "width", resolution[0])
            _set_int(film, "height", resolution[1])
            n += 1
        if n == 0:
            raise FabricError(f"{path}: --resolution given but the scene has no <film>")
        # the XML may take its size from <default> values: those must not win over the override
        for d in root.findall("default"):
            if d.get("name") in ("resx", "resy", "width", "height"):
                d.set("value", str(resolution[0] if d.get("name") in ("resx", "width") else resolution[1]))
    text = ET.tostring(root, encoding="unicode")
    # relative paths in the scene (masks, weave files, textures) resolve against the scene's folder
    resolver = mi.file_resolver()
    scene_dir = os.path.dirname(os.path.abspath(path))
    if scene_dir not in [str(p) for p in resolver]:
        resolver.prepend(scene_dir)
    try:
        params = {k: str(v) for k, v in defaults.items() if v is not None}
        return mi.load_string(text, **params)
    except Exception as e:  # Mitsuba's parser wraps plugin errors in RuntimeError
        raise FabricError(f"{path}: {clean_error(str(e))}") from e


def clean_error(message: str) -> str:
    """Reduce a Mitsuba loader error (which embeds a Python traceback) to its useful lines."""
    where = re.search(r"At [^:]+\(line \d+, col \d+\)", message)
    ours = re.findall(r"(?:FabricError|ValueError|ImageIOError|WeaveError): (.*)", message)
    if ours:
        return (where.group(0) + ": " if where else "") + ours[-1].strip()
    lines = [ln for ln in message.strip().splitlines() if ln.strip()]
    return lines[-1] if lines else message


@dataclass
class RenderResult:
    mean: np.ndarray                 # (H, W, C) film channels averaged over passes
    variance: np.ndarray | None      # (H, W, C) variance of the mean (None for a single pass)
    channels: list[str]
    spp: int
    passes: int
    seconds: float
    pass_seconds: list[float] = field(default_factory=list)

    def layer(self, name: str) -> np.ndarray:
        return self.mean[..., self.channels.index(name)]

    @property
    def rgb(self) -> np.ndarray:
        return self.mean[..., :3]


def film_channels(scene) -> list[str]:
    """Channel names of the film's output tensor (``mi.render`` order)."""
    sensor = scene.sensors()[0]
    integrator = scene.integrator()
    base = ["R", "G", "B"]
    bmp = sensor.film().bitmap()
    names = [bmp.struct_()[i].name for i in range(bmp.channel_count())] if bmp.channel_count() else []
    if names:
        return names
    return base + list(integrator.aov_names())


def render_passes(scene, spp: int, passes: int | None = None, seed: int = 0, progress=True) -> RenderResult:
    """Render ``spp`` samples per pixel in ``passes`` independent passes (different seeds).

    Returns the mean image and the per-pixel variance of that mean, estimated from the spread of
    the pass means: Var[mean] = s^2 / passes with s^2 the unbiased variance of the pass images."""
    import drjit as dr
    import mitsuba as mi

    if spp < 1:
        raise FabricError(f"--spp = {spp}: must be >= 1")
    if passes is None:
        passes = min(spp, 8)
    if passes < 1 or passes > spp:
        raise FabricError(f"--passes = {passes}: must be in [1, spp = {spp}]")
    per_pass = [spp // passes + (1 if k < spp % passes else 0) for k in range(passes)]
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=spp, unit="spp", desc="rendering", leave=True, dynamic_ncols=True)
    acc = acc1 = acc2 = None
    t0 = time.perf_counter()
    times = []
    for k, n in enumerate(per_pass):
        tp = time.perf_counter()
        img = mi.render(scene, spp=n, seed=seed * 100003 + k)
        a = np.array(img, dtype=np.float64)
        times.append(time.perf_counter() - tp)
        w = n / spp
        acc = a * w if acc is None else acc + a * w          # spp-weighted mean
        acc1 = a if acc1 is None else acc1 + a                 # for the spread of the pass means
        acc2 = a * a if acc2 is None else acc2 + a * a
        if bar is not None:
            bar.update(n)
    if bar is not None:
        bar.close()
    seconds = time.perf_counter() - t0
    variance = None
    if passes > 1:
        m = acc1 / passes
        var_pass = (acc2 - passes * np.square(m)) / (passes - 1)   # unbiased variance of a pass
        variance = np.maximum(var_pass, 0.0) / passes              # ... of the mean of the passes
    channels = film_channels(scene)
    if len(channels) != acc.shape[-1]:
        channels = [f"C{i}" for i in range(acc.shape[-1])]
    return RenderResult(acc.astype(np.float32), None if variance is None else variance.astype(np.float32),
                        channels, spp, passes, seconds, times)


def pixel_centre_aovs(scene) -> dict[str, np.ndarray]:
    """One ray through each pixel centre: crisp ``depth``, ``normal``, ``yarn_index``,
    ``component`` and ``sdf_steps`` (no filtering, so ids are never blended)."""
    import drjit as dr
    import mitsuba as mi

    from ..tracing.scene_tracer import SceneTracer
    from ..plugins.shape import fabrics_in

    sensor = scene.sensors()[0]
    film = sensor.film()
    w, h = film.crop_size()
    idx = dr.arange(mi.UInt32, w * h)
    px = mi.Float(idx % w) + 0.5
    py = mi.Float(idx // w) + 0.5
    # the sensor maps position samples in [0, 1]^2 onto the crop window (as mi.render does)
    pos = mi.Point2f(px / w, py / h)
    ray, _ = sensor.sample_ray_differential(0.0, 0.5, pos, mi.Point2f(0.5, 0.5))
    integrator = scene.integrator()
    kw = {}
    for name in ("hit_threshold", "footprint", "max_steps", "relaxation", "max_crossings"):
        if hasattr(integrator, name):
            kw[name] = getattr(integrator, name)
    tracer = SceneTracer(fabrics_in(scene), **kw)
    cone = dr.select(ray.has_differentials, kw.get("footprint", 0.5) * dr.norm(ray.d_x - ray.d), 0.0)
    si, hit = tracer.intersect(scene, mi.Ray3f(ray), mi.Bool(True), cone, coherent=True)
    valid = si.is_valid()
    depth = dr.select(valid, hit.distance, 0.0)
    n = dr.select(valid, si.sh_frame.n, 0.0)
    yarn = dr.select(hit.is_yarn, mi.Float(hit.yarn_index), -1.0)
    comp = mi.Float(hit.component)
    steps = mi.Float(hit.steps)
    dr.eval(depth, n, yarn, comp, steps)

    def img(x):
        return np.array(x, dtype=np.float32).reshape(h, w)

    return {"depth": img(depth),
            "normal": np.stack([img(n.x), img(n.y), img(n.z)], -1),
            "yarn_index": img(yarn), "component": img(comp), "sdf_steps": img(steps)}


def versions() -> dict[str, str]:
    import drjit as dr
    import mitsuba as mi

    from .. import __version__
    return {"mitsuba": mi.__version__, "drjit": dr.__version__, "mitsuba_fabric": __version__}
