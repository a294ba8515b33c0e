"""The environment's mathematics: the latitude-longitude map and its irradiance.

Pure functions of arrays, below the scene model (:class:`core.scene.Environment`
holds the validated data and calls these).

The map is Blender's (Cycles' ``direction_to_equirectangular``): a unit
direction d = (x, y, z) of the map's frame has the image coordinates

    u = 1/2 - atan2(y, x) / (2 pi),     v = 1 - acos(z) / pi,

u across the image (0 at its left edge), v up it (1 at the top row, the
zenith +Z).  The image's centre column looks along +X, u = 1/4 along +Y.
Chiaro's image arrays hold rows from the top (row 0 is v = 1), so the pixel
coordinates are x = u W and y = acos(z) / pi H, with texel centres at +0.5.

Irradiance from the map (Ramamoorthi and Hanrahan 2001, "An Efficient
Representation for Irradiance Environment Maps"): the radiance projected on
the nine real spherical harmonics Y_lm of the bands l <= 2,
L_lm = int L(w) Y_lm(w) dw, gives E(n) = sum_lm A_l L_lm Y_lm(n) with the
clamped cosine's band factors A_0 = pi, A_1 = 2 pi / 3, A_2 = pi / 4;
the bands it drops are small because the clamped cosine's A_l fall fast
(their analysis bounds the error for any lighting at a few per cent on
average, under 9 % at worst, the worst being a single directional source;
real maps do far better, and the tests measure it).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "direction_to_equirectangular",
    "direction_to_equirectangular_f32",
    "atan2_f32",
    "texel_directions",
    "bilinear",
    "rotate_z",
    "sh_basis",
    "sh_project",
    "sh_project_constant",
    "sh_irradiance",
    "SH_BAND_FACTORS",
    "SH_NORMALISATION",
]

# Normalisation constants of the real spherical harmonics of bands 0..2, in the
# order (0,0), (1,-1), (1,0), (1,1), (2,-2), (2,-1), (2,0), (2,1), (2,2).
_K = np.array([0.5 * np.sqrt(1.0 / np.pi),
               np.sqrt(3.0 / (4.0 * np.pi)), np.sqrt(3.0 / (4.0 * np.pi)), np.sqrt(3.0 / (4.0 * np.pi)),
               0.5 * np.sqrt(15.0 / np.pi), 0.5 * np.sqrt(15.0 / np.pi), 0.25 * np.sqrt(5.0 / np.pi),
               0.5 * np.sqrt(15.0 / np.pi), 0.25 * np.sqrt(15.0 / np.pi)])
#: K_lm per coefficient: Y_lm = K_lm (1, y, z, x, xy, yz, 3 z^2 - 1, xz, x^2 - y^2).
SH_NORMALISATION = _K
# A_l per coefficient: the convolution of the radiance with max(cos, 0).
SH_BAND_FACTORS = np.array([np.pi] + [2.0 * np.pi / 3.0] * 3 + [np.pi / 4.0] * 5)


def rotate_z(directions, degrees):
    """``directions`` (3, N) turned by ``degrees`` about +Z (counter-clockwise seen from above)."""
    if degrees == 0.0:
        return directions
    c, s = np.cos(np.radians(degrees)), np.sin(np.radians(degrees))
    x, y = directions[0], directions[1]
    return np.stack([c * x - s * y, s * x + c * y, directions[2]])


def direction_to_equirectangular(directions):
    """(u, v) of unit ``directions`` (3, N) of the map's frame, each (N,) in [0, 1] (module docstring)."""
    x, y, z = directions
    u = 0.5 - np.arctan2(y, x) / (2.0 * np.pi)
    v = 1.0 - np.arccos(np.clip(z, -1.0, 1.0)) / np.pi
    return u, v


# atan(a) / a as a polynomial in a^2 on [0, 1], highest power first (a weighted least-squares fit, float32):
# |a P(a^2) - atan(a)| <= 1.2e-7 over [0, 1] in float32 arithmetic, about one unit in the last place.
_ATAN_POLY = np.array([0.0029041962698101997, -0.016285419464111328, 0.04304301366209984, -0.07533961534500122,
                       0.1065479964017868, -0.14207161962985992, 0.1999305784702301, -0.3333309292793274, 1.0],
                      dtype=np.float32)


def atan2_f32(y, x):
    """atan2(y, x) of float32 (N,) arrays by a polynomial, (N,) float32, within 3e-7 of the exact angle.

    The C library's atan2f costs 15-30 ns a point (it has no vector form
    here); the polynomial, a few NumPy passes, about 7: atan of the ratio
    a = min(|x|, |y|) / max(|x|, |y|) in [0, 1], then the octant by
    pi / 2 - a, pi - a and the sign of y (so -0 in y gives -pi behind,
    as atan2 does).  0 where x = y = 0.
    """
    ax, ay = np.abs(x), np.abs(y)
    big = np.maximum(ax, ay)
    a = np.minimum(ax, ay)
    np.divide(a, big, out=a, where=big > 0)
    s = a * a
    p = _ATAN_POLY[0] * s
    for c in _ATAN_POLY[1:-1]:             # Horner's rule, eight passes over the points
        p += c
        p *= s
    p += _ATAN_POLY[-1]
    p *= a
    np.subtract(np.float32(0.5 * np.pi), p, out=p, where=ay > ax)
    np.subtract(np.float32(np.pi), p, out=p, where=np.signbit(x))
    return np.copysign(p, y, out=p)


def direction_to_equirectangular_f32(directions):
    """:func:`direction_to_equirectangular` of float32 unit ``directions`` (3, N), (u, v) float32, with
    :func:`atan2_f32` for the longitude (within 1e-7 of the exact u; the latitude by the C library's
    acos, which is fast).  For the pre-filtered levels' lookups, whose maps are smooth over texels."""
    x, y, z = directions
    u = atan2_f32(y, x)
    u *= np.float32(-0.5 / np.pi)
    u += np.float32(0.5)
    v = np.arccos(np.clip(z, -1, 1))
    v *= np.float32(-1.0 / np.pi)
    v += np.float32(1.0)
    return u, v


def texel_directions(height, width):
    """Unit directions (3, H, W) of the texel centres of an H x W map (row 0 at the top)."""
    theta = (np.arange(height) + 0.5) * (np.pi / height)                  # acos(z) of each row
    phi = np.pi - (np.arange(width) + 0.5) * (2.0 * np.pi / width)        # atan2(y, x) of each column
    s = np.sin(theta)[:, None]
    return np.stack([s * np.cos(phi)[None, :], s * np.sin(phi)[None, :],
                     np.broadcast_to(np.cos(theta)[:, None], (height, width))])


def bilinear(image, u, v):
    """Bilinear lookup of the (H, W, C) ``image`` at (u, v) (N,), (C, N) float64.

    Across the seam (u = 0 = 1) the columns wrap: the map is periodic in
    longitude.  Towards the poles the rows clamp: above the first row's
    centre (and below the last's) the first (last) row is interpolated in u
    alone, so a pole takes the mean of nothing and shows no seam of its own;
    a row does not continue over the pole into the opposite column (that
    would blend two texels a whole hemisphere apart in u for half a texel).
    """
    h, w = image.shape[:2]
    x = u * w - 0.5
    y = (1.0 - v) * h - 0.5
    x0 = np.floor(x)
    y0 = np.floor(y)
    fx, fy = x - x0, y - y0
    c0 = x0.astype(np.int64)
    c0 %= w
    c1 = c0 + 1                                  # (x0 + 1) % w of x0 in [0, w): the one wrap at w
    c1[c1 == w] = 0
    y0i = y0.astype(np.int64)
    r0 = np.clip(y0i, 0, h - 1) * w
    y0i += 1
    r1 = np.clip(y0i, 0, h - 1, out=y0i) * w
    flat = image.reshape(h * w, -1)
    gx, gy = 1.0 - fx, 1.0 - fy
    out = np.empty((flat.shape[1], len(x)), dtype=np.result_type(flat, fx))
    tmp = np.empty(len(x), dtype=out.dtype)
    # Each corner's rows gathered once, then each channel multiplied and summed along the points into
    # the (C, N) output, in place: w00 c00 + w10 c10 + w01 c01 + w11 c11 in this order, as ever.
    corners = ((r0, c0, gx * gy), (r0, c1, fx * gy), (r1, c0, gx * fy), (r1, c1, fx * fy))
    for k, (rows, cols, weight) in enumerate(corners):      # four corners x C channels, each over the points
        g = np.take(flat, rows + cols, axis=0)
        for ch in range(flat.shape[1]):
            if k == 0:
                np.multiply(g[:, ch], weight, out=out[ch])
            else:
                np.multiply(g[:, ch], weight, out=tmp)
                out[ch] += tmp
    return out


def sh_basis(directions):
    """The nine real spherical harmonics Y_lm at unit ``directions`` (3, N), (9, N) float64."""
    x, y, z = (np.asarray(c, dtype=np.float64) for c in directions)
    poly = np.stack([np.ones_like(x), y, z, x, x * y, y * z, 3.0 * z * z - 1.0, x * z, x * x - y * y])
    return _K[:, None] * poly


def sh_project_constant(radiance):
    """The coefficients (9, 3) of a uniform radiance (3,): L_00 = sqrt(4 pi) L, the rest 0."""
    out = np.zeros((9, 3))
    out[0] = np.asarray(radiance, dtype=np.float64) * (4.0 * np.pi * _K[0])
    return out


def _sin_of(mu):
    """sin(theta) of mu = cos(theta), theta in [0, pi]."""
    return np.sqrt(np.maximum(1.0 - mu * mu, 0.0))


def sh_project(image):
    """The coefficients L_lm (9, C) of the (H, W, C) latitude-longitude map, float64.

    The map is taken as what its texels say: a radiance constant over each
    texel's patch of the sphere (theta in [i, i + 1] pi / H, u in [j, j + 1] / W).
    Every basis function is a product of a function of mu = cos(theta) and
    one of phi (sin(theta) = sqrt(1 - mu^2)), so its integral over a patch is
    exact in closed form, a row factor times a column factor: a uniform map
    projects onto L_00 alone, to float rounding, and the solid angles sum to
    4 pi exactly.  Cost O(9 H W C); no loop per texel.
    """
    h, w = image.shape[:2]
    mu = np.cos(np.arange(h + 1) * (np.pi / h))
    mu[0], mu[-1] = 1.0, -1.0
    mu0, mu1 = mu[:-1], mu[1:]                                   # mu0 > mu1 along each row

    def span(f):                                                  # int_{mu1}^{mu0} f'(mu) dmu per row
        return f(mu0) - f(mu1)

    r_one = mu0 - mu1
    r_s = span(lambda m: 0.5 * (m * _sin_of(m) + np.arcsin(m)))       # int sin(theta)
    r_mu = span(lambda m: 0.5 * m * m)                           # int cos(theta)
    r_s2 = span(lambda m: m - m ** 3 / 3.0)                      # int sin^2
    r_smu = span(lambda m: -(_sin_of(m) ** 3) / 3.0)                   # int sin cos
    r_3mu2 = span(lambda m: m ** 3 - m)                          # int 3 cos^2 - 1
    phi = np.pi - np.arange(w + 1) * (2.0 * np.pi / w)
    pa, pb = phi[:-1], phi[1:]                                    # pa > pb along each column
    c_one = pa - pb
    c_sin = np.cos(pb) - np.cos(pa)
    c_cos = np.sin(pa) - np.sin(pb)
    c_sincos = 0.5 * (np.sin(pa) ** 2 - np.sin(pb) ** 2)
    c_cos2 = 0.5 * (np.sin(2.0 * pa) - np.sin(2.0 * pb))
    factors = [(r_one, c_one), (r_s, c_sin), (r_mu, c_one), (r_s, c_cos), (r_s2, c_sincos),
               (r_smu, c_sin), (r_3mu2, c_one), (r_smu, c_cos), (r_s2, c_cos2)]
    img = np.asarray(image, dtype=np.float64)
    out = np.empty((9, img.shape[2]))
    for k, (rows, cols) in enumerate(factors):                   # nine matrix products, not a texel loop
        out[k] = _K[k] * np.einsum("i,ijc,j->c", rows, img, cols, optimize=True)
    return out


def sh_irradiance(coefficients, normals):
    """E(n) = sum_lm A_l L_lm Y_lm(n), (C, N) float64, of unit ``normals`` (3, N) of the map's frame.

    E can dip below 0 where the truncated series rings (a small bright
    source on a dark map, on the side facing away); it is clamped at 0, as
    a negative irradiance has no meaning.
    """
    y = sh_basis(normals)                                        # (9, N)
    e = (coefficients * SH_BAND_FACTORS[:, None]).T @ y          # (C, N)
    return np.maximum(e, 0.0)
