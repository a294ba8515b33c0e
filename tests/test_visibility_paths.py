"""The camera pass's two ways to find each sample's triangle: the rasterizer's z-buffer and one Embree ray
per sample (``visibility="raster"`` / ``"embree"``, :func:`core.visibility.camera_pass`).

Both feed the same reconstruction (the triangle planes), so a sample whose triangle is the same in both
has the same barycentrics, position, depth and shading to the bit; they may pick another triangle only on
shared edges (fill rule against Embree's watertight float32 test), at silhouettes, on depth ties and
within float32 rounding of the near and far planes.  The tests bound those samples to a small fraction
and check everything else is equal, on scenes that clip at the near plane, orthographic cameras,
supersampling, back faces and a mirrored camera.
"""

import numpy as np
import pytest
import scenes

import core
from core import primitives as prim
from core.render import Renderer, SceneCache
from core.scene import SceneError
from core.shadows import raytrace
from core.texture import Texture

pytestmark = [pytest.mark.skipif(not raytrace.has_embree(), reason="embreex is not installed"),
              pytest.mark.filterwarnings("ignore::UserWarning")]     # open meshes in the volume test

LIGHTS = [core.PointLight((2.5, -2.0, 4.0), intensity=20, name="key"),
          core.DirectionalLight((-0.3, 0.5, -0.8), intensity=0.6, name="sun")]


def _scene(camera, meshes=None):
    meshes = meshes or [scenes.ground(8.0, 6), scenes.box(1.0, (-0.9, 0.2, 0.5)),
                        scenes.sphere(0.5, (0.9, -0.3, 0.6), segments=24, rings=12)]
    return core.Scene(meshes, [core.Material("grey", diffuse=(0.6, 0.6, 0.6), shininess=30)], LIGHTS, camera,
                      ambient=(0.05, 0.05, 0.05))


def _ortho(eye, target, w, h):
    return core.Camera.look_at(eye, target, projection="orthographic", ortho_height=4.0, width=w, height=h,
                               near=0.0, far=50.0)


CASES = {
    "perspective": lambda: _scene(scenes.camera((4.0, -5.0, 3.5), (0.0, 0.0, 0.4), 96, 72)),
    # The near plane cuts the ground, the box and the sphere (the eye is 0.3 from the sphere's surface).
    "near plane": lambda: _scene(scenes.camera((1.2, -1.0, 0.9), (0.0, 0.6, 0.3), 96, 72, near=0.35)),
    "orthographic": lambda: _scene(_ortho((3.0, -4.0, 3.0), (0.0, 0.0, 0.3), 96, 72)),
    # From below the ground: its back faces.  (The box floats: its bottom on the ground would tie in
    # depth with it, which each path breaks its own way.)
    "back faces": lambda: _scene(scenes.camera((0.5, -4.0, -2.5), (0.0, 0.0, 0.3), 96, 72),
                                 [scenes.ground(8.0, 6), scenes.box(1.0, (-0.9, 0.2, 0.7))]),
    "mirrored": lambda: _scene(core.Camera(
        scenes.camera((4.0, -5.0, 3.5), (0.0, 0.0, 0.4), 8, 8).world_from_camera @ np.diag([-1.0, 1, 1, 1]),
        width=96, height=72, fov_deg=45, near=0.1, far=100)),
}


def _pair(scene, supersampling=1, shadows="raytraced", **kw):
    cache = SceneCache()
    out = {}
    for vis in ("raster", "embree"):
        r = Renderer(scene, supersampling, cache=cache, visibility=vis, **kw)
        out[vis] = (r, r.render(lighting="blinn_phong", shading="phong", shadows=shadows))
    return out


def _tri_buffers(pair):
    return pair["raster"][0].surface().tri_buffer, pair["embree"][0].surface().tri_buffer


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_paths_pick_the_same_triangle_almost_everywhere_and_agree_to_the_bit_there(case):
    scene = CASES[case]()
    pair = _pair(scene)
    a, b = _tri_buffers(pair)
    covered = (a >= 0) | (b >= 0)
    assert covered.mean() > 0.3, "the case must see something"
    same = a == b
    assert same[covered].mean() >= 0.99, f"{case}: triangles agree on {same[covered].mean():.4f} of the covered samples"
    # Per sample, everything the reconstruction makes from the triangle is the same bits.
    sa, sb = pair["raster"][0].surface(), pair["embree"][0].surface()
    both = np.intersect1d(sa.index[np.isin(sa.index, np.flatnonzero(same))], sb.index)
    ia, ib = np.searchsorted(sa.index, both), np.searchsorted(sb.index, both)
    for name in ("bary", "position", "view_dir"):
        np.testing.assert_array_equal(getattr(sa, name)[:, ia], getattr(sb, name)[:, ib], err_msg=name)
    np.testing.assert_array_equal(sa.distance[ia], sb.distance[ib])
    np.testing.assert_array_equal(sa.back[ia], sb.back[ib])
    assert scene.camera.mirrored == (case == "mirrored")
    if case == "back faces":
        assert sa.back[ia].mean() > 0.3, "the ground is seen from below"
    # The images (1 sample per pixel: a pixel is its sample) equal where the triangle is.
    ra, rb = pair["raster"][1], pair["embree"][1]
    pix = same.reshape(ra.triangle.shape)
    if scene.camera.mirrored:
        pix = pix[:, ::-1]
    for name in ("color", "alpha", "depth", "normal", "triangle"):
        np.testing.assert_array_equal(getattr(ra, name)[pix], getattr(rb, name)[pix], err_msg=f"{case}: {name}")
    np.testing.assert_array_equal(ra.shadow[:, pix], rb.shadow[:, pix])


def test_the_near_plane_case_clips():
    scene = CASES["near plane"]()
    cam = scene.camera
    geometry = Renderer(scene).base_geometry
    depth = (geometry.positions - cam.eye) @ cam.forward
    corners = depth[geometry.triangles]
    cut = (corners.min(axis=1) < cam.near) & (corners.max(axis=1) > cam.near)
    sb = _pair(scene)["embree"][0].surface()
    assert np.isin(sb.tri, np.flatnonzero(cut)).mean() > 0.05, "samples on triangles the near plane cuts"
    # No sample in front of the near plane; the embree path's z-buffer within [-1, 1].
    along = (sb.position - cam.eye[:, None]).T @ cam.forward
    assert along.min() >= cam.near * (1 - 1e-12)
    z = sb.zbuffer[sb.index]
    assert z.min() >= -1 - 1e-9 and z.max() <= 1 + 1e-9


@pytest.mark.parametrize("case", ["perspective", "orthographic", "near plane"])
def test_the_cast_rays_z_buffer_is_the_rasterizers_depth_to_within_its_vertex_snapping(case):
    """z_ndc from the reconstructed depth against the rasterizer's depth planes of snapped corners."""
    pair = _pair(CASES[case]())
    sa, sb = pair["raster"][0].surface(), pair["embree"][0].surface()
    same = np.flatnonzero((sa.tri_buffer == sb.tri_buffer) & (sa.tri_buffer >= 0))
    za, zb = sa.zbuffer[same], sb.zbuffer[same]
    assert np.isfinite(zb).all()
    assert np.isinf(sb.zbuffer[sb.tri_buffer < 0]).all()
    # The shadow volumes' depth test uses this offset (core.shadows.volume.evaluation_offset); the two
    # z-buffers must agree far within it, as depths along the view axis.
    cam = sb.camera
    p = cam.clip_from_camera

    def view_depth(z):
        return p[2, 3] / (z + p[2, 2]) if cam.projection == "perspective" else (p[2, 3] - z) / p[2, 2]

    rows = np.searchsorted(sb.index, same)
    offset = core.shadows.volume.evaluation_offset(sb)[rows]
    gap = np.abs(view_depth(za) - view_depth(zb))
    cos = np.abs((sb.normal_geo[:, rows] * sb.view_dir[:, rows]).sum(axis=0))
    assert np.all(gap <= 0.5 * offset / np.maximum(cos, core.shadows.volume._MIN_COSINE)), gap.max()


def test_shadow_volumes_count_the_same_on_the_cast_rays_z_buffer():
    scene = CASES["perspective"]()
    pair = _pair(scene, shadows="shadow_volume")
    a, b = _tri_buffers(pair)
    same = (a == b).reshape(pair["raster"][1].triangle.shape)
    np.testing.assert_array_equal(pair["raster"][1].shadow[:, same], pair["embree"][1].shadow[:, same])


def test_supersampling_and_thread_counts():
    scene = CASES["perspective"]()
    pair = _pair(scene, supersampling=2)
    a, b = _tri_buffers(pair)
    assert (a == b)[(a >= 0) | (b >= 0)].mean() >= 0.99
    # A pixel whose four samples picked the same triangles is the same colour.
    s = 2
    h, w = scene.camera.height, scene.camera.width
    same = (a == b).reshape(h, s, w, s).all(axis=(1, 3))
    np.testing.assert_array_equal(pair["raster"][1].color[same], pair["embree"][1].color[same])
    ones = Renderer(scene, 2, visibility="embree", threads=1).render(shadows="raytraced")
    twos = Renderer(scene, 2, visibility="embree", threads=3).render(shadows="raytraced")
    for name in ("color", "alpha", "depth", "triangle", "normal", "shadow"):
        np.testing.assert_array_equal(getattr(ones, name), getattr(twos, name), err_msg=name)


def test_an_embree_scene_in_parts_finds_the_same_nearest_triangles(monkeypatch):
    scene = CASES["perspective"]()
    whole = Renderer(scene, visibility="embree").surface().tri_buffer
    monkeypatch.setattr(raytrace, "EMBREE_TRIANGLES_PER_SCENE", 97)
    monkeypatch.setattr(raytrace, "EMBREE_TRIANGLES_PER_GEOMETRY", 40)
    r = Renderer(scene, visibility="embree")
    parts = r.surface().tri_buffer
    assert len(r.cache.shadow_builds(r.base_geometry).embree.parts) > 3
    # Ties between parts (a shared edge hit at the same t) may go either way: the samples must be
    # few, and each sees a triangle at the same depth.
    assert (whole == parts).mean() > 0.999


def test_auto_casts_rays_only_where_the_render_traces_them():
    scene = CASES["perspective"]()
    for shadows, expect in (("raytraced", "embree"), ("shadow_map", "raster"), ("none", "raster")):
        got = Renderer(scene).render(shadows=shadows)
        want = Renderer(scene, visibility=expect).render(shadows=shadows)
        np.testing.assert_array_equal(got.triangle, want.triangle, err_msg=shadows)
        np.testing.assert_array_equal(got.color, want.color, err_msg=shadows)
    # The numpy backend traces no Embree rays: the camera pass rasterizes.
    opts = {"raytrace_backend": "numpy"}
    small = _scene(scenes.camera((4.0, -5.0, 3.5), (0.0, 0.0, 0.4), 24, 18),
                   [scenes.ground(8.0, 2), scenes.box(1.0, (-0.9, 0.2, 0.5))])
    got = Renderer(small, shadow_options=opts).render(shadows="raytraced")
    want = Renderer(small, shadow_options=opts, visibility="raster").render(shadows="raytraced")
    np.testing.assert_array_equal(got.color, want.color)
    # An Embree build for the camera pass is the one the shadows use: built once.
    r = Renderer(scene)
    r.render(shadows="raytraced")
    assert r.builds["embree"] == 1


def test_cut_outs_are_rasterized_whatever_the_setting():
    tex = Texture(np.dstack([np.full((4, 4, 3), 0.8), (np.indices((4, 4)).sum(axis=0) % 2).astype(float)]))
    v, t = prim.plane(2.0, 1)
    uv = (v[:, :2] + 1.0) / 2.0
    card = core.Mesh(v, t, uv=uv, transform=prim.translate_scale((0, 0, 0.8)), material_ids=1, name="card")
    scene = core.Scene([scenes.ground(8.0, 2), card],
                       [core.Material("ground"), core.Material("card", alpha_texture=tex)], LIGHTS,
                       scenes.camera((0.5, -3.0, 4.0), (0.0, 0.0, 0.5), 48, 36))
    a = Renderer(scene, visibility="raster").render(shadows="raytraced")
    b = Renderer(scene, visibility="embree").render(shadows="raytraced")
    on_card = a.triangle >= 8                          # the ground's 8 triangles come first
    assert on_card.mean() > 0.05 and (a.triangle[on_card.any(axis=1)] < 8).any(), "the card, and holes in it"
    for name in ("color", "triangle", "shadow"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_the_setting_is_checked_and_embree_without_embreex_says_what_to_do(monkeypatch):
    scene = CASES["perspective"]()
    with pytest.raises(SceneError, match=r"^visibility: must be one of auto, raster, embree; got 'rays'"):
        Renderer(scene, visibility="rays")
    with pytest.raises(SceneError, match=r"^visibility: must be one of"):
        core.render(scene, visibility=None)
    monkeypatch.setattr(raytrace, "has_embree", lambda: False)
    with pytest.raises(SceneError, match=r"^visibility='embree': .*install embreex .* or use visibility='raster'"):
        Renderer(scene, visibility="embree").render()
    # auto falls back to the rasterizer
    assert Renderer(scene).render(shadows="none").alpha.any()


def test_the_command_line_chooses_the_path(tmp_path, monkeypatch):
    from core.cli import main
    from core.scenefile import save_scene

    path = str(tmp_path / "scene.npz")
    save_scene(CASES["perspective"](), path)
    seen = []
    real = Renderer._camera_rays

    def spy(self, cutout, progress):
        rays, built = real(self, cutout, progress)
        seen.append((self.visibility, rays is not None))
        return rays, built

    monkeypatch.setattr(Renderer, "_camera_rays", spy)
    for vis in ("raster", "embree"):
        assert main(["render", path, "-o", str(tmp_path / f"{vis}.png"), "--shadows", "raytraced",
                     "--visibility", vis]) == 0
    assert seen == [("raster", False), ("embree", True)]
