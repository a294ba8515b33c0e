"""The lecture's local lighting models (slides 19 to 46), vectorized over points.

One pixel's colour, following the summary slide 45::

    C_final = b C_orig + (1 - b) C_DC                                   (slide 44)
    C_orig  = C_A alpha_a
              + sum_l S(p, l) spot(p, l) att(p, l) C_l [C_d + C_sp]     (slides 43, 45, 62)
    C_d     = C_l alpha_d max(n.l, 0)                                   (slide 32)
    C_sp    = Phong (slide 35) | Blinn-Phong (slide 37) | Cook-Torrance (slides 38-39)

Conventions used by every function here:

* ``n``, ``l``, ``v`` are *unit* vectors at the shaded point ``p``: the
  surface normal, the direction to the light (the slides' (l - p)/|l - p|)
  and the direction to the viewer (the slides' (v - p)/|v - p|).
* Colours are linear RGB.  :func:`evaluate` returns the terms for unit light
  colour C_l = 1; :func:`shade` multiplies by ``light.radiance``.
* Computation happens in the floating dtype of the normal array (the
  renderer passes float32 for speed, the tests float64); material arrays are
  cast to it.  No Python loop runs over points; :func:`shade` loops over the
  (few) lights only.

Chiaro's choices where the slides leave room (each is repeated where it is
made):

* The specular term is 0 where n.l <= 0: a light below the surface's tangent
  plane lights neither term (the slides only clamp with max(., 0)).
* Cook-Torrance: C_sp = C_l alpha_sp f (n.l), i.e. the BRDF times the
  rendering equation's cosine (slide 6), not the slide's bare C_l alpha_sp f.
* Attenuation has a constant term (OpenGL's form); the slide has none.
* The spot cone boundary is inclusive.
"""

from __future__ import annotations

import math

import numpy as np

from .normals import unit_columns
from .scene import DirectionalLight, Material, PointLight, SpotLight

__all__ = [
    "MODELS",
    "DISTRIBUTIONS",
    "SurfaceParams",
    "evaluate",
    "diffuse_term",
    "phong_specular",
    "blinn_phong_specular",
    "cook_torrance_specular",
    "schlick_fresnel",
    "beckmann_distribution",
    "gaussian_distribution",
    "geometric_attenuation",
    "cook_torrance_brdf",
    "half_vector",
    "attenuation",
    "spot_factor",
    "light_vectors",
    "light_factor",
    "shade",
    "depth_cue_factor",
    "apply_depth_cue",
]

MODELS = ("phong", "blinn_phong", "cook_torrance")
DISTRIBUTIONS = ("beckmann", "gaussian")

# Guard for divisions by n.v, v.h, |l + v| and cos^2 that can reach 0 at grazing angles.
# Small enough not to change any value a test can see, large enough that float32
# (smallest normal ~1e-38) squares it without underflow.
_EPS = 1e-8

# The spot cone boundary is inclusive; this slack in the cosine (about 1e-4 degrees
# at a 45 degree cutoff) lets points exactly on the cone survive rounding.
_SPOT_COS_SLACK = 1e-7


# --------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------

def _float_dtype(a):
    """The floating dtype to compute in: ``a``'s own if floating, else float64."""
    dt = np.asarray(a).dtype
    return dt if np.issubdtype(dt, np.floating) else np.dtype(np.float64)


def _dot(a, b):
    """Dot product of (3, N) column arrays -> (N,)."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cols(a, dtype=None):
    """(N, 3) rows as the (3, N) columns the kernels compute in (a view where possible).

    Every formula below is written once, on (3, N) columns: NumPy streams a
    (N,) row of components far faster than it broadcasts over (N, 3) rows.
    The public functions take and return (N, 3) and transpose at the edges.
    """
    return np.asarray(a, dtype=dtype).T


def _rows(c):
    """(3, N) columns back to contiguous (N, 3) rows."""
    return np.ascontiguousarray(c.T)


def _check_model(model):
    if model not in MODELS:
        raise ValueError(
            f"lighting model: {model!r} is not known; use one of {', '.join(repr(m) for m in MODELS)}"
        )


def _check_distribution(distribution):
    if distribution not in DISTRIBUTIONS:
        raise ValueError(
            f"Cook-Torrance distribution: {distribution!r} is not known; use one of "
            f"{', '.join(repr(d) for d in DISTRIBUTIONS)}"
        )


# --------------------------------------------------------------------------
# per-point material parameters
# --------------------------------------------------------------------------

class SurfaceParams:
    """Material parameters per shaded point.

    Parameters
    ----------
    ambient, diffuse, specular : (N, 3) float
        alpha_a, alpha_d, alpha_sp (slides 29, 32, 35), RGB reflectances.
    shininess : (N,) float
        The Phong / Blinn-Phong exponent s (slides 35, 37).
    roughness : (N,) float
        Cook-Torrance's m (slide 39), > 0.
    f0 : (N, 3) float
        Schlick's F_lambda, reflectance at normal incidence (slide 39).

    All arrays keep the dtype they are given (the classmethods default to
    float64); :func:`evaluate` casts them to the dtype of the normals.
    """

    _FIELDS = ("ambient", "diffuse", "specular", "shininess", "roughness", "f0")

    def __init__(self, ambient, diffuse, specular, shininess, roughness, f0):
        self.ambient = np.asarray(ambient)
        self.diffuse = np.asarray(diffuse)
        self.specular = np.asarray(specular)
        self.shininess = np.asarray(shininess)
        self.roughness = np.asarray(roughness)
        self.f0 = np.asarray(f0)
        n = len(self.shininess) if self.shininess.ndim == 1 else None
        for name in self._FIELDS:
            arr = getattr(self, name)
            want = (n,) if name in ("shininess", "roughness") else (n, 3)
            if n is None or arr.shape != want:
                raise ValueError(
                    f"SurfaceParams.{name}: expected shape {want if n is not None else '(N,)'}, got {arr.shape}; "
                    "every field needs one entry per point (use SurfaceParams.from_material to broadcast)"
                )

    def __len__(self):
        return len(self.shininess)

    @classmethod
    def from_material(cls, material: Material, n: int, dtype=np.float64):
        """One :class:`core.Material` broadcast to ``n`` points.

        The arrays are read-only broadcast views (no copy per point).

        Parameters
        ----------
        material : core.Material
        n : int
            Number of points.
        dtype : floating dtype, optional
            dtype of the arrays (float64 by default).
        """
        n = int(n)
        dt = np.dtype(dtype)

        def rgb(x):
            return np.broadcast_to(np.asarray(x, dtype=dt), (n, 3))

        def one(x):
            return np.broadcast_to(np.asarray(x, dtype=dt), (n,))

        return cls(rgb(material.ambient), rgb(material.diffuse), rgb(material.specular),
                   one(material.shininess), one(material.roughness), rgb(material.f0))

    @classmethod
    def from_materials(cls, materials, material_ids, dtype=np.float64):
        """Gather per-point parameters from a material table.

        Parameters
        ----------
        materials : list of core.Material
            The table (``Scene.materials``).
        material_ids : (N,) int
            Index into ``materials`` per point.
        dtype : floating dtype, optional
            dtype of the arrays (float64 by default).

        Raises
        ------
        ValueError
            If an id is outside ``0 .. len(materials) - 1``.
        """
        ids = np.asarray(material_ids, dtype=np.int64).reshape(-1)
        m = len(materials)
        if ids.size and (m == 0 or ids.min() < 0 or ids.max() >= m):
            bad = int(ids.min()) if m == 0 or ids.min() < 0 else int(ids.max())
            raise ValueError(
                f"SurfaceParams.from_materials material_ids: id {bad} is out of range for {m} materials "
                f"(valid ids 0..{m - 1})"
            )
        # Stack once per table (M is small), then one gather per field
        # (np.take gathers rows several times faster than fancy indexing).
        return cls(**{name: np.take(_material_table(materials, name, dtype), ids, axis=0) for name in cls._FIELDS})

    def take(self, index):
        """The parameters of a subset of the points.

        Parameters
        ----------
        index : (K,) int or (N,) bool
            Anything NumPy accepts as a first-axis index.
        """
        if isinstance(index, slice) or np.asarray(index).dtype == bool:
            return SurfaceParams(**{name: getattr(self, name)[index] for name in self._FIELDS})
        return SurfaceParams(**{name: np.take(getattr(self, name), index, axis=0) for name in self._FIELDS})

    def astype(self, dtype):
        """These parameters in ``dtype`` (no copy where already that dtype)."""
        return SurfaceParams(**{name: getattr(self, name).astype(dtype, copy=False) for name in self._FIELDS})

    def columns(self, dtype):
        """The parameters as :class:`ParamColumns` in ``dtype`` (views where possible)."""
        return ParamColumns(*(_cols(getattr(self, name), dtype) if name not in ("shininess", "roughness")
                              else np.asarray(getattr(self, name), dtype=dtype) for name in self._FIELDS))

    def __repr__(self):
        return f"SurfaceParams({len(self)} points, {self.shininess.dtype})"


class ParamColumns:
    """:class:`SurfaceParams` in the kernels' layout: RGB fields (3, N), scalars (N,).

    A field that is the same for every point may be held once, as (3, 1) or
    (1,): the kernels broadcast it, and :meth:`take` keeps it.
    """

    __slots__ = SurfaceParams._FIELDS + ("count",)

    def __init__(self, ambient, diffuse, specular, shininess, roughness, f0, count=None):
        self.ambient, self.diffuse, self.specular = ambient, diffuse, specular
        self.shininess, self.roughness, self.f0 = shininess, roughness, f0
        self.count = shininess.shape[-1] if count is None else int(count)

    @classmethod
    def from_table(cls, materials, material_ids, dtype):
        """Gather per-point columns from a material table (ids already checked).

        A field that all materials share is not gathered at all.
        """
        out = []
        for name in SurfaceParams._FIELDS:
            table = _material_table(materials, name, dtype)
            if len(table) and np.all(table == table[0]):
                out.append(table[0][:, None] if table.ndim == 2 else table[:1])
            else:
                out.append(np.take(table.T, material_ids, axis=-1) if table.ndim == 2 else np.take(table, material_ids))
        return cls(*out, count=len(material_ids))

    def take(self, index):
        """The columns of a subset of the points (``index``: ints or a slice)."""
        is_slice = isinstance(index, slice)
        count = len(range(*index.indices(self.count))) if is_slice else len(index)

        def pick(a):
            if a.shape[-1] == 1 and self.count != 1:      # one value for every point
                return a
            return a[..., index] if is_slice else np.take(a, index, axis=-1)
        return ParamColumns(*(pick(getattr(self, name)) for name in SurfaceParams._FIELDS), count=count)

    def __len__(self):
        return self.count


def _material_table(materials, name, dtype):
    """One field of every material, stacked: (M, 3) for colours, (M,) for scalars."""
    dt = np.dtype(dtype)
    shape = (len(materials),) if name in ("shininess", "roughness") else (len(materials), 3)
    return np.array([np.asarray(getattr(mat, name), dtype=dt) for mat in materials], dtype=dt).reshape(shape)


def _params(material, n, dtype):
    """``material`` as :class:`ParamColumns` of ``n`` points in ``dtype``."""
    if isinstance(material, ParamColumns):
        if len(material) != n:
            raise ValueError(f"material: ParamColumns has {len(material)} points but the normals have {n}")
        return material
    if isinstance(material, SurfaceParams):
        if len(material) != n:
            raise ValueError(f"material: SurfaceParams has {len(material)} points but the normals have {n}; "
                             "give one entry per point")
        return material.columns(dtype)
    if isinstance(material, Material):
        return SurfaceParams.from_material(material, n, dtype=dtype).columns(dtype)
    raise ValueError(f"material: expected core.Material or SurfaceParams, got {type(material).__name__}")


# --------------------------------------------------------------------------
# the terms
# --------------------------------------------------------------------------

def diffuse_term(n_l, alpha_d):
    """Lambert's diffuse term for C_l = 1 (slide 32).

    C_d = alpha_d max(n.l, 0),   n.l = n^T (l - p) / |l - p| = cos(phi).

    The slide notes the cosine goes negative for a light behind the surface,
    hence the clamp.

    Parameters
    ----------
    n_l : (N,) float
        Cosine between normal and direction to the light.
    alpha_d : (N, 3) float

    Returns
    -------
    (N, 3) float
    """
    return _rows(_diffuse(np.asarray(n_l), _cols(alpha_d)))


def _diffuse(n_l, alpha_d):
    return alpha_d * np.maximum(n_l, 0)


def phong_specular(n, l, v, alpha_sp, shininess):
    """Phong's specular term for C_l = 1 (slide 35).

    r = 2 n (n.l) - l,   C_sp = alpha_sp max(r.v, 0)^s.

    The slide divides r.v by |r| |v - p|; with unit n and l, |r| = 1 and v is
    already unit, so both are 1.  The clamp is the slide's max(specular, 0).
    Chiaro also sets C_sp = 0 where n.l <= 0 (light below the surface), where
    the mirror vector would point into the surface.  With s = 0 the term is
    the constant alpha_sp (0^0 = 1) wherever n.l > 0.

    Parameters
    ----------
    n, l, v : (N, 3) float
        Unit normal, direction to light, direction to viewer.
    alpha_sp : (N, 3) float
    shininess : (N,) float
        Exponent s.

    Returns
    -------
    (N, 3) float
    """
    return _rows(_phong(_cols(n), _cols(l), _cols(v), _cols(alpha_sp), np.asarray(shininess)))


def _phong(n, l, v, alpha_sp, shininess, n_l=None):
    n_l = _dot(n, l) if n_l is None else n_l
    r = 2 * n_l * n - l
    lobe = np.maximum(_dot(r, v), 0) ** shininess
    return alpha_sp * np.where(n_l > 0, lobe, 0)


def half_vector(l, v):
    """Blinn's half vector h = (w_l + w_v) / |w_l + w_v| (slide 37).

    ``l`` and ``v`` are already the unit w_l and w_v.  Rows with l = -v (no
    half vector) give h = 0.

    Parameters
    ----------
    l, v : (N, 3) float

    Returns
    -------
    (N, 3) float
    """
    return _rows(unit_columns(_cols(l) + _cols(v), _EPS)[0])


def blinn_phong_specular(n, l, v, alpha_sp, shininess):
    """Blinn-Phong's specular term for C_l = 1 (slide 37).

    w_l = (l - p) / |l - p|,  w_v = (v - p) / |v - p|,
    h = (w_l + w_v) / |w_l + w_v|,   C_sp = alpha_sp max(n.h, 0)^s.

    The slide prints w_v with the denominator |l - p|; that is a typo: w_v is
    the unit direction to the viewer, (v - p) normalized by |v - p|, which is
    what Blinn (1977) uses and what the argument ``v`` holds.  C_sp = 0 where
    n.l <= 0 (light below the surface; Chiaro's choice, as for Phong).

    Parameters
    ----------
    n, l, v : (N, 3) float
        Unit normal, direction to light, direction to viewer.
    alpha_sp : (N, 3) float
    shininess : (N,) float
        Exponent s.

    Returns
    -------
    (N, 3) float
    """
    return _rows(_blinn_phong(_cols(n), _cols(l), _cols(v), _cols(alpha_sp), np.asarray(shininess)))


def _blinn_phong(n, l, v, alpha_sp, shininess, n_l=None):
    n_l = _dot(n, l) if n_l is None else n_l
    h = unit_columns(l + v, _EPS)[0]
    lobe = np.maximum(_dot(n, h), 0) ** shininess
    return alpha_sp * np.where(n_l > 0, lobe, 0)


def schlick_fresnel(f0, cos):
    """Schlick's approximation of the Fresnel term (slide 39).

    F = F_lambda + (1 - F_lambda) (1 - cos(theta))^5.

    Chiaro takes cos(theta) = v.h (= l.h), the angle between the viewer and
    the microfacet normal h, as Cook and Torrance (1982) do; the slide leaves
    theta unnamed here.  ``cos`` is clipped to [0, 1].

    Parameters
    ----------
    f0 : (3,) or (N, 3) float
        F_lambda, reflectance at normal incidence.
    cos : (N,) float

    Returns
    -------
    (N, 3) float
    """
    cos = np.asarray(cos)
    f0 = np.broadcast_to(np.asarray(f0), cos.shape + (3,))
    return np.ascontiguousarray(np.moveaxis(_schlick(np.moveaxis(f0, -1, 0), cos), 0, -1))


def _schlick(f0, cos):
    """f0 (3, ...) columns (or (3, 1)), cos (...)."""
    w = (1 - np.clip(cos, 0, 1)) ** 5
    return f0 + (1 - f0) * w


def beckmann_distribution(cos_a, m):
    """Beckmann's facet slope distribution, the Cook-Torrance D (slide 39).

    D = exp(-(tan(a) / m)^2) / (m^2 cos^4(a)),

    a = angle between n and h, m = roughness.  This is the slide's form, the
    one of Cook and Torrance (1982), which keeps the 1/pi in the BRDF's F/pi
    (so D itself carries no 1/pi).  tan^2(a) is computed as
    (1 - cos^2) / cos^2.  D = 0 where cos(a) <= 0 (h below the surface).

    Parameters
    ----------
    cos_a : (N,) float
        n.h.
    m : (N,) or scalar float
        Roughness, > 0.

    Returns
    -------
    (N,) float
    """
    cos_a = np.asarray(cos_a)
    c2 = np.maximum(cos_a * cos_a, _EPS)
    tan2 = (1 - c2) / c2
    m2 = np.asarray(m, dtype=cos_a.dtype) ** 2
    d = np.exp(-tan2 / m2) / (m2 * c2 * c2)
    return np.where(cos_a > 0, d, 0)


def gaussian_distribution(cos_a, m):
    """Gaussian facet slope distribution (Torrance-Sparrow option, slide 39).

    D = c exp(-(a / m)^2) with c = 1 / m^2, i.e. D = exp(-(a/m)^2) / m^2,

    a = angle between n and h in radians, m = roughness.  Torrance and Sparrow
    leave the constant c free; Chiaro picks c = 1/m^2 so that for small a
    (tan a ~ a, cos a ~ 1) it matches :func:`beckmann_distribution`, and the
    two options are comparable at the same m.  D = 0 where cos(a) <= 0.

    Parameters
    ----------
    cos_a : (N,) float
        n.h.
    m : (N,) or scalar float
        Roughness, > 0.

    Returns
    -------
    (N,) float
    """
    cos_a = np.asarray(cos_a)
    a = np.arccos(np.clip(cos_a, -1, 1))
    m = np.asarray(m, dtype=cos_a.dtype)
    d = np.exp(-((a / m) ** 2)) / (m * m)
    return np.where(cos_a > 0, d, 0)


def geometric_attenuation(n_h, n_v, n_l, v_h):
    """Cook-Torrance's geometric attenuation (masking / shadowing), slide 39.

    G = min(1, 2 (n.h)(n.v) / (v.h), 2 (n.h)(n.l) / (v.h)).

    v.h is guarded below by a small epsilon (it is >= 0 for a proper half
    vector and only 0 when l = -v).

    Parameters
    ----------
    n_h, n_v, n_l, v_h : (N,) float

    Returns
    -------
    (N,) float
    """
    v_h = np.maximum(v_h, _EPS)
    return np.minimum(1, np.minimum(2 * n_h * n_v / v_h, 2 * n_h * n_l / v_h))


def cook_torrance_brdf(n, l, v, roughness, f0, distribution="beckmann"):
    """The Cook-Torrance BRDF (slides 38-39).

    f = (F / pi) D G / ((n.l)(n.v)),

    with F = :func:`schlick_fresnel` (f0, v.h), D =
    :func:`beckmann_distribution` or :func:`gaussian_distribution` of n.h, and
    G = :func:`geometric_attenuation`.  f = 0 where n.l <= 0 or n.v <= 0
    (light or viewer below the surface); n.v is guarded by a small epsilon.
    f is symmetric in l and v (Helmholtz reciprocity).

    Parameters
    ----------
    n, l, v : (N, 3) float
        Unit normal, direction to light, direction to viewer.
    roughness : (N,) float
        m.
    f0 : (N, 3) float
    distribution : "beckmann" or "gaussian"

    Returns
    -------
    (N, 3) float
    """
    _check_distribution(distribution)
    n = np.asarray(n)
    f0 = np.broadcast_to(np.asarray(f0), n.shape)
    return _rows(_cook_torrance_brdf(_cols(n), _cols(l), _cols(v), np.asarray(roughness), _cols(f0), distribution))


def _cook_torrance_brdf(n, l, v, roughness, f0, distribution, n_l=None):
    h = unit_columns(l + v, _EPS)[0]
    n_l = _dot(n, l) if n_l is None else n_l
    n_v = _dot(n, v)
    n_h = _dot(n, h)
    v_h = _dot(v, h)
    fresnel = _schlick(f0, v_h)
    dist = (beckmann_distribution if distribution == "beckmann" else gaussian_distribution)(n_h, roughness)
    geom = geometric_attenuation(n_h, n_v, n_l, v_h)
    ok = (n_l > 0) & (n_v > 0)
    scalar = dist * geom / (np.pi * np.maximum(n_l, _EPS) * np.maximum(n_v, _EPS))
    return fresnel * np.where(ok, scalar, 0)


def cook_torrance_specular(n, l, v, alpha_sp, roughness, f0, distribution="beckmann"):
    """Cook-Torrance's specular term for C_l = 1 (slide 38), with a cosine.

    C_sp = alpha_sp f (n.l),   f = :func:`cook_torrance_brdf`.

    CHIARO'S CHOICE: the slide writes C_sp = C_l alpha_sp f, a BRDF used as
    if it were a reflected colour, with no cosine.  Chiaro multiplies by the
    rendering equation's cos(theta) = n.l (slide 6): reflected radiance is
    BRDF x incoming radiance x cosine.  This makes C_sp the same kind of
    quantity as the diffuse term alpha_d (n.l) (Lambert's BRDF alpha_d/pi
    times the cosine, with the pi folded into alpha_d), so the two can be
    summed consistently; it cancels the 1/(n.l) of the BRDF, so the value
    stays bounded and free of the epsilon guard as the light grazes the
    surface; and the highlight fades continuously to 0 at the terminator
    n.l = 0 instead of stopping abruptly there (without the cosine, G only
    cancels the 1/(n.l) in the limit and leaves a non-zero value at n.l -> 0).

    Parameters
    ----------
    n, l, v : (N, 3) float
    alpha_sp : (N, 3) float
    roughness : (N,) float
    f0 : (N, 3) float
    distribution : "beckmann" or "gaussian"

    Returns
    -------
    (N, 3) float
    """
    _check_distribution(distribution)
    n = np.asarray(n)
    f0 = np.broadcast_to(np.asarray(f0), n.shape)
    return _rows(_cook_torrance(_cols(n), _cols(l), _cols(v), _cols(alpha_sp), np.asarray(roughness), _cols(f0),
                                distribution))


def _cook_torrance(n, l, v, alpha_sp, roughness, f0, distribution, n_l=None):
    n_l = _dot(n, l) if n_l is None else n_l
    return alpha_sp * _cook_torrance_brdf(n, l, v, roughness, f0, distribution, n_l) * np.maximum(n_l, 0)


def evaluate(model, n, l, v, material, distribution="beckmann"):
    """The diffuse term C_d and the specular term C_sp for unit light colour.

    C_d  = alpha_d max(n.l, 0)                            (slide 32)
    C_sp = Phong (slide 35), Blinn-Phong (slide 37) or
           Cook-Torrance alpha_sp f (n.l) (slides 38-39)

    See :func:`phong_specular`, :func:`blinn_phong_specular` and
    :func:`cook_torrance_specular` for each formula.  For every model
    C_sp = 0 where n.l <= 0: a light below the surface does not light it
    (Chiaro's choice; the slides only clamp each cosine at 0).

    Parameters
    ----------
    model : "phong", "blinn_phong" or "cook_torrance"
    n, l, v : (N, 3) float
        Unit normal, unit direction to the light, unit direction to the
        viewer.  The dtype of ``n`` is the dtype of the computation.
    material : core.Material or SurfaceParams
        One material for all points, or per-point parameters (N entries).
    distribution : "beckmann" or "gaussian"
        Cook-Torrance's facet distribution D (ignored by the other models).

    Returns
    -------
    diffuse, specular : (N, 3) float, the dtype of ``n``

    Raises
    ------
    ValueError
        For an unknown model or distribution (the message lists the allowed
        names) or a SurfaceParams of the wrong length.
    """
    _check_model(model)
    _check_distribution(distribution)
    dt = _float_dtype(n)
    n = np.asarray(n, dtype=dt)
    p = _params(material, len(n), dt)
    diffuse, specular = _evaluate(model, _cols(n), _cols(l, dt), _cols(v, dt), p, distribution)
    return _rows(diffuse.astype(dt, copy=False)), _rows(specular.astype(dt, copy=False))


def _evaluate(model, n, l, v, p, distribution, n_l=None):
    """:func:`evaluate` on (3, N) columns with :class:`ParamColumns` ``p``."""
    n_l = _dot(n, l) if n_l is None else n_l
    diffuse = _diffuse(n_l, p.diffuse)
    if model == "phong":
        specular = _phong(n, l, v, p.specular, p.shininess, n_l)
    elif model == "blinn_phong":
        specular = _blinn_phong(n, l, v, p.specular, p.shininess, n_l)
    else:
        specular = _cook_torrance(n, l, v, p.specular, p.roughness, p.f0, distribution, n_l)
    return diffuse, specular


# --------------------------------------------------------------------------
# light sources
# --------------------------------------------------------------------------

def attenuation(distance, coefficients):
    """Distance attenuation of point and spot lights (slide 40).

    att(d) = 1 / (att_const + att_lin d + att_quad d^2),   d = |p - l|.

    The slide has no constant term; Chiaro adds it (OpenGL's form) so that
    (1, 0, 0) means "no attenuation" and a light does not blow up near d = 0.
    A zero coefficient drops its term entirely, so d = inf gives 1/c rather
    than NaN from 0 * inf.  d = 0 with c = 0 gives inf.

    Parameters
    ----------
    distance : (N,) float
    coefficients : (3,) float
        (constant, linear, quadratic), >= 0, not all zero.

    Returns
    -------
    (N,) float, the dtype of ``distance`` (float64 if it is not floating)
    """
    dt = _float_dtype(distance)
    d = np.asarray(distance, dtype=dt)
    const, lin, quad = (float(c) for c in coefficients)
    denom = np.full(d.shape, const, dtype=dt)
    if lin:
        denom = denom + lin * d
    if quad:
        denom = denom + quad * d * d
    with np.errstate(divide="ignore"):
        return (1 / denom).astype(dt, copy=False)


def spot_factor(light: SpotLight, to_point):
    """The spotlight factor (slide 41).

    spot(p) = max(d^T (p - l) / |p - l|, 0)^f  inside the cone, 0 outside,

    d = ``light.direction``, f = ``light.exponent``; the cone has half-angle
    ``light.cutoff_deg`` around d.  The boundary is inclusive (with a 1e-7
    slack in the cosine against rounding).  f = 0 gives 1 everywhere inside
    the cone: a plain cone of light.

    Parameters
    ----------
    light : core.SpotLight
    to_point : (N, 3) float
        Unit vectors from the light to the points, (p - l) / |p - l|.

    Returns
    -------
    (N,) float, the dtype of ``to_point``
    """
    dt = _float_dtype(to_point)
    return _spot(light, _cols(to_point, dt))


def _spot(light, to_point):
    """:func:`spot_factor` of (3, N) unit columns from the light to the points."""
    dt = to_point.dtype
    cos = _dot(np.asarray(light.direction, dtype=dt), to_point)
    inside = cos >= math.cos(math.radians(light.cutoff_deg)) - _SPOT_COS_SLACK
    falloff = np.maximum(cos, 0) ** dt.type(light.exponent)
    return np.where(inside, falloff, 0).astype(dt, copy=False)


def light_vectors(light, points):
    """Unit direction from each point to the light, and the distance.

    Point and spot lights: l = (light.position - p) / |light.position - p|,
    distance = |light.position - p| (l = 0 for a point exactly at the light).
    Directional lights: l = -light.direction (direction is where the light
    travels), distance = inf.

    Parameters
    ----------
    light : core.PointLight, core.SpotLight or core.DirectionalLight
    points : (N, 3) float
        World-space positions p.

    Returns
    -------
    l : (N, 3) float
    distance : (N,) float
        Both in the dtype of ``points``.
    """
    dt = _float_dtype(points)
    l, distance = _light_vectors(light, _cols(points, dt))
    return _rows(l), distance


def _light_vectors(light, points):
    """:func:`light_vectors` of (3, N) columns: l (3, N), distance (N,)."""
    dt = points.dtype
    if isinstance(light, DirectionalLight):
        l = np.repeat(-np.asarray(light.direction, dtype=dt)[:, None], points.shape[1], axis=1)
        return l, np.full(points.shape[1], np.inf, dtype=dt)
    if isinstance(light, (PointLight, SpotLight)):
        to_light = np.asarray(light.position, dtype=dt)[:, None] - points
        distance = np.sqrt(_dot(to_light, to_light))
        return to_light / np.maximum(distance, _EPS), distance
    raise ValueError(f"light: expected PointLight, SpotLight or DirectionalLight, got {type(light).__name__}")


def light_factor(light, points, l=None, distance=None):
    """spot(p, l) att(p, l): the per-point scale of a light (slides 40, 41, 43).

    Directional lights: 1.  Point lights: att.  Spot lights: spot * att.
    A point at distance 0 from a point or spot light gets 0 (its direction
    to the light is undefined, and att may be infinite there).

    Parameters
    ----------
    light : core.PointLight, core.SpotLight or core.DirectionalLight
    points : (N, 3) float
    l, distance : (N, 3), (N,) float, optional
        The result of :func:`light_vectors`, if already computed.

    Returns
    -------
    (N,) float, the dtype of ``points``
    """
    dt = _float_dtype(points)
    if isinstance(light, DirectionalLight):
        return np.ones(len(points), dtype=dt)
    if l is None or distance is None:
        l, distance = light_vectors(light, points)
    return _light_factor(light, _cols(l, dt), np.asarray(distance, dtype=dt))


def _light_factor(light, l, distance):
    """:func:`light_factor` from (3, N) columns ``l`` and the distances (N,)."""
    dt = distance.dtype
    if isinstance(light, DirectionalLight):
        return np.ones(len(distance), dtype=dt)
    factor = attenuation(distance, light.attenuation)
    if isinstance(light, SpotLight):
        factor = factor * _spot(light, -l)
    return np.where(distance > 0, factor, 0).astype(dt, copy=False)


def shade(model, lights, ambient, points, normals, view_dirs, params, shadow=None, distribution="beckmann"):
    """C_orig, the lit colour of each point before depth cueing (slide 45).

    C_orig = C_A alpha_a + sum_l S(p, l) spot(p, l) att(p, l) C_l [C_d + C_sp]

    C_A = ``ambient`` (slide 29), C_l = ``light.radiance``, C_d and C_sp from
    :func:`evaluate` (unit light colour), spot * att from
    :func:`light_factor`, S(p, l) the shadow term (slide 62: 0 where the
    light is blocked, 1 where it is visible; fractions in between for soft
    shadow filters).

    Parameters
    ----------
    model : "phong", "blinn_phong" or "cook_torrance"
    lights : list of core lights (may be empty)
    ambient : (3,) float
        C_A.
    points : (N, 3) float
        World-space positions p.
    normals : (N, 3) float
        Unit shading normals; their dtype is the dtype of the computation.
    view_dirs : (N, 3) float
        Unit directions from the points to the viewer.
    params : SurfaceParams
        N entries.
    shadow : None or (L, N) float in [0, 1]
        S(p, l) per light (row i belongs to ``lights[i]``); None = all lit.
    distribution : "beckmann" or "gaussian"

    Returns
    -------
    (N, 3) float, the dtype of ``normals``

    Raises
    ------
    ValueError
        Unknown model or distribution, or ``shadow`` of the wrong shape.
    """
    _check_model(model)
    _check_distribution(distribution)
    dt = _float_dtype(normals)
    normals = np.asarray(normals, dtype=dt)
    n = len(normals)
    p = _params(params, n, dt)
    if shadow is not None:
        shadow = np.asarray(shadow)
        if shadow.shape != (len(lights), n):
            raise ValueError(
                f"shadow: expected shape ({len(lights)}, {n}) (lights, points), got {shadow.shape}; "
                "give one visibility row per light or None"
            )
    color = shade_columns(model, lights, ambient, _cols(points, dt), _cols(normals), _cols(view_dirs, dt), p,
                          shadow, distribution)
    return _rows(color)


def shade_columns(model, lights, ambient, points, normals, view_dirs, p, shadow, distribution):
    """:func:`shade` in the kernels' layout, for the renderer's per-sample loop.

    points, normals, view_dirs : (3, N) columns (the dtype of ``normals`` is
    the computation's); p : :class:`ParamColumns`; shadow : (L, N) or None.
    Returns C_orig as (3, N).  No argument checks: :func:`shade` is the
    checked entry point.
    """
    dt = normals.dtype
    n = normals.shape[1]
    color = np.broadcast_to(np.asarray(ambient, dtype=dt)[:, None] * p.ambient, (3, n)).astype(dt)
    for i, light in enumerate(lights):
        l, distance = _light_vectors(light, points)
        factor = _light_factor(light, l, distance)
        if shadow is not None:
            factor = factor * shadow[i].astype(dt, copy=False)
        n_l = _dot(normals, l)
        # Only points that receive light need the model: outside a spot cone, in
        # shadow or facing away (n.l <= 0: both terms are 0) they get nothing.
        active = np.flatnonzero((factor > 0) & (n_l > 0))
        if len(active) == 0:
            continue
        radiance = np.asarray(light.radiance, dtype=dt)[:, None]
        if len(active) > 0.7 * n:
            # Most points are lit: gathering the subset would cost more than it saves
            # (evaluate gives 0 where n.l <= 0, and factor is 0 where no light arrives).
            diffuse, specular = _evaluate(model, normals, l, view_dirs, p, distribution, n_l)
            color += radiance * (factor * (diffuse + specular))
        else:
            nn, ll, vv = (np.take(a, active, axis=1) for a in (normals, l, view_dirs))
            diffuse, specular = _evaluate(model, nn, ll, vv, p.take(active), distribution, np.take(n_l, active))
            color[:, active] += radiance * (np.take(factor, active) * (diffuse + specular))
    return color


# --------------------------------------------------------------------------
# depth cueing
# --------------------------------------------------------------------------

def depth_cue_factor(depth_cue, distance):
    """The depth cue weight b of slide 44.

    b = B_max for d <= near, B_min for d >= far, linear in d between
    (OpenGL's linear fog; the choice is documented in core.scene.DepthCue).
    d = inf (background) gives B_min.

    Parameters
    ----------
    depth_cue : core.DepthCue
    distance : (N,) float
        Distance from the camera.

    Returns
    -------
    (N,) float, the dtype of ``distance``
    """
    dt = _float_dtype(distance)
    d = np.asarray(distance, dtype=dt)
    t = np.clip((d - depth_cue.near) / (depth_cue.far - depth_cue.near), 0, 1)
    return (depth_cue.b_max + t * (depth_cue.b_min - depth_cue.b_max)).astype(dt, copy=False)


def apply_depth_cue(color, depth_cue, distance):
    """C_final = b C_orig + (1 - b) C_DC (slide 44).

    Parameters
    ----------
    color : (N, 3) float
        C_orig.
    depth_cue : core.DepthCue or None
        None returns ``color`` unchanged.
    distance : (N,) float
        Distance from the camera.

    Returns
    -------
    (N, 3) float, the dtype of ``color``
    """
    if depth_cue is None:
        return color
    dt = _float_dtype(color)
    color = np.asarray(color, dtype=dt)
    b = depth_cue_factor(depth_cue, np.asarray(distance, dtype=dt))[:, None]
    return (b * color + (1 - b) * np.asarray(depth_cue.color, dtype=dt)).astype(dt, copy=False)
