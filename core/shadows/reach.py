"""Where a light can reach a camera sample at all: the test every technique shares.

S is 0 for every technique where the light cannot reach a sample: when the
light is behind the visible side of the surface (n_geo . l <= 0; the surface
itself blocks it, slide 62) or outside a spotlight's cone (spot = 0, slide
41; the lamp's housing blocks it).  The lighting term is 0 there already
(for flat shading exactly; with interpolated normals a sliver at the
terminator of a smooth surface turns dark, as it does with any ray-traced
shadow of a closed mesh, whose ray runs through the object).  It makes every
technique agree on samples where shadows cannot show, so that
:func:`core.shadows.score` and the mismatch pictures report only differences
one can see, and it spares work: rays and map lookups run only where the
light reaches.

Smooth-shaded meshes (:mod:`.terminator`): with ``terminator_offset`` > 0 a
sample on a curved triangle is also reached where its interpolated normal
faces the light (n_s . l > 0, and inside the cone, as above) and the
terminator offset lifts it off its facet (height > 0): the smooth shading
lights it, so its shadow is taken (at the lifted point) instead of being
forced dark by the facet.  Flat triangles, and every sample the geometric
test reaches, are decided as before.
"""

from __future__ import annotations

import numpy as np

from .. import threads
from ..lighting import spot_factor
from ..scene import AreaLight, DirectionalLight, SpotLight
from .technique import Samples
from .terminator import along_view, offset_amount

SAMPLES_PER_CHUNK = 1 << 16   # the facet test's blocks of samples, spread over the threads


def reach(scene, surface, smooth=None, n_threads=1):
    """Where each light can reach the visible side of each covered sample, (L, K) bool.

    False where the light is behind the visible side (n_geo . l <= 0, with
    the geometric normal turned towards the viewer), outside a spot cone,
    or at the light's own position; for an area light, where no part of it
    is above the tangent plane or the sample is behind the light.

    ``smooth``: the :class:`~core.shadows.terminator.SmoothSurface` of the
    samples on curved triangles, or None (the terminator offset is off):
    those of its samples the geometric test leaves out are reached by the
    same tests with their interpolated normal, where they are lifted
    (height > 0).  ``n_threads``: the facet test runs in blocks of
    SAMPLES_PER_CHUNK samples on that many threads (each sample's answer
    is its own: the same for any count).
    """
    out = np.empty((len(scene.lights), surface.count), dtype=bool)
    normal_geo = surface.geometric_normals(n_threads)      # made here, not in the blocks
    spans = threads.ranges(surface.count, SAMPLES_PER_CHUNK)
    for i, light in enumerate(scene.lights):      # a loop over lights, vectorized over samples
        def facet(span, i=i, light=light):
            sl = slice(*span)
            out[i, sl] = _reach_light(light, surface.position[:, sl], normal_geo[:, sl])

        threads.parallel_map(facet, spans, n_threads)
        if smooth is not None:
            # The smooth surface is made only where the facet test left a curved sample out.
            pos = np.flatnonzero(~np.take(out[i], smooth.index))
            if len(pos):
                height, normal = smooth.at(pos, n_threads)
                pick = np.flatnonzero(height > 0)
                sel = np.take(smooth.index, np.take(pos, pick))
                out[i, sel] = _reach_light(light, np.take(surface.position, sel, axis=1),
                                           np.take(normal, pick, axis=1))
    return out


def _reach_light(light, position, n):
    """(k,) bool: the light reaches the points (3, k) on the side of the unit normals n (3, k)."""
    if isinstance(light, DirectionalLight):
        to_light = -np.asarray(light.direction, dtype=np.float64)
        return n[0] * to_light[0] + n[1] * to_light[1] + n[2] * to_light[2] > 1e-9
    if isinstance(light, AreaLight):
        return _area_reach(light, position, n)
    v = np.asarray(light.position, dtype=np.float64)[:, None] - position
    dist = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    # A tolerance in the cosine makes a light lying in a surface's plane (n . l = 0
    # up to rounding) graze it for every technique alike, instead of at random.
    ok = (n[0] * v[0] + n[1] * v[1] + n[2] * v[2] > 1e-9 * dist) & (dist > 0)
    if isinstance(light, SpotLight):
        sel = np.nonzero(ok)[0]
        # The same cone test as the lighting (core.lighting.spot_factor).
        ok[sel] = spot_factor(light, (-v[:, sel] / dist[sel]).T) > 0
    return ok


def _area_reach(light, position, n):
    """(K,) bool: an area light is in front of the sample's tangent plane (in part) and faces the sample."""
    c = np.asarray(light.position, dtype=np.float64)[:, None]
    v = c - position
    dist = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    d = light.direction
    front = -(d[0] * v[0] + d[1] * v[1] + d[2] * v[2]) > 1e-9 * dist
    sx = np.abs(n[0] * light.axis_x[0] + n[1] * light.axis_x[1] + n[2] * light.axis_x[2]) * (0.5 * light.size)
    sy = np.abs(n[0] * light.axis_y[0] + n[1] * light.axis_y[1] + n[2] * light.axis_y[2]) * (0.5 * light.size_y)
    support = sx + sy if light.shape in ("square", "rectangle") else np.sqrt(sx * sx + sy * sy)
    return front & (n[0] * v[0] + n[1] * v[1] + n[2] * v[2] + support > 1e-9 * dist)


def _columns(a, idx, n_threads):
    """``np.take(a, idx, axis=-1)`` of (C, K) rows or a (K,) row, in blocks of SAMPLES_PER_CHUNK over the threads."""
    if n_threads <= 1 or len(idx) <= SAMPLES_PER_CHUNK:
        return np.take(a, idx, axis=-1)
    out = np.empty(a.shape[:-1] + (len(idx),), dtype=a.dtype)
    rows = [(a, out)] if a.ndim == 1 else list(zip(a, out))

    def block(span):
        sl = slice(*span)
        for source, target in rows:
            np.take(source, idx[sl], out=target[sl])

    threads.parallel_map(block, threads.ranges(len(idx), SAMPLES_PER_CHUNK), n_threads)
    return out


def reached_samples(surface, reached, smooth=None, light=None, cutoff=0.0, n_threads=1):
    """:class:`~core.shadows.technique.Samples` of the samples one light reaches.

    ``reached`` : (K,) bool, a row of :func:`reach`.  The index is a slice of
    every sample where the light reaches them all (then the rows are the
    surface's own, no copies), else their indices.

    ``smooth``, ``light``, ``cutoff``: with a
    :class:`~core.shadows.terminator.SmoothSurface` and ``cutoff`` =
    ``terminator_offset`` > 0, the samples on curved triangles are moved by
    the terminator offset, faded in by :func:`~core.shadows.terminator.offset_amount`
    for ``light``; their normal is the interpolated one where the facet
    faces away from the light (the samples only the smooth shading reaches).
    Samples on flat triangles keep the surface's rows to the bit.
    ``n_threads``: the gathers and the facing test over every reached
    sample run in blocks on that many threads (the same rows for any count).
    """
    normal_geo = surface.geometric_normals(n_threads)
    if reached.all():
        samples = Samples(slice(None), surface.position, normal_geo, surface.distance)
        idx = None
    else:
        idx = np.flatnonzero(reached)
        samples = Samples(idx, _columns(surface.position, idx, n_threads), _columns(normal_geo, idx, n_threads),
                          _columns(surface.distance, idx, n_threads))
    if smooth is None or cutoff <= 0 or len(samples) == 0:
        return samples
    # The curved samples among the reached ones: where in smooth (mine), and where in samples (at).
    if idx is None:
        mine, at = np.arange(len(smooth)), smooth.index
    else:
        mine = np.flatnonzero(np.take(reached, smooth.index))
        rank = np.cumsum(reached, dtype=np.int64)            # 1 + a reached sample's place among them
        at = np.take(rank, np.take(smooth.index, mine))
        at -= 1
        del rank
    if len(mine) == 0:
        return samples
    # Only samples whose facet turns less than c + D / 2 towards the light can move, D the smooth
    # surface's bound of |n_s - n_geo| (SmoothSurface.deviation): n_s . l >= n_geo . l - D, so with
    # n_geo . l >= c + D / 2 the fade is 0 (2 - (n_geo . l + n_s . l) / c <= 0 below c,
    # 1 - n_geo . l / c <= 0 above it), whatever gates it.  A point, spot or sun light lights only
    # where 0 < n_s . l, which gives 2 c as well (the smaller one is taken); an area light lights a
    # smooth surface that turns away from its centre too (n_s . l < 0, its rim above the tangent
    # plane), where only D bounds it.  They are found on the curved samples' rows, gathered once for
    # the moved ones too (a stream over every reached sample's rows was slower: 26.6 against 24.1 ms
    # of reached_samples on the benchmark's area light, 39 against 28 on its spot, one thread),
    # unnormalized, with a margin above any rounding; the fade itself is then computed as before
    # (the samples left out keep their rows: fade 0, and n_geo . l > 0).
    limit = cutoff + 0.5 * smooth.deviation
    if not isinstance(light, AreaLight):
        limit = min(limit, 2.0 * cutoff)
    p = _columns(samples.position, at, n_threads)
    ng = _columns(samples.normal, at, n_threads)
    near = np.flatnonzero(_facing_less_than(light, p, ng, limit + 1e-6, n_threads))
    if len(near) == 0:
        return samples
    if len(near) < len(mine):
        mine, at = np.take(mine, near), np.take(at, near)
        p, ng = np.take(p, near, axis=1), np.take(ng, near, axis=1)
    to_light = _to_light(light, p)
    ng_l = ng[0] * to_light[0] + ng[1] * to_light[1] + ng[2] * to_light[2]
    height, ns = smooth.at(mine, n_threads)
    ns_l = ns[0] * to_light[0] + ns[1] * to_light[1] + ns[2] * to_light[2]
    # An area light lights the smooth surface while any of it is above the smooth tangent
    # plane (its clipped polygon), beyond the horizon of its centre.
    lit = _area_reach(light, p, ns) if isinstance(light, AreaLight) else None
    amount = offset_amount(ns_l, ng_l, cutoff, lit)
    moved = amount > 0
    if not moved.any():
        return samples
    view = np.take(surface.view_dir, np.take(smooth.index, mine), axis=1)
    t = along_view(height, amount, ng, view)
    if idx is None:                     # the surface's own rows: never changed
        position, normal = samples.position.copy(), samples.normal.copy()
    else:                               # gathered for these samples: changed in place
        position, normal = samples.position, samples.normal
    view *= t
    position[:, at] += view
    # The samples the facet turns away from the light face it with their smooth normal.
    away = ng_l <= 0
    normal[:, at[away]] = ns[:, away]
    return Samples(samples.index, position, normal, samples.distance, moved=(at, view))


def _facing_less_than(light, p, n, c, n_threads=1):
    """(k,) bool: n . l < c for the unit direction l from the points p (3, k) to the light (point,
    spot or directional; an area light's centre), tested as n . (L - p) < c |L - p| (no division); in blocks of
    SAMPLES_PER_CHUNK points on ``n_threads`` threads (each point's answer is its own)."""
    k = p.shape[1]
    if n_threads > 1 and k > SAMPLES_PER_CHUNK:
        out = np.empty(k, dtype=bool)

        def block(span):
            sl = slice(*span)
            out[sl] = _facing_less_than(light, p[:, sl], n[:, sl], c)

        threads.parallel_map(block, threads.ranges(k, SAMPLES_PER_CHUNK), n_threads)
        return out
    if isinstance(light, DirectionalLight):
        d = -np.asarray(light.direction, dtype=np.float64)
        return n[0] * d[0] + n[1] * d[1] + n[2] * d[2] < c
    q = np.asarray(light.position, dtype=np.float64)
    v = q[0] - p[0]
    dot = n[0] * v
    length = v * v
    for j in (1, 2):
        v = q[j] - p[j]
        dot += n[j] * v
        v *= v
        length += v
    np.sqrt(length, out=length)
    length *= c
    return dot < length


def _to_light(light, p):
    """(3, k) unit directions from the points p (3, k) to the light (its centre for a light with a size)."""
    if isinstance(light, DirectionalLight):
        d = -np.asarray(light.direction, dtype=np.float64)
        return np.broadcast_to(d[:, None], p.shape)
    v = np.asarray(light.position, dtype=np.float64)[:, None] - p
    length = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    return v / np.maximum(length, 1e-300)
