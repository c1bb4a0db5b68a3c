"""Registration of every mitsuba-fabric plugin for the current Mitsuba variant."""
from __future__ import annotations


def register_all() -> None:
    import mitsuba as mi

    from .integrator import FabricPathIntegrator
    from .shape import create_fabric

    mi.register_shape("fabric", create_fabric)
    mi.register_integrator("fabric_path", lambda props: FabricPathIntegrator(props))
    try:
        from .bsdfs import register as register_bsdfs
    except ImportError:
        register_bsdfs = None
    if register_bsdfs is not None:
        register_bsdfs()
