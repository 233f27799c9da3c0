"""``hexpipe follow``: path following with a trained agent (thesis §5.5, Figs. 49–50).

The agent was trained to walk onto and along one straight goal line. A higher-level planner can steer
it along any path by handing it a sequence of goal lines; here two scenarios:

- **alternating** (Fig. 49): the goal line alternates between y = −1 m and y = 0 (both along +x); the
  switch happens every ``spacing`` metres of progress along x, so the hexapod weaves between them.
- **sweep** (Fig. 50): a counter-clockwise quarter turn of radius ``radius`` discretised into
  ``segments`` goal lines, each tangent to the arc at the middle of its piece; the goal switches to the
  next segment when the body passes the end of the current one (its projection along the segment),
  not after a fixed time as in the thesis, so a slow agent does not skip segments.

Writes ``follow.parquet`` (scenario, t, x, y, yaw, segment) and ``goals.parquet`` (scenario, segment,
point x/y, direction, and the switch point where the agent took that goal).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import pandas as pd

from hexpipe import atomic
from hexpipe import results as L
from hexpipe.results import cell_in
from hexpipe.startup import import_dependencies

# imported once the arguments are checked, with the garbage collector paused (hexpipe.startup)
DEPENDENCIES = ("torch", "gymnasium", "mujoco", "pandas", "pyarrow.parquet")


def alternating_goals(n: int = 6, spacing: float = 1.5, lanes: tuple[float, float] = (-1.0, 0.0)):
    """Goal lines along +x alternating between two lanes; goal k applies from x = k·spacing."""
    return [
        {"point": (0.0, lanes[k % 2]), "direction": 0.0, "until_along": (k + 1) * spacing, "axis": "x"}
        for k in range(n)
    ]


def sweep_goals(radius: float = 3.0, segments: int = 4, lead: float = 1.0):
    """A counter-clockwise quarter circle of ``radius`` (centre (0, radius)) as tangent goal lines.

    The first segment is a straight lead-in along +x of length ``lead``; each following segment covers
    90°/segments of arc, its line tangent at the piece's middle, and ends where the next piece starts.
    """
    goals = [{"point": (0.0, 0.0), "direction": 0.0, "end": (lead, 0.0)}]
    step = (math.pi / 2) / segments
    for k in range(segments):
        mid = (k + 0.5) * step
        end = (k + 1) * step
        goals.append(
            {
                "point": (lead + radius * math.sin(mid), radius - radius * math.cos(mid)),
                "direction": mid,
                "end": (lead + radius * math.sin(end), radius - radius * math.cos(end)),
            }
        )
    # the last line continues straight on after the turn
    goals.append({"point": goals[-1]["end"], "direction": math.pi / 2, "end": None})
    return goals


def _passed(goal: dict, x: float, y: float) -> bool:
    if "until_along" in goal:
        return x >= goal["until_along"]
    if goal.get("end") is None:
        return False
    ex, ey = goal["end"]
    c, s = math.cos(goal["direction"]), math.sin(goal["direction"])
    return (x - ex) * c + (y - ey) * s >= 0.0


def follow(actor, meta: dict, goals: list[dict], seconds: float, scenario: str) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Run the actor deterministically along ``goals``; return the path and the goals with switch points."""
    import torch

    from hexpipe.rl.agent import flush_denormals
    from hexpipe.rl.environment import agent_env_spec, make_env

    flush_denormals()  # as in training
    env = make_env(agent_env_spec(meta), episode_seconds=seconds).unwrapped  # set_goal is the hexapod's own method
    g0 = goals[0]
    if g0["direction"] != 0.0 or g0["point"][0] != 0.0:
        raise ValueError("the first goal line must run along +x through x = 0 (the start is the origin)")
    # start at the origin heading +x: the origin is -y0 off a line along +x through (0, y0)
    obs, info = env.reset(
        seed=0,
        options={
            "start_offset": -g0["point"][1],
            "goal_point": g0["point"],
            "goal_direction": 0.0,
            "episode_seconds": seconds,
        },
    )
    rows, switches, k = [], [(info["x"], info["y"], 0.0)], 0
    with torch.no_grad():
        while True:
            a = actor(torch.as_tensor(obs, dtype=torch.float32).reshape(1, -1))[0].numpy()
            obs, _, terminated, truncated, info = env.step(a)
            rows.append(
                {
                    "scenario": scenario,
                    "t": info["time"],
                    "x": info["x"],
                    "y": info["y"],
                    "yaw": info["yaw"],
                    "segment": k,
                }
            )
            if k + 1 < len(goals) and _passed(goals[k], info["x"], info["y"]):
                k += 1
                obs = env.set_goal(goals[k]["point"], goals[k]["direction"])
                switches.append((info["x"], info["y"], info["time"]))
            if terminated or truncated:
                break
    return pd.DataFrame(rows), goal_table(scenario, goals, switches)


def goal_table(scenario: str, goals: list[dict], switches: list[tuple[float, float, float]]) -> pd.DataFrame:
    """``goals.parquet``'s rows: each goal segment with where (x, y in m) and when (s) the path switched
    to it (NaN for segments never reached)."""
    return pd.DataFrame(
        [
            {
                "scenario": scenario,
                "segment": i,
                "point_x": g["point"][0],
                "point_y": g["point"][1],
                "direction": g["direction"],
                "switch_x": switches[i][0] if i < len(switches) else np.nan,
                "switch_y": switches[i][1] if i < len(switches) else np.nan,
                "switch_t": switches[i][2] if i < len(switches) else np.nan,
            }
            for i, g in enumerate(goals)
        ]
    )


def best_cell(cells_table: Path, root: Path) -> Path:
    """Directory of the cell with the highest final average reward in a cells table."""
    cells = pd.read_parquet(cells_table)
    if cells.empty:
        raise ValueError(f"{cells_table} has no cells")
    best = cells.sort_values(["final_average_reward", "observations", "replicant"], ascending=[False, True, True]).iloc[
        0
    ]
    return cell_in(root, best["observations"], int(best["replicant"]))


def add_arguments(p: argparse.ArgumentParser) -> None:
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--cell", type=Path, help="trained cell directory (agent.pt)")
    src.add_argument(
        "--best-of",
        type=Path,
        metavar="CELLS.parquet",
        help="use the best cell (highest final average reward) of this cells table",
    )
    p.add_argument("--root", type=Path, help="cells directory for --best-of")
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.add_argument("--seconds", type=float, default=60.0, help="length of each scenario (s)")


def run(args: argparse.Namespace) -> int:
    import torch

    from hexpipe.rl.agent import load_actor

    torch.set_num_threads(1)
    if args.seconds <= 0:
        raise ValueError(f"--seconds must be > 0, got {args.seconds}")
    if args.best_of is not None:
        if args.root is None:
            raise ValueError("--best-of needs --root (the cells directory)")
        args.cell = best_cell(args.best_of, args.root)
    agent = args.cell / L.CELL_AGENT
    if not agent.is_file():
        raise FileNotFoundError(f"no trained agent at {agent}")
    import_dependencies(DEPENDENCIES)
    actor, meta = load_actor(agent)
    paths, goals = [], []
    for name, gl in (("alternating", alternating_goals()), ("sweep", sweep_goals())):
        p, g = follow(actor, meta, gl, args.seconds, name)
        paths.append(p)
        goals.append(g)
    atomic.write_parquet(pd.concat(paths, ignore_index=True), args.out / "follow.parquet")
    atomic.write_parquet(pd.concat(goals, ignore_index=True), args.out / "goals.parquet")
    atomic.write_json(
        {"cell": str(args.cell), "observations": meta.get("observations", ""), "seconds": args.seconds},
        args.out / "follow.json",
    )
    print(f"hexpipe follow: {args.cell} -> {args.out}")
    return 0
