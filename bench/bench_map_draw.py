"""Shadow-map drawing alone: the depth-only z-buffers of the PCSS lights' maps (prints; not a timed test).

The maps are those of bench_soft.py's four PCSS lights (2048^2, the bench_render
scene, 196k triangles): each light's shadow is computed once, and every map
its draw is asked for (``DepthMap.draw``: the light's casters in clip space,
the tiles the soft lookups read) is kept.  Then each map is drawn again with
``shadow_map.rasterize_depth`` alone, ``--repeat`` times after a warm-up, into
a buffer whose drawn rows are cleared as the soft filter clears them:

- on one thread, the CPU time of the calling thread (the steadier figure on a
  loaded machine); fragments and spans (rows that hold a pixel centre) per map beside it, and the time per
  fragment, set-up included;
- on two threads (``--threads 2``, bands of rows side by side), wall time and
  the process's CPU time.

``--against OLD_TREE`` draws the same maps with OLD_TREE's ``core`` too
(bench_revisions' loader), interleaved old, new, old, new in one process, and
says whether every drawn texel holds the same bits.

    .venv/bin/python bench/bench_map_draw.py [--repeat 7] [--threads 1] [--against OLD_TREE]
"""

import argparse
import importlib
import os
import platform
import statistics
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

import numpy as np  # noqa: E402
from bench_render import scene as render_scene  # noqa: E402
from bench_soft import Bench, pcss_lights  # noqa: E402

import core  # noqa: E402
from core import raster  # noqa: E402
from core.shadows import shadow_map  # noqa: E402


def captured_maps():
    """[(light, map name, clip (V, 4), triangles (F, 3), tile mask, tile size, resolution)] of the four lights."""
    base = render_scene(200_000, 960, 540)
    b = Bench(base, 1)
    maps, draw = [], shadow_map.DepthMap.draw
    light_name = [None]

    def keep(self, casters, depth, at=None, progress=None):
        if isinstance(at, raster.Tiles) and casters.alpha is None and len(casters.corners) == 0:
            maps.append((light_name[0], self.name, raster.blocked_product(casters.vertices, self.clip_from_space.T),
                         casters.triangles, at.mask.copy(), at.size, self.resolution))
        return draw(self, casters, depth, at, progress)
    shadow_map.DepthMap.draw = keep
    try:
        for name, light in pcss_lights(core, base).items():
            light_name[0] = name
            call, _ = b.caller("shadow_map", [light], {"shadow_filter": "pcss"})
            call()
    finally:
        shadow_map.DepthMap.draw = draw
    return maps


def drawer(pkg, item, n_threads):
    """A call drawing ``item`` with package ``pkg``'s rasterizer; returns the buffer's drawn rows."""
    sm = sys.modules[pkg.__name__ + ".shadows.shadow_map"]
    _, _, clip, triangles, mask, size, res = item
    tiles = pkg.raster.Tiles(mask, size)
    lo, hi = sm.drawn_rows(tiles, res, res * res)
    z = np.empty(res * res)

    def call():
        z[lo:hi] = np.inf
        with pkg.threads.using(n_threads):
            sm.rasterize_depth(clip, res, triangles, z, tiles)
        return z[lo:hi]
    return call


def counts(item):
    """(fragments, spans) of the depth-only draw of ``item`` with this tree's rasterizer."""
    _, _, clip, triangles, mask, size, res = item
    spans, frags, expand = [0], [0], raster._expand

    def count(t, tri_index, rows, x_lo, length, width, depth_only=False):
        spans[0] += len(length)
        frags[0] += int(length.sum())
        return expand(t, tri_index, rows, x_lo, length, width, depth_only)
    raster._expand = count
    try:
        shadow_map.rasterize_depth(clip, res, triangles, np.full(res * res, np.inf), raster.Tiles(mask, size))
    finally:
        raster._expand = expand
    return frags[0], spans[0]


def timed(call, n_threads):
    """(wall, CPU) seconds of one call: the thread's CPU on one thread, the process's on several."""
    clock = time.thread_time if n_threads == 1 else time.process_time
    w, c = time.perf_counter(), clock()
    out = call()
    return time.perf_counter() - w, clock() - c, out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--threads", type=int, default=1, help="threads of the draw (1: CPU of the calling thread)")
    ap.add_argument("--against", metavar="OLD_TREE", help="also draw with this tree's core, interleaved")
    args = ap.parse_args(argv)
    print(f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}; "
          f"{args.threads} thread(s); load average {', '.join(f'{x:.1f}' for x in os.getloadavg())}")
    pkgs = {"new": core}
    if args.against:
        from bench_revisions import load_core
        pkgs = {"old": load_core(args.against, "core_against"), "new": core}
        importlib.import_module("core_against.shadows.shadow_map")
    maps = captured_maps()
    print(f"{len(maps)} maps of the PCSS lights, each drawn {args.repeat} times after a warm-up "
          f"(median / best; CPU {'of the thread' if args.threads == 1 else 'of the process'})")
    total = {k: [0.0, 0.0] for k in pkgs}
    for item in maps:
        frags, spans = counts(item)
        calls = {k: drawer(p, item, args.threads) for k, p in pkgs.items()}
        out = {k: call() for k, call in calls.items()}                 # warm-up
        times = {k: [] for k in pkgs}
        for _ in range(args.repeat):
            for k, call in calls.items():
                w, c, _ = timed(call, args.threads)
                times[k].append((w, c))
        line = f"  {item[0]:<5s} {item[1]:<11s} {frags / 1e6:4.2f}M fragments, {spans / 1e3:4.0f}k spans:"
        for k in pkgs:
            w = statistics.median(t[0] for t in times[k])
            c = statistics.median(t[1] for t in times[k])
            total[k][0] += w
            total[k][1] += c
            line += (f"  {k}: wall {w * 1e3:5.1f} ms, CPU {c * 1e3:5.1f} / {min(t[1] for t in times[k]) * 1e3:5.1f} ms"
                     f" ({c / frags * 1e9:4.1f} ns per fragment)")
        if "old" in pkgs:
            same = np.array_equal(out["old"].view(np.int64), out["new"].view(np.int64))
            line += f";  CPU new / old {total_ratio(times):.2f}, {'the same bits' if same else 'DEPTHS DIFFER'}"
        print(line)
    for k, (w, c) in total.items():
        print(f"  all maps, {k}: wall {w:.3f} s, CPU {c:.3f} s (sums of the medians)")
    if "old" in total:
        print(f"  new / old: wall {total['new'][0] / total['old'][0]:.3f}, CPU {total['new'][1] / total['old'][1]:.3f}")


def total_ratio(times):
    return statistics.median(t[1] for t in times["new"]) / statistics.median(t[1] for t in times["old"])


if __name__ == "__main__":
    main()
