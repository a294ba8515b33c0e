"""The frame's shortcuts compute the same bits as the work they skip.

A frame of a built scene skips what its case does not need: the specular
term where every point's alpha_sp is 0 (core.lighting.c_orig).  Each
shortcut is checked here against the work done in full.
"""

import numpy as np
import pytest

import core
from core import lighting


def _unit(rows):
    return (rows / np.linalg.norm(rows, axis=0)).astype(np.float32)


@pytest.mark.parametrize("model", ["phong", "blinn_phong"])
@pytest.mark.parametrize("lit_share", [0.95, 0.3])      # both of c_orig's branches (most lit, a subset)
def test_no_specular_term_is_the_computed_one_to_the_bit(monkeypatch, model, lit_share):
    rng = np.random.default_rng(7)
    n = 20_000
    points = rng.normal(size=(3, n)).astype(np.float32)
    normals = _unit(rng.normal(size=(3, n)))
    normals[:, :50] = -0.0                                # -0 cosines: the one place +0 could differ
    normals[0, :50] = 1.0
    view = _unit(rng.normal(size=(3, n)))
    lights = [core.PointLight((0.5, 0.2, 3.0), intensity=3.0), core.SpotLight((1.0, -2.0, 2.0), (0.0, 0.5, -1.0))]
    shadow = (rng.random((2, n)) < lit_share).astype(np.float32) * rng.random((2, n)).astype(np.float32)
    mats = [core.Material("a", diffuse=(0.7, 0.2, 0.1), specular=(0, 0, 0), shininess=1e6),
            core.Material("b", diffuse=(0.1, 0.5, 0.9), specular=(0, 0, 0), shininess=3.0)]
    params = lighting.SurfaceParams.from_materials(mats, rng.integers(0, 2, n), np.float32)
    assert params.specular.shape == (3, 1)                 # shared: the shortcut applies
    fast = lighting.c_orig(model, lights, (0.05, 0.05, 0.05), points, normals, view, params, shadow)
    monkeypatch.setattr(lighting, "_shared_zero", lambda a: False)
    full = lighting.c_orig(model, lights, (0.05, 0.05, 0.05), points, normals, view, params, shadow)
    assert np.array_equal(fast.view(np.uint32), full.view(np.uint32))
    assert np.any(fast > 0.05)


def test_the_specular_term_is_kept_where_any_point_has_one():
    params = lighting.SurfaceParams.from_materials(
        [core.Material("a", specular=(0, 0, 0)), core.Material("b", specular=(0.0, 0.1, 0.0))], np.array([0, 1]))
    assert not lighting._shared_zero(params.specular)
    assert lighting._shared_zero(np.zeros((3, 1))) and not lighting._shared_zero(np.zeros((3, 4)))


def _small_scene():
    from core import primitives
    sv, st = primitives.uv_sphere(0.5, 24, 12)
    gv, gt = primitives.plane(4, 4)
    meshes = [core.Mesh(sv, st, transform=primitives.translate_scale((0.0, 0.0, 0.5)), name="ball"),
              core.Mesh(gv, gt, name="ground", material_ids=1)]
    mats = [core.Material("ball", diffuse=(0.8, 0.3, 0.2)), core.Material("ground", diffuse=(0.5, 0.5, 0.5))]
    cam = core.Camera.look_at((2.5, -3.0, 2.0), (0.0, 0.0, 0.4), width=96, height=72)
    return core.Scene(meshes, mats, [core.PointLight((1.5, -1.0, 3.0), intensity=6.0)], cam)


@pytest.mark.parametrize("shading", ["phong", "gouraud", "flat"])
def test_shading_inputs_made_beside_the_shadows_are_the_same_and_made_once(shading):
    scene = _small_scene()
    one = core.Renderer(scene, threads=1).render(shading=shading, shadows="raytraced")
    r = core.Renderer(scene, threads=2)
    two = r.render(shading=shading, shadows="raytraced")
    for name in ("color", "normal", "shadow", "depth"):
        assert np.array_equal(getattr(one, name).view(np.uint8), getattr(two, name).view(np.uint8)), name
    assert r._view_builds["material params"] == 1
    r.render(shading=shading, shadows="shadow_map")             # the kept inputs serve another technique
    assert r._view_builds["material params"] == 1


def test_a_cancel_in_the_shadows_waits_for_the_shading_inputs_and_the_next_render_works():
    scene = _small_scene()
    calls = []

    def progress(fraction, message):
        calls.append(message)
        if message and message.startswith("Ray traced"):
            raise core.Cancelled()

    r = core.Renderer(scene, threads=2, progress=progress)
    with pytest.raises(core.Cancelled):
        r.render(shadows="raytraced")
    assert any(m and m.startswith("Ray traced") for m in calls)
    expected = core.Renderer(scene, threads=1).render(shadows="raytraced")
    again = core.Renderer(scene, threads=2, cache=r.cache).render(shadows="raytraced")
    assert np.array_equal(expected.color.view(np.uint8), again.color.view(np.uint8))


def test_large_renders_make_the_shading_inputs_after_the_shadows(monkeypatch):
    """Above EARLY_SHADING_MAX_SAMPLES the normals and parameters are not made beside the
    shadows (they would be alive through the shadow pass's peak), with the same image."""
    import sys
    render_module = sys.modules["core.render"]
    scene = _small_scene()
    r = core.Renderer(scene, threads=2)
    early = r._shading_inputs(r.geometry("area"), "phong", "area", "perspective")
    assert early is not None
    early.result()
    monkeypatch.setattr(render_module, "EARLY_SHADING_MAX_SAMPLES", r.surface().count - 1)
    r2 = core.Renderer(scene, threads=2)
    assert r2._shading_inputs(r2.geometry("area"), "phong", "area", "perspective") is None
    a = core.Renderer(scene, threads=1).render(shadows="raytraced")
    b = r2.render(shadows="raytraced")
    assert np.array_equal(a.color.view(np.uint8), b.color.view(np.uint8))
    assert r2._view_builds["material params"] == 1
