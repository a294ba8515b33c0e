"""Ray-traced shadows (core.shadows.raytrace): Embree against its NumPy twin,
no acne on lit surfaces, no light leaking where objects touch, and the
behaviour without embreex.

Expected values come from geometry: a convex or flat surface facing a light
cannot shadow itself, and the shadow of an axis-aligned box on its ground
plane under a directional light is a known rectangle.
"""

import math

import numpy as np
import pytest
from failures import save_failure
from scenes import box, box_on_ground, camera, ground, sphere

import core
from core import primitives as prim
from core.geometry import SceneGeometry
from core.scene import Camera, DirectionalLight, Material, Mesh, PointLight, Scene, SpotLight
from core.shadows import ShadowUnavailable, raytrace, reach

needs_embree = pytest.mark.skipif(not raytrace.has_embree(), reason=str(raytrace.embree_unavailable_reason()))


def _random_scene(rng, n=200):
    """Small random triangles in the unit cube (one mesh)."""
    centres = rng.uniform(-1, 1, (n, 1, 3))
    verts = (centres + rng.normal(0, 0.3, (n, 3, 3))).reshape(-1, 3)
    tris = np.arange(3 * n).reshape(n, 3)
    cam = Camera.look_at((0, -5, 0), (0, 0, 0), width=8, height=8)
    return Scene([Mesh(verts, tris, name="soup")], [Material()], [], cam)


@needs_embree
def test_embree_and_numpy_twin_agree_exactly_on_random_rays():
    rng = np.random.default_rng(7)
    geometry = SceneGeometry(_random_scene(rng))
    k = 20000
    origins = rng.uniform(-1.5, 1.5, (k, 3))
    directions = rng.normal(size=(k, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    lengths = rng.uniform(0.05, 3.0, k)
    a = raytrace.EmbreeScene(geometry).occluded(origins, directions, lengths)
    b = raytrace.NumpyOccluders(geometry).occluded(origins, directions, lengths)
    # Both outcomes occur often, so agreement is not trivially all-False.
    assert 0.2 < a.mean() < 0.8
    assert np.array_equal(a, b), f"{int((a != b).sum())} of {k} rays disagree"


@pytest.mark.parametrize("light", [PointLight((0.3, -2.0, 1.5), name="point"),
                                   DirectionalLight((0.4, 0.5, -1.0), name="sun")], ids=["point", "sun"])
@pytest.mark.parametrize("facing", [True, False])
def test_shadow_rays_against_the_textbook_formulas(light, facing):
    # Blocked per-coordinate arithmetic (and float32 output for Embree) against the
    # formulas written out over whole (K, 3) rows; the samples go in as (3, K) rows.
    rng = np.random.default_rng(11)
    geometry = SceneGeometry(_random_scene(rng))
    k = 3 * raytrace.RAY_BLOCK + 17
    points = rng.uniform(-1, 1, (k, 3))
    normals = rng.normal(size=(k, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    eps = rng.uniform(1e-5, 1e-3, k)
    directional = isinstance(light, DirectionalLight)
    to_light = -np.asarray(light.direction) if directional else np.asarray(light.position) - points
    side = np.sign(np.sum(normals * to_light, axis=1)) if not facing else np.ones(k)
    side[side == 0] = 1.0
    want_o = points + normals * (eps * side)[:, None]
    if directional:
        # Long enough to leave the bounding box from each origin: 1.01 x the farthest corner.
        want_d = np.broadcast_to(to_light, (k, 3))
        lo, hi = geometry.bounds
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        want_l = 1.01 * np.linalg.norm(want_o[:, None, :] - corners[None], axis=2).max(axis=1)
    else:
        # Shortened by the light's own error: 2^-20 (|l|_inf + distance).
        v = np.asarray(light.position) - want_o
        dist = np.linalg.norm(v, axis=1)
        want_d = v / dist[:, None]
        want_l = dist - 2.0 ** -20 * (np.abs(light.position).max() + dist)
    o, d, length = raytrace.shadow_rays(light, points.T, normals.T, eps, geometry, facing)
    np.testing.assert_allclose(o, want_o, rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.broadcast_to(d, (k, 3)), want_d, rtol=0, atol=1e-15)
    np.testing.assert_allclose(length, want_l, rtol=0, atol=1e-14)
    o32, d32, l32 = raytrace.shadow_rays(light, points.T, normals.T, eps, geometry, facing, np.float32)
    assert o32.dtype == np.float32 and o32.flags.c_contiguous
    assert np.array_equal(o32, o.astype(np.float32)) and np.array_equal(l32, length.astype(np.float32))
    assert np.array_equal(np.broadcast_to(d32, (k, 3)), np.broadcast_to(d, (k, 3)).astype(np.float32))


def _ground_box_scene(light, width=96, height=72, eye=(4.0, -5.0, 4.0)):
    meshes = [ground(8.0, 4), box(1.0, (0.8, 0.3, 0.5)), sphere(0.6, (-1.2, -0.4, 0.9), 16, 8)]
    cam = camera(eye, (0, 0, 0.3), width, height)
    return Scene(meshes, [Material()], [light] if not isinstance(light, list) else light, cam)


@needs_embree
def test_compute_embree_equals_numpy_backend_on_a_rendered_scene():
    lights = [PointLight((2.0, -1.5, 3.0), name="p"), DirectionalLight((-0.3, 0.5, -1.0), name="d"),
              SpotLight((-2.5, -2.0, 3.0), (0.6, 0.4, -0.7), cutoff_deg=40, name="s")]
    scene = _ground_box_scene(lights, 64, 48)
    r = core.Renderer(scene)
    geometry, surface = r.base_geometry, r.surface()
    a = core.shadows.compute("raytraced", scene, geometry, surface, {"raytrace_backend": "embree"})
    b = core.shadows.compute("raytraced", scene, geometry, surface, {"raytrace_backend": "numpy"})
    assert np.array_equal(a, b)
    assert 0 < (a == 0).sum() and (a == 1).sum() > 0     # shadows and light in every run


@needs_embree
def test_embree_scene_is_built_once_per_render():
    scene = _ground_box_scene([PointLight((1, -1, 3)), DirectionalLight((0.2, 0.3, -1.0))])
    r = core.Renderer(scene)
    r.render(shadows="raytraced")
    first = r.shadow_state().embree()
    built = r.timings.seconds["raytraced: Embree scene"]
    r.render(shadows="raytraced", shading="flat")
    core.shadows.compute("raytraced", scene, r.base_geometry, r.surface(), {}, state=r.shadow_state())
    assert r.shadow_state().embree() is first
    assert r.timings.seconds["raytraced: Embree scene"] == built        # not built (nor timed) again


@pytest.mark.parametrize("light", [
    DirectionalLight((math.sin(math.radians(85)), 0.0, -math.cos(math.radians(85))), name="grazing sun"),
    DirectionalLight((0.0, 0.0, -1.0), name="overhead sun"),
    PointLight((0.0, 0.0, 0.05), name="low point"),        # 5 cm over a 40 m plane: grazing almost everywhere
])
def test_no_acne_on_a_lit_plane_far_from_the_origin(light):
    # A plane far from the origin stresses float32 (Embree's precision): the
    # offset must grow with the coordinates.  Nothing can shadow it.
    offset = np.array([3000.0, -2000.0, 500.0])
    gv, gt = prim.plane(40.0, 16)
    cam = Camera.look_at(offset + (0, -25, 12), offset, fov_deg=60, width=80, height=60, near=0.1, far=1000)
    if isinstance(light, PointLight):
        light = PointLight(offset + light.position, name=light.name)
    scene = Scene([Mesh(gv, gt, transform=prim.translate_scale(offset), name="plane")], [Material()], [light], cam)
    r = core.Renderer(scene)
    s = r.shadow("raytraced")
    reached = reach(scene, r.surface())
    assert reached.sum() > 0.9 * r.surface().count
    assert np.all(s[reached] == 1.0), f"{int((s[reached] < 1).sum())} lit samples have acne"


def test_no_acne_on_a_convex_tessellated_sphere():
    sv, st = prim.uv_sphere(1.0, 48, 24)
    cam = Camera.look_at((0, -4, 1), (0, 0, 0), fov_deg=40, width=96, height=96)
    scene = Scene([Mesh(sv, st, name="sphere")], [Material()],
                  [DirectionalLight((0.6, 0.8, -0.3)), PointLight((-2.0, -2.0, 1.0))], cam)
    r = core.Renderer(scene)
    s = r.shadow("raytraced")
    reached = r.shadow_state().reach()
    # Facets facing a light see it (a convex surface cannot block itself), and so do
    # the points the terminator offset lifts where the smooth shading faces it;
    # elsewhere S is 0 by its definition (core.shadows.reach).
    assert reached.sum() > reach(scene, r.surface()).sum()
    assert np.all(s[reached] == 1.0)
    assert np.all(s[~reached] == 0.0)
    assert 0.1 < reached.mean() < 0.95       # both kinds of facet are seen


def test_no_light_leaks_where_a_box_touches_the_ground():
    # Top-down orthographic view; unit box standing on z = 0; a low sun along
    # +x at elevation e casts the rectangle x in [0.5, 0.5 + 1/tan e], |y| <= 0.5.
    elevation = math.radians(30.0)
    d = (math.cos(elevation), 0.0, -math.sin(elevation))
    w = h = 160
    cam = Camera(prim.translate_scale((1.0, 0.0, 10.0)), projection="orthographic", ortho_height=4.0,
                 width=w, height=h, near=0.1, far=20)
    scene = box_on_ground([DirectionalLight(d)], cam, ground_size=8.0)
    res = core.render(scene, shadows="raytraced")
    px = 4.0 / h                                            # world size of a pixel
    xs = 1.0 + (np.arange(w) + 0.5 - w / 2) * px
    ys = -((np.arange(h) + 0.5 - h / 2) * px)
    X, Y = np.meshgrid(xs, ys)
    length = 1.0 / math.tan(elevation)
    ground = res.triangle < 2 * 2 * 2                       # the ground's 8 triangles come first
    inside = (X > 0.5 + px) & (X < 0.5 + length - px) & (np.abs(Y) < 0.5 - px)
    outside = ~((X > 0.5 - px) & (X < 0.5 + length + px) & (np.abs(Y) < 0.5 + px))
    s = res.shadow[0]
    # The first pixel column beyond the box's base is in shadow: no leak at contact.
    contact = ground & (X > 0.5) & (X < 0.5 + 1.5 * px) & (np.abs(Y) < 0.5 - px)
    if not (np.all(s[contact] == 0) and np.all(s[ground & inside] == 0) and np.all(s[ground & outside] == 1)):
        from core.grid import two_colour_mismatch
        save_failure("raytrace_contact", two_colour_mismatch(s >= 0.5, ~inside, base=res.color).image)
    assert contact.sum() >= 20
    assert np.all(s[contact] == 0), "light leaks under the box at its base"
    assert np.all(s[ground & inside] == 0)
    assert np.all(s[ground & outside] == 1)


def test_light_on_the_far_side_of_an_open_plane_gives_zero():
    gv, gt = prim.plane(4.0, 2)
    cam = Camera.look_at((0, -3, 3), (0, 0, 0), width=32, height=24)
    scene = Scene([Mesh(gv, gt)], [Material()], [PointLight((0, 0, -2.0))], cam)
    res = core.render(scene, shadows="raytraced")
    covered = res.alpha > 0
    assert covered.sum() > 100
    assert np.all(res.shadow[0][covered] == 0)   # the plane itself blocks a light under it (core.shadows.reach)
    assert np.all(res.shadow[0][~covered] == 1)  # background: no surface, nothing to shadow


def test_without_embree_small_scenes_fall_back_and_large_ones_are_unavailable(monkeypatch):
    monkeypatch.setattr(raytrace, "_EMBREE", None)
    monkeypatch.setattr(raytrace, "_EMBREE_ERROR", "embreex cannot be imported (test)")
    monkeypatch.setattr(raytrace, "has_embree", lambda: False)
    small = _ground_box_scene(PointLight((2.0, -1.5, 3.0)), 32, 24)
    assert raytrace.resolve_backend(SceneGeometry(small)) == "numpy"
    s = core.render(small, shadows="raytraced").shadow
    assert s.min() == 0 and s.max() == 1
    gv, gt = prim.plane(8.0, 40)                               # 3200 triangles
    large = Scene([Mesh(gv, gt)], [Material()], [PointLight((0, 0, 3))], small.camera)
    with pytest.raises(ShadowUnavailable, match="embreex cannot be imported.*pip install embreex"):
        core.render(large, shadows="raytraced")
    # The other techniques do not need Embree.
    other = core.render(large, shadows="shadow_map", shadow_options={"shadow_map_resolution": 256})
    assert other.shadow.shape == (1, 24, 32)


def test_options_are_validated_with_the_field_named():
    scene = _ground_box_scene(PointLight((1, 1, 3)), 16, 12)
    with pytest.raises(ValueError, match="raytrace_backend"):
        core.render(scene, shadows="raytraced", shadow_options={"raytrace_backend": "optix"})
    with pytest.raises(ValueError, match="ray_offset"):
        core.render(scene, shadows="raytraced", shadow_options={"ray_offset": -1})
