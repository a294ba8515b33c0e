"""Image textures: texels, a mip pyramid, filtered lookups, UV derivatives, normal maps.

A :class:`Texture` holds an image of C = 1, 3 or 4 channels as float32
*linear* values.  Colour images given sRGB-encoded are decoded once, at
construction, with :func:`core.image.srgb_decode` (the one sRGB curve of
the project); data images (roughness, metallic, normal maps) are "linear"
or "non-color" and kept as given.  A fourth channel is straight alpha.

Conventions are Blender's:

* UV (0, 0) is the bottom-left corner of the image and (1, 1) the top-right;
  texel (i, j) of an image stored top row first (as files are read) has its
  centre at u = (i + 0.5) / W, v = 1 - (j + 0.5) / H.
* Wrap modes are the Image Texture node's extensions: ``"repeat"`` (periodic),
  ``"extend"`` (clamp to the edge texel) and ``"clip"`` (every texel outside
  the image reads transparent black, so a bilinear lookup fades to 0 over the
  half texel along the border).
* Filters: ``"closest"`` (GL_NEAREST: the texel containing the point, level 0),
  ``"bilinear"`` (GL_LINEAR: the 2 x 2 nearest texel centres weighted by
  distance, level 0; Cycles' "Linear") and ``"trilinear"`` (GL_LINEAR_MIPMAP_LINEAR:
  bilinear on the two mip levels nearest to the level of detail, blended).

Choices, named:

* **Mip pyramid**: level sizes halve and round down (OpenGL: floor(n / 2),
  at least 1), down to 1 x 1.  Each texel of the next level is the
  area-weighted box average of the footprint it covers: for an even size
  that is the 2 x 2 box; along an odd axis the footprint is 2 + 1/m texels
  wide and spans 3 texels, weighted by their overlap, so no texel is dropped
  and every level keeps the image's mean exactly.  Built once per texture,
  on first use, and cached on it.
* **Alpha**: filtering (pyramid and lookups) works on colour premultiplied by
  alpha, so fully transparent texels do not bleed their colour into their
  neighbours; a lookup returns straight colour again (divided by the
  filtered alpha, 0 where that is 0).
* **Level of detail** (OpenGL 4.6 spec, section 8.14.1, without bias or
  anisotropy): with the screen-space UV derivatives scaled to level-0
  texels, rho = max(|d(u, v)/dx|, |d(u, v)/dy|) (Euclidean lengths) and
  lambda = log2(rho), clamped to [0, levels - 1].  lambda <= 0 is
  magnification: bilinear on level 0.  Without derivatives, lambda = 0.
  The derivatives are analytic, per sample (:func:`uv_derivatives`), where
  a GPU takes finite differences over a 2 x 2 quad of fragments: the same
  to first order inside a triangle, and defined at its edges too.  With
  supersampling they are per sample step, so each sample filters its own
  footprint before the box filter averages the pixel.

Everything per sample is vectorized; lookups run in blocks of
:data:`SAMPLES_PER_CHUNK` samples (about 30 float64 temporaries of that
length: ~16 MB).
"""

from __future__ import annotations

import copy
import math
import os

import numpy as np

from . import image as image_io
from . import raster
from .validate import SceneError, _array
from .visibility import triangle_planes

__all__ = [
    "COLORSPACES",
    "WRAPS",
    "FILTERS",
    "Texture",
    "uv_transform_from_mapping",
    "uv_derivatives",
    "surface_uv_derivatives",
    "tangent_frames",
    "perturb_normal",
]

COLORSPACES = ("sRGB", "linear", "non-color")
WRAPS = ("repeat", "extend", "clip")
FILTERS = ("closest", "bilinear", "trilinear")

SAMPLES_PER_CHUNK = 1 << 16


def _choice(field, value, allowed):
    if value not in allowed:
        raise SceneError(f"{field}: must be one of {', '.join(map(repr, allowed))}; got {value!r}")
    return value


def _image_array(field, value):
    """``value`` as a (H, W, C) float64 array of values in natural units (uint8 -> / 255)."""
    try:
        raw = np.asarray(value)
    except Exception as exc:  # ragged lists and the like
        raise SceneError(f"{field}: cannot be read as an array ({exc})") from None
    if raw.dtype == np.uint8 or raw.dtype == np.uint16:
        arr = raw.astype(np.float64) / float(np.iinfo(raw.dtype).max)
    elif raw.dtype.kind == "f":
        arr = raw.astype(np.float64)
    else:
        raise SceneError(
            f"{field}: must be a float array (or uint8 / uint16 for 8- and 16-bit images), got dtype {raw.dtype}")
    if arr.ndim == 2:
        arr = arr[:, :, None]
    if arr.ndim != 3 or arr.shape[2] not in (1, 3, 4):
        raise SceneError(f"{field}: expected shape (H, W) or (H, W, C) with C = 1, 3 or 4, got {raw.shape}")
    if arr.shape[0] == 0 or arr.shape[1] == 0:
        raise SceneError(f"{field}: the image is empty (shape {raw.shape}); give at least one texel")
    if not np.all(np.isfinite(arr)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise SceneError(f"{field}: holds NaN or inf at texel (row, column, channel) {bad}; every value must be finite")
    return arr


class Texture:
    """An image texture.

    Parameters
    ----------
    image : (H, W) or (H, W, C) array, C = 1, 3 or 4
        Texels, top row first (as :func:`core.image.read_image` returns them).
        Float values, or uint8 / uint16 (divided by 255 / 65535).  Channel 4
        is straight (unassociated) alpha in [0, 1].
    colorspace : "sRGB", "linear" or "non-color"
        How the colour channels are encoded.  "sRGB" values must lie in
        [0, 1] and are decoded to linear once, here; "linear" and "non-color"
        (data: roughness, metallic, normal maps) are kept as given.  Alpha is
        never decoded.
    wrap : "repeat", "extend" or "clip"
    filter : "closest", "bilinear" or "trilinear"
    name : str
    uv_transform : (2, 3) float, optional
        An affine map applied to the UVs (and their derivatives) before the
        lookup: (u', v') = A (u, v) + t with A = ``[:, :2]``, t = ``[:, 2]``;
        Blender's Mapping node (:func:`uv_transform_from_mapping`).  None is
        the identity.

    Attributes
    ----------
    texels : (H, W, C) float32, read-only
        Linear values, straight alpha.
    width, height, channels : int
    """

    def __init__(self, image, colorspace="sRGB", wrap="repeat", filter="trilinear", name="texture",
                 uv_transform=None):
        self.name = str(name)
        f = f"Texture {self.name!r}"
        self.uv_transform = None if uv_transform is None else _array(f"{f}.uv_transform", uv_transform, (2, 3))
        self.colorspace = _choice(f"{f}.colorspace", colorspace, COLORSPACES)
        self.wrap = _choice(f"{f}.wrap", wrap, WRAPS)
        self.filter = _choice(f"{f}.filter", filter, FILTERS)
        arr = _image_array(f"{f}.image", image)
        c = arr.shape[2]
        colour = arr[:, :, :3] if c >= 3 else arr
        if c == 4:
            alpha = arr[:, :, 3]
            if alpha.min() < 0.0 or alpha.max() > 1.0:
                raise SceneError(f"{f}.image: alpha (channel 4) must lie in [0, 1], got "
                                 f"[{alpha.min():.6g}, {alpha.max():.6g}]")
        if self.colorspace == "sRGB":
            if colour.min() < 0.0 or colour.max() > 1.0:
                raise SceneError(
                    f"{f}.image: sRGB-encoded values must lie in [0, 1], got [{colour.min():.6g}, "
                    f"{colour.max():.6g}]; give linear data with colorspace='linear'")
            colour = image_io.srgb_decode(colour)
        texels = np.empty(arr.shape, dtype=np.float32)
        texels[:, :, :colour.shape[2]] = colour
        if c == 4:
            texels[:, :, 3] = arr[:, :, 3]
        texels.setflags(write=False)
        self.texels = texels
        self.height, self.width, self.channels = texels.shape
        self._cache = {}      # the packed pyramid; shared with with_uv_transform()'s views

    @classmethod
    def from_file(cls, path, colorspace=None, wrap="repeat", filter="trilinear", name=None):
        """A texture read with :func:`core.image.read_image` (PNG, or EXR with OpenImageIO).

        ``colorspace`` None takes the file's own: sRGB for PNG, linear for
        EXR.  "non-color" or "linear" on a PNG gives the stored values
        themselves (read_image decodes PNG colour; it is re-encoded here with
        :func:`core.image.srgb_encode`, its exact inverse, to float32
        precision).  "sRGB" on an EXR decodes its stored values.  The EXR's
        premultiplied colour is made straight.  Grey files arrive as three
        equal channels.
        """
        path = os.fspath(path)
        ext = os.path.splitext(path)[1].lower()
        png = ext == ".png"
        label = os.path.basename(path) if name is None else name
        if colorspace is None:
            colorspace = "sRGB" if png else "linear"
        _choice(f"Texture {label!r}.colorspace", colorspace, COLORSPACES)
        rgb, alpha = image_io.read_image(path)       # PNG colour arrives decoded, EXR as stored
        rgb = rgb.astype(np.float64)
        if not png and alpha is not None:            # EXR colour is premultiplied by alpha
            a = alpha.astype(np.float64)[..., None]
            rgb = np.where(a > 0, rgb / np.where(a > 0, a, 1.0), 0.0)
        if png and colorspace != "sRGB":
            rgb = image_io.srgb_encode(rgb)          # the stored (data) values
        elif not png and colorspace == "sRGB":
            rgb = image_io.srgb_decode(rgb)          # an EXR holding sRGB-encoded values
        data = rgb if alpha is None else np.concatenate([rgb, alpha[..., None].astype(np.float64)], axis=2)
        return cls.from_linear(data, colorspace=colorspace, wrap=wrap, filter=filter, name=label)

    def with_uv_transform(self, uv_transform):
        """This texture seen through another UV transform (None: the identity).  The texels
        and the mip pyramid are shared, so one image used by several nodes is filtered once."""
        view = copy.copy(self)
        f = f"Texture {self.name!r}.uv_transform"
        view.uv_transform = None if uv_transform is None else _array(f, uv_transform, (2, 3))
        return view

    def viewed(self, wrap=None, filter=None, uv_transform=None, name=None):
        """This texture with another wrap mode, filter, UV transform or name (None keeps the
        wrap, filter and name; ``uv_transform`` None is the identity).  The texels and the mip
        pyramid are shared: one image used by several nodes is decoded and filtered once."""
        view = self.with_uv_transform(uv_transform)
        if name is not None:
            view.name = str(name)
        f = f"Texture {view.name!r}"
        if wrap is not None:
            view.wrap = _choice(f"{f}.wrap", wrap, WRAPS)
        if filter is not None:
            view.filter = _choice(f"{f}.filter", filter, FILTERS)
        return view

    @classmethod
    def from_linear(cls, texels, colorspace="linear", wrap="repeat", filter="trilinear", name="texture",
                    uv_transform=None):
        """A texture from texels that are linear already (a file's decoded colour, a saved
        scene's ``texels``); ``colorspace`` only records how the source was encoded."""
        f = f"Texture {name!r}.colorspace"
        texture = cls(texels, colorspace="linear", wrap=wrap, filter=filter, name=name, uv_transform=uv_transform)
        texture.colorspace = _choice(f, colorspace, COLORSPACES)
        return texture

    def without_alpha(self):
        """This texture's colour channels alone (a 4-channel texture's RGB; others as they are),
        with the same wrap, filter, UV transform and name; the RGB texels are made once per image."""
        if self.channels != 4:
            return self
        base = self._cache.get("without_alpha")
        if base is None:
            base = self._cache["without_alpha"] = Texture.from_linear(self.texels[..., :3], colorspace=self.colorspace,
                                                                      name=self.name)
        return base.viewed(wrap=self.wrap, filter=self.filter, uv_transform=self.uv_transform, name=self.name)

    def partial_coverage(self):
        """The fraction of texels whose coverage (the alpha channel; the grey value without one,
        Rec. 709 luminance of RGB) lies strictly between 0 and 1, beyond one 8-bit step (cached):
        what an alpha test cuts where a renderer with alpha blending would blend."""
        frac = self._cache.get("partial_coverage")
        if frac is None:
            t = self.texels
            a = t[..., 3] if self.channels == 4 else (t[..., 0] if self.channels == 1 else
                                                      t[..., :3] @ np.array([0.2126, 0.7152, 0.0722], np.float32))
            frac = self._cache["partial_coverage"] = float(np.mean((a > 1.0 / 255) & (a < 1.0 - 1.0 / 255)))
        return frac

    def __repr__(self):
        return (f"Texture({self.name!r}, {self.width}x{self.height}x{self.channels}, {self.colorspace}, "
                f"{self.wrap}, {self.filter})")

    # -- the mip pyramid ------------------------------------------------------
    @property
    def level_count(self):
        """1 + floor(log2(max(W, H))): the pyramid's levels down to 1 x 1."""
        return max(self.width, self.height).bit_length()

    def mip_levels(self):
        """The pyramid, level 0 first: list of read-only (h, w, C) float32 views, colour
        premultiplied by alpha for a 4-channel texture (built once, cached)."""
        data = self._pyramid_data(all_levels=True)
        views = []
        for (w, h), off in zip(data["sizes"], data["offsets"]):
            views.append(data["packed"][:, off:off + w * h].T.reshape(h, w, self.channels))
        return views

    def _pyramid_data(self, all_levels=None):
        """The levels packed into one buffer per channel: (C, sum h w) float32 with each
        level's offset and (width, height).  One buffer lets each sample read its own
        level with one gather, whatever level its neighbours need.  Closest and
        bilinear textures pack level 0 alone until the pyramid is asked for."""
        if all_levels is None:
            all_levels = self.filter == "trilinear"
        have = self._cache.get("pyramid")
        if have is None or (all_levels and len(have["sizes"]) < self.level_count):
            level = self.texels.astype(np.float64)
            if self.channels == 4:
                level[:, :, :3] *= level[:, :, 3:4]
            levels = [level]
            while all_levels and (levels[-1].shape[0] > 1 or levels[-1].shape[1] > 1):
                levels.append(_halve(_halve(levels[-1], 0), 1))
            sizes = np.array([(lvl.shape[1], lvl.shape[0]) for lvl in levels], dtype=np.int64)   # (w, h)
            counts = sizes[:, 0] * sizes[:, 1]
            offsets = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
            packed = np.concatenate([lvl.reshape(-1, self.channels) for lvl in levels]).T.astype(np.float32)
            packed = np.ascontiguousarray(packed)
            packed.setflags(write=False)
            self._cache["pyramid"] = dict(packed=packed, sizes=sizes, offsets=offsets)
        return self._cache["pyramid"]

    # -- lookups ----------------------------------------------------------------
    def level_of_detail(self, duv_dx, duv_dy):
        """lambda per sample, (K,) float64, clamped to [0, level_count - 1] (see the module docstring).

        duv_dx, duv_dy : (2, K) float, the UV change per pixel step in x and in y.
        """
        top = float(max(self.width, self.height).bit_length() - 1)   # levels - 1
        dx = np.asarray(duv_dx, dtype=np.float64)
        dy = np.asarray(duv_dy, dtype=np.float64)
        w, h = float(self.width), float(self.height)
        rho2 = np.maximum((dx[0] * w) ** 2 + (dx[1] * h) ** 2, (dy[0] * w) ** 2 + (dy[1] * h) ** 2)
        rho2 = np.nan_to_num(rho2, nan=np.inf)   # a broken derivative takes the coarsest level
        with np.errstate(divide="ignore"):
            lam = 0.5 * np.log2(rho2)            # log2(rho) = log2(rho^2) / 2
        return np.clip(lam, 0.0, top)

    def sample(self, uv, duv_dx=None, duv_dy=None):
        """Filtered texture values at ``uv``.

        Parameters
        ----------
        uv : (2, K) float64
            Texture coordinates as rows (u, v), Blender's convention, before
            the texture's ``uv_transform``.
        duv_dx, duv_dy : (2, K) float, optional
            d(u, v) per pixel step along the image's x and y (any sign
            convention: only lengths count).  Used by "trilinear" only, to
            choose the mip level; without them level 0 is used.

        Returns
        -------
        (C, K) float32
            Linear values, straight alpha in row 3 of a 4-channel texture.
        """
        uv = np.asarray(uv, dtype=np.float64)
        if uv.ndim != 2 or uv.shape[0] != 2:
            raise SceneError(f"Texture {self.name!r}.sample: uv must have shape (2, K), got {uv.shape}")
        if not np.all(np.isfinite(uv)):
            raise SceneError(f"Texture {self.name!r}.sample: uv holds NaN or inf; every coordinate must be finite")
        k = uv.shape[1]
        use_lod = self.filter == "trilinear" and (duv_dx is not None or duv_dy is not None)
        if use_lod:
            zero = np.zeros((2, k))
            dx = zero if duv_dx is None else np.asarray(duv_dx, dtype=np.float64)
            dy = zero if duv_dy is None else np.asarray(duv_dy, dtype=np.float64)
            for field, d in (("duv_dx", dx), ("duv_dy", dy)):
                if d.shape != (2, k):
                    raise SceneError(f"Texture {self.name!r}.sample: {field} must have shape (2, {k}) like uv, "
                                     f"got {d.shape}")
        if self.uv_transform is not None:
            a = self.uv_transform[:, :2]
            uv = a @ uv + self.uv_transform[:, 2:3]
            if use_lod:                       # derivatives transform by the linear part
                dx, dy = a @ dx, a @ dy
        data = self._pyramid_data()
        out = np.empty((self.channels, k), dtype=np.float32)
        for a in range(0, k, SAMPLES_PER_CHUNK):
            sl = slice(a, min(a + SAMPLES_PER_CHUNK, k))
            u, v = uv[0, sl], uv[1, sl]
            if self.filter == "closest":
                res = self._closest(data, u, v)
            elif not use_lod:
                res = self._bilinear(data, 0, u, v)
            else:
                lam = self.level_of_detail(dx[:, sl], dy[:, sl])
                d1 = np.floor(lam).astype(np.int64)
                frac = lam - d1
                d2 = np.minimum(d1 + 1, len(data["sizes"]) - 1)
                res = self._bilinear(data, d1, u, v)
                blend = frac > 0.0
                if np.any(blend):
                    idx = np.flatnonzero(blend)
                    upper = self._bilinear(data, d2[idx], u[idx], v[idx])
                    res[:, idx] += (upper - res[:, idx]) * frac[idx]
            out[:, sl] = _unpremultiply(res) if self.channels == 4 else res
        return out

    def _wrap(self, i, n):
        """Integer texel indices -> (index inside [0, n), valid mask or None)."""
        if self.wrap == "repeat":
            return np.mod(i, n), None
        if self.wrap == "extend":
            return np.clip(i, 0, n - 1), None
        valid = (i >= 0) & (i < n)
        return np.clip(i, 0, n - 1), valid

    def _closest(self, data, u, v):
        w, h = data["sizes"][0]
        x, xv = self._wrap(np.floor(u * w).astype(np.int64), w)
        y, yv = self._wrap(np.floor((1.0 - v) * h).astype(np.int64), h)
        idx = y * w + x
        res = np.empty((self.channels, len(u)))
        for c in range(self.channels):
            res[c] = np.take(data["packed"][c], idx)
        if xv is not None:
            res *= xv & yv
        return res

    def _bilinear(self, data, level, u, v):
        """Bilinear lookups on ``level`` (an int, or one level per sample), (C, n) float64."""
        w = np.take(data["sizes"][:, 0], level)
        h = np.take(data["sizes"][:, 1], level)
        off = np.take(data["offsets"], level)
        s = u * w - 0.5                      # texel coordinates: centres at integers
        t = (1.0 - v) * h - 0.5              # rows count down from the top
        x0f, y0f = np.floor(s), np.floor(t)
        fx, fy = s - x0f, t - y0f
        x0 = x0f.astype(np.int64)
        y0 = y0f.astype(np.int64)
        xa, xav = self._wrap(x0, w)
        xb, xbv = self._wrap(x0 + 1, w)
        ya, yav = self._wrap(y0, h)
        yb, ybv = self._wrap(y0 + 1, h)
        wx = (1.0 - fx, fx)
        wy = (1.0 - fy, fy)
        if xav is not None:                  # clip: taps outside the image weigh 0
            wx = (wx[0] * xav, wx[1] * xbv)
            wy = (wy[0] * yav, wy[1] * ybv)
        rows = (off + ya * w, off + yb * w)
        cols = (xa, xb)
        res = np.zeros((self.channels, len(u)))
        for j in range(2):
            for i in range(2):
                idx = rows[j] + cols[i]
                weight = wy[j] * wx[i]
                for c in range(self.channels):
                    res[c] += np.take(data["packed"][c], idx) * weight
        return res


def uv_transform_from_mapping(location=(0.0, 0.0, 0.0), rotation=(0.0, 0.0, 0.0), scale=(1.0, 1.0, 1.0),
                              vector_type="POINT"):
    """The (2, 3) ``uv_transform`` of Blender's Mapping node acting on a UV (z = 0).

    POINT: v' = R (S v) + L; TEXTURE: its inverse, v' = S^-1 R^-1 (v - L);
    VECTOR: R (S v), no location.  R is the Euler XYZ rotation (radians),
    R = R_z R_y R_x.  Only the (u, v) rows and columns are kept: the Image
    Texture node reads x and y of the mapped vector.
    """
    if vector_type not in ("POINT", "TEXTURE", "VECTOR"):
        raise SceneError(f"Mapping.vector_type: must be 'POINT', 'TEXTURE' or 'VECTOR', got {vector_type!r} "
                         "(NORMAL does not map texture coordinates)")
    rx, ry, rz = (float(a) for a in rotation)

    def rot(axis, a):
        c, s = math.cos(a), math.sin(a)
        i, j = [(1, 2), (2, 0), (0, 1)][axis]
        m = np.eye(3)
        m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
        return m

    r = rot(2, rz) @ rot(1, ry) @ rot(0, rx)
    m = np.eye(4)
    m[:3, :3] = r @ np.diag(np.asarray(scale, dtype=np.float64))
    if vector_type != "VECTOR":
        m[:3, 3] = np.asarray(location, dtype=np.float64)
    if vector_type == "TEXTURE":
        if abs(np.linalg.det(m[:3, :3])) < 1e-300:
            raise SceneError(f"Mapping.scale: a TEXTURE mapping needs a non-zero scale, got {tuple(scale)}")
        m = np.linalg.inv(m)
    return np.concatenate([m[:2, :2], m[:2, 3:4]], axis=1)


def _unpremultiply(res):
    a = res[3]
    res[:3] = np.where(a > 0.0, res[:3] / np.where(a > 0.0, a, 1.0), 0.0)
    return res


def _halve(a, axis):
    """One mip step along ``axis``: size n -> max(1, n // 2), area-weighted box filter.

    Output texel j covers input [j n/m, (j + 1) n/m); each of the (at most 3)
    input texels it overlaps weighs its overlap / (n/m).
    """
    n = a.shape[axis]
    if n == 1:
        return a
    m = n // 2
    if n % 2 == 0:
        lo = np.take(a, np.arange(0, n, 2), axis=axis)
        hi = np.take(a, np.arange(1, n, 2), axis=axis)
        return 0.5 * (lo + hi)
    width = n / m
    j = np.arange(m)
    start = j * width
    stop = start + width
    first = np.floor(start).astype(np.int64)
    out = 0.0
    shape = [1] * a.ndim
    shape[axis] = m
    for k in range(3):
        idx = first + k
        overlap = np.clip(np.minimum(stop, idx + 1.0) - np.maximum(start, idx), 0.0, None) / width
        out = out + np.take(a, np.minimum(idx, n - 1), axis=axis) * overlap.reshape(shape)
    return out


# --------------------------------------------------------------------------
# UV derivatives from the camera pass
# --------------------------------------------------------------------------

def uv_derivatives(corner_uv, tri, planes, bary, ndc, width, height):
    """Screen-space derivatives of the perspective-correct UV per sample.

    The camera pass (:func:`core.visibility.triangle_planes`) gives each
    triangle three linear functions of the NDC position, e_i = P_x,i x +
    P_y,i y + P_c,i, with barycentrics b_i = e_i / S, S = sum_i e_i (S = 1/W
    in perspective, 1 in orthographic).  By the quotient rule

        db_i/dx = (P_x,i S - e_i S_x) / S^2 = (P_x,i - b_i S_x) / S,  S_x = sum_i P_x,i

    (likewise for y), and uv = sum_i b_i uv_i gives duv/dx = sum_i db_i/dx uv_i.
    One pixel step is dx_ndc = 2 / width to the right and dy_ndc = -2 / height
    downwards (pixel rows count down, NDC y up).

    Parameters
    ----------
    corner_uv : (F, 3, 2) float
        UV of each triangle's corners.
    tri : (K,) int
        Each sample's triangle, indexing ``corner_uv`` and the columns of ``planes``.
    planes : (12, F) float64
        :func:`core.visibility.triangle_planes` of the same triangles.
    bary : (3, K) float64
        The perspective-correct barycentrics of the samples (``Surface.bary``).
    ndc : (2, K) float64
        The samples' NDC positions (x, y).
    width, height : int
        The sample grid.

    Returns
    -------
    duv_dx, duv_dy : (2, K) float64
        d(u, v) per sample step to the right (column + 1) and downwards (row + 1).
    """
    tri = np.asarray(tri)
    k = len(tri)
    duv_dx = np.empty((2, k))
    duv_dy = np.empty((2, k))
    uv_rows = np.asarray(corner_uv, dtype=np.float64).reshape(-1, 6)        # (u0, v0, u1, v1, u2, v2)
    for a in range(0, k, SAMPLES_PER_CHUNK):
        sl = slice(a, min(a + SAMPLES_PER_CHUNK, k))
        t = tri[sl]
        g = np.take(planes, t, axis=1)                                       # (12, n)
        x, y = ndc[0, sl], ndc[1, sl]
        sx = g[0] + g[1] + g[2]
        sy = g[4] + g[5] + g[6]
        s = sx * x + sy * y + (g[8] + g[9] + g[10])
        c = np.take(uv_rows, t, axis=0).T                                    # (6, n)
        b = bary[:, sl]
        for out, p, step, st in ((duv_dx, 0, 2.0 / width, sx), (duv_dy, 4, -2.0 / height, sy)):
            db = [(g[p + i] - b[i] * st) * (step / s) for i in range(3)]
            out[0, sl] = db[0] * c[0] + db[1] * c[2] + db[2] * c[4]
            out[1, sl] = db[0] * c[1] + db[1] * c[3] + db[2] * c[5]
    return duv_dx, duv_dy


def surface_ndc(surface):
    """NDC (x, y) of every covered sample's centre, (2, K) float64 (as the camera pass computes it)."""
    row, col = np.divmod(surface.index, surface.width)
    return np.stack([(col + 0.5) * (2.0 / surface.width) - 1.0, 1.0 - (row + 0.5) * (2.0 / surface.height)])


def surface_uv_derivatives(surface, geometry, corner_uv):
    """:func:`uv_derivatives` for a :class:`core.visibility.Surface`.

    corner_uv : (F, 3, 2) float, per triangle of ``geometry`` (corners in its
    winding).  The plane functions of the visible triangles are set up again
    here (one pass over them); a camera pass that kept them would pass them in.
    """
    seen = np.zeros(len(geometry.triangles), dtype=bool)
    seen[surface.tri] = True
    visible = np.flatnonzero(seen)
    slot = np.zeros(len(seen), dtype=np.int64)
    slot[visible] = np.arange(len(visible))
    clip = raster.clip_coordinates(surface.clip_from_world, geometry.positions)
    planes, _ = triangle_planes(surface.camera, clip, geometry.triangles[visible], geometry.positions)
    corner_uv = np.asarray(corner_uv)[visible]
    return uv_derivatives(corner_uv, np.take(slot, surface.tri), planes, surface.bary, surface_ndc(surface),
                          surface.width, surface.height)


# --------------------------------------------------------------------------
# normal maps
# --------------------------------------------------------------------------

def tangent_frames(corner_positions, corner_uv, corner_normals):
    """Per-corner tangents of the UV parametrisation and the bitangent sign.

    Per triangle, the tangent T = dP/du and bitangent B = dP/dv solve
    e1 = T du1 + B dv1, e2 = T du2 + B dv2 for the edges e1 = p1 - p0,
    e2 = p2 - p0 and their UV differences.  At each corner T is made
    orthogonal to the shading normal n (Gram-Schmidt) and normalized; the
    sign is +1 where (n x t) . B > 0 (a right-handed UV frame), -1 where the
    UVs are mirrored.  The bitangent to use is sign * (n x t), as Blender's
    Normal Map node builds it.

    Choice: per-face tangents, no averaging over the faces around a vertex
    (MikkTSpace, which Blender bakes with, averages them): identical on flat
    or uniformly parametrised surfaces, slightly different on curved ones.
    A triangle whose UVs are degenerate (zero UV area) gets a tangent
    along its first edge, orthogonal to n, and sign +1.

    Parameters
    ----------
    corner_positions : (F, 3, 3) float, world space
    corner_uv : (F, 3, 2) float
    corner_normals : (F, 3, 3) float, unit shading normals

    Returns
    -------
    tangent : (F, 3, 3) float64, unit, orthogonal to the corner's normal
    sign : (F, 3) float64, +1 or -1
    """
    p = np.asarray(corner_positions, dtype=np.float64)
    uv = np.asarray(corner_uv, dtype=np.float64)
    n = np.asarray(corner_normals, dtype=np.float64)
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]                 # (F, 3)
    d1, d2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]             # (F, 2)
    det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    ok = np.abs(det) > 1e-20
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)[:, None]
    t_face = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) * inv
    b_face = (e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) * inv
    t_face = np.where(ok[:, None], t_face, e1)
    t = t_face[:, None, :] - n * np.einsum("fcj,fj->fc", n, t_face)[..., None]
    length = np.linalg.norm(t, axis=2, keepdims=True)
    # A tangent parallel to the normal (or zero) is replaced by any unit vector orthogonal to n.
    fallback = np.cross(n, np.where(np.abs(n[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]))
    fallback /= np.maximum(np.linalg.norm(fallback, axis=2, keepdims=True), 1e-300)
    t = np.where(length > 1e-12, t / np.maximum(length, 1e-300), fallback)
    handed = np.einsum("fcj,fj->fc", np.cross(n, t), b_face)
    sign = np.where(handed < 0.0, -1.0, 1.0)
    return t, sign


def perturb_normal(n, t, b_sign, texel_rgb, strength=1.0):
    """The shading normal from a tangent-space normal map (Blender's Normal Map node).

    The texel is decoded as m = 2 rgb - 1 (OpenGL convention: green is +Y,
    along the bitangent, which points towards +v), the bitangent is
    b = sign (n x t), and n' = normalize(m_x t + m_y b + m_z n).  For
    strength != 1, n' = normalize(n + strength (n' - n)) with strength >= 0
    (as Cycles' svm_node_normal_map).

    Parameters
    ----------
    n : (3, K) float, unit shading normals (facing the viewer)
    t : (3, K) float, unit tangents orthogonal to n
    b_sign : (K,) float, +1 or -1 (:func:`tangent_frames`)
    texel_rgb : (3, K) float, the normal map's non-color values in [0, 1]
    strength : float or (K,) float, >= 0

    Returns
    -------
    (3, K) float64, unit
    """
    n = np.asarray(n, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    m = 2.0 * np.asarray(texel_rgb, dtype=np.float64) - 1.0
    b = np.cross(n, t, axis=0) * np.asarray(b_sign, dtype=np.float64)
    mapped = t * m[0] + b * m[1] + n * m[2]
    mapped = _unit(mapped, n)
    strength = np.maximum(np.asarray(strength, dtype=np.float64), 0.0)
    if np.any(strength != 1.0):
        mapped = _unit(n + (mapped - n) * strength, n)
    return mapped


def _unit(v, fallback):
    length = np.sqrt(np.einsum("ik,ik->k", v, v))
    ok = length > 1e-12
    return np.where(ok, v / np.where(ok, length, 1.0), fallback)
