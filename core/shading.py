"""Shading modes (slides 51 to 55): where the lighting model is evaluated.

- flat: once per polygon, at its centroid with its normal; the colour is
  constant over the polygon (Mach bands, slide 53).  A polygon is a triangle
  (the lecture's meshes) or the triangles sharing a ``Mesh.polygons`` id (a
  Blender quad or n-gon); see :func:`flat_frames`.
- gouraud: at the three corners of each face with their vertex normals; the
  colours are interpolated over the face (small highlights are lost).
- phong: normals and positions are interpolated and the lighting model is
  evaluated per sample (per pixel lighting).

In all three the shadow term S(p, l) is taken per sample, as a fragment
shader reads a shadow map: the unshadowed contribution of each light is
interpolated (or held constant) and then multiplied by that light's S.

Textures are looked up per sample in every mode (:mod:`core.texturing`):
the diffuse texture modulates the primary colour as GL_MODULATE with a
separate specular colour did; a scene without textures never reaches them.

Every per-sample array here is in the internal layout of
:mod:`core.lighting` (:data:`~core.lighting.CoordinateRows`): vectors and
colours (3, K), scalars (K,), as :class:`core.visibility.Surface` holds
them.  The per-face inputs read from :class:`core.geometry.SceneGeometry`
((F, 3) rows) are converted once, where they are gathered.
"""

from __future__ import annotations

import numpy as np

from . import envmap, lighting, texturing, threads
from .normals import normalize, unit_columns

MODES = ("flat", "gouraud", "phong")

_DTYPE = np.float32   # lighting arithmetic; positions stay float64 until here


def sample_params(scene, geometry, surface):
    """Material parameters of every covered sample, float32 :class:`~core.lighting.SurfaceParams`.

    The renderer keeps the result for the whole render (every cell of a
    comparison grid shades the same samples).
    """
    # core.Scene has checked every material id.
    return lighting.SurfaceParams.from_materials(scene.materials, np.take(geometry.material_id, surface.tri), _DTYPE,
                                                 validate=False)


def _per_light(model, lights, points, normals, view_dirs, params, distribution):
    """Unshadowed contribution of each light, (L, 3, N) float32.

    points, normals, view_dirs : (3, N) float32; params : SurfaceParams of N points.
    """
    zero = np.zeros(3)
    out = np.empty((len(lights), 3, points.shape[1]), dtype=_DTYPE)
    for i, light in enumerate(lights):   # a loop over lights, each vectorized over points
        out[i] = lighting.c_orig(model, [light], zero, points, normals, view_dirs, params, None, distribution)
    return out


def environment_ambient(scene, normals):
    """C_A per point when ``scene.ambient_source`` is "environment": E(n) / pi, (3, N) float32.

    The hook where the ambient term's light is computed: the ambient term
    becomes alpha_a E(n) / pi (the diffuse reflection of the environment
    without occlusion), E the nine-coefficient irradiance of the unit
    normals (3, N) (:meth:`core.Environment.irradiance`).  A uniform
    environment of radiance L gives E / pi = L, the lecture's C_A = L.
    Returns None for the constant C_A (the lecture's term, computed as
    before inside :func:`core.lighting.c_orig`).
    """
    if scene.ambient_source != "environment":
        return None
    # float32 normals stay float32 (core.envmap.irradiance: the same nine-coefficient sum); E / pi in place
    e = envmap.irradiance(scene.environment, normals)
    if e.dtype == _DTYPE:
        e /= np.float32(np.pi)
        return e
    return (e / np.float32(np.pi)).astype(_DTYPE)


def reflecting_materials(scene, reflection_sources=None):
    """(M,) bool per material: does its specular term reflect its surroundings?  None for no material.

    A material reflects when ``Material.reflection`` is not "none" and it has
    something to reflect: the scene's environment, or (for "cube_map" and
    "mirror") a source in ``reflection_sources``.  None keeps every image of
    a scene without an environment (or without reflecting materials) what it
    was: shading then never reaches :func:`environment_light`.
    """
    sources = reflection_sources or {}
    mask = np.array([m.reflection != "none" and (scene.environment is not None or
                                                 (m.reflection in ("cube_map", "mirror") and i in sources))
                     for i, m in enumerate(scene.materials)], dtype=bool)
    return mask if mask.any() else None


def _ambient_off(params, off):
    """``params`` with alpha_a = 0 where ``off`` (K,) bool: those samples get the environment's diffuse
    light through :func:`environment_light` instead of the ambient term."""
    ambient = np.where(off[None, :], 0.0, np.broadcast_to(params.ambient, (3, len(off)))).astype(_DTYPE)
    return lighting.SurfaceParams(ambient, params.diffuse, params.specular, params.shininess, params.roughness,
                                  params.f0, count=params.count, **params.optional())


def _no_specular_light(model, material):
    """Whether the material's environment specular term is 0 for every point (its weight is 0 and no
    texture can change it): Cook-Torrance's alpha_sp (``specular_ct`` or ``specular``) 0; Phong's and
    Blinn-Phong's alpha_sp 0 without ``specular_grazing``, or F0 and ``specular_grazing`` both 0 with
    it (:func:`core.envmap.environment_specular`).  The light is finite (validated radiance, rendered
    or traced), so the term it leaves out is exactly 0."""
    if material.metallic_texture is not None or material.roughness_texture is not None:
        return False                  # a texture's metallic sets alpha_sp and F0 per point
    if model == "cook_torrance":
        weight = material.specular if material.specular_ct is None else material.specular_ct
        return not np.any(weight)
    if material.specular_grazing is None:
        return not np.any(material.specular)
    return not np.any(material.f0) and not np.any(material.specular_grazing)


def environment_light(model, scene, normals, view_dirs, params, material_ids, reflect, distribution="beckmann",
                      reflection_sources=None, points=None):
    """The surroundings' light in the model's two terms, (3, N) float32; 0 for non-reflecting materials.

    For the points of the materials ``reflect`` marks (:func:`reflecting_materials`):

        C_env = alpha_d E(n) / pi   [when Scene.ambient_source is "environment"]
              + alpha_sp A(n.v) P(r)   (:func:`core.envmap.environment_specular`)

    The environment is then a light like the lamps, reflected by both terms
    of the lighting model (the Lambert term integrated over the sphere is
    alpha_d E(n) / pi); the ambient term, the lecture's stand-in for light
    from everywhere, is left out for these points (:func:`shade` sets their
    alpha_a to 0), so nothing is counted twice.  With the lecture's constant
    C_A (``ambient_source="constant"``) the ambient term stays C_A alpha_a
    and the environment lights the specular term only.

    The specular term's source per material: ``reflection_sources[i]`` for a
    "cube_map" or "mirror" material i that has one (its contract is
    :func:`core.envmap.environment_specular`'s ``source``), the scene's
    environment otherwise.

    Parameters
    ----------
    normals, view_dirs : (3, N) float32, unit; params : SurfaceParams of N points
    material_ids : (N,) int; reflect : (M,) bool
    points : (3, N) float, optional, the positions (handed to sources that take them)
    """
    n = normals.shape[1]
    out = np.zeros((3, n), dtype=_DTYPE)
    on = reflect[material_ids]
    if not np.any(on):
        return out
    sources = reflection_sources or {}
    env = scene.environment
    groups = {}                       # id(source) -> (source, material indices)
    skipped = False
    for i in np.flatnonzero(reflect):
        mat = scene.materials[i]
        if _no_specular_light(model, mat):    # alpha_sp A P = 0 exactly: no lookup for its points
            skipped = True
            continue
        source = sources.get(int(i)) if mat.reflection in ("cube_map", "mirror") else None
        source = env if source is None else source
        groups.setdefault(id(source), (source, []))[1].append(int(i))
    for source, mats in groups.values():   # a loop over sources (the environment and a few objects)
        if getattr(source, "added_elsewhere", False):    # its light comes from another pass (core.reflections)
            continue
        if len(groups) == 1 and not skipped:
            member = on                   # every reflecting material takes its light from this source
        else:
            table = np.zeros(len(reflect), dtype=bool)
            table[mats] = True
            member = table[material_ids]
        whole = bool(member.all())
        idx = None if whole else np.flatnonzero(member)
        if idx is not None and len(idx) == 0:
            continue
        nn, vv, pts = (a if a is None or whole else np.take(a, idx, axis=1) for a in (normals, view_dirs, points))
        sub = params if whole else params.take(idx)
        spec = envmap.environment_specular(model, sub, nn, vv, source, distribution, pts)
        if whole and len(groups) == 1:
            out = spec                    # the one source's light on every point: 0 + spec is spec
        elif whole:
            out += spec
        else:
            out[:, idx] += spec
    if scene.ambient_source == "environment":
        whole = bool(on.all())
        idx = None if whole else np.flatnonzero(on)
        nn = normals if whole else np.take(normals, idx, axis=1)
        diffuse = params.diffuse if whole or params.diffuse.shape[1] == 1 else np.take(params.diffuse, idx, axis=1)
        e = envmap.irradiance(env, nn.astype(_DTYPE, copy=False))
        e /= np.float32(np.pi)
        e *= diffuse                      # in place: the same products as diffuse * (E / pi)
        if whole:
            out += e
        else:
            out[:, idx] += e
    return out


def interpolate(bary, corner_values, tri):
    """sum_i bary_i value_i over the corners of each sample's triangle, (3, K) float32.

    bary : (3, K) barycentric rows; corner_values : (F, 3 corners, 3); tri : (K,) int64.
    """
    b = bary.astype(_DTYPE)
    # A row gather (np.take is several times faster than fancy indexing), then
    # corner-major coordinate rows, which NumPy streams fast (converted and transposed in one copy).
    c = np.take(corner_values.reshape(-1, 9), tri, axis=0).T.astype(_DTYPE, order="C")
    out = c[0:3] * b[0]
    out += c[3:6] * b[1]
    out += c[6:9] * b[2]
    return out


def _view_dirs(camera, points):
    """Unit directions to the viewer, (3, N) float32, of (N, 3) ``points``.

    Normalized on rows with :func:`core.normals.normalize`, as for every
    release so far: its float64 rounding differs from a per-coordinate
    sum in the last bit, and the images stay bit-identical this way.
    """
    if camera.projection == "perspective":
        rows = normalize(camera.eye - points)
    else:
        rows = np.broadcast_to(-camera.forward, points.shape).astype(points.dtype)
    return np.ascontiguousarray(rows.T, dtype=_DTYPE)


def _internal(rows):
    """(n, 3) rows of the geometry as contiguous float32 (3, n), the internal layout."""
    return np.ascontiguousarray(rows.T, dtype=_DTYPE)


SAMPLES_PER_CHUNK = 1 << 15   # per-sample work in cache-sized blocks (~0.4 MB per (3, n) float32 array)


def _chunks(n):
    for a in range(0, n, SAMPLES_PER_CHUNK):
        yield slice(a, min(a + SAMPLES_PER_CHUNK, n))


def flat_frames(geometry, surface):
    """Where flat shading evaluates the lighting model: a point and a normal per visible polygon.

    A triangle is lit at its centroid with its geometric normal, turned
    towards the viewer (the side the camera pass saw), exactly as the
    lecture's per-triangle flat shading.  A polygon of several triangles
    (``Mesh.polygons``) is lit once, at its area-weighted centroid
    c = sum_t A_t c_t / sum_t A_t with the normal n = sum_t A_t n_t / |...|,
    over all its triangles t (areas A_t, centroids c_t, unit normals n_t),
    the hidden ones too: so it is one colour however much of it is seen and
    whether or not it is planar.  The area-weighted centroid (not the mean of
    the distinct vertices, Blender's ``MeshPolygon.center``) is the centroid
    of the surface that is shaded: it does not move when an edge carries
    more vertices (a cut, a bevel's n-gon), it is a triangle's centroid for
    a single triangle, and it needs only sums over triangles.  For a
    parallelogram, the default cube's faces, the two agree.  sum_t A_t n_t
    is the polygon's vector area, Newell's normal, for any triangulation.
    The normal is turned to the side of the polygon the eye is on, seen
    from the centroid (for a planar polygon, the side the camera pass saw
    of each of its triangles).

    Returns
    -------
    faces : (U,) int64
        A visible triangle of each polygon (its material is the polygon's).
    unit : (K,) int64
        The polygon (index into ``faces``) of each covered sample.
    points, normals : (U, 3) float64
        The lighting point and the unit normal (towards the viewer) of each polygon.

    Per-polygon sums run over the triangles of the visible polygons only
    (bounded by the triangle count); no loop per polygon or triangle.
    """
    faces, inverse = surface.visible_faces()
    back = np.zeros(len(faces), dtype=bool)
    back[inverse] = surface.back
    poly = geometry.polygon_id
    if poly is not None:
        keys, first, unit_of_face = np.unique(poly[faces], return_index=True, return_inverse=True)
        faces, back, inverse = faces[first], back[first], unit_of_face.reshape(-1)[inverse]
    corners = np.take(geometry.positions, geometry.triangles[faces], axis=0)        # (U, 3, 3)
    points = corners.mean(axis=1)
    normals = geometry.face_normal[faces] * np.where(back, -1.0, 1.0)[:, None]
    if poly is None:
        return faces, inverse, points, normals
    # Every triangle of the visible polygons, labelled with its polygon's index in keys.
    wanted = np.zeros(len(poly), dtype=bool)
    wanted[keys] = True
    members = np.flatnonzero(wanted[poly])
    label = np.searchsorted(keys, poly[members])
    count = np.bincount(label, minlength=len(keys))
    several = count > 1
    if not np.any(several):
        return faces, inverse, points, normals
    keep = several[label]
    members, label = members[keep], label[keep]
    c = np.take(geometry.positions, geometry.triangles[members], axis=0)            # (M, 3, 3)
    area = np.linalg.norm(np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]), axis=1)   # 2 A_t: the 2 cancels
    u = len(keys)
    total = np.bincount(label, area, minlength=u)
    centroid = np.stack([np.bincount(label, area * c[:, :, k].mean(axis=1), minlength=u) for k in range(3)], 1)
    centroid /= np.maximum(total, np.finfo(np.float64).tiny)[:, None]
    n_t = geometry.face_normal[members]
    vector_area = np.stack([np.bincount(label, area * n_t[:, k], minlength=u) for k in range(3)], 1)
    length = np.linalg.norm(vector_area, axis=1)
    cancelled = several & ~(length > 1e-9 * total)
    if np.any(cancelled):
        # A folded polygon whose triangles' normals cancel (a bow tie): its largest triangle's normal.
        order = np.lexsort((-area, label))
        start = np.flatnonzero(np.r_[True, label[order][1:] != label[order][:-1]])
        largest = np.full(u, -1, dtype=np.int64)
        largest[label[order][start]] = members[order][start]
        vector_area[cancelled] = geometry.face_normal[largest[cancelled]]
        length[cancelled] = 1.0
    n = vector_area / np.maximum(length, np.finfo(np.float64).tiny)[:, None]
    camera = surface.camera
    to_eye = camera.eye - centroid if camera.projection == "perspective" else -camera.forward
    n *= np.where(np.einsum("ij,ij->i", n, np.broadcast_to(to_eye, n.shape)) < 0.0, -1.0, 1.0)[:, None]
    points[several] = centroid[several]
    normals[several] = n[several]
    return faces, inverse, points, normals


def _unit_environment(model, scene, points, normals, view_dirs, params, material_ids, reflection_sources,
                      distribution):
    """:func:`environment_light` at flat shading's polygons or Gouraud's corners, (3, U) float32, or None.

    points, normals : (U, 3) rows of the units; view_dirs (3, U); params : SurfaceParams of U units.
    """
    reflect = reflecting_materials(scene, reflection_sources)
    if reflect is None:
        return None
    return environment_light(model, scene, _internal(normals), view_dirs, params, material_ids, reflect,
                             distribution, reflection_sources, _internal(points))


def _shade_with(reflection_sources):
    """:func:`shade` with ``reflection_sources`` bound (what the textured split calls back)."""
    if not reflection_sources:
        return shade

    def bound(*args, **kwargs):
        return shade(*args, reflection_sources=reflection_sources, **kwargs)
    return bound


def sample_normals(mode, geometry, surface, bary, n_threads=1):
    """Unit shading normal per covered sample, turned towards the viewer, (3, K) float32.

    flat: the normal the sample's polygon is lit with (:func:`flat_frames`;
    the geometric face normal where every triangle is its own polygon);
    gouraud and phong: the corner normals interpolated with ``bary`` (what a
    fragment shader would receive).  ``n_threads``: the blocks of samples run
    on that many threads.
    """
    if mode == "flat":
        if geometry.polygon_id is None:
            return surface.normal_geo.astype(_DTYPE)
        _, unit, _, normals = flat_frames(geometry, surface)
        return _internal(normals)[:, unit]
    out = np.empty((3, len(surface.tri)), dtype=_DTYPE)

    def block(sl):                       # blocks are independent: any thread count, the same bits
        b = bary[:, sl] * np.where(surface.back[sl], -1.0, 1.0)             # faces seen from behind
        out[:, sl] = unit_columns(interpolate(b, geometry.corner_normal, surface.tri[sl]))[0]

    threads.parallel_map(block, list(_chunks(out.shape[1])), n_threads)
    return out


def shade(mode, model, scene, geometry, surface, bary, shadow, distribution="beckmann", normals=None, params=None,
          progress=None, reflection_sources=None, n_threads=1):
    """Colour C_orig (3, K) float32 of every covered sample, before depth cueing.

    Parameters
    ----------
    mode : "flat", "gouraud" or "phong"
    model : a lighting model of :data:`core.lighting.MODELS`
    scene : core.Scene
    geometry : core.geometry.SceneGeometry
    surface : core.visibility.Surface
    bary : (3, K) float64, the barycentrics to interpolate with
    shadow : (L, K) float32, S(p, l) per light and sample
    distribution : "beckmann" or "gaussian"
    normals : (3, K) float32, optional, :func:`sample_normals` if already computed
    params : SurfaceParams of K samples, float32, optional, :func:`sample_params`
        if already computed
    progress : callable(fraction, message), optional, called per block of
        samples (may raise core.Cancelled)
    reflection_sources : dict, optional
        Material index -> the source of a "cube_map" or "mirror" material's
        reflections (:func:`environment_light`); the environment otherwise.
    n_threads : int >= 1, the blocks run on that many threads (each sample's
        colour depends on its own inputs only: the same colours for any count)

    Materials that reflect the environment (``Material.reflection``, a
    ``Scene.environment``) add :func:`environment_light`, evaluated where
    the model is: per sample (phong), per vertex and interpolated (gouraud,
    as the fixed-function pipeline's per-vertex lighting), per polygon (flat).

    Per-face work is done once per visible polygon (flat) or face (Gouraud);
    per-sample work runs in blocks of SAMPLES_PER_CHUNK samples.
    """
    if mode not in MODES:
        raise ValueError(f"shading: must be one of {', '.join(MODES)}; got {mode!r}")
    lighting.check_model(model)
    lighting.check_distribution(distribution)
    textured = texturing.textured(scene)
    if textured and mode != "phong":    # T x primary + specular, each lit per face or corner
        return texturing.modulated_shade(_shade_with(reflection_sources), mode, model, scene, geometry, surface,
                                         bary, shadow, distribution, normals, params)
    tri = surface.tri
    k = len(tri)
    lights = scene.lights
    camera = surface.camera
    color = np.empty((3, k), dtype=_DTYPE)
    if k == 0:
        return color
    if mode == "phong":
        n_all = normals if normals is not None else sample_normals(mode, geometry, surface, bary, n_threads)
        exact = bary is surface.bary
    elif mode == "flat":
        # One evaluation per polygon (a triangle, or a Blender quad or n-gon).
        faces, inverse, p, n = flat_frames(geometry, surface)
        params_face = lighting.SurfaceParams.from_materials(scene.materials, np.take(geometry.material_id, faces),
                                                            _DTYPE, validate=False)
        per_face = _per_light(model, lights, _internal(p), _internal(n), _view_dirs(camera, p),
                              params_face, distribution)                       # (L, 3, U)
        ambient_unit = environment_ambient(scene, _internal(n))                 # (3, U) or None
        env_unit = _unit_environment(model, scene, p, n, _view_dirs(camera, p), params_face,
                                     np.take(geometry.material_id, faces), reflection_sources, distribution)
    else:
        faces, inverse = surface.visible_faces()
        u = len(faces)
        face_back = np.zeros(u, dtype=bool)
        face_back[inverse] = surface.back
        fsign = np.where(face_back, -1.0, 1.0)
        params_face = lighting.SurfaceParams.from_materials(scene.materials, np.take(geometry.material_id, faces),
                                                            _DTYPE, validate=False)
        corners = np.take(geometry.positions, geometry.triangles[faces], axis=0)     # (U, 3, 3)
        # Corner-major points: corner c of visible face f at c * U + f.
        p = corners.transpose(1, 0, 2).reshape(-1, 3)
        n = (geometry.corner_normal[faces] * fsign[:, None, None]).transpose(1, 0, 2).reshape(-1, 3)
        params_corner = params_face.take(np.tile(np.arange(u), 3))
        per_corner = _per_light(model, lights, _internal(p), _internal(n), _view_dirs(camera, p),
                                params_corner, distribution).reshape(len(lights), 3, 3, u)
        ambient_unit = environment_ambient(scene, _internal(n))                 # (3, 3 U) or None
        if ambient_unit is not None:
            ambient_unit = ambient_unit.reshape(3, 3, u)                         # (rgb, corner, face)
        env_unit = _unit_environment(model, scene, p, n, _view_dirs(camera, p), params_corner,
                                     np.tile(np.take(geometry.material_id, faces), 3), reflection_sources,
                                     distribution)
        if env_unit is not None:
            env_unit = env_unit.reshape(3, 3, u)                                 # (rgb, corner, face)
    params_all = params if params is not None else sample_params(scene, geometry, surface)
    reflect = reflecting_materials(scene, reflection_sources)
    ambient_off_everywhere = reflect is not None and scene.ambient_source == "environment" and bool(reflect.all())
    # Where the environment's diffuse light replaces the ambient term (environment_light), alpha_a is 0;
    # per sample, where every material reflects, the ambient term is left out altogether (C_A = 0 below).
    ambient_off = reflect is not None and scene.ambient_source == "environment" and \
        not (ambient_off_everywhere and mode == "phong")
    ambient = np.asarray(scene.ambient, dtype=_DTYPE)[:, None]
    def block(sl):                       # one block of samples; blocks are independent
        t = tri[sl]
        params = params_all.take(sl)
        ids = None if reflect is None else np.take(geometry.material_id, t)
        if ambient_off:
            params = _ambient_off(params, reflect[ids])
        if mode == "phong":
            if exact:
                # Perspective-correct interpolation of the corners is the ray's hit point,
                # and the camera pass already has its view direction.
                p = surface.position[:, sl].astype(_DTYPE)
                v = surface.view_dir[:, sl].astype(_DTYPE)
            else:
                p = interpolate(bary[:, sl], geometry.corner_position(), t)
                v = _view_dirs(camera, p.T)
            n_sl = n_all[:, sl]
            if textured:                 # normal maps, GL_MODULATE, roughness and metallic per sample
                n_sl, params = texturing.phong_inputs(scene, geometry, surface, bary, sl, n_sl, params)
            # Every material reflecting the environment: their alpha_a is 0 (the environment's diffuse
            # light is in environment_light), so the ambient's irradiance is not needed.
            env_ambient = None if ambient_off_everywhere else environment_ambient(scene, n_sl)
            if ambient_off_everywhere:
                color[:, sl] = lighting.c_orig(model, lights, np.zeros(3), p, n_sl, v, params, shadow[:, sl],
                                               distribution)
            elif env_ambient is None:
                # C_A alpha_a + sum_l S spot att C_l [C_d + C_sp] (slide 45) in one call.
                color[:, sl] = lighting.c_orig(model, lights, scene.ambient, p, n_sl, v, params, shadow[:, sl],
                                               distribution)
            else:
                # alpha_a E(n) / pi + the lights' terms, at the sample's own (perhaps normal-mapped) normal.
                color[:, sl] = lighting.c_orig(model, lights, np.zeros(3), p, n_sl, v, params, shadow[:, sl],
                                               distribution)
                color[:, sl] += params.ambient * env_ambient
            if reflect is not None:
                # Per sample, at the camera pass's own normals and view directions where they are exact.
                color[:, sl] += environment_light(model, scene, n_sl, v, params, ids, reflect, distribution,
                                                  reflection_sources, surface.position[:, sl] if exact else p)
            return
        inv = inverse[sl]
        if mode == "gouraud":
            b = bary[:, sl].astype(_DTYPE)
        if ambient_unit is None:
            c = np.broadcast_to(params.ambient * ambient, (3, sl.stop - sl.start)).astype(_DTYPE)   # C_A alpha_a
        elif mode == "flat":
            c = params.ambient * np.take(ambient_unit, inv, axis=1)            # at the polygon's normal
        else:
            ac = np.take(ambient_unit, inv, axis=2)                             # per vertex, interpolated
            c = params.ambient * (ac[:, 0] * b[0] + ac[:, 1] * b[1] + ac[:, 2] * b[2])
        for i in range(len(lights)):
            if mode == "flat":
                contrib = np.take(per_face[i], inv, axis=1)                    # (3, n)
            else:
                pc = np.take(per_corner[i], inv, axis=2)                      # (3 rgb, 3 corners, n)
                contrib = pc[:, 0] * b[0] + pc[:, 1] * b[1] + pc[:, 2] * b[2]
            c += contrib * shadow[i, sl]
        if env_unit is not None:
            if mode == "flat":
                c += np.take(env_unit, inv, axis=1)
            else:
                ec = np.take(env_unit, inv, axis=2)
                c += ec[:, 0] * b[0] + ec[:, 1] * b[1] + ec[:, 2] * b[2]
        color[:, sl] = c

    threads.parallel_map(block, list(_chunks(k)), n_threads,
                         None if progress is None else lambda f, _: progress(f, "shading"))
    return color
