"""The shadow terminator of smooth-shaded meshes: Hanika's offset of the shadow point.

A coarse mesh with interpolated (vertex) normals is *shaded* as the round
surface its normals describe, but its shadows are taken on the flat facets.
Near the terminator the smooth shading still says n_s . l > 0 where the
facet already faces away from the light (n_geo . l <= 0): the reach test
(:mod:`.reach`) and any shadow ray started on the facet (which runs into the
mesh) make those samples dark, and the lit cap of a sphere ends in a blocky
step along the facets where the shading should fade to zero.

The fix (Hanika, "Hacking the Shadow Terminator", Ray Tracing Gems II,
2021): take the shadow above the facet, at the height of a smooth surface
the corner normals describe.  With the triangle's corners V_i, their unit
vertex normals n_i and the sample's barycentrics b_i, project the facet
point p onto each corner's tangent plane, but only where p lies below it
(the surface bulges out there; concave corners, where p is above, move
nothing), and blend the projections with the barycentrics:

    p' = sum_i b_i (p - min(0, (p - V_i) . n_i) n_i)
       = p + sum_i b_i max(0, (V_i - p) . n_i) n_i

p' = p at the corners and it is continuous across edges (an edge's points
depend on that edge's two corners only); on a convex surface it lies above
the facet.  Its height h = (p' - p) . n_geo is what frees the terminator:
the facet itself no longer stands between the point and a light just above
the smooth horizon.  On a sphere h is about twice the sphere's own height
above the facet (the tangent planes lie outside the sphere; measured 1.8 to
2.2 on a 12 x 8 UV sphere, tests/test_terminator.py): a safe margin that
the construction keeps on purpose (half of it leaves steps near the
terminator of a point light).

Where the point goes (a documented choice): to the point of the sample's
*camera ray* at height h above the facet, q = p + h / cos(view) v (v towards
the camera, the cosine clamped at MIN_VIEW_COSINE).  Hanika and Cycles move
along the normals instead; the two differ only sideways, by a fraction of h.
On the camera ray every technique can take S at the same point: the shadow
ray starts there, the shadow maps and PSM look it up there, and the stencil
test of the shadow volumes counts there (it can only move along the camera
ray); so the techniques agree with the reference as they did before.

How much (Cycles' default behaviour): the offset is faded in as Cycles'
"Shadow Terminator > Geometry Offset" does with its per-object cutoff c
(0.1 by default in Blender 4 and 5); with l the unit direction to the light
(its centre, for lights with a size) the amount is

    a = clamp(2 - (n_geo . l + n_s . l) / c, 0, 1)   where n_s . l < c
    a = clamp(1 - n_geo . l / c, 0, 1)              elsewhere

(and 0 where n_s . l <= 0: nothing is lit there), so that every sample with
n_geo . l >= c stays where it is (the lit cap, and every cast shadow on it)
and every sample whose facet faces away from the light takes the full
offset.  ``terminator_offset`` = c; 0 turns the fix off (the facet-exact
shadows of before).  Cycles lifts by a parabola through the corner normals
bounded by a linear envelope; the projections above are Hanika's original
construction of the height.

The reach test follows the shading: a sample on a curved triangle whose
facet faces away from the light is reached where its interpolated normal
faces the light and h > 0 (:func:`core.shadows.reach`).

Which triangles (:func:`curved_triangles`): those whose corner normals are
not their face normal (flat-shaded triangles keep their shadows to the bit)
and stand at most MAX_CORNER_DEVIATION_DEG from it.  Farther, the normals
average across a crease (the 8 shared corners of a box: 70 degrees) rather
than sample one round surface, and the "smooth surface" they describe would
be an inflated blob a third of the box's side away: such triangles keep
their facet shadows (Cycles has no such limit).

The residual: at the corners h = 0, so samples right at a vertex on the
terminator line stay on the facet; on the test spheres (8 x 6 to 24 x 12
facets, tests/test_terminator.py) no step of the diffuse image along a
scanline is larger than the smooth shading's own change there.
"""

from __future__ import annotations

import numpy as np

from .. import threads

DEFAULT_TERMINATOR_OFFSET = 0.1    # Cycles' default geometry offset (Blender 4 and 5)

# A triangle is curved when a corner normal differs from its face normal by more than this
# (component-wise; float32 corner normals of a flat face agree to ~1e-7).
CURVED_TOLERANCE = 1e-4

# Corner normals farther than this from their face normal average across a crease (a box
# with shared vertices: 70 degrees) rather than sample one round surface (a UV sphere of
# 8 x 6 facets: 28 degrees, 12 x 8: 19 degrees); such triangles keep their facet shadows.
MAX_CORNER_DEVIATION_DEG = 45.0

SAMPLES_PER_CHUNK = 1 << 16        # the per-sample gathers in blocks of ~15 MB
MIN_THREAD_BLOCK = 1 << 12         # ... and on several threads, blocks of at least this many (a share each)

# The shadow point moves along the camera ray by height / cos(view angle), the view angle's
# cosine clamped here: at grazing views the ray runs nearly along the facet, and the
# smooth surface above a point farther than a few heights away is no longer the one above p.
MIN_VIEW_COSINE = 0.25


class SmoothSurface:
    """The smooth surface at the covered samples that lie on curved triangles, made where it is read.

    index : (m,) int64, the samples' indices among the covered samples (ascending)

    :meth:`at` gives the height and the interpolated normal of some of them;
    the passes ask only where a light can need them (:func:`core.shadows.reach`:
    the samples near the terminator), so that a frame does not pay for the
    lit caps.  ``height`` and ``normal`` are those of all ``index`` (made on
    first use and kept):

    height : (m,) float64, (p' - p) . n_geo: how far the smooth surface lies above the facet
        (> 0 where it bulges out; <= 0 on concave parts and where the normals point inwards)
    normal : (3, m) float64, the unit interpolated normal n_s (turned to the seen side)

    Held: 12 bytes per sample on a curved triangle (its index and the row
    of its triangle) and 192 bytes per visible curved triangle (its corners,
    corner normals, face normal and the corner normals' cosines to it).
    """

    def __init__(self, surface, index, row, table):
        self.surface, self.index, self._row, self._table = surface, index, row, table
        self._all = None
        self._deviation = None

    def __len__(self):
        return len(self.index)

    def at(self, pos, n_threads=1):
        """(height (n,) float64, normal (3, n) float64) at ``pos`` (n,) int, positions in ``index``.

        Hanika's height and the interpolated normal of the module docstring, in
        blocks of SAMPLES_PER_CHUNK samples, spread over ``n_threads`` threads
        (every value is its own sample's: the same for any blocks and threads).  Computed with the unsigned corner
        normals u_i and the face normal f of the triangle's table column and
        turned to the seen side (the sign s = -1 on back faces) at the end:
        (V_i - p) . (s u_i) = s ((V_i - p) . u_i), (s u_i) . (s f) = u_i . f,
        sum_i b_i s u_i = s sum_i b_i u_i, all exact in floating point (a
        negation is), so the values are those of the signed formula to the bit.
        """
        pos = np.asarray(pos, dtype=np.int64)
        n = len(pos)
        surf = self.surface
        height = np.empty(n)
        normal = np.empty((3, n))
        size = SAMPLES_PER_CHUNK if n_threads <= 1 else max(min(SAMPLES_PER_CHUNK, -(-n // n_threads)),
                                                            min(SAMPLES_PER_CHUNK, MIN_THREAD_BLOCK))

        def block(a):
            sl = slice(a, min(a + size, n))
            s_ = np.take(self.index, pos[sl])
            t = np.take(self._table, np.take(self._row, pos[sl]), axis=1)       # (24, k)
            b = np.take(surf.bary, s_, axis=1)                                   # (3, k)
            p = np.take(surf.position, s_, axis=1)
            sign = np.where(np.take(surf.back, s_), -1.0, 1.0)
            h = np.zeros(len(s_))
            n_s = np.zeros((3, len(s_)))
            for i in range(3):                                         # the three corners
                v, u = t[3 * i:3 * i + 3], t[9 + 3 * i:12 + 3 * i]
                # How far p lies below corner i's tangent plane (0 above it), along n_i.
                below = (v[0] - p[0]) * u[0]
                below += (v[1] - p[1]) * u[1]
                below += (v[2] - p[2]) * u[2]
                below *= sign
                np.maximum(below, 0.0, out=below)
                h += b[i] * below * t[21 + i]
                n_s += b[i] * u
            length = np.sqrt(n_s[0] * n_s[0] + n_s[1] * n_s[1] + n_s[2] * n_s[2])
            # Interpolated normals that cancel (opposite corner normals) fall back to the facet's.
            n_s /= np.maximum(length, 1e-300)
            normal[:, sl] = np.where(length > 1e-12, n_s, t[18:21]) * sign
            height[sl] = h

        threads.parallel_map(block, range(0, n, size), n_threads)
        return height, normal

    @property
    def deviation(self):
        """A bound (float) of |n_s - n_geo| at every sample: 2 max_i |u_i - f| over the table's corner
        normals u_i and face normals f, with a margin for rounding (made once, kept).

        n_s is m / |m| for m = sum_i b_i u_i (b_i >= 0 summing to 1), so |m - f| <= max_i |u_i - f| = e,
        |m| lies within e of |f| = 1, and |n_s - f| <= | |m| - 1 | + |m - f| <= 2 e (a facet's own
        normal, where the corner normals cancel, is 0 from it); the seen side's sign turns both alike.
        """
        if self._deviation is None:
            t = self._table
            e = 0.0
            for i in range(3):
                d = t[9 + 3 * i:12 + 3 * i] - t[18:21]
                e = max(e, float(np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).max(initial=0.0)))
            self._deviation = 2.0 * e * (1.0 + 1e-6) + 1e-6
        return self._deviation

    def _every(self):
        if self._all is None:
            self._all = self.at(np.arange(len(self.index)))
        return self._all

    @property
    def height(self):
        return self._every()[0]

    @property
    def normal(self):
        return self._every()[1]


def curved_triangles(geometry, triangles=None):
    """(F,) bool, or (len(triangles),) bool for the given triangle ids: the smooth-shaded triangles the offset treats.

    A corner normal differs from the face normal (by more than
    CURVED_TOLERANCE in a component), and none stands more than
    MAX_CORNER_DEVIATION_DEG from it (see the module docstring).
    """
    if triangles is None:
        corner, face, valid = geometry.corner_normal, geometry.face_normal, geometry.valid
    else:
        corner, face, valid = geometry.corner_normal[triangles], geometry.face_normal[triangles], \
            geometry.valid[triangles]
    n_face = face[:, None, :].astype(np.float32)
    diff = np.abs(corner - n_face).max(axis=(1, 2), initial=0.0)
    cos = (corner * n_face).sum(axis=2).min(axis=1, initial=1.0)
    return valid & (diff > CURVED_TOLERANCE) & (cos >= np.cos(np.radians(MAX_CORNER_DEVIATION_DEG)))


def smooth_surface(geometry, surface):
    """:class:`SmoothSurface` of the covered samples on curved triangles, or None if there are none.

    Light-independent: made once per camera pass (the shadow state keeps it).
    Only the triangles the camera sees are tested (the work is bounded by the
    samples, not by the scene's triangles: a pass over 10M triangles took 3 s
    without progress), each once per geometry (``SceneGeometry.triangle_flags``:
    a new camera tests only the triangles it newly sees), and each visible curved triangle's corners and normals
    are gathered once into a table its samples share; heights and normals are
    made where they are read (:meth:`SmoothSurface.at`).
    """
    faces, _ = surface.visible_faces(inverse=False)
    curved = np.flatnonzero(geometry.triangle_flags("curved", faces, lambda t: curved_triangles(geometry, t)))
    if len(curved) == 0:
        return None
    column = np.full(len(geometry.triangles), -1, dtype=np.int32)    # triangle -> its table column
    column[faces[curved]] = np.arange(len(curved), dtype=np.int32)
    row = np.take(column, surface.tri)
    del column
    index = np.flatnonzero(row >= 0)
    if len(index) == 0:
        return None
    row = np.take(row, index)
    tri = faces[curved]
    corners = geometry.triangles[tri]
    table = np.empty((24, len(tri)))
    normals = geometry.corner_normal[tri]                                # (T, 3, 3) float32
    for i in range(3):
        table[3 * i:3 * i + 3] = np.take(geometry.positions, corners[:, i], axis=0).T
        table[9 + 3 * i:12 + 3 * i] = normals[:, i].T
    face = geometry.face_normal[tri]
    table[18:21] = face.T
    u = table[9:18]
    for i in range(3):            # u_i . f: the cosine n_i . n_geo of the signed formula (the signs cancel)
        table[21 + i] = u[3 * i] * table[18] + u[3 * i + 1] * table[19] + u[3 * i + 2] * table[20]
    return SmoothSurface(surface, index, row, table)


def offset_amount(n_dot_l, ng_dot_l, cutoff, lit=None):
    """Cycles' fade of the offset, (k,) float64 in [0, 1] (module docstring); 0 everywhere for cutoff 0.

    0 also where the smooth shading faces away from the light (n_s . l <= 0,
    or ``lit`` (k,) bool is False: for an area light, whether any of it is
    above the smooth tangent plane): nothing is lit there to need it (Cycles
    moves such points for transmission, which the lecture's models have not).
    """
    if cutoff <= 0:
        return np.zeros_like(ng_dot_l)
    grazing = np.clip(2.0 - (ng_dot_l + n_dot_l) / cutoff, 0.0, 1.0)
    amount = np.where(n_dot_l < cutoff, grazing, np.clip(1.0 - ng_dot_l / cutoff, 0.0, 1.0))
    return np.where(n_dot_l > 0 if lit is None else lit, amount, 0.0)


def along_view(height, amount, normal_geo, view_dir):
    """How far (k,) the shadow point moves along the camera ray, towards the camera: amount x height / cos.

    height, amount : (k,); normal_geo, view_dir : (3, k) unit rows (the
    normal turned towards the viewer).  The point on the camera ray at the
    smooth surface's height above the facet (see the module docstring);
    the cosine is clamped at MIN_VIEW_COSINE.
    """
    cos = normal_geo[0] * view_dir[0] + normal_geo[1] * view_dir[1] + normal_geo[2] * view_dir[2]
    return amount * np.maximum(height, 0.0) / np.maximum(cos, MIN_VIEW_COSINE)
