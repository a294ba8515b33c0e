"""Flat shading per Blender polygon: the exported ``Mesh.polygons`` and one colour per face."""

import math

import numpy as np
import pytest
from blender_support import add_camera, aim


def _loop_polygon_index(mesh):
    mesh.calc_loop_triangles()
    return [t.polygon_index for t in mesh.loop_triangles]


def _add_mesh(bpy, name, vertices, faces, location=(0.0, 0.0, 0.0)):
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(vertices, [], faces)
    mesh.update()
    ob = bpy.data.objects.new(name, mesh)
    ob.location = location
    bpy.context.scene.collection.objects.link(ob)
    return ob


@pytest.fixture
def default_cube(bpy, chiaro):
    """Blender's factory startup file: the default cube, light and camera."""
    bpy.ops.wm.read_homefile(use_factory_startup=True)
    scene = bpy.context.scene
    assert {ob.name for ob in scene.objects} >= {"Cube", "Camera", "Light"}
    return scene


def _export(bpy, chiaro, camera, resolution=(96, 72)):
    return chiaro.addon.export.export_scene(bpy.context.evaluated_depsgraph_get(), camera_object=camera,
                                            resolution=resolution)


def _face_colours(chiaro, scene, polygon_of_triangle):
    """{polygon: its colours} of a flat render of ``scene``, at one sample per pixel."""
    r = chiaro.core.render(scene, lighting="blinn_phong", shading="flat", shadows="none")
    seen = r.triangle >= 0
    polygons = np.asarray(polygon_of_triangle)[r.triangle[seen]]
    return {int(p): r.color[seen][polygons == p] for p in np.unique(polygons)}


def test_default_cube_flat_shaded_is_six_colours(bpy, chiaro, default_cube):
    scene = default_cube
    cube = bpy.data.objects["Cube"]
    # A second light and a second camera opposite the default ones, so that all six faces are seen and lit.
    lamp = bpy.data.objects.new("Below", bpy.data.lights.new("Below", "POINT"))
    lamp.data.energy = 1000.0
    lamp.location = (-3.0, 4.0, -4.5)
    scene.collection.objects.link(lamp)
    opposite = bpy.data.objects.new("Opposite", bpy.data.cameras.new("Opposite"))
    opposite.location = -np.asarray(scene.camera.location)
    aim(opposite, (0.0, 0.0, 0.0))
    scene.collection.objects.link(opposite)
    ids = np.array(_loop_polygon_index(cube.data))
    assert len(ids) == 12 and len(cube.data.polygons) == 6

    tones, seen = {}, set()
    for camera in (scene.camera, opposite):
        core_scene = _export(bpy, chiaro, camera)
        (mesh,) = core_scene.meshes
        np.testing.assert_array_equal(mesh.polygons, ids)
        for polygon, colours in _face_colours(chiaro, core_scene, mesh.polygons).items():
            assert len(colours) > 30, "each seen face covers pixels"
            assert len(np.unique(colours, axis=0)) == 1, f"face {polygon} is one colour"
            tones[polygon] = tuple(colours[0])
            seen.add(polygon)
        # The lecture's per-triangle flat shading splits every lit face in two tones.
        split = chiaro.core.Scene([chiaro.core.Mesh(mesh.vertices, mesh.triangles, transform=mesh.transform,
                                                    normals=mesh.normals, material_ids=mesh.material_ids)],
                                  core_scene.materials, core_scene.lights, core_scene.camera,
                                  ambient=core_scene.ambient)
        per_triangle = _face_colours(chiaro, split, mesh.polygons)
        assert sum(len(np.unique(c, axis=0)) == 2 for c in per_triangle.values()) >= 2
    assert seen == set(range(6))
    assert len(set(tones.values())) == 6, "one colour per face, six faces"


def test_exported_polygon_ids_follow_the_loop_triangles(bpy, chiaro, empty_file):
    # Quads, a triangle and an n-gon in one mesh with three materials; a linked
    # duplicate (an instance sharing the mesh) and a copy flattened to rank 2.
    add_camera(bpy, bpy.context.scene, (2.0, -6.0, 5.0), target=(2.0, 0.5, 0.0))
    hexagon = [(3.0 + math.cos(a), 0.5 + math.sin(a), 0.0) for a in np.arange(6) * math.pi / 3]
    verts = [(x, y, 0.0) for y in (0, 1) for x in range(3)] + [(1.0, 2.0, 0.0)] + hexagon
    faces = [(0, 1, 4, 3), (1, 2, 5, 4), (3, 4, 6), tuple(range(7, 13))]
    ob = _add_mesh(bpy, "Mixed", verts, faces)
    for name in ("Red", "Green", "Blue"):
        ob.data.materials.append(bpy.data.materials.new(name))
    ob.data.polygons.foreach_set("material_index", [2, 0, 1, 2])
    ob.data.update()
    twin = bpy.data.objects.new("Twin", ob.data)
    twin.location = (0.0, 3.0, 0.0)
    bpy.context.scene.collection.objects.link(twin)
    flat = bpy.data.objects.new("Flat", ob.data.copy())
    flat.location, flat.rotation_euler, flat.scale = (0.0, -3.0, 0.0), (0.0, 0.5, 0.0), (1.0, 0.0, 1.0)
    bpy.context.scene.collection.objects.link(flat)
    ids = _loop_polygon_index(ob.data)
    assert sorted(set(ids)) == [0, 1, 2, 3] and len(ids) == 2 + 2 + 1 + 4

    scene = chiaro.addon.export.export_scene(bpy.context.evaluated_depsgraph_get(), resolution=(120, 90))
    meshes = {m.name: m for m in scene.meshes}
    assert meshes["Mixed"].polygons.tolist() == ids
    assert meshes["Twin"].polygons is meshes["Mixed"].polygons, "the instance shares the ids"
    # Blender's material of each triangle's polygon, through the polygon ids.
    slot = [p.material_index for p in ob.data.polygons]
    names = [scene.materials[i].name for i in meshes["Mixed"].material_ids]
    assert names == [["Red", "Green", "Blue"][slot[p]] for p in ids]
    # Flattened (scale y = 0) into the xz plane: every face edge-on, all its triangles dropped.
    assert len(meshes["Flat"].triangles) == 0 and meshes["Flat"].polygons.shape == (0,)

    geometry = chiaro.core.geometry.SceneGeometry(scene)
    first = {m.name: start for m, (start, _) in zip(scene.meshes, geometry.mesh_ranges)}
    for name in ("Mixed", "Twin"):
        a, b = first[name], first[name] + len(ids)
        np.testing.assert_array_equal(geometry.polygon_id[a:b], first[name] + np.array(ids))
    colours = _face_colours(chiaro, scene, geometry.polygon_id)
    assert len(colours) >= 6
    assert all(len(np.unique(c, axis=0)) == 1 for c in colours.values())


def test_a_flattened_object_keeps_its_polygons_in_range(bpy, chiaro, empty_file):
    # A cube scaled (1, 1, 0): its side faces vanish edge-on, top and bottom stay,
    # and the ids of what is left are renumbered below the triangle count.
    add_camera(bpy, bpy.context.scene, (0.0, -0.5, 6.0), target=(0.0, 0.0, 0.0))
    cube_v = [(x - 0.5, y - 0.5, z - 0.5) for x in (0, 1) for y in (0, 1) for z in (0, 1)]
    cube_f = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    ob = _add_mesh(bpy, "Squashed", cube_v, cube_f)
    ob.scale = (1.0, 1.0, 0.0)
    kept = [p for p, poly in enumerate(ob.data.polygons) if abs(poly.normal[2]) > 0.5]   # bottom and top
    lamp = bpy.data.objects.new("Lamp", bpy.data.lights.new("Lamp", "POINT"))
    lamp.location = (0.7, 0.4, 2.0)
    bpy.context.scene.collection.objects.link(lamp)
    scene = chiaro.addon.export.export_scene(bpy.context.evaluated_depsgraph_get(), resolution=(64, 64))
    (mesh,) = scene.meshes
    assert len(mesh.triangles) == 4
    ids = np.array(_loop_polygon_index(ob.data))
    expected = np.unique(ids[np.isin(ids, kept)], return_inverse=True)[1]
    np.testing.assert_array_equal(mesh.polygons, expected)
    colours = _face_colours(chiaro, scene, mesh.polygons)
    assert len(colours) >= 1 and all(len(np.unique(c, axis=0)) == 1 for c in colours.values())
