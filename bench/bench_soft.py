"""Soft-shadow speed: the three figures of issue 11 beside their targets (prints; not a timed test).

On the benchmark scene of bench_render.py (16 spheres on a ground, 200k
triangles, 960x540), the shadow technique alone on a finished camera pass
(``core.shadows.compute`` with the state a Renderer keeps: reach, topology,
closed meshes and the Embree scene built), median of ``--repeat`` calls after
one warm-up, wall time and the process's CPU time (all threads):

1. ray-traced soft shadows, 16 rays per sample, two sized lights (the
   scene's point and spot light given a radius of 0.3): at most 1.0 s;
2. PCSS with a 2048^2 map, per light (a spot of radius 0.3, a sun of 10
   degrees, a 1.6 m square area light, a point light of radius 0.3 in a
   cube map of 6 x 2048^2): at most 0.4 s per light;
3. shadow volumes with K = 8 light points against the hard volumes of the
   lights' centres (a point light of radius 0.3 and a sun of 5 degrees; a
   1 m square area light and the sun): at most 8x the hard volumes' time.

``--threads`` is the Renderer's thread count (default 0: every core, as a
Renderer runs); S does not depend on it.  On a loaded machine the CPU time is
the steadier figure; on a quiet one the wall time is the one the targets mean.

``--against OLD_TREE`` times PCSS alone, this tree's ``core`` against
``OLD_TREE``'s loaded beside it, interleaved (the steadier comparison on a
loaded machine), and says whether S is the same.

``--steps`` prints, under each PCSS light, the wall time of its steps (the
fit and casters, the samples' blocks, the tiles, the map's drawing, its
depths and pyramid, the lookups; the rest is the reach and the samples).

    .venv/bin/python bench/bench_soft.py [--repeat 3] [--threads 0] [--only rays,pcss,volumes] [--steps]
    .venv/bin/python bench/bench_soft.py --against OLD_TREE [--repeat 5] [--threads 1]
"""

import argparse
import os
import platform
import statistics
import sys
import warnings

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

import bench_render  # noqa: E402
import numpy as np  # noqa: E402
from bench_render import scene as render_scene  # noqa: E402
from bench_volumes import soft_cases  # noqa: E402
from report import median_timed, run_timed  # noqa: E402

import core  # noqa: E402
from core import threads as thread_pool  # noqa: E402
from core.shadows import ShadowState, raytrace, volume  # noqa: E402


def line(label, wall, cpu, target, unit="s"):
    ok = "ok" if wall <= target else "MISSED"
    ok_cpu = "ok" if cpu <= target else "over"
    print(f"  {label:<44s} wall {wall:7.3f} {unit}  CPU {cpu:7.3f} {unit}   target <= {target:g} {unit}: "
          f"wall {ok}, CPU {ok_cpu}")


class Bench:
    def __init__(self, base, n_threads):
        self.base, self.threads = base, n_threads
        self.renderer = core.Renderer(base, threads=n_threads)
        self.geometry, self.surface = self.renderer.base_geometry, self.renderer.surface()

    def state(self, lights, embree=False):
        one = core.Scene(self.base.meshes, self.base.materials, lights, self.base.camera)
        state = ShadowState(one, self.geometry, self.surface, threads=self.threads)
        state.reach()
        state.closed_orientation()
        state.topology()
        if embree:
            state.embree()
        return one, state

    def caller(self, technique, lights, options, embree=False):
        """(the call of ``technique`` for ``lights`` alone, its ShadowState)."""
        one, state = self.state(lights, embree)

        def call():
            return core.shadows.compute(technique, one, self.geometry, self.surface, options, state=state)
        return call, state

    def run(self, technique, lights, options, repeat, embree=False, steps=False):
        call, state = self.caller(technique, lights, options, embree)
        figures = median_timed(call, repeat)
        if steps:                 # one more call, its steps' wall times (the technique's StageTimes)
            state.timings.clear()
            _, w, _ = run_timed(call)
            split = {k: v for k, v in state.timings.seconds.items() if "summed over" not in k}
            split["other (reach, samples, set-up)"] = w - sum(split.values())
            print("    steps, wall: " + ", ".join(f"{k} {v * 1000:.0f} ms" for k, v in split.items()))
            inside = {k: v for k, v in state.timings.seconds.items() if "summed over" in k}
            if inside:        # a cube map's faces side by side: the steps within, each thread's wall summed
                print("      within the faces side by side, summed over the threads: "
                      + ", ".join(f"{k.split(': ')[1].split(',')[0]} {v * 1000:.0f} ms" for k, v in inside.items()))
        return figures


def rays(b, repeat):
    point, spot = b.base.lights
    lights = [core.PointLight(point.position, intensity=point.intensity, radius=0.3, name="point"),
              core.SpotLight(spot.position, spot.direction, intensity=spot.intensity, exponent=spot.exponent,
                             cutoff_deg=spot.cutoff_deg, radius=0.3, name="spot")]
    print("1. ray-traced soft shadows, 16 rays per sample, point r 0.3 + spot r 0.3")
    if not raytrace.has_embree():
        print(f"  skipped: {raytrace.embree_unavailable_reason()}")
        return
    hard = b.run("raytraced", [core.PointLight(point.position, name="point"), spot], {}, repeat, embree=True)
    wall, cpu = b.run("raytraced", lights, {"soft_shadow_rays": 16}, repeat, embree=True)
    line("both lights, 16 rays per sample", wall, cpu, 1.0)
    print(f"  (hard rays, the same lights of radius 0: wall {hard[0]:.3f} s, CPU {hard[1]:.3f} s)")


def pcss(b, repeat, steps=False):
    labels = {"spot": "spot r 0.3 (perspective)", "sun": "sun 10 deg (orthographic)",
              "area": "area 1.6 m square (perspective)", "point": "point r 0.3 (cube map, 6 faces)"}
    print("2. PCSS, 2048^2 maps, one light at a time")
    for name, light in pcss_lights(core, b.base).items():
        wall, cpu = b.run("shadow_map", [light], {"shadow_filter": "pcss"}, repeat, steps=steps)
        line(labels[name], wall, cpu, 0.4)


PCSS_LIGHTS = ("spot", "sun", "area", "point")


def package_scene(pkg):
    """bench_render's scene (200k triangles, 960x540) made of the classes of the package ``pkg`` (this
    tree's ``core``, or another tree's loaded beside it)."""
    saved = bench_render.core, bench_render.primitives
    bench_render.core, bench_render.primitives = pkg, pkg.primitives
    try:
        return bench_render.scene(200_000, 960, 540)
    finally:
        bench_render.core, bench_render.primitives = saved


def pcss_lights(pkg, base):
    """The four PCSS lights of :func:`pcss` made by the package ``pkg`` (a ``core``), by name."""
    point, spot = base.lights
    return {"spot": pkg.SpotLight(spot.position, spot.direction, cutoff_deg=spot.cutoff_deg, radius=0.3, name="spot"),
            "sun": pkg.DirectionalLight((0.4, 0.5, -1.0), angle_deg=10.0, name="sun"),
            "area": pkg.AreaLight((0.0, 0.0, 4.0), (0.0, 0.0, -1.0), size=1.6, name="area"),
            "point": pkg.PointLight(point.position, radius=0.3, name="point")}


def pcss_against(old_tree, repeat, n_threads):
    """PCSS per light, this tree against ``old_tree``'s ``core`` loaded beside it (bench_revisions'
    loader), interleaved old, new, old, new in one process so both see the same load; the same S
    is asserted; best and median wall and CPU of each."""
    import importlib

    from bench_revisions import load_core
    old = load_core(old_tree, "core_against")
    importlib.import_module("core_against.primitives")
    runs = {}
    for name, pkg in (("old", old), ("new", core)):
        base = package_scene(pkg)
        r = pkg.Renderer(base, threads=n_threads)
        geometry, surface = r.base_geometry, r.surface()
        for ln, light in pcss_lights(pkg, base).items():
            one = pkg.Scene(base.meshes, base.materials, [light], base.camera)
            state = pkg.shadows.ShadowState(one, geometry, surface, threads=n_threads)
            state.reach()
            state.closed_orientation()
            state.topology()
            runs[name, ln] = (lambda pkg=pkg, one=one, g=geometry, sf=surface, st=state:
                              pkg.shadows.compute("shadow_map", one, g, sf, {"shadow_filter": "pcss"}, state=st))
    print(f"2. PCSS, 2048^2 maps, against {old_tree}: interleaved, {repeat} rounds after one warm-up each")
    for ln in PCSS_LIGHTS:
        a, b = runs["old", ln](), runs["new", ln]()
        same = np.array_equal(a, b)
        times = {"old": ([], []), "new": ([], [])}
        for _ in range(repeat):
            for name in ("old", "new"):
                _, w, c = run_timed(runs[name, ln])
                times[name][0].append(w)
                times[name][1].append(c)
        (ow, oc), (nw, nc) = times["old"], times["new"]
        print(f"  {ln:<6s} old: wall {min(ow):.3f} / {statistics.median(ow):.3f} s, CPU {min(oc):.3f} / "
              f"{statistics.median(oc):.3f} s;  new: wall {min(nw):.3f} / {statistics.median(nw):.3f} s, "
              f"CPU {min(nc):.3f} / {statistics.median(nc):.3f} s (best / median);  CPU new / old "
              f"{min(nc) / min(oc):.2f};  S {'the same' if same else 'DIFFERS'}")


def volumes(b, repeat, k=8):
    print(f"3. shadow volumes, K = {k} points per sized light, against the hard volumes of the centres")
    cases = soft_cases()                     # the same lights as bench_volumes.py's figures
    opts = {"volume_light_samples": k}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", volume.ShadowVolumeWarning)      # the open ground plane
        for name, sized, hard in cases:
            # Interleaved, hard then sized, and the ratio the median of each pair's: this machine's
            # speed drifts by tens of percent within a minute, which the medians of two separate
            # series turned into ratios from 4.7x to 8.7x for the same trees.
            calls = [b.caller("shadow_volume", lights, opts)[0] for lights in (hard, sized)]
            for call in calls:
                call()                                          # warm-up
            pairs = [tuple(run_timed(call)[1:] for call in calls) for _ in range(max(repeat, 5))]
            hw, hc = (statistics.median(p[0][j] for p in pairs) for j in (0, 1))
            sw, sc = (statistics.median(p[1][j] for p in pairs) for j in (0, 1))
            print(f"  {name:<44s} hard: wall {hw:.3f} s, CPU {hc:.3f} s; K = {k}: wall {sw:.3f} s, CPU {sc:.3f} s")
            ratio_w, ratio_c = (statistics.median(p[1][j] / p[0][j] for p in pairs) for j in (0, 1))
            print(f"  {'':<44s} ratio: wall {ratio_w:.2f}x, CPU {ratio_c:.2f}x   target <= {k}x: "
                  f"wall {'ok' if ratio_w <= k else 'MISSED'}, CPU {'ok' if ratio_c <= k else 'over'} "
                  f"(medians of {len(pairs)} interleaved pairs)")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--threads", type=int, default=0, help="the Renderer's threads (0: every core)")
    ap.add_argument("--only", default="rays,pcss,volumes", help="comma-separated: rays, pcss, volumes")
    ap.add_argument("--steps", action="store_true", help="PCSS: print each light's split into steps (wall)")
    ap.add_argument("--against", metavar="OLD_TREE", help="PCSS only: this tree against another tree's core, "
                    "interleaved in one process")
    args = ap.parse_args(argv)
    n_threads = thread_pool.resolve(args.threads)
    print(f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}; "
          f"{n_threads} thread(s); load average {', '.join(f'{x:.1f}' for x in os.getloadavg())}")
    if args.against:
        pcss_against(args.against, args.repeat, n_threads)
        return
    base = render_scene(200_000, 960, 540)
    b = Bench(base, n_threads)
    print(f"scene: {base.triangle_count} triangles, 960x540, {b.surface.count} covered samples; "
          f"the shadow technique alone, median of {args.repeat}")
    parts = {"rays": rays, "pcss": lambda b, repeat: pcss(b, repeat, args.steps), "volumes": volumes}
    for name in args.only.split(","):
        parts[name.strip()](b, args.repeat)


if __name__ == "__main__":
    main()
