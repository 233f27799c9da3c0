"""Training speed: environment steps per second of a full DDPG loop (one update per step), one thread.

    python benchmarks/train_speed.py                      # hexapod, all observations, minibatch 250
    python benchmarks/train_speed.py --env Pendulum-v1 --observations none
    python benchmarks/train_speed.py --only d,h32,h16,lock --repeats 7
    python benchmarks/train_speed.py --minibatch 64 --control-dt 0.1 --only a,h32   # the demo preset's step

Variants (all with the thesis networks' layer sizes and the same minibatch):

  a     hexpipe's loop (``hexpipe.rl.train.train_cell``), float32 (``--precision``)
  a16   the same with ``precision: bfloat16``
  b     a straightforward TorchRL loop: ``Collector`` (1 frame per batch) over ``GymWrapper`` +
        ``InitTracker``, actor + ``OrnsteinUhlenbeckProcessModule``, ``DDPGLoss``, ``SoftUpdate``,
        ``ReplayBuffer(LazyTensorStorage)``, torch's default Adam, global-norm clipping
  c     stable-baselines3 DDPG (critic 400-300 on concat(obs, act): SB3's layout), OU noise;
        benchmark-only: ``pip install --no-deps stable-baselines3`` (it must not change torch)
  d     the floor: the bare update in plain PyTorch (CleanRL style), random minibatches, no env
  env   the environment alone, zero actions (no learning)
  Levers, update only (same data as d):
  dfe   d with Adam(foreach=True)         dfu   d with Adam(fused=True)
  h32   hexpipe's update (one-pass DDPGLoss, fused Adam, foreach clip, fused soft update), float32
  h16   the same under bfloat16 autocast
  lock  R replicants in lockstep: stacked weights + bmm, per-agent time (``--lockstep R``)

Rates are CPU seconds of this process (``time.process_time``; everything runs on one thread) unless
``--clock wall``: on a machine shared with other jobs the CPU clock is far steadier than the wall clock.
Repeats are interleaved (a b c d ... a b c d ...) so a varying machine load hits every variant alike;
the table reports the median of the repeats and ratios to the floor d.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hexpipe import ENV_ID  # noqa: E402
from hexpipe.rl.agent import Actor, Critic  # noqa: E402
from hexpipe.rl.ddpg import build_loss
from hexpipe.rl.hyperparameters import Hyperparameters
from hexpipe.rl.train import train_cell  # noqa: E402

ALL = ["a", "a16", "b", "c", "d", "env", "dfe", "dfu", "h32", "h16", "lock"]
CLOCK = time.process_time


def make_gym(args, seconds):
    import gymnasium as gym

    if args.env.startswith("hexpipe/"):
        import hexpipe.sim.env  # noqa: F401

        return gym.make(args.env, observations=args.observations, episode_seconds=seconds, control_dt=args.control_dt)
    return gym.make(args.env)


def dims(args):
    e = make_gym(args, 5.0)
    out = int(np.prod(e.observation_space.shape)), int(np.prod(e.action_space.shape))
    e.close()
    return out


# ------------------------------------------------------------------------------------------- a: hexpipe


def bench_a(args, precision=None):
    """train_cell; steady-state rate from the per-episode clock after the warm-up episode."""
    ep_steps = args.episode_steps
    hp = Hyperparameters(
        env_id=args.env,
        observations=args.observations,
        episodes=1 + -(-args.steps // ep_steps),
        episode_seconds=ep_steps * args.dt,
        control_dt=args.dt,
        window=1,
        minibatch=args.minibatch,
        warmup_steps=ep_steps,
        checkpoint_every=10**6,
        threads=1,
        precision=precision or args.precision,
    )
    import types

    import hexpipe.rl.train as T

    saved = T.time
    T.time = types.SimpleNamespace(perf_counter=CLOCK)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            res = train_cell(hp, Path(tmp) / "cell", quiet=True)
    finally:
        T.time = saved
    ep = res.episodes
    steps = ep["steps"].iloc[1:].sum()
    assert (ep["updates"].iloc[1:] == ep["steps"].iloc[1:]).all(), "timed steps without an update"
    return steps / (ep["wall_seconds"].iloc[-1] - ep["wall_seconds"].iloc[0])


# ------------------------------------------------------------------------------------------- b: TorchRL


def bench_b(args):
    from tensordict.nn import TensorDictModule, TensorDictSequential
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, RandomSampler, ReplayBuffer
    from torchrl.envs import GymWrapper, InitTracker, TransformedEnv
    from torchrl.modules import OrnsteinUhlenbeckProcessModule
    from torchrl.objectives import DDPGLoss, SoftUpdate

    warm = args.episode_steps
    env = TransformedEnv(GymWrapper(make_gym(args, args.episode_steps * args.dt)), InitTracker())
    obs_dim, act_dim = dims(args)
    actor = TensorDictModule(Actor(obs_dim, act_dim), ["observation"], ["action"])
    critic = TensorDictModule(Critic(obs_dim, act_dim), ["observation", "action"], ["state_action_value"])
    ou = OrnsteinUhlenbeckProcessModule(
        spec=env.action_spec, eps_init=1.0, eps_end=1.0, annealing_num_steps=1, theta=0.15, sigma=0.1, dt=0.025
    )
    policy = TensorDictSequential(actor, ou)
    loss = DDPGLoss(actor, critic, delay_actor=True, delay_value=True)
    loss.make_value_estimator(gamma=0.99)
    updater = SoftUpdate(loss, tau=1e-3)
    aopt = torch.optim.Adam(loss.actor_network_params.values(True, True), lr=1e-4, weight_decay=1e-5)
    copt = torch.optim.Adam(loss.value_network_params.values(True, True), lr=1e-3, weight_decay=2e-4)
    aparams = list(loss.actor_network_params.values(True, True))
    cparams = list(loss.value_network_params.values(True, True))
    rb = ReplayBuffer(storage=LazyTensorStorage(1_000_000), sampler=RandomSampler(), batch_size=args.minibatch)
    collector = Collector(env, policy, frames_per_batch=1, total_frames=warm + args.steps)
    t0 = None
    for i, data in enumerate(collector):
        rb.extend(data)
        if i + 1 == warm:
            t0 = CLOCK()
        if i + 1 > warm:
            out = loss(rb.sample())
            (out["loss_actor"] + out["loss_value"]).backward()
            torch.nn.utils.clip_grad_norm_(aparams, 1.0)
            torch.nn.utils.clip_grad_norm_(cparams, 1.0)
            copt.step()
            aopt.step()
            copt.zero_grad()
            aopt.zero_grad()
            updater.step()
    collector.shutdown()
    return args.steps / (CLOCK() - t0)


# ------------------------------------------------------------------------------------------- c: SB3


def bench_c(args):
    try:
        from stable_baselines3 import DDPG
        from stable_baselines3.common.callbacks import BaseCallback
        from stable_baselines3.common.noise import OrnsteinUhlenbeckActionNoise
    except ImportError:
        return None
    warm = args.episode_steps
    _, act_dim = dims(args)
    env = make_gym(args, args.episode_steps * args.dt)

    class Clock(BaseCallback):
        t0 = None

        def _on_step(self):
            if self.num_timesteps == warm:
                Clock.t0 = CLOCK()
            return True

    import os

    noise = OrnsteinUhlenbeckActionNoise(np.zeros(act_dim), 0.1 * np.ones(act_dim), theta=0.15, dt=0.025)
    with tempfile.TemporaryDirectory(prefix="sb3-bench-") as logdir:  # SB3 would leave /tmp/SB3-<date>
        os.environ["SB3_LOGDIR"] = logdir
        model = DDPG(
            "MlpPolicy",
            env,
            learning_rate=1e-3,
            buffer_size=1_000_000,
            learning_starts=warm,
            batch_size=args.minibatch,
            tau=1e-3,
            gamma=0.99,
            train_freq=1,
            gradient_steps=1,
            action_noise=noise,
            policy_kwargs=dict(net_arch=dict(pi=[400, 300], qf=[400, 300])),
            device="cpu",
            seed=0,
            verbose=0,
        )
        model.learn(total_timesteps=warm + args.steps, callback=Clock())
    return args.steps / (CLOCK() - Clock.t0)


# ------------------------------------------------------------------------------------------- d + levers


def random_batch(args, obs_dim, act_dim, g):
    b = args.minibatch
    return dict(
        obs=torch.rand(b, obs_dim, generator=g) * 2 - 1,
        act=torch.rand(b, act_dim, generator=g) * 2 - 1,
        rew=torch.randn(b, 1, generator=g),
        nobs=torch.rand(b, obs_dim, generator=g) * 2 - 1,
        term=torch.zeros(b, 1),
    )


def bench_bare(args, adam_kw=None):
    """CleanRL-style DDPG update: critic backward+step, then actor backward+step, soft update loops."""
    import copy

    obs_dim, act_dim = dims(args)
    a, c = Actor(obs_dim, act_dim), Critic(obs_dim, act_dim)
    at, ct = copy.deepcopy(a), copy.deepcopy(c)
    ao = torch.optim.Adam(a.parameters(), lr=1e-4, weight_decay=1e-5, **(adam_kw or {}))
    co = torch.optim.Adam(c.parameters(), lr=1e-3, weight_decay=2e-4, **(adam_kw or {}))
    g = torch.Generator().manual_seed(0)
    batches = [random_batch(args, obs_dim, act_dim, g) for _ in range(8)]

    def step(d):
        with torch.no_grad():
            y = d["rew"] + 0.99 * (1 - d["term"]) * ct(d["nobs"], at(d["nobs"]))
        lc = ((c(d["obs"], d["act"]) - y) ** 2).mean()
        co.zero_grad()
        lc.backward()
        torch.nn.utils.clip_grad_norm_(c.parameters(), 1.0)
        co.step()
        la = -c(d["obs"], a(d["obs"])).mean()
        ao.zero_grad()
        la.backward()
        torch.nn.utils.clip_grad_norm_(a.parameters(), 1.0)
        ao.step()
        with torch.no_grad():
            for p, pt in zip(a.parameters(), at.parameters()):
                pt.mul_(1 - 1e-3).add_(p, alpha=1e-3)
            for p, pt in zip(c.parameters(), ct.parameters()):
                pt.mul_(1 - 1e-3).add_(p, alpha=1e-3)

    return _time_updates(step, batches, args.updates)


def bench_hexpipe_update(args, precision):
    """The update inside hexpipe's loop (hexpipe.rl.train), on random minibatches."""
    from tensordict import TensorDict

    from hexpipe.rl.ddpg import clip_per_parameter_, make_optimizers, make_target_updater

    obs_dim, act_dim = dims(args)
    hp = Hyperparameters(precision=precision)
    loss = build_loss(obs_dim, act_dim, hp, init_seed=0)
    aopt, copt = make_optimizers(loss, hp)
    upd = make_target_updater(loss, hp.tau)
    ap, cp = list(loss.actor_network_params.values(True, True)), list(loss.value_network_params.values(True, True))
    g = torch.Generator().manual_seed(0)
    tds = []
    for _ in range(8):
        d = random_batch(args, obs_dim, act_dim, g)
        tds.append(
            TensorDict(
                {
                    "observation": d["obs"],
                    "action": d["act"],
                    "next": {
                        "observation": d["nobs"],
                        "reward": d["rew"],
                        "terminated": d["term"].bool(),
                        "done": d["term"].bool(),
                    },
                },
                [args.minibatch],
            )
        )

    def step(td):
        out = loss(td)
        total = out["loss_value"] + out["loss_actor"]
        assert torch.isfinite(total)
        aopt.zero_grad(set_to_none=True)
        copt.zero_grad(set_to_none=True)
        total.backward()
        clip_per_parameter_(cp, 1.0)
        clip_per_parameter_(ap, 1.0)
        copt.step()
        aopt.step()
        upd.step()

    return _time_updates(step, tds, args.updates)


def bench_lockstep(args):
    """R agents' updates as one: weights stacked along a leading dim, every matmul a baddbmm.

    Same algorithm as h32 (one-pass losses, per-parameter clipping, Adam, soft update) for R independent
    agents, each with its own minibatch. Returns steps/s *per agent* (R updates count as R steps).
    """
    R = args.lockstep
    obs_dim, act_dim = dims(args)

    def stack(mods):
        return (
            torch.nn.Parameter(torch.stack([m.weight.detach().T.contiguous() for m in mods])),
            torch.nn.Parameter(torch.stack([m.bias.detach()[None] for m in mods])),
        )

    actors = [Actor(obs_dim, act_dim) for _ in range(R)]
    critics = [Critic(obs_dim, act_dim) for _ in range(R)]
    A = {n: stack([getattr(a, n) for a in actors]) for n in ("fc1", "fc2", "out")}
    C = {n: stack([getattr(c, n) for c in critics]) for n in ("fc1", "fc2", "act_fc", "out")}
    At = {n: tuple(p.detach().clone() for p in v) for n, v in A.items()}
    Ct = {n: tuple(p.detach().clone() for p in v) for n, v in C.items()}
    ap = [p for v in A.values() for p in v]
    cp = [p for v in C.values() for p in v]
    aopt = torch.optim.Adam(ap, lr=1e-4, fused=True)
    copt = torch.optim.Adam(cp, lr=1e-3, fused=True)
    src, dst = ap + cp, [p for v in At.values() for p in v] + [p for v in Ct.values() for p in v]

    def lin(x, wb):
        return torch.baddbmm(wb[1], x, wb[0])

    def actor_pre(P, x):
        return lin(torch.relu(lin(torch.relu(lin(x, P["fc1"])), P["fc2"])), P["out"])

    def feats(P, x):
        return lin(torch.relu(lin(x, P["fc1"])), P["fc2"])

    def head(P, f, u):
        return lin(torch.relu(f + lin(u, P["act_fc"])), P["out"])

    g = torch.Generator().manual_seed(0)
    b = args.minibatch
    batches = [
        dict(
            obs=torch.rand(R, b, obs_dim, generator=g),
            act=torch.rand(R, b, act_dim, generator=g),
            rew=torch.randn(R, b, 1, generator=g),
            nobs=torch.rand(R, b, obs_dim, generator=g),
        )
        for _ in range(4)
    ]

    def step(d):
        with torch.no_grad():
            y = d["rew"] + 0.99 * head(Ct, feats(Ct, d["nobs"]), torch.tanh(actor_pre(At, d["nobs"])))
        f = feats(C, d["obs"])
        lc = ((head(C, f, d["act"]) - y) ** 2).mean(dim=(1, 2)).sum()
        Cd = {n: tuple(p.detach() for p in v) for n, v in C.items()}
        la = -head(Cd, f.detach(), torch.tanh(actor_pre(A, d["obs"]))).mean(dim=(1, 2)).sum()
        for p in src:
            p.grad = None
        (lc + la).backward()
        for p in src:  # per-agent, per-tensor clipping
            n = p.grad.flatten(1).norm(dim=1).clamp_min(1e-6)
            p.grad.mul_((1.0 / n).clamp(max=1.0).view(-1, *[1] * (p.grad.ndim - 1)))
        copt.step()
        aopt.step()
        with torch.no_grad():
            torch._foreach_lerp_(dst, [s.detach() for s in src], 1e-3)

    return _time_updates(step, batches, max(4, args.updates // R)) * R


def _time_updates(step, batches, n):
    for i in range(5):
        step(batches[i % len(batches)])
    t = CLOCK()
    for i in range(n):
        step(batches[i % len(batches)])
    return n / (CLOCK() - t)


def bench_env(args):
    e = make_gym(args, args.episode_steps * args.dt)
    e.reset(seed=0)
    a = np.zeros(e.action_space.shape, e.action_space.dtype)
    n = 0
    t = CLOCK()
    while n < 2000:
        _, _, term, trunc, _ = e.step(a)
        n += 1
        if term or trunc:
            e.reset()
    return n / (CLOCK() - t)


BENCH = {
    "a": bench_a,
    "a16": lambda args: bench_a(args, "bfloat16"),
    "b": bench_b,
    "c": bench_c,
    "d": bench_bare,
    "env": bench_env,
    "dfe": lambda args: bench_bare(args, {"foreach": True}),
    "dfu": lambda args: bench_bare(args, {"fused": True}),
    "h32": lambda args: bench_hexpipe_update(args, "float32"),
    "h16": lambda args: bench_hexpipe_update(args, "bfloat16"),
    "lock": bench_lockstep,
}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default=ENV_ID)
    p.add_argument("--observations", default="ABCDEFG")
    p.add_argument("--minibatch", type=int, default=250)
    p.add_argument(
        "--control-dt", type=float, default=0.025, help="hexapod control step Ts in s (the demo preset: 0.1)"
    )
    p.add_argument("--steps", type=int, default=600, help="timed env steps per loop run (after warm-up)")
    p.add_argument("--updates", type=int, default=150, help="timed updates per update-only run")
    p.add_argument(
        "--episode-steps",
        type=int,
        default=250,
        help="episode length and warm-up, in steps (>= minibatch, so every timed step updates)",
    )
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--lockstep", type=int, default=10, help="replicants trained in lockstep (variant lock)")
    p.add_argument("--precision", default="float32", help="precision of variant a")
    p.add_argument("--only", default=",".join(ALL), help=f"comma-separated subset of {ALL}")
    p.add_argument("--json", default=None, help="also write the raw results here")
    p.add_argument("--clock", choices=["cpu", "wall"], default="cpu")
    args = p.parse_args(argv)
    global CLOCK
    CLOCK = time.process_time if args.clock == "cpu" else time.perf_counter
    if args.observations.lower() == "none":
        args.observations = ""
    torch.set_num_threads(1)
    e = make_gym(args, 5.0)
    args.dt = float(getattr(e.unwrapped, "control_dt", getattr(e.unwrapped, "dt", 0.025)))
    e.close()
    if args.episode_steps < args.minibatch:
        p.error("--episode-steps must be >= --minibatch (hexpipe starts updating once the buffer holds a minibatch)")
    names = [n for n in args.only.split(",") if n]
    raw: dict[str, list[float]] = {n: [] for n in names}
    for r in range(args.repeats):
        for n in names:
            v = BENCH[n](args)
            if v is not None:
                raw[n].append(float(v))
            print(
                f"repeat {r + 1}/{args.repeats}  {n:5s} {v if v is None else round(v, 1)} steps/s",
                file=sys.stderr,
                flush=True,
            )
    med = {n: statistics.median(v) for n, v in raw.items() if v}
    floor = med.get("d")
    print(
        f"\n{args.env} observations={args.observations or 'none'} minibatch={args.minibatch} threads=1 "
        f"repeats={args.repeats} (median, {args.clock} clock)  torch {torch.__version__}"
    )
    print(f"{'variant':8s} {'steps/s':>9s} {'ms/step':>8s} {'vs d':>6s}  runs")
    for n, v in med.items():
        ratio = f"{v / floor:6.2f}" if floor else "     -"
        print(f"{n:8s} {v:9.1f} {1e3 / v:8.2f} {ratio}  {' '.join(f'{x:.0f}' for x in raw[n])}")
    for x, y in (("a", "b"), ("a", "c"), ("a", "d"), ("a16", "a"), ("h16", "h32"), ("h32", "d"), ("lock", "h32")):
        if x in med and y in med:
            print(f"{x}/{y} = {med[x] / med[y]:.2f}")
    if args.json:
        Path(args.json).write_text(
            json.dumps({"args": {k: v for k, v in vars(args).items()}, "raw": raw, "median": med}, indent=2)
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
