"""The simulation: the robot's MuJoCo model (robot), the Hopf CPG (cpg), the RL environment (env) and the
open-loop nominal gait (gait, ``hexpipe sim``). Nothing here imports torch."""
