"""Progress in bounded steps, and a cancel that leaves the Renderer as good as new.

Every long pass reports per mesh or per chunk (of triangles, samples, rays
or Embree scene parts); these tests make the chunks tiny (monkeypatched
constants) so that a small scene reports as often as a 10M-triangle one
does, and then check: fractions monotone in [0, 1]; more chunks, more
calls; a ``core.Cancelled`` raised at any call stops the render, and the
next render of the same Renderer gives the uninterrupted image.
"""

import importlib
import time

import numpy as np
import pytest

import core
from core import primitives, raster, shading, visibility
from core.shadows import raytrace

render = importlib.import_module("core.render")     # the module (core.render is the function)

TECHNIQUES = ("none", "raytraced", "shadow_map", "psm", "shadow_volume")
OPTIONS = {"shadow_map_resolution": 64, "psm_resolution": 64}


def small_scene():
    """Three closed meshes on a ground plane, a point light and a sun, 40 x 30 pixels."""
    sv, st = primitives.uv_sphere(0.5, 10, 6)
    bv, bt = primitives.box((0.7, 0.7, 0.7))
    gv, gt = primitives.plane(6, 4)
    meshes = [core.Mesh(sv, st, transform=primitives.translate_scale((-0.8, 0.0, 0.5)), name="sphere"),
              core.Mesh(bv, bt, transform=primitives.translate_scale((0.8, 0.3, 0.35)), name="box"),
              core.Mesh(sv, st, transform=primitives.translate_scale((0.1, 1.0, 0.4), (0.6, 0.6, 0.6)),
                        name="small sphere"),
              core.Mesh(gv, gt, name="ground")]
    lights = [core.PointLight((2.0, -1.5, 3.0), intensity=8, name="lamp"),
              core.DirectionalLight((-0.4, 0.3, -0.85), name="sun")]
    cam = core.Camera.look_at((3.0, -3.5, 2.5), (0, 0, 0.3), fov_deg=45, width=40, height=30, near=0.1, far=50)
    return core.Scene(meshes, [core.Material()], lights, cam, ambient=(0.05, 0.05, 0.05))


SCENE = small_scene()


@pytest.fixture
def tiny_chunks(monkeypatch):
    """Chunks a few items long everywhere, and every progress call passed on."""
    monkeypatch.setattr(render, "PROGRESS_INTERVAL", 0.0)
    monkeypatch.setattr(raster, "TRIANGLES_PER_CHUNK", 64)
    monkeypatch.setattr(visibility, "SAMPLES_PER_CHUNK", 256)
    monkeypatch.setattr(shading, "SAMPLES_PER_CHUNK", 256)
    monkeypatch.setattr(raytrace, "RAYS_PER_CHUNK", 200)
    monkeypatch.setattr(raytrace, "EMBREE_TRIANGLES_PER_SCENE", 100)
    monkeypatch.setattr(raytrace, "EMBREE_TRIANGLES_PER_GEOMETRY", 40)


def calls_of(technique, threads=1, **kw):
    """The progress calls of one render (one thread: a call per chunk; more report per beat as well)."""
    calls = []
    core.Renderer(SCENE, shadow_options=OPTIONS, progress=lambda f, m: calls.append((f, m)), threads=threads).render(
        shadows=technique, **kw)
    return calls


def images(result):
    return (result.color, result.alpha, result.depth, result.triangle, result.normal, result.shadow)


@pytest.mark.parametrize("technique", TECHNIQUES)
def test_fractions_are_monotone_within_0_and_1_and_end_at_1(tiny_chunks, technique):
    calls = calls_of(technique)
    fractions = [f for f, _ in calls]
    assert all(0.0 <= f <= 1.0 for f in fractions)
    assert fractions == sorted(fractions), [c for c, d in zip(calls, calls[1:]) if d[0] < c[0]][:3]
    assert fractions[-1] == 1.0
    assert len(calls) > 20


@pytest.mark.parametrize("technique", TECHNIQUES)
def test_smaller_chunks_report_more_often(monkeypatch, technique):
    monkeypatch.setattr(render, "PROGRESS_INTERVAL", 0.0)
    coarse = calls_of(technique)
    monkeypatch.setattr(raster, "TRIANGLES_PER_CHUNK", 64)
    monkeypatch.setattr(raytrace, "RAYS_PER_CHUNK", 200)
    fine = calls_of(technique)
    assert len(fine) > len(coarse) + 5
    # The camera pass's z-buffer alone reports once per chunk of its triangles.
    valid = int(core.Renderer(SCENE).base_geometry.valid.sum())
    assert sum(m == "visibility" for _, m in fine) >= valid // 64


def test_each_stage_reports_per_mesh_or_chunk(tiny_chunks):
    calls = calls_of("raytraced")
    messages = [m for _, m in calls]
    assert messages.count("geometry") == 4 * len(SCENE.meshes) + 1      # before each mesh's 4 steps, and at the end
    k = core.Renderer(SCENE).surface().count
    assert messages.count("shading") >= k // 256
    geometry = core.Renderer(SCENE).base_geometry
    parts = -(-int(geometry.valid.sum()) // 100)
    assert parts > 1
    # Per Embree scene part and its copy steps; built before the camera pass, which casts its rays into it
    # (visibility="auto" with ray-traced shadows), so under the Embree build's own message.
    assert messages.count("Embree scene") >= 2 * parts
    assert messages.count("ray-traced shadows") >= 2                      # per chunk of rays, both lights


@pytest.mark.parametrize("threads", (1, 2))
@pytest.mark.parametrize("technique", TECHNIQUES)
def test_a_cancel_at_any_call_leaves_the_renderer_as_good_as_new(tiny_chunks, technique, threads):
    reference = core.Renderer(SCENE, shadow_options=OPTIONS, threads=1).render(shadows=technique)
    n_calls = len(calls_of(technique, threads=threads))
    cancelled = 0
    for n in range(1, n_calls + 1):
        count = [0]

        def cancel_at_n(fraction, message, count=count, n=n):
            count[0] += 1
            if count[0] == n:
                raise core.Cancelled(f"call {n}")

        r = core.Renderer(SCENE, shadow_options=OPTIONS, progress=cancel_at_n, threads=threads)
        try:
            r.render(shadows=technique)
        except core.Cancelled as exc:
            assert str(exc) == f"call {n}"
            assert count[0] == n                       # no call after the one that cancelled
            cancelled += 1
        else:
            # Threads report per beat as well as per chunk: a render may make fewer calls than the count.
            assert threads > 1 and count[0] < n
        again = r.render(shadows=technique)            # the same Renderer, its caches as the cancel left them
        for a, b in zip(images(again), images(reference)):
            np.testing.assert_array_equal(a, b, err_msg=f"{technique}, cancelled at call {n} of {n_calls}")
    assert cancelled >= (n_calls if threads == 1 else n_calls // 2)


@pytest.mark.skipif(not raytrace.has_embree(), reason="embreex not installed")
def test_an_embree_scene_in_parts_blocks_the_same_rays_as_one_scene(monkeypatch):
    # A sun straight down as well: rays parallel to two axes of the parts' boxes.
    lights = SCENE.lights + [core.DirectionalLight((0.0, 0.0, -1.0), name="noon")]
    scene = core.Scene(SCENE.meshes, SCENE.materials, lights, SCENE.camera.with_resolution(160, 120))
    r = core.Renderer(scene)
    geometry, surface = r.base_geometry, r.surface()
    one = raytrace.EmbreeScene(geometry)
    assert len(one.parts) == 1
    monkeypatch.setattr(raytrace, "EMBREE_TRIANGLES_PER_SCENE", 37)
    monkeypatch.setattr(raytrace, "EMBREE_TRIANGLES_PER_GEOMETRY", 10)
    seen = []
    split = raytrace.EmbreeScene(geometry, lambda f, m: seen.append(f))
    n = int(geometry.valid.sum())
    assert len(split.parts) == -(-n // 37)
    assert [len(meshes) for _, meshes in split.parts] == [4] * (n // 37) + ([-(-(n % 37) // 10)] if n % 37 else [])
    assert len(seen) == sum(len(meshes) + 1 for _, meshes in split.parts) + 1 and seen == sorted(seen)
    reached = core.shadows.reach(scene, surface)
    magnitude = raytrace.triangle_magnitude(geometry, surface.tri)         # each sample's own triangle's size
    for i, light in enumerate(scene.lights):
        samples = core.shadows.reached_samples(surface, reached[i])        # as the renderer traces them
        args = (light, geometry, samples.position, samples.normal, magnitude[samples.index])
        s_one = raytrace.visibility(*args, one, facing=True)
        assert (s_one == 0).sum() > 20 and (s_one == 1).sum() > 20          # both kinds of sample
        np.testing.assert_array_equal(raytrace.visibility(*args, split, facing=True), s_one)


def test_repeated_calls_of_one_stage_are_throttled(monkeypatch):
    monkeypatch.setattr(render, "PROGRESS_INTERVAL", 60.0)
    seen = []
    p = render._Progress(lambda f, m: seen.append((f, m)))
    for i in range(100):
        p(i / 100, "visibility")
    p.sub(0.5, 1.0)(0.0, "shadows")              # a new message passes, also through a sub-range
    p.sub(0.5, 1.0)(0.5, "shadows")              # the same message again, soon: dropped
    p(1.0, "shadows")                            # the end always passes
    assert seen == [(0.0, "visibility"), (0.5, "shadows"), (1.0, "shadows")]


def test_the_topology_in_steps_of_meshes_is_the_one_pass_topology(monkeypatch):
    from core.shadows import silhouette as sil
    from core.shadows import volume
    inside_out = core.Mesh(*primitives.box((0.5, 0.5, 0.5)), name="inside out")
    inside_out = core.Mesh(inside_out.vertices, inside_out.triangles[:, [0, 2, 1]], name="inside out")
    scene = core.Scene(SCENE.meshes + [inside_out], SCENE.materials, SCENE.lights, SCENE.camera)
    geometry = core.Renderer(scene).base_geometry
    vertex_mesh = np.repeat(np.arange(len(scene.meshes)), [b - a for a, b in geometry.vertex_ranges])
    tri = sil.weld(geometry.positions, geometry.triangles, vertex_mesh)
    adj = sil.edge_adjacency(tri)
    reports = sil.analyze_groups(adj, vertex_mesh[adj.edges[:, 0]], len(scene.meshes))
    monkeypatch.setattr(volume, "TOPOLOGY_TRIANGLES_PER_STEP", 100)
    assert len(list(volume._mesh_steps(geometry))) >= 3
    seen = []
    topo = volume.topology(geometry, lambda f, m: seen.append(f))
    assert len(seen) >= 4 and seen == sorted(seen) and seen[-1] == 1.0
    np.testing.assert_array_equal(topo.triangles, tri)
    for name, a, b in zip(adj._fields, topo.adjacency, adj):
        np.testing.assert_array_equal(a, b, err_msg=name)
    np.testing.assert_array_equal(topo.edge_mesh, vertex_mesh[adj.edges[:, 0]])
    assert [r.closed for r in topo.reports] == [r.closed for r in reports] == [True, True, True, False, True]
    assert list(volume.closed_orientation(geometry, topo)) == [1, 1, 1, 0, -1]


def test_a_light_volume_built_in_steps_is_the_one_pass_volume(monkeypatch):
    from core.shadows import volume
    r = core.Renderer(SCENE)
    geometry, surface = r.base_geometry, r.surface()
    topo = r.shadow_state().topology()
    for light in SCENE.lights:
        args = (geometry, light, surface.clip_from_world, surface.camera, "auto", topo)
        monkeypatch.setattr(volume, "TOPOLOGY_TRIANGLES_PER_STEP", 1 << 30)
        whole = volume.light_volume(*args)
        monkeypatch.setattr(volume, "TOPOLOGY_TRIANGLES_PER_STEP", 50)
        seen = []
        steps = volume.light_volume(*args, progress=lambda f, m, seen=seen: seen.append(f))
        assert len(seen) > len(geometry.triangles) // 50 and seen == sorted(seen)
        for name, a, b in zip(whole._fields, steps, whole):
            np.testing.assert_array_equal(a, b, err_msg=f"{light.name}: {name}")


def bigger_scene():
    """About 60k triangles (spheres on a ground plane), 160 x 120: steps of the real chunk sizes."""
    sv, st = primitives.uv_sphere(0.5, 140, 70)
    gv, gt = primitives.plane(6, 4)
    meshes = [core.Mesh(sv, st, transform=primitives.translate_scale((x, 0.0, 0.5)), name=f"sphere {x}")
              for x in (-1.2, 0.0, 1.2)] + [core.Mesh(gv, gt, name="ground")]
    cam = core.Camera.look_at((3.0, -3.5, 2.5), (0, 0, 0.3), fov_deg=45, width=160, height=120, near=0.1, far=50)
    return core.Scene(meshes, [core.Material()], SCENE.lights, cam)


@pytest.mark.parametrize("threads", (1, 2))
@pytest.mark.parametrize("technique", ("raytraced", "shadow_map"))
def test_a_cancel_at_the_first_call_of_each_stage_returns_at_once(technique, threads):
    scene = bigger_scene()
    stages = []
    core.Renderer(scene, shadow_options=OPTIONS, threads=threads,
                  progress=lambda f, m: stages.append(m) if m not in stages else None).render(shadows=technique)
    assert {"geometry", "visibility", "shading"} <= set(stages) and len(stages) >= 6
    for stage in stages:
        raised = []

        def cancel_at_stage(fraction, message, stage=stage, raised=raised):
            if message == stage:
                raised.append((time.perf_counter(), time.thread_time()))
                raise core.Cancelled(stage)

        r = core.Renderer(scene, shadow_options=OPTIONS, threads=threads, progress=cancel_at_stage)
        try:
            r.render(shadows=technique)
        except core.Cancelled as exc:
            assert str(exc) == stage
        else:
            # With threads, some messages come from beats only (a step that took longer than a beat).
            assert threads > 1 and not raised and stage not in ("geometry", "visibility", "shading"), stage
            continue
        wall, cpu = time.perf_counter() - raised[0][0], time.thread_time() - raised[0][1]
        # One thread: nothing runs after the raise.  Two: the running chunks end first (one each).
        assert cpu < 0.05, (stage, cpu)
        assert wall < (0.5 if threads == 1 else 3.0), (stage, wall)       # (a loaded machine may stall us)
        if stage == "visibility":
            assert r._surface is None                     # the camera pass did not go on
