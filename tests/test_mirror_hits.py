"""The mirrors' nearest hits: EmbreeScene.first_hit with barycentrics, over scenes cut into parts.

core.reflections.first_hit asks the render's Embree scene for each ray's
nearest triangle and its barycentrics through the camera pass's query
(``EmbreeScene.first_hit(barycentrics=True)``).  The expectations: a scene
cut into many parts answers exactly as one part (the parts are asked in
turn for hits nearer than the nearest so far, and the nearest wins whatever
part holds it); the barycentrics are embreex's own; and the rays' float32
conversion of a transposed array is the plain one, to the bit.
"""

import numpy as np
import pytest
from scenes import ground, mesh, sphere

import core
from core import reflections
from core.geometry import SceneGeometry
from core.shadows import raytrace

pytestmark = pytest.mark.skipif(not raytrace.has_embree(), reason=str(raytrace.embree_unavailable_reason()))


def _spheres():
    cam = core.Camera.look_at((0, -6, 2), (0, 0, 0), width=8, height=8)
    meshes = [ground(6.0, 7), sphere(0.8, (0.0, 0.0, 0.8), 24, 12),
              mesh("torus", (1.5, 0.5, 0.6), (1.0, 1.0, -0.8), name="torus"),
              mesh("icosphere", (-1.4, 0.3, 0.7), (0.6, 0.6, 0.6), name="ico", subdivisions=2)]
    return SceneGeometry(core.Scene(meshes, [core.Material()], [], cam))


def _rays(k=4000, seed=7):
    rng = np.random.default_rng(seed)
    o = rng.uniform(-2.5, 2.5, (k, 3)).astype(np.float32)
    o[:, 2] = rng.uniform(0.1, 2.5, k)
    d = rng.normal(size=(k, 3)).astype(np.float32)
    return o, d


def _two_planes(near_first):
    """Two parallel triangles, z = 1 (near a ray from z = 3 down) and z = 0, in that order or reversed."""
    tri = np.array([[0, 1, 2]])
    near = core.Mesh(np.array([[-1, -1, 1.0], [1, -1, 1], [0, 1, 1]]), tri, name="near")
    far = core.Mesh(np.array([[-1, -1, 0.0], [1, -1, 0], [0, 1, 0]]), tri, name="far")
    cam = core.Camera.look_at((0, 0, 5), (0, 0, 0), up=(0, 1, 0), width=4, height=4)
    meshes = [near, far] if near_first else [far, near]
    return SceneGeometry(core.Scene(meshes, [core.Material()], [], cam))


@pytest.mark.parametrize("near_first", [True, False], ids=["near part first", "near part last"])
def test_the_nearest_hit_wins_over_parts_of_one_geometry_each(monkeypatch, near_first):
    # embreex's bare INTERSECT query returns the triangle alone and leaves the lengths as they were:
    # a part asked that way before another would let a farther hit in the later part replace it.
    monkeypatch.setattr(raytrace, "EMBREE_TRIANGLES_PER_SCENE", 1)
    geometry = _two_planes(near_first)
    emb = raytrace.EmbreeScene(geometry)
    assert len(emb.parts) == 2 and all(len(s) == 1 for s in emb.starts)
    o = np.array([[0.1, 0.0, 3.0]], dtype=np.float32)
    d = np.array([[0.0, 0.0, -1.0]], dtype=np.float32)
    near = 0 if near_first else 1
    assert emb.first_hit(o, d, np.array([10.0], dtype=np.float32)).tolist() == [near]
    hit, u, v = emb.first_hit(o, d, np.array([10.0], dtype=np.float32), barycentrics=True)
    assert hit.tolist() == [near]
    # The point (0.1, 0, z) of the triangle (-1, -1), (1, -1), (0, 1): u = 0.3, v = 0.5.
    np.testing.assert_allclose([u[0], v[0]], [0.3, 0.5], atol=1e-6)
    # Lengths stop short of the near plane (t = 2): nothing.
    assert emb.first_hit(o, d, np.array([1.9], dtype=np.float32)).tolist() == [-1]


@pytest.mark.parametrize("split", [(97, 31), (40, 40), (300, 100)],
                         ids=["parts of several geometries", "parts of one geometry", "a last part of one"])
def test_a_scene_in_parts_answers_as_one_part(monkeypatch, split):
    geometry = _spheres()
    one = raytrace.EmbreeScene(geometry)
    assert len(one.parts) == 1
    o, d = _rays()
    lengths = np.full(len(o), 1e37, dtype=np.float32)
    want_hit, want_u, want_v = one.first_hit(o, d, lengths, barycentrics=True)
    monkeypatch.setattr(raytrace, "EMBREE_TRIANGLES_PER_SCENE", split[0])
    monkeypatch.setattr(raytrace, "EMBREE_TRIANGLES_PER_GEOMETRY", split[1])
    many = raytrace.EmbreeScene(geometry)
    assert len(many.parts) > 3
    hit, u, v = many.first_hit(o, d, lengths, barycentrics=True)
    assert 0.2 < (hit >= 0).mean() < 0.9            # many hits, many misses
    assert np.array_equal(hit, want_hit)
    found = hit >= 0
    assert np.array_equal(u[found], want_u[found]) and np.array_equal(v[found], want_v[found])
    assert np.array_equal(many.first_hit(o, d, lengths), want_hit)       # the triangle alone, the same
    # The renderer's mirror query over the parts: the same triangles and barycentrics.
    t1, b1 = reflections.first_hit(many, geometry, o.T.astype(np.float64), d.T.astype(np.float64))
    t0, b0 = reflections.first_hit(one, geometry, o.T.astype(np.float64), d.T.astype(np.float64))
    assert np.array_equal(t1, t0) and np.array_equal(b1, b0)


def test_the_barycentrics_are_embreex_own_and_zero_where_rays_escape():
    geometry = _spheres()
    emb = raytrace.EmbreeScene(geometry)
    o, d = _rays(seed=9)
    hit, u, v = emb.first_hit(o, d, barycentrics=True)        # no lengths: unbounded, embreex's 1e37
    raw = emb.parts[0][0].run(o, d, query="INTERSECT", output=1)
    found = raw["geomID"] >= 0
    assert np.array_equal(hit >= 0, found) and found.mean() > 0.2
    assert np.array_equal(u[found], raw["u"][found]) and np.array_equal(v[found], raw["v"][found])
    tri, bary = reflections.first_hit(emb, geometry, o.T.astype(np.float64), d.T.astype(np.float64))
    assert np.array_equal(tri >= 0, found)
    assert np.array_equal(bary[1][found], raw["u"][found].astype(np.float64))
    assert np.array_equal(bary[0][found], np.clip(1.0 - raw["u"][found].astype(np.float64)
                                                  - raw["v"][found].astype(np.float64), 0.0, 1.0))
    assert not bary[:, ~found].any()


def test_rays_from_coordinate_rows_convert_to_the_same_float32():
    rng = np.random.default_rng(1)
    rows = rng.normal(size=(3, 1001)) * 10.0 ** rng.uniform(-30, 30, (3, 1001))
    got = raytrace.to_float32(rows.T)
    want = np.ascontiguousarray(np.array(rows.T, order="C"), dtype=np.float32)
    assert got.flags.c_contiguous and got.dtype == np.float32
    assert np.array_equal(got.view(np.uint32), want.view(np.uint32))
