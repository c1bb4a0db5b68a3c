"""What the real-time port takes from a loaded Mitsuba scene: the perspective sensor, the
emitters, the native rectangles (boards) with diffuse BSDFs, and every fabric with its yarn /
metal_cover BSDF parameters. Plain Python data (numbers, lists), so the same description feeds
the headless renderer and the WebGL viewer.

Supported (anything else is refused with one line naming it):

* sensor ``perspective`` (``fov`` on any axis is converted to the horizontal one by Mitsuba);
* emitters ``point``, ``directional``, ``spot``, ``constant`` and ``envmap`` (its mean radiance,
  used as a constant ambient), and ``area`` emitters on rectangles (sampled over their area);
* native shapes: ``rectangle`` with a ``diffuse`` (or any BSDF exposing ``reflectance``) BSDF;
* fabric BSDFs ``yarn`` (both modes are rendered with the surface model, see
  :mod:`mitsuba_fabric.realtime.shading`) and ``metal_cover``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .. import FabricError


def _mat(t) -> np.ndarray:
    m = np.array(t.matrix, dtype=np.float64)
    if m.ndim == 3:
        m = m[..., 0] if m.shape[-1] == 1 else m[0]
    return m.reshape(4, 4)


def _scalar(v) -> float:
    """A Python float of a number or of a one-element (opaque) Dr.Jit value."""
    return float(np.array(v, dtype=np.float64).ravel()[0])


def _rgb(v) -> list[float]:
    a = np.array(v, dtype=np.float64).ravel()
    if a.size == 1:
        a = np.repeat(a, 3)
    return [float(x) for x in a[:3]]


@dataclass
class Camera:
    to_world: list          # 4x4 row-major
    fov_x: float            # degrees
    width: int
    height: int


@dataclass
class Light:
    kind: str               # point | directional | spot
    position: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    direction: list = field(default_factory=lambda: [0.0, 0.0, -1.0])   # travel direction
    value: list = field(default_factory=lambda: [0.0, 0.0, 0.0])        # intensity or irradiance
    cos_cutoff: float = -1.0
    cos_beam: float = -1.0
    axes: list = field(default_factory=list)   # area: the rectangle's two half-side vectors

    def intensity_scale(self) -> float:
        """The area's factor from radiance to the far-field intensity L A cos (1 for delta lights)."""
        if self.kind != "area":
            return 1.0
        return float(4.0 * np.linalg.norm(np.cross(self.axes[0], self.axes[1])))


@dataclass
class Rect:
    to_world: list
    reflectance: list


@dataclass
class BSDFParams:
    """One BSDF in the shader's table (kind 0 = yarn surface, 1 = metal_cover, 2 = diffuse,
    3 = yarn fibre mode: hair lobes + metal GGX)."""
    kind: int
    rho: list                # yarn reflectance / metal_cover dielectric reflectance / diffuse
    metallicity: float = 0.0
    alpha_u: float = 0.3
    alpha_v: float = 0.3
    eta: float = 1.55
    albedo: list = field(default_factory=list)      # E(sqrt(cos)) on 64 nodes (phi-averaged)
    e_avg: float = 0.0
    conductors: list = field(default_factory=list)   # [(weight, eta rgb, k rgb, tint rgb)]
    # fibre mode (hair.cpp's derived constants): absorption per fibre radius, longitudinal
    # variance v0 of R, logistic scale s, sin / cos of 2^k times the cuticle tilt (k = 0, 1, 2)
    sigma_a: list = field(default_factory=list)
    hair_v: float = 0.0
    hair_s: float = 0.0
    tilt_sin: list = field(default_factory=list)
    tilt_cos: list = field(default_factory=list)
    fibre_albedo: list = field(default_factory=list)  # rgb on FIBRE_ALBEDO_NODES, row = sqrt(cos)


@dataclass
class FabricData:
    inst: object             # FabricInstance
    to_world: list
    fibre_bsdf: list         # per yarn type: index into the BSDF table
    cover_bsdf: list


@dataclass
class SceneData:
    camera: Camera
    lights: list
    ambient: list
    rects: list
    fabrics: list
    bsdfs: list
    footprint: float
    hit_threshold: float
    max_steps: int
    relaxation: float
    max_depth: int = 2       # the integrator's path length (2: direct light only; -1: unbounded)


def bsdf_params(b) -> BSDFParams:
    import mitsuba as mi
    cls = b.class_name() if hasattr(b, "class_name") else type(b).__name__
    if hasattr(b, "conductors"):           # metal_cover
        conds = []
        for w, c in b.conductors:
            p = mi.traverse(c)
            conds.append((_scalar(w), _rgb(p["eta.value"]), _rgb(p["k.value"]),
                          _rgb(p["specular_reflectance.value"])))
        alb = b.albedo
        return BSDFParams(1, _rgb(mi.traverse(b.dielectric_reflectance)["value"])
                          if hasattr(b.dielectric_reflectance, "eval") else [0.5] * 3,
                          float(b.m), float(b.alpha_u), float(b.alpha_v), float(b.dielectric_eta),
                          _albedo_nodes(alb), float(alb.e_avg) if alb is not None else 0.0, conds)
    if hasattr(b, "mode") and hasattr(b, "alpha_u"):   # yarn
        rho = _rgb(mi.traverse(b.reflectance)["value"])
        alb = getattr(b, "albedo", None)
        if alb is None and b.m < 1.0:
            from ..plugins.bsdfs.lobes import SpecularAlbedo
            alb = SpecularAlbedo(b.eta, b.alpha_u, b.alpha_v)
        p = BSDFParams(0, rho, float(b.m), float(b.alpha_u), float(b.alpha_v), float(b.eta),
                       _albedo_nodes(alb), float(alb.e_avg) if alb is not None else 0.0)
        if b.mode == "fibre":
            _fibre_params(p, b, rho)
        return p
    params = mi.traverse(b)
    for key in ("reflectance.value", "diffuse_reflectance.value"):
        if key in params:
            return BSDFParams(2, _rgb(params[key]))
    raise FabricError(f"realtime: BSDF {cls} is not supported (use diffuse, yarn or metal_cover)")


def _fibre_params(p: BSDFParams, b, rho) -> None:
    """The hair lobes' constants, derived from the yarn BSDF exactly as Mitsuba's hair.cpp does."""
    import math
    import mitsuba as mi
    from ..optics import hair
    from ..plugins.bsdfs.yarn import _SigmaAImpl
    p.kind = 3
    sa = b.sigma_a
    if hasattr(sa, "inv_poly"):          # derived from the colour (Chiang et al. eq. 9)
        p.sigma_a = [(math.log(min(max(c, _SigmaAImpl.A_MIN), 1.0)) * sa.inv_poly) ** 2 for c in rho]
    else:
        params = mi.traverse(sa)
        key = next((k for k in params.keys() if k.endswith("value")), None)
        if key is None:
            raise FabricError("realtime: a spatially varying yarn sigma_a is not supported")
        p.sigma_a = _rgb(params[key])
    p.hair_v, p.hair_s, p.tilt_sin, p.tilt_cos = hair.constants(
        float(b.hair_roughness), float(b.azimuthal_roughness), float(b.scale_tilt))
    p.fibre_albedo = _fibre_albedo(b)


#: (sqrt(cos theta_i), phi_i) nodes of the fibre mode's front-hemisphere albedo table, and the
#: (cos theta_o, phi_o) midpoint grid it is integrated on (fine enough for the narrowest R lobe
#: the hair roughness clamp allows at the shader's resolution of a few degrees)
FIBRE_ALBEDO_NODES = (16, 32)
FIBRE_ALBEDO_GRID = (48, 96)


def _fibre_albedo(b) -> list:
    """The reference BSDF's own albedo into the front hemisphere (wo.z > 0), where the yarn's
    body does not shadow the scattered light: integral of eval(wi, wo) over wo.z > 0."""
    import math
    import drjit as dr
    import mitsuba as mi
    nu, nv = FIBRE_ALBEDO_NODES
    gc, gp = FIBRE_ALBEDO_GRID
    iu, iv = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    ct_i = np.clip((iu / (nu - 1)) ** 2, 1e-3, 1.0).ravel()
    ph_i = (2 * math.pi * iv / nv).ravel()
    kc, kp = np.meshgrid((np.arange(gc) + 0.5) / gc, 2 * math.pi * (np.arange(gp) + 0.5) / gp, indexing="ij")
    ct_o, ph_o = kc.ravel(), kp.ravel()
    ni, no = len(ct_i), len(ct_o)
    I, O = np.repeat(np.arange(ni), no), np.tile(np.arange(no), ni)
    st_i, st_o = np.sqrt(1 - ct_i ** 2), np.sqrt(1 - ct_o ** 2)
    wi = mi.Vector3f(st_i[I] * np.cos(ph_i[I]), st_i[I] * np.sin(ph_i[I]), ct_i[I])
    wo = mi.Vector3f(st_o[O] * np.cos(ph_o[O]), st_o[O] * np.sin(ph_o[O]), ct_o[O])
    si = dr.zeros(mi.SurfaceInteraction3f, ni * no)
    si.sh_frame = mi.Frame3f(mi.Vector3f(1, 0, 0), mi.Vector3f(0, 1, 0), mi.Vector3f(0, 0, 1))
    si.n = mi.Normal3f(0, 0, 1)
    si.wi = wi
    v = b.eval(mi.BSDFContext(), si, wo)
    dr.eval(v)                      # one kernel for the three channels
    rgb = np.stack([np.array(v.x), np.array(v.y), np.array(v.z)], -1).reshape(ni, no, 3)
    alb = rgb.sum(1) * (1.0 / gc) * (2 * math.pi / gp)
    return [float(x) for x in alb.ravel()]


def _albedo_nodes(alb) -> list:
    if alb is None:
        return [0.0] * 64
    t = np.asarray(alb.table_np, np.float64)
    return [float(x) for x in t.mean(axis=1)]


def extract(scene) -> SceneData:
    import mitsuba as mi
    from ..tracing.registry import fabrics_in, shape_key

    sensors = scene.sensors()
    if not sensors:
        raise FabricError("realtime: the scene has no sensor")
    sensor = sensors[0]
    if "Perspective" not in sensor.class_name() and "Projective" not in sensor.class_name():
        raise FabricError(f"realtime: sensor {sensor.class_name()} is not supported (perspective only)")
    sp = mi.traverse(sensor)
    w, h = (int(x) for x in sensor.film().crop_size())
    cam = Camera(_mat(sp["to_world"]).tolist(), float(np.array(sp["x_fov"]).ravel()[0]), w, h)

    bsdfs: list[BSDFParams] = []
    keys: dict[int, int] = {}

    def bsdf_index(b):
        k = id(b)
        if k not in keys:
            keys[k] = len(bsdfs)
            bsdfs.append(bsdf_params(b))
        return keys[k]

    lights, ambient, rects = [], [0.0, 0.0, 0.0], []
    for e in scene.emitters():
        name = e.class_name()
        p = mi.traverse(e)
        if name == "PointLight":
            lights.append(Light("point", position=_rgb(p["position"]), value=_rgb(p["intensity.value"])))
        elif name == "DirectionalEmitter":
            m = _mat(p["to_world"])
            d = m[:3, 2] / np.linalg.norm(m[:3, 2])
            lights.append(Light("directional", direction=d.tolist(), value=_rgb(p["irradiance.value"])))
        elif name == "SpotLight":
            m = _mat(p["to_world"])
            d = m[:3, 2] / np.linalg.norm(m[:3, 2])
            cutoff = math.radians(float(e.m_cutoff_angle)) if hasattr(e, "m_cutoff_angle") else math.radians(20.0)
            beam = math.radians(float(e.m_beam_width)) if hasattr(e, "m_beam_width") else 0.75 * cutoff
            for key in ("cutoff_angle", "beam_width"):
                if key in p:
                    if key == "cutoff_angle":
                        cutoff = math.radians(float(np.array(p[key]).ravel()[0]))
                    else:
                        beam = math.radians(float(np.array(p[key]).ravel()[0]))
            lights.append(Light("spot", position=m[:3, 3].tolist(), direction=d.tolist(),
                                value=_rgb(p["intensity.value"]), cos_cutoff=math.cos(cutoff),
                                cos_beam=math.cos(beam)))
        elif name == "ConstantBackgroundEmitter":
            ambient = [a + b for a, b in zip(ambient, _rgb(p["radiance.value"]))]
        elif name == "EnvironmentMapEmitter":
            data = np.array(p["data"], dtype=np.float64)
            scale = float(np.array(p["scale"]).ravel()[0]) if "scale" in p else 1.0
            mean = data.reshape(-1, data.shape[-1])[:, :3].mean(axis=0) * scale
            ambient = [a + float(b) for a, b in zip(ambient, mean)]
        elif name == "AreaLight":
            shape = next((sh for sh in scene.shapes() if sh.is_emitter() and
                          (sh.emitter() is e or sh.emitter().ptr == e.ptr)), None)
            if shape is None or shape.class_name() != "Rectangle":
                raise FabricError("realtime: area emitters are supported on rectangles only")
            m = _mat(mi.traverse(shape)["to_world"])
            ex, ey = m[:3, 0], m[:3, 1]
            n = np.cross(ex, ey)
            n = n / np.linalg.norm(n)
            # the rectangle spans centre +- ex +- ey and emits radiance L from its +n side
            lights.append(Light("area", position=m[:3, 3].tolist(), direction=n.tolist(),
                                value=_rgb(p["radiance.value"]), axes=[ex.tolist(), ey.tolist()]))
        else:
            raise FabricError(f"realtime: emitter {name} is not supported "
                              "(point, directional, spot, constant, envmap, area on a rectangle)")

    fabrics = fabrics_in(scene)
    proxies = {id(f.proxy) for f in fabrics}
    proxy_keys = {shape_key(f.proxy) for f in fabrics}
    for s in scene.shapes():
        if shape_key(s) in proxy_keys:
            continue
        name = s.class_name()
        if name != "Rectangle":
            raise FabricError(f"realtime: native shape {name} is not supported (rectangle only)")
        if s.is_emitter():
            continue                        # an area light: drawn as a light, not a surface
        b = bsdf_params(s.bsdf())
        rects.append(Rect(_mat(mi.traverse(s)["to_world"]).tolist(), b.rho))
    del proxies

    fdata = []
    for f in fabrics:
        fib = [bsdf_index(b) for b in f.fibre_bsdfs]
        cov = [bsdf_index(c) if c is not None else fib[i] for i, c in enumerate(f.cover_bsdfs)]
        fdata.append(FabricData(f, _mat(f.to_world).tolist(), fib, cov))

    from ..plugins.integrator import tracer_settings
    st = tracer_settings(scene)
    depth = getattr(scene.integrator(), "max_depth", 2)
    depth = 2 ** 31 - 1 if depth < 0 or depth >= 0xFFFFFFFF else int(depth)
    return SceneData(cam, lights, ambient, rects, fdata, bsdfs, float(st.footprint), float(st.hit_threshold),
                     int(st.max_steps), float(st.relaxation), depth)


def load(scene_path, resolution=None, defines=()):
    """Load a scene file (``defines``: NAME=VALUE parameters) and extract the port's data."""
    import mitsuba_fabric as mf
    from ..jobs import render as R
    mf.set_variant("llvm_ad_rgb")
    from ..jobs.arguments import scene_defines
    try:
        params = scene_defines(list(defines))
    except ValueError as e:
        raise FabricError(str(e)) from None
    scene = R.load_scene(scene_path, resolution, **params)
    return scene, extract(scene)
