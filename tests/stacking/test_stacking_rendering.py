"""Headless rendering: the backend chosen before MuJoCo is imported, and what each backend draws."""

from __future__ import annotations

import ctypes.util
import os
import subprocess
import sys

import numpy as np
import pytest

FRAME_SCRIPT = """
import sys
import numpy as np
from actgen.envs.stacking import gl
from actgen.envs.stacking.env import StackingEnv
env = StackingEnv(observation="image")
obs, _ = env.reset(seed=0)
obs, *_ = env.step({"index": 0, "x": np.zeros(1, dtype=np.float32)})
np.save(sys.argv[1], obs)
print(gl.BACKEND)
"""


def render_in_fresh_process(tmp_path, name: str, mujoco_gl: str | None) -> tuple[str, np.ndarray]:
    environment = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    if mujoco_gl is not None:
        environment["MUJOCO_GL"] = mujoco_gl
    path = tmp_path / f"{name}.npy"
    done = subprocess.run([sys.executable, "-c", FRAME_SCRIPT, str(path)], env=environment, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip().splitlines()[-1], np.load(path)


def test_a_headless_backend_is_chosen_when_mujoco_gl_is_unset(tmp_path):
    backend, obs = render_in_fresh_process(tmp_path, "auto", None)
    assert backend in ("egl", "osmesa")
    assert obs.shape == (4, 84, 84) and obs[-1].max() > 0


@pytest.mark.skipif(not (ctypes.util.find_library("OSMesa") and ctypes.util.find_library("EGL")), reason="needs both EGL and OSMesa")
def test_egl_and_osmesa_draw_the_same_frame(tmp_path):
    _, egl = render_in_fresh_process(tmp_path, "egl", "egl")
    _, osmesa = render_in_fresh_process(tmp_path, "osmesa", "osmesa")
    assert np.abs(egl.astype(int) - osmesa).mean() < 1.0


def test_a_backend_that_cannot_render_is_a_one_line_user_error(tmp_path):
    environment = {**os.environ, "MUJOCO_GL": "glfw", "DISPLAY": ""}
    command = ["-m", "actgen.cli", "datasets", "--env", "stacking", "--preset", "smoke", "--run", str(tmp_path), "--quiet"]
    done = subprocess.run([sys.executable, *command], env=environment, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    messages = [line for line in done.stderr.splitlines() if line.startswith("actgen: error:")]
    assert len(messages) == 1, done.stderr
    assert "cannot render with MuJoCo's glfw OpenGL backend" in messages[0]
