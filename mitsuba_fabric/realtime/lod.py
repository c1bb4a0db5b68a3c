"""Prefiltered far field of the real-time port (level of detail).

A fabric seen whole has yarns far smaller than a pixel: one sphere-traced ray per pixel lands on
one yarn of many and aliases (moire over the weave). The far-field mode replaces the yarns, where a
pixel covers at least :data:`LOD_SWITCH` crossings, by a flat sheet at the fabric's face carrying
per-crossing statistics mip-mapped from the same pattern the field reads:

* colour: the directional albedo at normal incidence of the yarn on top at the crossing (warp
  over, weft over, the supplementary weft on the face, the binding end at a face tie; a covered
  yarn mixes its cover's albedo in by the cover's bandwidth);
* coverage: the fraction of the crossing cell covered by yarns seen from the face,
  ``1 - (1 - 2 w_warp / s_warp) (1 - 2 w_weft / s_weft)`` (the gaps show what lies behind);
* normal: the sheet's normal (the fabric's +z); the spread of the yarn normals is not used, so
  the far field is shaded as a diffuse sheet with the mean colour.

The statistics texture holds one texel per crossing of the pattern's repeat (weave unit x
tiled mask), or of the whole fabric for an untiled pattern, halved until both sides fit
:data:`MAX_SIDE`; GL's mip-maps average it, and the shader picks the level from the pixel
footprint. Shadows and ambient occlusion of the sheet by itself are not traced (a flat sheet
does not shadow itself); the boards behind are lit through the gaps (1 - coverage).
"""
from __future__ import annotations

import math

import numpy as np

from ..field.fabric import _GroundLayer
from ..model.pattern import STATE_FACE, STATE_TIE_FACE, TIE_BACK, TIE_FACE

#: switch to the far field where a pixel spans at least this many crossings (the yarn-level
#: detail is then below the pixel: nothing the eye could resolve is lost)
LOD_SWITCH = 1.0
#: largest side of the statistics texture (texels)
MAX_SIDE = 4096


def _albedo0(p) -> np.ndarray:
    """Albedo at normal incidence of a BSDF table entry (as shading.bsdf_albedo at cos = 1)."""
    rho = np.asarray(p.rho, np.float64)
    if p.kind == 2:
        return rho
    e = p.albedo[-1] if p.albedo else 0.0
    a = np.zeros(3)
    m = p.metallicity
    if p.kind in (0, 3) and m > 0:
        a += m * rho
    if p.kind == 1:
        for w, eta, k, tint in p.conductors:
            eta, k = np.asarray(eta), np.asarray(k)
            f0 = ((eta - 1) ** 2 + k ** 2) / ((eta + 1) ** 2 + k ** 2)
            a += m * w * np.asarray(tint) * f0
    if m < 1:
        a += (1 - m) * (e + rho * (1 - e))
    return a


def statistics(fd, bsdfs) -> tuple[np.ndarray, int, int, bool]:
    """(texture (H, W, 4) float32 rgb = albedo, a = coverage; scale = crossings per texel;
    tiled?) for fabric ``fd`` (a scene_data.FabricData)."""
    desc = fd.inst.desc
    pat = desc.pattern
    n_e, n_p = desc.warp.count, desc.weft.count
    pw, ew = desc.weave.shape
    tiled = pat is None or pat.tile
    if tiled:
        H, W = pw, ew
        if pat is not None:
            H = H * pat.shape[0] // math.gcd(H, pat.shape[0])
            W = W * pat.shape[1] // math.gcd(W, pat.shape[1])
            if pat.figure is not None:
                H = H * pat.figure.shape[0] // math.gcd(H, pat.figure.shape[0])
                W = W * pat.figure.shape[1] // math.gcd(W, pat.figure.shape[1])
        for seq in (desc.warp.yarns,):
            W = W * len(seq) // math.gcd(W, len(seq))
        for seq in (desc.weft.yarns,):
            H = H * len(seq) // math.gcd(H, len(seq))
        tiled = H <= n_p * 2 and W <= n_e * 2 and H * W <= 64 << 20
        if not tiled:
            H, W = n_p, n_e
    else:
        H, W = n_p, n_e
    # per-type albedo at normal incidence (a covered yarn mixes in its cover)
    type_alb = []
    for t_id, t in enumerate(desc.yarn_types):
        a = _albedo0(bsdfs[fd.fibre_bsdf[t_id]])
        if t.has_cover:
            a = t.cover_bandwidth * _albedo0(bsdfs[fd.cover_bsdf[t_id]]) + (1 - t.cover_bandwidth) * a
        type_alb.append(a)
    type_alb = np.asarray(type_alb, np.float32)
    out = np.zeros((H, W, 4), np.float32)
    hw_w = max(t.half_width for t in desc.layer_types(desc.warp))
    hw_f = max(t.half_width for t in desc.layer_types(desc.weft))
    cover = 1.0 - max(0.0, 1.0 - 2 * hw_w / desc.warp.spacing) * max(0.0, 1.0 - 2 * hw_f / desc.weft.spacing)
    jj = np.arange(W, dtype=np.int64)
    wseq = np.asarray(desc.warp.yarns)
    fseq = np.asarray(desc.weft.yarns)
    for i0 in range(0, H, 256):
        ii = np.arange(i0, min(H, i0 + 256), dtype=np.int64)
        I, J = np.meshgrid(ii, jj, indexing="ij")
        w = desc.weave[I % pw, J % ew] > 0
        if pat is not None and pat.ground is not None:
            gh, gw = pat.ground.shape
            g = pat.ground.lookup(I % gh if pat.tile else np.minimum(I, gh - 1),
                                  J % gw if pat.tile else np.minimum(J, gw - 1)).astype(np.int64)
            if pat.has_background:
                wf = ~w if pat.figure is None else pat.figure[I % pat.figure.shape[0], J % pat.figure.shape[1]] > 0
                w = np.where((g & 1) > 0, w, wf)
            tie = g >> 1
            if pat.face_ties:
                w |= tie == TIE_FACE
            if pat.back_ties:
                w &= tie != TIE_BACK
        top = np.where(w, wseq[J % len(wseq)], fseq[I % len(fseq)])
        if pat is not None and pat.visible:
            lmask = (1 << pat.label_bits) - 1
            ztype = np.array([0] + [z.type_id for z in pat.zones])
            for s in pat.slots:
                sh, sw = s.shape
                c = s.lookup(I % sh if pat.tile else np.minimum(I, sh - 1),
                             J % sw if pat.tile else np.minimum(J, sw - 1)).astype(np.int64)
                label, state = c & lmask, c >> pat.label_bits
                # on the face the supplementary weft is on top, except at a face tie, where the
                # binding end passes over it
                top = np.where((label > 0) & (state == STATE_FACE), ztype[label], top)
                top = np.where((label > 0) & (state == STATE_TIE_FACE), wseq[J % len(wseq)], top)
        out[ii, :, :3] = type_alb[top]
    out[..., 3] = cover
    scale = 1
    while max(out.shape[:2]) > MAX_SIDE:
        h2, w2 = out.shape[0] // 2 * 2, out.shape[1] // 2 * 2
        out = out[:h2, :w2].reshape(h2 // 2, 2, w2 // 2, 2, 4).mean(axis=(1, 3))
        scale *= 2
    return out, scale, tiled


def glsl(k: int, fd, tex_shape, scale: int, tiled: bool) -> str:
    """Far-field query of fabric k: ``bool f{k}_far(ow, dw, pixel_angle, out Hit-like data)``."""
    desc = fd.inst.desc
    H, W = tex_shape
    n_e, n_p = desc.warp.count, desc.weft.count
    s_w, s_f = desc.warp.spacing, desc.weft.spacing
    X, Y = desc.size
    z_face = desc.levels().top
    from .glsl_field import fl
    per = max(s_w, s_f)
    # texture coordinate of crossing (end j, pick i): ((j + 1/2) / scale / W, (i + 1/2) / scale / H)
    return f"""
uniform sampler2D u_f{k}_lod;
// the far field of fabric {k}: the plane z = {fl(z_face)} (its face) inside the fabric's extent
bool f{k}_far(vec3 ow, vec3 dw, float pix, float tmax, out float t_w, out vec3 pw, out vec3 nw, out vec4 stat) {{
  vec3 o = (f{k}_TL * vec4(ow, 1.0)).xyz; vec3 dd = mat3(f{k}_TL) * dw;
  t_w = 0.0; pw = ow; nw = vec3(0.0, 0.0, 1.0); stat = vec4(0.0);
  if (abs(dd.z) < 1e-20) return false;
  float t = ({fl(z_face)} - o.z) / dd.z;
  if (t <= 0.0 || t >= tmax) return false;
  vec3 q = o + dd * t;
  if (abs(q.x) > {fl(0.5 * X)} || abs(q.y) > {fl(0.5 * Y)}) return false;
  float foot = pix * t * length(dd) / {fl(per)};          // crossings per pixel (local mm / spacing)
  if (foot < {fl(LOD_SWITCH)}) return false;
  vec2 cross_ij = vec2((q.x + {fl(0.5 * X)}) / {fl(s_w)}, (q.y + {fl(0.5 * Y)}) / {fl(s_f)});
  vec2 uv = cross_ij / vec2({fl(scale * W)}, {fl(scale * H)});
  float lod = max(log2(foot / {fl(scale)}), 0.0);
  stat = textureLod(u_f{k}_lod, uv, lod);
  t_w = t;
  pw = (f{k}_TW * vec4(q, 1.0)).xyz;
  nw = normalize(f{k}_TN * vec3(0.0, 0.0, 1.0));
  if (dot(nw, dw) > 0.0) nw = -nw;
  return true;
}}"""
