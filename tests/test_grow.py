"""Growing a finished cell's budget (issue 25): prefix identity, the end state, growing, lowering.

A cell trained for e episodes is the first e episodes of one trained for E > e (nothing in an episode's
training reads the budget), so a finished cell's end state (``<cell>.end``) continued to E equals a cell
trained for E from the start. Checked on the hexapod at the smoke and demo presets' settings (demo: e = 8,
E = 10, so gradient updates happen: the first after 1000 steps, in episode 7) and on Pendulum for the rest.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import pandas as pd
import pytest
import torch
import yaml

from hexpipe.config import DEFAULT_CONFIG, hyperparameters_from_config, load_config
from hexpipe.results import checkpoint_dir, end_state_dir
from hexpipe.rl.checkpoint import Checkpointer
from hexpipe.rl.hyperparameters import BUDGET_KEYS
from hexpipe.rl.train import end_state_episode, train_cell
from tests.test_train import TINY, actor_state, assert_same_cell, cli, digest, episodes_without_wall, tiny_hp

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater:UserWarning")
BUDGETS = {"smoke": (4, 6), "demo": (8, 10)}  # (e, E)


def hexapod_hp(preset: str, episodes: int):
    hp = hyperparameters_from_config(load_config(), observations="ABCDEFG", replicant=1, preset_name=preset, threads=1)
    return dataclasses.replace(hp, episodes=episodes)


def cell_json(out: Path) -> dict:
    return json.loads((out / "cell.json").read_text())


def end_episodes(out: Path, hp) -> int | str | None:
    return end_state_episode(Checkpointer(end_state_dir(out)), hp.continuation_key())


@pytest.fixture(scope="module", params=sorted(BUDGETS))
def cells(request, tmp_path_factory):
    """A hexapod cell of e episodes (end state kept) and one of E from the start, at a preset's settings."""
    preset = request.param
    e, E = BUDGETS[preset]
    root = tmp_path_factory.mktemp(preset)
    train_cell(hexapod_hp(preset, e), root / "short", quiet=True)
    train_cell(hexapod_hp(preset, E), root / "long", quiet=True, keep_end_state=False)
    return preset, e, E, root


def test_prefix_identity(cells):
    """Trained with episodes e = the first e episodes of a cell trained with E > e, bit for bit."""
    preset, e, E, root = cells
    short, long = episodes_without_wall(root / "short"), episodes_without_wall(root / "long")
    assert len(short) == e and len(long) == E
    assert short["updates"].sum() > 0  # gradient steps happened within the prefix
    pd.testing.assert_frame_equal(short, long.iloc[:e], check_exact=True)
    window = hexapod_hp(preset, e).window
    assert cell_json(root / "short")["final_average_reward"] == float(short["return"].iloc[-window:].mean())


def test_grown_cell_equals_one_trained_at_the_new_budget(cells, tmp_path, monkeypatch):
    """e episodes, end state kept, then E: the same episodes, actor and final average as E from the start,
    and only the E - e new episodes are trained."""
    preset, e, E, root = cells
    grown = tmp_path / "grown"
    shutil.copytree(root / "short", grown)
    shutil.copytree(end_state_dir(root / "short"), end_state_dir(grown))
    assert end_episodes(grown, hexapod_hp(preset, E)) == e
    for name in ("cell.json", "episodes.parquet", "agent.pt"):  # as Snakemake does before rerunning the job
        (grown / name).unlink()
    import hexpipe.rl.environment as environment

    resets = []
    make_env = environment.make_env

    def counting_env(spec, **kw):
        env = make_env(spec, **kw)
        reset = env.reset
        env.reset = lambda **k: resets.append(1) or reset(**k)
        return env

    monkeypatch.setattr(environment, "make_env", counting_env)
    res = train_cell(hexapod_hp(preset, E), grown, quiet=True)
    assert len(resets) == E - e and res.resumed_from == e and res.grown_from == e
    assert_same_cell(root / "long", grown)
    meta, ref = cell_json(grown), cell_json(root / "long")
    assert meta["final_average_reward"] == ref["final_average_reward"]
    assert meta["grown_from_episode"] == meta["resumed_from_episode"] == e and ref["grown_from_episode"] is None
    assert end_episodes(grown, hexapod_hp(preset, E)) == E and not checkpoint_dir(grown).exists()


def test_growing_with_another_window_and_checkpoint_interval(tmp_path):
    """The budget keys (episodes, checkpoint_every, window) may all change: restored rows get the new
    window's running average; the result equals the new settings trained from the start."""
    assert set(BUDGET_KEYS) == {"episodes", "checkpoint_every", "window"}
    hp = tiny_hp(episodes=5, buffer_size=150)  # 200 steps: the buffer wraps while growing
    assert hp.continuation_key() == {k: v for k, v in hp.fingerprint().items() if k not in BUDGET_KEYS}
    assert hp.fingerprint()["episodes"] == 5  # the fingerprint (Snakemake's rerun trigger) is unchanged
    train_cell(hp, tmp_path / "grown", quiet=True)
    new = dataclasses.replace(hp, episodes=9, window=4, checkpoint_every=3)
    train_cell(new, tmp_path / "ref", quiet=True)
    res = train_cell(new, tmp_path / "grown", quiet=True)
    assert res.grown_from == 5
    assert_same_cell(tmp_path / "ref", tmp_path / "grown")
    assert cell_json(tmp_path / "grown")["final_average_reward"] == cell_json(tmp_path / "ref")["final_average_reward"]
    # and again, from the grown end state; the stored transitions are the same as the reference's
    final = dataclasses.replace(new, episodes=11)
    train_cell(final, tmp_path / "ref2", quiet=True)
    assert train_cell(final, tmp_path / "grown", quiet=True).grown_from == 9
    assert_same_cell(tmp_path / "ref2", tmp_path / "grown")
    assert digest(end_state_dir(tmp_path / "ref2")).keys() == digest(end_state_dir(tmp_path / "grown")).keys()


def test_a_crash_while_growing_resumes_the_grown_run(tmp_path):
    hp = tiny_hp(episodes=4)
    train_cell(hp, tmp_path / "c", quiet=True)
    new = dataclasses.replace(hp, episodes=8)
    before = digest(end_state_dir(tmp_path / "c"))
    assert train_cell(new, tmp_path / "c", quiet=True, stop_after_episodes=6) is None  # killed after ep 6
    # the grow worked on a (hard-linked) copy: the finished cell's end state is as it was
    assert digest(end_state_dir(tmp_path / "c")) == before and checkpoint_dir(tmp_path / "c").exists()
    shutil.copytree(tmp_path / "c", tmp_path / "abandoned")
    shutil.copytree(checkpoint_dir(tmp_path / "c"), checkpoint_dir(tmp_path / "abandoned"))
    shutil.copytree(end_state_dir(tmp_path / "c"), end_state_dir(tmp_path / "abandoned"))
    res = train_cell(new, tmp_path / "c", quiet=True)
    assert (res.resumed_from, res.grown_from) == (6, 4)
    train_cell(new, tmp_path / "ref", quiet=True)
    assert_same_cell(tmp_path / "ref", tmp_path / "c")
    # a grow abandoned (its checkpoint removed, the budget back at 4): the 4-episode cell, from its end state
    shutil.rmtree(checkpoint_dir(tmp_path / "abandoned"))
    res = train_cell(hp, tmp_path / "abandoned", quiet=True)
    assert res.grown_from == 4
    train_cell(hp, tmp_path / "ref4", quiet=True)
    assert_same_cell(tmp_path / "ref4", tmp_path / "abandoned")


def test_force_retrains_from_the_start(tmp_path):
    """--force means retrain: neither the end state nor a checkpoint is continued."""
    args = ("train", "--env", "Pendulum-v1", "--observations", "none", "--replicant", "0", "--preset", "tiny")
    cfg = yaml.safe_load(DEFAULT_CONFIG.read_text())
    cfg["presets"]["tiny"] = dict(TINY, episodes=3)
    path = tmp_path / "design.yaml"
    path.write_text(yaml.safe_dump(cfg))
    out = tmp_path / "c"
    assert cli(*args, "--config", str(path), "--out", str(out)).returncode == 0
    assert end_state_dir(out).is_dir()
    r = cli(*args, "--config", str(path), "--out", str(out), "--force")
    assert r.returncode == 0, r.stderr
    assert f"--force: removing {end_state_dir(out)}" in r.stderr
    meta = cell_json(out)
    assert meta.get("grown_from_episode") is None and meta["resumed_from_episode"] is None


def test_keep_end_state_false_leaves_none(tmp_path):
    hp = tiny_hp(episodes=4)
    train_cell(hp, tmp_path / "none", quiet=True, keep_end_state=False)
    assert not end_state_dir(tmp_path / "none").exists() and not checkpoint_dir(tmp_path / "none").exists()
    # growing without keeping: the end state it continued is consumed, none is left
    train_cell(hp, tmp_path / "c", quiet=True)
    assert end_episodes(tmp_path / "c", hp) == 4
    res = train_cell(dataclasses.replace(hp, episodes=6), tmp_path / "c", quiet=True, keep_end_state=False)
    assert res.grown_from == 4
    assert not end_state_dir(tmp_path / "c").exists() and not checkpoint_dir(tmp_path / "c").exists()


def test_lowered_budget_trains_afresh_and_keeps_the_longer_end_state(tmp_path, capsys):
    hp = tiny_hp(episodes=8)
    cell = tmp_path / "c"
    train_cell(hp, cell, quiet=True)
    train_cell(hp, tmp_path / "ref8", quiet=True, keep_end_state=False)
    before = digest(end_state_dir(cell))
    low = dataclasses.replace(hp, episodes=5)
    res = train_cell(low, cell, quiet=True)
    assert res.resumed_from is None and res.grown_from is None
    assert "beyond this run's 5: training" in capsys.readouterr().err
    train_cell(low, tmp_path / "ref5", quiet=True)
    assert_same_cell(tmp_path / "ref5", cell)
    assert digest(end_state_dir(cell)) == before  # untouched, also without keep_end_state
    train_cell(low, cell, quiet=True, keep_end_state=False)
    assert digest(end_state_dir(cell)) == before and not checkpoint_dir(cell).exists()
    # back to 8: continued from the end state with nothing left to train, equal to the first 8-episode cell
    res = train_cell(hp, cell, quiet=True)
    assert res.grown_from == 8
    assert_same_cell(tmp_path / "ref8", cell)


def test_a_checkpoint_beyond_the_budget_is_refused_and_kept(tmp_path):
    hp = tiny_hp(episodes=8)
    train_cell(hp, tmp_path / "c", quiet=True, stop_after_episodes=6)
    ck = checkpoint_dir(tmp_path / "c")
    before = digest(ck)
    with pytest.raises(ValueError, match="holds 6 episodes, beyond this run's 4: raise episodes"):
        train_cell(dataclasses.replace(hp, episodes=4), tmp_path / "c", quiet=True)
    assert digest(ck) == before


def test_an_end_state_of_another_configuration_is_replaced(tmp_path, capsys):
    cell = tmp_path / "c"
    train_cell(tiny_hp(episodes=4), cell, quiet=True)
    other = tiny_hp(episodes=4, gamma=0.9)
    assert end_episodes(cell, other) == "other"
    res = train_cell(other, cell, quiet=True)
    assert res.grown_from is None and "belongs to a different configuration" in capsys.readouterr().err
    assert end_episodes(cell, other) == 4
    train_cell(tiny_hp(episodes=4), cell, quiet=True, keep_end_state=False)  # and removed without keeping
    assert not end_state_dir(cell).exists()


def test_end_state_holds_one_generation_and_the_final_actor(tmp_path):
    hp = tiny_hp(episodes=4)
    train_cell(hp, tmp_path / "c", quiet=True)
    end = Checkpointer(end_state_dir(tmp_path / "c"))
    assert [p.name for p in end.generations()] == ["state.pt"]
    state = end.load()
    assert state["episode"] == 4 and state["stored"] == 160 and len(state["rows"]) == 4
    actor = actor_state(tmp_path / "c")
    for k, v in actor.items():  # the end state's actor is the one agent.pt holds
        assert torch.equal(state["loss"][f"actor_network_params.module.{k}"], v), k


def test_cli_reads_keep_end_state_from_the_preset(tmp_path):
    cfg = yaml.safe_load(DEFAULT_CONFIG.read_text())
    cfg["presets"]["tiny"] = dict(TINY, episodes=3, keep_end_state=False)
    cfg["presets"]["tiny_keep"] = dict(TINY, episodes=3)
    path = tmp_path / "design.yaml"
    path.write_text(yaml.safe_dump(cfg))
    for preset, kept in (("tiny", False), ("tiny_keep", True)):
        out = tmp_path / preset
        r = cli(
            "train", "--env", "Pendulum-v1", "--observations", "none", "--replicant", "0",
            "--preset", preset, "--config", str(path), "--out", str(out),
        )  # fmt: skip
        assert r.returncode == 0, r.stderr
        assert end_state_dir(out).is_dir() == kept and not checkpoint_dir(out).exists()
