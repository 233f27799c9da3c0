"""Environment speed: control steps per second of HexapodTrajectory-v0 against bare ``mj_step`` loops.

    .venv/bin/python benchmarks/env_speed.py [--steps 2000] [--repeats 5] [--observations ABCDEFG] [--control-dt 0.1]

The env walks with random actions. Two bare loops run the same model for the same number of physics
steps per control step (10 at Ts = 25 ms, dt = 2.5 ms), interleaved with the env, repeated:

- ``replay``: the env's own servo targets, recorded per physics step, written to ``ctrl`` and stepped —
  the same physics, bit for bit (checked), with nothing but the ``ctrl`` write around ``mj_step``. The
  env's Python overhead is (t_env − t_replay) / t_env, the share of a control step spent outside the
  physics it needs.
- ``stand``: ``mj_step`` on the standing robot with its start command (the script's reference before
  session 9). A standing robot's physics is cheaper than a walking one's (fewer contact changes), so
  this share overstates the overhead; it is printed for comparison with older numbers.

The medians are printed.
"""

import argparse
import statistics
import time

import mujoco
import numpy as np

from hexpipe.sim.env import HexapodTrajectoryEnv


def episode(env, steps):
    env.reset(seed=0, options={"start_offset": 0.0, "episode_seconds": (steps + 1) * env.control_dt})


def time_env(env, actions):
    episode(env, len(actions))
    t = time.perf_counter()
    for a in actions:
        env.step(a)
    return (time.perf_counter() - t) / len(actions)


def record_targets(env, actions) -> tuple[np.ndarray, np.ndarray]:
    """The servo target of every physics step of ``actions`` (and the final qpos), from the env itself."""
    targets, step = [], mujoco.mj_step

    def recording_step(m, d):
        targets.append(d.ctrl.copy())
        step(m, d)

    mujoco.mj_step = recording_step  # the env looks mj_step up at each control step
    try:
        episode(env, len(actions))
        for a in actions:
            env.step(a)
    finally:
        mujoco.mj_step = step
    return np.array(targets), env.data.qpos.copy()


def time_replay(env, targets, steps):
    m, d = env.model, env.data
    episode(env, steps)
    ctrl, step = d.ctrl, mujoco.mj_step
    t = time.perf_counter()
    for target in targets:
        ctrl[:] = target
        step(m, d)
    return (time.perf_counter() - t) / steps


def time_stand(env, steps):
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
    actions = np.random.default_rng(0).uniform(-0.2, 0.2, (args.steps, 30)).astype(np.float32)
    targets, final_qpos = record_targets(env, actions)
    time_replay(env, targets, args.steps)
    if not np.array_equal(env.data.qpos, final_qpos):
        raise SystemExit("the replay did not reproduce the env's physics: the overhead would be meaningless")
    time_env(env, actions[:200])  # warm-up
    envs, replays, stands = [], [], []
    for _ in range(args.repeats):
        envs.append(time_env(env, actions))
        replays.append(time_replay(env, targets, args.steps))
        stands.append(time_stand(env, args.steps))
    te, tr, ts_ = (statistics.median(x) for x in (envs, replays, stands))
    ts = env.control_dt
    print(f"observations={args.observations!r} steps={args.steps} repeats={args.repeats} substeps={env.substeps}")
    print(f"env         : {1 / te:8.0f} control steps/s  {ts / te:7.1f}x real time  ({te * 1e6:.0f} us/step)")
    print(f"bare replay : {1 / tr:8.0f} control steps/s  {ts / tr:7.1f}x real time  ({tr * 1e6:.0f} us/step)")
    print(f"bare stand  : {1 / ts_:8.0f} control steps/s  {ts / ts_:7.1f}x real time  ({ts_ * 1e6:.0f} us/step)")
    print(f"env overhead: {(te - tr) / te:.1%} of a control step (env/replay = {te / tr:.2f}x)")
    print(f"  against the standing robot: {(te - ts_) / te:.1%} (env/stand = {te / ts_:.2f}x)")


if __name__ == "__main__":
    main()
