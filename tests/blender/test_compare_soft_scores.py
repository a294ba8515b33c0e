"""Compare's shadows mode in Blender shows the soft scores: a sized light's sheet is core's, captions included.

The simple scene's point light gets a radius (``shadow_soft_size``); Compare (mode "shadows")
must then show core's sheet of that export, whose captions carry each technique's mean |dS|
and share of pixels off by more than 0.1 against the converged ray-traced S, and whose row
against the reference is the signed error map.
"""

from importlib import import_module

import numpy as np
import pytest
from blender_support import shadow_technique_available
from test_compare_operator import IMAGE, _image_pixels


@pytest.mark.filterwarnings("ignore")
def test_compare_shows_the_soft_scores_of_a_sized_light(bpy, chiaro, simple_scene):
    scene = simple_scene
    if not shadow_technique_available(chiaro, "raytraced"):
        pytest.skip("no ray-traced reference here")
    light = next(o for o in scene.objects if o.type == "LIGHT")
    light.data.shadow_soft_size = 0.4
    scene.chiaro.shadow_map_resolution = 64
    techniques = ["raytraced", "shadow_volume"]
    assert bpy.ops.chiaro.compare(mode="shadows", shadows=set(techniques), resolution_percentage=100) == {"FINISHED"}
    pixels = _image_pixels(bpy.data.images[IMAGE])
    sheet = import_module(chiaro.__name__ + ".core.explain.sheet")
    core_scene = chiaro.addon.export.export_scene(bpy.context.evaluated_depsgraph_get(), resolution=(64, 48))
    assert not core_scene.lights[0].is_hard
    options = scene.chiaro.render_options()
    s = sheet.render_sheet(core_scene, techniques, options["shadow_options"], lighting=options["lighting"],
                           shading=options["shading"])
    assert pixels.shape[:2] == s.image.shape[:2]
    differ = np.abs(pixels[..., :3] - s.image).max(axis=-1) > 1e-6
    assert differ.mean() < 0.005, f"{differ.mean():.2%} of the pixels differ from core's sheet"   # the timings
    for t in techniques:
        entry = s.scores[t]
        assert entry["soft"] is True and 0.0 <= entry["mean_abs_error"] <= 1.0
        assert "MAE" in s.captions[0][s.techniques.index(t)] and "|dS| > 0.1" in s.captions[0][s.techniques.index(t)]
    # The caption lines of the scores are drawn: the score rows differ between the sized and a hard light.
    assert s.converged is not None and s.captions[1][1].startswith("S - converged rays")


def test_the_light_samples_setting_reaches_the_volumes(bpy, chiaro, simple_scene):
    scene = simple_scene
    light = next(o for o in scene.objects if o.type == "LIGHT")
    light.data.shadow_soft_size = 0.4
    assert scene.chiaro.shadow_volume_light_samples == 8           # core's default
    core_scene = chiaro.addon.export.export_scene(bpy.context.evaluated_depsgraph_get(), resolution=(64, 48))
    shadows = {}
    for k in (1, 8):
        scene.chiaro.shadow_volume_light_samples = k
        options = scene.chiaro.render_options()["shadow_options"]
        assert options["volume_light_samples"] == k
        shadows[k] = chiaro.core.Renderer(core_scene, shadow_options=options).shadow("shadow_volume")
    assert set(np.unique(shadows[1])) <= {0.0, 1.0}                   # one point: the hard shadow of the centre
    assert ((shadows[8] > 0.05) & (shadows[8] < 0.95)).any()          # eight: a penumbra
