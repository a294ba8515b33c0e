"""Threads: every thread count gives the same arrays to the bit, and the pool behaves.

The passes split their work by the data only (chunks of triangles, samples
or rays) and join the results in order; the z-buffer is drawn in parts that
are joined by depth, ties to the later part.  The chunks are made tiny here
(monkeypatched constants), so that a small scene is cut into many parts, as
a large one is.
"""

import importlib
import importlib.util
import os
import threading
import time

import numpy as np
import pytest

import core
from core import geometry, normals, primitives, raster, shading, threads, transforms, visibility
from core.shadows import raytrace

render = importlib.import_module("core.render")     # the module (core.render is the function)

TECHNIQUES = ("none", "raytraced", "shadow_map", "psm", "shadow_volume")
OPTIONS = {"shadow_map_resolution": 128, "psm_resolution": 128, "soft_shadow_rays": 4}


def scene():
    """Closed meshes on a ground plane (triangles in several z-buffer parts), a soft lamp, a sun, a spot."""
    sv, st = primitives.uv_sphere(0.5, 16, 10)
    bv, bt = primitives.box((0.7, 0.7, 0.7))
    gv, gt = primitives.plane(6, 8)
    meshes = [core.Mesh(sv, st, transform=primitives.translate_scale((-0.8, 0.0, 0.5)), name="sphere"),
              core.Mesh(bv, bt, transform=primitives.translate_scale((0.8, 0.3, 0.35)), name="box"),
              core.Mesh(sv, st, transform=primitives.translate_scale((0.1, 1.0, 0.4), (0.6, 0.6, 0.6)),
                        name="small sphere"),
              # Two coplanar overlapping quads: equal depths, where the later triangle must win.
              core.Mesh(gv, gt, name="ground"), core.Mesh(gv, gt, name="ground again")]
    lights = [core.PointLight((2.0, -1.5, 3.0), intensity=8, name="lamp", radius=0.3),
              core.DirectionalLight((-0.4, 0.3, -0.85), name="sun"),
              core.SpotLight((-2, -2, 3), (0.5, 0.5, -0.7), intensity=10, name="spot")]
    cam = core.Camera.look_at((3.0, -3.5, 2.5), (0, 0, 0.3), fov_deg=45, width=96, height=72, near=0.1, far=50)
    return core.Scene(meshes, [core.Material(), core.Material("shiny", shininess=60)], lights, cam,
                      ambient=(0.05, 0.05, 0.05))


SCENE = scene()


@pytest.fixture
def tiny_chunks(monkeypatch):
    monkeypatch.setattr(raster, "TRIANGLES_PER_CHUNK", 64)
    monkeypatch.setattr(visibility, "SAMPLES_PER_CHUNK", 500)
    monkeypatch.setattr(visibility, "TRIANGLES_PER_CHUNK", 50)
    monkeypatch.setattr(shading, "SAMPLES_PER_CHUNK", 700)
    monkeypatch.setattr(raytrace, "RAYS_PER_CHUNK", 300)
    monkeypatch.setattr(raytrace, "RAY_BLOCK", 64)
    monkeypatch.setattr(raytrace, "SOFT_RAYS_PER_CHUNK", 400)


def arrays(result):
    return {name: getattr(result, name) for name in ("color", "alpha", "depth", "triangle", "normal", "shadow")}


def assert_bits_equal(a, b, what):
    assert a.dtype == b.dtype and a.shape == b.shape, what
    assert np.array_equal(np.ascontiguousarray(a).view(np.uint8), np.ascontiguousarray(b).view(np.uint8)), \
        f"{what}: {int((a != b).sum())} values differ"


@pytest.mark.parametrize("technique", TECHNIQUES)
def test_every_thread_count_gives_the_same_bits(tiny_chunks, technique):
    images = {}
    for n in (1, 2, 3):
        r = core.Renderer(SCENE, shadow_options=OPTIONS, threads=n)
        images[n] = arrays(r.render(lighting="blinn_phong", shading="phong", shadows=technique))
        if n == 1:
            gouraud = arrays(r.render(lighting="phong", shading="gouraud", shadows=technique))
        else:
            for name, a in arrays(r.render(lighting="phong", shading="gouraud", shadows=technique)).items():
                assert_bits_equal(a, gouraud[name], f"{technique}, gouraud, {n} threads: {name}")
    assert (images[1]["triangle"] >= 0).sum() > 3000
    if technique != "none":
        assert ((images[1]["shadow"] > 0) & (images[1]["shadow"] < 1)).any() or technique != "raytraced"
        assert (images[1]["shadow"] == 0).any()
    for n in (2, 3):
        for name, a in images[n].items():
            assert_bits_equal(a, images[1][name], f"{technique}, {n} threads: {name}")


def test_the_camera_pass_in_parts_is_the_one_pass(tiny_chunks):
    r = core.Renderer(SCENE, threads=1)
    geometry = r.base_geometry
    one = visibility.camera_pass(geometry, r.camera, n_threads=1)
    for n in (2, 3, 5):
        parts = visibility.camera_pass(geometry, r.camera, n_threads=n)
        for name in ("index", "tri", "bary", "position", "distance", "view_dir", "back", "zbuffer"):
            assert_bits_equal(getattr(parts, name), getattr(one, name), f"{n} threads: {name}")
    # The coplanar copy of the ground is drawn later, so it wins every tie.
    first, second = geometry.mesh_ranges[3], geometry.mesh_ranges[4]
    ground = (one.tri >= first[0]) & (one.tri < second[1])
    assert ground.sum() > 1000 and (one.tri[ground] >= second[0]).all()


def test_joined_zbuffers_are_the_one_pass_zbuffer():
    rng = np.random.default_rng(3)
    clip = np.concatenate([rng.uniform(-1.5, 1.5, (300, 2)), rng.uniform(-0.9, 0.9, (300, 1)),
                           np.ones((300, 1))], axis=1)
    clip[150:, 2] = np.round(clip[150:, 2], 1)                 # many equal depths: ties between parts
    tris = rng.integers(0, 300, (400, 3))
    whole = raster.zbuffer(clip, 50, 40, triangles=tris)
    for cut in (1, 64, 200, 399):
        a = raster.zbuffer(clip, 50, 40, triangles=tris[:cut], ids=np.arange(cut))
        b = raster.zbuffer(clip, 50, 40, triangles=tris[cut:], ids=np.arange(cut, 400))
        tri, depth = raster.join_zbuffers(a, b)
        np.testing.assert_array_equal(tri, whole[0])
        np.testing.assert_array_equal(depth, whole[1])


def test_resolve_and_ranges():
    assert threads.resolve(None) == threads.resolve(0) == threads.available() >= 1
    assert threads.resolve(3) == 3
    for bad in (-1, 1.5, True, "2"):
        with pytest.raises(ValueError, match="threads"):
            threads.resolve(bad)
        with pytest.raises(core.SceneError, match="threads: must be"):
            core.Renderer(SCENE, threads=bad)
    assert threads.ranges(10, 4) == [(0, 4), (4, 8), (8, 10)]
    assert threads.ranges(9, 4) == [(0, 4), (4, 9)]             # never a last piece of one row
    assert threads.ranges(1, 4) == [(0, 1)] and threads.ranges(0, 4) == []


def test_parallel_map_keeps_the_order_and_reports_in_the_callers_thread():
    caller = threading.get_ident()
    seen = []

    def slow_square(x):
        time.sleep(0.01 * (5 - x % 5))                    # later items finish first
        return x * x, threading.get_ident()

    out = threads.parallel_map(slow_square, range(12), 3, lambda f, m: seen.append((f, threading.get_ident())))
    assert [v for v, _ in out] == [x * x for x in range(12)]
    assert len({t for _, t in out}) > 1 and caller not in {t for _, t in out}
    assert [f for f, _ in seen] == [i / 12 for i in range(12)] and {t for _, t in seen} == {caller}
    assert [v for v, _ in threads.parallel_map(slow_square, range(4), 1)] == [0, 1, 4, 9]


def test_a_cancel_in_parallel_map_stops_the_items_not_started():
    started = []

    def item(x):
        started.append(x)
        time.sleep(0.02)
        return x

    def cancel_at_3(fraction, message):
        if fraction >= 3 / 40:
            raise core.Cancelled("stop")

    with pytest.raises(core.Cancelled):
        threads.parallel_map(item, range(40), 2, cancel_at_3)
    count = len(started)
    time.sleep(0.1)
    assert len(started) == count and count <= 3 + 2 + 1          # the window: no item starts after the cancel


def _long_items(*message):
    """(ticks, fn(i, tick)): two items of 200 ticks 10 ms apart (2 s if nobody stops them), ``ticks``
    counting each one's, every tick made with ``message`` (none: tick(fraction) alone)."""
    ticks = [0, 0]

    def long_item(i, tick):
        for _ in range(200):
            time.sleep(0.01)
            ticks[i] += 1
            tick(ticks[i] / 200, *message)
        return i
    return ticks, long_item


def test_polled_map_beats_and_a_cancel_ends_the_items_at_their_next_tick():
    ticks, long_item = _long_items()
    beats = []

    def cancel_after_2_beats(fraction, message):
        beats.append(fraction)
        if len(beats) == 2:
            raise core.Cancelled("stop")

    start = time.perf_counter()
    with pytest.raises(core.Cancelled):
        threads.polled_map(long_item, [0, 1], 2, cancel_after_2_beats)
    assert time.perf_counter() - start < 2 * threads.BEAT + 0.5
    assert 0 < beats[0] <= beats[1] < 1
    stopped = list(ticks)
    time.sleep(0.1)
    assert ticks == stopped                                 # both items have ended


def test_polled_map_each_tick_relays_every_message_and_a_cancel_ends_the_items():
    def item(name, tick):
        for k in range(5):
            time.sleep(0.002)
            tick((k + 1) / 5, f"{name} {k}")
        return name

    seen = []
    assert threads.polled_map(item, ["a", "b"], 2, lambda f, m: seen.append((f, m)), each_tick=True) == ["a", "b"]
    assert sorted(m for _, m in seen) == sorted(f"{n} {k}" for n in "ab" for k in range(5))   # every tick, once
    fractions = [f for f, _ in seen]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0
    for name in "ab":                                       # each item's ticks in the order it made them
        assert [m for _, m in seen if m.startswith(name)] == [f"{name} {k}" for k in range(5)]

    ticks, long_item = _long_items("step")
    calls = []

    def cancel_at_3(fraction, message):
        calls.append(message)
        if len(calls) == 3:
            raise core.Cancelled("stop")

    start = time.perf_counter()
    with pytest.raises(core.Cancelled):
        threads.polled_map(long_item, [0, 1], 2, cancel_at_3, each_tick=True)
    assert time.perf_counter() - start < 0.5
    stopped = list(ticks)
    time.sleep(0.1)
    assert ticks == stopped                                 # both items have ended


def test_a_beating_step_reports_while_it_runs_and_a_cancel_returns_at_once():
    seen = []
    assert threads.beating(lambda p: (time.sleep(0.35), p(0.5), 7)[2], lambda f, m: seen.append(m), "step") == 7
    assert len(seen) >= 2 and set(seen) == {"step"}

    def cancel(fraction, message):
        raise core.Cancelled("stop")

    start = time.perf_counter()
    with pytest.raises(core.Cancelled):
        threads.beating(lambda p: time.sleep(1.0), cancel, "step")
    assert time.perf_counter() - start < threads.BEAT + 0.3


def test_a_depth_map_drawn_in_parts_is_the_one_pass_map(monkeypatch):
    from core.shadows import shadow_map
    monkeypatch.setattr(raster, "TRIANGLES_PER_CHUNK", 32)
    rng = np.random.default_rng(5)
    clip = np.concatenate([rng.uniform(-1.2, 1.2, (400, 3)), np.ones((400, 1))], axis=1)
    tris = rng.integers(0, 400, (500, 3))
    corners = clip[tris]
    wanted = raster.Texels(rng.random(64 * 64) < 0.2, 64, 64)
    one = {}
    for n in (1, 2, 3):
        with threads.using(n):
            assert threads.current() == n
            maps = (shadow_map.rasterize_depth(clip, 64, tris), shadow_map.rasterize_depth(corners, 64),
                    shadow_map.rasterize_depth(clip, 64, tris, at=wanted))
        if n == 1:
            one = maps
            assert np.isfinite(maps[0]).sum() > 2000 and np.isfinite(maps[2]).sum() > 400
        for a, b in zip(maps, one):
            np.testing.assert_array_equal(a, b)
    assert threads.current() == 1


def test_the_command_line_takes_threads(tmp_path, capsys):
    from core import cli
    path = str(tmp_path / "scene.npz")
    core.save_scene(SCENE, path)
    images = []
    for n in ("1", "2", "0"):
        out = tmp_path / f"render{n}.png"
        assert cli.main(["render", path, "-o", str(out), "--shadows", "raytraced", "--threads", n]) == 0
        images.append(out.read_bytes())
    assert len(images[0]) > 1000 and images[1] == images[0] and images[2] == images[0]
    with pytest.raises(SystemExit) as exit_:
        cli.main(["render", path, "-o", str(tmp_path / "x.png"), "--threads", "-1"])
    assert exit_.value.code == 2 and "--threads: must be in [0, 4096], got -1" in capsys.readouterr().err


def _core_test_module(name):
    """The core test module ``name`` beside this file, by path: tests/blender has modules of
    the same names (test_alpha, test_reflections), and which one a plain import finds depends
    on which tests ran first."""
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), name + ".py")
    spec = importlib.util.spec_from_file_location("chiaro_core_tests." + name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("technique", ("raytraced", "shadow_map", "psm"))
def test_cut_out_casters_give_the_same_bits_on_any_thread_count(tiny_chunks, technique):
    alpha = _core_test_module("test_alpha")
    light = core.PointLight((2.5, 2.0, 3.0), intensity=20.0, name="point")
    scene = alpha.card_scene(alpha._perspective_camera(120), light)
    one = arrays(core.Renderer(scene, threads=1).render(shadows=technique))
    assert (one["shadow"] == 0).sum() > 200 and (one["shadow"] == 1).sum() > 200
    for n in (2, 3):
        for name, a in arrays(core.Renderer(scene, threads=n).render(shadows=technique)).items():
            assert_bits_equal(a, one[name], f"{technique}, cut-outs, {n} threads: {name}")


@pytest.mark.parametrize("kind", ("mirror", "cube_map"))
def test_reflections_give_the_same_bits_on_any_thread_count(tiny_chunks, kind):
    scene = _core_test_module("test_reflections").ball_scene(kind)
    options = {"cube_map_resolution": 32}
    one = arrays(core.Renderer(scene, reflection_options=options, threads=1).render(shadows="raytraced"))
    for n in (2, 3):
        r = core.Renderer(scene, reflection_options=options, threads=n)
        for name, a in arrays(r.render(shadows="raytraced")).items():
            assert_bits_equal(a, one[name], f"{kind} reflections, {n} threads: {name}")


def _cpu_while_asleep(seconds=0.25):
    """The process's CPU seconds while this thread sleeps: what other threads (a BLAS's own) burn."""
    start = time.process_time()
    time.sleep(seconds)
    return time.process_time() - start


def _until_quiet(longest=3.0):
    """Sleep until no other thread of the process burns CPU (a tenth of a second at a time), at most
    ``longest`` seconds."""
    end = time.monotonic() + longest
    while _cpu_while_asleep(0.1) > 0.002 and time.monotonic() < end:
        pass


def test_clip_coordinates_in_blocks_are_the_one_product_and_wake_no_blas_thread():
    rng = np.random.default_rng(3)
    positions = rng.normal(size=(100_003, 3)) * 40.0         # several blocks, and one large product
    m = rng.normal(size=(4, 4))
    one = positions @ m[:, :3].T + m[:, 3]            # the one product the blocks replace
    assert np.array_equal(raster.clip_coordinates(m, positions).view(np.uint8), one.view(np.uint8))
    assert np.array_equal(raster.clip_coordinates(m, positions, 2).view(np.uint8), one.view(np.uint8))
    # A BLAS that splits the one product over threads of its own lets them busy-wait
    # afterwards (OpenBLAS: about 0.1 s of CPU); the blocks are small enough to run here.
    _cpu_while_asleep(0.15)
    positions @ m[:, :3].T
    spun = _cpu_while_asleep()
    if spun < 0.01:
        pytest.skip(f"this NumPy's BLAS does not busy-wait after a large product ({spun:.3f} s of CPU)")
    raster.clip_coordinates(m, positions)
    assert _cpu_while_asleep() < spun / 3


def test_a_large_mesh_goes_through_its_3_by_3_products_on_our_thread_with_the_same_bits():
    # One mesh of 100k vertices (a user's scene, unlike the benchmark's 16 small spheres):
    # its positions and normals go through (3, 3) products that OpenBLAS would split over
    # threads of its own above about 29k columns; in blocks they give the one product's bits.
    # (The geometry's batched np.linalg.inv of the normal matrices still wakes OpenBLAS 0.3.23's
    # threads, whatever the size, so the products are timed here, not the whole geometry.)
    v, t = primitives.uv_sphere(1.0, 320, 320)
    m = np.array([[0.8, -0.6, 0.0, 0.3], [0.6, 0.8, 0.0, 0.1], [0.0, 0.0, 1.7, 1.0], [0.0, 0.0, 0.0, 1.0]])
    nm = normals.normal_matrix(m)
    vt = np.ascontiguousarray(v.T)
    _until_quiet()
    world = np.ascontiguousarray((m[:3, :3] @ vt + m[:3, 3:4]).T)   # the one products
    turned = v @ nm.T
    moved = v @ np.ascontiguousarray(m[:3, :3].T) + m[:3, 3]
    spun = _cpu_while_asleep()
    if spun < 0.01:
        pytest.skip(f"this NumPy's BLAS does not busy-wait after a large product ({spun:.3f} s of CPU)")
    _until_quiet()        # under load the spin outlasts the quarter second: let it end first
    blocked = raster.blocked_product(m[:3, :3], vt) + m[:3, 3:4]
    given = normals.transform_normals(nm, v)
    affine = transforms.affine(m, v)
    assert _cpu_while_asleep() < spun / 3
    assert np.array_equal(np.ascontiguousarray(blocked.T).view(np.uint8), world.view(np.uint8))
    assert np.array_equal(given.view(np.uint8), normals.normalize(turned).view(np.uint8))
    assert np.array_equal(affine.view(np.uint8), moved.view(np.uint8))
    # And the geometry's positions are those bits, for a mesh with and without its own normals.
    meshes = [core.Mesh(v, t, transform=m, name="big"), core.Mesh(v, t, normals=v, transform=m, name="given")]
    scene = core.Scene(meshes, [core.Material("a")], [core.PointLight((3.0, -3.0, 5.0), intensity=30.0)],
                       core.Camera.look_at((4.0, -5.0, 3.5), (0.0, 0.0, 0.3), width=64, height=48))
    g = geometry.SceneGeometry(scene)
    assert np.array_equal(g.positions[:len(v)].view(np.uint8), world.view(np.uint8))
    assert np.array_equal(g.positions[len(v):].view(np.uint8), world.view(np.uint8))


def test_a_camera_inverts_its_placement_once_and_shares_it_with_its_resolutions():
    cam = core.Camera.look_at((1.0, -4.0, 2.0), (0.0, 0.0, 0.5), width=64, height=48)
    inverse = cam.camera_from_world
    assert inverse is cam.camera_from_world and not inverse.flags.writeable
    assert np.array_equal(inverse, np.linalg.inv(cam.world_from_camera))
    bigger = cam.with_resolution(128, 96)
    assert bigger.camera_from_world is inverse
    assert np.array_equal(bigger.clip_from_world, bigger.clip_from_camera @ np.linalg.inv(bigger.world_from_camera))
    # A cached inverse is no field: the cameras compare as values, and a moved frame is inverted anew.
    assert render.same_value(cam, core.Camera.look_at((1.0, -4.0, 2.0), (0.0, 0.0, 0.5), width=64, height=48))
    moved = core.Camera.look_at((2.0, -4.0, 2.0), (0.0, 0.0, 0.5), width=64, height=48)
    cam.world_from_camera = moved.world_from_camera
    assert np.array_equal(cam.camera_from_world, np.linalg.inv(moved.world_from_camera))


def test_polled_map_each_tick_relays_ticks_without_a_message_too():
    # A tick without a message (None) is relayed like any other, not taken for an item's end.
    def item(name, tick):
        for k in range(5):
            time.sleep(0.002)
            tick((k + 1) / 5)
        return name

    seen = []
    assert threads.polled_map(item, ["a", "b"], 2, lambda f, m: seen.append((f, m)), each_tick=True) == ["a", "b"]
    assert len(seen) == 10 and all(m is None for _, m in seen) and seen[-1][0] == 1.0, seen
