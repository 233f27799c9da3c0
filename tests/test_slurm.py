"""The workflow on a live SLURM cluster, through profiles/slurm used unchanged (issue 7).

A single-node cluster (tests/slurm_cluster.py) is brought up from Debian's packages -- installed
here when missing -- and torn down at the end. A cluster that does not come up is a test failure
showing the daemons' logs, never a skip.

`test_workflow_on_slurm` runs the workflow through SLURM three times and once locally:

1. `--profile profiles/slurm --retries 0`: while it runs, a group job (one cell's training and its
   evaluation, the profile's default) is `scancel`-ed while the cell trains (checkpoint written,
   cell.json not). That invocation fails; every other cell keeps its outputs. (With several cells per
   job Snakemake 9.27.1 lists some cells in two jobs -- docs/cluster.md -- so that case is not tested.)
2. `--profile profiles/slurm`: only the cancelled cell is trained (every declared output that existed
   after (1) keeps its mtime). This run's first job is `scancel`-ed too, as soon as it runs, and must be
   absorbed by the profile's `retries`; the run succeeds and every declared output exists.
3. The executor's logs name a SLURM job id for every training cell; squeue knows those jobs (right
   partition, one CPU each, groups requesting the summed runtime).
4. `--profile profiles/local` in a fresh directory (run during (2)) gives the same result tables.

The workflow is the real one (Snakefile) at the smoke budget on an 8-run design, so the whole study
-- design, cells, analysis checkpoint, validation cells, follow, figures, report -- runs through
SLURM. The per-cell run-log checks (runs/<cell>.txt) belong to the tiny stand-in workflow in
tests/data/slurm_workflow and are skipped for the real one.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from slurm_cluster import SlurmCluster, SlurmStartError  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
PROFILE_SLURM = REPO / "profiles" / "slurm"
PROFILE_LOCAL = REPO / "profiles" / "local"

# ---- the workflow under test -------------------------------------------------------------------
# The real workflow at the smoke budget on an 8-run design (tests/data/slurm_study.yaml): 16 design
# cells plus the validation cells, all through SLURM. configfile: is resolved against the working
# directory, so the repo's config is named explicitly.
SNAKEFILE = REPO / "Snakefile"
WORKFLOW_ARGS: list[str] = [
    "--configfile",
    str(REPO / "config" / "design.yaml"),
    str(REPO / "tests" / "data" / "slurm_study.yaml"),
    "--",
    "report",
]
RES = "results/smoke"
EXPECTED_OUTPUTS = [
    f"{RES}/report.html",
    f"{RES}/design/design.parquet",
    f"{RES}/tables/cells.parquet",
    f"{RES}/analysis/model.json",
    f"{RES}/tables/validation.parquet",
    f"{RES}/follow/follow.parquet",
    f"{RES}/figures/figures.json",
]
# SLURM run == local run: the same cells give the same tables (wall times excluded)
COMPARED_OUTPUTS = [
    f"{RES}/tables/cells.parquet",
    f"{RES}/tables/validation_cells.parquet",
    f"{RES}/tables/paths.parquet",
    f"{RES}/analysis/model.json",
    f"{RES}/analysis/predictions.parquet",
    f"{RES}/tables/validation.parquet",
    f"{RES}/follow/follow.parquet",
]
TRAIN_RULE = "train_cell"  # the rule profiles/slurm groups ("cells") and the test cancels
# ------------------------------------------------------------------------------------------------

# Test speed only: the plugin waits 40 s before its first squeue and polls every 10 s (+10 s per
# quiet poll). The profile stays as a real site wants it; these flags just poll sooner.
FAST_POLL = ["--slurm-init-seconds-before-status-checks", "2", "--seconds-between-status-checks", "2"]
RUN_TIMEOUT_S = 900

pytestmark = [pytest.mark.slow, pytest.mark.cluster, pytest.mark.timeout(1500)]  # includes a first-time apt install


@pytest.fixture(scope="module")
def cluster():
    c = None
    try:
        c = SlurmCluster.create()
        c.start()
    except SlurmStartError as exc:
        if c is not None:
            c.cleanup()
        pytest.fail(f"could not bring up the test SLURM cluster:\n{exc}", pytrace=False)
    yield c
    c.stop()
    leftovers = c.running_daemons(), c.cluster_pids()
    if any(leftovers):
        pytest.fail(
            f"SLURM teardown left processes behind: daemons={leftovers[0]} others={leftovers[1]}\n{c.logs()}",
            pytrace=False,
        )
    c.cleanup()


class Run:
    """One snakemake invocation in the background, its output in a file."""

    def __init__(self, workdir: Path, profile: Path, env: dict, *extra: str, name: str):
        self.workdir = workdir
        self.log = workdir.parent / f"{workdir.name}-{name}.out"
        self.cmd = [
            sys.executable,
            "-m",
            "snakemake",
            "--snakefile",
            str(SNAKEFILE),
            "--directory",
            str(workdir),
            "--profile",
            str(profile),
            *extra,
            *WORKFLOW_ARGS,
        ]
        with open(self.log, "w") as out:
            out.write("$ " + " ".join(self.cmd) + "\n")
            out.flush()
            self.proc = subprocess.Popen(
                self.cmd,
                stdout=out,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                env=env,
                start_new_session=True,
            )
        self.start = time.monotonic()

    def wait(self, watch=None, timeout: float = RUN_TIMEOUT_S) -> int:
        while self.proc.poll() is None:
            if watch is not None:
                watch()
            if time.monotonic() - self.start > timeout:
                os.killpg(self.proc.pid, signal.SIGTERM)
                try:
                    self.proc.wait(20)
                except subprocess.TimeoutExpired:
                    os.killpg(self.proc.pid, signal.SIGKILL)
                raise AssertionError(f"snakemake ran past {timeout}s\n{self.tail()}")
            time.sleep(0.2)
        self.seconds = time.monotonic() - self.start
        return self.proc.returncode

    def output(self) -> str:
        return self.log.read_text(errors="replace")

    def tail(self, n: int = 150) -> str:
        return f"----- {self.log} (last {n} lines) -----\n" + "\n".join(self.output().splitlines()[-n:])


# ---- reading the executor's per-job logs ------------------------------------------------------
_JOB_BLOCK = re.compile(r"^rule (\w+):\n((?:[ \t]+\S.*\n?)+)", re.M)


def slurm_job_logs(workdir: Path) -> dict[str, Path]:
    """SLURM job id -> the executor's log of that job (.snakemake/slurm_logs/<rule|group>/<id>.log)."""
    logs = {}
    for f in (workdir / ".snakemake" / "slurm_logs").glob("*/**/*.log"):
        if f.stem.isdigit():
            logs[f.stem] = f
    return logs


def started_jobs(log_text: str, rule: str = TRAIN_RULE) -> list[str]:
    """Wildcards of each `rule` job the in-allocation snakemake started, in order."""
    found = []
    for name, body in _JOB_BLOCK.findall(log_text):
        if name == rule:
            m = re.search(r"^\s+wildcards: (.*)$", body, re.M)
            found.append(m.group(1).strip() if m else "")
    return found


def read(path: Path) -> str:
    try:
        return path.read_text(errors="replace")
    except OSError:
        return ""


def outputs_of(log_text: str, wildcards: str, rule: str = TRAIN_RULE) -> list[str]:
    for name, body in _JOB_BLOCK.findall(log_text):
        if name == rule and re.search(rf"^\s+wildcards: {re.escape(wildcards)}$", body, re.M):
            m = re.search(r"^\s+output: (.*)$", body, re.M)
            return [p.strip() for p in m.group(1).split(",")] if m else []
    return []


def squeue_jobs(cluster: SlurmCluster) -> dict[str, dict]:
    fields = ["id", "state", "partition", "cpus", "timelimit", "name"]
    out = cluster.squeue("--states=all", "-h", "-o", "%i|%T|%P|%C|%l|%j")
    return {row[0]: dict(zip(fields, row)) for row in (line.split("|") for line in out.splitlines()) if row}


def compare_outputs(a: Path, b: Path, files: list[str]) -> list[str]:
    """Files whose content differs between two workdirs: tables compared cell by cell without their
    wall-clock columns, JSON as data, anything else byte for byte."""
    import json

    import pandas as pd

    differ = []
    for f in files:
        pa, pb = a / f, b / f
        if not (pa.exists() and pb.exists()):
            differ.append(f)
        elif f.endswith(".parquet"):
            ta, tb = (pd.read_parquet(p).drop(columns=["wall_seconds"], errors="ignore") for p in (pa, pb))
            if not ta.equals(tb):
                differ.append(f)
        elif f.endswith(".json"):
            if json.loads(pa.read_text()) != json.loads(pb.read_text()):
                differ.append(f)
        elif read(pa) != read(pb):
            differ.append(f)
    return differ


def run_counts(workdir: Path) -> dict[str, list[str]]:
    """Tiny workflow only: runs/<cell>.txt has one `start job=<SLURM id> ...` line per training."""
    return {
        f.stem: [ln for ln in f.read_text().splitlines() if ln.startswith("start")]
        for f in (workdir / "runs").glob("*.txt")
    }


def summary_rows(workdir: Path, env: dict) -> list[dict]:
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "snakemake",
            "--snakefile",
            str(SNAKEFILE),
            "--directory",
            str(workdir),
            "--summary",
            *WORKFLOW_ARGS,
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 0, f"snakemake --summary failed:\n{p.stdout}\n{p.stderr}"
    lines = [ln.split("\t") for ln in p.stdout.splitlines() if "\t" in ln]
    header, rows = lines[0], lines[1:]
    return [dict(zip(header, r)) for r in rows]


# ---- the tests ----------------------------------------------------------------------------------
def test_cluster_is_up(cluster):
    state = cluster.node_state()
    assert state.startswith(("idle", "mix", "alloc")), f"node state {state!r}\n{cluster.logs()}"
    part = cluster.scontrol("show", "partition", cluster.partition)
    assert f"PartitionName={cluster.partition}" in part


def test_teardown_leaves_no_daemon():
    """A second cluster, started and stopped here: nothing it started survives stop()."""
    c = SlurmCluster.create()
    try:
        c.start()
        assert set(c.running_daemons()) == {"munged", "slurmctld", "slurmd"}
        jid = subprocess.run(
            ["sbatch", "--parsable", "-p", c.partition, "-o", "/dev/null", "--wrap", "sleep 300"],
            env=c.env(),
            capture_output=True,
            text=True,
            timeout=30,
        )
        assert jid.returncode == 0, jid.stderr
        deadline = time.monotonic() + 30  # a running job: stop() must end its slurmstepd too
        while "RUNNING" not in c.squeue("-h", "-o", "%T") and time.monotonic() < deadline:
            time.sleep(0.3)
        assert c.cluster_pids(), "no job processes seen while a job runs"
        c.stop()
        assert c.running_daemons() == {}, c.logs()
        assert c.cluster_pids() == [], "processes of the stopped cluster still alive"
    except SlurmStartError as exc:
        pytest.fail(str(exc), pytrace=False)
    finally:
        c.stop()
        c.cleanup()


def test_workflow_on_slurm(cluster, tmp_path):
    env = cluster.env()
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env['PATH']}"
    env["HEXPIPE_SLURM_PARTITION"] = cluster.partition
    env.pop("HEXPIPE_CELLS_PER_JOB", None)  # the profile's default: one cell (train + evaluate) per job
    env.pop("HEXPIPE_SLURM_ACCOUNT", None)
    wd = tmp_path / "slurm"
    wd.mkdir()

    def check(cond, msg, run: Run | None = None):
        if not cond:
            pytest.fail(f"{msg}\n\n{run.tail() if run else ''}\n\n{cluster.logs(40)}", pytrace=False)

    # -- 1: cancel a job while its cell is mid-training; no retries, so this run fails --------------
    cancel1: dict = {}

    def cancel_mid_training():
        if cancel1:
            return
        for jid, log in slurm_job_logs(wd).items():
            text = read(log)
            started = started_jobs(text)
            if not started:
                continue
            # strike while the cell is mid-training: its first checkpoint is written and its
            # cell.json (written last) is not -- a smoke cell trains in seconds, so don't guess
            meta = next((wd / f for f in outputs_of(text, started[-1]) if f.endswith("cell.json")), None)
            if meta is None or meta.exists() or not (meta.parent.parent / f"{meta.parent.name}.ckpt").is_dir():
                continue
            subprocess.run(["scancel", jid], env=env, check=True, timeout=30)
            cancel1.update(job=jid, log=log, finished=started[:-1], victim=started[-1], at=time.monotonic())
            return

    run1 = Run(wd, PROFILE_SLURM, env, *FAST_POLL, "--retries", "0", name="run1")
    rc1 = run1.wait(watch=cancel_mid_training)
    check(cancel1, "no SLURM job was ever caught mid-training (checkpoint written, cell.json not)", run1)
    check(rc1 != 0, "run 1 succeeded although one of its jobs was cancelled", run1)
    jobs = squeue_jobs(cluster)
    check(
        jobs.get(cancel1["job"], {}).get("state") == "CANCELLED",
        f"job {cancel1['job']} is not CANCELLED: {jobs.get(cancel1['job'])}",
        run1,
    )
    log1 = read(cancel1["log"])
    finished_out = [f for w in cancel1["finished"] for f in outputs_of(log1, w)]  # empty at one cell per job
    victim_out = outputs_of(log1, cancel1["victim"])
    check(victim_out, f"cannot find the cell's outputs in {cancel1['log']}", run1)
    check(
        all((wd / f).exists() for f in finished_out),
        f"the cancelled job's finished cell ({cancel1['finished']}) lost its outputs {finished_out}",
        run1,
    )
    check(
        not any((wd / f).exists() for f in victim_out),
        f"the cancelled cell ({cancel1['victim']}) left outputs {victim_out}",
        run1,
    )
    check(not (wd / EXPECTED_OUTPUTS[0]).exists(), "the final output exists after a failed run", run1)
    # every declared output that exists now was made by a finished job and must survive run 2
    unfinished = [cancel1["victim"]]  # the cancelled cell
    exclude = {f for w in unfinished for f in outputs_of(log1, w)}
    made = [r["output_file"] for r in summary_rows(wd, env)]
    before = {f: (wd / f).stat().st_mtime_ns for f in made if (wd / f).exists() and f not in exclude}
    check(before, "no declared output exists after run 1", run1)

    # -- 2: the profile unchanged. Its first SLURM job is cancelled as soon as it runs and must be
    # resubmitted by the profile's `retries`. The local run (4) goes on meanwhile.
    jobs_run1 = set(slurm_job_logs(wd))
    cancel2: dict = {}

    def cancel_first_job_once():
        new = sorted(set(slurm_job_logs(wd)) - jobs_run1, key=int)
        if not cancel2 and new:
            subprocess.run(["scancel", new[0]], env=env, check=True, timeout=30)
            cancel2.update(job=new[0], cells=started_jobs(read(slurm_job_logs(wd)[new[0]])))

    local = tmp_path / "local"
    local.mkdir()
    local_env = {k: v for k, v in env.items() if not k.startswith("SLURM")}
    run4 = Run(local, PROFILE_LOCAL, local_env, name="local")
    run2 = Run(wd, PROFILE_SLURM, env, *FAST_POLL, name="run2")
    rc2 = run2.wait(watch=cancel_first_job_once)
    check(rc2 == 0, f"run 2 failed (rc={rc2})", run2)
    check(cancel2, "run 2 never started a SLURM job", run2)
    missing = [f for f in EXPECTED_OUTPUTS if not (wd / f).exists()]
    check(not missing, f"declared outputs missing after run 2: {missing}", run2)
    rows = summary_rows(wd, env)
    not_ok = [(r["output_file"], r["status"]) for r in rows if r.get("status") != "ok"]
    check(not not_ok, f"snakemake --summary: outputs not up to date: {not_ok}", run2)
    touched = sorted(f for f, t in before.items() if (wd / f).stat().st_mtime_ns != t)
    check(not touched, f"run 2 rewrote outputs that run 1 had finished: {touched}", run2)
    # the cell cancelled mid-training resumed from its own checkpoint instead of starting over
    victim = dict(kv.strip().split("=", 1) for kv in cancel1["victim"].split(","))
    if "obs" in victim:
        train_log = read(wd / RES / "logs" / "train" / f"{victim['obs']}_rep{victim['rep']}.log")
        check(
            "from checkpoint" in train_log,
            f"cancelled cell {cancel1['victim']} did not resume from its checkpoint:\n{train_log[-2000:]}",
            run2,
        )

    # retries: the cancelled job of run 2 was resubmitted as attempt 2 and did the work
    jobs = squeue_jobs(cluster)
    check(
        jobs.get(cancel2["job"], {}).get("state") == "CANCELLED",
        f"run 2's cancelled job {cancel2['job']} is {jobs.get(cancel2['job'])}",
        run2,
    )
    retried = [jid for jid, log in slurm_job_logs(wd).items() if jid not in jobs_run1 and "--attempt 2" in read(log)]
    check(retried, "no SLURM job of run 2 ran as attempt 2 (profile retries)", run2)

    # -- 3: it really was SLURM: job ids in the executor logs, jobs known to squeue ----------------
    logs = slurm_job_logs(wd)
    trained_by_slurm = {f for log in logs.values() for w in started_jobs(read(log)) for f in outputs_of(read(log), w)}
    train_outputs = {r["output_file"] for r in rows if r.get("rule") == TRAIN_RULE}
    check(train_outputs, f"snakemake --summary lists no {TRAIN_RULE} outputs")
    not_slurm = sorted(train_outputs - trained_by_slurm)
    check(not not_slurm, f"{TRAIN_RULE} outputs not produced by any SLURM job in the executor logs: {not_slurm}", run2)
    for jid in logs:
        check(jid in jobs, f"SLURM job {jid} (from .snakemake/slurm_logs) unknown to squeue: {jobs}")
        check(
            jobs[jid]["partition"] == cluster.partition,
            f"job {jid} ran in partition {jobs[jid]['partition']}, not HEXPIPE_SLURM_PARTITION",
        )
        check(jobs[jid]["cpus"] == "1", f"job {jid} asked for {jobs[jid]['cpus']} CPUs, not 1")
        check(jobs[jid]["state"] in ("COMPLETED", "CANCELLED"), f"job {jid}: {jobs[jid]}")
    group_jobs = [
        jid for jid, log in logs.items() if started_jobs(read(log)) and started_jobs(read(log), "evaluate_cell")
    ]
    check(group_jobs, "no SLURM job trained a cell and evaluated it (groups: train_cell + evaluate_cell)")
    out2 = run2.output() + run1.output()
    check(re.search(r"submitted with SLURM jobid \d+", out2), "no 'submitted with SLURM jobid' line", run2)

    # the tiny workflow's own run log: each training happened inside a SLURM job; only the
    # cancelled job's cells were ever trained twice
    counts = run_counts(wd)
    if counts:
        outside = {c: ln for c, lines in counts.items() for ln in lines if not re.search(r"job=\d+", ln)}
        check(not outside, f"cells trained outside SLURM: {outside}")
        again = {c for c, lines in counts.items() if len(lines) > 1}
        allowed = {w.split("=", 1)[-1] for w in unfinished + cancel2["cells"]}
        check(again <= allowed, f"cells retrained: {sorted(again)}; only {sorted(allowed)} may be")
        for w in cancel1["finished"]:
            check(len(counts[w.split("=", 1)[-1]]) == 1, f"{w} finished in the cancelled job but was trained again")

    # -- 4: the same workflow locally gives the same results ---------------------------------------
    check(run4.wait() == 0, "the local run failed", run4)
    differ = compare_outputs(wd, local, COMPARED_OUTPUTS)
    check(not differ, f"SLURM and local runs differ in {differ}")
    print(
        f"\nSLURM run 1 {run1.seconds:.0f}s (cancelled job {cancel1['job']}: {cancel1['victim']}), "
        f"run 2 {run2.seconds:.0f}s (cancelled {cancel2['job']}, retried as {retried}), "
        f"local {run4.seconds:.0f}s"
    )
