"""chiaro.compare: the labelled comparison image, its file, its arguments, its errors."""

import numpy as np
import pytest
from blender_support import build_simple_scene, read_image, shadow_technique_available

IMAGE = "Chiaro Comparison"


def _image_pixels(image):
    """(H, W, 4) float32 of an Image datablock, row 0 at the top."""
    w, h = image.size
    flat = np.empty(w * h * 4, dtype=np.float32)
    image.pixels.foreach_get(flat)
    return flat.reshape(h, w, 4)[::-1]


def _core_grid(bpy, chiaro, scene, lighting, shading, percentage):
    final = chiaro.addon.engine.final
    w, h = final.render_size(scene.render)
    size = (max(1, round(w * percentage / 100)), max(1, round(h * percentage / 100)))
    depsgraph = bpy.context.evaluated_depsgraph_get()
    core_scene = chiaro.addon.export.export_scene(depsgraph, camera_object=scene.camera, resolution=size)
    options = scene.chiaro.render_options()
    options.pop("lighting")
    options.pop("shading")
    return chiaro.core.compare(core_scene, lighting=lighting, shading=shading, **options)


def test_compare_grid_matches_core_compare(bpy, chiaro, simple_scene):
    scene = simple_scene
    scene.chiaro.shadows = "none"
    result = bpy.ops.chiaro.compare(lighting={"phong", "cook_torrance"}, shading={"flat", "gouraud", "phong"},
                                    resolution_percentage=100)
    assert result == {"FINISHED"}
    image = bpy.data.images[IMAGE]
    expected = _core_grid(bpy, chiaro, scene, ["phong", "cook_torrance"], ["flat", "gouraud", "phong"], 100)
    h, w = expected.image.shape[:2]
    assert tuple(image.size) == (w, h)
    pixels = _image_pixels(image)
    np.testing.assert_allclose(pixels[..., :3], expected.image, atol=1e-6)
    assert np.all(pixels[..., 3] == 1.0)
    # Rows follow the lecture's order whatever order the set has: the first row is Phong.
    assert expected.rows == ["phong", "cook_torrance"]
    # Label bands (above the first row and left of the first column) hold text.
    y0, x0, ch, cw = expected.boxes[0][0]
    background = pixels[0, 0, :3]
    top_band = pixels[:y0, x0:, :3]
    left_band = pixels[y0:, :x0, :3]
    for band, name in ((top_band, "column labels"), (left_band, "row labels")):
        text = np.abs(band - background).max(axis=-1) > 0.1
        assert text.sum() > 30, f"no {name} drawn in the comparison"
    # Cells hold renders: each differs from the background.
    for row in expected.boxes:
        for (cy, cx, chh, cww) in row:
            cell = pixels[cy:cy + chh, cx:cx + cww, :3]
            assert np.abs(cell - background).max() > 0.2


def test_compare_uses_the_scene_choices_by_default(bpy, chiaro, simple_scene):
    scene = simple_scene
    scene.chiaro.shadows = "none"
    scene.chiaro.compare_lighting = {"blinn_phong"}
    scene.chiaro.compare_shading = {"gouraud", "flat"}
    scene.chiaro.compare_resolution_percentage = 50
    assert bpy.ops.chiaro.compare() == {"FINISHED"}
    expected = _core_grid(bpy, chiaro, scene, ["blinn_phong"], ["flat", "gouraud"], 50)
    assert tuple(bpy.data.images[IMAGE].size) == expected.image.shape[1::-1]
    # A second comparison reuses the datablock (Image Editors keep showing it).
    first = bpy.data.images[IMAGE]
    assert bpy.ops.chiaro.compare(shading={"phong"}) == {"FINISHED"}
    assert bpy.data.images[IMAGE] == first
    assert len([i for i in bpy.data.images if i.name.startswith(IMAGE)]) == 1
    expected = _core_grid(bpy, chiaro, scene, ["blinn_phong"], ["phong"], 50)
    np.testing.assert_allclose(_image_pixels(first)[..., :3], expected.image, atol=1e-6)


def test_compare_saves_relative_to_the_blend(bpy, chiaro, simple_scene, tmp_blend, tmp_path):
    scene = simple_scene
    scene.chiaro.shadows = "none"
    tmp_blend("scene.blend")
    assert bpy.ops.chiaro.compare(filepath="//out/grid.png", lighting={"phong"}, shading={"phong"},
                                  resolution_percentage=100) == {"FINISHED"}
    path = tmp_path / "out" / "grid.png"
    assert path.is_file()
    saved, _ = read_image(str(path))
    expected = _core_grid(bpy, chiaro, scene, ["phong"], ["phong"], 100)
    encoded = chiaro.core.image.to_uint8(expected.image).astype(np.float32) / 255.0
    np.testing.assert_allclose(saved[..., :3], encoded, atol=1.5 / 255)


@pytest.mark.parametrize("ext", [".png", ".exr"])
def test_compare_saves_through_blender_without_openimageio(bpy, chiaro, simple_scene, tmp_path, monkeypatch,
                                                           ext):
    # Debian's Blender has no OpenImageIO module: the file goes through Blender's image API.
    monkeypatch.setattr(chiaro.core.image, "has_oiio", lambda: False)
    scene = simple_scene
    scene.chiaro.shadows = "none"
    path = tmp_path / f"grid{ext}"
    assert bpy.ops.chiaro.compare(filepath=str(path), lighting={"phong"}, shading={"flat"},
                                  resolution_percentage=100) == {"FINISHED"}
    assert path.is_file()
    monkeypatch.undo()
    saved, _ = read_image(str(path))
    expected = _core_grid(bpy, chiaro, scene, ["phong"], ["flat"], 100).image
    assert saved.shape[:2] == expected.shape[:2]
    if ext == ".png":
        encoded = chiaro.core.image.to_uint8(expected).astype(np.float32) / 255.0
        np.testing.assert_allclose(saved[..., :3], encoded, atol=1.5 / 255)
    else:
        np.testing.assert_allclose(saved[..., :3], expected, atol=1e-6)


def test_compare_shadow_techniques_with_scores(bpy, chiaro, simple_scene):
    scene = simple_scene
    scene.chiaro.shadow_map_resolution = 64
    techniques = ["raytraced", "shadow_map", "shadow_volume"]
    assert bpy.ops.chiaro.compare(mode="shadows", shadows=set(techniques), resolution_percentage=100) == {"FINISHED"}
    pixels = _image_pixels(bpy.data.images[IMAGE])
    # The same sheet as core's, from the same export and the scene's shadow options.
    from importlib import import_module

    sheet = import_module(chiaro.__name__ + ".core.explain.sheet")
    depsgraph = bpy.context.evaluated_depsgraph_get()
    core_scene = chiaro.addon.export.export_scene(depsgraph, resolution=(64, 48))
    options = scene.chiaro.render_options()
    image, scores, _results = sheet.shadow_sheet(core_scene, techniques, options["shadow_options"],
                                                 lighting=options["lighting"], shading=options["shading"])
    assert pixels.shape[:2] == image.shape[:2]
    # Equal but for the captions' timings ("0.12 s"): differing pixels are few and
    # are text or background, never a render.
    differ = np.abs(pixels[..., :3] - image).max(axis=-1) > 1e-6
    assert differ.mean() < 0.005, f"{differ.mean():.2%} of the pixels differ from core's sheet"
    for img in (pixels[..., :3], image):
        values = img[differ]
        text_or_background = (np.abs(values - 0.05).max(axis=-1) < 1e-6) | (np.abs(values - 0.9).max(axis=-1) < 1e-6)
        assert text_or_background.all()
    # One column per technique: the image is wider than three cells.
    assert image.shape[1] > 3 * 64
    if shadow_technique_available(chiaro, "raytraced"):
        assert scores["raytraced"].get("reference") is True
        for technique in techniques[1:]:
            entry = scores[technique]
            assert "unavailable" in entry or 0.0 <= entry["fraction_differ"] <= 1.0


def test_no_camera_is_a_clear_error(bpy, chiaro, empty_file):
    build_simple_scene(bpy, camera=False)
    with pytest.raises(RuntimeError) as info:
        bpy.ops.chiaro.compare()
    message = str(info.value)
    assert "no active camera" in message and "Scene properties" in message
    assert IMAGE not in bpy.data.images


def test_no_lights_warns_and_still_compares(bpy, chiaro, empty_file, capfd):
    scene = build_simple_scene(bpy, light=False)
    scene.chiaro.shadows = "none"
    scene.chiaro.ambient_source = "constant"
    scene.chiaro.ambient = (0.3, 0.3, 0.3)
    assert bpy.ops.chiaro.compare(lighting={"phong"}, shading={"phong"}) == {"FINISHED"}
    out = capfd.readouterr()
    assert "no lights" in (out.out + out.err)
    pixels = _image_pixels(bpy.data.images[IMAGE])
    assert pixels[..., :3].max() > 0.1


def test_empty_mesh_is_a_clear_error(bpy, chiaro, empty_file):
    scene = build_simple_scene(bpy)
    for name in ("Ground", "Cube"):
        bpy.data.objects.remove(bpy.data.objects[name])
    scene.collection.objects.link(bpy.data.objects.new("Hollow", bpy.data.meshes.new("Hollow")))
    with pytest.raises(RuntimeError) as info:
        bpy.ops.chiaro.compare()
    assert "nothing to render" in str(info.value) and "Hollow" in str(info.value)


def test_empty_choice_is_a_clear_error(bpy, chiaro, simple_scene):
    with pytest.raises(RuntimeError) as info:
        bpy.ops.chiaro.compare(lighting=set())
    assert "at least one lighting model" in str(info.value)
    with pytest.raises(RuntimeError) as info:
        bpy.ops.chiaro.compare(filepath="//x.png")  # the file was never saved
    assert "not saved yet" in str(info.value)


def test_unknown_output_extension_is_refused_before_rendering(bpy, chiaro, simple_scene, tmp_path, monkeypatch):
    rendered = []
    monkeypatch.setattr(chiaro.core.Renderer, "render", lambda *a, **k: rendered.append(1))
    with pytest.raises(RuntimeError) as info:
        bpy.ops.chiaro.compare(filepath=str(tmp_path / "grid.pgn"))
    assert "unsupported extension '.pgn'" in str(info.value) and "use one of" in str(info.value)
    assert not rendered and not list(tmp_path.iterdir())


def test_compare_reads_but_never_changes_the_scene(bpy, chiaro, simple_scene):
    scene = simple_scene
    scene.chiaro.shadows = "none"
    bpy.context.view_layer.update()

    def state():
        return {ob.name: (tuple(ob.location), tuple(ob.rotation_euler), tuple(ob.scale),
                          tuple(map(tuple, ob.matrix_world)), ob.data.name if ob.data else None)
                for ob in scene.objects}

    before = state()
    settings = {p: getattr(scene.chiaro, p) for p in ("lighting", "shading", "shadows")}
    counts = {k: len(getattr(bpy.data, k)) for k in ("objects", "meshes", "materials", "lights", "scenes")}
    assert bpy.ops.chiaro.compare(lighting={"phong"}, shading={"flat"}) == {"FINISHED"}
    assert state() == before
    assert {p: getattr(scene.chiaro, p) for p in settings} == settings
    assert {k: len(getattr(bpy.data, k)) for k in counts} == counts


# --------------------------------------------------------------------------
# the user's images: never removed, never written (issue 13)
# --------------------------------------------------------------------------

def _user_image(bpy, kind, tmp_path):
    """A user's Image named "Chiaro Comparison": 8-bit generated, file-backed, or float generated."""
    if kind == "file":
        src = bpy.data.images.new("src", 4, 2, alpha=True)
        src.pixels.foreach_set(np.linspace(0.0, 1.0, 4 * 2 * 4, dtype=np.float32))
        path = str(tmp_path / "user.png")
        src.filepath_raw = path
        src.file_format = "PNG"
        src.save()
        bpy.data.images.remove(src)
        image = bpy.data.images.load(path)
        image.name = IMAGE
        return image
    image = bpy.data.images.new(IMAGE, 5, 3, alpha=True, float_buffer=(kind == "float"))
    image.pixels.foreach_set(np.linspace(0.0, 0.9, 5 * 3 * 4, dtype=np.float32))
    return image


def _image_state(image):
    flat = np.empty(len(image.pixels), dtype=np.float32)
    image.pixels.foreach_get(flat)
    return dict(name=image.name, pixels=flat, filepath=image.filepath, source=image.source,
                size=tuple(image.size), users=image.users, pointer=image.as_pointer())


@pytest.mark.parametrize("kind", ["8bit", "file", "float"])
def test_compare_leaves_a_users_image_of_that_name_alone(bpy, chiaro, simple_scene, tmp_path, kind):
    scene = simple_scene
    scene.chiaro.shadows = "none"
    user = _user_image(bpy, kind, tmp_path)
    # ... used by a material's Image Texture node, as a user's texture is
    material = bpy.data.materials["Red"]
    node = material.node_tree.nodes.new("ShaderNodeTexImage")
    node.image = user
    before = _image_state(user)
    assert before["users"] >= 1

    for _ in range(2):
        assert bpy.ops.chiaro.compare(lighting={"phong"}, shading={"flat"}) == {"FINISHED"}
    after = _image_state(bpy.data.images[IMAGE])
    assert node.image is not None and node.image.as_pointer() == before["pointer"]
    for key in ("name", "filepath", "source", "size", "users", "pointer"):
        assert after[key] == before[key], key
    np.testing.assert_array_equal(after["pixels"], before["pixels"])
    assert chiaro.addon.images.OWNER_PROPERTY not in user

    ours = [i for i in bpy.data.images if i.get(chiaro.addon.images.OWNER_PROPERTY) == IMAGE]
    assert [i.name for i in ours] == [IMAGE + ".001"], "one image of Chiaro's, reused by the second Compare"
    expected = _core_grid(bpy, chiaro, scene, ["phong"], ["flat"], scene.chiaro.compare_resolution_percentage)
    assert tuple(ours[0].size) == expected.image.shape[1::-1]


def test_compare_reports_the_name_it_used(bpy, chiaro, simple_scene, tmp_path, capfd):
    simple_scene.chiaro.shadows = "none"
    _user_image(bpy, "8bit", tmp_path)
    assert bpy.ops.chiaro.compare(lighting={"phong"}, shading={"flat"}) == {"FINISHED"}
    out = capfd.readouterr()
    text = out.out + out.err
    assert f"Image '{IMAGE}.001'" in text and "not Chiaro's" in text


def test_compare_reuses_its_own_image(bpy, chiaro, simple_scene):
    simple_scene.chiaro.shadows = "none"
    assert bpy.ops.chiaro.compare(lighting={"phong"}, shading={"flat"}) == {"FINISHED"}
    first = bpy.data.images[IMAGE]
    assert first[chiaro.addon.images.OWNER_PROPERTY] == IMAGE
    pointer = first.as_pointer()
    assert bpy.ops.chiaro.compare(lighting={"phong", "blinn_phong"}, shading={"flat"}) == {"FINISHED"}
    again = bpy.data.images[IMAGE]
    assert again.as_pointer() == pointer and again.size[1] > 0
    assert [i.name for i in bpy.data.images if i.name.startswith(IMAGE)] == [IMAGE]


def test_compare_leaves_no_datablocks_behind(bpy, chiaro, simple_scene):
    """Each Compare adds its one image and nothing else (no screen 'temp', no workspace, no window)."""
    scene = simple_scene
    scene.chiaro.shadows = "none"
    kinds = ("screens", "workspaces", "images", "window_managers", "meshes", "materials", "textures")

    def counts():
        return {kind: sorted(d.name for d in getattr(bpy.data, kind)) for kind in kinds}

    args = dict(lighting={"phong"}, shading={"flat", "phong"}, resolution_percentage=25)
    assert bpy.ops.chiaro.compare(**args) == {"FINISHED"}
    first = counts()
    for _ in range(3):
        assert bpy.ops.chiaro.compare(**args) == {"FINISHED"}
    after = counts()
    assert after == first, {k: (first[k], after[k]) for k in kinds if first[k] != after[k]}
    assert not any(s.name.startswith("temp") for s in bpy.data.screens)
    assert bpy.data.images[IMAGE].users >= 0

