"""Draws the project's own motif masks for the example scenes (procedural; no external data).

    python scenes/masks/make_masks.py        # rewrites the PNGs next to this file

One pixel per crossing, 8-bit grey, white (255) = inside the mask, the top image row is the highest
pick (as mitsuba_fabric.model.weave.load_mask reads them). Shapes are defined in crossing coordinates
(i = pick from the bottom, j = end from the left) and flipped on writing.
"""
from __future__ import annotations

import os

import numpy as np
from PIL import Image

HERE = os.path.dirname(os.path.abspath(__file__))


def grid(n_picks, n_ends):
    i, j = np.mgrid[0:n_picks, 0:n_ends].astype(np.float64)
    return i + 0.5, j + 0.5


def ellipse(i, j, ci, cj, ri, rj, angle=0.0):
    c, s = np.cos(angle), np.sin(angle)
    di, dj = i - ci, j - cj
    u, v = c * dj + s * di, -s * dj + c * di
    return (u / rj) ** 2 + (v / ri) ** 2 <= 1.0


def save(name, mask):
    Image.fromarray((np.asarray(mask, bool)[::-1] * 255).astype(np.uint8), mode="L").save(os.path.join(HERE, name))


def damask_lily(n=40):
    """Background of the satin damask: everything but a four-petalled flower on a lozenge."""
    i, j = grid(n, n)
    c = n / 2
    lozenge = np.abs(i - c) + np.abs(j - c) <= 0.42 * n
    hole = np.abs(i - c) + np.abs(j - c) <= 0.30 * n
    petals = np.zeros_like(lozenge)
    for k in range(4):
        a = k * np.pi / 2
        petals |= ellipse(i, j, c + 0.16 * n * np.sin(a), c + 0.16 * n * np.cos(a), 0.07 * n, 0.15 * n, a)
    heart = (i - c) ** 2 + (j - c) ** 2 <= (0.06 * n) ** 2
    figure = (lozenge & ~hole) | petals | heart
    return ~figure


def espolin_zones(n_ends=48, n_picks=36):
    """A flower brocaded in three zones: a ring of petals (with a hole), two separate leaves (one
    weft spans both, passing on the back between them), and a small heart."""
    i, j = grid(n_picks, n_ends)
    ci, cj = 0.55 * n_picks, 0.5 * n_ends
    petals = np.zeros(i.shape, bool)
    for k in range(6):
        a = k * np.pi / 3 + np.pi / 6
        petals |= ellipse(i, j, ci + 7.0 * np.sin(a), cj + 7.0 * np.cos(a), 3.4, 4.6, a)
    heart = (i - ci) ** 2 + (j - cj) ** 2 <= 3.2 ** 2
    petals &= ~((i - ci) ** 2 + (j - cj) ** 2 <= 4.4 ** 2)
    leaves = ellipse(i, j, 0.22 * n_picks, 0.22 * n_ends, 3.0, 7.5, 0.5) | \
        ellipse(i, j, 0.22 * n_picks, 0.78 * n_ends, 3.0, 7.5, -0.5)
    leaves &= ~petals
    return {"espolin_petals.png": petals, "espolin_leaves.png": leaves, "espolin_heart.png": heart}


def lampas_zones(n_ends=48, n_picks=32):
    """Two pictorial wefts: a rose (disk with lobes) and a wavy vine along the bottom."""
    i, j = grid(n_picks, n_ends)
    ci, cj = 0.6 * n_picks, 0.35 * n_ends
    r = np.hypot(i - ci, j - cj)
    th = np.arctan2(i - ci, j - cj)
    rose = r <= 7.5 + 1.8 * np.cos(5 * th)
    vine = np.abs(i - (0.22 * n_picks + 3.0 * np.sin(j / n_ends * 2.5 * np.pi))) <= 1.6
    vine |= ellipse(i, j, 0.62 * n_picks, 0.78 * n_ends, 4.0, 6.0, 0.8)
    vine &= ~rose
    return {"lampas_rose.png": rose, "lampas_vine.png": vine}


def medallion_repeat(n_ends=1024, n_picks=1782):
    """One repeat of the large fabric's damask (tiled 8 x 3 over 8192 x 5346 yarns): the figure
    (outside the background) is an ogival medallion with a flower; the background mask is True."""
    i, j = grid(n_picks, n_ends)
    u = (j - n_ends / 2) / (n_ends / 2)          # -1 .. 1
    v = (i - n_picks / 2) / (n_picks / 2)
    ogive = np.abs(u) <= 0.85 * np.clip(np.cos(0.5 * np.pi * v), 0.0, None) ** 0.8
    inner = np.abs(u) <= 0.62 * np.clip(np.cos(0.5 * np.pi * v * 1.15), 0.0, None) ** 0.8
    r = np.hypot(u * 1.5, v * 1.0)
    th = np.arctan2(v, u * 1.5)
    flower = r <= 0.33 + 0.12 * np.cos(6 * th)
    stems = (np.abs(v) <= 0.03) & (np.abs(u) <= 0.8)
    figure = (ogive & ~inner) | flower | stems
    return ~figure


def main():
    save("damask_lily.png", damask_lily())
    for name, m in espolin_zones().items():
        save(name, m)
    for name, m in lampas_zones().items():
        save(name, m)
    save("medallion_repeat.png", medallion_repeat())


if __name__ == "__main__":
    main()
