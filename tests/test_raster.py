"""The vectorized rasterizer against the slow reference, clipping and the z-buffer."""

import warnings

import numpy as np
import pytest
from reference_raster import covered_pixels, sample_rays
from scenes import ground

import core
from core import raster
from core.geometry import SceneGeometry
from core.visibility import camera_pass


def _clip_from_screen(tris, width, height, z=0.0):
    """(F, 3, 2) pixel positions -> (F, 3, 4) clip coordinates with w = 1."""
    tris = np.asarray(tris, dtype=np.float64)
    x = tris[..., 0] / width * 2 - 1
    y = 1 - tris[..., 1] / height * 2
    zz = np.broadcast_to(np.asarray(z, dtype=np.float64), x.shape)
    return np.stack([x, y, zz, np.ones_like(x)], axis=-1)


def _fast(tris, width, height):
    got = []
    for f in raster.fragments(_clip_from_screen(tris, width, height), width, height):
        got += list(zip(f.tri.tolist(), f.pixel.tolist()))
    return sorted(got)


def _grid_mesh(n, width, height, rng, jitter, snap_centres):
    xs = np.linspace(-3, width + 3, n)
    ys = np.linspace(-3, height + 3, n)
    g = np.stack(np.meshgrid(xs, ys, indexing="xy"), -1)
    g[1:-1, 1:-1] += rng.normal(0, jitter, (n - 2, n - 2, 2))
    if snap_centres:   # put vertices exactly on pixel centres and rows: the fill rule's hard cases
        g = np.floor(g) + 0.5
    tris = []
    for i in range(n - 1):
        for j in range(n - 1):
            a, b, c, d = g[i, j], g[i, j + 1], g[i + 1, j], g[i + 1, j + 1]
            if (i + j) % 2:
                tris += [[a, b, d], [a, d, c]]
            else:
                tris += [[a, b, c], [b, d, c]]
    return np.array(tris)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_triangles_match_reference(seed):
    rng = np.random.default_rng(seed)
    w, h = 40, 30
    tris = rng.uniform([-10, -10], [w + 10, h + 10], size=(60, 3, 2))
    tris[:10] = np.floor(tris[:10]) + 0.5          # corners on pixel centres
    tris[10:15, 1, 1] = tris[10:15, 0, 1]          # horizontal edges
    assert _fast(tris, w, h) == sorted(covered_pixels(tris, w, h))


@pytest.mark.parametrize("snap", [False, True])
def test_shared_edges_cover_every_pixel_exactly_once(snap):
    rng = np.random.default_rng(7)
    w, h = 48, 36
    tris = _grid_mesh(9, w, h, rng, jitter=0.8, snap_centres=snap)   # small enough not to fold
    got = _fast(tris, w, h)
    assert got == sorted(covered_pixels(tris, w, h))
    counts = np.bincount([p for _, p in got], minlength=w * h)
    assert counts.min() == 1 and counts.max() == 1


def test_fan_around_a_pixel_centre():
    # Eight triangles meeting exactly at a pixel centre: it belongs to exactly one.
    w = h = 16
    c = np.array([8.5, 8.5])
    ang = np.linspace(0, 2 * np.pi, 9)
    ring = c + 6 * np.stack([np.cos(ang), np.sin(ang)], 1)
    ring = np.round(ring * 2) / 2
    tris = np.array([[c, ring[i], ring[i + 1]] for i in range(8)])
    got = _fast(tris, w, h)
    assert got == sorted(covered_pixels(tris, w, h))
    counts = np.bincount([p for _, p in got], minlength=w * h)
    assert counts[8 * w + 8] == 1
    assert counts.max() == 1


def test_large_triangle_cost_is_its_area_not_rows_times_width():
    w, h = 2000, 1500
    tris = np.array([[[0.0, 0.0], [2000.0, 0.0], [0.0, 1500.0]]])
    n = sum(len(f.pixel) for f in raster.fragments(_clip_from_screen(tris, w, h), w, h))
    assert abs(n - w * h / 2) < w + h


def test_zbuffer_nearest_wins_in_any_order():
    w, h = 32, 32
    a = [[2, 2], [30, 2], [2, 30]]
    b = [[2, 2], [30, 2], [30, 30]]
    for order in ([0, 1], [1, 0]):
        tris = np.array([a, b])[order]
        z = np.array([[0.5] * 3, [-0.2] * 3])[order]
        clip = _clip_from_screen(tris, w, h)
        clip[..., 2] = z
        tri, depth = raster.zbuffer(clip, w, h)
        near_id = order.index(1)
        both = np.isfinite(depth)  # covered
        overlap = np.zeros(w * h, bool)
        fa = next(raster.fragments(clip[[order.index(0)]], w, h)).pixel
        fb = next(raster.fragments(clip[[order.index(1)]], w, h)).pixel
        overlap[np.intersect1d(fa, fb)] = True
        assert overlap.sum() > 100
        assert np.all(tri[overlap] == near_id)
        assert np.allclose(depth[overlap], -0.2)
        assert both.sum() == len(np.union1d(fa, fb))


def test_depth_is_affine_in_screen_space():
    w, h = 50, 40
    tri = np.array([[[5, 5], [45, 8], [10, 35]]], float)
    clip = _clip_from_screen(tri, w, h)
    clip[0, :, 2] = [0.1, 0.5, -0.3]
    f = next(raster.fragments(clip, w, h))
    x = f.pixel % w + 0.5
    y = f.pixel // w + 0.5
    # Barycentrics of the pixel centre in the (snapped) screen triangle
    p = np.round(tri[0] * 256) / 256
    m = np.array([[p[1, 0] - p[0, 0], p[2, 0] - p[0, 0]], [p[1, 1] - p[0, 1], p[2, 1] - p[0, 1]]])
    uv = np.linalg.solve(m, np.stack([x - p[0, 0], y - p[0, 1]]))
    expect = 0.1 * (1 - uv[0] - uv[1]) + 0.5 * uv[0] - 0.3 * uv[1]
    assert np.allclose(f.depth, expect, atol=1e-9)


def _ground_scene(width=64, height=48, size=400.0):
    mesh = ground(size, 4)
    cam = core.Camera.look_at((0, 0, 1.0), (0, 10, 1.0), fov_deg=60, width=width, height=height, near=0.5, far=1e4)
    return core.Scene([mesh], [core.Material()], [], cam)


def test_near_plane_clipping_keeps_the_ground_and_its_depth():
    scene = _ground_scene()
    cam = scene.camera
    surf = camera_pass(SceneGeometry(scene), cam)
    covered = np.zeros(cam.width * cam.height, bool)
    covered[surf.index] = True
    covered = covered.reshape(cam.height, cam.width)
    # The ground (z = 0) crosses the near plane; every pixel below the horizon is covered.
    # The horizon of a level camera is the middle row; the plane is 200 units out, so the
    # last rows above the middle see beyond its edge.
    rows = np.nonzero(covered.all(axis=1))[0]
    assert rows.min() <= cam.height // 2 + 1 and rows.max() == cam.height - 1
    assert not covered[: cam.height // 2 - 1].any()
    # Depth equals the analytic ray-plane distance.
    o, d = sample_rays(cam, surf.index % cam.width + 0.5, surf.index // cam.width + 0.5)
    t = -o[:, 2] / d[:, 2]
    assert np.allclose(surf.distance, t, rtol=1e-9)


def test_triangle_behind_and_in_front_of_the_camera():
    # One corner behind the eye: the triangle must neither vanish nor explode.
    cam = core.Camera.look_at((0, 0, 0), (0, 1, 0), fov_deg=90, width=40, height=40, near=0.1, far=100)
    v = np.array([[-2.0, -1.0, -0.5], [2.0, 3.0, -0.5], [-1.0, 3.0, 1.5]])
    scene = core.Scene([core.Mesh(v, [[0, 1, 2]])], [core.Material()], [], cam)
    surf = camera_pass(SceneGeometry(scene), cam)
    xs, ys = np.meshgrid(np.arange(40) + 0.5, np.arange(40) + 0.5)
    o, d = sample_rays(cam, xs.ravel(), ys.ravel())
    # ray-cast reference: inside the triangle (unclamped barycentrics) and beyond the near plane
    e1, e2 = v[1] - v[0], v[2] - v[0]
    p = np.cross(d, e2)
    det = p @ e1
    s = o - v[0]
    u = np.einsum("ij,ij->i", s, p) / det
    q = np.cross(s, e1)
    w = (d @ np.zeros(3)) + np.einsum("ij,ij->i", d, q) / det
    t = (q @ e2) / det
    forward_dist = t * (d @ cam.forward)
    ref = (u >= 0) & (w >= 0) & (u + w <= 1) & (forward_dist > cam.near)
    got = np.zeros(1600, bool)
    got[surf.index] = True
    assert ref.sum() > 200
    assert (got != ref).sum() <= 4   # only pixels whose centre is within 1/256 px of an edge


def test_indexed_vertices_give_the_same_fragments_as_corners():
    # The fast path (shared vertices projected once) against the general corner path,
    # with triangles that cross the near plane, the guard band and the screen edges.
    rng = np.random.default_rng(3)
    v = rng.uniform([-6, -6, -3], [6, 6, 1], size=(200, 3))
    tris = rng.integers(0, 200, size=(300, 3))
    cam = core.Camera.look_at((0, 0, 0.5), (0, 0, -5), up=(0, 1, 0), fov_deg=70, width=50, height=40,
                              near=0.4, far=20)
    clip_v = raster.clip_coordinates(cam.clip_from_world, v)
    ids = np.arange(300) * 2
    a = [(t, p, d) for f in raster.fragments(clip_v, 50, 40, ids=ids, triangles=tris)
         for t, p, d in zip(f.tri.tolist(), f.pixel.tolist(), f.depth.tolist())]
    b = [(t, p, d) for f in raster.fragments(clip_v[tris], 50, 40, ids=ids)
         for t, p, d in zip(f.tri.tolist(), f.pixel.tolist(), f.depth.tolist())]
    assert len(a) > 1000
    assert sorted((t, p) for t, p, _ in a) == sorted((t, p) for t, p, _ in b)
    da, db = dict(((t, p), d) for t, p, d in a), dict(((t, p), d) for t, p, d in b)
    assert max(abs(da[k] - db[k]) for k in da) < 1e-9


def _fragment_list(clip, width, height, **kw):
    return sorted((t, p, d) for f in raster.fragments(clip, width, height, **kw)
                  for t, p, d in zip(f.tri.tolist(), f.pixel.tolist(), f.depth.tolist()))


def test_a_corner_within_rounding_of_w_0_is_clipped_not_cast():
    # A vertex on the plane through a light's centre (a spot light sitting on
    # a mesh vertex) has w ~ 1e-16 in the light's view, behind its near plane.
    # The indexed path projects every vertex at once: x / w ~ 1e16 pixels
    # overflowed the int64 cast (a RuntimeWarning and a garbage integer, unused
    # since the near plane clips the triangle).  The projection is now only
    # taken where it is drawable, and the result equals the corner path's,
    # which clips first.
    clip_v = np.array([[-1.88, 0.0, -1.2e-4, 3.9e-16], [0.5, 0.2, 0.5, 1.0], [0.1, 0.8, 0.5, 1.0],
                       [-0.6, -0.7, 0.2, 1.0], [0.7, -0.5, 0.3, 1.0]])
    tris = np.array([[0, 1, 2], [1, 3, 4], [0, 3, 1]])
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        indexed = _fragment_list(clip_v, 64, 64, triangles=tris)
        corners = _fragment_list(clip_v[tris], 64, 64)
    assert len({t for t, _, _ in indexed}) == 3 and len(indexed) > 500
    assert [(t, p) for t, p, _ in indexed] == [(t, p) for t, p, _ in corners]
    np.testing.assert_allclose([d for *_, d in indexed], [d for *_, d in corners], atol=1e-12)


@pytest.mark.parametrize("nan_at", [0, 3])
def test_a_nan_corner_drops_its_triangle_and_no_other(nan_at):
    # A NaN coordinate compares False with everything, so its outcode said
    # "inside" and its triangle went unclipped to the setup with garbage
    # integers.  It is now clipped and dropped, in both input paths; the other
    # triangles are drawn as without it.
    clip_v = np.array([[0.2, 0.1, 0.5, 1.0], [0.5, 0.2, 0.5, 1.0], [0.1, 0.8, 0.5, 1.0],
                       [-0.6, -0.7, 0.2, 1.0], [0.7, -0.5, 0.3, 1.0]])
    clip_v[4, nan_at] = np.nan
    tris = np.array([[0, 1, 2], [1, 3, 4], [0, 3, 1]])
    keep = [0, 2]
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        indexed = _fragment_list(clip_v, 64, 64, triangles=tris)
        corners = _fragment_list(clip_v[tris], 64, 64)
        alone = _fragment_list(clip_v, 64, 64, triangles=tris[keep], ids=np.array(keep))
    assert len(alone) > 150
    assert indexed == alone and corners == alone


@pytest.mark.parametrize("projection", ["orthographic", "perspective"])
def test_no_sample_is_in_front_of_the_near_plane(projection):
    # The near plane cuts the box; the cut corners are snapped to 1/256 pixel,
    # so a sample a hair past the cut is covered, and its triangle's plane put
    # it up to 3.9e-4 in front of the near plane: a negative Result.depth with
    # near = 0 (found by the fuzz test, seeds 13 and 2026).  It lies on the
    # near plane now.
    if projection == "orthographic":
        v, t = core.primitives.box((1.4282, 1.1942, 1.7156))
        box = core.Mesh(v, t, [[0.1271, -0.1472, 2.1446, 0.1356], [0.4203, -0.7668, -0.514, -0.8076],
                               [0.4953, 0.6885, -0.114, 2.1871], [0, 0, 0, 1]])
        cam = core.Camera([[0.8823, 0.3579, -0.3057, 0.1189], [-0.4706, 0.6709, -0.5731, -0.7863],
                           [0, 0.6495, 0.7604, 2.1872], [0, 0, 0, 1]], projection="orthographic",
                          ortho_height=4.095, width=48, height=32, near=0.0, far=56.24)
    else:
        v, t = core.primitives.box((0.5745, 1.6648, 1.8708))
        box = core.Mesh(v, t, [[-0.6162, 0.1514, 0.7729, 0], [-0.7635, -0.3558, -0.539, 0],
                               [0.1934, -0.9222, 0.3348, 0], [0, 0, 0, 1]])
        cam = core.Camera.look_at((-0.2022, -0.2736, 0.153), (-1.3413, 0.0254, -1.0789), width=48, height=32,
                                  near=0.2812, far=50)
    scene = core.Scene([box], [core.Material()], [core.DirectionalLight((0, 0, -1))], cam)
    surf = camera_pass(SceneGeometry(scene), cam)
    depth = (surf.position - cam.eye[:, None]).T @ cam.forward
    assert surf.count > 200
    assert depth.min() >= cam.near - 1e-12 * max(cam.near, 1.0)
    assert np.sum(depth < cam.near + 1e-6) >= 1       # the scene does reach the near plane
    result = core.render(scene)
    assert result.depth[result.triangle >= 0].min() >= 0.0


def _ray_triangle(o, d, a, b, c):
    """Per-sample ray / triangle-plane hit (Moeller-Trumbore, no bounds), float64 loops' worth
    of clarity: returns t and the unclamped barycentrics (w0, u, v)."""
    e1, e2 = b - a, c - a
    p = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, p)
    s = o - a
    u = np.einsum("ij,ij->i", s, p) / det
    q = np.cross(s, e1)
    v = np.einsum("ij,ij->i", d, q) / det
    t = np.einsum("ij,ij->i", e2, q) / det
    return t, np.stack([1 - u - v, u, v], axis=1)


@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
def test_camera_pass_matches_per_sample_ray_casting(projection):
    # Random triangles in front of, around and (some corners) behind the camera, both windings.
    rng = np.random.default_rng(11)
    v = rng.uniform([-4, -4, -6], [4, 4, 1.5], size=(240, 3))
    tris = rng.integers(0, 240, size=(160, 3))
    cam = core.Camera.look_at((0, 0, 1.0), (0, 0, -5), up=(0, 1, 0), projection=projection, fov_deg=60,
                              ortho_height=6.0, width=64, height=48, near=0.3, far=30)
    scene = core.Scene([core.Mesh(v, tris)], [core.Material()], [], cam)
    geometry = SceneGeometry(scene)
    surf = camera_pass(geometry, cam)
    assert surf.count > 1500
    o, d = sample_rays(cam, surf.index % cam.width + 0.5, surf.index // cam.width + 0.5)
    corners = geometry.positions[geometry.triangles[surf.tri]]
    t, bary = _ray_triangle(o, d, corners[:, 0], corners[:, 1], corners[:, 2])
    np.testing.assert_allclose(surf.distance, t, rtol=1e-9)
    np.testing.assert_allclose(surf.position.T, o + t[:, None] * d, atol=1e-9)
    np.testing.assert_allclose(surf.view_dir.T, -d, atol=1e-12)
    inside = (bary >= 1e-9).all(axis=1)            # away from edges the barycentrics are not clamped
    assert inside.mean() > 0.9
    np.testing.assert_allclose(surf.bary.T[inside], bary[inside], atol=1e-9)
    assert np.all(surf.bary >= 0) and np.allclose(surf.bary.sum(axis=0), 1.0)
    n = geometry.face_normal[surf.tri]
    back = np.einsum("ij,ij->i", n, -d) < 0
    clear = np.abs(np.einsum("ij,ij->i", n, d)) > 1e-6
    assert 0.2 < back.mean() < 0.8                  # both sides are seen
    np.testing.assert_array_equal(surf.back[clear], back[clear])
    np.testing.assert_allclose(surf.normal_geo.T, np.where(surf.back[:, None], -n, n), atol=0)


def test_float_spans_equal_exact_integer_floor_division():
    # _spans divides in float64; at the largest viewport (the guard band's corners at a
    # 16384-pixel width) it must still give exactly the int64 floor divisions.
    rng = np.random.default_rng(5)
    width = height = 16384
    clip = np.concatenate([rng.uniform(-raster.GUARD_BAND, raster.GUARD_BAND, size=(3000, 3, 2)),
                           np.zeros((3000, 3, 1)), np.ones((3000, 3, 1))], axis=2)
    clip[:1000] = np.round(clip[:1000] * 64) / 64          # vertices on pixel centres and rows, too
    X, Y, z = raster._project(np.ascontiguousarray(clip.transpose(1, 0, 2)), width, height)
    t = raster._setup(X, Y, z, np.arange(3000), width, height, None)
    tri = np.repeat(np.arange(len(t["nrows"])), np.minimum(t["nrows"], 50))
    rows = t["row0"][tri] + rng.integers(0, 50, len(tri)) % np.maximum(t["nrows"][tri], 1)
    bounds = np.take(t["bounds"], tri, axis=1)
    x_lo, length = raster._spans(bounds, rows, width)
    a, b, d = (bounds[k:k + 4].astype(np.int64) for k in (0, 4, 8))
    assert np.abs(np.concatenate([a, b, d])).max() < 2 ** 53
    py = rows * raster.SUBPIXEL + raster.SUBPIXEL // 2
    lo = np.maximum((a[0] * py + b[0]) // d[0], (a[1] * py + b[1]) // d[1])
    hi = np.minimum((a[2] * py + b[2]) // d[2], (a[3] * py + b[3]) // d[3]) - 1
    lo_c = np.maximum(lo, 0)
    np.testing.assert_array_equal(x_lo, lo_c)
    np.testing.assert_array_equal(length, np.maximum(np.minimum(hi, width - 1) - lo_c + 1, 0))
    assert (length > 1000).sum() > 100 and (lo < 0).sum() > 100


def _random_clip_triangles(rng, w, h):
    """Large random triangles (crossing the near plane and the edges) and small ones, in clip space."""
    v = rng.uniform([-6, -6, -3], [6, 6, 1], size=(300, 3))
    tris = rng.integers(0, 300, size=(400, 3))
    small = rng.uniform([-5, -5, -2], [5, 5, 0], size=(150, 1, 3)) + rng.normal(0, 0.15, (150, 3, 3))
    v = np.concatenate([v, small.reshape(-1, 3)])
    tris = np.concatenate([tris, 300 + np.arange(450).reshape(150, 3)])
    cam = core.Camera.look_at((0, 0, 0.5), (0, 0, -5), up=(0, 1, 0), fov_deg=70, width=w, height=h,
                              near=0.4, far=20)
    return raster.clip_coordinates(cam.clip_from_world, v), tris


@pytest.mark.parametrize("w, h", [(70, 50), (64, 48), (61, 9)])
def test_texels_rank_and_list_the_wanted_pixels(w, h):
    # The packed-byte bookkeeping of Texels against plain counting: rank(y, x) is the
    # number of wanted pixels before (y, x) in row-major order, for every x in [0, W].
    rng = np.random.default_rng(w)
    for density in (0.0, 0.02, 0.4, 1.0):
        mask = rng.random((h, w)) < density
        at = raster.Texels(mask, w, h)
        assert len(at) == mask.sum()
        np.testing.assert_array_equal(at.index, np.flatnonzero(mask))
        np.testing.assert_array_equal(at.col, np.flatnonzero(mask) % w)
        rows, xs = np.meshgrid(np.arange(h), np.arange(w + 1), indexing="ij")
        before = np.concatenate([[0], np.cumsum(mask)])[:-1].reshape(h, w)
        expected = np.where(xs < w, before[:, np.minimum(xs, w - 1)[0]], before[:, -1:] + mask[:, -1:])
        np.testing.assert_array_equal(at.rank(rows.ravel(), xs.ravel()), expected.ravel())
        tiles = np.zeros((-(-h // 8), -(-w // 8)), dtype=bool)
        y, x = np.nonzero(mask)
        tiles[y // 8, x // 8] = True
        np.testing.assert_array_equal(at.tiles.mask, tiles)
    with pytest.raises(ValueError, match="expected width x height"):
        raster.Texels(np.ones(10, bool), w, h)


@pytest.mark.parametrize("seed", [0, 1])
def test_fragments_at_some_pixels_are_exactly_those_of_a_full_pass(seed):
    # Random triangles, a random sparse set of pixels: fragments(at=Texels) gives, at each
    # wanted pixel, the very fragments (count and depth, to the bit) that a full depth-only
    # pass gives there, and none elsewhere; at=Tiles keeps every fragment in the tiles, and
    # skips most of the others.
    rng = np.random.default_rng(seed)
    w, h = 70, 50
    clip_v, tris = _random_clip_triangles(rng, w, h)
    full = list(raster.fragments(clip_v, w, h, triangles=tris, depth_only=True))
    pf, df = np.concatenate([f.pixel for f in full]), np.concatenate([f.depth for f in full])
    # Cluster the wanted pixels (as a map's lookups are) so that whole tiles go unwanted.
    mask = (rng.random((h, w)) < 0.15) & (rng.random((-(-h // 8), -(-w // 8))) < 0.5).repeat(8, 0).repeat(8, 1)[:h, :w]
    at = raster.Texels(mask, w, h)
    sparse = list(raster.fragments(clip_v, w, h, triangles=tris, at=at))
    assert all(f.tri is None and f.front is None for f in sparse)
    rank, ds = np.concatenate([f.pixel for f in sparse]), np.concatenate([f.depth for f in sparse])
    wanted = mask.reshape(-1)[pf]
    assert len(pf) > 3000 and 0.02 * len(pf) < wanted.sum() < 0.2 * len(pf)
    assert sorted(zip(pf[wanted].tolist(), df[wanted].tolist())) == sorted(zip(at.index[rank].tolist(), ds.tolist()))
    # The per-texel minimum, as a depth map takes it.
    near = np.full(len(at), np.inf)
    np.minimum.at(near, rank, ds)
    zf = np.full(w * h, np.inf)
    np.minimum.at(zf, pf, df)
    np.testing.assert_array_equal(near, zf[at.index])
    # Tiles: exact in the wanted tiles; triangles away from them are dropped.
    tiles = raster.Tiles.of_mask(mask, 8)
    coarse = list(raster.fragments(clip_v, w, h, triangles=tris, depth_only=True, at=tiles))
    pc, dc = np.concatenate([f.pixel for f in coarse]), np.concatenate([f.depth for f in coarse])
    y, x = np.divmod(pf, w)
    in_tiles = tiles.mask[y // 8, x // 8]
    assert len(pc) < 0.85 * len(pf)             # the spans are cut to the wanted tiles
    kept = tiles.mask[pc // w // 8, pc % w // 8]
    assert sorted(zip(pf[in_tiles].tolist(), df[in_tiles].tolist())) == \
        sorted(zip(pc[kept].tolist(), dc[kept].tolist()))
    small = tris[400:]         # the small triangles away from every wanted tile cost nothing
    left = raster.Tiles.of_mask(np.arange(w)[None, :].repeat(h, 0) < w // 3, 8)
    n_full = sum(len(f.pixel) for f in raster.fragments(clip_v, w, h, triangles=small, depth_only=True))
    n_left = sum(len(f.pixel) for f in raster.fragments(clip_v, w, h, triangles=small, depth_only=True, at=left))
    assert 50 < n_full and n_left < 0.7 * n_full
    with pytest.raises(ValueError, match="viewport"):
        list(raster.fragments(clip_v, w + 1, h, triangles=tris, at=at))


@pytest.mark.parametrize("dtype", [np.float64, np.int64, np.uint8, bool])
def test_gather_is_take_for_indices_in_range(dtype):
    # raster.gather (NumPy's "clip" take, without the default mode's per-index check) gives
    # np.take's elements for every index in [0, n), along any axis and for index arrays of any
    # shape, as the rasterizer's gathers use it; and it keeps the source's dtype.
    rng = np.random.default_rng(7)
    a = (rng.random((5, 300)) * 200).astype(dtype)
    for axis, n in ((None, a.size), (0, 5), (1, 300)):
        index = rng.integers(0, n, size=(3, 41))
        index[0, :2] = (0, n - 1)                     # both ends
        got = raster.gather(a, index, axis=axis)
        assert got.dtype == a.dtype
        np.testing.assert_array_equal(got, np.take(a, index, axis=axis))


def test_vertex_take_checks_the_callers_indices_once():
    # vertex_take gives the clip-mode gather only when every index lies in [0, n); otherwise
    # np.take, which wraps a negative index and raises for one out of range (as before), so a
    # caller's bad triangle still fails loudly in fragments.
    a = np.arange(10.0) * 3
    ok = np.array([[0, 9, 4], [1, 2, 3]])
    assert raster.vertex_take(ok, 10) is raster.gather
    assert raster.vertex_take(np.zeros((0, 3), np.int64), 10) is raster.gather
    assert raster.vertex_take(ok - 1, 10) is np.take
    assert raster.vertex_take(ok + 1, 10) is np.take
    np.testing.assert_array_equal(raster.vertex_take(ok - 1, 10)(a, ok - 1), a[ok - 1])
    clip = np.array([[-0.5, -0.5, 0.0, 1.0], [0.5, -0.5, 0.0, 1.0], [0.0, 0.5, 0.0, 1.0]])
    with pytest.raises(IndexError):
        list(raster.fragments(clip, 16, 16, triangles=np.array([[0, 1, 3]]), depth_only=True))
    wrapped = list(raster.fragments(clip, 16, 16, triangles=np.array([[0, 1, -1]]), depth_only=True))
    plain = list(raster.fragments(clip, 16, 16, triangles=np.array([[0, 1, 2]]), depth_only=True))
    assert sum(len(f.pixel) for f in plain) > 20
    np.testing.assert_array_equal(np.concatenate([f.pixel for f in wrapped]), np.concatenate([f.pixel for f in plain]))


def test_pixel_shifts_are_floor_divisions():
    # The rasterizer takes pixels to tiles and subpixels to pixels by shifts (Tiles.tile,
    # SUBPIXEL_BITS): for every int64, negative ones too, the floor of the division; and a tile
    # size that is no power of two divides.
    assert raster.SUBPIXEL == 1 << raster.SUBPIXEL_BITS
    v = np.concatenate([np.arange(-3000, 3000), np.array([-2**40 - 1, 2**40 + 7])])
    np.testing.assert_array_equal(v >> raster.SUBPIXEL_BITS, v // raster.SUBPIXEL)
    for size in (8, 16, 6):
        tiles = raster.Tiles(np.ones((3, 3), bool), size)
        np.testing.assert_array_equal(tiles.tile(v), v // size)


@pytest.mark.parametrize("size", [8, 6])
def test_a_band_of_tiles_is_the_tiles_of_its_rows(size):
    # Tiles.rows(r0, r1) (the bands of a map drawn on several threads) is made from the whole
    # tiles' tables, and answers as the tiles of the mask with the other rows False would: the
    # same summed-area table, the same cut of every span and the same any_in.
    rng = np.random.default_rng(size)
    th, tw = 13, 11
    mask = rng.random((th, tw)) < 0.45
    whole = raster.Tiles(mask, size)
    w, h = tw * size - 3, th * size - 2
    rows = rng.integers(0, h, 4000)
    x_lo = rng.integers(0, w, 4000)
    length = np.minimum(rng.integers(0, 3 * size + 20, 4000), w - x_lo)
    row0, col0 = rng.integers(0, h, 500), rng.integers(0, w, 500)
    row1, col1 = np.minimum(row0 + rng.integers(0, 20, 500), h - 1), np.minimum(col0 + rng.integers(0, 20, 500), w - 1)
    for r0, r1 in ((0, th), (0, 4), (4, 9), (9, th), (5, 6)):
        own = mask.copy()
        own[:r0] = own[r1:] = False
        plain = raster.Tiles(own, size)
        band = whole.rows(r0, r1)
        np.testing.assert_array_equal(band.mask, own)
        np.testing.assert_array_equal(band._sat, plain._sat)
        got, want = band.cut(rows, x_lo, length), plain.cut(rows, x_lo, length)
        assert np.count_nonzero(want[1]) > 100 or r1 - r0 == 1
        for g, e in zip(got, want):
            np.testing.assert_array_equal(g, e)
        np.testing.assert_array_equal(band.any_in(row0, row1, col0, col1), plain.any_in(row0, row1, col0, col1))


def test_the_cut_of_a_span_runs_from_its_first_to_its_last_wanted_tile():
    # Tiles.cut against a loop: a span of row r, columns [x0, x0 + n), keeps the columns from the
    # start of the first wanted tile it meets to the end of the last one (nothing if it meets
    # none); columns of unwanted tiles between them stay.
    rng = np.random.default_rng(21)
    for size in (8, 5):
        mask = rng.random((7, 9)) < 0.4
        tiles = raster.Tiles(mask, size)
        w = 9 * size
        rows = rng.integers(0, 7 * size, 600)
        x_lo = rng.integers(0, w, 600)
        length = np.minimum(rng.integers(0, 4 * size, 600), w - x_lo)
        lo, n = tiles.cut(rows, x_lo, length)
        for r, x0, k, a, m in zip(rows, x_lo, length, lo, n):
            wanted = [c for c in range(x0, x0 + k) if mask[r // size, c // size]]
            if not wanted:
                assert m == 0
                continue
            first, last = wanted[0] // size * size, (wanted[-1] // size + 1) * size
            assert (a, m) == (max(x0, first), min(x0 + k, last) - max(x0, first))
        assert np.count_nonzero(n) > 100 and np.count_nonzero((n > 0) & (n < length)) > 20
