"""The plain-data layer works without Mitsuba or Dr.Jit: parse_fabric on a plain mapping gives the
same description as the plugin, in a process that never imports either."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from mitsuba_fabric import FabricError
from mitsuba_fabric.model.params import parse_fabric

PLAIN = {"warp.count": 6, "warp.spacing": 0.5, "warp.yarns": "silk", "weft.count": 4, "weft.density": 20.0,
         "weft.yarns": "silk", "silk.radius_width": 0.2, "silk.radius_height": 0.12, "silk.plies": 2,
         "silk.ply_twist": 0.8, "weave": "satin(n=5)", "to_world": np.diag([2.0, 2.0, 2.0, 1.0])}


def test_parse_fabric_needs_neither_mitsuba_nor_drjit():
    code = ("import sys, numpy as np\n"
            "from mitsuba_fabric.model.params import parse_fabric\n"
            "desc, fb, cb, m = parse_fabric({'warp.count': 3, 'warp.spacing': 0.5, 'warp.yarns': 'a',"
            " 'weft.count': 2, 'weft.spacing': 0.5, 'weft.yarns': 'a', 'a.radius': 0.2})\n"
            "print(desc.warp.count, desc.weft.count, m.tolist() == np.eye(4).tolist())\n"
            "print(sorted(k for k in sys.modules if k.split('.')[0] in ('mitsuba', 'drjit')))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split("\n")[:2] == ["3 2 True", "[]"]


def test_parse_fabric_on_a_plain_mapping_matches_the_plugin(mi):
    desc, fibre, cover, matrix = parse_fabric(PLAIN)
    assert desc.warp.count == 6 and desc.weft.spacing == pytest.approx(0.5)
    assert desc.yarn_types[0].plies == 2 and desc.weave.shape == (5, 5)
    assert np.allclose(matrix, np.diag([2.0, 2.0, 2.0, 1.0])) and fibre == {} and cover == {}
    from mitsuba_fabric.tracing.registry import fabrics_in
    d = {"type": "scene", "f": {k.replace(".", "__", 1): v for k, v in PLAIN.items() if k != "to_world"}}
    d["f"] |= {"type": "fabric", "to_world": mi.ScalarTransform4f().scale(2.0)}
    plugin = fabrics_in(mi.load_dict(d))[0].desc
    assert plugin.to_dict() == desc.to_dict()


def test_plain_mapping_errors_name_the_parameter():
    with pytest.raises(FabricError, match=r"'weft.count' = 0 is out of range; allowed \[1, 16777216\]"):
        parse_fabric(PLAIN | {"weft.count": 0})
    with pytest.raises(FabricError, match="'to_world' must be an invertible"):
        parse_fabric(PLAIN | {"to_world": np.zeros((4, 4))})
