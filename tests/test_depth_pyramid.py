"""The depth pyramid of the soft maps (``pcss.DepthPyramid``) against a plain reduction.

Every level holds, per block of 2 x 2 blocks of the level below, their smallest and largest stored
depth, the side padded with +inf (smallest) and -inf (largest) where it is odd.  A map drawn in
tiles holds depths only inside its window (``pcss.tiles_window``, +inf elsewhere): its pyramid is
reduced inside the window only and must be the whole map's to the bit.
"""

import numpy as np
import pytest

from core.shadows import pcss


def plain_levels(stored, resolution):
    """The pyramid's levels 1, 2, ... as (side, side, 2) arrays of (smallest, -largest): each level
    from the whole one below, its odd side padded (the reference)."""
    lo = hi = stored.reshape(resolution, resolution).astype(np.float64)
    levels = []
    while lo.shape[0] > 1:
        if lo.shape[0] % 2:
            lo = np.pad(lo, ((0, 1), (0, 1)), constant_values=np.inf)
            hi = np.pad(hi, ((0, 1), (0, 1)), constant_values=-np.inf)
        s = lo.shape[0] // 2
        lo = lo.reshape(s, 2, s, 2).min(axis=(1, 3))
        hi = hi.reshape(s, 2, s, 2).max(axis=(1, 3))
        levels.append(np.stack([lo, -hi], axis=-1))
    return levels


def levels_of(pyramid):
    pairs = pyramid.pairs.view(pyramid.dtype).reshape(-1, 2)
    return [pairs[o:o + s * s].reshape(s, s, 2) for s, o in zip(pyramid.sides, pyramid.offsets)]


WINDOWS = [None, (0, 0, 0, 0), "whole", (8, 40, 16, 96), (0, 24, 56, 97), (73, 97, 0, 8), (3, 90, 5, 61),
           (96, 97, 96, 97), (17, 18, 40, 41)]


@pytest.mark.parametrize("resolution", [97, 128, 2])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("window", WINDOWS)
def test_a_windowed_pyramid_is_the_whole_maps_to_the_bit(resolution, dtype, window):
    if window == "whole":
        window = (0, resolution, 0, resolution)
    if window is not None:
        window = tuple(min(w, resolution) for w in window)
    rng = np.random.default_rng(resolution)
    stored = rng.uniform(1.0, 5.0, (resolution, resolution)).astype(dtype)
    stored[rng.random(stored.shape) < 0.2] = np.inf
    if window is not None:                     # +inf outside the window, as a map drawn in tiles
        y0, y1, x0, x1 = window
        inside = np.zeros(stored.shape, dtype=bool)
        inside[y0:y1, x0:x1] = True
        stored[~inside] = np.inf
        if y1 > y0 and x1 > x0:
            stored[y0, x0] = 1.5               # (a depth inside every window)
    stored = stored.reshape(-1)
    pyramid = pcss.DepthPyramid(stored, resolution, window)
    want = plain_levels(stored, resolution)
    got = levels_of(pyramid)
    assert pyramid.dtype == dtype and len(got) == len(want) and pyramid.count == sum(len(w) ** 2 for w in want)
    for g, w in zip(got, want):
        assert np.array_equal(g.astype(np.float64), w)
    if window is not None and window[1] > window[0] and window[3] > window[2]:
        assert np.isfinite(want[0][..., 0]).any(), "depths inside the window"


def test_a_one_texel_maps_pyramid_is_its_texel():
    pyramid = pcss.DepthPyramid(np.array([2.5], dtype=np.float32), 1)
    assert list(pyramid.sides) == [1] and pyramid.count == 1
    assert np.array_equal(pyramid.pairs.view(np.float32), [2.5, -2.5])
