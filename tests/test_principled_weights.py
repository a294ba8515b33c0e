"""Per-model specular weights of Principled materials (Material.specular_ct, Material.specular_grazing).

Cook-Torrance as core writes it, C_sp = alpha_sp f (n.l) with f = F D G / (pi
(n.l)(n.v)) and D without 1/pi, lit by C_l = E / pi (the light carries
Lambert's 1/pi, docs/export.md), is the microfacet BRDF F D_pbr G / (4 (n.l)
(n.v)) of Cycles when alpha_sp = pi / 4.  The expectations here are that BRDF
written out independently, the directional albedo by quadrature, and
Schlick's formula.
"""

import math

import numpy as np
import pytest
from scenes import camera, sphere

import core
from core import envmap, lighting, scenefile
from core.principled import CT_SPECULAR, Principled

MODELS = ("phong", "blinn_phong", "cook_torrance")


def metal(roughness, base=(0.9, 0.9, 0.9)):
    return core.Material.from_principled("metal", Principled(base, 1.0, roughness, (0.04, 0.04, 0.04)))


def unit(x):
    x = np.asarray(x, dtype=np.float64)
    return x / np.linalg.norm(x, axis=0)


def pbr_beckmann(n, l, v, m, f0):
    """The physically based Cook-Torrance BRDF with Beckmann's normalised D (1 / pi m^2 cos^4), (3, N)."""
    h = unit(l + v)
    nl, nv, nh, vh = (np.sum(a * b, axis=0) for a, b in ((n, l), (n, v), (n, h), (v, h)))
    d = np.exp(-(1 - nh ** 2) / (nh ** 2 * m * m)) / (np.pi * m * m * nh ** 4)
    g = np.minimum(1, np.minimum(2 * nh * nv / vh, 2 * nh * nl / vh))
    f = f0[:, None] + (1 - f0[:, None]) * (1 - vh) ** 5
    return f * d * g / (4 * nl * nv)


def test_principled_mapping_sets_the_cook_torrance_weight_and_fresnel():
    mat = metal(0.3, (0.95, 0.7, 0.4))
    np.testing.assert_array_equal(mat.specular_ct, [CT_SPECULAR] * 3)
    np.testing.assert_array_equal(mat.specular_grazing, [1.0, 1.0, 1.0])
    np.testing.assert_allclose(mat.specular, mat.f0 * (mat.shininess + 8) / 8)    # Phong, Blinn-Phong as before
    lambert = core.Material.from_principled("matte", Principled((0.8, 0.8, 0.8), 0.0, 1.0, (0.0, 0.0, 0.0)))
    np.testing.assert_array_equal(lambert.specular_grazing, [0.0, 0.0, 0.0])        # no specular layer, no rim
    np.testing.assert_array_equal(lambert.specular_ct, [0.0, 0.0, 0.0])


@pytest.mark.parametrize("roughness", [0.22, 0.5, 0.8])
def test_cook_torrance_lamp_term_is_the_microfacet_brdf(roughness):
    """alpha_sp f (n.l) C_l with C_l = E / pi equals f_pbr E (n.l) for every light and view."""
    mat = metal(roughness, (0.95, 0.7, 0.4))
    rng = np.random.default_rng(3)
    n = np.tile([[0.0], [0.0], [1.0]], 200)
    l = unit(rng.normal(size=(3, 200)) * [[1], [1], [0.3]] + [[0], [0], [1.0]])
    v = unit(rng.normal(size=(3, 200)) * [[1], [1], [0.3]] + [[0], [0], [1.0]])
    ok = (l[2] > 0.05) & (v[2] > 0.05)
    n, l, v = n[:, ok], l[:, ok], v[:, ok]
    params = lighting.SurfaceParams.from_material(mat, n.shape[1])
    _, spec = lighting.terms("cook_torrance", n, l, v, params)
    expected = pbr_beckmann(n, l, v, mat.roughness, mat.f0) * l[2]
    np.testing.assert_allclose(spec / np.pi, expected, rtol=1e-9, atol=1e-12)
    # Phong and Blinn-Phong still read the one alpha_sp
    for model in ("phong", "blinn_phong"):
        _, got = lighting.terms(model, n, l, v, params)
        plain = core.Material(specular=mat.specular, shininess=mat.shininess, roughness=mat.roughness, f0=mat.f0)
        _, want = lighting.terms(model, n, l, v, lighting.SurfaceParams.from_material(plain, n.shape[1]))
        np.testing.assert_array_equal(got, want)


def test_polished_metal_in_a_white_world_reflects_its_directional_albedo():
    """A polished metal (m = 0.05) in a uniform white world: Cook-Torrance gives (pi / 4) A_CT(F0, n.v), about F0.

    Before the per-model weight it was alpha_sp = F0 (s + 8) / 8 times that, about 100 x the physical
    reflection (s = 798).
    """
    mat = metal(0.22)
    assert mat.roughness == pytest.approx(0.05)
    mu = np.array([1.0, 0.8, 0.5, 0.3])
    n = np.tile([[0.0], [0.0], [1.0]], len(mu))
    v = np.stack([np.sqrt(1 - mu ** 2), np.zeros_like(mu), mu])
    params = lighting.SurfaceParams.from_material(mat, len(mu))
    got = envmap.environment_specular("cook_torrance", params, n, v, core.Environment(color=1.0))
    albedo = envmap.directional_albedo("cook_torrance", 0.05, mu, f0=mat.f0)
    np.testing.assert_allclose(got, CT_SPECULAR * albedo, rtol=2e-3)
    np.testing.assert_allclose(got, 0.9, rtol=0.02)        # a narrow lobe reflects F0 (G ~ 1, F ~ F0)
    white = lighting.SurfaceParams.from_material(metal(0.22, (1.0, 1.0, 1.0)), 1)
    one = envmap.environment_specular("cook_torrance", white, n[:, :1], n[:, :1], core.Environment(color=1.0))
    np.testing.assert_allclose(one, 1.0, rtol=5e-3)         # the white furnace of a white mirror


def test_rendered_cook_torrance_ball_is_not_blown_out():
    """The whole path (Scene -> SurfaceParams -> shading): the polished ball in a white world is about F0."""
    cam = camera((0, -5, 0), (0, 0, 0), 40, 30)
    scene = core.Scene([sphere(1.0, (0, 0, 0))], [metal(0.22)], [], cam, environment=core.Environment(color=1.0),
                       ambient_source="environment")
    result = core.render(scene, lighting="cook_torrance", shading="phong", shadows="none")
    on = result.triangle >= 0
    facing = on & (result.normal[..., 1] < -0.9)
    assert facing.sum() > 10
    np.testing.assert_allclose(result.color[facing], 0.9, rtol=0.02)


def schlick_over_lobe(model, s, mu, f0):
    """F0 + (1 - F0) w_bar by a direct quadrature of the model's term over the sphere (slow reference)."""
    h = 1024
    theta = (np.arange(h) + 0.5) * np.pi / h
    phi = (np.arange(2 * h) + 0.5) * np.pi / h
    st = np.sin(theta)[:, None]
    d = np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)[:, None] * np.ones(2 * h)]).reshape(3, -1)
    solid = np.repeat(np.sin(theta) * (np.pi / h) ** 2, 2 * h)
    v = np.array([math.sqrt(1 - mu * mu), 0.0, mu])
    q = d.shape[1]
    params = lighting.SurfaceParams.from_material(core.Material(specular=1.0, shininess=s), q)
    _, t = lighting.terms(model, np.tile([[0.0], [0.0], [1.0]], q), d, np.tile(v[:, None], q), params)
    vh = v @ unit(d + v[:, None])
    w = (1 - np.clip(vh, 0, 1)) ** 5
    w_bar = (t[0] * w * solid).sum() / (t[0] * solid).sum()
    return f0 + (1 - f0) * w_bar


@pytest.mark.parametrize("model", ["phong", "blinn_phong"])
@pytest.mark.parametrize("s,mu", [(30.0, 0.9), (30.0, 0.3), (200.0, 0.5), (200.0, 0.15)])
def test_fresnel_on_environment_light_is_schlick_over_the_lobe(model, s, mu):
    f0 = np.array([0.9, 0.6, 0.3])
    mat = core.Material(specular=f0 * (s + 8) / 8, shininess=s, f0=f0, specular_grazing=1.0)
    n = np.array([[0.0], [0.0], [1.0]])
    v = np.array([[math.sqrt(1 - mu * mu)], [0.0], [mu]])
    got = envmap.environment_specular(model, lighting.SurfaceParams.from_material(mat, 1), n, v,
                                      core.Environment(color=1.0))[:, 0]
    np.testing.assert_allclose(got, schlick_over_lobe(model, s, mu, f0), rtol=0.01)


def test_fresnel_reaches_white_towards_grazing_and_f0_head_on():
    f0 = np.array([0.95, 0.7, 0.4])
    mat = core.Material(specular=f0 * 10, shininess=500.0, f0=f0, specular_grazing=1.0)
    mu = np.array([1.0, 0.2])
    n = np.tile([[0.0], [0.0], [1.0]], 2)
    v = np.stack([np.sqrt(1 - mu ** 2), np.zeros(2), mu])
    for model in ("phong", "blinn_phong"):
        got = envmap.environment_specular(model, lighting.SurfaceParams.from_material(mat, 2), n, v,
                                          core.Environment(color=1.0))
        np.testing.assert_allclose(got[:, 0], f0, rtol=1e-3)
        np.testing.assert_allclose(got[:, 1], f0 + (1 - f0) * 0.8 ** 5, rtol=0.02)


def test_materials_without_the_new_fields_render_as_before():
    """specular_ct = None and specular_grazing = None are the old Material: the same image to the bit, also next to
    a material that sets them (one scene, both kinds)."""
    env = core.Environment(image=np.random.default_rng(1).uniform(0.1, 3.0, (16, 32, 3)))
    old = core.Material(ambient=(0.8, 0.6, 0.4), diffuse=(0.4, 0.4, 0.4), specular=(1.0, 0.8, 0.6), shininess=60.0,
                        roughness=0.15, f0=(0.9, 0.6, 0.3))
    same = core.Material(ambient=(0.8, 0.6, 0.4), diffuse=(0.4, 0.4, 0.4), specular=(1.0, 0.8, 0.6), shininess=60.0,
                         roughness=0.15, f0=(0.9, 0.6, 0.3), specular_ct=(1.0, 0.8, 0.6))
    cam = camera((0, -6, 0), (0, 0, 0), 48, 24)
    lights = [core.PointLight((2, -3, 3), intensity=20.0)]

    def ball(at, material_id):
        m = sphere(1.0, at)
        return core.Mesh(m.vertices, m.triangles, transform=m.transform, name=f"ball{material_id}",
                         material_ids=np.full(len(m.triangles), material_id))

    def scene(mats, env):
        meshes = [ball((-1.2, 0, 0), 0), ball((1.2, 0, 0), len(mats) - 1)]
        return core.Scene(meshes, mats, lights, cam, environment=env,
                          ambient_source="environment" if env is not None else "constant")

    for environment in (None, env):
        for model in MODELS:
            a = core.render(scene([old], environment), lighting=model, shading="phong").color
            b = core.render(scene([old, same], environment), lighting=model, shading="phong").color
            np.testing.assert_array_equal(a, b)
            c = core.render(scene([old, metal(0.3)], environment), lighting=model, shading="phong").color
            np.testing.assert_array_equal(a[:, :24], c[:, :24])      # the old ball's half is untouched


def test_the_cook_torrance_weight_is_read_per_model_and_per_material():
    a = core.Material(specular=(2.0, 2.0, 2.0), specular_ct=(0.5, 0.5, 0.5))
    b = core.Material(specular=(3.0, 3.0, 3.0))
    p = lighting.SurfaceParams.from_materials([a, b], np.array([0, 1, 1, 0]))
    np.testing.assert_array_equal(p.specular_for("cook_torrance")[0], [0.5, 3.0, 3.0, 0.5])
    np.testing.assert_array_equal(p.specular_for("phong")[0], [2.0, 3.0, 3.0, 2.0])
    assert np.isnan(p.specular_grazing if p.specular_grazing is not None else np.nan).all()
    sub = p.take([1, 3])
    np.testing.assert_array_equal(sub.specular_for("cook_torrance")[0], [3.0, 0.5])
    assert lighting.SurfaceParams.from_materials([b, b], np.array([0, 1])).specular_ct is None


def test_textured_principled_material_keeps_the_weights_per_sample():
    """A constant roughness texture equals the socket's roughness under every model (the per-sample mapping sets
    specular_ct and specular_grazing as the constant one does)."""
    from core.texture import Texture
    pr = Principled((0.95, 0.7, 0.4), 1.0, 0.3, (0.04, 0.04, 0.04))
    tex = Texture.from_linear(np.full((4, 4, 1), 0.3), colorspace="non-color")
    plain = core.Material.from_principled("plain", pr)
    textured = core.Material.from_principled("textured", pr, roughness_texture=tex)
    cam = camera((0, -5, 0), (0, 0, 0), 32, 24)
    lights = [core.PointLight((2, -3, 3), intensity=20.0)]
    env = core.Environment(image=np.random.default_rng(2).uniform(0.1, 3.0, (16, 32, 3)))
    for model in MODELS:
        images = []
        for mat in (plain, textured):
            m = sphere(1.0, (0, 0, 0))
            mesh = core.Mesh(m.vertices, m.triangles, transform=m.transform, uv=np.zeros((len(m.vertices), 2)))
            scene = core.Scene([mesh], [mat], lights, cam, environment=env, ambient_source="environment")
            images.append(core.render(scene, lighting=model, shading="phong").color)
        np.testing.assert_allclose(images[1], images[0], rtol=1e-5, atol=1e-6)


def test_scene_file_keeps_the_new_fields(tmp_path):
    cam = camera((0, -5, 0), (0, 0, 0), 8, 6)
    mats = [core.Material(specular=(1.0, 0.5, 0.2)), metal(0.4),
            core.Material(specular_ct=(0.1, 0.2, 0.3))]
    scene = core.Scene([sphere(1.0, (0, 0, 0))], mats, [], cam)
    path = scenefile.save_scene(scene, tmp_path / "s.npz")
    back = scenefile.load_scene(path).materials
    assert back[0].specular_ct is None and back[0].specular_grazing is None
    np.testing.assert_array_equal(back[1].specular_ct, mats[1].specular_ct)
    np.testing.assert_array_equal(back[1].specular_grazing, mats[1].specular_grazing)
    np.testing.assert_array_equal(back[2].specular_ct, [0.1, 0.2, 0.3])
    assert back[2].specular_grazing is None


def test_plain_materials_write_the_file_they_wrote_before(tmp_path):
    cam = camera((0, -5, 0), (0, 0, 0), 8, 6)
    scene = core.Scene([sphere(1.0, (0, 0, 0))], [core.Material()], [], cam)
    path = scenefile.save_scene(scene, tmp_path / "s.npz")
    import json
    import zipfile
    with zipfile.ZipFile(path) as z:
        header = json.loads(np.lib.format.read_array(z.open("header.npy")).tobytes())
    assert "specular_ct" not in header["materials"][0] and "specular_grazing" not in header["materials"][0]


@pytest.mark.parametrize("field,value,words", [("specular_ct", (-0.1, 0.5, 0.5), ">= 0"),
                                               ("specular_ct", (np.nan, 0.5, 0.5), "specular_ct"),
                                               ("specular_grazing", (1.5, 1.0, 1.0), "<= 1")])
def test_the_fields_are_validated_by_name(field, value, words):
    with pytest.raises(core.SceneError, match=rf"Material 'm'\.{field}.*") as info:
        core.Material(name="m", **{field: value})
    assert words in str(info.value)


@pytest.mark.parametrize("mode", ["flat", "gouraud", "phong"])
def test_a_constant_base_colour_texture_changes_nothing_in_any_mode(mode):
    """A Principled metal whose base colour comes from a constant texture renders as the untextured one under
    every model: flat and Gouraud split it into the primary colour (every specular weight zeroed, F0 too under
    environment Fresnel) and the specular part, which must add up to the untextured image."""
    from core.texture import Texture
    base = (0.95, 0.7, 0.4)
    texture = Texture.from_linear(np.broadcast_to(base, (4, 4, 3)).copy(), colorspace="linear")
    materials = (core.Material.from_principled("plain", Principled(base, 0.6, 0.3, (0.04,) * 3)),
                 core.Material.from_principled("textured", Principled((1.0, 1.0, 1.0), 0.6, 0.3, (0.04,) * 3),
                                               diffuse_texture=texture))
    cam = camera((0, -5, 0), (0, 0, 0), 32, 24)
    lights = [core.PointLight((2, -3, 3), intensity=20.0)]
    env = core.Environment(image=np.random.default_rng(4).uniform(0.1, 3.0, (16, 32, 3)))
    m = sphere(1.0, (0, 0, 0))
    mesh = core.Mesh(m.vertices, m.triangles, transform=m.transform, uv=np.zeros((len(m.vertices), 2)))
    for model in MODELS:
        plain, textured = (core.render(core.Scene([mesh], [mat], lights, cam, environment=env,
                                                  ambient_source="environment"), lighting=model, shading=mode).color
                           for mat in materials)
        np.testing.assert_allclose(textured, plain, rtol=1e-4, atol=1e-5)
