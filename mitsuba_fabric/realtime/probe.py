"""Evaluate the generated GLSL at given points and rays (one fragment each): the port's field,
along-ray bound and traced segment side by side with the Dr.Jit ones, for tests and debugging."""
from __future__ import annotations

import numpy as np

from .fabric_code import fabric_code
from .shader import prelude, VERTEX_BODY


FIELD_MAIN = """
void main() {
  vec3 p = texelFetch(u_in0, ivec2(gl_FragCoord.xy), 0).xyz;
  float d, best, comp, index, tid, tx, ty, tz;
  f0_dist(p.x, p.y, p.z, d);
  f0_surface(p.x, p.y, p.z, best, comp, index, tid, tx, ty, tz);
  o0 = vec4(d, comp, index, tid);
  o1 = vec4(tx, ty, tz, best);
}
"""


def glsl_field_at(inst, points: np.ndarray, defects=(), ctx=None, hit_threshold=1e-3) -> dict:
    """(distance, component, yarn index, type id, tangent) of the GLSL field of fabric instance
    ``inst`` at fabric-frame ``points`` (N, 3)."""
    pts = np.asarray(points, np.float32).reshape(-1, 3)
    a, b = _run_probe(inst, FIELD_MAIN, [np.concatenate([pts, np.zeros((len(pts), 1), np.float32)], 1)], 2,
                      ctx, hit_threshold, defects)
    return {"distance": a[:, 0], "component": a[:, 1], "yarn_index": a[:, 2], "type_id": a[:, 3],
            "tangent": b[:, :3], "surface_distance": b[:, 3]}


def python_field_at(inst, points: np.ndarray) -> dict:
    """The same as :func:`glsl_field_at` from the Dr.Jit field of ``inst``."""
    import drjit as dr
    import mitsuba as mi
    ff = inst.field()
    pts = np.asarray(points, np.float32).reshape(-1, 3)
    p = mi.Point3f(pts[:, 0], pts[:, 1], pts[:, 2])
    d = ff.distance(p)
    best, comp, index, tid, tan = ff.surface(p)
    dr.eval(d, best, comp, index, tid, tan.x, tan.y, tan.z)
    return {"distance": np.array(d), "component": np.array(comp, np.float32),
            "yarn_index": np.array(index, np.float32), "type_id": np.array(tid, np.float32),
            "tangent": np.stack([np.array(tan.x), np.array(tan.y), np.array(tan.z)], -1),
            "surface_distance": np.array(best)}


def _slab(inst, o, d):
    """Box entry and exit of fabric-frame rays (numpy), t0 >= 0; t1 < t0 where a ray misses."""
    h = np.asarray(inst.box_half_extents, np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / np.where(np.abs(d) > 1e-30, d, 1e-30)
        ta, tb = (-h - o) * inv, (h - o) * inv
    t0 = np.maximum(np.minimum(ta, tb).max(axis=1), 0.0)
    t1 = np.maximum(ta, tb).min(axis=1)
    return t0.astype(np.float32), t1.astype(np.float32)


def _run_probe(inst, frag_main: str, inputs: list, n_out: int, ctx=None, hit_threshold=1e-3, defects=()):
    """Run ``frag_main`` (GLSL using ``u_in0``.., writing ``o0``..) with the fabric's code once per
    row of the (N, 4) float ``inputs``; returns ``n_out`` (N, 4) float outputs."""
    code = fabric_code(inst, "f0", hit_threshold, 512, 0.95, defects=defects)
    return run_fragment(code.source, frag_main, inputs, n_out, code.textures, ctx)


def run_fragment(source: str, frag_main: str, inputs: list, n_out: int, textures=(), ctx=None):
    """Run ``frag_main`` after ``source`` (GLSL; ``textures`` its :class:`Texture` s) once per row
    of the (N, 4) float ``inputs`` (``u_in0``..); returns ``n_out`` (N, 4) outputs (``o0``..)."""
    import moderngl
    from .renderer import create_context, upload_textures
    n = inputs[0].shape[0]
    W = min(n, 1024)
    H = -(-n // W)
    decl = "".join(f"uniform sampler2D u_in{k};\n" for k in range(len(inputs)))
    decl += "".join(f"layout(location = {k}) out vec4 o{k};\n" for k in range(n_out))
    frag = prelude("gl330") + source + decl + frag_main
    own = ctx is None
    ctx = ctx or create_context()
    made = []                       # released afterwards: a shared context outlives the probe
    try:
        prog = ctx.program(vertex_shader=prelude("gl330") + VERTEX_BODY, fragment_shader=frag)
        quad = np.array([-1, -1, 1, -1, -1, 1, -1, 1, 1, -1, 1, 1], np.float32)
        vbo = ctx.buffer(quad.tobytes())
        vao = ctx.vertex_array(prog, [(vbo, "2f", "in_pos")])
        made += [prog, vbo, vao]
        for k, a in enumerate(inputs):
            buf = np.zeros((H * W, 4), np.float32)
            buf[:n] = a
            tex = ctx.texture((W, H), 4, buf.tobytes(), dtype="f4")
            tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
            tex.use(location=k)
            prog[f"u_in{k}"].value = k
            made.append(tex)
        made += upload_textures(ctx, prog, list(textures), len(inputs))
        outs = [ctx.texture((W, H), 4, dtype="f4") for _ in range(n_out)]
        fbo = ctx.framebuffer(color_attachments=outs)
        made += outs + [fbo]
        fbo.use()
        ctx.viewport = (0, 0, W, H)
        vao.render(moderngl.TRIANGLES)
        return [np.frombuffer(fbo.read(components=4, attachment=k, dtype="f4"), np.float32).reshape(-1, 4)[:n].copy()
                for k in range(n_out)]
    finally:
        for obj in reversed(made):
            obj.release()
        if own:
            ctx.release()


TRACE_MAIN = """
void main() {
  ivec2 q = ivec2(gl_FragCoord.xy);
  vec4 a = texelFetch(u_in0, q, 0), b = texelFetch(u_in1, q, 0);
  bool hit, ex; float t, ox, oy, oz; uint st; int cx, cy;
  f0_trace(a.x, a.y, a.z, b.x, b.y, b.z, a.w, b.w, 0.0, a.w <= b.w, true, hit, t, st, ex, cx, cy, ox, oy, oz);
  float mx, my, mz, px, py, pz, comp, index, tid, tx, ty, tz, gx, gy, gz;
  f0_describe(ox + b.x * t, oy + b.y * t, oz + b.z * t, cx, cy, hit, mx, my, mz, px, py, pz, comp, index, tid,
              tx, ty, tz, gx, gy, gz);
  vec3 n = hit ? normalize(vec3(gx, gy, gz)) : vec3(0.0);
  o0 = vec4(hit ? 1.0 : 0.0, t, float(st), ex ? 1.0 : 0.0);
  o1 = vec4(px, py, pz, index);
  o2 = vec4(n, comp);
}
"""

ALONG_MAIN = """
void main() {
  ivec2 q = ivec2(gl_FragCoord.xy);
  vec4 a = texelFetch(u_in0, q, 0), b = texelFetch(u_in1, q, 0);
  float d;
  f0_along(a.x, a.y, a.z, b.x, b.y, b.z, int(a.w), int(b.w), d);
  o0 = vec4(d, 0.0, 0.0, 0.0);
}
"""


def glsl_trace_at(inst, origins, dirs, ctx=None, hit_threshold=1e-3, defects=()) -> dict:
    """The port's traced segment (``Segment.trace`` recorded as GLSL) of fabric-frame rays
    ``origins + t dirs`` (``dirs`` unit) from the box entry to its exit, and the hit described:
    hit, t, steps, exhausted, the surface point, yarn index, unit normal, component."""
    o = np.asarray(origins, np.float64).reshape(-1, 3)
    d = np.asarray(dirs, np.float64).reshape(-1, 3)
    t0, t1 = _slab(inst, o, d)
    a = np.concatenate([o.astype(np.float32), t0[:, None]], 1)
    b = np.concatenate([d.astype(np.float32), t1[:, None]], 1)
    r0, r1, r2 = _run_probe(inst, TRACE_MAIN, [a, b], 3, ctx, hit_threshold, defects)
    return {"hit": r0[:, 0] > 0.5, "t": r0[:, 1], "steps": r0[:, 2], "exhausted": r0[:, 3] > 0.5,
            "point": r1[:, :3], "yarn_index": r1[:, 3], "normal": r2[:, :3], "component": r2[:, 3]}


def python_trace_at(inst, origins, dirs, hit_threshold=1e-3, max_steps=512, relaxation=0.95) -> dict:
    """The same as :func:`glsl_trace_at` from the Dr.Jit segment of ``inst``."""
    import drjit as dr
    import mitsuba as mi
    from ..field.ops import Vec3
    from ..tracing.segment import Segment, segment_values
    ff = inst.field()
    seg = Segment(ff, segment_values(ff, inst.box_half_extents, hit_threshold, warn=False)
                  | {"max_steps": max_steps, "relaxation": relaxation})
    o = np.asarray(origins, np.float64).reshape(-1, 3)
    d = np.asarray(dirs, np.float64).reshape(-1, 3)
    t0, t1 = _slab(inst, o, d)
    O = Vec3(*(mi.Float(o[:, k].astype(np.float32)) for k in range(3)))
    D = Vec3(*(mi.Float(d[:, k].astype(np.float32)) for k in range(3)))
    run = mi.Bool(t0 <= t1)
    hit, t, steps, exhausted, cell, o_cell = seg.trace(O, D, mi.Float(t0), mi.Float(t1), mi.Float(0.0), run, True)
    stop = Vec3(o_cell.x + D.x * t, o_cell.y + D.y * t, o_cell.z + D.z * t)
    _, q, comp, index, _, _, g = seg.describe(stop, cell, mi.Bool(hit))
    n = dr.normalize(mi.Vector3f(g.x, g.y, g.z))
    dr.eval(hit, t, steps, exhausted, q.x, q.y, q.z, comp, index, n)
    h = np.array(hit, bool)
    return {"hit": h, "t": np.array(t), "steps": np.array(steps, np.float32), "exhausted": np.array(exhausted, bool),
            "point": np.stack([np.array(q.x), np.array(q.y), np.array(q.z)], -1), "yarn_index": np.array(index, np.float32),
            "normal": np.where(h[:, None], np.stack([np.array(n.x), np.array(n.y), np.array(n.z)], -1), 0.0),
            "component": np.array(comp, np.float32)}


def glsl_along_at(inst, points, dirs, cells, ctx=None, defects=()) -> np.ndarray:
    """The bound along unit ``dirs`` (what the tracer marches by) at ``points`` relative to the
    crossings ``cells`` ((N, 2) ints), from the port's field."""
    p = np.asarray(points, np.float32).reshape(-1, 3)
    c = np.asarray(cells, np.float32).reshape(-1, 2)
    a = np.concatenate([p, c[:, :1]], 1)
    b = np.concatenate([np.asarray(dirs, np.float32).reshape(-1, 3), c[:, 1:]], 1)
    return _run_probe(inst, ALONG_MAIN, [a, b], 1, ctx, defects=defects)[0][:, 0]


def python_along_at(inst, points, dirs, cells) -> np.ndarray:
    import drjit as dr
    import mitsuba as mi
    from ..field.ops import Vec3
    ff = inst.field()
    p = np.asarray(points, np.float32).reshape(-1, 3)
    d = np.asarray(dirs, np.float32).reshape(-1, 3)
    c = np.asarray(cells).reshape(-1, 2)
    bound = ff.distance(Vec3(*(mi.Float(p[:, k]) for k in range(3))), Vec3(*(mi.Float(d[:, k]) for k in range(3))),
                        (mi.Int32(c[:, 0].astype(np.int32)), mi.Int32(c[:, 1].astype(np.int32))))
    dr.eval(bound)
    return np.array(bound)
