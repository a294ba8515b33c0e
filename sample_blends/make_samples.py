"""Make Chiaro's sample scenes: ``python sample_blends/make_samples.py [NAME ...] [--output-dir DIR]``.

Run from the repository root with the bpy module, or with a Blender binary
(4.2 or later)::

    blender -b --factory-startup --python sample_blends/make_samples.py -- [NAME ...] [--output-dir DIR]

Writes ``NAME.blend`` for each scene in :data:`SAMPLES` (all of them by
default) next to this script, or into ``DIR``.  A .blend is written in the
format of the Blender that runs the script, and Blender cannot open files of
a newer version than its own: the committed files are Blender 5.0's (the
bpy module of requirements.txt); ``--output-dir`` makes copies for an older
Blender without touching them.  Everything is built from fixed numbers, so
every run makes the same scenes.

The files are saved as ordinary .blend files (with Blender's factory window
layout, opening on the camera view and the Render properties), holding no
path of the machine that made them (:func:`forget_file_browser_folders`).

Each scene uses the Standard view transform (so colours read as the
lecture's formulas give them), Chiaro as render engine and its settings in
``scene.chiaro``; both need the add-on's classes, so :func:`main` registers
the repository's add-on first unless it is already registered (as in the
tests, where the installed extension is enabled).  Standard clips at 1, so
light powers and ground colours are chosen to keep the lit ground of every
scene well below it (the mean of its lit pixels between 0.1 and 0.85 in
Chiaro's render, tested): the images keep their gradients, highlights and
shadows.

The scenes (issue 4):

``showcase``
    Plastic, metal (gold, chrome) and matte objects on a ground plane, lit
    by a point and a spot light; ray-traced shadows.  The chrome ball keeps
    a live Subdivision Surface modifier.
``shadow_volumes``
    Closed meshes only (boxes, an icosphere, a torus) and a camera placed
    inside the shadow volume of a roof slab, the case where z-pass counting
    fails and z-fail works (slides 71-72).
``psm_checkerboard``
    The lecture's perspective-shadow-map scene (slide 82): a large
    checkerboard (alternating material ids on a grid of quads) with a few
    posts, a sun and a camera close to the board.
``shading``
    A low-poly sphere with a small highlight (Blinn-Phong, shininess ~250)
    and a 12-sided cylinder with sharp rims (per-corner normals): flat
    shading shows Mach bands, Gouraud misses the highlight, Phong shading
    keeps it (slides 52-55).
``lights``
    Three spotlights with spot exponents 1, 8 and 64 (slide 41), a point
    light with the lecture's linear attenuation (slide 40) and a row of
    posts fading into the depth-cue colour (slide 44).
``soft_shadows``
    Lights with a size (issue 11): a square area light, a point light with
    a radius and a sun with an angle over a ground with a box, a smooth
    sphere and a thin post standing on the ground, whose shadow is sharp at
    its foot and soft farther away (contact hardening); ray-traced soft
    shadows.
``reflections``
    Metals and glossy plastics in an HDR world the script makes with numpy
    (:func:`hdr_sky`, packed into the file): a chrome ball and a gold torus
    (environment mapping), a glossy plastic, a chrome ball whose material
    reflects by a reflection cube map and a standing mirror traced by rays
    (slides 15, 98); ``python -m core reflections`` puts the three kinds
    side by side.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import os
import sys

import bpy

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

# Resolution of every sample (kept small so that F12 in the tests is quick;
# raise it in Output properties for nicer pictures).
RESOLUTION = (320, 240)


# --------------------------------------------------------------------------
# building blocks
# --------------------------------------------------------------------------

def new_scene(name):
    """An empty scene with Chiaro's engine, the Standard view transform, no world light."""
    # read_homefile, not read_factory_settings: the latter also resets the
    # preferences and so would disable an enabled extension.
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    scene.name = name
    scene.render.resolution_x, scene.render.resolution_y = RESOLUTION
    scene.render.resolution_percentage = 100
    scene.render.filepath = f"//{name}_"
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    try:
        scene.render.engine = "CHIARO"
    except TypeError:   # the add-on is not registered: keep Blender's default engine
        pass
    world = bpy.data.worlds.new("World")
    scene.world = world
    node_tree(world)
    world.color = (0.0, 0.0, 0.0)
    background = world.node_tree.nodes.get("Background") if world.node_tree else None
    if background is not None:
        background.inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    return scene


def node_tree(datablock):
    """The node tree of a new material or world, made first where Blender does not make it.

    Blender 5.0 gives every new material and world a node tree; 4.x leaves
    ``node_tree`` None until ``use_nodes`` is switched on (an attribute that
    5.0 deprecates, so it is only touched where it is needed).
    """
    if datablock.node_tree is None:
        datablock.use_nodes = True
    return datablock.node_tree


def chiaro_settings(scene, **values):
    """Set ``scene.chiaro`` values (skipped when the add-on is not registered)."""
    settings = getattr(scene, "chiaro", None)
    if settings is None:
        return
    for key, value in values.items():
        setattr(settings, key, value)


def set_world_ambient(scene, rgb):
    """Chiaro's C_A and, for Cycles / EEVEE, a world of the same radiance (units.world_ambient)."""
    chiaro_settings(scene, ambient=rgb)
    scene.world.color = rgb
    background = scene.world.node_tree.nodes.get("Background") if scene.world.node_tree else None
    if background is not None:
        background.inputs["Color"].default_value = (*rgb, 1.0)


def principled(name, base_color, metallic=0.0, roughness=0.5, specular=0.5):
    """A material whose Principled BSDF has the given base colour, metallic, roughness, specular level."""
    mat = bpy.data.materials.new(name)
    node = node_tree(mat).nodes["Principled BSDF"]
    node.inputs["Base Color"].default_value = (*base_color, 1.0)
    node.inputs["Metallic"].default_value = metallic
    node.inputs["Roughness"].default_value = roughness
    node.inputs["Specular IOR Level"].default_value = specular
    mat.diffuse_color = (*base_color, 1.0)   # the viewport's Solid mode shows the same colour
    mat.metallic, mat.roughness = metallic, roughness
    return mat


def link(scene, obj):
    scene.collection.objects.link(obj)
    return obj


def mesh_object(scene, name, vertices, faces, material=None, smooth=False, location=(0.0, 0.0, 0.0)):
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(vertices, [], faces)
    mesh.validate()
    if smooth:
        mesh.shade_smooth()
    if material is not None:
        mesh.materials.append(material)
    obj = bpy.data.objects.new(name, mesh)
    obj.location = location
    return link(scene, obj)


# Shapes are built from explicit vertex and face lists (not bpy.ops.mesh
# primitives) so that every run makes the same vertices in the same order.

def uv_sphere(scene, name, material, segments, rings, radius, location, smooth=True):
    """A UV sphere: poles on +-Z, ``rings`` bands of ``segments`` faces (triangle fans at the poles)."""
    verts = [(0.0, 0.0, radius)]
    for j in range(1, rings):
        theta = math.pi * j / rings
        for i in range(segments):
            phi = 2.0 * math.pi * i / segments
            verts.append((radius * math.sin(theta) * math.cos(phi), radius * math.sin(theta) * math.sin(phi),
                          radius * math.cos(theta)))
    verts.append((0.0, 0.0, -radius))
    bottom = len(verts) - 1

    def ring(j, i):
        return 1 + (j - 1) * segments + i % segments

    faces = [(0, ring(1, i), ring(1, i + 1)) for i in range(segments)]
    for j in range(1, rings - 1):
        faces += [(ring(j, i), ring(j + 1, i), ring(j + 1, i + 1), ring(j, i + 1)) for i in range(segments)]
    faces += [(ring(rings - 1, i + 1), ring(rings - 1, i), bottom) for i in range(segments)]
    return mesh_object(scene, name, verts, faces, material, smooth=smooth, location=location)


def icosphere(scene, name, material, subdivisions, radius, location, smooth=False):
    """An icosahedron subdivided ``subdivisions`` times (each triangle into 4), projected to the sphere."""
    t = (1.0 + math.sqrt(5.0)) / 2.0
    verts = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t), (0, -1, -t), (0, 1, -t),
             (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    faces = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2),
             (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5),
             (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    verts = [tuple(c / math.sqrt(sum(x * x for x in v)) for c in v) for v in verts]
    def mid(a, b, midpoint):
        """Index of the (new) unit-length midpoint of edge (a, b)."""
        key = (min(a, b), max(a, b))
        if key not in midpoint:
            m = [(p + q) / 2.0 for p, q in zip(verts[a], verts[b], strict=True)]
            n = math.sqrt(sum(x * x for x in m))
            verts.append(tuple(x / n for x in m))
            midpoint[key] = len(verts) - 1
        return midpoint[key]

    for _ in range(subdivisions):
        midpoint = {}
        new_faces = []
        for a, b, c in faces:
            ab, bc, ca = mid(a, b, midpoint), mid(b, c, midpoint), mid(c, a, midpoint)
            new_faces += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = new_faces
    verts = [tuple(radius * x for x in v) for v in verts]
    return mesh_object(scene, name, verts, faces, material, smooth=smooth, location=location)


def torus(scene, name, material, major_segments, minor_segments, major_radius, minor_radius, location):
    verts, faces = [], []
    for i in range(major_segments):
        u = 2.0 * math.pi * i / major_segments
        for j in range(minor_segments):
            v = 2.0 * math.pi * j / minor_segments
            r = major_radius + minor_radius * math.cos(v)
            verts.append((r * math.cos(u), r * math.sin(u), minor_radius * math.sin(v)))
    for i in range(major_segments):
        for j in range(minor_segments):
            a = i * minor_segments + j
            b = ((i + 1) % major_segments) * minor_segments + j
            c = ((i + 1) % major_segments) * minor_segments + (j + 1) % minor_segments
            d = i * minor_segments + (j + 1) % minor_segments
            faces.append((a, b, c, d))
    return mesh_object(scene, name, verts, faces, material, smooth=True, location=location)


def cylinder(scene, name, material, vertices, radius, depth, location, smooth=True):
    """A closed cylinder along Z with n-gon caps; the side is smooth, the caps stay flat (sharp rims)."""
    h = depth / 2.0
    verts = [(radius * math.cos(2 * math.pi * i / vertices), radius * math.sin(2 * math.pi * i / vertices), z)
             for z in (-h, h) for i in range(vertices)]
    side = [(i, (i + 1) % vertices, vertices + (i + 1) % vertices, vertices + i) for i in range(vertices)]
    caps = [tuple(reversed(range(vertices))), tuple(range(vertices, 2 * vertices))]
    ob = mesh_object(scene, name, verts, side + caps, material, smooth=False, location=location)
    if smooth:
        mesh = ob.data
        mesh.polygons.foreach_set("use_smooth", [True] * vertices + [False, False])
        sharp = mesh.attributes.new("sharp_edge", "BOOLEAN", "EDGE")
        rims = {frozenset(e) for k in (0, vertices) for e in ((k + i, k + (i + 1) % vertices)
                                                             for i in range(vertices))}
        sharp.data.foreach_set("value", [frozenset(e.vertices) in rims for e in mesh.edges])
        mesh.update()
    return ob


def box(scene, name, center, size, material=None):
    """A closed axis-aligned box (6 quads) of ``size`` (x, y, z) around ``center``."""
    sx, sy, sz = (s / 2.0 for s in size)
    v = [(-sx, -sy, -sz), (sx, -sy, -sz), (sx, sy, -sz), (-sx, sy, -sz),
         (-sx, -sy, sz), (sx, -sy, sz), (sx, sy, sz), (-sx, sy, sz)]
    f = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
    return mesh_object(scene, name, v, f, material, location=center)


def ground(scene, name, size, material, subdivisions=1):
    """A square ground grid of ``subdivisions`` x ``subdivisions`` quads at z = 0."""
    n = subdivisions
    h = size / 2.0
    verts = [(-h + size * i / n, -h + size * j / n, 0.0) for j in range(n + 1) for i in range(n + 1)]
    faces = [(j * (n + 1) + i, j * (n + 1) + i + 1, (j + 1) * (n + 1) + i + 1, (j + 1) * (n + 1) + i)
             for j in range(n) for i in range(n)]
    return mesh_object(scene, name, verts, faces, material)


def aim(obj, target):
    """Rotate ``obj`` so that its -Z looks at ``target`` with +Y up (cameras, spots, suns)."""
    from mathutils import Vector

    direction = Vector(target) - obj.location
    obj.rotation_euler = direction.to_track_quat("-Z", "Y").to_euler()


def camera(scene, location, target, lens=40.0, clip_end=200.0):
    cam = bpy.data.cameras.new("Camera")
    cam.lens = lens
    cam.clip_start = 0.05
    cam.clip_end = clip_end
    obj = link(scene, bpy.data.objects.new("Camera", cam))
    obj.location = location
    aim(obj, target)
    scene.camera = obj
    return obj


def light(scene, name, kind, location, energy, target=None, color=(1.0, 1.0, 1.0), **settings):
    """A light; ``target`` aims spots and suns; other keywords set Light attributes."""
    data = bpy.data.lights.new(name, kind)
    data.energy = energy
    data.color = color
    data.shadow_soft_size = 0.0   # Chiaro's lights are points: hard shadows in Cycles too
    for key, value in settings.items():
        setattr(data, key, value)
    obj = link(scene, bpy.data.objects.new(name, data))
    obj.location = location
    if target is not None:
        aim(obj, target)
    return obj


def light_chiaro(obj, **values):
    """Set ``light.chiaro`` values (skipped when the add-on is not registered)."""
    settings = getattr(obj.data, "chiaro", None)
    if settings is None:
        return
    for key, value in values.items():
        setattr(settings, key, value)


# --------------------------------------------------------------------------
# the scenes
# --------------------------------------------------------------------------

def build_showcase():
    scene = new_scene("showcase")
    # A mid-grey ground: where the spot and the point light overlap it stays
    # near 0.5 (Standard shows it as light grey, not white) and the coloured
    # objects stand out against it.
    floor = principled("Floor", (0.5, 0.5, 0.5), roughness=0.9, specular=0.2)
    plastic = principled("Red Plastic", (0.8, 0.05, 0.04), roughness=0.3)
    metal = principled("Gold", (1.0, 0.71, 0.29), metallic=1.0, roughness=0.35)
    matte = principled("Blue Matte", (0.1, 0.25, 0.8), roughness=1.0, specular=0.0)
    chrome_material = principled("Chrome", (0.9, 0.9, 0.92), metallic=1.0, roughness=0.2)
    ground(scene, "Ground", 24.0, floor, subdivisions=24)   # fine enough for Gouraud to show the spot
    uv_sphere(scene, "Plastic Sphere", plastic, 48, 24, 0.8, (-1.9, 0.2, 0.8))
    gold_torus = torus(scene, "Gold Torus", metal, 64, 24, 0.7, 0.28, (0.3, 1.4, 0.28))
    gold_torus.rotation_euler = (0.0, 0.0, math.radians(20))
    # A coarse icosphere made round by a live Subdivision Surface modifier (the
    # export reads the evaluated mesh).
    chrome = icosphere(scene, "Chrome Ball", chrome_material, 2, 0.6, (0.1, -0.9, 0.6), smooth=True)
    subdivision = chrome.modifiers.new("Subdivision", "SUBSURF")
    subdivision.levels = subdivision.render_levels = 1
    cube = box(scene, "Matte Cube", (2.0, 0.2, 0.6), (1.2, 1.2, 1.2), matte)
    cube.rotation_euler = (0.0, 0.0, math.radians(30))
    light(scene, "Key Point", "POINT", (-3.0, -3.5, 4.5), energy=700.0)
    light(scene, "Spot", "SPOT", (3.5, -2.0, 5.0), energy=900.0, target=(0.5, 0.0, 0.0),
          spot_size=math.radians(50), spot_blend=0.3)
    camera(scene, (0.0, -7.0, 4.2), (0.0, 0.2, 0.3), lens=36.0)
    set_world_ambient(scene, (0.08, 0.08, 0.09))
    chiaro_settings(scene, lighting="blinn_phong", shading="phong", shadows="raytraced")
    return scene


def build_shadow_volumes():
    scene = new_scene("shadow_volumes")
    grey = principled("Grey", (0.75, 0.75, 0.75), roughness=0.8, specular=0.2)
    orange = principled("Orange", (0.9, 0.35, 0.05), roughness=0.4)
    green = principled("Green", (0.1, 0.6, 0.2), roughness=0.5)
    # The floor is a thin closed box: every mesh of the scene is closed, as
    # stencil shadow volumes require (slide 68).
    box(scene, "Floor", (0.0, 0.0, -0.1), (14.0, 14.0, 0.2), grey)
    box(scene, "Roof", (0.0, -2.0, 3.0), (3.0, 3.0, 0.2), grey)
    box(scene, "Pillar", (1.5, 1.5, 0.75), (0.6, 0.6, 1.5), orange)
    icosphere(scene, "Icosphere", green, 2, 0.6, (-1.2, 1.0, 0.6))
    torus(scene, "Torus", orange, 32, 12, 0.6, 0.2, (0.2, 2.6, 0.2))
    light(scene, "Point", "POINT", (0.0, -2.0, 6.0), energy=1500.0)
    # The camera is below the roof, straight under the light: inside the roof's
    # shadow volume, so z-pass counts one face too few everywhere (slide 71).
    camera(scene, (0.0, -2.5, 1.4), (0.2, 1.8, 0.3), lens=24.0)
    set_world_ambient(scene, (0.04, 0.04, 0.04))
    chiaro_settings(scene, lighting="blinn_phong", shading="phong", shadows="shadow_volume",
                    shadow_volume_mode="z_fail", compare_mode="shadows")
    return scene


def build_psm_checkerboard():
    scene = new_scene("psm_checkerboard")
    white = principled("Checker White", (0.85, 0.85, 0.85), roughness=0.9, specular=0.1)
    black = principled("Checker Black", (0.05, 0.05, 0.05), roughness=0.9, specular=0.1)
    posts = principled("Posts", (0.7, 0.5, 0.3), roughness=0.6)
    n, size = 40, 40.0
    board = ground(scene, "Checkerboard", size, white, subdivisions=n)
    board.data.materials.append(black)
    # A checker by geometry: polygon (i, j) of the n x n grid gets material (i + j) % 2.
    board.data.polygons.foreach_set("material_index", [(p % n + p // n) % 2 for p in range(n * n)])
    board.data.update()
    for k, (x, y) in enumerate(((-0.6, 1.2), (0.5, 2.0), (-0.2, 3.5), (1.4, 5.0), (-1.5, 7.0))):
        box(scene, f"Post {k + 1}", (x, y, 0.5), (0.12, 0.12, 1.0), posts)
    uv_sphere(scene, "Ball", posts, 32, 16, 0.35, (1.0, 1.0, 0.35))
    light(scene, "Sun", "SUN", (5.0, 8.0, 10.0), energy=3.0, target=(0.0, 0.0, 0.0), angle=0.0)
    # Close to the board and looking along it: the near squares cover many
    # pixels but few shadow-map texels with a uniform shadow map (slide 82).
    camera(scene, (0.0, -1.0, 0.8), (0.0, 4.0, 0.0), lens=26.0)
    set_world_ambient(scene, (0.08, 0.08, 0.09))
    chiaro_settings(scene, lighting="blinn_phong", shading="phong", shadows="psm", shadow_map_resolution=256,
                    compare_mode="shadows")
    return scene


def build_shading():
    scene = new_scene("shading")
    red = principled("Glossy Red", (0.7, 0.08, 0.06), roughness=0.3)
    blue = principled("Satin Blue", (0.1, 0.2, 0.7), roughness=0.45)
    # 10 x 6 faces: big enough facets for Mach bands under flat shading and for
    # Gouraud to miss the highlight that falls inside a face (slides 52-55).
    uv_sphere(scene, "Low-poly Sphere", red, 10, 6, 1.0, (-1.2, 0.0, 1.0))
    cylinder(scene, "Faceted Cylinder", blue, 12, 0.8, 2.0, (1.3, 0.3, 1.0))
    floor = principled("Floor", (0.5, 0.5, 0.5), roughness=0.9, specular=0.1)
    ground(scene, "Floor", 10.0, floor, subdivisions=8)
    # Bright enough for the highlight, dim enough that the lit facets stay in
    # mid-tones below 1, where flat shading's Mach bands show.
    light(scene, "Point", "POINT", (-1.5, -5.0, 4.0), energy=1200.0)
    camera(scene, (0.0, -6.0, 2.2), (0.0, 0.0, 0.9), lens=45.0)
    set_world_ambient(scene, (0.04, 0.04, 0.04))
    chiaro_settings(scene, lighting="blinn_phong", shading="flat", shadows="none", normal_weighting="angle",
                    compare_mode="lighting_shading")
    return scene


def build_lights():
    scene = new_scene("lights")
    floor = principled("Floor", (0.6, 0.6, 0.6), roughness=0.9, specular=0.1)
    posts = principled("Posts", (0.8, 0.6, 0.4), roughness=0.5)
    # A fine grid so that Gouraud shading can follow the spots' falloff.
    ground(scene, "Floor", 24.0, floor, subdivisions=48)
    for k, x in enumerate((-4.0, 0.0, 4.0)):
        box(scene, f"Post {k + 1}", (x + 0.9, 1.4, 0.4), (0.3, 0.3, 0.8), posts)
    for k in range(6):
        box(scene, f"Far Post {k + 1}", (-5.0, 4.0 + 3.5 * k, 0.75), (0.5, 0.5, 1.5), posts)
    for x, exponent in ((-4.0, 1.0), (0.0, 8.0), (4.0, 64.0)):
        spot = light(scene, f"Spot f={exponent:g}", "SPOT", (x, 0.0, 4.0), energy=500.0, target=(x, 0.8, 0.0),
                     spot_size=math.radians(55), spot_blend=0.0)
        light_chiaro(spot, use_spot_exponent=True, spot_exponent=exponent)
    lamp = light(scene, "Point (linear attenuation)", "POINT", (-2.5, 9.0, 2.0), energy=100.0,
                 color=(1.0, 0.85, 0.6))
    light_chiaro(lamp, attenuation_mode="lecture", attenuation_constant=1.0, attenuation_linear=0.5,
                 attenuation_quadratic=0.0)
    camera(scene, (0.5, -8.0, 4.0), (-0.5, 4.0, 0.0), lens=30.0, clip_end=100.0)
    set_world_ambient(scene, (0.02, 0.02, 0.02))
    chiaro_settings(scene, lighting="phong", shading="phong", shadows="raytraced", use_depth_cue=True,
                    depth_cue_color=(0.5, 0.6, 0.7), depth_cue_near=6.0, depth_cue_far=30.0, depth_cue_b_min=0.1,
                    depth_cue_b_max=1.0)
    return scene


def build_soft_shadows():
    scene = new_scene("soft_shadows")
    floor = principled("Floor", (0.5, 0.5, 0.5), roughness=0.9, specular=0.1)
    grey = principled("Warm Grey", (0.6, 0.55, 0.5), roughness=0.6)
    blue = principled("Satin Blue", (0.15, 0.25, 0.6), roughness=0.45)
    ground(scene, "Ground", 14.0, floor, subdivisions=8)
    box(scene, "Box", (-1.5, 0.8, 0.5), (1.0, 1.0, 1.0), grey)
    uv_sphere(scene, "Sphere", blue, 32, 16, 0.6, (1.1, 1.0, 0.6))
    # A thin post standing on the ground: its shadow is sharp at its foot and
    # widens away from it (contact hardening: the penumbra grows with the
    # distance from the blocker to the receiver).
    box(scene, "Post", (0.1, -0.5, 0.8), (0.08, 0.08, 1.6), grey)
    # Three lights with a size: a 1.5 m square area light, a point light of
    # radius 0.35 m and a sun of 6 degrees.
    light(scene, "Area", "AREA", (-2.5, -0.5, 3.5), energy=120.0, target=(-0.5, 0.8, 0.0), shape="SQUARE",
          size=1.5)
    light(scene, "Point", "POINT", (3.0, -2.5, 3.0), energy=250.0, shadow_soft_size=0.35)
    light(scene, "Sun", "SUN", (1.0, 5.0, 7.0), energy=1.2, target=(0.0, 0.0, 0.0), angle=math.radians(6.0))
    camera(scene, (0.5, -6.5, 5.5), (0.0, 0.9, 0.0), lens=36.0)
    set_world_ambient(scene, (0.03, 0.03, 0.03))
    chiaro_settings(scene, lighting="blinn_phong", shading="phong", shadows="raytraced", soft_shadow_rays=16,
                    compare_mode="shadows")


def hdr_sky(width=256, height=128):
    """An HDR latitude-longitude sky made with numpy (nothing downloaded), (height, width, 3) float32, row 0 up.

    A blue sky brightening to a pale horizon, a small sun (radiance 40) at
    azimuth 60 degrees and 35 degrees up, a ring of coloured "buildings"
    (blocks of warm and cool colour of varying height) on the horizon and a
    dark brown ground below it: structure for a mirror to show, and an HDR
    peak for the lobes to spread.
    """
    import numpy as np

    theta = (np.arange(height) + 0.5) / height * np.pi                  # from the zenith
    phi = np.pi - (np.arange(width) + 0.5) / width * 2.0 * np.pi         # atan2(y, x), Blender's map
    elevation = (0.5 * np.pi - theta)[:, None] * np.ones((1, width))
    up = np.clip(np.sin(elevation), 0.0, 1.0)
    sky = np.stack([0.25 + 0.55 * (1 - up) ** 3, 0.45 + 0.45 * (1 - up) ** 3, 0.95 + 0.1 * (1 - up)], axis=2)
    image = sky * 0.8
    block = np.floor((phi + np.pi) / (2 * np.pi) * 24).astype(int) % 24     # 24 blocks around the horizon
    tops = np.radians(4.0 + 10.0 * ((block * 7) % 5) / 4.0)                 # their heights, 4 to 14 degrees
    colours = np.array([(0.9, 0.45, 0.2), (0.25, 0.3, 0.45), (0.85, 0.8, 0.7), (0.35, 0.55, 0.3)])
    building = (elevation >= 0.0) & (elevation < tops[None, :])
    image = np.where(building[..., None], colours[block % 4][None, :, :] * np.ones((height, 1, 1)), image)
    image = np.where((elevation < 0.0)[..., None], np.array([0.12, 0.09, 0.06]), image)
    sun_dir = np.array([math.cos(math.radians(35)) * math.cos(math.radians(60)),
                        math.cos(math.radians(35)) * math.sin(math.radians(60)), math.sin(math.radians(35))])
    d = np.stack([np.sin(theta)[:, None] * np.cos(phi)[None, :], np.sin(theta)[:, None] * np.sin(phi)[None, :],
                  np.cos(theta)[:, None] * np.ones((1, width))], axis=2)
    sun = np.clip((d @ sun_dir - math.cos(math.radians(3.0))) / (1 - math.cos(math.radians(3.0))), 0.0, 1.0)
    image = image + 40.0 * (sun > 0)[..., None] * np.array([1.0, 0.95, 0.85])
    return image.astype(np.float32)


def hdr_world(scene, pixels, strength=1.0):
    """The scene's world: an Environment Texture of ``pixels`` (packed into the .blend) -> Background."""
    import numpy as np

    h, w = pixels.shape[:2]
    image = bpy.data.images.new("Sky HDR", w, h, float_buffer=True, alpha=False)
    rgba = np.concatenate([pixels[::-1], np.ones((h, w, 1), dtype=np.float32)], axis=2)   # rows from below
    image.pixels.foreach_set(rgba.reshape(-1))
    image.file_format = "OPEN_EXR"
    image.pack()
    world = scene.world
    nodes, links = node_tree(world).nodes, world.node_tree.links
    background = nodes["Background"]
    background.inputs["Strength"].default_value = strength
    tex = nodes.new("ShaderNodeTexEnvironment")
    tex.image = image
    tex.interpolation = "Linear"
    links.new(tex.outputs["Color"], background.inputs["Color"])
    world.color = (0.3, 0.4, 0.6)
    return world


def material_reflection(material, kind):
    """Set the material's Chiaro reflection ("environment", "none", "cube_map", "mirror") where the
    add-on has that setting."""
    settings = getattr(material, "chiaro", None)
    if settings is not None and hasattr(settings, "reflection"):
        settings.reflection = kind


def build_reflections():
    """Metals and glossy plastics in a generated HDR world (issue 10): environment mapping, a
    reflection cube map and a ray-traced mirror, side by side with ``python -m core reflections``."""
    scene = new_scene("reflections")
    floor = principled("Floor", (0.35, 0.35, 0.33), roughness=0.8, specular=0.3)
    chrome_material = principled("Chrome", (0.92, 0.92, 0.94), metallic=1.0, roughness=0.05)
    gold = principled("Gold", (1.0, 0.71, 0.29), metallic=1.0, roughness=0.25)
    plastic = principled("Glossy Plastic", (0.05, 0.25, 0.7), roughness=0.15)
    cube_chrome = principled("Cube-Map Chrome", (0.92, 0.92, 0.94), metallic=1.0, roughness=0.05)
    material_reflection(cube_chrome, "cube_map")
    mirror = principled("Mirror", (0.95, 0.95, 0.95), metallic=1.0, roughness=0.02)
    material_reflection(mirror, "mirror")
    ground(scene, "Ground", 20.0, floor, subdivisions=8)
    uv_sphere(scene, "Chrome Ball", chrome_material, 48, 24, 0.7, (-1.6, 0.0, 0.7))
    gold_torus = torus(scene, "Gold Torus", gold, 64, 24, 0.6, 0.24, (0.3, 0.9, 0.24))
    gold_torus.rotation_euler = (0.0, 0.0, math.radians(25))
    uv_sphere(scene, "Glossy Plastic", plastic, 48, 24, 0.5, (1.9, 0.4, 0.5))
    # The cube-map ball stands near the gold torus and the plastic: its parallax shows.
    uv_sphere(scene, "Cube-Map Ball", cube_chrome, 48, 24, 0.55, (0.9, -0.6, 0.55))
    # A standing mirror behind the objects: the ray-traced reference shows the scene in it.
    panel = box(scene, "Mirror", (0.0, 2.6, 1.1), (4.4, 0.08, 2.2), mirror)
    panel.rotation_euler = (0.0, 0.0, math.radians(-8))
    light(scene, "Sun", "SUN", (3.0, -2.0, 6.0), energy=2.5, target=(0.0, 0.0, 0.0), angle=0.0)
    camera(scene, (0.6, -6.2, 2.6), (0.2, 0.5, 0.6), lens=34.0)
    hdr_world(scene, hdr_sky(), strength=0.6)
    # Blinn-Phong, the add-on's default: the export reflects the surroundings by Schlick's F of F0 in every model.
    chiaro_settings(scene, lighting="blinn_phong", shading="phong", shadows="raytraced")
    return scene


SAMPLES = {
    "showcase": build_showcase,
    "shadow_volumes": build_shadow_volumes,
    "psm_checkerboard": build_psm_checkerboard,
    "shading": build_shading,
    "lights": build_lights,
    "soft_shadows": build_soft_shadows,
    "reflections": build_reflections,
}


# --------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------

def ensure_addon():
    """Register the repository's add-on unless Chiaro's classes are registered already.

    Returns the registered package (None if Chiaro was registered before).
    The repository root is loaded as the package ``chiaro``, as inside the
    extension zip, so that its relative imports work.
    """
    if hasattr(bpy.types.Scene, "chiaro"):
        return None
    spec = importlib.util.spec_from_file_location("chiaro", os.path.join(ROOT, "__init__.py"),
                                                  submodule_search_locations=[ROOT])
    package = importlib.util.module_from_spec(spec)
    sys.modules["chiaro"] = package
    spec.loader.exec_module(package)
    package.register()
    return package


def forget_file_browser_folders():
    """Point every file browser of the UI at the .blend's own folder ('//').

    The file is saved with its window layout, so that Blender opens it as
    an ordinary file (a file without one is read as a library: "Library
    file, loading empty scene").  The factory layout's Shading workspace has
    a file browser whose folder Blender sets to this machine's home folder;
    Blender writes that fixed-size buffer whole, bytes after the string's
    end included, so the buffer is first filled with '/' and then set, which
    leaves nothing of the old folder behind.
    """
    for screen in bpy.data.screens:
        for area in screen.areas:
            for space in area.spaces:
                params = getattr(space, "params", None) if space.type == "FILE_BROWSER" else None
                if params is None:
                    continue
                size = params.bl_rna.properties["directory"].length_max
                params.directory = b"/" * (size - 1)
                params.directory = b"//"
                params.filename = ""


def open_on_the_camera_view():
    """In the Layout workspace (the one the file opens in): the 3D viewport looks
    through the scene camera, as F12 renders, and the Properties editor shows
    the Render tab, where Chiaro's panels are."""
    layout = bpy.data.screens.get("Layout")
    for area in layout.areas if layout is not None else ():
        for space in area.spaces:
            if space.type == "VIEW_3D":
                space.region_3d.view_perspective = "CAMERA"
            elif space.type == "PROPERTIES":
                space.context = "RENDER"


def write(name, directory=HERE):
    """Build sample ``name`` and save it as ``directory/name.blend`` (zstd-compressed); returns the path."""
    SAMPLES[name]()
    forget_file_browser_folders()
    open_on_the_camera_view()
    path = os.path.join(os.path.abspath(directory), f"{name}.blend")
    if os.path.exists(path):
        os.remove(path)   # replaced, not backed up: saving over a file would leave NAME.blend1 beside it
    # copy=True: the session stays on its unsaved file, so that '//' paths
    # of what runs next (the tests) do not point into this folder.
    bpy.ops.wm.save_as_mainfile(filepath=path, compress=True, relative_remap=True, copy=True,
                                check_existing=False)
    return path


def parse_args(argv):
    parser = argparse.ArgumentParser(
        prog="make_samples.py",
        description="Write Chiaro's sample scenes as .blend files (in the format of the running Blender).")
    parser.add_argument("names", nargs="*", metavar="NAME",
                        help=f"samples to write (default: all of {', '.join(SAMPLES)})")
    parser.add_argument("--output-dir", default=HERE, metavar="DIR",
                        help="folder for the .blend files (default: sample_blends/, the committed ones); "
                             "created if missing")
    args = parser.parse_args(argv)
    unknown = [n for n in args.names if n not in SAMPLES]
    if unknown:
        parser.error(f"unknown sample(s) {', '.join(unknown)}; choose from {', '.join(SAMPLES)}")
    return args.names or list(SAMPLES), args.output_dir


def main(argv):
    names, directory = parse_args(argv)
    os.makedirs(directory, exist_ok=True)
    package = ensure_addon()
    try:
        for name in names:
            path = write(name, directory)
            print(f"{path}: {os.path.getsize(path) / 1e6:.2f} MB")
    finally:
        if package is not None:
            package.unregister()


if __name__ == "__main__":
    # Under ``blender -b -P make_samples.py -- NAME``, the script's arguments follow "--".
    args = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    main(args)
