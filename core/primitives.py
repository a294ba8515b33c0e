"""Procedural meshes for the built-in demo, tests and benchmarks.

Each returns (vertices (V, 3) float64, triangles (F, 3) int64), counter-
clockwise seen from outside, closed where the shape is closed (sphere, box,
torus share vertices along seams, so the meshes are 2-manifolds that shadow
volumes can use).
"""

from __future__ import annotations

import numpy as np


def plane(size=1.0, divisions=1):
    """A square in the XY plane, normal +Z, side ``size``, divisions^2 quads."""
    n = divisions + 1
    g = np.linspace(-size / 2, size / 2, n)
    x, y = np.meshgrid(g, g, indexing="xy")
    verts = np.stack([x.ravel(), y.ravel(), np.zeros(n * n)], axis=1)
    i, j = np.meshgrid(np.arange(divisions), np.arange(divisions), indexing="xy")
    a = (j * n + i).ravel()
    b, c, d = a + 1, a + n, a + n + 1
    tris = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
    return verts, tris.astype(np.int64)


def box(size=(1.0, 1.0, 1.0)):
    """An axis-aligned box centred at the origin: 8 shared vertices, 12 triangles."""
    sx, sy, sz = (np.asarray(size, dtype=float) / 2)
    verts = np.array([[x, y, z] for z in (-sz, sz) for y in (-sy, sy) for x in (-sx, sx)])
    tris = np.array([
        [0, 2, 1], [1, 2, 3],   # bottom (-z)
        [4, 5, 6], [5, 7, 6],   # top (+z)
        [0, 1, 4], [1, 5, 4],   # -y
        [2, 6, 3], [3, 6, 7],   # +y
        [0, 4, 2], [2, 4, 6],   # -x
        [1, 3, 5], [3, 7, 5],   # +x
    ], dtype=np.int64)
    return verts, tris


def uv_sphere(radius=1.0, segments=32, rings=16):
    """A closed UV sphere with single pole vertices (a 2-manifold)."""
    theta = np.linspace(0, np.pi, rings + 1)[1:-1]                 # interior rings
    phi = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    ring = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1).reshape(-1, 3)
    verts = np.concatenate([[[0, 0, 1]], ring, [[0, 0, -1]]]) * radius
    top, bottom = 0, len(verts) - 1

    def idx(r, s):
        return 1 + r * segments + (s % segments)

    s = np.arange(segments)
    tris = [np.stack([np.full(segments, top), idx(0, s), idx(0, s + 1)], 1)]
    for r in range(rings - 2):   # per ring (a few dozen), vectorized over segments
        a, b = idx(r, s), idx(r, s + 1)
        c, d = idx(r + 1, s), idx(r + 1, s + 1)
        tris += [np.stack([a, c, d], 1), np.stack([a, d, b], 1)]
    r = rings - 2
    tris.append(np.stack([idx(r, s), np.full(segments, bottom), idx(r, s + 1)], 1))
    return verts, np.concatenate(tris).astype(np.int64)


def icosphere(radius=1.0, subdivisions=2):
    """A closed icosphere (nearly uniform triangles)."""
    t = (1 + 5 ** 0.5) / 2
    v = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
                  [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], dtype=float)
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
                  [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
                  [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]], dtype=np.int64)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    for _ in range(subdivisions):
        edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        uniq, inv = np.unique(edges, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        mid = v[uniq[:, 0]] + v[uniq[:, 1]]
        mid /= np.linalg.norm(mid, axis=1, keepdims=True)
        m = len(v) + inv.reshape(3, -1).T           # (F, 3): midpoints of edges 01, 12, 20
        v = np.concatenate([v, mid])
        a, b, c = f[:, 0], f[:, 1], f[:, 2]
        m01, m12, m20 = m[:, 0], m[:, 1], m[:, 2]
        f = np.concatenate([np.stack([a, m01, m20], 1), np.stack([b, m12, m01], 1),
                            np.stack([c, m20, m12], 1), np.stack([m01, m12, m20], 1)])
    return v * radius, f


def torus(major=1.0, minor=0.35, segments=48, sides=24):
    """A closed torus around the Z axis."""
    u = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    w = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    uu, ww = np.meshgrid(u, w, indexing="ij")
    r = major + minor * np.cos(ww)
    verts = np.stack([r * np.cos(uu), r * np.sin(uu), minor * np.sin(ww)], axis=-1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(segments), np.arange(sides), indexing="ij")
    a = i * sides + j
    b = ((i + 1) % segments) * sides + j
    c = ((i + 1) % segments) * sides + (j + 1) % sides
    d = i * sides + (j + 1) % sides
    tris = np.concatenate([np.stack([a.ravel(), b.ravel(), c.ravel()], 1),
                           np.stack([a.ravel(), c.ravel(), d.ravel()], 1)])
    return verts, tris.astype(np.int64)


def translate_scale(translation=(0, 0, 0), scale=(1, 1, 1)):
    """A (4, 4) world_from_object matrix: scale, then translate."""
    m = np.diag([*np.broadcast_to(np.asarray(scale, float), (3,)), 1.0])
    m[:3, 3] = translation
    return m
