"""chiaro.compare mode "reflections": core's reflections sheet of the exported scene, in the Image Editor."""

from importlib import import_module

import numpy as np
from test_compare_operator import IMAGE, _image_pixels


def _core_sheet(bpy, chiaro, scene, size=(64, 48)):
    sheet = import_module(chiaro.__name__ + ".core.explain.reflections")
    depsgraph = bpy.context.evaluated_depsgraph_get()
    core_scene = chiaro.addon.export.export_scene(depsgraph, camera_object=scene.camera, resolution=size)
    options = scene.chiaro.render_options()
    return sheet.render_sheet(core_scene, lighting=options["lighting"], shading=options["shading"],
                              shadows=options["shadows"], supersampling=options["supersampling"],
                              shadow_options=options["shadow_options"])


def _mirror_ball(bpy, scene):
    """A metallic, smooth UV sphere beside the cube of the simple scene (the reflective object)."""
    mesh = bpy.data.meshes.new("Ball")
    import bmesh

    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=32, v_segments=16, radius=0.6)
    bm.to_mesh(mesh)
    bm.free()
    for poly in mesh.polygons:
        poly.use_smooth = True
    ob = bpy.data.objects.new("Ball", mesh)
    ob.location = (1.3, 0.2, 0.6)
    scene.collection.objects.link(ob)
    material = bpy.data.materials.new("Chrome")
    if material.node_tree is None:
        material.use_nodes = True
    bsdf = next(n for n in material.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    bsdf.inputs["Base Color"].default_value = (0.9, 0.9, 0.9, 1.0)
    bsdf.inputs["Metallic"].default_value = 1.0
    bsdf.inputs["Roughness"].default_value = 0.05
    mesh.materials.append(material)
    return ob


def _assert_same_sheet(pixels, image):
    """Equal but for the captions' timings ("0.12 s"): differing pixels are few, text or background."""
    assert pixels.shape[:2] == image.shape[:2]
    differ = np.abs(pixels[..., :3] - image).max(axis=-1) > 1e-6
    assert differ.mean() < 0.01, f"{differ.mean():.2%} of the pixels differ from core's sheet"
    for img in (pixels[..., :3], image):
        values = img[differ]
        text_or_background = (np.abs(values - 0.05).max(axis=-1) < 1e-6) | (np.abs(values - 0.9).max(axis=-1) < 1e-6)
        assert text_or_background.all()


def test_compare_reflections_shows_cores_sheet(bpy, chiaro, simple_scene):
    scene = simple_scene
    scene.chiaro.shadows = "raytraced"
    scene.chiaro.lighting = "cook_torrance"
    _mirror_ball(bpy, scene)
    assert bpy.ops.chiaro.compare(mode="reflections", resolution_percentage=100) == {"FINISHED"}
    pixels = _image_pixels(bpy.data.images[IMAGE])
    expected = _core_sheet(bpy, chiaro, scene)
    _assert_same_sheet(pixels, expected.image)
    # Three columns of renders (environment map, cube map, mirror), the mirror the reference.
    assert expected.headers == ["Environment map", "Reflection cube map", "Ray-traced mirror"]
    assert expected.image.shape[1] > 3 * 64
    assert expected.scores["mirror"]["reference"] is True
    assert "Ball" in expected.objects
    assert expected.scores["cube_map"]["mean_abs_error"] >= 0.0
    assert expected.mask.sum() > 20


def test_compare_reflections_is_the_scenes_choice_by_default(bpy, chiaro, simple_scene):
    scene = simple_scene
    scene.chiaro.shadows = "none"
    _mirror_ball(bpy, scene)
    scene.chiaro.compare_mode = "reflections"
    scene.chiaro.compare_resolution_percentage = 50
    assert bpy.ops.chiaro.compare() == {"FINISHED"}
    pixels = _image_pixels(bpy.data.images[IMAGE])
    expected = _core_sheet(bpy, chiaro, scene, size=(32, 24))
    _assert_same_sheet(pixels, expected.image)
