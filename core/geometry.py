"""World-space geometry of a scene, prepared once per render and shared by
every pass (camera visibility, shadow maps, shadow volumes, shading)."""

from __future__ import annotations

from functools import cached_property

import numpy as np

from .normals import face_cross, normal_matrix, transform_normals, unit_columns, vertex_normal_sums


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
    corner_normal : (F, 3, 3) float32
        Unit world-space shading normal at each corner.
    corner_uv : (F, 3, 2) float64 or None
        Texture coordinates of each corner (in the world-space winding); zero
        for meshes without UVs; None when no mesh has any.
    material_id : (F,) int64
    mesh_id : (F,) int64
        Index of the triangle's mesh in ``Scene.meshes``.
    polygon_id : None or (F,) int64
        Global polygon of each triangle: the mesh's first triangle index plus
        its ``Mesh.polygons`` id (the triangle's own index for a mesh without
        polygon ids), so ids of different meshes (and instances) never meet.
        None when no mesh of the scene has polygon ids: every triangle is its
        own polygon (flat shading per triangle, the lecture's).
    valid : (F,) bool
        False for zero-area triangles, which every pass skips.
    mesh_ranges : list of (start, stop)
        Triangle range of each mesh.
    vertex_ranges : list of (start, stop)
        Vertex range of each mesh.
    bounds : (2, 3) float64
        World-space bounding box of all vertices (zeros if empty).
    mesh_bounds : list of ((3,), (3,)) float64 or None
        World-space (lo, hi) of each mesh (None for a mesh without vertices).
    meshes : tuple of core.Mesh
        The meshes it was built from (for a later build's ``previous``).
    normal_weighting : str
        The weighting of the vertex normals of meshes without their own.
    scale : float
        Length of the bounding-box diagonal (1 if empty).  No shadow offset
        or bias uses it (they come from each point's own error and each
        light's view, see docs/shadows.md); the pictures and a few far-plane
        choices do.

    Derived arrays (:attr:`corner_positions`, :attr:`homogeneous`,
    :attr:`plane_d`) are computed on first use and kept (cached properties):
    several passes read them.

    ``progress(fraction, message)`` (optional; may raise core.Cancelled) is
    called before each mesh and between its passes, with the fraction of the
    triangles done (a mesh's vertex normals are one sum over the whole mesh,
    whose order of additions a cut would change).
    """

    def __init__(self, scene, normal_weighting="area", progress=None, previous=None):
        n_faces = sum(len(m.triangles) for m in scene.meshes)
        n_verts = sum(len(m.vertices) for m in scene.meshes)
        # Preallocated: concatenating per-mesh pieces would touch every page twice.
        self.positions = np.empty((n_verts, 3))
        self.triangles = np.empty((n_faces, 3), dtype=np.int64)
        self.face_normal = np.empty((n_faces, 3))
        self.corner_normal = np.empty((n_faces, 3, 3), dtype=np.float32)
        has_uv = any(m.uv is not None for m in scene.meshes)
        self.corner_uv = np.zeros((n_faces, 3, 2)) if has_uv else None
        self.material_id = np.empty(n_faces, dtype=np.int64)
        self.mesh_id = np.empty(n_faces, dtype=np.int64)
        self.valid = np.empty(n_faces, dtype=bool)
        self.polygon_id = (np.empty(n_faces, dtype=np.int64)
                           if any(m.polygons is not None for m in scene.meshes) else None)
        self.mesh_ranges, self.vertex_ranges = [], []
        self.normal_weighting = normal_weighting
        self.meshes = tuple(scene.meshes)   # the Mesh objects, for a later build's ``previous``
        self.mesh_bounds = []              # per-mesh world bounds (lo, hi), None for a mesh without vertices
        kept = {}
        if previous is not None and previous.normal_weighting == normal_weighting:
            kept = {id(m): j for j, m in enumerate(previous.meshes)}
        v0 = f0 = 0
        for i, mesh in enumerate(scene.meshes):
            if progress is not None:
                progress(f0 / max(n_faces, 1), "geometry")
            j = kept.get(id(mesh))
            if j is not None and previous.meshes[j] is mesh:
                v0, f0 = self._copy_mesh(i, previous, j, v0, f0)
                continue
            m = mesh.transform
            verts = mesh.vertices
            t = mesh.triangles
            f1, v1 = f0 + len(t), v0 + len(verts)
            mirrored = np.linalg.det(m[:3, :3]) < 0
            vt = np.ascontiguousarray(verts.T)                          # (3, V): coordinate rows
            world = m[:3, :3] @ vt + m[:3, 3:4]
            self.positions[v0:v1] = world.T
            self.mesh_bounds.append((world.min(axis=1), world.max(axis=1)) if len(verts) else None)
            if progress is not None:     # a mesh's passes are steps too (a 625k-triangle mesh: 0.5 s)
                progress((f0 + 0.2 * (f1 - f0)) / max(n_faces, 1), "geometry")
            nm = normal_matrix(m)
            # Normals in object space, carried by the normal matrix (slide 48).
            n_obj, dbl = unit_columns(face_cross(vt, t))
            n_face = unit_columns(nm @ n_obj)[0].T                      # (F, 3)
            if mesh.normals is None:
                source = np.ascontiguousarray(
                    unit_columns(nm @ vertex_normal_sums(verts, t, normal_weighting, n_obj, dbl)[0])[0].T)
            else:
                source = transform_normals(m, mesh.normals.reshape(-1, 3))
            if progress is not None:
                progress((f0 + 0.5 * (f1 - f0)) / max(n_faces, 1), "geometry")
            # A zero shading normal (a vertex of only degenerate faces, or a zero
            # normal given by the user) falls back to the face normal.
            zero = np.einsum("ij,ij->i", source, source) < 0.25
            if mesh.normals is not None and mesh.normals.ndim == 3:
                n_corner = source.reshape(-1, 3, 3)
                zero = zero.reshape(-1, 3)
            else:
                n_corner = np.take(source, t, axis=0)
                zero = zero[t]
            if np.any(zero):
                n_corner = np.where(zero[..., None], n_face[:, None, :], n_corner)
            if progress is not None:
                progress((f0 + 0.75 * (f1 - f0)) / max(n_faces, 1), "geometry")
            uv = mesh.corner_uv()
            if mirrored:
                # A mirror flips the winding; swap two corners so that the
                # world-space winding matches the (correct) transformed normal.
                t = t[:, [0, 2, 1]]
                n_corner = n_corner[:, [0, 2, 1]]
                uv = None if uv is None else uv[:, [0, 2, 1]]
            if uv is not None:
                self.corner_uv[f0:f1] = uv
            self.triangles[f0:f1] = t + v0
            self.face_normal[f0:f1] = n_face
            self.corner_normal[f0:f1] = n_corner
            self.material_id[f0:f1] = mesh.material_ids
            self.mesh_id[f0:f1] = i
            if self.polygon_id is not None:
                self.polygon_id[f0:f1] = f0 + (np.arange(f1 - f0) if mesh.polygons is None else mesh.polygons)
            self.valid[f0:f1] = dbl > 0
            self.mesh_ranges.append((f0, f1))
            self.vertex_ranges.append((v0, v1))
            v0, f0 = v1, f1
        lo = [b[0] for b in self.mesh_bounds if b is not None]
        hi = [b[1] for b in self.mesh_bounds if b is not None]
        if len(self.positions):
            self.bounds = np.stack([np.min(lo, axis=0), np.max(hi, axis=0)])
            self.scale = float(max(np.linalg.norm(self.bounds[1] - self.bounds[0]), 1e-6))
        else:
            self.bounds = np.zeros((2, 3))
            self.scale = 1.0
        self.mesh_names = [m.name for m in scene.meshes]
        if progress is not None:
            progress(1.0, "geometry")

    def _copy_mesh(self, i, previous, j, v0, f0):
        """Mesh ``i`` from mesh ``j`` of ``previous`` (the same Mesh object), placed at vertex ``v0``
        and triangle ``f0``; returns the next (v0, f0)."""
        (pf0, pf1), (pv0, pv1) = previous.mesh_ranges[j], previous.vertex_ranges[j]
        f1, v1 = f0 + pf1 - pf0, v0 + pv1 - pv0
        self.positions[v0:v1] = previous.positions[pv0:pv1]
        np.add(previous.triangles[pf0:pf1], v0 - pv0, out=self.triangles[f0:f1])
        self.face_normal[f0:f1] = previous.face_normal[pf0:pf1]
        self.corner_normal[f0:f1] = previous.corner_normal[pf0:pf1]
        if self.corner_uv is not None and previous.corner_uv is not None:
            self.corner_uv[f0:f1] = previous.corner_uv[pf0:pf1]   # else zeros: no mesh had UVs before
        self.material_id[f0:f1] = previous.material_id[pf0:pf1]
        self.mesh_id[f0:f1] = i
        if self.polygon_id is not None:
            if previous.polygon_id is not None:
                np.add(previous.polygon_id[pf0:pf1], f0 - pf0, out=self.polygon_id[f0:f1])
            else:                          # the mesh has no polygon ids: each triangle its own
                self.polygon_id[f0:f1] = f0 + np.arange(f1 - f0)
        self.valid[f0:f1] = previous.valid[pf0:pf1]
        self.mesh_ranges.append((f0, f1))
        self.vertex_ranges.append((v0, v1))
        self.mesh_bounds.append(previous.mesh_bounds[j])
        return v1, f1

    @property
    def triangle_count(self):
        return len(self.triangles)

    @cached_property
    def corner_positions(self):
        """World-space corner positions of every triangle, (F, 3, 3) float32."""
        return np.take(self.positions, self.triangles, axis=0).astype(np.float32)

    def corner_position(self):
        """:attr:`corner_positions` (the name the shading pass calls)."""
        return self.corner_positions

    @cached_property
    def homogeneous(self):
        """World-space vertices with w = 1, (N, 4) float64, read-only (what the shadow maps project)."""
        vertices = np.concatenate([self.positions, np.ones((len(self.positions), 1))], axis=1)
        vertices.setflags(write=False)
        return vertices

    @cached_property
    def plane_d(self):
        """n . v0 of each triangle's plane, (F,) float64 (n = ``face_normal``)."""
        return np.einsum("fi,fi->f", self.face_normal, self.positions[self.triangles[:, 0]])

    def corners(self, tri=None):
        """World-space corner positions (F, 3, 3) of all or the given triangles."""
        t = self.triangles if tri is None else self.triangles[tri]
        return self.positions[t]

    def triangle_flags(self, name, triangles, test):
        """Per-triangle flags a pass derives from this geometry alone, (len(triangles),) bool.

        ``test(triangles)`` -> (n,) bool is asked only for the ``triangles``
        (int, distinct) not asked before under ``name``; the answers are kept
        (1 byte per triangle of the geometry, made on first use), so that a
        new camera of the same geometry tests only the triangles it newly sees.
        """
        memo = self.__dict__.setdefault("_flags", {})
        known = memo.get(name)
        if known is None:
            known = memo[name] = np.full(len(self.triangles), -1, dtype=np.int8)
        triangles = np.asarray(triangles, dtype=np.int64)
        flags = np.take(known, triangles)
        todo = np.flatnonzero(flags < 0)
        if len(todo):
            flags[todo] = test(np.take(triangles, todo))
            known[np.take(triangles, todo)] = flags[todo]
        return flags.astype(bool)
