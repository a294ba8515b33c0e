"""Soft shadows from shadow maps (core.shadows.pcss): PCF scaled by the light's size and PCSS.

Scored against the converged ray-traced reference (core.shadows.soft_shadows with 256 rays per
sample, whose own standard error is at most about 1/32 and whose actual error is several times
lower): the mean absolute error of S over the samples the light reaches, the fraction of them
that differ by more than 0.1, and the mean error over the reference's penumbra
(0.02 < S_ref < 0.98).  The bounds were set from measured figures with a margin (the figures
are in docs/shadows.md): PCSS must be clearly better than today's hard PCF.

Contact hardening: the penumbra of a post widens with the distance from its base, in the
reference and in PCSS (and not in the fixed-width pcf_sized).
"""

import numpy as np
import pytest

import core
from core.scene import SceneError
from core.shadows import pcss
from core.shadows import shadow_map as sm
from tests.scenes import box, box_on_ground, camera, ground

pytest.importorskip("embreex")

CAM = camera((0, -6, 5), (0, 0, 0), 160, 120)
LIGHTS = {
    "area": lambda: core.AreaLight((0.5, -0.3, 3), (0, 0, -1), shape="square", size=1.6, name="area"),
    "point": lambda: core.PointLight((1, -1, 3), radius=0.3, name="point"),
    "sun": lambda: core.DirectionalLight((-0.4, 0.3, -1), angle_deg=10, name="sun"),
}
REFERENCE = {"soft_shadow_rays": core.shadows.raytrace.CONVERGED_SOFT_SHADOW_RAYS}


def post_on_ground(lights, cam=CAM):
    """A thin post (0.2 x 0.2 x 1.5) standing on the ground: the contact-hardening case."""
    return core.Scene([ground(6.0, 2), box((0.2, 0.2, 1.5), (0, 0, 0.75), name="post")], [core.Material()],
                      list(lights), cam)


SCENES = {"box": lambda light: box_on_ground([light], CAM), "post": lambda light: post_on_ground([light])}
_REFERENCES = {}


def reference(scene_name, light_name):
    """(scene, ray-traced S (K,) of the reached samples, reached (K,) bool), cached per case."""
    key = (scene_name, light_name)
    if key not in _REFERENCES:
        scene = SCENES[scene_name](LIGHTS[light_name]())
        r = core.Renderer(scene)
        s, _ = core.shadows.soft_shadows(scene, r.base_geometry, r.surface(), REFERENCE)
        reach = r.shadow_state().reach()[0]
        _REFERENCES[key] = (scene, s[0], reach)
    return _REFERENCES[key]


def scores(scene_name, light_name, technique, options):
    """(mean |dS|, fraction |dS| > 0.1, mean |dS| over the reference's penumbra)."""
    scene, ref, reach = reference(scene_name, light_name)
    s = np.asarray(core.Renderer(scene, shadow_options=options).shadow(technique))[0]
    d = np.abs(s[reach] - ref[reach])
    pen = (ref[reach] > 0.02) & (ref[reach] < 0.98)
    assert pen.sum() > 40, "the case must show a penumbra"
    return float(d.mean()), float(np.mean(d > 0.1)), float(d[pen].mean())


@pytest.mark.parametrize("technique", ["shadow_map", "psm"])
@pytest.mark.parametrize("scene_name", list(SCENES))
@pytest.mark.parametrize("light_name", list(LIGHTS))
def test_pcss_is_close_to_the_ray_traced_penumbra_and_far_better_than_hard_pcf(light_name, scene_name, technique):
    mae, over, pen = scores(scene_name, light_name, technique, {"shadow_filter": "pcss"})
    mae_pcf, over_pcf, pen_pcf = scores(scene_name, light_name, technique, {"shadow_filter": "pcf"})
    # Measured: PCSS 0.0002 to 0.0045 (all reached samples), 0.030 to 0.051 (penumbra); PCF 0.0014
    # to 0.047 and 0.15 to 0.23.
    assert mae < 0.008 and over < 0.012 and pen < 0.075, (mae, over, pen)
    assert mae < 0.6 * mae_pcf and pen < 0.4 * pen_pcf, (mae, mae_pcf, pen, pen_pcf)


@pytest.mark.parametrize("light_name", list(LIGHTS))
def test_pcf_sized_softens_but_less_well_than_pcss(light_name):
    mae, _, pen = scores("box", light_name, "shadow_map", {"shadow_filter": "pcf_sized"})
    _, _, pen_pcf = scores("box", light_name, "shadow_map", {"shadow_filter": "pcf"})
    _, _, pen_pcss = scores("box", light_name, "shadow_map", {"shadow_filter": "pcss"})
    # Measured penumbra errors: pcf_sized 0.034 to 0.13, between PCSS (0.03 to 0.04) and PCF (0.22 to 0.23).
    assert pen < 0.75 * pen_pcf and pen < 0.2 and pen_pcss <= pen * 1.2, (pen, pen_pcf, pen_pcss)


# --------------------------------------------------------------------------
# contact hardening
# --------------------------------------------------------------------------

TOP = camera((1.2, 0, 5.5), (1.2, 0, 0), 200, 160, fov_deg=40, up=(0, 1, 0))


def _penumbra_widths(s, surface, bins):
    """Width (world units, both sides together) of the 0.1 < S < 0.9 band of the post's shadow on the
    ground, per bin of x: the band's area / the bin's length."""
    p = surface.position
    on_ground = np.abs(p[2]) < 1e-6
    # Ground area per sample of the top-down camera: a unit square's share of the samples.
    area = 1.0 / np.count_nonzero(on_ground & (np.abs(p[0] - 1.2) < 0.5) & (np.abs(p[1]) < 0.5))
    band = on_ground & (s > 0.1) & (s < 0.9) & (np.abs(p[1]) < 0.8)
    widths = []
    for a, b in bins:
        widths.append(np.count_nonzero(band & (p[0] >= a) & (p[0] < b)) * area / (b - a))
    return np.array(widths)


BINS = [(0.25, 0.55), (0.9, 1.2), (1.55, 1.85)]


@pytest.mark.parametrize("technique", ["shadow_map", "psm"])
@pytest.mark.parametrize("light", ["point", "area"])
def test_contact_hardening_penumbra_grows_with_distance_from_the_post_base(light, technique):
    lt = (core.PointLight((-2, 0, 3), radius=0.3, name="point") if light == "point"
          else core.AreaLight((-2, 0, 3), (0.6, 0, -1), shape="disk", size=0.6, name="area"))
    scene = post_on_ground([lt], TOP)
    r = core.Renderer(scene)
    ref, _ = core.shadows.soft_shadows(scene, r.base_geometry, r.surface(), REFERENCE)
    w_ref = _penumbra_widths(ref[0], r.surface(), BINS)
    w_pcss = _penumbra_widths(np.asarray(core.Renderer(scene).shadow(technique))[0], r.surface(), BINS)
    w_sized = _penumbra_widths(np.asarray(core.Renderer(scene, shadow_options={"shadow_filter": "pcf_sized"})
                                          .shadow(technique))[0], r.surface(), BINS)
    assert np.all(np.diff(w_ref) > 0) and w_ref[-1] > 2.5 * w_ref[0], w_ref
    assert np.all(np.diff(w_pcss) > 0) and w_pcss[-1] > 2.5 * w_pcss[0], (w_pcss, w_ref)
    assert np.all(np.abs(w_pcss - w_ref) <= 0.45 * w_ref + 0.01), (w_pcss, w_ref)
    # A fixed-width filter does not harden at the contact: its band is as wide near the base.
    assert w_sized[0] > 1.5 * w_pcss[0], (w_sized, w_pcss)


# --------------------------------------------------------------------------
# the machinery: exact shortcuts, sparse rendering, determinism, options, hard lights
# --------------------------------------------------------------------------

def _s(scene, options=None, technique="shadow_map"):
    return np.asarray(core.Renderer(scene, shadow_options=options).shadow(technique))


@pytest.mark.parametrize("light_name", list(LIGHTS))
def test_rendering_only_the_tiles_the_regions_reach_gives_the_same_s_as_the_whole_map(light_name):
    scene = box_on_ground([LIGHTS[light_name]()], CAM)
    for f in ("pcss", "pcf_sized"):
        a = _s(scene, {"shadow_filter": f})
        b = _s(scene, {"shadow_filter": f, "shadow_map_render": "whole"})
        assert np.array_equal(a, b), f


def test_the_rendered_tiles_cover_every_region_and_skip_the_rest(monkeypatch):
    """A narrow spot's samples reach a part of the map: fewer tiles, still every tap's texel."""
    light = core.SpotLight((1, -1, 3), (-0.3, 0.3, -1), cutoff_deg=50, radius=0.05, name="spot")
    scene = box_on_ground([light], CAM)
    seen = []
    original = pcss.region_tiles

    def spy(*args):
        tiles = original(*args)
        seen.append(tiles)
        return tiles
    monkeypatch.setattr(pcss, "region_tiles", spy)
    a = _s(scene, {"shadow_map_resolution": 512})
    assert seen and seen[0] is not None and 0.0 < seen[0].mask.mean() < 0.8
    b = _s(scene, {"shadow_map_resolution": 512, "shadow_map_render": "whole"})
    assert np.array_equal(a, b)


@pytest.mark.parametrize("light_name", list(LIGHTS))
def test_the_pyramid_shortcuts_are_exact(light_name, monkeypatch):
    """Without the lit and umbra shortcuts (every sample runs its taps) S is the same to the bit."""
    scene = box_on_ground([LIGHTS[light_name]()], CAM)
    for technique in ("shadow_map", "psm"):
        a = _s(scene, technique=technique)
        with monkeypatch.context() as mp:
            mp.setattr(pcss, "SHORTCUTS", False)
            b = _s(scene, technique=technique)
        assert np.array_equal(a, b), technique
        assert np.mean((a > 0) & (a < 1)) > 0.005, "a penumbra to compare"


def test_narrowing_the_search_keeps_every_blocker(monkeypatch):
    """A tilted area light over a large ground: the scene-wide bound D_min is poor (the ground
    crosses the light's plane), so the unnarrowed search spreads its taps over most of the map and
    misses blockers; narrowed by the depths the regions hold it finds them (close to the reference)."""
    cam = camera((1.6, -3.4, 2.4), (0.9, 0.5, 0.1), 120, 90)
    light = core.AreaLight((-1.4, -0.3, 2.0), (0.6, 0.15, -1), size=0.5, name="tilted")
    scene = core.Scene([ground(12.0, 2), box((0.12, 0.12, 1.2), (0, 0, 0.6), name="post")], [core.Material()],
                       [light], cam)
    r = core.Renderer(scene)
    ref, _ = core.shadows.soft_shadows(scene, r.base_geometry, r.surface(), REFERENCE)
    reach = r.shadow_state().reach()[0]
    pen = (ref[0] > 0.02) & (ref[0] < 0.98) & reach
    narrowed = np.abs(_s(scene)[0] - ref[0])[pen].mean()
    with monkeypatch.context() as mp:
        mp.setattr(pcss, "SEARCH_ROUNDS", 0)
        wide = np.abs(_s(scene)[0] - ref[0])[pen].mean()
    assert pen.sum() > 40 and narrowed < 0.08 and narrowed < 0.5 * wide, (narrowed, wide)


def test_soft_maps_are_deterministic_and_seedable():
    scene = box_on_ground([LIGHTS["point"]()], CAM)
    a, b = _s(scene), _s(scene)
    c = _s(scene, {"soft_shadow_seed": 5})
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert abs(float(a.mean() - c.mean())) < 0.003


def test_more_taps_converge_towards_the_reference():
    few = scores("box", "area", "shadow_map", {"pcss_search_samples": 4, "pcss_filter_samples": 4})
    many = scores("box", "area", "shadow_map", {"pcss_search_samples": 32, "pcss_filter_samples": 128})
    assert many[2] < 0.8 * few[2], (few, many)


def test_hard_lights_keep_todays_shadow_maps_under_every_filter():
    lights = [core.PointLight((2, -1, 3)), core.SpotLight((2, -1, 3), (-0.5, 0.3, -1), cutoff_deg=40),
              core.DirectionalLight((-0.4, 0.3, -1))]
    scene = box_on_ground(lights, CAM)
    for technique in ("shadow_map", "psm"):
        base = _s(scene, {"shadow_filter": "pcf", "shadow_pcf": 3}, technique)
        for f in ("pcf_sized", "pcss"):
            assert np.array_equal(base, _s(scene, {"shadow_filter": f, "shadow_pcf": 3}, technique))
    lm = sm.light_maps(lights[0], core.Renderer(scene).base_geometry, np.zeros((3, 1)), np.array([[0.0], [0], [1]]),
                       sm.read_options({}))
    assert lm.soft is None


def test_filter_options_are_validated():
    scene = box_on_ground([LIGHTS["point"]()], CAM)
    for bad in ({"shadow_filter": "vsm"}, {"pcss_search_samples": 0}, {"pcss_filter_samples": 1.5}):
        with pytest.raises(SceneError, match=next(iter(bad))):
            _s(scene, bad)


def test_the_area_lights_map_faces_its_normal_and_a_wide_fit_takes_the_cube_map():
    scene = box_on_ground([LIGHTS["area"]()], CAM)
    r = core.Renderer(scene)
    surf = r.surface()
    idx = np.nonzero(r.shadow_state().reach()[0])[0]
    opts = sm.read_options({})
    lm = sm.light_maps(scene.lights[0], r.base_geometry, surf.position[:, idx], surf.normal_geo[:, idx], opts)
    assert lm.kind == "perspective" and np.allclose(lm.maps[0].forward, (0, 0, -1))
    low = core.AreaLight((0.5, -0.3, 0.6), (0, 0, -1), size=0.4, name="low")     # samples far off its axis
    scene = box_on_ground([low], CAM)
    r = core.Renderer(scene)
    surf = r.surface()
    idx = np.nonzero(r.shadow_state().reach()[0])[0]
    lm = sm.light_maps(low, r.base_geometry, surf.position[:, idx], surf.normal_geo[:, idx], opts)
    assert lm.kind == "cube"


def test_cube_faces_are_widened_so_no_search_crosses_a_face_edge():
    """A point light low over the ground: its shadow and penumbrae cross the cube's face edges;
    the faces are widened (at most MAX_WIDEN) and the error near the edges is no larger than elsewhere."""
    light = core.PointLight((0.8, -0.8, 1.6), radius=0.3, name="low point")
    scene = box_on_ground([light], CAM)
    r = core.Renderer(scene)
    surf = r.surface()
    reach = r.shadow_state().reach()[0]
    idx = np.nonzero(reach)[0]
    lm = sm.light_maps(light, r.base_geometry, surf.position[:, idx], surf.normal_geo[:, idx], sm.read_options({}))
    assert lm.kind == "cube" and 1.0 < lm.maps[0].tan_half / sm.pad_for_filter(2048, 1) <= pcss.MAX_WIDEN
    ref, _ = core.shadows.soft_shadows(scene, r.base_geometry, surf, REFERENCE)
    s = _s(scene)
    d = np.abs(s[0] - ref[0])[reach]
    v = surf.position[:, reach] - np.asarray(light.position)[:, None]
    a = np.sort(np.abs(v), axis=0)
    near_edge = a[1] > 0.8 * a[2]            # within about 8 degrees of a face edge
    pen = (ref[0][reach] > 0.02) & (ref[0][reach] < 0.98)
    assert (near_edge & pen).sum() > 20
    assert d[near_edge & pen].mean() < max(1.5 * d[~near_edge & pen].mean(), 0.06), (
        d[near_edge & pen].mean(), d[~near_edge & pen].mean())


def test_the_explain_picture_shows_the_regions_and_the_penumbra_width():
    from core.explain import pictures
    cam = camera((1.6, -3.4, 2.4), (0.9, 0.5, 0.1), 160, 112)
    light = core.AreaLight((-1.4, -0.3, 2.0), (0.6, 0.15, -1), size=0.5, name="area")
    scene = core.Scene([ground(6.0, 2), box((0.12, 0.12, 1.2), (0, 0, 0.6), name="post")], [core.Material()],
                       [light], cam)
    image, stats = pictures.pcss_regions(scene, marks=4, scale=1)
    assert image.dtype == np.float32 and image.shape[0] >= cam.height and image.shape[1] > 2 * cam.width
    left = image[:cam.height, :cam.width]
    for color in (pictures.SEARCH_COLOR, pictures.FILTER_COLOR):
        assert np.all(left == np.float32(color), axis=2).sum() > 10, color
    assert 0.0 < stats["filtered"] < 0.5 and stats["median_penumbra_width"] > 0.0
    # The penumbra widens away from the post: the filtered width grows with the distance from its foot.
    lm, idx, r = pictures.light_maps(scene, 0)
    lm.soft.sample_ids = idx
    _, _, filt = lm.soft_terms()
    p = lm.world_points
    near = np.isfinite(filt) & (np.hypot(p[0], p[1]) < 0.6) & (np.abs(p[2]) < 1e-9)
    far = np.isfinite(filt) & (np.hypot(p[0], p[1]) > 1.5) & (np.abs(p[2]) < 1e-9)
    assert near.sum() > 5 and far.sum() > 5
    assert np.median(filt[far]) > 2.0 * np.median(filt[near])
    hard = core.Scene(scene.meshes, scene.materials, [core.PointLight((-1.4, -0.3, 2.0))], cam)
    note, empty = pictures.pcss_regions(hard)
    assert empty == {} and note.shape[2] == 3


@pytest.mark.parametrize("technique", ["shadow_map", "psm"])
def test_soft_maps_report_progress_per_block_and_a_cancel_leaves_the_renderer_as_good_as_new(technique,
                                                                                              monkeypatch):
    render = __import__("importlib").import_module("core.render")
    monkeypatch.setattr(render, "PROGRESS_INTERVAL", 0.0)
    monkeypatch.setattr(sm, "LOOKUPS_PER_CHUNK", 512)             # blocks of 512 samples
    scene = box_on_ground([LIGHTS["point"](), LIGHTS["area"]()], camera((0, -6, 5), (0, 0, 0), 64, 48))
    options = {"shadow_map_resolution": 256}
    reference = core.Renderer(scene, shadow_options=options).render(shadows=technique)
    calls = []
    core.Renderer(scene, shadow_options=options, progress=lambda f, m: calls.append((f, m))).render(
        shadows=technique)
    fractions = [f for f, _ in calls]
    assert all(0.0 <= f <= 1.0 for f in fractions) and fractions == sorted(fractions)
    maps = [m for _, m in calls if m.startswith("shadow map: ")]
    assert len(maps) > len(set(maps)) + 4, "more than one call per map: one per block of lookups"
    for n in (len(calls) // 3, len(calls) // 2, len(calls) - 3):
        count = [0]

        def cancel_at_n(fraction, message, count=count, n=n):
            count[0] += 1
            if count[0] == n:
                raise core.Cancelled(f"call {n}")

        r = core.Renderer(scene, shadow_options=options, progress=cancel_at_n)
        with pytest.raises(core.Cancelled, match=f"call {n}$"):
            r.render(shadows=technique)
        np.testing.assert_array_equal(r.render(shadows=technique).shadow, reference.shadow)


@pytest.mark.parametrize("technique", ["shadow_map", "psm"])
def test_soft_maps_pass_the_holes_of_alpha_tested_casters(technique):
    """A checker card (half its cells holes) under a sized point light: PCSS's penumbrae follow the
    ray-traced ones through the holes, and the card's opaque twin casts a much darker shadow."""
    from tests.test_alpha import _perspective_camera, card_scene
    lamp = core.PointLight((2.5, 2.0, 3.0), intensity=20.0, radius=0.15, name="point")
    scene = card_scene(_perspective_camera(120), lamp)
    r = core.Renderer(scene)
    ref, _ = core.shadows.soft_shadows(scene, r.base_geometry, r.surface(), REFERENCE)
    reach = r.shadow_state().reach()[0]
    s = _s(scene, technique=technique)[0]
    d = np.abs(s - ref[0])[reach]
    solid = _s(card_scene(_perspective_camera(120), lamp, alpha_texture=None), technique=technique)[0]
    assert d.mean() < 0.01 and np.mean(d > 0.1) < 0.02, (d.mean(), np.mean(d > 0.1))     # measured 0.0034, 0.2 %
    assert (1 - s[reach]).sum() < 0.7 * (1 - solid[reach]).sum()
    whole = _s(scene, {"shadow_map_render": "whole"}, technique)[0]
    assert np.array_equal(whole, s)
