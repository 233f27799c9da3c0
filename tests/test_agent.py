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


def test_env_kwargs_rebuild_the_training_env():
    """An agent file's control step and tilt gain reach the evaluation env; older files get the defaults."""
    from hexpipe.rl.agent import env_kwargs

    assert env_kwargs({"observations": "C", "control_dt": 0.1, "tilt_scale": 4.0}) == {
        "observations": "C",
        "control_dt": 0.1,
        "tilt_scale": 4.0,
    }
    assert env_kwargs({"observations": "BE"}) == {"observations": "BE"}


def test_load_actor_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_actor(tmp_path / "missing.pt")
    torch.save({"something": 1}, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="not a hexpipe agent"):
        load_actor(tmp_path / "bad.pt")
