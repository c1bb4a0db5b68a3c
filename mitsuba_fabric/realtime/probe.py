"""Evaluate the generated GLSL field at given points (one fragment per point): the port's field
side by side with the Python / Dr.Jit one, for tests and debugging."""
from __future__ import annotations

import numpy as np

from .fabric_code import fabric_code
from .shader import prelude, VERTEX_BODY


def glsl_field_at(inst, points: np.ndarray, defects=(), ctx=None, hit_threshold=1e-3) -> dict:
    """(distance, component, yarn index, type id, tangent) of the GLSL field of fabric instance
    ``inst`` at fabric-frame ``points`` (N, 3)."""
    import moderngl
    from .renderer import create_context, upload_textures
    pts = np.asarray(points, np.float32).reshape(-1, 3)
    n = pts.shape[0]
    W = min(n, 1024)
    H = -(-n // W)
    buf = np.zeros((H * W, 4), np.float32)
    buf[:n, :3] = pts
    code = fabric_code(inst, "f0", hit_threshold, 512, 0.95, defects=defects)
    frag = prelude("gl330") + code.source + """
uniform sampler2D u_pts;
layout(location = 0) out vec4 o0;
layout(location = 1) out vec4 o1;
void main() {
  vec3 p = texelFetch(u_pts, ivec2(gl_FragCoord.xy), 0).xyz;
  float d, best, comp, index, tid, tx, ty, tz;
  f0_dist(p.x, p.y, p.z, d);
  f0_surface(p.x, p.y, p.z, best, comp, index, tid, tx, ty, tz);
  o0 = vec4(d, comp, index, tid);
  o1 = vec4(tx, ty, tz, best);
}
"""
    own = ctx is None
    ctx = ctx or create_context()
    try:
        prog = ctx.program(vertex_shader=prelude("gl330") + VERTEX_BODY, fragment_shader=frag)
        quad = np.array([-1, -1, 1, -1, -1, 1, -1, 1, 1, -1, 1, 1], np.float32)
        vao = ctx.vertex_array(prog, [(ctx.buffer(quad.tobytes()), "2f", "in_pos")])
        ptex = ctx.texture((W, H), 4, buf.tobytes(), dtype="f4")
        ptex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        ptex.use(location=0)
        prog["u_pts"].value = 0
        upload_textures(ctx, prog, code.textures, 1)
        outs = [ctx.texture((W, H), 4, dtype="f4") for _ in range(2)]
        fbo = ctx.framebuffer(color_attachments=outs)
        fbo.use()
        ctx.viewport = (0, 0, W, H)
        vao.render(moderngl.TRIANGLES)
        a = np.frombuffer(fbo.read(components=4, attachment=0, dtype="f4"), np.float32).reshape(-1, 4)[:n]
        b = np.frombuffer(fbo.read(components=4, attachment=1, dtype="f4"), np.float32).reshape(-1, 4)[:n]
    finally:
        if own:
            ctx.release()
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
