"""Creating native Mitsuba objects from inside plugin constructors.

``mi.load_dict`` goes through Mitsuba's scene parser, which is not re-entrant: calling it from a
plugin factory while an XML scene is being parsed corrupts the outer parse (seen as
"basic_string::_M_create" errors on later objects of the same file). Plugins therefore build
their helper objects with the plugin manager directly.
"""
from __future__ import annotations


def create_plugin(plugin_type: str, **params):
    """Instantiate plugin ``plugin_type`` with ``params`` (floats, ints, bools, strings,
    transforms, colours, Mitsuba objects, or nested ``{"type": ..., ...}`` dicts)."""
    import mitsuba as mi

    props = mi.Properties(plugin_type)
    for key, value in params.items():
        if isinstance(value, dict):
            nested = dict(value)
            value = create_plugin(nested.pop("type"), **nested)
        props[key] = value
    return mi.PluginManager.instance().create_object(props)
