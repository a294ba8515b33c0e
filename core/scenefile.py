"""The Chiaro scene file: one ``.npz`` archive, loadable without pickle.

Layout (format ``chiaro-scene``, version 1; version 2 below):

- ``header``: a uint8 array holding UTF-8 JSON with the keys ``format``,
  ``version``, ``meshes`` (list of ``{"name", "normals": null | "vertex" |
  "corner"}``), ``materials`` (list of the :class:`core.Material` fields),
  ``lights`` (list of ``{"type": "point" | "spot" | "directional", ...}``
  with the constructor's fields; a spot's ``falloff`` and ``blend`` may be
  missing, as in files written before they existed, and then load as the
  lecture's exponent; so may a point's or spot's ``radius`` and a
  directional light's ``angle_deg``, which load as 0, a hard light;
  ``{"type": "area"}`` holds ``position``, ``direction``, ``up`` (the
  light's local +Y), ``shape``, ``size`` and ``size_y``), ``camera`` (the :class:`core.Camera` fields except
  the matrix), ``ambient`` and ``depth_cue`` (null or the
  :class:`core.DepthCue` fields); ``environment`` (null or ``{"name",
  "color": null | [r, g, b], "image": bool, "strength", "rotation_deg",
  "visible_to_camera": bool}``)
  and ``ambient_source`` ("constant" | "environment"), both missing in files
  written before environments existed, which load as no environment and
  the constant C_A.
- per mesh *i*: ``mesh<i>.vertices`` (V, 3) float64, ``mesh<i>.triangles``
  (F, 3) int64, ``mesh<i>.transform`` (4, 4) float64, ``mesh<i>.material_ids``
  (F,) int64 and, if present, ``mesh<i>.normals`` (V, 3) or (F, 3, 3) and
  ``mesh<i>.polygons`` (F,) int64 (then the mesh's header entry holds
  ``"polygons": true``; files without the key, older ones among them, have
  no polygon ids).
- ``camera.world_from_camera`` (4, 4) float64.
- ``environment.image`` (H, W, 3) float64, the map, when the environment's
  header entry says ``"image": true`` (a map read from a file is stored
  itself, so the scene file stands alone).

Version 2 is written only when a mesh has UVs or a material has textures
(or its Principled inputs), so that every other file stays version 1, byte
for byte as before.  Its header objects have exactly these keys more
(:data:`_V2_KEYS`), all required:

- top level ``textures``: a list of ``{"name", "colorspace", "wrap",
  "filter", "texels", "uv_transform"}``; ``texels`` = k names the array
  ``texels<k>`` (H, W, C) float32, linear (decoded once, as in memory),
  stored once for every view of the same image; ``uv_transform`` is null
  or (2, 3); a texture shared by several materials is stored once;
- per mesh, ``"uv": null | "vertex" | "corner"`` and then ``mesh<i>.uv``
  (V, 2) or (F, 3, 2) float64;
- per material, ``"diffuse_texture"``, ``"normal_texture"``,
  ``"roughness_texture"`` and ``"metallic_texture"`` (an index into
  ``textures`` or null), ``"normal_strength"``, and ``"principled"`` (null
  or the :class:`core.principled.Principled` fields ``base_color``,
  ``metallic``, ``roughness``, ``f0_dielectric``).

In files of every version a material may hold ``"reflection"`` (one of
:data:`core.scene.REFLECTIONS`); it is written only when not the default
"environment", so files of scenes that do not set it stay as they were.
Likewise ``"specular_ct"`` and ``"specular_grazing"`` (RGB lists), written
only when the material sets them (not None).

Alpha testing (both versions): a material whose ``alpha`` is not 1 or whose
``alpha_threshold`` is not 0.5 holds both keys, one whose ``alpha_mode`` is
not "clip" holds that key; a version-2 material with an ``alpha_texture``
holds its index into ``textures``.  The keys are
optional: files without them (all older ones) load as opaque materials.

Everything read goes through the model's constructors, so a damaged or
hand-edited file gets the same validation messages as code.
"""

from __future__ import annotations

import json
import os
import stat
import tempfile
import zipfile

import numpy as np

from .principled import Principled
from .scene import (
    AreaLight,
    Camera,
    DepthCue,
    DirectionalLight,
    Environment,
    Material,
    Mesh,
    PointLight,
    Scene,
    SceneError,
    SpotLight,
)
from .texture import Texture

FORMAT = "chiaro-scene"
VERSION = 2                 # the newest this module reads and writes; untextured scenes are written as 1


class SceneFileError(SceneError):
    """A scene file that is missing, unreadable or not a Chiaro scene."""


def _vec(a):
    return [float(x) for x in np.asarray(a).reshape(-1)]


def save_scene(scene, path):
    """Write ``scene`` to ``path`` (``.npz`` is appended if missing). Returns the path."""
    path = os.fspath(path)
    if not path.endswith(".npz"):
        path += ".npz"
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise SceneFileError(f"save_scene: the folder {folder!r} does not exist; create it first")
    arrays = {}
    meshes = []
    for i, m in enumerate(scene.meshes):
        arrays[f"mesh{i}.vertices"] = m.vertices
        arrays[f"mesh{i}.triangles"] = m.triangles
        arrays[f"mesh{i}.transform"] = m.transform
        arrays[f"mesh{i}.material_ids"] = m.material_ids
        if m.normals is not None:
            arrays[f"mesh{i}.normals"] = m.normals
        meshes.append({"name": m.name, "normals": m.normals_kind})
        if m.polygons is not None:
            arrays[f"mesh{i}.polygons"] = m.polygons
            meshes[-1]["polygons"] = True
    materials = [dict(name=m.name, ambient=_vec(m.ambient), diffuse=_vec(m.diffuse), specular=_vec(m.specular),
                      shininess=m.shininess, roughness=m.roughness, f0=_vec(m.f0)) for m in scene.materials]
    for d, m in zip(materials, scene.materials):
        if m.reflection != "environment":        # the default is not written: older files stay what they were
            d["reflection"] = m.reflection
        for key in ("specular_ct", "specular_grazing"):       # likewise None, the default
            if getattr(m, key) is not None:
                d[key] = _vec(getattr(m, key))
        # Alpha only where it is not the default: files of opaque materials stay as they were.
        if m.alpha != 1.0 or m.alpha_threshold != _ALPHA_THRESHOLD_DEFAULT:
            d.update(alpha=m.alpha, alpha_threshold=m.alpha_threshold)
        if m.alpha_mode != "clip":
            d["alpha_mode"] = m.alpha_mode
    textured = _has_textures(scene)
    if textured:
        textures = _save_textures(scene, meshes, materials, arrays)
    lights = []
    for light in scene.lights:
        d = dict(type=light.kind, name=light.name, color=_vec(light.color), intensity=light.intensity)
        if light.kind == "area":
            d.update(position=_vec(light.position), direction=_vec(light.direction), up=_vec(light.axis_y),
                     shape=light.shape, size=light.size, size_y=light.size_y)
            lights.append(d)
            continue
        # A size only when the light has one: files of hard lights stay as they were.
        if light.kind in ("point", "spot") and light.radius > 0:
            d["radius"] = light.radius
        if light.kind == "directional" and light.angle_deg > 0:
            d["angle_deg"] = light.angle_deg
        if light.kind in ("point", "spot"):
            d.update(position=_vec(light.position), attenuation=_vec(light.attenuation))
        if light.kind in ("spot", "directional"):
            d["direction"] = _vec(light.direction)
        if light.kind == "spot":
            d.update(exponent=light.exponent, cutoff_deg=light.cutoff_deg, falloff=light.falloff, blend=light.blend)
        lights.append(d)
    cam = scene.camera
    arrays["camera.world_from_camera"] = cam.placement      # as given: a mirrored camera stays mirrored
    dc = scene.depth_cue
    env = scene.environment
    if env is not None and env.image is not None:
        arrays["environment.image"] = env.image
    header = dict(
        format=FORMAT, version=2 if textured else 1, meshes=meshes, materials=materials, lights=lights,
        camera=dict(projection=cam.projection, fov_deg=cam.fov_deg, ortho_height=cam.ortho_height,
                    width=cam.width, height=cam.height, near=cam.near, far=cam.far),
        ambient=_vec(scene.ambient),
        depth_cue=None if dc is None else dict(color=_vec(dc.color), near=dc.near, far=dc.far,
                                                b_min=dc.b_min, b_max=dc.b_max),
        environment=None if env is None else dict(name=env.name, color=None if env.color is None else _vec(env.color),
                                                  image=env.image is not None, strength=env.strength,
                                                  rotation_deg=env.rotation_deg,
                                                  visible_to_camera=env.visible_to_camera),
        ambient_source=scene.ambient_source,
    )
    if textured:
        header["textures"] = textures
    arrays["header"] = np.frombuffer(json.dumps(header).encode("utf-8"), dtype=np.uint8)
    # Written beside the target and renamed on success: a failed write (a full
    # disk) leaves no partial scene file, and an existing one stays intact.
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez_compressed(f, **arrays)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except OSError as exc:
        _remove(tmp)
        raise SceneFileError(f"save_scene: cannot write {path}: {exc.strerror or exc}") from None
    except BaseException:
        _remove(tmp)
        raise
    return path


def _has_textures(scene):
    """Whether ``scene`` needs version 2: UVs, textures or Principled inputs."""
    return (any(m.uv is not None for m in scene.meshes)
            or any(m.textured or m.principled is not None for m in scene.materials))


def _save_textures(scene, meshes, materials, arrays):
    """Add the version-2 keys to the header's ``meshes`` and ``materials`` and the
    UV and texel arrays to ``arrays``; returns the header's ``textures`` list."""
    for i, m in enumerate(scene.meshes):
        meshes[i]["uv"] = None if m.uv is None else ("vertex" if m.uv.ndim == 2 else "corner")
        if m.uv is not None:
            arrays[f"mesh{i}.uv"] = m.uv
    textures, texture_index, texels_index = [], {}, {}

    def ref(tex):
        if tex is None:
            return None
        if id(tex) not in texture_index:
            texture_index[id(tex)] = len(textures)
            if id(tex.texels) not in texels_index:      # views of one image share its texels
                k = texels_index[id(tex.texels)] = len(texels_index)
                arrays[f"texels{k}"] = tex.texels
            textures.append(dict(name=tex.name, colorspace=tex.colorspace, wrap=tex.wrap, filter=tex.filter,
                                 texels=texels_index[id(tex.texels)],
                                 uv_transform=None if tex.uv_transform is None else tex.uv_transform.tolist()))
        return texture_index[id(tex)]

    for d, m in zip(materials, scene.materials):
        d.update({slot: ref(getattr(m, slot)) for slot in _V2_SLOTS})
        if m.alpha_texture is not None:
            d["alpha_texture"] = ref(m.alpha_texture)
        d["normal_strength"] = m.normal_strength
        pr = m.principled
        d["principled"] = None if pr is None else dict(base_color=_vec(pr.base_color), metallic=pr.metallic,
                                                       roughness=pr.roughness, f0_dielectric=_vec(pr.f0_dielectric))
    return textures


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _remove(path):
    try:
        os.unlink(path)
    except OSError:
        pass


# --------------------------------------------------------------------------
# reading: every damage ends in one SceneFileError line naming the file
# --------------------------------------------------------------------------

# deflate cannot compress better than about 1032:1; a member whose directory
# entry claims more than this per stored byte is damaged (or a zip bomb).
_MAX_DEFLATE_RATIO = 1100
_NUMERIC_KINDS = "iuf"             # the dtypes save_scene writes (int64, float64, uint8)
_HEADER_MAX_BYTES = 64 << 20       # the JSON header of a million-material scene is far smaller
_FIX = "re-export the scene (Blender's Export, or core.save_scene)"


def _fail(path, what, fix=_FIX):
    return SceneFileError(f"load_scene: {path}: {what}; {fix}")


def _open_regular(path):
    """A binary file object of ``path``, refusing anything but a regular file.

    The file is opened non-blocking and checked with fstat before a byte is
    read: a FIFO would otherwise block ``open`` or ``read`` forever, and a
    device or a directory is never a scene.
    """
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise SceneFileError(f"load_scene: no such file: {path}; check the path") from None
    except (OSError, ValueError) as exc:  # permission on a parent, name too long, NUL in the name
        raise SceneFileError(f"load_scene: cannot read {path}: {getattr(exc, 'strerror', None) or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        kind = ("a directory" if stat.S_ISDIR(st.st_mode) else "a FIFO (named pipe)" if stat.S_ISFIFO(st.st_mode)
                else "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode)
                else "a socket" if stat.S_ISSOCK(st.st_mode) else "not a regular file")
        raise SceneFileError(f"load_scene: {path} is {kind}, not a scene file; give the path of a .npz file")
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0)
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        raise SceneFileError(f"load_scene: cannot read {path}: {exc.strerror or exc}; check its permissions") from None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):  # swapped between stat and open
        os.close(fd)
        raise SceneFileError(f"load_scene: {path} is not a regular file; give the path of a .npz file")
    if st.st_size == 0:
        os.close(fd)
        raise _fail(path, "the file is empty (0 bytes)")
    return os.fdopen(fd, "rb")


def _read_member(z, path, key):
    """The array ``key`` of the open archive ``z``, read without pickle.

    The npy header is parsed first and its claimed size compared with the
    member's real uncompressed size, so a header claiming hundreds of GB is
    refused before anything is allocated; object dtypes (pickles) are refused.
    """
    name = key + ".npy"
    try:
        info = z.getinfo(name)
    except KeyError:
        raise _fail(path, f"missing array {key!r}") from None
    if info.flag_bits & 0x1:
        raise _fail(path, f"array {key!r} is encrypted")
    if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
        raise _fail(path, f"array {key!r} uses zip compression method {info.compress_type}, which Chiaro "
                          "does not write")
    if (info.compress_type == zipfile.ZIP_STORED and info.file_size != info.compress_size) or \
            info.file_size > _MAX_DEFLATE_RATIO * max(info.compress_size, 1) + 4096:
        raise _fail(path, f"array {key!r}: the archive claims {info.file_size} bytes from "
                          f"{info.compress_size} stored bytes (damaged archive)")
    try:
        with z.open(info) as f:
            version = np.lib.format.read_magic(f)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(f)
            elif version == (2, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(f)
            else:
                raise _fail(path, f"array {key!r} has npy format version {version}, which Chiaro does not write")
            if dtype.hasobject or dtype.kind not in _NUMERIC_KINDS or dtype.fields is not None:
                raise _fail(path, f"array {key!r} has dtype {dtype} (objects, pickles and records are refused; "
                                  "a scene holds plain numbers)")
            header_bytes = f.tell()
            count = 1
            for n in shape:
                count *= int(n)
            claimed = count * dtype.itemsize
            if claimed != info.file_size - header_bytes:
                raise _fail(path, f"array {key!r} claims shape {shape} of {dtype} ({claimed} bytes) but holds "
                                  f"{info.file_size - header_bytes} bytes (damaged archive)")
            data = f.read(claimed)
            if len(data) != claimed or f.read(1):
                raise _fail(path, f"array {key!r} is truncated")
    except SceneFileError:
        raise
    except Exception as exc:  # zlib.error, BadZipFile (bad CRC), EOFError, a malformed npy header, ...
        raise _fail(path, f"array {key!r} is damaged ({type(exc).__name__}: {exc})") from None
    arr = np.frombuffer(data, dtype=dtype)
    return arr.reshape(shape, order="F" if fortran else "C")


def _check_keys(path, where, d, allowed, required=None):
    """``d`` as a dict holding exactly the keys ``allowed`` (save_scene writes them all)."""
    required = allowed if required is None else required
    if not isinstance(d, dict):
        raise _fail(path, f"header {where} must be a JSON object, got {_short(d)}")
    unknown = sorted(set(d) - set(allowed))
    if unknown:
        raise _fail(path, f"header {where} has unknown key(s) {', '.join(map(repr, unknown))}; "
                          f"allowed: {', '.join(allowed)}")
    missing = [k for k in required if k not in d]
    if missing:
        raise _fail(path, f"header {where} lacks key(s) {', '.join(map(repr, missing))}")
    return d


def _short(value, limit=60):
    text = json.dumps(value) if not isinstance(value, (bytes, bytearray)) else repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _list(path, header, key):
    if key not in header:
        raise _fail(path, f"header lacks key {key!r}")
    v = header[key]
    if not isinstance(v, list):
        raise _fail(path, f"header {key!r} must be a JSON list, got {_short(v)}")
    return v


_MATERIAL_KEYS = ("name", "ambient", "diffuse", "specular", "shininess", "roughness", "f0")
# Written only when not the default ("environment", None): files of every version may hold them or not.
_MATERIAL_OPTIONAL_KEYS = ("reflection", "specular_ct", "specular_grazing")
_LIGHT_KEYS = {
    "point": ("type", "name", "color", "intensity", "position", "attenuation", "radius"),
    "spot": ("type", "name", "color", "intensity", "position", "direction", "exponent", "cutoff_deg", "attenuation",
             "falloff", "blend", "radius"),
    "directional": ("type", "name", "color", "intensity", "direction", "angle_deg"),
    "area": ("type", "name", "color", "intensity", "position", "direction", "up", "shape", "size", "size_y"),
}
# Keys a file may lack: files written before spots had a fall-off choice hold
# none of these, and load as the lecture's exponent (SpotLight's defaults);
# files of hard lights (and those written before lights had a size) hold no
# radius or angle, which load as 0.
_LIGHT_OPTIONAL_KEYS = {"spot": ("falloff", "blend", "radius"), "point": ("radius",),
                        "directional": ("angle_deg",)}
_LIGHT_CLASSES = {"point": PointLight, "spot": SpotLight, "directional": DirectionalLight, "area": AreaLight}
_CAMERA_KEYS = ("projection", "fov_deg", "ortho_height", "width", "height", "near", "far")
_DEPTH_CUE_KEYS = ("color", "near", "far", "b_min", "b_max")
_ENVIRONMENT_KEYS = ("name", "color", "image", "strength", "rotation_deg", "visible_to_camera")
_HEADER_KEYS = ("format", "version", "meshes", "materials", "lights", "camera", "ambient", "depth_cue",
                "environment", "ambient_source")
# Keys a file may lack: files written before environments existed hold neither.
_HEADER_OPTIONAL_KEYS = ("environment", "ambient_source")
_MESH_KEYS = ("name", "normals", "polygons")
_MESH_REQUIRED = ("name", "normals")       # "polygons" may be missing (files without polygon ids)
# What version 2 adds to each header object (all required there, refused in version 1).
_V2_KEYS = {
    "header": ("textures",),
    "mesh": ("uv",),
    "material": ("diffuse_texture", "normal_texture", "roughness_texture", "metallic_texture", "normal_strength",
                 "principled"),
}
_V2_SLOTS = _V2_KEYS["material"][:4]
# Keys a material may lack (written only when not the default; files before alpha testing have none).
_MATERIAL_OPTIONAL = {1: ("alpha", "alpha_threshold", "alpha_mode"),
                      2: ("alpha", "alpha_threshold", "alpha_mode", "alpha_texture")}
_ALPHA_THRESHOLD_DEFAULT = 0.5
_TEXTURE_KEYS = ("name", "colorspace", "wrap", "filter", "texels", "uv_transform")
_PRINCIPLED_KEYS = ("base_color", "metallic", "roughness", "f0_dielectric")


def _keys(keys, version, kind):
    """The key set of a header object of ``kind`` in a file of ``version``."""
    return tuple(keys) + (_V2_KEYS[kind] if version >= 2 else ())


def _header(z, path):
    arr = _read_member(z, path, "header")
    if arr.dtype != np.uint8 or arr.ndim != 1:
        raise _fail(path, f"the header is {arr.dtype} of shape {arr.shape}, not UTF-8 bytes")
    if arr.size > _HEADER_MAX_BYTES:
        raise _fail(path, f"the header holds {arr.size} bytes, more than a scene header can")
    try:
        header = json.loads(arr.tobytes().decode("utf-8"))
    except (ValueError, UnicodeDecodeError, RecursionError) as exc:
        raise _fail(path, f"the header is not valid JSON ({exc})") from None
    if not isinstance(header, dict):
        raise _fail(path, f"the header must be a JSON object, got {_short(header)}")
    if header.get("format") != FORMAT:
        raise SceneFileError(f"load_scene: {path}: format is {_short(header.get('format'))}, expected {FORMAT!r}; "
                             "this is not a Chiaro scene file")
    version = header.get("version")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise _fail(path, f"header 'version' must be a positive integer, got {_short(version)}")
    if version > VERSION:
        raise SceneFileError(f"load_scene: {path}: version {version} is newer than this Chiaro reads ({VERSION}); "
                             "update Chiaro")
    keys = _keys(_HEADER_KEYS, version, "header")
    _check_keys(path, "(top level)", header, keys, required=[k for k in keys if k not in _HEADER_OPTIONAL_KEYS])
    return header


def load_scene(path):
    """Read a scene written by :func:`save_scene`.

    Raises
    ------
    SceneFileError
        One line naming the file and what is wrong, for a missing,
        unreadable or damaged file (any zip, npy or JSON damage), a path
        that is not a regular file (a FIFO is refused before it is opened,
        so nothing blocks), an array claiming more bytes than it holds or
        holding objects, and for an invalid value (the model's SceneError
        message, prefixed with the file).
    """
    try:
        path = os.fspath(path)
    except TypeError:
        raise SceneFileError(f"load_scene: the path must be a str or os.PathLike, got {type(path).__name__}") from None
    if isinstance(path, bytes):
        path = os.fsdecode(path)
    with _open_regular(path) as f:
        try:
            z = zipfile.ZipFile(f)
        except Exception as exc:  # BadZipFile, a truncated directory (EOFError, OSError, ValueError), ...
            raise SceneFileError(f"load_scene: {path} is not a Chiaro scene file (.npz): "
                                 f"{type(exc).__name__}: {exc}; {_FIX}") from None
        with z:
            if "header.npy" not in z.namelist():
                raise SceneFileError(f"load_scene: {path} has no 'header' entry; it was not written by "
                                     "core.save_scene")
            header = _header(z, path)
            try:
                return _build(z, path, header)
            except SceneFileError:
                raise
            except SceneError as exc:
                raise SceneFileError(f"load_scene: {path}: {exc}") from None
            except (TypeError, ValueError, KeyError, AttributeError, OverflowError) as exc:
                raise _fail(path, f"malformed header ({type(exc).__name__}: {exc})") from None


def _build(z, path, header):
    version = header["version"]
    meshes = []
    for i, mh in enumerate(_list(path, header, "meshes")):
        _check_keys(path, f"meshes[{i}]", mh, _keys(_MESH_KEYS, version, "mesh"),
                    required=_keys(_MESH_REQUIRED, version, "mesh"))
        kind = mh["normals"]
        if kind not in (None, "vertex", "corner"):
            raise _fail(path, f"header meshes[{i}].normals must be null, \"vertex\" or \"corner\", got {_short(kind)}")
        if kind is None and f"mesh{i}.normals.npy" in z.namelist():
            raise _fail(path, f"header meshes[{i}].normals is null but the archive holds mesh{i}.normals")
        normals = _read_member(z, path, f"mesh{i}.normals") if kind else None
        has_polygons = mh.get("polygons", False)
        if not isinstance(has_polygons, bool):
            raise _fail(path, f"header meshes[{i}].polygons must be true or false, got {_short(has_polygons)}")
        if not has_polygons and f"mesh{i}.polygons.npy" in z.namelist():
            raise _fail(path, f"header meshes[{i}] has no polygons but the archive holds mesh{i}.polygons")
        polygons = _read_member(z, path, f"mesh{i}.polygons") if has_polygons else None
        mesh = Mesh(_read_member(z, path, f"mesh{i}.vertices"), _read_member(z, path, f"mesh{i}.triangles"),
                    transform=_read_member(z, path, f"mesh{i}.transform"), normals=normals,
                    material_ids=_read_member(z, path, f"mesh{i}.material_ids"), name=mh["name"],
                    polygons=polygons, uv=_mesh_uv(z, path, i, mh))
        if kind is not None and mesh.normals_kind != kind:
            raise _fail(path, f"mesh{i}.normals has the shape of {mesh.normals_kind} normals, the header says {kind}")
        meshes.append(mesh)
    textures = _load_textures(z, path, header) if version >= 2 else []
    required = _keys(_MATERIAL_KEYS, version, "material")
    allowed = required + _MATERIAL_OPTIONAL[min(version, 2)] + _MATERIAL_OPTIONAL_KEYS
    materials = [Material(**_material_fields(path, i, _check_keys(path, f"materials[{i}]", m, allowed, required),
                                             textures))
                 for i, m in enumerate(_list(path, header, "materials"))]
    lights = []
    for i, d in enumerate(_list(path, header, "lights")):
        if not isinstance(d, dict):
            raise _fail(path, f"header lights[{i}] must be a JSON object, got {_short(d)}")
        kind = d.get("type")
        if not isinstance(kind, str) or kind not in _LIGHT_CLASSES:
            raise _fail(path, f"header lights[{i}].type must be one of {', '.join(_LIGHT_CLASSES)}, got {_short(kind)}")
        optional = _LIGHT_OPTIONAL_KEYS.get(kind, ())
        d = dict(_check_keys(path, f"lights[{i}]", d, _LIGHT_KEYS[kind],
                             required=[k for k in _LIGHT_KEYS[kind] if k not in optional]))
        del d["type"]
        lights.append(_LIGHT_CLASSES[kind](**d))
    camera = Camera(world_from_camera=_read_member(z, path, "camera.world_from_camera"),
                    **_check_keys(path, "camera", header["camera"], _CAMERA_KEYS))
    dc = header.get("depth_cue")
    if dc is not None:
        dc = DepthCue(**_check_keys(path, "depth_cue", dc, _DEPTH_CUE_KEYS))
    return Scene(meshes, materials, lights, camera, ambient=header["ambient"], depth_cue=dc,
                 environment=_environment(z, path, header.get("environment")),
                 ambient_source=header.get("ambient_source", "constant"))


# --------------------------------------------------------------------------
# version 2: UVs and textures
# --------------------------------------------------------------------------

def _mesh_uv(z, path, i, mh):
    """``mesh<i>.uv`` as the header entry ``mh`` announces it (None without UVs)."""
    kind = mh.get("uv")
    if kind not in (None, "vertex", "corner"):
        raise _fail(path, f"header meshes[{i}].uv must be null, \"vertex\" or \"corner\", got {_short(kind)}")
    if kind is None:
        if f"mesh{i}.uv.npy" in z.namelist():
            raise _fail(path, f"header meshes[{i}].uv is null but the archive holds mesh{i}.uv")
        return None
    uv = _read_member(z, path, f"mesh{i}.uv")
    if uv.ndim != (2 if kind == "vertex" else 3):
        raise _fail(path, f"mesh{i}.uv has shape {uv.shape}, but the header says {kind} UVs")
    return uv


def _load_textures(z, path, header):
    """The header's ``textures`` as core.texture.Texture, views of one image sharing its texels."""
    textures, first = [], {}
    for j, t in enumerate(_list(path, header, "textures")):
        t = dict(_check_keys(path, f"textures[{j}]", t, _TEXTURE_KEYS))
        k = t.pop("texels")
        if isinstance(k, bool) or not isinstance(k, int) or k < 0:
            raise _fail(path, f"header textures[{j}].texels must be the index k of an array texels<k>, "
                              f"got {_short(k)}")
        base = first.get(k)
        if base is not None and all(getattr(base, key) == t[key] for key in ("name", "colorspace", "wrap", "filter")):
            textures.append(base.with_uv_transform(t["uv_transform"]))     # one pyramid for the image
        else:
            textures.append(Texture.from_linear(_read_member(z, path, f"texels{k}"), **t))
            first.setdefault(k, textures[-1])
    return textures


def _material_fields(path, i, m, textures):
    """The keywords of core.Material for the header's ``materials[i]``: texture indices resolved."""
    m = dict(m)
    for slot in Material.TEXTURE_SLOTS:
        j = m.get(slot)
        if j is None:
            continue
        if isinstance(j, bool) or not isinstance(j, int) or not 0 <= j < len(textures):
            raise _fail(path, f"header materials[{i}].{slot} names texture {_short(j)}, but the file holds "
                              f"{len(textures)} textures (indices 0..{len(textures) - 1})")
        m[slot] = textures[j]
    pr = m.get("principled")
    if pr is not None:
        pr = _check_keys(path, f"materials[{i}].principled", pr, _PRINCIPLED_KEYS)
        m["principled"] = Principled(**pr, name=m.get("name", "material"))
    return m


def _environment(z, path, entry):
    """The header's environment entry (and its map) as a core.Environment, or None."""
    has_image = z is not None and "environment.image.npy" in z.namelist()
    if entry is None:
        if has_image:
            raise _fail(path, "header environment is null but the archive holds environment.image")
        return None
    d = dict(_check_keys(path, "environment", entry, _ENVIRONMENT_KEYS,
                         required=[k for k in _ENVIRONMENT_KEYS if k != "visible_to_camera"]))
    if not isinstance(d["image"], bool):
        raise _fail(path, f"header environment.image must be true or false, got {_short(d['image'])}")
    if d["image"] and d["color"] is not None:
        raise _fail(path, "header environment has both a color and an image; it holds one of them")
    if not d["image"] and has_image:
        raise _fail(path, "header environment.image is false but the archive holds environment.image")
    d["image"] = _read_member(z, path, "environment.image") if d["image"] else None
    return Environment(**d)
