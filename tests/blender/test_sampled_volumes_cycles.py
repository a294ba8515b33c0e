"""Shadow volumes of sized lights (K averaged hard volumes) against Cycles, direct light only.

The scenes, the Cycles renders and the figures of test_soft_shadows.py (a ground with a box,
a sphere and a thin post, a square and a disk area light, a sized point and spot light and a sun with an angle, 512
samples per pixel): Chiaro's shadow volumes with ``volume_light_samples`` = 8 (the default)
and 32 in place of the converged ray-traced soft shadows.  The figures are printed (pytest -s)
and quoted in docs/shadows.md and the README; the bounds asserted are the issue's for the ray
tracer (median 5 %, 95th percentile 15 %, penumbra IoU 0.6), for both K.
"""

import pytest
from test_soft_shadows import CASES, case_scene, ground_figures, renders


def _volumes(bpy, chiaro, case, k):
    _, core_scene = case_scene(bpy, chiaro, case)
    renderer = chiaro.core.Renderer(core_scene, shadow_options={"volume_light_samples": k})
    return renderer.render(lighting="phong", shading="phong", shadows="shadow_volume").color.mean(axis=2)


@pytest.mark.filterwarnings("ignore")
@pytest.mark.parametrize("k", [8, 32])
@pytest.mark.parametrize("case", list(CASES))
def test_sampled_volumes_against_cycles(bpy, chiaro, case, k, tmp_path):
    cycles, _, unshadowed, ground, _ = renders(bpy, chiaro, case, str(tmp_path))
    volumes = _volumes(bpy, chiaro, case, k)
    median, p95, _, _, iou = ground_figures(volumes, cycles, unshadowed, ground)
    print(f"{case}, K = {k}: ground error median {median:.4f}, 95th percentile {p95:.4f}; penumbra IoU {iou:.3f}")
    assert median < 0.05 and p95 < 0.15 and iou > 0.6, (median, p95, iou)
