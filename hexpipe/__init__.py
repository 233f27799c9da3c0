"""hexpipe: which observations does an RL-controlled CPG hexapod need? A designed experiment, end to end."""

__version__ = "0.1.0"

import os as _os

# MuJoCo picks its OpenGL backend when first imported; EGL renders offscreen without a display.
_os.environ.setdefault("MUJOCO_GL", "egl")
