"""Fabric instances of loaded scenes, found from their proxy shapes.

The ``fabric`` shape factory returns a native ``cube`` (the proxy) and records the
:class:`FabricInstance` here, keyed by the proxy's address. An entry lives as long as something
besides this registry holds the proxy -- the scene that owns it, a tracer built for it: Mitsuba's
objects share Python's reference count but cannot be weakly referenced, so entries whose proxy
only the registry still holds are dropped whenever a fabric is registered or looked up.
"""
from __future__ import annotations

import sys
from contextlib import contextmanager
from dataclasses import dataclass, field

from ..model.description import FabricDescription
from ..model.errors import FabricError

# The proxy box is the fabric's bounding box grown by this fraction of its largest half extent, so
# that cut yarn ends lie strictly inside it and hit points accepted up to the hit threshold above a
# yarn top stay inside too (a thinner box changes the secondary rays leaving there).
PROXY_MARGIN = 1e-3

_REGISTRY: dict[int, "FabricInstance"] = {}

# references to a proxy that only the registry holds: the instance's ``proxy`` attribute and
# ``sys.getrefcount``'s own argument
_REGISTRY_ONLY_REFS = 2


@dataclass(eq=False)
class FabricInstance:
    """A loaded fabric: its description, BSDFs, placement and proxy."""

    desc: FabricDescription
    fibre_bsdfs: list          # per yarn type
    cover_bsdfs: list          # per yarn type (None where the type has no cover)
    to_world: object           # mi.ScalarTransform4f, fabric frame (mm) -> world
    proxy: object = None
    margin: float = 0.0
    version: int = 0           # bumped by every edit (tracers built for an older one are stale)
    _fields: dict = field(default_factory=dict)
    _proxy_box: tuple = ()

    @property
    def box_half_extents(self):
        hx, hy, hz = self.desc.half_extents()
        return hx + self.margin, hy + self.margin, hz + self.margin

    def edited(self) -> None:
        """The description, BSDFs or placement changed: drop the fields built for the old ones."""
        self.margin = PROXY_MARGIN * max(self.desc.half_extents())
        self._fields.clear()
        self.version += 1

    def remember_proxy_box(self) -> None:
        """Record the proxy's bounding box as the fabric placed it."""
        b = self.proxy.bbox()
        self._proxy_box = (tuple(b.min), tuple(b.max))

    def check_proxy(self) -> None:
        """Refuse a proxy box that was moved or resized behind the fabric's back (its cube's own
        ``vertex_positions``): the yarns would be traced in one place and the box in another."""
        if not self._proxy_box:
            return
        b = self.proxy.bbox()
        now = (tuple(b.min), tuple(b.max))
        scale = max(1.0, max(abs(x) for corner in self._proxy_box for x in corner))
        if any(abs(a - c) > 1e-5 * scale for n, m in zip(now, self._proxy_box) for a, c in zip(n, m)):
            name = self.proxy.id() or "fabric"
            raise FabricError(f"fabric '{name}': its proxy box was moved or resized through the cube's "
                              f"'vertex_positions'; place or size a fabric through its own parameters "
                              f"('{name}.bsdf.to_world', '{name}.bsdf.warp.spacing', ...)")

    def field(self):
        """The distance field for the current variant (built on first use)."""
        import mitsuba as mi

        from ..field.fabric import FabricField
        v = mi.variant()
        if v not in self._fields:
            self._fields[v] = FabricField(self.desc)
        return self._fields[v]


def shape_key(shape) -> int:
    """The address of a Mitsuba shape, as the tracer's kernels compare it."""
    import drjit as dr
    import mitsuba as mi
    return int(dr.reinterpret_array(mi.UInt32, mi.ShapePtr(shape))[0])


def _prune() -> None:
    dead = [k for k, inst in _REGISTRY.items() if sys.getrefcount(inst.proxy) <= _REGISTRY_ONLY_REFS]
    for k in dead:
        del _REGISTRY[k]


_OWN_TRACES = [0]


@contextmanager
def own_trace():
    """``with own_trace():`` around the tracing of a ``fabric_path`` render: the proxies' BSDFs
    traced outside one belong to another integrator's render (see ``FabricParameters``)."""
    _OWN_TRACES[0] += 1
    try:
        yield
    finally:
        _OWN_TRACES[0] -= 1


def in_own_trace() -> bool:
    return _OWN_TRACES[0] > 0


def register(inst: FabricInstance) -> None:
    """Record ``inst`` under its proxy (set ``inst.proxy`` first)."""
    _prune()
    _REGISTRY[shape_key(inst.proxy)] = inst


def fabrics_in(scene) -> list[FabricInstance]:
    """The fabric instances whose proxies are in ``scene`` (order of scene.shapes())."""
    _prune()
    out = []
    for s in scene.shapes():
        inst = _REGISTRY.get(shape_key(s))
        if inst is not None and inst.proxy is not None:
            out.append(inst)
    return out


def live_count() -> int:
    """Number of fabric instances whose proxies are still held (by a scene or a tracer)."""
    _prune()
    return len(_REGISTRY)
