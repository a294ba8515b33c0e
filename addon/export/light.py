"""Blender lights -> core's point, spot, directional and area lights (units in :mod:`.units`).

The mapping of each light type is in docs/export.md ("Lights", "Light units").
"""

from __future__ import annotations

import math

import numpy as np

from ... import core
from . import units
from .common import ExportError, check_matrix, chiaro_settings, matrix, vector_text, world_scale

__all__ = ["export_light"]


def _attenuation(light):
    settings = chiaro_settings(light)
    if settings is not None and settings.attenuation_mode == "lecture":
        att = (settings.attenuation_constant, settings.attenuation_linear, settings.attenuation_quadratic)
        if not any(a > 0 for a in att):
            raise ExportError(
                f"Light {light.name!r}: the lecture attenuation coefficients are all 0; set the "
                "constant, linear or quadratic coefficient above 0 in the light's Chiaro panel"
            )
        return tuple(float(a) for a in att)
    return (0.0, 0.0, 1.0)


def _check_power(label, light, power):
    """Refuse a negative or non-finite Power (Strength for a sun), in the light panel's words."""
    if math.isfinite(power) and power >= 0.0:
        return
    if light.type == "SUN":
        what, unit = "Strength", "W/m\u00b2"
    else:
        what, unit = "Power", "W"
    shown = f"{float(light.energy):.4g} {unit}"
    if not math.isfinite(float(light.energy)) or float(light.energy) >= 0.0:
        # the energy is fine: exposure (or the area of an unnormalized light) made it so
        shown += f" (x 2^Exposure {float(getattr(light, 'exposure', 0.0)):.4g} = {power:.4g} {unit})"
    raise ExportError(f"{label}: {what} is {shown}; use a finite {what.lower()} >= 0")


def export_light(obj, matrix_world=None, name=None, warnings=None):
    """A :class:`core.PointLight`, :class:`core.SpotLight`, :class:`core.DirectionalLight` or
    :class:`core.AreaLight`, with the light's size (radius, sun angle, area shape and size).

    Parameters
    ----------
    obj : bpy.types.Object
        An evaluated light object.
    matrix_world : (4, 4) float, optional
        ``obj.matrix_world`` if None.
    name : str, optional
    warnings : list of str, optional
        Receives a line naming the light for each setting it ignores (an
        area light's Spread below 180 degrees).

    Raises
    ------
    ExportError
        A non-finite transform, a negative or non-finite Power, a zero scale
        on the light's Z axis (no direction), an unsupported light type.
    """
    light = obj.data
    name = obj.name if name is None else name
    label = f"Light {name!r}"
    m = matrix(obj.matrix_world) if matrix_world is None else np.asarray(matrix_world, dtype=np.float64)
    check_matrix(label, m)
    position = m[:3, 3]
    direction = -m[:3, 2]   # lights shine along their local -Z
    scale = world_scale(m)
    color = units.light_color(light)
    if not (np.all(np.isfinite(color)) and np.all(color >= 0.0)):
        raise ExportError(f"{label}: Color is {vector_text(color)} (with Temperature, if used); use finite "
                          "values >= 0")
    power = units.light_power(light, scale)
    _check_power(label, light, power)
    if light.type in ("SUN", "SPOT", "AREA") and not np.any(direction):
        raise ExportError(f"{label}: Scale is {vector_text(scale)} in world space, 0 on the light's Z axis, "
                          "so it has no direction; use a non-zero scale")
    try:
        if light.type == "AREA" and _attenuation(light) == (0.0, 0.0, 1.0):
            return _area_light(light, name, m, scale, color, power, warnings)
        return _core_light(light, name, position, direction, color, power)
    except ExportError:
        raise
    except core.SceneError as exc:
        # A value no check above foresaw: still say which light it is.
        raise ExportError(f"{label}: {exc}") from None


# Blender's area-light shapes -> core's; a square or disk scaled unevenly is a rectangle or ellipse.
_AREA_SHAPES = {"SQUARE": "square", "RECTANGLE": "rectangle", "DISK": "disk", "ELLIPSE": "ellipse"}
_STRETCHED = {"square": "rectangle", "disk": "ellipse"}
_SAME_SCALE = 1e-6           # relative: sizes closer than this are one size (float32 matrices)


def _area_light(light, name, m, scale, color, power, warnings):
    """A :class:`core.AreaLight`: Blender's shape and size in world units, its power along the normal."""
    sx, sy = abs(float(scale[0])), abs(float(scale[1]))
    shape = _AREA_SHAPES.get(light.shape)
    if shape is None:
        raise ExportError(f"Light {name!r}: area shape {light.shape!r} is not supported")
    size = float(light.size) * sx
    size_y = (float(light.size_y) if shape in ("rectangle", "ellipse") else float(light.size)) * sy
    # A square stays a square under a rotation: its world scales agree to float32's rounding
    # of the object's matrix (a few 1e-8), not to float64's.
    if shape in _STRETCHED and not math.isclose(size, size_y, rel_tol=_SAME_SCALE):
        shape = _STRETCHED[shape]
    if not (size > 0 and size_y > 0):
        raise ExportError(f"Light {name!r}: the area light's size is {size:g} x {size_y:g} in world space; "
                          "give it a size above 0 (and a non-zero scale)")
    spread = float(getattr(light, "spread", math.pi))
    if warnings is not None and spread < math.pi - 1e-6:
        warnings.append(f"Light {name!r}: Spread {math.degrees(spread):.4g} deg is ignored (Chiaro's area "
                        "lights emit into the whole half space, a Spread of 180 deg)")
    return core.AreaLight(m[:3, 3], color=color, intensity=units.area_intensity(power), shape=shape, size=size,
                          size_y=None if shape in ("square", "disk") else size_y,
                          world_from_light=units.light_frame(m), name=name)


def _core_light(light, name, position, direction, color, power):
    if light.type == "SUN":
        return core.DirectionalLight(direction, color=color, intensity=units.sun_intensity(power), name=name,
                                     angle_deg=units.sun_angle_deg(light.angle))
    attenuation = _attenuation(light)
    if light.type == "POINT":
        return core.PointLight(position, color=color, intensity=units.point_intensity(power),
                               attenuation=attenuation, name=name, radius=units.light_radius(light))
    if light.type == "SPOT":
        # Blender's soft edge (its Spot Blend, Cycles' smooth step) unless the light's
        # Chiaro panel chooses the lecture's exponent f (slide 41).
        settings = chiaro_settings(light)
        lecture = settings is not None and settings.use_spot_exponent
        return core.SpotLight(position, direction, color=color, intensity=units.point_intensity(power),
                              exponent=float(settings.spot_exponent) if lecture else 1.0,
                              cutoff_deg=units.spot_cutoff_deg(light.spot_size),
                              falloff="exponent" if lecture else "blend", blend=units.spot_blend(light.spot_blend),
                              attenuation=attenuation, name=name, radius=units.light_radius(light))
    if light.type == "AREA":
        # With the lecture's attenuation (which an AreaLight's own falloff has no room for): a
        # one-sided Lambertian emitter at the centre, (P / pi) cos(theta) = a spot of exponent 1
        # over the half space, as before area lights had a size.
        return core.SpotLight(position, direction, color=color, intensity=units.area_intensity(power),
                              exponent=1.0, cutoff_deg=90.0, attenuation=attenuation, name=name)
    raise ExportError(f"Light {name!r}: light type {light.type!r} is not supported")
