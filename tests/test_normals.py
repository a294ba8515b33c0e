"""Vertex-normal weightings (slide 50) and the normal matrix (slide 48)."""

import numpy as np
import pytest

import core
from core import primitives
from core.geometry import SceneGeometry
from core.normals import WEIGHTINGS, normal_matrix, vertex_normals


def _fan():
    # A vertex at the origin with three faces of very different areas and angles.
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.3], [-3, 0.2, 2.0], [0.2, -1.0, -0.8]], float)
    t = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1]])
    return v, t


def _slow_vertex_normal(v, t, vertex, weighting):
    acc = np.zeros(3)
    for tri in t:
        if vertex not in tri:
            continue
        a, b, c = v[tri]
        cross = np.cross(b - a, c - a)
        area = np.linalg.norm(cross) / 2
        n = cross / np.linalg.norm(cross)
        k = list(tri).index(vertex)
        p, q, r = v[tri[k]], v[tri[(k + 1) % 3]], v[tri[(k + 2) % 3]]
        e1, e2 = (q - p) / np.linalg.norm(q - p), (r - p) / np.linalg.norm(r - p)
        angle = np.arccos(np.clip(e1 @ e2, -1, 1))
        w = {"uniform": 1.0, "area": area, "inverse_area": 1 / area, "angle": angle}[weighting]
        acc += w * n
    return acc / np.linalg.norm(acc)


def test_four_weightings_match_the_definition_and_differ():
    v, t = _fan()
    got = {w: vertex_normals(v, t, w)[0] for w in WEIGHTINGS}
    for w in WEIGHTINGS:
        np.testing.assert_allclose(got[w], _slow_vertex_normal(v, t, 0, w), atol=1e-12)
    for i, a in enumerate(WEIGHTINGS):
        for b in WEIGHTINGS[i + 1:]:
            assert np.linalg.norm(got[a] - got[b]) > 1e-2, (a, b)


def test_area_weighting_is_the_sum_of_cross_products():
    # Slide 50: sum (p_i - p) x (p_{i+1} - p) around the one-ring.
    v, t = _fan()
    ring = [1, 2, 3, 4, 1]
    s = sum(np.cross(v[ring[i]] - v[0], v[ring[i + 1]] - v[0]) for i in range(4))
    np.testing.assert_allclose(vertex_normals(v, t, "area")[0], s / np.linalg.norm(s), atol=1e-12)


def test_unknown_weighting_is_refused():
    v, t = _fan()
    with pytest.raises(ValueError, match="uniform, area, inverse_area, angle"):
        vertex_normals(v, t, "cotangent")


def test_normal_matrix_keeps_normals_perpendicular_under_nonuniform_scale():
    v, t = primitives.uv_sphere(1.0, 24, 12)
    scale = np.array([1.0, 2.0, 3.0])
    m = primitives.translate_scale((1, -2, 0.5), scale)
    mesh = core.Mesh(v, t, transform=m, normals=v.copy())       # the sphere's exact normals
    cam = core.Camera.look_at((0, -8, 0), (0, 0, 0))
    g = SceneGeometry(core.Scene([mesh], [core.Material()], [], cam))
    world = g.positions - [1, -2, 0.5]
    analytic = world / scale ** 2                              # gradient of the ellipsoid
    analytic /= np.linalg.norm(analytic, axis=1, keepdims=True)
    got = g.corner_normal.reshape(-1, 3)
    expect = analytic[g.triangles.reshape(-1)]
    np.testing.assert_allclose(got, expect, atol=1e-12)
    # Transforming with M itself would be wrong: the test can tell.
    wrong = v @ np.diag(scale)
    wrong /= np.linalg.norm(wrong, axis=1, keepdims=True)
    assert np.abs(wrong[t.reshape(-1)] - expect).max() > 0.3
    # Face normals are perpendicular to the world-space triangles' edges.
    a, b, c = (g.positions[g.triangles[:, i]] for i in range(3))
    assert np.abs(np.einsum("ij,ij->i", g.face_normal, b - a)).max() < 1e-12
    assert np.abs(np.einsum("ij,ij->i", g.face_normal, c - a)).max() < 1e-12


def test_mirrored_mesh_keeps_outward_normals_and_front_winding():
    v, t = primitives.icosphere(1.0, 1)
    m = np.diag([-1.0, 1.0, 1.0, 1.0])
    cam = core.Camera.look_at((0, -8, 0), (0, 0, 0))
    g = SceneGeometry(core.Scene([core.Mesh(v, t, transform=m)], [core.Material()], [], cam))
    centres = g.positions[g.triangles].mean(1)
    assert np.all(np.einsum("ij,ij->i", g.face_normal, centres) > 0)          # outward
    a, b, c = (g.positions[g.triangles[:, i]] for i in range(3))
    cross = np.cross(b - a, c - a)
    assert np.all(np.einsum("ij,ij->i", cross, g.face_normal) > 0)          # winding agrees
    assert np.all(np.einsum("ijk,ik->ij", g.corner_normal, g.face_normal) > 0.5)
    np.testing.assert_allclose(normal_matrix(m), np.diag([-1.0, 1, 1]))
