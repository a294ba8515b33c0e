"""Chiaro against Mitsuba 3 on one scene, interleaved in one process (prints; records nothing).

The workload: bench_render.py's ~200k-triangle scene (16 spheres on a
ground plane) at 960x540, its point light alone, hard ray-traced shadows,
one sample per pixel at the pixel centre, diffuse materials only (Chiaro:
Phong lighting without ambient and specular terms, Phong shading; Mitsuba:
``diffuse`` BSDFs with the same vertex normals, the ``direct`` integrator
with one emitter sample and no BSDF sample, i.e. one camera ray and one
shadow ray per pixel, ``stratified`` sampler without jitter, box filter).
Chiaro's diffuse term is alpha_d C_l (n.l) / d^2 (slide 32), Mitsuba's
(alpha_d / pi) I (n.l) / d^2, so Mitsuba's point light has pi times the
intensity.

Before timing, the images must agree: coverage on at least 99.5 % of the
pixels, and the lit colour within 2 % (relative, per channel, colours above
1e-3) on at least 99 % of the pixels both cover away from silhouettes (a
pixel whose 4 neighbours are covered in both); measured: 100 % and 99.99 %,
median difference 0.  The few pixels left are on shadow edges, where a
shadow ray's offset decides (Chiaro offsets by each point's own error,
Mitsuba by its own).

Timed, interleaved, ``--rounds`` times (median, and CPU time / wall time),
one Mitsuba variant at a time (each round: a Chiaro frame, then the
variant's): switching the variant between two ``llvm_ad_rgb`` renders made
the second 2.5x slower (0.10 against 0.25 s, measured), so rounds of every
renderer, as this script ran before, charged the switch to Mitsuba:

- frame, scene already built: Chiaro a new :class:`core.Renderer` over the
  kept :class:`core.render.SceneCache` (geometry, normals, Embree scene
  built; camera pass, shadow rays, shading and resolve run), Mitsuba
  ``mi.render`` of the loaded scene (its BVH built);
- cold, set-up + frame: Chiaro ``core.render`` of the Scene (geometry,
  normals, Embree scene, frame), Mitsuba the meshes from the same arrays,
  ``load_dict`` (which builds the BVH) and ``mi.render``.

Chiaro's stages of the built-scene frame are printed too, wall and CPU
seconds each (``Renderer.timings``; CPU over wall is the cores a stage kept
busy).

Set-up (a separate environment: mitsuba is a benchmark-only dependency,
never installed with the extension or the test environment)::

    python3.11 -m venv /tmp/benchenv
    /tmp/benchenv/bin/pip install -r bench/requirements-bench.txt
    apt-get install -y libllvm16        # Mitsuba's llvm variants need libLLVM >= 16
    DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM-16.so.1 \\
        /tmp/benchenv/bin/python bench/bench_mitsuba.py

Without mitsuba the script says so and exits 0; without a usable libLLVM
it times ``scalar_rgb`` alone.  It looks for libLLVM-16 or later in the
usual library folders when DRJIT_LIBLLVM_PATH is not set.
"""

import argparse
import glob
import os
import platform
import statistics
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

import numpy as np  # noqa: E402
from report import run_timed  # noqa: E402

import core  # noqa: E402
from core.normals import vertex_normals  # noqa: E402
from core.render import Renderer, SceneCache  # noqa: E402

COVERAGE_AGREEMENT = 0.995
LIT_TOLERANCE = 0.02
LIT_AGREEMENT = 0.99
VARIANTS = ("scalar_rgb", "llvm_ad_rgb")

SETUP = ("set up a bench environment: python3.11 -m venv /tmp/benchenv && /tmp/benchenv/bin/pip install -r "
         "bench/requirements-bench.txt; for llvm_ad_rgb also apt-get install -y libllvm16 and "
         "DRJIT_LIBLLVM_PATH=<path of libLLVM-16.so>")


def _find_libllvm():
    """A libLLVM of version 16 or later in the usual library folders, or None."""
    found = []
    for pattern in ("/usr/lib/x86_64-linux-gnu/libLLVM-*.so*", "/usr/lib/aarch64-linux-gnu/libLLVM-*.so*",
                    "/usr/lib/llvm-*/lib/libLLVM*.so*", "/usr/lib64/libLLVM*.so*", "/usr/local/lib/libLLVM*.so*"):
        for path in glob.glob(pattern):
            digits = "".join(c if c.isdigit() else " " for c in os.path.basename(path) + " " + path).split()
            major = max((int(d) for d in digits if 10 <= int(d) <= 40), default=0)
            if major >= 16:
                found.append((major, path))
    return max(found)[1] if found else None


def _import_mitsuba():
    if not os.environ.get("DRJIT_LIBLLVM_PATH"):
        path = _find_libllvm()
        if path is not None:
            os.environ["DRJIT_LIBLLVM_PATH"] = path
    try:
        import mitsuba as mi
    except ImportError as exc:
        return None, [], f"mitsuba is not installed here ({exc}); {SETUP}"
    usable, notes = [], []
    for variant in VARIANTS:
        try:
            mi.set_variant(variant)
            usable.append(variant)
        except Exception as exc:  # noqa: BLE001  (drjit raises plain Exceptions for a missing libLLVM)
            notes.append(f"{variant} skipped: {str(exc).splitlines()[0]} (needs libLLVM >= 16: "
                         "apt-get install -y libllvm16 and set DRJIT_LIBLLVM_PATH)")
    return mi, usable, "; ".join(notes)


def bench_scene(width=960, height=540):
    """bench_render.py's scene with its point light alone and diffuse materials."""
    from bench_render import scene

    s = scene(200_000, width, height)
    mats = [core.Material(m.name, ambient=(0, 0, 0), diffuse=m.diffuse, specular=(0, 0, 0)) for m in s.materials]
    light = s.lights[0]
    return core.Scene(s.meshes, mats, [light], s.camera, ambient=(0.0, 0.0, 0.0))


def chiaro_frame(scene, cache, cpu=None):
    """A frame of the built scene; ``cpu`` (a list, optional) gets the renderer's CPU seconds per stage."""
    renderer = Renderer(scene, cache=cache)
    result = renderer.render(lighting="phong", shading="phong", shadows="raytraced")
    if cpu is not None:
        cpu.append(dict(renderer.timings.cpu_seconds))
    return result


def chiaro_cold(scene):
    return core.render(scene, lighting="phong", shading="phong", shadows="raytraced")


class MitsubaScene:
    """The same triangles, normals, materials, light and camera in Mitsuba (one variant)."""

    def __init__(self, mi, variant, scene):
        self.mi, self.variant, self.scene = mi, variant, scene
        cam = scene.camera
        self.eye = cam.world_from_camera[:3, 3]
        # Chiaro's camera looks along -z of its frame with +y up.
        self.target = self.eye - cam.world_from_camera[:3, 2]
        self.up = cam.world_from_camera[:3, 1]
        self.arrays = []
        for mesh in scene.meshes:
            m = mesh.transform
            v = mesh.vertices @ m[:3, :3].T + m[:3, 3]
            n = vertex_normals(mesh.vertices, mesh.triangles, "area") @ np.linalg.inv(m[:3, :3])
            n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
            ids = np.atleast_1d(mesh.material_ids)
            self.arrays.append((mesh.name, v.astype(np.float32).ravel(), mesh.triangles.astype(np.uint32).ravel(),
                                n.astype(np.float32).ravel(), int(ids[0]), len(v), len(mesh.triangles)))

    def load(self):
        """mi.load_dict of the scene (builds the meshes from the arrays and the BVH)."""
        mi = self.mi
        mi.set_variant(self.variant)
        try:
            to_world = mi.ScalarTransform4f().look_at(origin=self.eye.tolist(), target=self.target.tolist(),
                                                      up=self.up.tolist())
        except TypeError:                   # Mitsuba before 3.6
            to_world = mi.ScalarTransform4f.look_at(origin=self.eye.tolist(), target=self.target.tolist(),
                                                    up=self.up.tolist())
        cam, light = self.scene.camera, self.scene.lights[0]
        d = {"type": "scene",
             "integrator": {"type": "direct", "emitter_samples": 1, "bsdf_samples": 0},
             "sensor": {"type": "perspective", "fov": float(cam.fov_deg), "fov_axis": "y",
                        "near_clip": float(cam.near), "far_clip": float(cam.far), "to_world": to_world,
                        "film": {"type": "hdrfilm", "width": cam.width, "height": cam.height,
                                 "rfilter": {"type": "box"}, "pixel_format": "rgba"},
                        "sampler": {"type": "stratified", "sample_count": 1, "jitter": False}},
             "light": {"type": "point", "position": [float(x) for x in light.position],
                       "intensity": {"type": "rgb", "value": (np.pi * light.radiance).tolist()}}}
        bsdfs = [mi.load_dict({"type": "diffuse", "reflectance": {"type": "rgb", "value": m.diffuse.tolist()}})
                 for m in self.scene.materials]
        for i, (name, v, f, n, mat, nv, nf) in enumerate(self.arrays):
            props = mi.Properties()
            props["bsdf"] = bsdfs[mat]
            mesh = mi.Mesh(name, nv, nf, props=props, has_vertex_normals=True)
            p = mi.traverse(mesh)
            fl, u = type(p["vertex_positions"]), type(p["faces"])
            p["vertex_positions"], p["faces"], p["vertex_normals"] = fl(v), u(f), fl(n)
            p.update()
            d[f"mesh{i}"] = mesh
        return mi.load_dict(d)

    def render(self, loaded):
        self.mi.set_variant(self.variant)
        return np.array(self.mi.render(loaded, spp=1))        # np.array: the llvm kernels run here


def check_agreement(chiaro, rgba, label):
    """Coverage and lit values of a Chiaro Result and a Mitsuba (H, W, 4) image; raises if they differ."""
    cover_c, cover_m = chiaro.alpha > 0.5, rgba[..., 3] > 0.5
    coverage = float(np.mean(cover_c == cover_m))
    both = cover_c & cover_m
    inner = both.copy()
    inner[1:-1, 1:-1] &= both[:-2, 1:-1] & both[2:, 1:-1] & both[1:-1, :-2] & both[1:-1, 2:]
    inner[[0, -1], :] = False
    inner[:, [0, -1]] = False
    c, m = chiaro.color[inner], rgba[..., :3][inner]
    lit = np.max(c, axis=1) > 1e-3
    rel = np.max(np.abs(c - m) / np.maximum(np.maximum(c, m), 1e-3), axis=1)
    within = float(np.mean(rel <= LIT_TOLERANCE))
    print(f"  {label}: coverage agrees on {100 * coverage:.2f} % of the pixels (need {100 * COVERAGE_AGREEMENT:.1f}); "
          f"colour within {100 * LIT_TOLERANCE:.0f} % on {100 * within:.2f} % of {int(inner.sum())} inner pixels "
          f"(need {100 * LIT_AGREEMENT:.0f}; {100 * float(np.mean(lit)):.0f} % of them lit), "
          f"median difference {100 * float(np.median(rel[lit])):.3f} %")
    if coverage < COVERAGE_AGREEMENT or within < LIT_AGREEMENT:
        raise SystemExit(f"{label}: the images differ beyond the tolerance; not timing different work")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7, help="timed rounds (each: every renderer once)")
    parser.add_argument("--cold-rounds", type=int, default=3, help="cold rounds")
    args = parser.parse_args(argv)
    mi, variants, note = _import_mitsuba()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"numpy {np.__version__}" + ("" if mi is None else f", mitsuba {mi.__version__}"))
    if note:
        print(note)
    if mi is None or not variants:
        print("bench_mitsuba: skipped")
        return 0
    scene = bench_scene()
    print(f"scene: {scene.triangle_count} triangles, {scene.camera.width}x{scene.camera.height}, one point light, "
          "hard ray-traced shadows, 1 sample per pixel")
    cache = SceneCache()
    reference = chiaro_frame(scene, cache)
    mits = {v: MitsubaScene(mi, v, scene) for v in variants}
    loaded = {v: ms.load() for v, ms in mits.items()}
    print("agreement before timing:")
    for v in variants:
        check_agreement(reference, mits[v].render(loaded[v]), v)

    # One variant at a time, interleaved with Chiaro: switching Mitsuba's variant between two
    # llvm renders makes the second 2.5x slower (measured: 0.10 -> 0.25 s, mi.set_variant of
    # scalar_rgb alone between them), which a round of every renderer would charge to Mitsuba.
    frames = {name: [] for name in variants}
    chiaro_frames = {name: [] for name in variants}   # Chiaro's frames of each variant's pass
    stages, stage_cpu = [], []                # Chiaro's Result.timings (and CPU seconds) of each timed frame
    for v in variants:
        for _ in range(args.rounds):          # interleaved: Chiaro, then Mitsuba, per round
            result, wall, cpu = run_timed(lambda: chiaro_frame(scene, cache, stage_cpu))
            chiaro_frames[v].append((wall, cpu))
            stages.append(result.timings)
            frames[v].append(run_timed(lambda v=v: mits[v].render(loaded[v]))[1:])
    colds = {name: [] for name in variants}
    chiaro_colds = {name: [] for name in variants}
    for v in variants:
        for _ in range(args.cold_rounds):
            chiaro_colds[v].append(run_timed(lambda: chiaro_cold(scene))[1:])
            colds[v].append(run_timed(lambda v=v: mits[v].render(mits[v].load()))[1:])

    def summary(samples):
        wall = statistics.median(w for w, _ in samples)
        lo, hi = min(w for w, _ in samples), max(w for w, _ in samples)
        cores = statistics.median(c / w for w, c in samples if w > 0)
        cpu = statistics.median(c for _, c in samples)
        return wall, f"{wall:.3f} s (min {lo:.3f}, max {hi:.3f}; CPU time {cpu:.3f} s, CPU/wall {cores:.2f})"

    print(f"frame, scene already built (median of {args.rounds}, interleaved with one variant at a time):")
    frame = {k: summary(s) for k, s in frames.items()}
    chiaro_frame_of = {k: summary(s) for k, s in chiaro_frames.items()}
    for k, (_, text) in frame.items():
        print(f"  {'chiaro':>12}: {chiaro_frame_of[k][1]}  (beside {k})")
        print(f"  {k:>12}: {text}")
    names = sorted({k for t in stages for k in t}, key=lambda k: -statistics.median(t.get(k, 0.0) for t in stages))
    print("  Chiaro's stages (Result.timings, median wall / CPU seconds): " +
          ", ".join(f"{k} {statistics.median(t.get(k, 0.0) for t in stages):.3f} / "
                    f"{statistics.median(t.get(k, 0.0) for t in stage_cpu):.3f}" for k in names))
    print(f"cold, set-up + frame (median of {args.cold_rounds}):")
    cold = {k: summary(s) for k, s in colds.items()}
    chiaro_cold_of = {k: summary(s) for k, s in chiaro_colds.items()}
    for k, (_, text) in cold.items():
        print(f"  {'chiaro':>12}: {chiaro_cold_of[k][1]}  (beside {k})")
        print(f"  {k:>12}: {text}")
    print("ratios (Chiaro / Mitsuba, each against the Chiaro runs beside it; below 1 is faster):")
    for v in variants:
        print(f"  {v:>12}: frame {chiaro_frame_of[v][0] / frame[v][0]:.2f}x, "
              f"cold {chiaro_cold_of[v][0] / cold[v][0]:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
