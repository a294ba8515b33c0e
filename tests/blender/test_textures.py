"""Image textures from Blender: the node mapping, the UVs, the image cache, and Cycles' images.

Export (addon/export/material.py, textures.py, mesh.py):

* an Image Texture node on a Principled BSDF's Base Color becomes the
  material's diffuse texture, with the node's extension, interpolation and
  Mapping node, and the mesh's UVs per loop-triangle corner;
* any other node on those sockets keeps the socket's value, with one warning
  naming the node;
* an image is read once and reused across exports until it changes;
* a float (EXR) image with alpha is read as the file's straight colour
  (Blender's float buffer is premultiplied).

Against Cycles (direct light only, a sun, each pixel sampled at its centre):
a textured plane and a textured UV sphere, PSNR on the covered pixels for a
base-colour texture, a roughness texture and a tangent-space normal map.
The figures are printed (``-s``) and quoted in docs/export.md.
"""

import math

import numpy as np
import pytest
from blender_support import add_camera, render_cycles_direct

SIZE = 128
MIN_PSNR = 30.0


# --------------------------------------------------------------------------
# scene building
# --------------------------------------------------------------------------

def _pattern(n=32, seed=0):
    """A smooth colour pattern of n x n texels in [0.05, 0.95], top row first."""
    y, x = np.mgrid[0:n, 0:n] / n
    r = 0.5 + 0.4 * np.sin(2 * math.pi * x)
    g = 0.5 + 0.4 * np.cos(2 * math.pi * y)
    b = 0.5 + 0.4 * np.sin(2 * math.pi * (x + y))
    return np.stack([r, g, b], axis=2)


def _save_png(bpy, path, texels, name, colorspace="sRGB"):
    """Write texels (H, W, 3 or 4; top row first; the values as stored) as an 8-bit PNG; load it."""
    h, w, c = texels.shape
    rgba = np.ones((h, w, 4), dtype=np.float32)
    rgba[..., :c] = texels
    img = bpy.data.images.new(name + "_src", w, h, alpha=True)
    img.pixels.foreach_set(rgba[::-1].ravel())
    img.filepath_raw = path
    img.file_format = "PNG"
    img.save()
    bpy.data.images.remove(img)
    image = bpy.data.images.load(path, check_existing=False)
    image.name = name
    image.colorspace_settings.name = colorspace
    return image


def _base_scene(bpy, sun_rotation=(30.0, 15.0, 0.0)):
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    scene.render.resolution_x = scene.render.resolution_y = SIZE
    scene.render.resolution_percentage = 100
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    world = bpy.data.worlds.new("Black")
    world.color = (0.0, 0.0, 0.0)
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    scene.world = world
    scene.chiaro.ambient = (0.0, 0.0, 0.0)
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.data.energy = 3.0
    sun.data.angle = 0.0
    sun.rotation_euler = tuple(math.radians(a) for a in sun_rotation)
    scene.collection.objects.link(sun)
    add_camera(bpy, scene, (0.0, -3.2, 3.2), (math.radians(45), 0.0, 0.0), lens=40)
    return scene


def _material(bpy, name, roughness=1.0, specular=0.0):
    mat = bpy.data.materials.new(name)
    bsdf = mat.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (0.8, 0.8, 0.8, 1.0)
    bsdf.inputs["Roughness"].default_value = roughness
    bsdf.inputs["Specular IOR Level"].default_value = specular
    return mat, bsdf


def _image_node(mat, image, socket, bsdf, output="Color", interpolation="Linear"):
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    tex = nodes.new("ShaderNodeTexImage")
    tex.image = image
    tex.interpolation = interpolation
    if socket == "Normal":
        nmap = nodes.new("ShaderNodeNormalMap")
        links.new(tex.outputs["Color"], nmap.inputs["Color"])
        links.new(nmap.outputs["Normal"], bsdf.inputs["Normal"])
    else:
        links.new(tex.outputs[output], bsdf.inputs[socket])
    return tex


def _add_plane(bpy, scene, mat, size=1.6):
    bpy.ops.mesh.primitive_plane_add(size=2 * size)
    ob = bpy.context.active_object
    ob.data.materials.append(mat)
    return ob


def _add_sphere(bpy, scene, mat):
    bpy.ops.mesh.primitive_uv_sphere_add(segments=96, ring_count=48, radius=1.2, location=(0.0, 0.0, 0.4))
    ob = bpy.context.active_object
    bpy.ops.object.shade_smooth()
    ob.data.materials.append(mat)
    return ob


def _render_cycles(bpy, scene, path, samples=16):
    return render_cycles_direct(bpy, scene, path, samples=samples, transparent=True)


def _erode(mask, steps=2):
    m = mask.copy()
    for _ in range(steps):
        e = m.copy()
        e[1:] &= m[:-1]
        e[:-1] &= m[1:]
        e[:, 1:] &= m[:, :-1]
        e[:, :-1] &= m[:, 1:]
        m = e
    return m


def _without(chiaro, core_scene, cycles, covered, name, slot, lighting="cook_torrance"):
    """PSNR against Cycles of the exported scene with the material's ``slot`` emptied (a control)."""
    material = next(m for m in core_scene.materials if m.name == name)
    setattr(material, slot, None)
    color = chiaro.core.render(core_scene, lighting=lighting, shading="phong", shadows="none").color
    return _psnr(cycles[..., :3], color, covered)


def _psnr(reference, image, mask):
    diff = (reference[mask] - image[mask]) ** 2
    peak = float(reference[mask].max())
    return 10.0 * math.log10(peak * peak / float(diff.mean()))


def _compare(bpy, chiaro, scene, tmp_path, label, lighting="cook_torrance"):
    depsgraph = bpy.context.evaluated_depsgraph_get()
    warnings = []
    core_scene = chiaro.addon.export.export_scene(depsgraph, warnings=warnings)
    assert any(m.textured for m in core_scene.materials), f"{label}: no texture was exported ({warnings})"
    result = chiaro.core.render(core_scene, lighting=lighting, shading="phong", shadows="none")
    cycles = _render_cycles(bpy, scene, str(tmp_path / f"{label}.exr"))
    covered = _erode((cycles[..., 3] > 0.999) & (result.alpha > 0.999))
    assert covered.sum() > 0.2 * SIZE * SIZE, f"{label}: too few covered pixels ({covered.sum()})"
    value = _psnr(cycles[..., :3], result.color, covered)
    print(f"{label}: PSNR Chiaro vs Cycles = {value:.1f} dB over {covered.sum()} covered pixels")
    if value < MIN_PSNR:
        strip = np.concatenate([cycles[..., :3], result.color, np.abs(cycles[..., :3] - result.color) * 4], axis=1)
        np.save(str(tmp_path / f"{label}_cycles_chiaro_diff.npy"), strip)
    return value, (core_scene, cycles, covered)


# --------------------------------------------------------------------------
# export
# --------------------------------------------------------------------------

def test_image_texture_node_with_mapping_and_uvs(bpy, chiaro, tmp_path):
    scene = _base_scene(bpy)
    image = _save_png(bpy, str(tmp_path / "albedo.png"), _pattern(8), "Albedo")
    mat, bsdf = _material(bpy, "Textured")
    tex = _image_node(mat, image, "Base Color", bsdf, interpolation="Closest")
    tex.extension = "CLIP"
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    mapping = nodes.new("ShaderNodeMapping")
    mapping.inputs["Location"].default_value = (0.25, -0.5, 0.0)
    mapping.inputs["Scale"].default_value = (2.0, 3.0, 1.0)
    uvmap = nodes.new("ShaderNodeUVMap")
    plane = _add_plane(bpy, scene, mat)
    plane.data.uv_layers.new(name="Second")
    uvmap.uv_map = "UVMap"
    links.new(uvmap.outputs["UV"], mapping.inputs["Vector"])
    links.new(mapping.outputs["Vector"], tex.inputs["Vector"])
    warnings = []
    core_scene = chiaro.addon.export.export_scene(bpy.context.evaluated_depsgraph_get(), warnings=warnings)
    assert warnings == []
    material = next(m for m in core_scene.materials if m.name == "Textured")
    t = material.diffuse_texture
    assert (t.wrap, t.filter, t.colorspace, t.width, t.height) == ("clip", "closest", "sRGB", 8, 8)
    np.testing.assert_allclose(t.uv_transform, [[2.0, 0.0, 0.25], [0.0, 3.0, -0.5]], atol=1e-6)
    np.testing.assert_allclose(material.principled.base_color, [1.0, 1.0, 1.0])
    # The texels are the PNG's sRGB values decoded, top row first (within one 8-bit step).
    expected = chiaro.core.image.srgb_decode(np.round(_pattern(8) * 255) / 255)
    np.testing.assert_allclose(t.texels[..., :3], expected, atol=8e-3)
    # UVs per loop-triangle corner, as Blender holds them.
    mesh = plane.data
    mesh.calc_loop_triangles()
    loops = np.array([tuple(lt.loops) for lt in mesh.loop_triangles])
    uv = np.array([tuple(d.uv) for d in mesh.uv_layers["UVMap"].data])
    core_mesh = next(m for m in core_scene.meshes if m.name == plane.name)
    np.testing.assert_allclose(core_mesh.uv, uv[loops], atol=1e-7)


def test_other_nodes_fall_back_to_the_socket_value_with_a_warning(bpy, chiaro):
    scene = _base_scene(bpy)
    mat, bsdf = _material(bpy, "Noisy")
    noise = mat.node_tree.nodes.new("ShaderNodeTexNoise")
    noise.name = "My Noise"
    mat.node_tree.links.new(noise.outputs["Color"], bsdf.inputs["Base Color"])
    _add_plane(bpy, scene, mat)
    warnings = []
    core_scene = chiaro.addon.export.export_scene(bpy.context.evaluated_depsgraph_get(), warnings=warnings)
    material = next(m for m in core_scene.materials if m.name == "Noisy")
    assert not material.textured
    np.testing.assert_allclose(material.diffuse, [0.8, 0.8, 0.8])
    lines = [w for w in warnings if "Noisy" in w]
    assert len(lines) == 1 and "'My Noise'" in lines[0] and "Base Color" in lines[0] and "\n" not in lines[0]
    assert all(core_mesh.uv is None for core_mesh in core_scene.meshes)   # untextured: no UVs read


def test_images_are_read_once_and_again_when_they_change(bpy, chiaro, tmp_path):
    textures = chiaro.addon.export.textures
    textures.clear()
    scene = _base_scene(bpy)
    image = _save_png(bpy, str(tmp_path / "cached.png"), _pattern(4), "Cached")
    mat, bsdf = _material(bpy, "Cached")
    _image_node(mat, image, "Base Color", bsdf)
    _add_plane(bpy, scene, mat)

    def exported():
        s = chiaro.addon.export.export_scene(bpy.context.evaluated_depsgraph_get())
        return next(m for m in s.materials if m.name == "Cached").diffuse_texture

    first, second = exported(), exported()
    assert first.texels is second.texels and textures.cache_size() == 1
    image.colorspace_settings.name = "Non-Color"
    third = exported()
    assert third.texels is not first.texels and third.colorspace == "non-color"
    np.testing.assert_allclose(third.texels[..., :3], _pattern(4), atol=1.01 / 255)   # as stored
    # An update of the image that the depsgraph reports (painting, a reload) drops its entry.
    class Update:
        id = image

    class Depsgraph:
        updates = [Update()]

    textures.note_updates(Depsgraph())
    assert textures.cache_size() == 0
    assert exported().texels is not third.texels and textures.cache_size() == 1
    bpy.data.images.remove(image)                 # a removed image leaves the cache at the next export
    exported_scene = chiaro.addon.export.export_scene(bpy.context.evaluated_depsgraph_get())
    assert textures.cache_size() == 0 and not any(m.textured for m in exported_scene.materials)


def test_float_image_is_read_as_straight_linear_colour(bpy, chiaro, tmp_path):
    oiio = pytest.importorskip("OpenImageIO")
    w, h = 4, 2
    alpha = np.linspace(0.2, 1.0, w * h).reshape(h, w, 1)
    colour = np.broadcast_to(np.array([0.1, 0.5, 2.0]), (h, w, 3))
    data = np.concatenate([colour * alpha, alpha], axis=2).astype(np.float32)   # EXR: premultiplied
    path = str(tmp_path / "float.exr")
    out = oiio.ImageOutput.create(path)
    out.open(path, oiio.ImageSpec(w, h, 4, "float"))
    out.write_image(data)
    out.close()
    _base_scene(bpy)
    image = bpy.data.images.load(path, check_existing=False)
    assert image.is_float and image.alpha_mode == "PREMUL"
    raw = np.empty(len(image.pixels), dtype=np.float32)
    image.pixels.foreach_get(raw)
    # What Blender hands out: the premultiplied buffer, bottom row first.
    np.testing.assert_allclose(raw.reshape(h, w, 4)[::-1], data, atol=1e-6)
    texture = chiaro.addon.export.textures.image_texture(image)
    np.testing.assert_allclose(texture.texels[..., :3], colour, rtol=1e-5)
    np.testing.assert_allclose(texture.texels[..., 3], alpha[..., 0], atol=1e-6)
    assert texture.colorspace == "linear"


# --------------------------------------------------------------------------
# against Cycles
# --------------------------------------------------------------------------

@pytest.mark.parametrize("shape", ["plane", "sphere"])
def test_base_color_texture_matches_cycles(bpy, chiaro, shape, tmp_path):
    scene = _base_scene(bpy)
    image = _save_png(bpy, str(tmp_path / "albedo.png"), _pattern(32), "Albedo")
    mat, bsdf = _material(bpy, "Albedo")
    _image_node(mat, image, "Base Color", bsdf)
    (_add_plane if shape == "plane" else _add_sphere)(bpy, scene, mat)
    value, (core_scene, cycles, covered) = _compare(bpy, chiaro, scene, tmp_path, f"base colour, {shape}")
    assert value >= MIN_PSNR
    # The comparison can fail: the same texture upside down (v -> 1 - v) is far from Cycles.
    material = next(m for m in core_scene.materials if m.name == "Albedo")
    material.diffuse_texture = material.diffuse_texture.viewed(uv_transform=[[1.0, 0.0, 0.0], [0.0, -1.0, 1.0]])
    flipped = chiaro.core.render(core_scene, lighting="cook_torrance", shading="phong", shadows="none").color
    assert _psnr(cycles[..., :3], flipped, covered) < MIN_PSNR - 5


ROUGHNESS_MIN_PSNR = 25.0
ROUGHNESS_GAIN = 2.0


@pytest.mark.parametrize("shape", ["plane", "sphere"])
@pytest.mark.parametrize("view", ["highlight aside", "highlight in view"])
def test_roughness_texture_against_cycles(bpy, chiaro, shape, view, tmp_path):
    """Blinn-Phong (whose highlight has about Cycles' peak, docs/export.md): at least
    ROUGHNESS_MIN_PSNR, and ROUGHNESS_GAIN dB closer to Cycles than the socket's constant
    roughness.  30 dB is not reached: the lecture's lobes are not Cycles' GGX (27.9 / 26.5 dB
    with the highlight aside, 27.3 / 31.4 dB in view, plane / sphere; Cook-Torrance with its own
    alpha_sp = pi / 4: 29.9 / 32.0 dB aside, 27.9 / 36.5 dB in view, where the one alpha_sp
    F0 (s + 8) / 8 of all models gave it 17.8 dB on the plane)."""
    rotation = (30.0, 15.0, 0.0) if view == "highlight aside" else (-40.0, 8.0, 0.0)
    scene = _base_scene(bpy, sun_rotation=rotation)
    y, x = np.mgrid[0:32, 0:32] / 32
    rough = 0.45 + 0.4 * np.sin(2 * math.pi * x)[..., None] * np.ones(3)
    image = _save_png(bpy, str(tmp_path / "rough.png"), rough, "Rough", colorspace="Non-Color")
    mat, bsdf = _material(bpy, "Rough", specular=0.5)
    bsdf.inputs["Base Color"].default_value = (0.5, 0.3, 0.2, 1.0)
    _image_node(mat, image, "Roughness", bsdf)
    (_add_plane if shape == "plane" else _add_sphere)(bpy, scene, mat)
    value, (core_scene, cycles, covered) = _compare(bpy, chiaro, scene, tmp_path, f"roughness, {shape}, {view}",
                                                    lighting="blinn_phong")
    constant = _without(chiaro, core_scene, cycles, covered, "Rough", "roughness_texture", "blinn_phong")
    print(f"roughness, {shape}, {view}: the socket's constant roughness instead: {constant:.1f} dB")
    core_scene = chiaro.addon.export.export_scene(bpy.context.evaluated_depsgraph_get())
    ct = _psnr(cycles[..., :3], chiaro.core.render(core_scene, lighting="cook_torrance", shading="phong",
                                                    shadows="none").color, covered)
    print(f"roughness, {shape}, {view}: Cook-Torrance (its own alpha_sp = pi / 4): {ct:.1f} dB")
    assert value >= ROUGHNESS_MIN_PSNR
    assert ct >= ROUGHNESS_MIN_PSNR          # 17.8 dB on the plane in view with the one alpha_sp of all models
    assert value >= constant + ROUGHNESS_GAIN


@pytest.mark.parametrize("shape", ["plane", "sphere"])
def test_normal_map_against_cycles(bpy, chiaro, shape, tmp_path):
    scene = _base_scene(bpy)
    y, x = np.mgrid[0:64, 0:64] / 64
    slope_x = 0.35 * np.sin(4 * math.pi * x)
    slope_y = 0.35 * np.cos(4 * math.pi * y)
    n = np.stack([slope_x, slope_y, np.ones_like(x)], axis=2)
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    image = _save_png(bpy, str(tmp_path / "normal.png"), (n + 1) / 2, "Bumps", colorspace="Non-Color")
    mat, bsdf = _material(bpy, "Bumpy")
    _image_node(mat, image, "Normal", bsdf)
    (_add_plane if shape == "plane" else _add_sphere)(bpy, scene, mat)
    value, (core_scene, cycles, covered) = _compare(bpy, chiaro, scene, tmp_path, f"normal map, {shape}")
    assert value >= MIN_PSNR
    assert _without(chiaro, core_scene, cycles, covered, "Bumpy", "normal_texture") < value - 5
