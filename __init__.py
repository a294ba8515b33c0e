# SPDX-License-Identifier: GPL-3.0-or-later
"""Chiaro: the lecture's real-time lighting, shading and shadow techniques
side by side on a Blender scene.

This file is the Blender extension's entry point (see blender_manifest.toml):
Blender imports the package and calls ``register()``.  The Blender side
lives in ``addon/``; the renderer in ``core/`` never imports bpy.  Importing
this package does not import bpy (``addon`` is loaded by ``register``), so a
test runner or ``python -m core`` can pass through it outside Blender.
"""


def register():
    from .addon import register as _register

    _register()


def unregister():
    from .addon import unregister as _unregister

    _unregister()
