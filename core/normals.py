"""Normals: face normals, vertex normals (slide 50) and the normal matrix (slide 48).

Vertex normals are estimated in object space and carried to world space by
the normal matrix (M^T)^-1 of the object's transform, as slide 48 derives
from the transformed plane equation.  Under non-uniform scale this is what
keeps a normal perpendicular to its surface; transforming the normal with M
itself would tilt it.
"""

from __future__ import annotations

import numpy as np

from .raster import blocked_product

WEIGHTINGS = ("uniform", "area", "inverse_area", "angle")


def normal_matrix(world_from_object):
    """The 3x3 normal matrix (M^T)^-1 of an affine (4, 4) transform (slide 48).

    A mirror (negative determinant) needs no extra sign: (M^T)^-1 maps an
    outward normal of the mirrored surface to the outward side again.
    """
    m = np.asarray(world_from_object, dtype=np.float64)[:3, :3]
    return np.linalg.inv(m).T


def normal_matrices(transforms):
    """The normal matrices (M, 3, 3) of M affine (4, 4) transforms, and their 3x3 parts'
    determinants (M,): :func:`normal_matrix` and ``np.linalg.det`` of each, to the bit.

    One batched LAPACK call each instead of one per matrix (NumPy's stacked
    ``inv`` and ``det`` run the very routine of a single matrix on each
    one); each call costs microseconds, or milliseconds when it wakes
    OpenBLAS's threads among others busy.
    """
    if not len(transforms):
        return np.zeros((0, 3, 3)), np.zeros(0)
    m = np.asarray(transforms, dtype=np.float64)[:, :3, :3]
    return np.linalg.inv(m).transpose(0, 2, 1), np.linalg.det(m)


def normalize(v, eps=1e-30):
    """Rows of ``v`` scaled to unit length; zero rows stay zero.

    v : (..., 3) float.  Returns the same shape and dtype.
    """
    n = np.sqrt(np.einsum("...i,...i->...", v, v))
    return v / np.maximum(n, eps)[..., None]


def transform_normals(normal_mat, normals):
    """Object-space normals (..., 3) to unit world-space normals by the (3, 3) normal matrix
    ``normal_mat`` (:func:`normal_matrix`, or a row of :func:`normal_matrices`).  The product runs
    in blocks (:func:`core.raster.blocked_product`): a mesh's 30k normals or more would wake
    OpenBLAS's threads."""
    return normalize(blocked_product(normals, normal_mat.T))


def _columns(vertices):
    """(V, 3) points as a contiguous (3, V) array: per-coordinate rows stream fast."""
    return np.ascontiguousarray(np.asarray(vertices, dtype=np.float64).T)


def face_cross(vertices_t, triangles):
    """(b - a) x (c - a) per triangle as a (3, F) array, from (3, V) vertex rows."""
    a = np.take(vertices_t, triangles[:, 0], axis=1)
    e1 = np.take(vertices_t, triangles[:, 1], axis=1) - a
    e2 = np.take(vertices_t, triangles[:, 2], axis=1) - a
    return np.stack([e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]])


def unit_columns(v, eps=1e-30):
    """(3, N) vectors scaled to unit length, and their lengths (N,); zero stays zero."""
    length = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    return v / np.maximum(length, eps), length


def face_normals(vertices, triangles):
    """Unit face normals and twice the areas.

    vertices : (V, 3) float64; triangles : (F, 3) int64.
    Returns (normals (F, 3), double_area (F,)); a zero-area triangle gets a
    zero normal and area 0 (the rasterizer skips it).
    """
    n, double_area = unit_columns(face_cross(_columns(vertices), np.asarray(triangles)))
    return np.ascontiguousarray(n.T), double_area


def corner_angles(vertices, triangles):
    """Opening angle at each corner of each triangle, (F, 3) float64 radians."""
    p = [np.take(vertices, triangles[:, i], axis=0) for i in range(3)]
    out = np.empty(triangles.shape, dtype=np.float64)
    for i in range(3):  # three corners, not a loop over triangles
        e1 = normalize(p[(i + 1) % 3] - p[i])
        e2 = normalize(p[(i + 2) % 3] - p[i])
        out[:, i] = np.arccos(np.clip(np.einsum("ij,ij->i", e1, e2), -1.0, 1.0))
    return out


def vertex_normals(vertices, triangles, weighting="area"):
    """Vertex normals averaged from the incident faces (slide 50).

    n_v = normalize( sum_f w_f n_f ) over the faces f around vertex v, with
    w_f = 1 ("uniform"), the face area ("area"; the slide's sum of cross
    products), 1 / area ("inverse_area"), or the opening angle of f at v
    ("angle").  Zero-area faces contribute nothing with every weighting.

    vertices : (V, 3) float64; triangles : (F, 3) int64.
    Returns (V, 3) float64; a vertex without faces gets a zero normal.
    """
    n_f, dbl = face_normals(vertices, triangles)
    return np.ascontiguousarray(vertex_normal_sums(vertices, triangles, weighting, n_f.T, dbl)[0].T)


def vertex_normal_sums(vertices, triangles, weighting, n_f, dbl):
    """Unit vertex normals (3, V) and the lengths of their weighted sums (V,).

    n_f : (3, F) unit face normals; dbl : (F,) twice the face areas.  See
    :func:`vertex_normals`.
    """
    if weighting not in WEIGHTINGS:
        raise ValueError(f"normal_weighting: must be one of {', '.join(WEIGHTINGS)}; got {weighting!r}")
    triangles = np.asarray(triangles)
    valid = dbl > 0
    if weighting == "uniform":
        w = valid.astype(np.float64)
    elif weighting == "area":
        w = 0.5 * dbl
    elif weighting == "inverse_area":
        w = np.where(valid, 1.0 / np.where(valid, 0.5 * dbl, 1.0), 0.0)
    else:
        w = np.where(valid[:, None], corner_angles(vertices, triangles), 0.0).T      # (3 corners, F)
    nv = len(vertices)
    corners = np.ascontiguousarray(triangles.T)                   # (3, F): each corner's vertex ids
    acc = np.zeros((3, nv), dtype=np.float64)
    for k in range(3):  # per coordinate and corner: bincount is the fast scatter-add
        contrib = w * n_f[k]                                      # (F,) or (3 corners, F)
        for c in range(3):
            acc[k] += np.bincount(corners[c], weights=contrib if contrib.ndim == 1 else contrib[c], minlength=nv)
    return unit_columns(acc)
