"""Stencil shadow volumes (slides 64 to 78): ``shadows="shadow_volume"``.

For each light, every mesh's silhouette edges (:mod:`.silhouette`) are
extruded away from the light to infinity, and the shadow volume's faces are
rasterized against the camera's depth buffer, counting per pixel as the
stencil buffer does (slide 72): a sample is lit by the light when its count
is 0 (slides 68 to 71: S(p, l) = 1 where the count is 0, else 0).

The volume of a mesh
--------------------
The volume is the sum of the *prisms* of the mesh's caster triangles: the
region a caster sweeps on its way from the light to infinity (see the
:mod:`.silhouette` docstring).  Its boundary, with normals pointing out of
the volume, is made of

* the silhouette quads: edge (u, v) -> triangles (v, u, u_inf) and
  (v, u_inf, v_inf), drawn with the edge's multiplicity;
* the near caps: the casters themselves, turned to face the light;
* the far caps: the casters at infinity, turned away from the light.

Points go to infinity with homogeneous w = 0 (slide 78 extrudes "to
infinity"): a point light at l sends p to (p - l, 0), a directional light
travelling along d sends every p to (d, 0).  The rasterizer clips such
points at the near plane and the guard band like any other and never clips
at the far plane (``clip_far=False``), so nothing of a volume is lost
however far it reaches.  With a directional light the far cap shrinks to
the single point (d, 0) and is not drawn.

Which faces cast (a documented choice).  A closed 2-manifold casts with its
faces towards the light, as in the lecture (slide 65): their prisms hold the
object and its shadow, the near caps are the lit faces themselves and the
far caps are those faces at infinity (the same region of the sphere at
infinity as the back faces' projection).  When the light is *inside* a
closed mesh (odd number of crossings of a ray from the light), or on its
surface, that volume would be empty (or hold nothing but the faces the
light sits on), so the mesh casts with its faces turned away from the light
(reversed), whose prisms are everything outside it.  A mesh that is not a
closed 2-manifold (open edges, edges of more than two faces, inconsistent
winding: :func:`.silhouette.analyze`) casts as a two-sided surface: every
face is a caster, turned to the light, and edges are extruded with their
multiplicity.  That volume is exact for any triangle soup (its count at a
point is the number of faces between the point and the light), so such
meshes are handled correctly; a :class:`ShadowVolumeWarning` names each one
and its problem.  Faces whose plane contains the light cast nothing (their
prism is flat).

Counting (slides 72 and 74)
---------------------------
The depth of each volume fragment is the rasterizer's z_ndc with the
camera's own ``clip_from_world``, the very quantity in the camera pass's
z-buffer, so the comparison is exact; a point at infinity in front of the
camera gets z_ndc = -P[2, 2] (perspective), above every finite depth.

* z-pass: front faces +1, back faces -1, where the volume fragment is in
  front of the visible surface.  It counts from where the camera ray starts
  (the near plane), so it is right only when that start lies outside every
  volume (slide 73).  Far caps at infinity are never in front of anything
  and near caps lie on opaque surfaces, so z-pass draws the silhouette
  quads only, plus (without drawing it) the near cap of the visible
  triangle itself where the evaluation point below lies behind it.  And it
  draws them only inside the box around the scene and the near-plane
  rectangle (:func:`z_pass_region`): every segment it counts along lies in
  there, so what a quad reaches beyond cannot be in front of anything (slide
  78: quads need only "extend the shadow volume out of the scene").  That
  cut is what makes z-pass cheap: a quad no longer runs across the screen
  to the light's vanishing point under the ground.
* z-fail ("Carmack's reverse", slides 74 and 75): back faces +1, front faces
  -1, where the fragment is behind the visible surface.  It counts towards
  infinity, so it needs the caps but does not care where the camera is.

Where the count is taken (a documented choice).  Both orders evaluate the
volume's winding number at the same point: the visible surface point moved
off the surface along the camera ray, towards the camera where the light is
on the camera's side of the surface and away from it where the light is
behind the surface, i.e. always to the side the light is on.  The distance
off the surface is ``depth_epsilon`` times the point's own distance from the
camera (relative, as the depth buffer's precision is) plus 2/256 of a
pixel's width there (the rasterizer's vertex snapping; see
:func:`evaluation_offset`), so by that over the cosine of the view angle
along the ray.  Nothing of it depends on the scene's size, so no far-away
object moves it.  That is the ray-traced reference's convention (its shadow
rays leave from the side of the surface that faces the light), it keeps a
lit surface out of its own prism (whose near cap lies on it), and a surface
lit from behind is then tested from inside its closed mesh, where it is in
shadow.  No shadow boundary moves by more than that distance (nor, through
vertex snapping, by more than 1/512 pixel).  :func:`core.shadows.compute`
then also zeroes S where the light is behind the visible side (``reach``),
as for every technique.

``volume_mode="auto"`` (the default) decides per light *and per mesh*
whether the near-plane rectangle, where the camera rays start, is inside or
touches that mesh's volume: if the winding number at its centre is not 0
(counted by intersecting the segment from the light with the casters) or any
volume face or the mesh itself crosses the rectangle, that mesh's volume is
counted with z-fail, otherwise with z-pass.  The counts of the meshes add up
(the stencil is linear), so mixing the two orders is exact and only the
meshes whose volume holds the camera pay for caps.

Orthographic cameras: every camera ray ends at the same point at infinity
(the view direction), which has clip w = 0 and cannot be drawn.  For point
and spot lights z-fail then adds, instead of rasterizing the far caps, the
number of casters hit by the ray from the light along the view direction
(the count at the end of every camera ray).  For directional lights the
volume is extruded a finite distance instead, past the scene's bounding box
and the near plane (exact for parallel extrusion).  A point light whose
extrusion of some vertex is exactly parallel to an orthographic view axis
loses that vertex's quads (the point projects to nowhere); this needs an
exact alignment and is not handled.

Lights with a size (an area light, a point or spot light with a radius, a
sun with an angle) cast K = ``volume_light_samples`` hard volumes from fixed
points on the light, averaged with the ray tracer's irradiance weights
(:func:`light_points`, :func:`sample_weight`, :func:`sampled_visibility`);
lights without a size take the path above, unchanged.

Progress: every pass of :func:`light_volume` over faces, edges or volume
triangles runs in steps of :data:`VOLUME_ITEMS_PER_STEP` with a progress call
(which may raise core.Cancelled) before each, as do :func:`topology` (inside
a large mesh too) and :func:`surface_cuts_near`.

Cost and memory: the edge adjacency once per render (kept by
:class:`core.shadows.state.ShadowState`, about 0.1 s for 200k triangles);
per light, O(F) work to classify faces and find the silhouette, then the
rasterizer's cost, proportional to the rows and
pixels the volume covers (never to bounding boxes).  One light's volume is
built and counted at a time: O(F) arrays of about 40 bytes per triangle,
plus about 200 bytes per silhouette edge and, for meshes counted with
z-fail, about 400 bytes per caster (near and far cap, in world and clip
coordinates), plus the rasterizer's own bounded batches (~200 MB).
"""

from __future__ import annotations

import warnings
from typing import NamedTuple

import numpy as np

from .. import raster
from ..alpha import Cutout
from ..scene import AreaLight, DirectionalLight, PointLight
from ..timings import StageTimes
from . import light_samples
from . import silhouette as sil
from .cutout import volume_warning
from .reach import reach, reached_samples
from .silhouette import ShadowVolumeWarning
from .technique import TERMINATOR_OFFSET, Option, Technique
from .terminator import smooth_surface

MODES = ("z_pass", "z_fail", "auto")

OPTIONS = (
    Option("volume_mode", "auto", "choice", choices=MODES),            # slides 73 to 75
    # Where the count is taken: this times the sample's camera distance off the surface.
    Option("depth_epsilon", 1e-5, "float", 0.0, 0.1, high_open=True,
           note="a fraction of each sample's distance from the camera"),
    # Lights with a size: hard volumes from this many fixed points on the light, averaged (LightPoints).
    Option("volume_light_samples", 8, "int", 1, 256,
           note="hard volumes per light with a size (area, radius, sun angle), averaged; 1 = its centre"),
)
DEFAULT_DEPTH_EPSILON = OPTIONS[1].default
DEFAULT_LIGHT_SAMPLES = OPTIONS[2].default
SNAP_PIXELS = 2.0 / raster.SUBPIXEL      # the evaluation offset's snapping term, in pixels (evaluation_offset)

__all__ = ["MODES", "OPTIONS", "ShadowVolumeWarning", "Topology", "LightVolume", "StencilCounts", "ShadowVolumes",
           "LightPoints", "light_points", "sample_weight", "sampled_visibility",
           "stencil_counts", "topology", "closed_orientation", "light_volume", "count_light", "depth_threshold",
           "evaluation_depths",
           "evaluation_offset",
           "near_rectangle_hits", "surface_cuts_near", "z_pass_region"]


# --------------------------------------------------------------------------
# options
# --------------------------------------------------------------------------

def _options(options):
    """The shadow-volume options of ``options`` (others' keys are ignored), validated."""
    given = options or {}
    return {o.name: o.read(given.get(o.name, o.default)) for o in OPTIONS}


# --------------------------------------------------------------------------
# topology, once per render
# --------------------------------------------------------------------------

class Topology(NamedTuple):
    """Edge adjacency of every mesh of a scene, shared by all lights.

    Attributes
    ----------
    triangles : (F, 3) int64
        The scene's triangles (global vertex indices, row for row those of
        the SceneGeometry) with exact duplicate vertices of a mesh welded.
    adjacency : :class:`.silhouette.EdgeAdjacency` of ``triangles``
    face_mesh : (F,) int64
    edge_mesh : (E,) int64
    two_sided : (M,) bool
        Meshes that are not closed 2-manifolds (they cast two-sided).
    mesh_bounds : (M, 2, 3) float64
        World-space bounding box of each mesh.
    reports : list of :class:`.silhouette.ManifoldReport`, one per mesh
    warnings : list of str, one per mesh that is not a closed 2-manifold
    signed_volume : (M,) float64
        Each mesh's signed volume times 6 (sum over its faces of
        v0 . (v1 x v2)): > 0 when a closed mesh is wound outwards.
    """

    triangles: np.ndarray
    adjacency: sil.EdgeAdjacency
    face_mesh: np.ndarray
    edge_mesh: np.ndarray
    two_sided: np.ndarray
    mesh_bounds: np.ndarray
    reports: list
    warnings: list
    signed_volume: np.ndarray


TOPOLOGY_TRIANGLES_PER_STEP = 1 << 17   # meshes are grouped into steps of about this many triangles
VOLUME_PART = 0.3      # the part of a light's progress given to building its volume (the rest: counting)


def _mesh_steps(geometry):
    """(m0, m1): consecutive meshes grouped into steps of about TOPOLOGY_TRIANGLES_PER_STEP triangles.

    A mesh is never cut (a step holds at least one whole mesh), so per-mesh
    results computed step by step are those of one pass over all meshes.
    """
    m0, count = 0, 0
    for m, (f0, f1) in enumerate(geometry.mesh_ranges):
        count += f1 - f0
        if count >= TOPOLOGY_TRIANGLES_PER_STEP:
            yield m0, m + 1
            m0, count = m + 1, 0
    if m0 < len(geometry.mesh_ranges):
        yield m0, len(geometry.mesh_ranges)


def topology(geometry, progress=None):
    """The :class:`Topology` of a SceneGeometry (the renderer's ShadowState keeps it).

    Built in steps of whole meshes (:func:`_mesh_steps`), with
    ``progress(fraction, message)`` called before each (it may raise
    core.Cancelled): meshes share no vertices, so welding, the edge
    adjacency and the per-mesh analysis of a step need only its meshes, and
    the steps' results, joined, are those of one pass over the whole scene
    (the edges are sorted by vertex index, and each mesh's vertices follow
    the previous mesh's).  A single mesh is one step, however large.
    """
    n_mesh = len(geometry.mesh_ranges)
    n_faces = max(len(geometry.triangles), 1)
    bounds = np.zeros((n_mesh, 2, 3))
    tris, edges, face_edge, face_sign, face_count, winding, edge_mesh, reports = [], [], [], [], [], [], [], []
    signed_volume = np.zeros(n_mesh)
    n_edges = 0
    for m0, m1 in _mesh_steps(geometry):
        (f0, _), (v0, _) = geometry.mesh_ranges[m0], geometry.vertex_ranges[m0]
        f1, v1 = geometry.mesh_ranges[m1 - 1][1], geometry.vertex_ranges[m1 - 1][1]
        if progress is not None:
            progress(0.8 * f0 / n_faces, "topology")
        positions = geometry.positions[v0:v1]
        vertex_mesh = np.zeros(v1 - v0, dtype=np.int64)
        for i in range(m0, m1):                           # per mesh, not per vertex
            a, b = geometry.vertex_ranges[i]
            vertex_mesh[a - v0:b - v0] = i
            if b > a:
                bounds[i] = geometry.positions[a:b].min(0), geometry.positions[a:b].max(0)
        tri = sil.weld(positions, geometry.triangles[f0:f1] - v0, vertex_mesh) + v0
        if progress is not None:             # a step may be one large mesh: progress between its parts too
            progress(0.8 * (f0 + 0.3 * (f1 - f0)) / n_faces, "topology")
        calls = [0.4, 0.6]          # after the adjacency's keys and after its sort

        def inside(calls=calls, f0=f0, f1=f1):
            progress(0.8 * (f0 + (calls.pop(0) if calls else 0.6) * (f1 - f0)) / n_faces, "topology")
        adj = sil.edge_adjacency(tri, None if progress is None else inside)
        if progress is not None:
            progress(0.8 * (f0 + 0.7 * (f1 - f0)) / n_faces, "topology")
        mesh_of_edge = vertex_mesh[adj.edges[:, 0] - v0] if len(adj.edges) else np.zeros(0, dtype=np.int64)
        reports += sil.analyze_groups(adj, mesh_of_edge - m0, m1 - m0)
        if progress is not None:
            progress(0.8 * (f0 + 0.85 * (f1 - f0)) / n_faces, "topology")
        tris.append(tri)
        edges.append(adj.edges)
        face_edge.append(np.where(adj.face_edge >= 0, adj.face_edge + n_edges, -1))
        face_sign.append(adj.face_sign)
        face_count.append(adj.face_count)
        winding.append(adj.winding_sum)
        edge_mesh.append(mesh_of_edge)
        n_edges += len(adj.edges)
        # Signed volume (divergence theorem) of each mesh: > 0 when its faces are wound outwards.
        c = np.take(geometry.positions, geometry.triangles[f0:f1], axis=0)
        signed_volume[m0:m1] = np.bincount(geometry.mesh_id[f0:f1] - m0, minlength=m1 - m0,
                                           weights=np.einsum("fi,fi->f", c[:, 0], np.cross(c[:, 1], c[:, 2])))
    done = [0.8]

    def joined(parts, shape):
        # Each join copies up to a few hundred MB: part by part (a step of meshes each), progress between.
        if progress is not None:
            progress(done[0], "topology")
        out = np.zeros((sum(len(p) for p in parts),) + shape[1:], dtype=np.int64)
        at = 0
        for i, p in enumerate(parts):
            out[at:at + len(p)] = p
            at += len(p)
            if progress is not None:
                progress(done[0] + 0.025 * (i + 1) / len(parts), "topology")
        done[0] += 0.025
        return out

    adj = sil.EdgeAdjacency(joined(edges, (0, 2)), joined(face_edge, (0, 3)), joined(face_sign, (0, 3)),
                            joined(face_count, (0,)), joined(winding, (0,)))
    two_sided = np.array([not r.closed for r in reports], dtype=bool)
    messages = []
    for name, r in zip(geometry.mesh_names, reports):
        if not r.closed:
            messages.append(
                f"shadow volumes: mesh {name!r} is not a closed 2-manifold ({r.describe()}); slide 65's "
                f"silhouette needs one, so it casts as a two-sided surface (every face extruded, edges "
                f"counted with multiplicity), which is exact but costs more in z-fail. Close the mesh "
                f"(or fix its winding) to cast one-sided.")
    topo = Topology(joined(tris, (0, 3)), adj, geometry.mesh_id.copy(), joined(edge_mesh, (0,)), two_sided, bounds,
                    reports, messages, signed_volume)
    if progress is not None:
        progress(1.0, "topology")
    return topo


def closed_orientation(geometry, topo):
    """Per mesh (M,) int64: +1 closed 2-manifold wound outwards, -1 wound inwards, 0 not closed.

    For the shadow maps' caster culling (core.shadows.shadow_map.caster_triangles);
    the signs of the meshes' signed volumes, computed with the topology.
    """
    closed = ~np.asarray(topo.two_sided, dtype=bool)
    return np.where(closed, np.sign(topo.signed_volume), 0).astype(np.int64)


# --------------------------------------------------------------------------
# ray counts (camera inside a volume, light inside a mesh)
# --------------------------------------------------------------------------

def _light_point(light):
    return None if light.kind == "directional" else np.asarray(light.position, dtype=np.float64)


def _ray_hits(origin, direction, corners, t_min, t_max, tol):
    """Moeller-Trumbore of one ray against many triangles, (C,) bool.

    origin, direction : (3,); corners : (C, 3, 3).  ``tol`` > 0 widens every
    triangle and the t range a little (an edge hit then counts on both faces).
    """
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
    e1, e2 = b - a, c - a
    p = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-300
    inv = 1.0 / np.where(ok, det, 1.0)
    s = origin - a
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    v = (q @ direction) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    return ok & (u >= -tol) & (v >= -tol) & (u + v <= 1 + tol) & (t >= t_min - tol) & (t <= t_max + tol)


# Three fixed, unrelated unit directions: counts taken along three slightly
# different rays cannot all hit a mesh edge or vertex exactly; the median wins.
_JITTER = np.array([[0.5773, 0.2113, 0.7887], [-0.3333, 0.8944, -0.2981], [0.7071, -0.4082, 0.5774]])
_JITTER /= np.linalg.norm(_JITTER, axis=1, keepdims=True)
_GENERIC = np.array([0.2673, 0.5345, 0.8018])     # a direction no test scene aligns with


def _may_contain(point, light, corners, mesh, n_mesh):
    """Per mesh, whether ``point`` may lie in a caster prism, (M,) bool.

    q lies in the prism of caster g when the segment from a point light to q
    crosses g, or the ray from q against a directional light's direction
    does.  Triangles are widened a little so that an edge hit is never
    missed: the answer errs towards True, which only makes auto mode pick
    z-fail (always right) where z-pass would also have been.
    """
    if len(corners) == 0:
        return np.zeros(n_mesh, dtype=bool)
    lp = _light_point(light)
    if lp is None:
        hit = _ray_hits(point, -np.asarray(light.direction), corners, 0.0, np.inf, 1e-9)
    else:
        hit = _ray_hits(lp, point - lp, corners, 0.0, 1.0, 1e-9)
    return np.bincount(mesh[hit], minlength=n_mesh) > 0


def _median_count(origin, direction, corners, mesh, n_mesh):
    """Per mesh, the median over three jittered rays of triangles hit (t > 0), (M,) int64."""
    counts = []
    for jitter in _JITTER:       # three rays, each against all triangles at once
        hit = _ray_hits(origin, direction + 1e-6 * np.linalg.norm(direction) * jitter, corners, 0.0, np.inf, 0.0)
        counts.append(np.bincount(mesh[hit], minlength=n_mesh))
    return np.median(np.stack(counts), axis=0).astype(np.int64)


def _light_inside(geometry, topo, light, side):
    """(M,) bool: closed meshes that enclose a point or spot light, or have it on their surface.

    Inside: an odd number of crossings of a ray from the light.  On: the
    light lies on a face (its plane holds the light, ``side`` ~ 0, and the
    light is within the triangle).  side : (F,) :func:`.silhouette.light_side`.
    """
    n_mesh = len(geometry.mesh_ranges)
    lp = _light_point(light)
    inside = np.zeros(n_mesh, dtype=bool)
    if lp is None or n_mesh == 0:
        return inside
    box = topo.mesh_bounds
    near = ~topo.two_sided & np.all(box[:, 0] <= lp, axis=1) & np.all(lp <= box[:, 1], axis=1)
    if not near.any():
        return inside
    faces = np.nonzero(near[topo.face_mesh])[0]
    corners = geometry.positions[topo.triangles[faces]]
    count = _median_count(lp, _GENERIC, corners, topo.face_mesh[faces], n_mesh)
    inside = near & (count % 2 == 1)
    # On the surface: barycentrics of the light in the faces whose plane holds it.
    flat = np.abs(side[faces]) <= sil.FLAT_COSINE
    if flat.any():
        a, b, c = corners[flat, 0], corners[flat, 1], corners[flat, 2]
        e1, e2, r = b - a, c - a, lp - a
        d11, d12, d22 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
        d1r, d2r = (e1 * r).sum(1), (e2 * r).sum(1)
        den = d11 * d22 - d12 * d12
        ok = den > 0
        den = np.where(ok, den, 1.0)
        v = (d22 * d1r - d12 * d2r) / den
        w = (d11 * d2r - d12 * d1r) / den
        on = ok & (v >= -1e-9) & (w >= -1e-9) & (v + w <= 1 + 1e-9)
        inside |= np.bincount(topo.face_mesh[faces[flat][on]], minlength=n_mesh) > 0
    return inside


def near_rectangle_hits(clip):
    """Which triangles cross the camera's near-plane rectangle, (T,) bool.

    clip : (T, 3, 4) homogeneous clip coordinates.  The rectangle is
    z = -w, |x| <= w, |y| <= w (where the camera rays start).  Each
    triangle that straddles the near plane is cut to a segment on it, and the
    segment is clipped against the rectangle (Liang-Barsky, in homogeneous
    coordinates so that points at infinity work too).
    """
    out = np.zeros(len(clip), dtype=bool)
    if len(clip) == 0:
        return out
    d = clip[..., 2] + clip[..., 3]
    pos = d >= 0
    sel = np.nonzero(pos.any(1) & ~pos.all(1))[0]
    if len(sel) == 0:
        return out
    c, dd, pp = clip[sel], d[sel], pos[sel]
    i0, i1 = np.array([0, 1, 2]), np.array([1, 2, 0])
    cross = pp[:, i0] != pp[:, i1]                                  # (n, 3), two True per row
    da, db = dd[:, i0], dd[:, i1]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(cross, da / (da - db), 0.0)
    pts = c[:, i0] + t[..., None] * (c[:, i1] - c[:, i0])         # (n, 3, 4)
    which = np.argsort(~cross, axis=1, kind="stable")[:, :2]
    seg = pts[np.arange(len(sel))[:, None], which]                 # (n, 2, 4)

    def planes(p):   # w - x, w + x, w - y, w + y >= 0 inside
        return np.stack([p[:, 3] - p[:, 0], p[:, 3] + p[:, 0], p[:, 3] - p[:, 1], p[:, 3] + p[:, 1]], axis=1)

    fa, fb = planes(seg[:, 0]), planes(seg[:, 1])
    slope = fb - fa
    with np.errstate(divide="ignore", invalid="ignore"):
        root = -fa / slope
    lo = np.max(np.where(slope > 0, root, -np.inf), axis=1, initial=0.0)
    hi = np.min(np.where(slope < 0, root, np.inf), axis=1, initial=1.0)
    never = np.any((slope == 0) & (fa < 0), axis=1)
    out[sel] = (lo <= hi) & ~never
    return out


def _near_centre(clip_from_world):
    """World-space centre of the near-plane rectangle (clip (0, 0, -1, 1))."""
    p = np.linalg.solve(clip_from_world, np.array([0.0, 0.0, -1.0, 1.0]))
    return p[:3] / p[3]


def surface_cuts_near(geometry, clip_from_world, progress=None):
    """(M,) bool: meshes whose own surface crosses the near-plane rectangle.

    Their near caps may be cut there, so auto mode counts them with z-fail.
    ``progress(fraction, message)``: called per step of VOLUME_ITEMS_PER_STEP
    vertices or triangles (may raise core.Cancelled).
    """
    n_mesh = len(geometry.mesh_ranges)
    if len(geometry.triangles) == 0:
        return np.zeros(n_mesh, dtype=bool)
    steps = _Steps(progress, "near plane")
    m = np.asarray(clip_from_world, dtype=np.float64)
    pos = geometry.positions
    c = np.empty((len(pos), 4))
    for sl in steps.over(len(pos), 0.0, 0.3):
        c[sl] = pos[sl] @ m[:, :3].T + m[:, 3]
    behind = (c[:, 2] + c[:, 3]) < 0
    t = geometry.triangles
    out = np.zeros(n_mesh, dtype=bool)
    for sl in steps.over(len(t), 0.3, 1.0):
        b = behind[t[sl]]
        straddle = np.flatnonzero(b.any(1) & ~b.all(1)) + sl.start
        if len(straddle):
            out |= np.bincount(geometry.mesh_id[straddle[near_rectangle_hits(c[t[straddle]])]], minlength=n_mesh) > 0
    return out


# --------------------------------------------------------------------------
# one light's volume
# --------------------------------------------------------------------------

QUAD, NEAR_CAP, FAR_CAP = 0, 1, 2
_MIN_COSINE = 0.02      # grazing views: the evaluation offset along the ray is at most epsilon / this


class LightVolume(NamedTuple):
    """The shadow volume of one light, in the camera's clip space.

    Attributes
    ----------
    clip : (T, 3, 4) float64
        Homogeneous clip coordinates of each volume triangle's corners,
        wound so that the normal points out of the volume.
    weight : (T,) int64
        Multiplicity of each triangle (silhouette quads of two-sided meshes
        may count twice).
    mesh : (T,) int64
    kind : (T,) int8, QUAD, NEAR_CAP or FAR_CAP
    edges : (S, 2) int64
        The silhouette edges (oriented, see :func:`.silhouette.silhouette_edges`).
    edge_mesh : (S,) int64
    orientation : (F,) int64
        Caster orientation of every scene triangle
        (:func:`.silhouette.caster_orientation`).
    casters : (M,) int64
        The caster choice of each mesh, an index into
        :data:`.silhouette.CASTERS` ("front", "back", "two_sided").
    z_fail : (M,) bool
        Meshes whose volume is counted with z-fail.
    winding_at_infinity : (M,) int64
        Orthographic cameras and point or spot lights: the count at the
        end of every camera ray (added in z-fail instead of far caps); else 0.
    """

    clip: np.ndarray
    weight: np.ndarray
    mesh: np.ndarray
    kind: np.ndarray
    edges: np.ndarray
    edge_mesh: np.ndarray
    orientation: np.ndarray
    casters: np.ndarray
    z_fail: np.ndarray
    winding_at_infinity: np.ndarray


def _box_planes(lo, hi):
    """The six half-spaces of an axis-aligned box as (6, 4) homogeneous planes (p . plane >= 0)."""
    planes = []
    for axis in range(3):
        a = np.zeros(4)
        a[axis], a[3] = 1.0, -lo[axis]            # x - lo w >= 0
        b = np.zeros(4)
        b[axis], b[3] = -1.0, hi[axis]            # hi w - x >= 0
        planes += [a, b]
    return planes


def z_pass_region(geometry, clip_from_world, epsilon=0.0):
    """(2, 3) box holding every segment a z-pass count looks along.

    The camera rays start on the near-plane rectangle and end at the
    evaluation points, within ``epsilon / _MIN_COSINE`` of visible surfaces
    inside the scene's bounding box; the box around both (plus that margin)
    holds every such segment, so the parts of a volume outside it can never
    be in front of an evaluation point.  Slide 78 says as much: the quads
    need only "extend the shadow volume out of the scene".  ``epsilon``: the
    largest evaluation offset (world units); the margin adds it and 1e-6 of
    the box's own largest coordinate (the clipping's rounding), so the box
    only grows with far-away geometry and no shadow moves with it.
    """
    rect = np.array([[sx, sy, -1.0, 1.0] for sx in (-1, 1) for sy in (-1, 1)]) @ np.linalg.inv(clip_from_world).T
    rect = rect[:, :3] / rect[:, 3:]
    lo = np.minimum(geometry.bounds[0], rect.min(0))
    hi = np.maximum(geometry.bounds[1], rect.max(0))
    margin = 1e-6 * float(max(np.abs(lo).max(), np.abs(hi).max())) + 2 * float(epsilon) / _MIN_COSINE
    return np.stack([lo - margin, hi + margin])


def light_volume(geometry, light, clip_from_world, camera, mode="auto", topo=None, cuts_near=None,
                 z_pass_box=None, progress=None):
    """Build the shadow volume of ``light`` for a camera.

    Parameters
    ----------
    geometry : core.geometry.SceneGeometry
    light : core.PointLight, core.SpotLight or core.DirectionalLight
    clip_from_world : (4, 4) float64, the camera's
    camera : core.Camera (for its projection and view direction)
    mode : "z_pass", "z_fail" or "auto"
    topo : :class:`Topology`, optional (default: ``topology(geometry)``)
    cuts_near : (M,) bool, optional, :func:`surface_cuts_near` (auto mode)
    z_pass_box : (2, 3) float64, optional
        The quads of meshes counted with z-pass are clipped to this box
        (:func:`z_pass_region`); None keeps them whole.
    progress : callable(fraction, message) or None, called between the
        steps (silhouette, quads, z-fail choice, clipping, caps), each a
        vectorized pass over the triangles or edges; may raise core.Cancelled.

    Returns
    -------
    :class:`LightVolume`
        Caps are included only for the meshes counted with z-fail.
    """
    steps = _Steps(progress)
    topo = topology(geometry) if topo is None else topo
    pos = geometry.positions
    tri = topo.triangles
    n_faces = len(tri)
    n_mesh = len(geometry.mesh_ranges)
    scale = geometry.scale
    m = np.asarray(clip_from_world, dtype=np.float64)
    ortho = camera.projection == "orthographic"
    lp = _light_point(light)
    d = None if lp is not None else np.asarray(light.direction, dtype=np.float64)

    # Casters per mesh: "front" (0), "back" (1) when the light is inside the
    # closed mesh or on it, "two_sided" (2) for meshes that are not closed.
    steps.report(0.0)
    side = np.empty(n_faces)
    for a in range(0, n_faces, TOPOLOGY_TRIANGLES_PER_STEP):    # per face, so in steps with progress between
        side[a:a + TOPOLOGY_TRIANGLES_PER_STEP] = sil.light_side(pos, tri[a:a + TOPOLOGY_TRIANGLES_PER_STEP], light)
        steps.report(0.15 * a / n_faces)
    steps.report(0.15)
    casters = np.where(topo.two_sided, 2, np.where(_light_inside(geometry, topo, light, side), 1, 0))
    steps.report(0.16)
    orient = np.empty(n_faces, dtype=np.int64)
    for sl in steps.over(n_faces, 0.16, 0.19):
        orient[sl] = sil.caster_orientation(side[sl], casters[topo.face_mesh[sl]])
    mult = _edge_multiplicity(topo.adjacency, orient, steps, 0.19, 0.23)
    keep = np.flatnonzero(mult)
    steps.report(0.24)
    edges = topo.adjacency.edges[keep]
    edges = np.where((mult[keep] > 0)[:, None], edges, edges[:, ::-1])
    weight_e = np.abs(mult[keep])
    edge_mesh = topo.edge_mesh[keep]

    # Light-oriented casters: (a, b, c) if the face casts as wound, else (a, c, b).
    steps.report(0.25)
    cast = np.flatnonzero(orient)
    steps.report(0.26)
    ct = np.empty((len(cast), 3), dtype=np.int64)
    for sl in steps.over(len(cast), 0.26, 0.28):
        c = tri[cast[sl]]
        ct[sl] = np.where((orient[cast[sl]] > 0)[:, None], c, c[:, [0, 2, 1]])
    cast_mesh = topo.face_mesh[cast]

    # Everything is built in homogeneous world coordinates (x, y, z, w) and
    # taken to clip space by clip_from_world at the end.
    def point(idx):
        return np.concatenate([pos[idx], np.ones(idx.shape + (1,))], axis=-1)

    finite_extrusion = ortho and lp is None
    if lp is not None:
        def extrude(idx):                      # p -> (p - l, 0): to infinity (slide 78)
            return np.concatenate([pos[idx] - lp, np.zeros(idx.shape + (1,))], axis=-1)
    elif not finite_extrusion:
        def extrude(idx):                      # every p -> (d, 0)
            return np.broadcast_to(np.append(d, 0.0), idx.shape + (4,))
    else:
        # Orthographic camera, directional light: a sweep along d that ends
        # past the scene and the near-plane rectangle is the exact prism there.
        box = np.array([[x, y, z] for x in geometry.bounds[:, 0] for y in geometry.bounds[:, 1]
                        for z in geometry.bounds[:, 2]])
        rect = np.array([[sx, sy, -1.0, 1.0] for sx in (-1, 1) for sy in (-1, 1)]) @ np.linalg.inv(m).T
        rect = rect[:, :3] / rect[:, 3:]
        reach = max(float((box @ d).max()), float((rect @ d).max())) + 0.05 * scale

        def extrude(idx):
            return point(idx) + (reach - pos[idx] @ d)[..., None] * np.append(d, 0.0)

    # The silhouette quads, in steps of edges: first triangles (v, u, u_inf) of every
    # edge, then the second ones (v, u_inf, v_inf) (none where u_inf == v_inf).
    parallel = lp is None and not finite_extrusion
    n_edges = len(edges)
    first, second = [], []
    for sl in steps.over(n_edges, 0.28, 0.42):
        u, v = edges[sl, 0], edges[sl, 1]
        pu, pv, iu = point(u), point(v), extrude(u)
        first.append(np.stack([pv, pu, iu], axis=1))
        if not parallel:
            second.append(np.stack([pv, iu, extrude(v)], axis=1))
    quad_world = _joined(first + second, (0, 3, 4), np.float64)
    quad_weight = np.concatenate([weight_e] * (1 if parallel else 2))
    quad_mesh = np.concatenate([edge_mesh] * (1 if parallel else 2))
    steps.report(0.45)

    # Which meshes are counted with z-fail (slides 73 to 75).
    if mode == "z_fail":
        z_fail = np.ones(n_mesh, dtype=bool)
    elif mode == "z_pass":
        z_fail = np.zeros(n_mesh, dtype=bool)
    else:
        centre = _near_centre(m)
        z_fail = np.zeros(n_mesh, dtype=bool)
        for sl in steps.over(len(ct), 0.45, 0.55):
            z_fail |= _may_contain(centre, light, pos[ct[sl]], cast_mesh[sl], n_mesh)
        for sl in steps.over(len(quad_world), 0.55, 0.65):
            z_fail |= np.bincount(quad_mesh[sl][near_rectangle_hits(quad_world[sl] @ m.T)], minlength=n_mesh) > 0
        z_fail |= surface_cuts_near(geometry, m) if cuts_near is None else cuts_near

    steps.report(0.65)
    # z-pass quads need only their part inside the z-pass region.
    if z_pass_box is not None:
        zp = ~z_fail[quad_mesh]
        whole = np.flatnonzero(~zp)
        cut_ids = np.flatnonzero(zp)
        steps.report(0.66)
        planes = _box_planes(*z_pass_box)
        cuts, ids = [], []
        for sl in steps.over(len(cut_ids), 0.66, 0.8):
            cut, cut_id = quad_world[cut_ids[sl]], cut_ids[sl]
            for plane in planes:
                if len(cut) == 0:
                    break
                cut, cut_id = raster.clip_by_plane(cut, cut_id, plane)
            cuts.append(cut)
            ids.append(cut_id)
        quad_world = _joined([quad_world[whole]] + cuts, (0, 3, 4), np.float64)
        src = np.concatenate([whole] + ids)
        quad_weight, quad_mesh = quad_weight[src], quad_mesh[src]

    steps.report(0.8)
    parts = [(quad_world, quad_weight, quad_mesh, QUAD)]
    w_inf = np.zeros(n_mesh, dtype=np.int64)
    zc = z_fail[cast_mesh]
    if zc.any():
        cz, cz_mesh = ct[zc], cast_mesh[zc]
        ones = np.ones(len(cz), dtype=np.int64)
        near = [point(cz[sl]) for sl in steps.over(len(cz), 0.8, 0.84)]
        parts.append((_joined(near, (0, 3, 4), np.float64), ones, cz_mesh, NEAR_CAP))      # faces the light
        if (lp is not None and not ortho) or finite_extrusion:
            far = [np.ascontiguousarray(extrude(cz[sl][:, [0, 2, 1]])) for sl in steps.over(len(cz), 0.84, 0.88)]
            parts.append((_joined(far, (0, 3, 4), np.float64), ones, cz_mesh, FAR_CAP))     # faces away from it
        elif lp is not None:
            # Orthographic: the far caps lie where clip w = 0 and cannot be
            # drawn; every camera ray ends at the point at infinity along the
            # view direction, whose count is the casters the light sees there.
            w_inf = np.where(z_fail, _median_count(lp, camera.forward, pos[cz], cz_mesh, n_mesh), 0)
    steps.report(0.88)
    n_total = sum(len(p[0]) for p in parts)
    clip = np.empty((n_total, 3, 4))
    at = 0
    for world, *_ in parts:                      # to clip space, in steps
        for sl in steps.over(len(world), 0.88 + 0.1 * at / max(n_total, 1),
                             0.88 + 0.1 * (at + len(world)) / max(n_total, 1)):
            clip[at + sl.start:at + sl.stop] = world[sl] @ m.T
        at += len(world)
    steps.report(0.98)
    return LightVolume(clip, np.concatenate([p[1] for p in parts]),
                       np.concatenate([p[2] for p in parts]),
                       np.concatenate([np.full(len(p[0]), p[3], dtype=np.int8) for p in parts]),
                       edges, edge_mesh, orient, casters, z_fail, w_inf)


VOLUME_ITEMS_PER_STEP = 1 << 17     # faces, edges or volume triangles per step of light_volume (progress between)


def _edge_multiplicity(adj, orient, steps, a, b):
    """:func:`.silhouette.edge_multiplicity` in steps of faces, (E,) int64, the same values.

    A step's faces add their signed contributions into the range of edge
    indices they touch (one bincount over that range).  Consecutive faces of
    a mesh use nearby vertices, whose edges are nearby in the sorted edge
    list, so a range is about as long as the step; the faces of a step whose
    range is longer than 8 times its entries (a mesh stored in random
    order) are kept aside and counted in one bincount at the end instead,
    so the work stays O(F) however the faces are ordered.  The sums are of
    small integers: exact in any order.
    """
    n_edges = len(adj.edges)
    total = np.zeros(n_edges)
    aside_index, aside_weight = [], []
    for sl in steps.over(len(orient), a, b - 0.01):
        fe = adj.face_edge[sl]
        ok = fe >= 0
        index = fe[ok]
        weight = (adj.face_sign[sl] * orient[sl, None])[ok]
        if len(index) == 0:
            continue
        lo, hi = int(index.min()), int(index.max())
        if hi - lo + 1 <= 8 * len(index):
            total[lo:hi + 1] += np.bincount(index - lo, weights=weight, minlength=hi - lo + 1)
        else:
            aside_index.append(index)
            aside_weight.append(weight)
    steps.report(b - 0.01)
    if aside_index:
        total += np.bincount(np.concatenate(aside_index), weights=np.concatenate(aside_weight).astype(np.float64),
                             minlength=n_edges)
    return np.rint(total).astype(np.int64)


class _Steps:
    """light_volume's progress: ``report(fraction)``, and ``over(n, a, b)``: slices of
    VOLUME_ITEMS_PER_STEP items with a report (from a to b) before each one."""

    def __init__(self, progress, message="shadow volume"):
        self.progress, self.message = progress, message

    def report(self, fraction):
        if self.progress is not None:
            self.progress(fraction, self.message)

    def over(self, n, a, b):
        step = max(int(VOLUME_ITEMS_PER_STEP), 1)
        for s in range(0, n, step):
            self.report(a + (b - a) * s / n)
            yield slice(s, min(s + step, n))


def _joined(parts, shape, dtype):
    """np.concatenate of ``parts``, an empty array of ``shape`` when there are none."""
    parts = [p for p in parts if len(p)]
    if not parts:
        return np.zeros(shape, dtype=dtype)
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


# --------------------------------------------------------------------------
# counting
# --------------------------------------------------------------------------

def depth_threshold(z_ndc, camera, offset):
    """z_ndc of surface points moved ``offset`` towards the camera.

    z_ndc : (K,) float64 finite; offset : (K,) or scalar, in view depth
    (world units; negative moves away from the camera).  Converted through
    the projection: perspective z_ndc = -P22 + P23 / d, orthographic
    z_ndc = -P22 d + P23, with d the depth along the view axis; d never goes
    below the near plane.
    """
    p = camera.clip_from_camera
    z = np.asarray(z_ndc, dtype=np.float64)
    if camera.projection == "perspective":
        depth = np.maximum(p[2, 3] / (z + p[2, 2]) - offset, camera.near)
        return -p[2, 2] + p[2, 3] / depth
    depth = np.maximum((p[2, 3] - z) / p[2, 2] - offset, camera.near)
    return -p[2, 2] * depth + p[2, 3]


def light_on_camera_side(surface, light):
    """(K,) bool: the light is on the camera's side of each visible surface point."""
    n = surface.normal_geo
    if light.kind == "directional":
        to_light = -np.asarray(light.direction, dtype=np.float64)
    else:
        to_light = np.asarray(light.position, dtype=np.float64)[:, None] - surface.position
    return _dot(n, to_light) >= 0


def _dot(a, b):
    """Per-sample dot products (K,) of (3, K) rows (or (3,) vectors)."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


class StencilCounts(NamedTuple):
    """The stencil buffer of every light at the covered camera samples.

    Attributes
    ----------
    count : (L, K) int32
        The stencil value per light and covered sample (0 = lit).
    z_fail : (L, M) bool
        Which meshes each light counted with z-fail.
    volumes : list of :class:`LightVolume` or None
        Kept when requested (for pictures).
    warnings : list of str
        The :class:`ShadowVolumeWarning` messages issued.
    """

    count: np.ndarray
    z_fail: np.ndarray
    volumes: list
    warnings: list


def evaluation_depths(surface, epsilon, front_side, lift=None):
    """Where each covered sample's count is taken, as the z_ndc threshold (W * H,) float64 (inf: background).

    front_side : (K,) bool, :func:`light_on_camera_side` of the light (the
    point is moved off the surface towards the side the light is on).
    lift : (K,) float64 or None, the terminator offset per covered sample
        (:mod:`core.shadows.terminator`): a moved sample is counted that much
        farther along the camera ray, towards the camera, and off it on the
        same side (the ray-traced reference starts its ray there too); give
        ``front_side`` True there.
    """
    # epsilon off the surface along its normal: along the camera ray that is
    # epsilon / cos(view angle), so grazing views are not left within rounding
    # of the surface (clamped at cos = _MIN_COSINE).
    along = epsilon / np.maximum(np.abs(_dot(surface.normal_geo, surface.view_dir)), _MIN_COSINE)
    if lift is not None:
        along = np.where(lift > 0, lift + along, along)
    threshold = np.full(surface.width * surface.height, np.inf)        # background: z-fail counts nothing there
    threshold[surface.index] = depth_threshold(surface.zbuffer[surface.index], surface.camera,
                                               np.where(front_side, along, -along))
    return threshold


def count_light(volume, surface, geometry, light, epsilon, progress=None, depths=None, lift=None):
    """Stencil counts (K,) int64 of one light's volume at the covered samples.

    epsilon : the evaluation offset in world units, (K,) per covered sample or
        a scalar (see the module docstring and :func:`evaluation_offset`).
    progress : callable(fraction, message) or None, called per chunk of the
        volume's faces (:func:`core.raster.fragments`); may raise core.Cancelled.
    depths : (front_side (K,) bool, :func:`evaluation_depths` of it), or None
        to derive them from ``light`` (the points of one sized light share them).
    lift : (K,) float64 or None, the terminator offset per covered sample
        (:mod:`core.shadows.terminator`), when ``depths`` is None: the count
        is taken that much farther along the camera ray, towards the camera.
    """
    w, h = surface.width, surface.height
    n = w * h
    if depths is None:
        front_side = light_on_camera_side(surface, light)
        if lift is not None:
            front_side = front_side | (lift > 0)
        threshold = evaluation_depths(surface, epsilon, front_side, lift)
    else:
        front_side, threshold = depths
    total = np.zeros(n, dtype=np.float64)
    if len(volume.clip):
        tri_z_fail = volume.z_fail[volume.mesh]
        weight = volume.weight.astype(np.float64)
        for frag in raster.fragments(volume.clip, w, h, clip_far=False, progress=progress):
            t = frag.tri
            zf = tri_z_fail[t]
            th = threshold[frag.pixel]
            # z-pass counts where the depth test passes (slide 72), z-fail where it fails (slide 74):
            # z-pass front +1 / back -1, z-fail back +1 / front -1.
            counted = np.where(zf, frag.depth >= th, frag.depth < th)
            value = np.where(frag.front != zf, 1.0, -1.0) * weight[t]
            total += np.bincount(frag.pixel[counted], weights=value[counted], minlength=n)
    count = total[surface.index] + float(volume.winding_at_infinity.sum())
    # z-pass: where the count is taken behind the visible surface, that
    # surface's own near cap (if it casts) lies in between; it is not drawn
    # (caps are not, in z-pass), so its crossing is added here.  In z-fail the
    # drawn cap is in front of the threshold and rightly not counted.
    t = surface.tri
    own = ~front_side & (volume.orientation[t] != 0) & ~volume.z_fail[geometry.mesh_id[t]]
    if own.any():
        cap_normal = volume.orientation[t[own]] * geometry.face_normal[t[own]].T
        sees_front = _dot(cap_normal, surface.view_dir[:, own]) > 0
        count[own] += np.where(sees_front, 1.0, -1.0)
    return np.rint(count).astype(np.int64)


def stencil_counts(scene, geometry, surface, options=None, progress=None, keep_volumes=False, lights=None,
                   topo=None, lifts=None):
    """Stencil counts of every light, :class:`StencilCounts`.

    ``options``: ``volume_mode`` and ``depth_epsilon`` (others' keys are
    ignored); ``keep_volumes`` keeps each light's :class:`LightVolume` for
    the pictures; ``lights`` (list of indices, default all) limits the work
    to some lights (rows in that order); ``topo``: the :class:`Topology`
    (made here if None); ``lifts``: per chosen light the terminator offset
    of :func:`count_light` (:func:`terminator_lifts`), or None (the counts
    at the visible surface).
    """
    counter = VolumeCounter(geometry, surface, _options(options), topology(geometry) if topo is None else topo)
    chosen = [scene.lights[j] for j in (range(len(scene.lights)) if lights is None else lights)]

    n_light, k = len(chosen), surface.count
    count = np.zeros((n_light, k), dtype=np.int32)
    z_fail = np.zeros((n_light, len(geometry.mesh_ranges)), dtype=bool)
    volumes = []
    for i, light in enumerate(chosen):            # one light's volume at a time bounds memory
        if progress is not None:
            progress(i / max(n_light, 1), f"shadow volumes: light {light.name!r}")
        vol = counter.volume(light)
        z_fail[i] = vol.z_fail
        count[i] = counter.count(vol, light, lift=None if lifts is None else lifts[i])
        volumes.append(vol if keep_volumes else None)
    if progress is not None:
        progress(1.0, "shadow volumes: done")
    return StencilCounts(count, z_fail, volumes, list(counter.topo.warnings))


def terminator_lifts(scene, geometry, surface, options=None, lights=None):
    """Per light (``lights``: indices, default all) the terminator offsets (K,) or None, as the renderer counts.

    :func:`core.shadows.compute` moves the samples of smooth-shaded meshes
    (:mod:`core.shadows.terminator`); this is that move for
    :func:`stencil_counts`, so that a picture shows the very counts a render used.
    """
    cutoff = TERMINATOR_OFFSET.read((options or {}).get(TERMINATOR_OFFSET.name, TERMINATOR_OFFSET.default))
    chosen = range(len(scene.lights)) if lights is None else lights
    smooth = smooth_surface(geometry, surface) if cutoff > 0 else None
    if smooth is None:
        return [None for _ in chosen]
    reached = reach(scene, surface, smooth)
    return [_lift(reached_samples(surface, reached[j], smooth, scene.lights[j], cutoff), surface) for j in chosen]


def evaluation_offset(surface, depth_epsilon=DEFAULT_DEPTH_EPSILON):
    """Where each sample's count is taken: the offset off its surface, (K,) world units.

    eps = depth_epsilon x d + SNAP_PIXELS x (the world size of a pixel at d),
    with d the sample's distance from the camera.  The first term is relative
    to the sample's own depth, as the depth buffer's precision is; the second
    covers the rasterizer's vertex snapping (:data:`core.raster.SUBPIXEL`):
    the visible surface and a volume face through it are drawn from
    separately snapped corners, each up to half a snapping step off, and a
    face seen at a grazing angle turns that into a depth error of that many
    pixels' worth of the surface (measured at 160 x 120: a volume wall
    lying in a face seen nearly edge-on miscounts samples with an offset of
    1/600 pixel and none from 1/400 on; SNAP_PIXELS = 2/256 = 1/128 keeps
    three times that).  No term depends on the scene's
    size.  A pixel is 2 tan(fov/2) d / height wide (perspective) or
    ortho_height / height (orthographic), on the sample grid (supersampled).
    """
    d = np.asarray(surface.distance, dtype=np.float64)
    camera = surface.camera
    if camera.projection == "perspective":
        pixel = (2.0 * np.tan(np.radians(camera.fov_deg) / 2.0) / surface.height) * d
    else:
        pixel = camera.ortho_height / surface.height
    return depth_epsilon * d + SNAP_PIXELS * pixel


class VolumeCounter:
    """What every light's volume of one camera pass shares, and the per-light steps.

    Warns (:class:`ShadowVolumeWarning`) once per mesh that is not a closed
    2-manifold when made.
    """

    def __init__(self, geometry, surface, opts, topo, timings=None, progress=None):
        self.geometry, self.surface, self.topo = geometry, surface, topo
        self.timings = StageTimes() if timings is None else timings
        for message in topo.warnings:
            warnings.warn(message, ShadowVolumeWarning, stacklevel=4)
        self.mode = opts["volume_mode"]
        self.epsilon = evaluation_offset(surface, opts["depth_epsilon"])
        self.cuts = surface_cuts_near(geometry, surface.clip_from_world, progress) if self.mode == "auto" else None
        self.box = z_pass_region(geometry, surface.clip_from_world, float(self.epsilon.max(initial=0.0)))

    def volume(self, light, progress=None):
        """The :class:`LightVolume` of ``light`` (``progress``: see light_volume)."""
        return light_volume(self.geometry, light, self.surface.clip_from_world, self.surface.camera, self.mode,
                            self.topo, self.cuts, self.box, progress)

    def count(self, vol, light, progress=None, depths=None, lift=None):
        """Stencil counts (K,) int64 of ``vol`` at every covered sample (``progress``, ``depths``, ``lift``:
        see count_light)."""
        return count_light(vol, self.surface, self.geometry, light, self.epsilon, progress, depths, lift)


def _lift(samples, surface):
    """(K,) the samples' terminator offsets along their camera rays, or None (no sample moved)."""
    moved = samples.moved_rows()
    if moved is None:
        return None
    at, rows = moved
    if isinstance(samples.index, slice):            # the surface's own samples, in order
        start, _stop, step = samples.index.indices(surface.count)
        at = start + step * at
    else:
        at = samples.index[at]
    lift = np.zeros(surface.count)                  # samples that did not move: no lift
    lift[at] = _dot(rows, surface.view_dir[:, at])
    return lift


# --------------------------------------------------------------------------
# lights with a size: averaged hard volumes from points on the light
# --------------------------------------------------------------------------

class LightPoints(NamedTuple):
    """The K fixed points of a light with a size whose hard volumes are averaged.

    Attributes
    ----------
    kind : "area", "sphere", "sun" or "centre" (K = 1: the light's centre or the sun's direction)
    lights : list of K hard lights, a :class:`core.PointLight` at each point or a
        :class:`core.DirectionalLight` along each direction
    points : (3, K) float64 world-space points (None for a sun)
    normals : (3, K) float64 the light's unit normal at each point: an area
        light's front (its ``direction``), a sphere's outward normal (None
        for a sun and for a sphere's centre)
    directions : (3, K) float64 unit directions towards the sun (None otherwise)
    used : (K,) bool, filled by :func:`sampled_visibility`: the points some reached sample sees
    """

    kind: str
    lights: list
    points: np.ndarray
    normals: np.ndarray
    directions: np.ndarray


def light_points(light, k=DEFAULT_LIGHT_SAMPLES):
    """The ``k`` points of a light with a size whose hard volumes stand for it (:class:`LightPoints`).

    The pattern is :mod:`.light_samples`' lattice, unrotated: the same k
    points serve every receiver, since one volume is built per point and
    counted at every camera sample at once (a pattern rotated per receiver,
    as the ray tracer's is, would need a volume per receiver and point).
    Where the ray tracer's points carry over, they are its points:

    - area light: :func:`.light_samples.area_points` of the lattice (uniform
      over the square, rectangle, disk or ellipse);
    - sun of ``angle_deg`` > 0: :func:`.light_samples.cone_directions` of the
      lattice around the direction to the sun (its cone is the same for every
      receiver, so these are exactly the ray tracer's directions, unrotated);
    - point or spot light of ``radius`` r > 0: the ray tracer samples the cone
      the sphere subtends *from each receiver*, which has no fixed form; the
      volumes take the lattice over the whole sphere instead (z = 1 - 2 u0,
      phi = 2 pi u1: the spherical Fibonacci points, uniform in area), each
      point weighted like an area light's point (:func:`sample_weight`),
      which estimates the same visible fraction of the sphere's cap.  About
      half of them face away from a given receiver and carry no weight there.

    k = 1 is the light's centre (a sun: its direction): the hard volume of
    the light as if it had no size.
    """
    if not light_samples.is_soft(light):
        raise ValueError(f"light {light.name!r} has no size: it casts one hard volume, not light points")
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= OPTIONS[2].high:
        raise ValueError(f"k: must be an integer in [1, {OPTIONS[2].high}], got {k!r}")
    name = light.name
    if isinstance(light, DirectionalLight):
        to_sun = -np.asarray(light.direction, dtype=np.float64)
        if k == 1:
            dirs = to_sun[:, None]
        else:
            u = light_samples.lattice(k)[:, None, :]                                  # (2, 1, K)
            dirs = light_samples.cone_directions(to_sun[:, None], np.array([light_samples.sun_cos_max(light)]),
                                                 u)[:, 0, :]
        lights = [DirectionalLight(-dirs[:, i], name=f"{name} [{i}]") for i in range(dirs.shape[1])]
        return LightPoints("sun" if k > 1 else "centre", lights, None, None, dirs)
    centre = np.asarray(light.position, dtype=np.float64)
    if k == 1:
        normal = np.asarray(light.direction, dtype=np.float64)[:, None] if isinstance(light, AreaLight) else None
        return LightPoints("centre", [PointLight(centre, name=f"{name} [0]")], centre[:, None], normal, None)
    u = light_samples.lattice(k)
    if isinstance(light, AreaLight):
        points = light_samples.area_points(light, u)                                   # (3, K)
        normals = np.repeat(np.asarray(light.direction, dtype=np.float64)[:, None], k, axis=1)
        kind = "area"
    else:
        z = 1.0 - 2.0 * u[0]
        rho = np.sqrt(np.maximum(1.0 - z * z, 0.0))
        normals = np.stack([rho * np.cos(2.0 * np.pi * u[1]), rho * np.sin(2.0 * np.pi * u[1]), z])
        points = centre[:, None] + light.radius * normals
        kind = "sphere"
    lights = [PointLight(points[:, i], name=f"{name} [{i}]") for i in range(k)]
    return LightPoints(kind, lights, points, normals, None)


def sample_weight(points, i, position, normal):
    """The weight (k,) float64 of light point i at receivers ``position``, ``normal`` (3, k) rows.

    The irradiance the point stands for, as the ray tracer weighs its rays
    (:mod:`.light_samples`, "The weights"): cos(theta_p)+ for a sun's
    directions; cos(theta_p)+ cos(theta_l)+ / d^2 for points on an area
    light or a sphere (uniform in area); cos(theta_p)+ / d^2 for a centre.
    ``normal``: unit normals facing the light (:class:`.technique.Samples`).
    """
    if points.directions is not None:
        d = points.directions[:, i]
        return np.maximum(normal[0] * d[0] + normal[1] * d[1] + normal[2] * d[2], 0.0)
    q = points.points[:, i]
    v = [q[j] - position[j] for j in range(3)]
    dist2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    safe = np.maximum(dist2, 1e-300)
    inv = 1.0 / np.sqrt(safe)
    cos_p = np.maximum((normal[0] * v[0] + normal[1] * v[1] + normal[2] * v[2]) * inv, 0.0)
    if points.normals is None:
        return cos_p / safe
    n = points.normals[:, i]
    cos_l = np.maximum(-(n[0] * v[0] + n[1] * v[1] + n[2] * v[2]) * inv, 0.0)
    return cos_p * cos_l / safe


def sampled_visibility(counter, light, samples, k=DEFAULT_LIGHT_SAMPLES, progress=None, keep=None):
    """S (len(samples),) float32 of a light with a size: its K hard volumes, averaged.

    S = sum_i w_i [count_i = 0] / sum_i w_i over the :func:`light_points`
    with the :func:`sample_weight` of each receiver (1 where no point carries
    weight, as the ray tracer's S).  A point no receiver sees (all its
    weights 0: a sphere's far side) builds no volume.  Each point costs only
    its own volume (silhouette, quads, caps) and stencil count: the topology,
    the evaluation offsets and the z-pass box are the ``counter``'s, shared.

    counter : :class:`VolumeCounter`; samples : :class:`.technique.Samples`
    progress : callable(fraction, message) or None, within this light; may raise core.Cancelled
    keep : None or a list that receives (LightPoints, [(i, count (covered samples,) int64) ...]) for pictures
    """
    points = light_points(light, k)
    n = len(points.lights)
    lit = np.zeros(len(samples))
    total = np.zeros(len(samples))
    counts = []
    # Where the counts are taken, once for every point: a point weighs a sample only from
    # above its tangent plane (w > 0), i.e. from the camera's side of the surface, for
    # every reached sample; the other samples' counts are not read.
    front_side = np.zeros(counter.surface.count, dtype=bool)
    front_side[samples.index] = True
    # The terminator offset of the light's samples (core.shadows.terminator), the same for every point.
    depths = (front_side, evaluation_depths(counter.surface, counter.epsilon, front_side,
                                            _lift(samples, counter.surface)))
    message = f"{ShadowVolumes.label}: {light.name}"
    for i, point in enumerate(points.lights):       # a loop over the light's points; each volume is vectorized
        a, b = i / n, (i + 1) / n
        if progress is not None:
            progress(a, message)
        w = sample_weight(points, i, samples.position, samples.normal)
        if not (w > 0).any():
            continue
        timings = counter.timings
        with timings.stage("shadow_volume: volume"):
            vol = counter.volume(point, None if progress is None else
                                 (lambda f, _, a=a, b=b: progress(a + (b - a) * VOLUME_PART * f, message)))
        if progress is not None:
            progress(a + (b - a) * VOLUME_PART, message)
        with timings.stage("shadow_volume: count"):
            count = counter.count(vol, point, None if progress is None else
                                  (lambda f, _, a=a, b=b: progress(a + (b - a) * (VOLUME_PART + (1 - VOLUME_PART) * f),
                                                                   message)), depths)
        total += w
        lit += w * (count[samples.index] == 0)
        if keep is not None:
            counts.append((i, count))
    if keep is not None:
        keep.append((points, counts))
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(total > 0, lit / np.where(total > 0, total, 1.0), 1.0)
    return np.clip(s, 0.0, 1.0).astype(np.float32)


class ShadowVolumes(Technique):
    """Stencil shadow volumes: S = 1 where a light's stencil count is 0."""

    name = "shadow_volume"
    label = "Shadow volumes"
    options = OPTIONS

    def __init__(self, scene, geometry, surface, options, state, progress=None):
        super().__init__(scene, geometry, surface, options, state)
        topo = state.topology(None if progress is None else lambda f, m: progress(0.9 * f, m))
        self.counter = VolumeCounter(geometry, surface, options, topo, state.timings,
                                     None if progress is None else lambda f, m: progress(0.9 + 0.1 * f, m))
        volume_warning(Cutout.of(scene, geometry))     # alpha-tested meshes cast as opaque (core.shadows.cutout)

    def visibility(self, light, samples, progress):
        if light_samples.is_soft(light):          # a light with a size: K hard volumes, averaged
            return sampled_visibility(self.counter, light, samples, self.opts["volume_light_samples"], progress)
        # The volume (a pass over every triangle and edge) is built here, where progress
        # is reported.  The stencil buffer counts at every covered sample at once (one
        # pass of the volume's faces); the samples the light reaches are read from it.
        message = f"{self.label}: {light.name}"
        progress(0.0, message)
        with self.state.timings.stage("shadow_volume: volume"):
            vol = self.counter.volume(light, lambda f, _: progress(VOLUME_PART * f, message))
        progress(VOLUME_PART, message)
        with self.state.timings.stage("shadow_volume: count"):
            count = self.counter.count(vol, light,
                                       lambda f, _: progress(VOLUME_PART + (1.0 - VOLUME_PART) * f, message),
                                       lift=_lift(samples, self.surface))
        return (count[samples.index] == 0).astype(np.float32)
