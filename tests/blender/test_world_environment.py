"""The world as core.Environment (addon/export/world.py), measured against Cycles in this process.

Cycles renders direct light only (max_bounces 0, where the world is a light
like any lamp), each pixel sampled at its centre (test_cycles_units.render_cycles):

* background pixels equal the world, a uniform Background and a generated
  latitude-longitude image behind an Environment Texture with a Mapping
  node's Z rotation, to 1 %;
* a Lambert ball in a uniform world and a sun: within 3 % on its upper half
  (the half that sees the whole sky; the ball floats, nothing shadows it);
* a Lambert ball in a generated HDR world (a bright band above the horizon,
  a sky, a dark ground) and no lamp: the mean within 5 %, Chiaro's ambient
  being the world's nine-coefficient irradiance alpha_a E(n) / pi.

The images are generated here; nothing is downloaded.  The measured figures
are printed and stated in docs/export.md (World).
"""

import math

import numpy as np
import pytest
from blender_support import ball_camera, empty_linear_scene, principled_ball, render_cycles_direct
from failures import save_failure
from test_cycles_units import erode

WIDTH, HEIGHT = 96, 72


def base_scene(bpy, ball=True):
    scene = empty_linear_scene(bpy, WIDTH, HEIGHT)
    scene.chiaro.ambient_source = "world"
    ball_camera(bpy, scene)
    if ball:
        principled_ball(bpy, "Lambert", Base_Color=(0.8, 0.6, 0.4, 1.0), Roughness=1.0, Specular_IOR_Level=0.0)
    return scene


def uniform_world(bpy, scene, color, strength):
    world = bpy.data.worlds.new("Uniform")
    if world.node_tree is None:
        world.use_nodes = True
    background = world.node_tree.nodes["Background"]
    background.inputs["Color"].default_value = (*color, 1.0)
    background.inputs["Strength"].default_value = strength
    scene.world = world
    return world


def smooth_map(h=64, w=128):
    """A smooth lat-long map (gradients and a wide warm lobe): bilinear lookups agree to rounding."""
    theta = (np.arange(h) + 0.5) / h * np.pi
    phi = np.pi - (np.arange(w) + 0.5) / w * 2 * np.pi
    z = np.cos(theta)[:, None] * np.ones(w)
    x = np.sin(theta)[:, None] * np.cos(phi)
    y = np.sin(theta)[:, None] * np.sin(phi)
    lobe = np.exp(3.0 * (0.6 * x + 0.3 * y + 0.74 * z) - 3.0)
    return np.stack([0.3 + 0.2 * z + 1.5 * lobe, 0.4 + 0.2 * z + 0.8 * lobe, 0.6 + 0.3 * z + 0.2 * y], axis=2)


def hdr_map(h=128, w=256):
    """A generated HDR world: a bright warm band above the horizon on the +X side, a sky, a dark ground."""
    theta = (np.arange(h) + 0.5) / h * np.pi
    phi = np.pi - (np.arange(w) + 0.5) / w * 2 * np.pi
    z = np.cos(theta)[:, None] * np.ones(w)
    x = np.sin(theta)[:, None] * np.cos(phi)
    sky = np.where(z > 0, 0.3 + 0.5 * z, 0.03)
    band = 6.0 * np.exp(-((z - 0.25) / 0.12) ** 2) * np.clip(x + 0.3, 0.0, None)
    return np.stack([sky + band, sky + 0.6 * band, 1.3 * sky + 0.15 * band], axis=2)


def image_world(bpy, scene, pixels, strength, rotation_deg):
    """A world: Environment Texture (a generated float image) <- Mapping (Z rotation) -> Background."""
    h, w = pixels.shape[:2]
    image = bpy.data.images.new("Generated HDR", w, h, float_buffer=True, alpha=True)
    rgba = np.concatenate([pixels[::-1], np.ones((h, w, 1))], axis=2).astype(np.float32)  # Blender: rows from below
    image.pixels.foreach_set(rgba.reshape(-1))
    world = bpy.data.worlds.new("HDR")
    if world.node_tree is None:
        world.use_nodes = True
    nodes, links = world.node_tree.nodes, world.node_tree.links
    background = nodes["Background"]
    background.inputs["Strength"].default_value = strength
    tex = nodes.new("ShaderNodeTexEnvironment")
    tex.image = image
    tex.interpolation = "Linear"
    mapping = nodes.new("ShaderNodeMapping")
    mapping.inputs["Rotation"].default_value = (0.0, 0.0, math.radians(rotation_deg))
    coords = nodes.new("ShaderNodeTexCoord")
    links.new(coords.outputs["Generated"], mapping.inputs["Vector"])
    links.new(mapping.outputs["Vector"], tex.inputs["Vector"])
    links.new(tex.outputs["Color"], background.inputs["Color"])
    scene.world = world
    return world


def cycles_rgb(bpy, scene, path, samples=16):
    return render_cycles_direct(bpy, scene, path, samples=samples)[..., :3]


def export(bpy, chiaro, warnings=None):
    return chiaro.addon.export.export_scene(bpy.context.evaluated_depsgraph_get(), warnings=warnings)


def fail_images(kind, cycles, chiaro_image):
    strip = np.concatenate([cycles, chiaro_image, np.abs(cycles - chiaro_image) * 4.0], axis=1)
    return save_failure(f"world_{kind}", strip, ".exr")


# --------------------------------------------------------------------------
# export
# --------------------------------------------------------------------------

def test_uniform_world_is_a_uniform_environment(bpy, chiaro, empty_file):
    scene = base_scene(bpy)
    uniform_world(bpy, scene, (0.2, 0.3, 0.5), 1.5)
    core_scene = export(bpy, chiaro)
    env = core_scene.environment
    assert env.is_uniform and env.name == "Uniform"
    np.testing.assert_allclose(env.color * env.strength, (0.3, 0.45, 0.75), rtol=1e-6)
    assert core_scene.ambient_source == "environment"       # E / pi = L (and the scene's C_A = L as well)
    np.testing.assert_allclose(core_scene.ambient, (0.3, 0.45, 0.75), rtol=1e-6)
    scene.world = None
    assert export(bpy, chiaro).environment is None          # no world: black, alpha 0, as before


def test_image_world_is_a_map_with_the_mapping_rotation(bpy, chiaro, empty_file):
    scene = base_scene(bpy)
    pixels = smooth_map(16, 32)
    image_world(bpy, scene, pixels, strength=2.0, rotation_deg=30.0)
    core_scene = export(bpy, chiaro)
    env = core_scene.environment
    assert not env.is_uniform and core_scene.ambient_source == "environment"
    np.testing.assert_allclose(env.image, pixels, rtol=1e-6)          # row 0 at the top, as core's maps
    assert env.strength == 2.0 and math.isclose(env.rotation_deg, 30.0, abs_tol=1e-4)   # float32 radians
    scene.chiaro.ambient_source = "constant"
    assert export(bpy, chiaro).ambient_source == "constant"


def test_transparent_film_hides_the_world_from_the_camera(bpy, chiaro, empty_file):
    scene = base_scene(bpy)
    image_world(bpy, scene, smooth_map(16, 32), strength=1.0, rotation_deg=0.0)
    assert export(bpy, chiaro).environment.visible_to_camera
    scene.render.film_transparent = True
    core_scene = export(bpy, chiaro)
    assert not core_scene.environment.visible_to_camera and core_scene.ambient_source == "environment"
    result = chiaro.core.render(core_scene)
    np.testing.assert_array_equal(result.alpha[result.triangle < 0], 0.0)     # transparent, and still lit:
    assert result.color[result.triangle >= 0].min() > 0.01
    scene.render.film_transparent = False
    scene.world.cycles_visibility.camera = False
    assert not export(bpy, chiaro).environment.visible_to_camera


def test_unmapped_world_falls_back_with_a_warning_naming_the_node(bpy, chiaro, empty_file):
    scene = base_scene(bpy)
    world = uniform_world(bpy, scene, (0.2, 0.3, 0.5), 1.0)
    sky = world.node_tree.nodes.new("ShaderNodeTexSky")
    sky.name = "My Sky"
    world.node_tree.links.new(sky.outputs["Color"], world.node_tree.nodes["Background"].inputs["Color"])
    warnings = []
    env = export(bpy, chiaro, warnings).environment
    assert env.is_uniform
    assert any("'My Sky'" in w and "does not map" in w for w in warnings), warnings


# --------------------------------------------------------------------------
# against Cycles
# --------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["uniform", "image"])
def test_background_equals_the_world(bpy, chiaro, empty_file, tmp_path, kind):
    scene = base_scene(bpy)
    if kind == "uniform":
        uniform_world(bpy, scene, (0.2, 0.3, 0.5), 1.5)
    else:
        image_world(bpy, scene, smooth_map(), strength=1.5, rotation_deg=30.0)
    result = chiaro.core.render(export(bpy, chiaro))
    cycles = cycles_rgb(bpy, scene, str(tmp_path / f"background_{kind}.exr"))
    np.testing.assert_array_equal(result.alpha, 1.0)
    sky = erode(result.triangle < 0)
    assert sky.sum() > 0.5 * WIDTH * HEIGHT
    error = np.abs(cycles[sky] - result.color[sky]) / cycles[sky]
    message = (f"{kind} world background: |Cycles - Chiaro| / Cycles mean {error.mean():.5f}, "
               f"max {error.max():.5f} over {sky.sum()} px")
    print(message)
    if error.max() > 0.01:
        pytest.fail(f"{message}; images: {fail_images('background_' + kind, cycles, result.color)}")


def test_lambert_ball_in_a_uniform_world_and_a_sun(bpy, chiaro, empty_file, tmp_path):
    from mathutils import Vector

    scene = base_scene(bpy)
    uniform_world(bpy, scene, (0.3, 0.3, 0.3), 1.0)
    sun = bpy.data.lights.new("Sun", "SUN")
    sun.energy, sun.angle = 2.0, 0.0
    sun_ob = bpy.data.objects.new("Sun", sun)
    sun_ob.rotation_euler = Vector((-0.5, 0.6, -1.0)).to_track_quat("-Z", "Y").to_euler()
    scene.collection.objects.link(sun_ob)
    result = chiaro.core.render(export(bpy, chiaro), lighting="phong", shading="phong", shadows="none")
    cycles = cycles_rgb(bpy, scene, str(tmp_path / "ball_sun.exr")).mean(axis=2)
    chiaro_image = result.color.mean(axis=2)
    upper = erode(result.triangle >= 0) & (result.normal[..., 2] > 0.0)
    assert upper.sum() > 300
    ratio = cycles[upper].mean() / chiaro_image[upper].mean()
    pixel = np.median(np.abs(cycles[upper] / chiaro_image[upper] - 1.0))
    message = (f"Lambert ball, uniform world 0.3 + sun 2: Cycles / Chiaro mean of the upper half = {ratio:.4f}, "
               f"median per-pixel deviation {pixel:.4f} over {upper.sum()} px")
    print(message)
    if abs(ratio - 1.0) > 0.03 or pixel > 0.03:
        pytest.fail(f"{message}; images: {fail_images('ball_sun', cycles, chiaro_image)}")


def test_lambert_ball_in_an_hdr_world(bpy, chiaro, empty_file, tmp_path):
    scene = base_scene(bpy)
    image_world(bpy, scene, hdr_map(), strength=1.0, rotation_deg=-40.0)
    core_scene = export(bpy, chiaro)
    assert core_scene.ambient_source == "environment" and not core_scene.lights
    result = chiaro.core.render(core_scene, lighting="phong", shading="phong", shadows="none")
    cycles = cycles_rgb(bpy, scene, str(tmp_path / "ball_hdr.exr")).mean(axis=2)
    chiaro_image = result.color.mean(axis=2)
    ball = erode(result.triangle >= 0)
    assert ball.sum() > 500
    ratio = cycles[ball].mean() / chiaro_image[ball].mean()
    local = np.abs(cycles[ball] / chiaro_image[ball] - 1.0)     # Cycles' noise of 16 samples of the world
    up = ball & (result.normal[..., 2] > 0.0)
    down = ball & (result.normal[..., 2] <= 0.0)
    halves = [cycles[m].mean() / chiaro_image[m].mean() for m in (up, down)]
    message = (f"Lambert ball, HDR world, no lamp: Cycles / Chiaro mean = {ratio:.4f} (upper half {halves[0]:.4f}, "
               f"lower half {halves[1]:.4f}), per-pixel deviation median {np.median(local):.4f}, "
               f"90th percentile {np.percentile(local, 90):.4f} over {ball.sum()} px")
    print(message)
    if abs(ratio - 1.0) > 0.05:
        pytest.fail(f"{message}; images: {fail_images('ball_hdr', cycles, chiaro_image)}")


# --------------------------------------------------------------------------
# environment mapping against Cycles: an HDR sky with a sun disc, no lamps
# --------------------------------------------------------------------------

def sun_sky_map(h=128, w=256, sun=(0.45, -0.55, 0.7), sun_deg=8.0, sun_radiance=40.0):
    """A generated HDR world: a sky gradient over a dark ground and a bright sun disc (8 degrees, 40 x the sky)."""
    theta = (np.arange(h) + 0.5) / h * np.pi
    phi = np.pi - (np.arange(w) + 0.5) / w * 2 * np.pi
    z = np.cos(theta)[:, None] * np.ones(w)
    x = np.sin(theta)[:, None] * np.cos(phi)
    y = np.sin(theta)[:, None] * np.sin(phi)
    up = np.clip(z, 0.0, 1.0)
    sky = np.where(z[..., None] > 0, np.stack([0.25 + 0.3 * (1 - up), 0.35 + 0.3 * (1 - up), 0.6 + 0.2 * up], 2),
                   np.array([0.05, 0.045, 0.04]))
    s = np.asarray(sun) / np.linalg.norm(sun)
    disc = s[0] * x + s[1] * y + s[2] * z > np.cos(np.radians(sun_deg / 2))
    sky[disc] = sun_radiance * np.array([1.0, 0.92, 0.8])
    return sky


# The ball's Principled inputs: (metallic, roughness, base colour, tolerance), all through the Principled
# mapping (docs/export.md): Cook-Torrance with its own alpha_sp = pi / 4 (the microfacet BRDF Cycles
# renders: m = R^2, F0 = the base colour, no diffuse term), Phong and Blinn-Phong with Fresnel on
# environment light (Schlick's F of F0, their lobes filtering the map; docs/choices.md).
BALLS = {
    "lambert": (0.0, 1.0, (0.8, 0.6, 0.4), 0.05),
    "rough_metal": (1.0, 0.5, (0.95, 0.7, 0.4), 0.10),
    "near_mirror": (1.0, 0.22, (0.9, 0.9, 0.9), 0.10),
}
MODELS = ("phong", "blinn_phong", "cook_torrance")


@pytest.mark.parametrize("kind", list(BALLS))
def test_balls_in_an_hdr_sky_without_lamps(bpy, chiaro, empty_file, tmp_path, kind):
    metallic, roughness, base, tolerance = BALLS[kind]
    scene = base_scene(bpy)
    image_world(bpy, scene, sun_sky_map(), strength=1.0, rotation_deg=25.0)
    material = bpy.data.materials["Lambert"]
    bsdf = next(n for n in material.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    bsdf.inputs["Base Color"].default_value = (*base, 1.0)
    bsdf.inputs["Metallic"].default_value = metallic
    bsdf.inputs["Roughness"].default_value = roughness
    core_scene = export(bpy, chiaro)
    assert core_scene.ambient_source == "environment" and not core_scene.lights
    assert core_scene.materials[-1].reflection == "environment"
    cycles = cycles_rgb(bpy, scene, str(tmp_path / f"hdr_{kind}.exr"), samples=64).mean(axis=2)
    failed = []
    for lighting in MODELS if metallic else ("phong",):      # the Lambert ball: no specular term
        result = chiaro.core.render(core_scene, lighting=lighting, shading="phong", shadows="none")
        chiaro_image = result.color.mean(axis=2)
        ball = erode(result.triangle >= 0)
        assert ball.sum() > 500
        ratio = cycles[ball].mean() / chiaro_image[ball].mean()
        rim = ball & (np.abs(result.normal[..., :] @ np.array([0.0, 1.0, 0.0])) < 0.5)     # n.v below about 0.5
        centre = ball & ~rim
        parts = [cycles[m].mean() / chiaro_image[m].mean() for m in (centre, rim)]
        message = (f"{kind} ball (metallic {metallic}, roughness {roughness}), HDR sky + sun, no lamp, {lighting}: "
                   f"Cycles / Chiaro mean = {ratio:.4f} (centre {parts[0]:.4f}, rim {parts[1]:.4f}) "
                   f"over {ball.sum()} px")
        print(message)
        if abs(ratio - 1.0) > tolerance:
            failed.append(f"{message}; images: {fail_images(f'hdr_{kind}_{lighting}', cycles, chiaro_image)}")
    if metallic:
        # For the record (docs/blender.md): Phong and Blinn-Phong with their own terms (no Fresnel on
        # environment light), the lecture's lobes as they are.
        for mat in core_scene.materials:
            mat.specular_grazing = None
        for lighting in ("phong", "blinn_phong"):
            plain = chiaro.core.render(core_scene, lighting=lighting, shading="phong", shadows="none")
            print(f"{kind} ball, {lighting} without Fresnel on environment light: Cycles / Chiaro mean = "
                  f"{cycles[ball].mean() / plain.color.mean(axis=2)[ball].mean():.4f}")
    if failed:
        pytest.fail("\n".join(failed))


def test_reflection_switch_is_exported(bpy, chiaro, empty_file):
    scene = base_scene(bpy)
    image_world(bpy, scene, sun_sky_map(32, 64), strength=1.0, rotation_deg=0.0)
    material = bpy.data.materials["Lambert"]
    for value in ("none", "cube_map", "mirror", "environment"):
        material.chiaro.reflection = value
        assert export(bpy, chiaro).materials[-1].reflection == value
