"""Tests of core.texture: lookups against a slow per-sample reference, analytic
cases, UV derivatives against finite differences of the camera pass, normal maps, errors."""

import math

import numpy as np
import pytest

from core import Camera, Material, Mesh, Scene
from core.geometry import SceneGeometry
from core.image import has_oiio, read_image, srgb_decode, srgb_encode, write_image
from core.raster import clip_coordinates
from core.scene import SceneError
from core.texture import (
    Texture,
    perturb_normal,
    surface_ndc,
    surface_uv_derivatives,
    tangent_frames,
    uv_derivatives,
)
from core.visibility import camera_pass, triangle_planes

# --------------------------------------------------------------------------
# the slow, obviously-right reference: one sample at a time, plain Python
# --------------------------------------------------------------------------


def ref_wrap(i, n, wrap):
    """(index, inside) of integer texel index i on an axis of n texels."""
    if wrap == "repeat":
        return i % n, True
    if wrap == "extend":
        return min(max(i, 0), n - 1), True
    return min(max(i, 0), n - 1), 0 <= i < n


def ref_texel(level, x, y, wrap):
    h, w, c = level.shape
    xi, xin = ref_wrap(x, w, wrap)
    yi, yin = ref_wrap(y, h, wrap)
    if not (xin and yin):
        return np.zeros(c)
    return level[yi, xi].astype(np.float64)


def ref_bilinear(level, u, v, wrap):
    h, w, _ = level.shape
    s = u * w - 0.5
    t = (1.0 - v) * h - 0.5          # Blender: v = 0 is the bottom row, the last one stored
    x0, y0 = math.floor(s), math.floor(t)
    fx, fy = s - x0, t - y0
    return ((1 - fx) * (1 - fy) * ref_texel(level, x0, y0, wrap) + fx * (1 - fy) * ref_texel(level, x0 + 1, y0, wrap)
            + (1 - fx) * fy * ref_texel(level, x0, y0 + 1, wrap) + fx * fy * ref_texel(level, x0 + 1, y0 + 1, wrap))


def ref_closest(level, u, v, wrap):
    h, w, _ = level.shape
    return ref_texel(level, math.floor(u * w), math.floor((1.0 - v) * h), wrap)


def ref_halve(img):
    """Area-weighted box: output texel (j, i) averages the input over its footprint."""
    h, w, c = img.shape
    mh, mw = max(1, h // 2), max(1, w // 2)
    fh, fw = h / mh, w / mw
    out = np.zeros((mh, mw, c))
    for j in range(mh):
        for i in range(mw):
            total = np.zeros(c)
            for y in range(h):
                oy = max(0.0, min((j + 1) * fh, y + 1) - max(j * fh, y))
                for x in range(w):
                    ox = max(0.0, min((i + 1) * fw, x + 1) - max(i * fw, x))
                    total += img[y, x] * oy * ox
            out[j, i] = total / (fh * fw)
    return out


def ref_pyramid(texels):
    level = texels.astype(np.float64).copy()
    if level.shape[2] == 4:
        level[:, :, :3] *= level[:, :, 3:4]
    levels = [level]
    while levels[-1].shape[0] > 1 or levels[-1].shape[1] > 1:
        levels.append(ref_halve(levels[-1]))
    return levels


def ref_lod(dx, dy, w, h, levels):
    rho = max(math.hypot(dx[0] * w, dx[1] * h), math.hypot(dy[0] * w, dy[1] * h))
    lam = math.log2(rho) if rho > 0 else -math.inf
    return min(max(lam, 0.0), levels - 1)


def ref_unpremultiply(value):
    value = value.copy()
    if len(value) == 4:
        value[:3] = value[:3] / value[3] if value[3] > 0 else 0.0
    return value


_REF_PYRAMIDS = {}


def ref_sample(tex, u, v, dx=None, dy=None):
    if id(tex) not in _REF_PYRAMIDS:
        _REF_PYRAMIDS[id(tex)] = (tex, ref_pyramid(tex.texels))   # the texture is kept: ids stay unique
    pyr = _REF_PYRAMIDS[id(tex)][1]
    if tex.filter == "closest":
        out = ref_closest(pyr[0], u, v, tex.wrap)
    elif tex.filter == "bilinear" or dx is None:
        out = ref_bilinear(pyr[0], u, v, tex.wrap)
    else:
        lam = ref_lod(dx, dy, tex.width, tex.height, len(pyr))
        d = math.floor(lam)
        f = lam - d
        out = ref_bilinear(pyr[d], u, v, tex.wrap)
        if f > 0:
            out = (1 - f) * out + f * ref_bilinear(pyr[min(d + 1, len(pyr) - 1)], u, v, tex.wrap)
    return ref_unpremultiply(out)


def _random_texels(h, w, c, seed=0):
    rng = np.random.default_rng(seed)
    t = rng.random((h, w, c))
    if c == 4:
        t[..., 3] = rng.choice([0.0, 0.3, 1.0], size=(h, w))   # fully transparent texels too
    return t


def _uv(k, seed=1, lo=-1.5, hi=2.5):
    return np.random.default_rng(seed).uniform(lo, hi, size=(2, k))


# --------------------------------------------------------------------------
# against the reference
# --------------------------------------------------------------------------

@pytest.mark.parametrize("wrap", ["repeat", "extend", "clip"])
@pytest.mark.parametrize("channels", [1, 3, 4])
def test_bilinear_matches_loop_reference(wrap, channels):
    tex = Texture(_random_texels(5, 7, channels), colorspace="linear", wrap=wrap, filter="bilinear")
    uv = _uv(300)
    got = tex.sample(uv)
    assert got.shape == (channels, 300) and got.dtype == np.float32
    want = np.stack([ref_sample(tex, *uv[:, i]) for i in range(uv.shape[1])], axis=1)
    np.testing.assert_allclose(got, want, atol=2e-6)


@pytest.mark.parametrize("wrap", ["repeat", "extend", "clip"])
def test_closest_matches_loop_reference(wrap):
    tex = Texture(_random_texels(6, 5, 3), colorspace="linear", wrap=wrap, filter="closest")
    uv = _uv(300, seed=2)
    want = np.stack([ref_sample(tex, *uv[:, i]) for i in range(uv.shape[1])], axis=1)
    np.testing.assert_array_equal(tex.sample(uv), want.astype(np.float32))


@pytest.mark.parametrize("shape", [(5, 7), (6, 9), (8, 8), (1, 5), (3, 1)])
def test_mip_levels_match_area_weighted_box(shape):
    texels = _random_texels(*shape, 4, seed=3)
    tex = Texture(texels, colorspace="linear")
    got = tex.mip_levels()
    want = ref_pyramid(tex.texels)
    assert [g.shape for g in got] == [w.shape for w in want]
    assert len(got) == tex.level_count == 1 + int(math.floor(math.log2(max(shape))))
    for g, w in zip(got, want):
        np.testing.assert_allclose(g, w, atol=1e-6)
    assert got[-1].shape[:2] == (1, 1)
    # Area weighting keeps the (premultiplied) mean at every level, odd sizes included.
    np.testing.assert_allclose(got[-1][0, 0], want[0].reshape(-1, 4).mean(axis=0), atol=1e-6)


def test_pyramid_is_built_once_and_cached():
    tex = Texture(_random_texels(9, 4, 3), colorspace="linear")
    first, second = tex.mip_levels(), tex.mip_levels()
    assert all(np.shares_memory(a, b) for a, b in zip(first, second))
    tex.sample(_uv(10), np.ones((2, 10)), np.ones((2, 10)))
    assert np.shares_memory(tex.mip_levels()[2], first[2])


def test_level_of_detail_is_the_opengl_rho():
    tex = Texture(np.zeros((16, 64, 1)), colorspace="linear")      # 7 levels
    rng = np.random.default_rng(4)
    dx = rng.normal(size=(2, 200)) * 10.0 ** rng.uniform(-4, 1, size=200)
    dy = rng.normal(size=(2, 200)) * 10.0 ** rng.uniform(-4, 1, size=200)
    dx[:, 0] = dy[:, 0] = 0.0                                        # no footprint: level 0
    got = tex.level_of_detail(dx, dy)
    want = [ref_lod(dx[:, i], dy[:, i], 64, 16, 7) for i in range(200)]
    np.testing.assert_allclose(got, want, atol=1e-12)
    assert got[0] == 0.0 and got.max() == 6.0 and got.min() == 0.0
    # One texel of level 0 per pixel along x is lambda = 0; 4 texels along y is 2.
    np.testing.assert_allclose(tex.level_of_detail([[1 / 64], [0]], [[0], [4 / 16]]), [2.0])


@pytest.mark.parametrize("wrap", ["repeat", "clip"])
def test_trilinear_matches_loop_reference(wrap):
    tex = Texture(_random_texels(13, 10, 4, seed=5), colorspace="linear", wrap=wrap, filter="trilinear")
    rng = np.random.default_rng(6)
    k = 300
    uv = _uv(k, seed=7)
    scale = 10.0 ** rng.uniform(-3, 0.5, size=k)                    # lambda from 0 to the top level
    dx = rng.normal(size=(2, k)) * scale
    dy = rng.normal(size=(2, k)) * scale
    got = tex.sample(uv, dx, dy)
    want = np.stack([ref_sample(tex, *uv[:, i], dx[:, i], dy[:, i]) for i in range(k)], axis=1)
    np.testing.assert_allclose(got, want, atol=2e-5)
    lam = tex.level_of_detail(dx, dy)
    assert np.any((lam > 0) & (lam < 1)) and np.any(lam > 2) and np.any(lam == 0)


def test_trilinear_blends_the_two_nearest_levels():
    # 2 x 2 checker: level 0 is the checker, level 1 (1 x 1) is its mean 0.5.
    tex = Texture(np.array([[1.0, 0.0], [0.0, 1.0]]), colorspace="linear", filter="trilinear")
    uv = np.array([[0.25], [0.75]])                       # the centre of the top-left texel (1.0)
    for lam in (0.0, 0.25, 0.5, 1.0, 3.0):
        rho = 2.0 ** lam
        d = np.array([[rho / 2.0], [0.0]])                # rho texels of the 2-wide level 0 per pixel
        expected = 1.0 - min(lam, 1.0) * 0.5
        np.testing.assert_allclose(tex.sample(uv, d, np.zeros((2, 1))), [[expected]], atol=1e-6)
    # Without derivatives, trilinear is bilinear on level 0.
    np.testing.assert_allclose(tex.sample(uv), [[1.0]])


# --------------------------------------------------------------------------
# analytic checks
# --------------------------------------------------------------------------

@pytest.mark.parametrize("filter", ["closest", "bilinear", "trilinear"])
@pytest.mark.parametrize("wrap", ["repeat", "extend"])
def test_constant_texture_is_constant_at_every_level(filter, wrap):
    value = np.array([0.2, 0.5, 0.9, 0.4])
    tex = Texture(np.broadcast_to(value, (13, 22, 4)), colorspace="linear", wrap=wrap, filter=filter)
    for level in tex.mip_levels():
        np.testing.assert_allclose(level, np.broadcast_to(value * [0.4, 0.4, 0.4, 1.0], level.shape), atol=1e-6)
    rng = np.random.default_rng(8)
    d = rng.normal(size=(2, 500)) * 10.0 ** rng.uniform(-3, 1, size=500)
    got = tex.sample(_uv(500), d, d[::-1])
    np.testing.assert_allclose(got, np.broadcast_to(value[:, None], got.shape), atol=1e-6)


def test_linear_ramp_samples_exactly_linearly_under_bilinear():
    h, w = 12, 20
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    ramp = np.stack([0.03 * x + 0.01 * y, 0.5 - 0.02 * x + 0.04 * y], axis=2)
    ramp = np.concatenate([ramp, np.zeros((h, w, 1))], axis=2)
    tex = Texture(ramp, colorspace="linear", wrap="extend", filter="bilinear")
    rng = np.random.default_rng(9)
    # Between the outermost texel centres: u in [0.5/w, 1 - 0.5/w], likewise v.
    u = rng.uniform(0.5 / w, 1 - 0.5 / w, 400)
    v = rng.uniform(0.5 / h, 1 - 0.5 / h, 400)
    s, t = u * w - 0.5, (1 - v) * h - 0.5
    got = tex.sample(np.stack([u, v]))
    np.testing.assert_allclose(got[0], 0.03 * s + 0.01 * t, atol=2e-6)
    np.testing.assert_allclose(got[1], 0.5 - 0.02 * s + 0.04 * t, atol=2e-6)


def test_uv_origin_is_the_bottom_left_texel():
    img = np.zeros((4, 4, 3))
    img[3, 0] = [1.0, 0.0, 0.0]          # stored last row, first column: bottom-left
    img[0, 3] = [0.0, 0.0, 1.0]          # top-right
    tex = Texture(img, colorspace="linear", filter="closest")
    got = tex.sample(np.array([[0.1, 0.9], [0.1, 0.9]]))
    np.testing.assert_array_equal(got.T, [[1, 0, 0], [0, 0, 1]])


@pytest.mark.parametrize("filter", ["closest", "bilinear", "trilinear"])
def test_repeat_is_periodic(filter):
    tex = Texture(_random_texels(7, 9, 3, seed=10), colorspace="linear", wrap="repeat", filter=filter)
    uv = np.random.default_rng(11).uniform(0.01, 0.99, size=(2, 200))
    # Whole periods: only the rounding of u + n (an ulp of a number below 6) separates the two.
    d = np.full((2, 200), 0.03)
    base = tex.sample(uv, d, d)
    for shift in ((1.0, 0.0), (-2.0, 3.0), (5.0, -4.0)):
        moved = tex.sample(uv + np.array(shift)[:, None], d, d)
        np.testing.assert_allclose(moved, base, atol=1e-5)


def test_clip_is_transparent_black_outside_and_extend_the_edge():
    texels = _random_texels(6, 6, 4, seed=12)
    texels[..., 3] = 1.0
    clip = Texture(texels, colorspace="linear", wrap="clip", filter="bilinear")
    ext = Texture(texels, colorspace="linear", wrap="extend", filter="bilinear")
    rng = np.random.default_rng(13)
    # Beyond half a texel outside [0, 1]^2 every tap is outside.
    outside = np.concatenate([np.stack([rng.uniform(-3, -0.09, 50), rng.uniform(0, 1, 50)]),
                              np.stack([rng.uniform(0, 1, 50), rng.uniform(1.09, 4, 50)])], axis=1)
    np.testing.assert_array_equal(clip.sample(outside), 0.0)
    # Extend: left of the image the value is the left column's at that height.
    v = rng.uniform(0.1, 0.9, 50)
    left = ext.sample(np.stack([np.full(50, -2.0), v]))
    np.testing.assert_allclose(left, ext.sample(np.stack([np.full(50, 0.5 / 6), v])), atol=1e-6)
    # Clip fades over the border half texel: on the edge itself, alpha is one half.
    edge = clip.sample(np.array([[0.0], [0.5 / 6 + 2 / 6]]))
    np.testing.assert_allclose(edge[3], [0.5], atol=1e-6)
    np.testing.assert_allclose(edge[:3, 0], texels[3, 0, :3], atol=1e-6)   # straight colour kept


def test_transparent_texels_do_not_bleed_colour():
    img = np.zeros((1, 2, 4))
    img[0, 0] = [1.0, 0.0, 0.0, 1.0]     # opaque red
    img[0, 1] = [0.0, 1.0, 0.0, 0.0]     # transparent green
    tex = Texture(img, colorspace="linear", wrap="extend", filter="bilinear")
    got = tex.sample(np.array([[0.5], [0.5]]))          # half way between the texel centres
    np.testing.assert_allclose(got[:, 0], [1.0, 0.0, 0.0, 0.5], atol=1e-7)


def test_srgb_is_decoded_once_with_core_image():
    rng = np.random.default_rng(14)
    enc = rng.random((5, 6, 4))
    tex = Texture(enc, colorspace="sRGB")
    np.testing.assert_array_equal(tex.texels[..., :3], srgb_decode(enc[..., :3]).astype(np.float32))
    np.testing.assert_array_equal(tex.texels[..., 3], enc[..., 3].astype(np.float32))   # alpha is not decoded
    data = Texture(enc, colorspace="non-color")
    np.testing.assert_array_equal(data.texels, enc.astype(np.float32))
    bytes_ = (enc * 255).astype(np.uint8)
    np.testing.assert_array_equal(Texture(bytes_[..., :3], colorspace="sRGB").texels,
                                  srgb_decode(bytes_[..., :3] / 255.0).astype(np.float32))


@pytest.mark.skipif(not has_oiio(), reason="PNG reading without OpenImageIO is covered by core.image's tests")
def test_from_file_reads_colour_and_data(tmp_path):
    codes = np.arange(4 * 5 * 3).reshape(4, 5, 3) * 3 % 256        # stored 8-bit values
    path = str(tmp_path / "t.png")
    write_image(path, srgb_decode(codes / 255.0), alpha=np.linspace(0, 1, 20).reshape(4, 5))
    rgb, alpha = read_image(path)
    colour = Texture.from_file(path)
    assert colour.colorspace == "sRGB" and colour.channels == 4 and colour.name == "t.png"
    np.testing.assert_allclose(colour.texels[..., :3], rgb, atol=1e-7)
    np.testing.assert_allclose(colour.texels[..., 3], alpha, atol=1e-7)
    data = Texture.from_file(path, colorspace="non-color", wrap="clip", filter="closest")
    np.testing.assert_allclose(data.texels[..., :3], codes / 255.0, atol=2e-6)
    exr = str(tmp_path / "t.exr")
    lin = np.random.default_rng(15).random((3, 4, 3)) * 4.0
    write_image(exr, lin)
    hdr = Texture.from_file(exr)
    assert hdr.colorspace == "linear" and hdr.channels == 3
    np.testing.assert_allclose(hdr.texels, lin, rtol=1e-6)


def test_from_linear_keeps_the_texels_and_records_the_colorspace():
    lin = np.random.default_rng(19).random((3, 4, 4))
    tex = Texture.from_linear(lin, colorspace="sRGB", wrap="clip", filter="bilinear", name="saved")
    assert (tex.colorspace, tex.wrap, tex.filter, tex.name) == ("sRGB", "clip", "bilinear", "saved")
    np.testing.assert_array_equal(tex.texels, lin.astype(np.float32))
    with pytest.raises(SceneError, match="Texture 'saved'.colorspace"):
        Texture.from_linear(lin, colorspace="srgb", name="saved")


def test_srgb_encode_is_the_inverse_used_for_png_data():
    x = np.arange(256) / 255.0
    np.testing.assert_allclose(srgb_encode(srgb_decode(x.astype(np.float32))), x, atol=2e-6)


# --------------------------------------------------------------------------
# errors
# --------------------------------------------------------------------------

@pytest.mark.parametrize("image, kwargs, words", [
    (np.zeros((4, 4, 2)), {}, ["Texture 't'.image", "C = 1, 3 or 4", "(4, 4, 2)"]),
    (np.zeros((4,)), {}, ["Texture 't'.image", "(4,)"]),
    (np.zeros((0, 4, 3)), {}, ["Texture 't'.image", "empty"]),
    (np.zeros((4, 4, 3), dtype=np.int32), {}, ["Texture 't'.image", "int32", "uint8"]),
    (np.zeros((4, 4, 3), dtype=bool), {}, ["Texture 't'.image", "bool"]),
    (np.where(np.eye(3)[..., None] > 0, np.nan, 0.5) * np.ones((1, 1, 3)), {"colorspace": "linear"},
     ["Texture 't'.image", "NaN or inf", "(0, 0, 0)"]),
    (np.full((2, 2, 3), np.inf), {"colorspace": "linear"}, ["Texture 't'.image", "NaN or inf"]),
    (np.full((2, 2, 3), 1.5), {"colorspace": "sRGB"}, ["Texture 't'.image", "[0, 1]", "colorspace='linear'"]),
    (np.full((2, 2, 4), 0.5) * [1, 1, 1, 3], {"colorspace": "linear"}, ["Texture 't'.image", "alpha"]),
    (np.zeros((2, 2, 3)), {"colorspace": "Linear Rec.709"}, ["Texture 't'.colorspace", "'non-color'"]),
    (np.zeros((2, 2, 3)), {"wrap": "mirror"}, ["Texture 't'.wrap", "'clip'", "'mirror'"]),
    (np.zeros((2, 2, 3)), {"filter": "cubic"}, ["Texture 't'.filter", "'trilinear'"]),
])
def test_bad_textures_name_the_field(image, kwargs, words):
    with pytest.raises(SceneError) as info:
        Texture(image, name="t", **kwargs)
    for word in words:
        assert word in str(info.value)


def test_bad_sample_arguments_name_the_field():
    tex = Texture(np.zeros((2, 2, 3)), name="t")
    with pytest.raises(SceneError, match=r"sample: uv must have shape \(2, K\), got \(5, 2\)"):
        tex.sample(np.zeros((5, 2)))
    with pytest.raises(SceneError, match="uv holds NaN"):
        tex.sample(np.array([[0.5], [np.nan]]))
    with pytest.raises(SceneError, match=r"duv_dy must have shape \(2, 3\)"):
        tex.sample(np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 4)))


def test_from_file_errors(tmp_path):
    with pytest.raises(OSError, match="no such file"):
        Texture.from_file(str(tmp_path / "missing.png"))
    with pytest.raises(SceneError, match="colorspace"):
        Texture.from_file(str(tmp_path / "missing.png"), colorspace="raw")


# --------------------------------------------------------------------------
# UV derivatives from the camera pass
# --------------------------------------------------------------------------

def _plane_scene(projection, width=64, height=48):
    # A tilted quad, UVs a non-trivial affine map of the corners (tiled twice along u).
    vertices = np.array([[-1.0, -1.0, 0.0], [1.5, -1.0, 0.3], [1.5, 1.2, 0.9], [-1.0, 1.2, 0.6]])
    triangles = np.array([[0, 1, 2], [0, 2, 3]])
    corner_uv_v = np.array([[0.0, 0.0], [2.0, 0.2], [2.1, 1.0], [0.1, 0.8]])
    camera = Camera.look_at((0.4, -3.5, 2.5), (0.2, 0.1, 0.3), width=width, height=height, fov_deg=40.0,
                            projection=projection, ortho_height=3.5)
    scene = Scene([Mesh(vertices, triangles)], [Material()], [], camera)
    return scene, corner_uv_v[triangles]


def _uv_image(surface, corner_uv):
    """Per-sample UV, as an image with NaN off the mesh, and the triangle image."""
    uv = np.einsum("kc,kcj->jk", surface.bary.T, corner_uv[surface.tri])
    n = surface.width * surface.height
    img = np.full((2, n), np.nan)
    img[:, surface.index] = uv
    tri = np.full(n, -1)
    tri[surface.index] = surface.tri
    return img.reshape(2, surface.height, surface.width), tri.reshape(surface.height, surface.width)


@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
def test_uv_derivatives_match_finite_differences_of_neighbouring_pixels(projection):
    scene, corner_uv = _plane_scene(projection)
    geometry = SceneGeometry(scene)
    surface = camera_pass(geometry, scene.camera)
    duv_dx, duv_dy = surface_uv_derivatives(surface, geometry, corner_uv)
    img, tri = _uv_image(surface, corner_uv)
    h, w = tri.shape
    row, col = np.divmod(surface.index, w)
    inner = (col > 0) & (col < w - 1) & (row > 0) & (row < h - 1)
    r, c, k = row[inner], col[inner], np.flatnonzero(inner)
    same = ((tri[r, c - 1] == tri[r, c]) & (tri[r, c + 1] == tri[r, c])
            & (tri[r - 1, c] == tri[r, c]) & (tri[r + 1, c] == tri[r, c]))
    r, c, k = r[same], c[same], k[same]
    assert len(k) > 500
    fd_x = (img[:, r, c + 1] - img[:, r, c - 1]) / 2.0                 # central differences
    fd_y = (img[:, r + 1, c] - img[:, r - 1, c]) / 2.0
    scale = np.abs(duv_dx).max()
    # Central differences of a rational function: error O(h^2); exact for the affine orthographic case.
    tol = 1e-10 if projection == "orthographic" else 2e-3 * scale
    np.testing.assert_allclose(duv_dx[:, k], fd_x, atol=tol)
    np.testing.assert_allclose(duv_dy[:, k], fd_y, atol=tol)
    assert scale > 1e-3 and np.abs(duv_dy).max() > 1e-3


def test_uv_derivatives_are_the_exact_derivative_of_the_plane_functions():
    scene, corner_uv = _plane_scene("perspective")
    geometry = SceneGeometry(scene)
    cam = scene.camera
    clip = clip_coordinates(cam.clip_from_world, geometry.positions)
    planes, _ = triangle_planes(cam, clip, geometry.triangles, geometry.positions)
    rng = np.random.default_rng(16)
    ndc = rng.uniform(-0.5, 0.5, size=(2, 50))
    tri = rng.integers(0, 2, 50)

    def uv_at(x, y):
        g = planes[:, tri]
        e = g[0:3] * x + g[4:7] * y + g[8:11]
        b = e / e.sum(0)
        return np.einsum("ck,kcj->jk", b, corner_uv[tri]), b

    _, bary = uv_at(ndc[0], ndc[1])
    dx, dy = uv_derivatives(corner_uv, tri, planes, bary, ndc, cam.width, cam.height)
    step = 1e-4                                                        # in pixels
    hx, hy = step * 2.0 / cam.width, step * 2.0 / cam.height
    fd_x = (uv_at(ndc[0] + hx, ndc[1])[0] - uv_at(ndc[0] - hx, ndc[1])[0]) / (2 * step)
    fd_y = (uv_at(ndc[0], ndc[1] - hy)[0] - uv_at(ndc[0], ndc[1] + hy)[0]) / (2 * step)   # rows go down
    np.testing.assert_allclose(dx, fd_x, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(dy, fd_y, rtol=1e-6, atol=1e-12)
    assert surface_ndc(camera_pass(geometry, cam)).shape[0] == 2


# --------------------------------------------------------------------------
# normal maps
# --------------------------------------------------------------------------

def _plane_frames(flip_u=False):
    # The z = 0 plane, u along +x and v along +y (or u along -x: mirrored UVs).
    p = np.array([[[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 3.0, 0.0]]])
    uv = np.array([[[0.0, 0.0], [-1.0 if flip_u else 1.0, 0.0], [0.0, 1.0]]])
    n = np.broadcast_to([0.0, 0.0, 1.0], (1, 3, 3))
    return tangent_frames(p, uv, n)


def test_tangent_frames_follow_the_uv_parametrisation():
    t, sign = _plane_frames()
    np.testing.assert_allclose(t, np.broadcast_to([1.0, 0.0, 0.0], (1, 3, 3)), atol=1e-12)
    np.testing.assert_array_equal(sign, [[1.0, 1.0, 1.0]])
    t, sign = _plane_frames(flip_u=True)
    np.testing.assert_allclose(t, np.broadcast_to([-1.0, 0.0, 0.0], (1, 3, 3)), atol=1e-12)
    np.testing.assert_array_equal(sign, [[-1.0, -1.0, -1.0]])   # n x t = -y, but v runs along +y


def test_tangents_are_orthogonal_to_tilted_shading_normals():
    rng = np.random.default_rng(17)
    p = rng.normal(size=(20, 3, 3))
    uv = rng.random((20, 3, 2))
    n = rng.normal(size=(20, 3, 3))
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    uv[0] = [[0.5, 0.5]] * 3                                   # degenerate UVs: a fallback frame
    t, sign = tangent_frames(p, uv, n)
    np.testing.assert_allclose(np.linalg.norm(t, axis=2), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("fcj,fcj->fc", t, n), 0.0, atol=1e-12)
    assert set(np.unique(sign)) <= {-1.0, 1.0}


def test_flat_normal_map_leaves_the_normal_unchanged():
    rng = np.random.default_rng(18)
    n = rng.normal(size=(3, 40))
    n /= np.linalg.norm(n, axis=0)
    t = np.cross(n, rng.normal(size=(3, 40)), axis=0)
    t /= np.linalg.norm(t, axis=0)
    flat = np.full((3, 40), 0.5)
    flat[2] = 1.0
    for strength in (1.0, 0.3, 2.0):
        np.testing.assert_allclose(perturb_normal(n, t, np.ones(40), flat, strength), n, atol=1e-12)


@pytest.mark.parametrize("flip_u", [False, True])
def test_tilted_normal_map_tilts_by_its_angle(flip_u):
    t_corner, sign_corner = _plane_frames(flip_u)
    n = np.array([[0.0], [0.0], [1.0]])
    t, sign = t_corner[0, :1].T, sign_corner[0, :1]
    angle = np.radians(30.0)
    # Tilted towards +u: the texel (sin a, 0, cos a), encoded as rgb = (m + 1) / 2.
    towards_u = (np.array([[math.sin(angle)], [0.0], [math.cos(angle)]]) + 1.0) / 2.0
    got = perturb_normal(n, t, sign, towards_u)
    u_dir = -1.0 if flip_u else 1.0                          # +u is world -x on the mirrored plane
    np.testing.assert_allclose(got[:, 0], [u_dir * math.sin(angle), 0.0, math.cos(angle)], atol=1e-12)
    # Green is +Y (OpenGL): tilted towards +v, which is world +y in both cases.
    towards_v = (np.array([[0.0], [math.sin(angle)], [math.cos(angle)]]) + 1.0) / 2.0
    np.testing.assert_allclose(perturb_normal(n, t, sign, towards_v)[:, 0], [0.0, math.sin(angle), math.cos(angle)],
                               atol=1e-12)
    # Strength 0 is the unperturbed normal; strength 0.5 tilts part of the way.
    np.testing.assert_allclose(perturb_normal(n, t, sign, towards_u, 0.0), n, atol=1e-12)
    half = perturb_normal(n, t, sign, towards_u, 0.5)[:, 0]
    assert 0.0 < math.degrees(math.acos(half[2])) < 30.0


# --------------------------------------------------------------------------
# UV transforms (Blender's Mapping node)
# --------------------------------------------------------------------------

def test_uv_transform_maps_the_coordinates_and_their_derivatives():
    tex = Texture(_random_texels(16, 16, 3, seed=20), colorspace="linear", filter="trilinear")
    m = np.array([[2.0, 0.5, 0.1], [-0.3, 1.5, 0.25]])
    view = tex.with_uv_transform(m)
    uv = _uv(200, seed=21)
    d = np.random.default_rng(22).normal(size=(2, 200)) * 0.01
    mapped = m[:, :2] @ uv + m[:, 2:]
    np.testing.assert_array_equal(view.sample(uv, d, d[::-1]), tex.sample(mapped, m[:, :2] @ d, m[:, :2] @ d[::-1]))
    assert np.shares_memory(view.mip_levels()[1], tex.mip_levels()[1])       # one pyramid for both
    assert tex.uv_transform is None


def test_mapping_node_point_texture_and_rotation():
    from core.texture import uv_transform_from_mapping

    point = uv_transform_from_mapping((0.5, -0.25, 3.0), (0.0, 0.0, 0.3), (2.0, 3.0, 1.0), "POINT")
    c, s = math.cos(0.3), math.sin(0.3)
    np.testing.assert_allclose(point, [[2 * c, -3 * s, 0.5], [2 * s, 3 * c, -0.25]], atol=1e-12)
    inverse = uv_transform_from_mapping((0.5, -0.25, 3.0), (0.0, 0.0, 0.3), (2.0, 3.0, 1.0), "TEXTURE")
    uv = _uv(5)
    np.testing.assert_allclose(inverse[:, :2] @ (point[:, :2] @ uv + point[:, 2:]) + inverse[:, 2:], uv, atol=1e-12)
    vector = uv_transform_from_mapping((9.0, 9.0, 9.0), (0.0, 0.0, math.pi / 2), (1.0, 1.0, 1.0), "VECTOR")
    np.testing.assert_allclose(vector, [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0]], atol=1e-12)   # (u, v) -> (-v, u)
    with pytest.raises(SceneError, match="Mapping.vector_type"):
        uv_transform_from_mapping(vector_type="NORMAL")
    with pytest.raises(SceneError, match=r"Texture 't'.uv_transform: expected shape \(2, 3\)"):
        Texture(np.zeros((2, 2, 3)), name="t", uv_transform=np.eye(3))


def test_without_alpha_is_a_view_of_the_colour():
    rgba = np.random.default_rng(3).random((4, 5, 4))
    tex = Texture(rgba, colorspace="linear", wrap="clip", filter="closest", name="t").with_uv_transform(
        [[2.0, 0.0, 0.1], [0.0, 1.0, 0.0]])
    rgb = tex.without_alpha()
    assert rgb.channels == 3 and (rgb.wrap, rgb.filter, rgb.name) == ("clip", "closest", "t")
    np.testing.assert_array_equal(rgb.uv_transform, tex.uv_transform)
    np.testing.assert_array_equal(rgb.texels, tex.texels[..., :3])
    assert tex.without_alpha().texels is rgb.texels                 # made once per image
    uv = np.array([[0.1, 0.3, 0.45], [0.2, 0.5, 0.9]])
    np.testing.assert_allclose(rgb.sample(uv), Texture(rgba[..., :3], colorspace="linear", wrap="clip",
                                                       filter="closest").with_uv_transform(tex.uv_transform).sample(uv))
    grey = Texture(np.zeros((2, 2)), colorspace="non-color")
    assert grey.without_alpha() is grey


def test_partial_coverage_counts_the_texels_between_0_and_1():
    a = np.array([[0.0, 1.0], [0.5, 1.0 - 0.5 / 255]])
    rgba = np.concatenate([np.full((2, 2, 3), 0.3), a[..., None]], axis=2)
    assert Texture(rgba, colorspace="linear").partial_coverage() == 0.25       # 0.5 only; 1 - 0.5/255 is 1
    assert Texture(a, colorspace="non-color").partial_coverage() == 0.25
    assert Texture(np.full((2, 2, 3), 0.5), colorspace="linear").partial_coverage() == 1.0   # the grey of RGB
