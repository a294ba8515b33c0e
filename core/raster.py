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
MAX_ROWS_PER_CHUNK = 1 << 21
MAX_FRAGMENTS_PER_CHUNK = 1 << 22   # ~4M fragments * ~40 bytes = ~170 MB peak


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

def _clip_by_plane(clip, ids, plane):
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
        clip, ids = _clip_by_plane(clip, ids, plane)
    return clip, ids


# --------------------------------------------------------------------------
# setup and spans
# --------------------------------------------------------------------------

def _setup(clip, ids, width, height, cull):
    """Project, snap and orient triangles; returns per-triangle arrays."""
    w = clip[..., 3]
    ok = np.all(w > 0, axis=1)          # clipping guarantees this; guards NaN too
    clip, ids, w = clip[ok], ids[ok], w[ok]
    ndc = clip[..., :3] / w[..., None]
    sx = (ndc[..., 0] + 1.0) * (0.5 * width)
    sy = (1.0 - ndc[..., 1]) * (0.5 * height)
    X = np.rint(sx * SUBPIXEL).astype(np.int64)
    Y = np.rint(sy * SUBPIXEL).astype(np.int64)
    z = ndc[..., 2]
    # Twice the signed area in pixel space (y down). Negative = CCW in NDC = front.
    area = (X[:, 1] - X[:, 0]) * (Y[:, 2] - Y[:, 0]) - (X[:, 2] - X[:, 0]) * (Y[:, 1] - Y[:, 0])
    front = area < 0
    keep = area != 0
    if cull == "back":
        keep &= front
    elif cull == "front":
        keep &= ~front
    X, Y, z, ids, front, area = X[keep], Y[keep], z[keep], ids[keep], front[keep], area[keep]
    # Orient every triangle so that area > 0 (edge functions >= 0 inside).
    flip = area < 0
    X[flip] = X[flip][:, [0, 2, 1]]
    Y[flip] = Y[flip][:, [0, 2, 1]]
    z[flip] = z[flip][:, [0, 2, 1]]
    area = np.abs(area)
    # z plane: z(x, y) = z0 + dzdx (x - x0) + dzdy (y - y0), in pixel units.
    fx = X.astype(np.float64) / SUBPIXEL
    fy = Y.astype(np.float64) / SUBPIXEL
    ex1, ey1 = fx[:, 1] - fx[:, 0], fy[:, 1] - fy[:, 0]
    ex2, ey2 = fx[:, 2] - fx[:, 0], fy[:, 2] - fy[:, 0]
    dz1, dz2 = z[:, 1] - z[:, 0], z[:, 2] - z[:, 0]
    det = ex1 * ey2 - ex2 * ey1
    dzdx = (dz1 * ey2 - dz2 * ey1) / det
    dzdy = (ex1 * dz2 - ex2 * dz1) / det
    return dict(X=X, Y=Y, ids=ids, front=front, z0=z[:, 0], x0=fx[:, 0], y0=fy[:, 0], dzdx=dzdx, dzdy=dzdy)


def _rows(t, height):
    """Pixel rows whose centres lie within each triangle's y extent."""
    ymin, ymax = t["Y"].min(1), t["Y"].max(1)
    half = SUBPIXEL // 2
    lo = -((-(ymin - half)) // SUBPIXEL)         # ceil((ymin - half) / S)
    hi = (ymax - half) // SUBPIXEL               # floor
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, height - 1)
    return lo, np.maximum(hi - lo + 1, 0)


def _spans(t, tri_index, rows, width):
    """Exact x interval [x_lo, x_hi] of each (triangle, row) pair."""
    X, Y = t["X"][tri_index], t["Y"][tri_index]
    half = SUBPIXEL // 2
    py = rows * SUBPIXEL + half                  # row centre, subpixel units
    x_lo = np.zeros(len(rows), dtype=np.int64)
    x_hi = np.full(len(rows), width - 1, dtype=np.int64)
    alive = np.ones(len(rows), dtype=bool)
    for e in range(3):                           # three edges, not a per-triangle loop
        ax, ay = X[:, e], Y[:, e]
        bx, by = X[:, (e + 1) % 3], Y[:, (e + 1) % 3]
        # E(p) = (b - a) x (p - a) with y down; > 0 inside after orientation.
        # E = gx * px + gy * py + c with gx = -(by - ay), gy = (bx - ax).
        gx = ay - by
        gy = bx - ax
        inclusive = (gx > 0) | ((gx == 0) & (gy > 0))      # left or top edge
        # E at pixel i: gx * (S i + half - ax) + gy * (py - ay) = S gx i + K
        K = gx * (half - ax) + gy * (py - ay)
        step = SUBPIXEL * gx
        pos = gx > 0
        neg = gx < 0
        zero = ~(pos | neg)
        # Lower bound (gx > 0): S gx i + K >= 0  (or > 0 when exclusive)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(pos, step, 1)
            lo_incl = -((K) // s)                        # ceil(-K / s)
            lo_excl = (-K) // s + 1                      # floor(-K / s) + 1
            lo = np.where(inclusive, lo_incl, lo_excl)
            sn = np.where(neg, -step, 1)
            hi_incl = K // sn                            # floor(K / |s|)
            hi_excl = -((-K) // sn) - 1                  # ceil(K / |s|) - 1
            hi = np.where(inclusive, hi_incl, hi_excl)
        x_lo = np.where(pos, np.maximum(x_lo, lo), x_lo)
        x_hi = np.where(neg, np.minimum(x_hi, hi), x_hi)
        alive &= ~zero | np.where(inclusive, K >= 0, K > 0)
    x_lo = np.maximum(x_lo, 0)
    return x_lo, np.where(alive, x_hi - x_lo + 1, 0)


def _expand(t, tri_index, rows, x_lo, length, width):
    """Fragments of the given spans (one np.repeat over all of them)."""
    keep = length > 0
    tri_index, rows, x_lo, length = tri_index[keep], rows[keep], x_lo[keep], length[keep]
    total = int(length.sum())
    owner = np.repeat(np.arange(len(length)), length)
    start = np.cumsum(length) - length
    x = x_lo[owner] + (np.arange(total) - start[owner])
    y = rows[owner]
    ti = tri_index[owner]
    depth = (t["z0"][ti] + t["dzdx"][ti] * (x + 0.5 - t["x0"][ti])
             + t["dzdy"][ti] * (y + 0.5 - t["y0"][ti]))
    return Fragments(y * width + x, depth, t["ids"][ti], t["front"][ti])


def fragments(clip, width, height, *, ids=None, cull=None, clip_far=True):
    """Yield :class:`Fragments` batches of the triangles ``clip``.

    Parameters
    ----------
    clip : (F, 3, 4) float64
        Clip-space corners (OpenGL convention: visible where -w <= x, y, z <= w).
    width, height : int
        Viewport in pixels.
    ids : (F,) int64, optional
        Index reported per fragment (default: arange(F)).
    cull : None, "back" or "front"
        Skip back faces (clockwise in NDC) or front faces.
    clip_far : bool
        Clip at the far plane (False for geometry extruded to infinity).

    Memory is bounded: at most MAX_ROWS_PER_CHUNK spans and about
    MAX_FRAGMENTS_PER_CHUNK fragments are alive at once (~200 MB).
    """
    clip = np.asarray(clip, dtype=np.float64)
    ids = np.arange(len(clip), dtype=np.int64) if ids is None else np.asarray(ids, dtype=np.int64)
    if len(clip) == 0:
        return
    # Clip in chunks of triangles so that clipping copies stay bounded too.
    for c0 in range(0, len(clip), 1 << 20):
        cc, ci = clip_triangles(clip[c0:c0 + (1 << 20)], ids[c0:c0 + (1 << 20)], clip_far=clip_far)
        if len(cc) == 0:
            continue
        t = _setup(cc, ci, width, height, cull)
        row0, nrows = _rows(t, height)
        # Chunk triangles by their row count.
        csum = np.cumsum(nrows)
        n = len(nrows)
        i = 0
        while i < n:
            base = csum[i - 1] if i else 0
            j = int(np.searchsorted(csum, base + MAX_ROWS_PER_CHUNK, side="right"))
            j = max(j, i + 1)
            tri_index = np.repeat(np.arange(i, j), nrows[i:j])
            if len(tri_index):
                starts = np.cumsum(nrows[i:j]) - nrows[i:j]
                rows = row0[tri_index] + (np.arange(len(tri_index)) - np.repeat(starts, nrows[i:j]))
                x_lo, length = _spans(t, tri_index, rows, width)
                # Chunk spans by fragment count.
                lsum = np.cumsum(length)
                a = 0
                m = len(length)
                while a < m:
                    b0 = lsum[a - 1] if a else 0
                    b = int(np.searchsorted(lsum, b0 + MAX_FRAGMENTS_PER_CHUNK, side="right"))
                    b = max(b, a + 1)
                    yield _expand(t, tri_index[a:b], rows[a:b], x_lo[a:b], length[a:b], width)
                    a = b
            i = j


def zbuffer(clip, width, height, *, ids=None, cull=None, progress=None):
    """Nearest triangle and depth per pixel.

    Returns (tri (H*W,) int64 with -1 where empty, depth (H*W,) float64 z_ndc
    with +inf where empty).  Ties in depth go to the fragment drawn last in
    the batch order (deterministic).
    """
    n = width * height
    depth = np.full(n, np.inf)
    tri = np.full(n, -1, dtype=np.int64)
    for frag in fragments(clip, width, height, ids=ids, cull=cull):
        np.minimum.at(depth, frag.pixel, frag.depth)
        win = frag.depth <= depth[frag.pixel]
        tri[frag.pixel[win]] = frag.tri[win]
    return tri, depth


def clip_coordinates(clip_from_world, positions):
    """(N, 3) world positions to (N, 4) homogeneous clip coordinates."""
    m = np.asarray(clip_from_world, dtype=np.float64)
    return positions @ m[:, :3].T + m[:, 3]
