"""The headless OpenGL backend MuJoCo renders with, chosen before `mujoco` is imported.

MuJoCo reads `MUJOCO_GL` once, when it is first imported. If the user set it, it is kept;
otherwise the first of these that the machine has is chosen: EGL (Mesa's software renderer, or a
GPU's driver), then OSMesa. Import this module before `mujoco` (every stacking module that uses
MuJoCo does).
"""

from __future__ import annotations

import ctypes.util
import os
import sys

from actgen.errors import UserError

HEADLESS_BACKENDS = (("egl", "EGL"), ("osmesa", "OSMesa"))
"""MUJOCO_GL values in order of preference, with the library each needs."""


def choose_backend() -> str:
    """Set `MUJOCO_GL` (and `PYOPENGL_PLATFORM`) to a headless backend unless set; the backend MuJoCo will use."""
    chosen = os.environ.get("MUJOCO_GL", "").strip().lower()
    if chosen:
        return chosen
    if "mujoco" in sys.modules:
        return "glfw (mujoco was imported before actgen could choose a headless backend)"
    for backend, library in HEADLESS_BACKENDS:
        if ctypes.util.find_library(library):
            os.environ["MUJOCO_GL"] = backend
            os.environ.setdefault("PYOPENGL_PLATFORM", backend)
            return backend
    return "glfw (no EGL or OSMesa library found)"


def rendering_error(error: Exception) -> UserError:
    """The one-line error for a renderer that could not be created."""
    return UserError(
        f"cannot render with MuJoCo's {BACKEND} OpenGL backend: {error}; install Mesa's EGL (apt-get install libegl1 "
        "libegl-mesa0) or OSMesa (libosmesa6), or set MUJOCO_GL=egl or osmesa before anything imports mujoco"
    )


BACKEND = choose_backend()
