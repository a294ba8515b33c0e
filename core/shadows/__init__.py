"""Shadow techniques: the shadow term S(p, l) of slide 62 for every light.

:func:`compute` is the one entry point the renderer calls and the one loop
over lights; it returns the visibility of each light at each covered camera
sample.  One module per technique, each a
:class:`~core.shadows.technique.Technique` registered in :data:`REGISTRY`:
``raytrace`` (Embree occlusion rays, the reference), ``shadow_map`` (slides
79 to 81, cube maps for point lights; :mod:`.sparse_maps` is its optional
accelerator), ``psm`` (perspective shadow maps, slides 82 to 95) and
``volume`` (stencil shadow volumes, slides 64 to 78).

A new technique is one new module with one Technique subclass (its name,
options, per-light preparation and visibility of given samples) and one line
in :data:`REGISTRY`.

Where the light cannot reach a sample at all, S is 0 for every technique
(:func:`~core.shadows.reach`).  On smooth-shaded meshes the samples near the
terminator are moved to the smooth surface their normals describe before any
technique sees them (:mod:`.terminator`, the ``terminator_offset`` option),
so that the shadow follows the shading instead of the facets.  :func:`score` (``core.shadows.score``)
compares a technique's shadows with a reference's.
"""

from __future__ import annotations

import numpy as np

from .. import threads
from ..scene import SceneError
from .psm import PerspectiveShadowMaps
from .raytrace import RayTraced
from .reach import reach, reached_samples
from .score import score
from .shadow_map import ShadowMaps
from .state import ShadowState
from .technique import Option, Samples, ShadowUnavailable, Technique, read_options
from .volume import ShadowVolumes

# shadows= value -> Technique class; "none" computes nothing (S = 1).
REGISTRY = {
    "none": None,
    "raytraced": RayTraced,
    "shadow_map": ShadowMaps,
    "psm": PerspectiveShadowMaps,
    "shadow_volume": ShadowVolumes,
}
TECHNIQUES = tuple(REGISTRY)
SETUP_PART = 0.05   # the part of compute()'s progress given to the shared preparation

__all__ = ["REGISTRY", "TECHNIQUES", "Option", "Samples", "ShadowState", "ShadowUnavailable", "Technique",
           "compute", "validated_options", "reach", "reached_samples", "score", "soft_shadows"]


def validated_options(shadow_options):
    """``shadow_options`` validated against every registered technique's options, defaults filled in.

    Raises SceneError naming an unknown key (and listing the known ones) or
    a bad value (naming the option and what it must be).
    """
    return read_options(shadow_options, [t for t in REGISTRY.values() if t is not None])


def compute(technique, scene, geometry, surface, options=None, progress=None, state=None):
    """S(p, l) per light and covered sample, (L, K) float32 in [0, 1].

    For each light: the samples it reaches (S = 0 elsewhere), the
    technique's preparation for the light, and the visibility of those
    samples; progress is reported in bounded steps (the techniques' chunks
    of rays, triangles or samples) and may cancel.

    Parameters
    ----------
    technique : one of TECHNIQUES
    scene : core.Scene
    geometry : core.geometry.SceneGeometry
    surface : core.visibility.Surface (the camera pass)
    options : dict or None, shadow options (:func:`validated_options`)
    progress : callable(fraction, message) or None; may raise core.Cancelled
    state : :class:`ShadowState` or None: what the passes of one render share
        (the Renderer passes its own; None makes one for this call)
    """
    if technique not in REGISTRY:
        raise SceneError(f"shadows: must be one of {', '.join(TECHNIQUES)}; got {technique!r}")
    opts = validated_options(options)
    n_lights, k = len(scene.lights), surface.count
    cls = REGISTRY[technique]
    if cls is None or n_lights == 0 or k == 0:
        return np.ones((n_lights, k), dtype=np.float32)
    state = ShadowState(scene, geometry, surface) if state is None else state

    def report(fraction, message):
        if progress is not None:
            progress(fraction, message)

    def part(a, b, message=None):          # the progress of a step that covers [a, b] of this call
        return lambda f, m: report(a + (b - a) * min(max(f, 0.0), 1.0), m if message is None else message)

    # The shared preparation (the Embree scene, the meshes' topology: built once per
    # renderer) reports in steps too; then each light covers an equal part.
    cutoff = opts["terminator_offset"]
    reached = state.reach(cutoff)
    smooth = state.smooth() if cutoff > 0 else None
    method = cls(scene, geometry, surface, opts, state, progress=part(0.0, SETUP_PART, f"{cls.label}: preparing"))
    out = np.zeros((n_lights, k), dtype=np.float32)
    with threads.using(state.threads):            # the maps' rendering reads the count (threads.current)
        for i, light in enumerate(scene.lights):  # a loop over lights; the work inside is vectorized
            a = SETUP_PART + (1.0 - SETUP_PART) * i / n_lights
            b = SETUP_PART + (1.0 - SETUP_PART) * (i + 1) / n_lights
            report(a, f"{cls.label}: {light.name}")
            if not reached[i].any():
                continue
            samples = reached_samples(surface, reached[i], smooth, light, cutoff, state.threads)
            # A light's preparation (a technique's fit: passes over every triangle) reports
            # nothing itself: the caller's thread keeps reporting meanwhile.
            prepared = threads.beating(lambda _, light=light, samples=samples: method.prepare_light(light, samples),
                                       part(a, a), f"{cls.label}: {light.name}", first=False)
            out[i, samples.index] = method.visibility(prepared, samples, part(a, b))
            del samples, prepared                 # this light's copies and maps, before the next light's
    report(1.0, cls.label)
    return out


def soft_shadows(scene, geometry, surface, options=None, state=None, progress=None):
    """Ray-traced S(p, l) and its standard error per light and covered sample, (L, K) float32 each.

    The same S as ``compute("raytraced", ...)`` with the same options (hard
    lights: one ray, standard error 0; lights with a size:
    :func:`core.shadows.raytrace.soft_visibility`), with the standard error
    beside it, for scoring against the reference (e.g. with
    ``soft_shadow_rays`` = :data:`core.shadows.raytrace.CONVERGED_SOFT_SHADOW_RAYS`).
    S and the error are 0 where the light cannot reach a sample.
    ``progress(fraction, message)``: per chunk of rays (may raise core.Cancelled).
    """
    opts = validated_options(options)
    n_lights, k = len(scene.lights), surface.count
    shadow = np.zeros((n_lights, k), dtype=np.float32)
    error = np.zeros((n_lights, k), dtype=np.float32)
    if n_lights == 0 or k == 0:
        return shadow, error
    state = ShadowState(scene, geometry, surface) if state is None else state
    method = RayTraced(scene, geometry, surface, opts, state)
    cutoff = opts["terminator_offset"]
    reached = state.reach(cutoff)
    smooth = state.smooth() if cutoff > 0 else None
    for i, light in enumerate(scene.lights):      # a loop over lights; the work inside is vectorized
        if not reached[i].any():
            continue
        samples = reached_samples(surface, reached[i], smooth, light, cutoff)
        part = None if progress is None else (lambda f, m, i=i: progress((i + min(max(f, 0.0), 1.0)) / n_lights, m))
        shadow[i, samples.index], error[i, samples.index] = method.visibility_and_error(light, samples, part)
        del samples                               # this light's copies, before the next light's
    return shadow, error
