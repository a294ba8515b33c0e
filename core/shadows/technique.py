"""The interface every shadow technique implements, and the options it declares.

A technique is one class (one module of :mod:`core.shadows`, one line of its
registry).  :func:`core.shadows.compute` owns everything the techniques
share: it validates the options once, runs the reach test, loops over the
lights, picks the samples each light reaches, reports progress (which may
cancel) and fills S.  A technique says only

- how it prepares for a scene (``__init__``: say, the mesh topology of the
  shadow volumes) and for one light (:meth:`Technique.prepare_light`: say,
  fitting the shadow maps to the samples), and
- what the visibility of given samples is (:meth:`Technique.visibility`).

Sized lights sampled by several rays, or a shadow volume per light sample,
fit the same shape: the per-light preparation chooses the light samples and
the visibility averages over them.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..scene import SceneError
from .terminator import DEFAULT_TERMINATOR_OFFSET


class ShadowUnavailable(RuntimeError):
    """A technique cannot run here (for example embreex is not installed)."""


class Option(NamedTuple):
    """One shadow option a technique reads from ``shadow_options``.

    kind : "int", "float" or "choice"
    low, high : the closed range of an "int" or "float"
    choices : the values of a "choice"
    odd : an "int" that must be odd (filter sizes)
    high_open : the range of an "int" or "float" excludes ``high``
    none : None is allowed (it means: use another option's value)
    note : what the number means, quoted in the error message
    """

    name: str
    default: object
    kind: str
    low: float = None
    high: float = None
    choices: tuple = ()
    odd: bool = False
    high_open: bool = False
    none: bool = False
    note: str = ""

    def read(self, value):
        """The validated value; SceneError naming the option, the value and what it must be."""
        if value is None and self.none:
            return None
        if self.kind == "choice":
            if value not in self.choices:
                raise SceneError(f"{self.name}: must be one of {', '.join(map(str, self.choices))}; got {value!r}")
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            kind = "an integer" if self.kind == "int" else "a number"
            raise SceneError(f"{self.name}: must be {kind}, got {value!r}")
        note = f" ({self.note})" if self.note else ""
        try:
            v = float(value)
        except OverflowError:          # an integer beyond float's range
            v = math.inf
        if not math.isfinite(v):
            raise SceneError(f"{self.name}: must be a finite number{note}, got {value!r}")
        if self.kind == "int":
            if v != int(v):
                raise SceneError(f"{self.name}: must be an integer, got {value!r}")
            v = int(v)
        if not (self.low <= v < self.high if self.high_open else self.low <= v <= self.high):
            bracket = ")" if self.high_open else "]"
            raise SceneError(f"{self.name}: must be in [{self.low}, {self.high}{bracket}{note}, got {v}")
        if self.odd and v % 2 == 0:
            raise SceneError(f"{self.name}: must be odd (1 = a single test, 3 = 3x3 texels, ...), got {v}; use {v + 1}")
        return v


# The options of the shadow loop itself, read by every technique (core.shadows.compute).
# The shadow terminator of smooth-shaded meshes (core.shadows.terminator): Cycles'
# "Shadow Terminator > Geometry Offset" cutoff; 0 takes every shadow on the flat facets.
TERMINATOR_OFFSET = Option("terminator_offset", DEFAULT_TERMINATOR_OFFSET, "float", 0.0, 1.0,
                           note="the cosine below which the shadow point of a smooth-shaded triangle moves to "
                                "its smooth surface; 0 = off")
COMMON_OPTIONS = (TERMINATOR_OFFSET,)


def read_options(options, techniques):
    """Every option the ``techniques`` (classes) declare: name -> validated value (defaults filled in).

    One dictionary of options serves every technique (a comparison renders
    several with the same options), so a key is known when any technique
    declares it (or the shadow loop: :data:`COMMON_OPTIONS`); an unknown
    key (a misspelt one, say) is an error that lists the known ones.
    """
    declared = {option.name: option for option in COMMON_OPTIONS}
    for technique in techniques:
        for option in technique.options:
            declared.setdefault(option.name, option)
    given = dict(options or {})
    unknown = sorted(set(given) - set(declared), key=str)
    if unknown:
        raise SceneError(f"shadow_options: unknown option {unknown[0]!r}; the known ones are "
                         f"{', '.join(sorted(declared))}")
    return {name: option.read(given.get(name, option.default)) for name, option in declared.items()}


class Samples:
    """The camera samples one light reaches; ``len()`` is their number k.

    index : a slice of every covered sample, or (k,) int64 indices into them
    position : (3, k) float64 coordinate rows, world space: where S is taken,
        the visible surface point, moved by the terminator offset on curved
        triangles of smooth-shaded meshes (:mod:`core.shadows.terminator`)
    normal : (3, k) float64, unit normals facing the light: the geometric
        normal, or the interpolated one where only the smooth shading
        reaches the sample (the facet faces away from the light)
    distance : (k,) float64, distance to the camera
    offset : (3, k) float64 or None, the terminator offset added to
        ``position`` (zero rows where none; None where no sample moved):
        what a technique that cannot take S at an arbitrary point (the
        stencil test of the shadow volumes) reads instead.  Made on first
        read from ``moved`` = (at (m,) int64, rows (3, m)): the offsets of
        the samples at ``at`` (most techniques never read it, and a (3, k)
        array per light is not made for them)
    """

    __slots__ = ("index", "position", "normal", "distance", "_offset", "_moved")

    def __init__(self, index, position, normal, distance, offset=None, moved=None):
        self.index, self.position, self.normal, self.distance = index, position, normal, distance
        self._offset, self._moved = offset, moved

    @property
    def offset(self):
        if self._offset is None and self._moved is not None:
            at, rows = self._moved
            offset = np.zeros_like(self.position)
            offset[:, at] = rows
            self._offset, self._moved = offset, None
        return self._offset

    def moved_rows(self):
        """(at, rows): the positions among these samples that the terminator moved and their
        (3, n) offsets, or None (none moved), without making the full (3, K) ``offset``."""
        if self._moved is not None:
            return self._moved
        if self._offset is None:
            return None
        return np.arange(self._offset.shape[1]), self._offset

    def __len__(self):
        return self.position.shape[1]


class Technique:
    """A shadow technique: S(p, l) of given samples for one light at a time.

    Subclasses set ``name`` (the value of ``shadows=``), ``label`` (the text
    of progress messages) and ``options`` (a tuple of :class:`Option`), and
    implement :meth:`visibility`, and :meth:`prepare_light` when they have
    per-light work that is not the samples' visibility.

    Parameters
    ----------
    scene : core.Scene
    geometry : core.geometry.SceneGeometry
    surface : core.visibility.Surface (the camera pass)
    options : dict, :func:`read_options` of every registered technique
    state : core.shadows.state.ShadowState, what the render's shadow passes share
    progress : callable(fraction, message) or None, for the long shared
        preparation a subclass starts here (building the state's Embree
        scene or topology); may raise core.Cancelled
    """

    name = ""
    label = ""
    options = ()

    def __init__(self, scene, geometry, surface, options, state, progress=None):
        self.scene, self.geometry, self.surface = scene, geometry, surface
        self.opts, self.state = options, state

    def prepare_light(self, light, samples):
        """What :meth:`visibility` needs of ``light`` (Samples ``samples``); the light itself by default."""
        return light

    def visibility(self, prepared, samples, progress):
        """S (k,) float32 in [0, 1] of the samples, from what :meth:`prepare_light` returned.

        ``progress(fraction, message)``: within this light (may raise core.Cancelled).
        """
        raise NotImplementedError
