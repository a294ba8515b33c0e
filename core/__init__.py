"""Chiaro's core: a pure Python/NumPy renderer of the lecture "Light and Shadow".

It never imports bpy; the Blender extension in ``addon/`` exports scenes to
it.  The public API is re-exported here and documented in the README.
"""

from .scene import (Camera, DepthCue, DirectionalLight, Material, Mesh, PointLight, Scene, SceneError,
                    SpotLight)
from .scenefile import SceneFileError, load_scene, save_scene
from .render import Cancelled, Renderer, Result, render

__version__ = "0.1.0"

__all__ = [
    "Camera", "DepthCue", "DirectionalLight", "Material", "Mesh", "PointLight", "Scene", "SceneError",
    "SpotLight", "SceneFileError", "load_scene", "save_scene", "Cancelled", "Renderer", "Result", "render",
    "compare", "difference",
]


def __getattr__(name):
    # compare pulls in the image and grid modules; load it on first use.
    if name in ("compare", "difference"):
        from . import compare as _compare
        return getattr(_compare, name)
    raise AttributeError(f"module 'core' has no attribute {name!r}")
