"""The camera pass: which triangle each sample sees, and where.

Visibility is computed once per camera and resolution and shared by every
shading variant and shadow technique (STYLE: data flows one way).
Barycentric coordinates are recovered per sample from linear functions of
the sample's NDC position, set up once per visible triangle
(:func:`triangle_planes`): their ratios are the perspective-correct ("object
space") barycentrics of slide 54 exactly, the hit point lies on the sample's
camera ray, and they work unchanged for triangles that the near plane
clipped.  Per-sample arrays are kept as coordinate rows (3, K), the layout
NumPy streams fastest (see :class:`Surface`).
"""

from __future__ import annotations

import functools

import numpy as np

from . import raster, threads

SAMPLES_PER_CHUNK = 1 << 15   # per-sample reconstruction in cache-sized blocks


class Surface:
    """What the camera sees at each covered sample.

    Every per-sample vector is held in one layout, coordinate rows (3, K)
    (:data:`core.lighting.CoordinateRows`, described in :mod:`core.lighting`):
    NumPy streams a (K,) row of one coordinate far faster than it broadcasts
    over (K, 3) rows, and every pass (shadows, shading) computes per
    coordinate.  Public outputs (:class:`core.Result`) are images; the
    conversion happens there, once (``Renderer._resolve``).

    Attributes
    ----------
    width, height : int
        The sample grid (the image resolution times the supersampling).
    index : (K,) int64
        Flat sample index (y * width + x) of each covered sample.
    tri : (K,) int64
        Global triangle index (:class:`core.geometry.SceneGeometry`).
    bary : (3, K) float64
        Perspective-correct barycentric coordinates of the hit point.
    position : (3, K) float64
        World-space hit point.
    distance : (K,) float64
        Distance from the camera (perspective: from the eye; orthographic:
        from the image plane).
    view_dir : (3, K) float64
        Unit vector from the hit point towards the viewer (v - p normalized).
    back : (K,) bool
        The triangle is seen from its back side; shading normals are
        flipped there (Blender draws both sides of a face).
    normal_geo : (3, K) float64
        Unit geometric normal, turned towards the viewer (made on first use:
        a render without shadows and with smooth shading never reads it).
    face_normal : (F, 3) float64
        The geometry's unit face normals, from which ``normal_geo`` is made.
    zbuffer : (height * width,) float64
        z_ndc of the nearest surface, +inf on background (where the camera
        pass cast rays, made on first read from the depths it kept).
    clip_from_world : (4, 4) float64
    """

    def __init__(self, **kw):
        self.__dict__.update(kw)

    @functools.cached_property
    def zbuffer(self):
        # Made on first read where the camera pass cast rays (it kept each sample's camera-space
        # depth d instead): z_ndc = clip z / clip w of d, +inf on background.  The rasterizer's
        # own buffer is given at construction.  Only the shadow volumes read it.
        d = self.__dict__.pop("_camera_depth")
        p = self.camera.clip_from_camera
        z_scale, z_shift = float(p[2, 3]), float(p[2, 2])   # perspective -P22 + P23 / d, orthographic -P22 d + P23
        z = np.full(self.width * self.height, np.inf)
        z[self.index] = z_scale / d - z_shift if self.camera.projection == "perspective" else z_scale - z_shift * d
        return z

    @functools.cached_property
    def normal_geo(self):
        # Gathered straight into (3, K) rows, one coordinate at a time (no (K, 3) copy to transpose).
        n = np.empty((3, len(self.tri)), dtype=self.face_normal.dtype)
        for c in range(3):
            np.take(self.face_normal[:, c], self.tri, out=n[c])
        np.multiply(n, -1.0, out=n, where=self.back)
        return n

    def geometric_normals(self, n_threads=1):
        """:attr:`normal_geo`, made (on first use) in blocks of SAMPLES_PER_CHUNK samples on
        ``n_threads`` threads: the same rows, gathered side by side."""
        if "normal_geo" not in self.__dict__ and n_threads > 1 and len(self.tri) > SAMPLES_PER_CHUNK:
            n = np.empty((3, len(self.tri)), dtype=self.face_normal.dtype)

            def block(span):
                sl = slice(*span)
                for c in range(3):
                    np.take(self.face_normal[:, c], self.tri[sl], out=n[c, sl])
                np.multiply(n[:, sl], -1.0, out=n[:, sl], where=self.back[sl])

            threads.parallel_map(block, threads.ranges(len(self.tri), SAMPLES_PER_CHUNK), n_threads)
            self.__dict__["normal_geo"] = n
        return self.normal_geo

    @property
    def count(self):
        return len(self.index)

    def visible_faces(self, inverse=True):
        """(faces, inverse): the distinct visible triangles (ascending) and each sample's
        position among them (cached; flat and Gouraud shading work per face).

        ``np.unique(tri, return_inverse=True)``, without its sort where the
        camera pass kept the visible triangles (``_visible``: what it made the
        triangle planes of).  ``inverse=False``: (faces, None), and the
        inverse is neither made nor kept.
        """
        faces = getattr(self, "_visible", None)
        if faces is None:
            if not inverse:
                return np.unique(self.tri), None
            faces, inv = np.unique(self.tri, return_inverse=True)
            self._visible, self._faces = faces, inv.reshape(-1)
        if not inverse:
            return faces, None
        if getattr(self, "_faces", None) is None:
            slot = np.zeros(int(faces[-1]) + 1 if len(faces) else 0, dtype=np.int64)
            slot[faces] = np.arange(len(faces))
            self._faces = np.take(slot, self.tri)
        return faces, self._faces


TRIANGLES_PER_CHUNK = 1 << 14  # per-triangle plane setup in cache-sized blocks


def triangle_planes(camera, clip, triangles, positions, progress=None, n_threads=1):
    """Per-triangle linear functions of the normalized device coordinates (x, y).

    With the clip-space corners c_i = (X_i, Y_i, W_i) as the columns of A, a
    point with barycentrics b has clip coordinates A b = W (x, y, 1): so
    b = W A^-1 (x, y, 1), and with e = A^-1 (x, y, 1) the barycentrics are
    e / sum(e) (slide 54's perspective-correct interpolation, exactly; it also
    holds for triangles the near plane cut, which are never re-projected).
    The fourth function gives the depth: perspective, 1 / W = sum(e), the
    sum of the rows r_i of A^-1; orthographic (W = 1), the camera-space
    depth d = sum_i d_i e_i, a combination of the rows with the corner depths.

    Returns (planes (12, F) float64, front (F,) bool): rows 0:4, 4:8 and 8:12
    are the x, y and constant coefficients of (e_0, e_1, e_2, depth function),
    and ``front`` is det A > 0: the viewer sees the side the winding (and the
    face normal) points to.  ``progress(fraction, message)``, optional, is
    called per block of TRIANGLES_PER_CHUNK triangles; the blocks run on
    ``n_threads`` threads (:func:`core.threads.parallel_map`).
    """
    n = len(triangles)
    planes = np.empty((12, n))
    front = np.empty(n, dtype=bool)
    cx, cy, cw = (np.ascontiguousarray(clip[:, k]) for k in (0, 1, 3))
    depth = None if camera.projection == "perspective" else (positions - camera.eye) @ camera.forward
    def block(span):                             # a cache-sized block of triangles; blocks are independent
        sl = slice(*span)
        corner = [triangles[sl, i] for i in range(3)]
        X = [np.take(cx, c) for c in corner]
        Y = [np.take(cy, c) for c in corner]
        W = [np.take(cw, c) for c in corner]
        # Rows of the adjugate of A = [c0 c1 c2]: r_i = c_j x c_k, (i, j, k) cyclic.
        rows = []
        for i in range(3):
            j, k = (i + 1) % 3, (i + 2) % 3
            rows.append((Y[j] * W[k] - W[j] * Y[k], W[j] * X[k] - X[j] * W[k], X[j] * Y[k] - Y[j] * X[k]))
        det = X[0] * rows[0][0] + Y[0] * rows[0][1] + W[0] * rows[0][2]
        front[sl] = det > 0
        inv = 1.0 / np.where(np.abs(det) > 1e-300, det, 1e-300)
        weight = [1.0] * 3 if depth is None else [np.take(depth, c) for c in corner]
        for axis in range(3):                      # x, y, constant coefficient
            for i in range(3):
                planes[4 * axis + i, sl] = rows[i][axis] * inv
            planes[4 * axis + 3, sl] = (weight[0] * rows[0][axis] + weight[1] * rows[1][axis]
                                        + weight[2] * rows[2][axis]) * inv

    threads.parallel_map(block, [(a, min(a + TRIANGLES_PER_CHUNK, n)) for a in range(0, n, TRIANGLES_PER_CHUNK)],
                         n_threads,
                         None if progress is None else lambda f, _: progress(f, "visibility"))
    return planes, front


VERTICES_PER_CHUNK = 1 << 20   # the camera pass's passes over every vertex or triangle, in steps


def _clip_coordinates(clip_from_world, positions, progress=None, n_threads=1):
    """:func:`core.raster.clip_coordinates` of (V, 3) ``positions``, in steps of VERTICES_PER_CHUNK vertices.

    ``progress(fraction, message)`` (or None) is called before each step; a
    row's value depends on its own vertex only, so the steps join to the
    one-pass array.  Each step's blocks run on ``n_threads`` threads.
    """
    n = len(positions)
    if progress is None or n <= VERTICES_PER_CHUNK:
        return raster.clip_coordinates(clip_from_world, positions, n_threads)
    clip = np.empty((n, 4))
    for a, b in threads.ranges(n, VERTICES_PER_CHUNK):     # (never a piece of one row: see ranges)
        progress(a / n, "visibility")
        clip[a:b] = raster.clip_coordinates(clip_from_world, positions[a:b], n_threads)
    return clip


def _valid_triangles(triangles, valid, progress=None):
    """``triangles[valid]`` (the rows of the valid triangles), gathered in steps of VERTICES_PER_CHUNK rows.

    Every triangle valid (the usual case): the array itself, not a copy.
    """
    n = len(valid)
    if n == len(triangles):
        return triangles
    if progress is None or n <= VERTICES_PER_CHUNK:
        return np.take(triangles, valid, axis=0)          # (a gather of rows: 3x faster than triangles[valid])
    out = np.empty((n, 3), dtype=triangles.dtype)
    for a in range(0, n, VERTICES_PER_CHUNK):
        progress(a / n, "visibility")
        np.take(triangles, valid[a:a + VERTICES_PER_CHUNK], axis=0, out=out[a:a + VERTICES_PER_CHUNK])
    return out


ZBUFFER_PARTS_BYTES = 1 << 28   # at most this much for the extra z-buffers of a threaded camera pass


def _zbuffer(clip, width, height, valid, triangles, progress, n_threads):
    """:func:`core.raster.zbuffer` of the valid triangles, drawn in up to ``n_threads`` parts side by side.

    Each part is a run of consecutive triangles starting at a multiple of
    :data:`core.raster.TRIANGLES_PER_CHUNK` (so it draws its fragments in
    the one-pass order) into a z-buffer of its own; the parts' buffers are
    joined in order (:func:`core.raster.join_zbuffers`), which gives the
    one-pass buffer to the bit.  The extra buffers (16 bytes per sample
    each) stay within :data:`ZBUFFER_PARTS_BYTES`; the vertices are
    projected once for all parts.
    """
    n = len(triangles)
    chunks = -(-n // raster.TRIANGLES_PER_CHUNK)
    parts = min(n_threads, chunks, 1 + ZBUFFER_PARTS_BYTES // max(16 * width * height, 1))
    if parts <= 1:
        return raster.zbuffer(clip, width, height, ids=valid, triangles=triangles, progress=progress)
    projected = raster.project_vertices(clip, width, height,
                                        progress=None if progress is None else lambda f, m: progress(0.0, m))
    per = -(-chunks // parts) * raster.TRIANGLES_PER_CHUNK
    spans = [(a, min(a + per, n)) for a in range(0, n, per)]

    def part(span, tick):
        a, b = span
        return raster.zbuffer(clip, width, height, ids=valid[a:b], triangles=triangles[a:b],
                              progress=lambda f, _: tick(f), projected=projected)

    buffers = threads.polled_map(part, spans, len(spans), progress)
    out = buffers[0]
    for later in buffers[1:]:
        out = raster.join_zbuffers(out, later)
    return out


RAYS_PER_CHUNK = 1 << 17   # camera rays per chunk (whole rows): ~3 MB of float32 rays; progress (and cancel) per chunk


def _cast_rays(rays, camera, valid, progress, n_threads):
    """The triangle buffer (W * H,) int64 (global triangle index, -1 on background) by one ray per sample.

    Each ray runs from the near plane to the far plane through the sample's
    centre (the rasterizer's view volume): a perspective ray starts at
    eye + near d, with d = :func:`camera_steps`'s direction at camera depth 1
    (so its parameter t is the depth past the near plane), and ends at
    t = far - near; an orthographic one starts on the near plane at the
    sample's place on the image plane.  ``rays`` is the geometry's
    :class:`core.shadows.raytrace.EmbreeScene` (its ``first_hit``, whose
    index into the valid triangles ``valid`` (F_valid,) maps to the global one).
    The rays are made per image row as a column part plus a row part,
    written straight into Embree's float32 (n, 3) layout.  Chunks of whole
    rows (about RAYS_PER_CHUNK rays) run on ``n_threads`` threads (Embree's
    queries release the GIL); each ray's answer is its own, so the buffer
    is the same for any count (with several threads, chunks of fewer rows:
    at least four per thread).  ``progress(fraction, message)`` per chunk.
    """
    w, h = camera.width, camera.height
    out = np.empty(w * h, dtype=np.int64)
    ax, ay, az = (step[:, 0] for step in camera_steps(camera))
    eye = camera.eye
    near, far = float(camera.near), float(camera.far)
    perspective = camera.projection == "perspective"
    x_ndc = (np.arange(w) + 0.5) * (2.0 / w) - 1.0
    y_ndc = 1.0 - (np.arange(h) + 0.5) * (2.0 / h)
    # Per column (w, 3) and per row (h, 3) parts of the directions and origins.
    if perspective:
        d_col, d_row = x_ndc[:, None] * ax + az, y_ndc[:, None] * ay
        o_col, o_row = eye + near * d_col, near * d_row
        direction = None
    else:
        o_col, o_row = eye + near * az + x_ndc[:, None] * ax, y_ndc[:, None] * ay
        direction = np.ascontiguousarray(az[None, :], dtype=np.float32)           # (1, 3): every ray's
    every_valid = len(valid) == 0 or valid[-1] == len(valid) - 1                # valid is arange: no mapping
    lengths = np.full(max(RAYS_PER_CHUNK // w, 1) * w, far - near, dtype=np.float32)

    def chunk(span):
        r0, r1 = span
        m = (r1 - r0) * w
        origins = np.empty((r1 - r0, w, 3), dtype=np.float32)
        dirs = np.empty((r1 - r0, w, 3), dtype=np.float32) if perspective else direction
        for j in range(3):             # per coordinate: 5x faster than broadcasting over rows of three
            np.add(o_col[None, :, j], o_row[r0:r1, j, None], out=origins[:, :, j], casting="same_kind")
            if perspective:
                np.add(d_col[None, :, j], d_row[r0:r1, j, None], out=dirs[:, :, j], casting="same_kind")
        if perspective:
            dirs = dirs.reshape(m, 3)
        hit = rays.first_hit(origins.reshape(m, 3), dirs,
                             lengths[:m] if m <= len(lengths) else np.full(m, far - near, dtype=np.float32),
                             out=out[r0 * w:r1 * w])
        if not every_valid:
            hit[...] = np.where(hit >= 0, np.take(valid, np.maximum(hit, 0)), -1)

    # Rows per chunk: at most RAYS_PER_CHUNK rays, and at least 4 chunks per thread (the rows cost
    # unlike amounts, the sky's least: small chunks keep every thread busy to the end).
    rows = max(RAYS_PER_CHUNK // w, 1) if n_threads <= 1 else \
        max(min(RAYS_PER_CHUNK // w, -(-h // (4 * n_threads))), 1)
    threads.parallel_map(chunk, threads.ranges(h, rows), n_threads,
                         None if progress is None else lambda f, _: progress(f, "visibility"))
    return out


def camera_steps(camera):
    """World-space steps of a camera ray per unit of x_ndc, y_ndc and depth, three (3, 1) columns.

    A perspective ray through NDC (x, y) has the direction ax x + ay y + az
    (at camera depth 1); an orthographic one starts at eye + ax x + ay y and
    runs along az.
    """
    r = camera.world_from_camera[:3, :3]
    if camera.projection == "perspective":
        t = np.tan(np.radians(camera.fov_deg) / 2.0)
        sx, sy = t * camera.aspect, t
    else:
        sx, sy = camera.ortho_height / 2.0 * camera.aspect, camera.ortho_height / 2.0
    return (r[:, 0] * sx)[:, None], (r[:, 1] * sy)[:, None], -r[:, 2][:, None]


def camera_ray_directions(camera, index):
    """Unit world-space directions (3, N) float64 of the camera rays through the samples ``index``.

    ``index`` (N,) int: flat sample indices y * width + x of the camera's
    own resolution, rays through the sample centres (+0.5), as the camera
    pass casts them; what a ray that hits nothing sees of the environment.
    Orthographic rays all run along the view direction.
    """
    ax, ay, az = camera_steps(camera)
    index = np.asarray(index, dtype=np.int64)
    if camera.projection != "perspective":
        return np.repeat(az, len(index), axis=1)
    row, col = np.divmod(index, camera.width)
    x = (col + 0.5) * (2.0 / camera.width) - 1.0
    y = 1.0 - (row + 0.5) * (2.0 / camera.height)
    d = ax * x + ay * y + az
    return d / np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])


def _subset_zbuffer(geometry, camera, subset, valid, progress, n_threads):
    """The z-buffer of the valid triangles ``valid`` drawn as only their part ``subset`` (ascending
    global indices): what :func:`_zbuffer` of all of them gives, to the bit, when the others cover
    no sample (a cube map's face, :func:`core.reflections.face_triangles`).

    Only the subset's vertices are transformed and projected (a row's clip
    coordinates are its own: :func:`core.raster.clip_coordinates`).  The
    drawing order is kept: :func:`core.raster.fragments` draws a chunk's
    unclipped triangles before its clipped ones, so each run of the subset
    within one of the full pass's chunks of :data:`core.raster.TRIANGLES_PER_CHUNK`
    valid triangles is drawn as a chunk of its own, the runs in order, into
    one buffer (with several threads: consecutive runs per part, the parts'
    buffers joined in order, as :func:`_zbuffer` does).  Consecutive runs are
    drawn in one call where that keeps the order: while no run but the last
    has a triangle to clip, and that last one, if it has, lies within the
    call's first chunk.

    Returns (tri_buf, zbuf, clip (U, 4) of the used vertices, corners (K, 3)
    of each subset triangle into ``clip``, used (U,) vertex indices).
    """
    w, h = camera.width, camera.height
    rows = np.take(geometry.triangles, subset, axis=0)
    mark = np.zeros(len(geometry.positions), dtype=bool)
    mark[rows.reshape(-1)] = True
    if np.count_nonzero(mark) == 1 < len(mark):
        mark[int(not mark[0])] = True     # two rows at least: a product of one row may round otherwise
    used = np.flatnonzero(mark)
    local = np.zeros(len(mark), dtype=np.int64)
    local[used] = np.arange(len(used))
    corners = np.take(local, rows)
    clip = raster.clip_coordinates(camera.clip_from_world, np.take(geometry.positions, used, axis=0), n_threads)
    projected = raster.project_vertices(clip, w, h)
    chunk = np.searchsorted(valid, subset) // raster.TRIANGLES_PER_CHUNK
    starts = np.concatenate([[0], np.flatnonzero(np.diff(chunk)) + 1]).astype(np.int64)
    codes = projected[0]
    either = np.take(codes, corners[:, 0]) | np.take(codes, corners[:, 1]) | np.take(codes, corners[:, 2])
    clipped = np.maximum.reduceat((either & raster.CLIPPED) != 0, starts).tolist() if len(subset) else []
    # Runs joined into one call of the rasterizer while no run before the last has a triangle it
    # clips (which it would draw after the others of its chunk), and a last run that has lies in the
    # call's first chunk (the rasterizer's chunks of a call without clipped triangles draw in order).
    runs, bounds = [], (starts.tolist() + [len(subset)]) if len(subset) else []
    for r in range(len(bounds) - 1):
        a, b = bounds[r], bounds[r + 1]
        if runs and not runs[-1][2] and (not clipped[r] or b - runs[-1][0] <= raster.TRIANGLES_PER_CHUNK):
            runs[-1] = (runs[-1][0], b, clipped[r])
        else:
            runs.append((a, b, clipped[r]))
    runs = [(a, b) for a, b, _ in runs]
    parts = min(n_threads, len(runs), 1 + ZBUFFER_PARTS_BYTES // max(16 * w * h, 1))
    per = max(-(-len(runs) // max(parts, 1)), 1)
    groups = [runs[a:a + per] for a in range(0, len(runs), per)]

    def part(group, tick):
        # raster.zbuffer's depth test, over the group's runs in order.
        depth = np.full(w * h, np.inf)
        tri = np.full(w * h, -1, dtype=np.int64)
        for j, (a, b) in enumerate(group):
            raster.draw(tri, depth, raster.fragments(clip, w, h, ids=subset[a:b], triangles=corners[a:b],
                                                     projected=projected))
            tick((j + 1) / len(group))
        return tri, depth

    buffers = threads.polled_map(part, groups, len(groups), progress) if groups else \
        [(np.full(w * h, -1, dtype=np.int64), np.full(w * h, np.inf))]
    out = buffers[0]
    for later in buffers[1:]:
        out = raster.join_zbuffers(out, later)
    return out[0], out[1], clip, corners, used


def camera_pass(geometry, camera, progress=None, cutout=None, n_threads=1, rays=None, subset=None):
    """Rasterize the scene from ``camera`` and reconstruct the visible surface.

    Per covered sample, the triangle's plane functions (:func:`triangle_planes`)
    give the barycentrics and the depth along the sample's ray, so the hit
    point lies exactly on the ray.  Barycentrics a hair outside the triangle
    (vertex snapping) are clamped to it, and so is a depth a hair in front of
    the near plane (to the near plane).  The per-sample work runs on
    coordinate-major (3, n) blocks, which NumPy streams far faster than
    (n, 3) rows.

    ``progress(fraction, message)`` (optional; may raise core.Cancelled) is
    called per chunk of the z-buffer's triangles (:func:`core.raster.fragments`)
    and per block of SAMPLES_PER_CHUNK samples.  ``n_threads`` (resolved,
    :func:`core.threads.resolve`): the z-buffer is drawn in that many parts
    of the triangles side by side (:func:`_zbuffer`), the planes and the
    blocks of samples are spread over as many threads; the result is the
    same to the bit for any count.

    ``cutout``: a :class:`core.alpha.Cutout` (None: no material is alpha-tested),
    whose z-buffer discards the fragments that are not surface (drawn in one
    part: its alpha test projects the vertices of its own).

    ``rays``: the geometry's :class:`core.shadows.raytrace.EmbreeScene`, or
    None (rasterize).  With it, each sample's triangle is the nearest hit of
    one ray through the sample's centre between the near and the far plane
    (:func:`_cast_rays`) instead of the z-buffer's; everything after that
    (the planes, the reconstruction) is the same, so the two paths differ
    only where they pick another triangle: on shared edges (the rasterizer's
    fill rule against Embree's watertight float32 test), at silhouettes,
    where two surfaces tie in depth, and within float32 rounding of the near
    and the far plane.  ``zbuffer`` is then made from the reconstructed
    depth (z_ndc of the hit point, which the rasterizer's depth plane gives
    to within its vertex snapping; the shadow volumes' evaluation offset
    covers that, :func:`core.shadows.volume.evaluation_offset`).  Not with
    ``cutout`` (the alpha test needs the rasterizer's fragments).

    ``subset``: (K,) int64 ascending global indices of valid triangles that
    hold every valid triangle able to cover a sample (a cube map's face,
    culled to its frustum: :func:`core.reflections.face_triangles`), or
    None.  Rasterized without a cutout, only they are transformed, drawn
    and set up (:func:`_subset_zbuffer`); the surface is the full pass's to
    the bit.  Ignored with ``rays`` or ``cutout``.
    """
    def report(a, b):                      # this pass's part [a, b] of the progress
        return None if progress is None else lambda f, m: progress(a + (b - a) * f, "visibility")

    w, h = camera.width, camera.height
    clip_from_world = camera.clip_from_world
    valid = np.nonzero(geometry.valid)[0]
    if subset is not None and (rays is not None or cutout is not None):
        subset = None
    if subset is not None:
        tri_buf, zbuf, clip, corners, used = _subset_zbuffer(geometry, camera, subset, valid, report(0.0, 0.8),
                                                             n_threads)
    else:
        clip = _clip_coordinates(clip_from_world, geometry.positions, report(0.0, 0.02), n_threads)  # (V, 4)
        triangles = _valid_triangles(geometry.triangles, valid, report(0.02, 0.05))
        if rays is not None and cutout is None:
            tri_buf, zbuf = _cast_rays(rays, camera, valid, report(0.05, 0.8), n_threads), None
        elif cutout is None:
            tri_buf, zbuf = _zbuffer(clip, w, h, valid, triangles, report(0.05, 0.8), n_threads)
        else:
            tri_buf, zbuf = cutout.zbuffer(clip, w, h, ids=valid, triangles=triangles, progress=report(0.05, 0.8))
        del triangles
    index = np.nonzero(tri_buf >= 0)[0]
    tri = tri_buf[index]
    if progress is not None:
        progress(0.8, "visibility")
    k = len(index)
    bary = np.empty((3, k))
    position = np.empty((3, k))
    distance = np.empty(k)
    view_dir = np.empty((3, k))
    back = np.empty(k, dtype=bool)
    # Planes of the visible triangles only (often far fewer than all).
    seen = np.zeros(len(geometry.triangles), dtype=bool)
    seen[tri] = True
    visible = np.nonzero(seen)[0]
    slot = np.zeros(len(seen), dtype=np.int64)
    slot[visible] = np.arange(len(visible))
    if progress is not None:
        progress(0.8, "visibility")
    if subset is not None:      # the visible triangles' corners among the used vertices (clip's rows)
        rows_visible = np.take(corners, np.searchsorted(subset, visible), axis=0)
        corner_positions = geometry.positions if camera.projection == "perspective" else \
            np.take(geometry.positions, used, axis=0)
    else:
        rows_visible, corner_positions = geometry.triangles[visible], geometry.positions
    planes, front = triangle_planes(camera, clip, rows_visible, corner_positions,
                                    progress=report(0.8, 0.85), n_threads=n_threads)
    eye = camera.eye[:, None]
    perspective = camera.projection == "perspective"
    ax, ay, az = camera_steps(camera)
    near = float(camera.near)
    # A triangle the near plane cut is drawn with its cut corners snapped to the
    # subpixel grid, so a sample up to 1/512 pixel past the cut is covered and its
    # plane, extrapolated, puts it a hair in front of the near plane (negative
    # depth with near = 0).  The nearest point of the cut triangle there is on the
    # near plane: the depth is clamped to it (as the shadow volumes' thresholds
    # are, :func:`core.shadows.volume.depth_threshold`); the sample stays covered,
    # since the z-buffer every pass shares covers it.

    # The NDC x of each pixel column and y of each row (what every sample of that column or row has).
    x_ndc = (np.arange(w) + 0.5) * (2.0 / w) - 1.0
    y_ndc = 1.0 - (np.arange(h) + 0.5) * (2.0 / h)
    if zbuf is None:               # cast rays: z_ndc from the reconstructed depth, made when read
        camera_depth = np.empty(k)
        kept = dict(_camera_depth=camera_depth)
    else:
        camera_depth = None
        kept = dict(zbuffer=zbuf)

    def reconstruct(span):                 # one cache-sized block of samples; blocks are independent
        sl = slice(*span)
        idx = index[sl]
        s_ = np.take(slot, tri[sl])
        # Each sample's image row and column.  The samples are in image order, so a block spans
        # a few whole rows: each row's samples are one run (its start found by a search), which
        # gives the rows with one repeat (an int64 division per sample costs 17 ns).
        r0, r1 = int(idx[0]) // w, int(idx[-1]) // w + 1
        starts = np.searchsorted(idx, np.arange(r0, r1 + 1) * w)
        row = np.repeat(np.arange(r0, r1), np.diff(starts))
        col = idx - row * w
        x = np.take(x_ndc, col)
        y = np.take(y_ndc, row)
        g = np.take(planes, s_, axis=1)                            # (12, n)
        e = g[0:4] * x
        e += g[4:8] * y
        e += g[8:12]
        b = bary[:, sl]
        if perspective:
            inv = 1.0 / e[3]                                       # W = camera-space depth
            np.multiply(e[:3], inv, out=b)
            depth = np.maximum(inv, near, out=inv if camera_depth is None else camera_depth[sl])
            d = ax * x                                             # ray direction at depth 1
            d += ay * y
            d += az
            length = d[0] * d[0]
            length += d[1] * d[1]
            length += d[2] * d[2]
            np.sqrt(length, out=length)
            # Written in place, in the order of eye + depth d, depth |d| and d / -|d| (the same bits).
            np.multiply(d, depth, out=position[:, sl])
            position[:, sl] += eye
            np.multiply(depth, length, out=distance[sl])
            np.negative(length, out=length)
            np.divide(d, length, out=view_dir[:, sl])
        else:
            depth = np.maximum(e[3], near, out=None if camera_depth is None else camera_depth[sl])
            b[...] = e[:3]
            position[:, sl] = eye + ax * x + ay * y + az * depth
            distance[sl] = depth
            view_dir[:, sl] = -az
        outside = np.flatnonzero((b[0] < 0.0) | (b[1] < 0.0) | (b[2] < 0.0))
        if len(outside):
            c = np.maximum(b[:, outside], 0.0)
            b[:, outside] = c / np.maximum(c.sum(0), 1e-300)
        np.logical_not(np.take(front, s_), out=back[sl])

    threads.parallel_map(reconstruct, [(a, min(a + SAMPLES_PER_CHUNK, k)) for a in range(0, k, SAMPLES_PER_CHUNK)],
                         n_threads, report(0.85, 1.0))
    return Surface(width=w, height=h, index=index, tri=tri, bary=bary, position=position,
                   distance=distance, view_dir=view_dir, back=back, face_normal=geometry.face_normal,
                   tri_buffer=tri_buf, clip_from_world=clip_from_world, camera=camera,
                   _visible=visible, **kept)


def screen_barycentrics(surface, geometry):
    """Screen-space linear barycentrics (slide 54's "screen space" interpolation), (3, K).

    Computed from the projected corners in pixel space.  Where a triangle has
    a corner behind the camera (w <= 0) its projection is not a triangle, and
    the perspective-correct barycentrics are kept instead.  Coordinate rows,
    like ``surface.bary``.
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
    bary = np.clip(np.stack([1.0 - u - v, u, v]), 0.0, 1.0)
    bary /= np.maximum(bary.sum(0), 1e-300)
    return np.where(ok, bary, surface.bary)
