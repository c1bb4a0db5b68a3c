"""Fabric instances live as long as their scene: loading and dropping scenes does not grow the
registry, and the tracer settings of a scene come from its integrator through one accessor."""
from __future__ import annotations

import gc

import pytest

from mitsuba_fabric import FabricError
from mitsuba_fabric.model.settings import SETTINGS, TracerSettings
from mitsuba_fabric.tracing import registry
from scene_helpers import fabric_xml, scene_xml


def _load(mi, integrator='<integrator type="fabric_path"/>'):
    return mi.load_string(scene_xml(fabric_xml({}), integrator=integrator, res=(8, 8)))


def test_dropped_scenes_release_their_fabrics(mi):
    gc.collect()
    before = registry.live_count()
    for _ in range(12):
        scene = _load(mi)
        assert len(registry.fabrics_in(scene)) == 1
        mi.render(scene, spp=1)          # the integrator builds (and caches) its tracer
        del scene
        gc.collect()
    assert registry.live_count() <= before + 1


def test_live_scenes_keep_their_fabrics(mi):
    """The counter the previous test relies on does count held scenes (it can fail)."""
    gc.collect()
    before = registry.live_count()
    scenes = [_load(mi) for _ in range(5)]
    assert registry.live_count() == before + 5
    assert all(len(registry.fabrics_in(s)) == 1 for s in scenes)
    del scenes
    gc.collect()
    assert registry.live_count() == before


def test_tracer_settings_come_from_the_integrator(mi):
    from mitsuba_fabric.plugins.integrator import tracer_settings
    scene = _load(mi, '<integrator type="fabric_path"><integer name="max_steps" value="77"/>'
                      '<float name="relaxation" value="0.5"/></integrator>')
    s = tracer_settings(scene)
    assert s == TracerSettings(max_steps=77, relaxation=0.5)
    native = mi.load_string(scene_xml(fabric_xml({}), integrator='<integrator type="path"/>', res=(8, 8)))
    assert tracer_settings(native) == TracerSettings()


def test_settings_ranges_are_checked_with_one_message():
    for name, s in SETTINGS.items():
        assert s.reason and s.lo is not None and s.hi is not None
        assert s.lo <= getattr(TracerSettings(), name) <= s.hi
        with pytest.raises(FabricError, match=rf"fabric_path: '{name}' = .* is out of range; allowed \["):
            TracerSettings.parse({name: s.hi * 2 + 1})
    assert TracerSettings.parse({"max_steps": 64.0}).max_steps == 64
