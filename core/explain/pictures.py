"""Pictures that explain the shadow-map techniques.

- :func:`shadow_map_depth`: a light's shadow map as a depth image (slide 79's
  "store z-buffer"); a cube map as its six faces.
- :func:`texel_footprint`: how many screen pixels one shadow-map texel
  covers, for the standard map and for PSM (slides 84 to 94: projection and
  perspective aliasing).  Every camera sample finds the texel it reads; the
  samples that read the same texel are counted (``np.bincount``) and the
  count is mapped back onto each of them.  Large values near the camera in
  a standard map are the perspective aliasing that PSM removes.
- :func:`mismatch`: pixels wrongly lit and wrongly shadowed against a
  reference (the ray-traced shadows), in two colours.
- :func:`pcss_regions`: PCSS's blocker search region and filter region
  drawn at a few penumbra samples, beside the penumbra width it filtered
  with over the scene (contact hardening at a glance).

All images are linear float32 RGB (H, W, 3) for :func:`core.image.write_image`
and :func:`core.grid.compose_grid`.
"""

from __future__ import annotations

import numpy as np

from ..grid import heatmap, two_colour_mismatch
from ..render import Renderer
from ..shadows import psm as psm_module
from ..shadows import shadow_map as sm
from ..text import draw_text, text_size
from . import check_light, flip_if_mirrored, surface_pixels

MAP_TECHNIQUES = ("shadow_map", "psm")
EMPTY_TEXELS = "empty texels"             # NaN in a depth image: nothing in front of the light
NOT_REACHED = "unlit or background"       # NaN in a footprint: no surface the light reaches


def _renderer(scene, renderer, options):
    return renderer if renderer is not None else Renderer(scene, shadow_options=options)


def light_maps(scene, light=0, technique="shadow_map", options=None, renderer=None):
    """Rendered maps of one light: (LightMaps or None, sample indices (k,) int64, renderer).

    None when the light reaches no visible sample.
    """
    if technique not in MAP_TECHNIQUES:
        raise ValueError(f"technique: must be one of {', '.join(MAP_TECHNIQUES)}; got {technique!r}")
    light = check_light(scene, light)
    r = _renderer(scene, renderer, options)
    opts = dict(r.shadow_options if options is None else options)
    surf = r.surface()
    state = r.shadow_state()
    idx = np.nonzero(state.reach()[light])[0]
    if len(idx) == 0:
        return None, idx, r
    lt = scene.lights[light]
    points, normals = surf.position[:, idx], surf.normal_geo[:, idx]
    if technique == "shadow_map":
        lm = sm.prepare_light(lt, r.base_geometry, points, normals, sm.read_options(opts), state.closed_orientation())
    else:
        lm = psm_module.prepare_light(lt, surf.camera, r.base_geometry, points, normals,
                                      psm_module.read_options(opts), state.closed_orientation())
    return lm, idx, r


# --------------------------------------------------------------------------
# depth images
# --------------------------------------------------------------------------

def _block_min(depth, size):
    """Downsample a (res, res) depth image to about size x size, keeping the nearest depth per block."""
    res = depth.shape[0]
    f = max(1, res // max(int(size), 1))
    n = res // f
    d = depth[:n * f, :n * f].reshape(n, f, n, f)
    with np.errstate(all="ignore"):
        finite = np.isfinite(d).any(axis=(1, 3))
        out = np.where(finite, np.nanmin(np.where(np.isfinite(d), d, np.inf), axis=(1, 3)), np.nan)
    return out


def depth_label(light_maps, with_light=True):
    """What :func:`depth_image` shows: "sun: depth from the light" (NDC depth for a post-perspective map)."""
    what = "NDC depth" if light_maps.notes and "post-perspective" in " ".join(light_maps.notes) else "depth"
    cube = " (cube map)" if len(light_maps.maps) > 1 else ""
    text = f"{what} from the light{cube}"
    return f"{light_maps.light.name}: {text}" if with_light else text[0].upper() + text[1:]


def depth_image(light_maps, size=256, scale=2, label=True):
    """The view depth stored in a light's map(s) as a heat map with a legend.

    Parameters
    ----------
    light_maps : core.shadows.shadow_map.LightMaps (rendered)
    size : int, about the displayed pixels per map side (block-min downsampled)
    scale : int, font scale
    label : bool, False leaves the line under the legend out (:func:`depth_label`,
        for a caption that says it instead)

    Returns
    -------
    (H, W, 3) float32.  A cube map shows its faces +X -X +Y / -Y +Z -Z;
    empty texels (nothing in front of the light) are grey.
    """
    faces = [_block_min(m.depth_image(), size) for m in light_maps.maps]
    finite = np.concatenate([f[np.isfinite(f)] for f in faces])
    vmin = float(finite.min()) if len(finite) else 0.0
    vmax = float(finite.max()) if len(finite) else 1.0
    if vmax <= vmin:
        vmax = vmin + 1.0
    text = depth_label(light_maps) if label else ""
    if len(faces) == 1:
        return heatmap(faces[0], vmin, vmax, "viridis", label=text, scale=scale, nan_label=EMPTY_TEXELS)
    n = faces[0].shape[0]
    gap = 2 * scale
    gaps = _gap_mask(n, gap)
    tiled = np.full(gaps.shape, vmin)          # finite in the gaps: they are not "empty texels"
    for i, f in enumerate(faces):
        y, x = (i // 3) * (n + gap), (i % 3) * (n + gap)
        tiled[y:y + n, x:x + n] = f
    img = heatmap(tiled, vmin, vmax, "viridis", label=text, scale=scale, nan_label=EMPTY_TEXELS)
    img[:gaps.shape[0], :gaps.shape[1]][gaps] = (0.05, 0.05, 0.05)
    for i, name in enumerate(sm.CUBE_FACES):
        y, x = (i // 3) * (n + gap), (i % 3) * (n + gap)
        draw_text(img, name, x + scale, y + scale, (1.0, 1.0, 1.0), scale, background=(0.0, 0.0, 0.0))
    return img


def _gap_mask(n, gap):
    m = np.ones((2 * n + gap, 3 * n + 2 * gap), dtype=bool)
    for i in range(6):
        y, x = (i // 3) * (n + gap), (i % 3) * (n + gap)
        m[y:y + n, x:x + n] = False
    return m


def shadow_map_depth(scene, light=0, technique="shadow_map", options=None, renderer=None, size=256, scale=2,
                     label=True, maps=None):
    """A light's shadow map (standard or PSM) as a depth image; see :func:`depth_image`.

    ``maps``: what :func:`light_maps` returned for these arguments, to reuse
    its rendered maps (None renders them).
    """
    lm, _, _ = light_maps(scene, light, technique, options, renderer) if maps is None else maps
    if lm is None:
        return note_image(f"{scene.lights[check_light(scene, light)].name}: reaches no visible point", size, scale)
    return depth_image(lm, size, scale, label)


def note_image(text, size, scale=2):
    """A dark picture at least ``size`` wide with ``text`` on it (where a picture cannot be made)."""
    img = np.full((max(size // 4, 24), max(size, text_size(text, scale)[0] + 8), 3), 0.05, dtype=np.float32)
    draw_text(img, text, 4, 4, (0.9, 0.9, 0.9), scale)
    return img


# --------------------------------------------------------------------------
# texel footprint
# --------------------------------------------------------------------------

def footprint(light_maps, indices, surface, supersampling=1):
    """Screen pixels covered by the texel each sample reads, (height, width) float64 of the surface grid.

    ``count[texel] / supersampling^2`` for the texel of each sample the light
    reaches; NaN elsewhere.
    """
    values = np.full(surface.width * surface.height, np.nan)
    if light_maps is None or len(indices) == 0:
        return values.reshape(surface.height, surface.width)
    tid = light_maps.texel_index()
    ok = tid >= 0
    uniq, inverse, counts = np.unique(tid[ok], return_inverse=True, return_counts=True)
    per_sample = counts[inverse.reshape(-1)] / float(supersampling * supersampling)
    values[surface.index[indices[ok]]] = per_sample
    return values.reshape(surface.height, surface.width)


def texel_footprint(scene, light=0, technique="shadow_map", options=None, renderer=None, vmax=None, scale=2,
                    label=True, maps=None):
    """How many screen pixels one shadow texel covers, as a heat map (slides 84 to 94).

    ``label``: False leaves the line under the legend out (:func:`footprint_label`,
    for a caption that says it instead); ``maps``: what :func:`light_maps`
    returned for these arguments, to reuse its rendered maps.  The picture
    is on the Result's pixels (flipped for a mirrored camera).

    Returns
    -------
    image : (H, W', 3) float32, the heat map with its legend
    stats : dict with median, mean, p95 and max pixels per texel over the lit samples
    """
    lm, idx, r = light_maps(scene, light, technique, options, renderer) if maps is None else maps
    surf = r.surface()
    # Back to image resolution: the centre sample of each pixel, as Result's AOVs do.
    values = surface_pixels(r, footprint(lm, idx, surf, r.s).reshape(-1))
    finite = values[np.isfinite(values)]
    stats = dict(median=float(np.median(finite)) if len(finite) else float("nan"),
                 mean=float(finite.mean()) if len(finite) else float("nan"),
                 p95=float(np.percentile(finite, 95)) if len(finite) else float("nan"),
                 max=float(finite.max()) if len(finite) else float("nan"))
    if vmax is None:
        vmax = max(4.0, float(np.percentile(finite, 99))) if len(finite) else 4.0
    text = footprint_label(technique, scene.lights[check_light(scene, light)].name) if label else ""
    img = heatmap(values, 0.0, vmax, "inferno", label=text, scale=scale, nan_label=NOT_REACHED)
    return img, stats


def footprint_label(technique, light_name):
    """What :func:`texel_footprint` shows: "shadow map, sun: screen pixels per shadow texel"."""
    name = "PSM" if technique == "psm" else "shadow map"
    return f"{name}, {light_name}: screen pixels per shadow texel"


# --------------------------------------------------------------------------
# mismatch against a reference
# --------------------------------------------------------------------------

def mismatch(result, reference, light=None):
    """Pixels wrongly lit (red) and wrongly shadowed (blue) in ``result`` against ``reference``.

    Parameters
    ----------
    result, reference : core.Result
    light : int or None
        One light, or None for all: a pixel is wrongly lit if it is for some
        light, else wrongly shadowed if it is for some light.

    Returns
    -------
    core.grid.Mismatch (image (H, W, 3) float32 over the reference's
    luminance, a_only = wrongly lit pixels, b_only = wrongly shadowed pixels)
    """
    a, b = np.asarray(result.shadow), np.asarray(reference.shadow)
    if a.shape != b.shape:
        raise ValueError(f"result and reference: shadow shapes differ, {a.shape} vs {b.shape}")
    if light is not None:
        a, b = a[light:light + 1], b[light:light + 1]
    cover = (np.asarray(result.alpha) > 0) & (np.asarray(reference.alpha) > 0)
    lit_a, lit_b = a >= 0.5, b >= 0.5
    wrongly_lit = (lit_a & ~lit_b).any(axis=0) & cover
    wrongly_shadowed = (~lit_a & lit_b).any(axis=0) & cover & ~wrongly_lit
    return two_colour_mismatch(wrongly_lit, wrongly_shadowed, base=reference.color)


# --------------------------------------------------------------------------
# PCSS: the blocker search region and the filter it leads to
# --------------------------------------------------------------------------

SEARCH_COLOR = (0.2, 0.85, 1.0)       # the blocker search region's outline
FILTER_COLOR = (1.0, 0.85, 0.1)       # the filter's outline
NO_FILTER = "no blocker (lit) or umbra"


def _outline(shape, n=96):
    """Points (a, b) (2, n) on the unit shape's boundary (a square's perimeter or the unit circle)."""
    t = (np.arange(n) + 0.5) / n
    if shape == "disk":
        return np.stack([np.cos(2 * np.pi * t), np.sin(2 * np.pi * t)])
    side, f = np.floor(4 * t), 2 * (4 * t % 1.0) - 1
    a = np.select([side == 0, side == 1, side == 2], [f, np.ones_like(f), -f], -np.ones_like(f))
    b = np.select([side == 0, side == 1, side == 2], [-np.ones_like(f), f, np.ones_like(f)], -f)
    return np.stack([a, b])


def _draw_dots(img, camera, points, color):
    """Set the pixels of world points (3, n) seen by ``camera`` (the surface's frame) to ``color``."""
    h = camera.clip_from_world @ np.vstack([points, np.ones(points.shape[1])])
    ok = h[3] > 0
    x = np.floor((h[0, ok] / h[3, ok] + 1.0) * 0.5 * camera.width).astype(np.int64)
    y = np.floor((1.0 - h[1, ok] / h[3, ok]) * 0.5 * camera.height).astype(np.int64)
    inside = (x >= 0) & (x < camera.width) & (y >= 0) & (y < camera.height)
    img[y[inside], x[inside]] = color


def pcss_regions(scene, light=0, technique="shadow_map", options=None, renderer=None, marks=6, scale=2,
                 label=True, maps=None):
    """PCSS explained on the scene: where it searched for blockers, and how wide it filtered.

    Two panels side by side, on the Result's pixels:

    - the scene rendered with the technique's soft shadows, with, at
      ``marks`` samples of the penumbra (spread from the nearest to the
      widest filter), the blocker search region (cyan, as narrowed by
      :func:`core.shadows.pcss.narrowed`) and the filter region (yellow)
      drawn where they lie: the light's shape laid at the receiver,
      s_search and s_filter times its half-axes (:mod:`core.shadows.pcss`):
      filters that shrink towards a contact;
    - the penumbra width w = 2 s_filter |e1| at each sample (world units:
      Fernando's (d_r - d_b) w_light / d_b; a sun's (d_r - d_b) 2 tan(angle / 2))
      as a heat map, grey where no filter ran (no blocker found, or the
      whole search region blocks: the umbra).

    ``options``: shadow options (``shadow_filter`` must be a soft one; the
    default is PCSS); ``maps``: what :func:`light_maps` returned for these
    arguments.  Returns (image (H, W', 3) float32, stats: dict of the
    fractions of reached samples filtered / lit / in the umbra shortcut and
    the median search and penumbra widths in world units).
    """
    i = check_light(scene, light)
    lm, idx, r = light_maps(scene, i, technique, options, renderer) if maps is None else maps
    name = scene.lights[i].name
    if lm is None:
        return note_image(f"{name}: reaches no visible point", 256, scale), {}
    if lm.soft is None:
        return note_image(f"{name}: a hard light (or shadow_filter='pcf'): no penumbra to search", 256,
                          scale), {}
    lm.soft.sample_ids = np.asarray(idx, dtype=np.int64)
    opts = sm.read_options(r.shadow_options if options is None else options)
    shadow, search, filt = lm.soft_terms(opts["bias_slope"])
    soft = lm.soft
    half = np.sqrt((soft.e1 * soft.e1).sum(axis=0))          # |e1| per sample (world)
    surf = r.surface()
    cam = surf.camera
    width = np.full(surf.width * surf.height, np.nan)
    filtered = np.isfinite(filt)
    width[surf.index[idx[filtered]]] = 2.0 * filt[filtered] * half[filtered]
    heat = surface_pixels(r, width)
    finite = heat[np.isfinite(heat)]
    vmax = float(np.percentile(finite, 99)) if len(finite) else 1.0
    text = f"{name}: penumbra width (world units)" if label else ""
    right = heatmap(heat, 0.0, max(vmax, 1e-9), "inferno", label=text, scale=scale, nan_label=NO_FILTER)

    base = flip_if_mirrored(r, np.array(r.render(shadows=technique).color, dtype=np.float32))
    base = base / max(float(np.percentile(base, 99.5)), 1e-6)
    base = np.clip(base, 0.0, 1.0) * 0.7
    if r.s == 1:
        pen = np.nonzero(filtered & (shadow > 0.05) & (shadow < 0.95))[0]
        if len(pen):
            order = pen[np.argsort(filt[pen], kind="stable")]
            picks = order[np.unique(np.linspace(0, len(order) - 1, max(int(marks), 1)).round().astype(int))]
            ring = _outline(soft.shape)
            for j in picks:
                p, e1, e2 = lm.world_points[:, j], soft.e1[:, j], soft.e2[:, j]
                # The filter's outline on every other dot: where the search has narrowed onto
                # one blocker the two coincide and alternate in colour.
                for s_, color, step in ((search[j], SEARCH_COLOR, 1), (filt[j], FILTER_COLOR, 2)):
                    pts = p[:, None] + s_ * (ring[0, ::step] * e1[:, None] + ring[1, ::step] * e2[:, None])
                    _draw_dots(base, cam, pts, color)
                _draw_dots(base, cam, p[:, None], (1.0, 1.0, 1.0))
    left = flip_if_mirrored(r, base)
    if label:
        draw_text(left, "search (cyan), filter (yellow)", scale, scale, (0.9, 0.9, 0.9), scale,
                  background=(0.0, 0.0, 0.0))
    height = max(left.shape[0], right.shape[0])
    gap = np.full((height, 4 * scale, 3), 0.05, dtype=np.float32)
    panels = []
    for panel in (left, right):
        pad = np.full((height - panel.shape[0], panel.shape[1], 3), 0.05, dtype=np.float32)
        panels.append(np.concatenate([panel.astype(np.float32), pad], axis=0))
    image = np.concatenate([panels[0], gap, panels[1]], axis=1)
    reached = len(idx)
    stats = dict(filtered=float(filtered.mean()) if reached else 0.0,
                 lit=float(np.isnan(filt).mean()) if reached else 0.0,
                 umbra=float(np.isneginf(filt).mean()) if reached else 0.0,
                 median_search_width=float(np.median(2.0 * search * half)) if reached else float("nan"),
                 median_penumbra_width=float(np.median(2.0 * filt[filtered] * half[filtered]))
                 if filtered.any() else float("nan"))
    return image, stats


__all__ = ["light_maps", "depth_label", "depth_image", "shadow_map_depth", "note_image", "footprint",
           "texel_footprint", "footprint_label", "mismatch", "pcss_regions"]
