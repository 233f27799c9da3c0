"""hexpipe: which observations does an RL-controlled CPG hexapod need? A designed experiment, end to end."""

__version__ = "0.1.0"
