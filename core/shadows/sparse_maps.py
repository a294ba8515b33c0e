"""An accelerator for shadow maps: render each map only at the texels its lookups read.

The plain algorithm (:mod:`core.shadows.shadow_map`) renders a whole map and
then looks it up.  A lookup reads the texels within pcf // 2 of its sample's
texel and no other, so this module first works out each sample's texel and
marks every texel its lookup reads (:func:`read_mask`).  When those are at
most :data:`SPARSE_FRACTION` of the map, the map is rendered at those texels
only (:class:`SparseDepth`, over :class:`core.raster.Texels`): the rasterizer
still sets up every triangle that meets a marked 8 x 8 tile and still cuts
it into rows, but each row yields fragments at its marked texels alone, and
the map is a list of their depths, not a res x res array.  When more are
marked (wide PCF filters), the whole map is rendered, skipping the triangles
that meet no marked tile (:class:`core.raster.Tiles`).  Either way every
texel a lookup reads holds what a whole map holds there, to the bit, so S is
the same as the plain algorithm's (tested).  Figures of what it saves are in
the benchmarks (bench/bench_shadows.py).

The soft filters of lights with a size (:mod:`core.shadows.pcss`) do not
use it: a blocker search reads hundreds of texels around each sample, so
those maps are rendered in the tiles the search regions reach, or whole
(:meth:`~core.shadows.shadow_map.LightMaps.soft_shadow`; the same S either way, tested).

It works on the plain module's :class:`~core.shadows.shadow_map.LightMaps`
and :class:`~core.shadows.shadow_map.DepthMap` through their methods (it
sits below that module, which calls it for ``shadow_map_render="where_read"``).
"""

from __future__ import annotations

from contextlib import nullcontext

import numpy as np

from .. import raster

TILE = 8                     # texels per side of the tiles of a densely read map
SPARSE_FRACTION = 0.2        # a map read at up to this fraction of its texels is rendered at those only


def read_mask(m, texels, pcf=1):
    """(res, res) bool: True at every texel of map ``m`` that lookups with a pcf x pcf filter read.

    ``texels``: (u, v, front) blocks of the samples, as
    :meth:`~core.shadows.shadow_map.DepthMap.project` and ``lookup_terms``
    give them.  A lookup reads the texels within pcf // 2 of its sample's
    texel that lie inside the map; the sample texels are marked on a map
    widened by that radius, which is then dilated by it (a box, one shifted
    OR per texel of radius and axis) and cropped.
    """
    res, r = m.resolution, pcf // 2
    side = res + 2 * r
    mask = np.zeros((side, side), dtype=bool)
    flat = mask.reshape(-1)
    for u, v, front in texels:
        fx, fy = np.floor(u), np.floor(v)
        if not (len(u) and front.all() and -r <= fx.min() and fx.max() < res + r
                and -r <= fy.min() and fy.max() < res + r):        # (a fitted map holds every sample)
            ok = front & (fx >= -r) & (fx < res + r) & (fy >= -r) & (fy < res + r)   # False for NaN
            fx, fy = fx[ok], fy[ok]
        flat[(fy.astype(np.int64) + r) * side + (fx.astype(np.int64) + r)] = True
    if r:
        grown = mask.copy()
        for d in range(1, r + 1):
            grown[:, d:] |= mask[:, :-d]
            grown[:, :-d] |= mask[:, d:]
        mask = grown.copy()
        for d in range(1, r + 1):
            mask[d:] |= grown[:-d]
            mask[:-d] |= grown[d:]
        mask = mask[r:r + res, r:r + res]
    return mask


class SparseDepth:
    """A map rendered at some texels only.

    Attributes
    ----------
    map : the DepthMap
    texels : :class:`core.raster.Texels`, the texels rendered
    order : (len(texels),) float64, their order depths (+inf = empty), in the order of ``texels.index``
    """

    def __init__(self, m, casters, texels, progress=None):
        self.map, self.texels = m, texels
        self.order = m.order_from_ndc(m.draw(casters, np.full(len(texels), np.inf), texels, progress))

    def stored(self, flat):
        """Order depth (K,) float64 at flat texel indices (K,) int64: +inf at the texels not rendered."""
        if len(self.texels) == 0:
            return np.full(len(flat), np.inf)
        rows, cols = np.divmod(flat, self.map.resolution)
        rank = np.minimum(self.texels.rank(rows, cols), len(self.texels) - 1)
        held = np.take(self.texels.index, rank) == flat
        return np.where(held, np.take(self.order, rank), np.inf)

    def depth_image(self):
        """The stored view depth as (res, res) float64, NaN where empty or not rendered."""
        res = self.map.resolution
        d = np.full(res * res, np.inf)
        d[self.texels.index] = np.abs(self.order)
        return np.where(np.isfinite(d), d, np.nan).reshape(res, res)

    def lookup(self, tap, pcf):
        """S (K,) float32 of a block of samples, :class:`~core.shadows.shadow_map.TapTest` ``tap``.

        The map holds exactly the texels these lookups read (:func:`read_mask`),
        so the in-map taps of one row of the filter are consecutive ranks of
        ``texels``: one rank search per row of taps, not per tap.  (Integers, with
        non-finite and far coordinates pinned outside the map, where the taps
        are masked anyway.)
        """
        res, r, all_in = tap.res, tap.r, tap.all_in
        last = len(self.texels) - 1
        if all_in:
            ix0, iy0 = tap.fx0.astype(np.int64), tap.fy0.astype(np.int64)
        else:
            ix0, iy0 = (np.clip(np.where(np.isfinite(f), f, -1.0 - r), -1.0 - r, res + r).astype(np.int64)
                        for f in (tap.fx0, tap.fy0))
        # Rank of the row's first tap inside the map, at column x_first, then of the
        # sample's own column: shift columns on (r everywhere when every tap is inside).
        x_first = ix0 - r if all_in else np.clip(ix0 - r, 0, res)
        shift = r if all_in else ix0 - x_first
        acc = None
        for dy in range(-r, r + 1):
            y = iy0 + dy
            centre = self.texels.rank(y if all_in else np.clip(y, 0, res - 1), x_first) + shift
            for dx in range(-r, r + 1):
                rank = centre + dx
                if all_in:
                    depth = np.take(self.order, rank)
                else:
                    depth = np.where(tap.inside(dx, dy), np.take(self.order, np.clip(rank, 0, last)), np.inf)
                lit = tap.lit(dx, dy, depth)
                acc = lit.astype(np.float32) if acc is None else acc + lit
        return acc if pcf == 1 else acc / np.float32(pcf * pcf)


def render_tiles(m, casters, mask, buffer=None, progress=None):
    """Render the whole map ``m`` exactly in the TILE x TILE tiles that hold a texel of ``mask``.

    Triangles that meet no such tile are skipped; texels outside them may
    stay empty.  ``buffer``: a (res * res,) float64 array to render into;
    ``progress``: per chunk of triangles (see DepthMap.draw).
    """
    n = m.resolution * m.resolution
    z = np.full(n, np.inf) if buffer is None else buffer
    if buffer is not None:
        z.fill(np.inf)
    m.z_ndc = z
    if mask.any():
        m.draw(casters, z, raster.Tiles.of_mask(mask, TILE), progress)
    return m


def shadow(lm, casters, pcf=1, bias_slope=1.0, progress=None, state=None, keep=None):
    """S (K,) float32 of every sample of LightMaps ``lm``, each map rendered where it is read.

    The same S as ``lm.shadow(casters, pcf, bias_slope, render="whole")``.
    One map is alive at a time; maps no sample reads are not rendered.
    ``state``: the render's ShadowState (timings, the whole-map buffer) or
    None.  ``keep``: a list that receives, per map, the SparseDepth or the
    DepthMap (rendered in the read tiles) that was looked up (for tests).
    """
    def stage(name):
        return nullcontext() if state is None else state.timings.stage(f"shadow_map: {name}")

    lit = np.zeros(len(lm), dtype=np.float32)
    per_map = list(lm.per_map())
    for i, (m, sel_all) in enumerate(per_map):
        message = f"shadow map: {lm.light.name} {m.name}"
        if progress is not None:
            progress(i / len(per_map), message)
        # The map's render (per chunk of casters) covers most of its part of the progress.
        drawn = None if progress is None else (
            lambda f, _, i=i, message=message: progress((i + 0.1 + 0.8 * f) / len(per_map), message))
        blocks = lm.blocks(sel_all)
        with stage("lookup terms"):
            terms = [lm.lookup_terms(m, sel) for sel in blocks]
        with stage("read mask"):
            mask = read_mask(m, [(t.u, t.v, t.front) for t in terms], pcf)
        if np.count_nonzero(mask) <= SPARSE_FRACTION * mask.size:
            with stage("render"):
                sparse = SparseDepth(m, casters, raster.Texels(mask, m.resolution, m.resolution), drawn)
            with stage("lookups"):
                for sel, t in zip(blocks, terms):
                    tap = lm.tap_test(m, sel, t, pcf, bias_slope)
                    lit[sel] = (sparse.lookup(tap, pcf) if len(sparse.texels)
                                else lm.lookup(m, sel, t, pcf, bias_slope, sparse.stored))
            if keep is not None:
                keep.append(sparse)
        else:
            buffer = None if state is None or keep is not None else state.take_map_buffer(m.resolution ** 2)
            with stage("render"):
                render_tiles(m, casters, mask, buffer, drawn)
            with stage("lookups"):
                for sel, t in zip(blocks, terms):
                    lit[sel] = lm.lookup(m, sel, t, pcf, bias_slope)
            if keep is not None:
                keep.append(m)
                continue
            if state is not None:
                state.give_map_buffer(m.z_ndc)
            m.release()
    return lit
