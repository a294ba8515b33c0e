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
* Colours are linear RGB.  :func:`terms` returns the terms for unit light
  colour C_l = 1; :func:`c_orig` multiplies by ``light.radiance``.
* Computation happens in the floating dtype of the normal array (the
  renderer passes float32 for speed, the tests float64).  No Python loop
  runs over points; :func:`c_orig` loops over the (few) lights only.

Layout
------
Every formula is written once, on one per-point layout, :data:`CoordinateRows`:
a per-point vector or colour is a (3, N) array whose rows are the x, y, z
(or R, G, B) of all N points, and a per-point scalar is an (N,) array.  It is
the layout :class:`core.visibility.Surface` holds and the one NumPy streams
fastest (a (N,) row of one coordinate, instead of broadcasting over (N, 3)
rows).  A value shared by every point may be held once, as (3, 1) or (1,):
the formulas broadcast it.  Material parameters in this layout are a
:class:`SurfaceParams`.

The public boundary takes (N, 3) rows, one row per point, and converts once:
:func:`evaluate` (the terms, for plotting lobes), :func:`shade` (C_orig) and
:func:`spot_factor` (the cone test the shadow pass shares).  Every other
function here takes and returns the internal layout.

Chiaro's choices where the slides leave room (each is repeated where it is
made):

* The specular term is 0 where n.l <= 0: a light below the surface's tangent
  plane lights neither term (the slides only clamp with max(., 0)).
* Cook-Torrance: C_sp = C_l alpha_sp f (n.l), i.e. the BRDF times the
  rendering equation's cosine (slide 6), not the slide's bare C_l alpha_sp f.
* Attenuation has a constant term (OpenGL's form); the slide has none.
* The spot cone boundary is inclusive.
* A spot fades by the lecture's exponent or by Blender's blend (``SpotLight.falloff``).
* Lights with a size (beyond the lecture, which has point lights only):
  an :class:`core.AreaLight`'s diffuse term is the exact irradiance of a
  uniform polygon (Lambert's formula, :func:`area_irradiance`; a disk or
  ellipse as a polygon of :data:`AREA_DISK_EDGES` edges of the same area),
  its specular term the model's at a representative point (Karis 2013,
  :func:`area_representative_point`).  A point or spot light's ``radius``
  and a sun's ``angle_deg`` change the shadows only: a uniform sphere
  lights every point outside it exactly as a point at its centre does,
  where the whole sphere is above the tangent plane (the irradiance of a
  sphere light is that of a point outside it; near the terminator, where
  the sphere is partly below the horizon, the point's is a first-order
  approximation), and a sun's cone of a few degrees changes n.l by at
  most 1 - cos(angle / 2) (0.01 % at Blender's 0.526 deg).
"""

from __future__ import annotations

import math

import numpy as np

from .normals import unit_columns
from .scene import AreaLight, DirectionalLight, Material, PointLight, SpotLight

__all__ = [
    "MODELS",
    "DISTRIBUTIONS",
    "CoordinateRows",
    "SurfaceParams",
    "check_model",
    "check_distribution",
    # the public boundary: (N, 3) rows
    "evaluate",
    "shade",
    "spot_factor",
    # the formulas, on the internal layout
    "terms",
    "c_orig",
    "diffuse_term",
    "phong_specular",
    "half_vector",
    "blinn_phong_specular",
    "cook_torrance_specular",
    "cook_torrance_brdf",
    "schlick_fresnel",
    "beckmann_distribution",
    "gaussian_distribution",
    "geometric_attenuation",
    "light_vectors",
    "light_factor",
    "AREA_DISK_EDGES",
    "area_polygon",
    "area_irradiance",
    "area_representative_point",
    "area_terms",
    "spot",
    "attenuation",
    "depth_cue_factor",
    "apply_depth_cue",
]

MODELS = ("phong", "blinn_phong", "cook_torrance")
DISTRIBUTIONS = ("beckmann", "gaussian")

#: The internal per-point layout (module docstring, "Layout"): a (3, N) float
#: array of coordinate rows, ``a[0], a[1], a[2]`` the x, y, z (or R, G, B) of all
#: N points; (3, 1) for a value every point shares.
CoordinateRows = np.ndarray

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
    """Dot product of (3, N) coordinate rows -> (N,)."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _internal(rows, dtype=None):
    """Public (N, 3) rows as the internal (3, N) layout (a view where possible)."""
    return np.asarray(rows, dtype=dtype).T


def _public(columns):
    """The internal (3, N) layout as contiguous public (N, 3) rows."""
    return np.ascontiguousarray(columns.T)


def check_model(model):
    """Raise a ValueError naming the allowed lighting models unless ``model`` is one."""
    if model not in MODELS:
        raise ValueError(
            f"lighting model: {model!r} is not known; use one of {', '.join(repr(m) for m in MODELS)}"
        )


def check_distribution(distribution):
    """Raise a ValueError naming the allowed values unless ``distribution`` is one of
    :data:`DISTRIBUTIONS` (Cook-Torrance's facet distribution D)."""
    if distribution not in DISTRIBUTIONS:
        raise ValueError(
            f"Cook-Torrance distribution: {distribution!r} is not known; use one of "
            f"{', '.join(repr(d) for d in DISTRIBUTIONS)}"
        )


# --------------------------------------------------------------------------
# per-point material parameters
# --------------------------------------------------------------------------

_RGB_FIELDS = ("ambient", "diffuse", "specular", "f0")
_SCALAR_FIELDS = ("shininess", "roughness")


class SurfaceParams:
    """Material parameters per shaded point, in the internal layout.

    Parameters
    ----------
    ambient, diffuse, specular : (3, N) or (3, 1) float
        alpha_a, alpha_d, alpha_sp (slides 29, 32, 35), RGB reflectances.
    shininess : (N,) or (1,) float
        The Phong / Blinn-Phong exponent s (slides 35, 37).
    roughness : (N,) or (1,) float
        Cook-Torrance's m (slide 39), > 0.
    f0 : (3, N) or (3, 1) float
        Schlick's F_lambda, reflectance at normal incidence (slide 39).
    count : int, optional
        N; needed only when every field is shared ((3, 1) or (1,)).
    specular_ct : (3, N) or (3, 1) float, optional
        Cook-Torrance's own alpha_sp (``Material.specular_ct``); None:
        ``specular`` for all three models.  :meth:`specular_for` picks.
    specular_grazing : (3, N) or (3, 1) float, optional
        ``Material.specular_grazing`` (Phong's and Blinn-Phong's environment
        light, :mod:`core.envmap`); NaN where a material has none, None
        where no material has one.

    A field that is the same for every point is held once, as (3, 1) or (1,):
    the formulas broadcast it, and :meth:`take` keeps it.  The arrays keep the
    dtype they are given (the constructors default to float64); :func:`evaluate`
    and :func:`shade` cast them to the dtype of the normals.  Build one with
    :meth:`from_material` (one material), :meth:`from_materials` (a material
    table and ids) or :meth:`from_rows` (public (N, 3) rows).
    """

    FIELDS = ("ambient", "diffuse", "specular", "shininess", "roughness", "f0")
    #: RGB fields a material may leave unset (None here when no point has one).
    OPTIONAL_FIELDS = ("specular_ct", "specular_grazing")
    __slots__ = FIELDS + OPTIONAL_FIELDS + ("count",)

    def __init__(self, ambient, diffuse, specular, shininess, roughness, f0, count=None, specular_ct=None,
                 specular_grazing=None):
        self.ambient, self.diffuse, self.specular = ambient, diffuse, specular
        self.shininess, self.roughness, self.f0 = shininess, roughness, f0
        self.specular_ct, self.specular_grazing = specular_ct, specular_grazing
        given = self.FIELDS + tuple(name for name in self.OPTIONAL_FIELDS if getattr(self, name) is not None)
        if count is None:
            sizes = {np.shape(getattr(self, name))[-1] for name in given if np.ndim(getattr(self, name))}
            count = max(sizes - {1}, default=1)
        self.count = int(count)
        for name in given:
            a = getattr(self, name)
            rgb = name not in _SCALAR_FIELDS
            if not isinstance(a, np.ndarray) or a.ndim != (2 if rgb else 1) or (rgb and a.shape[0] != 3) or \
                    a.shape[-1] not in (1, self.count):
                want = f"(3, {self.count}) or (3, 1)" if rgb else f"({self.count},) or (1,)"
                got = getattr(a, "shape", type(a).__name__)
                raise ValueError(
                    f"SurfaceParams.{name}: expected an array of shape {want}, got {got}; give one entry per "
                    "point in the (3, N) layout, or build it with SurfaceParams.from_rows / from_material"
                )

    def __len__(self):
        return self.count

    def specular_for(self, model):
        """alpha_sp of the lighting ``model``: ``specular_ct`` for Cook-Torrance where it is set, else ``specular``."""
        if model == "cook_torrance" and self.specular_ct is not None:
            return self.specular_ct
        return self.specular

    def optional(self, convert=None):
        """The optional fields as keywords of this class, each through ``convert`` (None stays None)."""
        return {name: None if getattr(self, name) is None else
                (getattr(self, name) if convert is None else convert(getattr(self, name)))
                for name in self.OPTIONAL_FIELDS}

    @classmethod
    def from_material(cls, material: Material, n: int, dtype=np.float64):
        """One :class:`core.Material` for ``n`` points (each field held once, (3, 1) or (1,)).

        Parameters
        ----------
        material : core.Material
        n : int
            Number of points.
        dtype : floating dtype, optional
            dtype of the arrays (float64 by default).
        """
        dt = np.dtype(dtype)
        optional = {name: None if getattr(material, name) is None else
                    np.asarray(getattr(material, name), dtype=dt).reshape(3, 1) for name in cls.OPTIONAL_FIELDS}
        return cls(*(np.asarray(getattr(material, name), dtype=dt).reshape((3, 1) if name in _RGB_FIELDS else (1,))
                     for name in cls.FIELDS), count=int(n), **optional)

    @classmethod
    def from_materials(cls, materials, material_ids, dtype=np.float64, *, validate=True):
        """Gather per-point parameters from a material table.

        A field that all materials share is not gathered at all (held once).

        Parameters
        ----------
        materials : list of core.Material
            The table (``Scene.materials``).
        material_ids : (N,) int
            Index into ``materials`` per point.
        dtype : floating dtype, optional
            dtype of the arrays (float64 by default).
        validate : bool, optional
            Check the ids (default).  The renderer passes False: core.Scene
            has checked every mesh's material ids, and the check would cost
            two passes over every sample.

        Raises
        ------
        ValueError
            If an id is outside ``0 .. len(materials) - 1``.
        """
        ids = np.asarray(material_ids).reshape(-1)
        if not np.issubdtype(ids.dtype, np.integer):
            ids = ids.astype(np.int64)
        m = len(materials)
        if validate and ids.size and (m == 0 or ids.min() < 0 or ids.max() >= m):
            bad = int(ids.min()) if m == 0 or ids.min() < 0 else int(ids.max())
            raise ValueError(
                f"SurfaceParams.from_materials material_ids: id {bad} is out of range for {m} materials "
                f"(valid ids 0..{m - 1})"
            )
        def gathered(table):
            if len(table) and np.all(table == table[0]):
                return table[0][:, None] if table.ndim == 2 else table[:1]
            # One gather per field (np.take gathers several times faster than fancy indexing).
            return np.take(table.T, ids, axis=-1) if table.ndim == 2 else np.take(table, ids)

        out = [gathered(_material_table(materials, name, dtype)) for name in cls.FIELDS]
        optional = {}
        for name in cls.OPTIONAL_FIELDS:      # not gathered at all where no material sets them
            if any(getattr(mat, name) is not None for mat in materials):
                optional[name] = gathered(_optional_table(materials, name, dtype))
        return cls(*out, count=len(ids), **optional)

    @classmethod
    def from_rows(cls, ambient, diffuse, specular, shininess, roughness, f0):
        """Per-point parameters given as public rows: RGB fields (N, 3), scalars (N,).

        The fields are held as views in the internal layout (no copy).
        """
        return cls(*(np.asarray(x).T if name in _RGB_FIELDS else np.asarray(x)
                     for name, x in zip(cls.FIELDS, (ambient, diffuse, specular, shininess, roughness, f0))))

    def take(self, index):
        """The parameters of a subset of the points.

        Parameters
        ----------
        index : slice, (K,) int or (N,) bool
        """
        if not isinstance(index, slice):
            index = np.asarray(index)
            if index.dtype == bool:
                index = np.flatnonzero(index)
        is_slice = isinstance(index, slice)
        count = len(range(*index.indices(self.count))) if is_slice else len(index)

        def pick(a):
            if a.shape[-1] == 1 and self.count != 1:      # one value for every point
                return a
            return a[..., index] if is_slice else np.take(a, index, axis=-1)
        return SurfaceParams(*(pick(getattr(self, name)) for name in self.FIELDS), count=count,
                             **self.optional(pick))

    def astype(self, dtype):
        """These parameters in ``dtype`` (no copy of a field already in that dtype)."""
        return SurfaceParams(*(getattr(self, name).astype(dtype, copy=False) for name in self.FIELDS),
                             count=self.count, **self.optional(lambda a: a.astype(dtype, copy=False)))

    def __repr__(self):
        return f"SurfaceParams({self.count} points, {self.shininess.dtype})"


def _material_table(materials, name, dtype):
    """One field of every material, stacked: (M, 3) for colours, (M,) for scalars."""
    dt = np.dtype(dtype)
    shape = (len(materials),) if name in _SCALAR_FIELDS else (len(materials), 3)
    return np.array([np.asarray(getattr(mat, name), dtype=dt) for mat in materials], dtype=dt).reshape(shape)


def _optional_table(materials, name, dtype):
    """An optional RGB field of every material, (M, 3): where a material leaves it unset, its ``specular``
    for ``specular_ct`` (the one alpha_sp of all models) and NaN for ``specular_grazing`` (the model's term)."""
    dt = np.dtype(dtype)
    unset = (lambda mat: mat.specular) if name == "specular_ct" else (lambda mat: np.full(3, np.nan))
    return np.array([np.asarray(unset(mat) if getattr(mat, name) is None else getattr(mat, name), dtype=dt)
                     for mat in materials], dtype=dt).reshape(len(materials), 3)


def _params(material, n, dtype):
    """``material`` (a core.Material or SurfaceParams) as SurfaceParams of ``n`` points in ``dtype``."""
    if isinstance(material, SurfaceParams):
        if len(material) != n:
            raise ValueError(f"material: SurfaceParams has {len(material)} points but the normals have {n}; "
                             "give one entry per point")
        return material.astype(dtype)
    if isinstance(material, Material):
        return SurfaceParams.from_material(material, n, dtype=dtype)
    raise ValueError(f"material: expected core.Material or SurfaceParams, got {type(material).__name__}")


# --------------------------------------------------------------------------
# the terms (internal layout: vectors (3, N), scalars (N,))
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
    alpha_d : (3, N) or (3, 1) float

    Returns
    -------
    (3, N) float
    """
    return alpha_d * np.maximum(n_l, 0)


def phong_specular(n, l, v, alpha_sp, shininess, n_l=None):
    """Phong's specular term for C_l = 1 (slide 35).

    r = 2 n (n.l) - l,   C_sp = alpha_sp max(r.v, 0)^s.

    The slide divides r.v by |r| |v - p|; with unit n and l, |r| = 1 and v is
    already unit, so both are 1.  The clamp is the slide's max(specular, 0).
    Chiaro also sets C_sp = 0 where n.l <= 0 (light below the surface), where
    the mirror vector would point into the surface.  With s = 0 the term is
    the constant alpha_sp (0^0 = 1) wherever n.l > 0.

    Parameters
    ----------
    n, l, v : (3, N) float
        Unit normal, direction to light, direction to viewer.
    alpha_sp : (3, N) or (3, 1) float
    shininess : (N,) or (1,) float
        Exponent s.
    n_l : (N,) float, optional
        n.l, if already computed.

    Returns
    -------
    (3, N) float
    """
    n_l = _dot(n, l) if n_l is None else n_l
    r = 2 * n_l * n - l
    lobe = np.maximum(_dot(r, v), 0) ** shininess
    return alpha_sp * np.where(n_l > 0, lobe, 0)


def half_vector(l, v):
    """Blinn's half vector h = (w_l + w_v) / |w_l + w_v| (slide 37).

    ``l`` and ``v`` are already the unit w_l and w_v.  Points with l = -v (no
    half vector) give h = 0.

    Parameters
    ----------
    l, v : (3, N) float

    Returns
    -------
    (3, N) float
    """
    return unit_columns(l + v, _EPS)[0]


def blinn_phong_specular(n, l, v, alpha_sp, shininess, n_l=None):
    """Blinn-Phong's specular term for C_l = 1 (slide 37).

    w_l = (l - p) / |l - p|,  w_v = (v - p) / |v - p|,
    h = (w_l + w_v) / |w_l + w_v|,   C_sp = alpha_sp max(n.h, 0)^s.

    The slide prints w_v with the denominator |l - p|; that is a typo: w_v is
    the unit direction to the viewer, (v - p) normalized by |v - p|, which is
    what Blinn (1977) uses and what the argument ``v`` holds.  C_sp = 0 where
    n.l <= 0 (light below the surface; Chiaro's choice, as for Phong).

    Parameters
    ----------
    n, l, v : (3, N) float
        Unit normal, direction to light, direction to viewer.
    alpha_sp : (3, N) or (3, 1) float
    shininess : (N,) or (1,) float
        Exponent s.
    n_l : (N,) float, optional
        n.l, if already computed.

    Returns
    -------
    (3, N) float
    """
    n_l = _dot(n, l) if n_l is None else n_l
    h = half_vector(l, v)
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
    f0 : (3, N) or (3, 1) float
        F_lambda, reflectance at normal incidence.
    cos : (N,) float

    Returns
    -------
    (3, N) float
    """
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


_DISTRIBUTION_FUNCTIONS = {"beckmann": beckmann_distribution, "gaussian": gaussian_distribution}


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


def cook_torrance_brdf(n, l, v, roughness, f0, distribution="beckmann", n_l=None):
    """The Cook-Torrance BRDF (slides 38-39).

    f = (F / pi) D G / ((n.l)(n.v)),

    with F = :func:`schlick_fresnel` (f0, v.h), D =
    :func:`beckmann_distribution` or :func:`gaussian_distribution` of n.h, and
    G = :func:`geometric_attenuation`.  f = 0 where n.l <= 0 or n.v <= 0
    (light or viewer below the surface); n.v is guarded by a small epsilon.
    f is symmetric in l and v (Helmholtz reciprocity).

    Parameters
    ----------
    n, l, v : (3, N) float
        Unit normal, direction to light, direction to viewer.
    roughness : (N,) or (1,) float
        m.
    f0 : (3, N) or (3, 1) float
    distribution : "beckmann" or "gaussian"
    n_l : (N,) float, optional
        n.l, if already computed.

    Returns
    -------
    (3, N) float

    Raises
    ------
    ValueError
        For a distribution that is not one of :data:`DISTRIBUTIONS`.
    """
    check_distribution(distribution)    # an unknown name must not fall through to either D
    facets = _DISTRIBUTION_FUNCTIONS[distribution]
    h = half_vector(l, v)
    n_l = _dot(n, l) if n_l is None else n_l
    n_v = _dot(n, v)
    n_h = _dot(n, h)
    v_h = _dot(v, h)
    fresnel = schlick_fresnel(f0, v_h)
    dist = facets(n_h, roughness)
    geom = geometric_attenuation(n_h, n_v, n_l, v_h)
    ok = (n_l > 0) & (n_v > 0)
    scalar = dist * geom / (np.pi * np.maximum(n_l, _EPS) * np.maximum(n_v, _EPS))
    return fresnel * np.where(ok, scalar, 0)


def cook_torrance_specular(n, l, v, alpha_sp, roughness, f0, distribution="beckmann", n_l=None):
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
    n, l, v : (3, N) float
    alpha_sp : (3, N) or (3, 1) float
    roughness : (N,) or (1,) float
    f0 : (3, N) or (3, 1) float
    distribution : "beckmann" or "gaussian"
    n_l : (N,) float, optional
        n.l, if already computed.

    Returns
    -------
    (3, N) float
    """
    n_l = _dot(n, l) if n_l is None else n_l
    return alpha_sp * cook_torrance_brdf(n, l, v, roughness, f0, distribution, n_l) * np.maximum(n_l, 0)


def terms(model, n, l, v, params, distribution="beckmann", n_l=None):
    """The diffuse term C_d and the specular term C_sp for unit light colour.

    C_d  = alpha_d max(n.l, 0)                            (slide 32)
    C_sp = Phong (slide 35), Blinn-Phong (slide 37) or
           Cook-Torrance alpha_sp f (n.l) (slides 38-39)

    See :func:`phong_specular`, :func:`blinn_phong_specular` and
    :func:`cook_torrance_specular` for each formula.  Cook-Torrance's
    alpha_sp is ``params.specular_ct`` where set (:meth:`SurfaceParams.specular_for`).  For every model
    C_sp = 0 where n.l <= 0: a light below the surface does not light it
    (Chiaro's choice; the slides only clamp each cosine at 0).

    Parameters
    ----------
    model : "phong", "blinn_phong" or "cook_torrance" (trusted: see :func:`check_model`)
    n, l, v : (3, N) float
        Unit normal, unit direction to the light, unit direction to the viewer.
    params : SurfaceParams
        N points, in the dtype of ``n``.
    distribution : "beckmann" or "gaussian"
        Cook-Torrance's facet distribution D (ignored by the other models).
    n_l : (N,) float, optional
        n.l, if already computed.

    Returns
    -------
    diffuse, specular : (3, N) float
    """
    n_l = _dot(n, l) if n_l is None else n_l
    diffuse = diffuse_term(n_l, params.diffuse)
    if model == "phong":
        specular = phong_specular(n, l, v, params.specular, params.shininess, n_l)
    elif model == "blinn_phong":
        specular = blinn_phong_specular(n, l, v, params.specular, params.shininess, n_l)
    else:
        specular = cook_torrance_specular(n, l, v, params.specular_for(model), params.roughness, params.f0,
                                          distribution, n_l)
    return diffuse, specular


def evaluate(model, n, l, v, material, distribution="beckmann"):
    """:func:`terms` C_d and C_sp for unit light colour, on public (N, 3) rows.

    C_d  = alpha_d max(n.l, 0)                            (slide 32)
    C_sp = Phong (slide 35), Blinn-Phong (slide 37) or
           Cook-Torrance alpha_sp f (n.l) (slides 38-39)

    For every model C_sp = 0 where n.l <= 0 (Chiaro's choice).  This is the
    public entry point (for plotting lobes, for instance); it checks its
    arguments and converts to the internal layout once.

    Parameters
    ----------
    model : "phong", "blinn_phong" or "cook_torrance"
    n, l, v : (N, 3) float
        Unit normal, unit direction to the light, unit direction to the
        viewer.  The dtype of ``n`` is the dtype of the computation.
    material : core.Material or SurfaceParams
        One material for all points, or per-point parameters (N entries).
    distribution : "beckmann" or "gaussian"
        Cook-Torrance's facet distribution D (checked for every model).

    Returns
    -------
    diffuse, specular : (N, 3) float, the dtype of ``n``

    Raises
    ------
    ValueError
        For an unknown model or distribution (the message lists the allowed
        names) or a SurfaceParams of the wrong length.
    """
    check_model(model)
    check_distribution(distribution)
    dt = _float_dtype(n)
    n = np.asarray(n, dtype=dt)
    p = _params(material, len(n), dt)
    diffuse, specular = terms(model, _internal(n), _internal(l, dt), _internal(v, dt), p, distribution)
    return _public(diffuse.astype(dt, copy=False)), _public(specular.astype(dt, copy=False))


# --------------------------------------------------------------------------
# light sources (internal layout)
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


def spot(light: SpotLight, to_point):
    """The spotlight factor spot(p, l) (slide 41, or Blender's blend).

    With cos = d^T (p - l) / |p - l|, d = ``light.direction``, and the cone's
    half-angle ``light.cutoff_deg`` (c0 = cos(cutoff)), the factor is 0
    outside the cone (cos < c0) and inside it, by ``light.falloff``:

    * ``"exponent"``, the lecture's (slide 41)::

          spot(p) = max(cos, 0)^f,   f = light.exponent;

      f = 0 gives 1 everywhere inside the cone: a plain cone of light.
      The cone boundary is inclusive (with a 1e-7 slack in the cosine
      against rounding).

    * ``"blend"``, Blender's soft edge, as Cycles renders it::

          spot(p) = smoothstep((cos - c0) / ((1 - c0) b)),   b = light.blend,
          smoothstep(t) = 3 t^2 - 2 t^3 for t in [0, 1], 0 below, 1 above.

      The ramp rises from 0 at the cone's edge to 1 at cos = c0 + b (1 - c0),
      i.e. over the fraction b of the cone's range of cosines (b is Blender's
      Spot Blend); inside that it is 1 (no cosine factor).  b = 0 is a hard
      cone of factor 1.  This is Cycles' spot attenuation
      (``spot_light_attenuation`` in intern/cycles/kernel/light/spot.h, with
      ``cos_half_spot_angle`` = cos(spot_size / 2) and ``spot_smooth`` =
      1 / ((1 - cos_half_spot_angle) spot_blend) from
      intern/cycles/scene/light.cpp; measured against Blender 5.0's Cycles
      in tests/blender/test_spot_blend.py), for a point light of uniform
      scale (a non-uniform scale makes Cycles' cone elliptical).

    Parameters
    ----------
    light : core.SpotLight
    to_point : (3, N) float
        Unit vectors from the light to the points, (p - l) / |p - l|.

    Returns
    -------
    (N,) float, the dtype of ``to_point``
    """
    dt = to_point.dtype
    cos = _dot(np.asarray(light.direction, dtype=dt), to_point)
    c0 = math.cos(math.radians(light.cutoff_deg))
    inside = cos >= c0 - _SPOT_COS_SLACK
    if light.falloff == "blend":
        falloff = _blend_ramp(cos, c0, light.blend)
    else:
        falloff = np.maximum(cos, 0) ** dt.type(light.exponent)
    return np.where(inside, falloff, 0).astype(dt, copy=False)


def _blend_ramp(cos, c0, blend):
    """smoothstep((cos - c0) / ((1 - c0) blend)) of :func:`spot` ("blend"), in the dtype of ``cos``.

    A ramp too narrow for the dtype (blend = 0, or a width whose reciprocal
    overflows it) is the hard step it tends to: 1 wherever cos >= c0.
    """
    dt = cos.dtype
    width = (1.0 - c0) * blend
    if not width * float(np.finfo(dt).max) > 1.0:
        return np.ones_like(cos)
    with np.errstate(over="ignore"):   # far outside a ramp this narrow: -inf, clipped to 0
        t = np.clip((cos - dt.type(c0)) * dt.type(1.0 / width), 0, 1)
    return t * t * (3 - 2 * t)


def spot_factor(light: SpotLight, to_point):
    """:func:`spot` on public (N, 3) rows: the cone test the shadow pass shares.

    Parameters
    ----------
    light : core.SpotLight
    to_point : (N, 3) float
        Unit vectors from the light to the points, (p - l) / |p - l|.

    Returns
    -------
    (N,) float, the dtype of ``to_point`` (float64 if it is not floating)
    """
    return spot(light, _internal(to_point, _float_dtype(to_point)))


def light_vectors(light, points):
    """Unit direction from each point to the light, and the distance.

    Point and spot lights: l = (light.position - p) / |light.position - p|,
    distance = |light.position - p| (l = 0 for a point exactly at the light).
    Directional lights: l = -light.direction (direction is where the light
    travels), distance = inf.

    Parameters
    ----------
    light : core.PointLight, core.SpotLight or core.DirectionalLight
    points : (3, N) float
        World-space positions p.

    Returns
    -------
    l : (3, N) float
    distance : (N,) float
        Both in the dtype of ``points``.
    """
    dt = points.dtype
    if isinstance(light, DirectionalLight):
        l = np.repeat(-np.asarray(light.direction, dtype=dt)[:, None], points.shape[1], axis=1)
        return l, np.full(points.shape[1], np.inf, dtype=dt)
    if isinstance(light, (PointLight, SpotLight)):
        to_light = np.asarray(light.position, dtype=dt)[:, None] - points
        distance = np.sqrt(_dot(to_light, to_light))
        return to_light / np.maximum(distance, _EPS), distance
    raise ValueError(f"light: expected PointLight, SpotLight or DirectionalLight, got {type(light).__name__}")


def light_factor(light, l, distance):
    """spot(p, l) att(p, l): the per-point scale of a light (slides 40, 41, 43).

    Directional lights: 1.  Point lights: att.  Spot lights: spot * att.
    A point at distance 0 from a point or spot light gets 0 (its direction
    to the light is undefined, and att may be infinite there).

    Parameters
    ----------
    light : core.PointLight, core.SpotLight or core.DirectionalLight
    l : (3, N) float
    distance : (N,) float
        The result of :func:`light_vectors`.

    Returns
    -------
    (N,) float, the dtype of ``distance``
    """
    dt = distance.dtype
    if isinstance(light, DirectionalLight):
        return np.ones(len(distance), dtype=dt)
    factor = attenuation(distance, light.attenuation)
    if isinstance(light, SpotLight):
        # Outside the cone spot = 0 whatever att is: at a point on the light
        # itself att is inf, and inf * 0 would be NaN (then hidden by the
        # where below, but with a RuntimeWarning), so the product is taken
        # only where spot > 0.
        cone = spot(light, -l)
        factor = np.multiply(factor, cone, out=np.zeros_like(factor), where=cone > 0)
    return np.where(distance > 0, factor, 0).astype(dt, copy=False)


# --------------------------------------------------------------------------
# area lights (internal layout)
# --------------------------------------------------------------------------

#: Edges of the polygon that stands for a disk or an ellipse in
#: :func:`area_irradiance`: a regular 32-gon of the disk's own area (its
#: circumradius is r sqrt(2 pi / (32 sin(2 pi / 32))) = 1.0032 r).  Far away
#: any shape of the same area and centre gives the same irradiance; at the
#: test points of tests/test_area_lights.py (down to 0.75 diameters from the
#: light) 16, 32 and 64 edges all agree with a midpoint integral over the
#: true disk to 8e-5 of the largest value, the integral's own error.  The
#: cost is one edge term per edge and point (32 for a disk, 4 for a square).
AREA_DISK_EDGES = 32


def area_polygon(light: AreaLight):
    """The world-space corners of an area light, (M, 3) float64.

    Counter-clockwise about -``light.direction`` (the local frame's +z), so
    that :func:`area_irradiance`'s edge sum is positive in front of the
    light.  A square or rectangle has 4 corners; a disk or ellipse is the
    regular :data:`AREA_DISK_EDGES`-gon of the same area, stretched to the
    ellipse's axes.
    """
    hx, hy = 0.5 * light.size, 0.5 * light.size_y
    if light.shape in ("square", "rectangle"):
        local = np.array([(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)])
    else:
        m = AREA_DISK_EDGES
        scale = math.sqrt(2.0 * math.pi / (m * math.sin(2.0 * math.pi / m)))   # the m-gon of the disk's area
        phi = 2.0 * math.pi * np.arange(m) / m
        local = np.stack([hx * scale * np.cos(phi), hy * scale * np.sin(phi)], axis=1)
    return (np.asarray(light.position)[None, :] + local[:, :1] * np.asarray(light.axis_x)[None, :]
            + local[:, 1:] * np.asarray(light.axis_y)[None, :])


def _edge_term(a, b, n):
    """Theta (n . (a x b) / |a x b|) of Lambert's polygon formula, for rows a, b, n (3, N) -> (N,).

    Theta = the angle between a and b (atan2 of |a x b| and a . b: accurate
    at small angles, where acos is not).  A degenerate edge (a parallel to
    b, as a clipped edge of length 0) adds 0.
    """
    cx = a[1] * b[2] - a[2] * b[1]
    cy = a[2] * b[0] - a[0] * b[2]
    cz = a[0] * b[1] - a[1] * b[0]
    length = np.sqrt(cx * cx + cy * cy + cz * cz)
    theta = np.arctan2(length, _dot(a, b))
    with np.errstate(invalid="ignore", divide="ignore"):
        out = theta * (n[0] * cx + n[1] * cy + n[2] * cz) / length
    return np.where(length > 0, out, 0)


def area_irradiance(light: AreaLight, points, normals):
    """The geometric irradiance of an area light: integral of cos(theta_p) cos(theta_l) / r^2 dA.

    Lambert's formula (1760; Arvo 1995) for a uniform polygon seen from p
    with normal n, the corners v_i taken relative to p::

        E = 1/2 sum_i Theta_i  n . (v_i x v_i+1) / |v_i x v_i+1|

    Theta_i the angle the edge subtends at p.  Only the part of the light
    above p's tangent plane lights it: the polygon is clipped at n . v = 0
    first (Sutherland-Hodgman against one plane: a convex polygon keeps one
    exit and one entry point, joined by an edge in the tangent plane).  E is
    0 where p is behind the light's plane or in it (it emits from its front
    side only).  Multiplied by C_l / area (the light's radiance) and by
    alpha_d it is the diffuse term C_d (a small light: area cos(theta_l)
    cos(theta_p) / d^2, a spot's C_l cos(theta_l) / d^2 x n.l).  Exact for
    squares and rectangles; disks and ellipses are the polygon of
    :func:`area_polygon`.

    Parameters
    ----------
    light : core.AreaLight
    points, normals : (3, N) float
        Positions p and unit normals n (their dtype is the result's).

    Returns
    -------
    (N,) float >= 0, the dtype of ``normals``, in steradians (E / area -> cos cos / d^2)
    """
    dt = normals.dtype
    corners = area_polygon(light).astype(dt)
    points = points.astype(dt, copy=False)
    n_p = _dot(normals, points)
    lowest = np.full(points.shape[1], np.inf, dtype=dt)
    highest = np.full(points.shape[1], -np.inf, dtype=dt)
    for c in corners:                  # heights of the corners above each tangent plane, O(N) memory
        h = normals[0] * c[0] + normals[1] * c[1] + normals[2] * c[2] - n_p
        lowest, highest = np.minimum(lowest, h), np.maximum(highest, h)
    front = _dot(np.asarray(light.direction, dtype=dt)[:, None], points - np.asarray(light.position, dtype=dt)[:, None])
    total = np.zeros(points.shape[1], dtype=dt)
    whole = np.flatnonzero((front > 0) & (lowest >= 0))          # all of the light above the horizon
    if len(whole):
        total[whole] = _polygon_sum(corners, np.take(points, whole, axis=1), np.take(normals, whole, axis=1))
    part = np.flatnonzero((front > 0) & (lowest < 0) & (highest > 0))   # cut by the tangent plane
    if len(part):
        total[part] = _clipped_polygon_sum(corners, np.take(points, part, axis=1), np.take(normals, part, axis=1))
    return np.maximum(0.5 * total, 0).astype(dt, copy=False)


def _polygon_sum(corners, points, normals):
    """sum_i Theta_i n . (v_i x v_i+1) / |v_i x v_i+1| of a polygon all above each tangent plane, (N,)."""
    total = np.zeros(points.shape[1], dtype=normals.dtype)
    m = len(corners)
    a = corners[0][:, None] - points
    first = a
    for i in range(m):                 # a loop over the light's edges, vectorized over points
        b = first if i == m - 1 else corners[i + 1][:, None] - points
        total += _edge_term(a, b, normals)
        a = b
    return total


def _clipped_polygon_sum(corners, points, normals):
    """The edge sum of the polygon clipped at each point's tangent plane n . v >= 0, (N,).

    Sutherland-Hodgman against one plane: each edge keeps its part above
    the plane; a convex polygon leaves it once (the exit point) and comes
    back once (the entry point), and the clip adds the edge from the exit
    to the entry, in the tangent plane.
    """
    total = np.zeros(points.shape[1], dtype=normals.dtype)
    exit_point = np.zeros_like(points)
    entry_point = np.zeros_like(points)
    crossed = np.zeros(points.shape[1], dtype=bool)
    m = len(corners)
    a = corners[0][:, None] - points
    first = a
    ha = _dot(normals, a)
    h_first = ha
    for i in range(m):                 # a loop over the light's edges, vectorized over points
        b = first if i == m - 1 else corners[i + 1][:, None] - points
        hb = h_first if i == m - 1 else _dot(normals, b)
        up_a, up_b = ha >= 0, hb >= 0
        with np.errstate(invalid="ignore", divide="ignore"):
            t = np.where(up_a != up_b, ha / (ha - hb), 0)
        cut = a + t * (b - a)                                    # where the edge meets the tangent plane
        term = _edge_term(np.where(up_a, a, cut), np.where(up_b, b, cut), normals)
        total += np.where(up_a | up_b, term, 0)
        leaves, enters = up_a & ~up_b, ~up_a & up_b
        exit_point = np.where(leaves, cut, exit_point)
        entry_point = np.where(enters, cut, entry_point)
        crossed |= leaves
        a, ha = b, hb
    return total + np.where(crossed, _edge_term(exit_point, entry_point, normals), 0)


def area_representative_point(light: AreaLight, points, normals, view_dirs):
    """The representative point of an area light for the specular term (Karis 2013), (3, N).

    The point of the light's shape nearest to the mirror ray r = 2 (n.v) n - v:
    the ray's hit on the light's plane, clamped into the shape (a rectangle
    per axis, an ellipse radially in its own axes); where the mirror ray
    runs away from the plane, the point on the plane below p + r |c - p|
    (c the centre), clamped likewise.
    """
    dt = normals.dtype
    c = np.asarray(light.position, dtype=dt)[:, None]
    d = np.asarray(light.direction, dtype=dt)[:, None]
    ax, ay = (np.asarray(a, dtype=dt)[:, None] for a in (light.axis_x, light.axis_y))
    r = 2 * _dot(normals, view_dirs) * normals - view_dirs
    r_d = _dot(r, d)
    to_centre = c - points
    reach = np.sqrt(_dot(to_centre, to_centre))
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(r_d < -1e-6, _dot(to_centre, d) / r_d, reach)
    q = points + t * r - c
    q = q - _dot(q, d) * d                                       # onto the plane
    x, y = _dot(q, ax), _dot(q, ay)
    hx, hy = 0.5 * light.size, 0.5 * light.size_y
    if light.shape in ("square", "rectangle"):
        x, y = np.clip(x, -hx, hx), np.clip(y, -hy, hy)
    else:
        rho = np.sqrt((x / hx) ** 2 + (y / hy) ** 2)
        shrink = np.where(rho > 1, 1 / np.maximum(rho, 1), 1)
        x, y = x * shrink, y * shrink
    return c + x * ax + y * ay


def area_terms(model, light: AreaLight, points, normals, view_dirs, params, distribution="beckmann"):
    """C_d and C_sp of an area light for unit radiant intensity C_l = 1, (3, N) each.

    C_d  = alpha_d E / area                  (:func:`area_irradiance`, exact for polygons)
    C_sp = the model's C_sp towards the representative point q
           (:func:`area_representative_point`) x cos(theta_l(q)) / |q - p|^2
           x (alpha / alpha')^2,  alpha' = min(alpha + R / (2 |q - p|), 1)

    The specular term is a point light of the whole light's intensity at q,
    with Karis' (2013) energy normalisation of a lobe widened by a sphere of
    radius R = sqrt(area / pi) (the disk of the light's area); alpha is the
    lobe's width: Beckmann's m for Cook-Torrance, sqrt(2 / (s + 2)) for a
    Phong or Blinn-Phong shininess s.  A point behind the light's plane gets
    neither term.  Internal layout; ``params`` N points in the dtype of
    ``normals``.
    """
    dt = normals.dtype
    diffuse = params.diffuse * (area_irradiance(light, points, normals) / dt.type(light.area))
    q = area_representative_point(light, points, normals, view_dirs)
    to_q = q - points
    dist = np.sqrt(_dot(to_q, to_q))
    l = to_q / np.maximum(dist, _EPS)
    cos_l = np.maximum(-_dot(np.asarray(light.direction, dtype=dt)[:, None], l), 0)
    n_l = _dot(normals, l)
    if model == "cook_torrance":
        alpha = np.asarray(params.roughness, dtype=dt)
    else:
        alpha = np.sqrt(2 / (np.asarray(params.shininess, dtype=dt) + 2))
    widened = np.minimum(alpha + dt.type(0.5 * math.sqrt(light.area / math.pi)) / np.maximum(dist, _EPS), 1)
    norm = (alpha / np.maximum(widened, _EPS)) ** 2
    _, specular = terms(model, normals, l, view_dirs, params, distribution, n_l)
    with np.errstate(over="ignore", invalid="ignore"):
        weight = np.where(dist > 0, cos_l / np.maximum(dist * dist, _EPS) * norm, 0)
    return diffuse, specular * weight.astype(dt, copy=False)


# --------------------------------------------------------------------------
# the summary slide
# --------------------------------------------------------------------------

def c_orig(model, lights, ambient, points, normals, view_dirs, params, shadow=None, distribution="beckmann"):
    """C_orig, the lit colour of each point before depth cueing (slide 45), internal layout.

    C_orig = C_A alpha_a + sum_l S(p, l) spot(p, l) att(p, l) C_l [C_d + C_sp]

    C_A = ``ambient`` (slide 29), C_l = ``light.radiance``, C_d and C_sp from
    :func:`terms` (unit light colour), spot * att from :func:`light_factor`,
    S(p, l) the shadow term (slide 62: 0 where the light is blocked, 1 where
    it is visible; fractions in between for soft shadow filters).

    Parameters
    ----------
    model : "phong", "blinn_phong" or "cook_torrance"
    lights : list of core lights (may be empty)
    ambient : (3,) float
        C_A.
    points, normals, view_dirs : (3, N) float
        World-space positions p, unit shading normals (their dtype is the
        dtype of the computation), unit directions to the viewer.
    params : SurfaceParams
        N points, in the dtype of ``normals``.
    shadow : None or (L, N) float in [0, 1]
        S(p, l) per light (row i belongs to ``lights[i]``); None = all lit.
    distribution : "beckmann" or "gaussian"

    Returns
    -------
    (3, N) float, the dtype of ``normals``

    The arguments are trusted (the renderer has checked them); :func:`shade`
    is the checked entry point on public rows.
    """
    dt = normals.dtype
    n = normals.shape[1]
    color = np.broadcast_to(np.asarray(ambient, dtype=dt)[:, None] * params.ambient, (3, n)).astype(dt)
    # alpha_sp = 0 for every point (one shared value): Phong's and Blinn-Phong's specular terms
    # are 0 x a bounded lobe (cos^s <= 1 + rounding, s <= 1e6) = +0, and adding +0 to the
    # diffuse term changes no colour (it only turns a -0 into +0, and the sum is then added
    # to colours >= +0), so they are not computed.  Cook-Torrance's f can be infinite at
    # grazing angles (0 x inf): it is always computed.
    no_specular = model in ("phong", "blinn_phong") and _shared_zero(params.specular)
    for i, light in enumerate(lights):
        if isinstance(light, AreaLight):
            # A light with an area: its own terms (a separate path point lights never enter).
            diffuse, specular = area_terms(model, light, points, normals, view_dirs, params, distribution)
            weight = np.asarray(light.radiance, dtype=dt)[:, None]
            if shadow is not None:
                weight = weight * shadow[i].astype(dt, copy=False)
            color += weight * (diffuse + specular)
            continue
        l, distance = light_vectors(light, points)
        factor = light_factor(light, l, distance)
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
            # (the terms are 0 where n.l <= 0, and factor is 0 where no light arrives).
            if no_specular:
                color += radiance * (factor * diffuse_term(n_l, params.diffuse))
                continue
            diffuse, specular = terms(model, normals, l, view_dirs, params, distribution, n_l)
            color += radiance * (factor * (diffuse + specular))
        elif no_specular:
            diffuse = diffuse_term(np.take(n_l, active), params.take(active).diffuse)
            color[:, active] += radiance * (np.take(factor, active) * diffuse)
        else:
            nn, ll, vv = (np.take(a, active, axis=1) for a in (normals, l, view_dirs))
            diffuse, specular = terms(model, nn, ll, vv, params.take(active), distribution, np.take(n_l, active))
            color[:, active] += radiance * (np.take(factor, active) * (diffuse + specular))
    return color


def _shared_zero(a):
    """Whether ``a`` is one value held for every point ((3, 1) or (1,), :class:`SurfaceParams`) that is 0."""
    return isinstance(a, np.ndarray) and a.shape[-1] == 1 and not np.any(a)


def shade(model, lights, ambient, points, normals, view_dirs, params, shadow=None, distribution="beckmann"):
    """:func:`c_orig` on public (N, 3) rows: the lit colour before depth cueing (slide 45).

    C_orig = C_A alpha_a + sum_l S(p, l) spot(p, l) att(p, l) C_l [C_d + C_sp]

    The checked entry point: it validates its arguments and converts to the
    internal layout once.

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
    params : core.Material or SurfaceParams
        One material for all points, or N entries.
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
    check_model(model)
    check_distribution(distribution)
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
    color = c_orig(model, lights, ambient, _internal(points, dt), _internal(normals), _internal(view_dirs, dt), p,
                   shadow, distribution)
    return _public(color)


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
    color : (3, N) float
        C_orig.
    depth_cue : core.DepthCue or None
        None returns ``color`` unchanged.
    distance : (N,) float
        Distance from the camera.

    Returns
    -------
    (3, N) float, the dtype of ``color``
    """
    if depth_cue is None:
        return color
    dt = _float_dtype(color)
    color = np.asarray(color, dtype=dt)
    b = depth_cue_factor(depth_cue, np.asarray(distance, dtype=dt))
    return (b * color + (1 - b) * np.asarray(depth_cue.color, dtype=dt)[:, None]).astype(dt, copy=False)
