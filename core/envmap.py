"""Environment mapping (slide 98): the specular term lit by the environment.

"Precompute reflected environment, use reflected vector to access texture":
the light the environment sends into the specular term of each lighting
model, as the integral of exactly that model's term over the sphere.

Units.  A light of colour C_l adds C_l [C_d + C_sp] (slide 45), C_d =
alpha_d max(n.l, 0): the light carries Lambert's 1/pi (C_l = E_perp / pi,
:mod:`core.lighting`), so a term t(l) of unit light colour is pi times the
BRDF times n.l.  The environment's radiance L(l) reflected by a term t is
therefore

    C_env = (1 / pi) int_sphere t(n, l, v) L(l) dl,

which for the Lambert term is alpha_d E(n) / pi (the ambient's E, slide 29)
and for the specular terms

    Phong          (alpha_sp / pi) int max(r_l . v, 0)^s [n.l > 0] L dl
    Blinn-Phong    (alpha_sp / pi) int max(n . h, 0)^s [n.l > 0] L dl
    Cook-Torrance  (alpha_sp / pi) int f(n, l, v) (n.l) L dl,  f = F D G / (pi (n.l)(n.v))

with the functions of :mod:`core.lighting` as they are (the lecture's
un-normalised Phong lobes; Cook and Torrance's D without 1/pi).  A uniform
environment of radiance L gives alpha_sp A(v) L, A the term's directional
albedo: 2 / (s + 1) for Phong seen along the normal, 8 (1 - 2^-(s/2 + 1))
/ (s + 2) for Blinn-Phong (:func:`directional_albedo`).

The split sum (Karis 2013, "Real Shading in Unreal Engine 4").  The integral
is split into the term's directional albedo and the environment pre-filtered
by the term's lobe:

    C_env ~ alpha_sp A(param, n.v) P(param, r),   r = 2 (n.v) n - v,

    P(param, r) = int K(r . l) L(l) dl / int K(r . l) dl,

K the term at n = v = r (the lobe as it is seen head-on, a function of the
angle between r and l alone): Phong cos^s, Blinn-Phong cos^s(theta / 2)
(its half vector is half-way to r: the lobe of Phong with about s / 4),
Cook-Torrance D(cos(theta / 2)) G / pi (F aside), all 0 beyond 90 degrees.
For Cook-Torrance A is Karis' scale and bias of F0: A = F0 a + b, with a =
int (1 - w) t / pi and b = int w t / pi of the term with F = 1, w = (1 -
v.h)^5 (Schlick's weight), so Fresnel acts on environment light as on
lamps; its alpha_sp is ``Material.specular_ct`` where set.  Fresnel on
environment light for Phong and Blinn-Phong (``Material.specular_grazing``
set, docs/choices.md): A = F0 (1 - w_bar) + specular_grazing w_bar without
alpha_sp, w_bar(n.v) Schlick's weight averaged over the model's own term
(:func:`_fresnel_table`).  Exact for a uniform environment (P = L) and
where the lobe is narrow; elsewhere the lobe's change of shape with the
view (stretched at grazing angles) is what the split sum leaves out
(tests/test_environment_mapping.py measures it against a quadrature of the
full integral).

Levels.  P and A are computed on a ladder of lobe widths, as a mip chain:
level t of Phong and Blinn-Phong has s = 2^(t/4) - 1 (t = 0, 1, ...: s from 0
to 10^6 in steps of 2^(1/4) in s + 1), of Cook-Torrance m = 1000 2^(-t/8)
(m from 1000 down to 10^-3, steps of 2^(1/8) in m, about 2^(1/4) in the
shininess of the same width); a parameter between two levels blends the two
(A in log, exact for the power laws above; P linearly, both levels read from
one map that holds them on the finer level's grid, :func:`_compute_pair`).
Each level is computed when it is first needed, once per environment image,
model and distribution, and kept in a module-level cache (:data:`CACHE_BYTES`).

Pre-filtering one level is an exact convolution of the map's texels (taken as
constant over their patch of the sphere, as :func:`core.environment.sh_project`
does): on a latitude-longitude grid the kernel between an output row and an
input row depends only on the difference of longitude, so each pair of rows
is one circular convolution along the row (an FFT; the seam at u = 0 is no
seam for it), summed over the input rows within the kernel's reach of each
output row.  The map is first averaged onto a grid of about three texels per
lobe width (area-weighted, so the flux of every patch is kept), at most
:data:`MAX_ROWS` rows; a lobe narrower than 1.5 texels of that grid is the
map itself (a mirror, looked up bilinearly).  The normalisation is the same
discrete sum of the kernel, so a uniform map gives exactly its value.
"""

from __future__ import annotations

import functools
import hashlib
import math
import threading
import time
import weakref
from collections import OrderedDict

import numpy as np

from . import environment as lat_long
from . import lighting
from .scene import Environment

__all__ = [
    "CACHE_BYTES",
    "MAX_ROWS",
    "level_of",
    "level_parameter",
    "lobe_kernel",
    "directional_albedo",
    "prefiltered_radiance",
    "background",
    "view_narrowing",
    "irradiance",
    "environment_specular",
    "cache_info",
    "clear_cache",
]

#: The module cache's bound: pre-filtered levels (float32 pair maps, two levels
#: each) and averaged source maps, least recently used dropped first.  A pair
#: map on a 256 x 512 grid is 4.2 MB; a render needs the pairs from a material's
#: level up to 16 levels above it (a half-vector lobe seen at grazing angles,
#: :func:`view_narrowing`): the benchmark's frame holds 11 MiB of them.
CACHE_BYTES = 64 << 20

#: The finest grid a level is computed on (rows; twice as many columns).
MAX_ROWS = 256
MIN_ROWS = 32

_TEXELS_PER_WIDTH = 5.0       # grid texels per RMS lobe angle
_MIRROR_TEXELS = 1.5          # a lobe narrower than this many texels is the map itself
_KERNEL_FLOOR = 1e-6          # the kernel's reach: where it falls below this fraction of its peak
_VIEW_ANGLES = 65             # nodes of the albedo tables, uniform in n.v from 1 down to cos(THETA_V_MAX)
_THETA_V_MAX = math.radians(89.5)
_X_MAX = 1.0 - math.cos(_THETA_V_MAX)
_QUAD_THETA, _QUAD_PHI = 48, 64

_LEVELS_PER_OCTAVE = {"phong": 4.0, "blinn_phong": 4.0, "cook_torrance": 8.0}
_M_TOP = 1000.0               # the widest Cook-Torrance level (the largest m a Material takes)
_MAX_LEVEL = {"phong": 80, "blinn_phong": 80, "cook_torrance": 160}


# --------------------------------------------------------------------------
# the ladder of lobe widths
# --------------------------------------------------------------------------

def level_of(model, params, dtype=np.float64):
    """The (fractional) level t of each point's lobe, (N,) or (1,) in ``dtype`` (module docstring).

    The lookups of float32 points take it in float32 (a level's fraction to about 1e-6 of a level,
    where the levels' maps are 9 % apart)."""
    dt = np.dtype(dtype)
    if model == "cook_torrance":
        m = np.asarray(params.roughness, dtype=dt)
        t = dt.type(_LEVELS_PER_OCTAVE[model]) * np.log2(dt.type(_M_TOP) / m)
    else:
        s = np.asarray(params.shininess, dtype=dt)
        t = dt.type(_LEVELS_PER_OCTAVE[model]) * np.log2(s + dt.type(1.0))
    return np.clip(t, dt.type(0.0), dt.type(_MAX_LEVEL[model]))


def level_parameter(model, level):
    """The shininess s (Phong, Blinn-Phong) or roughness m (Cook-Torrance) of integer ``level``."""
    if model == "cook_torrance":
        return _M_TOP * 2.0 ** (-level / _LEVELS_PER_OCTAVE[model])
    return 2.0 ** (level / _LEVELS_PER_OCTAVE[model]) - 1.0


def lobe_kernel(model, parameter, cos_theta, distribution="beckmann"):
    """K(cos theta): the model's specular term at n = v = r for a light at angle theta from r.

    alpha_sp = 1, F = 1; 0 beyond 90 degrees (the light below the surface).
    Phong cos^s, Blinn-Phong cos^s(theta / 2), Cook-Torrance D(cos(theta / 2)) G / pi
    with this project's D and G (:mod:`core.lighting`), n.v = 1.
    """
    c = np.asarray(cos_theta, dtype=np.float64)
    up = c > 0.0
    cp = np.where(up, c, 0.0)
    if model == "phong":
        out = cp ** parameter
    elif model == "blinn_phong":
        out = (0.5 * (1.0 + cp)) ** (0.5 * parameter)
    else:
        n_h = np.sqrt(0.5 * (1.0 + cp))
        facets = lighting.beckmann_distribution if distribution == "beckmann" else lighting.gaussian_distribution
        geom = lighting.geometric_attenuation(n_h, np.ones_like(n_h), cp, n_h)
        out = facets(n_h, parameter) * geom / np.pi
    return np.where(up, out, 0.0)


@functools.lru_cache(maxsize=1024)
def _polar_reach(model, parameter, distribution):
    """Where the lobe in its own polar angle (around r for Phong, of h around n otherwise) falls
    below _KERNEL_FLOOR of its peak, at most 90 degrees."""
    a = np.linspace(0.0, 0.5 * np.pi, 4097)
    c = np.cos(a)
    if model == "phong":
        lobe = c ** parameter
    elif model == "blinn_phong":
        lobe = c ** parameter
    else:
        facets = lighting.beckmann_distribution if distribution == "beckmann" else lighting.gaussian_distribution
        lobe = facets(c, parameter) * c               # D (n.h): the facets' projected area
    peak = lobe.max()
    if not peak > 0:
        return 0.5 * np.pi
    above = np.flatnonzero(lobe > _KERNEL_FLOOR * peak)
    return float(a[min(above[-1] + 1, len(a) - 1)])


@functools.lru_cache(maxsize=1024)
def _kernel_shape(model, parameter, distribution):
    """(RMS angle, reach) of the lobe in radians, from the kernel on a fine grid."""
    theta = np.linspace(0.0, 0.5 * np.pi, 4097)
    k = lobe_kernel(model, parameter, np.cos(theta), distribution)
    w = k * np.sin(theta)
    total = w.sum()
    rms = math.sqrt(float((theta * theta * w).sum() / total)) if total > 0 else 0.5 * np.pi
    above = np.flatnonzero(k > _KERNEL_FLOOR * k.max()) if k.max() > 0 else np.array([len(theta) - 1])
    reach = float(theta[min(above[-1] + 1, len(theta) - 1)])
    return max(rms, 1e-6), reach


# --------------------------------------------------------------------------
# directional albedo: the tables A(level, theta_v)
# --------------------------------------------------------------------------

# (model, distribution, level[, dtype]) -> the albedo tables of a level, (_VIEW_ANGLES,) each: a few kB per
# level, at most 2 x 3 x 161 levels in a process (no environment in the key, so no bound is needed).
_TABLES = {}
_LOCK = threading.RLock()


def _view_nodes():
    """The albedo tables' view angles theta_v (V,): uniform in x = 1 - cos theta_v, so that a lookup
    finds its node from n.v itself, no acos.  A is even in theta_v, so linear in n.v head-on, where
    these nodes are sparse; towards grazing, where A changes fastest, they are denser than nodes
    uniform in theta_v (1.4 times at 45 degrees, 2.3 at 80)."""
    x = np.linspace(0.0, _X_MAX, _VIEW_ANGLES)
    theta_v = np.arccos(np.clip(1.0 - x, -1.0, 1.0))
    theta_v[-1] = _THETA_V_MAX
    return theta_v


def _gauss(nodes, a, b):
    x, w = np.polynomial.legendre.leggauss(nodes)
    return a + (b - a) * 0.5 * (x + 1.0), w * 0.5 * (b - a)


def directional_albedo(model, parameter, cos_view, f0=None, distribution="beckmann"):
    """(1 / pi) int t(n, l, v) dl of the term of unit alpha_sp: a uniform environment's reflection.

    Computed by quadrature of :func:`core.lighting.terms` itself (the lobe's
    own coordinates: around r for Phong, over the half vector around n, with
    the Jacobian 4 (v.h), for Blinn-Phong and Cook-Torrance; Gauss-Legendre
    in the polar angle up to the lobe's reach, uniform in azimuth).

    Parameters
    ----------
    model : a lighting model; parameter : s or m
    cos_view : (N,) float, n.v
    f0 : (3,) float, Cook-Torrance's F0 (None: F = 1)

    Returns
    -------
    (N,) float64, or (3, N) with ``f0`` for Cook-Torrance
    """
    mu = np.clip(np.asarray(cos_view, dtype=np.float64).reshape(-1), 0.0, 1.0)
    theta_v = np.arccos(mu)
    if model == "cook_torrance" and f0 is not None:
        one = _albedo_quadrature(model, parameter, theta_v, np.ones(3), distribution)
        zero = _albedo_quadrature(model, parameter, theta_v, np.zeros(3), distribution)
        return np.asarray(f0, dtype=np.float64)[:, None] * (one - zero)[None] + zero[None]
    return _albedo_quadrature(model, parameter, theta_v, np.ones(3), distribution)


def _albedo_quadrature(model, parameter, theta_v, f0, distribution, schlick=False):
    """(1 / pi) int t dl at the view angles ``theta_v`` (V,), F0 = f0, (V,) float64.

    ``schlick``: of t times Schlick's weight w = (1 - v.h)^5 (for Phong and
    Blinn-Phong, whose terms have no F; :func:`_fresnel_table`).

    Polar coordinates (a, b) around the lobe's axis: r for Phong (l = cos a r
    + sin a (cos b t1 + sin b t2)), n for the half vector of the others (h =
    (sin a cos b, sin a sin b, cos a), l = 2 (v.h) h - v, dl = 4 (v.h) dh).
    For each azimuth b the polar angle runs from 0 to where the light sets
    below the horizon n.l = 0 (in closed form: a = beta + 90 deg for Phong,
    a = (beta + 90 deg) / 2 for h, tan beta = tan(theta_v) cos b) or the
    lobe's reach, whichever comes first, so the quadrature never straddles
    the cut: Gauss-Legendre in a, the midpoint rule in b.
    """
    reach = _polar_reach(model, parameter, distribution)
    x, wx = _gauss(_QUAD_THETA, 0.0, 1.0)
    b = (np.arange(_QUAD_PHI) + 0.5) * (2.0 * np.pi / _QUAD_PHI)
    wb = 2.0 * np.pi / _QUAD_PHI
    cb, sb = np.cos(b), np.sin(b)
    q = len(x) * len(b)
    out = np.empty(len(theta_v))
    n = np.zeros((3, q))
    n[2] = 1.0
    p = float(parameter)
    params = lighting.SurfaceParams(np.zeros((3, 1)), np.zeros((3, 1)), np.ones((3, 1)), np.array([p]),
                                    np.array([p]), np.asarray(f0, dtype=np.float64).reshape(3, 1), count=q)
    for j, tv in enumerate(theta_v):       # a loop over the table's view angles, vectorized over nodes
        st, ct = math.sin(tv), math.cos(tv)
        beta = np.arctan2(st * cb, ct)
        cut = beta + 0.5 * np.pi if model == "phong" else 0.5 * (beta + 0.5 * np.pi)
        top = np.minimum(np.minimum(cut, reach), 0.5 * np.pi)                 # (B,)
        a = x[:, None] * top[None, :]                                         # (A, B)
        w = (wx[:, None] * top[None, :]) * np.sin(a) * wb
        sa, ca = np.sin(a), np.cos(a)
        e1, e2, e3 = (sa * cb).ravel(), (sa * sb).ravel(), ca.ravel()
        v = np.array([st, 0.0, ct])
        if model == "phong":
            # r = (-sin, 0, cos), t1 = (cos, 0, sin), t2 = (0, 1, 0)
            l = np.stack([-st * e3 + ct * e1, e2, ct * e3 + st * e1])
            jac = w.ravel()
            if schlick:
                half = l + v[:, None]
                v_h = (v @ half) / np.maximum(np.linalg.norm(half, axis=0), 1e-300)
        else:
            h = np.stack([e1, e2, e3])
            v_h = st * e1 + ct * e3
            l = 2.0 * v_h * h - v[:, None]
            jac = w.ravel() * 4.0 * np.maximum(v_h, 0.0)
        vv = np.broadcast_to(v[:, None], (3, q))
        _, spec = lighting.terms(model, n, l, vv, params, distribution)
        if schlick:
            jac = jac * (1.0 - np.clip(v_h, 0.0, 1.0)) ** 5
        out[j] = float((spec[0] * jac).sum()) / np.pi
    return out


def _table(model, distribution, level):
    """(scale, bias) (V,) of integer ``level``: A = scale (Phong, Blinn-Phong), F0 scale + bias (Cook-Torrance)."""
    key = (model, distribution if model == "cook_torrance" else None, int(level))
    with _LOCK:
        found = _TABLES.get(key)
    if found is None:
        p = level_parameter(model, level)
        theta_v = _view_nodes()
        total = _albedo_quadrature(model, p, theta_v, np.ones(3), distribution)
        if model == "cook_torrance":
            bias = _albedo_quadrature(model, p, theta_v, np.zeros(3), distribution)
            found = (total - bias, bias)
        else:
            found = (total, np.zeros_like(total))
        with _LOCK:
            _TABLES[key] = found
    return found


def _fresnel_table(model, level):
    """(1 - w_bar, w_bar) (V,): Phong's or Blinn-Phong's environment light with Fresnel (``Material.specular_grazing``).

    w_bar(n.v) = int w t dl / int t dl, Schlick's weight w = (1 - v.h)^5
    averaged over the model's own term at that view: the reflectance is
    F0 (1 - w_bar) + specular_grazing w_bar (docs/choices.md, "Fresnel on
    environment light").
    """
    key = ("fresnel", model, int(level))
    with _LOCK:
        found = _TABLES.get(key)
    if found is None:
        total = _table(model, None, level)[0]
        p = level_parameter(model, level)
        weighted = _albedo_quadrature(model, p, _view_nodes(), np.ones(3), None, schlick=True)
        w_bar = np.clip(weighted / np.maximum(total, 1e-300), 0.0, 1.0)
        found = (1.0 - w_bar, w_bar)
        with _LOCK:
            _TABLES[key] = found
    return found


def _log_table(model, distribution, level, dtype=np.float64, fresnel=False):
    """log(scale), log(bias) (V,) of :func:`_table` (``fresnel``: of :func:`_fresnel_table`) in ``dtype``
    (bias None where it is 0: Phong, Blinn-Phong without Fresnel)."""
    key = ("log", model, distribution if model == "cook_torrance" else None, int(level), np.dtype(dtype).str,
           fresnel)
    with _LOCK:
        found = _TABLES.get(key)
    if found is None:
        scale, bias = _fresnel_table(model, level) if fresnel else _table(model, distribution, level)
        floor = np.finfo(dtype).tiny
        found = (np.log(np.maximum(scale, floor)).astype(dtype),
                 None if not np.any(bias) else np.log(np.maximum(bias, floor)).astype(dtype))
        with _LOCK:
            _TABLES[key] = found
    return found


def _bilerp_flat(table, at0, at1, g, f):
    """Two levels' (V,) tables at node i + g, blended by f: (1 - f) table0 + f table1, each linear in the
    nodes; ``table`` the rows of a stacked table (levels x V, flattened) as node pairs, complex128
    (node j + i node j + 1: :func:`_stacked_tables`), at0 and at1 the flat indices of node i of each
    point's two levels, g and f (N,) in the table's real dtype (complex64 tables: float32).

    Every operand in one dtype: no casting loop per operation; one gather per level fetches both
    nodes.
    """
    one_g = 1 - g
    p0 = np.take(table, at0)
    t0 = p0.real * one_g
    t0 += p0.imag * g
    p1 = np.take(table, at1)
    t1 = p1.real * one_g
    t1 += p1.imag * g
    t0 *= (1 - f).astype(t0.dtype, copy=False)
    t1 *= f.astype(t0.dtype, copy=False)
    t0 += t1
    return t0


def _node_pairs(flat):
    """(M,) float64 or float32 as (M,) complex128 or complex64: entry j holds node j and node j + 1
    (the last one's own value twice), so that one gather reads both nodes of a linear interpolation."""
    out = np.empty(len(flat), dtype=np.complex64 if flat.dtype == np.float32 else np.complex128)
    out.real = flat
    out.imag[:-1] = flat[1:]
    out.imag[-1:] = flat[-1:]
    return out


def _stacked_tables(model, distribution, first, last, dtype, fresnel=False):
    """The log tables of levels ``first`` .. ``last`` (:func:`_log_table` in ``dtype``, ``fresnel`` as
    there) stacked, flattened and held as node pairs of ``dtype`` (:func:`_node_pairs`; complex64 for
    float32): (log scale, log bias, no_bias (levels,) bool: the levels whose bias is 0), cached."""
    key = ("stack", model, distribution if model == "cook_torrance" else None, first, last, np.dtype(dtype).str,
           fresnel)
    with _LOCK:
        found = _TABLES.get(key)
    if found is None:
        rows = [_log_table(model, distribution, lv, dtype, fresnel) for lv in range(first, last + 1)]
        real = np.float32 if np.dtype(dtype) == np.float32 else np.float64
        scales = _node_pairs(np.concatenate([s for s, _ in rows]).astype(real))
        no_bias = np.array([b is None for _, b in rows], dtype=bool)
        biases = _node_pairs(np.concatenate([np.zeros_like(s) if b is None else b for s, b in rows]
                                            ).astype(real))
        found = (scales, biases, no_bias)
        with _LOCK:
            _TABLES[key] = found
    return found


def _albedo(model, distribution, level, cos_view, f0, fresnel=False):
    """alpha_sp-free A per point, (3, N) or (1, N) in the dtype of ``cos_view``.

    The tables at (level, n.v), interpolated in log A (bilinear in level and
    n.v, :func:`_view_nodes`): exact for the power laws A ~ 2 / (s + 1)
    between levels.
    ``fresnel`` (Phong, Blinn-Phong): (scale, bias) (1, N) each of
    :func:`_fresnel_table` instead.
    """
    dt = cos_view.dtype
    n = cos_view.shape[0]
    t = np.broadcast_to(level, (n,))
    whole = np.floor(t)
    lo = whole.astype(np.intp)
    frac = (t - whole).astype(dt, copy=False)          # exact: t - floor(t)
    x = np.clip(1 - cos_view, 0, dt.type(_X_MAX))                  # the nodes' coordinate (_view_nodes)
    x *= dt.type((_VIEW_ANGLES - 1) / _X_MAX)
    i0 = np.minimum(x.astype(np.intp), _VIEW_ANGLES - 2)
    fx = x - i0.astype(dt)
    top = _MAX_LEVEL[model]
    first = int(lo.min()) if n else 0
    last = min(int(lo.max()) + 1, top) if n else 0
    scales, biases, no_bias = _stacked_tables(model, distribution, first, last, dt, fresnel)
    # One gather per table corner: rows (level - first) of the stacked tables, the same arithmetic as a
    # loop over the levels in use would do, vectorized over all points at once.
    at0 = lo - first
    at0 *= _VIEW_ANGLES
    at0 += i0
    at1 = at0 + _VIEW_ANGLES
    if last == top and n:
        at1[lo == top] -= _VIEW_ANGLES                # the top level has no level above it: itself
    log_scale = _bilerp_flat(scales, at0, at1, fx, frac).astype(dt, copy=False)
    log_bias = None
    if model == "cook_torrance" or fresnel:
        log_bias = _bilerp_flat(biases, at0, at1, fx, frac).astype(dt, copy=False)
        if no_bias.any():
            log_bias[no_bias[lo - first] | no_bias[np.minimum(lo + 1, top) - first]] = -np.inf
    scale = np.exp(log_scale)
    if fresnel:
        return scale[None, :], np.exp(log_bias)[None, :]
    if model == "cook_torrance":
        return f0.astype(dt, copy=False) * scale + np.exp(log_bias)
    return scale[None, :]


# --------------------------------------------------------------------------
# the pre-filtered maps
# --------------------------------------------------------------------------

_CACHE = OrderedDict()       # key -> array; bounded by CACHE_BYTES
_CACHE_STATS = {"hits": 0, "misses": 0, "bytes": 0, "prefilter_seconds": 0.0}
_CONTENT_KEYS = weakref.WeakKeyDictionary()     # core.Environment -> its image's content hash


def cache_info():
    """A copy of the cache's counters: hits, misses (levels computed), bytes held, entries."""
    with _LOCK:
        return dict(_CACHE_STATS, entries=len(_CACHE))


def clear_cache():
    """Drop every pre-filtered map (the albedo tables, which depend on no environment, stay)."""
    with _LOCK:
        _CACHE.clear()
        _CACHE_STATS.update(hits=0, misses=0, bytes=0, prefilter_seconds=0.0)


def _content_key(env):
    """A hash of the environment's image (shape and bytes), computed once per Environment object."""
    with _LOCK:
        key = _CONTENT_KEYS.get(env)
    if key is None:
        img = np.ascontiguousarray(env.image)
        digest = hashlib.blake2b(img.view(np.uint8).reshape(-1), digest_size=16)
        digest.update(repr((img.shape, str(img.dtype))).encode())
        key = digest.hexdigest()
        with _LOCK:
            _CONTENT_KEYS[env] = key
    return key


def _cached(key, make):
    with _LOCK:
        if key in _CACHE:
            _CACHE.move_to_end(key)
            _CACHE_STATS["hits"] += 1
            return _CACHE[key]
    value = make()
    size = 0 if value is None else value.nbytes
    with _LOCK:
        if key not in _CACHE:
            _CACHE[key] = value
            _CACHE_STATS["bytes"] += size
            _CACHE_STATS["misses"] += 1
            while _CACHE_STATS["bytes"] > CACHE_BYTES and len(_CACHE) > 1:
                _, old = _CACHE.popitem(last=False)
                _CACHE_STATS["bytes"] -= 0 if old is None else old.nbytes
        return _CACHE[key]


def _row_edges(h):
    """-cos(theta) at the row edges of an h-row map (increasing: the solid angle is d(-cos theta) dphi)."""
    e = -np.cos(np.arange(h + 1) * (np.pi / h))
    e[0], e[-1] = -1.0, 1.0
    return e


def _overlap(out_edges, in_edges):
    """M[a, i]: the fraction of output cell a covered by input cell i (both edge lists increasing)."""
    lo = np.maximum(out_edges[:-1, None], in_edges[None, :-1])
    hi = np.minimum(out_edges[1:, None], in_edges[None, 1:])
    return np.maximum(hi - lo, 0.0) / (out_edges[1:] - out_edges[:-1])[:, None]


def _averaged(image, rows):
    """``image`` (H, W, 3) averaged onto rows x 2 rows texels by solid angle (float64): every patch keeps its flux."""
    h, w = image.shape[:2]
    cols = 2 * rows
    if (h, w) == (rows, cols):
        return np.asarray(image, dtype=np.float64)
    r = _overlap(_row_edges(rows), _row_edges(h))
    c = _overlap(np.linspace(0.0, 1.0, cols + 1), np.linspace(0.0, 1.0, w + 1))
    img = np.asarray(image, dtype=np.float64)
    tmp = np.einsum("ai,ijc->ajc", r, img, optimize=True)
    return np.einsum("bj,ajc->abc", c, tmp, optimize=True)


def _grid_rows(env_rows, model, parameter, distribution):
    """The grid of a level, or None where the lobe is narrower than the map's texels (a mirror)."""
    rms, reach = _kernel_shape(model, parameter, distribution)
    cap = min(MAX_ROWS, env_rows)
    want = int(math.ceil(_TEXELS_PER_WIDTH * np.pi / rms / 8.0)) * 8
    rows = max(MIN_ROWS, min(want, cap)) if cap >= MIN_ROWS else cap
    if rms < _MIRROR_TEXELS * np.pi / rows:
        return None, reach
    return rows, reach


def _convolve(image, model, parameter, distribution, reach):
    """The normalised convolution P (H + 1, W, 3) float32 of ``image`` (H, W, 3) float64 with the lobe.

    The output rows are at theta = a pi / H, a = 0 .. H (the poles included,
    so that a lookup near a pole interpolates towards the pole's own value,
    not the ring of the first texel centres); the columns at the texel
    centres' longitudes.  :func:`_corners` reads it.
    """
    h, w = image.shape[:2]
    theta_in = (np.arange(h) + 0.5) * (np.pi / h)
    theta_out = np.arange(h + 1) * (np.pi / h)
    edges = _row_edges(h)
    solid = (edges[1:] - edges[:-1]) * (2.0 * np.pi / w)                   # texel solid angle per row
    spectrum = np.fft.rfft(image * solid[:, None, None], axis=1)            # (H, F, 3)
    dphi = np.cos(np.arange(w) * (2.0 * np.pi / w))
    band = int(math.ceil(reach / (np.pi / h))) + 1
    out = np.zeros((h + 1,) + spectrum.shape[1:], dtype=spectrum.dtype)
    norm = np.zeros(h + 1)
    co, so = np.cos(theta_out), np.sin(theta_out)
    ci, si = np.cos(theta_in), np.sin(theta_in)
    # Input row i = a + d for output row a; d from -band - 1 to band (output nodes sit on texel edges).
    for d in range(-band - 1, band + 1):    # a loop over row offsets within the kernel's reach
        a = np.arange(max(0, -d), min(h + 1, h - d))
        if len(a) == 0:
            continue
        i = a + d
        cos_g = (co[a] * ci[i])[:, None] + (so[a] * si[i])[:, None] * dphi[None, :]
        k = lobe_kernel(model, parameter, np.clip(cos_g, -1.0, 1.0), distribution)      # (n, W)
        kf = np.fft.rfft(k, axis=1)
        out[a] += kf[:, :, None] * spectrum[i]
        norm[a] += kf[:, 0].real * solid[i]
    p = np.fft.irfft(out, n=w, axis=1)
    # C order: the lookups gather rows of its (rows x W, 3) view (a reshape that must not copy)
    return np.ascontiguousarray(p / np.maximum(norm, 1e-300)[:, None, None], dtype=np.float32)


#: Points per block of a lookup: the block's temporaries (a few dozen arrays of its points) stay in
#: the processor's cache and in the allocator's free lists (arrays of 10^5 points and more are
#: mapped from the system afresh each time, and their page faults cost more than the lookup).
#: As large as shading's blocks (``shading.SAMPLES_PER_CHUNK``), so a shading block is one lookup
#: block: each NumPy call of a block releases and takes the GIL, and with the renderer's threads
#: all in short calls every call is a hand-over between the threads (a context switch); halving
#: the calls per point cut the environment's CPU in a two-thread frame by a sixth.
LOOKUP_BLOCK = 1 << 15

_PAIR = np.dtype((np.void, 32))      # a texel of a pair map: two float32 RGB0 records, one gather


class _Arena:
    """Every pre-filtered level of one environment (all models), and the map itself, in one buffer.

    Each map is held as padded RGBA records: float32 (R, G, B, 0), one
    16-byte record per texel, so that a corner of a bilinear lookup is one
    complex128 gather.  A level's nodes (:func:`_convolve`) get one more row
    at the bottom (a copy of the nadir's) and a column on either side (the
    other edge's, so the seam at u = 0 needs no wrap); the map itself gets a
    copy of its first and last rows above and below (the clamp towards the
    poles of :func:`core.environment.bilinear`) and the same columns.  Then
    every lookup is the same four records of a 2 x 2 block at

        x = u W + 1/2,  y = (1 - v) a + b    (record (floor y, floor x) of the padded map)

    a = H, b = 0 for the nodes (H + 1 rows at theta = a pi / H); a = H,
    b = 1/2 for the map itself (rows at the texel centres), the same
    arithmetic, to the bit, as the unpadded lookups with their wraps and
    clamps.

    The lookups read *pair maps* (:func:`_compute_pair`): levels t and t + 1
    on the grid of t + 1, a texel two records (32 bytes, at an even record),
    so that the two levels of a point share one index and a corner is one
    gather.  Because all pair maps live in one buffer, a lookup reads the
    levels of every point with one index, whatever the levels of its
    neighbours: no sort by level, no loop over the levels in use.  The map
    itself (single records) serves the background (:func:`background`).

    Bounded: when adding levels would take it over :data:`CACHE_BYTES`, the
    arena starts afresh with the levels asked for (the others are computed
    again when next needed).
    """

    def __init__(self):
        self.records = np.empty(0, dtype=np.complex128)
        self.used = 0
        self.where = {}         # map key -> (offset, rows, cols of the padded map, a, b)
        self.tables = {}        # (model, distribution) -> per-level lookup tables (see table())

    @property
    def nbytes(self):
        return self.used * 16

    def add(self, key, padded, a, b):
        """Append the padded records (R, C, 4) float32 of map ``key``, or (R, C, 8) of a pair map (at
        an even record: the pairs are read as 32-byte elements); returns the bytes added."""
        depth = padded.shape[2] // 4
        start = self.used + (self.used % 2 if depth == 2 else 0)
        n = padded.shape[0] * padded.shape[1] * depth
        if start + n > len(self.records):
            size = max(2 * len(self.records), start + n, 1 << 12)
            grown = np.empty(size + size % 2, dtype=np.complex128)
            grown[:self.used] = self.records[:self.used]
            self.records = grown        # lookups running on the old buffer keep it (their levels are in it)
        self.records[start:start + n] = _flat(padded)
        self.where[key] = (start, padded.shape[0], padded.shape[1], a, b)
        added = start + n - self.used
        self.used = start + n
        self.tables.clear()
        return added * 16

    def view(self, key):
        """The padded records (R, C, 4) float32 of map ``key``, (R, C, 8) of a pair map (a view)."""
        offset, rows, cols = self.where[key][:3]
        depth = 2 if key[0] == "pair" else 1
        return self.records[offset:offset + rows * cols * depth].view(np.float32).reshape(rows, cols, 4 * depth)

    def table(self, model, distribution, levels, dtype):
        """Per level of the model's ladder (index = level): offset (intp), row stride (intp), W, a, b
        (``dtype``), read by the lookups with one small gather each.  ``levels``: level -> map key of
        the levels a lookup reads (filled in where an earlier lookup's table lacks them; call under
        the module's lock)."""
        pairs = any(k[0] == "pair" for k in levels.values())
        key = (model, distribution, np.dtype(dtype).str, pairs)
        found = self.tables.get(key)
        if found is None:
            top = _MAX_LEVEL[model]
            found = self.tables[key] = (np.zeros(top + 1, dtype=np.intp), np.zeros(top + 1, dtype=np.intp),
                                        *(np.zeros(top + 1, dtype=dtype) for _ in range(3)), set())
        offset, stride, width, a, b, filled = found
        for level, mkey in levels.items():
            if level not in filled:
                off, _rows, cols, aa, bb = self.where[mkey]
                offset[level], stride[level] = (off // 2 if pairs else off), cols
                width[level], a[level], b[level] = cols - 2, aa, bb
                filled.add(level)
        return found[:5]


def _padded(records, nodes):
    """Records (R, W, 4) padded as :class:`_Arena` holds them: (R + 1, W + 2, 4) for a level's nodes,
    (R + 2, W + 2, 4) for the map itself."""
    rows, w = records.shape[:2]
    top = 0 if nodes else 1
    out = np.empty((rows + 1 + top, w + 2, 4), dtype=np.float32)
    out[top:top + rows, 1:w + 1] = records
    if top:
        out[0, 1:w + 1] = records[0]
    out[top + rows, 1:w + 1] = records[-1]
    out[:, 0] = out[:, w]
    out[:, w + 1] = out[:, 1]
    return out


def _records(rgb):
    """``rgb`` (..., 3) as float32 RGBA records (..., 4), alpha 0."""
    out = np.zeros(rgb.shape[:-1] + (4,), dtype=np.float32)
    out[..., :3] = rgb
    return out


def _flat(records):
    """The (rows, W, 4) float32 records as one (rows W,) complex128 array (a view)."""
    return records.reshape(-1, 4).view(np.complex128).reshape(-1)


def _arena(env):
    """The :class:`_Arena` of ``env``'s image content (an entry of the module cache)."""
    key = (_content_key(env), "arena")
    with _LOCK:
        arena = _CACHE.get(key)
        if arena is None:
            arena = _CACHE[key] = _Arena()
        _CACHE.move_to_end(key)
    return key, arena


def _grow(key, added):
    """Count ``added`` bytes of cache entry ``key`` and drop the least recently used others past the bound."""
    _CACHE_STATS["bytes"] += added
    _CACHE.move_to_end(key)
    while _CACHE_STATS["bytes"] > CACHE_BYTES and len(_CACHE) > 1:
        _, old = _CACHE.popitem(last=False)
        _CACHE_STATS["bytes"] -= 0 if old is None else old.nbytes


def _pair_key(model, distribution, level):
    """The arena key of the pair map of levels ``level`` and ``level + 1`` (:func:`_compute_pair`)."""
    return ("pair", model, distribution if model == "cook_torrance" else None, int(level))


def _level_key(env, model, distribution, level):
    """The arena key of a level's map: (model, distribution, level), or "mirror" (the map itself)."""
    return _level_key_of(env.image.shape[0], model, distribution, int(level))


@functools.lru_cache(maxsize=4096)
def _level_key_of(env_rows, model, distribution, level):
    """:func:`_level_key` of a map of ``env_rows`` rows (a function of the map's size alone: every
    lookup block asks it for each level it reads, so it is remembered)."""
    rows, _ = _grid_rows(env_rows, model, level_parameter(model, level), distribution)
    return "mirror" if rows is None else (model, distribution if model == "cook_torrance" else None, level)


def _compute(env, key, memo=None):
    """The padded records and (a, b) of map ``key`` (:func:`_level_key`, :func:`_pair_key`), computed
    (a cache miss).  ``memo``: a dict of the single levels computed so far by the caller (pair maps
    next to each other share a level), filled in."""
    memo = {} if memo is None else memo
    if key in memo:
        return memo[key]
    h = env.image.shape[0]
    if key == "mirror":
        found = _padded(_records(env.image), nodes=False), float(h), 0.5
    elif key[0] == "pair":
        return _compute_pair(env, *key[1:], memo=memo)
    else:
        model, distribution, level = key
        rows, _ = _grid_rows(h, model, level_parameter(model, level), distribution or "beckmann")
        found = _level_on(env, model, distribution, level, rows), float(rows), 0.0
    memo[key] = found
    return found


def _level_on(env, model, distribution, level, rows):
    """Level ``level``'s padded node records (rows + 1, 2 rows + 2, 4) float32, convolved on a grid of
    ``rows`` rows (its own, :func:`_grid_rows`, or a finer one's)."""
    start = time.perf_counter()
    distribution = distribution or "beckmann"
    parameter = level_parameter(model, level)
    reach = _kernel_shape(model, parameter, distribution)[1]
    base_rows = min(MAX_ROWS, env.image.shape[0])
    base = _cached((_content_key(env), "averaged", base_rows), lambda: _averaged(env.image, base_rows))
    source = base if rows == base_rows else _averaged(base, rows)
    padded = _padded(_records(_convolve(source, model, parameter, distribution, reach)), nodes=True)
    with _LOCK:
        _CACHE_STATS["prefilter_seconds"] += time.perf_counter() - start
    return padded


def _compute_pair(env, model, distribution, level, memo=None):
    """Levels ``level`` and ``level + 1`` (the top level twice) on one grid, (R, C, 8) float32 records
    (RGB0 of the lower, RGB0 of the upper level) and (a, b): the upper level's own map, and the lower
    level on its grid (the upper level's lobe is the narrower, its grid the finer or the same).

    Where both levels have the same grid the lower level is its own map; on a finer grid of nodes it
    is convolved there (exact at those nodes, as on its own); where the upper level is the map itself
    (a mirror, texels at their centres) the lower one is read bilinearly at the texel centres."""
    h = env.image.shape[0]
    upper = min(level + 1, _MAX_LEVEL[model])
    lo_key, hi_key = (_level_key_of(h, model, distribution or "beckmann", lv) for lv in (level, upper))
    hi, a, b = _compute(env, hi_key, memo)
    if lo_key == hi_key:
        lo = hi
    elif hi_key == "mirror":
        lo_map, lo_a, lo_b = _compute(env, lo_key, memo)
        w = env.image.shape[1]
        v, u = np.meshgrid(1.0 - (np.arange(h) + 0.5) / h, (np.arange(w) + 0.5) / w, indexing="ij")
        at = _records(_bilinear_records(lo_map, lo_a, lo_b, u.reshape(-1), v.reshape(-1)).reshape(h, w, 3))
        lo = _padded(at, nodes=False)
    else:
        rows = int(a)
        lo_rows = _grid_rows(h, model, level_parameter(model, level), distribution or "beckmann")[0]
        lo = _compute(env, lo_key, memo)[0] if lo_rows == rows else _level_on(env, model, distribution, level, rows)
    return np.concatenate([lo, hi], axis=-1), a, b


def _bilinear_records(padded, a, b, u, v):
    """The padded records (R, C, 4) read bilinearly at (u, v) (N,) float64, as the lookups read them:
    (N, 3) float64."""
    cols = padded.shape[1]
    x = u * (cols - 2) + 0.5
    y = (1.0 - v) * a + b
    c0, r0 = np.floor(x), np.floor(y)
    fx, fy = x - c0, y - r0
    c0, r0 = c0.astype(np.intp), np.minimum(r0.astype(np.intp), padded.shape[0] - 2)
    p = padded[..., :3].astype(np.float64)
    return (p[r0, c0] * ((1 - fx) * (1 - fy))[:, None] + p[r0, c0 + 1] * (fx * (1 - fy))[:, None]
            + p[r0 + 1, c0] * ((1 - fx) * fy)[:, None] + p[r0 + 1, c0 + 1] * (fx * fy)[:, None])


def _pair_ladder(env, model, distribution, first, last, dtype):
    """(the arena's records as (M / 2,) 32-byte pairs, the tables of :meth:`_Arena.table` of the pair
    maps) with the pairs of levels ``first`` .. ``last`` (each with the level above it) in them."""
    pairs = {lv: _pair_key(model, distribution, lv) for lv in range(first, last + 1)}
    return _ensure(env, pairs.values(), lambda arena: (arena.records.view(_PAIR),
                                                       arena.table(model, distribution, pairs, dtype)))


_PENDING = {}      # (arena key, map key) -> threading.Event of a map some thread is computing


def _ensure(env, keys, read):
    """``read(arena)`` (under the module's lock) of ``env``'s arena once the maps ``keys`` are in it,
    computing the missing ones (each a cache miss; the FFTs outside the lock).

    Threads share the work: each computes one missing map no other thread is computing, adds it,
    and takes the next; a thread that finds the rest in progress waits for them.  A thread goes on
    with the map after its last one while that is free, else starts in the middle of the longest
    run of free maps (``keys`` is a ladder of levels, lowest first), so each computes neighbouring
    pairs, which share their levels (``memo``), and the threads' runs meet at a few seams."""
    keys = list(dict.fromkeys(keys))
    memo = {}
    last = None
    while True:
        key, arena = _arena(env)
        with _LOCK:
            missing = [k for k in keys if k not in arena.where]
            if not missing:
                _CACHE_STATS["hits"] += 1
                return read(arena)
            free = [k for k in missing if (key, k) not in _PENDING]
            if free:
                mine = _next_map(keys, missing, free, last)
                last = mine
                done = _PENDING[(key, mine)] = threading.Event()
            else:
                waits = [_PENDING[(key, k)] for k in missing]
        if not free:
            for event in waits:
                event.wait()
            continue
        try:
            padded, a, b = _compute(env, mine, memo)              # outside the lock: the FFTs
            with _LOCK:
                if _CACHE.get(key) is arena and mine not in arena.where:      # else dropped meanwhile: again
                    if arena.nbytes and arena.nbytes + padded.nbytes > CACHE_BYTES:
                        # Over the bound: a fresh arena with the maps asked for (the others computed again later).
                        fresh = _Arena()
                        for k in keys:
                            if k in arena.where:
                                fresh.add(k, arena.view(k), *arena.where[k][3:])
                        _CACHE_STATS["bytes"] -= arena.nbytes
                        _CACHE[key] = arena = fresh
                        _grow(key, arena.nbytes)
                    _grow(key, arena.add(mine, padded, a, b))
                    _CACHE_STATS["misses"] += 1
        finally:
            with _LOCK:
                _PENDING.pop((key, mine), None)
            done.set()


def _next_map(keys, missing, free, last):
    """The map a thread computes next (:func:`_ensure`): the one after ``last`` in ``keys`` if it is
    free, else the middle of the longest run of free maps (the first when none is in progress)."""
    free_set = set(free)
    if last is not None:
        after = keys.index(last) + 1
        if after < len(keys) and keys[after] in free_set:
            return keys[after]
    if len(free) == len(missing):
        return free[0]
    best, run = [], []
    for k in keys:                          # runs of consecutive free maps, in ladder order
        if k in free_set:
            run.append(k)
            if len(run) > len(best):
                best = list(run)
        else:
            run = []
    return best[len(best) // 2]


def _pair_map(env, model, distribution, level):
    """The pair map of ``level`` and ``level + 1`` (:func:`_compute_pair`) as padded records (R, C, 8)
    float32 (:class:`_Arena`), computed once and cached."""
    key = _pair_key(model, distribution, level)
    return _ensure(env, [key], lambda arena: arena.view(key))


_SCRATCH = threading.local()      # per thread: the lookups' largest temporaries, reused block after block


def _scratch(name, shape, dtype):
    """A per-thread buffer of ``shape`` and ``dtype`` for :func:`_lookup_block` (reused: arrays of a
    megabyte, freshly allocated per block, would be mapped from the system, page faults and all)."""
    buffers = getattr(_SCRATCH, "buffers", None)
    if buffers is None:
        buffers = _SCRATCH.buffers = {}
    key = (name, np.dtype(dtype).str)
    found = buffers.get(key)
    size = int(np.prod(shape))
    if found is None or found.size < size:
        found = buffers[key] = np.empty(max(size, 4 * LOOKUP_BLOCK), dtype=dtype)
    return found[:size].reshape(shape)


def _sum_rows(terms, out):
    """out (n,) = terms[0] + terms[1] + ... + terms[-1] of ``terms`` (rows, n), added in that order.

    np.add.reduce along the first axis adds the rows one after the other, each over all n points,
    when the points run along the inner loop; a single column (n = 1) it sums pairwise, in another
    order, so few points take the loop (tests/test_environment_paths.py checks both against it)."""
    if terms.shape[1] >= 8:
        return np.add.reduce(terms, axis=0, out=out)
    np.copyto(out, terms[0])
    for row in terms[1:]:
        out += row
    return out


def _corner_index(u, v, width, a, b, stride, offset, index):
    """The four corners of a bilinear lookup at (u, v) in a padded map of the arena: their flat
    record indices into ``index`` (4, n) (top left, top right, bottom left, bottom right: the
    column u width + 1/2, the row (1 - v) a + b, rows ``stride`` records apart from ``offset``);
    returns the fractions (fx, fy) toward the right and bottom corners.  ``width``, ``a``, ``b``,
    ``stride`` and ``offset`` are the map's (scalars) or each point's (arrays)."""
    x = u * width
    x += 0.5
    c0 = np.floor(x)
    fx = x - c0
    y = (1 - v) * a
    y += b
    r0 = np.floor(y)
    fy = y - r0
    np.multiply(r0.astype(np.intp), stride, out=index[0])
    index[0] += c0.astype(np.intp)
    index[0] += offset
    np.add(index[0], 1, out=index[1])
    np.add(index[0], stride, out=index[2])
    np.add(index[2], 1, out=index[3])
    return fx, fy


def _lookup_block(pairs, table, lo, frac, u, v, out):
    """out (3, n) = levels ``lo`` and ``lo + 1`` (n,) of every point blended by ``frac``: the four
    corners of a bilinear lookup in the pair map of ``lo`` (:func:`_compute_pair`: both levels on one
    grid, one 32-byte gather per corner), each corner's two records weighted by 1 - f and f, summed
    per channel."""
    offset, stride, width, a, b = table
    n = out.shape[1]
    products = _scratch("products", (4, 2, n), out.dtype)
    index = _scratch("index", (4, n), np.intp)
    weights = _scratch("weights", (2, 4, n), out.dtype)
    gathered = _scratch("corners", (4, n), _PAIR)
    constant = lo.shape == (1,)
    o, s, w, aa, bb = (t[lo[0]] if constant else np.take(t, lo) for t in (offset, stride, width, a, b))
    fx, fy = _corner_index(u, v, w, aa, bb, s, o, index)
    gx, gy = 1 - fx, 1 - fy
    upper = weights[1]
    np.multiply(gx, gy, out=upper[0])
    np.multiply(fx, gy, out=upper[1])
    np.multiply(gx, fy, out=upper[2])
    np.multiply(fx, fy, out=upper[3])
    np.multiply(upper, 1 - frac, out=weights[0])
    upper *= frac
    np.take(pairs, index, out=gathered, mode="clip")      # valid by construction; "raise" would buffer
    corners = gathered.view(np.float32).reshape(4, n, 2, 4).transpose(0, 2, 1, 3)   # (corner, level, n, RGB0)
    by_corner = weights.transpose(1, 0, 2)                                           # (corner, level, n)
    terms = products.reshape(8, n)
    for ch in range(3):
        # The eight weighted records of a channel in one product, summed in one reduction along its
        # first axis in order (corner 0 level 0, corner 0 level 1, ...; :func:`_sum_rows`): the same
        # products and sums as a loop over corners and levels, in 2 NumPy calls a channel, not 16.
        np.multiply(corners[..., ch], by_corner, out=products)
        _sum_rows(terms, out[ch])
    return out


def prefiltered_radiance(env, model, level, directions, distribution="beckmann"):
    """P(level, r) x strength of world-space unit ``directions`` (3, N), (3, N) in their dtype.

    ``level`` (N,) or (1,) fractional: the two levels around it blended
    linearly, folded into the corners' weights (eight weighted records per
    point: the four corners of a bilinear lookup in the pair map that holds
    both levels on one grid, times 1 - f and f; :func:`_compute_pair`,
    :class:`_Arena`).  A uniform environment is its colour at every level.
    Blocks of :data:`LOOKUP_BLOCK` points.
    """
    directions = np.asarray(directions)
    dt = directions.dtype if directions.dtype in (np.float32, np.float64) else np.dtype(np.float64)
    n = directions.shape[1]
    if env.is_uniform:
        return np.broadcast_to((env.color * env.strength).astype(dt)[:, None], (3, n)).copy()
    out = np.empty((3, n), dtype=dt)
    if n == 0:
        return out
    level = np.asarray(level)
    t_all = level.reshape(-1) if level.size == 1 else np.broadcast_to(level, (n,))
    first = int(np.floor(t_all.min()))
    last = int(np.floor(t_all.max()))
    pairs, table = _pair_ladder(env, model, distribution, first, last, dt)
    strength = dt.type(env.strength)
    for a in range(0, n, LOOKUP_BLOCK):     # blocks of points, each vectorized
        at = slice(a, min(a + LOOKUP_BLOCK, n))
        d = lat_long.rotate_z(directions[:, at].astype(dt, copy=False), env.rotation_deg)
        u, v = lat_long.direction_to_equirectangular_f32(d) if dt == np.float32 else \
            lat_long.direction_to_equirectangular(d)
        t = t_all if t_all.shape == (1,) else t_all[at]
        whole = np.floor(t)
        lo = whole.astype(np.intp)
        frac = (t - whole).astype(dt, copy=False)       # exact: t - floor(t)
        block = _lookup_block(pairs, table, lo, frac, u, v, out[:, at])
        block *= strength
    return out


def background(env, directions):
    """L(d) x strength of world-space unit ``directions`` (3, N) float64 (camera rays), (3, N) float32.

    :meth:`core.Environment.radiance`'s bilinear lookup (the same u, v in
    float64, the same texels, wraps and clamps) read from the map's float32
    padded records in the arena (:class:`_Arena`, made once per environment
    and kept with its levels): one 16-byte gather per corner, the weights
    and sums in float32.  It differs from the float64 lookup by the
    rounding of the map to float32 and of the sums, a few units in the last
    place of float32 (docs/choices.md, "The background in float32").
    """
    directions = np.asarray(directions, dtype=np.float64)
    n = directions.shape[1]
    if env.is_uniform:
        return np.broadcast_to((env.color * env.strength).astype(np.float32)[:, None], (3, n)).copy()
    records, (offset, _rows, cols, a, b) = _ensure(env, ["mirror"],
                                                   lambda arena: (arena.records, arena.where["mirror"]))
    out = np.empty((3, n), dtype=np.float32)
    u, v = lat_long.direction_to_equirectangular(lat_long.rotate_z(directions, env.rotation_deg))
    index = np.empty((4, n), dtype=np.intp)
    fx, fy = _corner_index(u, v, cols - 2, a, b, cols, offset, index)
    fx, fy = fx.astype(np.float32), fy.astype(np.float32)
    strength = np.float32(env.strength)
    gx, gy = 1 - fx, 1 - fy
    gy *= strength
    fy *= strength
    weights = np.empty((4, n), dtype=np.float32)
    np.multiply(gx, gy, out=weights[0])
    np.multiply(fx, gy, out=weights[1])
    np.multiply(gx, fy, out=weights[2])
    np.multiply(fx, fy, out=weights[3])
    corners = np.take(records, index, mode="clip").view(np.float32).reshape(4, n, 4)     # valid by construction
    products = np.empty((4, n), dtype=np.float32)
    for ch in range(3):                    # a channel's four weighted corners summed in order, as _lookup_block
        np.multiply(corners[:, :, ch], weights, out=products)
        _sum_rows(products, out[ch])
    return out


def view_narrowing(cos_view):
    """The level shift -4 log2(n.v) of a half-vector lobe seen at an angle, (N,) float64.

    A lobe symmetric about n in h (Blinn-Phong's (n.h)^s, Cook-Torrance's D)
    reflects into a lobe about r as wide as before in the plane of incidence
    and narrower by n.v across it (a mirror tilted about an axis in the
    plane of incidence turns the reflected ray by 2 delta cos(theta_v)):
    its solid angle shrinks by n.v.  The lookup takes the level of the
    head-on lobe of that solid angle, width x sqrt(n.v): for both ladders
    (s + 1 ~ 1 / width^2 in steps of 2^(1/4), m ~ width in steps of 2^(1/8))
    that is 4 log2(1 / n.v) levels up.  n.v is taken as at least 1/16.
    """
    return -4.0 * np.log2(np.clip(cos_view, 1.0 / 16.0, 1.0))


def irradiance(env, normals):
    """E(n) (3, N) of unit ``normals`` (3, N) in their dtype: :meth:`core.Environment.irradiance` for float32.

    The same nine-coefficient sum, written out as the polynomial it is (the
    coefficients A_l K_lm L_lm folded once), so a float32 render does not
    convert its normals to float64; clamped at 0 the same way.
    """
    normals = np.asarray(normals)
    if normals.dtype != np.float32:
        return env.irradiance(normals)
    n = normals.shape[1]
    if env.is_uniform:
        return np.broadcast_to((np.pi * env.color * env.strength).astype(np.float32)[:, None], (3, n)).copy()
    folded = (env.sh_coefficients() * (lat_long.SH_BAND_FACTORS * lat_long.SH_NORMALISATION)[:, None]
              ).astype(np.float32)                                                                 # (9, 3)
    x, y, z = lat_long.rotate_z(normals, env.rotation_deg)
    out = np.empty((3, n), dtype=np.float32)
    # In the rotated normals' dtype: float32, or float64 where NumPy 2 promotes the rotation's products.
    dt = np.result_type(x, y, z)
    basis = np.empty((9, n), dtype=dt)                  # 1, y, z, x, xy, yz, 3 z^2 - 1, xz, x^2 - y^2
    basis[0] = 1
    basis[1], basis[2], basis[3] = y, z, x
    np.multiply(x, y, out=basis[4])
    np.multiply(y, z, out=basis[5])
    np.multiply(3 * z, z, out=basis[6])
    basis[6] -= 1
    np.multiply(x, z, out=basis[7])
    np.multiply(x, x, out=basis[8])
    basis[8] -= y * y
    terms = np.empty((9, n), dtype=dt)
    for ch in range(3):                    # a loop over colour channels, vectorized over points
        # f_0 + f_1 y + ... + f_8 (x^2 - y^2): the nine products in one call, summed in order by one
        # reduction along the first axis (f_0 x 1 is f_0), the same sums as the polynomial written out.
        np.multiply(folded[:, ch, None], basis, out=terms)
        if dt == np.float32:
            _sum_rows(terms, out[ch])
        else:
            out[ch] = _sum_rows(terms, np.empty(n, dtype=dt))
    return np.maximum(out, 0, out=out)


# --------------------------------------------------------------------------
# the hook
# --------------------------------------------------------------------------

def environment_specular(model, params, normals, view_dirs, source, distribution="beckmann", points=None):
    """The specular term's light from ``source``: alpha_sp A(n.v) P(r), (3, K) float32.

    The one hook environment mapping and reflection mapping share: the
    renderer calls it for every material whose ``Material.reflection`` is
    not "none", with the sample's (or vertex's, or polygon's) shading normal
    and view direction, in every shading mode.

    Parameters
    ----------
    model : a lighting model of :data:`core.lighting.MODELS`
    params : :class:`core.lighting.SurfaceParams` of K points (alpha_sp,
        shininess or roughness and F0 are read)
    normals, view_dirs : (3, K) float, unit shading normals and unit
        directions to the viewer
    source : what lights the term, one of
        * a :class:`core.Environment`: pre-filtered by the model's lobe at
          the lobe's level (:func:`prefiltered_radiance`, cached);
        * an object with ``prefiltered_radiance(model, level, directions,
          distribution, points)`` -> (3, K): its own pre-filtered lookup
          (``level`` as :func:`level_of` gives it, ``points`` the (3, K)
          positions or None);
        * an object with ``radiance(directions)`` -> (3, K) float (and
          optionally ``radiance(directions, points=points)``, if it takes
          a ``points`` keyword): the radiance arriving along each reflected
          direction, used unfiltered (the lobe's energy A still applies: a
          mirror-like lookup, the cube map's or a traced ray's);
        * a (3, K) array: that radiance, already looked up along r.
    distribution : Cook-Torrance's D, "beckmann" or "gaussian"
    points : (3, K) float, optional, the positions (for sources that need them)

    Returns
    -------
    (3, K) float32: alpha_sp A(param, n.v) P(param, r), r = 2 (n.v) n - v
    (Phong and Blinn-Phong with ``params.specular_grazing``: [F0 (1 - w_bar)
    + specular_grazing w_bar] P, the module docstring);
    0 where n.v <= 0 for Cook-Torrance (its term's own rule).  Not shadowed:
    the environment is infinitely far and the scene does not occlude it
    here (ambient occlusion is out of scope, as for the ambient term).
    """
    nn = np.asarray(normals)
    dt = nn.dtype if nn.dtype in (np.float32, np.float64) else np.dtype(np.float64)
    nn = nn.astype(dt, copy=False)
    vv = np.asarray(view_dirs).astype(dt, copy=False)
    k = nn.shape[1]
    out = np.empty((3, k), dtype=np.float32)
    if isinstance(source, np.ndarray) or k <= LOOKUP_BLOCK:
        return _specular_block(model, params, nn, vv, source, distribution, points, out)
    for a in range(0, k, LOOKUP_BLOCK):     # blocks of points: their temporaries stay small (LOOKUP_BLOCK)
        at = slice(a, min(a + LOOKUP_BLOCK, k))
        _specular_block(model, params.take(at), nn[:, at], vv[:, at], source, distribution,
                        None if points is None else points[:, at], out[:, at])
    return out


def _specular_block(model, params, nn, vv, source, distribution, points, out):
    """:func:`environment_specular` of one block of points, written into ``out`` (3, K) float32."""
    if nn.shape[1] == 0:
        return out
    n_v = nn[0] * vv[0] + nn[1] * vv[1] + nn[2] * vv[2]
    level = level_of(model, params, n_v.dtype)
    if isinstance(source, np.ndarray) or (isinstance(source, Environment) and source.is_uniform):
        # The light is already there, or the same along every r at every level: no lookup to make.
        light = source if isinstance(source, np.ndarray) else \
            prefiltered_radiance(source, model, level, nn, distribution)
        return _weighted(model, params, level, n_v, light, distribution, out)
    r = 2 * n_v * nn - vv
    lookup = level if model == "phong" else np.clip(level + view_narrowing(n_v), 0.0, _MAX_LEVEL[model])
    if isinstance(source, Environment):
        light = prefiltered_radiance(source, model, lookup, r, distribution)
    elif hasattr(source, "prefiltered_radiance"):
        light = source.prefiltered_radiance(model, lookup, r, distribution, points)
    else:
        try:
            light = source.radiance(r, points=points) if points is not None else source.radiance(r)
        except TypeError:
            light = source.radiance(r)
    return _weighted(model, params, level, n_v, light, distribution, out)


def _weighted(model, params, level, n_v, light, distribution, out):
    """out (3, K) float32 = alpha_sp A(level, n.v) ``light`` (0 where n.v <= 0 for Cook-Torrance)."""
    dt = n_v.dtype
    light = np.asarray(light).astype(dt, copy=False)
    alpha_sp = np.asarray(params.specular_for(model)).astype(dt, copy=False)
    grazing = None if model == "cook_torrance" else params.specular_grazing
    if grazing is None:
        weight = alpha_sp * _albedo(model, distribution, level, n_v, np.asarray(params.f0))
    else:                                  # Fresnel on environment light (Material.specular_grazing)
        grazing = np.asarray(grazing).astype(dt, copy=False)
        scale, bias = _albedo(model, distribution, level, n_v, None, fresnel=True)
        weight = np.asarray(params.f0).astype(dt, copy=False) * scale + np.nan_to_num(grazing) * bias
        unset = np.isnan(grazing)
        if np.any(unset):                  # materials without it: the model's own term
            own = alpha_sp * _albedo(model, distribution, level, n_v, None)
            weight = np.where(unset, own, weight)
    np.multiply(weight, light, out=out)            # in the operands' dtype, rounded into float32 out
    if model == "cook_torrance":
        np.copyto(out, 0, where=~(n_v > 0))
    return out
