"""``hexpipe sim``: run the nominal CPG gait (zero actions) and write a trace and a path figure.

Writes ``trace.parquet`` (one row per control step: time, body x/y/z, roll/pitch/yaw, the 18 joint
commands and filtered commands and measured angles, 6 foot contacts, reward terms) and ``path.png`` /
``path.svg`` (the body path over the ground with the goal line, and joint command vs filtered angle), so a
person can see the robot walk. ``--gait wave`` and ``--switch-at`` show a CPG transition.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
import pandas as pd

from hexpipe import atomic
from hexpipe.sim.robot import JOINT_NAMES, LEG_NAMES


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--gait", default="tripod", choices=["tripod", "wave"], help="CPG gait at the start")
    p.add_argument("--seconds", type=float, default=30.0, help="simulated time (s)")
    p.add_argument("--start-offset", type=float, default=0.0, help="start offset from the goal line (m)")
    p.add_argument(
        "--heading-rad",
        type=float,
        default=0.0,
        help="start heading relative to the goal line (rad, as the env's reset option)",
    )
    # the old flag took degrees: refused with a pointer, so that `--heading 30` is not read as 30 rad
    p.add_argument("--heading", type=float, default=None, help=argparse.SUPPRESS)
    p.add_argument(
        "--switch-at",
        type=float,
        action="append",
        default=[],
        metavar="T",
        help="switch to the other gait at T seconds (repeatable: tripod->wave->tripod)",
    )
    p.add_argument("--observations", default="ABCDEFG", help="observation set to exercise (default all)")
    p.add_argument("--out", required=True, type=Path, help="output directory")


def simulate(
    gait: str = "tripod",
    seconds: float = 30.0,
    start_offset: float = 0.0,
    heading: float = 0.0,
    switch_at: list[float] | None = None,
    observations: str = "ABCDEFG",
) -> pd.DataFrame:
    """Run the nominal gait and return the per-control-step trace."""
    from hexpipe.sim.env import HexapodTrajectoryEnv

    if seconds <= 0:
        raise ValueError(f"--seconds must be > 0, got {seconds}")
    other = {"tripod": "wave", "wave": "tripod"}
    schedule, g = [], gait
    for t in sorted(switch_at or []):
        if not 0 <= t < seconds:
            raise ValueError(f"--switch-at {t} is outside the run (0 to {seconds} s)")
        g = other[g]
        schedule.append((t, g))
    env = HexapodTrajectoryEnv(observations, episode_seconds=seconds, gait=gait)
    env.reset(seed=0, options={"start_offset": start_offset, "heading": heading, "gait_schedule": schedule})
    rows = []
    action = np.zeros(30, dtype=np.float32)
    while True:
        _, reward, terminated, truncated, info = env.step(action)
        row = {k: info[k] for k in ("time", "x", "y", "z", "roll", "pitch", "yaw", "offset", "forward_velocity")}
        row["reward"] = reward
        row.update({k: v for k, v in info.items() if k.startswith("reward_")})
        row.update({f"cmd_{n}": v for n, v in zip(JOINT_NAMES, env.joint_command)})
        row.update({f"filt_{n}": v for n, v in zip(JOINT_NAMES, env.joint_filtered)})
        row.update({f"q_{n}": v for n, v in zip(JOINT_NAMES, env.joint_angles)})
        row.update({f"contact_{leg}": c for leg, c in zip(LEG_NAMES, env.contact_flags)})
        row.update({f"hopf_x_{leg}": v for leg, v in zip(LEG_NAMES, env._table[env._k, 0])})
        row["terminated"] = terminated
        rows.append(row)
        if terminated or truncated:
            break
    env.close()
    return pd.DataFrame(rows)


def plot_trace(trace: pd.DataFrame, title: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    ax1.axhline(0.0, color="0.5", lw=1, ls="--", label="goal line")
    ax1.plot(trace["x"], trace["y"], color="tab:blue", label="body centre")
    ax1.plot(trace["x"].iloc[0], trace["y"].iloc[0], "go", label="start")
    ax1.plot(trace["x"].iloc[-1], trace["y"].iloc[-1], "rs", label="end")
    ax1.set_xlabel("x (m)")
    ax1.set_ylabel("y (m)")
    ax1.set_aspect("equal", adjustable="datalim")
    ax1.set_title("Body path over the ground")
    ax1.legend(loc="best", fontsize=8)
    window = trace[trace["time"] <= min(2.0, trace["time"].iloc[-1])]
    j = "LF_knee"
    ax2.step(window["time"], window[f"cmd_{j}"], where="post", label="commanded (sampled every Ts)", color="0.4")
    ax2.plot(window["time"], window[f"filt_{j}"], label="filtered (2 × τ = 0.05 s)", color="tab:orange")
    ax2.plot(window["time"], window[f"q_{j}"], label="measured", color="tab:blue", ls=":")
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("LF knee angle, nominal space (rad)")
    ax2.set_title("Joint command filtering")
    ax2.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def run(args: argparse.Namespace) -> int:
    if args.heading is not None:
        raise ValueError(
            f"--heading is gone: it took degrees while the env takes radians; give --heading-rad "
            f"{math.radians(args.heading):.6g} for {args.heading:g}°"
        )
    t0 = time.perf_counter()
    trace = simulate(args.gait, args.seconds, args.start_offset, args.heading_rad, args.switch_at, args.observations)
    wall = time.perf_counter() - t0
    out: Path = args.out
    atomic.write_parquet(trace, out / "trace.parquet")
    last = trace.iloc[-1]
    speed = (last["x"] - trace["x"].iloc[0]) / last["time"]
    title = (
        f"Nominal {args.gait} gait, {last['time']:.1f} s: {speed:.3f} m/s along x, "
        f"final yaw {math.degrees(last['yaw']):.1f}°"
    )
    import matplotlib.pyplot as plt

    fig = plot_trace(trace, title)
    atomic.save_figure(fig, out / "path")
    plt.close(fig)
    print(
        f"hexpipe sim: {len(trace)} control steps in {wall:.1f} s wall "
        f"({last['time'] / wall:.1f}x real time); {title}; "
        f"terminated={bool(last['terminated'])} -> {out}"
    )
    return 0
