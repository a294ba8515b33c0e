"""Environment mapping (core.envmap, slide 98): the specular term lit by the environment.

Every expectation is an independent integral of the lighting model's own
term (core.lighting.terms) over the environment, by a midpoint quadrature on
a fine latitude-longitude grid, or a closed form.
"""

import numpy as np
import pytest
from scenes import camera, sphere

import core
from core import environment as lat_long
from core import envmap, lighting, shading
from core.render import Renderer

MODELS = ("phong", "blinn_phong", "cook_torrance")
MODES = ("flat", "gouraud", "phong")


def blob_map(h=128, w=256):
    """A sky gradient with two smooth bright blobs (a few texels wide) and a dim red one."""
    d = lat_long.texel_directions(h, w)
    img = np.empty((h, w, 3))
    img[...] = (0.15 + 0.25 * np.clip(d[2], 0, 1))[..., None] * np.array([0.8, 0.9, 1.2])
    for centre, width, value in (((0.3, -0.5, 0.81), 0.06, (30.0, 28.0, 25.0)),
                                 ((-0.6, 0.7, 0.39), 0.1, (6.0, 1.0, 0.5)),
                                 ((0.9, 0.3, -0.3), 0.15, (0.5, 2.0, 1.0))):
        c = np.asarray(centre) / np.linalg.norm(centre)
        ang = np.arccos(np.clip(np.tensordot(c, d, axes=1), -1, 1))
        img += np.exp(-0.5 * (ang / width) ** 2)[..., None] * np.asarray(value)
    return img


def quadrature(model, env, n, v, material, distribution="beckmann", rows=768):
    """(1 / pi) int t(n, l, v) L(l) dl by the midpoint rule on a rows x 2 rows grid, (3,) and its error estimate.

    The error estimate is the difference to the same rule on a grid of 2/3 the rows.
    """
    def once(h):
        d = lat_long.texel_directions(h, 2 * h).reshape(3, -1)
        edges = -np.cos(np.arange(h + 1) * np.pi / h)
        solid = np.repeat((edges[1:] - edges[:-1]) * np.pi / h, 2 * h)
        q = d.shape[1]
        params = lighting.SurfaceParams.from_material(material, q)
        _, spec = lighting.terms(model, np.repeat(n[:, None], q, 1), d, np.repeat(v[:, None], q, 1), params,
                                 distribution)
        return (spec * env.radiance(d) * solid).sum(axis=1) / np.pi
    fine = once(rows)
    return fine, np.abs(fine - once(rows * 2 // 3))


def view_pair(r, cos_view):
    """(n, v) with n.v = cos_view whose mirror direction is r."""
    a = np.arccos(cos_view)
    t = np.cross(r, [0.3, 0.1, 1.0])
    t /= np.linalg.norm(t)
    v = np.cos(2 * a) * r + np.sin(2 * a) * t
    n = v + r
    return n / np.linalg.norm(n), v


def specular_material(model, value, f0=(0.9, 0.6, 0.3)):
    if model == "cook_torrance":
        return core.Material(specular=(1, 1, 1), roughness=value, f0=f0)
    return core.Material(specular=(1, 1, 1), shininess=value)


def one(model, env, n, v, material, distribution="beckmann"):
    params = lighting.SurfaceParams.from_material(material, 1)
    return envmap.environment_specular(model, params, n[:, None], v[:, None], env, distribution)[:, 0]


def bright_directions():
    """Mirror directions to test: at the bright blob, the zenith, and one on the horizon side."""
    c = np.array((0.3, -0.5, 0.81))
    return [c / np.linalg.norm(c), np.array([0.0, 0.0, 1.0]), np.array([0.6, 0.0, 0.8])]


# --------------------------------------------------------------------------
# energy: white furnace and directional albedo
# --------------------------------------------------------------------------

@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("model", MODELS)
def test_white_furnace_lambert_gives_one(model, mode):
    """A uniform white world and an albedo-1 Lambert ball: radiance 1 everywhere on the ball (to 1e-3)."""
    mat = core.Material(ambient=(0.25, 0.25, 0.25), diffuse=(1, 1, 1), specular=(0, 0, 0))
    cam = camera((0, -5, 1), (0, 0, 0), 40, 30)
    for env in (core.Environment(color=1.0), core.Environment(image=np.ones((16, 32, 3)))):
        scene = core.Scene([sphere(1.0, (0, 0, 0))], [mat], [], cam, environment=env, ambient_source="environment")
        result = core.render(scene, lighting=model, shading=mode)
        on = result.triangle >= 0
        assert on.sum() > 100
        np.testing.assert_allclose(result.color[on], 1.0, atol=1e-3)


def test_phong_and_blinn_phong_albedo_in_closed_form():
    """Seen along the normal: Phong's int cos^s = 2 pi / (s + 1), Blinn-Phong's 8 pi (1 - 2^-(s/2+1)) / (s + 2)."""
    for s in (0.0, 1.0, 7.5, 32.0, 300.0, 5000.0):
        # to 1e-6: the quadrature stops where the lobe falls below 1e-6 of its peak
        np.testing.assert_allclose(envmap.directional_albedo("phong", s, [1.0])[0], 2 / (s + 1), rtol=1e-6)
        np.testing.assert_allclose(envmap.directional_albedo("blinn_phong", s, [1.0])[0],
                                   8 * (1 - 2 ** (-(s / 2 + 1))) / (s + 2), rtol=1e-6)
        # a Phong lobe narrow enough to stay above the horizon has the same energy at any view
        if s >= 300:
            np.testing.assert_allclose(envmap.directional_albedo("phong", s, [0.3, 0.7]), 2 / (s + 1), rtol=1e-6)


@pytest.mark.parametrize("model,value", [("phong", 3.0), ("blinn_phong", 40.0), ("cook_torrance", 0.35),
                                         ("cook_torrance", 0.08)])
def test_directional_albedo_against_a_sphere_quadrature(model, value):
    """The albedo tables' quadrature (in the lobe's own coordinates) equals a plain lat-long midpoint rule."""
    env = core.Environment(color=1.0)
    mat = specular_material(model, value)
    for cos_view in (1.0, 0.6, 0.25):
        n, v = view_pair(np.array([0.0, 0.0, 1.0]), cos_view)
        ref, err = quadrature(model, env, n, v, mat, rows=1024 if value > 0.05 and model != "cook_torrance" else 1536)
        f0 = mat.f0 if model == "cook_torrance" else None
        got = np.broadcast_to(envmap.directional_albedo(model, value, [cos_view], f0=f0).reshape(-1), ref.shape)
        np.testing.assert_allclose(got, ref, rtol=3 * err.max() / ref.min() + 1e-4)


@pytest.mark.parametrize("model,values", [("phong", (0.0, 2.5, 20.0, 150.0, 2000.0)),
                                          ("blinn_phong", (1.0, 12.0, 90.0, 700.0)),
                                          ("cook_torrance", (0.06, 0.15, 0.4, 0.9))])
def test_uniform_environment_gives_the_directional_albedo(model, values):
    """A uniform map (not a colour: the pre-filtered levels are computed) gives alpha_sp A(n.v) L exactly,
    for parameters between the ladder's levels (the tables blend two levels)."""
    env = core.Environment(image=np.broadcast_to([0.5, 1.0, 2.0], (32, 64, 3)).copy(), strength=1.5)
    radiance = 1.5 * np.array([0.5, 1.0, 2.0])
    for value in values:
        mat = specular_material(model, value)
        for cos_view in (1.0, 0.7, 0.3):
            n, v = view_pair(np.array([0.2, 0.3, 0.9]) / np.linalg.norm([0.2, 0.3, 0.9]), cos_view)
            f0 = mat.f0 if model == "cook_torrance" else None
            albedo = envmap.directional_albedo(model, value, [cos_view], f0=f0).reshape(-1, 1)[:, 0]
            np.testing.assert_allclose(one(model, env, n, v, mat), albedo * radiance, rtol=2e-3)


# --------------------------------------------------------------------------
# a non-uniform environment: against the full integral
# --------------------------------------------------------------------------

@pytest.mark.parametrize("model,value", [("phong", 3.0), ("phong", 20.0), ("blinn_phong", 8.0), ("blinn_phong", 300.0),
                                         ("cook_torrance", 0.08), ("cook_torrance", 0.2), ("cook_torrance", 0.5)])
def test_head_on_environment_specular_equals_the_integral(model, value):
    """Seen along the normal the split sum is exact: only the levels' grids and their blend differ (< 1.5 %)."""
    env = core.Environment(image=blob_map(), rotation_deg=25.0)
    mat = specular_material(model, value)
    for r in bright_directions():
        ref, err = quadrature(model, env, r, r, mat, rows=576)
        assert np.all(err < 2e-3 * ref)
        np.testing.assert_allclose(one(model, env, r, r, mat), ref, rtol=0.015)


@pytest.mark.parametrize("value", [100.0, 400.0])
def test_narrow_phong_lobe_at_any_view_equals_the_integral(value):
    """Phong's lobe is symmetric about r at every view: where the horizon does not cut it, exact (< 1.5 %)."""
    env = core.Environment(image=blob_map())
    mat = specular_material("phong", value)
    for r in bright_directions():
        for cos_view in (0.87, 0.5, 0.26):
            n, v = view_pair(r, cos_view)
            ref, err = quadrature("phong", env, n, v, mat, rows=384)
            np.testing.assert_allclose(one("phong", env, n, v, mat), ref, rtol=0.015)


@pytest.mark.parametrize("model,value", [("blinn_phong", 50.0), ("blinn_phong", 1500.0), ("cook_torrance", 0.08),
                                         ("cook_torrance", 0.2)])
def test_oblique_split_sum_error_is_bounded(model, value):
    """At 30 degrees the isotropic pre-filtered lobe stands for a lobe narrower across the plane of incidence
    (core.envmap.view_narrowing): the split sum's own error, measured at 11 % at most (docs/choices.md)."""
    env = core.Environment(image=blob_map())
    mat = specular_material(model, value)
    for r in bright_directions():
        n, v = view_pair(r, 0.87)
        ref, err = quadrature(model, env, n, v, mat, rows=384)
        np.testing.assert_allclose(one(model, env, n, v, mat), ref, rtol=0.11)


def test_specular_follows_the_rotation_and_strength():
    image = blob_map(64, 128)
    n = np.array([0.0, 0.0, 1.0])
    mat = specular_material("blinn_phong", 200.0)
    turned = core.Environment(image=image, rotation_deg=90.0, strength=2.0)
    plain = core.Environment(image=image)
    # the direction d reads the map at R_z(90) d
    r = np.array([0.6, 0.0, 0.8])
    q = np.array([0.0, 0.6, 0.8])
    np.testing.assert_allclose(one("blinn_phong", turned, r, r, mat), 2.0 * one("blinn_phong", plain, q, q, mat),
                               rtol=1e-5)
    del n


# --------------------------------------------------------------------------
# rendering: modes, the material switch, the ambient, the cache
# --------------------------------------------------------------------------

def ball(env, reflection="environment", ambient_source="environment", material=None, w=48, h=36, lights=()):
    mat = material or core.Material(ambient=(0.8, 0.6, 0.4), diffuse=(0.4, 0.4, 0.4), specular=(1.0, 0.8, 0.6),
                                    shininess=60.0, roughness=0.15, f0=(0.9, 0.6, 0.3), reflection=reflection)
    cam = camera((0, -5, 1), (0, 0, 0), w, h)
    return core.Scene([sphere(1.0, (0, 0, 0))], [mat], list(lights), cam, environment=env,
                      ambient_source=ambient_source if env is not None else "constant")


@pytest.mark.parametrize("reflection", ["environment", "none", "cube_map", "mirror"])
def test_no_environment_no_term(reflection):
    """Without an environment (or with reflection "none") nothing reaches core.envmap: the same image to the bit."""
    lights = [core.PointLight((2, -3, 3), intensity=20.0)]
    base = ball(None, "none", lights=lights)
    other = ball(None, reflection, lights=lights)
    before = envmap.cache_info()["misses"]
    for model in MODELS:
        for mode in MODES:
            a = core.render(base, lighting=model, shading=mode)
            b = core.render(other, lighting=model, shading=mode)
            np.testing.assert_array_equal(a.color, b.color)
    assert envmap.cache_info()["misses"] == before
    assert shading.reflecting_materials(other) is None


def test_environment_none_keeps_the_ambient_term():
    env = core.Environment(image=blob_map(32, 64))
    got = core.render(ball(env, "none"), shading="phong")
    on = got.triangle >= 0
    n = got.normal[on].T
    mat = ball(env, "none").materials[0]
    np.testing.assert_allclose(got.color[on].T, mat.ambient[:, None] * env.irradiance(n) / np.pi, rtol=1e-5,
                               atol=1e-6)


@pytest.mark.parametrize("model", MODELS)
def test_phong_shading_adds_diffuse_and_specular_of_the_environment(model):
    """Per sample: alpha_d E(n) / pi + environment_specular, the ambient term left out (no double counting)."""
    env = core.Environment(image=blob_map(64, 128))
    scene = ball(env)
    renderer = Renderer(scene)
    result = renderer.render(lighting=model, shading="phong")
    surface = renderer.surface()
    on = result.triangle >= 0
    assert on.sum() == len(surface.tri)
    mat = scene.materials[0]
    n = result.normal[on].T.astype(np.float64)
    v = surface.view_dir
    # the pixel order of the camera pass's samples: row-major over covered pixels
    params = lighting.SurfaceParams.from_material(mat, n.shape[1])
    expected = (mat.diffuse[:, None] * env.irradiance(n) / np.pi
                + envmap.environment_specular(model, params, n, v, env))
    np.testing.assert_allclose(result.color[on].T, expected, rtol=2e-4, atol=2e-5)


def test_constant_ambient_keeps_alpha_a_and_adds_the_specular():
    env = core.Environment(image=blob_map(64, 128))
    scene = ball(env, ambient_source="constant")
    scene.ambient = np.array([0.2, 0.2, 0.2])
    renderer = Renderer(scene)
    result = renderer.render(lighting="blinn_phong", shading="phong")
    on = result.triangle >= 0
    n = result.normal[on].T.astype(np.float64)
    mat = scene.materials[0]
    params = lighting.SurfaceParams.from_material(mat, n.shape[1])
    expected = 0.2 * mat.ambient[:, None] + envmap.environment_specular("blinn_phong", params, n,
                                                                         renderer.surface().view_dir, env)
    np.testing.assert_allclose(result.color[on].T, expected, rtol=2e-4, atol=2e-5)


@pytest.mark.parametrize("model", MODELS)
def test_gouraud_evaluates_the_environment_per_vertex(model):
    """Gouraud: the environment term at each corner (its vertex normal and view), interpolated."""
    env = core.Environment(image=blob_map(64, 128))
    scene = ball(env, material=core.Material(ambient=(0, 0, 0), diffuse=(0, 0, 0), specular=(1, 1, 1),
                                             shininess=200.0, roughness=0.08, f0=(1, 1, 1)),
                 ambient_source="constant")
    renderer = Renderer(scene)
    geometry, surface = renderer.geometry("area"), renderer.surface()
    got = shading.shade("gouraud", model, scene, geometry, surface, surface.bary, np.ones((0, len(surface.tri))))
    tri = surface.tri
    sign = np.where(surface.back, -1.0, 1.0)
    expected = np.zeros((3, len(tri)))
    params = lighting.SurfaceParams.from_material(scene.materials[0], len(tri))
    for c in range(3):                                    # the three corners of every sample's triangle
        p = geometry.positions[geometry.triangles[tri, c]]
        n = (geometry.corner_normal[tri, c] * sign[:, None]).T
        v = (scene.camera.eye - p).T
        v = v / np.linalg.norm(v, axis=0)
        expected += surface.bary[c] * envmap.environment_specular(model, params, n, v, env)
    np.testing.assert_allclose(got, expected, rtol=1e-4, atol=1e-5)
    per_pixel = shading.shade("phong", model, scene, geometry, surface, surface.bary, np.ones((0, len(tri))))
    assert np.abs(per_pixel - got).max() > 0.05 * per_pixel.max()       # the highlights differ: per vertex


def test_flat_evaluates_the_environment_per_polygon():
    env = core.Environment(image=blob_map(64, 128))
    scene = ball(env, ambient_source="constant")
    renderer = Renderer(scene)
    geometry, surface = renderer.geometry("area"), renderer.surface()
    got = shading.shade("flat", "phong", scene, geometry, surface, surface.bary, np.ones((0, len(surface.tri))))
    faces, unit, points, normals = shading.flat_frames(geometry, surface)
    v = (scene.camera.eye - points).T
    v = v / np.linalg.norm(v, axis=0)
    params = lighting.SurfaceParams.from_material(scene.materials[0], len(faces))
    per_face = envmap.environment_specular("phong", params, normals.T, v, env)
    np.testing.assert_allclose(got, per_face[:, unit], rtol=1e-5, atol=1e-6)


def test_prefiltered_levels_are_cached_across_renders_and_objects():
    image = blob_map(64, 128) * 1.25            # content no other test has
    scene = ball(core.Environment(image=image))
    envmap_misses = envmap.cache_info()["misses"]
    first = core.render(scene, lighting="cook_torrance")
    computed = envmap.cache_info()["misses"] - envmap_misses
    assert computed >= 2                          # the averaged map and the levels of m = 0.15
    hits = envmap.cache_info()["hits"]
    again = core.render(scene, lighting="cook_torrance")
    same_content = core.render(ball(core.Environment(image=image.copy())), lighting="cook_torrance")
    assert envmap.cache_info()["misses"] - envmap_misses == computed     # no level computed again
    assert envmap.cache_info()["hits"] > hits
    np.testing.assert_array_equal(first.color, again.color)
    np.testing.assert_array_equal(first.color, same_content.color)
    assert envmap.cache_info()["bytes"] <= envmap.CACHE_BYTES


def test_cache_stays_within_its_bound(monkeypatch):
    monkeypatch.setattr(envmap, "CACHE_BYTES", 200_000)
    envmap.clear_cache()
    env = core.Environment(image=blob_map(64, 128))
    for s in (10.0, 40.0, 160.0, 640.0):
        params = lighting.SurfaceParams.from_material(core.Material(shininess=s), 1)
        envmap.environment_specular("phong", params, np.array([[0.0], [0], [1]]), np.array([[0.0], [0], [1]]), env)
    info = envmap.cache_info()
    assert info["bytes"] <= 200_000 or info["entries"] == 1
    envmap.clear_cache()


def test_hook_takes_any_radiance_source():
    """A source with radiance(directions) only (a cube map, traced mirrors) is used unfiltered, A(n.v) still applied."""
    class Sky:
        def radiance(self, directions):
            return np.stack([np.clip(directions[2], 0, 1), np.ones(directions.shape[1]), np.zeros(directions.shape[1])])
    rng = np.random.default_rng(4)
    n = rng.normal(size=(3, 50))
    n /= np.linalg.norm(n, axis=0)
    v = n + 0.5 * rng.normal(size=(3, 50))
    v /= np.linalg.norm(v, axis=0)
    params = lighting.SurfaceParams.from_material(core.Material(specular=(2, 2, 2), shininess=50.0), 50)
    got = envmap.environment_specular("blinn_phong", params, n, v, Sky())
    n_v = (n * v).sum(0)
    r = 2 * n_v * n - v
    albedo = np.array([envmap.directional_albedo("blinn_phong", 50.0, [c])[0] for c in n_v])
    expected = 2 * albedo * Sky().radiance(r)
    # the albedo table's interpolation in theta_v (65 nodes) is the difference
    np.testing.assert_allclose(got, expected, rtol=3e-3, atol=1e-6)
    np.testing.assert_allclose(envmap.environment_specular("blinn_phong", params, n, v, Sky().radiance(r)), got,
                               rtol=1e-6)


def test_material_reflection_is_validated_and_saved(tmp_path):
    with pytest.raises(core.SceneError, match="reflection"):
        core.Material(reflection="cube")
    env = core.Environment(color=0.5)
    scene = ball(env, reflection="mirror")
    core.save_scene(scene, tmp_path / "s.npz")
    assert core.load_scene(tmp_path / "s.npz").materials[0].reflection == "mirror"
    core.save_scene(ball(env), tmp_path / "d.npz")
    assert core.load_scene(tmp_path / "d.npz").materials[0].reflection == "environment"


def test_a_comparison_grid_prefilters_each_level_once():
    """The nine cells of a lighting x shading grid share the levels (three shading modes, one model each)."""
    image = blob_map(64, 128) * 0.75            # content no other test has
    scene = ball(core.Environment(image=image))
    before = envmap.cache_info()["misses"]
    core.compare(scene)
    grid = envmap.cache_info()["misses"] - before
    # the averaged map once, then at most the levels each model's lookups span (its parameter's two levels,
    # more where view_narrowing moves a half-vector lobe up the ladder)
    assert 1 + 2 * 3 <= grid
    for model in MODELS:
        for mode in MODES:
            core.render(scene, lighting=model, shading=mode)
    assert envmap.cache_info()["misses"] - before == grid


def test_float32_irradiance_is_the_environments():
    env = core.Environment(image=blob_map(64, 128), rotation_deg=33.0, strength=1.7)
    rng = np.random.default_rng(0)
    n = rng.normal(size=(3, 1000))
    n /= np.linalg.norm(n, axis=0)
    got = envmap.irradiance(env, n.astype(np.float32))
    assert got.dtype == np.float32
    np.testing.assert_allclose(got, env.irradiance(n), rtol=1e-5, atol=1e-6 * env.irradiance(n).max())
    uniform = core.Environment(color=(0.2, 0.4, 0.6), strength=2.0)
    np.testing.assert_allclose(envmap.irradiance(uniform, n.astype(np.float32)), uniform.irradiance(n), rtol=1e-6)


def test_lookups_do_not_depend_on_what_was_looked_up_before():
    """The levels of a map share one buffer and one table of where each level lies: whatever earlier
    lookups computed and in whichever dtype, a lookup reads its own levels (a table filled by an earlier
    lookup of other levels once read zeros there)."""
    env = core.Environment(image=blob_map(64, 128) * 1.75)      # content no other test has
    rng = np.random.default_rng(11)
    d = rng.normal(size=(3, 400))
    d /= np.linalg.norm(d, axis=0)
    wide, low, high = rng.uniform(10, 31, 400), rng.uniform(10, 12, 400), rng.uniform(29, 31, 400)
    envmap.clear_cache()
    fresh_low = envmap.prefiltered_radiance(env, "phong", low, d)
    envmap.clear_cache()
    fresh_high = envmap.prefiltered_radiance(env, "phong", high, d)
    envmap.clear_cache()
    envmap.prefiltered_radiance(env, "phong", wide, d.astype(np.float32))    # every level, float32 tables
    np.testing.assert_array_equal(envmap.prefiltered_radiance(env, "phong", high, d), fresh_high)
    np.testing.assert_array_equal(envmap.prefiltered_radiance(env, "phong", low, d), fresh_low)
    envmap.clear_cache()
