"""Selects MuJoCo's headless OpenGL backend before anything imports mujoco.

MuJoCo reads ``MUJOCO_GL`` once, when it is first imported, so this module must run before it:
``moka_rt/sim/__init__.py`` imports it first, and so does every ``moka_rt.sim`` module. A value
the user has set (``osmesa``, ``glfw``) is kept. :func:`new_context` picks the backend from the
variable itself, so rendering still works headless when something imported mujoco earlier.
"""

import importlib
import os

DEFAULT_BACKEND = "egl"
"""GPU-less servers and CI have EGL (through Mesa) but no display."""

os.environ.setdefault("MUJOCO_GL", DEFAULT_BACKEND)

_BACKEND_MODULES = {"egl": "mujoco.egl", "osmesa": "mujoco.osmesa", "glfw": "mujoco.glfw"}


def new_context(width: int, height: int):
    """A new offscreen OpenGL context of the ``MUJOCO_GL`` backend (``egl`` by default)."""
    backend = os.environ.get("MUJOCO_GL", DEFAULT_BACKEND).lower().strip()
    module = importlib.import_module(_BACKEND_MODULES.get(backend, "mujoco.glfw"))
    return module.GLContext(width, height)
