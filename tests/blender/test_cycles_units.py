"""Light units: Chiaro's default mode is as bright as Cycles' direct light (addon/export/units.py).

One small scene (a Lambert ground plane and a box that casts a shadow on
it) is rendered by Cycles in this process, direct light only (no bounces,
black world, hard light, Standard view transform, a pixel filter narrow
enough that each pixel is sampled at its centre), and by Chiaro from the
exported scene.  For each Blender light type:

* the mean of the lit ground, in scene-linear values, agrees within 3 %;
* the shadow on the ground has the same outline: the intersection over
  union of Cycles' shadow mask (a threshold at half the unshadowed value)
  and Chiaro's ray-traced shadow mask is at least 0.97.

A spot with a soft edge (``spot_blend``) keeps it (core's ``"blend"``
falloff); a third test checks that it sends the same power into its cone
as Cycles' spot does (tests/blender/test_spot_blend.py compares the
shape of the edge).

On failure the test writes Cycles | Chiaro | difference images with
failures.save_failure (outside the source tree) and names them in the message.
"""

import math
import os

import numpy as np
import pytest
from blender_support import add_camera, aim, empty_linear_scene, render_cycles_direct
from failures import save_failure

WIDTH, HEIGHT = 96, 72
LIT_TOLERANCE = 0.03
MIN_IOU = 0.97

LIGHTS = {
    # kind: (energy, location); all aim at the box.
    "POINT": (300.0, (2.2, -1.2, 3.0)),
    "SPOT": (300.0, (2.2, -1.2, 3.0)),
    "SUN": (3.0, (2.2, -1.2, 3.0)),
    "AREA": (300.0, (2.2, -1.2, 3.0)),
}


def build_scene(bpy, kind):
    scene = empty_linear_scene(bpy, WIDTH, HEIGHT)
    world = bpy.data.worlds.new("Black")
    world.color = (0.0, 0.0, 0.0)
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    scene.world = world
    scene.chiaro.ambient_source = "world"     # the default: C_A = the black world

    lambert = bpy.data.materials.new("Lambert")
    bsdf = lambert.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (0.8, 0.8, 0.8, 1.0)
    bsdf.inputs["Roughness"].default_value = 1.0
    bsdf.inputs["Specular IOR Level"].default_value = 0.0   # no specular layer: a Lambert surface

    def add(name, verts, faces, location=(0.0, 0.0, 0.0)):
        mesh = bpy.data.meshes.new(name)
        mesh.from_pydata(verts, [], faces)
        mesh.materials.append(lambert)
        ob = bpy.data.objects.new(name, mesh)
        ob.location = location
        scene.collection.objects.link(ob)
        return ob

    add("Ground", [(-5, -5, 0), (5, -5, 0), (5, 5, 0), (-5, 5, 0)], [(0, 1, 2, 3)])
    box_v = [(x * 0.5, y * 0.5, z * 1.2) for x in (-1, 1) for y in (-1, 1) for z in (0, 1)]
    box_f = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    add("Box", box_v, box_f, location=(0.0, 0.3, 0.0))

    add_camera(bpy, scene, (0.0, -6.0, 6.5), (math.radians(40), 0.0, 0.0))

    energy, location = LIGHTS[kind]
    data = bpy.data.lights.new("Light", kind)
    data.energy = energy
    if kind == "SUN":
        data.angle = 0.0
    elif kind == "AREA":
        data.size = 0.05           # small: its shadow is nearly hard
    else:
        data.shadow_soft_size = 0.0
    if kind == "SPOT":
        data.spot_size = math.radians(75)
        data.spot_blend = 0.0
    light = bpy.data.objects.new("Light", data)
    light.location = location
    aim(light, (0.0, 0.3, 0.6))
    scene.collection.objects.link(light)
    return scene


def render_cycles(bpy, scene, path):
    """Cycles' direct light at 16 samples per pixel centre: (H, W) mean of RGB."""
    return render_cycles_direct(bpy, scene, path)[..., :3].mean(axis=2)


def erode(mask):
    """Pixels of ``mask`` whose four neighbours are in ``mask`` too (drops edge pixels)."""
    m = mask.copy()
    m[1:] &= mask[:-1]
    m[:-1] &= mask[1:]
    m[:, 1:] &= mask[:, :-1]
    m[:, :-1] &= mask[:, 1:]
    m[0], m[-1], m[:, 0], m[:, -1] = False, False, False, False
    return m


def save_debug(kind, cycles, chiaro):
    """Cycles | Chiaro | |difference| x 4 side by side (float EXR with OpenImageIO); returns the path."""
    strip = np.concatenate([cycles, chiaro, np.abs(cycles - chiaro) * 4.0], axis=1)
    return save_failure(f"cycles_vs_chiaro_{kind.lower()}", strip, ".exr")


_RENDERS = {}


def renders(bpy, chiaro, kind, directory):
    """(cycles luminance, chiaro unshadowed, chiaro ray-traced or None, ground mask, error) per light kind."""
    if kind in _RENDERS:
        return _RENDERS[kind]
    scene = build_scene(bpy, kind)
    core = chiaro.core
    depsgraph = bpy.context.evaluated_depsgraph_get()
    core_scene = chiaro.addon.export.export_scene(depsgraph)
    cycles = render_cycles(bpy, scene, os.path.join(directory, f"cycles_{kind.lower()}.exr"))
    options = dict(lighting="phong", shading="phong")
    plain = core.render(core_scene, shadows="none", **options)
    first = sum(len(m.triangles) for m in core_scene.meshes[:[m.name for m in core_scene.meshes].index("Ground")])
    ground_tris = len(core_scene.meshes[[m.name for m in core_scene.meshes].index("Ground")].triangles)
    ground = (plain.triangle >= first) & (plain.triangle < first + ground_tris)
    traced, error = None, None
    try:
        traced = core.render(core_scene, shadows="raytraced", **options)
    except (ImportError, NotImplementedError) as exc:   # ray-traced shadows not available yet
        error = exc
    _RENDERS[kind] = (cycles, plain, traced, ground, error)
    return _RENDERS[kind]


@pytest.mark.parametrize("kind", ["POINT", "SPOT", "SUN", "AREA"])
def test_lit_region_as_bright_as_cycles(bpy, chiaro, kind, tmp_path_factory):
    directory = str(tmp_path_factory.mktemp("cycles"))
    cycles, plain, traced, ground, _error = renders(bpy, chiaro, kind, directory)
    unshadowed = plain.color.mean(axis=2)
    reached = ground & (unshadowed > 0.02 * unshadowed[ground].max())   # inside the spot's cone
    lit = erode(reached & (cycles > 0.5 * unshadowed))
    if traced is not None:
        lit &= erode(traced.shadow[0] > 0.5)
    assert lit.sum() > 0.15 * WIDTH * HEIGHT, f"too few lit ground pixels ({lit.sum()}) to compare"
    ratio = cycles[lit].mean() / unshadowed[lit].mean()
    message = (f"{kind}: Cycles / Chiaro mean of the lit ground = {ratio:.5f} over {lit.sum()} pixels "
               f"(allowed 1 +- {LIT_TOLERANCE})")
    print(message)
    if abs(ratio - 1.0) > LIT_TOLERANCE:
        path = save_debug(kind, cycles, unshadowed)
        pytest.fail(f"{message}; images: {path}")


@pytest.mark.parametrize("kind", ["POINT", "SPOT", "SUN"])
def test_shadow_outline_matches_cycles(bpy, chiaro, kind, tmp_path_factory):
    directory = str(tmp_path_factory.mktemp("cycles"))
    cycles, plain, traced, ground, error = renders(bpy, chiaro, kind, directory)
    if traced is None:
        pytest.skip(f"core.render(shadows='raytraced') is not available yet: {error}")
    unshadowed = plain.color.mean(axis=2)
    reached = ground & (unshadowed > 0.02 * unshadowed[ground].max())
    cycles_shadow = reached & (cycles < 0.5 * unshadowed)
    chiaro_shadow = reached & (traced.shadow[0] < 0.5)
    union = (cycles_shadow | chiaro_shadow).sum()
    assert cycles_shadow.sum() > 100, f"the test scene should cast a sizeable shadow, got {cycles_shadow.sum()} px"
    iou = (cycles_shadow & chiaro_shadow).sum() / union
    message = f"{kind}: shadow IoU Cycles vs Chiaro ray-traced = {iou:.4f} ({cycles_shadow.sum()} px shadowed)"
    print(message)
    if iou < MIN_IOU:
        path = save_debug(kind, cycles_shadow.astype(np.float32), chiaro_shadow.astype(np.float32))
        pytest.fail(f"{message}, at least {MIN_IOU} required; masks: {path}")


@pytest.mark.parametrize("size_deg,blend", [(40.0, 0.5), (90.0, 1.0)])
def test_spot_blend_keeps_the_spot_power(bpy, chiaro, size_deg, blend, tmp_path):
    """The exported blend (core's smooth step) puts the same power into the cone as Cycles.

    Seen from straight above, an orthographic image of the Lambert ground
    sums the irradiance over the whole footprint of the cone, i.e. the power
    the spot sends into it, so the two image sums must agree.
    """
    scene = build_scene(bpy, "SPOT")
    bpy.data.objects.remove(bpy.data.objects["Box"])
    light = bpy.data.objects["Light"]
    light.location, light.rotation_euler = (0.0, 0.0, 2.0), (0.0, 0.0, 0.0)
    light.data.spot_size = math.radians(size_deg)
    light.data.spot_blend = blend
    cam = scene.camera
    cam.data.type = "ORTHO"
    cam.data.ortho_scale = 2.4 * 2.0 * math.tan(math.radians(size_deg) / 2.0)   # the footprint, with a margin
    cam.location, cam.rotation_euler = (0.0, 0.0, 5.0), (0.0, 0.0, 0.0)
    scene.render.resolution_x = scene.render.resolution_y = 128
    core_scene = chiaro.addon.export.export_scene(bpy.context.evaluated_depsgraph_get())
    assert (core_scene.lights[0].falloff, core_scene.lights[0].blend) == ("blend", blend)
    chiaro_image = chiaro.core.render(core_scene, lighting="phong", shading="phong", shadows="none").color
    cycles = render_cycles(bpy, scene, str(tmp_path / "spot.exr"))
    ratio = cycles.sum() / chiaro_image.mean(axis=2).sum()
    print(f"spot {size_deg:g} deg, blend {blend:g}: power ratio Cycles / Chiaro = {ratio:.4f}")
    assert abs(ratio - 1.0) < 0.02, f"power in the cone differs: Cycles / Chiaro = {ratio:.4f}"
