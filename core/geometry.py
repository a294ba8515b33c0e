"""World-space geometry of a scene, prepared once per render and shared by
every pass (camera visibility, shadow maps, shadow volumes, shading)."""

from __future__ import annotations

from functools import cached_property

import numpy as np

from .normals import face_cross, normal_matrices, transform_normals, unit_columns, vertex_normal_sums
from .raster import blocked_product

SAME_MESH_CANDIDATES = 4   # distinct meshes of one shape and sampled rows compared against (_SameMeshes)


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

    Instances (meshes of the same vertex and triangle bytes, placed by
    different transforms) share their object-space face normals and vertex
    normal sums (:class:`_SameMeshes`); only the normal matrix differs.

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
        # One batched LAPACK call for every mesh's normal matrix and determinant (the same bits).
        normal_mats, dets = normal_matrices([mesh.transform for mesh in scene.meshes])
        copied = {i for i, mesh in enumerate(scene.meshes)
                  if kept.get(id(mesh)) is not None and previous.meshes[kept[id(mesh)]] is mesh}
        same = _SameMeshes(normal_weighting, [mesh for i, mesh in enumerate(scene.meshes) if i not in copied])
        v0 = f0 = 0
        for i, mesh in enumerate(scene.meshes):
            if progress is not None:
                progress(f0 / max(n_faces, 1), "geometry")
            if i in copied:
                v0, f0 = self._copy_mesh(i, previous, kept[id(mesh)], v0, f0)
                continue
            m = mesh.transform
            verts = mesh.vertices
            t = mesh.triangles
            f1, v1 = f0 + len(t), v0 + len(verts)
            mirrored = dets[i] < 0
            vt = np.ascontiguousarray(verts.T)                          # (3, V): coordinate rows
            world = blocked_product(m[:3, :3], vt) + m[:3, 3:4]   # no OpenBLAS threads
            self.positions[v0:v1] = world.T
            self.mesh_bounds.append((world.min(axis=1), world.max(axis=1)) if len(verts) else None)
            if progress is not None:     # a mesh's passes are steps too (a 625k-triangle mesh: 0.5 s)
                progress((f0 + 0.2 * (f1 - f0)) / max(n_faces, 1), "geometry")
            nm = normal_mats[i]
            # Normals in object space (shared by instances: _SameMeshes), carried by the normal matrix (slide 48).
            n_obj, dbl, sums = same.normals(mesh, vt, mesh.normals is None)
            n_face = unit_columns(blocked_product(nm, n_obj))[0].T                      # (F, 3)
            if mesh.normals is None:
                source = np.ascontiguousarray(unit_columns(blocked_product(nm, sums))[0].T)
            else:
                source = transform_normals(nm, mesh.normals.reshape(-1, 3))
            if progress is not None:
                progress((f0 + 0.5 * (f1 - f0)) / max(n_faces, 1), "geometry")
            # A zero shading normal (a vertex of only degenerate faces, or a zero
            # normal given by the user) falls back to the face normal.
            zero = np.einsum("ij,ij->i", source, source) < 0.25
            # A mirror flips the winding; two corners are swapped so that the
            # world-space winding matches the (correct) transformed normal.
            swap = [0, 2, 1] if mirrored else slice(None)
            if mesh.normals is not None and mesh.normals.ndim == 3:
                n_corner = source.reshape(-1, 3, 3)
                zero = zero.reshape(-1, 3)
                if np.any(zero):
                    n_corner = np.where(zero[..., None], n_face[:, None, :], n_corner)
                self.corner_normal[f0:f1] = n_corner[:, swap]
            else:
                # Gathered in float32 straight into place: the float32 of each
                # gathered value, as casting the float64 gather would give.
                out = self.corner_normal[f0:f1]
                np.take(source.astype(np.float32), t[:, swap], axis=0, out=out, mode="clip")  # t in range
                zero = zero[t[:, swap]]
                if np.any(zero):
                    np.copyto(out, n_face[:, None, :].astype(np.float32), where=zero[..., None])
            if progress is not None:
                progress((f0 + 0.75 * (f1 - f0)) / max(n_faces, 1), "geometry")
            uv = mesh.corner_uv()
            if mirrored:
                t = t[:, [0, 2, 1]]
                uv = None if uv is None else uv[:, [0, 2, 1]]
            if uv is not None:
                self.corner_uv[f0:f1] = uv
            np.add(t, v0, out=self.triangles[f0:f1])
            self.face_normal[f0:f1] = n_face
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


class _SameMeshes:
    """Object-space normals of the meshes of one build, computed once per distinct mesh.

    Instances (linked duplicates, the same mesh placed several times) have
    the same vertices and triangles; their object-space face normals, doubled
    areas and vertex normal sums are the same arrays, which then only the
    normal matrix of each instance carries to world space.  A mesh is the
    same as an earlier one when its vertices and triangles are the same
    bytes (so -0.0 and 0.0 differ: the sums would keep the sign).
    Candidates are found by shape and a few sampled rows (a key).  A mesh's
    arrays are kept only while a mesh of the same key is still to come, and
    at most :data:`SAME_MESH_CANDIDATES` per key, so that a scene without
    instances holds nothing more than before and many meshes of one key cost
    a bounded number of comparisons each.

    ``meshes``: the meshes the build will ask about, in order.
    """

    def __init__(self, weighting, meshes):
        self.weighting = weighting
        self.known = {}          # key -> [(vertices, triangles, [n_obj, dbl, sums or None]), ...]
        self.to_come = {}        # key -> meshes of that key not yet asked about
        for mesh in meshes:
            key = self._key(mesh.vertices, mesh.triangles)
            self.to_come[key] = self.to_come.get(key, 0) + 1

    @staticmethod
    def _key(v, t):
        def rows(a):
            return a[[0, len(a) // 2, -1]].tobytes() if len(a) else b""
        return v.shape, v.dtype, t.shape, t.dtype, rows(v), rows(t)

    @staticmethod
    def _same(a, b):
        """The same bytes (dtype and shape already equal by the key): compared as unsigned integers."""
        if a is b:
            return True
        if not (a.flags.c_contiguous and b.flags.c_contiguous):
            return False
        bits = np.dtype(f"u{a.dtype.itemsize}")
        return bool(np.array_equal(a.view(bits), b.view(bits)))

    def normals(self, mesh, vt, need_sums):
        """(n_obj (3, F) unit face normals, dbl (F,) twice the areas, the (3, V) vertex normal sums of
        :func:`core.normals.vertex_normal_sums` or None unless ``need_sums``), in object space.
        ``vt``: the mesh's (3, V) vertex rows.  The arrays may be shared: read them only."""
        v, t = mesh.vertices, mesh.triangles
        key = self._key(v, t)
        self.to_come[key] = left = self.to_come.get(key, 1) - 1
        entries = self.known.get(key, [])
        got = next((e[2] for e in entries if self._same(e[0], v) and self._same(e[1], t)), None)
        if got is None:
            got = list(unit_columns(face_cross(vt, t))) + [None]
            if left > 0 and len(entries) < SAME_MESH_CANDIDATES:
                self.known.setdefault(key, []).append((v, t, got))
        if need_sums and got[2] is None:
            got[2] = vertex_normal_sums(v, t, self.weighting, got[0], got[1])[0]
        if left <= 0:
            self.known.pop(key, None)      # no mesh of this key to come: let its arrays go
        return got[0], got[1], got[2]
