"""The BSDF lobes in the restricted form of :mod:`mitsuba_fabric.field.ops` (one source for the
reference BSDFs and the real-time port; Mitsuba's own implementations of the same lobes are
their truth)."""
from __future__ import annotations

from ..field.ops import Vec3


def channels(f, *values) -> Vec3:
    """``f`` per colour channel: an RGB lobe is three scalar ones (a :class:`Vec3` argument gives
    its channel, a scalar is shared)."""
    return Vec3(*(f(*(getattr(v, c) if isinstance(v, Vec3) else v for v in values)) for c in "xyz"))
