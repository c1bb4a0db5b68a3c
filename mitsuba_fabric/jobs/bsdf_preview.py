"""Preview renders of the BSDF presets (for docs/bsdfs.md).

``python -m mitsuba_fabric.jobs.bsdf_preview docs/images`` renders every preset on a sphere with
Mitsuba's native ``path`` integrator (128x128, 64 spp) and writes ``bsdf_<name>.png``.

On a native sphere ``sh_frame.s`` = dp/du points along the lines of latitude (around the
sphere's z axis, which is tilted towards the camera here), so the sphere looks like a ball
of thread wound horizontally: fibres / strips run around it.
"""
from __future__ import annotations

import argparse
import os

#: name -> (bsdf dict, caption)
PRESETS = {
    "yarn_silk_surface": ({"type": "yarn", "preset": "silk", "reflectance": "#b02830"},
                          "yarn, surface mode, preset=silk, red"),
    "yarn_cotton_surface": ({"type": "yarn", "preset": "cotton", "reflectance": "#e8e0d0"},
                            "yarn, surface mode, preset=cotton, undyed"),
    "yarn_wool_surface": ({"type": "yarn", "preset": "wool", "reflectance": "#3050a0"},
                          "yarn, surface mode, preset=wool, blue"),
    "yarn_linen_surface": ({"type": "yarn", "preset": "linen", "reflectance": "#c8b890"},
                           "yarn, surface mode, preset=linen"),
    "yarn_silk_fibre": ({"type": "yarn", "mode": "fibre", "preset": "silk", "reflectance": "#b02830"},
                        "yarn, fibre mode (native hair), preset=silk, red; on a closed sphere the fibre's "
                        "transmission lobes make it look translucent (the mode is meant for fibre-level geometry)"),
    "yarn_wool_fibre": ({"type": "yarn", "mode": "fibre", "preset": "wool", "reflectance": "#3050a0"},
                        "yarn, fibre mode (native hair), preset=wool, blue"),
    "yarn_metallic_surface": ({"type": "yarn", "metallicity": 1.0, "roughness": 0.2, "anisotropy": 0.6,
                               "reflectance": "#d4af37"},
                              "yarn, surface mode, metallicity=1, gold-coloured"),
    "metal_cover_gold": ({"type": "metal_cover", "material": "gold"}, "metal_cover, material=gold"),
    "metal_cover_silver": ({"type": "metal_cover", "material": "silver"}, "metal_cover, material=silver"),
    "metal_cover_copper": ({"type": "metal_cover", "material": "copper"}, "metal_cover, material=copper"),
    "metal_cover_gilt_silver": ({"type": "metal_cover", "material": "gilt_silver"},
                                "metal_cover, material=gilt_silver (gold_coverage=0.85)"),
    "metal_cover_tarnished": ({"type": "metal_cover", "material": "silver", "metallicity": 0.5,
                               "dielectric_reflectance": "#302820"},
                              "metal_cover, silver, metallicity=0.5 (tarnished)"),
}


def scene_dict(bsdf: dict, resolution: int = 128, spp: int = 64) -> dict:
    import mitsuba as mi
    T = mi.ScalarTransform4f
    return {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": 16},
        "sensor": {
            "type": "perspective", "fov": 28,
            "to_world": T().look_at(origin=[0, -4.2, 1.2], target=[0, 0, 0], up=[0, 0, 1]),
            "film": {"type": "hdrfilm", "width": resolution, "height": resolution,
                     "rfilter": {"type": "gaussian"}},
            "sampler": {"type": "independent", "sample_count": spp},
        },
        "ball": {"type": "sphere", "radius": 1.0,
                 "to_world": T().rotate([1, 0, 0], -25.0),
                 "bsdf": bsdf},
        "key": {"type": "sphere", "center": [-3.0, -3.5, 4.0], "radius": 1.0,
                "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [5.0, 4.85, 4.5]}}},
        "env": {"type": "envmap", "bitmap": studio_environment(),
                "to_world": T().rotate([1, 0, 0], 90.0), "scale": 0.6},
    }


def studio_environment(width: int = 128, height: int = 64):
    """A small procedural lat-long environment: bright sky gradient above a darker floor
    with a soft horizon, so that metals show contrast (a constant environment would make
    every mirror look flat grey)."""
    import mitsuba as mi
    import numpy as np
    v = (np.arange(height) + 0.5) / height            # 0 = top (+up), 1 = bottom
    elev = (0.5 - v) * np.pi                            # elevation angle
    sky = np.array([0.62, 0.64, 0.68])[None, :] * (0.6 + 0.6 * np.sin(np.clip(elev, 0, None)))[:, None]
    floor = np.array([0.09, 0.08, 0.07])[None, :] * np.ones((height, 1))
    t = 1.0 / (1.0 + np.exp(-elev / 0.05))              # soft horizon
    rows = t[:, None] * sky + (1 - t[:, None]) * floor
    img = np.repeat(rows[:, None, :], width, axis=1).astype(np.float32)
    # a couple of soft vertical "windows" for the metals to reflect
    u = (np.arange(width) + 0.5) / width
    for c in (0.2, 0.65):
        band = np.exp(-((u - c) / 0.03) ** 2)[None, :, None] * (elev > 0.05)[:, None, None]
        img += 1.5 * band.astype(np.float32)
    return mi.Bitmap(img)


def render_presets(out_dir: str, resolution: int = 128, spp: int = 64,
                   variant: str = "llvm_ad_rgb", names=None) -> list[str]:
    """Render every preset (or ``names``) to ``out_dir/bsdf_<name>.png``; returns the paths."""
    import mitsuba_fabric  # noqa: F401  (LLVM selection before drjit)
    import mitsuba as mi
    from ..plugins import bsdfs
    mi.set_variant(variant)
    bsdfs.register()
    os.makedirs(out_dir, exist_ok=True)
    paths = []
    for name in (names or PRESETS):
        bsdf, _ = PRESETS[name]
        scene = mi.load_dict(scene_dict(dict(bsdf), resolution, spp))
        img = mi.render(scene, seed=1)
        path = os.path.join(out_dir, f"bsdf_{name}.png")
        mi.util.write_bitmap(path, img)
        paths.append(path)
    return paths


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out_dir", nargs="?", default="docs/images")
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--variant", default="llvm_ad_rgb")
    args = ap.parse_args(argv)
    for p in render_presets(args.out_dir, args.resolution, args.spp, args.variant):
        print(p)


if __name__ == "__main__":
    main()
