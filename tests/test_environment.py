"""core.Environment: the lat-long mapping, the background, the SH ambient, validation, the file.

Analytic expectations: Blender's mapping at the axes; a uniform environment
gives exactly the lecture's C_A = L; a radiance linear in the direction,
a + b.d, has the irradiance pi a + (2 pi / 3) b.n in closed form (bands 0
and 1 only, which nine coefficients hold exactly); a general map against a
brute-force integral of L max(n.w, 0) over its texels, within
Ramamoorthi and Hanrahan's truncation error.
"""

import numpy as np
import pytest
from scenes import camera, sphere

import core
from core import environment as lat_long
from core.visibility import camera_ray_directions


def linear_map(h, w, a, b):
    """An (H, W, 3) map of L(d) = a + b.d, the same in the three channels, at the texel centres."""
    d = lat_long.texel_directions(h, w)
    value = a + np.einsum("i,ihw->hw", np.asarray(b, float), d)
    return np.repeat(value[..., None], 3, axis=2)


def band_map(h=64, w=128):
    """A bright band a little above the horizon, a sky, a dark ground: an HDR-like map."""
    d = lat_long.texel_directions(h, w)
    z = d[2]
    sky = np.where(z > 0, 0.4 + 0.6 * z, 0.05)
    band = 4.0 * np.exp(-((z - 0.25) / 0.15) ** 2) * (d[0] > 0)       # a warm band on the +X side
    return np.stack([sky + band, sky + 0.5 * band, sky * 1.2 + 0.1 * band], axis=2)


def brute_irradiance(image, normals):
    """E(n) = sum over texels of L max(n.w, 0) dw, dw the texel's exact solid angle; (3, N)."""
    h, w = image.shape[:2]
    d = lat_long.texel_directions(h, w).reshape(3, -1)
    edges = np.cos(np.arange(h + 1) * np.pi / h)
    dw = np.repeat((edges[:-1] - edges[1:]) * (2 * np.pi / w), w)
    cos = np.maximum(np.asarray(normals, float).T @ d, 0.0)         # (N, H W)
    return (cos * dw) @ image.reshape(-1, 3)                          # (N, 3)


# --------------------------------------------------------------------------
# the mapping
# --------------------------------------------------------------------------

def test_mapping_is_blenders_at_the_axes():
    dirs = np.array([[1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float).T
    u, v = lat_long.direction_to_equirectangular(dirs)
    np.testing.assert_allclose(u[:3], [0.5, 0.25, 0.75])
    np.testing.assert_allclose(v, [0.5, 0.5, 0.5, 1.0, 0.0])


def test_texel_directions_map_to_texel_centres():
    h, w = 6, 12
    u, v = lat_long.direction_to_equirectangular(lat_long.texel_directions(h, w).reshape(3, -1))
    np.testing.assert_allclose(u.reshape(h, w) * w - 0.5, np.broadcast_to(np.arange(w), (h, w)), atol=1e-9)
    np.testing.assert_allclose((1 - v.reshape(h, w)) * h - 0.5, np.broadcast_to(np.arange(h)[:, None], (h, w)),
                               atol=1e-9)


def test_bilinear_hits_texels_wraps_the_seam_and_clamps_the_poles():
    rng = np.random.default_rng(3)
    image = rng.random((5, 8, 3))
    d = lat_long.texel_directions(5, 8).reshape(3, -1)
    u, v = lat_long.direction_to_equirectangular(d)
    np.testing.assert_allclose(lat_long.bilinear(image, u, v).T, image.reshape(-1, 3), atol=1e-12)
    # on the seam (u = 0): halfway between the last and the first column
    row = 2
    got = lat_long.bilinear(image, np.array([0.0]), np.array([1 - (row + 0.5) / 5]))[:, 0]
    np.testing.assert_allclose(got, 0.5 * (image[row, 0] + image[row, -1]))
    # at the zenith the first row alone, interpolated in u
    got = lat_long.bilinear(image, np.array([(3 + 0.5) / 8]), np.array([1.0]))[:, 0]
    np.testing.assert_allclose(got, image[0, 3])


def test_rotation_turns_the_lookup_like_blenders_mapping_node():
    image = band_map(16, 32)
    turned = core.Environment(image=image, rotation_deg=90.0)
    plain = core.Environment(image=image)
    d = np.array([[0.6, 0.0, 0.8]]).T
    # the turned environment reads at R_z(90) d = (0, 0.6, 0.8)
    np.testing.assert_allclose(turned.radiance(d), plain.radiance(np.array([[0.0, 0.6, 0.8]]).T), atol=1e-12)


# --------------------------------------------------------------------------
# spherical harmonics
# --------------------------------------------------------------------------

def test_uniform_map_projects_onto_the_constant_alone():
    sh = lat_long.sh_project(np.full((32, 64, 3), 0.7))
    np.testing.assert_allclose(sh[0], 0.7 * np.sqrt(4 * np.pi), rtol=1e-13)
    np.testing.assert_allclose(sh[1:], 0.0, atol=1e-13)


def test_linear_environment_irradiance_in_closed_form():
    a, b = 1.0, np.array([0.3, -0.2, 0.5])
    env = core.Environment(image=linear_map(256, 512, a, b))
    rng = np.random.default_rng(1)
    n = rng.normal(size=(3, 20))
    n /= np.linalg.norm(n, axis=0)
    expected = np.pi * a + 2 * np.pi / 3 * (b @ n)
    # the map is piecewise constant over texels: exact up to its O(1/H^2) sampling of the linear function
    np.testing.assert_allclose(env.irradiance(n), np.broadcast_to(expected, (3, 20)), rtol=2e-4)


def test_sh_irradiance_against_a_brute_force_integral():
    image = band_map(64, 128)
    env = core.Environment(image=image)
    n = np.array([[0, 0, 1], [0, 0, -1], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0.6, 0.0, 0.8]], float).T
    n /= np.linalg.norm(n, axis=0)
    exact = brute_irradiance(image, n).T
    sh = env.irradiance(n)
    # relative to the mean irradiance over all normals, pi x the mean radiance (their measure)
    err = np.abs(sh - exact) / (np.pi * env.mean_radiance)[:, None]
    print("SH vs brute-force irradiance, error per normal / mean E:", err.max(axis=0).round(4))
    # Ramamoorthi and Hanrahan: a few per cent on average for any lighting.  Measured here:
    # 0.6-0.8 % for the axes, 3.5 % for the normal that faces the band's sharp +X half (its step).
    assert err.max() < 0.04, err.max(axis=0)
    assert err.mean() < 0.015, err.mean()
    assert err.max() > 1e-4        # the truncation is real for this map: the test sees the SH, not the integral


def test_constant_and_uniform_map_environments_agree():
    const = core.Environment(color=(0.2, 0.4, 0.6), strength=2.0)
    mapped = core.Environment(image=np.broadcast_to([0.2, 0.4, 0.6], (8, 16, 3)), strength=2.0)
    n = np.array([[0, 0, 1], [1, 0, 0], [0, -0.6, 0.8]], float).T
    np.testing.assert_allclose(const.irradiance(n), np.pi * np.array([[0.4, 0.8, 1.2]]).T.repeat(3, 1), rtol=1e-15)
    np.testing.assert_allclose(mapped.irradiance(n), const.irradiance(n), rtol=1e-13)
    np.testing.assert_allclose(mapped.mean_radiance, [0.4, 0.8, 1.2], rtol=1e-13)
    assert mapped.sh_coefficients() is mapped.sh_coefficients()          # projected once


# --------------------------------------------------------------------------
# rendering
# --------------------------------------------------------------------------

def ball_scene(environment, ambient_source="constant", ambient=(0.0, 0.0, 0.0), lights=(), w=48, h=36,
               projection="perspective", reflection="none"):
    # reflection="none": these tests look at the background and the ambient term alone
    # (environment mapping, tests/test_environment_mapping.py, adds the specular term).
    mat = core.Material(ambient=(0.8, 0.6, 0.4), diffuse=(0.5, 0.5, 0.5), specular=(0.2, 0.2, 0.2),
                        reflection=reflection)
    cam = camera((0, -5, 1), (0, 0, 0), w, h, projection=projection, ortho_height=3.0)
    return core.Scene([sphere(1.0, (0, 0, 0))], [mat], list(lights), cam, ambient=ambient,
                      environment=environment, ambient_source=ambient_source)


def test_no_environment_leaves_the_background_black_and_transparent():
    lights = [core.PointLight((2, -3, 3), intensity=20.0)]
    a = core.render(ball_scene(None, ambient=(0.1, 0.1, 0.1), lights=lights), supersampling=2)
    assert (a.alpha < 1).any() and (a.color[a.alpha == 0] == 0).all()


@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
def test_background_shows_the_environment_with_alpha_one(projection):
    image = band_map(32, 64)
    env = core.Environment(image=image, strength=1.5, rotation_deg=30.0)
    scene = ball_scene(env, projection=projection)
    result = core.render(scene)
    bare = core.render(ball_scene(None, projection=projection))
    np.testing.assert_array_equal(result.alpha, 1.0)
    empty = bare.alpha == 0
    assert empty.sum() > 100
    cam = scene.camera
    index = np.flatnonzero(empty.reshape(-1))
    expected = env.radiance(camera_ray_directions(cam, index)).T
    np.testing.assert_allclose(result.color.reshape(-1, 3)[index], expected, rtol=1e-6, atol=1e-7)
    # the surface is untouched by the background
    np.testing.assert_array_equal(result.color[~empty], bare.color[~empty])


def test_an_environment_hidden_from_the_camera_only_lights():
    L = (0.3, 0.2, 0.1)
    hidden = core.render(ball_scene(core.Environment(image=np.broadcast_to(L, (8, 16, 3)), visible_to_camera=False),
                                    "environment"))
    const = core.render(ball_scene(None, ambient=L))
    np.testing.assert_array_equal(hidden.alpha, const.alpha)
    np.testing.assert_array_equal(hidden.color[const.alpha == 0], 0.0)
    np.testing.assert_allclose(hidden.color, const.color, rtol=2e-6, atol=1e-7)


def test_background_is_box_filtered_with_supersampling():
    env = core.Environment(image=band_map(32, 64))
    scene = ball_scene(env, w=24, h=18)
    fine = core.render(ball_scene(env, w=72, h=54))
    coarse = core.render(scene, supersampling=3)
    np.testing.assert_allclose(coarse.color, fine.color.reshape(18, 3, 24, 3, 3).mean(axis=(1, 3)), atol=1e-6)
    np.testing.assert_array_equal(coarse.alpha, 1.0)


def test_mirrored_camera_shows_the_mirrored_background():
    env = core.Environment(image=band_map(32, 64))
    scene = ball_scene(env)
    m = np.array(scene.camera.placement)
    m[:3, 0] *= -1
    mirrored = core.Scene(scene.meshes, scene.materials, [], core.Camera(m, fov_deg=45, width=48, height=36,
                                                                          near=0.1, far=100),
                          environment=env)
    np.testing.assert_allclose(core.render(mirrored).color, core.render(scene).color[:, ::-1], atol=1e-6)


@pytest.mark.parametrize("shading", ["flat", "gouraud", "phong"])
@pytest.mark.parametrize("lighting", ["phong", "cook_torrance"])
def test_uniform_environment_ambient_is_the_lectures_constant(shading, lighting):
    lights = [core.PointLight((2, -3, 3), intensity=20.0)]
    L = (0.3, 0.2, 0.1)
    const = core.render(ball_scene(None, ambient=L, lights=lights), lighting=lighting, shading=shading)
    for env in (core.Environment(color=L), core.Environment(image=np.broadcast_to(L, (16, 32, 3)))):
        got = core.render(ball_scene(env, "environment", lights=lights), lighting=lighting, shading=shading)
        on = const.alpha > 0
        np.testing.assert_allclose(got.color[on], const.color[on], rtol=2e-6, atol=1e-7)


@pytest.mark.parametrize("shading", ["flat", "gouraud", "phong"])
def test_environment_ambient_follows_the_normal(shading):
    """A sky above and a dark ground below: the top of a ball is lit by E(up) / pi, the bottom by E(down) / pi."""
    image = band_map(64, 128)
    env = core.Environment(image=image)
    mat = core.Material(ambient=(1, 1, 1), diffuse=(0, 0, 0), specular=(0, 0, 0), reflection="none")
    cam = camera((0, -6, 0), (0, 0, 0), 64, 64)
    scene = core.Scene([sphere(1.0, (0, 0, 0), segments=48, rings=24)], [mat], [], cam, environment=env,
                       ambient_source="environment")
    result = core.render(scene, shading=shading)
    n = result.normal.reshape(-1, 3).T
    on = result.triangle.reshape(-1) >= 0
    expected = env.irradiance(n[:, on]) / np.pi
    got = result.color.reshape(-1, 3)[on].T
    if shading == "phong":
        np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-6)
    else:                                  # per face or per vertex: close to the per-sample value
        assert np.abs(got - expected).mean() < 0.02 * expected.mean()
    top = result.color[12, 32].mean()
    bottom = result.color[52, 32].mean()
    assert top > 3 * bottom


# --------------------------------------------------------------------------
# validation and the scene file
# --------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, field", [
    (dict(), "give exactly one"),
    (dict(color=(1, 1, 1), image=np.ones((2, 4, 3))), "give exactly one"),
    (dict(color=(1, -1, 1)), "Environment 'world'.color"),
    (dict(color=(1, np.nan, 1)), "Environment 'world'.color"),
    (dict(color="white"), "Environment 'world'.color"),
    (dict(image=np.ones((4, 8))), "Environment 'world'.image"),
    (dict(image=np.ones((4, 8, 4))), "Environment 'world'.image"),
    (dict(image=np.zeros((0, 8, 3))), "Environment 'world'.image"),
    (dict(image=np.full((2, 4, 3), -0.5)), "Environment 'world'.image"),
    (dict(image=np.full((2, 4, 3), np.inf)), "Environment 'world'.image"),
    (dict(image=[[["a", "b", "c"]]]), "Environment 'world'.image"),
    (dict(image="/nonexistent/sky.exr"), "Environment 'world'.image"),
    (dict(color=(1, 1, 1), strength=-1), "Environment 'world'.strength"),
    (dict(color=(1, 1, 1), strength=np.nan), "Environment 'world'.strength"),
    (dict(color=(1, 1, 1), strength=True), "Environment 'world'.strength"),
    (dict(color=(1e29, 1, 1), strength=100), "Environment 'world'.strength"),
    (dict(color=(1, 1, 1), rotation_deg=np.inf), "Environment 'world'.rotation_deg"),
    (dict(color=(1, 1, 1), rotation_deg="90"), "Environment 'world'.rotation_deg"),
    (dict(color=(1, 1, 1), name=3), "Environment.name"),
    (dict(color=(1, 1, 1), visible_to_camera=1), "Environment 'world'.visible_to_camera"),
])
def test_environment_validation_names_the_field(kwargs, field):
    with pytest.raises(core.SceneError, match=field.replace("(", r"\(").replace(".", r"\.")):
        core.Environment(**kwargs)


def test_scene_validates_environment_and_ambient_source():
    with pytest.raises(core.SceneError, match="Scene.environment"):
        ball_scene((1, 1, 1))
    with pytest.raises(core.SceneError, match="Scene.ambient_source"):
        ball_scene(None, ambient_source="environment")
    with pytest.raises(core.SceneError, match="Scene.ambient_source"):
        ball_scene(core.Environment(color=1.0), ambient_source="world")


@pytest.mark.parametrize("ext", [".png", ".exr"])
def test_environment_image_from_a_file(tmp_path, ext):
    image = band_map(8, 16).astype(np.float32)
    path = tmp_path / f"sky{ext}"
    if ext == ".exr" and not core.image.has_oiio():
        pytest.skip("EXR needs OpenImageIO")
    if ext == ".png":
        image = np.clip(image, 0.0, 1.0)          # 8-bit sRGB: what a PNG holds
    core.image.write_image(str(path), image)
    env = core.Environment(image=path, strength=2.0)
    tolerance = dict(rtol=1e-6) if ext == ".exr" else dict(rtol=0.02, atol=2e-3)
    np.testing.assert_allclose(env.image, image, **tolerance)
    assert env.path == str(path)


@pytest.mark.parametrize("env", [None, "color", "image"])
def test_scene_file_round_trip(tmp_path, env):
    environment = {None: None, "color": core.Environment(color=(0.1, 0.2, 0.3), strength=2.0, name="sky"),
                   "image": core.Environment(image=band_map(8, 16), strength=0.5, rotation_deg=-45.0,
                                             visible_to_camera=False)}[env]
    source = "constant" if env is None else "environment"
    scene = ball_scene(environment, source, ambient=(0.05, 0.05, 0.05))
    loaded = core.load_scene(core.save_scene(scene, tmp_path / "s.npz"))
    assert loaded.ambient_source == source
    if env is None:
        assert loaded.environment is None
    else:
        e, f = loaded.environment, environment
        assert (e.name, e.strength, e.rotation_deg, e.visible_to_camera) == \
            (f.name, f.strength, f.rotation_deg, f.visible_to_camera)
        np.testing.assert_array_equal(e.color if env == "color" else e.image, f.color if env == "color" else f.image)
    np.testing.assert_array_equal(core.render(loaded).color, core.render(scene).color)


def _rewrite_header(path, out, change):
    """A copy of the scene file ``path`` at ``out`` with its JSON header passed through ``change``."""
    import json

    with np.load(path) as z:
        members = {k: z[k] for k in z.files}
    header = json.loads(members["header"].tobytes().decode("utf-8"))
    change(header, members)
    members["header"] = np.frombuffer(json.dumps(header).encode("utf-8"), dtype=np.uint8)
    np.savez(out, **members)
    return out


@pytest.mark.parametrize("change, words", [
    (lambda h, m: h["environment"].update(image=False), "environment.image is false"),
    (lambda h, m: h["environment"].update(image="yes"), "environment.image must be true or false"),
    (lambda h, m: h["environment"].update(color=[1, 1, 1]), "both a color and an image"),
    (lambda h, m: h.update(environment=None), "environment is null"),
    (lambda h, m: m.pop("environment.image"), "missing array 'environment.image'"),
    (lambda h, m: h["environment"].update(sky=1), "unknown key"),
    (lambda h, m: h["environment"].pop("strength"), "lacks key"),
    (lambda h, m: h["environment"].update(strength=-2), "strength"),
    (lambda h, m: h.update(ambient_source="world"), "ambient_source"),
    (lambda h, m: m.update({"environment.image": np.full((4, 8, 3), np.nan)}), "Environment 'world'.image"),
])
def test_damaged_environment_in_a_scene_file_is_refused(tmp_path, change, words):
    scene = ball_scene(core.Environment(image=band_map(8, 16)), "environment")
    good = core.save_scene(scene, tmp_path / "good.npz")
    bad = _rewrite_header(good, tmp_path / "bad.npz", change)
    with pytest.raises(core.SceneFileError, match=words.replace("(", r"\(")):
        core.load_scene(bad)


def test_the_float32_polynomial_atan2_is_within_3e_7_of_the_exact_angle():
    rng = np.random.default_rng(11)
    d = rng.normal(size=(2, 20000)) * rng.choice([1e-3, 1.0, 1e3], size=(1, 20000))
    edges = np.array([[0.0, -0.0, 0.0, -0.0, 1.0, -1.0, 1.0, -1.0, 1e-30, 3.0],
                      [0.0, 0.0, -0.0, -0.0, 0.0, -0.0, 1.0, 1.0, -1.0, -3.0]])     # x; y: axes, signed zeros
    x, y = (np.concatenate([d, edges], axis=1)).astype(np.float32)
    got = lat_long.atan2_f32(y, x)
    want = np.arctan2(y.astype(np.float64), x.astype(np.float64))
    assert got.dtype == np.float32
    np.testing.assert_allclose(got, want, rtol=0, atol=3e-7)
    np.testing.assert_array_equal(np.signbit(got[-10:]), np.signbit(want[-10:]))     # -pi behind at y = -0
    u, v = lat_long.direction_to_equirectangular_f32(np.stack([x, y, np.zeros_like(x)]))
    u0, _ = lat_long.direction_to_equirectangular(np.stack([x, y, np.zeros_like(x)]).astype(np.float64))
    np.testing.assert_allclose(u, u0, rtol=0, atol=1e-7)
