"""Soft shadow-map speed: PCSS and size-scaled PCF per light (prints figures; not a timed test).

Target (issue 11): PCSS with a 2048^2 map at most 0.4 s per light at 960x540,
on the scene of bench_render.py (16 spheres on a ground, 200k triangles)
with its lights given a size: the point light a radius of 0.3, the spot a
radius of 0.3, a sun of 10 degrees and a 1.6 m square area light.  Each row
is the median wall time of ``core.shadows.compute`` for that one light (the
shared preparation warmed, as a Renderer keeps it), with the process's CPU
time per call beside it (on a loaded machine the CPU time is the steadier
figure), and the hard map's time for comparison.

    .venv/bin/python bench/bench_soft_maps.py [--repeat 3] [--triangles 200000]
"""

import argparse
import os
import platform
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

import numpy as np  # noqa: E402
from bench_render import scene as render_scene  # noqa: E402
from report import median_timed  # noqa: E402

import core  # noqa: E402
from core.shadows import ShadowState  # noqa: E402

TARGET = 0.4


def timed(technique, scene, state, options, repeat):
    """Median wall and CPU seconds of core.shadows.compute over ``repeat`` calls (after one warm-up)."""
    return median_timed(lambda: core.shadows.compute(technique, scene, state.geometry, state.surface, options,
                                                     state=state), repeat)

def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--triangles", type=int, default=200_000)
    ap.add_argument("--width", type=int, default=960)
    ap.add_argument("--height", type=int, default=540)
    args = ap.parse_args()

    base = render_scene(args.triangles, args.width, args.height)
    point, spot = base.lights
    lights = [
        ("spot r=0.3 (perspective)", core.SpotLight(spot.position, spot.direction, cutoff_deg=spot.cutoff_deg,
                                                     radius=0.3, name="spot")),
        ("sun 10 deg (orthographic)", core.DirectionalLight((0.4, 0.5, -1.0), angle_deg=10.0, name="sun")),
        ("area 1.6 m square (perspective)", core.AreaLight((0.0, 0.0, 4.0), (0.0, 0.0, -1.0), size=1.6,
                                                           name="area")),
        ("point r=0.3 (cube map, 6 faces)", core.PointLight(point.position, radius=0.3, name="point")),
    ]
    print(f"python {platform.python_version()}, numpy {np.__version__}, {os.cpu_count()} cores")
    r = core.Renderer(base)
    geometry, surface = r.base_geometry, r.surface()
    print(f"scene: {base.triangle_count} triangles, {args.width}x{args.height}, {surface.count} covered samples; "
          f"median of {args.repeat}; 2048^2 maps; wall (CPU) per light")
    for label, light in lights:
        one = core.Scene(base.meshes, base.materials, [light], base.camera)
        state = ShadowState(one, geometry, surface)
        state.reach()
        state.closed_orientation()
        reached = int(state.reach()[0].sum())
        hard = timed("shadow_map", one, state, {"shadow_filter": "pcf"}, args.repeat)
        cells = [f"{label:<34s} {reached:7d} samples  pcf (hard) {hard[0] * 1000:6.0f} ({hard[1] * 1000:5.0f}) ms"]
        for name in ("pcf_sized", "pcss"):
            wall, cpu = timed("shadow_map", one, state, {"shadow_filter": name}, args.repeat)
            mark = f" [target <= {TARGET} s: {'ok' if wall <= TARGET else 'MISSED'}]" if name == "pcss" else ""
            cells.append(f"{name} {wall * 1000:6.0f} ({cpu * 1000:5.0f}) ms{mark}")
        print("  ".join(cells))


if __name__ == "__main__":
    main()
