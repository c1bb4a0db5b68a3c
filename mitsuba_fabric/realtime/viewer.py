"""``mitsuba-fabric viewer SCENE.xml -o DIR``: a self-contained WebGL2 page of the real-time port.

DIR gets ``index.html`` (page + script), ``shader.frag`` / ``shader.vert`` (the generated GLSL with
the WebGL2 prelude) and ``data.js`` (camera, fabric bounds and the pattern textures as base64
uint32 words). No server is needed: open ``DIR/index.html`` (every file is loaded by ``<script>``
tags, not fetched). Controls: drag = orbit about the target, shift-drag or right-drag = pan, wheel
= zoom (exponential, from fibres to the whole fabric), checkboxes hide warp / weft / zones,
the slider explodes the layers along z; the readout shows the frame time (ms, mean of the last
30 frames). ``?scene_camera=1`` keeps the scene's own camera and renders one frame (used by the
browser test); ``?size=WxH`` sets the canvas size."""
from __future__ import annotations

import base64
import json
import os
import sys

import numpy as np

from ..jobs.arguments import resolution
from .shader import ShaderSource

PAGE = r"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>mitsuba-fabric viewer: __TITLE__</title>
<style>
 body { margin: 0; background: #222; color: #ddd; font: 13px sans-serif; }
 #ui { padding: 6px 8px; }
 canvas { display: block; }
</style></head>
<body>
<canvas id="c"></canvas>
<div id="ui">
 <label><input type="checkbox" id="warp" checked> warp</label>
 <label><input type="checkbox" id="weft" checked> weft</label>
 <label><input type="checkbox" id="zones" checked> zones</label>
 <label>explode <input type="range" id="explode" min="0" max="100" value="0"></label>
 <span id="ms">-- ms</span>
</div>
<script src="data.js"></script>
<script id="vs" type="x-shader/x-vertex">__VERT__</script>
<script id="fs" type="x-shader/x-fragment">__FRAG__</script>
<script>
"use strict";
const D = window.FABRIC_DATA;
const params = new URLSearchParams(location.search);
const fixedCamera = params.get("scene_camera") === "1";
const canvas = document.getElementById("c");
const size = (params.get("size") || "").split("x").map(Number);
canvas.width = fixedCamera ? D.width : (size[0] || Math.min(window.innerWidth, 1280));
canvas.height = fixedCamera ? D.height : (size[1] || Math.round(canvas.width * D.height / D.width));
window.framesDrawn = 0;
const gl = canvas.getContext("webgl2", {preserveDrawingBuffer: true, antialias: false});
window.viewerStatus = "starting";
if (!gl) { window.viewerStatus = "error: no WebGL2"; throw new Error("no WebGL2"); }
function compile(type, src) {
  const s = gl.createShader(type); gl.shaderSource(s, src); gl.compileShader(s);
  if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) { window.viewerStatus = "error: " + gl.getShaderInfoLog(s); throw new Error(gl.getShaderInfoLog(s)); }
  return s;
}
const prog = gl.createProgram();
gl.attachShader(prog, compile(gl.VERTEX_SHADER, document.getElementById("vs").textContent.trim()));
gl.attachShader(prog, compile(gl.FRAGMENT_SHADER, document.getElementById("fs").textContent.trim()));
gl.bindAttribLocation(prog, 0, "in_pos");
gl.linkProgram(prog);
if (!gl.getProgramParameter(prog, gl.LINK_STATUS)) { window.viewerStatus = "error: " + gl.getProgramInfoLog(prog); throw new Error("link"); }
gl.useProgram(prog);
const vbo = gl.createBuffer();
gl.bindBuffer(gl.ARRAY_BUFFER, vbo);
gl.bufferData(gl.ARRAY_BUFFER, new Float32Array([-1,-1, 1,-1, -1,1, -1,1, 1,-1, 1,1]), gl.STATIC_DRAW);
gl.enableVertexAttribArray(0);
gl.vertexAttribPointer(0, 2, gl.FLOAT, false, 0, 0);
// textures: the generated code's tables (float, uint, int texels); the parameter textures stay
// editable (a control writes its slots and uploads the row again: no shader is compiled)
const FORMATS = {float: [gl.R32F, gl.RED, gl.FLOAT, Float32Array], uint: [gl.R32UI, gl.RED_INTEGER, gl.UNSIGNED_INT, Uint32Array],
                 int: [gl.R32I, gl.RED_INTEGER, gl.INT, Int32Array]};
const TEX = {};
D.textures.forEach((t, unit) => {
  const bin = atob(t.data); const bytes = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
  const [ifmt, fmt, type, Arr] = FORMATS[t.kind];
  const tex = gl.createTexture();
  gl.activeTexture(gl.TEXTURE0 + unit);
  gl.bindTexture(gl.TEXTURE_2D, tex);
  gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
  gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
  gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
  const values = new Arr(bytes.buffer);
  gl.texImage2D(gl.TEXTURE_2D, 0, ifmt, t.width, t.rows, 0, fmt, type, values);
  const loc = gl.getUniformLocation(prog, t.name);
  if (loc) gl.uniform1i(loc, unit);
  TEX[t.name] = {tex, unit, values, t, fmt, type};
});
function setParams(fabric, name, value) {
  // every slot of parameter `name` of fabric `fabric` (float parameter texture)
  const slots = D.fabrics[fabric].slots[name] || [];
  if (!slots.length) return;
  const e = TEX["u_" + D.fabrics[fabric].prefix + "_params"];
  slots.forEach(i => { e.values[i] = value; });
  gl.activeTexture(gl.TEXTURE0 + e.unit);
  gl.bindTexture(gl.TEXTURE_2D, e.tex);
  gl.texSubImage2D(gl.TEXTURE_2D, 0, 0, 0, e.t.width, e.t.rows, e.fmt, e.type, e.values);
}
const U = n => gl.getUniformLocation(prog, n);
// camera: Mitsuba to_world columns = (left, up, forward, origin); orbit about a target
const M = D.to_world;   // row-major 4x4
let left = [M[0][0], M[1][0], M[2][0]], up = [M[0][1], M[1][1], M[2][1]], fwd = [M[0][2], M[1][2], M[2][2]];
let origin = [M[0][3], M[1][3], M[2][3]];
const sub = (a, b) => a.map((x, i) => x - b[i]), add = (a, b) => a.map((x, i) => x + b[i]);
const mul = (a, s) => a.map(x => x * s), dot = (a, b) => a[0]*b[0] + a[1]*b[1] + a[2]*b[2];
const cross = (a, b) => [a[1]*b[2]-a[2]*b[1], a[2]*b[0]-a[0]*b[2], a[0]*b[1]-a[1]*b[0]];
const norm = a => mul(a, 1 / Math.sqrt(dot(a, a)));
let dist = Math.max(dot(sub(D.centre, origin), fwd), 1e-3);
let target = add(origin, mul(fwd, dist));
const worldUp = up.slice();
let yaw = 0, pitch = 0;
const fwd0 = fwd.slice(), left0 = left.slice(), up0 = up.slice();
function cameraMatrix() {
  // rotate the initial frame by yaw about worldUp, then pitch about the rotated left axis
  const rot = (v, k, a) => add(add(mul(v, Math.cos(a)), mul(cross(k, v), Math.sin(a))), mul(k, dot(k, v) * (1 - Math.cos(a))));
  let f = rot(fwd0, worldUp, yaw), l = rot(left0, worldUp, yaw), u = rot(up0, worldUp, yaw);
  f = rot(f, l, pitch); u = rot(u, l, pitch);
  fwd = norm(f); left = norm(l); up = norm(u);
  origin = sub(target, mul(fwd, dist));
  return [left[0], left[1], left[2], 0, up[0], up[1], up[2], 0, fwd[0], fwd[1], fwd[2], 0, origin[0], origin[1], origin[2], 1];
}
let drag = null;
canvas.addEventListener("contextmenu", e => e.preventDefault());
canvas.addEventListener("mousedown", e => { drag = {x: e.clientX, y: e.clientY, pan: e.shiftKey || e.button === 2}; });
window.addEventListener("mouseup", () => { drag = null; });
window.addEventListener("mousemove", e => {
  if (!drag) return;
  const dx = e.clientX - drag.x, dy = e.clientY - drag.y; drag.x = e.clientX; drag.y = e.clientY;
  if (drag.pan) {
    const s = 2 * dist * D.tan_x / canvas.width;
    target = add(target, add(mul(left, dx * s), mul(up, dy * s)));
  } else { yaw -= dx * 0.005; pitch = Math.max(-1.5, Math.min(1.5, pitch + dy * 0.005)); }
  dirty = true;
});
canvas.addEventListener("wheel", e => { e.preventDefault(); dist *= Math.exp(e.deltaY * 0.001); dist = Math.max(dist, D.min_dist); dirty = true; }, {passive: false});
["warp", "weft", "zones", "explode"].forEach(id => document.getElementById(id).addEventListener("input", () => { dirty = true; }));
let dirty = true; const times = [];
function frame() {
  if (dirty) {
    dirty = false;
    const t0 = performance.now();
    gl.viewport(0, 0, canvas.width, canvas.height);
    gl.uniform2f(U("u_res"), canvas.width, canvas.height);
    gl.uniformMatrix4fv(U("u_cam"), false, new Float32Array(cameraMatrix()));
    gl.uniform1f(U("u_tanx"), D.tan_x);
    gl.uniform2f(U("u_offset"), 0, 0);
    gl.uniform1i(U("u_view"), 0);
    gl.uniform1i(U("u_display"), 1);
    const ex = document.getElementById("explode").value / 100 * D.explode_max;
    D.fabrics.forEach((f, k) => {
      // layers shown or hidden, and exploded as scenes/exploded.xml: the zones up, the weft down
      const show = {"warp": "warp", "weft": "weft", "zones": "zones", "binding warp": "warp"};
      Object.entries(show).forEach(([kind, box]) => setParams(k, kind + ".shown", document.getElementById(box).checked ? 1 : 0));
      setParams(k, "zones.z_offset", f.z_offsets["zones"] + ex);
      setParams(k, "weft.z_offset", f.z_offsets["weft"] - ex);
      gl.uniform3f(U("u_" + f.prefix + "_box"), f.box[0], f.box[1], f.box[2] + ex);
    });
    gl.drawArrays(gl.TRIANGLES, 0, 6);
    const px = new Uint8Array(4); gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);   // wait for the frame
    times.push(performance.now() - t0); if (times.length > 30) times.shift();
    document.getElementById("ms").textContent = (times.reduce((a, b) => a + b, 0) / times.length).toFixed(1) + " ms";
    window.viewerStatus = "drawn"; window.framesDrawn += 1;
  }
  if (!fixedCamera) requestAnimationFrame(frame);
}
frame();
</script></body></html>
"""


def write_viewer(data, out_dir: str, title: str = "") -> list[str]:
    src = ShaderSource(data)
    os.makedirs(out_dir, exist_ok=True)
    cam = data.camera
    import math
    m = np.asarray(cam.to_world, np.float64)
    centres = [np.asarray(f.to_world, np.float64)[:3, 3] for f in data.fabrics] or [np.zeros(3)]
    ext = max((max(c.half_extents) for c in src.fields), default=1.0)
    dtypes = {"float": "<f4", "uint": "<u4", "int": "<i4"}
    texs = [{"name": t.name, "kind": t.kind, "width": int(t.data.shape[1]), "rows": int(t.data.shape[0]),
             "data": base64.b64encode(np.ascontiguousarray(t.data, dtypes[t.kind]).tobytes()).decode()}
            for t in src.textures]
    fabrics = []
    for fd, code in zip(data.fabrics, src.fields):
        desc = fd.inst.desc
        z = {"warp": desc.warp.z_offset, "weft": desc.weft.z_offset,
             "zones": desc.pattern.z_offset if desc.pattern is not None else 0.0}
        fabrics.append({"prefix": code.prefix, "slots": code.parameter_slots, "box": list(code.half_extents),
                        "z_offsets": z})
    payload = {"width": cam.width, "height": cam.height, "to_world": m.tolist(),
               "tan_x": math.tan(math.radians(cam.fov_x) * 0.5), "centre": np.mean(centres, 0).tolist(),
               "min_dist": 1e-3 * ext, "explode_max": 0.5 * ext / 10.0 if ext > 0 else 1.0, "textures": texs,
               "fabrics": fabrics}
    vert, frag = src.vertex("webgl2"), src.fragment("webgl2")
    files = {"data.js": "window.FABRIC_DATA = " + json.dumps(payload) + ";\n",
             "shader.vert": vert, "shader.frag": frag,
             "index.html": PAGE.replace("__TITLE__", title).replace("__VERT__", vert).replace("__FRAG__", frag)}
    for name, text in files.items():
        tmp = os.path.join(out_dir, f".{name}.tmp")
        with open(tmp, "w") as f:
            f.write(text)
        os.replace(tmp, os.path.join(out_dir, name))
    return [os.path.join(out_dir, n) for n in files]


def add_subparser(sub):
    p = sub.add_parser("viewer", help="write a self-contained WebGL2 viewer page of SCENE.xml",
                       description="Write DIR/index.html (+ data.js, shader.frag, shader.vert): the real-time "
                       "port in the browser, with orbit / pan / zoom, warp / weft / zone toggles, an exploded "
                       "view and a frame-time readout.")
    p.add_argument("scene", help="Mitsuba scene XML")
    p.add_argument("-o", "--output", required=True, help="output directory (created if absent)")
    p.add_argument("--resolution", type=resolution, help="canvas size for the scene camera (default: the film)")
    p.set_defaults(func=cmd_viewer)


def cmd_viewer(args) -> int:
    from .. import FabricError
    from .scene_data import load
    parent = os.path.dirname(os.path.abspath(args.output))
    if not os.path.isdir(parent):
        print(f"error: parent directory does not exist: {parent}", file=sys.stderr)
        return 2
    try:
        _, data = load(args.scene, args.resolution)
        files = write_viewer(data, args.output, os.path.basename(args.scene))
    except FabricError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(f"wrote {', '.join(files)}")
    return 0
