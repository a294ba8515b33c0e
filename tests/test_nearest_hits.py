"""The one NumPy nearest-hit kernel (core.shadows.cutout.nearest_hits) against a slow reference.

The reference solves o + t d = a + u (b - a) + v (c - a) for every ray and
triangle with np.linalg.solve (Cramer-free, another formulation than
Moeller-Trumbore) and keeps the smallest t inside the triangle by a plain
loop over rays; both must find the same triangle, t, u and v.
"""

import numpy as np
import pytest

from core.shadows.cutout import _NumpyHits, nearest_hits


def slow_nearest(corners, origins, directions, lengths=None):
    k = len(origins)
    prim = np.full(k, -1)
    t_best, u_best, v_best = np.full(k, np.inf), np.zeros(k), np.zeros(k)
    a = corners[:, 0]
    e1, e2 = corners[:, 1] - a, corners[:, 2] - a
    for i in range(k):                                  # the slow reference: one ray at a time
        m = np.stack([-np.broadcast_to(directions[i], e1.shape), e1, e2], axis=2)      # (F, 3, 3)
        ok = np.abs(np.linalg.det(m)) > 1e-12
        sol = np.full((len(a), 3), np.nan)
        sol[ok] = np.linalg.solve(m[ok], (origins[i] - a)[ok][:, :, None])[:, :, 0]
        t, u, v = sol.T
        inside = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0)
        if lengths is not None:
            inside &= t <= lengths[i]
        if inside.any():
            j = np.flatnonzero(inside)[np.argmin(t[inside])]
            prim[i], t_best[i], u_best[i], v_best[i] = j, t[j], u[j], v[j]
    return prim, t_best, u_best, v_best


def random_case(seed, k=300, f=40):
    rng = np.random.default_rng(seed)
    centres = rng.uniform(-2, 2, (f, 1, 3))
    corners = centres + 0.6 * rng.standard_normal((f, 3, 3))
    origins = rng.uniform(-3, 3, (k, 3))
    directions = rng.standard_normal((k, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    return corners, origins, directions


@pytest.mark.parametrize("pairs", [10**6, 97], ids=["one chunk", "many chunks"])
def test_nearest_hits_find_the_reference_triangle_t_and_barycentrics(pairs):
    corners, origins, directions = random_case(1)
    hit, t, prim, u, v = nearest_hits(corners, origins, directions, pairs=pairs)
    ref_prim, ref_t, ref_u, ref_v = slow_nearest(corners, origins, directions)
    assert 30 < hit.sum() < len(hit) - 30                 # both kinds of rays are there
    np.testing.assert_array_equal(prim, ref_prim)
    np.testing.assert_array_equal(hit, ref_prim >= 0)
    np.testing.assert_allclose(t[hit], ref_t[hit], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(u[hit], ref_u[hit], atol=1e-9)
    np.testing.assert_allclose(v[hit], ref_v[hit], atol=1e-9)
    assert np.all(np.isinf(t[~hit]))


def test_nearest_hits_stop_at_the_rays_lengths():
    corners, origins, directions = random_case(2)
    lengths = np.random.default_rng(5).uniform(0.5, 4.0, len(origins))
    hit, t, prim, _, _ = nearest_hits(corners, origins, directions, lengths)
    ref_prim, ref_t, _, _ = slow_nearest(corners, origins, directions, lengths)
    np.testing.assert_array_equal(prim, ref_prim)
    assert np.all(t[hit] <= lengths[hit])
    unlimited = nearest_hits(corners, origins, directions)[0]
    assert (unlimited & ~hit).any()                       # some hits lie beyond their ray's length


def test_the_cutout_casters_twin_is_the_kernel_on_rounded_inputs():
    corners, origins, directions = random_case(3, k=50)
    lengths = np.full(len(origins), 10.0)
    got = _NumpyHits(corners).nearest(origins, directions, lengths)
    r = lambda a: a.astype(np.float32).astype(np.float64)        # noqa: E731 (what Embree sees)
    want = nearest_hits(r(corners), r(origins), r(directions), r(lengths))
    for a, b in zip(got, want):
        np.testing.assert_array_equal(a, b)


def test_no_rays_or_no_triangles_hit_nothing():
    corners, origins, directions = random_case(4, k=5)
    hit, t, prim, _, _ = nearest_hits(corners[:0], origins, directions)
    assert not hit.any() and np.all(prim == -1) and np.all(np.isinf(t))
    hit, *_ = nearest_hits(corners, origins[:0], directions[:0])
    assert hit.shape == (0,)
