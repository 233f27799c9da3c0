# A small design for the smoke workflow test (tests/test_workflow.py): Minitab's 8-run 2^(7-4)
# fraction instead of the 32-run one, so the whole DAG runs in minutes on 2 cores.
design:
  generators: minitab
  runs: 8
calibration:              # keep `hexpipe calibrate` (issue 26) to seconds in the smoke run
  studies: 4
  bootstrap_reps: 10
