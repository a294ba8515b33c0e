"""PCSS's set-up per light, step by step: CPU time on one thread, this tree against another (prints).

The steps of a PCSS light (bench_soft.py's four lights, 2048^2 maps, the
960x540 frame of bench_render.py's 200k-triangle scene) that come before
its map is drawn: the samples the light reaches (``reached_samples``), the
fit (``light_maps``: the maps, the soft filter, the depth range, the
bias), the casters (``world_casters``), the samples' blocks
(``LightMaps.soft_block``) and the tiles their regions reach
(``pcss.region_tiles``).  Each step is timed with ``time.thread_time`` in
the caller's thread with one render thread (no pool), so the figure is the
step's CPU time whatever else the machine runs; the two trees are timed
interleaved (old, new, old, new ...) and their medians compared.  The
tiles and the blocks' texel coordinates of both trees are checked to be
the same.

    .venv/bin/python bench/bench_soft_setup.py --against OLD_TREE [--repeat 5]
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
from bench_revisions import load_core  # noqa: E402
from bench_soft import PCSS_LIGHTS, package_scene, pcss_lights  # noqa: E402

import core  # noqa: E402

STEPS = ("samples", "fit", "casters", "blocks", "tiles")


def cases(pkg):
    """{light name: callable() -> {step: (CPU seconds, result)}} for the package ``pkg`` (a core)."""
    base = package_scene(pkg)
    renderer = pkg.Renderer(base, threads=1)
    geometry, surface = renderer.base_geometry, renderer.surface()
    sm, pcss = pkg.shadows.shadow_map, pkg.shadows.pcss
    tile = pkg.shadows.sparse_maps.TILE
    out = {}
    for name, light in pcss_lights(pkg, base).items():
        scene = pkg.Scene(base.meshes, base.materials, [light], base.camera)
        state = pkg.shadows.ShadowState(scene, geometry, surface, threads=1)
        opts = pkg.shadows.validated_options({"shadow_filter": "pcss"})
        cutoff = opts["terminator_offset"]
        reached, smooth = state.reach(cutoff)[0], state.smooth()
        orientation = state.closed_orientation()
        map_opts = sm.read_options(opts)

        def run(light=light, reached=reached, smooth=smooth, orientation=orientation, map_opts=map_opts,
                cutoff=cutoff):
            times = {}

            def timed(step, fn):
                t = time.thread_time()
                result = fn()
                times[step] = time.thread_time() - t
                return result
            with pkg.threads.using(1):
                samples = timed("samples", lambda: pkg.shadows.reached_samples(surface, reached, smooth, light,
                                                                              cutoff, 1))
                lm = timed("fit", lambda: sm.light_maps(light, geometry, samples.position, samples.normal, map_opts))
                sm.set_sample_ids(lm, samples, surface.count)
                offsets = getattr(lm, "caster_offsets", None)        # (a tree before the shared offsets: none)
                timed("casters", lambda: sm.world_casters(geometry, light, orientation, None,
                                                          *(() if offsets is None else (offsets,))))
                per_map = list(lm.per_map())
                dtype = np.float32
                blocks = timed("blocks", lambda: [[(sel, lm.soft_block(m, sel, 1.0, dtype))
                                                   for sel in lm.soft_blocks(sel_all, 2)] for m, sel_all in per_map])
                tiles = timed("tiles", lambda: [pcss.region_tiles(m.resolution, [(blk, sm._pick(lm.soft.scale, sel))
                                                                                 for sel, blk in bl], tile, True)
                                                for (m, _), bl in zip(per_map, blocks)])
            u = np.concatenate([blk.u for bl in blocks for _, blk in bl])
            masks = [None if t is None else t.mask for t in tiles]
            return times, (u, masks)
        out[name] = run
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", metavar="OLD_TREE", required=True, help="the tree to compare with")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    print(f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}; "
          f"load average {', '.join(f'{x:.1f}' for x in os.getloadavg())}")
    old = load_core(args.against, "core_setup_against")
    importlib.import_module("core_setup_against.primitives")
    runs = {"old": cases(old), "new": cases(core)}
    print(f"PCSS set-up per light, CPU on one thread (ms), median of {args.repeat} interleaved rounds after a warm-up; "
          f"new against {args.against}")
    print(f"  {'light':<6s} " + " ".join(f"{s:>16s}" for s in STEPS) + f" {'sum':>17s}")
    for name in PCSS_LIGHTS:
        (_, a), (_, b) = runs["old"][name](), runs["new"][name]()
        same = np.array_equal(a[0], b[0]) and all(
            (x is None and y is None) or (x is not None and y is not None and np.array_equal(x, y))
            for x, y in zip(a[1], b[1]))
        times = {"old": [], "new": []}
        for _ in range(args.repeat):
            for tree in ("old", "new"):
                times[tree].append(runs[tree][name]()[0])
        med = {tree: {s: statistics.median(t[s] for t in times[tree]) * 1000 for s in STEPS} for tree in times}
        cells = [f"{med['old'][s]:5.1f} -> {med['new'][s]:5.1f}" for s in STEPS]
        total_old, total_new = sum(med["old"].values()), sum(med["new"].values())
        print(f"  {name:<6s} " + " ".join(f"{c:>16s}" for c in cells)
              + f" {total_old:6.1f} -> {total_new:5.1f} ({total_new / total_old:.2f}x);  "
              f"texels and tiles {'the same' if same else 'DIFFER'}")


if __name__ == "__main__":
    main()
