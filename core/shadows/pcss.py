"""Soft shadows from shadow maps: PCF scaled by the light's size, and PCSS.

A light with a size (a :class:`core.AreaLight`, a point or spot light of
``radius`` > 0, a sun of ``angle_deg`` > 0) casts a penumbra.  The shadow
maps of :mod:`core.shadows.shadow_map` estimate it by filtering the depth
test over a region of the map, chosen by ``shadow_filter``:

- ``"pcf"``: today's fixed ``shadow_pcf`` box, the light as a point at its
  centre (a hard shadow);
- ``"pcf_sized"``: percentage-closer filtering over the penumbra of a blocker
  *halfway* between the receiver and the light: a filter as wide as the
  light at the receiver (the sun: halfway to the nearest caster depth);
  soft, but as wide at a post's foot as at its top;
- ``"pcss"`` (the default): percentage-closer soft shadows (Fernando, "PCSS",
  SIGGRAPH sketch 2005): a blocker search estimates the blockers' mean depth
  d_b, then the filter is as wide as the penumbra that blocker casts: the
  shadow hardens where the blocker touches the receiver.

A light without a size has no penumbra: every filter is today's PCF for it,
to the bit.

The geometry, in one frame for every light
------------------------------------------
Every region is a patch of the light's *shape* laid at the receiver p and
seen from the light's centre: the rays through it are the rays from the
centre through the region of the map.  With a unit shape point (a, b)
(a square [-1, 1]^2 for square and rectangle lights, the unit disk for the
rest) the patch is p + s (a e1 + b e2), where

- a sphere (point and spot radius r): e1, e2 are r times two unit vectors
  perpendicular to the ray from the centre to p, and s = (D_r - D) / D for a
  blocker at distance D from the centre, D_r the receiver's: by similar
  triangles, the part of the plane at p that a blocker point at D can shade
  p through (Fernando's w_penumbra = (d_r - d_b) w_light / d_b, half of it);
- an area light: e1, e2 are its half-axes (size / 2 along axis_x, size_y / 2
  along axis_y), the patch lies parallel to the light and D, D_r are
  distances to the light's plane (exact for a planar light: the region is the
  light's shape, scaled, for every receiver);
- a sun of angle alpha: e1, e2 are tan(alpha / 2) times unit vectors
  perpendicular to the light's direction, and s = d_r - d_b, the distance
  along the light between receiver and blocker: the penumbra's half-width
  is (d_r - d_b) tan(alpha / 2) in world units.

The patch becomes texels by the map's Jacobian at p (central differences of
the map's projection, :func:`kernel_texels`): two texel vectors k1, k2 per
sample, so a tap (a, b) at scale s reads the texel at (u, v) + s (a k1 + b k2).
The same code serves perspective maps, cube faces, orthographic maps and
PSM's post-perspective maps.  (First order: for a patch as wide as a tenth of
the distance to the light the rays through it and the linearised region
differ by about 1 %.)

Ratios along one ray from the light's centre are the same in any depth
that grows linearly along it: in a world map from the centre
(D_r - D) / D = (d_r - d) / d of the stored view depths (perspective), and
d_r - d in the sun's orthographic map.  So the search and the filter read
world scales straight from the map (:func:`scale_of_depth`).

The search
----------
The blockers of p lie in the cone from p to the light, nearer than p.  The
cone is widest (in the map) at the nearest caster, D_min
(:func:`nearest_caster_depth`: a lower bound over every valid triangle,
its plane's distance and its bounding box's, or its nearest vertex along
the light for a sun and an area light): s_search = (D_r - D_min) / D_min.
A texel of the search region counts as a blocker when it fails the depth
test *and* lies inside the cone at its own depth d, |(a, b)| s_search <=
s(d) (Fernando counts every nearer texel of the region; the test keeps
casters beside the cone out of the mean).  No blocker: S = 1 and no filter
is run.  Then the filter: ``pcss_filter_samples`` taps at scale s(d_b) for the
blockers' mean stored depth d_b; S is the fraction that pass.

The taps
--------
Both sets of taps are the rank-1 lattice of :mod:`core.shadows.light_samples`
(the ray tracer's own pattern: stratified along one axis, gaps below 1.7 / N
along the other), mapped onto the shape (squares linearly, disks by Shirley
and Chiu's concentric map), and shifted per sample by a hash of the sample,
the light's name and ``soft_shadow_seed`` (Cranley-Patterson rotation; the
search and the filter get different shifts).  Deterministic; neighbouring
pixels get independent patterns, so few taps give fine noise, not bands.
A tap reads the texel that holds its point (nearest; no bilinear weights).

The depth test of a tap
-----------------------
A wide filter reaches far from the sample, so the tap compares the stored
depth with the receiver's *plane* at the tapped texel's centre (the
receiver-plane depth of Isidoro 2006), exact for a plane: in a perspective
map d(texel) = d / (1 - t), t = (g_u du + g_v dv) / d, with the signed
depth slopes g per texel (:meth:`core.shadows.shadow_map.DepthMap.signed_slopes`,
scaled down at grazing angles as the hard test's slope bias is) and t at
most :data:`PLANE_T_MAX` (the plane seen edge-on); in an orthographic map
d + g_u du + g_v dv.  Less the constant bias c and half a texel of slope
(``shadow_bias_slope`` x (|g_u| + |g_v|) / 2: the receiver's spread within
the texel).  A convex receiver lies behind its tangent plane, so it does
not shadow itself.

The maps are widened so that the search stays on the map (and a cube
face's on its own face: no tap crosses to another face), by the largest
search region of its samples, at most :data:`MAX_WIDEN` x the map's plain
half-width; taps beyond a map are lit, as the hard lookup's are.
"""

from __future__ import annotations

import math

import numpy as np

from ..scene import AreaLight, DirectionalLight
from . import light_samples
from .technique import Option

FILTERS = ("pcf", "pcf_sized", "pcss")
OPTIONS = (
    Option("shadow_filter", "pcss", "choice", choices=FILTERS),
    Option("pcss_search_samples", 16, "int", 1, 1024,
           note="taps of PCSS's blocker search per sample"),
    Option("pcss_filter_samples", 32, "int", 1, 4096,
           note="taps of the soft filters (pcf_sized, pcss) per sample"),
)
MAX_WIDEN = 1.5            # a map is widened for the search by at most this factor of its half-width
PLANE_T_MAX = 0.5          # the receiver plane's depth at a tap at most doubles (seen edge-on)
FD_STEP = 1e-3             # central-difference step of the kernel's Jacobian, x the shape's half-axes
SEARCH_SALT, FILTER_SALT = 0x5EA4C4, 0xF117E4   # distinct shifts of the two sets of taps


def is_soft(light, filter_name):
    """True when ``light`` (with a size) is filtered softly by ``filter_name``."""
    return filter_name != "pcf" and light_samples.is_soft(light)


class SoftFilter:
    """What a light's soft lookups need, for its K samples (world space).

    Attributes
    ----------
    light : the light
    mode : "pcf_sized" or "pcss"
    shape : "square" or "disk", the unit shape of the taps
    e1, e2 : (3, K) float64, the shape's half-axes at each sample (world vectors)
    scale : (K,) float64, s_search (pcss) or the fixed filter scale (pcf_sized)
    search, taps : int, the number of search and filter taps
    seed : int, soft_shadow_seed
    sample_ids : (K,) int64, the samples' indices (the taps' per-sample shift), set by the technique
    """

    def __init__(self, light, geometry, points, mode, search, taps, seed):
        self.light, self.mode = light, mode
        self.search, self.taps, self.seed = int(search), int(taps), int(seed)
        k = points.shape[1]
        self.sample_ids = np.arange(k, dtype=np.int64)
        self.shape = "square" if isinstance(light, AreaLight) and light.shape in ("square", "rectangle") \
            else "disk"
        self.e1, self.e2 = half_axes(light, points)
        d_r = light_depth(light, points)
        d_min = nearest_caster_depth(light, geometry)
        if isinstance(light, DirectionalLight):
            reach = np.maximum(d_r - d_min, 0.0)
            self.scale = reach if mode == "pcss" else 0.5 * reach
        else:
            if not isinstance(light, AreaLight):      # a blocker is never inside the sphere
                d_min = max(d_min, light.radius)
            d_min = max(d_min, 1e-9 * float(d_r.max(initial=1.0)))
            self.scale = np.maximum(d_r - d_min, 0.0) / d_min if mode == "pcss" else np.ones(k)

    def __len__(self):
        return self.e1.shape[1]

    def scale_of_world(self, receivers, blockers):
        """The patch scale s (k,) of blocker points for receivers, both (3, k) world rows:
        (D_r - D) / D in the light's measure (:func:`light_depth`), d_r - d_b for a sun."""
        d_r, d_b = light_depth(self.light, receivers), light_depth(self.light, blockers)
        if isinstance(self.light, DirectionalLight):
            return d_r - d_b
        return (d_r - d_b) / np.maximum(d_b, 1e-300)

    def widen(self, image, base, points, sel=None):
        """The factor (1 .. MAX_WIDEN) by which a map of half-width ``base`` (image units of
        ``image``: points (3, k) -> (x, y)) must grow to hold the search regions of the samples
        ``sel`` (None: all), whose world rows are ``points`` (3, k)."""
        x, y = image(points)
        ex, ey = search_extent(self, image, points, sel)
        need = float(np.max(np.maximum(np.abs(x) + ex, np.abs(y) + ey), initial=0.0))
        if not math.isfinite(need):
            return MAX_WIDEN
        return min(max(need / base, 1.0), MAX_WIDEN)


def half_axes(light, points):
    """The shape's half-axes e1, e2 (3, K) at the samples ``points`` (3, K) (module docstring)."""
    k = points.shape[1]
    if isinstance(light, AreaLight):
        e1 = np.repeat((0.5 * light.size * np.asarray(light.axis_x))[:, None], k, axis=1)
        e2 = np.repeat((0.5 * light.size_y * np.asarray(light.axis_y))[:, None], k, axis=1)
        return e1, e2
    if isinstance(light, DirectionalLight):
        w = np.repeat(np.asarray(light.direction, dtype=np.float64)[:, None], k, axis=1)
        size = math.tan(math.radians(0.5 * light.angle_deg))
    else:
        v = points - np.asarray(light.position, dtype=np.float64)[:, None]
        w = v / np.maximum(np.sqrt((v * v).sum(axis=0)), 1e-300)
        size = light.radius
    t, b = light_samples._frame(w)
    return size * t, size * b


def light_depth(light, points):
    """The samples' depth (K,) in the light's own measure: distance to the centre (sphere), to the
    light's plane (area), or along the light's direction (sun)."""
    if isinstance(light, DirectionalLight):
        return np.asarray(light.direction) @ points
    v = points - np.asarray(light.position, dtype=np.float64)[:, None]
    if isinstance(light, AreaLight):
        return np.asarray(light.direction) @ v
    return np.sqrt((v * v).sum(axis=0))


def nearest_caster_depth(light, geometry):
    """A lower bound of every caster's depth in the light's measure (:func:`light_depth`), float.

    Sun: the smallest vertex depth along the light (exact: depth is linear
    on a triangle).  Area light: the same along its normal, over the
    triangles with a vertex in front of it (one wholly behind cannot block).
    Sphere: per triangle the larger of its plane's distance to the centre
    and its bounding box's (both lower bounds of the triangle's).
    """
    tri = geometry.triangles[geometry.valid]
    if len(tri) == 0:
        return math.inf
    corners = np.take(geometry.positions, tri, axis=0)          # (F, 3, 3)
    if isinstance(light, (DirectionalLight, AreaLight)):
        origin = 0.0 if isinstance(light, DirectionalLight) else float(np.dot(light.direction, light.position))
        depth = corners @ np.asarray(light.direction, dtype=np.float64) - origin        # (F, 3)
        if isinstance(light, AreaLight):
            depth = depth[(depth > 0).any(axis=1)]
            if len(depth) == 0:
                return math.inf
            return float(max(depth.min(), 0.0))
        return float(depth.min())
    c = np.asarray(light.position, dtype=np.float64)
    lo, hi = corners.min(axis=1), corners.max(axis=1)
    box = np.sqrt((np.maximum(np.maximum(lo - c, c - hi), 0.0) ** 2).sum(axis=1))
    normal = geometry.face_normal[geometry.valid]
    plane = np.abs(normal @ c - geometry.plane_d[geometry.valid])
    return float(np.maximum(box, plane).min())


# --------------------------------------------------------------------------
# the taps
# --------------------------------------------------------------------------

def unit_taps(n, shape, sample_ids, light, seed, salt):
    """The rotated lattice of n taps on the unit shape per sample: (a, b) (K, n) each, and |(a, b)|
    in the shape's norm (max norm for a square, Euclidean for a disk), (K, n)."""
    u = light_samples.unit_square_points(light_samples.lattice(n),
                                         light_samples.rotations(sample_ids, light, int(seed) ^ salt))
    if shape == "square":
        a, b = 2.0 * u[0] - 1.0, 2.0 * u[1] - 1.0
        return a, b, np.maximum(np.abs(a), np.abs(b))
    a, b = light_samples._concentric(u[0], u[1])
    return a, b, np.sqrt(a * a + b * b)


def kernel_texels(project, points, e1, e2):
    """The texel vectors k1, k2 of the half-axes e1, e2 (3, K) at points (3, K): the map's Jacobian.

    ``project(points (3, K))`` -> (u, v) texel coordinates.  Central
    differences with a step of FD_STEP x the axes.  Returns (k1u, k1v, k2u, k2v), (K,) each.
    """
    out = []
    for e in (e1, e2):
        up, vp = project(points + FD_STEP * e)
        um, vm = project(points - FD_STEP * e)
        out += [(up - um) / (2 * FD_STEP), (vp - vm) / (2 * FD_STEP)]
    return tuple(np.where(np.isfinite(x), x, 0.0) for x in out)


def scale_of_depth(projection, d_r, d):
    """The patch scale s(d) of a blocker at stored depth d for a receiver at d_r, in a world map
    from the light's centre: (d_r - d) / d (perspective), d_r - d (orthographic)."""
    if projection == "perspective":
        return (d_r - d) / d
    return d_r - d


def accept_depth(projection, d_r, s):
    """The largest stored depth whose cone at p is at least s wide (the inverse of scale_of_depth)."""
    if projection == "perspective":
        return d_r / (1.0 + s)
    return d_r - s


class Block:
    """One block of samples in one map: what every tap of them needs.

    u, v : (k,) float64 texel coordinates; depth : (k,) view depth (> 0 in front);
    sign : +1, or -1 in a reversed map (order depth = sign x depth);
    gu, gv : signed depth slopes per texel (clamped at grazing angles);
    threshold_bias : (k,) c + slope bias of half a texel; front : (k,) bool;
    k1u, k1v, k2u, k2v : the kernel's texel vectors.
    """

    def __init__(self, m, terms, signed, bias_constant, bias_slope, kernel):
        self.m, self.res = m, m.resolution
        self.u, self.v, self.front = terms.u, terms.v, terms.front
        self.sign = -1.0 if m.reverse else 1.0
        self.depth = self.sign * terms.order
        clamp = np.minimum(1.0, 10.0 / np.maximum(terms.tan, 1e-300))   # MAX_SLOPE of the hard test
        self.gu, self.gv = signed[0] * clamp, signed[1] * clamp
        self.threshold_bias = bias_constant + bias_slope * 0.5 * (np.abs(self.gu) + np.abs(self.gv))
        self.k1u, self.k1v, self.k2u, self.k2v = kernel
        self.perspective = m.projection == "perspective"

    def tap(self, a, b, s, stored):
        """Order depths stored at the taps (a, b) (k,) at scale s (k,), and the receiver's order depth
        there less the bias: (stored (k,) float64, +inf outside the map; threshold (k,))."""
        tu = self.u + s * (a * self.k1u + b * self.k2u)
        tv = self.v + s * (a * self.k1v + b * self.k2v)
        fx, fy = np.floor(tu), np.floor(tv)
        res = self.res
        inside = self.front & (fx >= 0) & (fx < res) & (fy >= 0) & (fy < res)     # False for NaN
        flat = np.where(inside, fy * res + fx, 0.0).astype(np.int64)
        depth = np.where(inside, np.take(stored, flat), np.inf)
        lift = self.gu * (fx + 0.5 - self.u) + self.gv * (fy + 0.5 - self.v)
        if self.perspective:
            t = np.minimum(lift / np.maximum(self.depth, 1e-300), PLANE_T_MAX)
            plane = self.depth / (1.0 - t)
        else:
            plane = self.depth + lift
        return depth, self.sign * plane - self.threshold_bias


def soft_lookup(block, soft, sel_ids, scale, stored, world_scale=None):
    """S (k,) float32 of one block of samples by the soft filter ``soft`` (pcf_sized or pcss).

    block : :class:`Block`; sel_ids : (k,) int64 sample ids (the taps' shifts);
    scale : (k,) float64, the search scale (pcss) or the filter scale (pcf_sized);
    stored : (res * res,) order depths of the whole map (+inf = empty);
    world_scale : None for a world map from the light's centre (the scales
    come from stored depths, :func:`scale_of_depth`), or a callable(mean
    blocker order depth (k,)) -> filter scale (k,) (PSM: through world
    space), in which case the search counts every nearer texel (no cone test).
    """
    k = len(block.u)
    lit = np.ones(k, dtype=np.float32)
    if k == 0:
        return lit
    if soft.mode == "pcss":
        a, b, norm = unit_taps(soft.search, soft.shape, sel_ids, soft.light, soft.seed, SEARCH_SALT)
        count = np.zeros(k)
        total = np.zeros(k)
        for i in range(soft.search):           # the search taps, each vectorized over the block
            depth, threshold = block.tap(a[:, i], b[:, i], scale, stored)
            if world_scale is None:            # ... inside the cone at its own depth
                limit = block.sign * accept_depth(block.m.projection, block.depth, norm[:, i] * scale)
                threshold = np.minimum(threshold, limit)
            blocked = depth < threshold
            count += blocked
            total += np.where(blocked, depth, 0.0)
        found = np.nonzero(count > 0)[0]
        if len(found) == 0:
            return lit
        mean = total[found] / count[found]
        if world_scale is None:
            d_b = block.sign * mean
            f_scale = np.maximum(scale_of_depth(block.m.projection, block.depth[found], d_b), 0.0)
        else:
            f_scale = np.maximum(world_scale(found, mean), 0.0)
        sub = _subset(block, found)
        lit[found] = _filter(sub, soft, sel_ids[found], f_scale, stored)
        return lit
    return _filter(block, soft, sel_ids, scale, stored)


def _filter(block, soft, sel_ids, scale, stored):
    a, b, _ = unit_taps(soft.taps, soft.shape, sel_ids, soft.light, soft.seed, FILTER_SALT)
    acc = np.zeros(len(block.u), dtype=np.float32)
    for i in range(soft.taps):                 # the filter taps, each vectorized over the block
        depth, threshold = block.tap(a[:, i], b[:, i], scale, stored)
        acc += threshold <= depth
    return acc / np.float32(soft.taps)


def _subset(block, idx):
    sub = object.__new__(Block)
    sub.m, sub.res, sub.sign, sub.perspective = block.m, block.res, block.sign, block.perspective
    for name in ("u", "v", "front", "depth", "gu", "gv", "threshold_bias", "k1u", "k1v", "k2u", "k2v"):
        setattr(sub, name, getattr(block, name)[idx])
    return sub


def search_extent(soft, project, points, sel=None):
    """Per sample the search region's half-extent along the two image axes of ``project``
    (points (3, K) -> (x, y) in any linear image units), (ea, eb) (K,) each: its bounding box."""
    e1, e2, s = soft.e1, soft.e2, soft.scale
    if sel is not None:
        e1, e2, s = e1[:, sel], e2[:, sel], s[sel]
    k1u, k1v, k2u, k2v = kernel_texels(project, points, e1, e2)
    return s * (np.abs(k1u) + np.abs(k2u)), s * (np.abs(k1v) + np.abs(k2v))
