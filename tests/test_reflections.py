"""Reflection cube maps and ray-traced mirrors (core.reflections) and their sheet.

The expectations: a cube map's faces are renders with its cameras; its
lookup returns the direction a texel was rendered in (analytic); a plane
mirror shows what a camera mirrored in its plane sees; a cube map agrees
with the mirror for far surroundings and not for near ones (parallax).
"""

import copy
import json
import os

import numpy as np
import pytest
import scenes

import core
from core import reflections
from core.cli import main
from core.explain import reflections as sheet
from core.render import Renderer
from core.scenefile import save_scene


def _material(name, kind=None, **kw):
    m = core.Material(name, **kw)
    if kind is not None:
        m.reflection = kind
    return m


def chrome(kind):
    """A near-mirror for Cook-Torrance (the model these tests render with): m = 0.01, F0 = 0.9."""
    return _material("chrome", kind, ambient=0.0, diffuse=0.0, specular=1.0, shininess=200, roughness=0.01,
                     f0=0.9)


CT = "cook_torrance"


def ball_scene(kind="mirror", box_at=(1.0, -0.6, 0.3), box_size=0.6, width=96, height=72, environment=True,
               ground=True):
    """A chrome ball on a green ground beside a red box, under a blue sky (uniform environment)."""
    # Without ``ground``, the ground is 50 units below and 50 x larger: it is far from the ball too.
    ground = core.Mesh(*core.primitives.plane(8, 4), material_ids=2, name="ground",
                       transform=None if ground else core.primitives.translate_scale((0, 0, -50), 50))
    ball = scenes.sphere(0.7, (0, 0, 0.7), 48, 24)
    ball = core.Mesh(ball.vertices, ball.triangles, transform=ball.transform, material_ids=0, name="ball")
    box = scenes.box(box_size, box_at)
    box = core.Mesh(box.vertices, box.triangles, transform=box.transform, material_ids=1, name="box")
    mats = [chrome(kind), _material("red", ambient=0.2, diffuse=(0.8, 0.2, 0.1), specular=0.3),
            _material("green", ambient=0.2, diffuse=(0.3, 0.5, 0.3), specular=0.0)]
    env = core.Environment(color=(0.3, 0.4, 0.6)) if environment else None
    cam = scenes.camera((0, -4, 2.0), (0, 0, 0.6), width, height, far=200)
    return core.Scene([ground, ball, box], mats, [core.PointLight((2, -1, 3), intensity=10)], cam, ambient=0.1,
                      environment=env)


# --------------------------------------------------------------------------
# the cube map
# --------------------------------------------------------------------------

def direction_cube(n):
    """A cube map whose every texel (border too) holds (d + 1) / 2 of the direction it was rendered in."""
    cams = reflections.face_cameras(np.zeros(3), n, 0.1, 10.0)
    faces = np.empty((6, n + 2, n + 2, 3), dtype=np.float32)
    for i, cam in enumerate(cams):
        d = reflections._pixel_directions(cam, np.arange((n + 2) ** 2))
        faces[i] = ((d.T + 1.0) / 2.0).reshape(n + 2, n + 2, 3)
    return reflections.CubeMap.from_cameras(faces, cams, np.zeros(3))


def test_cube_map_lookup_picks_the_face_of_the_largest_component_and_returns_its_direction():
    cube = direction_cube(16)
    axes = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float).T
    face, x, y = cube.face_of(axes)
    assert face.tolist() == [0, 1, 2, 3, 4, 5]
    np.testing.assert_allclose(np.c_[x, y], 0.0, atol=1e-12)
    # Face centres: between four texels, bilinear of a smooth field, error O(texel^2).
    np.testing.assert_allclose(cube.radiance(axes), (axes + 1) / 2, atol=2e-3)
    # A texel centre gives its texel exactly.
    cam = reflections.face_cameras(np.zeros(3), 16, 0.1, 10.0)[2]
    d = reflections._pixel_directions(cam, [5 * 18 + 7])
    np.testing.assert_allclose(cube.radiance(d), (d + 1) / 2, atol=1e-6)


def test_cube_map_lookup_is_continuous_over_edges_and_corners():
    n = 16
    cube = direction_cube(n)
    rng = np.random.default_rng(1)
    # Points on the edges and corners of the cube (two or three equal largest components).
    edge = np.array([[1, 1, t] for t in np.linspace(-0.9, 0.9, 7)] + [[1, -1, 1], [-1, 1, -1], [1, 0.3, -1]]).T
    for sign in ([1, 1, 1], [-1, 1, 1], [1, -1, -1]):
        e = edge * np.array(sign)[:, None]
        e = e / np.linalg.norm(e, axis=0)
        wobble = 1e-7 * rng.standard_normal(e.shape)       # either side of the seam
        a = cube.radiance((e + wobble) / np.linalg.norm(e + wobble, axis=0))
        b = cube.radiance((e - wobble) / np.linalg.norm(e - wobble, axis=0))
        np.testing.assert_allclose(a, b, atol=5e-3)         # the two faces agree across the seam
        np.testing.assert_allclose(a, (e + 1) / 2, atol=5e-3)


def test_cube_map_lookup_converges_with_resolution():
    rng = np.random.default_rng(2)
    d = rng.standard_normal((3, 2000))
    d /= np.linalg.norm(d, axis=0)
    errors = [np.abs(direction_cube(n).radiance(d) - (d + 1) / 2).max() for n in (8, 32)]
    assert errors[1] < errors[0] / 8                       # second order: 16x for 4x the texels, allow 8x


def test_cube_map_faces_are_renders_with_the_same_cameras():
    scene = ball_scene("cube_map", width=64, height=48)
    renderer = Renderer(scene)
    renderer.render()
    cube = renderer.cube_map(1)
    assert cube.resolution == reflections.DEFAULT_CUBE_MAP_RESOLUTION
    np.testing.assert_allclose(cube.centre, (0, 0, 0.7), atol=1e-9)
    small = Renderer(scene, reflection_options={"cube_map_resolution": 24})
    small.render()
    cube = small.cube_map(1)
    cams = reflections.face_cameras(cube.centre, 24, *reflections._near_far(small.base_geometry, cube.centre))
    # Without shadows the ball hidden from the faces is the scene without the ball.
    rest = core.Scene([scene.meshes[0], scene.meshes[2]], scene.materials, scene.lights, scene.camera,
                      scene.ambient, environment=scene.environment)
    for i, cam in enumerate(cams):
        direct = core.render(core.Scene(rest.meshes, rest.materials, rest.lights, cam, rest.ambient,
                                        environment=rest.environment))
        differ = np.abs(direct.color - cube.faces[i]).max(axis=2) > 1e-5
        assert differ.mean() < 0.01, (i, differ.mean())


def test_a_hidden_object_still_casts_its_shadow_into_its_cube_map():
    scene = ball_scene("cube_map", width=48, height=36)
    lit = Renderer(scene, reflection_options={"cube_map_resolution": 32})
    lit.render(shadows="none")
    shadowed = Renderer(scene, reflection_options={"cube_map_resolution": 32})
    shadowed.render(shadows="raytraced")
    below = 5                                                 # the -z face: the ground under the ball
    a, b = lit.cube_map(1).faces[below], shadowed.cube_map(1, shadows="raytraced").faces[below]
    centre = slice(14, 20)
    assert b[centre, centre].mean() < 0.5 * a[centre, centre].mean()


def culling_scene(width=40, height=30):
    """The chrome ball in a room (the cube map's centre inside the room's bounding box: its walls cross
    every face's edges), spheres on the faces' edges and corners, and triangles that cross, or lie
    within, the faces' near plane at the ball's centre."""
    room = scenes.box((6.0, 5.0, 4.0), (0.3, 0.2, 1.5), name="room")
    meshes = [core.Mesh(*core.primitives.plane(8, 4), material_ids=2, name="ground"),
              core.Mesh(scenes.sphere(0.7, (0, 0, 0.7), 24, 12).vertices,
                        scenes.sphere(0.7, (0, 0, 0.7), 24, 12).triangles, material_ids=0, name="ball"),
              core.Mesh(room.vertices, room.triangles, transform=room.transform, material_ids=3, name="room")]
    for k, at in enumerate([(1.5, 1.5, 0.7), (-1.2, 0.1, 1.9), (1.3, -1.3, 2.0), (0.0, -1.8, 0.7), (0.2, 0.1, 2.6)]):
        s = scenes.sphere(0.5, at, 16, 8, name=f"s{k}")
        meshes.append(core.Mesh(s.vertices, s.triangles, transform=s.transform, material_ids=1 + k % 3,
                                name=s.name))
    mats = [chrome("cube_map"), _material("red", ambient=0.2, diffuse=(0.8, 0.2, 0.1), specular=0.3),
            _material("green", ambient=0.2, diffuse=(0.3, 0.5, 0.3), specular=0.0),
            _material("grey", ambient=0.2, diffuse=(0.5, 0.5, 0.6), specular=0.2)]
    cam = scenes.camera((0, -2.5, 1.6), (0, 0, 0.7), width, height, far=200)
    scene = core.Scene(meshes, mats, [core.PointLight((1.8, -1.4, 2.8), intensity=10)], cam, ambient=0.1)
    # The near plane at the centre the faces will have: triangles reaching into it, and one within it.
    geometry = Renderer(scene).base_geometry
    centre = reflections.object_centre(geometry, [1])
    near = reflections._near_far(geometry, centre)[0]
    c = centre
    close = np.array([c + (0.5 * near, 0.2 * near, 0.0), c + (2.0, 1.0, 0.5), c + (2.0, -1.2, -0.3),   # +x near
                      c + (0.1 * near, -0.3 * near, 0.2 * near), c + (-1.5, 0.4, 1.5), c + (0.3, 1.6, 1.4),
                      c + (0.2 * near, 0.1 * near, 0.0), c + (-0.3 * near, 0.2 * near, 0.1 * near),
                      c + (0.1 * near, -0.4 * near, 0.3 * near)])                                 # within it
    meshes.append(core.Mesh(close, np.arange(9).reshape(3, 3), material_ids=1, name="near"))
    return core.Scene(meshes, mats, scene.lights, cam, ambient=0.1)


@pytest.mark.parametrize("shadows, threads", [("none", 1), ("none", 2), ("raytraced", 2), ("shadow_map", 1)])
def test_culled_cube_map_faces_equal_the_unculled_faces_to_the_bit(shadows, threads):
    scene = culling_scene()
    renderer = Renderer(scene, threads=threads, reflection_options={"cube_map_resolution": 24})
    renderer.render(lighting=CT, shadows=shadows)
    culled = reflections.cube_views(renderer, [1], 24)
    full = reflections.cube_views(renderer, [1], 24, cull=False)
    valid = np.count_nonzero(culled[0]._without_hidden[1].valid)
    kept = [len(v._subset) for v in culled]
    assert max(kept) < valid and min(kept) < valid / 2, (kept, valid)     # the culling does cull
    for a, b in zip(culled, full):
        ra, rb = a.render(CT, shadows=shadows), b.render(CT, shadows=shadows)
        for image in ("color", "alpha", "depth", "triangle", "normal", "shadow"):
            assert np.array_equal(getattr(ra, image), getattr(rb, image)), image
    faces = reflections.render_cube_map(renderer, [1], 24, CT, shadows=shadows, views=culled).faces
    reference = reflections.render_cube_map(renderer, [1], 24, CT, shadows=shadows, views=full).faces
    assert np.array_equal(faces, reference)
    assert np.array_equal(renderer.cube_map(1, CT, shadows=shadows).faces, reference)    # the renderer's culls


def test_the_triangles_a_face_leaves_out_draw_no_fragment():
    # A soup of triangles of every size around a centre, from 1e-7 to 10 units away (many cross the
    # faces' side planes and the near plane); what each face leaves out, drawn alone, covers nothing.
    rng = np.random.default_rng(7)
    centre = np.array([0.4, -0.3, 1.1])
    n = 4000
    direction = rng.normal(size=(3 * n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    points = centre + direction * 10.0 ** rng.uniform(-7, 1, size=(3 * n, 1))
    mesh = core.Mesh(points, np.arange(3 * n).reshape(n, 3), name="soup")
    scene = core.Scene([mesh], [core.Material()], [core.PointLight((0, 0, 5))],
                       scenes.camera((0, -5, 1), (0, 0, 1), 16, 16))
    geometry = Renderer(scene).base_geometry
    near, far = 1e-6, 100.0
    cams = reflections.face_cameras(centre, 30, near, far)
    subsets = reflections.face_triangles(geometry, geometry.valid, cams)
    for cam, subset in zip(cams, subsets):
        left_out = np.setdiff1d(np.arange(n), subset)
        assert 0 < len(subset) < n and len(left_out) > n / 4
        clip = core.raster.clip_coordinates(cam.clip_from_world, geometry.positions)
        drawn = sum(len(f.pixel) for f in core.raster.fragments(clip, cam.width, cam.height,
                                                               triangles=geometry.triangles[left_out]))
        assert drawn == 0
        full = core.visibility.camera_pass(geometry, cam)
        part = core.visibility.camera_pass(geometry, cam, subset=subset)
        assert np.array_equal(full.tri_buffer, part.tri_buffer) and np.array_equal(full.zbuffer, part.zbuffer)
        assert np.array_equal(full.bary, part.bary) and np.array_equal(full.position, part.position)


def test_reflection_options_are_validated():
    assert reflections.read_options(None) == {"cube_map_resolution": 256}
    for bad in ({"cube_map_resolution": 2}, {"cube_map_resolution": 1.5}, {"cube_map_resolution": True}):
        with pytest.raises(core.SceneError, match="cube_map_resolution"):
            reflections.read_options(bad)
    with pytest.raises(core.SceneError, match="unknown option 'size'"):
        Renderer(ball_scene(), reflection_options={"size": 3})


# --------------------------------------------------------------------------
# ray-traced mirrors
# --------------------------------------------------------------------------

def mirror_and_quad(kind="mirror", width=120, height=90):
    mirror = _material("mirror", kind, ambient=0.0, diffuse=0.0, specular=1.0, shininess=50, roughness=0.01, f0=0.9)
    red = _material("red", ambient=0.2, diffuse=(0.8, 0.2, 0.1), specular=0.3)
    plane = core.Mesh(*core.primitives.plane(4, 1), material_ids=0, name="mirror")
    box = scenes.box(1.0, (0.3, 0.2, 0.8))
    box = core.Mesh(box.vertices, box.triangles, transform=box.transform, material_ids=1, name="box")
    cam = scenes.camera((0, -4, 2.5), (0, 0, 0), width, height)
    return core.Scene([plane, box], [mirror, red], [core.PointLight((2, -1, 3), intensity=10)], cam, ambient=0.1)


def traced_image(renderer, shadows="none"):
    """The radiance the mirror rays bring, as an (H, W, 3) image (0 off the mirrors); supersampling 1."""
    renderer.render(CT, shadows=shadows)
    samples, _ = reflections._reflective_samples(renderer)
    normals = renderer.normals("phong", "area", "perspective")
    light = reflections.mirror_light(renderer, samples, normals, CT, shadows)
    surf = renderer.surface()
    out = np.zeros((surf.height * surf.width, 3))
    out[surf.index[samples]] = light.T
    return out.reshape(surf.height, surf.width, 3), light, samples, normals


@pytest.mark.parametrize("shadows", ["none", "raytraced"])
@pytest.mark.parametrize("backend", ["embree", "numpy"])
def test_a_plane_mirror_shows_what_the_mirrored_camera_sees(shadows, backend):
    if backend == "embree" and not core.shadows.raytrace.has_embree():
        pytest.skip("embreex is not installed")
    options = {"raytrace_backend": backend}
    scene = mirror_and_quad()
    reflected, _, _, _ = traced_image(Renderer(scene, shadow_options=options), shadows)
    flip = np.diag([1.0, 1.0, -1.0, 1.0])                     # the mirror's plane is z = 0
    cam = scene.camera
    mirrored = core.Camera(flip @ cam.world_from_camera, fov_deg=cam.fov_deg, width=cam.width,
                           height=cam.height, near=cam.near, far=cam.far)
    assert mirrored.mirrored
    seen = core.render(core.Scene([scene.meshes[1]], scene.materials, scene.lights, mirrored, scene.ambient),
                       CT, shadows=shadows, shadow_options=options)
    with_mirror = core.render(scene, CT)
    on_mirror = (with_mirror.triangle >= 0) & (with_mirror.triangle < len(scene.meshes[0].triangles))
    assert (seen.alpha[on_mirror] > 0).sum() > 500            # the box is seen in the mirror
    diff = np.abs(reflected - seen.color).max(axis=2)[on_mirror]
    assert diff.mean() < 1e-3
    assert (diff > 0.02).mean() < 0.01                         # rasterization's edge pixels at most


def test_the_mirror_light_enters_the_specular_term_through_the_shared_hook():
    scene = mirror_and_quad()
    renderer = Renderer(scene)
    _, light, samples, normals = traced_image(renderer)
    with_mirror = renderer.render(CT)
    without = core.render(sheet.with_reflection(scene, [0], "none"), CT)
    surf = renderer.surface()
    params = renderer.material_params().take(samples)
    expect = core.envmap.environment_specular(CT, params, normals[:, samples], surf.view_dir[:, samples], light)
    got = (with_mirror.color - without.color).reshape(-1, 3)[surf.index[samples]].T
    np.testing.assert_allclose(got, expect, atol=2e-5)
    assert expect.max() > 0.1


def test_mirror_rays_escape_to_the_environment():
    scene = mirror_and_quad()
    env = core.Environment(color=(0.2, 0.5, 0.9))
    scene = core.Scene(scene.meshes, scene.materials, scene.lights, scene.camera, scene.ambient, environment=env)
    _, light, _, _ = traced_image(Renderer(scene))
    sky = np.abs(light.T - (0.2, 0.5, 0.9)).max(axis=1) < 1e-12
    assert sky.sum() > 0.5 * light.shape[1]


@pytest.mark.parametrize("split", [None, (40, 100)], ids=["one geometry", "scenes of several geometries"])
def test_first_hit_of_embree_and_the_numpy_twin_agree(monkeypatch, split):
    if not core.shadows.raytrace.has_embree():
        pytest.skip("embreex is not installed")
    if split is not None:   # Embree's primID counts within a geometry: the hit must be mapped through it
        monkeypatch.setattr(core.shadows.raytrace, "EMBREE_TRIANGLES_PER_GEOMETRY", split[0])
        monkeypatch.setattr(core.shadows.raytrace, "EMBREE_TRIANGLES_PER_SCENE", split[1])
    scene = ball_scene()
    renderer = Renderer(scene)
    renderer.render()
    g = renderer.base_geometry
    rng = np.random.default_rng(3)
    o = np.array([0.0, -3.0, 0.8])[:, None] + 0.1 * rng.standard_normal((3, 500))
    d = rng.standard_normal((3, 500)) + np.array([0, 3.0, -0.5])[:, None]
    d /= np.linalg.norm(d, axis=0)
    t1, b1 = reflections.first_hit(renderer.shadow_state().embree(), g, o, d)
    t2, b2 = reflections.first_hit(core.shadows.raytrace.NumpyOccluders(g), g, o, d)
    assert (t1 >= 0).sum() > 100 and (t1 < 0).sum() > 10
    assert (t1 == t2).mean() > 0.99
    same = (t1 == t2) & (t1 >= 0)
    np.testing.assert_allclose(b1[:, same], b2[:, same], atol=1e-4)


def _hdr_world():
    """A latitude-longitude world that varies with every direction (escaping rays read it per ray)."""
    h, w = 16, 32
    y, x = np.mgrid[0:h, 0:w]
    return core.Environment(image=np.stack([0.2 + x / w, 0.3 + 0.5 * y / h, 0.5 + 0.2 * np.sin(x / 3.0)], -1),
                            rotation_deg=25)


@pytest.mark.parametrize("world", ["uniform", "hdr", "none"])
@pytest.mark.parametrize("mirrors", ["all", "ball"], ids=["every mesh a mirror", "one mirror among others"])
def test_the_mirror_image_is_the_same_for_any_block_size_and_thread_count(monkeypatch, world, mirrors):
    # The blocks' rays miss and hit in every mix: a block's escaping rays see the world (filled before the
    # hits are written over it), its hits their local light; each sample's light is its own.
    scene = ball_scene(environment=False)
    env = {"uniform": core.Environment(color=(0.3, 0.4, 0.6)), "hdr": _hdr_world(), "none": None}[world]
    kinds = ["mirror"] * 3 if mirrors == "all" else ["mirror", "none", "none"]
    mats = [copy.copy(m) for m in scene.materials]
    for m, kind in zip(mats, kinds):
        m.reflection = kind
    scene = core.Scene(scene.meshes, mats, scene.lights, scene.camera, scene.ambient, environment=env)
    reference = Renderer(scene, threads=1).render(CT, shadows="raytraced")
    monkeypatch.setattr(reflections, "MIRROR_RAYS_PER_BLOCK", 101)
    for threads in (1, 2):
        got = Renderer(scene, threads=threads).render(CT, shadows="raytraced")
        assert np.array_equal(got.color, reference.color), threads
    # Not trivially equal: the mirrors' rays both hit the scene and escape, and what they bring shows.
    renderer = Renderer(scene)
    _, light, samples, _ = traced_image(renderer, "raytraced")
    assert len(samples) > 300 and np.ptp(light) > 0.05
    plain = core.render(sheet.with_reflection(scene, [0] if mirrors == "ball" else [0, 1, 2], "none"), CT,
                        shadows="raytraced")
    assert np.abs(plain.color - reference.color).max() > 0.05


def test_reflection_vectors_mirror_the_view_and_stay_above_the_surface():
    n = np.array([[0.0, 0.0, 1.0]]).T
    v = np.array([[0.6, 0.0, 0.8]]).T
    np.testing.assert_allclose(reflections.reflection_vectors(n, v), [[-0.6], [0.0], [0.8]], atol=1e-12)
    # A shading normal tilted so far that r dips below the geometric surface is bent back to it.
    n = np.array([[0.8, 0.0, 0.6]]).T
    v = np.array([[-0.8, 0.0, 0.6]]).T
    r = reflections.reflection_vectors(n, v, np.array([[0.0, 0.0, 1.0]]).T)
    assert r[2, 0] >= reflections.BELOW_SURFACE * 0.99 and abs(np.linalg.norm(r) - 1) < 1e-12


# --------------------------------------------------------------------------
# parallax, and what is left as it was
# --------------------------------------------------------------------------

def parallax_error(box_at, box_size):
    """Mean |cube map - mirror| on the ball, with the ground far away and a sun (no fall-off with distance)."""
    scene = ball_scene("cube_map", box_at=box_at, box_size=box_size, width=96, height=72, ground=False)
    scene.lights[:] = [core.DirectionalLight((-0.3, 0.5, -0.8), intensity=2)]
    cube = Renderer(scene, reflection_options={"cube_map_resolution": 64}).render(CT)
    b = Renderer(sheet.with_reflection(scene, [0], "mirror"))
    mirror = b.render(CT)
    return sheet.mean_abs_error(cube.color, mirror.color, sheet.reflective_pixels(b, mirror, [0]))


def test_the_cube_map_agrees_with_the_mirror_far_away_and_not_near():
    # The same box beside the ball, and 20 x farther from its centre and 20 x bigger (the same solid angle).
    centre = np.array([0.0, 0.0, 0.7])
    at = np.array([1.3, 0.0, 0.7])
    near = parallax_error(at, 1.0)
    far = parallax_error(centre + 20 * (at - centre), 20.0)
    assert near > 0.02                   # measured 0.043
    assert far < 0.1 * near              # measured 0.0016: texel filtering and edges only
    assert far < 0.005


def test_scenes_without_cube_maps_or_mirrors_render_as_before():
    scene = ball_scene(None)
    a = core.render(scene, shadows="raytraced")
    scene.materials[0].reflection = "environment"
    b = core.render(scene, shadows="raytraced")
    assert np.array_equal(a.color, b.color)


def test_one_bounce_a_mirror_seen_in_a_cube_map_reflects_the_environment():
    scene = ball_scene("cube_map", width=48, height=36)
    scene.materials[1] = _material("red mirror", "mirror", ambient=0.2, diffuse=(0.8, 0.2, 0.1), specular=0.3)
    r = Renderer(scene, reflection_options={"cube_map_resolution": 16}).render()
    assert np.isfinite(r.color).all()


# --------------------------------------------------------------------------
# the sheet and the command line
# --------------------------------------------------------------------------

def test_the_sheet_scores_the_kinds_against_the_mirror(tmp_path):
    scene = ball_scene("cube_map", width=80, height=60)
    image, report = sheet.write_sheet(scene, str(tmp_path / "s.png"), cube_map_resolution=32)
    data = json.load(open(report))
    assert data["reference"] == "mirror" and data["objects"] == ["ball"]
    k = data["kinds"]
    assert k["mirror"]["reference"] is True
    assert 0 < k["cube_map"]["mean_abs_error"] < k["environment"]["mean_abs_error"]
    assert set(k["cube_map"]["per_object"]) == {"ball"}
    assert data["reflective_pixels"] > 300
    assert os.path.getsize(image) > 1000


def test_the_sheet_refuses_a_scene_without_reflective_materials():
    scene = ball_scene(None)
    for m in scene.materials:
        m.specular = np.zeros(3)
    with pytest.raises(ValueError, match="no reflective material"):
        sheet.render_sheet(scene)


def test_cli_reflections_exit_codes_and_json_keys(tmp_path, capsys):
    scene = ball_scene(None, width=64, height=48)
    path = save_scene(scene, str(tmp_path / "scene.npz"))
    out = tmp_path / "sheet.png"
    js = tmp_path / "scores" / "s.json"
    js.parent.mkdir()
    assert main(["reflections", path, "-o", str(out), "--json", str(js), "--cube-map-resolution", "16",
                 "--resolution", "48x36"]) == 0
    data = json.load(open(js))
    assert {"reference", "kinds", "objects", "reflective_pixels", "columns", "cube_map_resolution",
            "scene_file"} <= set(data)
    assert set(data["kinds"]) == {"environment", "cube_map", "mirror"}
    assert data["scene"]["resolution"] == [48, 36]
    printed = capsys.readouterr().out
    assert "cube_map" in printed and str(out) in printed
    assert out.exists()
    assert main(["reflections", path, "-o", str(tmp_path / "x.txt")]) == 2
    assert main(["reflections", path, "-o", str(out), "--json", str(tmp_path / "x.csv")]) == 2
    assert main(["reflections", path, "-o", str(out), "--pcf", "3"]) == 2      # not used by ray tracing
    dull = copy.copy(scene)
    dull.materials = [core.Material("m", specular=0.0)] * 3
    assert main(["reflections", save_scene(dull, str(tmp_path / "dull.npz")), "-o", str(out)]) == 2
    assert "no reflective material" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["reflections", path, "-o", str(out), "--cube-map-resolution", "2"])
    assert exc.value.code == 2


@pytest.mark.parametrize("model, material", [
    ("cook_torrance", dict(roughness=0.01, f0=0.9)),            # a mirror: the cube map's own lookup
    ("cook_torrance", dict(roughness=0.3, f0=0.9)),             # glossy: pre-filtered by the lobe
    ("phong", dict(shininess=5)),                               # a wide lobe (2 / (s + 1) of the light)
])
def test_a_cube_map_of_nothing_but_the_environment_is_environment_mapping(model, material):
    # Sky above, a warm horizon band and dark ground below, in a 64 x 32 map: no scene to see but the ball.
    h, w = 32, 64
    theta = (np.arange(h) + 0.5) / h * np.pi
    phi = (np.arange(w) + 0.5) / w * 2 * np.pi
    image = np.empty((h, w, 3))
    image[...] = (0.2 + 0.8 * np.cos(theta / 2) ** 2)[:, None, None] * np.array([0.4, 0.6, 1.0])
    image[..., 0] += (1.5 * np.exp(-((theta - np.pi / 2) / 0.2) ** 2))[:, None] * (1 + np.cos(phi))[None, :]
    env = core.Environment(image=image)
    ball = scenes.sphere(0.7, (0, 0, 0), 48, 24)
    mat = _material("ball", "cube_map", ambient=0.0, diffuse=0.0, specular=1.0, **material)
    cam = scenes.camera((0, -3, 0.5), (0, 0, 0), 64, 48)
    scene = core.Scene([ball], [mat], [], cam, environment=env)
    cube = core.render(scene, model, reflection_options={"cube_map_resolution": 48})
    mapped = core.render(sheet.with_reflection(scene, [0], "environment"), model)
    on = cube.triangle >= 0
    err = np.abs(cube.color - mapped.color)[on].mean()
    assert mapped.color[on].mean() > 0.04
    assert err < 0.03 * mapped.color[on].mean()


def test_cube_maps_and_mirrors_report_progress_and_can_be_cancelled():
    messages = []

    def record(fraction, message):
        messages.append((fraction, message))

    scene = ball_scene("cube_map", width=48, height=36)
    core.render(scene, progress=record, reflection_options={"cube_map_resolution": 16})
    faces = [m for _, m in messages if m.startswith("reflections: cube map face")]
    assert {m.rsplit(" ", 1)[1] for m in faces} == {"+x", "-x", "+y", "-y", "+z", "-z"}
    fractions = [f for f, _ in messages]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0

    def cancel_in_the_cube_map(fraction, message):
        if message.startswith("reflections: cube map face -y"):
            raise core.Cancelled("stop")

    with pytest.raises(core.Cancelled):
        core.render(scene, progress=cancel_in_the_cube_map, reflection_options={"cube_map_resolution": 16})

    def cancel_in_the_mirror(fraction, message):
        if message == "reflections: mirror rays":
            raise core.Cancelled("stop")

    with pytest.raises(core.Cancelled):
        core.render(ball_scene("mirror", width=48, height=36), progress=cancel_in_the_mirror)
    # Two cube maps and a mirror: the progress still only moves forward.
    scene = ball_scene("cube_map", width=48, height=36)
    scene.materials[1] = _material("red chrome", "cube_map", ambient=0.0, diffuse=0.0, specular=1.0)
    scene.materials[2] = _material("mirror ground", "mirror", ambient=0.0, diffuse=0.0, specular=1.0)
    messages.clear()
    core.render(scene, progress=record, reflection_options={"cube_map_resolution": 16})
    fractions = [f for f, _ in messages]
    assert fractions == sorted(fractions)
    assert sum(m == "reflections: cube map face +x" for _, m in messages) >= 2


def test_the_sheet_is_refused_before_any_work_when_it_would_not_fit(tmp_path, capsys, monkeypatch):
    scene = ball_scene("cube_map", width=64, height=48)
    path = save_scene(scene, str(tmp_path / "scene.npz"))
    estimate = sheet.sheet_bytes(scene, cube_map_resolution=64)
    # The estimate grows with what the sheet holds: the cube maps' faces and the renders.
    assert sheet.sheet_bytes(scene, cube_map_resolution=512) > estimate + 6 * 12 * 500 ** 2
    big = copy.copy(scene)
    big.camera = scene.camera.with_resolution(640, 480)
    assert sheet.sheet_bytes(big, cube_map_resolution=64) > 50 * estimate // 10
    monkeypatch.setenv("CHIARO_MEMORY_LIMIT", "1M")
    out = tmp_path / "sheet.png"
    assert main(["reflections", path, "-o", str(out), "--cube-map-resolution", "64"]) == 2
    err = capsys.readouterr().err
    assert "reflections sheet" in err and "--cube-map-resolution" in err
    assert not out.exists()


@pytest.mark.parametrize("filter", ["bilinear", "trilinear"])
def test_a_textured_quad_in_the_plane_mirror(filter):
    # A checkerboard on the box: the mirror shows it as the mirrored camera does (finest mip level).
    checker = np.kron((np.indices((4, 4)).sum(axis=0) % 2)[..., None] * np.ones(3), np.ones((8, 8, 1)))
    tex = core.texture.Texture(0.1 + 0.8 * checker, colorspace="linear", filter=filter, name="checker")
    scene = mirror_and_quad(width=160, height=120)
    box = scene.meshes[1]
    uv = np.stack([box.vertices[:, 0] + 0.5, box.vertices[:, 2] + box.vertices[:, 1] + 0.5], axis=1)
    box = core.Mesh(box.vertices, box.triangles, transform=box.transform, material_ids=1, name="box", uv=uv)
    mats = [scene.materials[0], core.Material("checker", ambient=0.2, diffuse=(1, 1, 1), specular=0.0,
                                              diffuse_texture=tex)]
    scene = core.Scene([core.Mesh(scene.meshes[0].vertices, scene.meshes[0].triangles, name="mirror"), box], mats,
                       scene.lights, scene.camera, scene.ambient)
    reflected, light, _, _ = traced_image(Renderer(scene))
    flip = np.diag([1.0, 1.0, -1.0, 1.0])
    cam = scene.camera
    mirrored = core.Camera(flip @ cam.world_from_camera, fov_deg=cam.fov_deg, width=cam.width,
                           height=cam.height, near=cam.near, far=cam.far)
    seen = core.render(core.Scene([box], mats, scene.lights, mirrored, scene.ambient), CT)
    on = (reflected.max(axis=2) > 0) & (seen.alpha > 0)
    assert on.sum() > 500 and np.isfinite(light).all()
    values = reflected[on].max(axis=1)
    assert values.max() > 3 * values.min()                    # the checkerboard shows in the mirror
    diff = np.abs(reflected - seen.color).max(axis=2)[on]
    assert np.median(diff) < 1e-3
    assert (diff > 0.05).mean() < (0.05 if filter == "trilinear" else 0.02)   # mip levels differ at most


def wall_mirror_scene(width=96, height=72):
    """A mirror floor; a grey wall behind a floating box, whose shadow falls on the wall; the camera looks
    at the floor, which shows the wall and the shadow."""
    floor = core.Mesh(*core.primitives.plane(8, 2), material_ids=0, name="mirror")
    box = scenes.box(0.6, (0.0, 1.5, 1.0))
    box = core.Mesh(box.vertices, box.triangles, transform=box.transform, material_ids=1, name="box")
    wall = core.Mesh([[-3, 3, 0], [3, 3, 0], [3, 3, 3], [-3, 3, 3]], [[0, 1, 2], [0, 2, 3]], material_ids=1,
                     name="wall")
    mats = [_material("mirror", "mirror", ambient=0.0, diffuse=0.0, specular=1.0, roughness=0.01, f0=0.9),
            _material("grey", ambient=0.1, diffuse=0.7, specular=0.0)]
    light = core.PointLight((0.0, -2.0, 1.5), intensity=20)
    cam = scenes.camera((0.0, -3.0, 1.0), (0.0, 1.5, 0.0), width, height)
    return core.Scene([floor, box, wall], mats, [light], cam, ambient=0.1)


@pytest.mark.filterwarnings("ignore:shadow volumes")       # the open floor and wall cast two-sided
def test_the_mirrors_hits_are_shadowed_by_the_views_technique():
    assert [reflections.hit_technique(t) for t in ("none", "raytraced", "shadow_map", "psm", "shadow_volume")] == \
        ["none", "raytraced", "shadow_map", "raytraced", "raytraced"]
    scene = wall_mirror_scene()
    light = {t: traced_image(Renderer(scene), t)[1] for t in ("none", "raytraced", "shadow_map", "shadow_volume")}
    darker = light["none"].max(axis=0) - light["raytraced"].max(axis=0) > 0.05
    assert darker.sum() > 50                                    # the box's shadow, seen in the mirror
    np.testing.assert_array_equal(light["shadow_volume"], light["raytraced"])    # ray-traced at the hits
    differ = np.abs(light["shadow_map"] - light["raytraced"]).max(axis=0) > 0.05
    assert differ.mean() < 0.02                                 # a shadow map, not ray tracing: edges differ
    assert (np.abs(light["shadow_map"] - light["none"]).max(axis=0) > 0.05).sum() > 0.8 * darker.sum()


def test_an_update_keeps_the_cube_maps_for_a_new_camera_and_drops_them_for_new_lights():
    scene = ball_scene("cube_map", width=48, height=36)
    renderer = Renderer(scene, reflection_options={"cube_map_resolution": 16})
    first = renderer.render()
    assert "reflections: cube map" in first.timings
    cam = scenes.camera((0.5, -4, 2.2), (0, 0, 0.6), 48, 36, far=200)
    moved = renderer.update(camera=cam).render()
    assert "reflections: cube map" not in moved.timings          # the same cube map: it sees all but the camera
    fresh = core.render(core.Scene(scene.meshes, scene.materials, scene.lights, cam, scene.ambient,
                                   environment=scene.environment), reflection_options={"cube_map_resolution": 16})
    np.testing.assert_array_equal(moved.color, fresh.color)
    lit = renderer.update(lights=[core.PointLight((-2, -1, 3), intensity=10)]).render()
    assert "reflections: cube map" in lit.timings


def test_the_variants_of_one_renderer_share_the_faces_passes_and_equal_single_renders():
    # As core.compare does: one renderer, each variant's cube map re-shades the same six face passes.
    scene = ball_scene("cube_map", width=40, height=30)
    options = {"cube_map_resolution": 24}
    shared = Renderer(scene, reflection_options=options)
    for model in ("phong", "cook_torrance"):
        for mode in ("flat", "phong"):
            cell = shared.render(model, mode, shadows="raytraced")
            alone = core.render(scene, model, mode, shadows="raytraced", reflection_options=options)
            np.testing.assert_array_equal(cell.color, alone.color)
    views = shared._cube_views[1]
    assert len(views) == 6 and all(v.builds["visibility"] == 1 for v in views)     # one camera pass per face


def test_the_sheet_reports_progress_within_each_render_and_can_be_cancelled():
    scene = ball_scene("cube_map", width=40, height=30)
    seen = []
    sheet.render_sheet(scene, cube_map_resolution=16, progress=lambda f, m: seen.append((f, m)))
    fractions = [f for f, _ in seen]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0
    assert any("Reflection cube map: reflections: cube map face" in m for _, m in seen)

    def cancel(fraction, message):
        if "Ray-traced mirror: reflections: mirror rays" in message:
            raise core.Cancelled("stop")

    with pytest.raises(core.Cancelled):
        sheet.render_sheet(scene, cube_map_resolution=16, progress=cancel)
