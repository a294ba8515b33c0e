"""Reflection speed: a reflection cube map and ray-traced mirrors (not a timed test).

Targets (issue 10, item 7), on the scene of bench_render.py (16 spheres on
a ground plane, 196k triangles, a point light and a spotlight, no shadows):

- a reflection cube map of 6 x 256^2 at most 0.4 s: one sphere's material
  is "cube_map"; the figure is the renderer's "reflections: cube map"
  stage (six face renders from its centre, the sphere hidden), measured on
  a new renderer each time (the cube map is cached per renderer).  Beside
  it, the same cube map with every face drawing every triangle (the
  unculled reference, ``core.reflections.cube_views(cull=False)``), timed
  in alternation with it, checked equal to the bit, and the median run's
  stages summed over the six faces (exclusive with --threads 1; with
  several threads the faces overlap and the rest comes out negative);
- ray-traced mirrors at most 0.15 s at 960x540 when a mirror fills the
  view: every mesh (the spheres and the ground) is a "mirror", seen from
  above so that every pixel is a mirror sample; the
  figure is a render's time less the same render with the ground's
  reflection "none", both on renderers that keep their camera pass (the
  mirror rays, their hits' shading and the environment lookups).  The
  Embree scene is built once per geometry and shared with the ray-traced
  shadows: printed apart, as bench_shadows.py does.

Wall-clock medians and the process's CPU time per run (time.process_time,
all threads: the renders use every core, so CPU time can exceed the wall
time) are printed, each with the target beside it (on a loaded machine the
CPU time is the steadier figure).

``--steps`` prints the mirrors' split instead (implies --no-record): the
CPU seconds of each step of the mirror stage, summed over the threads that
ran it (``time.thread_time`` around the functions core.reflections calls,
wrapped where it looks them up), per frame and per ray, the median of
--repeat frames; Embree's own INTERSECT query is timed by running the
frame's rays through embreex again, alone, on one thread.

    .venv/bin/python bench/bench_reflections.py [--repeat 5] [--no-record] [--threads N] [--only cube|mirrors]
    .venv/bin/python bench/bench_reflections.py --steps [--repeat 5] [--threads N]
    .venv/bin/python bench/bench_reflections.py --against OLD_TREE [--repeat 9] [--threads N]

``--against OLD_TREE`` times the mirror stage of another checkout's ``core``
(A, loaded beside this one's, B, as ``bench_revisions.py`` does) on the
same scene, alternating A and B, and prints the medians, the ratio B / A
and whether the two images are equal to the bit (implies --no-record).
"""

import argparse
import contextlib
import copy
import os
import statistics
import sys
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

import numpy as np  # noqa: E402
from bench_render import scene as render_scene  # noqa: E402
from report import median_timed, record, run_timed  # noqa: E402

import core  # noqa: E402
from core import envmap, reflections  # noqa: E402
from core import shading as shading_modes  # noqa: E402
from core.shadows import raytrace  # noqa: E402


def with_kind(scene, material, kind):
    out = copy.copy(scene)
    out.materials = list(scene.materials)
    m = copy.copy(out.materials[material])
    m.reflection = kind
    out.materials[material] = m
    return out


def verdict(seconds, target):
    return "met" if seconds <= target else "MISSED"


def cube_map_scene():
    s = render_scene(200_000, 960, 540)
    # A fourth material for sphere 5 only: a chrome with a reflection cube map.
    chrome = core.Material("chrome", ambient=0.0, diffuse=0.0, specular=0.9, shininess=400)
    chrome.reflection = "cube_map"
    meshes = list(s.meshes)
    m = meshes[5]
    meshes[5] = core.Mesh(m.vertices, m.triangles, transform=m.transform, material_ids=3, name=m.name)
    return core.Scene(meshes, list(s.materials) + [chrome], s.lights, s.camera, s.ambient), 5


def mirror_scene():
    """Every mesh of the benchmark scene a mirror (the spheres and the ground) under a uniform sky, seen
    from above: mirrors fill the view (every pixel a mirror ray)."""
    s = render_scene(200_000, 960, 540)
    cam = core.Camera.look_at((0.5, -0.8, 5.5), (0.0, 0.0, 0.0), up=(0, 1, 0), fov_deg=40, width=960, height=540,
                              near=0.1, far=100)
    mirror = core.Material("mirror", ambient=0.0, diffuse=0.0, specular=0.9, shininess=400)
    meshes = [core.Mesh(m.vertices, m.triangles, transform=m.transform, material_ids=m.material_ids, name=m.name)
              for m in s.meshes]
    env = core.Environment(color=(0.3, 0.4, 0.6))
    return core.Scene(meshes, list(s.materials) + [mirror], s.lights, cam, s.ambient, environment=env)


def every_mesh(scene, kind):
    """``scene`` with every material reflecting by ``kind``."""
    out = scene
    for i in range(len(scene.materials)):
        out = with_kind(out, i, kind)
    return out


def cube_figure(threads, repeat):
    """The cube map's figure (printed), its row for docs/benchmarks.md."""
    scene, mesh = cube_map_scene()
    scene = with_kind(scene, 3, "cube_map")

    def cube():
        r = core.Renderer(scene, threads=threads)
        r.render(lighting="blinn_phong")
        return r.cube_map(mesh, "blinn_phong")

    def unculled():
        r = core.Renderer(scene, threads=threads)
        r.surface()
        resolution = r.reflection_options["cube_map_resolution"]
        cube, t, c = run_timed(lambda: reflections.render_cube_map(
            r, [mesh], resolution, "blinn_phong", views=reflections.cube_views(r, [mesh], resolution, cull=False)))
        return t, c, cube

    cube()
    unculled()
    runs, reference, splits = [], [], []
    for _ in range(repeat):                  # alternating: both see the same load
        r = core.Renderer(scene, threads=threads)
        r.surface()
        culled, t, c = run_timed(lambda r=r: r.cube_map(mesh, "blinn_phong"))
        runs.append((t, c))
        stages = {}
        for view in r._cube_views[mesh]:
            for name, sec in view.timings.seconds.items():
                w0, c0 = stages.get(name, (0.0, 0.0))
                stages[name] = (w0 + sec, c0 + view.timings.cpu_seconds[name])
        splits.append(stages)
        rw, rc, ref = unculled()
        reference.append((rw, rc))
        if not np.array_equal(culled.faces, ref.faces):
            raise SystemExit("bench_reflections: the culled cube map differs from the unculled one")
    wall, cpu = statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs)
    ref_wall, ref_cpu = statistics.median(r[0] for r in reference), statistics.median(r[1] for r in reference)
    print(f"reflection cube map, 6 x 256^2, {scene.triangle_count} triangles: {wall:.3f} s wall "
          f"({verdict(wall, 0.4)}), {cpu:.3f} s CPU ({verdict(cpu, 0.4)}); target 0.4 s")
    print(f"  unculled reference (every face draws every triangle): {ref_wall:.3f} s wall, {ref_cpu:.3f} s CPU; "
          "the faces equal to the bit")
    middle = sorted(range(repeat), key=lambda i: runs[i][0])[repeat // 2]      # the median run's split
    stages = splits[middle]
    split = ", ".join(f"{name} {w:.3f} s ({c:.3f} s CPU)" for name, (w, c) in stages.items())
    print(f"  the median run's six faces' stages, summed: {split}; the rest (the faces' triangle sets, the "
          f"views, the cube map) {runs[middle][0] - sum(w for w, _ in stages.values()):.3f} s")
    return (f"reflection cube map, 6 x 256^2, {scene.triangle_count / 1000:.0f}k triangles",
            f"{wall:.3f} s (CPU {cpu:.3f} s)", "0.4 s")

def mirror_figure(threads, repeat):
    """The mirrors' figure (printed), its row for docs/benchmarks.md."""
    mirror = mirror_scene()
    plain = core.Renderer(every_mesh(mirror, "none"), threads=threads)
    traced = core.Renderer(every_mesh(mirror, "mirror"), threads=threads)
    r = traced.render(lighting="blinn_phong")       # builds the Embree scene, once per renderer
    embree = traced.timings.seconds.get("raytraced: Embree scene", 0.0)
    share = float(np.mean(r.triangle >= 0))
    # Both renderers keep their camera pass: a render is then the shading, the mirrors and the resolve.
    base_wall, base_cpu = median_timed(lambda: plain.render(lighting="blinn_phong"), repeat)
    full_wall, full_cpu = median_timed(lambda: traced.render(lighting="blinn_phong"), repeat)
    added, added_cpu = full_wall - base_wall, full_cpu - base_cpu
    print(f"ray-traced mirrors at 960x540 ({100 * share:.0f}% of the pixels mirror): +{added:.3f} s wall "
          f"({verdict(added, 0.15)}), +{added_cpu:.3f} s CPU ({verdict(added_cpu, 0.15)}) over the shading's "
          f"{base_wall:.3f} s wall, {base_cpu:.3f} s CPU; target 0.15 s; the Embree scene, built once per "
          f"renderer: {embree:.3f} s")
    return (f"ray-traced mirrors added at 960x540, {100 * share:.0f}% of the pixels mirror",
            f"{added:.3f} s (CPU {added_cpu:.3f} s); + {embree:.2f} s to build the Embree scene once "
            "per geometry", "0.15 s")


# The mirror stage's steps for --steps: (label, module, function name, parent label or None).  A step
# counts only while its parent runs in the same thread (the shading functions are also the main view's).
MIRROR_STEPS = (
    ("reflection vectors", reflections, "reflection_vectors", None),
    ("traced light per block (_trace_block)", reflections, "_trace_block", None),
    ("  ray origins (offset)", raytrace, "ray_offset", "traced light per block (_trace_block)"),
    ("  first hit (to float32, query, hit mapping)", reflections, "first_hit",
     "traced light per block (_trace_block)"),
    ("    EmbreeScene.first_hit", raytrace.EmbreeScene, "first_hit", "  first hit (to float32, query, hit mapping)"),
    ("  hit surfaces", reflections, "hit_surface", "traced light per block (_trace_block)"),
    ("  local shading at the hits", reflections, "shade_hits", "traced light per block (_trace_block)"),
    ("    shading normals", shading_modes, "sample_normals", "  local shading at the hits"),
    ("    material parameters", shading_modes, "sample_params", "  local shading at the hits"),
    ("    shade (lamps, the hits' own environment term)", shading_modes, "shade", "  local shading at the hits"),
    ("      of which the environment term", envmap, "environment_specular",
     "    shade (lamps, the hits' own environment term)"),
    ("specular term alpha_sp A P (environment_specular)", envmap, "environment_specular", None),
)


class StepTimes:
    """Thread CPU seconds per step of :data:`MIRROR_STEPS`, summed over threads, while ``on``."""

    def __init__(self):
        self.seconds = {label: 0.0 for label, *_ in MIRROR_STEPS}
        self.local = threading.local()
        self.lock = threading.Lock()
        self.on = False
        self.rays = []           # the (origins, directions, lengths) EmbreeScene.first_hit was asked

    def active(self, label):
        return label in getattr(self.local, "stack", ())

    @contextlib.contextmanager
    def wrapped(self):
        """The functions of MIRROR_STEPS wrapped, restored after the block."""
        saved = []
        for _, owner, name, _ in MIRROR_STEPS:
            if any(o is owner and n == name for o, n, _ in saved):
                continue
            original = getattr(owner, name)
            saved.append((owner, name, original))
            mine = [(lbl, par) for lbl, o, n, par in MIRROR_STEPS if o is owner and n == name]
            setattr(owner, name, self._timed(original, mine, owner is raytrace.EmbreeScene))
        try:
            yield self
        finally:
            for owner, name, original in saved:
                setattr(owner, name, original)

    def _timed(self, fn, labels, method):
        def timed(*args, **kwargs):
            if not self.on:
                return fn(*args, **kwargs)
            stack = self.local.__dict__.setdefault("stack", [])
            # Top-level steps run on the mirror blocks' threads; a nested one only inside its parent.
            label = next((lbl for lbl, par in labels if (par is None and not stack) or
                          (par is not None and par in stack)), None)
            if label is None:
                return fn(*args, **kwargs)
            if method:
                self_, origins, directions = args[:3]
                lengths = kwargs.get("lengths", args[3] if len(args) > 3 else None)
                with self.lock:
                    self.rays.append((self_, raytrace.to_float32(origins), raytrace.to_float32(directions),
                                      lengths))
            stack.append(label)
            start = time.thread_time()
            try:
                return fn(*args, **kwargs)
            finally:
                spent = time.thread_time() - start
                stack.pop()
                with self.lock:
                    self.seconds[label] += spent
        return timed

    def embree_alone(self):
        """Thread CPU seconds of embreex's INTERSECT query on the recorded rays, alone, on this thread."""
        total = 0.0
        for emb, o, d, lengths in self.rays:
            for scene, _ in emb.parts:
                tfar = np.full(len(o), 1e37, dtype=np.float32) if lengths is None else \
                    np.array(lengths, dtype=np.float32)
                start = time.thread_time()
                scene.run(o, d, dists=tfar, query="INTERSECT", output=1)
                total += time.thread_time() - start
        return total


def mirror_steps(threads, repeat):
    """Print the mirror stage's split (--steps)."""
    traced = mirror_renderer(core, threads)
    traced.render(lighting="blinn_phong")
    rays = traced.surface().count
    frames = []
    timer = StepTimes()
    with timer.wrapped():
        for _ in range(repeat):
            timer.seconds = dict.fromkeys(timer.seconds, 0.0)
            timer.rays = []
            wall0, cpu0 = traced.timings.seconds.get("reflections: mirror", 0.0), \
                traced.timings.cpu_seconds.get("reflections: mirror", 0.0)
            timer.on = True
            traced.render(lighting="blinn_phong")
            timer.on = False
            stage = (traced.timings.seconds["reflections: mirror"] - wall0,
                     traced.timings.cpu_seconds["reflections: mirror"] - cpu0)
            frames.append((stage, dict(timer.seconds), timer.embree_alone()))
    middle = sorted(range(repeat), key=lambda i: frames[i][0][1])[repeat // 2]     # the median frame by CPU
    (wall, cpu), seconds, embree = frames[middle]
    print(f"mirror stage at 960x540, {rays} rays, {traced.threads} thread(s): {wall:.3f} s wall, {cpu:.3f} s CPU "
          f"(the median frame of {repeat} by CPU); thread CPU per step (ms, ns per ray):")
    top = 0.0
    for label, _, _, parent in MIRROR_STEPS:
        print(f"  {label:58s} {1e3 * seconds[label]:7.1f} ms {1e9 * seconds[label] / rays:6.0f} ns")
        if parent is None:
            top += seconds[label]
        if label == "    EmbreeScene.first_hit":
            print(f"      {'Embree INTERSECT alone (embreex, rerun on one thread)':54s} {1e3 * embree:7.1f} ms "
                  f"{1e9 * embree / rays:6.0f} ns")
    rest = cpu - top
    print(f"  {'the rest of the stage (gathers, the pool; CPU less the steps)':58s} {1e3 * rest:7.1f} ms "
          f"{1e9 * rest / rays:6.0f} ns")


def mirror_renderer(lib, threads):
    """A renderer of the mirror scene (every mesh a mirror) made with the ``core`` package ``lib``
    (this checkout's, or another's loaded by bench_revisions.load_core): the scene's builders here and
    in bench_render.py are pointed at ``lib`` while they run."""
    import bench_render
    global core
    saved = bench_render.core, core
    bench_render.core = core = lib
    try:
        scene = every_mesh(mirror_scene(), "mirror")
    finally:
        bench_render.core, core = saved
    return lib.Renderer(scene, threads=threads)


def mirror_against(tree, threads, repeat):
    """Print the mirror stage of ``tree`` (A) and of this checkout (B), alternating (--against)."""
    from bench_revisions import load_core
    runs = {"A": mirror_renderer(load_core(tree, "core_a"), threads), "B": mirror_renderer(core, threads)}
    images = {}
    for label, r in runs.items():          # warm-up: the camera pass, the Embree scene
        images[label] = r.render(lighting="blinn_phong").color
        r.render(lighting="blinn_phong")
    stage = "reflections: mirror"
    times = {"A": [], "B": []}
    for _ in range(repeat):
        for label, r in runs.items():
            wall, cpu = r.timings.seconds[stage], r.timings.cpu_seconds[stage]
            r.render(lighting="blinn_phong")
            times[label].append((r.timings.seconds[stage] - wall, r.timings.cpu_seconds[stage] - cpu))
    print(f"the mirror stage at 960x540, {runs['B'].threads} thread(s), {repeat} rounds alternating; "
          f"A = {os.path.abspath(tree)}, B = this checkout")
    med = {}
    for label, t in times.items():
        med[label] = statistics.median(w for w, _ in t), statistics.median(c for _, c in t)
        print(f"  {label}: wall median {med[label][0]:.3f} s (best {min(w for w, _ in t):.3f}), CPU median "
              f"{med[label][1]:.3f} s (best {min(c for _, c in t):.3f})")
    print(f"  B / A: wall {med['B'][0] / med['A'][0]:.3f}, CPU {med['B'][1] / med['A'][1]:.3f}; the images "
          f"{'are' if np.array_equal(images['A'], images['B']) else 'are NOT'} equal to the bit")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--no-record", action="store_true", help="only print; leave docs/benchmarks.md as it is")
    parser.add_argument("--threads", type=int, default=None,
                        help="the renderers' threads (default: all cores); 1 gives the steadier CPU figures on a "
                             "loaded machine (implies --no-record)")
    parser.add_argument("--only", choices=("cube", "mirrors"), default=None,
                        help="one of the two figures (implies --no-record)")
    parser.add_argument("--steps", action="store_true",
                        help="the mirror stage's CPU per step instead of the figures (implies --no-record)")
    parser.add_argument("--against", metavar="OLD_TREE", default=None,
                        help="time the mirror stage against another checkout's core (implies --no-record)")
    args = parser.parse_args(argv)
    threads = args.threads
    if args.steps:
        mirror_steps(threads, args.repeat)
        return
    if args.against is not None:
        mirror_against(args.against, threads, args.repeat)
        return
    if args.only is not None or threads is not None:
        args.no_record = True
    rows = []
    if args.only != "mirrors":
        rows.append(cube_figure(threads, args.repeat))
    if args.only != "cube":
        rows.append(mirror_figure(threads, args.repeat))
    if not args.no_record:
        load = os.getloadavg()[0]
        record("reflections", rows, note=f"Medians of {args.repeat}; the first call of each is a warm-up; load "
                                         f"average {load:.1f} on {os.cpu_count()} cores while measured (wall "
                                         "times above 1 x the CPU times are other processes' share).",
               script="bench_reflections.py", title="Reflections (`bench/bench_reflections.py`)")


if __name__ == "__main__":
    main()
