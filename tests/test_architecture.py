"""The tree's contracts (issue 28): no import circles, the light modules stay light, and the env is built from one
specification for training and evaluation alike."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

import tree_measures  # noqa: E402


def _graph(module_level_only: bool) -> dict[str, set[str]]:
    mods = tree_measures.modules(ROOT)
    edges: dict[str, set[str]] = {m: set() for m in mods}
    for m, path in mods.items():
        for target, deferred, _ in tree_measures.imports(path, set(mods)):
            if target != m and target in mods and not (module_level_only and deferred):
                edges[m].add(target)
    return edges


def test_the_package_has_no_import_circle():
    """Neither through module-level imports nor through the deferred ones inside functions."""
    assert tree_measures.circles(_graph(module_level_only=True)) == []
    assert tree_measures.circles(_graph(module_level_only=False)) == []


def test_circles_are_found():
    """The check above can fail: a two-module and a three-module circle are reported, a chain is not."""
    assert tree_measures.circles({"a": {"b"}, "b": {"a"}, "c": {"a"}}) == [["a", "b"]]
    assert tree_measures.circles({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == [["a", "b", "c"]]
    assert tree_measures.circles({"a": {"b"}, "b": {"c"}, "c": set()}) == []


@pytest.mark.parametrize(
    "module, heavy",
    [
        ("hexpipe.config", ("mujoco", "torch", "statsmodels")),  # the workflow computes fingerprints with it
        ("hexpipe.sim.versions", ("mujoco", "torch")),
        ("hexpipe.doe.collect", ("mujoco", "torch")),
        ("hexpipe.doe.predict", ("mujoco", "torch")),
        ("hexpipe.report.reader", ("mujoco", "torch")),
    ],
)
def test_light_modules_do_not_import_the_simulator_or_torch(module, heavy):
    code = f"import sys, {module}; print(sorted(m for m in {heavy!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", f"{module} imports {out.strip()}"


def test_figures_register_in_section_module_order():
    """Importing the figures package registers every section module's figures, in the order of MODULES: the
    order of figures within a report section does not depend on how an import sorter orders imports."""
    from hexpipe.report import figures
    from hexpipe.report.figures.base import REGISTRY

    modules = [entry.draw.__module__.rsplit(".", 1)[-1] for entry in REGISTRY]
    first = {m: modules.index(m) for m in dict.fromkeys(modules)}
    assert list(first) == [m for m in figures.MODULES if m in first]
    assert sorted(first.values()) == list(first.values())


def test_training_and_evaluation_build_the_env_from_one_spec(tmp_path):
    """agent.pt stores the cell's env spec verbatim, and evaluation rebuilds the env from it; the cell holds
    exactly the files the train rules declare."""
    from hexpipe import results as L
    from hexpipe.rl.agent import load_actor
    from hexpipe.rl.environment import agent_env_spec, make_env
    from hexpipe.rl.hyperparameters import Hyperparameters
    from hexpipe.rl.train import train_cell

    hp = Hyperparameters(
        observations="CE", episodes=1, episode_seconds=0.5, control_dt=0.1, window=1, minibatch=4,
        warmup_steps=4, checkpoint_every=5, preset="tiny", tilt_scale=3.0, reward_weights=(1, 2, 3, 4, 5),
    )  # fmt: skip
    train_cell(hp, tmp_path / "c", quiet=True)
    # the files a training job leaves are the ones the train rules declare (output: **L.train_outputs(cell))
    assert {f.name for f in (tmp_path / "c").iterdir() if f.is_file()} == set(L.TRAIN_OUTPUTS.values())
    _, meta = load_actor(tmp_path / "c" / "agent.pt")
    assert meta["env_spec"] == hp.env_spec()
    env = make_env(agent_env_spec(meta), episode_seconds=2.0).unwrapped
    trained = make_env(hp.env_spec()).unwrapped
    for name in ("observations", "control_dt", "tilt_scale", "c1", "c5", "reward_horizon", "h_ref"):
        assert getattr(env, name) == getattr(trained, name), name
    assert (env.c1, env.c5, env.tilt_scale, env.reward_horizon) == (1.0, 5.0, 3.0, 0.5)
    assert env.episode_seconds == 2.0 and trained.episode_seconds == 0.5


@pytest.mark.parametrize(
    "form, weights, says",
    [
        ("rough", [1, 2, 3, 4, 5], "must be one of ('thesis', 'ts_weighted'), got 'rough'"),
        ("thesis", [1, 2, 3, 4], "needs 5 values C1..C5, got 4"),
        ("thesis", [1, 2, 3, 4, float("nan")], "must be finite"),
        ("thesis", [1, 2, "x", 4, 5], "must be 5 numbers C1..C5"),
    ],
)
def test_the_reward_configuration_has_one_check(form, weights, says):
    """The study's configuration, the cell's hyperparameters (both in the YAML's names) and the env (its argument
    names) reject a bad reward with the same check (hexpipe.check_reward; the schema only types it), and share
    one default for the weights (issue 28 item 3)."""
    import dataclasses

    from hexpipe import REWARD_WEIGHTS
    from hexpipe.config import ConfigError, load_config
    from hexpipe.rl.hyperparameters import Hyperparameters, check_hyperparameters
    from hexpipe.sim.env import HexapodTrajectoryEnv

    hp = dataclasses.replace(Hyperparameters(), reward_form=form, reward_weights=weights)
    with pytest.raises(ValueError, match=r"^reward\.(form|weights) ") as from_config:
        check_hyperparameters(hp)
    with pytest.raises(ValueError, match=r"^reward_(form|weights) ") as from_env:
        HexapodTrajectoryEnv(reward_form=form, reward_weights=weights)
    assert says in str(from_config.value) and says in str(from_env.value)
    with pytest.raises(ConfigError, match=r"reward\.(form|weights)") as from_yaml:
        load_config(overrides={"reward": {"form": form, "weights": weights}})
    # the schema types the YAML (a weight that is not a number stops there, in the schema's words)
    assert says in str(from_yaml.value) or "is not of type 'number'" in str(from_yaml.value)
    env = HexapodTrajectoryEnv()
    assert tuple(Hyperparameters().reward_weights) == REWARD_WEIGHTS == (env.c1, env.c2, env.c3, env.c4, env.c5)
    env.close()
