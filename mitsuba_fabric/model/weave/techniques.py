"""Weaving techniques as pure data: masks, damask/damassé, espolín, lampas (no rendering).

Masks are boolean arrays of shape ``(n_picks, n_ends)``, one element per crossing, in weave-unit
orientation: ``mask[i, j]`` is pick ``i`` (+y, bottom to top) and end ``j`` (+x). Mask images are
written top row first, so :func:`load_mask` flips them vertically (image row 0 = pick ``n_picks - 1``).
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from .library import WeaveError, parse_weave_spec, tile, validate_unit

__all__ = ["load_mask", "damask", "SupplementaryWeft", "espolin", "LampasWeft", "lampas",
           "binding_ends", "connected_components"]


# ----------------------------------------------------------------------------------------------
# Masks
# ----------------------------------------------------------------------------------------------

def load_mask(path: str | os.PathLike, shape: tuple[int, int] | None = None,
              resample: str = "nearest") -> np.ndarray:
    """Read a zone / background mask image as a bool array ``(n_picks, n_ends)``.

    * 8-bit image (L, RGB, palette, 1-bit, with or without alpha); colour pixels are reduced to grey by
      ITU-R 601 luma (exactly the channel value when R = G = B); transparent pixels are composited onto
      black (outside). 16-bit images are rejected.
    * A pixel is **inside** when its grey value is **> 127**.
    * One pixel per crossing: image width = ``n_ends``, height = ``n_picks``; the top image row is the
      highest pick (the array is flipped vertically).
    * ``shape=(n_picks, n_ends)``: when the image has another size, ``resample="nearest"`` samples it
      at crossing centres (``src = floor((dst + 0.5) * src_size / dst_size)`` per axis, after the flip),
      ``resample="error"`` raises :class:`WeaveError` naming both sizes.
    """
    from .io import _image_gray, _open_image
    what = f"mask {os.fspath(path)}"
    if resample not in ("nearest", "error"):
        raise WeaveError(f"{what}: parameter 'resample' = {resample!r} is invalid; allowed: nearest, error")
    im = _open_image(path, what)
    g, _ = _image_gray(im, what, alpha="black")
    m = (g > 127)[::-1]
    if shape is None:
        return np.ascontiguousarray(m)
    try:
        hp, we = (int(shape[0]), int(shape[1]))
    except Exception:
        raise WeaveError(f"{what}: parameter 'shape' must be (n_picks, n_ends), got {shape!r}") from None
    if hp < 1 or we < 1:
        raise WeaveError(f"{what}: parameter 'shape' must be positive, got {shape!r}")
    if m.shape == (hp, we):
        return np.ascontiguousarray(m)
    if resample == "error":
        raise WeaveError(f"{what}: image is {m.shape[1]} x {m.shape[0]} pixels (ends x picks) but the fabric "
                         f"is {we} x {hp} crossings; resize the mask or pass resample='nearest'")
    ii = np.minimum(((np.arange(hp) + 0.5) * m.shape[0] / hp).astype(np.int64), m.shape[0] - 1)
    jj = np.minimum(((np.arange(we) + 0.5) * m.shape[1] / we).astype(np.int64), m.shape[1] - 1)
    return np.ascontiguousarray(m[np.ix_(ii, jj)])


def _mask(m: Any, what: str, shape: tuple[int, int] | None = None) -> np.ndarray:
    a = np.asarray(m)
    if a.ndim != 2 or a.size == 0:
        raise WeaveError(f"{what}: expected a non-empty 2-D boolean array (n_picks, n_ends), got shape {a.shape}")
    if a.dtype != bool:
        if not np.isin(a, (0, 1)).all():
            raise WeaveError(f"{what}: expected a boolean mask (or 0/1), got values outside 0/1")
        a = a.astype(bool)
    if shape is not None and a.shape != tuple(shape):
        raise WeaveError(f"{what}: shape {a.shape} differs from {tuple(shape)}; all masks must have the "
                         f"fabric's shape (n_picks, n_ends)")
    return a


def _weave(w: Any, what: str) -> np.ndarray:
    if isinstance(w, str):
        return parse_weave_spec(w)
    return validate_unit(w, what)


def _zones(zones: Any) -> list[tuple[str, np.ndarray]]:
    if isinstance(zones, dict):
        items = [(str(k), v) for k, v in zones.items()]
    elif isinstance(zones, np.ndarray) and zones.ndim == 2:
        items = [("zone0", zones)]
    else:
        items = [(f"zone{k}", z) for k, z in enumerate(zones)]
    if not items:
        raise WeaveError("no zone masks given")
    shape = np.asarray(items[0][1]).shape
    return [(name, _mask(z, f"zone mask '{name}'", shape)) for name, z in items]


# ----------------------------------------------------------------------------------------------
# Damask / damassé
# ----------------------------------------------------------------------------------------------

def damask(base: Any, background: Any, *, figure: Any = None) -> np.ndarray:
    """Damask / damassé: **inside** the background mask the base weave, **outside** its inverse.

    Returns the per-crossing weave over the mask's shape: ``out = tile(base)`` where ``background`` is
    True and ``1 - tile(base)`` elsewhere (the figure). So a warp-faced satin ground gets a weft-faced
    satin figure with the same binding points (Virtual Loom's ``Patch.valueAtPixel`` does the same:
    the weave value is negated where the background pattern is false). ``figure`` optionally gives
    another weave for the figure instead of the inverse (damassé with two different weaves).
    """
    bg = _mask(background, "background mask")
    B = tile(_weave(base, "base weave"), bg.shape)
    F = (1 - B).astype(np.uint8) if figure is None else tile(_weave(figure, "figure weave"), bg.shape)
    return np.ascontiguousarray(np.where(bg, B, F).astype(np.uint8))


# ----------------------------------------------------------------------------------------------
# Connected components (8-connectivity, run based)
# ----------------------------------------------------------------------------------------------

def connected_components(mask: Any) -> list[np.ndarray]:
    """Split a mask into its 8-connected components (list of bool masks, ordered by first pixel in
    (pick, end) order)."""
    m = _mask(mask, "mask")
    parent: list[int] = []

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    runs: list[tuple[int, int, int]] = []  # (row, start, stop)
    prev: list[int] = []
    for i in range(m.shape[0]):
        row = m[i]
        d = np.diff(np.concatenate([[0], row.astype(np.int8), [0]]))
        starts, stops = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
        cur: list[int] = []
        for s, e in zip(starts.tolist(), stops.tolist()):
            r = len(runs)
            runs.append((i, s, e))
            parent.append(r)
            for q in prev:
                _, ps, pe = runs[q]
                if ps <= e and s <= pe:  # overlap including diagonal contact ([s-1, e] vs [ps, pe-1])
                    ra, rb = find(r), find(q)
                    if ra != rb:
                        parent[max(ra, rb)] = min(ra, rb)
            cur.append(r)
        prev = cur
    groups: dict[int, list[int]] = {}
    for r in range(len(runs)):
        groups.setdefault(find(r), []).append(r)
    out = []
    for root in sorted(groups):
        c = np.zeros_like(m)
        for r in groups[root]:
            i, s, e = runs[r]
            c[i, s:e] = True
        out.append(c)
    return out


# ----------------------------------------------------------------------------------------------
# Espolín
# ----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SupplementaryWeft:
    """Per-crossing data of one discontinuous supplementary (pictorial) weft, arrays ``(n_picks, n_ends)``.

    ``present``: the supplementary weft exists at this crossing (its pick row runs from ``first[i]`` to
    ``last[i]`` inclusive; ``-1`` in both where the row has none). ``face``: it lies on the face, over
    the warp. ``tie``: a binding warp passes over it here (it goes under that warp; ``face`` is False).
    Where ``present`` and not ``face`` and not ``tie``, it passes on the back (a gap in the zone).
    """
    name: str
    zone: np.ndarray
    present: np.ndarray
    face: np.ndarray
    tie: np.ndarray
    first: np.ndarray
    last: np.ndarray


def weft_runs(zone: np.ndarray, runs: str = "brocaded", margin: int = 0, min_length: int = 1
              ) -> tuple[np.ndarray, np.ndarray]:
    """First and last crossing ``(n_picks,)`` of one supplementary weft on each pick row (-1 in both
    where the row has none). ``continuous``: selvage to selvage on every row. ``brocaded``: from the
    zone's first to its last crossing of the row, widened by ``margin`` ends each side (clipped to the
    fabric); rows whose run is shorter than ``min_length`` crossings get none. The one run rule of
    every technique (:func:`espolin`, :func:`lampas` and the renderer's pattern builder)."""
    n_picks, n_ends = zone.shape
    if runs == "continuous":
        return np.zeros(n_picks, np.int64), np.full(n_picks, n_ends - 1, np.int64)
    has = zone.any(axis=1)
    first = np.where(has, zone.argmax(axis=1), -1)
    last = np.where(has, n_ends - 1 - zone[:, ::-1].argmax(axis=1), -1)
    first = np.where(has, np.maximum(first - margin, 0), -1)
    last = np.where(has, np.minimum(last + margin, n_ends - 1), -1)
    short = has & (last - first + 1 < min_length)
    first[short] = -1
    last[short] = -1
    return first.astype(np.int64), last.astype(np.int64)


def run_mask(first: np.ndarray, last: np.ndarray, n_ends: int) -> np.ndarray:
    """``present`` ``(len(first), n_ends)``: the weft exists at the crossing (inside its row's run)."""
    j = np.arange(n_ends)[None, :]
    return (j >= first[:, None]) & (j <= last[:, None]) & (first[:, None] >= 0)


def tie_positions(rows: np.ndarray, n_ends: int, binding: str, *, binding_step: int = 6, binding_shift: int = 2,
                  binding_offset: int = 0, tie_faces: str = "face") -> tuple[np.ndarray | None, np.ndarray | None]:
    """Where supplementary wefts of pick rows ``rows`` are tied by ends of the main warp: (face
    ties, back ties), bool ``(len(rows), n_ends)`` or None. The one tie rule of every technique.

    ``diagonal``: ``(j - offset - shift i) mod step == 0`` on both faces (back only with
    ``tie_faces = "both"``). ``none`` and ``binding_warp`` (a separate binding warp binds the
    wefts, :func:`lampas`): no main end ties them."""
    if binding != "diagonal":
        return None, None
    i = np.asarray(rows)[:, None]
    j = np.arange(n_ends)[None, :]
    pos = (j - binding_offset - binding_shift * i) % binding_step == 0
    return pos, (pos if tie_faces == "both" else None)


def espolin(zones: Any, *, binding_step: int = 6, binding_shift: int = 2, binding_offset: int = 0,
            margin: int = 0, min_length: int = 1, split_components: bool = False) -> list[SupplementaryWeft]:
    """Espolín (brocading with discontinuous supplementary wefts), one weft per zone mask.

    For each zone (a bool mask ``(n_picks, n_ends)``; a single array, a sequence, or a dict name -> mask)
    and each pick row ``i``, the supplementary weft runs only from the first to the last True crossing
    of the zone in that row (widened by ``margin`` ends each side, clipped to the fabric; rows whose run
    is shorter than ``min_length`` crossings get none). Inside the zone it floats on the face; it is
    tied by a binding warp at the ends ``j`` with

        ``(j - binding_offset - binding_shift * i) mod binding_step == 0``

    i.e. one tie every ``binding_step`` ends, the tie position moving ``binding_shift`` ends per pick.
    A tie only happens where the weft would be on the face (inside the zone). Between zone pixels of
    the same row (holes in the zone) the weft passes on the back.

    ``split_components=True`` gives every 8-connected component of a zone its own weft (as Virtual
    Loom does, one spool per motif), named ``"<zone>#<k>"``.

    Virtual Loom's espolín ties at ``(column + row * 2) % 6 == 0`` on image rows counted from the top;
    with this function's bottom-up picks that is ``binding_step=6, binding_shift=2,
    binding_offset=(-2 * (n_picks - 1)) % 6``; Virtual Loom also uses ``margin=1`` and skips rows with
    ``last - first <= 2`` (``min_length=4``) and splits zones by contours.
    """
    step = int(binding_step)
    if isinstance(binding_step, bool) or step != binding_step or step < 2:
        raise WeaveError(f"espolin: parameter 'binding_step' = {binding_step!r} is invalid; allowed: integer >= 2")
    for nm, v, lo in (("binding_shift", binding_shift, None), ("binding_offset", binding_offset, None),
                      ("margin", margin, 0), ("min_length", min_length, 1)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or (lo is not None and v < lo):
            rng = "integer" if lo is None else f"integer >= {lo}"
            raise WeaveError(f"espolin: parameter '{nm}' = {v!r} is invalid; allowed: {rng}")
    items = _zones(zones)
    if split_components:
        items = [(f"{name}#{k}", c) for name, z in items for k, c in enumerate(connected_components(z))]
    out = []
    for name, z in items:
        n_picks, n_ends = z.shape
        first, last = weft_runs(z, "brocaded", int(margin), int(min_length))
        present = run_mask(first, last, n_ends)
        tie_pos, _ = tie_positions(np.arange(n_picks), n_ends, "diagonal", binding_step=step,
                                   binding_shift=int(binding_shift), binding_offset=int(binding_offset))
        on = present & z
        tie = on & tie_pos
        face = on & ~tie
        out.append(SupplementaryWeft(name, z, present, face, tie, first, last))
    return out


# ----------------------------------------------------------------------------------------------
# Lampas
# ----------------------------------------------------------------------------------------------

def binding_ends(n_ends: int, ratio: int, offset: int) -> np.ndarray:
    """Main end to the left of each binding end: binding end ``b`` lies half way between main ends
    ``b * ratio + offset`` and ``b * ratio + offset + 1`` (one binding end per ``ratio`` main ends);
    as many binding ends as fit inside the main warp."""
    last = n_ends - 2 - offset
    n = last // ratio + 1 if last >= 0 else 0
    return np.arange(n, dtype=np.int64) * ratio + offset


@dataclass(frozen=True)
class LampasWeft:
    """Per-crossing data of one lampas pattern weft.

    Arrays ``(n_picks, n_ends)`` at the main ends: ``present`` (the weft exists at this crossing),
    ``face`` (inside its zone: over the main end, on the face; elsewhere under it, on the back).
    Arrays ``(n_picks, n_binding)`` at the binding ends (``binding_left[b]``: the main end to the
    left of binding end ``b``): ``at_binding`` (the weft passes the binding end: present at both
    main ends around it), ``face_at_binding`` (on the face there: face at both), ``binding_over``
    (the binding end passes over this weft: the binding weave), ``tie_face`` (binding end over
    the weft on the face: seen on the face), ``tie_back`` (binding end under it on the back)."""
    name: str
    zone: np.ndarray
    present: np.ndarray
    face: np.ndarray
    first: np.ndarray
    last: np.ndarray
    binding_left: np.ndarray
    at_binding: np.ndarray
    face_at_binding: np.ndarray
    binding_over: np.ndarray
    tie_face: np.ndarray
    tie_back: np.ndarray


def lampas(zones: Any, *, binding_weave: Any = "tabby", ratio: int = 4, offset: int = 0,
           continuous: bool = True) -> list[LampasWeft]:
    """Lampas: pattern wefts on a ground of main warp and main weft, bound by a separate binding warp.

    The main warp weaves the ground with the main (ground) weft only (not described here). The
    binding warp has one end per ``ratio`` main ends, binding end ``b`` half way between main
    ends ``b * ratio + offset`` and ``+ 1``; it interlaces with the pattern wefts only, in
    ``binding_weave`` (a weave unit or spec string; default tabby): ``B[i mod p, b mod e] = 1``
    means binding end ``b`` passes over the pattern wefts of pick row ``i``. Inside its zone a
    pattern weft lies on the face (over the main ends), elsewhere on the back (under them); so the
    binding warp ties it on the face where it rises over it in the figure (``tie_face``) and on
    the back where it passes under it outside (``tie_back``); elsewhere the binding end lies
    between the weft and the ground. ``continuous=True`` (default): the pattern weft runs selvage
    to selvage on every pick (lancé); ``False``: brocaded, only between the zone's first and last
    crossing of each row (as :func:`espolin`).
    """
    for nm, v, lo in (("ratio", ratio, 2), ("offset", offset, 0)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            raise WeaveError(f"lampas: parameter '{nm}' = {v!r} is invalid; allowed: integer >= {lo}")
    if offset >= ratio:
        raise WeaveError(f"lampas: parameter 'offset' = {offset!r} is invalid; allowed: integer in [0, {ratio - 1}]")
    B = _weave(binding_weave, "binding weave")
    out = []
    for name, z in _zones(zones):
        n_picks, n_ends = z.shape
        left = binding_ends(n_ends, int(ratio), int(offset))
        first, last = weft_runs(z, "continuous" if continuous else "brocaded")
        present = run_mask(first, last, n_ends)
        face = z & present
        at_b = present[:, left] & present[:, left + 1]
        face_b = at_b & face[:, left] & face[:, left + 1]
        i = np.arange(n_picks)[:, None]
        b = np.arange(len(left))[None, :]
        over = B[i % B.shape[0], b % B.shape[1]] == 1
        out.append(LampasWeft(name, z, present, face, first, last, left, at_b, face_b, over,
                              face_b & over, at_b & ~face_b & ~over))
    return out
