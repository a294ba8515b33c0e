"""A slow, obviously-right rasterizer: loops over triangles and pixels.

It shares only the vertex snapping with ``core.raster`` (both snap to
1/256 pixel, as GPUs do); coverage is decided per pixel centre with the
textbook edge test and the top-left rule spelled out in words:
a pixel centre exactly on an edge is inside only if that edge is a *top*
edge (exactly horizontal, the triangle lies below it) or a *left* edge (not
horizontal, the triangle lies to its right).
"""

import numpy as np

S = 256


def _snap(v):
    return int(round(v * S))


def covered_pixels(screen_triangles, width, height):
    """screen_triangles: iterable of 3 (x, y) corners in pixels (y down).

    Returns a list of (triangle index, pixel index y * width + x).
    """
    out = []
    for t, tri in enumerate(screen_triangles):
        p = [(_snap(x), _snap(y)) for x, y in tri]
        (ax, ay), (bx, by), (cx, cy) = p
        area = (bx - ax) * (cy - ay) - (cx - ax) * (by - ay)
        if area == 0:
            continue
        if area < 0:
            p = [p[0], p[2], p[1]]
        edges = [(p[0], p[1], p[2]), (p[1], p[2], p[0]), (p[2], p[0], p[1])]
        xs = [q[0] for q in p]
        ys = [q[1] for q in p]
        x0 = max(int(np.floor(min(xs) / S)) - 1, 0)
        x1 = min(int(np.ceil(max(xs) / S)) + 1, width - 1)
        y0 = max(int(np.floor(min(ys) / S)) - 1, 0)
        y1 = min(int(np.ceil(max(ys) / S)) + 1, height - 1)
        for py in range(y0, y1 + 1):
            for px in range(x0, x1 + 1):
                qx, qy = px * S + S // 2, py * S + S // 2
                inside = True
                for (ex, ey), (fx, fy), (ox, oy) in edges:
                    e = (fx - ex) * (qy - ey) - (fy - ey) * (qx - ex)
                    if e > 0:
                        continue
                    if e < 0:
                        inside = False
                        break
                    # On the edge: the top-left rule.
                    if ey == fy:
                        top = oy > ey                  # triangle below a horizontal edge
                        if not top:
                            inside = False
                            break
                    else:
                        # x of the edge at the opposite corner's height vs the corner's x
                        x_edge = ex + (fx - ex) * (oy - ey) / (fy - ey)
                        left = ox > x_edge             # triangle to the right of the edge
                        if not left:
                            inside = False
                            break
                if inside:
                    out.append((t, py * width + px))
    return out


def sample_rays(camera, xs, ys):
    """World-space camera rays through sample positions (pixel units, +0.5 = centre).

    Built from the camera's field of view and axes, independently of the
    projection matrix the camera pass uses.  Returns (origin (K, 3),
    direction (K, 3) unit).
    """
    w, h = camera.width, camera.height
    x_ndc = np.asarray(xs) / w * 2.0 - 1.0
    y_ndc = 1.0 - np.asarray(ys) / h * 2.0
    r = camera.world_from_camera[:3, :3]
    if camera.projection == "perspective":
        t = np.tan(np.radians(camera.fov_deg) / 2.0)
        d_cam = np.stack([x_ndc * t * camera.aspect, y_ndc * t, -np.ones_like(x_ndc)], axis=1)
        direction = d_cam @ r.T
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        origin = np.broadcast_to(camera.eye, direction.shape)
    else:
        hh = camera.ortho_height / 2.0
        o_cam = np.stack([x_ndc * hh * camera.aspect, y_ndc * hh, np.zeros_like(x_ndc)], axis=1)
        origin = o_cam @ r.T + camera.eye
        direction = np.broadcast_to(camera.forward, origin.shape)
    return origin, direction
