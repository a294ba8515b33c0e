"""A vectorized triangle rasterizer: clipping, spans, top-left fill rule, z-buffer.

One pixel's path: a triangle's clip-space corners are clipped against the
near plane (and a guard band), divided by w, mapped to pixels and snapped to
1/256 pixel.  Each triangle is then cut into rows (spans): for the row of
pixel centres y + 0.5, each edge function E(x) = gx x + K is linear in x, so
the covered pixels are one interval whose ends come from an exact integer
division.  All spans of all triangles are expanded into fragments with one
``np.repeat``.  The work is proportional to rows + covered pixels, never to a
triangle's bounding box, so a huge shadow-volume face costs its area only.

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

SUBPIXEL = 256            # snapping grid: 1/256 pixel (8 bits), as GPUs do
GUARD_BAND = 8.0          # clip x and y at |ndc| <= GUARD_BAND: keeps snapped
                          # coordinates well inside int64-exact range
# Chunk sizes: small enough that a chunk's arrays stay in the CPU caches and are
# reused by the allocator (measured: 2048^2 depth maps 1.7x faster than with
# 4M-fragment chunks), large enough that Python overhead per chunk is negligible.
TRIANGLES_PER_CHUNK = 1 << 13
MAX_ROWS_PER_CHUNK = 1 << 16
MAX_FRAGMENTS_PER_CHUNK = 1 << 18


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
    """Clip-space points (..., 4) with w > 0 to snapped pixel coordinates.

    Returns (X, Y) int64 in 1/SUBPIXEL pixel units (y down) and z_ndc float64.
    """
    w = points[..., 3]
    inv = 1.0 / np.where(w > 0, w, 1.0)
    # (Callers pass vertices (V, 4), or corners transposed to (3, F, 4).)
    X = np.rint((points[..., 0] * inv + 1.0) * (0.5 * width * SUBPIXEL)).astype(np.int64)
    Y = np.rint((1.0 - points[..., 1] * inv) * (0.5 * height * SUBPIXEL)).astype(np.int64)
    return X, Y, points[..., 2] * inv


def _setup(X, Y, z, ids, width, height, cull):
    """Per-triangle edge functions, row ranges and depth planes of snapped triangles.

    X, Y : (3, F) int64 snapped corners (corner-major: each row contiguous, which
    halves the cost of every array operation here); z : (3, F) float64 z_ndc;
    ids : (F,).  Triangles with zero area, culled, or covering no pixel centre
    are dropped here, before any per-row work.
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
    row0 = np.maximum(-((_HALF - ymin) // SUBPIXEL), 0)          # ceil((ymin - half) / S)
    row1 = np.minimum((ymax - _HALF) // SUBPIXEL, height - 1)
    col0 = -((_HALF - xmin) // SUBPIXEL)
    col1 = (xmax - _HALF) // SUBPIXEL
    keep &= (row1 >= row0) & (col1 >= np.maximum(col0, 0)) & (np.minimum(col1, width - 1) >= col0)
    sel = np.nonzero(keep)[0]
    X, Y, z = X[:, sel], Y[:, sel], z[:, sel]
    ids, front, area = ids[sel], front[sel], area[sel]
    row0, row1 = row0[sel], row1[sel]
    # Orient every triangle so that area > 0 (edge functions >= 0 inside): swap corners 1 and 2.
    flip = area < 0
    X = np.stack([X[0], np.where(flip, X[2], X[1]), np.where(flip, X[1], X[2])])
    Y = np.stack([Y[0], np.where(flip, Y[2], Y[1]), np.where(flip, Y[1], Y[2])])
    z = np.stack([z[0], np.where(flip, z[2], z[1]), np.where(flip, z[1], z[2])])
    # Edge e from corner e to e+1: E(p) = (b - a) x (p - a) = gx px + gy py + c, > 0 inside.
    bx, by = X[[1, 2, 0]], Y[[1, 2, 0]]
    gx = Y - by
    gy = bx - X
    inclusive = ((gx > 0) | ((gx == 0) & (gy > 0))).astype(np.int64)   # left or top edge
    # E at pixel column i and row centre py is S gx i + K with K = k0 + gy py.
    k0 = gx * (_HALF - X) - gy * Y
    # An edge with gx > 0 bounds the span from below, gx < 0 from above:
    #   gx > 0: i >= ceil(-K / step) (inclusive) or floor(-K / step) + 1, = floor((step - K - inc) / step)
    #   gx < 0: i <= floor(K / -step) (inclusive) or ceil(K / -step) - 1, = floor((K - 1 + inc) / -step)
    # both of the form floor((a py + b) / d).  The gx of a triangle's edges sum to 0,
    # so each has one or two edges of each kind: two slots per kind, the first and the
    # last such edge (the same edge twice when there is one, which max/min ignore).
    cols = np.arange(gx.shape[1])
    pos, neg = gx > 0, gx < 0
    slots = [np.argmax(pos, axis=0), 2 - np.argmax(pos[::-1], axis=0),
             np.argmax(neg, axis=0), 2 - np.argmax(neg[::-1], axis=0)]
    g = [gx[k, cols] for k in slots]
    h = [gy[k, cols] for k in slots]
    c = [k0[k, cols] for k in slots]
    inc = [inclusive[k, cols] for k in slots]
    S = SUBPIXEL
    bounds = np.stack([-h[0], -h[1], S * g[0] - c[0] - inc[0], S * g[1] - c[1] - inc[1], S * g[0], S * g[1],
                       h[2], h[3], c[2] - 1 + inc[2], c[3] - 1 + inc[3], -S * g[2], -S * g[3]])   # (12, F)
    # A horizontal edge lies at the triangle's top (inclusive) or bottom (exclusive):
    # a row whose centre is exactly on a bottom edge belongs to the triangle below.
    on_bottom = ((gx == 0) & (gy < 0) & (Y == Y.max(0))).any(axis=0) & ((Y.max(0) - _HALF) % SUBPIXEL == 0)
    row1 = row1 - (on_bottom & (row1 == (Y.max(0) - _HALF) // SUBPIXEL))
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
                bounds=bounds, zc=zc, dzdx=dzdx, dzdy=dzdy)


def _spans(t, tri_index, rows, width):
    """Exact x interval [x_lo, x_lo + length) of each (triangle, row) pair.

    The span starts at the largest of the triangle's lower bounds and ends at
    the smallest of its upper bounds, each floor((a py + b) / d) for the row
    centre py: one exact int64 floor division per bound (see ``_setup``).
    """
    e = t["bounds"][:, tri_index]                # (12, P)
    py = rows * SUBPIXEL + _HALF                 # row centre, subpixel units
    lo = np.maximum((e[0] * py + e[2]) // e[4], (e[1] * py + e[3]) // e[5])
    hi = np.minimum((e[6] * py + e[8]) // e[10], (e[7] * py + e[9]) // e[11])
    x_lo = np.maximum(lo, 0)
    return x_lo, np.maximum(np.minimum(hi, width - 1) - x_lo + 1, 0)


def _expand(t, tri_index, rows, x_lo, length, width, depth_only=False):
    """Fragments of the given spans.

    Per-span values are spread with ``np.repeat`` (a sequential copy) rather
    than gathered per fragment; the column offset inside its span is exact
    (integers), and depth is the span's start depth plus dzdx per column.
    """
    keep = np.nonzero(length > 0)[0]
    tri_index, rows, x_lo, length = tri_index[keep], rows[keep], x_lo[keep], length[keep]
    total = int(length.sum())
    start = np.cumsum(length) - length
    offset = np.arange(total) - np.repeat(start, length)            # column within the span
    pixel = np.repeat(rows * width + x_lo, length) + offset
    dzdx = t["dzdx"][tri_index]
    z_lo = t["zc"][tri_index] + t["dzdy"][tri_index] * (rows + 0.5) + dzdx * (x_lo + 0.5)
    depth = np.repeat(z_lo, length) + np.repeat(dzdx, length) * offset
    if depth_only:
        return Fragments(pixel, depth, None, None)
    return Fragments(pixel, depth, np.repeat(t["ids"][tri_index], length),
                     np.repeat(t["front"][tri_index], length))


def _emit(t, width, depth_only=False):
    """Yield the fragments of set-up triangles in memory-bounded chunks."""
    nrows, row0 = t["nrows"], t["row0"]
    csum = np.cumsum(nrows)
    n = len(nrows)
    i = 0
    while i < n:
        base = csum[i - 1] if i else 0
        j = max(int(np.searchsorted(csum, base + MAX_ROWS_PER_CHUNK, side="right")), i + 1)
        tri_index = np.repeat(np.arange(i, j), nrows[i:j])
        starts = np.cumsum(nrows[i:j]) - nrows[i:j]
        rows = row0[tri_index] + (np.arange(len(tri_index)) - np.repeat(starts, nrows[i:j]))
        x_lo, length = _spans(t, tri_index, rows, width)
        lsum = np.cumsum(length)
        a, m = 0, len(length)
        while a < m:
            b0 = lsum[a - 1] if a else 0
            b = max(int(np.searchsorted(lsum, b0 + MAX_FRAGMENTS_PER_CHUNK, side="right")), a + 1)
            yield _expand(t, tri_index[a:b], rows[a:b], x_lo[a:b], length[a:b], width, depth_only)
            a = b
        i = j


# Outcode bits of a clip-space vertex.
_RIGHT, _LEFT, _TOP, _BOTTOM, _NEAR, _FAR, _GUARD = 1, 2, 4, 8, 16, 32, 64


def _outcodes(v, clip_far):
    x, y, z, w = v[..., 0], v[..., 1], v[..., 2], v[..., 3]
    c = ((x > w) * _RIGHT | (x < -w) * _LEFT | (y > w) * _TOP | (y < -w) * _BOTTOM | (z < -w) * _NEAR
         | ((np.abs(x) > GUARD_BAND * w) | (np.abs(y) > GUARD_BAND * w)) * _GUARD).astype(np.uint8)
    if clip_far:
        c |= ((z > w) * _FAR).astype(np.uint8)
    return c


def fragments(clip, width, height, *, ids=None, triangles=None, cull=None, clip_far=True, depth_only=False):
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

    Memory is bounded: at most MAX_ROWS_PER_CHUNK spans and about
    MAX_FRAGMENTS_PER_CHUNK fragments are alive at once (a few tens of MB).
    """
    clip = np.asarray(clip, dtype=np.float64)
    n_tri = len(clip) if triangles is None else len(triangles)
    ids = np.arange(n_tri, dtype=np.int64) if ids is None else np.asarray(ids, dtype=np.int64)
    if n_tri == 0:
        return
    if triangles is not None:
        triangles = np.asarray(triangles, dtype=np.int64)
        codes = _outcodes(clip, clip_far)
        X, Y, z = _project(clip, width, height)
        for c0 in range(0, n_tri, TRIANGLES_PER_CHUNK):
            tri = triangles[c0:c0 + TRIANGLES_PER_CHUNK]
            tid = ids[c0:c0 + TRIANGLES_PER_CHUNK]
            c = codes[tri]
            both = c[:, 0] & c[:, 1] & c[:, 2]
            either = c[:, 0] | c[:, 1] | c[:, 2]
            visible = (both & (_RIGHT | _LEFT | _TOP | _BOTTOM | _NEAR | _FAR)) == 0
            needs_clip = (either & (_NEAR | _FAR | _GUARD)) != 0
            easy = np.nonzero(visible & ~needs_clip)[0]
            hard = np.nonzero(visible & needs_clip)[0]
            t_easy = tri[easy].T                        # (3, F): corner-major for _setup
            yield from _emit(_setup(X[t_easy], Y[t_easy], z[t_easy], tid[easy], width, height, cull), width, depth_only)
            if len(hard):
                hc, hi = clip_triangles(clip[tri[hard]], tid[hard], clip_far=clip_far)
                if len(hc):
                    hx, hy, hz = _project(hc.transpose(1, 0, 2), width, height)
                    yield from _emit(_setup(hx, hy, hz, hi, width, height, cull), width, depth_only)
        return
    # Corner input: clip in chunks of triangles so that clipping copies stay bounded too.
    for c0 in range(0, n_tri, TRIANGLES_PER_CHUNK):
        cc, ci = clip_triangles(clip[c0:c0 + TRIANGLES_PER_CHUNK], ids[c0:c0 + TRIANGLES_PER_CHUNK],
                                clip_far=clip_far)
        ok = np.all(cc[..., 3] > 0, axis=1)      # clipping guarantees this; guards NaN too
        cc, ci = cc[ok], ci[ok]
        if len(cc) == 0:
            continue
        X, Y, z = _project(np.ascontiguousarray(cc.transpose(1, 0, 2)), width, height)
        yield from _emit(_setup(X, Y, z, ci, width, height, cull), width, depth_only)


def zbuffer(clip, width, height, *, ids=None, triangles=None, cull=None):
    """Nearest triangle and depth per pixel.

    Returns (tri (H*W,) int64 with -1 where empty, depth (H*W,) float64 z_ndc
    with +inf where empty).  Ties in depth go to the fragment drawn last in
    the batch order (deterministic).
    """
    n = width * height
    depth = np.full(n, np.inf)
    tri = np.full(n, -1, dtype=np.int64)
    for frag in fragments(clip, width, height, ids=ids, triangles=triangles, cull=cull):
        np.minimum.at(depth, frag.pixel, frag.depth)
        win = frag.depth <= depth[frag.pixel]
        tri[frag.pixel[win]] = frag.tri[win]
    return tri, depth


def clip_coordinates(clip_from_world, positions):
    """(N, 3) world positions to (N, 4) homogeneous clip coordinates."""
    m = np.asarray(clip_from_world, dtype=np.float64)
    return positions @ m[:, :3].T + m[:, 3]
