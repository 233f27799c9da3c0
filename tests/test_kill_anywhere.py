"""A workflow that survives being killed anywhere (issue 29 item 6; `make test-cluster`'s tier, run by CI).

A smoke study (the 8-run design of tests/workflow_common.py) is SIGKILLed — snakemake and every job it
started, the whole process group — at three seeded random moments, and resumed each time with the
README's command (`--unlock`, then `snakemake -j2 --rerun-incomplete ... report`). Its tables, model,
cells and report summary must be identical to those of an uninterrupted study run beside it. While the
uninterrupted study runs, a second snakemake on the same directory is refused and changes nothing.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from workflow_common import BIN, CONFIG, ENV, REPO

pytestmark = [pytest.mark.endurance, pytest.mark.timeout(3000)]

KILLS = 3
WALL_COLUMNS = re.compile(r"^(wall_seconds|seconds_.*)$")


def command(work: Path, *extra: str) -> list[str]:
    return [str(BIN / "snakemake"), "-s", str(REPO / "Snakefile"), "-d", str(work), "--configfile", *CONFIG,
            "-j2", "--config", "preset=smoke", *extra]  # fmt: skip


def resume_command(work: Path) -> list[str]:
    """The README's resume: `snakemake -j2 --rerun-incomplete ... report` (after `--unlock`)."""
    return command(work, "--rerun-incomplete", "--", "report")


def without_wall(df: pd.DataFrame) -> pd.DataFrame:
    return df.drop(columns=[c for c in df.columns if WALL_COLUMNS.match(c)]).reset_index(drop=True)


def summary_section(html: str) -> str:
    start = html.index('id="summary"')
    return html[start : html.index("<section", start + 1)] if "<section" in html[start + 1 :] else html[start:]


@pytest.fixture(scope="module")
def studies(tmp_path_factory):
    """(uninterrupted workdir, killed-and-resumed workdir, kills that landed, the refused second run)."""
    calm, hurt = tmp_path_factory.mktemp("calm"), tmp_path_factory.mktemp("hurt")
    log = open(calm / "run.log", "w")
    ref = subprocess.Popen(resume_command(calm), env=ENV, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    lock = calm / ".snakemake" / "locks"
    deadline = time.time() + 120
    while time.time() < deadline and not (lock.is_dir() and any(lock.iterdir())):
        time.sleep(0.2)
    second = subprocess.run(resume_command(calm), env=ENV, capture_output=True, text=True, timeout=300)
    rng = np.random.default_rng(29)
    landed = 0
    for delay in rng.uniform(10, 120, KILLS):
        p = subprocess.Popen(resume_command(hurt), env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             start_new_session=True)  # fmt: skip
        try:
            p.wait(timeout=delay)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
            landed += 1
        u = subprocess.run(command(hurt, "--unlock"), env=ENV, capture_output=True, text=True)
        assert u.returncode == 0, u.stderr[-2000:]
    last = subprocess.run(resume_command(hurt), env=ENV, capture_output=True, text=True)
    assert last.returncode == 0, (last.stdout + last.stderr)[-4000:]
    assert ref.wait(timeout=2400) == 0, (calm / "run.log").read_text()[-4000:]
    log.close()
    return calm / "results" / "smoke", hurt / "results" / "smoke", landed, second


def test_a_second_snakemake_on_a_running_study_is_refused(studies):
    calm, _, _, second = studies
    assert second.returncode != 0 and "lock" in (second.stdout + second.stderr).lower()
    assert (calm / "report.html").is_file()  # and the first run finished as if alone


def test_kills_landed_mid_study(studies):
    _, _, landed, _ = studies
    assert landed >= 2  # the seeded moments fall inside a smoke study's minutes on any machine we run


def test_every_cell_is_identical_to_the_uninterrupted_studys(studies):
    calm, hurt, _, _ = studies
    mine = sorted(p.relative_to(hurt) for p in hurt.rglob("episodes.parquet"))
    theirs = sorted(p.relative_to(calm) for p in calm.rglob("episodes.parquet"))
    assert mine == theirs and len(mine) >= 16 + 6
    for rel in mine:
        pd.testing.assert_frame_equal(
            without_wall(pd.read_parquet(hurt / rel)), without_wall(pd.read_parquet(calm / rel))
        )
        a, b = (
            json.loads((hurt / rel.parent / "cell.json").read_text()),
            json.loads((calm / rel.parent / "cell.json").read_text()),
        )
        assert a["final_average_reward"] == b["final_average_reward"] and a["seed"] == b["seed"], rel


def test_tables_model_and_report_numbers_are_identical(studies):
    calm, hurt, _, _ = studies
    for rel in ("tables/cells.parquet", "tables/validation.parquet", "tables/validation_cells.parquet",
                *sorted(str(p.relative_to(calm)) for p in (calm / "analysis").glob("*.parquet"))):  # fmt: skip
        pd.testing.assert_frame_equal(
            without_wall(pd.read_parquet(hurt / rel)), without_wall(pd.read_parquet(calm / rel)), obj=rel
        )
    m1, m2 = (json.loads((r / "analysis" / "model.json").read_text()) for r in (hurt, calm))
    assert m1 == m2
    assert summary_section((hurt / "report.html").read_text()) == summary_section((calm / "report.html").read_text())
