"""The soft cube map's fit (``shadow_map.light_maps``' cube branch): its faces' widening for the search
taken per face on the render's threads, and the faces' samples kept for ``LightMaps.per_map``."""

import numpy as np
import pytest

import core
from core.shadows import shadow_map
from tests.test_soft_map_blocks import scene

pytest.importorskip("embreex")


def test_the_cube_fits_widening_and_faces_do_not_depend_on_the_threads(monkeypatch):
    sc = scene("point")
    options = {"shadow_filter": "pcss", "shadow_map_resolution": 256}
    seen = []
    light_maps = shadow_map.light_maps

    def spy(*args):
        seen.append(args)
        return light_maps(*args)
    monkeypatch.setattr(shadow_map, "light_maps", spy)
    core.Renderer(sc, threads=2, shadow_options=options).shadow("shadow_map")
    (light, geometry, points, normals, opts), = seen
    fits = []
    for n in (1, 2):
        with core.threads.using(n):
            fits.append(light_maps(light, geometry, points, normals, opts))
    # The reference: every face's factor in turn, one thread (as the fit did before).
    face = shadow_map.cube_face(np.asarray(light.position, dtype=np.float64), points)
    near, far = fits[0].maps[0].near, fits[0].maps[0].far
    probes = shadow_map.cube_maps(np.asarray(light.position, dtype=np.float64), near, far, opts["cube_resolution"], 1)
    want = 1.0
    for i, probe in enumerate(probes):
        sel = np.nonzero(face == i)[0]
        if len(sel):
            want = max(want, fits[0].soft.widen(probe, 1.0, points, sel))
    assert want > 1.0 and len(np.unique(face)) >= 2, "faces widened, samples on several faces"
    plain = shadow_map.cube_maps(np.asarray(light.position, dtype=np.float64), near, far, opts["cube_resolution"],
                                 opts["pcf"], widen=want)
    for lm in fits:
        assert [m.tan_half for m in lm.maps] == [m.tan_half for m in plain]
        assert all(np.array_equal(sel, np.nonzero(face == i)[0]) for i, sel in enumerate(lm.face_samples))
        assert [(m.name, list(sel)) for m, sel in lm.per_map()] == \
            [(m.name, list(np.nonzero(face == i)[0])) for i, m in enumerate(lm.maps) if np.any(face == i)]
