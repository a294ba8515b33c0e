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
from ..shadows import volume as vol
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
        counts = vol.stencil_counts(scene, r.base_geometry, surf, opts, lights=[i], topo=r.shadow_state().topology(),
                                    lifts=vol.terminator_lifts(scene, r.base_geometry, surf, opts, [i]))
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
