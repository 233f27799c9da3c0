"""hexpipe.rl.evaluate: the test-path success rule, and a whole evaluation on a kinematic stand-in env."""

import json

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
import torch

from hexpipe.cli import main
from hexpipe.config import load_config
from hexpipe.rl.agent import Actor, save_actor
from hexpipe.rl.evaluate import COLUMNS, evaluate_cell, path_success

RULE = dict(success_x=4.0, success_band=0.25, seconds=30.0)


def straight(y0, y1, x1=5.0, seconds=30.0, n=121):
    t = np.linspace(0, seconds, n)
    return t, np.linspace(0, x1, n), np.linspace(y0, y1, n)


def test_success_rule_on_hand_made_paths():
    assert path_success(*straight(0.0, 0.0), **RULE)  # straight along the line
    assert path_success(*straight(-1.0, 0.0), **RULE)  # converges onto the line before x = 4
    assert not path_success(*straight(1.0, 1.0), **RULE)  # parallel, 1 m off
    assert not path_success(*straight(0.0, 0.0, x1=3.9), **RULE)  # too slow: never past 4 m
    assert not path_success(*straight(0.0, 0.0, x1=4.0), **RULE)  # x must exceed 4 m strictly
    t, x, y = straight(0.0, 0.0, x1=8.0, seconds=60.0)
    # reaches 4 m only after 30 s (4 m at t = 30 s, 8 m at 60 s)
    assert not path_success(t, x, y, **RULE)
    # inside the band exactly at the boundary counts; just outside does not
    t, x, y = straight(0.25, 0.25)
    assert path_success(t, x, y, **RULE)
    assert not path_success(t, x, y + 0.01, **RULE)
    # a path that passes through the success area and leaves it still succeeded
    t, x, _ = straight(0, 0)
    y = np.where(np.abs(x - 4.5) < 0.1, 0.1, 1.0)
    assert path_success(t, x, y, **RULE)
    with pytest.raises(ValueError):
        path_success([0, 1], [0, 1, 2], [0, 0], **RULE)


class Kinematic(gym.Env):
    """Unicycle at 0.2 m/s; action = yaw rate. Speaks the hexapod's reset options and pose info."""

    observation_space = gym.spaces.Box(-1, 1, (3,), np.float32)
    action_space = gym.spaces.Box(-1, 1, (1,), np.float32)
    control_dt = 0.05

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        o = options or {}
        self.x, self.y, self.yaw = 0.0, float(o.get("start_offset", 0.0)), float(o.get("heading", 0.0))
        self.steps, self.max_steps = 0, int(round(o.get("episode_seconds", 15.0) / self.control_dt))
        return self._obs(), self._info()

    def _obs(self):
        return np.array([np.tanh(self.y / 2), np.sin(self.yaw), np.cos(self.yaw)], np.float32)

    def _info(self):
        return {"x": self.x, "y": self.y, "yaw": self.yaw}

    def step(self, action):
        self.yaw += 0.5 * float(action[0]) * self.control_dt
        self.x += 0.2 * np.cos(self.yaw) * self.control_dt
        self.y += 0.2 * np.sin(self.yaw) * self.control_dt
        self.steps += 1
        return self._obs(), 0.0, False, self.steps >= self.max_steps, self._info()


gym.register("HexpipeTestKinematic-v0", entry_point=Kinematic)


@pytest.fixture()
def cell(tmp_path):
    torch.manual_seed(0)
    save_actor(Actor(3, 1), tmp_path / "agent.pt", observations="", env_id="HexpipeTestKinematic-v0")
    (tmp_path / "cell.json").write_text(json.dumps({"observations": ""}))
    return tmp_path


def test_evaluate_cell(cell):
    tp = load_config()["test_paths"]
    df = evaluate_cell(cell, tp)
    assert list(df.columns) == COLUMNS
    assert sorted(df["offset"].unique()) == sorted(tp["offsets"])
    per = df.groupby("offset")
    assert (per["t"].min() == 0).all() and per["t"].max().round(6).eq(30.0).all()
    assert (per.size() == 601).all()  # the start pose + 600 steps of 0.05 s
    # the near-zero initial policy walks almost straight: ~6 m in 30 s; only the 0 m start is in the band
    success = per["success"].first()
    assert success[0.0] and not success[[-1.5, -1.0, -0.5, 0.5, 1.0, 1.5]].any()
    for _off, p in per:
        assert p["success"].iloc[0] == path_success(
            p["t"], p["x"], p["y"], seconds=tp["seconds"], success_x=tp["success_x"], success_band=tp["success_band"]
        )
    # deterministic
    pd.testing.assert_frame_equal(df, evaluate_cell(cell, tp))


def test_evaluate_cli(cell, tmp_path, capsys):
    assert main(["evaluate", "--cell", str(cell)]) == 0
    df = pd.read_parquet(cell / "paths.parquet")
    assert len(df) == 7 * 601 and "1/7 test paths succeed" in capsys.readouterr().out
    assert main(["evaluate", "--cell", str(tmp_path / "nothing")]) == 2
    assert "not a complete cell" in capsys.readouterr().err


def test_coarser_control_step_is_trained_and_evaluated_at_the_same_ts(tmp_path):
    """A cell trained at Ts = 0.1 s acts every 0.1 s in evaluation too (agent.pt carries its Ts, and its
    body-tilt gain)."""
    from hexpipe.rl.agent import load_actor
    from hexpipe.rl.hyperparameters import Hyperparameters
    from hexpipe.rl.train import train_cell

    hp = Hyperparameters(
        observations="C",
        episodes=2,
        episode_seconds=1.0,
        control_dt=0.1,
        window=1,
        minibatch=4,
        warmup_steps=4,
        checkpoint_every=5,
        preset="tiny",
        tilt_scale=4.0,
    )
    res = train_cell(hp, tmp_path, quiet=True)
    assert res.episodes["steps"].tolist() == [10, 10]  # 1 s at 0.1 s per action
    meta = load_actor(tmp_path / "agent.pt")[1]
    assert meta["env_spec"]["kwargs"]["control_dt"] == 0.1 and meta["env_spec"]["kwargs"]["tilt_scale"] == 4.0
    tp = dict(load_config()["test_paths"], seconds=1.0, offsets=[0.0])
    df = evaluate_cell(tmp_path, tp)
    assert len(df) == 11 and np.allclose(np.diff(df["t"]), 0.1)  # start pose + 10 actions of 0.1 s


# ------------------------------------------------------------------- the train job's test paths (issue 27)


def test_evaluate_copies_the_train_jobs_paths_only_when_they_match(cell, tmp_path, capsys):
    from hexpipe.rl.evaluate import write_train_job_paths

    tp = load_config()["test_paths"]
    record = write_train_job_paths(cell, tp)
    assert (record["successes"], record["paths"]) == (1, 7)
    assert main(["evaluate", "--cell", str(cell), "--out", str(tmp_path / "copied.parquet")]) == 0
    assert "the train job's run" in capsys.readouterr().out
    assert (tmp_path / "copied.parquet").read_bytes() == (cell / "paths.train.parquet").read_bytes()
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "copied.parquet"), evaluate_cell(cell, tp))

    def evaluated(*extra):
        out = tmp_path / "run.parquet"
        out.unlink(missing_ok=True)
        assert main(["evaluate", "--cell", str(cell), "--out", str(out), *extra]) == 0
        text = capsys.readouterr().out
        return "the train job's run" in text, pd.read_parquet(out)

    # other test paths: run, not copied
    copied, df = evaluated("--seconds", "10")
    assert not copied and df["t"].max() == pytest.approx(10.0)
    # the table changed after its record: run
    table = cell / "paths.train.parquet"
    good = table.read_bytes()
    pd.read_parquet(table).assign(x=0.0).to_parquet(table, index=False)
    copied, df = evaluated()
    assert not copied and df["x"].abs().max() > 1.0
    table.write_bytes(good)
    assert evaluated()[0]
    # an unreadable record: run
    record_file = cell / "paths.train.json"
    text = record_file.read_text()
    record_file.write_text("{not json")
    assert not evaluated()[0]
    record_file.write_text(text)
    # another agent in the cell (retrained, grown): run, and its own paths
    torch.manual_seed(1)
    save_actor(Actor(3, 1), cell / "agent.pt", observations="", env_id="HexpipeTestKinematic-v0")
    copied, df = evaluated()
    assert not copied
    pd.testing.assert_frame_equal(df, evaluate_cell(cell, tp))


def test_a_copied_evaluation_imports_neither_torch_nor_mujoco(cell, tmp_path):
    import subprocess
    import sys

    from hexpipe.rl.evaluate import write_train_job_paths

    write_train_job_paths(cell, load_config()["test_paths"])
    code = (
        "import sys; from hexpipe.cli import main; "
        f"rc = main(['evaluate', '--cell', {str(cell)!r}, '--out', {str(tmp_path / 'p.parquet')!r}]); "
        "print(rc, sorted(m for m in ('torch', 'mujoco', 'pandas') if m in sys.modules))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip().splitlines()[-1] == "0 []", r.stdout + r.stderr
    assert (tmp_path / "p.parquet").read_bytes() == (cell / "paths.train.parquet").read_bytes()
