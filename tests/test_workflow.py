"""The Snakemake workflow end to end (issue 5): a killed-and-resumed smoke run, the report.

One smoke run of the whole workflow (`--config preset=smoke`, the 8-run design of
tests/workflow_common.py) in a temporary working directory is shared by the tests here: it is killed
(SIGKILL to snakemake and every job it started) once a few cells have finished, then rerun with
`--rerun-incomplete`; the finished cells must not be retrained. The DAG's dry-run tests are in
tests/test_workflow_dag.py, a separate file so that the parallel test run (`make test`, pytest-xdist
by file) runs them beside this one.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import time

import pandas as pd
import pytest
from workflow_common import BIN, CONFIG, ENV, REPO, SMALL_DESIGN, report_results, snakemake

pytestmark = [pytest.mark.slow, pytest.mark.timeout(1800)]


def finished_trains(log: str) -> list[tuple[str, str]]:
    """(set, replicant) of every design train_cell job a Snakemake log reports as finished."""
    wildcards = {
        m.group(1): (m.group(2), m.group(3))
        for m in re.finditer(
            r"rule train_cell:\n(?:[^\n]+\n)*?\s+jobid: (\d+)\n(?:[^\n]+\n)*?\s+wildcards: obs=(\w+), rep=(\d+)", log
        )
    }
    return [wildcards[j] for j in re.findall(r"Finished jobid: (\d+) \(Rule: train_cell\)", log) if j in wildcards]


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    """(workdir, mtimes of the cells finished before the kill) after a killed and a completed run.

    The suite's slowest fixture (~4.5 min of two-job work on 2 cores): every rule of the DAG for real on
    the 8-run design at the smoke preset — design, 16 training and evaluation cells, collect, analyze
    (its checkpoint), the validation cells of the top 3, validate, follow, figures, report — through
    the `hexpipe` CLI as Snakemake runs it, SIGKILLed mid-run and resumed. The 32-run design's DAG is
    covered by the thesis preset's dry run (tests/test_workflow_dag.py), the analysis of 32 runs by
    tests/test_analysis.py, and the cells' training by tests/test_train.py."""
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
    while time.time() < deadline and len(finished_trains((work / "run1.log").read_text())) < 4:
        time.sleep(0.5)
    os.killpg(p.pid, signal.SIGKILL)  # snakemake and its running jobs, mid-run
    p.wait()
    log.close()
    # a train job Snakemake logged as finished was recorded as complete: its outputs must survive the
    # rerun (the train rules have priority, so no evaluation starts before the last cells train)
    finished = {
        str(f.relative_to(work)): f.stat().st_mtime_ns
        for obs, rep in finished_trains((work / "run1.log").read_text())
        for f in (cells / obs / f"rep{rep}" / n for n in ("cell.json", "agent.pt", "episodes.parquet"))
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


def test_every_job_records_its_own_cost(smoke):
    """No rule uses Snakemake's sampled `benchmark:` (issue 27): each job writes its record itself, and a
    train job's wall covers its cell's own training wall time."""
    work, _ = smoke
    res = work / "results" / "smoke"
    bench = res / "benchmarks"
    for rule in (REPO / "workflow" / "rules").glob("*.smk"):
        assert "    benchmark:" not in rule.read_text(), rule.name
    trains = sorted((bench / "train").glob("*.tsv"))
    assert len(trains) == 16
    for t in trains:
        rec = pd.read_csv(t, sep="\t")
        assert list(rec.columns) == ["s", "h:m:s", "max_rss", "cpu_time"] and len(rec) == 1
        obs, rep = t.stem.rsplit("_rep", 1)
        meta = json.loads((res / "cells" / obs / f"rep{rep}" / "cell.json").read_text())
        assert rec["s"][0] >= meta["wall_seconds"] > 0 and rec["cpu_time"][0] > 0 and rec["max_rss"][0] > 100
    for stage in ("analyze", "design", "figures", "validate", "collect_cells"):
        assert pd.read_csv(bench / f"{stage}.tsv", sep="\t")["s"][0] > 0, stage
    assert len(list((bench / "evaluate").glob("*.tsv"))) == 16


def test_every_evaluation_copies_its_train_jobs_test_paths(smoke):
    """The train job runs its cell's test paths (issue 27); each evaluate job, design and validation,
    copies them rather than starting torch and MuJoCo again."""
    work, _ = smoke
    res = work / "results" / "smoke"
    logs = [log for rule in ("evaluate", "evaluate_validation") for log in sorted((res / "logs" / rule).glob("*.log"))]
    assert len(logs) > 16
    for log in logs:
        assert "the train job's run" in log.read_text(), log.name
    cells = sorted(res.glob("cells/*/rep*/paths.parquet")) + sorted(res.glob("validation/*/rep*/paths.parquet"))
    assert len(cells) == len(logs)
    for paths in cells:
        assert paths.read_bytes() == (paths.parent / "paths.train.parquet").read_bytes(), paths


def test_the_report_names_the_top_three_sets(smoke):
    work, _ = smoke
    res = work / "results" / "smoke"
    model = json.loads((res / "analysis" / "model.json").read_text())
    html = (res / "report.html").read_text()
    assert len(model["top_k"]) == 3
    for s in model["top_k"]:
        assert (s or "none") in html


def test_every_top_set_is_validated_by_fresh_cells(smoke):
    """Issue 25: validation.mode fresh (the default) trains every top set afresh, a design run included,
    under validation/ from the validation seed stream; the validation table tests each out of sample."""
    from hexpipe import seeding
    from hexpipe.results import set_dirname

    work, _ = smoke
    res = work / "results" / "smoke"
    model = json.loads((res / "analysis" / "model.json").read_text())
    vcells = pd.read_parquet(res / "tables" / "validation_cells.parquet")
    assert len(vcells) == 3 * 2 and (vcells["stream"] == "validation").all()  # smoke: 2 replicants per set
    for obs, rep in zip(vcells["observations"], vcells["replicant"], strict=True):
        meta = json.loads((res / "validation" / set_dirname(obs) / f"rep{rep}" / "cell.json").read_text())
        assert meta["stream"] == "validation" and meta["seed"] == seeding.cell_seed(1234, obs, rep, stream="validation")
        assert (res / "validation" / set_dirname(obs) / f"rep{rep}" / "paths.parquet").is_file()
    assert set(vcells["observations"]) == set(model["top_k"])
    val = pd.read_parquet(res / "tables" / "validation.parquet")
    sol = val[val["solution"].notna()]
    assert len(sol) == 3 and (sol["source"] == "validation").all() and not sol["in_sample"].any()
    assert sol["shortfall_p"].between(0, 1).all() and sol["power"].between(0, 1).all()
    follow = json.loads((res / "follow" / "follow.json").read_text())
    assert "/validation/" in follow["cell"]  # path following uses the best validation agent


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
    # issue 29: the workflow's description, and a caption for every flagged output; Parquet named as such
    assert "which sensors does an RL-controlled hexapod need?" in text
    results = report_results(text)
    assert len(results) == 6
    for path, rec in results.items():
        assert rec["caption"].strip() and rec["labels"], path
        assert rec["mime_type"] == "application/vnd.apache.parquet" or not path.endswith(".parquet"), path


def test_a_new_analysis_version_reanalyses_a_finished_study_and_retrains_nothing(smoke, tmp_path):
    """hexpipe.doe.ANALYSIS_VERSION is in the analysis rules' params: a finished study run again under a
    bumped version re-analyses (analyze, budgets, calibrate, validate and what reads them) and trains or
    evaluates no cell; under the same version there is nothing to do."""
    from hexpipe.doe import ANALYSIS_VERSION

    work, _ = smoke
    args = ("-n", "--config", "preset=smoke", "--", "report")
    same = snakemake(work, *args, configfiles=CONFIG)
    assert same.returncode == 0 and "Nothing to be done" in same.stdout + same.stderr, same.stdout[-3000:]
    # the workflow as a copy of the repository whose version is one higher (Snakemake puts the Snakefile's
    # directory first on sys.path, so the copy's hexpipe is the one the Snakefile imports)
    repo = tmp_path / "repo"
    skip = shutil.ignore_patterns(".git", ".venv", ".snakemake", "results", "__pycache__", "*.egg-info")
    shutil.copytree(REPO, repo, ignore=skip)
    init = repo / "hexpipe" / "doe" / "__init__.py"
    text = init.read_text()
    old, new = (f"ANALYSIS_VERSION = {v}\n" for v in (ANALYSIS_VERSION, ANALYSIS_VERSION + 1))
    assert old in text
    init.write_text(text.replace(old, new))
    cmd = [str(BIN / "snakemake"), "-s", str(repo / "Snakefile"), "-d", str(work), "--configfile", *CONFIG, *args]
    r = subprocess.run(cmd, env=ENV, capture_output=True, text=True)
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    jobs = set(re.findall(r"^(?:local)?(?:rule|checkpoint) (\w+):", r.stdout + r.stderr, re.M))
    assert {"analyze", "budgets", "calibrate", "validate", "report"} <= jobs, jobs
    assert not jobs & {"train_cell", "train_validation_cell", "evaluate_cell", "evaluate_validation_cell"}, jobs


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


def test_a_raised_budget_grows_every_cell(smoke, tmp_path):
    """Issue 25: a raised `episodes` reschedules every train job (its fingerprint changed), not the design;
    each job continues its cell's end state (`<cell>.end`) and trains only the new episodes."""
    from hexpipe.config import load_config
    from hexpipe.observations import label
    from hexpipe.results import end_state_dir

    work, _ = smoke
    copy = tmp_path / "work"
    shutil.copytree(work, copy, symlinks=True)  # metadata too: the dry run compares the recorded params
    root = copy / "results" / "smoke" / "cells"
    cells = sorted(p.parent for p in root.glob("*/rep*/cell.json"))
    assert cells and all(end_state_dir(c).is_dir() for c in cells)
    episodes = load_config()["presets"]["smoke"]["episodes"]
    grow = tmp_path / "grow.yaml"
    grow.write_text(f"presets:\n  smoke:\n    episodes: {episodes + 1}\n")
    configfiles = [*CONFIG, str(grow)]
    r = snakemake(copy, "-n", "--config", "preset=smoke", "--", "report", configfiles=configfiles)
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    scheduled = set(re.findall(r"output: results/smoke/cells/([^/]+/rep\d+)/cell.json", r.stdout))
    # every design cell; the validation cells follow the analysis checkpoint, which reruns first
    design = pd.read_parquet(copy / "results" / "smoke" / "design" / "design.parquet")
    reps = load_config()["presets"]["smoke"]["replicants"]
    assert scheduled == {f"{label(o)}/rep{k}" for o in design["observations"] for k in range(reps)}
    assert "Params have changed" in r.stdout and not re.search(r"rule design:", r.stdout)
    targets = [f"results/smoke/cells/{c}/cell.json" for c in sorted(scheduled)]
    r = snakemake(copy, "-j2", "--config", "preset=smoke", "--", *targets, configfiles=configfiles)
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    for c in (root / name for name in sorted(scheduled)):
        meta = json.loads((c / "cell.json").read_text())
        assert (meta["episodes"], meta["grown_from_episode"]) == (episodes + 1, episodes), c
        assert end_state_dir(c).is_dir()
