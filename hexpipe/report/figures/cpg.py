"""The CPG and environment figures (report section ``cpg``; thesis §3.5–3.7, §4.3): Hopf oscillator
parameters, gait transitions, the joint filter, the offset normalisation and the start offsets — simulated
here, no study data needed.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

from hexpipe import seeding
from hexpipe.report.figures.base import (
    BLUE,
    GREEN,
    GREY,
    ORANGE,
    RED,
    Drawn,
    figure,
    plt,
)
from hexpipe.report.reader import Results

# ----------------------------------------------------------------------------------------------------
# CPG and environment (thesis §3.5–3.7, §4.3)
# ----------------------------------------------------------------------------------------------------


def _hopf_states(params, seconds: float = 5.0, dt: float = 0.002, x0: float = 0.1, y0: float = 0.0):
    from hexpipe.sim.cpg import HopfCPG

    n = int(round(seconds / dt))
    tab = HopfCPG(params).table(n, dt, x0=np.full(6, x0), y0=np.full(6, y0))
    return np.arange(n + 1) * dt, tab[:, 0, 0], tab[:, 1, 0]


@figure(
    "fig08_09_hopf_omega",
    "cpg",
    "Figures 8–9",
    args=("omega", [math.pi, 2 * math.pi], ["ω = π rad/s", "ω = 2π rad/s"], "8–9"),
)
@figure("fig10_11_hopf_mu", "cpg", "Figures 10–11", args=("mu", [1.0, 4.0], ["μ = 1", "μ = 4"], "10–11"))
@figure(
    "fig12_14_hopf_beta",
    "cpg",
    "Figures 12–14",
    args=("beta", [1.0, 5.0, 10.0], ["β = 1", "β = 5", "β = 10"], "12–14"),
)
def fig_hopf_parameter(res: Results | None, name: str, values: list[float], labels: list[str], figs: str) -> Drawn:
    """Figs. 8–14: a single Hopf oscillator (δ = 0) for several values of one parameter."""
    from hexpipe.sim.cpg import HopfParams

    base = {"mu": 1.0, "alpha": 1.0, "beta": 5.0, "delta": 0.0, "frequency": 1.0}
    fig, axes = plt.subplots(len(values), 1, figsize=(8, 2.3 * len(values)), sharex=True, squeeze=False)
    for ax, v, lab in zip(axes[:, 0], values, labels, strict=True):
        p = dict(base)
        if name == "omega":
            p["frequency"] = v / (2 * math.pi)
        else:
            p[name] = v
        t, x, y = _hopf_states(HopfParams(**p))
        ax.plot(t, x, color=BLUE, label="x")
        ax.plot(t, y, color=RED, ls="--", label="y")
        ax.set_ylabel("state (–)")
        ax.set_title(
            f"{lab}  (ω = {2 * math.pi * p['frequency']:.3g} rad/s, μ = {p['mu']:g}, "
            f"α = {p['alpha']:g}, β = {p['beta']:g})",
            fontsize=9,
        )
        ax.legend(loc="upper right", ncol=2)
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    what = {
        "omega": "the frequency ω changes only the oscillation frequency",
        "mu": "μ sets the amplitude √μ of the limit cycle",
        "beta": "a larger convergence velocity β reaches the limit cycle faster",
    }[name]
    title = f"Hopf oscillator states for several {dict(omega='ω', mu='μ', beta='β')[name]} (thesis Figs. {figs})"
    caption = (
        f"State variables x and y of one uncoupled Hopf oscillator (eqs. 2–3, δ = 0), started at "
        f"(x, y) = (0.1, 0) inside its limit cycle and integrated with RK4 (2 ms steps): {what}. "
        f"Other parameters are held at μ = 1, α = 1, β = 5, ω = 2π rad/s."
    )
    return Drawn(fig, title, caption)


def _transition_table(delta: float, seconds: float = 15.0, dt: float = 0.0025):
    from hexpipe.sim.cpg import HopfCPG, HopfParams

    cpg = HopfCPG(HopfParams(delta=delta), "tripod")
    x0, y0 = cpg.steady_state(dt, settle_s=5.0)
    n = int(round(seconds / dt))
    tab = cpg.table(n, dt, x0, y0, schedule=[(5.0, "wave"), (10.0, "tripod")])
    return np.arange(n + 1) * dt, tab, cpg.p


def _phase_lags(tab: np.ndarray) -> np.ndarray:
    """Phase lag (deg, in [−30°, 330°)) of every oscillator behind the leader (oscillator 0); NaN at the
    sample where a lag wraps round, so a plotted line breaks instead of jumping across the axis."""
    phi = np.arctan2(tab[:, 1, :], tab[:, 0, :])
    lag = np.degrees((phi[:, :1] - phi) % (2 * np.pi))
    lag = np.where(lag >= 330, lag - 360, lag)
    jump = np.zeros_like(lag, dtype=bool)
    jump[1:] = np.abs(np.diff(lag, axis=0)) > 180
    return np.where(jump, np.nan, lag)


def _settling_time(t: np.ndarray, tab: np.ndarray, t_switch: float, frequency: float, tol_deg: float = 5.0) -> float:
    """Seconds after ``t_switch`` until every follower's cycle-averaged phase lag stays within ``tol_deg``
    of its final value (the lag ripples within a cycle because the coupling acts on y only)."""
    phi = np.arctan2(tab[:, 1, :], tab[:, 0, :])
    z = np.exp(1j * (phi[:, :1] - phi))
    n = max(1, int(round(1.0 / frequency / (t[1] - t[0]))))
    kernel = np.ones(n) / n
    zs = np.stack([np.convolve(z[:, i], kernel, mode="valid") for i in range(z.shape[1])], axis=1)
    ts = t[n - 1 :]  # the window ending at each sample
    err = np.degrees(np.abs(np.angle(zs / zs[-1])))
    bad = np.flatnonzero(np.any(err > tol_deg, axis=1) & (ts > t_switch))
    return float(ts[bad[-1]] - t_switch) if len(bad) else 0.0


def _transition_axes(t, tab, sel, title: str, switches=(5.0, 10.0)):
    from hexpipe.sim.robot import LEG_NAMES

    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(10, 6.2), sharex=True, gridspec_kw={"height_ratios": [1.3, 1]})
    cmap = plt.get_cmap("tab10")
    lags = _phase_lags(tab)
    for i in range(6):
        ax.plot(
            t[sel],
            tab[sel, 0, i],
            color=cmap(i),
            lw=1.6 if i == 0 else 1,
            label=LEG_NAMES[i] + (" (leader)" if i == 0 else ""),
        )
        ax2.plot(t[sel], lags[sel, i], color=cmap(i), lw=1.6 if i == 0 else 1.2)
    for a in (ax, ax2):
        for ts in switches:
            if t[sel][0] <= ts <= t[sel][-1]:
                a.axvline(ts, color="k", ls=":", lw=1)
    ax.set_ylabel("oscillator state x (–)")
    ax.set_title(title, fontsize=10)
    ax.legend(ncol=6, loc="lower center", bbox_to_anchor=(0.5, 1.08), fontsize=8)
    ax2.set_ylabel("phase lag behind leader (°)")
    ax2.set_yticks([0, 60, 120, 180, 240, 300, 360])
    ax2.set_xlabel("time (s)")
    fig.tight_layout()
    return fig


@figure("fig15_gait_transition", "cpg", "Figure 15")
def fig_gait_transition(res: Results | None) -> Drawn:
    """Fig. 15: x of the six oscillators, tripod → wave at 5 s → tripod at 10 s (δ = 10)."""
    from hexpipe.sim.robot import LEG_NAMES

    t, tab, p = _transition_table(10.0)
    fig = _transition_axes(t, tab, t <= t[-1], "tripod gait → wave gait (at 5 s) → tripod gait (at 10 s)")
    caption = (
        f"State x of each of the six coupled Hopf oscillators (leader {LEG_NAMES[0]} in red) while the phase "
        f"targets switch from the tripod gait to the wave gait at 5 s and back at 10 s (δ = {p.delta:g}, "
        f"f = {p.frequency:g} Hz, α = β = {p.alpha:g}, μ = {p.mu:g}). The outputs stay continuous through both "
        "switches; in the tripod gait the legs form two groups of three in antiphase, in the wave gait each "
        "leg lags the previous one by π/3 (lower panel: each oscillator's phase lag behind the leader). The "
        "leader keeps its motion; the followers re-phase. Followers settle a constant few degrees beyond their "
        "target lag because the coupling acts on y only (eq. 5), the same for all, so the gait is exact."
    )
    return Drawn(fig, "Gait transition tripod → wave → tripod (thesis Fig. 15)", caption)


@figure("fig16_transition_delta10", "cpg", "Figure 16", args=(10.0, 16))
@figure("fig17_transition_delta2", "cpg", "Figure 17", args=(2.0, 17))
def fig_transition_zoom(res: Results | None, delta: float, fig_no: int) -> Drawn:
    """Figs. 16–17: the wave → tripod switch at 10 s, δ = 10 (abrupt) and δ = 2 (slow, blended)."""
    from hexpipe.sim.robot import LEG_NAMES

    t, tab, p = _transition_table(delta)
    t_settle = _settling_time(t, tab, 10.0, p.frequency)
    sel = (t >= 9.0) & (t <= min(t[-1], 10.0 + max(3.0, t_settle + 0.5)))
    fig = _transition_axes(t, tab, sel, f"wave gait → tripod gait at 10 s, coupling strength δ = {delta:g}")
    speed = "a rapid, abrupt change of gait" if delta >= 5 else "a smoother, blended but slower transition"
    caption = (
        f"Wave → tripod gait switch at 10 s with coupling strength δ = {delta:g}: {speed} — every follower is "
        f"within 5° of its new phase lag {t_settle:.2f} s after the switch. Upper: the x state of each leg's "
        f"oscillator (f = {p.frequency:g} Hz); lower: its phase lag behind the leader {LEG_NAMES[0]}."
    )
    return Drawn(fig, f"Gait transition with δ = {delta:g} (thesis Fig. {fig_no})", caption)


def _rollout_filter_trace(ddpg: dict[str, Any], seconds: float = 3.0, seed: int = 0) -> pd.DataFrame:
    """Per control step, LF knee command/filtered/measured under the training's OU exploration noise.

    A fresh actor outputs ≈ 0 (its last layer is initialised in ±3e-3), so the first episode's actions
    are the Ornstein–Uhlenbeck noise a ← a − θ·a·dt + σ·√dt·N(0, 1) with the config's θ, σ, dt.
    """
    from hexpipe.sim.env import HexapodTrajectoryEnv
    from hexpipe.sim.robot import JOINT_NAMES

    j = JOINT_NAMES.index("LF_knee")
    env = HexapodTrajectoryEnv("", episode_seconds=seconds)
    env.reset(seed=seed, options={"start_offset": 0.0})
    rng = np.random.default_rng(seed)
    theta, sigma = float(ddpg.get("ou_theta", 0.15)), float(ddpg.get("ou_sigma", 0.1))
    dt = float(ddpg.get("ou_dt") or env.control_dt)
    a = np.zeros(30)
    rows = []
    while True:
        a = a - theta * a * dt + sigma * math.sqrt(dt) * rng.standard_normal(30)
        a = np.clip(a, -1, 1)
        _, _, term, trunc, info = env.step(a)
        rows.append(
            {"time": info["time"], "cmd": env.joint_command[j], "filt": env.joint_filtered[j], "q": env.joint_angles[j]}
        )
        if term or trunc:
            break
    env.close()
    return pd.DataFrame(rows)


@figure("fig07_joint_filter", "cpg", "Figure 7")
def fig_joint_filter(res: Results | None) -> Drawn:
    """Fig. 7: commanded vs filtered joint angle (servo model: two first-order filters, τ = 0.05 s)."""
    from hexpipe.sim.gait import simulate

    ddpg = dict(res.cfg.get("ddpg", {})) if res is not None else {}
    nominal = simulate(seconds=3.0, observations="")
    noisy = _rollout_filter_trace(ddpg)
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    j = "LF_knee"
    ax = axes[0]
    ax.plot(nominal["time"], nominal[f"cmd_{j}"], color="0.35", lw=1.2, label="commanded")
    ax.plot(nominal["time"], nominal[f"filt_{j}"], color=ORANGE, lw=1.5, label="filtered (servo input)")
    ax.plot(nominal["time"], nominal[f"q_{j}"], color=BLUE, lw=1, ls=":", label="measured joint angle")
    ax.set_title("(a) nominal gait (zero action)", fontsize=10)
    ax = axes[1]
    ax.plot(noisy["time"], noisy["cmd"], color="0.35", lw=1, marker=".", ms=3, label="commanded (sampled every Ts)")
    ax.plot(noisy["time"], noisy["filt"], color=ORANGE, lw=1.5, label="filtered (servo input)")
    ax.plot(noisy["time"], noisy["q"], color=BLUE, lw=1, ls=":", label="measured joint angle")
    ax.set_title(
        f"(b) exploration noise of a first training episode (Ornstein–Uhlenbeck, θ = "
        f"{ddpg.get('ou_theta', 0.15):g}, σ = {ddpg.get('ou_sigma', 0.1):g})",
        fontsize=10,
    )
    for ax in axes:
        ax.set_ylabel("LF knee angle (rad)")
        ax.legend(loc="upper right", ncol=3)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    caption = (
        "Left-front knee joint over 3 s of simulation. The commanded angle comes from the CPG mapping "
        "functions; the servo is modelled as two cascaded first-order low-pass filters (τ = 0.05 s each, "
        "Simscape's second-order input filtering) in front of a stiff position actuator. (a) With the zero "
        "action the command is smooth and the filter adds a lag; (b) in a first training episode the agent's "
        "actions are the exploration noise, so the mapping parameters change every control step (Ts = 0.025 s) "
        "and the command gets small steps that the filter smooths out (thesis Fig. 7). The lag is the price of "
        "the smoothing: the thesis tuned τ by hand as a balance of the two."
    )
    return Drawn(fig, "Commanded and filtered joint angles (thesis Fig. 7)", caption)


@figure("fig18_offset_normalisation", "cpg", "Figure 18")
def fig_offset_normalisation(res: Results | None) -> Drawn:
    """Fig. 18: the offset observation tanh(Δy / 2)."""
    from hexpipe.sim.env import OFFSET_SCALE

    dy = np.linspace(-6, 6, 601)
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.axvspan(-OFFSET_SCALE, OFFSET_SCALE, color=GREEN, alpha=0.1, label="expected working region")
    ax.plot(dy, np.tanh(dy / OFFSET_SCALE), color=BLUE, lw=2, label=f"tanh(Δy / {OFFSET_SCALE:g} m)")
    ax.plot(dy, np.clip(dy / OFFSET_SCALE, -1.5, 1.5), color=GREY, ls="--", lw=1, label=f"Δy / {OFFSET_SCALE:g} m")
    ax.set_ylim(-1.25, 1.25)
    ax.set_xlabel("perpendicular offset from the goal line Δy (m)")
    ax.set_ylabel("offset observation (–)")
    ax.legend(loc="lower right")
    fig.tight_layout()
    caption = (
        f"The offset observation tanh(Δy / {OFFSET_SCALE:g} m): continuous, bounded in (−1, 1), nearly linear for "
        f"|Δy| ≲ {OFFSET_SCALE:g} m where the hexapod works, and still distinct for every offset far from the "
        "line (unlike saturation)."
    )
    return Drawn(fig, "Offset observation normalisation (thesis Fig. 18)", caption)


@figure("fig24_start_offsets", "cpg", "Figure 24")
def fig_start_offsets(res: Results | None, episodes: int = 1000) -> Drawn:
    """Fig. 24: distribution of the random start offsets the environment draws during training."""
    from hexpipe.sim.env import HexapodTrajectoryEnv

    obs, rep = "", 0
    if res is not None and len(res.cells):
        row = res.cells.sort_values(["run", "replicant"]).iloc[0]
        obs, rep = row["observations"], int(row["replicant"])
    cfg = res.cfg if res is not None else {}
    base, common = int(cfg.get("base_seed", 0)), bool(cfg.get("common_starts", True))
    env = HexapodTrajectoryEnv(obs, episode_seconds=0.05)
    offsets = np.array(
        [
            env.reset(seed=seeding.training_reset_seed(base, obs, rep, ep, common_starts=common))[1]["offset"]
            for ep in range(episodes)
        ]
    )
    rng_half = env.start_offset_range
    env.close()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4), gridspec_kw={"width_ratios": [2, 1]})
    ax1.scatter(np.arange(episodes), offsets, s=4, color=BLUE, alpha=0.6)
    ax1.axhline(0, color="k", ls="--", lw=0.8)
    ax1.set_xlabel("training episode")
    ax1.set_ylabel("start offset from the goal line (m)")
    ax2.hist(
        offsets,
        bins=20,
        range=(-rng_half, rng_half),
        orientation="horizontal",
        color=BLUE,
        alpha=0.7,
        edgecolor="white",
    )
    ax2.set_xlabel("episodes")
    ax2.set_ylim(ax1.get_ylim())
    fig.tight_layout()
    caption = (
        f"Start offsets of {episodes} consecutive training episodes of cell "
        f"{res.label(obs) if res else 'none'}/rep{rep} "
        f"(the same per-episode reset seeds training uses): uniform on [−{rng_half:g}, {rng_half:g}] m, mean "
        f"{offsets.mean():+.3f} m, SD {offsets.std(ddof=1):.3f} m (uniform: {rng_half / math.sqrt(3):.3f} m). The body "
        "always starts heading along +x."
    )
    return Drawn(fig, "Random start offset during training (thesis Fig. 24)", caption)
