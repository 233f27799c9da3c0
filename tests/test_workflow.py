"""The Snakemake workflow end to end (issue 5): DAG, a killed-and-resumed smoke run, the report.

One smoke run of the whole workflow (`--config preset=smoke`) in a temporary working directory is
shared by the tests here: it is killed (SIGKILL to snakemake and every job it started) once a few cells
have finished, then rerun with `--rerun-incomplete`; the finished cells must not be retrained.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
ENV = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}"}

pytestmark = [pytest.mark.slow, pytest.mark.timeout(1800)]


# The smoke run's study: the smoke preset on Minitab's 8-run 2^(7-4) design, as the SLURM test uses, so
# the whole DAG runs in minutes (16 design cells plus the validation cells). The 32-run design's DAG is
# covered by the dry run of the thesis preset below.
SMALL_DESIGN = REPO / "tests" / "data" / "small_design.yaml"
CONFIG = [str(REPO / "config" / "design.yaml"), str(SMALL_DESIGN)]


def snakemake(workdir: Path, *args: str, configfiles: list[str] | None = None, **kw) -> subprocess.CompletedProcess:
    """snakemake on REPO's Snakefile in ``workdir`` with ``configfiles`` (default: the repo's config)."""
    files = configfiles or [str(REPO / "config" / "design.yaml")]
    cmd = [str(BIN / "snakemake"), "-s", str(REPO / "Snakefile"), "-d", str(workdir), "--configfile", *files, *args]
    return subprocess.run(cmd, env=ENV, capture_output=True, text=True, **kw)


def test_dry_run_of_the_thesis_preset_lists_320_training_cells(tmp_path):
    r = snakemake(tmp_path, "-n", "--config", "preset=thesis", "--", "report")
    assert r.returncode == 0, r.stderr[-3000:]
    counts = {}
    for line in r.stdout.splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[1].isdigit():
            counts[parts[0]] = int(parts[1])
    assert counts["train_cell"] == 320 and counts["evaluate_cell"] == 320
    assert counts["design"] == 1 and counts["analyze"] == 1


def _group_train_cells(tmp_path, cells_per_job: int) -> list[str]:
    """Training cells in the SLURM profile's group jobs, as a dry run lists them (one entry per listing)."""
    env = {**ENV, "HEXPIPE_CELLS_PER_JOB": str(cells_per_job)}
    cmd = [
        str(BIN / "snakemake"),
        "-n",
        "-s",
        str(REPO / "Snakefile"),
        "-d",
        str(tmp_path),
        "--profile",
        str(REPO / "profiles" / "slurm"),
        "--configfile",
        str(REPO / "config" / "design.yaml"),
        str(REPO / "tests" / "data" / "slurm_study.yaml"),
        "--",
        "report",
    ]
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return re.findall(r"output: results/smoke/cells/([^/]+/rep\d+)/cell.json", r.stdout)


def test_slurm_profile_default_submits_every_cell_once(tmp_path):
    # with HEXPIPE_CELLS_PER_JOB=2 Snakemake 9.27.1 lists some cells in two group jobs (docs/cluster.md)
    cells = _group_train_cells(tmp_path, 1)
    assert len(cells) == 16 and len(set(cells)) == 16  # 8 runs x 2 replicants, each in one group job


def test_a_config_typo_fails_at_start_naming_the_key(tmp_path):
    r = snakemake(tmp_path, "-n", "--config", "preset=smoke", "base_sed=3", "--", "report")
    assert r.returncode != 0 and "base_sed" in (r.stdout + r.stderr)
    r = snakemake(tmp_path, "-n", "--config", "preset=huge", "--", "report")
    assert r.returncode != 0 and "huge" in (r.stdout + r.stderr)


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    """(workdir, mtimes of the cells finished before the kill) after a killed and a completed run."""
    work = tmp_path_factory.mktemp("smoke")
    cmd = [
        str(BIN / "snakemake"),
        "-s",
        str(REPO / "Snakefile"),
        "-d",
        str(work),
        "--configfile",
        *CONFIG,
        "-j2",
        "--config",
        "preset=smoke",
        "--",
        "report",
    ]
    log = open(work / "run1.log", "w")
    p = subprocess.Popen(cmd, env=ENV, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    cells = work / "results" / "smoke" / "cells"
    deadline = time.time() + 600
    while time.time() < deadline and len(list(cells.glob("*/rep*/paths.parquet"))) < 4:
        time.sleep(0.5)
    os.killpg(p.pid, signal.SIGKILL)  # snakemake and its running jobs, mid-run
    p.wait()
    log.close()
    # a cell whose evaluation had started was certainly recorded as trained: its training outputs
    # must survive the rerun (an evaluation cut off by the kill may legitimately be redone)
    finished = {
        str(f.relative_to(work)): f.stat().st_mtime_ns
        for d in (done.parent for done in cells.glob("*/rep*/paths.parquet"))
        for f in (d / "cell.json", d / "agent.pt", d / "episodes.parquet")
    }
    assert finished, (work / "run1.log").read_text()[-3000:]
    # a killed snakemake leaves its directory lock behind: --unlock, as the README says
    u = subprocess.run(cmd[:-2] + ["--unlock"], env=ENV, capture_output=True, text=True)
    assert u.returncode == 0, u.stderr[-3000:]
    r = subprocess.run(cmd[:-2] + ["--rerun-incomplete", "--", "report"], env=ENV, capture_output=True, text=True)
    (work / "run2.log").write_text(r.stdout + r.stderr)
    assert r.returncode == 0, (r.stdout + r.stderr)[-5000:]
    return work, finished


def test_smoke_run_writes_every_declared_output(smoke):
    work, _ = smoke
    r = snakemake(work, "--summary", "--config", "preset=smoke", "--", "report", configfiles=CONFIG)
    assert r.returncode == 0, r.stderr[-3000:]
    rows = [line.split("\t") for line in r.stdout.splitlines()[1:] if "\t" in line]
    assert len(rows) > 4 * 16  # every cell's outputs and the stage outputs
    missing = [row[0] for row in rows if not (work / row[0]).exists()]
    assert not missing
    res = work / "results" / "smoke"
    for rel in [
        "design/design.parquet",
        "tables/cells.parquet",
        "analysis/model.json",
        "tables/validation.parquet",
        "follow/follow.parquet",
        "figures/figures.json",
        "report.html",
    ]:
        assert (res / rel).is_file(), rel
    cells = pd.read_parquet(res / "tables" / "cells.parquet")
    assert len(cells) == 16 and cells["observations"].nunique() == 8


def test_the_report_names_the_top_three_sets(smoke):
    work, _ = smoke
    res = work / "results" / "smoke"
    model = json.loads((res / "analysis" / "model.json").read_text())
    html = (res / "report.html").read_text()
    assert len(model["top_k"]) == 3
    for s in model["top_k"]:
        assert (s or "none") in html


def test_killed_run_resumes_without_retraining_finished_cells(smoke):
    work, finished = smoke
    changed = [f for f, m in finished.items() if (work / f).stat().st_mtime_ns != m]
    assert not changed, f"finished before the kill but rewritten by the rerun: {changed}"
    # and the rerun really trained the rest
    logs = (work / "run2.log").read_text()
    assert "rule train_cell" in logs


def test_snakemake_report_collects_the_flagged_outputs(smoke, tmp_path):
    work, _ = smoke
    out = tmp_path / "snakemake-report.html"
    r = snakemake(work, "--config", "preset=smoke", "--report", str(out), configfiles=CONFIG)
    assert r.returncode == 0, r.stderr[-3000:]
    text = out.read_text(errors="replace")
    assert out.stat().st_size > 100_000 and "report.html" in text and "model.json" in text


# ------------------------------------------------------------------------------------- no stale cells
STALE_CELLS = ["none/rep0", "C/rep0"]
STALE_BASE = {
    "preset": "smoke",
    "presets": {"smoke": {"episodes": 2, "episode_seconds": 1.0, "window": 1, "warmup_steps": 16, "minibatch": 16}},
}


def _dry_run_trains(work: Path, overlay: dict) -> set[str]:
    """The training cells a dry run of STALE_CELLS would (re)train with ``overlay`` on the base config."""
    import yaml

    path = work / "overlay.yaml"
    path.write_text(yaml.safe_dump(overlay))
    targets = [f"results/smoke/cells/{c}/cell.json" for c in STALE_CELLS]
    r = snakemake(work, "-n", "--", *targets, configfiles=[CONFIG[0], str(work / "base.yaml"), str(path)])
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    return set(re.findall(r"output: results/smoke/cells/([^/]+/rep\d+)/cell.json", r.stdout))


@pytest.mark.timeout(900)
def test_changing_a_training_setting_retrains_exactly_the_cells_it_changes(tmp_path):
    """Issue 14: every setting that changes what a cell trains is in train_cell's params (the cell's
    fingerprint), so a dry run after changing it lists exactly the affected cells; an analysis or
    evaluation setting, or no change, retrains nothing."""
    import yaml

    (tmp_path / "base.yaml").write_text(yaml.safe_dump(STALE_BASE))
    targets = [f"results/smoke/cells/{c}/cell.json" for c in STALE_CELLS]
    r = snakemake(tmp_path, "-j2", "--", *targets, configfiles=[CONFIG[0], str(tmp_path / "base.yaml")])
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    both, c_only = set(STALE_CELLS), {"C/rep0"}
    cases = [
        ({}, set()),
        ({"analysis": {"alpha": 0.1, "trim_worst": 1}}, set()),
        ({"test_paths": {"seconds": 3.0}}, set()),
        ({"presets": {"smoke": {"episodes": 3}}}, both),
        ({"presets": {"smoke": {"control_dt": 0.05}}}, both),
        ({"ddpg": {"tau": 0.01}}, both),
        ({"ddpg": {"weight_decay": "coupled"}}, both),
        ({"base_seed": 7}, both),
        ({"common_starts": False}, both),
        ({"tilt_scale": 2.0}, c_only),  # scales observation C: the set without C is unchanged
        ({"reward": {"form": "ts_weighted"}}, both),
        ({"reward": {"weights": [50, 5, 50, 50, 500]}}, both),
        ({"reward": {"h_ref": 0.12}}, both),
        ({"reward": {"horizon": 30.0}}, both),
    ]
    for overlay, expected in cases:
        assert _dry_run_trains(tmp_path, overlay) == expected, overlay


def test_a_fold_trains_only_the_new_runs_cells(smoke, tmp_path):
    """Issue 18: design.fold adds the folded half; cells are keyed by observation set, so the runs of
    the first half keep their trained cells and only the new runs' cells are scheduled."""
    from hexpipe.config import load_config
    from hexpipe.doe.design import design_from_config
    from hexpipe.observations import label

    work, _ = smoke
    copy = tmp_path / "work"
    shutil.copytree(work, copy, symlinks=True)  # metadata and mtimes too: the dry run must see the trained cells
    fold = tmp_path / "fold.yaml"
    fold.write_text("design:\n  fold: C\n")
    r = snakemake(copy, "-n", "--config", "preset=smoke", "--", "report", configfiles=[*CONFIG, str(fold)])
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    scheduled = set(re.findall(r"output: results/smoke/cells/([^/]+/rep\d+)/cell.json", r.stdout))
    cfg = load_config(SMALL_DESIGN.parent.parent.parent / "config" / "design.yaml")
    cfg["design"].update(generators="minitab", runs=8, fold="C")
    t = design_from_config(cfg["design"]).table()
    reps = load_config()["presets"]["smoke"]["replicants"]
    new = {f"{label(o)}/rep{k}" for o in t.loc[t["block"] == 2, "observations"] for k in range(reps)}
    assert len(t) == 16 and scheduled >= new
    assert re.search(r"rule design:", r.stdout), "a changed design: block must rewrite the design table"
    assert not scheduled & {f"{label(o)}/rep{k}" for o in t.loc[t["block"] == 1, "observations"] for k in range(reps)}
    bad = tmp_path / "bad.yaml"
    bad.write_text("design:\n  fold: Q\n")
    r = snakemake(copy, "-n", "--config", "preset=smoke", "--", "report", configfiles=[*CONFIG, str(bad)])
    assert r.returncode != 0 and "fold" in (r.stdout + r.stderr)
