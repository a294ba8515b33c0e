"""Textures in shading: the per-sample lookups and the GL_MODULATE split of the colour.

:mod:`core.shading` calls this module only where a scene has textures
(:func:`textured`); a scene without them never reaches it, so its images
stay what they were.

Every texture is looked up per sample, in every shading mode, at the
sample's UV (interpolated with the barycentrics shading is given) and, for
trilinear filtering, with the screen-space UV derivatives of the camera
pass (:func:`core.texture.surface_uv_derivatives`).

* **Diffuse texture T** (the base colour): it modulates the *primary*
  colour, as the fixed-function pipeline's GL_MODULATE did with OpenGL
  1.2's separate specular colour (GL_SEPARATE_SPECULAR_COLOR)::

      C = T (C_A alpha_a + sum_l S C_d) + sum_l S C_sp

  Phong shading gets this by multiplying alpha_a and alpha_d per sample
  (the formula is linear in them).  Flat and Gouraud shading evaluate the
  model at faces or corners, as before, once for the primary part (alpha_sp
  = 0) and once for the specular part (alpha_a = alpha_d = 0), hold or
  interpolate each, and modulate the primary one per pixel
  (:func:`modulated_shade`): a face's colour varies with the texture, its
  lighting does not.
* **Normal map**: bends the per-sample normal, so it shows in Phong shading
  (per-pixel lighting) only; flat and Gouraud light faces and corners.
* **Roughness and metallic textures** (Blender's Principled sockets): in
  Phong shading the Principled mapping (:mod:`core.principled`) runs per
  sample with the looked-up values; flat and Gouraud take each texture's
  mean (:func:`face_materials`), the model running per face or corner.
"""

from __future__ import annotations

import copy

import numpy as np

from . import lighting
from . import texture as textures
from .principled import principled_columns

__all__ = ["textured", "modulates", "face_materials", "phong_inputs", "modulated_shade"]

_DTYPE = np.float32
_LUMINANCE = np.array([0.2126, 0.7152, 0.0722])   # Rec. 709: Blender's colour-to-float conversion


# The slots shading reads; ``alpha_texture`` is the camera pass's and the shadows' (core.alpha).
SHADED_SLOTS = ("diffuse_texture", "normal_texture", "roughness_texture", "metallic_texture")


def textured(scene):
    """Whether any material of ``scene`` has a texture that shading reads (an alpha texture alone
    changes what is seen, not how it is lit: :mod:`core.alpha`)."""
    return any(getattr(m, slot) is not None for m in scene.materials for slot in SHADED_SLOTS)


def modulates(scene):
    """Whether any material has a diffuse texture (the flat and Gouraud split is needed)."""
    return bool(_with(scene, "diffuse_texture"))


def _with(scene, slot):
    """Indices of the materials whose ``slot`` holds a texture."""
    return [i for i, m in enumerate(scene.materials) if getattr(m, slot) is not None]


# --------------------------------------------------------------------------
# lookups
# --------------------------------------------------------------------------

def _uv_derivatives(geometry, surface):
    """d(u, v) per sample step, (2, K) twice (cached on the surface: every cell of a grid shares them)."""
    cached = getattr(surface, "_uv_derivatives", None)
    if cached is None:
        cached = surface._uv_derivatives = textures.surface_uv_derivatives(surface, geometry, geometry.corner_uv)
    return cached


def _sample_uv(geometry, tri, bary):
    """(2, n) float64 texture coordinates of triangles ``tri`` interpolated with ``bary`` (3, n)."""
    c = np.take(geometry.corner_uv.reshape(-1, 6), tri, axis=0).T
    return np.stack([c[0] * bary[0] + c[2] * bary[1] + c[4] * bary[2],
                     c[1] * bary[0] + c[3] * bary[1] + c[5] * bary[2]])


def _lookup(texture, geometry, surface, bary, sl, idx):
    """``texture`` at the samples ``idx`` of the block ``sl``, (C, n) float32."""
    uv = _sample_uv(geometry, surface.tri[sl][idx], bary[:, sl][:, idx])
    if texture.filter != "trilinear":
        return texture.sample(uv)
    dx, dy = _uv_derivatives(geometry, surface)
    return texture.sample(uv, dx[:, sl][:, idx], dy[:, sl][:, idx])


def _grey(value):
    """A texture's (C, n) values as one float per sample, as a Float socket reads a colour."""
    return value[0] if len(value) < 3 else _LUMINANCE @ value[:3]


def diffuse_modulation(scene, geometry, surface, bary, sl, ids):
    """T per sample of block ``sl``, (3, n) float32 (1 where a material has no diffuse texture), or None."""
    mats = _with(scene, "diffuse_texture")
    if not mats:
        return None
    out = np.ones((3, sl.stop - sl.start), dtype=_DTYPE)
    for m in mats:                       # a loop over materials, each vectorized over its samples
        idx = np.flatnonzero(ids == m)
        if len(idx):
            value = _lookup(scene.materials[m].diffuse_texture, geometry, surface, bary, sl, idx)
            out[:, idx] = value[:3] if len(value) >= 3 else value[:1]
    return out


# --------------------------------------------------------------------------
# Phong shading: the inputs of the lighting model per sample
# --------------------------------------------------------------------------

def _tangents(geometry):
    """Per-corner tangents and bitangent signs of every triangle (cached on the geometry)."""
    cached = getattr(geometry, "_tangents", None)
    if cached is None:
        cached = geometry._tangents = textures.tangent_frames(geometry.corners(), geometry.corner_uv,
                                                              geometry.corner_normal)
    return cached


def _normal_mapped(scene, geometry, surface, bary, sl, ids, normals):
    """The block's (3, n) normals bent by the materials' normal maps."""
    mats = _with(scene, "normal_texture")
    if not mats:
        return normals
    t = surface.tri[sl]
    b = bary[:, sl]
    tangent, sign = _tangents(geometry)
    out = np.array(normals, dtype=_DTYPE)
    for m in mats:
        idx = np.flatnonzero(ids == m)
        if not len(idx):
            continue
        mat = scene.materials[m]
        texel = _lookup(mat.normal_texture, geometry, surface, bary, sl, idx)[:3]
        facing = np.where(surface.back[sl][idx], -1.0, 1.0)
        n = normals[:, idx].astype(np.float64) * facing        # the front side's normal
        tt = np.einsum("ck,kcj->jk", b[:, idx], np.take(tangent, t[idx], axis=0))
        tt -= n * np.einsum("ik,ik->k", n, tt)                  # Gram-Schmidt at the sample
        tt /= np.maximum(np.sqrt(np.einsum("ik,ik->k", tt, tt)), 1e-300)
        bent = textures.perturb_normal(n, tt, np.take(sign[:, 0], t[idx]), texel, mat.normal_strength)
        out[:, idx] = bent * facing
    return out


def _columns(params, optional=False):
    """Every field of ``params`` as its own writable per-sample array (shared fields broadcast).

    ``optional``: the optional fields too, where unset as the materials without them read them
    (``specular_ct`` = ``specular``, ``specular_grazing`` NaN); the Principled mapping sets both."""
    n = params.count
    fields = {name: getattr(params, name) for name in lighting.SurfaceParams.FIELDS}
    if optional:
        fields["specular_ct"] = params.specular_for("cook_torrance")
        fields["specular_grazing"] = (np.full((3, 1), np.nan, dtype=params.specular.dtype)
                                      if params.specular_grazing is None else params.specular_grazing)
    else:
        fields.update((name, a) for name, a in params.optional().items() if a is not None)
    return {name: np.array(np.broadcast_to(a, a.shape[:-1] + (n,))) for name, a in fields.items()}


def _mapped(material):
    """Whether the Principled mapping must run per sample: roughness or metallic come from
    textures, or a metal's F0 takes its colour from the diffuse texture."""
    pr = material.principled
    return pr is not None and (material.roughness_texture is not None or material.metallic_texture is not None
                               or (material.diffuse_texture is not None and pr.metallic > 0.0))


def phong_inputs(scene, geometry, surface, bary, sl, normals, params):
    """(normals, params) of the samples of block ``sl`` with the textures applied.

    normals : (3, n) float32, the interpolated shading normals of the block
    params : SurfaceParams of the block's n samples
    """
    ids = np.take(geometry.material_id, surface.tri[sl])
    normals = _normal_mapped(scene, geometry, surface, bary, sl, ids, normals)
    tint = diffuse_modulation(scene, geometry, surface, bary, sl, ids)
    mats = [i for i, m in enumerate(scene.materials) if _mapped(m)]
    if tint is None and not mats:
        return normals, params
    fields = _columns(params, optional=bool(mats))
    if tint is not None:                 # GL_MODULATE of the primary colour: alpha_a and alpha_d
        fields["ambient"] = (fields["ambient"] * tint).astype(_DTYPE)
        fields["diffuse"] = (fields["diffuse"] * tint).astype(_DTYPE)
    for m in mats:
        idx = np.flatnonzero(ids == m)
        if not len(idx):
            continue
        mat = scene.materials[m]
        pr = mat.principled
        base = pr.base_color[:, None] * (1.0 if tint is None else tint[:, idx])
        metallic = (np.full(len(idx), pr.metallic) if mat.metallic_texture is None
                    else _grey(_lookup(mat.metallic_texture, geometry, surface, bary, sl, idx)))
        rough = (np.full(len(idx), pr.roughness) if mat.roughness_texture is None
                 else _grey(_lookup(mat.roughness_texture, geometry, surface, bary, sl, idx)))
        for name, value in principled_columns(base, metallic, rough, pr.f0_dielectric, _DTYPE).items():
            fields[name][..., idx] = value
    return normals, lighting.SurfaceParams(**fields, count=params.count)


# --------------------------------------------------------------------------
# flat and Gouraud shading
# --------------------------------------------------------------------------

def face_materials(scene):
    """The materials flat and Gouraud shading light faces and corners with.

    A material whose roughness or metallic comes from a texture takes each
    texture's mean (the model runs at faces and corners, not per pixel); its
    alpha_a and alpha_d stay the socket's base colour (the diffuse texture
    modulates them per pixel), and a metal's F0 takes the diffuse texture's
    mean tint.  Every material is returned as a copy without textures.
    """
    out = []
    for mat in scene.materials:
        if not _mapped(mat):
            out.append(_untextured(mat))
            continue
        pr = mat.principled
        m, r = _mean(mat.metallic_texture, pr.metallic), _mean(mat.roughness_texture, pr.roughness)
        tint = 1.0 if mat.diffuse_texture is None else _texel_mean(mat.diffuse_texture)[:3]
        cols = principled_columns((pr.base_color * tint)[:, None], np.array([m]), np.array([r]), pr.f0_dielectric,
                                  np.float64)
        plain = principled_columns(pr.base_color[:, None], np.array([m]), np.array([r]), pr.f0_dielectric, np.float64)
        face = _untextured(mat)
        face.ambient, face.diffuse = plain["ambient"][:, 0], plain["diffuse"][:, 0]
        face.specular, face.f0 = cols["specular"][:, 0], cols["f0"][:, 0]
        face.specular_ct, face.specular_grazing = cols["specular_ct"][:, 0], cols["specular_grazing"][:, 0]
        face.shininess, face.roughness = float(cols["shininess"][0]), float(cols["roughness"][0])
        out.append(face)
    return out


def _untextured(material):
    """A shallow copy of ``material`` with every texture slot empty."""
    out = copy.copy(material)
    for slot in material.TEXTURE_SLOTS:
        setattr(out, slot, None)
    return out


def _texel_mean(texture):
    """The mean of a texture's texels, (C,) float64."""
    return texture.texels.reshape(-1, texture.channels).mean(axis=0, dtype=np.float64)


def _mean(texture, default):
    """The mean of a scalar texture as a Float socket reads it, or ``default`` without one."""
    return default if texture is None else float(_grey(_texel_mean(texture)[:, None])[0])


def _with_materials(scene, materials):
    """A shallow copy of ``scene`` lit with other materials (the same lights, camera and ambient)."""
    view = copy.copy(scene)
    view.materials = materials
    return view


def _zeroed(materials, fields):
    """Copies of ``materials`` with the RGB ``fields`` set to 0."""
    out = []
    for mat in materials:
        m = copy.copy(mat)
        for name in fields:
            setattr(m, name, np.zeros(3))
            if name == "specular":           # every model's specular light (an unset field stays unset)
                if m.specular_ct is not None:
                    m.specular_ct = np.zeros(3)
                if m.specular_grazing is not None:     # Fresnel on environment light reads F0
                    m.specular_grazing, m.f0 = np.zeros(3), np.zeros(3)
        out.append(m)
    return out


def modulated_shade(shade, mode, model, scene, geometry, surface, bary, shadow, distribution, normals, params):
    """Flat or Gouraud C_orig (3, K) of a textured scene: T x primary + specular, per pixel.

    The face materials (:func:`face_materials`) hold no textures, so the
    calls of ``shade`` here do not come back.

    ``shade`` is :func:`core.shading.shade`, called twice on untextured
    copies of the materials (:func:`face_materials`): once with alpha_sp = 0
    (the primary colour, C_A alpha_a + sum_l S C_d) and once with alpha_a =
    alpha_d = 0 (sum_l S C_sp); the lighting model is linear in the three
    reflectances, so the two add up to the untextured colour.
    """
    faces = face_materials(scene)
    if not modulates(scene):             # roughness or metallic textures alone: their means
        return shade(mode, model, _with_materials(scene, faces), geometry, surface, bary, shadow, distribution,
                     normals, params)
    primary = _with_materials(scene, _zeroed(faces, ("specular",)))
    specular = _with_materials(scene, _zeroed(faces, ("ambient", "diffuse")))
    # The per-sample ambient alpha_a (what flat and Gouraud read of ``params``): the caller's,
    # and zero for the specular part.
    spec_params = None
    if params is not None:
        spec_params = lighting.SurfaceParams(np.zeros((3, 1), dtype=_DTYPE), params.diffuse, params.specular,
                                             params.shininess, params.roughness, params.f0, count=params.count,
                                             **params.optional())
    c = shade(mode, model, primary, geometry, surface, bary, shadow, distribution, normals, params)
    c_sp = shade(mode, model, specular, geometry, surface, bary, shadow, distribution, normals, spec_params)
    ids = np.take(geometry.material_id, surface.tri)
    k = len(surface.tri)
    for a in range(0, k, textures.SAMPLES_PER_CHUNK):
        sl = slice(a, min(a + textures.SAMPLES_PER_CHUNK, k))
        tint = diffuse_modulation(scene, geometry, surface, bary, sl, ids[sl])
        c[:, sl] = c[:, sl] * tint + c_sp[:, sl]
    return c
