"""Progress and cancel latency: the longest stretch of work without a progress call.

Target (issue 13): a progress call at least every 0.5 s of work, so that a
cancel (the callback raising ``core.Cancelled``; in Blender, Esc) is
honoured within 1 s, on a 10M-triangle scene at 960x540 with a point light
and a sun, for every shadow technique.

Each technique renders the scene with a fresh :class:`core.Renderer` (so the
geometry, the camera pass, the Embree scene and the topology are built
again) and a callback that records ``time.perf_counter()``,
``time.process_time()`` and the message of every call.  Printed per
technique: the render's time, the number of calls, the longest gap between
two calls (from the render's start to its end) in wall time and, apart, the
longest in CPU time of the process (less distorted by other processes on a
loaded machine; with several threads it adds up their work, so it is
measured with ``--threads 1`` by default), the messages on both sides of
it, and the wall gap as a fraction of the render's time.  Each technique
runs ``--repeat`` times (default 2); the worst gap is kept.

    .venv/bin/python bench/bench_progress.py [--triangles 10000000] [--repeat 2] [--threads 1] [--no-record]
"""

import argparse
import os
import sys
import time
from typing import NamedTuple

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

from bench_render import scene as render_scene  # noqa: E402
from report import record  # noqa: E402

import core  # noqa: E402

TECHNIQUES = ("none", "raytraced", "shadow_map", "psm", "shadow_volume")
TARGET_GAP = 0.5


def scene(triangles, width=960, height=540):
    """bench_render's spheres on a ground plane, lit by a point light and a sun."""
    s = render_scene(triangles, width, height)
    lights = [core.PointLight((3, -3, 5), intensity=30, name="point"),
              core.DirectionalLight((-0.4, 0.3, -0.85), intensity=2, name="sun")]
    return core.Scene(s.meshes, s.materials, lights, s.camera, ambient=s.ambient)


class Gaps(NamedTuple):
    total: float          # seconds of the render
    calls: int
    gap: float            # the longest wall-time gap between two calls, and the messages around it
    before: str
    after: str
    cpu_gap: float        # the longest process-CPU-time gap, and the messages around it
    cpu_before: str
    cpu_after: str
    timings: object


def gaps(scene, technique, threads=1):
    """:class:`Gaps` of one render with a fresh Renderer."""
    calls = []

    def progress(fraction, message):
        calls.append((time.perf_counter(), time.process_time(), fraction, message))

    start, cpu_start = time.perf_counter(), time.process_time()
    renderer = core.Renderer(scene, progress=progress, threads=threads)
    renderer.render(lighting="blinn_phong", shading="phong", shadows=technique)
    end, cpu_end = time.perf_counter(), time.process_time()
    marks = [(start, cpu_start, 0.0, "start")] + calls + [(end, cpu_end, 1.0, "end")]
    fractions = [c[2] for c in calls]
    if any(b < a for a, b in zip(fractions, fractions[1:])) or not all(0.0 <= f <= 1.0 for f in fractions):
        print(f"  warning: {technique}: progress fractions not monotone in [0, 1]")
    i = max(range(len(marks) - 1), key=lambda j: marks[j + 1][0] - marks[j][0])
    c = max(range(len(marks) - 1), key=lambda j: marks[j + 1][1] - marks[j][1])
    return Gaps(end - start, len(calls), marks[i + 1][0] - marks[i][0], marks[i][3], marks[i + 1][3],
                marks[c + 1][1] - marks[c][1], marks[c][3], marks[c + 1][3], renderer.timings)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--triangles", type=int, default=10_000_000)
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--techniques", default=",".join(TECHNIQUES))
    parser.add_argument("--threads", type=int, default=1, help="the renders' threads (0 = all cores; default 1)")
    parser.add_argument("--no-record", action="store_true", help="only print; leave docs/benchmarks.md as it is")
    args = parser.parse_args(argv)
    s = scene(args.triangles)
    n = s.triangle_count
    print(f"{n / 1e6:.1f}M triangles, 960x540, a point light and a sun, threads={args.threads}; "
          f"worst of {args.repeat}")
    rows = []
    for technique in args.techniques.split(","):
        runs = [gaps(s, technique, args.threads) for _ in range(args.repeat)]
        r = max(runs, key=lambda g: g.gap)
        cpu = max(runs, key=lambda g: g.cpu_gap)
        verdict = "ok" if r.gap <= TARGET_GAP else "MISSED"
        print(f"  {technique:<14s} render {r.total:6.2f} s, {r.calls:4d} calls, longest gap {r.gap:5.2f} s "
              f"({100 * r.gap / r.total:4.1f}% of the render; {verdict}) between {r.before!r} and {r.after!r}; "
              f"longest in CPU time {cpu.cpu_gap:5.2f} s between {cpu.cpu_before!r} and {cpu.cpu_after!r}")
        print("      stages: " + ", ".join(f"{k} {v:.2f} s" for k, v in r.timings.seconds.items()))
        rows.append((f"{technique}: longest gap between progress calls",
                     f"{r.gap:.2f} s wall ({100 * r.gap / r.total:.0f}% of {r.total:.1f} s; {r.calls} calls), "
                     f"between \"{r.before}\" and \"{r.after}\"; {cpu.cpu_gap:.2f} s of CPU time",
                     f"{TARGET_GAP} s"))
    if not args.no_record:
        record("progress", rows, title="Progress and cancel latency",
               note=f"{n / 1e6:.1f}M triangles (bench_render's spheres on a ground plane), 960x540, a point "
                    f"light and a sun, Blinn-Phong with Phong shading; a fresh Renderer per render; worst of "
                    f"{args.repeat}; threads={args.threads}.  A cancel is noticed at the next progress call, "
                    f"so the longest gap bounds the time Esc takes.", script="bench_progress.py")


if __name__ == "__main__":
    main()
