"""Ray queries against a Mitsuba scene in which fabrics are bounding-box proxies.

``intersect`` returns an ordinary ``mi.SurfaceInteraction3f`` for whatever the ray meets first:
a native shape, or a yarn (then ``p``, ``n``, ``sh_frame`` with ``s`` = fibre/strip tangent, ``wi``
are filled from the SDF and the BSDF comes from the yarn type). ``occluded`` is the shadow-ray
counterpart (``scene.ray_test`` would treat the proxies as opaque boxes).

Proxy traversal, per lane: when the nearest native hit is a proxy P, the ray's span inside P's box
is found by a slab test in the fabric frame; a second native query from the entry point finds the
first thing *inside* the box (another shape, or P's exit face); the fabric is sphere-traced up to
that; on a miss the ray continues just past it. Proxies of different fabrics must not overlap.
"""
from __future__ import annotations

import drjit as dr
import mitsuba as mi

from ..field import ops
from ..field.ops import Vec3
from ..model.settings import TracerSettings
from ..model.yarn_type import COMPONENT_COVER, COMPONENT_NONE
from ..variant import variant_class
from .registry import fabrics_in, shape_key
from .segment import Segment, segment_values
from .sphere_trace import slab_interval

#: ``component`` AOV code of a camera ray that met an unresolved fabric segment (see the tracer).
COMPONENT_UNRESOLVED = 3


def _opaque(value):
    return dr.opaque(mi.Float, float(value))


class FabricTarget:
    """Per-fabric values of the tracer (placement, step sizes, BSDF tables), all passed to the
    kernel as data: two fabrics of one structure, or one fabric after an edit, trace with the same
    code. ``host`` keeps the numbers."""

    def __init__(self, inst, settings: TracerSettings):
        self.inst = inst
        self.version = inst.version
        self.field = inst.field()
        self.key = dr.opaque(mi.UInt32, shape_key(inst.proxy))
        self.to_world = mi.Transform4f(inst.to_world)
        self.to_local = mi.Transform4f(inst.to_world.inverse())
        dr.make_opaque(self.to_world, self.to_local)
        self.half = tuple(_opaque(h) for h in inst.box_half_extents)
        self.host = segment_values(self.field, inst.box_half_extents, settings.hit_threshold)
        self.segment = Segment(self.field, self.host | {"max_steps": settings.max_steps,
                                                        "relaxation": settings.relaxation})
        self.spawn_offset = self.segment.P.spawn_offset
        self.fibre_bsdfs = mi.BSDFPtr(inst.fibre_bsdfs)
        self.cover_bsdfs = mi.BSDFPtr([c if c is not None else inst.fibre_bsdfs[i]
                                       for i, c in enumerate(inst.cover_bsdfs)])
        self.any_cover = any(c is not None for c in inst.cover_bsdfs)


def FabricHitInfo(*args, **kwargs):
    """What ``intersect`` reports beside the surface interaction: a Dr.Jit struct (one class per
    Mitsuba variant) with fields is_yarn, bsdf, component, yarn_index, steps, distance (world
    distance from the original ray origin), offset (spawn offset) and exhausted (the ray crossed a
    fabric whose trace spent every step budget unresolved: that segment was taken as empty)."""
    return hit_info_type()(*args, **kwargs)


def hit_info_type():
    return variant_class("FabricHitInfo", _build_hit_info_type)


def _build_hit_info_type():
    class _FabricHitInfo:
        DRJIT_STRUCT = {"is_yarn": mi.Bool, "bsdf": mi.BSDFPtr, "component": mi.UInt32,
                        "yarn_index": mi.UInt32, "steps": mi.UInt32, "distance": mi.Float,
                        "offset": mi.Float, "exhausted": mi.Bool}

        def __init__(self, is_yarn=None, bsdf=None, component=None, yarn_index=None, steps=None,
                     distance=None, offset=None, exhausted=None):
            self.is_yarn = mi.Bool(False) if is_yarn is None else is_yarn
            self.bsdf = mi.BSDFPtr(None) if bsdf is None else bsdf
            self.component = mi.UInt32(0) if component is None else component
            self.yarn_index = mi.UInt32(0) if yarn_index is None else yarn_index
            self.steps = mi.UInt32(0) if steps is None else steps
            self.distance = mi.Float(0.0) if distance is None else distance
            self.offset = mi.Float(0.0) if offset is None else offset
            self.exhausted = mi.Bool(False) if exhausted is None else exhausted

        def spawn_ray(self, si, d):
            """Ray leaving interaction ``si`` along ``d``; yarn hits use their own offset."""
            ray = si.spawn_ray(d)
            side = dr.select(dr.dot(si.n, d) >= 0.0, 1.0, -1.0)
            ray.o = dr.select(self.is_yarn, si.p + si.n * (side * self.offset), ray.o)
            return ray

        def spawn_ray_to(self, si, target):
            """Shadow ray from ``si`` to ``target`` (excluded); yarn hits use their own offset."""
            ray = si.spawn_ray_to(target)
            d = target - si.p
            side = dr.select(dr.dot(si.n, d) >= 0.0, 1.0, -1.0)
            o = si.p + si.n * (side * self.offset)
            dist = dr.norm(target - o)
            ray.o = dr.select(self.is_yarn, o, ray.o)
            ray.d = dr.select(self.is_yarn, (target - o) / dist, ray.d)
            ray.maxt = dr.select(self.is_yarn, dist * (1.0 - mi.math.ShadowEpsilon), ray.maxt)
            return ray

    return _FabricHitInfo


class SceneTracer:
    def __init__(self, fabrics, settings: TracerSettings | None = None):
        settings = TracerSettings() if settings is None else settings
        self.settings = settings
        self.targets = [FabricTarget(f, settings) for f in fabrics]
        # settings are data too: a sweep over them compiles nothing
        self.footprint = settings.footprint
        self.max_steps = dr.opaque(mi.UInt32, settings.max_steps)
        self.relaxation = dr.opaque(mi.Float, settings.relaxation)
        self.max_crossings = dr.opaque(mi.UInt32, settings.max_crossings)

    @classmethod
    def for_scene(cls, scene, settings: TracerSettings | None = None) -> "SceneTracer":
        """A tracer for the fabrics of ``scene`` (registered by their proxies)."""
        return cls(fabrics_in(scene), settings)

    def uses(self, fabrics) -> bool:
        """Whether this tracer was built for exactly these fabric instances, as they are now."""
        return len(fabrics) == len(self.targets) and all(t.inst is f and t.version == f.version
                                                          for t, f in zip(self.targets, fabrics))

    # ---- one fabric, one segment -----------------------------------------------------------
    def _trace_segment(self, f, ray, t_limit, cone, active, locate=True):
        """Sphere-trace fabric f along ``ray`` up to world distance ``t_limit``.
        Returns (hit, t_world, steps, local hit point, exhausted). ``cone`` (footprint radians) needs no
        conversion: a footprint of cone * t is the same angle in local and world units."""
        o = f.to_local @ ray.o
        d = f.to_local @ ray.d
        scale = dr.norm(d)                        # local length per world length
        d = d / scale
        t0, t1 = slab_interval(o, d, f.half)
        t0 = dr.maximum(t0, 0.0)
        t1 = dr.minimum(t1, t_limit * scale)
        # march in coordinates relative to the crossing nearest to the box entry (once per ray):
        # the ray's points then round at the ulps of its reach from there, not of the fabric's
        # extent (2.4e-4 mm at 2048 mm), and the field finds its cells from the integer anchor

        # one function for every traced segment of this fabric (camera, shadow and bounce rays):
        # its code, the field's included, is compiled once however many rays a kernel traces
        def trace(ox, oy, oz, dx, dy, dz, t0, t1, cone, run, locate):
            hit, t, steps, exhausted, cell, o_cell = f.segment.trace(Vec3(ox, oy, oz), Vec3(dx, dy, dz), t0, t1,
                                                                     cone, run, locate)
            return hit, t, steps, exhausted, cell[0], cell[1], o_cell.x, o_cell.y, o_cell.z
        run = mi.Bool(active) & (t0 <= t1)
        hit, t, steps, exhausted, cx, cy, ox, oy, oz = ops.call(
            trace, o.x, o.y, o.z, d.x, d.y, d.z, t0, t1, mi.Float(cone) + 0.0 * t0, run, mi.Bool(locate) | ~run)
        cell, o = (cx, cy), mi.Point3f(ox, oy, oz)
        return hit, t / scale, steps, (cell, o, o + d * t), exhausted

    def _yarn_interaction(self, f, ray, t_world, stop, active):
        """Build the surface interaction at a yarn hit (world frame): the stop point (up to the hit
        floor, or the optional footprint band, off the surface) is projected onto the surface first,
        so that position and normal are those of the geometry and transmitted rays do not meet the
        same surface twice. ``stop``: (cell, ray origin, stop point), both points relative to the
        cell (see :meth:`_trace_segment`); the hit is re-anchored at its own crossing, so the
        normal's step is small against the fibres anywhere on the fabric."""
        cell, o_cell, p_stop = stop

        # the field's part, one function for every hit a kernel describes (Segment.describe)
        def describe(px, py, pz, cx, cy, run):
            moved, q, comp, index, type_id, tangent, g = f.segment.describe(Vec3(px, py, pz), (cx, cy), run)
            return (moved.x, moved.y, moved.z, q.x, q.y, q.z, comp, index, type_id, tangent.x, tangent.y,
                    tangent.z, g.x, g.y, g.z)
        r = ops.call(describe, p_stop.x, p_stop.y, p_stop.z, cell[0], cell[1], mi.Bool(active))
        moved, q = mi.Vector3f(*r[0:3]), mi.Point3f(*r[3:6])
        comp, yarn_index, type_id = mi.UInt32(r[6]), mi.UInt32(r[7]), mi.Int32(r[8])
        tangent, g = mi.Vector3f(*r[9:12]), mi.Vector3f(*r[12:15])
        # distance from the ray origin without forming world positions (they are coarse far out)
        # both terms as vectors: Point3f - Point3f stays a Point3f in Dr.Jit, and a transform
        # applied to a point adds the fabric's translation
        travel = mi.Vector3f(p_stop - o_cell) + moved
        n = dr.normalize(f.to_world @ mi.Normal3f(g))
        s = f.to_world @ tangent
        s = s - n * dr.dot(s, n)
        degenerate = dr.squared_norm(s) < 1e-12
        s = dr.select(degenerate, mi.coordinate_system(n)[0], dr.normalize(s))
        si = dr.zeros(mi.SurfaceInteraction3f)
        si.p = f.to_world @ q
        si.t = dr.norm(f.to_world @ travel)
        si.n = n
        si.sh_frame = mi.Frame3f(s, dr.cross(n, s), n)
        si.dp_du = s
        si.dp_dv = si.sh_frame.t
        si.wi = si.sh_frame.to_local(-ray.d)
        si.time = ray.time
        si.wavelengths = ray.wavelengths
        si.shape = mi.ShapePtr(f.inst.proxy)
        type_idx = mi.UInt32(dr.maximum(type_id, 0))
        bsdf = dr.gather(mi.BSDFPtr, f.fibre_bsdfs, type_idx, active)
        if f.any_cover:
            cover = dr.gather(mi.BSDFPtr, f.cover_bsdfs, type_idx, active)
            bsdf = dr.select(comp == COMPONENT_COVER, cover, bsdf)
        world_per_local = dr.rcp(dr.norm(f.to_local @ ray.d))
        return si, bsdf, comp, yarn_index, f.spawn_offset * world_per_local

    # ---- public queries --------------------------------------------------------------------
    def intersect(self, scene, ray, active, cone=0.0, coherent=False, yarn_surface=True):
        """First surface along ``ray`` (native shape or yarn). Returns (si, FabricHitInfo).
        ``yarn_surface`` False (on a lane): a yarn hit there only needs to be known, not
        described: ``is_yarn`` is set, and ``si`` stays the fabric proxy's (valid, no emitter),
        without locating the crossing or computing the point, normal and BSDF."""
        ray = mi.Ray3f(ray)
        active = mi.Bool(active)
        si = scene.ray_intersect(ray, mi.RayFlags.All, coherent, active)
        if len(self.targets) == 0:
            return si, FabricHitInfo(distance=si.t)
        return self._through_proxies(scene, ray, si, active, cone, mi.Bool(yarn_surface))

    @dr.syntax
    def _through_proxies(self, scene, ray, si, active, cone, yarn_surface):
        n = dr.width(active)
        travelled = mi.Float(0.0)
        crossing = mi.UInt32(0)
        cone = mi.Float(cone)
        is_yarn = mi.Bool(False)
        bsdf = dr.zeros(mi.BSDFPtr, n)
        component = mi.UInt32(COMPONENT_NONE)
        yarn_index = mi.UInt32(0)
        steps = mi.UInt32(0)
        offset = mi.Float(0.0)
        exhausted = mi.Bool(False)
        shape_key = dr.reinterpret_array(mi.UInt32, si.shape)
        in_proxy = active & si.is_valid() & self._is_proxy(shape_key)
        while in_proxy:
            # the first native thing inside the box: seen from the entry face when the ray enters
            entering = dr.dot(si.n, ray.d) < 0.0
            probe = scene.ray_intersect(si.spawn_ray(ray.d), mi.RayFlags.All, False, in_proxy & entering)
            probe.t = probe.t + si.t
            inner = dr.select(entering, probe, si)
            hit_any = mi.Bool(False)
            for f in self.targets:
                mine = in_proxy & (shape_key == f.key)
                hit, t_hit, n_steps, p_local, lost = self._trace_segment(f, ray, inner.t, cone, mine,
                                                                         locate=yarn_surface)
                steps += dr.select(mine, n_steps, 0)
                exhausted |= lost & mine
                hit &= mine
                described = hit & yarn_surface
                # a real branch: packets of rays that need no surface (the last ray of a path,
                # which only looks for emitters) skip the projection, attributes and normal
                if described:
                    si, bsdf, component, yarn_index, offset = self._yarn_interaction(
                        f, ray, t_hit, p_local, described)
                hit_any |= hit
            is_yarn |= hit_any
            miss = in_proxy & ~hit_any
            # missed: take what lies inside the box, or continue past the exit face
            inner_key = dr.reinterpret_array(mi.UInt32, inner.shape)
            exits = inner.is_valid() & (inner_key == shape_key)
            si = dr.select(miss & ~exits, inner, si)
            cont = miss & exits
            next_ray = inner.spawn_ray(ray.d)
            step_len = dr.dot(next_ray.o - ray.o, ray.d)
            travelled = dr.select(cont, travelled + step_len, travelled)
            ray = dr.select(cont, next_ray, ray)
            si_next = scene.ray_intersect(ray, mi.RayFlags.All, False, cont)
            si = dr.select(cont, si_next, si)
            crossing += 1
            shape_key = dr.reinterpret_array(mi.UInt32, si.shape)
            in_proxy = in_proxy & ~hit_any & si.is_valid() & self._is_proxy(shape_key) \
                & (crossing < self.max_crossings)
        # a lane that ran out of crossings while still on a proxy must not shade the proxy's box
        stuck = ~is_yarn & si.is_valid() & self._is_proxy(dr.reinterpret_array(mi.UInt32, si.shape))
        si = dr.select(stuck, dr.zeros(mi.SurfaceInteraction3f), si)
        return si, FabricHitInfo(is_yarn, bsdf, component, yarn_index, steps, travelled + si.t, offset,
                                 exhausted)

    def _is_proxy(self, shape_key):
        m = mi.Bool(False)
        for f in self.targets:
            m |= shape_key == f.key
        return m

    def occluded(self, scene, ray, active, with_exhausted=False):
        """Shadow ray: is anything (native shape or yarn) within ``ray.maxt``? With
        ``with_exhausted``, also returns the mask of rays that met an unresolved fabric segment
        (taken as empty, so such a ray is unoccluded there)."""
        if len(self.targets) == 0:
            blocked = scene.ray_test(ray, active)
            return (blocked, mi.Bool(False)) if with_exhausted else blocked
        blocked, exhausted = self._occluded_through_proxies(scene, mi.Ray3f(ray), mi.Bool(active))
        return (blocked, exhausted) if with_exhausted else blocked

    @dr.syntax
    def _occluded_through_proxies(self, scene, ray, active):
        blocked = mi.Bool(False)
        exhausted = mi.Bool(False)
        crossing = mi.UInt32(0)
        todo = mi.Bool(active)
        while todo:
            si = scene.ray_intersect(ray, mi.RayFlags.Minimal, False, todo)
            key = dr.reinterpret_array(mi.UInt32, si.shape)
            proxy = si.is_valid() & self._is_proxy(key)
            blocked |= todo & si.is_valid() & ~proxy
            todo &= proxy
            # sphere-trace the proxy's fabric from the ray origin up to maxt (box span via slab test)
            yarn = mi.Bool(False)
            for f in self.targets:
                mine = todo & (key == f.key)
                hit, _, _, _, lost = self._trace_segment(f, ray, ray.maxt, 0.0, mine, locate=False)
                yarn |= hit & mine
                exhausted |= lost & mine
            blocked |= yarn
            todo &= ~yarn
            # continue past this proxy: from its far face (or, entering, from the entry face: the
            # next native query then finds the exit face and the segment is traced again -- cheap)
            entering = dr.dot(si.n, ray.d) < 0.0
            exit_ray = si.spawn_ray(ray.d)
            probe = scene.ray_intersect(exit_ray, mi.RayFlags.Minimal, False, todo & entering)
            probe_key = dr.reinterpret_array(mi.UInt32, probe.shape)
            # entering: anything native inside the box before the exit blocks
            inside_block = todo & entering & probe.is_valid() & (probe_key != key) & \
                (probe.t + si.t < ray.maxt)
            blocked |= inside_block
            todo &= ~inside_block
            far = dr.select(entering, probe, si)
            nxt = far.spawn_ray(ray.d)
            used = dr.dot(nxt.o - ray.o, ray.d)
            new_maxt = ray.maxt - used
            todo &= far.is_valid() & (new_maxt > 0.0)
            ray.o = dr.select(todo, nxt.o, ray.o)
            ray.maxt = dr.select(todo, new_maxt, ray.maxt)
            crossing += 1
            todo &= crossing < self.max_crossings
        return blocked, exhausted
