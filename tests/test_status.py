"""``hexpipe status`` (issue 29): a study's cells by state, its ETA and the learning curves so far."""

from __future__ import annotations

import copy
import json
import time
from pathlib import Path

import pandas as pd
import pytest

from hexpipe import results as L
from hexpipe import status
from hexpipe.cli import main
from hexpipe.config import load_config
from hexpipe.rl.train import train_cell
from tests.test_train import tiny_hp

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater:UserWarning")


def test_a_training_cell_reports_its_progress_and_removes_it_when_done(tmp_path):
    """The progress file appears while a cell trains (here: killed after 4 of 8 episodes), says where
    it is, and is gone once cell.json marks the cell done."""
    hp = tiny_hp()
    out = tmp_path / "cell"
    assert train_cell(hp, out, quiet=True, stop_after_episodes=4, progress_seconds=0.0) is None
    doc = json.loads(L.progress_file(out).read_text())
    assert doc["episodes_done"] == 4 and doc["episodes"] == hp.episodes and len(doc["running_averages"]) == 4
    assert doc["steps"] > 0 and doc["steps_per_second"] > 0 and abs(doc["updated"] - time.time()) < 60
    state = status.cell_state(out, None, hp.episodes, now=doc["updated"] + 1)
    assert state["state"] == "training" and state["episodes_done"] == 4 and state["seconds_per_episode"] > 0
    assert status.cell_state(out, None, hp.episodes, now=doc["updated"] + 1000)["state"] == "stalled"
    train_cell(hp, out, quiet=True)
    assert not L.progress_file(out).exists()
    assert status.cell_state(out, None, hp.episodes, now=time.time())["state"] == "done"
    assert status.cell_state(out, None, hp.episodes + 4, now=time.time())["state"] == "to grow"


def _fake_study(root: Path, cfg: dict) -> None:
    """A demo-shaped results tree: 10 design cells done (60 episodes, 30 s each), one training, one
    stalled, one failed; no analysis yet."""
    (root / L.CONFIG).parent.mkdir(parents=True, exist_ok=True)
    import yaml

    (root / L.CONFIG).write_text(yaml.safe_dump(cfg))
    cells, _ = status.expected_cells(root, cfg)
    now = time.time()
    for i, r in enumerate(cells.itertuples()):
        cell = Path(r.cell)
        if i < 10:
            cell.mkdir(parents=True)
            meta = {"episodes": 60, "wall_seconds": 30.0, "final_average_reward": -1000.0 + i}
            (cell / L.CELL_META).write_text(json.dumps(meta))
            pd.DataFrame({"running_average": [float(e) for e in range(60)]}).to_parquet(cell / L.CELL_EPISODES)
        elif i in (10, 11):
            cell.parent.mkdir(parents=True, exist_ok=True)
            prog = {"episodes_done": 20, "steps": 3000, "steps_per_second": 300.0, "running_average": -5000.0,
                    "running_averages": [-5000.0] * 20, "updated": now - (5 if i == 10 else 3600)}  # fmt: skip
            L.progress_file(cell).write_text(json.dumps(prog))
        elif i == 12:
            r.log.parent.mkdir(parents=True, exist_ok=True)
            r.log.write_text("[C r0] episode 3/60\nhexpipe train: error: non-finite observation at episode 3\n")


def test_the_study_view_counts_states_and_gives_an_eta(tmp_path, capsys):
    cfg = load_config()
    assert cfg["preset"] == "demo" and cfg["validation"]["mode"] == "fresh"
    root = tmp_path / "results" / "demo"
    _fake_study(root, cfg)
    table, note = status.scan(root, cfg)
    counts = table["state"].value_counts()
    assert (counts["done"], counts["training"], counts["stalled"], counts["failed"]) == (10, 1, 1, 1)
    assert counts["pending"] == 96 - 13 and len(table) == 96
    assert "up to 27 cells" in note  # 3 top sets × the cap of 9 fresh replicants, before the analysis
    # ETA: 86 unfinished cells, 60 episodes each less the 2 × 20 done, at the finished cells' 0.5 s an
    # episode, 2 at a time
    assert status.eta_seconds(table, 2) == pytest.approx((86 * 60 - 40) * 0.5 / 2)
    png = tmp_path / "curves.png"
    html = tmp_path / "status.html"
    assert main(["status", "--results", str(root), "--png", str(png), "--html", str(html)]) == 0
    out = capsys.readouterr().out
    assert "96 cells: 10 done, 1 training, 1 stalled, 1 failed, 83 pending" in out
    assert "ETA 0:21:20" in out  # 5 120 episodes × 0.5 s / 2
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and "data:image/png;base64," in html.read_text()
    assert sorted(p.name for p in root.rglob("*") if p.is_file() and "status" in p.name) == []  # nothing written


def test_validation_cells_enter_once_the_analysis_chose_the_top_sets(tmp_path):
    cfg = copy.deepcopy(load_config())
    cfg["validation"]["replicants"] = 6
    root = tmp_path / "r"
    (root / L.ANALYSIS).mkdir(parents=True)
    model = {"factors": list(cfg["design"]["factors"]), "top_k": ["ABCDEF", "ABCDF", "ABCDE"]}
    (root / L.MODEL).write_text(json.dumps(model))
    table, note = status.scan(root, cfg)
    v = table[table["stream"] == "validation"]
    assert (
        len(v) == 18 and set(v["observations"]) == set(model["top_k"]) and note.startswith("validation: 3 top sets × 6")
    )
    assert all(str(c).startswith(str(root / L.VALIDATION_ROOT)) for c in v["cell"])


def test_status_refuses_a_missing_results_directory(tmp_path, capsys):
    assert main(["status", "--results", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err
    assert "no results directory" in err and "Traceback" not in err


def test_a_cell_log_has_no_torchrl_info_line(tmp_path, capfd):
    train_cell(tiny_hp(episodes=2), tmp_path / "c", quiet=True)
    out, err = capfd.readouterr()
    assert "[torchrl][INFO]" not in out + err and "Initialized LazyTensorStorage" not in out + err


def test_the_view_of_a_running_smoke_study(tmp_path):
    """Issue 29: `hexpipe status` on a smoke study while snakemake trains one of its cells: the cell shows
    as training (its progress file, written by the running job) and then done."""
    import subprocess
    import sys

    from workflow_common import BIN, CONFIG, ENV, REPO

    cmd = [str(BIN / "snakemake"), "-s", str(REPO / "Snakefile"), "-d", str(tmp_path), "--configfile", *CONFIG,
           "-j1", "--config", "preset=smoke", "--", "results/smoke/cells/ABD/rep0/cell.json"]  # fmt: skip
    p = subprocess.Popen(cmd, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    root = tmp_path / "results" / "smoke"
    import yaml

    cfg = load_config()  # the study's config: the repository's with the small design, preset smoke
    cfg["design"].update(yaml.safe_load(open(CONFIG[1]))["design"])
    cfg["preset"] = "smoke"
    seen, deadline = set(), time.time() + 600
    try:
        while p.poll() is None and time.time() < deadline:
            # the view's own scan, polled fast: a smoke cell trains for a few seconds
            table, _ = status.scan(root, cfg)
            seen.update(table.loc[(table["observations"] == "ABD") & (table["replicant"] == 0), "state"])
            time.sleep(0.05)
    finally:
        p.wait(timeout=600)
    assert p.returncode == 0 and "training" in seen
    (root / L.CONFIG).write_text(yaml.safe_dump(cfg))  # as the effective_config job writes it in a whole run
    out = subprocess.run([sys.executable, "-m", "hexpipe", "status", "--results", str(root)], env=ENV,
                         capture_output=True, text=True)  # fmt: skip
    assert "16 cells: 1 done, 15 pending" in out.stdout, out.stdout + out.stderr
    assert not L.progress_file(root / L.cell_dir("ABD", 0)).exists()
