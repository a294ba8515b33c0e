"""The shadow-technique interface: one loop over lights, options validated once."""

import math

import numpy as np
import pytest
from scenes import box_on_ground

import core
from core.scene import Camera, DirectionalLight, PointLight
from core.shadows import REGISTRY, Option, Technique, reach
from core.shadows.technique import COMMON_OPTIONS


def small_scene(lights):
    return box_on_ground(lights, Camera.look_at((3.0, -4.0, 3.0), (0, 0, 0.3), fov_deg=45, width=40, height=30))


SCENE = small_scene([PointLight((1.5, -1.0, 3.0), name="lamp"), DirectionalLight((0.3, 0.4, -1.0), name="sun")])


@pytest.mark.parametrize("technique", [t for t in REGISTRY if t != "none"])
def test_an_unknown_or_misspelt_option_is_named_with_the_known_ones(technique):
    with pytest.raises(ValueError, match=r"unknown option 'shadow_pfc'; the known ones are .*shadow_pcf"):
        core.render(SCENE, shadows=technique, shadow_options={"shadow_pfc": 3})
    with pytest.raises(ValueError, match="unknown option 'resolution'"):
        core.Renderer(SCENE, shadow_options={"resolution": 512}).shadow(technique)


@pytest.mark.parametrize("key, value", [
    ("shadow_map_resolution", math.inf), ("shadow_map_resolution", 10 ** 400), ("shadow_map_resolution", math.nan),
    ("psm_resolution", -math.inf), ("shadow_bias_constant", math.nan), ("shadow_bias_slope", math.inf),
    ("ray_offset", math.inf), ("depth_epsilon", math.nan), ("shadow_cube_resolution", "big"),
    ("shadow_bias_constant", "0.1"), ("shadow_pcf", True), ("ray_offset", None),
])
def test_non_numbers_and_non_finite_values_are_refused_with_the_field_named(key, value):
    with pytest.raises(ValueError, match=rf"^{key}: must be (a finite number|a number|an integer)"):
        core.render(SCENE, shadows="shadow_map", shadow_options={key: value})


def test_options_are_checked_once_for_every_technique_and_defaults_filled_in():
    opts = core.shadows.validated_options({"shadow_pcf": 3.0, "volume_mode": "z_fail"})
    assert opts["shadow_pcf"] == 3 and isinstance(opts["shadow_pcf"], int)
    assert opts["volume_mode"] == "z_fail" and opts["ray_offset"] == 1.0 and opts["psm_resolution"] is None
    names = [o.name for o in COMMON_OPTIONS] + [o.name for t in REGISTRY.values() if t is not None for o in t.options]
    declared = {o.name: o for o in COMMON_OPTIONS}
    for t in REGISTRY.values():
        for o in (t.options if t is not None else ()):
            assert isinstance(o, Option)
            assert declared.setdefault(o.name, o) == o, f"{o.name} declared twice, differently"
    assert set(opts) == set(names)
    # Every default passes its own validation.
    for o in declared.values():
        assert o.read(o.default) == o.default


def test_a_new_technique_is_one_class_and_one_registry_line(monkeypatch):
    calls = []

    class HalfLit(Technique):
        name = "half_lit"
        label = "half lit"
        options = (Option("half_lit_level", 0.5, "float", 0.0, 1.0),)

        def prepare_light(self, light, samples):
            calls.append((light.name, len(samples)))
            return self.opts["half_lit_level"]

        def visibility(self, prepared, samples, progress):
            progress(0.5, f"half lit: {len(samples)} samples")
            return np.full(len(samples), prepared, dtype=np.float32)

    monkeypatch.setitem(REGISTRY, "half_lit", HalfLit)
    r = core.Renderer(SCENE)
    surface = r.surface()
    messages = []
    s = core.shadows.compute("half_lit", SCENE, r.base_geometry, surface, {"half_lit_level": 0.25},
                             lambda f, m: messages.append((f, m)))
    reached = reach(SCENE, surface)
    assert 0 < reached.mean() < 1                                       # both kinds of sample
    np.testing.assert_array_equal(s, np.where(reached, np.float32(0.25), np.float32(0)))
    assert calls == [("lamp", int(reached[0].sum())), ("sun", int(reached[1].sum()))]
    assert [m for _, m in messages][:2] == ["half lit: lamp", f"half lit: {int(reached[0].sum())} samples"]
    fractions = [f for f, _ in messages]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0 and 0.2 < fractions[1] < 0.3
    with pytest.raises(ValueError, match="half_lit_level: must be in"):
        core.shadows.compute("half_lit", SCENE, r.base_geometry, surface, {"half_lit_level": 2})


def test_a_technique_is_not_asked_about_a_light_that_reaches_nothing(monkeypatch):
    seen = []

    class Recorder(Technique):
        name, label = "recorder", "recorder"

        def visibility(self, light, samples, progress):
            seen.append(light.name)
            return np.ones(len(samples), dtype=np.float32)

    monkeypatch.setitem(REGISTRY, "recorder", Recorder)
    below = PointLight((0.0, 0.0, -5.0), name="below")          # under the ground: reaches no visible sample
    scene = small_scene([below, PointLight((1.5, -1.0, 3.0), name="above")])
    r = core.Renderer(scene)
    s = core.shadows.compute("recorder", scene, r.base_geometry, r.surface())
    assert seen == ["above"] and not s[0].any() and s[1].any()


def test_the_renderer_reports_stage_timings():
    r = core.Renderer(SCENE, shadow_options={"shadow_map_resolution": 256})
    r.render(shadows="shadow_map")
    r.render(shadows="shadow_volume")
    stages = r.timings.seconds
    for stage in ("visibility", "shadows: shadow_map", "shadow_map: render", "shadow_map: lookups",
                  "shadows: shadow_volume", "shadow_volume: count", "topology"):
        assert stages[stage] >= 0.0, stage
    assert stages["shadows: shadow_map"] >= stages["shadow_map: render"] + stages["shadow_map: lookups"]
