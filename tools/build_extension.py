"""Build and validate Chiaro's Blender extension zip.

Usage (from the repository root, with the project's virtual environment)::

    .venv/bin/python tools/build_extension.py [--output-dir build]

1. Downloads every wheel that ``blender_manifest.toml`` lists and that is not
   yet in the wheels folder (``pip download``, unmodified wheels from PyPI;
   the folder is a cache kept out of version control).
2. Builds the zip with Blender's own extension tool (``blender_ext.py build``,
   which ships inside the ``bpy`` package, so no Blender binary is needed).
3. Validates the built zip with the same tool (``blender_ext.py validate``).
4. Prints the zip's path as the last line of its output.

Also importable: :func:`build` returns the zip's path.
"""

from __future__ import annotations

import argparse
import glob
import importlib.util
import os
import re
import subprocess
import sys
import tomllib

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MANIFEST = os.path.join(ROOT, "blender_manifest.toml")

# A wheel's file name: name-version(-build)?-python-abi-platform.whl (PEP 427).
_WHEEL_RE = re.compile(
    r"^(?P<name>[^-]+)-(?P<version>[^-]+)(-\d[^-]*)?-(?P<python>[^-]+)-(?P<abi>[^-]+)-(?P<platform>[^-]+)\.whl$"
)


class BuildError(RuntimeError):
    """The extension could not be built; the message says why and what to do."""


def read_manifest(path=MANIFEST):
    with open(path, "rb") as fh:
        return tomllib.load(fh)


def find_blender_ext():
    """Path of Blender's ``blender_ext.py`` inside the installed ``bpy`` package.

    The environment variable ``CHIARO_BLENDER_EXT`` overrides the search.
    """
    override = os.environ.get("CHIARO_BLENDER_EXT")
    if override:
        if not os.path.isfile(override):
            raise BuildError(f"CHIARO_BLENDER_EXT={override!r} is not a file; point it to blender_ext.py")
        return override
    spec = importlib.util.find_spec("bpy")  # finds the module without importing it (imports are heavy)
    if spec is None or not spec.origin:
        raise BuildError(
            "the bpy module is not installed in this Python; run with the project's .venv python "
            "(pip install bpy) or set CHIARO_BLENDER_EXT to Blender's blender_ext.py"
        )
    bpy_dir = os.path.dirname(spec.origin)
    found = sorted(glob.glob(os.path.join(bpy_dir, "*", "scripts", "addons_core", "bl_pkg", "cli", "blender_ext.py")))
    if not found:
        raise BuildError(f"no blender_ext.py found under {bpy_dir}; set CHIARO_BLENDER_EXT to its path")
    return found[-1]


def _download_wheel(filename, wheels_dir):
    """Download one wheel named in the manifest with ``pip download``."""
    m = _WHEEL_RE.match(filename)
    if m is None:
        raise BuildError(f"manifest wheel {filename!r} is not a wheel file name (name-version-python-abi-platform.whl)")
    python = m["python"]  # e.g. cp311
    if not python.startswith("cp") or not python[2:].isdigit():
        raise BuildError(f"manifest wheel {filename!r}: unsupported python tag {python!r} (expected cpXY)")
    py_version = f"{python[2]}.{python[3:]}"
    cmd = [
        sys.executable, "-m", "pip", "download", f"{m['name']}=={m['version']}",
        "--no-deps", "--only-binary=:all:", "--python-version", py_version,
        "--implementation", "cp", "--abi", m["abi"], "-d", wheels_dir, "--quiet",
    ]
    # A compressed tag set (a.b) names several platforms; pip accepts each.
    for platform in m["platform"].split("."):
        cmd += ["--platform", platform]
    print(f"downloading {filename}", flush=True)
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0 or not os.path.isfile(os.path.join(wheels_dir, filename)):
        raise BuildError(
            f"could not download {filename} with pip (exit {proc.returncode}):\n{proc.stderr.strip()}\n"
            f"put the wheel into {wheels_dir} by hand, or check the network access to PyPI"
        )


def ensure_wheels(manifest, wheels_dir):
    """Make sure every wheel of the manifest is in ``wheels_dir``; return their paths."""
    paths = []
    for rel in manifest.get("wheels", []):
        rel_dir, filename = os.path.split(rel)
        if os.path.normpath(rel_dir) != "wheels":
            raise BuildError(f"manifest wheel {rel!r} must be under ./wheels/")
        os.makedirs(wheels_dir, exist_ok=True)
        path = os.path.join(wheels_dir, filename)
        if not os.path.isfile(path):
            _download_wheel(filename, wheels_dir)
        paths.append(path)
    return paths


def _run_tool(blender_ext, args):
    proc = subprocess.run([sys.executable, blender_ext, *args], capture_output=True, text=True)
    return proc.returncode, (proc.stdout + proc.stderr).strip()


def build(output_dir=None, *, quiet=False):
    """Download the wheels, build the zip, validate it; return the zip's path."""
    output_dir = os.path.abspath(output_dir or os.path.join(ROOT, "build"))
    manifest = read_manifest()
    # The manifest names ./wheels/...: that folder is the download cache.
    ensure_wheels(manifest, os.path.join(ROOT, "wheels"))
    blender_ext = find_blender_ext()
    os.makedirs(output_dir, exist_ok=True)
    zip_path = os.path.join(output_dir, f"{manifest['id']}-{manifest['version']}.zip")
    if os.path.exists(zip_path):
        os.remove(zip_path)
    code, out = _run_tool(blender_ext, ["build", "--source-dir", ROOT, "--output-filepath", zip_path])
    if not quiet and out:
        print(out, flush=True)
    if code != 0 or not os.path.isfile(zip_path):
        raise BuildError(f"blender_ext.py build failed (exit {code}):\n{out}")
    code, out = _run_tool(blender_ext, ["validate", zip_path])
    if not quiet and out:
        print(out, flush=True)
    if code != 0:
        raise BuildError(f"blender_ext.py validate rejected {zip_path} (exit {code}):\n{out}")
    return zip_path


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--output-dir", default=None, help="where the zip goes (default: build/)")
    args = parser.parse_args(argv)
    try:
        zip_path = build(args.output_dir)
    except BuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(zip_path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
