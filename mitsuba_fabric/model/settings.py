"""Sphere-tracing settings: the one place for their defaults, allowed ranges and the reason for each.

The ``fabric_path`` integrator reads them from its XML parameters (:meth:`TracerSettings.parse`);
the scene tracer, the pixel-centre AOV pass and the validation jobs take a :class:`TracerSettings`
and change single fields with :func:`dataclasses.replace`. Constructing one directly does not
validate, so a job may plant an out-of-range value on purpose (a defect the checks must catch).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Mapping

from .params import number


@dataclass(frozen=True)
class Setting:
    """Default, kind and closed range ``[lo, hi]`` (None: unbounded) of one tracer setting."""

    default: Any
    kind: type
    lo: Any
    hi: Any
    reason: str


SETTINGS: dict[str, Setting] = {
    "hit_threshold": Setting(
        1e-3, float, 1e-7, 0.5,
        "geometric hit floor as a fraction of the finest feature (fibre radius): small against the "
        "feature, so hits lie on the surface; the bounds keep it above float noise and below half a feature"),
    "footprint": Setting(
        0.0, float, 0.0, 16.0,
        "camera-ray hit band in pixels (cone tracing, for matching a real-time port): 0, the default, "
        "traces the exact surface; with a band the true stopping distance is at most footprint x pixel "
        "cone x distance (the band is divided by the field's Lipschitz factor); more than a few pixels "
        "merges neighbouring yarns"),
    "max_steps": Setting(
        512, int, 1, 1 << 20,
        "sphere-tracing budget per segment; a ray that spends it (creeping along a surface at grazing "
        "incidence, or in a stiff field) goes on with a sign march of fixed small steps and is bisected "
        "at the crossing; only a ray that also spends the sign-march budget is unresolved (counted, "
        "never a hit)"),
    "relaxation": Setting(
        0.95, float, 0.05, 1.0,
        "step = relaxation x distance: below 1 guards against float error in the lower bound; above 1 "
        "a step may cross a surface, below 0.05 tracing stalls"),
    "max_crossings": Setting(
        8, int, 1, 1024,
        "fabric proxies one ray may pass through (each costs a native query and a traced segment)"),
}


@dataclass(frozen=True)
class TracerSettings:
    """Settings of the fabric sphere tracer (see :data:`SETTINGS` for ranges and reasons)."""

    hit_threshold: float = SETTINGS["hit_threshold"].default
    footprint: float = SETTINGS["footprint"].default
    max_steps: int = SETTINGS["max_steps"].default
    relaxation: float = SETTINGS["relaxation"].default
    max_crossings: int = SETTINGS["max_crossings"].default

    @classmethod
    def parse(cls, values: Mapping[str, Any], owner: str = "fabric_path") -> "TracerSettings":
        """Validated settings from a mapping (missing names take their defaults, other names are
        ignored); an out-of-range value raises FabricError naming ``owner``, the key and the range."""
        kw = {}
        for name, s in SETTINGS.items():
            if name in values:
                kw[name] = number(values[name], name, s.kind, s.lo, s.hi, owner=owner)
        return cls(**kw)

    def replace(self, **changes) -> "TracerSettings":
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)
