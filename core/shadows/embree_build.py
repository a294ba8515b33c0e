"""Embree scenes filled by NumPy: triangles written straight into Embree's own buffers.

embreex's ``TriangleMesh`` copies a mesh into Embree's vertex and index
buffers element by element in Python-level indexing, with the GIL held
(about 0.8 us per triangle; 0.2 s of a 200k-triangle scene's set-up, four
times Embree's BVH build).  This module does the same through Embree's C API
directly, with ``ctypes``:

- ``rtcNewGeometry(device, TRIANGLE)``, then ``rtcSetNewGeometryBuffer`` for
  the vertices (FLOAT3 at a 16-byte stride, as embreex asks for) and the
  indices (UINT3 at 12 bytes); Embree allocates both, padded as it needs;
- the vertices and indices are written into those buffers by NumPy through a
  view on the pointers Embree returns (one assignment each);
- ``rtcCommitGeometry``, ``rtcAttachGeometry`` (the geomID, checked against
  the count so far), ``rtcReleaseGeometry`` (the scene keeps it alive);
- ``rtcCommitScene`` builds the BVH.  A ctypes call releases the GIL, so
  other threads run meanwhile; embreex's ``is_committed`` is then set to 1,
  so that its ``run`` does not commit again.

The geometries are those embreex would make, in the same order with the same
float32 vertices and int32 indices, so Embree sees the same bytes, builds the
same BVH and answers every query the same (geomIDs, primIDs, distances,
barycentrics, occlusion: tests/test_embree_build.py).  The scene stays an
embreex ``EmbreeScene``, created by embreex (its device, error handler and
robust flag as always) and queried by its ``run``; Embree owns the buffers, so
nothing on the Python side has to outlive the build.

Depending on embreex's internals
--------------------------------
embreex exposes neither the scene's ``RTCScene`` handle nor Embree's library,
so both are found from what embreex's wheels ship:

- the library: the copy of Embree bundled in the wheel
  (``embreex.libs/libembree4*.so*`` on Linux, ``embreex/.dylibs/libembree4*.dylib``
  on macOS, ``embreex.libs/embree4*.dll`` on Windows), opened only if it is
  already loaded by embreex (``RTLD_NOLOAD``, or ``GetModuleHandleW`` on
  Windows), so the handle is the very library embreex calls;
- the handle: ``EmbreeScene`` is a Cython extension type whose C struct holds,
  after the object header, ``RTCScene scene_i; int is_committed;
  EmbreeDevice device`` (embreex's ``rtcore_scene.pxd``), and ``EmbreeDevice``
  holds ``RTCDevice device``.  Every new scene is probed before its handle is
  read: the type must be embreex's, of exactly that size; two probe values
  set through the public ``is_committed`` must appear in its slot; the slot
  after it must hold the device object this module created and passed in.
  Only then are the scene and device pointers read, and Embree itself must
  confirm them (``rtcGetSceneDevice(scene)`` is that device).

Any mismatch (another embreex layout, a missing library or symbol, an
unknown platform, a Python whose object header differs) turns this path off
for the process and the scene is built by embreex's ``TriangleMesh`` as
before, with the same results; :func:`unavailable_reason` keeps why.
"""

from __future__ import annotations

import ctypes
import glob
import os
import sys

import numpy as np

# Embree 4's enums (rtcore_common.h, rtcore_buffer.h, rtcore_geometry.h), as embreex passes them.
RTC_GEOMETRY_TYPE_TRIANGLE = 0
RTC_BUFFER_TYPE_INDEX = 0
RTC_BUFFER_TYPE_VERTEX = 1
RTC_FORMAT_UINT3 = 0x5003
RTC_FORMAT_FLOAT3 = 0x9003
VERTEX_STRIDE = 16                   # bytes per vertex: x, y, z and a pad (embreex's Vertex struct)
INDEX_STRIDE = 12                    # bytes per triangle: three uint32 (embreex's Triangle struct)
RTC_INVALID_GEOMETRY_ID = 0xFFFFFFFF

_VOID_P = ctypes.c_void_p
# name: (restype, argtypes) of every Embree function used here.
SIGNATURES = {
    "rtcNewGeometry": (_VOID_P, [_VOID_P, ctypes.c_int]),
    "rtcSetNewGeometryBuffer": (_VOID_P, [_VOID_P, ctypes.c_int, ctypes.c_uint, ctypes.c_int, ctypes.c_size_t,
                                          ctypes.c_size_t]),
    "rtcCommitGeometry": (None, [_VOID_P]),
    "rtcAttachGeometry": (ctypes.c_uint, [_VOID_P, _VOID_P]),
    "rtcReleaseGeometry": (None, [_VOID_P]),
    "rtcCommitScene": (None, [_VOID_P]),
    "rtcGetSceneDevice": (_VOID_P, [_VOID_P]),
    "rtcReleaseDevice": (None, [_VOID_P]),
    "rtcGetDeviceError": (ctypes.c_int, [_VOID_P]),
}
# Where each platform's embreex wheel puts Embree, relative to site-packages.
LIBRARY_PATTERNS = {
    "linux": (os.path.join("embreex.libs", "libembree4*.so*"),),
    "darwin": (os.path.join("embreex", ".dylibs", "libembree4*.dylib"),),
    "win32": (os.path.join("embreex.libs", "embree4*.dll"),),
}
PROBES = (0x2B6E51D3, 0x1C07A94E)    # values written through is_committed to find its slot

_LIB = None          # the _Library once opened
_REASON = None       # why the direct path is off (None while it is on, or not yet tried)


def unavailable_reason():
    """Why scenes are built by embreex's TriangleMesh (None when the direct path works or was not yet needed)."""
    return _REASON


def _off(reason):
    global _REASON
    if _REASON is None:
        _REASON = reason
    return None


class _Library:
    """Embree's C functions, from the library embreex has loaded."""

    def __init__(self, handle, path):
        self.path = path
        for name, (restype, argtypes) in SIGNATURES.items():
            fn = getattr(handle, name)          # AttributeError when missing: caught by the caller
            fn.restype, fn.argtypes = restype, argtypes
            setattr(self, name, fn)


def _library_path(embreex_package):
    """The one file of Embree inside the embreex installation, or raises LookupError with why."""
    platform = "linux" if sys.platform.startswith("linux") else sys.platform
    if platform not in LIBRARY_PATTERNS:
        raise LookupError(f"no known place of embreex's Embree library on platform {sys.platform!r}")
    site = os.path.dirname(os.path.dirname(os.path.abspath(embreex_package.__file__)))
    found = sorted({p for pattern in LIBRARY_PATTERNS[platform] for p in glob.glob(os.path.join(site, pattern))})
    if len(found) != 1:
        raise LookupError(f"expected one Embree library in {site} for {platform}, found {len(found)}: {found}")
    return found[0]


def _open_loaded(path):
    """A ctypes handle of ``path`` only if that library is already loaded; raises OSError otherwise."""
    if sys.platform == "win32":
        kernel32 = ctypes.WinDLL("kernel32", use_last_error=True)
        kernel32.GetModuleHandleW.restype = _VOID_P
        kernel32.GetModuleHandleW.argtypes = [ctypes.c_wchar_p]
        if not kernel32.GetModuleHandleW(path):
            raise OSError(f"{path} is not the Embree library embreex loaded")
        return ctypes.CDLL(path)
    return ctypes.CDLL(path, mode=os.RTLD_NOLOAD)     # OSError unless already loaded


def _global_scope():
    """On Linux, a handle of the process's global symbol scope if it defines Embree's functions
    (a host program linked with an Embree of its own), else None.

    embreex's modules bind their rtc* calls by ELF's rules: the first definition in the global
    scope wins over the copy beside them.  Distribution builds of Blender (Debian's, Blender
    4.3) link the system's Embree for Cycles, so embreex's scenes and devices there are made by
    that Embree; calling the copy in embreex.libs on them crashed (rtcNewGeometry, a segfault
    in the real Blender 4.3).  So the functions are taken from where embreex's come from.
    (macOS's two-level namespace and Windows bind each module to its own library: no such case.)
    """
    if not sys.platform.startswith("linux"):
        return None
    everything = ctypes.CDLL(None)
    return everything if hasattr(everything, "rtcNewGeometry") else None


def _load(embreex_package):
    """The :class:`_Library`, or None (the reason kept) when it cannot be found or lacks a function."""
    global _LIB
    if _LIB is None and _REASON is None:
        try:
            host = _global_scope()
            if host is not None:
                _LIB = _Library(host, "the process's global scope (a host program's own Embree)")
            else:
                path = _library_path(embreex_package)
                _LIB = _Library(_open_loaded(path), path)
        except (LookupError, OSError, AttributeError) as exc:
            return _off(f"embreex's Embree library unusable ({type(exc).__name__}: {exc})")
    return _LIB


class DirectScene:
    """An embreex ``EmbreeScene`` whose triangles this module writes (module docstring).

    ``scene``: the embreex object, queried by its ``run`` as any other.
    Made by :func:`new_scene`; :meth:`add` each geometry, then :meth:`commit`.
    """

    def __init__(self, lib, scene, handle, device):
        self.lib, self.scene, self.handle, self.device = lib, scene, handle, device
        self.geometries = 0

    def add(self, vertices, indices):
        """Attach one triangle geometry: vertices (N, 3) float32, indices (F, 3) int32 into them.

        The same buffers embreex's ``TriangleMesh(scene, vertices, indices)``
        fills; returns the geomID (the count of geometries before it).
        """
        lib = self.lib
        vertices = np.asarray(vertices)
        indices = np.asarray(indices)
        if vertices.dtype != np.float32 or vertices.ndim != 2 or vertices.shape[1] != 3:
            raise ValueError(f"vertices: (N, 3) float32 expected, got {vertices.dtype} {vertices.shape}")
        if indices.dtype != np.int32 or indices.ndim != 2 or indices.shape[1] != 3:
            raise ValueError(f"indices: (F, 3) int32 expected, got {indices.dtype} {indices.shape}")
        geom = lib.rtcNewGeometry(self.device, RTC_GEOMETRY_TYPE_TRIANGLE)
        if not geom:
            raise MemoryError(f"Embree could not make a geometry (error {lib.rtcGetDeviceError(self.device)})")
        try:
            nv, nt = len(vertices), len(indices)
            vp = lib.rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, VERTEX_STRIDE, nv)
            ip = lib.rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, INDEX_STRIDE, nt)
            if (nv and not vp) or (nt and not ip):
                raise MemoryError(f"Embree could not allocate the buffers of {nv} vertices and {nt} triangles "
                                  f"(error {lib.rtcGetDeviceError(self.device)})")
            if nv:
                view = np.frombuffer((ctypes.c_float * (4 * nv)).from_address(vp), dtype=np.float32)
                view = view.reshape(nv, 4)
                view[:, :3] = vertices
                view[:, 3] = 0.0         # the pad (embreex leaves it as allocated; Embree does not read it)
            if nt:
                # int32 -> uint32 of the same bits: embreex's int fields of its Triangle struct.
                np.frombuffer((ctypes.c_uint32 * (3 * nt)).from_address(ip), dtype=np.uint32).reshape(nt, 3)[:] = \
                    indices.view(np.uint32)
            lib.rtcCommitGeometry(geom)
            geom_id = lib.rtcAttachGeometry(self.handle, geom)
        finally:
            lib.rtcReleaseGeometry(geom)           # the scene holds its own reference
        if geom_id != self.geometries:
            raise RuntimeError(f"Embree gave geometry {self.geometries} the geomID {geom_id}")
        self.geometries += 1
        return geom_id

    def commit(self):
        """Build the BVH (rtcCommitScene, the GIL released) and tell embreex it is committed."""
        self.lib.rtcCommitScene(self.handle)
        error = self.lib.rtcGetDeviceError(self.device)
        if error:
            raise RuntimeError(f"Embree could not build the scene (rtcCommitScene: error {error})")
        self.scene.is_committed = 1


def _read(address, ctype):
    return ctype.from_address(address).value


def new_scene(rtcore, rtcore_scene, embreex_package):
    """A :class:`DirectScene` around a new embreex scene, or (None, the embreex scene) when the
    direct path is off; the reason is then in :func:`unavailable_reason`.

    rtcore, rtcore_scene, embreex_package: the imported embreex modules.
    """
    if _REASON is not None:
        return None, rtcore_scene.EmbreeScene()
    lib = _load(embreex_package)
    device = rtcore.EmbreeDevice()
    scene = rtcore_scene.EmbreeScene(device)
    if lib is None:
        return None, scene
    found = probe(scene, device, rtcore_scene.EmbreeScene, rtcore.EmbreeDevice, lib)
    if isinstance(found, str):
        _off(found)
        return None, scene
    handle, device_ptr = found
    return DirectScene(lib, scene, handle, device_ptr), scene


def probe(scene, device, scene_type, device_type, lib, header=None):
    """(the RTCScene, the RTCDevice) of an embreex scene made with ``device``, or a str: why not.

    The checks of the module docstring, in order; nothing is read outside
    an object before its type and size are known.  ``header``: the size of
    the object header (``object.__basicsize__``; a test passes a wrong one).
    """
    header = object.__basicsize__ if header is None else header
    ptr = ctypes.sizeof(_VOID_P)
    if type(scene) is not scene_type or type(device) is not device_type:
        return f"not embreex's scene and device types ({type(scene).__name__}, {type(device).__name__})"
    if scene_type.__basicsize__ != object.__basicsize__ + 3 * ptr or \
            device_type.__basicsize__ != object.__basicsize__ + ptr:
        return (f"embreex's EmbreeScene / EmbreeDevice are {scene_type.__basicsize__} / "
                f"{device_type.__basicsize__} bytes, not the {object.__basicsize__ + 3 * ptr} / "
                f"{object.__basicsize__ + ptr} of their known layout")
    base = id(scene)
    committed = scene.is_committed
    try:
        for value in PROBES:
            scene.is_committed = value
            if _read(base + header + ptr, ctypes.c_int) != value:
                return "embreex's EmbreeScene.is_committed is not where its known layout has it"
    finally:
        scene.is_committed = committed
    if _read(base + header + 2 * ptr, _VOID_P) != id(device):
        return "embreex's EmbreeScene.device is not where its known layout has it"
    handle = _read(base + header, _VOID_P)
    device_ptr = _read(id(device) + header, _VOID_P)
    if not handle or not device_ptr:
        return "embreex's scene or device handle is NULL"
    got = lib.rtcGetSceneDevice(handle)
    if got:
        lib.rtcReleaseDevice(got)            # rtcGetSceneDevice took a reference
    if got != device_ptr:
        return "Embree does not confirm the scene's device (rtcGetSceneDevice)"
    return handle, device_ptr
