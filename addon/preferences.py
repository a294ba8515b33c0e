"""Add-on preferences: how the viewport previews renders."""

import bpy
from bpy.props import BoolProperty, FloatProperty, IntProperty

# The preferences belong to the extension's package, ``bl_ext.<repo>.chiaro``:
# this module is ``<that package>.addon.preferences``.
ADDON_PACKAGE = __package__.rpartition(".")[0]


class ChiaroPreferences(bpy.types.AddonPreferences):
    bl_idname = ADDON_PACKAGE

    viewport_preview_divisor: IntProperty(
        name="Preview Divisor",
        description="After an edit the viewport first renders at 1/n of its resolution, then at full "
                    "resolution (1 = full resolution at once)",
        default=4, min=1, max=16,
    )
    viewport_max_pixels: IntProperty(
        name="Viewport Pixel Limit",
        description="Largest viewport render in pixels; larger viewports are rendered smaller and "
                    "scaled up, so that a full update stays interactive on the CPU",
        default=640 * 480, min=64 * 64, soft_max=1920 * 1080,
    )
    viewport_delay: FloatProperty(
        name="Update Delay",
        description="Seconds to wait after the last edit before the viewport re-renders, so that "
                    "dragging an object does not queue one render per mouse move",
        default=0.05, min=0.0, max=2.0, unit="TIME_ABSOLUTE",
    )
    show_timings: BoolProperty(
        name="Print Timings",
        description="Print the duration of each render to the console",
        default=False,
    )

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.prop(self, "viewport_preview_divisor")
        layout.prop(self, "viewport_max_pixels")
        layout.prop(self, "viewport_delay")
        layout.prop(self, "show_timings")


class _Defaults:
    """Stand-in with the default values when the preferences are not found
    (e.g. the add-on was loaded from a script, not as an extension)."""

    viewport_preview_divisor = 4
    viewport_max_pixels = 640 * 480
    viewport_delay = 0.05
    show_timings = False


def get(context=None):
    """Chiaro's preferences, looked up by the extension's package name."""
    context = context or bpy.context
    addon = context.preferences.addons.get(ADDON_PACKAGE)
    if addon is None or addon.preferences is None:
        return _Defaults
    return addon.preferences


def register():
    bpy.utils.register_class(ChiaroPreferences)


def unregister():
    bpy.utils.unregister_class(ChiaroPreferences)
