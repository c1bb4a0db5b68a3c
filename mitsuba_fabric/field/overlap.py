"""Interpenetration of yarns: the volume where two different yarns overlap and the places where a yarn
passes through another yarn's core, sampled on a regular grid of the cloth volume.

Each yarn is replaced by its solid *envelope* (one fibre filling the elliptic section of half-width
``half_width`` and half-height ``half_height``, cover included, no twist): the centre lines, section
flattening and every technique rule are those of the fabric itself, because the envelope types have
the same extents and the levels depend only on those. The *core* of a yarn is its envelope scaled by
``CORE_SCALE`` about the same centre line (same levels). Only the signs of the fields are used
(inside = negative), so the Lipschitz divisions of the bound never enter the measure.

Yarns of different layers (warp, weft, each supplementary-weft slot, binding warp) are different
yarns; two yarns of one layer are parallel neighbours and meet only side by side, which happens iff
``2 half_width > spacing`` (reported per layer, not sampled).

Under compression the core's centre line shifts by half the envelope's shift towards the contact side
(the shift is proportional to the section height), a difference of at most ``c * half_height / 2``.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import drjit as dr
import numpy as np

from ..model.description import FabricDescription, Levels
from ..model.yarn_type import YarnType
from .fabric import FabricField

CORE_SCALE = 0.5          # the core: the inner half of the section (in width and height)
STEPS_PER_HALF_HEIGHT = 4  # grid step = finest yarn half-height / this (resolves every section)
CHUNK = 1 << 21            # points per field evaluation


def envelope_type(t: YarnType, scale: float = 1.0) -> YarnType:
    r1 = t.half_width * scale
    r2 = t.half_height * scale
    return YarnType(t.name, r1, r2, bsdf=t.bsdf, cover_bsdf=t.cover_bsdf)


@dataclass(frozen=True, eq=False)
class _FixedLevels(FabricDescription):
    """A description whose centre-line levels are given (those of another description)."""

    fixed_levels: Levels | None = None

    def levels(self) -> Levels:
        return self.fixed_levels


def envelope_description(desc: FabricDescription, scale: float = 1.0) -> FabricDescription:
    types = tuple(envelope_type(t, scale) for t in desc.yarn_types)
    fields = {f.name: getattr(desc, f.name) for f in dataclasses.fields(FabricDescription)}
    fields.update(yarn_types=types, clip=None)
    return _FixedLevels(**fields, fixed_levels=desc.levels())


def layer_names(field: FabricField) -> list[str]:
    return [f"zone slot {layer.slot}" if layer.kind == "zones" else layer.kind for layer in field.layers]


@dataclass
class OverlapResult:
    layers: list[str]
    step: float                      # grid step (mm)
    window: tuple[float, float, float, float]   # x0, x1, y0, y1 (mm)
    yarn_volume: float               # sum over layers of their inside volume (mm^3)
    overlap_volume: float            # volume inside two or more layers (mm^3)
    pair_volume: dict                # (layer a, layer b) -> mm^3
    core_voxels: int                 # grid points in one yarn's core and inside another yarn
    core_cells: int                  # crossing cells (pick, end) holding such points
    core_pairs: dict                 # (core layer, other layer) -> cells
    side_overlap: dict               # layer -> True where parallel neighbours touch side by side

    @property
    def overlap_percent(self) -> float:
        return 100.0 * self.overlap_volume / self.yarn_volume if self.yarn_volume > 0 else 0.0


def _inside(mi, field: FabricField, P: np.ndarray) -> np.ndarray:
    """bool (n_layers, n): P inside each layer of ``field``."""
    p = mi.Point3f(*[mi.Float(np.ascontiguousarray(P[:, k], dtype=np.float32)) for k in range(3)])
    out = []
    for layer in field.layers:
        d = layer.evaluate(p)
        dr.eval(d)
        out.append(np.asarray(d) < 0.0)
    return np.stack(out) if out else np.zeros((0, len(P)), bool)


def measure(desc: FabricDescription, window_cells: int | None = 24, step: float | None = None) -> OverlapResult:
    """Sample a window of ``window_cells`` x ``window_cells`` crossings at the fabric's centre (None:
    the whole fabric) on a grid of step ``step`` (default: finest half-height / 4)."""
    import mitsuba as mi
    env = FabricField(envelope_description(desc))
    core = FabricField(envelope_description(desc, CORE_SCALE))
    names = layer_names(env)
    if step is None:
        step = min(t.half_height for t in desc.yarn_types) / STEPS_PER_HALF_HEIGHT
    hx, hy, hz = desc.half_extents()
    sw, sf = desc.warp.spacing, desc.weft.spacing
    if window_cells is None:
        x0, x1, y0, y1 = -hx, hx, -hy, hy
    else:
        x0 = max(-hx, -0.5 * window_cells * sw)
        y0 = max(-hy, -0.5 * window_cells * sf)
        x1, y1 = -x0, -y0
    xs = np.arange(x0 + 0.5 * step, x1, step)
    ys = np.arange(y0 + 0.5 * step, y1, step)
    zs = np.arange(-hz + 0.5 * step, hz, step)
    n_l = len(names)
    vol_in = np.zeros(n_l)
    pair = np.zeros((n_l, n_l))
    overlap = 0.0
    core_voxels = 0
    core_cells: dict = {}
    dv = step ** 3
    X, Z = np.meshgrid(xs, zs, indexing="ij")
    per_row = X.size
    rows = max(1, CHUNK // per_row)
    for r0 in range(0, len(ys), rows):
        yb = ys[r0:r0 + rows]
        P = np.empty((len(yb) * per_row, 3), np.float32)
        P[:, 0] = np.tile(X.ravel(), len(yb))
        P[:, 1] = np.repeat(yb, per_row)
        P[:, 2] = np.tile(Z.ravel(), len(yb))
        ins = _inside(mi, env, P)
        cin = _inside(mi, core, P)
        count = ins.sum(axis=0)
        vol_in += ins.sum(axis=1) * dv
        overlap += (count >= 2).sum() * dv
        for a in range(n_l):
            for b in range(a + 1, n_l):
                pair[a, b] += (ins[a] & ins[b]).sum() * dv
        for a in range(n_l):
            others = (count - ins[a]) > 0
            hit = cin[a] & others
            if not hit.any():
                continue
            core_voxels += int(hit.sum())
            Q = P[hit]
            i = np.floor(Q[:, 1] / sf + 0.5 * desc.weft.count).astype(np.int64)
            j = np.floor(Q[:, 0] / sw + 0.5 * desc.warp.count).astype(np.int64)
            for b in range(n_l):
                if b == a:
                    continue
                sel = ins[b][hit]
                if sel.any():
                    core_cells.setdefault((names[a], names[b]), set()).update(zip(i[sel].tolist(), j[sel].tolist()))
    all_cells = set().union(*core_cells.values()) if core_cells else set()
    side = {}
    for name, layer in zip(names, env.layers):
        side[name] = 2.0 * layer.max_half_width > layer.host["s_a"]
    return OverlapResult(
        layers=names, step=step, window=(x0, x1, y0, y1), yarn_volume=float(vol_in.sum()),
        overlap_volume=float(overlap),
        pair_volume={(names[a], names[b]): float(pair[a, b]) for a in range(n_l) for b in range(a + 1, n_l)
                     if pair[a, b] > 0},
        core_voxels=core_voxels, core_cells=len(all_cells),
        core_pairs={k: len(v) for k, v in core_cells.items()}, side_overlap=side)


def gate(result: OverlapResult, max_percent: float = 1.0) -> list[str]:
    """Problems against the goal (<= ``max_percent`` % of the yarn volume overlaps, no yarn inside
    another's core); empty when met."""
    out = []
    if result.overlap_percent > max_percent:
        worst = max(result.pair_volume.items(), key=lambda kv: kv[1]) if result.pair_volume else None
        out.append(f"overlap {result.overlap_percent:.2f} % of yarn volume > {max_percent} %"
                   + (f" (most: {worst[0][0]} / {worst[0][1]})" if worst else ""))
    if result.core_cells:
        pairs = ", ".join(f"{a} core / {b}: {n}" for (a, b), n in sorted(result.core_pairs.items()))
        out.append(f"{result.core_cells} crossing cells where a yarn passes through another's core ({pairs})")
    return out


def format_table(rows: list[tuple[str, OverlapResult]]) -> str:
    head = (f"| {'scene':<26} | {'layers':>6} | {'step mm':>7} | {'yarn mm3':>9} | {'overlap mm3':>11} | "
            f"{'overlap %':>9} | {'core cells':>10} | worst pair |")
    lines = [head, "|" + "|".join("-" * (len(c)) for c in head.split("|")[1:-1]) + "|"]
    for name, r in rows:
        worst = max(r.pair_volume.items(), key=lambda kv: kv[1])[0] if r.pair_volume else ("-", "-")
        lines.append(f"| {name:<26} | {len(r.layers):>6} | {r.step:>7.4f} | {r.yarn_volume:>9.3f} | "
                     f"{r.overlap_volume:>11.4f} | {r.overlap_percent:>9.2f} | {r.core_cells:>10} | "
                     f"{worst[0]} / {worst[1]} |")
    return "\n".join(lines)
