"""Shape stacking: build the tallest tower from shapes known only from pictures (paper §4.4, appendix C.3; reference §6).

Importing this package chooses MuJoCo's headless OpenGL backend (`gl.py`) before any of its
modules imports `mujoco`, which reads the choice once, at its own import.
"""

from actgen.envs.stacking import gl  # noqa: F401
