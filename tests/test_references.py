"""Reference images and regression checks.

Fast (CI) part: the catalogue and the committed reference files; for every reference scene a
low-spp re-render of its CI crop passes the multi-scale Z-test + AOV checks against the committed
reference; every planted defect is flagged; a few reseeded honest renders give at most one false
alarm. ``-m slow``: the same on full frames, every defect on every scene, and the 20-trial
false-alarm rate.
"""
from __future__ import annotations

import json
import re

import numpy as np
import pytest

from mitsuba_fabric.jobs.reference import catalog as C
from mitsuba_fabric.jobs.reference import regression as RG
from mitsuba_fabric.jobs.reference.scene_edit import SceneDoc

ENTRIES = C.load_catalog()
BY_NAME = {e.name: e for e in ENTRIES}
LAYERS = ("rgb", "variance", "depth", "normal", "yarn_index", "component", "sdf_steps")


def _stale_note(entry):
    try:
        _, meta = C.read_reference(entry)
    except Exception as e:   # noqa: BLE001
        return str(e)
    why = C.stale_reasons(entry, meta)
    return ("reference may be stale (" + "; ".join(why) + "): run `mitsuba-fabric references --only "
            f"{entry.name}`") if why else ""


# --------------------------------------------------------------------------------------------
# Catalogue and files (no rendering)
# --------------------------------------------------------------------------------------------
def test_catalogue_covers_the_required_scenes():
    assert len(ENTRIES) >= 6
    kinds = {e.name for e in ENTRIES}
    for needed in ("yarn_closeup", "metal_thread", "plain_swatch", "satin_damask", "large_fabric", "exploded"):
        assert needed in kinds
    assert sum(e.lighting == "direct" for e in ENTRIES) >= 3
    for e in ENTRIES:
        text = e.path.read_text()
        assert re.search(rf'<!--\s*Reference scene "{e.name}":.{{80,}}?-->', text, re.S), \
            f"{e.path.name}: no comment saying what the scene exercises"
        assert e.seed >= C.REFERENCE_SEED_MIN
        assert 'rfilter type="box"' in text, f"{e.path.name}: the pooled Z-test needs a box filter"
        if e.lighting == "direct":
            assert re.search(r'name="max_depth" value="2"', text)
            assert re.search(r'emitter type="(point|spot|directional)"', text)


@pytest.mark.parametrize("entry", ENTRIES, ids=[e.name for e in ENTRIES])
def test_reference_file(entry):
    layers, meta = C.read_reference(entry)
    for k in LAYERS:
        assert k in layers, f"{entry.name}: layer {k} missing"
    w, h = entry.resolution
    assert layers["rgb"].shape[:2] == (h, w)
    assert np.isfinite(layers["rgb"]).all() and np.isfinite(layers["variance"]).all()
    assert (layers["variance"] >= 0).all()
    assert layers["variance"].dtype == np.float32
    assert (layers["component"] > 0).any(), "no fabric visible"
    for key in ("spp", "seed", "resolution", "variant", "mitsuba", "drjit", "mitsuba_fabric", "wall_seconds",
                "variance_dof", "scene_sha256", "renderer_sources_sha256"):
        assert key in meta, key
    assert meta["spp"] == entry.spp and meta["passes"] == entry.passes and meta["seed"] == entry.seed
    assert meta["variance_dof"] == entry.passes - 1
    assert int(layers.metadata["variance_dof"]) == entry.passes - 1
    assert meta["scene_sha256"] == entry.scene_sha256(), \
        f"{entry.path.name} changed since its reference was rendered: run mitsuba-fabric references --only {entry.name}"


def test_reference_total_size():
    index = json.loads((C.DEFAULT_OUT / "index.json").read_text())
    total = sum(p.stat().st_size for p in C.DEFAULT_OUT.iterdir() if p.is_file())
    # the budget the project sets for the committed reference set (64 MB)
    assert total <= 64 * 10 ** 6, f"reference images take {total / 1e6:.1f} MB"
    assert {r["name"] for r in index["references"]} >= {e.name for e in ENTRIES}


def _ci_power(entry, layers=None, meta=None):
    from mitsuba_fabric.jobs.reference import oracle_validation as OV
    if layers is None:
        layers, meta = C.read_reference(entry)
    crop = entry.check.crop or (0, 0, *entry.resolution)
    spp = entry.check.crop_spp
    return OV.colour_shift_power(layers, meta, crop, spp, min(RG.CANDIDATE_PASSES, spp)), OV.POWER_MARGIN


@pytest.mark.parametrize("entry", ENTRIES, ids=[e.name for e in ENTRIES])
def test_ci_crop_can_see_a_5_percent_colour_shift(entry):
    """Without rendering: the CI re-render's crop and spp give the weakest planted defect (a 5 %
    shift of one channel) an expected |z| above its critical value by the power margin, from the
    committed reference's mean and variance (the power estimate of docs/validation.md)."""
    p, margin = _ci_power(entry)
    assert p["margin"] >= margin, (f"{entry.name}: CI crop {list(entry.check.crop or ())} at "
                                   f"{entry.check.crop_spp} spp: expected |z| {p['z']:.1f} vs critical "
                                   f"{p['crit']:.1f} (margin {p['margin']:.2f} < {margin}): raise check.crop or crop_spp")


def test_power_check_fails_for_a_noisier_reference():
    """The gate above can fail: the same crop against a reference with 100 x its variance."""
    entry = BY_NAME["plain_swatch_direct"]
    layers, meta = C.read_reference(entry)
    noisy = dict(layers) | {"variance": np.asarray(layers["variance"]) * 100.0}
    p, margin = _ci_power(entry, noisy, meta)
    assert p["margin"] < margin


# --------------------------------------------------------------------------------------------
# Honest re-renders and planted defects (CI crops)
# --------------------------------------------------------------------------------------------
#: Honest re-renders left to the slow run: lampas_section costs about a minute with a cold kernel
#: cache (a 160 x 160 crop of the lampas); its clip plane is re-rendered in espolin_section and its
#: technique in lampas, both in the fast suite.
SLOW_RERENDERS = {"lampas_section"}


@pytest.mark.parametrize("entry", [pytest.param(e, marks=pytest.mark.slow) if e.name in SLOW_RERENDERS else e
                                   for e in ENTRIES], ids=[e.name for e in ENTRIES])
def test_honest_rerender_passes(mi, entry):
    r = RG.honest_check(entry, seed=11)
    assert r["passed"], (f"{entry.name}: honest re-render flagged by {RG.flagged_by(r)}; "
                         f"{RG.summary_line(r['ztest'])}. {_stale_note(entry)}")


def _first_scene(defect):
    return BY_NAME[defect.scenes[0]]


@pytest.mark.parametrize("name", list(RG.DEFECTS))
def test_planted_defect_is_flagged(mi, name):
    d = RG.DEFECTS[name]
    r = RG.defect_check(d, _first_scene(d), seed=12)
    assert r["flagged"], f"{name} on {d.scenes[0]} not flagged: {RG.summary_line(r['ztest'])}"
    # the image test alone must see it too (a port need not deliver AOVs)
    assert not r["ztest"]["passed"], f"{name}: only the AOV checks flagged it ({r['flagged_by']})"


def _hardest_scene(defect):
    """The catalogue scene the defect can change whose CI check has the least power (the smallest
    margin for the 5 % shift: the noisiest reference and candidate)."""
    return min((e for e in ENTRIES if RG.applicable(defect, e)), key=lambda e: _ci_power(e)[0]["margin"])


@pytest.mark.parametrize("name", list(RG.DEFECTS))
def test_planted_defect_is_flagged_on_its_hardest_scene(mi, name):
    d = RG.DEFECTS[name]
    entry = _hardest_scene(d)
    r = RG.defect_check(d, entry, seed=13)
    assert r["flagged"], f"{name} on {entry.name} not flagged: {RG.summary_line(r['ztest'])}"
    assert not r["ztest"]["passed"], f"{name} on {entry.name}: only the AOV checks flagged it ({r['flagged_by']})"


def test_few_reseeded_honest_renders_rarely_fail(mi):
    fa = RG.false_alarm_rate([BY_NAME["metal_thread_direct"], BY_NAME["satin_damask_direct"]], trials=2, seed0=21)
    assert fa["failed"] <= 1, fa


def test_defect_edits_change_the_scene():
    """The planted scene defects do what they say (XML level)."""
    doc = SceneDoc(BY_NAME["metal_thread"].path)
    flipped = doc.copy().flip_twist()
    p0 = SceneDoc.fabric_params(doc.fabrics()[0])
    p1 = SceneDoc.fabric_params(flipped.fabrics()[0])
    for k in ("gilt.fibre_twist", "gilt.cover_twist"):
        assert float(p1[k].get("value")) == -float(p0[k].get("value"))
    removed = doc.copy().remove_cover()
    assert not any(k.startswith("gilt.cover") for k in SceneDoc.fabric_params(removed.fabrics()[0]))
    sw = SceneDoc(BY_NAME["plain_swatch"].path).swap_radii()
    p = SceneDoc.fabric_params(sw.fabrics()[0])
    assert p["warp_silk.radius_width"].get("value") == "0.12" and p["warp_silk.radius_height"].get("value") == "0.22"
    sd = SceneDoc(BY_NAME["satin_damask"].path)
    W = sd.weave_matrix(sd.fabrics()[0])
    shifted = sd.copy().shift_weave(1)
    assert np.array_equal(shifted.weave_matrix(shifted.fabrics()[0]), np.roll(W, 1, axis=1))
    with pytest.raises(Exception):
        SceneDoc(BY_NAME["plain_swatch"].path).remove_cover()


def test_half_pixel_shift_is_half_a_pixel(mi):
    """Two half-pixel shifts = the AOVs rolled by exactly one pixel (principal-point units)."""
    from mitsuba_fabric.jobs import render as R
    e = BY_NAME["large_fabric"]
    base = SceneDoc(e.path).set_resolution(64, 48)
    a = R.pixel_centre_aovs(base.copy().load())["depth"]
    b = R.pixel_centre_aovs(base.copy().shift_camera(1.0, 0.0).load())["depth"]
    c = R.pixel_centre_aovs(base.copy().shift_camera(0.5, 0.0).load())["depth"]
    inner = (slice(4, -4), slice(4, -4))
    assert np.abs(np.roll(a, -1, axis=1) - b)[inner].max() < 1e-3 * a.max()
    half = np.abs(c - a)[inner].mean()
    assert 0.2 * np.abs(b - a)[inner].mean() < half < 0.8 * np.abs(b - a)[inner].mean()


# --------------------------------------------------------------------------------------------
# Slow: full frames, all defects on all scenes, the false-alarm rate
# --------------------------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("entry", ENTRIES, ids=[e.name for e in ENTRIES])
def test_honest_full_frame_passes(mi, entry):
    r = RG.honest_check(entry, full=True, seed=31)
    assert r["passed"], f"{entry.name}: {RG.flagged_by(r)} {RG.summary_line(r['ztest'])}. {_stale_note(entry)}"


@pytest.mark.slow
@pytest.mark.parametrize("name", list(RG.DEFECTS))
def test_planted_defect_flagged_full_frame(mi, name):
    """Every defect on each of its scenes, full frame at check.spp."""
    d = RG.DEFECTS[name]
    missed = [s for s in d.scenes if not RG.defect_check(d, BY_NAME[s], full=True, seed=32)["flagged"]]
    assert not missed, f"{name} not flagged on {missed}"


@pytest.mark.slow
def test_false_alarm_rate_50_trials_per_scene_and_every_defect(mi):
    """The oracle's own validation (docs/validation.md, "Oracle: false alarms and planted
    defects"): 50 honest re-renders per scene fail at most the binomial 95 % quantile for alpha,
    and every planted defect is flagged on every scene it changes, at settings chosen from the
    power estimate."""
    from mitsuba_fabric.jobs.reference import oracle_validation as OV
    results = [OV.study_scene(e, i, trials=50) for i, e in enumerate(ENTRIES)]
    s = OV.summarise(results, 0.01)
    assert s["fa_passed"], [(r["scene"], r["false_alarms"]["failures"]) for r in results]
    assert s["defects_passed"], s["missed"]


def test_binomial_allowance():
    from mitsuba_fabric.jobs.reference.oracle_validation import binomial_upper
    assert binomial_upper(50, 0.01) == 2          # P[X <= 2] = 0.986 for Binomial(50, 0.01)
    assert binomial_upper(100, 0.0) == 0
    assert binomial_upper(10, 0.5) == 8


def test_validation_section_is_replaced_not_duplicated(tmp_path):
    from mitsuba_fabric.jobs.reference.oracle_validation import write_section
    f = tmp_path / "v.md"
    f.write_text("# V\n\n## A\n\nold a\n\n## B\n\nb\n")
    write_section(f, "## A\n\nnew a\n", "A")
    write_section(f, "## C\n\nc\n", "C")
    text = f.read_text()
    assert text.count("## A") == 1 and "new a" in text and "old a" not in text and "## B\n\nb" in text
    assert text.rstrip().endswith("c")


# --------------------------------------------------------------------------------------------
# The oracle study's power estimate and report parts (no rendering)
# --------------------------------------------------------------------------------------------
def _synthetic_reference(rng, h=48, w=48, spp_r=32, rel_sigma=0.8, passes_r=32):
    """A reference of spp_r samples whose pixels' per-sample sigma is rel_sigma x mean (varied)."""
    mu = rng.uniform(0.05, 0.5, (h, w, 3))
    sigma = rel_sigma * mu * rng.uniform(0.5, 1.5, (h, w, 1))
    v_true = sigma ** 2 / spp_r
    r = mu + rng.normal(size=mu.shape) * np.sqrt(v_true)
    v = v_true * rng.chisquare(passes_r - 1, mu.shape) / (passes_r - 1)
    return mu, sigma, {"rgb": r, "variance": v}, {"spp": spp_r, "variance_dof": passes_r - 1}


def _measured_image_z(rng, mu, sigma, ref, meta, spp, passes, shift=0.05):
    """The oracle's image-scale |z| for an honest candidate with the red channel x (1 + shift)."""
    from mitsuba_fabric.oracle.multiscale import model_ztest
    n = spp // passes
    pass_means = mu + rng.normal(size=(passes,) + mu.shape) * sigma / np.sqrt(n)
    c = pass_means.mean(0)
    own = pass_means.var(0, ddof=1) / passes
    gain = np.array([1.0 + shift, 1.0, 1.0])
    res = model_ztest(c * gain, ref["rgb"], ref["variance"], meta["variance_dof"], mode="robust",
                      reference_spp=meta["spp"], candidate_spp=spp, own_variance=own * gain ** 2,
                      own_dof=passes - 1, scales=(0,))
    return res["scales"][0]["max_abs_z"]


def test_robust_inflation_matches_a_simulation():
    from mitsuba_fabric.jobs.reference.oracle_validation import robust_inflation
    rng = np.random.default_rng(3)
    for p in (2, 4, 8):
        own = rng.chisquare(p - 1, 400_000) / (p - 1)
        ref = rng.chisquare(31, 400_000) / 31
        assert robust_inflation(p) == pytest.approx(np.maximum(1.0, own).mean(), rel=0.01)
        assert robust_inflation(p, 31, 1.1025) == pytest.approx(np.maximum(ref, 1.1025 * own).mean(), rel=0.01)
    assert robust_inflation(1) == 1.0


@pytest.mark.parametrize("spp,passes", [(16, 8), (32, 8), (4, 4)])
def test_colour_shift_power_predicts_the_oracles_z(spp, passes, monkeypatch):
    """The power estimate that chooses the study's crop and spp agrees with the z the oracle
    measures on simulated honest candidates with the 5 % shift; with the candidate's variance
    left out of the estimate (a planted defect) it does not."""
    from mitsuba_fabric.jobs.reference import oracle_validation as OV
    rng = np.random.default_rng(11)
    measured, pred, refs = [], [], []
    for _ in range(120):       # a new reference each time: its own error is part of the z's spread
        mu, sigma, ref, meta = _synthetic_reference(rng, h=24, w=24, rel_sigma=0.4)
        crop = (0, 0, mu.shape[1], mu.shape[0])
        measured.append(_measured_image_z(rng, mu, sigma, ref, meta, spp, passes))
        pred.append(OV.colour_shift_power(ref, meta, crop, spp, passes, scales=(0,))["image_z"])
        refs.append((ref, meta, crop))
    assert np.mean(pred) == pytest.approx(np.mean(measured), rel=0.05), (np.mean(pred), np.mean(measured))
    monkeypatch.setattr(OV, "robust_inflation", lambda *a: 0.0)     # reference noise only
    wrong = [OV.colour_shift_power(ref, meta, crop, spp, passes, scales=(0,))["image_z"]
             for ref, meta, crop in refs[:20]]
    assert np.mean(wrong) > 1.15 * np.mean(measured)


def test_detection_settings_take_a_larger_crop_for_a_noisier_reference():
    from types import SimpleNamespace

    from mitsuba_fabric.jobs.reference import oracle_validation as OV
    entry = SimpleNamespace(resolution=(128, 96), check=SimpleNamespace(crop=(40, 24, 48, 48)))
    rng = np.random.default_rng(5)
    sizes = []
    for rel in (0.3, 1.2, 1.6):           # the CI window, then two larger squares that contain it
        _, _, ref, meta = _synthetic_reference(rng, h=96, w=128, rel_sigma=rel)
        st = OV.detection_settings(entry, ref, meta)
        sizes.append(st["crop"][2] * st["crop"][3] * st["spp"])
        if st["reached"]:
            assert st["power"]["margin"] >= OV.POWER_MARGIN
        assert st["spp"] in (OV.DETECT_SPP, meta["spp"]) and st["passes"] == min(st["spp"], OV.MAX_PASSES)
    assert sizes[0] < sizes[1] < sizes[2]
    # a reference too noisy for any setting: the most powerful one, marked as short of the target
    _, _, ref, meta = _synthetic_reference(rng, h=96, w=128, rel_sigma=8.0)
    st = OV.detection_settings(entry, ref, meta)
    assert not st["reached"] and st["crop"] == (0, 0, 128, 96) and st["spp"] == 32


def test_detection_windows_contain_the_ci_window():
    """Every window the study may choose holds the catalogue's CI window, which is placed on what a
    scene is about. Planted: the 32 x 32 window centred in default's CI window, where the removed
    metal cover leaves no trace (max |z| 3.8 at 32 spp), is not among them."""
    from mitsuba_fabric.jobs.reference import oracle_validation as OV
    for entry in ENTRIES:
        windows = OV.detection_windows(entry)
        assert windows[0] == entry.check.crop and windows[-1] == (0, 0, *entry.resolution), entry.name
        assert all(OV.contains(w, entry.check.crop) for w in windows), (entry.name, windows)
        assert [w[2] * w[3] for w in windows] == sorted(w[2] * w[3] for w in windows), entry.name
    small = OV.validation_crop(BY_NAME["default"], 32)
    assert not OV.contains(small, BY_NAME["default"].check.crop)
    assert small not in OV.detection_windows(BY_NAME["default"])


@pytest.mark.slow
def test_removed_cover_is_flagged_at_the_studys_settings(mi):
    """cover_removed on default at the window and spp the study chooses is flagged by the image;
    planted: at the 32 x 32 window of the earlier rule it is not."""
    from mitsuba_fabric.jobs.reference import oracle_validation as OV
    entry, d = BY_NAME["default"], RG.DEFECTS["cover_removed"]
    layers, meta = C.read_reference(entry)
    st = OV.detection_settings(entry, layers, meta)
    r = RG.defect_check(d, entry, seed=14, crop=st["crop"], spp=st["spp"], passes=st["passes"])
    assert r["flagged"] and not r["ztest"]["passed"], RG.summary_line(r["ztest"])
    small = RG.defect_check(d, entry, seed=14, crop=OV.validation_crop(entry, 32), spp=st["spp"],
                            passes=st["passes"])
    assert small["ztest"]["passed"], RG.summary_line(small["ztest"])


def _part(scene, command, failures=0, flagged=True):
    fa = {"scene": scene, "crop": [0, 0, 8, 8], "spps": [4, 8, 16, 32], "trials": 4, "failures": failures,
          "per_spp": {"4": [failures, 1]}, "flagged_by": {}, "max_abs_z_median": 3.0, "max_abs_z_max": 4.0,
          "allowed": 0, "trial_seconds_median": 0.5, "first_trial_seconds": 9.0}
    power = {"z": 7.0, "crit": 3.5, "margin": 3.5, "best_scale": "image", "image_z": 7.0}
    d = {"defect": "colour_shift_5pct", "scene": scene, "applicable": True, "flagged": flagged,
         "flagged_by": ["ztest[image]"] if flagged else [], "max_abs_z": 7.2, "max_abs_z_scale": "image",
         "image_z": 7.2, "predicted": power, "coverage_iou": 1.0, "yarn_index_agreement": 1.0, "seconds": 1.0}
    return {"command": command, "commit": "abc", "alpha": 0.01, "seconds": 60.0, "skipped": [],
            "results": [{"scene": scene, "false_alarms": fa, "defects": [d],
                         "settings": {"crop": [0, 0, 8, 8], "spp": 16, "passes": 8, "reached": True,
                                      "power": power, "reference_spp": 32}}]}


def test_report_parts_merge_in_catalogue_order_and_a_miss_fails():
    from mitsuba_fabric.jobs.reference import oracle_validation as OV
    names = [e.name for e in ENTRIES]
    a, b = _part(names[1], "part a"), _part(names[0], "part b")
    results, skipped = OV.merge_parts([a, b], names[:2])
    assert [r["scene"] for r in results] == names[:2] and not skipped
    text = OV.markdown(results, skipped, alpha=0.01, parts=[a, b])
    assert "`part a`" in text and "`part b`" in text and "not measured" not in text
    _, skipped = OV.merge_parts([a, b], names)            # the rest of the catalogue: listed as not measured
    assert [s["scene"] for s in skipped] == names[2:]
    assert "**PASS**" in text and "**2 / 2**" in text and "image alone (the Z-test, without the AOV checks): **2 / 2**" in text
    assert "AOVs: **PASS**" in text
    # a defect only the AOV checks saw is named (a port without AOVs would pass it)
    aov = _part(names[0], "c")
    aov["results"][0]["defects"][0]["flagged_by"] = ["aov:coverage_iou"]
    results, skipped = OV.merge_parts([a, aov], names[:2])
    s = OV.summarise(results, 0.01)
    assert s["defects_passed"] and s["by_image"] == 1 and s["aov_only"] == [("colour_shift_5pct", names[0])]
    text = OV.markdown(results, skipped, alpha=0.01, parts=[a, aov])
    assert f"by the AOV checks only: colour_shift_5pct on {names[0]}" in text
    assert s["not_retried"] == [("colour_shift_5pct", names[0])] and "not tried at the full frame" in text
    assert not s["image_passed"] and "AOVs: **FAIL**" in text
    # retried on the full frame and still missed there by the image
    aov["results"][0]["defects"][0]["full_frame"] = dict(aov["results"][0]["defects"][0])
    s = OV.summarise(OV.merge_parts([a, aov], names[:2])[0], 0.01)
    assert s["not_by_image"] == [("colour_shift_5pct", names[0])] and not s["image_passed"]
    assert "not by the image even there" in OV.markdown(*OV.merge_parts([a, aov], names[:2]), alpha=0.01,
                                                        parts=[a, aov])
    # ... and one the image flags at the full frame is named as such
    aov["results"][0]["defects"][0]["full_frame"] = dict(aov["results"][0]["defects"][0], flagged_by=["ztest[1x1]"])
    s = OV.summarise(OV.merge_parts([a, aov], names[:2])[0], 0.01)
    assert s["by_image_full_frame"] == [("colour_shift_5pct", names[0])] and not s["not_by_image"]
    assert s["image_passed"]
    assert f"the image flags colour_shift_5pct on {names[0]}" in OV.markdown(*OV.merge_parts([a, aov], names[:2]),
                                                                             alpha=0.01, parts=[a, aov])
    with pytest.raises(ValueError, match="two parts"):
        OV.merge_parts([a, _part(names[1], "again")], names)
    s = OV.summarise(OV.merge_parts([a, _part(names[0], "b", failures=3, flagged=False)], names)[0], 0.01)
    assert not s["defects_passed"] and s["missed"] == [("colour_shift_5pct", names[0])]
    assert s["scenes_over_allowance"] == [names[0]] and not s["fa_passed"]


def test_a_full_frame_retry_checks_the_frames_window_and_makes_a_row(monkeypatch):
    """The study's retry of a defect the image missed: the whole frame as the window (a crop the
    row can record), at the detection spp and seed."""
    from mitsuba_fabric.jobs.reference import oracle_validation as OV
    seen = {}

    def fake_check(defect, entry, ref_dir, **kw):
        seen.update(kw)
        scales = [{"label": "1x1", "max_abs_z": 6.0, "passed": False}]
        return {"scene": entry.name, "flagged": True, "flagged_by": ["ztest[1x1]"], "ztest": {"scales": scales,
                "passed": False}, "aov": None, "seconds": 1.0, "spp": kw["spp"], "crop": kw["crop"]}
    monkeypatch.setattr(RG, "check_images", None)            # nothing renders or compares here
    monkeypatch.setattr(RG, "defect_check", fake_check)
    layers = {"rgb": np.zeros((30, 40, 3))}
    r = OV.full_frame_check(RG.DEFECTS["half_pixel_shift"], ENTRIES[0], layers, seed=7, spp=16, passes=8)
    assert seen["crop"] == (0, 0, 40, 30) and seen["seed"] == 7 and seen["spp"] == 16
    row = OV._defect_row("half_pixel_shift", r)
    assert row["crop"] == [0, 0, 40, 30] and OV.by_image(row)


def test_independent_references_are_other_renders_of_the_window(mi):
    """The false-alarm trials' extra references: the window re-rendered at the catalogue's spp
    and passes with other seeds, the rest of the frame the committed reference's; an honest one
    agrees with the committed reference. Planted: a reference 15 % too bright is reported as
    differing, and the committed reference's own seed (which would repeat its error) is refused.
    (The window is 8 x 8 pixels at the reference's 64 spp: a 5 % shift gives an image-scale |z|
    of about 3.4 against a critical value of 3.45, measured 3.52 and 3.26 for two renderers'
    random numbers, so it is flagged about half the time; 15 % gives about 10.)"""
    from mitsuba_fabric.jobs.reference import oracle_validation as OV
    from mitsuba_fabric.model.errors import FabricError
    entry = BY_NAME["plain_swatch"]
    layers, meta = C.read_reference(entry)
    x, y, w, h = crop = OV.validation_crop(entry, 8)
    cand = RG.Candidate(entry, crop)
    refs, spread = OV.independent_references(entry, cand, layers, meta, 2)
    assert len(refs) == 2 and refs[0][0] is layers and len(spread) == 1
    new = np.asarray(refs[1][0]["rgb"])
    old = np.asarray(layers["rgb"])
    outside = np.ones(old.shape[:2], bool)
    outside[y:y + h, x:x + w] = False
    assert np.array_equal(new[outside], old[outside])
    assert not np.array_equal(new[~outside], old[~outside])
    assert spread[0]["passed"] and spread[0]["seed"] != entry.seed, spread
    with pytest.raises(FabricError, match="committed reference"):
        cand.render_reference(entry.seed)
    honest = cand.render_reference

    def brighter(seed):
        import dataclasses
        r = honest(seed)
        return dataclasses.replace(r, mean=r.mean * 1.15, variance=r.variance * 1.15 ** 2)
    cand.render_reference = brighter
    _, spread = OV.independent_references(entry, cand, layers, meta, 2)
    assert not spread[0]["passed"] and spread[0]["mean_rel_diff"] > 0.12, spread


def test_report_shows_the_false_alarms_per_reference():
    from mitsuba_fabric.jobs.reference import oracle_validation as OV
    a = _part(ENTRIES[0].name, "part a")
    b = _part(ENTRIES[1].name, "part b")
    fa = b["results"][0]["false_alarms"]
    fa |= {"references": 2, "per_reference": [{"failures": 0, "trials": 2, "max_abs_z_median": 3.1},
                                              {"failures": 1, "trials": 2, "max_abs_z_median": 3.9}],
           "reference_spread": [{"seed": 10002, "passed": False, "max_abs_z": 6.5, "mean_rel_diff": 0.012,
                                 "seconds": 3.0}]}
    results, skipped = OV.merge_parts([a, b], [e.name for e in ENTRIES[:2]])
    text = OV.markdown(results, skipped, alpha=0.01, parts=[a, b]).split("### Independent references")[1]
    assert f"| {ENTRIES[0].name} | 1 | (measured before independent references" in text
    assert f"| {ENTRIES[1].name} | 2 | 0: 0/2, 1: 1/2 | 0: 3.10, 1: 3.90 | 1: 6.50 (**FAIL**) | 1.20 % | 3 |" in text


def test_study_trial_seeds_stay_below_the_reference_seeds():
    """Every catalogue scene's 50 false-alarm trials and its defect seed stay below the reference
    seed range (a study of the whole catalogue must not be refused at its last scenes). Planted:
    the former stride of 500 reaches the reference seeds within this catalogue."""
    from mitsuba_fabric.jobs.reference import oracle_validation as OV

    def last_seed(stride):
        return max(OV.SEED0 + stride * (len(ENTRIES) - 1) + 49, OV.DEFECT_SEED + stride * (len(ENTRIES) - 1))
    assert last_seed(OV.SEED_STRIDE) < C.REFERENCE_SEED_MIN and OV.SEED_STRIDE >= 50
    assert last_seed(500) >= C.REFERENCE_SEED_MIN


def test_merge_json_takes_several_parts_after_one_flag(tmp_path):
    """``--merge-json a.json b.json`` (a shell glob) merges both parts, as docs/validation.md says."""
    from mitsuba_fabric.cli import main
    names = [e.name for e in ENTRIES]
    paths = []
    for name, cmd in ((names[0], "a"), (names[1], "b")):
        paths.append(tmp_path / f"{cmd}.json")
        paths[-1].write_text(json.dumps(_part(name, cmd)))
    out = tmp_path / "v.md"
    rc = main(["regression", "--validation-report", str(out), "--merge-json", *map(str, paths)])
    text = out.read_text()
    assert rc == 1 and "`a`" in text and "`b`" in text            # 1: the other scenes are not measured
    assert f"| {names[0]} |" in text and f"| {names[1]} |" in text
