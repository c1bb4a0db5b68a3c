"""Weave units, their parsers and pure-data weaving techniques (numpy only; no Mitsuba needed).

Convention (the contract with the renderer): a weave unit ``W`` is a ``uint8`` array of shape
``(n_picks, n_ends)``; ``W[i, j] = 1`` when warp end ``j`` is over (on the face of) weft pick ``i``,
``0`` when the weft is over. ``i`` increases in +y, ``j`` in +x, seen from the face (+z); the renderer
tiles ``W`` with modulo indexing. Text and images are written top row first (row 0 = highest pick)
and are flipped vertically on reading. See ``docs/weaves_and_techniques.md``.
"""
from __future__ import annotations

from .library import (SATIN_DEFAULT_STEPS, WEAVES, Param, WeaveError, WeaveSpec, batavia, crowfoot_satin,
                      describe_weaves, extended_tabby, face_of, float_lengths, get_weave_spec, gros_de_tours,
                      gros_warp, gros_weft, irregular_satin, louisine, natte, parse_weave_spec, queen_satin,
                      roman_twill, satin, satin_default_step, satin_valid_steps, tabby, tile, twill,
                      validate_unit, weave_names, weave_unit)
from .io import (IMAGE_CONVENTIONS, WifDraft, format_matrix_text, format_wif, load_weave, load_weave_image,
                 load_wif, parse_matrix_text, parse_wif, read_wif, resolve_weave, save_weave_image, write_wif)
from .techniques import (LampasWeft, SupplementaryWeft, binding_ends, connected_components, damask, espolin,
                         lampas, load_mask)

__all__ = [
    "WeaveError", "Param", "WeaveSpec", "WEAVES", "weave_unit", "weave_names", "get_weave_spec",
    "describe_weaves", "parse_weave_spec", "tile", "validate_unit", "face_of", "float_lengths",
    "satin_default_step", "satin_valid_steps", "SATIN_DEFAULT_STEPS",
    "tabby", "extended_tabby", "gros_de_tours", "gros_warp", "gros_weft", "natte", "louisine",
    "twill", "batavia", "roman_twill", "satin", "queen_satin", "crowfoot_satin", "irregular_satin",
    "parse_matrix_text", "format_matrix_text", "load_weave_image", "save_weave_image", "IMAGE_CONVENTIONS",
    "WifDraft", "parse_wif", "read_wif", "load_wif", "format_wif", "write_wif", "load_weave", "resolve_weave",
    "load_mask", "damask", "SupplementaryWeft", "espolin", "LampasWeft", "lampas", "binding_ends",
    "connected_components",
]
