"""Fabric BSDFs: ``yarn`` (fibres: surface or hair-based fibre model) and ``metal_cover``
(anisotropic rough conductor for flat gilt/silver/copper strips).

Frame contract: BSDF-local x = ``sh_frame.s`` = fibre tangent / strip direction, z = normal.
``register()`` registers both plugins for the current Mitsuba variant (call it after
``mi.set_variant``; ``mitsuba_fabric.set_variant`` does this through the plugin registry).
"""
from __future__ import annotations

__all__ = ["register", "make_frame", "YarnBSDF", "MetalCoverBSDF", "ior"]

from . import ior  # noqa: F401  (no mitsuba variant needed)


def register() -> None:
    """Register ``yarn`` and ``metal_cover`` for the currently selected variant."""
    import mitsuba as mi
    if mi.variant() is None:
        raise RuntimeError("select a Mitsuba variant before registering the fabric BSDFs")
    from . import metal_cover, yarn
    yarn.register()
    metal_cover.register()


def __getattr__(name):
    # mi.BSDF is variant-specific: these return the class for the *current* variant.
    if name == "YarnBSDF":
        from .yarn import bsdf_class
        return bsdf_class()
    if name == "MetalCoverBSDF":
        from .metal_cover import bsdf_class
        return bsdf_class()
    if name == "make_frame":
        from .lobes import make_frame
        return make_frame
    raise AttributeError(name)
