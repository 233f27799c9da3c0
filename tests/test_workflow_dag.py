"""The Snakemake workflow's DAG (issues 5, 14, 16): dry runs of the thesis preset and the SLURM profile,
config errors at start, and which cells a changed setting retrains."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest
from workflow_common import BIN, CONFIG, ENV, REPO, snakemake

pytestmark = [pytest.mark.slow, pytest.mark.timeout(1800)]


def test_dry_run_of_the_thesis_preset_lists_320_training_cells(tmp_path):
    """The 32-run design's whole DAG (the smoke run uses the 8-run one): 32 runs x 10 replicants."""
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


# ------------------------------------------------------------------- validation cells (issue 25)
def _finished_analysis(work: Path, overlay: dict, top_k: list[str]) -> None:
    """A smoke study of the 8-run design whose every stage up to the analysis checkpoint looks finished
    (files newer than their inputs), with ``top_k`` as the analysis's predicted top sets."""
    import json
    import os

    import yaml

    from hexpipe import results as L
    from hexpipe.config import load_config
    from hexpipe.doe.design import design_from_config

    (work / "overlay.yaml").write_text(yaml.safe_dump({"preset": "smoke", **overlay}))
    files = [*CONFIG, str(work / "overlay.yaml")]
    r = snakemake(work, "-n", "--", "results/smoke/tables/cells.parquet", configfiles=files)  # writes config.yaml
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    cfg = load_config(CONFIG[0])
    cfg["design"].update(generators="minitab", runs=8)
    sets = list(design_from_config(cfg["design"]).table()["observations"])
    res = work / "results" / "smoke"
    rels = [L.DESIGN, L.ALIASES]
    rels += [
        f"{L.cell_dir(o, k)}/{f}" for o in sets for k in range(2) for f in (L.CELL_META, L.CELL_EPISODES, L.CELL_AGENT)
    ]
    rels += [f"{L.cell_dir(o, k)}/{L.CELL_PATHS}" for o in sets for k in range(2)]
    rels += [L.CELLS_TABLE, L.CURVES_TABLE, L.PATHS_TABLE, *L.analysis_tables("exp"), L.MODEL]
    t = os.stat(res / L.CONFIG).st_mtime + 10
    for i, rel in enumerate(rels):
        p = res / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps({"top_k": top_k}) if rel == L.MODEL else "")
        os.utime(p, (t + i, t + i))
    return sets


def _validation_jobs(work: Path) -> tuple[set[str], set[str]]:
    """(design cells, validation cells) a dry run of the validation cells table would train."""
    files = [*CONFIG, str(work / "overlay.yaml")]
    r = snakemake(work, "-n", "--", "results/smoke/tables/validation_cells.parquet", configfiles=files)
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    design = set(re.findall(r"output: results/smoke/cells/([^/]+/rep\d+)/cell.json", r.stdout))
    valid = set(re.findall(r"output: results/smoke/validation/([^/]+/rep\d+)/cell.json", r.stdout))
    assert "train_validation_cell" in r.stdout or not valid
    return design, valid


@pytest.mark.timeout(900)
def test_fresh_validation_trains_new_cells_and_reuse_the_thesis_ones(tmp_path):
    """Issue 25: by default every top set, a design run included, trains fresh replicants under
    validation/ (never the design's cells); validation.mode reuse (the thesis's protocol) trains only the
    top sets that are not design runs, under cells/, and scores a design run from its own cells."""
    fresh, reuse, counted = tmp_path / "fresh", tmp_path / "reuse", tmp_path / "counted"
    for d in (fresh, reuse, counted):
        d.mkdir()
    sets = _finished_analysis(fresh, {}, [])
    top = [sets[3], "ABCDEF", "BC"]
    assert top[0] in sets and not set(top[1:]) & set(sets)
    _finished_analysis(fresh, {}, top)
    design, valid = _validation_jobs(fresh)
    assert design == set() and valid == {f"{o}/rep{k}" for o in top for k in range(2)}  # smoke: 2 replicants

    _finished_analysis(reuse, {"validation": {"mode": "reuse"}}, top)
    design, valid = _validation_jobs(reuse)
    assert valid == set() and design == {f"{o}/rep{k}" for o in top[1:] for k in range(2)}

    # an integer number of replicants (a multiple of the design's 2) overrides the preset's
    _finished_analysis(counted, {"presets": {"smoke": {"validation": {"replicants": 4}}}}, top)
    assert _validation_jobs(counted)[1] == {f"{o}/rep{k}" for o in top for k in range(4)}
