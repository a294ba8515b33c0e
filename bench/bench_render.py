"""Render speed: prints figures and records them in docs/benchmarks.md (not a timed test).

Targets (issue: core renderer): a 200k-triangle scene at 960x540 with
Blinn-Phong, Phong shading and 2 lights in <= 0.25 s (median of 5); the 3x3
lighting x shading grid at 512x512 per cell in <= 0.6 s; triangles and
pixels per second; scaling from 50k to 1M triangles and 0.25 to 2 megapixels.
Peak memory (ru_maxrss) is printed for 1920x1080 with 1M triangles.

    .venv/bin/python bench/bench_render.py [--no-record]
    .venv/bin/python bench/bench_render.py --stages [--threads N] [--tree DIR]   # CPU per stage of a kept frame

``--stages`` prints, for the 200k-triangle scene at 960x540 (records
nothing): CPU seconds (process time, so a loaded machine distorts them
less than wall time) of the camera pass by the z-buffer and by Embree rays,
of the terminator's smooth surface with the reach test and the reached
samples of both lights, and of whole frames over a kept SceneCache
(ray-traced shadows, the Mitsuba bench's kind of frame), medians of 7;
then bench_mitsuba.py's own frame (its scene, Chiaro's side alone), whole
and per stage (``Renderer.timings.cpu_seconds``: every thread's CPU).
``--tree DIR`` times the ``core`` of another checkout instead (an older one
has no Embree camera pass: that row says so).
"""

import argparse
import os
import platform
import resource
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
if "--tree" in sys.argv[:-1]:     # --stages of another checkout's core (read before core is imported)
    sys.path.insert(0, os.path.abspath(sys.argv[sys.argv.index("--tree") + 1]))

import numpy as np  # noqa: E402
from report import median_timed, record  # noqa: E402

import core  # noqa: E402
from core import primitives  # noqa: E402


def scene(triangles, width, height):
    """Spheres on a ground plane, about ``triangles`` triangles in total."""
    n_spheres = 16
    per = max(triangles // n_spheres, 200)
    seg = int(np.sqrt(per))
    rings = max(per // (2 * seg), 3)
    v, t = primitives.uv_sphere(0.45, seg, rings)
    meshes = []
    rng = np.random.default_rng(0)
    for i in range(n_spheres):
        x, y = (i % 4) * 1.1 - 1.65, (i // 4) * 1.1 - 1.65
        meshes.append(core.Mesh(v, t, transform=primitives.translate_scale((x, y, 0.45 + 0.1 * rng.random())),
                                material_ids=i % 3, name=f"s{i}"))
    gv, gt = primitives.plane(10, 20)
    meshes.append(core.Mesh(gv, gt, material_ids=0, name="ground"))
    mats = [core.Material("a", diffuse=(0.7, 0.2, 0.2)), core.Material("b", diffuse=(0.2, 0.7, 0.2)),
            core.Material("c", diffuse=(0.2, 0.2, 0.7), shininess=80)]
    lights = [core.PointLight((3, -3, 5), intensity=30), core.SpotLight((-3, -2, 4), (0.5, 0.3, -0.8), intensity=20,
                                                                        exponent=4, cutoff_deg=50)]
    cam = core.Camera.look_at((4, -5, 3.5), (0, 0, 0.3), fov_deg=40, width=width, height=height, near=0.1, far=100)
    return core.Scene(meshes, mats, lights, cam, ambient=(0.05, 0.05, 0.05))


def median_time(fn, repeat=5):
    """Median wall seconds of ``repeat`` calls of ``fn()``, after one warm-up (which builds caches
    such as the Embree scene or the edge adjacency)."""
    return median_timed(fn, repeat)[0]


def cpu_median(fn, repeat=7):
    """Median process CPU seconds of ``fn()`` over ``repeat`` runs, after one warm-up."""
    return median_timed(fn, repeat)[1]


def stages(threads):
    """CPU per stage of a kept frame (see the module docstring)."""
    from core import visibility
    from core.render import Renderer, SceneCache
    from core.shadows import reach, reached_samples, terminator

    s = scene(200_000, 960, 540)
    cache = SceneCache()
    Renderer(s, cache=cache, threads=threads).render(shadows="raytraced")       # builds geometry and Embree
    geometry = cache.base_geometry(s)
    rays = cache.shadow_builds(geometry).embree
    print(f"{s.triangle_count} triangles, 960x540, {threads} thread(s), CPU seconds (median of 7):")
    for label, r in (("z-buffer", None), ("Embree rays", rays)):
        kw = {} if r is None else {"rays": r}
        try:
            t = cpu_median(lambda kw=kw: visibility.camera_pass(geometry, s.camera, n_threads=threads, **kw))
        except TypeError:                       # a tree before the camera pass had rays
            print(f"  camera pass, {label}: not in this tree")
            continue
        print(f"  camera pass, {label}: {t:.3f} s")
    surface = visibility.camera_pass(geometry, s.camera, n_threads=threads)
    assert surface.normal_geo is not None        # made once here, not in the timed calls

    def smooth_and_reach():
        geometry.__dict__.pop("_flags", None)           # the curved-triangle test as for a new geometry
        smooth = terminator.smooth_surface(geometry, surface)
        reached = reach(s, surface, smooth)
        for i, light in enumerate(s.lights):
            reached_samples(surface, reached[i], smooth, light, terminator.DEFAULT_TERMINATOR_OFFSET)

    print(f"  terminator surface, reach and reached samples of {len(s.lights)} lights: "
          f"{cpu_median(smooth_and_reach):.3f} s")
    for shadows in ("raytraced", "shadow_map"):
        t = cpu_median(lambda shadows=shadows: Renderer(s, cache=cache, threads=threads).render(shadows=shadows))
        print(f"  frame over a kept SceneCache (Phong), shadows={shadows}: {t:.3f} s")
    mitsuba_frame(threads)


def mitsuba_frame(threads, repeat=7):
    """CPU seconds of bench_mitsuba.py's built-scene frame, whole and per stage (Renderer.timings)."""
    from bench_mitsuba import bench_scene

    from core.render import Renderer, SceneCache

    m, cache = bench_scene(), SceneCache()
    runs = []

    def frame():
        r = Renderer(m, cache=cache, threads=threads)
        start = time.process_time()
        r.render(lighting="phong", shading="phong", shadows="raytraced")
        runs.append((time.process_time() - start, dict(getattr(r.timings, "cpu_seconds", {}))))

    frame()
    runs.clear()
    for _ in range(repeat):
        frame()
    whole = statistics.median(t for t, _ in runs)
    names = list(runs[0][1])
    split = ", ".join(f"{k} {statistics.median(st.get(k, 0.0) for _, st in runs):.3f}" for k in names)
    print(f"  bench_mitsuba's frame (one point light, diffuse, ray-traced, a kept SceneCache): {whole:.3f} s"
          + (f"; per stage: {split}" if split else " (this tree times no CPU per stage)"))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-record", action="store_true", help="only print; leave docs/benchmarks.md as it is")
    parser.add_argument("--stages", action="store_true", help="only CPU per stage of a kept frame (records nothing)")
    parser.add_argument("--threads", type=int, default=1, help="threads of --stages (default 1)")
    parser.add_argument("--tree", default=None, help="--stages of the core of this checkout (default: this one)")
    args = parser.parse_args(argv)
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"numpy {np.__version__}")
    if args.stages:
        stages(args.threads)
        return
    rows = []
    s = scene(200_000, 960, 540)
    t = median_time(lambda: core.render(s, lighting="blinn_phong", shading="phong"))
    print(f"render 960x540, {s.triangle_count} triangles, Blinn-Phong, Phong shading, 2 lights: "
          f"{t:.3f} s (target 0.25 s); {s.triangle_count / t / 1e6:.2f} M triangles/s, "
          f"{960 * 540 / t / 1e6:.2f} M pixels/s")
    rows.append((f"render 960x540, {s.triangle_count / 1000:.0f}k triangles, Blinn-Phong, Phong shading, 2 lights",
                 f"{t:.3f} s ({s.triangle_count / t / 1e6:.2f} M triangles/s, {960 * 540 / t / 1e6:.2f} M pixels/s)",
                 "0.25 s"))
    g = scene(200_000, 512, 512)
    t = median_time(lambda: core.compare(g))
    print(f"3x3 grid, 512x512 per cell, {g.triangle_count} triangles: {t:.3f} s (target 0.6 s)")
    rows.append(("3x3 lighting x shading grid, 512x512 per cell", f"{t:.3f} s", "0.6 s"))
    print("scaling with triangles at 960x540:")
    for n in (50_000, 100_000, 200_000, 500_000, 1_000_000):
        s = scene(n, 960, 540)
        t = median_time(lambda s=s: core.render(s, lighting="blinn_phong", shading="phong"), repeat=3)
        print(f"  {s.triangle_count:>8} triangles: {t:.3f} s")
        rows.append((f"render at 960x540, {s.triangle_count / 1000:.0f}k triangles (median of 3)", f"{t:.3f} s", None))
    print("scaling with pixels at 200k triangles:")
    for w, h in ((667, 375), (960, 540), (1333, 750), (1920, 1080)):
        s = scene(200_000, w, h)
        t = median_time(lambda s=s: core.render(s, lighting="blinn_phong", shading="phong"), repeat=3)
        print(f"  {w * h / 1e6:.2f} MP ({w}x{h}): {t:.3f} s")
        rows.append((f"render at {s.triangle_count / 1000:.0f}k triangles, {w * h / 1e6:.2f} MP ({w}x{h}; median of 3)",
                     f"{t:.3f} s", None))
    s = scene(1_000_000, 1920, 1080)
    core.render(s, lighting="blinn_phong", shading="phong")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 / 1024
    print(f"peak memory (max RSS of this process, after 1920x1080 with 1M triangles): {peak:.2f} GiB (target 1.5 GiB)")
    rows.append(("peak memory (max RSS of the process), 1920x1080 with 1M triangles", f"{peak:.2f} GiB", "1.5 GiB"))
    if not args.no_record:
        record("render", rows, note="Medians of 5 unless a row says otherwise; the first call of each is a warm-up.",
               script="bench_render.py")


if __name__ == "__main__":
    main()
