"""Shadow maps and perspective shadow maps against the ray-traced reference.

The reference is core.shadows.raytrace (itself checked against a NumPy
twin in test_shadows_raytrace.py).  Agreement is the fraction of covered
(pixel, light) pairs whose shadowed/lit state matches (core.shadows.score);
a failing comparison writes its mismatch image with failures.save_failure.
"""

import numpy as np
import pytest
from failures import save_failure
from scenes import box, box_on_ground, camera, ground, sphere

import core
from core import primitives as prim
from core.explain import pictures
from core.scene import Camera, DirectionalLight, Material, Mesh, PointLight, Scene, SpotLight
from core.shadows import psm, raytrace, reach, score, sparse_maps
from core.shadows import shadow_map as sm
from core.transforms import view_from_world

pytestmark = pytest.mark.skipif(not raytrace.has_embree(), reason="the reference needs embreex")


def _compare(name, result, reference, where=None):
    """score(), writing the mismatch image when a caller's assertion is likely to fail."""
    s = score(result, reference, where=where)
    print(f"{name}: {100 * s['fraction_differ']:.3f}% differ, IoU {s['iou_shadowed']:.4f}")   # shown on failure
    s["_save"] = lambda: save_failure(name, pictures.mismatch(result, reference).image)
    return s


def _check(s, condition, message):
    if not condition:
        s["_save"]()
    assert condition, message


def simple_scene(lights, width=200, height=150):
    """A ground plane, a box and a sphere: the scene of the 98 % agreement tests."""
    meshes = [ground(10.0, 2), box(1.2, (1.0, 0.5, 0.6)), sphere(0.7, (-1.3, -0.5, 1.0), 32, 16)]
    cam = camera((5.0, -6.0, 4.5), (0, 0, 0.4), width, height)
    return Scene(meshes, [Material()], list(lights), cam, ambient=(0.1, 0.1, 0.1))


def checkerboard_scene(light=None, width=240, height=180):
    """The lecture's checkerboard (slides 82 to 95): a 200 m ground, a grid of
    small boxes over it, a camera close to the ground looking along it."""
    n, spacing, size, height_above = 24, 2.0, 0.8, 0.6
    bv, bt = prim.box((size, size, size))
    xs = (np.arange(n) - n / 2 + 0.5) * spacing
    X, Y = np.meshgrid(xs, xs + n / 2 * spacing - 2)
    centres = np.stack([X.ravel(), Y.ravel(), np.full(X.size, height_above + size / 2)], 1)
    verts = (bv[None] + centres[:, None]).reshape(-1, 3)
    tris = (bt[None] + len(bv) * np.arange(len(centres))[:, None, None]).reshape(-1, 3)
    meshes = [ground(200.0, 1), Mesh(verts, tris, name="boxes")]
    cam = Camera.look_at((0, -4, 2.0), (0, 6, 0), fov_deg=60, width=width, height=height, near=0.05, far=500)
    return Scene(meshes, [Material()], [light or DirectionalLight((0.4, 0.3, -1.0), name="sun")], cam)


# --------------------------------------------------------------------------
# agreement with the ray-traced shadows
# --------------------------------------------------------------------------

@pytest.mark.parametrize("light", [
    SpotLight((-3.0, -2.5, 4.0), (0.5, 0.35, -0.8), cutoff_deg=45, name="spot"),
    DirectionalLight((0.5, -0.6, -1.0), name="sun"),
], ids=["spot", "directional"])
def test_a_2048_shadow_map_agrees_with_ray_tracing_on_98_percent(light):
    scene = simple_scene([light])
    r = core.Renderer(scene)
    ref = r.render(shadows="raytraced")
    s = _compare(f"shadow_map_{light.kind}", r.render(shadows="shadow_map"), ref)
    shadowed = (ref.shadow[0] < 0.5) & (ref.alpha > 0)
    assert shadowed.sum() > 0.05 * (ref.alpha > 0).sum()          # a real shadow to get right
    _check(s, s["fraction_differ"] <= 0.02, f"{light.kind}: {100 * s['fraction_differ']:.2f}% differ")
    _check(s, s["iou_shadowed"] >= 0.95, f"{light.kind}: IoU {s['iou_shadowed']:.3f}")


def test_psm_disagrees_less_than_the_standard_map_on_the_checkerboard():
    # At 512^2 the standard map, fitted to all the visible ground up to the
    # horizon, gives a texel of ~0.1 m that covers dozens of pixels near the
    # camera; PSM spreads its texels over the screen instead (slides 84 to 94).
    scene = checkerboard_scene()
    opts = {"shadow_map_resolution": 512}
    r = core.Renderer(scene, shadow_options=opts)
    ref = r.render(shadows="raytraced")
    standard = _compare("checkerboard_standard", r.render(shadows="shadow_map"), ref)
    perspective = _compare("checkerboard_psm", r.render(shadows="psm"), ref)
    _check(standard, standard["fraction_differ"] > 0.012,
           f"standard map differs on {100 * standard['fraction_differ']:.2f}% only: the scene shows no aliasing")
    _check(perspective, perspective["fraction_differ"] < 0.009,
           f"PSM differs on {100 * perspective['fraction_differ']:.2f}%")
    assert perspective["fraction_differ"] < 0.5 * standard["fraction_differ"]
    assert perspective["iou_shadowed"] > standard["iou_shadowed"]
    # The reason, measured: screen pixels per shadow texel (slide 90's r_s / r_i).
    _, fp_standard = pictures.texel_footprint(scene, 0, "shadow_map", renderer=r)
    _, fp_psm = pictures.texel_footprint(scene, 0, "psm", renderer=r)
    assert fp_standard["median"] > 10 * fp_psm["median"]


def test_point_lights_cast_shadows_in_every_direction_with_the_cube_map():
    # A point light in the middle of a closed room, an occluder on each of its
    # six sides; two wide cameras from opposite corners see all six walls.
    walls = []
    half = 4.0
    pv, pt = prim.plane(2 * half, 4)
    for axis in range(3):
        for sign in (1.0, -1.0):
            # A plane (normal +z) turned so its normal points into the room.
            normal = np.zeros(3)
            normal[axis] = -sign
            z = np.array([0.0, 0.0, 1.0])
            v = np.cross(z, normal)
            if np.linalg.norm(v) < 1e-9:
                rot = np.eye(3) if normal[2] > 0 else np.diag([1.0, -1.0, -1.0])
            else:
                c = float(z @ normal)
                vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
                rot = np.eye(3) + vx + vx @ vx * (1 / (1 + c))
            m = np.eye(4)
            m[:3, :3] = rot
            m[:3, 3] = -normal * half
            walls.append(Mesh(pv, pt, transform=m, name=f"wall {'+-'[sign < 0]}{'xyz'[axis]}"))
    bv, bt = prim.box((0.8, 0.8, 0.8))
    occluders = []
    for axis in range(3):
        for sign in (1.0, -1.0):
            c = np.zeros(3)
            c[axis] = 1.6 * sign
            occluders.append(Mesh(bv, bt, transform=prim.translate_scale(c), name=f"occluder {axis}{sign:+.0f}"))
    light = PointLight((0.0, 0.0, 0.0), name="bulb")
    opts = {"shadow_map_resolution": 1024}
    shadowed_walls = set()
    for eye, target in (((3.5, 3.5, 3.5), (-1, -1, -1)), ((-3.5, -3.5, -3.5), (1, 1, 1))):
        cam = Camera.look_at(eye, target, up=(0, 0, 1) if eye[2] > 0 else (0, 0, -1), fov_deg=120,
                             width=160, height=160, near=0.05, far=50)
        scene = Scene(walls + occluders, [Material()], [light], cam)
        r = core.Renderer(scene, shadow_options=opts)
        ref = r.render(shadows="raytraced")
        res = r.render(shadows="shadow_map")
        s = _compare(f"cube_map_{eye[0]:+.0f}", res, ref)
        _check(s, s["fraction_differ"] <= 0.02, f"cube map: {100 * s['fraction_differ']:.2f}% differ")
        geometry = r.base_geometry
        mesh = np.where(res.triangle >= 0, geometry.mesh_id[np.maximum(res.triangle, 0)], -1)
        for w in range(6):
            on_wall = mesh == w
            if on_wall.sum() > 500:
                dark = (res.shadow[0] < 0.5) & on_wall
                dark_ref = (ref.shadow[0] < 0.5) & on_wall
                if dark.sum() > 50 and dark_ref.sum() > 50:
                    shadowed_walls.add(w)
    assert shadowed_walls == set(range(6)), f"walls with a shadow: {sorted(shadowed_walls)}"


def test_psm_agrees_with_ray_tracing_for_lights_in_front_beside_and_behind_the_camera():
    eye, fwd = np.array([5.0, -6.0, 4.5]), None
    base = simple_scene([], 160, 120)
    fwd = base.camera.forward
    side = np.cross(fwd, (0, 0, 1))
    lights = {
        "point in front": PointLight((0.5, 0.5, 3.0)),
        "point behind the camera": PointLight(eye - 2 * fwd + (0, 0, 1.0)),
        "point in the camera plane": PointLight(eye + 3 * side / np.linalg.norm(side)),
        "sun from the front": DirectionalLight(-fwd + (0, 0, -1.5)),
        "sun from behind": DirectionalLight(fwd + (0, 0, -1.5)),
        "sun parallel to the image plane": DirectionalLight(side + (0, 0, -0.8)),
    }
    kinds = set()
    for name, light in lights.items():
        scene = Scene(base.meshes, base.materials, [light], base.camera)
        r = core.Renderer(scene, shadow_options={"shadow_map_resolution": 1024})
        ref = r.render(shadows="raytraced")
        s = _compare(f"psm_{name.replace(' ', '_')}", r.render(shadows="psm"), ref)
        _check(s, s["fraction_differ"] <= 0.01, f"{name}: {100 * s['fraction_differ']:.2f}% differ")
        lm, _, _ = pictures.light_maps(scene, 0, "psm", r.shadow_options, r)
        kinds.add(" ".join(lm.notes[1:]).split(" (")[0].split(":")[0])
    # Every case of the paper occurred: point, inverted and directional in NDC.
    assert any("inverted" in k for k in kinds) and any("directional" in k for k in kinds) \
        and any(k.startswith("point light") for k in kinds), kinds


# --------------------------------------------------------------------------
# defined results in the corner cases
# --------------------------------------------------------------------------

TECHNIQUES = ("raytraced", "shadow_map", "psm")
SMALL = {"shadow_map_resolution": 512}


@pytest.mark.parametrize("technique", TECHNIQUES)
def test_an_empty_scene_is_all_lit(technique):
    cam = Camera.look_at((0, -5, 2), (0, 0, 0), width=32, height=24)
    scene = Scene([], [Material()], [PointLight((0, 0, 3)), DirectionalLight((0, 0, -1))], cam)
    res = core.render(scene, shadows=technique, shadow_options=SMALL)
    assert res.shadow.shape == (2, 24, 32) and np.all(res.shadow == 1)


@pytest.mark.parametrize("technique", TECHNIQUES)
def test_a_light_inside_a_closed_box_shadows_everything_outside(technique):
    scene = box_on_ground([PointLight((0.1, -0.05, 1.1), name="caged")],
                          Camera.look_at((4, -5, 4), (0, 0, 0.5), width=80, height=60),
                          ground_size=10.0, box_at=(0, 0, 1.0))
    res = core.render(scene, shadows=technique, shadow_options=SMALL)
    covered = res.alpha > 0
    assert np.all((res.shadow >= 0) & (res.shadow <= 1))
    # The box's outer faces see the light only from inside (n . l < 0) and the
    # ground is walled off: nothing the camera sees is lit.
    assert np.all(res.shadow[0][covered] == 0)


@pytest.mark.parametrize("technique", ("shadow_map", "psm"))
def test_a_light_exactly_on_a_surface(technique):
    # The light lies in the ground plane: the plane is edge-on to it (S = 0 by
    # n . l = 0) and the box's faces towards the light are lit.
    scene = box_on_ground([PointLight((0.0, 0.0, 0.0), name="on the ground")],
                          Camera.look_at((-4, -5, 4), (0.5, 0, 0.5), width=120, height=90),
                          ground_size=10.0, box_at=(1.5, 0, 0.5))
    r = core.Renderer(scene, shadow_options=SMALL)
    ref = r.render(shadows="raytraced")
    res = r.render(shadows=technique)
    covered = res.alpha > 0
    ground = covered & (res.triangle < 8)
    assert np.all(res.shadow[0][ground] == 0) and np.all(ref.shadow[0][ground] == 0)
    lit_faces = (ref.shadow[0] > 0.5) & covered
    assert lit_faces.sum() > 50
    s = _compare(f"on_surface_{technique}", res, ref)
    _check(s, s["fraction_differ"] <= 0.01, f"{100 * s['fraction_differ']:.2f}% differ")


@pytest.mark.parametrize("technique", ("shadow_map", "psm"))
def test_a_light_behind_the_camera(technique):
    base = simple_scene([], 160, 120)
    cam = base.camera
    light = SpotLight(cam.eye - 1.5 * cam.forward + (0, 0, 1.0), cam.forward + (0, 0, -0.3), cutoff_deg=40,
                      name="behind")
    scene = Scene(base.meshes, base.materials, [light, PointLight(cam.eye - 3 * cam.forward)], cam)
    r = core.Renderer(scene, shadow_options={"shadow_map_resolution": 1024})
    ref = r.render(shadows="raytraced")
    res = r.render(shadows=technique)
    assert np.all((res.shadow >= 0) & (res.shadow <= 1))
    s = _compare(f"behind_camera_{technique}", res, ref)
    _check(s, s["fraction_differ"] <= 0.01, f"{100 * s['fraction_differ']:.2f}% differ")


def test_psm_with_an_orthographic_camera_falls_back_to_the_standard_map_and_warns():
    scene = simple_scene([PointLight((1, -2, 4))], 64, 48)
    ortho = Camera(scene.camera.world_from_camera, projection="orthographic", ortho_height=8, width=64, height=48)
    scene = Scene(scene.meshes, scene.materials, scene.lights, ortho)
    r = core.Renderer(scene, shadow_options=SMALL)
    with pytest.warns(psm.PSMWarning, match="orthographic camera"):
        a = r.shadow("psm")
    assert np.array_equal(a, r.shadow("shadow_map"))


# --------------------------------------------------------------------------
# lights, options, filtering
# --------------------------------------------------------------------------

@pytest.mark.parametrize("technique", TECHNIQUES)
def test_each_light_gets_its_own_shadow_term(technique):
    a = PointLight((3.0, -1.0, 3.0), name="right")
    b = DirectionalLight((0.6, 0.5, -1.0), name="sun")
    both = simple_scene([a, b], 120, 90)
    res = core.render(both, shadows=technique, shadow_options={"shadow_map_resolution": 1024})
    covered = res.alpha > 0
    masks = res.shadow < 0.5
    assert (masks[0] != masks[1])[covered].mean() > 0.05, "the two lights cast the same shadows"
    for i, light in enumerate((a, b)):
        alone = core.render(simple_scene([light], 120, 90), shadows=technique,
                            shadow_options={"shadow_map_resolution": 1024})
        assert np.array_equal(res.shadow[i], alone.shadow[0])


def test_pcf_gives_fractions_at_shadow_edges_and_the_same_shadows_otherwise():
    scene = simple_scene([DirectionalLight((0.5, -0.6, -1.0))], 120, 90)
    hard = core.render(scene, shadows="shadow_map", shadow_options={"shadow_map_resolution": 256})
    soft = core.render(scene, shadows="shadow_map", shadow_options={"shadow_map_resolution": 256, "shadow_pcf": 5})
    covered = soft.alpha > 0
    frac = (soft.shadow[0] > 0) & (soft.shadow[0] < 1)
    assert np.all((soft.shadow >= 0) & (soft.shadow <= 1))
    assert frac.sum() > 50                                  # soft edges exist ...
    assert frac.sum() < 0.1 * covered.sum()                 # ... and only at edges, not as noise
    assert np.all(np.isin(hard.shadow, (0.0, 1.0)))         # a single test is binary
    assert score(soft, hard)["fraction_differ"] < 0.02


def test_a_wide_spot_cone_uses_the_cube_map():
    spot = SpotLight((0.0, -1.0, 3.0), (0.1, 0.2, -1.0), cutoff_deg=75, name="wide")
    scene = simple_scene([spot], 96, 72)
    r = core.Renderer(scene, shadow_options=SMALL)
    lm, _, _ = pictures.light_maps(scene, 0, "shadow_map", SMALL, r)
    assert lm.kind == "cube" and "cube map instead" in " ".join(lm.notes)
    s = score(r.render(shadows="shadow_map"), r.render(shadows="raytraced"))
    assert s["fraction_differ"] < 0.03


@pytest.mark.parametrize("key, value, match", [
    ("shadow_pcf", 2, "shadow_pcf: must be odd"),
    ("shadow_pcf", 0, "shadow_pcf: must be in"),
    ("shadow_map_resolution", 8, "shadow_map_resolution: must be in"),
    ("shadow_map_resolution", "big", "shadow_map_resolution: must be an integer"),
    ("shadow_bias_slope", -1, "shadow_bias_slope"),
    ("psm_resolution", 3.5, "psm_resolution: must be an integer"),
])
def test_bad_options_name_the_field(key, value, match):
    scene = simple_scene([PointLight((1, 1, 3))], 16, 12)
    technique = "psm" if key.startswith("psm") else "shadow_map"
    with pytest.raises(ValueError, match=match):
        core.render(scene, shadows=technique, shadow_options={key: value})


def test_bias_is_needed_and_sufficient():
    # Without any bias a lit plane shadows itself (acne, slide 81's "epsilon
    # thresholds"); with the defaults it does not.
    gv, gt = prim.plane(10.0, 2)
    cam = Camera.look_at((0, -6, 3), (0, 0, 0), width=80, height=60)
    scene = Scene([Mesh(gv, gt)], [Material()], [SpotLight((1, -1, 4), (-0.1, 0.2, -1.0), cutoff_deg=50)], cam)
    r = core.Renderer(scene)
    lit = reach(scene, r.surface())[0]
    good = r.shadow("shadow_map")[0]
    assert np.all(good[lit] == 1)
    no_bias = {"shadow_bias_constant": 0, "shadow_bias_slope": 0}
    acne = core.Renderer(scene, shadow_options=no_bias).shadow("shadow_map")[0]
    assert (acne[lit] < 1).mean() > 0.05


def test_pictures_of_the_maps():
    scene = simple_scene([PointLight((1, -1, 3)), SpotLight((-3, -2.5, 4), (0.5, 0.35, -0.8), cutoff_deg=45)], 64, 48)
    r = core.Renderer(scene, shadow_options={"shadow_map_resolution": 256})
    cube = pictures.shadow_map_depth(scene, 0, renderer=r, size=64)
    spot = pictures.shadow_map_depth(scene, 1, "psm", renderer=r, size=64)
    assert cube.shape[0] >= 2 * 64 and cube.shape[1] >= 3 * 64 and cube.dtype == np.float32
    assert spot.shape[0] >= 64 and np.all(np.isfinite(spot))
    img, stats = pictures.texel_footprint(scene, 1, "shadow_map", renderer=r)
    assert img.shape[0] >= 48 and stats["median"] >= 1.0 / 1.0 - 1e-9
    m = pictures.mismatch(r.render(shadows="shadow_map"), r.render(shadows="raytraced"))
    assert m.image.shape == (48, 64, 3)


def test_closed_meshes_rasterize_only_their_faces_towards_the_light(monkeypatch):
    # Leaving out the faces of closed meshes turned away from the light must
    # not change a single shadow -- also for a mesh wound inside out.
    bv, bt = prim.box((0.8, 0.8, 0.8))
    inside_out = Mesh(bv, bt[:, [0, 2, 1]], transform=prim.translate_scale((-1.5, 1.0, 0.6)), name="inside out")
    scene = simple_scene([PointLight((2.0, -1.5, 3.0)), DirectionalLight((0.5, -0.6, -1.0))], 120, 90)
    scene = Scene(scene.meshes + [inside_out], scene.materials, scene.lights, scene.camera)
    r = core.Renderer(scene, shadow_options={"shadow_map_resolution": 512})
    geometry = r.base_geometry
    state = r.shadow_state()
    orientation = state.closed_orientation()
    for light in scene.lights:
        assert len(sm.caster_triangles(geometry, light, orientation)) < 0.7 * geometry.valid.sum()
    assert list(orientation) == [0, 1, 1, -1]      # ground open, inside-out box -1
    culled = {t: r.shadow(t).copy() for t in ("shadow_map", "psm")}
    unculled = core.shadows.ShadowState(scene, geometry, r.surface())
    monkeypatch.setattr(unculled, "closed_orientation", lambda: np.zeros(4, dtype=np.int64))
    for t, s in culled.items():
        assert np.array_equal(s, core.shadows.compute(t, scene, geometry, r.surface(), r.shadow_options,
                                                      state=unculled)), t


PROGRESS = {"raytraced": "Ray traced: ", "shadow_map": "Shadow map: ", "psm": "Perspective shadow map: "}


@pytest.mark.parametrize("technique", TECHNIQUES)
def test_progress_is_reported_per_light_and_can_cancel(technique):
    lights = [PointLight((2.0, -1.5, 3.0), name="first"), DirectionalLight((0.5, -0.6, -1.0), name="second")]
    scene = simple_scene(lights, 48, 36)
    messages = []

    def record(fraction, message):
        assert 0.0 <= fraction <= 1.0
        messages.append(message)

    core.render(scene, shadows=technique, shadow_options=SMALL, progress=record)
    ours = [m for m in messages if m.startswith(PROGRESS[technique])]
    assert any("first" in m for m in ours) and any("second" in m for m in ours), messages
    seen = []

    def cancel(fraction, message):
        seen.append(message)
        if message.startswith(PROGRESS[technique]) and "second" in message:
            raise core.Cancelled()

    with pytest.raises(core.Cancelled):
        core.render(scene, shadows=technique, shadow_options=SMALL, progress=cancel)
    assert not any(m.startswith("shading") for m in seen)     # stopped inside the shadow pass


@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
def test_lookup_terms_match_the_projection_and_the_receiver_planes(projection):
    # u, v from the homogeneous clip_from_space; the depth slope by stepping one texel
    # along the receiver's plane; tan(theta) from the world normal and the light direction.
    rng = np.random.default_rng(9)
    res = 512
    if projection == "perspective":
        m = sm.DepthMap(view_from_world((0.5, -1.0, 6.0), (0.1, 0.2, -1.0)), "perspective", res, 0.1, 50.0,
                        tan_half=0.8)
    else:
        m = sm.DepthMap(view_from_world((0.0, 0.0, 8.0), (0.3, -0.2, -1.0)), "orthographic", res, -5.0, 30.0,
                        half=4.0)
    p = rng.uniform([-2, -2, -1], [2, 2, 1], (400, 3))
    n = rng.normal(size=(400, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    u, v, order, front, gu, gv, tan = m.lookup_terms(p.T, n.T)
    h = np.concatenate([p, np.ones((400, 1))], 1) @ m.clip_from_space.T
    np.testing.assert_allclose(u, (h[:, 0] / h[:, 3] + 1) * res / 2, rtol=1e-10)
    np.testing.assert_allclose(v, (1 - h[:, 1] / h[:, 3]) * res / 2, rtol=1e-10)
    view = np.concatenate([p, np.ones((400, 1))], 1) @ m.view_from_space.T
    np.testing.assert_allclose(order, -view[:, 2], rtol=1e-12)
    assert front.all()
    # A step to the right in the map: the point of the receiver's plane that projects there.
    r = m.view_from_space[:3, :3]
    nv = n @ r.T
    if projection == "perspective":
        a, b = view[:, 0] / -view[:, 2], view[:, 1] / -view[:, 2]
        step = 2 * m.tan_half / res
        eps = 1e-3                                   # of a texel: a central difference, the derivative

        def depth_at(da, db):
            ray = np.stack([a + da, b + db, -np.ones(400)], 1)
            return np.einsum("ij,ij->i", nv, view[:, :3]) / np.einsum("ij,ij->i", nv, ray)
        d = eps * step
        expect_gu = np.abs(depth_at(d, 0) - depth_at(-d, 0)) / (2 * eps)
        expect_gv = np.abs(depth_at(0, d) - depth_at(0, -d)) / (2 * eps)
    else:
        step = 2 * m.half / res
        expect_gu, expect_gv = np.abs(nv[:, 0] / nv[:, 2]) * step, np.abs(nv[:, 1] / nv[:, 2]) * step
    steep = np.abs(nv[:, 2]) > 0.2
    np.testing.assert_allclose(gu[steep], expect_gu[steep], rtol=1e-4)
    np.testing.assert_allclose(gv[steep], expect_gv[steep], rtol=1e-4)
    to_light = (m.eye - p) if projection == "perspective" else np.broadcast_to(-m.forward, p.shape)
    to_light = to_light / np.linalg.norm(to_light, axis=1, keepdims=True)
    cos = np.abs(np.einsum("ij,ij->i", n, to_light))
    np.testing.assert_allclose(tan, np.tan(np.arccos(cos)), rtol=1e-7)


@pytest.mark.parametrize("technique", ("shadow_map", "psm"))
@pytest.mark.parametrize("pcf", (1, 5))
@pytest.mark.parametrize("sparse", (True, False))
def test_maps_rendered_only_where_read_give_the_shadows_of_whole_maps(technique, pcf, sparse, monkeypatch):
    # The accelerator (core.shadows.sparse_maps) renders a map only at the texels some
    # lookup reads (sparse), or, when they are many, whole but only in their tiles;
    # either way the lookups must see exactly what the plain algorithm's whole maps
    # give them, while texels nobody reads stay empty.
    monkeypatch.setattr(sparse_maps, "SPARSE_FRACTION", 1.0 if sparse else 0.0)
    lights = [SpotLight((-3.0, -2.5, 4.0), (0.5, 0.35, -0.8), cutoff_deg=45, name="spot"),
              DirectionalLight((0.5, -0.6, -1.0), name="sun"), PointLight((0.5, -1.0, 2.5), name="point")]
    scene = simple_scene(lights, width=160, height=120)
    r = core.Renderer(scene)
    geometry, surface = r.base_geometry, r.surface()
    opts = {"shadow_map_resolution": 512, "shadow_pcf": pcf}
    got = core.shadows.compute(technique, scene, geometry, surface, opts)
    plain = core.shadows.compute(technique, scene, geometry, surface, dict(opts, shadow_map_render="whole"))
    assert np.array_equal(got, plain)
    o = sm.read_options(opts)
    state = r.shadow_state()
    reached = state.reach()
    orientation = state.closed_orientation()
    for i, light in enumerate(lights):
        idx = np.nonzero(reached[i])[0]
        # The samples as core.shadows.compute gives them (moved by the terminator offset).
        samples = core.shadows.reached_samples(surface, reached[i], state.smooth(), light, 0.1)
        args = (light, geometry, samples.position, samples.normal, o, orientation)
        if technique == "psm":
            args = (light, surface.camera) + args[1:]
            whole = psm.prepare_light(*args)
            lm, casters = psm.maps_and_casters(*args)
        else:
            whole = sm.prepare_light(*args)
            lm, casters = sm.light_maps(*args[:-1]), sm.world_casters(geometry, light, orientation)
        expected = whole.visibility(o["pcf"], o["bias_slope"])
        assert 0.05 < (expected < 0.5).mean() < 0.95            # shadows to get right
        assert np.array_equal(got[i, idx], expected), light.name
        kept_maps = []
        assert np.array_equal(sparse_maps.shadow(lm, casters, o["pcf"], o["bias_slope"], keep=kept_maps),
                              expected), light.name
        drawn = sum(np.isfinite(m.z_ndc).sum() for m in whole.maps)
        assert kept_maps and all(isinstance(m, sparse_maps.SparseDepth) == sparse for m in kept_maps)
        kept = sum(np.isfinite(m.order if sparse else m.z_ndc).sum() for m in kept_maps)
        # (The camera sees most of this small scene, so most of each map is read; a dense
        # map skips only triangles away from every read tile, and here there are none.)
        assert kept < 0.95 * drawn if sparse else kept <= drawn, (light.name, kept, drawn)


def test_a_fitted_orthographic_map_looks_up_from_the_fits_axes_as_from_the_points():
    # orthographic_fit hands the receivers' light-axis coordinates to the lookups,
    # which then skip re-projecting the points: the same terms either way.
    rng = np.random.default_rng(4)
    p = rng.uniform([-3, -2, 0], [3, 2, 1.5], (70000, 3))       # more than one block of lookups
    n = rng.normal(size=(70000, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    p, n, casters = p.T, n.T, p[:100]                           # samples as (3, K) rows
    axes = np.empty((3, p.shape[1]))
    m = sm.orthographic_fit((0.3, -0.4, -1.0), p, casters, 1024, 3, axes=axes)
    r = m.view_from_space[:3, :3]
    np.testing.assert_allclose(axes, r @ p, rtol=0, atol=1e-12)
    a = m.lookup_terms(p, n)
    b = m.lookup_terms(p, n, axes)
    for x, y in zip(a, b):
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-9)
    # And through LightMaps: the same S with and without the fit's axes.
    lm = sm.LightMaps(DirectionalLight((0.3, -0.4, -1.0)), [m], "orthographic", p, n, np.zeros(p.shape[1], np.int64),
                      1e-3)
    m.z_ndc = np.full(1024 * 1024, np.inf)
    m.z_ndc[rng.integers(0, 1024 * 1024, 300000)] = rng.uniform(-1, 1, 300000)
    without = lm.visibility(3, 1.0)
    lm.axes = axes
    with_axes = lm.visibility(3, 1.0)
    assert 0.2 < without.mean() < 0.9
    assert np.abs(with_axes - without).max() <= 1 / 9 + 1e-6 and (with_axes != without).mean() < 1e-3


@pytest.mark.parametrize("pcf", (1, 3))
def test_samples_at_and_beyond_a_maps_edges_read_a_sparse_map_as_a_whole_one(pcf, monkeypatch):
    # Lookups whose taps leave the map (samples outside the frustum, behind the light,
    # on the border rows and columns, NaN) take the masked path through a map rendered
    # at some texels only: each in-map tap must find its own texel's depth.
    rng = np.random.default_rng(pcf)
    eye, res = np.array([0.0, 0.0, 5.0]), 128
    m = sm.DepthMap(view_from_world(eye, (0.0, 0.0, -1.0)), "perspective", res, 0.5, 20.0, tan_half=0.8)
    corners = rng.uniform([-2.5, -2.5, 0.5], [2.5, 2.5, 3.0], (400, 1, 3)) + rng.normal(0, 0.3, (400, 3, 3))
    casters = sm.Casters(np.concatenate([corners.reshape(-1, 3), np.ones((1200, 1))], axis=1),
                         np.arange(1200).reshape(400, 3))
    points = rng.uniform([-4.0, -4.0, -1.0], [4.0, 4.0, 5.6], (6000, 3))   # some outside, some behind
    points[:5] = np.nan
    normals = rng.normal(size=(6000, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    points, normals = points.T, normals.T                       # (3, K) rows
    u, v, _, front = m.project(points)
    lm = sm.LightMaps(SpotLight(eye, (0, 0, -1)), [m], "perspective", points, normals,
                      np.zeros(points.shape[1], np.int64), 1e-3)
    expected = m.render(casters) and lm.visibility(pcf)
    inside = front & (u >= 0) & (u < res) & (v >= 0) & (v < res)
    assert 0.3 < inside.mean() < 0.8 and (~front).sum() > 100                # both paths' samples
    border = inside & ((np.floor(u) < pcf // 2 + 1) | (np.floor(u) >= res - pcf // 2 - 1))
    assert border.sum() > 10
    assert 0.1 < (expected[inside] < 1).mean() < 0.9                         # shadows to get right
    assert np.all(expected[~front & np.isfinite(u)] == 1)                    # nothing behind: lit
    monkeypatch.setattr(sparse_maps, "SPARSE_FRACTION", 1.0)
    kept = []
    got = sparse_maps.shadow(lm, casters, pcf, keep=kept)
    assert isinstance(kept[0], sparse_maps.SparseDepth) and len(kept[0].texels) < res * res
    np.testing.assert_array_equal(got, expected)


def test_a_map_rendered_at_some_texels_holds_nothing_at_the_others():
    # SparseDepth.stored: the depth of the whole map at the texels it was rendered
    # at, +inf (empty) everywhere else; depth_image shows the same.
    rng = np.random.default_rng(7)
    m = sm.DepthMap(view_from_world((0.0, 0.0, 5.0), (0.0, 0.0, -1.0)), "perspective", 64, 0.5, 20.0, tan_half=0.8)
    corners = rng.uniform([-3, -3, 0], [3, 3, 2], (200, 1, 3)) + rng.normal(0, 0.4, (200, 3, 3))
    casters = sm.Casters(np.concatenate([corners.reshape(-1, 3), np.ones((600, 1))], axis=1),
                         np.arange(600).reshape(200, 3))
    whole = m.render(casters).stored(np.arange(64 * 64))
    mask = rng.random((64, 64)) < 0.1
    sparse = sparse_maps.SparseDepth(m, casters, core.raster.Texels(mask, 64, 64))
    got = sparse.stored(np.arange(64 * 64))
    assert np.isfinite(whole[mask.ravel()]).mean() > 0.5
    np.testing.assert_array_equal(got[mask.ravel()], whole[mask.ravel()])
    assert np.all(got[~mask.ravel()] == np.inf)
    image = sparse.depth_image()
    np.testing.assert_array_equal(np.isfinite(image), mask & np.isfinite(whole.reshape(64, 64)))
