"""The shadow sheet: every shadow technique on one scene, side by side, scored.

``python -m core shadows SCENE.npz -o SHEET.png`` renders the scene once per
technique with :class:`core.Renderer` (so the camera pass and geometry are
shared), scores each technique against the ray-traced shadows with
:func:`core.shadows.score`, and writes

- SHEET.png: one column per technique, headed by its Technique's label
  ("Shadow map"): the render with its score underneath, the mismatch
  against the ray-traced shadows (red: wrongly lit, blue: wrongly
  shadowed), and the pictures that explain that technique
  (:func:`explain_pictures`), every text at the font scale of the sheet's
  size (:func:`core.text.scale_for`);
- SHEET.json beside it: the scores, timings, options, the column headers
  and the techniques that could not run (with the reason).

Scores compare, for each light, only the pixels that light reaches
(:func:`core.shadows.reach`): elsewhere every technique says S = 0 by
definition, and counting those pixels would only dilute the fraction and
inflate the IoU.

Soft shadows.  Every technique also gets the scores of its S itself
(:func:`core.shadows.score.soft_score`): the mean absolute error of S and
the fraction of (pixel, light) pairs whose S differs by more than 0.1,
against the *converged* ray-traced S (:func:`core.shadows.soft_shadows`
with at least :data:`core.shadows.raytrace.CONVERGED_SOFT_SHADOW_RAYS`
rays per sample; for a scene of hard lights that is the reference column
itself, one exact ray).  They are in the JSON for every scene; a scene with
a light that has a size also shows them in the captions, and its
"against ray traced" row shows S's signed difference from the converged
reference (:func:`signed_error`: blue too dark, red too light) instead of
the two-colour mismatch, which only says lit or not.  Hard scenes keep the
two-colour picture: their S is 0 or 1 (a PCF fraction at most), so the
signed map would show the same pixels in the same two colours, on a light
neutral instead of the scene, with a legend that says nothing more.
"""

from __future__ import annotations

import json
import os
import textwrap
import time
from dataclasses import dataclass

import numpy as np

from .. import budget
from ..grid import compose_grid, heatmap
from ..image import write_image, write_text
from ..render import Renderer
from ..shadows import REGISTRY, TECHNIQUES, ShadowUnavailable, light_samples, raytrace, score, soft_shadows
from ..shadows.score import SOFT_THRESHOLD, soft_score
from ..text import ADVANCE, scale_for
from . import pictures, surface_pixels, volume_pictures
from .pictures import mismatch

DEFAULT_TECHNIQUES = ("raytraced", "shadow_map", "psm", "shadow_volume")
REFERENCE = "raytraced"
BLANK = 0.05            # the grey of a cell whose technique could not run


def header(technique):
    """The column header of a technique: its Technique's ``label`` ("Perspective shadow map")."""
    return REGISTRY[technique].label


def reach_image(renderer):
    """Where each light reaches the visible surface, (L, H, W) bool on the Result's pixels.

    The centre sample of each pixel decides, as for :class:`core.Result`'s
    per-pixel channels; flipped like the Result for a mirrored camera.
    """
    surf = renderer.surface()
    full = np.zeros((len(renderer.scene.lights), surf.width * surf.height), dtype=bool)
    full[:, surf.index] = renderer.shadow_state().reach()
    return surface_pixels(renderer, full)


SOFT_KEYS = ("mean_abs_error", "fraction_over_0.1")     # a technique's soft scores in the JSON
SIGNED_RANGE = 0.5      # the signed error picture's colour scale: -0.5 (blue) .. +0.5 (red)


def _soft_text(entry, sep=", "):
    """'MAE 0.0123, |dS| > 0.1: 1.23%' of an entry with soft scores ('' without)."""
    if SOFT_KEYS[0] not in entry:
        return ""
    return f"MAE {entry[SOFT_KEYS[0]]:.4f}{sep}|dS| > 0.1: {100 * entry[SOFT_KEYS[1]]:.2f}%"


def caption(entry):
    """A technique's score in one line (the CLI prints it)."""
    if "unavailable" in entry:
        return "unavailable"
    soft = _soft_text(entry, "  ") if entry.get("soft") else ""
    soft = f"  {soft}" if soft else ""
    if entry.get("reference"):
        return f"reference{soft}  {entry['seconds']:.2f} s"
    if "unscored" in entry:
        return f"not scored  {entry['seconds']:.2f} s"
    return (f"differ {100 * entry['fraction_differ']:.2f}%  IoU {entry['iou_shadowed']:.3f}{soft}  "
            f"{entry['seconds']:.2f} s")


def _render_caption(entry):
    """The caption under a technique's render: the score, then the time of the shadow pass."""
    if "unavailable" in entry:
        return f"unavailable: {entry['unavailable']}"
    if entry.get("reference"):
        what = "reference"
    elif "unscored" in entry:
        what = "not scored"
    else:
        what = f"differ {100 * entry['fraction_differ']:.2f}%, IoU {entry['iou_shadowed']:.3f}"
    if entry.get("soft"):          # a scene with a light that has a size: the scores of S itself
        what += "\n" + _soft_text(entry)
    return f"{what}\nshadow pass {entry['seconds']:.2f} s"


def converged_reference(renderer, options=None, progress=None):
    """The converged ray-traced S of every light, (L, H, W) float32 on the Result's pixels, and a summary.

    :func:`core.shadows.soft_shadows` with ``soft_shadow_rays`` at least
    :data:`core.shadows.raytrace.CONVERGED_SOFT_SHADOW_RAYS` (the user's
    count if higher); hard lights take their one exact ray.  The summary
    (for the JSON): the rays, the seed, and the mean and largest standard
    error of S over the samples inside a penumbra (0 < S < 1).  ``progress``:
    per chunk of rays (may raise core.Cancelled).
    """
    opts = dict(renderer.shadow_options if options is None else options)
    rays = max(int(opts.get("soft_shadow_rays", 0) or 0), raytrace.CONVERGED_SOFT_SHADOW_RAYS)
    opts["soft_shadow_rays"] = rays
    surf = renderer.surface()
    shadow, error = soft_shadows(renderer.scene, renderer.base_geometry, surf, opts, renderer.shadow_state(),
                                 progress)
    n = surf.width * surf.height
    full = np.zeros((len(renderer.scene.lights), n), dtype=np.float32)
    full[:, surf.index] = shadow
    penumbra = (shadow > 0) & (shadow < 1)
    summary = {"soft_shadow_rays": rays, "soft_shadow_seed": int(opts.get("soft_shadow_seed", 0) or 0),
               "mean_standard_error": float(error[penumbra].mean()) if penumbra.any() else 0.0,
               "max_standard_error": float(error.max(initial=0.0)), "penumbra_samples": int(penumbra.sum())}
    return surface_pixels(renderer, full), summary


def signed_error(shadow, reference, where, legend=True, scale=None):
    """S's signed difference from a reference as a diverging colour map, (H', W', 3) float32.

    shadow, reference : (L, H, W) float; where : (L, H, W) bool, the compared
    pairs.  Each pixel shows, of its compared lights, the difference
    S - S_ref of largest magnitude, on Moreland's "coolwarm" map from
    -:data:`SIGNED_RANGE` (blue: too dark) through a light grey (0) to
    +:data:`SIGNED_RANGE` (red: too light), beyond that saturated; pixels
    no light compares are :data:`core.grid.NAN_COLOR` ("not compared" in the
    legend).  ``legend``: the colour bar to the right (``scale``: its font).
    """
    d = np.asarray(shadow, dtype=np.float64) - np.asarray(reference, dtype=np.float64)
    where = np.broadcast_to(np.asarray(where, dtype=bool), d.shape)
    if d.shape[0] == 0:
        value = np.full(d.shape[1:], np.nan)
    else:
        magnitude = np.where(where, np.abs(d), -1.0)
        pick = np.argmax(magnitude, axis=0)[None]
        value = np.take_along_axis(d, pick, axis=0)[0]
        value[~where.any(axis=0)] = np.nan
    return heatmap(value, vmin=-SIGNED_RANGE, vmax=SIGNED_RANGE, name="coolwarm", label="", legend=legend,
                   scale=scale, nan_label="not compared")


def _shadow_picture(result):
    """The reference's own shadow term (mean over lights) as grey, for the mismatch row."""
    if result.shadow.shape[0] == 0:
        return np.zeros(result.color.shape, dtype=np.float32)
    v = result.shadow.mean(axis=0) * (result.alpha > 0)
    return np.repeat((0.05 + 0.6 * v)[..., None], 3, axis=2).astype(np.float32)


def explain_pictures(scene, renderer, results, light=0, options=None, scale=2):
    """The pictures that explain each technique, for one light (slides 65-67, 79-94).

    Returns a dict technique -> list of (image or None, caption), each
    picture under the technique it explains: for the shadow map and the
    perspective shadow map, the map as a depth image and the screen pixels
    one texel covers; for the shadow volumes, the silhouette edges over the
    render, the stencil count as a heat map and the volumes drawn
    translucent.  The ray-traced reference has none.  A picture that cannot
    be made (for example a light that reaches nothing) is None with the
    reason as its caption.  Legends use font ``scale``; the pictures carry
    no caption of their own (the one returned says what they show).
    """
    out = {t: [] for t in results}

    def add(t, make):
        try:
            img, text = make()
        except (ShadowUnavailable, ValueError) as exc:
            img, text = None, f"not shown: {exc}"
        out[t].append((None if img is None else np.asarray(img, dtype=np.float32), text))

    def map_pictures(t):
        maps = pictures.light_maps(scene, light, t, options, renderer)
        if maps[0] is None:
            out[t].append((None, f"{scene.lights[light].name} reaches no visible point"))
            return
        cam = scene.camera
        # A cube map tiles six faces in a 3 x 2 block as wide as a render; one map is as tall as a render.
        size = max(96, cam.width // 3 if len(maps[0].maps) > 1 else min(cam.width, cam.height))
        add(t, lambda: (pictures.shadow_map_depth(scene, light, t, options, renderer, size=size, scale=scale,
                                                  label=False, maps=maps),
                        pictures.depth_label(maps[0], with_light=False)))
        add(t, lambda: (pictures.texel_footprint(scene, light, t, options, renderer, scale=scale, label=False,
                                                 maps=maps)[0],
                        "Screen pixels per texel"))
        if light_samples.is_soft(scene.lights[light]):      # a light with a size: PCSS's search and filter
            add(t, lambda: (pictures.pcss_regions(scene, light, t, options, renderer, scale=scale, label=False,
                                                  maps=maps)[0],
                            "PCSS: blocker search (cyan), filter (yellow);\npenumbra width"))

    for t in ("shadow_map", "psm"):
        if t in results:
            try:
                map_pictures(t)
            except (ShadowUnavailable, ValueError) as exc:
                out[t].append((None, f"not shown: {exc}"))
    if "shadow_volume" in results:
        res = results["shadow_volume"]
        # A light with a size: these three show the volume of its centre (the last picture, its K points).
        centre = ", the light's centre" if light_samples.is_soft(scene.lights[light]) else ""
        add("shadow_volume", lambda: (volume_pictures.silhouette_overlay(scene, light, options, renderer, res),
                                      f"Silhouette edges\n(dark: hidden){centre}"))

        def stencil():
            counts = volume_pictures.stencil_count(scene, light, options, renderer)
            return (volume_pictures.stencil_heatmap(scene, light, options, renderer, legend=True, scale=scale,
                                                    label=False, counts=counts),
                    volume_pictures.stencil_label(None, counts[1]).capitalize() + centre)
        add("shadow_volume", stencil)
        add("shadow_volume", lambda: (volume_pictures.volume_overlay(scene, light, options, renderer, res),
                                      f"Shadow volumes, translucent{centre}"))
        if light_samples.is_soft(scene.lights[light]):      # a light with a size: its K points and hard shadows
            add("shadow_volume", lambda: volume_pictures.light_samples_picture(scene, light, options, renderer,
                                                                               scale=scale))
    return out


@dataclass(frozen=True)
class Sheet:
    """A composed shadow sheet and what it shows.

    Attributes
    ----------
    image : (H, W, 3) float32 linear RGB
    scores : dict technique -> dict (see :func:`shadow_sheet`)
    results : dict technique -> core.Result (techniques that ran)
    techniques : list of str, the columns' techniques, left to right
    headers : list of str, the column headers (:func:`header`)
    row_labels : list of str
    captions : list of rows of str or None, the text under each cell
    boxes : list of rows of (y0, x0, h, w) or None, where each cell sits (core.grid.GridImage.boxes)
    scale : int, the font scale of every text (:func:`core.text.scale_for`)
    converged : dict or None, the converged ray-traced reference of the soft scores
        (:func:`converged_reference`'s summary; None for hard scenes, whose reference is exact)
    """

    image: np.ndarray
    scores: dict
    results: dict
    techniques: list
    headers: list
    row_labels: list
    captions: list
    boxes: list
    scale: int
    converged: dict = None


def _wrap(text, chars, lines=3):
    """``text`` broken into at most ``lines`` lines of at most ``chars`` characters (kept lines as given)."""
    if text is None:
        return None
    out = []
    for part in str(text).split("\n"):
        out += textwrap.wrap(part, chars) or [""]
    if len(out) > lines:
        out = out[:lines]
        out[-1] = out[-1][:max(chars - 3, 1)] + "..."
    return "\n".join(out)


def render_sheet(scene, techniques=DEFAULT_TECHNIQUES, options=None, progress=None, lighting="phong",
                 shading="phong", supersampling=1, explain=True):
    """Render ``techniques`` side by side, score them and compose the sheet; returns a :class:`Sheet`.

    Parameters as for :func:`shadow_sheet`.  Layout: one column per
    technique, headed by its label ("Shadow map"), the reference first;
    rows: the renders with their scores, the mismatch against the reference,
    and (with ``explain``) the pictures of :func:`explain_pictures` for the
    first light, each under its own technique.  Every text has the font
    scale :func:`core.text.scale_for` of the renders' total width, the
    legends inside the pictures too.
    """
    techniques = list(techniques)
    for t in techniques:
        if t not in TECHNIQUES or t == "none":
            raise ValueError(f"techniques: {t!r} is not a shadow technique; use some of "
                             f"{', '.join(x for x in TECHNIQUES if x != 'none')}")
    if REFERENCE in techniques:      # the reference first: the others are scored against it
        techniques.remove(REFERENCE)
        techniques.insert(0, REFERENCE)
    renderer = Renderer(scene, supersampling, options, None)
    budget.check_sheet(scene, techniques, supersampling, options, explain, output=None)
    results, entries = {}, {}
    n = len(techniques)
    soft = any(light_samples.is_soft(light) for light in scene.lights)
    for i, t in enumerate(techniques):
        if progress is not None:
            progress(i / (n + 0.5 if soft else n), f"shadows: {header(t)}")
        try:
            t0 = time.perf_counter()
            renderer.shadow(t)
            seconds = time.perf_counter() - t0
            results[t] = renderer.render(lighting, shading, shadows=t)
            entries[t] = {"seconds": seconds}
        except (ShadowUnavailable, ImportError) as exc:
            entries[t] = {"unavailable": f"{type(exc).__name__}: {exc}"}
    reference = results.get(REFERENCE)
    where = reach_image(renderer) if reference is not None else None
    converged, converged_summary = None, None
    if reference is not None:
        if soft:
            # 256 rays per sample: reported per chunk of rays, in the last part of the sheet's progress.
            part = None if progress is None else (lambda f, m: progress((n + 0.5 * f) / (n + 0.5),
                                                                        "shadows: converged reference"))
            converged, converged_summary = converged_reference(renderer, options, part)
        else:
            converged = reference.shadow            # hard lights: one exact ray is converged
    for t, res in results.items():
        if t == REFERENCE:
            entries[t]["reference"] = True
        elif reference is not None:
            s = score(res, reference, where=where)
            s.pop("per_light")
            entries[t].update(s)
        else:
            entries[t]["unscored"] = f"no reference: {entries.get(REFERENCE, {}).get('unavailable', 'not run')}"
        if converged is not None:
            s = soft_score(res.shadow, converged, where=where & (res.alpha > 0))
            entries[t].update({SOFT_KEYS[0]: s["mean_abs_error"], SOFT_KEYS[1]: s["fraction_over"],
                               "mean_signed_error": s["mean_signed_error"], "soft": soft})
    if progress is not None:
        progress(1.0, "shadows: sheet")

    cam = scene.camera
    scale = scale_for(n * cam.width)
    blank = np.full((cam.height, cam.width, 3), BLANK, dtype=np.float32)
    cells = [[results[t].color if t in results else blank for t in techniques]]
    captions = [[_render_caption(entries[t]) for t in techniques]]
    row_labels = ["Render"]
    if reference is not None:
        row_mm = []
        for t in techniques:
            if t == REFERENCE:
                row_mm.append(_shadow_picture(reference))
            elif t in results and soft:
                compared = where & (results[t].alpha > 0) & (reference.alpha > 0)
                row_mm.append(signed_error(results[t].shadow, converged, compared, scale=scale))
            elif t in results:
                row_mm.append(mismatch(results[t], reference).image)
            else:
                row_mm.append(blank)
        cells.append(row_mm)
        if soft:
            captions.append(["Shadow term S,\nmean over lights" if t == REFERENCE else
                             f"S - converged rays ({converged_summary['soft_shadow_rays']} per sample),\n"
                             f"blue: too dark, red: too light" if t in results else None for t in techniques])
        else:
            captions.append(["Shadow term S,\nmean over lights" if t == REFERENCE else
                             f"wrongly lit (red) {entries[t]['wrongly_lit']},\n"
                             f"wrongly shadowed (blue) {entries[t]['wrongly_shadowed']}"
                             if t in results else None for t in techniques])
        row_labels.append("Against\nray traced")
    if explain and scene.lights and results:
        pics = explain_pictures(scene, renderer, results, 0, options, scale=scale)
        rows = max((len(v) for v in pics.values()), default=0)
        for k in range(rows):
            cells.append([pics[t][k][0] if t in pics and len(pics[t]) > k else None for t in techniques])
            captions.append([pics[t][k][1] if t in pics and len(pics[t]) > k else None for t in techniques])
            row_labels.append(f"Explained,\nlight\n{scene.lights[0].name!r}" if k == 0 else "")
    # A caption's line is about as wide as its column's widest picture (at least 32 characters).
    chars = [max([c[j].shape[1] for c in cells if c[j] is not None] + [0]) // (ADVANCE * scale) for j in range(n)]
    captions = [[_wrap(c, max(chars[j], 32)) for j, c in enumerate(row)] for row in captions]
    headers = [header(t) for t in techniques]
    n_lights = len(scene.lights)
    title = (f"Shadows: {n_lights} light{'' if n_lights == 1 else 's'}, {scene.triangle_count} triangles, "
             f"{cam.width}x{cam.height}")
    grid = compose_grid(cells, row_labels=row_labels, col_labels=headers, title=title, captions=captions,
                        scale=scale)
    return Sheet(grid.image, entries, results, techniques, headers, row_labels, captions, grid.boxes, scale,
                 converged_summary)


def shadow_sheet(scene, techniques=DEFAULT_TECHNIQUES, options=None, progress=None, lighting="phong",
                 shading="phong", supersampling=1, explain=True):
    """Render ``techniques`` side by side and score them against the ray-traced shadows.

    Parameters
    ----------
    scene : core.Scene
    techniques : sequence of shadow techniques (see core.shadows.TECHNIQUES)
    options : dict or None, shadow options shared by all techniques
    progress : callable(fraction, message) or None; may raise core.Cancelled
    lighting, shading : the lighting model and shading mode of every cell
    supersampling : 1..4
    explain : bool, add the rows of pictures that explain each technique
        (:func:`explain_pictures`, for the first light)

    Returns
    -------
    image : (H, W, 3) float32 linear RGB
    scores : dict technique -> dict (fraction_differ, iou_shadowed, pixels, pairs,
        wrongly_lit, wrongly_shadowed, seconds (the shadow pass), or
        unavailable: reason; the reference has reference: True)
    results : dict technique -> core.Result (techniques that ran)

    :func:`render_sheet` returns the same with the layout (headers, captions, boxes).
    """
    sheet = render_sheet(scene, techniques, options, progress, lighting, shading, supersampling, explain)
    return sheet.image, sheet.scores, sheet.results


# --------------------------------------------------------------------------
# writing the sheet and its scores (core.cli's `python -m core shadows`)
# --------------------------------------------------------------------------

def write_sheet(scene, output, techniques=None, options=None, progress=None, lighting="phong", shading="phong",
                supersampling=1, extra=None):
    """Render :func:`shadow_sheet`, write the image to ``output`` and the scores beside it.

    Parameters
    ----------
    scene : core.Scene
    output : str, the image path (.png or .exr); the JSON goes to the same name with .json
    techniques : sequence or None (None = :data:`DEFAULT_TECHNIQUES`)
    options, progress, lighting, shading, supersampling : as for :func:`shadow_sheet`
    extra : dict or None, more entries for the JSON report (e.g. the scene file's name)

    Returns
    -------
    (image path, JSON path)
    """
    techniques = list(DEFAULT_TECHNIQUES if techniques is None else techniques)
    options = dict(options or {})
    # Before any work: the sheet and the encoding of its image (the peak, see core.budget).
    budget.check_sheet(scene, techniques, supersampling, options, output=output)
    sheet = render_sheet(scene, techniques, options, progress, lighting, shading, supersampling)
    image_path = write_image(output, sheet.image)
    json_path = os.path.splitext(output)[0] + ".json"
    cam = scene.camera
    report = {"reference": REFERENCE, "options": options, "lighting": lighting, "shading": shading,
              "supersampling": supersampling,
              "scene": {"triangles": scene.triangle_count, "lights": [light.name for light in scene.lights],
                        "resolution": [cam.width, cam.height]},
              "compared": "pixels that some light reaches (core.shadows.reach), all lights; shadowed = S < 0.5",
              "soft_scores": {"keys": list(SOFT_KEYS), "threshold": SOFT_THRESHOLD,
                              "against": ("the converged ray-traced S" if sheet.converged is not None else
                                          "the ray-traced S (hard lights: one exact ray)"),
                              "reference": sheet.converged},
              "columns": dict(zip(sheet.techniques, sheet.headers)),
              "techniques": sheet.scores}
    report.update(extra or {})
    write_text(json_path, json.dumps(report, indent=2))     # atomic: temporary file + rename
    return image_path, json_path
