"""The viewport's Rendered mode: Chiaro's image drawn with the ``gpu`` module.

The UI must never wait for core.  So the work is split by thread:

- main thread, ``view_update`` (the depsgraph changed: an object or a light
  moved, a setting changed): export the evaluated scene (bpy data can only be
  read here), then queue a render;
- main thread, ``view_draw`` (every redraw): derive the camera from the
  viewport's own view and projection matrices (not the scene camera), queue
  a render if the view changed, and draw the newest finished image as a
  texture;
- one worker thread per viewport: waits Preferences > Update Delay after
  the last queued change, then renders the job first at 1/``divisor`` of the
  region's resolution (fast feedback while dragging), then at its final
  resolution: the region's full size, or fewer pixels when the last frames
  took longer than the Frame Budget (Preferences > Viewport Resolution).
  An edit that keeps the view and the meshes (a light, a material, a
  setting) skips the preview: the kept camera pass makes the full frame
  about as fast.  A
  newer job cancels the running one through core's progress callback
  (:class:`core.Cancelled`).

Nothing is rebuilt that did not change: ``view_update`` reads Blender's
``depsgraph.updates`` and re-reads only the meshes whose geometry changed
(:class:`MeshCache`; a moved object keeps its arrays with a new transform),
and the worker keeps its :class:`core.Renderer` objects (one for the
preview, one for the full frame, sharing one :class:`core.render.SceneCache`)
and hands them each new scene through :meth:`core.Renderer.update`, which
keeps the geometry, the Embree scene, the topology and the shadows of
lights that did not move.

A timer on the main thread asks the viewport to redraw when the worker has
finished an image, and hands core's warnings (once per object for each
viewport) and, with Print Timings, each frame's timings to the Info editor;
the worker itself never touches bpy.
"""

import math
import threading
import time
import weakref

import numpy as np

from ... import core
from ...core.budget import check_render
from ...core.render import SceneCache, check_threads, same_value
from .. import export, jobs, preferences
from ..export.mesh import instance_of, transform_kind

# --------------------------------------------------------------------------
# the camera of a viewport (pure math, no bpy: tested with plain matrices)
# --------------------------------------------------------------------------


class ViewCamera:
    """A symmetric core camera covering a viewport, and where to draw it.

    Blender's window matrix can be off-centre (camera view with zoom and
    pan, lens shift); core's cameras are symmetric.  An off-centre frustum is
    a part of a larger symmetric one, so Chiaro renders the symmetric one and
    draws it at ``placement``, partly outside the region (the GPU clips it).

    Attributes
    ----------
    camera : core.Camera
        At full viewport resolution (before the preview divisor).
    placement : (x0, y0, x1, y1) float
        Where the image goes, in region pixels (origin bottom-left).
    key : tuple
        Equal for equal views; a new key means a new render.
    """

    def __init__(self, camera, placement, key):
        self.camera, self.placement, self.key = camera, placement, key


def _view_extent(p, orthographic):
    """Image-plane extents (u_lo, u_hi, v_lo, v_hi) of a projection matrix.

    u, v are tan-space coordinates x / -z, y / -z for a perspective matrix
    (ndc_x = p00 u - p02) and camera-space x, y for an orthographic one
    (ndc_x = p00 x + p03); the region spans ndc -1..1.
    """
    if orthographic:
        cu, cv = -p[0, 3], -p[1, 3]
    else:
        cu, cv = p[0, 2], p[1, 2]
    return ((cu - 1) / p[0, 0], (cu + 1) / p[0, 0], (cv - 1) / p[1, 1], (cv + 1) / p[1, 1])


def _near_far(p, orthographic):
    a, b = p[2, 2], p[2, 3]
    if orthographic:
        span = -2.0 / a
        mid = -b * span
        return (mid - span) / 2.0, (mid + span) / 2.0
    return b / (a - 1.0), b / (a + 1.0)


def view_camera(view_matrix, window_matrix, region_width, region_height, max_pixels=None):
    """The :class:`ViewCamera` of a viewport region.

    Parameters
    ----------
    view_matrix : (4, 4) float
        ``region_data.view_matrix``: camera_from_world of the view.
    window_matrix : (4, 4) float
        ``region_data.window_matrix``: the OpenGL-style projection.
    region_width, region_height : int
        The region's size in pixels.
    max_pixels : int or None
        Upper bound of the rendered image's pixel count; larger views are
        rendered smaller and drawn scaled up.  None: the region's full size.
    """
    camera_from_world = np.array(view_matrix, dtype=np.float64).reshape(4, 4)
    p = np.array(window_matrix, dtype=np.float64).reshape(4, 4)
    region_width, region_height = max(1, int(region_width)), max(1, int(region_height))
    orthographic = abs(p[3, 3]) > 0.5  # perspective matrices have p33 = 0, orthographic 1
    u_lo, u_hi, v_lo, v_hi = _view_extent(p, orthographic)
    half_v = max(abs(v_lo), abs(v_hi))
    half_u = max(abs(u_lo), abs(u_hi))
    px_u = region_width / (u_hi - u_lo)  # region pixels per image-plane unit
    px_v = region_height / (v_hi - v_lo)
    width, height = 2.0 * half_u * px_u, 2.0 * half_v * px_v
    scale = 1.0 if max_pixels is None else min(1.0, math.sqrt(max_pixels / (width * height)))
    width, height = max(1, round(width * scale)), max(1, round(height * scale))
    # core derives the horizontal extent from the aspect ratio of the integer
    # resolution; place the image with that extent so no rounding shifts it.
    half_u = half_v * width / height

    world_from_camera = np.linalg.inv(camera_from_world)
    near, far = _near_far(p, orthographic)
    if orthographic:
        if near < 0.0:
            # Blender's orthographic views clip from behind the view point; core
            # needs near >= 0, and moving the eye back along the view axis
            # does not change an orthographic image.
            world_from_camera = world_from_camera.copy()
            world_from_camera[:3, 3] += world_from_camera[:3, 2] * (-near)
            near, far = 0.0, far - near
        camera = core.Camera(world_from_camera, "orthographic", ortho_height=2.0 * half_v,
                             width=width, height=height, near=near, far=far)
    else:
        camera = core.Camera(world_from_camera, "perspective", fov_deg=math.degrees(2.0 * math.atan(half_v)),
                             width=width, height=height, near=max(near, 1e-6), far=far)
    placement = ((-half_u - u_lo) * px_u, (-half_v - v_lo) * px_v,
                 (half_u - u_lo) * px_u, (half_v - v_lo) * px_v)
    key = (np.round(camera_from_world, 6).tobytes(), np.round(p, 6).tobytes(),
           region_width, region_height, width, height)
    return ViewCamera(camera, placement, key)


# --------------------------------------------------------------------------
# what the depsgraph says changed: meshes kept from the last export
# --------------------------------------------------------------------------

class MeshCache:
    """The core meshes of a viewport's last export, kept while their objects' geometry is unchanged.

    :func:`addon.export.export_scene` asks :meth:`get` before reading a
    mesh object and tells :meth:`put` each mesh it read.  An entry is kept
    while the depsgraph reports no geometry update of its object (or of its
    mesh datablock) and its material slots, UV map, normals setting and
    vertex and face counts are the same; a new world matrix alone (a moved
    object) gives a mesh sharing the kept arrays with the new transform
    (:func:`addon.export.mesh.instance_of`), the same matrix the very same
    core.Mesh, which :meth:`core.Renderer.update` recognises as unchanged.

    Attributes
    ----------
    reads : int, meshes exported anew (read from Blender, or an instance of one read in the
        same export) rather than kept, since the cache was made
    """

    def __init__(self):
        self._entries = {}          # (original object pointer, core name) -> _Kept
        self._seen = set()
        self.reads = 0

    @staticmethod
    def _key(ob, name):
        return ob.original.as_pointer(), name

    @staticmethod
    def _data(ob, slot_ids, uv, normals):
        data = ob.data
        return (getattr(ob.original.data, "name", None), len(data.vertices), len(data.polygons), tuple(slot_ids),
                uv, normals)

    def note_updates(self, depsgraph):
        """Drop the entries whose object (or mesh datablock) the depsgraph reports with new geometry.

        Call before each export; an update of an instancer's geometry drops
        every entry (its instances may be other objects now).
        """
        objects, datablocks = set(), set()
        for update in depsgraph.updates:
            ident = update.id
            kind = getattr(ident, "id_type", None) or type(ident).__name__.upper()
            if kind == "OBJECT" and update.is_updated_geometry:
                if getattr(ident, "is_instancer", False):
                    self._entries.clear()
                    return
                objects.add(ident.original.as_pointer())
            elif kind == "MESH" and update.is_updated_geometry:
                datablocks.add(ident.original.name)
        if objects or datablocks:
            self._entries = {key: kept for key, kept in self._entries.items()
                             if key[0] not in objects and kept.data[0] not in datablocks}
        self._seen = set()

    def get(self, ob, matrix_world, name, slot_ids, uv, normals):
        """The core.Mesh to use for this object instance, or None (then it is read)."""
        key = self._key(ob, name)
        kept = self._entries.get(key)
        if kept is None or kept.data != self._data(ob, slot_ids, uv, normals):
            return None
        self._seen.add(key)
        if np.array_equal(kept.matrix, matrix_world):
            return kept.mesh
        if kept.kind != "plain" or transform_kind(matrix_world) != "plain":
            return None                      # exported in world space: read again
        mesh = instance_of(kept.mesh, matrix_world, name)
        self._entries[key] = _Kept(kept.data, np.array(matrix_world, dtype=np.float64), kept.kind, mesh)
        return mesh

    def put(self, ob, matrix_world, name, slot_ids, uv, normals, mesh, kind):
        """Remember a mesh the export read (or made as an instance of one it read)."""
        key = self._key(ob, name)
        self._seen.add(key)
        self.reads += 1
        self._entries[key] = _Kept(self._data(ob, slot_ids, uv, normals), np.array(matrix_world, dtype=np.float64),
                                   kind, mesh)

    def forget_unseen(self):
        """After an export: drop the entries of objects it did not visit (deleted or hidden)."""
        self._entries = {key: kept for key, kept in self._entries.items() if key in self._seen}


class _Kept:
    __slots__ = ("data", "matrix", "kind", "mesh")

    def __init__(self, data, matrix, kind, mesh):
        self.data, self.matrix, self.kind, self.mesh = data, matrix, kind, mesh


# --------------------------------------------------------------------------
# the worker: renders queued jobs, newest first, preview then full
# --------------------------------------------------------------------------

class Frame:
    """A finished viewport image.

    Attributes
    ----------
    rgba : (H, W, 4) float32, rows bottom-up (as GPU textures take them)
    placement : (x0, y0, x1, y1) region pixels
    version : int, increases with each finished image
    full : bool, False for the reduced-resolution preview
    timings : jobs.Timings or None, the stages of this frame
    """

    def __init__(self, rgba, placement, version, full, timings=None):
        self.rgba, self.placement, self.version, self.full = rgba, placement, version, full
        self.timings = timings


class ResolutionPolicy:
    """How many pixels the final (after the preview) viewport frame has.

    Parameters
    ----------
    mode : "ADAPTIVE", "FULL" or "LIMITED" (Preferences > Viewport Resolution)
    max_pixels : int
        "LIMITED": the most pixels; "ADAPTIVE": the fewest it goes down to.
    budget : float
        "ADAPTIVE": seconds a final frame may take.
    """

    def __init__(self, mode="FULL", max_pixels=640 * 480, budget=0.5):
        self.mode, self.max_pixels, self.budget = str(mode), int(max_pixels), float(budget)

    def view_pixels(self):
        """``max_pixels`` for :func:`view_camera` (None = the region's size)."""
        return self.max_pixels if self.mode == "LIMITED" else None

    def final_size(self, width, height, seconds_per_pixel):
        """(width, height) of the final frame for a view of width x height.

        Adaptive: the full size while its estimated time (seconds per pixel
        of the last final frame times the pixels) fits the budget, else the
        pixels the budget buys, but not fewer than ``max_pixels``.
        """
        if self.mode != "ADAPTIVE" or not seconds_per_pixel:
            return width, height
        pixels = width * height
        allowed = max(self.budget / seconds_per_pixel, self.max_pixels)
        if allowed >= pixels:
            return width, height
        scale = math.sqrt(allowed / pixels)
        return max(1, round(width * scale)), max(1, round(height * scale))


class ViewportSession:
    """The state of one viewport in Rendered mode.

    Parameters
    ----------
    on_frame : callable() or None
        Called from the worker thread when a new :class:`Frame` is ready
        (it must not touch bpy; the redraw timer polls :attr:`frame`).
    """

    def __init__(self, on_frame=None):
        self._lock = threading.Condition()
        self._parts = None          # exported scene without its camera
        self._options = None        # core.render keyword arguments
        self._transparent = False
        self._scene_version = 0
        self._view = None           # ViewCamera of the last draw
        self._divisor = 4
        self._delay = 0.0           # Update Delay: seconds between the last change and a render
        self._due = 0.0             # time.monotonic() when the queued job may start
        self._policy = ResolutionPolicy()
        self._seconds_per_pixel = None  # of the last final frame (Adaptive resolution)
        self._export_seconds = None  # of the newest export, reported with its first frame
        self._timings = False
        self._job = None            # (scene_version, view key, ...) waiting for the worker
        self._done_key = None       # what the newest queued or finished job renders
        self._progress = None       # FlagProgress of the running job
        self._stop = False
        self._frame_version = 0
        self.frame = None
        self.error = None
        self.busy = False
        self.last_render_seconds = None
        # core's and the export's warnings, each once for this viewport; the
        # main thread's timer reports the ones not yet reported.
        self.warnings = jobs.CoreWarnings()
        self._reported = 0
        self._timing_lines = []
        self._on_frame = on_frame
        # The main thread's export keeps unchanged meshes (MeshCache); the worker keeps
        # a Renderer per step ("preview", "full") over one SceneCache (the geometry,
        # the Embree scene, the topology: built once for both).
        self.mesh_cache = MeshCache()
        self.renderers = {}
        self.scene_cache = SceneCache()
        self._thread = threading.Thread(target=self._run, name="Chiaro viewport", daemon=True)
        self._thread.start()

    # -- main thread ---------------------------------------------------------
    def set_scene(self, core_scene, options, film_transparent, divisor=4, delay=0.0, policy=None,
                  timings=False, export_seconds=None):
        """A new export (the depsgraph changed): re-render the current view.

        ``delay`` (seconds, Update Delay) postpones the render until that long
        after the last change; ``policy`` is the :class:`ResolutionPolicy`;
        ``timings`` (Print Timings) records each frame's stages, with
        ``export_seconds`` in the first frame of this export.
        """
        parts = (core_scene.meshes, core_scene.materials, core_scene.lights, core_scene.ambient,
                 core_scene.depth_cue, core_scene.environment, core_scene.ambient_source)
        with self._lock:
            self._parts, self._options = parts, dict(options)
            self._transparent = bool(film_transparent)
            self._divisor = max(1, int(divisor))
            self._delay = max(0.0, float(delay))
            self._policy = policy if policy is not None else ResolutionPolicy()
            self._timings = bool(timings)
            self._export_seconds = export_seconds
            self._scene_version += 1
            self.error = None
            self._queue_locked()

    def set_error(self, message):
        with self._lock:
            self._parts = None
            self.error = message
            self._cancel_locked()

    def set_view(self, view):
        """The view of this draw; queues a render when it differs from the last."""
        with self._lock:
            self._view = view
            self._queue_locked()

    def stop(self):
        with self._lock:
            self._stop = True
            self._cancel_locked()
            self._lock.notify_all()

    def join(self, timeout=None):
        self._thread.join(timeout)

    def wait_idle(self, timeout=30.0):
        """Block until no job is queued or running (for tests and scripts)."""
        end = time.monotonic() + timeout
        with self._lock:
            while (self._job is not None or self.busy) and time.monotonic() < end:
                self._lock.wait(0.05)
            return self._job is None and not self.busy

    # -- shared --------------------------------------------------------------
    def _cancel_locked(self):
        self._job = None
        if self._progress is not None:
            self._progress.cancel()

    def _queue_locked(self):
        if self._parts is None or self._view is None:
            return
        key = (self._scene_version, self._view.key)
        if key == self._done_key:
            return
        self._cancel_locked()
        self._done_key = key
        export_seconds, self._export_seconds = self._export_seconds, None
        self._job = (self._parts, self._options, self._transparent, self._view, self._divisor,
                     self._policy, self._timings, export_seconds)
        self._due = time.monotonic() + self._delay
        self._lock.notify_all()

    def take_reports(self):
        """(level, message) pairs not yet reported (warnings once each, timings
        of each frame), for the main thread to hand to the Info editor."""
        messages = self.warnings.messages
        with self._lock:
            new, self._reported = messages[self._reported:], len(messages)
            lines, self._timing_lines = self._timing_lines, []
        return [("WARNING", f"Chiaro: {text}") for text in new] + [("INFO", line) for line in lines]

    def add_timing_line(self, line):
        with self._lock:
            self._timing_lines.append(line)

    # -- worker thread -------------------------------------------------------
    def _run(self):
        while True:
            with self._lock:
                while not self._stop:
                    if self._job is None:
                        self._lock.wait()
                        continue
                    # Update Delay: a newer change moves _due on, so dragging
                    # renders once the mouse rests.
                    remaining = self._due - time.monotonic()
                    if remaining <= 0.0:
                        break
                    self._lock.wait(remaining)
                if self._stop:
                    return
                job, self._job = self._job, None
                progress = self._progress = jobs.FlagProgress()
                self.busy = True
            try:
                with jobs.capture_warnings(self.warnings):
                    self._render_job(job, progress)
            except core.Cancelled:
                pass
            except Exception as exc:  # shown in the viewport's header, never raised into Blender
                with self._lock:
                    self.error = jobs.describe(exc)
                self._notify()
            finally:
                with self._lock:
                    self.busy = False
                    if self._progress is progress:
                        self._progress = None
                    self._lock.notify_all()

    def _renderer(self, step, fields, options, progress):
        """The kept Renderer of ``step`` ("preview" or "full") updated to ``fields`` (core.Scene
        keyword arguments), or a new one when the render settings it was made with changed."""
        supersampling, shadow_options = options.get("supersampling", 1), dict(options.get("shadow_options") or {})
        threads = check_threads(options.get("threads"))
        renderer = self.renderers.get(step)
        if (renderer is not None and renderer.s == supersampling and renderer.shadow_options == shadow_options
                and renderer.threads == threads):
            return renderer.update(progress=progress, **fields)
        renderer = core.Renderer(core.Scene(**fields), supersampling, shadow_options, progress, cache=self.scene_cache,
                                 threads=threads)
        self.renderers[step] = renderer
        return renderer

    def _keeps_camera_pass(self, meshes, camera):
        """Whether the kept full-frame renderer has this camera and these meshes (the same objects):
        then an edit of lights, materials or settings keeps its geometry and camera pass, and the
        full frame comes about as fast as a reduced preview would, so the preview is skipped."""
        kept = self.renderers.get("full")
        if kept is None or not same_value(kept.scene.camera, camera):
            return False
        return len(kept.scene.meshes) == len(meshes) and all(a is b for a, b in zip(kept.scene.meshes, meshes))

    def _render_job(self, job, progress):
        parts, options, transparent, view, divisor, policy, record, export_seconds = job
        meshes, materials, lights, ambient, depth_cue, environment, ambient_source = parts
        full = view.camera
        final = policy.final_size(full.width, full.height, self._seconds_per_pixel)
        steps = [divisor, 1] if divisor > 1 and full.width * full.height > 64 * 64 else [1]
        final_camera = full if final == (full.width, full.height) else full.with_resolution(*final)
        if self._keeps_camera_pass(meshes, final_camera):
            steps = [1]
        variant = {k: v for k, v in options.items() if k not in ("supersampling", "shadow_options", "threads")}
        for step in steps:
            if step == 1:
                width, height = final
            else:
                width, height = max(1, full.width // step), max(1, full.height // step)
            camera = full if (width, height) == (full.width, full.height) else full.with_resolution(width, height)
            timings = None
            if record:
                timings = jobs.Timings(f"viewport {width}x{height}" + ("" if step == 1 else " (preview)"))
                if export_seconds is not None:
                    timings.add("export", export_seconds)
                    export_seconds = None
            fields = dict(meshes=meshes, materials=materials, lights=lights, camera=camera, ambient=ambient,
                          depth_cue=depth_cue, environment=environment, ambient_source=ambient_source)
            start = time.perf_counter()
            renderer = self._renderer("full" if step == 1 else "preview", fields, options, progress)
            # What core.render checks before any work (the kept renderer's memory is already in use).
            check_render(renderer.scene, variant.get("shadows", "none"), renderer.s,
                                     renderer.shadow_options)
            result = renderer.render(**variant)
            seconds = time.perf_counter() - start
            if timings is not None:
                timings.add("render", seconds)
                timings.add_core(result)
            alpha = result.alpha if transparent else np.ones_like(result.alpha)
            rgba = np.concatenate([result.color, alpha[..., None]], axis=-1)[::-1]
            with self._lock:
                if progress.cancelled:
                    raise core.Cancelled("superseded")
                self._frame_version += 1
                self.frame = Frame(np.ascontiguousarray(rgba, dtype=np.float32), view.placement,
                                   self._frame_version, step == 1, timings)
                self.last_render_seconds = seconds
                if step == 1:
                    self._seconds_per_pixel = seconds / max(1, width * height)
            self._notify()

    def _notify(self):
        if self._on_frame is not None:
            self._on_frame()


# --------------------------------------------------------------------------
# glue to the RenderEngine (main thread, bpy and gpu)
# --------------------------------------------------------------------------

# Sessions waiting for a redraw; the timer polls them.  Weak references, so a
# viewport closed by Blender is forgotten without our help.
_watched = weakref.WeakSet()
_POLL_SECONDS = 0.05


def _poll_redraw():
    """bpy.app.timers callback: redraw the 3D views whose session has a new image."""
    import bpy

    pending = False
    for session in list(_watched):
        frame = session.frame
        if frame is not None and frame.version != getattr(session, "shown_version", 0):
            pending = True
        if session.error != getattr(session, "shown_error", None):
            pending = True
    if pending:
        for window in bpy.context.window_manager.windows:
            for area in window.screen.areas:
                if area.type == "VIEW_3D":
                    area.tag_redraw()
    for session in list(_watched):
        _pending.extend(session.take_reports())
    if _pending:
        _flush_reports()
    return _POLL_SECONDS if _watched else None


# Messages for the Info editor, waiting for the reporter operator (main thread only).
_pending = []
_reporter = {"running": False, "since": 0.0}


def _flush_reports():
    """Hand the pending messages to the Info editor and the status bar.

    Only an operator run by the window manager puts reports there (an
    operator called from Python only prints them), so a tiny modal operator
    is started in a window: its ``modal`` reports the messages and ends.
    Without a window (background mode) they go to the console.
    """
    import bpy

    if _reporter["running"] and time.monotonic() - _reporter["since"] < 2.0:
        return  # it reports these too (unless its window went away: then start another)
    wm = bpy.context.window_manager
    window = wm.windows[0] if wm is not None and len(wm.windows) and not bpy.app.background else None
    if window is not None:
        try:
            with bpy.context.temp_override(window=window):
                bpy.ops.chiaro.viewport_report("INVOKE_DEFAULT")
            return
        except (RuntimeError, AttributeError):  # unregistered, or no context: the console
            pass
    for _level, message in _pending:
        print(message, flush=True)
    _pending.clear()


def _report_operator():
    import bpy

    class CHIARO_OT_viewport_report(bpy.types.Operator):
        """Show the viewport render's messages in the Info editor and the status bar"""

        bl_idname = "chiaro.viewport_report"
        bl_label = "Chiaro: Viewport Messages"
        bl_options = {"INTERNAL"}

        def invoke(self, context, event):
            wm = context.window_manager
            self._timer = wm.event_timer_add(0.01, window=context.window)
            wm.modal_handler_add(self)
            _reporter["running"], _reporter["since"] = True, time.monotonic()
            return {"RUNNING_MODAL"}

        def modal(self, context, event):
            if event.type != "TIMER":
                return {"PASS_THROUGH"}
            context.window_manager.event_timer_remove(self._timer)
            _reporter["running"] = False
            for level, message in _pending:
                self.report({level}, message)
            _pending.clear()
            return {"FINISHED"}

        def execute(self, context):
            for _level, message in _pending:
                print(message, flush=True)
            _pending.clear()
            return {"FINISHED"}

    return CHIARO_OT_viewport_report


_operator = None


def _ensure_timer():
    import bpy

    if not bpy.app.timers.is_registered(_poll_redraw):
        bpy.app.timers.register(_poll_redraw, first_interval=_POLL_SECONDS, persistent=False)


def _export_for_view(depsgraph, region, region_data, warnings=None, mesh_cache=None):
    """The exported scene for a viewport (its camera is replaced by each
    draw's :func:`view_camera`; the view is given so that a scene without a
    camera exports too).  With ``mesh_cache`` (a :class:`MeshCache`), the
    meshes whose geometry the depsgraph reports unchanged are not read again."""
    if mesh_cache is not None:
        mesh_cache.note_updates(depsgraph)
    scene = export.export_scene(depsgraph, view=(region_data.view_matrix, region_data.window_matrix,
                                                 max(1, region.width), max(1, region.height)),
                                warnings=warnings, mesh_cache=mesh_cache)
    if mesh_cache is not None:
        mesh_cache.forget_unseen()
    return scene


def _policy(prefs):
    return ResolutionPolicy(prefs.viewport_resolution, prefs.viewport_max_pixels, prefs.viewport_frame_budget)


def view_update(engine, context, depsgraph):
    """RenderEngine.view_update: the scene changed, export it again."""
    session = getattr(engine, "session", None)
    if session is None:
        session = engine.session = ViewportSession()
    _watched.add(session)
    _ensure_timer()
    prefs = preferences.get(context)
    scene = depsgraph.scene
    messages = []
    start = time.perf_counter()
    try:
        core_scene = _export_for_view(depsgraph, context.region, context.region_data, warnings=messages,
                                      mesh_cache=session.mesh_cache)
    except Exception as exc:
        session.set_error(jobs.describe(exc))
        return
    export_seconds = time.perf_counter() - start
    for message in messages:
        session.warnings.add_export(message)
    session.set_scene(core_scene, dict(scene.chiaro.render_options(), threads=prefs.threads or None),
                      scene.render.film_transparent,
                      prefs.viewport_preview_divisor, delay=prefs.viewport_delay, policy=_policy(prefs),
                      timings=prefs.show_timings, export_seconds=export_seconds)


def view_draw(engine, context, depsgraph):
    """RenderEngine.view_draw: queue the view's render, draw the newest image."""
    import gpu
    from gpu_extras.presets import draw_texture_2d

    session = getattr(engine, "session", None)
    if session is None:
        view_update(engine, context, depsgraph)
        session = engine.session
    region, region_data = context.region, context.region_data
    prefs = preferences.get(context)
    try:
        view = view_camera(region_data.view_matrix, region_data.window_matrix, region.width, region.height,
                           _policy(prefs).view_pixels())
    except core.SceneError as exc:
        session.set_error(jobs.describe(exc))
        view = None
    if view is not None:
        session.set_view(view)
    session.shown_error = session.error
    if session.error:
        engine.update_stats("", session.error)
    elif session.busy:
        engine.update_stats("", "Chiaro: rendering")
    else:
        engine.update_stats("", "")
    frame = session.frame
    if frame is None:
        return
    texture = getattr(session, "texture", None)
    if texture is None or getattr(session, "texture_version", None) != frame.version:
        start = time.perf_counter()
        h, w = frame.rgba.shape[:2]
        buffer = gpu.types.Buffer("FLOAT", w * h * 4, frame.rgba.reshape(-1))
        texture = session.texture = gpu.types.GPUTexture((w, h), format="RGBA16F", data=buffer)
        session.texture_version = frame.version
        if frame.timings is not None:
            frame.timings.add("write-back", time.perf_counter() - start)
            session.add_timing_line(frame.timings.line())
    session.shown_version = frame.version
    x0, y0, x1, y1 = frame.placement
    gpu.state.blend_set("ALPHA_PREMULT")
    engine.bind_display_space_shader(depsgraph.scene)
    draw_texture_2d(texture, (x0, y0), x1 - x0, y1 - y0)
    engine.unbind_display_space_shader()
    gpu.state.blend_set("NONE")


def free(engine):
    """The engine is going away (viewport closed or switched off Rendered)."""
    session = getattr(engine, "session", None)
    if session is not None:
        session.stop()
        _watched.discard(session)


def register():
    import bpy

    global _operator
    _operator = _report_operator()
    bpy.utils.register_class(_operator)


def unregister():
    """Stop every viewport worker and the redraw timer."""
    import bpy

    global _operator
    for session in list(_watched):
        session.stop()
    _watched.clear()
    if bpy.app.timers.is_registered(_poll_redraw):
        bpy.app.timers.unregister(_poll_redraw)
    if _operator is not None:
        bpy.utils.unregister_class(_operator)
        _operator = None
