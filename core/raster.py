"""A vectorized triangle rasterizer: clipping, spans, top-left fill rule, z-buffer.

One pixel's path: a triangle's clip-space corners are clipped against the
near plane (and a guard band), divided by w, mapped to pixels and snapped to
1/256 pixel.  Each triangle is then cut into rows (spans): for the row of
pixel centres y + 0.5, each edge function E(x) = gx x + K is linear in x, so
the covered pixels are one interval whose ends come from an exact floor
division of integers (carried out in float64, exact here: see ``_spans``).
All spans of all triangles are expanded into fragments with one
``np.repeat`` of the span numbers.  The work is proportional to rows +
covered pixels, never to a triangle's bounding box, so a huge shadow-volume
face costs its area only.  When only some pixels are wanted (the texels a
shadow map's lookups read), :class:`Texels` lets each span count and list
its wanted pixels from a packed bit mask, and only those become fragments.

Fill rule: a pixel centre exactly on an edge belongs to the triangle for
which that edge is a *left* edge (the interior lies towards +x) or a *top*
edge (horizontal, interior below).  With snapped vertices every edge function
is evaluated exactly in int64, so two triangles sharing an edge cover each
pixel along it exactly once.

Depth is z_ndc = z_clip / w_clip, which is affine in screen space; smaller is
nearer.  It is kept in float64.
"""

from __future__ import annotations

import numpy as np

from . import threads

SUBPIXEL = 256            # snapping grid: 1/256 pixel (8 bits), as GPUs do
SUBPIXEL_BITS = 8         # SUBPIXEL = 2^8: a shift right by it is the floor of a division by it
GUARD_BAND = 8.0          # clip x and y at |ndc| <= GUARD_BAND: keeps snapped
                          # coordinates well inside int64-exact range
# Chunk sizes: small enough that a chunk's arrays stay in the CPU caches and are
# reused by the allocator (measured: 2048^2 depth maps 1.7x faster than with
# 4M-fragment chunks), large enough that Python overhead per chunk is negligible.
TRIANGLES_PER_CHUNK = 1 << 13
MAX_ROWS_PER_CHUNK = 1 << 16
MAX_FRAGMENTS_PER_CHUNK = 1 << 17
VERTICES_PER_CHUNK = 1 << 20     # the passes over every vertex, in steps (progress between them)


def gather(a, index, axis=None):
    """``np.take(a, index, axis=axis)`` for an ``index`` made in range, 0 <= index < n (n: the length
    of ``a`` along ``axis``, or its size): the same elements, 2x faster.

    It is NumPy's "clip" mode, which skips the default mode's check of every index (for an error
    that a valid index never raises): measured on the shadow maps' gathers, numpy 1.26, 1.0-1.4 ns
    per element against 2.3-2.8 ns (numpy 2: 1.2 against 1.8).  An index outside [0, n) would be
    clamped, not reported, so this is for the indices the rasterizer makes itself (spans of a
    triangle, fragments of a span, the entries of a tile table), never for a caller's.
    """
    return np.take(a, index, axis=axis, mode="clip")


def vertex_take(index, n):
    """The take for the vertex indices ``index`` of arrays of ``n`` vertices: :func:`gather` when every
    one lies in [0, n) (checked here, once for the several arrays it then indexes), else ``np.take``
    (which wraps a negative index and raises for one out of range, as a fancy index does)."""
    inside = index.size == 0 or (int(index.min()) >= 0 and int(index.max()) < n)
    return gather if inside else np.take


class Fragments:
    """A batch of fragments.

    pixel : (K,) int64, flat index y * width + x
    depth : (K,) float64, z_ndc (smaller is nearer)
    tri : (K,) int64, the caller's triangle index
    front : (K,) bool, True where the triangle is counter-clockwise in NDC
            (faces the viewer, OpenGL's convention)
    """

    __slots__ = ("pixel", "depth", "tri", "front")

    def __init__(self, pixel, depth, tri, front):
        self.pixel, self.depth, self.tri, self.front = pixel, depth, tri, front


class Tiles:
    """The square tiles of a viewport whose pixels are wanted; triangles away from them may be skipped.

    mask : (ceil(H / size), ceil(W / size)) bool, True where the tile's pixels are wanted
    size : int, tile side in pixels

    With ``at=tiles``, :func:`fragments` drops the triangles whose pixel
    bounds touch no wanted tile before their rows are set up, and (for
    depth-only fragments) cuts each span to run from the first to the last
    wanted tile it crosses.  So every fragment in a wanted tile is there,
    with the depth a full pass gives it (depth-only fragments take their
    depth from the pixel centre, not from the span's start).  (A
    :class:`Texels` carries the tiles of its pixels for the culling.)
    """

    __slots__ = ("mask", "size", "_shift", "_sat", "_starts", "_ends")

    def __init__(self, mask, size):
        self.mask = np.asarray(mask, dtype=bool)
        self.size = int(size)
        # Pixels to tiles by a shift where the size is a power of two (the same floor as // for
        # any int64, negative ones too, at half the cost).
        self._shift = self.size.bit_length() - 1 if self.size & (self.size - 1) == 0 else None
        th, tw = self.mask.shape
        sat = np.zeros((th + 1, tw + 1), dtype=np.int64)   # summed-area table: wanted tiles in a rectangle
        inner = sat[1:, 1:]
        np.cumsum(self.mask, axis=1, out=inner)
        np.cumsum(inner, axis=0, out=inner)
        self._sat = sat.reshape(-1)
        self._starts = self._ends = None

    def tile(self, pixels):
        """The tile row or column of pixel rows or columns (int64 arrays): floor(pixels / size)."""
        return pixels >> self._shift if self._shift is not None else pixels // self.size

    def rows(self, r0, r1):
        """These tiles in the tile rows [r0, r1) only: the same as ``Tiles(mask with the other rows
        False, size)``, made from this one's tables (a band of a map drawn on several threads:
        building each band's tables anew took longer than slicing them)."""
        band = Tiles.__new__(Tiles)
        band.mask = np.zeros_like(self.mask)
        band.mask[r0:r1] = self.mask[r0:r1]
        band.size, band._shift = self.size, self._shift
        th, tw = self.mask.shape
        sat = self._sat.reshape(th + 1, tw + 1)            # the wanted tiles in rows < i, columns < j
        own = np.empty_like(sat)                           # ... and in rows [r0, min(i, r1)) only
        own[:r0 + 1] = 0
        own[r0 + 1:r1 + 1] = sat[r0 + 1:r1 + 1] - sat[r0]
        own[r1 + 1:] = sat[r1] - sat[r0]
        band._sat = own.reshape(-1)
        starts, ends = self._tables()
        keep = slice(r0 * tw, r1 * tw)                      # the band's rows of the tables; no tile elsewhere
        band_ends = np.zeros_like(ends)
        band_ends[keep] = ends[keep]
        band_starts = np.full_like(starts, tw * self.size)
        band_starts[keep] = starts[keep]
        band._ends, band._starts = band_ends, band_starts
        return band

    def _tables(self):
        """The cut's tables (starts, ends), each (th * tw,) int64, made on first use."""
        if self._starts is None:
            p, tw = self.size, self.mask.shape[1]
            # Per tile row and column, in pixels: where the nearest wanted tile at or after the
            # column starts (tw p: none), and where the nearest one at or before it ends (0: none).
            col = np.arange(tw)
            ends = np.where(self.mask, col + 1, 0)                  # one past each wanted column
            np.maximum.accumulate(ends, axis=1, out=ends)
            starts = np.where(self.mask[:, ::-1], col[::-1], tw)    # the columns right to left
            np.minimum.accumulate(starts, axis=1, out=starts)
            self._ends = (ends * p).reshape(-1)      # before _starts: a thread that sees _starts set finds _ends too
            self._starts = (starts[:, ::-1] * p).reshape(-1)
        return self._starts, self._ends

    def cut(self, rows, x_lo, length):
        """Spans cut to their first and last wanted tile: (x_lo, length), length 0 where none is wanted."""
        tw = self.mask.shape[1]
        self._tables()
        base = self.tile(rows) * tw
        lo = np.maximum(x_lo, gather(self._starts, base + np.minimum(self.tile(x_lo), tw - 1)))
        end = x_lo + length
        hi = np.minimum(end, gather(self._ends, base + np.clip(self.tile(end - 1), 0, tw - 1)))
        return lo, np.maximum(hi - lo, 0)

    @classmethod
    def of_mask(cls, mask, size=8):
        """The tiles of ``size`` pixels that hold a True of the (H, W) bool ``mask``."""
        mask = np.asarray(mask, dtype=bool)
        h, w = mask.shape
        th, tw = -(-h // size), -(-w // size)
        if size == 8:       # a byte of packed bits per tile row and column: 8x fewer entries to reduce
            packed = np.zeros((th * 8, tw), dtype=np.uint8)
            packed[:h] = np.packbits(mask, axis=1)
            return cls(packed.reshape(th, 8, tw).max(axis=1) != 0, 8)
        padded = np.zeros((th * size, tw * size), dtype=bool)
        padded[:h, :w] = mask
        return cls(padded.reshape(th, size, tw, size).any(axis=(1, 3)), size)

    def any_in(self, row0, row1, col0, col1):
        """Whether any wanted tile meets each pixel rectangle [row0, row1] x [col0, col1] (inclusive, in range)."""
        tw1 = self.mask.shape[1] + 1
        r0, r1, c0, c1 = self.tile(row0), self.tile(row1) + 1, self.tile(col0), self.tile(col1) + 1
        sat = self._sat
        n = (gather(sat, r1 * tw1 + c1) - gather(sat, r0 * tw1 + c1)
             - gather(sat, r1 * tw1 + c0) + gather(sat, r0 * tw1 + c0))
        return n > 0


_POP = np.array([bin(i).count("1") for i in range(256)], dtype=np.int64)   # set bits per byte


# _LOW_POP[8 v + k]: the set bits of byte v below bit k
_LOW_POP = np.array([bin(v & ((1 << k) - 1)).count("1") for v in range(256) for k in range(8)], dtype=np.int64)


class Texels:
    """A sparse set of wanted pixels of a viewport: :func:`fragments` then yields only those.

    mask : (H, W) or (H * W,) bool, True where the pixel is wanted
    width, height : int

    Attributes
    ----------
    index : (N,) int64, the wanted pixels' flat indices row * W + col,
        ascending.  With ``at=texels``, :func:`fragments` reports a
        fragment's position in this list (its *rank*) instead of its pixel.
    col : (N,) int64, their columns
    tiles : :class:`Tiles` of 8 x 8 pixels holding a wanted pixel (used to
        drop triangles before their setup)

    How a span of row y, columns [x0, x1), finds its wanted pixels without
    touching the others: each row of the mask is packed into bytes of 8
    pixels, and B(j) counts the wanted pixels before byte j, so the rank of
    (y, x) (the number of wanted pixels before it in row-major order) is
    B(y nb + x // 8) plus the set bits of that byte below bit x % 8 (one
    table look-up; nb bytes per row).  The span holds rank(y, x1) -
    rank(y, x0) wanted pixels, at ranks rank(y, x0) onwards.  Everything
    after packing works on bytes, or on the wanted pixels.
    """

    __slots__ = ("width", "height", "col", "tiles", "_before", "_bits8", "_bytes", "_nz", "_first", "_index")

    def __init__(self, mask, width, height):
        self.width, self.height = w, h = int(width), int(height)
        mask = np.asarray(mask, dtype=bool)
        if mask.size != w * h:
            raise ValueError(f"Texels: mask has {mask.size} entries, expected width x height = {w} x {h}")
        th = -(-h // 8)
        # Rows padded to whole tiles, plus one zero row: rank(H - 1, W) with W a multiple
        # of 8 reads the byte past the last.
        packed = np.zeros((th * 8 + 1, -(-w // 8)), dtype=np.uint8)
        packed[:h] = np.packbits(mask.reshape(h, w), axis=1, bitorder="little")   # bit i of byte j: column 8j + i
        self._bytes = nb = packed.shape[1]
        self.tiles = Tiles(packed[:th * 8].reshape(th, 8, nb).max(axis=1) != 0, 8)
        bits = packed.reshape(-1)[:h * nb + 1]
        nz = np.flatnonzero(bits != 0)              # never the last byte (a zero one)
        value = gather(bits, nz)
        counts = np.zeros(len(bits), dtype=np.int32)        # (int32: at most 2^31 pixels)
        counts[nz + 1] = gather(_POP, value)
        self._before = np.cumsum(counts, dtype=np.int32)    # B(j): wanted pixels before byte j
        self._bits8 = bits.astype(np.int16) << 3             # 8 x byte j: the row of _LOW_POP
        # The wanted pixels in row-major order: bit b of the i-th nonzero byte is
        # entry 8 i + b of the bytes' bits, unpacked.
        f = np.flatnonzero(np.unpackbits(value, bitorder="little").view(bool))
        self._first, bit = f >> 3, f & 7            # the nonzero byte of each wanted pixel, and its bit
        self._nz = nz
        self.col = gather((nz % nb) * 8, self._first)
        self.col += bit
        self._index = None

    def __len__(self):
        return len(self.col)

    @property
    def index(self):
        """(N,) int64, the wanted pixels' flat indices (made on first use: a map's lookups need none)."""
        if self._index is None:
            self._index = gather(self._nz // self._bytes, self._first) * self.width + self.col
        return self._index

    def rank(self, row, x):
        """The number of wanted pixels before (row, x) in row-major order, (K,) int64, 0 <= x <= W."""
        j = row * self._bytes + (x >> 3)
        return gather(self._before, j) + gather(_LOW_POP, gather(self._bits8, j) + (x & 7))


# --------------------------------------------------------------------------
# clipping in homogeneous clip space
# --------------------------------------------------------------------------

def clip_by_plane(clip, ids, plane):
    """Clip triangles (F, 3, 4) by the half-space plane . p >= 0.

    Returns the surviving triangles and their ids; a triangle with one corner
    outside becomes two, with two outside one.  Vectorized per case.
    """
    d = clip @ plane                     # (F, 3) signed distances
    inside = d >= 0
    count = inside.sum(1)
    keep_all = count == 3
    out_c, out_i = [clip[keep_all]], [ids[keep_all]]

    def lerp(p, q, dp, dq):
        t = dp / (dp - dq)
        return p + t[:, None] * (q - p)

    # One corner inside: a smaller triangle.
    sel = np.nonzero(count == 1)[0]
    if len(sel):
        k = np.argmax(inside[sel], axis=1)        # the inside corner
        r = np.arange(len(sel))
        c = clip[sel]
        dd = d[sel]
        i0, i1, i2 = k, (k + 1) % 3, (k + 2) % 3
        p0, p1, p2 = c[r, i0], c[r, i1], c[r, i2]
        a = lerp(p0, p1, dd[r, i0], dd[r, i1])
        b = lerp(p0, p2, dd[r, i0], dd[r, i2])
        out_c.append(np.stack([p0, a, b], axis=1))
        out_i.append(ids[sel])
    # Two corners inside: a quad, split into two triangles (winding kept).
    sel = np.nonzero(count == 2)[0]
    if len(sel):
        k = np.argmin(inside[sel], axis=1)        # the outside corner
        r = np.arange(len(sel))
        c = clip[sel]
        dd = d[sel]
        i0, i1, i2 = k, (k + 1) % 3, (k + 2) % 3
        p0, p1, p2 = c[r, i0], c[r, i1], c[r, i2]
        a = lerp(p1, p0, dd[r, i1], dd[r, i0])    # on edge p0-p1
        b = lerp(p2, p0, dd[r, i2], dd[r, i0])    # on edge p2-p0
        out_c.append(np.stack([a, p1, p2], axis=1))
        out_c.append(np.stack([a, p2, b], axis=1))
        out_i.append(ids[sel])
        out_i.append(ids[sel])
    return np.concatenate(out_c), np.concatenate(out_i)


def clip_triangles(clip, ids, *, clip_far=True):
    """Clip (F, 3, 4) clip-space triangles to the view volume.

    Near plane z >= -w always (a triangle crossing it is cut, never dropped
    or flipped), the guard band |x|, |y| <= GUARD_BAND w, and the far plane
    z <= w unless ``clip_far`` is False (shadow volumes extruded to infinity
    need their far parts).  Triangles entirely outside the screen are culled
    cheaply first.
    """
    x, y, z, w = clip[..., 0], clip[..., 1], clip[..., 2], clip[..., 3]
    # Trivial reject: all three corners outside one of the frustum planes.
    out = (np.all(x > w, 1) | np.all(x < -w, 1) | np.all(y > w, 1) | np.all(y < -w, 1)
           | np.all(z < -w, 1))
    if clip_far:
        out |= np.all(z > w, 1)
    clip, ids = clip[~out], ids[~out]
    g = GUARD_BAND
    # Each plane as a function of the corners (cheaper than a 4-vector product),
    # skipped when no corner is outside it.
    planes = [(np.array([0.0, 0.0, 1.0, 1.0]), lambda c: c[..., 2] + c[..., 3])]          # near: z + w >= 0
    if clip_far:
        planes.append((np.array([0.0, 0.0, -1.0, 1.0]), lambda c: c[..., 3] - c[..., 2]))  # far: w - z >= 0
    planes += [(np.array([-1.0, 0, 0, g]), lambda c: g * c[..., 3] - c[..., 0]),
               (np.array([1.0, 0, 0, g]), lambda c: g * c[..., 3] + c[..., 0]),
               (np.array([0, -1.0, 0, g]), lambda c: g * c[..., 3] - c[..., 1]),
               (np.array([0, 1.0, 0, g]), lambda c: g * c[..., 3] + c[..., 1])]
    for plane, distance in planes:
        if distance(clip).min(initial=0.0) >= 0:
            continue
        clip, ids = clip_by_plane(clip, ids, plane)
    return clip, ids


# --------------------------------------------------------------------------
# setup and spans
# --------------------------------------------------------------------------

_HALF = SUBPIXEL // 2


def _project(points, width, height):
    """Clip-space points (..., 4) to snapped pixel coordinates.

    Returns (X, Y) int64 in 1/SUBPIXEL pixel units (y down) and z_ndc float64.

    Only a point in front of the eye and inside the guard band (w > 0,
    |x|, |y| <= GUARD_BAND w, with a factor 2 to spare for the rounding of
    clipped corners) has a projection.  The others (behind the eye, at it
    with w = 0, as a vertex on the plane of a light through its centre, or
    NaN) get X = Y = 0 and z = NaN: :func:`fragments` clips every triangle
    with such a corner first (its outcode carries the near or guard-band
    bit), so these values are never drawn, and no x / w of a w within
    rounding of 0 overflows the int64 cast.
    """
    x, y, w = points[..., 0], points[..., 1], points[..., 3]
    reach = (2.0 * GUARD_BAND) * w
    drawable = (np.abs(x) <= reach) & (np.abs(y) <= reach) & (w > 0)      # False for NaN
    inv = 1.0 / np.where(drawable, w, 1.0)
    # (Callers pass vertices (V, 4), or corners transposed to (3, F, 4).)
    X = np.rint((np.where(drawable, x, 0.0) * inv + 1.0) * (0.5 * width * SUBPIXEL)).astype(np.int64)
    Y = np.rint((1.0 - np.where(drawable, y, 0.0) * inv) * (0.5 * height * SUBPIXEL)).astype(np.int64)
    return X, Y, np.where(drawable, points[..., 2] * inv, np.nan)


def _slot_table():
    """For each pattern of edge slopes, the edges that bound a span (see ``_setup``).

    Index: sum over edges e of k_e 3^e with k_e = 1 where gx_e > 0, 2 where
    gx_e < 0, 0 where the edge is horizontal.  Row: (first, last) edge with
    gx > 0, then (first, last) edge with gx < 0 (the same edge twice when
    there is one; max and min ignore the repeat).
    """
    table = np.zeros((27, 4), dtype=np.int64)
    for code in range(27):
        kind = [(code // 3 ** e) % 3 for e in range(3)]
        pos = [e for e in range(3) if kind[e] == 1] or [0]
        neg = [e for e in range(3) if kind[e] == 2] or [0]
        table[code] = (pos[0], pos[-1], neg[0], neg[-1])
    return table


_SLOTS = _slot_table()


def _setup(X, Y, z, ids, width, height, cull, tiles=None):
    """Per-triangle edge functions, row ranges and depth planes of snapped triangles.

    X, Y : (3, F) int64 snapped corners (corner-major: each row contiguous, which
    halves the cost of every array operation here); z : (3, F) float64 z_ndc;
    ids : (F,).  Triangles with zero area, culled, covering no pixel centre,
    or (with :class:`Tiles`) meeting no wanted tile are dropped here, before
    any per-row work.
    """
    # Twice the signed area in pixel space (y down). Negative = CCW in NDC = front.
    area = (X[1] - X[0]) * (Y[2] - Y[0]) - (X[2] - X[0]) * (Y[1] - Y[0])
    front = area < 0
    keep = area != 0
    if cull == "back":
        keep &= front
    elif cull == "front":
        keep &= ~front
    # Rows (and columns) whose pixel centres lie within the triangle's extent.
    ymin, ymax = np.minimum(np.minimum(Y[0], Y[1]), Y[2]), np.maximum(np.maximum(Y[0], Y[1]), Y[2])
    xmin, xmax = np.minimum(np.minimum(X[0], X[1]), X[2]), np.maximum(np.maximum(X[0], X[1]), X[2])
    row0 = np.maximum(-((_HALF - ymin) >> SUBPIXEL_BITS), 0)     # ceil((ymin - half) / S)
    row1 = np.minimum((ymax - _HALF) >> SUBPIXEL_BITS, height - 1)
    col0 = -((_HALF - xmin) >> SUBPIXEL_BITS)
    col1 = (xmax - _HALF) >> SUBPIXEL_BITS
    keep &= (row1 >= row0) & (col1 >= np.maximum(col0, 0)) & (np.minimum(col1, width - 1) >= col0)
    if tiles is not None:
        # Only the rectangles that remain are meaningful; the others are clamped into range.
        top = np.minimum(row0, height - 1)      # (np.minimum and np.maximum: np.clip costs twice as much)
        keep &= tiles.any_in(top, np.maximum(np.minimum(row1, height - 1), top),
                             np.minimum(np.maximum(col0, 0), width - 1), np.minimum(np.maximum(col1, 0), width - 1))
    sel = np.flatnonzero(keep)
    if len(sel) < len(keep):
        X, Y, z = gather(X, sel, axis=1), gather(Y, sel, axis=1), gather(z, sel, axis=1)
        ids, front, area = gather(ids, sel), gather(front, sel), gather(area, sel)
        row0, row1, ymax = gather(row0, sel), gather(row1, sel), gather(ymax, sel)
    n = len(sel)
    # Edge e from corner e to e+1: E(p) = (b - a) x (p - a) = gx px + gy py + c.  Orient
    # every triangle so that E >= 0 inside: for a clockwise one, negate (the same as
    # reversing each edge, so the fill rule below sees the edges it would after a swap).
    sign = np.where(area < 0, -1, 1)
    gx = (Y - Y[[1, 2, 0]]) * sign
    gy = (X[[1, 2, 0]] - X) * sign
    inclusive = (gx > 0) | ((gx == 0) & (gy > 0))              # left or top edge
    # E at pixel column i and row centre py is S gx i + K with K = gx (half - X) - gy Y + gy py.
    # An edge with gx > 0 bounds the span from below: i >= ceil(-K / (S gx)) when inclusive,
    # floor(-K / (S gx)) + 1 when not; both are floor((a py + b) / d) with the integers
    #   a = -gy,  b = S gx - gx (half - X) + gy Y - inc,  d = S gx.
    # An edge with gx < 0 bounds it from above: i <= floor((K - 1 + inc) / (-S gx)), which
    # with the same a, b, d (now d < 0) is floor((a py + b + 1) / d) - 1.
    # The gx of a triangle's edges sum to 0, so each has one or two edges of each kind;
    # the slot table picks them (two slots per kind).
    d = SUBPIXEL * gx
    b = d - gx * (_HALF - X) + gy * Y - inclusive
    code = ((gx > 0) + 2 * (gx < 0)) * np.array([[1], [3], [9]])
    slots = gather(_SLOTS, code[0] + code[1] + code[2], axis=0)            # (F, 4)
    per_edge = np.empty((3, 3, n))                                         # (a, b, d) of edge e at e * n + i
    np.negative(gy, out=per_edge[0])
    per_edge[1], per_edge[2] = b, d
    bounds = gather(per_edge.reshape(3, 3 * n), slots.T * n + _ranges(n)[0], axis=1)   # (3, 4, F)
    bounds[1, 2:] += 1
    # A horizontal edge lies at the triangle's top (inclusive) or bottom (exclusive):
    # a row whose centre is exactly on a bottom edge belongs to the triangle below.
    last = ymax - _HALF
    on_row = np.flatnonzero(last % SUBPIXEL == 0)            # a bottom corner exactly on a row centre (rare)
    if len(on_row):
        gx_r, gy_r = gather(gx, on_row, axis=1), gather(gy, on_row, axis=1)
        bottom = ((gx_r == 0) & (gy_r < 0)).any(axis=0) & (gather(row1, on_row) == last[on_row] // SUBPIXEL)
        row1 = row1.copy()
        row1[on_row[bottom]] -= 1
    # Depth plane z(x, y) = zc + dzdx x + dzdy y, in pixel units.
    fx = X / SUBPIXEL
    fy = Y / SUBPIXEL
    ex1, ey1 = fx[1] - fx[0], fy[1] - fy[0]
    ex2, ey2 = fx[2] - fx[0], fy[2] - fy[0]
    dz1, dz2 = z[1] - z[0], z[2] - z[0]
    det = ex1 * ey2 - ex2 * ey1
    dzdx = (dz1 * ey2 - dz2 * ey1) / det
    dzdy = (ex1 * dz2 - ex2 * dz1) / det
    zc = z[0] - dzdx * fx[0] - dzdy * fy[0]
    return dict(ids=ids, front=front, row0=row0, nrows=np.maximum(row1 - row0 + 1, 0),
                bounds=bounds.reshape(12, n), plane=np.stack([zc, dzdx, dzdy]))


def _spans(bounds, rows, width):
    """Exact x interval [x_lo, x_lo + length) of each (triangle, row) pair.

    ``bounds`` (12, P) holds each span's triangle's a, b, d of its four slots
    (see ``_setup``).  The span starts at the larger of the two lower bounds
    and ends at the smaller of the two upper bounds, each floor(N / d) for
    the row centre py, N = a py + b.  The integers are carried in float64,
    where this is still exact and several times faster than int64 floor
    division: the guard band keeps |N| far below 2^53, so every product and
    sum is exact, and the correctly rounded quotient of two such integers
    never crosses an integer the true quotient does not reach (its error is
    below |q| 2^-53, while a non-integer q is at least 1/|d| from the next one).
    """
    a, b, d = bounds[0:4], bounds[4:8], bounds[8:12]
    py = (rows * SUBPIXEL + _HALF).astype(np.float64)      # row centre, subpixel units
    lo = np.maximum((a[0] * py + b[0]) / d[0], (a[1] * py + b[1]) / d[1])
    hi = np.minimum(np.minimum((a[2] * py + b[2]) / d[2], (a[3] * py + b[3]) / d[3]), float(width))
    # floor() is needed only where the quotient is >= 0: below 0 the span is clamped
    # at column 0 or empty either way, so truncation (a cast, much cheaper) is exact.
    # hi is floor(q) - 1 (see _setup); length = min(floor(q), width) - x_lo.
    x_lo = np.maximum(lo, 0.0).astype(np.int64)
    return x_lo, np.maximum(hi.astype(np.int64) - x_lo, 0)


_RANGES = (np.arange(0, dtype=np.int64), np.arange(0, dtype=np.float64))


def _ranges(n):
    """arange(n) as int64 and as float64: read-only views of cached arrays, grown when needed.

    The pair is replaced as one tuple, so a thread never sees one grown and the other not.
    """
    global _RANGES
    ranges = _RANGES
    if len(ranges[0]) < n:
        size = max(n, 2 * MAX_FRAGMENTS_PER_CHUNK)
        i = np.arange(size, dtype=np.int64)
        f = i.astype(np.float64)
        i.setflags(write=False)
        f.setflags(write=False)
        _RANGES = ranges = (i, f)
    return ranges[0][:n], ranges[1][:n]


def _expand(t, tri_index, rows, x_lo, length, width, depth_only=False):
    """Fragments of the given spans.

    Each fragment finds its span once (``np.repeat`` of the span numbers);
    everything else is gathered with that index.  The column offset inside
    a span is exact (integers), and depth is the span's start depth plus
    dzdx per column.
    """
    if not depth_only:
        # (Depth-only spans stay, empty ones too: _emit dropped those without a pixel centre,
        # the cut empties few, and a span of no fragment yields none below.)
        keep = np.flatnonzero(length)
        tri_index, rows, x_lo, length = (gather(a, keep) for a in (tri_index, rows, x_lo, length))
    start = np.cumsum(length) - length
    own = np.repeat(_ranges(len(length))[0], length)                 # span of each fragment
    index, findex = _ranges(len(own))
    x_first = x_lo - start                                          # the column of fragment 0's place
    pixel = gather(rows * width + x_first, own) + index             # span start + column within it
    zc, dzdx, dzdy = gather(t["plane"], tri_index, axis=1)
    if depth_only:
        # The plane at the pixel centre, as _expand_at computes it: a depth map
        # rendered whole and one rendered at some texels agree there to the bit.
        col = gather(x_first.astype(np.float64), own)
        col += findex
        depth = gather(dzdx, own) * col
        depth += gather(zc + dzdy * (rows + 0.5) + 0.5 * dzdx, own)
        return Fragments(pixel, depth, None, None)
    # Column within the span, exact in float64 (integers far below 2^53): a fragment's
    # depth does not depend on the batch, so passes that compare depths of the same
    # triangle (the camera's z-buffer and the shadow volumes' caps) agree to the bit.
    offset = findex - gather(start.astype(np.float64), own)
    z_lo = zc + dzdy * (rows + 0.5) + dzdx * (x_lo + 0.5)
    depth = gather(z_lo, own) + gather(dzdx, own) * offset
    span_tri = gather(tri_index, own)
    return Fragments(pixel, depth, gather(t["ids"], span_tri), gather(t["front"], span_tri))


def _expand_at(t, at, tri_index, rows, first, count):
    """Fragments of the given spans at the wanted pixels of :class:`Texels` ``at`` only.

    ``first``, ``count`` (P,): the rank of each span's first wanted pixel
    and how many it holds.  Fragment.pixel is the rank (the position in
    ``at.index``).  Depth is the triangle's plane at the pixel centre,
    (zc + dzdy (row + 1/2) + dzdx / 2) + dzdx col, in this order of
    operations, which does not depend on the batch, and is what ``_expand``
    gives depth-only fragments too.
    """
    keep = np.flatnonzero(count)
    tri_index, rows, first, count = (gather(a, keep) for a in (tri_index, rows, first, count))
    start = np.cumsum(count) - count
    own = np.repeat(_ranges(len(count))[0], count)                   # span of each fragment
    rank = gather(first - start, own) + _ranges(len(own))[0]
    zc, dzdx, dzdy = gather(t["plane"], tri_index, axis=1)
    depth = gather(dzdx, own) * gather(at.col, rank)
    depth += gather(zc + dzdy * (rows + 0.5) + 0.5 * dzdx, own)
    return Fragments(rank, depth, None, None)


def _chunks(counts, limit):
    """(a, b) ranges of consecutive items whose ``counts`` sum to at most ``limit`` (at least one item each)."""
    csum = np.cumsum(counts)
    a, m = 0, len(counts)
    while a < m:
        before = csum[a - 1] if a else 0
        b = max(int(np.searchsorted(csum, before + limit, side="right")), a + 1)
        yield a, b
        a = b


def _emit(t, width, depth_only=False, at=None):
    """Yield the fragments of set-up triangles in memory-bounded chunks."""
    nrows, row0 = t["nrows"], t["row0"]
    for i, j in _chunks(nrows, MAX_ROWS_PER_CHUNK):
        nr = nrows[i:j]
        local = np.repeat(_ranges(j - i)[0], nr)              # each span's triangle, from i
        tri_index = local + i if i else local
        # Row of span p of triangle k: row0[k] + p - (first span of k) = (row0 - first)[k] + p.
        first = np.cumsum(nr) - nr
        rows = gather(row0[i:j] - first, local) + _ranges(len(local))[0]
        x_lo, length = _spans(gather(t["bounds"], tri_index, axis=1), rows, width)
        if isinstance(at, Texels):
            # The span of row r, columns [x0, x0 + length), holds the wanted pixels of
            # ranks rank0 .. rank0 + count - 1 (see Texels).
            x0 = np.minimum(x_lo, width)                     # an empty span may start past the row's end
            rank0 = at.rank(rows, x0)
            count = at.rank(rows, x0 + length) - rank0
            for a, b in _chunks(count, MAX_FRAGMENTS_PER_CHUNK):
                yield _expand_at(t, at, tri_index[a:b], rows[a:b], rank0[a:b], count[a:b])
            continue
        if depth_only:
            # A quarter to a third of the rows of small triangles hold no pixel centre: those
            # are dropped here, before their cut to the tiles (which empties few others), and
            # _expand keeps the rest.
            live = np.flatnonzero(length)
            if len(live) < len(length):
                tri_index, rows, x_lo, length = (gather(a, live) for a in (tri_index, rows, x_lo, length))
            if at is not None:
                x_lo, length = at.cut(rows, x_lo, length)
        for a, b in _chunks(length, MAX_FRAGMENTS_PER_CHUNK):
            yield _expand(t, tri_index[a:b], rows[a:b], x_lo[a:b], length[a:b], width, depth_only)


# Outcode bits of a clip-space vertex.
_RIGHT, _LEFT, _TOP, _BOTTOM, _NEAR, _FAR, _GUARD = 1, 2, 4, 8, 16, 32, 64
CLIPPED = _NEAR | _FAR | _GUARD    # the bits of project_vertices' codes whose triangles fragments clips
OUTSIDE = _RIGHT | _LEFT | _TOP | _BOTTOM | _NEAR | _FAR   # a bit all three corners share: fragments drops it


def _outcodes(v, clip_far):
    x, y, z, w = (np.ascontiguousarray(v[..., k]) for k in range(4))
    bits = [(x > w, _RIGHT), (x < -w, _LEFT), (y > w, _TOP), (y < -w, _BOTTOM), (z < -w, _NEAR),
            # "Not inside", so that a NaN corner, or one with w = 0 (x = y = 0: what
            # _project cannot divide by), is clipped too (and then dropped).
            (~((np.abs(x) <= GUARD_BAND * w) & (np.abs(y) <= GUARD_BAND * w) & (w > 0)), _GUARD)]
    if clip_far:
        bits.append((z > w, _FAR))
    c = np.zeros(x.shape, dtype=np.uint8)
    for test, bit in bits:       # bool -> uint8 is a free view; or-ing bytes is cheap
        c |= test.view(np.uint8) * np.uint8(bit)
    return c


def project_vertices(clip, width, height, clip_far=True, progress=None):
    """Outcodes and snapped projections of clip-space vertices (V, 4): (codes, X, Y, z), each (V,).

    What :func:`fragments` computes once per vertex before its triangles;
    pass it as ``projected=`` to rasterize several sets of triangles of the
    same vertices (the parts of a z-buffer on several threads) without
    repeating it.  In chunks of VERTICES_PER_CHUNK vertices with
    ``progress(0.0, "rasterize")`` between them (each value depends on its
    own vertex only, so the chunks join to the one-pass arrays).
    """
    return _vertex_pass(np.asarray(clip, dtype=np.float64), width, height, clip_far, progress)


def _vertex_pass(clip, width, height, clip_far, progress=None):
    """:func:`project_vertices` of float64 ``clip``."""
    n = len(clip)
    if progress is None or n <= VERTICES_PER_CHUNK:
        if progress is not None:
            progress(0.0, "rasterize")
        return (_outcodes(clip, clip_far),) + _project(clip, width, height)
    codes = np.empty(n, dtype=np.uint8)
    X, Y = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    z = np.empty(n)
    for a in range(0, n, VERTICES_PER_CHUNK):
        progress(0.0, "rasterize")
        sl = slice(a, min(a + VERTICES_PER_CHUNK, n))
        codes[sl] = _outcodes(clip[sl], clip_far)
        X[sl], Y[sl], z[sl] = _project(clip[sl], width, height)
    return codes, X, Y, z


def _reporting(batches, progress, fraction):
    """Yield ``batches``, calling ``progress(fraction, "rasterize")`` after each (None: no calls)."""
    if progress is None:
        yield from batches
        return
    for batch in batches:
        yield batch
        progress(fraction, "rasterize")


def fragments(clip, width, height, *, ids=None, triangles=None, cull=None, clip_far=True, depth_only=False,
              at=None, progress=None, projected=None):
    """Yield :class:`Fragments` batches of triangles.

    Parameters
    ----------
    clip : (F, 3, 4) float64, or (V, 4) float64 with ``triangles``
        Clip-space corners (OpenGL convention: visible where -w <= x, y, z <= w),
        or clip-space vertices that ``triangles`` index (faster: each vertex is
        projected once).
    width, height : int
        Viewport in pixels.
    ids : (F,) int64, optional
        Index reported per fragment (default: arange(F)).
    triangles : (F, 3) int64, optional
        Vertex indices into ``clip`` (V, 4).
    cull : None, "back" or "front"
        Skip back faces (clockwise in NDC) or front faces.
    clip_far : bool
        Clip at the far plane (False for geometry extruded to infinity).
    depth_only : bool
        Leave ``tri`` and ``front`` of the fragments None (shadow maps need depth only).
    at : :class:`Texels` or :class:`Tiles`, optional
        Texels: only the fragments at these pixels, each batch's ``pixel``
        then being the fragment's rank in ``at.index`` (not its flat pixel
        index), ``tri`` and ``front`` None.  Triangles that touch none of
        them are dropped before their rows are set up (``at.tiles``), spans
        that cross none yield nothing, and the others only their wanted
        pixels: the work is per triangle and row as usual, but per *wanted*
        pixel instead of per covered pixel.  Tiles: the triangles that
        touch no wanted tile are dropped, and depth-only spans are cut to
        the wanted tiles (see :class:`Tiles`).
    progress : callable(fraction, message), optional
        Called after each batch and each chunk of TRIANGLES_PER_CHUNK
        triangles with the fraction of the triangles done (it may raise,
        e.g. core.Cancelled, which ends the iteration): a bounded piece of
        work lies between two calls.

    projected : (codes, X, Y, z), optional
        :func:`project_vertices` of ``clip`` (with ``triangles`` only), when
        the caller has it already.

    Memory is bounded: at most MAX_ROWS_PER_CHUNK spans and about
    MAX_FRAGMENTS_PER_CHUNK fragments are alive at once (a few tens of MB).
    """
    clip = np.asarray(clip, dtype=np.float64)
    tiles = at.tiles if isinstance(at, Texels) else at
    if isinstance(at, Texels) and (at.width, at.height) != (width, height):
        raise ValueError(f"fragments: at= is a set of pixels of a {at.width} x {at.height} viewport, "
                         f"not of this {width} x {height} one")
    n_tri = len(clip) if triangles is None else len(triangles)
    ids = np.arange(n_tri, dtype=np.int64) if ids is None else np.asarray(ids, dtype=np.int64)
    if n_tri == 0:
        return
    if triangles is not None:
        triangles = np.asarray(triangles, dtype=np.int64)
        codes, X, Y, z = (_vertex_pass(clip, width, height, clip_far, progress) if projected is None
                          else projected)
        for c0 in range(0, n_tri, TRIANGLES_PER_CHUNK):
            done = c0 / n_tri
            if progress is not None:
                progress(done, "rasterize")
            tri = triangles[c0:c0 + TRIANGLES_PER_CHUNK]
            tid = ids[c0:c0 + TRIANGLES_PER_CHUNK]
            take = vertex_take(tri, len(codes))          # the caller's vertex indices: checked once
            c = take(codes, tri)
            both = c[:, 0] & c[:, 1] & c[:, 2]
            either = c[:, 0] | c[:, 1] | c[:, 2]
            visible = (both & OUTSIDE) == 0
            needs_clip = (either & (_NEAR | _FAR | _GUARD)) != 0
            easy = np.nonzero(visible & ~needs_clip)[0]
            hard = np.nonzero(visible & needs_clip)[0]
            t_easy = gather(tri, easy, axis=0).T       # (3, F): corner-major for _setup (a take: 4x a fancy index)
            corners = (take(X, t_easy), take(Y, t_easy), take(z, t_easy))
            yield from _reporting(_emit(_setup(*corners, gather(tid, easy), width, height, cull, tiles), width,
                                        depth_only, at), progress, done)
            if len(hard):
                hc, hi = clip_triangles(clip[tri[hard]], tid[hard], clip_far=clip_far)
                ok = np.all(hc[..., 3] > 0, axis=1)      # as below: guards NaN corners
                hc, hi = hc[ok], hi[ok]
                if len(hc):
                    hx, hy, hz = _project(hc.transpose(1, 0, 2), width, height)
                    yield from _reporting(_emit(_setup(hx, hy, hz, hi, width, height, cull, tiles), width,
                                                depth_only, at), progress, done)
        if progress is not None:
            progress(1.0, "rasterize")
        return
    # Corner input: clip in chunks of triangles so that clipping copies stay bounded too.
    for c0 in range(0, n_tri, TRIANGLES_PER_CHUNK):
        if progress is not None:
            progress(c0 / n_tri, "rasterize")
        cc, ci = clip_triangles(clip[c0:c0 + TRIANGLES_PER_CHUNK], ids[c0:c0 + TRIANGLES_PER_CHUNK],
                                clip_far=clip_far)
        ok = np.all(cc[..., 3] > 0, axis=1)      # clipping guarantees this; guards NaN too
        cc, ci = cc[ok], ci[ok]
        if len(cc) == 0:
            continue
        X, Y, z = _project(np.ascontiguousarray(cc.transpose(1, 0, 2)), width, height)
        yield from _reporting(_emit(_setup(X, Y, z, ci, width, height, cull, tiles), width, depth_only, at), progress,
                              c0 / n_tri)
    if progress is not None:
        progress(1.0, "rasterize")


def zbuffer(clip, width, height, *, ids=None, triangles=None, cull=None, progress=None, projected=None):
    """Nearest triangle and depth per pixel (``progress``, ``projected`` as for :func:`fragments`).

    Returns (tri (H*W,) int64 with -1 where empty, depth (H*W,) float64 z_ndc
    with +inf where empty).  Ties in depth go to the fragment drawn last in
    the batch order (deterministic): each pixel's triangle is that of the
    last fragment, in drawing order, of the least depth.  So the z-buffers
    of consecutive parts of the triangles, joined in order by
    :func:`join_zbuffers`, are this one's to the bit.
    """
    n = width * height
    depth = np.full(n, np.inf)
    tri = np.full(n, -1, dtype=np.int64)
    draw(tri, depth, fragments(clip, width, height, ids=ids, triangles=triangles, cull=cull, progress=progress,
                               projected=projected))
    return tri, depth


def draw(tri, depth, frags):
    """The depth test of :func:`zbuffer`: the fragments ``frags`` (an iterable of :class:`Fragments`)
    drawn into the buffers ``tri`` and ``depth`` in place, each pixel keeping the last fragment of
    the least depth (so fragments drawn by several calls in order give one call's buffers)."""
    for frag in frags:
        np.minimum.at(depth, frag.pixel, frag.depth)
        win = frag.depth <= depth[frag.pixel]
        tri[frag.pixel[win]] = frag.tri[win]


def join_zbuffers(first, later):
    """The z-buffer (tri, depth) of two parts drawn one after the other, ``first`` then ``later``.

    The later part's fragment wins where its depth is at most the first's
    (as when drawn in one pass: the last fragment of the least depth), so
    joining the parts' buffers in drawing order gives the one-pass buffer.
    ``first`` is updated in place and returned.
    """
    tri, depth = first
    tri2, depth2 = later
    win = np.flatnonzero(depth2 <= depth)
    tri[win] = gather(tri2, win)
    depth[win] = gather(depth2, win)
    return tri, depth


BLAS_ROWS = 1 << 14     # rows per matrix product of clip_coordinates (see there)
GEMV_ELEMENTS = 8192    # elements per matrix-vector product of blocked_product (see there)


def clip_coordinates(clip_from_world, positions, n_threads=1):
    """(N, 3) world positions to (N, 4) homogeneous clip coordinates.

    The product runs in blocks of at most :data:`BLAS_ROWS` rows (on
    ``n_threads`` threads, :func:`core.threads.parallel_map`).  OpenBLAS,
    NumPy's usual matrix library, splits a larger product (above 21845 x 4
    x 3 here) over threads of its own, which then busy-wait for new work:
    measured, 0.1 s of CPU time on another core after one product of 100k
    vertices, the core the passes' own threads would use.  A block this
    small runs in the caller's thread, and no thread of OpenBLAS wakes.
    Each row's value is its own (the kernel computes an element alike in
    any block of two rows or more, and :func:`core.threads.ranges` never
    cuts a block of one: measured for every block size from 2 to 16385),
    so the blocks join to the one-product array to the bit.
    """
    m = np.asarray(clip_from_world, dtype=np.float64)
    n = len(positions)
    if n <= BLAS_ROWS:
        return positions @ m[:, :3].T + m[:, 3]
    out = np.empty((n, 4), dtype=np.result_type(positions.dtype, m.dtype))

    def block(span):
        a, b = span
        out[a:b] = positions[a:b] @ m[:, :3].T + m[:, 3]

    threads.parallel_map(block, threads.ranges(n, BLAS_ROWS), n_threads)
    return out


def blocked_product(a, b):
    """a @ b of a long (N, k) ``a`` and a small ``b``, or a small ``a`` and a long (k, N) ``b``, in
    blocks along N (:func:`core.threads.ranges`), in the caller's thread.

    OpenBLAS splits a larger product over threads of its own, which then busy-wait on another
    core for about 0.1 s of CPU time (measured, :func:`clip_coordinates`): the core the passes'
    own threads use next.  A matrix times a matrix stays in the caller's thread up to
    m n k = 2^18 (:data:`BLAS_ROWS` rows of four by four); a matrix times a vector (gemv) up to
    m n < 9216 only, so those run in blocks of :data:`GEMV_ELEMENTS` // k rows (measured: a
    (3100, 3) @ (3,) product wakes the threads, a (3000, 3) one does not).  Each element is its
    own dot product, the same in any block of two or more (checked, tests/test_pcss_shortcuts.py),
    so the blocks join to the one product's array to the bit.
    """
    a, b = np.asarray(a), np.asarray(b)
    vector = a.ndim == 1 or b.ndim == 1
    if a.ndim == 2 and len(a) > BLAS_ROWS or vector and a.ndim == 2 and a.size >= GEMV_ELEMENTS:
        rows = GEMV_ELEMENTS // a.shape[1] if vector else BLAS_ROWS
        out = np.empty(a.shape[:1] + b.shape[1:], dtype=np.result_type(a, b))
        for lo, hi in threads.ranges(len(a), rows):
            out[lo:hi] = a[lo:hi] @ b
        return out
    if b.ndim == 2 and b.shape[1] > BLAS_ROWS or vector and b.ndim == 2 and b.size >= GEMV_ELEMENTS:
        rows = GEMV_ELEMENTS // b.shape[0] if vector else BLAS_ROWS
        out = np.empty(a.shape[:-1] + b.shape[1:], dtype=np.result_type(a, b))
        for lo, hi in threads.ranges(b.shape[1], rows):
            out[..., lo:hi] = a @ b[:, lo:hi]
        return out
    return a @ b
