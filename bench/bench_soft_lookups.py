"""PCSS's per-map steps alone, this tree against another: the order depths and pyramid, and the lookups.

For each PCSS light of bench_soft.py (spot, sun, area, point; 2048^2 maps, the bench scene),
one call of each tree on one thread records the inputs of its maps' steps: each map's drawn
z-buffer and window, and each block's arguments to ``soft_lookup`` with its S.  Then the two
trees' steps are timed interleaved (old, new, old, new) on one thread, from those inputs:

- ``faces``: ``order_depths`` and ``DepthPyramid`` of every drawn map of the light;
- ``lookups``: ``soft_lookup`` of every block, each S checked against the recorded one.

Prints the thread CPU time (``time.thread_time``) best / median of ``--rounds`` and the ratios
new / old: on a loaded machine the steadier figure for these steps than a whole light's time.
The trees' S must be the same (asserted).

    .venv/bin/python bench/bench_soft_lookups.py OLD_TREE [--rounds 10] [--only spot,point]
"""

import argparse
import importlib
import os
import statistics
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

import numpy as np  # noqa: E402
from bench_revisions import load_core  # noqa: E402
from bench_soft import PCSS_LIGHTS, package_scene, pcss_lights  # noqa: E402

import core  # noqa: E402


def recorded(pkg, name):
    """(the light's S, its maps' (z, window, dtype, map), its blocks' soft_lookup arguments and S,
    the tree's pcss module) from one call of ``pkg`` on one thread."""
    base = package_scene(pkg)
    r = pkg.Renderer(base, threads=1)
    one = pkg.Scene(base.meshes, base.materials, [pcss_lights(pkg, base)[name]], base.camera)
    state = pkg.shadows.ShadowState(one, r.base_geometry, r.surface(), threads=1)
    pcss = importlib.import_module(pkg.__name__ + ".shadows.pcss")
    faces, lookups = [], []
    order_depths, soft_lookup = pcss.order_depths, pcss.soft_lookup

    def recording_depths(m, dtype, **options):      # (window=, and tiles= where the tree has it)
        faces.append((m.z_ndc.copy(), options, dtype, m))
        return order_depths(m, dtype, **options)

    def recording_lookup(block, soft, ids, scale, stored, pyramid, world_scale=None, record=None):
        out = soft_lookup(block, soft, ids, scale, stored, pyramid, world_scale, record)
        lookups.append((len(faces) - 1, block, soft, ids, scale, world_scale, out))
        return out
    pcss.order_depths, pcss.soft_lookup = recording_depths, recording_lookup
    try:
        s = pkg.shadows.compute("shadow_map", one, r.base_geometry, r.surface(), {"shadow_filter": "pcss"},
                                state=state)
    finally:
        pcss.order_depths, pcss.soft_lookup = order_depths, soft_lookup
    return s, faces, lookups, pcss


def built(faces, pcss):
    """Every map's (order depths, pyramid), from its recorded z-buffer."""
    out = []
    for z, options, dtype, m in faces:
        m.z_ndc = z
        stored = pcss.order_depths(m, dtype, **options)
        out.append((stored, pcss.DepthPyramid(stored, m.resolution, options.get("window"))))
    return out


def looked_up(lookups, maps, pcss):
    for face, block, soft, ids, scale, world_scale, out in lookups:
        stored, pyramid = maps[face]
        s = pcss.soft_lookup(block, soft, ids, scale, stored, pyramid, world_scale)
        assert np.array_equal(s, out), "a block's S differs from its recorded S"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old_tree")
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--only", default=",".join(PCSS_LIGHTS), help="comma-separated: " + ", ".join(PCSS_LIGHTS))
    args = ap.parse_args(argv)
    old = load_core(args.old_tree, "core_against")
    importlib.import_module("core_against.primitives")
    print(f"load average {', '.join(f'{x:.1f}' for x in os.getloadavg())}; one thread, thread CPU, "
          f"best / median of {args.rounds} interleaved rounds")
    for name in args.only.split(","):
        trees = {tree: recorded(pkg, name) for tree, pkg in (("old", old), ("new", core))}
        assert np.array_equal(trees["old"][0], trees["new"][0]), f"{name}: S differs between the trees"
        maps = {tree: built(faces, pcss) for tree, (_, faces, _, pcss) in trees.items()}
        times = {(tree, step): [] for tree in trees for step in ("faces", "lookups")}
        for _ in range(args.rounds):
            for tree, (_, faces, lookups, pcss) in trees.items():
                t = time.thread_time()
                built(faces, pcss)
                times[tree, "faces"].append(time.thread_time() - t)
                t = time.thread_time()
                looked_up(lookups, maps[tree], pcss)
                times[tree, "lookups"].append(time.thread_time() - t)
        parts = []
        for step in ("faces", "lookups"):
            o, n = times["old", step], times["new", step]
            parts.append(f"{step}: old {1000 * min(o):.1f} / {1000 * statistics.median(o):.1f} ms, new "
                         f"{1000 * min(n):.1f} / {1000 * statistics.median(n):.1f} ms, new / old "
                         f"{min(n) / min(o):.2f} (best) {statistics.median(n) / statistics.median(o):.2f} (median)")
        print(f"  {name:<6s} S the same;  " + ";  ".join(parts), flush=True)


if __name__ == "__main__":
    main()
