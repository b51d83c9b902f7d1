"""Offscreen rendering of MuJoCo scenes with one OpenGL context for the renderer's whole life.

`mujoco.Renderer` binds a new OpenGL context to one model. A stacking env builds a new model every
episode, so this renderer keeps its context and only uploads each new model's meshes and
materials (`use_model`, a few milliseconds), once per model.
"""

from __future__ import annotations

import weakref

import mujoco
import numpy as np
from mujoco import gl_context

from actgen.envs.stacking.gl import rendering_error

MAX_SCENE_GEOMS = 256
"""Room for the decorative geoms MuJoCo adds to a scene, well above the 25 or so bodies drawn."""


class _GLResources:
    """An OpenGL context and the model data uploaded to it, freed together."""

    def __init__(self, context: gl_context.GLContext):
        self.gl = context
        self.model_context: mujoco.MjrContext | None = None

    def replace_model(self, model: mujoco.MjModel) -> mujoco.MjrContext:
        self.gl.make_current()
        self.free_model()
        self.model_context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_50.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self.model_context)
        return self.model_context

    def free_model(self) -> None:
        if self.model_context is not None:
            self.model_context.free()
            self.model_context = None

    def free(self) -> None:
        self.gl.make_current()
        self.free_model()
        self.gl.free()


class SceneRenderer:
    """Renders RGB images of `width` x `height`, upright, of whichever model was last given to `use_model`.

    Its OpenGL resources are freed by `close`, or when it is garbage collected, or at exit (before
    PyOpenGL is torn down, which OSMesa's context otherwise trips over).
    """

    def __init__(self, width: int, height: int):
        self.width = width
        self.height = height
        try:
            context = gl_context.GLContext(width, height)
            context.make_current()
        except Exception as error:  # the backends raise several unrelated types
            raise rendering_error(error) from None
        self._resources = _GLResources(context)
        self._free = weakref.finalize(self, self._resources.free)
        self._option = mujoco.MjvOption()
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._pixels = np.empty((height, width, 3), dtype=np.uint8)
        self._model: mujoco.MjModel | None = None
        self._scene: mujoco.MjvScene | None = None

    def use_model(self, model: mujoco.MjModel) -> None:
        """Upload `model`'s meshes and materials; later renders draw data of this model."""
        if model.vis.global_.offwidth < self.width or model.vis.global_.offheight < self.height:
            raise ValueError(f"the model's offscreen buffer is smaller than {self.width} x {self.height}")
        try:
            self._resources.replace_model(model)
        except mujoco.FatalError as error:  # no usable OpenGL context (such as glfw without a display)
            raise rendering_error(error) from None
        self._scene = mujoco.MjvScene(model, maxgeom=MAX_SCENE_GEOMS)
        self._model = model

    def render(self, data: mujoco.MjData, camera: mujoco.MjvCamera) -> np.ndarray:
        """uint8 [height, width, 3], row 0 at the top."""
        if self._model is None or not self._free.alive:
            raise RuntimeError("render needs a model (use_model) and an open renderer")
        self._resources.gl.make_current()
        context = self._resources.model_context
        mujoco.mjv_updateScene(self._model, data, self._option, None, camera, mujoco.mjtCatBit.mjCAT_ALL.value, self._scene)
        mujoco.mjr_render(self._rect, self._scene, context)
        mujoco.mjr_readPixels(self._pixels, None, self._rect, context)
        return np.flipud(self._pixels).copy()

    def close(self) -> None:
        self._free()


def fixed_camera(model: mujoco.MjModel, name: str) -> mujoco.MjvCamera:
    """The model's camera `name`."""
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
    camera.fixedcamid = model.camera(name).id
    return camera


def orbit_camera(lookat: np.ndarray, radius: float, height: float, angle: float) -> mujoco.MjvCamera:
    """A camera at `height` above `lookat`, `radius` from it horizontally at azimuth `angle` (radians), looking at it."""
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = lookat
    camera.distance = float(np.hypot(radius, height))
    camera.elevation = float(-np.degrees(np.arctan2(height, radius)))
    camera.azimuth = float(np.degrees(angle))
    return camera
