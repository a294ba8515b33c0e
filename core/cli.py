"""``python -m core``: render, compare, shadows, reflections and demo from the command line.

Every subcommand has ``--help``; bad input exits with status 2 and one line
on stderr (no traceback), and is found before any rendering: the output
path and format are checked first, and an option that would be ignored (a
shadow-map option with ``--shadows raytraced``, ``--interpolation`` with flat
shading, ...) is refused rather than silently dropped.  Work longer than a
second shows progress on stderr.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings

from . import budget
from .lighting import MODELS
from .normals import WEIGHTINGS
from .shading import MODES
from .shadows import TECHNIQUES

PROG = "python -m core"


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (no usage block), exit status 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


class _Refused(Exception):
    """An option combination the command refuses (one line, exit 2)."""


class ProgressPrinter:
    """Prints "[ 42%] message" to stderr once the work has taken over a second."""

    def __init__(self, stream=None, delay=1.0):
        self.stream = stream or sys.stderr
        self.start = time.monotonic()
        self.delay = delay
        self.shown = False
        self.last = None

    def __call__(self, fraction, message):
        if time.monotonic() - self.start < self.delay:
            return
        line = f"[{int(round(fraction * 100)):3d}%] {message}"
        if line != self.last:
            end = "\n" if not self.stream.isatty() else ""
            prefix = "\r" if self.stream.isatty() else ""
            self.stream.write(f"{prefix}{line:<40}{end}")
            self.stream.flush()
            self.shown, self.last = True, line

    def close(self):
        if self.shown and self.stream.isatty():
            self.stream.write("\n")
        self.shown = False


def _add_variant_args(p, many):
    nargs = "+" if many else None
    p.add_argument("--lighting", choices=MODELS, nargs=nargs, default=list(MODELS) if many else "phong",
                   help="lighting model(s) (slides 35-39)")
    p.add_argument("--shading", choices=MODES, nargs=nargs, default=list(MODES) if many else "phong",
                   help="shading mode(s) (slides 52-55)")
    p.add_argument("--shadows", choices=TECHNIQUES, default="none", help="shadow technique")
    p.add_argument("--interpolation", choices=("perspective", "screen"), default=None,
                   help="barycentric interpolation: perspective-correct (default) or screen-space linear; "
                        "not with flat shading")
    p.add_argument("--normal-weighting", choices=WEIGHTINGS, default=None,
                   help="vertex-normal weighting for meshes without normals (slide 50; default area); "
                        "not with flat shading only")
    p.add_argument("--supersampling", type=int, choices=(1, 2, 3, 4), default=1,
                   help="samples per pixel axis, box-filtered")
    p.add_argument("--resolution", type=_resolution, default=None, metavar="WxH",
                   help="override the scene camera's resolution, e.g. 960x540")
    _add_shadow_args(p)


def _integer_in(low, high, odd=False):
    def parse(text):
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if not low <= v <= high:
            raise argparse.ArgumentTypeError(f"must be in [{low}, {high}], got {v}")
        if odd and v % 2 == 0:
            raise argparse.ArgumentTypeError(f"must be odd, got {v}: a PCF filter is centred on the sample's "
                                             "texel; use 1, 3, 5, ...")
        return v
    return parse


def _number_in(low, high):
    def parse(text):
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not low <= v <= high:         # also refuses nan and inf
            raise argparse.ArgumentTypeError(f"must be in [{low:g}, {high:g}], got {text}")
        return v
    return parse


def _add_shadow_args(p):
    # The ranges are core.shadows.shadow_map.read_options's, checked here so that
    # the command fails before it loads or renders anything.
    p.add_argument("--shadow-map-resolution", type=_integer_in(16, 16384), default=None,
                   help="shadow map and PSM resolution in texels, 16..16384 (default 2048)")
    p.add_argument("--cube-resolution", type=_integer_in(16, 16384), default=None,
                   help="cube map face resolution (default: --shadow-map-resolution)")
    p.add_argument("--pcf", type=_integer_in(1, 15, odd=True), default=None,
                   help="PCF filter size in texels, odd: 1 (no filtering), 3, 5, ... 15")
    p.add_argument("--bias-constant", type=_number_in(0.0, 1.0), default=None,
                   help="constant depth bias x the distance to the light (x the fitted box for a sun), "
                        "0..1 (default 2e-4)")
    p.add_argument("--bias-slope", type=_number_in(0.0, 1000.0), default=None,
                   help="slope-scaled depth bias, 0..1000 (default 1)")
    p.add_argument("--volume-mode", choices=("z_pass", "z_fail", "auto"), default=None,
                   help="stencil shadow volume counting order")


# command-line name -> shadow option (core.shadows' OPTIONS keys)
_SHADOW_OPTIONS = (("shadow_map_resolution", "shadow_map_resolution"), ("cube_resolution", "shadow_cube_resolution"),
                   ("pcf", "shadow_pcf"), ("bias_constant", "shadow_bias_constant"),
                   ("bias_slope", "shadow_bias_slope"), ("volume_mode", "volume_mode"))


# the techniques that read each option; given to any other it would be ignored
_MAP_TECHNIQUES = ("shadow_map", "psm")
_OPTION_TECHNIQUES = {"shadow_map_resolution": _MAP_TECHNIQUES, "cube_resolution": _MAP_TECHNIQUES,
                      "pcf": _MAP_TECHNIQUES, "bias_constant": _MAP_TECHNIQUES, "bias_slope": _MAP_TECHNIQUES,
                      "volume_mode": ("shadow_volume",)}


def _shadow_options(args):
    """The shadow options dict of the parsed arguments that were given."""
    return {key: getattr(args, name) for name, key in _SHADOW_OPTIONS if getattr(args, name, None) is not None}


def _flag(name):
    return "--" + name.replace("_", "-")


def _refuse_ignored(args, techniques, shadings):
    """Refuse every option that was given but would not change the output."""
    for name, users in _OPTION_TECHNIQUES.items():
        if getattr(args, name, None) is not None and not any(t in users for t in techniques):
            raise _Refused(f"{_flag(name)} is used only by --shadows {' or '.join(users)}, and the "
                           f"technique(s) here are {', '.join(techniques)}; drop {_flag(name)} or choose one of them")
    if all(s == "flat" for s in shadings):
        for name in ("interpolation", "normal_weighting"):
            if getattr(args, name, None) is not None:
                raise _Refused(f"{_flag(name)} has no effect with flat shading (one face normal, nothing "
                               f"interpolated); drop it or add gouraud / phong shading")


def _refuse_unused_by_scene(args, scene):
    """Refuse the options that this scene is certain to ignore."""
    if getattr(args, "normal_weighting", None) is not None and scene.meshes and \
            all(m.normals is not None for m in scene.meshes):
        raise _Refused("--normal-weighting has no effect: every mesh of the scene has its own normals; drop it")
    if getattr(args, "cube_resolution", None) is not None and not any(light.kind in ("point", "spot")
                                                                       for light in scene.lights):
        raise _Refused("--cube-resolution has no effect: cube maps are for point and spot lights, and the scene "
                       "has none; drop it")


def _variant(args):
    """interpolation and normal_weighting with their defaults filled in."""
    return dict(interpolation=args.interpolation or "perspective", normal_weighting=args.normal_weighting or "area")


def _resolution(text):
    try:
        w, h = (int(v) for v in text.lower().split("x"))
        if w <= 0 or h <= 0:
            raise ValueError
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 960x540, got {text!r}") from None
    return w, h


def _load(args):
    from .scenefile import load_scene
    scene = load_scene(args.scene)
    _refuse_unused_by_scene(args, scene)
    if args.resolution:
        from .scene import Scene
        scene = Scene(scene.meshes, scene.materials, scene.lights, scene.camera.with_resolution(*args.resolution),
                      scene.ambient, scene.depth_cue, scene.environment, scene.ambient_source)
    return scene


def _cmd_render(args, progress):
    from .image import check_output, write_image
    from .render import render
    check_output(args.output)
    _refuse_ignored(args, [args.shadows], [args.shading])
    scene = _load(args)
    # The render and the writing of its image, before any work (core.budget).
    budget.check_render(scene, args.shadows, args.supersampling, _shadow_options(args), output=args.output)
    r = render(scene, lighting=args.lighting, shading=args.shading, shadows=args.shadows, **_variant(args),
               supersampling=args.supersampling, shadow_options=_shadow_options(args), progress=progress,
               threads=args.threads, visibility=args.visibility)
    print(write_image(args.output, r.color, r.alpha))


def _cmd_compare(args, progress):
    from .compare import compare
    from .image import check_output, write_image
    check_output(args.output)
    _refuse_ignored(args, [args.shadows], args.shading)
    scene = _load(args)
    budget.check_grid(scene, args.shadows, args.supersampling, _shadow_options(args), rows=len(args.lighting),
                      columns=len(args.shading), output=args.output)
    c = compare(scene, lighting=args.lighting, shading=args.shading, shadows=args.shadows, **_variant(args),
                supersampling=args.supersampling, shadow_options=_shadow_options(args), progress=progress)
    print(write_image(args.output, c.image))


def _cmd_shadows(args, progress):
    from .explain import sheet
    from .image import check_output
    check_output(args.output)
    check_output(os.path.splitext(args.output)[0] + ".json", extensions=(".json",))
    _refuse_ignored(args, list(args.techniques or sheet.DEFAULT_TECHNIQUES), [args.shading])
    scene = _load(args)
    image_path, json_path = sheet.write_sheet(scene, args.output, techniques=args.techniques,
                                              options=_shadow_options(args), progress=progress,
                                              lighting=args.lighting, shading=args.shading,
                                              supersampling=args.supersampling,
                                              extra={"scene_file": os.path.basename(args.scene)})
    progress.close()
    with open(json_path, encoding="utf-8") as f:
        report = json.load(f)
    if args.json:                  # the report itself on stdout (the same as the file beside the sheet)
        print(json.dumps(report, indent=2))
        return
    for t, entry in report["techniques"].items():
        print(f"{t:14s} {sheet.caption(entry)}" + (f"  ({entry['unavailable']})" if "unavailable" in entry else ""))
    print(image_path)
    print(json_path)


def _cmd_reflections(args, progress):
    from .explain import reflections as sheet
    from .image import check_output
    check_output(args.output)
    json_path = args.json or os.path.splitext(args.output)[0] + ".json"
    check_output(json_path, extensions=(".json",))
    _refuse_ignored(args, [args.shadows], [args.shading])
    scene = _load(args)
    image_path, json_path = sheet.write_sheet(scene, args.output, json_path, lighting=args.lighting,
                                              shading=args.shading, shadows=args.shadows,
                                              supersampling=args.supersampling, shadow_options=_shadow_options(args),
                                              cube_map_resolution=args.cube_map_resolution, progress=progress,
                                              extra={"scene_file": os.path.basename(args.scene)})
    progress.close()
    with open(json_path, encoding="utf-8") as f:
        for kind, entry in json.load(f)["kinds"].items():
            print(f"{kind:12s} {sheet.caption(kind, entry)}")
    print(image_path)
    print(json_path)


def _cmd_demo(args, progress):
    from .compare import compare
    from .demo import demo_scene
    from .image import check_output, write_image
    from .scenefile import save_scene
    if os.path.exists(args.output) and not os.path.isdir(args.output):
        raise _Refused(f"-o {args.output!r} is a file; the demo writes into a folder: give a folder name")
    os.makedirs(args.output, exist_ok=True)
    for name in ("demo_grid.png", "demo_grid.exr"):
        check_output(os.path.join(args.output, name))
    w, h = args.resolution or (384, 288)
    scene = demo_scene(w, h)
    budget.check_grid(scene, args.shadows, output=".png")
    c = compare(scene, shadows=args.shadows, progress=progress,
                title="Chiaro demo: lighting models x shading modes")
    paths = [write_image(os.path.join(args.output, "demo_grid.png"), c.image),
             write_image(os.path.join(args.output, "demo_grid.exr"), c.image),
             save_scene(scene, os.path.join(args.output, "demo_scene.npz"))]
    for p in paths:
        print(p)


def build_parser():
    parser = _Parser(prog=PROG, description="Chiaro: the lecture's local lighting and "
                     "shadow techniques, rendered on the CPU.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    p = sub.add_parser("render", help="render one variant of a scene file to PNG or EXR")
    p.add_argument("scene", help="scene file (.npz) written by core.save_scene or Blender's Export")
    p.add_argument("-o", "--output", required=True, help="output image, .png (sRGB 8-bit) or .exr (linear float)")
    _add_variant_args(p, many=False)
    p.add_argument("--threads", type=_integer_in(0, 4096), default=0, metavar="N",
                   help="threads to spread the render over; 0 (default) = every core; the image is the same for any N")
    p.add_argument("--visibility", choices=("auto", "raster", "embree"), default="auto",
                   help="the camera pass: the rasterizer's z-buffer, one Embree ray per pixel sample, or auto "
                        "(default: rays where the render traces shadow rays anyway); the images differ only on "
                        "edges and depth ties")
    p.set_defaults(func=_cmd_render)

    p = sub.add_parser("compare", help="render lighting models x shading modes into one labelled grid")
    p.add_argument("scene", help="scene file (.npz)")
    p.add_argument("-o", "--output", required=True, help="output grid image (.png or .exr)")
    _add_variant_args(p, many=True)
    p.set_defaults(func=_cmd_compare)

    p = sub.add_parser("shadows", help="all shadow techniques side by side, scored against ray tracing")
    p.add_argument("scene", help="scene file (.npz)")
    p.add_argument("-o", "--output", required=True, help="output sheet image; scores go to the same name .json")
    p.add_argument("--techniques", nargs="+", choices=[t for t in TECHNIQUES if t != "none"], default=None,
                   help="techniques to include (default: all)")
    p.add_argument("--resolution", type=_resolution, default=None, metavar="WxH")
    p.add_argument("--lighting", choices=MODELS, default="phong", help="lighting model of every cell")
    p.add_argument("--shading", choices=MODES, default="phong", help="shading mode of every cell")
    p.add_argument("--supersampling", type=int, choices=(1, 2, 3, 4), default=1)
    p.add_argument("--json", action="store_true",
                   help="print the JSON report (scores, soft scores, timings) instead of the one-line scores; "
                        "it is written beside the sheet either way")
    _add_shadow_args(p)
    p.set_defaults(func=_cmd_shadows)

    p = sub.add_parser("reflections", help="environment map, reflection cube map and ray-traced mirror side by "
                                          "side, scored against the mirror")
    p.add_argument("scene", help="scene file (.npz)")
    p.add_argument("-o", "--output", required=True, help="output sheet image (.png or .exr)")
    p.add_argument("--json", default=None, help="scores file (.json; default: the sheet's name with .json)")
    p.add_argument("--resolution", type=_resolution, default=None, metavar="WxH")
    p.add_argument("--lighting", choices=MODELS, default="blinn_phong",
                   help="lighting model of every cell (default blinn_phong, the add-on's default; Blender's "
                        "Principled materials reflect their surroundings by Schlick's Fresnel of F0 in every "
                        "model)")
    p.add_argument("--shading", choices=MODES, default="phong", help="shading mode of every cell")
    p.add_argument("--shadows", choices=TECHNIQUES, default="raytraced",
                   help="shadow technique of the view, the cube maps and the mirrors' hits (default raytraced)")
    p.add_argument("--supersampling", type=int, choices=(1, 2, 3, 4), default=1)
    p.add_argument("--cube-map-resolution", type=_integer_in(4, 4096), default=256,
                   help="texels per cube-map face side, 4..4096 (default 256)")
    _add_shadow_args(p)
    p.set_defaults(func=_cmd_reflections)

    p = sub.add_parser("demo", help="render the built-in demo scene's comparison grid (PNG and EXR)")
    p.add_argument("-o", "--output", default="out", help="output folder (default: out)")
    p.add_argument("--resolution", type=_resolution, default=None, metavar="WxH", help="per cell (default 384x288)")
    p.add_argument("--shadows", choices=TECHNIQUES, default="none")
    p.set_defaults(func=_cmd_demo)
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    # Warnings (a mesh that cannot cast shadow volumes, ...) as one line each, no source excerpt.
    # (Restored on the way out: main() may be called from a program that keeps running.)
    formatwarning = warnings.formatwarning
    warnings.formatwarning = lambda message, category, *a, **k: f"{PROG} {args.command}: warning: {message}\n"
    progress = ProgressPrinter()
    try:
        return _run(args, progress)
    finally:
        warnings.formatwarning = formatwarning


def _run(args, progress):
    from .image import ImageIOError
    from .render import Cancelled
    from .scene import SceneError
    from .shadows import ShadowUnavailable
    try:
        args.func(args, progress)
    except (SceneError, ImageIOError, ShadowUnavailable, _Refused, ValueError, OSError) as exc:
        return _fail(progress, args, exc)
    except MemoryError:
        return _fail(progress, args, "not enough memory for this render; lower --resolution, --supersampling "
                                     "or --shadow-map-resolution")
    except (KeyboardInterrupt, Cancelled):
        progress.close()
        print(f"{PROG} {args.command}: cancelled", file=sys.stderr)
        return 130
    except Exception as exc:  # a defect of Chiaro: still one line, and the type to report
        return _fail(progress, args, f"internal error ({type(exc).__name__}: {exc}); please report it")
    progress.close()
    return 0


def _fail(progress, args, message):
    progress.close()
    text = " ".join(str(message).split())        # one line, whatever the message holds
    print(f"{PROG} {args.command}: error: {text}", file=sys.stderr)
    return 2
