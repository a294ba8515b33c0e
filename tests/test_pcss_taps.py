"""PCSS's tap step (core.shadows.pcss.Block.tap) against the plain expressions, to the bit.

``Block.tap`` writes its steps into buffers it reuses from tap to tap (and from piece to piece
of the tap loops, :data:`core.shadows.pcss.TAP_CHUNK`).  Each of its results must be what the
plain NumPy expressions below give, in their dtype: the search's taps are float32 in a world
map, but the filter's scales (and so its taps' texel vectors) are float64, and a buffer in the
block's float32 would round the filter's thresholds differently.
"""

import numpy as np
import pytest

import core
from core.shadows import pcss
from tests.scenes import box, camera, ground, sphere

pytest.importorskip("embreex")


def plain_tap(block, vectors, all_in, a, b, stored):
    """The tap as plain expressions, each a new array (the reference)."""
    pu, qu, pv, qv = vectors
    fx = np.floor(a * pu + block.u + b * qu)
    fy = np.floor(a * pv + block.v + b * qv)
    res = block.res
    if all_in:
        depth = np.take(stored, (fy.astype(np.int64) * res + fx.astype(np.int64)))
    else:
        inside = block.front & (fx >= 0) & (fx < res) & (fy >= 0) & (fy < res)
        flat = np.where(inside, fy, 0).astype(np.int64) * res + np.where(inside, fx, 0).astype(np.int64)
        depth = np.where(inside, np.take(stored, flat), np.inf)
    lift = block.gu * fx + block.gv * fy + block.lift0
    if block.perspective:
        plane = block.depth2 / (block.depth - np.minimum(lift, block.lift_max))
    else:
        plane = lift + block.depth
    return depth, block.sign * plane - block.bias


def scene(light):
    meshes = [ground(6.0, 4), sphere(0.5, (0, 0, 0.5), 24, 12, name="ball"),
              box((0.2, 0.2, 1.5), (1.0, 0.3, 0.75), name="post")]
    return core.Scene(meshes, [core.Material()], [light], camera((0, -6, 5), (0, 0, 0), 96, 72))


LIGHTS = {
    "spot": lambda: core.SpotLight((1.5, -1.5, 3), (-0.4, 0.4, -1), cutoff_deg=40, radius=0.3, name="spot"),
    "area": lambda: core.AreaLight((0.5, -0.3, 3), (0, 0, -1), size=1.6, name="square"),
    "sun": lambda: core.DirectionalLight((-0.4, 0.3, -1), angle_deg=10, name="sun"),
    "point": lambda: core.PointLight((0.2, 0.1, 1.9), radius=0.25, name="point"),
}


@pytest.mark.parametrize("technique", ["shadow_map", "psm"])
@pytest.mark.parametrize("name", list(LIGHTS))
def test_every_tap_is_the_plain_expressions_to_the_bit(name, technique, monkeypatch):
    tap = pcss.Block.tap
    seen = {"taps": 0, "float64 vectors": 0, "edge": 0}

    def checked(block, vectors, all_in, a, b, stored):
        depth, threshold = tap(block, vectors, all_in, a, b, stored)
        want_depth, want_threshold = plain_tap(block, vectors, all_in, a, b, stored)
        assert depth.dtype == want_depth.dtype and threshold.dtype == want_threshold.dtype
        assert np.array_equal(depth, want_depth) and np.array_equal(threshold, want_threshold)
        seen["taps"] += 1
        seen["float64 vectors"] += vectors[0].dtype == np.float64
        seen["edge"] += not all_in
        return depth, threshold
    monkeypatch.setattr(pcss.Block, "tap", checked)
    monkeypatch.setattr(pcss, "TAP_CHUNK", 211)              # in pieces, into the same buffers
    options = {"shadow_filter": "pcss", "shadow_map_resolution": 256}
    s = np.asarray(core.Renderer(scene(LIGHTS[name]()), threads=1, shadow_options=options).shadow(technique))
    assert np.count_nonzero((s > 0.05) & (s < 0.95)) > 10, "a penumbra"
    assert seen["taps"] > 40 and seen["float64 vectors"] > 0, seen


def plain_bounds(pyramid, u, v, ru, rv, fine):
    """DepthPyramid.bounds from the floating-point blocks of :meth:`DepthPyramid.blocks` (the reference)."""
    level, _, side, bx0, bx1, by0, by1, dt = pyramid.blocks(u, v, ru, rv, fine)
    base = np.take(pyramid.offsets.astype(dt), level)
    cols, rows = (bx0, bx1), (by0, by1)
    if fine:
        cols, rows = (bx0, np.minimum(bx0 + 1.0, bx1), bx1), (by0, np.minimum(by0 + 1.0, by1), by1)
    pairs = [np.take(pyramid.pairs, (r * side + base + c).astype(np.intp)).view(pyramid.dtype).reshape(-1, 2)
             for r in rows for c in cols]
    both = np.minimum.reduce(pairs)
    return both[:, 0], -both[:, 1]


@pytest.mark.parametrize("resolution", [256, 97, 2])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_the_pyramids_bounds_are_its_blocks_to_the_bit(resolution, dtype):
    rng = np.random.default_rng(resolution)
    stored = rng.uniform(1.0, 5.0, resolution * resolution).astype(dtype)
    stored[rng.random(len(stored)) < 0.3] = np.inf
    pyramid = pcss.DepthPyramid(stored, resolution)
    k = 4000
    u, v = (rng.uniform(-20, resolution + 20, k).astype(dtype) for _ in range(2))
    u[:50] = np.floor(u[:50])                       # whole texels, and regions of every width
    ru, rv = (np.concatenate([np.zeros(100), rng.exponential(8.0, k - 200), rng.uniform(0, 3 * resolution, 100)])
              .astype(ru_dtype) for ru_dtype in (dtype, np.float64))
    for fine in (False, True):
        lo, hi = pyramid.bounds(u, v, ru, rv, fine=fine)
        want_lo, want_hi = plain_bounds(pyramid, u, v, ru, rv, fine)
        assert np.array_equal(lo, want_lo) and np.array_equal(hi, want_hi)
        assert pyramid.bounds(u, v, ru, rv, highest=False, fine=fine)[1] is None


def plain_search(sub, soft, ids, scale, ru, rv, stored, cone):
    """The search's tap loop as plain expressions over the whole block (the reference)."""
    taps, rotation = pcss.unit_taps(soft.search, soft.shape, ids, soft.light, soft.seed, pcss.SEARCH_SALT,
                                    sub.u.dtype)
    vectors, all_in = sub.placed(scale, rotation, ru, rv)
    count, total = np.zeros(len(sub.u), dtype=np.int64), np.zeros(len(sub.u))
    for a, b, n in taps:
        depth, threshold = plain_tap(sub, vectors, all_in, a, b, stored)
        if cone:
            threshold = np.minimum(threshold, sub.sign * pcss.accept_depth(sub.m.projection, sub.depth, n * scale))
        blocked = depth < threshold
        count += blocked
        total = np.where(blocked, total + depth, total)
    return count, total


def plain_filter(sub, soft, ids, scale, ru, rv, stored):
    taps, rotation = pcss.unit_taps(soft.taps, soft.shape, ids, soft.light, soft.seed, pcss.FILTER_SALT,
                                    sub.u.dtype, with_norm=False)
    vectors, all_in = sub.placed(scale, rotation, ru, rv)
    count = np.zeros(len(sub.u), dtype=np.int64)
    for a, b, _ in taps:
        depth, threshold = plain_tap(sub, vectors, all_in, a, b, stored)
        count += threshold <= depth
    return count


@pytest.mark.parametrize("technique", ["shadow_map", "psm"])
@pytest.mark.parametrize("name", list(LIGHTS))
def test_the_tap_loops_count_as_the_plain_loops_to_the_bit(name, technique, monkeypatch):
    """The search's counts and depth sums and the filter's counts, in pieces into reused buffers and
    small counters, against plain loops over the whole block."""
    search, filt = pcss._search_taps, pcss._filter_taps
    seen = {"search": 0, "filter": 0}

    def checked_search(sub, soft, ids, scale, ru, rv, stored, cone):
        count, total = search(sub, soft, ids, scale, ru, rv, stored, cone)
        want_count, want_total = plain_search(sub, soft, ids, scale, ru, rv, stored, cone)
        assert np.array_equal(count, want_count) and np.array_equal(total, want_total)
        assert total.dtype == np.float64
        seen["search"] += int(np.count_nonzero(count))
        return count, total

    def checked_filter(sub, soft, ids, scale, ru, rv, stored):
        count = filt(sub, soft, ids, scale, ru, rv, stored)
        assert np.array_equal(count, plain_filter(sub, soft, ids, scale, ru, rv, stored))
        seen["filter"] += int(np.count_nonzero((count > 0) & (count < soft.taps)))
        return count
    monkeypatch.setattr(pcss, "_search_taps", checked_search)
    monkeypatch.setattr(pcss, "_filter_taps", checked_filter)
    monkeypatch.setattr(pcss, "TAP_CHUNK", 211)
    options = {"shadow_filter": "pcss", "shadow_map_resolution": 256, "pcss_filter_samples": 300}
    core.Renderer(scene(LIGHTS[name]()), threads=1, shadow_options=options).shadow(technique)
    assert seen["search"] > 20 and seen["filter"] > 10, seen
