"""Shadow maps (slides 79 to 81): depth seen from the light, compared per sample.

1. Render the scene seen from the light source and keep only its z-buffer:
   the "shadow map", a discrete representation of the shadow volume
   (slide 79).  Chiaro renders it with the same rasterizer as the camera
   (:mod:`core.raster`), both faces of every triangle, nearest depth wins.
2. For every camera sample, re-project it into the map; if its distance to
   the light is larger than the depth stored there, something nearer to the
   light covers it: in shadow (slide 79, "distance point-to-light > depth
   stored in map").

Which projection (slide 80: "the modelview matrix for pass 1 will be based
on the light position, direction and opening angle"):

- spot lights: a perspective map along the spot direction whose field of
  view is the cone (2 x cutoff).  Cones wider than
  :data:`SPOT_CUBE_CUTOFF_DEG` would need a map of nearly 180 degrees and
  use the cube map instead.
- directional lights: an orthographic map along the light direction,
  fitted to what the camera sees (the light-space bounds of the visible
  samples), reaching towards the light far enough to hold every caster of
  the scene's bounding box.
- point lights: six 90-degree maps, one per cube face (slide 96: omni-
  directional lights "require six-sided shadow cube maps").

The depth range of a point or spot light's maps comes from what can matter
(:func:`depth_range`): a caster shades a sample only if it lies between the
sample and the light, so the far plane is just beyond the farthest sample
the light reaches, never the scene's bounding box (a speck far away would
stretch the range).  The near plane is :data:`NEAR_FRACTION` x far, or less
where a caster comes nearer the light (a quarter of the nearest triangle
plane's distance, a lower bound of a caster's view depth in any map that
reaches less than 75 degrees off its axis: a cube face reaches 55, a spot
map 60 and its filter padding), down to :data:`NEAR_MIN_FRACTION` x far: so a
visible wall 5e5 away, which does stretch the far plane, cannot push the
near plane past the casters by the light.  Float64 holds that range: the
stored depth's rounding is about 1.1e-16 d / (2 near) relative, at most
5.5e-8 at the far plane with near = 1e-9 far, far below the constant bias.

What is rasterized: every valid triangle of open meshes, and of closed
2-manifolds only the faces turned towards the light
(:func:`caster_triangles`): a ray from a light outside a solid enters it
through such a face before anything else of it, so the faces turned away
can never be the nearest.  That halves the work for closed objects.

Depth, bias and filtering
-------------------------
Maps store a *linear* depth along the light's axis (view-space distance,
float64), recovered from the rasterizer's z_ndc, so that biases are lengths.
A sample is lit by a map texel when (slide 81's "epsilon thresholds")

    depth(p) - bias <= stored,
    bias = c + s * (|dd/du| (|o_u| + 1/2) + |dd/dv| (|o_v| + 1/2))

c covers the bends of curved surfaces and rounding; it is relative to the
light's own view, never to the scene's size (:func:`constant_bias`):
``shadow_bias_constant`` x the sample's distance to the light for point and
spot lights (a perspective map's depth resolves relative to the depth), and
x the fitted box of what the camera sees (its largest side in the light's
frame) for directional lights (an orthographic map's depth resolves
uniformly over that box).  The second term is the slope-scaled
bias: dd/du and dd/dv are the change of the receiver plane's stored depth
per texel (the "depth slope" of OpenGL's polygon offset), computed exactly
from the sample's geometric normal and its position in the map; a texel's
centre lies up to |o| + 1/2 texels from the sample along each axis (o is the
PCF tap's offset), so s = ``shadow_bias_slope`` = 1 is exactly the worst case
of a planar receiver.  Where the light grazes the surface (tan theta >
:data:`MAX_SLOPE`, 84 degrees, theta between the normal and the light's ray
in world space) the slope is scaled down to that angle's: n.l ~ 0 leaves
nothing to shadow there, and an unbounded bias would let light leak under
the casters.

``shadow_pcf`` = n filters the test over n x n texels around the sample
(percentage-closer filtering): S is the fraction of lit taps, fractional at
shadow edges.  Samples outside a map (outside a spot cone) are lit, like
OpenGL's border depth 1.

Lights with a size are filtered softly by default (``shadow_filter``:
"pcss", or "pcf_sized"; "pcf" is the box above for every light), by
:mod:`core.shadows.pcss`: :meth:`LightMaps.soft_shadow` renders each map
where the soft regions reach and looks it up with the light's shape laid at
each receiver.  Hard lights never take that path.

Rendering only what is read
---------------------------
A lookup reads the texels within pcf // 2 of its sample's texel, and no
other.  By default (``shadow_map_render="where_read"``) each map is
rendered only there, by the accelerator :mod:`core.shadows.sparse_maps`,
which gives the lookups exactly what a whole map gives them, so S is the
same to the bit (tested); ``"whole"`` renders every map whole, the plain
algorithm above.  Pictures of the maps (:func:`prepare_light`,
:meth:`LightMaps.render`) render them whole.

Reading order for the slides' algorithm: :meth:`DepthMap.render` (pass 1,
the depth seen from the light), then :func:`lookup` with :class:`TapTest`
(pass 2, the biased and filtered comparison); :func:`light_maps` chooses the
maps of a light.

The classes below (:class:`DepthMap`, :class:`LightMaps`) work in any space
given by a 4x4 matrix; :mod:`core.shadows.psm` reuses them in the camera's
post-perspective space.  Samples come as (3, K) coordinate rows.
"""

from __future__ import annotations

import math
import threading
from contextlib import nullcontext
from typing import NamedTuple

import numpy as np

from .. import raster, threads
from ..alpha import Cutout
from ..scene import AreaLight, DirectionalLight, SpotLight
from ..timings import StageTimes
from ..transforms import affine, orthographic, perspective, view_from_world
from . import pcss, sparse_maps
from .cutout import AlphaCasters
from .pcss import plane_gaps, plane_offsets
from .technique import Option, Technique

RENDER_MODES = ("where_read", "whole")
OPTIONS = (
    Option("shadow_map_resolution", 2048, "int", 16, 16384, note="texels per side of a map and of each cube face"),
    Option("shadow_cube_resolution", None, "int", 16, 16384, none=True,
           note="texels per cube face; None = shadow_map_resolution"),
    Option("shadow_bias_constant", 2e-4, "float", 0.0, 1.0,
           note="constant depth bias, x the sample's distance to the light (x the fitted box for the sun)"),
    Option("shadow_bias_slope", 1.0, "float", 0.0, 1000.0, note="slope-scaled depth bias, in texels x tan(theta)"),
    Option("shadow_pcf", 1, "int", 1, 15, odd=True, note="PCF filter size in texels: 1 = one test, 3 = 3x3, ..."),
    Option("shadow_map_render", "where_read", "choice", choices=RENDER_MODES),
) + pcss.OPTIONS

SPOT_CUBE_CUTOFF_DEG = 60.0
LOOKUPS_PER_CHUNK = 1 << 15          # samples per block of lookups (keeps the arrays in cache)
SOFT_LOOKUPS_PER_CHUNK = 1 << 17     # at most this many samples per block of soft lookups (LightMaps.soft_blocks)
SOFT_TERMS_PER_CHUNK = 1 << 14       # samples per piece of a soft block's terms (LightMaps.soft_block)
CASTERS_PART = 0.2                   # the part of a light's progress given to picking its casters
MAX_SLOPE = 10.0
NEAR_FRACTION = 1e-5                 # near plane of perspective maps, x their far plane, at most ...
NEAR_MIN_FRACTION = 1e-9             # ... and at least (nearer casters then bring it down: depth_range)
CUBE_FACES = ("+X", "-X", "+Y", "-Y", "+Z", "-Z")


# --------------------------------------------------------------------------
# options
# --------------------------------------------------------------------------

def read_options(options, resolution_key="shadow_map_resolution"):
    """Shadow-map options with defaults, validated: a dict of resolution,
    cube_resolution, bias_constant, bias_slope, pcf, render, and the soft
    filters' filter, search, taps and seed (``soft_shadow_seed``, the ray
    tracer's option, read here too).

    ``resolution_key`` is read first for the map resolution (PSM passes
    "psm_resolution" and falls back to shadow_map_resolution when it is
    absent or None).  Keys of other techniques are ignored.
    """
    given = dict(options or {})
    opts = {o.name: o.read(given.get(o.name, o.default)) for o in OPTIONS}
    res = opts["shadow_map_resolution"]
    if resolution_key != "shadow_map_resolution" and given.get(resolution_key) is not None:
        res = OPTIONS[0]._replace(name=resolution_key).read(given[resolution_key])
    cube = opts["shadow_cube_resolution"]
    seed = Option("soft_shadow_seed", 0, "int", 0, 2 ** 31 - 1).read(given.get("soft_shadow_seed", 0))
    return dict(resolution=res, cube_resolution=res if cube is None else cube,
                bias_constant=opts["shadow_bias_constant"], bias_slope=opts["shadow_bias_slope"],
                pcf=opts["shadow_pcf"], render=opts["shadow_map_render"], filter=opts["shadow_filter"],
                search=opts["pcss_search_samples"], taps=opts["pcss_filter_samples"], seed=seed)


# --------------------------------------------------------------------------
# one depth map
# --------------------------------------------------------------------------

MAP_PARTS_BYTES = 1 << 28   # at most this much for the extra buffers of a map at texels drawn on several threads


def rasterize_depth(clip, resolution, triangles=None, depth=None, at=None, progress=None):
    """Nearest z_ndc per texel, (res * res,) float64, +inf where empty.

    A depth-only z-buffer over :func:`core.raster.fragments` (no triangle
    ids, which a shadow map does not need); both faces are drawn.  ``clip``
    is (F, 3, 4) corners, or (V, 4) vertices indexed by ``triangles`` (F, 3)
    (each vertex projected once).  ``depth`` accumulates into an existing buffer.
    ``at`` (the accelerator's): a :class:`core.raster.Texels`: only those
    texels, (len(at),) float64 in the order of ``at.index`` (and ``depth``,
    if given, is that size); or a :class:`core.raster.Tiles`: exact in those
    tiles, possibly empty elsewhere.  ``progress(fraction, message)``: per
    chunk of triangles (:func:`core.raster.fragments`).
    """
    if depth is None:
        depth = np.full(len(at) if isinstance(at, raster.Texels) else resolution * resolution, np.inf)
    if triangles is not None and len(triangles) == 0:
        return depth
    n = len(clip) if triangles is None else len(triangles)
    chunks = -(-n // raster.TRIANGLES_PER_CHUNK)
    parts = min(threads.current(), chunks)
    if isinstance(at, raster.Texels):        # parts of the triangles, a buffer each (bands need none)
        parts = min(parts, 1 + MAP_PARTS_BYTES // max(8 * len(depth), 1))
    projected = None
    if triangles is not None and isinstance(at, raster.Tiles):
        # Each vertex projected once, and only the triangles that can reach a wanted tile set up
        # (:func:`tile_triangles`): a cube face drawn in a fifth of its tiles skips most of them.
        clip = np.asarray(clip, dtype=np.float64)
        projected = raster.project_vertices(clip, resolution, resolution, progress=progress)
        triangles = raster.gather(triangles, tile_triangles(projected, triangles, at, resolution), axis=0)
        if len(triangles) == 0:
            return depth
        n = len(triangles)
        chunks = -(-n // raster.TRIANGLES_PER_CHUNK)
        parts = min(threads.current(), chunks)
    if parts <= 1:
        for frag in raster.fragments(clip, resolution, resolution, triangles=triangles, depth_only=True, at=at,
                                     progress=progress, projected=projected):
            np.minimum.at(depth, frag.pixel, frag.depth)
        return depth
    clip = np.asarray(clip, dtype=np.float64)
    if projected is None and triangles is not None:
        projected = raster.project_vertices(clip, resolution, resolution, progress=progress)
    if not isinstance(at, raster.Texels):
        # In bands of the map's rows side by side (:func:`row_bands`), each drawing the triangles
        # whose rows can reach it (:func:`band_triangles`, in their order) into its own rows of
        # ``depth``: every texel gets the fragments one pass gives it, in the same order, so the
        # same depth to the bit; no buffer to clear and join per thread.
        # More bands than threads (:data:`BANDS_PER_THREAD`), each thread taking the next band
        # not yet taken, in row order: a band's work follows its triangles and spans, which its
        # count of wanted tiles (how row_bands shares them out) tells only roughly (measured: the
        # two halves of a map took 1.3x to 1.8x each other's time), so fewer threads wait (two bands
        # per thread: the largest one-thread share of the spot, sun and area maps 0.8-0.9x that of
        # one band each, for 1-3% more work; three per thread no better).
        bands = row_bands(at, resolution, BANDS_PER_THREAD * parts)
        own = [None] * len(bands) if triangles is None else band_triangles(projected, triangles, bands)
        items = list(zip(bands, own))
        taken = iter(range(len(items)))
        lock = threading.Lock()

        def worker(_, tick):
            while True:
                with lock:
                    k = next(taken, None)
                if k is None:
                    tick(1.0)
                    return
                tiles, sel = items[k]
                mine = triangles if sel is None else raster.gather(triangles, sel, axis=0)
                # Progress: the bands taken before this one and this one's fraction (never less
                # than this thread's last tick: a thread takes the bands in increasing order).
                for frag in raster.fragments(clip, resolution, resolution, depth_only=True, at=tiles, triangles=mine,
                                             progress=lambda f, _, k=k: tick((k + f) / len(items)),
                                             projected=projected):
                    np.minimum.at(depth, frag.pixel, frag.depth)

        workers = range(min(parts, len(items)))
        if progress is None:
            threads.parallel_map(lambda w: worker(w, lambda f: None), workers, len(workers))
        else:
            threads.polled_map(worker, workers, len(workers), lambda f, _: progress(f, "rasterize"))
        return depth
    # At texels (ranks, not rows): in parts of the triangles side by side
    # (:func:`core.threads.polled_map`), each into a buffer of its own (the first into ``depth``),
    # joined by their minimum: the least depth of every texel, as one pass gives it (whatever the
    # order, up to the sign of a zero depth).
    per = -(-chunks // parts) * raster.TRIANGLES_PER_CHUNK

    def part(a, tick):
        z = depth if a == 0 else np.full(len(depth), np.inf)
        sl = slice(a, min(a + per, n))
        source = clip[sl] if triangles is None else clip
        for frag in raster.fragments(source, resolution, resolution,
                                     triangles=None if triangles is None else triangles[sl], depth_only=True, at=at,
                                     progress=lambda f, _: tick(f), projected=projected):
            np.minimum.at(z, frag.pixel, frag.depth)
        return z

    buffers = threads.polled_map(part, range(0, n, per), parts,
                                 None if progress is None else lambda f, _: progress(f, "rasterize"))
    for z in buffers[1:]:
        np.minimum(depth, z, out=depth)
    return depth


BAND_TILE = 16               # rows of the tiles of row_bands for a map drawn whole
BANDS_PER_THREAD = 2         # bands of a map drawn on several threads, per thread (rasterize_depth)


def tile_triangles(projected, triangles, tiles, resolution):
    """The indices (ascending) of the ``triangles`` (F, 3) that a depth-only draw at the
    :class:`core.raster.Tiles` ``tiles`` can give a fragment: every triangle the rasterizer clips
    first (its projected corners are not yet its own), and the others whose snapped corners'
    bounding box (``projected``: :func:`core.raster.project_vertices`), a texel to spare each way,
    meets a wanted tile.  Left out: the triangles the rasterizer drops whole (all three corners
    beyond one plane of the view: a cube face's triangles behind it or beside it), and the ones
    its set-up drops for meeting no wanted tile; so the fragments of the others, drawn in their
    order, are the draw's."""
    codes, X, Y, _ = projected
    take = raster.vertex_take(triangles, len(codes))
    c0, c1, c2 = (take(codes, triangles[:, j]) for j in range(3))
    visible = (c0 & c1 & c2 & raster.OUTSIDE) == 0
    clipped = ((c0 | c1 | c2) & raster.CLIPPED) != 0
    easy = np.flatnonzero(visible & ~clipped)
    tri = raster.gather(triangles, easy, axis=0)
    last = resolution - 1
    box = []
    for coords in (X, Y):
        a, b, c = (take(coords, tri[:, j]) for j in range(3))
        lo = (np.minimum(np.minimum(a, b), c) >> raster.SUBPIXEL_BITS) - 1
        hi = (np.maximum(np.maximum(a, b), c) >> raster.SUBPIXEL_BITS) + 1
        inside = (hi >= 0) & (lo <= last)
        box.append((np.minimum(np.maximum(lo, 0), last), np.minimum(np.maximum(hi, 0), last), inside))
    (x0, x1, x_in), (y0, y1, y_in) = box
    meets = x_in & y_in & tiles.any_in(y0, y1, x0, x1)
    keep = np.zeros(len(triangles), dtype=bool)
    keep[easy[meets]] = True
    keep |= visible & clipped
    return np.flatnonzero(keep)


def band_triangles(projected, triangles, bands):
    """Per band (:func:`row_bands`), the indices (ascending) of the ``triangles`` (F, 3) whose rows
    can reach it: their snapped corners' rows (``projected``: :func:`core.raster.project_vertices`),
    a row to spare either way, meet the band's; and every triangle that the rasterizer clips first
    (its projected corners are not yet its own).  Left out: the triangles the rasterizer drops
    whole (all three corners beyond one plane of the view: a cube face's triangles behind it)."""
    codes, _, Y, _ = projected
    take = raster.vertex_take(triangles, len(codes))
    y0, y1, y2 = (take(Y, triangles[:, j]) for j in range(3))
    top = (np.minimum(np.minimum(y0, y1), y2) >> raster.SUBPIXEL_BITS) - 1
    bottom = (np.maximum(np.maximum(y0, y1), y2) >> raster.SUBPIXEL_BITS) + 1
    c0, c1, c2 = (take(codes, triangles[:, j]) for j in range(3))
    clipped = ((c0 | c1 | c2) & raster.CLIPPED) != 0
    visible = (c0 & c1 & c2 & raster.OUTSIDE) == 0
    out = []
    for tiles in bands:
        rows = np.flatnonzero(tiles.mask.any(axis=1))
        r0, r1 = int(rows[0]) * tiles.size, int(rows[-1] + 1) * tiles.size
        out.append(np.flatnonzero(visible & (clipped | ((bottom >= r0) & (top < r1)))))
    return out


def row_bands(at, resolution, parts):
    """The :class:`core.raster.Tiles` of ``parts`` bands of whole tile rows that cut the wanted tiles
    of ``at`` (a Tiles; None: every texel, in tiles of :data:`BAND_TILE`) into shares of about equal
    numbers of tiles (bands without a wanted tile left out): a depth-only draw at a band yields
    exactly the fragments of a draw at ``at`` that lie in its rows."""
    if at is None:
        n = -(-resolution // BAND_TILE)
        at = raster.Tiles(np.ones((n, n), dtype=bool), BAND_TILE)
    mask = at.mask
    csum = np.cumsum(mask.sum(axis=1))
    total = int(csum[-1]) if len(csum) else 0
    cuts = [0] + [int(np.searchsorted(csum, total * j / parts, side="left")) + 1 for j in range(1, parts)]
    cuts = sorted(set(min(c, len(mask)) for c in cuts)) + [len(mask)]
    bands = []
    for r0, r1 in zip(cuts[:-1], cuts[1:]):
        if r1 > r0 and mask[r0:r1].any():
            bands.append(at.rows(r0, r1))
    return bands


def drawn_rows(at, resolution, n):
    """The flat texels [lo, hi) that a depth-only draw at ``at`` can write (``n``: the buffer's length):
    the whole rows of the wanted tiles of a :class:`core.raster.Tiles` (its depth-only spans are
    cut to the wanted tiles they cross), every texel otherwise."""
    if not isinstance(at, raster.Tiles):
        return 0, n
    rows = np.flatnonzero(at.mask.any(axis=1))
    if len(rows) == 0:
        return 0, 0
    return int(rows[0]) * at.size * resolution, min(int(rows[-1] + 1) * at.size, resolution) * resolution


class Casters:
    """The triangles a light's maps are rendered from, in homogeneous coordinates of the maps' space.

    vertices : (V, 4) float64 with triangles (F, 3) int64 indexing them, and
    corners : (F2, 3, 4) float64 of further triangles (e.g. clipped ones).
    alpha : None, or :class:`core.shadows.cutout.AlphaCasters`: which of them are alpha-tested
    """

    def __init__(self, vertices=None, triangles=None, corners=None, alpha=None):
        self.alpha = alpha
        self.vertices = vertices
        self.triangles = np.zeros((0, 3), np.int64) if triangles is None else triangles
        self.corners = np.zeros((0, 3, 4)) if corners is None else corners

    def __len__(self):
        return len(self.triangles) + len(self.corners)


class LookupTerms(NamedTuple):
    """What a lookup needs of each sample, (K,) arrays (:meth:`DepthMap.lookup_terms`).

    u, v : float64 texel coordinates (pixel centres at +0.5, v down)
    order : float64, the sample's order depth (view depth; negated in a reversed map)
    front : bool, in front of the view
    gu, gv : float64, the receiver plane's depth change per texel along u and v
    tan : float64, tan(theta) between the normal and the light's ray, for the slope clamp
    """

    u: np.ndarray
    v: np.ndarray
    order: np.ndarray
    front: np.ndarray
    gu: np.ndarray
    gv: np.ndarray
    tan: np.ndarray


class DepthMap:
    """One shadow map: a view, a projection and the depth it stores.

    Parameters
    ----------
    view_from_space : (4, 4) float64
        Rigid transform from the space of the points (world, or the
        post-perspective space of PSM) to the light's view (looking down -Z).
    projection : "perspective" or "orthographic"
    resolution : int
    near, far : float
        Depth range along the view axis (orthographic near may be negative).
    tan_half : float
        Perspective: tangent of the half field of view.
    half : float
        Orthographic: half-width of the box.
    reverse : bool
        Keep the *farthest* surface instead of the nearest (the inverted
        light of PSM, see :mod:`core.shadows.psm`).  The stored "order depth"
        is then the negated view depth, so that the test stays
        ``depth(p) - bias <= stored`` either way.
    name : str

    Attributes
    ----------
    clip_from_space : (4, 4) float64
    z_ndc : (res * res,) float64, the rasterizer's depth per texel (+inf = empty), after :meth:`render`
        of the whole map; :meth:`stored` turns texels into order depths (only those looked up).
    """

    def __init__(self, view_from_space, projection, resolution, near, far, tan_half=None, half=None,
                 reverse=False, name="map"):
        self.view_from_space = np.asarray(view_from_space, dtype=np.float64)
        self.projection = projection
        self.resolution = int(resolution)
        self.near, self.far = float(near), float(far)
        self.tan_half, self.half = tan_half, half
        self.reverse = bool(reverse)
        self.name = name
        if projection == "perspective":
            clip_from_view = perspective(tan_half, near, far)
        else:
            clip_from_view = orthographic(half, near, far)
        if self.reverse:
            # Negating z_clip flips the depth order: the rasterizer's "nearest"
            # is then the farthest surface, and near/far swap roles.
            clip_from_view[2] *= -1.0
        self.clip_from_view = clip_from_view
        self.clip_from_space = clip_from_view @ self.view_from_space
        self.z_ndc = None

    @property
    def eye(self):
        """The view's origin in the space of the points, (3,)."""
        r = self.view_from_space[:3, :3]
        return -r.T @ self.view_from_space[:3, 3]

    @property
    def forward(self):
        return -self.view_from_space[2, :3].copy()

    def render(self, casters, buffer=None, progress=None):
        """Rasterize :class:`Casters` (homogeneous coordinates of the map's space) into the whole map.

        ``buffer``: a (res * res,) float64 array to render into (its contents are replaced);
        ``progress``: as for :meth:`draw`.
        """
        if buffer is None:
            z = np.full(self.resolution * self.resolution, np.inf)
        else:
            z = buffer
            z.fill(np.inf)
        self.z_ndc = z
        self.draw(casters, z, progress=progress)
        return self

    def draw(self, casters, depth, at=None, progress=None):
        """Rasterize :class:`Casters` into ``depth`` (whole, or at ``at``: see :func:`rasterize_depth`).

        ``progress(fraction, message)``: per chunk of the casters' triangles (may raise core.Cancelled).
        """
        m = self.clip_from_space.T
        if casters.alpha is not None:          # with the alpha test of cut-out casters
            return casters.alpha.draw(casters, m, self.resolution, depth, at, progress)
        n, n_corners = len(casters.triangles), len(casters.corners)
        split = n / max(n + n_corners, 1)            # the indexed triangles' part of the progress

        def part(a, b):
            return None if progress is None else lambda f, msg: progress(a + (b - a) * f, msg)

        if len(depth) and n:
            rasterize_depth(raster.blocked_product(casters.vertices, m), self.resolution, casters.triangles, depth,
                            at, part(0.0, split))
        if len(depth) and n_corners:
            rasterize_depth(raster.blocked_product(casters.corners, m), self.resolution, None, depth, at,
                            part(split, 1.0))
        return depth

    def release(self):
        """Drop the rendered texels (the map can be rendered again)."""
        self.z_ndc = None

    def stored(self, texels):
        """Order depth (K,) float64 stored at flat texel indices (K,) int64 (+inf where empty)."""
        return self.order_from_ndc(np.take(self.z_ndc, texels))

    def order_from_ndc(self, z, out=None, work=None):
        """Stored order depth from the rasterizer's z_ndc (inverse of the projection's z row).

        ``out``: None (a new float64 array), or an array of z's shape (float32 or float64) to write
        into; ``work``: None, or a float64 array of z's shape for the steps.  The same steps in the
        same order either way (float64, then rounded once into ``out``): the same values."""
        n, f = self.near, self.far
        if out is None:
            out = np.empty(np.shape(z))
        t = np.empty(np.shape(z)) if work is None else work
        if self.reverse:
            np.negative(z, out=t)
            np.multiply(t, f - n, out=t)
        else:
            np.multiply(z, f - n, out=t)
        with np.errstate(invalid="ignore", divide="ignore"):
            if self.projection == "perspective":
                np.subtract(f + n, t, out=t)
                np.divide(2.0 * f * n, t, out=t)
            else:
                t += f + n
                t /= 2.0
        if self.reverse:
            np.negative(t, out=t)
        np.copyto(out, t, casting="same_kind")
        np.copyto(out, np.inf, where=~np.isfinite(z))
        return out

    def _view(self, points):
        """View-space x, y, z (three (K,) arrays) of points (3, K) of the map's space.

        Written out per coordinate: NumPy streams (K,) arrays far faster than it
        multiplies rows of three by a 3x3 matrix.
        """
        m = self.view_from_space
        x, y, z = points
        return tuple(m[i, 0] * x + m[i, 1] * y + m[i, 2] * z + m[i, 3] for i in range(3))

    def _rotate(self, normals):
        m = self.view_from_space
        x, y, z = normals
        return tuple(m[i, 0] * x + m[i, 1] * y + m[i, 2] * z for i in range(3))

    def _texels(self, vx, vy, vz):
        depth = -vz
        if self.projection == "perspective":
            front = depth > 0
            scale = 1.0 / (np.where(front, depth, 1.0) * self.tan_half)
        else:
            front = np.ones(len(vx), dtype=bool)
            scale = 1.0 / self.half
        half_res = 0.5 * self.resolution
        u = (vx * scale + 1.0) * half_res
        v = (1.0 - vy * scale) * half_res
        return u, v, (-depth if self.reverse else depth), front

    def project(self, points):
        """Texel coordinates and order depth of points (3, K) of the map's space.

        Returns u, v (K,) float64 in texels (pixel centres at +0.5, v down),
        order (K,) float64, and ``front`` (K,) bool: in front of the view
        (perspective maps see nothing behind them).
        """
        return self._texels(*self._view(points))

    def _slope(self, view, n):
        """|d depth / du|, |d depth / dv| (K,) of the receivers' planes, per texel.

        Perspective: a point on the ray through image coordinates (a, b) is
        d (a, b, -1) in view space, so the plane n . x = c gives
        d = c / (n . (a, b, -1)) and dd/da = -d n_x / (n . (a, b, -1)).
        Orthographic: d = (n_x x + n_y y - c) / n_z, dd/dx = n_x / n_z.
        One texel is 2 tan_half / res in a (2 half / res in x).
        ``view`` and ``n``: view-space coordinates of points and normals.
        """
        vx, vy, vz = view
        nx, ny, nz = n
        if self.projection == "perspective":
            depth = np.maximum(-vz, 1e-300)
            denom = np.abs((nx * vx + ny * vy) / depth - nz)
            scale = depth / np.maximum(denom, 1e-12) * (2.0 * self.tan_half / self.resolution)
        else:
            scale = (2.0 * self.half / self.resolution) / np.maximum(np.abs(nz), 1e-12)
        return np.abs(nx) * scale, np.abs(ny) * scale

    def signed_slopes(self, points, normals, view=None, n=None):
        """Signed d depth / du, d depth / dv (K,) of the receivers' planes per texel (points, unit
        normals (3, K) of the map's space): what ``_slope`` gives, with signs (v runs down).
        ``view``, ``n``: the points' and normals' view coordinates, when the caller has them.
        """
        nx, ny, nz = self._rotate(normals) if n is None else n
        if self.projection == "perspective":
            vx, vy, vz = self._view(points) if view is None else view
            depth = np.maximum(-vz, 1e-300)
            denom = (nx * vx + ny * vy) / depth - nz
            denom = np.where(denom < 0, np.minimum(denom, -1e-12), np.maximum(denom, 1e-12))
            scale = depth / denom * (2.0 * self.tan_half / self.resolution)
            return -nx * scale, ny * scale
        nz = np.where(nz < 0, np.minimum(nz, -1e-12), np.maximum(nz, 1e-12))
        scale = (2.0 * self.half / self.resolution) / nz
        return nx * scale, -ny * scale

    def texel_jacobian(self, points, e1, e2, view=None):
        """Texel vectors (d u, d v) of the world vectors e1, e2 (3, K) at points (3, K) of the map's
        space: the projection's exact derivative, (k1u, k1v, k2u, k2v) (K,) each (``view``: the
        points' view coordinates, when the caller has them).  e1, e2 may be (3, 1) columns, the same
        vectors at every point (each point's values are those of its own column; an orthographic
        map's are then (1,) each)."""
        half_res = 0.5 * self.resolution
        out = []
        if self.projection == "perspective":
            vx, vy, vz = self._view(points) if view is None else view
            depth = np.maximum(-vz, 1e-300)
            a, b = vx / depth, vy / depth
            k = half_res / (self.tan_half * depth)
            for e in (e1, e2):       # d(x / depth) = (dx + (x / depth) dz) / depth, depth = -z
                dx, dy, dz = self._rotate(e)
                out += [(dx + a * dz) * k, -(dy + b * dz) * k]
            return tuple(out)
        k = half_res / self.half
        for e in (e1, e2):
            dx, dy, _ = self._rotate(e)
            out += [dx * k, -dy * k]
        return tuple(out)

    def soft_terms(self, points, normals, e1, e2):
        """What a soft lookup needs of points and unit normals (3, K) of the map's space with the
        world half-axes e1, e2 (3, K): (LookupTerms without the unsigned slopes, the signed
        slopes, the texel Jacobian of e1 and e2), the points' view coordinates computed once."""
        n = self._rotate(normals)
        if self.projection != "perspective":        # (no view coordinates: the terms are affine)
            terms = self.lookup_terms(points, normals, n=n)
            return terms, self.signed_slopes(points, normals, n=n), self.texel_jacobian(points, e1, e2)
        view = self._view(points)
        u, v, order, front = self._texels(*view)
        vx, vy, vz = view
        length = np.sqrt(np.maximum(vx * vx + vy * vy + vz * vz, 1e-300))
        cos = np.abs(n[0] * vx + n[1] * vy + n[2] * vz) / length
        terms = LookupTerms(u, v, order, front, None, None, tan_of_cos(cos))
        return terms, self.signed_slopes(points, normals, view, n), self.texel_jacobian(points, e1, e2, view)

    def image(self, points, with_view=False):
        """Image-plane coordinates (x, y) (K,) of points (3, K): tan units (perspective), world units
        (orthographic); independent of the map's field of view and resolution.  ``with_view``: the
        points' view coordinates (three (K,) arrays) as a third item."""
        view = vx, vy, vz = self._view(points)
        if self.projection == "perspective":
            depth = -vz
            vx, vy = vx / depth, vy / depth
        return (vx, vy, view) if with_view else (vx, vy)

    def lookup_terms(self, points, normals, axes=None, n=None):
        """:class:`LookupTerms` of points and unit normals (3, K) of the map's space.

        u, v, order, front (as :meth:`project`), gu, gv (the depth slopes per
        texel, see ``_slope``) and tan (K,): :func:`tan_theta` of the normals
        and the directions to the light (valid where the map's space is the
        world, or any space a rotation away from it).
        ``axes`` (orthographic maps): the points' coordinates along the
        view's axes, (3, K) rows without the view's translation, when the
        caller has them already (:func:`orthographic_fit` does); ``n``: the normals' view
        coordinates, when the caller has them.
        """
        n = self._rotate(normals) if n is None else n
        if self.projection == "orthographic":
            # Texel coordinates and order depth are affine in the points: one combined
            # row each (what _texels of _view gives, in fewer passes); the light
            # shines down the view's -Z, so cos theta = |n_z|.
            m = self.view_from_space
            k, half_res = 0.5 * self.resolution / self.half, 0.5 * self.resolution
            sign = 1.0 if self.reverse else -1.0
            rows = np.array([k * m[0], -k * m[1], sign * m[2]])
            rows[:, 3] += (half_res, half_res, 0.0)
            if axes is None:
                x, y, z = points
                u, v, order = (r[0] * x + r[1] * y + r[2] * z + r[3] for r in rows)
            else:     # rows[i, :3] are multiples of the axes: a scale and a shift each
                u, v, order = (f * a + r[3] for f, a, r in zip((k, -k, sign), axes, rows))
            a = np.abs(n[2])
            scale = (2.0 * self.half / self.resolution) / np.maximum(a, 1e-12)
            return LookupTerms(u, v, order, np.ones(len(u), dtype=bool), np.abs(n[0]) * scale, np.abs(n[1]) * scale,
                               tan_of_cos(a))
        view = self._view(points)
        u, v, order, front = self._texels(*view)
        gu, gv = self._slope(view, n)
        vx, vy, vz = view                           # the light sits at the view's origin
        length = np.sqrt(np.maximum(vx * vx + vy * vy + vz * vz, 1e-300))
        cos = np.abs(n[0] * vx + n[1] * vy + n[2] * vz) / length
        return LookupTerms(u, v, order, front, gu, gv, tan_of_cos(cos))

    def depth_image(self):
        """The stored view depth of the whole map as (res, res) float64, NaN where empty."""
        d = np.abs(self.order_from_ndc(self.z_ndc))
        return np.where(np.isfinite(d), d, np.nan).reshape(self.resolution, self.resolution)


def pad_for_filter(resolution, pcf):
    """Factor (>= 1) that widens a map so the PCF taps of a sample on its edge stay inside."""
    r = pcf // 2 + 1
    return resolution / max(resolution - 2 * r, 1)


def cube_maps(centre, near, far, resolution, pcf, reverse=False, widen=1.0):
    """Six perspective maps around ``centre``, one per cube face (order :data:`CUBE_FACES`).

    Each face is widened a little beyond 90 degrees (:func:`pad_for_filter`)
    so that the filter taps of samples on a face's edge stay on that face;
    ``widen`` (>= 1) widens its half-width (tan 45 deg = 1) further, for the
    soft filters' search (:mod:`core.shadows.pcss`).
    """
    tan_half = widen * pad_for_filter(resolution, pcf)
    maps = []
    for axis in range(3):
        for sign in (1.0, -1.0):
            forward = np.zeros(3)
            forward[axis] = sign
            up = np.eye(3)[(axis + 2) % 3]
            maps.append(DepthMap(view_from_world(centre, forward, up), "perspective", resolution, near, far,
                                 tan_half=tan_half, reverse=reverse, name=CUBE_FACES[len(maps)]))
    return maps


def cube_face(centre, points):
    """Index (K,) of the cube face whose frustum holds each of the points (3, K) (the major axis).

    In cache-sized pieces of LOOKUPS_PER_CHUNK points (no (3, K) temporaries on fresh pages)."""
    c = np.asarray(centre, dtype=np.float64)
    k = points.shape[1]
    out = np.empty(k, dtype=np.int64)
    for a in range(0, k, LOOKUPS_PER_CHUNK):
        d = points[:, a:a + LOOKUPS_PER_CHUNK] - c[:, None]
        ax, ay, az = np.abs(d)
        # argmax over the rows (the first of equal ones), written per row: no strided reduction.
        x_major = (ax >= ay) & (ax >= az)
        y_major = ~x_major & (ay >= az)
        axis = np.where(x_major, 0, np.where(y_major, 1, 2))
        negative = np.where(x_major, d[0], np.where(y_major, d[1], d[2])) < 0
        out[a:a + LOOKUPS_PER_CHUNK] = axis * 2 + negative
    return out


# --------------------------------------------------------------------------
# the maps of one light, and the lookup (slide 81)
# --------------------------------------------------------------------------

def tan_theta(normals, to_light):
    """tan of the angle between normals and light directions (K,), both (3, K) unit rows; 1e12 at 90 deg."""
    return tan_of_cos(np.abs(normals[0] * to_light[0] + normals[1] * to_light[1] + normals[2] * to_light[2]))


def tan_of_cos(cos):
    """tan(theta) from |cos(theta)| (K,); 1e12 at 90 deg."""
    return np.sqrt(np.maximum(1.0 - cos * cos, 0.0)) / np.maximum(cos, 1e-12)


def homogeneous_divide(matrix, points):
    """Points (3, K) through the (4, 4) ``matrix`` and divided by w, (3, K)."""
    h = raster.blocked_product(matrix[:3, :3], points) + matrix[:3, 3:4]     # in blocks: no OpenBLAS threads
    w = raster.blocked_product(matrix[3, :3], points) + matrix[3, 3]
    return h / w


def _pick(a, sel, axis=0):
    """The samples ``sel`` (a slice, or indices) of ``a`` along ``axis``: a view for a slice."""
    if isinstance(sel, slice):
        return a[(slice(None),) * axis + (sel,)]
    return np.take(a, sel, axis=axis)


class TapTest:
    """The biased depth test of slide 81 for one block of samples in one map, one PCF tap at a time.

    A sample is lit by the texel at offset (dx, dy) from its own when
    depth(p) - c - s (|dd/du| (|dx| + 1/2) + |dd/dv| (|dy| + 1/2)) <= stored
    (see the module docstring); the slope is clamped where the light grazes
    the surface (tan theta > MAX_SLOPE).

    Attributes
    ----------
    fx0, fy0 : (K,) float64, the samples' texel column and row (floor is exact)
    all_in : bool, every tap of every sample lies inside the map (a fitted
        orthographic map, say): no per-tap masks are needed
    """

    def __init__(self, terms, bias_constant, bias_slope, resolution, pcf):
        clamp = bias_slope * np.minimum(1.0, MAX_SLOPE / np.maximum(terms.tan, 1e-300))
        self.gu, self.gv = terms.gu * clamp, terms.gv * clamp
        self.test = terms.order - bias_constant       # depth - bias <= stored, the bias's constant part
        self.front = terms.front
        self.res, self.r = resolution, pcf // 2
        self.fx0, self.fy0 = np.floor(terms.u), np.floor(terms.v)
        r, res, fx0, fy0 = self.r, resolution, self.fx0, self.fy0
        self.all_in = (len(fx0) > 0 and bool(terms.front.all()) and r <= fx0.min() and fx0.max() < res - r
                       and r <= fy0.min() and fy0.max() < res - r)

    def inside(self, dx, dy):
        """(K,) bool: the tap at offset (dx, dy) lies in the map (and in front of it)."""
        fx, fy = self.fx0 + dx, self.fy0 + dy
        return self.front & (fx >= 0) & (fx < self.res) & (fy >= 0) & (fy < self.res)

    def lit(self, dx, dy, stored):
        """(K,) bool: the tap at offset (dx, dy) passes against ``stored`` (K,) float64."""
        return self.test - (self.gu * (abs(dx) + 0.5) + self.gv * (abs(dy) + 0.5)) <= stored


def lookup(m, terms, bias_constant, pcf, bias_slope, stored=None):
    """S (K,) float32 of the samples of :class:`LookupTerms` ``terms`` in the whole map ``m``.

    The fraction of the pcf x pcf taps around each sample's texel that pass
    the depth test (:class:`TapTest`); taps outside the map (or behind a
    perspective map) are lit, like OpenGL's border depth 1.
    ``stored(flat texel indices)``: the order depths (default ``m.stored``).
    """
    stored = m.stored if stored is None else stored
    tap = TapTest(terms, bias_constant, bias_slope, m.resolution, pcf)
    res, r = m.resolution, pcf // 2
    acc = None
    for dy in range(-r, r + 1):           # the filter's taps (pcf^2), each vectorized
        for dx in range(-r, r + 1):
            flat = (tap.fy0 + dy) * res + (tap.fx0 + dx)
            if tap.all_in:
                depth = stored(flat.astype(np.int64))
            else:
                # Taps outside the map read texel 0 and are then treated as empty: lit.
                inside = tap.inside(dx, dy)
                depth = np.where(inside, stored(np.where(inside, flat, 0.0).astype(np.int64)), np.inf)
            lit = tap.lit(dx, dy, depth)
            acc = lit.astype(np.float32) if acc is None else acc + lit
    return acc if pcf == 1 else acc / np.float32(pcf * pcf)


class LightMaps:
    """The shadow map(s) of one light and the samples that look them up.

    Attributes
    ----------
    light : core light
    maps : list of DepthMap (one, or six for a cube map)
    kind : "perspective", "orthographic" or "cube"
    points : (3, K) float64, the camera samples in the maps' space
    normals : (3, K) float64, their geometric normals in that space
    face : (K,) int64, the map each sample looks up
    bias_constant : float or (K,) float64, c in the maps' depth units
    world_tan : None or (K,) float64
        tan(theta) of each sample in world space, when the maps' space is
        another one (PSM; None: the maps' space is the world).  The slope
        clamp at MAX_SLOPE looks at the world angle, where n.l -> 0 leaves
        nothing to shadow, while the bias follows the slope in the maps'
        space (post-perspective space turns faces towards the camera nearly
        parallel to the light's rays).
    axes : None or (3, K) float64, the samples along an orthographic map's
        axes, when its fit made them (:func:`orthographic_fit`)
    notes : list of str, what was decided for this light (fallbacks, fits)
    soft : None, or a :class:`core.shadows.pcss.SoftFilter`: the light's
        penumbra is filtered softly (``shadow_filter`` pcf_sized or pcss)
    world_points : (3, K) float64, the samples in world space (``points`` for world maps)
    clip_from_world : None (the maps' space is the world), or (4, 4) float64,
        the homogeneous transform into the maps' space (PSM's virtual camera)
    caster_offsets : None, or (F,) float64, :func:`~core.shadows.pcss.plane_offsets` of a point, spot or
        area light's centre, made by its fit and read again by its casters (:meth:`world_casters`),
        then let go (None)
    """

    def __init__(self, light, maps, kind, points, normals, face, bias_constant, notes=None, world_tan=None):
        self.light, self.maps, self.kind = light, maps, kind
        self.points, self.normals, self.face = points, normals, face
        self.bias_constant = bias_constant
        self.world_tan = world_tan
        self.notes = list(notes or [])
        self.axes = None
        self.face_samples = None        # None, or per map the indices of its samples (face == i)
        self.soft = None
        self.world_points = points
        self.clip_from_world = None
        self.caster_offsets = None

    def __len__(self):
        return self.points.shape[1]

    def world_casters(self, geometry, orientation, cutout=None):
        """:func:`world_casters` of this light, from the plane offsets its fit made
        (:attr:`caster_offsets`), which are then let go (not held through the drawing and lookups)."""
        offsets, self.caster_offsets = self.caster_offsets, None
        return world_casters(geometry, self.light, orientation, cutout, offsets)

    def render(self, casters, progress=None, start=0.0, stop=1.0):
        """Render every map, whole, from :class:`Casters` in the maps' space."""
        for i, m in enumerate(self.maps):   # one map, or six cube faces
            message = f"shadow map: {self.light.name} {m.name}"
            a, b = start + (stop - start) * i / len(self.maps), start + (stop - start) * (i + 1) / len(self.maps)
            if progress is not None:
                progress(a, message)
            m.render(casters, progress=None if progress is None
                     else lambda f, _, a=a, b=b, message=message: progress(a + (b - a) * f, message))
        return self

    def per_map(self):
        """(map, sample indices) pairs; the indices are None when one map serves all samples."""
        if len(self.maps) == 1:
            yield self.maps[0], None
            return
        groups = self.face_samples          # (the cube fit's, when it kept them)
        for i, m in enumerate(self.maps):
            sel = np.nonzero(self.face == i)[0] if groups is None else groups[i]
            if len(sel):
                yield m, sel

    def blocks(self, sel_all):
        """Cache-sized blocks (slices, or index arrays) of the samples ``sel_all`` (None: all)."""
        if sel_all is None:
            return [slice(a, a + LOOKUPS_PER_CHUNK) for a in range(0, len(self), LOOKUPS_PER_CHUNK)]
        return [sel_all[a:a + LOOKUPS_PER_CHUNK] for a in range(0, len(sel_all), LOOKUPS_PER_CHUNK)]

    def soft_blocks(self, sel_all, n_threads):
        """Blocks of the samples ``sel_all`` (None: all) for the soft lookups: slices, or index arrays.

        A soft lookup runs some fifty passes over its block's arrays (the taps), each
        too short at :data:`LOOKUPS_PER_CHUNK` samples for two threads to run side by
        side (a pass of a few microseconds, a good part of it spent holding the GIL):
        measured, the lookups took as long on two threads as on one.  So the blocks are
        up to :data:`SOFT_LOOKUPS_PER_CHUNK` samples, of equal sizes, their count a
        multiple of ``n_threads`` (equal shares).  S does not depend on the blocks: every
        step of a lookup is per sample (:func:`core.shadows.pcss.soft_lookup`).
        """
        n = len(self) if sel_all is None else len(sel_all)
        pieces = -(-n // SOFT_LOOKUPS_PER_CHUNK)
        pieces = max(min(-(-pieces // n_threads) * n_threads, n // LOOKUPS_PER_CHUNK), pieces, 1)
        cuts = [n * j // pieces for j in range(pieces + 1)]
        if sel_all is None:
            return [slice(a, b) for a, b in zip(cuts[:-1], cuts[1:]) if b > a]
        return [sel_all[a:b] for a, b in zip(cuts[:-1], cuts[1:]) if b > a]

    def lookup_terms(self, m, sel):
        """:class:`LookupTerms` of the samples ``sel`` in map ``m`` (the world angle's tan for PSM)."""
        axes = None if self.axes is None else _pick(self.axes, sel, axis=1)
        terms = m.lookup_terms(_pick(self.points, sel, axis=1), _pick(self.normals, sel, axis=1), axes)
        if self.world_tan is not None:
            terms = terms._replace(tan=_pick(self.world_tan, sel))
        return terms

    def bias(self, sel):
        """The constant bias c of the samples ``sel``, float or (k,) float64."""
        c = np.broadcast_to(np.asarray(self.bias_constant, dtype=np.float64), (len(self),))
        return _pick(c, sel)

    def tap_test(self, m, sel, terms, pcf, bias_slope):
        """The :class:`TapTest` of the samples ``sel`` (with ``terms``) in map ``m``."""
        return TapTest(terms, self.bias(sel), bias_slope, m.resolution, pcf)

    def lookup(self, m, sel, terms, pcf, bias_slope, stored=None):
        """:func:`lookup` of the samples ``sel`` (with ``terms``) in the whole map ``m``."""
        return lookup(m, terms, self.bias(sel), pcf, bias_slope, stored)

    def visibility(self, pcf=1, bias_slope=1.0):
        """S (K,) float32 of every sample from the rendered whole maps (:meth:`render`)."""
        lit = np.zeros(len(self), dtype=np.float32)
        for m, sel_all in self.per_map():
            for sel in self.blocks(sel_all):
                lit[sel] = self.lookup(m, sel, self.lookup_terms(m, sel), pcf, bias_slope)
        return lit

    def shadow(self, casters, pcf=1, bias_slope=1.0, progress=None, state=None, render="where_read"):
        """S (K,) float32 of every sample: each map rendered, looked up and let go in turn.

        One map is alive at a time (a cube map's six faces would hold 200 MB
        at 2048^2), and maps no sample reads are not rendered.  ``render``:
        "whole" (the plain algorithm) or "where_read" (only the texels the
        lookups read, :mod:`core.shadows.sparse_maps`; the same S).
        ``state``: the render's ShadowState (its timings and map buffer), or None.
        """
        if self.soft is not None:
            return self.soft_shadow(casters, bias_slope, progress, state, render)
        if render == "where_read":
            return sparse_maps.shadow(self, casters, pcf, bias_slope, progress, state)
        lit = np.zeros(len(self), dtype=np.float32)
        per_map = list(self.per_map())
        for i, (m, sel_all) in enumerate(per_map):
            message = f"shadow map: {self.light.name} {m.name}"
            if progress is not None:
                progress(i / len(per_map), message)
            m.render(casters, None if state is None else state.take_map_buffer(m.resolution ** 2),
                     None if progress is None
                     else lambda f, _, i=i, message=message: progress((i + 0.9 * f) / len(per_map), message))
            for sel in self.blocks(sel_all):
                lit[sel] = self.lookup(m, sel, self.lookup_terms(m, sel), pcf, bias_slope)
            if state is not None:
                state.give_map_buffer(m.z_ndc)
            m.release()
        return lit

    # ---------------------------------------------------------------- soft filters (core.shadows.pcss)

    def to_space(self, world_points):
        """World points (3, K) in the maps' space."""
        if self.clip_from_world is None:
            return world_points
        return homogeneous_divide(self.clip_from_world, world_points)

    def soft_block(self, m, sel, bias_slope, dtype=np.float64):
        """The :class:`core.shadows.pcss.Block` of the samples ``sel`` in map ``m`` (its arrays ``dtype``).

        Made in pieces of :data:`SOFT_TERMS_PER_CHUNK` samples, joined: its some two hundred
        passes then make temporaries that stay in cache and that the allocator hands back
        without fresh pages (a whole block's (k,) float64 temporaries of up to 1 MB each came
        from new, zeroed pages of the system; bench/bench_soft_setup.py against the tree before:
        the blocks 0.60-0.92x in pieces, 0.67-1.11x whole).  Every step is per sample, so the
        pieces give the values the whole block would.
        """
        rows = range(len(self))[sel] if isinstance(sel, slice) else sel       # (a range: no array made)
        n = len(rows)
        if n <= 2 * SOFT_TERMS_PER_CHUNK:
            return self._soft_block(m, sel, bias_slope, dtype)
        cuts = [a for a, _ in threads.ranges(n, SOFT_TERMS_PER_CHUNK)] + [n]
        if isinstance(sel, slice):
            pieces = [slice(rows.start + a * rows.step, rows.start + b * rows.step, rows.step)
                      for a, b in zip(cuts[:-1], cuts[1:])]
        else:
            pieces = [sel[a:b] for a, b in zip(cuts[:-1], cuts[1:])]
        return pcss.Block.joined([self._soft_block(m, piece, bias_slope, dtype) for piece in pieces])

    def _soft_block(self, m, sel, bias_slope, dtype):
        soft = self.soft
        points, normals = _pick(self.points, sel, axis=1), _pick(self.normals, sel, axis=1)
        e1, e2 = soft.block_axes(slice(None) if sel is None else sel)    # (3, 1) when the same for all
        if self.clip_from_world is None:
            terms, slopes, kernel = m.soft_terms(points, normals, e1, e2)
        else:        # PSM: the kernel through the virtual camera's projection, by central differences
            terms, slopes = self.lookup_terms(m, sel), m.signed_slopes(points, normals)
            kernel = pcss.kernel_texels(lambda p: m.project(self.to_space(p))[:2],
                                        _pick(self.world_points, sel, axis=1), e1, e2)
        return pcss.Block(m, terms, slopes, self.bias(sel), bias_slope, kernel, dtype)

    def world_scale(self, m, sel):
        """None for world maps; else (PSM) a callable(found, mean blocker order depth) -> filter scale:
        the mean blocker put on each sample's ray in the maps' space, carried to world space."""
        if self.clip_from_world is None:
            return None
        points, world = _pick(self.points, sel, axis=1), _pick(self.world_points, sel, axis=1)
        inverse = np.linalg.inv(self.clip_from_world)

        def scale(found, mean):
            p = np.take(points, found, axis=1)
            _, _, order, _ = m.project(p)
            if m.projection == "perspective":
                eye = m.eye[:, None]
                x = eye + (mean / order) * (p - eye)
            else:
                sign = -1.0 if m.reverse else 1.0
                x = p + (sign * (mean - order)) * m.forward[:, None]
            return self.soft.scale_of_world(np.take(world, found, axis=1), homogeneous_divide(inverse, x))
        return scale

    def soft_shadow(self, casters, bias_slope=1.0, progress=None, state=None, render="where_read"):
        """S (K,) float32 of every sample by the soft filter :attr:`soft` (:mod:`core.shadows.pcss`).

        Per map: the samples' blocks (texel coordinates, kernels) first; then
        the map is rendered in the tiles their regions reach
        (``render="where_read"``: :func:`core.shadows.pcss.region_tiles`, or
        whole when they reach most of it) or whole (``"whole"``), the same S
        either way (every texel a tap reads is rendered, and so is every
        pyramid block the search's narrowing reads, whose smallest depth sets
        the search's scale; the exact shortcuts only ever see more empty
        texels); its order depths are taken once
        (float32 for a world map, float64 in PSM's post-perspective space,
        whose depths crowd together), with their :class:`~core.shadows.pcss.DepthPyramid`.
        A cube map on several threads: its faces' steps shared out over the threads as they
        become ready (:meth:`_faces_side_by_side`), the same S.
        """
        soft = self.soft
        lit = np.ones(len(self), dtype=np.float32)
        per_map = list(self.per_map())
        dtype = np.float32 if self.clip_from_world is None else np.float64
        n_threads = threads.current()
        cube = len(per_map) > 1 and n_threads > 1 and casters.alpha is None

        def stage(name):            # the steps' wall times (state.timings), for the benchmarks
            return nullcontext() if state is None else state.timings.stage(f"soft maps: {name}")

        def prepared(m, sel_all, timed=stage, blocks=None, with_tiles=True):
            """The face's blocks of samples and the tiles their regions reach (None: whole); ``blocks``:
            None, or the face's blocks already built; ``with_tiles`` False: the blocks only (tiles None)."""
            # Blocks of samples are independent: built and looked up on the render's threads
            # (each block's S depends on its own samples only, so any thread count gives the same S).
            # A cube map's faces share the threads block by block: twice as many blocks of a large
            # face, so that a thread done with its own faces can take part of the largest's lookups.
            if blocks is None:
                with timed("blocks"):
                    blocks = threads.parallel_map(lambda sel, m=m: (sel, self.soft_block(m, sel, bias_slope, dtype)),
                                                  self.soft_blocks(sel_all, n_threads * (2 if cube else 1)), n_threads)
            if not with_tiles:
                return blocks, None
            tiles = None
            if render == "where_read":
                with timed("tiles"):
                    tiles = pcss.region_tiles(m.resolution, [(blk, _pick(soft.scale, sel)) for sel, blk in blocks],
                                              sparse_maps.TILE, soft.mode == "pcss")   # and the narrowing's blocks
            return blocks, tiles

        def drawn(m, tiles, buffer, report, timed=stage):
            """The face drawn (in ``tiles``) into ``buffer`` (None: a new one), kept as ``m.z_ndc``, and its
            order depths and pyramid (stored, pyramid); ``report(fraction, message)`` of the drawing, or None."""
            with timed("draw"):
                if tiles is None:
                    m.render(casters, buffer, report)
                    window = None
                else:
                    # Drawn in tiles, the map holds depths only inside their bounding box (depth-only
                    # drawing cuts every span to the wanted tiles it crosses; the alpha test's fragments
                    # are not cut, so cut-out casters keep the whole map): only its rows are cleared,
                    # and only the window is read (+inf elsewhere).
                    window = None if casters.alpha is not None else pcss.tiles_window(tiles, m.resolution)
                    z = np.empty(m.resolution ** 2) if buffer is None else buffer
                    lo, hi = (0, len(z)) if window is None else drawn_rows(tiles, m.resolution, len(z))
                    z[lo:hi] = np.inf
                    m.z_ndc = z
                    m.draw(casters, z, tiles, report)
            with timed("depths and pyramid"):
                stored = pcss.order_depths(m, dtype, window=window, tiles=None if window is None else tiles)
                return stored, pcss.DepthPyramid(stored, m.resolution, window)

        def look(m, item, stored, pyramid):
            sel, blk = item
            lit[sel] = pcss.soft_lookup(blk, soft, _pick(soft.sample_ids, sel),
                                        _pick(soft.scale, sel).astype(dtype), stored, pyramid,
                                        self.world_scale(m, sel))
            if soft.rim_only is not None:
                # A map from an area light's centre holds no depth of a surface turned away
                # from the centre: the rim that reaches it is taken as unblocked (core.shadows.pcss).
                lit[sel] = np.where(_pick(soft.rim_only, sel), np.float32(1.0), lit[sel])

        def released(m):
            z, m.z_ndc = m.z_ndc, None
            m.release()
            return z

        if cube:
            # A cube map's faces' steps (blocks and tiles, drawing, depths and pyramid, each block's
            # lookups) shared out over the threads as they become ready (a face's steps are many short
            # NumPy passes that two threads share badly: its draw on two threads in bands of rows took
            # as long as on one).  Every face's S depends on its own samples only, so S is the same.
            # The blocks of the face with the most samples are built first, on every thread.
            with stage(f"faces side by side (blocks, tiles, draw, depths, pyramid, lookups of {len(per_map)} faces)"):
                self._faces_side_by_side(per_map, prepared, drawn, look, released, n_threads, progress, state)
            return lit
        for i, (m, sel_all) in enumerate(per_map):
            message = f"shadow map: {self.light.name} {m.name}"
            if progress is not None:
                progress(i / len(per_map), message)
            blocks, tiles = prepared(m, sel_all)
            buffer = None if state is None else state.take_map_buffer(m.resolution ** 2)

            def report(f, _=None, i=i, message=message):
                progress((i + f) / len(per_map), message)
            stored, pyramid = drawn(m, tiles, buffer, None if progress is None else
                                    (lambda f, _, report=report: report(0.1 + 0.7 * f)))
            with stage("lookups"):
                threads.parallel_map(lambda item, m=m, st=stored, py=pyramid: look(m, item, st, py), blocks, n_threads,
                                     None if progress is None else (lambda f, _, report=report: report(0.8 + 0.2 * f)))
            z = released(m)
            del blocks, stored, pyramid
            if state is not None:
                state.give_map_buffer(z)
        return lit

    def _faces_side_by_side(self, per_map, prepared, drawn, look, released, n_threads, progress, state):
        """A cube map's faces on ``n_threads`` threads: ``per_map``'s (map, samples) faces prepared
        (``prepared`` -> blocks, tiles), drawn (``drawn`` -> stored, pyramid), looked up block by block
        (``look``) and let go (``released`` -> the buffer), each step run by whichever thread is free.

        Each thread takes, in this order: a block of lookups of a face already drawn; a face to draw,
        the most drawn tiles first, while fewer faces than threads are alive (drawn and not yet let
        go: at most one per thread, as one face per thread would hold); a face to prepare, the most
        samples first.  The blocks of the face with the most samples are built before the threads
        start, on every thread; its tiles are the first step a thread takes, beside the next face's
        preparing.  So the largest face's draw starts first, the others are prepared and drawn
        beside it, and its lookups are shared by both threads at the end.  Progress is reported from
        the caller's thread and never goes backwards; a cancel ends every thread at its next step.
        """
        faces = sorted(per_map, key=lambda face: -len(face[1]))          # the most samples first
        width = min(n_threads, len(faces))
        lock = threading.Condition()
        # Progress units: a face's preparing 1, its drawing 7 (with the rasterizer's own fractions),
        # its depths and pyramid 1, its lookups 1 (shared out by the blocks' samples).
        total = 10.0 * len(faces)
        work = {"prepare": list(range(len(faces))), "draw": [], "look": [], "alive": 0, "in_flight": 0,
                "done": 0.0, "partial": {}, "failed": False, "buffers": [], "left": {}}
        sizes = [len(sel) for _, sel in faces]
        message = [f"shadow map: {self.light.name} {m.name}" for m, _ in faces]
        prep = [None] * len(faces)
        built = [None] * len(faces)

        def ready(j, blocks, tiles):          # (under the lock) face j prepared: a face to draw
            prep[j] = blocks, tiles
            work["draw"].append(j)
            work["draw"].sort(key=lambda f: -(1.0 if prep[f][1] is None else float(prep[f][1].mask.mean())))

        if progress is not None:
            progress(0.0, message[0])
        first = StageTimes()
        # (Its tiles, one thread's pass over its blocks, are left to the threads: taken first, while
        # another thread prepares the next face.)
        early = {0: prepared(*faces[0], timed=first.stage, with_tiles=False)[0]}
        work["done"] = 0.5
        if state is not None:
            buffer = state.take_map_buffer(faces[0][0].resolution ** 2)
            if buffer is not None:
                work["buffers"].append(buffer)

        def fraction():
            return min((work["done"] + sum(work["partial"].values())) / total, 1.0)

        def take():                   # (under the lock) the next step, or None when none is left for anyone
            if work["failed"]:
                return None
            if work["look"]:
                return ("look",) + work["look"].pop(0)
            if work["draw"] and work["alive"] < width:
                work["alive"] += 1
                return "draw", work["draw"].pop(0), work["buffers"].pop() if work["buffers"] else None
            if work["prepare"]:
                return "prepare", work["prepare"].pop(0)
            if work["in_flight"] == 0:       # (and so no face alive: every step is done)
                return None
            lock.wait(threads.BEAT)          # another thread's step will bring work (or fail)
            return "wait", None

        def run(worker, tick):
            own = StageTimes()            # this thread's steps (wall), summed into the state's after

            def timed(name):
                return own.stage(name)
            try:
                while True:
                    with lock:
                        step = take()
                        if step is None:
                            return own
                        if step[0] != "wait":
                            work["in_flight"] += 1
                        now = fraction()
                    kind, j = step[0], step[1]
                    if kind == "wait":
                        # No tick: the progress calls stay the same in number whatever the timing (a
                        # cancel at the n-th call is repeatable).  A cancel reaches the thread in
                        # flight at its next tick, and its failure wakes this one (take: None).
                        continue
                    tick(now, message[j])
                    units = 1.0
                    if kind == "prepare":
                        blocks, tiles = prepared(*faces[j], timed=timed, blocks=early.pop(j, None))
                        units = 0.5 if j == 0 else 1.0
                    elif kind == "draw":
                        m = faces[j][0]

                        def drawing(f, _=None, j=j):
                            with lock:
                                work["partial"][worker] = 7.0 * min(max(f, 0.0), 1.0)
                                now = fraction()
                            tick(now, message[j])
                        stored, pyramid = drawn(m, prep[j][1], step[2], drawing, timed=timed)
                        units = 8.0
                        del m
                    else:
                        item, share = step[2], step[3]
                        stored, pyramid = built[j]
                        with timed("lookups"):
                            look(faces[j][0], item, stored, pyramid)
                        units = share
                    with lock:
                        work["in_flight"] -= 1
                        work["partial"].pop(worker, None)
                        work["done"] += units
                        if kind == "prepare":
                            ready(j, blocks, tiles)
                            del blocks, tiles
                        elif kind == "draw":
                            blocks = prep[j][0]
                            built[j] = stored, pyramid
                            work["left"][j] = len(blocks)
                            work["look"] += [(j, item, len(item[0]) / max(sizes[j], 1)) for item in blocks]
                            prep[j] = None
                        else:
                            work["left"][j] -= 1
                        if kind != "prepare" and work["left"][j] == 0:     # the face's last lookup: let it go
                            built[j] = None
                            buffer = released(faces[j][0])
                            work["alive"] -= 1
                            if buffer is not None:
                                work["buffers"].append(buffer)
                        lock.notify_all()
                    stored = pyramid = buffer = None       # (no face held here beyond its last step)
            except BaseException:
                with lock:
                    work["failed"] = True
                    lock.notify_all()
                raise
        items = list(range(width))
        try:
            if progress is None:
                kept = threads.parallel_map(lambda w: run(w, lambda f, message=None: None), items, width)
            else:
                kept = threads.polled_map(run, items, width, progress, each_tick=True)
        finally:
            for m, _ in faces:      # (after a cancel or an error: no face left alive)
                if m.z_ndc is not None:
                    released(m)
        if state is not None:
            if work["buffers"]:
                state.give_map_buffer(work["buffers"][0])
            for own in [first] + kept:          # (reported apart: they overlap the side-by-side step's wall time)
                for name, seconds in own.seconds.items():
                    key = f"soft maps: {name}, summed over the faces' threads"
                    state.timings.seconds[key] = state.timings.seconds.get(key, 0.0) + seconds

    def soft_terms(self, bias_slope=1.0):
        """What the soft filter did at each sample, from the rendered whole maps (:meth:`render`).

        Returns (S (K,) float32, search (K,) float64, filter (K,) float64): the
        search's (narrowed) and the filter's scale s (:mod:`core.shadows.pcss`; the
        region at the receiver is s times the light's half-axes); ``filter``
        is NaN where no blocker was found (lit) and -inf where the whole
        search region blocks (the umbra, no filter run).  For pictures.
        """
        soft = self.soft
        if soft is None:
            raise ValueError(f"light {self.light.name!r}: not filtered softly (a hard light, or shadow_filter='pcf')")
        lit = np.ones(len(self), dtype=np.float32)
        filt = np.full(len(self), np.nan)
        search = soft.scale.copy()
        dtype = np.float32 if self.clip_from_world is None else np.float64
        for m, sel_all in self.per_map():
            stored = pcss.order_depths(m, dtype)
            pyramid = pcss.DepthPyramid(stored, m.resolution)
            for sel in self.blocks(sel_all):
                k = len(_pick(soft.scale, sel))
                record = dict(search=_pick(soft.scale, sel).copy(), filter=np.full(k, np.nan))
                lit[sel] = pcss.soft_lookup(self.soft_block(m, sel, bias_slope, dtype), soft,
                                            _pick(soft.sample_ids, sel), _pick(soft.scale, sel).astype(dtype),
                                            stored, pyramid, self.world_scale(m, sel), record)
                filt[sel], search[sel] = record["filter"], record["search"]
        if soft.rim_only is not None:
            lit[soft.rim_only] = 1.0
            filt[soft.rim_only] = np.nan
        return lit, search, filt

    def texel_index(self):
        """Global texel id (K,) int64 of each sample (map * res^2 + row * res + col), -1 outside."""
        out = np.full(len(self), -1, dtype=np.int64)
        offset = 0
        for i, m in enumerate(self.maps):
            sel = np.nonzero(self.face == i)[0]
            if len(sel):
                u, v, _, front = m.project(self.points[:, sel])
                ix, iy = np.floor(u).astype(np.int64), np.floor(v).astype(np.int64)
                ok = front & (ix >= 0) & (ix < m.resolution) & (iy >= 0) & (iy < m.resolution)
                out[sel[ok]] = offset + iy[ok] * m.resolution + ix[ok]
            offset += m.resolution * m.resolution
        return out


# --------------------------------------------------------------------------
# standard shadow maps in world space
# --------------------------------------------------------------------------

def caster_triangles(geometry, light, orientation, offsets=None):
    """Indices of the valid triangles that can be nearest to ``light``, (F',) int64.

    On a closed mesh wound outwards the surface nearest to a light outside it
    is always a face turned towards the light (a ray from the light enters
    the solid before it leaves it), so the faces turned away are left out:
    half the rasterization of closed objects.  Open meshes keep every face;
    a mesh whose bounding box holds a point or spot light keeps every face
    too (the light may be inside it).  ``orientation`` (M,) int64: per mesh
    +1 closed and wound outwards, -1 inwards, 0 open
    (:func:`core.shadows.volume.closed_orientation`).  ``offsets``: None, or
    :func:`~core.shadows.pcss.plane_offsets` of the light's position (made once per light, its fit's too).
    """
    orient = orientation
    sign = orient[geometry.mesh_id]
    if not isinstance(light, DirectionalLight):
        lp = np.asarray(light.position)
        for i, bounds in enumerate(geometry.mesh_bounds):   # per mesh
            if orient[i] != 0 and bounds is not None and np.all(bounds[0] <= lp) and np.all(lp <= bounds[1]):
                sign = np.where(geometry.mesh_id == i, 0, sign)
    if not sign.any():
        return np.nonzero(geometry.valid)[0]
    if isinstance(light, DirectionalLight):
        facing = raster.blocked_product(geometry.face_normal, -np.asarray(light.direction))
    else:
        facing = plane_offsets(geometry, light.position) if offsets is None else offsets
    keep = geometry.valid & ((sign == 0) | (facing * sign > 0))
    return np.nonzero(keep)[0]


def world_casters(geometry, light, orientation, cutout=None, offsets=None):
    """:class:`Casters` of a standard map: world vertices (w = 1) and the light's caster triangles
    (``cutout``: the scene's :class:`core.alpha.Cutout`, or None; ``offsets``: see :func:`caster_triangles`)."""
    ids = caster_triangles(geometry, light, orientation, offsets)
    alpha = None if cutout is None else AlphaCasters(cutout, ids)
    return Casters(geometry.homogeneous, np.take(geometry.triangles, ids, axis=0), alpha=alpha)


def _bounds_corners(bounds):
    lo, hi = bounds
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def depth_range(position, points, geometry, offsets=None):
    """(near, far) of a point or spot light's perspective maps for the samples (3, K).

    far = :func:`receiver_far`; near = NEAR_FRACTION x far, or a quarter of
    the distance from the light to the nearest plane of a valid triangle
    when that is smaller (a quarter of a lower bound of every caster's
    distance: a lower bound of its view depth within 75 degrees of a map's
    axis), but not below NEAR_MIN_FRACTION x far.  See the module docstring.
    ``offsets``: None, or :func:`~core.shadows.pcss.plane_offsets` of ``position``.
    """
    far = receiver_far(position, points)
    near = NEAR_FRACTION * far
    if geometry.valid.any():
        near = min(near, 0.25 * float(plane_gaps(geometry, position, offsets).min()))
    return max(near, NEAR_MIN_FRACTION * far), far


def receiver_far(position, points):
    """Far plane of a point or spot light's maps: 1.01 x the farthest of the samples (3, K) from the light.

    Only casters between a sample and the light can shade it, so nothing
    beyond the farthest sample matters (what lies there is clipped away).
    The Euclidean distance bounds the view depth in every map of the light.
    """
    d = 0.0
    for a in range(0, points.shape[1], LOOKUPS_PER_CHUNK):   # cache-sized blocks
        x, y, z = (points[j, a:a + LOOKUPS_PER_CHUNK] - position[j] for j in range(3))
        d = max(d, float(np.sqrt(x * x + y * y + z * z).max()))
    return 1.01 * d if d > 0 else 1.0


def constant_bias(light, points, bias_constant, axes=None):
    """The constant bias c in world units (depth units of a standard map): float or (K,) float64.

    Point and spot lights: ``bias_constant`` x each sample's distance to the
    light.  Directional lights: ``bias_constant`` x the largest side of the
    samples' box in the light's frame (``axes``: their coordinates along the
    light's axes, (3, K), as :func:`orthographic_fit` fills them; computed
    here when None).  Relative to the light's view of the samples, so that
    neither the scene's size nor a distant object changes it.
    """
    if isinstance(light, DirectionalLight):
        if axes is None:
            r = view_from_world(np.zeros(3), light.direction)[:3, :3]
            axes = raster.blocked_product(r, points)
        extent = max((float(np.ptp(axes[i])) for i in range(3)), default=0.0) if axes.shape[1] else 0.0
        return bias_constant * extent
    position = np.asarray(light.position, dtype=np.float64)
    out = np.empty(points.shape[1])
    for a in range(0, points.shape[1], LOOKUPS_PER_CHUNK):   # cache-sized blocks
        x, y, z = (points[j, a:a + LOOKUPS_PER_CHUNK] - position[j] for j in range(3))
        out[a:a + LOOKUPS_PER_CHUNK] = bias_constant * np.sqrt(x * x + y * y + z * z)
    return out


def orthographic_fit(forward, receivers, casters, resolution, pcf, name="directional", axes=None, widen=None):
    """An orthographic map along ``forward`` fitted to the receivers' light-space footprint.

    The box is the receivers' (3, K) x/y bounds in the light's frame,
    centred on them (padded so the filter taps of the outermost samples stay
    inside), and reaches from the nearest of ``casters`` (points, (N, 3),
    e.g. the scene's bounding-box corners) to the farthest receiver.
    Casters outside the footprint cannot shade a receiver under parallel
    light, so nothing is lost.  ``axes``: a (3, K) float64 array that
    receives the receivers' coordinates along the light's axes (for
    :meth:`DepthMap.lookup_terms`).  ``widen``: None, or a callable(r (3, 3)
    the light's axes as rows) -> the soft filters' search extent (world
    units) to widen the half-width by (:mod:`core.shadows.pcss`; at most
    ``pcss.MAX_WIDEN - 1`` x the half-width).
    """
    r = view_from_world(np.zeros(3), forward)[:3, :3]    # the light's axes (they depend on forward only)
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for a in range(0, receivers.shape[1], LOOKUPS_PER_CHUNK):  # cache-sized blocks
        x, y, z = receivers[:, a:a + LOOKUPS_PER_CHUNK]
        for i in range(3):
            c = r[i, 0] * x + r[i, 1] * y + r[i, 2] * z
            lo[i], hi[i] = min(lo[i], c.min()), max(hi[i], c.max())
            if axes is not None:
                axes[i, a:a + LOOKUPS_PER_CHUNK] = c
    if not np.all(np.isfinite(lo)):
        lo = hi = np.zeros(3)
    centre = 0.5 * (lo + hi)
    view = view_from_world(r.T @ centre, forward)
    cz = affine(view, casters)[:, 2]
    half = 0.5 * max(hi[0] - lo[0], hi[1] - lo[1])
    extent = max(hi[2] - lo[2], np.ptp(cz), half, 1e-9)
    half = max(half, 1e-6 * extent)
    if widen is not None:
        half += min(float(widen(r)), (pcss.MAX_WIDEN - 1.0) * half)
    half *= pad_for_filter(resolution, pcf)
    # Receivers' view depth -z runs from centre_z - hi_z to centre_z - lo_z.
    near = float(min((-cz).min(), centre[2] - hi[2]))
    far = float(centre[2] - lo[2])
    margin = 1e-3 * max(far - near, half)
    return DepthMap(view, "orthographic", resolution, near - margin, far + margin, half=half, name=name)


def light_maps(light, geometry, points, normals, opts):
    """The (not yet rendered) world-space maps of one light for the samples (3, K) ``points``.

    A light with a size under a soft ``shadow_filter`` gets a
    :class:`core.shadows.pcss.SoftFilter` (``soft``) and maps widened for its
    search; an area light then gets one perspective map along its normal
    (its axes the map's) when its samples lie within SPOT_CUBE_CUTOFF_DEG of
    it, else the cube map around its centre.  A hard light, or ``"pcf"``:
    the maps as before (an area light: the cube map at its centre).
    """
    res, pcf = opts["resolution"], opts["pcf"]
    k = points.shape[1]
    soft = None
    # The planes' offsets from a point light's centre, one pass over every triangle shared by the
    # near plane, the soft filter's nearest caster and the casters (LightMaps.caster_offsets).
    offsets = None if isinstance(light, DirectionalLight) else plane_offsets(geometry, light.position)
    if pcss.is_soft(light, opts["filter"]):
        soft = pcss.SoftFilter(light, geometry, points, normals, opts["filter"], opts["search"], opts["taps"],
                               opts["seed"], offsets)

    def fitted(lm):              # every fit's maps: with the soft filter, and the offsets for the casters
        lm.soft, lm.caster_offsets = soft, offsets
        return lm
    if isinstance(light, DirectionalLight):
        axes = np.empty((3, k))
        m = orthographic_fit(light.direction, points, _bounds_corners(geometry.bounds), res, pcf, axes=axes,
                             widen=None if soft is None else lambda r: soft.world_extent(r[:2]))
        c = constant_bias(light, points, opts["bias_constant"], axes)
        lm = LightMaps(light, [m], "orthographic", points, normals, np.zeros(k, np.int64), c,
                       [f"orthographic {res}^2 fitted to the visible samples"])
        lm.axes = axes
        return fitted(lm)
    c = constant_bias(light, points, opts["bias_constant"])
    position = np.asarray(light.position, dtype=np.float64)
    near, far = depth_range(position, points, geometry, offsets)
    if isinstance(light, SpotLight) and light.cutoff_deg <= SPOT_CUBE_CUTOFF_DEG:
        tan_half = math.tan(math.radians(light.cutoff_deg))
        view = view_from_world(position, light.direction)
        if soft is not None:
            probe = DepthMap(view, "perspective", res, near, far, tan_half=tan_half)
            tan_half *= soft.widen(probe, tan_half, points)
        m = DepthMap(view, "perspective", res, near, far, tan_half=tan_half * pad_for_filter(res, pcf), name="spot")
        lm = LightMaps(light, [m], "perspective", points, normals, np.zeros(k, np.int64), c,
                       [f"perspective {res}^2, field of view {2 * light.cutoff_deg:g} deg (the cone)"])
        return fitted(lm)
    if soft is not None and isinstance(light, AreaLight):
        view = view_from_world(position, light.direction, light.axis_y)
        probe = DepthMap(view, "perspective", res, near, far, tan_half=1.0)
        image = probe.image(points, with_view=True)             # (the search's widening reads it again)
        x, y = image[:2]
        base = float(np.max(np.maximum(np.abs(x), np.abs(y)), initial=0.0))
        if k and np.isfinite(base) and base <= math.tan(math.radians(SPOT_CUBE_CUTOFF_DEG)):
            base = max(base, 1e-6)
            tan_half = base * soft.widen(probe, base, points, image=image) * pad_for_filter(res, pcf)
            m = DepthMap(view, "perspective", res, near, far, tan_half=tan_half, name="area")
            lm = LightMaps(light, [m], "perspective", points, normals, np.zeros(k, np.int64), c,
                           [f"perspective {res}^2 along the area light's normal, half-angle "
                            f"{math.degrees(math.atan(tan_half)):.1f} deg (fitted to the samples)"])
            return fitted(lm)
    cres = opts["cube_resolution"]
    notes = [f"cube map 6 x {cres}^2"]
    if isinstance(light, SpotLight):
        notes.append(f"cone of {light.cutoff_deg:g} deg > {SPOT_CUBE_CUTOFF_DEG:g} deg: cube map instead of one map")
    face = cube_face(position, points)
    groups = [np.nonzero(face == i)[0] for i in range(len(CUBE_FACES))]      # (kept for LightMaps.per_map)
    widen = 1.0
    if soft is not None:
        # Each face's factor on the render's threads (the largest of them: the same in any order).
        wanted = [(probe, sel) for probe, sel in zip(cube_maps(position, near, far, cres, 1), groups) if len(sel)]
        widen = max([widen] + threads.parallel_map(lambda item: soft.widen(item[0], 1.0, points, item[1]), wanted,
                                                   threads.current()))
        if widen > 1.0:
            notes.append(f"faces widened x {widen:.3g} for the soft filter's search")
    maps = cube_maps(position, near, far, cres, pcf, widen=widen)
    lm = LightMaps(light, maps, "cube", points, normals, face, c, notes)
    lm.face_samples = groups
    return fitted(lm)


def prepare_light(light, geometry, points, normals, opts, orientation):
    """Rendered (whole) :class:`LightMaps` of one light for the given world-space samples (3, K)."""
    lm = light_maps(light, geometry, points, normals, opts)
    return lm.render(lm.world_casters(geometry, orientation))


def set_sample_ids(lm, samples, count):
    """Give a soft filter the samples' indices among the ``count`` covered ones (its taps' shifts)."""
    if lm.soft is not None:
        index = samples.index
        lm.soft.sample_ids = (np.arange(count, dtype=np.int64)[index] if isinstance(index, slice)
                              else np.asarray(index, dtype=np.int64))


class ShadowMaps(Technique):
    """Standard shadow maps: one map per light (a cube map for point lights)."""

    name = "shadow_map"
    label = "Shadow map"
    options = OPTIONS
    resolution_key = "shadow_map_resolution"    # the option that gives the maps' resolution

    def __init__(self, scene, geometry, surface, options, state, progress=None):
        super().__init__(scene, geometry, surface, options, state)
        self.map_opts = read_options(options, self.resolution_key)
        self.cutout = Cutout.of(scene, geometry)     # None without alpha-tested materials
        state.build_closed_orientation(progress)   # made here, where it can report progress (visibility reads it)

    def prepare_light(self, light, samples):
        with self.state.timings.stage("shadow_map: fit and casters"):
            lm = light_maps(light, self.geometry, samples.position, samples.normal, self.map_opts)
            set_sample_ids(lm, samples, self.surface.count)
            return lm

    def visibility(self, lm, samples, progress):
        # The casters (a pass over every triangle) are picked here, where progress is reported.
        message = f"shadow map: {lm.light.name}"
        progress(0.0, message)
        with self.state.timings.stage("shadow_map: fit and casters"):
            orientation = self.state.closed_orientation()
            # One pass over every triangle that reports nothing: beside a reporting thread.
            casters = threads.beating(lambda _: lm.world_casters(self.geometry, orientation, self.cutout),
                                      progress, message, first=False)
        return self.lookup(lm, casters, progress, message)

    def lookup(self, lm, casters, progress, message):
        """S of the samples: the maps ``lm`` rendered from ``casters`` and looked up (the part of
        ``progress`` after the casters, CASTERS_PART to 1)."""
        progress(CASTERS_PART, message)
        o = self.map_opts
        return lm.shadow(casters, o["pcf"], o["bias_slope"],
                         lambda f, m: progress(CASTERS_PART + (1.0 - CASTERS_PART) * f, m), self.state, o["render"])
