"""Memory budgets: the peak memory of a render, a comparison grid or a shadow
sheet, estimated from the inputs before any work, and a one-line refusal
when it exceeds the memory available (or a cap the user set).

The model
---------
Sizes, from the inputs alone:

- N = W s x H s samples (the camera's resolution times the supersampling s
  per axis), P = W x H pixels, L lights, F triangles, V vertices;
- K covered samples = c N, with the coverage c measured on a grid of at
  most :data:`COVERAGE_SAMPLES` cells (:func:`coverage`: dense meshes mark
  the cells of their projected vertices, coarse ones are rasterized; 0.1 s
  for 1M triangles, no per-sample memory), or given by the caller (c = 1
  is the worst case);
- the shadow-map resolution R (``shadow_map_resolution``,
  ``shadow_cube_resolution``, ``psm_resolution``) and the PCF size.

What is alive at once, in bytes, from the arrays each pass allocates:

- geometry (:class:`core.geometry.SceneGeometry`): 101 F + 24 V (triangles,
  face and corner normals, material and mesh ids, validity; positions);
- camera pass (:class:`core.visibility.Surface`): 16 N (z-buffer and
  triangle buffer, float64 and int64) + 121 K (index, triangle, barycentrics,
  position, view direction, geometric normal (3, K) float64, distance, back);
  while it runs, also 57 V (clip coordinates, snapped corners) + 9 F and
  97 bytes per visible triangle (planes), and the rasterizer's chunks
  (:data:`RASTER_CHUNK_BYTES`, bounded by ``core.raster``'s chunk sizes);
- the shadow term S: 4 L K (float32), and the reach mask L K (bool) for
  every technique but "none"; ray tracing adds Embree's BVH
  (:data:`EMBREE_BYTES_PER_TRIANGLE`, not seen by NumPy), shadow volumes
  the edge topology (:data:`TOPOLOGY_BYTES_PER_TRIANGLE`), and with the
  terminator offset every technique its smooth surface (12 bytes a curved
  sample, 192 a visible curved triangle) and, while a light is processed,
  its moved samples (:data:`TERMINATOR_LIGHT` per reached sample);
- with threads, the camera pass's extra z-buffer parts
  (:func:`zbuffer_parts`), while the z-buffer is drawn;
- with "cube_map" reflections, the six face views the renderer keeps and
  one face's render (:func:`_reflections`);
- while the shadow pass runs, its own working set (:data:`SHADOW_PASS`):
  a constant, bytes per reached sample (the (k, 3) float64 copies of points
  and normals, ray or lookup terms of every sample) and per triangle (the
  casters in the light's space, silhouette edges and extruded quads for
  shadow volumes), plus for maps 2.5 R^2 (the read mask, its packed bits
  and prefix counts) and up to 8 R^2 (the texels read, sparse, or the
  whole float64 map when dense);
- shading: 12 K (normals) + 12 K (colour) + the material parameters that
  differ between materials (12 K per colour, 4 K per scalar);
- textures (:mod:`core.texture`, only where a material has one): each
  image's mip pyramid, packed float32 (4 C W H for level 0 alone, 16/3 C W
  H with all levels for trilinear filtering), kept once per image, while
  it is built 4 times that again (float64 levels and copies); per triangle the corner
  UVs (48 F) and, with a normal map, the tangent frames (96 F); per sample
  the cached UV derivatives (32 K) and, in flat and Gouraud shading, the
  second (specular) colour of the GL_MODULATE split (12 K), and the
  lookups' blocks (:data:`TEXTURE_CHUNK_BYTES`);
- resolve (:class:`core.Result`): 16 N (sample image and coverage) +
  (36 + 4 L) P (colour, alpha, depth, triangle, normal, shadow); with
  supersampling also the sample slots 8 N and 44 P of picks and filters.

The peak is geometry + camera pass + S + the largest of the stages that
follow one another (camera pass, shadow pass, shading and resolve).  A grid
adds the caches its cells share (flat and smooth normals, visible faces),
per cell the :class:`core.Result` it keeps, and the labelled image (12
bytes per pixel of the whole grid, :func:`grid_size`).  The shadow sheet
adds, per technique, its S, Result and mismatch picture, the explaining
pictures (the first light's maps rendered whole: 11 R^2 per map) and the
sheet image (:func:`sheet_size`).  Writing an image (:func:`write_bytes`)
happens after the work, with only the Results and the image alive, and
costs 148 bytes a pixel as PNG (float64 sRGB and row filters), 40 as EXR:
the shadow sheet's PNG is its peak (about 20 times one render's pixels).

The per-sample and per-triangle constants of the shadow passes were fitted
to the peak resident sets of renders at 1M triangles and 1920x1080 with
supersampling 1 and 2 (bench/bench_memory.py, docs/memory.md) and checked
on the traced peaks of small scenes (tests/test_budget.py): every estimate
is within 25% of the measured peak.
"""

from __future__ import annotations

import copy
import math
import os

import numpy as np

from . import raster, threads
from .reflections import read_options as read_reflection_options
from .scene import DirectionalLight, Scene, SceneError, SpotLight
from .shadows import TECHNIQUES, validated_options
from .shadows.light_samples import is_soft as has_size
from .shadows.pcss import is_soft
from .shadows.shadow_map import SPOT_CUBE_CUTOFF_DEG, read_options
from .text import scale_for, text_size
from .texture import SAMPLES_PER_CHUNK as TEXTURE_SAMPLES_PER_CHUNK
from .visibility import ZBUFFER_PARTS_BYTES

MIB = 1 << 20
GIB = 1 << 30

COVERAGE_SAMPLES = 1 << 14     # cells of the low-resolution coverage pass
SPLAT_DENSITY = 8              # vertices per cell above which a mesh's vertices stand for its triangles
# A batch of rows and fragments of core.raster (MAX_ROWS/FRAGMENTS_PER_CHUNK), measured: the camera
# pass of a quad filling 1920x1080 (every chunk full) peaks 7.5 MB above what it returns.
RASTER_CHUNK_BYTES = 8 * MIB
EMBREE_BYTES_PER_TRIANGLE = 80  # Embree's scene and BVH (float32 vertices, its own allocations)
# A block of texture lookups: about 30 float64 temporaries per sample of a block
# (core.texture.SAMPLES_PER_CHUNK samples), for the UVs, taps, weights and levels.
TEXTURE_CHUNK_BYTES = 30 * 8 * TEXTURE_SAMPLES_PER_CHUNK

# The working set of each shadow pass while it runs, beyond its output:
# (constant, bytes per reached sample, bytes per triangle).  Per sample: the
# (k, 3) float64 copies of points and normals (48), and the technique's
# per-sample terms (ray origins, directions and lengths; the seven lookup
# terms of every block; stencil counts and depth thresholds).  Per triangle:
# the casters in the maps' space (vertices (V, 4) twice, triangles), or the
# edges, silhouettes and extruded quads of the shadow volumes.
SHADOW_PASS = {
    "none": (0, 0, 0),
    "raytraced": (4 * MIB, 11, 30),
    "shadow_map": (16 * MIB, 70, 0),
    "psm": (0, 205, 0),          # its fit and casters live only while its light is looked up
    "shadow_volume": (0, 77, 0),
}

ENVIRONMENT = "CHIARO_MEMORY_LIMIT"

_UNITS = {"": 1, "k": 1 << 10, "m": 1 << 20, "g": 1 << 30, "t": 1 << 40}


class MemoryBudgetError(SceneError):
    """An operation would need more memory than is available or allowed; the
    message gives the estimate, the limit and what to lower."""


# --------------------------------------------------------------------------
# the memory there is
# --------------------------------------------------------------------------

def _meminfo(field):
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) * 1024          # kB
    except (OSError, ValueError, IndexError):
        pass
    return None


def _cgroup_room():
    """Bytes a cgroup v2 memory limit leaves to this process (None without one)."""
    try:
        with open("/sys/fs/cgroup/memory.max", encoding="ascii") as f:
            text = f.read().strip()
        if text == "max":
            return None
        with open("/sys/fs/cgroup/memory.current", encoding="ascii") as f:
            return max(int(text) - int(f.read().strip()), 0)
    except (OSError, ValueError):
        return None


def _sysconf(name):
    try:
        pages, size = os.sysconf(name), os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, OSError, ValueError):
        return None
    return pages * size if pages > 0 and size > 0 else None


def available_bytes():
    """Memory a new allocation can get without swapping, in bytes, or None if unknown.

    Linux: MemAvailable of /proc/meminfo (free memory plus what the page
    cache can give back), and no more than a cgroup's limit leaves; elsewhere
    the free physical pages (``os.sysconf``).
    """
    room = [b for b in (_meminfo("MemAvailable"), _cgroup_room()) if b is not None]
    if room:
        return min(room)
    return _sysconf("SC_AVPHYS_PAGES")


def total_bytes():
    """The machine's physical memory in bytes, or None if unknown."""
    return _meminfo("MemTotal") or _sysconf("SC_PHYS_PAGES")


def parse_size(text, field=ENVIRONMENT):
    """A size such as "2G", "512M", "1.5GiB" or "3000000000" in bytes (binary units)."""
    s = str(text).strip().lower().replace(" ", "")
    for suffix in ("ib", "b"):
        if s.endswith(suffix) and len(s) > len(suffix):
            s = s[:-len(suffix)]
            break
    unit = s[-1] if s and s[-1] in "kmgt" else ""
    number = s[:-1] if unit else s
    try:
        value = float(number)
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or value <= 0:
        raise MemoryBudgetError(f"{field}: expected a positive size such as 2G, 512M or 3000000000 bytes; "
                                f"got {text!r}")
    return int(value * _UNITS[unit])


def format_bytes(n):
    """Bytes as a short text: "7.9 GiB", "512 MiB"."""
    if n >= GIB:
        return f"{n / GIB:.1f} GiB"
    return f"{max(n / MIB, 0.1):.0f} MiB" if n >= 10 * MIB else f"{n / MIB:.1f} MiB"


def limit_bytes(limit=None):
    """(bytes, description) of the limit in force: ``limit`` (bytes or a size
    text) if given, else the environment's CHIARO_MEMORY_LIMIT, else the
    available memory; (None, None) when none is known."""
    if limit is not None:
        if isinstance(limit, str):
            b = parse_size(limit, "memory limit")
        elif isinstance(limit, bool) or not isinstance(limit, (int, float, np.integer, np.floating)) \
                or not math.isfinite(limit) or limit <= 0:
            raise MemoryBudgetError(f"memory limit: expected a positive number of bytes or a size such as "
                                    f"2G; got {limit!r}")
        else:
            b = int(limit)
        return b, f"the limit is {format_bytes(b)}"
    env = os.environ.get(ENVIRONMENT, "").strip()
    if env:
        b = parse_size(env)
        return b, f"the limit is {format_bytes(b)} ({ENVIRONMENT}={env})"
    b = available_bytes()
    if b is None:
        return None, None
    return b, f"{format_bytes(b)} {'is' if b < 2 * GIB else 'are'} available"


def check(estimate, what, limit=None, fix="lower the resolution or supersampling"):
    """Raise :class:`MemoryBudgetError` if ``estimate`` bytes exceed the limit.

    ``what`` names the operation and its size ("render at 7680x4320 with
    supersampling 2"); ``limit`` is a cap in bytes or a size text ("2G"),
    else CHIARO_MEMORY_LIMIT, else the available memory (no check when
    that is unknown).  The message is one line: the figure, the limit and
    ``fix``.  Returns the estimate when it fits.
    """
    cap, said = limit_bytes(limit)
    if cap is not None and estimate > cap:
        raise MemoryBudgetError(f"{what}: needs about {format_bytes(estimate)}; {said}; {fix}")
    return estimate


# --------------------------------------------------------------------------
# sizes of a scene
# --------------------------------------------------------------------------

def coverage(scene, samples=COVERAGE_SAMPLES):
    """The fraction of the image the scene's triangles cover, in [0, 1].

    Measured on a grid of at most ``samples`` cells with the camera's
    aspect, mesh by mesh.  A mesh with at least :data:`SPLAT_DENSITY`
    vertices per cell of its projected bounding box, all in front of the
    camera, marks the cells its vertices fall in (its triangles are far
    smaller than a cell, so they leave none of its cells empty; this costs
    one matrix product per vertex); any other mesh is rasterized (at most
    about SPLAT_DENSITY triangles per cell of the grid, so the pass stays
    cheap for any triangle count).
    """
    cam = scene.camera
    scale = min(1.0, math.sqrt(samples / (cam.width * cam.height)))
    w, h = max(int(round(cam.width * scale)), 1), max(int(round(cam.height * scale)), 1)
    clip_from_world = cam.clip_from_world
    covered = np.zeros(w * h, dtype=bool)
    for mesh in scene.meshes:
        if len(mesh.triangles) == 0:
            continue
        clip = raster.clip_coordinates(clip_from_world @ mesh.transform, mesh.vertices)
        cw = clip[:, 3]
        if np.all(cw > 0) and np.all(np.abs(clip[:, 2]) <= cw):
            x = np.floor((clip[:, 0] / cw + 1.0) * (0.5 * w))
            y = np.floor((1.0 - clip[:, 1] / cw) * (0.5 * h))
            inside = (x >= 0) & (x < w) & (y >= 0) & (y < h)
            x, y = x[inside].astype(np.int64), y[inside].astype(np.int64)
            cells = (x.max() - x.min() + 1) * (y.max() - y.min() + 1) if len(x) else 0
            if len(x) >= SPLAT_DENSITY * cells and np.all(inside):
                covered[y * w + x] = True
                continue
        tri, _ = raster.zbuffer(clip, w, h, triangles=mesh.triangles)
        covered |= tri >= 0
    return float(np.count_nonzero(covered)) / (w * h)


class Sizes:
    """The counts the model uses (see the module docstring); ``coverage`` None = measured."""

    def __init__(self, scene, supersampling=1, coverage_=None, threads_=None, shadow_options=None,
                 reflection_options=None):
        if not isinstance(scene, Scene):
            raise SceneError(f"memory estimate: expected a core.Scene, got {type(scene).__name__}")
        if isinstance(supersampling, bool) or supersampling not in (1, 2, 3, 4):
            raise ValueError(f"supersampling: must be 1, 2, 3 or 4 samples per axis; got {supersampling!r}")
        s = int(supersampling)
        cam = scene.camera
        self.s, self.width, self.height = s, cam.width, cam.height
        self.P = cam.width * cam.height
        self.N = self.P * s * s
        self.F = sum(len(m.triangles) for m in scene.meshes)
        self.V = sum(len(m.vertices) for m in scene.meshes)
        self.L = len(scene.lights)
        if coverage_ is None:
            c = coverage(scene)
        elif isinstance(coverage_, bool) or not isinstance(coverage_, (int, float, np.integer, np.floating)):
            c = math.nan
        else:
            c = float(coverage_)
        if not 0.0 <= c <= 1.0:
            raise ValueError(f"coverage: must be a fraction in [0, 1]; got {coverage_!r}")
        self.coverage = c
        self.K = int(math.ceil(c * self.N))
        self.visible = min(self.F // 2 + 1, self.K)          # triangles facing the camera, at most
        self.params = _param_bytes(scene.materials)
        self.textures = _texture_sizes(scene)
        self.threads = threads.resolve(threads_)
        # The terminator offset's smooth surface and per-light copies (core.shadows.terminator):
        # counted for every covered sample (which lie on curved triangles is known only after the
        # camera pass; the copies are of every sample a light reaches once any of them moves).
        self.terminator = validated_options(shadow_options)["terminator_offset"] > 0
        self.cube = _cube_resolution(scene, reflection_options)


def _param_bytes(materials):
    """Bytes per sample of the material parameters that differ between materials (float32)."""
    total = 0
    for name, width in (("ambient", 3), ("diffuse", 3), ("specular", 3), ("shininess", 1), ("roughness", 1),
                        ("f0", 3)):
        values = {tuple(np.atleast_1d(np.asarray(getattr(m, name), dtype=np.float32)).tolist()) for m in materials}
        total += 4 * width if len(values) > 1 else 0
    for name in ("specular_ct", "specular_grazing"):     # optional: gathered where some material sets one
        values = {None if getattr(m, name) is None else tuple(np.asarray(getattr(m, name), np.float32).tolist())
                  for m in materials}
        total += 12 if len(values) > 1 and values != {None} else 0
    return total


class _TextureSizes:
    """What the textures of a scene add (all 0 without any): ``kept`` bytes of
    the mip pyramids, ``building`` the largest pyramid's transient float64 levels,
    and bytes per triangle and per covered sample."""

    def __init__(self, kept=0, building=0, per_triangle=0, per_sample=0):
        self.kept, self.building = kept, building
        self.per_triangle, self.per_sample = per_triangle, per_sample

    @property
    def lookups(self):
        """The transient bytes of the lookups (a block) and of building a pyramid."""
        return (TEXTURE_CHUNK_BYTES + self.building) if self.per_sample else 0


def _texture_sizes(scene):
    """:class:`_TextureSizes` of ``scene``: every distinct image once."""
    images = {}
    normal_map = False
    for m in scene.materials:
        for slot in m.TEXTURE_SLOTS:
            tex = getattr(m, slot)
            if tex is None:
                continue
            normal_map |= slot == "normal_texture"
            level0 = 4 * tex.channels * tex.width * tex.height            # float32 texels
            pyramid = level0 * 4 // 3 if tex.filter == "trilinear" else level0
            images[id(tex.texels)] = max(images.get(id(tex.texels), 0), pyramid)
    has_uv = any(mesh.uv is not None for mesh in scene.meshes)
    if not images and not has_uv:
        return _TextureSizes()
    if not images:
        return _TextureSizes(per_triangle=48)                              # corner UVs alone
    # Building a pyramid holds its float64 levels, their float64 concatenation and two float32
    # copies (packed, then made contiguous): with the kept result, 5 x its bytes (measured).
    return _TextureSizes(kept=sum(images.values()), building=4 * max(images.values()),
                         per_triangle=48 + (96 if normal_map else 0), per_sample=32 + 12)


def _cube_resolution(scene, reflection_options):
    """The reflection cube maps' resolution R, or 0 when no material reflects a cube map."""
    if not any(getattr(m, "reflection", None) == "cube_map" for m in scene.materials):
        return 0
    return read_reflection_options(reflection_options)["cube_map_resolution"]


def _map_resolution(options, key):
    opts = read_options(options, key)
    return opts["resolution"], opts["cube_resolution"], opts["pcf"]


def _maps(light, resolution, cube_resolution):
    """(texels of the largest map, number of maps) of one light's standard shadow map."""
    if isinstance(light, DirectionalLight) or (isinstance(light, SpotLight)
                                               and light.cutoff_deg <= SPOT_CUBE_CUTOFF_DEG):
        return resolution ** 2, 1
    return cube_resolution ** 2, 6


# --------------------------------------------------------------------------
# the passes
# --------------------------------------------------------------------------

def _geometry(z):
    return (101 + z.textures.per_triangle) * z.F + 24 * z.V + z.textures.kept


def _surface(z):
    return 16 * z.N + 121 * z.K


def zbuffer_parts(z):
    """Bytes of the extra z-buffers of a threaded camera pass (core.visibility._zbuffer): up to
    ``threads`` parts drawn side by side, each with its own z-buffer and triangle buffer (16
    bytes a sample; the first is the Surface's, the extra ones within
    core.visibility.ZBUFFER_PARTS_BYTES), and the join's indices of the samples a later part
    wins (8 bytes a sample at most; the first part's buffers are updated in place)."""
    chunks = -(-z.F // raster.TRIANGLES_PER_CHUNK)
    parts = min(z.threads, chunks, 1 + ZBUFFER_PARTS_BYTES // max(16 * z.N, 1))
    return 0 if parts <= 1 else (parts - 1) * 16 * z.N + 8 * z.N


def _camera_pass(z):
    """The camera pass's transient arrays beyond the Surface it returns: the clip coordinates
    and snapped corners, and either the planes of the visible triangles while the samples are
    reconstructed (the Surface alive), or before that, while the z-buffer is drawn, the
    threads' extra parts (when only the Surface's z-buffer exists of it); the rasterizer's
    chunks in both."""
    drawing = zbuffer_parts(z) - 121 * z.K
    return 57 * z.V + 9 * z.F + max(97 * z.visible, drawing) + RASTER_CHUNK_BYTES


TOPOLOGY_BYTES_PER_TRIANGLE = 140   # core.shadows.volume.Topology: int64 edges, faces' edges and signs


def _topology(technique):
    """The meshes' edge topology, kept by the shadow volumes (the maps build one for their
    closed orientation before the lights' passes and let it go)."""
    return TOPOLOGY_BYTES_PER_TRIANGLE if technique == "shadow_volume" else 0


def _smooth(z, technique):
    """The terminator's smooth surface (core.shadows.terminator.SmoothSurface: 12 bytes a curved
    sample and 192 a visible curved triangle; every covered sample and visible triangle counted),
    kept through the shadow pass."""
    return 12 * z.K + 192 * z.visible if z.terminator and technique != "none" else 0


def _shadow_kept(z, technique):
    """S (and the reach mask, Embree's scene, the topology) kept after the shadow pass."""
    if technique == "none":
        return 4 * z.L * z.K
    kept = 5 * z.L * z.K + _topology(technique) * z.F + _smooth(z, technique)
    if technique == "raytraced":
        kept += EMBREE_BYTES_PER_TRIANGLE * z.F
    return kept


# A light's samples moved by the terminator offset (core.shadows.reach.reached_samples): their
# index, position, normal and distance (64 bytes a reached sample), alive while the light is
# processed.  The moved ones' places and offsets (32 bytes each) lie in the band where a facet
# turns less than twice the offset's cutoff towards the light, well under 1 byte a reached
# sample on the test scenes, and are not counted; the full (3, k) offset (Samples.offset) is
# made only when a technique reads it, and none does in a render.  (While the samples are made,
# the gathered rows of the curved samples take about 100 bytes more each, less than every
# technique's own per-sample working set after.)
TERMINATOR_LIGHT = 64


def _shadow_pass(z, technique, scene, options):
    """The working set of one technique's shadow pass while it runs."""
    if technique == "none" or z.L == 0 or z.K == 0:
        return 0
    constant, per_sample, per_triangle = SHADOW_PASS[technique]
    total = constant + per_sample * z.K + per_triangle * z.F
    if z.terminator:
        total += TERMINATOR_LIGHT * z.K
    if technique in ("shadow_map", "psm"):
        key = "psm_resolution" if technique == "psm" else "shadow_map_resolution"
        res, cube, pcf = _map_resolution(options, key)
        texels = max(_maps(light, res, cube)[0] for light in scene.lights)
        # The read mask and its packed bits and prefix counts (core.raster.Texels, 2.5 bytes a
        # texel); the texels read (sparse: depth, order and position, 40 bytes each) or the whole map.
        total += 5 * texels // 2 + min(40 * z.K * pcf * pcf, 8 * texels)
        if any(is_soft(light, read_options(options, key)["filter"]) for light in scene.lights):
            # Soft filters (core.shadows.pcss): the whole map, its float32 order depths and
            # pyramid, and the blocks' terms (measured: 5 bytes a texel and 24 a sample more).
            total += 5 * texels + 24 * z.K
            # A cube map's faces side by side, one per thread: a second face's map, depths and pyramid.
            cube_texels = max((t for t, maps in (_maps(light, res, cube) for light in scene.lights) if maps > 1),
                              default=0)
            total += 13 * cube_texels
    return total


def _shading(z):
    return (24 + z.params + z.textures.per_sample) * z.K + z.textures.lookups


def _resolve(z):
    if z.s == 1:
        return 16 * z.N + (36 + 4 * z.L) * z.P
    return 24 * z.N + (80 + 4 * z.L) * z.P


def _result(z):
    """The images of one kept :class:`core.Result`."""
    return (36 + 4 * z.L) * z.P


def _technique(technique):
    if technique not in TECHNIQUES:
        raise SceneError(f"shadows: must be one of {', '.join(TECHNIQUES)}; got {technique!r}")
    return technique


# --------------------------------------------------------------------------
# estimates
# --------------------------------------------------------------------------

def _reflections(z, scene, technique, options):
    """The reflection pass of "cube_map" materials (core.reflections), during shading (the
    main view's shading arrays alive): the cube map's six face views (R + 2)^2 samples each, all
    covered at worst, kept by the renderer for every variant (their surfaces, shadow terms,
    smooth surfaces and shading normals), one face's render while it runs, the faces (float32)
    and the lookups of every reflecting sample (normals, view directions, positions, the
    lobe's terms: about 200 bytes each, at most K)."""
    if not z.cube:
        return 0
    f = copy.copy(z)                       # one face: (R + 2)^2 samples, all covered
    f.width = f.height = z.cube + 2
    f.P = f.N = f.K = (z.cube + 2) ** 2
    f.visible = min(z.F // 2 + 1, f.K)
    view = _surface(f) + 5 * f.L * f.K + _smooth(f, technique) + (12 + z.params) * f.K
    one_face = max(_camera_pass(f), _shadow_pass(f, technique, scene, options), _shading(f) + _resolve(f))
    return _shading(z) + 6 * view + one_face + 6 * 12 * f.N + 200 * z.K


def render_parts(scene, shadows="none", supersampling=1, shadow_options=None, coverage=None, threads=None,
                 reflection_options=None):
    """The parts of :func:`render_bytes`: {"kept": {name: bytes}, "stages": {name: bytes},
    "sizes": :class:`Sizes`}.

    "kept" holds what stays alive from its pass to the end of the render
    (geometry, surface, the shadow term S and the reach mask, the topology,
    the terminator's smooth surface, Embree's scene),
    "stages" the working sets of the passes that follow one another (each
    alive beside the kept parts, not beside the others).  The estimate is
    the sum of the kept parts and the largest stage."""
    z = Sizes(scene, supersampling, coverage, threads, shadow_options, reflection_options)
    t = _technique(shadows)
    reach = 0 if t == "none" else z.L * z.K
    kept = {"geometry": _geometry(z), "surface": _surface(z), "shadow term": 4 * z.L * z.K + reach,
            "topology": _topology(t) * z.F, "smooth surface": _smooth(z, t),
            "embree": EMBREE_BYTES_PER_TRIANGLE * z.F if t == "raytraced" else 0}
    assert sum(kept.values()) == _shadow_kept(z, t) + kept["geometry"] + kept["surface"]
    stages = {"camera pass": _camera_pass(z), "shadow pass": _shadow_pass(z, t, scene, shadow_options),
              "shading and resolve": _shading(z) + _resolve(z),
              "reflections": _reflections(z, scene, t, shadow_options)}
    return {"kept": kept, "stages": stages, "sizes": z}


def render_bytes(scene, shadows="none", supersampling=1, shadow_options=None, output=None, coverage=None,
                 threads=None, reflection_options=None):
    """Estimated peak bytes of ``core.render(scene, shadows=..., supersampling=...)``,
    and with ``output`` (a path or ".png" / ".exr") of writing its colour and
    alpha (``python -m core render``).

    ``coverage``: the fraction of the image the scene covers (None: measured
    by :func:`coverage`; 1.0: the worst case).  ``threads``: as
    ``core.render``'s (None: every core), for the camera pass's parts.
    """
    parts = render_parts(scene, shadows, supersampling, shadow_options, coverage, threads, reflection_options)
    z = parts["sizes"]
    peak = sum(parts["kept"].values()) + max(parts["stages"].values())
    if output is not None:                 # render() has returned: its Result, and the encoding
        peak = max(peak, _result(z) + write_bytes(z.width, z.height, output, alpha=True))
    return int(peak)


# core.image.write_image of a float RGB image, without and with an alpha channel
WRITE_BYTES_PER_PIXEL = {".png": (148, 148), ".exr": (40, 68)}


def write_bytes(width, height, output=".png", alpha=False):
    """Peak bytes of ``core.image.write_image`` of a (height, width, 3) float
    image: PNG converts to float64 sRGB and filters rows (148 bytes a pixel),
    EXR copies to float32 (40; 68 with alpha).  ``output``: a path or an
    extension."""
    ext = os.path.splitext(str(output))[1].lower() or str(output).lower()
    if ext not in WRITE_BYTES_PER_PIXEL:
        raise ValueError(f"output: the format follows the extension, .png or .exr; got {output!r}")
    return WRITE_BYTES_PER_PIXEL[ext][bool(alpha)] * width * height


def grid_size(width, height, rows=3, columns=3, label_scale=None, pad=None):
    """(width, height) of a labelled grid of rows x columns cells of width x height
    (core.grid.compose_grid: pads, a title, column and row labels; the font
    scale and the pads chosen from the cells' width as compose_grid does)."""
    if label_scale is None:
        label_scale = scale_for(columns * width)
    if pad is None:
        pad = 4 * label_scale
    line = 8 * label_scale + 2                  # the font is 5 x 8 pixels per character
    label_w = 14 * 6 * label_scale              # the longest row label ("Cook-Torrance") and its gap
    gw = columns * width + (columns + 2) * pad + label_w
    gh = rows * height + (rows + 3) * pad + 2 * line
    return gw, gh


def grid_bytes(scene, shadows="none", supersampling=1, shadow_options=None, rows=3, columns=3, label_scale=None,
               output=None, coverage=None):
    """Estimated peak bytes of ``core.compare`` (``python -m core compare`` and
    ``demo``): ``rows`` lighting models x ``columns`` shading modes at the
    scene's resolution; with ``output`` (a path or ".png" / ".exr") also
    writing the grid image.

    The shared passes once; normals for flat and smooth shading, the visible
    faces and their per-face lighting; every cell's :class:`core.Result`;
    the labelled grid image.
    """
    z = Sizes(scene, supersampling, coverage)
    t = _technique(shadows)
    cells = rows * columns
    base = _geometry(z) + _surface(z) + _shadow_kept(z, t)
    shared = (12 * 2 + z.params + 8 + z.textures.per_sample) * z.K + 208 * z.visible   # normals, faces, terms
    gw, gh = grid_size(z.width, z.height, rows, columns, label_scale)
    kept = cells * _result(z)
    stages = (_camera_pass(z), _shadow_pass(z, t, scene, shadow_options),
              shared + kept + 12 * z.K + z.textures.lookups + _resolve(z),   # the last cell
              shared + kept + 12 * gw * gh)                        # the grid image
    peak = base + max(stages)
    if output is not None:                 # compare() has returned: its cells and image, and the encoding
        peak = max(peak, kept + 12 * gw * gh + write_bytes(gw, gh, output))
    return int(peak)


SHEET_TECHNIQUES = ("raytraced", "shadow_map", "psm", "shadow_volume")


def _depth_picture(res, faces, size):
    """(height, width) of core.shadows.pictures.depth_image: maps block-min reduced to
    about ``size`` texels a side, a cube's six faces 3 x 2, a colour bar and a label."""
    n = res // max(1, res // size)
    return (2 * n + 4 + 44, 3 * n + 8 + 78) if faces == 6 else (n + 44, n + 78)


def sheet_size(width, height, techniques=SHEET_TECHNIQUES, maps=(2048, 1), explain=True, pad=None):
    """(width, height) of the shadow sheet (core.explain.sheet.render_sheet):
    per technique a column with its render and its mismatch (when the
    ray-traced reference is one of them), and with ``explain`` the pictures
    that explain it (a map as a depth image, ``maps`` = (resolution, 1 or 6
    faces), and the screen pixels per texel for the two maps; the
    silhouettes, the stencil count and the volumes for shadow volumes; heat
    maps one colour bar wider and one label taller), each with a caption of
    about two lines; row labels left, a title and the column headers on
    top.  The font scale is :func:`core.text.scale_for` of the renders'
    total width, the pads 4 x that scale."""
    n = len(techniques)
    scale = scale_for(n * width)
    pad = 4 * scale if pad is None else pad
    line = 8 * scale + 2
    cube = maps[1] > 1
    size = max(96, width // 3 if cube else min(width, height))
    heat = (height + line + 4 * scale, width + 33 * scale)
    columns = []
    for t in techniques:
        cells = [(height, width)] * (2 if "raytraced" in techniques else 1)     # mismatches need the reference
        if explain:
            cells += {"shadow_map": [_depth_picture(maps[0], maps[1], size), heat],
                      "psm": [_depth_picture(maps[0], 1, size), heat],     # PSM: mostly one map
                      "shadow_volume": [(height, width), heat, (height, width)]}.get(t, [])
        columns.append(cells)
    n_rows = max(len(c) for c in columns)
    caption = 2 * line + pad // 2                   # most captions have two lines
    row_h = [max(c[i][0] for c in columns if len(c) > i) + caption for i in range(n_rows)]
    col_w = [max(max(w for _, w in c), 28 * 6 * scale) for c in columns]    # captions of about 28 characters
    label_w = text_size("Against ray traced", scale)[0]
    gw = label_w + sum(col_w) + (len(columns) + 2) * pad
    gh = sum(row_h) + (n_rows + 3) * pad + 2 * line
    return gw, gh


def soft_lights(scene):
    """The scene has a light with a size (the sheet scores soft shadows against a converged reference)."""
    return any(has_size(light) for light in scene.lights)


def sheet_bytes(scene, techniques=SHEET_TECHNIQUES, supersampling=1, shadow_options=None, explain=True,
                output=".png", coverage=None):
    """Estimated peak bytes of the shadow sheet (``python -m core shadows``:
    ``write_sheet``), one column per technique, written to ``output``.

    While the sheet is made: every technique's S and Result, the mismatch
    pictures, the explaining pictures (the first light's maps rendered
    whole, 8 bytes a texel plus the read masks, and the lookups of every
    sample), then the sheet image.  Then, with the renderer gone, the sheet
    image, the Results and the image's encoding (PNG: 148 bytes a pixel of
    the whole sheet, which is about 20 times the pixels of one render).
    """
    z = Sizes(scene, supersampling, coverage)
    techniques = [_technique(t) for t in techniques]
    n = len(techniques)
    # Every technique's S; the reach mask, the topology, the smooth surface and Embree's scene once.
    shared = max(_shadow_kept(z, t) - 4 * z.L * z.K - (EMBREE_BYTES_PER_TRIANGLE * z.F if t == "raytraced" else 0)
                 for t in techniques)
    embree = EMBREE_BYTES_PER_TRIANGLE * z.F if "raytraced" in techniques else 0
    base = _geometry(z) + _surface(z) + 4 * n * z.L * z.K + shared + embree
    if soft_lights(scene):
        # The converged ray-traced reference of the soft scores (core.explain.sheet): its S and
        # standard error (8 L K), and while it is traced the soft rays' blocks.
        base += 8 * z.L * z.K
    passes = max([_shadow_pass(z, t, scene, shadow_options) for t in techniques] + [_camera_pass(z)])
    results = n * _result(z)
    kept = results + n * 12 * z.P + (24 + z.params) * z.K          # Results, mismatch pictures, shading caches
    res, cube, _ = _map_resolution(shadow_options, "shadow_map_resolution")
    texels, count = _maps(scene.lights[0], res, cube) if z.L else (res * res, 1)
    # The first light's maps rendered whole and block-min reduced for the picture (float64
    # and its masks, 11 bytes a texel), and its lookups of every sample.
    explain_bytes = 11 * texels * count + 190 * z.K if explain and z.L else 0
    gw, gh = sheet_size(z.width, z.height, techniques, (math.isqrt(texels), count), explain)
    sheet = 12 * gw * gh
    during = base + kept + max(passes, explain_bytes, _shading(z) + _resolve(z), sheet)
    writing = results + sheet + (0 if output is None else write_bytes(gw, gh, output))
    return int(max(during, writing))


# --------------------------------------------------------------------------
# checks in one line (for render, compare, demo and the sheet)
# --------------------------------------------------------------------------

def _size_text(scene, supersampling):
    cam = scene.camera
    text = f"at {cam.width}x{cam.height}"
    return text + (f" with supersampling {supersampling}" if supersampling != 1 else "")


def _checked(estimate, what, limit, fix):
    """:func:`check` of ``estimate(coverage)``: first for the worst case (the
    whole image covered: arithmetic on the scene's sizes, free), and only
    when that does not fit, for the measured coverage (about 0.1 s per
    million triangles), so that a render that fits anyway pays nothing."""
    cap, _ = limit_bytes(limit)
    worst = estimate(1.0)
    if cap is None or worst <= cap:
        return worst
    return check(estimate(None), what, limit, fix)


def check_render(scene, shadows="none", supersampling=1, shadow_options=None, output=None, limit=None):
    """Refuse a render (and the writing of ``output``) that would not fit (see
    :func:`check`); returns the estimate."""
    fix = "lower the resolution or supersampling"
    if shadows in ("shadow_map", "psm"):
        fix += " or the shadow map resolution"
    return _checked(lambda c: render_bytes(scene, shadows, supersampling, shadow_options, output, coverage=c),
                    f"render {_size_text(scene, supersampling)}", limit, fix)


def check_grid(scene, shadows="none", supersampling=1, shadow_options=None, rows=3, columns=3, output=None,
               limit=None, label_scale=None):
    """Refuse a comparison grid (and the writing of ``output``) that would not fit; returns the estimate."""
    return _checked(lambda c: grid_bytes(scene, shadows, supersampling, shadow_options, rows, columns,
                                         label_scale=label_scale, output=output, coverage=c),
                    f"{rows}x{columns} grid of cells {_size_text(scene, supersampling)}", limit,
                    "lower the resolution or supersampling, or compare fewer variants")


def check_sheet(scene, techniques=SHEET_TECHNIQUES, supersampling=1, shadow_options=None, explain=True,
                output=".png", limit=None):
    """Refuse a shadow sheet (written to ``output``) that would not fit; returns the estimate."""
    return _checked(lambda c: sheet_bytes(scene, techniques, supersampling, shadow_options, explain, output,
                                          coverage=c),
                    f"shadow sheet of {len(techniques)} techniques {_size_text(scene, supersampling)}", limit,
                    "lower the resolution (--resolution), the shadow map resolution or the number of techniques")
