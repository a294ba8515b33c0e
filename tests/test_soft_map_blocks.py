"""The soft maps' S does not depend on how their work is cut: the samples' blocks, the threads, the
parts of a map drawn side by side.

``LightMaps.soft_blocks`` cuts a light's samples into blocks whose size depends on the thread count,
and a map drawn on several threads is drawn in bands of its rows side by side
(``shadow_map.row_bands``), of which the caller clears only the rows of the wanted tiles
(``shadow_map.drawn_rows``).  Every step of a soft lookup is per sample, and every fragment of a
depth-only draw in tiles lies in those rows, so S must be the same to the bit as one block on one
thread.
"""

import sys
import threading
import time

import numpy as np
import pytest

import core
from core import raster
from core.shadows import pcss, shadow_map
from tests.scenes import box, camera, ground

pytest.importorskip("embreex")

LIGHTS = {
    "point": lambda: core.PointLight((0, 0, 1), radius=0.3, name="point"),       # across cube faces
    "spot": lambda: core.SpotLight((0, 0, 3), (-0.2, 0, -1), cutoff_deg=50, radius=0.3, name="spot"),
    "sun": lambda: core.DirectionalLight((0.3, 0, -1), angle_deg=10, name="sun"),
    "area": lambda: core.AreaLight((0, 0, 3), (0, 0, -1), size=0.8, name="area"),
}


def scene(name):
    cam = camera((-1.4, -0.01, 2.5), (-1.4, 0, 0), 96, 72, fov_deg=35)
    return core.Scene([ground(8.0, 6), box(0.4, (-1.0, 0, 0.2)), box(0.25, (-1.6, 0.3, 0.5), name="cube")],
                      [core.Material()], [LIGHTS[name]()], cam)


def _s(sc, technique, options, n_threads):
    return np.asarray(core.Renderer(sc, threads=n_threads, shadow_options=options).shadow(technique))[0]


@pytest.mark.parametrize("technique", ["shadow_map", "psm"])
@pytest.mark.parametrize("name", list(LIGHTS))
def test_soft_s_is_the_same_in_any_blocks_threads_and_parts(name, technique, monkeypatch):
    sc = scene(name)
    options = {"shadow_filter": "pcss", "shadow_map_resolution": 256}
    one = _s(sc, technique, options, 1)
    assert np.count_nonzero(one < 0.95) > 30 and np.count_nonzero((one > 0.05) & (one < 0.95)) > 10, \
        "a penumbra to compare"
    blocks, parts, sides = [], [], []
    soft_blocks, row_bands = shadow_map.LightMaps.soft_blocks, shadow_map.row_bands
    side_by_side = shadow_map.LightMaps._faces_side_by_side

    def spy_sides(self, faces, prepared, drawn, look, released, n_threads, *args):
        sides.append(len(faces))
        return side_by_side(self, faces, prepared, drawn, look, released, n_threads if len(sides) == 1 else 1, *args)

    def spy_blocks(self, sel_all, n_threads):
        out = soft_blocks(self, sel_all, n_threads)
        blocks.append(len(out))
        return out

    def spy_bands(at, resolution, n):
        out = row_bands(at, resolution, n)
        parts.append((at is None or bool(at.mask.all()), len(out)))
        return out
    monkeypatch.setattr(shadow_map.LightMaps, "soft_blocks", spy_blocks)
    monkeypatch.setattr(shadow_map, "row_bands", spy_bands)
    monkeypatch.setattr(shadow_map.LightMaps, "_faces_side_by_side", spy_sides)
    monkeypatch.setattr(shadow_map, "LOOKUPS_PER_CHUNK", 97)
    monkeypatch.setattr(shadow_map, "SOFT_LOOKUPS_PER_CHUNK", 301)
    monkeypatch.setattr(raster, "TRIANGLES_PER_CHUNK", 8)          # several chunks: the map drawn in bands
    monkeypatch.setattr(pcss, "TAP_CHUNK", 53)                     # the tap loops in pieces of 53 samples
    cut = _s(sc, technique, options, 2)
    assert max(blocks) > 4, blocks
    if name == "point" and technique == "shadow_map":
        # A cube map: its faces side by side, a thread each; then (a second render) all on one thread
        # in turn, each face drawn into the buffer the one before left (only its own rows cleared).
        assert sides == [2], sides
        assert np.array_equal(one, _s(sc, technique, options, 2)) and sides == [2, 2]
    else:
        assert any(count > 1 for _, count in parts), ("a map drawn in bands", parts)
    if technique == "shadow_map" and name not in ("sun", "point"):   # (the sun and PSM may draw their maps whole;
        # the point light's faces are drawn a face per thread)
        assert any(not whole and count > 1 for whole, count in parts), ("a map drawn in tiles, in bands", parts)
    assert np.array_equal(one, cut), (int(np.count_nonzero(one != cut)), float(np.abs(one - cut).max()))


def test_a_map_drawn_in_bands_in_tiles_is_the_whole_map_there():
    """rasterize_depth on two threads in tiles (in bands of rows, into the rows the caller cleared,
    drawn_rows): inside the wanted tiles every texel is the whole map's (one thread, no tiles); a
    band or a cleared range that left out a row of theirs would differ."""
    rng = np.random.default_rng(3)
    res, n = 96, 600
    centres = rng.uniform(-1.2, 1.2, size=(n, 1, 2))
    corners = np.concatenate([centres + rng.normal(scale=0.15, size=(n, 3, 2)),
                              rng.uniform(-0.9, 0.9, size=(n, 3, 1)), np.ones((n, 3, 1))], axis=2)
    whole = shadow_map.rasterize_depth(corners, res)
    mask = np.zeros((res // 8, res // 8), dtype=bool)
    mask[3:7, 2:5] = True
    mask[9, 10] = True
    tiles = raster.Tiles(mask, 8)
    lo, hi = shadow_map.drawn_rows(tiles, res, res * res)
    chunk = raster.TRIANGLES_PER_CHUNK
    try:
        raster.TRIANGLES_PER_CHUNK = 64
        with core.threads.using(2):
            depth = np.empty(res * res)
            depth[lo:hi] = np.inf
            bands = shadow_map.rasterize_depth(corners, res, depth=depth, at=tiles)
            assert len(shadow_map.row_bands(tiles, res, 2)) == 2
    finally:
        raster.TRIANGLES_PER_CHUNK = chunk
    wanted = np.kron(mask, np.ones((8, 8), dtype=bool)).reshape(-1)
    assert np.isfinite(whole[wanted]).sum() > 400
    assert np.array_equal(bands[wanted], whole[wanted])
    assert (lo, hi) == (3 * 8 * res, 10 * 8 * res)


def test_a_map_of_indexed_triangles_drawn_in_bands_is_the_whole_map():
    """The bands set up only the triangles whose rows can reach them (band_triangles): drawn in
    bands on two threads (whole, and in tiles) the map is the one-thread map to the bit, with
    triangles the rasterizer clips (corners behind the eye and beyond the guard band) among them."""
    rng = np.random.default_rng(4)
    res, n = 128, 900
    xy = rng.uniform(-1.3, 1.3, size=(n, 2))
    vertices = np.concatenate([xy, rng.uniform(-0.9, 0.9, size=(n, 1)), np.ones((n, 1))], axis=1)
    vertices[:20, 3] = -0.5                         # behind the eye: clipped
    vertices[20:30, :2] *= 40.0                     # beyond the guard band: clipped
    near = np.argsort(np.abs(xy[:, None, 0] - xy[None, :, 0]) + np.abs(xy[:, None, 1] - xy[None, :, 1]), axis=1)
    triangles = np.stack([np.arange(n), near[:, 1], near[:, 2]], axis=1)
    whole = shadow_map.rasterize_depth(vertices, res, triangles)
    mask = np.zeros((res // 8, res // 8), dtype=bool)
    mask[2:9, 3:12] = True
    mask[12:15, 1] = True
    tiles = raster.Tiles(mask, 8)
    chunk = raster.TRIANGLES_PER_CHUNK
    try:
        raster.TRIANGLES_PER_CHUNK = 64
        with core.threads.using(2):
            banded = shadow_map.rasterize_depth(vertices, res, triangles)
            depth = np.full(res * res, np.inf)
            in_tiles = shadow_map.rasterize_depth(vertices, res, triangles, depth=depth, at=tiles)
            own = shadow_map.band_triangles(raster.project_vertices(vertices, res, res), triangles,
                                            shadow_map.row_bands(None, res, 2))
    finally:
        raster.TRIANGLES_PER_CHUNK = chunk
    assert len(own) == 2 and all(len(o) < n for o in own), [len(o) for o in own]   # the bands split the work
    assert np.isfinite(whole).sum() > 2000
    assert np.array_equal(banded, whole)
    wanted = np.kron(mask, np.ones((8, 8), dtype=bool)).reshape(-1)
    assert np.array_equal(in_tiles[wanted], whole[wanted])


def test_the_triangles_left_out_in_tiles_give_no_fragment_there():
    """tile_triangles sets up only the triangles whose boxes meet a wanted tile (and every clipped
    one): each triangle it leaves out, drawn alone in those tiles, gives no fragment; it leaves most
    of them out; and a map drawn in tiles on one and on two threads is the whole map there, to the bit."""
    rng = np.random.default_rng(7)
    res, n = 128, 2500
    centres = rng.uniform(-1.3, 1.3, size=(n, 2))
    corners = centres[:, None, :] + rng.uniform(-0.06, 0.06, size=(n, 3, 2))     # small triangles
    vertices = np.concatenate([corners.reshape(-1, 2), rng.uniform(-0.9, 0.9, size=(3 * n, 1)),
                               np.ones((3 * n, 1))], axis=1)
    vertices[0:90:3, 3] = -0.5                       # one corner behind the eye: clipped
    vertices[90:150:3, :2] *= 40.0                   # one corner beyond the guard band: clipped
    triangles = np.arange(3 * n).reshape(n, 3)
    mask = np.zeros((res // 8, res // 8), dtype=bool)
    mask[2:6, 3:7] = True
    mask[12:15, 1] = True
    mask[9, 14] = True
    tiles = raster.Tiles(mask, 8)
    projected = raster.project_vertices(vertices, res, res)
    kept = shadow_map.tile_triangles(projected, triangles, tiles, res)
    assert np.all(np.diff(kept) > 0) and 0 < len(kept) < n // 3, len(kept)
    out = np.setdiff1d(np.arange(n), kept)
    wanted = np.kron(mask, np.ones((8, 8), dtype=bool)).reshape(-1)
    drawn = [sum(len(f.pixel) for f in raster.fragments(vertices, res, res, triangles=triangles[[i]],
                                                         depth_only=True, at=tiles)) for i in out]
    assert sum(drawn) == 0
    near = [i for i in out if sum(len(f.pixel) for f in raster.fragments(vertices, res, res,
                                                                       triangles=triangles[[i]])) > 0]
    assert len(near) > 100                           # left-out triangles that do cover texels elsewhere
    whole = shadow_map.rasterize_depth(vertices, res, triangles)
    assert np.isfinite(whole[wanted]).sum() > 400
    chunk = raster.TRIANGLES_PER_CHUNK
    try:
        raster.TRIANGLES_PER_CHUNK = 64
        for n_threads in (1, 2):
            with core.threads.using(n_threads):
                depth = np.full(res * res, np.inf)
                shadow_map.rasterize_depth(vertices, res, triangles, depth=depth, at=tiles)
            assert np.array_equal(depth[wanted], whole[wanted]), n_threads
    finally:
        raster.TRIANGLES_PER_CHUNK = chunk


def test_threads_take_the_bands_in_turn_and_draw_each_once(monkeypatch):
    """On two threads a map is cut into BANDS_PER_THREAD bands per thread, each thread taking the
    next band not yet taken: every band is drawn once (one fragments call each), the map is the
    one-thread map to the bit, whole and in tiles, and the progress (relayed by polled_map) never
    goes backwards and ends at 1."""
    rng = np.random.default_rng(11)
    res, n = 128, 1500
    xy = rng.uniform(-1.3, 1.3, size=(n, 2))
    vertices = np.concatenate([xy, rng.uniform(-0.9, 0.9, size=(n, 1)), np.ones((n, 1))], axis=1)
    near = np.argsort(np.abs(xy[:, None, 0] - xy[None, :, 0]) + np.abs(xy[:, None, 1] - xy[None, :, 1]), axis=1)
    triangles = np.stack([np.arange(n), near[:, 1], near[:, 2]], axis=1)
    whole = shadow_map.rasterize_depth(vertices, res, triangles)
    mask = np.zeros((res // 8, res // 8), dtype=bool)
    mask[1:14, 2:13] = True
    tiles = raster.Tiles(mask, 8)
    monkeypatch.setattr(raster, "TRIANGLES_PER_CHUNK", 64)
    made, drawn = [], []
    row_bands, fragments = shadow_map.row_bands, raster.fragments

    def spy_bands(at, resolution, parts):
        made.append(row_bands(at, resolution, parts))
        return made[-1]

    def spy_fragments(*args, at=None, **kwargs):
        drawn.append(at)
        return fragments(*args, at=at, **kwargs)
    monkeypatch.setattr(shadow_map, "row_bands", spy_bands)
    monkeypatch.setattr(raster, "fragments", spy_fragments)
    for at in (None, tiles):
        made.clear()
        drawn.clear()
        seen = []
        with core.threads.using(2):
            depth = np.full(res * res, np.inf)
            shadow_map.rasterize_depth(vertices, res, triangles, depth=depth, at=at,
                                       progress=lambda f, message, seen=seen: seen.append(f))
        assert len(made) == 1 and len(made[0]) == 2 * shadow_map.BANDS_PER_THREAD, [len(b) for b in made]
        assert sorted(map(id, drawn)) == sorted(map(id, made[0])), "each band drawn once"
        assert seen and all(b >= a for a, b in zip(seen, seen[1:])) and seen[-1] <= 1.0, seen
        inside = np.ones(res * res, bool) if at is None else np.kron(mask, np.ones((8, 8), bool)).reshape(-1)
        assert np.isfinite(whole[inside]).sum() > 800
        assert np.array_equal(depth[inside], whole[inside])


@pytest.mark.parametrize("fail_at", ["draw", "lookup", "prepare"])
def test_a_cube_maps_failing_step_ends_every_thread_and_leaves_no_face_alive(fail_at, monkeypatch):
    """The cube faces' steps on two threads (LightMaps._faces_side_by_side): an error in one step
    (a face's drawing, a block's lookups, a face's blocks) reaches the caller, the other thread
    stops at its next step (no hang), every face is let go, and the next render gives the
    one-thread S."""
    sc = scene("point")
    options = {"shadow_filter": "pcss", "shadow_map_resolution": 256}
    one = _s(sc, "shadow_map", options, 1)
    maps, calls = [], {"n": 0}
    light_maps = shadow_map.light_maps

    def kept(*args, **kwargs):
        lm = light_maps(*args, **kwargs)
        maps.append(lm)
        return lm
    target = {"draw": (shadow_map.DepthMap, "draw"), "lookup": (pcss, "soft_lookup"),
              "prepare": (shadow_map.LightMaps, "soft_block")}[fail_at]
    original = getattr(*target)

    def failing(*args, **kwargs):
        calls["n"] += 1
        if fail_at == "prepare":         # the first block of a face other than the first prepared (a thread's)
            calls.setdefault("first", args[1])
            if args[1] is not calls["first"]:
                raise RuntimeError("a step failed")
        elif calls["n"] == 2:
            raise RuntimeError("a step failed")
        return original(*args, **kwargs)
    monkeypatch.setattr(shadow_map, "light_maps", kept)
    monkeypatch.setattr(shadow_map, "SOFT_LOOKUPS_PER_CHUNK", 301)     # several blocks per face
    monkeypatch.setattr(*target, failing)
    r = core.Renderer(sc, threads=2, shadow_options=options)
    raised = []

    def render():
        try:
            r.shadow("shadow_map")
        except RuntimeError as e:
            raised.append(str(e))
    caller = threading.Thread(target=render, daemon=True)
    caller.start()
    caller.join(timeout=60.0)
    assert not caller.is_alive(), "a thread kept waiting for the failed step"
    assert raised == ["a step failed"], raised
    # ... and no thread is still in the faces' step loop (one waiting for the failed step would be)
    for _ in range(100):
        stuck = [t for t, frame in sys._current_frames().items()
                 if any(f.f_code is shadow_map.LightMaps._faces_side_by_side.__code__
                        or f.f_code.co_qualname.startswith("LightMaps._faces_side_by_side.")
                        for f in _stack(frame))]
        if not stuck:
            break
        time.sleep(0.05)
    assert not stuck, "a thread kept waiting for the failed step"
    assert maps and len(maps[-1].maps) == 6
    assert all(m.z_ndc is None for lm in maps for m in lm.maps)
    monkeypatch.setattr(*target, original)
    assert np.array_equal(np.asarray(r.shadow("shadow_map"))[0], one)


def _stack(frame):
    while frame is not None:
        yield frame
        frame = frame.f_back


def test_order_depths_of_a_map_drawn_in_tiles_are_the_windows_in_each_bands_wanted_columns():
    """pcss.order_depths(tiles=): each band of rows converted only from its first to its last wanted
    tile (a depth-only span is cut to run between the wanted tiles it crosses) gives the window's
    order depths to the bit; spans that ran past the band's last wanted tile would differ."""
    from core.shadows import pcss
    rng = np.random.default_rng(5)
    res, n = 96, 400
    centres = rng.uniform(-1.2, 1.2, size=(n, 1, 2))
    corners = np.concatenate([centres + rng.normal(scale=0.2, size=(n, 3, 2)),
                              rng.uniform(-0.9, 0.9, size=(n, 3, 1)), np.ones((n, 3, 1))], axis=2)
    mask = np.zeros((res // 8, res // 8), dtype=bool)
    mask[2:5, 3] = mask[2, 9] = mask[6:9, 1:4] = mask[11, 6] = True       # gaps between wanted tiles
    tiles = raster.Tiles(mask, 8)
    depth = np.full(res * res, np.inf)
    shadow_map.rasterize_depth(corners, res, depth=depth, at=tiles)
    m = shadow_map.DepthMap(np.eye(4), "perspective", res, 0.1, 10.0, tan_half=1.0)
    m.z_ndc = depth
    window = pcss.tiles_window(tiles, res)
    for chunk in (1 << 16, 200):                 # one band, and bands of one tile row
        with_tiles = pcss.order_depths(m, np.float32, chunk=chunk, window=window, tiles=tiles)
        assert np.array_equal(with_tiles, pcss.order_depths(m, np.float32, window=window))
    assert np.isfinite(with_tiles).sum() > 300
    whole = pcss.order_depths(m, np.float32)
    assert np.array_equal(with_tiles, whole)
