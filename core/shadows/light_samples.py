"""Points on a light with a size: the sample patterns of soft shadows.

A soft shadow's S(p, l) is the visible fraction of the light seen from p
(:mod:`core.shadows.raytrace`).  This module chooses where on the light the
shadow rays of one sample go, for every light with a size:

- :class:`core.AreaLight`: points stratified over its area (square and
  rectangle: the unit square mapped linearly; disk and ellipse: Shirley and
  Chiu's concentric map, which keeps the strata compact);
- a point or spot light of ``radius`` r > 0 (a sphere): directions uniform
  in the solid angle of the cone the sphere subtends from p (half-angle
  asin(r / d)), i.e. over the sphere's visible cap;
- a sun of ``angle_deg`` > 0: directions uniform in the solid angle of the
  cone of half-angle angle / 2 around the direction to the sun.

The pattern
-----------
The same N points of the unit square serve every sample: a rank-1 lattice
(Fibonacci's), u_i = ((i + 1/2) / N, frac(i / phi)), which puts one point in
each of N strata along the first axis and leaves no gap wider than 1.7 / N
along the second (the golden ratio's three-gap property), for any N.
Each sample shifts the whole pattern by its own offset modulo 1
(Cranley-Patterson rotation), the offset a hash of the sample's index, the
light's name and the seed: the estimate is unbiased per sample and
neighbouring pixels get independent patterns, so a few rays give fine
noise rather than the bands of a fixed pattern.  Everything is a pure
function of (sample index, light name, seed, N): renders are deterministic,
and another seed gives another, equally valid, noise.

The weights
-----------
Each ray carries the weight of the light it stands for in the irradiance at
p: cos(theta_p)+ for the cone samples (they are uniform in solid angle), and
cos(theta_p)+ cos(theta_l)+ / r^2 for the area samples (uniform in area).
S = sum w V / sum w is the fraction of the light's irradiance that arrives,
so S times the unshadowed lighting is the shadowed irradiance, as a path
tracer would see it.
"""

from __future__ import annotations

import math
import zlib

import numpy as np

from ..scene import AreaLight, DirectionalLight

__all__ = ["lattice", "rotations", "unit_square_points", "area_points", "cone_directions", "cone_rays32", "is_soft"]

_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0     # 1 / phi


def is_soft(light):
    """True for a light with a size (an area light, a radius, a sun's angle): more than one shadow ray."""
    return not light.is_hard


def lattice(n):
    """The N points of the pattern in [0, 1)^2, (2, N) float64 rows (module docstring)."""
    i = np.arange(n, dtype=np.float64)
    return np.stack([(i + 0.5) / n, np.mod(i * _GOLDEN, 1.0)])


def _hash32(x):
    """A 32-bit integer hash (Wellons' lowbias32) of uint32 ``x``, vectorized."""
    x = x.astype(np.uint32, copy=True)
    x ^= x >> np.uint32(16)
    x *= np.uint32(0x7FEB352D)
    x ^= x >> np.uint32(15)
    x *= np.uint32(0x846CA68B)
    x ^= x >> np.uint32(16)
    return x


def rotations(sample_ids, light, seed):
    """The Cranley-Patterson offsets of the given samples, (2, K) float64 in [0, 1).

    ``sample_ids`` (K,) int: the samples' indices among the covered samples
    (stable per pixel); ``light``: its name salts the hash; ``seed``: int.
    """
    salt = (zlib.crc32(light.name.encode("utf-8")) ^ (int(seed) * 0x9E3779B1)) & 0xFFFFFFFF
    with np.errstate(over="ignore"):
        base = (np.asarray(sample_ids, dtype=np.int64) & 0x7FFFFFFF).astype(np.uint32) * np.uint32(2)
        base = base ^ np.uint32(salt)
        h0 = _hash32(base)
        h1 = _hash32(base ^ np.uint32(0x68E31DA4) + np.uint32(1))
    return np.stack([h0, h1]).astype(np.float64) * (1.0 / 4294967296.0)


def unit_square_points(pattern, offsets):
    """The rotated pattern of every sample, (2, K, N) in [0, 1) (the inputs' dtype): frac(pattern + offset)."""
    u = pattern[:, None, :] + offsets[:, :, None]
    return u - np.floor(u)


def _concentric(u0, u1):
    """Shirley and Chiu's concentric map of [0, 1)^2 onto the unit disk: (x, y), each u0's shape."""
    a, b = 2.0 * u0 - 1.0, 2.0 * u1 - 1.0
    first = np.abs(a) > np.abs(b)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.where(first, a, b)
        phi = np.where(first, (math.pi / 4.0) * (b / a), math.pi / 2.0 - (math.pi / 4.0) * (a / b))
    phi = np.where(r == 0, 0.0, phi)
    return r * np.cos(phi), r * np.sin(phi)


def area_points(light: AreaLight, u):
    """World-space points on an area light for unit-square points ``u`` (2, ...), as (3, ...) rows."""
    hx, hy = 0.5 * light.size, 0.5 * light.size_y
    if light.shape in ("square", "rectangle"):
        x, y = (2.0 * u[0] - 1.0) * hx, (2.0 * u[1] - 1.0) * hy
    else:
        x, y = _concentric(u[0], u[1])
        x, y = x * hx, y * hy
    c, ax, ay = (np.asarray(a, dtype=np.float64) for a in (light.position, light.axis_x, light.axis_y))
    shape = (3,) + (1,) * x.ndim
    return c.reshape(shape) + x * ax.reshape(shape) + y * ay.reshape(shape)


def _frame(w):
    """Two unit rows t, b (3, ...) with (t, b, w) orthonormal, for unit rows w (3, ...)
    (Duff et al. 2017, branchless)."""
    sign = np.where(w[2] >= 0, 1.0, -1.0)
    a = -1.0 / (sign + w[2])
    b = w[0] * w[1] * a
    t = np.stack([1.0 + sign * w[0] * w[0] * a, sign * b, -sign * w[0]])
    s = np.stack([b, sign + w[1] * w[1] * a, -w[1]])
    return t, s


def cone_directions(axis, cos_max, u):
    """Unit directions uniform in the solid angle of a cone, (3, K, N).

    axis : (3, K) unit rows (one cone per sample); cos_max : (K,) the cosine
    of each cone's half-angle; u : (2, K, N) unit-square points.
    cos(theta) = 1 - u0 (1 - cos_max), phi = 2 pi u1.
    """
    cos = 1.0 - u[0] * (1.0 - cos_max[:, None])
    sin = np.sqrt(np.maximum(1.0 - cos * cos, 0.0))
    phi = 2.0 * math.pi * u[1]
    t, b = _frame(axis)
    x, y = sin * np.cos(phi), sin * np.sin(phi)
    return x * t[:, :, None] + y * b[:, :, None] + cos * axis[:, :, None]


def cone_rays32(axis, one_minus_cos_max, u):
    """:func:`cone_directions` in float32, for rays that go to Embree as float32 anyway.

    axis : (3, K) float64 unit rows; one_minus_cos_max : (K,) float64, 1 - cos of
    each cone's half-angle (computed without cancellation by the caller);
    u : (2, K, N) unit-square points (float32 or float64).  Returns (directions (3, K, N),
    cos theta (K, N), sin^2 theta (K, N)) float32.  With a = u0 (1 - cos_max),
    cos = 1 - a and sin^2 = a (2 - a), which keeps narrow cones (a small sun, a
    small sphere far away) exact to float32 where 1 - cos^2 would cancel.  The
    directions differ from the float64 ones rounded to float32 by a few units
    of float32's last place.
    """
    f32 = np.float32
    a = np.asarray(u[0], dtype=f32) * one_minus_cos_max.astype(f32)[:, None]
    cos = 1.0 - a
    sin2 = a * (2.0 - a)
    sin = np.sqrt(sin2)
    phi = u[1].astype(f32)                  # a copy, scaled in place
    phi *= f32(2.0 * math.pi)
    x, y = np.cos(phi), np.sin(phi)
    x *= sin
    y *= sin
    t, b = _frame(axis)
    d = np.empty((3,) + cos.shape, dtype=f32)
    for j in range(3):
        np.multiply(x, t[j].astype(f32)[:, None], out=d[j])
        d[j] += y * b[j].astype(f32)[:, None]
        d[j] += cos * axis[j].astype(f32)[:, None]
    return d, cos, sin2


def sun_cos_max(light: DirectionalLight):
    """cos of the half-angle of a sun's cone (its angular diameter / 2)."""
    return math.cos(math.radians(0.5 * light.angle_deg))
