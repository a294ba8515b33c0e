"""World-space geometry of a scene, prepared once per render and shared by
every pass (camera visibility, shadow maps, shadow volumes, shading)."""

from __future__ import annotations

import numpy as np

from .normals import face_normals, normal_matrix, normalize, vertex_normals


class SceneGeometry:
    """All meshes of a scene concatenated in world space.

    Attributes
    ----------
    positions : (N, 3) float64
        World-space vertex positions of every mesh.
    triangles : (F, 3) int64
        Global vertex indices; the winding is the object's, made right-handed
        again for mirrored transforms (negative determinant), so that
        ``face_normal`` and the winding always agree.
    face_normal : (F, 3) float64
        Unit world-space geometric normals (zero for degenerate triangles).
    corner_normal : (F, 3, 3) float64
        Unit world-space shading normal at each corner.
    material_id : (F,) int64
    mesh_id : (F,) int64
        Index of the triangle's mesh in ``Scene.meshes``.
    valid : (F,) bool
        False for zero-area triangles, which every pass skips.
    mesh_ranges : list of (start, stop)
        Triangle range of each mesh.
    vertex_ranges : list of (start, stop)
        Vertex range of each mesh.
    bounds : (2, 3) float64
        World-space bounding box of all vertices (zeros if empty).
    scale : float
        Length of the bounding-box diagonal (1 if empty): the unit for
        scene-relative offsets such as shadow-ray origins.
    """

    def __init__(self, scene, normal_weighting="area"):
        pos, tris, fn, cn, mat, mid = [], [], [], [], [], []
        self.mesh_ranges, self.vertex_ranges = [], []
        v0 = f0 = 0
        for i, mesh in enumerate(scene.meshes):
            m = mesh.transform
            verts = mesh.vertices
            t = mesh.triangles
            mirrored = np.linalg.det(m[:3, :3]) < 0
            world = verts @ m[:3, :3].T + m[:3, 3]
            nm = normal_matrix(m)
            # Normals in object space, carried by the normal matrix (slide 48).
            n_obj, dbl = face_normals(verts, t)
            n_face = normalize(n_obj @ nm.T)
            if mesh.normals is None:
                vn = normalize(vertex_normals(verts, t, normal_weighting) @ nm.T)
                n_corner = vn[t]
            elif mesh.normals.ndim == 2:
                n_corner = normalize(mesh.normals @ nm.T)[t]
            else:
                n_corner = normalize(mesh.normals.reshape(-1, 3) @ nm.T).reshape(-1, 3, 3)
            if mirrored:
                # A mirror flips the winding; swap two corners so that the
                # world-space winding matches the (correct) transformed normal.
                t = t[:, [0, 2, 1]]
                n_corner = n_corner[:, [0, 2, 1]]
            pos.append(world)
            tris.append(t + v0)
            fn.append(n_face)
            cn.append(n_corner)
            mat.append(mesh.material_ids)
            mid.append(np.full(len(t), i, dtype=np.int64))
            self.mesh_ranges.append((f0, f0 + len(t)))
            self.vertex_ranges.append((v0, v0 + len(verts)))
            v0 += len(verts)
            f0 += len(t)
        self.positions = np.concatenate(pos) if pos else np.zeros((0, 3))
        self.triangles = np.concatenate(tris) if tris else np.zeros((0, 3), dtype=np.int64)
        self.face_normal = np.concatenate(fn) if fn else np.zeros((0, 3))
        self.corner_normal = np.concatenate(cn) if cn else np.zeros((0, 3, 3))
        self.material_id = np.concatenate(mat) if mat else np.zeros(0, dtype=np.int64)
        self.mesh_id = np.concatenate(mid) if mid else np.zeros(0, dtype=np.int64)
        self.valid = np.linalg.norm(self.face_normal, axis=1) > 0.5
        self._corner_position = None
        # A shading normal that is zero (e.g. a vertex of only degenerate faces)
        # falls back to the face normal.
        bad = np.linalg.norm(self.corner_normal, axis=2) < 0.5
        if np.any(bad):
            self.corner_normal[bad] = np.broadcast_to(self.face_normal[:, None, :], self.corner_normal.shape)[bad]
        if len(self.positions):
            self.bounds = np.stack([self.positions.min(0), self.positions.max(0)])
            self.scale = float(max(np.linalg.norm(self.bounds[1] - self.bounds[0]), 1e-6))
        else:
            self.bounds = np.zeros((2, 3))
            self.scale = 1.0
        self.mesh_names = [m.name for m in scene.meshes]

    @property
    def triangle_count(self):
        return len(self.triangles)

    def edge_vectors(self):
        """(a, b - a, c - a) per triangle, each (F, 3) float64 (cached): ray/plane setup."""
        if getattr(self, "_edges", None) is None:
            a, b, c = (self.positions[self.triangles[:, i]] for i in range(3))
            self._edges = (a, b - a, c - a)
        return self._edges

    def corner_normal32(self):
        """``corner_normal`` as float32 (cached): what per-sample interpolation reads."""
        if getattr(self, "_corner_normal32", None) is None:
            self._corner_normal32 = self.corner_normal.astype(np.float32)
        return self._corner_normal32

    def corner_position(self):
        """World-space corner positions of every triangle, (F, 3, 3) float32 (cached)."""
        if getattr(self, "_corner_position", None) is None:
            self._corner_position = self.positions[self.triangles].astype(np.float32)
        return self._corner_position

    def corners(self, tri=None):
        """World-space corner positions (F, 3, 3) of all or the given triangles."""
        t = self.triangles if tri is None else self.triangles[tri]
        return self.positions[t]
