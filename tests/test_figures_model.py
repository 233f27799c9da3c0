"""hexpipe.report.figures.model and .robot (issue 30): the thesis's chapter-3 figures and tables are computed
from the code that trains — change a robot parameter, a reward weight or a network width and they change with it;
a missing renderer (OpenGL, Snakemake) gives the figure's place a message instead of failing the report."""

from __future__ import annotations

import copy
import json
import os
import re
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.text import Text

from hexpipe.config import load_config
from hexpipe.report.figures import model as M
from hexpipe.report.figures import robot as RB
from hexpipe.sim.robot import RobotParams

ROOT = Path(__file__).resolve().parents[1]
NEW = {
    "fig02_control_loop",
    "fig03_pipeline",
    "fig04_robot",
    "fig05_hip_range",
    "fig06_leg_range",
    "table_robot_parameters",
    "table04_mapping_ranges",
    "table07_reward_factors",
    "table15_factors",
    "fig19_torque_normalisation",
    "fig20_height_normalisation",
    "fig21_vertical_motion",
    "fig22_actor_network",
    "fig23_critic_network",
}


def _texts(drawn) -> list[str]:
    out = [t.get_text() for t in drawn.fig.findobj(Text) if t.get_text()]
    for ax in drawn.fig.axes:  # a table's cells, row by row (their texts are not artists' children)
        for tab in ax.tables:
            cells = tab.get_celld()
            out += [cells[k].get_text().get_text() for k in sorted(cells)]
    plt.close(drawn.fig)
    return out


def _res(**changes) -> SimpleNamespace:
    """A stand-in for Results: only the config is read. ``changes``: block -> {key: value}."""
    cfg = copy.deepcopy(load_config())
    for block, kv in changes.items():
        cfg.setdefault(block, {}).update(kv)
    return SimpleNamespace(cfg=cfg)


def _rows(texts: list[str], first: str) -> list[str]:
    """The cells following the cell ``first`` in a table figure's texts (its row)."""
    i = texts.index(first)
    return texts[i : i + 5]


# ----------------------------------------------------------------------------------------------------
# Tables
# ----------------------------------------------------------------------------------------------------


def test_table4_is_the_env_action_mapping(monkeypatch):
    from hexpipe.sim import cpg

    t = _texts(M.fig_mapping_ranges(None))
    assert _rows(t, "k0")[2:4] == ["+0", "+0.3"] and _rows(t, "b2")[2:4] == ["-0.1", "+0.1"]
    # a different mapping (the env's actions_to_params) gives a different table
    monkeypatch.setattr(cpg, "actions_to_params", lambda a: np.tile(0.5 * np.asarray(a)[:5], (6, 1)))
    assert _rows(_texts(M.fig_mapping_ranges(None)), "k0")[2:4] == ["-0.5", "+0.5"]


def test_table7_follows_the_config_reward():
    base = M.fig_reward_factors(_res())
    t = _texts(base)
    assert _rows(t, "C1")[3] == "50" and _rows(t, "C5")[3] == "1000"
    changed = M.fig_reward_factors(_res(reward={"weights": [7, 5, 50, 50, 1000], "h_ref": 0.12}))
    t2 = _texts(changed)
    assert _rows(t2, "C1")[3] == "7" and _rows(t2, "h_ref")[3] == "0.12"
    assert changed.caption != base.caption


def test_table15_is_the_env_observation_structure():
    d = M.fig_factors(None)
    t = _texts(d)
    # thesis Table 15 / SPEC §4: 73 always-on signals; A 18, B 3, C 4, D 3, E 1, F 6, G 12
    assert "120 signals, 73 always on and 47" in d.caption
    sizes = {row[0]: int(row[2]) for row in (_rows(t, c) for c in "ABCDEFG")}
    assert sizes == {"A": 18, "B": 3, "C": 4, "D": 3, "E": 1, "F": 6, "G": 12}
    assert "/ 3.71 N·m, saturated" in t and "/ 0.2097 m, saturated" in t and "tanh(Δy / 2 m)" in t


def test_robot_table_and_plots_follow_the_parameter_set():
    base, longer = RobotParams(), RobotParams(femur=0.15, tibia=0.25)
    t0, t1 = _texts(RB.fig_robot_parameters(None)), _texts(RB.fig_robot_parameters(None, robot=longer))
    assert _rows(t0, "femur")[1] == "0.12" and _rows(t1, "femur")[1] == "0.15"
    assert _rows(t1, "(model) leg length")[1] == "445 mm"
    # Fig. 20: longer legs stand the body higher; Fig. 19: longer legs, a longer moment arm
    h0, h1 = RB.fig_height_normalisation(None, base), RB.fig_height_normalisation(None, longer)
    top = [float(x) for x in re.findall(r"–(\d+\.\d) mm", h0.caption + " " + h1.caption)[:2]]
    assert top[1] > top[0] + 20
    a0, a1 = RB.fig_torque_normalisation(None, base), RB.fig_torque_normalisation(None, longer)
    arm = [float(re.search(r"moment arm is (\d+\.\d) mm", d.caption).group(1)) for d in (a0, a1)]
    assert arm[1] > arm[0] + 25
    for d in (h0, h1, a0, a1):
        plt.close(d.fig)


def test_fig19_moment_arm_is_forward_kinematics():
    """The sweep's moment arm at the nominal pose is the planar geometry's knee-to-tip reach."""
    p = RobotParams()
    knees, ankles, arm_k, arm_a, depth = RB._leg_sweep(p, n=5)
    i, j = 2, 2  # the middle of the sweep: the nominal pose
    k, a = p.nominal_knee, p.nominal_knee + p.nominal_ankle
    assert arm_k[j, i] == pytest.approx(p.femur * np.cos(k) + p.tibia * np.cos(a), abs=1e-9)
    assert arm_a[j, i] == pytest.approx(p.tibia * np.cos(a), abs=1e-9)
    assert depth[j, i] == pytest.approx(p.nominal_tip()[1], abs=1e-9)


def test_hip_range_follows_the_joint_range():
    wide = RobotParams(joint_range=(0.6, 0.5, 0.275))
    d0, d1 = RB.fig_hip_range(None), RB.fig_hip_range(None, robot=wide)
    span = [np.ptp(d.fig.axes[0].lines[0].get_xydata(), axis=0).max() for d in (d0, d1)]
    assert span[1] > 1.8 * span[0]  # the LF tip's arc, about twice as long
    assert "±0.6 rad" in d1.caption
    plt.close(d0.fig), plt.close(d1.fig)


# ----------------------------------------------------------------------------------------------------
# Networks, control loop, pipeline
# ----------------------------------------------------------------------------------------------------


def test_networks_are_traced_from_the_modules():
    t = _texts(M.fig_critic(None))
    assert "fc1: Linear 120→400" in t and "act_fc: Linear 30→300" in t and "add" in t
    narrow = M.fig_actor(_res(ddpg={"hidden": [64, 32]}))
    t = _texts(narrow)
    assert "fc1: Linear 120→64" in t and "fc2: Linear 64→32" in t and "out: Linear 32→30" in t and "tanh" in t
    assert "[64, 32]" in narrow.caption
    nodes = M.network_graph(__import__("hexpipe.rl.agent", fromlist=["Critic"]).Critic(10, 3, (8, 6)))
    add = next(n for n in nodes if n["label"] == "add")
    assert add["inputs"] == ["fc2", "act_fc"]  # the action joins after the observation branch's second layer


def test_control_loop_numbers_come_from_the_env():
    d = M.fig_control_loop(_res(presets={"demo": {**load_config()["presets"]["demo"], "control_dt": 0.05}}))
    text = " ".join(_texts(d))
    assert "Ts = 0.05 s" in text and "20 steps per Ts" in text and "τ = 0.05 s" in text and "dt = 0.0025 s" in text


def test_rule_graph_touches_no_results_tree():
    """rule_graph runs Snakemake on a copy of the workflow, so the repository's results/ is left as it was
    (parsing writes no results since issue 29; the copy also keeps Snakemake's .snakemake/ out)."""
    before = sorted(p.relative_to(ROOT) for p in (ROOT / "results").rglob("*"))
    rules, edges = M.rule_graph()
    assert {"all", "report", "figures", "train_cell", "analyze"} <= set(rules) and ("figures", "report") in edges
    assert sorted(p.relative_to(ROOT) for p in (ROOT / "results").rglob("*")) == before


def test_pipeline_draws_a_rule_graph_or_says_why(monkeypatch):
    d = M.fig_pipeline(None, graph=(["design", "train", "report"], [("design", "train"), ("train", "report")]))
    assert "design → train → report" in d.caption and "3 rules and 2 dependencies" in d.caption
    plt.close(d.fig)

    def broken(*a, **k):
        raise RuntimeError("snakemake --rulegraph failed: no Snakefile")

    monkeypatch.setattr(M, "rule_graph", broken)
    d = M.fig_pipeline(None)
    assert d.title.endswith("not drawn") and "no Snakefile" in d.caption
    plt.close(d.fig)


# ----------------------------------------------------------------------------------------------------
# Rendering
# ----------------------------------------------------------------------------------------------------


def test_a_missing_renderer_gives_the_message_in_place():
    def no_gl(*a, **k):
        raise RuntimeError("MuJoCo offscreen rendering (MUJOCO_GL=none) failed: no OpenGL")

    d = RB.fig_robot(None, renderer=no_gl)
    assert d.title.endswith("not drawn") and "no OpenGL" in d.caption
    assert "not drawn: renderer unavailable" in _texts(d)


def test_rendering_with_mujoco_gl_disabled_says_why():
    """With MuJoCo's OpenGL switched off (as on a machine without EGL), Fig. 4 still returns, with the reason."""
    code = "from hexpipe.report.figures import robot as RB; d = RB.fig_robot(None); print(d.title); print(d.caption)"
    env = {**os.environ, "MUJOCO_GL": "disable", "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "not drawn" in out.stdout and "MUJOCO_GL=disable" in out.stdout


def test_smoke_figures_and_report_contain_them(results):
    manifest = {m["id"]: m for m in json.loads((results / "figures" / "figures.json").read_text())}
    assert NEW <= set(manifest)
    assert manifest["table15_factors"]["section"] == "design" and manifest["fig22_actor_network"]["section"] == "cpg"
    for i in NEW:
        number = re.findall(r"\d+", manifest[i]["thesis"])[-1]
        assert re.search(rf"thesis .*\b{number}\)", manifest[i]["title"]), i  # "(thesis Fig. 19)", "(... Table 3)"
    try:  # where MuJoCo can render offscreen (EGL here), Fig. 4 is the renders, not the message
        RB.offscreen_renderer(RB._standing(RobotParams())[0], 48, 64).close()
        assert not manifest["fig04_robot"]["title"].endswith("not drawn")
    except RuntimeError:
        assert manifest["fig04_robot"]["title"].endswith("not drawn")
    from hexpipe.cli import main

    out = results / "report_model.html"
    assert main(["report", "--results", str(results), "--out", str(out)]) == 0
    html = out.read_text()
    design = html[html.index('id="design"') : html.index('id="experiment"')]
    assert 'id="fig-table15_factors"' in design
    order = [html.index(f'id="fig-{i}"') for i in ("fig02_control_loop", "fig04_robot", "fig07_joint_filter",
                                                    "table04_mapping_ranges", "fig19_torque_normalisation",
                                                    "fig23_critic_network", "fig24_start_offsets")]  # fmt: skip
    assert order == sorted(order), "the cpg section follows the thesis's order"
