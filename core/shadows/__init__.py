"""Shadow techniques: the shadow term S(p, l) of slide 62 for every light.

``compute`` is the one entry point the renderer calls; it returns the
visibility of each light at each covered camera sample.  One module per
technique: ``raytrace`` (Embree occlusion rays, the reference),
``shadow_map`` (slides 79 to 81, cube maps for point lights), ``psm``
(perspective shadow maps, slides 82 to 95) and ``volume`` (stencil shadow
volumes, slides 64 to 78).
"""

from __future__ import annotations

import importlib

import numpy as np

TECHNIQUES = ("none", "raytraced", "shadow_map", "psm", "shadow_volume")

_MODULES = {"raytraced": "raytrace", "shadow_map": "shadow_map", "psm": "psm", "shadow_volume": "volume"}


class ShadowUnavailable(RuntimeError):
    """A technique cannot run here (for example embreex is not installed)."""


def compute(technique, scene, geometry, surface, options=None, progress=None):
    """S(p, l) per light and covered sample, (L, K) float32 in [0, 1].

    Parameters
    ----------
    technique : one of TECHNIQUES
    scene : core.Scene
    geometry : core.geometry.SceneGeometry
    surface : core.visibility.Surface (the camera pass)
    options : dict or None, technique parameters (see each module's OPTIONS)
    progress : callable(fraction, message) or None; may raise core.Cancelled
    """
    if technique not in TECHNIQUES:
        raise ValueError(f"shadows: must be one of {', '.join(TECHNIQUES)}; got {technique!r}")
    n_lights, k = len(scene.lights), surface.count
    if technique == "none" or n_lights == 0 or k == 0:
        return np.ones((n_lights, k), dtype=np.float32)
    module = importlib.import_module(f".{_MODULES[technique]}", __name__)
    return module.compute(scene, geometry, surface, dict(options or {}), progress)
