"""Alpha-tested (cut-out) casters in the shadow techniques: light passes where alpha < threshold.

The alpha test itself is :class:`core.alpha.Cutout`'s; this module makes each
technique apply it.  Scenes without alpha-tested materials never come here.

* **Shadow maps and PSM** (:class:`AlphaCasters`): the light's depth render
  discards the fragments that are not surface, as a fixed-function depth
  pass with GL_ALPHA_TEST did: the alpha-tested casters are rasterized
  with their triangle ids (full fragments), each fragment's UV interpolated
  perspective-correctly in the map's own viewport (the barycentric plane
  functions of :func:`core.visibility.triangle_planes` from the triangle's
  corners in the map's clip space, so a triangle that PSM's near plane
  cut keeps its original UVs) and, for trilinear textures, its mip level
  from the UV derivatives per map texel.  The other casters are drawn
  depth-only as before.  Whole maps, tiles and the texels the lookups read
  (:mod:`core.shadows.sparse_maps`) all go through :meth:`AlphaCasters.draw`.
* **Ray-traced shadows** (:class:`CutoutOccluders`): embreex has no any-hit
  filter callback, so a shadow ray is first asked of the opaque triangles
  (one occlusion query, any hit); the rays that pass are then traced
  against the alpha-tested triangles alone for their nearest hit, in
  vectorized rounds: a hit whose alpha passes blocks the ray, one that
  fails moves the ray's origin just beyond the hit (by the hit point's own
  float32 error bound, :data:`core.shadows.raytrace.FLOAT32_ERROR`) and
  goes round again.  At most :data:`MAX_ALPHA_LAYERS` cut-out surfaces are
  crossed; a ray still hitting alpha-tested triangles after that counts as
  blocked.  The hit's alpha is looked up at mip level 0 (a ray has no
  footprint).  Both backends (Embree and the NumPy twin) do the same.
* **Shadow volumes** (:func:`volume_warning`): a volume is extruded from a
  mesh's silhouette edges and cannot follow a texture; alpha-tested
  meshes cast as opaque casters (their whole silhouette), with a warning
  naming the materials.  Z-fail counts that opaque shadow everywhere;
  z-pass (what ``volume_mode="auto"`` picks where the camera is outside a
  volume) assumes the near caps lie on opaque surfaces, so a sample seen
  through a hole of its own caster misses that cap and comes out lit.
"""

from __future__ import annotations

import types
import warnings

import numpy as np

from .. import raster
from ..alpha import hash01
from . import raytrace
from .silhouette import ShadowVolumeWarning

__all__ = ["MAX_ALPHA_LAYERS", "AlphaCasters", "CutoutOccluders", "volume_warning"]

MAX_ALPHA_LAYERS = 16      # cut-out surfaces a shadow ray crosses at most; beyond, it counts as blocked


# --------------------------------------------------------------------------
# shadow maps
# --------------------------------------------------------------------------

class AlphaCasters:
    """Which casters of a :class:`core.shadows.shadow_map.Casters` are alpha-tested.

    Parameters
    ----------
    cutout : core.alpha.Cutout
    ids : (F,) int64, the global triangle of each of the casters' ``triangles``
    corner_ids : (F2,) int64 or None, the global triangle each of the casters'
        ``corners`` (triangles clipped before the map) was cut from
    """

    def __init__(self, cutout, ids, corner_ids=None):
        self.cutout = cutout
        self.ids = np.asarray(ids, dtype=np.int64)
        self.corner_ids = np.zeros(0, np.int64) if corner_ids is None else np.asarray(corner_ids, dtype=np.int64)
        self.tested = cutout.tested[self.ids]
        self.corner_tested = cutout.tested[self.corner_ids]

    def draw(self, casters, m, resolution, depth, at=None, progress=None):
        """Rasterize ``casters`` into ``depth`` as :meth:`DepthMap.draw` does, with the alpha test.

        m : (4, 4) float64, clip_from_space transposed (clip = vertices @ m);
        ``at``: None, :class:`core.raster.Tiles` or :class:`core.raster.Texels`
        (then ``depth`` is per wanted texel).
        """
        if not len(depth):
            return depth
        clip = casters.vertices @ m if casters.vertices is not None else np.zeros((0, 4))
        plain = casters.triangles[~self.tested]
        plain_corners = casters.corners[~self.corner_tested]
        if len(plain):
            _depth_only(clip, resolution, plain, depth, at, progress)
        if len(plain_corners):
            _depth_only(plain_corners @ m, resolution, None, depth, at, None)
        ids = np.concatenate([self.ids[self.tested], self.corner_ids[self.corner_tested]])
        if not len(ids):
            return depth
        view = self.cutout.view(clip, ids, resolution, resolution)
        tiles = at.tiles if isinstance(at, raster.Texels) else at
        batches = []
        if self.tested.any():
            batches.append(raster.fragments(clip, resolution, resolution, ids=self.ids[self.tested],
                                            triangles=casters.triangles[self.tested], at=tiles))
        if self.corner_tested.any():
            batches.append(raster.fragments(casters.corners[self.corner_tested] @ m, resolution, resolution,
                                            ids=self.corner_ids[self.corner_tested], at=tiles))
        for frags in batches:
            for frag in frags:
                pixel, z, tri = frag.pixel, frag.depth, frag.tri
                if isinstance(at, raster.Texels):          # flat texel -> its rank among the wanted ones
                    row, col = np.divmod(pixel, resolution)
                    rank = at.rank(row, col)
                    wanted = np.flatnonzero(at.rank(row, col + 1) > rank)
                    pixel, z, tri, slot = pixel[wanted], z[wanted], tri[wanted], rank[wanted]
                else:
                    slot = pixel
                # Early z: a fragment behind what the texel holds (the opaque casters were drawn
                # first) changes nothing, so only the others are alpha-tested (the minimum is the same).
                ahead = np.flatnonzero(z < depth[slot])
                pixel, z, tri, slot = pixel[ahead], z[ahead], tri[ahead], slot[ahead]
                keep = view.keep(pixel, tri)
                if keep is not None:
                    z, slot = z[keep], slot[keep]
                np.minimum.at(depth, slot, z)
        return depth


def _depth_only(clip, resolution, triangles, depth, at, progress):
    """The depth-only z-buffer of :func:`core.shadows.shadow_map.rasterize_depth` (the same fragments)."""
    for frag in raster.fragments(clip, resolution, resolution, triangles=triangles, depth_only=True, at=at,
                                 progress=progress):
        np.minimum.at(depth, frag.pixel, frag.depth)


# --------------------------------------------------------------------------
# ray-traced shadows
# --------------------------------------------------------------------------

def hash_point(bits, tri):
    """Hashed thresholds (n,) of shadow-ray hits: their float32 coordinates' bits (n, 3) and triangles."""
    return hash01(bits[:, 0], bits[:, 1], bits[:, 2], tri)


def _subset(geometry, valid):
    """A view of ``geometry`` whose valid triangles are ``valid`` (what the occluder builders read)."""
    return types.SimpleNamespace(positions=geometry.positions, triangles=geometry.triangles, valid=valid)


class _EmbreeHits:
    """Nearest hits of rays on a set of triangles (Embree's closest-hit query)."""

    def __init__(self, corners):
        self.scene, self.mesh = raytrace.triangle_scene(corners)   # the mesh (None or embreex's) kept alive

    def nearest(self, origins, directions, lengths):
        """(hit (K,) bool, t, prim, u, v): the nearest hit at 0 <= t <= length, Embree's (u, v)."""
        out = self.scene.run(raytrace.to_float32(origins), raytrace.to_float32(directions),
                             dists=raytrace.to_float32(lengths), output=1)
        prim = np.asarray(out["primID"], dtype=np.int64)
        return (prim >= 0, np.asarray(out["tfar"], np.float64), prim, np.asarray(out["u"], np.float64),
                np.asarray(out["v"], np.float64))


def nearest_hits(corners, origins, directions, lengths=None, pairs=raytrace.NUMPY_PAIRS_PER_CHUNK):
    """The NumPy twin of Embree's closest-hit query: (hit (K,) bool, t, prim (K,) int64, -1 for none, u, v).

    corners : (F, 3, 3) float64; origins, directions : (K, 3) float64 (already rounded as Embree sees
    them, :func:`core.shadows.raytrace._rounded`); lengths : (K,) float64, or None (no far end).
    Moeller-Trumbore, every ray against every triangle in chunks of about ``pairs`` ray-triangle pairs
    (bounded memory); both sides of a triangle count; the nearest hit at 0 <= t <= length.  u, v are
    Embree's barycentrics of the hit (of the nearest candidate, meaningless where ``hit`` is False).
    The one NumPy nearest-hit kernel: the cut-outs' casters (:class:`_NumpyHits`) and the mirrors'
    rays (:func:`core.reflections.first_hit`) both use it.
    """
    o, d = origins, directions
    k = len(o)
    t_best = np.full(k, np.inf)
    prim = np.full(k, -1, dtype=np.int64)
    u_best, v_best = np.zeros(k), np.zeros(k)
    if k == 0 or len(corners) == 0:
        return prim >= 0, t_best, prim, u_best, v_best
    a = corners[:, 0]
    e1, e2 = corners[:, 1] - a, corners[:, 2] - a
    step = max(1, pairs // max(len(a), 1))
    for s in range(0, k, step):           # chunks of rays, each against all triangles at once
        sl = slice(s, s + step)
        dd, oo = d[sl, None, :], o[sl, None, :]
        p = np.cross(dd, e2)
        det = np.einsum("kfi,fi->kf", p, e1)
        ok = det != 0
        inv = 1.0 / np.where(ok, det, 1.0)
        sv = oo - a
        u = np.einsum("kfi,kfi->kf", sv, p) * inv
        q = np.cross(sv, e1)
        v = np.einsum("kfi,kfi->kf", np.broadcast_to(dd, q.shape), q) * inv
        t = np.einsum("fi,kfi->kf", e2, q) * inv
        inside = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0)
        if lengths is not None:
            inside &= t <= lengths[sl, None]
        t = np.where(inside, t, np.inf)
        j = np.argmin(t, axis=1)
        r = np.arange(len(j))
        tj = t[r, j]
        hit = np.isfinite(tj)
        t_best[sl] = tj
        prim[sl] = np.where(hit, j, -1)
        u_best[sl], v_best[sl] = u[r, j], v[r, j]
    return prim >= 0, t_best, prim, u_best, v_best


class _NumpyHits:
    """The NumPy twin of :class:`_EmbreeHits` (:func:`nearest_hits` over all the triangles)."""

    def __init__(self, corners):
        self.corners = raytrace._rounded(corners)

    def nearest(self, origins, directions, lengths, pairs=raytrace.NUMPY_PAIRS_PER_CHUNK):
        """As :meth:`_EmbreeHits.nearest`."""
        return nearest_hits(self.corners, raytrace._rounded(origins), raytrace._rounded(directions),
                            raytrace._rounded(lengths), pairs)


class CutoutOccluders:
    """Occluders with alpha-tested triangles (module docstring): ``occluded`` as the backends'.

    Parameters
    ----------
    cutout : core.alpha.Cutout
    geometry : core.geometry.SceneGeometry
    backend : "embree" or "numpy"
    """

    def __init__(self, cutout, geometry, backend, progress=None):
        self.cutout = cutout
        opaque = _subset(geometry, geometry.valid & ~cutout.tested)
        self.opaque = raytrace.EmbreeScene(opaque, progress) if backend == "embree" else raytrace.NumpyOccluders(opaque)
        self.ids = np.flatnonzero(cutout.tested)
        corners = np.take(geometry.positions, geometry.triangles[self.ids], axis=0)
        self.magnitude = np.abs(corners).reshape(len(corners), -1).max(axis=1)   # V per triangle
        self.hits = _EmbreeHits(corners) if backend == "embree" else _NumpyHits(corners)

    def occluded(self, origins, directions, lengths):
        """(K,) bool, True where an opaque triangle, or an alpha-tested one where it is surface, blocks the ray."""
        blocked = np.asarray(self.opaque.occluded(origins, directions, lengths), dtype=bool).copy()
        todo = np.flatnonzero(~blocked & (np.asarray(lengths) > 0))
        o = np.asarray(origins, dtype=np.float64)[todo]
        d = np.asarray(directions, dtype=np.float64)[todo]
        length = np.asarray(lengths, dtype=np.float64)[todo]
        for _ in range(MAX_ALPHA_LAYERS):
            if not len(todo):
                return blocked
            hit, t, prim, u, v = self.hits.nearest(o, d, length)
            sel = np.flatnonzero(hit)
            todo, o, d, length, t, prim = todo[sel], o[sel], d[sel], length[sel], t[sel], prim[sel]
            tri = self.ids[prim]
            bary = np.stack([1.0 - u[sel] - v[sel], u[sel], v[sel]])
            key = None
            if self.cutout.hashed:             # a hashed threshold per hit point (its float32 coordinates)
                bits = raytrace.to_float32(o + d * t[:, None]).view(np.uint32)
                key = hash_point(bits, tri)
            surface = self.cutout.passes(tri, bary, key=key)
            blocked[todo[surface]] = True
            # Through a hole: on from just beyond the hit (its own float32 error, along the ray).
            through = np.flatnonzero(~surface)
            todo, o, d, length, t, prim = todo[through], o[through], d[through], length[through], t[through], \
                prim[through]
            p = o + d * t[:, None]
            scale = np.sqrt(np.einsum("ki,ki->k", d, d))
            eps = raytrace.FLOAT32_ERROR * (self.magnitude[prim] + np.abs(p).max(axis=1)) / np.maximum(scale, 1e-300)
            step = t + eps
            o = o + d * step[:, None]
            length = length - step
            ahead = np.flatnonzero(length > 0)
            todo, o, d, length = todo[ahead], o[ahead], d[ahead], length[ahead]
        if len(todo):                 # through MAX_ALPHA_LAYERS holes: any further hit counts as blocking
            blocked[todo[self.hits.nearest(o, d, length)[0]]] = True
        return blocked


# --------------------------------------------------------------------------
# shadow volumes
# --------------------------------------------------------------------------

def volume_warning(cutout):
    """Warn that shadow volumes cast alpha-tested meshes as opaque (``cutout`` None: no warning)."""
    if cutout is None:
        return
    names = cutout.names()
    warnings.warn(
        f"shadow volumes: material(s) {', '.join(map(repr, names))} are alpha-tested (cut-outs); a shadow volume "
        "is extruded from a mesh's silhouette and cannot follow a texture, so their meshes cast shadows as if "
        "opaque (with volume_mode='z_fail'; z-pass misses the near cap seen through a hole, so points seen "
        "through one are lit); use shadows='raytraced', 'shadow_map' or 'psm' for light through the holes",
        ShadowVolumeWarning, stacklevel=4)
