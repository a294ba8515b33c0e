"""Shadow volumes of lights with a size: K hard volumes from points on the light, averaged.

Against two references: the ray tracer's hard rays towards the very same K
points, weighted the same way (the volumes must give that S, up to the
volume/ray agreement of tests/test_shadow_volumes.py on closed meshes), and
the converged ray-traced soft shadow (256 rays per sample), which the
volumes approach as K grows.
"""

import numpy as np
import pytest
from scenes import camera
from test_shadow_volumes import AGREEMENT, closed_scene

import core
from core.scene import SceneError
from core.shadows import light_samples, raytrace, volume
from core.shadows.reach import reached_samples

pytestmark = pytest.mark.filterwarnings("ignore::core.shadows.silhouette.ShadowVolumeWarning")

SQUARE = core.AreaLight((1.5, -2.0, 3.0), (-0.3, 0.4, -1), shape="square", size=1.2, intensity=20, name="square")
DISK = core.AreaLight((-1.0, -2.0, 3.0), (0.3, 0.4, -1), shape="disk", size=1.2, intensity=20, name="disk")
BALL = core.PointLight((2.0, -2.5, 3.5), radius=0.5, name="ball")
SPOT = core.SpotLight((-3.0, -2.0, 4.0), (0.6, 0.4, -0.7), cutoff_deg=60, radius=0.4, name="spot")
SUN = core.DirectionalLight((0.35, 0.25, -1.0), angle_deg=12, name="sun")
CAMERA = camera((4.5, -6.0, 3.6), (0, 0, 0.3), 120, 90)


def _occluders(renderer):
    if raytrace.has_embree():
        return renderer.shadow_state().embree()
    return raytrace.NumpyOccluders(renderer.base_geometry)


@pytest.mark.parametrize("light", [SQUARE, DISK, BALL, SPOT, SUN], ids=lambda lt: lt.name)
def test_k_volumes_equal_the_rays_towards_the_same_k_points(light):
    k = 8
    scene = closed_scene([light], CAMERA)
    r = core.Renderer(scene)
    surf, g, state = r.surface(), r.base_geometry, r.shadow_state()
    samples = reached_samples(surf, state.reach()[0])
    counter = volume.VolumeCounter(g, surf, volume._options({}), state.topology())
    kept = []
    s_volume = volume.sampled_visibility(counter, light, samples, k, keep=kept)
    np.testing.assert_array_equal(r.shadow("shadow_volume")[0][samples.index], s_volume)   # the technique's S
    points, counts = kept[0]
    magnitude = raytrace.triangle_magnitude(g, surf.tri)[samples.index]
    occluders = _occluders(r)
    lit, total = np.zeros(len(samples)), np.zeros(len(samples))
    for i, hard in enumerate(points.lights):
        w = volume.sample_weight(points, i, samples.position, samples.normal)
        v = raytrace.visibility(hard, g, samples.position, samples.normal, magnitude, occluders, facing=True)
        lit += w * v
        total += w
        built = [c for j, c in counts if j == i]
        if not (w > 0).any():
            assert not built, f"point {i} is seen by no sample and builds no volume"
            continue
        # The depths shared by the light's points give each point's own counts where it weighs.
        own = counter.count(counter.volume(hard), hard)
        np.testing.assert_array_equal(own[samples.index][w > 0], built[0][samples.index][w > 0])
        # Each point's hard volume against its hard rays, where the point counts.
        agree = ((built[0][samples.index] == 0) == (v > 0.5))[w > 0].mean()
        assert agree >= AGREEMENT, (i, agree)
    s_rays = np.where(total > 0, lit / np.where(total > 0, total, 1.0), 1.0)
    diff = np.abs(s_volume - s_rays)
    assert ((s_rays > 0.05) & (s_rays < 0.95)).sum() > 30, "the scene has a penumbra"
    # The same S wherever every hard test agrees: a sample is off only where one of its K does not.
    assert (diff < 1e-6).mean() >= 1 - k * (1 - AGREEMENT), (diff < 1e-6).mean()
    assert diff.mean() < 1e-3, diff.mean()


def test_the_volumes_approach_the_converged_reference_as_k_grows():
    lights = [SQUARE, BALL, SUN]
    scene = closed_scene(lights, CAMERA)
    r = core.Renderer(scene)
    rays = {"soft_shadow_rays": raytrace.CONVERGED_SOFT_SHADOW_RAYS}
    reference, _ = core.shadows.soft_shadows(scene, r.base_geometry, r.surface(), rays, r.shadow_state())
    reached = r.shadow_state().reach()
    penumbra = (reference > 0.02) & (reference < 0.98) & reached
    errors = []
    for k in (4, 16, 64):
        s = core.Renderer(scene, shadow_options={"volume_light_samples": k}).shadow("shadow_volume")
        errors.append([np.abs(s[i] - reference[i])[penumbra[i]].mean() for i in range(len(lights))])
    errors = np.array(errors)
    print(errors)
    assert np.all(errors[1] < errors[0]) and np.all(errors[2] < errors[1]), errors
    assert np.all(errors[2] < 0.03), errors            # 64 points: within the reference's own noise, nearly


def test_hard_lights_ignore_the_option_and_one_point_is_the_centre():
    hard = [core.PointLight(BALL.position, name="ball"), core.DirectionalLight(SUN.direction, name="sun"),
            core.SpotLight(SPOT.position, SPOT.direction, cutoff_deg=60, name="spot")]
    base = core.Renderer(closed_scene(hard, CAMERA)).shadow("shadow_volume")
    for k in (1, 8, 64):
        s = core.Renderer(closed_scene(hard, CAMERA), shadow_options={"volume_light_samples": k}).shadow(
            "shadow_volume")
        np.testing.assert_array_equal(s, base)
    one = core.Renderer(closed_scene([BALL, SUN, SPOT], CAMERA), shadow_options={"volume_light_samples": 1})
    np.testing.assert_array_equal(one.shadow("shadow_volume"), base)
    eight = core.Renderer(closed_scene([BALL, SUN, SPOT], CAMERA)).shadow("shadow_volume")
    assert all(((eight[i] > 0.05) & (eight[i] < 0.95)).any() for i in range(3))     # the default K softens


def test_the_points_are_the_ray_tracers_pattern_where_it_carries_over():
    k = 8
    pts = volume.light_points(SQUARE, k)
    np.testing.assert_array_equal(pts.points, light_samples.area_points(SQUARE, light_samples.lattice(k)))
    assert np.allclose(np.abs((pts.points - SQUARE.position[:, None]).T @ SQUARE.axis_x), 0.6 * np.abs(
        2 * light_samples.lattice(k)[0] - 1))
    sun = volume.light_points(SUN, k)
    to_sun = -SUN.direction
    assert np.all(sun.directions.T @ to_sun >= np.cos(np.radians(6.0)) - 1e-12)
    for i, light in enumerate(sun.lights):
        assert light.is_hard and np.allclose(light.direction, -sun.directions[:, i])
    ball = volume.light_points(BALL, k)
    np.testing.assert_allclose(np.linalg.norm(ball.points - BALL.position[:, None], axis=0), BALL.radius)
    np.testing.assert_allclose(ball.normals.sum(axis=1), 0.0, atol=0.2)        # spread over the whole sphere
    assert [p.is_hard for p in ball.lights] == [True] * k
    centre = volume.light_points(DISK, 1)
    np.testing.assert_array_equal(centre.points[:, 0], DISK.position)
    with pytest.raises(ValueError, match="no size"):
        volume.light_points(core.PointLight((0, 0, 1)), 4)


def test_points_no_sample_sees_build_no_volume():
    """A sphere light above everything: its upper points face away from every sample."""
    light = core.PointLight((0.0, 0.0, 4.0), radius=0.5, name="high")
    scene = closed_scene([light], CAMERA)
    r = core.Renderer(scene)
    surf, state = r.surface(), r.shadow_state()
    samples = reached_samples(surf, state.reach()[0])
    counter = volume.VolumeCounter(r.base_geometry, surf, volume._options({}), state.topology())
    kept = []
    volume.sampled_visibility(counter, light, samples, 16, keep=kept)
    built = [i for i, _ in kept[0][1]]
    up = kept[0][0].normals[2]
    assert 0 < len(built) < 16
    assert all(up[i] < 0.9 for i in built) and any(up[i] > 0.9 for i in range(16) if i not in built)


@pytest.mark.parametrize("value", [0, 257, 1.5, "8", None])
def test_the_option_is_validated(value):
    with pytest.raises(SceneError, match="volume_light_samples"):
        core.Renderer(closed_scene([BALL], CAMERA), shadow_options={"volume_light_samples": value}).shadow(
            "shadow_volume")
