"""``core.reflections``: reflection mapping (slide 98) and ray-traced mirrors (slide 15).

Where a reflective material's specular light from its surroundings comes
from is its ``Material.reflection``:

* ``"environment"`` (the default): the scene's environment, looked up with
  the reflection vector (environment mapping, slide 98's first half); the
  world is infinitely far away, so nothing of the scene shows in it.
* ``"cube_map"``: *reflection mapping* (slide 98: "view environment from
  within the object, use image as textures, e.g. cube").  Chiaro's own
  :class:`core.Renderer` renders the rest of the scene from the object's
  centre (the centre of its world-space bounding box) into six 90 degree
  faces (:func:`face_cameras`), lit, shadowed and shaded as in the main
  view, with the environment where nothing is hit; the object itself is
  left out of its own camera passes (it still casts shadows).  The
  :class:`CubeMap` is then the object's environment, looked up with the
  reflection vector.  It is exact only for points at the centre: a point
  of the surface at distance d from it sees a neighbour at distance D
  displaced by an angle of about d / D (the *parallax* error the sheet
  ``python -m core reflections`` shows).
* ``"mirror"``: the reference, slide 15's E S D L path.  One Embree
  INTERSECT ray per reflective sample along the reflection vector
  (:func:`first_hit`); the hit is shaded by local lighting
  (:func:`shade_hits`), the environment where the ray escapes.

Both reflections are one bounce: a reflective object seen in a cube map or
a mirror reflects the environment there ("environment"), so nothing recurses.

The light of both kinds enters the specular term through the hook that
environment mapping uses (:func:`core.envmap.environment_specular`,
alpha_sp A(n.v) P(r)): P is the traced radiance for a mirror, the object's
cube map for a cube map (:meth:`CubeMap.prefiltered_radiance`, filtered by
the lobe), so that the three kinds differ by where their light comes from
alone (:func:`add_reflections`, per sample in every shading mode).

The reflection vector r = 2 (n.v) n - v (slide 35's, for the viewer) is
taken with the sample's shading normal n.  For a mirror's ray, where an
interpolated normal makes r dip below the geometric surface (r.n_geo < 0
near a smooth silhouette), r is bent back into the tangent plane of n_geo
(:func:`reflection_vectors`): the ray would otherwise run into its own
object.  The lookups of the environment and the cube map take r as it is
(only those silhouette samples see the difference).

Shadows at a mirror's hits use the main view's technique where it is
defined for arbitrary points: ray-traced shadows and shadow maps (light
space: the maps are fitted to the hit points) are computed at the hits as
they are for the camera's samples.  Perspective shadow maps and shadow
volumes are camera-space techniques (PSM warps the camera's frustum, the
volumes count in the camera's stencil buffer): the hits of those renders
get ray-traced shadows (:func:`hit_technique`).

Every per-sample vector is a (3, K) row array, as everywhere in ``core``.
"""

from __future__ import annotations

import copy
import math
from types import SimpleNamespace

import numpy as np

from . import envmap
from . import shading as shading_modes
from . import shadows as shadow_techniques
from . import threads as thread_pool
from .environment import texel_directions
from .lighting import apply_depth_cue
from .scene import EXPONENT_LIMIT, ROUGHNESS_RANGE, Camera, Environment, SceneError
from .shadows import raytrace
from .shadows.cutout import nearest_hits
from .visibility import Surface

__all__ = ["KINDS", "REFLECTING", "CubeMap", "face_cameras", "object_centre", "render_cube_map", "cube_views",
           "CubeViews",
           "reflection_vectors", "first_hit", "shade_hits", "trace_mirror", "hit_technique", "mirror_light",
           "add_reflections", "reflection_sources", "NO_LIGHT",
           "read_options", "reflection_kind", "DEFAULT_CUBE_MAP_RESOLUTION"]

KINDS = ("environment", "none", "cube_map", "mirror")     # the values of Material.reflection
REFLECTING = ("cube_map", "mirror")                        # the kinds this module computes
DEFAULT_CUBE_MAP_RESOLUTION = 256
CUBE_MAP_RESOLUTION_RANGE = (4, 4096)
RAYS_PER_CHUNK = 1 << 18                                   # mirror rays alive at once (bounded memory)
MIRROR_RAYS_PER_BLOCK = 1 << 15                            # ... where the hits' light is per hit (_rays_per_block)
BELOW_SURFACE = 1e-4                                       # r.n_geo below this is bent to it (see module doc)

# The six faces: (forward, up hint).  The frame of each face is read back from the
# camera core.Camera.look_at builds, so the lookup uses exactly the renders' axes.
FACES = (("+x", (1, 0, 0), (0, 0, 1)), ("-x", (-1, 0, 0), (0, 0, 1)),
         ("+y", (0, 1, 0), (0, 0, 1)), ("-y", (0, -1, 0), (0, 0, 1)),
         ("+z", (0, 0, 1), (0, 1, 0)), ("-z", (0, 0, -1), (0, 1, 0)))


def reflection_kind(material):
    """A material's ``reflection`` ("environment" when the material has no such field)."""
    return getattr(material, "reflection", "environment")


def read_options(options):
    """The reflection options, validated, defaults filled in: ``cube_map_resolution`` (int, texels a side).

    Raises SceneError naming an unknown key or a bad value.
    """
    out = {"cube_map_resolution": DEFAULT_CUBE_MAP_RESOLUTION}
    for key, value in dict(options or {}).items():
        if key not in out:
            raise SceneError(f"reflection_options: unknown option {key!r}; the options are {', '.join(out)}")
        lo, hi = CUBE_MAP_RESOLUTION_RANGE
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not lo <= value <= hi:
            raise SceneError(f"reflection_options: cube_map_resolution must be an integer in [{lo}, {hi}] "
                             f"(texels per face side), got {value!r}")
        out[key] = int(value)
    return out


# --------------------------------------------------------------------------
# the cube map
# --------------------------------------------------------------------------

def face_cameras(centre, resolution, near, far):
    """The six cameras of a cube map at ``centre``: (R + 2)^2 pixels each, one texel of border.

    A face proper covers 90 degrees with R x R texels; its camera sees one
    texel further on every side (tan(fov / 2) = (R + 2) / R), so that the
    interior R x R pixels are exactly the face's texels and the border
    holds the neighbouring faces' directions: a bilinear lookup never
    leaves its face, and across a seam both faces interpolate rendered
    samples of the same neighbourhood (:meth:`CubeMap.radiance`).
    """
    r = int(resolution)
    fov = 2.0 * math.degrees(math.atan((r + 2) / r))
    return [Camera.look_at(centre, np.asarray(centre, dtype=np.float64) + np.asarray(f, dtype=np.float64), up=u,
                           fov_deg=fov, width=r + 2, height=r + 2, near=near, far=far)
            for _, f, u in FACES]


CUBE_LEVEL_STEP = 8        # a cube map's pre-filtered levels: every 8th of core.envmap's ladder (see below)


# Parameters of the narrowest lobe a Material takes: core.envmap.level_of gives the ladder's top level.
_NARROWEST = SimpleNamespace(shininess=np.array([EXPONENT_LIMIT]), roughness=np.array([ROUGHNESS_RANGE[0]]))


class CubeMap:
    """A cube map: the radiance seen from ``centre`` on six faces (slide 98).

    Parameters
    ----------
    faces : (6, R + 2, R + 2, 3) float32, linear RGB, each face with a border
        of one texel (:func:`face_cameras`), row 0 at the top of the face's
        image, in the order of :data:`FACES` (+x, -x, +y, -y, +z, -z)
    frames : (6, 3, 3) float64, per face its camera's right, up and forward
        unit vectors (rows)
    centre : (3,) float64, where the faces were rendered from

    A direction d picks the face of its largest |component| (the sign says
    which of the two); on it, x = d.right / d.forward and
    y = d.up / d.forward in [-1, 1] are the coordinates of the image plane
    at distance 1, texel centres at x_j = (2 j + 1 - R) / R.
    """

    def __init__(self, faces, frames, centre):
        faces = np.asarray(faces, dtype=np.float32)
        if faces.ndim != 4 or faces.shape[0] != 6 or faces.shape[1] != faces.shape[2] or faces.shape[3] != 3 \
                or faces.shape[1] < 3:
            raise ValueError(f"CubeMap.faces: expected (6, R + 2, R + 2, 3) with R >= 1, got {faces.shape}")
        self.faces = faces
        self.frames = np.asarray(frames, dtype=np.float64)
        self.centre = np.asarray(centre, dtype=np.float64)
        self.resolution = faces.shape[1] - 2

    @classmethod
    def from_cameras(cls, faces, cameras, centre):
        """A cube map of rendered ``faces`` (6, R + 2, R + 2, 3) and the ``cameras`` they were rendered with."""
        frames = np.stack([np.stack([c.world_from_camera[:3, 0], c.world_from_camera[:3, 1],
                                     -c.world_from_camera[:3, 2]]) for c in cameras])
        return cls(faces, frames, centre)

    def face_of(self, directions):
        """(face (K,) int64, x (K,), y (K,)): the face each direction (3, K) hits and where on it."""
        d = np.asarray(directions, dtype=np.float64)
        a = np.abs(d)
        major = np.argmax(a, axis=0)                               # 0, 1, 2: x, y, z
        sign = np.take_along_axis(d, major[None], axis=0)[0]
        face = 2 * major + (sign < 0)
        fr = np.take(self.frames.reshape(6, 9), face, axis=0).T    # (9, K): right, up, forward rows
        fwd = fr[6] * d[0] + fr[7] * d[1] + fr[8] * d[2]           # = |d_major| > 0
        inv = 1.0 / np.maximum(fwd, 1e-300)
        x = (fr[0] * d[0] + fr[1] * d[1] + fr[2] * d[2]) * inv
        y = (fr[3] * d[0] + fr[4] * d[1] + fr[5] * d[2]) * inv
        return face, x, y

    def radiance(self, directions):
        """The radiance (3, K) float64 seen from the centre along unit ``directions`` (3, K).

        Bilinear within the face the direction hits.  Seams: the texel
        coordinates of a direction on its face lie in [0.5, R + 0.5] of the
        bordered face (the border texels at 0 and R + 1 were rendered in the
        neighbours' directions), so the four texels of every lookup exist on
        that face and the interpolation runs continuously over the edge into
        the border.  Two faces meeting at a seam agree there up to the
        difference of their own rendered samples (a fraction of a texel's
        detail), with no clamp-to-edge step; at the corners, where three
        faces meet, the same holds.
        """
        face, x, y = self.face_of(directions)
        n = self.resolution
        size = n + 2
        col = (x + 1.0) * (0.5 * n) + 0.5              # bordered texel coordinates: centres at j + 0.5 - 0.5
        row = (1.0 - y) * (0.5 * n) + 0.5
        c0 = np.clip(np.floor(col), 0, n).astype(np.int64)
        r0 = np.clip(np.floor(row), 0, n).astype(np.int64)
        fx = np.clip(col - c0, 0.0, 1.0)
        fy = np.clip(row - r0, 0.0, 1.0)
        flat = self.faces.reshape(-1, 3)
        base = face * (size * size) + r0 * size + c0
        out = (np.take(flat, base, axis=0).T * ((1.0 - fx) * (1.0 - fy))
               + np.take(flat, base + 1, axis=0).T * (fx * (1.0 - fy))
               + np.take(flat, base + size, axis=0).T * ((1.0 - fx) * fy)
               + np.take(flat, base + size + 1, axis=0).T * (fx * fy))
        return out

    @property
    def uniform(self):
        """The radiance (3,) float64 when every texel holds it (a cube map that sees nothing but a
        uniform environment, or nothing at all), else None."""
        if not hasattr(self, "_uniform"):
            flat = self.faces.reshape(-1, 3)
            lo, hi = flat.min(axis=0), flat.max(axis=0)
            self._uniform = lo.astype(np.float64) if np.array_equal(lo, hi) else None
        return self._uniform

    def lobe_width(self, model, level):
        """A lobe's angular width (radians, about its RMS angle) at ``level`` (:func:`core.envmap.level_of`)."""
        p = envmap.level_parameter(model, np.asarray(level, dtype=np.float64))
        if model == "phong":
            return 1.0 / np.sqrt(p + 1.0)
        if model == "blinn_phong":
            return 2.0 / np.sqrt(p + 1.0)           # its half vector halves the angle: Phong with s / 4
        return 2.0 * p                              # Beckmann's m is the facets' RMS slope; r turns twice

    def as_environment(self):
        """The cube map resampled onto an R x R / 2 latitude-longitude :class:`core.Environment` (made
        once): about a cube texel's angle per texel at the faces' edges, two at their centres; the
        lobes it is pre-filtered for are wider than 1.5 cube texels."""
        if getattr(self, "_environment", None) is None:
            h = max(8, self.resolution // 2)
            d = texel_directions(h, 2 * h).reshape(3, -1)
            image = self.radiance(d).T.reshape(h, 2 * h, 3)
            self._environment = Environment(image=np.maximum(image, 0.0), name="cube map")
        return self._environment

    def prefiltered_radiance(self, model, level, directions, distribution="beckmann", points=None):
        """The cube map pre-filtered by the model's lobe at ``level`` along ``directions`` (3, K), (3, K).

        The source contract of :func:`core.envmap.environment_specular`.  A
        lobe narrower than 1.5 texels of a face (2 / R radians each at a
        face's centre) is the cube map itself (:meth:`radiance`); a wider
        one is the environment module's exact pre-filtering of the cube map
        resampled to latitude-longitude (:meth:`as_environment`; cached by
        its content there, so once per cube map and level), on every
        :data:`CUBE_LEVEL_STEP`-th level of its ladder, blended linearly
        between them (a new cube map's levels are computed cold).
        """
        d = np.asarray(directions, dtype=np.float64)
        k = d.shape[1]
        if self.uniform is not None:           # every lobe of a uniform map gives its value (e.g. black)
            return np.repeat(self.uniform[:, None], k, axis=1)
        level = np.broadcast_to(np.asarray(level, dtype=np.float64), (k,))
        sharp = self.lobe_width(model, level) < 1.5 * (2.0 / self.resolution)
        if sharp.all():
            return self.radiance(d)
        out = np.empty((3, k))
        wide = np.flatnonzero(~sharp)
        # A cube map is new with every render, so its levels are computed cold: the levels asked
        # for (spread by the view, core.envmap.view_narrowing) are blended from a coarser ladder,
        # every CUBE_LEVEL_STEP-th level, to compute a few maps instead of dozens.
        t = level[wide] / CUBE_LEVEL_STEP
        lo = np.floor(t)
        frac = (t - lo)[None, :]
        env = self.as_environment()
        top = float(envmap.level_of(model, _NARROWEST)[0])
        below = envmap.prefiltered_radiance(env, model, np.minimum(lo * CUBE_LEVEL_STEP, top), d[:, wide],
                                            distribution)
        above = envmap.prefiltered_radiance(env, model, np.minimum((lo + 1) * CUBE_LEVEL_STEP, top), d[:, wide],
                                            distribution)
        out[:, wide] = below * (1.0 - frac) + above * frac
        narrow = np.flatnonzero(sharp)
        if len(narrow):
            out[:, narrow] = self.radiance(d[:, narrow])
        return out

    def __repr__(self):
        return f"CubeMap(6 x {self.resolution}^2 at {np.round(self.centre, 4).tolist()})"


def object_centre(geometry, meshes):
    """The centre of the world-space bounding box of the meshes ``meshes`` (indices), (3,) float64."""
    parts = [geometry.positions[a:b] for i in meshes for a, b in [geometry.vertex_ranges[i]] if b > a]
    if not parts:
        raise SceneError(f"reflection: mesh(es) {list(meshes)} have no vertices; a cube map needs a centre")
    pts = np.concatenate(parts)
    return 0.5 * (pts.min(axis=0) + pts.max(axis=0))


def _near_far(geometry, centre):
    """A near and far plane for faces at ``centre`` that hold the whole scene."""
    lo, hi = geometry.bounds
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    reach = float(np.max(np.linalg.norm(corners - centre, axis=1)))
    far = 1.01 * max(reach, 1e-9) * math.sqrt(3.0) + 1e-9     # a face's corner ray is sqrt(3) x its depth
    return max(1e-6 * geometry.scale, 1e-9 * far), far


CULL_RELATIVE = 1e-9     # face_triangles' margins: relative to a vertex's coordinates ...
CULL_ABSOLUTE = 1e-12    # ... and to the scene's extent from the origin (both far above float64 rounding)


def _along(d, axis):
    """d . axis for coordinate rows ``d`` (three (V,)): one row (or its negative) where ``axis`` is a
    signed coordinate axis (a cube face's frame, exactly), else the dot product."""
    nonzero = np.flatnonzero(axis)
    if len(nonzero) == 1 and abs(axis[nonzero[0]]) == 1.0:
        k = int(nonzero[0])
        return d[k] if axis[k] > 0 else -d[k]
    return d[0] * axis[0] + d[1] * axis[1] + d[2] * axis[2]


def face_triangles(geometry, valid, cameras):
    """Per camera (perspective), the ascending global indices of the ``valid`` (F,) triangles that may
    cover one of its samples: the others lie wholly outside one of its four side planes or in front
    of its near plane (all three corners), so they draw no fragment.

    Every vertex is compared with every camera's five planes in one pass
    (the faces of a cube map share the vertices' offsets from their eye): a
    corner counts as outside a plane only when it is beyond it by a margin
    of CULL_RELATIVE of the largest offset plus CULL_ABSOLUTE of the
    scene's extent from the origin, far more than the rounding of its clip
    coordinates, while a sample's ray lies half a pixel inside the side
    planes.  So a triangle left out covers no sample of the rasterizer's,
    snapped and clipped, and the z-buffer of the others is the full one
    (:func:`core.visibility.camera_pass`'s ``subset``).
    """
    if len(cameras) * 5 > 32:
        raise ValueError(f"face_triangles: at most 6 cameras per call, got {len(cameras)}")
    lo, hi = geometry.bounds
    extent = float(max(np.max(np.abs(lo)), np.max(np.abs(hi)), *(np.max(np.abs(c.eye)) for c in cameras)))
    codes = np.zeros(len(geometry.positions), dtype=np.uint32)
    offsets = {}
    for i, cam in enumerate(cameras):
        if cam.projection != "perspective":
            raise ValueError("face_triangles: perspective cameras only")
        key = tuple(float(x) for x in cam.eye)
        if key not in offsets:
            d = [geometry.positions[:, k] - cam.eye[k] for k in range(3)]
            offsets[key] = d, float(sum(np.max(np.abs(x), initial=0.0) for x in d))
        d, size = offsets[key]
        r = cam.world_from_camera[:3, :3]
        u, v, f = _along(d, r[:, 0]), _along(d, r[:, 1]), _along(d, -r[:, 2])
        t = math.tan(math.radians(cam.fov_deg) / 2.0)
        margin = CULL_RELATIVE * (1.0 + 2.0 * t * max(cam.aspect, 1.0)) * size + CULL_ABSOLUTE * extent
        reach_v = t * f + margin                               # beyond the side plane: |v| > t f + margin
        reach_u = reach_v if cam.aspect == 1.0 else t * cam.aspect * f + margin
        tests = (u > reach_u, u < -reach_u, v > reach_v, v < -reach_v,
                 f < cam.near * (1.0 - CULL_RELATIVE) - margin)
        for j, out in enumerate(tests):
            codes |= out.view(np.uint8).astype(np.uint32) << np.uint32(5 * i + j)
    tri = geometry.triangles
    common = np.take(codes, tri[:, 0])
    common &= np.take(codes, tri[:, 1])
    common &= np.take(codes, tri[:, 2])
    return [np.flatnonzero(valid & ((common & np.uint32(31 << (5 * i))) == 0)) for i in range(len(cameras))]


class CubeViews:
    """The six face renderers of a cube map (:func:`cube_views`), a sequence of them in :data:`FACES`
    order, with what :func:`render_cube_map` needs besides: ``centre`` (3,) float64, where the faces
    are rendered from, and ``face_progress``, per face a callable(fraction, message) reporting in that
    face's part of the six."""

    def __init__(self, views, centre, face_progress):
        if len(views) != 6 or len(face_progress) != 6:
            raise ValueError(f"CubeViews: six views and six progress callables, got {len(views)} and "
                             f"{len(face_progress)}")
        self.views = tuple(views)
        self.centre = np.asarray(centre, dtype=np.float64)
        self.face_progress = tuple(face_progress)

    def __len__(self):
        return len(self.views)

    def __getitem__(self, i):
        return self.views[i]

    def __iter__(self):
        return iter(self.views)


def cube_views(renderer, meshes, resolution, progress=None, cull=True):
    """The six face renderers of the meshes' cube map (:meth:`core.Renderer.view`), a :class:`CubeViews`.

    A renderer keeps them (:meth:`core.Renderer.cube_map`), so that the
    variants of a comparison grid share each face's camera pass and
    shadows and differ only in shading.  ``progress(fraction, message)``
    (optional; may raise core.Cancelled) is called within each face's
    renders, the fraction over the six faces.  ``cull``: each face's camera
    pass draws only the triangles that reach its frustum
    (:func:`face_triangles`; a 90 degree face sees about a sixth of the
    scene); False draws every triangle, the reference the culled faces
    equal to the bit.
    """
    geometry = renderer.base_geometry
    centre = object_centre(geometry, meshes)
    near, far = _near_far(geometry, centre)
    views, reports = [], []
    hidden = without_hidden(geometry, meshes)       # one copy for the six faces (Renderer.surface reads it)
    cameras = face_cameras(centre, resolution, near, far)
    culled = face_triangles(hidden, hidden.valid, cameras) if cull else [None] * 6
    for i, cam in enumerate(cameras):
        def face(f, m, i=i):
            # Faces rendered side by side (render_cube_map) report from the caller's thread only.
            if progress is not None and not thread_pool.in_worker():
                progress((i + f) / 6.0, f"reflections: cube map face {FACES[i][0]}")
        views.append(renderer.view(cam, hidden=meshes, progress=face, without_hidden=(geometry, hidden),
                                   subset=culled[i]))
        reports.append(face)
    return CubeViews(views, centre, reports)


def render_cube_map(renderer, meshes, resolution, lighting="phong", shading="phong", shadows="none",
                    interpolation="perspective", normal_weighting="area", distribution="beckmann", progress=None,
                    views=None):
    """The reflection cube map of the meshes ``meshes`` (indices into ``Scene.meshes``), a :class:`CubeMap`.

    ``renderer`` is the main view's :class:`core.Renderer`; each face is a
    render of a :meth:`core.Renderer.view` (:func:`cube_views`, or
    ``views``, a :class:`CubeViews` of six: the same geometry and Embree scene, the meshes
    hidden from its camera but casting shadows) with the main view's
    lighting model, shading mode and shadow technique.  Where a face sees
    nothing it shows the environment (also when the environment is hidden
    from the camera, Film > Transparent: reflections still see the world,
    as in Blender), else black.  ``progress`` as for :func:`cube_views`.
    """
    geometry = renderer.base_geometry
    views = cube_views(renderer, meshes, resolution, progress) if views is None else views
    env = renderer.scene.environment
    if shadows == "raytraced" and raytrace.resolve_backend(
            geometry, renderer.shadow_options.get("raytrace_backend", "auto")) == "embree":
        renderer.shadow_state().embree()        # built once here; every face's view shares it
    if shadows == "raytraced":
        renderer.triangle_magnitude()           # the shadow rays' offsets: built once here, before the threads
    faces = np.empty((6, resolution + 2, resolution + 2, 3), dtype=np.float32)

    def render_face(i):
        view = views[i]
        cam = view.camera
        res = view.render(lighting, shading, shadows, interpolation, normal_weighting, distribution)
        color = res.color
        if env is not None and not env.visible_to_camera:
            empty = np.flatnonzero(res.alpha.reshape(-1) < 1.0)
            if len(empty):
                from_env = env.radiance(_pixel_directions(cam, empty)).T * (1.0 - res.alpha.reshape(-1)[empty, None])
                color = color.reshape(-1, 3).copy()
                color[empty] += from_env.astype(np.float32)
                color = color.reshape(res.color.shape)
        faces[i] = color

    # The six faces side by side on the renderer's threads where a face's work is its own (its camera
    # pass, its shading; the ray-traced shadows' Embree scene built above): each face then runs one
    # thread's worth of NumPy from end to end, which keeps both cores busy where a single face's own
    # threads leave them idle (its clip set-up, its resolve).  Shadow maps and the camera-space
    # techniques build shared state lazily, so their faces run one after the other.
    parallel = shadows in ("none", "raytraced") and renderer.threads > 1
    if parallel:
        thread_pool.parallel_map(render_face, range(6), renderer.threads,
                                 lambda f, _: views.face_progress[int(round(f * 6))](0.0, None))
    else:
        for i in range(6):                 # six renders, each vectorized
            render_face(i)
    return CubeMap.from_cameras(faces, [v.camera for v in views], views.centre)


def _pixel_directions(camera, index):
    from_camera = camera.world_from_camera[:3, :3]
    t = math.tan(math.radians(camera.fov_deg) / 2.0)
    row, col = np.divmod(np.asarray(index, dtype=np.int64), camera.width)
    x = ((col + 0.5) * (2.0 / camera.width) - 1.0) * t * camera.aspect
    y = (1.0 - (row + 0.5) * (2.0 / camera.height)) * t
    d = from_camera[:, 0:1] * x + from_camera[:, 1:2] * y - from_camera[:, 2:3]
    return d / np.linalg.norm(d, axis=0)


# --------------------------------------------------------------------------
# reflection vectors and the weight of the reflected light
# --------------------------------------------------------------------------

def reflection_vectors(normals, view_dirs, normal_geo=None):
    """r = 2 (n.v) n - v (3, K) float64 of unit shading normals and view directions (3, K).

    With ``normal_geo`` (3, K) (unit, facing the viewer): where r.n_geo <
    :data:`BELOW_SURFACE`, r is moved along n_geo up to that and normalized
    (module docstring: a reflected ray never enters its own surface).
    """
    # float32 normals promote to float64 in each product (exactly, as a conversion would): no copy.
    n = normals if np.asarray(normals).dtype in (np.float32, np.float64) else np.asarray(normals, dtype=np.float64)
    v = np.asarray(view_dirs, dtype=np.float64)
    nv = n[0] * v[0] + n[1] * v[1] + n[2] * v[2]
    r = (2.0 * nv) * n                   # 2 (n.v) n - v, the subtraction in place
    r -= v
    if normal_geo is not None:
        g = np.asarray(normal_geo, dtype=np.float64)
        rg = r[0] * g[0] + r[1] * g[1] + r[2] * g[2]
        low = rg < BELOW_SURFACE
        if np.any(low):
            r[:, low] += (BELOW_SURFACE - rg[low]) * g[:, low]
            r[:, low] /= np.linalg.norm(r[:, low], axis=0)
    return r


# --------------------------------------------------------------------------
# ray-traced mirrors
# --------------------------------------------------------------------------

def hit_technique(technique):
    """The shadow technique of a mirror's hits for the main view's ``technique`` (module docstring)."""
    return technique if technique in ("none", "raytraced", "shadow_map") else "raytraced"


def first_hit(occluders, geometry, origins, directions):
    """The nearest triangle each ray hits: (tri (K,) int64 global, -1 where it escapes; bary (3, K) float64).

    ``occluders``: the render's :class:`core.shadows.raytrace.EmbreeScene`
    (its :meth:`~core.shadows.raytrace.EmbreeScene.first_hit` with the
    barycentrics, the camera pass's query) or a :class:`~core.shadows.raytrace.NumpyOccluders`
    (the slow twin, :func:`core.shadows.cutout.nearest_hits`).  origins, directions : (3, K)
    float64 rows (unit directions, origins already offset).
    """
    k = origins.shape[1]
    tri = np.full(k, -1, dtype=np.int64)
    bary = np.zeros((3, k))
    every = bool(geometry.valid.all())          # every triangle is an occluder: its index is its own
    valid = None if every else np.flatnonzero(geometry.valid)
    if k == 0 or (valid is not None and len(valid) == 0) or len(geometry.valid) == 0:
        return tri, bary
    if isinstance(occluders, raytrace.EmbreeScene):
        index, u, v = occluders.first_hit(raytrace.to_float32(origins.T), raytrace.to_float32(directions.T),
                                          barycentrics=True, out=tri)
        if not every:
            np.copyto(tri, np.take(valid, index, mode="clip"), where=index >= 0)
    else:
        _, _, j, u, v = nearest_hits(occluders.corners, raytrace._rounded(origins.T),
                                     raytrace._rounded(directions.T))
        tri[j >= 0] = j[j >= 0] if every else valid[j[j >= 0]]
    miss = tri < 0
    bary[1] = u
    bary[2] = v
    np.subtract(1.0, bary[1], out=bary[0])      # 1 - u - v, in place
    bary[0] -= bary[2]
    np.maximum(bary, 0.0, out=bary)             # clipped to [0, 1] (np.clip's values, in place)
    np.minimum(bary, 1.0, out=bary)
    if miss.any():
        for row in bary:                 # per row: a masked copy along the second axis is slower
            np.copyto(row, 0.0, where=miss)
    return tri, bary


def hit_surface(geometry, tri, bary, origins, directions):
    """A :class:`core.visibility.Surface` of ray hits (what the shading and shadow passes read).

    tri : (K,) int64 hit triangles; bary : (3, K); origins, directions :
    (3, K).  The position is the barycentric point of the triangle (on it,
    in float64), the view direction -d, ``back`` where the ray meets the
    triangle's back side.
    """
    corners = np.take(geometry.positions, np.take(geometry.triangles, tri, axis=0), axis=0)   # (K, 3 corners, 3)
    # (3, K) in C order: einsum would hand back the transpose of a (K, 3) array, and every row operation of
    # the shading (its light vectors, per coordinate) would then stride through memory, several times slower.
    position = np.empty((3, len(tri)))
    np.einsum("kcj,ck->jk", corners, bary, out=position)
    k = len(tri)
    fn = np.take(geometry.face_normal, tri, axis=0).T
    back = fn[0] * directions[0] + fn[1] * directions[1] + fn[2] * directions[2] > 0
    dist = np.linalg.norm(position - origins, axis=0)
    surface = Surface(width=max(k, 1), height=1, index=np.arange(k), tri=tri, bary=bary, position=position,
                      distance=dist, view_dir=-np.asarray(directions, dtype=np.float64), back=back,
                      face_normal=geometry.face_normal, zbuffer=None, tri_buffer=None, clip_from_world=None,
                      camera=None)
    # A ray's hit has no screen footprint (no ray differentials here): textures are read at their
    # finest level (the UV derivatives the texture lookups would take from the camera pass are 0).
    surface._uv_derivatives = (np.zeros((2, k)), np.zeros((2, k)))
    return surface


def shade_hits(renderer, surface, lighting, shadows, normal_weighting="area", distribution="beckmann"):
    """Local lighting (3, K) float32 at the hits ``surface`` (:func:`hit_surface`): per-sample (Phong)
    shading with the shadow technique :func:`hit_technique` of ``shadows`` (one bounce: reflective
    materials there reflect the environment)."""
    scene = renderer.scene
    geometry = renderer.geometry(normal_weighting)
    k = surface.count
    technique = hit_technique(shadows)
    if technique == "none" or not scene.lights:
        shadow = np.ones((len(scene.lights), k), dtype=np.float32)
    else:
        # A state of its own (the hits' reach test) over the render's builds (its Embree scene, topology).
        state = shadow_techniques.ShadowState(scene, renderer.base_geometry, surface, renderer.timings,
                                              builds=renderer.shadow_state().builds)
        shadow = shadow_techniques.compute(technique, scene, renderer.base_geometry, surface,
                                           renderer.shadow_options, state=state)
    normals = shading_modes.sample_normals("phong", geometry, surface, surface.bary)
    params = shading_modes.sample_params(scene, geometry, surface)
    color = shading_modes.shade("phong", lighting, scene, geometry, surface, surface.bary, shadow,
                                distribution=distribution, normals=normals, params=params)
    if scene.depth_cue is not None:      # fogged by the ray's length, as a camera sees at that distance
        color = apply_depth_cue(color, scene.depth_cue, surface.distance).astype(np.float32)
    return color


def _occluders(renderer):
    """What the mirror rays are traced against: the render's Embree scene (built here, once, before any
    thread asks for it) or the NumPy twin."""
    geometry = renderer.base_geometry
    backend = raytrace.resolve_backend(geometry, renderer.shadow_options.get("raytrace_backend", "auto"))
    return renderer.shadow_state().embree() if backend == "embree" else raytrace.NumpyOccluders(geometry)


def _rays_per_block(shadows):
    """Mirror rays per block: small blocks (their temporaries stay in the cache, the blocks run on the
    renderer's threads) where every hit's light depends on that hit alone; :data:`RAYS_PER_CHUNK` where
    the hits' shadow maps are fitted to the hits of a block (the same maps as ever)."""
    return RAYS_PER_CHUNK if hit_technique(shadows) == "shadow_map" else MIRROR_RAYS_PER_BLOCK


def _trace_block(renderer, occluders, points, normal_geo, magnitude, directions, lighting, shadows,
                 normal_weighting, distribution, out):
    """:func:`trace_mirror` of one block of rays, written into ``out`` (3, K) (float32 or float64: the
    hits' float32 light and the environment's float64 radiance as that dtype holds them); returns it."""
    scene = renderer.scene
    geometry = renderer.base_geometry
    eps = raytrace.ray_offset(points, normal_geo, magnitude)
    origins = points + normal_geo * eps
    hit_tri, bary = first_hit(occluders, geometry, origins, directions)
    hit = np.flatnonzero(hit_tri >= 0)
    if len(hit) == len(hit_tri):         # every ray hits: no gathers
        surf = hit_surface(geometry, hit_tri, bary, origins, directions)
        out[...] = shade_hits(renderer, surf, lighting, shadows, normal_weighting, distribution)
        return out
    # The escaping rays see the environment (black without one).  A uniform one fills the block, and
    # the hits are written over it: no index of the misses (most of a mirror's rays, often).
    env = scene.environment
    if env is None:
        out[...] = 0.0
    elif env.is_uniform:                  # the same radiance along every ray (core.Environment.radiance)
        light = env.color * env.strength
        for c in range(3):
            out[c].fill(light[c])
    else:
        miss = np.flatnonzero(hit_tri < 0)
        light = env.radiance(np.take(directions, miss, axis=1))
        for c in range(3):
            out[c][miss] = light[c]
    # Gathers and scatters of the (3, K) rows per row or with np.take: NumPy's fancy indexing along
    # the second axis is several times slower (the same values either way).
    if len(hit):
        surf = hit_surface(geometry, np.take(hit_tri, hit), np.take(bary, hit, axis=1),
                           np.take(origins, hit, axis=1), np.take(directions, hit, axis=1))
        shaded = shade_hits(renderer, surf, lighting, shadows, normal_weighting, distribution)
        for c in range(3):
            out[c][hit] = shaded[c]
    return out


def _blocks(k, size):
    return [slice(a, min(a + size, k)) for a in range(0, k, size)]


def trace_mirror(renderer, points, normal_geo, tri, directions, lighting="phong", shadows="none",
                 normal_weighting="area", distribution="beckmann", progress=None):
    """The radiance (3, K) float64 arriving at ``points`` along ``directions`` (slide 15's E S D L).

    points, normal_geo, directions : (3, K) float64 rows (the reflective
    samples, their geometric normals facing the viewer and their reflection
    vectors); tri : (K,) int64, their triangles (for the origin offset).
    The origin is pushed off the surface along n_geo by the hit point's own
    floating-point error bound, as the shadow rays' (:func:`core.shadows.raytrace.ray_offset`);
    hits are shaded by :func:`shade_hits`, escaping rays see the environment
    (black without one).  Rays run in blocks (:func:`_rays_per_block`) on the
    renderer's threads; ``progress(fraction, message)`` (optional; may raise
    core.Cancelled) is called before each.
    """
    k = points.shape[1]
    out = np.zeros((3, k))
    occluders = _occluders(renderer)
    magnitude = np.take(renderer.triangle_magnitude(), tri)

    def block(sl):
        _trace_block(renderer, occluders, points[:, sl], normal_geo[:, sl], magnitude[sl], directions[:, sl],
                     lighting, shadows, normal_weighting, distribution, out[:, sl])

    blocks = _blocks(k, _rays_per_block(shadows))
    threads = 1 if hit_technique(shadows) == "shadow_map" else renderer.threads
    thread_pool.parallel_map(block, blocks, threads,
                             None if progress is None else lambda f, _: progress(f, "reflections: mirror rays"))
    return out


# --------------------------------------------------------------------------
# the pass the renderer calls
# --------------------------------------------------------------------------

class _NoLight:
    """A source that sends nothing: shading leaves a cube-map or mirror material's specular term to
    :func:`add_reflections` (its diffuse light from the environment stays in shading).
    ``added_elsewhere`` lets shading skip the hook for it altogether."""

    added_elsewhere = True

    def radiance(self, directions):
        return np.zeros((3, np.shape(directions)[1]))


NO_LIGHT = _NoLight()


def reflective_meshes(scene, kinds=REFLECTING):
    """Indices of the meshes that use a material whose ``reflection`` is one of ``kinds``."""
    wanted = {i for i, m in enumerate(scene.materials) if reflection_kind(m) in kinds}
    return [i for i, mesh in enumerate(scene.meshes)
            if len(mesh.triangles) and wanted.intersection(np.unique(mesh.material_ids).tolist())]


def reflection_sources(scene):
    """The ``reflection_sources`` of :func:`core.shading.shade` for the main view: :data:`NO_LIGHT` for
    every "cube_map" and "mirror" material (their specular light is :func:`add_reflections`'), or None."""
    out = {i: NO_LIGHT for i, m in enumerate(scene.materials) if reflection_kind(m) in REFLECTING}
    return out or None


def _reflective_samples(renderer):
    """(samples (M,) int64 among the covered samples, kind (M,) int8: the index into :data:`REFLECTING`
    of each one's material's kind) of "cube_map" and "mirror" materials, or None when there are none
    (small integer codes per sample, the kinds' names per material)."""
    scene = renderer.scene
    code = np.array([REFLECTING.index(reflection_kind(m)) + 1 if reflection_kind(m) in REFLECTING else 0
                     for m in scene.materials] or [0], dtype=np.int8)
    if not code.any():
        return None
    surf = renderer.surface()
    per_sample = np.take(code, np.take(renderer.base_geometry.material_id, surf.tri))
    samples = np.flatnonzero(per_sample)
    if not len(samples):
        return None
    kind = per_sample if len(samples) == len(per_sample) else np.take(per_sample, samples)
    return samples, kind - 1


def mirror_light(renderer, samples, normals, lighting="phong", shadows="none", normal_weighting="area",
                 distribution="beckmann", progress=None):
    """The radiance (3, M) float64 arriving along r at the covered samples ``samples`` (M,) (traced).

    r from the shading ``normals`` (3, K) of all covered samples, bent above
    the geometric surface (:func:`reflection_vectors`).
    """
    surf = renderer.surface()
    every = len(samples) == surf.count           # all covered samples reflect: views, no gathers

    def pick(a):
        return a if every else np.take(a, samples, axis=1)
    n_geo = pick(surf.normal_geo)
    r = reflection_vectors(pick(normals), pick(surf.view_dir), n_geo)
    return trace_mirror(renderer, pick(surf.position), n_geo, surf.tri[samples], r, lighting, shadows,
                        normal_weighting, distribution, progress)


def _add_mirrors(renderer, color, samples, normals, lighting, shadows, normal_weighting, distribution, progress):
    """``color`` (3, K) += the mirror light of the covered ``samples`` (M,) (:func:`mirror_light`, through
    the shared hook :func:`core.envmap.environment_specular`), a block of rays at a time on the
    renderer's threads: r, the traced radiance and the specular term of each block together, so that
    no (3, M) array of them is ever held (each block writes its own samples of ``color``)."""
    surf = renderer.surface()
    params = renderer.material_params()
    occluders = _occluders(renderer)
    magnitude = renderer.triangle_magnitude()
    every = len(samples) == surf.count           # all covered samples reflect: slices, no gathers
    m = len(samples)
    # The traced light in the dtype environment_specular computes in (that of the normals): it would
    # convert a float64 light to it, the same values.
    dtype = normals.dtype if normals.dtype in (np.float32, np.float64) else np.dtype(np.float64)

    def block(sl):
        at = sl if every else samples[sl]

        def pick(a):
            return a[:, at] if every else np.take(a, at, axis=1)
        n_geo, p, v, n = pick(surf.normal_geo), pick(surf.position), pick(surf.view_dir), pick(normals)
        r = reflection_vectors(n, v, n_geo)
        light = _trace_block(renderer, occluders, p, n_geo, np.take(magnitude, surf.tri[at]), r, lighting, shadows,
                             normal_weighting, distribution, np.empty(r.shape, dtype=dtype))
        sub = params.take(at)
        color[:, at] += envmap.environment_specular(lighting, sub, n, v, light, distribution, p)

    threads = 1 if hit_technique(shadows) == "shadow_map" else renderer.threads
    thread_pool.parallel_map(block, _blocks(m, _rays_per_block(shadows)), threads,
                             None if progress is None else lambda f, _: progress(f, "reflections: mirror rays"))


def add_reflections(renderer, color, normals, lighting, shading, shadows, interpolation="perspective",
                    normal_weighting="area", distribution="beckmann", progress=None):
    """``color`` (3, K) float32 with the specular light of "cube_map" and "mirror" materials added, in place
    (the renderer hands its own shading result; another dtype is converted first).

    The light is the shared hook's (:func:`core.envmap.environment_specular`:
    alpha_sp A(n.v) P(r), the lobe's energy A as for environment mapping),
    with P the traced radiance for a mirror and the object's cube map for a
    cube map (pre-filtered by the lobe, :meth:`CubeMap.prefiltered_radiance`),
    per covered sample in every shading mode: a traced ray or a cube map of
    the neighbourhood looked up per vertex and interpolated would blur what
    it reflects beyond recognition (the fixed-function pipeline's cube-map
    texture coordinates are per vertex, its lookups per fragment).  The
    same array, unchanged, when there is nothing to add.  ``progress(fraction, message)``
    (optional; may raise core.Cancelled): called per chunk of mirror rays
    (the cube maps' faces report through the renderer's own progress).
    """
    found = _reflective_samples(renderer)
    if found is None:
        return color
    samples, kind = found
    surf = renderer.surface()
    geometry = renderer.base_geometry
    params = renderer.material_params()
    color = np.asarray(color, dtype=np.float32)        # added to in place (the renderer's own shading result)

    def add(idx, source):
        whole = len(idx) == surf.count
        sub = params if whole else params.take(idx)
        n = normals if whole else np.take(normals, idx, axis=1)
        v = surf.view_dir if whole else np.take(surf.view_dir, idx, axis=1)
        p = surf.position if whole else np.take(surf.position, idx, axis=1)
        light = envmap.environment_specular(lighting, sub, n, v, source, distribution, p)
        if whole:
            color[...] += light
        else:
            color[:, idx] += light

    is_mirror = kind == REFLECTING.index("mirror")
    if is_mirror.all() or not is_mirror.any():     # one kind for all the samples: no gathers
        mirror, cube = (samples, samples[:0]) if is_mirror[0] else (samples[:0], samples)
    else:
        mirror, cube = samples[is_mirror], samples[~is_mirror]
    mesh = np.take(geometry.mesh_id, surf.tri[cube])
    objects = np.unique(mesh)
    parts = int(len(mirror) > 0) + len(objects)         # equal parts of the progress: the mirrors, each cube map
    if len(mirror):
        with renderer.timings.stage("reflections: mirror"):
            within = None if progress is None else (lambda f, m: progress(f / parts, m))
            _add_mirrors(renderer, color, mirror, normals, lighting, shadows, normal_weighting, distribution,
                         within)
    first = int(len(mirror) > 0)
    for j, m in enumerate(objects):         # a loop over reflective objects, each lookup vectorized
        part = ((first + j) / parts, (first + j + 1) / parts)
        add(cube[mesh == m], renderer.cube_map(int(m), lighting, shading, shadows, interpolation, normal_weighting,
                                               distribution, part=part))
    return color


def without_hidden(geometry, hidden):
    """A shallow copy of ``geometry`` whose meshes ``hidden`` are invalid (left out of a camera pass)."""
    g = copy.copy(geometry)
    g.valid = geometry.valid & ~np.isin(geometry.mesh_id, np.asarray(list(hidden), dtype=np.int64))
    return g
