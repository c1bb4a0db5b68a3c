"""Headless renderer of the real-time port: the generated shader drawn over a full-screen
triangle pair into float render targets through an OpenGL 3.3 context (PyPI ``moderngl``; on a
machine without a GPU, Mesa's llvmpipe through EGL)."""
from __future__ import annotations

import math
import statistics
import time
from dataclasses import dataclass, replace

import numpy as np

from .. import FabricError
from ..imageio import window_problem
from .shader import ShaderSource


@dataclass
class Frame:
    rgb: np.ndarray            # (H, W, 3) linear
    depth: np.ndarray          # (H, W)
    yarn_index: np.ndarray     # (H, W), -1 off the yarns
    component: np.ndarray      # (H, W)
    normal: np.ndarray         # (H, W, 3)
    steps: np.ndarray          # (H, W)
    ms: list                   # per frame (ms)
    renderer: str
    cut_short: int = 0         # fragments the driver's loop limit ended early (see render)
    fragments: int = 0         # fragments drawn

    def cut_short_warning(self) -> str | None:
        """One line saying how many fragments lack part of their light, or None."""
        if not self.cut_short:
            return None
        return (f"{self.cut_short} of {self.fragments} fragments ran past the driver's loop limit "
                f"({self.renderer} ends every loop of a fragment after 65535 iterations in all) and lack the "
                "light of their last queries; fewer --ao-rays or --light-samples, or a driver without that "
                "limit, draws them whole")

    @property
    def ms_median(self) -> float:
        return float(statistics.median(self.ms))

    def layers(self) -> dict:
        return {"rgb": self.rgb, "depth": self.depth, "normal": self.normal,
                "yarn_index": self.yarn_index, "component": self.component, "sdf_steps": self.steps}


def create_context():
    try:
        import moderngl
    except ImportError as e:
        raise FabricError("realtime: the Python package 'moderngl' is missing "
                          "(pip install 'mitsuba-fabric[realtime]')") from e
    try:
        return moderngl.create_context(standalone=True, backend="egl", require=330)
    except Exception as e:  # no EGL / no driver: one line naming what is needed
        raise FabricError(f"realtime: cannot create an OpenGL 3.3 context through EGL ({str(e).splitlines()[0]}); "
                          "install libegl1 libgl1-mesa-dri (Mesa llvmpipe) or a GPU driver") from None


def render(data, frames: int = 1, defects=(), footprint=None, ao_rays=None, ctx=None, lod=False,
           supersample: int = 1, light_samples=None, crop=None, lod_max_side=None) -> Frame:
    """Render the scene's sensor ``frames`` times; returns the last frame and per-frame times.
    ``lod``: prefiltered far field where a pixel covers whole crossings (see ``lod.py``; its
    statistics texture halved to at most ``lod_max_side``, default ``lod.MAX_SIDE``).
    ``crop`` (x, y, width, height): only that window of the film (pixels, y = 0 the top row).
    ``supersample`` K: the radiance is the mean of K x K pixel-centre samples on a regular grid
    in each pixel (the box filter, antialiased); the AOVs stay the pixel centres' (a second draw).
    ``Frame.cut_short`` counts the fragments the driver's loop limit (llvmpipe's) ended early:
    those pixels lack part of their light."""
    kw = {} if ao_rays is None else {"ao_rays": ao_rays}
    if light_samples is not None:
        kw["light_samples"] = light_samples
    src = ShaderSource(data, defects, footprint=footprint, lod=lod, lod_max_side=lod_max_side, **kw)
    cam = data.camera
    if crop is not None:
        problem = window_problem(crop, cam.width, cam.height)
        if problem:
            raise FabricError(f"realtime: {problem}")
    own = ctx is None
    ctx = ctx or create_context()
    try:
        if supersample > 1:
            limit = int(ctx.info.get("GL_MAX_TEXTURE_SIZE", 16384))
            if max(cam.width, cam.height) * supersample > limit:
                raise FabricError(f"realtime: --supersample {supersample} at {cam.width}x{cam.height} draws "
                                  f"{cam.width * supersample}x{cam.height * supersample} pixels, above this driver's "
                                  f"largest target ({limit}); use a smaller K or resolution")
        window = tuple(crop) if crop is not None else (0, 0, cam.width, cam.height)
        frame = _draw(ctx, src, data, 1 if supersample > 1 else frames, window)
        if supersample > 1:
            k = supersample
            fine = replace(data, camera=replace(cam, width=cam.width * k, height=cam.height * k))
            big = _draw(ctx, src, fine, frames, tuple(v * k for v in window))
            frame.rgb = big.rgb.reshape(window[3], k, window[2], k, 3).mean(axis=(1, 3))
            frame.ms = big.ms
            frame.cut_short += big.cut_short
            frame.fragments += big.fragments
        return frame
    finally:
        if own:
            ctx.release()


def _draw(ctx, src, data, frames, window):
    """Draw the film's pixel window (x, y, width, height) of ``data``'s camera."""
    import moderngl
    cam = data.camera
    x0, y0, W, H = window
    try:
        prog = ctx.program(vertex_shader=src.vertex("gl330"), fragment_shader=src.fragment("gl330"))
    except moderngl.Error as e:
        raise FabricError(f"realtime: the generated shader does not compile: {str(e)[:2000]}") from None
    quad = np.array([-1, -1, 1, -1, -1, 1, -1, 1, 1, -1, 1, 1], np.float32)
    vbo = ctx.buffer(quad.tobytes())
    vao = ctx.vertex_array(prog, [(vbo, "2f", "in_pos")])
    targets = [ctx.texture((W, H), 4, dtype="f4") for _ in range(3)]
    fbo = ctx.framebuffer(color_attachments=targets)
    texs = upload_textures(ctx, prog, src.textures)
    for name, value in src.uniforms().items():
        _set(prog, name, value)
    for name, img, tiled in getattr(src, "lod_textures", []):
        unit = len(texs)
        tex = ctx.texture((img.shape[1], img.shape[0]), img.shape[2], np.ascontiguousarray(img, np.float32).tobytes(),
                          dtype="f4")
        tex.build_mipmaps()
        tex.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
        tex.repeat_x = tex.repeat_y = bool(tiled)
        tex.use(location=unit)
        texs.append(tex)
        if name in prog:
            prog[name].value = unit
    m = np.asarray(cam.to_world, np.float64)
    _set(prog, "u_res", (float(cam.width), float(cam.height)))
    _set(prog, "u_cam", tuple(float(x) for x in m.T.ravel()))
    _set(prog, "u_tanx", math.tan(math.radians(cam.fov_x) * 0.5))
    _set(prog, "u_offset", (float(x0), float(cam.height - y0 - H)))   # window origin, bottom-left
    _set(prog, "u_view", 0)
    fbo.use()
    ctx.viewport = (0, 0, W, H)
    ms = []
    for _ in range(max(1, frames)):
        t0 = time.perf_counter()
        vao.render(moderngl.TRIANGLES)
        ctx.finish()
        ms.append((time.perf_counter() - t0) * 1e3)

    def read(i):
        a = np.frombuffer(fbo.read(components=4, attachment=i, dtype="f4"), np.float32).reshape(H, W, 4)
        return np.ascontiguousarray(a[::-1])

    rgb, aux, nrm = read(0), read(1), read(2)
    renderer = ctx.info.get("GL_RENDERER", "unknown")
    for t in texs + targets:
        t.release()
    fbo.release()
    vao.release()
    vbo.release()
    prog.release()
    return Frame(rgb[..., :3].copy(), aux[..., 0].copy(), aux[..., 1].copy(), aux[..., 2].copy(),
                 nrm[..., :3].copy(), aux[..., 3].copy(), ms, renderer, int(np.count_nonzero(nrm[..., 3] < 0.5)), W * H)


def upload_textures(ctx, prog, textures, first_unit=0):
    """Upload the generated code's tables (float, uint or int texels) to texture units
    ``first_unit``...; returns the textures (to release)."""
    import moderngl
    dtypes = {"float": ("f4", np.float32), "uint": ("u4", np.uint32), "int": ("i4", np.int32)}
    out = []
    for unit, t in enumerate(textures, first_unit):
        rows, width = t.data.shape
        dt, np_dt = dtypes[t.kind]
        tex = ctx.texture((width, rows), 1, np.ascontiguousarray(t.data, np_dt).tobytes(), dtype=dt)
        tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        tex.use(location=unit)
        if t.name in prog:
            prog[t.name].value = unit
        _set(prog, f"{t.name}_n", t.entries)
        out.append(tex)
    return out


def _set(prog, name, value):
    if name in prog:
        prog[name].value = value
