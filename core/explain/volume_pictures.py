"""Pictures that explain stencil shadow volumes (slides 64 to 78).

- :func:`stencil_heatmap`: the stencil count of one light per pixel (slides
  69 to 71: the number of volume faces entered minus left before the
  visible surface; 0 = lit).  Symmetric colours: positive counts warm,
  negative ones (z-pass with the camera inside a volume, slide 73) cool.
- :func:`volume_overlay`: the shadow volumes drawn translucent over the
  rendered scene, like slides 66 and 67: every silhouette quad in front of
  the visible surface darkens the pixel towards a tint, so the overdraw is
  visible.  The quads are cut at the scene's bounding box (slide 78: "large
  enough to extend the shadow volume out of the scene").
- :func:`silhouette_overlay`: the silhouette edges of one light (slide 65)
  drawn over the scene, visible edges bright and hidden ones dim.
- :func:`light_samples_picture`: a light with a size as the volumes see it:
  its K points (an inset drawing of the light, each point in its own colour,
  and the points themselves where the camera sees them) and the outline of
  each point's hard shadow in that colour, over the averaged S in grey.

Each takes a core.Scene and optionally a :class:`core.Renderer` (to reuse
its passes) or a :class:`core.Result` (its colour is the background
picture), and returns a linear float32 (H, W, 3) image at the scene
camera's resolution, ready for :func:`core.image.write_image` and
:func:`core.grid.compose_grid`.
"""

from __future__ import annotations

import numpy as np

from .. import raster
from ..grid import heatmap
from ..render import Renderer
from ..scene import AreaLight, DirectionalLight
from ..shadows import light_samples
from ..shadows import volume as vol
from ..shadows.reach import reached_samples
from ..text import draw_text, scale_for, text_size
from . import check_light, flip_if_mirrored, surface_pixels

VOLUME_TINT = (1.0, 0.8, 0.15)        # slide 66's yellowish volumes
SILHOUETTE_COLOR = (1.0, 0.15, 0.05)
HIDDEN_SILHOUETTE_COLOR = (0.35, 0.08, 0.05)


def _renderer(scene, renderer, result, options):
    if renderer is not None:
        return renderer
    s = 1 if result is None else int(result.settings.get("supersampling", 1))
    return Renderer(scene, supersampling=s, shadow_options=options)


def _base(renderer, result):
    if result is not None:
        return np.asarray(result.color, dtype=np.float32)
    return renderer.render(shadows="shadow_volume").color


def stencil_count(scene, light=0, options=None, renderer=None):
    """The stencil count of one light per pixel, (H, W) int32 (0 on background), on the Result's pixels.

    Returns (count, z_fail (M,) bool): the meshes counted with z-fail.
    """
    i = check_light(scene, light)
    r = _renderer(scene, renderer, None, options)
    surf = r.surface()
    n = surf.width * surf.height
    full = np.zeros(n, dtype=np.int32)
    z_fail = np.zeros(len(scene.meshes), dtype=bool)
    if surf.count:
        opts = dict(r.shadow_options if options is None else options)
        counts = vol.stencil_counts(scene, r.base_geometry, surf, opts, lights=[i], topo=r.shadow_state().topology())
        full[surf.index] = counts.count[0]
        z_fail = counts.z_fail[0]
    return surface_pixels(r, full), z_fail


def stencil_heatmap(scene, light=0, options=None, renderer=None, legend=False, scale=None, label=True, counts=None):
    """The stencil count of one light as a heat map, (H, W, 3) float32 (larger with ``legend``).

    Colour map "coolwarm" from -c to +c, c = the largest |count| (at least
    1): 0 (lit) is the neutral middle, shadows are warm, negative counts
    (only z-pass with the camera inside a volume produces them) are cool.
    ``scale``: the legend's font scale (None: :func:`core.text.scale_for`
    of the width); ``label``: False leaves the line under the legend out
    (:func:`stencil_label`, for a caption that says it instead); ``counts``:
    what :func:`stencil_count` returned for these arguments, to reuse it.
    """
    count, z_fail = stencil_count(scene, light, options, renderer) if counts is None else counts
    c = max(int(np.abs(count).max(initial=0)), 1)
    text = stencil_label(scene.lights[check_light(scene, light)].name, z_fail) if label else ""
    return heatmap(count.astype(np.float64), vmin=-c, vmax=c, name="coolwarm", label=text, legend=legend,
                   scale=scale)


def stencil_label(light_name, z_fail):
    """What :func:`stencil_heatmap` shows: "stencil count, light 'sun' (z-pass)" (no light for None)."""
    z_fail = np.asarray(z_fail, dtype=bool)
    order = "z-fail" if z_fail.all() and len(z_fail) else ("z-pass" if not z_fail.any() else "z-pass + z-fail")
    return f"stencil count, light {light_name!r} ({order})" if light_name is not None else f"stencil count ({order})"


def _display_volume(scene, r, i):
    """Light i's silhouette quads, cut at the scene's bounding box, in clip space."""
    g = r.base_geometry
    surf = r.surface()
    box = np.stack([g.bounds[0], g.bounds[1]]) + np.array([[-1.0], [1.0]]) * 1e-3 * g.scale
    return vol.light_volume(g, scene.lights[i], surf.clip_from_world, surf.camera, "z_pass",
                            topo=r.shadow_state().topology(), z_pass_box=box)


def volume_overlay(scene, light=0, options=None, renderer=None, result=None, tint=VOLUME_TINT, opacity=0.22):
    """Shadow volumes drawn translucent over the scene (slides 66 and 67), (H, W, 3) float32.

    Every silhouette quad of ``light`` in front of the visible surface (or
    over the background) is one translucent layer: with n layers a pixel
    becomes base (1 - a)^n + tint (1 - (1 - a)^n), a = ``opacity``.
    """
    i = check_light(scene, light)
    r = _renderer(scene, renderer, result, options)
    base = _base(r, result)
    surf = r.surface()
    volume = _display_volume(scene, r, i)
    n = surf.width * surf.height
    layers = np.zeros(n, dtype=np.float64)
    for frag in raster.fragments(volume.clip, surf.width, surf.height, clip_far=False):
        front = frag.depth < surf.zbuffer[frag.pixel]
        layers += np.bincount(frag.pixel[front], weights=volume.weight[frag.tri[front]].astype(np.float64),
                              minlength=n)
    keep = surface_pixels(r, (1.0 - float(opacity)) ** layers, "mean")[..., None]
    return (base * keep + np.asarray(tint, dtype=np.float32) * (1.0 - keep)).astype(np.float32)


def _clip_segments(a, b):
    """Cut clip-space segments (S, 4) to the near plane z >= -w; returns (a, b, alive)."""
    da, db = a[:, 2] + a[:, 3], b[:, 2] + b[:, 3]
    alive = (da >= 0) | (db >= 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.clip(da / (da - db), 0.0, 1.0)
    cut = a + t[:, None] * (b - a)
    a = np.where((da < 0)[:, None], cut, a)
    b = np.where((db < 0)[:, None], cut, b)
    return a, b, alive


def silhouette_overlay(scene, light=0, options=None, renderer=None, result=None, color=SILHOUETTE_COLOR,
                       hidden_color=HIDDEN_SILHOUETTE_COLOR, thickness=2):
    """The silhouette edges of one light drawn over the scene (slide 65), (H, W, 3) float32.

    Each edge is projected and sampled at every pixel step along its screen
    extent (all edges at once); a sample in front of the visible surface (or
    within 1% of the scene size behind it: the edge lies on that surface)
    is drawn in ``color``, a hidden one in ``hidden_color``.  ``thickness``
    in pixels (1 to 5).
    """
    if isinstance(thickness, bool) or thickness not in (1, 2, 3, 4, 5):
        raise ValueError(f"thickness: must be 1 to 5 pixels, got {thickness!r}")
    i = check_light(scene, light)
    r = _renderer(scene, renderer, result, options)
    # Drawn in the camera pass's frame (where the edges are projected and the
    # z-buffer lives), then flipped back onto the Result for a mirrored camera.
    image = flip_if_mirrored(r, _base(r, result)).copy()
    surf = r.surface()
    g = r.base_geometry
    cam = scene.camera
    w, h = cam.width, cam.height
    volume = _display_volume(scene, r, i)
    edges = volume.edges
    if len(edges) == 0:
        return flip_if_mirrored(r, image)
    m = cam.clip_from_world
    pos = g.positions
    ca = pos[edges[:, 0]] @ m[:, :3].T + m[:, 3]
    cb = pos[edges[:, 1]] @ m[:, :3].T + m[:, 3]
    ca, cb, alive = _clip_segments(ca, cb)
    ca, cb = ca[alive], cb[alive]
    wa, wb = np.maximum(ca[:, 3:], 1e-300), np.maximum(cb[:, 3:], 1e-300)
    pa, pb = ca[:, :3] / wa, cb[:, :3] / wb                       # NDC
    sa = np.stack([(pa[:, 0] + 1) * 0.5 * w, (1 - pa[:, 1]) * 0.5 * h, pa[:, 2]], axis=1)
    sb = np.stack([(pb[:, 0] + 1) * 0.5 * w, (1 - pb[:, 1]) * 0.5 * h, pb[:, 2]], axis=1)
    # Keep each segment's part near the screen (Liang-Barsky on the box
    # [-2, w + 2] x [-2, h + 2]) so that sample counts stay bounded.
    dlt = sb - sa
    lo, hi = np.zeros(len(sa)), np.ones(len(sa))
    for axis, size in ((0, w), (1, h)):
        for bound, sign in ((-2.0, 1.0), (size + 2.0, -1.0)):
            f0 = sign * (sa[:, axis] - bound)               # >= 0 inside
            df = sign * dlt[:, axis]
            with np.errstate(divide="ignore", invalid="ignore"):
                root = -f0 / df
            lo = np.where(df > 0, np.maximum(lo, root), lo)
            hi = np.where(df < 0, np.minimum(hi, root), hi)
            hi = np.where((df == 0) & (f0 < 0), -1.0, hi)
    ok = lo <= hi
    a = sa[ok] + lo[ok, None] * dlt[ok]
    b = sa[ok] + hi[ok, None] * dlt[ok]
    steps = np.ceil(np.abs(b[:, :2] - a[:, :2]).max(axis=1)).astype(np.int64) + 1
    owner = np.repeat(np.arange(len(a)), steps)
    start = np.cumsum(steps) - steps
    t = (np.arange(len(owner)) - start[owner]) / np.maximum(steps[owner] - 1, 1)
    p = a[owner] + t[:, None] * (b[owner] - a[owner])     # z_ndc is affine along a projected line
    x = np.floor(p[:, 0]).astype(np.int64)
    y = np.floor(p[:, 1]).astype(np.int64)
    inside = (x >= 0) & (x < w) & (y >= 0) & (y < h)
    x, y, z = x[inside], y[inside], p[inside, 2]
    zbuf = flip_if_mirrored(r, surface_pixels(r, surf.zbuffer)).reshape(-1)[y * w + x]   # the pass's frame
    fin = np.isfinite(zbuf)
    limit = np.full(len(zbuf), np.inf)
    limit[fin] = vol.depth_threshold(zbuf[fin], cam, -0.01 * g.scale)
    shown = z <= limit
    flat = image.reshape(-1, 3)
    for visible, col in ((False, hidden_color), (True, color)):    # hidden first, visible on top
        sel = shown == visible
        for dy in range(thickness):
            for dx in range(thickness):
                xx, yy = x[sel] + dx - thickness // 2, y[sel] + dy - thickness // 2
                good = (xx >= 0) & (xx < w) & (yy >= 0) & (yy < h)
                flat[yy[good] * w + xx[good]] = col
    return flip_if_mirrored(r, image)


# --------------------------------------------------------------------------
# a light with a size: its K points and their hard shadows
# --------------------------------------------------------------------------

UNUSED_POINT_COLOR = (0.25, 0.25, 0.25)     # a point no visible sample sees (it builds no volume)
LIGHT_OUTLINE_COLOR = (0.9, 0.9, 0.9)


def point_colours(k):
    """(k, 3) float32 linear RGB: k saturated hues evenly round the colour wheel (HSV, s = v = 1)."""
    h = np.arange(k, dtype=np.float64) / max(k, 1) * 6.0
    x = 1.0 - np.abs(np.mod(h, 2.0) - 1.0)
    sector = np.floor(h).astype(np.int64) % 6
    one, zero = np.ones(k), np.zeros(k)
    table = np.stack([np.stack([one, x, zero], 1), np.stack([x, one, zero], 1), np.stack([zero, one, x], 1),
                      np.stack([zero, x, one], 1), np.stack([x, zero, one], 1), np.stack([one, zero, x], 1)])
    return table[sector, np.arange(k)].astype(np.float32)


def _dot(image, x, y, colour, radius):
    """A filled square dot of half-width ``radius`` at (x, y), clipped to the image."""
    h, w = image.shape[:2]
    x0, x1 = max(int(round(x)) - radius, 0), min(int(round(x)) + radius + 1, w)
    y0, y1 = max(int(round(y)) - radius, 0), min(int(round(y)) + radius + 1, h)
    if x0 < x1 and y0 < y1:
        image[y0:y1, x0:x1] = colour


def _light_diagram(light, points, used, size, scale):
    """The inset: the light's shape seen face on, its K points as coloured dots, (size, size, 3) float32.

    Area lights in their own frame (axis_x right, axis_y up); spheres seen
    from -z of the world (the points on the far half dimmer); a sun's cone
    around the direction to the sun, its rim the half-angle.  Unused points
    are :data:`UNUSED_POINT_COLOR`.
    """
    img = np.full((size, size, 3), 0.02, dtype=np.float32)
    r = 0.36 * size                 # the drawing in the upper part, the "K = 8" label below it
    c = 0.4 * size
    k = len(points.lights)
    if points.kind == "sun" or (points.kind == "centre" and isinstance(light, DirectionalLight)):
        to_sun = -np.asarray(light.direction, dtype=np.float64)
        helper = np.array([0.0, 0.0, 1.0]) if abs(to_sun[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        t = np.cross(helper, to_sun)
        t /= np.linalg.norm(t)
        b = np.cross(to_sun, t)
        half = np.radians(0.5 * light.angle_deg)
        d = points.directions
        x, y = (t @ d) / np.sin(half), (b @ d) / np.sin(half)
        near = np.ones(k, dtype=bool)
        shape = "disk"
    elif isinstance(light, AreaLight):
        rel = points.points - np.asarray(light.position, dtype=np.float64)[:, None]
        ext = max(light.size, light.size_y)
        x, y = (light.axis_x @ rel) / (0.5 * ext), (light.axis_y @ rel) / (0.5 * ext)
        near = np.ones(k, dtype=bool)
        shape = "square" if light.shape in ("square", "rectangle") else "disk"
        sx, sy = light.size / ext, light.size_y / ext
    else:                                                   # a sphere: seen from above
        rel = points.points - np.asarray(light.position, dtype=np.float64)[:, None]
        x, y = rel[0] / light.radius, rel[1] / light.radius
        near = rel[2] >= 0
        shape = "disk"
    if shape == "disk":
        sx, sy = (1.0, 1.0) if not isinstance(light, AreaLight) else (sx, sy)
        a = np.linspace(0.0, 2.0 * np.pi, 8 * size)
        ox, oy = 0.5 * size + r * sx * np.cos(a), c - r * sy * np.sin(a)
    else:
        s_ = np.linspace(-1.0, 1.0, 4 * size)
        ones = np.ones_like(s_)
        ox = 0.5 * size + r * sx * np.concatenate([s_, s_, -ones, ones])
        oy = c - r * sy * np.concatenate([-ones, ones, s_, s_])
    inside = (ox >= 0) & (ox < size) & (oy >= 0) & (oy < size)
    img[oy[inside].astype(np.int64), ox[inside].astype(np.int64)] = LIGHT_OUTLINE_COLOR
    colours = point_colours(k)
    dot = max(1, scale)
    for i in range(k):                  # a loop over the light's few points
        colour = colours[i] if used[i] else np.asarray(UNUSED_POINT_COLOR, dtype=np.float32)
        if not near[i]:
            colour = 0.45 * colour
        _dot(img, 0.5 * size + r * x[i], c - r * y[i], colour, dot)
    return img


def light_samples_picture(scene, light=0, options=None, renderer=None, scale=None):
    """The light's K points and their K hard shadows (slides 64 to 78 for a light with a size).

    The shadow volumes replace a light with a size by K hard lights
    (:func:`core.shadows.volume.light_points`, K = ``volume_light_samples``)
    and average their stencil tests.  The picture: the averaged S in grey
    (0.05 + 0.6 S where the light reaches the surface), over it the outline
    of each point's hard shadow (where its stencil test changes between
    neighbouring pixels) in the point's colour (:func:`point_colours`); in
    the top-left corner an inset drawing of the light with its points in the
    same colours (grey: seen by no visible sample, so no volume is built);
    and the points themselves, where the camera sees them, as dots.

    Returns (image (H, W, 3) float32 on the Result's pixels, caption).
    Raises ValueError for a light without a size (it has one hard volume).
    """
    i = check_light(scene, light)
    lt = scene.lights[i]
    if not light_samples.is_soft(lt):
        raise ValueError(f"light {lt.name!r} has no size: its shadow is one hard volume")
    r = _renderer(scene, renderer, None, options)
    opts = vol._options(dict(r.shadow_options if options is None else options))
    k = opts["volume_light_samples"]
    surf = r.surface()
    state = r.shadow_state()
    cam = scene.camera
    w, h = surf.width, surf.height
    n = w * h
    reached = state.reach()[i]
    s_full = np.zeros(n)
    lit_of = {}
    points = vol.light_points(lt, k)
    if reached.any():
        samples = reached_samples(surf, reached)
        counter = vol.VolumeCounter(r.base_geometry, surf, opts, state.topology())
        kept = []
        s = vol.sampled_visibility(counter, lt, samples, k, keep=kept)
        s_full[surf.index[samples.index]] = s
        for j, count in kept[0][1]:
            lit = np.zeros(n, dtype=bool)
            lit[surf.index[samples.index]] = count[samples.index] == 0
            lit_of[j] = lit
    reach_full = np.zeros(n, dtype=bool)
    reach_full[surf.index[reached]] = True
    covered = np.zeros(n, dtype=bool)
    covered[surf.index] = True
    grey = np.where(reach_full, 0.05 + 0.6 * s_full, np.where(covered, 0.05, 0.0))
    image = np.repeat(grey.reshape(h, w)[..., None], 3, axis=2).astype(np.float32)
    colours = point_colours(len(points.lights))
    inside = reach_full.reshape(h, w)
    for j, lit in lit_of.items():           # a loop over the light's points; each outline is vectorized
        m = lit.reshape(h, w)
        edge = np.zeros((h, w), dtype=bool)
        edge[:, 1:] |= (m[:, 1:] != m[:, :-1]) & inside[:, 1:] & inside[:, :-1]
        edge[1:, :] |= (m[1:, :] != m[:-1, :]) & inside[1:, :] & inside[:-1, :]
        image[edge] = colours[j]
    # The points where the camera sees them (area lights and spheres are in the scene; a sun is not).
    if points.points is not None:
        m = surf.clip_from_world
        clip = m @ np.concatenate([points.points, np.ones((1, points.points.shape[1]))])
        front = clip[3] > 0
        px = (clip[0] / np.where(front, clip[3], 1.0) + 1.0) * 0.5 * w
        py = (1.0 - clip[1] / np.where(front, clip[3], 1.0)) * 0.5 * h
        for j in range(len(points.lights)):
            if front[j]:
                _dot(image, px[j], py[j], colours[j] if j in lit_of else UNUSED_POINT_COLOR,
                     max(1, w // 160))
    image = flip_if_mirrored(r, image)
    # Supersampled passes: the sample grid is larger than the Result's pixels; take its pixel grid.
    if r.s > 1:
        image = image.reshape(cam.height, r.s, cam.width, r.s, 3)[:, r.s // 2, :, r.s // 2]
    scale = scale_for(cam.width) if scale is None else scale
    size = max(32, min(cam.width, cam.height) // 3)
    used = np.array([j in lit_of for j in range(len(points.lights))])
    inset = _light_diagram(lt, points, used, size, scale)
    image = np.ascontiguousarray(image)
    image[:size, :size] = inset
    label = f"K = {len(points.lights)}"
    tw, th = text_size(label, scale)
    if tw + 2 * scale <= size and th + scale <= 0.23 * size:          # below the drawing (to 0.76 size)
        draw_text(image, label, (size - tw) // 2, size - th - scale, LIGHT_OUTLINE_COLOR, scale)
    built = int(used.sum())
    caption = (f"{len(points.lights)} light points ({built} volumes),\n"
               f"their hard shadows' outlines over S")
    return image, caption
