"""The environment's fast paths give what the plain paths give, to the bit.

- core.environment.bilinear (one gather per corner, sums per channel in
  place) against a slow per-point reference of the same formula;
- materials whose environment specular term is 0 (core.shading's
  _no_specular_light) are left out of the lookups, and the image is the
  one the lookups would have made;
- the background's blocks of camera rays on any number of threads, and its float32 lookup
  (core.envmap.background) within a few units in the last place of the float64 one.
"""

import threading

import numpy as np
import pytest
from scenes import camera

import core
from core import environment as lat_long
from core import envmap, shading


def slow_bilinear(image, u, v):
    """The bilinear lookup point by point (the module docstring's wrap and clamp), float64."""
    h, w = image.shape[:2]
    out = np.empty((image.shape[2], len(u)))
    for i in range(len(u)):                 # the slow reference: a loop over points
        x, y = u[i] * w - 0.5, (1.0 - v[i]) * h - 0.5
        x0, y0 = np.floor(x), np.floor(y)
        fx, fy = x - x0, y - y0
        c0 = int(x0) % w
        c1 = (c0 + 1) % w
        r0, r1 = min(max(int(y0), 0), h - 1), min(max(int(y0) + 1, 0), h - 1)
        out[:, i] = image[r0, c0] * ((1.0 - fx) * (1.0 - fy))
        out[:, i] += image[r0, c1] * (fx * (1.0 - fy))
        out[:, i] += image[r1, c0] * ((1.0 - fx) * fy)
        out[:, i] += image[r1, c1] * (fx * fy)
    return out


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_bilinear_equals_the_point_by_point_formula_to_the_bit(dtype):
    rng = np.random.default_rng(4)
    image = rng.uniform(0.0, 5.0, (7, 12, 3)).astype(dtype)
    u = np.concatenate([rng.random(300), [0.0, 1.0, 0.5 / 12, 1 - 1e-12, 0.999]])    # the seam and texel centres
    v = np.concatenate([rng.random(300), [0.0, 1.0, 1.0, 0.0, 0.5]])                  # the poles
    got = lat_long.bilinear(image, u, v)
    want = slow_bilinear(image.astype(np.float64), u, v)
    assert got.shape == (3, len(u)) and got.dtype == np.float64
    np.testing.assert_array_equal(got, want)


def sky(h=32, w=64):
    d = lat_long.texel_directions(h, w)
    return np.stack([0.2 + d[2].clip(0) * 2.0, 0.3 + 0.5 * np.abs(d[0]), 0.1 + 0.3 * (d[1] > 0)], axis=-1)


def scene_of(specular, model_field=None):
    mats = [core.Material("lit", diffuse=(0.5, 0.4, 0.3), specular=(0.5, 0.5, 0.5), shininess=40),
            core.Material("dull", diffuse=(0.2, 0.5, 0.3), specular=specular, shininess=20, **(model_field or {}))]
    v, t = core.primitives.uv_sphere(0.8, 24, 12)
    a = core.Mesh(v, t, transform=core.primitives.translate_scale((-0.9, 0.0, 0.0)), material_ids=0, name="a")
    b = core.Mesh(v, t, transform=core.primitives.translate_scale((0.9, 0.0, 0.0)), material_ids=1, name="b")
    return core.Scene([a, b], mats, [core.PointLight((2, -3, 3), intensity=20)],
                      camera((0.0, -4.0, 1.0), (0.0, 0.0, 0.0), 64, 40),
                      environment=core.Environment(image=sky()), ambient_source="environment")


@pytest.mark.parametrize("model", ["phong", "blinn_phong", "cook_torrance"])
@pytest.mark.parametrize("mode", ["phong", "gouraud"])
def test_materials_without_an_environment_specular_term_skip_the_lookups(monkeypatch, model, mode):
    scene = scene_of((0.0, 0.0, 0.0))
    looked_up = []
    real = envmap.environment_specular

    def counting(model_, params, normals, *args, **kwargs):
        looked_up.append(normals.shape[1])
        return real(model_, params, normals, *args, **kwargs)

    monkeypatch.setattr(envmap, "environment_specular", counting)
    fast = core.render(scene, lighting=model, shading=mode)
    skipped = sum(looked_up)
    looked_up.clear()
    monkeypatch.setattr(shading, "_no_specular_light", lambda model_, material: False)
    full = core.render(scene, lighting=model, shading=mode)
    assert sum(looked_up) > skipped > 0          # the dull ball's points are no longer looked up
    np.testing.assert_array_equal(fast.color, full.color)


@pytest.mark.parametrize("fields, skips", [
    ({}, True),
    ({"specular_grazing": (0.0, 0.0, 0.0), "f0": (0.0, 0.0, 0.0)}, True),
    ({"specular_grazing": (0.5, 0.5, 0.5)}, False),          # Fresnel on environment light: not 0
    ({"specular_ct": (0.2, 0.2, 0.2)}, False),               # Cook-Torrance's own weight
])
def test_which_materials_have_no_environment_specular_term(fields, skips):
    mat = scene_of((0.0, 0.0, 0.0), fields).materials[1]
    models = ["cook_torrance"] if "specular_ct" in fields else ["phong", "blinn_phong"]
    for model in models:
        assert shading._no_specular_light(model, mat) == skips
    assert not shading._no_specular_light("phong", scene_of((0.0, 0.0, 0.1)).materials[1])


def test_the_background_is_the_same_on_any_number_of_threads(monkeypatch):
    monkeypatch.setattr(shading, "SAMPLES_PER_CHUNK", 256)      # several blocks of background rays
    scene = scene_of((0.5, 0.5, 0.5))
    one = core.render(scene, threads=1)
    two = core.render(scene, threads=2)
    assert (one.triangle < 0).sum() > 4 * 256
    np.testing.assert_array_equal(one.color, two.color)
    d = core.visibility.camera_ray_directions(one_pass_surface(scene), np.flatnonzero(one.triangle.reshape(-1) < 0))
    shown = one.color.reshape(-1, 3)[one.triangle.reshape(-1) < 0]
    np.testing.assert_array_equal(shown, envmap.background(scene.environment, d).T)
    np.testing.assert_allclose(shown, scene.environment.radiance(d).T, rtol=1e-6, atol=0)


@pytest.mark.parametrize("rotation", [0.0, 71.0])
def test_the_float32_background_is_the_float64_lookup_to_a_few_ulp(rotation):
    rng = np.random.default_rng(8)
    env = core.Environment(image=sky(9, 14) * rng.uniform(0.5, 2.0, (9, 14, 3)), strength=1.7, rotation_deg=rotation)
    d = rng.normal(size=(3, 4000))
    d = np.concatenate([d, [[0, 0, 1, -1, 1, 1e-9], [0, 0, 0, 0, 0, -1e-9], [1, -1, 1e-9, 1e-9, 0, 0]]], axis=1)
    d /= np.linalg.norm(d, axis=0)                 # the poles and the seam (y = -0 and +0 behind x < 0)
    got = envmap.background(env, d)
    want = env.radiance(d)
    assert got.dtype == np.float32 and got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=4 * np.finfo(np.float32).eps, atol=0)


def one_pass_surface(scene):
    r = core.Renderer(scene, threads=1)
    return r.surface().camera


def _grids(env, model, levels):
    """The grid rows of each level (None: the map itself)."""
    h = env.image.shape[0]
    return [envmap._grid_rows(h, model, envmap.level_parameter(model, lv), "beckmann")[0] for lv in levels]


def test_a_pair_map_holds_its_two_levels_on_the_finer_grid():
    """Same grid: both halves are the levels' own maps, to the bit.  A finer grid: the lower level
    convolved at its nodes, which its own coarser map's bilinear lookup approaches (to its
    interpolation error).  The map itself above: the lower level read at the texel centres."""
    env = core.Environment(image=sky(64, 128) + 0.5)
    model = "blinn_phong"
    rows = _grids(env, model, range(0, 81))
    same = next(lv for lv in range(80) if rows[lv] is not None and rows[lv] == rows[lv + 1])
    finer = next(lv for lv in range(80) if rows[lv] is not None and rows[lv + 1] is not None
                 and rows[lv + 1] > rows[lv])
    mirror = next(lv for lv in range(80) if rows[lv] is not None and rows[lv + 1] is None)
    own = {lv: envmap._compute(env, envmap._level_key(env, model, "beckmann", lv)) for lv in
           (same, same + 1, finer, finer + 1, mirror, mirror + 1)}
    pair = envmap._pair_map(env, model, "beckmann", same)
    np.testing.assert_array_equal(pair[..., :4], own[same][0])
    np.testing.assert_array_equal(pair[..., 4:], own[same + 1][0])
    pair = envmap._pair_map(env, model, "beckmann", finer)
    np.testing.assert_array_equal(pair[..., 4:], own[finer + 1][0])
    r = rows[finer + 1]
    v, u = np.meshgrid(1.0 - np.arange(r + 1) / r, (np.arange(2 * r) + 0.5) / (2 * r), indexing="ij")
    coarse = envmap._bilinear_records(own[finer][0], own[finer][1], own[finer][2], u.reshape(-1), v.reshape(-1))
    nodes = pair[:r + 1, 1:2 * r + 1, :3].reshape(-1, 3)
    np.testing.assert_allclose(nodes, coarse, rtol=2e-2)
    assert np.abs(nodes - coarse).max() > 1e-6 * np.abs(coarse).max()       # convolved anew, not resampled
    pair = envmap._pair_map(env, model, "beckmann", mirror)
    np.testing.assert_array_equal(pair[..., 4:], own[mirror + 1][0])
    h, w = env.image.shape[:2]
    v, u = np.meshgrid(1.0 - (np.arange(h) + 0.5) / h, (np.arange(w) + 0.5) / w, indexing="ij")
    want = envmap._bilinear_records(own[mirror][0], own[mirror][1], own[mirror][2], u.reshape(-1), v.reshape(-1))
    np.testing.assert_allclose(pair[1:h + 1, 1:w + 1, :3].reshape(-1, 3), want, rtol=1e-6)


@pytest.mark.parametrize("model", ["phong", "cook_torrance"])
def test_the_pair_lookup_is_the_trilinear_formula_point_by_point(model):
    env = core.Environment(image=sky(32, 64) * 3.0, strength=0.8, rotation_deg=20.0)
    rng = np.random.default_rng(5)
    d = rng.normal(size=(3, 400))
    d /= np.linalg.norm(d, axis=0)
    top = envmap._MAX_LEVEL[model]
    t = rng.uniform(0.0, top, 400)
    t[:3] = [0.0, top, top - 0.5]
    got = envmap.prefiltered_radiance(env, model, t, d)
    want = np.empty_like(got)
    u_all, v_all = lat_long.direction_to_equirectangular(lat_long.rotate_z(d, env.rotation_deg))
    for i in range(d.shape[1]):               # the slow reference: a loop over points
        lo = int(np.floor(t[i]))
        f = t[i] - lo
        pair = envmap._pair_map(env, model, "beckmann", lo).astype(np.float64)
        a, b = envmap._arena(env)[1].where[envmap._pair_key(model, "beckmann", lo)][3:]
        x, y = u_all[i] * (pair.shape[1] - 2) + 0.5, (1 - v_all[i]) * a + b
        c, r = int(np.floor(x)), int(np.floor(y))
        fx, fy = x - c, y - r
        corners = (pair[r, c] * (1 - fx) * (1 - fy) + pair[r, c + 1] * fx * (1 - fy)
                   + pair[r + 1, c] * (1 - fx) * fy + pair[r + 1, c + 1] * fx * fy)
        want[:, i] = ((1 - f) * corners[:3] + f * corners[4:7]) * env.strength
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())


def test_threads_share_the_pre_filtering_and_compute_each_map_once(monkeypatch):
    """Three threads asking for the same ladder at once compute it about once between them (a
    level at the seam of two threads' runs may be convolved twice), and see the same light."""
    convolved = []
    real = envmap._level_on

    def counting(*args):
        convolved.append(args[3])
        return real(*args)

    monkeypatch.setattr(envmap, "_level_on", counting)
    env = core.Environment(image=sky(64, 128) * 2.0)
    rng = np.random.default_rng(9)
    d = rng.normal(size=(3, 3000))
    d /= np.linalg.norm(d, axis=0)
    t = rng.uniform(10.0, 40.0, 3000)
    envmap.clear_cache()
    alone = envmap.prefiltered_radiance(env, "blinn_phong", t, d)
    computed_alone, convolved_alone = envmap.cache_info()["misses"], len(convolved)
    envmap.clear_cache()
    convolved.clear()
    results = [None] * 3

    def look(i):
        results[i] = envmap.prefiltered_radiance(env, "blinn_phong", t, d)
    workers = [threading.Thread(target=look, args=(i,)) for i in range(3)]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    assert envmap.cache_info()["misses"] == computed_alone > 10
    assert convolved_alone <= len(convolved) <= convolved_alone + 8     # every thread alone: 3 x
    for got in results:
        np.testing.assert_array_equal(got, alone)


def corner_loop(pairs, table, lo, frac, u, v, out):
    """The pair lookup's sum as a loop over corners, levels and channels (16 NumPy calls a channel: the
    lookup before its products were taken a channel at a time): the same indices and weights as
    core.envmap._lookup_block, the products added one by one in the order corner, level."""
    offset, stride, width, a, b = (np.take(t, lo) for t in table)
    x = u * width + 0.5
    y = (1 - v) * a + b
    c0, r0 = np.floor(x), np.floor(y)
    fx, fy = x - c0, y - r0
    first = r0.astype(np.intp) * stride + c0.astype(np.intp) + offset
    index = np.stack([first, first + 1, first + stride, first + stride + 1])
    gx, gy = 1 - fx, 1 - fy
    upper = np.stack([gx * gy, fx * gy, gx * fy, fx * fy])
    weights = np.stack([upper * (1 - frac), upper * frac])
    corners = np.take(pairs, index).view(np.float32).reshape(4, len(u), 8)
    for ch in range(3):
        out[ch] = corners[0, :, ch] * weights[0, 0]
        for k in range(4):
            for half in range(2):
                if k or half:
                    out[ch] += corners[k, :, 4 * half + ch] * weights[half, k]
    return out


@pytest.mark.parametrize("rows", [4, 8, 9])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_the_rows_are_summed_in_order_for_any_number_of_points(rows, dtype):
    """core.envmap._sum_rows against the rows added one by one, for 1 to 40 points and a block's 2^15
    (np.add.reduce alone sums a single column pairwise: 8 or 9 float32 rows of one point differ)."""
    rng = np.random.default_rng(15)
    for n in [1] * 100 + [*range(2, 41), 1 << 15]:        # one point a hundred times: it may add up alike
        terms = (rng.random((rows, n)) * 10 - 5).astype(dtype)
        want = terms[0].copy()
        for row in terms[1:]:
            want += row
        np.testing.assert_array_equal(envmap._sum_rows(terms, np.empty(n, dtype=dtype)), want, err_msg=f"{n} points")
        out = np.full((2, 2 * n), np.nan, dtype=dtype)          # a strided row, as the lookups' outputs are
        envmap._sum_rows(terms, out[1, ::2])
        np.testing.assert_array_equal(out[1, ::2], want, err_msg=f"{n} points, strided")


@pytest.mark.parametrize("n", [1, 3, 3000])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_the_pair_lookups_sums_are_the_corner_loops_to_the_bit(dtype, n):
    env = core.Environment(image=sky(32, 64) * 3.0, rotation_deg=20.0)
    rng = np.random.default_rng(11)
    d = rng.normal(size=(3, n))
    d /= np.linalg.norm(d, axis=0)
    t = rng.uniform(0.0, 40.0, n).astype(dtype)
    lo = np.floor(t).astype(np.intp)
    frac = (t - np.floor(t)).astype(dtype)
    pairs, table = envmap._pair_ladder(env, "blinn_phong", "beckmann", int(lo.min()), int(lo.max()), dtype)
    u, v = (np.asarray(c, dtype=dtype) for c in lat_long.direction_to_equirectangular(d))
    wide = np.full((3, 2 * n), np.nan, dtype=dtype)
    got = envmap._lookup_block(pairs, table, lo, frac, u, v, wide[:, ::2])   # a strided out, as in blocks
    want = corner_loop(pairs, table, lo, frac, u, v, np.empty((3, n), dtype=dtype))
    assert got.dtype == dtype
    np.testing.assert_array_equal(got, want)
    assert np.isnan(wide[:, 1::2]).all()                # only its own columns written


@pytest.mark.parametrize("model", ["blinn_phong", "cook_torrance"])
def test_the_specular_light_does_not_depend_on_the_lookup_block(monkeypatch, model):
    """environment_specular in blocks of 2^15 points (shading's blocks) and of 1000: the same bits."""
    env = core.Environment(image=sky(32, 64) * 3.0, rotation_deg=-35.0)
    rng = np.random.default_rng(12)
    k = 5000
    nn = rng.normal(size=(3, k)).astype(np.float32)
    nn /= np.linalg.norm(nn, axis=0)
    vv = rng.normal(size=(3, k)).astype(np.float32)
    vv /= np.linalg.norm(vv, axis=0)
    vv *= np.where(np.sum(nn * vv, axis=0) < 0, -1, 1).astype(np.float32)       # in front
    params = core.lighting.SurfaceParams(
        np.full((3, 1), 0.1, np.float32), np.full((3, 1), 0.5, np.float32), np.full((3, 1), 0.5, np.float32),
        rng.uniform(1, 3000, k).astype(np.float32), rng.uniform(0.02, 0.8, k).astype(np.float32),
        np.full((3, 1), 0.04, np.float32), count=k)
    whole = envmap.environment_specular(model, params, nn, vv, env)
    monkeypatch.setattr(envmap, "LOOKUP_BLOCK", 1000)
    blocks = envmap.environment_specular(model, params, nn, vv, env)
    assert np.all(whole > 0)
    np.testing.assert_array_equal(whole, blocks)


@pytest.mark.parametrize("n", [1, 5000])
@pytest.mark.parametrize("rotation", [0.0, 71.0])
def test_the_background_sums_its_corners_as_the_corner_loop_to_the_bit(rotation, n):
    """core.envmap.background against its formula written corner by corner (float32 weights and sums)."""
    env = core.Environment(image=sky(32, 64) * 3.0, strength=0.7, rotation_deg=rotation)
    rng = np.random.default_rng(13)
    d = rng.normal(size=(3, n))
    d /= np.linalg.norm(d, axis=0)
    records, (offset, _rows, cols, a, b) = envmap._ensure(env, ["mirror"],
                                                          lambda arena: (arena.records, arena.where["mirror"]))
    u, v = lat_long.direction_to_equirectangular(lat_long.rotate_z(d, rotation))
    x, y = u * (cols - 2) + 0.5, (1.0 - v) * a + b
    c0, r0 = np.floor(x), np.floor(y)
    fx, fy = (x - c0).astype(np.float32), (y - r0).astype(np.float32)
    first = r0.astype(np.intp) * cols + c0.astype(np.intp) + offset
    corners = np.take(records, np.stack([first, first + 1, first + cols, first + cols + 1]))
    corners = corners.view(np.float32).reshape(4, -1, 4)
    gy, fy = (1 - fy) * np.float32(0.7), fy * np.float32(0.7)
    weights = ((1 - fx) * gy, fx * gy, (1 - fx) * fy, fx * fy)
    want = np.empty((3, d.shape[1]), dtype=np.float32)
    for ch in range(3):
        want[ch] = corners[0, :, ch] * weights[0]
        for k in range(1, 4):
            want[ch] += corners[k, :, ch] * weights[k]
    got = envmap.background(env, d)
    assert got.dtype == np.float32
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("n", [1, 4000])
def test_the_float32_irradiance_is_its_polynomial_written_out_to_the_bit(n):
    """core.envmap.irradiance (nine products a channel, one reduction) against the polynomial term by term."""
    env = core.Environment(image=sky(32, 64) * 3.0, rotation_deg=33.0)
    rng = np.random.default_rng(14)
    nn = rng.normal(size=(3, n)).astype(np.float32)
    nn /= np.linalg.norm(nn, axis=0)
    f = (env.sh_coefficients() * (lat_long.SH_BAND_FACTORS * lat_long.SH_NORMALISATION)[:, None]).astype(np.float32)
    x, y, z = lat_long.rotate_z(nn, 33.0)
    want = np.stack([f[0, c] + f[1, c] * y + f[2, c] * z + f[3, c] * x + f[4, c] * (x * y) + f[5, c] * (y * z)
                     + f[6, c] * (3 * z * z - 1) + f[7, c] * (x * z) + f[8, c] * (x * x - y * y) for c in range(3)])
    got = envmap.irradiance(env, nn)
    assert got.dtype == np.float32 and (got > 0).any()
    np.testing.assert_array_equal(got, np.maximum(want, 0).astype(np.float32))    # (NumPy 2: computed in float64)
    np.testing.assert_allclose(got, env.irradiance(nn.astype(np.float64)), rtol=1e-5, atol=1e-6)
