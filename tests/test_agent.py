"""hexpipe.rl.agent: the thesis networks and the agent.pt round trip."""

import math

import pytest
import torch

from hexpipe.rl.agent import FINAL_INIT, Actor, Critic, act, load_actor, save_actor


def test_shapes_and_range():
    a, c = Actor(91, 30), Critic(91, 30)
    obs = torch.randn(7, 91) * 10
    out = a(obs)
    assert out.shape == (7, 30) and out.abs().max() <= 1.0
    assert c(obs, out).shape == (7, 1)
    assert [m.out_features for m in (a.fc1, a.fc2, a.out)] == [400, 300, 30]
    assert [m.out_features for m in (c.fc1, c.fc2, c.act_fc, c.out)] == [400, 300, 300, 1]


def test_fan_in_init():
    torch.manual_seed(0)
    a, c = Actor(120, 30), Critic(120, 30)
    for layer, fan_in in [(a.fc1, 120), (a.fc2, 400), (c.fc1, 120), (c.fc2, 400), (c.act_fc, 30)]:
        bound = 1 / math.sqrt(fan_in)
        assert layer.weight.abs().max() <= bound
        assert layer.weight.abs().max() > 0.9 * bound  # uses the whole range: in_features, not out
    for layer in (a.out, c.out):
        assert layer.weight.abs().max() <= FINAL_INIT


def test_critic_split_equals_forward():
    c = Critic(10, 3)
    obs, u = torch.randn(5, 10), torch.randn(5, 3)
    assert torch.equal(c(obs, u), c.head(c.obs_features(obs), u))


def test_actor_equals_its_layers_as_modules():
    """preact calls the layers' F.linear directly (issue 15): the same numbers as the modules' calls,
    for one observation (the trainer's act) and for a batch."""
    torch.manual_seed(2)
    a = Actor(69, 30)
    for obs in (torch.randn(69), torch.randn(64, 69)):
        modules = a.out(torch.relu(a.fc2(torch.relu(a.fc1(obs)))))
        assert torch.equal(a.preact(obs), modules) and torch.equal(a(obs), torch.tanh(modules))


def test_load_actor_round_trip(tmp_path):
    torch.manual_seed(1)
    a = Actor(76, 30)
    save_actor(a, tmp_path / "agent.pt", observations="BE", normalisation=2, env_id="x")
    b, meta = load_actor(tmp_path / "agent.pt")
    obs = torch.randn(4, 76)
    assert torch.equal(a(obs), b(obs))
    assert meta["observations"] == "BE" and meta["obs_dim"] == 76 and meta["act_dim"] == 30
    assert meta["normalisation"] == 2 and meta["hidden"] == [400, 300]
    assert not b.training
    assert act(b, obs[0].numpy()).shape == (30,)


def test_an_agent_files_env_spec_rebuilds_the_training_env():
    """A new agent file's env spec is used verbatim; an older file's control step, tilt gain, reward and
    scenario reach the evaluation env from its separate fields (the env's defaults where it has none); an
    agent of another observation normalisation is refused."""
    from hexpipe.rl.environment import agent_env_spec, make_env
    from hexpipe.rl.hyperparameters import Hyperparameters

    hp = Hyperparameters(observations="C", control_dt=0.1, tilt_scale=4.0, episode_seconds=3.0)
    spec = hp.env_spec()
    assert agent_env_spec({"env_spec": spec, "normalisation": 2}) == spec
    assert spec["kwargs"]["reward_horizon"] == 3.0  # resolved: an evaluation of other length keeps it
    old = {"observations": "C", "control_dt": 0.1, "tilt_scale": 4.0, "scenario_env": {"payload_mass": 0.5}}
    legacy = agent_env_spec(old)
    assert legacy["kwargs"] == {"observations": "C", "control_dt": 0.1, "tilt_scale": 4.0}
    assert legacy["scenario_env"] == {"payload_mass": 0.5}
    assert agent_env_spec({"observations": "BE"})["kwargs"] == {"observations": "BE"}
    assert agent_env_spec(old, scenario_env={})["scenario_env"] == {}
    env = make_env(spec, episode_seconds=1.0).unwrapped
    assert env.control_dt == 0.1 and env.tilt_scale == 4.0 and env.episode_seconds == 1.0
    assert env.reward_horizon == 3.0
    with pytest.raises(ValueError, match="normalisation version 1"):
        agent_env_spec({"env_spec": spec, "normalisation": 1})


def test_load_actor_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_actor(tmp_path / "missing.pt")
    torch.save({"something": 1}, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="not a hexpipe agent"):
        load_actor(tmp_path / "bad.pt")
