"""Operators: Chiaro: Compare and Chiaro: Export Scene (File > Export).

``chiaro.compare`` renders the chosen variants of the active camera's view
into one labelled image, the Image datablock "Chiaro Comparison" (Chiaro's
own, marked by :data:`images.OWNER_PROPERTY`; a user's image of that name is
left alone and Chiaro's gets the next free name):

- mode ``lighting_shading``: a grid of lighting models (rows) by shading
  modes (columns), with the scene's shadow technique (:func:`core.compare`);
- mode ``shadows``: core's shadow sheet, one column per shadow technique,
  each captioned with its score against ray-traced shadows, and below it
  where it differs from them;
- mode ``reflections``: core's reflections sheet (``python -m core
  reflections``): the reflective materials as environment map, reflection
  cube map and ray-traced mirror, with the scene's lighting model, shading
  mode and shadow technique, the errors against the mirror below.

From the UI (button, F3 search) it runs modal: the work happens in a
background thread, the progress shows in the cursor and the status bar, and
Esc cancels.  From scripts (``bpy.ops.chiaro.compare(...)``) it runs to the
end before it returns.  The user's scene is only read.

The result opens in an Image Editor zoomed to fit the whole image
(:func:`show_result`): a free Image Editor of the current window, else the
one that shows the comparison already, else a new window (the user's layout
is never changed).  In background mode nothing opens.  core's warnings reach
the Info editor once per object (:class:`.jobs.CoreWarnings`), never as
Python warnings with their source line.

``chiaro.export_scene`` writes the scene as core's scene file (.npz), which
``python -m core render`` renders without Blender.
"""

import threading

import bpy
from bpy.props import EnumProperty, IntProperty, StringProperty

from .. import core
from . import export, images, jobs, preferences
from .engine import final
from .properties import (
    COMPARE_MODE_ITEMS,
    COMPARE_SHADOW_ITEMS,
    LIGHTING_ITEMS,
    PATH_OPTIONS,
    SHADING_ITEMS,
    identifiers,
)

COMPARISON_IMAGE = "Chiaro Comparison"


class CompareError(Exception):
    """A problem the user can fix; the message says how."""


# --------------------------------------------------------------------------
# the work, without bpy (runs in the background thread)
# --------------------------------------------------------------------------

def _ordered(chosen, items):
    """The chosen identifiers in the order of the enum (sets have none)."""
    return [name for name in identifiers(items) if name in chosen]


def compute(scene, mode, lighting, shading, shadows, options, progress=None, found=None):
    """The comparison image of ``scene`` (pure core work, thread-safe).

    ``found`` (a :class:`.jobs.CoreWarnings`) collects core's warnings of this
    thread, once per object; without it they go where Python sends them.

    Returns
    -------
    (H, W, 3) float32 linear RGB
    """
    if found is not None:
        with jobs.capture_warnings(found):
            return compute(scene, mode, lighting, shading, shadows, options, progress)
    if mode == "shadows":
        # core's shadow sheet: each technique's render, its score against the
        # ray-traced shadows, and the mismatch picture; unavailable ones say so.
        from ..core.explain.sheet import shadow_sheet

        image, _scores, _results = shadow_sheet(scene, shadows, options["shadow_options"], progress,
                                                lighting=options["lighting"], shading=options["shading"],
                                                supersampling=options["supersampling"])
        return image
    if mode == "reflections":
        # core's reflections sheet: environment map, cube map and mirror, scored against the mirror.
        from ..core.explain.reflections import render_sheet

        return render_sheet(scene, lighting=options["lighting"], shading=options["shading"],
                            shadows=options["shadows"], supersampling=options["supersampling"],
                            shadow_options=options["shadow_options"], progress=progress).image
    kwargs = dict(options)
    kwargs.pop("lighting", None)
    kwargs.pop("shading", None)
    return core.compare(scene, lighting=lighting, shading=shading, progress=progress, **kwargs).image


# --------------------------------------------------------------------------
# showing the result
# --------------------------------------------------------------------------

def _image_editor(screen, image, free_only=True):
    """An Image Editor of ``screen`` that shows ``image`` or (``free_only``) nothing."""
    if screen is None:
        return None
    for area in screen.areas:
        if area.type != "IMAGE_EDITOR":
            continue
        shown = area.spaces.active.image
        if shown == image or (free_only and shown is None):
            return area
    return None


INFO_LOG_SHIFT = 480    # screen.info_log_show centres its window this many pixels above the cursor


def _open_window(context, cursor=None):
    """A new temporary window whose one area becomes an Image Editor; the user's windows keep
    their layout.  Returns (window, area) or (None, None).

    The window is Blender's temporary kind (``screen.info_log_show`` opens one, about 900 x 580
    at UI scale 1): Blender frees its screen when it is closed.  ``wm.window_new`` would open a
    larger one, but a window of that kind leaves its screen ("temp") behind in
    ``bpy.data.screens`` when closed, one more after every Compare, and a screen of a workspace
    cannot be removed from Python without switching the user's window.  The Info log's window
    opens centred :data:`INFO_LOG_SHIFT` pixels above the cursor, so the cursor is put where
    that centres it on the current window first, and back at ``cursor`` ((x, y) in the
    window, or None: left over the new window) afterwards.
    """
    wm = context.window_manager
    before = {window.as_pointer() for window in wm.windows}
    window = context.window
    area = max(window.screen.areas, key=lambda a: a.width * a.height) if window.screen else None
    try:
        window.cursor_warp(window.width // 2, max(window.height // 2 - INFO_LOG_SHIFT, 0))
        with context.temp_override(window=window, area=area):
            bpy.ops.screen.info_log_show()
    except RuntimeError:
        return None, None
    finally:
        if cursor is not None:
            window.cursor_warp(*cursor)
    new = [w for w in wm.windows if w.as_pointer() not in before]
    if not new or new[0].screen is None or not new[0].screen.areas:
        return None, None
    window = new[0]
    area = max(window.screen.areas, key=lambda a: a.width * a.height)
    area.type = "IMAGE_EDITOR"
    return window, area


def _fit(window, area):
    """Zoom ``area``'s Image Editor so the whole image fits (``image.view_all(fit_view=True)``)."""
    region = next((r for r in area.regions if r.type == "WINDOW"), None)
    if region is None or region.width < 2 or region.height < 2:
        return False
    # No screen=: Blender 4.3 refuses to override with a new window's temporary screen (the window implies it).
    with bpy.context.temp_override(window=window, area=area, region=region):
        bpy.ops.image.view_all(fit_view=True)
    return True


def _fit_later(image_name):
    """Fit every Image Editor showing ``image_name`` once Blender has laid out
    a newly opened window (its regions get their size at the first redraw)."""
    def fit():
        wm = bpy.context.window_manager
        for window in (wm.windows if wm is not None else ()):
            for area in window.screen.areas:
                if area.type == "IMAGE_EDITOR":
                    shown = area.spaces.active.image
                    if shown is not None and shown.name == image_name:
                        _fit(window, area)
        return None

    for delay in (0.05, 0.4):
        bpy.app.timers.register(fit, first_interval=delay)


def show_result(context, image, cursor=None):
    """Show ``image`` in an Image Editor zoomed to fit; nothing without a UI.

    Uses, in this order: an Image Editor of the current window that shows
    ``image`` or no image; an Image Editor of any window that shows
    ``image``; a new window (:func:`_open_window`; ``cursor``: the mouse position to restore).

    Returns
    -------
    bpy.types.Area or None (background mode, no window)
    """
    if bpy.app.background or context.window is None or context.window_manager is None:
        return None
    window, area = context.window, _image_editor(context.window.screen, image)
    if area is None:
        for other in context.window_manager.windows:
            area = _image_editor(other.screen, image, free_only=False)
            if area is not None:
                window = other
                break
    if area is None:
        window, area = _open_window(context, cursor)
    if area is None:
        return None
    space = area.spaces.active
    space.image = image
    if hasattr(space, "mode"):
        space.mode = "VIEW"
    _fit(window, area)
    _fit_later(image.name)
    area.tag_redraw()
    return area


# --------------------------------------------------------------------------
# the operator
# --------------------------------------------------------------------------

class CHIARO_OT_compare(bpy.types.Operator):
    """Render the chosen lighting models and shading modes (or shadow techniques)
    of the active camera's view side by side into the Image "Chiaro Comparison\""""

    bl_idname = "chiaro.compare"
    bl_label = "Chiaro: Compare"
    bl_options = {"REGISTER"}

    mode: EnumProperty(name="Mode", items=COMPARE_MODE_ITEMS, default="lighting_shading",
                       description="What to put side by side (default: the scene's Chiaro setting)")
    lighting: EnumProperty(name="Lighting Models", items=LIGHTING_ITEMS, options={"ENUM_FLAG"},
                           default={"phong", "blinn_phong", "cook_torrance"},
                           description="Rows of the grid (default: the scene's Chiaro setting)")
    shading: EnumProperty(name="Shading Modes", items=SHADING_ITEMS, options={"ENUM_FLAG"},
                          default={"flat", "gouraud", "phong"},
                          description="Columns of the grid (default: the scene's Chiaro setting)")
    shadows: EnumProperty(name="Shadow Techniques", items=COMPARE_SHADOW_ITEMS, options={"ENUM_FLAG"},
                          default={"raytraced", "shadow_map", "psm", "shadow_volume"},
                          description="Cells of the shadow comparison (default: the scene's Chiaro setting)")
    filepath: StringProperty(name="File Path", subtype="FILE_PATH", default="", options=PATH_OPTIONS,
                             description="Also save the image here ('//' = next to the .blend; .png or .exr)")
    resolution_percentage: IntProperty(name="Cell Size", subtype="PERCENTAGE", default=0, min=0,
                                       max=100,
                                       description="Cell size in percent of the render resolution "
                                                   "(0 = the scene's Chiaro setting)")

    @classmethod
    def poll(cls, context):
        return context.scene is not None

    # -- choices ---------------------------------------------------------------
    def _choice(self, name, scene_value):
        return getattr(self, name) if self.properties.is_property_set(name) else scene_value

    def _choices(self, context):
        settings = context.scene.chiaro
        mode = self._choice("mode", settings.compare_mode)
        lighting = _ordered(self._choice("lighting", settings.compare_lighting), LIGHTING_ITEMS)
        shading = _ordered(self._choice("shading", settings.compare_shading), SHADING_ITEMS)
        shadows = _ordered(self._choice("shadows", settings.compare_shadows), COMPARE_SHADOW_ITEMS)
        percentage = self.resolution_percentage or settings.compare_resolution_percentage
        filepath = self.filepath if self.properties.is_property_set("filepath") else settings.compare_filepath
        if mode == "lighting_shading" and (not lighting or not shading):
            raise CompareError("Chiaro: choose at least one lighting model and one shading mode to compare")
        if mode == "shadows" and not shadows:
            raise CompareError("Chiaro: choose at least one shadow technique to compare")
        return mode, lighting, shading, shadows, percentage, filepath

    # -- stages ----------------------------------------------------------------
    def _prepare(self, context):
        """Validate, export (main thread); return the arguments of :func:`compute`."""
        scene = context.scene
        mode, lighting, shading, shadows, percentage, filepath = self._choices(context)
        problem = final.check_scene(scene)
        if problem:
            raise CompareError(problem)
        if filepath.startswith("//") and not bpy.data.filepath:
            raise CompareError(f"Chiaro: the file path {filepath!r} is relative to the .blend file, which is "
                               "not saved yet; save the .blend file first or give an absolute path")
        if filepath and images.check_path(filepath):
            raise CompareError(f"Chiaro: {images.check_path(filepath)}")
        width, height = final.render_size(scene.render)
        width = max(1, round(width * percentage / 100))
        height = max(1, round(height * percentage / 100))
        depsgraph = context.evaluated_depsgraph_get()
        messages = []
        try:
            with self._timings.stage("export"), jobs.capture_warnings(self._found):
                core_scene = export.export_scene(depsgraph, camera_object=scene.camera,
                                                 resolution=(width, height), warnings=messages)
        except core.SceneError as exc:
            raise CompareError(f"Chiaro: {exc}") from None
        finally:
            for message in messages:
                self._found.add_export(message)
        if core_scene.triangle_count == 0:
            raise CompareError("Chiaro: Scene: nothing to render; no visible object has faces; add a mesh "
                               "with faces or make one visible in renders")
        self._filepath = filepath
        return core_scene, mode, lighting, shading, shadows, scene.chiaro.render_options()

    def _begin(self):
        """Fresh warning and timing records for this run."""
        self._found = jobs.CoreWarnings()
        self._timings = jobs.Timings("compare")

    def _finish(self, context, rgb, cursor=None):
        self._found.report(self.report)
        with self._timings.stage("write-back"):
            image = images.show_linear(COMPARISON_IMAGE, rgb)
            message = f"Chiaro: comparison in Image '{image.name}' ({image.size[0]}x{image.size[1]})"
            if image.name != COMPARISON_IMAGE:
                message += f" (the Image '{COMPARISON_IMAGE}' is not Chiaro's and was left as it is)"
            if self._filepath:
                path = bpy.path.abspath(self._filepath)
                images.save_linear(image, rgb, path)
                message += f", saved to {path}"
        self._timings.label = f"compare {image.size[0]}x{image.size[1]}"
        show_result(context, image, cursor)
        self.report({"INFO"}, message)
        if preferences.get(context).show_timings:
            jobs.publish_timings(self._timings, self.report)

    def _fail(self, exc):
        """Report ``exc`` as one line (never a traceback in the UI); returns {'CANCELLED'}."""
        found = getattr(self, "_found", None)
        if found is not None:
            found.report(self.report)
        if isinstance(exc, core.Cancelled):
            self.report({"WARNING"}, "Chiaro: comparison cancelled")
        elif isinstance(exc, CompareError):
            self.report({"ERROR"}, str(exc))
        else:  # one line for the user, the traceback to the console
            self.report({"ERROR"}, jobs.describe(exc))
        return {"CANCELLED"}

    # -- execute (scripts, background mode) -------------------------------------
    def execute(self, context):
        wm = context.window_manager
        self._begin()
        try:
            args = self._prepare(context)
            wm.progress_begin(0, 100)
            try:
                with self._timings.stage("render"):
                    rgb = compute(*args, progress=lambda f, m="": wm.progress_update(int(100 * f)),
                                  found=self._found)
            finally:
                wm.progress_end()
            self._finish(context, rgb)
        except Exception as exc:
            return self._fail(exc)
        return {"FINISHED"}

    # -- invoke + modal (UI): the work in a thread, Esc cancels ------------------
    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        self._begin()
        try:
            args = self._prepare(context)
        except Exception as exc:
            return self._fail(exc)
        self._progress = jobs.FlagProgress()
        self._outcome = {}
        timings, found = self._timings, self._found

        def work():
            try:
                with timings.stage("render"):
                    self._outcome["rgb"] = compute(*args, progress=self._progress, found=found)
            except BaseException as exc:  # handed to the main thread
                self._outcome["error"] = exc

        self._thread = threading.Thread(target=work, name="Chiaro compare", daemon=True)
        wm = context.window_manager
        wm.progress_begin(0, 100)
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.modal_handler_add(self)
        self._thread.start()
        return {"RUNNING_MODAL"}

    def _end_modal(self, context):
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)

    def modal(self, context, event):
        if event.type == "ESC":
            self._progress.cancel()
            self._thread.join()
            self._end_modal(context)
            self.report({"WARNING"}, "Chiaro: comparison cancelled")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        if self._thread.is_alive():
            context.window_manager.progress_update(int(100 * self._progress.fraction))
            if context.workspace is not None:
                context.workspace.status_text_set(
                    f"Chiaro: comparing ({int(100 * self._progress.fraction)}%, {self._progress.message}); "
                    "Esc cancels")
            return {"RUNNING_MODAL"}
        self._end_modal(context)
        error = self._outcome.get("error")
        if error is not None:
            return self._fail(error)
        try:
            self._finish(context, self._outcome["rgb"], (event.mouse_x, event.mouse_y))
        except Exception as exc:
            return self._fail(exc)
        return {"FINISHED"}


# --------------------------------------------------------------------------
# File > Export / F3 "Chiaro: Export Scene"
# --------------------------------------------------------------------------

class CHIARO_OT_export_scene(bpy.types.Operator):
    """Write the scene as Chiaro's core scene file (.npz), which `python -m core render` renders without Blender"""

    bl_idname = "chiaro.export_scene"
    bl_label = "Chiaro: Export Scene"
    bl_options = {"REGISTER"}

    filepath: StringProperty(name="File Path", subtype="FILE_PATH", default="")
    filter_glob: StringProperty(default="*.npz", options={"HIDDEN"})

    def invoke(self, context, event):
        if not self.filepath:
            blend = bpy.data.filepath
            stem = bpy.path.display_name_from_filepath(blend) if blend else "scene"
            self.filepath = stem + ".npz"
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        if not self.filepath:
            self.report({"ERROR"}, "Chiaro: Export Scene needs a file path (filepath='scene.npz')")
            return {"CANCELLED"}
        path = bpy.path.abspath(self.filepath)
        if not path.lower().endswith(".npz"):
            path += ".npz"
        warnings = []
        try:
            scene = export.write_scene_file(context.evaluated_depsgraph_get(), path, warnings=warnings)
        except (core.SceneError, OSError) as exc:
            self.report({"ERROR"}, f"Chiaro: {exc}")
            return {"CANCELLED"}
        for message in warnings:
            self.report({"WARNING"}, message)
        self.report({"INFO"}, f"Chiaro: wrote {scene.triangle_count} triangles, {len(scene.lights)} lights "
                              f"to {path}")
        return {"FINISHED"}


def _menu_export(self, context):
    self.layout.operator(CHIARO_OT_export_scene.bl_idname, text="Chiaro Scene (.npz)")


_CLASSES = (CHIARO_OT_compare, CHIARO_OT_export_scene)


def register():
    for cls in _CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.TOPBAR_MT_file_export.append(_menu_export)


def unregister():
    bpy.types.TOPBAR_MT_file_export.remove(_menu_export)
    for cls in reversed(_CLASSES):
        bpy.utils.unregister_class(cls)
