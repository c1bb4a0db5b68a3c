"""``mitsuba-fabric convergence``: error against time and the tracer-settings sweep (small runs)."""
from __future__ import annotations

import csv
import json

import pytest


from mitsuba_fabric.jobs.reference import catalog as C
from mitsuba_fabric.jobs.reference import convergence as CV
from mitsuba_fabric.jobs.reference.scene_edit import SceneDoc

ENTRY = {e.name: e for e in C.load_catalog()}["yarn_closeup_direct"]


def test_convergence_small(mi, tmp_path):
    doc = SceneDoc(ENTRY.path)
    res = (32, 24)
    ref, var, _, _ = CV.render_reference(doc, res, 256, passes=16)
    s = CV.convergence(doc, "t", ref_rgb=ref, ref_var=var, resolution=res, max_spp=16, out_dir=tmp_path,
                       ref_spp=256, log=lambda *_: None)
    rows = list(csv.DictReader(open(tmp_path / "t_convergence.csv")))
    assert [int(r["spp"]) for r in rows] == [1, 2, 4, 8, 16]
    assert (tmp_path / "t_convergence.png").stat().st_size > 1000
    assert json.loads((tmp_path / "t_convergence.json").read_text())["rows"][0]["spp"] == 1
    # Monte Carlo: relMSE ~ 1 / spp  (slope -1 against spp; a loose band for 5 noisy points)
    assert -1.5 < s["slope_relmse_corrected_vs_spp"] < -0.6, s
    assert float(rows[-1]["relmse"]) < float(rows[0]["relmse"])
    # the time axis is the wall time of each whole render: it grows with spp, not by construction
    assert all(float(r["seconds"]) > 0 for r in rows) and "compile_seconds" in rows[0]
    assert s["time_axis"].startswith("wall time of one whole render")


def test_convergence_reference_must_have_16x_the_spp(mi):
    doc = SceneDoc(ENTRY.path)
    with pytest.raises(Exception, match="needs >= 256"):
        CV.convergence(doc, "t", ref_rgb=None, ref_var=None, resolution=(8, 6), max_spp=16, ref_spp=64)


def test_points_below_the_noise_are_listed_not_dropped():
    rows = [{"spp": 1, "seconds": 1.0, "v": 0.1}, {"spp": 2, "seconds": 2.0, "v": 0.05},
            {"spp": 4, "seconds": 4.0, "v": -1e-4}]
    slope, excluded = CV._fit_with_exclusions(rows, "seconds", "v")
    assert slope == pytest.approx(-1.0)
    assert [x["spp"] for x in excluded] == [4] and "below the reference's noise" in excluded[0]["reason"]


def test_sweep_a_starved_sphere_budget_keeps_the_geometry(mi, tmp_path):
    """max_steps = 3 formerly shaded rays where they stopped (coverage and normals changed); the sign
    march that takes over from a spent budget now gives the same geometry as the default."""
    doc = SceneDoc(ENTRY.path)
    s = CV.sweep(doc, "t", resolution=(24, 18), spp=2, passes=2, ref_spp=16, out_dir=tmp_path,
                 params={"max_steps": [3]}, log=lambda *_: None)
    by = {r["setting"]: r for r in s["rows"]}
    assert by["default"]["missed_px"] == 0.0
    starved = by["max_steps=3"]
    assert starved["coverage_iou"] >= 0.99 and starved["missed_px"] == 0.0, starved
    assert starved["normal_deg_p95"] < 1.0, starved
    assert (tmp_path / "t_sweep.csv").is_file()


@pytest.mark.parametrize("seed", [12, 15, 16])
def test_sweep_verdict_is_the_oracles(mi, tmp_path, seed):
    """The sweep's Z-test verdict is the one ``compare`` gives (robust candidate variance): honest
    default renders pass at 8 and 16 spp against the exact-geometry reference, a 0.5-pixel
    footprint (yarns grown at silhouettes) fails. With each setting's own 8-pass variance (the
    verdict before), these seeds' honest renders failed at 8 spp."""
    doc = SceneDoc(ENTRY.path)
    s = CV.sweep(doc, "t", resolution=(32, 24), spp=16, seed=seed, out_dir=tmp_path,
                 params={"footprint": [0.5]}, log=lambda *_: None)
    verdicts = {(r["setting"], r["spp"]): r["ztest_passed"] for r in s["rows"]}
    assert verdicts == {("default", 8): True, ("default", 16): True,
                        ("footprint=0.5", 8): False, ("footprint=0.5", 16): False}, verdicts
