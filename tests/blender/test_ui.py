"""The extension as a user meets it: panels, preferences, warnings, Compare's result.

- every panel draws for every engine setting (through a recording layout:
  the bpy module has no UI), with labels that fit Blender's default width,
  one Compare button and tooltips that say what a setting does first;
- Update Delay delays the viewport, Print Timings prints per-stage timings,
  the Viewport Resolution preference fills the region;
- core's warnings reach the user once per object per render, in words, and
  never as Python warnings;
- Compare in background mode opens nothing and fails nothing.
"""

import re
import threading
import time
import types
import warnings

import numpy as np
import pytest

# The widest texts that fit Blender's default Properties editor (277 px in the
# factory layout of a 1600 x 900 window, 247 px of it for panels): labels of
# the property split take 40%, values 60%, a full-width row all of it.
LABEL_CHARS = 13
VALUE_CHARS = 15
ROW_CHARS = 30


# --------------------------------------------------------------------------
# a layout that records what a panel draws
# --------------------------------------------------------------------------

class RecordingLayout:
    """The part of ``bpy.types.UILayout`` Chiaro's panels use; every prop is
    checked against the data's RNA (a typo fails here, as Blender would show
    "property not found")."""

    def __init__(self, log, parent=None):
        self.log = log
        self.use_property_split = parent.use_property_split if parent is not None else False
        self.use_property_decorate = True
        self.active = True
        self.enabled = True

    def _child(self, *args, **kwargs):
        return RecordingLayout(self.log, self)

    column = row = box = split = _child

    def prop(self, data, name, text=None, expand=False, **kwargs):
        rna = data.bl_rna.properties.get(name)
        assert rna is not None, f"{data!r} has no property {name!r}"
        self.log.append(types.SimpleNamespace(kind="prop", data=data, name=name, rna=rna,
                                              label=rna.name if text is None else text,
                                              split=self.use_property_split, expand=expand))

    def operator(self, idname, text=None, icon="NONE", **kwargs):
        self.log.append(types.SimpleNamespace(kind="operator", idname=idname, text=text))
        return types.SimpleNamespace()

    def label(self, text="", icon="NONE", **kwargs):
        self.log.append(types.SimpleNamespace(kind="label", text=text))

    def separator(self, **kwargs):
        pass


class _PanelSelf:
    """``self`` of a Panel's draw: its layout plus the panel's own methods."""

    def __init__(self, cls, layout):
        self.layout = layout
        self._cls = cls

    def __getattr__(self, name):
        attr = getattr(self._cls, name)
        return attr.__get__(self) if callable(attr) else attr


def _draw(cls, context):
    log = []
    fake = _PanelSelf(cls, RecordingLayout(log))
    if hasattr(cls, "draw_header"):
        cls.draw_header(fake, context)
    cls.draw(fake, context)
    return log


def _context(bpy, scene, material=None, light=None):
    return types.SimpleNamespace(scene=scene, view_layer=bpy.context.view_layer, material=material,
                                 light=light, engine=scene.render.engine, preferences=bpy.context.preferences)


def _check_item(item, where):
    """Texts that fit, and a tooltip that says what the setting does first."""
    rna = item.rna
    width = (LABEL_CHARS if item.split else ROW_CHARS)
    if item.label:
        assert len(item.label) <= width, f"{where}: label {item.label!r} is cut off at the default width"
    ours = item.data.bl_rna.identifier.startswith("Chiaro")   # Blender's own settings have Blender's tooltips
    if rna.type == "ENUM":
        value_width = VALUE_CHARS if item.split else ROW_CHARS
        for enum_item in rna.enum_items:
            assert len(enum_item.name) <= value_width, \
                f"{where}: {item.name} shows {enum_item.name!r}, cut off at the default width"
            if ours:
                _check_tooltip(enum_item.description, f"{where}: {item.name} = {enum_item.identifier}")
    if ours:
        _check_tooltip(rna.description, f"{where}: {item.name}")


def _check_tooltip(text, where):
    assert text, f"{where}: no tooltip"
    # Not a symbol definition first ("C_A: ...", "alpha_a: ..."), and the slide comes after the words.
    assert not re.match(r"^[A-Za-z]+(_[A-Za-z]+)?:", text), f"{where}: the tooltip starts with a symbol: {text!r}"
    slide = text.find("slide")
    assert slide == -1 or slide > 25, f"{where}: the tooltip cites the slide before it says what it does: {text!r}"


def _render_panels(ui):
    return [cls for cls in ui._CLASSES if getattr(cls, "bl_context", "") == "render"]


def test_render_panels_draw_for_every_setting(bpy, chiaro, simple_scene):
    ui = chiaro.addon.ui
    props = chiaro.addon.properties
    scene = simple_scene
    settings = scene.chiaro
    context = _context(bpy, scene)
    combos = 0
    for lighting in props.identifiers(props.LIGHTING_ITEMS):
        for shadows in props.identifiers(props.SHADOW_ITEMS):
            for mode in props.identifiers(props.COMPARE_MODE_ITEMS):
                settings.lighting, settings.shadows, settings.compare_mode = lighting, shadows, mode
                settings.use_depth_cue = combos % 2 == 0
                settings.ambient_source = ("world", "constant")[combos % 2]
                drawn = []
                for cls in _render_panels(ui):
                    assert cls.poll(context), f"{cls.__name__} is hidden with the Chiaro engine"
                    drawn += [(cls.__name__, item) for item in _draw(cls, context)]
                for where, item in drawn:
                    if item.kind == "prop":
                        _check_item(item, where)
                shown = {item.name for _w, item in drawn if item.kind == "prop"}
                assert ("distribution" in shown) == (lighting == "cook_torrance")
                assert ("shadow_map_resolution" in shown) == (shadows in ("shadow_map", "psm"))
                assert ("shadow_volume_mode" in shown) == (shadows == "shadow_volume")
                for soft in ("soft_shadow_rays", "soft_shadow_seed", "soft_shadow_adaptive"):
                    assert (soft in shown) == (shadows == "raytraced"), soft
                assert ("terminator_offset" in shown) == (shadows != "none")
                assert ("shadow_filter" in shown) == (shadows in ("shadow_map", "psm"))
                assert ("pcss_search_samples" in shown) == (shadows in ("shadow_map", "psm"))   # PCSS: the default
                assert ("compare_shadows" in shown) == (mode == "shadows")
                assert ("compare_lighting" in shown) == (mode == "lighting_shading")   # reflections: the scene's
                # One Compare button in the Render properties' Chiaro panel and its sub-panels.
                buttons = [item for _w, item in drawn if item.kind == "operator" and item.idname == "chiaro.compare"]
                assert len(buttons) == 1, f"{len(buttons)} Compare buttons in the Chiaro render panels"
                # The ambient colour is named with its symbol, not by the symbol alone: the
                # constant as an editable row, the world's C_A as the value in use.
                if settings.ambient_source == "constant":
                    ambient = [item.label for _w, item in drawn if item.kind == "prop" and item.name == "ambient"]
                else:
                    ambient = [item.text for _w, item in drawn if item.kind == "label" and item.text == "Ambient (C_A)"]
                assert ambient == ["Ambient (C_A)"]
                combos += 1
    assert combos == 3 * 5 * 3          # lighting models x shadow techniques x Compare's three modes


def test_material_and_light_panels_draw_for_every_setting(bpy, chiaro, simple_scene):
    ui = chiaro.addon.ui
    scene = simple_scene
    material = bpy.data.materials["Red"]
    for override in (False, True):
        material.chiaro.use_override = override
        for item in _draw(ui.CHIARO_PT_material, _context(bpy, scene, material=material)):
            if item.kind == "prop":
                _check_item(item, "CHIARO_PT_material")
            elif item.kind == "label":
                assert len(item.text) <= 2 * ROW_CHARS
    kinds = 0
    for kind in ("POINT", "SPOT", "SUN", "AREA"):
        light = bpy.data.lights.new(f"Test {kind}", kind)
        try:
            for mode in ("inverse_square", "lecture"):
                for explicit in (False, True):
                    light.chiaro.attenuation_mode = mode
                    if hasattr(light.chiaro, "use_spot_exponent"):
                        light.chiaro.use_spot_exponent = explicit
                    context = _context(bpy, scene, light=light)
                    assert ui.CHIARO_PT_light.poll(context)
                    drawn = _draw(ui.CHIARO_PT_light, context)
                    for item in drawn:
                        if item.kind == "prop":
                            _check_item(item, f"CHIARO_PT_light ({kind})")
                    shown = {item.name for item in drawn if item.kind == "prop"}
                    assert ("attenuation_linear" in shown) == (mode == "lecture" and kind != "SUN")
                    # The light's size as Chiaro uses it: the area's shape and size (not with the
                    # lecture's attenuation, which exports a spot at the centre), a radius, an angle.
                    assert ("shape" in shown) == ("size" in shown) == (kind == "AREA" and mode != "lecture")
                    assert ("shadow_soft_size" in shown) == (kind in ("POINT", "SPOT"))
                    assert ("angle" in shown) == (kind == "SUN")
                    for item in drawn:
                        if item.kind == "label":
                            assert len(item.text) <= ROW_CHARS, f"CHIARO_PT_light ({kind}): {item.text!r}"
            if kind == "AREA":
                light.chiaro.attenuation_mode = "inverse_square"
                for shape in ("SQUARE", "RECTANGLE", "DISK", "ELLIPSE"):
                    light.shape = shape
                    shown = {item.name for item in _draw(ui.CHIARO_PT_light, _context(bpy, scene, light=light))
                             if item.kind == "prop"}
                    assert ("size_y" in shown) == (shape in ("RECTANGLE", "ELLIPSE")), shape

                def texts(light=light):
                    return [item.text for item in _draw(ui.CHIARO_PT_light, _context(bpy, scene, light=light))
                            if item.kind == "label"]

                assert not any("Spread" in t for t in texts())
                light.spread = 1.0
                assert any("Spread is ignored" in t for t in texts())
            kinds += 1
        finally:
            bpy.data.lights.remove(light)
    assert kinds == 4


def test_soft_shadow_settings_reach_cores_shadow_options(bpy, chiaro, simple_scene):
    settings = simple_scene.chiaro
    core = chiaro.core
    opts = settings.render_options()["shadow_options"]
    # The defaults are core's own.
    defaults = core.shadows.validated_options({})
    soft_keys = {"soft_shadow_rays": "soft_shadow_rays", "soft_shadow_seed": "soft_shadow_seed",
                 "terminator_offset": "terminator_offset", "shadow_filter": "shadow_filter",
                 "pcss_search_samples": "pcss_search_samples", "pcss_filter_samples": "pcss_filter_samples",
                 "shadow_volume_light_samples": "volume_light_samples"}       # setting: core's option
    for key in soft_keys.values():
        assert opts[key] == defaults[key], key
    assert opts["soft_shadow_adaptive"] is defaults["soft_shadow_adaptive"] is True
    settings.soft_shadow_rays, settings.soft_shadow_seed, settings.terminator_offset = 64, 7, 0.0
    settings.soft_shadow_adaptive = False
    opts = settings.render_options()["shadow_options"]
    assert (opts["soft_shadow_rays"], opts["soft_shadow_seed"], opts["terminator_offset"]) == (64, 7, 0.0)
    assert opts["soft_shadow_adaptive"] is False
    checked = core.shadows.validated_options(opts)         # every key is one core knows, in range
    assert checked["soft_shadow_rays"] == 64 and checked["terminator_offset"] == 0.0
    # The bounds of the settings are core's (a value Blender accepts is one core accepts).
    for name, option in soft_keys.items():
        rna = settings.bl_rna.properties[name]
        values = [item.identifier for item in rna.enum_items] if rna.type == "ENUM" else [rna.hard_min, rna.hard_max]
        for value in values:
            core.shadows.validated_options({option: type(opts[option])(value)})
    # Each filter shows its own taps in the Shadows panel.
    settings.shadows = "shadow_map"
    for shadow_filter, rows in (("pcf", set()), ("pcf_sized", {"pcss_filter_samples"}),
                                ("pcss", {"pcss_search_samples", "pcss_filter_samples"})):
        settings.shadow_filter = shadow_filter
        assert settings.render_options()["shadow_options"]["shadow_filter"] == shadow_filter
        drawn = _draw(chiaro.addon.ui.CHIARO_PT_shadows, _context(bpy, simple_scene))
        shown = {item.name for item in drawn if item.kind == "prop"}
        assert shown & {"pcss_search_samples", "pcss_filter_samples"} == rows, shadow_filter
        for item in drawn:
            if item.kind == "prop":
                _check_item(item, f"CHIARO_PT_shadows ({shadow_filter})")
    settings.shadow_filter = "pcss"
    # And they change the render: one soft-shadow ray per pixel is noisier than 64.
    light = next(o for o in simple_scene.objects if o.type == "LIGHT")
    light.data.shadow_soft_size = 0.8
    settings.shadows = "raytraced"
    depsgraph = bpy.context.evaluated_depsgraph_get()
    core_scene = chiaro.addon.export.export_scene(depsgraph)
    shadows = {}
    for rays in (1, 64):
        settings.soft_shadow_rays = rays
        shadows[rays] = core.render(core_scene, **settings.render_options()).shadow[0]
    penumbra = (shadows[64] > 0.05) & (shadows[64] < 0.95)
    assert penumbra.sum() > 20
    assert np.all(np.isin(shadows[1], (0.0, 1.0)))           # one ray: hit or miss
    assert not np.array_equal(shadows[1], shadows[64])


def test_preferences_draw_and_every_preference_is_read(bpy, chiaro):
    prefs_module = chiaro.addon.preferences
    prefs = prefs_module.get()
    assert prefs is not prefs_module._Defaults, "the extension's preferences are not found by its package"

    class _Self:
        def __init__(self):
            self.layout = RecordingLayout([])

        def __getattr__(self, name):
            return getattr(prefs, name)

    fake = _Self()
    prefs_module.ChiaroPreferences.draw(fake, bpy.context)
    drawn = {item.name for item in fake.layout.log if item.kind == "prop"}
    names = {p.identifier for p in prefs.bl_rna.properties if p.identifier not in ("rna_type", "bl_idname")}
    assert drawn == names
    for item in fake.layout.log:  # (the Preferences window is wide: only the tooltips are checked)
        _check_tooltip(item.rna.description, f"preferences: {item.name}")
        for enum_item in getattr(item.rna, "enum_items", ()):
            _check_tooltip(enum_item.description, f"preferences: {item.name} = {enum_item.identifier}")
    # Each one is read outside this module (the engine, the operators).
    import inspect

    sources = "".join(inspect.getsource(m) for m in (chiaro.addon.engine.viewport, chiaro.addon.engine.final,
                                                     chiaro.addon.operators))
    for name in names:
        assert re.search(rf"(prefs|get\([a-z]*\))\.{name}\b", sources), f"nothing reads the preference {name!r}"
    assert prefs.viewport_resolution == "ADAPTIVE" and prefs.viewport_frame_budget == pytest.approx(0.5)


# --------------------------------------------------------------------------
# the viewport: Update Delay, resolution, timings
# --------------------------------------------------------------------------

def _camera_view(bpy, scene, width, height):
    depsgraph = bpy.context.evaluated_depsgraph_get()
    cam = scene.camera
    return (np.array(cam.matrix_world.inverted()),
            np.array(cam.calc_matrix_camera(depsgraph, x=width, y=height)))


def _session_frames(viewport):
    frames = []
    session = viewport.ViewportSession(on_frame=lambda: frames.append((time.monotonic(), session.frame)))
    return session, frames


def test_update_delay_postpones_the_viewport_render(bpy, chiaro, simple_scene):
    viewport = chiaro.addon.engine.viewport
    scene = simple_scene
    scene.chiaro.shadows = "none"
    width, height = 80, 60
    view, window = _camera_view(bpy, scene, width, height)
    core_scene = chiaro.addon.export.export_scene(bpy.context.evaluated_depsgraph_get(),
                                                  view=(view, window, width, height))
    delay = 0.6
    session, frames = _session_frames(viewport)
    try:
        start = time.monotonic()
        session.set_scene(core_scene, scene.chiaro.render_options(), False, divisor=1, delay=delay)
        session.set_view(viewport.view_camera(view, window, width, height))
        time.sleep(0.3)
        assert not frames, "the viewport rendered before the Update Delay had passed"
        # A change during the delay starts it again: the render waits for the last edit.
        changed = time.monotonic()
        session.set_scene(core_scene, scene.chiaro.render_options(), False, divisor=1, delay=delay)
        assert session.wait_idle(60.0)
        assert frames, "no frame"
        first = frames[0][0]
        assert first - changed >= delay * 0.95, f"rendered {first - changed:.3f} s after the last edit"
        assert first - start >= 0.3 + delay * 0.95
        assert len(frames) == 1, "the edit during the delay should give one render, not two"
        # Without a delay the same scene renders at once (so the wait above was the delay's).
        session.set_scene(core_scene, scene.chiaro.render_options(), False, divisor=1, delay=0.0)
        queued = time.monotonic()
        assert session.wait_idle(60.0) and len(frames) == 2
        assert frames[1][0] - queued < frames[0][0] - changed
    finally:
        session.stop()
        session.join(10.0)


def test_view_update_reads_the_viewport_preferences(bpy, chiaro, simple_scene):
    viewport = chiaro.addon.engine.viewport
    prefs = chiaro.addon.preferences.get()
    scene = simple_scene
    scene.chiaro.shadows = "none"
    width, height = 64, 48
    view, window = _camera_view(bpy, scene, width, height)
    region = types.SimpleNamespace(width=width, height=height)
    region_data = types.SimpleNamespace(view_matrix=view, window_matrix=window)
    context = types.SimpleNamespace(region=region, region_data=region_data, preferences=bpy.context.preferences)
    engine = types.SimpleNamespace(session=None)
    saved = (prefs.viewport_delay, prefs.viewport_resolution, prefs.viewport_frame_budget, prefs.show_timings)
    try:
        prefs.viewport_delay, prefs.viewport_resolution = 0.25, "LIMITED"
        prefs.viewport_frame_budget, prefs.show_timings = 1.5, True
        viewport.view_update(engine, context, bpy.context.evaluated_depsgraph_get())
        session = engine.session
        assert session._delay == pytest.approx(0.25)
        assert (session._policy.mode, session._policy.budget) == ("LIMITED", pytest.approx(1.5))
        assert session._policy.view_pixels() == prefs.viewport_max_pixels
        session.set_view(viewport.view_camera(view, window, width, height, session._policy.view_pixels()))
        assert session.wait_idle(60.0) and session.error is None
        # Print Timings: the frame carries its stages (the draw adds the texture upload).
        line = session.frame.timings.line()
        assert re.search(r"export \d+\.\d{3} s, render \d+\.\d{3} s", line), line
    finally:
        prefs.viewport_delay, prefs.viewport_resolution, prefs.viewport_frame_budget, prefs.show_timings = saved
        if engine.session is not None:
            viewport.free(engine)
            engine.session.join(10.0)


def test_viewport_resolution_fills_the_region(chiaro):
    viewport = chiaro.addon.engine.viewport
    p = np.array([[1.0, 0, 0, 0], [0, 1.6862, 0, 0], [0, 0, -1.0002, -0.2], [0, 0, -1.0, 0]])
    # The region: 1322 x 784 used to render at 720 x 427 (the 640 x 480 limit).
    full = viewport.view_camera(np.eye(4), p, 1322, 784, max_pixels=None)
    assert (full.camera.width, full.camera.height) == (1322, 784)
    limited = viewport.view_camera(np.eye(4), p, 1322, 784, max_pixels=640 * 480)
    assert limited.camera.width * limited.camera.height <= 640 * 480 * 1.01
    pixels = 1322 * 784
    adaptive = viewport.ResolutionPolicy("ADAPTIVE", 640 * 480, 0.5)
    assert adaptive.view_pixels() is None
    # No measurement yet, or a frame of 0.4 s: the full region.
    assert adaptive.final_size(1322, 784, None) == (1322, 784)
    assert adaptive.final_size(1322, 784, 0.4 / pixels) == (1322, 784)
    # 1 s a frame: the pixels half a second buys.
    w, h = adaptive.final_size(1322, 784, 1.0 / pixels)
    assert abs(w * h - pixels / 2) < 0.01 * pixels and abs(w / h - 1322 / 784) < 0.01
    # Very slow: never fewer than the Pixel Limit.
    w, h = adaptive.final_size(1322, 784, 100.0 / pixels)
    assert abs(w * h - 640 * 480) < 0.01 * 640 * 480
    assert viewport.ResolutionPolicy("FULL").final_size(1322, 784, 100.0 / pixels) == (1322, 784)
    assert viewport.ResolutionPolicy("LIMITED", 640 * 480).view_pixels() == 640 * 480


def test_adaptive_viewport_renders_fewer_pixels_after_a_slow_frame(bpy, chiaro, simple_scene):
    viewport = chiaro.addon.engine.viewport
    scene = simple_scene
    scene.chiaro.shadows = "none"
    width, height = 200, 150
    view, window = _camera_view(bpy, scene, width, height)
    core_scene = chiaro.addon.export.export_scene(bpy.context.evaluated_depsgraph_get(),
                                                  view=(view, window, width, height))
    session, frames = _session_frames(viewport)
    # A budget no frame meets: after the first (full) frame the next is reduced to the floor.
    policy = viewport.ResolutionPolicy("ADAPTIVE", max_pixels=100 * 75, budget=1e-9)
    try:
        session.set_scene(core_scene, scene.chiaro.render_options(), False, divisor=1, policy=policy)
        session.set_view(viewport.view_camera(view, window, width, height, policy.view_pixels()))
        assert session.wait_idle(60.0)
        assert frames[-1][1].rgba.shape[:2] == (height, width)
        view2 = view.copy()
        view2[0, 3] += 0.1
        session.set_view(viewport.view_camera(view2, window, width, height, policy.view_pixels()))
        assert session.wait_idle(60.0)
        assert frames[-1][1].rgba.shape[:2] == (75, 100)
        assert frames[-1][1].placement == pytest.approx(frames[0][1].placement, abs=0.5)
    finally:
        session.stop()
        session.join(10.0)


# --------------------------------------------------------------------------
# Print Timings
# --------------------------------------------------------------------------

@pytest.fixture
def timings_on(chiaro):
    prefs = chiaro.addon.preferences.get()
    saved = prefs.show_timings
    prefs.show_timings = True
    yield prefs
    prefs.show_timings = saved


def test_print_timings_prints_each_stage_of_a_render(bpy, chiaro, simple_scene, timings_on, capfd):
    bpy.ops.render.render()
    out = capfd.readouterr().out
    lines = [line for line in out.splitlines() if "Chiaro: render 64x48:" in line]
    assert len(lines) == 1, out
    # core's own stages (Result.timings) in parentheses after the render's total; a ray-traced
    # render builds its Embree scene before the camera pass (visibility="auto" casts camera rays)
    assert re.search(r"export \d+\.\d{3} s, render \d+\.\d{3} s \((?:[^()]*, )?visibility \d+\.\d{3} s, "
                     r".*shading \d+\.\d{3} s, resolve \d+\.\d{3} s\), write-back \d+\.\d{3} s; total \d+\.\d{3} s",
                     lines[0]), lines[0]
    assert bpy.ops.chiaro.compare(resolution_percentage=50) == {"FINISHED"}
    out = capfd.readouterr().out
    assert len([line for line in out.splitlines() if re.search(r"Chiaro: compare \d+x\d+: export", line)]) == 1, out
    timings_on.show_timings = False
    bpy.ops.render.render()
    assert bpy.ops.chiaro.compare(resolution_percentage=50) == {"FINISHED"}
    out = capfd.readouterr().out
    assert "write-back" not in out and "total" not in out, out


def test_timings_take_cores_stage_record(chiaro):
    jobs = chiaro.addon.jobs
    timings = jobs.Timings("render 4x4")
    timings.add("export", 0.25)
    timings.add("render", 0.5)
    timings.add_core(types.SimpleNamespace(timings={"visibility": 0.125, "shading": 0.375}))
    timings.add_core(types.SimpleNamespace())          # a result without a record: nothing
    timings.add_core(types.SimpleNamespace(timings=3.0))  # not a record of stages: nothing
    assert timings.line() == ("Chiaro: render 4x4: export 0.250 s, render 0.500 s (visibility 0.125 s, "
                              "shading 0.375 s); total 0.750 s")


# --------------------------------------------------------------------------
# core's warnings: once per object, in words, never as Python warnings
# --------------------------------------------------------------------------

OPEN_GROUND = "Shadow Volume: object 'Ground' is not a closed mesh (4 open edges)"


def _python_warnings(call):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = call()
    return result, [w for w in caught if "chiaro" in w.category.__module__]


def test_compare_reports_a_core_warning_once_per_object(bpy, chiaro, simple_scene, capfd):
    scene = simple_scene
    scene.chiaro.shadow_map_resolution = 64
    for _ in range(2):  # every Compare reports it again, once
        result, leaked = _python_warnings(lambda: bpy.ops.chiaro.compare(
            mode="shadows", shadows={"raytraced", "shadow_volume"}, resolution_percentage=100))
        assert result == {"FINISHED"}
        assert not leaked, f"core's warnings reached Python's warnings: {[str(w.message) for w in leaked]}"
        out = capfd.readouterr().out
        reported = [line for line in out.splitlines() if OPEN_GROUND in line]
        assert len(reported) == 1, out
        assert reported[0].startswith("Warning: Chiaro: ")
        assert "ShadowVolumeWarning" not in out and "volume.py" not in out and "slide 65" not in out


def test_final_render_reports_a_core_warning_once_per_object(bpy, chiaro, simple_scene, capfd):
    scene = simple_scene
    scene.chiaro.shadows = "shadow_volume"
    _result, leaked = _python_warnings(lambda: bpy.ops.render.render())
    assert not leaked
    out = capfd.readouterr().out
    assert len([line for line in out.splitlines() if OPEN_GROUND in line]) == 1, out
    assert "ShadowVolumeWarning" not in out


def test_captured_warnings_stay_with_their_thread(chiaro):
    jobs = chiaro.addon.jobs
    silhouette = __import__(chiaro.__name__ + ".core.shadows.silhouette", fromlist=["ShadowVolumeWarning"])
    category = silhouette.ShadowVolumeWarning
    original = warnings.showwarning
    filters = list(warnings.filters)
    logs = {name: jobs.CoreWarnings() for name in ("a", "b")}
    inside = threading.Barrier(2)

    def work(name):
        with jobs.capture_warnings(logs[name]):
            inside.wait()
            for _ in range(3):
                warnings.warn(f"shadow volumes: mesh '{name}' is not a closed 2-manifold (1 open (boundary) "
                              "edge); more words.", category, stacklevel=1)
                warnings.warn(f"psm: light 'L{name}': some reason", category, stacklevel=1)
            inside.wait()

    threads = [threading.Thread(target=work, args=(name,)) for name in logs]
    for t in threads:
        t.start()
    for t in threads:
        t.join(10.0)
    for name, log in logs.items():
        assert log.messages == [
            f"Shadow Volume: object '{name}' is not a closed mesh (1 open edge), so all its faces cast "
            "shadow volumes (correct, but slower); close the mesh to speed this up",
            f"Perspective Shadow Map: light 'L{name}': some reason"]
    # Python's warning machinery is as it was.
    assert warnings.showwarning is original and warnings.filters == filters
    # Other warnings are not taken.
    other = jobs.CoreWarnings()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with jobs.capture_warnings(other):
            warnings.warn("not core's", UserWarning, stacklevel=1)
    assert not other.messages
    assert [str(w.message) for w in caught] == ["not core's"]


# --------------------------------------------------------------------------
# Compare's result without a UI
# --------------------------------------------------------------------------

def test_compare_in_background_mode_opens_nothing(bpy, chiaro, simple_scene):
    assert bpy.app.background
    wm = bpy.context.window_manager
    windows = [w.as_pointer() for w in wm.windows]
    screens = sorted(s.name for s in bpy.data.screens)
    assert bpy.ops.chiaro.compare(resolution_percentage=50) == {"FINISHED"}
    assert bpy.ops.chiaro.compare("INVOKE_DEFAULT", resolution_percentage=50) == {"FINISHED"}
    assert [w.as_pointer() for w in wm.windows] == windows
    assert sorted(s.name for s in bpy.data.screens) == screens
    image = bpy.data.images[chiaro.addon.operators.COMPARISON_IMAGE]
    assert chiaro.addon.operators.show_result(bpy.context, image) is None
