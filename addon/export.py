"""Blender scene -> :class:`core.Scene`: the only module that reads bpy scene data.

Data flows one way (STYLE.md): the evaluated depsgraph is read, never
written, into a :class:`core.Scene`; everything after that is core's.

Geometry
--------
Every entry of ``depsgraph.object_instances`` is visited once, so that
modifiers are applied and instances from collections, particles and
geometry nodes come out at their ``instance.matrix_world``.

* Mesh objects are read from their evaluated mesh (``object.data`` of the
  evaluated object: no copy).  Curves, surfaces, text and metaballs arrive
  (Blender 3.0 and later) as an instance of their own evaluated mesh and
  are read the same way; only if none arrives is the object converted with
  ``object.to_mesh()``, freed with ``object.to_mesh_clear()`` at once.
* Polygons are triangulated by Blender's loop triangles; positions,
  triangle corners, material indices and corner normals are read with
  ``foreach_get`` into NumPy arrays (no Python loop per vertex or face).
* Normals: a mesh whose normals live on the vertices (``normals_domain ==
  'POINT'``: smooth, no sharp edges, no custom normals) is exported without
  normals, so that core estimates them with the render's vertex-normal
  weighting (slide 50).  Any other mesh (flat faces, sharp edges, custom
  split normals) is exported with Blender's per-corner normals, (F, 3, 3).
* A mesh shared by several instances (or linked duplicates) is read once;
  the instances share its arrays and differ in ``transform`` only.
* Mirrored transforms (negative determinant) are kept in
  ``Mesh.transform``: core's normal matrix carries the normals and core
  swaps the winding of mirrored meshes, so front faces stay front.
* Objects hidden from the render are left out: a render depsgraph does not
  contain them; for a viewport depsgraph (Compare, Export), objects (and
  instancers) with ``hide_render`` and objects only in collections with
  ``hide_render`` are skipped here.  The viewport's own Rendered mode
  (``view`` given) shows what the viewport shows.

Materials (the Principled BSDF mapping, :func:`principled_to_material`)
-----------------------------------------------------------------------
Blender's Principled BSDF (base colour B, metallic M, roughness R, IOR n,
specular IOR level S, specular tint T) becomes the lecture's parameters::

    diffuse   alpha_d  = (1 - M) B        the Lambert albedo (units.py puts
                                          Lambert's 1/pi into the light)
    ambient   alpha_a  = B                C_A alpha_a is then the world's
                                          unoccluded diffuse light for a
                                          dielectric, and a metal's tint
    F0                 = (1 - M) F0_d T + M B,
                         F0_d = ((n - 1)/(n + 1))^2 * 2 S   (S = 0.5: plain IOR)
    roughness m        = max(R^2, 0.05)   Beckmann's m = the GGX alpha R^2
                                          that Blender uses (the two lobes
                                          have about the same width at the
                                          same alpha, Walter et al. 2007);
                                          clamped because a local model
                                          cannot draw a mirror's zero-width
                                          highlight of a point light
    shininess s        = 2 / m^2 - 2      the Blinn-Phong exponent of the
                                          same lobe width (Walter et al.)
    specular  alpha_sp = F0 (s + 8) / 8   the peak of the energy-normalized
                                          Blinn-Phong BRDF (s + 8)/(8 pi),
                                          with the 1/pi in the light as for
                                          the diffuse term

alpha_sp serves all three lighting models.  With it, Phong and Blinn-Phong
highlights have about Cycles' peak brightness (Phong's (r.v)^s lobe is
wider than Blinn-Phong's (n.h)^s at the same s, as slide 37 warns).
Cook-Torrance as the lecture writes it (slide 38; core adds the cosine)
already carries F0 in its Fresnel term F, so its highlight is 4 alpha_sp /
pi times the physically based one: about 0.24 x for the default plastic,
about 4 x for a polished metal; set alpha_sp = pi/4 in the material's
Chiaro panel to compare Cook-Torrance with Cycles.

All colours are clamped to >= 0 and F0 to [0, 1].  The material's Chiaro
panel (``material.chiaro.use_override``) replaces all six values.  Only
the node linked to the active Material Output's Surface counts: a
Principled BSDF as above, a Diffuse BSDF as a Lambert surface of its colour
(no specular), a Glossy / Metallic BSDF as a metal of its colour and
roughness, an Emission or anything else as the material's viewport display
values (``diffuse_color``, ``metallic``, ``roughness``).  Sockets linked to
RGB / Value nodes (through reroutes) take those nodes' values; sockets
linked to anything else (textures) take the socket's own unlinked value.
Transmission, coat, sheen, subsurface and emission are ignored.  Slots
without a material, objects without slots and materials without nodes get
Blender's default surface: grey 0.8, roughness 0.5 (0.4 for the viewport
display), IOR 1.5, as Cycles renders them.

Lights (:func:`export_light`; units in :mod:`.units`)
-------------------------------------------------------
* Point -> ``core.PointLight`` at the object's origin.
* Spot -> ``core.SpotLight`` along the object's -Z, cutoff = spot_size / 2,
  exponent from ``spot_blend`` (:func:`units.spot_exponent_from_blend`:
  the exponent that puts the same power into the cone; blend 0 -> 0) or
  the light panel's explicit exponent.
* Sun -> ``core.DirectionalLight`` along the object's -Z; its angle is
  ignored (hard shadows).
* Area -> a ``core.SpotLight`` at the light's centre along its -Z with a
  90 degree cutoff and exponent 1: a one-sided Lambertian emitter of the
  light's power, I(theta) = (P / pi) cos(theta).  Its size only enters
  through ``normalize``; its shadows are hard; ``spread`` is ignored.
* Point, spot and area lights fall off with Blender's inverse square law,
  att = 1 / d^2, unless the light panel selects the lecture's
  1 / (constant + linear d + quadratic d^2) (slide 40).
* Per-light diffuse / specular factors, cutoff distance and use_shadow are
  ignored (core's lights have one intensity and every light casts shadows).

Camera
------
The scene camera (or ``camera_object``): perspective from lens, sensor size
and sensor fit; orthographic from ortho_scale; clip start / end as near /
far.  Shift and non-square pixels are not represented (a warning says so);
panoramic cameras raise :class:`ExportError`.  ``view`` = (view_matrix,
projection_matrix, width, height) of a 3D viewport replaces the camera.

Errors
------
:class:`ExportError` (a :class:`core.SceneError`) names the object and the
fix: no camera, NaN or infinite vertex positions, nothing to render.
Problems that still leave an image (an empty mesh, a zero-scale object, an
ignored camera shift) go into the optional ``warnings`` list instead.
"""

from __future__ import annotations

import math

import bpy
import numpy as np

from .. import core
from . import units

__all__ = [
    "ExportError",
    "export_scene",
    "export_mesh",
    "read_mesh_arrays",
    "export_material",
    "principled_to_material",
    "default_material",
    "export_light",
    "export_light_names",
    "export_camera",
    "camera_from_view",
    "write_scene_file",
    "CHIARO_OT_export_scene",
    "register",
    "unregister",
]


class ExportError(core.SceneError):
    """The Blender scene cannot be exported; the message names the object and the fix."""


# Object types that have surface geometry through Object.to_mesh().
_CONVERTIBLE_TYPES = {"CURVE", "SURFACE", "FONT", "META"}

# Blender's defaults for a surface without a material (Principled BSDF defaults).
_DEFAULT_BASE_COLOR = (0.8, 0.8, 0.8)
_DEFAULT_ROUGHNESS = 0.5
_DEFAULT_IOR = 1.5
_DEFAULT_SPECULAR_LEVEL = 0.5

# Smallest Beckmann m exported from a Principled roughness (see the module docstring).
_MIN_BECKMANN_M = 0.05


def _matrix(m):
    """A mathutils.Matrix (or nested sequence) as a (4, 4) float64 array."""
    return np.array(m, dtype=np.float64).reshape(4, 4)


# --------------------------------------------------------------------------
# meshes
# --------------------------------------------------------------------------

class MeshArrays:
    """One Blender mesh as NumPy arrays, in object space.

    Attributes
    ----------
    vertices : (V, 3) float32
    triangles : (F, 3) int32
        Vertex indices of Blender's loop triangles (counter-clockwise seen
        from the front, as Blender's polygons).
    normals : None or (F, 3, 3) float32
        Per-corner normals (None when the mesh's normals live on vertices).
    material_index : (F,) int32
        The polygon's material slot index of each triangle.
    """

    __slots__ = ("vertices", "triangles", "normals", "material_index")

    def __init__(self, vertices, triangles, normals, material_index):
        self.vertices, self.triangles = vertices, triangles
        self.normals, self.material_index = normals, material_index


def read_mesh_arrays(mesh, *, normals="auto"):
    """Read a ``bpy.types.Mesh`` into :class:`MeshArrays` with ``foreach_get``.

    Parameters
    ----------
    mesh : bpy.types.Mesh
        Usually an evaluated mesh; only its runtime loop-triangle cache is
        touched, never its data.
    normals : "auto", "corner" or "none"
        "auto": per-corner normals unless ``mesh.normals_domain == 'POINT'``
        (see the module docstring); "corner": always; "none": never.

    Returns
    -------
    MeshArrays
    """
    mesh.calc_loop_triangles()
    tris = mesh.loop_triangles
    nt, nv = len(tris), len(mesh.vertices)
    vertices = np.empty(nv * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", vertices)
    triangles = np.empty(nt * 3, dtype=np.int32)
    tris.foreach_get("vertices", triangles)
    material_index = np.empty(nt, dtype=np.int32)
    tris.foreach_get("material_index", material_index)
    corner = None
    if normals == "corner" or (normals == "auto" and mesh.normals_domain != "POINT"):
        loops = np.empty(nt * 3, dtype=np.int32)
        tris.foreach_get("loops", loops)
        loop_normals = np.empty(len(mesh.loops) * 3, dtype=np.float32)
        mesh.corner_normals.foreach_get("vector", loop_normals)
        corner = loop_normals.reshape(-1, 3)[loops].reshape(nt, 3, 3)
    return MeshArrays(vertices.reshape(nv, 3), triangles.reshape(nt, 3), corner, material_index)


def _slot_materials(obj, mesh):
    """The materials of an evaluated object's slots (None for empty slots)."""
    slots = [slot.material for slot in obj.material_slots]
    if not slots and mesh is not None:
        slots = list(mesh.materials)
    return slots


def export_mesh(obj, *, matrix_world=None, slot_ids=None, name=None, normals="auto", arrays=None):
    """One evaluated object as a :class:`core.Mesh`, or None if it has no triangles.

    Parameters
    ----------
    obj : bpy.types.Object
        An evaluated object (``obj.evaluated_get(depsgraph)`` or an
        ``object_instances`` entry's ``object``) of type MESH, CURVE,
        SURFACE, FONT or META.
    matrix_world : (4, 4) float, optional
        ``world_from_object``; ``obj.matrix_world`` if None.
    slot_ids : (S,) int, optional
        The scene material index of each material slot; all 0 if None.
    name : str, optional
        The core mesh's name (``obj.name`` if None).
    normals : "auto", "corner" or "none"
        See :func:`read_mesh_arrays`.
    arrays : MeshArrays, optional
        Already read arrays (skips reading ``obj``).

    Raises
    ------
    ExportError
        If a vertex position is NaN or infinite.
    """
    name = obj.name if name is None else name
    if arrays is None:
        arrays = _read_object(obj, normals)
    if arrays is None or len(arrays.triangles) == 0:
        return None
    return _core_mesh(arrays, matrix_world if matrix_world is not None else _matrix(obj.matrix_world),
                      slot_ids, name)


def _read_object(obj, normals):
    """MeshArrays of an evaluated object; temporary meshes are freed at once."""
    if obj.type == "MESH":
        return read_mesh_arrays(obj.data, normals=normals)
    if obj.type in _CONVERTIBLE_TYPES:
        mesh = obj.to_mesh()
        try:
            return None if mesh is None else read_mesh_arrays(mesh, normals=normals)
        finally:
            obj.to_mesh_clear()
    return None


def _core_mesh(arrays, matrix_world, slot_ids, name):
    if not np.all(np.isfinite(arrays.vertices)):
        bad = int(np.argwhere(~np.all(np.isfinite(arrays.vertices), axis=1))[0, 0])
        raise ExportError(
            f"Object {name!r}: vertex {bad} has a NaN or infinite position "
            f"{arrays.vertices[bad].tolist()}; fix the mesh or the modifier that produces it"
        )
    if slot_ids is None or len(slot_ids) == 0:
        material_ids = 0
    else:
        # Blender clamps a polygon's material index to the last slot.
        lookup = np.asarray(slot_ids, dtype=np.int64)
        material_ids = lookup[np.clip(arrays.material_index, 0, len(lookup) - 1)]
    return core.Mesh(arrays.vertices, arrays.triangles, transform=matrix_world, normals=arrays.normals,
                     material_ids=material_ids, name=name)


def _instance_of(base, matrix_world, name):
    """A core.Mesh sharing ``base``'s (read-only) arrays with another transform.

    The transform is validated by constructing a one-triangle core.Mesh, so
    that a singular or non-affine matrix fails the same way as in core.
    """
    probe = core.Mesh(np.eye(3), [[0, 1, 2]], transform=matrix_world, name=name)
    mesh = object.__new__(core.Mesh)
    mesh.__dict__.update(base.__dict__)
    mesh.name = probe.name
    mesh.transform = probe.transform
    return mesh


# --------------------------------------------------------------------------
# materials
# --------------------------------------------------------------------------

def principled_to_material(name, base_color, metallic=0.0, roughness=_DEFAULT_ROUGHNESS, ior=_DEFAULT_IOR,
                           specular_level=_DEFAULT_SPECULAR_LEVEL, specular_tint=(1.0, 1.0, 1.0)):
    """The lecture's material for Principled BSDF values (the mapping of the module docstring).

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
    beckmann_m = max(r * r, _MIN_BECKMANN_M)
    shininess = 2.0 / beckmann_m ** 2 - 2.0
    return core.Material(
        name=name,
        ambient=b,
        diffuse=(1.0 - m) * b,
        specular=f0 * (shininess + 8.0) / 8.0,
        shininess=shininess,
        roughness=beckmann_m,
        f0=f0,
    )


def default_material():
    """Blender's default surface (no material): grey 0.8, roughness 0.5, IOR 1.5."""
    return principled_to_material("Default", _DEFAULT_BASE_COLOR)


def _socket_value(socket, _depth=0):
    """An input socket's value: its own, or that of an RGB / Value node linked to it."""
    if socket.is_linked and _depth < 16:
        link = socket.links[0]
        node = link.from_node
        if node.type == "REROUTE":
            return _socket_value(node.inputs[0], _depth + 1)
        if node.type in ("RGB", "VALUE"):
            value = link.from_socket.default_value
            return tuple(value) if node.type == "RGB" else float(value)
    value = socket.default_value
    return float(value) if isinstance(value, float) else tuple(value)


def _value(node, name, default):
    socket = node.inputs.get(name)
    if socket is None:
        return default
    v = _socket_value(socket)
    if isinstance(default, float):
        return float(v if isinstance(v, float) else np.mean(v[:3]))
    return tuple(v[:3]) if not isinstance(v, float) else (v, v, v)


def _uses_nodes(datablock):
    """Whether a material or world renders from its node tree (always, from Blender 5.0 on)."""
    if bpy.app.version >= (5, 0, 0):   # use_nodes is deprecated there and no longer switches nodes off
        return True
    return bool(getattr(datablock, "use_nodes", True))


def _surface_node(material):
    """The shader node linked to the active material output's Surface, or None."""
    tree = material.node_tree
    if tree is None or not _uses_nodes(material):
        return None
    output = tree.get_output_node("CYCLES") or tree.get_output_node("ALL")
    if output is None:
        return None
    surface = output.inputs.get("Surface")
    node = None
    for _ in range(16):
        if surface is None or not surface.is_linked:
            return node
        node = surface.links[0].from_node
        if node.type != "REROUTE":
            return node
        surface = node.inputs[0]
    return None


def export_material(material):
    """The :class:`core.Material` of a Blender material (None -> the default grey).

    See the module docstring for the mapping; ``material.chiaro`` overrides it.
    """
    if material is None:
        return default_material()
    name = material.name
    settings = _chiaro_settings(material)
    if settings is not None and settings.use_override:
        return core.Material(name=name, ambient=tuple(settings.ambient), diffuse=tuple(settings.diffuse),
                             specular=tuple(settings.specular), shininess=settings.shininess,
                             roughness=settings.roughness, f0=tuple(settings.f0))
    node = _surface_node(material)
    kind = node.type if node is not None else None
    if kind == "BSDF_PRINCIPLED":
        return principled_to_material(
            name,
            _value(node, "Base Color", _DEFAULT_BASE_COLOR),
            metallic=_value(node, "Metallic", 0.0),
            roughness=_value(node, "Roughness", _DEFAULT_ROUGHNESS),
            ior=_value(node, "IOR", _DEFAULT_IOR),
            specular_level=_value(node, "Specular IOR Level", _DEFAULT_SPECULAR_LEVEL),
            specular_tint=_value(node, "Specular Tint", (1.0, 1.0, 1.0)),
        )
    if kind == "BSDF_DIFFUSE":
        return principled_to_material(name, _value(node, "Color", _DEFAULT_BASE_COLOR), specular_level=0.0,
                                      roughness=1.0)
    if kind in ("BSDF_GLOSSY", "BSDF_ANISOTROPIC", "BSDF_METALLIC"):
        color = _value(node, "Color", None) if node.inputs.get("Color") else _value(node, "Base Color",
                                                                                    _DEFAULT_BASE_COLOR)
        return principled_to_material(name, color, metallic=1.0,
                                      roughness=_value(node, "Roughness", _DEFAULT_ROUGHNESS))
    return principled_to_material(name, tuple(material.diffuse_color[:3]), metallic=material.metallic,
                                  roughness=material.roughness)


class _MaterialTable:
    """The scene's material list: one entry per Blender material, index 0 = the default grey."""

    def __init__(self):
        self.materials = [default_material()]
        self._index = {}

    def index(self, material):
        if material is None:
            return 0
        key = material.original.as_pointer()
        idx = self._index.get(key)
        if idx is None:
            idx = self._index[key] = len(self.materials)
            self.materials.append(export_material(material))
        return idx


# --------------------------------------------------------------------------
# lights
# --------------------------------------------------------------------------

def _chiaro_settings(datablock):
    """``datablock.chiaro`` read from the original datablock (None without the add-on).

    Evaluated copies miss changes made to add-on properties from Python,
    which do not tag the depsgraph; the original always holds the current
    values (animation writes them there too).
    """
    return getattr(datablock.original, "chiaro", None)


def _attenuation(light):
    settings = _chiaro_settings(light)
    if settings is not None and settings.attenuation_mode == "lecture":
        att = (settings.attenuation_constant, settings.attenuation_linear, settings.attenuation_quadratic)
        if not any(a > 0 for a in att):
            raise ExportError(
                f"Light {light.name!r}: the lecture attenuation coefficients are all 0; set the "
                "constant, linear or quadratic coefficient above 0 in the light's Chiaro panel"
            )
        return tuple(float(a) for a in att)
    return (0.0, 0.0, 1.0)


def export_light(obj, matrix_world=None, name=None):
    """A :class:`core.PointLight`, :class:`core.SpotLight` or :class:`core.DirectionalLight`.

    Parameters
    ----------
    obj : bpy.types.Object
        An evaluated light object.
    matrix_world : (4, 4) float, optional
        ``obj.matrix_world`` if None.
    name : str, optional

    See the module docstring for the mapping and :mod:`.units` for the units.
    """
    light = obj.data
    name = obj.name if name is None else name
    m = _matrix(obj.matrix_world) if matrix_world is None else np.asarray(matrix_world, dtype=np.float64)
    position = m[:3, 3]
    direction = -m[:3, 2]   # lights shine along their local -Z
    scale = np.linalg.norm(m[:3, :3], axis=0)
    color = units.light_color(light)
    power = units.light_power(light, scale)
    if light.type == "SUN":
        return core.DirectionalLight(direction, color=color, intensity=units.sun_intensity(power), name=name)
    attenuation = _attenuation(light)
    if light.type == "POINT":
        return core.PointLight(position, color=color, intensity=units.point_intensity(power),
                               attenuation=attenuation, name=name)
    if light.type == "SPOT":
        cutoff = units.spot_cutoff_deg(light.spot_size)
        settings = _chiaro_settings(light)
        if settings is not None and settings.use_spot_exponent:
            exponent = float(settings.spot_exponent)
        else:
            exponent = units.spot_exponent_from_blend(cutoff, light.spot_blend)
        return core.SpotLight(position, direction, color=color, intensity=units.point_intensity(power),
                              exponent=exponent, cutoff_deg=cutoff, attenuation=attenuation, name=name)
    if light.type == "AREA":
        # A one-sided Lambertian emitter: (P / pi) cos(theta) = a spot of exponent 1 over the half space.
        return core.SpotLight(position, direction, color=color, intensity=units.area_intensity(power),
                              exponent=1.0, cutoff_deg=90.0, attenuation=attenuation, name=name)
    raise ExportError(f"Light {name!r}: light type {light.type!r} is not supported")


# --------------------------------------------------------------------------
# camera
# --------------------------------------------------------------------------

def _render_resolution(scene):
    """Blender's final size: resolution x percentage / 100, rounded down as Blender does."""
    pct = scene.render.resolution_percentage
    return (max(1, scene.render.resolution_x * pct // 100), max(1, scene.render.resolution_y * pct // 100))


def export_camera(obj, width, height, *, pixel_aspect=(1.0, 1.0), warnings=None):
    """A :class:`core.Camera` for an evaluated camera object at ``width`` x ``height`` pixels.

    Blender's sensor fit decides which image side the sensor width (or
    ortho scale) spans: AUTO -> the larger side, HORIZONTAL -> the width,
    VERTICAL -> the height (with the sensor height).
    """
    if obj is None or obj.type != "CAMERA":
        raise ExportError("Scene: no camera; add a camera and make it the scene's active camera "
                          "(Scene properties > Camera)")
    cam = obj.data
    if cam.type == "PANO":
        raise ExportError(f"Camera {obj.name!r}: panoramic cameras are not supported; use a "
                          "perspective or orthographic camera")
    if warnings is not None:
        if abs(cam.shift_x) > 1e-6 or abs(cam.shift_y) > 1e-6:
            warnings.append(f"Camera {obj.name!r}: lens shift is ignored (the image is centred)")
        if abs(pixel_aspect[0] - pixel_aspect[1]) > 1e-6:
            warnings.append(f"Camera {obj.name!r}: non-square pixel aspect is ignored")
    aspect = width / height
    fit = cam.sensor_fit
    horizontal = fit == "HORIZONTAL" or (fit == "AUTO" and width >= height)
    kwargs = dict(width=width, height=height, near=float(cam.clip_start), far=float(cam.clip_end))
    if cam.type == "ORTHO":
        span = float(cam.ortho_scale)
        kwargs["ortho_height"] = span / aspect if horizontal else span
        kwargs["projection"] = "orthographic"
    else:
        sensor = cam.sensor_height if fit == "VERTICAL" else cam.sensor_width
        half = 0.5 * float(sensor) / float(cam.lens)
        half_h = half / aspect if horizontal else half
        kwargs["fov_deg"] = math.degrees(2.0 * math.atan(half_h))
        kwargs["projection"] = "perspective"
    try:
        return core.Camera(world_from_camera=_matrix(obj.matrix_world), **kwargs)
    except core.SceneError as exc:
        raise ExportError(f"Camera {obj.name!r}: {exc}") from None


def camera_from_view(view_matrix, projection_matrix, width, height):
    """A :class:`core.Camera` for a 3D viewport's view.

    Parameters
    ----------
    view_matrix : (4, 4) float
        ``region_3d.view_matrix`` (camera_from_world).
    projection_matrix : (4, 4) float
        ``region_3d.window_matrix`` (OpenGL clip_from_camera).  Off-centre
        terms (camera view with zoom or offset) are ignored.
    width, height : int
        The region's size in pixels.
    """
    v = _matrix(view_matrix)
    p = _matrix(projection_matrix)
    world_from_camera = np.linalg.inv(v)
    if abs(p[3, 3]) < 0.5:   # perspective: the last row is (0, 0, -1, 0)
        near = p[2, 3] / (p[2, 2] - 1.0)
        far = p[2, 3] / (p[2, 2] + 1.0)
        fov = math.degrees(2.0 * math.atan(1.0 / p[1, 1]))
        return core.Camera(world_from_camera, "perspective", fov_deg=fov, width=width, height=height,
                           near=near, far=far)
    near = (p[2, 3] + 1.0) / p[2, 2]
    far = (p[2, 3] - 1.0) / p[2, 2]
    if near < 0.0:
        # Blender's orthographic viewport clips on both sides of the view point;
        # core's near must be >= 0, so move the eye back by -near along its +Z.
        world_from_camera = world_from_camera.copy()
        world_from_camera[:3, 3] += world_from_camera[:3, 2] / np.linalg.norm(world_from_camera[:3, 2]) * -near
        far, near = far - near, 0.0
    return core.Camera(world_from_camera, "orthographic", ortho_height=2.0 / p[1, 1], width=width,
                       height=height, near=near, far=far)


# --------------------------------------------------------------------------
# scene
# --------------------------------------------------------------------------

def _render_hidden_objects(scene):
    """Pointers of the objects that a final render leaves out for collection-level ``hide_render``.

    Needed for viewport depsgraphs only (a render depsgraph does not contain
    them): an object is hidden when every collection of the scene that holds
    it has ``hide_render`` itself or on a parent collection.  Collections
    excluded from the view layer need no check here: they are not in the
    depsgraph at all.  Walks Collection datablocks, not the view layer's
    layer collections, which are not safe to read while the engine declares
    its passes.
    """
    shown, hidden = set(), set()

    def walk(collection, hidden_above):
        off = hidden_above or collection.hide_render
        target = hidden if off else shown
        for ob in collection.objects:
            target.add(ob.original.as_pointer())
        for child in collection.children:
            walk(child, off)

    walk(scene.collection, False)
    return hidden - shown


def export_light_names(scene, view_layer=None):
    """Names that :func:`export_scene` gives the lights of a final render of ``scene``.

    For the engine's shadow passes, which are declared before a depsgraph
    exists: the scene's light objects that are not hidden from renders
    (object or collection), in ``scene.objects`` order; instanced lights are
    not listed.  ``view_layer`` is accepted for the engine's call and unused.
    """
    del view_layer
    hidden = _render_hidden_objects(scene)
    return [ob.name for ob in scene.objects
            if ob.type == "LIGHT" and not ob.hide_render and ob.original.as_pointer() not in hidden]


def _scene_settings(scene):
    """(ambient C_A, depth_cue) from ``scene.chiaro`` or, without the add-on, the world."""
    settings = _chiaro_settings(scene)
    if settings is not None:
        depth_cue = None
        if settings.use_depth_cue:
            depth_cue = core.DepthCue(color=tuple(settings.depth_cue_color), near=settings.depth_cue_near,
                                      far=settings.depth_cue_far, b_min=settings.depth_cue_b_min,
                                      b_max=settings.depth_cue_b_max)
        return tuple(settings.ambient), depth_cue
    return units.world_ambient(_world_radiance(scene.world)), None


def _world_radiance(world):
    """The uniform radiance of a world: its Background node's colour x strength, else its colour."""
    if world is None:
        return (0.0, 0.0, 0.0)
    tree = world.node_tree if _uses_nodes(world) else None
    if tree is not None:
        output = tree.get_output_node("CYCLES") or tree.get_output_node("ALL")
        surface = output.inputs.get("Surface") if output is not None else None
        if surface is None or not surface.is_linked:
            return (0.0, 0.0, 0.0)
        node = surface.links[0].from_node
        if node.type == "BACKGROUND":
            color = np.asarray(_value(node, "Color", (0.0, 0.0, 0.0)), dtype=np.float64)
            return tuple(color * _value(node, "Strength", 1.0))
    return tuple(world.color[:3])


def export_scene(depsgraph, *, camera_object=None, resolution=None, view=None, progress=None, warnings=None,
                 normals="auto", final_visibility=None):
    """The :class:`core.Scene` of an evaluated depsgraph.

    Parameters
    ----------
    depsgraph : bpy.types.Depsgraph
        A render depsgraph (RenderEngine.render) or a viewport one
        (``context.evaluated_depsgraph_get()``).
    camera_object : bpy.types.Object, optional
        The camera to render through; the scene's camera if None.
    resolution : (int, int), optional
        (width, height); the scene's render resolution times its percentage if None.
    view : (view_matrix, projection_matrix, width, height), optional
        A viewport's view instead of a camera (see :func:`camera_from_view`).
    progress : callable(fraction, message), optional
        Called as objects are read; it may raise ``core.Cancelled``.
    warnings : list, optional
        Receives a message (str) for each problem that still leaves a scene.
    normals : "auto", "corner" or "none"
        See :func:`read_mesh_arrays`.
    final_visibility : bool, optional
        Leave out what a final render leaves out (``hide_render`` of objects,
        instancers and collections) also from a viewport depsgraph.  Default:
        True without ``view`` (Compare, Export), False with it: the
        viewport's Rendered mode shows what the viewport shows, as Blender's
        own engines do.  A render depsgraph has left these out already.

    Returns
    -------
    core.Scene

    Raises
    ------
    ExportError
        No camera, a non-finite vertex, nothing with triangles to render.
    """
    scene = depsgraph.scene_eval
    warn = warnings if warnings is not None else []
    if view is not None:
        view_matrix, projection_matrix, width, height = view
        camera = camera_from_view(view_matrix, projection_matrix, int(width), int(height))
    else:
        width, height = resolution if resolution is not None else _render_resolution(scene)
        cam = camera_object if camera_object is not None else scene.camera
        cam_eval = cam.evaluated_get(depsgraph) if cam is not None else None
        camera = export_camera(cam_eval, int(width), int(height),
                               pixel_aspect=(scene.render.pixel_aspect_x, scene.render.pixel_aspect_y),
                               warnings=warn)

    if final_visibility is None:
        final_visibility = view is None
    viewport = depsgraph.mode == "VIEWPORT" and final_visibility
    hidden = _render_hidden_objects(depsgraph.scene) if viewport else set()

    def is_hidden(ob):
        orig = ob.original
        return orig.hide_render or orig.as_pointer() in hidden

    materials = _MaterialTable()
    meshes, lights = [], []
    cache = {}            # (mesh key, slot ids) -> core.Mesh read once, shared by its instances
    empty = {}            # Blender object name -> core name, for objects without triangles
    instancers = set()    # names of objects that produced instances
    names = {}

    def unique(base_name):
        k = names.get(base_name, 0)
        names[base_name] = k + 1
        return base_name if k == 0 else f"{base_name}.{k}"

    convert_later = []    # (original object, name) of curves etc. without a mesh instance yet
    total = max(1, len(depsgraph.ids))
    for count, inst in enumerate(depsgraph.object_instances):
        ob = inst.object
        if progress is not None and count % 64 == 0:
            progress(min(count / total, 1.0), f"Exporting {ob.name}")
        if not inst.show_self:
            continue
        parent = inst.parent if inst.is_instance else None
        if parent is not None:
            instancers.add(parent.name)
        if viewport:
            # Collection-level hiding applies to the scene's own objects; an instanced
            # collection is often kept out of the scene or hidden on purpose.
            if parent is None and is_hidden(ob):
                continue
            if parent is not None and (ob.original.hide_render or is_hidden(parent)):
                continue
        # Curves, text, surfaces and metaballs come as an instance of their own
        # evaluated mesh (parent = the object itself): name it like the object.
        own = parent is None or parent.original == ob.original
        base_name = ob.name if own else f"{parent.name}/{ob.name}"
        matrix = _matrix(inst.matrix_world)

        if ob.type == "LIGHT":
            lights.append(export_light(ob, matrix, name=unique(base_name)))
            continue
        if ob.type in _CONVERTIBLE_TYPES and parent is None:
            # Blender 3.0+ yields the evaluated mesh of these as an instance of the
            # object itself; convert them here only if no such instance follows.
            convert_later.append((ob.original, base_name))
            continue
        if ob.type != "MESH":
            continue
        name = unique(base_name)
        if abs(np.linalg.det(matrix[:3, :3])) < 1e-12:
            warn.append(f"Object {name!r}: zero scale, left out")
            continue
        data = ob.data
        slot_ids = tuple(materials.index(mat) for mat in _slot_materials(ob, data))
        # Shared meshes (instances, linked duplicates) are read once; the sizes in
        # the key guard against a pointer reused by another (freed) mesh.
        key = (data.as_pointer(), len(data.vertices), len(data.polygons), slot_ids)
        base = cache.get(key)
        if base is not None:
            meshes.append(_instance_of(base, matrix, name))
            continue
        mesh = export_mesh(ob, matrix_world=matrix, slot_ids=slot_ids, name=name, normals=normals)
        if mesh is None:
            empty.setdefault(ob.name, name)
            continue
        cache[key] = mesh
        meshes.append(mesh)

    for original, base_name in convert_later:
        if original.name in instancers:
            continue
        name = unique(base_name)
        ob = original.evaluated_get(depsgraph)
        slot_ids = tuple(materials.index(mat) for mat in _slot_materials(ob, None))
        mesh = export_mesh(ob, matrix_world=_matrix(ob.matrix_world), slot_ids=slot_ids, name=name,
                           normals=normals)
        if mesh is None:
            empty.setdefault(original.name, name)
        else:
            meshes.append(mesh)

    for ob_name, name in empty.items():
        if ob_name not in instancers:
            warn.append(f"Object {name!r}: the mesh has no faces, left out")
    if not meshes:
        raise ExportError(
            "Scene: nothing to render; no visible object has faces"
            + (f" ({', '.join(repr(n) for n in list(empty.values())[:5])} have none)" if empty else "")
            + "; add a mesh with faces or make one visible in renders"
        )
    if not lights:
        warn.append("Scene: no lights; only the ambient term C_A alpha_a lights the scene")
    ambient, depth_cue = _scene_settings(scene)
    if progress is not None:
        progress(1.0, "Exported")
    return core.Scene(meshes, materials.materials, lights, camera, ambient=ambient, depth_cue=depth_cue)


def write_scene_file(depsgraph, path, **kwargs):
    """Export the depsgraph's scene and write it as a core scene file (.npz).

    ``python -m core render FILE.npz`` renders the file without Blender.
    Keyword arguments go to :func:`export_scene`.  Returns the core.Scene.
    """
    scene = export_scene(depsgraph, **kwargs)
    core.save_scene(scene, path)
    return scene


# --------------------------------------------------------------------------
# operator: File > Export / F3 "Chiaro: Export Scene"
# --------------------------------------------------------------------------

class CHIARO_OT_export_scene(bpy.types.Operator):
    """Write the scene as Chiaro's core scene file (.npz), which `python -m core render` renders without Blender"""

    bl_idname = "chiaro.export_scene"
    bl_label = "Chiaro: Export Scene"
    bl_options = {"REGISTER"}

    filepath: bpy.props.StringProperty(name="File Path", subtype="FILE_PATH", default="")
    filter_glob: bpy.props.StringProperty(default="*.npz", options={"HIDDEN"})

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
            scene = write_scene_file(context.evaluated_depsgraph_get(), path, warnings=warnings)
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


def register():
    bpy.utils.register_class(CHIARO_OT_export_scene)
    bpy.types.TOPBAR_MT_file_export.append(_menu_export)


def unregister():
    bpy.types.TOPBAR_MT_file_export.remove(_menu_export)
    bpy.utils.unregister_class(CHIARO_OT_export_scene)
