"""Named threshold profiles for ``mitsuba-fabric compare --profile NAME``.

``realtime`` -- judging the GLSL real-time port (one ray per pixel, direct light with
approximations) against a path-traced direct-lighting reference. Geometry is ported exactly, so
its AOV gates are tight; radiance is approximate, so its gates are loose, and the statistical
Z-test (which any approximation fails) is off. Reasons for each number:

``coverage_iou_min = 0.97``
    Both images sample the pixel centre (the reference's AOVs are pixel-centre AOVs) with the
    same field and hit floor; differences are float rounding at silhouettes, a few pixels of a
    12k-pixel image. A yarn one spacing off, a missing cover strip or a swapped R1/R2 changes
    whole rows of silhouettes (>= 5 % of the covered pixels).
``yarn_index_agreement_min = 0.97``
    Same argument: the index changes only where a silhouette moved. A weave shifted by one
    end or a flipped mask swaps which yarn is on top at about half the crossings.
``depth_rel_p95_max = 0.01``
    The default gate: a relative depth error of 1 % is 20-100 hit floors at these scales.
``normal_p95_deg_max = 10``
    The default gate. Normals come from the same gradient; a flipped twist changes fibre
    normals by tens of degrees on every fibre.
``flip_mean_max = 0.2``, ``deltae_mean_max = 6``, ``deltae_p95_max = 25``
    Radiance: one sample per pixel against 512 box-filtered samples (specular highlights of
    fibres alias, silhouettes are not antialiased), ambient light occluded by 8 traced rays and
    an azimuth-averaged albedo. These are the approximations of a real-time shader and may
    change colour by a few CIEDE2000 units on average; encoding sRGB twice raises mid-tones by
    ~20 units everywhere and is caught.
``psnr_min``, ``relmse_max``: off (dominated by the aliased highlights, not informative).

``conformance`` -- judging a port on the conformance scenes (``scenes/conformance/``: point, spot
and directional lights only, direct lighting, no ambient, box filter), which a port can draw
exactly, antialiased (the in-tree port: ``realtime --supersample 4``, 16 pixel-centre samples per
pixel). The radiance gates come from the defects the suite must catch, not from runs of a port:

``channel_ratio_dev_max = 0.025``
    The mean radiance of each channel over the image, candidate / reference, within 2.5 % of 1:
    half the smallest radiometric error the suite must fail, an exposure 5 % off or a 5 % cast in
    one channel (each moves a ratio by 0.05). The other half is the budget of an honest port's
    bias and of the reference's noise; ``tests/test_conformance.py`` requires three standard
    errors of each reference's channel means to stay below a fifth of the gate (without
    rendering).
``highlight_ratio_dev_max = 0.1``, ``highlight_fraction = 0.01``
    The mean luminance over the reference's brightest 1 % of pixels within 10 %: the suite's
    scenes are lit so that their highlights exceed 1.0, where a lost or clipped specular lobe
    shows. The effect of clipping at 1.0 is computed from each reference alone (at least twice
    the gate: tested without rendering); a missing specular lobe or Fresnel term is planted in
    the port (``tests/test_conformance.py``).
``deltae_mean_max = 2``, ``deltae_p95_max = 8``, ``flip_mean_max = 0.1``
    Where the light falls, for candidates without AOVs too. One exploratory run before the gates
    were set measured the honest antialiased port at CIEDE2000 mean 0.41, p95 1.7, FLIP 0.033
    (``plain_swatch_direct`` without its ambient light, 160 x 120, 256-spp reference): these are
    about 5x that, and far below what a shifted weave (CIEDE2000 > 10 where yarns swap) makes.
AOV gates: as ``realtime`` (the geometry is the same exact field). No Z-test: a port's image is
not a Monte Carlo estimate of the reference, and any deterministic approximation fails it.
"""
from __future__ import annotations

PROFILES: dict[str, dict[str, float | None]] = {
    "default": {},
    "realtime": {
        "ztest_alpha": 0.01,
        "ztest_max_fail_fraction": 0.0,
        "coverage_iou_min": 0.97,
        "yarn_index_agreement_min": 0.97,
        "depth_rel_p95_max": 0.01,
        "normal_p95_deg_max": 10.0,
        "flip_mean_max": 0.2,
        "deltae_mean_max": 6.0,
        "deltae_p95_max": 25.0,
        "psnr_min": None,
        "relmse_max": None,
    },
    "conformance": {
        "ztest_alpha": 0.01,
        "ztest_max_fail_fraction": 0.0,
        "channel_ratio_dev_max": 0.025,
        "highlight_ratio_dev_max": 0.1,
        "highlight_fraction": 0.01,
        "coverage_iou_min": 0.97,
        "yarn_index_agreement_min": 0.97,
        "depth_rel_p95_max": 0.01,
        "normal_p95_deg_max": 10.0,
        "flip_mean_max": 0.1,
        "deltae_mean_max": 2.0,
        "deltae_p95_max": 8.0,
        "psnr_min": None,
        "relmse_max": None,
    },
}

#: metrics a profile evaluates (None: all the inputs allow)
PROFILE_METRICS: dict[str, list[str] | None] = {
    "default": None,
    "realtime": ["flip", "deltae", "aov"],
    "conformance": ["radiometry", "flip", "deltae", "aov"],
}

#: why a profile leaves a metric out (listed in its reports)
PROFILE_OMITS: dict[str, dict[str, str]] = {
    "realtime": {"ztest": "the port's image is not a Monte Carlo estimate of the reference (its approximations "
                          "fail any Z-test)",
                 "psnr": "dominated by aliased highlights", "relmse": "dominated by aliased highlights",
                 "radiometry": "the realtime profile's ambient approximation moves the means; see the conformance "
                               "profile"},
    "conformance": {"ztest": "the port's image is not a Monte Carlo estimate of the reference",
                    "psnr": "the radiometry checks decide radiance", "relmse": "the radiometry checks decide radiance"},
}


def profile_thresholds(name: str) -> dict:
    if name not in PROFILES:
        raise KeyError(f"unknown profile {name!r}; known: {', '.join(PROFILES)}")
    return dict(PROFILES[name])


def with_overrides(name: str, items, parse) -> dict:
    """The profile's thresholds with the keys given in ``items`` (``--thresholds`` strings or
    JSON files, parsed and validated by ``parse``) taking precedence."""
    import json
    th = profile_thresholds(name)
    if not items:
        return th
    merged = parse(items)
    given = []
    for it in items:
        if "=" in it:
            given += [kv.split("=", 1)[0].strip() for kv in it.split(",") if kv.strip()]
        else:
            with open(it) as f:
                given += list(json.load(f))
    th.update({k: merged[k] for k in given})
    return th


def profile_skips(name: str, cand, ref) -> dict[str, str]:
    """Every check the profile does not run for these images, and why (for the report)."""
    wanted = PROFILE_METRICS.get(name)
    if wanted is None:
        return {}
    out = {m: f"not in profile '{name}': {why}" for m, why in PROFILE_OMITS.get(name, {}).items() if m not in wanted}
    if "aov" in wanted and "aov" not in (profile_metrics(name, cand, ref) or []):
        out["aov"] = ("the geometry checks (coverage, yarn index, depth, normals) need AOV layers in both images; "
                      "the candidate has none (a PNG, or an EXR without depth / normal / yarn_index)")
    return out


def profile_metrics(name: str, cand, ref) -> list[str] | None:
    """The metrics a profile evaluates for these two images: its list, less the AOV checks when
    the images do not both carry an AOV layer (as an unrestricted comparison would skip them)."""
    wanted = PROFILE_METRICS.get(name)
    if wanted is None:
        return None
    aov = ("component", "yarn_index", "depth", "normal", "sh_normal")
    if not any(k in cand and k in ref for k in aov):
        wanted = [m for m in wanted if m != "aov"]
    return wanted
