"""Progress and cancel of the shadow volumes in bounded steps (issue 13), sized lights included.

Every pass of a light's volume (faces, edges, volume triangles), of the
topology (inside a large mesh too) and of the near-plane test runs in steps
of ``volume.VOLUME_ITEMS_PER_STEP`` items with a progress call before each.
Here the steps are made tiny so that a small scene reports as often as a
10M-triangle one does; the results must be those of the default steps, a
cancel at any call must stop the render and leave the Renderer as good as
new, and on a 2.5M-triangle scene no stretch of the volume's work between
two calls may take more than 0.35 s of this thread's CPU time (load on
other cores does not count; 10M triangles, bench/bench_progress.py).
"""

import importlib
import time

import numpy as np
import pytest

import core
from core import primitives, raster
from core.shadows import silhouette as sil
from core.shadows import volume

render = importlib.import_module("core.render")

pytestmark = pytest.mark.filterwarnings("ignore::core.shadows.silhouette.ShadowVolumeWarning")


def scene(lights=None, segments=24, rings=12):
    sv, st = primitives.uv_sphere(0.5, segments, rings)
    bv, bt = primitives.box((0.7, 0.7, 0.7))
    gv, gt = primitives.plane(6, 4)
    meshes = [core.Mesh(sv, st, transform=primitives.translate_scale((-0.8, 0.0, 0.5)), name="sphere"),
              core.Mesh(bv, bt, transform=primitives.translate_scale((0.8, 0.3, 0.35)), name="box"),
              core.Mesh(gv, gt, name="ground")]
    lights = lights or [core.PointLight((2.0, -1.5, 3.0), intensity=8, name="lamp"),
                        core.DirectionalLight((-0.4, 0.3, -0.85), name="sun")]
    cam = core.Camera.look_at((3.0, -3.5, 2.5), (0, 0, 0.3), fov_deg=45, width=48, height=36, near=0.1, far=50)
    return core.Scene(meshes, [core.Material()], lights, cam)


SIZED = [core.AreaLight((1.5, -1.0, 3.0), (-0.4, 0.3, -1.0), size=1.0, intensity=20, name="area"),
         core.DirectionalLight((-0.4, 0.3, -0.85), angle_deg=10, name="sun")]
STEP = 16


def _calls(s, monkeypatch, step=STEP, **options):
    monkeypatch.setattr(render, "PROGRESS_INTERVAL", 0.0)
    monkeypatch.setattr(volume, "VOLUME_ITEMS_PER_STEP", step)
    calls = []
    shadow = core.Renderer(s, shadow_options=options).shadow("shadow_volume",
                                                             progress=lambda f, m: calls.append((f, m)))
    return calls, shadow


@pytest.mark.parametrize("mode", ["auto", "z_pass", "z_fail"])
def test_tiny_steps_give_the_same_volume_and_count_per_step(monkeypatch, mode):
    s = scene()
    r = core.Renderer(s)
    g, surf = r.base_geometry, r.surface()
    topo = r.shadow_state().topology()
    n_faces = len(g.triangles)
    for light in s.lights:
        args = (g, light, surf.clip_from_world, surf.camera, mode, topo)
        whole = volume.light_volume(*args)
        monkeypatch.setattr(volume, "VOLUME_ITEMS_PER_STEP", STEP)
        seen = []
        steps = volume.light_volume(*args, progress=lambda f, m, seen=seen: seen.append(f))
        monkeypatch.undo()
        assert seen == sorted(seen) and 0.0 <= seen[0] and seen[-1] <= 1.0
        # At least one call per step of faces in each of the three face passes.
        assert len(seen) >= 3 * n_faces // STEP, (len(seen), n_faces)
        for name in ("edges", "edge_mesh", "orientation", "casters", "z_fail", "winding_at_infinity"):
            np.testing.assert_array_equal(getattr(steps, name), getattr(whole, name), err_msg=name)
        counter = volume.VolumeCounter(g, surf, volume._options({"volume_mode": mode}), topo)
        np.testing.assert_array_equal(counter.count(steps, light), counter.count(whole, light))
        assert len(steps.clip) >= len(whole.clip) - 0 and sorted(steps.kind.tolist()) == sorted(whole.kind.tolist())


@pytest.mark.parametrize("shuffle", [False, True])
def test_edge_multiplicity_in_steps_is_the_one_pass_sum(shuffle):
    v, t = primitives.uv_sphere(1.0, 32, 16)
    if shuffle:                   # a mesh stored in random order takes the one-bincount way for its steps
        t = t[np.random.default_rng(3).permutation(len(t))]
    adj = sil.edge_adjacency(sil.weld(v, t))
    side = sil.light_side(v, sil.weld(v, t), core.PointLight((2.0, 1.0, 3.0)))
    orient = sil.caster_orientation(side, "front")
    seen = []
    steps = volume._Steps(lambda f, m: seen.append(f))
    old = volume.VOLUME_ITEMS_PER_STEP
    volume.VOLUME_ITEMS_PER_STEP = 64
    try:
        got = volume._edge_multiplicity(adj, orient, steps, 0.0, 1.0)
    finally:
        volume.VOLUME_ITEMS_PER_STEP = old
    np.testing.assert_array_equal(got, sil.edge_multiplicity(adj, orient))
    assert len(seen) >= len(t) // 64 and np.abs(got).sum() > 0


def test_one_large_mesh_reports_inside_its_topology_step_and_the_near_plane_test(monkeypatch):
    v, t = primitives.uv_sphere(1.0, 64, 32)
    s = core.Scene([core.Mesh(v, t, name="ball")], [core.Material()], [core.PointLight((2, 2, 3))],
                   core.Camera.look_at((0, -4, 1), (0, 0, 0), width=32, height=24))
    g = core.Renderer(s).base_geometry
    seen = []
    topo = volume.topology(g, lambda f, m: seen.append(f))
    assert len(seen) >= 8 and seen == sorted(seen)           # one mesh: weld, keys, sort, adjacency, joins
    np.testing.assert_array_equal(topo.adjacency.edges, sil.edge_adjacency(sil.weld(g.positions, g.triangles)).edges)
    cam = s.camera
    whole = volume.surface_cuts_near(g, cam.clip_from_world)
    monkeypatch.setattr(volume, "VOLUME_ITEMS_PER_STEP", 100)
    near = []
    np.testing.assert_array_equal(volume.surface_cuts_near(g, cam.clip_from_world, lambda f, m: near.append(f)),
                                  whole)
    assert len(near) >= len(g.triangles) // 100


def test_a_sized_light_reports_per_point_and_per_step(monkeypatch):
    calls, shadow = _calls(scene(SIZED), monkeypatch, volume_light_samples=4)
    fractions = [f for f, _ in calls]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0
    hard_calls, _ = _calls(scene(SIZED), monkeypatch, volume_light_samples=1)
    assert len(calls) > 3 * len(hard_calls) // 2     # four volumes per light report more than one does
    assert sum(m == "Shadow volumes: area" for _, m in calls) >= 4      # before each of the four points


@pytest.mark.parametrize("lights", [None, SIZED], ids=["hard", "sized"])
def test_a_cancel_at_any_call_stops_at_once_and_leaves_the_renderer_as_good_as_new(monkeypatch, lights):
    s = scene(lights, segments=12, rings=6)
    options = {"volume_light_samples": 3}
    reference = core.Renderer(s, shadow_options=options).shadow("shadow_volume")
    monkeypatch.setattr(render, "PROGRESS_INTERVAL", 0.0)
    monkeypatch.setattr(volume, "VOLUME_ITEMS_PER_STEP", 32)
    monkeypatch.setattr(raster, "TRIANGLES_PER_CHUNK", 64)
    n_calls = [0]
    core.Renderer(s, shadow_options=options).shadow("shadow_volume",
                                                    progress=lambda f, m: n_calls.__setitem__(0, n_calls[0] + 1))
    assert n_calls[0] > 40
    for n in range(1, n_calls[0] + 1, max(1, n_calls[0] // 40)):
        count = [0]

        def cancel_at_n(fraction, message, count=count, n=n):
            count[0] += 1
            if count[0] == n:
                raise core.Cancelled(f"call {n}")
            assert count[0] < n, "a call after the cancel"

        r = core.Renderer(s, shadow_options=options)
        with pytest.raises(core.Cancelled, match=f"call {n}$"):
            r.shadow("shadow_volume", progress=cancel_at_n)
        assert count[0] == n
        np.testing.assert_array_equal(r.shadow("shadow_volume"), reference, err_msg=f"cancelled at call {n}")


def test_no_step_of_a_large_volume_takes_long():
    """2.5M triangles: every gap between the volume's progress calls below 0.35 s of CPU time."""
    import sys
    sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[1] / "bench"))
    from bench_progress import scene as bench_scene
    s = bench_scene(2_500_000, 320, 180)
    r = core.Renderer(s)
    g, surf = r.base_geometry, r.surface()
    marks = [time.thread_time()]

    def progress(fraction, message):
        marks.append(time.thread_time())

    topo = volume.topology(g, progress)
    counter = volume.VolumeCounter(g, surf, volume._options({}), topo, progress=progress)
    for light in s.lights:
        vol = counter.volume(light, progress)
        counter.count(vol, light, progress)
    marks.append(time.thread_time())
    gaps = np.diff(marks)
    assert len(gaps) > 100 and gaps.max() < 0.35, (len(gaps), gaps.max())
