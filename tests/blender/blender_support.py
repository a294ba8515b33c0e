"""Helpers of the Blender tests (imported by conftest.py and the tests)."""

import importlib
import math

import numpy as np

PACKAGE = "bl_ext.user_default.chiaro"


def install_extension(bpy, zip_path):
    """Install and enable the zip as a user would; return the package module."""
    result = bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default",
                                                      enable_on_install=True)
    assert result == {"FINISHED"}, f"package_install_files returned {result}"
    assert PACKAGE in bpy.context.preferences.addons, "the extension was installed but not enabled"
    return importlib.import_module(PACKAGE)


def empty_linear_scene(bpy, width, height):
    """An empty file's scene at ``width`` x ``height`` (100 %) whose view transform leaves
    linear values alone (Standard, no look, exposure 0, gamma 1): the pixels Cycles and
    Chiaro are compared by."""
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    return scene


def aim(ob, target):
    """Turn ``ob`` (a camera or a light, which look down their local -Z with +Y up) toward the
    point ``target``."""
    from mathutils import Vector
    ob.rotation_euler = (Vector(target) - ob.location).to_track_quat("-Z", "Y").to_euler()


def add_camera(bpy, scene, location, rotation=None, lens=None, target=None):
    """A camera object "Camera" at ``location``, turned by Euler ``rotation`` (radians) or toward
    the point ``target``, with the focal length ``lens`` (mm) if given, linked to ``scene`` and
    made its camera."""
    assert (rotation is None) != (target is None), "give a rotation or a target"
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    cam.location = location
    if target is None:
        cam.rotation_euler = rotation
    else:
        aim(cam, target)
    if lens is not None:
        cam.data.lens = lens
    scene.collection.objects.link(cam)
    scene.camera = cam
    return cam


def ball_camera(bpy, scene):
    """The camera of the ball tests: 6 m in front of :func:`principled_ball`, 1.5 m up, 35 mm."""
    return add_camera(bpy, scene, (0.0, -6.0, 1.5), (math.radians(80), 0.0, 0.0), lens=35.0)


def principled_ball(bpy, name, **inputs):
    """A smooth-shaded UV sphere (96 x 48, radius 1, centre (0, 0, 1)) with a new Principled
    material ``name`` whose inputs are ``inputs`` (socket name -> value, with "_" for " ":
    Base_Color=(r, g, b, 1)); returns the object."""
    bpy.ops.mesh.primitive_uv_sphere_add(segments=96, ring_count=48, radius=1.0, location=(0.0, 0.0, 1.0))
    ob = bpy.context.active_object
    for poly in ob.data.polygons:
        poly.use_smooth = True
    material = bpy.data.materials.new(name)
    if material.node_tree is None:
        material.use_nodes = True
    bsdf = next(n for n in material.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    for socket, value in inputs.items():
        bsdf.inputs[socket.replace("_", " ")].default_value = value
    ob.data.materials.append(material)
    return ob


def build_simple_scene(bpy, width=64, height=48, light=True, camera=True):
    """A ground plane, a cube, a point light and a camera; the engine is Chiaro.

    Everything is made with the data API (no operators), so the scene is the
    same in every Blender version.
    """
    scene = bpy.context.scene
    scene.render.engine = "CHIARO"
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    scene.view_settings.view_transform = "Standard"

    def add_mesh(name, vertices, faces, location=(0.0, 0.0, 0.0)):
        mesh = bpy.data.meshes.new(name)
        mesh.from_pydata(vertices, [], faces)
        mesh.update()
        ob = bpy.data.objects.new(name, mesh)
        ob.location = location
        scene.collection.objects.link(ob)
        return ob

    add_mesh("Ground", [(-4, -4, 0), (4, -4, 0), (4, 4, 0), (-4, 4, 0)], [(0, 1, 2, 3)])
    cube_v = [(x, y, z) for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (0.0, 1.0)]
    # Vertex index = 4 x + 2 y + z (each 0 or 1); faces counter-clockwise seen from outside.
    cube_f = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    add_mesh("Cube", cube_v, cube_f)
    material = bpy.data.materials.new("Red")
    material.diffuse_color = (0.8, 0.1, 0.1, 1.0)
    if material.node_tree is None:  # Blender 4.x; 5.x materials always have nodes
        material.use_nodes = True
    bsdf = next(n for n in material.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    bsdf.inputs["Base Color"].default_value = (0.8, 0.1, 0.1, 1.0)
    bpy.data.objects["Cube"].data.materials.append(material)
    if light:
        lamp = bpy.data.lights.new("Lamp", "POINT")
        lamp.energy = 800.0
        lamp.shadow_soft_size = 0.0
        lamp_ob = bpy.data.objects.new("Lamp", lamp)
        lamp_ob.location = (2.0, -1.0, 4.0)
        scene.collection.objects.link(lamp_ob)
    if camera:
        add_camera(bpy, scene, (0.0, -6.0, 3.0), (1.1, 0.0, 0.0))
    return scene


def read_image(path):
    """(H, W, C) float32 pixels of an image file, row 0 at the top (core's order),
    and the channel names."""
    import pytest

    oiio = pytest.importorskip("OpenImageIO")
    inp = oiio.ImageInput.open(path)
    assert inp is not None, f"cannot open {path}: {oiio.geterror()}"
    try:
        pixels = inp.read_image(format="float")
        names = list(inp.spec().channelnames)
    finally:
        inp.close()
    return pixels, names


def read_exr_layers(path):
    """Every channel of a (multi-part, multilayer) EXR: {channel name: (H, W) float32}."""
    import pytest

    oiio = pytest.importorskip("OpenImageIO")
    inp = oiio.ImageInput.open(path)
    assert inp is not None, f"cannot open {path}: {oiio.geterror()}"
    channels = {}
    try:
        part = 0
        while inp.seek_subimage(part, 0):
            pixels = inp.read_image(format="float")
            for i, name in enumerate(inp.spec().channelnames):
                channels[name] = pixels[..., i]
            part += 1
    finally:
        inp.close()
    return channels


def shadow_technique_available(chiaro, technique):
    """Whether core can run a shadow technique here (it may be missing or unimplemented)."""
    core = chiaro.core
    scene = core.Scene([core.Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])], [core.Material()],
                       [core.PointLight([0, 0, 3])],
                       core.Camera.look_at([0.3, 0.3, 2], [0.3, 0.3, 0], up=(0, 1, 0), width=8, height=8))
    try:
        core.render(scene, shadows=technique)
    except Exception:
        return False
    return True


def set_multilayer_exr(image_settings):
    """Multilayer EXR output in Blender 4.x ('OPEN_EXR_MULTILAYER') and 5.x (media type)."""
    if hasattr(image_settings, "media_type"):
        image_settings.media_type = "MULTI_LAYER_IMAGE"
        image_settings.file_format = "OPEN_EXR_MULTILAYER"
    else:
        image_settings.file_format = "OPEN_EXR_MULTILAYER"
    image_settings.color_depth = "32"


class RecordingLayout:
    """A stand-in for a panel's ``bpy.types.UILayout`` that records what ``draw`` shows.

    ``rows`` holds ("prop", datablock, property, text) and ("label", text) in
    order; a property that does not exist on its datablock fails at once, as
    Blender would report it.
    """

    def __init__(self, rows=None):
        self.rows = [] if rows is None else rows
        self.use_property_split = self.use_property_decorate = self.active = False
        self.alignment = "EXPAND"

    def prop(self, data, name, text=None, **_options):
        assert hasattr(data, name), f"{type(data).__name__} has no property {name!r}"
        self.rows.append(("prop", data, name, text))

    def label(self, text="", **_options):
        self.rows.append(("label", text))

    def _child(self, *_args, **_options):
        return RecordingLayout(self.rows)

    row = column = split = box = _child

    def draw(self, panel_class, context):
        """Run ``panel_class.draw`` on this layout; returns the rows."""
        from types import SimpleNamespace

        panel = SimpleNamespace(layout=self, split_layout=lambda: self)
        panel_class.draw(panel, context)
        return self.rows


# Cycles renders kept for the session, keyed by their test module's own names: pytest imports a
# test module under a name of its own (--import-mode=importlib), so a second module that imports
# it gets another copy, and a cache kept in the test module would render everything twice.
CYCLES_RENDERS = {}


def render_cycles_direct(bpy, scene, path, samples=16, transparent=False):
    """Cycles' direct light only: the reference of Chiaro's local lighting, written to ``path``
    (EXR) and read back as (H, W, C) float32 pixels, row 0 at the top.

    No bounces, no caustics, no denoising, a fixed seed, and a filter width of
    0.01 pixel so that each pixel is sampled at its centre, as Chiaro does;
    ``transparent``: Film > Transparent (alpha 0 where nothing is hit).
    """
    scene.render.engine = "CYCLES"
    cycles = scene.cycles
    cycles.device = "CPU"
    cycles.samples = samples
    cycles.use_adaptive_sampling = False
    cycles.use_denoising = False
    cycles.max_bounces = 0
    cycles.diffuse_bounces = cycles.glossy_bounces = cycles.transmission_bounces = 0
    cycles.caustics_reflective = cycles.caustics_refractive = False
    cycles.filter_width = 0.01
    cycles.seed = 0
    scene.render.film_transparent = transparent
    settings = scene.render.image_settings
    settings.file_format = "OPEN_EXR"
    settings.color_depth = "32"
    scene.render.filepath = path
    bpy.ops.render.render(write_still=True)
    return np.asarray(read_image(path)[0])
