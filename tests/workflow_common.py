"""What the workflow tests share: the repository, the venv's executables and a snakemake runner."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
ENV = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}"}

# The smoke run's study: the smoke preset on Minitab's 8-run 2^(7-4) design, as the SLURM test uses, so
# the whole DAG runs in minutes (16 design cells plus the validation cells). The 32-run design's DAG is
# covered by the dry run of the thesis preset (tests/test_workflow_dag.py).
SMALL_DESIGN = REPO / "tests" / "data" / "small_design.yaml"
CONFIG = [str(REPO / "config" / "design.yaml"), str(SMALL_DESIGN)]


def snakemake(workdir: Path, *args: str, configfiles: list[str] | None = None, **kw) -> subprocess.CompletedProcess:
    """snakemake on REPO's Snakefile in ``workdir`` with ``configfiles`` (default: the repo's config)."""
    files = configfiles or [str(REPO / "config" / "design.yaml")]
    cmd = [str(BIN / "snakemake"), "-s", str(REPO / "Snakefile"), "-d", str(workdir), "--configfile", *files, *args]
    return subprocess.run(cmd, env=ENV, capture_output=True, text=True, **kw)


def report_results(html: str) -> dict:
    """The results table Snakemake's HTML report embeds (``var results = {...}``): path -> record with
    its caption, labels and mime_type."""
    m = re.search(r"var results = (?=\{)", html)
    assert m, "no results table in the report"
    return json.JSONDecoder().raw_decode(html[m.end() :])[0]
