"""The BSDF lobes in the restricted form of :mod:`mitsuba_fabric.field.ops` (one source for the
real-time port; Mitsuba's own implementations of the same lobes are their truth)."""
