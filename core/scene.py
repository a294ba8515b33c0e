"""Chiaro's scene model: meshes, materials, lights, camera, depth cueing.

Every value is validated where it enters (the constructors below and
:func:`core.scenefile.load_scene`).  An invalid value raises
:class:`SceneError` whose message names the field, the value and what is
allowed; everything inside the renderer trusts the validated data.

Conventions are Blender's: a right-handed, Z-up world; the camera looks down
its local -Z with +Y up; pixel (0, 0) is the top-left pixel and pixel centres
sit at +0.5.  All arrays are stored as float64 (``int64`` for indices) and
are read-only after construction.
"""

from __future__ import annotations

import math
import os

import numpy as np

from . import environment as lat_long
from . import image as image_io
from . import transforms
from .principled import Principled
from .texture import Texture
from .validate import FLOAT_LIMIT, SceneError, _array, _is_bool, _ndim, _scalar, _shape_text, _show  # noqa: F401

# SceneError and the shared validators live in core.validate (the bottom floor, so that
# core.texture and core.principled can use them and this module can import those);
# FLOAT_LIMIT and the helpers are re-exported here, where the rest of core reads them.

__all__ = [
    "SceneError",
    "Mesh",
    "Material",
    "PointLight",
    "SpotLight",
    "DirectionalLight",
    "AreaLight",
    "AREA_SHAPES",
    "Camera",
    "DepthCue",
    "Environment",
    "Scene",
]


# --------------------------------------------------------------------------
# validation helpers: one place that turns user input into checked arrays
# --------------------------------------------------------------------------

# Bounds that keep every derived value finite in float32 (the renderer's
# image dtype, and Embree's): a coordinate, a distance or any other plain
# number of the model is at most FLOAT_LIMIT (core.validate) in magnitude, so
# that its square (a squared distance, 1e36) still fits float32 (max 3.4e38); a light's
# radiance C_l = colour x intensity and the ambient C_A are at most
# RADIANCE_LIMIT, which leaves 1e8 of headroom for reflectances (at most
# REFLECTANCE_LIMIT), BRDF peaks and sums of lights before a pixel can
# overflow to inf.
RADIANCE_LIMIT = 1e30
REFLECTANCE_LIMIT = 1e6
EXPONENT_LIMIT = 1e6          # shininess s and spot exponent f: cos^1e6 is already a delta
ROUGHNESS_RANGE = (1e-3, 1e3)  # Beckmann's m: D peaks at 1 / (pi m^2), 3e5 at m = 1e-3
# A perspective camera's near plane: clip_from_world's depth row differs from
# its w row only by 2n/f (x the rotation) and 2n (beside the eye's translation
# |eye|); float64 resolves that difference to 1e-16 of max(far, |eye|), and the
# matrix turns singular there (LinAlgError in shadow volumes).  At 1e-10 the
# difference still holds a million ulps, so the inverse keeps six digits.
NEAR_RATIO_LIMIT = 1e-10
RESOLUTION_LIMIT = 64_000_000  # pixels of one image

# Scene.ambient_source: the lecture's constant C_A, or the environment's irradiance E(n) / pi.
AMBIENT_SOURCES = ("constant", "environment")

# Material.reflection: where the specular term's light from the surroundings comes from
# (core.envmap): the scene's environment map, none, a cube map rendered from the object's
# centre, or ray-traced mirror reflections (slide 98).
REFLECTIONS = ("environment", "none", "cube_map", "mirror")

# SpotLight.falloff: the lecture's (cos theta)^f (slide 41) or Blender's smooth-step blend.
SPOT_FALLOFFS = ("exponent", "blend")

# AreaLight.shape: Blender's four area-light shapes.
AREA_SHAPES = ("square", "rectangle", "disk", "ellipse")


def _rgb(field, value, *, limit=REFLECTANCE_LIMIT):
    if _ndim(value) == 0 and not isinstance(value, (str, bytes)) and value is not None:
        _scalar(field, value)              # a bare number is grey: checked as a number first
        value = (float(value),) * 3
    arr = _array(field, value, (3,), limit=None)
    if np.any(arr < 0):
        raise SceneError(f"{field}: colour components must be >= 0, got {arr.tolist()}")
    if limit is not None and np.any(arr > limit):
        raise SceneError(f"{field}: colour components must be <= {limit:g}, got {arr.tolist()}")
    return arr


def _integer(field, value, *, low=None):
    """An integral number (1.0 is 1, 1.5 and True are refused)."""
    if _is_bool(value) or isinstance(value, (str, bytes)) or value is None or _ndim(value) != 0:
        raise SceneError(f"{field}: must be an integer, got {_show(value)}")
    if isinstance(value, (int, np.integer)):
        v = int(value)
    else:
        try:
            f = float(value)
        except Exception:
            raise SceneError(f"{field}: must be an integer, got {_show(value)}") from None
        if not (math.isfinite(f) and f.is_integer()):
            raise SceneError(f"{field}: must be an integer, got {_show(value)}")
        v = int(f)
    if abs(v) >= 2 ** 62:
        raise SceneError(f"{field}: {v} is too large for an index; use a value below 2**62")
    if low is not None and v < low:
        raise SceneError(f"{field}: must be >= {low}, got {v}")
    return v


def _name(field, value):
    if not isinstance(value, str):
        raise SceneError(f"{field}: must be a string, got {_show(value)}")
    return value


def _direction(field, value):
    d = _array(field, value, (3,))
    n = float(np.linalg.norm(d))
    if n < 1e-12:
        raise SceneError(f"{field}: zero-length direction {d.tolist()}; give a non-zero vector")
    out = d / n
    out.setflags(write=False)
    return out


def _transform(field, value):
    m = _array(field, np.eye(4) if value is None else value, (4, 4))
    if not np.allclose(m[3], [0, 0, 0, 1], atol=1e-9):
        raise SceneError(f"{field}: the last row must be (0, 0, 0, 1) for an affine transform, got {m[3].tolist()}")
    # Singular relative to the matrix's own size: |det| against the product of its
    # column lengths (Hadamard's bound, 1 for any rotation times a scale), so a
    # valid scale of 1e-5 passes and only a (nearly) flat or degenerate map fails.
    det = float(np.linalg.det(m[:3, :3]))
    size = float(np.prod(np.linalg.norm(m[:3, :3], axis=0)))
    if not abs(det) > 1e-12 * size or size == 0.0:
        raise SceneError(f"{field}: the 3x3 part is singular (determinant {det:g} for columns of lengths "
                         f"{np.linalg.norm(m[:3, :3], axis=0).round(12).tolist()}); give an invertible transform")
    return m


def _sequence(field, value, kind):
    """A list or tuple of model objects (a single object or a string is refused)."""
    if not isinstance(value, (list, tuple)):
        raise SceneError(f"{field}: expected a list of {kind}, got {_show(value)}; wrap a single one in [ ]")
    return list(value)


# --------------------------------------------------------------------------
# the model
# --------------------------------------------------------------------------

class Mesh:
    """A triangle mesh with its object-to-world transform.

    Parameters
    ----------
    vertices : (V, 3) float
        Object-space positions.
    triangles : (F, 3) int
        Vertex indices of each triangle, counter-clockwise seen from the
        front (the side the face normal points to).
    transform : (4, 4) float, optional
        ``world_from_object``, an invertible affine matrix; identity if None.
    normals : None, (V, 3) or (F, 3, 3) float, optional
        Object-space shading normals per vertex or per triangle corner.  If
        None, the renderer computes vertex normals from the faces with the
        ``normal_weighting`` that :func:`core.render` is given.
    material_ids : (F,) int or int, optional
        Index into ``Scene.materials`` per triangle (default 0).
    uv : None, (V, 2) or (F, 3, 2) float, optional
        Texture coordinates per vertex or per triangle corner (Blender's UV
        map is per corner: seams give one vertex several UVs); (0, 0) is the
        bottom-left of an image.  Needed by materials with textures.
    name : str
    polygons : None or (F,) int, optional
        Polygon id per triangle, in 0..F-1: triangles with the same id form
        one polygon (a quad or n-gon split into triangles, as Blender's loop
        triangles), which flat shading lights once, as one colour
        (:func:`core.shading.flat_frames`).  The triangles of one polygon
        share one material id.  If None (the default), every triangle is its
        own polygon: the lecture's per-triangle flat shading.
    """

    def __init__(self, vertices, triangles, transform=None, normals=None, material_ids=0, name="mesh",
                 polygons=None, uv=None):
        self.name = _name("Mesh.name", name)
        f = f"Mesh {self.name!r}"
        self.vertices = _array(f"{f}.vertices", vertices, (None, 3))
        self.triangles = _array(f"{f}.triangles", triangles, (None, 3), dtype=np.int64)
        nv = len(self.vertices)
        if self.triangles.size:
            lo, hi = int(self.triangles.min()), int(self.triangles.max())
            if lo < 0 or hi >= nv:
                bad = lo if lo < 0 else hi
                raise SceneError(
                    f"{f}.triangles: vertex index {bad} is out of range; the mesh has {nv} vertices "
                    f"(valid indices 0..{nv - 1})"
                )
        self.transform = _transform(f"{f}.transform", transform)
        nf = len(self.triangles)
        if normals is None:
            self.normals = None
        else:
            try:
                raw = np.asarray(normals)
            except Exception:       # ragged nested lists
                raw = np.asarray(None)
            if raw.ndim == 2:
                self.normals = _array(f"{f}.normals", raw, (nv, 3))
            elif raw.ndim == 3:
                self.normals = _array(f"{f}.normals", raw, (nf, 3, 3))
            else:
                raise SceneError(
                    f"{f}.normals: expected shape ({nv}, 3) per vertex or ({nf}, 3, 3) per corner, "
                    f"got {_show(normals)}"
                )
        if _ndim(material_ids) == 0:
            mids = np.full(nf, _integer(f"{f}.material_ids", material_ids, low=0), dtype=np.int64)
        else:
            mids = material_ids
        self.material_ids = _array(f"{f}.material_ids", mids, (nf,), dtype=np.int64)
        if nf and self.material_ids.min() < 0:
            raise SceneError(f"{f}.material_ids: negative material id {int(self.material_ids.min())}; ids are >= 0")
        self.polygons = None if polygons is None else _polygon_ids(f"{f}.polygons", polygons, self.material_ids)
        self.uv = None if uv is None else _uv(f"{f}.uv", uv, nv, nf)

    def corner_uv(self):
        """UV of each triangle's corners, (F, 3, 2) float64, or None without UVs."""
        if self.uv is None:
            return None
        return self.uv if self.uv.ndim == 3 else self.uv[self.triangles]

    @property
    def normals_kind(self):
        """``None``, ``"vertex"`` or ``"corner"``."""
        if self.normals is None:
            return None
        return "vertex" if self.normals.ndim == 2 else "corner"

    def __repr__(self):
        return f"Mesh({self.name!r}, {len(self.vertices)} vertices, {len(self.triangles)} triangles)"


def _polygon_ids(field, value, material_ids):
    """Checked polygon ids (F,) int64 of a mesh whose triangles have ``material_ids``."""
    nf = len(material_ids)
    if _ndim(value) == 0:
        raise SceneError(f"{field}: expected one polygon id per triangle, shape ({nf},), got {_show(value)}; "
                         "give None when every triangle is its own polygon")
    ids = _array(field, value, (nf,), dtype=np.int64)
    if not nf:
        return ids
    lo, hi = int(ids.min()), int(ids.max())
    if lo < 0 or hi >= nf:
        raise SceneError(f"{field}: polygon id {lo if lo < 0 else hi} is out of range; the mesh has {nf} triangles, "
                         f"so at most {nf} polygons with ids 0..{nf - 1}")
    # One material per polygon, or it could not be one colour: compare each
    # triangle's material with the one its polygon got (any of its triangles').
    polygon_material = np.empty(nf, dtype=np.int64)
    polygon_material[ids] = material_ids
    bad = np.flatnonzero(polygon_material[ids] != material_ids)
    if len(bad):
        t = int(bad[0])
        raise SceneError(f"{field}: polygon {int(ids[t])} has triangles of materials {int(material_ids[t])} and "
                         f"{int(polygon_material[ids[t]])}; a polygon has one material (give its triangles the same "
                         "material id, or split it into polygons of their own)")
    return ids


def _uv(field, value, nv, nf):
    """Checked texture coordinates: (V, 2) per vertex or (F, 3, 2) per corner, float64."""
    ndim = _ndim(value)
    if ndim == 2:
        return _array(field, value, (nv, 2))
    if ndim == 3:
        return _array(field, value, (nf, 3, 2))
    raise SceneError(f"{field}: expected shape ({nv}, 2) per vertex or ({nf}, 3, 2) per corner, got {_show(value)}")


ALPHA_MODES = ("clip", "hashed")     # Material.alpha_mode: a fixed threshold, or one hashed per point


class Material:
    """Material parameters of the lecture's local lighting models.

    ``ambient``, ``diffuse``, ``specular`` are the RGB reflectances
    alpha_a, alpha_d, alpha_sp (slides 29 to 39); ``shininess`` is the Phong /
    Blinn-Phong exponent s; ``roughness`` is Beckmann's m; ``f0`` is the RGB
    reflectance at normal incidence of Schlick's Fresnel approximation.

    Texture slots (:class:`core.texture.Texture`, or None):

    * ``diffuse_texture``: a colour texture that modulates alpha_a and alpha_d
      per sample (the fixed-function pipeline's GL_MODULATE with a separate
      specular colour: highlights keep the light's colour).
    * ``normal_texture``: a "non-color" tangent-space normal map (Blender's
      Normal Map node, OpenGL +Y) with ``normal_strength``; it bends the
      per-sample normal, so it shows in Phong shading (per-pixel lighting)
      only: flat and Gouraud evaluate the model at faces and corners.
    * ``roughness_texture``, ``metallic_texture``: Blender's Roughness and
      Metallic sockets driven by a (grey, "non-color") texture.  They need
      ``principled`` (:class:`core.principled.Principled`), the inputs the
      lecture's parameters were made from: Phong shading maps them per
      sample; flat and Gouraud take each texture's mean.

    ``specular_ct`` (RGB, or None = ``specular``): alpha_sp of the
    Cook-Torrance term alone (lamps and environment light).  Cook-Torrance's
    f already holds F0 in its Fresnel term F and a normalised D, so a
    material made to match a physically based one (Blender's Principled
    BSDF: pi / 4, docs/export.md) needs another weight there than the
    peak of Phong's and Blinn-Phong's lobes; None keeps the lecture's one
    alpha_sp for all three models.

    ``specular_grazing`` (RGB in [0, 1], or None): Fresnel on environment
    light for Phong and Blinn-Phong (docs/choices.md).  None: the
    environment is reflected by the model's own term, alpha_sp A(s, n.v)
    (the lecture's lobes as they are).  Set: by Schlick's reflectance from
    ``f0`` at normal incidence to ``specular_grazing`` at grazing incidence,
    f0 + (specular_grazing - f0) w, w = (1 - v.h)^5 averaged over the
    model's lobe, which still filters the map (Blender's Principled BSDF:
    1; 0 for a surface without a specular layer).  Lamps keep the lecture's
    term either way; Cook-Torrance, whose F is Schlick's, does not read it.

    ``reflection`` (slide 98): what the specular term reflects besides the
    lights, one of :data:`REFLECTIONS`: "environment" (the default) the
    scene's environment, pre-filtered by the lighting model's lobe
    (:mod:`core.envmap`; nothing without a ``Scene.environment``); "none"
    the lights only; "cube_map" a cube map rendered from the object's
    centre and "mirror" ray-traced mirror reflections, where the renderer
    supplies them (the environment otherwise).

    Alpha testing (cut-outs; :mod:`core.alpha`): the material's coverage a
    is ``alpha`` (Blender's Principled Alpha value, in [0, 1]) times, with
    ``alpha_texture``, that texture's alpha per sample (its 4th channel,
    or its grey value without one).  A sample with a < ``alpha_threshold``
    (in [0, 1], default 0.5, as GL_ALPHA_TEST with GL_GEQUAL and Blender's
    Alpha Clip) is not a surface: the camera sees what lies behind it and
    light passes it in every shadow technique (shadow volumes excepted:
    docs/shadows.md).  ``alpha_mode``: ``"clip"`` (the default, that fixed
    threshold) or ``"hashed"`` (the threshold a hash of the point, uniform
    in (0, 1), per camera sample, map texel and shadow-ray hit: partial
    alpha dithers, and its coverage converges to a with supersampling, PCF
    or soft-shadow rays, as Blender's Hashed / Dithered and Cycles'
    stochastic transparency do; ``alpha_threshold`` is not read).  Alpha
    blending is left out: a sample is either surface or not.
    """

    TEXTURE_SLOTS = ("diffuse_texture", "normal_texture", "roughness_texture", "metallic_texture", "alpha_texture")

    def __init__(self, name="material", ambient=(0.1, 0.1, 0.1), diffuse=(0.8, 0.8, 0.8),
                 specular=(0.5, 0.5, 0.5), shininess=32.0, roughness=0.3, f0=(0.04, 0.04, 0.04),
                 diffuse_texture=None, normal_texture=None, normal_strength=1.0, roughness_texture=None,
                 metallic_texture=None, principled=None, alpha=1.0, alpha_texture=None, alpha_threshold=0.5,
                 alpha_mode="clip", reflection="environment", specular_ct=None, specular_grazing=None):
        self.name = _name("Material.name", name)
        f = f"Material {self.name!r}"
        if not isinstance(reflection, str) or reflection not in REFLECTIONS:
            raise SceneError(f"{f}.reflection: must be one of {', '.join(map(repr, REFLECTIONS))}, "
                             f"got {_show(reflection)}")
        self.reflection = reflection
        self.ambient = _rgb(f"{f}.ambient", ambient)
        self.diffuse = _rgb(f"{f}.diffuse", diffuse)
        self.specular = _rgb(f"{f}.specular", specular)
        self.specular_ct = None if specular_ct is None else _rgb(f"{f}.specular_ct", specular_ct)
        self.specular_grazing = None if specular_grazing is None else _rgb(f"{f}.specular_grazing", specular_grazing,
                                                                            limit=1.0)
        self.shininess = _scalar(f"{f}.shininess", shininess, low=0.0, high=EXPONENT_LIMIT)
        lo, hi = ROUGHNESS_RANGE
        self.roughness = _scalar(f"{f}.roughness", roughness, low=0.0, low_open=True, high=hi)
        if self.roughness < lo:
            raise SceneError(f"{f}.roughness: must be in [{lo:g}, {hi:g}] (Beckmann's D peaks at 1 / (pi m^2)), "
                             f"got {self.roughness}")
        self.f0 = _rgb(f"{f}.f0", f0)
        if np.any(self.f0 > 1):
            raise SceneError(f"{f}.f0: Fresnel reflectance must be in [0, 1], got {self.f0.tolist()}")
        slots = dict(diffuse_texture=diffuse_texture, normal_texture=normal_texture,
                     roughness_texture=roughness_texture, metallic_texture=metallic_texture,
                     alpha_texture=alpha_texture)
        for slot, value in slots.items():
            if value is not None and not isinstance(value, Texture):
                raise SceneError(f"{f}.{slot}: expected a core.texture.Texture or None, got {type(value).__name__}")
        if principled is not None and not isinstance(principled, Principled):
            raise SceneError(f"{f}.principled: expected a core.principled.Principled or None, "
                             f"got {type(principled).__name__}")
        for slot in ("roughness_texture", "metallic_texture"):
            if slots[slot] is not None and principled is None:
                raise SceneError(f"{f}.{slot}: needs the material's Principled inputs (principled=...) to map "
                                 "the texture to the lecture's parameters; use Material.from_principled")
        self.principled = principled
        self.roughness_texture = roughness_texture
        self.metallic_texture = metallic_texture
        if normal_texture is not None and (normal_texture.channels < 3 or normal_texture.colorspace == "sRGB"):
            raise SceneError(
                f"{f}.normal_texture: a normal map needs 3 channels stored as data; got "
                f"{normal_texture.channels} channel(s) in {normal_texture.colorspace!r}: use colorspace='non-color'")
        self.diffuse_texture = diffuse_texture
        self.normal_texture = normal_texture
        self.normal_strength = _scalar(f"{f}.normal_strength", normal_strength, low=0.0)
        self.alpha = _unit_scalar(f"{f}.alpha", alpha, "the coverage: 1 opaque, 0 a hole")
        self.alpha_threshold = _unit_scalar(f"{f}.alpha_threshold", alpha_threshold,
                                            "samples with alpha below it are cut out; 0.5 is Blender's Alpha Clip")
        self.alpha_texture = alpha_texture
        if not isinstance(alpha_mode, str) or alpha_mode not in ALPHA_MODES:
            raise SceneError(f"{f}.alpha_mode: must be one of {', '.join(map(repr, ALPHA_MODES))} (a fixed "
                             f"threshold, or a hashed one per point), got {_show(alpha_mode)}")
        self.alpha_mode = alpha_mode

    @classmethod
    def from_principled(cls, name, principled, **textures):
        """A material with the lecture's parameters of ``principled`` (core.principled.Principled)
        and the given texture slots (keywords of this class)."""
        return cls(name=name, principled=principled, **principled.lecture_parameters(), **textures)

    @property
    def textured(self):
        """True when any texture slot is filled."""
        return any(getattr(self, slot) is not None for slot in self.TEXTURE_SLOTS)

    @property
    def alpha_tested(self):
        """True when some sample of this material can be cut out (alpha below the threshold)."""
        if self.alpha_mode == "hashed":
            return self.alpha_texture is not None or self.alpha < 1.0
        if self.alpha_threshold <= 0.0:
            return False
        return self.alpha_texture is not None or self.alpha < self.alpha_threshold

    def __repr__(self):
        return f"Material({self.name!r})"


def _unit_scalar(field, value, meaning):
    """A float in [0, 1] (a bool is refused); the message says what the field means."""
    if _is_bool(value):
        raise SceneError(f"{field}: must be a number in [0, 1] ({meaning}), got {value!r}")
    v = _scalar(field, value)
    if not 0.0 <= v <= 1.0:
        raise SceneError(f"{field}: must lie in [0, 1] ({meaning}), got {v:g}")
    return v


def _attenuation(field, value):
    att = _array(field, value, (3,))
    if np.any(att < 0) or not np.any(att > 0):
        raise SceneError(
            f"{field}: (constant, linear, quadratic) must be >= 0 and not all zero, got {att.tolist()}"
        )
    return att


class _Light:
    kind = "light"

    def _common(self, color, intensity, name):
        self.name = _name(f"{type(self).__name__}.name", name)
        f = f"{type(self).__name__} {self.name!r}"
        self.color = _rgb(f"{f}.color", color, limit=RADIANCE_LIMIT)
        self.intensity = _scalar(f"{f}.intensity", intensity, low=0.0, high=RADIANCE_LIMIT, limit=None)
        peak = float(np.max(self.color)) * self.intensity
        if not peak <= RADIANCE_LIMIT:
            raise SceneError(
                f"{f}.intensity: colour x intensity = {peak:g} is beyond the radiance limit {RADIANCE_LIMIT:g} "
                "(pixels would overflow float32 to inf); lower the intensity or scale all lights down")

    @property
    def radiance(self):
        """C_l: the light's colour times its intensity, (3,) float64."""
        return self.color * self.intensity


class PointLight(_Light):
    """An isotropic point light at ``position``.

    ``attenuation`` = (constant, linear, quadratic) gives
    att(d) = 1 / (constant + linear d + quadratic d^2).  The lecture's slide 40
    has no constant term; Chiaro adds one (the OpenGL form) so that a light
    can also be left unattenuated with (1, 0, 0).  The default (0, 0, 1) is
    the physical inverse-square law.

    ``radius`` (>= 0, default 0: the lecture's point) makes it a sphere of
    that radius (Blender's Radius, ``shadow_soft_size``): its shadows are
    soft (:mod:`core.shadows.raytrace` samples the sphere's visible cap),
    its local lighting stays the point's (a uniform sphere lights every
    point outside it as a point at its centre does, exactly for the
    diffuse term of a point the whole sphere is above; see
    :func:`core.lighting.c_orig`).
    """

    kind = "point"

    def __init__(self, position, color=(1, 1, 1), intensity=1.0, attenuation=(0.0, 0.0, 1.0), name="point",
                 radius=0.0):
        self._common(color, intensity, name)
        self.position = _array(f"PointLight {self.name!r}.position", position, (3,))
        self.attenuation = _attenuation(f"PointLight {self.name!r}.attenuation", attenuation)
        self.radius = _scalar(f"PointLight {self.name!r}.radius", radius, low=0.0)

    @property
    def is_hard(self):
        """True for a light of no size (radius 0): one shadow ray, today's hard shadow."""
        return self.radius == 0.0


class SpotLight(_Light):
    """A spotlight: a point light whose light is confined to a cone of
    half-angle ``cutoff_deg`` around ``direction`` d (0 outside it), with one
    of two fall-offs inside the cone, chosen by ``falloff``:

    * ``"exponent"`` (the default): the lecture's factor (slide 41)
      spot(p) = (d^T (p - l) / |p - l|)^f, f = ``exponent``;
    * ``"blend"``: Blender's (Cycles') soft edge, a smooth step from 0 at
      the cone's edge to 1 over the fraction ``blend`` (Blender's Spot
      Blend, in [0, 1]) of the interval [cos(cutoff), 1] of the cosine; see
      :func:`core.lighting.spot`.

    The field that the other fall-off uses is kept but not read: ``blend``
    with ``"exponent"``, ``exponent`` with ``"blend"``.

    ``radius`` (>= 0, default 0) is the lamp's size, as
    :class:`PointLight`'s: soft shadows, a point's local lighting.
    """

    kind = "spot"

    def __init__(self, position, direction, color=(1, 1, 1), intensity=1.0, exponent=1.0, cutoff_deg=45.0,
                 attenuation=(0.0, 0.0, 1.0), name="spot", falloff="exponent", blend=0.15, radius=0.0):
        self._common(color, intensity, name)
        f = f"SpotLight {self.name!r}"
        self.position = _array(f"{f}.position", position, (3,))
        self.direction = _direction(f"{f}.direction", direction)
        self.exponent = _scalar(f"{f}.exponent", exponent, low=0.0, high=EXPONENT_LIMIT)
        self.cutoff_deg = _scalar(f"{f}.cutoff_deg", cutoff_deg, low=0.0, low_open=True, high=90.0)
        self.attenuation = _attenuation(f"{f}.attenuation", attenuation)
        if not isinstance(falloff, str) or falloff not in SPOT_FALLOFFS:
            raise SceneError(f"{f}.falloff: must be one of {', '.join(map(repr, SPOT_FALLOFFS))} (the lecture's "
                             f"exponent f or Blender's blend), got {_show(falloff)}")
        self.falloff = falloff
        self.blend = _scalar(f"{f}.blend", blend, low=0.0, high=1.0)
        self.radius = _scalar(f"{f}.radius", radius, low=0.0)

    @property
    def is_hard(self):
        """True for a light of no size (radius 0): one shadow ray, today's hard shadow."""
        return self.radius == 0.0


class DirectionalLight(_Light):
    """A light at infinity shining along ``direction`` (Blender's sun); no
    attenuation and no spot factor.

    ``angle_deg`` in [0, 180] (default 0: the lecture's light at infinity)
    is the sun's angular diameter (Blender's Angle): its shadows are soft
    (:mod:`core.shadows.raytrace` samples the cone of half-angle
    ``angle_deg / 2`` around -``direction``); its local lighting stays the
    directional light's.
    """

    kind = "directional"

    def __init__(self, direction, color=(1, 1, 1), intensity=1.0, name="sun", angle_deg=0.0):
        self._common(color, intensity, name)
        self.direction = _direction(f"DirectionalLight {self.name!r}.direction", direction)
        self.angle_deg = _scalar(f"DirectionalLight {self.name!r}.angle_deg", angle_deg, low=0.0, high=180.0)

    @property
    def is_hard(self):
        """True for a light of no size (angle 0): one shadow ray, today's hard shadow."""
        return self.angle_deg == 0.0


class AreaLight(_Light):
    """A flat, one-sided light of a size (Blender's area light).

    Parameters
    ----------
    position : (3,) float
        The centre of the light.
    direction : (3,) float, optional
        Where it shines: the normal of its front side (Blender's local -Z).
        Give either ``direction`` (and optionally ``up``) or ``world_from_light``.
    up : (3,) float, optional
        The light's local +Y (the ``size_y`` axis), projected into its
        plane; default: world +Z, or +Y when the light faces straight up or
        down.
    world_from_light : (4, 4) float, optional
        Blender's frame instead: the columns x, y (the shape's axes) and z
        (the light shines along -z); scale is ignored (the sizes are world
        units), the translation is ignored in favour of ``position``.
    shape : "square", "rectangle", "disk" or "ellipse"
    size : float > 0
        The side (square), the extent along x (rectangle), the diameter
        (disk) or the diameter along x (ellipse), in world units.
    size_y : float > 0, optional
        The extent along y of a rectangle or ellipse (default ``size``);
        a square or disk must leave it None or equal to ``size``.
    color, intensity
        C_l = color x intensity is the light's *radiant intensity along its
        normal* in the units of the other lights: a small area light lights
        a point p at distance d like a spot of C_l cos(theta_l) / d^2
        (theta_l the angle at the light between its normal and p), which
        is how Blender's area power maps (P / pi along the normal for a
        one-sided Lambertian emitter, ``addon/export/units.py``).  Its
        radiance is uniform, C_l / area, over the front side only; behind
        its plane it is dark.

    Local lighting: :func:`core.lighting.area_irradiance` (exact
    for polygons) and a representative-point specular; see
    :mod:`core.lighting`.  It has no lecture attenuation (the falloff is
    the integral's own).
    """

    kind = "area"
    is_hard = False

    def __init__(self, position, direction=None, color=(1, 1, 1), intensity=1.0, shape="square", size=1.0,
                 size_y=None, up=None, world_from_light=None, name="area"):
        self._common(color, intensity, name)
        f = f"AreaLight {self.name!r}"
        self.position = _array(f"{f}.position", position, (3,))
        if not isinstance(shape, str) or shape not in AREA_SHAPES:
            raise SceneError(f"{f}.shape: must be one of {', '.join(map(repr, AREA_SHAPES))}, got {_show(shape)}")
        self.shape = shape
        self.size = _scalar(f"{f}.size", size, low=0.0, low_open=True)
        if size_y is None:
            self.size_y = self.size
        else:
            self.size_y = _scalar(f"{f}.size_y", size_y, low=0.0, low_open=True)
            if shape in ("square", "disk") and self.size_y != self.size:
                raise SceneError(f"{f}.size_y: a {shape} has one size, got size {self.size} and size_y "
                                 f"{self.size_y}; use shape='{'rectangle' if shape == 'square' else 'ellipse'}' "
                                 "or leave size_y None")
        if world_from_light is not None:
            if direction is not None or up is not None:
                raise SceneError(f"{f}.world_from_light: give either world_from_light or direction (and up), "
                                 "not both")
            m = _transform(f"{f}.world_from_light", world_from_light)
            x = m[:3, 0] / np.linalg.norm(m[:3, 0])
            z = m[:3, 2]
            y = np.cross(z, x)
            if np.linalg.norm(y) < 1e-9:
                raise SceneError(f"{f}.world_from_light: its x and z columns are parallel; give a frame")
            y = y / np.linalg.norm(y)
            if float(np.dot(y, m[:3, 1])) < 0:       # a mirrored frame: keep the given y's side
                y = -y
            normal = np.cross(x, y)                  # local +z of the orthonormalised frame
            if float(np.dot(normal, z)) < 0:
                normal = -normal
            self.direction = -normal
        else:
            if direction is None:
                raise SceneError(f"{f}.direction: give the direction the light shines (its normal), or "
                                 "world_from_light")
            self.direction = _direction(f"{f}.direction", direction)
            if up is None:
                up = (0.0, 0.0, 1.0) if abs(self.direction[2]) < 0.999 else (0.0, 1.0, 0.0)
            up = _direction(f"{f}.up", up)
            y = up - np.dot(up, self.direction) * self.direction
            if np.linalg.norm(y) < 1e-9:
                raise SceneError(f"{f}.up: {up.tolist()} is parallel to the direction; give another up vector")
            y = y / np.linalg.norm(y)
            x = np.cross(y, -self.direction)         # x, y, -direction: a right-handed frame
        self.axis_x = np.array(x, dtype=np.float64)
        self.axis_y = np.array(y, dtype=np.float64)
        d = np.array(self.direction, dtype=np.float64)
        for a in (self.axis_x, self.axis_y, d):
            a.setflags(write=False)
        self.direction = d

    @property
    def area(self):
        """The emitting area in square world units."""
        if self.shape in ("disk", "ellipse"):
            return math.pi * self.size * self.size_y / 4.0
        return self.size * self.size_y

    @property
    def world_from_light(self):
        """(4, 4): columns axis_x, axis_y, -direction and the position (Blender's light frame, no scale)."""
        m = np.eye(4)
        m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = self.axis_x, self.axis_y, -self.direction, self.position
        return m


class Camera:
    """A pinhole (perspective) or orthographic camera.

    Parameters
    ----------
    world_from_camera : (4, 4) float
        The camera's placement; it looks down its local -Z with +Y up.  The
        rotation part must be orthonormal; scale is removed (a scaled and
        mirrored matrix is refused).  An orthonormal matrix with determinant
        -1 is a mirrored camera: ``mirrored`` is True, ``world_from_camera``
        holds the frame with its x axis negated (a rotation) and the
        renderer flips the image left-right, as Blender does; ``placement``
        gives the matrix as it was given.
    projection : "perspective" or "orthographic"
    fov_deg : float
        Vertical field of view (perspective), in (0, 180).
    ortho_height : float
        Height of the view volume in world units (orthographic).
    width, height : int
        Resolution in pixels.
    near, far : float
        Clip distances along the view direction, 0 < near < far (orthographic
        allows near >= 0 ... any near < far).  A perspective near must be at
        least ``NEAR_RATIO_LIMIT`` (1e-10) x max(far, |eye|).
    """

    def __init__(self, world_from_camera=None, projection="perspective", fov_deg=50.0, ortho_height=2.0,
                 width=640, height=480, near=0.1, far=1000.0):
        if not isinstance(projection, str) or projection not in ("perspective", "orthographic"):
            raise SceneError(f"Camera.projection: must be 'perspective' or 'orthographic', got {_show(projection)}")
        self.projection = projection
        m = _transform("Camera.world_from_camera", world_from_camera)
        r = m[:3, :3]
        # A mirrored camera (an orthonormal frame with determinant -1; in Blender one
        # scaled (-1, 1, 1)) renders the mirror image, as Blender does: the matrices are
        # built from the frame with its x axis negated, and the renderer flips every
        # image of the Result left-right at the end (core.render.mirror_result).
        self.mirrored = bool(np.allclose(r.T @ r, np.eye(3), atol=1e-5) and np.linalg.det(r) < 0)
        if self.mirrored:
            m = m.copy()
            m[:3, 0] = -m[:3, 0]
            m.setflags(write=False)
        elif not np.allclose(r.T @ r, np.eye(3), atol=1e-5):
            # Remove scale and shear (Blender cameras may carry object scale): keep the
            # orientation, as Blender itself does when it renders through a scaled camera.
            u, _, vt = np.linalg.svd(r)
            rot = u @ vt
            if np.linalg.det(rot) < 0:
                raise SceneError("Camera.world_from_camera: the rotation is mirrored (negative determinant)")
            m = m.copy()
            m[:3, :3] = rot
            m.setflags(write=False)
        self.world_from_camera = m
        self.fov_deg = _scalar("Camera.fov_deg", fov_deg, low=0.0, low_open=True)
        if self.fov_deg >= 180.0:
            raise SceneError(f"Camera.fov_deg: must be in (0, 180), got {self.fov_deg}")
        self.ortho_height = _scalar("Camera.ortho_height", ortho_height, low=0.0, low_open=True)
        for fname, v in (("width", width), ("height", height)):
            try:
                ok = _integer(f"Camera.{fname}", v) > 0
            except SceneError:
                ok = False
            if not ok:
                raise SceneError(f"Camera.{fname}: resolution must be a positive integer, got {_show(v)}")
        self.width, self.height = int(width), int(height)
        if self.width * self.height > RESOLUTION_LIMIT:
            raise SceneError(f"Camera.width/height: {self.width}x{self.height} is over the 64-megapixel limit; "
                             "lower the resolution")
        self.near = _scalar("Camera.near", near, low=0.0, low_open=(projection == "perspective"))
        self.far = _scalar("Camera.far", far)
        if self.near >= self.far:
            raise SceneError(f"Camera.near/far: near ({self.near}) must be smaller than far ({self.far})")
        if projection == "perspective":
            reach = max(self.far, float(np.linalg.norm(m[:3, 3])))
            if self.near < NEAR_RATIO_LIMIT * reach:
                raise SceneError(
                    f"Camera.near: {self.near:g} is below {NEAR_RATIO_LIMIT:g} x max(far, distance of the camera "
                    f"from the origin) = {NEAR_RATIO_LIMIT * reach:g}; float64 cannot invert the projection "
                    "beyond that; raise near (or lower far)")

    @classmethod
    def look_at(cls, eye, target, up=(0.0, 0.0, 1.0), **kwargs):
        """A camera at ``eye`` looking at ``target`` with ``up`` as the image's up."""
        eye = _array("Camera.look_at eye", eye, (3,))
        target = _array("Camera.look_at target", target, (3,))
        forward = target - eye
        if np.linalg.norm(forward) < 1e-12:
            raise SceneError("Camera.look_at: eye and target are the same point; give distinct points")
        up = _direction("Camera.look_at up", up)
        try:
            m = transforms.world_from_view(eye, forward, up)
        except ValueError:
            raise SceneError("Camera.look_at: up is parallel to the view direction; choose another up vector") from None
        return cls(world_from_camera=m, **kwargs)

    # -- derived transforms -------------------------------------------------
    @property
    def eye(self):
        """Camera position in world space, (3,)."""
        return self.world_from_camera[:3, 3].copy()

    @property
    def forward(self):
        """Unit view direction in world space (the camera's -Z), (3,)."""
        return -self.world_from_camera[:3, 2].copy()

    @property
    def camera_from_world(self):
        # Inverted once per placement and kept (read-only): NumPy's inverse is LAPACK's, and
        # with OpenBLAS 0.3.23 (NumPy 1.26) even a 4x4 one wakes its threads, which then
        # busy-wait for 0.1 s on the core the render's own threads want.
        kept = self.__dict__.get("_camera_from_world")
        if kept is None or kept[0] is not self.world_from_camera:
            inverse = np.linalg.inv(self.world_from_camera)
            inverse.setflags(write=False)
            kept = self._camera_from_world = (self.world_from_camera, inverse)
        return kept[1]

    @property
    def aspect(self):
        return self.width / self.height

    @property
    def clip_from_camera(self):
        """OpenGL-style projection matrix (camera space -> clip space)."""
        if self.projection == "perspective":
            return transforms.perspective(math.tan(math.radians(self.fov_deg) / 2.0), self.near, self.far,
                                          self.aspect)
        return transforms.orthographic(self.ortho_height / 2.0, self.near, self.far, self.aspect)

    @property
    def clip_from_world(self):
        return self.clip_from_camera @ self.camera_from_world

    @property
    def placement(self):
        """``world_from_camera`` as given, (4, 4): with its x axis negated back when mirrored."""
        if not self.mirrored:
            return self.world_from_camera
        m = self.world_from_camera.copy()
        m[:3, 0] = -m[:3, 0]
        m.setflags(write=False)
        return m

    def with_resolution(self, width, height):
        """The same camera with another resolution (for supersampling, previews)."""
        camera = Camera(self.placement, self.projection, self.fov_deg, self.ortho_height,
                        width, height, self.near, self.far)
        if np.array_equal(camera.world_from_camera, self.world_from_camera):     # the same frame: its inverse too
            camera._camera_from_world = (camera.world_from_camera, self.camera_from_world)
        return camera

    def __repr__(self):
        return f"Camera({self.projection}, {self.width}x{self.height})"


class DepthCue:
    """Depth cueing (slide 44): C_final = b C_orig + (1 - b) C_DC.

    The slide only bounds b to [B_min, B_max]; Chiaro chooses OpenGL's linear
    fog: b = B_max at camera distance <= ``near``, B_min at >= ``far``, and
    linear in distance between them.
    """

    def __init__(self, color=(0.5, 0.6, 0.7), near=1.0, far=100.0, b_min=0.0, b_max=1.0):
        self.color = _rgb("DepthCue.color", color, limit=RADIANCE_LIMIT)
        self.near = _scalar("DepthCue.near", near, low=0.0)
        self.far = _scalar("DepthCue.far", far)
        if self.near >= self.far:
            raise SceneError(f"DepthCue.near/far: near ({self.near}) must be smaller than far ({self.far})")
        self.b_min = _scalar("DepthCue.b_min", b_min, low=0.0, high=1.0)
        self.b_max = _scalar("DepthCue.b_max", b_max, low=0.0, high=1.0)
        if self.b_min > self.b_max:
            raise SceneError(f"DepthCue.b_min/b_max: b_min ({self.b_min}) must be <= b_max ({self.b_max})")


class Environment:
    """The light from infinitely far away: a constant colour or a latitude-longitude map.

    Blender's World: camera rays that hit nothing show it (the background),
    and with ``Scene.ambient_source = "environment"`` the ambient term is
    alpha_a E(n) / pi, E the environment's irradiance of the normal n
    (:meth:`irradiance`).

    Parameters
    ----------
    color : (3,) float or float, optional
        A uniform radiance (before ``strength``).  Give either ``color`` or ``image``.
    image : (H, W, 3) float, or a path (str, os.PathLike), optional
        An equirectangular (latitude-longitude) HDR map in linear RGB, row 0
        at the top (the zenith, +Z), read through :func:`core.image.read_image`
        when a path is given (EXR needs OpenImageIO).  The mapping is
        Blender's (:mod:`core.environment`): the image's centre looks along
        +X.  H, W >= 1.
    strength : float, >= 0
        Multiplies the radiance (Blender's Background Strength).
    rotation_deg : float
        A turn of the lookup about Z, as Blender's Mapping node (type Point)
        before an Environment Texture: the direction d reads the map at
        R_z(rotation_deg) d, so the picture appears turned by -rotation_deg.
    name : str
    visible_to_camera : bool
        True (the default): camera rays that hit nothing show it.  False:
        it only lights (the ambient term); the background stays black with
        alpha 0, as Blender's Film > Transparent or a world hidden from
        camera rays.

    The radiance L = value x strength is at most ``RADIANCE_LIMIT``.  Arrays
    are float64 and read-only; :attr:`path` keeps the file name (or None).
    """

    def __init__(self, color=None, image=None, strength=1.0, rotation_deg=0.0, name="world", visible_to_camera=True):
        self.name = _name("Environment.name", name)
        f = f"Environment {self.name!r}"
        if not _is_bool(visible_to_camera):
            raise SceneError(f"{f}.visible_to_camera: must be True or False, got {_show(visible_to_camera)}")
        self.visible_to_camera = bool(visible_to_camera)
        if (color is None) == (image is None):
            raise SceneError(f"{f}: give exactly one of color (a uniform radiance) and image (an (H, W, 3) "
                             f"latitude-longitude map or its file), got color={_show(color)}, image={_show(image)}")
        self.strength = _scalar(f"{f}.strength", strength, low=0.0, high=RADIANCE_LIMIT, limit=None)
        self.rotation_deg = _scalar(f"{f}.rotation_deg", rotation_deg, limit=1e9)
        self.path = None
        if color is not None:
            self.color = _rgb(f"{f}.color", color, limit=RADIANCE_LIMIT)
            self.image = None
            peak = float(np.max(self.color))
        else:
            self.color = None
            if isinstance(image, (str, os.PathLike)):
                self.path = os.fspath(image)
                try:
                    image, _alpha = image_io.read_image(self.path)
                except (image_io.ImageIOError, OSError) as exc:
                    raise SceneError(f"{f}.image: cannot read {self.path!r} ({exc}); give an EXR or PNG "
                                     "latitude-longitude map, or the array itself") from None
            arr = _array(f"{f}.image", image, (None, None, 3), limit=None)
            if arr.shape[0] < 1 or arr.shape[1] < 1:
                raise SceneError(f"{f}.image: the map is empty, shape {arr.shape}; give at least 1 x 1 texels")
            if np.any(arr < 0):
                bad = np.argwhere(arr < 0)[0]
                raise SceneError(f"{f}.image: radiance must be >= 0, got {arr[tuple(bad)]} at index "
                                 f"{tuple(int(i) for i in bad)}")
            self.image = arr
            peak = float(arr.max()) if arr.size else 0.0
        if not peak * self.strength <= RADIANCE_LIMIT:
            raise SceneError(f"{f}.strength: value x strength = {peak * self.strength:g} is beyond the radiance "
                             f"limit {RADIANCE_LIMIT:g}; lower the strength")
        self._sh = None

    @property
    def is_uniform(self):
        """True for a constant colour (no map)."""
        return self.image is None

    @property
    def mean_radiance(self):
        """The radiance averaged over the sphere (solid-angle weighted), (3,) float64.

        E / pi of any normal for a uniform environment; L_00 / sqrt(4 pi) of a map.
        """
        return self.sh_coefficients()[0] / np.sqrt(4.0 * np.pi)       # Y_00 = 1 / sqrt(4 pi)

    def _map_frame(self, directions):
        return lat_long.rotate_z(np.asarray(directions, dtype=np.float64), self.rotation_deg)

    def radiance(self, directions):
        """L(d) x strength of world-space unit ``directions`` (3, N), (3, N) float64 (bilinear lookup)."""
        directions = np.asarray(directions, dtype=np.float64)
        if self.image is None:
            return np.broadcast_to((self.color * self.strength)[:, None], (3, directions.shape[1])).copy()
        u, v = lat_long.direction_to_equirectangular(self._map_frame(directions))
        return lat_long.bilinear(self.image, u, v) * self.strength

    def sh_coefficients(self):
        """The nine spherical-harmonic coefficients (9, 3) of L x strength in the map's frame.

        Projected once per environment (:func:`core.environment.sh_project`)
        and kept on the object: every render of this environment shares them.
        """
        if self._sh is None:
            if self.image is None:
                sh = lat_long.sh_project_constant(self.color * self.strength)
            else:
                sh = lat_long.sh_project(self.image) * self.strength
            sh.setflags(write=False)
            self._sh = sh
        return self._sh

    def irradiance(self, normals):
        """E(n) (3, N) float64 of world-space unit ``normals`` (3, N): Ramamoorthi and Hanrahan's
        nine-coefficient irradiance (:func:`core.environment.sh_irradiance`).

        A uniform environment of radiance L gives E = pi L for every normal.
        """
        normals = np.asarray(normals, dtype=np.float64)
        if self.image is None:
            return np.broadcast_to((np.pi * self.color * self.strength)[:, None], (3, normals.shape[1])).copy()
        return lat_long.sh_irradiance(self.sh_coefficients(), self._map_frame(normals))

    def __repr__(self):
        if self.image is None:
            what = f"color={self.color.tolist()}"
        else:
            what = f"image {self.image.shape[1]}x{self.image.shape[0]}"
        return f"Environment({self.name!r}, {what}, strength={self.strength:g})"


class Scene:
    """Everything a render needs.

    Parameters
    ----------
    meshes : list of Mesh
    materials : list of Material
        ``Mesh.material_ids`` index into this list.
    lights : list of PointLight, SpotLight, DirectionalLight, AreaLight
    camera : Camera
    ambient : (3,) float
        C_A, the global ambient intensity (slide 29).
    depth_cue : DepthCue or None
    environment : Environment or None
        What camera rays that hit nothing see (Blender's World); None (the
        default) leaves the background black with alpha 0.
    ambient_source : "constant" or "environment"
        The ambient term: the lecture's C_A alpha_a with C_A = ``ambient``
        (the default), or alpha_a E(n) / pi with E the irradiance of
        ``environment`` at the shading normal (needs an environment; a
        uniform one of radiance L gives exactly C_A = L).
    """

    def __init__(self, meshes, materials, lights, camera, ambient=(0.0, 0.0, 0.0), depth_cue=None,
                 environment=None, ambient_source="constant"):
        self.meshes = _sequence("Scene.meshes", meshes, "core.Mesh")
        self.materials = _sequence("Scene.materials", materials, "core.Material")
        self.lights = _sequence("Scene.lights", lights, "lights")
        for i, m in enumerate(self.meshes):
            if not isinstance(m, Mesh):
                raise SceneError(f"Scene.meshes[{i}]: expected core.Mesh, got {type(m).__name__}")
        for i, m in enumerate(self.materials):
            if not isinstance(m, Material):
                raise SceneError(f"Scene.materials[{i}]: expected core.Material, got {type(m).__name__}")
        for i, light in enumerate(self.lights):
            if not isinstance(light, (PointLight, SpotLight, DirectionalLight, AreaLight)):
                raise SceneError(
                    f"Scene.lights[{i}]: expected PointLight, SpotLight, DirectionalLight or AreaLight, "
                    f"got {type(light).__name__}"
                )
        if not isinstance(camera, Camera):
            raise SceneError(f"Scene.camera: expected core.Camera, got {type(camera).__name__}")
        self.camera = camera
        self.ambient = _rgb("Scene.ambient", ambient, limit=RADIANCE_LIMIT)
        if depth_cue is not None and not isinstance(depth_cue, DepthCue):
            raise SceneError(f"Scene.depth_cue: expected core.DepthCue or None, got {type(depth_cue).__name__}")
        self.depth_cue = depth_cue
        if environment is not None and not isinstance(environment, Environment):
            raise SceneError(f"Scene.environment: expected core.Environment or None, got {type(environment).__name__}")
        self.environment = environment
        if not isinstance(ambient_source, str) or ambient_source not in AMBIENT_SOURCES:
            raise SceneError(f"Scene.ambient_source: must be one of {', '.join(map(repr, AMBIENT_SOURCES))}, "
                             f"got {_show(ambient_source)}")
        if ambient_source == "environment" and environment is None:
            raise SceneError("Scene.ambient_source: 'environment' needs Scene.environment; give a core.Environment "
                             "or use ambient_source='constant'")
        self.ambient_source = ambient_source
        for m in self.meshes:
            if m.uv is None and len(m.triangles) and int(m.material_ids.max()) < len(self.materials):
                textured = [self.materials[i].name for i in np.unique(m.material_ids) if self.materials[i].textured]
                if textured:
                    raise SceneError(
                        f"Mesh {m.name!r}.uv: the mesh has no texture coordinates but uses the textured "
                        f"material {textured[0]!r}; give Mesh(uv=...) or remove the material's textures")
            if len(m.triangles) and int(m.material_ids.max()) >= len(self.materials):
                bad = int(m.material_ids.max())
                raise SceneError(
                    f"Mesh {m.name!r}.material_ids: material id {bad} has no material; the scene has "
                    f"{len(self.materials)} materials (add materials or use ids 0..{len(self.materials) - 1})"
                )
            if len(m.vertices):
                # An upper bound of |world coordinate|: |M v + t| <= max|v| * (row sum of |M|) + |t|
                # (flat reductions: a per-axis min/max of (V, 3) costs 20x more at 1M vertices).
                rows = np.abs(m.transform[:3, :3]).sum(axis=1)
                reach = float(np.max(float(np.abs(m.vertices).max()) * rows + np.abs(m.transform[:3, 3])))
                if not reach <= FLOAT_LIMIT:
                    raise SceneError(
                        f"Mesh {m.name!r}.transform: moves the mesh to world coordinates up to {reach:g}, beyond "
                        f"+-{FLOAT_LIMIT:g}; Chiaro renders in float32 (scale the scene down)")

    @property
    def triangle_count(self):
        return int(sum(len(m.triangles) for m in self.meshes))

    def __repr__(self):
        return (f"Scene({len(self.meshes)} meshes, {self.triangle_count} triangles, "
                f"{len(self.lights)} lights, {self.camera!r})")
