# A small study for the SLURM test (tests/test_slurm.py): the smoke preset on Minitab's 8-run
# 2^(7-4) design instead of the 32-run one, so a 2-CPU test cluster finishes it in minutes.
preset: smoke
design:
  generators: minitab
  runs: 8
presets:
  smoke:
    episodes: 10          # a few more episodes than smoke's 6, so a cell can be caught mid-training
