"""Blender's spot blend: the soft edge of a spot as Cycles draws it (addon/export/light.py).

A spot light over a Lambert ground plane is rendered by Cycles in this
process (direct light only, as in test_cycles_units.py: no bounces, black
world, light radius 0, each pixel sampled at its centre) and by Chiaro
from the exported scene, seen from straight above so that the whole
footprint of the cone, its edge included, is on the image.  The exported
spot keeps Blender's blend (core's ``"blend"`` falloff, the smooth step of
:func:`core.lighting.spot`); on the lit ground (Cycles above 2 % of its
peak, so the fading edge counts) the per-pixel relative difference must be
within 3 % at the median and 15 % at the 95th percentile.

The light's Chiaro panel offers the lecture's exponent instead: the choice
``spot_falloff`` is stored in ``use_spot_exponent`` (so files saved before
the choice existed keep theirs) and is exported as the exponent f.

On failure the test writes Cycles | Chiaro | difference images and names
them in the message.
"""

import math

import numpy as np
import pytest
from blender_support import aim
from test_cycles_units import build_scene, render_cycles, save_debug

MEDIAN_TOLERANCE = 0.03
P95_TOLERANCE = 0.15
SIZE = 128


def spot_scene(bpy, blend, tilt_deg):
    """The units test's scene without the box: a 70 degree spot 2 m above the ground, tilted
    by ``tilt_deg`` about X, seen by an orthographic camera from above."""
    scene = build_scene(bpy, "SPOT")
    bpy.data.objects.remove(bpy.data.objects["Box"])
    light = bpy.data.objects["Light"]
    light.data.spot_size = math.radians(70.0)
    light.data.spot_blend = blend
    light.data.energy = 200.0
    light.location = (0.0, -2.0 * math.tan(math.radians(tilt_deg)), 2.0)
    aim(light, (0.0, 0.0, 0.0))
    cam = scene.camera
    cam.data.type = "ORTHO"
    cam.data.ortho_scale = 5.0 if tilt_deg else 3.6          # the footprint, with a margin
    cam.location, cam.rotation_euler = (0.0, 0.0, 6.0), (0.0, 0.0, 0.0)
    scene.render.resolution_x = scene.render.resolution_y = SIZE
    return scene


def relative_error(cycles, chiaro):
    """(median, 95th percentile, pixels) of |Chiaro - Cycles| / Cycles over the lit ground."""
    lit = cycles > 0.02 * cycles.max()
    error = np.abs(chiaro[lit] - cycles[lit]) / cycles[lit]
    return float(np.median(error)), float(np.percentile(error, 95)), int(lit.sum())


@pytest.mark.parametrize("blend,tilt_deg", [(0.15, 0.0), (0.5, 0.0), (0.15, 30.0), (0.5, 30.0)])
def test_spot_blend_edge_matches_cycles(bpy, chiaro, blend, tilt_deg, tmp_path):
    scene = spot_scene(bpy, blend, tilt_deg)
    core_scene = chiaro.addon.export.export_scene(bpy.context.evaluated_depsgraph_get())
    (spot,) = core_scene.lights
    assert (spot.falloff, spot.blend, spot.cutoff_deg) == ("blend", pytest.approx(blend), pytest.approx(35.0))
    chiaro_image = chiaro.core.render(core_scene, lighting="phong", shading="phong", shadows="none").color
    chiaro_image = chiaro_image.mean(axis=2)
    cycles = render_cycles(bpy, scene, str(tmp_path / "spot.exr"))
    median, p95, count = relative_error(cycles, chiaro_image)
    # The fade is on the image: the ring where Cycles is between 5 % and 95 % of its peak.
    ring = ((cycles > 0.05 * cycles.max()) & (cycles < 0.95 * cycles.max())).sum()
    assert ring > 150, f"the spot's soft edge covers only {ring} pixels; the test scene should show it"
    message = (f"spot blend {blend:g}, tilt {tilt_deg:g} deg: |Chiaro - Cycles| / Cycles over {count} lit "
               f"pixels: median {median:.2%}, 95th percentile {p95:.2%}")
    print(message)
    if median > MEDIAN_TOLERANCE or p95 > P95_TOLERANCE:
        path = save_debug(str(tmp_path), f"spot_blend_{blend:g}_{tilt_deg:g}", cycles, chiaro_image)
        pytest.fail(f"{message} (allowed {MEDIAN_TOLERANCE:.0%} and {P95_TOLERANCE:.0%}); images: {path}")


def test_lecture_exponent_draws_a_hard_edge_where_cycles_fades(bpy, chiaro, tmp_path):
    """The panel's other choice is the lecture's factor: it does not fade at the edge, so the
    same comparison fails there (the check above can tell the two apart)."""
    scene = spot_scene(bpy, 0.5, 0.0)
    light = bpy.data.lights["Light"]
    light.chiaro.spot_falloff = "exponent"
    light.chiaro.spot_exponent = 2.0
    core_scene = chiaro.addon.export.export_scene(bpy.context.evaluated_depsgraph_get())
    (spot,) = core_scene.lights
    assert (spot.falloff, spot.exponent) == ("exponent", 2.0)
    chiaro_image = chiaro.core.render(core_scene, lighting="phong", shading="phong", shadows="none").color
    cycles = render_cycles(bpy, scene, str(tmp_path / "spot.exr"))
    _median, p95, _count = relative_error(cycles, chiaro_image.mean(axis=2))
    assert p95 > 2 * P95_TOLERANCE, f"the exponent's hard edge should differ from Cycles' fade (p95 {p95:.2%})"


def test_spot_falloff_choice_is_stored_in_use_spot_exponent(bpy, chiaro, empty_file):
    data = bpy.data.lights.new("Spot", "SPOT")
    settings = data.chiaro
    assert settings.spot_falloff == "blend" and not settings.use_spot_exponent     # Blender's by default
    settings.spot_falloff = "exponent"
    assert settings.use_spot_exponent
    settings.use_spot_exponent = False                 # a file saved before the choice existed
    assert settings.spot_falloff == "blend"


def test_light_panel_shows_the_value_in_use(bpy, chiaro, empty_file):
    from types import SimpleNamespace

    from blender_support import RecordingLayout

    data = bpy.data.lights.new("Spot", "SPOT")
    data.spot_blend = 0.3
    panel = chiaro.addon.ui.CHIARO_PT_light

    def shown():
        rows = RecordingLayout().draw(panel, SimpleNamespace(light=data, engine="CHIARO"))
        return [(name, text) for kind, _data, name, text in (r for r in rows if r[0] == "prop")]

    rows = shown()
    assert ("spot_falloff", None) in rows and ("spot_blend", "Blend") in rows
    assert not any(name == "spot_exponent" for name, _ in rows)          # f is not in use: not shown
    data.chiaro.spot_falloff = "exponent"
    rows = shown()
    assert ("spot_exponent", "Exponent f") in rows and not any(name == "spot_blend" for name, _ in rows)
