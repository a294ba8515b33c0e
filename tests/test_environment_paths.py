"""The environment's fast paths give what the plain paths give, to the bit.

- core.environment.bilinear (one gather per corner, sums per channel in
  place) against a slow per-point reference of the same formula;
- materials whose environment specular term is 0 (core.shading's
  _no_specular_light) are left out of the lookups, and the image is the
  one the lookups would have made;
- the background's blocks of camera rays on any number of threads, and its float32 lookup
  (core.envmap.background) within a few units in the last place of the float64 one.
"""

import numpy as np
import pytest
from scenes import camera

import core
from core import environment as lat_long
from core import envmap, shading


def slow_bilinear(image, u, v):
    """The bilinear lookup point by point (the module docstring's wrap and clamp), float64."""
    h, w = image.shape[:2]
    out = np.empty((image.shape[2], len(u)))
    for i in range(len(u)):                 # the slow reference: a loop over points
        x, y = u[i] * w - 0.5, (1.0 - v[i]) * h - 0.5
        x0, y0 = np.floor(x), np.floor(y)
        fx, fy = x - x0, y - y0
        c0 = int(x0) % w
        c1 = (c0 + 1) % w
        r0, r1 = min(max(int(y0), 0), h - 1), min(max(int(y0) + 1, 0), h - 1)
        out[:, i] = image[r0, c0] * ((1.0 - fx) * (1.0 - fy))
        out[:, i] += image[r0, c1] * (fx * (1.0 - fy))
        out[:, i] += image[r1, c0] * ((1.0 - fx) * fy)
        out[:, i] += image[r1, c1] * (fx * fy)
    return out


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_bilinear_equals_the_point_by_point_formula_to_the_bit(dtype):
    rng = np.random.default_rng(4)
    image = rng.uniform(0.0, 5.0, (7, 12, 3)).astype(dtype)
    u = np.concatenate([rng.random(300), [0.0, 1.0, 0.5 / 12, 1 - 1e-12, 0.999]])    # the seam and texel centres
    v = np.concatenate([rng.random(300), [0.0, 1.0, 1.0, 0.0, 0.5]])                  # the poles
    got = lat_long.bilinear(image, u, v)
    want = slow_bilinear(image.astype(np.float64), u, v)
    assert got.shape == (3, len(u)) and got.dtype == np.float64
    np.testing.assert_array_equal(got, want)


def sky(h=32, w=64):
    d = lat_long.texel_directions(h, w)
    return np.stack([0.2 + d[2].clip(0) * 2.0, 0.3 + 0.5 * np.abs(d[0]), 0.1 + 0.3 * (d[1] > 0)], axis=-1)


def scene_of(specular, model_field=None):
    mats = [core.Material("lit", diffuse=(0.5, 0.4, 0.3), specular=(0.5, 0.5, 0.5), shininess=40),
            core.Material("dull", diffuse=(0.2, 0.5, 0.3), specular=specular, shininess=20, **(model_field or {}))]
    v, t = core.primitives.uv_sphere(0.8, 24, 12)
    a = core.Mesh(v, t, transform=core.primitives.translate_scale((-0.9, 0.0, 0.0)), material_ids=0, name="a")
    b = core.Mesh(v, t, transform=core.primitives.translate_scale((0.9, 0.0, 0.0)), material_ids=1, name="b")
    return core.Scene([a, b], mats, [core.PointLight((2, -3, 3), intensity=20)],
                      camera((0.0, -4.0, 1.0), (0.0, 0.0, 0.0), 64, 40),
                      environment=core.Environment(image=sky()), ambient_source="environment")


@pytest.mark.parametrize("model", ["phong", "blinn_phong", "cook_torrance"])
@pytest.mark.parametrize("mode", ["phong", "gouraud"])
def test_materials_without_an_environment_specular_term_skip_the_lookups(monkeypatch, model, mode):
    scene = scene_of((0.0, 0.0, 0.0))
    looked_up = []
    real = envmap.environment_specular

    def counting(model_, params, normals, *args, **kwargs):
        looked_up.append(normals.shape[1])
        return real(model_, params, normals, *args, **kwargs)

    monkeypatch.setattr(envmap, "environment_specular", counting)
    fast = core.render(scene, lighting=model, shading=mode)
    skipped = sum(looked_up)
    looked_up.clear()
    monkeypatch.setattr(shading, "_no_specular_light", lambda model_, material: False)
    full = core.render(scene, lighting=model, shading=mode)
    assert sum(looked_up) > skipped > 0          # the dull ball's points are no longer looked up
    np.testing.assert_array_equal(fast.color, full.color)


@pytest.mark.parametrize("fields, skips", [
    ({}, True),
    ({"specular_grazing": (0.0, 0.0, 0.0), "f0": (0.0, 0.0, 0.0)}, True),
    ({"specular_grazing": (0.5, 0.5, 0.5)}, False),          # Fresnel on environment light: not 0
    ({"specular_ct": (0.2, 0.2, 0.2)}, False),               # Cook-Torrance's own weight
])
def test_which_materials_have_no_environment_specular_term(fields, skips):
    mat = scene_of((0.0, 0.0, 0.0), fields).materials[1]
    models = ["cook_torrance"] if "specular_ct" in fields else ["phong", "blinn_phong"]
    for model in models:
        assert shading._no_specular_light(model, mat) == skips
    assert not shading._no_specular_light("phong", scene_of((0.0, 0.0, 0.1)).materials[1])


def test_the_background_is_the_same_on_any_number_of_threads(monkeypatch):
    monkeypatch.setattr(shading, "SAMPLES_PER_CHUNK", 256)      # several blocks of background rays
    scene = scene_of((0.5, 0.5, 0.5))
    one = core.render(scene, threads=1)
    two = core.render(scene, threads=2)
    assert (one.triangle < 0).sum() > 4 * 256
    np.testing.assert_array_equal(one.color, two.color)
    d = core.visibility.camera_ray_directions(one_pass_surface(scene), np.flatnonzero(one.triangle.reshape(-1) < 0))
    shown = one.color.reshape(-1, 3)[one.triangle.reshape(-1) < 0]
    np.testing.assert_array_equal(shown, envmap.background(scene.environment, d).T)
    np.testing.assert_allclose(shown, scene.environment.radiance(d).T, rtol=1e-6, atol=0)


@pytest.mark.parametrize("rotation", [0.0, 71.0])
def test_the_float32_background_is_the_float64_lookup_to_a_few_ulp(rotation):
    rng = np.random.default_rng(8)
    env = core.Environment(image=sky(9, 14) * rng.uniform(0.5, 2.0, (9, 14, 3)), strength=1.7, rotation_deg=rotation)
    d = rng.normal(size=(3, 4000))
    d = np.concatenate([d, [[0, 0, 1, -1, 1, 1e-9], [0, 0, 0, 0, 0, -1e-9], [1, -1, 1e-9, 1e-9, 0, 0]]], axis=1)
    d /= np.linalg.norm(d, axis=0)                 # the poles and the seam (y = -0 and +0 behind x < 0)
    got = envmap.background(env, d)
    want = env.radiance(d)
    assert got.dtype == np.float32 and got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=4 * np.finfo(np.float32).eps, atol=0)


def one_pass_surface(scene):
    r = core.Renderer(scene, threads=1)
    return r.surface().camera
