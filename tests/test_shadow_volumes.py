"""Stencil shadow volumes (slides 64 to 78) against a slow, obviously-right reference.

The reference asks, for every visible sample, whether the segment from the
sample to the light crosses any triangle (Moeller-Trumbore over all
triangles in float64, NumPy, no acceleration).  The sample is moved 1e-6 of
the scene size off its surface to the side the light is on, which is where
the shadow volumes take their count too (see core/shadows/volume.py).

Every agreement figure is over the covered samples only (the background is
lit by every technique and would inflate it).
"""

import numpy as np
import pytest
from scenes import camera as standard_camera
from scenes import mesh

import core
from core import primitives as prim
from core import raster
from core.explain import volume_pictures as vp
from core.render import Renderer
from core.shadows import raytrace, reach, volume
from core.shadows import silhouette as sil
from core.shadows.silhouette import ShadowVolumeWarning

AGREEMENT = 0.998       # the bar: shadow volumes equal ray-traced shadows on 99.8% of the pixels
W, H = 160, 120


# --------------------------------------------------------------------------
# the slow reference
# --------------------------------------------------------------------------

def reference_occluded(geometry, light, points, normals, offset=1e-6, pairs=1 << 21):
    """(K,) bool: is the segment from each point to the light blocked by any triangle?

    points, normals : (K, 3); the point moves ``offset * scale`` along the
    normal turned to the light.  Directional lights: a segment 10 scene
    sizes long against the light's direction.  Moeller-Trumbore, float64,
    every sample against every triangle (in chunks of ``pairs``): the kernel of
    the ray tracer's NumPy twin, ``raytrace.segments_blocked``, which
    test_shadows_raytrace.py holds to exact agreement with Embree; here it runs
    on the unrounded float64 geometry.
    """
    tri = geometry.positions[geometry.triangles[geometry.valid]]
    if light.kind == "directional":
        dirs = np.broadcast_to(-np.asarray(light.direction), points.shape).copy()
        length = np.full(len(points), 10 * geometry.scale)
    else:
        to = np.asarray(light.position) - points
        length = np.linalg.norm(to, axis=1)
        dirs = to / np.maximum(length, 1e-300)[:, None]
    eps = offset * geometry.scale
    side = np.where(np.einsum("ij,ij->i", normals, dirs) < 0, -1.0, 1.0)
    origin = points + normals * (side * eps)[:, None]
    length = length - eps
    return raytrace.segments_blocked(tri, origin, dirs, length, pairs)


class Case:
    """A scene's passes and its reference, computed once; stencil counts per mode on demand."""

    def __init__(self, scene, supersampling=1):
        self.scene = scene
        self.r = Renderer(scene, supersampling=supersampling)
        self.surf, self.g = self.r.surface(), self.r.base_geometry
        self.lit = np.stack([~reference_occluded(self.g, lt, self.surf.position.T, self.surf.normal_geo.T)
                             for lt in scene.lights]).reshape(len(scene.lights), -1)

    def counts(self, mode="auto"):
        return volume.stencil_counts(self.scene, self.g, self.surf, {"volume_mode": mode})

    def check(self, counts, bar=AGREEMENT, final=False):
        """Assert the agreement on all samples and, separately, on the reference's shadowed ones.

        final: compare S as the renderer composes it (zero where the light is
        behind the visible side, ``reach``) rather than the bare stencil test.
        """
        if final:
            seen = reach(self.scene, self.surf)
            ok = (seen & (counts.count == 0)) == (seen & self.lit)
        else:
            ok = (counts.count == 0) == self.lit
        print(f"agreement {ok.mean(axis=1)}, mismatches {(~ok).sum(axis=1)} of {ok.shape[1]} samples")
        for i, light in enumerate(self.scene.lights):
            shadowed = ~self.lit[i]
            assert shadowed.sum() > 100, f"{light.name}: the test scene should have shadows"
            assert ok[i].mean() >= bar, f"{light.name}: agreement {ok[i].mean():.5f}"
            # 99% of the shadowed samples too, so that a missing shadow cannot hide among lit pixels.
            assert ok[i][shadowed].mean() >= 0.99, f"{light.name}: in shadow {ok[i][shadowed].mean():.5f}"
        return ok.mean(axis=1)


# --------------------------------------------------------------------------
# scenes
# --------------------------------------------------------------------------

MATS = [core.Material("grey")]


def ground():
    """A closed thin slab whose top is the plane z = 0."""
    return mesh("box", (0, 0, -0.1), name="ground", size=(12, 12, 0.2))


def closed_scene(lights, camera=None, extra=()):
    meshes = [ground(),
              mesh("uv_sphere", (-1.2, 0.4, 0.75), name="sphere", radius=0.7, segments=20, rings=10),
              mesh("box", (1.3, 0.9, 0.45), name="box", size=(0.9, 0.9, 0.9)),
              mesh("torus", (0.4, -1.0, 0.32), name="torus", major=0.55, minor=0.22, segments=24, sides=12),
              *extra]
    cam = camera or standard_camera((4.5, -6.0, 3.6), (0, 0, 0.3), W, H)
    return core.Scene(meshes, MATS, lights, cam)


POINT = core.PointLight((2.0, -2.5, 3.5), name="point")
SPOT = core.SpotLight((-3.0, -2.0, 4.0), (0.6, 0.4, -0.7), cutoff_deg=60, name="spot")
SUN = core.DirectionalLight((0.35, 0.25, -1.0), name="sun")


# --------------------------------------------------------------------------
# adjacency and manifold analysis
# --------------------------------------------------------------------------

def test_edge_adjacency_matches_a_dictionary_of_edges():
    v, t = prim.icosphere(1.0, 1)
    t = t[np.random.default_rng(1).permutation(len(t))]
    adj = sil.edge_adjacency(t)
    faces = {}
    for f, (a, b, c) in enumerate(t.tolist()):          # slow reference: a Python dict of edges
        for u, w in ((a, b), (b, c), (c, a)):
            faces.setdefault((min(u, w), max(u, w)), []).append((f, 1 if u < w else -1))
    assert len(adj.edges) == len(faces) == 3 * len(t) // 2
    for e, (lo, hi) in enumerate(adj.edges.tolist()):
        assert adj.face_count[e] == len(faces[(lo, hi)]) == 2
        assert adj.winding_sum[e] == sum(s for _, s in faces[(lo, hi)]) == 0
    for f in range(len(t)):
        for k in range(3):
            lo, hi = adj.edges[adj.face_edge[f, k]]
            assert (f, adj.face_sign[f, k]) in faces[(lo, hi)]


def test_manifold_analysis_finds_each_defect():
    v, t = prim.box()
    assert sil.analyze(t).closed and sil.analyze(t).describe() == "closed 2-manifold"
    # A single quad: four open edges.
    _, pt = prim.plane(1.0, 1)
    rep = sil.analyze(pt)
    assert not rep.closed and len(rep.open_edges) == 4 and len(rep.nonmanifold_edges) == 0
    assert rep.describe() == "4 open (boundary) edges"
    # One box face flipped: the three edges of that triangle have inconsistent winding.
    flipped = t.copy()
    flipped[3] = flipped[3, ::-1]
    rep = sil.analyze(flipped)
    assert not rep.closed and len(rep.inconsistent_edges) == 3 and len(rep.open_edges) == 0
    # Three fins sharing one edge: that edge has three faces.
    fins = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    rep = sil.analyze(fins)
    assert rep.nonmanifold_edges.tolist() == [[0, 1]] and len(rep.open_edges) == 6


def test_weld_closes_a_box_with_split_vertices():
    v, t = prim.box()
    split_v = v[t.reshape(-1)]                           # 36 vertices, one per corner: every edge open
    split_t = np.arange(36).reshape(12, 3)
    assert len(sil.analyze(split_t).open_edges) == 36
    welded = sil.weld(split_v, split_t)
    assert sil.analyze(welded).closed
    assert np.all(split_v[welded] == split_v[split_t])   # welding never moves a corner


def test_silhouette_of_a_box_seen_from_a_corner_is_a_hexagon_facing_out():
    v, t = prim.box()
    light = core.DirectionalLight((-1.0, -1.0, -1.0))
    adj = sil.edge_adjacency(t)
    for casters in ("front", "back"):
        edges, mult = sil.silhouette_edges(v, t, adj, light, casters)
        assert len(edges) == 6 and np.all(mult == 1)
        # A closed loop: every vertex starts one edge and ends one.
        assert sorted(edges[:, 0].tolist()) == sorted(edges[:, 1].tolist())
        # Quad (v, u, u + d): its normal points away from the box centre (the origin).
        d = np.asarray(light.direction)
        pu, pv = v[edges[:, 0]], v[edges[:, 1]]
        n = np.cross(pu - pv, (pu + d) - pv)
        assert np.all(np.einsum("ij,ij->i", n, (pu + pv) / 2) > 0)
    two, mult2 = sil.silhouette_edges(v, t, adj, light, "two_sided")
    assert len(two) == 6 and np.all(mult2 == 2)


# --------------------------------------------------------------------------
# small pieces of the pass
# --------------------------------------------------------------------------

@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
def test_depth_threshold_moves_along_the_view_axis(projection):
    cam = core.Camera.look_at((0, 0, 0), (0, 0, -1), up=(0, 1, 0), projection=projection, near=0.5, far=40,
                              width=8, height=8)
    depth = np.array([0.7, 3.0, 25.0])
    pts = np.stack([np.zeros(3), np.zeros(3), -depth, np.ones(3)], axis=1) @ cam.clip_from_world.T
    z = pts[:, 2] / pts[:, 3]
    moved = volume.depth_threshold(z, cam, 0.2)
    pts2 = np.stack([np.zeros(3), np.zeros(3), -(depth - 0.2), np.ones(3)], axis=1) @ cam.clip_from_world.T
    np.testing.assert_allclose(moved, pts2[:, 2] / pts2[:, 3], rtol=0, atol=1e-12)
    np.testing.assert_allclose(volume.depth_threshold(z, cam, 0.0), z, rtol=0, atol=1e-12)


def test_near_rectangle_hits():
    cam = core.Camera.look_at((0, 0, 0), (0, 0, -1), up=(0, 1, 0), near=0.1, far=10, width=8, height=8)
    m = cam.clip_from_world

    def clip(tri):
        return (np.c_[np.asarray(tri, float), np.ones(3)] @ m.T)[None]

    assert volume.near_rectangle_hits(clip([[0, -1, 0.5], [0, 1, 0.5], [0, 0, -2]]))[0]           # through it
    assert not volume.near_rectangle_hits(clip([[5, 5, 0.5], [6, 5, -0.5], [5, 6, -0.5]]))[0]    # beside it
    assert not volume.near_rectangle_hits(clip([[-1, -1, -1], [1, -1, -1], [0, 1, -1]]))[0]      # beyond it


# --------------------------------------------------------------------------
# agreement with the reference
# --------------------------------------------------------------------------

@pytest.mark.parametrize("light", [POINT, SPOT, SUN], ids=["point", "spot", "directional"])
def test_z_pass_and_z_fail_agree_with_the_reference(light):
    case = Case(closed_scene([light]))
    assert not case.counts("auto").z_fail.any(), "the camera was meant to be outside every volume"
    for mode in ("z_pass", "z_fail"):
        case.check(case.counts(mode))


@pytest.mark.parametrize("light", [core.PointLight((0.3, 0.2, 6.0), name="above"),
                                   core.DirectionalLight((0.05, 0.03, -1.0), name="noon")],
                         ids=["point", "directional"])
def test_camera_inside_a_shadow_volume_z_fail_right_z_pass_wrong(light):
    blocker = mesh("uv_sphere", (0.0, 0.0, 2.4), name="blocker", radius=1.0, segments=24, rings=12)
    # The camera sits under the blocker, in its shadow, looking at the other objects' shadows.
    cam = core.Camera.look_at((0.1, -0.1, 0.9), (2.0, 2.5, 0.0), fov_deg=70, width=W, height=H, near=0.05, far=50)
    scene = core.Scene([ground(), blocker, mesh("box", (1.6, 1.8, 0.4), name="box", size=(0.8, 0.8, 0.8)),
                        mesh("torus", (2.6, 1.0, 0.25), name="torus", major=0.4, minor=0.15, segments=20, sides=10)],
                       MATS, [light], cam)
    names = [m.name for m in scene.meshes]
    case = Case(scene)
    case.check(case.counts("z_fail"))
    z_pass = (case.counts("z_pass").count == 0) == case.lit
    assert z_pass.mean() < 0.9, "z-pass starts counting inside the volume (slide 73) and must be wrong"
    auto = case.counts("auto")
    assert auto.z_fail[0, names.index("blocker")], "auto must pick z-fail for the volume holding the camera"
    assert not auto.z_fail[0, names.index("torus")]
    case.check(auto)


@pytest.mark.parametrize("straddles", ["volume_wall", "object_edge_on", "near_cap"])
def test_near_plane_rectangle_half_inside(straddles):
    # The near-plane rectangle (about 0.15 x 0.12 here) straddles a volume's side wall, or
    # the surface of an object whose volume holds its inside, while its centre is outside:
    # the rays of part of the screen start inside, so z-pass is wrong there and auto must
    # see it although the centre test alone would not.
    sun = core.DirectionalLight((0.0, 0.0, -1.0), name="noon")
    blocker = mesh("box", (0.0, 0.0, 2.5), name="blocker", size=(2.0, 2.0, 1.0))
    if straddles == "volume_wall":
        eye, look = (1.02, 0.0, 1.0), -0.4       # the blocker's volume wall is the plane x = 1
    elif straddles == "object_edge_on":
        eye, look = (1.02, 0.0, 2.5), -0.4       # beside the face x = 1, which a volume wall passes along
    else:
        # Beside the face x = -1, which faces this sun: a near cap, and no volume wall near.
        sun = core.DirectionalLight((0.3, 0.0, -1.0), name="slant")
        eye, look = (-1.02, 0.0, 2.5), 0.4
    cam = core.Camera.look_at(eye, (eye[0] + look, 6.0, 0.0), fov_deg=70, width=W, height=H, near=0.1, far=50)
    scene = core.Scene([ground(), blocker, mesh("box", (-0.5, 4.0, 0.4), name="box", size=(0.8, 0.8, 0.8))],
                       MATS, [sun], cam)
    centre = volume._near_centre(cam.clip_from_world)
    assert abs(centre[0]) > 1.0
    case = Case(scene)
    assert ((case.counts("z_pass").count == 0) == case.lit).mean() < 0.99, "z-pass should be wrong here"
    auto = case.counts("auto")
    assert auto.z_fail[0, 1]
    case.check(auto)


@pytest.mark.parametrize("light", [POINT, SUN], ids=["point", "directional"])
def test_orthographic_camera(light):
    cam = core.Camera.look_at((3.0, -4.0, 6.0), (0, 0, 0.3), projection="orthographic", ortho_height=7.0,
                              width=W, height=H, near=0.1, far=100)
    case = Case(closed_scene([light], cam))
    for mode in ("z_pass", "z_fail", "auto"):
        case.check(case.counts(mode))


def test_orthographic_camera_inside_the_volume_counts_the_far_end():
    # Top-down orthographic view under a floating blocker lit from above: every camera ray
    # starts inside the blocker's volume and ends at infinity inside it (the far cap cannot
    # be drawn there, so z-fail adds the count at the end of the rays).
    light = core.PointLight((0.0, 0.0, 8.0))
    blocker = mesh("uv_sphere", (0.0, 0.0, 5.0), name="blocker", radius=0.8, segments=16, rings=8)
    cam = core.Camera.look_at((0.0, 0.3, 4.0), (0.0, 0.3, 0.0), up=(0, 1, 0), projection="orthographic",
                              ortho_height=6.0, width=120, height=120, near=0.1, far=50)
    case = Case(core.Scene([ground(), blocker, mesh("box", (1.5, 1.0, 0.5), size=(1, 1, 1))], MATS, [light], cam))
    case.check(case.counts("z_fail"))
    auto = case.counts("auto")
    assert auto.z_fail[0, 1]
    case.check(auto)


def test_sun_straight_down_with_a_level_camera():
    # Extrusion direction perpendicular to the view axis: the point at infinity lies on
    # the camera plane (clip w = 0).
    cam = core.Camera.look_at((0.0, -7.0, 0.8), (0.0, 0.0, 0.6), fov_deg=60, width=W, height=H)
    case = Case(closed_scene([core.DirectionalLight((0.0, 0.0, -1.0))], cam))
    for mode in ("z_pass", "z_fail"):
        case.check(case.counts(mode))


def test_multiple_lights_each_get_their_own_term():
    case = Case(closed_scene([POINT, SUN, SPOT]))
    counts = case.counts()
    case.check(counts)
    s = counts.count == 0
    assert (s[0] != s[1]).mean() > 0.03 and (s[1] != s[2]).mean() > 0.03


def test_render_uses_the_volumes_and_matches_the_reference_with_supersampling():
    w, h = 96, 72
    scene = closed_scene([POINT, SUN], standard_camera((4.5, -6.0, 3.6), (0, 0, 0.3), w, h))
    result = core.render(scene, shadows="shadow_volume", supersampling=2)
    r = Renderer(scene, supersampling=2)
    surf, g = r.surface(), r.base_geometry
    ref = np.stack([~reference_occluded(g, lt, surf.position.T, surf.normal_geo.T) for lt in scene.lights])
    ref &= reach(scene, surf)
    # Result.shadow holds the sample at sub-position (1, 1) of each pixel.
    s = 2
    full = np.ones((2, surf.width * surf.height))
    full[:, surf.index] = ref
    picked = full.reshape(2, h, s, w, s)[:, :, s // 2, :, s // 2]
    covered = result.alpha > 0
    assert result.shadow.shape == (2, h, w)
    agree = (result.shadow[:, covered] == picked[:, covered]).mean(axis=1)
    assert np.all(agree >= AGREEMENT), agree


def test_agrees_with_the_ray_traced_shadows():
    from core.shadows import raytrace
    if not raytrace.has_embree():
        pytest.skip(raytrace.embree_unavailable_reason())
    scene = closed_scene([POINT, SPOT, SUN])
    sv = core.render(scene, shadows="shadow_volume")
    rt = core.render(scene, shadows="raytraced")
    covered = sv.alpha > 0
    agree = (sv.shadow[:, covered] == rt.shadow[:, covered]).mean(axis=1)
    assert np.all(agree >= AGREEMENT), agree


# --------------------------------------------------------------------------
# meshes that are not closed 2-manifolds, and odd lights
# --------------------------------------------------------------------------

def _open_quad():
    return mesh("plane", (0.6, -0.4, 1.6), (1.4, 1.0, 1.0), name="sheet")


def _fins():
    v = np.array([[0, 0, 0], [0, 0, 1], [0.8, 0, 0.5], [-0.5, 0.7, 0.5], [-0.5, -0.7, 0.5]], dtype=float)
    t = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    return core.Mesh(v, t, transform=prim.translate_scale((0.8, -0.2, 0.9)), name="fins")


def _flipped_box():
    v, t = prim.box((0.8, 0.6, 0.5))
    t = t.copy()
    t[2] = t[2, ::-1]
    return core.Mesh(v, t, transform=prim.translate_scale((0.5, 0.3, 1.5)), name="flipped")


@pytest.mark.parametrize("make, problem", [(_open_quad, "4 open"), (_fins, "more than two faces"),
                                           (_flipped_box, "inconsistent winding")],
                         ids=["open", "three_faces", "winding"])
def test_non_manifold_mesh_warns_and_still_casts_exactly(make, problem):
    bad = make()
    scene = closed_scene([POINT, SUN], extra=[bad])
    with pytest.warns(ShadowVolumeWarning, match=rf"mesh '{bad.name}' is not a closed 2-manifold \(.*{problem}"):
        r = Renderer(scene)
        counts = volume.stencil_counts(scene, r.base_geometry, r.surface(), {"volume_mode": "z_fail"})
    assert counts.warnings and bad.name in counts.warnings[0]
    surf, g = r.surface(), r.base_geometry
    case = Case.__new__(Case)
    case.scene, case.r, case.surf, case.g = scene, r, surf, g
    case.lit = np.stack([~reference_occluded(g, lt, surf.position.T, surf.normal_geo.T) for lt in scene.lights])
    case.check(counts)
    with pytest.warns(ShadowVolumeWarning):
        case.check(case.counts("z_pass"))
    # Through the renderer too: a warning, no crash, a defined result.
    with pytest.warns(ShadowVolumeWarning):
        res = core.render(scene, shadows="shadow_volume")
    assert set(np.unique(res.shadow)) <= {0.0, 1.0}


def test_empty_scene_and_no_lights():
    cam = core.Camera.look_at((0, -5, 2), (0, 0, 0), width=32, height=24)
    empty = core.render(core.Scene([], MATS, [POINT], cam), shadows="shadow_volume")
    assert empty.shadow.shape == (1, 24, 32) and np.all(empty.shadow == 1)
    dark = core.render(core.Scene([ground()], MATS, [], cam), shadows="shadow_volume")
    assert dark.shadow.shape == (0, 24, 32)
    # Geometry but nothing on screen: the counts are empty, not an error.
    away = core.Camera.look_at((0, -5, 2), (0, -10, 2), width=32, height=24)
    r = Renderer(core.Scene([ground()], MATS, [POINT], away))
    c = volume.stencil_counts(r.scene, r.base_geometry, r.surface())
    assert c.count.shape == (1, 0)


def test_light_inside_a_closed_object():
    lamp = mesh("box", (0.5, 0.5, 2.0), name="lamp", size=(0.6, 0.6, 0.6))
    light = core.PointLight((0.55, 0.45, 2.05), name="inside")
    case = Case(closed_scene([light, SUN], extra=[lamp]))
    counts = case.counts()
    case.check(counts)
    # Seen from outside, the ground is all in the lamp's shadow.
    on_ground = case.g.mesh_id[case.surf.tri] == 0
    assert np.all(counts.count[0, on_ground] != 0)
    assert counts.z_fail[0, 4], "the camera is inside the lamp's volume (everything outside the lamp)"


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_light_exactly_on_a_surface_is_defined():
    # The first light sits on the top face of the box (z = 0.9): that face's plane contains
    # it; the second one on a corner of the box, a vertex of six faces.
    light = core.PointLight((1.3, 0.9, 0.9), name="on_top")
    corner = core.PointLight((1.75, 1.35, 0.9), name="on_corner")
    scene = closed_scene([light, corner])
    case = Case(scene)
    counts = case.counts()
    # Faces whose plane holds the light are edge-on to it: lit or not is a matter of
    # rounding there (and reach zeroes them), so compare S as the renderer composes it.
    case.check(counts, final=True)
    # The box casts with its faces turned away from the light: towards it, it has none left.
    for lt in scene.lights:
        vol = volume.light_volume(case.g, lt, case.surf.clip_from_world, case.surf.camera)
        assert sil.CASTERS[vol.casters[2]] == "back", lt.name
    res = core.render(scene, shadows="shadow_volume")
    assert np.all(np.isin(res.shadow, (0.0, 1.0)))


def test_light_behind_the_camera():
    cam = core.Camera.look_at((2.0, -3.0, 2.5), (0, 0, 0.3), fov_deg=45, width=W, height=H)
    light = core.PointLight((3.0, -4.5, 3.5), name="behind")
    case = Case(closed_scene([light], cam))
    case.check(case.counts())


# --------------------------------------------------------------------------
# cost: a volume face costs its pixels, not its bounding box
# --------------------------------------------------------------------------

def test_a_huge_volume_face_costs_its_pixel_area():
    # A triangle just in front of the camera, lit from behind the camera: its prism
    # holds every camera ray, and its far cap at infinity fills the whole screen.
    w, h = 320, 240
    cam = core.Camera.look_at((0, 0, 0), (0, 0, -1), up=(0, 1, 0), fov_deg=60, width=w, height=h, near=0.1)
    tri = core.Mesh(np.array([[-8.0, -8.0, -1.0], [8.0, -8.0, -1.0], [0.0, 10.0, -1.0]]), np.array([[0, 1, 2]]),
                    name="veil")
    light = core.PointLight((0.0, 0.0, 1.0))
    r = Renderer(core.Scene([tri], MATS, [light], cam))
    vol = volume.light_volume(r.base_geometry, light, cam.clip_from_world, cam, "z_fail")
    far = vol.kind == volume.FAR_CAP
    assert far.sum() == 1                              # an open sheet: one caster, turned to the light
    # Its corners project far outside the screen: its clipped screen bounding box is the
    # guard band, GUARD_BAND^2 = 64 times the screen.
    ndc = vol.clip[far][0, :, :2] / vol.clip[far][0, :, 3:]
    assert np.all(np.abs(ndc).max(axis=1) > 2)
    pixels = np.zeros(w * h, dtype=np.int64)
    n = 0
    for frag in raster.fragments(vol.clip[far][:1], w, h, clip_far=False):
        np.add.at(pixels, frag.pixel, 1)
        n += len(frag.pixel)
    assert n == w * h and np.all(pixels == 1)          # each pixel exactly once, nothing more
    # And the count is right: the whole screen sees the lit veil; its far cap (+1) and its
    # near cap on it (-1, in front of nothing but counted in z-fail) cancel everywhere.
    with pytest.warns(ShadowVolumeWarning, match="'veil'"):
        c = volume.stencil_counts(r.scene, r.base_geometry, r.surface(), {"volume_mode": "z_fail"})
    assert r.surface().count == w * h and np.all(c.count == 0)


# --------------------------------------------------------------------------
# options, progress, pictures
# --------------------------------------------------------------------------

def test_options_are_validated_and_progress_is_reported():
    scene = closed_scene([POINT, SUN])
    r = Renderer(scene)
    with pytest.raises(ValueError, match="volume_mode.*z_pass, z_fail, auto.*'zfail'"):
        volume.stencil_counts(scene, r.base_geometry, r.surface(), {"volume_mode": "zfail"})
    with pytest.raises(ValueError, match="depth_epsilon"):
        volume.stencil_counts(scene, r.base_geometry, r.surface(), {"depth_epsilon": -1})
    seen = []
    volume.stencil_counts(scene, r.base_geometry, r.surface(), {"resolution": 512},   # others' keys are ignored
                          progress=lambda f, msg: seen.append((f, msg)))
    assert [f for f, _ in seen] == [0.0, 0.5, 1.0] and "sun" in seen[1][1]

    def cancel(fraction, message):
        raise core.Cancelled()

    with pytest.raises(core.Cancelled):
        core.render(scene, shadows="shadow_volume", progress=cancel)


def test_pictures():
    scene = closed_scene([POINT, SUN])
    r = Renderer(scene)
    base = r.render(shadows="shadow_volume")
    heat = vp.stencil_heatmap(scene, 0, renderer=r)
    assert heat.shape == (H, W, 3) and heat.dtype == np.float32 and np.all(np.isfinite(heat))
    count, _ = vp.stencil_count(scene, "sun", renderer=r)
    surf = r.surface()
    reached = np.zeros(W * H, dtype=bool)
    reached[surf.index] = r.shadow_state().reach()[1]
    covered = base.alpha.reshape(-1) > 0
    # The picture shows the very counts the renderer used: S = 1 exactly where reached and 0.
    assert np.array_equal((base.shadow[1].reshape(-1) == 1)[covered], (reached & (count.reshape(-1) == 0))[covered])
    assert vp.stencil_heatmap(scene, 0, renderer=r, legend=True).shape[1] > W
    over = vp.volume_overlay(scene, 0, renderer=r, result=base)
    assert over.shape == (H, W, 3) and np.all(np.isfinite(over))
    changed = np.abs(over - base.color).max(axis=2) > 1e-3
    assert 0.01 < changed.mean() < 0.9              # the volumes cover part of the picture
    sil_img = vp.silhouette_overlay(scene, 1, renderer=r, result=base)
    drawn = np.all(np.isclose(sil_img, vp.SILHOUETTE_COLOR), axis=2)
    assert drawn.sum() > 100
    with pytest.raises(ValueError, match="light: no light named 'moon'"):
        vp.stencil_heatmap(scene, "moon", renderer=r)
