"""The reflections sheet: environment map, reflection cube map and ray-traced mirror, scored.

``python -m core reflections SCENE -o SHEET.png`` renders the scene three
times with :class:`core.Renderer`, each time with every reflective
material's ``reflection`` set to one kind (:mod:`core.reflections`):

- "environment": environment mapping (slide 98), the world at infinity;
- "cube_map": reflection mapping, a cube map rendered from each reflective
  object's centre (slide 98);
- "mirror": one ray per sample, the reference (slide 15's E S D L path);

and writes

- SHEET.png: one column per kind, headed "Environment map", "Reflection
  cube map", "Ray-traced mirror": the renders with their scores, the error
  of the first two against the ray-traced mirror on the reflective pixels
  (one colour scale for both; the cube map's error is its parallax: exact
  for what is far from the object, wrong for what is near), and the cube
  map of the first reflective object unfolded as a cross;
- SHEET.json (or ``--json``): the scores (mean absolute error over the
  reflective pixels, per object too), timings and the columns.

The reflective materials are those whose ``reflection`` is "cube_map" or
"mirror"; when the scene has none, its metals whose ``reflection`` is
"environment" (a specular reflectance and no diffuse colour, or F0 of at
least :data:`METAL_F0`), so that the sheet shows what each kind would do
to the scene as it is.  The reflective pixels are the
pixels whose visible triangle has one of those materials.
"""

from __future__ import annotations

import copy
import json
import os
import time
from dataclasses import dataclass

import numpy as np

from .. import budget
from .. import reflections as kinds_module
from ..compare import label
from ..grid import compose_grid, heatmap
from ..image import write_image, write_text
from ..render import Renderer, SceneCache
from ..shadows import TECHNIQUES
from ..text import ADVANCE, scale_for
from .sheet import _wrap

KINDS = ("environment", "cube_map", "mirror")
REFERENCE = "mirror"
HEADERS = {"environment": "Environment map", "cube_map": "Reflection cube map", "mirror": "Ray-traced mirror"}
BLANK = 0.05
METAL_F0 = 0.25         # F0 from which a material counts as a metal (dielectrics have 0.02 to 0.08)


def reflective_materials(scene):
    """Indices of the materials the sheet switches (module docstring); ValueError when there are none."""
    chosen = [i for i, m in enumerate(scene.materials) if kinds_module.reflection_kind(m) in kinds_module.REFLECTING]
    if not chosen:
        chosen = [i for i, m in enumerate(scene.materials)
                  if kinds_module.reflection_kind(m) == "environment" and float(np.max(m.specular)) > 0
                  and (float(np.max(m.f0)) >= METAL_F0 or float(np.max(m.diffuse)) == 0.0)]
    if not chosen:
        raise ValueError("reflections: the scene has no reflective material; set a material's reflection to "
                         "'cube_map' or 'mirror' (or make one a metal: no diffuse colour, or F0 of 0.25 or more)")
    return chosen


def with_reflection(scene, materials, kind):
    """A shallow copy of ``scene`` whose materials ``materials`` (indices) have ``reflection = kind``."""
    out = copy.copy(scene)
    table = list(scene.materials)
    for i in materials:
        m = copy.copy(table[i])
        m.reflection = kind
        table[i] = m
    out.materials = table
    return out


def _meshes_of(scene, materials):
    wanted = set(materials)
    return [i for i, mesh in enumerate(scene.meshes)
            if len(mesh.triangles) and wanted.intersection(np.unique(mesh.material_ids).tolist())]


def reflective_pixels(renderer, result, materials):
    """(H, W) bool: pixels whose visible triangle has one of ``materials``."""
    tri = result.triangle
    seen = tri >= 0
    material = np.take(renderer.base_geometry.material_id, np.where(seen, tri, 0))
    return seen & np.isin(material, np.asarray(materials, dtype=np.int64))


def mean_abs_error(color, reference, mask):
    """Mean over the ``mask`` pixels of the mean over R, G, B of |color - reference| (linear RGB)."""
    if not mask.any():
        return float("nan")
    return float(np.abs(color[mask].astype(np.float64) - reference[mask].astype(np.float64)).mean())


def unfolded(cube_map, size):
    """The six faces of a :class:`core.reflections.CubeMap` as a cross, (3 size, 4 size, 3) float32.

    Each face as its camera saw it (without the border, nearest texel),
    placed so that neighbouring edges meet: the four side faces +x, -y, -x,
    +y left to right in the middle row (turning clockwise seen from above:
    each face's right edge is the next one's left edge), +z above -y and
    -z below +y (the faces of :data:`core.reflections.FACES`).  Unused
    slots are the sheet's background grey.
    """
    n = cube_map.resolution
    idx = np.minimum((np.arange(size) * n) // size, n - 1) + 1          # nearest texel, the border left out
    faces = cube_map.faces[:, idx][:, :, idx]
    out = np.full((3 * size, 4 * size, 3), BLANK, dtype=np.float32)
    order = {"+x": (1, 0), "-y": (1, 1), "-x": (1, 2), "+y": (1, 3), "+z": (0, 1), "-z": (2, 3)}
    for i, (name, _, _) in enumerate(kinds_module.FACES):
        r, c = order[name]
        out[r * size:(r + 1) * size, c * size:(c + 1) * size] = faces[i]
    return out


@dataclass(frozen=True)
class ReflectionSheet:
    """A composed reflections sheet and what it shows.

    image : (H, W, 3) float32 linear RGB; scores : dict kind -> dict; results :
    dict kind -> core.Result; headers, row_labels, captions : the texts;
    boxes : where each cell sits (core.grid.GridImage.boxes); scale : the font scale;
    mask : (H, W) bool, the reflective pixels; objects : the reflective meshes' names.
    """

    image: np.ndarray
    scores: dict
    results: dict
    headers: list
    row_labels: list
    captions: list
    boxes: list
    scale: int
    mask: np.ndarray
    objects: list


def sheet_bytes(scene, supersampling=1, shadows="raytraced", shadow_options=None, cube_map_resolution=256,
                output=".png"):
    """Estimated peak bytes of the reflections sheet (three renders kept, the cube-map faces, the sheet).

    One render's peak (:func:`core.budget.render_bytes`) while it runs,
    the Results kept (about 40 + 4 L bytes a pixel each), every reflective
    object's cube map (six faces, each a render of (R + 2)^2 pixels, kept
    as float32 RGB), the sheet (about 3 x 4 renders of 12 bytes a pixel)
    and the encoding of its image.
    """
    cam = scene.camera
    pixels = cam.width * cam.height
    run = budget.render_bytes(scene, shadows, supersampling, shadow_options, coverage=1.0)
    face = copy.copy(scene)
    face.camera = cam.with_resolution(cube_map_resolution + 2, cube_map_resolution + 2)
    face_run = budget.render_bytes(face, shadows, 1, shadow_options, coverage=1.0)
    objects = len(_meshes_of(scene, reflective_materials(scene)))
    cubes = objects * 6 * 12 * (cube_map_resolution + 2) ** 2
    results = 3 * (40 + 4 * len(scene.lights)) * pixels
    width = 3 * cam.width + 400
    height = 3 * cam.height + max(cam.height, 3 * (cam.width // 4)) + 300
    sheet = 12 * width * height
    during = results + cubes + max(run, face_run, sheet)
    writing = results + sheet + (0 if output is None else budget.write_bytes(width, height, output))
    return int(max(during, writing))


def check_sheet(scene, supersampling=1, shadows="raytraced", shadow_options=None, cube_map_resolution=256,
                output=".png", limit=None):
    """Refuse a reflections sheet that would not fit (:func:`core.budget.check`); returns the estimate."""
    cam = scene.camera
    return budget.check(sheet_bytes(scene, supersampling, shadows, shadow_options, cube_map_resolution, output),
                        f"reflections sheet at {cam.width}x{cam.height}", limit,
                        "lower the resolution (--resolution), supersampling or --cube-map-resolution")


def render_sheet(scene, lighting="blinn_phong", shading="phong", shadows="raytraced", supersampling=1,
                 shadow_options=None, cube_map_resolution=kinds_module.DEFAULT_CUBE_MAP_RESOLUTION, progress=None):
    """Render the three kinds side by side, score them and compose the sheet; a :class:`ReflectionSheet`."""
    if shadows not in TECHNIQUES:
        raise ValueError(f"shadows: must be one of {', '.join(TECHNIQUES)}; got {shadows!r}")
    materials = reflective_materials(scene)
    options = {"cube_map_resolution": cube_map_resolution}
    kinds_module.read_options(options)
    check_sheet(scene, supersampling, shadows, shadow_options, cube_map_resolution, output=None)
    results, entries, renderers = {}, {}, {}
    cache = SceneCache()          # the three share the geometry, the Embree scene and the topology
    for i, kind in enumerate(KINDS):
        if progress is not None:
            progress(i / len(KINDS), f"reflections: {HEADERS[kind]}")
        within = None if progress is None else \
            (lambda f, m, i=i, kind=kind: progress((i + f) / len(KINDS), f"{HEADERS[kind]}: {m}"))
        renderer = Renderer(with_reflection(scene, materials, kind), supersampling, shadow_options, within,
                            cache=cache, reflection_options=options)
        t0 = time.perf_counter()
        results[kind] = renderer.render(lighting, shading, shadows)
        entries[kind] = {"seconds": time.perf_counter() - t0}
        if kind == "cube_map":
            entries[kind]["cube_map_seconds"] = renderer.timings.seconds.get("reflections: cube map", 0.0)
        renderers[kind] = renderer
    reference = results[REFERENCE]
    mask = reflective_pixels(renderers[REFERENCE], reference, materials)
    meshes = _meshes_of(scene, materials)
    geometry = renderers[REFERENCE].base_geometry
    tri = reference.triangle
    mesh_of_pixel = np.where(tri >= 0, np.take(geometry.mesh_id, np.where(tri >= 0, tri, 0)), -1)
    errors = {}
    for kind in KINDS:
        e = entries[kind]
        if kind == REFERENCE:
            e["reference"] = True
            continue
        e["mean_abs_error"] = mean_abs_error(results[kind].color, reference.color, mask)
        e["per_object"] = {scene.meshes[m].name: mean_abs_error(results[kind].color, reference.color,
                                                                mask & (mesh_of_pixel == m)) for m in meshes}
        errors[kind] = np.where(mask, np.abs(results[kind].color - reference.color).mean(axis=2), 0.0)
    if progress is not None:
        progress(1.0, "reflections: sheet")

    cam = scene.camera
    scale = scale_for(3 * cam.width)
    vmax = max([float(np.percentile(err[mask], 99)) if mask.any() else 0.0 for err in errors.values()] + [1e-3])
    cells = [[results[k].color for k in KINDS]]
    captions = [[_caption(entries[k], mask) for k in KINDS]]
    row_labels = ["Render"]
    row = [heatmap(errors[k], 0.0, vmax, label="", scale=scale) for k in ("environment",
                                                                                               "cube_map")]
    row.append(_mask_picture(reference.color, mask))
    cells.append(row)
    captions.append(["|error| per pixel, mean of RGB\n(one scale for both)",
                     "|error| per pixel, mean of RGB\n(parallax: what is near moves)",
                     f"reflective pixels: {int(mask.sum())}"])
    row_labels.append("Against\nray traced")
    if meshes:
        cube = renderers["cube_map"].cube_map(meshes[0], lighting, shading, shadows)
        size = max(16, cam.width // 4)
        cells.append([None, unfolded(cube, size), None])
        captions.append([None, f"cube map of {scene.meshes[meshes[0]].name!r}, {cube.resolution}^2 a face\n"
                               "+x -y -x +y, +z above -y, -z below +y", None])
        row_labels.append("Cube map")
    chars = [max([c[j].shape[1] for c in cells if c[j] is not None] + [0]) // (ADVANCE * scale) for j in range(3)]
    captions = [[_wrap(c, max(chars[j], 32)) for j, c in enumerate(r)] for r in captions]
    headers = [HEADERS[k] for k in KINDS]
    names = [scene.meshes[m].name for m in meshes]
    title = (f"Reflections of {', '.join(names[:4])}{' ...' if len(names) > 4 else ''}: "
             f"{label(lighting)}, {label(shading)} shading, {label(shadows)}, {cam.width}x{cam.height}")
    grid = compose_grid(cells, row_labels=row_labels, col_labels=headers, title=title, captions=captions,
                        scale=scale)
    return ReflectionSheet(grid.image, entries, results, headers, row_labels, captions, grid.boxes, scale, mask,
                           names)


def _caption(entry, mask):
    if entry.get("reference"):
        return f"reference\n{entry['seconds']:.2f} s"
    extra = f", cube map {entry['cube_map_seconds']:.2f} s" if "cube_map_seconds" in entry else ""
    return f"mean |error| {entry['mean_abs_error']:.4f}\n{entry['seconds']:.2f} s{extra}"


def _mask_picture(color, mask):
    """The reference render dimmed outside the reflective pixels."""
    out = color * np.where(mask, 1.0, 0.2)[..., None]
    return out.astype(np.float32)


def caption(kind, entry):
    """One line per kind for the command line."""
    if entry.get("reference"):
        return f"reference  {entry['seconds']:.2f} s"
    return f"mean |error| {entry['mean_abs_error']:.4f}  {entry['seconds']:.2f} s"


def write_sheet(scene, output, json_path=None, lighting="blinn_phong", shading="phong", shadows="raytraced",
                supersampling=1, shadow_options=None, cube_map_resolution=kinds_module.DEFAULT_CUBE_MAP_RESOLUTION,
                progress=None, extra=None):
    """Render :func:`render_sheet`, write the image to ``output`` and the scores to ``json_path``
    (default: ``output`` with .json); returns (image path, JSON path)."""
    check_sheet(scene, supersampling, shadows, shadow_options, cube_map_resolution, output=output)
    sheet = render_sheet(scene, lighting, shading, shadows, supersampling, shadow_options, cube_map_resolution,
                         progress)
    image_path = write_image(output, sheet.image)
    json_path = json_path or os.path.splitext(output)[0] + ".json"
    cam = scene.camera
    report = {"reference": REFERENCE, "lighting": lighting, "shading": shading, "shadows": shadows,
              "supersampling": supersampling, "cube_map_resolution": cube_map_resolution,
              "shadow_options": dict(shadow_options or {}),
              "scene": {"triangles": scene.triangle_count, "resolution": [cam.width, cam.height]},
              "objects": sheet.objects, "reflective_pixels": int(sheet.mask.sum()),
              "compared": "mean over the reflective pixels of the mean over R, G, B of |linear colour - reference|",
              "columns": dict(zip(KINDS, sheet.headers)),
              "kinds": sheet.scores}
    report.update(extra or {})
    write_text(json_path, json.dumps(_finite(report), indent=2, allow_nan=False))
    return image_path, json_path


def _finite(value):
    """``value`` with every NaN (an object with no reflective pixel in view) as None (JSON null)."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, float) and value != value:
        return None
    return value
