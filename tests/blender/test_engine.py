"""The Chiaro render engine: F12, passes, animation, errors, and the viewport."""

import math
import os
import time

import numpy as np
import pytest
from blender_support import (
    build_simple_scene,
    read_exr_layers,
    read_image,
    set_multilayer_exr,
    shadow_technique_available,
)

WIDTH, HEIGHT = 64, 48


def _export(bpy, chiaro, scene):
    depsgraph = bpy.context.evaluated_depsgraph_get()
    return chiaro.addon.export.export_scene(depsgraph, camera_object=scene.camera, resolution=(WIDTH, HEIGHT))


def _f12_exr(bpy, scene, path, passes=True):
    scene.render.filepath = str(path)
    set_multilayer_exr(scene.render.image_settings)
    bpy.context.view_layer.use_pass_z = passes
    bpy.context.view_layer.use_pass_normal = passes
    scene.chiaro.use_pass_shadow = passes
    assert bpy.ops.render.render(write_still=True) == {"FINISHED"}
    assert os.path.isfile(path), "F12 wrote no file"
    return read_exr_layers(str(path))


def _combined(layers):
    return np.stack([layers[f"ViewLayer.Combined.{c}"] for c in "RGBA"], axis=-1)


def test_f12_matches_core_render_of_the_exported_scene(bpy, chiaro, simple_scene, tmp_path):
    scene = simple_scene
    scene.chiaro.shadows = "none"
    scene.chiaro.lighting = "blinn_phong"
    scene.chiaro.shading = "phong"
    layers = _f12_exr(bpy, scene, tmp_path / "f12.exr", passes=False)
    rgba = _combined(layers)
    assert rgba.shape == (HEIGHT, WIDTH, 4)
    assert rgba[..., :3].max() > 0.05, "the render is black"
    assert np.all(rgba[..., 3] == 1.0), "an opaque film gives alpha 1"

    expected = chiaro.core.render(_export(bpy, chiaro, scene), **scene.chiaro.render_options())
    # EXR rows are top-down like core's; both are float32 linear.
    np.testing.assert_allclose(rgba[..., :3], expected.color, atol=1e-5, rtol=1e-5)
    # The cube (red material) is seen: some pixels are much redder than green.
    red = rgba[..., 0] > 2 * rgba[..., 1] + 0.02
    assert red.sum() > 20


def test_film_transparent_keeps_core_alpha(bpy, chiaro, simple_scene, tmp_path):
    scene = simple_scene
    scene.chiaro.shadows = "none"
    scene.render.film_transparent = True
    bpy.data.objects.remove(bpy.data.objects["Ground"])
    rgba = _combined(_f12_exr(bpy, scene, tmp_path / "alpha.exr", passes=False))
    alpha = rgba[..., 3]
    assert alpha.min() == 0.0 and alpha.max() == 1.0, "background transparent, the cube opaque"
    assert 0.05 < (alpha > 0.5).mean() < 0.6


def test_passes_depth_normal_and_one_shadow_pass_per_light(bpy, chiaro, simple_scene, tmp_path):
    scene = simple_scene
    lamp2 = bpy.data.objects.new("Key Light", bpy.data.lights.new("Key Light", "SUN"))
    lamp2.rotation_euler = (0.9, 0.0, 1.3)  # shadow behind the cube, seen by the camera
    scene.collection.objects.link(lamp2)
    technique = "raytraced" if shadow_technique_available(chiaro, "raytraced") else "none"
    scene.chiaro.shadows = technique
    layers = _f12_exr(bpy, scene, tmp_path / "passes.exr")
    names = {name.rsplit(".", 1)[0] for name in layers}
    assert names == {"ViewLayer.Combined", "ViewLayer.Depth", "ViewLayer.Normal",
                     "ViewLayer.Shadow Lamp", "ViewLayer.Shadow Key Light"}, names

    expected = chiaro.core.render(_export(bpy, chiaro, scene), **scene.chiaro.render_options())
    hit = np.isfinite(expected.depth)
    assert 0.3 < hit.mean() <= 1.0
    depth = layers["ViewLayer.Depth.Z"]
    np.testing.assert_allclose(depth[hit], expected.depth[hit], rtol=1e-5)
    assert np.all(depth[~hit] == chiaro.addon.engine.final.BACKGROUND_DEPTH)
    # The camera is 6 m in front of and 3 m above the origin: the cube is ~6.7 m away.
    assert 3.0 < float(np.median(depth[hit])) < 20.0
    normal = np.stack([layers[f"ViewLayer.Normal.{c}"] for c in "XYZ"], axis=-1)
    np.testing.assert_allclose(np.linalg.norm(normal[hit], axis=-1), 1.0, atol=1e-4)
    # Most visible surface is the ground plane, whose normal is +Z.
    assert np.median(normal[hit][:, 2]) > 0.99
    for light in ("Lamp", "Key Light"):
        shadow = layers[f"ViewLayer.Shadow {light}.X"]
        np.testing.assert_allclose(shadow, expected.shadow[expected.light_names.index(light)], atol=1e-6)
        assert shadow.min() >= 0.0 and shadow.max() <= 1.0
        if technique == "raytraced":
            # The cube casts a shadow on the ground for each light.
            assert (shadow[hit] < 0.5).mean() > 0.01, f"no shadow of the cube in 'Shadow {light}'"


def test_compositor_sees_the_passes(bpy, chiaro, simple_scene):
    # update_render_passes declares the passes for the Render Layers node.
    bpy.context.view_layer.use_pass_z = True
    scene = simple_scene
    final = chiaro.addon.engine.final
    names = [p[0] for p in final.wanted_passes(bpy.context.view_layer, scene.chiaro,
                                                final.light_names(scene, bpy.context.view_layer))]
    assert names == ["Depth", "Shadow Lamp"]
    scene.chiaro.use_pass_shadow = False
    assert [p[0] for p in final.wanted_passes(bpy.context.view_layer, scene.chiaro, ["Lamp"])] == ["Depth"]


def test_animation_writes_one_file_per_frame(bpy, chiaro, simple_scene, tmp_path):
    scene = simple_scene
    scene.chiaro.shadows = "none"
    scene.frame_start, scene.frame_end = 1, 3
    cube = bpy.data.objects["Cube"]
    for frame, x in ((1, -1.5), (3, 1.5)):
        cube.location.x = x
        cube.keyframe_insert("location", frame=frame)
    scene.render.image_settings.file_format = "PNG"
    scene.render.filepath = str(tmp_path / "frame_")
    assert bpy.ops.render.render(animation=True) == {"FINISHED"}
    files = sorted(os.listdir(tmp_path))
    assert files == ["frame_0001.png", "frame_0002.png", "frame_0003.png"], files
    frames = [read_image(str(tmp_path / f))[0] for f in files]
    assert all(f.shape == (HEIGHT, WIDTH, 3) or f.shape == (HEIGHT, WIDTH, 4) for f in frames)
    # The cube moves: consecutive frames differ.
    assert np.abs(frames[0] - frames[1]).max() > 0.1 and np.abs(frames[1] - frames[2]).max() > 0.1


def test_no_lights_renders_the_ambient_term_with_a_warning(bpy, chiaro, empty_file, tmp_path):
    scene = build_simple_scene(bpy, light=False)
    scene.chiaro.shadows = "none"
    scene.chiaro.ambient_source = "constant"
    scene.chiaro.ambient = (0.2, 0.2, 0.2)
    rgba = _combined(_f12_exr(bpy, scene, tmp_path / "ambient.exr", passes=False))
    expected = chiaro.core.render(_export(bpy, chiaro, scene), **scene.chiaro.render_options())
    np.testing.assert_allclose(rgba[..., :3], expected.color, atol=1e-5)
    assert rgba[..., :3].max() > 0.05


def test_empty_mesh_scene_reports_a_clear_error(bpy, chiaro, empty_file):
    scene = build_simple_scene(bpy)
    for name in ("Ground", "Cube"):
        bpy.data.objects.remove(bpy.data.objects[name])
    ob = bpy.data.objects.new("Hollow", bpy.data.meshes.new("Hollow"))
    scene.collection.objects.link(ob)
    with pytest.raises(RuntimeError) as info:
        bpy.ops.render.render()
    message = str(info.value)
    assert "Chiaro" in message and "nothing to render" in message and "Hollow" in message
    assert "Traceback" not in message


@pytest.mark.parametrize("case", ["power", "camera_scale"])
def test_f12_reports_user_errors_in_blender_words(bpy, chiaro, empty_file, case):
    scene = build_simple_scene(bpy)
    if case == "power":
        bpy.data.lights["Lamp"].energy = -12.67
        expected = "Light 'Lamp': Power is -12.67 W; use a finite power >= 0"
    else:
        scene.camera.scale = (1.0, 0.0, 1.0)
        expected = "Camera 'Camera': Scale is (1, 0, 1) in world space"
    with pytest.raises(RuntimeError) as info:
        bpy.ops.render.render()
    message = str(info.value)
    assert expected in message and "Traceback" not in message
    assert "intensity" not in message and "invertible transform" not in message


def test_unavailable_technique_is_reported_not_raised(bpy, chiaro, simple_scene):
    core = chiaro.core
    settings = simple_scene.chiaro
    settings.shadow_map_resolution = 16
    for technique in ("raytraced", "shadow_map", "psm", "shadow_volume"):
        settings.shadows = technique
        if shadow_technique_available(chiaro, technique):
            assert bpy.ops.render.render() == {"FINISHED"}
        else:
            with pytest.raises(RuntimeError) as info:
                bpy.ops.render.render()
            assert str(info.value).count("\n") <= 1 and "Chiaro" in str(info.value), str(info.value)
    assert core  # the package stays importable after a failed render


class _FakeEngine:
    def __init__(self, break_after):
        self.calls, self.break_after, self.bar = 0, break_after, []

    def test_break(self):
        self.calls += 1
        return self.calls > self.break_after

    def update_progress(self, value):
        self.bar.append(value)

    def update_stats(self, *_):
        pass


def test_render_progress_maps_stages_and_cancels(chiaro, simple_scene):
    jobs = chiaro.addon.jobs
    engine = _FakeEngine(break_after=3)
    progress = jobs.EngineProgress(engine).stage(0.1, 0.9)
    progress(0.0, "a")
    progress(0.5, "b")
    progress(1.0, "c")
    assert engine.bar == pytest.approx([0.1, 0.5, 0.9])
    with pytest.raises(chiaro.core.Cancelled):
        progress(1.0, "d")
    # core.render stops at the first callback after Esc.
    core_scene = chiaro.addon.export.export_scene(
        __import__("bpy").context.evaluated_depsgraph_get(), resolution=(WIDTH, HEIGHT))
    engine = _FakeEngine(break_after=1)
    with pytest.raises(chiaro.core.Cancelled):
        chiaro.core.render(core_scene, progress=jobs.EngineProgress(engine))


# --------------------------------------------------------------------------
# viewport (no GPU in the bpy module: the camera math and the worker)
# --------------------------------------------------------------------------

def _camera_view(bpy, scene, width, height):
    """view_matrix and window_matrix as a viewport looking through the scene camera gives them."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    cam = scene.camera
    view_matrix = cam.matrix_world.inverted()
    window_matrix = cam.calc_matrix_camera(depsgraph, x=width, y=height)
    return np.array(view_matrix), np.array(window_matrix)


def test_view_camera_reproduces_the_scene_camera(bpy, chiaro, simple_scene):
    viewport = chiaro.addon.engine.viewport
    view, window = _camera_view(bpy, simple_scene, WIDTH, HEIGHT)
    vc = viewport.view_camera(view, window, WIDTH, HEIGHT)
    exported = _export(bpy, chiaro, simple_scene).camera
    assert (vc.camera.width, vc.camera.height) == (WIDTH, HEIGHT)
    assert vc.camera.fov_deg == pytest.approx(exported.fov_deg, rel=1e-5)
    np.testing.assert_allclose(vc.camera.world_from_camera, exported.world_from_camera, atol=1e-5)
    np.testing.assert_allclose(vc.placement, (0, 0, WIDTH, HEIGHT), atol=1e-4)


def test_view_camera_off_centre_and_orthographic(chiaro):
    viewport = chiaro.addon.engine.viewport
    n, f = 0.1, 100.0
    # An off-centre frustum: ndc = p00 u - p02 with p02 = 0.5 shifts the view right.
    p = np.zeros((4, 4))
    p[0, 0], p[1, 1], p[0, 2] = 2.0, 2.0 * 4 / 3, 0.5
    p[2, 2], p[2, 3], p[3, 2] = -(f + n) / (f - n), -2 * f * n / (f - n), -1.0
    vc = viewport.view_camera(np.eye(4), p, 400, 300, max_pixels=10**7)
    x0, y0, x1, y1 = vc.placement
    # The region shows u in [(0.5-1)/2, (0.5+1)/2] = [-0.25, 0.75]; the symmetric
    # image spans [-0.75, 0.75], so it starts 0.5 / 1.0 * 400 = 200 px left of the region.
    assert x0 == pytest.approx(-200, abs=1) and x1 == pytest.approx(400, abs=1)
    assert y0 == pytest.approx(0, abs=1) and y1 == pytest.approx(300, abs=1)
    assert vc.camera.near == pytest.approx(n, rel=1e-6) and vc.camera.far == pytest.approx(f, rel=1e-6)
    assert vc.camera.fov_deg == pytest.approx(2 * math.degrees(math.atan(1 / p[1, 1])), rel=1e-6)
    # Orthographic, near behind the view point: the eye moves back, the image does not change.
    o = np.eye(4)
    o[0, 0], o[1, 1] = 0.1, 0.1 * 4 / 3
    o[2, 2], o[2, 3] = -2 / (f - (-f)), -(f + (-f)) / (f - (-f))
    vc = viewport.view_camera(np.eye(4), o, 400, 300, max_pixels=400 * 300)
    assert vc.camera.projection == "orthographic"
    assert vc.camera.ortho_height == pytest.approx(2 / o[1, 1])
    assert vc.camera.near == 0.0 and vc.camera.far == pytest.approx(2 * f)
    assert vc.camera.eye[2] == pytest.approx(f)
    # A large view is rendered at most max_pixels and scaled up.
    vc = viewport.view_camera(np.eye(4), p, 2000, 1500, max_pixels=200 * 150)
    assert vc.camera.width * vc.camera.height <= 200 * 150 * 1.01


def test_viewport_session_preview_then_full_without_blocking(bpy, chiaro, simple_scene):
    viewport = chiaro.addon.engine.viewport
    scene = simple_scene
    scene.chiaro.shadows = "none"
    width, height = 160, 120
    view, window = _camera_view(bpy, scene, width, height)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    core_scene = chiaro.addon.export.export_scene(depsgraph, view=(view, window, width, height))
    frames = []
    session = viewport.ViewportSession(on_frame=lambda: frames.append(session.frame))
    try:
        start = time.perf_counter()
        session.set_scene(core_scene, scene.chiaro.render_options(), False, divisor=4)
        session.set_view(viewport.view_camera(view, window, width, height))
        queued = time.perf_counter() - start
        assert queued < 0.05, f"queuing a viewport render blocked the UI for {queued:.3f} s"
        assert session.wait_idle(60.0)
        assert session.error is None
        shapes = [f.rgba.shape[:2] for f in frames]
        assert shapes == [(height // 4, width // 4), (height, width)], shapes
        assert [f.full for f in frames] == [False, True]
        # The full frame is the scene camera's render (the view is the camera's).
        expected = chiaro.core.render(_export_at(bpy, chiaro, scene, width, height),
                                      **scene.chiaro.render_options())
        np.testing.assert_allclose(frames[-1].rgba[::-1, :, :3], expected.color, atol=2e-3)
        # A new view queues a new render; the same view does not.
        session.set_view(viewport.view_camera(view, window, width, height))
        assert session.wait_idle(10.0) and len(frames) == 2
        view2 = view.copy()
        view2[0, 3] += 0.5
        session.set_view(viewport.view_camera(view2, window, width, height))
        assert session.wait_idle(60.0) and len(frames) == 4
    finally:
        session.stop()
        session.join(10.0)
    assert not session._thread.is_alive()


def test_viewport_shows_the_world(bpy, chiaro, simple_scene):
    """The viewport renders the exported world as F12 does: its background and its ambient."""
    viewport = chiaro.addon.engine.viewport
    scene = simple_scene
    scene.chiaro.shadows = "none"
    scene.chiaro.ambient_source = "world"
    world = bpy.data.worlds.new("Viewport world")
    if world.node_tree is None:
        world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.2, 0.3, 0.5, 1.0)
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 1.5
    scene.world = world
    width, height = 80, 60
    view, window = _camera_view(bpy, scene, width, height)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    core_scene = chiaro.addon.export.export_scene(depsgraph, view=(view, window, width, height))
    assert core_scene.environment is not None
    frames = []
    session = viewport.ViewportSession(on_frame=lambda: frames.append(session.frame))
    try:
        session.set_scene(core_scene, scene.chiaro.render_options(), False, divisor=1)
        session.set_view(viewport.view_camera(view, window, width, height))
        assert session.wait_idle(60.0) and session.error is None
    finally:
        session.stop()
        session.join(10.0)
    rgba = frames[-1].rgba[::-1]
    expected = chiaro.core.render(_export_at(bpy, chiaro, scene, width, height), **scene.chiaro.render_options())
    np.testing.assert_allclose(rgba[..., :3], expected.color, atol=2e-3)
    uncovered = expected.triangle < 0
    assert uncovered.any(), "the test scene should show some background"
    np.testing.assert_allclose(rgba[uncovered][:, :3], np.broadcast_to((0.3, 0.45, 0.75), (uncovered.sum(), 3)),
                               rtol=1e-5)


def _export_at(bpy, chiaro, scene, width, height):
    depsgraph = bpy.context.evaluated_depsgraph_get()
    return chiaro.addon.export.export_scene(depsgraph, camera_object=scene.camera, resolution=(width, height))


def test_viewport_session_newer_job_cancels_the_running_one(bpy, chiaro, simple_scene):
    viewport = chiaro.addon.engine.viewport
    scene = simple_scene
    scene.chiaro.shadows = "none"
    width, height = 320, 240
    view, window = _camera_view(bpy, scene, width, height)
    core_scene = _export_at(bpy, chiaro, scene, width, height)
    session = viewport.ViewportSession()
    try:
        session.set_scene(core_scene, scene.chiaro.render_options(), False, divisor=1)
        for dx in np.linspace(0.0, 1.0, 6):  # six edits in a row, as while dragging
            v = view.copy()
            v[0, 3] += dx
            session.set_view(viewport.view_camera(v, window, width, height))
        assert session.wait_idle(60.0)
        # Only the last view's image is kept (the others were cancelled or replaced).
        last = viewport.view_camera(v, window, width, height)
        assert session.frame is not None and session.frame.full
        assert session._done_key == (session._scene_version, last.key)
    finally:
        session.stop()


# --------------------------------------------------------------------------
# viewport updates: nothing re-exported or rebuilt that did not change
# --------------------------------------------------------------------------

class _ViewportEngine:
    """What view_update needs of a RenderEngine (the session lives on it)."""

    def __init__(self):
        self.session = None

    def update_stats(self, *_):
        pass


class _Region:
    def __init__(self, width, height):
        self.width, self.height = width, height


class _RegionData:
    def __init__(self, view_matrix, window_matrix):
        self.view_matrix, self.window_matrix = view_matrix, window_matrix


class _ViewContext:
    """A viewport's context: its region, its view, the preferences."""

    def __init__(self, bpy, scene, width, height):
        depsgraph = bpy.context.evaluated_depsgraph_get()
        cam = scene.camera
        self.region = _Region(width, height)
        self.region_data = _RegionData(cam.matrix_world.inverted(), cam.calc_matrix_camera(depsgraph, x=width,
                                                                                            y=height))
        self.preferences = bpy.context.preferences


class _Viewport:
    """Drives the engine's own view_update from Blender's depsgraph updates, as Rendered mode does
    (the depsgraph_update_post handler hands the same depsgraph, with its ``updates``)."""

    def __init__(self, bpy, chiaro, scene, width, height):
        self.bpy, self.viewport = bpy, chiaro.addon.engine.viewport
        self.engine, self.context = _ViewportEngine(), _ViewContext(bpy, scene, width, height)
        self.width, self.height = width, height
        bpy.app.handlers.depsgraph_update_post.append(self._handler)

    def _handler(self, scene, depsgraph):
        self.viewport.view_update(self.engine, self.context, depsgraph)

    def edit(self, change=None):
        """Apply ``change``, let Blender evaluate (view_update runs), set the view as view_draw does, wait."""
        if change is None:      # Rendered mode starts: Blender calls view_update with the whole scene
            self.viewport.view_update(self.engine, self.context, self.bpy.context.evaluated_depsgraph_get())
        else:
            change()
            self.bpy.context.view_layer.update()
        session = self.engine.session
        rd = self.context.region_data
        session.set_view(self.viewport.view_camera(rd.view_matrix, rd.window_matrix, self.width, self.height))
        assert session.wait_idle(120.0)
        assert session.error is None, session.error
        return session

    def close(self):
        self.bpy.app.handlers.depsgraph_update_post.remove(self._handler)
        if self.engine.session is not None:
            self.viewport.free(self.engine)
            self.engine.session.join(10.0)


def _counts(session):
    full = session.renderers["full"]
    return dict(exports=session.mesh_cache.reads, geometry=full.builds["geometry"], embree=full.builds["embree"],
                visibility=full.builds["visibility"], rows=full.builds["shadow rows"])


def _fresh_view_render(bpy, chiaro, scene, vp):
    """core.render of a fresh export of the viewport's view: what the kept renderer must equal."""
    rd = vp.context.region_data
    depsgraph = bpy.context.evaluated_depsgraph_get()
    exported = chiaro.addon.export.export_scene(depsgraph, view=(rd.view_matrix, rd.window_matrix, vp.width,
                                                                 vp.height))
    view = vp.viewport.view_camera(rd.view_matrix, rd.window_matrix, vp.width, vp.height)
    fields = dict(meshes=exported.meshes, materials=exported.materials, lights=exported.lights,
                  camera=view.camera, ambient=exported.ambient, depth_cue=exported.depth_cue)
    return chiaro.core.render(chiaro.core.Scene(**fields), **scene.chiaro.render_options())


def test_viewport_updates_reexport_and_rebuild_only_what_changed(bpy, chiaro, simple_scene):
    scene = simple_scene
    technique = "raytraced" if shadow_technique_available(chiaro, "raytraced") else "shadow_volume"
    scene.chiaro.shadows = technique
    # A second, denser mesh: the one the edits leave alone.
    bpy.ops.mesh.primitive_uv_sphere_add(segments=48, ring_count=24, radius=0.6, location=(-1.5, 1.0, 0.6))
    sphere = bpy.context.active_object
    vp = _Viewport(bpy, chiaro, scene, 160, 120)
    try:
        session = vp.edit()
        first = _counts(session)
        assert first["exports"] == 3 and first["geometry"] == 1 and first["visibility"] == 1
        assert set(session.renderers) == {"preview", "full"}
        if technique == "raytraced":
            assert first["embree"] == 1, "the preview and the full frame share one Embree scene"
        shown = session.frame.rgba.copy()

        def expect_frame(label):
            want = _fresh_view_render(bpy, chiaro, scene, vp)
            got = session.frame.rgba[::-1, :, :3]
            assert np.array_equal(got, want.color), f"{label}: the kept renderer's frame differs from a fresh render"

        lamp = bpy.data.objects["Lamp"]
        version = session.frame.version
        vp.edit(lambda: setattr(lamp, "location", (1.0, -2.0, 3.5)))
        assert session.frame.version == version + 1 and session.frame.full, \
            "a light edit keeps the camera pass: the full frame at once, no preview"
        after = _counts(session)
        assert after["exports"] == first["exports"], "moving a light re-exported a mesh"
        assert (after["geometry"], after["embree"], after["visibility"]) == (
            first["geometry"], first["embree"], first["visibility"]), "moving a light rebuilt the scene"
        assert after["rows"] == first["rows"] + 1, "one light moved: one shadow row"
        assert not np.array_equal(session.frame.rgba, shown), "the light moved, the image did not"
        expect_frame("light moved")

        before = after
        bsdf = next(n for n in bpy.data.materials["Red"].node_tree.nodes if n.type == "BSDF_PRINCIPLED")
        vp.edit(lambda: setattr(bsdf.inputs["Base Color"], "default_value", (0.1, 0.7, 0.2, 1.0)))
        after = _counts(session)
        assert after == before, "changing a material re-exported or rebuilt something"
        expect_frame("material changed")

        before = after
        version = session.frame.version
        vp.edit(lambda: setattr(sphere, "location", (-1.4, 1.2, 0.8)))
        assert session.frame.version == version + 2, "an object moved: the preview, then the full frame"
        after = _counts(session)
        assert after["exports"] == before["exports"], "moving an object re-read its mesh"
        assert after["geometry"] == before["geometry"] + 1 and after["visibility"] == before["visibility"] + 1
        expect_frame("object moved")

        before = after
        cube = bpy.data.objects["Cube"]

        def edit_cube():
            cube.data.vertices[7].co.z += 0.4
            cube.data.update()

        vp.edit(edit_cube)
        after = _counts(session)
        assert after["exports"] == before["exports"] + 1, "editing one mesh re-reads that mesh alone"
        assert after["geometry"] == before["geometry"] + 1
        if technique == "raytraced":
            assert after["embree"] == before["embree"] + 1
        expect_frame("mesh edited")
        # The user's scene is read, never changed.
        assert tuple(cube.data.vertices[7].co) == pytest.approx((0.5, 0.5, 1.4))
        assert tuple(lamp.location) == pytest.approx((1.0, -2.0, 3.5))
        assert len(bpy.data.meshes) == 3 and len(bpy.data.objects) == 5
    finally:
        vp.close()


def test_viewport_updates_of_shared_meshes_and_deleted_objects(bpy, chiaro, simple_scene):
    scene = simple_scene
    scene.chiaro.shadows = "raytraced" if shadow_technique_available(chiaro, "raytraced") else "shadow_volume"
    cube = bpy.data.objects["Cube"]
    twin = bpy.data.objects.new("Twin", cube.data)          # a linked duplicate: the same mesh datablock
    twin.location = (1.6, 1.2, 0.0)
    scene.collection.objects.link(twin)
    vp = _Viewport(bpy, chiaro, scene, 160, 120)
    try:
        session = vp.edit()
        assert session.mesh_cache.reads == 3

        def check(label):
            want = _fresh_view_render(bpy, chiaro, scene, vp)
            assert np.array_equal(session.frame.rgba[::-1, :, :3], want.color), label

        def edit_shared():
            cube.data.vertices[7].co.z += 0.5
            cube.data.update()

        vp.edit(edit_shared)
        assert session.mesh_cache.reads == 5, "both users of the edited mesh are read again, the ground is not"
        check("shared mesh edited")
        vp.edit(lambda: bpy.data.objects.remove(twin))
        assert session.mesh_cache.reads == 5
        assert len(session.renderers["full"].scene.meshes) == 2
        check("object deleted")
    finally:
        vp.close()
