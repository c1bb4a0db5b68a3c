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
}

#: metrics a profile evaluates (None: all the inputs allow)
PROFILE_METRICS: dict[str, list[str] | None] = {
    "default": None,
    "realtime": ["flip", "deltae", "aov"],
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
