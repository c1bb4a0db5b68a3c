"""Image I/O for mitsuba-fabric: multi-layer OpenEXR and 8-bit sRGB PNG.

Pure numpy + the ``OpenEXR`` (3.x) and ``Pillow`` packages; importing this module does not
import mitsuba or drjit.

Layer / channel naming
----------------------
In memory an image is a ``dict`` mapping a *layer name* to a float array of shape ``(H, W)``
(single channel) or ``(H, W, C)``.  On disk every layer becomes one EXR channel per component:

===================  ==========  ===============================================================
layer name           shape       EXR channels
===================  ==========  ===============================================================
``"rgb"`` or ``""``  H,W,3 / 4   ``R``, ``G``, ``B`` (``A``) -- linear Rec.709/sRGB primaries
``"variance"``       H,W,3       ``variance.R/G/B`` -- variance of the *pixel mean* estimate
``"m2"``             H,W,3       ``m2.R/G/B``  -- per-pixel mean of squared samples (needs ``spp``)
``"normal"``         H,W,3       ``normal.X/Y/Z`` (any name in :data:`VECTOR_LAYERS` uses X,Y,Z)
``"depth"``          H,W         ``depth.Y``
``"yarn_index"``     H,W         ``yarn_index.Y`` (integer valued; background < 0)
``"component"``      H,W         ``component.Y`` (integer valued; 0 = background)
any other ``name``   H,W         ``name.Y``
any other ``name``   H,W,2       ``name.X``, ``name.Y``
any other ``name``   H,W,3       ``name.R``, ``name.G``, ``name.B``
any other ``name``   H,W,4       ``name.R``, ``name.G``, ``name.B``, ``name.A``
any other ``name``   H,W,C>4     ``name.0`` ... ``name.{C-1}``
``"name.CH"``        H,W         exactly the channel ``name.CH`` (explicit channel name)
===================  ==========  ===============================================================

:func:`read_exr` is the inverse: channels are grouped by the text before the last ``.`` (channels
without a dot -- ``R``, ``G``, ``B``, ``A``, ``Y`` -- form the layer ``"rgb"``), ordered
R,G,B,A / X,Y,Z / 0,1,2..., and a layer with a single channel is returned as ``(H, W)``.
A root-level luminance-only image (channel ``Y``) is returned as ``"rgb"`` of shape ``(H, W)``;
any other root channel without a dot (e.g. ``Z``) becomes a layer of that name.

Pixel types: floating arrays are stored as FLOAT (float16 arrays as HALF); non-negative integer or
bool arrays as UINT (uint32); signed integer arrays with negative values are stored as FLOAT when
exactly representable (|v| < 2**24).  Reading returns float32 for FLOAT/HALF and uint32 for UINT.

Metadata: ``metadata`` maps attribute names to strings; they are written as EXR string header
attributes and read back into ``Layers.metadata``.  Conventional keys used by the oracle:
``spp`` (samples per pixel, needed with ``m2``), ``variance_dof`` (degrees of freedom of the
``variance`` estimate, e.g. passes - 1), ``scene``, ``integrator``, ``seed``, ``renderer``.

All writers are atomic: data is written to a temporary file in the destination directory and
moved into place with :func:`os.replace`, so a failure never leaves a half-written file.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Callable, Mapping

import numpy as np

__all__ = [
    "ImageIOError", "Layers", "VECTOR_LAYERS", "write_exr", "read_exr", "write_png_srgb",
    "write_png_uint8", "read_png_srgb", "read_image", "srgb_oetf", "srgb_eotf",
    "layer_channel_names", "atomic_write",
]

#: Layers whose 3-component channels are named X, Y, Z instead of R, G, B.
VECTOR_LAYERS = frozenset({
    "normal", "sh_normal", "geo_normal", "shading_normal", "geometric_normal", "nn", "ng",
    "position", "pos", "tangent", "bitangent", "dp_du", "dp_dv", "motion", "fibre_dir",
    "fiber_dir", "yarn_dir", "direction",
})

_ROOT_NAMES = ("rgb", "")
# Standard EXR header attributes that are not user metadata.
_STANDARD_ATTRS = frozenset({
    "channels", "compression", "dataWindow", "displayWindow", "lineOrder", "pixelAspectRatio",
    "screenWindowCenter", "screenWindowWidth", "type", "tiles", "name", "version", "chunkCount",
    "view", "multiView",
})
_CHANNEL_ORDER = {c: i for i, c in enumerate(
    ["R", "G", "B", "A", "X", "Y", "Z", "W", "U", "V"] + [str(i) for i in range(64)])}
_EXR_MAGIC = b"\x76\x2f\x31\x01"
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


class ImageIOError(ValueError):
    """A missing, unreadable or malformed image file, or invalid image data to write.

    The message names the file (where there is one) and what is wrong.
    """


class Layers(dict):
    """``dict`` of layer name -> numpy array, plus attributes

    * ``metadata``: dict of str header attributes (EXR) -- pass it back to :func:`write_exr`;
    * ``path``: the file it was read from (or None);
    * ``source_format``: ``"exr"``, ``"png"`` (8-bit sRGB-encoded, display-referred) or None.
    """

    def __init__(self, *args, metadata: Mapping[str, str] | None = None,
                 path: str | None = None, source_format: str | None = None, **kwargs):
        super().__init__(*args, **kwargs)
        self.metadata: dict[str, str] = dict(metadata or {})
        self.path = path
        self.source_format = source_format

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of the image (all layers share it)."""
        for v in self.values():
            return tuple(v.shape[:2])
        raise ImageIOError(f"{self.path or 'image'}: has no layers")


# --------------------------------------------------------------------------------------------
# sRGB transfer functions (IEC 61966-2-1)
# --------------------------------------------------------------------------------------------
def srgb_oetf(linear: np.ndarray) -> np.ndarray:
    """Linear [0,1] -> sRGB-encoded [0,1] (input is clipped to [0,1]; NaN -> 0)."""
    x = np.clip(np.nan_to_num(np.asarray(linear, dtype=np.float64), nan=0.0), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def srgb_eotf(encoded: np.ndarray) -> np.ndarray:
    """sRGB-encoded [0,1] -> linear [0,1]."""
    v = np.asarray(encoded, dtype=np.float64)
    return np.where(v <= 0.04045, v / 12.92, np.power((np.maximum(v, 0.0) + 0.055) / 1.055, 2.4))


# --------------------------------------------------------------------------------------------
# windows (``--crop X,Y,W,H``)
# --------------------------------------------------------------------------------------------
def parse_window(text: str) -> tuple[int, int, int, int]:
    """``X,Y,W,H`` (pixels, y = 0 the top row) as four integers; ValueError naming the form."""
    parts = text.split(",")
    if len(parts) != 4 or not all(p.strip().isdigit() for p in parts) or int(parts[2]) < 1 or int(parts[3]) < 1:
        raise ValueError(f"--crop {text!r}: must be X,Y,W,H (integers >= 0, W and H >= 1)")
    return tuple(int(p) for p in parts)


def window_problem(window, width: int, height: int, what: str = "film") -> str | None:
    """Why the window (x, y, w, h) does not fit a ``width`` x ``height`` image (None: it fits)."""
    x, y, w, h = (int(v) for v in window)
    if w < 1 or h < 1 or x < 0 or y < 0 or x + w > width or y + h > height:
        return (f"--crop {x},{y},{w},{h} is outside the {what} ({width}x{height}): need x, y >= 0, "
                f"width, height >= 1, x + width <= {width}, y + height <= {height}")
    return None


# --------------------------------------------------------------------------------------------
# Atomic writing
# --------------------------------------------------------------------------------------------
def atomic_write(path: str | os.PathLike, writer: Callable[[str], None]) -> None:
    """Call ``writer(tmp_path)`` then atomically move tmp_path to ``path``."""
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise ImageIOError(f"{path}: output directory '{directory}' does not exist")
    base = os.path.basename(path)
    suffix = os.path.splitext(base)[1]
    fd, tmp = tempfile.mkstemp(prefix=f".{base}.", suffix=f".tmp{suffix}", dir=directory)
    os.close(fd)
    try:
        writer(tmp)
        with open(tmp, "rb+") as f:          # make the data durable before the rename
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)        # mkstemp creates 0600; use normal file permissions
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


# --------------------------------------------------------------------------------------------
# EXR
# --------------------------------------------------------------------------------------------
def layer_channel_names(name: str, n_channels: int) -> list[str]:
    """EXR channel names for a layer ``name`` with ``n_channels`` components (see module doc)."""
    root = name in _ROOT_NAMES
    if n_channels == 1:
        comps = ["Y"]
    elif n_channels == 2:
        comps = ["X", "Y"]
    elif n_channels == 3:
        comps = ["X", "Y", "Z"] if (name in VECTOR_LAYERS or name.endswith("normal")) else ["R", "G", "B"]
    elif n_channels == 4:
        comps = ["R", "G", "B", "A"]
    else:
        comps = [str(i) for i in range(n_channels)]
    if root:
        if n_channels not in (1, 3, 4):
            raise ImageIOError(f"layer 'rgb' must have 1, 3 or 4 channels, got {n_channels}")
        return ["Y"] if n_channels == 1 else ["R", "G", "B", "A"][:n_channels]
    return [f"{name}.{c}" for c in comps]


def _to_exr_array(name: str, a: np.ndarray) -> np.ndarray:
    a = np.asarray(a)
    if a.dtype == np.bool_:
        return np.ascontiguousarray(a, dtype=np.uint32)
    if a.dtype == np.float16:
        return np.ascontiguousarray(a)
    if np.issubdtype(a.dtype, np.floating):
        return np.ascontiguousarray(a, dtype=np.float32)
    if np.issubdtype(a.dtype, np.integer):
        lo = int(a.min()) if a.size else 0
        hi = int(a.max()) if a.size else 0
        if lo >= 0 and hi <= 0xFFFFFFFF:
            return np.ascontiguousarray(a, dtype=np.uint32)
        if max(-lo, hi) < 2 ** 24:
            return np.ascontiguousarray(a, dtype=np.float32)
        raise ImageIOError(f"layer '{name}': integer values in [{lo}, {hi}] fit neither uint32 "
                           "nor exactly float32")
    raise ImageIOError(f"layer '{name}': unsupported dtype {a.dtype} (use float32)")


def write_exr(path: str | os.PathLike, layers: Mapping[str, np.ndarray],
              metadata: Mapping[str, str] | None = None, *, compression: str = "zip") -> None:
    """Write a multi-layer OpenEXR file atomically.

    Parameters
    ----------
    path:
        Destination ``.exr`` path.  Its directory must exist.
    layers:
        Layer name -> ``(H, W)`` or ``(H, W, C)`` array (float32 preferred); all layers must
        share H and W.  ``"rgb"`` (or ``""``) becomes channels R,G,B(,A); other layers are
        named ``<layer>.<component>`` as described in the module docstring.
    metadata:
        Extra header attributes, written as EXR strings (ints/floats are converted with str()).
    compression:
        ``"zip"`` (default, lossless), ``"piz"``, ``"zips"``, ``"rle"`` or ``"none"``.
    """
    import OpenEXR

    path = os.fspath(path)
    if not layers:
        raise ImageIOError(f"{path}: no layers to write")
    channels: dict[str, np.ndarray] = {}
    hw = None
    for name, arr in layers.items():
        if not isinstance(name, str):
            raise ImageIOError(f"{path}: layer names must be str, got {name!r}")
        a = _to_exr_array(name, arr)
        if a.ndim == 2:
            a = a[:, :, None]
        if a.ndim != 3 or a.shape[0] == 0 or a.shape[1] == 0 or a.shape[2] == 0:
            raise ImageIOError(f"{path}: layer '{name}' has shape {np.shape(arr)}; expected "
                               "(H, W) or (H, W, C) with H, W, C > 0")
        if hw is None:
            hw = a.shape[:2]
        elif a.shape[:2] != hw:
            raise ImageIOError(f"{path}: layer '{name}' is {a.shape[1]}x{a.shape[0]} but other "
                               f"layers are {hw[1]}x{hw[0]} (WxH)")
        if "." in name and name not in _ROOT_NAMES:
            if a.shape[2] != 1:
                raise ImageIOError(f"{path}: explicit channel '{name}' must be (H, W), got "
                                   f"{np.shape(arr)}")
            names = [name]
        else:
            names = layer_channel_names(name, a.shape[2])
        for i, cname in enumerate(names):
            if cname in channels:
                raise ImageIOError(f"{path}: channel '{cname}' is produced by two layers")
            channels[cname] = np.ascontiguousarray(a[:, :, i])

    comp = {
        "zip": OpenEXR.ZIP_COMPRESSION, "zips": OpenEXR.ZIPS_COMPRESSION,
        "piz": OpenEXR.PIZ_COMPRESSION, "rle": OpenEXR.RLE_COMPRESSION,
        "none": OpenEXR.NO_COMPRESSION,
    }.get(compression)
    if comp is None:
        raise ImageIOError(f"{path}: unknown compression '{compression}'")
    header: dict[str, object] = {"compression": comp, "type": OpenEXR.scanlineimage}
    for k, v in (metadata or {}).items():
        if not isinstance(k, str) or not k:
            raise ImageIOError(f"{path}: metadata keys must be non-empty str, got {k!r}")
        if k in _STANDARD_ATTRS:
            raise ImageIOError(f"{path}: metadata key '{k}' is a reserved EXR attribute")
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (str, int, float, np.integer, np.floating)):
            raise ImageIOError(f"{path}: metadata '{k}' must be a str (or number), got {type(v).__name__}")
        header[k] = v if isinstance(v, str) else str(v)

    def _write(tmp: str) -> None:
        try:
            with OpenEXR.File(header, channels) as f:
                f.write(tmp)
        except Exception as e:  # OpenEXR raises RuntimeError/TypeError with terse messages
            raise ImageIOError(f"{path}: failed to write EXR: {e}") from e

    atomic_write(path, _write)


def _check_readable(path: str, kind: str) -> bytes:
    if not os.path.exists(path):
        raise ImageIOError(f"{path}: file not found")
    if os.path.isdir(path):
        raise ImageIOError(f"{path}: is a directory, expected an {kind} file")
    try:
        with open(path, "rb") as f:
            head = f.read(8)
    except OSError as e:
        raise ImageIOError(f"{path}: cannot read file: {e.strerror or e}") from e
    if not head:
        raise ImageIOError(f"{path}: file is empty")
    return head


def read_exr(path: str | os.PathLike) -> Layers:
    """Read an OpenEXR file written by :func:`write_exr` (or Mitsuba) into :class:`Layers`.

    Returns a dict of layer name -> array (float32, or uint32 for UINT channels); ``.metadata``
    holds the string header attributes.  Only the first part of a multi-part file is read.
    Raises :class:`ImageIOError` naming the file for missing, truncated or malformed files.
    """
    import OpenEXR

    path = os.fspath(path)
    head = _check_readable(path, "EXR")
    if head[:4] != _EXR_MAGIC:
        raise ImageIOError(f"{path}: not an OpenEXR file (bad magic number {head[:4]!r})")
    try:
        f = OpenEXR.File(path, separate_channels=True)
        hdr = f.header()
        chans = {name: ch.pixels for name, ch in f.channels().items()}
    except Exception as e:
        raise ImageIOError(f"{path}: malformed or truncated EXR file ({e})") from e
    if not chans:
        raise ImageIOError(f"{path}: EXR file has no channels")

    groups: dict[str, list[tuple[str, np.ndarray]]] = {}
    for cname, px in chans.items():
        if px is None:
            raise ImageIOError(f"{path}: channel '{cname}' has no pixel data")
        if px.ndim != 2:
            raise ImageIOError(f"{path}: channel '{cname}' has unsupported shape {px.shape} "
                               "(subsampled or deep data?)")
        layer, _, comp = cname.rpartition(".")
        if not layer:           # root channel: R,G,B,A (or a lone Y) form "rgb"; others own layer
            has_rgb = any(c in chans for c in ("R", "G", "B"))
            if comp in ("R", "G", "B", "A") or (comp == "Y" and not has_rgb):
                layer = "rgb"
            else:
                layer, comp = comp, "Y"
        groups.setdefault(layer, []).append((comp, px))

    out = Layers(path=path, source_format="exr")
    hw = None
    for layer, comps in groups.items():
        comps.sort(key=lambda c: (_CHANNEL_ORDER.get(c[0], 1000), c[0]))
        arrs = []
        for comp, px in comps:
            if px.dtype == np.float16:
                px = px.astype(np.float32)
            arrs.append(px)
            if hw is None:
                hw = px.shape
            elif px.shape != hw:
                raise ImageIOError(f"{path}: channel '{layer}.{comp}' has size {px.shape} but "
                                   f"others have {hw} (subsampled channels are unsupported)")
        dtypes = {a.dtype for a in arrs}
        if len(dtypes) > 1:
            arrs = [a.astype(np.float32) for a in arrs]
        out[layer] = arrs[0].copy() if len(arrs) == 1 else np.stack(arrs, axis=-1)
    for k, v in hdr.items():
        if k not in _STANDARD_ATTRS and isinstance(v, str):
            out.metadata[k] = v
    return out


# --------------------------------------------------------------------------------------------
# PNG (8-bit sRGB)
# --------------------------------------------------------------------------------------------
def write_png_uint8(path: str | os.PathLike, data: np.ndarray) -> None:
    """Atomically write an already-encoded uint8 ``(H, W)``, ``(H, W, 3)`` or ``(H, W, 4)`` PNG."""
    from PIL import Image

    path = os.fspath(path)
    a = np.asarray(data)
    if a.dtype != np.uint8:
        raise ImageIOError(f"{path}: write_png_uint8 needs uint8 data, got {a.dtype}")
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] in (3, 4))) or a.shape[0] == 0 or a.shape[1] == 0:
        raise ImageIOError(f"{path}: PNG data must be (H, W), (H, W, 3) or (H, W, 4), got {a.shape}")
    img = Image.fromarray(np.ascontiguousarray(a))

    def _write(tmp: str) -> None:
        img.save(tmp, format="PNG")

    atomic_write(path, _write)


def write_png_srgb(path: str | os.PathLike, rgb_linear: np.ndarray,
                   alpha: np.ndarray | None = None) -> None:
    """Write linear RGB as an 8-bit sRGB PNG, atomically.

    ``rgb_linear``: ``(H, W)`` or ``(H, W, 3)`` linear values; NaN -> 0, clipped to [0, 1],
    sRGB OETF, rounded to 8 bits.  ``alpha`` (optional, ``(H, W)`` in [0,1]) is stored linearly.
    """
    path = os.fspath(path)
    a = np.asarray(rgb_linear)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] == 3)):
        raise ImageIOError(f"{path}: rgb_linear must be (H, W) or (H, W, 3), got {a.shape}")
    enc = np.round(srgb_oetf(a) * 255.0).astype(np.uint8)
    if alpha is not None:
        al = np.asarray(alpha)
        if al.shape != a.shape[:2]:
            raise ImageIOError(f"{path}: alpha has shape {al.shape}, expected {a.shape[:2]}")
        al8 = np.round(np.clip(np.nan_to_num(al, nan=0.0), 0, 1) * 255.0).astype(np.uint8)
        if enc.ndim == 2:
            enc = np.repeat(enc[:, :, None], 3, axis=2)
        enc = np.concatenate([enc, al8[:, :, None]], axis=2)
    write_png_uint8(path, enc)


def read_png_srgb(path: str | os.PathLike) -> Layers:
    """Read an 8-bit PNG, assumed sRGB-encoded, into ``{"rgb": linear float32 (H, W, 3)}``.

    Greyscale is replicated to three channels; palette images are expanded; an alpha channel is
    returned as layer ``"alpha"`` (H, W).  ``result.source_format == "png"`` marks the image as
    8-bit display-referred (the oracle uses this to choose LDR FLIP and to account for
    quantisation).  16-bit PNGs are rejected.
    """
    from PIL import Image, UnidentifiedImageError

    path = os.fspath(path)
    head = _check_readable(path, "PNG")
    if head != _PNG_MAGIC:
        raise ImageIOError(f"{path}: not a PNG file (bad signature {head!r})")
    try:
        with Image.open(path) as im:
            im.load()
            mode = im.mode
            if mode in ("I;16", "I;16B", "I;16L", "I", "F", "I;16N"):
                raise ImageIOError(f"{path}: {mode} PNG (16-bit/float); only 8-bit PNGs are "
                                   "supported -- use EXR for high precision")
            if mode == "P":
                im = im.convert("RGBA" if "transparency" in im.info else "RGB")
            elif mode == "1":
                im = im.convert("L")
            elif mode not in ("L", "LA", "RGB", "RGBA"):
                im = im.convert("RGB")
            data = np.asarray(im)
    except ImageIOError:
        raise
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as e:
        raise ImageIOError(f"{path}: malformed or truncated PNG file ({e})") from e
    if data.dtype != np.uint8:
        raise ImageIOError(f"{path}: unsupported PNG sample type {data.dtype}; need 8-bit")
    if data.ndim == 2:
        data = data[:, :, None]
    alpha = None
    if data.shape[2] in (2, 4):
        alpha = data[:, :, -1].astype(np.float32) / 255.0
        data = data[:, :, :-1]
    if data.shape[2] == 1:
        data = np.repeat(data, 3, axis=2)
    rgb = srgb_eotf(data.astype(np.float64) / 255.0).astype(np.float32)
    out = Layers({"rgb": rgb}, path=path, source_format="png")
    if alpha is not None:
        out["alpha"] = alpha
    return out


def read_image(path: str | os.PathLike) -> Layers:
    """Read an EXR (all layers, linear) or an 8-bit sRGB PNG (linearised to ``"rgb"``).

    The format is detected from the file's magic number, not its extension.
    ``result.source_format`` is ``"exr"`` or ``"png"``.
    """
    path = os.fspath(path)
    head = _check_readable(path, "image")
    if head[:4] == _EXR_MAGIC:
        return read_exr(path)
    if head == _PNG_MAGIC:
        return read_png_srgb(path)
    ext = Path(path).suffix.lower()
    raise ImageIOError(f"{path}: unrecognised image format (extension '{ext}', first bytes "
                       f"{head!r}); expected OpenEXR or 8-bit PNG")
