"""Reference returns without learning: what the hexapod scores if it does not steer, and if it steers well.

    .venv/bin/python benchmarks/steering_baselines.py --control-dt 0.025 0.1 0.2

For each control step Ts, over the same 15-s training starts (``seeding.start_seed(base_seed, 0, k)``,
the common-starts stream of replicant 0), the mean ± SD episode return of:

- the zero action (the nominal gait);
- a hand-written steering controller, u = clip(k_offset·Δy + k_yaw·yaw, −1, 1) applied as +u to the hip
  amplitude k₀ of the left legs and −u to the right legs (all other parameters nominal);
- the same with offset only (k_yaw = 0), and with the wrong sign.

And, over ``--random-starts`` further starts, the correlation of the zero-action return with |start
offset| (the start offset is the env's only randomness). docs/demo-results.md quotes the output.

``--noise-floor`` instead scores the zero action plus Ornstein-Uhlenbeck exploration noise (what an
untrained actor earns in a training episode) on the training starts of episodes ``--episodes A:B`` of
replicants 0..``--replicants``−1, for each ``--ou THETA,SIGMA`` pair, over ``--noise-seeds`` noise
streams (the trainer's own noise, ``hexpipe.rl.train.OUNoise``, reset at each episode start):

    .venv/bin/python benchmarks/steering_baselines.py --noise-floor --control-dt 0.1 \
        --ou 0.15,0.1 --ou 1.0,0.25 --episodes 40:60 --replicants 4
"""

from __future__ import annotations

import argparse

import numpy as np

from hexpipe import seeding
from hexpipe.sim.env import HexapodTrajectoryEnv

CONTROLLERS = {  # name -> (k_offset, k_yaw)
    "zero action": (0.0, 0.0),
    "offset + yaw (1, 2)": (1.0, 2.0),
    "offset + yaw (2, 4)": (2.0, 4.0),
    "offset only (1, 0)": (1.0, 0.0),
    "wrong sign (-1, -2)": (-1.0, -2.0),
}


def episode(env: HexapodTrajectoryEnv, seed: int, k_offset: float, k_yaw: float) -> tuple[float, float]:
    """Return and |start offset| of one episode under the hand-written controller."""
    _, info = env.reset(seed=seed)
    start, ret = abs(info["offset"]), 0.0
    while True:
        u = float(np.clip(k_offset * info["offset"] + k_yaw * info["yaw"], -1.0, 1.0))
        a = np.zeros(30, np.float32)
        a[0:15:5], a[15:30:5] = u, -u  # k0 of legs LF LM LR, then RR RM RF
        _, r, terminated, truncated, info = env.step(a)
        ret += float(r)
        if terminated or truncated:
            return ret, start


def noisy_zero_episode(env: HexapodTrajectoryEnv, seed: int, noise) -> float:
    """Return of one episode of the zero action plus the trainer's OU noise (``train.OUNoise``)."""
    env.reset(seed=seed)
    noise.reset()  # the OU state restarts at the episode start, as in training
    ret = 0.0
    while True:
        _, r, terminated, truncated, _ = env.step(noise(np.zeros(30, dtype=np.float32)))
        ret += float(r)
        if terminated or truncated:
            return ret


def noise_floor(args: argparse.Namespace) -> None:
    import torch

    from hexpipe.rl.ddpg import OUNoise
    from hexpipe.rl.hyperparameters import Hyperparameters

    first, last = (int(v) for v in args.episodes.split(":"))
    starts = [[seeding.start_seed(args.base_seed, r, k) for k in range(first, last)] for r in range(args.replicants)]
    for dt in args.control_dt:
        env = HexapodTrajectoryEnv("", episode_seconds=args.episode_seconds, control_dt=dt)
        zero = np.mean([episode(env, s, 0.0, 0.0)[0] for rep in starts for s in rep])
        print(
            f"Ts {dt:g} s  zero action, deterministic: {zero:.0f} (episodes {first + 1}-{last} of "
            f"replicants 0-{args.replicants - 1})"
        )
        for pair in args.ou:
            theta, sigma = (float(v) for v in pair.split(","))
            means = []  # noise stream x replicant: the window mean of each
            for n in range(args.noise_seeds):
                torch.manual_seed(args.base_seed + n)
                noise = OUNoise(30, Hyperparameters(control_dt=dt, ou_theta=theta, ou_sigma=sigma))
                means.append([np.mean([noisy_zero_episode(env, s, noise) for s in rep]) for rep in starts])
            means = np.array(means)
            print(
                f"Ts {dt:g} s  zero action + OU(theta {theta:g}, sigma {sigma:g}): {means.mean():.0f}; SD of a "
                f"{last - first}-episode mean over noise streams {means.std(axis=0, ddof=1).mean():.0f}"
            )
        env.close()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--control-dt", type=float, nargs="+", default=[0.025, 0.1])
    p.add_argument("--starts", type=int, default=12)
    p.add_argument("--random-starts", type=int, default=40)
    p.add_argument("--base-seed", type=int, default=1234)
    p.add_argument("--episode-seconds", type=float, default=15.0)
    p.add_argument("--noise-floor", action="store_true", help="score the zero action plus OU noise instead")
    p.add_argument("--ou", action="append", default=None, metavar="THETA,SIGMA")
    p.add_argument("--episodes", default="40:60", help="training episodes A:B (0-based, end exclusive)")
    p.add_argument("--replicants", type=int, default=4)
    p.add_argument("--noise-seeds", type=int, default=3)
    args = p.parse_args()
    if args.noise_floor:
        args.ou = args.ou or ["0.15,0.1", "1.0,0.25"]
        noise_floor(args)
        return
    seeds = [seeding.start_seed(args.base_seed, 0, k) for k in range(args.starts)]
    for dt in args.control_dt:
        env = HexapodTrajectoryEnv("C", episode_seconds=args.episode_seconds, control_dt=dt)
        for name, (ko, ky) in CONTROLLERS.items():
            rets = np.array([episode(env, s, ko, ky)[0] for s in seeds])
            print(f"Ts {dt:g} s  {name:22s} {rets.mean():7.0f} ± {rets.std(ddof=1):4.0f}  ({len(rets)} starts)")
        env.close()
    env = HexapodTrajectoryEnv("C", episode_seconds=args.episode_seconds)
    more = [seeding.start_seed(args.base_seed, 0, args.starts + k) for k in range(args.random_starts)]
    rets, offs = np.array([episode(env, s, 0.0, 0.0) for s in more]).T
    print(
        f"zero action, {len(more)} other starts, Ts 0.025 s: {rets.mean():.0f} ± {rets.std(ddof=1):.0f}; "
        f"correlation with |offset| {np.corrcoef(offs, rets)[0, 1]:.5f}"
    )


if __name__ == "__main__":
    main()
