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
"""
from __future__ import annotations

import math
import drjit as dr
import numpy as np

from ..model.description import FabricDescription
from ..model.pattern import STATE_BACK, STATE_FACE, STATE_TIE_BACK, STATE_TIE_FACE, TIE_BACK, TIE_FACE
from ..model.yarn_type import COMPONENT_NONE, YarnType
from . import sdf as op
from .yarn import BOUND_MARGIN, YarnField

BIG = 1e30
# own pick position: fraction of an end's half-width over which a supplementary weft stays level
# before passing to the other side of the ends (keeps it off the ends' shoulders)
TRANSITION_FLAT = 0.8
# a direction component below this counts as this small when dividing by it (free lengths along a
# ray parallel to a plane are then finite: 1e6 times the distance)
MIN_DIRECTION = 1e-6


# ------------------------------------------------------------------------------------------------
# Kernel helpers


def geometry_key(t: YarnType):
    """Yarn types equal in everything but name and BSDFs share one field (one code path)."""
    d = t.to_dict()
    for k in ("name", "bsdf", "cover_bsdf"):
        d.pop(k)
    return tuple(sorted(d.items()))


class _Grid:
    """Kernel side of a :class:`~mitsuba_fabric.model.pattern.PackedGrid` (one gather per lookup)."""

    def __init__(self, mi, grid, tile: bool):
        self.mi = mi
        self.words = mi.UInt32(grid.words)
        self.H, self.W = grid.shape
        self.bits = grid.bits
        self.per = 32 // grid.bits
        self.log_per = int(math.log2(self.per))
        self.mask = (1 << grid.bits) - 1
        self.tile = tile

    def __call__(self, pick, end):
        mi = self.mi
        i, j = mi.UInt32(pick), mi.UInt32(end)
        # never read outside the table, whatever the lanes hold (rays that miss the box are
        # evaluated too, with non-finite positions): modulo when tiled, else clamped
        if self.tile:
            i, j = i % self.H, j % self.W
        else:
            i, j = dr.minimum(i, self.H - 1), dr.minimum(j, self.W - 1)
        e = i * self.W + j
        if self.per == 1:
            return dr.gather(mi.UInt32, self.words, e)
        w = dr.gather(mi.UInt32, self.words, e >> self.log_per)
        return (w >> ((e & (self.per - 1)) * self.bits)) & self.mask


class _PhaseRef:
    """Twist angle accumulated along a yarn up to the crossing ``index`` of the layer it crosses,
    reduced exactly: frac(T z_ref) = (index * A - B) mod 1 in 32-bit fixed point."""

    def __init__(self, mi, index, spacing, centre, sign):
        self.mi, self.index, self.spacing, self.centre, self.sign = mi, mi.UInt32(index), spacing, centre, sign
        self.cache = {}

    def __call__(self, turns):
        if turns in self.cache:
            return self.cache[turns]
        a = (self.sign * turns * self.spacing) % 1.0
        b = (self.sign * turns * self.spacing * self.centre) % 1.0
        A = int(round(a * 2.0 ** 32)) % (1 << 32)
        B = int(round(b * 2.0 ** 32)) % (1 << 32)
        mi = self.mi
        ph = self.index * mi.UInt32(A) - mi.UInt32(B)            # wraps mod 2^32
        angle = mi.Float(ph) * (-2.0 * math.pi / 2.0 ** 32)       # = -2 pi frac(T z_ref)
        self.cache[turns] = angle
        return angle


def _blend(t):
    """Half-cosine blend and its derivative with respect to t."""
    return 0.5 - 0.5 * dr.cos(math.pi * t), 0.5 * math.pi * dr.sin(math.pi * t)


class _LayerBase:
    """Shared frame of a layer of parallel yarns crossing another set of parallel yarns."""

    def __init__(self, ff, warp_like: bool, types: list[int], z_offset: float):
        self.mi = ff.mi
        self.desc = desc = ff.desc
        self.warp_like = warp_like
        self.n_ends, self.n_picks = desc.warp.count, desc.weft.count
        if warp_like:
            self.n_a, self.s_a = desc.warp.count, desc.warp.spacing      # this layer's yarns (across)
            self.n_c, self.s_c = desc.weft.count, desc.weft.spacing      # crossings (along)
        else:
            self.n_a, self.s_a = desc.weft.count, desc.weft.spacing
            self.n_c, self.s_c = desc.warp.count, desc.warp.spacing
        self.c_a, self.c_c = 0.5 * (self.n_a - 1), 0.5 * (self.n_c - 1)
        self.half_len = 0.5 * self.n_c * self.s_c
        self.z_sign = -1.0 if warp_like else 1.0      # circular-frame z along the yarn: warp -y, weft +x
        self.z_offset = z_offset
        # one field per geometry class
        self.type_ids = sorted(set(types))
        keys = []
        for t in self.type_ids:
            k = geometry_key(desc.yarn_types[t])
            if k not in keys:
                keys.append(k)
        self.class_of = {t: keys.index(geometry_key(desc.yarn_types[t])) for t in self.type_ids}
        self.fields = [YarnField(desc.yarn_types[next(t for t in self.type_ids if self.class_of[t] == c)])
                       for c in range(len(keys))]
        self.max_half_width = max(f.yarn.half_width for f in self.fields)
        self.max_half_height = max(f.yarn.half_height for f in self.fields)

    _direction = None

    def _coords(self, p):
        return (p.x, p.y) if self.warp_like else (p.y, p.x)

    def _bracket(self, x, n, s, c, k=None):
        """The two yarns / crossings around coordinate x and their positions, in x's frame: x is
        measured from the fabric centre (``k`` None; yarn m then lies at ``(m - c) s``) or from the
        centre of yarn ``k`` (an integer-valued Float: cell-local coordinates, so that every offset
        formed here is small and the yarn's integer index carries the position)."""
        if k is None:
            f, ref = dr.floor(x / s + c), c
        else:
            f, ref = k + dr.floor(x / s), k
        i0 = dr.clip(f, 0.0, n - 1)
        i1 = dr.clip(f + 1.0, 0.0, n - 1)
        return i0, i1, (i0 - ref) * s, (i1 - ref) * s

    def _end_cut(self, l, k):
        """``|l| - half_len`` for l along this layer's yarns (in l's frame, see :meth:`_bracket`),
        taken from the nearer end of the yarns in cell-local coordinates, so that it keeps the
        resolution of l there."""
        if k is None:
            return dr.abs(l) - self.half_len
        extra = self.half_len - 0.5 * self.n_c * self.s_c
        # l + (k - c) s is the centred coordinate; c + n/2 = n - 1/2 and c - n/2 = -1/2
        towards_last = l + (k - (self.n_c - 0.5)) * self.s_c
        towards_first = -l - (k + 0.5) * self.s_c
        return dr.maximum(towards_last, towards_first) - extra

    def _cell_coords(self, cell):
        """(across, along) integer indices of the cell anchor as Floats (None: absolute coordinates)."""
        if cell is None:
            return None, None
        mi = self.mi
        end, pick = mi.Float(cell.x), mi.Float(cell.y)
        return (end, pick) if self.warp_like else (pick, end)

    def _across(self, a, k=None):
        j0, j1, x0, x1 = self._bracket(a, self.n_a, self.s_a, self.c_a, k)
        left = dr.select(j0 > 0, a - (x0 - self.s_a), BIG)
        right = dr.select(j1 < self.n_a - 1, (x1 + self.s_a) - a, BIG)
        return j0, j1, x0, x1, dr.minimum(left, right) - self.max_half_width

    def _along_ray(self, d, axis):
        """A distance to a set bounded by planes normal to the layer's across (0) or along (1)
        axis, as a free length along the ray (the direction's component on that axis)."""
        if self._direction is None:
            return d
        return d / dr.maximum(dr.abs(self._direction[axis]), MIN_DIRECTION)

    def _slope_lipschitz(self, slope, scale=1.0):
        """Largest Lipschitz factor over this layer's classes for a centre-line slope bound and a
        section height scale 1/scale (compression)."""
        sl = op.shear_lipschitz(slope)
        return max(f.lipschitz * max(1.0, f.yarn.radius_width / f.yarn.radius_height / scale) * sl
                   for f in self.fields)

    def _yarn(self, f, v, w, zloc, ref, dh, sfac, ds, slope_l, box_l, cut, want_surface):
        """One candidate yarn of geometry class ``f``: v across, w above the centre line, zloc along
        (circular-frame sign), dh / ds the centre-line slope and section-scale slope along the fabric
        axis of the yarn, sfac the section scale (1 - compression), cut the end-cut distance."""
        yarn = f.yarn
        k = yarn.radius_width / yarn.radius_height
        hh = yarn.half_height
        sf = 1.0 if sfac is None else sfac
        box = dr.maximum(dr.abs(v) - yarn.half_width, (dr.abs(w) - hh * sf) / box_l)
        margin = BOUND_MARGIN * yarn.half_width
        lip = max(1.0, k / self._min_scale) * slope_l      # the yarn field divides its own factors
        cy = w * k if sfac is None else w * (k / sfac)
        if not want_surface and self._direction is not None and self.curvature is not None:
            # free length along the ray: the direction stretched by the shear, the section scale
            # and the twists (:meth:`YarnField.distance_along`)
            da, dl, dz = (dr.abs(c) for c in self._direction)
            curvature, max_slope = self.curvature, self.max_slope

            def stretch(d, tau, da, dl, dz, dh):
                slope = dr.minimum(dr.abs(dh) + curvature * dr.abs(d), max_slope)
                m = dr.sqrt(dr.square(da) + dr.square(k * (dz + slope * dl)))
                return dr.sqrt(dr.square(m + tau * dl) + dr.square(dl))
            detail = f.distance_along(v, cy, zloc, ref, stretch, (da, dl, dz, dh + 0.0 * v))
            # the box as two slabs, each a free length along the ray (the yarn lies in both)
            box_along = dr.maximum((dr.abs(v) - yarn.half_width) / dr.maximum(da, MIN_DIRECTION),
                                   (dr.abs(w) - hh) / dr.maximum(dz + max_slope * dl, MIN_DIRECTION))
            return dr.maximum(dr.maximum(box_along, detail), cut / dr.maximum(dl, MIN_DIRECTION))
        if not want_surface:
            dy = f.distance(v, cy, zloc, ref)
            if self.curvature is not None and self.max_slope > 0.0:
                # the shear's factor along the segment to the nearest surface (shorter than |dy|)
                lip = max(1.0, k / self._min_scale) * \
                    op.shear_lipschitz_local(dh, self.curvature, dy, self.max_slope)
            detail = dy / lip
            return dr.maximum(dr.select(box > margin, box, detail), cut)
        d, comp, (tx, ty, tz) = f.surface(v, cy, zloc, ref)
        # for choosing the yarn at a hit: far from it, its box distance *not* divided by the layer's
        # slope factor (bounds of different layers are scaled differently; a coarse hit far above
        # the cloth must still name the yarn on top); near it, the detailed bound (~ the distance)
        box_raw = dr.maximum(dr.abs(v) - yarn.half_width, dr.abs(w) - hh * sf)
        d = dr.maximum(dr.select(box > margin, box_raw, d / lip), cut)
        dl = self.z_sign * tz                                   # along the fabric axis of the yarn
        dz = ty * (sf / k) + dh * dl
        if sfac is not None:
            dz = dz + (w / sfac) * ds * dl
        if self.warp_like:
            tangent = (tx, dl, dz)
        else:
            tangent = (dl, tx, dz)
        return d, comp, tangent


class _GroundLayer(_LayerBase):
    """Distance field of the warp or the weft layer (all yarns of one direction)."""

    def __init__(self, ff, is_warp: bool):
        desc = ff.desc
        layer = desc.warp if is_warp else desc.weft
        super().__init__(ff, is_warp, list(layer.yarns), layer.z_offset)
        self.is_warp = is_warp
        self.layer = layer
        self.ff = ff
        if is_warp and desc.own_pick_position:
            self.half_len += 0.5 * self.s_c        # the ends also carry the last row's supplementary picks
        lv = desc.levels()
        pat = desc.pattern
        self.face_ties = is_warp and pat is not None and pat.face_ties
        self.back_ties = is_warp and pat is not None and pat.back_ties
        self.ground = ff.ground                      # _Grid or None
        self.has_bg = pat is not None and pat.has_background
        if is_warp:
            self.h_over, self.h_under = lv.warp_over, lv.warp_under
            self.h_tie_face, self.h_tie_back = lv.warp_tie_face, lv.warp_tie_back
            heights = desc.warp_heights()
        else:
            self.h_over, self.h_under = lv.weft_over, lv.weft_under
            heights = [lv.weft_over, lv.weft_under]
        self.varies = (max(heights) - min(heights)) > 0.0 or self.ground is not None
        self.constant_height = heights[0]
        self.compression = layer.compression
        self._min_scale = 1.0 - self.compression
        self.seq = np.asarray(layer.yarns, np.int32)
        # centre-line slope bound: the half cosine between the extreme crossing heights
        dh_max = max(heights) - min(heights)
        slope = 0.5 * math.pi * dh_max / self.s_c
        # |h''| of the half cosine; without compression the shear's factor is taken locally
        self.curvature = 0.5 * math.pi ** 2 * dh_max / self.s_c ** 2 if self.compression == 0.0 else None
        self.max_slope = slope
        c = self.compression
        if c > 0.0:
            hh = self.max_half_height
            s_slope = c * math.pi / self.s_c                 # |d(section scale)/d along|
            box_slope = slope + 2.0 * hh * s_slope           # shift of the centre line + shrinking top
            self.box_l = op.shear_lipschitz(box_slope)
            w_max = hh + BOUND_MARGIN * self.max_half_width * self.box_l
            slope = slope + hh * s_slope + w_max * s_slope / (1.0 - c)
        else:
            self.box_l = op.shear_lipschitz(slope)
        self.slope_l = op.shear_lipschitz(slope)
        self.lipschitz = self._slope_lipschitz(slope, 1.0 - c)

    # ---- crossings ------------------------------------------------------------------------
    def _over(self, j, i):
        """Is this layer's yarn j over the crossing yarn i? Returns (over Bool, tie code or None)."""
        mi = self.mi
        ff = self.ff
        pick, end = (i, j) if self.is_warp else (j, i)
        ii, jj = mi.UInt32(pick), mi.UInt32(end)
        p, e = ff.weave_shape
        if p * e == 1:
            w = mi.Bool(bool(self.desc.weave[0, 0]))
        else:
            w = dr.gather(mi.UInt32, ff.weave_tex, (ii % p) * e + (jj % e)) > 0
        tie = None
        if self.ground is not None:
            g = self.ground(ii, jj)
            if self.has_bg:
                if ff.figure_tex is None:
                    wf = ~w
                else:
                    fp, fe = ff.figure_shape
                    wf = dr.gather(mi.UInt32, ff.figure_tex, (ii % fp) * fe + (jj % fe)) > 0
                w = dr.select((g & 1) > 0, w, wf)
            if self.desc.pattern.face_ties or self.desc.pattern.back_ties:
                tie = g >> 1
                if self.desc.pattern.face_ties:
                    w = w | (tie == TIE_FACE)
                if self.desc.pattern.back_ties:
                    w = w & (tie != TIE_BACK)
        over = w if self.is_warp else ~w
        return over, tie

    def _height_of(self, over, tie):
        mi = self.mi
        h = dr.select(over, mi.Float(self.h_over), mi.Float(self.h_under))
        if self.face_ties:
            h = dr.select(tie == TIE_FACE, self.h_tie_face, h)
        if self.back_ties:
            h = dr.select(tie == TIE_BACK, self.h_tie_back, h)
        return h

    def _type_of(self, j):
        if len(self.seq) == 1:
            return None
        mi = self.mi
        return dr.gather(mi.Int32, self.ff.seq_tex(self.seq), mi.UInt32(j) % len(self.seq))

    # ---- centre line ----------------------------------------------------------------------
    def _flattening(self, t):
        """Flattening weight cos^2(pi t) of a pressed crossing at t = 0 (and its slope along the
        yarn), and whether crossing i0 (t < 1/2) or i1 is the nearer."""
        g0 = 0.5 + 0.5 * dr.cos(2.0 * math.pi * t)
        dg0 = -math.pi * dr.sin(2.0 * math.pi * t) / self.s_c
        return g0, dg0, t < 0.5

    def _centre_line(self, j, i0, i1, blend, dblend, g0=None, dg0=None, near0=None):
        """Centre line of yarn ``j`` between crossings i0 and i1 (``blend`` the half-cosine weight
        along the cell): (height h, slope dh, section scale sfac, its slope ds, contact side sigma,
        flattening g and its slope dg); the last five are None without compression. A yarn type's
        centre line is then ``h - sigma * c * g * half_height`` (the free side moves)."""
        mi = self.mi
        c = self.compression
        sigma = g = dg = None
        if self.varies or c > 0.0:
            o0, t0 = self._over(j, i0)
            o1, t1 = self._over(j, i1)
        if self.varies:
            h0, h1 = self._height_of(o0, t0), self._height_of(o1, t1)
            h = h0 + (h1 - h0) * blend
            dh = (h1 - h0) * dblend / self.s_c
        else:
            h, dh = mi.Float(self.constant_height), mi.Float(0.0)
        sfac = ds = None
        if c > 0.0:
            # pressed: the yarn changes side at this crossing (neighbours clamped to the fabric, the
            # same for both cells around a crossing, so the flattening is continuous)
            last = self.n_c - 1.0
            pressed0 = (o0 != self._over(j, dr.maximum(i0 - 1.0, 0.0))[0]) | \
                (o0 != self._over(j, dr.minimum(i0 + 1.0, last))[0])
            pressed1 = (o1 != self._over(j, dr.maximum(i1 - 1.0, 0.0))[0]) | \
                (o1 != self._over(j, dr.minimum(i1 + 1.0, last))[0])
            pressed = dr.select(near0, pressed0, pressed1)
            sigma = dr.select(dr.select(near0, o0, o1), 1.0, -1.0)
            g = dr.select(pressed, g0, 0.0)
            dg = dr.select(pressed, dg0, 0.0)
            sfac = 1.0 - c * g
            ds = -c * dg
        return h, dh, sfac, ds, sigma, g, dg

    # ---- field ----------------------------------------------------------------------------
    @staticmethod
    def _blend_along(t):
        return _blend(t)

    def evaluate(self, p, want_surface=False, direction=None, cell=None):
        """The layer's field at ``p``: fabric-frame coordinates, or with ``cell`` (see
        :meth:`FabricField.distance`) coordinates relative to that crossing."""
        mi = self.mi
        a, l = self._coords(p)
        ka, kc = self._cell_coords(cell)
        self._direction = None if direction is None else self._coords(direction) + (direction.z,)
        z = p.z - self.z_offset if self.z_offset != 0.0 else p.z
        j0, j1, x0, x1, best = self._across(a, ka)
        best = self._along_ray(best, 0)
        i0, i1, y0, _ = self._bracket(l, self.n_c, self.s_c, self.c_c, kc)
        t = dr.clip((l - y0) / self.s_c, 0.0, 1.0)
        zloc = self.z_sign * (l - y0)
        ref = _PhaseRef(mi, i0, self.s_c, self.c_c, self.z_sign)
        cut = self._end_cut(l, kc)
        blend, dblend = self._blend_along(t)
        c = self.compression
        g0 = dg0 = near0 = None
        if c > 0.0:
            g0, dg0, near0 = self._flattening(t)
        cand = mi.Float(BIG)
        comp = mi.UInt32(COMPONENT_NONE)
        index = mi.Float(-1.0)
        tangent = (mi.Float(0.0), mi.Float(0.0), mi.Float(0.0))
        type_id = mi.Int32(-1)
        for j, xj in ((j0, x0), (j1, x1)):
            v = a - xj
            h, dh, sfac, ds, sigma, g, dg = self._centre_line(j, i0, i1, blend, dblend, g0, dg0, near0)
            t_of_j = self._type_of(j)
            cls_of_j = None
            if len(self.fields) > 1:
                cls_tab = self.ff.seq_tex(np.array([self.class_of[int(t)] for t in self.seq], np.int32))
                cls_of_j = dr.gather(mi.Int32, cls_tab, mi.UInt32(j) % len(self.seq))
            for ci, f in enumerate(self.fields):
                hc, dhc = h, dh
                if c > 0.0:
                    # the free side moves towards the contact side: the centre line shifts by (1 - s) hh
                    hh = f.yarn.half_height
                    hc = h - sigma * (c * g) * hh
                    dhc = dh - sigma * (c * dg) * hh
                w = z - hc
                r = self._yarn(f, v, w, zloc, ref, dhc, sfac, ds, self.slope_l, self.box_l, cut, want_surface)
                d = r[0] if want_surface else r
                if cls_of_j is not None:
                    d = dr.select(cls_of_j == ci, d, BIG)
                if not want_surface:
                    best = dr.minimum(best, d)
                    continue
                # attributes of the nearest *evaluated* yarn (not gated by the rest bound, so that a
                # coarse hit far from every surface -- a big footprint -- still names a sensible yarn)
                closer = d < cand
                cand = dr.select(closer, d, cand)
                _, cc, tan = r
                t_here = t_of_j if t_of_j is not None else mi.Int32(self.type_ids[0])
                comp = dr.select(closer, mi.UInt32(cc), comp)
                index = dr.select(closer, j, index)
                type_id = dr.select(closer, t_here, type_id)
                tangent = tuple(dr.select(closer, b, a_) for a_, b in zip(tangent, tan))
        if not want_surface:
            return best
        return cand, comp, mi.UInt32(index) + self.index_offset, type_id, tangent

    @property
    def index_offset(self) -> int:
        return 0 if self.is_warp else self.n_ends


class _ZoneLayer(_LayerBase):
    """One supplementary-weft slot: weft-like yarns present where the slot's grid says, with their
    own yarn type per zone, cut flat half-way between crossings at the ends of each run."""

    def __init__(self, ff, slot: int):
        desc = ff.desc
        pat = desc.pattern
        super().__init__(ff, False, [z.type_id for z in pat.zones], pat.z_offset)
        self.ff = ff
        self.slot = slot
        self.grid = _Grid(self.mi, pat.slots[slot], pat.tile)
        self.label_bits = pat.label_bits
        self.states = sorted(pat.slot_states[slot])
        self.heights = {s: desc.zone_height(slot, s) for s in self.states}
        hs = list(self.heights.values()) or [0.0]
        self.own_pick = desc.own_pick_position
        if self.own_pick:
            lv = desc.levels()
            hs = [lv.zone_face, lv.zone_back[-1]]
            # each slot on its own pick: the slots' picks share the gap to the next ground pick evenly
            self.pick_shift = (slot + 1) * self.s_a / (len(pat.slots) + 1)
            self.end_blend = 0.5 - 0.5 * math.cos(math.pi * self.pick_shift / self.s_a)   # the ends' path there
            self.warp_paths = ff.warp_paths
            self.all_grids = [self.grid if s == slot else _Grid(self.mi, g, pat.tile)
                              for s, g in enumerate(pat.slots)]
            self.clearance = lv.zone_clearance
            self.hz2 = 2.0 * lv.zone_half_height
            # a supplementary weft passes from one side of the ends to the other in the gap between
            # them: flat over the middle TRANSITION_FLAT of each end's half-width, then a half cosine
            self.flat = min(0.4, TRANSITION_FLAT * lv.warp_half_width / self.s_c)
        else:
            self.flat = 0.0
        s_eff = self.s_c * (1.0 - 2.0 * self.flat)       # length over which the height changes
        slope = 0.5 * math.pi * (max(hs) - min(hs)) / s_eff
        self.curvature = 0.5 * math.pi ** 2 * (max(hs) - min(hs)) / s_eff ** 2
        self.max_slope = slope
        # own picks: the weft layer's compression, where a supplementary weft changes side of the ends
        # (the same flattening as the ground's, see _GroundLayer)
        c = self.compression = desc.weft.compression if self.own_pick else 0.0
        self._min_scale = 1.0 - c
        if c > 0.0:
            hh = self.max_half_height
            s_slope = c * math.pi / self.s_c
            self.box_l = op.shear_lipschitz(slope + 2.0 * hh * s_slope)
            w_max = hh + BOUND_MARGIN * self.max_half_width * self.box_l
            slope = slope + hh * s_slope + w_max * s_slope / (1.0 - c)
            self.slope_l = op.shear_lipschitz(slope)
            self.curvature = None
        else:
            self.slope_l = self.box_l = op.shear_lipschitz(slope)
        self.lipschitz = self._slope_lipschitz(slope, 1.0 - c)
        mi = self.mi
        self.zone_type = mi.Int32([0] + [z.type_id for z in pat.zones])
        self.zone_class = mi.Int32([0] + [self.class_of[z.type_id] for z in pat.zones])

    def _height(self, state):
        mi = self.mi
        h = mi.Float(self.heights[self.states[0]]) if self.states else mi.Float(0.0)
        for s in self.states[1:]:
            h = dr.select(state == s, self.heights[s], h)
        return h

    def _placed(self, i, j, code):
        """Own pick position: centre-line height at crossing (row i, end j), against the end as it
        lies between ground picks i and i + 1 at this slot's pick. Above the end (face, back tie) or below it
        (back, face tie), stacked with the other slots' wefts there: below, a face-tied weft nearest
        the end, then back wefts in slot order; above, back-tied wefts in slot order, then the face
        weft."""
        mi = self.mi
        warp = self.warp_paths
        o0, t0 = warp._over(j, i)
        o1, t1 = warp._over(j, dr.minimum(i + 1.0, self.n_a - 1.0))
        h0 = warp._height_of(o0, t0)
        h_end = h0 + (warp._height_of(o1, t1) - h0) * self.end_blend
        lmask = (1 << self.label_bits) - 1
        state = code >> self.label_bits
        rank = mi.Float(0.0)
        for s, grid in enumerate(self.all_grids):
            if s == self.slot:
                continue
            c = grid(i, j)
            st = c >> self.label_bits
            there = (c & lmask) != 0
            tie_back, tie_face, back = there & (st == STATE_TIE_BACK), there & (st == STATE_TIE_FACE), \
                there & (st == STATE_BACK)
            below_me = s < self.slot
            rank += dr.select((state == STATE_FACE) & tie_back, 1.0, 0.0)
            rank += dr.select((state == STATE_TIE_BACK) & tie_back & below_me, 1.0, 0.0)
            rank += dr.select((state == STATE_BACK) & (tie_face | (back & below_me)), 1.0, 0.0)
        above = (state == STATE_FACE) | (state == STATE_TIE_BACK)
        offset = self.clearance + rank * self.hz2
        return h_end + dr.select(above, offset, -offset)

    def _above(self, code):
        state = code >> self.label_bits
        return (state == STATE_FACE) | (state == STATE_TIE_BACK)

    def _pressing(self, i, j0, j1, c0, c1, t):
        """Compression at the nearer crossing (own picks): (g, dg/dl, sigma) as in _GroundLayer --
        pressed where the same weft is on the other side of the ends at a neighbouring crossing."""
        lmask = (1 << self.label_bits) - 1
        cm = self.grid(i, dr.maximum(j0 - 1.0, 0.0))
        cp = self.grid(i, dr.minimum(j1 + 1.0, self.n_c - 1.0))
        k0, k1, km, kp = (c & lmask for c in (c0, c1, cm, cp))
        a0, a1, am, ap = (self._above(c) for c in (c0, c1, cm, cp))
        pressed0 = ((k0 == km) & (a0 != am)) | ((k0 == k1) & (a0 != a1))
        pressed1 = ((k1 == k0) & (a1 != a0)) | ((k1 == kp) & (a1 != ap))
        near0 = t < 0.5
        pressed = dr.select(near0, pressed0, pressed1)
        sigma = dr.select(dr.select(near0, a0, a1), 1.0, -1.0)
        g = dr.select(pressed, 0.5 + 0.5 * dr.cos(2.0 * math.pi * t), 0.0)             # cos^2(pi t)
        dg = dr.select(pressed, -math.pi * dr.sin(2.0 * math.pi * t) / self.s_c, 0.0)
        return g, dg, sigma

    def evaluate(self, p, want_surface=False, direction=None, cell=None):
        """The slot's field at ``p`` (fabric frame, or relative to crossing ``cell``)."""
        mi = self.mi
        a, l = self._coords(p)                              # a = y (picks), l = x (ends)
        ka, kc = self._cell_coords(cell)
        self._direction = None if direction is None else self._coords(direction) + (direction.z,)
        if self.own_pick:
            a = a - self.pick_shift
        z = p.z - self.z_offset if self.z_offset != 0.0 else p.z
        i0, i1, y0, y1, best = self._across(a, ka)
        best = self._along_ray(best, 0)
        j0, j1, x0, x1 = self._bracket(l, self.n_c, self.s_c, self.c_c, kc)
        half = 0.5 * self.s_c
        # runs not covering j0 or j1 end at least half a spacing away (flat cut planes)
        left = dr.select(j0 > 0, l - (x0 - half), BIG)
        right = dr.select(j1 < self.n_c - 1, (x1 + half) - l, BIG)
        best = dr.minimum(best, self._along_ray(dr.minimum(left, right), 1))
        t = dr.clip((l - x0) / self.s_c, 0.0, 1.0)
        if self.flat > 0.0:
            squeeze = 1.0 / (1.0 - 2.0 * self.flat)
            blend, dblend = _blend(dr.clip((t - self.flat) * squeeze, 0.0, 1.0))
            dblend = dblend * squeeze
        else:
            blend, dblend = _blend(t)
        zloc = l - x0
        ref = _PhaseRef(mi, j0, self.s_c, self.c_c, 1.0)
        end_cut = self._end_cut(l, kc)
        lmask = (1 << self.label_bits) - 1
        cand = mi.Float(BIG)
        comp = mi.UInt32(COMPONENT_NONE)
        index = mi.Float(-1.0)
        tangent = (mi.Float(0.0), mi.Float(0.0), mi.Float(0.0))
        type_id = mi.Int32(-1)
        for i, yi in ((i0, y0), (i1, y1)):
            v = a - yi
            c0, c1 = self.grid(i, j0), self.grid(i, j1)
            k0, k1 = c0 & lmask, c1 & lmask
            if self.own_pick:
                h0, h1 = self._placed(i, j0, c0), self._placed(i, j1, c1)
            else:
                h0 = self._height(c0 >> self.label_bits)
                h1 = self._height(c1 >> self.label_bits)
            same = k1 == k0
            # candidate A: the weft crossing j0 (and j1 if the same run); B: a different weft at j1
            hA1 = dr.select(same, h1, h0)
            cands = [(k0 != 0, k0, h0 + (hA1 - h0) * blend, (hA1 - h0) * dblend / self.s_c,
                      dr.maximum(end_cut, dr.select(same, -BIG, l - (x0 + half)))),
                     ((k1 != 0) & ~same, k1, h1, mi.Float(0.0),
                      dr.maximum(end_cut, (x1 - half) - l))]
            sfac = ds = None
            if self.compression > 0.0:
                g, dg, sigma = self._pressing(i, j0, j1, c0, c1, t)
                sfac, ds = 1.0 - self.compression * g, -self.compression * dg
            for valid, label, h, dh, cut in cands:
                cls = dr.gather(mi.Int32, self.zone_class, mi.UInt32(label)) if len(self.fields) > 1 else None
                for ci, f in enumerate(self.fields):
                    hc, dhc = h, dh
                    if sfac is not None:
                        # the free side moves towards the end: the centre line shifts by (1 - s) hh
                        hh = f.yarn.half_height
                        hc = h - sigma * (self.compression * g) * hh
                        dhc = dh - sigma * (self.compression * dg) * hh
                    w = z - hc
                    r = self._yarn(f, v, w, zloc, ref, dhc, sfac, ds, self.slope_l, self.box_l, cut, want_surface)
                    d = r[0] if want_surface else r
                    ok = valid if cls is None else valid & (cls == ci)
                    d = dr.select(ok, d, BIG)
                    if not want_surface:
                        best = dr.minimum(best, d)
                        continue
                    closer = d < cand
                    cand = dr.select(closer, d, cand)
                    _, cc, tan = r
                    comp = dr.select(closer, mi.UInt32(cc), comp)
                    index = dr.select(closer, mi.Float(label) * self.n_picks + i, index)
                    type_id = dr.select(closer, dr.gather(mi.Int32, self.zone_type, mi.UInt32(label)), type_id)
                    tangent = tuple(dr.select(closer, b, a_) for a_, b in zip(tangent, tan))
        if not want_surface:
            return best
        return cand, comp, mi.UInt32(index) + self.n_ends, type_id, tangent


class _BindingLayer(_LayerBase):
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
    supplementary wefts are never flattened by compression, so only their centre lines enter."""

    kind = "binding warp"

    def __init__(self, ff):
        desc = ff.desc
        bw = desc.binding
        pat = desc.pattern
        super().__init__(ff, True, list(bw.yarns), bw.z_offset)
        self.ff = ff
        self.S = S = len(pat.slots)
        self.ratio, self.offset = bw.ratio, bw.offset
        self.s_main = desc.warp.spacing
        self.n_a = bw.count(desc.warp.count)
        self.s_a = bw.ratio * desc.warp.spacing
        self.c_a = (0.5 * (desc.warp.count - 1) - bw.offset - 0.5) / bw.ratio
        self.n_rows = desc.weft.count
        self.n_c = desc.weft.count * (S + 1)
        self.s_c = desc.weft.spacing / (S + 1)
        self.c_c = (S + 1) * 0.5 * (desc.weft.count - 1)
        self.half_len = 0.5 * desc.weft.count * desc.weft.spacing + 0.5 * desc.weft.spacing   # as the main ends
        self.seq = np.asarray(bw.yarns, np.int32)
        self.weave_shape = bw.weave.shape
        self.weave_tex = self.mi.UInt32(np.ascontiguousarray(bw.weave, dtype=np.uint32).ravel())
        lv = desc.levels()
        self.hb, self.hz, self.hf = lv.binding_half_height, lv.zone_half_height, lv.weft_half_height
        self.neutral = desc.warp.offset
        self.weft_paths, self.zone_paths = ff.weft_paths, ff.zone_paths
        self.compression = 0.0
        self._min_scale = 1.0
        lo, hi = desc.binding_heights()
        self.flat = lv.binding_flat
        s_eff = self.s_c * (1.0 - 2.0 * self.flat)
        slope = 0.5 * math.pi * (hi - lo) / s_eff
        self.curvature = 0.5 * math.pi ** 2 * (hi - lo) / s_eff ** 2
        self.max_slope = slope
        self.slope_l = self.box_l = op.shear_lipschitz(slope)
        self.lipschitz = self._slope_lipschitz(slope, 1.0)
        self.index_offset = desc.binding_index_offset

    _type_of = _GroundLayer._type_of
    evaluate = _GroundLayer.evaluate

    # cell-local coordinates (FabricField.distance with ``cell``): the anchor is a crossing of the
    # main warp (end e, pick p); knot (S + 1) p lies on ground pick p, and the point is re-measured
    # from the binding end to the left of main end e (an offset below ratio spacings)
    def _cell_coords(self, cell):
        ka, kc = _LayerBase._cell_coords(self, cell)
        return ka, (None if kc is None else kc * float(self.S + 1))

    def _across(self, a, k=None):
        if k is None:
            return _LayerBase._across(self, a)
        bk = dr.floor((k - self.offset - 0.5) / self.ratio)
        shift = (k - (bk * self.ratio + self.offset + 0.5)) * self.s_main
        j0, j1, x0, x1, best = _LayerBase._across(self, a + shift, bk)
        return j0, j1, x0 - shift, x1 - shift, best

    def _end_cut(self, l, k):
        if k is None:
            return dr.abs(l) - self.half_len
        # l + (k - c) s is the centred coordinate; the ends lie at c +- half_len / s knots
        towards_last = l + (k - (self.c_c + self.half_len / self.s_c)) * self.s_c
        towards_first = -l - (k - (self.c_c - self.half_len / self.s_c)) * self.s_c
        return dr.maximum(towards_last, towards_first)

    def _blend_along(self, t):
        squeeze = 1.0 / (1.0 - 2.0 * self.flat)
        blend, dblend = _blend(dr.clip((t - self.flat) * squeeze, 0.0, 1.0))
        return blend, dblend * squeeze

    def _over_row(self, i, b):
        """Binding end b over the supplementary wefts of row i (the binding weave)."""
        mi = self.mi
        p, e = self.weave_shape
        if p * e == 1:
            return mi.Bool(bool(self.ff.desc.binding.weave[0, 0]))
        return dr.gather(mi.UInt32, self.weave_tex, (mi.UInt32(i) % p) * e + (mi.UInt32(b) % e)) > 0

    def _pattern_knot(self, b, jl, i, s):
        zl = self.zone_paths[s]
        lmask = (1 << zl.label_bits) - 1
        c0, c1 = zl.grid(i, jl), zl.grid(i, jl + 1.0)
        k0 = c0 & lmask
        present = (k0 != 0) & (k0 == (c1 & lmask))
        z0, z1 = zl._placed(i, jl, c0), zl._placed(i, jl + 1.0, c1)
        reach = self.hz + self.hb
        h = dr.select(self._over_row(i, b), dr.maximum(z0, z1) + reach, dr.minimum(z0, z1) - reach)
        return dr.select(present, h, self.neutral)

    def _ground_knot(self, jl, i, before, after):
        weft = self.weft_paths
        o0, t0 = weft._over(i, jl)
        o1, t1 = weft._over(i, jl + 1.0)
        h0, h1 = weft._height_of(o0, t0), weft._height_of(o1, t1)
        hi, lo = dr.maximum(h0, h1), dr.minimum(h0, h1)
        reach = self.hf + self.hb
        return dr.select(before + after >= hi + lo, hi + reach, lo - reach)

    def _centre_line(self, j, i0, i1, blend, dblend, g0=None, dg0=None, near0=None):
        """Centre line of binding end ``j`` between knots i0 and i1 = i0 + 1 (clamped at the last)."""
        S, last = self.S, self.n_rows - 1.0
        r = dr.floor(i0 / (S + 1))
        q = i0 - r * (S + 1)
        jl = j * self.ratio + self.offset
        P = [self._pattern_knot(j, jl, r, s) for s in range(S)]
        before = dr.select(r > 0.0, self._pattern_knot(j, jl, dr.maximum(r - 1.0, 0.0), S - 1), P[0])
        after = self._pattern_knot(j, jl, dr.minimum(r + 1.0, last), 0)
        g_here = self._ground_knot(jl, r, before, P[0])
        g_next = self._ground_knot(jl, dr.minimum(r + 1.0, last), P[S - 1], after)
        h0, h1 = g_here, P[0]
        for s in range(S):
            h0 = dr.select(q == s + 1, P[s], h0)
            h1 = dr.select(q == s + 1, P[s + 1] if s + 1 < S else g_next, h1)
        h1 = dr.select(i1 == i0, h0, h1)
        h = h0 + (h1 - h0) * blend
        dh = (h1 - h0) * dblend / self.s_c
        return h, dh, None, None, None, None, None


class FabricField:
    """The whole fabric's distance field (fabric frame, mm)."""

    def __init__(self, desc: FabricDescription):
        import mitsuba as mi
        self.mi = mi
        self.desc = desc
        self.weave_shape = desc.weave.shape
        self.weave_tex = mi.UInt32(np.ascontiguousarray(desc.weave, dtype=np.uint32).ravel())
        pat = desc.pattern
        self.ground = _Grid(mi, pat.ground, pat.tile) if pat is not None and pat.ground is not None else None
        self.figure_tex = None
        if pat is not None and pat.figure is not None:
            self.figure_shape = pat.figure.shape
            self.figure_tex = mi.UInt32(np.ascontiguousarray(pat.figure, dtype=np.uint32).ravel())
        self._seq_cache = {}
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

    def seq_tex(self, seq: np.ndarray):
        key = tuple(int(x) for x in seq)
        if key not in self._seq_cache:
            self._seq_cache[key] = self.mi.Int32(np.asarray(seq, np.int32))
        return self._seq_cache[key]

    @property
    def texture_bytes(self) -> int:
        """Bytes of every table the kernel gathers from (weave units, sequences, pattern grids)."""
        n = self.desc.weave.size * 4 + (self.desc.pattern.nbytes if self.desc.pattern is not None else 0)
        n += sum(len(k) * 4 for k in self._seq_cache)
        return n

    # ---- cell-local coordinates ------------------------------------------------------------
    # Far from the centre of a large fabric a float32 fabric-frame point is coarse (2.4e-4 mm at
    # 2048 mm), and every evaluation of a ray's point rounds anew. With a ``cell`` (an
    # mi.Point2i: warp end, weft pick) the field takes p relative to the centre of that crossing
    # instead: the layers find their yarns and crossings from the cell's integer indices, so all
    # offsets they form are small, and a point near the cell resolves fibre detail anywhere.

    def cell_of(self, p):
        """The crossing (warp end, weft pick) nearest to fabric-frame point ``p``, clamped to the
        fabric: an anchor for cell-local coordinates (mi.Point2i)."""
        mi = self.mi
        w, f = self.desc.warp, self.desc.weft
        j = dr.clip(dr.round(p.x / w.spacing + 0.5 * (w.count - 1)), 0.0, w.count - 1)
        i = dr.clip(dr.round(p.y / f.spacing + 0.5 * (f.count - 1)), 0.0, f.count - 1)
        return mi.Point2i(mi.Int32(j), mi.Int32(i))

    def _cell_centre(self, cell):
        """Fabric-frame centre of crossing ``cell``, ``(m - c) * spacing``, as a float32 value hi and
        the rest lo (hi + lo to about twice float32 precision): the index offset m - c is a
        half-integer (exact), the spacing is split into its float32 value and the rest, and the
        product's rounding error is recovered exactly by a fused multiply-add."""
        mi = self.mi

        def centre(index, layer):
            u = mi.Float(index) - 0.5 * (layer.count - 1)
            s_hi = float(np.float32(layer.spacing))
            hi = u * s_hi
            return hi, dr.fma(u, s_hi, -hi) + u * (layer.spacing - s_hi)
        (hx, lx), (hy, ly) = centre(cell.x, self.desc.warp), centre(cell.y, self.desc.weft)
        return (hx, hy), (lx, ly)

    def to_cell(self, p, cell):
        """Fabric-frame point ``p`` relative to the centre of crossing ``cell``. The difference of
        two nearby floats is exact, so the result carries only the rounding of ``p`` itself."""
        (hx, hy), (lx, ly) = self._cell_centre(cell)
        return self.mi.Point3f((p.x - hx) - lx, (p.y - hy) - ly, p.z)

    def from_cell(self, p, cell):
        """Fabric-frame point (float32) of ``p`` given relative to crossing ``cell``."""
        (hx, hy), (lx, ly) = self._cell_centre(cell)
        return self.mi.Point3f(hx + (p.x + lx), hy + (p.y + ly), p.z)

    def cell_step(self, p, cell):
        """Re-anchor ``p`` (relative to ``cell``) at the crossing nearest to it: (new cell, p
        relative to it). The shift is a small whole number of spacings, so the result keeps the
        resolution of p."""
        mi = self.mi
        w, f = self.desc.warp, self.desc.weft
        j = dr.clip(mi.Float(cell.x) + dr.round(p.x / w.spacing), 0.0, w.count - 1)
        i = dr.clip(mi.Float(cell.y) + dr.round(p.y / f.spacing), 0.0, f.count - 1)
        dj, di = j - mi.Float(cell.x), i - mi.Float(cell.y)
        q = mi.Point3f(p.x - dj * w.spacing, p.y - di * f.spacing, p.z)
        return mi.Point2i(mi.Int32(j), mi.Int32(i)), q

    def distance(self, p, direction=None, cell=None):
        """Distance bound at ``p``; with a unit ``direction``, a bound on the free length along
        the line ``p + t direction`` (both ways; larger, for tracing) instead of the free radius.
        ``p`` is in the fabric frame, or with ``cell`` (mi.Point2i, see :meth:`cell_of`) relative
        to the centre of that crossing: the same field, resolved to the float32 precision of the
        local offset instead of the fabric-frame position."""
        d = None
        for layer in self.layers:
            dl = layer.evaluate(p, direction=direction, cell=cell)
            d = dl if d is None else dr.minimum(d, dl)
        if d is None:
            d = self.mi.Float(BIG)
        return self._clipped(p, d, cell)

    def _clipped(self, p, d, cell=None):
        """Intersection with the kept half-space of the clip plane: max(d, plane) is a lower bound of
        the distance to the intersection (exact off the cut edges), Lipschitz 1; on the cut face the
        yarn whose interior is cut is the one with the lowest d, so surface() names it."""
        if self.desc.clip is None:
            return d
        q = p if cell is None else self.from_cell(p, cell)
        return dr.maximum(d, self.desc.clip.signed(q.x, q.y, q.z))

    def surface(self, p, cell=None):
        """At a hit point: (distance to the nearest evaluated yarn -- an estimate, not a bound, far
        from it --, its component, yarn index, yarn-type index, tangent Vector3f). At a coarse hit
        (big footprint, far above the cloth) the yarn is the nearest of the candidates evaluated
        around p by their undivided box distance, i.e. the yarn on top below p. ``cell``: as for
        :meth:`distance`."""
        mi = self.mi
        best = mi.Float(BIG)
        comp, index, type_id = mi.UInt32(COMPONENT_NONE), mi.UInt32(0), mi.Int32(-1)
        tangent = mi.Vector3f(0.0)
        for layer in self.layers:
            d, c, i, t, tan = layer.evaluate(p, want_surface=True, cell=cell)
            closer = d < best
            best = dr.select(closer, d, best)
            comp = dr.select(closer, c, comp)
            index = dr.select(closer, i, index)
            type_id = dr.select(closer, t, type_id)
            tangent = dr.select(closer, mi.Vector3f(*tan), tangent)
        return self._clipped(p, best, cell), comp, index, type_id, tangent

    def gradient(self, p, h, cell=None):
        """Central-difference gradient by the tetrahedron technique (4 evaluations); ``cell``: as
        for :meth:`distance`."""
        mi = self.mi
        k = [mi.Vector3f(1, -1, -1), mi.Vector3f(-1, -1, 1), mi.Vector3f(-1, 1, -1), mi.Vector3f(1, 1, 1)]
        g = mi.Vector3f(0.0)
        for e in k:
            g += e * self.distance(p + e * h, cell=cell)
        return g
