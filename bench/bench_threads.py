"""Threads: wall and CPU time per stage with 1 and 2 threads, and what more cores would give (Amdahl).

The render benchmark's scene (bench_render.py: 200k triangles of spheres on a
ground plane, 960x540, a point light and a spot) is rendered by a fresh
:class:`core.Renderer` per run, one stage at a time, each timed in wall time
(``time.perf_counter``) and in CPU time of the process (``time.process_time``,
every thread's): the scene's geometry, the camera pass, shading with
resolve (Blinn-Phong, Phong shading), the shared preparations of the shadow
passes (the Embree scene, the meshes' topology) and the shadows of each
technique (for the maps: picking casters, rendering, looking up).  The thread
counts alternate run by run (``--repeat`` runs each, medians).  Printed per
stage: wall and CPU seconds per thread count, CPU / wall (the cores kept
busy) and the speed-up; then the parallel fraction p of each stage and of
the frame, from the measured speed-up S with 2 threads (Amdahl: S = 1 / ((1
- p) + p / 2), so p = 2 (1 - 1 / S)) and from the share of its one-thread
CPU time spent in the chunks the threads split (:func:`split_shares`), and
the speed-up 1 / ((1 - p) + p / N) the latter gives on N = 8, 16 and 32
cores.  The images are checked to be the
same to the bit for both counts before any timing.

On a loaded machine the figures mean little (other processes take the
second core); the CPU times still show the work each stage does.

    .venv/bin/python bench/bench_threads.py [--repeat 5] [--no-record]
"""

import argparse
import os
import statistics
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

import numpy as np  # noqa: E402
from bench_render import scene as render_scene  # noqa: E402
from report import record, run_timed  # noqa: E402

import core  # noqa: E402
from core import raster, threads  # noqa: E402
from core.shadows import shadow_map  # noqa: E402

TECHNIQUES = ("raytraced", "shadow_map", "psm")
COUNTS = (1, 2)


def stages(scene, threads):
    """{stage: (wall, cpu)} of one cold render per technique with ``threads`` threads."""
    out = {}

    def timed(name, fn):
        value, wall, cpu = run_timed(fn)
        out[name] = (wall, cpu)
        return value

    r = core.Renderer(scene, threads=threads)
    timed("geometry", lambda: r.geometry("area"))
    timed("camera pass", r.surface)
    timed("shading + resolve", lambda: r.render(lighting="blinn_phong", shading="phong", shadows="none"))
    state = r.shadow_state()
    timed("Embree scene", state.embree)         # the shared preparations, apart from the techniques' work
    timed("topology", state.topology)
    for technique in TECHNIQUES:
        timed(f"shadows: {technique}", lambda t=technique: r.shadow(t))
    return out


def split_shares(scene):
    """{stage: part of its CPU time in work the threads split}, from one run with one thread.

    The time spent inside :func:`core.threads.parallel_map` and
    :func:`core.threads.polled_map` (the chunks that run side by side with
    more threads) over the stage's CPU time: Amdahl's parallel part p
    measured from the work itself, which a loaded machine distorts far less
    than a speed-up.
    """
    inside, depth = [0.0], [0]
    # With one thread the z-buffer and a map are drawn in one part, not through polled_map:
    # their drawing is counted as what threads split.
    targets = [(threads, "parallel_map"), (threads, "polled_map"), (raster, "zbuffer"), (shadow_map, "rasterize_depth")]
    originals = [getattr(m, name) for m, name in targets]

    def counted(fn):
        def wrapper(*args, **kwargs):
            if depth[0]:
                return fn(*args, **kwargs)
            depth[0] += 1
            start = time.process_time()
            try:
                return fn(*args, **kwargs)
            finally:
                inside[0] += time.process_time() - start
                depth[0] -= 1
        return wrapper

    shares = {}
    for (m, name), f in zip(targets, originals):
        setattr(m, name, counted(f))
    try:
        r = core.Renderer(scene, threads=1)
        steps = [("geometry", lambda: r.geometry("area")), ("camera pass", r.surface),
                 ("shading + resolve", lambda: r.render(lighting="blinn_phong", shading="phong", shadows="none")),
                 ("Embree scene", lambda: r.shadow_state().embree()), ("topology", lambda: r.shadow_state().topology())]
        steps += [(f"shadows: {t}", lambda t=t: r.shadow(t)) for t in TECHNIQUES]
        for name, fn in steps:
            inside[0] = 0.0
            start = time.process_time()
            fn()
            shares[name] = inside[0] / max(time.process_time() - start, 1e-9)
    finally:
        for (m, name), f in zip(targets, originals):
            setattr(m, name, f)
    return shares


def amdahl(speedup, n):
    """The speed-up on n cores of a stage that runs ``speedup`` times faster on 2 (Amdahl's law)."""
    p = min(max(2.0 * (1.0 - 1.0 / speedup), 0.0), 1.0)
    return p, 1.0 / ((1.0 - p) + p / n)


def same_images(scene):
    for technique in ("none",) + TECHNIQUES:
        a, b = (core.Renderer(scene, threads=n).render(lighting="blinn_phong", shading="phong", shadows=technique)
                for n in COUNTS)
        for name in ("color", "alpha", "depth", "triangle", "normal", "shadow"):
            x, y = getattr(a, name), getattr(b, name)
            if not np.array_equal(x.view(np.uint8), y.view(np.uint8)):
                raise SystemExit(f"bench_threads: {technique}: {name} differs between 1 and 2 threads")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--triangles", type=int, default=200_000)
    parser.add_argument("--no-record", action="store_true", help="only print; leave docs/benchmarks.md as it is")
    args = parser.parse_args(argv)
    s = render_scene(args.triangles, 960, 540)
    same_images(s)
    print(f"{s.triangle_count / 1000:.0f}k triangles, 960x540, 2 lights; cores available: "
          f"{core.threads.available()}; medians of {args.repeat}; the images are the same to the bit")
    runs = {n: [] for n in COUNTS}
    stages(s, 1)                                            # warm-up (imports, the pool)
    for _ in range(args.repeat):
        for n in COUNTS:
            runs[n].append(stages(s, n))
    shares = {k: statistics.median(v) for k, v in
              zip(runs[1][0], zip(*[split_shares(s).values() for _ in range(args.repeat)]))}
    names = list(runs[1][0])
    med = {n: {k: tuple(statistics.median(run[k][j] for run in runs[n]) for j in (0, 1)) for k in names}
           for n in COUNTS}
    frames = {"frame, raytraced": ("geometry", "camera pass", "shading + resolve", "Embree scene",
                                   "shadows: raytraced"),
              "frame, scene built": ("camera pass", "shading + resolve", "shadows: raytraced")}
    for name, parts in frames.items():
        for n in COUNTS:
            med[n][name] = tuple(sum(med[n][k][j] for k in parts) for j in (0, 1))
        shares[name] = sum(shares[k] * med[1][k][1] for k in parts) / max(med[1][name][1], 1e-9)
    rows = []
    print(f"  {'stage':<20s} {'1 thread: wall, cpu':>22s} {'2 threads: wall, cpu':>22s} {'cpu/wall':>9s} "
          f"{'speed-up':>9s} {'p(S2)':>6s} {'p(split)':>8s} {'on 8':>5s} {'16':>5s} {'32':>5s}")
    for name, m1, m2 in [(k, med[1][k], med[2][k]) for k in names + list(frames)]:
        speedup = m1[0] / m2[0]
        p = amdahl(speedup, 2)[0]
        q = shares[name]
        more = [1.0 / ((1.0 - q) + q / n) for n in (8, 16, 32)]
        print(f"  {name:<20s} {m1[0]:9.3f} s {m1[1]:8.3f} s  {m2[0]:9.3f} s {m2[1]:8.3f} s  {m2[1] / m2[0]:8.2f} "
              f"{speedup:8.2f}x {p:6.2f} {q:8.2f} " + " ".join(f"{x:4.1f}x" for x in more))
        rows.append((f"{name}: wall / CPU s, 1 thread -> 2 threads",
                     f"{m1[0]:.3f} / {m1[1]:.3f} -> {m2[0]:.3f} / {m2[1]:.3f} ({speedup:.2f}x, p = {p:.2f}; "
                     f"{m2[1] / m2[0]:.2f} cores busy); split work p = {q:.2f}: "
                     + ", ".join(f"{x:.1f}x on {n}" for x, n in zip(more, (8, 16, 32))), None))
    if not args.no_record:
        record("threads", rows, title="Threads",
               note=f"{s.triangle_count / 1000:.0f}k triangles (bench_render's scene), 960x540, a point light "
                    f"and a spot, Blinn-Phong with Phong shading; a fresh Renderer per run, stage by stage; "
                    f"medians of {args.repeat}, the thread counts alternating. The frame is geometry + camera "
                    f"pass + shading + the Embree scene + ray-traced shadows; with the scene built (geometry "
                    f"and Embree scene kept, as a Renderer that keeps them across frames would), the camera "
                    f"pass + shading + the rays. Two estimates of Amdahl's "
                    f"parallel part p: from the speed-up on 2 threads (S2 = 1 / ((1 - p) + p / 2)), and from "
                    f"the share of the one-thread CPU time spent in the chunks the threads split (less "
                    f"distorted by a loaded machine); the speed-ups on 8 to 32 cores are 1 / ((1 - p) + p / N) "
                    f"of the latter, an upper bound (memory bandwidth is shared).", script="bench_threads.py")


if __name__ == "__main__":
    main()
