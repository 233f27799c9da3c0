#!/usr/bin/env bash
# Run by Snakemake once, inside the new conda environment of workflow/envs/hexpipe.yaml: installs hexpipe
# itself from the repository the workflow runs from (HEXPIPE_SOURCE, set by workflow/rules/common.smk),
# editable and without dependencies, as `make venv` does (they are the environment's pins).
set -euo pipefail
pip install --quiet --no-deps --no-build-isolation -e "${HEXPIPE_SOURCE:?set by workflow/rules/common.smk}"
