"""Alpha testing (cut-outs): a checker card's holes in the camera image and in every technique's shadow.

The expectations are analytic: a pixel of an orthographic top view sees
the card where its checker cell is opaque and the ground elsewhere; a
ground point is in shadow where its ray towards the light crosses an
opaque cell.  The rasterized techniques are scored against ray tracing
(IoU of the shadowed pixels), as in test_shadow_maps.py.
"""

import warnings

import numpy as np
import pytest

import core
from core import Camera, DirectionalLight, Material, Mesh, PointLight, Scene, SceneError, render
from core.alpha import Cutout
from core.geometry import SceneGeometry
from core.scenefile import load_scene, save_scene
from core.shadows import cutout as shadow_cutout
from core.shadows import raytrace, score
from core.shadows.silhouette import ShadowVolumeWarning
from core.texture import Texture

CELLS = 4                  # the checker: CELLS x CELLS cells over the card, the top-left one a hole
HEIGHT = 1.0               # the card's height above the ground
SUN = np.array([1.2, 0.8, -1.0]) / np.linalg.norm([1.2, 0.8, -1.0])


def checker(cells=CELLS, channels=4):
    """(cells, cells, C) texels: colour 0.8, alpha 1 on cells (i + j) odd, 0 on the others."""
    a = (np.indices((cells, cells)).sum(0) % 2).astype(float)
    if channels == 1:
        return a
    return np.concatenate([np.full((cells, cells, 3), 0.8), a[..., None]], axis=2)


def opaque_at(x, y):
    """Whether the card (the square [-1, 1]^2 at z = HEIGHT) is opaque above (x, y); False off the card."""
    on = (np.abs(x) < 1) & (np.abs(y) < 1)
    col = np.floor((x + 1) / 2 * CELLS).astype(int)
    row = np.floor((1 - (y + 1) / 2) * CELLS).astype(int)          # texel rows count down from v = 1
    return on & ((row + col) % 2 == 1)


def near_edge(x, y, margin):
    """Points within ``margin`` of a cell border or the card's edge (where a pixel may go either way)."""
    gx, gy = (x + 1) / 2 * CELLS, (y + 1) / 2 * CELLS
    return (np.abs(gx - np.rint(gx)) < margin * CELLS / 2) | (np.abs(gy - np.rint(gy)) < margin * CELLS / 2)


def card_scene(camera, light=None, alpha_texture="rgba", ground=True, filt="closest", **material):
    g = np.array([[-3, -3, 0], [3, -3, 0], [3, 3, 0], [-3, 3, 0.0]])
    q = np.array([[-1, -1, HEIGHT], [1, -1, HEIGHT], [1, 1, HEIGHT], [-1, 1, HEIGHT]])
    tris = np.array([[0, 1, 2], [0, 2, 3]])
    meshes = [Mesh(q, tris, uv=(q[:, :2] + 1) / 2, material_ids=1, name="card")]
    if ground:
        meshes.insert(0, Mesh(g, tris, uv=(g[:, :2] + 3) / 6, material_ids=0, name="ground"))
    tex = None
    if alpha_texture == "rgba":
        tex = Texture(checker(), colorspace="linear", filter=filt)
    elif alpha_texture == "grey":
        tex = Texture(checker(channels=1), colorspace="non-color", filter=filt)
    mats = [Material(name="ground"), Material(name="card", alpha_texture=tex, **material)]
    light = light or DirectionalLight(SUN, name="sun")
    return Scene(meshes if ground else meshes, mats if ground else mats, [light], camera)


def top_camera(n=60):
    # 6 units over n pixels: the card's 2 units are n / 3 pixels, its cells n / 12 (5 at n = 60).
    return Camera.look_at((0, 0, 5), (0, 0, 0), up=(0, 1, 0), projection="orthographic", ortho_height=6.0,
                          width=n, height=n)


def pixel_xy(n=60):
    """World (x, y) of the pixel centres of :func:`top_camera`, (n, n) each."""
    c = (np.arange(n) + 0.5) / n * 6.0 - 3.0
    return np.meshgrid(c, -c)


@pytest.mark.parametrize("kind", ["rgba", "grey"])
@pytest.mark.parametrize("filt", ["closest", "bilinear", "trilinear"])
def test_camera_sees_the_ground_through_the_holes(kind, filt):
    r = render(card_scene(top_camera(), alpha_texture=kind, filt=filt))
    x, y = pixel_xy()
    card = r.triangle >= 2                               # the card's two triangles come after the ground's
    expected = opaque_at(x, y)
    if filt == "closest":
        np.testing.assert_array_equal(card, expected)
    else:                                              # filtered alpha crosses 0.5 on the cell borders
        sure = ~near_edge(x, y, 0.5 / 60 * 6 / 2)
        np.testing.assert_array_equal(card[sure], expected[sure])
    assert 0.4 < expected[(np.abs(x) < 1) & (np.abs(y) < 1)].mean() < 0.6
    assert np.all(r.triangle[~card] >= 0), "the ground is seen through every hole"


def test_holes_over_nothing_are_background():
    r = render(card_scene(top_camera(), ground=False))
    x, y = pixel_xy()
    np.testing.assert_array_equal(r.alpha > 0, opaque_at(x, y))
    assert np.all(r.color[~opaque_at(x, y)] == 0)


def test_constant_alpha_below_the_threshold_hides_the_material():
    cut = render(card_scene(top_camera(), alpha_texture=None, alpha=0.3))
    assert not np.any(cut.triangle >= 2)
    kept = render(card_scene(top_camera(), alpha_texture=None, alpha=0.3, alpha_threshold=0.25))
    plain = render(card_scene(top_camera(), alpha_texture=None))
    np.testing.assert_array_equal(kept.color, plain.color)
    # The texture's alpha times the constant: 0.6 x 1 >= 0.5 where the cell is opaque, 0.4 x 1 < 0.5 nowhere.
    half = render(card_scene(top_camera(), alpha=0.6))
    np.testing.assert_array_equal(half.triangle >= 2, opaque_at(*pixel_xy()))
    assert not np.any(render(card_scene(top_camera(), alpha=0.4)).triangle >= 2)


def test_opaque_materials_never_reach_the_alpha_test():
    scene = card_scene(top_camera(), alpha_texture=None, alpha=0.8)
    assert not scene.materials[1].alpha_tested
    assert Cutout.of(scene, SceneGeometry(scene)) is None
    # alpha_threshold 0 switches the test off: the checker card renders whole.
    whole = render(card_scene(top_camera(), alpha_threshold=0.0))
    np.testing.assert_array_equal(whole.color, render(card_scene(top_camera(), alpha_texture=None)).color)


# --------------------------------------------------------------------------
# shadows
# --------------------------------------------------------------------------

def _lights():
    return {"sun": DirectionalLight(SUN, name="sun"),
            "point": PointLight((2.5, 2.0, 3.0), intensity=20.0, name="point")}


def _expected_shadow(light, n=60):
    """Ground pixels of the top view in the card's shadow, and those within a pixel of a cell border."""
    x, y = pixel_xy(n)
    p = np.stack([x, y, np.zeros_like(x)], axis=-1)
    if isinstance(light, DirectionalLight):
        to_light = np.broadcast_to(-light.direction, p.shape)
    else:
        to_light = np.asarray(light.position) - p
    t = HEIGHT / to_light[..., 2]
    hx, hy = x + t * to_light[..., 0], y + t * to_light[..., 1]
    pixel = 6.0 / n                          # a pixel's width on the ground, and (a point light: magnified) on the card
    magnification = 1.0 if isinstance(light, DirectionalLight) else light.position[2] / (light.position[2] - HEIGHT)
    return opaque_at(hx, hy), near_edge(hx, hy, 0.75 * pixel * magnification)


@pytest.mark.skipif(not raytrace.has_embree(), reason="the reference needs embreex")
@pytest.mark.parametrize("light", ["sun", "point"])
def test_ray_traced_shadow_passes_the_holes(light):
    lamp = _lights()[light]
    r = render(card_scene(top_camera(), lamp), shadows="raytraced")
    ground = r.triangle < 2
    shadowed, edge = _expected_shadow(lamp)
    sure = ground & ~edge
    np.testing.assert_array_equal(r.shadow[0][sure] < 0.5, shadowed[sure])
    assert shadowed[sure].sum() > 50 and (~shadowed[sure]).sum() > 50


@pytest.mark.parametrize("light", ["sun", "point"])
def test_numpy_twin_agrees_with_embree(light):
    lamp = _lights()[light]
    scene = card_scene(top_camera(40), lamp)
    twin = render(scene, shadows="raytraced", shadow_options={"raytrace_backend": "numpy"})
    shadowed, edge = _expected_shadow(lamp, 40)
    sure = (twin.triangle < 2) & ~edge
    np.testing.assert_array_equal(twin.shadow[0][sure] < 0.5, shadowed[sure])
    if raytrace.has_embree():
        np.testing.assert_array_equal(twin.shadow, render(scene, shadows="raytraced").shadow)


def _perspective_camera(n=160):
    return Camera.look_at((3.5, -4.0, 4.0), (0, 0, 0.3), up=(0, 0, 1), fov_deg=45, width=n, height=int(n * 0.75),
                          near=0.1, far=30)


@pytest.mark.skipif(not raytrace.has_embree(), reason="the reference needs embreex")
@pytest.mark.parametrize("technique", ["shadow_map", "psm"])
@pytest.mark.parametrize("light", ["sun", "point"])
def test_map_shadows_pass_the_holes(technique, light):
    lamp = _lights()[light]
    scene = card_scene(_perspective_camera(), lamp)
    ref = render(scene, shadows="raytraced")
    opts = {"shadow_map_resolution": 1024, "psm_resolution": 1024}
    res = render(scene, shadows=technique, shadow_options=opts)
    s = score(res, ref)
    assert s["iou_shadowed"] > 0.9, s
    # The card's full (opaque) shadow would be about twice as large: the holes are there.
    solid = render(card_scene(_perspective_camera(), lamp, alpha_texture=None), shadows="raytraced")
    assert (ref.shadow < 0.5).sum() < 0.7 * (solid.shadow < 0.5).sum()
    # The whole map and the texels the lookups read give the same S, alpha test included.
    whole = render(scene, shadows=technique, shadow_options=dict(opts, shadow_map_render="whole"))
    np.testing.assert_array_equal(whole.shadow, res.shadow)


@pytest.mark.skipif(not raytrace.has_embree(), reason="the reference needs embreex")
def test_map_shadows_on_the_top_view_match_the_analytic_holes():
    lamp = _lights()["sun"]
    res = render(card_scene(top_camera(), lamp), shadows="shadow_map", shadow_options={"shadow_map_resolution": 2048})
    shadowed, edge = _expected_shadow(lamp)
    sure = (res.triangle < 2) & ~edge
    assert np.mean((res.shadow[0][sure] < 0.5) == shadowed[sure]) > 0.99


def test_trilinear_alpha_in_the_map_uses_the_map_footprint():
    """A map's depth render looks the alpha up with the mip level of its own texels (no crash, the same
    holes as closest filtering where the cells are many texels wide)."""
    lamp = _lights()["sun"]
    a = render(card_scene(top_camera(), lamp, filt="trilinear"), shadows="shadow_map",
               shadow_options={"shadow_map_resolution": 512})
    b = render(card_scene(top_camera(), lamp, filt="closest"), shadows="shadow_map",
               shadow_options={"shadow_map_resolution": 512})
    shadowed, edge = _expected_shadow(lamp)
    sure = (a.triangle < 2) & ~edge
    np.testing.assert_array_equal(a.shadow[0][sure] < 0.5, b.shadow[0][sure] < 0.5)


def test_shadow_volumes_warn_and_cast_the_card_as_opaque():
    lamp = _lights()["sun"]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sv = render(card_scene(top_camera(), lamp), shadows="shadow_volume",
                    shadow_options={"volume_mode": "z_fail"})
    texts = [str(w.message) for w in caught if issubclass(w.category, ShadowVolumeWarning)]
    assert any("'card'" in t and "alpha-tested" in t for t in texts), texts
    x, y = pixel_xy()
    p_x, p_y = x + SUN[0] / SUN[2] * HEIGHT, y + SUN[1] / SUN[2] * HEIGHT       # the card's full shadow
    full = (np.abs(p_x) < 1) & (np.abs(p_y) < 1)
    inner = (np.abs(p_x) < 0.95) & (np.abs(p_y) < 0.95)
    ground = sv.triangle < 2
    assert np.all(sv.shadow[0][ground & inner] == 0)
    assert np.all(sv.shadow[0][ground & ~full] == 1)


def test_layer_limit_counts_a_ray_as_blocked(monkeypatch):
    """A ray through more cut-out surfaces than MAX_ALPHA_LAYERS is blocked; within the limit it passes."""
    hole = Texture(np.zeros((2, 2, 4)), colorspace="linear", filter="closest")
    g = np.array([[-3, -3, 0], [3, -3, 0], [3, 3, 0], [-3, 3, 0.0]])
    tris = np.array([[0, 1, 2], [0, 2, 3]])
    meshes = [Mesh(g, tris, uv=(g[:, :2] + 3) / 6, name="ground")]
    for k in range(3):                       # three transparent cards above each other
        q = g * [0.5, 0.5, 0] + [0, 0, 1.0 + k]
        meshes.append(Mesh(q, tris, uv=(q[:, :2] + 1.5) / 3, material_ids=1, name=f"card{k}"))
    scene = Scene(meshes, [Material(name="ground"), Material(name="hole", alpha_texture=hole)],
                  [DirectionalLight((0, 0, -1.0))], top_camera(20))
    backend = {"raytrace_backend": "numpy"}
    assert render(scene, shadows="raytraced", shadow_options=backend).shadow.min() == 1.0
    monkeypatch.setattr(shadow_cutout, "MAX_ALPHA_LAYERS", 2)
    limited = render(scene, shadows="raytraced", shadow_options=backend)
    under = limited.triangle.reshape(-1) >= 0
    assert limited.shadow.min() == 0.0 and limited.shadow[0].reshape(-1)[under].mean() < 1.0


# --------------------------------------------------------------------------
# the scene file and validation
# --------------------------------------------------------------------------

def test_scene_file_round_trip(tmp_path):
    scene = card_scene(top_camera(), alpha=0.9, alpha_threshold=0.4)
    rgba = scene.materials[1].alpha_texture
    scene.materials[1].diffuse_texture = rgba               # the same image for base colour and alpha
    loaded = load_scene(save_scene(scene, tmp_path / "alpha.npz"))
    m = loaded.materials[1]
    assert (m.alpha, m.alpha_threshold) == (0.9, 0.4)
    np.testing.assert_array_equal(m.alpha_texture.texels, rgba.texels)
    assert m.alpha_texture.texels is m.diffuse_texture.texels       # stored once
    assert loaded.materials[0].alpha == 1.0 and loaded.materials[0].alpha_texture is None
    np.testing.assert_array_equal(render(loaded).color, render(scene).color)
    # Opaque materials write no alpha keys.
    flat = card_scene(top_camera(), alpha_texture=None, alpha=0.3)
    back = load_scene(save_scene(flat, tmp_path / "flat.npz"))
    assert back.materials[1].alpha == 0.3 and back.materials[0].alpha == 1.0
    import json
    import zipfile
    with zipfile.ZipFile(tmp_path / "flat.npz") as z:
        header = json.loads(np.load(z.open("header.npy")).tobytes())
    assert "alpha" in header["materials"][1] and "alpha" not in header["materials"][0]


def test_scene_file_refuses_bad_alpha(tmp_path):
    path = save_scene(card_scene(top_camera(), alpha=0.9), tmp_path / "a.npz")
    import json
    import zipfile
    with zipfile.ZipFile(path) as z:
        members = {n: z.read(n) for n in z.namelist()}
    header = json.loads(np.load(__import__("io").BytesIO(members["header.npy"])).tobytes())
    header["materials"][1]["alpha"] = 2.0
    buf = __import__("io").BytesIO()
    np.save(buf, np.frombuffer(json.dumps(header).encode(), dtype=np.uint8))
    members["header.npy"] = buf.getvalue()
    bad = tmp_path / "bad.npz"
    with zipfile.ZipFile(bad, "w") as z:
        for n, data in members.items():
            z.writestr(n, data)
    with pytest.raises(SceneError, match=r"alpha.*\[0, 1\]"):
        load_scene(bad)


@pytest.mark.parametrize("kw, message", [
    (dict(alpha=1.5), r"Material 'm'\.alpha: must lie in \[0, 1\]"),
    (dict(alpha=-0.1), r"Material 'm'\.alpha: must lie in \[0, 1\]"),
    (dict(alpha=True), r"Material 'm'\.alpha: must be a number"),
    (dict(alpha="0.5"), r"Material 'm'\.alpha: must be a number"),
    (dict(alpha_threshold=1.01), r"Material 'm'\.alpha_threshold: must lie in \[0, 1\]"),
    (dict(alpha_texture=np.zeros((2, 2))), r"Material 'm'\.alpha_texture: expected a core\.texture\.Texture"),
])
def test_material_validation_names_the_field(kw, message):
    with pytest.raises(SceneError, match=message):
        Material(name="m", **kw)


def test_alpha_texture_needs_uvs():
    tex = Texture(checker(), colorspace="linear")
    mesh = Mesh(np.eye(3), [[0, 1, 2]], name="tri")
    with pytest.raises(SceneError, match=r"Mesh 'tri'\.uv: .*textured material 'm'"):
        Scene([mesh], [Material(name="m", alpha_texture=tex)], [], top_camera())


@pytest.mark.parametrize("backend", ["numpy", "embree"])
@pytest.mark.parametrize("light", [DirectionalLight(SUN, name="sun", angle_deg=12.0),
                                   core.AreaLight((1.0, 0.5, 3.0), (0.0, 0.0, -1.0), size=1.5, name="area",
                                                  intensity=30.0),
                                   DirectionalLight(SUN, name="sun")])
def test_a_wholly_transparent_card_casts_nothing(light, backend):
    """A card whose alpha is 0 everywhere is no surface at all: the camera image, hard and soft
    ray-traced shadows are those of the scene without it, to the bit."""
    if backend == "embree" and not raytrace.has_embree():
        pytest.skip("embreex is not installed")
    clear = Texture(np.zeros((2, 2)), colorspace="non-color", filter="closest")
    with_card = card_scene(top_camera(40), light)
    with_card.materials[1].alpha_texture = clear
    without = Scene(with_card.meshes[:1], with_card.materials, [light], with_card.camera)
    opts = {"raytrace_backend": backend, "soft_shadow_rays": 16}
    a = render(with_card, shadows="raytraced", shadow_options=opts)
    b = render(without, shadows="raytraced", shadow_options=opts)
    np.testing.assert_array_equal(a.triangle, b.triangle)
    np.testing.assert_array_equal(a.shadow, b.shadow)
    np.testing.assert_array_equal(a.color, b.color)
    solid = render(card_scene(top_camera(40), light, alpha_texture=None), shadows="raytraced", shadow_options=opts)
    assert solid.shadow.min() < 0.5               # the control: the same card opaque casts a shadow


def test_supersampled_holes_have_fractional_coverage_over_nothing():
    r = render(card_scene(top_camera(30), ground=False, filt="bilinear"), supersampling=3)
    x, y = pixel_xy(30)
    inner = opaque_at(x, y) & ~near_edge(x, y, 0.2)
    assert np.all(r.alpha[inner] == 1.0)
    assert np.all(r.alpha[~opaque_at(x, y) & ~near_edge(x, y, 0.2)] == 0.0)
    assert np.any((r.alpha > 0) & (r.alpha < 1))


# --------------------------------------------------------------------------
# hashed alpha
# --------------------------------------------------------------------------

@pytest.mark.parametrize("technique", ["none", "raytraced", "shadow_map", "psm"])
def test_hashed_equals_clip_on_a_binary_map(technique):
    if technique != "none" and not raytrace.has_embree():
        pytest.skip("embreex is not installed")
    lamp = _lights()["point"]
    clip = render(card_scene(_perspective_camera(96), lamp), shadows=technique)
    hashed = render(card_scene(_perspective_camera(96), lamp, alpha_mode="hashed"), shadows=technique)
    np.testing.assert_array_equal(hashed.triangle, clip.triangle)
    np.testing.assert_array_equal(hashed.shadow, clip.shadow)


def test_hashed_coverage_converges_to_alpha():
    """Constant alpha a over nothing, 4 x 4 samples per pixel: the coverage is a, within the binomial spread."""
    for a in (0.25, 0.6):
        r = render(card_scene(top_camera(30), ground=False, alpha_texture=None, alpha=a, alpha_mode="hashed"),
                   supersampling=4)
        x, y = pixel_xy(30)
        inner = (np.abs(x) < 0.9) & (np.abs(y) < 0.9)
        n = inner.sum() * 16
        assert abs(r.alpha[inner].mean() - a) < 4 * np.sqrt(a * (1 - a) / n), (a, r.alpha[inner].mean())
        assert 0 < r.alpha[inner].min() or r.alpha[inner].max() < 1          # dithered, not all or nothing


@pytest.mark.skipif(not raytrace.has_embree(), reason="the reference needs embreex")
def test_hashed_soft_shadow_transmits_one_minus_alpha():
    """A card of constant alpha 0.5 under a sun with an angle: 64 rays per sample let half the light through."""
    lamp = DirectionalLight((0, 0, -1.0), angle_deg=4.0, name="sun")
    scene = card_scene(top_camera(30), lamp, alpha_texture=None, alpha=0.5, alpha_mode="hashed")
    scene.meshes[1] = Mesh(scene.meshes[1].vertices * [1.5, 1.5, 1], scene.meshes[1].triangles,
                           uv=scene.meshes[1].uv, material_ids=1, name="card")      # wider than the view's ground
    r = render(scene, shadows="raytraced", shadow_options={"soft_shadow_rays": 64})
    x, y = pixel_xy(30)
    under = (np.abs(x) < 1.0) & (np.abs(y) < 1.0) & (r.triangle < 2)
    assert under.sum() > 50
    assert abs(r.shadow[0][under].mean() - 0.5) < 0.03, r.shadow[0][under].mean()


def test_hashed_shadow_map_with_pcf_transmits_one_minus_alpha():
    lamp = DirectionalLight((0, 0, -1.0), name="sun")
    scene = card_scene(top_camera(30), lamp, alpha_texture=None, alpha=0.3, alpha_mode="hashed")
    scene.meshes[1] = Mesh(scene.meshes[1].vertices * [1.5, 1.5, 1], scene.meshes[1].triangles,
                           uv=scene.meshes[1].uv, material_ids=1, name="card")
    r = render(scene, shadows="shadow_map", shadow_options={"shadow_map_resolution": 512, "shadow_pcf": 5})
    x, y = pixel_xy(30)
    under = (np.abs(x) < 1.0) & (np.abs(y) < 1.0) & (r.triangle < 2)
    assert under.sum() > 50
    assert abs(r.shadow[0][under].mean() - 0.7) < 0.05, r.shadow[0][under].mean()


def test_alpha_mode_validation_and_file(tmp_path):
    with pytest.raises(SceneError, match=r"Material 'm'\.alpha_mode: must be one of 'clip', 'hashed'"):
        Material(name="m", alpha_mode="blend")
    scene = card_scene(top_camera(), alpha_mode="hashed")
    back = load_scene(save_scene(scene, tmp_path / "h.npz"))
    assert back.materials[1].alpha_mode == "hashed" and back.materials[0].alpha_mode == "clip"


# --------------------------------------------------------------------------
# Renderer.update: a changed alpha test redoes the camera pass and the shadows
# --------------------------------------------------------------------------

@pytest.mark.parametrize("technique", ["shadow_map", "raytraced"])
def test_update_of_an_alpha_test_equals_a_fresh_renderer(technique):
    if technique == "raytraced" and not raytrace.has_embree():
        pytest.skip("embreex is not installed")
    lamp = _lights()["sun"]
    opts = {"shadow_map_resolution": 512}
    renderer = core.Renderer(card_scene(top_camera(40), lamp, alpha_texture=None), shadow_options=opts)
    renderer.render(shadows=technique)
    cut = card_scene(top_camera(40), lamp).materials[1]
    for material in (cut, Material(name="card", alpha_texture=cut.alpha_texture, alpha_mode="hashed"),
                     Material(name="card")):
        renderer.update(materials={1: material})
        fresh = render(card_scene(top_camera(40), lamp, alpha_texture=None), shadows=technique,
                       shadow_options=opts) if material.alpha_texture is None else None
        got = renderer.render(shadows=technique)
        if fresh is None:
            scene = card_scene(top_camera(40), lamp)
            scene.materials[1] = material
            fresh = render(scene, shadows=technique, shadow_options=opts)
        np.testing.assert_array_equal(got.triangle, fresh.triangle)
        np.testing.assert_array_equal(got.shadow, fresh.shadow)
        np.testing.assert_array_equal(got.color, fresh.color)


def test_update_of_a_colour_keeps_the_alpha_tested_camera_pass():
    scene = card_scene(top_camera(40))
    renderer = core.Renderer(scene)
    renderer.render()
    visibility = renderer.builds["visibility"]
    tex = scene.materials[1].alpha_texture
    same_image = tex.viewed(name="another view")            # a new view of the same texels
    renderer.update(materials={1: Material(name="card", diffuse=(0.1, 0.9, 0.1), alpha_texture=same_image)})
    renderer.render()
    assert renderer.builds["visibility"] == visibility
    renderer.update(materials={1: Material(name="card", alpha_texture=tex, alpha_threshold=0.7)})
    renderer.render()
    assert renderer.builds["visibility"] == visibility + 1


@pytest.mark.parametrize("technique", ["shadow_map", "psm"])
def test_hashed_maps_whole_and_where_read_agree(technique):
    """The hashed threshold of a map fragment is its texel's and triangle's: the texels the lookups
    read give the S of the whole map, to the bit."""
    lamp = _lights()["point"]
    scene = card_scene(_perspective_camera(96), lamp, alpha_texture=None, alpha=0.5, alpha_mode="hashed")
    opts = {"shadow_map_resolution": 512, "psm_resolution": 512, "shadow_pcf": 3}
    sparse = render(scene, shadows=technique, shadow_options=opts)
    whole = render(scene, shadows=technique, shadow_options=dict(opts, shadow_map_render="whole"))
    np.testing.assert_array_equal(whole.shadow, sparse.shadow)
    assert 0.0 < sparse.shadow.mean() < 1.0


@pytest.mark.skipif(not raytrace.has_embree(), reason="the reference needs embreex")
def test_a_light_edit_reuses_the_alpha_tested_occluders():
    scene = card_scene(top_camera(40), _lights()["sun"])
    renderer = core.Renderer(scene)
    renderer.render(shadows="raytraced")
    assert renderer.builds["alpha occluders"] == 1
    moved = DirectionalLight((1.0, 0.4, -1.0), name="sun")
    renderer.update(lights=[moved])
    got = renderer.render(shadows="raytraced")
    assert renderer.builds["alpha occluders"] == 1            # the same geometry and alpha tests
    np.testing.assert_array_equal(got.shadow, render(card_scene(top_camera(40), moved), shadows="raytraced").shadow)
    renderer.update(materials={1: Material(name="card", alpha_texture=scene.materials[1].alpha_texture,
                                           alpha_threshold=0.3)})
    renderer.render(shadows="raytraced")
    assert renderer.builds["alpha occluders"] == 2
