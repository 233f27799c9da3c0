"""The thesis's chapter-3 figures and tables (issue 30), drawn from the code that trains: the robot's
parameter set and compiled model, the env's action mapping, reward and observation normalisation, the
actor and critic modules, the control loop's numbers and the workflow's rule graph.

Registered in :data:`hexpipe.report.figures.base.REGISTRY` like every other figure. Nothing here is typed
in: every number is read from the dataclasses, module constants, the compiled MuJoCo model or a short
simulation. A figure that needs an
optional renderer (MuJoCo's offscreen OpenGL, Snakemake) says in its own place why it could not be drawn.
"""

from __future__ import annotations

import ast
import inspect
import math
import os
from typing import Any

import numpy as np

from hexpipe.config import ROOT, hyperparameters_from_config, load_config
from hexpipe.report.figures.base import BLUE, GREEN, GREY, ORANGE, RED, Drawn, figure, plt

# ----------------------------------------------------------------------------------------------------
# Shared helpers
# ----------------------------------------------------------------------------------------------------


def _cfg(res) -> dict[str, Any]:
    if res is not None:
        return res.cfg

    return load_config()


def training_hyperparameters(res, observations: str | None = None):
    """The Hyperparameters a cell of ``res``'s config trains with (the full observation set by default)."""
    cfg = _cfg(res)
    letters = "".join(cfg["design"]["factors"])
    return hyperparameters_from_config(
        cfg, observations=letters if observations is None else observations, replicant=0, preset_name=cfg.get("preset")
    )


def training_env(hp):
    """The env exactly as training builds it (hexpipe.rl.environment.make_env of its spec), unwrapped."""
    from hexpipe.rl.environment import make_env

    return make_env(hp.env_spec()).unwrapped


def _table_figure(rows: list[list[str]], header: list[str], widths: list[float] | None = None, width: float = 10.0):
    """A matplotlib figure holding one table (text cells; header row shaded)."""
    fig, ax = plt.subplots(figsize=(width, 0.3 * (len(rows) + 1) + 0.5))
    ax.axis("off")
    tab = ax.table(cellText=rows, colLabels=header, colWidths=widths, loc="center", cellLoc="left")
    tab.auto_set_font_size(False)
    tab.set_fontsize(8)
    tab.scale(1, 1.3)
    for (r, _), cell in tab.get_celld().items():
        if r == 0:
            cell.set_facecolor("#dfe7f1")
            cell.set_text_props(weight="bold")
    fig.tight_layout()
    return fig


def _unavailable(title: str, why: str) -> Drawn:
    """The figure's place when its renderer is missing: a panel that says why, so the report still builds."""
    fig, ax = plt.subplots(figsize=(8, 3))
    ax.axis("off")
    ax.add_patch(plt.Rectangle((0.02, 0.05), 0.96, 0.9, transform=ax.transAxes, fill=False, ec=RED, lw=2))
    ax.text(0.5, 0.6, "not drawn: renderer unavailable", ha="center", va="center", fontsize=14, color=RED)
    ax.text(0.5, 0.35, why[:160], ha="center", va="center", fontsize=9, wrap=True)
    return Drawn(
        fig,
        title + " — not drawn",
        f"This figure could not be drawn here: {why}. The rest of the report is unaffected.",
    )


# ----------------------------------------------------------------------------------------------------
# Tables
# ----------------------------------------------------------------------------------------------------


@figure("table04_mapping_ranges", "cpg", "Table 4")
def fig_mapping_ranges(res) -> Drawn:
    """Table 4: the mapping-function parameters' ranges, from the env's action mapping (actions ±1, 0)."""
    from hexpipe.sim import cpg

    lo = cpg.actions_to_params(-np.ones(30))[0]
    hi = cpg.actions_to_params(np.ones(30))[0]
    mid = cpg.actions_to_params(np.zeros(30))[0]
    role = {
        "k0": "hip = k0 · y (oscillator y state)",
        "k1": "knee = k1 · x + b1",
        "k2": "ankle = k2 · knee + b2",
        "b1": "knee offset",
        "b2": "ankle offset",
    }
    rows = [
        [n, role.get(n, ""), f"{lo[i]:+.3g}", f"{hi[i]:+.3g}", f"{mid[i]:+.3g}"] for i, n in enumerate(cpg.PARAM_NAMES)
    ]
    fig = _table_figure(rows, ["parameter", "mapping function", "action −1", "action +1", "action 0 (nominal)"],
                        [0.1, 0.4, 0.15, 0.15, 0.2])  # fmt: skip
    caption = (
        "The range of each mapping-function parameter the agent sets, per leg, computed by passing the actions "
        "−1, +1 and 0 through the env's action mapping (hexpipe.sim.cpg.actions_to_params): "
        + "; ".join(f"{n} ∈ [{lo[i]:g}, {hi[i]:g}]" for i, n in enumerate(cpg.PARAM_NAMES))
        + ". Six legs × five parameters = 30 actions; zero is the nominal gait (thesis Table 4)."
    )
    return Drawn(fig, "Mapping function parameter ranges (thesis Table 4)", caption)


@figure("table07_reward_factors", "cpg", "Table 7")
def fig_reward_factors(res) -> Drawn:
    """Table 7: the reward's scale factors C1..C5, T_f, h_ref and form, as the training env holds them."""
    hp = training_hyperparameters(res)
    env = training_env(hp)
    rows = [
        ["C1", "forward speed", "k·C1·vx", f"{env.c1:g}"],
        ["C2", "tilt", "−k·C2·(roll² + pitch² + yaw²)", f"{env.c2:g}"],
        ["C3", "offset from the goal line", "−k·C3·|Δy|", f"{env.c3:g}"],
        ["C4", "body height", "−k·C4·|h − h_ref|", f"{env.c4:g}"],
        ["C5", "constant (alive)", "C5·Ts / T_f", f"{env.c5:g}"],
        ["T_f", "horizon of the constant term", "s", f"{env.reward_horizon:g}"],
        ["h_ref", "reference underside height", "m", f"{env.h_ref:.4g}"],
        ["Ts", "control sample time", "s", f"{env.control_dt:g}"],
        ["k", f"term weight (form {env.reward_form})", "–", f"{env.reward_k:g}"],
    ]
    fig = _table_figure(rows, ["factor", "term", "form", "value"], [0.1, 0.35, 0.4, 0.15])
    env.close()
    caption = (
        f"The reward's scale factors as the training environment of preset {hp.preset} holds them (the config's "
        f"reward: block through hexpipe.rl.hyperparameters and hexpipe.rl.train.make_env): C1..C5 = "
        f"{', '.join(f'{c:g}' for c in (env.c1, env.c2, env.c3, env.c4, env.c5))}, T_f = {env.reward_horizon:g} s "
        f"(the episode length unless set), h_ref = {env.h_ref:.4g} m, form {env.reward_form} (k = {env.reward_k:g} "
        "at this Ts). Thesis Table 7."
    )
    return Drawn(fig, "Reward function scale factors (thesis Table 7)", caption)


def normalisation_of(env) -> dict[str, str]:
    """Each observation group's normalisation, from the env's constants (its own scales where it has them)."""
    from hexpipe.sim import env as E

    jr = env.robot.joint_range
    return {
        "joint_angle": f"/ joint range ({', '.join(f'{r:g}' for r in jr)} rad)",
        "joint_velocity": f"/ {E.JOINT_VELOCITY_SCALE:g} rad/s",
        "hopf_x": f"/ steady max {env.hopf_x_scale:.3g}",
        "previous_action": "— (actions in [−1, 1])",
        "offset": f"tanh(Δy / {E.OFFSET_SCALE:g} m)",
        "joint_torque": f"/ {E.TORQUE_SCALE:g} N·m, saturated",
        "body_linear_velocity": f"/ {E.LINEAR_VELOCITY_SCALE:g} m/s, saturated",
        "body_tilt": "— (unit quaternion" + (f" × {env.tilt_scale:g})" if env.tilt_scale != 1 else ")"),
        "body_angular_velocity": f"/ {E.ANGULAR_VELOCITY_SCALE:g} rad/s, saturated",
        "body_height": f"/ {E.HEIGHT_SCALE:g} m, saturated",
        "ground_contact": "— (binary)",
        "contact_force": f"/ {E.FORCE_SCALE:g} N, saturated",
    }


@figure("table15_factors", "design", "Table 15")
def fig_factors(res) -> Drawn:
    """Table 15: the experiment's factors and the always-on signals, with sizes and normalisations."""
    from hexpipe.sim.env import FACTOR_GROUPS

    cfg = _cfg(res)
    names = dict(cfg["design"]["factors"])
    hp = training_hyperparameters(res)
    env = training_env(hp)
    letter_of = {g: c for c, (g, _) in FACTOR_GROUPS.items()}
    norm = normalisation_of(env)
    rows = []
    for group, sl in env.observation_structure.items():
        c = letter_of.get(group)
        rows.append(
            [c or "always", names.get(c, group.replace("_", " ")) if c else group.replace("_", " "),
             str(sl.stop - sl.start), f"{sl.start}–{sl.stop - 1}", norm.get(group, "?")]
        )  # fmt: skip
    fig = _table_figure(rows, ["factor", "signals", "size", "indices", "normalisation"], [0.1, 0.33, 0.08, 0.1, 0.39])
    n_fac = sum(sl.stop - sl.start for g, sl in env.observation_structure.items() if g in letter_of)
    caption = (
        f"The observation vector of the full set {hp.observations} as the env builds it "
        f"(observation_structure): {env.obs_size} signals, {env.obs_size - n_fac} always on and {n_fac} in the "
        f"{len([g for g in env.observation_structure if g in letter_of])} groups the designed experiment switches; "
        "each with its normalisation from the env's constants (thesis Table 15)."
    )
    env.close()
    return Drawn(fig, "Designed experiment factors and their signals (thesis Table 15)", caption)


def _field_docs(cls) -> dict[str, str]:
    """Attribute docstrings of a dataclass (the string literal after each field), read from its source."""
    tree = ast.parse(inspect.getsource(cls))
    body = tree.body[0].body
    out = {}
    for a, b in zip(body, body[1:]):
        if (
            isinstance(a, ast.AnnAssign)
            and isinstance(b, ast.Expr)
            and isinstance(getattr(b, "value", None), ast.Constant)
        ):
            out[a.target.id] = str(b.value.value).split("\n")[0]
    return out


def _fmt(v: Any) -> str:
    if isinstance(v, tuple):
        return "(" + ", ".join(_fmt(x) for x in v) + ")"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


@figure("table_robot_parameters", "cpg", "Section 3.4, Table 3")
def fig_robot_parameters(res, robot=None) -> Drawn:
    """The robot's physical parameters: RobotParams' fields, checked against the compiled model."""
    import dataclasses

    import mujoco

    from hexpipe.sim.robot import RobotParams, build_model

    p = robot if robot is not None else RobotParams()
    docs = _field_docs(RobotParams)
    rows = []
    for f in dataclasses.fields(p):
        v = getattr(p, f.name)
        if f.name == "corner_leg_angle":
            v_text = f"{math.degrees(v):.4g}°"
        else:
            v_text = _fmt(v)
        rows.append([f.name, v_text, docs.get(f.name, "")[:80]])
    m = build_model(p)
    total = mujoco.mj_getTotalmass(m)
    rows += [
        ["(model) total mass", f"{total:.4g} kg", "mj_getTotalmass of the compiled model"],
        ["(model) timestep", f"{m.opt.timestep:g} s", "compiled option timestep"],
        ["(model) servo kp", f"{m.actuator_gainprm[0, 0]:g} N·m/rad", "first actuator's gain"],
        ["(model) leg length", f"{p.leg_length * 1000:.4g} mm", "coxa + femur + tibia"],
        ["(model) stand height", f"{p.stand_height() * 1000:.4g} mm", "body centre, nominal pose, tips on floor"],
    ]
    fig = _table_figure(rows, ["parameter", "value", "meaning"], [0.2, 0.17, 0.63], width=11)
    caption = (
        f"Every number of the MuJoCo hexapod (hexpipe.sim.robot.RobotParams, SI units) with the compiled model's "
        f"own total mass ({total:.4g} kg, weight {total * 9.81:.4g} N), timestep and servo gain: links "
        f"{p.coxa * 1000:g} + {p.femur * 1000:g} + {p.tibia * 1000:g} mm, joint ranges ±"
        f"{', ±'.join(f'{r:g}' for r in p.joint_range)} rad, kp {p.kp:g} N·m/rad, torque limit {p.torque_limit:g} N·m, "
        f"friction {p.friction:g} (thesis §3.4, Table 3)."
    )
    return Drawn(fig, "The robot's physical parameters (thesis §3.4, Table 3)", caption)


# ----------------------------------------------------------------------------------------------------
# Normalisations (Figs. 19-21)
# ----------------------------------------------------------------------------------------------------


def _leg_sweep(robot, n: int = 41, leg: str = "LF"):
    """Sweep one leg's knee and ankle over their ranges in the model (mj_forward, body level, hip at zero).

    Returns knee and ankle grids (rad, nominal space), and per point: the horizontal distance from the knee
    and from the ankle joint axis to the tip (m), the tip's depth below the hip (m) and the joint anchors."""
    import mujoco

    from hexpipe.sim.robot import build_model

    m = build_model(robot)
    d = mujoco.MjData(m)
    jk, ja = m.joint(f"{leg}_knee"), m.joint(f"{leg}_ankle")
    tip = m.site(f"{leg}_tip").id
    kr, ar = robot.joint_range[1], robot.joint_range[2]
    knees, ankles = np.linspace(-kr, kr, n), np.linspace(-ar, ar, n)
    arm_knee = np.zeros((n, n))
    arm_ankle = np.zeros((n, n))
    depth = np.zeros((n, n))
    for i, qk in enumerate(knees):
        for j, qa in enumerate(ankles):
            d.qpos[jk.qposadr[0]], d.qpos[ja.qposadr[0]] = qk, qa
            mujoco.mj_kinematics(m, d)
            t = d.site_xpos[tip]
            arm_knee[j, i] = np.linalg.norm(t[:2] - d.xanchor[jk.id][:2])
            arm_ankle[j, i] = np.linalg.norm(t[:2] - d.xanchor[ja.id][:2])
            depth[j, i] = d.xpos[m.body("torso").id][2] - t[2]
    return knees, ankles, arm_knee, arm_ankle, depth


@figure("fig19_torque_normalisation", "cpg", "Figure 19")
def fig_torque_normalisation(res, robot=None) -> Drawn:
    """Fig. 19: the worst-case torque m·g·L over the leg's configurations, L the joint-to-tip moment arm."""
    import mujoco

    from hexpipe.sim.env import TORQUE_SCALE
    from hexpipe.sim.robot import RobotParams, build_model

    p = robot if robot is not None else RobotParams()
    weight = mujoco.mj_getTotalmass(build_model(p)) * 9.81
    knees, ankles, arm_k, arm_a, _ = _leg_sweep(p)
    tk, ta = weight * arm_k, weight * arm_a
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    cs = ax1.contourf(knees, ankles, tk, levels=14, cmap="viridis")
    fig.colorbar(cs, ax=ax1, label="m·g·L about the knee (N·m)")
    if tk.min() < TORQUE_SCALE < tk.max():
        ax1.contour(knees, ankles, tk, levels=[TORQUE_SCALE], colors="w", linewidths=2)
    j, i = np.unravel_index(np.argmax(tk), tk.shape)
    ax1.plot(knees[i], ankles[j], "r*", ms=12)
    ax1.set_xlabel("knee angle from nominal (rad)")
    ax1.set_ylabel("ankle angle from nominal (rad)")
    ax1.set_title("(a) whole weight on one leg, pivot at the knee", fontsize=10)
    for arm, lab, col in ((tk, "about the knee", BLUE), (ta, "about the ankle", ORANGE)):
        ax2.plot(knees, arm.max(axis=0), color=col, lw=2, label=f"max over the ankle range, {lab}")
    ax2.axhline(TORQUE_SCALE, color=RED, ls="--", lw=1.5, label=f"env TORQUE_SCALE = {TORQUE_SCALE:g} N·m")
    ax2.axhline(p.torque_limit, color=GREY, ls=":", lw=1.5, label=f"servo torque limit {p.torque_limit:g} N·m")
    ax2.set_xlabel("knee angle from nominal (rad)")
    ax2.set_ylabel("worst-case joint torque (N·m)")
    ax2.legend(fontsize=7, loc="lower left")
    ax2.set_title("(b) worst case per knee angle", fontsize=10)
    fig.tight_layout()
    caption = (
        f"The worst-case joint torque: the robot's whole weight ({weight:.4g} N, mj_getTotalmass × g) held by one "
        f"leg at the horizontal distance from a joint axis to its tip, with the knee and ankle swept over their "
        f"ranges in the MuJoCo model (mj_kinematics, body level). The model's largest moment arm is "
        f"{arm_k.max() * 1000:.1f} mm about the knee ({tk.max():.3g} N·m; red star) and {arm_a.max() * 1000:.1f} mm "
        f"about the ankle ({ta.max():.3g} N·m). The env divides joint torques by TORQUE_SCALE = {TORQUE_SCALE:g} N·m, "
        f"the thesis's 254.5 mm × 14.58 N (white contour where the model reaches it); the servos saturate at "
        f"{p.torque_limit:g} N·m, so the observation stays well inside ±1 (thesis Fig. 19)."
    )
    return Drawn(fig, "Joint torque normalisation from the leg's moment arm (thesis Fig. 19)", caption)


@figure("fig20_height_normalisation", "cpg", "Figure 20")
def fig_height_normalisation(res, robot=None) -> Drawn:
    """Fig. 20: the body underside's height with all tips on the floor, over the knee/ankle ranges."""
    import mujoco

    from hexpipe.sim.env import HEIGHT_SCALE, NOMINAL_UNDERSIDE_HEIGHT
    from hexpipe.sim.robot import RobotParams, build_model

    p = robot if robot is not None else RobotParams()
    knees, ankles, _, _, depth = _leg_sweep(p)
    h = depth + p.tip_radius - p.body_thickness / 2  # underside above the floor when the tip stands on it
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    cs = ax1.contourf(knees, ankles, h * 1000, levels=14, cmap="viridis")
    fig.colorbar(cs, ax=ax1, label="underside height (mm)")
    if h.min() < HEIGHT_SCALE < h.max():
        ax1.contour(knees, ankles, h, levels=[HEIGHT_SCALE], colors="w", linewidths=2)
    j, i = np.unravel_index(np.argmax(h), h.shape)
    ax1.plot(knees[i], ankles[j], "r*", ms=12, label="full extension in range")
    ax1.plot(0, 0, "wo", ms=6, label="nominal pose")
    ax1.legend(fontsize=7, loc="lower right")
    ax1.set_xlabel("knee angle from nominal (rad)")
    ax1.set_ylabel("ankle angle from nominal (rad)")
    ax1.set_title("(a) height with the tips on the floor", fontsize=10)
    # (b) side view of the leg at full extension and nominal, from the model's body positions
    m = build_model(p)
    d = mujoco.MjData(m)
    chain = [m.body(f"LF_{b}").id for b in ("coxa", "femur", "tibia")]
    for (qk, qa), col, lab in (((knees[i], ankles[j]), RED, "max height"), ((0.0, 0.0), BLUE, "nominal pose")):
        d.qpos[m.joint("LF_knee").qposadr[0]], d.qpos[m.joint("LF_ankle").qposadr[0]] = qk, qa
        mujoco.mj_kinematics(m, d)
        pts = np.array([d.xpos[b] for b in chain] + [d.site_xpos[m.site("LF_tip").id]])
        base = pts[0]
        r = np.linalg.norm(pts[:, :2] - base[:2], axis=1)
        z = pts[:, 2] - pts[-1, 2] + p.tip_radius
        ax2.plot(r * 1000, z * 1000, "-o", color=col, lw=2, label=lab)
    ax2.axhline(0, color="k", lw=1)
    ax2.axhline((HEIGHT_SCALE + p.body_thickness / 2) * 1000, color=RED, ls="--", lw=1,
                label=f"hip height for HEIGHT_SCALE = {HEIGHT_SCALE:g} m")  # fmt: skip
    ax2.set_aspect("equal")
    ax2.set_xlabel("reach from the hip (mm)")
    ax2.set_ylabel("height above the floor (mm)")
    ax2.legend(fontsize=7, loc="upper right")
    ax2.set_title("(b) the left-front leg, side view", fontsize=10)
    fig.tight_layout()
    caption = (
        f"Height of the centre of the body's underside above flat ground with all tips on the floor, as the knee "
        f"and ankle sweep their ranges in the MuJoCo model: {h.min() * 1000:.1f}–{h.max() * 1000:.1f} mm, "
        f"{h[ankles.size // 2, knees.size // 2] * 1000:.1f} mm in the nominal pose (the nominal gait's mean is "
        f"{NOMINAL_UNDERSIDE_HEIGHT * 1000:.1f} mm). The env divides the height by HEIGHT_SCALE = "
        f"{HEIGHT_SCALE * 1000:.1f} mm, the thesis's full-extension height (thesis Fig. 20)."
    )
    return Drawn(fig, "Body height normalisation under full leg extension (thesis Fig. 20)", caption)


@figure("fig21_vertical_motion", "cpg", "Figure 21")
def fig_vertical_motion(res, seconds: float = 4.0, settle: float = 1.0) -> Drawn:
    """Fig. 21: the body's vertical position, velocity and acceleration in the nominal gait."""
    from hexpipe.sim.env import LINEAR_VELOCITY_SCALE, HexapodTrajectoryEnv

    env = HexapodTrajectoryEnv("", episode_seconds=seconds)
    env.reset(seed=0, options={"start_offset": 0.0})
    a = np.zeros(30, dtype=np.float32)
    rows = []
    while True:
        _, _, term, trunc, info = env.step(a)
        rows.append(
            (info["time"], env.data.qpos[2], env.data.qvel[2], env.data.qacc[2], np.abs(env.data.qvel[:3]).max())
        )
        if term or trunc:
            break
    env.close()
    t, z, vz, az, vmax = (np.array(c) for c in zip(*rows))
    keep = t >= settle
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for ax, y, lab in zip(axes, (z, vz, az), ("position", "velocity", "acceleration")):
        yk = y[keep]
        lo, hi = yk.min(), yk.max()
        ax.plot(t[keep], (yk - lo) / (hi - lo or 1.0), color=BLUE, lw=1.2)
        ax.set_ylabel(f"{lab}\n(0–1 scaled)")
        ax.set_title(f"({'abc'[['position', 'velocity', 'acceleration'].index(lab)]}) vertical {lab}: "
                     f"{lo:.3g} … {hi:.3g} {dict(position='m', velocity='m/s', acceleration='m/s²')[lab]}",
                     fontsize=9)  # fmt: skip
    ax = axes[1].twinx()
    ax.plot(t[keep], vmax[keep] / LINEAR_VELOCITY_SCALE, color=ORANGE, lw=0.8, alpha=0.7)
    ax.axhline(1.0, color=RED, ls="--", lw=1)
    ax.set_ylabel(f"max |v| / {LINEAR_VELOCITY_SCALE:g}", color=ORANGE, fontsize=8)
    ax.set_ylim(0, 1.1)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    caption = (
        f"The body centre's vertical position, velocity and acceleration over {seconds - settle:g} s of the nominal "
        f"gait (zero action, after {settle:g} s of settling), each scaled to 0–1 as the thesis did. Position and "
        "velocity are smooth cycles; the acceleration is dominated by spikes when legs touch down, the reason the "
        f"thesis left accelerations out. Orange: the largest body velocity component over LINEAR_VELOCITY_SCALE = "
        f"{LINEAR_VELOCITY_SCALE:g} m/s (red line; peak {vmax[keep].max() / LINEAR_VELOCITY_SCALE:.2f}), the scale of "
        "observation B (thesis Fig. 21)."
    )
    return Drawn(fig, "Vertical motion of the body in the nominal gait (thesis Fig. 21)", caption)


# ----------------------------------------------------------------------------------------------------
# The networks (Figs. 22-23)
# ----------------------------------------------------------------------------------------------------


def network_graph(module) -> list[dict[str, Any]]:
    """The module's forward pass as nodes (torch.fx trace): name, label, width (None if unknown), inputs."""
    import torch.fx as fx
    from torch import nn

    gm = fx.symbolic_trace(module)
    nodes, alias = [], {}
    for n in gm.graph.nodes:
        if n.op == "get_attr":
            continue
        ins = [alias.get(str(a), str(a)) for a in n.args if isinstance(a, fx.Node) and a.op != "get_attr"]
        if n.op == "placeholder":
            label, width = f"input: {n.name}", None
        elif n.op == "output":
            label, width = "output", None
        elif n.op == "call_module":
            sub = gm.get_submodule(n.target)
            width = getattr(sub, "out_features", None)
            label = (
                f"{n.target}: {type(sub).__name__} {sub.in_features}→{sub.out_features}"
                if isinstance(sub, nn.Linear)
                else n.target
            )
        else:
            fn = getattr(n.target, "__name__", str(n.target))
            if fn == "linear":
                w = [a for a in n.args if isinstance(a, fx.Node) and a.op == "get_attr"][0]
                shape = tuple(gm.get_parameter(w.target).shape)
                width, label = shape[0], f"{w.target.rsplit('.', 1)[0]}: Linear {shape[1]}→{shape[0]}"
            else:
                width, label = None, fn
        nodes.append({"name": n.name, "label": label, "width": width, "inputs": ins, "op": n.op})
    return nodes


def _draw_graph(ax, nodes: list[dict[str, Any]], sizes: dict[str, int]) -> None:
    depth: dict[str, int] = {}
    for n in nodes:
        depth[n["name"]] = 1 + max((depth[i] for i in n["inputs"]), default=-1)
    col: dict[str, int] = {}
    per_depth: dict[int, int] = {}
    for n in nodes:  # a branch that starts at a second input keeps to its own column
        c = col[n["inputs"][0]] if n["inputs"] else per_depth.get(0, 0)
        if not n["inputs"]:
            per_depth[0] = c + 1
        col[n["name"]] = c
    pos = {n["name"]: (col[n["name"]] * 4.0, -depth[n["name"]] * 1.0) for n in nodes}
    for n in nodes:
        x, y = pos[n["name"]]
        text = n["label"] + (f" ({sizes[n['name']]})" if n["name"] in sizes else "")
        colour = {"placeholder": "#dff0d8", "output": "#f2dede", "call_module": "#d9edf7"}.get(n["op"], "#fcf8e3")
        if n["label"].split(":")[0] in ("relu", "tanh", "add"):
            colour = "#fcf8e3"
        elif "Linear" in n["label"]:
            colour = "#d9edf7"
        ax.text(x, y, text, ha="center", va="center", fontsize=8,
                bbox=dict(boxstyle="round,pad=0.4", fc=colour, ec="0.4"))  # fmt: skip
        for i in n["inputs"]:
            x0, y0 = pos[i]
            ax.annotate("", xy=(x, y + 0.22), xytext=(x0, y0 - 0.22), arrowprops=dict(arrowstyle="->", color="0.3"))
    xs = [p[0] for p in pos.values()]
    ys = [p[1] for p in pos.values()]
    ax.set_xlim(min(xs) - 3, max(xs) + 3)
    ax.set_ylim(min(ys) - 0.6, 0.6)
    ax.axis("off")


def _network_figure(res, which: str, hidden=None, observations: str | None = None) -> Drawn:
    from hexpipe.rl.agent import Actor, Critic
    from hexpipe.sim.env import observation_size

    hp = training_hyperparameters(res, observations)
    widths = tuple(int(h) for h in (hidden if hidden is not None else hp.hidden))
    obs_dim, act_dim = observation_size(hp.observations), 30
    net = (Actor if which == "actor" else Critic)(obs_dim, act_dim, widths)
    nodes = network_graph(net)
    sizes = {"obs": obs_dim, "act": act_dim}
    fig, ax = plt.subplots(figsize=(8, 0.75 * (len(nodes) + 1)))
    _draw_graph(ax, nodes, sizes)
    n_par = sum(p.numel() for p in net.parameters())
    layers = [n["label"] for n in nodes if n["width"] is not None]
    fig.tight_layout()
    if which == "actor":
        title, no = "Actor network (thesis Fig. 22)", 22
        role = "maps the observations to the 30 actions (tanh: in [−1, 1])"
    else:
        title, no = "Critic network (thesis Fig. 23)", 23
        act_in = [n["label"] for n in nodes if "act" in n["inputs"]]
        role = (
            f"scores an observation and action: the action enters at {', '.join(act_in)} and is added to the "
            "observation branch"
        )
    caption = (
        f"The {which} of hexpipe.rl.agent, traced with torch.fx for the full observation set {hp.observations} "
        f"({obs_dim} inputs) and the config's hidden widths {list(widths)}: {'; '.join(layers)}; "
        f"{n_par:,} parameters. It {role} (thesis Fig. {no})."
    )
    return Drawn(fig, title, caption)


@figure("fig22_actor_network", "cpg", "Figure 22")
def fig_actor(res, hidden=None) -> Drawn:
    """Fig. 22: the actor's layers as the module runs them."""
    return _network_figure(res, "actor", hidden)


@figure("fig23_critic_network", "cpg", "Figure 23")
def fig_critic(res, hidden=None) -> Drawn:
    """Fig. 23: the critic's layers, and where the action enters."""
    return _network_figure(res, "critic", hidden)


# ----------------------------------------------------------------------------------------------------
# The control loop (Fig. 2)
# ----------------------------------------------------------------------------------------------------


@figure("fig02_control_loop", "cpg", "Figure 2")
def fig_control_loop(res) -> Drawn:
    """Fig. 2: agent -> action mapping -> CPG + mapping functions -> servo filter -> physics, with the numbers
    of the training env (Ts, physics dt, filter tau, sizes)."""
    from hexpipe.sim import cpg

    hp = training_hyperparameters(res)
    env = training_env(hp)
    dt = float(env.model.opt.timestep)
    tau = -dt / math.log(1.0 - env._filter.gain)  # the env's own filter, back from its gain
    ts, sub, n_obs = env.control_dt, env.substeps, env.obs_size
    osc = env.cpg.p
    env.close()
    blocks = [
        ("DDPG actor", f"{n_obs} observations → 30 actions\nonce per Ts = {ts:g} s", "#dff0d8"),
        ("action mapping", f"[−1, 1] → {', '.join(cpg.PARAM_NAMES)}\nper leg (Table 4)", "#d9edf7"),
        ("Hopf CPG", f"6 oscillators, f = {osc.frequency:g} Hz\nintegrated at dt = {dt:g} s", "#d9edf7"),
        ("mapping functions", "hip = k0·y, knee = k1·x + b1\nankle = k2·knee + b2 → 18 commands", "#d9edf7"),
        ("servo filter", f"2 × first order, τ = {tau:.3g} s\nat the physics rate", "#fcf8e3"),
        ("MuJoCo physics", f"dt = {dt:g} s, {sub} steps per Ts\nposition servos, tips on the floor", "#f2dede"),
    ]
    fig, ax = plt.subplots(figsize=(11, 5))
    ax.axis("off")
    # two rows, read as a loop: agent -> mapping -> CPG, then down and back: functions -> filter -> physics
    xy = [(0.17, 0.78), (0.5, 0.78), (0.83, 0.78), (0.83, 0.38), (0.5, 0.38), (0.17, 0.38)]
    for (x, y), (name, text, colour) in zip(xy, blocks):
        ax.text(x, y, f"{name}\n{text}", ha="center", va="center", fontsize=8.5, transform=ax.transAxes,
                bbox=dict(boxstyle="round,pad=0.5", fc=colour, ec="0.3"))  # fmt: skip
    arrow = dict(arrowstyle="->", color="0.2", lw=1.5)
    for (x0, y0), (x1, y1) in zip(xy, xy[1:]):
        if y0 == y1:
            d = 0.14 if x1 > x0 else -0.14
            ax.annotate("", xy=(x1 - d, y1), xytext=(x0 + d, y0), xycoords="axes fraction", arrowprops=arrow)
        else:
            ax.annotate("", xy=(x1, y1 + 0.1), xytext=(x0, y0 - 0.1), xycoords="axes fraction", arrowprops=arrow)
    green = dict(arrowstyle="->", color=GREEN, lw=1.8)
    ax.annotate("", xy=(0.17, 0.68), xytext=(0.17, 0.48), xycoords="axes fraction", arrowprops=green)
    ax.text(0.03, 0.58, f"observations ({n_obs}, normalised;\nTable 15) and reward,\nevery Ts = {ts:g} s",
            ha="left", va="center", color=GREEN, fontsize=8, transform=ax.transAxes)  # fmt: skip
    ax.text(0.5, 0.1, f"{sub} physics steps of {dt:g} s per control step", ha="center", fontsize=9, color=GREY,
            transform=ax.transAxes)  # fmt: skip
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    caption = (
        f"The control loop of the training env (preset {hp.preset}): every Ts = {ts:g} s the actor turns the "
        f"{n_obs} observations into 30 actions, which set the mapping parameters; between actions the Hopf "
        f"oscillators and the mapping functions give the 18 joint commands at the physics step dt = {dt:g} s "
        f"({sub} per Ts), smoothed by two first-order filters (τ = {tau:.3g} s) before MuJoCo's position servos "
        "(thesis Fig. 2). All numbers are read from the env training builds."
    )
    return Drawn(fig, "Hexapod control loop (thesis Fig. 2)", caption)


# ----------------------------------------------------------------------------------------------------
# The pipeline (Fig. 3)
# ----------------------------------------------------------------------------------------------------


def rule_graph(timeout: float = 120.0) -> tuple[list[str], list[tuple[str, str]]]:
    """The workflow's rules and dependencies (``snakemake --rulegraph`` of target ``all``, parsed).

    Snakemake runs on a copy of the Snakefile, workflow/ and config/ in a temporary directory. Parsing the
    workflow writes no results (issue 29: the effective config is a job's output), but Snakemake keeps its
    own state (.snakemake/) where it runs, which stays out of the repository this way."""
    import re
    import shutil
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    root = ROOT  # the repository (hexpipe.config)
    if not (root / "Snakefile").is_file():
        raise RuntimeError(f"no Snakefile at {root}")
    with tempfile.TemporaryDirectory(prefix="hexpipe-rulegraph-") as tmp:
        shutil.copy2(root / "Snakefile", tmp)
        for sub in ("workflow", "config"):
            shutil.copytree(root / sub, Path(tmp) / sub)
        out = subprocess.run(
            [sys.executable, "-m", "snakemake", "--rulegraph", "-n", "--nolock", "--quiet", "all"],
            cwd=tmp, capture_output=True, text=True, timeout=timeout, check=False,
        )  # fmt: skip
    labels = dict(re.findall(r'^\s*(\d+)\[label = "([^"]+)"', out.stdout, re.M))
    edges = [(labels[a], labels[b]) for a, b in re.findall(r"^\s*(\d+) -> (\d+)", out.stdout, re.M)]
    if out.returncode != 0 or not labels:
        raise RuntimeError(f"snakemake --rulegraph failed: {(out.stderr or out.stdout).strip()[-200:]}")
    return list(labels.values()), edges


@figure("fig03_pipeline", "cpg", "Figure 3")
def fig_pipeline(res, graph=None) -> Drawn:
    """Fig. 3: the workflow's rule graph (snakemake --rulegraph), laid out in dependency layers."""
    title = "The pipeline's rule graph (thesis Fig. 3)"
    try:
        rules, edges = graph if graph is not None else rule_graph()
    except Exception as e:  # snakemake missing or failing: say so in the figure's place
        return _unavailable(title, f"{type(e).__name__}: {e}")
    deps = {r: [a for a, b in edges if b == r] for r in rules}
    level: dict[str, int] = {}

    def depth(r: str, seen=()) -> int:
        if r not in level:
            level[r] = 1 + max((depth(a, seen + (r,)) for a in deps[r] if a not in seen), default=-1)
        return level[r]

    for r in rules:
        depth(r)
    layers: dict[int, list[str]] = {}
    for r in rules:
        layers.setdefault(level[r], []).append(r)
    pos = {}
    for lv, rs in layers.items():
        for k, r in enumerate(sorted(rs)):
            pos[r] = (lv, (k - (len(rs) - 1) / 2))
    fig, ax = plt.subplots(figsize=(max(8, 1.9 * len(layers)), max(3.5, 0.8 * max(len(v) for v in layers.values()))))
    for a, b in edges:
        (x0, y0), (x1, y1) = pos[a], pos[b]
        ax.annotate("", xy=(x1 - 0.3, y1), xytext=(x0 + 0.3, y0), arrowprops=dict(arrowstyle="->", color="0.5"))
    for r, (x, y) in pos.items():
        ax.text(
            x, y, r, ha="center", va="center", fontsize=8, bbox=dict(boxstyle="round,pad=0.35", fc="#d9edf7", ec="0.4")
        )
    ax.set_xlim(-0.6, max(layers) + 0.6)
    ax.set_ylim(min(p[1] for p in pos.values()) - 0.6, max(p[1] for p in pos.values()) + 0.6)
    ax.axis("off")
    fig.tight_layout()
    caption = (
        f"The Snakemake workflow's {len(rules)} rules and {len(edges)} dependencies for target all, from "
        "snakemake --rulegraph (parsed in Python, laid out by dependency depth, left to right): "
        f"{' → '.join(' / '.join(sorted(layers[k])) for k in sorted(layers))} (the thesis's Fig. 3 is its Simulink "
        "block diagram; this is hexpipe's pipeline)."
    )
    return Drawn(fig, title, caption)


# ----------------------------------------------------------------------------------------------------
# The robot (Figs. 4-6): offscreen renders, range of motion from the model
# ----------------------------------------------------------------------------------------------------


def offscreen_renderer(model, height: int, width: int):
    """A ``mujoco.Renderer`` (headless: ``import hexpipe`` sets MUJOCO_GL=egl unless the user chose a backend,
    before MuJoCo is first imported). Raises RuntimeError with the reason when no OpenGL context can be made;
    the figures then draw that reason in their place."""
    import mujoco

    try:
        return mujoco.Renderer(model, height, width)
    except Exception as e:  # no EGL/OSMesa/display: the caller draws the reason instead
        raise RuntimeError(
            f"MuJoCo offscreen rendering (MUJOCO_GL={os.environ.get('MUJOCO_GL', 'unset')}) failed: {e}"
        ) from e


def _standing(robot):
    import mujoco

    from hexpipe.sim.robot import build_model

    m = build_model(robot)
    d = mujoco.MjData(m)
    d.qpos[2] = robot.stand_height()
    mujoco.mj_forward(m, d)
    return m, d


def _camera(lookat, distance: float, azimuth: float, elevation: float):
    import mujoco

    cam = mujoco.MjvCamera()
    cam.lookat[:] = lookat
    cam.distance, cam.azimuth, cam.elevation = distance, azimuth, elevation
    return cam


@figure("fig04_robot", "cpg", "Figure 4")
def fig_robot(res, robot=None, renderer=offscreen_renderer) -> Drawn:
    """Fig. 4: the model rendered offscreen from fixed cameras (perspective and top), and the top view with
    every hip at its limits and the nominal pose, blended (each hip's range of motion, thesis Fig. 5)."""
    import mujoco

    from hexpipe.sim.robot import LEG_NAMES, RobotParams

    p = robot if robot is not None else RobotParams()
    title = "The simulated hexapod (thesis Fig. 4)"
    m, d = _standing(p)
    try:
        r = renderer(m, 480, 640)
    except RuntimeError as e:
        return _unavailable(title, str(e))
    views = (("perspective", 0.9, 135.0, -25.0), ("top", 0.75, 90.0, -90.0))
    images = []
    for _, dist, az, el in views:
        r.update_scene(d, camera=_camera(d.qpos[:3], dist, az, el))
        images.append(r.render().astype(float))
    hips = [m.joint(f"{leg}_hip").qposadr[0] for leg in LEG_NAMES]
    swept = []
    for q in (-p.joint_range[0], 0.0, p.joint_range[0]):  # every hip at -range, nominal, +range
        d.qpos[hips] = q
        mujoco.mj_forward(m, d)
        r.update_scene(d, camera=_camera(d.qpos[:3], *views[1][1:]))
        swept.append(r.render().astype(float))
    r.close()
    images.append(np.mean(swept, axis=0))
    names = [f"(a) {views[0][0]} view", f"(b) {views[1][0]} view", f"(c) hips swept ±{p.joint_range[0]:g} rad"]
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.0))
    for ax, img, name in zip(axes, images, names):
        ax.imshow(np.clip(img, 0, 255).astype(np.uint8))
        ax.set_title(name, fontsize=10)
        ax.axis("off")
    fig.tight_layout()
    caption = (
        f"The MuJoCo model (hexpipe.sim.robot, nominal pose, standing at {p.stand_height() * 1000:.0f} mm) rendered "
        f"offscreen: a {p.body_length * 1000:g} × {p.body_width * 1000:g} mm body and six legs of "
        f"{p.coxa * 1000:g} + {p.femur * 1000:g} + {p.tibia * 1000:g} mm, front and rear legs "
        f"{math.degrees(p.corner_leg_angle):g}° from sideways; only the spheres at the leg tips touch the ground "
        f"(thesis Fig. 4). (c) Top view rendered with every hip at −{p.joint_range[0]:g} rad, 0 and "
        f"+{p.joint_range[0]:g} rad and the three images averaged: the ghosted legs are each hip's range of motion "
        "(thesis Fig. 5; the next figure draws it from forward kinematics)."
    )
    return Drawn(fig, title, caption)


def _tip_positions(robot, joint: str, values: np.ndarray, leg: str) -> np.ndarray:
    import mujoco

    m, d = _standing(robot)
    adr = m.joint(f"{leg}_{joint}").qposadr[0]
    tip = m.site(f"{leg}_tip").id
    out = []
    for v in values:
        d.qpos[adr] = v
        mujoco.mj_kinematics(m, d)
        out.append(d.site_xpos[tip].copy())
    return np.array(out)


@figure("fig05_hip_range", "cpg", "Figure 5")
def fig_hip_range(res, robot=None) -> Drawn:
    """Fig. 5: top view with each hip swept over its range in the model (tip arcs and leg lines)."""
    import mujoco

    from hexpipe.sim.robot import LEG_NAMES, RobotParams

    p = robot if robot is not None else RobotParams()
    m, d = _standing(p)
    r = p.joint_range[0]
    fig, ax = plt.subplots(figsize=(7, 6.5))
    hx, hy = p.body_length / 2, p.body_width / 2
    ax.add_patch(plt.Rectangle((-hx, -hy), 2 * hx, 2 * hy, fc="#c6d3ea", ec="0.3", label="body"))
    sweep = np.linspace(-r, r, 31)
    for leg in LEG_NAMES:
        tips = _tip_positions(p, "hip", sweep, leg)
        hip = d.xpos[m.body(f"{leg}_coxa").id]
        ax.fill(np.r_[hip[0], tips[:, 0]], np.r_[hip[1], tips[:, 1]], color=ORANGE, alpha=0.25)
        ax.plot(tips[:, 0], tips[:, 1], color=ORANGE, lw=2)
        for q, ls in ((-r, ":"), (0.0, "-"), (r, ":")):
            d.qpos[m.joint(f"{leg}_hip").qposadr[0]] = q
            mujoco.mj_kinematics(m, d)
            pts = np.array([d.xpos[m.body(f"{leg}_{b}").id] for b in ("coxa", "femur", "tibia")]
                           + [d.site_xpos[m.site(f"{leg}_tip").id]])  # fmt: skip
            ax.plot(pts[:, 0], pts[:, 1], ls=ls, color="0.2", lw=1.5 if q == 0 else 1)
        d.qpos[m.joint(f"{leg}_hip").qposadr[0]] = 0.0
        ax.text(*(1.12 * tips[len(tips) // 2, :2]), leg, ha="center", va="center", fontsize=9)
    ax.set_aspect("equal")
    ax.set_xlabel("x, forward (m)")
    ax.set_ylabel("y, left (m)")
    fig.tight_layout()
    caption = (
        f"Top view of the model with each hip swept over its range ±{r:g} rad (±{math.degrees(r):.1f}°) in MuJoCo "
        "(mj_kinematics, knee and ankle nominal): solid lines the nominal leg, dotted the limits, orange the tip's "
        f"arc (thesis Fig. 5)."
    )
    return Drawn(fig, "Range of motion of the hip joints (thesis Fig. 5)", caption)


@figure("fig06_leg_range", "cpg", "Figure 6")
def fig_leg_range(res, robot=None, n: int = 21) -> Drawn:
    """Fig. 6: side view of one leg with knee and ankle swept over their ranges (reachable tip region)."""
    import mujoco

    from hexpipe.sim.robot import RobotParams

    p = robot if robot is not None else RobotParams()
    m, d = _standing(p)
    leg = "LM"  # the middle leg points sideways: its plane is the body's y-z plane
    kr, ar = p.joint_range[1], p.joint_range[2]
    jk, ja = m.joint(f"{leg}_knee").qposadr[0], m.joint(f"{leg}_ankle").qposadr[0]
    bodies = [m.body(f"{leg}_{b}").id for b in ("coxa", "femur", "tibia")]
    hip = d.xpos[bodies[0]].copy()

    def chain(qk, qa):
        d.qpos[jk], d.qpos[ja] = qk, qa
        mujoco.mj_kinematics(m, d)
        pts = np.array([d.xpos[b] for b in bodies] + [d.site_xpos[m.site(f"{leg}_tip").id]])
        return np.c_[pts[:, 1] - hip[1], pts[:, 2] - hip[2]]

    fig, ax = plt.subplots(figsize=(8, 5.5))
    cloud = np.array([chain(qk, qa)[-1] for qk in np.linspace(-kr, kr, n) for qa in np.linspace(-ar, ar, n)])
    ax.scatter(cloud[:, 0], cloud[:, 1], s=6, color=ORANGE, alpha=0.5, label="reachable tip positions")
    for (qk, qa), col, lab in (
        ((0, 0), BLUE, "nominal"), ((kr, ar), GREY, "knee, ankle at +limits"), ((-kr, -ar), GREY, "at −limits"),
        ((kr, -ar), GREEN, "knee +, ankle −"), ((-kr, ar), RED, "knee −, ankle +"),
    ):  # fmt: skip
        pts = chain(qk, qa)
        ax.plot(pts[:, 0], pts[:, 1], "-o", color=col, lw=2 if lab == "nominal" else 1, ms=3, label=lab)
    ax.axhline(-p.stand_height(), color="k", lw=1, ls="--", label="floor (nominal stance)")
    ax.set_aspect("equal")
    ax.set_xlabel("outward from the hip (m)")
    ax.set_ylabel("height relative to the hip (m)")
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    caption = (
        f"Side view of the {leg} leg in the model with the knee swept over ±{kr:g} rad and the ankle over ±{ar:g} rad "
        f"(mj_kinematics, {n}×{n} poses): the orange cloud is where the tip can be, the lines the leg at the nominal "
        "pose and the corners of the range; the dashed line the floor of the nominal stance (thesis Fig. 6)."
    )
    return Drawn(fig, "Range of motion of a leg (thesis Fig. 6)", caption)
