"""The Snakemake workflow's DAG (issues 5, 14, 16, 29): dry runs of the thesis preset and the SLURM
profile, config errors at start, which cells a changed setting retrains, Snakemake's lint, a DAG that
writes nothing while it is parsed, the effective config as a job's output, and Snakemake's report."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest
from workflow_common import BIN, CONFIG, ENV, REPO, report_results, snakemake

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


# --------------------------------------------------------------------- Snakemake's standards (issue 29)
def _files_under(path: Path) -> list[str]:
    return sorted(str(p.relative_to(path)) for p in path.rglob("*") if p.is_file()) if path.exists() else []


def test_snakemake_lint_is_clean(tmp_path):
    """`snakemake --lint` finds nothing: every rule has a log and its software (conda:), no path prefix is
    hard-coded in params, no shell command reads a global, functions live apart from rules."""
    r = snakemake(tmp_path, "--lint")
    assert r.returncode == 0 and "Lints for" not in r.stdout + r.stderr, (r.stdout + r.stderr)[-5000:]


def test_parsing_the_dag_writes_nothing(tmp_path):
    """A dry run and the lint on a fresh working directory leave no file under results/ (the effective
    config used to be written while the DAG was parsed)."""
    for args in (["-n", "--config", "preset=smoke", "--", "report"], ["-n", "--", "report"], ["--lint"]):
        r = snakemake(tmp_path, *args, configfiles=CONFIG)
        assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
        assert _files_under(tmp_path / "results") == [], args
    r = snakemake(tmp_path, "-n", "--config", "preset=smoke", "--", "report", configfiles=CONFIG)
    assert re.search(r"^effective_config\s+1$", r.stdout, re.M), r.stdout[-3000:]  # a job writes it instead


def test_the_effective_config_is_a_job_rerun_only_when_the_config_changes(tmp_path):
    """results/<preset>/config.yaml comes from the effective_config job (`hexpipe config --write`): an
    unchanged rerun touches nothing, a changed analysis setting rewrites it but not the design (whose
    params are its own block), and a changed design block reruns the design."""
    import yaml

    from hexpipe import results as L

    (tmp_path / "overlay.yaml").write_text("preset: smoke\n")
    files = [*CONFIG, str(tmp_path / "overlay.yaml")]
    cfg, design = "results/smoke/config.yaml", "results/smoke/design/design.parquet"
    r = snakemake(tmp_path, "-j1", "--", cfg, design, configfiles=files)
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    written = yaml.safe_load((tmp_path / cfg).read_text())
    assert written["preset"] == "smoke" and written["design"]["runs"] == 8  # the overlays, merged
    assert "tau" in written["ddpg"]  # and the training defaults filled in
    assert (tmp_path / "results/smoke" / L.LOGS / "effective_config.log").is_file()
    mtimes = {f: (tmp_path / f).stat().st_mtime_ns for f in (cfg, design)}

    def jobs(overlay: str) -> set[str]:
        (tmp_path / "change.yaml").write_text(overlay)
        r = snakemake(tmp_path, "-n", "--", cfg, design, configfiles=[*files, str(tmp_path / "change.yaml")])
        assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
        return set(re.findall(r"^rule (\w+):", r.stdout, re.M))

    assert jobs("{}\n") == set()
    assert jobs("analysis:\n  alpha: 0.1\n") == {"effective_config"}
    assert jobs("design:\n  model_order: 2\n") == {"effective_config", "design"}
    r = snakemake(tmp_path, "-j1", "--", cfg, design, configfiles=files)  # the unchanged config: nothing runs
    assert r.returncode == 0 and "Nothing to be done" in r.stdout + r.stderr, (r.stdout + r.stderr)[-3000:]
    assert {f: (tmp_path / f).stat().st_mtime_ns for f in (cfg, design)} == mtimes


def test_the_conda_env_pins_exactly_environment_lock():
    """workflow/envs/hexpipe.yaml (each rule's conda:, for --sdm conda) is the environment `make venv`
    builds: environment.lock's pins, no more and no fewer, and hexpipe itself from its post-deploy script."""
    import yaml

    env = yaml.safe_load((REPO / "workflow" / "envs" / "hexpipe.yaml").read_text())
    pip = next(d["pip"] for d in env["dependencies"] if isinstance(d, dict))
    lock = [
        line.strip()
        for line in (REPO / "environment.lock").read_text().splitlines()
        if line.strip() and not line.startswith("#")
    ]
    assert pip == lock
    assert "python=3.11" in env["dependencies"]
    deploy = (REPO / "workflow" / "envs" / "hexpipe.post-deploy.sh").read_text()
    assert 'pip install --quiet --no-deps --no-build-isolation -e "${HEXPIPE_SOURCE' in deploy
    assert (
        'os.environ.setdefault("HEXPIPE_SOURCE", workflow.basedir)'
        in (REPO / "workflow" / "rules" / "common.smk").read_text()
    )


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
    r = snakemake(work, "-j1", "--", "results/smoke/config.yaml", configfiles=files)  # the effective_config job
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


# --------------------------------------------------------------------- Snakemake's report (issue 29)
@pytest.mark.timeout(900)
def test_snakemake_report_has_a_description_and_a_caption_for_every_flagged_output(tmp_path):
    """`snakemake --report` on a study whose every output exists (a smoke study's files, faked after the
    analysis checkpoint): the workflow description (workflow/report/workflow.rst) heads it, every file
    flagged report() has its caption and labels, and Parquet files have Parquet's media type."""
    sets = _finished_analysis(tmp_path, {}, [])
    _finished_analysis(tmp_path, {}, [sets[3], "ABCDEF", "BC"])
    files = [*CONFIG, str(tmp_path / "overlay.yaml")]
    r = snakemake(tmp_path, "-n", "--", "report", configfiles=files)  # the rest of the DAG's outputs
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    for line in re.findall(r"^\s+output: (.+)$", r.stdout, re.M):
        for f in line.split(", "):
            (tmp_path / f).parent.mkdir(parents=True, exist_ok=True)
            (tmp_path / f).write_text("")
    out = tmp_path / "snakemake-report.html"
    r = snakemake(tmp_path, "--report", str(out), configfiles=files)
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    html = out.read_text(errors="replace")
    assert "which sensors does an RL-controlled hexapod need?" in html  # the description's title
    results = report_results(html)
    flagged = {Path(p).name for p in results}
    assert {"config.yaml", "design.parquet", "cells.parquet", "model.json", "validation.parquet"} <= flagged
    assert "report.html" in flagged
    for path, rec in results.items():
        assert rec["caption"].strip() and rec["labels"], f"{path}: no caption or labels"
        if path.endswith(".parquet"):
            assert rec["mime_type"] == "application/vnd.apache.parquet", path
    captions = sorted((REPO / "workflow" / "report").glob("*.rst"))
    assert len(captions) == len(results) + 1  # one per flagged output, and the description


def test_the_workflow_profile_reruns_on_params_not_on_the_shell_string():
    """profiles/default (applied to every run of the Snakefile) leaves out Snakemake's `code` trigger, so a
    hexpipe upgrade that respells a rule's command does not retrain a finished study; `params` (the cells'
    fingerprints) stays (docs/decisions.md, "Rerun triggers")."""
    import yaml

    prof = yaml.safe_load((REPO / "profiles" / "default" / "config.yaml").read_text())
    assert "code" not in prof["rerun-triggers"] and {"params", "mtime", "input"} <= set(prof["rerun-triggers"])
    assert prof["scheduler"] == "greedy"
