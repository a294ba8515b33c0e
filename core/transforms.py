"""The 4x4 matrices of the camera and of the lights' maps, in one place.

OpenGL/Blender conventions: a view looks down its -Z with +Y up; clip space
is x, y, z in [-w, w].  Names say both ends of a transform
(``clip_from_view``, ``view_from_world``), as in pbrt.  Used by
:class:`core.scene.Camera`, the shadow maps (:mod:`core.shadows.shadow_map`)
and the perspective shadow maps (:mod:`core.shadows.psm`).
"""

from __future__ import annotations

import numpy as np

from .raster import blocked_product


def view_axes(forward, up):
    """Unit right, up and back (-forward) axes of a view looking along ``forward``, three (3,) float64.

    ``up`` is a hint: the true up is made orthogonal to ``forward``.  Raises
    ValueError when ``up`` is parallel to ``forward``.
    """
    f = np.asarray(forward, dtype=np.float64)
    f = f / np.linalg.norm(f)
    right = np.cross(f, up)
    length = np.linalg.norm(right)
    if length < 1e-9:
        raise ValueError("up is parallel to the view direction")
    right /= length
    return right, np.cross(right, f), -f


def world_from_view(eye, forward, up):
    """world_from_view (4, 4): the placement of a view at ``eye`` looking along ``forward``."""
    right, true_up, back = view_axes(forward, up)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, true_up, back, eye
    return m


def view_from_world(eye, forward, up=None):
    """view_from_world (4, 4): a view at ``eye`` looking along ``forward`` (a light's, say).

    The up hint is the world axis least parallel to ``forward`` unless given.
    """
    f = np.asarray(forward, dtype=np.float64)
    if up is None:
        up = np.eye(3)[int(np.argmin(np.abs(f / np.linalg.norm(f))))]
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = view_axes(f, up)
    m[:3, 3] = -m[:3, :3] @ np.asarray(eye, dtype=np.float64)
    return m


def perspective(tan_half, near, far, aspect=1.0):
    """clip_from_view (4, 4) of a frustum of vertical half-angle atan(tan_half), width / height ``aspect``."""
    t = 1.0 / tan_half
    p = np.zeros((4, 4))
    p[0, 0] = t / aspect
    p[1, 1] = t
    p[2, 2] = -(far + near) / (far - near)
    p[2, 3] = -2.0 * far * near / (far - near)
    p[3, 2] = -1.0
    return p


def infinite_perspective(tan_half, near, aspect=1.0):
    """clip_from_view (4, 4) of :func:`perspective` with its far plane at infinity (PSM's virtual camera)."""
    t = 1.0 / tan_half
    p = np.zeros((4, 4))
    p[0, 0] = t / aspect
    p[1, 1] = t
    p[2, 2] = -1.0
    p[2, 3] = -2.0 * near
    p[3, 2] = -1.0
    return p


def orthographic(half, near, far, aspect=1.0):
    """clip_from_view (4, 4) of a box of half-height ``half``, width / height ``aspect``."""
    p = np.eye(4)
    p[0, 0] = 1.0 / (half * aspect)
    p[1, 1] = 1.0 / half
    p[2, 2] = -2.0 / (far - near)
    p[2, 3] = -(far + near) / (far - near)
    return p


def affine(m, points):
    """Points (K, 3) through the affine part of the (4, 4) matrix ``m``, (K, 3).

    The 3x3 block is copied to a contiguous array first: with a strided view of
    ``m`` the product takes NumPy's slow path; it runs in blocks
    (:func:`core.raster.blocked_product`), which wake no OpenBLAS threads.
    """
    return blocked_product(points, np.ascontiguousarray(m[:3, :3].T)) + m[:3, 3]
