"""Train one DDPG cell (observation set x replicant) — SPEC §5, issue 3.

    hexpipe train --observations ABCD --replicant 3 --preset demo --out results/cells/ABCD/r3

The loop (:func:`train_cell`) reads top to bottom: act (actor + Ornstein-Uhlenbeck noise), step the
environment, store the transition (reward × ``reward_scale``) in a TorchRL replay buffer, update (both
DDPG losses back-propagated before either optimizer steps; the critic alone for the first
``critic_only_updates``), soft-update the targets. TorchRL provides the loss (:class:`ThesisDDPGLoss`,
a :class:`torchrl.objectives.DDPGLoss`), the target updater (``SoftUpdate``) and the replay buffer and
its sampler. The per-step path avoids TensorDict traffic where it costs (issue 15): :class:`OUNoise`
computes TorchRL's ``OrnsteinUhlenbeckProcessModule`` bit for bit, one transition TensorDict is refilled
in place, and :func:`minibatch_reader` reads the sampler's rows straight from the buffer's storage (both
tested against TorchRL's own calls). The environment is driven as a plain gymnasium env so that seeded
resets and the per-step ``info`` reward terms stay simple. Subnormal floats are flushed to zero.

A cell writes, in ``--out DIR``: ``episodes.parquet`` (one row per episode: episode, return, each
``reward_*`` term of the env's ``info`` summed, steps, terminated, running_average, wall_seconds,
env_steps, and the diagnostics updates, critic_loss / actor_loss (means over the episode's updates, in
reward-scale units) and
actor_saturation (share of the deterministic actor's outputs beyond ±0.99), and per hidden layer the
share of dead units, ``dead_actor_fc1`` ... ``dead_critic_act_fc`` (all incoming |w| < 1e-6, at the
episode's end), and a profile of the episode's wall time: ``seconds_act`` (actor + noise), ``seconds_env``
(env.step), ``seconds_store`` (reward terms, checks, buffer add), ``seconds_update`` (gradient steps and
soft updates) and ``seconds_other`` (the rest: resets, diagnostics)), ``agent.pt`` (the final
actor, see :mod:`hexpipe.agent`) and, last, ``cell.json`` — a cell is complete exactly when
``cell.json`` exists. Every ``checkpoint_every`` episodes the full training state goes to the sibling
directory ``DIR.ckpt`` (not a declared output); a rerun after any crash, SIGKILL included, resumes from
there and ends bit-identical to an uninterrupted run on the same machine with the same thread count
(``wall_seconds`` aside). The checkpoint is removed when the cell completes.
"""

from __future__ import annotations

import argparse
import dataclasses
import errno
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hexpipe import seeding

HEXAPOD_ENV = "hexpipe/HexapodTrajectory-v0"
CHECKPOINT_FORMAT = 2  # 2: no exploration module state (OUNoise restarts each episode)
#: Version of what the env and the trainer make of a given configuration. Bump it whenever a code change
#: alters what a cell would produce: it is part of every cell's fingerprint and of train_cell's Snakemake
#: params, so cells trained by older code are retrained rather than mixed in. History:
#: 1 = up to commit 376d912; 2 = the reward in [48]'s form (SPEC §4), E and h from the body's underside,
#: flush-to-zero of subnormal floats, dead-unit diagnostics.
BEHAVIOUR_VERSION = 2
DEAD_WEIGHT = 1e-6  # a unit is dead when every incoming weight has |w| below this (episodes.dead_*)
OUTPUTS = ("episodes.parquet", "agent.pt", "cell.json")
SATURATED = 0.99  # |tanh output| above this counts as a saturated actor output (episodes.actor_saturation)
RATES = {  # (actor lr, actor L2, critic lr, critic L2) — SPEC §5
    "reference48": (1e-4, 1e-5, 1e-3, 2e-4),
    "thesis_text": (1e-3, 2e-4, 1e-4, 1e-5),
}


@dataclass
class Hyperparameters:
    """Everything that determines a cell's training; presets fill the budget fields, ``ddpg:`` the rest."""

    # --- identity of the cell
    env_id: str = HEXAPOD_ENV
    """gymnasium environment id; any env with a Box action space works (the hexapod gets ``observations``)"""
    observations: str = "ABCDEFG"
    """observation-set letters in order ("" = none); only passed to the hexapod env"""
    replicant: int = 0
    """replicant number within the observation set (enters the seed)"""
    base_seed: int = 1234
    """study-wide base seed; the cell seed is ``seeding.cell_seed(base_seed, observations, replicant)``"""
    preset: str = "custom"
    """name of the budget preset (recorded only)"""
    common_starts: bool = True
    """episode k of replicant r starts from the same offset in every observation set (seeding.start_seed)"""
    # --- budget (presets)
    episodes: int = 60
    """number of training episodes"""
    episode_seconds: float = 5.0
    """episode length in simulated seconds (steps = seconds / env dt)"""
    control_dt: float = 0.025
    """control sample time Ts of the hexapod env in seconds: the agent acts (and learns) once per Ts"""
    tilt_scale: float = 1.0
    """gain on the vector part (x, y, z) of the body-tilt quaternion observation C, then saturated at ±1
    (1 = the raw unit quaternion)"""
    # --- reward (config reward:, SPEC §4; hexapod env only)
    reward_form: str = "thesis"
    """thesis ([48]'s form: k = Ts / reward_reference_dt) or ts_weighted (k = Ts, hexpipe before version 2)"""
    reward_weights: list = field(default_factory=lambda: [50.0, 5.0, 50.0, 50.0, 1000.0])
    """C1..C5 of eq. 12 (Table 7): forward speed, tilt, offset, height, constant"""
    reward_reference_dt: float = 0.025
    """Ts in seconds at which the thesis form's k is 1 (the thesis's Ts)"""
    h_ref: float | None = None
    """reference height of the body's underside in m; None = the nominal gait's mean (env default)"""
    reward_horizon: float | None = None
    """T_f of the constant term C5 * Ts / T_f in seconds; None = the episode length"""
    window: int = 15
    """running-average window in episodes; final average reward = mean return of the last ``window``"""
    minibatch: int = 64
    """transitions per gradient step"""
    warmup_steps: int = 1000
    """environment steps collected (with the noisy actor) before the first gradient step"""
    update_every: int = 1
    """one update every this many environment steps (1 = one per step, the thesis)"""
    updates_per_step: int = 1
    """gradient steps (each with its own minibatch and soft update) per update (1 = the thesis)"""
    checkpoint_every: int = 10
    """episodes between checkpoints"""
    # --- algorithm (config ddpg:, identical for every preset)
    rates: str = "reference48"
    """learning-rate/L2 set: reference48 (actor 1e-4/1e-5, critic 1e-3/2e-4) or thesis_text (swapped)"""
    gamma: float = 0.99
    """discount factor"""
    tau: float = 1e-3
    """target-network smoothing factor (Polyak)"""
    buffer_size: int = 1_000_000
    """replay-buffer capacity in transitions"""
    ou_theta: float = 0.15
    """Ornstein-Uhlenbeck mean-attraction constant"""
    ou_sigma: float = 0.1
    """Ornstein-Uhlenbeck noise scale (standard deviation per sqrt(second))"""
    ou_dt: float | None = None
    """Ornstein-Uhlenbeck time step in seconds; None = the control sample time Ts (as MATLAB's noise uses)"""
    grad_clip: float = 1.0
    """gradient threshold: each parameter tensor's gradient is scaled to L2 norm <= this (MATLAB's l2norm)"""
    actor_preact_penalty: float = 0.0
    """weight of mean(pre-tanh actor output ** 2) added to the actor loss (0 = plain DDPG)"""
    reward_scale: float = 1.0
    """rewards are multiplied by this before they are stored (the critic learns Q in these units; returns
    are reported unscaled; the optimal policy does not change)"""
    critic_only_updates: int = 0
    """gradient steps that train the critic alone before the actor starts learning (0 = from the first)"""
    weight_decay: str = "coupled"
    """how the L2 factors act: coupled (L2 * w added to the gradient before Adam, as MATLAB's
    L2RegularizationFactor) or decoupled (AdamW: w shrinks by lr * L2 * w per step, outside Adam)"""
    precision: str = "float32"
    """matmul precision of the update: float32, or bfloat16 (CPU autocast; weights and Adam stay float32)"""
    threads: int = 1
    """torch intra-op threads (bit-identity holds for a fixed thread count)"""

    def rate_values(self) -> tuple[float, float, float, float]:
        return RATES[self.rates]

    def ou_time_step(self) -> float:
        """The OU noise's time step in s: ``ou_dt``, else the control step Ts."""
        return float(self.ou_dt if self.ou_dt is not None else self.control_dt)

    def fingerprint(self) -> dict[str, Any]:
        """Everything that decides what this cell trains, and nothing else.

        A checkpoint resumes only under an equal fingerprint, and the workflow passes it as train_cell's
        params, so changing any of it retrains exactly the cells it changes. The thread count is left out
        (it changes only the last bits), and so is ``tilt_scale`` for a hexapod cell without C (it
        scales an observation that cell does not have). ``behaviour`` is :data:`BEHAVIOUR_VERSION`.
        """
        d = dataclasses.asdict(self)
        d.pop("threads")
        if self.env_id.startswith("hexpipe/") and "C" not in self.observations:
            d.pop("tilt_scale")
        d["reward_weights"] = [float(c) for c in d["reward_weights"]]
        d["behaviour"] = BEHAVIOUR_VERSION
        return d

    def env_reward_kwargs(self) -> dict[str, Any]:
        """The reward arguments of the hexapod env (None = the env's default)."""
        kw: dict[str, Any] = {
            "reward_form": self.reward_form,
            "reward_weights": tuple(self.reward_weights),
            "reward_reference_dt": self.reward_reference_dt,
            "reward_horizon": self.reward_horizon,
        }
        if self.h_ref is not None:
            kw["h_ref"] = self.h_ref
        return kw


# --------------------------------------------------------------------------------------------------
# configuration -> hyperparameters


def hyperparameters_from_config(
    cfg: dict[str, Any],
    *,
    observations: str,
    replicant: int,
    preset_name: str | None = None,
    env_id: str = HEXAPOD_ENV,
    threads: int | None = None,
) -> Hyperparameters:
    """Build the hyperparameters of one cell from a loaded config (``hexpipe.config.load_config``)."""
    from hexpipe.config import preset as get_preset

    letters = "".join(cfg["design"]["factors"])
    obs = seeding.canonical_observations(observations, letters)
    if int(replicant) < 0:
        raise ValueError(f"replicant must be >= 0, got {replicant}")
    budget = get_preset(cfg, preset_name)
    ddpg = dict(cfg.get("ddpg", {}))
    fields_ = {f.name for f in dataclasses.fields(Hyperparameters)}
    unknown = set(ddpg) - fields_
    if unknown:
        raise ValueError(f"config ddpg: unknown key(s) {sorted(unknown)}")
    budget_keys = {k: v for k, v in budget.items() if k in fields_ and k not in ("preset",)}
    reward = dict(cfg.get("reward", {}))
    unknown = set(reward) - set(REWARD_KEYS)
    if unknown:
        raise ValueError(f"config reward: unknown key(s) {sorted(unknown)}; known: {sorted(REWARD_KEYS)}")
    reward_fields = {REWARD_KEYS[k]: (list(map(float, v)) if k == "weights" else v) for k, v in reward.items()}
    hp = Hyperparameters(
        env_id=env_id,
        observations=obs,
        replicant=int(replicant),
        base_seed=int(cfg["base_seed"]),
        common_starts=bool(cfg.get("common_starts", Hyperparameters.common_starts)),
        tilt_scale=float(cfg.get("tilt_scale", Hyperparameters.tilt_scale)),
        preset=budget["name"],
        **budget_keys,
        **ddpg,
        **reward_fields,
    )
    if threads is not None:
        hp.threads = int(threads)
    check_hyperparameters(hp)
    return hp


#: config ``reward:`` key -> Hyperparameters field
REWARD_KEYS = {
    "form": "reward_form",
    "weights": "reward_weights",
    "reference_dt": "reward_reference_dt",
    "h_ref": "h_ref",
    "horizon": "reward_horizon",
}


def training_params(
    cfg: dict[str, Any], observations: str, replicant: int, preset_name: str | None = None
) -> dict[str, Any]:
    """The fingerprint of one cell of a config: train_cell's Snakemake params (see ``fingerprint``)."""
    return hyperparameters_from_config(
        cfg, observations=observations, replicant=replicant, preset_name=preset_name
    ).fingerprint()


def check_hyperparameters(hp: Hyperparameters) -> None:
    if hp.rates not in RATES:
        raise ValueError(f"ddpg.rates must be one of {sorted(RATES)}, got {hp.rates!r}")
    if hp.precision not in ("float32", "bfloat16"):
        raise ValueError(f"ddpg.precision must be float32 or bfloat16, got {hp.precision!r}")
    if hp.threads < 1:
        raise ValueError(f"--threads must be >= 1, got {hp.threads}")
    for name in (
        "episodes",
        "window",
        "minibatch",
        "update_every",
        "updates_per_step",
        "checkpoint_every",
        "buffer_size",
    ):
        if getattr(hp, name) < 1:
            raise ValueError(f"{name} must be >= 1, got {getattr(hp, name)}")
    if not hp.reward_scale > 0:
        raise ValueError(f"ddpg.reward_scale must be > 0, got {hp.reward_scale}")
    if hp.critic_only_updates < 0:
        raise ValueError(f"ddpg.critic_only_updates must be >= 0, got {hp.critic_only_updates}")
    if hp.weight_decay not in ("coupled", "decoupled"):
        raise ValueError(f"ddpg.weight_decay must be coupled or decoupled, got {hp.weight_decay!r}")
    from hexpipe import REWARD_FORMS

    if hp.reward_form not in REWARD_FORMS:
        raise ValueError(f"reward.form must be one of {REWARD_FORMS}, got {hp.reward_form!r}")
    if len(hp.reward_weights) != 5:
        raise ValueError(f"reward.weights needs 5 values C1..C5, got {len(hp.reward_weights)}")


# --------------------------------------------------------------------------------------------------
# the TorchRL pieces


def _lazy_torch():
    import torch  # noqa: F401  (imported lazily: `hexpipe --help` must stay fast)

    return torch


def build_loss(obs_dim: int, act_dim: int, hp: Hyperparameters, init_seed: int):
    """Actor, critic, their targets and the loss, with weights drawn from ``init_seed`` only."""
    torch = _lazy_torch()
    from hexpipe.agent import Actor, Critic

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(init_seed)
        actor, critic = Actor(obs_dim, act_dim), Critic(obs_dim, act_dim)
    loss = ThesisDDPGLoss(actor, critic, gamma=hp.gamma, preact_penalty=hp.actor_preact_penalty, precision=hp.precision)
    return loss


def _make_loss_class():
    torch = _lazy_torch()
    from tensordict import TensorDict
    from tensordict.nn import TensorDictModule
    from torchrl.objectives import DDPGLoss

    class _ThesisDDPGLoss(DDPGLoss):
        """TorchRL's DDPGLoss with the thesis's networks, computed in one pass.

        Same losses as :class:`torchrl.objectives.DDPGLoss` (``super().forward`` gives the reference,
        tested equal): critic ``mean((Q(s,a) - y)^2)`` with ``y = r + gamma (1 - terminated) Q'(s', mu'(s'))``
        and actor ``-mean(Q(s, mu(s)))`` through a detached copy of the critic. Two savings: the critic's
        observation branch (which does not depend on the action) is evaluated once and shared by both
        losses, and the hidden layers' matmuls can run under bfloat16 autocast (output layers stay
        float32). Adds the optional pre-tanh penalty
        ``preact_penalty * mean(mu_pre(s)^2)`` to the actor loss (SPEC §5's prototype evidence).
        """

        def __init__(self, actor, critic, *, gamma: float, preact_penalty: float = 0.0, precision: str = "float32"):
            super().__init__(
                TensorDictModule(actor, in_keys=["observation"], out_keys=["action"]),
                TensorDictModule(critic, in_keys=["observation", "action"], out_keys=["state_action_value"]),
                delay_actor=True,
                delay_value=True,
            )
            self.make_value_estimator(gamma=gamma)
            self.gamma = float(gamma)
            self.preact_penalty = float(preact_penalty)
            self.autocast_dtype = torch.bfloat16 if precision == "bfloat16" else None

        @property
        def actor(self):
            return self.actor_network.module

        @property
        def critic(self):
            return self.value_network.module

        def forward(self, tensordict):  # noqa: D102
            nxt = tensordict.get("next")
            return self.losses(
                tensordict.get("observation"),
                tensordict.get("action"),
                nxt.get("reward"),
                nxt.get("observation"),
                nxt.get("terminated"),
            )

        def losses(self, obs, act, reward, next_obs, terminated):
            """The losses from a minibatch's tensors (what ``forward`` reads from a TensorDict)."""
            reward = reward.reshape(-1)
            not_term = (~terminated).reshape(-1).to(reward.dtype)
            actor, critic = self.actor, self.critic
            amp = self.autocast_dtype is not None

            def q_head(features, a):  # output layer in float32 (Q needs more than bf16's 3 digits)
                h = torch.relu(features + critic.act_fc(a))
                with torch.autocast("cpu", enabled=False):
                    return critic.out(h.float()).reshape(-1)

            def pre_tanh(o):  # likewise the actor's output layer
                h = torch.relu(actor.fc2(torch.relu(actor.fc1(o))))
                with torch.autocast("cpu", enabled=False):
                    return actor.out(h.float())

            with torch.autocast("cpu", dtype=self.autocast_dtype or torch.bfloat16, enabled=amp):
                with torch.no_grad():
                    with self.target_actor_network_params.to_module(self.actor_network):
                        next_act = torch.tanh(pre_tanh(next_obs))
                    with self.target_value_network_params.to_module(self.value_network):
                        next_q = q_head(critic.obs_features(next_obs), next_act)
                    target = reward + self.gamma * not_term * next_q
                # the online networks' parameters *are* actor_network_params / value_network_params
                features = critic.obs_features(obs)
                q = q_head(features, act)
                preact = pre_tanh(obs)
                with self._cached_detached_value_params.to_module(self.value_network):
                    q_pi = q_head(features.detach(), torch.tanh(preact))
            loss_value = (q - target).pow(2).mean()
            loss_actor = -q_pi.mean()
            if self.preact_penalty:
                loss_actor = loss_actor + self.preact_penalty * preact.pow(2).mean()
            return TensorDict(
                {
                    "loss_actor": loss_actor,
                    "loss_value": loss_value,
                    "pred_value": q.detach().mean(),
                    "target_value": target.mean(),
                },
                batch_size=[],
            )

        def reference_forward(self, tensordict):
            """TorchRL's own DDPGLoss.forward (no penalty, float32) — for tests and comparison."""
            return DDPGLoss.forward(self, tensordict)

    return _ThesisDDPGLoss


_LOSS_CLASS = None


def ThesisDDPGLoss(*args, **kwargs):  # noqa: N802  (a class factory; torch is imported lazily)
    """See ``_ThesisDDPGLoss`` in :func:`_make_loss_class`."""
    global _LOSS_CLASS
    if _LOSS_CLASS is None:
        _LOSS_CLASS = _make_loss_class()
    return _LOSS_CLASS(*args, **kwargs)


def make_optimizers(loss, hp: Hyperparameters):
    """Adam for actor and critic; L2 on weights only (MATLAB's BiasL2Factor is 0); fused kernels."""
    torch = _lazy_torch()
    a_lr, a_l2, c_lr, c_l2 = hp.rate_values()

    def groups(params, l2):
        named = list(params.items(True, True))
        return [
            {"params": [p for k, p in named if k[-1] == "weight"], "weight_decay": l2},
            {"params": [p for k, p in named if k[-1] != "weight"], "weight_decay": 0.0},
        ]

    adam = torch.optim.AdamW if hp.weight_decay == "decoupled" else torch.optim.Adam
    actor_opt = adam(groups(loss.actor_network_params, a_l2), lr=a_lr, fused=True)
    critic_opt = adam(groups(loss.value_network_params, c_l2), lr=c_lr, fused=True)
    return actor_opt, critic_opt


def dead_unit_shares(loss) -> dict[str, float]:
    """Per hidden layer of actor and critic: the share of units whose incoming weights all have
    |w| < :data:`DEAD_WEIGHT` (a unit that has collapsed to zero and, under ReLU, no longer learns)."""
    torch = _lazy_torch()
    out = {}
    with torch.no_grad():
        for net, module in (("actor", loss.actor), ("critic", loss.critic)):
            for name in ("fc1", "fc2", "act_fc"):
                layer = getattr(module, name, None)
                if layer is not None:
                    dead = (layer.weight.abs() < DEAD_WEIGHT).all(dim=1)
                    out[f"dead_{net}_{name}"] = float(dead.float().mean())
    return out


def make_target_updater(loss, tau: float):
    """TorchRL's SoftUpdate, stepped with one fused ``lerp`` over all target tensors."""
    torch = _lazy_torch()
    from torchrl.objectives import SoftUpdate

    class _FusedSoftUpdate(SoftUpdate):
        def step(self) -> None:
            if not hasattr(self, "_pairs"):
                src, dst = [], []
                for key, source in self._sources.items():
                    target = self._targets.get(f"target_{key}")
                    for leaf in source.keys(True, True):
                        src.append(source.get(leaf).data)
                        dst.append(target.get(leaf).data)
                self._pairs = (dst, src)
            torch._foreach_lerp_(self._pairs[0], self._pairs[1], 1.0 - self.eps)

    return _FusedSoftUpdate(loss, tau=tau)


def clip_per_parameter_(params: list, max_norm: float) -> None:
    """Scale each gradient tensor to L2 norm <= max_norm (MATLAB's GradientThresholdMethod "l2norm")."""
    torch = _lazy_torch()
    grads = [p.grad for p in params if p.grad is not None]
    norms = torch.stack(torch._foreach_norm(grads))
    scale = (max_norm / (norms + 1e-6)).clamp(max=1.0)
    torch._foreach_mul_(grads, list(scale.unbind()))


def make_replay_buffer(hp: Hyperparameters, seed: int):
    torch = _lazy_torch()
    from torchrl.data import LazyTensorStorage, RandomSampler, ReplayBuffer

    gen = torch.Generator().manual_seed(seed)
    return ReplayBuffer(
        storage=LazyTensorStorage(hp.buffer_size), sampler=RandomSampler(), batch_size=hp.minibatch, generator=gen
    )


class OUNoise:
    """Ornstein-Uhlenbeck noise added to the actor's action, clipped to [-1, 1]; :meth:`reset` at each
    episode start.

    The same tensor operations, in the same order and on torch's global generator, as TorchRL's
    ``OrnsteinUhlenbeckProcessModule`` (:func:`make_exploration`) with ``eps`` 1 and no sigma annealing —
    tests/test_train.py checks the two bit for bit — without its per-step TensorDict traffic (~0.2–0.4 ms
    per control step, measured in docs/benchmarks.md)::

        n ← n + θ (0 − n) dt + σ √dt ε,   ε ~ N(0, I);   action = clip(μ(s) + n, −1, 1)
    """

    def __init__(self, act_dim: int, hp: Hyperparameters):
        torch = _lazy_torch()
        self.theta, self.dt = float(hp.ou_theta), hp.ou_time_step()
        self.sigma = torch.full((act_dim,), float(hp.ou_sigma))  # TorchRL's current_sigma(), a float32 tensor
        self.sqrt_dt = np.sqrt(self.dt)
        self.eps = torch.tensor(1.0)
        self.noise = torch.zeros(act_dim)

    def reset(self) -> None:
        self.noise = self.noise.new_zeros(self.noise.shape)

    def __call__(self, mu):
        torch = _lazy_torch()
        prev = self.noise + 0.0
        noise = prev + self.theta * (0.0 - prev) * self.dt + self.sigma * self.sqrt_dt * torch.randn_like(prev)
        self.noise = noise - 0.0
        return (mu + self.eps * noise).clamp(-1.0, 1.0)


def minibatch_reader(rb, batch_size: int):
    """A function returning one minibatch of ``rb`` as tensors in ``ThesisDDPGLoss.losses``' order
    (observation, action, reward, next observation, terminated): the indices come from the buffer's own
    sampler and generator, the rows straight from its storage tensors — what ``rb.sample()`` returns
    (tested), without its TensorDict indexing."""
    columns = []  # the storage's tensors, fixed once the lazy storage exists (at the first sample)

    def sample() -> list:
        if not columns:
            st = rb.storage._storage
            columns.extend(
                st.get(k)
                for k in ("observation", "action", ("next", "reward"), ("next", "observation"), ("next", "terminated"))
            )
        index, _ = rb._sampler.sample(rb.storage, batch_size)
        return [c[index] for c in columns]

    return sample


def make_exploration(act_dim: int, hp: Hyperparameters):
    """TorchRL's OU module, as :class:`OUNoise` computes it: OU noise added to the actor's action, clipped
    to [-1, 1]; state reset where ``is_init`` is set (the reference for OUNoise, and steering baselines)."""
    torch = _lazy_torch()
    from torchrl.data import Bounded
    from torchrl.modules import OrnsteinUhlenbeckProcessModule

    spec = Bounded(low=-torch.ones(act_dim), high=torch.ones(act_dim), shape=(act_dim,))
    return OrnsteinUhlenbeckProcessModule(
        spec=spec,
        eps_init=1.0,
        eps_end=1.0,
        annealing_num_steps=1,
        theta=hp.ou_theta,
        sigma=hp.ou_sigma,
        dt=hp.ou_time_step(),
    )


# --------------------------------------------------------------------------------------------------
# environment


def make_env(hp: Hyperparameters, **kwargs):
    """The cell's environment: the hexapod with its observation set, or any gymnasium env id."""
    import gymnasium as gym

    if hp.env_id.startswith("hexpipe/"):
        import hexpipe.env  # noqa: F401  (registers the hexapod)

        env = gym.make(
            hp.env_id,
            observations=hp.observations,
            episode_seconds=hp.episode_seconds,
            control_dt=hp.control_dt,
            tilt_scale=hp.tilt_scale,
            **hp.env_reward_kwargs(),
            **kwargs,
        )
    else:
        probe = gym.make(hp.env_id)
        dt = getattr(probe.unwrapped, "dt", None)
        probe.close()
        steps = max(1, round(hp.episode_seconds / dt)) if dt else None
        env = gym.make(hp.env_id, max_episode_steps=steps, **kwargs) if steps else gym.make(hp.env_id, **kwargs)
    if not isinstance(env.action_space, gym.spaces.Box):
        raise ValueError(f"{hp.env_id}: DDPG needs a Box action space, got {env.action_space}")
    return env


def normalisation_version(env) -> Any:
    u = env.unwrapped
    for name in ("normalisation_version", "normalization_version", "observation_version"):
        if hasattr(u, name):
            return getattr(u, name)
    mod = sys.modules.get(type(u).__module__)
    for name in ("NORMALISATION_VERSION", "OBSERVATION_VERSION"):
        if mod is not None and hasattr(mod, name):
            return getattr(mod, name)
    return None


class NonFiniteError(RuntimeError):
    """A NaN or infinity in an observation, a reward or a loss."""


# --------------------------------------------------------------------------------------------------
# checkpoints


def checkpoint_dir(out: Path) -> Path:
    return out.parent / f"{out.name}.ckpt"


class CheckpointError(RuntimeError):
    """A checkpoint file that cannot be read (moved aside), or a checkpoint that cannot be written."""


class Checkpointer:
    """Training state in ``DIR.ckpt``: ``state.pt`` plus replay-buffer chunks ``buffer-<start>-<end>.pt``.

    Chunks hold transitions [start, end) in the order they were added, written once; ``state.pt``
    (written last, atomically) says how many transitions are valid, so a crash between the two writes
    is harmless. The previous generation is kept as ``state-prev.pt``: a state file that cannot be read
    (truncated by a full disk or a broken copy) is moved aside as ``<name>.bad`` and the previous one is
    used; an unreadable chunk likewise. Chunks wholly overwritten in the ring buffer (for both
    generations) are pruned.
    """

    def __init__(self, path: Path):
        self.path = Path(path)
        self.committed = 0  # transitions covered by the state.pt on disk

    @property
    def state_file(self) -> Path:
        return self.path / "state.pt"

    @property
    def previous_file(self) -> Path:
        return self.path / "state-prev.pt"

    def exists(self) -> bool:
        return self.state_file.is_file() or self.previous_file.is_file()

    def generations(self) -> list[Path]:
        """State files on disk, newest first."""
        return [p for p in (self.state_file, self.previous_file) if p.is_file()]

    def chunks(self) -> list[tuple[int, int, Path]]:
        out = []
        for p in self.path.glob("buffer-*-*.pt"):
            try:
                a, b = (int(x) for x in p.stem.split("-")[1:3])
            except ValueError:
                continue
            out.append((a, b, p))
        return sorted(out)

    def save(self, state: dict, rb, stored: int, capacity: int) -> None:
        """Write the transitions added since the last committed state, then ``state.pt`` (the one before
        becomes ``state-prev.pt``). A failed write raises :class:`CheckpointError` and keeps the last good
        generation."""
        try:
            self._save(state, rb, stored, capacity)
        except (OSError, RuntimeError) as exc:
            free = shutil.disk_usage(self.path).free if self.path.is_dir() else None
            if getattr(exc, "errno", None) == errno.ENOSPC or (free is not None and free < 64 * 2**20):
                reason = (
                    f"no space left on device ({free / 2**20:.0f} MiB free)"
                    if free is not None
                    else "no space left on device"
                )
            else:
                reason = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
            raise CheckpointError(
                f"checkpoint write failed in {self.path}: {reason}; the last good checkpoint "
                f"({len(self.generations())} generation(s)) is kept"
            ) from exc

    def _save(self, state: dict, rb, stored: int, capacity: int) -> None:
        torch = _lazy_torch()
        from hexpipe.io import save_torch

        self.path.mkdir(parents=True, exist_ok=True)
        for _a, b, p in self.chunks():  # leftovers of a crash between a chunk and its state.pt
            if b > self.committed:
                p.unlink(missing_ok=True)
        if stored > self.committed:
            start = max(self.committed, stored - capacity)
            idx = torch.arange(start, stored) % capacity
            save_torch(rb.storage.get(idx).clone(), self.path / f"buffer-{start:012d}-{stored:012d}.pt")
        previous = self.committed
        if self.state_file.is_file():
            os.replace(self.state_file, self.previous_file)
        save_torch(dict(state, stored=stored), self.state_file)
        self.committed = stored
        for _a, b, p in self.chunks():  # prune chunks the ring buffer has overwritten for both generations
            if b <= min(stored, previous) - capacity:
                p.unlink(missing_ok=True)

    def _load_file(self, path: Path):
        torch = _lazy_torch()
        try:
            return torch.load(path, map_location="cpu", weights_only=False)
        except Exception as exc:  # noqa: BLE001 - any unreadable file: truncated zip, bad pickle, I/O error
            self.quarantine(path)
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise CheckpointError(f"{path} is unreadable ({first}); moved aside as {path.name}.bad") from exc

    def quarantine(self, path: Path) -> None:
        if path.exists():
            os.replace(path, path.with_name(path.name + ".bad"))

    def load(self, path: Path | None = None) -> dict:
        """Read a state file (default: the newest); an unreadable one is moved aside (CheckpointError)."""
        state = self._load_file(path or self.generations()[0])
        self.committed = int(state["stored"])
        return state

    def restore_buffer(self, rb, stored: int, capacity: int) -> None:
        """Refill ``rb`` so that transition i sits at ring index i % capacity, as uninterrupted."""
        first = max(0, stored - capacity)
        pos = None
        for a, b, p in self.chunks():
            if b <= first or a >= stored:
                continue
            data = self._load_file(p)
            lo, hi = max(a, first), min(b, stored)
            if pos is None:
                if lo != first:
                    raise CheckpointError(f"checkpoint {self.path}: replay chunks do not cover [{first}, {stored})")
                rb._writer._cursor = first % capacity
            elif lo != pos:
                raise CheckpointError(f"checkpoint {self.path}: replay chunks have a gap at {pos}")
            rb.extend(data[lo - a : hi - a])
            pos = hi
        if (pos or 0) != stored and stored > 0:
            raise CheckpointError(f"checkpoint {self.path}: replay chunks end at {pos}, state says {stored}")
        if hasattr(rb._writer, "_write_count"):
            rb._writer._write_count = stored

    def remove(self) -> None:
        shutil.rmtree(self.path, ignore_errors=True)


# --------------------------------------------------------------------------------------------------
# the training loop


@dataclass
class CellResult:
    episodes: Any  # pandas.DataFrame
    final_average_reward: float
    steps: int
    wall_seconds: float
    resumed_from: int | None = None
    info: dict = field(default_factory=dict)


def _progress(
    hp: Hyperparameters, ep: int, steps: int, rate: float, eta: float, ret: float, avg: float, stream=None
) -> None:
    tag = f"[{seeding.dir_name(hp.observations)} r{hp.replicant}]"
    eta_s = "--" if not math.isfinite(eta) else f"{int(eta // 3600)}:{int(eta % 3600 // 60):02d}:{int(eta % 60):02d}"
    print(
        f"{tag} episode {ep}/{hp.episodes}  steps {steps}  {rate:.0f} steps/s  ETA {eta_s}  "
        f"return {ret:.1f}  avg({hp.window}) {avg:.1f}",
        file=stream or sys.stdout,
        flush=True,
    )


def train_cell(
    hp: Hyperparameters,
    out: str | Path,
    *,
    progress_seconds: float = 10.0,
    stop_after_episodes: int | None = None,
    quiet: bool = False,
) -> CellResult | None:
    """Train one cell into ``out`` (resuming from ``out.ckpt`` if present); see the module docstring.

    ``stop_after_episodes`` (tests) returns ``None`` after that many episodes, checkpoint written and no
    outputs, as if the process had been killed right after a checkpoint.
    """
    torch = _lazy_torch()
    import pandas as pd
    from tensordict import TensorDict

    check_hyperparameters(hp)
    out = Path(out)
    torch.set_num_threads(hp.threads)
    from hexpipe.agent import flush_denormals

    flush_denormals()  # subnormals cost up to ~9x per update on Intel (issue 15); behaviour version 2
    seed = seeding.cell_seed(hp.base_seed, hp.observations, hp.replicant)

    env = make_env(hp)
    obs_dim = int(np.prod(env.observation_space.shape))
    act_dim = int(np.prod(env.action_space.shape))
    low = env.action_space.low.astype(np.float64)
    high = env.action_space.high.astype(np.float64)
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
        raise ValueError(f"{hp.env_id}: action space must be bounded, got {env.action_space}")

    loss = build_loss(obs_dim, act_dim, hp, seeding.stream_seed(seed, "init"))
    actor_opt, critic_opt = make_optimizers(loss, hp)
    target_updater = make_target_updater(loss, hp.tau)
    actor_params = list(loss.actor_network_params.values(True, True))
    critic_params = list(loss.value_network_params.values(True, True))
    rb = make_replay_buffer(hp, seeding.stream_seed(seed, "replay"))
    exploration = OUNoise(act_dim, hp)
    actor = loss.actor
    # one transition, refilled in place each step and copied into the buffer by rb.add
    transition = TensorDict(
        {
            "observation": torch.zeros(obs_dim),
            "action": torch.zeros(act_dim),
            "next": {
                "observation": torch.zeros(obs_dim),
                "reward": torch.zeros(1),
                "terminated": torch.zeros(1, dtype=torch.bool),
                "done": torch.zeros(1, dtype=torch.bool),
            },
        },
        batch_size=[],
    )
    t_obs, t_action, t_next = transition["observation"], transition["action"], transition["next"]
    t_next_obs, t_reward, t_term, t_done = (t_next[k] for k in ("observation", "reward", "terminated", "done"))
    torch.manual_seed(seeding.stream_seed(seed, "noise"))
    np_rng = np.random.default_rng(seeding.stream_seed(seed, "numpy"))  # reserved numpy-side stream

    ckpt = Checkpointer(checkpoint_dir(out))
    rows: list[dict] = []
    steps = 0
    wall_before = 0.0
    start_episode = 0
    resumed_from = None
    # resume from the newest readable checkpoint generation; an unreadable file is moved aside and the
    # generation before it tried; with none left the cell restarts, saying so
    state = None
    for generation in ckpt.generations():
        try:
            candidate = ckpt.load(generation)
        except CheckpointError as exc:
            print(f"warning: {exc}", file=sys.stderr, flush=True)
            continue
        if candidate.get("format") != CHECKPOINT_FORMAT or candidate["fingerprint"] != hp.fingerprint():
            raise ValueError(
                f"checkpoint {ckpt.path} belongs to a different configuration (or format); "
                f"remove it to start this cell afresh"
            )
        fresh = make_replay_buffer(hp, seeding.stream_seed(seed, "replay"))
        try:
            ckpt.restore_buffer(fresh, candidate["stored"], hp.buffer_size)
        except CheckpointError as exc:
            print(f"warning: {exc}; trying an older checkpoint generation", file=sys.stderr, flush=True)
            continue
        state, rb = candidate, fresh
        break
    else:
        if ckpt.path.exists() and any(ckpt.path.iterdir()):
            print(
                f"warning: no readable checkpoint in {ckpt.path}: training {out} from the start",
                file=sys.stderr,
                flush=True,
            )
            ckpt.committed = 0
    if state is not None:
        if state.get("threads") != hp.threads and not quiet:
            print(
                f"warning: checkpoint was written with {state.get('threads')} thread(s), resuming with "
                f"{hp.threads}: the result may differ in the last bits",
                file=sys.stderr,
            )
        with torch.no_grad():
            for k, v in loss.state_dict().items():
                v.copy_(state["loss"][k])
        actor_opt.load_state_dict(state["actor_opt"])
        critic_opt.load_state_dict(state["critic_opt"])
        rb._rng.set_state(state["rng"]["replay"])
        torch.set_rng_state(state["rng"]["torch"])
        np_rng.bit_generator.state = state["rng"]["numpy"]
        rows = list(state["rows"])
        steps = int(state["steps"])
        wall_before = float(state["wall_seconds"])
        start_episode = resumed_from = int(state["episode"])
        if not quiet:
            print(f"resuming {out} from checkpoint after episode {start_episode}", file=sys.stderr, flush=True)

    def save_checkpoint(done_episodes: int, wall: float) -> None:
        ckpt.save(
            {
                "format": CHECKPOINT_FORMAT,
                "fingerprint": hp.fingerprint(),
                "threads": hp.threads,
                "episode": done_episodes,
                "steps": steps,
                "wall_seconds": wall,
                "rows": rows,
                "loss": loss.state_dict(),
                "actor_opt": actor_opt.state_dict(),
                "critic_opt": critic_opt.state_dict(),
                "rng": {
                    "torch": torch.get_rng_state(),
                    "replay": rb._rng.get_state(),
                    "numpy": np_rng.bit_generator.state,
                },
            },
            rb,
            steps,
            hp.buffer_size,
        )

    sample = minibatch_reader(rb, hp.minibatch)

    def update(ep: int, t: int, train_actor: bool) -> tuple[float, float]:
        losses = loss.losses(*sample())
        total = losses["loss_value"] + losses["loss_actor"] if train_actor else losses["loss_value"]
        if not torch.isfinite(total):
            raise NonFiniteError(
                f"non-finite loss at episode {ep} step {t} (env step {steps}): critic "
                f"{losses['loss_value'].item()}, actor {losses['loss_actor'].item()}"
            )
        actor_opt.zero_grad(set_to_none=True)
        critic_opt.zero_grad(set_to_none=True)
        total.backward()  # both losses back-propagated before either optimizer steps
        clip_per_parameter_(critic_params, hp.grad_clip)
        critic_opt.step()
        if train_actor:
            clip_per_parameter_(actor_params, hp.grad_clip)
            actor_opt.step()
        target_updater.step()
        return losses["loss_value"].item(), losses["loss_actor"].item()

    def check_finite(x, what: str, ep: int, t: int) -> None:
        if not np.all(np.isfinite(x)):
            raise NonFiniteError(f"non-finite {what} at episode {ep} step {t} (env step {steps})")

    t_start = time.perf_counter()
    steps_at_start = steps
    updates_done = sum(int(r["updates"]) for r in rows)  # gradient steps so far (restored with the rows)
    last_print = -math.inf
    scale = (high - low) / 2.0
    for ep in range(start_episode, hp.episodes):
        if stop_after_episodes is not None and ep >= stop_after_episodes:
            return None
        obs, _ = env.reset(
            seed=seeding.training_reset_seed(
                hp.base_seed, hp.observations, hp.replicant, ep, common_starts=hp.common_starts
            )
        )
        check_finite(obs, "observation", ep, 0)
        terms: dict[str, float] = {}
        ret, t, terminated = 0.0, 0, False
        n_updates, sum_critic, sum_actor, saturated = 0, 0.0, 0.0, 0
        clock = time.perf_counter
        spent = dict.fromkeys(("act", "env", "store", "update"), 0.0)  # seconds per part of a step (profile)
        episode_start = clock()
        while True:
            # act: deterministic actor, then OU noise (reset at each episode start)
            c0 = clock()
            obs_t = torch.tensor(np.asarray(obs, dtype=np.float32).reshape(-1))  # a copy: envs may reuse buffers
            with torch.no_grad():
                mu = actor(obs_t)
                saturated += int((mu.abs() > SATURATED).sum())
                if t == 0:
                    exploration.reset()
                action = exploration(mu)
            # step
            env_action = (low + (action.numpy().astype(np.float64) + 1.0) * scale).astype(env.action_space.dtype)
            c1 = clock()
            next_obs, reward, terminated, truncated, info = env.step(env_action)
            c2 = clock()
            t += 1
            steps += 1
            check_finite(next_obs, "observation", ep, t)
            check_finite(reward, "reward", ep, t)
            ret += float(reward)
            for k, v in info.items():
                if k.startswith("reward_"):
                    terms[k] = terms.get(k, 0.0) + float(v)
            # store
            t_obs.copy_(obs_t)
            t_action.copy_(action)
            t_next_obs.copy_(torch.from_numpy(np.asarray(next_obs, dtype=np.float32).reshape(-1)))
            t_reward.fill_(float(reward) * hp.reward_scale)  # rounded to float32 as torch.tensor([...]) did
            t_term.fill_(bool(terminated))
            t_done.fill_(bool(terminated or truncated))
            rb.add(transition)
            c3 = clock()
            # update + soft-update
            if steps > hp.warmup_steps and len(rb) >= hp.minibatch and steps % hp.update_every == 0:
                for _ in range(hp.updates_per_step):
                    lc, la = update(ep, t, train_actor=updates_done >= hp.critic_only_updates)
                    updates_done += 1
                    n_updates, sum_critic, sum_actor = n_updates + 1, sum_critic + lc, sum_actor + la
            c4 = clock()
            spent["act"] += c1 - c0
            spent["env"] += c2 - c1
            spent["store"] += c3 - c2
            spent["update"] += c4 - c3
            obs = next_obs
            if terminated or truncated:
                break
        rets = [r["return"] for r in rows] + [ret]
        wall = wall_before + (time.perf_counter() - t_start)
        rows.append(
            {
                "episode": ep,
                "return": ret,
                **terms,
                "steps": t,
                "terminated": bool(terminated),
                "running_average": float(np.mean(rets[-hp.window :])),
                "wall_seconds": wall,
                "env_steps": steps,
                "updates": n_updates,
                "critic_loss": sum_critic / n_updates if n_updates else float("nan"),
                "actor_loss": sum_actor / n_updates if n_updates else float("nan"),
                "actor_saturation": saturated / (t * act_dim),
                **{f"seconds_{k}": v for k, v in spent.items()},
                "seconds_other": (clock() - episode_start) - sum(spent.values()),
                **dead_unit_shares(loss),
            }
        )
        now = time.perf_counter()
        if not quiet and (now - last_print >= progress_seconds or ep + 1 == hp.episodes or ep == start_episode):
            last_print = now
            rate = (steps - steps_at_start) / max(now - t_start, 1e-9)
            eta = (hp.episodes - ep - 1) * (steps / (ep + 1)) / rate if rate > 0 else math.inf
            _progress(hp, ep + 1, steps, rate, eta, ret, rows[-1]["running_average"])
        if (ep + 1) % hp.checkpoint_every == 0 and ep + 1 < hp.episodes:
            save_checkpoint(ep + 1, wall)
    env.close()

    wall = wall_before + (time.perf_counter() - t_start)
    episodes = pd.DataFrame(rows)
    episodes["terminated"] = episodes["terminated"].astype(bool)
    final = float(episodes["return"].iloc[-hp.window :].mean())
    result = CellResult(
        episodes,
        final,
        steps,
        wall,
        resumed_from,
        info={"obs_dim": obs_dim, "act_dim": act_dim, "seed": seed, "normalisation": normalisation_version(env)},
    )
    write_outputs(out, hp, result, loss.actor)
    ckpt.remove()
    return result


def library_versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for name in ("torch", "torchrl", "tensordict", "gymnasium", "mujoco", "numpy", "pandas", "pyarrow"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            pass
    return out


def git_commit() -> str | None:
    root = Path(__file__).resolve().parent.parent
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return (sha + ("-dirty" if dirty else "")) if sha else None


def write_outputs(out: Path, hp: Hyperparameters, result: CellResult, actor) -> None:
    """episodes.parquet, agent.pt, then cell.json (the completion marker), each atomically."""
    import torch

    from hexpipe.agent import save_actor
    from hexpipe.io import write_json, write_parquet

    out.mkdir(parents=True, exist_ok=True)
    (out / "cell.json").unlink(missing_ok=True)  # the cell is incomplete until the new cell.json lands
    write_parquet(result.episodes, out / "episodes.parquet")
    save_actor(
        actor,
        out / "agent.pt",
        observations=hp.observations,
        env_id=hp.env_id,
        normalisation=result.info["normalisation"],
        replicant=hp.replicant,
        seed=result.info["seed"],
        control_dt=hp.control_dt,
        tilt_scale=hp.tilt_scale,
        episode_seconds=hp.episode_seconds,
        reward={**hp.env_reward_kwargs(), "reward_horizon": hp.reward_horizon or hp.episode_seconds},
        behaviour=BEHAVIOUR_VERSION,
    )
    write_json(
        {
            "observations": hp.observations,
            "replicant": hp.replicant,
            "seed": result.info["seed"],
            "base_seed": hp.base_seed,
            "preset": hp.preset,
            "env_id": hp.env_id,
            "final_average_reward": result.final_average_reward,
            "window": hp.window,
            "episodes": len(result.episodes),
            "steps": result.steps,
            "wall_seconds": result.wall_seconds,
            "resumed_from_episode": result.resumed_from,
            "threads": hp.threads,
            "torch_threads": torch.get_num_threads(),
            "obs_dim": result.info["obs_dim"],
            "act_dim": result.info["act_dim"],
            "normalisation": result.info["normalisation"],
            "behaviour": BEHAVIOUR_VERSION,
            "hyperparameters": dataclasses.asdict(hp),
            "versions": library_versions(),
            "git_commit": git_commit(),
            "host": platform.node(),
        },
        out / "cell.json",
    )


# --------------------------------------------------------------------------------------------------
# command line


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--observations",
        required=True,
        help="observation-set letters in order, e.g. ABCD; 'none' (or '') for the empty set",
    )
    parser.add_argument("--replicant", type=int, required=True, help="replicant number (>= 0)")
    parser.add_argument("--preset", default=None, help="budget preset (default: the config's `preset`)")
    parser.add_argument("--out", required=True, help="cell directory to write")
    parser.add_argument("--config", default=None, help="study config (default: config/design.yaml)")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: config, else 1)")
    parser.add_argument("--env", default=HEXAPOD_ENV, help=f"gymnasium env id (default {HEXAPOD_ENV})")
    parser.add_argument("--force", action="store_true", help="retrain even if --out holds a complete cell")


def check_out_path(out: Path, force: bool) -> None:
    """Refuse output paths that are files, sit under files, or already hold a complete cell."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out}: exists and is not a directory")
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ValueError(f"--out {out}: {parent} is not a directory")
            if not os.access(parent, os.W_OK):
                raise ValueError(f"--out {out}: {parent} is not writable")
            break
    if (out / "cell.json").exists() and not force:
        raise ValueError(f"--out {out} already holds a complete cell (cell.json); pass --force to retrain it")


def run(args: argparse.Namespace) -> int:
    from hexpipe.config import load_config

    cfg = load_config(args.config)
    threads = args.threads if args.threads is not None else cfg.get("threads", 1)
    hp = hyperparameters_from_config(
        cfg,
        observations=args.observations,
        replicant=args.replicant,
        preset_name=args.preset,
        env_id=args.env,
        threads=threads,
    )
    out = Path(args.out)
    check_out_path(out, args.force)
    try:
        result = train_cell(hp, out)
    except NonFiniteError as exc:
        print(
            f"hexpipe train: error: {exc}; no outputs written (checkpoint, if any, kept in {checkpoint_dir(out)})",
            file=sys.stderr,
        )
        return 3
    except CheckpointError as exc:
        print(f"hexpipe train: error: {exc}", file=sys.stderr)
        return 4
    print(
        json.dumps(
            {
                "out": str(out),
                "final_average_reward": result.final_average_reward,
                "steps": result.steps,
                "wall_seconds": round(result.wall_seconds, 1),
            }
        ),
        flush=True,
    )
    return 0
