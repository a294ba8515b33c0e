"""The camera pass: which triangle each sample sees, and where.

Visibility is computed once per camera and resolution and shared by every
shading variant and shadow technique (STYLE: data flows one way).
Barycentric coordinates are recovered per sample by intersecting the
sample's camera ray with the visible triangle's plane: that gives the
perspective-correct ("object space") barycentrics of slide 54 exactly, and
works unchanged for triangles that the near plane clipped.
"""

from __future__ import annotations

import numpy as np

from . import raster
from .normals import normalize

SAMPLES_PER_CHUNK = 1 << 15   # per-sample reconstruction in cache-sized blocks


class Surface:
    """What the camera sees at each covered sample.

    Attributes
    ----------
    width, height : int
        The sample grid (the image resolution times the supersampling).
    index : (K,) int64
        Flat sample index (y * width + x) of each covered sample.
    tri : (K,) int64
        Global triangle index (:class:`core.geometry.SceneGeometry`).
    bary : (K, 3) float64
        Perspective-correct barycentric coordinates of the hit point.
    position : (K, 3) float64
        World-space hit point.
    distance : (K,) float64
        Distance from the camera (perspective: from the eye; orthographic:
        from the image plane).
    view_dir : (K, 3) float64
        Unit vector from the hit point towards the viewer (v - p normalized).
    back : (K,) bool
        The triangle is seen from its back side; shading normals are
        flipped there (Blender draws both sides of a face).
    normal_geo : (K, 3) float64
        Geometric normal, turned towards the viewer.
    zbuffer : (height * width,) float64
        z_ndc of the nearest surface, +inf on background.
    clip_from_world : (4, 4) float64
    """

    def __init__(self, **kw):
        self.__dict__.update(kw)

    @property
    def count(self):
        return len(self.index)

    def visible_faces(self):
        """(faces, inverse): the distinct visible triangles and each sample's
        position among them (cached; flat and Gouraud shading work per face)."""
        if getattr(self, "_faces", None) is None:
            faces, inverse = np.unique(self.tri, return_inverse=True)
            self._faces = (faces, inverse.reshape(-1))
        return self._faces


def sample_rays(camera, xs, ys):
    """World-space rays through sample positions (pixel units, +0.5 = centre).

    Returns (origin (K, 3), direction (K, 3) unit).
    """
    w, h = camera.width, camera.height
    x_ndc = xs / w * 2.0 - 1.0
    y_ndc = 1.0 - ys / h * 2.0
    r = camera.world_from_camera[:3, :3]
    if camera.projection == "perspective":
        t = np.tan(np.radians(camera.fov_deg) / 2.0)
        d_cam = np.stack([x_ndc * t * camera.aspect, y_ndc * t, -np.ones_like(x_ndc)], axis=1)
        direction = normalize(d_cam @ r.T)
        origin = np.broadcast_to(camera.eye, direction.shape)
    else:
        hh = camera.ortho_height / 2.0
        o_cam = np.stack([x_ndc * hh * camera.aspect, y_ndc * hh, np.zeros_like(x_ndc)], axis=1)
        origin = o_cam @ r.T + camera.eye
        direction = np.broadcast_to(camera.forward, origin.shape)
    return origin, direction


def _cross(u, v):
    """Row-wise cross product of (K, 3) arrays (faster than np.cross for this shape)."""
    out = np.empty_like(u)
    out[:, 0] = u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1]
    out[:, 1] = u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2]
    out[:, 2] = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    return out


def intersect_planes(origin, direction, a, e1, e2):
    """Ray / triangle-plane intersection (Moeller-Trumbore without the bounds test).

    a : (K, 3) a corner; e1, e2 : (K, 3) the edges b - a and c - a.
    Returns (t (K,), bary (K, 3)); barycentrics are clamped to the triangle,
    since samples on an edge may land a hair outside after vertex snapping.
    """
    p = _cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, p)
    det = np.where(np.abs(det) < 1e-300, 1e-300, det)
    inv = 1.0 / det
    s = origin - a
    u = np.einsum("ij,ij->i", s, p) * inv
    q = _cross(s, e1)
    v = np.einsum("ij,ij->i", direction, q) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    bary = np.stack([1.0 - u - v, u, v], axis=1)
    bary = np.clip(bary, 0.0, 1.0)
    bary /= np.maximum(bary.sum(1, keepdims=True), 1e-300)
    return t, bary


def camera_pass(geometry, camera):
    """Rasterize the scene from ``camera`` and reconstruct the visible surface."""
    w, h = camera.width, camera.height
    clip_from_world = camera.clip_from_world
    valid = np.nonzero(geometry.valid)[0]
    clip = raster.clip_coordinates(clip_from_world, geometry.positions)          # (V, 4)
    tri_buf, zbuf = raster.zbuffer(clip, w, h, ids=valid, triangles=geometry.triangles[valid])
    index = np.nonzero(tri_buf >= 0)[0]
    tri = tri_buf[index]
    k = len(index)
    bary = np.empty((k, 3))
    position = np.empty((k, 3))
    distance = np.empty(k)
    view_dir = np.empty((k, 3))
    back = np.empty(k, dtype=bool)
    n_geo = np.empty((k, 3))
    corner, edge1, edge2 = geometry.edge_vectors()
    for a0 in range(0, k, SAMPLES_PER_CHUNK):     # cache-sized blocks of samples
        sl = slice(a0, min(a0 + SAMPLES_PER_CHUNK, k))
        t_ = tri[sl]
        origin, direction = sample_rays(camera, (index[sl] % w) + 0.5, (index[sl] // w) + 0.5)
        t, bary[sl] = intersect_planes(origin, direction, np.take(corner, t_, axis=0),
                                       np.take(edge1, t_, axis=0), np.take(edge2, t_, axis=0))
        # The hit point comes from the ray parameter, not the clamped barycentrics,
        # so that depth is exact even for samples a hair outside after snapping.
        position[sl] = origin + t[:, None] * direction
        # The ray directions are unit vectors from the eye (perspective) or from the
        # image plane along the view axis (orthographic): t is the distance, and the
        # direction back along the ray is v - p normalized.
        distance[sl] = t
        view_dir[sl] = -direction
        n = np.take(geometry.face_normal, t_, axis=0)
        b = np.einsum("ij,ij->i", n, view_dir[sl]) < 0
        back[sl] = b
        n_geo[sl] = np.where(b[:, None], -n, n)
    return Surface(width=w, height=h, index=index, tri=tri, bary=bary, position=position,
                   distance=distance, view_dir=view_dir, back=back, normal_geo=n_geo,
                   zbuffer=zbuf, tri_buffer=tri_buf, clip_from_world=clip_from_world, camera=camera)


def screen_barycentrics(surface, geometry):
    """Screen-space linear barycentrics (slide 54's "screen space" interpolation).

    Computed from the projected corners in pixel space.  Where a triangle has
    a corner behind the camera (w <= 0) its projection is not a triangle, and
    the perspective-correct barycentrics are kept instead.
    """
    tri = surface.tri
    corners = np.take(geometry.positions, geometry.triangles[tri], axis=0)      # (K, 3, 3)
    clip = raster.clip_coordinates(surface.clip_from_world, corners.reshape(-1, 3)).reshape(-1, 3, 4)
    wv = clip[..., 3]
    ok = np.all(wv > 1e-12, axis=1)
    safe_w = np.where(wv > 1e-12, wv, 1.0)
    sx = (clip[..., 0] / safe_w + 1.0) * 0.5 * surface.width
    sy = (1.0 - clip[..., 1] / safe_w) * 0.5 * surface.height
    px = (surface.index % surface.width) + 0.5
    py = (surface.index // surface.width) + 0.5
    x0, y0 = sx[:, 0], sy[:, 0]
    e1x, e1y = sx[:, 1] - x0, sy[:, 1] - y0
    e2x, e2y = sx[:, 2] - x0, sy[:, 2] - y0
    det = e1x * e2y - e2x * e1y
    ok &= np.abs(det) > 1e-12
    det = np.where(ok, det, 1.0)
    dx, dy = px - x0, py - y0
    u = (dx * e2y - e2x * dy) / det
    v = (e1x * dy - dx * e1y) / det
    bary = np.stack([1.0 - u - v, u, v], axis=1)
    bary = np.clip(bary, 0.0, 1.0)
    bary /= np.maximum(bary.sum(1, keepdims=True), 1e-300)
    return np.where(ok[:, None], bary, surface.bary)
