"""mitsuba-fabric: physically based reference renderer for woven fabrics at yarn and fibre level.

Usage::

    import mitsuba as mi                 # in either order: an installed start-up hook selects the LLVM
    import mitsuba_fabric as mf
    mi = mf.set_variant("llvm_ad_rgb")   # = mi.set_variant(...) + registers every plugin for it
    scene = mi.load_file("scenes/default.xml")

``set_variant`` may be called again with another variant; plugins are registered once per variant.

Layout, in data-flow order; each layer imports only from the layers above it in this list
(``tests/test_import_graph.py`` checks it):

* ``_llvm`` -- finds an LLVM >= 16 for Dr.Jit (the start-up hook's code).
* ``model/`` -- plain data, no Mitsuba or Dr.Jit: ``errors`` (FabricError), ``yarn_type``
  (YarnType, component codes), ``description`` (Layer, Levels, FabricDescription), ``pattern``
  (FabricPattern and the technique engine), ``weave/`` (named weaves, weave files, technique data),
  ``params`` (parse_fabric and the validation helpers), ``settings`` (TracerSettings).
* ``imageio`` (EXR/PNG), ``oracle/`` (image comparison metrics and Z-tests) -- numpy only.
* ``variant`` -- the per-variant class factory.
* ``field/`` -- Dr.Jit distance fields: ``sdf`` (operator catalogue), ``yarn``, ``fabric``.
* ``tracing/`` -- ``sphere_trace``, ``scene_tracer`` (ray queries through fabric proxies),
  ``registry`` (fabric instances of loaded scenes).
* ``plugins/`` -- Mitsuba plugins: ``shape`` (``fabric``), ``integrator`` (``fabric_path``),
  ``bsdfs/`` (``yarn``, ``metal_cover``, shared lobes, IOR data), ``create`` (plugin instantiation).
* this package face -- ``set_variant`` / ``register``.
* ``jobs/`` -- ``render`` (the scene loader, multi-pass rendering, pixel-centre AOVs, versions),
  ``reference/`` (catalogue, generate, regression, convergence, stability, stats, scene edits),
  ``bsdf_preview``, ``arguments`` (command-line argument types).
* ``cli`` -- ``mitsuba-fabric`` and its sub-commands.
"""
from __future__ import annotations

import importlib.util
import sys

from . import _llvm
from .model.errors import FabricError

_LLVM_PATH = _llvm.configure()

__version__ = "0.1.0"

_registered: set[str] = set()


def _check_llvm_backend(variant: str) -> None:
    if not variant.startswith("llvm_"):
        return
    import drjit as dr
    major = dr.detail.llvm_version()[0]
    if major < _llvm.MIN_LLVM_MAJOR:
        raise RuntimeError(f"Dr.Jit loaded LLVM {major}, which is too old. " + _llvm.INSTALL_HINT
                           + " If you imported drjit/mitsuba before mitsuba_fabric, import mitsuba_fabric first.")


def set_variant(variant: str):
    """Select a Mitsuba variant and register all mitsuba-fabric plugins for it. Returns the mitsuba module."""
    import mitsuba as mi
    if variant not in mi.variants():
        raise FabricError(f"unknown variant '{variant}'; available: {', '.join(mi.variants())}")
    if variant.startswith("llvm_"):
        import drjit as dr
        if not dr.has_backend(dr.JitBackend.LLVM):
            raise RuntimeError("Dr.Jit's LLVM backend is unavailable. " + _llvm.INSTALL_HINT)
    mi.set_variant(variant)
    _check_llvm_backend(variant)
    register()
    return mi


def register() -> None:
    """Register every plugin for the currently selected Mitsuba variant (idempotent)."""
    import mitsuba as mi
    variant = mi.variant()
    if variant is None:
        raise RuntimeError("select a variant first: mitsuba_fabric.set_variant('llvm_ad_rgb')")
    if variant in _registered:
        return
    from .plugins import register_all
    register_all()
    _registered.add(variant)


def _on_variant_change(old, new) -> None:
    """Mitsuba's variant callback: register the plugins for every variant ``mi.set_variant`` selects."""
    if new is None or new in _registered:
        return
    try:
        _check_llvm_backend(new)
    except RuntimeError:
        return                  # no usable LLVM: set_variant / register say what to install
    register()


def _hook_variants() -> None:
    import mitsuba as mi
    mi.detail.add_variant_callback(_on_variant_change)
    if mi.variant() is not None:
        _on_variant_change(None, mi.variant())


class _AfterMitsubaImport:
    """Import hook: once ``mitsuba`` is imported (now or later), install the variant callback.
    Importing this package does not import Mitsuba itself (the plain-data layers need none)."""

    def find_spec(self, name, path=None, target=None):
        if name != "mitsuba":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.loader is not None:
            exec_module = spec.loader.exec_module

            def exec_then_hook(module):
                exec_module(module)
                _hook_variants()
            spec.loader.exec_module = exec_then_hook
        return spec


def default_variant() -> str:
    """cuda_ad_rgb when a CUDA device is usable, else llvm_ad_rgb."""
    import drjit as dr
    try:
        if dr.has_backend(dr.JitBackend.CUDA):
            return "cuda_ad_rgb"
    except Exception:
        pass
    return "llvm_ad_rgb"


if "mitsuba" in sys.modules:
    _hook_variants()
else:
    sys.meta_path.insert(0, _AfterMitsubaImport())
