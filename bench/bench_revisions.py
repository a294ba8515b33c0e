"""Render speed of two revisions of Chiaro in one process, alternating A, B, A, B.

Timing one revision now and the other later measures the machine's mood as
much as the code: this loads both trees' ``core`` packages into one process
under different names (``core_a``, ``core_b``) and times them in turn, so
that both see the same load, the same caches and the same clock.  Only the
public API is used (``Scene``, ``Mesh``, ``Material``, the lights,
``Camera.look_at``, ``render`` and ``compare``), so any two revisions can be
compared.

Cases (the scene of ``bench/bench_render.py``: 16 UV spheres on a plane,
about 196k triangles, a point and a spot light):

- ``render <shadows>``: 960x540, Blinn-Phong, Phong shading, shadows none,
  raytraced, shadow_map, psm and shadow_volume;
- ``compare 3x3``: the lighting x shading grid at 512x512 per cell.

Each case is run once per tree to warm up (Embree, NumPy's allocator), then
``--rounds`` times per tree, A and B back to back in each round.  Prints for
each case the best and median time of A and B and the ratios B/A (below 1:
B is faster).

    python bench/bench_revisions.py OLD_TREE NEW_TREE [--rounds 7] [--json timings.json]
    python bench/bench_revisions.py OLD_TREE NEW_TREE --quick --rounds 1   # a smoke test, tiny scene
"""

from __future__ import annotations

import argparse
import gc
import importlib.util
import json
import os
import platform
import statistics
import sys
import warnings

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from report import run_timed  # noqa: E402

SHADOWS = ("none", "raytraced", "shadow_map", "psm", "shadow_volume")


def load_core(tree, name):
    """The ``core`` package of ``tree`` imported as the top-level package ``name``.

    core imports its own modules relatively, so ``name.render``,
    ``name.shadows`` and so on are that tree's modules.
    """
    init = os.path.join(os.path.abspath(tree), "core", "__init__.py")
    if not os.path.isfile(init):
        raise SystemExit(f"error: {tree!r} has no core/__init__.py; give the root of a Chiaro checkout")
    spec = importlib.util.spec_from_file_location(name, init, submodule_search_locations=[os.path.dirname(init)])
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


# --------------------------------------------------------------------------
# the scene of bench/bench_render.py, built once as arrays
# --------------------------------------------------------------------------

def uv_sphere(radius, segments, rings):
    """The closed UV sphere of core.primitives.uv_sphere (single pole vertices)."""
    theta = np.linspace(0, np.pi, rings + 1)[1:-1]
    phi = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    ring = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1).reshape(-1, 3)
    verts = np.concatenate([[[0, 0, 1]], ring, [[0, 0, -1]]]) * radius
    top, bottom = 0, len(verts) - 1
    s = np.arange(segments)

    def idx(r, k):
        return 1 + r * segments + (k % segments)

    tris = [np.stack([np.full(segments, top), idx(0, s), idx(0, s + 1)], 1)]
    for r in range(rings - 2):   # per ring, vectorized over segments
        a, b, c, d = idx(r, s), idx(r, s + 1), idx(r + 1, s), idx(r + 1, s + 1)
        tris += [np.stack([a, c, d], 1), np.stack([a, d, b], 1)]
    r = rings - 2
    tris.append(np.stack([idx(r, s), np.full(segments, bottom), idx(r, s + 1)], 1))
    return verts, np.concatenate(tris).astype(np.int64)


def plane(size, divisions):
    """The XY square of core.primitives.plane, normal +Z."""
    n = divisions + 1
    g = np.linspace(-size / 2, size / 2, n)
    x, y = np.meshgrid(g, g, indexing="xy")
    verts = np.stack([x.ravel(), y.ravel(), np.zeros(n * n)], axis=1)
    i, j = np.meshgrid(np.arange(divisions), np.arange(divisions), indexing="xy")
    a = (j * n + i).ravel()
    b, c, d = a + 1, a + n, a + n + 1
    return verts, np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)]).astype(np.int64)


def translate(x, y, z):
    m = np.eye(4)
    m[:3, 3] = (x, y, z)
    return m


def scene_arrays(triangles):
    """The meshes of bench_render.scene(triangles, ...): [(vertices, triangles, transform, material, name)]."""
    n_spheres = 16
    per = max(triangles // n_spheres, 200)
    seg = int(np.sqrt(per))
    rings = max(per // (2 * seg), 3)
    v, t = uv_sphere(0.45, seg, rings)
    rng = np.random.default_rng(0)
    meshes = []
    for i in range(n_spheres):
        x, y = (i % 4) * 1.1 - 1.65, (i // 4) * 1.1 - 1.65
        meshes.append((v, t, translate(x, y, 0.45 + 0.1 * rng.random()), i % 3, f"s{i}"))
    gv, gt = plane(10, 20)
    meshes.append((gv, gt, np.eye(4), 0, "ground"))
    return meshes


def build_scene(core, meshes, width, height):
    """bench_render's scene through ``core``'s public classes."""
    ms = [core.Mesh(v, t, transform=m, material_ids=k, name=name) for v, t, m, k, name in meshes]
    mats = [core.Material("a", diffuse=(0.7, 0.2, 0.2)), core.Material("b", diffuse=(0.2, 0.7, 0.2)),
            core.Material("c", diffuse=(0.2, 0.2, 0.7), shininess=80)]
    lights = [core.PointLight((3, -3, 5), intensity=30),
              core.SpotLight((-3, -2, 4), (0.5, 0.3, -0.8), intensity=20, exponent=4, cutoff_deg=50)]
    cam = core.Camera.look_at((4, -5, 3.5), (0, 0, 0.3), fov_deg=40, width=width, height=height, near=0.1, far=100)
    return core.Scene(ms, mats, lights, cam, ambient=(0.05, 0.05, 0.05))


def check_same_scene(cores, triangles):
    """Our copy of the primitives must make the trees' meshes (where they still have core.primitives)."""
    per = max(triangles // 16, 200)
    seg = int(np.sqrt(per))
    rings = max(per // (2 * seg), 3)
    ours = [uv_sphere(0.45, seg, rings), plane(10, 20)]
    for core in cores:
        try:
            prim = importlib.import_module(f"{core.__name__}.primitives")
        except ImportError:
            continue
        theirs = [prim.uv_sphere(0.45, seg, rings), prim.plane(10, 20)]
        if not all(np.array_equal(a, b) for x, y in zip(ours, theirs) for a, b in zip(x, y)):
            print(f"note: {core.__name__}.primitives makes other meshes than this script's copy", file=sys.stderr)


# --------------------------------------------------------------------------
# timing
# --------------------------------------------------------------------------

def cases(core, scenes):
    """{case name: callable} for one tree."""
    render_scene, grid_scene = scenes
    out = {}
    for shadows in SHADOWS:
        out[f"render {shadows}"] = (lambda s=shadows: core.render(render_scene, lighting="blinn_phong",
                                                                  shading="phong", shadows=s))
    out["compare 3x3"] = lambda: core.compare(grid_scene)
    return out


def timed(fn):
    """Wall seconds of one call of ``fn()``, after a garbage collection (so the trees' garbage
    is not collected in the other tree's time)."""
    gc.collect()
    return run_timed(fn)[1]


def run(tree_a, tree_b, rounds, quick=False, only=None, stream=sys.stdout):
    core_a, core_b = load_core(tree_a, "core_a"), load_core(tree_b, "core_b")
    triangles, size, cell = (2_000, (160, 90), (64, 64)) if quick else (200_000, (960, 540), (512, 512))
    meshes = scene_arrays(triangles)
    check_same_scene((core_a, core_b), triangles)
    runs = {}
    for label, core in (("A", core_a), ("B", core_b)):
        scenes = (build_scene(core, meshes, *size), build_scene(core, meshes, *cell))
        runs[label] = cases(core, scenes)
    names = [n for n in runs["A"] if only is None or n in only]
    tri = sum(len(m[1]) for m in meshes)
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"numpy {np.__version__}", file=stream)
    print(f"A = {os.path.abspath(tree_a)}\nB = {os.path.abspath(tree_b)}", file=stream)
    print(f"scene: {tri} triangles, render {size[0]}x{size[1]}, compare {cell[0]}x{cell[1]} per cell; "
          f"{rounds} rounds, A and B alternating", file=stream, flush=True)
    times = {n: {"A": [], "B": []} for n in names}
    for n in names:                       # warm up: the first call builds what later calls reuse
        for label in ("A", "B"):
            runs[label][n]()
    for r in range(rounds):
        for n in names:
            for label in ("A", "B"):
                times[n][label].append(timed(runs[label][n]))
        print(f"  round {r + 1}/{rounds} done", file=sys.stderr, flush=True)
    print(f"{'case':<22} {'A best':>8} {'A median':>9} {'B best':>8} {'B median':>9} {'B/A best':>9} "
          f"{'B/A median':>11}", file=stream)
    for n in names:
        a, b = times[n]["A"], times[n]["B"]
        print(f"{n:<22} {min(a):8.3f} {statistics.median(a):9.3f} {min(b):8.3f} {statistics.median(b):9.3f} "
              f"{min(b) / min(a):9.3f} {statistics.median(b) / statistics.median(a):11.3f}", file=stream)
    return times


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("a", help="root of the first checkout (A, e.g. the code before)")
    parser.add_argument("b", help="root of the second checkout (B, e.g. the code after)")
    parser.add_argument("--rounds", type=int, default=7, help="timed runs per case and tree (default 7)")
    parser.add_argument("--quick", action="store_true", help="a tiny scene (2k triangles, 160x90): checks the "
                        "script runs, measures nothing")
    parser.add_argument("--cases", nargs="+", default=None, help="only these cases (e.g. 'render psm')")
    parser.add_argument("--json", default=None, help="also write every timing to this JSON file")
    args = parser.parse_args(argv)
    if args.rounds < 1:
        parser.error(f"--rounds must be at least 1, got {args.rounds}")
    # The ground plane is open, so shadow volumes warn on every render: the same
    # for both trees and nothing this benchmark measures.
    warnings.simplefilter("ignore")
    times = run(args.a, args.b, args.rounds, args.quick, args.cases)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump({"a": os.path.abspath(args.a), "b": os.path.abspath(args.b), "quick": args.quick,
                       "times": times}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
