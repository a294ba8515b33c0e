"""Viewport updates through the engine's own code path: seconds per edit and edits per second.

Run from the repository root with the bpy module::

    .venv/bin/python bench/bench_viewport.py [--base OTHER_TREE] [--rounds 2] [--updates 4] [--no-record]

The scene is bench_render.py's ~200k triangles (16 UV spheres on a ground
plane, three materials), built in Blender with its point light (hard
shadows: radius 0) and ray-traced shadows, Blinn-Phong, Phong shading.  For
each resolution (960x540 and 480x270) and kind of edit (moving the light,
changing a material's Base Color, moving the view, editing one sphere's
vertices) the script makes ``--updates`` edits in a row, each as Blender's
Rendered mode sees it: the edit, ``view_layer.update()`` (Blender evaluates
and calls the engine's ``view_update`` with ``depsgraph.updates``, here
from a depsgraph_update_post handler), the view as ``view_draw`` sets it,
and the worker's frames (a preview at 1/4 of the resolution where the edit
changes the view or a mesh, then the full frame).  It prints
the median seconds from the edit to the full frame (the export inside it
apart), and edits per second = 1 / that.  The preferences are the
defaults but for Update Delay 0 (a wait the user chooses, not work) and
Viewport Resolution Full (every full frame at the region's size).

``--base OTHER_TREE`` measures another checkout the same way (e.g. the
commit before the Renderer kept its passes), in alternating rounds, each
tree in its own process; the table gives both and their ratio.
"""

import argparse
import importlib
import json
import math
import os
import statistics
import subprocess
import sys
import time
import types

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
KINDS = ("light", "material", "camera", "mesh")
SIZES = ((960, 540), (480, 270))
TARGET = 10.0     # edits per second at 480x270 for light and material edits (issue: interactive numbers)


# --------------------------------------------------------------------------
# the worker: one tree, one process
# --------------------------------------------------------------------------

def load_addon(bpy, tree):
    """``tree``'s extension as the package ``chiaro`` (its ``addon/__init__`` not run), with its scene
    properties (``scene.chiaro``) and its RenderEngine registered; returns ``addon.engine.viewport``."""
    for name, path in (("chiaro", tree), ("chiaro.addon", os.path.join(tree, "addon"))):
        pkg = types.ModuleType(name)
        pkg.__path__ = [path]
        sys.modules[name] = pkg
    importlib.import_module("chiaro.addon.properties").register()
    engine = importlib.import_module("chiaro.addon.engine")
    engine.register()
    return engine.viewport


class _Prefs:
    viewport_preview_divisor = 4
    viewport_resolution = "FULL"
    viewport_frame_budget = 0.5
    viewport_max_pixels = 640 * 480
    viewport_delay = 0.0
    show_timings = False
    threads = 0                          # all cores (the preference's default)


class _Addon:
    preferences = _Prefs()


class _Preferences:
    class addons:  # noqa: N801  (bpy's name)
        @staticmethod
        def get(_name):
            return _Addon()


class _Region:
    def __init__(self, width, height):
        self.width, self.height = width, height


class _RegionData:
    def __init__(self, view_matrix, window_matrix):
        self.view_matrix, self.window_matrix = view_matrix, window_matrix


class _Context:
    def __init__(self, region, region_data):
        self.region, self.region_data, self.preferences = region, region_data, _Preferences()


class _Engine:
    def __init__(self):
        self.session = None

    def update_stats(self, *_):
        pass


def build_scene(bpy):
    """bench_render.py's scene in Blender; returns (lamp, materials, one sphere object, camera object)."""
    from mathutils import Matrix

    sys.path.insert(0, HERE)
    sys.path.insert(0, ROOT)
    from bench_render import scene as core_scene

    s = core_scene(200_000, 960, 540)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = "CHIARO"
    mats = []
    for m in s.materials:
        mat = bpy.data.materials.new(m.name)
        if mat.node_tree is None:
            mat.use_nodes = True
        bsdf = next(n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
        bsdf.inputs["Base Color"].default_value = (*m.diffuse, 1.0)
        mats.append(mat)
    objects = []
    for mesh in s.meshes:
        data = bpy.data.meshes.new(mesh.name)
        data.vertices.add(len(mesh.vertices))
        data.vertices.foreach_set("co", mesh.vertices.astype("float32").ravel())
        n = len(mesh.triangles)
        data.loops.add(3 * n)
        data.loops.foreach_set("vertex_index", mesh.triangles.astype("int32").ravel())
        data.polygons.add(n)
        data.polygons.foreach_set("loop_start", list(range(0, 3 * n, 3)))
        data.update()
        data.materials.append(mats[int(mesh.material_ids.flat[0])])
        data.shade_smooth()
        ob = bpy.data.objects.new(mesh.name, data)
        ob.matrix_world = Matrix(mesh.transform.tolist())
        scene.collection.objects.link(ob)
        objects.append(ob)
    light = s.lights[0]
    lamp_data = bpy.data.lights.new("Lamp", "POINT")
    lamp_data.energy = 1000.0
    lamp_data.shadow_soft_size = 0.0
    lamp = bpy.data.objects.new("Lamp", lamp_data)
    lamp.location = tuple(light.position)
    scene.collection.objects.link(lamp)
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    cam.matrix_world = Matrix(s.camera.world_from_camera.tolist())
    cam.data.sensor_fit = "VERTICAL"
    cam.data.angle = math.radians(s.camera.fov_deg)
    cam.data.clip_start, cam.data.clip_end = 0.1, 100.0
    scene.collection.objects.link(cam)
    scene.camera = cam
    return scene, lamp, mats, objects[5], cam


def _measure_size(bpy, viewport, cam, lamp, mats, sphere, width, height, kinds, updates):
    """The timed edits at one region size (a new viewport session, as when Rendered mode starts)."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    window = cam.calc_matrix_camera(depsgraph, x=width, y=height)
    context = _Context(_Region(width, height), _RegionData(cam.matrix_world.inverted(), window))
    engine = _Engine()
    exports, out = [], []

    def handler(_scene, dg):
        start = time.perf_counter()
        viewport.view_update(engine, context, dg)
        exports.append(time.perf_counter() - start)

    def settle(session):
        rd = context.region_data
        session.set_view(viewport.view_camera(rd.view_matrix, rd.window_matrix, width, height))
        assert session.wait_idle(600.0), "the viewport did not finish"
        if session.error:
            raise SystemExit(f"bench_viewport: {session.error}")

    bpy.app.handlers.depsgraph_update_post.append(handler)
    try:
        viewport.view_update(engine, context, bpy.context.evaluated_depsgraph_get())
        settle(engine.session)
        for kind in kinds:
            for k in range(updates + 1):          # the first edit of each kind is a warm-up
                exports.clear()
                wall, cpu = time.perf_counter(), time.process_time()
                if kind == "light":
                    lamp.location.x += 0.2 if k % 2 == 0 else -0.2
                elif kind == "material":
                    bsdf = next(n for n in mats[1].node_tree.nodes if n.type == "BSDF_PRINCIPLED")
                    bsdf.inputs["Base Color"].default_value = (0.2, 0.7 if k % 2 else 0.4, 0.2, 1.0)
                elif kind == "mesh":
                    v = sphere.data.vertices
                    v[len(v) // 2].co.z += 0.05 if k % 2 == 0 else -0.05
                    sphere.data.update()
                if kind == "camera":          # the view is the viewport's own: no depsgraph update
                    m = context.region_data.view_matrix.copy()
                    m[0][3] += 0.05 if k % 2 == 0 else -0.05
                    context.region_data.view_matrix = m
                else:
                    bpy.context.view_layer.update()
                settle(engine.session)
                seconds, cpu = time.perf_counter() - wall, time.process_time() - cpu
                if k:
                    out.append(dict(size=f"{width}x{height}", kind=kind, seconds=seconds, cpu=cpu,
                                    export=sum(exports)))
    finally:
        bpy.app.handlers.depsgraph_update_post.remove(handler)
        if engine.session is not None:
            viewport.free(engine)
            engine.session.join(10.0)
    return out


def run_worker(tree, sizes, kinds, updates):
    import bpy

    viewport = load_addon(bpy, tree)
    scene, lamp, mats, sphere, cam = build_scene(bpy)
    scene.chiaro.shadows = "raytraced"
    scene.chiaro.lighting = "blinn_phong"
    scene.chiaro.shading = "phong"
    out = []
    for width, height in sizes:
        out += _measure_size(bpy, viewport, cam, lamp, mats, sphere, width, height, kinds, updates)
    return out


# --------------------------------------------------------------------------
# the driver: alternating rounds, one process per tree
# --------------------------------------------------------------------------

def _measure(tree, args):
    cmd = [sys.executable, os.path.abspath(__file__), "--worker", tree, "--updates", str(args.updates)]
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if done.returncode != 0:
        raise SystemExit(f"bench_viewport: the worker for {tree} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", help="another checkout to measure the same way (today's, before a change)")
    parser.add_argument("--rounds", type=int, default=2, help="alternating rounds (each: every tree once)")
    parser.add_argument("--updates", type=int, default=4, help="timed edits of each kind per round")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    parser.add_argument("--no-record", action="store_true", help="only print; leave docs/benchmarks.md as it is")
    args = parser.parse_args(argv)
    if args.worker:
        print(json.dumps(run_worker(args.worker, SIZES, KINDS, args.updates)))
        return 0
    trees = [("this tree", ROOT)] + ([("base", os.path.abspath(args.base))] if args.base else [])
    samples = {label: [] for label, _ in trees}
    for _ in range(args.rounds):
        for label, tree in trees:
            samples[label] += _measure(tree, args)
    print(f"machine: {os.cpu_count()} cores; {args.rounds} rounds x {args.updates} edits of each kind; "
          "seconds from the edit to the full frame (median), the export inside it, edits per second")
    rows = []
    for width, height in SIZES:
        size = f"{width}x{height}"
        for kind in KINDS:
            line, figures = f"  {size:>8} {kind:>9}:", {}
            for label, _ in trees:
                got = [s for s in samples[label] if s["size"] == size and s["kind"] == kind]
                sec = statistics.median(s["seconds"] for s in got)
                exp = statistics.median(s["export"] for s in got)
                cores = statistics.median(s["cpu"] / s["seconds"] for s in got)
                figures[label] = sec
                line += f"  {label} {sec:.3f} s (export {exp:.3f} s, CPU/wall {cores:.2f}) = {1 / sec:5.1f}/s"
            if args.base:
                line += f"  ratio {figures['this tree'] / figures['base']:.2f}"
            print(line)
            target = f"{TARGET:.0f}/s" if size == "480x270" and kind in ("light", "material") else None
            value = f"{figures['this tree']:.3f} s, {1 / figures['this tree']:.1f}/s"
            if args.base:
                value += f" (before: {figures['base']:.3f} s, {1 / figures['base']:.1f}/s)"
            rows.append((f"viewport {size}, {kind} edit: edit to full frame", value, target))
    if not args.no_record:
        sys.path.insert(0, HERE)
        from report import record

        cores = statistics.median(s["cpu"] / s["seconds"] for s in samples["this tree"])
        record("viewport", rows, note="Through the engine's view_update and worker (for view and mesh edits a "
               "preview at 1/4, then the full frame), 200k triangles, ray-traced shadows, Blinn-Phong, Phong "
               "shading; medians of "
               f"{args.rounds} rounds x {args.updates} edits; 'before' is the tree given as --base, in alternating "
               f"rounds. The process got {cores:.2f} of a core (median CPU/wall).",
               script="bench_viewport.py", title="Viewport updates (`bench/bench_viewport.py`)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
