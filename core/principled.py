"""Blender's Principled BSDF inputs as the lecture's material parameters, per sample.

The mapping (the Blender exporter's, see ``addon/export.py``) is::

    ambient   alpha_a  = B
    diffuse   alpha_d  = (1 - M) B
    F0                 = (1 - M) F0_d + M B       F0_d: the dielectric's F0 (IOR, level, tint)
    roughness m        = max(R^2, MIN_BECKMANN_M)
    shininess s        = 2 / m^2 - 2
    specular  alpha_sp = F0 (s + 8) / 8          Phong, Blinn-Phong
    specular_ct        = pi / 4 (0 where F0 = 0) Cook-Torrance (its F holds F0)
    specular_grazing   = 1 (0 where F0 = 0)      Phong, Blinn-Phong: environment light at grazing

for base colour B, metallic M and roughness R (docs/export.md, "Materials").  A material that keeps its
Principled inputs (:class:`Principled`) can have M and R from textures:
shading evaluates this mapping per sample with the looked-up values.
"""

from __future__ import annotations

import numpy as np

from .validate import SceneError, _array, _scalar

MIN_BECKMANN_M = 0.05   # a local model cannot draw a mirror's zero-width highlight of a point light

# Cook-Torrance's alpha_sp that makes the lecture's f = F D G / (pi (n.l)(n.v)) (D without 1/pi), lit by
# C_l = E / pi, the microfacet BRDF F D G / (4 (n.l)(n.v)) of Cycles: alpha_sp f E / pi = f_pbr E.
CT_SPECULAR = np.pi / 4.0


class Principled:
    """The Principled BSDF inputs a material was made from.

    Parameters
    ----------
    base_color : (3,) float >= 0, linear RGB (the socket's value; 1 where a texture drives it,
        since the diffuse texture then modulates it)
    metallic, roughness : float in [0, 1]
    f0_dielectric : (3,) float in [0, 1], ((n - 1) / (n + 1))^2 2 S T
    """

    def __init__(self, base_color, metallic, roughness, f0_dielectric, name="material"):
        f = f"Material {name!r}.principled"
        self.base_color = _array(f"{f}.base_color", base_color, (3,))
        if np.any(self.base_color < 0):
            raise SceneError(f"{f}.base_color: must be >= 0, got {self.base_color.tolist()}")
        self.metallic = _scalar(f"{f}.metallic", metallic, low=0.0, high=1.0)
        self.roughness = _scalar(f"{f}.roughness", roughness, low=0.0, high=1.0)
        self.f0_dielectric = _array(f"{f}.f0_dielectric", f0_dielectric, (3,))
        if np.any(self.f0_dielectric < 0) or np.any(self.f0_dielectric > 1):
            raise SceneError(f"{f}.f0_dielectric: must lie in [0, 1], got {self.f0_dielectric.tolist()}")

    def lecture_parameters(self):
        """The lecture's parameters of the constant inputs: a dict of Material's keywords."""
        cols = principled_columns(self.base_color[:, None], np.array([self.metallic]),
                                  np.array([self.roughness]), self.f0_dielectric, np.float64)
        return {k: (v[:, 0] if v.ndim == 2 else float(v[0])) for k, v in cols.items()}


def principled_columns(base_color, metallic, roughness, f0_dielectric, dtype):
    """The mapping of the module docstring, vectorized.

    Parameters
    ----------
    base_color : (3, n) float
    metallic, roughness : (n,) float (clamped to [0, 1])
    f0_dielectric : (3,) float
    dtype : the dtype of the results

    Returns
    -------
    dict with "ambient", "diffuse", "specular", "specular_ct", "specular_grazing", "f0" (3, n) and
    "shininess", "roughness" (n,)
    """
    b = np.maximum(np.asarray(base_color, dtype=np.float64), 0.0)
    m = np.clip(np.asarray(metallic, dtype=np.float64), 0.0, 1.0)
    r = np.clip(np.asarray(roughness, dtype=np.float64), 0.0, 1.0)
    f0d = np.asarray(f0_dielectric, dtype=np.float64).reshape(3, 1)
    f0 = np.clip((1.0 - m) * f0d + m * b, 0.0, 1.0)
    beckmann = np.maximum(r * r, MIN_BECKMANN_M)
    shininess = 2.0 / beckmann ** 2 - 2.0
    # 0 without a specular layer (F0 = 0: Specular IOR Level 0), where Schlick's F would still rise to 1
    layer = np.broadcast_to(np.any(f0 > 0.0, axis=0), f0.shape).astype(np.float64)
    out = dict(ambient=b, diffuse=(1.0 - m) * b, specular=f0 * (shininess + 8.0) / 8.0, shininess=shininess,
               roughness=beckmann, f0=f0, specular_ct=CT_SPECULAR * layer, specular_grazing=layer)
    return {k: v.astype(dtype) for k, v in out.items()}
