"""A light's fit and casters share one pass over the triangles (shadow_map.plane_offsets).

The near plane (depth_range), the soft filter's nearest caster
(pcss.nearest_caster_distance) and the casters' culling (caster_triangles)
read the planes' offsets n . c - d made once per light, and every mesh's
box from geometry.mesh_bounds.  Checked against slow references written
out per triangle and per mesh here, with and without invalid (degenerate)
triangles, and the shared offsets against each function's own.
"""

import numpy as np
import pytest
from scenes import box, ground, sphere

import core
from core.geometry import SceneGeometry
from core.shadows import pcss
from core.shadows import shadow_map as sm

LIGHT_AT = ((0.3, -0.2, 3.0), (0.0, 0.0, 0.5), (4.0, 1.0, 0.7))   # above; inside the box; beside


def _scene(degenerate):
    meshes = [ground(8.0, 3), box(1.0, (0, 0, 0.5)), sphere(0.6, (2.0, 0.5, 0.8), 12, 6)]
    if degenerate:    # a mesh with a zero-area triangle (invalid) among good ones
        v = np.array([[0, 0, 2], [1, 0, 2], [0, 1, 2], [2, 2, 2], [2, 2, 2], [3, 3, 2]], dtype=float)
        meshes.append(core.Mesh(v, np.array([[0, 1, 2], [3, 4, 5]]), name="sliver"))
    return core.Scene(meshes, [core.Material()], [], core.Camera.look_at((5, -5, 4), (0, 0, 0)))


def _orientation(geometry):
    """+1 for the closed meshes (box, sphere), 0 for the open ground and the sliver."""
    return np.array([0, 1, 1] + [0] * (len(geometry.vertex_ranges) - 3), dtype=np.int64)


def _reference_casters(geometry, c, orientation):
    """caster_triangles as a loop over meshes and triangles (boxes from the vertices)."""
    keep = []
    for i, (f0, f1) in enumerate(geometry.mesh_ranges):
        v0, v1 = geometry.vertex_ranges[i]
        pts = geometry.positions[v0:v1]
        inside = np.all(pts.min(0) <= c) and np.all(c <= pts.max(0))
        for f in range(f0, f1):
            if not geometry.valid[f]:
                continue
            facing = float(np.dot(geometry.face_normal[f], c) - geometry.plane_d[f])
            if orientation[i] == 0 or inside or facing * orientation[i] > 0:
                keep.append(f)
    return np.array(keep, dtype=np.int64)


def _reference_distance(geometry, c):
    """max(plane distance, mesh box distance) per valid triangle, the smallest: per triangle."""
    best = np.inf
    for i, (f0, f1) in enumerate(geometry.mesh_ranges):
        v0, v1 = geometry.vertex_ranges[i]
        pts = geometry.positions[v0:v1]
        gap = np.maximum(np.maximum(pts.min(0) - c, c - pts.max(0)), 0.0)
        to_box = float(np.sqrt((gap ** 2).sum()))
        for f in range(f0, f1):
            if geometry.valid[f]:
                plane = abs(float(np.dot(geometry.face_normal[f], c) - geometry.plane_d[f]))
                best = min(best, max(to_box, plane))
    return best


@pytest.mark.parametrize("degenerate", [False, True])
@pytest.mark.parametrize("at", LIGHT_AT)
def test_the_shared_offsets_give_what_each_pass_gave(degenerate, at):
    geometry = SceneGeometry(_scene(degenerate))
    assert geometry.valid.all() != degenerate
    c = np.asarray(at, dtype=np.float64)
    offsets = sm.plane_offsets(geometry, c)
    per_triangle = np.einsum("fj,j->f", geometry.face_normal, c) - geometry.plane_d
    np.testing.assert_allclose(offsets, per_triangle, rtol=0, atol=1e-12)
    orientation = _orientation(geometry)
    light = core.PointLight(at, radius=0.1)
    shared = sm.caster_triangles(geometry, light, orientation, offsets)
    np.testing.assert_array_equal(shared, sm.caster_triangles(geometry, light, orientation))
    np.testing.assert_array_equal(shared, _reference_casters(geometry, c, orientation))
    distance = pcss.nearest_caster_distance(c, geometry, offsets)
    assert distance == pcss.nearest_caster_distance(c, geometry)
    assert distance == pytest.approx(_reference_distance(geometry, c), rel=1e-12, abs=1e-12)
    points = np.array([[0.5, -1.0, 2.0], [1.0, 1.5, -0.5], [0.0, 0.0, 0.0]])     # (3, K) samples
    assert sm.depth_range(c, points, geometry, offsets) == sm.depth_range(c, points, geometry)
    if at == LIGHT_AT[1]:           # inside the closed box: every face of the box is kept
        box_faces = np.arange(*geometry.mesh_ranges[1])
        assert np.isin(box_faces, shared).all()
    else:                           # outside: only the faces of the closed meshes turned towards it
        assert len(shared) < int(geometry.valid.sum())


def test_a_light_fit_keeps_the_offsets_for_its_casters():
    geometry = SceneGeometry(_scene(False))
    points = np.array([[0.5, -1.0, 2.0], [1.0, 1.5, -0.5], [0.01, 0.01, 0.0]])
    normals = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    opts = sm.read_options({"shadow_filter": "pcss", "shadow_map_resolution": 64})
    for light in (core.PointLight((0.3, -0.2, 3.0), radius=0.2), core.SpotLight((0.3, -0.2, 3.0), (0, 0, -1)),
                  core.AreaLight((0.0, 0.0, 3.0), (0.0, 0.0, -1.0), size=1.0)):
        lm = sm.light_maps(light, geometry, points, normals, opts)
        np.testing.assert_array_equal(lm.caster_offsets, sm.plane_offsets(geometry, light.position))
        rendered = sm.prepare_light(light, geometry, points, normals, opts, _orientation(geometry))
        assert rendered.caster_offsets is None            # let go once the casters are made
    sun = sm.light_maps(core.DirectionalLight((0, 0, -1), angle_deg=5.0), geometry, points, normals, opts)
    assert sun.caster_offsets is None


def test_an_area_lights_rows_from_its_centre_are_made_once_with_the_same_values():
    geometry = SceneGeometry(_scene(False))
    rng = np.random.default_rng(3)
    points = rng.uniform(-2.0, 2.0, (3, 500)) * np.array([[1.0], [1.0], [0.5]])
    normals = rng.normal(size=(3, 500))
    normals /= np.linalg.norm(normals, axis=0)
    light = core.AreaLight((0.2, -0.1, 3.0), (0.1, 0.05, -1.0), size=1.0, size_y=0.5, shape="rectangle")
    offsets = sm.plane_offsets(geometry, light.position)
    soft = pcss.SoftFilter(light, geometry, points, normals, "pcss", 16, 32, 0, offsets)
    to_centre = np.asarray(light.position)[:, None] - points
    rim = (normals * to_centre).sum(axis=0) <= 0
    assert 0 < rim.sum() < len(rim)
    np.testing.assert_array_equal(soft.rim_only, rim)
    d_min = pcss.nearest_caster_depth(light, geometry, points)
    assert 0 < d_min < 3.0
    d_r = pcss.light_depth(light, points)
    expected = np.maximum(d_r - max(d_min, 1e-9 * float(d_r.max())), 0.0) / max(d_min, 1e-9 * float(d_r.max()))
    np.testing.assert_array_equal(soft.scale, expected)


def test_the_pieces_of_the_fit_give_every_samples_own_value():
    """cube_face, constant_bias and a sphere's light depths run in pieces of samples: against the
    whole-array formulas on more samples than two pieces hold."""
    rng = np.random.default_rng(7)
    k = 2 * sm.LOOKUPS_PER_CHUNK + 1234
    points = rng.normal(size=(3, k)) * 3.0
    points[:, :6] = [[1, -1, 0, 0, 0, 0], [0, 0, 1, -1, 0, 0], [0, 0, 0, 0, 1, -1]]     # on the axes
    centre = np.array([0.1, -0.2, 0.3])
    points[:, :6] += centre[:, None]
    d = points - centre[:, None]
    major = np.argmax(np.abs(d), axis=0)                 # the first of equal ones, as cube_face's order
    expected = 2 * major + (np.take_along_axis(d, major[None], axis=0)[0] < 0)
    face = sm.cube_face(centre, points)
    np.testing.assert_array_equal(face, expected)
    np.testing.assert_array_equal(face[:6], [0, 1, 2, 3, 4, 5])
    light = core.PointLight(centre, radius=0.2)
    distance = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    np.testing.assert_array_equal(sm.constant_bias(light, points, 1e-3), 1e-3 * distance)
    np.testing.assert_array_equal(pcss._sphere_depth(light, points), distance)
    np.testing.assert_array_equal(pcss._sphere_depth(light, points), pcss.light_depth(light, points))
