"""Blender materials -> the lecture's material parameters (Principled, Diffuse and Glossy BSDFs).

The mapping and its reasons are in docs/export.md ("Materials").
"""

from __future__ import annotations

import weakref

import numpy as np

from ... import core
from ...core.principled import CT_SPECULAR, Principled
from ...core.texture import uv_transform_from_mapping
from . import textures
from .common import ExportError, chiaro_settings, vector_text
from .nodes import linked_from, node_value, output_surface_node, uses_nodes

__all__ = ["principled_to_material", "default_material", "export_material", "MaterialTable"]

# Blender's defaults for a surface without a material (Principled BSDF defaults).
DEFAULT_BASE_COLOR = (0.8, 0.8, 0.8)
DEFAULT_ROUGHNESS = 0.5
DEFAULT_IOR = 1.5
DEFAULT_SPECULAR_LEVEL = 0.5

# Smallest Beckmann m exported from a Principled roughness: a local model
# cannot draw a mirror's zero-width highlight of a point light.
MIN_BECKMANN_M = 0.05


def principled_to_material(name, base_color, metallic=0.0, roughness=DEFAULT_ROUGHNESS, ior=DEFAULT_IOR,
                           specular_level=DEFAULT_SPECULAR_LEVEL, specular_tint=(1.0, 1.0, 1.0)):
    """The lecture's material for Principled BSDF values (docs/export.md, "Materials").

    Parameters
    ----------
    name : str
    base_color : (3,) float, linear RGB
    metallic, roughness : float in [0, 1]
    ior : float >= 1
    specular_level : float >= 0 (Blender's "Specular IOR Level"; 0.5 = the IOR's own F0)
    specular_tint : (3,) float

    Returns
    -------
    core.Material
    """
    b = np.maximum(np.asarray(base_color, dtype=np.float64)[:3], 0.0)
    m = min(max(float(metallic), 0.0), 1.0)
    r = min(max(float(roughness), 0.0), 1.0)
    n = max(float(ior), 1.0)
    tint = np.maximum(np.asarray(specular_tint, dtype=np.float64)[:3], 0.0)
    f0_dielectric = ((n - 1.0) / (n + 1.0)) ** 2 * 2.0 * max(float(specular_level), 0.0)
    f0 = np.clip((1.0 - m) * f0_dielectric * tint + m * b, 0.0, 1.0)
    beckmann_m = max(r * r, MIN_BECKMANN_M)
    shininess = 2.0 / beckmann_m ** 2 - 2.0
    layer = float(np.any(f0 > 0.0))
    return core.Material(
        name=name,
        ambient=b,
        diffuse=(1.0 - m) * b,
        specular=f0 * (shininess + 8.0) / 8.0,       # Phong, Blinn-Phong: the normalized lobe's peak
        # Cook-Torrance: its F and D already carry F0 and the norm; without a specular layer (F0 = 0)
        # none, where Schlick's F would still rise to 1 at grazing angles
        specular_ct=(CT_SPECULAR * layer,) * 3,
        specular_grazing=(layer,) * 3,               # Phong, Blinn-Phong: Schlick's 1 at grazing, for the world
        shininess=shininess,
        roughness=beckmann_m,
        f0=f0,
    )


def default_material():
    """Blender's default surface (no material): grey 0.8, roughness 0.5, IOR 1.5."""
    return principled_to_material("Default", DEFAULT_BASE_COLOR)


def _surface_node(material):
    """The shader node linked to the active material output's Surface, or None."""
    tree = material.node_tree
    if tree is None or not uses_nodes(material):
        return None
    return output_surface_node(tree)


def _check_finite(name, node_label, values):
    """Refuse NaN or infinite shader inputs, naming the Blender socket."""
    for socket, value in values.items():
        if not np.all(np.isfinite(np.asarray(value, dtype=np.float64))):
            shown = vector_text(value) if np.ndim(value) else f"{float(value):.4g}"
            raise ExportError(f"Material {name!r}: {node_label} {socket} is {shown}; use finite values")


def export_material(material, warnings=None):
    """The :class:`core.Material` of a Blender material (None -> the default grey).

    See docs/export.md for the mapping; ``material.chiaro`` overrides it.
    Image Texture nodes on a Principled BSDF's Base Color, Roughness,
    Metallic and (through a Normal Map node) Normal become the material's
    texture slots; ``warnings`` (a list) receives one line per socket whose
    link is not read (it then takes the socket's own value).  The UV map the
    textures use is :func:`material_uv_map` of the result.

    Raises
    ------
    ExportError
        A NaN or infinite input, named by its Blender socket or Chiaro panel field.
    """
    if material is None:
        return default_material()
    name = material.name
    settings = chiaro_settings(material)
    if settings is not None and settings.use_override:
        values = {"Ambient": tuple(settings.ambient), "Diffuse": tuple(settings.diffuse),
                  "Specular": tuple(settings.specular), "Shininess": settings.shininess,
                  "Roughness": settings.roughness, "F0": tuple(settings.f0)}
        if settings.use_specular_ct:
            values["CT Specular"] = tuple(settings.specular_ct)
        _check_finite(name, "Chiaro panel", values)
        try:
            panel = core.Material(name=name, ambient=values["Ambient"], diffuse=values["Diffuse"],
                                  specular=values["Specular"], shininess=values["Shininess"],
                                  roughness=values["Roughness"], f0=values["F0"],
                                  specular_ct=values.get("CT Specular"),
                                  specular_grazing=(1.0, 1.0, 1.0) if settings.environment_fresnel else None)
        except core.SceneError as exc:
            raise ExportError(f"Material {name!r}: the Chiaro panel's values are refused ({exc}); "
                              "correct them in Material properties > Chiaro") from None
        return _panel_alpha(panel, material, warnings)
    node = _surface_node(material)
    kind = node.type if node is not None else None
    if kind == "BSDF_PRINCIPLED":
        values = {
            "Base Color": node_value(node, "Base Color", DEFAULT_BASE_COLOR),
            "Metallic": node_value(node, "Metallic", 0.0),
            "Roughness": node_value(node, "Roughness", DEFAULT_ROUGHNESS),
            "IOR": node_value(node, "IOR", DEFAULT_IOR),
            "Specular IOR Level": node_value(node, "Specular IOR Level", DEFAULT_SPECULAR_LEVEL),
            "Specular Tint": node_value(node, "Specular Tint", (1.0, 1.0, 1.0)),
        }
        _check_finite(name, "Principled BSDF", values)
        alpha = node_value(node, "Alpha", 1.0)
        _check_finite(name, "Principled BSDF", {"Alpha": alpha})
        textured = _principled_textures(name, node, values, warnings)
        if textured is None:
            textured = principled_to_material(name, values["Base Color"], metallic=values["Metallic"],
                                              roughness=values["Roughness"], ior=values["IOR"],
                                              specular_level=values["Specular IOR Level"],
                                              specular_tint=values["Specular Tint"])
        return _with_alpha(textured, material, node, alpha, warnings)
    if kind == "BSDF_DIFFUSE":
        color = node_value(node, "Color", DEFAULT_BASE_COLOR)
        _check_finite(name, "Diffuse BSDF", {"Color": color})
        return principled_to_material(name, color, specular_level=0.0, roughness=1.0)
    if kind in ("BSDF_GLOSSY", "BSDF_ANISOTROPIC", "BSDF_METALLIC"):
        color = (node_value(node, "Color", None) if node.inputs.get("Color")
                 else node_value(node, "Base Color", DEFAULT_BASE_COLOR))
        roughness = node_value(node, "Roughness", DEFAULT_ROUGHNESS)
        _check_finite(name, node.bl_label if hasattr(node, "bl_label") else "BSDF",
                      {"Color": color, "Roughness": roughness})
        return principled_to_material(name, color, metallic=1.0, roughness=roughness)
    values = {"Color": tuple(material.diffuse_color[:3]), "Metallic": material.metallic,
              "Roughness": material.roughness}
    _check_finite(name, "Viewport Display", values)
    return principled_to_material(name, values["Color"], metallic=values["Metallic"],
                                  roughness=values["Roughness"])


class MaterialTable:
    """The scene's material list: one entry per Blender material, index 0 = the default grey.

    ``warnings`` (a list) receives the materials' export warnings;
    ``depsgraph``, when given, tells the texture cache which images changed.
    """

    def __init__(self, warnings=None, depsgraph=None):
        self.materials = [default_material()]
        self._index = {}
        self.warnings = warnings
        if depsgraph is not None:
            textures.note_updates(depsgraph)

    def textured(self, slot_ids):
        """Whether any of the scene materials ``slot_ids`` has a texture."""
        return any(self.materials[i].textured for i in slot_ids)

    def uv_map(self, slot_ids):
        """The UV map name the textured materials of ``slot_ids`` read (None: the active render UV map)."""
        for i in slot_ids:
            if self.materials[i].textured:
                return material_uv_map(self.materials[i])
        return None

    def index(self, material):
        """The scene index of ``material`` (exported on first use; None -> 0, the default grey)."""
        if material is None:
            return 0
        key = material.original.as_pointer()
        idx = self._index.get(key)
        if idx is None:
            idx = self._index[key] = len(self.materials)
            self.materials.append(_with_reflection(export_material(material, self.warnings), material))
        return idx


def _with_reflection(core_material, material):
    """``core_material`` with the Chiaro panel's Reflection (Material.reflection; "environment" without it)."""
    settings = chiaro_settings(material)
    if settings is not None:
        core_material.reflection = settings.reflection      # one of core.scene.REFLECTIONS (the enum's items)
    return core_material


# --------------------------------------------------------------------------
# image textures on a Principled BSDF
# --------------------------------------------------------------------------

# core.Material -> the UV map its textures read (a name, or None for the active render
# UV map); held beside the materials so that core.Material stays free of Blender names.
_UV_MAPS = weakref.WeakKeyDictionary()


def material_uv_map(material):
    """The UV map name a textured core.Material of this module reads (None: the active render UV map)."""
    return _UV_MAPS.get(material)

_WRAPS = {"REPEAT": "repeat", "EXTEND": "extend", "CLIP": "clip"}


def _node_label(node):
    """How a warning names a node: its kind and its name."""
    kind = getattr(node, "bl_label", None) or node.type.replace("_", " ").title()
    return f"{kind} node {node.name!r}" if kind != node.name else f"node {node.name!r}"


def _shown(value):
    return vector_text(value) if np.ndim(value) else f"{float(value):.4g}"


class _Reader:
    """One material's texture sockets: the textures read, their UV map, the warnings."""

    def __init__(self, name, warnings):
        self.name = name
        self.warnings = warnings
        self.uv_map = None
        self.uv_seen = False

    def warn(self, text):
        if self.warnings is not None:
            self.warnings.append(f"Material {self.name!r}: {text}")

    def fallback(self, socket, node, why, value):
        self.warn(f"{socket} comes from {_node_label(node)} ({why}); its value {_shown(value)} is used instead")
        return None

    def uv_source(self, image_node, socket, value):
        """(uv_map, uv_transform) of an Image Texture node's Vector input, or None (a warning said why)."""
        src, out = linked_from(image_node.inputs.get("Vector"))
        transform = None
        if src is not None and src.type == "MAPPING":
            mapping = src
            vals = {k: node_value(mapping, k, d) for k, d in (("Location", (0.0, 0.0, 0.0)),
                                                               ("Rotation", (0.0, 0.0, 0.0)),
                                                               ("Scale", (1.0, 1.0, 1.0)))}
            linked = [k for k in vals if mapping.inputs.get(k) is not None and mapping.inputs[k].is_linked]
            if linked:
                self.warn(f"{_node_label(mapping)}: linked {', '.join(linked)} not read; their values are used")
            try:
                transform = uv_transform_from_mapping(vals["Location"], vals["Rotation"], vals["Scale"],
                                                      mapping.vector_type)
            except core.SceneError as exc:
                return self.fallback(socket, mapping, str(exc), value)
            src, out = linked_from(mapping.inputs.get("Vector"))
            if src is None:
                return self.fallback(socket, mapping, "its Vector input is not linked to UV coordinates", value)
        if src is None:
            uv_map = None                                   # the Image Texture node's default: the active UV map
        elif src.type == "UVMAP" and not getattr(src, "from_instancer", False):
            uv_map = src.uv_map or None
        elif src.type == "TEX_COORD" and out.name == "UV" and not getattr(src, "from_instancer", False):
            uv_map = None
        else:
            return self.fallback(socket, src, "only UV coordinates are exported", value)
        return self.use_uv_map(uv_map), transform

    def use_uv_map(self, uv_map):
        if not self.uv_seen:
            self.uv_seen, self.uv_map = True, uv_map
        elif uv_map != self.uv_map:
            self.warn(f"textures read UV maps {self.uv_map or '(active)'!r} and {uv_map or '(active)'!r}; "
                      f"all use {self.uv_map or '(active)'!r}")
        return self.uv_map

    def image(self, socket, node, out, value, *, outputs=("Color",)):
        """The core texture of an Image Texture node linked to ``socket`` (or None, with a warning)."""
        if node.type != "TEX_IMAGE":
            return self.fallback(socket, node, "only Image Texture nodes are exported", value)
        if out.name not in outputs:
            return self.fallback(socket, node, f"its {out.name} output is not exported here", value)
        image = node.image
        if image is None:
            return self.fallback(socket, node, "it has no image", value)
        if node.projection != "FLAT":
            return self.fallback(socket, node, f"projection {node.projection} is not exported (only Flat)", value)
        if image.source not in ("FILE", "GENERATED"):
            return self.fallback(socket, node, f"image source {image.source} is not exported", value)
        uv = self.uv_source(node, socket, value)
        if uv is None:
            return None
        base = textures.image_texture(image, self.warnings, f"Material {self.name!r}: {_node_label(node)}")
        if base is None:
            return None
        wrap = _WRAPS.get(node.extension)
        if wrap is None:
            self.warn(f"{_node_label(node)}: extension {node.extension} is read as Repeat")
            wrap = "repeat"
        filt = "closest" if node.interpolation == "Closest" else "trilinear"
        return base.viewed(wrap=wrap, filter=filt, uv_transform=uv[1], name=image.name)


def _alpha_slots(reader, node):
    """The alpha keywords of core.Material read from a Principled BSDF's linked Alpha ({} without a texture)."""
    found = {}
    src, out = linked_from(node.inputs.get("Alpha"))
    if (src is not None and src.type == "MATH" and src.operation == "GREATER_THAN"
            and not src.inputs[1].is_linked and src.inputs[0].is_linked):
        # Blender 4.2+ has no Alpha Clip mode: a clip is a Math node, alpha > threshold.
        found["alpha_threshold"] = min(max(float(src.inputs[1].default_value), 0.0), 1.0)
        found["alpha_mode"] = "clip"
        src, out = linked_from(src.inputs[0])
    if src is None or src.type == "VALUE":
        return {}
    tex = reader.image("Alpha", src, out, node_value(node, "Alpha", 1.0), outputs=("Alpha", "Color"))
    if tex is not None and out.name == "Color":
        found["alpha_texture"] = tex.without_alpha()   # the colour's grey, as a Float socket reads it
    elif tex is not None and tex.channels == 4:
        found["alpha_texture"] = tex                   # (an image without alpha: its Alpha output is 1)
    else:
        return {}
    found.setdefault("alpha_mode", "hashed")
    return found


def _principled_textures(name, node, values, warnings):
    """The textured core.Material of a Principled BSDF, or None when no socket has an Image Texture."""
    reader = _Reader(name, warnings)
    found = {}
    for socket, slot in (("Base Color", "diffuse_texture"), ("Roughness", "roughness_texture"),
                         ("Metallic", "metallic_texture")):
        src, out = linked_from(node.inputs.get(socket))
        if src is None or src.type in ("RGB", "VALUE"):
            continue                                       # node_value read these
        tex = reader.image(socket, src, out, values[socket])
        if tex is not None:
            found[slot] = tex
    found.update(_alpha_slots(reader, node))
    strength = 1.0
    src, out = linked_from(node.inputs.get("Normal"))
    if src is not None:
        if src.type != "NORMAL_MAP":
            reader.fallback("Normal", src, "only a Normal Map node is exported", "the surface's normal")
        elif src.space != "TANGENT":
            reader.fallback("Normal", src, f"space {src.space} is not exported (only Tangent Space)",
                            "the surface's normal")
        else:
            strength = max(float(node_value(src, "Strength", 1.0)), 0.0)
            if src.uv_map:
                reader.use_uv_map(src.uv_map)
            img, img_out = linked_from(src.inputs.get("Color"))
            tex = None if img is None else reader.image("Normal", img, img_out, "the surface's normal")
            if tex is not None:
                if tex.colorspace == "sRGB":
                    reader.warn(f"normal map {tex.name!r} is in sRGB; it is decoded as Blender does, but normal "
                                "maps belong in Non-Color")
                    tex = core.texture.Texture.from_linear(tex.texels, colorspace="non-color", wrap=tex.wrap,
                                                           filter=tex.filter, name=tex.name,
                                                           uv_transform=tex.uv_transform)
                if tex.channels < 3:
                    reader.fallback("Normal", img, "a normal map needs an RGB image", "the surface's normal")
                else:
                    found["normal_texture"] = tex
    if not any(slot in found for slot in core.Material.TEXTURE_SLOTS):
        return None
    ior = max(float(values["IOR"]), 1.0)
    tint = np.maximum(np.asarray(values["Specular Tint"], dtype=np.float64)[:3], 0.0)
    f0_dielectric = np.clip(((ior - 1.0) / (ior + 1.0)) ** 2 * 2.0 * max(float(values["Specular IOR Level"]), 0.0)
                            * tint, 0.0, 1.0)
    base = (1.0, 1.0, 1.0) if "diffuse_texture" in found else np.maximum(values["Base Color"], 0.0)
    principled = Principled(base, min(max(float(values["Metallic"]), 0.0), 1.0),
                            min(max(float(values["Roughness"]), 0.0), 1.0), f0_dielectric, name=name)
    material = core.Material.from_principled(name, principled, normal_strength=strength, **found)
    _UV_MAPS[material] = reader.uv_map
    return material


# --------------------------------------------------------------------------
# alpha: Principled Alpha as an alpha test (docs/export.md, "Alpha")
# --------------------------------------------------------------------------

def alpha_test(material):
    """(alpha_mode, alpha_threshold) of a Blender material without a Math node clip.

    "clip" at the material's Clip Threshold where the legacy blend mode is Alpha Clip (Blender
    before 4.2; 4.2 to 5.0 turn it into Hashed, and a clip is a Math node "Greater Than", read
    by the node export); "hashed" otherwise (Hashed, Dithered, Blended, Opaque: Cycles ignores
    the mode and treats alpha as stochastic transparency, which hashed alpha testing averages
    to, and a 0/1 map's cut reproduces exactly either way).
    """
    if getattr(material, "blend_method", None) == "CLIP":
        return "clip", min(max(float(material.alpha_threshold), 0.0), 1.0)
    return "hashed", 0.5


def _panel_alpha(panel, material, warnings):
    """A Chiaro-panel material keeps the Principled BSDF's Alpha (the panel overrides the lighting only)."""
    node = _surface_node(material)
    if node is None or node.type != "BSDF_PRINCIPLED":
        return panel
    alpha = node_value(node, "Alpha", 1.0)
    _check_finite(material.name, "Principled BSDF", {"Alpha": alpha})
    reader = _Reader(material.name, warnings)
    for key, value in _alpha_slots(reader, node).items():
        setattr(panel, key, value)
    if panel.alpha_texture is not None:
        _UV_MAPS[panel] = reader.uv_map
    return _with_alpha(panel, material, node, alpha, warnings)


def _with_alpha(core_material, material, node, alpha, warnings):
    """``core_material`` with the Principled Alpha value (and its alpha texture) as an alpha test."""
    a = min(max(float(alpha), 0.0), 1.0)
    tex = core_material.alpha_texture
    if tex is not None:
        a = 1.0                                          # a linked socket's value is not read
    if a == 1.0 and tex is None:
        return core_material
    core_material.alpha = a
    if tex is None or core_material.alpha_mode != "clip":     # not a Math node's clip
        core_material.alpha_mode, core_material.alpha_threshold = alpha_test(material)
    mode, threshold = core_material.alpha_mode, core_material.alpha_threshold
    if warnings is None:
        return core_material
    label = f"Material {material.name!r}"
    if tex is None and 0.0 < a < 1.0:
        if mode == "hashed":
            what = "dithers it (hashed alpha testing); Anti-Aliasing averages the dither towards the blend"
        else:
            what = (f"alpha-tests it at {threshold:g} (cut-outs only), so the surface is "
                    + ("rendered opaque" if a >= threshold else "left out (a hole everywhere)"))
        warnings.append(f"{label}: Alpha {a:.3g} is partial transparency in Cycles; Chiaro {what}")
    elif tex is not None:
        part = tex.partial_coverage()
        if part > 0.01:
            what = ("dithers it (hashed alpha testing)" if mode == "hashed"
                    else f"cuts it at {threshold:g} (alpha testing: surface or hole)")
            warnings.append(f"{label}: {100 * part:.0f}% of the Alpha texture {tex.name!r} lies between 0 and 1; "
                            f"Cycles blends it, Chiaro {what}")
    return core_material
