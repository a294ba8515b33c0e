"""PCSS's exact shortcuts (core.shadows.pcss) against the plain tap loop, to the bit.

``pcss.SHORTCUTS = False`` is the reference: every sample runs its search
taps and, where a blocker is found, its filter taps, with no bound of the
depth pyramid.  The shortcuts (the lit and umbra tests of the depth test's
bounds, the cone test's lit shortcut :func:`core.shadows.pcss.outside_cone`)
must give the same S and the same explain-picture scales on scenes made to
catch them out: contact hardening, regions at a map's edge and at cube-face
seams, large biases, tilted receivers, square and disk taps, PSM; and a thin
plate under a tall post, where the search region holds nearer depths than
any tap reads (the umbra test must then check that some tap counts).
"""

import time

import numpy as np
import pytest

import core
from core import raster
from core.shadows import pcss
from tests.scenes import box, camera, ground, sphere

CAM = camera((0, -6, 5), (0, 0, 0), 160, 120)


def post_on_ground(lights, cam=CAM):
    return core.Scene([ground(6.0, 2), box((0.2, 0.2, 1.5), (0, 0, 0.75), name="post")], [core.Material()],
                      list(lights), cam)


def balls(lights, cam=CAM):
    """Spheres at several heights over a ground, one resting on it (curved and tilted receivers)."""
    meshes = [ground(6.0, 4), sphere(0.5, (0, 0, 0.5), 24, 12, name="low"),
              sphere(0.3, (1.2, 0.8, 1.4), 16, 8, name="high"), box((0.6, 0.6, 0.1), (-1.2, 0.6, 0.9), name="slab")]
    return core.Scene(meshes, [core.Material()], list(lights), cam)


def plate_under_post(lights):
    """A 7 m plate 20 cm over the ground with a tall post on it, seen from the side through the gap:
    the ground under the plate reads only the plate's depths (outside every tap's cone: the post
    makes the search wide) while the post, nearer to the light, lies in the pyramid's blocks of the
    search region."""
    cam = camera((-4.0, -0.3, 0.1), (0.0, 0.0, 0.06), 200, 80, fov_deg=30)
    meshes = [ground(12.0, 2), box((7.0, 7.0, 0.01), (0, 0, 0.205), name="plate"),
              box((0.1, 0.1, 2.0), (0.9, 0.0, 1.21), name="post")]
    return core.Scene(meshes, [core.Material()], list(lights), cam)


CASES = {
    "point_post": (post_on_ground, lambda: core.PointLight((1, -1, 3), radius=0.3, name="point")),
    "point_seams": (balls, lambda: core.PointLight((0.2, 0.1, 1.9), radius=0.25, name="low point")),
    "spot_edge": (balls, lambda: core.SpotLight((1.5, -1.5, 3), (-0.4, 0.4, -1), cutoff_deg=28, radius=0.3,
                                                name="spot")),
    "sun": (balls, lambda: core.DirectionalLight((-0.4, 0.3, -1), angle_deg=10, name="sun")),
    "sun_grazing": (post_on_ground, lambda: core.DirectionalLight((-1.0, 0.2, -0.25), angle_deg=6, name="low sun")),
    "area_square": (balls, lambda: core.AreaLight((0.5, -0.3, 3), (0, 0, -1), size=1.6, name="square")),
    "area_disk": (post_on_ground, lambda: core.AreaLight((-1.0, 0.2, 2.5), (0.4, 0, -1), shape="disk", size=0.8,
                                                         name="disk")),
    "area_rect": (balls, lambda: core.AreaLight((0.3, 0.2, 2.8), (0.1, 0.2, -1), shape="rectangle", size=1.2,
                                                size_y=0.4, name="rect")),
    "plate": (plate_under_post, lambda: core.PointLight((0.0, 0.0, 3.0), radius=0.3, name="over plate")),
    "plate_area": (plate_under_post, lambda: core.AreaLight((0.0, 0.0, 3.0), (0, 0, -1), size=0.8, name="area")),
}
OPTIONS = {
    "default": {},
    "biased": {"shadow_bias_constant": 0.03, "shadow_bias_slope": 4.0},
    "few_taps": {"pcss_search_samples": 5, "pcss_filter_samples": 9, "shadow_map_resolution": 256,
                 "shadow_cube_resolution": 256, "psm_resolution": 256},
}


def _s(scene, options, technique):
    return np.asarray(core.Renderer(scene, shadow_options=options).shadow(technique))


@pytest.mark.parametrize("options", list(OPTIONS))
@pytest.mark.parametrize("case", list(CASES))
def test_the_shortcuts_give_the_plain_tap_loops_s_to_the_bit(case, options, monkeypatch):
    make, light = CASES[case]
    scene = make([light()])
    for technique in ("shadow_map", "psm"):
        opts = {"shadow_filter": "pcss", **OPTIONS[options]}
        fast = _s(scene, opts, technique)
        with monkeypatch.context() as mp:
            mp.setattr(pcss, "SHORTCUTS", False)
            slow = _s(scene, opts, technique)
        assert np.array_equal(fast, slow), (technique, int((fast != slow).sum()))
        if options == "default":
            assert np.mean((fast > 0) & (fast < 1)) > 0.002 or case.startswith("plate"), "a penumbra to compare"


def test_the_plate_case_catches_an_umbra_test_that_assumes_a_tap_counts(monkeypatch):
    """Under the plate every texel of a region fails the depth test, yet for some samples no search
    tap lies inside its cone (the plate is too close to the receiver for the wide search the post
    causes): the plain loop finds no blocker and S = 1 there.  The umbra test without its cone check
    (the nearest tap's norm taken as 0) answers 0 for some of them; with it, nothing differs."""
    scene = plate_under_post([CASES["plate_area"][1]()])
    with monkeypatch.context() as mp:
        mp.setattr(pcss, "SHORTCUTS", False)
        slow = _s(scene, {}, "shadow_map")
    fast = _s(scene, {}, "shadow_map")
    with monkeypatch.context() as mp:
        mp.setattr(pcss, "nearest_norm", lambda soft, dtype: np.asarray(0, dtype)[()])
        unchecked = _s(scene, {}, "shadow_map")
    assert np.array_equal(fast, slow)
    wrong = unchecked != slow
    assert wrong.sum() > 10 and np.all(unchecked[wrong] == 0) and np.all(slow[wrong] > 0), int(wrong.sum())


@pytest.mark.parametrize("case, share", [("sun", 0.5), ("spot_edge", 0.2)])
def test_the_cone_shortcut_decides_lit_samples_around_casters(case, share, monkeypatch):
    """It must do its work: a good share of the searched samples (those the depth test's bounds
    leave) are decided without a tap (measured: 67 % and 35 %)."""
    make, light = CASES[case]
    decided, asked = [], []
    original = pcss.outside_cone

    def spy(*args):
        out = original(*args)
        decided.append(int(out.sum()))
        asked.append(len(out))
        return out
    monkeypatch.setattr(pcss, "outside_cone", spy)
    _s(make([light()]), {}, "shadow_map")
    assert sum(asked) > 1000 and sum(decided) > share * sum(asked), (sum(decided), sum(asked))


def test_outside_cone_never_rules_out_a_tap_that_passes_the_cone():
    """Against the taps themselves: for random receivers, scales and stored depths, a sample the
    shortcut decides has no tap whose stored depth lies below the tap's own cone depth."""
    rng = np.random.default_rng(3)
    k = 4000
    depth = rng.uniform(1.0, 10.0, k).astype(np.float32)
    scale = rng.uniform(0.0, 2.0, k).astype(np.float32)
    _, _, norm = pcss.disk_taps(16, np.float32)
    for projection in ("perspective", "orthographic"):
        limits = np.stack([pcss.accept_depth(projection, depth, n * scale) for n in norm])     # (16, k), as the loop
        top = limits.max(axis=0)
        # Stored depths around the largest cone depth, a third of the samples exactly at it.
        stored = (top + rng.uniform(-0.3, 0.3, limits.shape) * rng.random(k)).astype(np.float32)
        stored[:, : k // 3] = np.maximum(stored[:, : k // 3], top[: k // 3])
        stored[0, : k // 3] = top[: k // 3]
        lo = stored.min(axis=0)
        ruled_out = pcss.outside_cone(projection, depth, scale, norm, lo)
        passes = (stored < limits).any(axis=0)
        assert ruled_out.any() and passes.any()
        assert not (ruled_out & passes).any()


def test_the_square_taps_nearest_norm_bound_holds_and_is_tight():
    for n in (5, 16, 32):
        bound = pcss.square_nearest_norm(n)
        rng = np.random.default_rng(n)
        shifts = rng.random((2, 20000))
        pattern = core.shadows.light_samples.lattice(n)
        u = np.mod(pattern[:, :, None] + shifts[:, None, :], 1.0)
        nearest = np.maximum(np.abs(2 * u[0] - 1), np.abs(2 * u[1] - 1)).min(axis=0)
        assert nearest.max() <= bound < nearest.max() + 0.03, (n, nearest.max(), bound)


@pytest.mark.parametrize("case", ["point_seams", "area_square", "sun"])
def test_the_explain_scales_are_the_same_with_and_without_the_shortcuts(case, monkeypatch):
    make, light = CASES[case]
    scene = make([light()])
    from core.explain import pictures
    lm, idx, _ = pictures.light_maps(scene, 0)
    lm.soft.sample_ids = idx
    fast = lm.soft_terms()
    with monkeypatch.context() as mp:
        mp.setattr(pcss, "SHORTCUTS", False)
        slow = lm.soft_terms()
    s_fast, search_fast, filter_fast = fast
    s_slow, search_slow, filter_slow = slow
    assert np.array_equal(s_fast, s_slow) and np.array_equal(search_fast, search_slow)
    # The shortcuts mark what they decided (NaN: lit without a filter, -inf: the umbra); where the
    # plain loop ran a filter the shortcut's S is that filter's.
    both = np.isfinite(filter_fast) & np.isfinite(filter_slow)
    assert np.array_equal(filter_fast[both], filter_slow[both])


def test_soft_maps_give_the_same_s_on_one_and_two_threads():
    scene = balls([CASES["area_square"][1](), CASES["point_seams"][1]()])
    one = np.asarray(core.Renderer(scene, threads=1).shadow("shadow_map"))
    two = np.asarray(core.Renderer(scene, threads=2).shadow("shadow_map"))
    assert np.array_equal(one, two)


@pytest.mark.parametrize("case", ["spot_edge", "area_square", "point_seams"])
def test_the_search_fit_measuring_few_samples_gives_the_factor_of_all(case):
    """SoftFilter.widen bounds each sample's region and measures only those that can hold the largest
    extent: the factor is the one measured over every sample (module docstring: the fit)."""
    from core.shadows import shadow_map as sm
    make, light = CASES[case]
    scene = make([light()])
    r = core.Renderer(scene)
    p, n = r.surface().position, r.surface().normal_geo
    lt = scene.lights[0]
    soft = pcss.SoftFilter(lt, r.base_geometry, p, n, "pcss", 16, 32, 0)
    near, far = sm.depth_range(np.asarray(lt.position, dtype=np.float64), p, r.base_geometry)
    forward = getattr(lt, "direction", (0.3, -0.2, -1.0))
    for tan_half in (0.3, 1.0, 2.5):
        probe = sm.DepthMap(sm.view_from_world(np.asarray(lt.position, dtype=np.float64), forward), "perspective",
                            512, near, far, tan_half=tan_half)
        x, y, view = probe.image(p, with_view=True)
        k1u, k1v, k2u, k2v = probe.texel_jacobian(p, soft.e1, soft.e2, view)
        per_texel = 2.0 * tan_half / 512
        ex = soft.scale * (np.abs(k1u) + np.abs(k2u)) * per_texel
        ey = soft.scale * (np.abs(k1v) + np.abs(k2v)) * per_texel
        need = float(np.max(np.maximum(np.abs(x) + ex, np.abs(y) + ey), initial=0.0))
        every = pcss.MAX_WIDEN if not np.isfinite(need) else min(max(need / tan_half, 1.0), pcss.MAX_WIDEN)
        assert soft.widen(probe, tan_half, p) == every, tan_half


def test_the_blocked_products_join_to_the_one_products_array_to_the_bit():
    """raster.blocked_product cuts long matrix products into blocks (so that OpenBLAS's own threads never wake
    and spin beside the maps' threads); every element must be the one product's."""
    rng = np.random.default_rng(5)
    for shape_a, shape_b in [((98153, 4), (4, 4)), ((196160, 3), (3,)), ((3,), (3, 330166)), ((2, 3), (3, 70001)),
                             ((3, 3), (3, 40000)), ((16385, 3), (3,)), ((100, 4), (4, 4))]:
        a = rng.normal(size=shape_a) * 10.0 ** rng.uniform(-3, 3, size=shape_a)
        b = rng.normal(size=shape_b)
        assert np.array_equal(raster.blocked_product(a, b), a @ b), (shape_a, shape_b)


def _cpu_while_asleep(seconds=0.25):
    """The process's CPU seconds while this thread sleeps: what other threads (a BLAS's own) burn."""
    start = time.process_time()
    time.sleep(seconds)
    return time.process_time() - start


@pytest.mark.parametrize("shape_a, shape_b", [((196160, 3), (3,)), ((3,), (3, 330166)), ((98153, 4), (4, 4)),
                                              ((2, 3), (3, 330166))])
def test_the_blocked_products_wake_no_blas_thread(shape_a, shape_b):
    """A matrix-vector product wakes OpenBLAS's threads from m n = 9216 on (a matrix product from
    m n k = 2^18): blocks of 16384 rows of three did, and the threads then spun for 0.1 s of CPU
    beside the maps' threads.  The blocks must stay below both."""
    rng = np.random.default_rng(6)
    a, b = rng.normal(size=shape_a), rng.normal(size=shape_b)
    _cpu_while_asleep(0.15)
    a @ b
    spun = _cpu_while_asleep()
    if spun < 0.01:
        pytest.skip(f"this NumPy's BLAS does not busy-wait after a large product ({spun:.3f} s of CPU)")
    raster.blocked_product(a, b)
    assert _cpu_while_asleep() < spun / 3
