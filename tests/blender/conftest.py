"""Fixtures of the Blender tests (the bpy module, Blender 4.2+ in-process).

The tests use Chiaro as a user would: the session builds the extension zip
with ``tools/build_extension.py`` once, installs it into a temporary user
folder (``BLENDER_USER_RESOURCES``, set before bpy is imported, so that no
real Blender configuration is read or written) and enables it; every test
uses the installed package ``bl_ext.user_default.chiaro``.

Fixtures
--------
bpy : the bpy module (skips the tests when it is not installed).
chiaro_zip : path of the built zip.
chiaro : the installed and enabled extension package (``bl_ext.user_default.chiaro``);
    its modules are ``chiaro.addon.export``, ``chiaro.core`` and so on.
empty_file : a fresh empty .blend (``wm.read_homefile(use_empty=True)``); returns bpy.context.scene.
simple_scene : ``empty_file`` plus a ground plane, a cube, a point light and a camera,
    rendered by Chiaro at 64 x 48 (see :func:`build_simple_scene`).
tmp_blend : saves the current file into the test's tmp_path and returns its path ('//' paths work).
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import sys
import tempfile

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))

# Blender reads its user folder when bpy is imported: point it at a temporary
# one first.  (Importing bpy anywhere before this conftest would defeat it.)
if "bpy" not in sys.modules:
    _USER_RESOURCES = tempfile.mkdtemp(prefix="chiaro-blender-user-")
    os.environ["BLENDER_USER_RESOURCES"] = _USER_RESOURCES
else:  # pragma: no cover - a plugin imported bpy first
    _USER_RESOURCES = os.environ.get("BLENDER_USER_RESOURCES")

HAVE_BPY = importlib.util.find_spec("bpy") is not None

# The tests import their helpers from blender_support (beside this file).
if HERE not in sys.path:
    sys.path.insert(0, HERE)

from blender_support import build_simple_scene, install_extension  # noqa: E402


def pytest_collection_modifyitems(config, items):
    for item in items:
        if "tests/blender" in str(item.fspath).replace(os.sep, "/"):
            item.add_marker(pytest.mark.blender)


def pytest_sessionfinish(session, exitstatus):
    if _USER_RESOURCES and _USER_RESOURCES.startswith(tempfile.gettempdir()):
        shutil.rmtree(_USER_RESOURCES, ignore_errors=True)


@pytest.fixture(scope="session")
def bpy():
    if not HAVE_BPY:
        pytest.skip("the bpy module is not installed (pip install bpy)")
    import bpy as bpy_module

    return bpy_module


@pytest.fixture(scope="session")
def chiaro_zip(bpy, tmp_path_factory):
    sys.path.insert(0, os.path.join(ROOT, "tools"))
    try:
        import build_extension
    finally:
        sys.path.pop(0)
    out = tmp_path_factory.mktemp("build")
    try:
        return build_extension.build(str(out), quiet=True)
    except build_extension.BuildError as exc:
        pytest.fail(f"building the extension failed: {exc}")


@pytest.fixture(scope="session")
def chiaro(bpy, chiaro_zip):
    module = install_extension(bpy, chiaro_zip)
    yield module


@pytest.fixture
def empty_file(bpy, chiaro):
    bpy.ops.wm.read_homefile(use_empty=True)
    return bpy.context.scene


@pytest.fixture
def simple_scene(bpy, empty_file):
    return build_simple_scene(bpy)


@pytest.fixture
def tmp_blend(bpy, tmp_path):
    def save(name="scene.blend"):
        path = str(tmp_path / name)
        bpy.ops.wm.save_as_mainfile(filepath=path)
        return path

    return save
