"""Peak memory of a render per shadow technique, a comparison grid and the shadow sheet.

Each case runs in a fresh subprocess, so that one case's caches and freed
pages do not count for the next.  Two figures per case:

- RSS: the process's peak resident set (``ru_maxrss``) minus its resident
  set after the imports and the scene construction (what the operation
  itself added, including memory NumPy does not see, such as Embree's BVH);
- traced: the peak of ``tracemalloc`` over the operation (NumPy reports its
  array buffers to it), in a second subprocess (tracing costs memory of its
  own, which would inflate the RSS figure).

Beside them the estimate of :mod:`core.budget` (made before any work) and
the ratio estimate / measured (RSS).  The scene: 16 UV spheres on a ground
plane, 1M triangles, a point light and a spotlight, 1920x1080 (as
bench_render.py's scene, with more subdivisions).

    .venv/bin/python bench/bench_memory.py               # every case
    .venv/bin/python bench/bench_memory.py --triangles 200000 --resolution 960x540
    .venv/bin/python bench/bench_memory.py --only render:psm:1 grid grid+png sheet
    .venv/bin/python bench/bench_memory.py --triangles 200000 --resolution 480x270 --only sheet:soft
    .venv/bin/python bench/bench_memory.py --profile --only render:psm:1   # the largest arrays at the peak

Cases: render:<technique>:<supersampling>, cube:<technique> (a material
reflecting a cube map), grid, grid+png, sheet, sheet:soft (an area light:
the sheet's soft scores against the converged ray-traced reference; slow
at 1080p, so measured smaller).
"""

import argparse
import gc
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import numpy as np  # noqa: E402

import core  # noqa: E402
from core import budget  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_render  # noqa: E402  (its benchmark scene)

TECHNIQUES = ("none", "raytraced", "shadow_map", "psm", "shadow_volume")
MIB = 1024.0 * 1024.0


def scene(triangles, width, height):
    """Spheres on a ground plane, about ``triangles`` triangles in total (bench_render.py's scene)."""
    return bench_render.scene(triangles, width, height)


def cube_map_scene(s):
    """The scene with its third material reflecting a cube map (core.reflections, 256^2 faces)."""
    mats = list(s.materials)
    m = mats[2]
    mats[2] = core.Material(m.name, diffuse=m.diffuse, specular=(0.6, 0.6, 0.6), shininess=m.shininess,
                            reflection="cube_map")
    return core.Scene(s.meshes, mats, s.lights, s.camera, ambient=s.ambient)


def soft_scene(s):
    """The scene with its spotlight a 1 x 1 area light (soft shadows; the sheet scores them against
    the converged ray-traced reference)."""
    lights = [s.lights[0], core.AreaLight((-3, -2, 4), direction=(0.5, 0.3, -0.8), size=1.0, intensity=20)]
    return core.Scene(s.meshes, s.materials, lights, s.camera, ambient=s.ambient)


def sheet_module():
    """The module of the shadow sheet (``python -m core shadows``), wherever it lives now."""
    try:
        from core.explain import sheet
    except ImportError:
        from core.shadows import sheet
    return sheet


def operation(case, s, out_dir):
    """(callable, estimate in bytes) of a case name: render:<technique>:<supersampling>, grid, grid+png
    or sheet (the sheet is written as PNG, as the command line does)."""
    if case.startswith("render:"):
        _, technique, ss = case.split(":")
        ss = int(ss)
        return (lambda: core.render(s, shadows=technique, supersampling=ss),
                budget.render_bytes(s, technique, ss))
    if case.startswith("cube:"):          # cube:<technique>: a render with a cube-map reflection
        technique = case.split(":")[1]
        c = cube_map_scene(s)
        return lambda: core.render(c, shadows=technique), budget.render_bytes(c, technique)
    if case == "sheet:soft":              # the sheet of a scene with an area light (soft scores)
        sheet = sheet_module()
        path = os.path.join(out_dir, "sheet.png")
        c = soft_scene(s)
        return lambda: sheet.write_sheet(c, path), budget.sheet_bytes(c)
    if case == "grid":
        return lambda: core.compare(s), budget.grid_bytes(s)
    if case == "grid+png":                 # python -m core compare: the grid (its cells kept), then its PNG
        path = os.path.join(out_dir, "grid.png")

        def compare_and_write():
            c = core.compare(s)
            core.image.write_image(path, c.image)
        return compare_and_write, budget.grid_bytes(s, output=path)
    if case == "sheet":
        sheet = sheet_module()
        path = os.path.join(out_dir, "sheet.png")
        return lambda: sheet.write_sheet(s, path), budget.sheet_bytes(s)
    raise SystemExit(f"bench_memory: unknown case {case!r}; use render:<technique>:<1-4>, cube:<technique>, grid, "
                     f"grid+png, sheet or sheet:soft")


def current_rss():
    """The resident set of this process now, in bytes (Linux; peak RSS elsewhere)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError):
        return peak_rss()


def peak_rss():
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return r if sys.platform == "darwin" else r * 1024


def _short(filename):
    """A traceback's file name: relative to the repository, else its base name."""
    return os.path.relpath(filename, ROOT) if filename.startswith(ROOT) else os.path.basename(filename)


def profile(run, top=15, frames=6, step=16 * MIB):
    """Run ``run`` under tracemalloc and return (peak bytes, a table of the largest
    blocks alive at the peak, by allocating line).

    A watcher thread polls the traced memory every millisecond and takes a
    snapshot whenever the current total exceeds the last snapshot's by
    ``step``: the last snapshot is the one nearest the peak (at most ``step``
    below it)."""
    import threading
    import tracemalloc
    tracemalloc.start(frames)
    state = {"snap": None, "at": 0, "done": False}

    def watch():
        while not state["done"]:
            current, _ = tracemalloc.get_traced_memory()
            if current > state["at"] + step:
                snap = tracemalloc.take_snapshot()
                state["snap"], state["at"] = snap, current
            time.sleep(0.001)

    t = threading.Thread(target=watch, daemon=True)
    t.start()
    run()
    state["done"] = True
    t.join()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    snap = state["snap"]
    lines = [f"peak traced {peak / MIB:.0f} MiB; snapshot at {state['at'] / MIB:.0f} MiB",
             f"{'MiB':>7s} {'blocks':>7s}  allocated at (innermost first)"]
    if snap is None:
        return peak, "\n".join(lines)
    stats = snap.statistics("traceback")
    for st in stats[:top]:
        where = " < ".join(f"{_short(f.filename)}:{f.lineno}" for f in reversed(st.traceback))
        lines.append(f"{st.size / MIB:7.1f} {st.count:7d}  {where}")
    rest = sum(st.size for st in stats[top:])
    lines.append(f"{rest / MIB:7.1f} {'':7s}  everything else ({len(stats) - top} places)")
    return peak, "\n".join(lines)


def child(args):
    """One case in this (fresh) process: prints one JSON line."""
    s = scene(args.triangles, *args.resolution)
    with tempfile.TemporaryDirectory() as out_dir:
        run, estimate = operation(args.case, s, out_dir)
        gc.collect()
        if args.mode == "profile":
            measured, table = profile(run, args.top, args.frames)
            print(table)
            seconds = 0.0
        elif args.mode == "traced":
            import tracemalloc
            tracemalloc.start()
            t0 = time.perf_counter()
            run()
            seconds = time.perf_counter() - t0
            measured = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
        else:
            base = current_rss()
            t0 = time.perf_counter()
            run()
            seconds = time.perf_counter() - t0
            measured = peak_rss() - base
    print(json.dumps({"case": args.case, "mode": args.mode, "bytes": measured, "estimate": estimate,
                      "seconds": seconds, "triangles": s.triangle_count}))


def run_case(case, mode, args):
    cmd = [sys.executable, os.path.abspath(__file__), "--child", "--case", case, "--mode", mode,
           "--triangles", str(args.triangles), "--resolution", "x".join(map(str, args.resolution)),
           "--top", str(args.top), "--frames", str(args.frames)]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        tail = (p.stderr.strip().splitlines() or ["(no output)"])[-1]
        return {"case": case, "mode": mode, "error": tail}
    out = p.stdout.strip().splitlines()
    row = json.loads(out[-1])
    row["text"] = "\n".join(out[:-1])
    return row


def machine():
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    total = budget.total_bytes()
    mem = f"{total / 2 ** 30:.1f} GiB" if total else "unknown memory"
    return f"{cpu}, {os.cpu_count()} cores, {mem}; Python {platform.python_version()}, numpy {np.__version__}"


LABELS = {"grid": "3x3 grid (core.compare)", "grid+png": "3x3 grid and its PNG (python -m core compare)",
          "sheet": "shadow sheet, 4 techniques, PNG (python -m core shadows)",
          "sheet:soft": "shadow sheet with an area light (soft scores), PNG"}


def label(case):
    if case.startswith("render:"):
        _, technique, ss = case.split(":")
        return f"render, shadows={technique}, supersampling {ss}"
    if case.startswith("cube:"):
        return f"render with a cube-map reflection, shadows={case.split(':')[1]}"
    return LABELS.get(case, case)


def markdown(rows):
    """The rows as a Markdown table: measured (RSS, traced), estimate and their ratio."""
    lines = ["| case | measured RSS (MiB) | traced (MiB) | estimate (MiB) | estimate / RSS |",
             "|---|---:|---:|---:|---:|"]
    for r in rows:
        traced = f"{r['traced'] / MIB:.0f}" if r.get("traced") is not None else "-"
        lines.append(f"| {label(r['case'])} | {r['rss'] / MIB:.0f} | {traced} | {r['estimate'] / MIB:.0f} | "
                     f"{r['estimate'] / r['rss']:.2f} |")
    return "\n".join(lines)


def resolution(text):
    w, h = text.lower().split("x")
    return int(w), int(h)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--triangles", type=int, default=1_000_000)
    p.add_argument("--resolution", type=resolution, default=(1920, 1080))
    p.add_argument("--only", nargs="+", default=None, help="cases to run (default: all)")
    p.add_argument("--no-trace", action="store_true", help="skip the tracemalloc runs (half the time)")
    p.add_argument("--json", default=None, help="also write the rows to this JSON file")
    p.add_argument("--markdown", action="store_true", help="also print the table as Markdown (docs/memory.md)")
    p.add_argument("--profile", action="store_true",
                   help="print the largest arrays alive at each case's traced peak (instead of the table)")
    p.add_argument("--top", type=int, default=15, help="--profile: how many allocating places to list")
    p.add_argument("--frames", type=int, default=6, help="--profile: frames of each allocation's traceback")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--case", help=argparse.SUPPRESS)
    p.add_argument("--mode", default="rss", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:
        child(args)
        return
    cases = args.only or ([f"render:{t}:{ss}" for ss in (1, 2) for t in TECHNIQUES]
                          + ["cube:none", "cube:shadow_map", "grid", "grid+png", "sheet"])
    w, h = args.resolution
    print(f"machine: {machine()}")
    print(f"scene: {scene(args.triangles, w, h).triangle_count} triangles, 2 lights (point, spot), {w}x{h}")
    print(f"{'case':26s} {'RSS MiB':>9s} {'traced MiB':>10s} {'estimate MiB':>12s} {'est/RSS':>8s} {'s':>6s}")
    if args.profile:
        for case in cases:
            r = run_case(case, "profile", args)
            print(f"\n{case}: " + (r.get("error") or r["text"]), flush=True)
        return
    rows = []
    for case in cases:
        r = run_case(case, "rss", args)
        t = {} if args.no_trace else run_case(case, "traced", args)
        if "error" in r:
            print(f"{case:26s} failed: {r['error']}")
            continue
        row = {"case": case, "rss": r["bytes"], "traced": t.get("bytes"), "estimate": r["estimate"],
               "seconds": r["seconds"]}
        rows.append(row)
        traced = f"{row['traced'] / MIB:10.0f}" if row["traced"] is not None else f"{'-':>10s}"
        print(f"{case:26s} {row['rss'] / MIB:9.0f} {traced} {row['estimate'] / MIB:12.0f} "
              f"{row['estimate'] / row['rss']:8.2f} {row['seconds']:6.1f}", flush=True)
    if args.markdown:
        print()
        print(markdown(rows))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"machine": machine(), "triangles": args.triangles, "resolution": [w, h], "rows": rows}, f,
                      indent=1)


if __name__ == "__main__":
    main()
