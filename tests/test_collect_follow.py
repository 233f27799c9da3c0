"""`hexpipe collect` (collecting finished cells) and `hexpipe follow` (path following)."""

import json
import math

import numpy as np
import pandas as pd
import pytest
import torch

from hexpipe.cli import main
from hexpipe.doe.collect import collect, observation_sets
from hexpipe.results import cell_in
from hexpipe.rl import follow
from hexpipe.rl.agent import Actor, save_actor
from hexpipe.sim.env import observation_size


def _fake_cell(root, obs, rep, reward, successes=None):
    d = cell_in(root, obs, rep)
    d.mkdir(parents=True)
    (d / "cell.json").write_text(
        json.dumps({"final_average_reward": reward, "seed": 10 + rep, "steps": 100, "episodes": 4, "wall_seconds": 1.5})
    )
    pd.DataFrame({"episode": [1, 2], "return": [1.0, 2.0], "running_average": [1.0, 1.5]}).to_parquet(
        d / "episodes.parquet"
    )
    if successes is not None:
        rows = [
            {"offset": o, "t": t, "x": 0.0, "y": 0.0, "yaw": 0.0, "success": o in successes, "terminated": False}
            for o in (0.0, 0.5, -0.5)
            for t in (0.0, 0.025)
        ]
        pd.DataFrame(rows).to_parquet(d / "paths.parquet")
    return d


def test_collect_cells_curves_and_paths(tmp_path):
    _fake_cell(tmp_path, "", 0, -5.0, successes={0.0})
    _fake_cell(tmp_path, "", 1, -7.0, successes=set())
    _fake_cell(tmp_path, "BC", 0, 3.0, successes={0.0, 0.5, -0.5})
    _fake_cell(tmp_path, "BC", 1, 4.0, successes={0.5})
    cells, curves, paths = collect(tmp_path, ["", "BC"], 2)
    assert (tmp_path / "none" / "rep0").is_dir()
    assert cells[["observations", "replicant"]].values.tolist() == [["", 0], ["", 1], ["BC", 0], ["BC", 1]]
    assert cells["final_average_reward"].tolist() == [-5.0, -7.0, 3.0, 4.0]
    assert cells["successes"].tolist() == [1, 0, 3, 1] and (cells["n_paths"] == 3).all()
    assert len(curves) == 8 and set(curves["observations"]) == {"", "BC"}
    assert len(paths) == 24


def test_collect_names_a_missing_cell(tmp_path):
    _fake_cell(tmp_path, "C", 0, 1.0)
    with pytest.raises(FileNotFoundError, match="C/rep1 is not complete"):
        collect(tmp_path, ["C"], 2)


def test_observation_sets_from_design_and_list(tmp_path):
    pd.DataFrame({"observations": ["FG", "", "FG"]}).to_parquet(tmp_path / "d.parquet")
    assert observation_sets(tmp_path / "d.parquet", "DCBA,none,FG") == ["FG", "", "ABCD"]
    with pytest.raises(ValueError, match="unknown letter"):
        observation_sets(None, "AZ")


def test_cells_cli_refuses_bad_input_without_writing(tmp_path):
    out = tmp_path / "cells.parquet"
    assert main(["collect", "--root", str(tmp_path), "--sets", "C", "--replicants", "1", "--out", str(out)]) == 2
    assert not out.exists()


def test_sweep_goals_are_tangent_to_the_arc_and_chain():
    goals = follow.sweep_goals(radius=3.0, segments=4, lead=1.0)
    assert len(goals) == 6 and goals[0]["direction"] == 0.0 and goals[-1]["direction"] == pytest.approx(math.pi / 2)
    for g in goals[1:-1]:
        # the tangent point lies on the circle of radius 3 about (1, 3)
        px, py = g["point"]
        assert math.hypot(px - 1.0, py - 3.0) == pytest.approx(3.0)
    # consecutive segments meet: each end is where the next piece starts on the arc
    assert goals[-2]["end"] == pytest.approx((4.0, 3.0))


def test_switching_rule_is_by_position():
    g = {"point": (0.0, 0.0), "direction": math.pi / 2, "end": (0.0, 2.0)}
    assert not follow._passed(g, 5.0, 1.9) and follow._passed(g, -5.0, 2.01)
    assert follow._passed({"until_along": 1.5}, 1.5, 0.0) and not follow._passed({"until_along": 1.5}, 1.4, 9.0)


def test_follow_runs_an_agent_along_the_goal_lines(tmp_path):
    torch.manual_seed(0)
    actor = Actor(observation_size("C"), 30)
    d = tmp_path / "cell"
    d.mkdir()
    save_actor(actor, d / "agent.pt", observations="C")
    assert main(["follow", "--cell", str(d), "--out", str(tmp_path / "f"), "--seconds", "12"]) == 0
    paths = pd.read_parquet(tmp_path / "f" / "follow.parquet")
    goals = pd.read_parquet(tmp_path / "f" / "goals.parquet")
    assert set(paths["scenario"]) == {"alternating", "sweep"}
    alt = paths[paths["scenario"] == "alternating"]
    # a near-zero-action agent walks straight at ~0.17 m/s: 12 s passes the first switch at x = 1.5 m
    assert alt["x"].iloc[-1] > 1.5 and alt["segment"].max() >= 1
    first = goals[(goals["scenario"] == "alternating") & (goals["segment"] == 1)].iloc[0]
    assert first["switch_x"] == pytest.approx(1.5, abs=0.01)
    assert np.isfinite(paths[["x", "y", "yaw"]].to_numpy()).all()


def test_collecting_cells_does_not_import_mujoco():
    """Issue 28: `hexpipe collect` parses --sets with hexpipe.observations, not the env module."""
    import subprocess
    import sys

    code = (
        "import sys; from hexpipe.doe import collect; "
        "print(collect.observation_sets(None, 'ba, none ,C')); print('mujoco' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split("\n")
    assert out[0] == "['AB', '', 'C']" and out[1] == "False"
