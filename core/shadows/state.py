"""What the shadow passes of one render share, owned by the :class:`core.Renderer`.

Built on first use and kept while the renderer lives, so that every
technique and every variant of a comparison grid pays for it once: the
reach test of the scene's lights, the Embree scene of the geometry, the
meshes' edge topology (shadow volumes, and which meshes are closed for the
shadow maps' caster culling), and a whole-map depth buffer for reuse.

What depends on the geometry alone (the Embree scene, the topology, the
closed orientation, the map buffer) lives in a :class:`GeometryBuilds`
that every ShadowState of that geometry shares: a new camera or new lights
make a new ShadowState (a new reach test) over the same builds, and only a
new geometry (an edited mesh) makes new builds.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from .. import threads
from ..alpha import Cutout, alpha_tests, same_tests
from ..timings import StageTimes
from . import cutout, raytrace, volume
from .reach import reach
from .terminator import DEFAULT_TERMINATOR_OFFSET, smooth_surface

MAP_BUFFER_MAX_TEXELS = 4096 * 4096     # largest whole-map buffer kept for reuse between maps (128 MB)
MAGNITUDE_STEP = 1 << 20              # vertices or triangles per step of the triangle magnitudes (about 0.05 s)


class GeometryBuilds:
    """What every shadow pass of one :class:`~core.geometry.SceneGeometry` shares, whatever the
    camera and the lights: the Embree scene, the topology, the closed orientation, the map buffer,
    the triangles' magnitudes (the ray offsets' scale).

    Attributes
    ----------
    geometry : the SceneGeometry they are built from
    counts : collections.Counter, how often each was built ("embree", "topology") over the
        lives of the builds that shared this counter (a renderer passes its own, so that an edit
        that makes new builds adds to the same count)
    """

    def __init__(self, geometry, counts=None):
        self.geometry = geometry
        self.embree = self.topology = self.closed = self.map_buffer = None
        self.counts = Counter() if counts is None else counts
        self.cutout = {}        # backend -> (alpha_tests of the materials, CutoutOccluders or None)
        self.magnitude = None

    def triangle_magnitude(self, progress=None):
        """V (F,) float64 per triangle of the geometry, the largest |coordinate| of its corners
        (:func:`core.shadows.raytrace.triangle_magnitude`), computed once per geometry: a new camera
        then only gathers it at its samples' triangles (the same values to the bit: a max is exact)."""
        if self.magnitude is None:
            # The same values as raytrace.triangle_magnitude(g, all triangles), in steps of
            # MAGNITUDE_STEP vertices or triangles with ``progress`` between them (a scene of
            # 10M triangles took 1.9 s in one step).
            g = self.geometry
            vertex = np.empty(len(g.positions))
            for a in range(0, len(g.positions), MAGNITUDE_STEP):
                vertex[a:a + MAGNITUDE_STEP] = raytrace.row_max(np.abs(g.positions[a:a + MAGNITUDE_STEP]))
                if progress is not None:
                    progress(0.0, "ray-traced shadows")
            magnitude = np.empty(len(g.triangles))
            for a in range(0, len(g.triangles), MAGNITUDE_STEP):
                magnitude[a:a + MAGNITUDE_STEP] = raytrace.row_max(np.take(vertex, g.triangles[a:a + MAGNITUDE_STEP]))
                if progress is not None:
                    progress(0.0, "ray-traced shadows")
            self.magnitude = magnitude
        return self.magnitude


def _built(name, counted):
    """A ShadowState attribute kept in its GeometryBuilds (``counted``: each assignment is a build)."""
    def get(self):
        return getattr(self.builds, name)

    def put(self, value):
        if counted and value is not None:
            self.builds.counts[name] += 1
        setattr(self.builds, name, value)

    return property(get, put)


class ShadowState:
    """The shared, derived data of one scene's shadow passes.

    Parameters
    ----------
    scene : core.Scene
    geometry : core.geometry.SceneGeometry (the one every shadow pass uses)
    surface : core.visibility.Surface (the camera pass)
    timings : core.timings.StageTimes or None (a new one)
    builds : :class:`GeometryBuilds` of ``geometry`` or None (new ones): what states of other
        cameras or lights of the same geometry built already
    threads : int >= 1, the threads the shadow passes may spread their chunks
        over (resolved: :func:`core.threads.resolve`; results do not depend on it)
    """

    _embree = _built("embree", True)
    _topology = _built("topology", True)
    _closed = _built("closed", False)
    _map_buffer = _built("map_buffer", False)

    def __init__(self, scene, geometry, surface, timings=None, builds=None, threads=1):
        self.scene, self.geometry, self.surface = scene, geometry, surface
        self.timings = StageTimes() if timings is None else timings
        if builds is not None and builds.geometry is not geometry:
            raise ValueError("ShadowState: the builds are of another geometry")
        self.builds = GeometryBuilds(geometry) if builds is None else builds
        self.threads = int(threads)
        self._reach = None
        # The smooth surface depends on the camera pass (its samples): the state's own.
        self._smooth, self._reach_smooth = False, None

    def reach(self, terminator_offset=DEFAULT_TERMINATOR_OFFSET):
        """:func:`core.shadows.reach` of the scene's lights, (L, K) bool.

        With ``terminator_offset`` > 0 (the option's default) the samples the
        smooth shading of curved triangles lights are reached too (:meth:`smooth`).
        """
        if terminator_offset > 0 and self.smooth() is not None:
            if self._reach_smooth is None:
                self._reach_smooth = reach(self.scene, self.surface, self.smooth(), self.threads)
            return self._reach_smooth
        if self._reach is None:
            self._reach = reach(self.scene, self.surface, n_threads=self.threads)
        return self._reach

    def smooth(self):
        """:func:`core.shadows.terminator.smooth_surface` of the camera pass (None without curved triangles)."""
        if self._smooth is False:
            self._smooth = smooth_surface(self.geometry, self.surface)
        return self._smooth

    # Each cache below is assigned only once complete, so a progress callback that
    # raises (core.Cancelled) part-way leaves it unset, and the next render builds it again.

    def embree(self, progress=None):
        """The geometry's :class:`core.shadows.raytrace.EmbreeScene` (raises ShadowUnavailable without embreex).

        ``progress(fraction, message)``: called between the parts of the build (may raise core.Cancelled).
        """
        if self._embree is None:
            with self.timings.stage("raytraced: Embree scene"):
                self._embree = raytrace.EmbreeScene(self.geometry, progress)
        return self._embree

    def cutout_occluders(self, backend, progress=None):
        """Shadow-ray occluders that let light through alpha-tested triangles
        (:class:`core.shadows.cutout.CutoutOccluders`), or None when no triangle is alpha-tested.

        Kept in the builds for the materials' alpha tests (:func:`core.alpha.alpha_tests`), so
        that another camera or a light edit of the same geometry and alpha tests reuses them.
        """
        tests = alpha_tests(self.scene.materials)
        have = self.builds.cutout.get(backend)
        if have is None or not same_tests(have[0], tests):
            cut = Cutout.of(self.scene, self.geometry)
            if cut is None:
                occluders = None
            else:
                with self.timings.stage("raytraced: alpha-tested occluders"):
                    occluders = cutout.CutoutOccluders(cut, self.geometry, backend, progress)
                self.builds.counts["alpha occluders"] += 1
            have = self.builds.cutout[backend] = (tests, occluders)
        return have[1]

    def topology(self, progress=None):
        """The meshes' :class:`core.shadows.volume.Topology` (``progress`` as for :meth:`embree`).

        Its steps are whole meshes (a mesh's weld and edge sort cannot be
        cut: about 1 us per triangle, 0.7 s for a mesh of 625k), so it runs
        on a worker while this thread keeps reporting (:func:`core.threads.beating`):
        a cancel is noticed within :data:`core.threads.BEAT` seconds.
        """
        if self._topology is None:
            with self.timings.stage("topology"):
                self._topology = threads.beating(lambda p: volume.topology(self.geometry, p), progress, "topology")
        return self._topology

    def closed_orientation(self, progress=None):
        """Per mesh (M,) int64: :func:`core.shadows.volume.closed_orientation` (``progress``: of the topology).

        Made from the kept topology when there is one; otherwise from a
        topology built for it and let go (not kept, not counted): the maps
        need only these M numbers, and the topology (140 bytes a triangle,
        125 MiB at 1M triangles) would stay alive through every light's
        pass.  A later shadow-volume pass builds (and keeps) its own.
        """
        return self.build_closed_orientation(progress)

    def build_closed_orientation(self, progress=None):
        """:meth:`closed_orientation`, made now if it is not yet (where ``progress`` can be reported)."""
        if self._closed is None:
            topo = self._topology
            if topo is None:
                with self.timings.stage("topology"):
                    topo = threads.beating(lambda p: volume.topology(self.geometry, p), progress, "topology")
            self._closed = volume.closed_orientation(self.geometry, topo)
        return self._closed

    def take_map_buffer(self, n):
        """A released (n,) float64 whole-map buffer, or None (its contents are garbage).

        A fresh 2048^2 buffer costs twice what refilling a used one does (the
        operating system maps and zeroes its pages first).
        """
        b, self._map_buffer = self._map_buffer, None
        return b if b is not None and len(b) == n else None

    def give_map_buffer(self, b):
        """Keep ``b`` for the next whole map of its size (at most MAP_BUFFER_MAX_TEXELS texels)."""
        if b is not None and len(b) <= MAP_BUFFER_MAX_TEXELS:
            self._map_buffer = b
