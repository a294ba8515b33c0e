"""A kept Renderer across scene updates: each result equals a fresh renderer's to the bit,
and what the update did not change is not built again (counted in ``Renderer.builds``)."""

import numpy as np
import pytest
import scenes

import core
from core import primitives as prim
from core.geometry import SceneGeometry
from core.render import Renderer, SceneCache
from core.shadows import ShadowUnavailable

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")  # the open ground plane, for shadow volumes

TECHNIQUES = list(core.shadows.TECHNIQUES)
OPTIONS = {"shadow_map_resolution": 256, "psm_resolution": 256}
W, H = 72, 54


def _red_box(size, at):
    return core.Mesh(*prim.box((size,) * 3), transform=prim.translate_scale(at), material_ids=1, name="box")


def _scene(width=W, height=H):
    meshes = [scenes.ground(8.0, 6), _red_box(1.0, (-0.9, 0.2, 0.5)),
              scenes.sphere(0.5, (0.9, -0.3, 0.6), segments=16, rings=8),
              core.Mesh(*prim.box((0.6, 0.6, 0.6)), transform=prim.translate_scale((0.2, 1.2, 0.3)),
                        material_ids=2, name="small")]
    materials = [core.Material("grey"), core.Material("red", diffuse=(0.8, 0.1, 0.1), shininess=40),
                 core.Material("blue", diffuse=(0.1, 0.2, 0.8), specular=(0.6, 0.6, 0.6))]
    lights = [core.PointLight((2.5, -2.0, 4.0), intensity=20, name="key"),
              core.SpotLight((-3.0, -2.0, 3.5), (0.6, 0.4, -0.7), intensity=15, exponent=3, cutoff_deg=45,
                             name="spot"),
              core.DirectionalLight((-0.3, 0.5, -0.8), intensity=0.6, name="sun")]
    cam = scenes.camera((4.0, -5.0, 3.5), (0.0, 0.0, 0.4), width, height)
    return core.Scene(meshes, materials, lights, cam, ambient=(0.05, 0.05, 0.05))


def _available(technique):
    try:
        core.render(_scene(8, 6), shadows=technique, shadow_options=OPTIONS)
    except ShadowUnavailable:
        return False
    return True


AVAILABLE = [t for t in TECHNIQUES if _available(t)]


def _render_all(renderer, **kw):
    return {t: renderer.render(shadows=t, **kw) for t in AVAILABLE}


def _assert_same(got, want):
    for name in ("color", "alpha", "depth", "triangle", "normal", "shadow"):
        a, b = getattr(got, name), getattr(want, name)
        assert a.dtype == b.dtype and a.shape == b.shape, name
        assert np.array_equal(a, b), f"{got.settings['shadows']}: {name} differs from a fresh renderer's " \
                                     f"(largest difference {np.nanmax(np.abs(a.astype(float) - b)):g})"
    assert got.light_names == want.light_names


def _check_update(changes, **render_kw):
    """Render every technique, update, render again: equal to a fresh renderer; returns the builds
    before and after the update's renders."""
    renderer = Renderer(_scene(), shadow_options=OPTIONS)
    _render_all(renderer, **render_kw)
    before = renderer.builds.copy()
    renderer.update(**changes(renderer.scene))
    got = _render_all(renderer, **render_kw)
    fresh = Renderer(renderer.scene, shadow_options=OPTIONS)
    want = _render_all(fresh, **render_kw)
    for t in AVAILABLE:
        _assert_same(got[t], want[t])
    return before, renderer.builds.copy(), fresh.builds.copy()


def _delta(before, after, key):
    return after[key] - before[key]


def test_a_moved_light_recomputes_only_its_shadows():
    def move(scene):
        return {"lights": {0: core.PointLight((1.5, -2.5, 3.0), intensity=20, name="key")}}

    before, after, _ = _check_update(move)
    assert "visibility" in after and _delta(before, after, "visibility") == 0
    for key in ("geometry", "embree", "topology", "material params"):
        assert _delta(before, after, key) == 0, key
    shadowing = [t for t in AVAILABLE if t != "none"]
    assert _delta(before, after, "shadow rows") == len(shadowing), "only the moved light's rows"
    if "raytraced" in AVAILABLE:
        assert after["embree"] == 1
    if "shadow_volume" in AVAILABLE or "shadow_map" in AVAILABLE:
        assert after["topology"] == 1


def test_lights_added_removed_and_reordered_keep_the_rows_of_unchanged_lights():
    def reorder(scene):
        key, spot, sun = scene.lights
        renamed = core.DirectionalLight(sun.direction, intensity=sun.intensity, name="sun again")
        return {"lights": [renamed, key, core.PointLight((-1.0, 2.0, 2.5), intensity=8, name="new")]}

    before, after, _ = _check_update(reorder)
    shadowing = [t for t in AVAILABLE if t != "none"]
    # "sun again" equals "sun" but for its name, "key" is the same object: only "new" is computed.
    assert _delta(before, after, "shadow rows") == len(shadowing)
    assert _delta(before, after, "visibility") == 0


def test_a_changed_material_rebuilds_no_geometry_and_no_shadows():
    def recolour(scene):
        return {"materials": {1: core.Material("red", diffuse=(0.2, 0.9, 0.1), shininess=10)}}

    before, after, _ = _check_update(recolour, lighting="blinn_phong")
    assert _delta(before, after, "material params") == 1
    for key in ("geometry", "embree", "topology", "visibility", "shadow rows"):
        assert _delta(before, after, key) == 0, key


def test_a_new_camera_keeps_the_geometry_and_its_builds():
    def look(scene):
        return {"camera": scenes.camera((3.0, -5.5, 2.5), (0.2, 0.0, 0.5), W, H)}

    before, after, _ = _check_update(look)
    assert _delta(before, after, "visibility") == 1
    for key in ("geometry", "embree", "topology"):
        assert _delta(before, after, key) == 0, key
    assert _delta(before, after, "shadow rows") == 3 * len([t for t in AVAILABLE if t != "none"])


def test_scene_wide_settings_keep_everything():
    env = core.Environment(color=(0.2, 0.3, 0.4))

    def settings(scene):
        return {"ambient": (0.1, 0.0, 0.2), "depth_cue": core.DepthCue(near=2.0, far=12.0), "environment": env,
                "ambient_source": "environment"}

    before, after, _ = _check_update(settings)
    for key in ("geometry", "embree", "topology", "visibility", "shadow rows", "material params"):
        assert _delta(before, after, key) == 0, key


@pytest.mark.parametrize("edit", ["vertices", "transform", "triangle count"])
def test_an_edited_mesh_rebuilds_the_geometry_from_the_unchanged_meshes(edit):
    def change(scene):
        old = scene.meshes[2]
        if edit == "vertices":
            v = old.vertices * np.array([1.0, 1.0, 1.4])
            mesh = core.Mesh(v, old.triangles, transform=old.transform, name=old.name)
        elif edit == "transform":
            mesh = core.Mesh(old.vertices, old.triangles, transform=prim.translate_scale((0.6, -0.8, 0.8)),
                             name=old.name)
        else:
            mesh = scenes.sphere(0.55, (0.9, -0.3, 0.6), segments=24, rings=12)
        return {"meshes": {2: mesh}}

    before, after, _ = _check_update(change)
    assert _delta(before, after, "geometry") == 1
    assert _delta(before, after, "visibility") == 1
    if "raytraced" in AVAILABLE:
        assert _delta(before, after, "embree") == 1
    if "shadow_volume" in AVAILABLE:
        assert _delta(before, after, "topology") == 1


@pytest.mark.parametrize("weighting", ["area", "angle"])
def test_geometry_copied_from_a_previous_build_equals_a_fresh_one(weighting):
    scene = _scene()
    old = SceneGeometry(scene, weighting)
    # Insert a mesh with polygons and UVs in front, drop one, edit one: every offset moves.
    v, t = prim.box((0.4, 0.4, 0.4))
    first = core.Mesh(v, t, polygons=np.arange(len(t)) // 2, uv=np.zeros((len(t), 3, 2)) + 0.25, name="front")
    meshes = [first, scene.meshes[0], scene.meshes[3], scenes.box(0.7, (0.0, 0.0, 2.0))]
    new_scene = core.Scene(meshes, scene.materials, scene.lights, scene.camera)
    copied = SceneGeometry(new_scene, weighting, previous=old)
    fresh = SceneGeometry(new_scene, weighting)
    for name in ("positions", "triangles", "face_normal", "corner_normal", "corner_uv", "material_id", "mesh_id",
                 "polygon_id", "valid", "bounds", "corner_positions", "plane_d"):
        a, b = getattr(copied, name), getattr(fresh, name)
        assert np.array_equal(a, b), name
    assert copied.mesh_ranges == fresh.mesh_ranges and copied.vertex_ranges == fresh.vertex_ranges
    assert copied.scale == fresh.scale
    # Another weighting's geometry is not a source to copy from.
    other = SceneGeometry(scene, "uniform" if weighting != "uniform" else "area")
    assert np.array_equal(SceneGeometry(new_scene, weighting, previous=other).corner_normal, fresh.corner_normal)


def test_renderers_of_two_resolutions_share_one_cache():
    cache = SceneCache()
    scene = _scene()
    small = core.Scene(scene.meshes, scene.materials, scene.lights, scene.camera.with_resolution(W // 3, H // 3))
    technique = "raytraced" if "raytraced" in AVAILABLE else AVAILABLE[-1]
    a = Renderer(small, shadow_options=OPTIONS, cache=cache)
    b = Renderer(scene, shadow_options=OPTIONS, cache=cache)
    a.render(shadows=technique)
    got = b.render(shadows=technique)
    assert cache.builds["geometry"] == 1
    if technique == "raytraced":
        assert cache.builds["embree"] == 1
    _assert_same(got, Renderer(scene, shadow_options=OPTIONS).render(shadows=technique))
    # An edit through one renderer is built once for both.
    a.update(meshes={1: _red_box(1.2, (-0.9, 0.2, 0.6))})
    b.update(meshes=a.scene.meshes)
    a.render(shadows=technique)
    got = b.render(shadows=technique)
    assert cache.builds["geometry"] == 2
    _assert_same(got, Renderer(b.scene, shadow_options=OPTIONS).render(shadows=technique))


def test_each_update_starts_new_timings():
    renderer = Renderer(_scene(), shadow_options=OPTIONS)
    first = renderer.render(shadows="none")
    assert "visibility" in first.timings
    renderer.update(lights={0: core.PointLight((0.0, 0.0, 5.0), intensity=10, name="key")})
    second = renderer.render(shadows="none")
    assert "visibility" not in second.timings, "the camera pass was kept, so this frame did not time it"
    assert "shading" in second.timings


def test_update_refuses_unknown_fields_and_bad_indices():
    renderer = Renderer(_scene())
    with pytest.raises(core.SceneError, match="unknown field 'light'"):
        renderer.update(light=[])
    with pytest.raises(core.SceneError, match=r"lights=\{7: \.\.\.\}: the index must be 0\.\.2"):
        renderer.update(lights={7: core.PointLight((0, 0, 3))})
    with pytest.raises(core.SceneError, match=r"material id \d has no material"):
        renderer.update(materials=[core.Material()])
    # A refused update leaves the renderer as it was.
    assert len(renderer.scene.materials) == 3 and len(renderer.scene.lights) == 3


def test_a_cancelled_render_keeps_what_it_finished():
    renderer = Renderer(_scene(), shadow_options=OPTIONS)
    renderer.render(shadows="none")
    calls = []

    def stop_in_shadows(fraction, message):
        calls.append(message)
        if fraction > 0.35:
            raise core.Cancelled("test")

    technique = AVAILABLE[-1]
    renderer.update(progress=stop_in_shadows, lights={0: core.PointLight((1.0, 1.0, 4.0), intensity=9, name="k")})
    with pytest.raises(core.Cancelled):
        renderer.render(shadows=technique)
    renderer.update(progress=None)
    got = renderer.render(shadows=technique)
    _assert_same(got, Renderer(renderer.scene, shadow_options=OPTIONS).render(shadows=technique))


def test_a_material_edit_keeps_the_texture_pyramids():
    from core.texture import Texture

    rng = np.random.default_rng(3)
    texture = Texture(rng.random((32, 32, 3)), colorspace="linear")
    v, t = prim.plane(size=6.0, divisions=4)
    uv = (np.take(v[:, :2], t, axis=0) + 3.0) / 6.0
    ground = core.Mesh(v, t, uv=uv, material_ids=3, name="ground")
    scene = _scene()
    scene = core.Scene([ground] + list(scene.meshes[1:]),
                       list(scene.materials) + [core.Material("textured", diffuse_texture=texture)],
                       scene.lights, scene.camera)
    renderer = Renderer(scene, shadow_options=OPTIONS)
    renderer.render(shadows="none")
    pyramid = texture._cache.get("pyramid")
    assert pyramid is not None, "the render filtered the texture through its pyramid"
    renderer.update(materials={3: core.Material("textured", diffuse_texture=texture, shininess=5)})
    got = renderer.render(shadows="none")
    assert texture._cache["pyramid"] is pyramid, "the pyramid was built again"
    _assert_same(got, Renderer(renderer.scene, shadow_options=OPTIONS).render(shadows="none"))
