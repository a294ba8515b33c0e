"""The NumPy fill of Embree scenes (core.shadows.embree_build) against embreex's TriangleMesh.

The fast path writes the triangles into Embree's buffers itself; embreex's
TriangleMesh is the reference.  Both build their scene from the same
geometry, and every query must answer the same to the bit: hit geomIDs,
primIDs, distances, barycentrics and normals, occlusion, and the renderer's
triangle indices, over scenes cut into several geometries and parts.  The
probe of embreex's struct layout must refuse what it does not know, and the
scene must then come from TriangleMesh with the same answers.
"""

import gc
import os
import sys
import types
import warnings

import numpy as np
import pytest
from scenes import ground, mesh, sphere

import core
from core.geometry import SceneGeometry
from core.shadows import cutout, embree_build, raytrace

pytestmark = pytest.mark.skipif(not raytrace.has_embree(), reason=str(raytrace.embree_unavailable_reason()))


@pytest.fixture
def fresh(monkeypatch):
    """embree_build's process state (library, reason) reset for the test and restored after it."""
    monkeypatch.setattr(embree_build, "_LIB", None)
    monkeypatch.setattr(embree_build, "_REASON", None)


def _scene(kind):
    cam = core.Camera.look_at((0, -6, 2), (0, 0, 0), width=8, height=8)
    if kind == "soup":                      # unshared vertices, random sizes, many crossing
        rng = np.random.default_rng(3)
        n = 400
        verts = (rng.uniform(-1, 1, (n, 1, 3)) + rng.normal(0, 0.3, (n, 3, 3))).reshape(-1, 3)
        meshes = [core.Mesh(verts, np.arange(3 * n).reshape(n, 3), name="soup")]
    elif kind == "spheres":                 # shared vertices, several meshes, one mirrored
        meshes = [ground(6.0, 7),
                  sphere(0.8, (0.0, 0.0, 0.8), 24, 12),
                  mesh("torus", (1.5, 0.5, 0.6), (1.0, 1.0, -0.8), name="torus"),
                  mesh("icosphere", (-1.4, 0.3, 0.7), (0.6, 0.6, 0.6), name="ico", subdivisions=2)]
    else:
        raise ValueError(kind)
    return core.Scene(meshes, [core.Material()], [], cam)


def _rays(rng, k, lo=-2.5, hi=2.5):
    origins = rng.uniform(lo, hi, (k, 3)).astype(np.float32)
    directions = rng.normal(size=(k, 3)).astype(np.float32)
    lengths = rng.uniform(0.1, 6.0, k).astype(np.float32)
    return origins, directions, lengths


def _answers(emb, origins, directions, lengths):
    """Every query the renderer asks of an EmbreeScene, and embreex's raw INTERSECT output per part."""
    out = {"occluded": emb.occluded(origins, directions, lengths),
           "first_hit": emb.first_hit(origins, directions, lengths)}
    for p, (scene, _) in enumerate(emb.parts):
        raw = scene.run(origins, directions, dists=lengths.copy(), query="INTERSECT", output=1)
        for key, value in raw.items():
            out[f"part {p} {key}"] = np.asarray(value)
        out[f"part {p} occluded"] = np.asarray(scene.run(origins, directions, dists=lengths.copy(),
                                                         query="OCCLUDED"))
    return out


def _assert_same(a, b):
    assert a.keys() == b.keys()
    for key in a:
        assert a[key].dtype == b[key].dtype and a[key].shape == b[key].shape, key
        # Bit for bit (NaNs of missed rays' u, v included).
        assert np.array_equal(a[key].view(np.uint8), b[key].view(np.uint8)), \
            f"{key}: {int((a[key] != b[key]).sum())} of {a[key].size} differ"


@pytest.mark.parametrize("kind", ["soup", "spheres"])
@pytest.mark.parametrize("split", [None, (97, 31), (40, 40)], ids=["one", "parts", "one-geometry-parts"])
def test_the_numpy_fill_answers_as_embreex_triangle_mesh(kind, split, monkeypatch):
    if split is not None:
        monkeypatch.setattr(raytrace, "EMBREE_TRIANGLES_PER_SCENE", split[0])
        monkeypatch.setattr(raytrace, "EMBREE_TRIANGLES_PER_GEOMETRY", split[1])
    geometry = SceneGeometry(_scene(kind))
    fast = raytrace.EmbreeScene(geometry, fill="numpy")
    slow = raytrace.EmbreeScene(geometry, fill="embreex")
    assert set(fast.filled_by) == {"numpy"} and set(slow.filled_by) == {"embreex"}
    assert [len(m) for _, m in fast.parts] == [len(m) for _, m in slow.parts]
    if split is not None:
        assert len(fast.parts) > 2 and max(len(m) for _, m in fast.parts) == -(-split[0] // split[1])
    rng = np.random.default_rng(11)
    rays = _rays(rng, 20000)
    a, b = _answers(fast, *rays), _answers(slow, *rays)
    _assert_same(a, b)
    # Not trivially equal: many rays hit, many miss, several geometries answer.
    assert 0.1 < a["occluded"].mean() < 0.9 and 0.1 < (a["first_hit"] >= 0).mean() < 0.9
    assert len(np.unique(a["part 0 geomID"])) == len(fast.parts[0][1]) + 1       # every geometry, and -1
    # The NumPy twin, an independent reference, agrees on occlusion.
    assert np.array_equal(a["occluded"], raytrace.NumpyOccluders(geometry).occluded(*rays))
    # The fast scenes are committed, so embreex's run does not commit them again.
    assert all(scene.is_committed == 1 for scene, _ in fast.parts)


def test_the_first_hit_is_the_nearest_triangle_of_the_geometry():
    # The renderer's triangle index of each hit against a brute-force nearest hit in float64.
    geometry = SceneGeometry(_scene("soup"))
    emb = raytrace.EmbreeScene(geometry, fill="numpy")
    rng = np.random.default_rng(5)
    o, d, length = _rays(rng, 300)
    hit = emb.first_hit(o, d, length)
    corners = raytrace._rounded(raytrace._corners(geometry))
    valid = np.flatnonzero(geometry.valid)
    for i in np.flatnonzero(hit >= 0)[:60]:
        t = _hit_distances(corners, o[i].astype(np.float64), d[i].astype(np.float64))
        best = np.nanargmin(np.where(t <= length[i], t, np.nan))
        assert valid[best] == valid[hit[i]] or abs(t[best] - t[hit[i]]) < 1e-5 * (1 + t[best])


def _hit_distances(corners, o, d):
    """t (F,) of the ray o + t d on each triangle (Moeller-Trumbore, float64), nan where it misses."""
    a, e1, e2 = corners[:, 0], corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
    p = np.cross(d, e2)
    det = np.einsum("fi,fi->f", e1, p)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = o - a
        u = np.einsum("fi,fi->f", s, p) / det
        q = np.cross(s, e1)
        v = q @ d / det
        t = np.einsum("fi,fi->f", e2, q) / det
    return np.where((u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0), t, np.nan)


def test_the_cutout_scene_fill_answers_as_embreex_with_degenerate_triangles():
    rng = np.random.default_rng(8)
    n = 300
    corners = rng.uniform(-1, 1, (n, 1, 3)) + rng.normal(0, 0.4, (n, 3, 3))
    corners[::7, 2] = corners[::7, 1]                       # two corners equal
    corners[1::11, 2] = 2 * corners[1::11, 1] - corners[1::11, 0]   # collinear
    corners[2::13] = corners[2::13, :1]                      # a point
    fast, kept = raytrace.triangle_scene(corners, fill="numpy")
    slow, mesh_object = raytrace.triangle_scene(corners, fill="embreex")
    assert kept is None and mesh_object is not None
    o, d, length = _rays(rng, 20000, -1.5, 1.5)
    for query in ("INTERSECT", "OCCLUDED"):
        a = fast.run(o, d, dists=length.copy(), query=query, output=1 if query == "INTERSECT" else None)
        b = slow.run(o, d, dists=length.copy(), query=query, output=1 if query == "INTERSECT" else None)
        _assert_same(a if isinstance(a, dict) else {"ids": a}, b if isinstance(b, dict) else {"ids": b})
    prim = fast.run(o, d, dists=length.copy(), output=1)["primID"]
    assert 0.2 < (prim >= 0).mean() < 0.9


def test_cutout_occluders_build_on_the_fast_path():
    # CutoutOccluders builds its alpha-tested triangles' scene through triangle_scene.
    corners = np.random.default_rng(1).uniform(-1, 1, (50, 3, 3))
    hits = cutout._EmbreeHits(corners)
    assert hits.mesh is None                 # the NumPy fill: no embreex mesh object to keep
    o = np.zeros((1, 3)) + [0.0, 0.0, -5.0]
    got = hits.nearest(o, np.array([[0.0, 0.0, 1.0]]), np.array([10.0]))
    ref = cutout._NumpyHits(corners).nearest(o, np.array([[0.0, 0.0, 1.0]]), np.array([10.0]))
    assert got[0][0] == ref[0][0] and (not got[0][0] or got[2][0] == ref[2][0])


def test_empty_geometry_and_empty_corners():
    empty = types.SimpleNamespace(positions=np.zeros((0, 3)), triangles=np.zeros((0, 3), np.int64),
                                  valid=np.zeros(0, bool))
    emb = raytrace.EmbreeScene(empty, fill="numpy")
    assert emb.empty and emb.parts == []
    o, d, length = _rays(np.random.default_rng(0), 10)
    assert not emb.occluded(o, d, length).any() and (emb.first_hit(o, d, length) == -1).all()
    for fill in ("numpy", "embreex"):
        scene, _ = raytrace.triangle_scene(np.zeros((0, 3, 3)), fill=fill)
        assert (scene.run(o, d, dists=length.copy(), output=1)["primID"] == -1).all()


def test_degenerate_triangles_in_a_geometry_answer_as_embreex():
    # A geometry whose valid triangles include zero-area ones (a cut-out's subset reads any mask).
    rng = np.random.default_rng(4)
    positions = rng.uniform(-1, 1, (200, 3))
    positions[150:] = positions[100:150]                           # coincident vertices
    triangles = rng.integers(0, 200, (500, 3))
    triangles[::5, 2] = triangles[::5, 1]                          # zero area
    triangles[1::9] = np.arange(150, 153)[None] - [0, 50, 0]       # 150, 101, 152: 101 == 151 in position
    geometry = types.SimpleNamespace(positions=positions, triangles=triangles, valid=np.ones(500, bool))
    rays = _rays(rng, 10000, -1.5, 1.5)
    _assert_same(_answers(raytrace.EmbreeScene(geometry, fill="numpy"), *rays),
                 _answers(raytrace.EmbreeScene(geometry, fill="embreex"), *rays))


def test_the_scene_outlives_the_arrays_it_was_built_from():
    geometry = SceneGeometry(_scene("spheres"))
    rays = _rays(np.random.default_rng(2), 5000)
    reference = _answers(raytrace.EmbreeScene(geometry, fill="embreex"), *rays)
    copy = types.SimpleNamespace(positions=geometry.positions.copy(), triangles=geometry.triangles.copy(),
                                 valid=geometry.valid.copy())
    emb = raytrace.EmbreeScene(copy, fill="numpy")
    del copy
    gc.collect()
    junk = [np.full(len(geometry.positions) * 3, 1e30) for _ in range(20)]   # reuse the freed memory
    _assert_same(_answers(emb, *rays), reference)
    del junk


def _rss_mib():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2 ** 20


@pytest.mark.skipif(not os.path.exists("/proc/self/statm"), reason="RSS read from /proc (Linux)")
def test_many_builds_do_not_leak():
    # Each scene holds about 2 MB in Embree (buffers and BVH); 150 leaked ones would be 300 MB.
    geometry = SceneGeometry(core.Scene([sphere(1.0, (0, 0, 0), 128, 64)], [core.Material()], [],
                                        core.Camera.look_at((0, -5, 0), (0, 0, 0), width=8, height=8)))
    rays = _rays(np.random.default_rng(6), 1000)
    for _ in range(30):
        raytrace.EmbreeScene(geometry, fill="numpy").occluded(*rays)
    gc.collect()
    before = _rss_mib()
    for _ in range(150):
        emb = raytrace.EmbreeScene(geometry, fill="numpy")
        emb.occluded(*rays)
        raytrace.triangle_scene(raytrace._corners(geometry)[:2000], fill="numpy")
    del emb
    gc.collect()
    grown = _rss_mib() - before
    assert grown < 40, f"RSS grew by {grown:.0f} MiB over 150 builds"


# --------------------------------------------------------------------------
# the probe and the fallback
# --------------------------------------------------------------------------

def _modules():
    raytrace._load_embree()
    embreex, rtcore = raytrace._EMBREEX
    return rtcore, raytrace._EMBREE[0], embreex


def test_the_probe_reads_the_handles_embree_confirms(fresh):
    rtcore, rtcore_scene, embreex = _modules()
    lib = embree_build._load(embreex)
    assert lib is not None, embree_build.unavailable_reason()
    device = rtcore.EmbreeDevice()
    scene = rtcore_scene.EmbreeScene(device)
    handle, device_ptr = embree_build.probe(scene, device, rtcore_scene.EmbreeScene, rtcore.EmbreeDevice, lib)
    assert handle and device_ptr and scene.is_committed == 0     # the probe values are taken back


def test_the_probe_refuses_what_is_not_the_known_layout(fresh):
    rtcore, rtcore_scene, embreex = _modules()
    lib = embree_build._load(embreex)
    device = rtcore.EmbreeDevice()
    scene = rtcore_scene.EmbreeScene(device)
    known = (rtcore_scene.EmbreeScene, rtcore.EmbreeDevice, lib)

    class Imposter:
        is_committed = 0

    class Sub(rtcore_scene.EmbreeScene):     # a Python subclass: another type, a bigger struct
        pass

    assert "types" in embree_build.probe(Imposter(), device, *known)
    assert "types" in embree_build.probe(Sub(device), device, *known)
    sub_known = (Sub, rtcore.EmbreeDevice, lib)
    assert "bytes" in embree_build.probe(Sub(device), device, *sub_known)
    # Fields elsewhere than the known layout says (here: a header 8 bytes off either way).
    for header in (object.__basicsize__ - 8, object.__basicsize__ + 8):
        assert "is_committed" in embree_build.probe(scene, device, *known, header=header)
    assert scene.is_committed == 0
    # A scene made with another device than the one passed.
    assert "device" in embree_build.probe(scene, rtcore.EmbreeDevice(), *known)


def _fallback_answers_as_fast(geometry, rays):
    slow = raytrace.EmbreeScene(geometry)
    assert slow.filled_by == ["embreex"]
    return _answers(slow, *rays)


@pytest.mark.parametrize("break_it", ["symbol", "platform", "not loaded", "layout"])
def test_without_the_direct_path_embreex_builds_the_same_scene(break_it, fresh, monkeypatch, tmp_path):
    geometry = SceneGeometry(_scene("spheres"))
    rays = _rays(np.random.default_rng(9), 5000)
    fast = _answers(raytrace.EmbreeScene(geometry, fill="numpy"), *rays)
    monkeypatch.setattr(embree_build, "_LIB", None)
    if break_it == "symbol":
        monkeypatch.setitem(embree_build.SIGNATURES, "rtcNoSuchFunction", (None, []))
    elif break_it == "platform":
        monkeypatch.setattr(embree_build, "LIBRARY_PATTERNS", {})
    elif break_it == "not loaded":           # a file in the right place that no one has loaded
        (tmp_path / "embreex.libs").mkdir()
        (tmp_path / "embreex.libs" / "libembree4-0.so.4").write_bytes(b"not a library")
        (tmp_path / "embreex.libs" / "embree4.dll").write_bytes(b"not a library")
        fake = types.SimpleNamespace(__file__=str(tmp_path / "embreex" / "__init__.py"))
        monkeypatch.setattr(raytrace, "_EMBREEX", (fake, raytrace._EMBREEX[1]))
    else:
        real = embree_build.probe
        monkeypatch.setattr(embree_build, "probe",
                            lambda *args: real(*args, header=object.__basicsize__ + 8))
    with warnings.catch_warnings():
        warnings.simplefilter("error")          # the fallback is quiet: the reason is kept, not warned
        _assert_same(_fallback_answers_as_fast(geometry, rays), fast)
    reason = embree_build.unavailable_reason()
    assert reason is not None
    assert {"symbol": "rtcNoSuchFunction", "platform": "platform", "not loaded": "unusable",
            "layout": "is_committed"}[break_it] in reason
    with pytest.raises(RuntimeError, match="NumPy fill is unavailable"):
        raytrace.EmbreeScene(geometry, fill="numpy")
    # The cut-out scene falls back as well.
    scene, kept = raytrace.triangle_scene(raytrace._corners(geometry))
    assert kept is not None


def test_fill_is_checked():
    geometry = SceneGeometry(_scene("soup"))
    with pytest.raises(ValueError, match="fill: must be one of auto, numpy, embreex; got 'fast'"):
        raytrace.EmbreeScene(geometry, fill="fast")
    with pytest.raises(ValueError, match="fill"):
        raytrace.triangle_scene(np.zeros((1, 3, 3)), fill="fast")


# --------------------------------------------------------------------------
# the rest of the cold set-up: geometry
# --------------------------------------------------------------------------

def _instanced_scene():
    from core import primitives as prim
    v, t = prim.torus()
    normals = np.random.default_rng(0).normal(size=v.shape)
    meshes = [core.Mesh(v, t, name="a"),
              core.Mesh(v.copy(), t.copy(), transform=prim.translate_scale((1, 2, 3), (1, -2, 0.5)), name="mirrored"),
              core.Mesh(v, t, normals=normals, transform=prim.translate_scale((0, 0, 1), (2, 2, 2)), name="normals"),
              core.Mesh(np.where(v == 0, -0.0, v), t, name="negative zeros"),
              core.Mesh(v[::-1].copy(), t, name="other vertices"),
              core.Mesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64), name="empty"),
              core.Mesh(v, t, transform=prim.translate_scale((3, 0, 0), (0.5, 0.5, 0.5)), name="again")]
    return core.Scene(meshes, [core.Material()], [], core.Camera.look_at((0, -5, 0), (0, 0, 0), width=8, height=8))


@pytest.mark.parametrize("weighting", ["area", "angle", "uniform", "inverse_area"])
def test_instances_share_object_space_normals_to_the_bit(weighting, monkeypatch):
    from core import geometry as geometry_module
    calls = []
    real = geometry_module.face_cross
    monkeypatch.setattr(geometry_module, "face_cross", lambda vt, t: calls.append(len(t)) or real(vt, t))
    scene = _instanced_scene()
    shared = SceneGeometry(scene, weighting)
    # a, mirrored, normals, again: one mesh's bytes; negative zeros, other vertices and empty differ.
    assert len(calls) == 4, calls
    monkeypatch.setattr(geometry_module, "SAME_MESH_CANDIDATES", 0)       # nothing kept: each mesh its own
    calls.clear()
    alone = SceneGeometry(scene, weighting)
    assert len(calls) == 7
    for name in ("positions", "triangles", "face_normal", "corner_normal", "valid", "bounds"):
        a, b = getattr(shared, name), getattr(alone, name)
        assert a.dtype == b.dtype and np.array_equal(a.view(np.uint8), b.view(np.uint8)), name


def test_meshes_without_instances_keep_nothing_more():
    # The shared arrays live only while an instance is still to come: no extra peak without instances.
    import tracemalloc

    from core import geometry as geometry_module
    from core import primitives as prim
    meshes = [core.Mesh(*prim.uv_sphere(1.0, 40 + 8 * i, 20 + 4 * i), name=f"s{i}") for i in range(4)]
    scene = core.Scene(meshes, [core.Material()], [], core.Camera.look_at((0, -5, 0), (0, 0, 0), width=8, height=8))

    def peak():
        gc.collect()
        tracemalloc.start()
        try:
            SceneGeometry(scene)
            return tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()

    with_sharing = peak()
    old = geometry_module.SAME_MESH_CANDIDATES
    try:
        geometry_module.SAME_MESH_CANDIDATES = 0
        without = peak()
    finally:
        geometry_module.SAME_MESH_CANDIDATES = old
    assert with_sharing <= without * 1.01 + 4096, (with_sharing, without)
    same = geometry_module._SameMeshes("area", meshes)
    for m in meshes:
        same.normals(m, np.ascontiguousarray(m.vertices.T), True)
        assert same.known == {}


def test_a_host_programs_own_embree_is_the_one_called(fresh, monkeypatch):
    """Where the process's global symbol scope defines Embree's functions (a host program linked
    with an Embree of its own, as Debian's Blender 4.3 for Cycles), embreex's calls bind there
    (ELF's rules), so the direct path must call that one too: calling the copy beside embreex on
    the host Embree's device crashed.  Simulated with the embreex.libs copy as the host's."""
    geometry = SceneGeometry(_scene("spheres"))
    rays = _rays(np.random.default_rng(4), 2000)
    reference = _answers(raytrace.EmbreeScene(geometry, fill="embreex"), *rays)
    handle = embree_build._open_loaded(embree_build._library_path(raytrace._EMBREEX[0]))
    monkeypatch.setattr(embree_build, "_global_scope", lambda: handle)
    scene = raytrace.EmbreeScene(geometry, fill="numpy")
    assert embree_build._LIB.path.startswith("the process's global scope")
    _assert_same(_answers(scene, *rays), reference)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="ELF's global scope")
def test_without_a_host_embree_the_copy_beside_embreex_is_called(fresh):
    """Python loads embreex's modules (and the Embree beside them) RTLD_LOCAL: in a plain
    interpreter the global scope has no rtc* functions, and the direct path opens embreex.libs."""
    geometry = SceneGeometry(_scene("spheres"))
    raytrace.EmbreeScene(geometry, fill="numpy")
    assert embree_build._global_scope() is None
    assert "embreex.libs" in embree_build._LIB.path
