"""Ray-traced soft shadows of lights with a size, against an independent quadrature.

The scene: the ground z = 0 and, at height H_OCC, an opaque half-plane over x < 0 (a large quad).
Seen from a ground point p = (x, 0, 0), a point of the light at height z is blocked where the
segment to it crosses z = H_OCC at x < 0, so the exact visible fraction is an integral over the light
with a known visibility; :func:`reference_fraction` computes it on a fine grid (800 x 800 cells over
the area of an area light, or over the solid angle of a sphere's or a sun's cone), weighted by the
irradiance as core.shadows.light_samples defines (cos theta_p cos theta_l / r^2 over area,
cos theta_p over solid angle), independently of the lattice, the concentric map and the cone
sampling of the code under test.

Tolerances: with 256 rays (the converged mode) the mean |S - reference| over the penumbra is
below 0.01 and the largest below 0.05; the reported standard error bounds the spread over seeds.
"""

import numpy as np
import pytest

import core
from core.geometry import SceneGeometry
from core.shadows import light_samples, raytrace
from tests.scenes import box_on_ground, camera

H_OCC = 1.0
LIGHT_HEIGHT = 3.0
XS = np.linspace(-1.2, 1.2, 49)


def _occluder_scene(lights):
    occluder = core.Mesh([(-20, -20, H_OCC), (0, -20, H_OCC), (0, 20, H_OCC), (-20, 20, H_OCC)],
                         [(0, 1, 2), (0, 2, 3)], name="half-plane")
    ground = core.Mesh([(-20, -20, 0), (20, -20, 0), (20, 20, 0), (-20, 20, 0)], [(0, 1, 2), (0, 2, 3)],
                       name="ground")
    return core.Scene([ground, occluder], [core.Material()], lights,
                      camera((0, -6, 5), (0, 0, 0), 16, 12))


def _blocked(x, directions):
    """Rays from (x, 0, 0) along (3, ...) directions blocked by the half-plane z = H_OCC, x < 0."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t = H_OCC / directions[2]
        return (directions[2] > 0) & (x + t * directions[0] < 0)


def reference_fraction(light, x, m=800):
    """The irradiance-weighted visible fraction of ``light`` at (x, 0, 0), normal +z, by a fine grid."""
    u = (np.arange(m) + 0.5) / m
    a, b = np.meshgrid(u, u, indexing="ij")
    if isinstance(light, core.AreaLight):
        lx, ly = (a - 0.5) * light.size, (b - 0.5) * light.size_y
        if light.shape in ("disk", "ellipse"):
            inside = (lx / (0.5 * light.size)) ** 2 + (ly / (0.5 * light.size_y)) ** 2 <= 1
            lx, ly = lx[inside], ly[inside]
        q = light.position[:, None] + lx.ravel() * light.axis_x[:, None] + ly.ravel() * light.axis_y[:, None]
        v = q - np.array([[x], [0.0], [0.0]])
        r = np.sqrt((v * v).sum(axis=0))
        d = v / r
        w = np.maximum(d[2], 0) * np.maximum(-(light.direction @ d), 0) / (r * r)
    else:
        if isinstance(light, core.DirectionalLight):
            axis = -light.direction
            cos_max = np.cos(np.radians(light.angle_deg / 2))
        else:
            v = light.position - np.array([x, 0.0, 0.0])
            dist = np.linalg.norm(v)
            axis = v / dist
            cos_max = np.sqrt(1 - (light.radius / dist) ** 2)
        cos = 1 - a.ravel() * (1 - cos_max)            # a grid uniform in solid angle
        phi = 2 * np.pi * b.ravel()
        sin = np.sqrt(1 - cos * cos)
        t = np.cross(axis, [0.0, 1.0, 0.0] if abs(axis[1]) < 0.9 else [1.0, 0.0, 0.0])
        t /= np.linalg.norm(t)
        s = np.cross(axis, t)
        d = sin * np.cos(phi) * t[:, None] + sin * np.sin(phi) * s[:, None] + cos * axis[:, None]
        w = np.maximum(d[2], 0)
    return float((w * ~_blocked(x, d)).sum() / w.sum())


LIGHTS = {
    "square": lambda: core.AreaLight((0, 0, LIGHT_HEIGHT), (0, 0, -1), shape="square", size=1.6, name="square"),
    "rectangle": lambda: core.AreaLight((0.1, 0, LIGHT_HEIGHT), (0.3, 0.1, -1), shape="rectangle", size=1.8,
                                        size_y=0.6, name="rectangle"),
    "disk": lambda: core.AreaLight((0, 0, LIGHT_HEIGHT), (0, 0, -1), shape="disk", size=1.6, name="disk"),
    "ellipse": lambda: core.AreaLight((0, 0.2, LIGHT_HEIGHT), (-0.2, 0, -1), up=(1, 1, 0), shape="ellipse",
                                      size=1.6, size_y=0.8, name="ellipse"),
    "sphere": lambda: core.PointLight((0, 0, LIGHT_HEIGHT), radius=0.5, name="sphere"),
    "spot sphere": lambda: core.SpotLight((0.2, 0, LIGHT_HEIGHT), (0, 0, -1), cutoff_deg=80, radius=0.4,
                                          name="spot sphere"),
    "sun": lambda: core.DirectionalLight((0.2, 0.1, -1), angle_deg=20.0, name="sun"),
}


def _ground_points(xs=XS):
    points = np.stack([xs, np.zeros_like(xs), np.zeros_like(xs)])
    normals = np.repeat(np.array([[0.0], [0.0], [1.0]]), len(xs), axis=1)
    return points, normals


def _soft(light, rays, seed=0, backend="embree", xs=XS, ids=None, adaptive=True):
    scene = _occluder_scene([light])
    geometry = SceneGeometry(scene)
    occluders = raytrace.EmbreeScene(geometry) if backend == "embree" else raytrace.NumpyOccluders(geometry)
    points, normals = _ground_points(xs)
    magnitude = np.full(len(xs), 20.0)
    ids = np.arange(len(xs)) if ids is None else ids
    return raytrace.soft_visibility(light, geometry, points, normals, magnitude, occluders, ids, rays, seed,
                                    adaptive=adaptive)


@pytest.mark.parametrize("kind", list(LIGHTS))
def test_converged_soft_shadow_matches_the_quadrature(kind):
    pytest.importorskip("embreex")
    light = LIGHTS[kind]()
    s, error = _soft(light, raytrace.CONVERGED_SOFT_SHADOW_RAYS)
    reference = np.array([reference_fraction(light, x) for x in XS])
    penumbra = (reference > 0.02) & (reference < 0.98)
    assert penumbra.sum() >= 6, f"{kind}: the test should cross a penumbra ({penumbra.sum()} points)"
    assert s.min() < 0.05 and s.max() > 0.95, f"{kind}: umbra and lit ground on either side"
    diff = np.abs(s - reference)
    assert diff[penumbra].mean() < 0.01 and diff.max() < 0.05, (
        f"{kind}: mean |S - reference| {diff[penumbra].mean():.4f} in the penumbra, largest {diff.max():.4f}")
    assert np.all(error[~penumbra] <= 0.02) and error.max() < 0.035, error.max()


def test_the_numpy_twin_gives_the_same_soft_shadow():
    pytest.importorskip("embreex")
    light = LIGHTS["disk"]()
    a, _ = _soft(light, 16, backend="embree")
    b, _ = _soft(light, 16, backend="numpy")
    assert np.abs(a - b).max() <= 1.0 / 16 + 1e-6     # at most one ray of 16 differs, on float32 ties
    assert np.mean(a != b) < 0.1


@pytest.mark.parametrize("kind", ["square", "sphere", "sun"])
def test_reported_standard_error_bounds_the_spread_over_seeds(kind):
    """Over 24 seeds the spread of S at each penumbra point is at most the reported (binomial) error
    (the plain estimator, every ray traced)."""
    light = LIGHTS[kind]()
    xs = np.linspace(-0.4, 0.4, 9)
    runs = [_soft(light, 16, seed, backend="numpy", xs=xs, adaptive=False) for seed in range(24)]
    s = np.stack([r[0] for r in runs])
    reported = np.stack([r[1] for r in runs]).mean(axis=0)
    spread = s.std(axis=0)
    inside = (s.mean(axis=0) > 0.1) & (s.mean(axis=0) < 0.9)
    assert inside.sum() >= 3
    assert np.all(spread[inside] <= 1.1 * reported[inside]), (spread[inside], reported[inside])
    # Stratification: well below the error of 16 independent rays.
    assert spread[inside].mean() < 0.8 * reported[inside].mean()


def test_soft_shadows_are_deterministic_and_seedable():
    light = LIGHTS["disk"]()
    a, _ = _soft(light, 16, backend="numpy")
    b, _ = _soft(light, 16, backend="numpy")
    c, _ = _soft(light, 16, seed=7, backend="numpy")
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert abs(float(a.mean() - c.mean())) < 0.02


def test_the_pattern_is_rotated_per_sample_so_neighbours_are_uncorrelated():
    """Few rays: the error of neighbouring samples is independent (noise), not the same (bands)."""
    light = LIGHTS["square"]()
    x = np.full(400, 0.2)                    # 400 samples at one penumbra point, as 400 neighbouring pixels
    s, _ = _soft(light, 4, backend="numpy", xs=x)
    e = s - reference_fraction(light, 0.2)
    assert len(np.unique(s)) > 20            # each sample has its own pattern
    correlation = np.corrcoef(e[:-1], e[1:])[0, 1]
    assert abs(correlation) < 0.15, correlation
    assert abs(float(e.mean())) < 0.02       # unbiased on average


def test_chunks_do_not_change_the_result(monkeypatch):
    light = LIGHTS["sphere"]()
    whole, whole_error = _soft(light, 16, backend="numpy")
    monkeypatch.setattr(raytrace, "SOFT_RAYS_PER_CHUNK", 40)      # chunks of 2 samples
    parts, parts_error = _soft(light, 16, backend="numpy")
    assert np.array_equal(whole, parts) and np.array_equal(whole_error, parts_error)


def test_lattice_is_stratified_along_both_axes():
    """One point per stratum along x; along y no gap wider than 1.7 / N (the three-gap property)."""
    for n in (1, 2, 7, 16, 100, 256, 1000):
        u = light_samples.lattice(n)
        assert np.array_equal(np.sort(np.floor(u[0] * n).astype(int)), np.arange(n))
        y = np.sort(u[1])
        gaps = np.diff(np.concatenate([y, [y[0] + 1.0]]))
        assert gaps.max() <= 1.7 / n, (n, gaps.max() * n)


def test_hard_lights_keep_one_ray_and_sized_lights_soften_the_same_scene():
    """radius 0 / angle 0 give the hard, binary S of today's rays; a size makes a penumbra in between."""
    pytest.importorskip("embreex")
    cam = camera((0, -6, 5), (0, 0, 0), 48, 36)
    hard = [core.PointLight((2, -1, 3)), core.SpotLight((2, -1, 3), (-0.5, 0.3, -1), cutoff_deg=70),
            core.DirectionalLight((-0.4, 0.3, -1))]
    sized = [core.PointLight((2, -1, 3), radius=0.5), core.SpotLight((2, -1, 3), (-0.5, 0.3, -1), cutoff_deg=70,
                                                                     radius=0.5),
             core.DirectionalLight((-0.4, 0.3, -1), angle_deg=15)]
    s_hard = core.Renderer(box_on_ground(hard, cam)).shadow("raytraced")
    s_sized = core.Renderer(box_on_ground(sized, cam)).shadow("raytraced")
    assert set(np.unique(s_hard)) <= {0.0, 1.0}
    for i in range(3):
        between = (s_sized[i] > 0.05) & (s_sized[i] < 0.95)
        assert between.sum() > 5, f"light {i}: a penumbra"
    shadow, error = core.shadows.soft_shadows(box_on_ground(hard, cam), *_passes(box_on_ground(hard, cam)))
    assert np.array_equal(shadow, s_hard) and not error.any()


def _passes(scene):
    renderer = core.Renderer(scene)
    return renderer.base_geometry, renderer.surface()


# Shadow volumes average K hard volumes of a sized light: tests/test_sampled_volumes.py.
@pytest.mark.parametrize("technique", ["shadow_map", "psm"])
def test_other_techniques_treat_a_sized_light_as_hard_at_its_centre(technique):
    cam = camera((0, -6, 5), (0, 0, 0), 48, 36)
    hard = [core.PointLight((2, -1, 3)), core.DirectionalLight((-0.4, 0.3, -1))]
    sized = [core.PointLight((2, -1, 3), radius=0.5), core.DirectionalLight((-0.4, 0.3, -1), angle_deg=15)]
    with pytest.warns(Warning) if technique == "shadow_volume" else _nothing():
        a = core.Renderer(box_on_ground(hard, cam)).shadow(technique)
    with pytest.warns(Warning) if technique == "shadow_volume" else _nothing():
        b = core.Renderer(box_on_ground(sized, cam), shadow_options=HARD_MAPS).shadow(technique)
    assert np.array_equal(a, b)
    area = [core.AreaLight((2, -1, 3), (-0.5, 0.3, -1), shape="disk", size=1.0, intensity=20)]
    with pytest.warns(Warning) if technique == "shadow_volume" else _nothing():
        c = core.Renderer(box_on_ground(area, cam), shadow_options=HARD_MAPS).shadow(technique)
    assert np.isfinite(c).all() and c.min() == 0.0 and c.max() == 1.0


# Maps filter a sized light softly by default (tests/test_soft_shadow_maps.py); "pcf" is the hard centre.
HARD_MAPS = {"shadow_filter": "pcf"}


class _nothing:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


@pytest.mark.parametrize("kind", ["square", "disk", "sphere", "sun"])
def test_the_first_pass_decides_only_where_its_rays_agree(kind):
    """16 rays with the adaptive first pass (8 rays first): S of the full pattern wherever the first
    pass saw a partly visible light, 0 or 1 only where all 8 agreed; the error against the
    quadrature barely above the plain estimator's."""
    light = LIGHTS[kind]()
    xs = np.linspace(-2.5, 2.5, 401)       # umbra, penumbra and lit ground
    plain, plain_error = _soft(light, 16, xs=xs, adaptive=False)
    fast, fast_error = _soft(light, 16, xs=xs)
    refined = (fast > 0) & (fast < 1)
    assert refined.any() and (~refined).any()
    # the same rays (NumPy's float32 sine may differ in the last place between array lengths)
    assert np.abs(fast[refined] - plain[refined]).max() <= 2e-6
    assert np.abs(fast_error[refined] - plain_error[refined]).max() <= 2e-6
    decided = ~refined
    assert np.all(fast_error[decided] == 0)
    # where the first pass decided, the full pattern agrees but for a sliver of the light
    assert np.abs(fast[decided] - plain[decided]).max() <= 0.25
    assert np.mean(fast != plain) < 0.1
    exact = np.array([reference_fraction(light, x, m=300) for x in xs])
    assert np.abs(fast - exact).mean() <= 1.35 * np.abs(plain - exact).mean() + 1e-3


def test_the_first_pass_traces_fewer_rays(monkeypatch):
    """The rest of the pattern is traced only for the samples the first pass left open."""
    counted = []
    real = raytrace.EmbreeScene.occluded if raytrace.has_embree() else raytrace.NumpyOccluders.occluded

    def counting(self, origins, directions, lengths):
        counted.append(len(origins))
        return real(self, origins, directions, lengths)

    backend = "embree" if raytrace.has_embree() else "numpy"
    cls = raytrace.EmbreeScene if backend == "embree" else raytrace.NumpyOccluders
    monkeypatch.setattr(cls, "occluded", counting)
    xs = np.linspace(-2.5, 2.5, 201)
    _soft(LIGHTS["square"](), 16, xs=xs, backend=backend, adaptive=False)
    plain, counted[:] = sum(counted), []
    fast, _ = _soft(LIGHTS["square"](), 16, xs=xs, backend=backend)
    refined = int(((fast > 0) & (fast < 1)).sum())
    assert plain == 16 * len(xs)
    assert sum(counted) == 8 * len(xs) + 8 * refined < 0.8 * plain
    # no first pass below 8 rays, nor in the converged mode (a reference traces every ray)
    assert raytrace.first_pass_rays(4) == (None, None)
    assert raytrace.first_pass_rays(raytrace.CONVERGED_SOFT_SHADOW_RAYS) == (None, None)
    first, rest = raytrace.first_pass_rays(16)
    assert first.tolist() == list(range(0, 16, 2)) and rest.tolist() == list(range(1, 16, 2))
