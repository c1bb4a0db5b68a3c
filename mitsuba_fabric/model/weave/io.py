"""Weave-unit parsers and writers: inline matrix text, binary images, WIF weaving drafts.

All readers return a weave unit (uint8, shape ``(n_picks, n_ends)``, ``W[i, j] = 1`` = warp end ``j``
over pick ``i``, pick index increasing in +y). Text and images are written **top row first**, so the
first text row / image row is the *highest* pick ``i = n_picks - 1``: readers flip vertically, writers
flip back. WIF drafts are numbered by thread (pick 1 is ``i = 0``, warp thread 1 is ``j = 0``) and are
not flipped.
"""
from __future__ import annotations

import os
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import FabricWarning
from .library import WeaveError, validate_unit

__all__ = [
    "parse_matrix_text", "format_matrix_text", "load_weave_image", "save_weave_image",
    "IMAGE_CONVENTIONS", "WifDraft", "parse_wif", "read_wif", "load_wif", "format_wif", "write_wif",
    "load_weave", "resolve_weave",
]


# ----------------------------------------------------------------------------------------------
# Inline matrix text
# ----------------------------------------------------------------------------------------------

def parse_matrix_text(text: str, *, source: str = "inline weave matrix") -> np.ndarray:
    """Parse a binary matrix written top row first.

    Rows are separated by newlines and/or ``;``. Inside a row, every ``0``/``1`` is one crossing;
    spaces, tabs and commas between them are ignored, so ``"1 0 1 0; 0 1 0 1"``, ``"1,0,1,0;0,1,0,1"``
    and ``"1010\\n0101"`` are the same matrix. Blank rows (e.g. leading/trailing newlines) are ignored.
    Any other character is an error naming its line and column (1-based, in ``text``); rows of unequal
    length are an error naming the row. The first row is the highest pick: the result is flipped so
    that ``W[n_picks - 1]`` is the first row written.
    """
    if not isinstance(text, str):
        raise WeaveError(f"{source}: expected a string, got {type(text).__name__}")
    rows: list[list[int]] = []
    row_pos: list[tuple[int, int]] = []   # (line, column) where each row starts
    cur: list[int] = []
    start: tuple[int, int] | None = None

    def close() -> None:
        nonlocal cur, start
        if cur:
            rows.append(cur)
            row_pos.append(start)  # type: ignore[arg-type]
        cur, start = [], None

    line, col = 1, 0
    for ch in text:
        col += 1
        if ch == "\n":
            close()
            line, col = line + 1, 0
        elif ch == ";":
            close()
        elif ch in "01":
            if start is None:
                start = (line, col)
            cur.append(1 if ch == "1" else 0)
        elif ch in " \t\r,":
            continue
        else:
            raise WeaveError(f"{source}: line {line}, column {col}: unexpected character {ch!r} "
                             f"(allowed: 0, 1, spaces or commas inside a row, newlines or ';' between rows)")
    close()
    if not rows:
        raise WeaveError(f"{source}: no matrix rows found (expected e.g. '1 0; 0 1' or '10\\n01')")
    n = len(rows[0])
    for r, (vals, (ln, cl)) in enumerate(zip(rows, row_pos)):
        if len(vals) != n:
            raise WeaveError(f"{source}: row {r + 1} (line {ln}, column {cl}) has {len(vals)} entries, "
                             f"but row 1 has {n}; all rows must have the same length")
    return np.ascontiguousarray(np.array(rows[::-1], dtype=np.uint8))


def format_matrix_text(W: Any, *, row_sep: str = "\n", col_sep: str = "") -> str:
    """Inverse of :func:`parse_matrix_text`: top row (highest pick) first. ``row_sep="; ", col_sep=" "``
    gives the one-line XML form ``"1 0; 0 1"``."""
    W = validate_unit(W)
    return row_sep.join(col_sep.join(str(int(v)) for v in row) for row in W[::-1])


# ----------------------------------------------------------------------------------------------
# Binary images
# ----------------------------------------------------------------------------------------------

#: Colour meaning "warp over" per convention. ``point_paper``: black (dark) squares are warp risers,
#: as on textile point paper. ``virtual_loom``: white (light) is warp over, as in Virtual Loom, whose
#: ``Pattern.Value`` returns true for non-zero pixels and whose ``Patch.WeaveWarp`` lifts the warp
#: (and ``WeaveWeft`` lowers the weft) where it is true.
IMAGE_CONVENTIONS = {"point_paper": "dark", "virtual_loom": "light"}


def _open_image(path: str | os.PathLike, what: str):
    try:
        from PIL import Image
    except ImportError as e:  # pragma: no cover - Pillow is a dependency
        raise WeaveError(f"{what}: reading images needs Pillow (pip install Pillow)") from e
    p = Path(path)
    if not p.is_file():
        raise WeaveError(f"{what}: file not found: {p}")
    try:
        im = Image.open(p)
        im.load()
    except Exception as e:
        raise WeaveError(f"{what}: cannot read image {p}: {e}") from e
    return im


def _image_gray(im, where: str, *, alpha: str) -> tuple[np.ndarray, bool]:
    """8-bit grey array (image rows top first) and whether all colour pixels were grey (R = G = B).

    ``alpha="error"``: any non-opaque pixel is an error; ``alpha="black"``: composite onto black.
    """
    mode = im.mode
    if mode in ("I", "I;16", "I;16B", "I;16L", "F") or mode.startswith("I;"):
        raise WeaveError(f"{where}: {mode} images (16/32-bit) are not supported; save it as an 8-bit image")
    if mode == "P":
        im = im.convert("RGBA")
        mode = "RGBA"
    if mode == "1":
        im = im.convert("L")
        mode = "L"
    if mode not in ("L", "LA", "RGB", "RGBA"):
        im = im.convert("RGBA")
        mode = "RGBA"
    a = np.asarray(im)
    if a.ndim == 2:
        return a.astype(np.uint8), True
    colour = a[..., :3] if mode.startswith("RGB") else a[..., :1]
    if mode.endswith("A"):
        al = a[..., -1]
        if (al < 255).any():
            if alpha == "error":
                y, x = map(int, np.argwhere(al < 255)[0])
                raise WeaveError(f"{where}: pixel (x={x}, y={y}) is not opaque (alpha {int(al[y, x])}); "
                                 f"weave images must be fully opaque")
            colour = (colour.astype(np.float64) * (al[..., None] / 255.0)).round().astype(np.uint8)
    if colour.shape[-1] == 1:
        return colour[..., 0].astype(np.uint8), True
    grey = bool((colour[..., 0] == colour[..., 1]).all() and (colour[..., 0] == colour[..., 2]).all())
    c = colour.astype(np.float64)
    luma = np.clip(np.round(0.299 * c[..., 0] + 0.587 * c[..., 1] + 0.114 * c[..., 2]), 0, 255)
    return (colour[..., 0].copy() if grey else luma.astype(np.uint8)), grey


def load_weave_image(path: str | os.PathLike, *, convention: str = "point_paper",
                     threshold: int | None = None) -> np.ndarray:
    """Read a weave unit from a black-and-white image with one pixel per crossing.

    ``convention="point_paper"`` (default): black = warp over (1), white = weft over (0).
    ``convention="virtual_loom"``: white = warp over, black = weft over (Virtual Loom's weave images).
    The top image row is the highest pick (the result is flipped vertically). Without ``threshold``,
    every pixel must be pure black (0) or pure white (255) and grey (R = G = B); anything else is an
    error naming the pixel. With ``threshold`` (0…254), a pixel is *light* when its grey level (luma
    for colour pixels) is greater than ``threshold``. Transparent pixels are an error. Palette, 1-bit,
    L, LA, RGB and RGBA images are accepted; 16-bit ones are not.
    """
    what = f"weave image {os.fspath(path)}"
    if convention not in IMAGE_CONVENTIONS:
        raise WeaveError(f"{what}: parameter 'convention' = {convention!r} is invalid; allowed: "
                         f"{', '.join(IMAGE_CONVENTIONS)}")
    if threshold is not None:
        if isinstance(threshold, bool) or not isinstance(threshold, (int, np.integer)) or not 0 <= threshold <= 254:
            raise WeaveError(f"{what}: parameter 'threshold' = {threshold!r} is invalid; allowed: integer 0…254")
    im = _open_image(path, what)
    g, grey = _image_gray(im, what, alpha="error")
    if threshold is None:
        if not grey:
            arr = np.asarray(im.convert("RGB"))
            bad = ~((arr[..., 0] == arr[..., 1]) & (arr[..., 0] == arr[..., 2]))
            y, x = map(int, np.argwhere(bad)[0])
            raise WeaveError(f"{what}: pixel (x={x}, y={y}) has colour {tuple(int(v) for v in arr[y, x])}; "
                             f"weave images must be pure black/white (or pass threshold=0…254)")
        bad = ~((g == 0) | (g == 255))
        if bad.any():
            y, x = map(int, np.argwhere(bad)[0])
            raise WeaveError(f"{what}: {int(bad.sum())} pixel(s) are neither black (0) nor white (255), "
                             f"e.g. (x={x}, y={y}) = {int(g[y, x])}; pass threshold=0…254 to binarise")
        light = g == 255
    else:
        light = g > threshold
    over = light if IMAGE_CONVENTIONS[convention] == "light" else ~light
    return np.ascontiguousarray(over[::-1].astype(np.uint8))


def save_weave_image(W: Any, path: str | os.PathLike, *, convention: str = "point_paper") -> None:
    """Write ``W`` as an 8-bit grey PNG (or any format Pillow infers from the suffix), one pixel per
    crossing, top row = highest pick, colours per ``convention`` (see :func:`load_weave_image`)."""
    from PIL import Image
    if convention not in IMAGE_CONVENTIONS:
        raise WeaveError(f"save_weave_image: parameter 'convention' = {convention!r} is invalid; allowed: "
                         f"{', '.join(IMAGE_CONVENTIONS)}")
    W = validate_unit(W)
    light = W[::-1] == 1 if IMAGE_CONVENTIONS[convention] == "light" else W[::-1] == 0
    Image.fromarray(np.where(light, 255, 0).astype(np.uint8), mode="L").save(os.fspath(path))


# ----------------------------------------------------------------------------------------------
# WIF (Weaving Information File, version 1.1)
# ----------------------------------------------------------------------------------------------

_TRUE = {"true", "yes", "on", "1", "y", "t"}
_FALSE = {"false", "no", "off", "0", "n", "f"}


@dataclass(frozen=True)
class WifDraft:
    """A parsed WIF draft. Thread/shaft/treadle numbers are 1-based as in the file.

    ``threading[e]`` = shafts of warp thread ``e + 1``; ``tieup[t]`` = shafts tied to treadle ``t``;
    ``treadling[p]`` = treadles of pick ``p + 1``; ``liftplan[p]`` = shafts of pick ``p + 1``.
    """
    source: str
    version: str
    rising_shed: bool
    shafts: int
    treadles: int | None
    ends: int
    picks: int
    threading: tuple[tuple[int, ...], ...]
    tieup: dict[int, tuple[int, ...]] | None
    treadling: tuple[tuple[int, ...], ...] | None
    liftplan: tuple[tuple[int, ...], ...] | None
    #: per warp end / weft pick: display sRGB in [0, 1] from the colour table (None: no colours)
    warp_colours: tuple[tuple[float, float, float], ...] | None = None
    weft_colours: tuple[tuple[float, float, float], ...] | None = None
    #: thread spacing and thickness in mm ([WARP] / [WEFT] Spacing, Thickness, Units; None: not given)
    warp_spacing: float | None = None
    weft_spacing: float | None = None
    warp_thickness: float | None = None
    weft_thickness: float | None = None

    def shafts_per_pick(self) -> tuple[tuple[int, ...], ...]:
        """Shafts moved by each pick: LIFTPLAN if present, else TIEUP x TREADLING."""
        if self.liftplan is not None:
            return self.liftplan
        assert self.tieup is not None and self.treadling is not None
        return tuple(tuple(sorted({s for t in ts for s in self.tieup.get(t, ())})) for ts in self.treadling)

    @property
    def drawdown(self) -> np.ndarray:
        """Weave unit (n_picks = WEFT Threads, n_ends = WARP Threads): threading x tie-up x treadling.

        Rising shed: end ``j`` is over pick ``i`` when one of its shafts is raised by that pick.
        Sinking shed: the listed shafts are lowered; end ``j`` is over unless one of its shafts sinks.
        """
        T = np.zeros((self.ends, self.shafts + 1), dtype=bool)
        for e, ss in enumerate(self.threading):
            T[e, list(ss)] = True
        L = np.zeros((self.picks, self.shafts + 1), dtype=bool)
        for p, ss in enumerate(self.shafts_per_pick()):
            L[p, list(ss)] = True
        T[:, 0] = L[:, 0] = False
        moved = (L.astype(np.int32) @ T.T.astype(np.int32)) > 0
        W = moved if self.rising_shed else ~moved
        return np.ascontiguousarray(W.astype(np.uint8))


def _wif_sections(text: str, src: str) -> dict[str, dict[str, tuple[str, int]]]:
    sections: dict[str, dict[str, tuple[str, int]]] = {}
    cur: str | None = None
    for ln, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith(";"):
            continue
        if line.startswith("["):
            m = re.fullmatch(r"\[\s*([^\]]+?)\s*\]", line)
            if not m:
                raise WeaveError(f"{src}: line {ln}: malformed section header {line!r}")
            cur = m.group(1).upper()
            if cur in sections:
                raise WeaveError(f"{src}: line {ln}: section [{cur}] appears twice")
            sections[cur] = {}
            continue
        if cur is None:
            raise WeaveError(f"{src}: line {ln}: {line!r} appears before any [SECTION] header")
        if "=" not in line:
            raise WeaveError(f"{src}: [{cur}] line {ln}: expected 'key=value', got {line!r}")
        k, v = line.split("=", 1)
        key = k.strip().lower()
        if not key:
            raise WeaveError(f"{src}: [{cur}] line {ln}: empty key in {line!r}")
        if key in sections[cur]:
            raise WeaveError(f"{src}: [{cur}] key {k.strip()!r} (line {ln}) is given twice")
        sections[cur][key] = (v.strip(), ln)
    return sections


def parse_wif(text: str, *, source: str = "<wif>") -> WifDraft:
    """Parse WIF 1.1 text (INI-style; sections and keys case-insensitive, ';' comment lines).

    Needs ``[WIF]`` (``Version``), ``[WEAVING]`` (``Shafts``, ``Treadles`` when a tie-up is used,
    ``Rising Shed``, default yes), ``[WARP]`` / ``[WEFT]`` (``Threads``), ``[THREADING]`` and either
    ``[LIFTPLAN]`` or ``[TIEUP]`` + ``[TREADLING]`` (``LIFTPLAN`` wins when both are present; a
    liftplan draft may declare ``Treadles=0``; ``[TIEUP]`` lines above the declared treadle count
    raise the count, with a :class:`FabricWarning`). Entries
    are ``number=comma-separated list``; a thread or pick not listed, or listed with an empty value or
    ``0``, uses no shaft/treadle. If ``[CONTENTS]`` is present, every section it marks present must
    exist. Errors name the file, section, key and line.
    """
    src = source
    S = _wif_sections(text, src)

    def sec(name: str, required: bool = True) -> dict[str, tuple[str, int]] | None:
        if name not in S:
            if required:
                raise WeaveError(f"{src}: missing section [{name}]")
            return None
        return S[name]

    def get(section: str, key: str, default: str | None = None) -> tuple[str, int] | None:
        d = sec(section)
        assert d is not None
        k = key.lower()
        if k in d:
            return d[k]
        if default is not None:
            return default, 0
        raise WeaveError(f"{src}: [{section}] missing key '{key}'")

    def pos_int(section: str, key: str, value: str, ln: int, lo: int = 1) -> int:
        v = value.strip()
        if not re.fullmatch(r"[+-]?\d+", v) or int(v) < lo:
            at = f" (line {ln})" if ln else ""
            raise WeaveError(f"{src}: [{section}] key '{key}'{at}: expected an integer >= {lo}, got {value!r}")
        return int(v)

    def as_bool(section: str, key: str, value: str, ln: int) -> bool:
        v = value.strip().lower()
        if v in _TRUE:
            return True
        if v in _FALSE:
            return False
        raise WeaveError(f"{src}: [{section}] key '{key}' (line {ln}): expected yes/no/true/false, got {value!r}")

    version, _ = get("WIF", "Version")  # type: ignore[misc]
    if not re.fullmatch(r"1(\.\d+)?", version.strip()):
        raise WeaveError(f"{src}: [WIF] key 'Version': unsupported version {version!r} (expected 1.x)")

    contents = sec("CONTENTS", required=False)
    if contents:
        for k, (v, ln) in contents.items():
            if as_bool("CONTENTS", k, v, ln) and k.upper() not in S:
                raise WeaveError(f"{src}: [CONTENTS] key '{k}' (line {ln}) says section [{k.upper()}] "
                                 f"is present, but it is missing")

    shafts = pos_int("WEAVING", "Shafts", *get("WEAVING", "Shafts"))  # type: ignore[misc]
    rising = as_bool("WEAVING", "Rising Shed", *get("WEAVING", "Rising Shed", "yes"))  # type: ignore[misc]
    ends = pos_int("WARP", "Threads", *get("WARP", "Threads"))  # type: ignore[misc]
    picks = pos_int("WEFT", "Threads", *get("WEFT", "Threads"))  # type: ignore[misc]

    def table(section: str, n_keys: int | None, key_what: str, n_vals: int, val_what: str,
              limit_what: str) -> dict[int, tuple[int, ...]]:
        d = sec(section)
        assert d is not None
        out: dict[int, tuple[int, ...]] = {}
        for k, (v, ln) in d.items():
            kn = pos_int(section, k, k, ln)
            if n_keys is not None and kn > n_keys:
                raise WeaveError(f"{src}: [{section}] key '{k}' (line {ln}): {key_what} {kn} exceeds "
                                 f"{limit_what} = {n_keys}")
            vals: list[int] = []
            for part in (p.strip() for p in v.split(",")):
                if part == "":
                    continue
                x = pos_int(section, k, part, ln, lo=0)
                if x > n_vals:
                    raise WeaveError(f"{src}: [{section}] key '{k}' (line {ln}): {val_what} {x} exceeds "
                                     f"the number of {val_what}s = {n_vals}")
                if x:
                    vals.append(x)
            out[kn] = tuple(sorted(set(vals)))
        return out

    thr = table("THREADING", ends, "warp thread", shafts, "shaft", "[WARP] Threads")
    threading = tuple(thr.get(e + 1, ()) for e in range(ends))

    treadles = None
    tieup = treadling = liftplan = None
    if "LIFTPLAN" in S:
        lp = table("LIFTPLAN", picks, "pick", shafts, "shaft", "[WEFT] Threads")
        liftplan = tuple(lp.get(p + 1, ()) for p in range(picks))
    elif "TREADLING" in S or "TIEUP" in S:
        treadles = pos_int("WEAVING", "Treadles", *get("WEAVING", "Treadles"))  # type: ignore[misc]
        if "TIEUP" not in S:
            raise WeaveError(f"{src}: missing section [TIEUP] (needed with [TREADLING])")
        if "TREADLING" not in S:
            raise WeaveError(f"{src}: missing section [TREADLING] (needed with [TIEUP])")
        # drafts from online collections often tie treadles above the declared count: the lines
        # say which treadles exist, so the count is taken from them (with a warning)
        tieup = table("TIEUP", None, "treadle", shafts, "shaft", "[WEAVING] Treadles")
        tied = max(tieup, default=0)
        if tied > treadles:
            warnings.warn(FabricWarning(
                f"{src}: [TIEUP] ties treadles up to {tied}, above [WEAVING] Treadles = {treadles}; "
                f"using {tied} treadles"), stacklevel=2)
            treadles = tied
        tr = table("TREADLING", picks, "pick", treadles, "treadle", "[WEFT] Threads")
        treadling = tuple(tr.get(p + 1, ()) for p in range(picks))
    else:
        raise WeaveError(f"{src}: missing section [LIFTPLAN] or [TIEUP] + [TREADLING]: no shedding given")
    if "TREADLES" in {k.upper() for k in S.get("WEAVING", {})} and treadles is None:
        # a liftplan-only draft may declare Treadles=0 (no treadles: the liftplan lifts the shafts)
        treadles = pos_int("WEAVING", "Treadles", *get("WEAVING", "Treadles"), lo=0) or None  # type: ignore[misc]

    palette = _wif_palette(S, src, pos_int)
    colours = {side: _wif_thread_colours(S, src, side, n, palette, pos_int)
               for side, n in (("WARP", ends), ("WEFT", picks))}
    sizes = {side: _wif_thread_sizes(S, src, side) for side in ("WARP", "WEFT")}
    return WifDraft(source=src, version=version.strip(), rising_shed=rising, shafts=shafts,
                    treadles=treadles, ends=ends, picks=picks, threading=threading, tieup=tieup,
                    treadling=treadling, liftplan=liftplan,
                    warp_colours=colours["WARP"], weft_colours=colours["WEFT"],
                    warp_spacing=sizes["WARP"][0], weft_spacing=sizes["WEFT"][0],
                    warp_thickness=sizes["WARP"][1], weft_thickness=sizes["WEFT"][1])


#: WIF length units in mm
_WIF_UNITS = {"centimeters": 10.0, "centimetres": 10.0, "inches": 25.4, "decipoints": 25.4 / 720.0}


def _wif_palette(S, src, pos_int) -> dict[int, tuple[float, float, float]] | None:
    """[COLOR TABLE] entries scaled by [COLOR PALETTE] Range (default 0,255) to [0, 1]."""
    table = S.get("COLOR TABLE")
    if not table:
        return None
    lo, hi = 0.0, 255.0
    rng = S.get("COLOR PALETTE", {}).get("range")
    if rng is not None:
        parts = [p.strip() for p in rng[0].split(",")]
        if len(parts) != 2 or not all(re.fullmatch(r"\d+", p) for p in parts) or int(parts[1]) <= int(parts[0]):
            raise WeaveError(f"{src}: [COLOR PALETTE] key 'Range' (line {rng[1]}): expected 'low,high' "
                             f"integers with low < high, got {rng[0]!r}")
        lo, hi = float(parts[0]), float(parts[1])
    out = {}
    for k, (v, ln) in table.items():
        index = pos_int("COLOR TABLE", k, k, ln)
        parts = [p.strip() for p in v.split(",")]
        if len(parts) != 3 or not all(re.fullmatch(r"\d+", p) and lo <= int(p) <= hi for p in parts):
            raise WeaveError(f"{src}: [COLOR TABLE] key '{k}' (line {ln}): expected r,g,b integers in "
                             f"[{lo:g}, {hi:g}], got {v!r}")
        out[index] = tuple((int(p) - lo) / (hi - lo) for p in parts)
    return out


def _wif_thread_colours(S, src, side, n, palette, pos_int):
    """Colour of each thread of ``side``: [WARP COLORS] / [WEFT COLORS] entries, else [WARP] Color."""
    default = S.get(side, {}).get("color")
    per_thread = S.get(f"{side} COLORS", {})
    if palette is None:
        if default is not None or per_thread:
            where = f"[{side}] Color" if default is not None else f"[{side} COLORS]"
            raise WeaveError(f"{src}: {where} names colours but there is no [COLOR TABLE]")
        return None

    def look_up(section, key, value, ln):
        index = pos_int(section, key, value.split(",")[0], ln)
        if index not in palette:
            raise WeaveError(f"{src}: [{section}] key '{key}' (line {ln}): colour {index} is not in "
                             f"[COLOR TABLE] (entries {min(palette)} to {max(palette)})")
        return palette[index]
    base = look_up(side, "Color", *default) if default is not None else None
    colours = [base] * n
    for k, (v, ln) in per_thread.items():
        t = pos_int(f"{side} COLORS", k, k, ln)
        if t > n:
            raise WeaveError(f"{src}: [{side} COLORS] key '{k}' (line {ln}): thread {t} exceeds "
                             f"[{side}] Threads = {n}")
        colours[t - 1] = look_up(f"{side} COLORS", k, v, ln)
    if any(c is None for c in colours):
        missing = colours.index(None) + 1
        raise WeaveError(f"{src}: {side.lower()} thread {missing} has no colour: give [{side}] Color or "
                         f"a [{side} COLORS] entry for it")
    return tuple(colours)


def _wif_thread_sizes(S, src, side) -> tuple[float | None, float | None]:
    """([side] Spacing, Thickness) in mm; Units default centimeters (with a warning when a size is given)."""
    sec = S.get(side, {})
    given = {k: sec[k] for k in ("spacing", "thickness") if k in sec}
    if not given:
        return None, None
    if "units" in sec:
        unit = sec["units"][0].strip().lower()
        if unit not in _WIF_UNITS:
            raise WeaveError(f"{src}: [{side}] key 'Units' (line {sec['units'][1]}): expected "
                             f"centimeters, inches or decipoints, got {sec['units'][0]!r}")
    else:
        unit = "centimeters"
        warnings.warn(FabricWarning(f"{src}: [{side}] gives a thread size without Units; assuming centimeters"),
                      stacklevel=3)
    out = []
    for key in ("spacing", "thickness"):
        if key not in given:
            out.append(None)
            continue
        v, ln = given[key]
        try:
            x = float(v)
        except ValueError:
            x = float("nan")
        if not (x > 0 and x < float("inf")):
            raise WeaveError(f"{src}: [{side}] key '{key.capitalize()}' (line {ln}): expected a number > 0, got {v!r}")
        out.append(x * _WIF_UNITS[unit])
    return out[0], out[1]


def read_wif(path: str | os.PathLike) -> WifDraft:
    """Read and parse a WIF file (UTF-8, falling back to Latin-1)."""
    p = Path(path)
    if not p.is_file():
        raise WeaveError(f"WIF file not found: {p}")
    data = p.read_bytes()
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = data.decode("latin-1")
    return parse_wif(text, source=str(p))


def load_wif(path: str | os.PathLike) -> np.ndarray:
    """Drawdown of a WIF file as a weave unit (see :attr:`WifDraft.drawdown`)."""
    return read_wif(path).drawdown


def format_wif(W: Any, *, title: str = "mitsuba-fabric weave") -> str:
    """WIF 1.1 text for ``W``: one shaft per distinct end pattern (threading in order of first use),
    a rising-shed LIFTPLAN, and no tie-up. ``parse_wif(format_wif(W)).drawdown == W``."""
    W = validate_unit(W)
    n_picks, n_ends = W.shape
    cols: dict[bytes, int] = {}
    thread = []
    for j in range(n_ends):
        key = W[:, j].tobytes()
        if key not in cols:
            cols[key] = len(cols) + 1
        thread.append(cols[key])
    shaft_cols = {s: np.frombuffer(k, dtype=np.uint8) for k, s in cols.items()}
    lines = ["[WIF]", "Version=1.1", "Date=", "Developers=", f"Source Program=mitsuba-fabric ({title})", "",
             "[CONTENTS]", "WEAVING=yes", "WARP=yes", "WEFT=yes", "THREADING=yes", "LIFTPLAN=yes", "",
             "[WEAVING]", f"Shafts={len(cols)}", "Rising Shed=yes", "",
             "[WARP]", f"Threads={n_ends}", "", "[WEFT]", f"Threads={n_picks}", "", "[THREADING]"]
    lines += [f"{j + 1}={s}" for j, s in enumerate(thread)]
    lines += ["", "[LIFTPLAN]"]
    for i in range(n_picks):
        up = [str(s) for s in sorted(shaft_cols) if shaft_cols[s][i]]
        lines.append(f"{i + 1}={','.join(up)}")
    return "\n".join(lines) + "\n"


def write_wif(W: Any, path: str | os.PathLike, *, title: str = "mitsuba-fabric weave") -> None:
    """Write :func:`format_wif` output to ``path``."""
    Path(path).write_text(format_wif(W, title=title), encoding="utf-8")


# ----------------------------------------------------------------------------------------------
# Dispatch
# ----------------------------------------------------------------------------------------------

_IMAGE_SUFFIXES = {".png", ".bmp", ".gif", ".tif", ".tiff", ".pbm", ".pgm", ".ppm", ".webp"}


def resolve_weave(value: Any, *, base_dir: str | os.PathLike | None = None,
                  convention: str = "point_paper", threshold: int | None = None) -> np.ndarray:
    """The weave unit for a scene's ``weave`` property (the renderer's entry point).

    ``value`` may be an array (validated as a weave unit), a registry spec (``"satin"``,
    ``"twill(up=3, down=1, direction=S)"``), inline matrix text (``"1 0; 0 1"``) or a file path
    (``.wif``, ``.txt`` or an image; relative paths are taken from ``base_dir`` when given). Images
    use ``convention`` / ``threshold`` (see :func:`load_weave_image`). Raises :class:`WeaveError`
    (a ``ValueError``) with the reason.
    """
    if isinstance(value, (np.ndarray, list, tuple)):
        return validate_unit(value)
    if not isinstance(value, (str, os.PathLike)):
        raise WeaveError(f"weave: expected a name, matrix text, file path or array, got {type(value).__name__}")
    s = os.fspath(value).strip()
    if not s:
        raise WeaveError("weave: empty value")
    p = Path(s)
    suffix = p.suffix.lower()
    if suffix in _IMAGE_SUFFIXES | {".wif", ".txt"} and "\n" not in s and ";" not in s:
        if base_dir is not None and not p.is_absolute():
            p = Path(base_dir) / p
        if suffix in _IMAGE_SUFFIXES:
            return load_weave_image(p, convention=convention, threshold=threshold)
        return load_weave(p)
    return load_weave(s)


def load_weave(source: str | os.PathLike, **kwargs: Any) -> np.ndarray:
    """Weave unit from a file (``.wif``; an image suffix -> :func:`load_weave_image` with ``kwargs``;
    ``.txt`` -> matrix text), or, for a string that is not an existing path, inline matrix text or a
    registry spec such as ``"satin(n=8)"``."""
    from .library import parse_weave_spec
    s = os.fspath(source)
    p = Path(s)
    suffix = p.suffix.lower()
    looks_like_path = isinstance(source, os.PathLike) or (suffix in _IMAGE_SUFFIXES | {".wif", ".txt"}
                                                          and "\n" not in s and ";" not in s)
    if looks_like_path:
        if suffix == ".wif":
            return load_wif(p)
        if suffix in _IMAGE_SUFFIXES:
            return load_weave_image(p, **kwargs)
        if suffix == ".txt":
            if not p.is_file():
                raise WeaveError(f"weave matrix file not found: {p}")
            return parse_matrix_text(p.read_text(encoding="utf-8"), source=str(p))
        raise WeaveError(f"{p}: unknown weave file type {suffix!r} (use .wif, .txt or an image)")
    if re.fullmatch(r"[\s01,;]+", s):
        return parse_matrix_text(s)
    return parse_weave_spec(s)
