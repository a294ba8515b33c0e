"""The cold set-up before the first pass: geometry and the Embree scene (prints; records nothing).

On bench_render.py's scene (16 spheres on a ground plane, ``--triangles``
of them), interleaved, ``--rounds`` times, median wall and CPU seconds
(process time: Embree's build threads count):

- geometry: ``SceneGeometry`` of the scene (world positions, face and
  vertex normals), what ``core.render`` builds first;
- Embree scene, filled by NumPy (``core.shadows.embree_build``, the default)
  and by embreex's ``TriangleMesh`` (``fill="embreex"``, the path before it),
  each with its BVH build (commit); for the NumPy fill the commit alone too;
- the set-up of a cold ray-traced render up to its camera pass:
  ``Renderer(scene)``, its geometry and its Embree scene (the stages
  ``core.render`` runs before the first pass).

Before timing, both fills must answer 20000 random rays the same (hit
triangle and occlusion), or the script stops.

    .venv/bin/python bench/bench_embree_build.py [--triangles 200000] [--rounds 7]
"""

import argparse
import os
import platform
import statistics
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402
from bench_render import scene as bench_scene  # noqa: E402
from report import run_timed  # noqa: E402

import core  # noqa: E402
from core.geometry import SceneGeometry  # noqa: E402
from core.shadows import embree_build, raytrace  # noqa: E402


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--triangles", type=int, default=200_000)
    parser.add_argument("--rounds", type=int, default=7)
    args = parser.parse_args()
    if not raytrace.has_embree():
        print(f"embreex unavailable ({raytrace.embree_unavailable_reason()}); nothing to time")
        return
    scene = bench_scene(args.triangles, 960, 540)
    geometry = SceneGeometry(scene)
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"numpy {np.__version__}")
    fast = raytrace.EmbreeScene(geometry, fill="auto")
    if fast.filled_by != ["numpy"] * len(fast.parts):
        print(f"the NumPy fill is off here ({embree_build.unavailable_reason()}); timing embreex's alone")
    slow = raytrace.EmbreeScene(geometry, fill="embreex")
    rng = np.random.default_rng(0)
    lo, hi = geometry.bounds
    o = rng.uniform(lo, hi, (20000, 3)).astype(np.float32)
    d = rng.normal(size=(20000, 3)).astype(np.float32)
    length = np.full(20000, 10.0, np.float32)
    for query in ("first_hit", "occluded"):
        a, b = getattr(fast, query)(o, d, length), getattr(slow, query)(o, d, length)
        if not np.array_equal(a, b):
            raise SystemExit(f"{query}: the fills disagree on {int((a != b).sum())} of 20000 rays")
    print(f"scene: {int(geometry.valid.sum())} triangles in {len(scene.meshes)} meshes; "
          "both fills answer 20000 random rays the same")

    commits = []
    real_commit = embree_build.DirectScene.commit

    def commit(self):
        _, wall, cpu = run_timed(lambda: real_commit(self))
        commits.append((wall, cpu))

    embree_build.DirectScene.commit = commit
    rows = {"geometry": [], "Embree, NumPy fill": [], "  of which commit (BVH build)": [],
            "Embree, embreex TriangleMesh": [], "cold set-up to the camera pass": []}
    for _ in range(args.rounds):
        rows["geometry"].append(run_timed(lambda: SceneGeometry(scene))[1:])
        del commits[:]
        rows["Embree, NumPy fill"].append(run_timed(lambda: raytrace.EmbreeScene(geometry))[1:])
        rows["  of which commit (BVH build)"].append(tuple(map(sum, zip(*commits))) if commits else (0.0, 0.0))
        rows["Embree, embreex TriangleMesh"].append(
            run_timed(lambda: raytrace.EmbreeScene(geometry, fill="embreex"))[1:])

        def setup():
            r = core.Renderer(scene)
            r._rays_wanted = True          # what render(shadows="raytraced") sets before its camera pass
            return r._camera_rays(None, r.progress)

        rows["cold set-up to the camera pass"].append(run_timed(setup)[1:])
    embree_build.DirectScene.commit = real_commit
    print(f"median of {args.rounds}, interleaved (wall s / CPU s):")
    for name, values in rows.items():
        wall, cpu = statistics.median(v[0] for v in values), statistics.median(v[1] for v in values)
        print(f"  {name:<32} {wall:.4f} / {cpu:.4f}  (min wall {min(v[0] for v in values):.4f})")
    per = 1e9 / max(int(geometry.valid.sum()), 1)
    fill = [v[0] for v in rows["Embree, NumPy fill"]]
    old = [v[0] for v in rows["Embree, embreex TriangleMesh"]]
    print(f"  per triangle: NumPy fill {statistics.median(fill) * per:.0f} ns, "
          f"TriangleMesh {statistics.median(old) * per:.0f} ns (wall, with the BVH build)")


if __name__ == "__main__":
    main()
