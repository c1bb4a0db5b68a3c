"""A fabric's numbers in Mitsuba's parameter interface (``mi.traverse``).

The proxy cube of ``<shape type="fabric" id="swatch">`` carries a ``FabricParameters`` BSDF
(never evaluated: ``fabric_path`` traces the yarns behind the proxy). Traversed, it lists every
number of :mod:`mitsuba_fabric.model.parameters` that the fabric uses, under the scene XML's key,
its placement, and the yarn types' BSDFs as child objects::

    swatch.bsdf.warp.spacing           swatch.bsdf.silk.ply_twist
    swatch.bsdf.to_world               swatch.bsdf.silk.bsdf.reflectance.value

``params.update()`` re-parses the fabric with the changed values (the XML parser's checks and
one-line errors), updates the registered instance and fits the proxy box to the fabric's new
extent and placement. The values reach the kernels as data, so the next render compiles nothing
unless the edit switched a feature on or off (structure). A rejected value leaves the fabric as
it was and the parameter at its previous value.
"""
from __future__ import annotations

import warnings
import weakref

import drjit as dr
import mitsuba as mi
import numpy as np

from ..model.errors import FabricError, FabricWarning
from ..model.parameters import FABRIC, YARN, YARN_FIELDS
from ..model.params import parse_fabric
from ..tracing.registry import in_own_trace
from ..variant import subclass, variant_class
from .create import create_plugin

# the spelling of a layer's spacing the XML may have used instead (exactly one of the two)
_ALTERNATIVES = {"warp.spacing": "warp.density", "weft.spacing": "weft.density"}


def _layer_crimp(desc, layer):
    return layer.crimp if layer.crimp is not None else desc.crimp


#: the effective value of each fabric-level key in a description (None: the fabric has no such part)
_FABRIC_VALUES = {
    "warp.count": lambda d: d.warp.count, "warp.spacing": lambda d: d.warp.spacing,
    "warp.crimp": lambda d: _layer_crimp(d, d.warp), "warp.compression": lambda d: d.warp.compression,
    "warp.z_offset": lambda d: d.warp.z_offset,
    "weft.count": lambda d: d.weft.count, "weft.spacing": lambda d: d.weft.spacing,
    "weft.crimp": lambda d: _layer_crimp(d, d.weft), "weft.compression": lambda d: d.weft.compression,
    "weft.z_offset": lambda d: d.weft.z_offset,
    "crimp": lambda d: d.crimp, "gap": lambda d: d.warp.offset - d.weft.offset,
    "zones.z_offset": lambda d: d.pattern.z_offset if d.pattern is not None and d.pattern.zones else None,
    "binding.ratio": lambda d: d.binding.ratio if d.binding is not None else None,
    "binding.offset": lambda d: d.binding.offset if d.binding is not None else None,
    "binding.z_offset": lambda d: d.binding.z_offset if d.binding is not None else None,
}


def numbers_of(desc) -> dict:
    """Every number of the parameter table that ``desc`` uses: key -> (Parameter, value)."""
    out = {}
    for p in FABRIC:
        v = _FABRIC_VALUES[p.key](desc)
        if v is not None:
            out[p.key] = (p, v)
    for t in desc.yarn_types:
        for p in YARN:
            out[f"{t.name}.{p.key}"] = (p, getattr(t, YARN_FIELDS[p.key]))
    return out


class _FabricParametersImpl:
    """The proxy's BSDF: black (the integrator never shades the proxy), and the fabric's numbers
    in ``traverse`` (see the module docstring)."""

    def __init__(self, props):
        self._base.__init__(self, props)
        self.m_flags = mi.BSDFFlags.Empty
        self.m_components = [self.m_flags]
        self._edit = None
        self._name = "fabric"
        self._warned = False

    def attach(self, edit: "FabricEdit", name: str):
        self._edit = edit
        self._name = name

    def _traced(self):
        """Dr.Jit traces every loaded BSDF for each BSDF call of a render. Traced outside a
        ``fabric_path`` render, this proxy may be in the scene another integrator renders, which
        would show the proxy box instead of the yarns: say so, once per fabric (it cannot be told
        here which scene that render is of, so a warning rather than an error)."""
        if self._warned or in_own_trace():
            return
        self._warned = True
        warnings.warn(FabricWarning(
            f"{self._name}: a BSDF call of an integrator other than 'fabric_path' was traced while this fabric "
            f"is loaded; if that integrator renders this fabric's scene, it draws the fabric's proxy box, "
            f"not its yarns: use <integrator type=\"fabric_path\">"), stacklevel=2)

    def sample(self, ctx, si, sample1, sample2, active=True):
        self._traced()
        return dr.zeros(mi.BSDFSample3f), mi.Spectrum(0.0)

    def eval(self, ctx, si, wo, active=True):
        self._traced()
        return mi.Spectrum(0.0)

    def pdf(self, ctx, si, wo, active=True):
        self._traced()
        return mi.Float(0.0)

    def eval_pdf(self, ctx, si, wo, active=True):
        self._traced()
        return mi.Spectrum(0.0), mi.Float(0.0)

    def traverse(self, callback):
        if self._edit is not None:
            self._edit.traverse(callback)

    def parameters_changed(self, keys):
        if self._edit is not None:
            self._edit.changed()

    def to_string(self):
        return "FabricParameters[]"


def proxy_bsdf_class():
    return variant_class("FabricParameters", lambda: subclass("FabricParameters", _FabricParametersImpl, mi.BSDF))


class FabricEdit:
    """The editable state of one loaded fabric: the XML values it was parsed from, the values
    exposed to ``mi.traverse`` (one-element Dr.Jit arrays; doubles, as the XML parser reads them), and the instance and proxy to update.
    It refers to the instance weakly: the proxy's BSDF owns this state and the instance holds the
    proxy, so a strong reference would be a cycle through C++ that nothing collects."""

    def __init__(self, inst, values: dict, resolve, defaults):
        self._inst = weakref.ref(inst)
        self.values = dict(values)
        self.resolve = resolve
        self.defaults = defaults                     # (type name, "fibre" | "cover") -> BSDF
        self.exposed: dict = {}
        self._unit_cube = np.array(mi.traverse(create_plugin("cube"))["vertex_positions"],
                                   np.float64).reshape(-1, 3)
        self._expose()

    @property
    def inst(self):
        inst = self._inst()
        if inst is None:
            raise FabricError("fabric: its scene was released; traverse a loaded scene")
        return inst

    def _expose(self):
        """(Re)state the fabric's values in the exposed arrays, in place (``mi.traverse`` holds them)."""
        self.numbers = numbers_of(self.inst.desc)
        fresh = {k: (mi.UInt32(int(v)) if p.kind is int else mi.Float64(float(v)))
                 for k, (p, v) in self.numbers.items()}
        fresh["to_world"] = mi.Transform4f(self.inst.to_world)
        for k, v in fresh.items():
            if k in self.exposed:
                mi.set_property(self.exposed[k], v)
            else:
                self.exposed[k] = v

    def traverse(self, callback):
        flags = mi.ParamFlags.NonDifferentiable
        for k, v in self.exposed.items():
            callback.put(k, v, flags)
        for t, fb, cb in zip(self.inst.desc.yarn_types, self.inst.fibre_bsdfs, self.inst.cover_bsdfs):
            callback.put(f"{t.name}.bsdf", fb, mi.ParamFlags.Differentiable)
            if cb is not None:
                callback.put(f"{t.name}.cover_bsdf", cb, mi.ParamFlags.Differentiable)

    def _read(self, key):
        v = self.exposed[key]
        if key == "to_world":
            return np.array(v.matrix, np.float64).reshape(4, 4, -1)[..., 0]
        return int(v[0]) if self.numbers[key][0].kind is int else float(v[0])

    def _current(self, key):
        if key == "to_world":
            return np.array(self.inst.to_world.matrix, np.float64).reshape(4, 4)
        return self.numbers[key][1]

    def changed(self):
        """Re-parse the fabric with the exposed values that differ from the fabric's (Mitsuba
        passes only the last part of a dotted key, so the values are compared instead)."""
        values = dict(self.values)
        edited = False
        for k in self.exposed:
            v = self._read(k)
            if np.array_equal(v, self._current(k)):
                continue
            edited = True
            values[k] = v
            if k in _ALTERNATIVES:
                values.pop(_ALTERNATIVES[k], None)
        if not edited:
            return                                   # a yarn type's BSDF changed: it updates itself
        try:
            self._apply(values)
        except FabricError:
            self._expose()                           # back to the fabric as it still is
            raise
        self.values = values
        self._expose()

    def _apply(self, values):
        desc, fibre_bsdfs, cover_bsdfs, matrix = parse_fabric(
            values, resolve=self.resolve, is_bsdf=lambda obj: isinstance(obj, mi.BSDF))
        inst = self.inst
        inst.desc = desc
        inst.fibre_bsdfs = [fibre_bsdfs.get(t.name) or self.defaults(t.name, "fibre") for t in desc.yarn_types]
        inst.cover_bsdfs = [(cover_bsdfs.get(t.name) or self.defaults(t.name, "cover")) if t.has_cover else None
                            for t in desc.yarn_types]
        inst.to_world = mi.ScalarTransform4f(mi.ScalarMatrix4f(matrix))
        inst.edited()
        self.fit_proxy()

    def fit_proxy(self):
        """Fit the proxy cube to the instance's box and placement."""
        inst = self.inst
        m = np.array(inst.to_world.matrix, np.float64).reshape(4, 4) @ np.diag(list(inst.box_half_extents) + [1.0])
        local = np.c_[self._unit_cube, np.ones(len(self._unit_cube))]
        params = mi.traverse(inst.proxy)
        params["vertex_positions"] = mi.Float((local @ m.T)[:, :3].astype(np.float32).ravel())
        params.update()
        inst.remember_proxy_box()
