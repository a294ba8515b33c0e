"""The shadow terminator of smooth-shaded low-poly meshes (core.shadows.terminator).

A smooth-shaded UV sphere of few facets, lit from the side: without the
terminator offset every technique ends the lit cap in a step along the
facets (S jumps from 1 to 0 where the smooth shading n_s . l is still well
above 0); with it, no step of the diffuse image S (n_s . l) along a scanline
is larger than the smooth shading's own change between those two pixels.
Real cast shadows (a box and a sphere on a flat ground) stay where they were,
and flat-shaded meshes are unchanged to the bit.
"""

import importlib
import warnings

import numpy as np
import pytest
from scenes import camera

import core
from core import primitives as prim
from core.geometry import SceneGeometry
from core.scene import DirectionalLight, Material, Mesh, PointLight, Scene, SpotLight
from core.shadows import raytrace
from core.shadows import terminator as term

TECHNIQUES = ("raytraced", "shadow_map", "psm", "shadow_volume")
DIFFUSE_ONLY = Material("diffuse", ambient=(0, 0, 0), diffuse=(0.8, 0.8, 0.8), specular=(0, 0, 0))
SIDE_SUN = DirectionalLight((-1.0, 0.0, -0.25), name="sun")
LIGHTS = {
    "sun": SIDE_SUN,
    "high sun": DirectionalLight((-1.0, 0.6, 0.5), name="high sun"),
    "point": PointLight((3.0, -0.5, 1.0), intensity=20, name="point"),
    "spot": SpotLight((3.0, -1.5, 1.5), direction=(-3.0, 1.5, -1.5), cutoff_deg=40, intensity=20, name="spot"),
}


def _skip_without_embree(technique):
    if technique == "raytraced" and not raytrace.has_embree():
        pytest.skip(str(raytrace.embree_unavailable_reason()))


def sphere_scene(light, segments=12, rings=8, flat=False, w=320, h=240):
    """A smooth-shaded (or, ``flat``, flat-shaded) unit UV sphere seen from the front."""
    v, t = prim.uv_sphere(1.0, segments, rings)
    normals = None
    if flat:
        n = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        normals = np.repeat(n[:, None, :], 3, axis=1)
    mesh = Mesh(v, t, normals=normals, name="sphere")
    return Scene([mesh], [DIFFUSE_ONLY], [light], camera((0, -5, 0.6), (0, 0, 0), w, h))


def render(scene, technique, cutoff, shadow_options_extra=None, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return core.render(scene, shadows=technique,
                           shadow_options=dict(shadow_options_extra or {}, terminator_offset=cutoff), **kw)


def largest_excess_step(scene, technique, cutoff):
    """The largest |step| of the diffuse image along a scanline less the unshadowed image's step there.

    Only pairs of pixels inside the sphere (both, and their outer neighbours,
    covered) count: the silhouette is an edge of its own.
    """
    lit = render(scene, technique, cutoff)
    free = render(scene, "none", cutoff)
    d, d0 = lit.color[..., 1], free.color[..., 1]
    cover = lit.alpha > 0.5
    inner = cover[:, 1:] & cover[:, :-1]
    inner[:, 1:] &= cover[:, :-2]
    inner[:, :-1] &= cover[:, 2:]
    excess = (np.abs(np.diff(d, axis=1)) - np.abs(np.diff(d0, axis=1)))[inner]
    own = np.abs(np.diff(d0, axis=1))[inner]
    return float(excess.max()), float(own.max())


@pytest.mark.parametrize("technique", TECHNIQUES)
@pytest.mark.parametrize("light", list(LIGHTS))
def test_no_step_in_the_lit_cap_of_a_low_poly_sphere(technique, light):
    _skip_without_embree(technique)
    scene = sphere_scene(LIGHTS[light])
    before, own = largest_excess_step(scene, technique, 0.0)
    after, _ = largest_excess_step(scene, technique, term.DEFAULT_TERMINATOR_OFFSET)
    # Without the offset the facets show: a step several times the shading's own change.
    assert before > 0.1, before
    # With it, no step exceeds the smooth shading's own (up to float32 rounding).
    assert after <= 1e-5 * max(own, 1.0), (after, own)


@pytest.mark.parametrize("segments, rings", [(8, 6), (16, 8), (24, 12)])
def test_no_step_on_other_tessellations(segments, rings):
    for technique in ("raytraced", "shadow_volume") if raytrace.has_embree() else ("shadow_volume",):
        after, own = largest_excess_step(sphere_scene(SIDE_SUN, segments, rings), technique, 0.1)
        assert after <= 1e-5 * max(own, 1.0), (technique, after, own)


# PCSS's taps are noise of their own (up to 3e-4 here, measured); the others are exact.
AREA_TOLERANCE = {"raytraced": 1e-5, "shadow_map": 2e-3, "psm": 2e-3, "shadow_volume": 1e-5}


@pytest.mark.parametrize("technique", TECHNIQUES)
def test_no_step_under_an_area_light(technique):
    # Part of an area light stays above the smooth horizon beyond its centre's: the offset is
    # faded in there too (core.shadows.terminator.offset_amount's ``lit``).
    _skip_without_embree(technique)
    area = core.AreaLight((3.0, -0.5, 0.8), direction=(-1.0, 0.15, -0.25), size=1.2, intensity=30, name="area")
    scene = sphere_scene(area)

    def excess(cutoff):
        lit = render(scene, technique, cutoff, shadow_options_extra={"soft_shadow_rays": 256})
        free = core.render(scene, shadows="none")
        cover = lit.alpha > 0.5
        inner = cover[:, 1:] & cover[:, :-1]
        inner[:, 1:] &= cover[:, :-2]
        inner[:, :-1] &= cover[:, 2:]
        d, d0 = lit.color[..., 1], free.color[..., 1]
        return float((np.abs(np.diff(d, axis=1)) - np.abs(np.diff(d0, axis=1)))[inner].max())

    assert excess(0.0) > 0.03
    assert excess(0.1) <= AREA_TOLERANCE[technique]


def ground_scene(light, flat_box=True):
    """A flat ground (z = 0) with a box standing on it and a smooth 12 x 8 sphere resting on it."""
    gv, gt = prim.plane(8.0, 2)
    bv, bt = prim.box((1.0, 1.0, 1.0))
    box_normals = None
    if flat_box:
        n = np.cross(bv[bt[:, 1]] - bv[bt[:, 0]], bv[bt[:, 2]] - bv[bt[:, 0]])
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        box_normals = np.repeat(n[:, None, :], 3, axis=1)
    sv, st = prim.uv_sphere(0.6, 12, 8)
    meshes = [Mesh(gv, gt, name="ground"),
              Mesh(bv, bt, transform=prim.translate_scale((-1.0, 0.5, 0.5)), normals=box_normals, name="box"),
              Mesh(sv, st, transform=prim.translate_scale((1.0, -0.2, 0.6)), name="sphere")]
    return Scene(meshes, [Material()], [light], camera((2.0, -6.0, 4.0), (0, 0, 0.3), 240, 180))


@pytest.mark.parametrize("technique", TECHNIQUES)
@pytest.mark.parametrize("light", [DirectionalLight((0.5, 0.4, -1.0), name="sun"),
                                   PointLight((-2.5, -1.5, 3.0), name="point")], ids=["sun", "point"])
def test_cast_shadows_on_the_ground_do_not_move(technique, light):
    _skip_without_embree(technique)
    scene = ground_scene(light, flat_box=False)       # the box with shared corners: crease-averaged normals
    before = render(scene, technique, 0.0)
    after = render(scene, technique, 0.1)
    ground = (before.triangle >= 0) & (before.triangle < len(scene.meshes[0].triangles))
    a, b = before.shadow[0][ground] < 0.5, after.shadow[0][ground] < 0.5
    assert a.sum() > 500, "the ground must show the box's and the sphere's shadows"
    iou = (a & b).sum() / (a | b).sum()
    assert iou >= 0.99, iou
    # The box's normals average across its creases (70 degrees): it keeps its facet shadows.
    box = (before.triangle >= len(scene.meshes[0].triangles)) & (
        before.triangle < len(scene.meshes[0].triangles) + len(scene.meshes[1].triangles))
    assert np.array_equal(before.shadow[0][box], after.shadow[0][box])


@pytest.mark.parametrize("technique", TECHNIQUES)
def test_flat_shaded_meshes_are_unchanged_to_the_bit(technique):
    _skip_without_embree(technique)
    for scene in (sphere_scene(SIDE_SUN, flat=True), ground_scene(LIGHTS["point"], flat_box=True)):
        if scene.meshes[-1].name == "sphere" and len(scene.meshes) > 1:
            v, t = prim.uv_sphere(0.6, 12, 8)
            n = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
            n /= np.linalg.norm(n, axis=1, keepdims=True)
            scene.meshes[-1] = Mesh(v, t, transform=scene.meshes[-1].transform,
                                    normals=np.repeat(n[:, None, :], 3, axis=1), name="sphere")
        before = render(scene, technique, 0.0, shading="phong")
        after = render(scene, technique, 0.1, shading="phong")
        assert np.array_equal(before.shadow, after.shadow)
        assert np.array_equal(before.color, after.color)


def test_the_offset_is_off_for_flat_and_crease_averaged_triangles_and_on_for_a_sphere():
    def curved(mesh):
        scene = Scene([mesh], [Material()], [SIDE_SUN], camera((0, -5, 0), (0, 0, 0), 8, 8))
        return term.curved_triangles(SceneGeometry(scene))

    v, t = prim.uv_sphere(1.0, 12, 8)
    assert curved(Mesh(v, t)).all()
    n = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    assert not curved(Mesh(v, t, normals=np.repeat(n[:, None, :], 3, axis=1))).any()
    assert not curved(Mesh(*prim.box())).any()                 # 70 degrees between corner and face normals
    assert not curved(Mesh(*prim.plane(2.0, 3))).any()          # every vertex normal is the face normal


def test_the_height_is_the_smooth_surface_above_the_facet():
    # Hanika's blend of the projections onto the corners' tangent planes: 0 at the corners,
    # and about twice the sphere's own height above the facet in the middle.
    v, t = prim.uv_sphere(1.0, 12, 8)
    scene = Scene([Mesh(v, t)], [Material()], [SIDE_SUN], camera((0, -5, 0.6), (0, 0, 0), 160, 120))
    r = core.Renderer(scene)
    surf, g = r.surface(), r.base_geometry
    smooth = term.smooth_surface(g, surf)
    assert len(smooth) == surf.count                          # every triangle of the sphere is curved
    # The unit sphere's height above the facet plane along the facet normal at each sample.
    p, n = surf.position, surf.normal_geo
    pn = (p * n).sum(axis=0)
    true = -pn + np.sqrt(np.maximum(pn * pn - (p * p).sum(axis=0) + 1.0, 0.0))
    h = smooth.height
    mid = surf.bary.min(axis=0) > 0.2                          # away from the corners
    ratio = h[mid] / true[mid]
    assert 1.5 < ratio.min() and ratio.max() < 2.5, (ratio.min(), ratio.max())   # about 2: see core.shadows.terminator
    near_corner = surf.bary.max(axis=0) > 0.999
    assert np.all(h[near_corner] < 0.01 * true[mid].max())
    # The interpolated normal is the shading's.
    from core.shading import sample_normals
    np.testing.assert_allclose(smooth.normal, sample_normals("phong", g, surf, surf.bary), atol=1e-6)


def test_cycles_fade_of_the_offset():
    c = 0.1
    ns = np.array([0.5, 0.5, 0.05, 0.05, 0.05, -0.2, 0.15])
    ng = np.array([0.5, 0.05, 0.02, -0.3, 0.12, 0.1, 0.08])
    expect = np.array([0.0, 0.5, 1.0, 1.0, 0.3, 0.0, 0.2])
    # rows: lit cap; grazing facet (1 - ng/c); grazing shading: 2 - (ng + ns)/c, clipped;
    # facet away; 2 - 1.7; shading away (0); n_s >= c: 1 - 0.8
    np.testing.assert_allclose(term.offset_amount(ns, ng, c), expect, atol=1e-12)
    assert not term.offset_amount(ns, ng, 0.0).any()


def test_the_option_is_validated_and_off_restores_the_facet_shadows():
    with pytest.raises(ValueError, match=r"^terminator_offset: must be in \[0.0, 1.0\]"):
        core.render(sphere_scene(SIDE_SUN, w=16, h=12), shadows="shadow_volume",
                    shadow_options={"terminator_offset": 1.5})
    scene = sphere_scene(SIDE_SUN, w=80, h=60)
    r = core.Renderer(scene, shadow_options={"terminator_offset": 0.0})
    s = r.shadow("shadow_volume")
    from core.shadows import reach
    assert np.array_equal(s[0] > 0, reach(scene, r.surface())[0])     # exactly the geometric reach


def test_the_smooth_surface_on_threads_is_the_one_thread_one_to_the_bit(monkeypatch):
    # SmoothSurface.at's blocks spread over two threads (the reach and a light's moved samples ask it
    # on the render's threads): every value is its own sample's, so any blocks and threads agree.
    v, t = prim.uv_sphere(1.0, 12, 8)
    scene = Scene([Mesh(v, t)], [Material()], [SIDE_SUN], camera((0, -5, 0.6), (0, 0, 0), 160, 120))
    r = core.Renderer(scene)
    smooth = term.smooth_surface(r.base_geometry, r.surface())
    pos = np.flatnonzero(np.arange(len(smooth)) % 3 != 1)      # a scattered subset
    height, normal = smooth.at(pos)
    monkeypatch.setattr(term, "SAMPLES_PER_CHUNK", 200)
    monkeypatch.setattr(term, "MIN_THREAD_BLOCK", 100)
    calls = []
    real = term.threads.parallel_map
    monkeypatch.setattr(term.threads, "parallel_map",
                        lambda fn, items, n, *a: calls.append(len(list(items))) or real(fn, list(items), n, *a))
    for n_threads in (1, 2, 3):
        h, n = smooth.at(pos, n_threads)
        assert np.array_equal(h, height) and np.array_equal(n, normal), n_threads
    assert len(pos) > 1000 and min(calls) >= 5, calls
    assert np.array_equal(height, smooth.height[pos]) and np.array_equal(normal, smooth.normal[:, pos])


@pytest.mark.parametrize("segments, rings", [(12, 8), (48, 32)])
def test_the_deviation_bounds_how_far_the_smooth_normal_turns_from_the_facet(segments, rings):
    # SmoothSurface.deviation bounds |n_s - n_geo| at every sample (reached_samples leaves out the
    # samples whose facet faces the light by more than c + D / 2), and is no larger than its bound
    # 2 max |u_i - f| over the mesh's corner normals u_i (most samples lie inside a facet: below it).
    v, t = prim.uv_sphere(1.0, segments, rings)
    scene = Scene([Mesh(v, t)], [Material()], [SIDE_SUN], camera((0, -5, 0.6), (0, 0, 0), 160, 120))
    r = core.Renderer(scene)
    smooth = term.smooth_surface(r.base_geometry, r.surface())
    n_geo = np.take(r.surface().geometric_normals(), smooth.index, axis=1)
    seen = float(np.sqrt(((smooth.normal - n_geo) ** 2).sum(axis=0)).max())
    g = r.base_geometry
    corner = float(np.linalg.norm(g.corner_normal - g.face_normal[:, None, :], axis=2).max())
    assert 0.0 < seen <= smooth.deviation <= 2.0 * corner * (1.0 + 1e-5) + 2e-6
    assert seen > 0.7 * corner                        # (the samples reach near the corners)


AREA_LIGHTS = {
    "area beside": core.AreaLight((3.0, -0.5, 0.8), direction=(-1.0, 0.15, -0.25), size=1.2, intensity=30,
                                  name="area"),
    "wide area above": core.AreaLight((0.5, -1.0, 2.0), direction=(-0.2, 0.4, -1.0), size=3.0, size_y=1.0,
                                      shape="rectangle", intensity=30, name="wide"),
    "disk": core.AreaLight((-2.0, -1.0, 0.3), direction=(1.0, 0.4, -0.1), size=2.0, shape="disk", intensity=30,
                           name="disk"),
}


@pytest.mark.parametrize("light", list(AREA_LIGHTS) + list(LIGHTS))
@pytest.mark.parametrize("cutoff", [0.05, 0.1, 0.4])
@pytest.mark.parametrize("segments, rings", [(12, 8), (32, 16)])
def test_the_samples_left_out_of_the_offset_are_those_it_would_not_move(monkeypatch, light, cutoff,
                                                                          segments, rings):
    # reached_samples asks the smooth surface only where the facet faces the light by less than
    # c + D / 2 (and 2 c for a point, spot or sun): the samples, normals and moves are the same to the
    # bit as when every curved sample is asked, and some are left out.
    from core.shadows import reach as reach_fn  # (the function; the module below)
    reach_mod = importlib.import_module("core.shadows.reach")
    lt = AREA_LIGHTS.get(light) or LIGHTS[light]
    v, t = prim.uv_sphere(1.0, segments, rings)
    gv, gt = prim.plane(8.0, 2)
    meshes = [Mesh(v, t, transform=prim.translate_scale((0.0, 0.0, 1.0)), name="sphere"), Mesh(gv, gt, name="ground")]
    scene = Scene(meshes, [Material()], [lt], camera((0.5, -5, 1.6), (0, 0, 0.8), 200, 150))
    r = core.Renderer(scene)
    surface = r.surface()
    smooth = term.smooth_surface(r.base_geometry, surface)
    reached = reach_fn(scene, surface, smooth)[0]
    asked = []
    real_at = term.SmoothSurface.at
    monkeypatch.setattr(term.SmoothSurface, "at",
                        lambda self, pos, n=1: asked.append(len(pos)) or real_at(self, pos, n))
    new = reach_mod.reached_samples(surface, reached, smooth, lt, cutoff)
    real_facing = reach_mod._facing_less_than
    monkeypatch.setattr(reach_mod, "_facing_less_than",
                        lambda light, p, n, c, n_threads=1: np.ones(p.shape[1], dtype=bool))
    old = reach_mod.reached_samples(surface, reached, smooth, lt, cutoff)
    monkeypatch.setattr(reach_mod, "_facing_less_than", real_facing)
    assert old.moved_rows() is not None and new.moved_rows() is not None
    assert np.array_equal(new.offset, old.offset)
    assert np.array_equal(new.position, old.position) and np.array_equal(new.normal, old.normal)
    assert np.array_equal(new.distance, old.distance)
    assert (new.index == old.index if isinstance(old.index, slice) else np.array_equal(new.index, old.index))
    assert asked[0] < asked[1], asked                     # some were left out
