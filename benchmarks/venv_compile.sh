#!/bin/bash
# The venv step of `make report` with and without pip's bytecode compilation, and what a job's imports then
# cost (issue 27, docs/benchmarks.md "Not adopted: pip install --no-compile"). Run on an idle machine:
#   benchmarks/venv_compile.sh [TMPDIR]
set -u
T=${1:-/tmp}
LOCK=$(cd "$(dirname "$0")/.." && pwd)/environment.lock
IMPORTS="import torch, torchrl.data, torchrl.modules, torchrl.objectives, tensordict, gymnasium, mujoco, pandas, pyarrow.parquet, statsmodels.api, scipy.stats, matplotlib.pyplot"
echo "PYTHONDONTWRITEBYTECODE=${PYTHONDONTWRITEBYTECODE:-unset}"
for flags in "" "--no-compile"; do
  d=$T/venv_compile${flags:+_nc}; rm -rf "$d"; s=$(date +%s.%N)
  python3 -m venv "$d" && "$d/bin/pip" install --quiet --upgrade pip 2>/dev/null \
    && "$d/bin/pip" install --quiet $flags -r "$LOCK" 2>/dev/null
  e=$(date +%s.%N); echo "venv ${flags:-(compiled)}: $(echo "$e - $s" | bc) s"
  for i in 1 2; do
    s=$(date +%s.%N); "$d/bin/python" -c "$IMPORTS" 2>/dev/null; e=$(date +%s.%N)
    echo "  a train job's imports, run $i: $(echo "$e - $s" | bc) s"
  done
  rm -rf "$d"
done
