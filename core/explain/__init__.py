"""Pictures that explain the shadow techniques, and the shadow sheet that compares them.

This package sits above the renderer (it renders through
:class:`core.Renderer`), beside :mod:`core.compare`; the techniques it
explains (:mod:`core.shadows`) sit below it.

- :mod:`.pictures`: shadow maps as depth images, texel footprints on screen,
  mismatches against a reference (slides 79 to 94);
- :mod:`.volume_pictures`: silhouette edges, stencil counts and shadow
  volumes (slides 64 to 78);
- :mod:`.sheet`: every technique on one scene, side by side, scored;
- :mod:`.reflections`: environment map, reflection cube map and ray-traced
  mirror side by side, scored against the mirror (slides 15, 98).
"""

from __future__ import annotations

import numpy as np


def check_light(scene, light):
    """The index of ``light`` (an index or a light's name) in ``scene.lights``; ValueError if none."""
    n = len(scene.lights)
    if n == 0:
        raise ValueError("light: the scene has no lights; add one to see its shadows")
    if isinstance(light, str):
        names = [lt.name for lt in scene.lights]
        if light not in names:
            raise ValueError(f"light: no light named {light!r}; the scene has {names}")
        return names.index(light)
    if isinstance(light, bool) or not isinstance(light, (int, np.integer)) or not 0 <= light < n:
        raise ValueError(f"light: must be an index in 0..{n - 1} or a light name (the scene has {n} lights), "
                         f"got {light!r}")
    return int(light)


def flip_if_mirrored(renderer, image, axis=1):
    """``image`` flipped left-right (along ``axis``, its W axis) when the camera is mirrored.

    The camera pass of a mirrored camera (``Camera.mirrored``) runs through
    the unmirrored frame, and :class:`core.Renderer` flips its Results at the
    end (:func:`core.render.mirror_result`); whatever a picture takes from
    ``renderer.surface()`` must be flipped the same way to sit on the Result.
    The flip is its own inverse: it also takes a Result's image back to the
    surface's frame.
    """
    if not renderer.scene.camera.mirrored:
        return image
    return np.ascontiguousarray(np.flip(image, axis))


def surface_pixels(renderer, values, reduce="pick"):
    """Values on the camera pass's sample grid, (..., Hs * Ws), as the Result's pixels (..., H, W).

    "pick": the sample at sub-position (s // 2, s // 2) of each pixel, like
    :class:`core.Result`'s per-pixel channels; "mean": the box filter, like
    ``Result.color``.  Flipped left-right for a mirrored camera
    (:func:`flip_if_mirrored`), so that the pixels match the Result's.
    """
    if reduce not in ("pick", "mean"):
        raise ValueError(f"reduce: must be 'pick' or 'mean', got {reduce!r}")
    s = renderer.s
    cam = renderer.scene.camera
    values = np.asarray(values)
    lead = values.shape[:-1]
    v = values.reshape(lead + (cam.height, s, cam.width, s))
    axes = (len(lead) + 1, len(lead) + 3)
    out = v.mean(axis=axes) if reduce == "mean" else v[..., :, s // 2, :, s // 2]
    return flip_if_mirrored(renderer, out, axis=-1)
