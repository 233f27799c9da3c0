"""Scenarios in the study (issue 17): seeds, fingerprints, the env a cell trains and is tested in, and
the comparison of scenarios."""

from __future__ import annotations

import copy
import json
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from synthetic import build_results

from hexpipe import atomic, seeding
from hexpipe.cli import main
from hexpipe.config import ConfigError, hyperparameters_from_config, load_config
from hexpipe.doe.effects import effect_changes, main_effects
from hexpipe.observations import label
from hexpipe.report.compare import compare
from hexpipe.results import ROBUSTNESS_PATHS, root
from hexpipe.rl.environment import make_env


def test_flat_keeps_its_seeds_and_fingerprints_and_other_scenarios_differ():
    assert seeding.cell_seed(1234, "C", 0) == seeding.cell_seed(1234, "C", 0, "flat")
    assert seeding.cell_seed(1234, "C", 0, "rough") not in (
        seeding.cell_seed(1234, "C", 0),
        seeding.cell_seed(1234, "C", 0, "noisy"),
    )
    cfg = load_config()
    flat = hyperparameters_from_config(cfg, observations="C", replicant=0, preset_name="demo")
    assert "scenario" not in flat.fingerprint() and "scenario_env" not in flat.fingerprint()
    rough = hyperparameters_from_config({**cfg, "scenario": "rough"}, observations="C", replicant=0, preset_name="demo")
    fp = rough.fingerprint()
    assert fp["scenario"] == "rough" and fp["scenario_env"] == cfg["scenarios"]["rough"]
    assert root("demo") == "results/demo" and root("demo", "rough") == "results/demo-rough"


def test_a_scenario_cell_trains_in_its_env_with_a_cell_seeded_terrain():
    cfg = load_config()
    hp = hyperparameters_from_config({**cfg, "scenario": "rough"}, observations="E", replicant=1, preset_name="smoke")
    kw = hp.scenario_env_kwargs()
    assert kw["terrain_rms"] == cfg["scenarios"]["rough"]["terrain_rms"]
    cell = seeding.cell_seed(hp.base_seed, "E", 1, "rough")
    assert kw["terrain_seed"] == seeding.stream_seed(cell, "terrain")
    env = make_env(hp.env_spec()).unwrapped
    assert env.terrain_heights.std() == pytest.approx(kw["terrain_rms"], rel=1e-6)
    other = hyperparameters_from_config(
        {**cfg, "scenario": "rough"}, observations="E", replicant=2, preset_name="smoke"
    )
    assert other.scenario_env_kwargs()["terrain_seed"] != kw["terrain_seed"]
    noisy = make_env(
        hyperparameters_from_config({**cfg, "scenario": "noisy"}, observations="BCD", replicant=0).env_spec()
    ).unwrapped
    assert noisy.sensor_noise["body_tilt"] == cfg["scenarios"]["noisy"]["sensor_noise"]["body_tilt"]
    with pytest.raises(ValueError, match="unknown scenario 'moon'; valid scenarios .*: flat, "):
        hyperparameters_from_config({**cfg, "scenario": "moon"}, observations="E", replicant=0)


def test_an_unknown_scenario_is_a_config_error(tmp_path):
    raw = yaml.safe_load(Path("config/design.yaml").read_text())
    raw["scenario"] = "moon"
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(raw))
    with pytest.raises(ConfigError, match="scenario 'moon'"):
        load_config(p)
    raw["scenario"], raw["scenarios"] = "flat", {"compare": {"payload_mass": 0.1}}
    p.write_text(yaml.safe_dump(raw))
    with pytest.raises(ConfigError, match="'compare' is a reserved name"):
        load_config(p)
    raw["scenario"], raw["scenarios"] = "wet", {"wet": {"friction": 0.1}}
    p.write_text(yaml.safe_dump(raw))
    with pytest.raises(ConfigError, match="friction"):
        load_config(p)


def test_a_trained_cell_is_tested_in_its_own_scenario_or_another(tmp_path):
    from hexpipe.rl.agent import load_actor
    from hexpipe.rl.evaluate import evaluate_cell
    from hexpipe.rl.train import train_cell

    cfg = load_config()
    hp = hyperparameters_from_config({**cfg, "scenario": "heading"}, observations="", replicant=0, preset_name="smoke")
    hp.episodes = 2
    train_cell(hp, tmp_path / "c", quiet=True)
    _, meta = load_actor(tmp_path / "c" / "agent.pt")
    assert meta["scenario"] == "heading" and meta["env_spec"]["scenario_env"] == {"start_heading_range": 0.5}
    tp = dict(cfg["test_paths"], seconds=1.0, offsets=[0.0, 0.5])
    own = evaluate_cell(tmp_path / "c", tp)
    flat = evaluate_cell(tmp_path / "c", tp, scenario_env={})
    # in the heading scenario the paths start at the range's ends, alternately; on the flat along the line
    start = own[own["t"] == 0].set_index("offset")["yaw"]
    assert start.loc[0.0] == pytest.approx(0.5) and start.loc[0.5] == pytest.approx(-0.5)
    assert np.allclose(flat[flat["t"] == 0]["yaw"], 0.0)
    heavy = evaluate_cell(tmp_path / "c", tp, scenario_env={"payload_mass": 0.5, "payload_offset": [0.1, 0.0, 0.0]})
    assert not np.allclose(heavy[["x", "y", "yaw"]], flat[["x", "y", "yaw"]])
    out = tmp_path / "p.parquet"
    args = ["evaluate", "--cell", str(tmp_path / "c"), "--scenario", "damaged", "--seconds", "1", "--out", str(out)]
    assert main(args) == 0 and len(pd.read_parquet(out)) > 0
    assert main([*args[:-2], "--scenario", "moon"]) == 2


def test_the_workflow_keeps_scenarios_apart(tmp_path):
    import subprocess
    import sys

    bin_ = Path(sys.executable).parent
    r = subprocess.run(
        [str(bin_ / "snakemake"), "-s", str(Path("Snakefile").resolve()), "-d", str(tmp_path),
         "--configfile", str(Path("config/design.yaml").resolve()), "-n", "--config",
         "preset=smoke", "scenario=rough", "--", "report"],
        capture_output=True, text=True,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    assert "results/smoke-rough/cells/" in r.stdout and "results/smoke/cells/" not in r.stdout
    cfg = copy.deepcopy(load_config())
    assert sorted(cfg["scenarios"]) == ["damaged", "heading", "noisy", "payload", "rough", "slope"]


def _finished_study(path: Path, scenario: str, seed: int) -> list[str]:
    """A synthetic finished study at ``path`` in ``scenario`` with its top sets' cells; returns the sets."""
    build_results(path, seed=seed)
    cfg = yaml.safe_load((path / "config.yaml").read_text())
    cfg["scenario"] = scenario
    atomic.write_text(yaml.safe_dump(cfg), path / "config.yaml")
    top = json.loads((path / "analysis/model.json").read_text())["top_k"]
    from hexpipe.doe.validation import validation_cells_of

    cells = validation_cells_of(path)  # the study's validation cells (issue 25: under validation/)
    assert {o for o, _ in cells} == {label(o) for o in top}
    for rel in cells.values():
        cell = path / rel
        cell.mkdir(parents=True, exist_ok=True)
        (cell / "cell.json").write_text("{}")
        (cell / "agent.pt").write_bytes(b"")
    return top


def test_robustness_runs_every_top_set_in_every_scenario_and_counts_its_paths(tmp_path):
    """Issue 17 items 2-3 on two synthetic finished studies. The workflow's compare target (a dry run)
    runs each one's top sets, every validation replicant, in each configured scenario: 2 studies x 3
    sets x their validation replicants x 7 scenarios. `hexpipe compare` gives the main effects (as
    computed directly), top sets, changes against the flat and, with --robustness, each set's
    successes and falls per scenario; the page has the figure and the tables; two results of one
    scenario, or a missing one, are errors."""
    import re
    import subprocess
    import sys

    flat, rough = tmp_path / "results/smoke", tmp_path / "results/smoke-rough"
    top = _finished_study(flat, "flat", seed=7)
    other = _finished_study(rough, "rough", seed=8)
    bin_ = Path(sys.executable).parent
    r = subprocess.run(
        [str(bin_ / "snakemake"), "-s", str(Path("Snakefile").resolve()), "-d", str(tmp_path),
         "--configfile", str(Path("config/design.yaml").resolve()), "-n", "--config", "preset=smoke",
         "scenario=heading", "--", "results/smoke-compare/compare.html"],
        capture_output=True, text=True, env={**os.environ, "PATH": f"{bin_}{os.pathsep}{os.environ['PATH']}"},
    )  # fmt: skip
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    jobs = set(re.findall(r"output: (results/smoke-compare/robustness/\S+)", r.stdout))
    from hexpipe.doe.validation import validation_cells_of

    n_cells = len(validation_cells_of(flat)) + len(validation_cells_of(rough))  # 3 sets x their replicants each
    assert n_cells >= 2 * 3 * 2 and len(jobs) == n_cells * 7, sorted(jobs)[:5]
    assert "rule train_cell" not in r.stdout  # finished studies are read, never retrained
    assert {p.split("/")[3] for p in jobs} == {"flat", "rough"}
    assert {p.rsplit("in-", 1)[1] for p in jobs} == {f"{s}.parquet" for s in ["flat", *load_config()["scenarios"]]}

    cmp = tmp_path / "results/smoke-compare"
    rng = np.random.default_rng(3)
    expect = {}
    for scen in ("flat", "rough"):
        for k in range(2):
            ok = rng.random(7) < 0.5
            fell = rng.random(7) < 0.3
            rows = [
                {"offset": off, "t": t, "x": 0.0, "y": 0.0, "yaw": 0.0, "success": s, "terminated": f}
                for off, s, f in zip(np.linspace(-1.5, 1.5, 7), ok, fell, strict=True)
                for t in (0.0, 0.1, 0.2)  # three poses per path: a path counts once
            ]
            rel = ROBUSTNESS_PATHS.format(trained="flat", obs=label(top[0]), rep=k, scenario=scen)
            atomic.write_parquet(pd.DataFrame(rows), cmp / rel)
            s, f = expect.get(scen, (0, 0))
            expect[scen] = (s + int(ok.sum()), f + int(fell.sum()))
    tables = compare([flat, rough], cmp / "robustness")
    eff = tables["main_effects"]
    assert set(eff["scenario"]) == {"flat", "rough"} and len(eff) == 14
    cells = pd.read_parquet(flat / "tables/cells.parquet")
    direct = main_effects(cells, list("ABCDEFG")).set_index("factor")
    got = eff[eff.scenario == "flat"].set_index("factor")
    assert np.allclose(got["effect"], direct["effect"]) and np.allclose(got["se"], direct["se"])
    c_on = cells[cells.observations.str.contains("C")]["final_average_reward"]
    c_off = cells[~cells.observations.str.contains("C")]["final_average_reward"]
    assert got.loc["C", "effect"] == pytest.approx(c_on.mean() - c_off.mean())
    assert set(tables["top_k"]["scenario"]) == {"flat", "rough"}
    assert set(tables["changes"]["scenario"]) == {"rough"} and len(tables["changes"]) == 7
    got = tables["robustness"].set_index("evaluated_in")
    assert set(got["observations"]) == {top[0]} and (got["trained_in"] == "flat").all()
    for scen, (s, f) in expect.items():
        assert (got.loc[scen, "successes"], got.loc[scen, "fell"]) == (s, f)
        assert got.loc[scen, "paths"] == 14 and got.loc[scen, "replicants"] == 2
    out = tmp_path / "cmp"
    args = ["compare", "--results", str(flat), str(rough), "--out", str(out)]
    assert main([*args, "--robustness", str(cmp / "robustness")]) == 0
    html = (out / "compare.html").read_text()
    s, f = expect["rough"]
    assert "Robustness" in html and f"{s}/14 ({f})" in html
    rob_html = html[html.index('id="robustness"') :]
    assert all(f">{label(o)}<" in rob_html for o in other) and "—" in rob_html  # rough's sets: not run
    assert "Main effects per scenario" in html and "data:image/png;base64," in html
    assert main([*args[:2], str(flat), str(flat), *args[4:]]) == 2  # one scenario twice
    assert main([*args[:2], str(flat), str(tmp_path / "none"), *args[4:]]) == 2
    assert pd.read_parquet(out / "robustness.parquet").equals(tables["robustness"])
    assert main([*args, "--robustness", str(tmp_path / "none")]) == 2
    with pytest.raises(ValueError, match="at least two"):
        compare([flat])
    model = json.loads((rough / "analysis/model.json").read_text())
    atomic.write_json({**model, "factors": model["factors"][:-1]}, rough / "analysis/model.json")
    with pytest.raises(ValueError, match="one design"):
        compare([flat, rough])


def test_effect_changes_finds_a_planted_change_and_not_a_kept_effect():
    """A main effect that grows by 6 in one scenario is found (p tiny, change 6 ± its SE); one that stays
    at 10 is not; each scenario's effect equals its difference of means (the design is balanced)."""
    from hexpipe.doe.design import design_from_config

    obs = list(design_from_config(load_config()["design"]).table()["observations"])
    rng = np.random.default_rng(11)

    def cells(b_effect: float) -> pd.DataFrame:
        rows = []
        for o in obs:
            for k in range(3):
                y = 10 / 2 * (1 if "C" in o else -1) + b_effect / 2 * (1 if "B" in o else -1) + rng.normal(0, 1)
                rows.append({"observations": o, "replicant": k, "final_average_reward": y})
        return pd.DataFrame(rows)

    base, other = cells(0.0), cells(6.0)
    got = effect_changes(base, other, list("ABCDEFG"), alpha=0.05).set_index("factor")
    assert got.loc["B", "change"] == pytest.approx(6.0, abs=4 * got.loc["B", "se"]) and got.loc["B", "p"] < 1e-6
    assert got.loc["C", "effect"] == pytest.approx(10.0, abs=0.5) and not got.loc["C", "significant"]
    raw = main_effects(other, list("ABCDEFG")).set_index("factor")
    assert np.allclose(got["effect"], raw["effect"]) and np.allclose(
        got["effect_base"], main_effects(base, list("ABCDEFG")).set_index("factor")["effect"]
    )
    assert (got["p_holm"] >= got["p"]).all() and got.loc["B", "p_holm"] < 1e-5
    assert got["significant"].sum() <= 2  # B, and at most one false alarm among the six unchanged
