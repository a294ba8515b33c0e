"""Alpha testing: cut-out surfaces, as the fixed-function pipeline's GL_ALPHA_TEST.

A material's coverage at a point is a = ``Material.alpha`` times, with an
``alpha_texture``, that texture's alpha there (its 4th channel; the grey
value of a texture without one, as a Float socket reads a colour).  Where
a < ``Material.alpha_threshold`` (0.5 by default, Blender's Alpha Clip) the
point is *not a surface*: the fragment is discarded before the depth test
(GL_ALPHA_TEST with GL_GEQUAL), so the camera sees what lies behind it and
the light passes it.  A binary (0/1) alpha map gives what Cycles' stochastic
transparency converges to.  ``Material.alpha_mode="hashed"`` replaces the
fixed threshold by one hashed per point, uniform in (0, 1) (Wyman and
McGuire's hashed alpha testing, 2017, with a plain hash of the point's
identity instead of their screen-stable one): a point is surface with
probability a, so partial alpha dithers, and the box filter of
supersampling, PCF and soft-shadow rays average it towards a, as Cycles'
stochastic transparency does; a 0/1 map gives exactly what "clip" does.
The point's identity: a camera or map fragment's sample (texel) and
triangle, a shadow ray's hit point (its float32 coordinates).  Alpha
blending (sorted partial coverage) is left out: a sample is either
surface or not.

Where the test runs (each a pass of its own, sharing :class:`Cutout`):

* the camera pass (:meth:`Cutout.zbuffer`, the rasterizer's z-buffer with
  the discard): every fragment of an alpha-tested triangle is looked up at
  its pixel centre, with the perspective-correct barycentrics of
  :func:`core.visibility.triangle_planes` and, for trilinear textures, the
  mip level of its screen-space UV derivatives (as in shading);
* the light's depth maps (:mod:`core.shadows.cutout`): the same discard in
  the map's own viewport and resolution;
* shadow rays (:mod:`core.shadows.cutout`): the hit's barycentrics, mip
  level 0 (a ray has no footprint).

Scenes without alpha-tested materials (:meth:`Cutout.of` is None) never
reach this module: their images are what they were, bit for bit.
"""

from __future__ import annotations

import numpy as np

from . import raster
from .texture import uv_derivatives
from .visibility import triangle_planes

__all__ = ["Cutout", "coverage", "hash01", "alpha_tests", "same_tests"]

_LUMINANCE = np.array([0.2126, 0.7152, 0.0722])   # Rec. 709: Blender's colour-to-float conversion


def alpha_tests(materials):
    """What the alpha tests of ``materials`` depend on, one tuple per material (None where it is not
    alpha-tested): a renderer whose materials keep these keeps its camera pass and shadows.  A
    texture counts by its texels (the array object: views of one image share it), wrap, filter
    and UV transform, so a material exported again with a new view of the same image keeps them."""
    out = []
    for m in materials:
        if not m.alpha_tested:
            out.append(None)
            continue
        t = m.alpha_texture
        view = None if t is None else (t.texels, t.channels, t.wrap, t.filter, t.uv_transform)
        out.append((m.alpha_mode, m.alpha, m.alpha_threshold, view))
    return out


def same_tests(a, b):
    """Whether two :func:`alpha_tests` lists are equal (texels by identity, the rest by value)."""
    if len(a) != len(b):
        return False
    for x, y in zip(a, b):
        if x is None or y is None:
            if x is not y:
                return False
            continue
        if x[:3] != y[:3] or (x[3] is None) != (y[3] is None):
            return False
        if x[3] is not None:
            (tx, *rest_x, ux), (ty, *rest_y, uy) = x[3], y[3]
            if tx is not ty or rest_x != rest_y or (ux is None) != (uy is None):
                return False
            if ux is not None and not np.array_equal(ux, uy):
                return False
    return True


def coverage(value):
    """A texture's (C, n) lookups as coverage (n,): the alpha row of an RGBA texture, else the grey."""
    if len(value) == 4:
        return value[3]
    return value[0] if len(value) < 3 else (_LUMINANCE @ value[:3]).astype(np.float32)


_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1, _MIX2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)


def _mix(z):
    """SplitMix64's finalizer on uint64 arrays (wrapping arithmetic)."""
    z = z + _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    return z ^ (z >> np.uint64(31))


def hash01(*parts):
    """A hash of the integer arrays ``parts`` (each (n,)) as (n,) float64 uniform in (0, 1)."""
    z = np.zeros(len(parts[0]), dtype=np.uint64)
    for part in parts:
        z = _mix(z ^ np.asarray(part).astype(np.uint64))
    return ((z >> np.uint64(11)).astype(np.float64) + 0.5) * 2.0 ** -53


class _Perspective:
    """What :func:`core.visibility.triangle_planes` reads of a camera for barycentric rows only
    (the depth row, which needs the real projection, is not used here)."""

    projection = "perspective"


class Cutout:
    """The alpha-tested materials of a scene and which triangles of its geometry use them.

    Attributes
    ----------
    tested : (F,) bool, the valid triangles whose material is alpha-tested
    triangles : (F, 3) int64, the geometry's triangles (global vertex indices)
    """

    def __init__(self, scene, geometry):
        self.materials = [(i, m) for i, m in enumerate(scene.materials) if m.alpha_tested]
        ids = np.array([i for i, _ in self.materials], dtype=np.int64)
        self.material_id = geometry.material_id
        self.tested = np.isin(geometry.material_id, ids) & geometry.valid
        self.triangles = geometry.triangles
        self.corner_uv = geometry.corner_uv
        self.hashed = any(m.alpha_mode == "hashed" for _, m in self.materials)
        self.trilinear = any(m.alpha_texture is not None and m.alpha_texture.filter == "trilinear"
                             for _, m in self.materials)

    @classmethod
    def of(cls, scene, geometry):
        """The :class:`Cutout` of ``scene``, or None when no triangle can be cut out."""
        if not any(m.alpha_tested for m in scene.materials):
            return None
        cut = cls(scene, geometry)
        return cut if cut.tested.any() else None

    def names(self):
        """The names of the alpha-tested materials some triangle uses."""
        used = set(np.unique(self.material_id[self.tested]).tolist())
        return [m.name for i, m in self.materials if i in used]

    def passes(self, tri, bary, duv_dx=None, duv_dy=None, key=None):
        """(n,) bool: the points (triangles ``tri`` (n,), barycentrics (3, n)) that are surface.

        True for triangles that are not alpha-tested; ``duv_dx``, ``duv_dy``
        (2, n): the UV change per pixel step, for trilinear textures (None:
        level 0); ``key`` (n,) float64 in (0, 1): each point's hashed
        threshold (:func:`hash01` of its identity), read by "hashed" materials.
        """
        tri = np.asarray(tri, dtype=np.int64)
        keep = np.ones(len(tri), dtype=bool)
        ids = np.take(self.material_id, tri)
        for m, mat in self.materials:      # a loop over materials, each vectorized over its points
            idx = np.flatnonzero(ids == m)
            if not len(idx):
                continue
            a = np.full(len(idx), mat.alpha, dtype=np.float64)
            tex = mat.alpha_texture
            if tex is not None:
                c = np.take(self.corner_uv.reshape(-1, 6), tri[idx], axis=0).T
                b = bary[:, idx]
                uv = np.stack([c[0] * b[0] + c[2] * b[1] + c[4] * b[2], c[1] * b[0] + c[3] * b[1] + c[5] * b[2]])
                if tex.filter == "trilinear" and duv_dx is not None:
                    value = tex.sample(uv, duv_dx[:, idx], duv_dy[:, idx])
                else:
                    value = tex.sample(uv)
                a = a * coverage(value)
            threshold = mat.alpha_threshold if mat.alpha_mode == "clip" else key[idx]
            keep[idx] = a >= threshold
        return keep

    def view(self, clip, ids, width, height):
        """The alpha test of fragments of the triangles ``ids`` in one viewport (:class:`View`).

        clip : (V, 4) float64, clip coordinates of the geometry's vertices in that viewport.
        """
        ids = np.asarray(ids, dtype=np.int64)
        tested = ids[self.tested[ids]]
        return View(self, clip, tested, width, height)

    def zbuffer(self, clip, width, height, *, ids, triangles, progress=None):
        """:func:`core.raster.zbuffer` with the alpha test: fragments that are not surface are
        discarded before the depth test (the same ties, order and depths otherwise)."""
        n = width * height
        depth = np.full(n, np.inf)
        tri = np.full(n, -1, dtype=np.int64)
        view = self.view(clip, ids, width, height)
        for frag in raster.fragments(clip, width, height, ids=ids, triangles=triangles, progress=progress):
            pixel, z, t = frag.pixel, frag.depth, frag.tri
            # Early z: a fragment behind the nearest so far can never win, so it is not looked up.
            ahead = np.flatnonzero(z <= depth[pixel])
            pixel, z, t = pixel[ahead], z[ahead], t[ahead]
            keep = view.keep(pixel, t)
            if keep is not None:
                pixel, z, t = pixel[keep], z[keep], t[keep]
            np.minimum.at(depth, pixel, z)
            win = z <= depth[pixel]
            tri[pixel[win]] = t[win]
        return tri, depth


class View:
    """A :class:`Cutout` in one viewport: per alpha-tested triangle its barycentric plane functions.

    Built once per viewport for the triangles that may be drawn in it, so
    that each fragment batch only gathers its triangles' rows.
    """

    def __init__(self, cutout, clip, tested, width, height):
        self.cutout, self.width, self.height = cutout, int(width), int(height)
        self.slot = np.full(len(cutout.tested), -1, dtype=np.int64)
        self.slot[tested] = np.arange(len(tested))
        self.planes, _ = triangle_planes(_Perspective, clip, cutout.triangles[tested], None)
        self.corner_uv = None if cutout.corner_uv is None or not cutout.trilinear else cutout.corner_uv[tested]

    def keep(self, pixel, tri):
        """(n,) bool of fragments (flat pixels, global triangles) that pass, or None when all of them do."""
        slot = np.take(self.slot, tri)
        sel = np.flatnonzero(slot >= 0)
        if not len(sel):
            return None
        s = slot[sel]
        row, col = np.divmod(pixel[sel], self.width)
        ndc = np.stack([(col + 0.5) * (2.0 / self.width) - 1.0, 1.0 - (row + 0.5) * (2.0 / self.height)])
        g = np.take(self.planes, s, axis=1)
        e = g[0:3] * ndc[0] + g[4:7] * ndc[1] + g[8:11]
        total = e.sum(axis=0)
        b = e / np.where(total != 0.0, total, 1.0)
        outside = np.flatnonzero((b[0] < 0.0) | (b[1] < 0.0) | (b[2] < 0.0))
        if len(outside):                   # vertex snapping: a hair outside, clamped as the camera pass does
            c = np.maximum(b[:, outside], 0.0)
            b[:, outside] = c / np.maximum(c.sum(0), 1e-300)
        dx = dy = None
        if self.corner_uv is not None:
            dx, dy = uv_derivatives(self.corner_uv, s, self.planes, b, ndc, self.width, self.height)
        keep = np.ones(len(tri), dtype=bool)
        t = np.take(tri, sel)
        key = hash01(pixel[sel], t, np.full(len(sel), self.width * 65537 + self.height)) if self.cutout.hashed else None
        keep[sel] = self.cutout.passes(t, b, dx, dy, key)
        return keep
