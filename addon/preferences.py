"""Add-on preferences: how the viewport previews renders, and timings.

Every preference here is read: ``viewport_*`` by :mod:`.engine.viewport`,
``show_timings`` by the final render, the viewport and Chiaro: Compare
(through :class:`.jobs.Timings`), ``threads`` by the final render and the
viewport (``core.render(threads=...)``).
"""

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty

# The preferences belong to the extension's package, ``bl_ext.<repo>.chiaro``:
# this module is ``<that package>.addon.preferences``.
ADDON_PACKAGE = __package__.rpartition(".")[0]

VIEWPORT_RESOLUTION_ITEMS = (
    ("ADAPTIVE", "Adaptive",
     "Render at the viewport's full size while a frame takes less than the Frame Budget; "
     "when frames get slower, render fewer pixels (never fewer than the Pixel Limit) and "
     "scale them up"),
    ("FULL", "Full",
     "Always render at the viewport's full size, however long a frame takes"),
    ("LIMITED", "Pixel Limit",
     "Render at most Pixel Limit pixels and scale the image up to the viewport"),
)


class ChiaroPreferences(bpy.types.AddonPreferences):
    bl_idname = ADDON_PACKAGE

    viewport_preview_divisor: IntProperty(
        name="Preview Divisor",
        description="After an edit the viewport first renders at 1/n of its width and height "
                    "(fast feedback while dragging), then at its final resolution "
                    "(1 = final resolution at once)",
        default=4, min=1, max=16,
    )
    viewport_resolution: EnumProperty(
        name="Viewport Resolution",
        description="How many pixels the viewport's final image has after the preview",
        items=VIEWPORT_RESOLUTION_ITEMS,
        default="ADAPTIVE",
    )
    viewport_frame_budget: FloatProperty(
        name="Frame Budget",
        description="Adaptive resolution: the longest a final viewport frame may take; slower "
                    "frames make the next one smaller",
        default=0.5, min=0.05, soft_max=5.0, max=60.0, unit="TIME_ABSOLUTE",
    )
    viewport_max_pixels: IntProperty(
        name="Pixel Limit",
        description="Pixels of the viewport's image with the Pixel Limit resolution, and the "
                    "fewest the Adaptive resolution goes down to; larger viewports are drawn "
                    "scaled up",
        default=640 * 480, min=64 * 64, soft_max=1920 * 1080,
    )
    viewport_delay: FloatProperty(
        name="Update Delay",
        description="Seconds the viewport waits after the last edit or view change before it "
                    "renders, so that dragging an object does not start one render per mouse move",
        default=0.05, min=0.0, max=2.0, unit="TIME_ABSOLUTE",
    )
    threads: IntProperty(
        name="Threads",
        description="Threads a render spreads its work over (0 = every core); the image is the same "
                    "for any number",
        default=0, min=0, soft_max=64, max=1024,
    )
    show_timings: BoolProperty(
        name="Print Timings",
        description="Print how long each stage of every render took (export, render, write-back) "
                    "to the system console and the Info editor",
        default=False,
    )

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        col = layout.column(heading="Viewport")
        col.prop(self, "viewport_resolution", text="Resolution")
        sub = col.column()
        sub.active = self.viewport_resolution == "ADAPTIVE"
        sub.prop(self, "viewport_frame_budget")
        sub = col.column()
        sub.active = self.viewport_resolution != "FULL"
        sub.prop(self, "viewport_max_pixels")
        col.prop(self, "viewport_preview_divisor")
        col.prop(self, "viewport_delay")
        layout.prop(self, "threads")
        layout.prop(self, "show_timings")


class _Defaults:
    """Stand-in with the default values when the preferences are not found
    (e.g. the add-on was loaded from a script, not as an extension)."""

    viewport_preview_divisor = 4
    viewport_resolution = "ADAPTIVE"
    viewport_frame_budget = 0.5
    viewport_max_pixels = 640 * 480
    viewport_delay = 0.05
    threads = 0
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
