"""The world and the scene's Chiaro settings -> the environment, the ambient light C_A and the depth cue."""

from __future__ import annotations

import math

import numpy as np

from ... import core
from . import units
from .common import ExportError, chiaro_settings, vector_text
from .nodes import node_value, output_surface_node, uses_nodes

__all__ = ["scene_settings", "scene_ambient", "scene_environment", "world_environment", "world_background",
           "world_radiance"]


def scene_settings(scene):
    """(ambient C_A, depth_cue) of ``scene``: C_A from :func:`scene_ambient`, the depth cue
    from ``scene.chiaro`` (None without the add-on's settings).

    Raises
    ------
    ExportError
        Depth-cue settings that core refuses (Near not below Far, Min above Max),
        or a non-finite ambient colour, in the Chiaro panel's words.
    """
    ambient = scene_ambient(scene)
    settings = chiaro_settings(scene)
    depth_cue = None
    if settings is not None and settings.use_depth_cue:
        try:
            depth_cue = core.DepthCue(color=tuple(settings.depth_cue_color), near=settings.depth_cue_near,
                                      far=settings.depth_cue_far, b_min=settings.depth_cue_b_min,
                                      b_max=settings.depth_cue_b_max)
        except core.SceneError as exc:
            raise ExportError(f"Scene {scene.name!r}: the Chiaro panel's Depth Cue is refused ({exc}); "
                              "set Near below Far and Min at most Max (Render properties > Chiaro)") from None
    return ambient, depth_cue


def scene_ambient(scene):
    """The ambient intensity C_A, (3,) float64, that the export gives ``scene``.

    The Chiaro setting Ambient (``scene.chiaro.ambient_source``) chooses:

    * ``"world"`` (the default, and the only choice without the add-on's
      settings): the world's uniform radiance L, its Background node's
      Color x Strength (:func:`world_radiance`), as C_A = L
      (:func:`.units.world_ambient`).  No world, or a black one, gives
      C_A = 0: unlit points are black, as in Cycles' direct light.
    * ``"constant"``: the lecture's constant C_A, ``scene.chiaro.ambient``
      (slides 27-29).

    Raises
    ------
    ExportError
        A non-finite world radiance or constant, naming where to fix it.
    """
    settings = chiaro_settings(scene)
    if settings is not None and settings.ambient_source == "constant":
        ambient = np.array(settings.ambient[:3], dtype=np.float64)
        if not np.all(np.isfinite(ambient)):
            raise ExportError(f"Scene {scene.name!r}: the Chiaro panel's Ambient (C_A) is {vector_text(ambient)}; "
                              "use finite values (Render properties > Chiaro > Ambient)")
        return ambient
    radiance = world_radiance(scene.world)
    if not np.all(np.isfinite(radiance)):
        raise ExportError(f"World {scene.world.name!r}: the Background Color x Strength is "
                          f"{vector_text(radiance)}; use finite values (World properties > Surface)")
    return units.world_ambient(radiance)


def world_background(world):
    """The Background node on the Surface of ``world``'s active output, or None (no world, no
    nodes, nothing linked, or another node there)."""
    if world is None or not uses_nodes(world) or world.node_tree is None:
        return None
    node = output_surface_node(world.node_tree, follow_reroutes=False)
    return node if node is not None and node.type == "BACKGROUND" else None


def world_radiance(world):
    """The uniform radiance of a world: its Background node's colour x strength, else its colour."""
    if world is None:
        return (0.0, 0.0, 0.0)
    tree = world.node_tree if uses_nodes(world) else None
    if tree is not None:
        node = world_background(world)
        if node is not None:
            color = np.asarray(node_value(node, "Color", (0.0, 0.0, 0.0)), dtype=np.float64)
            return tuple(color * node_value(node, "Strength", 1.0))
        if output_surface_node(tree, follow_reroutes=False) is None:
            return (0.0, 0.0, 0.0)
    return tuple(world.color[:3])


def scene_environment(scene, warnings=None):
    """(environment, ambient_source) of ``scene`` for :class:`core.Scene`.

    The environment is :func:`world_environment`, hidden from the camera
    (``visible_to_camera=False``: the background stays transparent, the
    world still lights) under Film > Transparent or when the world's Ray
    Visibility leaves out Camera.  The ambient source follows
    the Chiaro setting Ambient: "World" (the default) gives
    ``"environment"`` whenever there is a world: the environment's
    nine-coefficient irradiance E(n) / pi (for a uniform world E / pi = L,
    the C_A of :func:`scene_ambient`).  Materials that reflect the
    environment (``Material.reflection``, by default) take its diffuse light
    as alpha_d E(n) / pi beside its specular reflection, instead of the
    ambient term (core.shading.environment_light), so that a metal does not
    see the world twice.  "Constant C_A" always gives ``"constant"``.
    """
    environment = world_environment(scene.world, warnings)
    if environment is not None and not _camera_sees_world(scene):
        environment = core.Environment(color=environment.color, image=environment.image,
                                       strength=environment.strength, rotation_deg=environment.rotation_deg,
                                       name=environment.name, visible_to_camera=False)
    settings = chiaro_settings(scene)
    constant = settings is not None and settings.ambient_source == "constant"
    if environment is not None and not constant:
        return environment, "environment"
    return environment, "constant"


def _camera_sees_world(scene):
    """False under Film > Transparent or when the world's Ray Visibility hides it from the camera."""
    if scene.render.film_transparent:
        return False
    visibility = getattr(scene.world, "cycles_visibility", None)     # the Cycles add-on's setting
    return bool(getattr(visibility, "camera", True))


def world_environment(world, warnings=None):
    """The :class:`core.Environment` of ``world``, or None without a world.

    * A Background node on the Surface, its Color unlinked (or from an RGB
      node): a uniform environment of Color x Strength.
    * Its Color from an Environment Texture node (Equirectangular, with an
      image): the image as a latitude-longitude map x Strength, turned by
      the Z rotation of a Mapping node on the texture's Vector (Chiaro reads
      only that rotation; a location or scale there is warned about).
    * Anything else (a Sky Texture, a mix of shaders or colours, another
      projection, a missing image): the uniform radiance of
      :func:`world_radiance` (what the ambient C_A uses), with a warning in
      ``warnings`` naming the node.

    Raises
    ------
    ExportError
        A non-finite or negative image, colour or strength, naming the world.
    """
    if world is None:
        return None
    warn = warnings if warnings is not None else []
    tree = world.node_tree if uses_nodes(world) else None
    background = world_background(world)
    try:
        if background is not None:
            strength = node_value(background, "Strength", 1.0)
            color_socket = background.inputs.get("Color")
            source = _linked_node(color_socket)
            if source is not None and source.type == "TEX_ENVIRONMENT":
                found = _environment_texture(world, source, strength, warn)
                if found is not None:
                    return found
            elif source is not None and source.type not in ("RGB",):
                warn.append(f"World {world.name!r}: the Background's Color comes from node {source.name!r} "
                            f"({source.bl_idname}), which Chiaro does not map; the background and the ambient "
                            "use the Background's own Color x Strength instead")
        elif tree is not None:
            node = output_surface_node(tree, follow_reroutes=False)
            if node is not None:
                warn.append(f"World {world.name!r}: the Surface is node {node.name!r} ({node.bl_idname}), not a "
                            "Background; the background and the ambient use the world's viewport Color")
        return core.Environment(color=np.maximum(np.asarray(world_radiance(world), dtype=np.float64), 0.0),
                                name=world.name)
    except core.SceneError as exc:
        raise ExportError(f"World {world.name!r}: {exc} (World properties > Surface)") from None


def _linked_node(socket, _depth=0):
    """The node linked to ``socket`` (through reroutes), or None."""
    if socket is None or not socket.is_linked or _depth > 16:
        return None
    node = socket.links[0].from_node
    return _linked_node(node.inputs[0], _depth + 1) if node.type == "REROUTE" else node


def _environment_texture(world, node, strength, warn):
    """The core.Environment of an Environment Texture node, or None (warned) when it cannot be read."""
    image = node.image
    where = f"World {world.name!r}: Environment Texture {node.name!r}"
    if node.projection != "EQUIRECTANGULAR":
        warn.append(f"{where} uses the {node.projection.title()} projection; Chiaro reads Equirectangular only, "
                    "so the world is its Background Color x Strength")
        return None
    if image is None or image.size[0] == 0 or image.size[1] == 0:
        warn.append(f"{where} has no image (or it cannot be loaded); the world is its Background Color x Strength")
        return None
    rotation = 0.0
    mapping = _linked_node(node.inputs.get("Vector"))
    if mapping is not None:
        if mapping.type == "MAPPING":
            rot = mapping.inputs.get("Rotation")
            rotation = math.degrees(rot.default_value[2]) if rot is not None else 0.0
            loc, scale = mapping.inputs.get("Location"), mapping.inputs.get("Scale")
            if (rot is not None and (abs(rot.default_value[0]) > 1e-9 or abs(rot.default_value[1]) > 1e-9)) or \
                    (loc is not None and any(abs(v) > 1e-9 for v in loc.default_value)) or \
                    (scale is not None and any(abs(v - 1.0) > 1e-9 for v in scale.default_value)):
                warn.append(f"{where}: Chiaro reads only the Z rotation of Mapping {mapping.name!r}; its X/Y "
                            "rotation, location and scale are ignored")
        elif mapping.type != "TEX_COORD":
            warn.append(f"{where}: its Vector comes from node {mapping.name!r} ({mapping.bl_idname}), which "
                        "Chiaro does not map; the image is looked up along the plain view direction")
    return core.Environment(image=image_pixels(image), strength=strength, rotation_deg=rotation,
                            name=world.name)


def image_pixels(image):
    """A Blender image as a linear (H, W, 3) float64 array, row 0 at the top (Chiaro's maps).

    Blender stores rows from the bottom.  Float images (HDR, EXR) hold
    scene-linear values; byte images in the sRGB colour space are decoded to
    linear (their ``pixels`` are the encoded values).
    """
    width, height = image.size
    channels = image.channels
    flat = np.empty(width * height * channels, dtype=np.float32)
    image.pixels.foreach_get(flat)
    pixels = flat.reshape(height, width, channels)[::-1]
    rgb = pixels[..., :3] if channels >= 3 else np.repeat(pixels[..., :1], 3, axis=2)
    rgb = rgb.astype(np.float64)
    if not image.is_float and image.colorspace_settings.name in ("sRGB", "sRGB 2.1"):
        rgb = core.image.srgb_decode(rgb).astype(np.float64)
    return np.ascontiguousarray(rgb)
