"""hexpipe.figures on a small synthetic results directory (no training needed).

:func:`build_results` writes a complete ``results/<preset>`` tree in the formats the pipeline produces:
the design, cells/curves/paths tables from a known reward model (body tilt C helps most, B·C and A·E
interact), the real analysis (:func:`hexpipe.analysis.analyze`) and validation on them, a kinematic
path-following run, a cell.json and Snakemake benchmark files. ``tests/test_report.py`` reuses it.
"""

from __future__ import annotations

import json
import math
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from hexpipe import io
from hexpipe.analysis import analyze, write_outputs
from hexpipe.cli import main
from hexpipe.config import load_config
from hexpipe.design import design_from_config
from hexpipe.evaluate import path_success
from hexpipe.follow import _passed, alternating_goals, sweep_goals
from hexpipe.validation import validation_table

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
    run_avg = pd.Series(ret).rolling(window, min_periods=1).mean().to_numpy().copy()
    run_avg[-1] = y  # the cell's response is the last running average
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
    tp, window = cfg["test_paths"], 10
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
    """A unicycle that steers onto the current goal line; switches goals with hexpipe.follow's rule."""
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
    goal_rows = [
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
    return pd.DataFrame(rows), pd.DataFrame(goal_rows)


def build_results(root: Path, transform: str = "exp", seed: int = 7) -> Path:
    """Write a synthetic ``results/smoke``-like directory at ``root``; return it."""
    root = Path(root)
    cfg = load_config()
    cfg["preset"] = "smoke"
    cfg["analysis"] = dict(cfg["analysis"], trim_worst=1, trim_min_keep=2, bootstrap_reps=200, transform=transform)
    cfg["presets"]["smoke"].pop("test_seconds", None)  # full-length (30 s) synthetic test paths
    io.write_text(yaml.safe_dump(cfg, sort_keys=True), root / "config.yaml")
    design = design_from_config(cfg["design"])
    table = design.table()
    io.write_parquet(table, root / "design/design.parquet")
    io.write_parquet(design.alias_table(3), root / "design/aliases.parquet")

    cells, curves, paths = _cells(list(table["observations"]), cfg, seed)
    io.write_parquet(cells, root / "tables/cells.parquet")
    io.write_parquet(curves, root / "tables/curves.parquet")
    io.write_parquet(paths, root / "tables/paths.parquet")

    result = analyze(cells, cfg)
    write_outputs(result, root / "analysis")
    model = result.model_document()
    new_sets = [o for o in model["top_k"] if o not in set(table["observations"])]
    vcells, _, _ = _cells(new_sets, cfg, seed + 1) if new_sets else (cells.iloc[:0], None, None)
    io.write_parquet(vcells, root / "tables/validation_cells.parquet")
    io.write_parquet(validation_table(cells, vcells, model, result.predictions), root / "tables/validation.parquet")

    fp, fg = zip(
        *(_kinematic_follow(g, s) for s, g in (("alternating", alternating_goals()), ("sweep", sweep_goals())))
    )
    io.write_parquet(pd.concat(fp, ignore_index=True), root / "follow/follow.parquet")
    io.write_parquet(pd.concat(fg, ignore_index=True), root / "follow/goals.parquet")

    best = cells.sort_values("final_average_reward").iloc[-1]
    cell_dir = root / "cells" / (best["observations"] or "none") / f"rep{best['replicant']}"
    io.write_json(
        {
            "observations": best["observations"],
            "replicant": int(best["replicant"]),
            "seed": int(best["seed"]),
            "git_commit": "0123456789abcdef0123456789abcdef01234567",
            "versions": {"python": "3.11.7", "torch": "2.13.0+cpu", "mujoco": "4.0.1"},
            "wall_seconds": 6.0,
            "final_average_reward": float(best["final_average_reward"]),
            "hyperparameters": {"episodes": 60, "episode_seconds": 15.0, "control_dt": 0.1, "minibatch": 64,
                                "window": 20, "tau": 0.005, "actor_preact_penalty": 1.0},
        },
        cell_dir / "cell.json",
    )
    header = "s\th:m:s\tmax_rss\tmax_vms\tmax_uss\tmax_pss\tio_in\tio_out\tmean_load\tcpu_time\n"
    for rel, s in (("analyze.tsv", 3.5), ("train/ABCD_rep0.tsv", 61.0), ("train/none_rep0.tsv", 59.0)):
        io.write_text(header + f"{s}\t0:01:01\t300\t900\t250\t260\t0\t1\t95\t{s}\n", root / "benchmarks" / rel)
    return root


_BUILT: dict[str, Path] = {}


def built_results(tmp_path_factory, with_figures: bool = True) -> Path:
    """One synthetic results directory per test session, with its figures drawn (shared by both files)."""
    key = "figures" if with_figures else "bare"
    if key not in _BUILT:
        root = build_results(tmp_path_factory.mktemp("results") / "smoke")
        if with_figures:
            assert main(["figures", "--results", str(root)]) == 0
        _BUILT[key] = root
    return _BUILT[key]


@pytest.fixture(scope="session")
def results(tmp_path_factory) -> Path:
    return built_results(tmp_path_factory)


def _manifest(root: Path) -> list[dict]:
    return json.loads((root / "figures" / "figures.json").read_text())


# ----------------------------------------------------------------------------------------------------


EXPECTED = {
    "fig07_joint_filter",
    "fig08_09_hopf_omega",
    "fig10_11_hopf_mu",
    "fig12_14_hopf_beta",
    "fig15_gait_transition",
    "fig16_transition_delta10",
    "fig17_transition_delta2",
    "fig18_offset_normalisation",
    "fig24_start_offsets",
    "fig25_curve_best",
    "fig26_paths_best",
    "fig27_curve_worst",
    "fig28_paths_worst",
    "fig29_run_curves",
    "fig30_run_paths",
    "fig35_run_curves_spread",
    "appB_curves",
    "appB_paths",
    "fig31_reward_histogram",
    "fig32_main_effects",
    "stages_r2",
    "scale_search",
    "residuals_all_replicants",
    "residuals_best_k",
    "residuals_transformed",
    "residuals_reduced",
    "residuals_iqm_reduced",
    "fig46_interactions",
    "predictions_top",
    "validation_ranking",
    "fig47_success_area",
    "fig48_reward_vs_success",
    "iqm_vs_trimmed_mean",
    "fig49_follow_alternating",
    "fig50_follow_sweep",
}


def test_every_figure_is_drawn_and_valid(results):
    from PIL import Image

    manifest = _manifest(results)
    ids = [m["id"] for m in manifest]
    assert len(ids) == len(set(ids)), "duplicate figure ids"
    assert EXPECTED <= set(ids), f"missing: {sorted(EXPECTED - set(ids))}"
    for m in manifest:
        assert set(m) >= {"id", "title", "caption", "png", "svg", "section"}
        assert m["section"] in __import__("hexpipe.figures").figures.SECTIONS
        assert len(m["title"]) > 10 and len(m["caption"]) > 60, m["id"]
        png, svg = results / "figures" / m["png"], results / "figures" / m["svg"]
        data = png.read_bytes()
        assert data[:8] == PNG_MAGIC, m["png"]
        with Image.open(png) as im:
            im.verify()
        with Image.open(png) as im:
            w, h = im.size
            assert w > 300 and h > 200, (m["id"], im.size)
            # not blank: a figure has many distinct colours and its pixels are not all white
            arr = np.asarray(im.convert("L"))
            assert arr.std() > 5 and (arr < 200).mean() > 0.005, m["id"]
        root = ET.parse(svg).getroot()
        assert root.tag.endswith("svg"), m["svg"]
        assert any(el.tag.endswith("path") for el in root.iter()), m["svg"]
    # the residual plots exist only for stages with residual degrees of freedom (iqm_full is saturated)
    assert "residuals_iqm_full" not in ids


def test_captions_are_computed_from_the_data(results):
    manifest = {m["id"]: m for m in _manifest(results)}
    cells = pd.read_parquet(results / "tables/cells.parquet")
    best = cells.sort_values("final_average_reward").iloc[-1]
    cap = manifest["fig25_curve_best"]["caption"]
    assert f"{best['final_average_reward']:.1f}" in cap and f"replicant {best['replicant']}" in cap
    # the synthetic reward model makes body tilt C the largest main effect
    assert "Largest effect: C (body tilt)" in manifest["fig32_main_effects"]["caption"]
    model = json.loads((results / "analysis/model.json").read_text())
    inter = [t for t in model["terms"] if len(t) == 2]
    assert inter and all(t in manifest["fig46_interactions"]["caption"] for t in inter)
    assert "Figures 42–45" == manifest["residuals_reduced"]["thesis"]
    assert "run for 30 s" in manifest["fig26_paths_best"]["caption"]


def test_test_path_length_follows_the_preset(results):
    from hexpipe.figures import Results

    cfg = load_config(results / "config.yaml")
    assert Results(results, cfg).test_paths["seconds"] == cfg["test_paths"]["seconds"]
    cfg["presets"]["smoke"]["test_seconds"] = 5.0
    assert Results(results, cfg).test_paths["seconds"] == 5.0


def test_main_effects_table_matches_direct_computation(results):
    from hexpipe.figures import load_results, main_effects_table

    res = load_results(results)
    t = main_effects_table(res).set_index(["factor", "level"])
    c = res.cells
    on = c[c["observations"].str.contains("C")]["final_average_reward"]
    assert t.loc[("C", "on"), "mean"] == pytest.approx(on.mean())
    assert t.loc[("C", "on"), "se"] == pytest.approx(on.std(ddof=1) / math.sqrt(len(on)))
    assert t.loc[("C", "on"), "n"] + t.loc[("C", "off"), "n"] == len(c)


def test_missing_inputs_skip_figures_and_bad_paths_fail_cleanly(tmp_path, results, capsys):
    from hexpipe.figures import load_results, plan

    # a results tree without test paths, follow runs or curves, analysed with transform: none
    root = tmp_path / "r"
    shutil.copytree(
        results, root, ignore=shutil.ignore_patterns("figures", "follow", "paths.parquet", "curves.parquet")
    )
    cfg = load_config(root / "config.yaml")
    cfg["analysis"]["transform"] = "none"
    io.write_text(yaml.safe_dump(cfg), root / "config.yaml")
    shutil.rmtree(root / "analysis")
    write_outputs(analyze(pd.read_parquet(root / "tables/cells.parquet"), cfg), root / "analysis")
    res = load_results(root)
    specs, skipped = plan(res, cpg=False)
    ids = {s.id for s in specs}
    assert {"residuals_reduced", "fig46_interactions", "stages_r2", "fig48_reward_vs_success"} <= ids
    assert not ids & {
        "residuals_transformed",
        "scale_search",
        "fig26_paths_best",
        "fig25_curve_best",
        "appB_curves",
        "fig49_follow_alternating",
        "fig07_joint_filter",
    }
    assert any(line.startswith("scale_search:") for line in skipped)
    # the figures that depend on the transformation still draw without one
    for spec in specs:
        if spec.id in ("residuals_reduced", "fig46_interactions", "stages_r2", "predictions_top"):
            drawn = spec.draw(res, *spec.args, **spec.kwargs)
            assert "exp(" not in drawn.caption
            __import__("matplotlib.pyplot").pyplot.close(drawn.fig)

    # user errors: exit 2, one line, nothing written
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["figures", "--results", str(tmp_path / "nope")]) == 2
    assert main(["figures", "--results", str(empty)]) == 2  # no config.yaml
    shutil.copy(root / "config.yaml", empty / "config.yaml")
    assert main(["figures", "--results", str(empty)]) == 2  # no design/cells/model
    err = capsys.readouterr().err
    assert "not found" in err and "Traceback" not in err
    assert not (empty / "figures").exists()
