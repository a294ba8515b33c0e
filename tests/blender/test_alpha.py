"""Principled Alpha from Blender as an alpha test, against Cycles (direct light only).

Export (addon/export/material.py): the Alpha socket's value, an Image
Texture's Alpha output (the base colour's image or another) or its Color
output (the grey) linked to it, and the Alpha Clip threshold where the
material's blend mode is Alpha Clip.

Against Cycles: a plane with a 0/1 checker alpha texture above a ground
plane under a sun.  Cycles treats alpha as stochastic transparency; with
alpha 0 or 1 only it is a cut-out, which Chiaro's alpha test matches
exactly.  The camera image (the ground through the holes) is scored by
PSNR on the pixels both cover, the shadow on the ground (light through
the holes) by the IoU of the shadowed pixels, per technique.  The
figures are printed (``-s``) and quoted in docs/blender.md.
"""

import numpy as np
import pytest
from blender_support import render_cycles_direct
from test_textures import _base_scene, _erode, _image_node, _material, _psnr, _save_png

CELLS = 8
MIN_PSNR = 30.0
MIN_IOU = {"raytraced": 0.95, "shadow_map": 0.9, "psm": 0.85}


def _checker(cells=CELLS):
    """RGBA texels: a warm colour, alpha 1 on cells (i + j) odd and 0 on the others."""
    a = (np.indices((cells, cells)).sum(0) % 2).astype(float)
    rgb = np.stack([np.full_like(a, 0.8), np.full_like(a, 0.45), np.full_like(a, 0.2)], axis=2)
    return np.concatenate([rgb, a[..., None]], axis=2)


def _card_scene(bpy, tmp_path, output="Alpha", separate=False):
    scene = _base_scene(bpy, sun_rotation=(35.0, 0.0, 30.0))
    ground_mat, _ = _material(bpy, "Ground")
    bpy.ops.mesh.primitive_plane_add(size=8.0)
    bpy.context.active_object.data.materials.append(ground_mat)
    image = _save_png(bpy, str(tmp_path / "checker.png"), _checker(), "Checker", colorspace="sRGB")
    mat, bsdf = _material(bpy, "Card")
    tex = _image_node(mat, image, "Base Color", bsdf, interpolation="Closest")
    if separate:                       # the alpha from a second image (a grey mask through its Color output)
        mask = _save_png(bpy, str(tmp_path / "mask.png"), np.repeat(_checker()[..., 3:], 3, axis=2), "Mask",
                         colorspace="Non-Color")
        _image_node(mat, mask, "Alpha", bsdf, output="Color", interpolation="Closest")
    else:
        mat.node_tree.links.new(tex.outputs[output], bsdf.inputs["Alpha"])
    bpy.ops.mesh.primitive_plane_add(size=2.0, location=(0.0, 0.2, 0.8))
    bpy.context.active_object.data.materials.append(mat)
    scene.cycles.transparent_max_bounces = 8
    return scene


def _export(bpy, chiaro):
    warnings = []
    core_scene = chiaro.addon.export.export_scene(bpy.context.evaluated_depsgraph_get(), warnings=warnings)
    return core_scene, warnings


@pytest.mark.parametrize("separate", [False, True])
def test_alpha_texture_is_exported(bpy, chiaro, tmp_path, separate):
    _card_scene(bpy, tmp_path, separate=separate)
    core_scene, warnings = _export(bpy, chiaro)
    assert warnings == []
    card = next(m for m in core_scene.materials if m.name == "Card")
    tex = card.alpha_texture
    assert tex is not None and tex.filter == "closest"
    assert (card.alpha, card.alpha_mode) == (1.0, "hashed")
    if separate:
        assert tex.channels == 3 and tex.name == "Mask"
    else:                              # the base colour's image: one set of texels for both slots
        assert tex.channels == 4 and tex.texels is card.diffuse_texture.texels
    np.testing.assert_allclose(chiaro.core.alpha.coverage(tex.texels.reshape(-1, tex.channels).T),
                               _checker()[..., 3].reshape(-1), atol=1e-6)


def test_chiaro_panel_override_keeps_the_alpha(bpy, chiaro, tmp_path):
    """The material panel's override replaces the lighting parameters; the holes stay."""
    _card_scene(bpy, tmp_path)
    mat = bpy.data.materials["Card"]
    mat.chiaro.use_override = True
    mat.chiaro.diffuse = (0.1, 0.9, 0.1)
    core_scene, warnings = _export(bpy, chiaro)
    card = next(m for m in core_scene.materials if m.name == "Card")
    assert warnings == [] and card.alpha_texture is not None and card.alpha_mode == "hashed"
    np.testing.assert_allclose(card.diffuse, (0.1, 0.9, 0.1), rtol=1e-6)
    result = chiaro.core.render(core_scene)
    card_ids = range(2, 4)                                  # the ground's two triangles come first
    seen = np.isin(result.triangle, list(card_ids)).sum()
    mat.chiaro.use_override = False
    bpy.data.materials["Card"].node_tree.links.remove(bpy.data.materials["Card"].node_tree.nodes[
        "Principled BSDF"].inputs["Alpha"].links[0])
    whole = np.isin(chiaro.core.render(_export(bpy, chiaro)[0]).triangle, list(card_ids)).sum()
    assert whole > 500 and 0.35 < seen / whole < 0.65, (seen, whole)


def test_alpha_value_clip_threshold_and_warnings(bpy, chiaro, tmp_path):
    _base_scene(bpy)
    mat, bsdf = _material(bpy, "Glass")
    bsdf.inputs["Alpha"].default_value = 0.3
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    bpy.context.active_object.data.materials.append(mat)
    core_scene, warnings = _export(bpy, chiaro)
    glass = next(m for m in core_scene.materials if m.name == "Glass")
    assert (glass.alpha, glass.alpha_mode) == (pytest.approx(0.3), "hashed")
    assert len(warnings) == 1 and "Material 'Glass'" in warnings[0] and "dithers" in warnings[0], warnings
    seen = (chiaro.core.render(core_scene).triangle >= 0).sum()
    glass.alpha = 1.0
    whole = (chiaro.core.render(core_scene).triangle >= 0).sum()
    assert whole > 1000 and 0.25 < seen / whole < 0.35          # dithered: about 30% of the plane's pixels
    bsdf.inputs["Alpha"].default_value = 1.0
    core_scene, warnings = _export(bpy, chiaro)
    assert warnings == [] and not next(m for m in core_scene.materials if m.name == "Glass").alpha_tested
    # Another node on Alpha keeps the socket's value, with a warning naming the node.
    noise = mat.node_tree.nodes.new("ShaderNodeTexNoise")
    mat.node_tree.links.new(noise.outputs["Fac"], bsdf.inputs["Alpha"])
    _, warnings = _export(bpy, chiaro)
    assert any("Alpha comes from" in w and "Noise" in w for w in warnings), warnings


def test_math_node_clip_sets_the_threshold(bpy, chiaro, tmp_path):
    """Blender 4.2+ clips alpha with a Math node (Greater Than); its threshold becomes the alpha test's."""
    _card_scene(bpy, tmp_path)
    mat = bpy.data.materials["Card"]
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    bsdf, tex = nodes["Principled BSDF"], next(n for n in nodes if n.type == "TEX_IMAGE")
    clip = nodes.new("ShaderNodeMath")
    clip.operation = "GREATER_THAN"
    clip.inputs[1].default_value = 0.25
    links.new(tex.outputs["Alpha"], clip.inputs[0])
    links.new(clip.outputs[0], bsdf.inputs["Alpha"])
    core_scene, warnings = _export(bpy, chiaro)
    card = next(m for m in core_scene.materials if m.name == "Card")
    assert warnings == [] and card.alpha_texture is not None
    assert (card.alpha_mode, card.alpha_threshold) == ("clip", 0.25)


def _shadow_mask(bpy, scene, card, path):
    """Cycles' shadowed ground pixels: the image with the card casting shadows, over the one without."""
    lit = render_cycles_direct(bpy, scene, path + "_cast.exr")[..., :3]
    card.visible_shadow = False
    free = render_cycles_direct(bpy, scene, path + "_free.exr")[..., :3]
    card.visible_shadow = True
    ratio = lit.sum(-1) / np.maximum(free.sum(-1), 1e-6)
    return ratio < 0.5, free.sum(-1) > 0.05, lit


def test_cut_out_card_against_cycles(bpy, chiaro, tmp_path):
    scene = _card_scene(bpy, tmp_path)
    card = next(ob for ob in scene.objects if ob.type == "MESH" and ob.data.materials[0].name == "Card")
    core_scene, warnings = _export(bpy, chiaro)
    assert warnings == []
    shadowed_c, lit_somewhere, cycles = _shadow_mask(bpy, scene, card, str(tmp_path / "cycles"))
    renderer = chiaro.core.Renderer(core_scene, shadow_options={"shadow_map_resolution": 2048,
                                                                "psm_resolution": 2048})
    ground_ids = range(*core_scene_mesh_range(chiaro, core_scene, "Plane"))
    figures = {}
    for technique in ("raytraced", "shadow_map", "psm"):
        result = renderer.render(lighting="cook_torrance", shading="phong", shadows=technique)
        if technique == "raytraced":
            covered = _erode((result.alpha > 0.999) & (cycles.sum(-1) >= 0))
            figures["psnr"] = _psnr(cycles, result.color, covered)
            # The camera sees the ground through the holes: as many ground pixels as Cycles' ground.
            holes = np.isin(result.triangle, list(ground_ids))
        ground = np.isin(result.triangle, list(ground_ids)) & lit_somewhere
        ours = (result.shadow[0] < 0.5) & ground
        theirs = shadowed_c & ground
        figures[technique] = (ours & theirs).sum() / max((ours | theirs).sum(), 1)
    print(f"alpha card vs Cycles: PSNR {figures['psnr']:.1f} dB; shadow IoU "
          + ", ".join(f"{t} {figures[t]:.3f}" for t in MIN_IOU))
    assert holes.sum() > 0.3 * holes.size
    assert figures["psnr"] >= MIN_PSNR, figures
    for technique, low in MIN_IOU.items():
        assert figures[technique] >= low, (technique, figures)
    # The control: the card exported opaque misses Cycles' shadow (the holes matter).
    next(m for m in core_scene.materials if m.name == "Card").alpha_texture = None
    solid = chiaro.core.render(core_scene, lighting="cook_torrance", shading="phong", shadows="raytraced")
    ground = np.isin(solid.triangle, list(ground_ids)) & lit_somewhere
    ours = (solid.shadow[0] < 0.5) & ground
    iou = (ours & shadowed_c).sum() / max((ours | (shadowed_c & ground)).sum(), 1)
    assert iou < 0.75, iou


def core_scene_mesh_range(chiaro, core_scene, name):
    """The global triangle range of the exported mesh ``name``."""
    start = 0
    for mesh in core_scene.meshes:
        if mesh.name == name:
            return start, start + len(mesh.triangles)
        start += len(mesh.triangles)
    raise AssertionError(f"no mesh {name!r} among {[m.name for m in core_scene.meshes]}")



def test_partial_alpha_dithers_towards_cycles(bpy, chiaro, tmp_path):
    """A card of constant Alpha 0.5: Cycles blends it; Chiaro's hashed alpha test with 4 x 4 samples
    per pixel comes close, and far closer than a fixed cut (the card whole, or gone)."""
    scene = _card_scene(bpy, tmp_path)
    mat = bpy.data.materials["Card"]
    bsdf = mat.node_tree.nodes["Principled BSDF"]
    for link in list(bsdf.inputs["Alpha"].links):
        mat.node_tree.links.remove(link)
    bsdf.inputs["Alpha"].default_value = 0.5
    core_scene, warnings = _export(bpy, chiaro)
    assert any("dithers" in w for w in warnings), warnings
    cycles = render_cycles_direct(bpy, scene, str(tmp_path / "half.exr"), samples=256)[..., :3]
    hashed = chiaro.core.render(core_scene, lighting="cook_torrance", shading="phong", shadows="raytraced",
                                supersampling=4)
    covered = _erode(hashed.alpha > 0.999)
    figures = {"hashed": _psnr(cycles, hashed.color, covered)}
    card = next(m for m in core_scene.materials if m.name == "Card")
    card.alpha_mode = "clip"
    for name, threshold in (("card whole", 0.5), ("card gone", 0.6)):
        card.alpha_threshold = threshold
        cut = chiaro.core.render(core_scene, lighting="cook_torrance", shading="phong", shadows="raytraced",
                                 supersampling=4)
        figures[name] = _psnr(cycles, cut.color, covered)
    print("alpha 0.5 vs Cycles: " + ", ".join(f"{k} {v:.1f} dB" for k, v in figures.items()))
    assert figures["hashed"] > max(figures["card whole"], figures["card gone"]) + 5.0, figures
    assert figures["hashed"] > 22.0, figures           # 16 samples: the dither's noise remains
