"""Classes that exist once per Mitsuba variant.

Mitsuba's base classes (``mi.BSDF``, ``mi.SamplingIntegrator``, ``mi.Texture``) and Dr.Jit types
(``mi.Float``, ...) are different objects in each variant, so a plugin class or a Dr.Jit struct
built on them must be built per variant. :func:`variant_class` is the one factory for that.
"""
from __future__ import annotations

from typing import Callable

_CLASSES: dict[tuple[str, str], type] = {}


def variant_class(name: str, build: Callable[[], type]) -> type:
    """The class ``name`` for the current Mitsuba variant: ``build()`` (called with that variant
    selected) on first use, cached per (name, variant)."""
    import mitsuba as mi
    key = (name, mi.variant())
    cls = _CLASSES.get(key)
    if cls is None:
        cls = _CLASSES[key] = build()
    return cls


def subclass(name: str, impl: type, base: type) -> type:
    """Subclass the variant-specific nanobind class ``base`` with the methods of ``impl``
    (nanobind allows a single base, so the methods are copied rather than mixed in; those
    ``impl`` inherits from its own plain bases are copied too, the most derived winning)."""
    ns = {}
    for cls in reversed(impl.__mro__[:-1]):  # object excluded
        ns.update({k: v for k, v in cls.__dict__.items() if k not in ("__dict__", "__weakref__")})
    ns["_base"] = base
    ns["__qualname__"] = name
    return type(name, (base,), ns)
