"""Weaving techniques for the renderer: background / zone masks and technique options -> per-crossing
*pattern textures* (plain data: small integer codes packed into uint32 words) that the fabric field
gathers in its kernel. Nothing here depends on Mitsuba; a GLSL port reads the same words.

Grid and lookup
---------------
All masks of a fabric share one *pattern grid* of ``H x W`` crossings (``H`` picks, ``W`` ends; row 0
= pick 0 = the lowest pick, as :func:`mitsuba_fabric.model.weave.load_mask` returns it). Crossing
``(i, j)`` of the fabric reads grid cell ``(i, j)`` when the grid has the fabric's size (``fit`` =
``exact``, or ``nearest`` after resampling the masks to the yarn counts) and ``(i mod H, j mod W)``
when the grid is a repeat tiled over the fabric (``fit = tile``).

Packed grids
------------
:class:`PackedGrid`: codes of ``bits`` bits (1, 2, 4 or 8), element ``e = i * W + j`` in word
``e >> log2(32 / bits)`` at bit ``(e mod (32 / bits)) * bits`` (little end first).

Ground code (one per crossing)
    bit 0: 1 = inside the background mask (the base weave), 0 = figure (the inverse of the base weave,
    or ``figure_weave``); bits 1-2: binding tie of the ground warp end at this crossing:
    0 none, 1 :data:`TIE_FACE` (the end passes over a supplementary weft lying on the face), 2
    :data:`TIE_BACK` (the end passes under the supplementary wefts on the back).

Supplementary-weft slots (one grid per slot)
    ``label | state << label_bits``: ``label`` = zone number + 1 (0: no supplementary weft in this
    slot here), ``state`` one of :data:`STATE_BACK`, :data:`STATE_FACE`, :data:`STATE_TIE_FACE`,
    :data:`STATE_TIE_BACK`. On each pick row a zone's weft runs over one interval of crossings
    (brocaded: the zone's first to last crossing in the row; continuous: selvage to selvage). Runs of
    different zones that overlap in a row are put in different *slots* (interval colouring, lowest
    free slot first, runs sorted by start then zone number), so one slot holds at most one weft per
    crossing; each slot is rendered as one extra weft-like layer and its back passes lie at their
    own depth below the ground (slot 0 nearest to the ground).

Rules (documented in docs/weaves_and_techniques.md)
    * A crossing inside several zones shows the **last** zone listed (its weft is on the face); the
      others pass on the back there.
    * Face tie: where the face weft is tied, the ground warp end is over the ground weft too (the
      ground weave is forced to warp-over there). Back tie: the end is under the ground weft and
      under every supplementary weft on the back (forced weft-over). A face tie wins over back ties.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import FabricError
from .weave.techniques import tie_positions, weft_runs

STATE_BACK, STATE_FACE, STATE_TIE_FACE, STATE_TIE_BACK = 0, 1, 2, 3
TIE_NONE, TIE_FACE, TIE_BACK = 0, 1, 2

MAX_ZONES = 63
MAX_SLOTS = 8

RUNS = ("brocaded", "continuous")
BINDINGS = ("none", "diagonal", "binding_warp")
TIE_FACES = ("face", "both")
PICK_POSITIONS = ("shared", "between")

# technique -> (needs background, zones: "forbidden" | "required" | "optional", defaults of zone options)
TECHNIQUES: dict[str, tuple[str, str, dict]] = {
    "none": ("forbidden", "forbidden", {}),
    "damask": ("required", "forbidden", {}),
    "espolin": ("optional", "required", {"runs": "brocaded", "binding": "diagonal", "tie_faces": "face"}),
    "lampas": ("optional", "required", {"runs": "continuous", "binding": "binding_warp", "tie_faces": "both",
                                        "pick_position": "between"}),
    "damasse_metallic": ("required", "required", {"runs": "continuous", "binding": "diagonal", "tie_faces": "both"}),
    "freestyle": ("optional", "optional", {"runs": "brocaded", "binding": "none", "tie_faces": "face"}),
}
TECHNIQUE_ALIASES = {"damasse": "damask", "damassé": "damask", "espolín": "espolin", "spolined": "espolin",
                     "damassé_metallic": "damasse_metallic"}

# zone options: name -> (default, kind, lo)
ZONE_OPTIONS: dict[str, tuple[Any, Any, Any]] = {
    "runs": ("brocaded", RUNS, None),
    "binding": ("none", BINDINGS, None),
    "tie_faces": ("face", TIE_FACES, None),
    "binding_step": (6, int, 2),
    "binding_shift": (2, int, None),
    "binding_offset": (0, int, None),
    "margin": (0, int, 0),
    "min_length": (1, int, 1),
    "split_components": (False, bool, None),
    "pick_position": ("shared", PICK_POSITIONS, None),
}


# ------------------------------------------------------------------------------------------------
# Packed grids


@dataclass(frozen=True, eq=False)
class PackedGrid:
    """``shape = (H, W)`` codes of ``bits`` bits packed little end first into uint32 ``words``."""

    shape: tuple[int, int]
    bits: int
    words: np.ndarray

    @property
    def per_word(self) -> int:
        return 32 // self.bits

    @property
    def nbytes(self) -> int:
        return int(self.words.nbytes)

    @classmethod
    def pack(cls, codes: np.ndarray, bits: int) -> "PackedGrid":
        codes = np.asarray(codes)
        if codes.ndim != 2:
            raise ValueError("PackedGrid.pack: codes must be 2-D")
        if bits not in (1, 2, 4, 8):
            raise ValueError(f"PackedGrid.pack: bits = {bits}; allowed 1, 2, 4, 8")
        if codes.size and int(codes.max()) >= (1 << bits):
            raise ValueError(f"PackedGrid.pack: code {int(codes.max())} does not fit in {bits} bits")
        flat = np.ascontiguousarray(codes, dtype=np.uint8).ravel()
        per = 32 // bits
        n_words = -(-flat.size // per)
        words = np.zeros(n_words, np.uint32)
        shifts = (np.arange(per, dtype=np.uint32) * bits)[None, :]
        chunk = 1 << 18                                   # words per chunk (bounded temporaries)
        for w0 in range(0, n_words, chunk):
            w1 = min(n_words, w0 + chunk)
            part = flat[w0 * per: w1 * per]
            if part.size < (w1 - w0) * per:
                part = np.concatenate([part, np.zeros((w1 - w0) * per - part.size, np.uint8)])
            block = part.reshape(-1, per).astype(np.uint32) << shifts
            words[w0:w1] = np.bitwise_or.reduce(block, axis=1)
        return cls((int(codes.shape[0]), int(codes.shape[1])), bits, words)

    def lookup(self, i, j) -> np.ndarray:
        """Codes at grid cells (i, j) (numpy integer arrays inside the grid)."""
        e = np.asarray(i, np.int64) * self.shape[1] + np.asarray(j, np.int64)
        per = self.per_word
        w = self.words[e // per]
        return ((w >> ((e % per) * self.bits).astype(np.uint32)) & ((1 << self.bits) - 1)).astype(np.uint8)

    def unpack(self) -> np.ndarray:
        H, W = self.shape
        per, mask = self.per_word, (1 << self.bits) - 1
        shifts = (np.arange(per, dtype=np.uint32) * self.bits)[None, :]
        out = np.empty(self.words.size * per, np.uint8)
        chunk = 1 << 18
        for w0 in range(0, self.words.size, chunk):
            w = self.words[w0:w0 + chunk, None]
            out[w0 * per:(w0 + w.shape[0]) * per] = ((w >> shifts) & mask).astype(np.uint8).ravel()
        return out[:H * W].reshape(H, W)

    def to_dict(self) -> dict:
        return {"shape": list(self.shape), "bits": self.bits, "words": self.words.tolist()}


def code_bits(max_code: int) -> int:
    for b in (1, 2, 4, 8):
        if max_code < (1 << b):
            return b
    raise ValueError(f"code {max_code} does not fit in 8 bits")


# ------------------------------------------------------------------------------------------------
# Description data


@dataclass(frozen=True)
class Zone:
    """One pictorial zone: its supplementary weft's name (= its yarn type's name) and yarn type."""

    name: str
    type_id: int
    source: str = ""              # mask file (metadata only)


@dataclass(frozen=True, eq=False)
class FabricPattern:
    """Per-crossing technique data of a fabric (see the module docstring for the codes)."""

    technique: str
    shape: tuple[int, int]                     # pattern grid (H picks, W ends)
    tile: bool                                 # grid repeated over the fabric (else = fabric size)
    ground: PackedGrid | None                  # ground codes (None: base weave everywhere, no ties)
    has_background: bool = False               # some crossing is in the figure (bit 0 = 0 somewhere)
    figure: np.ndarray | None = None           # figure weave unit (None: inverse of the base weave)
    face_ties: bool = False
    back_ties: bool = False
    zones: tuple[Zone, ...] = ()
    slots: tuple[PackedGrid, ...] = ()
    label_bits: int = 1
    slot_states: tuple[frozenset, ...] = ()    # states occurring in each slot (for slope bounds)
    visible: bool = True                       # `zones.visible`
    z_offset: float = 0.0                      # `zones.z_offset` (mm, exploded views)
    options: dict = field(default_factory=dict)

    @property
    def nbytes(self) -> int:
        n = self.ground.nbytes if self.ground is not None else 0
        return n + sum(s.nbytes for s in self.slots)

    def to_dict(self) -> dict:
        return {
            "technique": self.technique, "shape": list(self.shape), "tile": self.tile,
            "ground": None if self.ground is None else self.ground.to_dict(),
            "ground_code": "bit0 background (1 = base weave, 0 = figure); bits1-2 tie (0 none, 1 face, 2 back)",
            "has_background": self.has_background,
            "figure": None if self.figure is None else self.figure.tolist(),
            "face_ties": self.face_ties, "back_ties": self.back_ties,
            "zones": [{"name": z.name, "type_id": z.type_id, "source": z.source} for z in self.zones],
            "slots": [s.to_dict() for s in self.slots],
            "slot_code": "label (zone + 1, 0 none) | state << label_bits; state 0 back, 1 face, 2 tie face, 3 tie back",
            "label_bits": self.label_bits,
            "slot_states": [sorted(s) for s in self.slot_states],
            "visible": self.visible, "z_offset": self.z_offset, "options": dict(self.options),
        }


# ------------------------------------------------------------------------------------------------
# Masks


def fit_masks(masks: dict[str, np.ndarray], fabric_shape: tuple[int, int], fit: str) -> dict[str, np.ndarray]:
    """Bring masks (name -> bool array (picks, ends) at image size) onto one pattern grid.

    ``fit``: ``"exact"`` -- every mask must have the fabric's size (one pixel per crossing), else an
    error naming both sizes; ``"nearest"`` -- resampled to the fabric's size by nearest neighbour at
    crossing centres (as ``load_mask(..., shape, "nearest")``); ``"tile"`` -- all masks must have the
    same size, which is repeated over the fabric."""
    n_picks, n_ends = fabric_shape
    if fit not in ("exact", "nearest", "tile"):
        raise FabricError(f"fabric: 'mask_fit' = {fit!r}; allowed: exact, nearest, tile")
    out = {}
    if fit == "nearest":
        for name, m in masks.items():
            if m.shape == (n_picks, n_ends):
                out[name] = m
                continue
            ii = np.minimum(((np.arange(n_picks) + 0.5) * m.shape[0] / n_picks).astype(np.int64), m.shape[0] - 1)
            jj = np.minimum(((np.arange(n_ends) + 0.5) * m.shape[1] / n_ends).astype(np.int64), m.shape[1] - 1)
            out[name] = np.ascontiguousarray(m[np.ix_(ii, jj)])
        return out
    shapes = {m.shape for m in masks.values()}
    if fit == "exact":
        for name, m in masks.items():
            if m.shape != (n_picks, n_ends):
                raise FabricError(
                    f"fabric: mask {name} is {m.shape[1]} x {m.shape[0]} pixels (ends x picks) but the fabric is "
                    f"{n_ends} x {n_picks} crossings (warp.count x weft.count); with the default mask_fit = "
                    f"\"exact\" one pixel is one crossing. Set mask_fit = \"nearest\" (resample to the yarn "
                    f"counts) or \"tile\" (repeat the mask)")
        return dict(masks)
    if len(shapes) > 1:
        listing = ", ".join(f"{n}: {m.shape[1]} x {m.shape[0]}" for n, m in masks.items())
        raise FabricError(f"fabric: mask_fit = \"tile\" needs masks of one size; got {listing}")
    return dict(masks)


# ------------------------------------------------------------------------------------------------
# Building


def _tile_unit(W: np.ndarray, shape) -> np.ndarray:
    ii = np.arange(shape[0]) % W.shape[0]
    jj = np.arange(shape[1]) % W.shape[1]
    return W[np.ix_(ii, jj)]


def _tie_positions(rows: np.ndarray, W: int, opts: dict):
    """(face tie positions, back tie positions) of the main ends on pick rows ``rows``, or None (the
    zone options; a binding warp's ties are its own, see
    :class:`~mitsuba_fabric.model.description.BindingWarp`)."""
    return tie_positions(rows, W, opts["binding"], binding_step=opts["binding_step"],
                         binding_shift=opts["binding_shift"], binding_offset=opts["binding_offset"],
                         tie_faces=opts["tie_faces"])


def _pack_rows(words: np.ndarray, codes: np.ndarray, r0: int, bits: int):
    """Pack rows r0.. of a grid (codes (rows, W)) into ``words``; r0 * W * bits must be a multiple of 32."""
    per = 32 // bits
    W = codes.shape[1]
    e0 = r0 * W
    assert e0 % per == 0
    flat = np.ascontiguousarray(codes, dtype=np.uint8).ravel()
    n = -(-flat.size // per)
    if flat.size < n * per:
        flat = np.concatenate([flat, np.zeros(n * per - flat.size, np.uint8)])
    shifts = (np.arange(per, dtype=np.uint32) * bits)[None, :]
    words[e0 // per: e0 // per + n] = np.bitwise_or.reduce(flat.reshape(-1, per).astype(np.uint32) << shifts, axis=1)


def build_pattern(fabric_shape: tuple[int, int], *, technique: str, fit: str = "exact",
                  background: np.ndarray | None = None, figure: np.ndarray | None = None,
                  zones: list[tuple[Zone, np.ndarray | None]] = (), options: dict | None = None,
                  visible: bool = True, z_offset: float = 0.0) -> FabricPattern | None:
    """Masks already on the pattern grid (see :func:`fit_masks`) -> :class:`FabricPattern`.

    ``zones``: (zone, mask) in stacking order (a later zone wins where zones overlap); a mask of
    ``None`` is the figure (outside ``background``), used by ``damasse_metallic``. Returns None for
    a plain fabric (no background, no zones). Works through blocks of pick rows, so the temporaries
    stay small next to the masks and the packed result (a full-size 8192 x 5346 pattern)."""
    opts = {k: v[0] for k, v in ZONE_OPTIONS.items()}
    opts.update(TECHNIQUES[technique][2])
    opts.update(options or {})
    if background is None and not zones:
        return None
    grid = background.shape if background is not None else next(m.shape for _, m in zones if m is not None)
    n_picks, n_ends = fabric_shape
    tile = tuple(grid) != (n_picks, n_ends)
    H, W = grid
    bg = None if background is None else np.asarray(background, bool)

    items = []
    for z, m in zones:
        m = ~bg if m is None else np.asarray(m, bool)
        if m.shape != tuple(grid):
            raise FabricError(f"fabric: mask of zone '{z.name}' is {m.shape[1]} x {m.shape[0]}, the pattern grid "
                              f"{W} x {H}; all masks must have one size")
        if opts["split_components"]:
            from .weave import connected_components
            for k, c in enumerate(connected_components(m)):
                items.append((Zone(f"{z.name}#{k}", z.type_id, z.source), c))
        else:
            items.append((z, m))
    if len(items) > MAX_ZONES:
        raise FabricError(f"fabric: {len(items)} supplementary wefts (zones, after split_components); at most {MAX_ZONES}")
    K = len(items)

    # ---- runs and slots (interval colouring of the runs of each row) ------------------------
    spans = [weft_runs(m, opts["runs"], opts["margin"], opts["min_length"]) for _, m in items]
    F = np.stack([f for f, _ in spans]) if K else np.zeros((0, H), np.int64)
    L = np.stack([l for _, l in spans]) if K else np.zeros((0, H), np.int64)
    slot_of = np.full((K, H), -1, np.int64)
    D = 0
    for i in range(H if K else 0):
        ks = sorted((k for k in range(K) if F[k, i] >= 0), key=lambda k: (F[k, i], k))
        ends: list[int] = []
        for k in ks:
            for s, e in enumerate(ends):
                if e < F[k, i]:
                    ends[s] = int(L[k, i])
                    slot_of[k, i] = s
                    break
            else:
                ends.append(int(L[k, i]))
                slot_of[k, i] = len(ends) - 1
        D = max(D, len(ends))
    if D > MAX_SLOTS:
        raise FabricError(f"fabric: up to {D} supplementary wefts overlap on one pick row; at most {MAX_SLOTS} "
                          f"(use runs = \"brocaded\", fewer zones or split_components)")
    label_bits = max(1, K.bit_length())
    slot_bits = code_bits(((1 << label_bits) - 1) | (3 << label_bits)) if K else 1
    ties_possible = K > 0 and opts["binding"] == "diagonal"
    ground_bits = 4 if ties_possible else 1

    def n_words(bits):
        return -(-H * W * bits // 32)

    ground_words = np.zeros(n_words(ground_bits), np.uint32)
    slot_words = [np.zeros(n_words(slot_bits), np.uint32) for _ in range(D)]
    slot_states = [set() for _ in range(D)]
    face_ties = back_ties = False
    has_bg = bool(bg is not None and (~bg).any())

    # ---- states, block of rows by block of rows ----------------------------------------------
    block = max(32, ((1 << 21) // max(W, 1)) // 32 * 32)
    j = np.arange(W)[None, :]
    for r0 in range(0, H, block):
        r1 = min(H, r0 + block)
        rows = np.arange(r0, r1)
        tf_pos, tb_pos = _tie_positions(rows, W, opts) if K else (None, None)
        present, front = [], []
        winner = np.zeros((r1 - r0, W), np.uint8)
        for k, (_, m) in enumerate(items):
            f, l = F[k, r0:r1, None], L[k, r0:r1, None]
            pr = (j >= f) & (j <= l) & (f >= 0)
            present.append(pr)
            fr = pr & m[r0:r1]
            front.append(fr)
            winner[fr] = k + 1
        any_face_tie = np.zeros((r1 - r0, W), bool)
        states = []
        for k in range(K):
            eff = front[k] & (winner == k + 1)
            st = np.full((r1 - r0, W), STATE_BACK, np.uint8)
            st[eff] = STATE_FACE
            if tf_pos is not None:
                tf = eff & tf_pos
                st[tf] = STATE_TIE_FACE
                any_face_tie |= tf
            states.append((st, eff))
        any_back_tie = np.zeros((r1 - r0, W), bool)
        if tb_pos is not None:
            for k in range(K):
                st, eff = states[k]
                tb = present[k] & ~eff & tb_pos & ~any_face_tie
                st[tb] = STATE_TIE_BACK
                any_back_tie |= tb
        face_ties |= bool(any_face_tie.any())
        back_ties |= bool(any_back_tie.any())
        for s in range(D):
            code = np.zeros((r1 - r0, W), np.uint8)
            for k in range(K):
                sel = present[k] & (slot_of[k, r0:r1] == s)[:, None]
                if not sel.any():
                    continue
                st = states[k][0][sel]
                code[sel] = (k + 1) | (st << label_bits)
                slot_states[s].update(int(x) for x in np.unique(st))
            _pack_rows(slot_words[s], code, r0, slot_bits)
        g = np.ones((r1 - r0, W), np.uint8) if bg is None else bg[r0:r1].astype(np.uint8)
        if ground_bits > 1:
            g |= (any_face_tie.astype(np.uint8) * TIE_FACE | any_back_tie.astype(np.uint8) * TIE_BACK) << 1
        _pack_rows(ground_words, g, r0, ground_bits)

    ground = None
    if has_bg or face_ties or back_ties:
        ground = PackedGrid((H, W), ground_bits, ground_words)
        if ground_bits > 1 and not (face_ties or back_ties):
            ground = PackedGrid.pack(ground.unpack() & 1, 1)          # no tie happened: 1 bit is enough
    zlist = tuple(z for z, _ in items)
    return FabricPattern(technique=technique, shape=(H, W), tile=tile, ground=ground, has_background=has_bg,
                         figure=None if figure is None else np.ascontiguousarray(figure, np.uint8),
                         face_ties=face_ties, back_ties=back_ties, zones=zlist,
                         slots=tuple(PackedGrid((H, W), slot_bits, w) for w in slot_words),
                         label_bits=label_bits, slot_states=tuple(frozenset(x) for x in slot_states),
                         visible=visible, z_offset=float(z_offset), options=dict(opts) if K else {})


def expected_top(weave: np.ndarray, pattern: FabricPattern | None, n_picks: int, n_ends: int) -> np.ndarray:
    """Reference top view (numpy, no rendering): the yarn index seen from the face at each crossing
    centre, by the rules of this module (warp j -> j, weft i -> n_ends + i, supplementary weft of zone
    k in pick i -> n_ends + n_picks * (1 + k) + i). Used by tests and to check scenes."""
    i = np.arange(n_picks)[:, None]
    j = np.arange(n_ends)[None, :]
    Wb = _tile_unit(weave, (n_picks, n_ends)).astype(bool)
    warp_top = Wb
    top = np.where(warp_top, j + 0 * i, n_ends + i + 0 * j).astype(np.int64)
    if pattern is None:
        return top
    H, Wd = pattern.shape
    gi, gj = i % H, j % Wd
    gi, gj = np.broadcast_arrays(gi, gj)
    if pattern.ground is not None:
        g = pattern.ground.lookup(gi, gj)
        inside = (g & 1).astype(bool)
        fig = (~Wb) if pattern.figure is None else _tile_unit(pattern.figure, (n_picks, n_ends)).astype(bool)
        warp_top = np.where(inside, Wb, fig)
        tie = g >> 1
        warp_top = np.where(tie == TIE_FACE, True, np.where(tie == TIE_BACK, False, warp_top))
        top = np.where(warp_top, j + 0 * i, n_ends + i + 0 * j).astype(np.int64)
    lb = pattern.label_bits
    for s in pattern.slots:
        c = s.lookup(gi, gj)
        label = c & ((1 << lb) - 1)
        state = c >> lb
        face = (label > 0) & (state == STATE_FACE)
        tie = (label > 0) & (state == STATE_TIE_FACE)
        top = np.where(face, n_ends + n_picks * label.astype(np.int64) + i, top)
        top = np.where(tie, j + 0 * i, top)
    return top
