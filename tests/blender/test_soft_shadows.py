"""Soft shadows against Cycles: sized lights over a ground with a box, a sphere and a thin post.

The scene of test_cycles_units.py (a Lambert ground and a box, a black world, the Standard view
transform, each pixel sampled at its centre) with a sphere and a thin post added (the issue's
scene: the post's shadow hardens towards its foot), lit in turn by a square and a disk area light
of 1.6 m, a point light of radius 0.5 m, a spot of radius 0.3 m and a sun of angle 8 degrees,
rendered by Cycles with 512 samples per pixel (direct light only) and by Chiaro with converged
ray-traced soft shadows (256 rays per sample), in this process, at 96 x 72.

On the ground (the pixels whose unshadowed Chiaro value is above 2 % of its largest):

* the error per pixel, |Chiaro - Cycles| / the unshadowed value (Chiaro, shadows "none"; the
  light's local maximum at that pixel), has a median below 5 % and a 95th percentile below 15 %;
* the penumbra, where the shadowed fraction (the value / the unshadowed value) is between 0.15
  and 0.85, is the same region: the IoU of Cycles' and Chiaro's penumbra masks is above 0.6.

The figures are printed (pytest -s) and quoted in docs/shadows.md ("Soft shadows").  On failure
the test writes Cycles | Chiaro | difference images with failures.save_failure.

The shadow terminator (core.shadows.terminator): a smooth-shaded UV sphere of 12 x 8 faces lit
from the side by a hard sun, Cycles (its default Shadow Terminator Geometry Offset, 0.1) against
Chiaro with every technique.  Chiaro's local shading differs from Cycles' by a few percent (its
normals are interpolated over triangles, Blender's over quads), so the test measures what the
shadow adds to that difference: |Chiaro - Cycles| - |Chiaro unshadowed - Cycles| per pixel.
"""

import importlib.util
import math
import os

import numpy as np
import pytest
from blender_support import CYCLES_RENDERS, add_camera, render_cycles_direct
from failures import save_failure
from test_cycles_units import build_scene as build_box_scene

SAMPLES = 512
MEDIAN_TOLERANCE = 0.05
P95_TOLERANCE = 0.15
MIN_PENUMBRA_IOU = 0.6
PENUMBRA = (0.15, 0.85)

CASES = {
    # name: (Blender light type, settings of the light data)
    "square area 1.6 m": ("AREA", dict(shape="SQUARE", size=1.6)),
    "disk area 1.6 m": ("AREA", dict(shape="DISK", size=1.6)),
    "point radius 0.5 m": ("POINT", dict(shadow_soft_size=0.5)),
    # A wide cone: Cycles softens a sized spot's cone edge too (each light point has its own cone),
    # which core's spot (a cone from the centre) does not; the edge is kept out of the picture.
    "spot radius 0.3 m": ("SPOT", dict(shadow_soft_size=0.3, spot_size=math.radians(150))),
    "sun angle 8 deg": ("SUN", dict(angle=math.radians(8.0))),
}


def make_samples():
    """sample_blends/make_samples.py as a module (its explicit UV sphere and mesh helpers)."""
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    spec = importlib.util.spec_from_file_location("make_samples", os.path.join(root, "sample_blends",
                                                                               "make_samples.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


SPHERE = (0.35, (1.2, -2.2, 0.35))                  # radius, centre: its shadow falls beside it
POST = (0.08, 1.0, (-0.6, -1.8))                    # width, height, foot: its shadow runs away from it


def build_scene(bpy, kind):
    """test_cycles_units' ground and box, with a sphere (24 x 12 faces, flat) and a thin post added."""
    scene = build_box_scene(bpy, kind)
    samples = make_samples()
    lambert = bpy.data.materials["Lambert"]
    radius, centre = SPHERE
    samples.uv_sphere(scene, "Sphere", lambert, 24, 12, radius, centre, smooth=False)
    width, height, (x, y) = POST
    h = 0.5 * width
    verts = [(sx * h, sy * h, z * height) for sx in (-1, 1) for sy in (-1, 1) for z in (0, 1)]
    faces = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    samples.mesh_object(scene, "Post", verts, faces, lambert, location=(x, y, 0.0))
    bpy.context.view_layer.update()
    return scene


def render_cycles(bpy, scene, path):
    """Cycles' direct light at SAMPLES samples per pixel, pixel centres only: (H, W) mean of RGB."""
    return render_cycles_direct(bpy, scene, path, samples=SAMPLES)[..., :3].mean(axis=2)


def case_scene(bpy, chiaro, case):
    """(Blender scene, exported core scene) of one case: build_scene with the case's light settings."""
    kind, settings = CASES[case]
    scene = build_scene(bpy, kind)
    data = bpy.data.objects["Light"].data
    for key, value in settings.items():
        setattr(data, key, value)
    return scene, chiaro.addon.export.export_scene(bpy.context.evaluated_depsgraph_get())


def renders(bpy, chiaro, case, directory):
    """(cycles, chiaro soft, chiaro unshadowed, ground mask, exported light) of one case, once per
    session (test_sampled_volumes_cycles.py reads the same renders)."""
    cached = ("soft shadows", case)
    if cached in CYCLES_RENDERS:
        return CYCLES_RENDERS[cached]
    scene, core_scene = case_scene(bpy, chiaro, case)
    core = chiaro.core
    renderer = core.Renderer(core_scene, shadow_options={"soft_shadow_rays": 256})
    soft = renderer.render(lighting="phong", shading="phong", shadows="raytraced").color.mean(axis=2)
    plain = renderer.render(lighting="phong", shading="phong", shadows="none")
    names = [m.name for m in core_scene.meshes]
    first = sum(len(m.triangles) for m in core_scene.meshes[:names.index("Ground")])
    count = len(core_scene.meshes[names.index("Ground")].triangles)
    ground = (plain.triangle >= first) & (plain.triangle < first + count)
    unshadowed = plain.color.mean(axis=2)
    ground &= unshadowed > 0.02 * unshadowed[ground].max()
    cycles = render_cycles(bpy, scene, os.path.join(directory, "cycles.exr"))
    CYCLES_RENDERS[cached] = (cycles, soft, unshadowed, ground, core_scene.lights[0])
    return CYCLES_RENDERS[cached]


def ground_figures(chiaro_image, cycles, unshadowed, ground):
    """The ground's error against Cycles relative to the unshadowed light (median, 95th
    percentile) and the penumbrae (15 % to 85 % of it) of Cycles and of Chiaro, with their IoU."""
    error = np.abs(chiaro_image - cycles)[ground] / unshadowed[ground]
    median, p95 = float(np.median(error)), float(np.percentile(error, 95))
    fraction_cycles = np.where(ground, cycles / np.maximum(unshadowed, 1e-12), 1.0)
    fraction_chiaro = np.where(ground, chiaro_image / np.maximum(unshadowed, 1e-12), 1.0)
    pen_cycles = ground & (fraction_cycles > PENUMBRA[0]) & (fraction_cycles < PENUMBRA[1])
    pen_chiaro = ground & (fraction_chiaro > PENUMBRA[0]) & (fraction_chiaro < PENUMBRA[1])
    iou = float((pen_cycles & pen_chiaro).sum() / (pen_cycles | pen_chiaro).sum())
    return median, p95, pen_cycles, pen_chiaro, iou


@pytest.mark.parametrize("case", list(CASES))
def test_soft_shadows_match_cycles(bpy, chiaro, case, tmp_path):
    cycles, soft, unshadowed, ground, light = renders(bpy, chiaro, case, str(tmp_path))
    assert not light.is_hard, f"{case}: the exported light should have a size ({light!r})"
    median, p95, pen_cycles, pen_chiaro, iou = ground_figures(soft, cycles, unshadowed, ground)
    assert pen_cycles.sum() > 50, f"{case}: Cycles should show a penumbra ({pen_cycles.sum()} px)"
    message = (f"{case}: ground error median {median:.4f}, 95th percentile {p95:.4f}; penumbra IoU {iou:.3f} "
               f"({pen_cycles.sum()} px Cycles, {pen_chiaro.sum()} px Chiaro)")
    print(message)
    if median > MEDIAN_TOLERANCE or p95 > P95_TOLERANCE or iou < MIN_PENUMBRA_IOU:
        strip = np.concatenate([cycles, soft, np.abs(cycles - soft) * 4.0,
                                pen_cycles.astype(np.float32), pen_chiaro.astype(np.float32)], axis=1)
        path = save_failure(f"soft_shadows_{case.replace(' ', '_')}", strip, ".exr")
        pytest.fail(f"{message}; allowed median {MEDIAN_TOLERANCE}, 95th {P95_TOLERANCE}, IoU {MIN_PENUMBRA_IOU}; "
                    f"images: {path}")


def test_area_light_spread_is_ignored_with_a_warning(bpy, chiaro):
    build_scene(bpy, "AREA")
    data = bpy.data.objects["Light"].data
    data.shape, data.size, data.size_y, data.spread = "ELLIPSE", 1.0, 0.5, math.radians(60)
    bpy.data.objects["Light"].scale = (2.0, 1.0, 1.0)
    bpy.context.view_layer.update()                     # matrix_world with the scale
    warnings = []
    light = chiaro.addon.export.export_light(bpy.data.objects["Light"], warnings=warnings)
    assert (light.kind, light.shape) == ("area", "ellipse")
    assert light.size == pytest.approx(2.0) and light.size_y == pytest.approx(0.5)
    assert any("'Light'" in w and "Spread" in w for w in warnings), warnings
    data.shape = "SQUARE"
    light = chiaro.addon.export.export_light(bpy.data.objects["Light"])
    assert light.shape == "rectangle", "a square scaled unevenly is a rectangle"
    assert (light.size, light.size_y) == (pytest.approx(2.0), pytest.approx(1.0))


# PCSS (core.shadows.pcss) against the same Cycles renders: measured, and bounded with a margin.
# PCSS widens the shadow of a tall box under a large area light (the blockers' mean depth over its
# top face is nearer than the edge that shapes the far shadow: Fernando's estimate), so the bounds
# under the 1.6 m area lights are wider than the ray tracer's.  Measured (96 x 72, the box, sphere
# and post): IoU 0.58 / 0.62 (square / disk, shadow_map), 0.50 / 0.53 (psm), 0.72 to 0.88 for the
# other lights; 95th percentiles up to 0.132 (shadow_map) and 0.156 (psm).  The figures are quoted
# in docs/shadows.md.
PCSS_P95_TOLERANCE = {"shadow_map": 0.15, "psm": 0.17}
PCSS_MIN_PENUMBRA_IOU = {"shadow_map": 0.5, "psm": 0.45}


@pytest.mark.parametrize("technique", ["shadow_map", "psm"])
@pytest.mark.parametrize("case", list(CASES))
def test_pcss_soft_shadows_against_cycles(bpy, chiaro, case, technique, tmp_path):
    cycles, _, unshadowed, ground, _ = renders(bpy, chiaro, case, str(tmp_path))
    _, core_scene = case_scene(bpy, chiaro, case)
    renderer = chiaro.core.Renderer(core_scene, shadow_options={"shadow_filter": "pcss"})
    soft = renderer.render(lighting="phong", shading="phong", shadows=technique).color.mean(axis=2)
    median, p95, pen_cycles, pen_chiaro, iou = ground_figures(soft, cycles, unshadowed, ground)
    message = (f"{case}, {technique} PCSS: ground error median {median:.4f}, 95th percentile {p95:.4f}; "
               f"penumbra IoU {iou:.3f} ({pen_cycles.sum()} px Cycles, {pen_chiaro.sum()} px Chiaro)")
    print(message)
    if median > MEDIAN_TOLERANCE or p95 > PCSS_P95_TOLERANCE[technique] or iou < PCSS_MIN_PENUMBRA_IOU[technique]:
        strip = np.concatenate([cycles, soft, np.abs(cycles - soft) * 4.0,
                                pen_cycles.astype(np.float32), pen_chiaro.astype(np.float32)], axis=1)
        path = save_failure(f"pcss_{technique}_{case.replace(' ', '_')}", strip, ".exr")
        pytest.fail(f"{message}; allowed median {MEDIAN_TOLERANCE}, 95th {PCSS_P95_TOLERANCE[technique]}, "
                    f"IoU {PCSS_MIN_PENUMBRA_IOU[technique]}; images: {path}")

TERMINATOR_SIZE = (160, 120)
MAX_TERMINATOR_EXCESS = 0.02      # of the sphere's brightest unshadowed value


def build_terminator_scene(bpy):
    """A smooth 12 x 8 UV sphere (Lambert, black world) seen from the front, a hard sun from its side."""
    from mathutils import Vector

    samples = make_samples()        # the samples' UV sphere (explicit vertex and face lists, poles on +-Z)
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = TERMINATOR_SIZE
    scene.render.resolution_percentage = 100
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    world = bpy.data.worlds.new("Black")
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    scene.world = world
    lambert = bpy.data.materials.new("Lambert")
    bsdf = lambert.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (0.8, 0.8, 0.8, 1.0)
    bsdf.inputs["Roughness"].default_value = 1.0
    bsdf.inputs["Specular IOR Level"].default_value = 0.0
    sphere = samples.uv_sphere(scene, "Sphere", lambert, 12, 8, 1.0, (0.0, 0.0, 0.0), smooth=True)
    assert sphere.shadow_terminator_geometry_offset == pytest.approx(0.1)    # Cycles' default
    eye = Vector((0.0, -5.0, 0.6))
    add_camera(bpy, scene, eye, lens=50.0, target=(0.0, 0.0, 0.0))
    data = bpy.data.lights.new("Sun", "SUN")
    data.energy, data.angle = 3.0, 0.0
    sun = bpy.data.objects.new("Sun", data)
    sun.rotation_euler = Vector((-1.0, 0.0, -0.25)).to_track_quat("-Z", "Y").to_euler()
    scene.collection.objects.link(sun)
    bpy.context.view_layer.update()
    return scene


def test_low_poly_sphere_terminator_matches_cycles(bpy, chiaro, tmp_path):
    scene = build_terminator_scene(bpy)
    cycles = render_cycles_direct(bpy, scene, str(tmp_path / "cycles.exr"), samples=16)[..., :3].mean(axis=2)
    core_scene = chiaro.addon.export.export_scene(bpy.context.evaluated_depsgraph_get())
    figures = {}
    for technique in ("raytraced", "shadow_map", "psm", "shadow_volume"):
        for cutoff in (0.0, 0.1):
            r = chiaro.core.Renderer(core_scene, shadow_options={"terminator_offset": cutoff})
            shadowed = r.render(lighting="phong", shading="phong", shadows=technique).color.mean(axis=2)
            plain = r.render(lighting="phong", shading="phong", shadows="none")
            unshadowed = plain.color.mean(axis=2)
            inner = plain.triangle >= 0                   # the sphere less a pixel at its silhouette
            for axis in (0, 1):
                inner = inner & np.roll(inner, 1, axis) & np.roll(inner, -1, axis)
            scale = unshadowed[inner].max()
            excess = (np.abs(shadowed - cycles) - np.abs(unshadowed - cycles))[inner] / scale
            figures[technique, cutoff] = float(excess.max())
            if (technique, cutoff) == ("raytraced", 0.1) and figures[technique, cutoff] > MAX_TERMINATOR_EXCESS:
                strip = np.concatenate([cycles, shadowed, np.abs(shadowed - cycles) * 4.0], axis=1)
                save_failure("terminator_cycles", strip / scale, ".exr")
    print("terminator against Cycles, largest excess |Chiaro - Cycles| over the unshadowed difference: " +
          ", ".join(f"{t} {c:g}: {v:.4f}" for (t, c), v in figures.items()))
    for technique in ("raytraced", "shadow_map", "psm", "shadow_volume"):
        assert figures[technique, 0.0] > 0.1, "without the offset the facets' step shows against Cycles"
        assert figures[technique, 0.1] <= MAX_TERMINATOR_EXCESS, (technique, figures[technique, 0.1])
