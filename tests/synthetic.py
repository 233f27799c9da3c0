"""A small synthetic ``results/<preset>`` tree for the figure and report tests (no training needed).

:func:`build_results` writes it in the formats the pipeline produces: the design, cells/curves/paths
tables from a known reward model (body tilt C helps most, B·C and A·E interact), the real analysis
(:func:`hexpipe.doe.analysis.analyze`) and validation on them, a kinematic path-following run, a cell.json
and Snakemake benchmark files. ``tests/conftest.py`` builds it once per session (fixture ``results``).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from hexpipe import atomic
from hexpipe.config import load_config
from hexpipe.doe.analysis import analyze, write_outputs
from hexpipe.doe.budgets import analyze_budgets, write_tables
from hexpipe.doe.design import design_from_config
from hexpipe.doe.validation import validation_table
from hexpipe.rl.evaluate import path_success
from hexpipe.rl.follow import _passed, alternating_goals, goal_table, sweep_goals

REPLICANTS = 3
EPISODES = 40
PATH_POINTS = 61
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _reward(levels: dict[str, int], rng: np.random.Generator) -> float:
    A, B, C, D, E, F, G = (levels[f] for f in "ABCDEFG")
    y = -2500 + 1800 * C + 600 * B - 500 * B * C + 400 * A * E - 250 * F + 120 * A + rng.normal(0, 300)
    if rng.random() < 0.12:  # an occasional failed learning run: the long left tail
        y -= rng.uniform(2000, 5000)
    return float(y)


def _cell_tables(obs: str, rep: int, y: float, rng: np.random.Generator, tp: dict, window: int):
    ep = np.arange(EPISODES)
    ret = y * (1 - np.exp(-ep / 8)) + rng.normal(0, 150, EPISODES) - 300 * np.exp(-ep / 8)
    ret[-window:] += y - ret[-window:].mean()  # the cell's response is the mean of its last window's returns
    run_avg = pd.Series(ret).rolling(window, min_periods=1).mean().to_numpy()
    curve = pd.DataFrame(
        {
            "observations": obs,
            "replicant": rep,
            "episode": ep,
            "return": ret,
            "reward_forward": ret * 0.5,
            "reward_tilt": -1.0,
            "reward_offset": -2.0,
            "reward_height": -0.5,
            "reward_alive": 40.0,
            "steps": 80,
            "terminated": False,
            "running_average": run_avg,
            "wall_seconds": 0.1 * (ep + 1),
            "env_steps": 80 * (ep + 1),
        }
    )
    quality = 1 / (1 + math.exp(-(y + 1000) / 400))  # good cells converge and walk fast
    frames = []
    t = np.linspace(0, tp["seconds"], PATH_POINTS)
    for off in tp["offsets"]:
        x = (0.08 + 0.12 * quality) * t
        yy = off * np.exp(-quality * t / 4) * np.cos(0.3 * t * (1 - quality))
        ok = path_success(t, x, yy, success_x=tp["success_x"], success_band=tp["success_band"], seconds=tp["seconds"])
        frames.append(
            pd.DataFrame(
                {
                    "observations": obs,
                    "replicant": rep,
                    "offset": float(off),
                    "t": t,
                    "x": x,
                    "y": yy,
                    "yaw": 0.0,
                    "success": ok,
                    "terminated": False,
                }
            )
        )
    return curve, pd.concat(frames, ignore_index=True)


def _cells(sets: list[str], cfg: dict, seed: int):
    rng = np.random.default_rng(seed)
    tp, window = cfg["test_paths"], int(cfg["presets"][cfg["preset"]]["window"])
    rows, curves, paths = [], [], []
    for obs in sets:
        levels = {f: (1 if f in obs else -1) for f in "ABCDEFG"}
        for rep in range(REPLICANTS):
            y = _reward(levels, rng)
            c, p = _cell_tables(obs, rep, y, rng, tp, window)
            per = p.groupby("offset")["success"].first()
            rows.append(
                {
                    "observations": obs,
                    "replicant": rep,
                    "final_average_reward": y,
                    "seed": int(rng.integers(2**62)),
                    "steps": 80 * EPISODES,
                    "episodes": EPISODES,
                    "wall_seconds": float(rng.uniform(5, 9)),
                    "successes": int(per.sum()),
                    "n_paths": len(per),
                }
            )
            curves.append(c)
            paths.append(p)
    return pd.DataFrame(rows), pd.concat(curves, ignore_index=True), pd.concat(paths, ignore_index=True)


def _kinematic_follow(goals: list[dict], scenario: str, seconds: float = 40.0, dt: float = 0.1):
    """A unicycle that steers onto the current goal line; switches goals with hexpipe.rl.follow's rule."""
    x = y = yaw = 0.0
    k, rows, switches = 0, [], [(0.0, 0.0, 0.0)]
    for step in range(int(seconds / dt)):
        g = goals[k]
        (px, py), d = g["point"], g["direction"]
        off = -math.sin(d) * (x - px) + math.cos(d) * (y - py)
        target = d - math.atan(1.5 * off)
        yaw += max(-0.3, min(0.3, (target - yaw + math.pi) % (2 * math.pi) - math.pi))
        x, y = x + 0.2 * dt * math.cos(yaw), y + 0.2 * dt * math.sin(yaw)
        t = (step + 1) * dt
        rows.append({"scenario": scenario, "t": t, "x": x, "y": y, "yaw": yaw, "segment": k})
        if k + 1 < len(goals) and _passed(g, x, y):
            k += 1
            switches.append((x, y, t))
    return pd.DataFrame(rows), goal_table(scenario, goals, switches)


def build_results(root: Path, transform: str = "exp", seed: int = 7, fold: str | None = None) -> Path:
    """Write a synthetic ``results/smoke``-like directory at ``root`` (``fold``: design.fold); return it."""
    root = Path(root)
    cfg = load_config()
    if fold:
        cfg["design"]["fold"] = fold
    cfg["preset"] = "smoke"
    cfg["analysis"] = dict(cfg["analysis"], trim_worst=1, trim_min_keep=2, bootstrap_reps=200, transform=transform)
    cfg["presets"]["smoke"].pop("test_seconds", None)  # full-length (30 s) synthetic test paths
    atomic.write_text(yaml.safe_dump(cfg, sort_keys=True), root / "config.yaml")
    design = design_from_config(cfg["design"])
    table = design.table()
    atomic.write_parquet(table, root / "design/design.parquet")
    atomic.write_parquet(design.alias_table(3), root / "design/aliases.parquet")

    cells, curves, paths = _cells(list(table["observations"]), cfg, seed)
    atomic.write_parquet(cells, root / "tables/cells.parquet")
    atomic.write_parquet(curves, root / "tables/curves.parquet")
    atomic.write_parquet(paths, root / "tables/paths.parquet")

    result = analyze(cells, cfg)
    write_outputs(result, root / "analysis")
    write_tables(analyze_budgets(cells, curves, cfg), root / "analysis/budgets")
    model = result.model_document()
    # validation.mode fresh (the default, issue 25): fresh replicants of every top set, design runs included
    vcells, _, _ = _cells(list(model["top_k"]), cfg, seed + 1)
    vcells["stream"] = "validation"
    atomic.write_parquet(vcells, root / "tables/validation_cells.parquet")
    atomic.write_parquet(validation_table(cells, vcells, model, result.predictions), root / "tables/validation.parquet")

    fp, fg = zip(
        *(_kinematic_follow(g, s) for s, g in (("alternating", alternating_goals()), ("sweep", sweep_goals())))
    )
    atomic.write_parquet(pd.concat(fp, ignore_index=True), root / "follow/follow.parquet")
    atomic.write_parquet(pd.concat(fg, ignore_index=True), root / "follow/goals.parquet")

    best = cells.sort_values("final_average_reward").iloc[-1]
    cell_dir = root / "cells" / (best["observations"] or "none") / f"rep{best['replicant']}"
    atomic.write_json(
        {
            "observations": best["observations"],
            "replicant": int(best["replicant"]),
            "seed": int(best["seed"]),
            "git_commit": "0123456789abcdef0123456789abcdef01234567",
            "versions": {"python": "3.11.7", "torch": "2.13.0+cpu", "mujoco": "4.0.1"},
            "wall_seconds": 6.0,
            "final_average_reward": float(best["final_average_reward"]),
            "hyperparameters": {
                "episodes": 60,
                "episode_seconds": 15.0,
                "control_dt": 0.1,
                "minibatch": 64,
                "window": 20,
                "tau": 0.005,
                "actor_preact_penalty": 1.0,
            },
        },
        cell_dir / "cell.json",
    )
    header = "s\th:m:s\tmax_rss\tmax_vms\tmax_uss\tmax_pss\tio_in\tio_out\tmean_load\tcpu_time\n"
    for rel, s in (("analyze.tsv", 3.5), ("train/ABCD_rep0.tsv", 61.0), ("train/none_rep0.tsv", 59.0)):
        atomic.write_text(header + f"{s}\t0:01:01\t300\t900\t250\t260\t0\t1\t95\t{s}\n", root / "benchmarks" / rel)
    return root


# -- the thesis's study design and models, shared by the analysis and cost tests ------------------------
from hexpipe.doe.design import Design as _Design  # noqa: E402
from hexpipe.doe.terms import term_column  # noqa: E402

STUDY_TABLE = _Design.create(list("ABCDEFG"), {"F": "ABCD", "G": "ABDE"}).table()
# Thesis eq. 26 (= eq. 25): the reduced model on Y' = exp(Y/7500), spelled as the thesis prints it.
EQ26 = {
    "Constant": 0.82132, "A": 0.01430, "B": 0.08893, "C": 0.18580, "D": 0.00557, "E": 0.01102,
    "F": -0.02781, "G": -0.00955, "A*C": -0.00642, "A*E": 0.03372, "B*C": -0.04969, "C*E": -0.00715,
    "A*C*E": -0.03979,
}  # fmt: skip


def cells_from(y: np.ndarray) -> pd.DataFrame:
    """A cell table from a (32 runs x replicants) array of rewards, runs in standard order."""
    n_rep = y.shape[1]
    return pd.DataFrame(
        {
            "observations": np.repeat(STUDY_TABLE["observations"].to_numpy(), n_rep),
            "replicant": np.tile(np.arange(1, n_rep + 1), len(STUDY_TABLE)),
            "final_average_reward": y.ravel(),
        }
    )


def run_means(model: dict[str, float]) -> np.ndarray:
    return sum(c * term_column(STUDY_TABLE, t) for t, c in model.items())
