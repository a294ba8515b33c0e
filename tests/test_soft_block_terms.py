"""The soft lookups' blocks from their shortcuts against the plain per-sample rows.

An area light's and a sun's half-axes are one pair for every sample: the
blocks take them as (3, 1) columns (SoftFilter.block_axes) instead of
(3, K) rows repeated per sample, and an orthographic map's terms rotate the
normals once.  Every Block field must be the one the repeated rows and the
plain DepthMap calls give, to the bit, for world maps and PSM's.
"""

import numpy as np
import pytest
from scenes import box, camera, ground, sphere

import core
from core import raster
from core.shadows import pcss, psm
from core.shadows import shadow_map as sm
from core.transforms import view_from_world

LIGHTS = {
    "area": core.AreaLight((0.3, 0.1, 3.5), (0.05, -0.1, -1.0), size=1.2, size_y=0.6, shape="rectangle"),
    "disk": core.AreaLight((0.3, 0.1, 3.5), (0.0, 0.0, -1.0), size=0.8, shape="disk"),
    "sun": core.DirectionalLight((0.4, 0.5, -1.0), angle_deg=8.0),
    "spot": core.SpotLight((1.0, -1.0, 4.0), (-0.2, 0.2, -1.0), cutoff_deg=40.0, radius=0.3),
}


def _scene(light):
    return core.Scene([ground(8.0, 4), box(1.0, (0, 0, 0.5)), sphere(0.5, (1.5, 0.8, 0.6), 16, 8)],
                      [core.Material()], [light], camera((5, -6, 5), (0, 0, 0.3), 96, 72))


def _geometry(light):
    return core.Renderer(_scene(light), threads=1).base_geometry


def _maps(light, technique):
    scene = _scene(light)
    renderer = core.Renderer(scene, threads=1)
    geometry, surface = renderer.base_geometry, renderer.surface()
    state = core.shadows.ShadowState(scene, geometry, surface)
    opts = core.shadows.validated_options({"shadow_filter": "pcss", "shadow_map_resolution": 256,
                                           "psm_resolution": 256})
    reached = state.reach(opts["terminator_offset"])
    samples = core.shadows.reached_samples(surface, reached[0], None, light)
    if technique == "psm":
        lm, _ = psm.maps_and_casters(light, scene.camera, geometry, samples.position, samples.normal,
                                     psm.read_options(opts), state.closed_orientation())
        return lm
    return sm.light_maps(light, geometry, samples.position, samples.normal, sm.read_options(opts))


def _plain_block(lm, m, sel, dtype):
    """The Block as made from (3, K) rows of the half-axes and the plain DepthMap calls."""
    points, normals = sm._pick(lm.points, sel, axis=1), sm._pick(lm.normals, sel, axis=1)
    e1, e2 = lm.soft.axes(slice(None) if sel is None else sel)
    assert e1.shape == points.shape
    if lm.clip_from_world is None:
        terms = m.lookup_terms(points, normals)._replace(gu=None, gv=None)
        slopes = m.signed_slopes(points, normals)
        kernel = m.texel_jacobian(points, e1, e2)
    else:
        terms, slopes = lm.lookup_terms(m, sel), m.signed_slopes(points, normals)
        kernel = pcss.kernel_texels(lambda p: m.project(lm.to_space(p))[:2],
                                    sm._pick(lm.world_points, sel, axis=1), e1, e2)
    return pcss.Block(m, terms, slopes, lm.bias(sel), 1.0, kernel, dtype)


@pytest.mark.parametrize("technique", ["shadow_map", "psm"])
@pytest.mark.parametrize("name", sorted(LIGHTS))
def test_a_block_holds_what_the_plain_rows_give(name, technique):
    lm = _maps(LIGHTS[name], technique)
    assert lm.soft is not None and len(lm) > 100
    dtype = np.float32 if lm.clip_from_world is None else np.float64
    e1, e2 = lm.soft.block_axes(slice(None))
    assert e1.shape == ((3, 1) if name != "spot" else (3, len(lm)))
    checked = 0
    for m, sel_all in lm.per_map():
        for sel in lm.soft_blocks(sel_all, 2):
            fast, plain = lm.soft_block(m, sel, 1.0, dtype), _plain_block(lm, m, sel, dtype)
            for field in pcss.Block.FIELDS:
                a, b = getattr(fast, field), getattr(plain, field)
                assert a.shape == b.shape and a.dtype == b.dtype, field
                np.testing.assert_array_equal(a, b, err_msg=field)
            checked += 1
    assert checked


def test_one_column_of_axes_is_each_samples_own():
    lm = _maps(LIGHTS["sun"], "shadow_map")
    m = lm.maps[0]
    points = lm.points
    e1, e2 = lm.soft.block_axes(slice(None))
    column = m.texel_jacobian(points, e1, e2)
    rows = m.texel_jacobian(points, *lm.soft.axes(slice(None)))
    for c, r in zip(column, rows):
        assert c.shape == (1,) and r.shape == (len(lm),)
        np.testing.assert_array_equal(np.broadcast_to(c, r.shape), r)
        assert np.all(r != 0) or np.all(r == 0)


@pytest.mark.parametrize("name", ["spot", "sun"])
def test_a_block_made_in_pieces_is_the_block_made_whole(name, monkeypatch):
    lm = _maps(LIGHTS[name], "shadow_map")
    k = len(lm)
    for sel in (slice(0, k), slice(3, k - 5), slice(1, k, 3), np.arange(2, k, 2)):
        monkeypatch.setattr(sm, "SOFT_TERMS_PER_CHUNK", 1 << 30)
        whole = lm.soft_block(lm.maps[0], sel, 1.0, np.float32)
        monkeypatch.setattr(sm, "SOFT_TERMS_PER_CHUNK", 37)                # pieces of 37 samples, and a rest
        pieces = lm.soft_block(lm.maps[0], sel, 1.0, np.float32)
        n = len(range(k)[sel]) if isinstance(sel, slice) else len(sel)
        assert n > 2 * 37 and len(pieces.u) == n
        for field in pcss.Block.FIELDS:
            np.testing.assert_array_equal(getattr(pieces, field), getattr(whole, field), err_msg=field)
        assert (pieces.res, pieces.sign, pieces.perspective) == (whole.res, whole.sign, whole.perspective)


@pytest.mark.parametrize("name", ["spot", "area", "point"])
def test_the_widening_is_the_largest_extent_of_every_sample(name, monkeypatch):
    """SoftFilter.widen prunes by a bound and works in pieces: its factor must be that of the exact
    extent of every sample's search region, however the pieces fall."""
    light = {"spot": LIGHTS["spot"], "point": core.PointLight((0.5, -0.5, 2.5), radius=0.4),
             "area": core.AreaLight((0.2, 0.1, 9.0), (0.0, 0.0, -1.0), size=2.0)}[name]   # (its one map)
    lm = _maps(light, "shadow_map")
    soft, points = lm.soft, lm.world_points
    position = np.asarray(light.position, dtype=np.float64)
    near, far = sm.depth_range(position, points, _geometry(light))
    if name == "point":
        probes = [(probe, np.nonzero(lm.face == i)[0]) for i, probe in enumerate(sm.cube_maps(position, near, far,
                                                                                               256, 1))]
    else:                                        # the light's one map, its samples all in front
        assert lm.kind == "perspective"
        probes = [(sm.DepthMap(lm.maps[0].view_from_space, "perspective", 256, near, far, tan_half=0.8), None)]
    checked = 0
    for probe, sel in probes:
        if sel is not None and len(sel) == 0:
            continue
        idx = np.arange(len(lm)) if sel is None else sel
        p = points[:, idx]
        x, y, v = probe.image(p, with_view=True)
        e1, e2 = soft.axes(idx)
        k1u, k1v, k2u, k2v = probe.texel_jacobian(p, e1, e2, v)
        per_texel = 2.0 * probe.tan_half / probe.resolution
        s = soft.scale[idx]
        extent = np.maximum(np.abs(x) + s * (np.abs(k1u) + np.abs(k2u)) * per_texel,
                            np.abs(y) + s * (np.abs(k1v) + np.abs(k2v)) * per_texel)
        assert (v[2] < 0).all()                  # every sample in front of its probe
        base = float(extent.max()) / 1.25        # a factor between 1 and MAX_WIDEN
        expected = min(max(float(extent.max()) / base, 1.0), pcss.MAX_WIDEN)
        assert 1.0 < expected < pcss.MAX_WIDEN
        for chunk in (1 << 30, 37):              # one piece, and pieces of 37 samples
            monkeypatch.setattr(pcss, "WIDEN_PER_CHUNK", chunk)
            got = soft.widen(probe, base, points, sel)
            assert got == expected
            if sel is None:              # the caller's image: the same factor
                assert soft.widen(probe, base, points, None, probe.image(points, with_view=True)) == got
        checked += 1
    assert checked


@pytest.mark.parametrize("k", [5, 3071, 3073, 20000, 100_003])
def test_a_suns_search_extent_from_its_one_pair_is_that_of_the_repeated_rows(k):
    """SoftFilter.world_extent takes a sun's half-axes as (3, K) views of one column: the blocked
    products must give what the (3, K) rows repeated in memory give, for any K and block split."""
    rng = np.random.default_rng(k)
    light = core.DirectionalLight((0.4, 0.5, -1.0), angle_deg=7.0)
    soft = object.__new__(pcss.SoftFilter)
    soft.light, soft._pair, soft._axes = light, pcss.constant_axes(light), None
    soft.points = rng.normal(size=(3, k))
    soft.scale = rng.uniform(0.0, 3.0, k)
    axes = view_from_world(np.zeros(3), light.direction)[:2, :3]
    fast = soft.world_extent(axes)
    e1, e2 = soft.e1, soft.e2                       # the rows repeated per sample
    assert e1.shape == (3, k) and e1.flags.c_contiguous
    slow = max(float((soft.scale * (np.abs(raster.blocked_product(np.asarray(r), e1))
                                    + np.abs(raster.blocked_product(np.asarray(r), e2)))).max()) for r in axes)
    assert fast == slow > 0
