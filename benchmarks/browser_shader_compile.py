"""Benchmark: how long a browser's WebGL2 needs for the port's fabric shader (prints figures).

    python benchmarks/browser_shader_compile.py [SCENE] [--angle gl-egl swiftshader]
                                                [--params textures literals] [--entry dist all]

For each ANGLE back-end (``gl-egl``: Mesa llvmpipe through EGL; ``swiftshader``: SwiftShader's
Vulkan with its Subzero code generator), each way of passing the fabric's values (``textures``:
the generated code as shipped, values read from the parameter textures; ``literals``: the same
code with every parameter read replaced by its value, the compiled-constants form) and each entry
(``dist``: one field evaluation per pixel; ``all``: the field, two traced segments and a hit
description), a fragment shader calling the entry is linked and drawn once on an 8x8 canvas in
headless Debian chromium (Playwright, no browser download); the figure is the time from the draw
call to the pixels read back, which is where these drivers compile. Each run stops after
``--timeout`` seconds (reported as "> timeout").
"""
from __future__ import annotations

import argparse
import base64
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

ANGLE = {
    "gl-egl": ["--use-gl=angle", "--use-angle=gl-egl", "--ignore-gpu-blocklist"],
    "swiftshader": ["--use-angle=swiftshader", "--enable-unsafe-swiftshader"],
}
ENTRIES = {
    "dist": "float d; {p}_dist(q.x, q.y, q.z, d); o = vec4(d);",
    "all": ("float d; {p}_dist(q.x, q.y, q.z, d); bool hit, ex; float t; uint st; int cx, cy; float ox, oy, oz; "
            "{p}_trace(q.x, q.y, 2.0, 0.0, 0.0, -1.0, 0.0, 4.0, 0.0, true, true, hit, t, st, ex, cx, cy, ox, oy, oz); "
            "bool hit2, ex2; float t2; uint st2; int cx2, cy2; float ox2, oy2, oz2; "
            "{p}_trace(q.x, q.y, 2.0, 0.0, 0.3, -1.0, 0.0, 4.0, 0.0, true, false, hit2, t2, st2, ex2, cx2, cy2, ox2, oy2, oz2); "
            "float mx, my, mz, qx, qy, qz, comp, index, tid, tx, ty, tz, gx, gy, gz; "
            "{p}_describe(ox, oy, oz - t, cx, cy, hit, mx, my, mz, qx, qy, qz, comp, index, tid, tx, ty, tz, gx, gy, gz); "
            "o = vec4(d + t2, qx, comp, gx);"),
}

PAGE = """<html><body><canvas id=c width=8 height=8></canvas><script>
try {
const gl = document.getElementById('c').getContext('webgl2');
function sh(t, s) { const x = gl.createShader(t); gl.shaderSource(x, s); gl.compileShader(x);
  if (!gl.getShaderParameter(x, gl.COMPILE_STATUS)) throw gl.getShaderInfoLog(x); return x; }
const p = gl.createProgram(); gl.attachShader(p, sh(gl.VERTEX_SHADER, __VERT__)); gl.attachShader(p, sh(gl.FRAGMENT_SHADER, __FRAG__));
gl.bindAttribLocation(p, 0, "in_pos"); gl.linkProgram(p); gl.useProgram(p);
const F = {float: [gl.R32F, gl.RED, gl.FLOAT, Float32Array], uint: [gl.R32UI, gl.RED_INTEGER, gl.UNSIGNED_INT, Uint32Array],
           int: [gl.R32I, gl.RED_INTEGER, gl.INT, Int32Array]};
__TEX__.forEach((t, u) => { const bin = atob(t.data); const by = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) by[i] = bin.charCodeAt(i);
  const [a, b, c, A] = F[t.kind]; const x = gl.createTexture(); gl.activeTexture(gl.TEXTURE0 + u); gl.bindTexture(gl.TEXTURE_2D, x);
  gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.NEAREST); gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
  gl.texImage2D(gl.TEXTURE_2D, 0, a, t.w, t.h, 0, b, c, new A(by.buffer)); const l = gl.getUniformLocation(p, t.name); if (l) gl.uniform1i(l, u);
  const ln = gl.getUniformLocation(p, t.name + "_n"); if (ln) gl.uniform1ui(ln, t.n); });
const vb = gl.createBuffer(); gl.bindBuffer(gl.ARRAY_BUFFER, vb);
gl.bufferData(gl.ARRAY_BUFFER, new Float32Array([-1,-1,1,-1,-1,1,-1,1,1,-1,1,1]), gl.STATIC_DRAW);
gl.enableVertexAttribArray(0); gl.vertexAttribPointer(0, 2, gl.FLOAT, false, 0, 0);
const t0 = performance.now(); gl.drawArrays(gl.TRIANGLES, 0, 6); const px = new Uint8Array(4);
gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);
const e = gl.getExtension('WEBGL_debug_renderer_info');
window.result = {ms: performance.now() - t0, lost: gl.isContextLost(),
                 renderer: e ? gl.getParameter(e.UNMASKED_RENDERER_WEBGL) : gl.getParameter(gl.RENDERER)};
} catch (err) { window.failed = String(err).slice(0, 300); }
</script></body></html>"""

CHILD = r"""
import json, sys
from playwright.sync_api import sync_playwright
page_path, chromium, timeout_s = sys.argv[1], sys.argv[2], float(sys.argv[3])
args = ["--headless=new", "--no-sandbox", "--disable-background-networking", "--no-first-run"] + sys.argv[4:]
with sync_playwright() as pw:
    b = pw.chromium.launch(executable_path=chromium, args=args, headless=True)
    page = b.new_page()
    page.goto("file://" + page_path, wait_until="commit", timeout=timeout_s * 1e3)
    page.wait_for_function("window.result !== undefined || window.failed !== undefined", timeout=timeout_s * 1e3)
    failed = page.evaluate("window.failed")
    if failed:
        sys.exit("page: " + failed.replace(chr(10), " "))
    print(json.dumps(page.evaluate("window.result")))
    b.close()
"""


def shader_sources(scene_path: str, params: str, entry: str):
    import mitsuba_fabric as mf
    mf.set_variant("llvm_ad_rgb")
    from mitsuba_fabric.field.glsl import literal
    from mitsuba_fabric.jobs import render as R
    from mitsuba_fabric.realtime.fabric_code import fabric_code
    from mitsuba_fabric.realtime.shader import prelude
    from mitsuba_fabric.tracing.registry import fabrics_in
    scene = R.load_scene(scene_path, (16, 16))
    insts = fabrics_in(scene)
    if not insts:
        raise SystemExit(f"browser_shader_compile: {scene_path} has no fabric")
    code = fabric_code(insts[0], "f0", 1e-3, 512, 0.95)
    src = code.source
    if params == "literals":
        fv, uv = code.textures[0].data.ravel(), code.textures[1].data.ravel()
        src = re.sub(r"f0_prm\((\d+)u\)", lambda m: "(" + literal(float(fv[int(m.group(1))]), "float") + ")", src)
        src = re.sub(r"f0_uprm\((\d+)u\)", lambda m: literal(int(uv[int(m.group(1))]), "uint"), src)
    frag = (prelude("webgl2") + src + "\nout vec4 o;\nvoid main() { vec3 q = vec3(gl_FragCoord.xy * 0.01 - 0.1, 0.0); "
            + ENTRIES[entry].format(p="f0") + " }\n")
    vert = prelude("webgl2") + "in vec2 in_pos; void main() { gl_Position = vec4(in_pos, 0.0, 1.0); }\n"
    np_types = {"float": "<f4", "uint": "<u4", "int": "<i4"}
    import numpy as np
    texs = [{"name": t.name, "kind": t.kind, "w": int(t.data.shape[1]), "h": int(t.data.shape[0]), "n": t.entries,
             "data": base64.b64encode(np.ascontiguousarray(t.data, np_types[t.kind]).tobytes()).decode()}
            for t in code.textures]
    return vert, frag, texs


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", nargs="?", default=os.path.join(ROOT, "scenes", "default.xml"))
    ap.add_argument("--angle", nargs="+", choices=list(ANGLE), default=["gl-egl", "swiftshader"])
    ap.add_argument("--params", nargs="+", choices=["textures", "literals"], default=["textures", "literals"])
    ap.add_argument("--entry", nargs="+", choices=list(ENTRIES), default=["dist", "all"])
    ap.add_argument("--timeout", type=float, default=300.0)
    a = ap.parse_args(argv)
    chromium = shutil.which("chromium") or "/usr/bin/chromium"
    if not os.path.exists(chromium):
        raise SystemExit("browser_shader_compile: needs Debian chromium (apt-get install chromium)")
    if not os.path.exists(a.scene):
        raise SystemExit(f"browser_shader_compile: scene not found: {a.scene}")
    print(f"scene {os.path.relpath(a.scene, ROOT)}; first draw of an 8x8 canvas (compile + run), headless chromium")
    print(f"{'ANGLE':12s} {'values':9s} {'entry':6s} {'draw ms':>10s}  renderer")
    with tempfile.TemporaryDirectory(prefix="browser_shader_") as tmp:
        for params in a.params:
            for entry in a.entry:
                vert, frag, texs = shader_sources(a.scene, params, entry)
                page = os.path.join(tmp, f"{params}_{entry}.html")
                with open(page, "w") as f:
                    f.write(PAGE.replace("__VERT__", json.dumps(vert)).replace("__FRAG__", json.dumps(frag))
                            .replace("__TEX__", json.dumps(texs)))
                for angle in a.angle:
                    try:
                        out = subprocess.run([sys.executable, "-c", CHILD, page, chromium, str(a.timeout)] + ANGLE[angle],
                                             capture_output=True, text=True, timeout=a.timeout + 60)
                        r = json.loads(out.stdout.strip().splitlines()[-1]) if out.returncode == 0 else None
                        if r is None and "TimeoutError" not in out.stderr:
                            raise SystemExit(f"browser_shader_compile: {angle} {params} {entry}: "
                                             f"{(out.stderr.strip().splitlines() or ['failed'])[-1]}")
                    except subprocess.TimeoutExpired:
                        r = None
                    ms = f"{r['ms']:10.0f}" if r else f"> {a.timeout * 1e3:7.0f}"
                    lost = " (context lost)" if r and r["lost"] else ""
                    print(f"{angle:12s} {params:9s} {entry:6s} {ms}  {r['renderer'] if r else ''}{lost}", flush=True)


if __name__ == "__main__":
    main()
