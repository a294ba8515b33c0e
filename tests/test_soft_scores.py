"""Scores of soft shadows: S against the converged ray-traced S, in the sheet, its JSON and the CLI.

soft_score against a hand computation; the signed error picture's colours
against core.grid's coolwarm map; the sheet of a scene with sized lights
(its captions, its signed row, the volumes' light-sample picture, the JSON
keys and values recomputed from its own Results), and a hard scene's sheet
unchanged but for the new JSON keys.
"""

import json

import numpy as np
import pytest
from scenes import camera
from test_shadow_volumes import closed_scene

import core
from core.cli import main
from core.explain import sheet, volume_pictures
from core.grid import COLORMAPS, NAN_COLOR, colormap
from core.scenefile import save_scene
from core.shadows.score import soft_score

pytestmark = pytest.mark.filterwarnings("ignore::core.shadows.silhouette.ShadowVolumeWarning")

OPTIONS = {"shadow_map_resolution": 256}
SIZED = [core.AreaLight((1.5, -2.0, 3.0), (-0.3, 0.4, -1), shape="disk", size=1.5, intensity=20, name="area"),
         core.DirectionalLight((0.35, 0.25, -1.0), angle_deg=12, name="sun")]
HARD = [core.PointLight((2.0, -2.5, 3.5), name="point"), core.DirectionalLight((0.35, 0.25, -1.0), name="sun")]


def _scene(lights, w=64, h=48):
    return closed_scene(lights, camera((4.5, -6.0, 3.6), (0, 0, 0.3), w, h))


def test_soft_score_is_the_hand_computed_mean_and_fraction():
    a = np.array([[[0.2, 0.5], [1.0, 0.0]], [[0.7, 0.7], [0.7, 0.7]]])
    b = np.array([[[0.0, 0.5], [0.95, 0.3]], [[0.7, 0.5], [0.9, 0.0]]])
    where = np.array([[[True, True], [True, True]], [[True, True], [True, False]]])
    s = soft_score(a, b, where=where)
    # light 0: differences 0.2, 0, 0.05, -0.3; light 1: 0, 0.2, -0.2 (the last pixel is not compared)
    assert s["pairs"] == 7
    assert s["mean_abs_error"] == pytest.approx((0.2 + 0 + 0.05 + 0.3 + 0 + 0.2 + 0.2) / 7)
    assert s["fraction_over"] == pytest.approx(4 / 7)          # 0.2, 0.3, 0.2, 0.2 are above 0.1; 0.05 is not
    assert s["mean_signed_error"] == pytest.approx((0.2 + 0.05 - 0.3 + 0.2 - 0.2) / 7)
    assert s["per_light"][0] == pytest.approx({"mean_abs_error": 0.55 / 4, "fraction_over": 0.5})
    assert s["per_light"][1] == pytest.approx({"mean_abs_error": 0.4 / 3, "fraction_over": 2 / 3})
    assert soft_score(np.array([[0.75]]), np.array([[0.5]]))["fraction_over"] == 1.0
    assert soft_score(np.array([[0.55]]), np.array([[0.5]]))["fraction_over"] == 0.0
    assert soft_score(a, a)["mean_abs_error"] == 0.0
    assert soft_score(a, b, where=np.zeros_like(where))["pairs"] == 0
    with pytest.raises(ValueError, match="shapes differ"):
        soft_score(a, b[:1])


def test_the_signed_error_picture_is_blue_too_dark_red_too_light():
    ref = np.full((2, 3, 4), 0.5)
    s = ref.copy()
    s[0, 0, 0], s[0, 0, 1], s[0, 0, 2] = 1.0, 0.0, 0.5            # +0.5, -0.5, 0
    s[0, 0, 3] = 1.5                                               # +1.0: saturates at red
    s[1, 1, 0], s[0, 1, 0] = 0.2, 0.6                              # two lights: the larger |dS| (-0.3) wins
    where = np.ones(s.shape, dtype=bool)
    where[:, 2, 3] = False                                          # compared for no light
    img = sheet.signed_error(s, ref, where, legend=False)
    red, blue, middle = colormap(1.0, "coolwarm"), colormap(0.0, "coolwarm"), colormap(0.5, "coolwarm")
    np.testing.assert_array_equal(img[0, 0], red)
    np.testing.assert_array_equal(img[0, 1], blue)
    np.testing.assert_array_equal(img[0, 2], middle)
    np.testing.assert_array_equal(img[0, 3], red)
    np.testing.assert_array_equal(img[1, 0], colormap((-0.3 + 0.5) / 1.0, "coolwarm"))
    np.testing.assert_array_equal(img[2, 3], np.asarray(NAN_COLOR, dtype=np.float32))
    assert red[0] > 2 * red[2] and blue[2] > 2 * blue[0]           # red is red, blue is blue
    assert np.allclose(COLORMAPS["coolwarm"][4], 0xdd / 255)       # a light neutral grey in the middle
    framed = sheet.signed_error(s, ref, where, legend=True, scale=1)
    assert framed.shape[1] > img.shape[1]                            # the colour bar beside it
    np.testing.assert_array_equal(framed[:3, :4], img)


def test_a_sized_scene_sheet_scores_every_technique_against_the_converged_reference(tmp_path):
    scene = _scene(SIZED)
    s = sheet.render_sheet(scene, options=OPTIONS)
    renderer = core.Renderer(scene, shadow_options=OPTIONS)
    converged, summary = sheet.converged_reference(renderer, OPTIONS)
    assert summary["soft_shadow_rays"] == core.shadows.raytrace.CONVERGED_SOFT_SHADOW_RAYS
    assert s.converged == summary
    where = sheet.reach_image(renderer)
    for t in s.techniques:
        entry, result = s.scores[t], s.results[t]
        want = soft_score(result.shadow, converged, where=where & (result.alpha > 0))
        assert entry["mean_abs_error"] == pytest.approx(want["mean_abs_error"])
        assert entry["fraction_over_0.1"] == pytest.approx(want["fraction_over"])
        assert entry["soft"] is True
        assert f"MAE {entry['mean_abs_error']:.4f}" in s.captions[0][s.techniques.index(t)]
    # The 16-ray reference is noisy but close; the volumes with K = 8 are close too, the maps less so.
    assert s.scores["raytraced"]["mean_abs_error"] < 0.01
    assert s.scores["shadow_volume"]["mean_abs_error"] < s.scores["shadow_map"]["mean_abs_error"]
    # The row against the reference is the signed map of each technique (with its legend).
    col = s.techniques.index("shadow_volume")
    y0, x0, h, w = s.boxes[1][col]
    compared = where & (s.results["shadow_volume"].alpha > 0) & (s.results["raytraced"].alpha > 0)
    want = sheet.signed_error(s.results["shadow_volume"].shadow, converged, compared, scale=s.scale)
    np.testing.assert_array_equal(s.image[y0:y0 + h, x0:x0 + w], want)
    assert "blue: too dark, red: too light" in s.captions[1][col]
    captions = [c[col] for c in s.captions[2:] if c[col]]
    assert captions[-1].startswith("8 light points") and "light's centre" in captions[1].replace("\n", " ")
    for t in ("shadow_map", "psm"):               # PCSS's picture (core.explain.pictures.pcss_regions) under the maps
        assert [c[s.techniques.index(t)] for c in s.captions[2:] if c[s.techniques.index(t)]][-1].startswith("PCSS")
    # The JSON: the keys of every technique and what the reference was.
    _, json_path = sheet.write_sheet(scene, str(tmp_path / "soft.png"), options=OPTIONS)
    report = json.loads(open(json_path, encoding="utf-8").read())
    assert report["soft_scores"]["keys"] == ["mean_abs_error", "fraction_over_0.1"]
    assert report["soft_scores"]["threshold"] == 0.1
    assert report["soft_scores"]["reference"]["soft_shadow_rays"] == 256
    for t, entry in report["techniques"].items():
        assert {"mean_abs_error", "fraction_over_0.1", "mean_signed_error", "soft"} <= set(entry), t
        assert 0.0 <= entry["mean_abs_error"] <= entry["fraction_over_0.1"] + 0.1 + 1e-12


def test_a_hard_scene_keeps_its_pictures_and_captions_and_gains_the_json_keys():
    scene = _scene(HARD)
    s = sheet.render_sheet(scene, options=OPTIONS)
    assert s.converged is None
    for t in s.techniques:
        entry = s.scores[t]
        assert entry["soft"] is False and "MAE" not in s.captions[0][s.techniques.index(t)]
        assert entry["mean_abs_error"] == pytest.approx(soft_score(
            s.results[t].shadow, s.results["raytraced"].shadow,
            where=sheet.reach_image(core.Renderer(scene, shadow_options=OPTIONS)) & (s.results[t].alpha > 0))[
            "mean_abs_error"])
    assert s.scores["raytraced"]["mean_abs_error"] == 0.0
    col = s.techniques.index("shadow_map")
    assert s.captions[1][col].startswith("wrongly lit (red)")
    y0, x0, h, w = s.boxes[1][col]
    from core.explain.pictures import mismatch
    np.testing.assert_array_equal(s.image[y0:y0 + h, x0:x0 + w],
                                  mismatch(s.results["shadow_map"], s.results["raytraced"]).image)
    with pytest.raises(ValueError, match="no size"):
        volume_pictures.light_samples_picture(scene, 0, OPTIONS)
    assert not any("PCSS" in (c or "") or "light points" in (c or "") for row in s.captions for c in row)


def test_the_light_samples_picture_shows_each_points_colour():
    scene = _scene(SIZED, 96, 72)
    image, caption = volume_pictures.light_samples_picture(scene, 0, {"volume_light_samples": 4})
    assert image.shape == (72, 96, 3) and caption.startswith("4 light points")
    colours = volume_pictures.point_colours(4)
    for c in colours:                      # every point's colour is drawn (inset dot and shadow outline)
        assert (image == c).all(axis=2).sum() >= 4, c
    np.testing.assert_allclose(colours[0], [1.0, 0.0, 0.0])


def test_cli_json_prints_the_report_with_the_soft_scores(tmp_path, capsys):
    path = str(tmp_path / "soft.npz")
    save_scene(_scene(SIZED, 48, 36), path)
    out = str(tmp_path / "sheet.png")
    assert main(["shadows", path, "-o", out, "--shadow-map-resolution", "128", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report == json.loads(open(str(tmp_path / "sheet.json"), encoding="utf-8").read())
    assert set(report["techniques"]["shadow_volume"]) >= {"mean_abs_error", "fraction_over_0.1"}
    assert main(["shadows", path, "-o", out, "--shadow-map-resolution", "128"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("raytraced") and "MAE" in lines[0] and "|dS| > 0.1" in lines[3]


def test_the_converged_reference_reports_progress_and_cancels():
    scene = _scene(SIZED)
    calls = []
    s = sheet.render_sheet(scene, ["raytraced", "shadow_volume"], OPTIONS, explain=False,
                           progress=lambda f, m: calls.append((f, m)))
    fractions = [f for f, _ in calls]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0
    assert sum(m == "shadows: converged reference" for _, m in calls) >= 2        # per light, per chunk of rays
    assert s.converged is not None

    def cancel(fraction, message):
        if message == "shadows: converged reference":
            raise core.Cancelled("stop")
    with pytest.raises(core.Cancelled):
        sheet.render_sheet(scene, ["raytraced", "shadow_volume"], OPTIONS, explain=False, progress=cancel)
