"""Edge adjacency, manifold analysis and silhouette edges (slides 64, 65, 76 to 78).

A shadow volume is built from the silhouette of a mesh as the light sees
it: the edges where a face that faces the light meets one that does not
(slide 65, "test normals of incident triangles").  That needs, for every
edge, the faces on both sides, which is what a geometry shader gets as
"triangles with adjacency" (slide 76); here it is one sort of all 3F
directed edges by their undirected key.

Slide 65 also says the method "requires a closed two-manifold mesh".
:func:`analyze` finds the three ways a mesh can fail that: open (boundary)
edges, edges shared by more than two faces, and edges whose two faces
traverse them in the same direction (inconsistent winding).

Silhouettes as edge multiplicities
----------------------------------
A shadow volume is the region swept away from the light by some *caster*
triangles: the prism of a caster g, oriented so that its normal faces the
light, is bounded by g itself (the near cap), g at infinity (the far cap)
and one extruded quad per edge of g.  Summing the prisms of many casters,
the quads of an edge shared by two casters that traverse it in opposite
directions cancel.  What is left on an edge (u, v) is its *multiplicity*

    m(u, v) = sum over casters g containing the edge of +1 if g (oriented
              towards the light) runs u -> v, -1 if it runs v -> u,

and the edge is extruded m times (a negative m is the reversed edge).  For a
closed 2-manifold whose casters are the faces towards the light (or all the
faces turned away from it), m is +-1 exactly on the silhouette edges of
slide 65 and 0 elsewhere.  For any other triangle soup, taking *every*
face as a caster (each turned to the light: a two-sided surface, a closed
solid of zero thickness) gives edges with multiplicity 0, 1 or 2 (more
where many faces meet) and a volume that is still exact: its winding number
at a point is the number of faces the segment from the light to that point
crosses.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class ShadowVolumeWarning(UserWarning):
    """A mesh that is not a closed 2-manifold was found while building
    shadow volumes; the message names the mesh, the problem and how it was
    handled."""


# --------------------------------------------------------------------------
# welding and adjacency
# --------------------------------------------------------------------------

def weld(positions, triangles, groups=None):
    """Merge vertices at exactly the same position (per group).

    Meshes exported with split vertices along UV or normal seams are still
    closed surfaces; welding exact duplicates lets the edge adjacency see
    that.  Only bit-identical positions merge, so nothing moves.

    Parameters
    ----------
    positions : (N, 3) float64
    triangles : (F, 3) int64, indices into ``positions``
    groups : (N,) int64, optional
        Vertices of different groups (meshes) never merge.

    Returns
    -------
    (F, 3) int64
        The triangles with every index replaced by the smallest index of a
        vertex at the same position (and in the same group).
    """
    n = len(positions)
    if n == 0:
        return np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    keys = [positions[:, 2], positions[:, 1], positions[:, 0]]
    if groups is not None:
        keys.append(np.asarray(groups))
    order = np.lexsort(keys)
    p = positions[order]
    new = np.ones(n, dtype=bool)
    new[1:] = np.any(p[1:] != p[:-1], axis=1)
    if groups is not None:
        g = np.asarray(groups)[order]
        new[1:] |= g[1:] != g[:-1]
    run = np.cumsum(new) - 1
    # The representative of each run: its smallest original index.
    rep = np.full(int(run[-1]) + 1, n, dtype=np.int64)
    np.minimum.at(rep, run, order)
    remap = np.empty(n, dtype=np.int64)
    remap[order] = rep[run]
    return remap[np.asarray(triangles, dtype=np.int64)]


class EdgeAdjacency(NamedTuple):
    """The undirected edges of a triangle mesh and the faces using them.

    Attributes
    ----------
    edges : (E, 2) int64
        Vertex indices (lo, hi) with lo < hi, sorted.
    face_edge : (F, 3) int64
        Edge index of each face's directed edges 0->1, 1->2, 2->0; -1 for
        faces that repeat a vertex index (they have no area and no edges).
    face_sign : (F, 3) int64
        +1 where the face runs its edge lo -> hi, -1 where hi -> lo, 0 for
        the skipped faces.
    face_count : (E,) int64
        Number of faces using each edge.
    winding_sum : (E,) int64
        Sum of ``face_sign`` over the faces of each edge: 0 for an edge of
        two faces with consistent winding.
    """

    edges: np.ndarray
    face_edge: np.ndarray
    face_sign: np.ndarray
    face_count: np.ndarray
    winding_sum: np.ndarray


def edge_adjacency(triangles, progress=None):
    """Edge adjacency of ``triangles`` (F, 3) int64 by one sort of 3F directed edges.

    Returns :class:`EdgeAdjacency`.  Cost O(F log F), memory O(F).
    ``progress()``: called (without arguments) between the parts (the keys,
    the sort, the adjacency), which may raise core.Cancelled.
    """
    def step():
        if progress is not None:
            progress()

    tri = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    f = len(tri)
    a = tri
    b = tri[:, [1, 2, 0]]
    ok = (tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 2] != tri[:, 0])
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    sign = np.where(a < b, 1, -1) * ok[:, None]
    face_edge = np.full((f, 3), -1, dtype=np.int64)
    if not ok.any():
        z = np.zeros(0, dtype=np.int64)
        return EdgeAdjacency(np.zeros((0, 2), dtype=np.int64), face_edge, np.zeros((f, 3), np.int64), z, z)
    base = int(hi[ok].max()) + 1
    # One int64 key per undirected edge (exact while base**2 < 2**63).
    key = (lo[ok] * base + hi[ok]).reshape(-1)
    step()
    # np.unique(key, return_inverse=True, return_counts=True), with a progress call after its sort.
    order = np.argsort(key)
    step()
    ordered = key[order]
    first = np.ones(len(ordered), dtype=bool)
    first[1:] = ordered[1:] != ordered[:-1]
    uniq = ordered[first]
    run = np.cumsum(first) - 1
    inverse = np.empty(len(key), dtype=np.int64)
    inverse[order] = run
    count = np.diff(np.append(np.flatnonzero(first), len(ordered)))
    face_edge[ok] = inverse.reshape(-1, 3)
    winding = np.bincount(inverse, weights=sign[ok].reshape(-1), minlength=len(uniq)).astype(np.int64)
    edges = np.stack([uniq // base, uniq % base], axis=1)
    return EdgeAdjacency(edges, face_edge, sign.astype(np.int64), count.astype(np.int64), winding)


# --------------------------------------------------------------------------
# manifold analysis
# --------------------------------------------------------------------------

class ManifoldReport(NamedTuple):
    """What keeps a mesh from being a closed, consistently wound 2-manifold.

    Attributes
    ----------
    closed : bool
        True when every edge has exactly two faces that traverse it in
        opposite directions (slide 65's requirement).
    open_edges : (k, 2) int64
        Boundary edges (one face).
    nonmanifold_edges : (k, 2) int64
        Edges of more than two faces.
    inconsistent_edges : (k, 2) int64
        Edges of two faces that run them in the same direction.
    """

    closed: bool
    open_edges: np.ndarray
    nonmanifold_edges: np.ndarray
    inconsistent_edges: np.ndarray

    def describe(self):
        """A short English summary, e.g. '4 open edges, 1 edge with more than two faces'."""
        parts = []
        for arr, what in ((self.open_edges, "open (boundary) edge"),
                          (self.nonmanifold_edges, "edge with more than two faces"),
                          (self.inconsistent_edges, "edge with inconsistent winding")):
            n = len(arr)
            if n:
                word = what.replace("edge", "edges", 1) if n != 1 else what
                parts.append(f"{n} {word}")
        return ", ".join(parts) if parts else "closed 2-manifold"


def _report(adj, select=None):
    count, wsum, edges = adj.face_count, adj.winding_sum, adj.edges
    if select is not None:
        count, wsum, edges = count[select], wsum[select], edges[select]
    open_ = count == 1
    many = count > 2
    bad = (count == 2) & (wsum != 0)
    return ManifoldReport(not (open_.any() or many.any() or bad.any()), edges[open_], edges[many], edges[bad])


def analyze(triangles, adjacency=None):
    """Manifold analysis of one mesh's ``triangles`` (F, 3) int64.

    Faces that repeat a vertex index are ignored (they have no edges).  An
    empty mesh counts as closed.  Returns :class:`ManifoldReport`.
    """
    adj = edge_adjacency(triangles) if adjacency is None else adjacency
    return _report(adj)


def analyze_groups(adjacency, edge_group, n_groups):
    """:class:`ManifoldReport` per group (mesh) of a combined adjacency.

    edge_group : (E,) int64, the group of each edge.
    """
    return [_report(adjacency, edge_group == g) for g in range(n_groups)]


# --------------------------------------------------------------------------
# silhouettes
# --------------------------------------------------------------------------

def light_side(positions, triangles, light):
    """Cosine between each face's normal and the direction to the light, (F,) float64.

    Positive where the face's front (the side its counter-clockwise winding
    faces) sees the light: n . (l - a) / (|n| |l - a|) for point and spot
    lights at l, n . (-d) / |n| for directional lights travelling along d,
    with n = (b - a) x (c - a).  Zero for zero-area faces and for a light
    at a vertex.
    """
    a, b, c = (positions[triangles[:, i]] for i in range(3))
    n = np.cross(b - a, c - a)
    length = np.linalg.norm(n, axis=1)
    if light.kind == "directional":
        to_light = np.broadcast_to(-np.asarray(light.direction, dtype=np.float64), n.shape)
    else:
        to_light = np.asarray(light.position, dtype=np.float64) - a
        length = length * np.linalg.norm(to_light, axis=1)
    dot = np.einsum("ij,ij->i", n, to_light)
    return np.where(length > 0, dot / np.where(length > 0, length, 1.0), 0.0)


FLAT_COSINE = 1e-10   # |cos| below this: the face's plane holds the light (rounding noise is ~1e-16)


CASTERS = ("front", "back", "two_sided")


def caster_orientation(side, casters):
    """Which faces cast, and turned which way, (F,) int64 in {-1, 0, +1}.

    +1: the face casts as it is wound (it faces the light); -1: it casts
    reversed (turned to face the light); 0: it does not cast.

    casters : "front", "back" or "two_sided", or an (F,) int array of
        indices into that tuple (one choice per face).
        "front": the faces towards the light cast (slide 65's silhouette;
        the volume holds the object and its shadow).  "back": the faces
        turned away from the light cast, reversed (for a closed mesh with
        the light inside it).  "two_sided": every face casts, turned to the
        light (meshes that are not closed 2-manifolds).
    side : (F,) float64, :func:`light_side`.  Faces whose plane contains
    the light (``|side|`` <= :data:`FLAT_COSINE`) never cast: their prism
    is flat.
    """
    flat = np.abs(side) <= FLAT_COSINE
    choices = np.stack([np.where(side > 0, 1, 0), np.where(side < 0, -1, 0), np.where(side > 0, 1, -1)])
    if isinstance(casters, str):
        if casters not in CASTERS:
            raise ValueError(f"casters: must be one of {', '.join(CASTERS)}; got {casters!r}")
        o = choices[CASTERS.index(casters)]
    else:
        o = np.take_along_axis(choices, np.asarray(casters, dtype=np.int64)[None, :], axis=0)[0]
    return np.where(flat, 0, o).astype(np.int64)


def edge_multiplicity(adjacency, orientation):
    """Multiplicity m (E,) int64 of each edge (lo, hi) for the given casters."""
    fe, fs = adjacency.face_edge, adjacency.face_sign
    ok = fe >= 0
    w = (fs * orientation[:, None])[ok]
    return np.rint(np.bincount(fe[ok], weights=w, minlength=len(adjacency.edges))).astype(np.int64)


def silhouette_edges(positions, triangles, adjacency, light, casters="front"):
    """Silhouette edges of a mesh seen from ``light``, oriented for extrusion.

    Parameters
    ----------
    positions : (N, 3) float64
    triangles : (F, 3) int64 (welded: see :func:`weld`)
    adjacency : :class:`EdgeAdjacency` of ``triangles``
    light : core.PointLight, core.SpotLight or core.DirectionalLight
    casters : "front", "back" or "two_sided" (see :func:`caster_orientation`)
        "front" or "back" for closed 2-manifolds (slide 65: the edges
        between a face towards the light and one away from it, the same
        edges either way); "two_sided" treats the mesh as a two-sided
        surface (see the module docstring), for meshes that are not closed.

    Returns
    -------
    edges : (S, 2) int64
        Vertex pairs (u, v), oriented as the face towards the light runs
        them (for "back", as the reversed face away from it does, which is
        the same), so that the quad (v, u, u_inf), (v, u_inf, v_inf) of
        the extrusion faces out of the shadow volume.
    multiplicity : (S,) int64
        How many times each edge is extruded (>= 1; 1 on closed meshes).
    """
    side = light_side(positions, triangles, light)
    m = edge_multiplicity(adjacency, caster_orientation(side, casters))
    keep = m != 0
    e = adjacency.edges[keep]
    mk = m[keep]
    e = np.where((mk > 0)[:, None], e, e[:, ::-1])
    return e, np.abs(mk)
