"""``core.render``: one image of a scene with one lighting model, shading mode
and shadow technique.

The passes, in the order data flows (STYLE.md):
scene -> :class:`~core.geometry.SceneGeometry` (world space, normals)
-> camera pass (:func:`~core.visibility.camera_pass`: what each sample sees)
-> shadows (S(p, l) per light and sample) -> shading (colour per sample)
-> depth cueing -> box filter -> :class:`Result`.
:class:`Renderer` keeps the shared passes so that :func:`core.compare` pays
for visibility and shadows once for a whole grid, and across
:meth:`Renderer.update` (a moved light, a new material, camera or mesh)
keeps what the change leaves valid, e.g. for the viewport's frames
(docs/architecture.md, "What a change rebuilds").
"""

from __future__ import annotations

import copy
import time
from collections import Counter

import numpy as np

from . import budget, envmap, memory, reflections
from . import lighting as lighting_models
from . import shading as shading_modes
from . import shadows as shadow_techniques
from . import threads as thread_pool
from .alpha import Cutout, alpha_tests, same_tests
from .geometry import SceneGeometry
from .normals import WEIGHTINGS
from .principled import Principled
from .scene import AreaLight, Camera, DepthCue, DirectionalLight, Material, PointLight, Scene, SceneError, SpotLight
from .shadows import raytrace
from .shadows.state import GeometryBuilds
from .timings import StageTimes
from .visibility import camera_pass, camera_ray_directions, screen_barycentrics

memory.limit_arenas()       # one malloc arena for every thread of the passes (core/memory.py)

INTERPOLATIONS = ("perspective", "screen")
VISIBILITY = ("auto", "raster", "embree")     # how the camera pass finds each sample's triangle


class Cancelled(Exception):
    """Raised by a progress callback to stop a render; render() re-raises it."""


class Result:
    """The output of :func:`render`.

    Attributes
    ----------
    color : (H, W, 3) float32, linear RGB (premultiplied by coverage; where no surface is seen,
        the scene's environment, or black without one)
    alpha : (H, W) float32, coverage in [0, 1]; 1 everywhere when the scene has an environment
        visible to the camera
    depth : (H, W) float32, distance from the camera, +inf on background
    triangle : (H, W) int32, global triangle index (meshes in scene order), -1 on background
    normal : (H, W, 3) float32, world-space shading normal (facing the viewer), 0 on background
    shadow : (L, H, W) float32, S(p, l) per light, 1 on background
    light_names : list of str
    settings : dict, the variant that produced the image
    timings : dict or None, seconds per stage of the renderer that made it
        (:class:`core.timings.StageTimes`; Blender's Print Timings shows them)
    """

    def __init__(self, color, alpha, depth, triangle, normal, shadow, light_names, settings, timings=None):
        self.color, self.alpha, self.depth = color, alpha, depth
        self.triangle, self.normal, self.shadow = triangle, normal, shadow
        self.light_names, self.settings = light_names, settings
        self.timings = timings

    @property
    def width(self):
        return self.color.shape[1]

    @property
    def height(self):
        return self.color.shape[0]

    def __repr__(self):
        return f"Result({self.width}x{self.height}, {self.settings})"


def _check_choice(field, value, allowed):
    if value not in allowed:
        raise SceneError(f"{field}: must be one of {', '.join(allowed)}; got {value!r}")


def check_threads(threads):
    """The thread count of a ``threads`` setting (None or 0: every core this process may use)."""
    try:
        return thread_pool.resolve(threads)
    except ValueError:
        raise SceneError(f"threads: must be None or 0 (all cores) or a whole number >= 1; got {threads!r}") from None


PROGRESS_INTERVAL = 0.05    # seconds: calls within one stage closer than this are not passed on
# The shading's normals and material parameters are made beside the shadows (Renderer._shading_inputs)
# only up to this many samples (960x540 at one sample a pixel): they are then alive through the
# shadow pass's peak, at about 20-25 bytes a sample (+35-50 MiB at 1920x1080 and 1M triangles,
# measured by bench/bench_memory.py), for about 0.02 s of a 960x540 frame on two cores.  Larger
# renders make them after the shadows, within the memory the figures allow.
EARLY_SHADING_MAX_SAMPLES = 1 << 19


class _Progress:
    """Maps stage fractions onto the caller's callback (which may raise Cancelled).

    The passes report in bounded steps (per mesh, per chunk of triangles,
    rays or samples: see each pass), so that a cancel is noticed within a
    fraction of a second whatever the scene's size.  Calls that repeat the
    previous message less than :data:`PROGRESS_INTERVAL` after the last one
    passed on are dropped, so the per-chunk calls cost next to nothing in
    the caller's callback; a new message and the end (fraction 1) always
    pass.  The views made by :meth:`sub` share that throttle.
    """

    def __init__(self, callback, start=0.0, stop=1.0, _last=None):
        self.callback, self.start, self.stop = callback, start, stop
        self._last = [None, -np.inf] if _last is None else _last     # [message, time] of the last call passed on

    def __call__(self, fraction, message):
        if self.callback is None:
            return
        fraction = min(max(fraction, 0.0), 1.0)
        now = time.perf_counter()
        last = self._last
        if message == last[0] and now - last[1] < PROGRESS_INTERVAL and fraction < 1.0:
            return
        last[0], last[1] = message, now
        self.callback(self.start + (self.stop - self.start) * fraction, message)

    def sub(self, a, b):
        span = self.stop - self.start
        return _Progress(self.callback, self.start + span * a, self.start + span * b, self._last)


# The part of a render's progress (0 to 1) each pass covers.  Each pass reports
# in bounded steps (per mesh, per chunk of triangles, rays or samples).
_GEOMETRY, _VISIBILITY, _SHADOWS, _SHADING, _RESOLVE = (0.0, 0.1), (0.1, 0.3), (0.3, 0.7), (0.7, 0.95), 0.95


_KEEP = object()      # update(progress=...) not given
SCENE_FIELDS = ("meshes", "materials", "lights", "camera", "ambient", "depth_cue", "environment", "ambient_source")


class SceneCache:
    """What renders of one list of meshes share whatever their camera, lights and materials.

    The world-space :class:`~core.geometry.SceneGeometry` per normal
    weighting and the shadow passes' :class:`~core.shadows.state.GeometryBuilds`
    (the Embree scene, the meshes' topology) of that geometry.  A
    :class:`Renderer` makes its own; renderers of other cameras of the same
    scene (the viewport's reduced preview and its full frame) may share one,
    and then build these once for both.

    The meshes are compared by identity (``is``): a list in which mesh ``i``
    is a new object rebuilds the geometry, copying every other mesh from
    the old one (:class:`~core.geometry.SceneGeometry`'s ``previous``), and
    drops the builds.

    Attributes
    ----------
    builds : collections.Counter
        How often each part was built: "geometry" (one per weighting and
        list of meshes), "embree", "topology".
    """

    def __init__(self):
        self.meshes = None                  # tuple of the Mesh objects the entries below are of
        self._geometry = {}                 # normal weighting -> SceneGeometry
        self._previous = {}                 # normal weighting -> SceneGeometry of the meshes before the last change
        self._builds = None                 # GeometryBuilds of the first geometry made
        self.builds = Counter()

    def _use(self, meshes):
        meshes = tuple(meshes)
        if self.meshes is not None and len(meshes) == len(self.meshes) and all(
                a is b for a, b in zip(meshes, self.meshes)):
            return
        if self.meshes is not None:
            self._previous = self._geometry or self._previous
        self.meshes, self._geometry, self._builds = meshes, {}, None

    def geometry(self, scene, weighting, progress=None):
        """The SceneGeometry of ``scene.meshes`` with ``weighting``, built once per list of meshes."""
        self._use(scene.meshes)
        if weighting not in self._geometry:
            previous = self._previous.get(weighting)
            self._geometry[weighting] = SceneGeometry(scene, weighting, progress=progress, previous=previous)
            self._previous.pop(weighting, None)
            self.builds["geometry"] += 1
        return self._geometry[weighting]

    def base_geometry(self, scene, progress=None):
        """A geometry of ``scene.meshes`` for passes that need no shading normals (any weighting will do)."""
        self._use(scene.meshes)
        if self._geometry:
            return next(iter(self._geometry.values()))
        return self.geometry(scene, "area", progress)

    def shadow_builds(self, geometry):
        """The :class:`~core.shadows.state.GeometryBuilds` of ``geometry`` (one of this cache's)."""
        if self._builds is None or self._builds.geometry is not geometry:
            self._builds = GeometryBuilds(geometry, self.builds)
        return self._builds


_VALUE_TYPES = (Camera, PointLight, SpotLight, DirectionalLight, AreaLight, Material, Principled, DepthCue)


def same_value(a, b, ignore=()):
    """Whether two scene values are equal: the same object, or the same type with equal fields.

    Arrays compare by shape, dtype and values; cameras, lights, materials
    (and their Principled parameters) and depth cues field by field
    (``ignore``: field names left out at the top level, e.g. a light's
    name, which no pass but the result's labels reads); anything else (a
    texture, an environment) by identity, so that a texture read again from
    its file counts as changed.
    """
    if a is b:
        return True
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.shape == b.shape
                and a.dtype == b.dtype and bool(np.array_equal(a, b)))
    if isinstance(a, (bool, int, float, complex, str, bytes)) or a is None:
        return type(a) is type(b) and a == b
    if isinstance(a, (tuple, list)):
        return type(a) is type(b) and len(a) == len(b) and all(same_value(x, y) for x, y in zip(a, b))
    if isinstance(a, dict):
        return type(b) is dict and a.keys() == b.keys() and all(same_value(a[k], b[k]) for k in a)
    if isinstance(a, _VALUE_TYPES) and type(a) is type(b):
        # Fields named with a leading underscore are what a value keeps of its own fields
        # (a camera's inverse), never a field itself.
        da, db = vars(a), vars(b)
        keys = {k for k in da if not k.startswith("_")} - set(ignore)
        return keys == {k for k in db if not k.startswith("_")} - set(ignore) and \
            all(same_value(da[k], db[k]) for k in keys)
    return False


def _replaced(field, old, value):
    """The new list of ``field``: ``value`` itself (a list), or ``old`` with the entries of a dict
    ``{index: item}`` replaced."""
    if not isinstance(value, dict):
        return value
    out = list(old)
    for i, item in value.items():
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i < len(out):
            raise SceneError(f"Renderer.update: {field}={{{i!r}: ...}}: the index must be 0..{len(out) - 1} "
                             f"(the scene has {len(out)} {field}); give the whole list to add or remove some")
        out[int(i)] = item
    return out


class Renderer:
    """Shared passes of one scene, cached for reuse across renders and updates.

    Parameters
    ----------
    scene : core.Scene
    supersampling : int, 1..4 samples per pixel axis
    shadow_options : dict or None, parameters of the shadow techniques
    progress : callable(fraction, message) or None; may raise :class:`Cancelled`
    cache : :class:`SceneCache` or None (a new one): the geometry and its
        builds, shared with other renderers of the same meshes
    reflection_options : dict or None, ``cube_map_resolution`` (texels a face side, default 256) of the
        reflection cube maps (:mod:`core.reflections`)
    threads : None or 0 (all the cores this process may use), or the number of
        threads the passes spread their work over; 1 runs everything in the
        caller's thread.  The images are the same to the bit for any count.
    visibility : "auto" (default), "raster" or "embree": how the camera pass
        finds each sample's triangle, the rasterizer's z-buffer (the
        lecture's pipeline) or one Embree ray per sample
        (:func:`core.visibility.camera_pass`; the images differ only on
        edges and depth ties).  "auto" casts rays where the render builds
        the Embree scene anyway (its first render has ray-traced shadows)
        and embreex can hold the scene; cut-outs (alpha-tested materials)
        and the faces of reflection cube maps are always rasterized.

    The renderer keeps what it computed across renders and across
    :meth:`update`, which replaces parts of the scene and drops exactly
    what they invalidate (docs/architecture.md, "What a change rebuilds").

    Attributes
    ----------
    timings : :class:`core.timings.StageTimes`, seconds per stage of the
        passes run so far ("visibility", "shadows: <technique>" and the
        techniques' own stages, e.g. "shadow_map: render"); each update
        starts a new one, so a frame's Result carries that frame's stages
    builds : collections.Counter, how often each pass was built over the
        renderer's life: "geometry", "embree", "topology" (of its cache),
        "visibility" (the camera pass), "shadow rows" (S of one light by one
        technique), "material params"
    """

    def __init__(self, scene, supersampling=1, shadow_options=None, progress=None, cache=None,
                 reflection_options=None, threads=None, visibility="auto"):
        if not isinstance(scene, Scene):
            raise SceneError(f"render: expected a core.Scene, got {type(scene).__name__}")
        if isinstance(supersampling, bool) or supersampling not in (1, 2, 3, 4):
            raise SceneError(f"supersampling: must be 1, 2, 3 or 4 samples per axis; got {supersampling!r}")
        if cache is not None and not isinstance(cache, SceneCache):
            raise SceneError(f"Renderer.cache: expected a core.render.SceneCache or None, got {type(cache).__name__}")
        self.threads = check_threads(threads)
        _check_choice("visibility", visibility, VISIBILITY)
        self.visibility = visibility
        self._rays_wanted = False   # the render in progress traces shadow rays (visibility="auto")
        self.scene = scene
        self.s = int(supersampling)
        self.camera = scene.camera.with_resolution(scene.camera.width * self.s, scene.camera.height * self.s)
        self.shadow_options = dict(shadow_options or {})
        self.progress = _Progress(progress)
        self.timings = StageTimes()
        self.cache = SceneCache() if cache is None else cache
        self._view_builds = Counter()
        self._shadows = {}          # technique -> (lights, S (L, K)) of the current view
        self.reflection_options = reflections.read_options(reflection_options)
        self._cube_maps = {}        # (mesh, variant) -> core.reflections.CubeMap, made once per renderer
        self._cube_views = {}       # mesh -> its six face renderers (Renderer.view), shared by the variants
        self._cube_part = (0.0, 1.0)    # the part of the shading stage the cube map being made reports in
        self._hidden = ()           # meshes left out of the camera pass (a cube map's own object)
        self._parent = None         # the renderer a view was made from (view())
        self._without_hidden = None  # view(): (base geometry, that geometry less the hidden meshes)
        self._subset = None         # view(): the triangles its camera pass draws (a cube face's), or None
        self._drop_view()

    @property
    def builds(self):
        return self.cache.builds + self._view_builds

    def _drop_view(self):
        """Forget what depends on the camera pass (a new camera or new geometry)."""
        self._surface = None
        self._shadow_state = None
        self._view_meshes = tuple(self.scene.meshes)
        self._shadows = {}
        self._bary = {}
        self._normals = {}
        self._params = None

    def update(self, progress=_KEEP, **changes):
        """Replace parts of the scene; what they invalidate is dropped, the rest kept.

        Parameters
        ----------
        meshes, materials, lights : list, or dict {index: item} replacing some entries
        camera : core.Camera
        ambient, depth_cue, environment, ambient_source : as :class:`core.Scene`
        progress : callable(fraction, message) or None: the callback of the
            renders from now on (not given: the current one)

        What is kept (every image equals a fresh renderer's on the new scene, bit for bit):

        - a new camera: the geometry, the Embree scene and the topology;
          the camera pass and everything per sample is redone;
        - new lights: everything but the shadows of lights that changed (a
          light equal to one before, in any place of the list, keeps its
          S; only its name may differ) and the reach test;
        - new materials: everything but the material parameters per sample
          (textures keep their pyramids: they live on the Texture objects);
          where an alpha test changed (:func:`core.alpha.alpha_tests`), as
          for a new camera: the camera pass and the shadows see through it;
        - new meshes: a mesh that is the same object keeps its part of the
          geometry; the geometry is assembled again, the Embree scene and
          the topology rebuilt, and the camera pass redone;
        - ambient, depth cueing, the environment: only shading reads them.

        Returns the renderer.  Raises SceneError for an unknown field or an invalid scene.
        """
        unknown = sorted(set(changes) - set(SCENE_FIELDS))
        if unknown:
            raise SceneError(f"Renderer.update: unknown field {unknown[0]!r}; give some of {', '.join(SCENE_FIELDS)}")
        old = self.scene
        fields = {f: getattr(old, f) for f in SCENE_FIELDS}
        for f in ("meshes", "materials", "lights"):
            if f in changes:
                changes[f] = _replaced(f, fields[f], changes[f])
        fields.update(changes)
        scene = Scene(**fields)        # validates the whole (ids of materials, textures need UVs, ...)
        self.scene = scene
        if progress is not _KEEP:
            self.progress = _Progress(progress)
        self.timings = StageTimes()
        if set(changes) - {"camera"}:
            self._cube_maps, self._cube_views = {}, {}     # they see everything but the camera
        camera = scene.camera.with_resolution(scene.camera.width * self.s, scene.camera.height * self.s)
        meshes_changed = not (len(scene.meshes) == len(self._view_meshes)
                              and all(a is b for a, b in zip(scene.meshes, self._view_meshes)))
        # An alpha test changed (core.alpha): the camera pass and every shadow see through cut-outs.
        alpha_changed = not same_tests(alpha_tests(scene.materials), alpha_tests(old.materials))
        if meshes_changed or alpha_changed or not same_value(camera, self.camera):
            self.camera = camera
            self._drop_view()
            return self
        self.camera = camera
        if not same_value(scene.lights, old.lights):
            self._shadow_state = None             # its reach test is of the old lights
        elif self._shadow_state is not None:
            self._shadow_state.scene, self._shadow_state.timings = scene, self.timings
        if not same_value(scene.materials, old.materials):
            self._params = None
        return self

    def geometry(self, weighting):
        _check_choice("normal_weighting", weighting, WEIGHTINGS)
        return self.cache.geometry(self.scene, weighting, progress=self.progress.sub(*_GEOMETRY))

    @property
    def base_geometry(self):
        """Geometry for passes that need no shading normals (any weighting will do)."""
        return self.cache.base_geometry(self.scene, progress=self.progress.sub(*_GEOMETRY))

    def surface(self):
        if self._surface is None:
            geometry, subset = self.base_geometry, None
            if self._hidden:
                shared = self._without_hidden             # a cube map's six faces share one
                if shared is not None and shared[0] is geometry:
                    geometry, subset = shared[1], self._subset    # (and its triangles)
                else:
                    geometry = reflections.without_hidden(geometry, self._hidden)
            cutout = Cutout.of(self.scene, geometry)
            a, b = _VISIBILITY
            rays, built = self._camera_rays(cutout, self.progress.sub(a, (a + b) / 2))
            with self.timings.stage("visibility"):     # (after an Embree build, in the second half of the part)
                self._surface = camera_pass(geometry, self.camera, progress=self.progress.sub((a + b) / 2 if built
                                                                                              else a, b),
                                            n_threads=self.threads, cutout=cutout, rays=rays, subset=subset)
            self._view_builds["visibility"] += 1
        return self._surface

    def _camera_rays(self, cutout, progress):
        """(the Embree scene the camera pass casts its rays into, or None to rasterize; whether it was
        built now, reporting to ``progress``), by ``visibility``.

        "auto" casts rays when this render traces shadow rays with Embree
        anyway (so the scene is built once for both) and embreex holds the
        scene's coordinates; "embree" always (a SceneError without embreex or
        for coordinates beyond float32's reach).  Never for cut-outs or a
        cube map's face (a geometry without its hidden meshes), which the
        rasterizer draws.
        """
        if self.visibility == "raster" or cutout is not None or self._hidden:
            return None, False
        geometry = self.base_geometry
        if self.visibility == "auto":
            if (not self._rays_wanted or not raytrace.has_embree()
                    or self.shadow_options.get("raytrace_backend", "auto") == "numpy"
                    or raytrace.float32_range_problem(geometry) is not None):
                return None, False
        else:
            if not raytrace.has_embree():
                raise SceneError(f"visibility='embree': {raytrace.embree_unavailable_reason()}; install embreex "
                                 "(pip install embreex) or use visibility='raster'")
            problem = raytrace.float32_range_problem(geometry)
            if problem is not None:
                raise SceneError(f"visibility='embree': {problem.split('; ')[0]}; use visibility='raster'")
        if not geometry.valid.any():
            return None, False
        builds = self.cache.shadow_builds(geometry)
        if builds.embree is not None:
            return builds.embree, False
        with self.timings.stage("raytraced: Embree scene"):
            scene = raytrace.EmbreeScene(geometry, progress)
        builds.embree = scene                # assigned once complete (a cancel leaves it unset)
        builds.counts["embree"] += 1
        return scene, True

    def shadow_state(self):
        """The :class:`core.shadows.ShadowState` every shadow pass of this renderer shares."""
        if self._shadow_state is None:
            geometry = self.base_geometry
            self._shadow_state = shadow_techniques.ShadowState(self.scene, geometry, self.surface(), self.timings,
                                                               builds=self.cache.shadow_builds(geometry),
                                                               threads=self.threads)
        return self._shadow_state

    def shadow(self, technique, progress=None):
        """S(p, l) (L, K) float32 of one shadow technique, computed once per renderer and light.

        After :meth:`update` with new lights, the rows of lights equal to
        earlier ones are kept and only the others computed (each light's S
        depends on that light alone: :func:`core.shadows.compute` is one
        loop over lights).
        """
        _check_choice("shadows", technique, shadow_techniques.TECHNIQUES)
        lights = list(self.scene.lights)
        have = self._shadows.get(technique)
        if have is not None and have[0] == lights:        # the same objects (== on lights is identity)
            return have[1]
        old_lights, old = have if have is not None else ([], None)
        rows, todo, used = [None] * len(lights), [], set()
        for i, light in enumerate(lights):
            j = next((j for j, o in enumerate(old_lights)
                      if j not in used and same_value(light, o, ignore=("name",))), None)
            if j is None:
                todo.append(i)
            else:
                used.add(j)
                rows[i] = j
        state = self.shadow_state()
        k = self.surface().count
        with self.timings.stage(f"shadows: {technique}"):
            if len(todo) == len(lights):
                out = shadow_techniques.compute(technique, self.scene, self.base_geometry, self.surface(),
                                                self.shadow_options, progress=progress, state=state)
            else:
                out = np.empty((len(lights), k), dtype=np.float32)
                for i, j in enumerate(rows):
                    if j is not None:
                        out[i] = old[j]
                if todo:
                    # The lights to compute, as a scene of their own over the same builds.
                    sub = Scene(**{f: getattr(self.scene, f) for f in SCENE_FIELDS if f != "lights"},
                                lights=[lights[i] for i in todo])
                    sub_state = shadow_techniques.ShadowState(sub, state.geometry, state.surface, self.timings,
                                                              builds=state.builds, threads=state.threads)
                    out[todo] = shadow_techniques.compute(technique, sub, self.base_geometry, self.surface(),
                                                          self.shadow_options, progress=progress, state=sub_state)
        if technique != "none":
            self._view_builds["shadow rows"] += len(todo)
        self._shadows[technique] = (lights, out)
        return out

    def barycentrics(self, interpolation):
        """(3, K) barycentric rows of the covered samples (slide 54's two kinds)."""
        _check_choice("interpolation", interpolation, INTERPOLATIONS)
        if interpolation not in self._bary:
            surf = self.surface()
            self._bary[interpolation] = (surf.bary if interpolation == "perspective"
                                         else screen_barycentrics(surf, self.base_geometry))
        return self._bary[interpolation]

    def render(self, lighting="phong", shading="phong", shadows="none", interpolation="perspective",
               normal_weighting="area", distribution="beckmann"):
        _check_choice("lighting", lighting, lighting_models.MODELS)
        _check_choice("shading", shading, shading_modes.MODES)
        _check_choice("shadows", shadows, shadow_techniques.TECHNIQUES)
        _check_choice("interpolation", interpolation, INTERPOLATIONS)
        _check_choice("normal_weighting", normal_weighting, WEIGHTINGS)
        _check_choice("distribution", distribution, lighting_models.DISTRIBUTIONS)
        prog = self.progress
        geometry = self.geometry(normal_weighting)
        self._rays_wanted = shadows == "raytraced"
        surf = self.surface()
        prog(_SHADOWS[0], "shadows")
        early = self._shading_inputs(geometry, shading, normal_weighting, interpolation)
        try:
            shadow = self.shadow(shadows, progress=prog.sub(*_SHADOWS))
        except BaseException:
            if early is not None:
                early.exception()            # waits for the worker (what it raised yields to this)
            raise
        made = None if early is None else early.result()           # (raises what the worker raised)
        if made is not None:
            key, normals, params = made
            self._normals[key] = normals
            if params is not None:
                self._params = params
                self._view_builds["material params"] += 1
        prog(_SHADING[0], "shading")
        with self.timings.stage("shading"):
            bary = self.barycentrics(interpolation)
            normals = self.normals(shading, normal_weighting, interpolation)
            color = shading_modes.shade(shading, lighting, self.scene, geometry, surf, bary, shadow,
                                        distribution=distribution, normals=normals, params=self.material_params(),
                                        progress=prog.sub(*_SHADING),
                                        reflection_sources=(None if self._parent is not None else
                                                            reflections.reflection_sources(self.scene)),
                                        n_threads=self.threads)
            if self._parent is None:        # cube maps and mirrors (a view reflects the environment: one bounce)
                color = reflections.add_reflections(self, color, normals, lighting, shading, shadows, interpolation,
                                                    normal_weighting, distribution, progress=prog.sub(*_SHADING))
            if self.scene.depth_cue is not None:
                color = lighting_models.apply_depth_cue(color, self.scene.depth_cue,
                                                        surf.distance).astype(np.float32)
        prog(_RESOLVE, "resolve")
        with self.timings.stage("resolve"):
            result = self._resolve(color, shadow, normals, surf,
                                   dict(lighting=lighting, shading=shading, shadows=shadows,
                                        interpolation=interpolation, normal_weighting=normal_weighting,
                                        supersampling=self.s), prog.sub(_RESOLVE, 1.0))
        # Seconds per stage so far (a grid's shared passes count once, in its first cell).
        result.timings = dict(self.timings.seconds)
        prog(1.0, "done")
        return mirror_result(result) if self.scene.camera.mirrored else result

    def view(self, camera, hidden=(), progress=None, without_hidden=None, subset=None):
        """A renderer of this scene seen by ``camera`` (a reflection cube map's face).

        It shares this renderer's :class:`SceneCache` (the geometry, the
        Embree scene, the topology); its camera pass leaves out the meshes
        ``hidden`` (indices), which still cast shadows; reflective materials
        there reflect the environment (one bounce, :mod:`core.reflections`).
        ``progress`` as for the constructor (may raise :class:`Cancelled`).
        ``without_hidden``: (the base geometry, it less the hidden meshes),
        one copy shared by several views (used while the base geometry is
        that one); ``subset``: the triangles the camera pass draws, as
        :func:`core.visibility.camera_pass` takes them (a cube face's,
        :func:`core.reflections.face_triangles`), read with ``without_hidden``.
        """
        scene = copy.copy(self.scene)
        scene.camera = camera
        r = Renderer(scene, 1, self.shadow_options, progress, cache=self.cache, threads=self.threads,
                     visibility=self.visibility)
        r._hidden, r._parent = tuple(int(i) for i in hidden), self
        r._without_hidden, r._subset = without_hidden, subset
        return r

    def cube_map(self, mesh, lighting="phong", shading="phong", shadows="none", interpolation="perspective",
                 normal_weighting="area", distribution="beckmann", part=(0.0, 1.0)):
        """The reflection :class:`core.reflections.CubeMap` of mesh ``mesh`` (its index) for one variant,
        rendered once per renderer until an update changes more than the camera
        (:func:`core.reflections.render_cube_map`).  ``part`` (a, b): the part of the
        shading stage's progress its faces report in."""
        key = (mesh, lighting, shading, shadows, interpolation, normal_weighting, distribution)
        if key not in self._cube_maps:
            resolution = self.reflection_options["cube_map_resolution"]
            self._cube_part = part
            with self.timings.stage("reflections: cube map"):
                if mesh not in self._cube_views:       # the faces' passes, shared by every variant
                    self._cube_views[mesh] = reflections.cube_views(self, [mesh], resolution,
                                                                    progress=self._cube_progress)
                self._cube_maps[key] = reflections.render_cube_map(
                    self, [mesh], resolution, lighting, shading, shadows, interpolation, normal_weighting,
                    distribution, views=self._cube_views[mesh])
        return self._cube_maps[key]

    def _cube_progress(self, fraction, message):
        """A cube-map face's progress, in the part of the shading stage its cube map reports in."""
        a, b = self._cube_part
        self.progress.sub(*_SHADING)(a + (b - a) * fraction, message)

    def triangle_magnitude(self):
        """V (F,) float64 per triangle, the largest |coordinate| of its corners (the ray offsets' scale,
        :func:`core.shadows.raytrace.triangle_magnitude`), computed once per geometry and kept
        in its shadow builds across renderers and cameras."""
        return self.cache.shadow_builds(self.base_geometry).triangle_magnitude()

    def material_params(self):
        """Material parameters of every covered sample, float32 :class:`core.lighting.SurfaceParams`
        (one gather per render, shared by every cell of a comparison grid)."""
        if self._params is None:
            self._params = shading_modes.sample_params(self.scene, self.base_geometry, self.surface())
            self._view_builds["material params"] += 1
        return self._params

    def _shading_inputs(self, geometry, shading, weighting, interpolation):
        """The shading's normals and material parameters, started on a pool thread while the
        shadows are traced (:func:`core.threads.started`; neither pass reads the other's), or
        None (one thread, flat shading, both made already, or more than
        :data:`EARLY_SHADING_MAX_SAMPLES` samples).  The future's result is
        (normals key, normals, params or None), for the caller's thread to keep: the very
        arrays :meth:`normals` and :meth:`material_params` would make."""
        key = ("smooth", weighting, interpolation)
        if shading == "flat" or key in self._normals:      # (flat: the normals the shadows' reach makes)
            return None
        surf = self.surface()
        if surf.count > EARLY_SHADING_MAX_SAMPLES:        # large: not alive through the shadows' peak
            return None
        bary = self.barycentrics(interpolation)
        base = self.base_geometry if self._params is None else None

        def make():
            normals = shading_modes.sample_normals(shading, geometry, surf, bary, 1)
            params = None if base is None else shading_modes.sample_params(self.scene, base, surf)
            return key, normals, params

        return thread_pool.started(make, self.threads)

    def normals(self, shading, weighting, interpolation):
        """Per-sample shading normals (3, K) float32, shared by shading and the Normal AOV."""
        key = ("flat",) if shading == "flat" else ("smooth", weighting, interpolation)
        if key not in self._normals:
            self._normals[key] = shading_modes.sample_normals(
                shading, self.geometry(weighting), self.surface(), self.barycentrics(interpolation), self.threads)
        return self._normals[key]

    def _resolve(self, color, shadow, normals, surf, settings, progress):
        """Samples to pixels: box filter for colour and alpha, one sample per pixel for AOVs.

        ``progress(fraction, message)`` is called between its steps (each one
        pass over the samples).

        ``color`` and ``normals`` arrive in the passes' layout, (3, K) coordinate rows
        (:data:`core.lighting.CoordinateRows`); here, and only here, they become the
        (H, W, 3) images of :class:`Result`.
        """
        color, normals = color.T, normals.T                 # (K, 3) views; scatter_rows copies them once
        s = self.s
        cam = self.scene.camera
        W, H = cam.width, cam.height
        n = surf.width * surf.height
        # surf.index is sorted and distinct (np.nonzero): covering every sample, it is arange(n),
        # and each scatter by it a plain copy.
        every = slice(None) if surf.count == n else surf.index
        if s == 1:
            pix, kk = every, None               # every sample is a pixel
        else:
            # AOVs from the sample at sub-position (s // 2, s // 2) of each pixel:
            # the pixel centre for odd s; a filtered depth or triangle id would be meaningless.
            ys = np.arange(H) * s + s // 2
            xs = np.arange(W) * s + s // 2
            pick = (ys[:, None] * surf.width + xs[None, :]).reshape(-1)
            slot = np.full(n, -1, dtype=np.int64)
            slot[surf.index] = np.arange(len(surf.index))
            k = slot[pick]
            pix = np.nonzero(k >= 0)[0]
            kk = k[pix]

        def picked(a, axis=0):
            return a if kk is None else np.take(a, kk, axis=axis)

        # The images are independent copies: made side by side on the threads, each allocated in its own.
        def colors():
            full = np.zeros((n, 3), dtype=np.float32)
            scatter_rows(full, every, color)
            return full

        def depths():
            depth = np.full(W * H, np.inf, dtype=np.float32)
            depth[pix] = picked(surf.distance)
            return depth

        def triangles():
            tri = np.full(W * H, -1, dtype=np.int32)
            tri[pix] = picked(surf.tri)
            return tri

        def normal_image():
            normal = np.zeros((W * H, 3), dtype=np.float32)
            scatter_rows(normal, pix, picked(normals))
            return normal

        def shadow_images():
            sh = np.ones((len(self.scene.lights), W * H), dtype=np.float32)
            for i in range(len(self.scene.lights)):
                sh[i][pix] = picked(shadow[i])
            return sh

        full, depth, tri, normal, sh = thread_pool.parallel_map(
            lambda make: make(), [colors, depths, triangles, normal_image, shadow_images], self.threads)
        cover = np.zeros(n, dtype=np.float32)
        cover[every] = 1.0
        progress(0.3, "resolve")
        if self.scene.environment is not None and self.scene.environment.visible_to_camera:
            self._background(full, cover, surf)
        if s == 1:
            img, alpha = full.reshape(H, W, 3), cover.reshape(H, W)
        else:
            img = full.reshape(H, s, W, s, 3).mean(axis=(1, 3))
            alpha = cover.reshape(H, s, W, s).mean(axis=(1, 3))
        progress(0.6, "resolve: AOVs")
        return Result(img.astype(np.float32, copy=False), alpha.astype(np.float32, copy=False),
                      depth.reshape(H, W), tri.reshape(H, W), normal.reshape(H, W, 3), sh.reshape(-1, H, W),
                      [light.name for light in self.scene.lights], settings)


    def _background(self, full, cover, surf):
        """Samples no surface covers show the environment: ``full`` rows get its radiance along their
        camera rays, and ``cover`` 1 (the environment is opaque), before the box filter."""
        empty = np.flatnonzero(cover == 0.0)

        def block(a):                      # bounded blocks of rays, each writing its own rows, on the threads
            rows = empty[a:a + shading_modes.SAMPLES_PER_CHUNK]
            rays = camera_ray_directions(surf.camera, rows)
            scatter_rows(full, rows, envmap.background(self.scene.environment, rays).T)

        thread_pool.parallel_map(block, range(0, len(empty), shading_modes.SAMPLES_PER_CHUNK), self.threads)
        cover[empty] = 1.0


def mirror_result(result):
    """The Result of a mirrored camera: every image flipped left-right.

    A mirrored camera (``Camera.mirrored``: determinant -1, in Blender a
    camera scaled (-1, 1, 1)) is rendered through its unmirrored frame (x
    axis negated); pixel column x of that frame sees what column W-1-x of the
    mirrored camera sees, so the flip at the end is the whole difference, as
    in Blender.  Only whole columns move: every value is bit-identical.
    """
    def flip(a, axis=1):               # axis: the W axis of (H, W), (H, W, 3) and (L, H, W)
        return np.ascontiguousarray(np.flip(a, axis))

    return Result(flip(result.color), flip(result.alpha), flip(result.depth), flip(result.triangle),
                  flip(result.normal), flip(result.shadow, 2), result.light_names, result.settings,
                  result.timings)


def scatter_rows(out, index, rows):
    """out[index] = rows for (N, C) ``out`` and (K, C) ``rows`` of the same dtype.

    ``index``: (K,) int64 rows of ``out``, or ``slice(None)`` for all of them
    in order.  Each contiguous row is moved as one opaque element (a void
    view): 2 to 3 times faster than NumPy's row-wise fancy assignment for the
    (K, 3) float32 images here; rows that are a transposed (C, K) array's
    (the passes' coordinate rows) are scattered column by column instead.
    """
    if isinstance(index, slice):            # every row (a full image): plain copies
        out[index] = rows
        return
    if (out.flags.c_contiguous and out.ndim == 2 and np.ndim(rows) == 2 and rows.shape[1:] == out.shape[1:]
            and not rows.flags.c_contiguous):
        # Coordinate rows seen as (K, C) (a transposed (C, K) array): one strided scatter per
        # column, twice as fast as copying them to (K, C) first and moving whole rows.
        for c in range(out.shape[1]):
            out[:, c][index] = rows[:, c]
        return
    rows = np.ascontiguousarray(rows, dtype=out.dtype)
    if not (out.flags.c_contiguous and out.ndim == 2 and rows.shape[1:] == out.shape[1:]):
        out[index] = rows
        return
    v = np.dtype((np.void, out.dtype.itemsize * out.shape[1]))
    out.view(v).reshape(-1)[index] = rows.view(v).reshape(-1)


def render(scene, lighting="phong", shading="phong", shadows="none", interpolation="perspective",
           normal_weighting="area", supersampling=1, distribution="beckmann", shadow_options=None,
           progress=None, memory_limit=None, reflection_options=None, threads=None, visibility="auto"):
    """Render ``scene`` with one lighting model, shading mode and shadow technique.

    Parameters
    ----------
    scene : core.Scene
    lighting : "phong", "blinn_phong" or "cook_torrance" (slides 35 to 39)
    shading : "flat", "gouraud" or "phong" (slides 52 to 55)
    shadows : "none", "raytraced", "shadow_map", "psm" or "shadow_volume"
    interpolation : "perspective" (object space, default) or "screen" (slide 54)
    normal_weighting : "uniform", "area", "inverse_area" or "angle" (slide 50),
        used for meshes without their own normals
    supersampling : 1..4 samples per pixel axis, box-filtered
    distribution : "beckmann" or "gaussian", Cook-Torrance's D
    shadow_options : dict of shadow technique parameters
    progress : callable(fraction, message), may raise :class:`Cancelled`
    memory_limit : bytes or a size text ("2G"), optional; default: the
        CHIARO_MEMORY_LIMIT environment variable, else the available memory.
        A render whose estimated peak (:mod:`core.budget`) exceeds it is
        refused before any work, with :class:`core.budget.MemoryBudgetError`.
    reflection_options : dict or None, as for :class:`Renderer` (the cube maps' resolution)
    threads : None or 0 (all cores), or the number of threads (1: the
        caller's thread only); the same image for any count
    visibility : "auto", "raster" or "embree", the camera pass (as for :class:`Renderer`)

    Returns
    -------
    Result
    """
    renderer = Renderer(scene, supersampling, shadow_options, progress,    # validates; allocates nothing
                        reflection_options=reflection_options, threads=threads, visibility=visibility)
    _check_choice("shadows", shadows, shadow_techniques.TECHNIQUES)
    budget.check_render(scene, shadows, supersampling, shadow_options, limit=memory_limit)
    return renderer.render(lighting, shading, shadows, interpolation, normal_weighting, distribution)
