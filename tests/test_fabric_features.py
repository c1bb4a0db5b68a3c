"""Yarn-path features (per-layer crimp, compression at interlacings, exploded z offsets), technique
layers (supplementary wefts, ties) as valid distance bounds, precision at the far corner of an
8192 x 5346 fabric, pattern textures (packing, slots, agreement with mitsuba_fabric.model.weave) and the
plain-data export."""
import json

import drjit as dr
import numpy as np
import pytest

from mitsuba_fabric.field.fabric import FabricField
from mitsuba_fabric.model.description import FabricDescription, Layer
from mitsuba_fabric.model.pattern import STATE_FACE, STATE_TIE_FACE, PackedGrid, Zone, build_pattern
from mitsuba_fabric.tracing.sphere_trace import sphere_trace
from mitsuba_fabric.model.weave import espolin, lampas, parse_weave_spec, weave_unit
from mitsuba_fabric.model.yarn_type import YarnType
from scene_helpers import fabric_xml, scene_xml

TWISTED = YarnType("y", 0.2, 0.12, plies=2, ply_twist=2.0, fibres=7, fibre_twist=-6.0)
SOLID = YarnType("s", 0.2, 0.12)


def pts(mi, P):
    return mi.Point3f(*[mi.Float(np.ascontiguousarray(P[:, i], dtype=np.float32)) for i in range(3)])


def disk(shape, ci, cj, r):
    i, j = np.mgrid[0:shape[0], 0:shape[1]]
    return (i - ci) ** 2 + (j - cj) ** 2 <= r * r


def espolin_desc(zone_yarn=None, runs="brocaded", tie_faces="face"):
    shape = (10, 12)
    zones = [(Zone("z0", 1), disk(shape, 4.5, 4.0, 3.2) & ~disk(shape, 4.5, 4.0, 1.0)),
             (Zone("z1", 2), disk(shape, 4.5, 9.0, 2.5))]
    pat = build_pattern(shape, technique="espolin", zones=zones,
                        options={"binding_step": 4, "binding_shift": 1, "runs": runs, "tie_faces": tie_faces})
    zy = zone_yarn or YarnType("z", 0.22, 0.1, fibres=5, fibre_twist=3.0)
    types = (TWISTED, zy, YarnType(**(zy.to_dict() | {"name": "z1", "bsdf": 2})))
    return FabricDescription(types, Layer(12, 0.5, (0,)), Layer(10, 0.5, (0,)), weave=weave_unit("satin"),
                             crimp=0.12, pattern=pat)


CASES = {
    "compression": lambda: FabricDescription((TWISTED,), Layer(4, 0.5, (0,), compression=0.4),
                                             Layer(4, 0.5, (0,), compression=0.2), weave=weave_unit("twill"), crimp=0.12),
    "layer_crimp": lambda: FabricDescription((TWISTED,), Layer(4, 0.5, (0,), crimp=0.25),
                                             Layer(4, 0.45, (0,), crimp=0.02), crimp=0.12),
    "exploded": lambda: FabricDescription((TWISTED,), Layer(4, 0.5, (0,), z_offset=0.7),
                                          Layer(4, 0.5, (0,), z_offset=-0.3, compression=0.3), crimp=0.12),
    "espolin": espolin_desc,
    "espolin_both_faces": lambda: espolin_desc(runs="continuous", tie_faces="both"),
    "espolin_flat_cover": lambda: espolin_desc(YarnType("g", 0.22, 0.06, fibres=4, fibre_twist=2.0,
                                                        cover_bandwidth=0.7, cover_twist=-5.0)),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_ball_of_radius_f_is_empty(mi, case):
    """The sphere-tracing contract on the new features: no point within |f(p)| of p lies on the
    other side of the surface."""
    desc = CASES[case]()
    F = FabricField(desc)
    hx, hy, hz = desc.half_extents()
    rng = np.random.default_rng(17)
    n, k = 800, 192
    P = rng.uniform([-hx, -hy, -hz * 1.2], [hx, hy, hz * 1.2], (n, 3))
    f = np.array(F.distance(pts(mi, P)))
    dirs = rng.normal(size=(n, k, 3))
    dirs /= np.linalg.norm(dirs, axis=2, keepdims=True)
    radii = np.abs(f)[:, None] * rng.uniform(0.0, 0.999, (n, k)) ** (1 / 3)
    Q = (P[:, None, :] + dirs * radii[..., None]).reshape(-1, 3)
    fq = np.array(F.distance(pts(mi, Q))).reshape(n, k)
    violations = (np.sign(fq) != np.sign(f)[:, None]) & (np.abs(fq) > 1e-6)
    assert violations.sum() == 0, f"{violations.sum()} samples cross the surface inside the safe ball"
    assert np.median(np.abs(f)) > 2e-3


@pytest.mark.parametrize("case", sorted(CASES))
def test_sampled_gradient_within_bound(mi, case):
    desc = CASES[case]()
    F = FabricField(desc)
    hx, hy, hz = desc.half_extents()
    P = np.random.default_rng(4).uniform([-hx, -hy, -hz], [hx, hy, hz], (20000, 3))

    def grad(h):
        g = np.zeros((len(P), 3))
        for axis in range(3):
            e = np.zeros(3)
            e[axis] = h
            g[:, axis] = (np.array(F.distance(pts(mi, P + e))) - np.array(F.distance(pts(mi, P - e)))) / (2 * h)
        return g

    g1, g2 = grad(1e-4), grad(2.5e-5)
    smooth = np.linalg.norm(g1 - g2, axis=1) < 0.05
    assert smooth.mean() > 0.95
    assert np.linalg.norm(g2[smooth], axis=1).max() <= 1.03


# ------------------------------------------------------------------------------------------------
# Geometry of the yarn paths


def top_z(mi, F, x, y, z0=2.0):
    """Height of the first surface under (x, y) (vertical sphere trace; the point is data, so every
    point shares one kernel)."""
    o = mi.Point3f(dr.opaque(mi.Float, float(np.float32(x))), dr.opaque(mi.Float, float(np.float32(y))), z0)
    d = mi.Vector3f(0.0, 0.0, -1.0)
    hit, t, _, _ = sphere_trace(F.distance, o, d, mi.Float(0.0), mi.Float(2 * z0), 1e-6, 0.0, 4096, 0.95, True)
    assert bool(np.array(hit).all())
    return z0 - np.array(t)


def crossing_xy(desc, i, j):
    return (j - 0.5 * (desc.warp.count - 1)) * desc.warp.spacing, (i - 0.5 * (desc.weft.count - 1)) * desc.weft.spacing


def test_compression_flattens_interlacings_not_floats(mi):
    W = weave_unit("satin", n=5)                # warp floats of 4 crossings, one binding point per end
    base = dict(yarn_types=(SOLID,), weave=W, crimp=0.12)
    plain = FabricField(FabricDescription(warp=Layer(10, 0.5, (0,)), weft=Layer(10, 0.5, (0,)), **base))
    c = 0.25
    pressed = FabricField(FabricDescription(warp=Layer(10, 0.5, (0,), compression=c),
                                            weft=Layer(10, 0.5, (0,), compression=c), **base))
    desc = plain.desc
    hh = SOLID.half_height
    checked = {"interlacing": 0, "float": 0}
    for i in range(2, 8):
        for j in range(2, 8):
            if not W[i % 5, j % 5]:
                continue
            x, y = crossing_xy(desc, i, j)
            drop = top_z(mi, plain, x, y) - top_z(mi, pressed, x, y)
            interlacing = not (W[(i - 1) % 5, j % 5] and W[(i + 1) % 5, j % 5])
            if interlacing:
                assert abs(drop[0] - 2 * c * hh) < 2e-4          # the free (top) side moves by 2 c R2
                checked["interlacing"] += 1
            else:
                assert abs(drop[0]) < 2e-4                       # a float is not pressed
                checked["float"] += 1
    assert min(checked.values()) > 3


def test_per_layer_crimp_and_z_offset(mi):
    W = weave_unit("tabby")
    d = FabricDescription((SOLID,), Layer(6, 0.5, (0,), crimp=0.05), Layer(6, 0.5, (0,), crimp=0.2), weave=W)
    F = FabricField(d)
    hh = SOLID.half_height
    x, y = crossing_xy(d, 2, 2)                # W[0, 0] = 1: warp over
    assert abs(top_z(mi, F, x, y)[0] - (0.05 + hh)) < 2e-4
    x, y = crossing_xy(d, 2, 3)                # weft over
    assert abs(top_z(mi, F, x, y)[0] - (0.2 + hh)) < 2e-4
    # exploded: the warp moved up rigidly by its z_offset, and the box grows with it
    e = FabricDescription((SOLID,), Layer(6, 0.5, (0,), crimp=0.05, z_offset=1.5), Layer(6, 0.5, (0,), crimp=0.2),
                          weave=W)
    Fe = FabricField(e)
    x, y = crossing_xy(d, 2, 2)
    assert abs(top_z(mi, Fe, x, y, z0=4.0)[0] - (1.55 + hh)) < 2e-4
    assert abs(e.half_extents()[2] - (1.55 + hh)) < 1e-9
    P = np.random.default_rng(0).uniform([-1.5, -1.5, -0.4], [1.5, 1.5, 0.4], (5000, 3))
    warp_a = np.array(F.layers[0].evaluate(pts(mi, P)))
    warp_b = np.array(Fe.layers[0].evaluate(pts(mi, P + [0, 0, 1.5])))
    assert np.allclose(warp_a, warp_b, atol=2e-6)


# ------------------------------------------------------------------------------------------------
# Precision at the far corner of a full-size fabric


def test_far_corner_matches_the_centre(mi):
    """8192 x 5346 yarns at 0.125 mm (1024 x 668 mm): a patch near the centre and the same patch
    511 x 333 mm away (a whole number of weave repeats and twist periods, so the structure there is
    identical; the points are exactly representable) give the same distances -- fibre detail is
    intact at the far corner."""
    silk = YarnType("silk", 0.05, 0.03, plies=2, ply_twist=2.0, fibres=7, fibre_twist=-4.0)
    gilt = YarnType("gilt", 0.05, 0.03, fibres=5, fibre_twist=4.0, cover_bandwidth=0.6, cover_twist=8.0,
                    bsdf=1, cover_bsdf=1)
    desc = FabricDescription((silk, gilt), Layer(8192, 0.125, (0,)), Layer(5346, 0.125, (0, 0, 0, 1)),
                             weave=weave_unit("satin", n=8, step=3), crimp=0.03)
    F = FabricField(desc)
    rng = np.random.default_rng(1)
    P = np.round(rng.uniform([-0.5, -0.5, -0.08], [0.5, 0.5, 0.08], (100000, 3)) * 4096) / 4096
    Q = P + [511.0, 333.0, 0.0]
    assert np.all(Q.astype(np.float32) == Q) and np.all(P.astype(np.float32) == P)
    a, b = np.array(F.distance(pts(mi, P))), np.array(F.distance(pts(mi, Q)))
    near = np.abs(a) < 0.01
    assert near.sum() > 10000                 # many samples within a fibre radius or so of a surface
    assert np.array_equal(a, b)               # bit-identical, as docs/model.md says
    _, _, ia, _, _ = F.surface(pts(mi, P))
    _, _, ib, _, _ = F.surface(pts(mi, Q))
    ia, ib = np.array(ia).astype(np.int64), np.array(ib).astype(np.int64)
    warp = ia < 8192
    assert np.all(ib[warp] - ia[warp] == 4088) and np.all(ib[~warp] - ia[~warp] == 2664)


def _far_cell_disagreement(mi, F, q, cells, evaluate):
    """Largest |f(q at cell a) - f(q at cell b)| over points ``q`` (cell-local, float32-exact) and
    the bound it must stay within: a few float32 ulps of the local coordinate. ``evaluate(P, cell)``
    evaluates the field (the planted defect swaps in another)."""
    n = len(q)
    res = []
    for j, i in cells:
        cell = mi.Point2i(mi.Int32(np.full(n, j, np.int32)), mi.Int32(np.full(n, i, np.int32)))
        res.append(np.array(evaluate(pts(mi, q), cell), np.float64))
    tol = 4.0 * float(np.spacing(np.float32(np.abs(q).max())))
    return float(np.abs(res[0] - res[1]).max()), tol, res[0]


def test_far_cell_equals_the_centre_cell_in_cell_local_coordinates(mi):
    """The stiffest stability yarn (3 plies at 40 turns/mm, fibres at -60: creases 2.8 um apart) in
    an 8192 x 5346 plain weave at 0.6 mm: the same cell-local points anchored at the centre crossing
    and at the crossing 4086 x 2664 yarns away (x = 2452 mm; a whole number of weave repeats and
    twist periods) give the same distances to float32 round-off of the local coordinate, and yarn
    indices offset by the shift. The planted defect -- the same points evaluated in absolute
    fabric-frame coordinates, as before cell-local coordinates -- fails the same bound (there the
    points round to 2.4e-4 mm, and the sign of the field flips near surfaces)."""
    stiff = YarnType("stiff", 0.25, 0.25, plies=3, ply_twist=40.0, fibres=6, fibre_twist=-60.0)
    desc = FabricDescription((stiff,), Layer(8192, 0.6, (0,)), Layer(5346, 0.6, (0,)), weave=weave_unit("plain"))
    F = FabricField(desc)
    rng = np.random.default_rng(3)
    q = rng.uniform([-0.6, -0.6, -0.3], [0.6, 0.6, 0.3], (100000, 3)).astype(np.float32).astype(np.float64)
    cells = [(4096, 2673), (4096 + 4086, 2673 + 2664)]
    cell_local = lambda P, cell: F.distance(P, cell=cell)              # noqa: E731
    err, tol, f = _far_cell_disagreement(mi, F, q, cells, cell_local)
    assert (np.abs(f) < 0.2 * stiff.fibre_r).sum() > 5000          # many points near a surface
    assert err <= tol, (err, tol)
    n = len(q)
    idx = []
    for j, i in cells:
        cell = mi.Point2i(mi.Int32(np.full(n, j, np.int32)), mi.Int32(np.full(n, i, np.int32)))
        idx.append(np.array(F.surface(pts(mi, q), cell)[2]).astype(np.int64))
    warp = idx[0] < 8192
    assert warp.any() and (~warp).any()
    assert np.all(idx[1][warp] - idx[0][warp] == 4086) and np.all(idx[1][~warp] - idx[0][~warp] == 2664)
    # at the centre the cell-local field is the fabric-frame field (to float32 there)
    p0 = np.array(F.distance(F.from_cell(pts(mi, q), mi.Point2i(4096, 2673))), np.float64)
    assert np.abs(p0 - f).max() <= 64.0 * tol, np.abs(p0 - f).max()
    # planted defect: absolute coordinates restored
    absolute = lambda P, cell: F.distance(F.from_cell(P, cell))     # noqa: E731
    err_abs, _, _ = _far_cell_disagreement(mi, F, q, cells, absolute)
    assert err_abs > 100.0 * tol, (err_abs, tol)


# ------------------------------------------------------------------------------------------------
# Pattern textures


@pytest.mark.parametrize("bits", [1, 2, 4, 8])
def test_packed_grid_round_trip(bits):
    rng = np.random.default_rng(bits)
    codes = rng.integers(0, 1 << bits, (37, 53)).astype(np.uint8)
    g = PackedGrid.pack(codes, bits)
    assert g.words.dtype == np.uint32 and g.words.size == -(-codes.size * bits // 32)
    assert np.array_equal(g.unpack(), codes)
    i, j = rng.integers(0, 37, 100), rng.integers(0, 53, 100)
    assert np.array_equal(g.lookup(i, j), codes[i, j])


def test_espolin_pattern_matches_the_technique_data():
    shape = (20, 30)
    a = disk(shape, 9.5, 8.0, 6.0) & ~disk(shape, 9.5, 8.0, 2.0)
    b = disk(shape, 9.5, 23.0, 5.0)                          # disjoint from a, same rows: a second slot
    pat = build_pattern(shape, technique="espolin", zones=[(Zone("a", 1), a), (Zone("b", 2), b)])
    ref = espolin([a, b])
    lb = pat.label_bits
    seen_face = np.zeros((2,) + shape, bool)
    seen_tie = np.zeros((2,) + shape, bool)
    present = np.zeros((2,) + shape, bool)
    for s in pat.slots:
        c = s.unpack()
        for k in range(2):
            mine = (c & ((1 << lb) - 1)) == k + 1
            present[k] |= mine
            seen_face[k] |= mine & ((c >> lb) == STATE_FACE)
            seen_tie[k] |= mine & ((c >> lb) == STATE_TIE_FACE)
    for k in range(2):
        assert np.array_equal(present[k], ref[k].present)
        assert np.array_equal(seen_face[k], ref[k].face)
        assert np.array_equal(seen_tie[k], ref[k].tie)
    assert len(pat.slots) == 1                               # the runs of a and b never overlap
    g = pat.ground.unpack()
    assert np.array_equal((g >> 1) == 1, ref[0].tie | ref[1].tie)


def test_overlapping_runs_get_their_own_slots():
    shape = (6, 20)
    a = np.zeros(shape, bool)
    a[:, 2] = a[:, 15] = True                                # run 2..15 on every row
    b = np.zeros(shape, bool)
    b[:, 6:9] = True                                         # inside a's run
    c = np.zeros(shape, bool)
    c[:, 17:19] = True                                       # after a's run: shares slot 0
    pat = build_pattern(shape, technique="espolin", zones=[(Zone("a", 1), a), (Zone("b", 1), b), (Zone("c", 1), c)])
    assert len(pat.slots) == 2
    labels = [s.unpack() & ((1 << pat.label_bits) - 1) for s in pat.slots]
    assert np.all(labels[0][:, 2:16] == 1) and np.all(labels[1][:, 6:9] == 2) and np.all(labels[0][:, 17:19] == 3)


def test_lampas_pattern_matches_the_technique_data():
    """With a binding warp no main end ties the pattern wefts: the slots hold face / back only, as
    the technique data's ``face``, and the ground has no tie bits."""
    shape = (12, 16)
    z = disk(shape, 5.5, 7.5, 4.0)
    pat = build_pattern(shape, technique="lampas", zones=[(Zone("p", 1), z)])
    ref = lampas([z], ratio=4, offset=1)[0]
    c = pat.slots[0].unpack()
    st = c >> pat.label_bits
    assert np.all((c & 1) == 1)                              # continuous: present everywhere
    assert np.array_equal(st == STATE_FACE, ref.face)
    assert set(np.unique(st).tolist()) == {0, 1}             # no tie states
    assert not pat.face_ties and not pat.back_ties and pat.ground is None
    assert pat.options["pick_position"] == "between"


# ------------------------------------------------------------------------------------------------
# Plain data and compile-out


def test_to_dict_is_complete_plain_data():
    d = espolin_desc()
    data = json.loads(json.dumps(d.to_dict()))
    for k in ("count", "spacing", "yarns", "offset", "visible", "crimp", "compression", "z_offset"):
        assert k in data["warp"] and k in data["weft"]
    p = data["pattern"]
    assert p["technique"] == "espolin" and len(p["slots"]) == len(d.pattern.slots)
    for s, grid in zip(p["slots"], d.pattern.slots):
        g = PackedGrid(tuple(s["shape"]), s["bits"], np.array(s["words"], np.uint32))
        assert np.array_equal(g.unpack(), grid.unpack())
    assert set(data["levels"]) >= {"zone_face", "zone_tie_face", "warp_tie_face", "zone_back"}


def kernels(mi, desc):
    """The kernels Dr.Jit launches to evaluate the field of ``desc``: (operation count, hashes)."""
    import drjit as dr
    F = FabricField(desc)
    p = mi.Point3f(dr.linspace(mi.Float, -1, 1, 1000), 0.1, 0.05)
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        dr.kernel_history()
        dr.eval(F.distance(p))
        hist = dr.kernel_history()
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)
    return sum(k["operation_count"] for k in hist), tuple(str(k["hash"]) for k in hist)


def op_count(mi, desc):
    return kernels(mi, desc)[0]


def test_absent_features_generate_no_code(mi):
    W = weave_unit("twill")
    base = kernels(mi, FabricDescription((TWISTED,), Layer(4, 0.5, (0,)), Layer(4, 0.5, (0,)), weave=W, crimp=0.1))
    neutral = kernels(mi, FabricDescription((TWISTED,), Layer(4, 0.5, (0,), crimp=0.1, compression=0.0, z_offset=0.0),
                                            Layer(4, 0.5, (0,)), weave=W, crimp=0.1))
    assert neutral == base                      # the same kernel, not just as many operations
    # the control: a layer that is compressed compiles another kernel (compression replaces the
    # local crimp-curvature bound, so the operation count alone need not change)
    pressed = kernels(mi, FabricDescription((TWISTED,), Layer(4, 0.5, (0,), compression=0.2), Layer(4, 0.5, (0,)),
                                            weave=W, crimp=0.1))
    assert pressed[1] != base[1]
    # a background mask without any figure is no damask: no pattern texture, no code
    assert build_pattern((4, 4), technique="damask", background=np.ones((4, 4), bool)).ground is None
    # two yarn types equal in geometry share one field
    other = YarnType(**(TWISTED.to_dict() | {"name": "z", "bsdf": 1}))
    two = op_count(mi, FabricDescription((TWISTED, other), Layer(4, 0.5, (0, 1)), Layer(4, 0.5, (0,)), weave=W,
                                         crimp=0.1))
    assert two < base[0] + 0.1 * base[0]


@pytest.mark.parametrize("neutral", [{"compression": 0.0}, {"warp.z_offset": 0.0}, {"technique": "none"},
                                     {"weft.crimp": 0.12}, {"weave_convention": "virtual_loom"}])
def test_neutral_declaration_renders_identically(mi, neutral):
    def render(extra):
        xml = scene_xml(fabric_xml({"crimp": 0.12} | extra), res=(20, 20), spp=2, origin="0, -1.5, 2")
        return np.array(mi.render(mi.load_string(xml), seed=1))
    a, b = render({}), render(neutral)
    assert np.array_equal(a, b) and a[..., :3].mean() > 0.01


def test_split_components_gives_each_motif_its_own_weft():
    shape = (8, 20)
    m = np.zeros(shape, bool)
    m[2:6, 2:6] = True
    m[2:6, 13:18] = True
    whole = build_pattern(shape, technique="espolin", zones=[(Zone("z", 1), m)])
    split = build_pattern(shape, technique="espolin", zones=[(Zone("z", 1), m)], options={"split_components": True})
    assert [z.name for z in whole.zones] == ["z"] and [z.name for z in split.zones] == ["z#0", "z#1"]
    lw = whole.slots[0].unpack() & 1
    assert lw[3, 6:13].all()                                 # one weft: a back pass between the motifs
    ls = split.slots[0].unpack() & ((1 << split.label_bits) - 1)
    assert not ls[3, 6:13].any() and (ls[3, 2:6] == 1).all() and (ls[3, 13:18] == 2).all()
