"""The sample scenes of sample_blends/: made by make_samples.py, exported and rendered.

* each committed .blend is under 2 MB, holds no absolute path of this
  checkout, and equals what ``make_samples.py`` makes now (so the script and
  the files cannot drift apart);
* each is an ordinary .blend with a window layout (not a library file, which
  Blender reads with "Library file, loading empty scene") that opens on the
  camera view and the Render properties;
* each one's lit ground stays in the range where the Standard view
  transform shows it with contrast (mean in (0.1, 0.85), 95th percentile
  below 0.75);
* each exports with the expected objects and lights and renders with core
  to a non-empty image, with its own settings (``scene.chiaro``);
* F12 through the Chiaro engine writes an image;
* each scene shows what it is for (a camera inside a shadow volume, a
  checkerboard by material ids, three spot exponents, ...).
"""

import hashlib
import importlib.util
import os

import numpy as np
import pytest
from blender_support import read_image

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
SAMPLES_DIR = os.path.join(ROOT, "sample_blends")

# name: (meshes, lights, triangles) the export must have.
EXPECTED = {
    "showcase": (5, 2, 8364),
    "shadow_volumes": (5, 1, 1124),
    "psm_checkerboard": (7, 1, 4220),
    "shading": (3, 1, 272),
    "lights": (10, 4, 4716),
    "reflections": (6, 1, 9836),
}


def make_samples():
    spec = importlib.util.spec_from_file_location("make_samples", os.path.join(SAMPLES_DIR, "make_samples.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def open_sample(bpy, name, directory=SAMPLES_DIR):
    path = os.path.join(directory, f"{name}.blend")
    assert os.path.exists(path), f"{path} is missing; run python sample_blends/make_samples.py"
    bpy.ops.wm.open_mainfile(filepath=path)
    return bpy.context.scene


def export(bpy, chiaro, **kwargs):
    return chiaro.addon.export.export_scene(bpy.context.evaluated_depsgraph_get(), **kwargs)


def technique_available(chiaro, technique):
    modules = {"raytraced": "raytrace", "shadow_map": "shadow_map", "psm": "psm", "shadow_volume": "volume"}
    if technique == "none":
        return True
    return importlib.util.find_spec(f"{chiaro.core.__name__}.shadows.{modules[technique]}") is not None


def scene_digest(core_scene):
    """{part: hash} of everything a render reads from a core.Scene (meshes, materials, lights, camera)."""
    def digest(*arrays):
        h = hashlib.sha256()
        for arr in arrays:
            h.update(b"None" if arr is None else np.round(np.asarray(arr, dtype=np.float64), 5).tobytes())
        return h.hexdigest()[:16]

    parts = {}
    for mesh in core_scene.meshes:
        parts[f"mesh {mesh.name}"] = digest(mesh.vertices, mesh.triangles, mesh.transform, mesh.material_ids,
                                            mesh.normals)
    for m in core_scene.materials:
        parts[f"material {m.name}"] = digest(m.ambient, m.diffuse, m.specular, m.shininess, m.roughness, m.f0)
    for light in core_scene.lights:
        parts[f"light {light.name}"] = digest(*(np.asarray(v, dtype=float) for k, v in sorted(vars(light).items())
                                                if k not in ("name", "falloff"))) + getattr(light, "falloff", "")
    parts["camera"] = digest(core_scene.camera.clip_from_world)
    parts["ambient"] = digest(core_scene.ambient)
    cue = core_scene.depth_cue
    parts["depth_cue"] = "none" if cue is None else digest(cue.color, cue.near, cue.far, cue.b_min, cue.b_max)
    return parts


def _blend_bytes(path):
    """The uncompressed bytes of a .blend (Blender compresses with zstd)."""
    with open(path, "rb") as f:
        data = f.read()
    if data.startswith(b"BLENDER"):
        return data
    zstandard = pytest.importorskip("zstandard")
    return zstandard.ZstdDecompressor().stream_reader(data).read()


@pytest.mark.parametrize("name", list(EXPECTED))
def test_sample_file_is_small_and_machine_independent(name):
    path = os.path.join(SAMPLES_DIR, f"{name}.blend")
    assert os.path.getsize(path) < 2_000_000, f"{name}.blend is {os.path.getsize(path)} bytes (limit 2 MB)"
    data = _blend_bytes(path)
    assert data.startswith(b"BLENDER")
    for local in {ROOT, os.path.expanduser("~"), "/tmp/"}:
        assert local.encode() not in data, f"{name}.blend contains the local path {local!r}"


@pytest.mark.parametrize("name", list(EXPECTED))
def test_sample_opens_as_an_ordinary_file_on_the_camera_view(bpy, chiaro, name):
    # A file without a window layout is read as a library ("Library file,
    # loading empty scene"); the samples carry Blender's layout.
    with bpy.data.libraries.load(os.path.join(SAMPLES_DIR, f"{name}.blend")) as (in_file, _nothing_loaded):
        workspaces, scenes = list(in_file.workspaces), list(in_file.scenes)
    assert "Layout" in workspaces, f"{name}.blend has no window layout (workspaces: {workspaces})"
    assert scenes == [name]
    open_sample(bpy, name)
    screen = bpy.context.window.screen
    assert screen.name == "Layout"
    spaces = {area.type: area.spaces.active for area in screen.areas}
    assert spaces["VIEW_3D"].region_3d.view_perspective == "CAMERA"
    assert spaces["PROPERTIES"].context == "RENDER"
    folders = [space.params.directory for s in bpy.data.screens for area in s.areas for space in area.spaces
               if space.type == "FILE_BROWSER" and space.params is not None]
    assert all(folder == b"//" for folder in folders), folders


_SAMPLES = {}


def sample_export(bpy, chiaro, name):
    """(export of the committed file, its scene.chiaro render options) per sample, cached."""
    if name not in _SAMPLES:
        scene = open_sample(bpy, name)
        warnings = []
        core_scene = export(bpy, chiaro, warnings=warnings)
        _SAMPLES[name] = (core_scene, scene.chiaro.render_options(), warnings, scene.render.engine,
                          scene.view_settings.view_transform, scene.render.filepath)
    return _SAMPLES[name]


@pytest.mark.parametrize("name", list(EXPECTED))
def test_sample_equals_what_the_script_makes(bpy, chiaro, name, tmp_path):
    committed = scene_digest(sample_export(bpy, chiaro, name)[0])
    make_samples().write(name, directory=str(tmp_path))
    open_sample(bpy, name, directory=str(tmp_path))
    fresh = scene_digest(export(bpy, chiaro))
    differ = sorted(k for k in set(fresh) | set(committed) if fresh.get(k) != committed.get(k))
    assert not differ, (f"sample_blends/{name}.blend differs from what make_samples.py makes now in {differ}; "
                        "run python sample_blends/make_samples.py")


@pytest.mark.parametrize("name", list(EXPECTED))
def test_sample_exports_and_renders(bpy, chiaro, name):
    core_scene, options, warnings, engine, view_transform, filepath = sample_export(bpy, chiaro, name)
    meshes, lights, triangles = EXPECTED[name]
    assert (len(core_scene.meshes), len(core_scene.lights), core_scene.triangle_count) == (meshes, lights,
                                                                                          triangles)
    assert not warnings, warnings
    assert engine == "CHIARO" and view_transform == "Standard"
    assert filepath.startswith("//"), f"render output path {filepath!r} should be relative to the .blend"
    small = chiaro.core.Scene(core_scene.meshes, core_scene.materials, core_scene.lights,
                              core_scene.camera.with_resolution(80, 60), core_scene.ambient, core_scene.depth_cue)
    techniques = ["none"] + ([options["shadows"]] if options["shadows"] != "none" else [])
    for technique in techniques:
        if not technique_available(chiaro, technique):
            continue    # that shadow technique is not in core yet; F12 below reports it too
        run = dict(options, shadows=technique, supersampling=1)
        result = chiaro.core.render(small, **run)
        color = result.color
        assert color.shape == (60, 80, 3) and np.all(np.isfinite(color))
        covered = (result.triangle >= 0).mean()
        assert covered > 0.3, f"{name}: only {covered:.0%} of the image shows geometry"
        lit = color.max(axis=2)
        assert np.percentile(lit[result.triangle >= 0], 90) > 0.1, f"{name} ({technique}): the image is dark"
        assert lit.std() > 0.02, f"{name} ({technique}): the image is flat"
        if technique != "none":
            assert np.any(result.shadow < 0.5), f"{name}: {technique} finds no shadow at all"


@pytest.mark.parametrize("name", list(EXPECTED))
def test_sample_f12_through_the_engine(bpy, chiaro, name, tmp_path):
    scene = open_sample(bpy, name)
    technique = scene.chiaro.shadows
    if not technique_available(chiaro, technique):
        pytest.skip(f"core has no {technique!r} shadows yet")
    scene.render.resolution_percentage = 25
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    scene.render.filepath = str(tmp_path / "f12.exr")
    bpy.ops.render.render(write_still=True)
    assert os.path.exists(scene.render.filepath), f"F12 of {name} wrote no image (see the engine's report)"
    pixels, _names = read_image(scene.render.filepath)
    assert pixels.shape[:2] == (60, 80)
    assert np.asarray(pixels)[..., :3].max() > 0.1


# The ground of each sample: the surface that the exposure test measures.
GROUND = {"showcase": "Ground", "shadow_volumes": "Floor", "psm_checkerboard": "Checkerboard",
          "shading": "Floor", "lights": "Floor", "reflections": "Ground"}


@pytest.mark.parametrize("name", list(EXPECTED))
def test_sample_exposure_suits_the_standard_view_transform(bpy, chiaro, name):
    # Standard clips scene-linear values at 1 and its sRGB curve flattens
    # towards it (0.75 shows as 0.88 of white): a lit ground near 1 reads as
    # flat white, without its falloff, spot edges or the shadows' contrast.
    core_scene, options, *_ = sample_export(bpy, chiaro, name)
    small = chiaro.core.Scene(core_scene.meshes, core_scene.materials, core_scene.lights,
                              core_scene.camera.with_resolution(80, 60), core_scene.ambient, core_scene.depth_cue)
    technique = options["shadows"] if technique_available(chiaro, options["shadows"]) else "none"
    result = chiaro.core.render(small, **dict(options, shadows=technique, supersampling=1))
    names = [mesh.name for mesh in core_scene.meshes]
    first = np.cumsum([0] + [len(mesh.triangles) for mesh in core_scene.meshes])
    k = names.index(GROUND[name])
    on_ground = (result.triangle >= first[k]) & (result.triangle < first[k + 1])
    lit = on_ground & (result.shadow.max(axis=0) > 0.5)   # seen by at least one light
    assert lit.sum() > 300, f"{name}: only {lit.sum()} pixels of lit {GROUND[name]}"
    values = result.color[lit]                              # (N, 3) float32
    mean = float(values.mean())
    assert 0.1 < mean < 0.85, (f"{name} ({technique}): the lit {GROUND[name]} averages {mean:.3f}; "
                               "keep it in (0.1, 0.85): change the light powers or the ground colour")
    bright = float(np.percentile(values.max(axis=1), 95))
    assert bright < 0.75, (f"{name} ({technique}): 5% of the lit {GROUND[name]} is above {bright:.3f}, "
                           "which the Standard view transform shows as almost white")


# --------------------------------------------------------------------------
# what each scene is for
# --------------------------------------------------------------------------

def _segment_hits(origin, target, corners):
    """Whether the segment origin -> target crosses any triangle (F, 3, 3) (Moller-Trumbore)."""
    d = target - origin
    e1, e2 = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
    p = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origin - corners[:, 0]
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    v = (q @ d) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    return bool(np.any(ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-6) & (t < 1 - 1e-6)))


def _world_corners(mesh):
    world = mesh.vertices @ mesh.transform[:3, :3].T + mesh.transform[:3, 3]
    return world[mesh.triangles]


def test_shadow_volumes_camera_is_inside_a_shadow_volume(bpy, chiaro):
    core_scene, options, *_ = sample_export(bpy, chiaro, "shadow_volumes")
    assert options["shadows"] == "shadow_volume"
    roof = next(m for m in core_scene.meshes if m.name == "Roof")
    light = core_scene.lights[0]
    # Inside the roof's shadow volume = the roof blocks the segment light -> eye.
    assert _segment_hits(light.position, core_scene.camera.eye, _world_corners(roof))
    # Every mesh is closed: each edge is shared by exactly two triangles.
    for mesh in core_scene.meshes:
        edges = np.sort(mesh.triangles[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        _, counts = np.unique(edges, axis=0, return_counts=True)
        assert np.all(counts == 2), f"{mesh.name} is not closed"


def test_psm_checkerboard_alternates_materials(bpy, chiaro):
    core_scene, options, *_ = sample_export(bpy, chiaro, "psm_checkerboard")
    assert options["shadows"] == "psm"
    board = next(m for m in core_scene.meshes if m.name == "Checkerboard")
    names = [core_scene.materials[i].name for i in board.material_ids]
    assert names.count("Checker White") == names.count("Checker Black") == 1600
    # Neighbouring squares differ: the square's colour is (i + j) % 2 of its grid cell.
    centers = _world_corners(board).mean(axis=1)
    cell = np.floor(centers[:, :2] + 20.0).astype(int)
    parity = cell.sum(axis=1) % 2
    black = np.array([n == "Checker Black" for n in names])
    assert np.all(black == (parity == 1)) or np.all(black == (parity == 0))
    assert core_scene.camera.eye[2] < 1.0, "the camera is close to the board"


def test_shading_sphere_is_low_poly_with_a_small_highlight(bpy, chiaro):
    core_scene, options, *_ = sample_export(bpy, chiaro, "shading")
    sphere = next(m for m in core_scene.meshes if m.name == "Low-poly Sphere")
    assert len(sphere.triangles) == 100 and sphere.normals is None   # smooth: vertex normals from core
    cylinder = next(m for m in core_scene.meshes if m.name == "Faceted Cylinder")
    assert cylinder.normals_kind == "corner"                          # sharp rims: Blender's corner normals
    caps = np.abs(cylinder.normals[..., 2]) > 0.99
    assert caps.all(axis=1).sum() == 20 and not caps[~caps.all(axis=1)].any()
    material = core_scene.materials[int(sphere.material_ids[0])]
    assert material.shininess > 100, "a small highlight needs a large exponent"
    assert options["shading"] == "flat"


def test_lights_sample_has_spot_exponents_attenuation_and_depth_cue(bpy, chiaro):
    core_scene, options, *_ = sample_export(bpy, chiaro, "lights")
    spots = sorted(light.exponent for light in core_scene.lights if light.kind == "spot")
    assert spots == [1.0, 8.0, 64.0]
    (point,) = [light for light in core_scene.lights if light.kind == "point"]
    np.testing.assert_allclose(point.attenuation, (1.0, 0.5, 0.0))
    assert core_scene.depth_cue is not None and core_scene.depth_cue.b_min < core_scene.depth_cue.b_max


def test_showcase_has_plastic_metal_and_matte(bpy, chiaro):
    core_scene, options, *_ = sample_export(bpy, chiaro, "showcase")
    used = {core_scene.materials[i].name: core_scene.materials[i]
            for m in core_scene.meshes for i in np.unique(m.material_ids)}
    assert np.all(used["Gold"].diffuse == 0) and used["Gold"].f0.min() > 0.2           # metals
    assert np.all(used["Chrome"].diffuse == 0) and used["Chrome"].f0.min() > 0.8
    assert used["Red Plastic"].f0.max() == pytest.approx(0.04)                         # dielectric
    assert np.all(used["Blue Matte"].specular == 0)                                    # matte
    assert sorted(light.kind for light in core_scene.lights) == ["point", "spot"]


def test_reflections_sample_has_metals_plastic_a_cube_map_and_a_mirror_in_an_hdr_world(bpy, chiaro):
    core_scene, options, *_ = sample_export(bpy, chiaro, "reflections")
    env = core_scene.environment
    assert env is not None and env.image is not None and env.image.max() > 10.0     # an HDR sun in the map
    names = {m.name: m for m in core_scene.materials}
    for metal in ("Chrome", "Gold", "Cube-Map Chrome", "Mirror"):
        assert np.all(names[metal].diffuse == 0.0) and names[metal].f0.min() > 0.25, metal
    assert names["Glossy Plastic"].diffuse.max() > 0.5 and names["Glossy Plastic"].f0.max() < 0.1
    assert options["lighting"] == "blinn_phong" and options["shadows"] == "raytraced"
    # The mirror stands behind the objects and faces the camera.
    mirror = next(m for m in core_scene.meshes if m.name == "Mirror")
    assert mirror.transform[1, 3] > 2.0
    reflective = getattr(bpy.data.materials["Cube-Map Chrome"].chiaro, "reflection", None)
    if reflective is not None:                # the add-on's per-material switch
        assert names["Cube-Map Chrome"].reflection == "cube_map" and names["Mirror"].reflection == "mirror"
