"""Fabric layout: warp and weft layers of yarns interlaced by a weave matrix, optional weaving
technique data (damask background, supplementary pictorial wefts), as plain data plus the distance
field that any port (this tracer, a GLSL shader, a mesher) can evaluate.

Fabric frame (millimetres), seen from the face (+z):

* warp end ``j`` (0 <= j < n_ends) runs along +y at ``x_j = (j + 1/2) * warp.spacing - X/2``;
* weft pick ``i`` (0 <= i < n_picks) runs along +x at ``y_i = (i + 1/2) * weft.spacing - Y/2``;
* the fabric spans ``[-X/2, X/2] x [-Y/2, Y/2]`` with ``X = n_ends * warp.spacing``,
  ``Y = n_picks * weft.spacing``; z = 0 is the mid-plane.
* weave matrix ``W`` (uint8, shape ``(p, e)``), tiled with modulo indexing: ``W[i % p, j % e] = 1``
  when warp end j is over weft pick i. At that crossing the warp centre line sits at
  ``warp.offset + warp crimp`` and the weft at ``weft.offset - weft crimp`` (reversed when W = 0).
  Between crossings the centre line follows a half cosine, so floats (equal neighbours) stay flat.
* compression ``c`` of a layer: at an interlacing point (the yarn changes side there, before or
  after) the yarn's section is flattened to ``(1 - c)`` of its height, the side touching the other
  yarn staying in place; the flattening fades out as ``cos^2`` half-way to the next crossing.
* ``z_offset`` of a layer moves the whole layer rigidly (exploded views); the interlacing geometry
  is computed without it.
* a :class:`~mitsuba_fabric.model.pattern.FabricPattern` (see that module) adds a per-crossing ground code
  (damask background, binding ties) and supplementary-weft slots, each rendered as one weft-like
  layer lying over the ground on the face, under it on the back, and pressed into the ground shed
  under the binding warp at a tie.

* ``zones.pick_position = "between"``: slot s of S supplementary wefts lies on its own pick at
  ``y_i + (s + 1) / (S + 1) * weft.spacing``. At a crossing its centre line is
  ``h_end +- (hh_warp + hz + 2 rank hz)`` from the end's height ``h_end`` at that pick (the end's own
  path between ground picks i and i + 1): above the end on the face and at a back tie, below it on
  the back and at a face tie; ``rank`` stacks the wefts of several slots met at one crossing (below
  the end: a face-tied weft nearest, then back wefts by slot; above: back-tied wefts by slot, then
  the face weft). Between crossings it stays level over ``TRANSITION_FLAT`` of an end's half-width
  and changes height by a half cosine in between, so that it passes the ends in the gap between
  them. Ties do not move the tying main end off its ground heights; the ends run half a pick
  spacing further to carry the last row's picks. The weft layer's compression flattens the supplementary
  wefts where they change side of the ends (as for the ground).
* a :class:`~mitsuba_fabric.model.description.BindingWarp` (lampas) is one more warp-like layer
  (:class:`_BindingLayer`): ends half way between main ends, placed against the ground and
  supplementary wefts it passes (needs the supplementary wefts on their own picks).
* ``clip`` (:class:`~mitsuba_fabric.model.clip.ClipPlane`): the field is ``max(d, plane)``.

Yarn index convention (AOV ``yarn_index``): warp end j -> j, weft pick i -> n_ends + i,
supplementary weft of zone k (0-based) in pick row i -> n_ends + n_picks * (1 + k) + i, binding
end b -> n_ends + n_picks * (1 + n_zones) + b.

Precision: positions are centred (yarn ``j`` at ``(j - (n - 1)/2) * spacing``), every offset is
taken from the nearest yarn / crossing (so no large intermediate sum is formed), and the twist
phase of the yarn at its reference crossing is computed exactly in 32-bit fixed point
(``(i * A - B) mod 2^32``). A fabric-frame float32 point still rounds to its ulp (2.4e-4 mm at
2048 mm, against creases 2 um apart on stiffly twisted yarns), so the field also takes *cell-local
coordinates*: a point relative to the centre of a crossing given by its integer indices
(:meth:`FabricField.distance` with ``cell``). The layers then find their yarns and crossings from
those indices, every offset they form is small, and the same local point gives the same value at
any crossing of the same structure (bit-identical where the twists advance by whole turns per
crossing), however far from the centre.

Values and structure: every number above (counts, spacings, heights, crimp, compression, offsets,
the clip plane, the yarn types' parameters and everything derived from them) reaches the code as
data of the field's back-end (:mod:`.backend`); the code holds only structure: which layers and
supplementary-weft slots exist, whether the pattern has a ground grid, a figure weave and ties,
whether a layer is compressed at all (how much is data), whether it has one yarn type or several
(then a table gathered by type), and the levels of its yarn structure. A layer and a candidate
yarn are subroutines (:func:`.ops.subroutine`: GLSL functions); the tracer puts the field behind
one function boundary per query (:func:`.ops.call`), so that its code is generated once however
often a kernel traces. Written in the restricted form of :mod:`.ops` (Dr.Jit and GLSL from this one source).
"""

from __future__ import annotations

import math

import numpy as np

from ..model.description import FabricDescription
from ..model.pattern import STATE_BACK, STATE_FACE, STATE_TIE_BACK, STATE_TIE_FACE, TIE_BACK, TIE_FACE
from ..model.yarn_type import COMPONENT_NONE, YarnType
from . import ops
from . import sdf as op
from .backend import DrJitBackend, Params, TypeParams
from .ops import Vec3
from .yarn import BIG, BOUND_MARGIN, YarnKernel, YarnStructure, twist_turns, type_lipschitz, type_values

# own pick position: fraction of an end's half-width over which a supplementary weft stays level
# before passing to the other side of the ends (keeps it off the ends' shoulders)
TRANSITION_FLAT = 0.8
# a direction component below this counts as this small when dividing by it (free lengths along a
# ray parallel to a plane are then finite: 1e6 times the distance)
MIN_DIRECTION = 1e-6
#: the twist phase of a yarn at its reference crossing, in 32-bit fixed point: angle =
#: float(index * A - B) * PHASE_UNIT
PHASE_UNIT = -2.0 * math.pi / 2.0 ** 32
STATES = (STATE_BACK, STATE_FACE, STATE_TIE_FACE, STATE_TIE_BACK)


# ------------------------------------------------------------------------------------------------
# Kernel helpers


def geometry_key(t: YarnType):
    """Yarn types equal in everything but name and BSDFs have the same geometry."""
    d = t.to_dict()
    for k in ("name", "bsdf", "cover_bsdf"):
        d.pop(k)
    return tuple(sorted(d.items()))


def phase_constants(turns: float, spacing: float, centre: float, sign: float) -> tuple[int, int]:
    """(A, B) with frac(T z_ref) = (index * A - B) mod 1 in 32-bit fixed point, for a yarn of
    ``turns`` per mm whose reference crossing ``index`` lies at ``sign * (index - centre) * spacing``."""
    a = (sign * turns * spacing) % 1.0
    b = (sign * turns * spacing * centre) % 1.0
    return int(round(a * 2.0 ** 32)) % (1 << 32), int(round(b * 2.0 ** 32)) % (1 << 32)


class _Grid:
    """Kernel side of a :class:`~mitsuba_fabric.model.pattern.PackedGrid` (one gather per lookup);
    its size is data, its code width (bits) and tiling structure."""

    def __init__(self, backend, grid, tile: bool):
        self.words = backend.table(grid.words, "uint", "grid", (grid.shape[0], grid.shape[1], grid.bits))
        H, W = grid.shape
        self.P = Params(backend, {"H": H, "W": W, "H_last": H - 1, "W_last": W - 1, "inv_H": 1.0 / H,
                                  "inv_W": 1.0 / W}, uints=("H", "W", "H_last", "W_last"))
        self.bits = grid.bits
        self.per = 32 // grid.bits
        self.log_per = int(math.log2(self.per))
        self.mask = (1 << grid.bits) - 1
        self.tile = tile

    def __call__(self, pick, end):
        i, j = ops.to_uint(pick), ops.to_uint(end)
        # never read outside the table, whatever the lanes hold (rays that miss the box are
        # evaluated too, with non-finite positions): modulo when tiled, else clamped
        P = self.P
        if self.tile:
            i, j = ops.remainder(i, P.H, P.inv_H), ops.remainder(j, P.W, P.inv_W)
        else:
            i, j = ops.minimum(i, P.H_last), ops.minimum(j, P.W_last)
        e = i * P.W + j
        if self.per == 1:
            return ops.gather(self.words, e)
        w = ops.gather(self.words, e >> self.log_per)
        return (w >> ((e & (self.per - 1)) * self.bits)) & self.mask


class _Weave:
    """A weave unit (picks x ends) as a table: ``over(pick, end)`` (integer-valued floats)."""

    def __init__(self, backend, weave: np.ndarray, name: str = "weave"):
        p, e = weave.shape
        self.table = backend.table(np.ascontiguousarray(weave, np.uint32).ravel(), "uint", name, (p, e))
        self.P = Params(backend, {"p": p, "e": e, "inv_p": 1.0 / p, "inv_e": 1.0 / e}, uints=("p", "e"))

    def __call__(self, pick, end):
        ii, jj = ops.to_uint(pick), ops.to_uint(end)
        P = self.P
        return ops.gather(self.table, ops.remainder(ii, P.p, P.inv_p) * P.e + ops.remainder(jj, P.e, P.inv_e)) > 0


def _blend(t):
    """Half-cosine blend and its derivative with respect to t."""
    s, c = ops.sincos(math.pi * t)
    return 0.5 - 0.5 * c, 0.5 * math.pi * s


def _blend_flat(t, flat, squeeze):
    """:func:`_blend` level over ``flat`` of the cell on each side (``squeeze`` = 1 / (1 - 2 flat))."""
    blend, dblend = _blend(ops.clip((t - flat) * squeeze, 0.0, 1.0))
    return blend, dblend * squeeze


def _phases(Y, index):
    """(ply, fibre, cover) twist angles of type row ``Y`` at reference crossing ``index`` (uint)."""
    return tuple(ops.to_float(index * a - b) * PHASE_UNIT
                 for a, b in ((Y.ph_pA, Y.ph_pB), (Y.ph_fA, Y.ph_fB), (Y.ph_cA, Y.ph_cB)))


def _nearer(best, d=None, comp=None, index=None, type_id=None, tangent=None):
    """Fold a candidate (distance, component, yarn index, type, tangent) into ``best``: the nearer
    wins; the first is compared with nothing (BIG, no component, index and type -1), which is
    ``_nearer(None)``."""
    if best is None:
        best = (BIG, float(COMPONENT_NONE), -1.0, -1.0, Vec3(0.0, 0.0, 0.0))
        if d is None:
            return best
    closer = d < best[0]
    return (ops.select(closer, d, best[0]), ops.select(closer, comp, best[1]), ops.select(closer, index, best[2]),
            ops.select(closer, type_id, best[3]), ops.vselect(closer, tangent, best[4]))


def _flat(best):
    """A candidate tuple (with its tangent Vec3) as flat scalars (loop state), and back."""
    return best[:4] + tuple(best[4])


def _unflat(state):
    return tuple(state[:4]) + (Vec3(*state[4:7]),)


class _LayerBase:
    """Shared frame of a layer of parallel yarns crossing another set of parallel yarns.

    A layer's scalars are ``self.P`` (:class:`Params`), its yarn types' rows ``self.T``
    (:class:`TypeParams`, with the layer's own columns: the twist phase constants and ``lipk``),
    its yarns' code ``self.kernel`` (one :class:`YarnKernel` for the union of the types' structures:
    the code does not grow with the number of types). ``self.host`` holds the host numbers."""

    kind = ""
    z_sign = 1.0

    def __init__(self, ff, warp_like: bool, types: list[int]):
        self.ff = ff
        self.backend = ff.backend
        self.desc = ff.desc
        self.warp_like = warp_like
        self.z_sign = -1.0 if warp_like else 1.0      # circular-frame z along the yarn: warp -y, weft +x
        self.type_ids = sorted(set(types))
        self.local = {t: k for k, t in enumerate(self.type_ids)}
        self.yarns = [self.desc.yarn_types[t] for t in self.type_ids]
        self.structure = YarnStructure.of(self.yarns)
        self.kernel = YarnKernel(self.structure)
        self.max_half_width = max(t.half_width for t in self.yarns)
        self.max_half_height = max(t.half_height for t in self.yarns)

    # ---- parameters ----------------------------------------------------------------------------
    def _finish(self, host: dict, uints=()):
        """Upload the layer's scalars and its types' rows (called once the host numbers are known).
        Divisions by a parameter are multiplications by its reciprocal (a parameter is data: the
        compiler cannot turn a division by it into one, as it does for a constant)."""
        for k in ("s_a", "s_c", "box_l", "ratio"):
            if k in host:
                host["inv_" + k] = 1.0 / host[k]
        self.host = host
        self.P = Params(self.backend, host, uints, scope=self.kind)
        # the real-time port can hide a layer without new code (a viewer's toggle): a parameter
        self.shown = Params(self.backend, {"shown": 1.0}, scope=self.kind).shown \
            if self.backend.kind == "glsl" else None
        rows = []
        for t, y in zip(self.type_ids, self.yarns):
            row = {"lipk": max(1.0, (y.radius_width / y.radius_height) / host["min_scale"])}
            for name, turns in zip("pfc", twist_turns(y)):
                a, b = phase_constants(turns, host["s_c"], host["c_c"], self.z_sign)
                row[f"ph_{name}A"], row[f"ph_{name}B"] = a, b
            rows.append(row)
        # the types' own values are the fabric's (shared by every layer that has the type)
        self.T = TypeParams(self.backend, rows, uints=[f"ph_{n}{x}" for n in "pfc" for x in "AB"],
                            shared=[self.ff.type_params[t] for t in self.type_ids])
        self.lipschitz = self._slope_lipschitz(host["slope_iso"], host["min_scale"])

    def _slope_lipschitz(self, slope, scale):
        """Largest Lipschitz factor over this layer's types for a centre-line slope bound and a
        section height scale 1/scale (compression). Host floats."""
        sl = op.shear_lipschitz(slope)
        return max(type_lipschitz(t) * max(1.0, t.radius_width / t.radius_height / scale) * sl for t in self.yarns)

    def _slopes(self, heights, s_eff, compression):
        """Host numbers of the centre line's slope bounds: the half cosine between the extreme
        heights over ``s_eff``; with compression (> 0) also the shift and flattening of the
        section (the isotropic factors ``slope_l``, ``box_l``; the along-ray bound, which needs
        ``curvature``, is used only without compression)."""
        dh_max = max(heights) - min(heights)
        slope = 0.5 * math.pi * dh_max / s_eff
        out = {"max_slope": slope, "curvature": 0.5 * math.pi ** 2 * dh_max / s_eff ** 2,
               "compression": compression, "min_scale": 1.0 - compression}
        c = compression
        if c > 0.0:
            hh = self.max_half_height
            s_slope = c * math.pi / self.s_c
            box_l = op.shear_lipschitz(slope + 2.0 * hh * s_slope)
            w_max = hh + BOUND_MARGIN * self.max_half_width * box_l
            iso = slope + hh * s_slope + w_max * s_slope / (1.0 - c)
        else:
            box_l = op.shear_lipschitz(slope)
            iso = slope
        out.update({"box_l": box_l, "slope_l": op.shear_lipschitz(iso), "slope_iso": iso})
        return out

    # ---- frame ---------------------------------------------------------------------------------
    def _coords(self, p):
        return (p.x, p.y) if self.warp_like else (p.y, p.x)

    def _cell_coords(self, cell):
        """(across, along) integer indices of the cell anchor as floats (None: absolute coordinates)."""
        if cell is None:
            return None, None
        end, pick = ops.to_float(cell[0]), ops.to_float(cell[1])
        return (end, pick) if self.warp_like else (pick, end)

    @staticmethod
    def _bracket(x, n_last, s, inv_s, c, k=None):
        """The two yarns / crossings around coordinate x and their positions, in x's frame: x is
        measured from the fabric centre (``k`` None; yarn m then lies at ``(m - c) s``) or from the
        centre of yarn ``k`` (an integer-valued float: cell-local coordinates, so that every offset
        formed here is small and the yarn's integer index carries the position)."""
        if k is None:
            f, ref = ops.floor(x * inv_s + c), c
        else:
            f, ref = k + ops.floor(x * inv_s), k
        i0 = ops.clip(f, 0.0, n_last)
        i1 = ops.clip(f + 1.0, 0.0, n_last)
        return i0, i1, (i0 - ref) * s, (i1 - ref) * s

    def _end_cut(self, l, k):
        """``|l| - half_len`` for l along this layer's yarns (in l's frame, see :meth:`_bracket`),
        taken from the nearer end of the yarns in cell-local coordinates, so that it keeps the
        resolution of l there."""
        P = self.P
        if k is None:
            return ops.abs(l) - P.half_len
        # l + (k - c) s is the centred coordinate; the ends lie at c +- half_len / s crossings
        towards_last = l + (k - P.end_last) * P.s_c
        towards_first = -l - (k - P.end_first) * P.s_c
        return ops.maximum(towards_last, towards_first)

    def _across(self, a, k=None):
        P = self.P
        j0, j1, x0, x1 = self._bracket(a, P.a_last, P.s_a, P.inv_s_a, P.c_a, k)
        left = ops.select(j0 > 0.0, a - (x0 - P.s_a), BIG)
        right = ops.select(j1 < P.a_last, (x1 + P.s_a) - a, BIG)
        return j0, j1, x0, x1, ops.minimum(left, right) - P.max_half_width

    @staticmethod
    def _along_ray(d, direction, axis):
        """A distance to a set bounded by planes normal to the layer's across (0) or along (1)
        axis, as a free length along the ray (the direction's component on that axis)."""
        if direction is None:
            return d
        return d / ops.maximum(direction[axis], MIN_DIRECTION)

    # ---- one candidate yarn ----------------------------------------------------------------------
    def _candidate(self, want_surface, direction, v, z, zloc, h, dh, press, cut, index, tl):
        """The candidate yarn at ``v`` across, height ``z`` over a centre line at ``h`` (slope
        ``dh``), ``zloc`` along (circular-frame sign), of layer type ``tl`` (None: the layer's one
        type), phases from crossing ``index``; ``press`` = (sfac, ds, sg, sdg): the section scale
        (1 - compression), its slope, and the centre line's shift sigma c g and its slope, or None
        (never compressed). A subroutine: one GLSL function for all candidates of the layer (in
        Dr.Jit inlined into the layer's function, see :func:`.ops.subroutine`)."""
        flat = [v, z, zloc, h, dh, cut, ops.to_uint(index)]
        n_press = 0 if press is None else 4
        flat += [] if press is None else list(press)
        flat += [] if tl is None else [tl]
        flat += [] if direction is None else list(direction)

        def body(v, z, zloc, h, dh, cut, index, *rest):
            pr = rest[:n_press] if n_press else None
            rest = rest[n_press:]
            t = None
            if tl is not None:
                t, rest = rest[0], rest[1:]
            dirs = tuple(rest) if direction is not None else None
            Y = self.T.at(t)
            phases = _phases(Y, index)
            if pr is not None:
                sfac, ds, sg, sdg = pr
                hh = Y.half_height
                hc, dhc = h - sg * hh, dh - sdg * hh
            else:
                sfac = ds = None
                hc, dhc = h, dh
            out = self._yarn(Y, v, z - hc, zloc, phases, dhc, sfac, ds, cut, want_surface, dirs)
            if want_surface:
                d, comp, tan = out
                return d, comp, tan.x, tan.y, tan.z, Y.type_id
            return out

        r = ops.subroutine(body, *flat)
        if want_surface:
            d, comp, tx, ty, tz, tid = r
            return d, comp, Vec3(tx, ty, tz), tid
        return r

    def _yarn(self, Y, v, w, zloc, phases, dh, sfac, ds, cut, want_surface, direction):
        """One candidate yarn of type row ``Y``: v across, w above the centre line, zloc along
        (circular-frame sign), dh / ds the centre-line slope and section-scale slope along the fabric
        axis of the yarn, sfac the section scale (1 - compression), cut the end-cut distance.
        ``direction`` (|d_across|, |d_along|, |d_z|): a free length along the ray instead."""
        P = self.P
        k = Y.k
        hh = Y.half_height
        sf = 1.0 if sfac is None else sfac
        box = ops.maximum(ops.abs(v) - Y.outer, (ops.abs(w) - hh * sf) * P.inv_box_l)
        margin = BOUND_MARGIN * Y.outer
        cy = w * k if sfac is None else w * (k / sfac)
        kern = self.kernel
        if not want_surface and direction is not None:
            # free length along the ray: the direction stretched by the shear, the section scale
            # and the twists (:meth:`YarnKernel.distance_along`); uncompressed layers only
            da, dl, dz = direction
            curvature, max_slope = P.curvature, P.max_slope

            def stretch(d, tau, da, dl, dz, dh):
                slope = ops.minimum(ops.abs(dh) + curvature * ops.abs(d), max_slope)
                m = ops.sqrt(da * da + ops.square(k * (dz + slope * dl)))
                return ops.sqrt(ops.square(m + tau * dl) + dl * dl)
            detail = kern.distance_along(Y, v, cy, zloc, phases, stretch, (da, dl, dz, dh))
            # the box as two slabs, each a free length along the ray (the yarn lies in both)
            box_along = ops.maximum((ops.abs(v) - Y.outer) / ops.maximum(da, MIN_DIRECTION),
                                    (ops.abs(w) - hh) / ops.maximum(dz + max_slope * dl, MIN_DIRECTION))
            return ops.maximum(ops.maximum(box_along, detail), cut / ops.maximum(dl, MIN_DIRECTION))
        if not want_surface:
            dy = kern.distance(Y, v, cy, zloc, phases)
            # uncompressed: the shear's factor along the segment to the nearest surface (shorter
            # than |dy|); compressed: the isotropic factor of the compressed map
            if sfac is None:
                lip = Y.lipk * op.shear_lipschitz_local(dh, P.curvature, dy, P.max_slope)
            else:
                lip = Y.lipk * P.slope_l
            return ops.maximum(ops.select(box > margin, box, dy / lip), cut)
        d, comp, t = kern.surface(Y, v, cy, zloc, phases)
        # for choosing the yarn at a hit: far from it, its box distance *not* divided by the layer's
        # slope factor (bounds of different layers are scaled differently; a coarse hit far above
        # the cloth must still name the yarn on top); near it, the detailed bound (~ the distance)
        box_raw = ops.maximum(ops.abs(v) - Y.outer, ops.abs(w) - hh * sf)
        d = ops.maximum(ops.select(box > margin, box_raw, d / (Y.lipk * P.slope_l)), cut)
        dl = self.z_sign * t.z                                  # along the fabric axis of the yarn
        dz = t.y * (sf / k) + dh * dl
        if sfac is not None:
            dz = dz + (w / sfac) * ds * dl
        tangent = Vec3(t.x, dl, dz) if self.warp_like else Vec3(dl, t.x, dz)
        return d, comp, tangent

    def _distance_of(self, direction, compressed, *cand):
        """A candidate's distance: the along-ray bound on an uncompressed layer, the isotropic
        one on a compressed layer (whether a layer is compressed at all is structure; how much,
        data)."""
        return self._candidate(False, None if compressed else direction, *cand)

    @property
    def index_offset(self) -> int:
        return 0



class _GroundLayer(_LayerBase):
    """Distance field of the warp or the weft layer (all yarns of one direction)."""

    def __init__(self, ff, is_warp: bool):
        desc = ff.desc
        layer = desc.warp if is_warp else desc.weft
        super().__init__(ff, is_warp, list(layer.yarns))
        self.kind = "warp" if is_warp else "weft"
        self.is_warp = is_warp
        self.layer = layer
        if is_warp:
            n_a, s_a, n_c, s_c = desc.warp.count, desc.warp.spacing, desc.weft.count, desc.weft.spacing
        else:
            n_a, s_a, n_c, s_c = desc.weft.count, desc.weft.spacing, desc.warp.count, desc.warp.spacing
        self.s_c = s_c
        c_a, c_c = 0.5 * (n_a - 1), 0.5 * (n_c - 1)
        half_len = 0.5 * n_c * s_c
        if is_warp and desc.own_pick_position:
            half_len += 0.5 * s_c            # the ends also carry the last row's supplementary picks
        lv = desc.levels()
        pat = desc.pattern
        self.face_ties = is_warp and pat is not None and pat.face_ties
        self.back_ties = is_warp and pat is not None and pat.back_ties
        self.ground = ff.ground                      # _Grid or None
        self.has_bg = pat is not None and pat.has_background
        self.seq = np.asarray(layer.yarns, np.int32)
        if is_warp:
            h = {"h_over": lv.warp_over, "h_under": lv.warp_under,
                 "h_tie_face": lv.warp_tie_face, "h_tie_back": lv.warp_tie_back}
            heights = desc.warp_heights()
        else:
            h = {"h_over": lv.weft_over, "h_under": lv.weft_under, "h_tie_face": 0.0, "h_tie_back": 0.0}
            heights = [lv.weft_over, lv.weft_under]
        host = {"n_a": n_a, "a_last": n_a - 1.0, "s_a": s_a, "c_a": c_a, "n_c": n_c, "c_last": n_c - 1.0,
                "s_c": s_c, "c_c": c_c, "half_len": half_len,
                # cell-local end cut: the ends lie at c_c +- half_len / s_c crossings
                "end_last": c_c + half_len / s_c, "end_first": c_c - half_len / s_c,
                "z_offset": layer.z_offset, "max_half_width": self.max_half_width,
                "index_offset": 0.0 if is_warp else float(desc.warp.count), "n_seq": len(self.seq),
                "inv_n_seq": 1.0 / len(self.seq), **h}
        host.update(self._slopes(heights, s_c, layer.compression))
        self.compressed = layer.compression > 0.0
        self._finish(host, uints=("n_seq",))
        if len(self.type_ids) > 1:
            self.seq_tab = ff.backend.table(np.array([self.local[int(t)] for t in self.seq], np.uint32), "uint")

    @property
    def index_offset(self) -> int:
        return 0 if self.is_warp else self.desc.warp.count

    # ---- crossings ------------------------------------------------------------------------
    def _over(self, j, i):
        """Is this layer's yarn j over the crossing yarn i? Returns (over Bool, tie code or None)."""
        ff = self.ff
        pick, end = (i, j) if self.is_warp else (j, i)
        w = ff.weave(pick, end)
        tie = None
        if self.ground is not None:
            g = self.ground(pick, end)
            if self.has_bg:
                wf = ~w if ff.figure is None else ff.figure(pick, end)
                w = ops.select((g & 1) > 0, w, wf)
            if self.desc.pattern.face_ties or self.desc.pattern.back_ties:
                tie = g >> 1
                if self.desc.pattern.face_ties:
                    w = w | (tie == TIE_FACE)
                if self.desc.pattern.back_ties:
                    w = w & (tie != TIE_BACK)
        over = w if self.is_warp else ~w
        return over, tie

    def _height_of(self, over, tie):
        P = self.P
        h = ops.select(over, P.h_over, P.h_under)
        if self.face_ties:
            h = ops.select(tie == TIE_FACE, P.h_tie_face, h)
        if self.back_ties:
            h = ops.select(tie == TIE_BACK, P.h_tie_back, h)
        return h

    def _type_of(self, j):
        """The layer-local type index of yarn ``j`` (None: the layer has one type)."""
        if len(self.type_ids) == 1:
            return None
        return ops.gather(self.seq_tab, ops.remainder(ops.to_uint(j), self.P.n_seq, self.P.inv_n_seq))

    # ---- centre line ----------------------------------------------------------------------
    def _flattening(self, t):
        """Flattening weight cos^2(pi t) of a pressed crossing at t = 0 (and its slope along the
        yarn), and whether crossing i0 (t < 1/2) or i1 is the nearer; () without compression."""
        if not self.compressed:
            return ()
        s, c = ops.sincos(2.0 * math.pi * t)
        return 0.5 + 0.5 * c, (-math.pi * s) * self.P.inv_s_c, t < 0.5

    def _centre_line(self, j, i0, i1, blend, dblend, g0=None, dg0=None, near0=None):
        """Centre line of yarn ``j`` between crossings i0 and i1 (``blend`` the half-cosine weight
        along the cell): (height h, slope dh, compression: None, or (section scale sfac, its slope
        ds, the centre line's shift sigma c g and its slope), so that a yarn type's centre line is
        ``h - sigma * c * g * half_height``: the free side moves towards the contact side)."""
        P = self.P
        o0, t0 = self._over(j, i0)
        o1, t1 = self._over(j, i1)
        h0, h1 = self._height_of(o0, t0), self._height_of(o1, t1)
        h = h0 + (h1 - h0) * blend
        dh = (h1 - h0) * dblend * P.inv_s_c
        if not self.compressed:
            return h, dh, None
        # pressed: the yarn changes side at this crossing (neighbours clamped to the fabric, the
        # same for both cells around a crossing, so the flattening is continuous)
        c = P.compression
        pressed0 = (o0 != self._over(j, ops.maximum(i0 - 1.0, 0.0))[0]) | \
            (o0 != self._over(j, ops.minimum(i0 + 1.0, P.c_last))[0])
        pressed1 = (o1 != self._over(j, ops.maximum(i1 - 1.0, 0.0))[0]) | \
            (o1 != self._over(j, ops.minimum(i1 + 1.0, P.c_last))[0])
        pressed = ops.select(near0, pressed0, pressed1)
        sigma = ops.select(ops.select(near0, o0, o1), 1.0, -1.0)
        g = ops.select(pressed, g0, 0.0)
        dg = ops.select(pressed, dg0, 0.0)
        return h, dh, (1.0 - c * g, -c * dg, sigma * (c * g), sigma * (c * dg))

    # ---- field ----------------------------------------------------------------------------
    def evaluate(self, p, want_surface=False, direction=None, cell=None):
        """The layer's field at ``p`` (Vec3): fabric-frame coordinates, or with ``cell`` (see
        :meth:`FabricField.distance`) coordinates relative to that crossing. ``direction``: the ray's
        unit direction (a free length along it)."""
        P = self.P
        a, l = self._coords(p)
        ka, kc = self._cell_coords(cell)
        dirs = None
        if direction is not None:
            da, dl = self._coords(direction)
            dirs = (ops.abs(da), ops.abs(dl), ops.abs(direction.z))
        z = p.z - P.z_offset
        j0, j1, x0, x1, best = self._across(a, ka)
        best = self._along_ray(best, dirs, 0)
        i0, i1, y0, _ = self._bracket(l, P.c_last, P.s_c, P.inv_s_c, P.c_c, kc)
        t = ops.clip((l - y0) * P.inv_s_c, 0.0, 1.0)
        zloc = self.z_sign * (l - y0)
        cut = self._end_cut(l, kc)
        blend, dblend = self._blend_along(t)
        flattening = self._flattening(t)

        def candidate(k, *state):
            # the yarn at the nearer (k = 0) or the farther (k = 1) of the two bracketing positions
            j, xj = ops.pick(k, j0, j1), ops.pick(k, x0, x1)
            h, dh, press = self._centre_line(j, i0, i1, blend, dblend, *flattening)
            args = (a - xj, z, zloc, h, dh, press, cut, i0, self._type_of(j))
            if not want_surface:
                return (ops.minimum(state[0], self._distance_of(dirs, press is not None, *args)),)
            # attributes of the nearest *evaluated* yarn (not gated by the rest bound, so that a
            # coarse hit far from every surface -- a big footprint -- still names a sensible yarn)
            d, c, tan, tid = self._candidate(True, None, *args)
            return _flat(_nearer(_unflat(state), d, c, j + P.index_offset, tid, tan))

        if not want_surface:
            return ops.repeat(2, (best,), candidate, like=a)[0]
        return _unflat(ops.repeat(2, _flat(_nearer(None)), candidate, like=a))

    def _blend_along(self, t):
        return _blend(t)



class _ZoneLayer(_LayerBase):
    """One supplementary-weft slot: weft-like yarns present where the slot's grid says, with their
    own yarn type per zone, cut flat half-way between crossings at the ends of each run."""

    def __init__(self, ff, slot: int):
        desc = ff.desc
        pat = desc.pattern
        super().__init__(ff, False, [z.type_id for z in pat.zones])
        self.kind = "zones"
        self.slot = slot
        self.grid = ff.slot_grids[slot]
        self.label_bits = pat.label_bits
        self.own_pick = desc.own_pick_position
        n_a, s_a = desc.weft.count, desc.weft.spacing
        n_c, s_c = desc.warp.count, desc.warp.spacing
        self.s_c = s_c
        c_a, c_c = 0.5 * (n_a - 1), 0.5 * (n_c - 1)
        heights = {s: desc.zone_height(slot, s) for s in STATES}
        present = sorted(pat.slot_states[slot]) or [STATE_FACE]
        hs = [heights[s] for s in present]
        host = {"n_a": n_a, "a_last": n_a - 1.0, "s_a": s_a, "c_a": c_a, "n_c": n_c, "c_last": n_c - 1.0,
                "s_c": s_c, "c_c": c_c, "half_len": 0.5 * n_c * s_c,
                "end_last": c_c + 0.5 * n_c, "end_first": c_c - 0.5 * n_c, "half": 0.5 * s_c,
                "z_offset": pat.z_offset, "max_half_width": self.max_half_width,
                "index_offset": float(desc.warp.count), "n_picks": float(desc.weft.count)}
        host.update({f"h_state{s}": heights[s] for s in STATES})
        flat = 0.0
        compression = 0.0
        if self.own_pick:
            lv = desc.levels()
            hs = [lv.zone_face, lv.zone_back[-1]]
            # each slot on its own pick: the slots' picks share the gap to the next ground pick evenly
            pick_shift = (slot + 1) * s_a / (len(pat.slots) + 1)
            host.update({"pick_shift": pick_shift,
                         "end_blend": 0.5 - 0.5 * math.cos(math.pi * pick_shift / s_a),   # the ends' path there
                         "clearance": lv.zone_clearance, "hz2": 2.0 * lv.zone_half_height})
            self.warp_paths = ff.warp_paths
            self.all_grids = ff.slot_grids
            # a supplementary weft passes from one side of the ends to the other in the gap between
            # them: flat over the middle TRANSITION_FLAT of each end's half-width, then a half cosine
            flat = min(0.4, TRANSITION_FLAT * lv.warp_half_width / s_c)
            # the weft layer's compression, where a supplementary weft changes side of the ends (the
            # same flattening as the ground's, see _GroundLayer)
            compression = desc.weft.compression
        self.compressed = compression > 0.0
        host.update({"flat": flat, "squeeze": 1.0 / (1.0 - 2.0 * flat)})
        host.update(self._slopes(hs, s_c * (1.0 - 2.0 * flat), compression))
        self._finish(host)
        zone_local = [0] + [self.local[z.type_id] for z in pat.zones]
        if len(self.type_ids) > 1:
            self.zone_tab = ff.backend.table(np.array(zone_local, np.uint32), "uint")

    @property
    def index_offset(self) -> int:
        return self.desc.warp.count

    def _height(self, state):
        P = self.P
        h = P.h_state0
        for s in STATES[1:]:
            h = ops.select(state == s, getattr(P, f"h_state{s}"), h)
        return h

    def _placed(self, i, j, code):
        """Own pick position: centre-line height at crossing (row i, end j), against the end as it
        lies between ground picks i and i + 1 at this slot's pick. Above the end (face, back tie) or below it
        (back, face tie), stacked with the other slots' wefts there: below, a face-tied weft nearest
        the end, then back wefts in slot order; above, back-tied wefts in slot order, then the face
        weft."""
        P = self.P
        warp = self.warp_paths
        o0, t0 = warp._over(j, i)
        o1, t1 = warp._over(j, ops.minimum(i + 1.0, P.a_last))
        h0 = warp._height_of(o0, t0)
        h_end = h0 + (warp._height_of(o1, t1) - h0) * P.end_blend
        lmask = (1 << self.label_bits) - 1
        state = code >> self.label_bits
        rank = None
        for s, grid in enumerate(self.all_grids):
            if s == self.slot:
                continue
            c = grid(i, j)
            st = c >> self.label_bits
            there = (c & lmask) != 0
            tie_back, tie_face, back = there & (st == STATE_TIE_BACK), there & (st == STATE_TIE_FACE), \
                there & (st == STATE_BACK)
            below_me = s < self.slot
            r = ops.select((state == STATE_FACE) & tie_back, 1.0, 0.0)
            r = r + ops.select((state == STATE_TIE_BACK) & tie_back, 1.0, 0.0) if below_me else r
            r = r + ops.select((state == STATE_BACK) & (tie_face | back), 1.0, 0.0) if below_me else \
                r + ops.select((state == STATE_BACK) & tie_face, 1.0, 0.0)
            rank = r if rank is None else rank + r
        above = (state == STATE_FACE) | (state == STATE_TIE_BACK)
        offset = P.clearance if rank is None else P.clearance + rank * P.hz2
        return h_end + ops.select(above, offset, -offset)

    def _above(self, code):
        state = code >> self.label_bits
        return (state == STATE_FACE) | (state == STATE_TIE_BACK)

    def _pressing(self, i, j0, j1, c0, c1, t):
        """Compression at the nearer crossing (own picks): (sfac, ds, sigma c g, sigma c dg) as in
        _GroundLayer -- pressed where the same weft is on the other side of the ends at a
        neighbouring crossing."""
        P = self.P
        lmask = (1 << self.label_bits) - 1
        cm = self.grid(i, ops.maximum(j0 - 1.0, 0.0))
        cp = self.grid(i, ops.minimum(j1 + 1.0, P.c_last))
        k0, k1, km, kp = (c & lmask for c in (c0, c1, cm, cp))
        a0, a1, am, ap = (self._above(c) for c in (c0, c1, cm, cp))
        pressed0 = ((k0 == km) & (a0 != am)) | ((k0 == k1) & (a0 != a1))
        pressed1 = ((k1 == k0) & (a1 != a0)) | ((k1 == kp) & (a1 != ap))
        near0 = t < 0.5
        pressed = ops.select(near0, pressed0, pressed1)
        sigma = ops.select(ops.select(near0, a0, a1), 1.0, -1.0)
        s, c = ops.sincos(2.0 * math.pi * t)
        g = ops.select(pressed, 0.5 + 0.5 * c, 0.0)             # cos^2(pi t)
        dg = ops.select(pressed, (-math.pi * s) * P.inv_s_c, 0.0)
        comp = P.compression
        return 1.0 - comp * g, -comp * dg, sigma * (comp * g), sigma * (comp * dg)

    def _type_of(self, label):
        if len(self.type_ids) == 1:
            return None
        return ops.gather(self.zone_tab, label)

    def _blend_along(self, t):
        return _blend_flat(t, self.P.flat, self.P.squeeze) if self.own_pick else _blend(t)

    def row_candidates(self, i, l, j0, j1, x0, x1, t, blend, dblend, end_cut):
        """The slot's wefts in pick row ``i`` at ``l`` along it, between ends j0 and j1 (at x0, x1;
        ``t`` the position between them, ``blend`` its half-cosine weight): two candidates
        (present, label, centre-line height, its slope, end-cut distance) -- A the weft crossing
        j0 (and j1 if the same run), B a different weft crossing j1 -- and the compression at the
        nearer crossing (None: the layer is never compressed)."""
        P = self.P
        half = P.half
        lmask = (1 << self.label_bits) - 1
        c0, c1 = self.grid(i, j0), self.grid(i, j1)
        k0, k1 = c0 & lmask, c1 & lmask
        if self.own_pick:
            h0, h1 = self._placed(i, j0, c0), self._placed(i, j1, c1)
        else:
            h0 = self._height(c0 >> self.label_bits)
            h1 = self._height(c1 >> self.label_bits)
        same = k1 == k0
        hA1 = ops.select(same, h1, h0)
        cands = [(k0 != 0, k0, h0 + (hA1 - h0) * blend, (hA1 - h0) * dblend * P.inv_s_c,
                  ops.maximum(end_cut, ops.select(same, -BIG, l - (x0 + half)))),
                 ((k1 != 0) & ~same, k1, h1, h1 * 0.0,
                  ops.maximum(end_cut, (x1 - half) - l))]
        press = self._pressing(i, j0, j1, c0, c1, t) if self.compressed else None
        return cands, press

    def evaluate(self, p, want_surface=False, direction=None, cell=None):
        """The slot's field at ``p`` (fabric frame, or relative to crossing ``cell``)."""
        P = self.P
        a, l = self._coords(p)                              # a = y (picks), l = x (ends)
        ka, kc = self._cell_coords(cell)
        dirs = None
        if direction is not None:
            da, dl = self._coords(direction)
            dirs = (ops.abs(da), ops.abs(dl), ops.abs(direction.z))
        if self.own_pick:
            a = a - P.pick_shift
        z = p.z - P.z_offset
        i0, i1, y0, y1, best = self._across(a, ka)
        best = self._along_ray(best, dirs, 0)
        j0, j1, x0, x1 = self._bracket(l, P.c_last, P.s_c, P.inv_s_c, P.c_c, kc)
        half = P.half
        # runs not covering j0 or j1 end at least half a spacing away (flat cut planes)
        left = ops.select(j0 > 0.0, l - (x0 - half), BIG)
        right = ops.select(j1 < P.c_last, (x1 + half) - l, BIG)
        best = ops.minimum(best, self._along_ray(ops.minimum(left, right), dirs, 1))
        t = ops.clip((l - x0) * P.inv_s_c, 0.0, 1.0)
        blend, dblend = self._blend_along(t)
        zloc = l - x0
        end_cut = self._end_cut(l, kc)

        def row(k, *state):
            # the pick row below (k = 0) or above (k = 1) a
            i, yi = ops.pick(k, i0, i1), ops.pick(k, y0, y1)
            v = a - yi
            cands, press = self.row_candidates(i, l, j0, j1, x0, x1, t, blend, dblend, end_cut)

            def candidate(m, *state):
                valid, label, h, dh, cut = (ops.pick(m, *values) for values in zip(*cands))
                args = (v, z, zloc, h, dh, press, cut, j0, self._type_of(label))
                if not want_surface:
                    d = self._distance_of(dirs, self.compressed, *args)
                    return (ops.minimum(state[0], ops.select(valid, d, BIG)),)
                d, c, tan, tid = self._candidate(True, None, *args)
                yarn = ops.to_float(label) * P.n_picks + i + P.index_offset
                return _flat(_nearer(_unflat(state), ops.select(valid, d, BIG), c, yarn, tid, tan))
            return ops.repeat(2, state, candidate, like=a)

        if not want_surface:
            return ops.repeat(2, (best,), row, like=a)[0]
        return _unflat(ops.repeat(2, _flat(_nearer(None)), row, like=a))



class _BindingLayer(_GroundLayer):
    """The binding warp of a lampas (:class:`~mitsuba_fabric.model.description.BindingWarp`):
    warp-like yarns half way between two main ends, one per ``ratio`` main ends, that interlace
    with the supplementary wefts only.

    Along an end the centre line passes a *knot* at every pick: the ground pick of row i and the
    S supplementary picks after it, evenly spaced (``weft.spacing / (S + 1)``, the supplementary
    picks' own positions), with a half cosine between knots. At a supplementary pick the binding
    end lies against that pick's weft as it passes between the two main ends around the binding
    end (the higher / lower of its heights at those two ends): over it where the binding weave has
    the binding end over row i, under it elsewhere; where no weft passes there, at the warp's
    mid-plane. At a ground pick it lies against the ground weft (the higher / lower of its
    heights at the two main ends), over it where the mean of the neighbouring knots' heights is
    above the weft's mean height, under it elsewhere: it does not weave the ground, it passes it
    on the side the pattern wefts put it. Midway between two main ends the ground and the
    supplementary wefts are never flattened by compression, so only their centre lines enter.
    (Its evaluation is the ground layer's, with the knots as crossings.)"""

    def __init__(self, ff):
        desc = ff.desc
        bw = desc.binding
        pat = desc.pattern
        _LayerBase.__init__(self, ff, True, list(bw.yarns))
        self.kind = "binding warp"
        self.is_warp = True
        self.S = S = len(pat.slots)
        n_rows = desc.weft.count
        n_a = bw.count(desc.warp.count)
        s_a = bw.ratio * desc.warp.spacing
        c_a = (0.5 * (desc.warp.count - 1) - bw.offset - 0.5) / bw.ratio
        n_c = n_rows * (S + 1)
        self.s_c = s_c = desc.weft.spacing / (S + 1)
        c_c = (S + 1) * 0.5 * (n_rows - 1)
        half_len = 0.5 * n_rows * desc.weft.spacing + 0.5 * desc.weft.spacing   # as the main ends
        self.seq = np.asarray(bw.yarns, np.int32)
        self.binding_weave = _Weave(ff.backend, bw.weave, "binding_weave")
        lv = desc.levels()
        self.weft_paths, self.zone_paths = ff.weft_paths, ff.zone_paths
        lo, hi = desc.binding_heights()
        flat = lv.binding_flat
        host = {"n_a": n_a, "a_last": n_a - 1.0, "s_a": s_a, "c_a": c_a, "n_c": n_c, "c_last": n_c - 1.0,
                "s_c": s_c, "c_c": c_c, "half_len": half_len,
                "end_last": c_c + half_len / s_c, "end_first": c_c - half_len / s_c,
                "z_offset": bw.z_offset, "max_half_width": self.max_half_width,
                "index_offset": float(desc.binding_index_offset), "n_seq": len(self.seq),
                "inv_n_seq": 1.0 / len(self.seq),
                "ratio": float(bw.ratio), "offset": float(bw.offset), "s_main": desc.warp.spacing,
                "rows_last": n_rows - 1.0, "hb": lv.binding_half_height, "hz": lv.zone_half_height,
                "hf": lv.weft_half_height, "neutral": desc.warp.offset,
                "flat": flat, "squeeze": 1.0 / (1.0 - 2.0 * flat)}
        host.update(self._slopes([lo, hi], s_c * (1.0 - 2.0 * flat), 0.0))
        self.compressed = False
        self._finish(host, uints=("n_seq",))
        if len(self.type_ids) > 1:
            self.seq_tab = ff.backend.table(np.array([self.local[int(t)] for t in self.seq], np.uint32), "uint")

    @property
    def index_offset(self) -> int:
        return self.desc.binding_index_offset

    # cell-local coordinates (FabricField.distance with ``cell``): the anchor is a crossing of the
    # main warp (end e, pick p); knot (S + 1) p lies on ground pick p, and the point is re-measured
    # from the binding end to the left of main end e (an offset below ratio spacings)
    def _cell_coords(self, cell):
        ka, kc = _LayerBase._cell_coords(self, cell)
        return ka, (None if kc is None else kc * float(self.S + 1))

    def _across(self, a, k=None):
        if k is None:
            return _LayerBase._across(self, a)
        P = self.P
        bk = ops.floor((k - P.offset - 0.5) * P.inv_ratio)
        shift = (k - (bk * P.ratio + P.offset + 0.5)) * P.s_main
        j0, j1, x0, x1, best = _LayerBase._across(self, a + shift, bk)
        return j0, j1, x0 - shift, x1 - shift, best

    def _blend_along(self, t):
        return _blend_flat(t, self.P.flat, self.P.squeeze)

    def _pattern_knot(self, b, jl, i, s):
        zl = self.zone_paths[s]
        lmask = (1 << zl.label_bits) - 1
        c0, c1 = zl.grid(i, jl), zl.grid(i, jl + 1.0)
        k0 = c0 & lmask
        present = (k0 != 0) & (k0 == (c1 & lmask))
        z0, z1 = zl._placed(i, jl, c0), zl._placed(i, jl + 1.0, c1)
        P = self.P
        reach = P.hz + P.hb
        h = ops.select(self.binding_weave(i, b), ops.maximum(z0, z1) + reach, ops.minimum(z0, z1) - reach)
        return ops.select(present, h, P.neutral)

    def _ground_knot(self, jl, i, before, after):
        weft = self.weft_paths
        o0, t0 = weft._over(i, jl)
        o1, t1 = weft._over(i, jl + 1.0)
        h0, h1 = weft._height_of(o0, t0), weft._height_of(o1, t1)
        hi, lo = ops.maximum(h0, h1), ops.minimum(h0, h1)
        reach = self.P.hf + self.P.hb
        return ops.select(before + after >= hi + lo, hi + reach, lo - reach)

    def _centre_line(self, j, i0, i1, blend, dblend):
        """Centre line of binding end ``j`` between knots i0 and i1 = i0 + 1 (clamped at the last):
        (height, slope, None: never compressed)."""
        P = self.P
        S = self.S
        r = ops.floor(i0 / (S + 1))
        q = i0 - r * (S + 1)
        jl = j * P.ratio + P.offset
        last = P.rows_last
        K = [self._pattern_knot(j, jl, r, s) for s in range(S)]
        before = ops.select(r > 0.0, self._pattern_knot(j, jl, ops.maximum(r - 1.0, 0.0), S - 1), K[0])
        after = self._pattern_knot(j, jl, ops.minimum(r + 1.0, last), 0)
        g_here = self._ground_knot(jl, r, before, K[0])
        g_next = self._ground_knot(jl, ops.minimum(r + 1.0, last), K[S - 1], after)
        h0, h1 = g_here, K[0]
        for s in range(S):
            h0 = ops.select(q == s + 1, K[s], h0)
            h1 = ops.select(q == s + 1, K[s + 1] if s + 1 < S else g_next, h1)
        h1 = ops.select(i1 == i0, h0, h1)
        h = h0 + (h1 - h0) * blend
        dh = (h1 - h0) * dblend * P.inv_s_c
        return h, dh, None



class FabricField:
    """The whole fabric's distance field (fabric frame, mm), for one back-end (default: Dr.Jit in
    the current Mitsuba variant). Points and directions are anything with ``.x``, ``.y``, ``.z``
    (``mi.Point3f``, :class:`~mitsuba_fabric.field.ops.Vec3`); cells anything with ``.x``, ``.y``
    (``mi.Point2i``) or a pair of integers."""

    def __init__(self, desc: FabricDescription, backend=None):
        self.backend = backend = DrJitBackend() if backend is None else backend
        self.desc = desc
        # every yarn type's values, once (the layers that have a type read the same parameters)
        self.type_params = [Params(backend, type_values(t) | {"type_id": float(i)})
                            for i, t in enumerate(desc.yarn_types)]
        self.weave = _Weave(backend, desc.weave)
        pat = desc.pattern
        self.ground = _Grid(backend, pat.ground, pat.tile) if pat is not None and pat.ground is not None else None
        self.figure = _Weave(backend, pat.figure, "figure") if pat is not None and pat.figure is not None else None
        self.slot_grids = [_Grid(backend, g, pat.tile) for g in pat.slots] if pat is not None else []
        self.layers = [_GroundLayer(self, is_warp) for is_warp, layer in ((True, desc.warp), (False, desc.weft))
                       if layer.visible]
        binding = desc.binding is not None and desc.binding.visible
        if pat is not None and (pat.visible or binding):
            if desc.own_pick_position:
                # supplementary wefts are placed against the warp ends (visible or not)
                self.warp_paths = next((x for x in self.layers if isinstance(x, _GroundLayer) and x.is_warp),
                                       None) or _GroundLayer(self, True)
            zone_layers = [_ZoneLayer(self, s) for s in range(len(pat.slots))]
            if pat.visible:
                self.layers += zone_layers
            if binding:
                # the binding warp lies against the ground and supplementary wefts (visible or not)
                self.weft_paths = next((x for x in self.layers if isinstance(x, _GroundLayer) and not x.is_warp),
                                       None) or _GroundLayer(self, False)
                self.zone_paths = zone_layers
                self.layers.append(_BindingLayer(self))
        # geometric hit-threshold floor: a small fraction of the finest feature
        finest = min(min(t.fibre_r, t.cover_t or t.fibre_r, t.radius_height) for t in desc.yarn_types)
        self.feature_size = finest
        # the largest Lipschitz factor divided out anywhere: |f| < eps means a true distance of at
        # most about lipschitz^2 * eps (the inverse maps stretch by the same factors)
        self.lipschitz = max([layer.lipschitz for layer in self.layers] or [1.0])
        w, f = desc.warp, desc.weft
        host = {"w_spacing": w.spacing, "w_last": w.count - 1.0, "w_centre": 0.5 * (w.count - 1),
                "f_spacing": f.spacing, "f_last": f.count - 1.0, "f_centre": 0.5 * (f.count - 1)}
        # the spacings split into their float32 value and the rest (cell centres to ~2x float32)
        for k in ("w_spacing", "f_spacing"):
            host["inv_" + k] = 1.0 / host[k]
            host[k + "_hi"] = float(np.float32(host[k]))
            host[k + "_lo"] = host[k] - host[k + "_hi"]
        if desc.clip is not None:
            (px, py, pz), (nx, ny, nz) = desc.clip.point, desc.clip.normal
            host.update({"clip_px": px, "clip_py": py, "clip_pz": pz, "clip_nx": nx, "clip_ny": ny, "clip_nz": nz})
        self.P = Params(backend, host)

    @property
    def texture_bytes(self) -> int:
        """Bytes of every table the kernel gathers from (weave units, sequences, pattern grids)."""
        n = self.desc.weave.size * 4 + (self.desc.pattern.nbytes if self.desc.pattern is not None else 0)
        for layer in self.layers:
            n += 4 * len(getattr(layer, "seq", ()))
        return n

    # ---- cell-local coordinates ------------------------------------------------------------
    # Far from the centre of a large fabric a float32 fabric-frame point is coarse (2.4e-4 mm at
    # 2048 mm), and every evaluation of a ray's point rounds anew. With a ``cell`` (warp end, weft
    # pick) the field takes p relative to the centre of that crossing instead: the layers find their
    # yarns and crossings from the cell's integer indices, so all offsets they form are small, and a
    # point near the cell resolves fibre detail anywhere.

    def cell_of(self, p):
        """The crossing (warp end, weft pick) nearest to fabric-frame point ``p``, clamped to the
        fabric: an anchor for cell-local coordinates (a pair of ints)."""
        P = self.P
        j = ops.clip(ops.round(p.x * P.inv_w_spacing + P.w_centre), 0.0, P.w_last)
        i = ops.clip(ops.round(p.y * P.inv_f_spacing + P.f_centre), 0.0, P.f_last)
        return (ops.to_int(j), ops.to_int(i))

    def _cell_centre(self, cell):
        """Fabric-frame centre of crossing ``cell``, ``(m - c) * spacing``, as a float32 value hi and
        the rest lo (hi + lo to about twice float32 precision): the index offset m - c is a
        half-integer (exact), the spacing is split into its float32 value and the rest, and the
        product's rounding error is recovered exactly by a fused multiply-add."""
        P = self.P

        def centre(index, c, s_hi, s_lo):
            u = ops.to_float(index) - c
            hi = u * s_hi
            return hi, ops.fma(u, s_hi, -hi) + u * s_lo
        cx, cy = _cell_pair(cell)
        (hx, lx), (hy, ly) = (centre(cx, P.w_centre, P.w_spacing_hi, P.w_spacing_lo),
                              centre(cy, P.f_centre, P.f_spacing_hi, P.f_spacing_lo))
        return (hx, hy), (lx, ly)

    def to_cell(self, p, cell):
        """Fabric-frame point ``p`` relative to the centre of crossing ``cell`` (a Vec3). The
        difference of two nearby floats is exact, so the result carries only the rounding of p."""
        (hx, hy), (lx, ly) = self._cell_centre(cell)
        return Vec3((p.x - hx) - lx, (p.y - hy) - ly, p.z)

    def from_cell(self, p, cell):
        """Fabric-frame point (float32, a Vec3) of ``p`` given relative to crossing ``cell``."""
        (hx, hy), (lx, ly) = self._cell_centre(cell)
        return Vec3(hx + (p.x + lx), hy + (p.y + ly), p.z)

    def cell_step(self, p, cell):
        """Re-anchor ``p`` (relative to ``cell``) at the crossing nearest to it: (new cell, p
        relative to it). The shift is a small whole number of spacings, so the result keeps the
        resolution of p."""
        P = self.P
        cx, cy = _cell_pair(cell)
        fx, fy = ops.to_float(cx), ops.to_float(cy)
        j = ops.clip(fx + ops.round(p.x * P.inv_w_spacing), 0.0, P.w_last)
        i = ops.clip(fy + ops.round(p.y * P.inv_f_spacing), 0.0, P.f_last)
        q = Vec3(p.x - (j - fx) * P.w_spacing, p.y - (i - fy) * P.f_spacing, p.z)
        return (ops.to_int(j), ops.to_int(i)), q

    # ---- the field -----------------------------------------------------------------------------
    def _layer_call(self, layer, want_surface, p, direction, cell):
        """``layer.evaluate`` as a subroutine (one GLSL function per layer and query kind)."""
        args = [p.x, p.y, p.z]
        if direction is not None:
            args += [direction.x, direction.y, direction.z]
        if cell is not None:
            args += list(_cell_pair(cell))

        def body(*a):
            q = Vec3(*a[:3])
            rest = a[3:]
            dvec = None
            if direction is not None:
                dvec, rest = Vec3(*rest[:3]), rest[3:]
            c = (rest[0], rest[1]) if cell is not None else None
            r = layer.evaluate(q, want_surface=want_surface, direction=dvec, cell=c)
            if want_surface:
                d, comp, index, type_id, t = r
                return d, comp, index, type_id, t.x, t.y, t.z
            return r

        r = ops.subroutine(body, *args)
        if want_surface:
            d, comp, index, type_id, tx, ty, tz = r
            return d, comp, index, type_id, Vec3(tx, ty, tz)
        return r

    def distance(self, p, direction=None, cell=None):
        """Distance bound at ``p``; with a unit ``direction``, a bound on the free length along
        the line ``p + t direction`` (both ways; larger, for tracing) instead of the free radius.
        ``p`` is in the fabric frame, or with ``cell`` (see :meth:`cell_of`) relative to the centre
        of that crossing: the same field, resolved to the float32 precision of the local offset
        instead of the fabric-frame position."""
        p = Vec3(p.x, p.y, p.z)
        direction = None if direction is None else Vec3(direction.x, direction.y, direction.z)
        d = None
        for layer in self.layers:
            dl = self._layer_call(layer, False, p, direction, cell)
            if layer.shown is not None:
                dl = ops.select(layer.shown > 0.5, dl, BIG)
            d = dl if d is None else ops.minimum(d, dl)
        if d is None:
            d = p.x * 0.0 + BIG
        return self._clipped(p, d, cell)

    def _clipped(self, p, d, cell=None):
        """Intersection with the kept half-space of the clip plane: max(d, plane) is a lower bound of
        the distance to the intersection (exact off the cut edges), Lipschitz 1; on the cut face the
        yarn whose interior is cut is the one with the lowest d, so surface() names it."""
        if self.desc.clip is None:
            return d
        q = p if cell is None else self.from_cell(p, cell)
        P = self.P
        plane = (q.x - P.clip_px) * P.clip_nx + (q.y - P.clip_py) * P.clip_ny + (q.z - P.clip_pz) * P.clip_nz
        return ops.maximum(d, plane)

    def surface(self, p, cell=None):
        """At a hit point: (distance to the nearest evaluated yarn -- an estimate, not a bound, far
        from it --, its component, yarn index, yarn-type index, tangent), component / index / type
        as integer-valued floats (index and type -1 off yarns). At a coarse hit (big footprint, far
        above the cloth) the yarn is the nearest of the candidates evaluated around p by their
        undivided box distance, i.e. the yarn on top below p. ``cell``: as for :meth:`distance`."""
        p = Vec3(p.x, p.y, p.z)
        best = None
        for layer in self.layers:
            d, comp, index, type_id, t = self._layer_call(layer, True, p, None, cell)
            if layer.shown is not None:
                d = ops.select(layer.shown > 0.5, d, BIG)
            best = _nearer(best, d, comp, index, type_id, t)
        if best is None:
            zero = p.x * 0.0
            best = (zero + BIG, zero + float(COMPONENT_NONE), zero - 1.0, zero - 1.0, Vec3(zero, zero, zero))
        d, comp, index, type_id, tangent = best
        return self._clipped(p, d, cell), comp, index, type_id, tangent

    def gradient(self, p, h, cell=None):
        """Central-difference gradient by the tetrahedron technique (4 evaluations, a loop over the
        vertices (1, -1, -1), (-1, -1, 1), (-1, 1, -1), (1, 1, 1): the field's code once);
        ``cell``: as for :meth:`distance`."""
        p = Vec3(p.x, p.y, p.z)
        zero = p.x * 0.0

        def body(k, gx, gy, gz):
            # vertex k: x = +1 for k in {0, 3}, y = +1 for k in {2, 3}, z = +1 for k in {1, 3}
            e = Vec3(ops.select((k == 0) | (k == 3), 1.0, -1.0), ops.select(k >= 2, 1.0, -1.0),
                     ops.select((k == 1) | (k == 3), 1.0, -1.0))
            d = self.distance(p + e * h, cell=cell)
            return k + 1, gx + e.x * d, gy + e.y * d, gz + e.z * d

        _, gx, gy, gz = ops.while_loop((ops.full("uint", 0, zero), zero, zero, zero), lambda k, *g: k < 4, body,
                                       labels=("k", "gx", "gy", "gz"), label="tetrahedron_gradient")
        return Vec3(gx, gy, gz)


def _cell_pair(cell):
    if hasattr(cell, "x"):
        return cell.x, cell.y
    return cell[0], cell[1]
