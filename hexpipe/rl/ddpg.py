"""The TorchRL pieces of DDPG (SPEC §5): the loss with the thesis's critic input, optimizers, soft target updates,
the replay buffer, Ornstein-Uhlenbeck exploration and the minibatch reader."""

from __future__ import annotations

import numpy as np

from hexpipe.rl.hyperparameters import Hyperparameters

DEAD_WEIGHT = 1e-6  # a unit is dead when every incoming weight has |w| below this (episodes.dead_*)


# --------------------------------------------------------------------------------------------------
# the TorchRL pieces


def _lazy_torch():
    import torch  # noqa: F401  (imported lazily: `hexpipe --help` must stay fast)

    return torch


def build_loss(obs_dim: int, act_dim: int, hp: Hyperparameters, init_seed: int):
    """Actor, critic, their targets and the loss, with weights drawn from ``init_seed`` only."""
    torch = _lazy_torch()
    from hexpipe.rl.agent import Actor, Critic

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(init_seed)
        hidden = tuple(int(n) for n in hp.hidden)
        actor, critic = Actor(obs_dim, act_dim, hidden), Critic(obs_dim, act_dim, hidden)
    loss = ThesisDDPGLoss(actor, critic, gamma=hp.gamma, preact_penalty=hp.actor_preact_penalty, precision=hp.precision)
    return loss


def _make_loss_class():
    torch = _lazy_torch()
    from tensordict import TensorDict
    from tensordict.nn import TensorDictModule
    from torch.nn import functional as F
    from torchrl.objectives import DDPGLoss

    class _ThesisDDPGLoss(DDPGLoss):
        """TorchRL's DDPGLoss with the thesis's networks, computed in one pass.

        Same losses as :class:`torchrl.objectives.DDPGLoss` (``super().forward`` gives the reference,
        tested equal): critic ``mean((Q(s,a) - y)^2)`` with ``y = r + gamma (1 - terminated) Q'(s', mu'(s'))``
        and actor ``-mean(Q(s, mu(s)))`` through a detached copy of the critic. Three savings: the critic's
        observation branch (which does not depend on the action) is evaluated once and shared by both
        losses, the target and detached networks run on their parameters directly rather than swapped
        into the modules (bit for bit the same; tested), and the hidden layers' matmuls can run under
        bfloat16 autocast (output layers stay float32). Adds the optional pre-tanh penalty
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
            self._layers_of_targets = None  # (actor, critic) target (weight, bias) pairs, at the first losses()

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

        def _apply(self, *args, **kwargs):  # .to(), .double(), ...: the target tensors may be new ones
            self._layers_of_targets = None
            return super()._apply(*args, **kwargs)

        def _target_layers(self):
            """The target networks' (weight, bias) per layer, fetched once: the soft update and a resume
            change them in place (as ``make_target_updater``'s cached pairs assume)."""
            if self._layers_of_targets is None:

                def layers(params, names):
                    return [(params.get(("module", n, "weight")), params.get(("module", n, "bias"))) for n in names]

                self._layers_of_targets = (
                    layers(self.target_actor_network_params, ("fc1", "fc2", "out")),
                    layers(self.target_value_network_params, ("fc1", "fc2", "act_fc", "out")),
                )
            return self._layers_of_targets

        def losses(self, obs, act, reward, next_obs, terminated):
            """The losses from a minibatch's tensors (what ``forward`` reads from a TensorDict).

            Each network is evaluated layer by layer with ``F.linear`` on explicit (weight, bias) pairs:
            the online ones' own parameters, the targets' (``_target_layers``) and the critic's detached
            parameters for the actor loss. These are the operations the modules would run with those
            parameters swapped in (TorchRL's ``to_module``), without the three swaps' ~0.3 ms per update.
            """
            reward = reward.reshape(-1)
            not_term = (~terminated).reshape(-1).to(reward.dtype)
            actor, critic = self.actor, self.critic
            amp = self.autocast_dtype is not None
            linear, relu = F.linear, torch.relu

            def own(*modules):
                return [(m.weight, m.bias) for m in modules]

            def features_of(o, fc1, fc2):  # the critic's observation branch (Critic.obs_features)
                return linear(relu(linear(o, *fc1)), *fc2)

            def q_head(features, a, act_fc, out):  # output layer in float32 (Q needs more than bf16's 3 digits)
                h = relu(features + linear(a, *act_fc))
                with torch.autocast("cpu", enabled=False):
                    return linear(h.float(), *out).reshape(-1)

            def pre_tanh(o, fc1, fc2, out):  # likewise the actor's output layer (Actor.preact)
                h = relu(linear(relu(linear(o, *fc1)), *fc2))
                with torch.autocast("cpu", enabled=False):
                    return linear(h.float(), *out)

            target_actor, target_critic = self._target_layers()
            a1, a2, a3 = own(actor.fc1, actor.fc2, actor.out)
            c1, c2, c_act, c_out = own(critic.fc1, critic.fc2, critic.act_fc, critic.out)
            with torch.autocast("cpu", dtype=self.autocast_dtype or torch.bfloat16, enabled=amp):
                with torch.no_grad():
                    next_act = torch.tanh(pre_tanh(next_obs, *target_actor))
                    t1, t2, t_act, t_out = target_critic
                    next_q = q_head(features_of(next_obs, t1, t2), next_act, t_act, t_out)
                    target = reward + self.gamma * not_term * next_q
                features = features_of(obs, c1, c2)
                q = q_head(features, act, c_act, c_out)
                preact = pre_tanh(obs, a1, a2, a3)
                # the actor loss through a detached copy of the critic: gradients reach the actor only
                detached = [(w.detach(), b.detach()) for w, b in (c_act, c_out)]
                q_pi = q_head(features.detach(), torch.tanh(preact), *detached)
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


def quiet_torchrl() -> None:
    """TorchRL logs an INFO line to stdout whenever a storage is initialised; a cell's log keeps its own
    lines and TorchRL's warnings (issue 29)."""
    import logging

    logging.getLogger("torchrl").setLevel(logging.WARNING)


def make_replay_buffer(hp: Hyperparameters, seed: int):
    torch = _lazy_torch()
    from torchrl.data import LazyTensorStorage, RandomSampler, ReplayBuffer

    quiet_torchrl()

    gen = torch.Generator().manual_seed(seed)
    return ReplayBuffer(
        storage=LazyTensorStorage(hp.buffer_size), sampler=RandomSampler(), batch_size=hp.minibatch, generator=gen
    )


class OUNoise:
    """Ornstein-Uhlenbeck noise added to the actor's action, clipped to [-1, 1]; :meth:`reset` at each
    episode start.

    The same draws (torch's global generator, ``randn`` of the action's size) and the same float32
    arithmetic, in the same order, as TorchRL's ``OrnsteinUhlenbeckProcessModule``
    (:func:`make_exploration`) with ``eps`` 1 and no sigma annealing — tests/test_train.py checks the two
    bit for bit — but in NumPy on the action's 30 numbers, without the module's per-step TensorDict
    traffic (~0.2–0.4 ms per control step) or torch's per-op dispatch (docs/benchmarks.md)::

        n ← n + θ (0 − n) dt + σ √dt ε,   ε ~ N(0, I);   action = clip(μ(s) + n, −1, 1)

    ``__call__`` takes μ(s) as a float32 array (or tensor) and returns the action as a float32 array.
    """

    def __init__(self, act_dim: int, hp: Hyperparameters):
        f32 = np.float32
        self.act_dim = int(act_dim)
        # TorchRL multiplies float32 tensors by Python floats, which torch rounds to float32 first
        self.theta, self.dt = f32(hp.ou_theta), f32(hp.ou_time_step())
        self.sigma_sqrt_dt = f32(hp.ou_sigma) * f32(np.sqrt(hp.ou_time_step()))  # σ (a float32 tensor) · √dt
        self.noise = np.zeros(self.act_dim, dtype=f32)

    def reset(self) -> None:
        self.noise = np.zeros(self.act_dim, dtype=np.float32)

    def __call__(self, mu) -> np.ndarray:
        torch = _lazy_torch()
        eps = torch.randn(self.act_dim).numpy()  # randn_like(noise): the same draws from the global generator
        prev = self.noise
        self.noise = prev + self.theta * (np.float32(0.0) - prev) * self.dt + self.sigma_sqrt_dt * eps
        out = np.asarray(mu, dtype=np.float32) + self.noise  # TorchRL's eps (1.0) times the noise is exact
        np.maximum(out, np.float32(-1.0), out=out)  # np.clip's result, without its Python wrapper
        return np.minimum(out, np.float32(1.0), out=out)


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


def transition_writer(rb, obs_dim: int, act_dim: int):
    """A function ``write(obs, action, next_obs, reward, terminated, done)`` that stores one transition
    in ``rb`` as ``rb.add`` of its TensorDict would — same slot, same contents (float32 observations and
    actions, float32 reward and bool flags of shape (1,)), same buffer state (writer cursor and write
    count, storage length, last cursor, mutation revision; tested against ``rb.add`` through a wrap of
    the ring) — but by NumPy assignment into the storage's tensors, without TensorDict indexing (~0.2 ms
    per control step: docs/benchmarks.md). Arguments are array-likes and Python scalars.

    The last cursor and the mutation revision (read by trajectory samplers, storage caches and TorchRL's
    own buffer checkpointers and queries, none of which hexpipe uses) are brought up to date by
    ``write.sync()``, not at every write: the two TorchRL calls cost ~25 µs per control step once an
    update has flushed the caches. The random sampler reads the length and the rows, which every write
    keeps current. Call ``sync()`` before anything else reads the buffer (the trainer does at each
    episode's end, before a checkpoint).

    The first transition goes through ``rb.add`` (it creates the lazy storage). The direct path needs
    the buffer :func:`make_replay_buffer` builds (round-robin writer, random sampler, no transforms, no
    generation tracking, nothing but the buffer attached to the storage); any other buffer gets ``rb.add`` every time.
    It sets TorchRL's private bookkeeping fields, so tests/test_train.py pins it to the TorchRL in the lock.
    """
    torch = _lazy_torch()
    from tensordict import TensorDict
    from torchrl.data import LazyTensorStorage, RandomSampler, RoundRobinWriter

    quiet_torchrl()

    columns: list = []  # NumPy views of the storage's tensors, once the storage exists
    direct = (
        type(rb._writer) is RoundRobinWriter
        and type(rb._sampler) is RandomSampler
        and type(rb.storage) is LazyTensorStorage
        and (rb._transform is None or len(rb._transform) == 0)
        and not rb._writer.tracks_generations
        and rb.storage.ndim == 1
    )

    def add(obs, action, next_obs, reward, terminated, done) -> None:
        rb.add(
            TensorDict(
                {
                    "observation": torch.as_tensor(np.asarray(obs, dtype=np.float32).reshape(obs_dim)).clone(),
                    "action": torch.as_tensor(np.asarray(action, dtype=np.float32).reshape(act_dim)).clone(),
                    "next": {
                        "observation": torch.as_tensor(np.asarray(next_obs, dtype=np.float32).reshape(obs_dim)).clone(),
                        "reward": torch.tensor([float(reward)], dtype=torch.float32),
                        "terminated": torch.tensor([bool(terminated)]),
                        "done": torch.tensor([bool(done)]),
                    },
                },
                batch_size=[],
            )
        )

    pending = [0, -1]  # direct writes not yet counted in the last cursor and mutation revision; the last slot

    def sync() -> None:
        """Bring the storage's last cursor and mutation revision up to date."""
        n, last = pending
        if n:
            st = rb.storage
            st._set_last_cursor(last)
            for _ in range(n):
                st._bump_mutation_revision()
            pending[:] = [0, -1]

    def write(obs, action, next_obs, reward, terminated, done) -> None:
        st = rb.storage
        if not columns:
            add(obs, action, next_obs, reward, terminated, done)
            attached = list(st._attached_entities_iter())  # the buffer itself: its RandomSampler ignores updates
            if direct and st.initialized and all(e is rb for e in attached) and rb._writer._generation is None:
                td = st._storage
                keys = (
                    "observation",
                    "action",
                    ("next", "observation"),
                    ("next", "reward"),
                    ("next", "terminated"),
                    ("next", "done"),
                )
                columns.extend(td.get(k).numpy() for k in keys)
            return
        w = rb._writer
        i = w._cursor  # RoundRobinWriter.add, then LazyTensorStorage.set, in their order
        w._cursor = (i + 1) % st.max_size
        w._write_count += 1
        st._len = min(st._len + 1, st.max_size)
        o, a, no, r, te, do = columns
        o[i] = obs
        a[i] = action
        no[i] = next_obs
        r[i, 0] = reward
        te[i, 0] = terminated
        do[i, 0] = done
        pending[0] += 1  # _set_last_cursor and _bump_mutation_revision wait for sync()
        pending[1] = i

    write.sync = sync
    return write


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
