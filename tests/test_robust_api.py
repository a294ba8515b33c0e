"""Careless API values: every field of every public type, given a wrong value,
raises SceneError naming the field (never a bare ValueError, TypeError or
OverflowError, and never a silent conversion)."""

import inspect

import numpy as np
import pytest

import core
from core import primitives
from core.scene import RADIANCE_LIMIT

V, T = primitives.box()
CAM = core.Camera.look_at((3, -4, 2), (0, 0, 0), width=16, height=12)


class Hostile:
    """An object whose conversions all fail."""

    def __float__(self):
        raise RuntimeError("no")

    def __array__(self, *a, **k):
        raise RuntimeError("no")


WRONG = [None, "red", "", [1, 2], [[1, 2, 3], [4, 5, 6]], [[[1]]], np.nan, np.inf, -np.inf, 1e300, -1e300, True,
         np.bool_(False), object(), {"a": 1}, 1j, [np.nan, 0, 0], [1e300, 0, 0], [True, False, True],
         [[0, 1, 2]] * 3 + [[0, 1]], ["a", "b", "c"], Hostile(), np.zeros((4, 4, 4))]

# Baseline arguments of every public type (each valid), and for each field the
# wrong values that are in fact valid for it.
TYPES = {
    core.Mesh: (dict(vertices=V, triangles=T), {"transform": [None], "normals": [None], "triangles": [WRONG[4]],
                                                "polygons": [None], "uv": [None]}),
    core.Material: ({}, {slot: [None] for slot in core.Material.TEXTURE_SLOTS + ("principled", "specular_ct",
                                                                                 "specular_grazing")}),
    core.PointLight: (dict(position=(0, 0, 3)), {}),
    core.SpotLight: (dict(position=(0, 0, 3), direction=(0, 0, -1)), {}),
    core.DirectionalLight: (dict(direction=(0, 0, -1)), {}),
    core.Camera: ({}, {"world_from_camera": [None]}),
    core.DepthCue: ({}, {}),
    core.Environment: (dict(color=(1, 1, 1)), {"image": [None], "visible_to_camera": [WRONG[11], WRONG[12]]}),
    core.Scene: (dict(meshes=[core.Mesh(V, T)], materials=[core.Material()], lights=[core.PointLight((0, 0, 3))],
                      camera=CAM), {"depth_cue": [None], "environment": [None]}),
}


def _cases():
    for cls, (base, valid) in TYPES.items():
        for name in inspect.signature(cls.__init__).parameters:
            if name == "self":
                continue
            for i, wrong in enumerate(WRONG):
                if any(wrong is v for v in valid.get(name, [])):
                    continue
                if name == "name" and isinstance(wrong, str):
                    continue
                yield pytest.param(cls, base, name, wrong, id=f"{cls.__name__}.{name}-{i}")


CASES = list(_cases())


def test_the_cases_cover_every_field():
    fields = {(c.values[0].__name__, c.values[2]) for c in CASES}
    for cls in TYPES:
        for name in inspect.signature(cls.__init__).parameters:
            if name != "self":
                assert (cls.__name__, name) in fields
    assert len(CASES) > 1000


@pytest.mark.parametrize("cls, base, field, wrong", CASES)
def test_every_field_refuses_every_wrong_value(cls, base, field, wrong):
    with pytest.raises(core.SceneError) as err:
        cls(**dict(base, **{field: wrong}))
    text = str(err.value)
    assert field in text, text
    assert "\n" not in text


@pytest.mark.parametrize("arg", ["eye", "target", "up"])
@pytest.mark.parametrize("wrong", WRONG, ids=range(len(WRONG)))
def test_look_at_refuses_every_wrong_value(arg, wrong):
    args = dict(dict(eye=(3, -4, 2), target=(0, 0, 0), up=(0, 0, 1)), **{arg: wrong})
    with pytest.raises(core.SceneError) as err:
        core.Camera.look_at(args["eye"], args["target"], args["up"])
    assert arg in str(err.value)


@pytest.mark.parametrize("make, words", [
    (lambda: core.Material(diffuse="red"), ["diffuse", "'red'"]),
    (lambda: core.Camera(width=None), ["width", "None"]),
    (lambda: core.Scene(core.Mesh(V, T), [core.Material()], [], CAM), ["Scene.meshes", "list"]),
    (lambda: core.Scene([core.Mesh(V, T)], core.Material(), [], CAM), ["Scene.materials", "list"]),
    (lambda: core.Scene([], [], core.DirectionalLight((0, 0, -1)), CAM), ["Scene.lights", "list"]),
    (lambda: core.Mesh(V, T, material_ids=1.5), ["material_ids", "1.5", "integer"]),
    (lambda: core.Mesh(V, T, material_ids=np.full(len(T), 0.5)), ["material_ids", "integers"]),
    (lambda: core.Mesh(V, T, material_ids=True), ["material_ids", "True"]),
    (lambda: core.PointLight((0, 0, 3), intensity=1e300), ["intensity", "1e+300"]),
    (lambda: core.PointLight((0, 0, 3), color=(1e20, 1, 1), intensity=1e20), ["intensity", "radiance limit"]),
    (lambda: core.Material(shininess=True), ["shininess", "True"]),
    (lambda: core.Material(roughness=1e-9), ["roughness", "0.001"]),
    (lambda: core.Camera(width=True), ["width", "True"]),
    (lambda: core.Camera(width=1e300), ["width", "positive integer"]),
    (lambda: core.Camera(width=10 ** 5, height=10 ** 4), ["width/height", "64-megapixel"]),
    (lambda: core.Scene([core.Mesh(V * 1e15, T, transform=np.diag([1e4, 1, 1, 1]))], [core.Material()], [], CAM),
     ["transform", "beyond"]),
])
def test_examples_of_the_issue(make, words):
    with pytest.raises(core.SceneError) as err:
        make()
    for w in words:
        assert w in str(err.value), (w, str(err.value))


def test_values_within_the_limits_still_work():
    # 1.0 is an integer id, a grey scalar is a colour, radiance up to the limit is finite
    m = core.Mesh(V, T, material_ids=1.0)
    assert m.material_ids.dtype == np.int64 and set(m.material_ids) == {1}
    assert core.Material(diffuse=0.5).diffuse.tolist() == [0.5] * 3
    ground = core.Mesh([[-3, -3, -1], [3, -3, -1], [3, 3, -1], [-3, 3, -1]], [[0, 1, 2], [0, 2, 3]])
    lights = [core.PointLight((0, 0, 3), intensity=RADIANCE_LIMIT),
              core.SpotLight((0, 0, 3), (0, 0, -1), intensity=RADIANCE_LIMIT),
              core.DirectionalLight((0, 0, -1), intensity=RADIANCE_LIMIT)]
    mat = core.Material(diffuse=(1, 1, 1), specular=(1, 1, 1), ambient=(1, 1, 1), roughness=0.05)
    scene = core.Scene([core.Mesh(V, T), ground], [mat, core.Material()], lights, CAM, ambient=(1, 1, 1))
    for lighting in ("phong", "blinn_phong", "cook_torrance"):
        r = core.render(scene, lighting=lighting)
        assert np.all(np.isfinite(r.color)), lighting


def test_a_bad_value_keeps_the_readme_promise():
    # field, value and what is allowed, in one line
    with pytest.raises(core.SceneError) as err:
        core.SpotLight((0, 0, 1), (0, 0, -1), cutoff_deg="wide")
    assert str(err.value) == "SpotLight 'spot'.cutoff_deg: must be a number, got 'wide'"


def test_a_tiny_scale_is_valid_and_a_flat_one_is_refused():
    """Invertibility is relative to the matrix's own size: scale 1e-5 renders."""
    small = core.Mesh(V, T, transform=np.diag([1e-5, 1e-5, 1e-5, 1.0]))
    cam = core.Camera.look_at((3e-5, -4e-5, 2e-5), (0, 0, 0), near=1e-6, far=1.0, width=16, height=12)
    r = core.render(core.Scene([small], [core.Material()], [core.DirectionalLight((0, 0, -1))], cam))
    big = core.Camera.look_at((3, -4, 2), (0, 0, 0), near=0.1, far=1e5, width=16, height=12)
    ref = core.render(core.Scene([core.Mesh(V, T)], [core.Material()], [core.DirectionalLight((0, 0, -1))], big))
    assert r.alpha.sum() >= 10 and np.all(np.isfinite(r.color))
    assert np.mean(r.triangle == ref.triangle) > 0.97
    for flat in (np.diag([1.0, 1.0, 0.0, 1.0]), np.diag([0.0, 0.0, 0.0, 1.0])):
        with pytest.raises(core.SceneError, match="transform: the 3x3 part is singular"):
            core.Mesh(V, T, transform=flat)
