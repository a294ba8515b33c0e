"""Chiaro's panels: Render properties (shown when Chiaro is the render
engine), Material properties and Light (Object Data) properties, and the
"Chiaro: Compare" entry in the Render menu.

The panels are laid out for Blender's default Properties width: labels
(40% of the width with property split) of about a dozen characters at
most, and choices whose names are longer (the shadow techniques) drawn
across the whole width under the panel's own title.  Each panel has at most
one Compare button (the Compare sub-panel's).
"""

import math

import bpy

from .export import ExportError
from .export.world import scene_ambient, world_background

ENGINE = "CHIARO"


class _ChiaroPanel:
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    COMPAT_ENGINES = {ENGINE}

    @classmethod
    def poll(cls, context):
        return context.engine in cls.COMPAT_ENGINES

    def split_layout(self):
        """The panel's layout in Blender's property-split style (labels left, no decorators)."""
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        return layout


def _note(layout, lines, icon="INFO"):
    """A note of short lines: a label does not wrap, and at the default width
    about 30 characters fit (fewer beside an icon)."""
    col = layout.column(align=True)
    indent = "NONE" if icon == "NONE" else "BLANK1"   # the next lines under the first one's text
    for i, line in enumerate(lines):
        col.label(text=line, icon=icon if i == 0 else indent)


# --------------------------------------------------------------------------
# Render properties
# --------------------------------------------------------------------------

class CHIARO_PT_render(_ChiaroPanel, bpy.types.Panel):
    bl_context = "render"
    bl_label = "Chiaro"

    def draw(self, context):
        layout = self.split_layout()
        settings = context.scene.chiaro
        col = layout.column()
        col.prop(settings, "lighting")
        if settings.lighting == "cook_torrance":
            col.prop(settings, "distribution")
        col.prop(settings, "shading")
        col.prop(settings, "normal_weighting")
        col.prop(settings, "interpolation")
        col.prop(settings, "supersampling")


class CHIARO_PT_shadows(_ChiaroPanel, bpy.types.Panel):
    bl_context = "render"
    bl_label = "Shadows"
    bl_parent_id = "CHIARO_PT_render"

    def draw(self, context):
        layout = self.split_layout()
        settings = context.scene.chiaro
        # The technique across the whole width ("Perspective Shadow Map" does
        # not fit the value column); the panel's title names it.
        row = layout.row()
        row.use_property_split = False
        row.prop(settings, "shadows", text="")
        technique = settings.shadows
        col = layout.column()
        if technique in ("shadow_map", "psm"):
            col.prop(settings, "shadow_map_resolution")
            col.prop(settings, "shadow_constant_bias")
            col.prop(settings, "shadow_slope_bias")
            col.prop(settings, "shadow_pcf_radius")
            # Lights with a size: how the maps soften their shadows (core.shadows.pcss).
            col.prop(settings, "shadow_filter")
            if settings.shadow_filter != "pcf":
                sub = col.column(align=True)
                if settings.shadow_filter == "pcss":
                    sub.prop(settings, "pcss_search_samples")
                sub.prop(settings, "pcss_filter_samples")
        elif technique == "shadow_volume":
            col.prop(settings, "shadow_volume_mode")
            col.prop(settings, "shadow_volume_light_samples")
        elif technique == "raytraced":
            # Lights with a size (area, Radius, sun Angle): rays towards points of the light.
            sub = col.column(align=True)
            sub.prop(settings, "soft_shadow_rays")
            sub.prop(settings, "soft_shadow_seed")
            sub.prop(settings, "soft_shadow_adaptive")
        if technique != "none":
            col.prop(settings, "terminator_offset")


class CHIARO_PT_lighting(_ChiaroPanel, bpy.types.Panel):
    bl_context = "render"
    bl_label = "Ambient"
    bl_parent_id = "CHIARO_PT_render"

    def draw(self, context):
        layout = self.split_layout()
        settings = context.scene.chiaro
        layout.prop(settings, "ambient_source", text="Source")
        if settings.ambient_source == "constant":
            layout.prop(settings, "ambient", text="Ambient (C_A)")
            return
        # The world's Background Color and Strength, editable here: Blender's World
        # Surface panel is not shown for this engine.  Then the value in use.
        background = world_background(context.scene.world)
        if background is not None:
            # Blender's own names (World > Surface), under "Source: World"; "World
            # Strength" would be cut off at the default width.
            col = layout.column(align=True)
            for name in ("Color", "Strength"):
                socket = background.inputs.get(name)
                if socket is not None and not socket.is_linked:
                    col.prop(socket, "default_value", text=name)
        try:
            # two significant digits: three of them fit the value column at the default width
            text = ", ".join(f"{c:.2g}" for c in scene_ambient(context.scene))
        except ExportError as exc:
            text = str(exc)
        split = layout.split(factor=0.4)
        name = split.row()
        name.alignment = "RIGHT"
        name.label(text="Ambient (C_A)")
        split.label(text=text if context.scene.world is not None else f"{text} (no world)")


class CHIARO_PT_depth_cue(_ChiaroPanel, bpy.types.Panel):
    bl_context = "render"
    bl_label = "Depth Cueing"
    bl_parent_id = "CHIARO_PT_render"
    bl_options = {"DEFAULT_CLOSED"}

    def draw_header(self, context):
        self.layout.prop(context.scene.chiaro, "use_depth_cue", text="")

    def draw(self, context):
        layout = self.split_layout()
        settings = context.scene.chiaro
        col = layout.column()
        col.active = settings.use_depth_cue
        col.prop(settings, "depth_cue_color")
        sub = col.column(align=True)
        sub.prop(settings, "depth_cue_near")
        sub.prop(settings, "depth_cue_far")
        sub = col.column(align=True)
        sub.prop(settings, "depth_cue_b_min")
        sub.prop(settings, "depth_cue_b_max")


class CHIARO_PT_passes(_ChiaroPanel, bpy.types.Panel):
    bl_context = "render"
    bl_label = "Passes"
    bl_parent_id = "CHIARO_PT_render"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.split_layout()
        col = layout.column(heading="Include")
        col.prop(context.view_layer, "use_pass_z", text="Depth")
        col.prop(context.view_layer, "use_pass_normal", text="Normal")
        col.prop(context.scene.chiaro, "use_pass_shadow", text="Shadows")


class CHIARO_PT_compare(_ChiaroPanel, bpy.types.Panel):
    bl_context = "render"
    bl_label = "Compare"
    bl_parent_id = "CHIARO_PT_render"

    def draw(self, context):
        layout = self.split_layout()
        settings = context.scene.chiaro
        row = layout.row()
        row.use_property_split = False
        row.prop(settings, "compare_mode", text="")
        if settings.compare_mode == "lighting_shading":
            choices = (("compare_lighting", "Lighting"), ("compare_shading", "Shading"))
        elif settings.compare_mode == "shadows":
            choices = (("compare_shadows", "Techniques"),)
        else:                     # reflections: the scene's lighting, shading and shadows
            choices = ()
        for name, label in choices:
            # One toggle per variant (an ENUM_FLAG expands to toggles), across
            # the whole width under a label, so that long names fit.
            col = layout.column(align=True)
            col.use_property_split = False
            col.label(text=label)
            col.prop(settings, name, expand=True)
        col = layout.column()
        col.prop(settings, "compare_resolution_percentage")
        col.prop(settings, "compare_filepath")
        layout.operator("chiaro.compare", text="Compare", icon="IMAGE_DATA")


# --------------------------------------------------------------------------
# Material and Light properties
# --------------------------------------------------------------------------

class CHIARO_PT_material(_ChiaroPanel, bpy.types.Panel):
    bl_context = "material"
    bl_label = "Chiaro"

    @classmethod
    def poll(cls, context):
        return super().poll(context) and context.material is not None

    def draw_header(self, context):
        self.layout.prop(context.material.chiaro, "use_override", text="")

    def draw(self, context):
        layout = self.split_layout()
        settings = context.material.chiaro
        if not settings.use_override:
            _note(layout, ("From the Principled BSDF;", "tick the box to override"))
        col = layout.column()
        col.active = settings.use_override
        col.prop(settings, "ambient")
        col.prop(settings, "diffuse")
        col.prop(settings, "specular")
        col.prop(settings, "shininess")
        col.prop(settings, "roughness")
        col.prop(settings, "f0")
        row = col.row(align=True, heading="CT Specular")     # Cook-Torrance's own alpha_sp: a tick, its colour
        row.prop(settings, "use_specular_ct", text="")
        sub = row.row()
        sub.active = settings.use_override and settings.use_specular_ct
        sub.prop(settings, "specular_ct", text="")
        col.prop(settings, "environment_fresnel")
        layout.prop(settings, "reflection")         # with or without the override


class CHIARO_PT_light(_ChiaroPanel, bpy.types.Panel):
    bl_context = "data"
    bl_label = "Chiaro"

    @classmethod
    def poll(cls, context):
        return super().poll(context) and context.light is not None

    def draw(self, context):
        layout = self.split_layout()
        light = context.light
        settings = light.chiaro
        # The light's size as Chiaro uses it (Blender's own settings: its Light panel is not
        # shown for this engine): it softens the shadows (penumbrae).
        if light.type == "AREA":
            if settings.attenuation_mode == "lecture":
                _note(layout, ("Lecture attenuation: a spot", "light at the centre, hard", "shadows"))
            else:
                col = layout.column(align=True)
                col.prop(light, "shape")
                if light.shape in ("RECTANGLE", "ELLIPSE"):
                    col.prop(light, "size", text="Size X")
                    col.prop(light, "size_y", text="Y")
                else:
                    col.prop(light, "size")
                if light.spread < math.pi - 1e-6:     # as the export warns (addon/export/light.py)
                    _note(layout, ("Spread is ignored: Chiaro", "emits into the half space"), icon="ERROR")
        elif light.type in ("POINT", "SPOT"):
            layout.prop(light, "shadow_soft_size", text="Radius")
        elif light.type == "SUN":
            layout.prop(light, "angle")
        if light.type in ("POINT", "SPOT", "AREA"):
            layout.prop(settings, "attenuation_mode")
            if settings.attenuation_mode == "lecture":
                col = layout.column(align=True)
                col.prop(settings, "attenuation_constant")
                col.prop(settings, "attenuation_linear")
                col.prop(settings, "attenuation_quadratic")
        if light.type == "SPOT":
            # the value in use, and only that: the Blend or the lecture's f
            layout.row().prop(settings, "spot_falloff", expand=True)
            if settings.use_spot_exponent:
                layout.prop(settings, "spot_exponent", text="Exponent f")
            else:
                layout.prop(light, "spot_blend", text="Blend")
        if light.type == "SUN":
            _note(layout, ("Sun: a directional light,", "no attenuation (slide 40)"), icon="NONE")


def _draw_render_menu(self, context):
    self.layout.separator()
    self.layout.operator("chiaro.compare", icon="IMAGE_DATA")


_CLASSES = (
    CHIARO_PT_render,
    CHIARO_PT_shadows,
    CHIARO_PT_lighting,
    CHIARO_PT_depth_cue,
    CHIARO_PT_passes,
    CHIARO_PT_compare,
    CHIARO_PT_material,
    CHIARO_PT_light,
)


def register():
    for cls in _CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.TOPBAR_MT_render.append(_draw_render_menu)


def unregister():
    bpy.types.TOPBAR_MT_render.remove(_draw_render_menu)
    for cls in reversed(_CLASSES):
        bpy.utils.unregister_class(cls)
