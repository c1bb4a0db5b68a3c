"""Command-line argument types shared by every ``mitsuba-fabric`` sub-command.

Each type rejects a bad value with a message naming the allowed range; :class:`OneLineParser`
prints it as one line (exit status 2)."""
from __future__ import annotations

import argparse
import os
import re
import tempfile


def int_in(lo: int, hi: int | None = None, what: str = "an integer"):
    """argparse type: an integer in [lo, hi] (hi None = no upper bound); the message names the range."""
    rng = f"[{lo}, {hi}]" if hi is not None else f">= {lo}"

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what} {rng}, got {text!r}") from None
        if v < lo or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"expected {what} {rng}, got {v}")
        return v
    parse.__name__ = "integer"
    return parse


def float_in(lo: float, hi: float, what: str = "a number", closed: bool = False):
    """argparse type: a float in the open interval (lo, hi), or [lo, hi] when ``closed`` (NaN is
    outside either)."""
    rng = f"[{lo:g}, {hi:g}]" if closed else f"({lo:g}, {hi:g})"

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what} in {rng}, got {text!r}") from None
        if not (lo <= v <= hi if closed else lo < v < hi):
            raise argparse.ArgumentTypeError(f"expected {what} in {rng}, got {text}")
        return v
    parse.__name__ = "number"
    return parse


positive = int_in(1, None, "a positive integer")


def seed(text: str) -> int:
    from .render import SEED_MAX
    return int_in(0, SEED_MAX, "a seed")(text)


def spp(text: str) -> int:
    from .render import MAX_SPP
    return int_in(1, MAX_SPP, "a positive integer")(text)


def film_resolution(text: str) -> tuple[int, int]:
    """``WxH`` with each side within :func:`.render.check_resolution`'s limit; the pixel count is
    not limited (a film rendered in windows, ``--crop``, may be larger than one render)."""
    from .render import MAX_SIDE
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m or int(m.group(1)) < 1 or int(m.group(2)) < 1:
        raise argparse.ArgumentTypeError(f"must look like 640x480 (positive integers), got {text!r}")
    w, h = int(m.group(1)), int(m.group(2))
    if not (w <= MAX_SIDE and h <= MAX_SIDE):
        raise argparse.ArgumentTypeError(f"resolution {w}x{h}: each side must be in [1, {MAX_SIDE}]")
    return w, h


def resolution(text: str) -> tuple[int, int]:
    """``WxH`` within :func:`.render.check_resolution`'s limits (checked before anything is allocated)."""
    from ..model.errors import FabricError
    from .render import check_resolution
    w, h = film_resolution(text)
    try:
        check_resolution(w, h)
    except FabricError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return w, h


def writable_output(path: str, what: str = "-o") -> str | None:
    """None if ``path`` can be created (its folder exists and a file can be made there: tried,
    since permission bits do not tell for root or read-only mounts), else the reason."""
    d = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(d):
        return f"{what} {path}: output directory does not exist: {d}"
    if os.path.isdir(path):
        return f"{what} {path}: is a directory"
    try:
        fd, probe = tempfile.mkstemp(prefix=".write-test-", dir=d)
        os.close(fd)
        os.remove(probe)
    except OSError as e:
        return f"{what} {path}: output directory is not writable: {d} ({e.strerror or e})"
    return None


class OneLineParser(argparse.ArgumentParser):
    """Usage errors as one line ``PROG: error: MESSAGE (see PROG -h)``, exit status 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} -h)\n")


def scene_defines(items: list[str]) -> dict[str, str]:
    """``-D NAME=VALUE`` options as a dict of scene ``<default>`` parameters."""
    out = {}
    for it in items:
        if "=" not in it:
            raise ValueError(f"-D expects NAME=VALUE, got {it!r}")
        k, v = it.split("=", 1)
        out[k.strip()] = v.strip()
    return out
