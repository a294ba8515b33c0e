"""core.budget: memory estimates made before the work, within 25% of the measured
peak, and one-line refusals when they exceed a cap."""

import gc
import tracemalloc

import numpy as np
import pytest

import core
from core import budget, primitives


def spheres(triangles, width, height, n_spheres=4):
    """UV spheres on a ground plane (bench/bench_memory.py's scene, smaller)."""
    per = max(triangles // n_spheres, 200)
    seg = int(np.sqrt(per))
    v, t = primitives.uv_sphere(0.45, seg, max(per // (2 * seg), 3))
    meshes = [core.Mesh(v, t, transform=primitives.translate_scale(((i % 2) * 1.1 - 0.55, (i // 2) * 1.1 - 0.55,
                                                                    0.5)),
                        material_ids=i % 2, name=f"s{i}") for i in range(n_spheres)]
    gv, gt = primitives.plane(6, 10)
    meshes.append(core.Mesh(gv, gt, material_ids=0, name="ground"))
    mats = [core.Material("a", diffuse=(0.7, 0.2, 0.2)), core.Material("b", diffuse=(0.2, 0.2, 0.7), shininess=80)]
    lights = [core.PointLight((3, -3, 5), intensity=30),
              core.SpotLight((-3, -2, 4), (0.5, 0.3, -0.8), intensity=20, exponent=4, cutoff_deg=50)]
    cam = core.Camera.look_at((3, -4, 3), (0, 0, 0.3), fov_deg=40, width=width, height=height, near=0.1, far=100)
    return core.Scene(meshes, mats, lights, cam)


def traced_peak(run):
    """Peak bytes NumPy and Python allocate while ``run()`` runs."""
    gc.collect()
    tracemalloc.start()
    try:
        run()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


SMALL_MAPS = {"shadow_map_resolution": 512}


@pytest.mark.parametrize("technique, supersampling, size, triangles, options", [
    ("none", 1, (640, 360), 60_000, None),
    ("raytraced", 1, (640, 360), 60_000, None),
    ("none", 2, (320, 180), 60_000, None),
    ("shadow_map", 1, (640, 360), 60_000, SMALL_MAPS),
    ("shadow_map", 1, (320, 180), 20_000, {"shadow_map_resolution": 8192}),     # the map's masks dominate
    ("psm", 1, (480, 270), 60_000, SMALL_MAPS),
    ("shadow_volume", 1, (480, 270), 60_000, None),
])
def test_render_estimate_within_25_percent(technique, supersampling, size, triangles, options):
    scene = spheres(triangles, *size)
    estimate = budget.render_bytes(scene, technique, supersampling, options)
    estimate -= budget.render_parts(scene, technique, supersampling, options)["kept"]["embree"]   # not NumPy's
    measured = traced_peak(lambda: core.render(scene, shadows=technique, supersampling=supersampling,
                                               shadow_options=options))
    assert 0.75 <= estimate / measured <= 1.25, (technique, supersampling, estimate, measured)


def reflecting(scene):
    """``scene`` with its second material reflecting a cube map (core.reflections)."""
    mats = list(scene.materials)
    mats[1] = core.Material("b", diffuse=(0.2, 0.2, 0.7), specular=(0.6, 0.6, 0.6), shininess=80,
                            reflection="cube_map")
    return core.Scene(scene.meshes, mats, scene.lights, scene.camera)


def test_cube_map_reflection_within_25_percent():
    scene = reflecting(spheres(30_000, 320, 180))
    options = {"cube_map_resolution": 512}               # the faces' renders are the largest stage
    parts = budget.render_parts(scene, reflection_options=options)
    assert parts["stages"]["reflections"] == max(parts["stages"].values())
    estimate = budget.render_bytes(scene, reflection_options=options)
    measured = traced_peak(lambda: core.render(scene, reflection_options=options))
    assert 0.75 <= estimate / measured <= 1.25, (estimate, measured)
    assert budget.render_parts(spheres(30_000, 320, 180))["stages"]["reflections"] == 0


def parts_visible(scene):
    return budget.Sizes(scene).visible


def nbytes(*arrays):
    return sum(a.nbytes for a in arrays if a is not None)


@pytest.mark.parametrize("technique", ["raytraced", "shadow_map", "shadow_volume"])
def test_kept_parts_are_the_arrays_a_render_keeps(technique):
    """Each part the estimate keeps against the arrays a real render holds at its end: dropping a
    part (or miscounting its bytes per item) fails here."""
    scene = spheres(30_000, 480, 270)
    r = core.Renderer(scene, threads=1)
    r.render(shadows=technique)
    parts = budget.render_parts(scene, technique)["kept"]
    g, surf, state = r.base_geometry, r.surface(), r.shadow_state()
    geometry = nbytes(g.positions, g.triangles, g.face_normal, g.corner_normal, g.material_id, g.mesh_id, g.valid)
    assert parts["geometry"] == pytest.approx(geometry, rel=0.05)
    surface = nbytes(surf.index, surf.tri, surf.bary, surf.position, surf.distance, surf.view_dir, surf.back,
                     surf.normal_geo, surf.zbuffer, surf.tri_buffer)
    assert parts["surface"] == pytest.approx(surface, rel=0.1)                      # the coverage is estimated
    assert parts["shadow term"] == pytest.approx(nbytes(r.shadow(technique), state.reach()), rel=0.1)
    topology = state.builds.topology
    if technique != "shadow_volume":               # the maps let theirs go after the closed orientation
        assert topology is None and parts["topology"] == 0
    else:
        # Every array of the Topology and of its EdgeAdjacency (NamedTuples).
        held = sum(a.nbytes for a in (*topology, *topology.adjacency) if isinstance(a, np.ndarray))
        assert parts["topology"] == pytest.approx(held, rel=0.05)
    smooth = state.smooth()
    # The smooth surface is counted for every covered sample and visible triangle (an upper bound:
    # which samples lie on curved triangles is known after the camera pass), at 12 and 192 bytes.
    held = sum(a.nbytes for a in vars(smooth).values() if isinstance(a, np.ndarray))
    curved = smooth._table.shape[1]
    assert held == 12 * len(smooth) + 192 * curved
    assert parts["smooth surface"] >= held
    assert parts["smooth surface"] == pytest.approx(12 * surf.count + 192 * parts_visible(scene), rel=0.1)
    assert (parts["embree"] > 0) == (technique == "raytraced")


def test_a_lights_moved_samples_are_counted():
    """The terminator's per-light copies (index, position, normal, distance, and the moved
    samples' places and offsets) against budget.TERMINATOR_LIGHT per reached sample."""
    from core.shadows.reach import reached_samples
    scene = spheres(30_000, 480, 270)
    r = core.Renderer(scene, threads=1)
    surf, state = r.surface(), r.shadow_state()
    reached = state.reach()
    for i, light in enumerate(scene.lights):
        samples = reached_samples(surf, reached[i], state.smooth(), light, 0.1)
        at, rows = samples.moved_rows()
        held = nbytes(np.asarray(samples.index) if not isinstance(samples.index, slice) else None,
                      samples.position, samples.normal, samples.distance, at, rows)
        assert samples._offset is None          # the full (3, k) offset is made only when read
        assert held == pytest.approx(budget.TERMINATOR_LIGHT * np.count_nonzero(reached[i]), rel=0.02)
    plain = budget.render_parts(scene, "raytraced", shadow_options={"terminator_offset": 0})
    moved = budget.render_parts(scene, "raytraced")
    k = moved["sizes"].K
    assert moved["stages"]["shadow pass"] - plain["stages"]["shadow pass"] == budget.TERMINATOR_LIGHT * k
    assert plain["kept"]["smooth surface"] == 0


def test_the_threads_z_buffer_parts_are_counted():
    """The camera pass's parts (a z-buffer and triangle buffer each, drawn side by side): the
    traced peak of core.visibility's z-buffer with two threads against one, and the estimate's
    camera pass where they are its largest part (few triangles, seen small, at 1080p)."""
    from core import raster, visibility
    scene = spheres(16_000, 1920, 1080, n_spheres=2)
    g = core.Renderer(scene).base_geometry
    clip = raster.clip_coordinates(scene.camera.clip_from_world, g.positions)
    valid = np.flatnonzero(g.valid)
    peak = {}
    for n in (1, 2):
        gc.collect()
        tracemalloc.start()
        try:
            visibility._zbuffer(clip, 1920, 1080, valid, g.triangles[valid], None, n)
            peak[n] = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
    z = budget.render_parts(scene, threads=2)["sizes"]
    assert budget.zbuffer_parts(budget.render_parts(scene, threads=1)["sizes"]) == 0
    assert budget.zbuffer_parts(z) == 16 * z.N + 8 * z.N
    assert 0.75 <= budget.zbuffer_parts(z) / (peak[2] - peak[1]) <= 1.25, (peak, budget.zbuffer_parts(z))
    far = core.Camera.look_at((12, -16, 12), (0, 0, 0.3), fov_deg=40, width=1920, height=1080, near=0.1, far=100)
    small = core.Scene(scene.meshes[:2], scene.materials, scene.lights, far)   # the spheres, about 2% of the image
    r = core.Renderer(small, threads=2)
    assert r.base_geometry is not None                  # built before the traced camera pass
    gc.collect()
    tracemalloc.start()
    try:
        r.surface()
        current, top = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    parts = budget.render_parts(small, threads=2)
    estimate = parts["kept"]["surface"] + parts["stages"]["camera pass"]
    assert 0.75 <= estimate / top <= 1.25, (estimate, top, current)
    huge = budget.Sizes(spheres(16_000, 7680, 4320, n_spheres=2), 2, 1.0, 8)
    assert budget.zbuffer_parts(huge) == 0                          # 530 MB a buffer: one part


def test_grid_estimate_within_25_percent():
    scene = spheres(30_000, 480, 270)
    estimate = budget.grid_bytes(scene)
    measured = traced_peak(lambda: core.compare(scene))
    assert 0.75 <= estimate / measured <= 1.25, (estimate, measured)


def test_demo_grid_and_its_png_within_25_percent(tmp_path):
    from core.demo import demo_scene
    scene = demo_scene(384, 288)                             # python -m core demo's default cells

    def demo():
        c = core.compare(scene)
        core.image.write_image(str(tmp_path / "demo_grid.png"), c.image)
    estimate = budget.grid_bytes(scene, output=".png")
    measured = traced_peak(demo)
    assert 0.75 <= estimate / measured <= 1.25, (estimate, measured)


def test_sheet_estimate_within_25_percent(tmp_path):
    try:
        from core.explain import sheet
    except ImportError:
        from core.shadows import sheet
    scene = spheres(10_000, 400, 240)
    techniques = ["shadow_map", "shadow_volume"]      # ray tracing's BVH is not NumPy's to trace
    estimate = budget.sheet_bytes(scene, techniques, shadow_options=SMALL_MAPS)
    measured = traced_peak(lambda: sheet.write_sheet(scene, str(tmp_path / "sheet.png"), techniques=techniques,
                                                     options=SMALL_MAPS))
    assert 0.75 <= estimate / measured <= 1.25, (estimate, measured)


def test_estimates_grow_with_what_they_count():
    scene = spheres(20_000, 320, 180)
    big = spheres(20_000, 640, 360)
    assert budget.render_bytes(big) > 3 * budget.render_bytes(scene, coverage=budget.coverage(scene)) / 2
    assert budget.render_bytes(scene, supersampling=2) > budget.render_bytes(scene)
    assert (budget.render_bytes(scene, "shadow_map", shadow_options={"shadow_map_resolution": 8192})
            > budget.render_bytes(scene, "shadow_map", shadow_options={"shadow_map_resolution": 512}) + (60 << 20))
    assert budget.grid_bytes(scene, output=".png") > budget.grid_bytes(scene)


def test_coverage_is_the_camera_pass_fraction():
    scene = spheres(40_000, 320, 180)      # dense spheres (vertex splats) and a coarse ground (rasterized)
    surface = core.Renderer(scene).surface()
    assert budget.coverage(scene) == pytest.approx(surface.count / (320 * 180), abs=0.03)
    empty = core.Scene([], [core.Material("m")], [], scene.camera)
    assert budget.coverage(empty) == 0.0
    assert budget.render_bytes(scene, coverage=1.0) > budget.render_bytes(scene, coverage=0.0)


def test_check_refuses_in_one_line_below_the_cap_and_accepts_above():
    scene = spheres(5_000, 7680, 4320)
    estimate = budget.render_bytes(scene, supersampling=2, coverage=1.0)
    with pytest.raises(budget.MemoryBudgetError) as err:
        budget.check(estimate, "render at 7680x4320 with supersampling 2", limit=estimate // 2)
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith(f"render at 7680x4320 with supersampling 2: needs about "
                              f"{budget.format_bytes(estimate)}; the limit is {budget.format_bytes(estimate // 2)}; ")
    assert "lower the resolution or supersampling" in message
    assert isinstance(err.value, core.SceneError)            # the CLI's exit 2 and one line
    assert budget.check(estimate, "render", limit=2 * estimate) == estimate
    assert budget.check(estimate, "render", limit="1T") == estimate


def test_check_render_names_the_size_and_the_fix():
    scene = spheres(5_000, 1920, 1080)
    with pytest.raises(budget.MemoryBudgetError, match=r"^render at 1920x1080 with supersampling 2: needs about "
                       r"[0-9.]+ [MG]iB; the limit is 1\.0 MiB; lower the resolution or supersampling or the "
                       r"shadow map resolution$"):
        budget.check_render(scene, "shadow_map", 2, limit=1 << 20)
    with pytest.raises(budget.MemoryBudgetError, match=r"^3x3 grid of cells at 1920x1080: needs about .*; "
                       r"the limit is 1\.0 MiB; .*compare fewer variants$"):
        budget.check_grid(scene, limit="1M")
    with pytest.raises(budget.MemoryBudgetError, match=r"^shadow sheet of 4 techniques at 1920x1080: .*"
                       r"the limit is 1\.0 MiB"):
        budget.check_sheet(scene, limit="1MiB")
    assert budget.check_render(scene, limit="64G") > 0


def test_environment_cap(monkeypatch):
    scene = spheres(5_000, 640, 360)
    monkeypatch.setenv(budget.ENVIRONMENT, "2M")
    with pytest.raises(budget.MemoryBudgetError, match=r"the limit is 2\.0 MiB \(CHIARO_MEMORY_LIMIT=2M\)"):
        budget.check_render(scene)
    assert budget.check_render(scene, limit="8G") > 0          # an argument beats the environment
    monkeypatch.setenv(budget.ENVIRONMENT, "64G")
    assert budget.check_render(scene) > 0
    monkeypatch.setenv(budget.ENVIRONMENT, "lots")
    with pytest.raises(budget.MemoryBudgetError, match=r"^CHIARO_MEMORY_LIMIT: expected a positive size such as 2G"):
        budget.check_render(scene)


@pytest.mark.parametrize("text, expected", [
    ("2G", 2 << 30), ("512M", 512 << 20), ("1.5GiB", 3 << 29), ("3000000000", 3_000_000_000), ("64k", 65536),
    ("2 gb", 2 << 30), ("1T", 1 << 40),
])
def test_parse_size(text, expected):
    assert budget.parse_size(text) == expected


@pytest.mark.parametrize("text", ["", "G", "-1G", "0", "nan", "2X", "inf"])
def test_parse_size_refuses(text):
    with pytest.raises(budget.MemoryBudgetError, match="expected a positive size"):
        budget.parse_size(text)


@pytest.mark.parametrize("limit", [0, -5, float("nan"), True, [1]])
def test_check_refuses_a_bad_cap(limit):
    with pytest.raises(budget.MemoryBudgetError, match="memory limit: expected a positive number"):
        budget.check(1, "render", limit=limit)


def test_available_memory_is_known_here_and_plausible():
    avail, total = budget.available_bytes(), budget.total_bytes()
    if avail is None:
        pytest.skip("this platform reports no available memory")
    assert 0 < avail <= total


def test_bad_arguments_are_refused():
    scene = spheres(2_000, 64, 48)
    with pytest.raises(ValueError, match="shadows: must be one of"):
        budget.render_bytes(scene, "soft")
    with pytest.raises(ValueError, match="supersampling: must be 1, 2, 3 or 4"):
        budget.render_bytes(scene, supersampling=5)
    with pytest.raises(ValueError, match="supersampling: must be 1, 2, 3 or 4"):
        budget.render_bytes(scene, supersampling="2")
    for bad in (1.5, -0.1, "half", True, float("nan")):
        with pytest.raises(ValueError, match="coverage: must be a fraction"):
            budget.render_bytes(scene, coverage=bad)
    with pytest.raises(core.SceneError, match="expected a core.Scene, got Mesh"):
        budget.render_bytes(scene.meshes[0])
    with pytest.raises(ValueError, match="output: the format follows the extension"):
        budget.grid_bytes(scene, output="grid.jpg")


def test_the_allocator_is_limited_to_one_arena_on_glibc():
    """core.memory: on Linux with glibc (and no MALLOC_ARENA_MAX of the user's) importing core
    limited malloc to one arena; the call is idempotent."""
    import os
    import platform
    import sys

    from core import memory
    glibc = sys.platform.startswith("linux") and platform.libc_ver()[0] == "glibc"
    assert (memory._LIBC is not None) == glibc
    assert memory.limit_arenas() == (glibc and "MALLOC_ARENA_MAX" not in os.environ)
    assert memory.limit_arenas() == memory.limit_arenas()
