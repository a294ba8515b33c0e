"""Ray-traced shadows: S(p, l) of slide 62 by one occlusion ray per sample and light.

This is the reference the rasterized techniques are scored against.  For
every covered camera sample p and light l one *shadow ray* asks "is anything
between p and the light?" (slide 61: shadows are a visibility question
between a point and the light):

- point and spot lights: from p towards the light position, limited to the
  distance to the light, so that geometry behind the light does not count;
- directional lights: against the light's direction, long enough to leave the
  scene's bounding box from the sample (the distance to its farthest corner).

S = 0 when the ray is blocked, 1 otherwise.

The origin offset: the hit point's own floating-point error
--------------------------------------------------------------
A ray started exactly on its own triangle may hit that triangle again
("shadow acne"), and an origin pushed too far through a surface lets light
leak under objects that touch it.  Rays are traced only where the light
reaches the visible side of the surface (:func:`core.shadows.reach`; S is 0
elsewhere for every technique), so each origin is moved off the surface
along the geometric normal on that side, which is the side the ray leaves.
As pbrt-v4's ``OffsetRayOrigin`` does, the push is a bound on that very hit
point's floating-point error, and nothing else (no scene size: a speck far
away or a 1 km ground moves no shadow):

    e   = 2^-20 (V + |p|_inf)            per coordinate, V = max |corner|_inf of the sample's triangle
    eps = ray_offset x e x |n|_1         (|n|_1 = sum |n_i|: pbrt's dot(|n|, pError))

where p is the hit point and n its unit geometric normal.  The camera pass
reconstructs p in float64 on the sample's camera ray (error ~1e-12 relative,
negligible), but Embree holds vertices and origins in float32, whose unit
roundoff is u = 2^-24: per coordinate the triangle Embree sees lies within
u V of ours, the float32 origin within u |p| of the offset point, and
Embree's float32 test (vertices translated to the origin, an edge cross
product, two dot products) adds a few more roundings of magnitudes below
V + |p|: about 7 u (V + |p|) in all, the count of pbrt-v4's gamma(7) bound
of a triangle hit point.  A safety factor of 2 gives 16 u = 2^-20.  The
``ray_offset`` option multiplies this bound (1 by default; 0 starts the
rays on the surface and shows the acne, larger values push further).

The far end of a point or spot light's ray is shortened by the light's own
error, 2^-20 (|l|_inf + |l - p|): the light position's float32 rounding plus
that of the ray's direction and length, so that a surface passing through
the light does not shadow itself.

Float32 has a range as well as a precision: Embree's test multiplies three
coordinates (a triple product), which overflows float32 (3.4e38) from
coordinates near 7e12 on, and its cross products of two edges fall below the
smallest normal float32 (1.2e-38) for lengths near 1e-19 (measured: a box
on a plane keeps its shadow at scales up to 3e12 and down to 3e-19, and
loses it at 1e13 and 1e-19).  :func:`float32_range_problem` refuses scenes
whose coordinates reach beyond :data:`EMBREE_MAX_COORDINATE` or whose extent
is below :data:`EMBREE_MIN_EXTENT`, with the figure and the fix; the
pure-NumPy twin computes in float64 and has no such limit.

Backends
--------
``embreex`` (Embree 4) does the work: its scene (:class:`EmbreeScene`) is
built once per render by the renderer's shared state
(:class:`core.shadows.state.ShadowState`), so every variant of a comparison
grid reuses it.  A slow pure-NumPy twin (Moeller-Trumbore over
all triangles, in chunks) gives the same answers; the tests run both, and it
is the automatic fallback when embreex is missing, for scenes of fewer than
:data:`NUMPY_FALLBACK_MAX_TRIANGLES` triangles only.  Otherwise the
technique raises :class:`core.shadows.ShadowUnavailable` with the reason.

Samples come as (3, K) coordinate rows; rays go out as (K, 3) rows, the
layout Embree reads.

Soft shadows: lights with a size
--------------------------------
A light with a size (a :class:`core.AreaLight`, a point or spot light of
``radius`` > 0, a sun of ``angle_deg`` > 0) casts a penumbra: S(p, l) is
the visible fraction of the light seen from p, estimated by N =
``soft_shadow_rays`` shadow rays per sample and light towards points of the
light (:mod:`core.shadows.light_samples`: stratified over the area, the
sphere's visible cap or the sun's cone, the pattern rotated per sample by a
hash of the sample, the light's name and ``soft_shadow_seed``).  Each ray is
weighted by the irradiance it stands for, so S is the fraction of the
light's irradiance that arrives (:func:`soft_visibility`).  The origins are
offset exactly as a hard ray's (the point's own error, above); an area
light's ray ends at its point on the light less that point's error, a
sphere's at the sphere's near surface, a sun's where it leaves the scene's
box.  The rays of one chunk of samples are at most
:data:`SOFT_RAYS_PER_CHUNK` (measured with tracemalloc: at most 265
bytes of NumPy arrays per ray, 66 MB per chunk, whatever the number of
samples).

With ``soft_shadow_adaptive`` (the default) and 8 to 255 rays, every
other ray of the pattern goes first (:func:`first_pass_rays`); where all of
them carry weight and agree, S is 1 or 0 and the rest is not traced;
elsewhere S is the full pattern's.  A sliver of the light that all first
rays miss is lost (measured in docs/shadows.md: the mean |dS| against the
converged reference grows by about a tenth); the converged mode traces
every ray.

The standard error of S per sample is reported by :func:`soft_visibility`
and :func:`core.shadows.soft_shadows`: the binomial sqrt(S (1 - S) / N_eff)
with N_eff = (sum w)^2 / sum w^2 the weights' effective number of rays.  It is an upper
bound: the stratified pattern's actual error is lower (measured in
tests/test_soft_shadows.py).  For scoring, :data:`CONVERGED_SOFT_SHADOW_RAYS`
(256) rays give a reported standard error of at most about 1/32
(0.5 / sqrt(N_eff) at S = 1/2, N_eff a little below 256), and an actual
error several times lower (tests/test_soft_shadows.py: a mean |S - exact|
below 0.01 over a penumbra).

Hard lights (radius 0, angle 0) never enter this path: one ray each, the
same rays and results as before lights had a size.
"""

from __future__ import annotations

import numpy as np

from .. import threads
from ..scene import AreaLight, DirectionalLight
from . import embree_build, light_samples
from .technique import Option, ShadowUnavailable, Technique

BACKENDS = ("auto", "embree", "numpy")
OPTIONS = (
    # Origin offset as a multiple of the hit point's own float32 error bound (module docstring).
    Option("ray_offset", 1.0, "float", 0.0, 1e6,
           note="a multiple of the hit point's floating-point error bound; 1 = the bound, 0 = no offset"),
    # "auto" (Embree, or the NumPy twin for small scenes without embreex), "embree" or "numpy".
    Option("raytrace_backend", "auto", "choice", choices=BACKENDS),
    # Lights with a size: shadow rays per sample and light, and the seed of their pattern.
    Option("soft_shadow_rays", 16, "int", 1, 4096,
           note="shadow rays per sample towards a light with a size (area, radius, sun angle); 256 converges"),
    Option("soft_shadow_seed", 0, "int", 0, 2 ** 31 - 1,
           note="the seed of the soft shadows' per-pixel pattern rotation"),
    # A first pass of half of the rays; the rest only where the light may be partly visible.
    Option("soft_shadow_adaptive", True, "choice", choices=(True, False)),
)
DEFAULT_RAY_OFFSET = OPTIONS[0].default
CONVERGED_SOFT_SHADOW_RAYS = 256   # the soft-shadow reference's rays per sample (scores)
SOFT_RAYS_PER_CHUNK = 1 << 18      # soft-shadow rays alive at once (<= 265 bytes each: 66 MB)
FIRST_PASS_STRIDE = 2              # the adaptive first pass traces every 2nd ray of the pattern ...
FIRST_PASS_MIN_RAYS = 8            # ... when there are at least this many

NUMPY_FALLBACK_MAX_TRIANGLES = 2000
FLOAT32_ERROR = 2.0 ** -20         # 16 x float32's unit roundoff: 7 roundings (pbrt's gamma(7)) x 2, relative
EMBREE_MAX_COORDINATE = 1e12       # triple products of coordinates stay 300x below float32's 3.4e38
EMBREE_MIN_EXTENT = 1e-16          # cross products of edges of 1e-3 x this stay 1e6x above float32's 1.2e-38
RAYS_PER_CHUNK = 1 << 18           # bounds memory (~25 MB of ray arrays); progress (and cancel) per chunk
EMBREE_TRIANGLES_PER_SCENE = 1 << 19   # a bigger geometry is cut into several Embree scenes (see EmbreeScene)
EMBREE_TRIANGLES_PER_GEOMETRY = 1 << 17   # copied into Embree in steps of this many triangles (see EmbreeScene)
RAY_BLOCK = 1 << 15                # rays per block of the ray arithmetic (keeps its rows in cache)
NUMPY_PAIRS_PER_CHUNK = 1 << 21    # ray-triangle pairs alive at once in the NumPy twin (~200 MB)


# --------------------------------------------------------------------------
# embreex, optional
# --------------------------------------------------------------------------

_EMBREE = None          # (rtcore_scene, mesh_construction) once imported
_EMBREEX = None         # (the embreex package, rtcore) once imported, for embree_build
_EMBREE_ERROR = None    # why it could not be imported
FILLS = ("auto", "numpy", "embreex")    # how EmbreeScene fills Embree's buffers (see EmbreeScene)


def _load_embree():
    global _EMBREE, _EMBREEX, _EMBREE_ERROR
    if _EMBREE is None and _EMBREE_ERROR is None:
        try:
            import embreex
            from embreex import mesh_construction, rtcore, rtcore_scene
            _EMBREE = (rtcore_scene, mesh_construction)
            _EMBREEX = (embreex, rtcore)
        except Exception as exc:  # ImportError, or a broken binary (OSError)
            _EMBREE_ERROR = f"embreex cannot be imported ({type(exc).__name__}: {exc})"
    return _EMBREE


def _new_scene(fill):
    """(a :class:`core.shadows.embree_build.DirectScene` or None, the embreex ``EmbreeScene``): a new
    empty scene, filled by NumPy when ``fill`` allows and the direct path works (embree_build)."""
    rtcore_scene, _ = _load_embree()
    if fill == "embreex":
        return None, rtcore_scene.EmbreeScene()
    embreex, rtcore = _EMBREEX
    direct, scene = embree_build.new_scene(rtcore, rtcore_scene, embreex)
    if direct is None and fill == "numpy":
        raise RuntimeError(f"Embree scene: the NumPy fill is unavailable: {embree_build.unavailable_reason()}")
    return direct, scene


def triangle_scene(corners, fill="auto"):
    """(the embreex ``EmbreeScene``, what must stay alive with it) of the triangles ``corners`` (F, 3, 3),
    committed; geomID 0, primIDs in the order given.

    The buffers embreex's ``TriangleMesh(scene, corners)`` fills (three
    vertices per triangle, from :func:`to_float32`), written by NumPy where
    the direct path works (:mod:`core.shadows.embree_build`).
    """
    if fill not in FILLS:
        raise ValueError(f"fill: must be one of {', '.join(FILLS)}; got {fill!r}")
    rtcore_scene, mesh_construction = _load_embree()
    vertices = to_float32(corners).reshape(-1, 3)
    direct, scene = _new_scene(fill)
    if direct is None:
        return scene, mesh_construction.TriangleMesh(scene, vertices.reshape(-1, 3, 3))
    direct.add(vertices, np.arange(len(vertices), dtype=np.int32).reshape(-1, 3))
    direct.commit()
    return scene, None


def has_embree():
    """True when embreex can be imported."""
    return _load_embree() is not None


def embree_unavailable_reason():
    """Why embreex is unavailable (None when it is available)."""
    _load_embree()
    return _EMBREE_ERROR


def to_float32(array):
    """The one float64 -> float32 conversion for Embree: C-contiguous float32.

    A (K, 3) array that is the transpose of (3, K) coordinate rows (Fortran
    order, the rows' ``.T``) is converted a column at a time: the same
    values, several times faster than NumPy's transposing copy.
    """
    a = np.asarray(array)
    if a.ndim == 2 and 1 < a.shape[1] <= 4 and a.flags.f_contiguous and not a.flags.c_contiguous:
        out = np.empty(a.shape, dtype=np.float32)
        for j in range(a.shape[1]):
            out[:, j] = a[:, j]
        return out
    return np.ascontiguousarray(a, dtype=np.float32)


def _corners(geometry):
    """World-space corners (F, 3, 3) float64 of the valid triangles (the occluders)."""
    return np.take(geometry.positions, geometry.triangles[geometry.valid], axis=0)


class EmbreeScene:
    """The Embree scene of a :class:`~core.geometry.SceneGeometry`'s valid triangles.

    Built by :class:`core.shadows.state.ShadowState` once per render.
    Raises :class:`core.shadows.ShadowUnavailable` when embreex is missing.

    The build has two steps that cannot report progress or stop: the copy
    of the triangles into Embree's buffers and the BVH build (one C call,
    ``rtcCommitScene``, without Embree's progress monitor; about 0.2 us per
    triangle, on Embree's own threads).  ``fill`` chooses the copy:
    "numpy" writes the buffers by NumPy through Embree's C API
    (:mod:`core.shadows.embree_build`: about 20 ns per triangle, the GIL
    released in the commit), "embreex" by embreex's ``TriangleMesh``
    (Python-level indexing, about 0.8 us per triangle), "auto" (the default)
    the first where it works, else the second, with the same buffers and so
    the same answers (``filled_by`` records which, per part).  Raises
    RuntimeError for "numpy" where the direct path is off (the reason:
    ``embree_build.unavailable_reason()``).  The valid triangles are copied in
    geometries of :data:`EMBREE_TRIANGLES_PER_GEOMETRY` consecutive ones
    (meshes in scene order: nearby triangles stay together), several to a
    scene of up to :data:`EMBREE_TRIANGLES_PER_SCENE`, which is then
    committed, with ``progress(fraction, message)`` called between every
    two steps (it may raise core.Cancelled).  Geometries of one scene share
    its BVH, so they cost a query nothing (measured: 1M triangles as 1, 8
    or 31 geometries, the same commit and query times); scenes (*parts*) do:
    a ray is blocked when any part blocks it (an occlusion query is any-hit,
    so the answers are the same as one scene's), and each part is asked
    only about the rays the earlier parts left unblocked and whose segment
    meets the part's bounding box (padded well beyond float32 rounding, so
    no ray that could hit is left out).
    """

    def __init__(self, geometry, progress=None, fill="auto"):
        embree = _load_embree()
        if embree is None:
            raise ShadowUnavailable(f"shadows='raytraced': {_EMBREE_ERROR}; install embreex (pip install embreex)")
        if fill not in FILLS:
            raise ValueError(f"fill: must be one of {', '.join(FILLS)}; got {fill!r}")
        _, mesh_construction = embree
        valid = np.flatnonzero(geometry.valid)
        n = len(valid)
        self.empty = n == 0
        # Per part (the scene, its geometries: embreex's mesh objects, which must stay alive as long as
        # the scene, or the geomIDs of the NumPy fill).
        self.parts, self.boxes = [], []
        self.starts = []      # per part: (geometries,) int64, the index into the valid triangles of each one's first
        self.filled_by = []   # per part: "numpy" (embree_build) or "embreex" (its TriangleMesh)
        no_rays = np.zeros((0, 3), dtype=np.float32)
        per_scene = max(EMBREE_TRIANGLES_PER_SCENE, 1)
        per_geometry = max(min(EMBREE_TRIANGLES_PER_GEOMETRY, per_scene), 1)
        for a in range(0, n, per_scene):
            direct, scene = _new_scene(fill)
            meshes, lo, hi = [], [], []
            self.starts.append(np.arange(a, min(a + per_scene, n), per_geometry, dtype=np.int64))
            for g in range(a, min(a + per_scene, n), per_geometry):
                if progress is not None:
                    progress(g / n, "Embree scene")
                vertices, indices = _part_mesh(geometry, valid[g:min(g + per_geometry, a + per_scene)])
                if direct is not None:
                    meshes.append(direct.add(vertices, indices))      # its geomID
                else:
                    meshes.append(mesh_construction.TriangleMesh(scene, vertices, indices))
                lo.append(_column_extreme(vertices, np.min))   # (a slice may hold a few vertices no triangle uses)
                hi.append(_column_extreme(vertices, np.max))
            if progress is not None:
                progress(min(a + per_scene, n) / n, "Embree scene")
            # The BVH is built now, not in the first query.
            if direct is not None:
                direct.commit()
            else:
                scene.run(no_rays, no_rays, query="OCCLUDED")      # embreex commits in its first run
            self.parts.append((scene, meshes))
            self.filled_by.append("embreex" if direct is None else "numpy")
            lo, hi = np.min(lo, axis=0).astype(np.float64), np.max(hi, axis=0).astype(np.float64)
            pad = 1e-4 * float((hi - lo).max()) + 1e-5 * float(max(np.abs(lo).max(), np.abs(hi).max())) + 1e-30
            self.boxes.append((lo - pad, hi + pad))
        # The first (below EMBREE_TRIANGLES_PER_SCENE triangles: the only) part's scene, for bare queries.
        self.scene = self.parts[0][0] if self.parts else None
        if progress is not None:
            progress(1.0, "Embree scene")

    def occluded(self, origins, directions, lengths):
        """Embree occlusion query.

        Parameters
        ----------
        origins, directions : (K, 3) float
            Ray origins and (not necessarily unit) directions.
        lengths : (K,) float
            The ray is blocked by a hit at parameter 0 <= t <= length (in units
            of the direction's length).

        Returns
        -------
        (K,) bool, True where something blocks the ray.
        """
        if len(origins) == 0 or self.empty:
            return np.zeros(len(origins), dtype=bool)
        # embreex writes hit distances into `dists` for DISTANCE queries, not for OCCLUDED
        # ones (checked with embreex 4.4), so the caller's lengths are passed as they are.
        # Embree's tnear is 0: the caller has already offset the origins.
        origins, directions, lengths = to_float32(origins), to_float32(directions), to_float32(lengths)
        if len(self.parts) == 1:
            return np.asarray(self.parts[0][0].run(origins, directions, dists=lengths, query="OCCLUDED")) >= 0
        blocked = np.zeros(len(origins), dtype=bool)
        o = [origins[:, j].astype(np.float64) for j in range(3)]
        d = [directions[:, j].astype(np.float64) for j in range(3)]
        inv = [1.0 / np.where(dj == 0.0, 1e-30, dj) for dj in d]
        length = lengths.astype(np.float64)
        for (scene, _), box in zip(self.parts, self.boxes):
            ask = np.flatnonzero(~blocked & _meets_box(o, inv, length, box))
            if len(ask):
                hit = np.asarray(scene.run(np.take(origins, ask, axis=0), np.take(directions, ask, axis=0),
                                           dists=np.take(lengths, ask), query="OCCLUDED")) >= 0
                blocked[ask[hit]] = True
        return blocked

    def first_hit(self, origins, directions, lengths=None, out=None, barycentrics=False):
        """Embree's INTERSECT query: (K,) int64, the index into the geometry's valid triangles of each
        ray's nearest hit at 0 <= t <= length, -1 where none (the camera pass's rays,
        :func:`core.visibility.camera_pass`, and the mirrors', :func:`core.reflections.first_hit`).

        origins (K, 3), directions (K, 3) or (1, 3) (one for every ray), lengths (K,) or None
        (unbounded: Embree's 1e37, as embreex's own default), float32 as Embree reads them;
        ``out``: a (K,) int64 array to write into (returned), or None.  ``barycentrics``: also
        Embree's (u, v) of each hit, (K,) float32 each (undefined where a ray hits nothing):
        returns (hit, u, v).

        Parts are asked in turn, each only for hits at t <= the nearest so far: embreex writes
        each hit's t into the lengths it is given, in the query with the hit record (``output``),
        which every part but a last one of a single geometry is asked (embreex's bare query
        returns the triangle alone and leaves the lengths as they were).  A later part's hit at
        exactly that t replaces the earlier one, as Embree's own depth test (t <= tfar) does
        within a part.
        """
        k = len(origins)
        hit = np.empty(k, dtype=np.int64) if out is None else out
        hit.fill(-1)
        u = v = None
        if k == 0 or self.empty:
            return (hit, np.zeros(k, dtype=np.float32), np.zeros(k, dtype=np.float32)) if barycentrics else hit
        origins, directions = to_float32(origins), to_float32(directions)
        # A copy: embreex writes each hit's t into it.
        tfar = np.full(k, 1e37, dtype=np.float32) if lengths is None else np.array(lengths, dtype=np.float32)
        last = len(self.parts) - 1
        for part, (scene, _) in enumerate(self.parts):
            starts = self.starts[part]
            if len(starts) == 1 and part == last and not barycentrics:
                prim = scene.run(origins, directions, dists=tfar, query="INTERSECT")
                geom = prim
            else:
                record = scene.run(origins, directions, dists=tfar, query="INTERSECT", output=1)
                prim, geom = record["primID"], record["geomID"]
            # starts[geomID] + primID where a ray hit (geomID -1 elsewhere: clipped to any start, then
            # left out), as int64 in one pass each.
            index = np.take(starts, geom, mode="clip") if len(starts) > 1 else np.full(len(prim), starts[0])
            index += prim
            found = geom >= 0
            np.copyto(hit, index, where=found)
            if barycentrics:
                if u is None:              # the first part: its record as it is (misses are -1 in hit)
                    u, v = record["u"], record["v"]
                else:
                    np.copyto(u, record["u"], where=found)
                    np.copyto(v, record["v"], where=found)
        return (hit, u, v) if barycentrics else hit


def _part_mesh(geometry, tri):
    """(vertices (N, 3) float32, indices (F, 3) int32) of the triangles ``tri`` (F,), for one Embree scene part.

    Indexed vertices, the layout both fills write (:mod:`core.shadows.embree_build`,
    or embreex's ``TriangleMesh``, which copies element by element in
    Python-level indexing, about 0.3 us per element: there the indexed
    layout costs a third of the nine elements per triangle of the (F, 3, 3)
    corner layout).  The vertices are the slice of the geometry's the part's
    triangles index (meshes' vertices are consecutive), or, where that slice
    is more than three times the corners (a few triangles of a huge mesh),
    only the vertices they use.  The float32 values are the ones
    :func:`to_float32` gives the corners, so Embree sees the same triangles
    either way.
    """
    if len(tri) and tri[-1] - tri[0] == len(tri) - 1:     # consecutive triangles (sorted, distinct): a view
        corners = geometry.triangles[tri[0]:tri[-1] + 1]
    else:
        corners = geometry.triangles[tri]
    v0, v1 = (int(corners.min()), int(corners.max()) + 1) if len(corners) else (0, 0)
    if v1 - v0 <= 3 * len(corners):
        return (to_float32(geometry.positions[v0:v1]),
                np.subtract(corners, v0, out=np.empty(corners.shape, np.int32), casting="unsafe"))
    used, local = np.unique(corners, return_inverse=True)
    return to_float32(geometry.positions[used]), local.reshape(-1, 3).astype(np.int32)


def _column_extreme(rows, reduce):
    """(3,) the ``reduce`` (np.min or np.max) of each column of (N, 3) rows, N >= 1: the same values
    as ``reduce(rows, axis=0)``, ten times faster (NumPy's axis-0 reduction of three columns is slow)."""
    return np.array([reduce(rows[:, j]) for j in range(rows.shape[1])], dtype=rows.dtype)


def _meets_box(o, inv, length, box):
    """(K,) bool: the segments o + t d, 0 <= t <= length, meet the box (lo, hi) (slab test).

    o, inv : per axis (K,) float64 rows of the origins and of 1 / d (a zero
    component of d replaced by 1e-30, which keeps the test exact for rays
    parallel to a slab).
    """
    lo, hi = box
    t0, t1 = np.zeros_like(length), length.copy()
    for j in range(3):
        a = (lo[j] - o[j]) * inv[j]
        b = (hi[j] - o[j]) * inv[j]
        np.maximum(t0, np.minimum(a, b), out=t0)
        np.minimum(t1, np.maximum(a, b), out=t1)
    return t0 <= t1


class NumpyOccluders:
    """The slow twin of :class:`EmbreeScene`: Moeller-Trumbore over all triangles.

    Works on the same float32-rounded vertices and rays that Embree sees, in
    float64 arithmetic; both sides of a triangle block.  Cost K * F; memory
    is bounded by :data:`NUMPY_PAIRS_PER_CHUNK` ray-triangle pairs.  Meant for
    tests and small scenes.
    """

    def __init__(self, geometry):
        self.corners = _rounded(_corners(geometry))

    def occluded(self, origins, directions, lengths):
        """As :meth:`EmbreeScene.occluded`."""
        return segments_blocked(self.corners, _rounded(origins), _rounded(directions), _rounded(lengths))


def _rounded(a):
    return to_float32(a).astype(np.float64)


# --------------------------------------------------------------------------
# the NumPy twin's kernel
# --------------------------------------------------------------------------

def segments_blocked(corners, origins, directions, lengths, pairs=NUMPY_PAIRS_PER_CHUNK):
    """(K,) bool: does any triangle cross the ray at a parameter 0 <= t <= length?

    corners : (F, 3, 3) float64; origins, directions : (K, 3); lengths : (K,).
    Moeller-Trumbore (1997), component-wise, every ray against every triangle
    in chunks of about ``pairs`` ray-triangle pairs; both sides of a triangle
    block.  No rounding of its own: callers choose the precision.
    """
    k = len(origins)
    hit = np.zeros(k, dtype=bool)
    if k == 0 or len(corners) == 0:
        return hit
    a = corners[:, 0]
    e1 = corners[:, 1] - a
    e2 = corners[:, 2] - a
    (ax, ay, az), (e1x, e1y, e1z), (e2x, e2y, e2z) = a.T, e1.T, e2.T     # (F,) each
    step = max(1, pairs // len(corners))
    for s in range(0, k, step):   # chunks of rays, each against all triangles at once
        ox, oy, oz = (origins[s:s + step, i:i + 1] for i in range(3))    # (C, 1) each
        dx, dy, dz = (directions[s:s + step, i:i + 1] for i in range(3))
        # p = d x e2, det = e1 . p, component-wise on (C, F)
        px, py, pz = dy * e2z - dz * e2y, dz * e2x - dx * e2z, dx * e2y - dy * e2x
        det = e1x * px + e1y * py + e1z * pz
        ok = det != 0
        inv = 1.0 / np.where(ok, det, 1.0)
        sx, sy, sz = ox - ax, oy - ay, oz - az
        u = (sx * px + sy * py + sz * pz) * inv
        qx, qy, qz = sy * e1z - sz * e1y, sz * e1x - sx * e1z, sx * e1y - sy * e1x
        v = (dx * qx + dy * qy + dz * qz) * inv
        t = (e2x * qx + e2y * qy + e2z * qz) * inv
        inside = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0) & (t <= lengths[s:s + step, None])
        hit[s:s + step] = inside.any(axis=1)
    return hit


def resolve_backend(geometry, backend="auto"):
    """Which backend runs: "embree" or "numpy"; raises ShadowUnavailable if none can."""
    if backend not in BACKENDS:
        raise ValueError(f"raytrace_backend: must be one of {', '.join(BACKENDS)}; got {backend!r}")
    if backend == "numpy":
        return "numpy"
    if has_embree():
        return "embree"
    if backend == "auto" and int(geometry.valid.sum()) < NUMPY_FALLBACK_MAX_TRIANGLES:
        return "numpy"
    raise ShadowUnavailable(
        f"shadows='raytraced': {_EMBREE_ERROR}; the NumPy fallback only runs scenes under "
        f"{NUMPY_FALLBACK_MAX_TRIANGLES} triangles and this one has {int(geometry.valid.sum())}; "
        "install embreex (pip install embreex)")


# --------------------------------------------------------------------------
# shadow rays
# --------------------------------------------------------------------------

def triangle_magnitude(geometry, tri):
    """V (K,) float64: the largest |coordinate| of the corners of each triangle ``tri`` (K,) int64.

    From each vertex's largest |coordinate| (one pass over the vertices), then
    the largest of each sample triangle's three (no sort of the samples).
    """
    vertex = row_max(np.abs(geometry.positions))                                   # (V,)
    return row_max(np.take(vertex, np.take(geometry.triangles, tri, axis=0)))


def row_max(rows):
    """(N,) the largest of each row of (N, 3) non-negative values: ``rows.max(axis=1, initial=0.0)``
    to the bit (a max is exact), by two element-wise maxima, 10x faster than NumPy's reduction over
    an axis of three."""
    return np.maximum(np.maximum(rows[:, 0], rows[:, 1]), rows[:, 2])


def point_error(points, magnitude):
    """e (K,) float64: a bound on each hit point's float32 error per coordinate (module docstring).

    points : (3, K) float64 rows; magnitude : (K,) float64, V of each point's
    own triangle (:func:`triangle_magnitude`).
    """
    p = np.maximum(np.maximum(np.abs(points[0]), np.abs(points[1])), np.abs(points[2]))
    return FLOAT32_ERROR * (magnitude + p)


def ray_offset(points, normals, magnitude, factor=DEFAULT_RAY_OFFSET):
    """The origin offset eps (K,) float64: ``factor`` x the error bound pushed along the normal.

    eps = factor x e x |n|_1, e = :func:`point_error` (pbrt-v4's
    ``OffsetRayOrigin``: d = dot(|n|, pError)).  points, normals : (3, K)
    rows; magnitude : (K,), V of each point's triangle.
    """
    n1 = np.abs(normals[0]) + np.abs(normals[1]) + np.abs(normals[2])
    return factor * point_error(points, magnitude) * n1


def float32_range_problem(geometry):
    """Why Embree's float32 arithmetic cannot hold this scene, or None when it can."""
    if not geometry.valid.any():
        return None
    lo, hi = geometry.bounds
    reach = float(np.abs(geometry.bounds).max())
    extent = float(np.max(hi - lo))
    if reach > EMBREE_MAX_COORDINATE:
        return (f"the scene reaches coordinates of {reach:.3g}, beyond {EMBREE_MAX_COORDINATE:g}, where Embree's "
                "float32 intersection test overflows (products of three coordinates exceed 3.4e38); "
                "scale the scene down or use raytrace_backend='numpy' (float64, small scenes)")
    if extent < EMBREE_MIN_EXTENT:
        return (f"the scene's extent is {extent:.3g}, below {EMBREE_MIN_EXTENT:g}, where Embree's float32 "
                "intersection test underflows (cross products of edges fall below 1.2e-38); "
                "scale the scene up or use raytrace_backend='numpy' (float64, small scenes)")
    return None


def shadow_rays(light, points, normals, eps, geometry, facing=False, dtype=np.float64):
    """Shadow rays from surface points towards ``light``.

    Parameters
    ----------
    light : core.PointLight, core.SpotLight or core.DirectionalLight
    points : (3, K) float64, world-space surface points (coordinate rows)
    normals : (3, K) float64, unit geometric normals
    eps : (K,) float64, the origin offset (:func:`ray_offset`)
    geometry : SceneGeometry (its bounding box, for directional lights)
    facing : bool
        The normals are known to face the light (as where
        :func:`core.shadows.reach` holds); otherwise each is turned towards it.
    dtype : the type of the returned arrays (Embree takes float32: the rays
        are then rounded once, as they are written).  The arithmetic is float64.

    Returns
    -------
    origins (K, 3), directions (K, 3) or (3,) unit, lengths (K,).
    Directional lights share one direction; each ray's length is 1.01 x the
    distance from its origin to the farthest corner of the scene's bounding
    box (it leaves the box; only the ray's end depends on the box, never its
    origin).  Point and spot lights: the distance to the light less the
    light's error, :data:`FLOAT32_ERROR` (|l|_inf + distance).  Lengths are
    <= 0 where the point is within that error of the light: no occluder fits
    between them, so the caller counts such a ray as free.

    The arithmetic runs per coordinate on cache-sized blocks (NumPy streams
    (K,) rows several times faster than it broadcasts over rows of three).
    """
    k = points.shape[1]
    directional = isinstance(light, DirectionalLight)
    origins = np.empty((k, 3), dtype=dtype)
    lengths = np.empty(k, dtype=dtype)
    if directional:
        to_light = -np.asarray(light.direction, dtype=np.float64)
        directions = to_light.astype(dtype)
        lo, hi = np.asarray(geometry.bounds, dtype=np.float64)
    else:
        position = np.asarray(light.position, dtype=np.float64)
        light_mag = float(np.abs(position).max())
        directions = np.empty((k, 3), dtype=dtype)
    for a in range(0, k, RAY_BLOCK):
        b = min(a + RAY_BLOCK, k)
        p = [points[j, a:b] for j in range(3)]
        n = [normals[j, a:b] for j in range(3)]
        e = eps[a:b]
        if not facing:
            # Offset on the side the ray leaves: the normal turned towards the light.
            if directional:
                cos = n[0] * to_light[0] + n[1] * to_light[1] + n[2] * to_light[2]
            else:
                cos = n[0] * (position[0] - p[0]) + n[1] * (position[1] - p[1]) + n[2] * (position[2] - p[2])
            e = np.where(cos < 0, -e, e)
        o = [p[j] + n[j] * e for j in range(3)]
        for j in range(3):
            origins[a:b, j] = o[j]
        if directional:
            far = [np.maximum(np.abs(lo[j] - o[j]), np.abs(hi[j] - o[j])) for j in range(3)]
            lengths[a:b] = 1.01 * np.sqrt(far[0] * far[0] + far[1] * far[1] + far[2] * far[2])
            continue
        v = [position[j] - o[j] for j in range(3)]
        dist = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        safe = np.maximum(dist, 1e-300)
        for j in range(3):
            directions[a:b, j] = v[j] / safe
        lengths[a:b] = dist - FLOAT32_ERROR * (light_mag + dist)
    return origins, directions, lengths


def ray_chunks(k, per_chunk, n_threads):
    """(a, b) ranges of the k rays of one light: at most ``per_chunk`` each, and at least 4 per thread.

    Each ray's answer depends on that ray alone, so any cut gives the same
    S to the bit; several chunks per thread keep the threads busy to the
    end and the progress calls frequent.
    """
    if n_threads <= 1:
        return threads.ranges(k, per_chunk)
    return threads.ranges(k, min(per_chunk, max(RAY_BLOCK, -(-k // (4 * n_threads)))))


def visibility(light, geometry, points, normals, magnitude, occluders, offset=DEFAULT_RAY_OFFSET, facing=False,
               progress=None, n_threads=1):
    """S(p, l) (K,) float32 of one light at the given surface points (1 lit, 0 blocked).

    points, normals : (3, K) float64 rows; magnitude : (K,), V of each
    point's own triangle (:func:`triangle_magnitude`); ``occluders`` : an
    :class:`EmbreeScene` or :class:`NumpyOccluders`; ``offset``: the
    ``ray_offset`` option (a multiple of the error bound); ``facing``: the
    normals face the light (see :func:`shadow_rays`); ``progress(fraction,
    message)``: called per chunk of RAYS_PER_CHUNK rays (may raise core.Cancelled);
    ``n_threads``: the chunks run on that many threads (:func:`ray_chunks`;
    Embree's queries release the GIL).
    """
    k = points.shape[1]
    embree = isinstance(occluders, EmbreeScene)
    out = np.empty(k, dtype=np.float32)              # every chunk writes its own slice

    def chunk(span):
        sl = slice(*span)
        eps = ray_offset(points[:, sl], normals[:, sl], magnitude[sl], offset)
        # Embree's rays are float32: written so at once (the same values to_float32 would give).
        o, d, length = shadow_rays(light, points[:, sl], normals[:, sl], eps, geometry, facing,
                                   np.float32 if embree else np.float64)
        if d.ndim == 1:
            d = np.broadcast_to(d, o.shape)
        free = length <= 0
        length[free] = 0.0
        blocked = occluders.occluded(o, d, length)
        np.logical_or(~blocked, free, out=out[sl], casting="unsafe")    # lit (or free) 1.0, blocked 0.0

    threads.parallel_map(chunk, ray_chunks(k, RAYS_PER_CHUNK, n_threads), n_threads,
                         None if progress is None else lambda f, _: progress(f, "ray-traced shadows"))
    return out


def _soft_rays(light, origins, normals, u, geometry, dtype=np.float64):
    """The soft-shadow rays of one chunk: directions (3, K, N), lengths (K, N), weights (K, N).

    origins, normals : (3, K) float64 (offset origins, unit normals facing
    the light); u : (2, K, N) the rotated pattern.  The weights are the
    irradiance each ray stands for (:mod:`.light_samples`), 0 below the
    tangent plane.  ``dtype`` float32 (Embree's rays): a sphere's and a sun's
    directions and weights are made in float32 (:func:`.light_samples.cone_rays32`),
    the lengths in float64; float64: every array float64 (the NumPy twin).
    """
    k, n = u.shape[1], u.shape[2]
    if isinstance(light, AreaLight):
        q = light_samples.area_points(light, u)                       # (3, K, N)
        v = q - origins[:, :, None]
        dist = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        safe = np.maximum(dist, 1e-300)
        d = v / safe
        cos_l = -(light.direction[0] * d[0] + light.direction[1] * d[1] + light.direction[2] * d[2])
        q_mag = np.maximum(np.maximum(np.abs(q[0]), np.abs(q[1])), np.abs(q[2]))
        lengths = dist - FLOAT32_ERROR * (q_mag + dist)
        cos_p = normals[0][:, None] * d[0] + normals[1][:, None] * d[1] + normals[2][:, None] * d[2]
        weights = np.maximum(cos_p, 0.0) * np.maximum(cos_l, 0.0) / (safe * safe)
        return d, lengths, weights
    fast = dtype == np.float32
    if isinstance(light, DirectionalLight):
        axis = np.repeat(-np.asarray(light.direction, dtype=np.float64)[:, None], k, axis=1)
        cos_max = light_samples.sun_cos_max(light)
        if fast:
            half = 0.5 * np.radians(0.5 * light.angle_deg)     # 1 - cos x = 2 sin^2 (x / 2)
            d, _, _ = light_samples.cone_rays32(axis, np.full(k, 2.0 * np.sin(half) ** 2), u)
        else:
            d = light_samples.cone_directions(axis, np.full(k, cos_max), u)
        lo, hi = np.asarray(geometry.bounds, dtype=np.float64)
        far = [np.maximum(np.abs(lo[j] - origins[j]), np.abs(hi[j] - origins[j])) for j in range(3)]
        lengths = np.repeat((1.01 * np.sqrt(far[0] ** 2 + far[1] ** 2 + far[2] ** 2))[:, None], n, axis=1)
    else:                                                            # a sphere: point or spot of radius r
        c = np.asarray(light.position, dtype=np.float64)[:, None]
        v = c - origins
        dist = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        axis = v / np.maximum(dist, 1e-300)
        sin_max = np.minimum(light.radius / np.maximum(dist, 1e-300), 1.0)
        dd = dist[:, None]
        light_mag = float(np.abs(light.position).max()) + light.radius
        if fast:
            cos_c = np.sqrt(1.0 - sin_max * sin_max)
            d, cos, sin2 = light_samples.cone_rays32(axis, sin_max * sin_max / (1.0 + cos_c), u)
            cos, sin2 = cos.astype(np.float64), sin2.astype(np.float64)
            t = dd * cos - np.sqrt(np.maximum(light.radius ** 2 - dd * dd * sin2, 0.0))
        else:
            d = light_samples.cone_directions(axis, np.sqrt(1.0 - sin_max * sin_max), u)
            cos = axis[0][:, None] * d[0] + axis[1][:, None] * d[1] + axis[2][:, None] * d[2]
            # The near hit of the sphere: t = d cos - sqrt(r^2 - d^2 sin^2); the light's error off its end.
            t = dd * cos - np.sqrt(np.maximum(light.radius ** 2 - dd * dd * (1.0 - cos * cos), 0.0))
        lengths = t - FLOAT32_ERROR * (light_mag + dd)
    if fast:
        n32 = normals.astype(np.float32)
        cos_p = n32[0][:, None] * d[0]
        cos_p += n32[1][:, None] * d[1]
        cos_p += n32[2][:, None] * d[2]
        return d, lengths, np.maximum(cos_p, np.float32(0.0))
    cos_p = normals[0][:, None] * d[0] + normals[1][:, None] * d[1] + normals[2][:, None] * d[2]
    return d, lengths, np.maximum(cos_p, 0.0)


def first_pass_rays(rays, adaptive=True):
    """The columns of the pattern's first pass and of the rest, (first, rest) int64 arrays; (None, None)
    without a first pass: ``adaptive`` False, fewer than :data:`FIRST_PASS_MIN_RAYS` rays, or the
    converged mode (at least :data:`CONVERGED_SOFT_SHADOW_RAYS` rays: a reference traces every ray).

    The first pass is every :data:`FIRST_PASS_STRIDE`-th point of the lattice, (i + 1/2) / N
    in steps of 2 / N along its stratified axis: itself a stratified lattice of N / 2 points.
    """
    if not adaptive or rays < FIRST_PASS_MIN_RAYS or rays >= CONVERGED_SOFT_SHADOW_RAYS:
        return None, None
    cols = np.arange(rays)
    on = cols % FIRST_PASS_STRIDE == 0
    return cols[on], cols[~on]


def soft_visibility(light, geometry, points, normals, magnitude, occluders, sample_ids, rays, seed=0,
                    offset=DEFAULT_RAY_OFFSET, progress=None, n_threads=1, adaptive=True):
    """S(p, l) of a light with a size and its standard error, (K,) float32 each.

    S = sum_i w_i V_i / sum_i w_i over ``rays`` shadow rays per point (module
    docstring, "Soft shadows"); 1 where no ray carries weight (no part of the
    light above the tangent plane: nothing to shadow).  The standard error
    is sqrt(S (1 - S) / N_eff), N_eff = (sum w)^2 / sum w^2.

    Parameters
    ----------
    light : a light with a size (:func:`core.shadows.light_samples.is_soft`)
    points, normals : (3, K) float64 rows; the normals face the light
    magnitude : (K,) float64, V of each point's triangle (:func:`triangle_magnitude`)
    occluders : :class:`EmbreeScene` or :class:`NumpyOccluders`
    sample_ids : (K,) int, the samples' indices among the covered samples
        (their pattern rotation: stable per pixel)
    rays : int >= 1, N; seed : int, the pattern's seed
    offset : the ``ray_offset`` option
    progress : callable(fraction, message) or None, called per chunk
    n_threads : the chunks run on that many threads (each sample's S
        depends on its own rays only: the same S for any count)
    adaptive : the first pass (``soft_shadow_adaptive``, :func:`first_pass_rays`): half
        of the rays first; where they all carry weight and agree, S is 1 or 0 without the rest
    """
    k = points.shape[1]
    visible = np.ones(k, dtype=np.float32)
    error = np.zeros(k, dtype=np.float32)
    pattern = light_samples.lattice(rays)
    first, rest = first_pass_rays(rays, adaptive)
    embree = isinstance(occluders, EmbreeScene)
    dtype = np.float32 if embree else np.float64
    cone32 = embree and not isinstance(light, AreaLight)
    pattern32 = pattern.astype(np.float32)
    step = max(1, SOFT_RAYS_PER_CHUNK // rays)
    message = f"soft shadow rays of {light.name}"

    def trace(cols, origins, nrm, offsets):
        """(w, traced, free) (k', n') of the pattern's rays ``cols`` from the given samples."""
        if cone32:       # a sphere's or a sun's rays in float32 from the start (_soft_rays)
            u = light_samples.unit_square_points(pattern32[:, cols], offsets.astype(np.float32))
        else:
            u = light_samples.unit_square_points(pattern[:, cols], offsets)
        d, lengths, w = _soft_rays(light, origins, nrm, u, geometry, dtype)
        traced = (w > 0) & (lengths > 0)
        free = np.ones(w.shape, dtype=bool)
        flat = np.flatnonzero(traced)
        m = len(flat)
        if m:
            # The rays as (M, 3) rows of Embree's dtype, written in place (no stack, no second copy).
            o, dirs = np.empty((m, 3), dtype=dtype), np.empty((m, 3), dtype=dtype)
            row = flat // w.shape[1]
            for j in range(3):
                o[:, j] = np.take(origins[j], row)
                dirs[:, j] = np.take(d[j].reshape(-1), flat)
            free.reshape(-1)[flat] = ~occluders.occluded(o, dirs, np.take(lengths.reshape(-1), flat).astype(dtype))
        return w, traced, free

    def chunk(span):
        sl = slice(*span)
        p, nrm = points[:, sl], normals[:, sl]
        eps = ray_offset(p, nrm, magnitude[sl], offset)
        origins = p + nrm * eps
        offsets = light_samples.rotations(sample_ids[sl], light, seed)
        if rest is None:
            w, _, free = trace(slice(None), origins, nrm, offsets)
            rows = slice(None)
        else:
            # The first pass: where its rays all carry weight and agree, the light is taken as wholly
            # visible or wholly hidden (S 1 or 0, error 0); elsewhere the rest of the pattern follows
            # and S is the full pattern's, as without the first pass.
            w_a, traced_a, free_a = trace(first, origins, nrm, offsets)
            decided = traced_a.all(axis=1) & (free_a.all(axis=1) | ~free_a.any(axis=1))
            visible[sl] = np.where(decided, free_a[:, 0], visible[sl])
            rows = np.nonzero(~decided)[0]
            if len(rows) == 0:
                return
            w_b, _, free_b = trace(rest, origins[:, rows], nrm[:, rows], offsets[:, rows])
            w = np.empty((len(rows), rays))
            free = np.empty((len(rows), rays), dtype=bool)
            w[:, first], w[:, rest] = w_a[rows], w_b
            free[:, first], free[:, rest] = free_a[rows], free_b
            rows = np.arange(*span)[rows]
        total = w.sum(axis=1)
        lit = (w * free).sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            s_hat = np.where(total > 0, lit / total, 1.0)
            n_eff = np.where(total > 0, total * total / (w * w).sum(axis=1), 1.0)
        s_hat = np.clip(s_hat, 0.0, 1.0)
        where = sl if rest is None else rows
        visible[where] = s_hat
        error[where] = np.sqrt(s_hat * (1.0 - s_hat) / n_eff)

    threads.parallel_map(chunk, ray_chunks(k, step, n_threads), n_threads,
                         None if progress is None else lambda f, _: progress(f, message))
    return visible, error


class RayTraced(Technique):
    """One occlusion ray per sample and light (the reference); N rays towards a light with a size."""

    name = "raytraced"
    label = "Ray traced"
    options = OPTIONS

    def __init__(self, scene, geometry, surface, options, state, progress=None):
        super().__init__(scene, geometry, surface, options, state)
        backend = resolve_backend(geometry, options["raytrace_backend"])
        if backend == "embree":
            problem = float32_range_problem(geometry)
            if problem is not None:
                raise ShadowUnavailable(f"shadows='raytraced': {problem}")
        alpha = state.cutout_occluders(backend, progress)      # None without alpha-tested triangles
        if alpha is not None:          # light through their holes (core.shadows.cutout)
            self.occluders = alpha
        else:
            self.occluders = state.embree(progress) if backend == "embree" else NumpyOccluders(geometry)
        self.magnitude = None

    def visibility(self, light, samples, progress):
        if light_samples.is_soft(light):
            return self.visibility_and_error(light, samples, progress)[0]
        with self.state.timings.stage("raytraced: rays"):
            if self.magnitude is None:     # V of every covered sample's triangle, once for all lights
                self.magnitude = np.take(self.state.builds.triangle_magnitude(progress), self.surface.tri)
                if progress is not None:
                    progress(0.0, "ray-traced shadows")
            magnitude = self.magnitude if isinstance(samples.index, slice) else \
                np.take(self.magnitude, samples.index)         # a gather: faster than fancy indexing
            return visibility(light, self.geometry, samples.position, samples.normal,
                              magnitude, self.occluders, self.opts["ray_offset"], facing=True,
                              progress=progress, n_threads=self.state.threads)

    def visibility_and_error(self, light, samples, progress=None):
        """S and its standard error (k,) float32 each: :func:`soft_visibility`, or one hard ray (error 0)."""
        if not light_samples.is_soft(light):
            return self.visibility(light, samples, progress), np.zeros(len(samples), dtype=np.float32)
        with self.state.timings.stage("raytraced: soft shadow rays"):
            if self.magnitude is None:
                self.magnitude = np.take(self.state.builds.triangle_magnitude(progress), self.surface.tri)
            ids = np.arange(self.surface.count)[samples.index]
            return soft_visibility(light, self.geometry, samples.position, samples.normal,
                                   self.magnitude[samples.index], self.occluders, ids,
                                   self.opts["soft_shadow_rays"], self.opts["soft_shadow_seed"],
                                   self.opts["ray_offset"], progress, self.state.threads,
                                   self.opts["soft_shadow_adaptive"])
