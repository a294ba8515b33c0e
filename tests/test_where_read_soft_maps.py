"""Shadow maps drawn only where they are read give the S of the whole map, to the bit.

``shadow_map_render="where_read"`` (the default) draws a soft light's map only in the tiles its
samples' search regions reach (:func:`core.shadows.pcss.region_tiles`).  PCSS's narrowing of a
wide search (:func:`core.shadows.pcss.narrowed`) reads the depth pyramid's blocks, which reach
beyond those regions; a caster near the light that lies in such a block but in no region (the
"chip" below: it sets the scene-wide nearest caster depth and so makes every search wide) narrows
a search less over the whole map than over a map drawn in tiles (+inf there), and a different
search scale moves every tap.  On today's main (before the fix) PCSS differs here for the point
light (with and without the cube-face seam), the spot and the area light; every case shows a
shadow.

The point light low over the ground (``point_seams``) casts the box's penumbra across the edge
between the cube map's -z and -x faces (ground at 45 degrees from the light: x = -1).
"""

import numpy as np
import pytest

import core
from core.shadows import pcss
from tests.scenes import box, camera, ground

pytest.importorskip("embreex")

# name: (light, the box's centre x, the chip's centre z)
CASES = {
    "point": (lambda: core.PointLight((0, 0, 3), radius=0.3, name="point"), -0.5, 2.0),
    "point_near_chip": (lambda: core.PointLight((0, 0, 3), radius=0.3, name="point"), -0.5, 2.5),
    "point_seams": (lambda: core.PointLight((0, 0, 1), radius=0.3, name="point"), -1.0, 0.7),
    "point_hard": (lambda: core.PointLight((0, 0, 1), name="point"), -1.0, 0.7),
    "spot": (lambda: core.SpotLight((0, 0, 3), (-0.2, 0, -1), cutoff_deg=50, radius=0.3, name="spot"), -0.5, 2.0),
    "sun": (lambda: core.DirectionalLight((0.3, 0, -1), angle_deg=10, name="sun"), -0.5, 2.0),
    "area": (lambda: core.AreaLight((0, 0, 3), (0, 0, -1), size=0.8, name="area"), -0.5, 2.0),
}
FILTERS = ("pcss", "pcf_sized", "pcf")     # pcf: the hard lookups, a 3 x 3 box
RES = 256


def chip_scene(name):
    """A 0.4 box on the ground, a 0.1 chip near the light off to the side (outside every search
    region: the camera sees only the ground around the box), one light."""
    make, box_x, chip_z = CASES[name]
    cam = camera((box_x - 0.4, -0.01, 2.5), (box_x - 0.4, 0, 0), 64, 48, fov_deg=25)
    return core.Scene([ground(8.0, 2), box(0.4, (box_x, 0, 0.2)), box(0.1, (0.4, 0, chip_z), name="chip")],
                      [core.Material()], [make()], cam)


def _s(scene, technique, options):
    return np.asarray(core.Renderer(scene, shadow_options=options).shadow(technique))[0]


@pytest.mark.parametrize("technique", ["shadow_map", "psm"])
@pytest.mark.parametrize("name", list(CASES))
def test_maps_drawn_where_read_give_the_whole_maps_s_to_the_bit(name, technique):
    scene = chip_scene(name)
    for f in FILTERS:
        options = {"shadow_filter": f, "shadow_map_resolution": RES, "shadow_pcf": 3}
        a = _s(scene, technique, options)
        b = _s(scene, technique, {**options, "shadow_map_render": "whole"})
        assert np.array_equal(a, b), (f, int(np.count_nonzero(a != b)), float(np.abs(a - b).max()))
        assert np.count_nonzero(a < 0.95) > 15, ("a shadow to compare", f)


@pytest.mark.parametrize("name", ["point", "spot"])
def test_the_chip_case_needs_the_narrowings_blocks_drawn(name, monkeypatch):
    """The case the fix is for (the test above is not vacuous): the map is drawn in tiles, and in
    the tiles of the search regions alone, without the pyramid blocks the first narrowing round
    reads (:func:`core.shadows.pcss.narrowing_boxes`), the chip is missing from those blocks and S
    differs."""
    scene = chip_scene(name)
    original = pcss.region_tiles
    seen = []

    def spy(*args, **kw):
        tiles = original(*args, **kw)
        seen.append(None if tiles is None else float(tiles.mask.mean()))
        return tiles
    monkeypatch.setattr(pcss, "region_tiles", spy)
    a = _s(scene, "shadow_map", {"shadow_map_resolution": RES})
    assert seen and all(f is not None and f < 0.8 for f in seen), seen
    monkeypatch.setattr(pcss, "region_tiles", lambda res, blocks, size, narrowing=False: original(res, blocks, size))
    regions_only = _s(scene, "shadow_map", {"shadow_map_resolution": RES})
    assert np.count_nonzero(a != regions_only) > 10


def test_the_pyramid_layout_matches_a_built_pyramid():
    for res in (1, 2, 3, 7, 8, 100, 256, 257):
        built = pcss.DepthPyramid(np.zeros(res * res), res)
        layout = pcss.DepthPyramid.layout(res)
        assert np.array_equal(built.sides, layout.sides) and built.count == layout.count, res
        assert np.array_equal(built.inv, layout.inv)
