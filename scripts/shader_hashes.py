"""SHA-256 of the real-time port's generated fragment shader for every catalogue scene at its
reference resolution (the port's default settings): two commits whose lists are equal draw the
same program, so a figure measured on one holds for the other.

Usage: python scripts/shader_hashes.py            (one line per scene: name and digest)
"""
from __future__ import annotations

import hashlib
import json
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def shader_digest(scene: str, resolution) -> str:
    """SHA-256 of the port's fragment shader (GLSL 330, default settings) for a scene file."""
    from mitsuba_fabric.realtime.scene_data import load
    from mitsuba_fabric.realtime.shader import ShaderSource
    _, data = load(scene, tuple(resolution))
    return hashlib.sha256(ShaderSource(data).fragment("gl330").encode()).hexdigest()


def main() -> int:
    with open(os.path.join(ROOT, "scenes", "reference", "catalog.json")) as f:
        entries = json.load(f)["scenes"]
    for e in entries:
        digest = shader_digest(os.path.join(ROOT, "scenes", "reference", e["file"]), e["resolution"])
        print(f"{e['name']} {digest}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
