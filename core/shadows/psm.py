"""Perspective shadow maps (slides 82 to 95; Stamminger & Drettakis, SIGGRAPH 2002).

A standard shadow map spends its texels uniformly in the light's view, so
near the camera one texel covers many screen pixels: *perspective aliasing*,
the factor r_s / r_i of slides 86 to 90.  PSM takes the map in the camera's
*post-perspective space* (normalized device coordinates, slide 91) instead,
where the camera's viewing rays are parallel and the scene is already
distorted by the perspective: texels are then spread uniformly over the
screen, and only the projective factor cos(beta) / cos(alpha) of slide 94
remains.

What Chiaro does, per light:

1. **The virtual camera**, shifted back.  Only geometry in front of the
   camera has a proper image in NDC.  Casters that can shade a visible
   point lie on segments from the visible samples towards the light, inside
   the scene's bounding box; the smallest camera depth on them is at a
   segment's end (:func:`nearest_caster_depth`).  The camera is moved back
   along its view axis until that depth is half the nearest sample's depth
   in front of it, and its near plane is put just before the nearest caster
   (a near plane as far out as possible spreads NDC depth best).  The far
   plane is at infinity, so every relevant point gets z_ndc in [-1, 1).  The
   camera's field of view is kept.  Geometry before the near plane cannot
   cast onto a visible sample; triangles crossing that plane are clipped in
   homogeneous coordinates before anything is divided by w.
2. **The light in NDC**.  The light position (point, spot) or
   the point at infinity the light comes from, (-d, 0) for a directional
   light, is transformed by the virtual camera's clip_from_world:
   L' = (x, y, z, w).
   - w > 0: a point light at L'/w in post-perspective space.
   - w < 0: the light is behind the (virtual) camera and ends up "beyond
     infinity", where the paper inverts the order of depths along the
     light's rays.  Occluders of a sample then lie
     on its far side from L'/w, so the map keeps the *farthest* surface and
     the depth test flips (:class:`~core.shadows.shadow_map.DepthMap`'s
     ``reverse``).
   - w ~ 0 (L'/w farther than 1e4 x the size of the region): a directional
     light in NDC along -xyz -- the optimal configurations of slide 91: a
     directional light parallel to the image plane, or a point light in the
     camera plane.
3. **The map** in NDC: orthographic for a directional NDC light, fitted to
   the samples' NDC bounds; for a point NDC light one perspective map aimed
   at the samples' NDC bounds, or a cube map around L'/w when those bounds
   hold the light or need a half-angle over 60 degrees (a light inside the
   view frustum is inside the unit cube and sees samples in every
   direction).  The casters are those of the standard map
   (:func:`~core.shadows.shadow_map.caster_triangles`).
4. **The lookup** projects every sample to NDC and runs the same biased,
   PCF-filtered depth test as :mod:`core.shadows.shadow_map`.  The slope
   term uses the sample's plane carried to NDC (planes transform by M^-T);
   the constant bias is the standard map's world distance
   (:func:`~core.shadows.shadow_map.constant_bias`: ``shadow_bias_constant``
   x the sample's distance to a point or spot light, x the samples' box in
   the light's frame for a directional one; never the scene's size), moved
   towards the light and carried to NDC per sample, because a constant NDC
   depth would be a huge world distance far from the camera.

Fallback (documented, recorded in the notes): an orthographic camera has an
affine post-perspective space, in which PSM is the standard map; Chiaro uses
:mod:`core.shadows.shadow_map` there and warns.

Samples come as (3, K) coordinate rows.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from .. import raster, threads
from ..normals import unit_columns
from ..scene import DirectionalLight
from ..transforms import infinite_perspective, view_from_world
from . import pcss
from . import shadow_map as sm
from .cutout import AlphaCasters
from .technique import Option

# psm_resolution, and the options of core.shadows.shadow_map (cube resolution, biases, PCF).
OPTIONS = (Option("psm_resolution", None, "int", 16, 16384, none=True,
                  note="texels per side; None = shadow_map_resolution"),) + sm.OPTIONS

CUBE_HALF_ANGLE_DEG = 60.0
DIRECTIONAL_DISTANCE = 1e4       # |L'/w - centre| / region size beyond which L' is directional


class PSMWarning(UserWarning):
    """PSM fell back to another map for a light (the reason is in the message)."""


def read_options(options):
    return sm.read_options(options, resolution_key="psm_resolution")


# --------------------------------------------------------------------------
# the virtual camera
# --------------------------------------------------------------------------

def exit_distance(points, directions, bounds):
    """Distance (K,) along unit ``directions`` (3, K) at which rays from ``points`` (3, K) leave the box
    ``bounds`` (slab test)."""
    lo, hi = bounds[0][:, None], bounds[1][:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(directions > 0, (hi - points) / directions,
                     np.where(directions < 0, (lo - points) / directions, np.inf))
    return np.maximum(t.min(axis=0), 0.0)


def _camera_depth(camera, points):
    """Depth (K,) of points (3, K) along the camera's view axis."""
    return camera.forward @ (points - camera.eye[:, None])


def nearest_caster_depth(camera, light, geometry, points):
    """The smallest camera depth a caster of the visible ``points`` can have.

    A caster lies on a segment from a sample towards the light, inside the
    scene's bounding box.  Depth is linear along a segment, so its smallest
    value is at an end: the sample, or where the segment reaches the light
    or leaves the box.
    """
    if isinstance(light, DirectionalLight):
        d = np.broadcast_to(-np.asarray(light.direction)[:, None], points.shape)
        t = exit_distance(points, d, geometry.bounds)
    else:
        v = np.asarray(light.position)[:, None] - points
        dist = np.linalg.norm(v, axis=0)
        d = v / np.maximum(dist, 1e-300)
        t = np.minimum(exit_distance(points, d, geometry.bounds), dist)
    ends = points + d * t
    return float(min(_camera_depth(camera, points).min(), _camera_depth(camera, ends).min()))


def virtual_camera(camera, light, geometry, points):
    """The post-perspective transform of PSM for one light.

    Returns (clip_from_world (4, 4), shift, near): the camera moved back by
    ``shift`` along its view axis, with its near plane at ``near`` from the
    moved eye (see the module docstring, step 1).
    """
    nearest = float(_camera_depth(camera, points).min())
    caster = min(nearest_caster_depth(camera, light, geometry, points), nearest)
    shift = max(0.0, 0.5 * nearest - caster)
    near = 0.98 * (caster + shift)
    camera_from_world = camera.camera_from_world.copy()
    camera_from_world[2, 3] -= shift          # z_virtual = z_camera - shift: the eye moves back
    clip_from_camera = infinite_perspective(math.tan(math.radians(camera.fov_deg) / 2.0), near, camera.aspect)
    return clip_from_camera @ camera_from_world, shift, near


def ndc_casters(geometry, light, clip_from_world, orientation, progress=None, cutout=None, offsets=None):
    """:class:`~core.shadows.shadow_map.Casters` in the virtual camera's homogeneous clip space.

    Triangles wholly before the near plane cannot cast onto a visible sample
    and are dropped; those crossing it are clipped against it (z >= -w) in
    homogeneous coordinates, before anything is divided by w.  ``orientation``:
    see :func:`core.shadows.shadow_map.caster_triangles`.  ``progress(fraction,
    message)``: called between its passes over the vertices and triangles.
    ``cutout``: the scene's :class:`core.alpha.Cutout` (None: no alpha-tested casters).
    ``offsets``: None, or :func:`core.shadows.pcss.plane_offsets` of a point light's centre.
    """
    def report(fraction):
        if progress is not None:
            progress(fraction, "psm casters")

    vertices = raster.clip_coordinates(clip_from_world, geometry.positions)
    report(0.2)
    ids = sm.caster_triangles(geometry, light, orientation, offsets)
    tri = geometry.triangles[ids]
    report(0.6)
    d = (vertices[:, 2] + vertices[:, 3])[tri]          # >= 0 in front of the near plane
    front = np.all(d >= 0, axis=1)
    cross = ~front & np.any(d >= 0, axis=1)
    corners = np.zeros((0, 3, 4))
    corner_ids = None
    if cross.any():
        c = vertices[tri[cross]]
        corners, corner_ids = raster.clip_by_plane(c, ids[cross], np.array([0.0, 0.0, 1.0, 1.0]))
    alpha = None if cutout is None else AlphaCasters(cutout, ids[front], corner_ids)
    return sm.Casters(vertices, tri[front], corners, alpha=alpha)


def _ndc_vertices(casters):
    """NDC positions (N, 3) of every caster vertex in use (for fitting far and near planes)."""
    # The vertices in use in ascending order, as np.unique of the indices gives them, without its sort.
    mask = np.zeros(len(casters.vertices), dtype=bool)
    mask[casters.triangles.reshape(-1)] = True
    used = casters.vertices[mask] if len(casters.triangles) else np.zeros((0, 4))
    h = np.concatenate([used, casters.corners.reshape(-1, 4)])
    return h[:, :3] / h[:, 3:4]


def to_ndc(clip_from_world, points):
    """World points (3, K) to NDC (3, K) (all have w > 0 by construction of the virtual camera)."""
    h = clip_from_world[:3, :3] @ points + clip_from_world[:3, 3:4]
    w = clip_from_world[3, :3] @ points + clip_from_world[3, 3]
    return h / w


def planes_to_ndc(clip_from_world, points, normals):
    """Normals (3, K) of the samples' tangent planes (points, normals (3, K)) carried into NDC
    (planes map by M^-T)."""
    d = -(normals[0] * points[0] + normals[1] * points[1] + normals[2] * points[2])
    planes = np.concatenate([normals, d[None]], axis=0)
    return unit_columns((np.linalg.inv(clip_from_world).T @ planes)[:3])[0]


# --------------------------------------------------------------------------
# the maps of one light in NDC
# --------------------------------------------------------------------------

def _frustum_towards(q, lo, hi, resolution, pcf):
    """A perspective view from q aimed at the box [lo, hi]; None if it needs over 60 degrees."""
    corners = sm._bounds_corners(np.stack([lo, hi]))
    centre = 0.5 * (lo + hi)
    if np.all((q >= lo) & (q <= hi)):
        return None
    view = view_from_world(q, centre - q)
    cv = corners @ view[:3, :3].T + view[:3, 3]
    depth = -cv[:, 2]
    if np.any(depth <= 0):
        return None
    tan_half = max(np.abs(cv[:, 0] / depth).max(), np.abs(cv[:, 1] / depth).max(), 1e-9)
    if tan_half > math.tan(math.radians(CUBE_HALF_ANGLE_DEG)):
        return None
    return view, tan_half * sm.pad_for_filter(resolution, pcf), depth


def _far_inverted(q, view, tan_half, ndc_corners):
    """Far plane of an inverted light's frustum from q.

    The occluders of an inverted light lie beyond the samples, up to the
    virtual camera's near plane z_ndc = -1.  Where every corner ray of the
    frustum reaches that plane, the deepest point of the frustum inside the
    slab is on one of them; otherwise the clipped casters' farthest vertex
    bounds the depth.
    """
    r = view[:3, :3].T @ np.array([[sx * tan_half, sy * tan_half, -1.0]
                                   for sx in (-1, 1) for sy in (-1, 1)]).T   # (3, 4), axial depth 1 per unit
    if np.all(r[2] < 0):
        return 1.01 * float(((-1.0 - q[2]) / r[2]).max())
    if len(ndc_corners):
        return 1.01 * float(np.linalg.norm(ndc_corners - q, axis=1).max())
    return 1.0


def light_maps(light, camera, geometry, world_points, world_normals, opts, orientation, progress=None, cutout=None):
    """The (not yet rendered) NDC maps of one light, and the NDC triangles to render into them.

    world_points, world_normals : (3, K) rows of the samples.  Returns
    (LightMaps, :class:`~core.shadows.shadow_map.Casters` in the virtual
    camera's homogeneous clip coordinates).  ``progress(fraction, message)``:
    called between its passes over the geometry (may raise core.Cancelled).
    """
    def report(fraction):
        if progress is not None:
            progress(fraction, "psm fit")

    res, pcf = opts["resolution"], opts["pcf"]
    m, shift, near = virtual_camera(camera, light, geometry, world_points)
    notes = [f"virtual camera shifted back by {shift:.4g}, near plane {near:.4g}"]
    report(0.1)
    # The planes' offsets from a point light's centre (one pass over every triangle), for the
    # casters' culling and the soft filter's nearest caster alike (made when one of them reads it).
    offsets = None
    if not isinstance(light, DirectionalLight) and (np.any(orientation) or pcss.is_soft(light, opts["filter"])):
        offsets = sm.plane_offsets(geometry, light.position)
    tris = ndc_casters(geometry, light, m, orientation,
                       None if progress is None else lambda f, msg: progress(0.1 + 0.6 * f, msg), cutout, offsets)
    report(0.7)
    points = to_ndc(m, world_points)
    normals = planes_to_ndc(m, world_points, world_normals)
    # The constant bias: a world distance towards the light, carried to NDC per sample.
    if isinstance(light, DirectionalLight):
        to_light = np.broadcast_to(-np.asarray(light.direction)[:, None], world_points.shape)
    else:
        to_light = unit_columns(np.asarray(light.position)[:, None] - world_points)[0]
    nudged = to_ndc(m, world_points + to_light * sm.constant_bias(light, world_points, opts["bias_constant"]))
    world_tan = sm.tan_theta(world_normals, to_light)
    lo, hi = points.min(1), points.max(1)
    size = max(float(np.linalg.norm(hi - lo)), 1e-12)
    centre = 0.5 * (lo + hi)
    lh = np.append(np.asarray(light.direction) * -1.0, 0.0) if isinstance(light, DirectionalLight) \
        else np.append(np.asarray(light.position, dtype=np.float64), 1.0)
    lp = m @ lh
    xyz, w = lp[:3], lp[3]
    zero = np.zeros(points.shape[1], np.int64)
    if w == 0 or np.linalg.norm(xyz / w - centre) > DIRECTIONAL_DISTANCE * size:
        # A directional light in post-perspective space, travelling along -xyz.
        direction = -xyz / np.linalg.norm(xyz)
        ndc_corners = _ndc_vertices(tris) if len(tris) else points.T
        report(0.9)
        dm = sm.orthographic_fit(direction, points, ndc_corners, res, pcf, name="NDC directional")
        lm = sm.LightMaps(light, [dm], "orthographic", points, normals, zero, None,
                          notes + ["directional in post-perspective space (orthographic map)"])
        _set_bias(lm, nudged)
        lm.world_tan = world_tan
        _set_soft(lm, light, geometry, world_points, world_normals, m, opts, offsets)
        return lm, tris
    q = xyz / w
    reverse = w < 0
    notes.append("inverted light (behind the camera): farthest depth kept, test flipped" if reverse
                 else "point light in post-perspective space")
    box = sm._bounds_corners(np.stack([lo, hi]))
    dist = np.linalg.norm(box - q, axis=1)
    far = max(1.01 * float(dist.max()), 1e-9)
    # Near: casters may sit right at a point light, so near is tiny; an inverted
    # light has no occluders before the samples, and near only has to stay in front of them.
    near = sm.NEAR_FRACTION * far
    fit = _frustum_towards(q, lo, hi, res, pcf)
    ndc_corners = _ndc_vertices(tris) if reverse else None
    if fit is not None:
        view, tan_half, depth = fit
        if reverse:
            near = 0.5 * float(depth.min()) if depth.min() > 0 else near
            far = max(far, _far_inverted(q, view, tan_half, ndc_corners))
        dm = sm.DepthMap(view, "perspective", res, near, far, tan_half=tan_half,
                         reverse=reverse, name="NDC perspective")
        lm = sm.LightMaps(light, [dm], "perspective", points, normals, zero, None, notes)
    else:
        cres = opts["cube_resolution"]
        if reverse:
            near = 0.5 * max(float(np.abs(points - q[:, None]).max(axis=0).min()), 1e-12)
            if len(ndc_corners):
                far = max(far, 1.01 * float(np.linalg.norm(ndc_corners - q, axis=1).max()))
        maps = sm.cube_maps(q, near, far, cres, pcf, reverse=reverse)
        lm = sm.LightMaps(light, maps, "cube", points, normals, sm.cube_face(q, points), None,
                          notes + ["the light sees the samples over more than 60 degrees: cube map in NDC"])
    _set_bias(lm, nudged)
    lm.world_tan = world_tan
    _set_soft(lm, light, geometry, world_points, world_normals, m, opts, offsets)
    return lm, tris


def _set_soft(lm, light, geometry, world_points, world_normals, clip_from_world, opts, offsets=None):
    """The soft filter of a light with a size (:mod:`core.shadows.pcss`), looked up in NDC (``offsets``:
    see :func:`ndc_casters`)."""
    lm.world_points, lm.clip_from_world = world_points, clip_from_world
    if pcss.is_soft(light, opts["filter"]):
        lm.soft = pcss.SoftFilter(light, geometry, world_points, world_normals, opts["filter"], opts["search"],
                                  opts["taps"], opts["seed"], offsets)
        lm.notes.append(f"{opts['filter']} in post-perspective space: the kernel by the map's Jacobian at each "
                        "sample, the blockers carried back to world space (no cone test in the search)")


def _set_bias(lm, nudged):
    """Constant bias per sample: the order-depth change of the sample nudged towards the light."""
    c = np.zeros(len(lm))
    for i, dm in enumerate(lm.maps):
        sel = np.nonzero(lm.face == i)[0]
        if len(sel):
            _, _, o_p, _ = dm.project(lm.points[:, sel])
            _, _, o_n, _ = dm.project(nudged[:, sel])
            c[sel] = np.maximum(o_p - o_n, 0.0)
    lm.bias_constant = c


def _fallback(camera, light):
    if camera.projection != "perspective":
        return "an orthographic camera has an affine post-perspective space: the standard shadow map is used"
    return None


def maps_and_casters(light, camera, geometry, points, normals, opts, orientation, progress=None, cutout=None):
    """(not yet rendered LightMaps, Casters) of one light: in NDC, or the standard map's on fallback.

    points, normals : (3, K) world-space rows of the samples; ``orientation``:
    see :func:`core.shadows.shadow_map.caster_triangles`; ``progress``: see :func:`light_maps`.
    """
    reason = _fallback(camera, light)
    if reason is not None:
        warnings.warn(f"psm: light {light.name!r}: {reason}", PSMWarning, stacklevel=4)
        lm = sm.light_maps(light, geometry, points, normals, opts)
        lm.notes.insert(0, f"fallback: {reason}")
        return lm, lm.world_casters(geometry, orientation, cutout)
    return light_maps(light, camera, geometry, points, normals, opts, orientation, progress, cutout)


def prepare_light(light, camera, geometry, points, normals, opts, orientation):
    """Rendered (whole) :class:`~core.shadows.shadow_map.LightMaps` of one light (NDC, or world on fallback)."""
    lm, casters = maps_and_casters(light, camera, geometry, points, normals, opts, orientation)
    return lm.render(casters)


class PerspectiveShadowMaps(sm.ShadowMaps):
    """Perspective shadow maps: each light's map in the camera's post-perspective space.

    The standard maps' technique with another fit: its options (PSM's own
    resolution), its topology and its lookup are the shadow maps'.
    """

    name = "psm"
    label = "Perspective shadow map"
    options = OPTIONS
    resolution_key = "psm_resolution"

    def prepare_light(self, light, samples):
        return light          # the fit needs the casters: both are made in visibility()

    def visibility(self, light, samples, progress):
        # The fit needs the casters (a pass over every triangle): both are made here,
        # where progress is reported, not in prepare_light.
        message = f"{self.label}: {light.name}"
        progress(0.0, message)
        orientation = self.state.closed_orientation()
        with self.state.timings.stage("psm: fit and casters"):
            # Its passes over every triangle report between them, beside a thread that reports meanwhile.
            lm, casters = threads.beating(
                lambda step: maps_and_casters(light, self.surface.camera, self.geometry, samples.position,
                                              samples.normal, self.map_opts, orientation, lambda f, _: step(f),
                                              self.cutout),
                lambda f, _: progress(sm.CASTERS_PART * f, message), message, first=False)
            sm.set_sample_ids(lm, samples, self.surface.count)
        return self.lookup(lm, casters, progress, message)
