"""Named weave units (pure numpy).

A *weave unit* is a ``numpy.ndarray`` of dtype ``uint8`` and shape ``(n_picks, n_ends)``:

* ``W[i, j] == 1``: warp end ``j`` is over (on the face of) weft pick ``i`` at that crossing
  (a "warp riser" on point paper);
* ``W[i, j] == 0``: the weft is over the warp there.

Pick index ``i`` increases in +y, end index ``j`` in +x, seen from the face (+z). The renderer tiles
the unit over the whole fabric with modulo indexing (see :func:`tile`).

Twill direction: a **Z twill** has its diagonal rising to the right (lower left to upper right, like
the middle stroke of the letter Z) when the face is seen with the warp vertical; in index terms the
warp-over positions shift **+1 end per +1 pick** (``W[i + 1, j + 1] == W[i, j]``). An **S twill** is
the mirror image (``W[i + 1, j - 1] == W[i, j]``). This is the usual textile definition, the same
letter rule as for yarn twist (the letter whose middle stroke slants like the diagonal; a Z twill is
also called a right-hand twill; Emery, *The Primary Structures of Fabrics*). Checked against
Virtual Loom: all its twill assets are Z twills by this rule.

Every entry of the registry (:data:`WEAVES`) carries its textile name as key, its aliases, its
parameters (type, default, allowed range) and a definition. :func:`weave_unit` builds a unit by name;
:func:`parse_weave_spec` builds one from a compact string such as ``"satin(n=8, step=3)"``.
"""
from __future__ import annotations

import re
import unicodedata
from dataclasses import dataclass, field
from math import gcd
from typing import Any, Callable

import numpy as np

from ..errors import FabricError

__all__ = [
    "WeaveError", "Param", "WeaveSpec", "WEAVES", "weave_unit", "weave_names", "get_weave_spec",
    "describe_weaves", "parse_weave_spec", "tile", "validate_unit", "face_of", "float_lengths",
    "satin_default_step", "satin_valid_steps", "SATIN_DEFAULT_STEPS",
    "tabby", "extended_tabby", "gros_de_tours", "gros_warp", "gros_weft", "natte", "louisine",
    "twill", "batavia", "roman_twill", "satin", "queen_satin", "crowfoot_satin", "irregular_satin",
]


class WeaveError(FabricError):
    """Invalid weave name, weave parameter or weave data. The message names the parameter / location."""


# ----------------------------------------------------------------------------------------------
# Helpers on weave units
# ----------------------------------------------------------------------------------------------

def validate_unit(W: Any, what: str = "weave unit") -> np.ndarray:
    """Return ``W`` as a C-contiguous uint8 (n_picks, n_ends) array of 0/1, or raise :class:`WeaveError`."""
    a = np.asarray(W)
    if a.ndim != 2 or a.shape[0] < 1 or a.shape[1] < 1:
        raise WeaveError(f"{what}: expected a non-empty 2-D array (n_picks, n_ends), got shape {a.shape}")
    if a.dtype == bool:
        a = a.astype(np.uint8)
    if not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
        raise WeaveError(f"{what}: expected integer 0/1 values, got dtype {a.dtype}")
    bad = ~((a == 0) | (a == 1))
    if bad.any():
        i, j = map(int, np.argwhere(bad)[0])
        raise WeaveError(f"{what}: values must be 0 or 1; W[{i}, {j}] = {a[i, j]!r}")
    return np.ascontiguousarray(a, dtype=np.uint8)


def tile(W: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Tile unit ``W`` over ``shape = (n_picks, n_ends)`` with modulo indexing (``out[i, j] = W[i % p, j % e]``)."""
    W = validate_unit(W)
    n_picks, n_ends = (int(shape[0]), int(shape[1]))
    if n_picks < 1 or n_ends < 1:
        raise WeaveError(f"tile: shape must be positive, got {shape}")
    ii = np.arange(n_picks) % W.shape[0]
    jj = np.arange(n_ends) % W.shape[1]
    return np.ascontiguousarray(W[np.ix_(ii, jj)])


def face_of(W: np.ndarray) -> str:
    """``"warp"`` when more crossings show the warp (W=1) than the weft, ``"weft"`` for the reverse, else ``"even"``."""
    W = validate_unit(W)
    s = int(W.sum()) * 2 - W.size
    return "warp" if s > 0 else ("weft" if s < 0 else "even")


def float_lengths(W: np.ndarray) -> tuple[int, int]:
    """Longest (warp float, weft float) of the tiled unit, in crossings.

    A warp float is a run of consecutive picks along one end with the warp over (W=1); a weft float a
    run of consecutive ends along one pick with the weft over (W=0). Runs wrap around the unit (the
    fabric is tiled); a yarn that never interlaces gives its whole repeat length.
    """
    W = validate_unit(W)

    def longest(line: np.ndarray, value: int) -> int:
        if (line == value).all():
            return line.size
        # rotate so the line starts just after a non-matching element, then take the longest run
        k = int(np.flatnonzero(line != value)[0])
        r = np.roll(line, -k - 1) == value
        best = run = 0
        for x in r:
            run = run + 1 if x else 0
            best = max(best, run)
        return best

    warp = max(longest(W[:, j], 1) for j in range(W.shape[1]))
    weft = max(longest(W[i, :], 0) for i in range(W.shape[0]))
    return warp, weft


# ----------------------------------------------------------------------------------------------
# Parameter checking
# ----------------------------------------------------------------------------------------------

def _int(weave: str, name: str, value: Any, lo: int | None = None, hi: int | None = None,
         rng: str | None = None) -> int:
    if isinstance(value, (bool, np.bool_)):
        raise WeaveError(f"{weave}: parameter '{name}' must be an integer, got {value!r}")
    if isinstance(value, str):
        v = value.strip()
        if not re.fullmatch(r"[+-]?\d+", v):
            raise WeaveError(f"{weave}: parameter '{name}' must be an integer, got {value!r}")
        value = int(v)
    if isinstance(value, (float, np.floating)) and float(value).is_integer():
        value = int(value)
    if not isinstance(value, (int, np.integer)):
        raise WeaveError(f"{weave}: parameter '{name}' must be an integer, got {value!r}")
    value = int(value)
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        if rng is None:
            rng = (f"{lo} <= {name} <= {hi}" if lo is not None and hi is not None
                   else f"{name} >= {lo}" if lo is not None else f"{name} <= {hi}")
        raise WeaveError(f"{weave}: parameter '{name}' = {value} is out of range; allowed: {rng}")
    return value


def _int_seq(weave: str, name: str, value: Any, lo: int = 1, min_len: int = 1) -> tuple[int, ...]:
    if isinstance(value, str):
        parts = [p for p in re.split(r"[\s,;/]+", value.strip().strip("()[]")) if p]
        value = parts
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        value = (value,)
    try:
        seq = list(value)
    except TypeError:
        raise WeaveError(f"{weave}: parameter '{name}' must be a sequence of integers, got {value!r}") from None
    out = tuple(_int(weave, f"{name}[{k}]", v, lo=lo) for k, v in enumerate(seq))
    if len(out) < min_len:
        raise WeaveError(f"{weave}: parameter '{name}' needs at least {min_len} entr{'y' if min_len == 1 else 'ies'}, "
                         f"got {out!r}")
    return out


def _choice(weave: str, name: str, value: Any, choices: tuple[str, ...]) -> str:
    if not isinstance(value, str):
        raise WeaveError(f"{weave}: parameter '{name}' must be one of {', '.join(choices)}; got {value!r}")
    v = value.strip()
    for c in choices:
        if v.lower() == c.lower():
            return c
    raise WeaveError(f"{weave}: parameter '{name}' = {value!r} is invalid; allowed: {', '.join(choices)}")


def _face_apply(W: np.ndarray, face: str, natural: str) -> np.ndarray:
    """``W`` is built with face ``natural``; invert it when the other face is requested."""
    return W if face == natural else (1 - W).astype(np.uint8)


# ----------------------------------------------------------------------------------------------
# Tabby family
# ----------------------------------------------------------------------------------------------

def tabby() -> np.ndarray:
    """Tabby (plain weave): ``W[i, j] = 1`` where ``i + j`` is even -> ``[[1, 0], [0, 1]]``."""
    return np.array([[1, 0], [0, 1]], dtype=np.uint8)


def _groups(seq: tuple[int, ...]) -> np.ndarray:
    """Group index of each thread for consecutive groups of the given sizes."""
    return np.repeat(np.arange(len(seq)), seq)


def extended_tabby(warp_floats: Any = (1, 1), weft_floats: Any = (1, 1)) -> np.ndarray:
    """Extended tabby: a tabby in which groups of picks and/or groups of ends work as one thread.

    ``warp_floats`` lists the sizes of consecutive groups of **picks** woven in the same shed (the warp
    floats over that many picks); ``weft_floats`` the sizes of consecutive groups of **ends** raised
    together (the weft floats over that many ends). Groups alternate between the two tabby sheds:
    ``W[i, j] = 1`` where ``g(i) + h(j)`` is even, ``g``/``h`` being the group index of pick ``i`` /
    end ``j`` (pick 0 and end 0 start group 0). A sequence of odd length is repeated twice so the
    alternation closes. Unit shape: ``(sum(warp_floats), sum(weft_floats))`` (after doubling).
    This is the notation of Virtual Loom's "Extended tabby (b.u. …; b.t. …)" units: b.u. = warp
    floats (bastas de urdimbre), b.t. = weft floats (bastas de trama).
    """
    wf = _int_seq("extended_tabby", "warp_floats", warp_floats, lo=1)
    tf = _int_seq("extended_tabby", "weft_floats", weft_floats, lo=1)
    if len(wf) % 2:
        wf = wf + wf
    if len(tf) % 2:
        tf = tf + tf
    g = _groups(wf)
    h = _groups(tf)
    return ((g[:, None] + h[None, :]) % 2 == 0).astype(np.uint8)


def gros_de_tours(picks: Any = 2) -> np.ndarray:
    """Gros de Tours: tabby with ``picks`` (default 2) picks together in each shed (weft-way ribs)."""
    p = _int("gros_de_tours", "picks", picks, lo=2)
    return extended_tabby(warp_floats=(p, p))


def gros_warp(n: Any = 2, m: Any = None) -> np.ndarray:
    """Warp rib ("gros" by the warp): picks grouped alternately ``n`` and ``m`` (default ``m = n``) per shed.

    The warp floats over ``n`` then ``m`` picks and covers the weft: warp-faced ribs across the cloth.
    Unit ``(n + m, 2)``. ``gros_warp(2)`` equals ``gros_de_tours()``. Virtual Loom's "Gros warp 3e2"
    is ``gros_warp(3, 2)``.
    """
    n = _int("gros_warp", "n", n, lo=1)
    m = n if m is None else _int("gros_warp", "m", m, lo=1)
    if n + m < 3:
        raise WeaveError("gros_warp: parameters 'n' + 'm' must be >= 3 (n = m = 1 is tabby)")
    return extended_tabby(warp_floats=(n, m))


def gros_weft(n: Any = 2, m: Any = None) -> np.ndarray:
    """Weft rib ("gros" by the weft): ends grouped alternately ``n`` and ``m`` (default ``m = n``) per shed.

    The weft floats over ``n`` then ``m`` ends: weft-faced ribs along the warp. Unit ``(2, n + m)``;
    ``gros_weft(n, m) == gros_warp(n, m).T``.
    """
    n = _int("gros_weft", "n", n, lo=1)
    m = n if m is None else _int("gros_weft", "m", m, lo=1)
    if n + m < 3:
        raise WeaveError("gros_weft: parameters 'n' + 'm' must be >= 3 (n = m = 1 is tabby)")
    return extended_tabby(weft_floats=(n, m))


def natte(n: Any = 2, m: Any = None) -> np.ndarray:
    """Natté (basket weave): tabby with ``n`` ends and ``m`` (default ``m = n``) picks working together.

    Unit ``(2m, 2n)``: blocks of ``m`` picks x ``n`` ends alternate like a checkerboard.
    """
    n = _int("natte", "n", n, lo=2)
    m = n if m is None else _int("natte", "m", m, lo=1)
    return extended_tabby(warp_floats=(m, m), weft_floats=(n, n))


def louisine(ends: Any = 2) -> np.ndarray:
    """Louisine: basket of ``ends`` (default 2) ends x 1 pick -> unit ``(2, 2 * ends)``."""
    e = _int("louisine", "ends", ends, lo=2)
    return extended_tabby(warp_floats=(1, 1), weft_floats=(e, e))


# ----------------------------------------------------------------------------------------------
# Twills
# ----------------------------------------------------------------------------------------------

def _twill_from_row(weave: str, base: np.ndarray, direction: str) -> np.ndarray:
    d = _choice(weave, "direction", direction, ("Z", "S"))
    n = base.size
    s = 1 if d == "Z" else -1
    i = np.arange(n)[:, None]
    j = np.arange(n)[None, :]
    return base[(j - s * i) % n].astype(np.uint8)


def twill(up: Any = None, down: Any = None, direction: str = "Z", floats: Any = None) -> np.ndarray:
    """Twill ``up/down``: along each pick the warp is over ``up`` ends then under ``down`` ends, and the
    pattern moves one end per pick: +1 for a Z twill, -1 for an S twill (see module docstring).

    Defaults: ``up = 2``, ``down = 1``. ``up > down`` is warp-faced, ``up < down`` weft-faced,
    ``up == down`` even-sided. ``floats`` gives a multiple (compound) twill instead, as alternating
    (over, under, over, under, …) float lengths, e.g. ``floats=(2, 1, 1, 2)``; it may not be combined
    with ``up``/``down``.
    Unit ``(n, n)`` with ``n = up + down`` (or ``sum(floats)``); ``n >= 3``.
    Row ``i = 0`` starts with the warp-over run at end 0.
    """
    if floats is not None:
        if up is not None or down is not None:
            raise WeaveError("twill: give either 'up'/'down' or 'floats', not both")
        fl = _int_seq("twill", "floats", floats, lo=1, min_len=2)
        if len(fl) % 2:
            raise WeaveError(f"twill: parameter 'floats' needs an even number of entries "
                             f"(over, under, …), got {fl!r}")
    else:
        fl = (_int("twill", "up", 2 if up is None else up, lo=1),
              _int("twill", "down", 1 if down is None else down, lo=1))
    n = sum(fl)
    if n < 3:
        raise WeaveError(f"twill: repeat up + down (sum of floats) = {n} must be >= 3 (1/1 is tabby)")
    base = np.concatenate([np.full(f, 1 - (k % 2), dtype=np.uint8) for k, f in enumerate(fl)])
    return _twill_from_row("twill", base, direction)


def batavia(n: Any = 2, direction: str = "Z") -> np.ndarray:
    """Batavia: the even-sided twill ``n/n`` (default 2/2) of even repeat ``2n``.

    Definition: a twill without a wrong side, warp and weft showing in equal proportion on both faces
    (Italian usage: *batavia*, a twill derived from the simple twill of even repeat, "senza rovescio",
    warp and weft visible in the same proportion). Note that Virtual Loom's asset "Batavia twill
    (2e.1 b.2,1)" is a 3-end 1/2 Z twill (white = warp over), which is not even-sided; this library
    follows the even-sided definition (that asset is ``twill(1, 2)``).
    """
    k = _int("batavia", "n", n, lo=2)
    return twill(k, k, direction)


def roman_twill(n: Any = 8, direction: str = "Z", face: str = "warp") -> np.ndarray:
    """Roman twill of ``n`` (even, >= 6, default 8): a multiple twill whose pick sequence is
    ``(1/1) x (n/2 - 2)`` followed by ``3/1`` (over 1, under 1, …, over 3, under 1), stepping one end
    per pick.

    Source: Virtual Loom (SILKNOW) weave library, "Roman twill (7e.1 b.1,1,1,1,1,3)" (n = 8) and
    "Roman twill (9e.1 b.1,1,1,1,1,1,1,3)" (n = 10), read with Virtual Loom's colour convention (white =
    warp over): warp floats 1, …, 1, 3 and weft floats of 1, Z direction (both assets are reproduced
    exactly, up to the unit's origin), so the face is warp-dominant
    (``face="warp"``, (n/2 + 1)/n warp); ``face="weft"`` gives the inverse. We found no independent
    (e.g. CIETA) definition to confirm it.
    """
    k = _int("roman_twill", "n", n, lo=6)
    if k % 2:
        raise WeaveError(f"roman_twill: parameter 'n' = {k} must be even (allowed: 6, 8, 10, …)")
    f = _choice("roman_twill", "face", face, ("warp", "weft"))
    fl = (1, 1) * (k // 2 - 2) + (3, 1)
    base = np.concatenate([np.full(x, 1 - (q % 2), dtype=np.uint8) for q, x in enumerate(fl)])
    return _face_apply(_twill_from_row("roman_twill", base, direction), f, "warp")


# ----------------------------------------------------------------------------------------------
# Satins
# ----------------------------------------------------------------------------------------------

def satin_valid_steps(n: int) -> list[int]:
    """Steps ``k`` giving a regular satin of ``n``: ``2 <= k <= n - 2`` and ``gcd(k, n) == 1``."""
    return [k for k in range(2, n - 1) if gcd(k, n) == 1]


def _satin_min_dist2(n: int, k: int) -> int:
    best = n * n
    for i in range(1, n):
        for di in (i, i - n):
            for dj in ((k * i) % n, (k * i) % n - n):
                best = min(best, di * di + dj * dj)
    return best


def satin_default_step(n: int) -> int:
    """Default step: the valid step whose binding points are spread most evenly (largest smallest
    distance between binding points on the torus), the smallest such step on ties."""
    ks = satin_valid_steps(n)
    if not ks:
        raise WeaveError(f"satin: no regular satin of n = {n}")
    return max(ks, key=lambda k: (_satin_min_dist2(n, k), -k))


#: Default step ("décochement") per satin size, from :func:`satin_default_step`; n and n - k are mirrors.
SATIN_DEFAULT_STEPS = {n: satin_default_step(n) for n in (5, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16)}


def satin(n: Any = 5, step: Any = None, face: str = "warp") -> np.ndarray:
    """Regular satin of ``n`` (n = 5, 7, 8, 9, 10, …; there is none of 4 or 6) with step ``k``.

    Binding points (the one crossing per pick and per end where the face yarn goes under) lie at
    ``(i, (k * i) mod n)``: the binding point moves ``k`` ends per pick (the *step*, French
    *décochement*, counted in ends from one pick to the next). ``k`` must satisfy ``1 < k < n - 1`` and
    ``gcd(k, n) == 1``; steps ``k`` and ``n - k`` give mirror-image satins (CIETA-style names such as
    "satin of 8 (5 e 3)" name both). Default step: :data:`SATIN_DEFAULT_STEPS`
    (5:2, 7:2, 8:3, 9:2, 10:3, 11:3, 12:5, 13:5, 14:3, 15:4, 16:3).
    ``face="warp"`` (default, the silk satin): W = 1 except W = 0 at the binding points, so each pick and
    each end has exactly one weft-over crossing; ``face="weft"`` (sateen): the inverse.
    """
    n = _int("satin", "n", n, lo=5)
    ks = satin_valid_steps(n)
    if not ks:
        raise WeaveError(f"satin: parameter 'n' = {n} has no regular satin (no step 1 < k < n-1 coprime "
                         f"with n); use 'queen_satin' (6) or 'crowfoot_satin' (4) or 'irregular_satin'")
    f = _choice("satin", "face", face, ("warp", "weft"))
    if step is None:
        k = SATIN_DEFAULT_STEPS.get(n) or satin_default_step(n)
    else:
        k = _int("satin", "step", step)
        if k not in ks:
            why = ("is not coprime with n" if 1 < k < n - 1 else f"must satisfy 1 < step < n-1 = {n - 1}")
            raise WeaveError(f"satin: parameter 'step' = {k} {why} = {n}; allowed steps for n = {n}: "
                             f"{', '.join(map(str, ks))}")
    W = np.ones((n, n), dtype=np.uint8)
    i = np.arange(n)
    W[i, (k * i) % n] = 0
    return _face_apply(W, f, "warp")


def irregular_satin(n: Any = 6, steps: Any = (4, 3), face: str = "warp") -> np.ndarray:
    """Irregular satin of ``n`` picks with a rectangular weave unit, given by its end-to-end steps.

    Definition: every end has exactly one binding point (one pick where the face warp goes under). The
    binding pick of end ``j + 1`` is that of end ``j`` plus ``steps[j mod r]`` (mod ``n``), starting at
    pick 0 for end 0; the steps cycle. The unit therefore has ``n`` picks and ``E = r * L`` ends, with
    ``L`` the smallest count such that ``L * sum(steps) ≡ 0 (mod n)``. Each step must satisfy
    ``2 <= s <= n - 2`` (binding points of neighbouring ends never touch) and every pick must receive
    the same number ``E / n`` of binding points; otherwise :class:`WeaveError`. This is Virtual Loom's
    "Irregular satin (rectangular weave unit) (6p.e.4,3)" notation: ``n = 6`` picks, steps 4, 3 (unit
    6 x 12); "(7p.e.3,2)" is 7 x 14 and "(7p.e.3,2,3)" 7 x 21. Constant steps give a regular satin
    counted along the ends. ``face="weft"`` inverts.
    """
    n = _int("irregular_satin", "n", n, lo=5)
    st = _int_seq("irregular_satin", "steps", steps, lo=1)
    f = _choice("irregular_satin", "face", face, ("warp", "weft"))
    for k, s in enumerate(st):
        if not 2 <= s <= n - 2:
            raise WeaveError(f"irregular_satin: parameter 'steps[{k}]' = {s} is out of range; allowed: "
                             f"2 <= step <= n-2 = {n - 2}")
    total = sum(st) % n
    L = n // gcd(n, total) if total else 1
    E = len(st) * L
    if E % n:
        raise WeaveError(f"irregular_satin: steps {st} with n = {n} give a unit of {E} ends, not a multiple "
                         f"of n = {n}, so the picks cannot all be bound equally; change 'steps'")
    p = np.concatenate([[0], np.cumsum(np.tile(st, L))[:-1]]) % n
    counts = np.bincount(p, minlength=n)
    if (counts != E // n).any():
        unbound = np.flatnonzero(counts == 0)
        raise WeaveError(f"irregular_satin: steps {st} with n = {n} bind picks unevenly "
                         f"(binding points per pick: {counts.tolist()}; unbound picks: {unbound.tolist()}); "
                         f"change 'steps'")
    W = np.ones((n, E), dtype=np.uint8)
    W[p, np.arange(E)] = 0
    return _face_apply(W, f, "warp")


def queen_satin(face: str = "warp") -> np.ndarray:
    """Queen satin: the 6-end irregular satin with end-to-end steps 2, 3, 4, 4, 3, 2 (unit 6 x 6).

    Source: Virtual Loom (SILKNOW) weave library, "Queen satin (6p.e.2,3,4,4,3,2)"; its binding order
    (picks 1, 3, 6, 4, 2, 5 on ends 1…6) is the classic 6-end irregular satin. The 4-end irregular
    ("crowfoot") satin is :func:`crowfoot_satin`.
    """
    f = _choice("queen_satin", "face", face, ("warp", "weft"))
    return irregular_satin(6, (2, 3, 4, 4, 3, 2), f)


def crowfoot_satin(face: str = "warp") -> np.ndarray:
    """4-end irregular satin ("crowfoot", broken twill 3/1): binding points on ends 0, 1, 3, 2 of picks 0…3.

    A regular satin of 4 does not exist; this one has one binding point per pick and per end, but
    neighbouring binding points touch at the corners (steps 1, 2, -1, 2). ``face="warp"`` is the warp-
    faced 3/1 form, ``face="weft"`` the 1/3 form.
    """
    f = _choice("crowfoot_satin", "face", face, ("warp", "weft"))
    W = np.ones((4, 4), dtype=np.uint8)
    W[np.arange(4), [0, 1, 3, 2]] = 0
    return _face_apply(W, f, "warp")


# ----------------------------------------------------------------------------------------------
# Registry
# ----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Param:
    name: str
    kind: str  # "int", "int?", "ints", "choice"
    default: Any
    doc: str
    choices: tuple[str, ...] = ()


@dataclass(frozen=True)
class WeaveSpec:
    name: str
    func: Callable[..., np.ndarray]
    params: tuple[Param, ...]
    doc: str
    aliases: tuple[str, ...] = field(default_factory=tuple)

    def build(self, **params: Any) -> np.ndarray:
        allowed = [p.name for p in self.params]
        for k in params:
            if k not in allowed:
                raise WeaveError(f"{self.name}: unknown parameter '{k}'; allowed: "
                                 f"{', '.join(allowed) if allowed else '(none)'}")
        return validate_unit(self.func(**params), self.name)


_DIR = Param("direction", "choice", "Z", "twill direction: Z (diagonal rising to the right) or S", ("Z", "S"))


def _face(default: str = "warp") -> Param:
    return Param("face", "choice", default, "warp: warp-faced form; weft: its inverse", ("warp", "weft"))


WEAVES: dict[str, WeaveSpec] = {}
_ALIASES: dict[str, str] = {}


def _register(spec: WeaveSpec) -> None:
    WEAVES[spec.name] = spec
    for key in (spec.name,) + spec.aliases:
        k = _norm(key)
        if k in _ALIASES and _ALIASES[k] != spec.name:
            raise RuntimeError(f"duplicate weave alias {key!r}")
        _ALIASES[k] = spec.name


def _norm(name: str) -> str:
    s = unicodedata.normalize("NFKD", str(name)).encode("ascii", "ignore").decode()
    return re.sub(r"[\s\-_.']+", "_", s.strip().lower()).strip("_")


for _spec in [
    WeaveSpec("tabby", tabby, (), "tabby / plain weave: [[1, 0], [0, 1]] (W = 1 where i + j is even)",
              ("plain", "plain_weave", "taffeta", "tafetan")),
    WeaveSpec("extended_tabby", extended_tabby, (
        Param("warp_floats", "ints", (1, 1), "sizes of consecutive pick groups in the same shed (warp floats)"),
        Param("weft_floats", "ints", (1, 1), "sizes of consecutive end groups raised together (weft floats)")),
        "extended tabby: tabby with groups of picks / ends working as one (see extended_tabby())",
        ("cannele", "tabby_extended")),
    WeaveSpec("gros_de_tours", gros_de_tours, (Param("picks", "int", 2, "picks per shed (>= 2)"),),
              "gros de Tours: tabby with 2 (or more) picks together in each shed", ("grosgrain_tours",)),
    WeaveSpec("gros_warp", gros_warp, (Param("n", "int", 2, "picks in the first shed group (>= 1)"),
                                       Param("m", "int?", None, "picks in the second group (default n)")),
              "warp rib: picks grouped n, m per shed (warp-faced ribs)", ("warp_rib", "gros_by_warp")),
    WeaveSpec("gros_weft", gros_weft, (Param("n", "int", 2, "ends in the first group (>= 1)"),
                                       Param("m", "int?", None, "ends in the second group (default n)")),
              "weft rib: ends grouped n, m per shed (weft-faced ribs)", ("weft_rib", "gros_by_weft")),
    WeaveSpec("natte", natte, (Param("n", "int", 2, "ends per group (>= 2)"),
                               Param("m", "int?", None, "picks per group (default n)")),
              "natté / basket weave n x n", ("natté", "basket", "basket_weave", "hopsack")),
    WeaveSpec("louisine", louisine, (Param("ends", "int", 2, "ends per group (>= 2)"),),
              "louisine: basket of 2 ends x 1 pick", ("lousine",)),
    WeaveSpec("twill", twill, (Param("up", "int", 2, "warp float along a pick (>= 1)"),
                               Param("down", "int", 1, "weft float along a pick (>= 1)"), _DIR,
                               Param("floats", "ints", None, "multiple twill: over, under, over, … lengths")),
              "twill up/down, Z or S (warp-faced if up > down, weft-faced if up < down)", ("serge", "sarga")),
    WeaveSpec("batavia", batavia, (Param("n", "int", 2, "float length (>= 2): twill n/n"), _DIR),
              "Batavia: even-sided twill n/n (default 2/2)", ("batavia_twill",)),
    WeaveSpec("roman_twill", roman_twill, (Param("n", "int", 8, "repeat (even, >= 6)"), _DIR, _face()),
              "Roman twill: multiple twill (1/1)x(n/2-2) + 3/1 (Virtual Loom definition)", ()),
    WeaveSpec("satin", satin, (Param("n", "int", 5, "repeat: 5, 7, 8, 9, 10, …"),
                               Param("step", "int?", None, "step 1 < k < n-1, coprime with n (default table)"),
                               _face()),
              "regular satin of n with step k", ("regular_satin", "raso", "satin_regular")),
    WeaveSpec("queen_satin", queen_satin, (_face(),),
              "queen satin: 6-end irregular satin, steps 2,3,4,4,3,2 (Virtual Loom)", ("satin_de_la_reine",)),
    WeaveSpec("crowfoot_satin", crowfoot_satin, (_face(),),
              "4-end irregular (crowfoot) satin / broken twill 3/1", ("irregular_satin_4", "satin_4",
                                                                       "broken_twill", "crowfoot")),
    WeaveSpec("irregular_satin", irregular_satin, (Param("n", "int", 6, "picks in the unit (>= 5)"),
                                                   Param("steps", "ints", (4, 3), "end-to-end steps, 2..n-2"),
                                                   _face()),
              "irregular satin with a rectangular weave unit (n picks x r*L ends)",
              ("irregular_satin_rectangular", "rectangular_satin")),
]:
    _register(_spec)


def weave_names() -> list[str]:
    """Canonical registry names."""
    return list(WEAVES)


def get_weave_spec(name: str) -> WeaveSpec:
    """Registry entry for a name or alias (case, accents, spaces and hyphens ignored)."""
    key = _norm(name)
    if key not in _ALIASES:
        raise WeaveError(f"unknown weave {name!r}; known weaves: {', '.join(WEAVES)} "
                         f"(aliases: {', '.join(sorted(a for a in _ALIASES if a not in WEAVES))})")
    return WEAVES[_ALIASES[key]]


def weave_unit(name: str, **params: Any) -> np.ndarray:
    """Build the weave unit ``name`` (a registry name or alias) with ``params``; see :data:`WEAVES`."""
    return get_weave_spec(name).build(**params)


def describe_weaves() -> str:
    """Human-readable table of the registry: name, aliases, parameters with defaults, definition."""
    lines = []
    for s in WEAVES.values():
        ps = ", ".join(f"{p.name}={p.default!r}" for p in s.params)
        al = f" (aliases: {', '.join(s.aliases)})" if s.aliases else ""
        lines.append(f"{s.name}({ps}){al}: {s.doc}")
    return "\n".join(lines)


def _split_args(text: str) -> list[str]:
    out, depth, cur = [], 0, []
    for ch in text:
        if ch in "([":
            depth += 1
        elif ch in ")]":
            depth -= 1
        if ch == "," and depth == 0:
            out.append("".join(cur))
            cur = []
        else:
            cur.append(ch)
    if "".join(cur).strip():
        out.append("".join(cur))
    return [a.strip() for a in out if a.strip()]


def parse_weave_spec(text: str) -> np.ndarray:
    """Build a unit from ``"name"`` or ``"name(key=value, …)"``, e.g. ``"twill(up=3, down=1, direction=S)"``,
    ``"satin(n=8, step=3, face=weft)"``, ``"irregular_satin(n=7, steps=[3,2])"``. Values are coerced to
    the parameter's type; tuples may be written ``[3,2]``, ``(3,2)`` or ``3/2``."""
    if not isinstance(text, str):
        raise WeaveError(f"weave spec must be a string, got {type(text).__name__}")
    m = re.fullmatch(r"\s*([^\s()]+(?:\s+[^\s()]+)*)\s*(?:\((.*)\))?\s*", text, flags=re.S)
    if not m:
        raise WeaveError(f"weave spec {text!r}: expected 'name' or 'name(key=value, ...)'")
    spec = get_weave_spec(m.group(1))
    params: dict[str, Any] = {}
    for arg in _split_args(m.group(2) or ""):
        if "=" not in arg:
            raise WeaveError(f"weave spec {text!r}: argument {arg!r} must be key=value")
        k, v = (s.strip() for s in arg.split("=", 1))
        if k in params:
            raise WeaveError(f"weave spec {text!r}: parameter '{k}' given twice")
        params[k] = v
    # coerce strings by declared kind (validation proper happens in the builder)
    kinds = {p.name: p.kind for p in spec.params}
    for k, v in list(params.items()):
        if kinds.get(k) == "int?" and v.lower() in ("none", ""):
            params[k] = None
    return spec.build(**params)
