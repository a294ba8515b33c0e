"""Chiaro's settings stored in the .blend file.

Three property groups, each registered as a ``chiaro`` pointer:

- ``Scene.chiaro`` (:class:`ChiaroSceneSettings`): the Render properties
  (lighting model, shading mode, shadow technique and its parameters,
  vertex-normal weighting, interpolation, depth cueing, ambient,
  supersampling) and the choices of the Compare operator.
- ``Material.chiaro`` (:class:`ChiaroMaterialSettings`): an optional override
  of the lecture's material parameters that ``addon/export.py`` otherwise
  derives from the Principled BSDF.
- ``Light.chiaro`` (:class:`ChiaroLightSettings`): the attenuation mode
  (Blender's inverse-square or the lecture's constant / linear / quadratic
  coefficients) and a spot's falloff (its Blend or the lecture's exponent).

Each tooltip first says what the setting does, in a Blender user's words,
then gives the lecture's term or formula and its slide, so that a student
with the slides finds the formula behind each control.  Names are short
enough for Blender's default Properties width (labels take 40% of it).  ``render_options`` turns
the scene settings into keyword arguments of :func:`core.render`, in one
place for the final render, the viewport and the Compare operator.
"""

import math

import bpy
from bpy.props import (
    BoolProperty,
    EnumProperty,
    FloatProperty,
    FloatVectorProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

# --------------------------------------------------------------------------
# choices, shared with the operators (their arguments mirror these)
# --------------------------------------------------------------------------

# (identifier, name, description, number): the number is the bit of the
# ENUM_FLAG variants used by the Compare choices.
LIGHTING_ITEMS = (
    ("phong", "Phong",
     "Highlight that is brightest where the view meets the light's mirror direction: "
     "specular C_l alpha_sp (r.v)^s with r = 2 n n^T (l - p) - (l - p) (slide 35)", 1),
    ("blinn_phong", "Blinn-Phong",
     "Highlight from the half vector between light and view, rounder at grazing angles "
     "than Phong's: specular C_l alpha_sp (n.h)^s, h = (w_l + w_v) / |w_l + w_v| (slide 37)", 2),
    ("cook_torrance", "Cook-Torrance",
     "Physically based highlight of a rough surface of tiny mirror facets, brighter at "
     "grazing angles: C_l alpha_sp F D G / (pi (n.l)(n.v)) with Schlick's Fresnel F, the "
     "facet distribution D (roughness m) and geometric attenuation G (slides 38-39)", 4),
)

SHADING_ITEMS = (
    ("flat", "Flat",
     "One colour per face: the lighting is evaluated once per face; shows the "
     "Mach banding effect (flat shading, slides 52-53)", 1),
    ("gouraud", "Gouraud",
     "Smooth colours: the lighting is evaluated at the vertices and the colours are "
     "interpolated over each triangle; highlights inside a face get lost (slide 54)", 2),
    ("phong", "Phong",
     "Smooth and exact: the normals are interpolated over each triangle and the lighting "
     "is evaluated per pixel (Phong shading, slide 55; not the Phong lighting model)", 4),
)

SHADOW_ITEMS = (
    ("none", "None", "No shadows: every light reaches every point (local lighting only)", 1),
    ("raytraced", "Ray Traced",
     "Exact hard shadows: one ray from each visible point to each light (Embree); "
     "the reference the other techniques are scored against", 2),
    ("shadow_map", "Shadow Map",
     "Shadows from a depth image seen from each light: a point is in shadow if it is "
     "farther from the light than the stored depth; its texels show as jagged edges "
     "(slides 77-81)", 4),
    ("psm", "Perspective Shadow Map",
     "A shadow map taken after the camera's perspective (in normalized device "
     "coordinates), so that shadows near the camera get more texels (slides 82-95)", 8),
    ("shadow_volume", "Shadow Volume",
     "Exact shadows from the casters' silhouette edges extruded away from the light: a "
     "point is in shadow where the stencil count of volume faces is not zero (slides 63-76)", 16),
)

# The Compare operator's shadow choices: every technique but "none" (the
# shadow sheet scores techniques against the ray-traced shadows).
COMPARE_SHADOW_ITEMS = tuple(item for item in SHADOW_ITEMS if item[0] != "none")

SHADOW_FILTER_ITEMS = (
    ("pcf", "PCF",
     "A light with a size casts the hard shadow of its centre, filtered by PCF Radius "
     "(as before lights had a size)"),
    ("pcf_sized", "Sized PCF",
     "Soft shadows of one width: percentage-closer filtering over the penumbra a blocker halfway "
     "to the light would cast (the light's size seen from the receiver); as wide at a post's foot "
     "as at its top"),
    ("pcss", "PCSS",
     "Soft shadows that harden where the blocker touches the receiver (contact hardening): a "
     "blocker search finds the blockers' mean depth, then the filter is as wide as the penumbra "
     "it casts (percentage-closer soft shadows, Fernando 2005; default)"),
)

VOLUME_MODE_ITEMS = (
    ("z_pass", "Z-Pass",
     "Count the shadow-volume faces in front of each visible point (the depth test "
     "passes); wrong where the camera is inside a shadow volume (slide 71)"),
    ("z_fail", "Z-Fail",
     "Count the faces behind each visible point (the depth test fails); needs capped "
     "volumes, but works with the camera inside a shadow volume (slide 72, Carmack's reverse)"),
    ("auto", "Auto",
     "Z-Pass where the camera is outside every shadow volume, Z-Fail where "
     "it is inside one"),
)

NORMAL_WEIGHTING_ITEMS = (
    ("uniform", "Uniform", "Every adjacent face counts the same: the vertex normal is the "
     "average of the face normals (slide 50)"),
    ("area", "Area",
     "Large faces count more: the face normals are weighted by face area, "
     "sum of p_i x p_(i+1) (slide 50)"),
    ("inverse_area", "Inverse Area",
     "Small faces count more, so that small faces near sharp features keep "
     "their direction: weights 1 / face area (slide 50)"),
    ("angle", "Opening Angle",
     "Each face counts by its corner's angle at the vertex, independent of how "
     "the faces are triangulated (slide 50)"),
)

INTERPOLATION_ITEMS = (
    ("perspective", "Perspective",
     "Perspective-correct: attributes follow the surface, interpolated with "
     "barycentric coordinates in object space, corrected for the perspective divide "
     "(slides 56-58)"),
    ("screen", "Screen Space",
     "Attributes interpolated linearly across the screen (bilinear scan-line "
     "interpolation, slide 57): cheaper, visibly wrong on large triangles "
     "seen at an angle"),
)

DISTRIBUTION_ITEMS = (
    ("beckmann", "Beckmann",
     "The facet slopes of Cook-Torrance's paper: D = exp(-(tan a / m)^2) / (m^2 cos^4 a) (slide 39)"),
    ("gaussian", "Gaussian",
     "Facet slopes with a Gauss distribution, as Torrance and Sparrow had them (slide 39)"),
)

COMPARE_MODE_ITEMS = (
    ("lighting_shading", "Lighting x Shading",
     "A grid of images: one row per lighting model, one column per shading mode"),
    ("shadows", "Shadow Techniques",
     "One image per shadow technique, each with its score against ray-traced shadows "
     "and where it differs from them"),
    ("reflections", "Reflections",
     "The reflective materials as environment map, reflection cube map and ray-traced mirror, "
     "each with its error against the mirror"),
)

ATTENUATION_ITEMS = (
    ("inverse_square", "Inverse Square",
     "Light falls off physically with distance, 1 / d^2, so that Chiaro matches "
     "Cycles' direct light (default)"),
    ("lecture", "Lecture",
     "Fall-off from the coefficients below: att(p, l) = 1 / (constant + linear d + "
     "quadratic d^2) with d = |p - l| (slide 40; the constant term is OpenGL's addition)"),
)

SPOT_FALLOFF_ITEMS = (
    ("blend", "Blend",
     "Fade the light over the cone's edge by the spot's Blend, with the smooth step "
     "Cycles uses, so the edge is as soft as in Cycles (default)", 0),
    ("exponent", "Exponent",
     "Fade the light towards the cone's edge by the lecture's spotlight factor "
     "(d^T (p - l) / |p - l|)^f, hard at the edge (slide 41)", 1),
)

AMBIENT_SOURCE_ITEMS = (
    ("world", "World",
     "C_A is the world's colour: its Background Color x Strength, so a black world "
     "gives black shadows, as in Cycles' direct light (default; slides 27-29)"),
    ("constant", "Constant C_A",
     "C_A is the constant below, the lecture's global ambient intensity "
     "(slides 27-29)"),
)


# File paths that may start with '//' (relative to the .blend): Blender 4.5+
# wants this said (older versions accept it silently and lack the option).
PATH_OPTIONS = ({"PATH_SUPPORTS_BLEND_RELATIVE"}
                if bpy.types.Property.bl_rna.properties.get("is_path_supports_blend_relative") is not None
                else set())


def identifiers(items):
    """The identifiers of an items tuple, in order."""
    return [item[0] for item in items]


# --------------------------------------------------------------------------
# scene
# --------------------------------------------------------------------------

class ChiaroSceneSettings(bpy.types.PropertyGroup):
    """Render settings of the Chiaro engine and choices of Chiaro: Compare."""

    lighting: EnumProperty(
        name="Lighting",
        description="How surfaces reflect the lights: the lighting model that computes the "
                    "diffuse and specular terms C_d and C_sp (slides 26-39)",
        items=LIGHTING_ITEMS,
        default="blinn_phong",
    )
    shading: EnumProperty(
        name="Shading",
        description="How smooth surfaces look: where the lighting is evaluated and what is "
                    "interpolated over a triangle (slides 51-58)",
        items=SHADING_ITEMS,
        default="phong",
    )
    distribution: EnumProperty(
        name="Distribution",
        description="How the tiny facets of a rough surface are tilted, which shapes the "
                    "highlight: D in the Cook-Torrance specular term (slide 39)",
        items=DISTRIBUTION_ITEMS,
        default="beckmann",
    )
    shadows: EnumProperty(
        name="Shadows",
        description="How shadows are computed: exact (ray tracing, shadow volumes) or from "
                    "a depth image seen from each light (shadow maps) (slides 59-95)",
        items=SHADOW_ITEMS,
        default="raytraced",
    )

    # -- shadow parameters -------------------------------------------------
    shadow_map_resolution: IntProperty(
        name="Resolution",
        description="Sharper shadow edges at higher values, more memory and time: width and "
                    "height in texels of each light's shadow map (and of each cube-map face of a "
                    "point light); the finite resolution gives jaggies (slide 81)",
        default=1024, min=16, soft_max=4096, max=16384,
    )
    shadow_constant_bias: FloatProperty(
        name="Constant Bias",
        description="Removes shadow acne (dark speckles on lit surfaces); too much lets shadows "
                    "detach from their casters: a depth offset, as a fraction of the distance "
                    "to the light (of the lit area's size for a sun), added before the "
                    "shadow-map comparison (slide 80)",
        default=2e-4, min=0.0, max=1.0, soft_max=0.01, precision=5, step=0.001,
    )
    shadow_slope_bias: FloatProperty(
        name="Slope Bias",
        description="Removes shadow acne on surfaces lit at grazing angles: an extra depth offset "
                    "of this many texels times tan(theta), theta the angle between the normal and "
                    "the light (slide 80)",
        default=1.0, min=0.0, max=1000.0, soft_max=10.0,
    )
    shadow_pcf_radius: IntProperty(
        name="PCF Radius",
        description="Softens the shadow map's jagged edges: percentage-closer filtering averages "
                    "the shadow test over (2 r + 1) x (2 r + 1) texels (0 = one hard test)",
        default=0, min=0, max=7,
    )
    soft_shadow_rays: IntProperty(
        name="Soft Rays",
        description="Smoother penumbrae at higher values, proportionally slower: the shadow rays "
                    "per pixel towards a light with a size (an area light, a point or spot light's "
                    "Radius, a sun's Angle); S is the fraction of them that reach the light. Hard "
                    "lights always take one ray. 256 rays are Compare's converged reference",
        default=16, min=1, soft_max=256, max=4096,
    )
    soft_shadow_adaptive: BoolProperty(
        name="Adaptive Rays",
        description="Faster soft shadows: every other soft-shadow ray goes first, and where all of "
                    "them agree (fully lit or fully shadowed) the rest are not traced; only the "
                    "penumbra takes every ray. A sliver of the light that all first rays miss is "
                    "lost. Compare's converged reference always traces every ray",
        default=True,
    )
    soft_shadow_seed: IntProperty(
        name="Seed",
        description="Changes the pattern of the soft-shadow rays (their rotation per pixel), "
                    "not their number: another seed gives another, equally likely noise",
        default=0, min=0, max=2 ** 31 - 1,
    )
    terminator_offset: FloatProperty(
        name="Terminator",
        description="Removes the blocky shadow edge of smooth-shaded low-poly meshes, where the "
                    "smooth shading fades out but the flat faces turn away from the light: near "
                    "that edge the shadow is taken on the smooth surface the vertex normals "
                    "describe (Hanika's offset). The faces it affects are those lit at a cosine "
                    "below this, as Cycles' Shadow Terminator Geometry Offset (0.1 there too); "
                    "0 takes every shadow on the flat faces",
        default=0.1, min=0.0, max=1.0,
    )
    shadow_filter: EnumProperty(
        name="Soft Filter",
        description="How shadow maps soften the shadow of a light with a size (an area light, a "
                    "point or spot light's Radius, a sun's Angle); lights without a size are "
                    "filtered by PCF Radius whatever this says",
        items=SHADOW_FILTER_ITEMS,
        default="pcss",
    )
    pcss_search_samples: IntProperty(
        name="Search Taps",
        description="Fewer blocker mistakes at higher values, slower: the shadow-map texels PCSS "
                    "reads per pixel to find the blockers between it and the light",
        default=16, min=1, soft_max=128, max=1024,
    )
    pcss_filter_samples: IntProperty(
        name="Filter Taps",
        description="Smoother penumbrae at higher values, slower: the shadow-map texels the soft "
                    "filters (Sized PCF and PCSS) average per pixel",
        default=32, min=1, soft_max=256, max=4096,
    )
    shadow_volume_mode: EnumProperty(
        name="Counting",
        description="Which shadow-volume faces the stencil buffer counts: in front of the "
                    "visible point or behind it; matters when the camera is inside a shadow "
                    "(slides 69-72)",
        items=VOLUME_MODE_ITEMS,
        default="auto",
    )
    shadow_volume_light_samples: IntProperty(
        name="Light Samples",
        description="Lights with a size (area lights, a point or spot Radius, a sun's Angle): the number "
                    "of points on the light whose hard shadow volumes are averaged into the soft shadow; "
                    "more is smoother and slower (each point costs one volume). Lights without a size "
                    "cast one volume",
        default=8, min=1, max=256, soft_max=64,
    )

    # -- geometry ------------------------------------------------------------
    normal_weighting: EnumProperty(
        name="Normals",
        description="How smooth-shaded meshes get their vertex normals: how the adjacent "
                    "face normals are weighted when the mesh has no normals of its own (slide 50)",
        items=NORMAL_WEIGHTING_ITEMS,
        default="area",
    )
    interpolation: EnumProperty(
        name="Interpolation",
        description="How colours and normals are blended across a triangle: following the "
                    "surface or linearly on the screen (slides 56-58)",
        items=INTERPOLATION_ITEMS,
        default="perspective",
    )

    # -- lighting ------------------------------------------------------------
    ambient_source: EnumProperty(
        name="Ambient",
        description="Where the ambient intensity C_A of the ambient term C_A alpha_a comes from",
        items=AMBIENT_SOURCE_ITEMS,
        default="world",
    )
    ambient: FloatVectorProperty(
        name="Ambient",
        description="C_A when Ambient is Constant C_A: the global ambient intensity, one "
                    "constant for the whole scene that stands in for indirect light; the "
                    "ambient term is C_A alpha_a (slides 27-29)",
        subtype="COLOR", size=3, min=0.0, soft_max=1.0,
        default=(0.05, 0.05, 0.05),
    )
    use_depth_cue: BoolProperty(
        name="Depth Cueing",
        description="Fade distant objects into a colour, like haze: "
                    "C_final = b C_orig + (1 - b) C_DC (slide 44)",
        default=False,
    )
    depth_cue_color: FloatVectorProperty(
        name="Colour",
        description="The colour distant objects fade into: C_DC (grey-blue in the lecture, slide 44)",
        subtype="COLOR", size=3, min=0.0, soft_max=1.0,
        default=(0.5, 0.6, 0.7),
    )
    depth_cue_near: FloatProperty(
        name="Near",
        description="Objects closer to the camera than this are not faded (b = B_max); the fade "
                    "grows linearly up to Far (slide 44)",
        default=1.0, min=0.0, unit="LENGTH",
    )
    depth_cue_far: FloatProperty(
        name="Far",
        description="Objects farther from the camera than this are faded the most (b = B_min, slide 44)",
        default=100.0, min=0.0, unit="LENGTH",
    )
    depth_cue_b_min: FloatProperty(
        name="B Min",
        description="How much of an object's own colour is left at Far and beyond (0 = only the "
                    "fade colour): B_min, the smallest weight b (slide 44)",
        default=0.0, min=0.0, max=1.0,
    )
    depth_cue_b_max: FloatProperty(
        name="B Max",
        description="How much of an object's own colour is kept at Near and closer (1 = all of "
                    "it): B_max, the largest weight b (slide 44)",
        default=1.0, min=0.0, max=1.0,
    )
    use_pass_shadow: BoolProperty(
        name="Shadow Passes",
        description="Write one render pass \"Shadow <light name>\" per light, 1 where the light "
                    "reaches and 0 in its shadow, for the compositor: the shadow term S(p, l)",
        default=True,
    )
    supersampling: IntProperty(
        name="Anti-Aliasing",
        description="Smooths jagged edges and shadow borders: renders n x n samples per pixel "
                    "and averages them (n^2 times the work)",
        default=1, min=1, max=4,
    )

    # -- Compare ---------------------------------------------------------------
    compare_mode: EnumProperty(
        name="Compare",
        description="What Compare puts side by side: lighting models by shading modes, or the "
                    "shadow techniques",
        items=COMPARE_MODE_ITEMS,
        default="lighting_shading",
    )
    compare_lighting: EnumProperty(
        name="Lighting Models",
        description="The lighting models Compare renders, one row of the grid each",
        items=LIGHTING_ITEMS,
        options={"ENUM_FLAG"},
        default={"phong", "blinn_phong", "cook_torrance"},
    )
    compare_shading: EnumProperty(
        name="Shading Modes",
        description="The shading modes Compare renders, one column of the grid each",
        items=SHADING_ITEMS,
        options={"ENUM_FLAG"},
        default={"flat", "gouraud", "phong"},
    )
    compare_shadows: EnumProperty(
        name="Shadow Techniques",
        description="The shadow techniques Compare renders, each scored against ray-traced shadows",
        items=COMPARE_SHADOW_ITEMS,
        options={"ENUM_FLAG"},
        default={"raytraced", "shadow_map", "psm", "shadow_volume"},
    )
    compare_filepath: StringProperty(
        name="Save To",
        description="Also save the comparison image to this file (.png or .exr; '//' = next to "
                    "the .blend file); empty = keep it only as the Image 'Chiaro Comparison'",
        default="",
        subtype="FILE_PATH",
        options=PATH_OPTIONS,
    )
    compare_resolution_percentage: IntProperty(
        name="Cell Size",
        description="Size of each image of the comparison, in percent of the scene's render "
                    "resolution (after its own percentage); smaller is faster",
        default=50, min=1, max=100, subtype="PERCENTAGE",
    )

    def shadow_options(self):
        """The shadow techniques' parameters as ``core.render(shadow_options=...)``
        (the keys of core.shadows.shadow_map, .psm, .volume, .raytrace and
        the shadow loop's own, core.shadows.technique.COMMON_OPTIONS)."""
        return {
            "shadow_map_resolution": int(self.shadow_map_resolution),
            "shadow_bias_constant": float(self.shadow_constant_bias),
            "shadow_bias_slope": float(self.shadow_slope_bias),
            "shadow_pcf": 2 * int(self.shadow_pcf_radius) + 1,
            "volume_mode": str(self.shadow_volume_mode),
            "soft_shadow_rays": int(self.soft_shadow_rays),
            "soft_shadow_seed": int(self.soft_shadow_seed),
            "soft_shadow_adaptive": bool(self.soft_shadow_adaptive),
            # Blender stores float32: 0.1 would reach core as 0.10000000149 (not core's default).
            "terminator_offset": round(float(self.terminator_offset), 6),
            "volume_light_samples": int(self.shadow_volume_light_samples),
            "shadow_filter": str(self.shadow_filter),
            "pcss_search_samples": int(self.pcss_search_samples),
            "pcss_filter_samples": int(self.pcss_filter_samples),
        }

    def render_options(self):
        """Keyword arguments of :func:`core.render` for these settings.

        Returns
        -------
        dict
            ``lighting``, ``shading``, ``shadows``, ``interpolation``,
            ``normal_weighting``, ``supersampling``, ``distribution`` and
            ``shadow_options``.
        """
        return {
            "lighting": str(self.lighting),
            "shading": str(self.shading),
            "shadows": str(self.shadows),
            "interpolation": str(self.interpolation),
            "normal_weighting": str(self.normal_weighting),
            "supersampling": int(self.supersampling),
            "distribution": str(self.distribution),
            "shadow_options": self.shadow_options(),
        }


# --------------------------------------------------------------------------
# material and light (read by addon/export.py)
# --------------------------------------------------------------------------

# Material.reflection (core.scene.REFLECTIONS): what the specular term mirrors.
REFLECTION_ITEMS = (
    ("environment", "Environment Map",
     "Mirror the World through the lighting model's own highlight: the world's image pre-filtered by "
     "the specular lobe and looked up along the reflected view direction (environment mapping, slide 98)"),
    ("cube_map", "Cube Map",
     "Mirror the rest of the scene as seen from the object's centre: a cube map rendered by Chiaro, "
     "used as the object's environment (reflection mapping, slide 98); the World where none is rendered"),
    ("mirror", "Traced Mirror",
     "Mirror the scene exactly, ray-traced: one ray per pixel along the reflected view direction, shaded by local "
     "lighting where it hits (the reference for the cube map); the World where none is traced"),
    ("none", "None",
     "Mirror nothing: the highlight shows the lamps only, and the world lights the surface through "
     "the ambient term (the lecture's local lighting)"),
)


class ChiaroMaterialSettings(bpy.types.PropertyGroup):
    """Explicit lecture material parameters; used when ``use_override`` is on,
    otherwise export.py maps the Principled BSDF to them."""

    use_override: BoolProperty(
        name="Override",
        description="Use the values below for Chiaro instead of the ones derived from the "
                    "material's Principled BSDF",
        default=False,
    )
    ambient: FloatVectorProperty(
        name="Ambient",
        description="How much of the scene's ambient light the surface reflects: alpha_a, "
                    "multiplied with the scene's C_A (slide 29)",
        subtype="COLOR", size=3, min=0.0, soft_max=1.0,
        default=(0.8, 0.8, 0.8),
    )
    diffuse: FloatVectorProperty(
        name="Diffuse",
        description="The surface's colour under direct light, the same from every view: the "
                    "diffuse (Lambert) reflectance alpha_d in C_d = C_l alpha_d max(n.l, 0) (slides 30-32)",
        subtype="COLOR", size=3, min=0.0, soft_max=1.0,
        default=(0.8, 0.8, 0.8),
    )
    specular: FloatVectorProperty(
        name="Specular",
        description="The colour and strength of the highlight: the specular reflectance "
                    "alpha_sp of Phong and Blinn-Phong, and Cook-Torrance's specular factor unless it "
                    "has its own (slides 33-39)",
        subtype="COLOR", size=3, min=0.0, soft_max=1.0,
        default=(0.5, 0.5, 0.5),
    )
    use_specular_ct: BoolProperty(
        name="CT Specular",
        description="Give Cook-Torrance its own specular factor (below) instead of Specular. Its f "
                    "already holds F0 (in F) and a normalized D, so the peak that suits Phong and "
                    "Blinn-Phong makes it far too bright; the Principled BSDF export uses pi/4",
        default=False,
    )
    specular_ct: FloatVectorProperty(
        name="CT Specular",
        description="Cook-Torrance's own specular factor alpha_sp in C_sp = C_l alpha_sp f (n.l) (slide 38). "
                    "pi/4 (0.785) makes it the microfacet BRDF Cycles renders, with light units as "
                    "Chiaro's (the light carries Lambert's 1/pi)",
        subtype="COLOR", size=3, min=0.0, soft_max=1.0,
        default=(math.pi / 4.0,) * 3,
    )
    environment_fresnel: BoolProperty(
        name="Env. Fresnel",
        description="Phong and Blinn-Phong reflect the world with Schlick's Fresnel of F0 (from F0 "
                    "head-on to white at grazing angles), their lobe only blurring it, as the "
                    "Principled BSDF export does; off: with their own Specular and lobe (lamps are lit "
                    "the lecture's way either way)",
        default=False,
    )
    shininess: FloatProperty(
        name="Shininess",
        description="Higher values give a smaller, sharper highlight (Phong and Blinn-Phong): "
                    "the specular exponent s (slides 35-37)",
        default=32.0, min=0.0, soft_max=512.0,
    )
    roughness: FloatProperty(
        name="Roughness",
        description="Higher values give a wider, dimmer highlight (Cook-Torrance): the "
                    "surface roughness m of the facet distribution D (slide 39)",
        default=0.3, min=0.001, max=1.0,
    )
    f0: FloatVectorProperty(
        name="F0",
        description="How much light the surface mirrors head-on (Cook-Torrance; about 0.04 for "
                    "plastics, the base colour for metals): F_lambda in Schlick's Fresnel "
                    "F = F0 + (1 - F0)(1 - cos theta)^5 (slide 39)",
        subtype="COLOR", size=3, min=0.0, max=1.0,
        default=(0.04, 0.04, 0.04),
    )
    reflection: EnumProperty(
        name="Reflection",
        description="What the specular highlight mirrors besides the lamps (slide 98); used with or "
                    "without the override",
        items=REFLECTION_ITEMS,
        default="environment",
    )


class ChiaroLightSettings(bpy.types.PropertyGroup):
    """Lecture-specific light parameters, read by export.py."""

    attenuation_mode: EnumProperty(
        name="Attenuation",
        description="How the light of point and spot lights gets weaker with distance: "
                    "att(p, l) (slide 40)",
        items=ATTENUATION_ITEMS,
        default="inverse_square",
    )
    attenuation_constant: FloatProperty(
        name="Constant",
        description="Fall-off that does not depend on distance: the constant coefficient of "
                    "att(p, l) = 1 / (constant + linear d + quadratic d^2) (slide 40)",
        default=1.0, min=0.0,
    )
    attenuation_linear: FloatProperty(
        name="Linear",
        description="Fall-off in proportion to distance; can look more pleasing with local "
                    "lighting's crude ambient term: the linear coefficient att_lin (slide 40)",
        default=0.0, min=0.0,
    )
    attenuation_quadratic: FloatProperty(
        name="Quadratic",
        description="Fall-off with the distance squared, the physical one: the quadratic "
                    "coefficient att_quad (slide 40)",
        default=1.0, min=0.0,
    )
    use_spot_exponent: BoolProperty(
        name="Lecture Spot Exponent",
        description="Fade the spot by the lecture's exponent f instead of its Blend (what "
                    "Spot Falloff shows and sets)",
        default=False,
    )
    # The choice is stored in use_spot_exponent (files saved before the choice
    # existed keep theirs); this enum shows it as the two named options.
    spot_falloff: EnumProperty(
        name="Spot Falloff",
        description="How the light fades towards the edge of the spot's cone",
        items=SPOT_FALLOFF_ITEMS,
        get=lambda self: 1 if self.use_spot_exponent else 0,
        set=lambda self, value: setattr(self, "use_spot_exponent", value == 1),
    )
    spot_exponent: FloatProperty(
        name="Spot Exponent",
        description="Higher values concentrate the spot's light towards its axis: the exponent "
                    "f in spot(p, l) = (d^T (p - l) / |p - l|)^f (slide 41)",
        default=1.0, min=0.0, soft_max=128.0,
    )


_CLASSES = (ChiaroSceneSettings, ChiaroMaterialSettings, ChiaroLightSettings)

# (ID type, settings class): each gets a ``chiaro`` pointer.
_POINTERS = (
    (bpy.types.Scene, ChiaroSceneSettings),
    (bpy.types.Material, ChiaroMaterialSettings),
    (bpy.types.Light, ChiaroLightSettings),
)


def register():
    for cls in _CLASSES:
        bpy.utils.register_class(cls)
    for id_type, cls in _POINTERS:
        id_type.chiaro = PointerProperty(type=cls, name="Chiaro")


def unregister():
    for id_type, _cls in reversed(_POINTERS):
        del id_type.chiaro
    for cls in reversed(_CLASSES):
        bpy.utils.unregister_class(cls)
