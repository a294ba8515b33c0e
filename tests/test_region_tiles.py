"""pcss.region_tiles against a slow loop over the samples and their boxes.

The fast version forms each box's ends once, takes the tiles by a division
by the (power of two) tile size in floating point, and counts each run of
equal pyramid blocks of the narrowing once; the tiles must be exactly those
a per-sample loop marks, for any tile size, with samples behind the view,
beyond the map's sides, at NaN or infinite coordinates and with infinite
scales.
"""

import math

import numpy as np
import pytest
from scenes import box, camera, ground, sphere

import core
from core.shadows import pcss
from core.shadows import shadow_map as sm


def _blocks(light, resolution):
    scene = core.Scene([ground(8.0, 4), box(1.0, (0, 0, 0.5)), sphere(0.5, (1.5, 0.8, 0.6), 16, 8)],
                       [core.Material()], [light], camera((5, -6, 5), (0, 0, 0.3), 80, 60))
    renderer = core.Renderer(scene, threads=1)
    geometry, surface = renderer.base_geometry, renderer.surface()
    state = core.shadows.ShadowState(scene, geometry, surface)
    opts = core.shadows.validated_options({"shadow_filter": "pcss", "shadow_map_resolution": resolution})
    reached = state.reach(opts["terminator_offset"])
    samples = core.shadows.reached_samples(surface, reached[0], None, light)
    lm = sm.light_maps(light, geometry, samples.position, samples.normal, sm.read_options(opts))
    m, sel_all = next(iter(lm.per_map()))
    dtype = np.float32 if lm.clip_from_world is None else np.float64
    return m, [(lm.soft_block(m, sel, 1.0, dtype), sm._pick(lm.soft.scale, sel).copy())
               for sel in lm.soft_blocks(sel_all, 1)]


def _spoil(blocks, rng, infinite=False):
    """Every 29th sample (regions that overlap less), and some samples behind the view, beyond the
    sides, at NaN or infinite u or v (``infinite``: and one infinite scale, whose region is the whole
    map)."""
    blocks = [(blk.subset(np.arange(0, len(scale), 29)), scale[::29].copy()) for blk, scale in blocks]
    for blk, scale in blocks:
        k = len(scale)
        pick = rng.choice(k, size=min(k, 18), replace=False)
        a, b, c, d, e, g = np.array_split(pick, 6)
        blk.front[a] = False
        blk.u[b] = -50.0 - 10 * np.arange(len(b))
        blk.v[c] = blk.res + 3.0 + np.arange(len(c))
        blk.u[d] = np.nan
        blk.v[e] = np.inf
        blk.u[g] = 0.5                  # on the map's edge
        if infinite:
            scale[g[:1]] = np.inf
    return blocks


def _slow_mask(resolution, blocks, size, narrowing):
    n = -(-resolution // size)
    mask = np.zeros((n, n), dtype=bool)
    layout = pcss.DepthPyramid.layout(resolution) if narrowing else None
    for blk, scale in blocks:
        ru, rv = blk.extent(scale)
        for j in range(len(scale)):
            u, v, a, b = float(blk.u[j]), float(blk.v[j]), float(ru[j]), float(rv[j])
            if not (blk.front[j] and math.isfinite(u) and math.isfinite(v)):
                continue
            if not (u + a >= -1 and u - a < resolution + 1 and v + b >= -1 and v - b < resolution + 1):
                continue
            x0, x1, y0, y1 = (min(max(math.floor(c), 0), resolution - 1) // size if math.isfinite(c)
                              else (0 if c < 0 else (resolution - 1) // size)
                              for c in (u - a - 1.0, u + a + 1.0, v - b - 1.0, v + b + 1.0))
            mask[y0:y1 + 1, x0:x1 + 1] = True
        if narrowing:
            ok = blk.front & np.isfinite(blk.u) & np.isfinite(blk.v)
            for x0, x1, y0, y1 in zip(*pcss.narrowing_boxes(blk, scale, layout, ok)):     # texel ends excluded
                mask[y0 // size:-(-y1 // size), x0 // size:-(-x1 // size)] = True
    return mask


@pytest.mark.parametrize("size", [4, 6, 8, 16])
@pytest.mark.parametrize("light", ["spot", "sun", "area"])
def test_the_tiles_are_those_a_loop_over_the_samples_marks(light, size):
    lights = {"spot": core.SpotLight((1.0, -1.0, 4.0), (-0.2, 0.2, -1.0), cutoff_deg=40.0, radius=0.3),
              "sun": core.DirectionalLight((0.4, 0.5, -1.0), angle_deg=4.0),
              "area": core.AreaLight((0.3, 0.1, 3.5), (0.0, 0.0, -1.0), size=0.8)}
    resolution = 521                     # odd: no tile size divides it
    m, blocks = _blocks(lights[light], resolution)
    blocks = _spoil(blocks, np.random.default_rng(size), infinite=size == 16)
    masks = []
    for narrowing in (False, True):
        slow = _slow_mask(resolution, blocks, size, narrowing)
        masks.append(slow)
        assert 0 < slow.mean() < (1 if size < 16 else 1.01)
        with np.errstate(invalid="ignore"):
            fast = pcss.region_tiles(resolution, blocks, size, narrowing)
        if slow.mean() > pcss.WHOLE_FRACTION:
            assert fast is None
        else:
            assert fast is not None and fast.size == size
            np.testing.assert_array_equal(fast.mask, slow)
    if size < 16:             # the narrowing's pyramid blocks reach tiles the boxes of the taps do not
        assert masks[1].sum() > masks[0].sum()
