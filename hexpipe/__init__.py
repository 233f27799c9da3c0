"""hexpipe: which observations does an RL-controlled CPG hexapod need? A designed experiment, end to end."""

__version__ = "0.1.0"

import os as _os

# MuJoCo picks its OpenGL backend when first imported; EGL renders offscreen without a display.
_os.environ.setdefault("MUJOCO_GL", "egl")

#: The gymnasium id of the hexapod env (hexpipe.sim.env), registered on ``import hexpipe`` so that
#: ``gymnasium.make(ENV_ID)`` works without importing hexpipe.sim.env first (the entry point is a string:
#: MuJoCo is imported only when the env is made).
ENV_ID = "hexpipe/HexapodTrajectory-v0"
#: The env's reward forms (hexpipe.sim.env docstring, "Rewards"); here so that config checks need no MuJoCo.
REWARD_FORMS = ("thesis", "ts_weighted")


def _register_env() -> None:
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        # the passive env checker on; no max_episode_steps: the env's time limit is in seconds at a
        # preset-dependent control_dt (hexpipe.sim.env docstring, "Registration")
        gymnasium.register(id=ENV_ID, entry_point="hexpipe.sim.env:HexapodTrajectoryEnv", disable_env_checker=False)


_register_env()
