"""The final render (F12, ``blender -b ... -f`` and ``-a``).

Data flows one way: the evaluated depsgraph -> :func:`addon.export.export_scene`
-> ``core.Scene`` -> :func:`core.render` -> the Blender render result
(Combined, plus the Depth, Normal and per-light shadow passes).
"""

import numpy as np

from ... import core
from .. import export, jobs, preferences

# Blender's render result stores rows bottom to top; core's row 0 is the top.
# Background depth: Cycles writes 1e10 where nothing is hit; inf would turn
# every compositor operation on the pass into NaN.
BACKGROUND_DEPTH = 1.0e10

COMBINED = "Combined"
DEPTH = "Depth"
NORMAL = "Normal"


def shadow_pass_name(light_name):
    """The pass holding S(p, l) of one light."""
    return f"Shadow {light_name}"


def render_size(render):
    """Pixel size of the final image: resolution times its percentage."""
    scale = render.resolution_percentage / 100.0
    return max(1, int(render.resolution_x * scale)), max(1, int(render.resolution_y * scale))


def wanted_passes(view_layer, settings, light_names):
    """(name, channels, chan_id, type) of every pass besides Combined that the
    view layer asks for, in the order they are written."""
    passes = []
    if view_layer.use_pass_z:
        passes.append((DEPTH, 1, "Z", "VALUE"))
    if view_layer.use_pass_normal:
        passes.append((NORMAL, 3, "XYZ", "VECTOR"))
    if settings.use_pass_shadow:
        passes += [(shadow_pass_name(name), 1, "X", "VALUE") for name in light_names]
    return passes


def register_passes(engine, scene, view_layer):
    """RenderEngine.update_render_passes: tell the compositor which outputs
    the Render Layers node has."""
    engine.register_pass(scene, view_layer, COMBINED, 4, "RGBA", "COLOR")
    names = light_names(scene, view_layer)
    for name, channels, chan_id, kind in wanted_passes(view_layer, scene.chiaro, names):
        engine.register_pass(scene, view_layer, name, channels, chan_id, kind)


def light_names(scene, view_layer):
    """Names of the lights a render of ``view_layer`` will have (for the
    compositor's sockets, before any depsgraph exists).

    The render itself names its shadow passes after ``Result.light_names``;
    this list matches it for lights that are objects of the view layer
    (instanced lights show up once rendered).
    """
    names_of = getattr(export, "export_light_names", None)
    if names_of is not None:
        return list(names_of(scene, view_layer))
    # scene.objects, not view_layer.objects: the latter is only filled once the
    # view layer was synced, and compositor sockets may be asked for earlier.
    return [ob.name for ob in scene.objects if ob.type == "LIGHT" and not ob.hide_render]


def _rows_up(image):
    """(H, W, C) core image -> (H*W*C,) float32 in Blender's bottom-up order."""
    return np.ascontiguousarray(image[::-1], dtype=np.float32).reshape(-1)


def pass_pixels(result, film_transparent):
    """Every pass of ``result`` as Blender's flat bottom-up arrays.

    Returns
    -------
    dict
        ``Combined`` (H*W*4,), ``Depth`` (H*W,), ``Normal`` (H*W*3,) and
        ``Shadow <light>`` (H*W,) float32 arrays.
    """
    color, alpha = result.color, result.alpha
    if not film_transparent:
        # An opaque film: the background (black in core) stays, alpha is 1,
        # as with Blender's own engines when Film > Transparent is off.
        alpha = np.ones_like(alpha)
    rgba = np.concatenate([color, alpha[..., None]], axis=-1)
    depth = np.where(np.isfinite(result.depth), result.depth, BACKGROUND_DEPTH)
    out = {COMBINED: _rows_up(rgba), DEPTH: _rows_up(depth[..., None]), NORMAL: _rows_up(result.normal)}
    for i, name in enumerate(result.light_names):
        out[shadow_pass_name(name)] = _rows_up(result.shadow[i][..., None])
    return out


def check_scene(scene):
    """Problems that stop a render, as a message for the user, or None."""
    if scene.camera is None:
        return ("Chiaro: the scene has no active camera; add a camera and make it the scene's "
                "camera (Scene properties > Camera)")
    return None


def render(engine, depsgraph):
    """RenderEngine.render: one frame of one view layer.

    core's warnings and the export's messages reach the Info editor once
    each (:class:`..jobs.CoreWarnings`); with Preferences > Print Timings the
    stages' durations follow them.
    """
    scene = depsgraph.scene
    view_layer = depsgraph.view_layer
    settings = scene.chiaro
    problem = check_scene(scene)
    if problem:
        engine.report({"ERROR"}, problem)
        return
    width, height = render_size(scene.render)
    progress = jobs.EngineProgress(engine)
    timings = jobs.Timings(f"render {width}x{height}")
    found = jobs.CoreWarnings()
    try:
        with jobs.capture_warnings(found):
            engine.update_stats("Chiaro", "exporting the scene")
            messages = []
            with timings.stage("export"):
                core_scene = export.export_scene(depsgraph, camera_object=scene.camera,
                                                 resolution=(width, height),
                                                 progress=progress.stage(0.0, 0.1), warnings=messages)
            for message in messages:
                found.add_export(message)
            with timings.stage("render"):
                result = core.render(core_scene, progress=progress.stage(0.1, 0.98), **settings.render_options(),
                                     threads=preferences.get().threads or None)
            timings.add_core(result)
    except core.Cancelled:
        return
    except Exception as exc:  # every failure reaches the user as one line, never a traceback
        found.report(engine.report)
        engine.report({"ERROR"}, jobs.describe(exc))
        return
    found.report(engine.report)
    with timings.stage("write-back"):
        write_result(engine, view_layer, settings, result, scene.render.film_transparent)
    engine.update_progress(1.0)
    if preferences.get().show_timings:
        jobs.publish_timings(timings, engine.report)


def write_result(engine, view_layer, settings, result, film_transparent):
    """Copy ``result`` into the engine's render result, pass by pass."""
    height, width = result.alpha.shape
    layer_name = view_layer.name
    extra = wanted_passes(view_layer, settings, result.light_names)
    for name, channels, chan_id, _kind in extra:
        if name.startswith("Shadow "):
            # Depth and Normal come with the view layer's pass flags; the
            # shadow passes are Chiaro's own.
            engine.add_pass(name, channels, chan_id, layer=layer_name)
    pixels = pass_pixels(result, film_transparent)
    blender_result = engine.begin_result(0, 0, width, height, layer=layer_name)
    try:
        layer = blender_result.layers[0]
        for render_pass in layer.passes:
            data = pixels.get(render_pass.name)
            if data is not None and data.size == width * height * render_pass.channels:
                render_pass.rect.foreach_set(data)
    finally:
        engine.end_result(blender_result)
