"""A metal ball's highlight under a sun against Cycles: Cook-Torrance's own alpha_sp = pi / 4 (docs/export.md).

Cycles renders direct light only (black world, max_bounces 0, each pixel
sampled at its centre); the ball is a Principled metal (metallic 1), so all
its light is the specular term of one sun.  The sum over the ball's pixels
(the reflected energy in view) of Cycles and of Chiaro's Cook-Torrance, whose
exported alpha_sp = pi / 4 makes the lecture's f the microfacet BRDF, agree
within TOLERANCE; Beckmann's D against Cycles' GGX of the same alpha is the
rest (measured: 1.087, 1.018, 1.020 at roughness 0.5, 0.3, 0.22).  With the
one alpha_sp = F0 (s + 8) / 8 of all models it was 0.237, 0.033 and 0.0105
(4 alpha_sp / pi too bright).  Phong and Blinn-Phong are printed for the
record (the lecture's lobes: Blinn-Phong 1.03 to 1.11, Phong 3.7 to 4.0, its
(r.v)^s a quarter of the solid angle at the exported s).
"""

import numpy as np
import pytest
from blender_support import aim, ball_camera, empty_linear_scene, principled_ball, render_cycles_direct
from failures import save_failure
from test_cycles_units import erode

WIDTH, HEIGHT = 96, 72
TOLERANCE = 0.10


def metal_ball_under_a_sun(bpy, roughness):
    scene = empty_linear_scene(bpy, WIDTH, HEIGHT)
    world = bpy.data.worlds.new("Black")
    world.color = (0.0, 0.0, 0.0)
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    scene.world = world
    scene.chiaro.ambient_source = "world"
    principled_ball(bpy, "Metal", Base_Color=(0.95, 0.7, 0.4, 1.0), Metallic=1.0, Roughness=roughness)
    ball_camera(bpy, scene)
    sun = bpy.data.lights.new("Sun", "SUN")
    sun.energy = 3.0
    sun.angle = 0.0
    light = bpy.data.objects.new("Sun", sun)
    light.location = (3.0, -4.0, 4.0)
    aim(light, (0.0, 0.0, 1.0))
    scene.collection.objects.link(light)
    return scene


@pytest.mark.parametrize("roughness", [0.5, 0.3, 0.22])
def test_cook_torrance_highlight_energy_matches_cycles(bpy, chiaro, empty_file, tmp_path, roughness):
    scene = metal_ball_under_a_sun(bpy, roughness)
    core_scene = chiaro.addon.export.export_scene(bpy.context.evaluated_depsgraph_get())
    cycles = render_cycles_direct(bpy, scene, str(tmp_path / f"metal_{roughness}.exr"), samples=16)[..., :3]
    cycles = cycles.mean(axis=2)
    ratios = {}
    for lighting in ("phong", "blinn_phong", "cook_torrance"):
        result = chiaro.core.render(core_scene, lighting=lighting, shading="phong", shadows="none")
        image = result.color.mean(axis=2)
        ball = erode(result.triangle >= 0)
        assert ball.sum() > 500
        ratios[lighting] = cycles[ball].sum() / image[ball].sum()
        if lighting == "cook_torrance":
            ct = image
    message = (f"metal ball (roughness {roughness}) under a sun, black world: Cycles / Chiaro of the ball's light, "
               + ", ".join(f"{k} {v:.4f}" for k, v in ratios.items()))
    print(message)
    for mat in core_scene.materials:           # for the record: the one alpha_sp of all models
        mat.specular_ct = None
    one = chiaro.core.render(core_scene, lighting="cook_torrance", shading="phong", shadows="none").color.mean(axis=2)
    print(f"metal ball (roughness {roughness}), Cook-Torrance with alpha_sp = F0 (s + 8) / 8: Cycles / Chiaro "
          f"{cycles[ball].sum() / one[ball].sum():.4f}")
    if abs(ratios["cook_torrance"] - 1.0) > TOLERANCE:
        strip = np.concatenate([cycles, ct, np.abs(cycles - ct) * 4.0], axis=1)
        pytest.fail(f"{message}; images: {save_failure(f'metal_highlight_{roughness}', strip, '.exr')}")
