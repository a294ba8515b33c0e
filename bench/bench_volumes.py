"""Stencil shadow volume speed: prints figures and records them in docs/benchmarks.md (not a timed test).

Target (issue 3): shadow volumes add at most 1.0 s at 960x540 with a
200k-triangle scene and 2 lights.  Timed here is the shadow technique alone
(``core.shadows.compute("shadow_volume", ...)``) on a camera pass that is
already done, median of 5, for the default ``volume_mode="auto"`` (z-pass
where the camera is outside every volume) and for z-pass and z-fail forced;
then the camera inside a volume (auto picks z-fail for that mesh only).
Scenes: bench_render's 16 spheres on a ground plane, and the demo scene at
detail 10.

Lights with a size (issue 11, target: K = 8 at most 8x the hard volumes'
time): the spheres lit by a point light of radius 0.3 and a sun of angle 5
degrees, then by a 1 m square area light and the sun, each against the same
scene with the hard lights at their centres (radius 0, angle 0, a point
light at the area light's centre), ``volume_light_samples`` = 8; medians of
3, wall and CPU (process) time, since the machine may be loaded.

    .venv/bin/python bench/bench_volumes.py [--no-record] [--soft-only]
"""

import argparse
import os
import platform
import sys
import warnings

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

import numpy as np  # noqa: E402
from bench_render import median_time  # noqa: E402
from bench_render import scene as spheres_scene  # noqa: E402
from report import median_timed, record  # noqa: E402

import core  # noqa: E402
from core import raster  # noqa: E402
from core import shadows as shadow_techniques  # noqa: E402
from core.demo import demo_scene  # noqa: E402
from core.render import Renderer  # noqa: E402
from core.shadows import volume  # noqa: E402


def fragment_count(r, mode):
    surf, g = r.surface(), r.base_geometry
    box = volume.z_pass_region(g, surf.clip_from_world, volume.DEFAULT_DEPTH_EPSILON * g.scale)
    topo = r.shadow_state().topology()
    tris = frags = 0
    for light in r.scene.lights:
        vol = volume.light_volume(g, light, surf.clip_from_world, surf.camera, mode, topo=topo, z_pass_box=box)
        tris += len(vol.clip)
        frags += sum(len(f.pixel) for f in raster.fragments(vol.clip, surf.width, surf.height, clip_far=False))
    return tris, frags


def report(name, s):
    """Print the figures of scene ``s``; return them as (figure, measured, target) rows."""
    r = Renderer(s)
    surf, g = r.surface(), r.base_geometry
    state = r.shadow_state()
    state.topology()
    t_topo = r.timings.seconds["topology"]
    print(f"{name}: {s.triangle_count} triangles, {len(s.lights)} lights, "
          f"{surf.width}x{surf.height}; edge adjacency (once per render, kept): {t_topo:.3f} s")
    rows = [(f"{name}: edge adjacency, once per render (kept)", f"{t_topo:.3f} s", None)]
    for mode in ("auto", "z_pass", "z_fail"):
        opts = {"volume_mode": mode}
        t = median_time(lambda opts=opts: shadow_techniques.compute("shadow_volume", s, g, surf, opts, state=state))
        z_fail = volume.stencil_counts(s, g, surf, opts, topo=state.topology()).z_fail
        tris, frags = fragment_count(r, mode)
        target = " (target 1.0 s)" if mode == "auto" else ""
        print(f"  {mode:7s} {t:.3f} s{target}; meshes counted with z-fail per light: {z_fail.sum(axis=1).tolist()}; "
              f"{tris} volume triangles, {frags / 1e6:.2f} M fragments")
        rows.append((f"{name}, {s.triangle_count / 1000:.0f}k triangles: `{mode}`",
                     f"{t:.3f} s ({tris} volume triangles, {frags / 1e6:.2f} M fragments; "
                     f"meshes with z-fail per light {z_fail.sum(axis=1).tolist()})",
                     "1.0 s" if mode == "auto" else None))
    return rows


def soft_cases():
    """(label, sized lights, the hard lights of their centres) of the sized-light volume figures."""
    return [("point r 0.3 + sun 5 deg",
             [core.PointLight((3, -3, 5), intensity=30, radius=0.3, name="point"),
              core.DirectionalLight((-0.4, 0.3, -0.85), intensity=2, angle_deg=5.0, name="sun")],
             [core.PointLight((3, -3, 5), intensity=30, name="point"),
              core.DirectionalLight((-0.4, 0.3, -0.85), intensity=2, name="sun")]),
            ("square area 1 m + sun 5 deg",
             [core.AreaLight((3, -3, 5), (-0.5, 0.5, -0.7), size=1.0, intensity=30, name="area"),
              core.DirectionalLight((-0.4, 0.3, -0.85), intensity=2, angle_deg=5.0, name="sun")],
             [core.PointLight((3, -3, 5), intensity=30, name="area"),
              core.DirectionalLight((-0.4, 0.3, -0.85), intensity=2, name="sun")])]


def soft_report(k=8):
    """Sized lights as K averaged hard volumes against the hard volumes of their centres; rows as report()."""
    base = spheres_scene(200_000, 960, 540)
    cases = soft_cases()
    rows = []
    for name, sized, hard in cases:
        times = {}
        for what, lights in (("hard", hard), ("sized", sized)):
            s = core.Scene(base.meshes, base.materials, lights, base.camera)
            r = Renderer(s, shadow_options={"volume_light_samples": k})
            surf, g, state = r.surface(), r.base_geometry, r.shadow_state()
            state.topology()
            opts = {"volume_light_samples": k}
            times[what] = median_timed(lambda s=s, g=g, surf=surf, state=state, opts=opts: shadow_techniques.compute(
                "shadow_volume", s, g, surf, opts, state=state), 3)
        (hw, hc), (sw, sc) = times["hard"], times["sized"]
        print(f"  {name}: hard {hw:.3f} s (CPU {hc:.3f} s), K = {k}: {sw:.3f} s (CPU {sc:.3f} s); "
              f"ratio {sw / hw:.2f} wall, {sc / hc:.2f} CPU (target <= {k})")
        rows.append((f"{name}, K = {k} against the hard volumes of the centres",
                     f"{sw / hw:.2f}x wall ({sw:.3f} s vs {hw:.3f} s), {sc / hc:.2f}x CPU", f"{k}x"))
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-record", action="store_true", help="only print; leave docs/benchmarks.md as it is")
    parser.add_argument("--soft-only", action="store_true", help="only the lights with a size (K = 8)")
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore", volume.ShadowVolumeWarning)   # the open ground planes
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"numpy {np.__version__}")
    print("16 spheres on a plane, 200k triangles, 960x540: lights with a size, 8 hard volumes each")
    soft = soft_report()
    if not args.no_record:
        record("volumes_soft", soft, title="Shadow volumes of lights with a size",
               note="The shadow technique alone on a finished camera pass (topology built), 960x540, "
                    "200k triangles, 2 lights; medians of 3, wall and CPU time.", script="bench_volumes.py")
    if args.soft_only:
        return
    rows = report("16 spheres on a plane (bench_render)", spheres_scene(200_000, 960, 540))
    rows += report("demo scene, detail 10", demo_scene(960, 540, detail=10))
    # The camera inside a volume: just behind the corner sphere, in its shadow from a low light.
    s = spheres_scene(200_000, 960, 540)
    light = core.PointLight((-5.0, -5.0, 1.5), intensity=30, name="low")
    cam = core.Camera.look_at((-1.1, -1.1, 0.5), (2.0, 2.0, 0.0), fov_deg=60, width=960, height=540, near=0.05,
                              far=100)
    rows += report("camera in the corner sphere's shadow", core.Scene(s.meshes, s.materials, [light, s.lights[1]], cam))
    if not args.no_record:
        record("volumes", rows, note="The shadow technique alone on a finished camera pass, 960x540, 2 lights; "
               "medians of 5.", script="bench_volumes.py")


if __name__ == "__main__":
    main()
