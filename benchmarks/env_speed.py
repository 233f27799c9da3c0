"""Environment speed: control steps per second of HexapodTrajectory-v0 against a bare mj_step loop.

    .venv/bin/python benchmarks/env_speed.py [--steps 2000] [--repeats 5] [--observations ABCDEFG] [--control-dt 0.1]

Both loops run the same model for the same number of physics steps per control step (10 at Ts = 25 ms,
dt = 2.5 ms), interleaved, repeated; the medians are printed with the env's Python overhead as a share
of a control step: (t_env − t_bare) / t_env.
"""

import argparse
import statistics
import time

import mujoco
import numpy as np

from hexpipe.sim.env import HexapodTrajectoryEnv


def time_env(env, steps, rng):
    actions = rng.uniform(-0.2, 0.2, (steps, 30)).astype(np.float32)
    env.reset(seed=0, options={"start_offset": 0.0, "episode_seconds": (steps + 1) * env.control_dt})
    t = time.perf_counter()
    for a in actions:
        env.step(a)
    return (time.perf_counter() - t) / steps


def time_bare(env, steps):
    m, d = env.model, env.data
    env.reset(seed=0, options={"start_offset": 0.0})
    t = time.perf_counter()
    for _ in range(steps):
        for _ in range(env.substeps):
            mujoco.mj_step(m, d)
    return (time.perf_counter() - t) / steps


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--observations", default="ABCDEFG")
    p.add_argument("--control-dt", type=float, default=0.025, help="control step Ts in s (the demo preset: 0.1)")
    args = p.parse_args()
    env = HexapodTrajectoryEnv(args.observations, control_dt=args.control_dt)
    rng = np.random.default_rng(0)
    time_env(env, 200, rng)  # warm-up
    envs, bares = [], []
    for _ in range(args.repeats):
        envs.append(time_env(env, args.steps, rng))
        bares.append(time_bare(env, args.steps))
    te, tb = statistics.median(envs), statistics.median(bares)
    ts = env.control_dt
    print(f"observations={args.observations!r} steps={args.steps} repeats={args.repeats} substeps={env.substeps}")
    print(f"env      : {1 / te:8.0f} control steps/s  {ts / te:7.1f}x real time  ({te * 1e6:.0f} us/step)")
    print(f"bare step: {1 / tb:8.0f} control steps/s  {ts / tb:7.1f}x real time  ({tb * 1e6:.0f} us/step)")
    print(f"env overhead: {(te - tb) / te:.1%} of a control step (env/bare = {te / tb:.2f}x)")


if __name__ == "__main__":
    main()
