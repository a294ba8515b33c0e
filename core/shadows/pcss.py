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

The patch becomes texels by the map's Jacobian at p (the exact derivative of
a world map's projection, :meth:`~core.shadows.shadow_map.DepthMap.texel_jacobian`;
central differences through PSM's virtual camera, :func:`kernel_texels`): two
texel vectors k1, k2 per sample, so a tap (a, b) at scale s reads the texel
at (u, v) + s (a k1 + b k2).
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
(:func:`nearest_caster_depth`: a scene-wide lower bound): s_search =
s(D_min).  One caster near the light anywhere would make every search wide,
so each is then narrowed by the depths its own region holds
(:func:`narrowed`, over a :class:`DepthPyramid`; sound: no blocker is lost).
A texel of the search region counts as a blocker when it fails the depth
test *and* lies inside the cone at its own depth d, |(a, b)| s_search <=
s(d) (Fernando counts every nearer texel of the region; the test keeps
casters beside the cone out of the mean).  No blocker: S = 1 and no filter
is run.  Then the filter: ``pcss_filter_samples`` taps at scale s(d_b) for the
blockers' mean stored depth d_b (at most s_search); S is the fraction that
pass.  The pyramid also gives exact shortcuts (:data:`SHORTCUTS`; the same
S either way, tested against the plain tap loop): a sample whose region
holds no texel that can fail its test is lit; one whose every texel fails
it, and whose deepest texel lies inside the cone of its nearest tap (so
that some tap counts), is in the umbra; and a sample whose region's
nearest depth lies beyond the cone depth of its nearest tap is lit
(:func:`outside_cone`: a tilted receiver's own depths span more than its
bias, so the depth test's bounds cannot decide it, but they lie outside
the cone).

The taps
--------
Both sets of taps are the rank-1 lattice of :mod:`core.shadows.light_samples`
(the ray tracer's own pattern: stratified along one axis, gaps below 1.7 / N
along the other).  On a square (square and rectangle lights) it is shifted
per sample by a hash of the sample, the light's name and
``soft_shadow_seed`` (Cranley-Patterson rotation) and mapped linearly; on a
disk (disks, ellipses, spheres, suns) it is Shirley and Chiu's concentric
map of the lattice, rotated per sample by the hash's angle (a rotated disk:
the cosines per sample, not per tap).  The search and the filter get
different shifts.  Deterministic; neighbouring pixels get independent
patterns, so few taps give fine noise, not bands.  A tap reads the texel
that holds its point (nearest; no bilinear weights).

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
half-width; taps beyond a map are lit, as the hard lookup's are.  An area
light's map from its centre holds no depth of a surface turned away from
the centre (only the light's rim reaches it): such samples are taken as
unblocked (``SoftFilter.rim_only``).  PSM: what carries over and what does
not is in docs/shadows.md and :meth:`core.shadows.shadow_map.LightMaps.world_scale`.
"""

from __future__ import annotations

import math

import numpy as np

from .. import raster, threads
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
WHOLE_FRACTION = 0.8       # regions reaching more of a map's tiles than this: the map is rendered whole
SHORTCUTS = True           # the pyramid's exact lit and umbra shortcuts (off: every sample runs its taps)
BOX_GROW, BOX_PAD = 1.001, 0.0625   # the boxes of the shortcuts: a margin for the taps' rounding (box)
FINE_BOUNDS = True          # the cone shortcut's search reads nine finer blocks of the pyramid, not four
THRESHOLD_SLACK = 2.0 ** -20        # the shortcuts' threshold bounds: a margin for a tap's rounding
SEARCH_ROUNDS = 2          # rounds of narrowing a search by the depths its region holds (narrowed)
TAP_CHUNK = 1 << 16        # samples per piece of the tap loops (None: the whole block at once)
NARROW_TEXELS = 8.0        # a search region narrower than this (texels) is not narrowed
FD_STEP = 1e-3             # central-difference step of the kernel's Jacobian, x the shape's half-axes
SEARCH_SALT, FILTER_SALT = 0x5EA4C4, 0xF117E4   # distinct shifts of the two sets of taps
WIDEN_PER_CHUNK = 1 << 14  # samples per piece of SoftFilter.widen's bounds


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
    e1, e2 : (3, K) float64, the shape's half-axes at each sample (world vectors; a sphere's are
        made on first use, :meth:`axes` makes those of some samples)
    scale : (K,) float64, s_search (pcss) or the fixed filter scale (pcf_sized)
    search, taps : int, the number of search and filter taps
    seed : int, soft_shadow_seed
    sample_ids : (K,) int64, the samples' indices (the taps' per-sample shift), set by the technique
    rim_only : None, or (K,) bool for an area light: the sample's tangent plane hides the light's
        centre (only a rim of the light reaches it; see :func:`soft_lookup`)
    """

    def __init__(self, light, geometry, points, normals, mode, search, taps, seed, offsets=None):
        """``offsets``: None, or the light's plane offsets of every triangle
        (:func:`plane_offsets`, made once per light by its fit)."""
        self.light, self.mode = light, mode
        self.search, self.taps, self.seed = int(search), int(taps), int(seed)
        k = points.shape[1]
        self.sample_ids = np.arange(k, dtype=np.int64)
        self.rim_only = None
        rows = None
        if isinstance(light, AreaLight):
            # The samples from the centre, v = p - c, and their depth along the light's normal, made once
            # (light_depth's, nearest_caster_depth's).  The rim: n . (c - p) <= 0, i.e. n . v >= 0 (the
            # same sums negated, exactly).
            v = points - np.asarray(light.position, dtype=np.float64)[:, None]
            rows = v, raster.blocked_product(np.asarray(light.direction), v)
            self.rim_only = normals[0] * v[0] + normals[1] * v[1] + normals[2] * v[2] >= 0
        self.shape = "square" if isinstance(light, AreaLight) and light.shape in ("square", "rectangle") \
            else "disk"
        # A sphere's axes differ per sample: made per block of samples on the render's threads
        # (axes), not here in one pass; an area light's and a sun's are one pair (block_axes), repeated
        # per sample only where a (3, K) row is asked for (e1, e2).
        self.points = points
        self._axes = None
        self._pair = None if self.per_sample_axes else constant_axes(light)
        if rows is not None:
            d_r = rows[1]
        else:
            d_r = light_depth(light, points) if isinstance(light, DirectionalLight) else _sphere_depth(light, points)
        d_min = nearest_caster_depth(light, geometry, points, offsets, rows)
        if isinstance(light, DirectionalLight):
            reach = np.maximum(d_r - d_min, 0.0)
            self.scale = reach if mode == "pcss" else 0.5 * reach
        else:
            if not isinstance(light, AreaLight):      # a blocker is never inside the sphere
                d_min = max(d_min, light.radius)
            d_min = max(d_min, 1e-9 * float(d_r.max(initial=1.0)))
            self.scale = np.maximum(d_r - d_min, 0.0) / d_min if mode == "pcss" else np.ones(k)

    def __len__(self):
        return len(self.scale)

    @property
    def per_sample_axes(self):
        """True when the half-axes differ from sample to sample (a point or spot light's sphere)."""
        return not isinstance(self.light, (AreaLight, DirectionalLight))

    @property
    def e1(self):
        return self._every_axes()[0]

    @property
    def e2(self):
        return self._every_axes()[1]

    def _every_axes(self):
        if self._axes is None:
            self._axes = half_axes(self.light, self.points)
        return self._axes

    def block_axes(self, sel):
        """The half-axes (e1, e2) of the samples ``sel`` (a slice, or indices): (3, 1) columns when they
        are the same for every sample (an area light, a sun: the values :attr:`e1` repeats), else
        :meth:`axes`.  Elementwise arithmetic on them gives each sample what its own column would."""
        if self._pair is not None:
            return tuple(e[:, None] for e in self._pair)
        return self.axes(sel)

    def axes(self, sel):
        """The half-axes (e1, e2) (3, k) of the samples ``sel`` (a slice, or indices): per sample
        (elementwise), the values of :attr:`e1` and :attr:`e2` there."""
        if self._axes is None and self.per_sample_axes:
            return half_axes(self.light, self.points[:, sel] if isinstance(sel, slice)
                             else np.take(self.points, sel, axis=1))
        e1, e2 = self._every_axes()
        if isinstance(sel, slice):
            return e1[:, sel], e2[:, sel]
        return np.take(e1, sel, axis=1), np.take(e2, sel, axis=1)

    def scale_of_world(self, receivers, blockers):
        """The patch scale s (k,) of blocker points for receivers, both (3, k) world rows:
        (D_r - D) / D in the light's measure (:func:`light_depth`), d_r - d_b for a sun."""
        d_r, d_b = light_depth(self.light, receivers), light_depth(self.light, blockers)
        if isinstance(self.light, DirectionalLight):
            return d_r - d_b
        return (d_r - d_b) / np.maximum(d_b, 1e-300)

    def widen(self, probe, base, points, sel=None, image=None):
        """The factor (1 .. MAX_WIDEN) by which a perspective map like ``probe`` (a DepthMap; its
        field of view does not matter) of half-width ``base`` (tan units) must grow to hold the
        search regions of the samples ``sel`` (None: all), the world rows of every sample being
        ``points`` (3, K).  ``image``: ``probe.image(points, with_view=True)``, when the caller has it
        (``sel`` None).  In pieces of :data:`WIDEN_PER_CHUNK` samples (temporaries that stay in cache).
        """
        n = len(self.scale) if sel is None else len(sel)
        per_texel = 2.0 * probe.tan_half / probe.resolution        # tan units per texel

        def rows(idx):                # the samples idx (positions among sel) of every sample's rows
            return np.take(points, idx if sel is None else np.take(sel, idx), axis=1)

        def reach(idx):               # the samples idx's exact extent in tan units (elementwise: the same values)
            p = rows(idx)
            x, y, v = probe.image(p, with_view=True)
            e1, e2 = self.block_axes(idx if sel is None else np.take(sel, idx))
            k1u, k1v, k2u, k2v = probe.texel_jacobian(p, e1, e2, v)
            si = np.take(self.scale, idx if sel is None else np.take(sel, idx))
            ex = si * (np.abs(k1u) + np.abs(k2u)) * per_texel
            ey = si * (np.abs(k1v) + np.abs(k2v)) * per_texel
            return float(np.max(np.maximum(np.abs(x) + ex, np.abs(y) + ey), initial=0.0))

        # Only the samples that can hold the largest extent are measured: per texel a world vector e
        # at view depth d moves the image by at most |e| (1 + |x|) / d (texel_jacobian), so with
        # m = max(|x|, |y|) the extent is at most m + s (|e1| + |e2|) (1 + m) / d (|e1| + |e2| from
        # the light, with a margin for rounding).  The largest exact extent of the samples of the
        # top bounds rules out every sample bounded below it.
        bound = np.empty(n)
        length = axes_length(self.light) * (1.0 + 1e-6)
        for a, b in threads.ranges(n, WIDEN_PER_CHUNK):
            if image is None:
                x, y, view = probe.image(points[:, a:b] if sel is None else rows(np.arange(a, b)), with_view=True)
            else:
                x, y, view = image[0][a:b], image[1][a:b], tuple(c[a:b] for c in image[2])
            s = self.scale[a:b] if sel is None else np.take(self.scale, sel[a:b])
            depth = -view[2]
            m = np.maximum(np.abs(x), np.abs(y))
            with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
                part = (s * length) / depth
                part *= 1.0 + m
                part += m
            part[~((depth > 0) & np.isfinite(part))] = np.inf
            bound[a:b] = part
        top = np.argpartition(bound, len(bound) - 64)[-64:] if len(bound) > 64 else np.arange(len(bound))
        need = reach(np.sort(top))
        if math.isfinite(need):       # every sample that can reach it (the top's largest among them), NaN kept
            need = reach(np.nonzero(bound >= need)[0])
        if not math.isfinite(need):
            return MAX_WIDEN
        return min(max(need / base, 1.0), MAX_WIDEN)

    def world_extent(self, axes):
        """The largest half-extent (world units) of the samples' search regions along the rows of
        ``axes`` (2, 3) (an orthographic map's image axes)."""
        ext = 0.0
        if self._pair is None:
            e1, e2 = self.e1, self.e2
        else:   # the one pair as (3, K) views of its columns: no rows repeated in memory (8 MB each at 330k
            # samples, on fresh pages); each block of the product is then made of the same values
            e1, e2 = (np.broadcast_to(e[:, None], (3, len(self.scale))) for e in self._pair)
        for row in axes:
            r = np.asarray(row, dtype=np.float64)
            e = self.scale * (np.abs(raster.blocked_product(r, e1)) + np.abs(raster.blocked_product(r, e2)))
            ext = max(ext, float(e.max(initial=0.0)))
        return ext


def axes_length(light):
    """|e1| + |e2| of :func:`half_axes` (the same for every sample), float."""
    if isinstance(light, AreaLight):
        return 0.5 * (light.size * float(np.linalg.norm(light.axis_x))
                      + light.size_y * float(np.linalg.norm(light.axis_y)))
    if isinstance(light, DirectionalLight):
        return 2.0 * math.tan(math.radians(0.5 * light.angle_deg))
    return 2.0 * light.radius


def constant_axes(light):
    """The half-axes e1, e2 (3,) float64 of an area light or a sun, the same at every sample (None for
    a point or spot light's sphere, whose axes turn with the sample)."""
    if isinstance(light, AreaLight):
        return 0.5 * light.size * np.asarray(light.axis_x), 0.5 * light.size_y * np.asarray(light.axis_y)
    if isinstance(light, DirectionalLight):      # one frame (elementwise: each sample's)
        t, b = light_samples._frame(np.asarray(light.direction, dtype=np.float64)[:, None])
        size = math.tan(math.radians(0.5 * light.angle_deg))
        return (size * t)[:, 0], (size * b)[:, 0]
    return None


def half_axes(light, points):
    """The shape's half-axes e1, e2 (3, K) at the samples ``points`` (3, K) (module docstring)."""
    k = points.shape[1]
    pair = constant_axes(light)
    if pair is not None:                          # one pair, repeated
        return tuple(np.repeat(e[:, None], k, axis=1) for e in pair)
    v = points - np.asarray(light.position, dtype=np.float64)[:, None]
    w = v / np.maximum(np.sqrt(_norm2(v)), 1e-300)
    t, b = light_samples._frame(w)
    return light.radius * t, light.radius * b


def _norm2(v):
    """|v|^2 (K,) of (3, K) rows: the rows added in order, as (v * v).sum(axis=0) does, without its
    strided reduction."""
    return v[0] * v[0] + v[1] * v[1] + v[2] * v[2]


def light_depth(light, points):
    """The samples' depth (K,) in the light's own measure: distance to the centre (sphere), to the
    light's plane (area), or along the light's direction (sun)."""
    if isinstance(light, DirectionalLight):
        return raster.blocked_product(np.asarray(light.direction), points)
    v = points - np.asarray(light.position, dtype=np.float64)[:, None]
    if isinstance(light, AreaLight):
        return raster.blocked_product(np.asarray(light.direction), v)
    return np.sqrt(_norm2(v))


def _sphere_depth(light, points):
    """:func:`light_depth` of a point or spot light, in pieces of WIDEN_PER_CHUNK samples (the same
    values: per sample; no (3, K) temporaries on fresh pages)."""
    out = np.empty(points.shape[1])
    c = np.asarray(light.position, dtype=np.float64)[:, None]
    for a, b in threads.ranges(points.shape[1], WIDEN_PER_CHUNK):
        v = points[:, a:b] - c
        np.sqrt(_norm2(v), out=out[a:b])
    return out


def nearest_caster_depth(light, geometry, points, offsets=None, rows=None):
    """A lower bound of the depth (:func:`light_depth`) of every caster that can shade one of the
    samples ``points`` (3, K), float.

    Sun: the smallest vertex depth along the light (exact: depth is linear
    on a triangle).  Sphere: per triangle the larger of its plane's distance
    to the centre and its mesh's bounding box's (both lower bounds of the
    triangle's distance), :func:`nearest_caster_distance`.  Area light: the
    larger of two bounds.  Along its normal, the smallest vertex depth of
    the triangles with a vertex in front of it (one wholly behind cannot
    block; one crossing its plane gives 0, as a large ground under a tilted
    light does).  And from the distance: a caster x that shades a sample
    lies in the cone from that sample to the light, so at depth d it is
    within h + d T of the light's axis (h the light's half-diagonal, T the
    largest tan of a sample's angle off the axis), hence
    |x - c| <= d sqrt(1 + T^2) + h and d >= (|x - c| - h) / sqrt(1 + T^2).
    ``offsets``: see :func:`nearest_caster_distance`; ``rows``: None, or an area light's (v, d) of the
    samples, v = points - c (3, K) and d (K,) its :func:`light_depth`, when the caller has them.
    """
    valid = geometry.valid
    if not valid.any():
        return math.inf
    if isinstance(light, DirectionalLight):
        tris = geometry.triangles if valid.all() else geometry.triangles[valid]       # (no copy of them all)
        return float(np.take(raster.blocked_product(geometry.positions, np.asarray(light.direction, dtype=np.float64)),
                             tris).min())
    c = np.asarray(light.position, dtype=np.float64)
    distance = nearest_caster_distance(c, geometry, offsets)
    if not isinstance(light, AreaLight):
        return distance
    direction = np.asarray(light.direction, dtype=np.float64)
    depth = raster.blocked_product(geometry.positions, direction) - float(direction @ c)        # per vertex
    tris = geometry.triangles if valid.all() else geometry.triangles[valid]
    d0, d1, d2 = (np.take(depth, tris[:, j]) for j in range(3))                  # per corner, (F,) each
    front = np.maximum(np.maximum(d0, d1), d2) > 0                               # a vertex in front
    if not front.any():
        return math.inf
    plane = float(max(np.minimum(np.minimum(d0, d1), d2)[front].min(), 0.0))
    v, d = (points - c[:, None], None) if rows is None else rows
    d = raster.blocked_product(direction, v) if d is None else d
    lateral = np.sqrt(np.maximum(_norm2(v) - d * d, 0.0))
    front = d > 0
    t = float((lateral[front] / d[front]).max(initial=0.0))
    h = 0.5 * math.hypot(light.size, light.size_y)
    return max(plane, (distance - h) / math.sqrt(1.0 + t * t))


def plane_offsets(geometry, position):
    """n . c - d (F,) float64 of every triangle's plane for the point c = ``position`` (3,): the signed
    distance of a point light from each plane.  A light's fit (:func:`core.shadows.shadow_map.depth_range`,
    :func:`nearest_caster_distance`) and its casters (:func:`core.shadows.shadow_map.caster_triangles`)
    read the same array, made once per light (a pass over every triangle)."""
    return raster.blocked_product(geometry.face_normal, np.asarray(position, dtype=np.float64)) - geometry.plane_d


def plane_gaps(geometry, position, offsets=None):
    """|n . c - d| (F',) float64 of the valid triangles' planes for the point c = ``position``: from
    ``offsets`` (:func:`plane_offsets`) when every triangle is valid, else over the valid ones (as
    before: their own product, the same values in any block of rows)."""
    if offsets is not None and geometry.valid.all():
        return np.abs(offsets)
    valid = geometry.valid
    every = bool(valid.all())
    normal, plane_d = (geometry.face_normal, geometry.plane_d) if every else (geometry.face_normal[valid],
                                                                           geometry.plane_d[valid])
    return np.abs(raster.blocked_product(normal, np.asarray(position, dtype=np.float64)) - plane_d)


def nearest_caster_distance(c, geometry, offsets=None):
    """A lower bound of the distance from the point c (3,) to every valid triangle, float: per
    triangle the larger of its plane's distance and its mesh's bounding box's.  ``offsets``: None,
    or :func:`plane_offsets` of c (made once per light, read here)."""
    valid = geometry.valid
    box = np.zeros(len(geometry.vertex_ranges))
    for i, bounds in enumerate(geometry.mesh_bounds):             # per mesh: its box's distance
        if bounds is not None:
            box[i] = np.sqrt((np.maximum(np.maximum(bounds[0] - c, c - bounds[1]), 0.0) ** 2).sum())
    mesh = geometry.mesh_id if valid.all() else geometry.mesh_id[valid]
    return float(np.maximum(np.take(box, mesh), plane_gaps(geometry, c, offsets)).min())


# --------------------------------------------------------------------------
# the taps
# --------------------------------------------------------------------------

def unit_taps(n, shape, sample_ids, light, seed, salt, dtype=np.float64, with_norm=True):
    """The n taps on the unit shape, and each sample's own placement of them.

    Returns (taps, rotation); ``taps`` yields (a, b, norm) of tap 0, 1, ...
    n - 1 in turn.  For a square, a, b (k,) are the lattice shifted per
    sample (Cranley-Patterson) and mapped to [-1, 1]^2, rotation None; for a
    disk, a, b are scalars, the lattice's concentric map, the same for every
    sample, and rotation = (cos, sin) (k,) of each sample's angle (a rotated
    disk: two cosines per sample, not per tap).  norm: |(a, b)| in the
    shape's norm (max for a square, Euclidean for a disk), a's shape (None
    for a square when not ``with_norm``).
    """
    shift = light_samples.rotations(sample_ids, light, int(seed) ^ salt)
    pattern = light_samples.lattice(n)
    if shape == "square":
        return _square_taps(pattern, shift, dtype, with_norm), None
    a, b, norm = disk_taps(n, dtype)
    angle = 2.0 * math.pi * shift[0]
    return zip(a, b, norm), (np.cos(angle).astype(dtype), np.sin(angle).astype(dtype))


def _square_taps(pattern, shift, dtype, with_norm):
    """(a, b, norm) (k,) ``dtype`` of each square tap in turn: frac(pattern + shift)
    (light_samples.unit_square_points) mapped to [-1, 1]^2.  Made as the tap loop reaches each
    tap, into the same three rows (each valid until the next tap): no (n, k) arrays of every tap
    to write and read back."""
    k = shift.shape[1]
    a, b = np.empty(k, dtype=dtype), np.empty(k, dtype=dtype)
    norm = np.empty(k, dtype=dtype) if with_norm else None
    for i in range(pattern.shape[1]):
        for out, p, sh in ((a, pattern[0, i], shift[0]), (b, pattern[1, i], shift[1])):
            u = (p + sh).astype(dtype)
            u -= np.floor(u)
            np.multiply(u, 2.0, out=out)
            out -= 1.0
        if with_norm:
            np.maximum(np.abs(a), np.abs(b), out=norm)
        yield a, b, norm


def disk_taps(n, dtype=np.float64):
    """The n taps on the unit disk before each sample's rotation: (a, b, norm), (n,) ``dtype`` each
    (the lattice's concentric map; :func:`unit_taps`)."""
    pattern = light_samples.lattice(n)
    a, b = (x.astype(dtype) for x in light_samples._concentric(pattern[0], pattern[1]))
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


def accept_depth(projection, d_r, s, out=None):
    """The largest stored depth whose cone at p is at least s wide (the inverse of scale_of_depth).
    ``out``: None, or an array to write it into (it may be ``s`` itself: the same steps in place)."""
    if out is None:
        if projection == "perspective":
            return d_r / (1.0 + s)
        return d_r - s
    if projection == "perspective":
        np.add(s, 1.0, out=out)
        return np.divide(d_r, out, out=out)
    return np.subtract(d_r, s, out=out)


class DepthPyramid:
    """The smallest and largest stored order depth over blocks of 2^L x 2^L texels, L = 0, 1, ...

    For the exact shortcuts of :func:`soft_lookup` and :func:`narrowed`: a sample none of whose
    region's texels can fail its test is lit without a tap, one all of
    whose texels fail it is in the umbra.  Texels beyond the map count as
    +inf (lit) for the smallest depth; blocks are padded with +inf (min) and
    -inf (max) where the side is odd.
    """

    def __init__(self, stored, resolution, window=None):
        """``window``: None, or (y0, y1, x0, x1), the texels outside which every stored depth is +inf
        (a map rendered in tiles): the levels are reduced inside it only and written straight into
        :attr:`pairs`, whose blocks beyond it are +inf both ways (as their texels are)."""
        texels = stored.reshape(resolution, resolution)
        dtype = texels.dtype
        sides, n = [], resolution
        while n > 1:                  # each level pads an odd side (+inf smallest, -inf largest) and halves
            n = -(-n // 2)
            sides.append(n)
        # Levels 1, 2, ... in one array (level l starts at offsets[l - 1]): one gather for any mix of
        # levels.  Level 0 (the texels) is left out, not copied: a region of up to 2 texels lies in at
        # most two blocks of level 1 as well.
        self.sides = np.array(sides or [1], dtype=np.int64)
        self.offsets = np.concatenate([[0], np.cumsum(self.sides * self.sides)[:-1]])
        self.inv = np.ldexp(1.0, -np.arange(1, len(self.sides) + 1))          # 1 / 2^level, exact
        self.count = int((self.sides * self.sides).sum())
        self.dtype = dtype
        # Each block's (smallest, -largest) side by side, gathered as one item of twice the size:
        # one gather and one minimum per block for both bounds, from one cache line.
        pairs = np.empty((self.count, 2), dtype=dtype)
        self.pairs = pairs.reshape(-1).view(np.complex128 if dtype == np.float64 else np.uint64)
        if not sides:                 # a 1 x 1 map: its one texel is its own block
            pairs[:, 0] = texels.reshape(-1)
            np.negative(texels.reshape(-1), out=pairs[:, 1])
            return
        empty = np.array([np.inf, -np.inf], dtype=dtype).view(self.pairs.dtype)[0]   # a block of +inf texels only
        y0, y1, x0, x1 = (0, resolution, 0, resolution) if window is None else window
        if y1 <= y0 or x1 <= x0:
            self.pairs.fill(empty)
            return
        lo = hi = texels[y0:y1, x0:x1]
        side = resolution
        for s, start in zip(sides, self.offsets):
            ny0, ny1, nx0, nx1 = y0 // 2, -(-y1 // 2), x0 // 2, -(-x1 // 2)     # the window one level up
            if (2 * ny0, 2 * ny1, 2 * nx0, 2 * nx1) != (y0, y1, x0, x1):
                # Its blocks reach a row or column beyond the window (+inf texels) or beyond the side
                # (the padding: +inf smallest, -inf largest).
                r, c = 2 * (ny1 - ny0), 2 * (nx1 - nx0)
                wide_lo = np.full((r, c), np.inf, dtype)
                wide_hi = np.full((r, c), np.inf, dtype)
                wide_hi[side - 2 * ny0:] = -np.inf
                wide_hi[:, side - 2 * nx0:] = -np.inf
                inner = slice(y0 - 2 * ny0, y1 - 2 * ny0), slice(x0 - 2 * nx0, x1 - 2 * nx0)
                wide_lo[inner], wide_hi[inner] = lo, hi
                lo, hi = wide_lo, wide_hi
            lo, hi = _halved(lo, np.minimum), _halved(hi, np.maximum)
            level = pairs[start:start + s * s].reshape(s, s, 2)
            level[ny0:ny1, nx0:nx1, 0] = lo
            np.negative(hi, out=level[ny0:ny1, nx0:nx1, 1])
            if (ny0, ny1, nx0, nx1) != (0, s, 0, s):             # the blocks beyond the window
                blocks = self.pairs[start:start + s * s].reshape(s, s)  # (one item per block: whole fills)
                blocks[:ny0] = empty
                blocks[ny1:] = empty
                blocks[ny0:ny1, :nx0] = empty
                blocks[ny0:ny1, nx1:] = empty
            y0, y1, x0, x1, side = ny0, ny1, nx0, nx1, s

    @classmethod
    def layout(cls, resolution):
        """A pyramid of a ``resolution`` map without depths: its levels' sides only, for
        :meth:`blocks` (which blocks a look-up will gather, before the map is drawn)."""
        p = object.__new__(cls)
        sides, n = [], resolution
        while n > 1:                  # as __init__ pads odd sides and halves
            n = -(-n // 2)
            sides.append(n)
        p.sides = np.array(sides or [1], dtype=np.int64)
        p.inv = np.ldexp(1.0, -np.arange(1, len(p.sides) + 1))
        p.count = int((p.sides * p.sides).sum())
        return p

    def blocks(self, u, v, ru, rv, fine=False):
        """The blocks :meth:`bounds` gathers: (level index (k,) intp, 1 / 2^(level index + 1), the
        level's side, bx0, bx1, by0, by1 (k,) block columns and rows, whole numbers in the dtype ``dt``,
        and ``dt``).  The blocks bx0 .. bx1 x by0 .. by1 hold every texel within ru, rv of (u, v)."""
        x0, x1 = np.floor(u - ru), np.floor(u + ru)
        y0, y1 = np.floor(v - rv), np.floor(v + rv)
        span = np.maximum(x1 - x0, y1 - y0)
        span += 1.0
        mantissa, exponent = np.frexp(span)                  # span = m 2^e, 0.5 <= m < 1
        exponent -= mantissa == 0.5                          # ceil(log2(span))
        if fine:
            exponent -= 1
        level = np.minimum(np.maximum(exponent, 1, out=exponent), len(self.sides), out=exponent)  # >= 1
        level -= 1
        # In the inputs' dtype: 2^-level scales exactly, and block indices are whole numbers, exact
        # while the flat index (level offset + row x side + column) stays below 2^24 (float32), else
        # in float64.
        dt = span.dtype if self.count <= 2 ** (np.finfo(span.dtype).nmant + 1) else np.float64
        level = level.astype(np.intp)
        inv, side = (np.take(t.astype(dt, copy=False), level) for t in (self.inv, self.sides))
        last = side - 1.0
        bx0, bx1, by0, by1 = (np.minimum(np.maximum(np.floor(np.multiply(c, inv, dtype=dt), out=c), 0.0, out=c),
                                         last, out=c) for c in (x0.astype(dt, copy=False), x1.astype(dt, copy=False),
                                                                y0.astype(dt, copy=False), y1.astype(dt, copy=False)))
        return level, inv, side, bx0, bx1, by0, by1, dt

    def _flat(self, u, v, ru, rv, fine):
        """The flat indices (into :attr:`pairs`) of the blocks :meth:`blocks` names, (k,) intp each:
        four, or nine (``fine``), in row order.

        The same blocks as :meth:`blocks`, the same whole numbers: the level is ceil(log2(span)) of
        the whole number span = max(x1 - x0, y1 - y0) + 1 >= 1 (ru, rv >= 0), which is the exponent
        of frexp(span - 1) (the bit length of span - 1).  The four ends are one (4, k) array: a few
        long passes instead of many short ones."""
        k = len(u)
        c = np.empty((4, k), dtype=np.result_type(u, ru))          # x0, y0, x1, y1
        np.subtract(u, ru, out=c[0])
        np.subtract(v, rv, out=c[1])
        np.add(u, ru, out=c[2])
        np.add(v, rv, out=c[3])
        np.floor(c, out=c)
        d = np.subtract(c[2:], c[:2])
        _, level = np.frexp(np.maximum(d[0], d[1], out=d[0]))       # ceil(log2(span))
        if fine:
            level -= 1
        np.minimum(np.maximum(level, 1, out=level), len(self.sides), out=level)
        level -= 1                                                   # the level's index
        # In the inputs' dtype: 2^-level scales exactly, and block indices are whole numbers, exact
        # while the flat index stays below 2^24 (float32), else in float64 (as :meth:`blocks`).
        dt = c.dtype if self.count <= 2 ** (np.finfo(c.dtype).nmant + 1) else np.float64
        c = c.astype(dt, copy=False)
        inv, side, base = (np.take(t.astype(dt, copy=False), level) for t in (self.inv, self.sides, self.offsets))
        c *= inv
        np.floor(c, out=c)
        np.maximum(c, 0.0, out=c)
        side_1 = side - 1.0
        np.minimum(c, side_1, out=c)
        bx0, by0, bx1, by1 = c
        cols, rows = (bx0, bx1), (by0, by1)
        if fine:                     # the middle block of three (or the last again)
            cols, rows = (bx0, np.minimum(bx0 + 1.0, bx1), bx1), (by0, np.minimum(by0 + 1.0, by1), by1)
        flat = []
        for r in rows:
            r = r * side
            r += base
            flat += [(r + col).astype(np.intp) for col in cols]
        return flat

    def bounds(self, u, v, ru, rv, highest=True, fine=False):
        """Smallest and largest stored depth (k,) over (a superset of) the texels that taps within
        ru, rv (k,) texels of (u, v) (k,) can read: four blocks of the level whose blocks span the region.
        ``highest`` False: the largest is not gathered (None in its place).  ``fine``: nine blocks of
        the level below (at most three span the region per axis): a tighter superset for twice the
        gathers."""
        flat = self._flat(u, v, ru, rv, fine)
        # (Every flat index is a block of its level, clamped on the pyramid: raster.gather's clip mode.)
        take, pairs, dtype, k = raster.gather, self.pairs, self.dtype, len(flat[0])
        both = take(pairs, flat[0]).view(dtype).reshape(k, 2)        # (smallest, -largest) per sample
        for f in flat[1:]:
            np.minimum(both, take(pairs, f).view(dtype).reshape(k, 2), out=both)
        lo = np.ascontiguousarray(both[:, 0])
        return lo, (np.negative(both[:, 1]) if highest else None)


def _halved(a, op, band=128):
    """op (np.minimum or np.maximum) over the 2 x 2 blocks of ``a`` (2R, 2C): (R, C).  Pairs of rows,
    then pairs of columns (strided views: no reduction over scattered axes), in bands of ``band``
    output rows on the render's threads (each band on its own: the same values on any thread)."""
    out = np.empty((a.shape[0] // 2, a.shape[1] // 2), dtype=a.dtype)

    def rows(r0):
        r1 = min(r0 + band, len(out))
        pairs = op(a[2 * r0:2 * r1:2], a[2 * r0 + 1:2 * r1:2])
        op(pairs[:, 0::2], pairs[:, 1::2], out=out[r0:r1])
    threads.parallel_map(rows, range(0, len(out), band), threads.current())
    return out


def _per_sample(a, k, dtype):
    """``a`` as a (k,) array of ``dtype`` (a (1,) or scalar value repeated)."""
    a = np.asarray(a, dtype=dtype)
    return a if a.shape == (k,) else np.repeat(a.reshape(-1)[:1], k)


class Block:
    """One block of samples in one map: what every tap of them needs.

    u, v : (k,) float64 texel coordinates; depth : (k,) view depth (> 0 in front);
    sign : +1, or -1 in a reversed map (order depth = sign x depth);
    gu, gv : signed depth slopes per texel (clamped at grazing angles);
    bias : (k,) c + slope bias of half a texel; front : (k,) bool;
    k1u, k1v, k2u, k2v : the kernel's texel vectors.
    """

    FIELDS = ("u", "v", "front", "depth", "gu", "gv", "bias", "lift0", "k1u", "k1v", "k2u", "k2v")

    def __init__(self, m, terms, signed, bias_constant, bias_slope, kernel, dtype=np.float64):
        self.m, self.res = m, m.resolution
        self.front = terms.front
        self.sign = -1.0 if m.reverse else 1.0
        clamp = np.minimum(1.0, 10.0 / np.maximum(terms.tan, 1e-300))   # MAX_SLOPE of the hard test
        gu, gv = signed[0] * clamp, signed[1] * clamp
        bias = bias_constant + bias_slope * 0.5 * (np.abs(gu) + np.abs(gv))
        # float32 (world maps): texel coordinates to 2^-10 texel at 16384, depths to 6e-8 relative,
        # far below the bias; the flat texel index is formed in int64.
        # (An orthographic map's kernel of a light whose axes are the same at every sample: (1,) each,
        # repeated per sample.)
        fields = (terms.u, terms.v, self.sign * terms.order, gu, gv, bias) + tuple(kernel)
        k = len(terms.u)
        (self.u, self.v, self.depth, self.gu, self.gv, self.bias,
         self.k1u, self.k1v, self.k2u, self.k2v) = (_per_sample(f, k, dtype) for f in fields)
        self.lift0 = np.asarray(gu * (0.5 - terms.u) + gv * (0.5 - terms.v), dtype=dtype)
        self.perspective = m.projection == "perspective"

    @classmethod
    def joined(cls, parts):
        """One block of the samples of ``parts`` (Blocks of one map, in order), their fields joined."""
        return parts[0]._made(lambda name: np.concatenate([getattr(p, name) for p in parts]))

    def _made(self, field):
        """A block of this one's map whose fields are ``field(name)`` (the arrays of its samples)."""
        block = object.__new__(Block)
        block.m, block.res, block.sign, block.perspective = self.m, self.res, self.sign, self.perspective
        for name in self.FIELDS:
            setattr(block, name, field(name))
        return block

    def subset(self, idx):
        """The block of the samples ``idx`` (int64, increasing) of this one (itself when that is all)."""
        if len(idx) == len(self.u):
            return self
        return self._made(lambda name: getattr(self, name)[idx])

    def piece(self, a, b):
        """The block of the samples a .. b - 1 of this one: views of its arrays (itself when that is all)."""
        if a == 0 and b == len(self.u):
            return self
        return self._made(lambda name: getattr(self, name)[a:b])

    def extent(self, scale):
        """The half-extent (ru, rv) (k,) in texels of the taps at ``scale`` (k,): the patch's box."""
        return (scale * (np.abs(self.k1u) + np.abs(self.k2u)), scale * (np.abs(self.k1v) + np.abs(self.k2v)))

    def inside(self, ru, rv):
        """(k,) bool: every tap within (ru, rv) texels of the sample lies in the map."""
        res = self.res
        return (self.front & (self.u - ru >= 0) & (self.u + ru < res - 1) & (self.v - rv >= 0)
                & (self.v + rv < res - 1))

    def thresholds(self, ru, rv):
        """The lowest and highest test threshold (k,) of any texel within (ru, rv) of the samples."""
        lift = np.abs(self.gu) * (ru + 1.0) + np.abs(self.gv) * (rv + 1.0)
        if self.perspective:
            t = lift / np.maximum(self.depth, 1e-300)
            near, far = self.depth / (1.0 + t), self.depth / (1.0 - np.minimum(t, PLANE_T_MAX))
        else:
            near, far = self.depth - lift, self.depth + lift
        # A margin of 2^-20 of the depths for the rounding of a tap's own plane (d^2 / (d - lift)).
        slack = (np.abs(near) + np.abs(far)) * THRESHOLD_SLACK
        near, far = near - slack, far + slack
        a, b = self.sign * near - self.bias, self.sign * far - self.bias
        return np.minimum(a, b), np.maximum(a, b)

    def placed(self, scale, rotation, ru, rv):
        """The taps' texel vectors at ``scale`` (k,), rotated per sample (``rotation`` (cos, sin) or None):
        (pu, qu, pv, qv), so that a tap (a, b) reads (u + a pu + b qu, v + a pv + b qv); and whether every
        tap of every sample lies in the map (``ru``, ``rv``: :meth:`extent`)."""
        k1u, k1v, k2u, k2v = self.k1u, self.k1v, self.k2u, self.k2v
        if rotation is not None:
            c, s = rotation
            k1u, k2u = c * k1u + s * k2u, c * k2u - s * k1u
            k1v, k2v = c * k1v + s * k2v, c * k2v - s * k1v
        res = self.res
        all_in = bool(len(self.u) and self.front.all() and (self.u - ru).min() >= 0 and (self.u + ru).max() < res
                      and (self.v - rv).min() >= 0 and (self.v + rv).max() < res)
        self.lift_max = PLANE_T_MAX * self.depth
        self.depth2 = self.depth * self.depth
        self.exact_index = 2 ** (np.finfo(self.u.dtype).nmant + 1)      # whole numbers below this are exact
        self._work = None
        return (scale * k1u, scale * k2u, scale * k1v, scale * k2v), all_in

    def work(self, dtype, stored_dtype):
        """The buffers every :meth:`tap` of this block (after :meth:`placed`) writes: (fx, fy, tmp) in
        ``dtype`` (the taps' vectors' and the block's: the filter's scales are float64), the flat
        texel index (intp) and the stored depths (``stored_dtype``)."""
        if self._work is None or self._work[0].dtype != dtype or self._work[4].dtype != stored_dtype:
            k = len(self.u)
            self._work = (np.empty(k, dtype), np.empty(k, dtype), np.empty(k, dtype), np.empty(k, np.intp),
                          np.empty(k, stored_dtype))
        return self._work

    def tap(self, vectors, all_in, a, b, stored):
        """Order depths stored at the taps (a, b) (scalars, or (k,) each) placed by ``vectors``
        (:meth:`placed`), +inf beyond the map, and the test's threshold there (the receiver's plane at
        the texel's centre less the bias): (stored (k,), threshold (k,)), both valid until the next tap
        (they may be the block's :meth:`work` buffers)."""
        pu, qu, pv, qv = vectors
        fx, fy, tmp, index, depth = self.work(np.result_type(pu, self.u), stored.dtype)   # (every tap's)
        np.multiply(a, pu, out=fx)               # u + a pu + b qu, summed in that order, in place
        fx += self.u
        fx += np.multiply(b, qu, out=tmp)
        np.floor(fx, out=fx)
        np.multiply(a, pv, out=fy)
        fy += self.v
        fy += np.multiply(b, qv, out=tmp)
        np.floor(fy, out=fy)
        res = self.res
        if all_in and res * res <= self.exact_index:
            flat = np.multiply(fy, res, out=tmp)        # row * res + column: whole numbers, exact in the dtype
            flat += fx
            np.copyto(index, flat, casting="unsafe")
            np.take(stored, index, out=depth, mode="clip")       # (every index is on the map)
        elif all_in:
            flat = fy.astype(np.int64)
            flat *= res
            flat += fx.astype(np.int64)
            depth = np.take(stored, flat)
        else:
            inside = self.front & (fx >= 0) & (fx < res) & (fy >= 0) & (fy < res)     # False for NaN
            flat = np.where(inside, fy, 0).astype(np.int64) * res + np.where(inside, fx, 0).astype(np.int64)
            depth = np.where(inside, np.take(stored, flat), np.inf)
        lift = np.multiply(self.gu, fx, out=fx)
        lift += np.multiply(self.gv, fy, out=fy)
        lift += self.lift0
        if self.perspective:       # d / (1 - t), t = lift / d at most PLANE_T_MAX
            np.minimum(lift, self.lift_max, out=lift)
            plane = np.divide(self.depth2, np.subtract(self.depth, lift, out=lift), out=lift)
        else:
            plane = lift
            plane += self.depth
        if self.sign < 0:
            plane = -plane
        plane -= self.bias
        return depth, plane


def soft_lookup(block, soft, sel_ids, scale, stored, pyramid, world_scale=None, record=None):
    """S (k,) float32 of one block of samples by the soft filter ``soft`` (pcf_sized or pcss).

    block : :class:`Block`; sel_ids : (k,) int64 sample ids (the taps' shifts);
    scale : (k,) float64, the search scale (pcss) or the filter scale (pcf_sized);
    stored : (res * res,) order depths of the whole map (+inf = empty);
    pyramid : its :class:`DepthPyramid` (exact shortcuts: no texel of a
    sample's region can fail the test, or every one does);
    world_scale : None for a world map from the light's centre (the scales
    come from stored depths, :func:`scale_of_depth`), or a callable(indices,
    mean blocker order depth (k,)) -> filter scale (k,) (PSM: through world
    space), in which case the search counts every nearer texel (no cone test).
    record : None, or a dict of two (k,) float64 arrays that receive, for
        the explain-picture, the search's scale after :func:`narrowed`
        ("search") and the filter's scale where a filter was placed
        ("filter"; NaN stays where no blocker was found, -inf marks the
        umbra shortcut).
    """
    k = len(block.u)
    lit = np.ones(k, dtype=np.float32)
    if k == 0:
        return lit
    if soft.mode != "pcss":
        lit[:] = _filter(block, soft, sel_ids, scale, stored, pyramid)
        if record is not None:
            record["filter"][:] = scale
        return lit
    scale = narrowed(block, scale, pyramid, world_scale)
    if record is not None:
        record["search"][:] = scale
    ru, rv = block.extent(scale)
    bx, by = box(ru), box(rv)
    # The cone shortcut (disks' taps in world maps) gains from the finer bounds; the others do not.
    cone = world_scale is None and SHORTCUTS and block.sign > 0 and soft.shape == "disk"
    lo, hi = pyramid.bounds(block.u, block.v, bx, by, fine=cone and FINE_BOUNDS)
    lowest, highest = block.thresholds(ru, rv)
    # Exact shortcuts: no texel in reach can block (lit), or every one fails the test (umbra:
    # some tap counts, so the filter runs, and its region lies inside the search's, so every
    # filter tap fails).  With the cone test, the tap of the smallest norm counts when the
    # deepest texel lies below its cone's depth.
    umbra = block.inside(bx, by) & (hi < lowest) & SHORTCUTS
    if world_scale is None and SHORTCUTS:
        nearest = nearest_norm(soft, block.u.dtype)
        umbra &= hi < block.sign * accept_depth(block.m.projection, block.depth, nearest * scale)
    lit[umbra] = 0.0
    if record is not None:
        record["filter"][umbra] = -np.inf
    ask = np.nonzero(((lo < highest) | (not SHORTCUTS)) & ~umbra)[0]
    if len(ask) == 0:
        return lit
    if cone:
        # Exact: a sample none of whose taps can pass the cone test is lit (no tap counts).  (A
        # square's shifted taps often hold one near its centre, which this cannot rule out.)
        near = outside_cone(block.m.projection, np.take(block.depth, ask), np.take(scale, ask),
                            disk_taps(soft.search, block.u.dtype)[2], np.take(lo, ask))
        ask = ask[~near]
        if len(ask) == 0:
            return lit
    sub, scale, ids = block.subset(ask), scale[ask], sel_ids[ask]
    ru, rv = ru[ask], rv[ask]
    count, total = _search_taps(sub, soft, ids, scale, ru, rv, stored, world_scale is None)
    found = np.nonzero(count > 0)[0]
    if len(found) == 0:
        return lit
    mean = total[found] / count[found].astype(np.float64)
    if world_scale is None:
        f_scale = scale_of_depth(sub.m.projection, sub.depth[found], sub.sign * mean)
    else:
        f_scale = world_scale(ask[found], mean)
    # The filter's region within the search's (exact for world maps: d_b >= D_min).
    f_scale = np.clip(np.where(np.isfinite(f_scale), f_scale, 0.0), 0.0, scale[found])
    lit[ask[found]] = _filter(sub.subset(found), soft, ids[found], f_scale, stored, pyramid)
    if record is not None:
        record["filter"][ask[found]] = f_scale
    return lit


def _pieces(n):
    """(a, b) ranges of at most :data:`TAP_CHUNK` samples over 0..n (the tap loops' pieces)."""
    size = n if TAP_CHUNK is None else TAP_CHUNK
    return [(a, min(a + size, n)) for a in range(0, n, max(size, 1))]


def _counter(n, k):
    """(k,) zeros to count up to n taps in: uint8 while n fits (a quarter of int32's passes)."""
    return np.zeros(k, dtype=np.uint8 if n <= 255 else np.int32)


def _search_taps(sub, soft, ids, scale, ru, rv, stored, cone):
    """The search's taps of the block ``sub``: (count (k,) of the taps that count as blockers
    (uint8 or int32, :func:`_counter`), total (k,) float64 of their stored depths, summed in tap
    order).  ``cone``: a tap counts only inside the cone at its own depth (world maps).  Run piece
    by piece (:data:`TAP_CHUNK` samples, views), each step into buffers reused from tap to tap;
    every step is per sample."""
    k = len(sub.u)
    count = _counter(soft.search, k)
    total = np.zeros(k)
    blocked = np.empty(k, dtype=bool)
    for a, b in _pieces(k):
        piece = sub.piece(a, b)
        taps, rotation = unit_taps(soft.search, soft.shape, ids[a:b], soft.light, soft.seed, SEARCH_SALT,
                                   sub.u.dtype)
        s = scale[a:b]
        vectors, all_in = piece.placed(s, rotation, ru[a:b], rv[a:b])
        c, t, bl = count[a:b], total[a:b], blocked[a:b]
        limit = None
        for ai, bi, ni in taps:                   # the search taps, each vectorized over the piece
            # (a, b, norm: (k,) rows for a square, scalars for a rotated disk)
            depth, threshold = piece.tap(vectors, all_in, ai, bi, stored)
            if cone:                              # ... inside the cone at its own depth (in place)
                if limit is None:
                    limit = np.empty(b - a, dtype=np.result_type(s, ni))
                np.multiply(s, ni, out=limit)
                accept_depth(sub.m.projection, piece.depth, limit, out=limit)
                if piece.sign < 0:
                    np.negative(limit, out=limit)
                np.minimum(threshold, limit, out=threshold)
            np.less(depth, threshold, out=bl)
            c += bl
            np.add(t, depth, out=t, where=bl)      # the blockers' depths, summed in tap order
    return count, total


def _filter_taps(sub, soft, ids, scale, ru, rv, stored):
    """The filter's taps of the block ``sub`` at ``scale``: the count (k,) of those that pass
    (uint8 or int32, :func:`_counter`); piece by piece, as :func:`_search_taps`."""
    k = len(sub.u)
    acc = _counter(soft.taps, k)
    passed = np.empty(k, dtype=bool)
    for a, b in _pieces(k):
        piece = sub.piece(a, b)
        taps, rotation = unit_taps(soft.taps, soft.shape, ids[a:b], soft.light, soft.seed, FILTER_SALT,
                                   sub.u.dtype, with_norm=False)
        vectors, all_in = piece.placed(scale[a:b], rotation, ru[a:b], rv[a:b])
        ac, pa = acc[a:b], passed[a:b]
        for ai, bi, _ in taps:                # the filter taps, each vectorized over the piece
            depth, threshold = piece.tap(vectors, all_in, ai, bi, stored)
            ac += np.less_equal(threshold, depth, out=pa)
    return acc


def box(r):
    """The half-extent (k,) of a box of texels that surely holds every tap within r (k,) texels of a
    sample: r with a margin (:data:`BOX_GROW`, :data:`BOX_PAD`) for the rounding of the taps' positions."""
    return r * BOX_GROW + BOX_PAD


def nearest_norm(soft, dtype):
    """A norm (``dtype`` scalar) at least that of the search tap nearest the centre, for every
    sample: a rotated disk's smallest norm, or a bound for the shifted squares
    (:func:`square_nearest_norm`)."""
    if soft.shape == "disk":
        return disk_taps(soft.search, dtype)[2].min()
    return np.asarray(square_nearest_norm(soft.search), dtype=dtype)[()]


_SQUARE_NEAREST = {}


def square_nearest_norm(n, grid=256):
    """An upper bound (float) of the smallest norm max(|a|, |b|) among the n square taps of
    :func:`unit_taps`, over every Cranley-Patterson shift.

    The smallest norm moves by at most 2 |shift change| (max norm; |2 frac(x) - 1| is continuous
    across the wrap), so its largest value on a grid of ``grid`` x ``grid`` cell centres plus
    2 x half a cell (and a little for float32 rounding) bounds it everywhere.  Cached per n.
    """
    if n not in _SQUARE_NEAREST:
        pattern = light_samples.lattice(n)
        shifts = (np.arange(grid) + 0.5) / grid
        u1 = np.abs(2.0 * np.mod(pattern[1][:, None] + shifts[None, :], 1.0) - 1.0)       # (n, grid)
        worst = 0.0
        for s0 in shifts:                       # one row of shifts at a time: (n, grid) arrays
            a = np.abs(2.0 * np.mod(pattern[0] + s0, 1.0) - 1.0)
            worst = max(worst, float(np.maximum(a[:, None], u1).min(axis=0).max()))
        _SQUARE_NEAREST[n] = min(worst + 1.0 / grid + 2.0 ** -12, 1.0)      # and float32 rounding
    return _SQUARE_NEAREST[n]


def outside_cone(projection, depth, scale, norm, lo):
    """(k,) bool: no search tap of the samples can pass the cone test, so none counts as a blocker
    and S = 1 without a tap (world maps from the light's centre: ``depth`` (k,) the receivers' view
    depths; ``scale`` (k,) the search's; ``norm`` (n,) a rotated disk's tap norms).

    A tap of norm n (|(a, b)|, :func:`unit_taps`) counts only where the
    stored depth is below L(n) = accept_depth(d_r, n s), which falls as n
    grows, so L of the smallest norm bounds every tap's; ``lo`` (k,) is the
    smallest depth of a box holding every tap's texel (the region's, with a
    margin, :meth:`DepthPyramid.bounds`).  lo >= L rules every tap out.  L
    is formed by the very operations of the tap loop and rounding is
    monotone, so the bound holds to the bit.  A receiver's own surface
    lies outside the cone unless the light grazes it, so this decides
    lit samples around casters, which the depth test's bounds cannot (a
    tilted receiver's own depths span more than its bias).
    """
    return lo >= accept_depth(projection, depth, norm.min() * scale)      # as the tap loop forms it


def _first_search(block, scale):
    """The search scales (k,) cut to the map's own size, and the region's half-extents (ax, ay) and
    their larger one (reach) per unit of scale (k,): where :func:`narrowed` starts."""
    ax = np.abs(block.k1u) + np.abs(block.k2u)
    ay = np.abs(block.k1v) + np.abs(block.k2v)
    reach = np.maximum(ax, ay)
    return np.minimum(scale, block.res / np.maximum(reach, 1e-30)).astype(scale.dtype), ax, ay, reach


def narrowing_boxes(block, scale, layout, ok=None, runs=False):
    """The texel boxes (x0, x1, y0, y1) (n,) int64, ends excluded, of the pyramid blocks that the first
    round of :func:`narrowed` gathers for the samples it narrows (``scale`` (k,): the search's,
    ``layout``: :meth:`DepthPyramid.layout` of the map; ``ok`` (k,) bool or None: only these samples).
    ``runs``: a run of samples in a row that read the same blocks gives one box (neighbours mostly
    do: the union of the boxes is the same, in a twentieth of the rows on the benchmark's lights).

    A map drawn only where it is read must hold these blocks whole: the smallest depth they hold
    sets the narrowed scale, so an undrawn texel in them (+inf) may narrow a search less than the
    whole map would, and move every tap.  Later rounds read blocks inside these (a region inside
    the first, so blocks of the same or a lower level, each inside one of the first's).
    """
    scale, ax, ay, reach = _first_search(block, np.asarray(scale).astype(block.u.dtype))
    wide = scale * reach > NARROW_TEXELS
    wide = np.nonzero(wide if ok is None else wide & ok)[0]
    if len(wide) == 0:
        return (np.zeros(0, dtype=np.int64),) * 4
    every = len(wide) == len(scale)            # (then no gathers: the same values)

    def pick(a):
        return a if every else np.take(a, wide)
    s_wide = pick(scale)
    level, _, _, bx0, bx1, by0, by1, _ = layout.blocks(pick(block.u), pick(block.v), s_wide * pick(ax),
                                                       s_wide * pick(ay))
    if runs and len(level) > 1:       # the first of each run of equal (level, blocks)
        new = level[1:] != level[:-1]
        for c in (bx0, bx1, by0, by1):
            new |= c[1:] != c[:-1]
        first = np.flatnonzero(new)
        first += 1
        first = np.concatenate([np.zeros(1, dtype=first.dtype), first])
        level, bx0, bx1, by0, by1 = (np.take(c, first) for c in (level, bx0, bx1, by0, by1))
    size = np.left_shift(np.int64(2), level.astype(np.int64))        # 2^(level index + 1) texels
    res = block.res
    return tuple(np.minimum(c.astype(np.int64) * size, res) for c in (bx0, bx1 + 1.0, by0, by1 + 1.0))


def narrowed(block, scale, pyramid, world_scale=None, rounds=None):
    """The search scales (k,) narrowed by the nearest depth their regions hold.

    A blocker at depth d lies in the region of scale s(d) (the cone at its
    depth), and d is at least the smallest depth d_lo the region of the
    current scale holds (:class:`DepthPyramid`), so s(d_lo) still covers
    every blocker: a few rounds shrink a search that the scene-wide bound
    D_min made wide (a caster near the light somewhere else) without losing
    any blocker.  The first region is cut to the map's own size.  PSM
    (``world_scale``) carries d_lo to world space along the sample's ray,
    as it does the blockers' mean.  Regions below :data:`NARROW_TEXELS`
    texels are left as they are.
    """
    rounds = SEARCH_ROUNDS if rounds is None else rounds
    scale, ax, ay, reach = _first_search(block, scale)
    for _ in range(rounds):
        wide = np.nonzero(scale * reach > NARROW_TEXELS)[0]
        if len(wide) == 0:
            break
        every = len(wide) == len(scale)            # (then no gathers: the same values)

        def pick(a, every=every, wide=wide):
            return a if every else np.take(a, wide)
        s_wide = pick(scale)
        lo, _ = pyramid.bounds(pick(block.u), pick(block.v), s_wide * pick(ax), s_wide * pick(ay), highest=False)
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            if world_scale is None:
                s = scale_of_depth(block.m.projection, pick(block.depth), block.sign * lo)
            else:
                s = world_scale(wide, lo)
        s = np.where(np.isfinite(lo) & np.isfinite(s), np.maximum(s, 0.0), 0.0)
        if every:
            scale = np.minimum(s_wide, s)
        else:
            scale[wide] = np.minimum(s_wide, s)
    return scale


def _filter(block, soft, sel_ids, scale, stored, pyramid):
    """S (k,) float32: the fraction of the filter's taps at ``scale`` that pass (with the shortcuts)."""
    out = np.ones(len(block.u), dtype=np.float32)
    ru, rv = block.extent(scale)
    bx, by = box(ru), box(rv)
    lo, hi = pyramid.bounds(block.u, block.v, bx, by)
    lowest, highest = block.thresholds(ru, rv)
    umbra = block.inside(bx, by) & (hi < lowest) & SHORTCUTS     # every texel in reach fails the test
    out[umbra] = 0.0
    ask = np.nonzero(((lo < highest) | (not SHORTCUTS)) & ~umbra)[0]
    if len(ask) == 0:
        return out
    acc = _filter_taps(block.subset(ask), soft, sel_ids[ask], scale[ask], ru[ask], rv[ask], stored)
    out[ask] = acc.astype(np.float32) / np.float32(soft.taps)
    return out


def order_depths(m, dtype, chunk=1 << 16, window=None, tiles=None):
    """The order depths of the whole rendered map ``m``, (res * res,) ``dtype``, +inf where empty:
    :meth:`~core.shadows.shadow_map.DepthMap.order_from_ndc` in cache-sized chunks of rows.
    ``window``: None, or (y0, y1, x0, x1) outside which the map holds no depth
    (:func:`tiles_window`): only it is converted (a cube face drawn in tiles is mostly empty).
    ``tiles``: None, or the :class:`core.raster.Tiles` the map was drawn in (depth-only, with that
    window): in each band of rows only the columns from its first to its last wanted tile are
    converted (a depth-only span is cut to run from the first to the last wanted tile it crosses,
    so the rest of the band holds no depth)."""
    z = m.z_ndc
    res = m.resolution
    y0, y1, x0, x1 = (0, res, 0, res) if window is None else window
    out = np.full(len(z), np.inf, dtype=dtype) if (y0, y1, x0, x1) != (0, res, 0, res) else np.empty(len(z), dtype)
    zz, oo = z.reshape(res, res), out.reshape(res, res)
    rows = max(chunk // max(x1 - x0, 1), 1)
    if tiles is None or window is None:
        items = [(a, min(a + rows, y1), x0, x1) for a in range(y0, y1, rows)]
    else:                            # bands of whole tile rows (y0 is a tile row's first), each its columns
        size = tiles.size
        rows = max(rows // size, 1) * size
        items = []
        for a in range(y0, y1, rows):
            b = min(a + rows, y1)
            cols = np.flatnonzero(tiles.mask[a // size:-(-b // size)].any(axis=0))
            if len(cols):
                items.append((a, b, max(int(cols[0]) * size, x0), min(int(cols[-1] + 1) * size, x1)))

    def convert(item):               # each band of rows on its own: the same values on any thread
        a, b, c0, c1 = item
        m.order_from_ndc(zz[a:b, c0:c1], out=oo[a:b, c0:c1], work=np.empty((b - a, c1 - c0)))
    threads.parallel_map(convert, items, threads.current())
    return out


def tiles_window(tiles, resolution):
    """(y0, y1, x0, x1): the texels of the bounding box of the wanted tiles of a
    :class:`core.raster.Tiles`, clipped to the map; (0, 0, 0, 0) when none is wanted."""
    rows, cols = tiles.mask.any(axis=1), tiles.mask.any(axis=0)
    if not rows.any():
        return 0, 0, 0, 0
    size = tiles.size
    y = np.flatnonzero(rows)
    x = np.flatnonzero(cols)
    return (int(y[0]) * size, min(int(y[-1] + 1) * size, resolution),
            int(x[0]) * size, min(int(x[-1] + 1) * size, resolution))


def region_tiles(resolution, blocks, size, narrowing=False):
    """The :class:`core.raster.Tiles` of ``size`` texels that the regions of the samples reach, or None
    when they reach more than :data:`WHOLE_FRACTION` of the map (render it whole).

    blocks : (Block, scale (k,)) pairs; a sample's region is the box of its
    taps at that scale (:meth:`Block.extent`, the search's for PCSS) and a
    texel of margin for rounding.  ``narrowing`` (PCSS): the pyramid blocks
    the search's narrowing reads as well (:func:`narrowing_boxes`), so that
    it narrows as over the whole map.  The boxes are summed into a
    difference grid of tiles (one bincount per corner) and integrated.
    """
    n = -(-resolution // size)
    side = n + 1
    layout = DepthPyramid.layout(resolution) if narrowing else None
    shift = size.bit_length() - 1 if size & (size - 1) == 0 else None     # size = 2^shift
    last = (resolution - 1) // size

    def tile(c, d):
        """clip(floor(c + d), 0, resolution - 1) // size (k,) intp, ``c`` (k,) float64 overwritten: for
        a size 2^shift as floor((c + d) / size) clipped to the last tile (the same integers: the
        division by a power of two is exact, and floor(floor(x) / size) = floor(x / size))."""
        c += d
        if shift is None:
            return np.clip(np.floor(c), 0, resolution - 1).astype(np.intp) // size
        c *= 1.0 / size
        np.floor(c, out=c)
        np.maximum(c, 0.0, out=c)
        np.minimum(c, last, out=c)
        return c.astype(np.intp)

    def corners(item):               # one block's boxes as +-1 counts at their corners (integers)
        blk, scale = item
        ok = blk.front & np.isfinite(blk.u) & np.isfinite(blk.v)
        # The half-extents as Block.extent forms them (the kernel's dtype, then x scale), and the box's
        # ends, each once (float64; u, v converted exactly).  Out of the map, behind the view, NaN or an
        # infinite u, v: not kept (every comparison of a NaN end is False; an infinite u gives an
        # infinite or NaN end on the map's far side).
        ax, ay = np.abs(blk.k1u), np.abs(blk.k1v)
        ax += np.abs(blk.k2u)
        ay += np.abs(blk.k2v)
        ru, rv = scale * ax, scale * ay
        lo_u, hi_u = np.subtract(blk.u, ru, dtype=np.float64), np.add(blk.u, ru, dtype=np.float64)
        lo_v, hi_v = np.subtract(blk.v, rv, dtype=np.float64), np.add(blk.v, rv, dtype=np.float64)
        keep = ok & (hi_u >= -1) & (lo_u < resolution + 1) & (hi_v >= -1) & (lo_v < resolution + 1)
        if not keep.all():
            at = np.flatnonzero(keep)
            lo_u, hi_u, lo_v, hi_v = (np.take(a, at) for a in (lo_u, hi_u, lo_v, hi_v))
        boxes = [tile(lo_u, -1.0), tile(hi_u, 1.0), tile(lo_v, -1.0), tile(hi_v, 1.0)]
        boxes[1] += 1
        boxes[3] += 1
        if narrowing:                # texel ends (excluded) to tiles (their ends excluded)
            nx0, nx1, ny0, ny1 = narrowing_boxes(blk, scale, layout, ok, runs=True)
            if shift is None:
                wide = [nx0 // size, -(-nx1 // size), ny0 // size, -(-ny1 // size)]
            else:                    # (whole numbers >= 0: shifts are the floor divisions)
                wide = [nx0 >> shift, (nx1 + (size - 1)) >> shift, ny0 >> shift, (ny1 + (size - 1)) >> shift]
            boxes = [np.concatenate([a, b.astype(np.intp)]) for a, b in zip(boxes, wide)]
        x0, x1, y0, y1 = boxes
        y0 *= side
        y1 *= side
        grid = np.bincount(x0 + y0, minlength=side * side)
        grid -= np.bincount(x1 + y0, minlength=side * side)
        grid -= np.bincount(x0 + y1, minlength=side * side)
        grid += np.bincount(x1 + y1, minlength=side * side)
        return grid
    grid = np.zeros(side * side, dtype=np.int64)
    for g in threads.parallel_map(corners, blocks, threads.current()):
        grid += g
    mask = grid.reshape(n + 1, n + 1).cumsum(0).cumsum(1)[:n, :n] > 0
    if mask.mean() > WHOLE_FRACTION:
        return None
    return raster.Tiles(mask, size)
