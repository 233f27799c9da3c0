"""Learning curves and test paths (report section ``learning``; thesis §5.1, Appendix B): the best and
worst cells and runs, their test paths, and the Appendix B grids of every run, from ``tables/curves.parquet``
and ``tables/paths.parquet``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

from hexpipe import results as L
from hexpipe.config import preset
from hexpipe.report.figures.base import (
    BLUE,
    GREEN,
    RED,
    Drawn,
    figure,
    needs_successes,
    plt,
)
from hexpipe.report.reader import RESPONSE, Results

#: episodes.parquet's dead-unit diagnostics (hexpipe.rl.train.dead_unit_shares) -> legend label
DEAD_UNIT_COLUMNS = {
    "dead_actor_fc1": "actor layer 1",
    "dead_actor_fc2": "actor layer 2",
    "dead_critic_fc1": "critic layer 1",
    "dead_critic_fc2": "critic layer 2",
    "dead_critic_act_fc": "critic action layer",
}
MAX_LINE_POINTS = 400  # lines in grids are decimated to at most this many points (PNG/SVG size)


def _decimate(*arrays: np.ndarray, n: int = MAX_LINE_POINTS):
    """Every k-th point (and the last) so at most ``n`` remain; for dense lines in grid panels."""
    m = len(arrays[0])
    if m <= n:
        return arrays
    idx = np.unique(np.append(np.arange(0, m, int(math.ceil(m / n))), m - 1))
    return tuple(np.asarray(a)[idx] for a in arrays)


def _success_area(ax, tp: dict[str, Any], xmax: float) -> None:
    """Shade the test-path success region x > success_x, |y| <= success_band (thesis Fig. 47)."""
    sx, band = float(tp.get("success_x", 4.0)), float(tp.get("success_band", 0.25))
    right = max(xmax, sx + 1.0)
    ax.fill_between([sx, right], -band, band, color=GREEN, alpha=0.25, lw=0, label="success area", zorder=0)
    ax.axhline(0.0, color="k", lw=0.8, ls="--", zorder=1)


def _draw_paths(
    ax, paths: pd.DataFrame, tp: dict[str, Any], colour_by_offset: bool = True, lw: float = 1.2, points: int = 400
):
    """x–y paths of one or more replicants from every start offset, success area shaded."""
    offsets = sorted(paths["offset"].unique())
    cmap = plt.get_cmap("viridis")
    xmax = float(paths["x"].max()) if len(paths) else 5.0
    _success_area(ax, tp, xmax)
    ends, end_colours = [], []
    for (_, off), g in paths.groupby(["replicant", "offset"], sort=True):
        g = g.sort_values("t")
        x, y = _decimate(g["x"].to_numpy(), g["y"].to_numpy(), n=points)
        c = cmap(offsets.index(off) / max(len(offsets) - 1, 1)) if colour_by_offset else BLUE
        ax.plot(x, y, color=c, lw=lw, alpha=0.9 if colour_by_offset else 0.5)
        ends.append((x[-1], y[-1]))
        end_colours.append(c)
    if ends:
        ax.scatter(*zip(*ends), color=end_colours, s=6, zorder=3)
    ax.set_xlabel("x along the goal line (m)")
    ax.set_ylabel("y offset (m)")


def _paths_of(res: Results, obs: str, replicant: int | None = None) -> pd.DataFrame:
    p = res.paths
    sel = p[p["observations"] == obs]
    if replicant is not None:
        sel = sel[sel["replicant"] == replicant]
    return sel


def _curve_of(res: Results, obs: str, replicant: int) -> pd.DataFrame:
    c = res.curves
    return c[(c["observations"] == obs) & (c["replicant"] == replicant)].sort_values("episode")


def _window(res: Results) -> int | None:
    try:
        return int(preset(res.cfg)["window"])
    except Exception:  # noqa: BLE001 - a config without presets still draws
        return None


def _best_worst_cells(res: Results) -> tuple[pd.Series, pd.Series]:
    c = res.cells.sort_values([RESPONSE, "observations", "replicant"], ascending=[False, True, True])
    return c.iloc[0], c.iloc[-1]


def _success_text(res: Results, obs: str, replicant: int | None = None) -> str:
    p = _paths_of(res, obs, replicant)
    if p.empty:
        return ""
    per = p.groupby(["replicant", "offset"])["success"].first()
    return f"{int(per.sum())} of {len(per)} test paths reach the success area."


# ----------------------------------------------------------------------------------------------------
# Learning curves and test paths (thesis §5.1, Appendix B)
# ----------------------------------------------------------------------------------------------------


@figure("fig25_curve_best", "learning", "Figure 25", args=("best", 25), needs=(L.CURVES_TABLE,))
@figure("fig27_curve_worst", "learning", "Figure 27", args=("worst", 27), needs=(L.CURVES_TABLE,))
def fig_cell_curve(res: Results, which: str, fig_no: int) -> Drawn:
    """Figs. 25/27: one cell's episode returns with the running average (best or worst cell)."""
    best, worst = _best_worst_cells(res)
    row = best if which == "best" else worst
    obs, rep = row["observations"], int(row["replicant"])
    c = _curve_of(res, obs, rep)
    dead = [k for k in DEAD_UNIT_COLUMNS if k in c]
    if dead:
        fig, (ax, ax_dead) = plt.subplots(2, 1, figsize=(9, 5.6), sharex=True, height_ratios=(3, 1.3))
    else:
        fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(c["episode"], c["return"], color=BLUE, lw=0.8, alpha=0.8, label="episode reward")
    ax.plot(
        c["episode"], c["running_average"], color="k", lw=2, label=f"running average ({_window(res) or '?'} episodes)"
    )
    ax.set_ylabel("episode reward (–)")
    ax.legend(loc="lower right")
    if dead:
        for k in dead:
            ax_dead.plot(c["episode"], 100 * c[k], lw=1.2, label=DEAD_UNIT_COLUMNS[k])
        ax_dead.set_ylabel("dead units (%)")
        ax_dead.set_ylim(-2, 102)
        ax_dead.legend(loc="upper left", fontsize=7, ncol=3)
        ax_dead.set_xlabel("episode")
    else:
        ax.set_xlabel("episode")
    fig.tight_layout()
    desc = "highest" if which == "best" else "lowest"
    caption = (
        f"Learning curve of {res.run_label(obs)}, replicant {rep}: the cell with the {desc} final average "
        f"reward of the design ({row[RESPONSE]:.1f}). Blue: the return of each training episode (noisy because "
        "every episode starts at a random offset); black: the running average whose last value is the cell's "
        "response, the final average reward."
    )
    if dead:
        last = c.iloc[-1]
        caption += (
            " Below: the share of dead units per hidden layer at each episode's end (every incoming weight "
            "|w| < 1e-6: a unit that has collapsed and no longer learns); at the last episode "
            + ", ".join(f"{DEAD_UNIT_COLUMNS[k]} {100 * last[k]:.0f} %" for k in dead)
            + "."
        )
    kind = (
        "Sample learning curve of the most successful cell"
        if which == "best"
        else "Learning curve of the least successful cell"
    )
    return Drawn(fig, f"{kind} (thesis Fig. {fig_no})", caption)


@figure("fig26_paths_best", "learning", "Figure 26", args=("best", 26), needs=(L.PATHS_TABLE,))
@figure("fig28_paths_worst", "learning", "Figure 28", args=("worst", 28), needs=(L.PATHS_TABLE,))
def fig_cell_paths(res: Results, which: str, fig_no: int) -> Drawn:
    """Figs. 26/28: test paths of one cell's final agent from the 7 start offsets."""
    best, worst = _best_worst_cells(res)
    row = best if which == "best" else worst
    obs, rep = row["observations"], int(row["replicant"])
    p = _paths_of(res, obs, rep)
    fig, ax = plt.subplots(figsize=(9, 4.5))
    _draw_paths(ax, p, res.test_paths)
    for off, g in p.groupby("offset"):
        g = g.sort_values("t")
        ax.annotate(
            f"{off:+g} m",
            (g["x"].iloc[0], g["y"].iloc[0]),
            fontsize=7,
            xytext=(-4, 0),
            textcoords="offset points",
            va="center",
            ha="right",
        )
    lo, hi = ax.get_xlim()
    ax.set_xlim(lo - 0.08 * (hi - lo), hi)
    ax.legend(loc="upper right")
    fig.tight_layout()
    tp = res.test_paths
    offsets = ", ".join(f"{o:+g}" for o in tp.get("offsets", []))
    outside = ", ".join(f"{o:+g}" for o in tp.get("offsets", []) if abs(o) > 1.0)
    caption = (
        f"Body-centre paths of the final agent of {res.run_label(obs)}, replicant {rep} ({which} cell, final "
        f"average reward {row[RESPONSE]:.1f}) started at offsets {offsets} m and run for {tp.get('seconds', 30):g} s"
        + (f"; the starts at {outside} m lie outside the training range (±1 m). " if outside else ". ")
        + f"Shaded: the success area (x > {tp.get('success_x', 4):g} m, |y| ≤ {tp.get('success_band', 0.25):g} m). "
        + _success_text(res, obs, rep)
    )
    return Drawn(fig, f"Test paths of the {which} cell (thesis Fig. {fig_no})", caption)


def _run_curves(ax, res: Results, obs: str, lw: float = 0.8, mean_lw: float = 2.0, decimate: bool = False):
    c = res.curves[res.curves["observations"] == obs]
    for _, g in c.groupby("replicant"):
        g = g.sort_values("episode")
        x, y = g["episode"].to_numpy(), g["running_average"].to_numpy()
        if decimate:
            x, y = _decimate(x, y)
        ax.plot(x, y, color="k", lw=lw, alpha=0.7)
    mean = c.groupby("episode")["running_average"].mean()
    x, y = mean.index.to_numpy(), mean.to_numpy()
    if decimate:
        x, y = _decimate(x, y)
    ax.plot(x, y, color=RED, lw=mean_lw)
    return c["replicant"].nunique()


def _pick_run(res: Results, how: str) -> str:
    s = res.summary()
    if how == "best":
        return s.sort_values(["best_mean", "run"], ascending=[False, True]).iloc[0]["observations"]
    if how == "spread":  # the run whose worst replicants pull its mean down most (thesis: run 23)
        gap = s["best_mean"] - s["mean"]
        return s.assign(gap=gap).sort_values(["gap", "run"], ascending=[False, True]).iloc[0]["observations"]
    if how == "success":
        su = res.successes()
        if su is not None and su["successes"].max() > 0:
            m = su.merge(s[["observations", "best_mean"]], on="observations")
            return m.sort_values(["successes", "best_mean"], ascending=[False, False]).iloc[0]["observations"]
        return _pick_run(res, "best")
    raise ValueError(how)


@figure("fig29_run_curves", "learning", "Figure 29", args=("best", 29), needs=(L.CURVES_TABLE,))
@figure("fig35_run_curves_spread", "learning", "Figure 35", args=("spread", 35), needs=(L.CURVES_TABLE,))
def fig_run_curves(res: Results, how: str, fig_no: int) -> Drawn:
    """Figs. 29/35: running-average curves of every replicant of one run (black) and their mean (red)."""
    obs = _pick_run(res, how)
    fig, ax = plt.subplots(figsize=(9, 4.5))
    n = _run_curves(ax, res, obs, lw=1.0, mean_lw=2.5)
    ax.plot([], [], color="k", label="replicants (running average)")
    ax.plot([], [], color=RED, lw=2.5, label="mean of the replicants")
    ax.set_xlabel("episode")
    ax.set_ylabel("running average reward (–)")
    ax.legend(loc="lower right")
    fig.tight_layout()
    s = res.summary().set_index("observations").loc[obs]
    why = {
        "best": "the run with the highest best-replicant mean",
        "spread": "the run whose worst replicants lower its mean the most (outliers, as thesis run 23)",
    }[how]
    caption = (
        f"Running-average learning curves of all {n} replicants of {res.run_label(obs)}, {why}: mean final "
        f"average reward {s['mean']:.1f} over all replicants, {s['best_mean']:.1f} over the best {int(s['best_n'])}. "
        "The spread between replicants shows how repeatable learning is with this observation set."
    )
    return Drawn(fig, f"Learning curves of all replicants of {res.run_label(obs)} (thesis Fig. {fig_no})", caption)


@figure("fig30_run_paths", "learning", "Figure 30", args=("best", 30), needs=(L.PATHS_TABLE,))
@figure(
    "fig47_success_area",
    "validation",
    "Figure 47",
    args=("success", 47),
    needs=(L.PATHS_TABLE,),
    check=needs_successes,
)
def fig_run_paths(res: Results, how: str, fig_no: int) -> Drawn:
    """Figs. 30/47: the test paths of every replicant of one run, with the success area."""
    obs = _pick_run(res, how)
    p = _paths_of(res, obs)
    fig, ax = plt.subplots(figsize=(9, 4.5))
    _draw_paths(ax, p, res.test_paths, lw=1.0)
    ax.legend(loc="upper right")
    fig.tight_layout()
    tp = res.test_paths
    why = {
        "best": "the run with the highest best-replicant mean",
        "success": "the run with the most successful test paths",
    }[how]
    caption = (
        f"Test paths of all {p['replicant'].nunique()} replicants of {res.run_label(obs)} ({why}), each from "
        f"{p['offset'].nunique()} start offsets for {tp.get('seconds', 30):g} s; line colour = start offset. "
        f"The shaded success area (x > {tp.get('success_x', 4):g} m, |y| ≤ {tp.get('success_band', 0.25):g} m, "
        f"thesis Table 24) is what a path must reach in time to count as a success. " + _success_text(res, obs)
    )
    title = {
        "best": f"Test paths of all replicants of {res.run_label(obs)} (thesis Fig. {fig_no})",
        "success": f"The success area over the test paths of {res.run_label(obs)} (thesis Fig. {fig_no})",
    }[how]
    return Drawn(fig, title, caption)


def _grid(n: int, ncols: int = 4, w: float = 3.4, h: float = 2.4, **kw):
    """A grid of ``n`` small panels (shared axes, few ticks, no grid lines); spacing is fixed because
    ``tight_layout`` on 32 axes costs seconds."""
    from matplotlib.ticker import MaxNLocator

    nrows = int(math.ceil(n / ncols))
    # no sharex/sharey: matplotlib's shared-axes bookkeeping is quadratic in the number of panels;
    # :func:`_common_limits` gives every panel the same limits instead
    fig, axes = plt.subplots(nrows, ncols, figsize=(w * ncols, h * nrows), squeeze=False, **kw)
    fig.subplots_adjust(
        left=0.07, right=0.99, bottom=0.6 / (h * nrows), top=1 - 0.35 / (h * nrows), wspace=0.12, hspace=0.45
    )
    for ax in axes.flat:
        ax.grid(False)
        ax.xaxis.set_major_locator(MaxNLocator(4))
        ax.yaxis.set_major_locator(MaxNLocator(4))
        ax.tick_params(labelsize=7)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, axes


def _common_limits(axes, n: int) -> None:
    """Give the first ``n`` panels the union of their data limits; tick labels only on the outer ones."""
    used = list(axes.flat[:n])
    xl = [ax.get_xlim() for ax in used]
    yl = [ax.get_ylim() for ax in used]
    lim_x = (min(a for a, _ in xl), max(b for _, b in xl))
    lim_y = (min(a for a, _ in yl), max(b for _, b in yl))
    nrows, ncols = axes.shape
    for i, ax in enumerate(used):
        ax.set_xlim(lim_x)
        ax.set_ylim(lim_y)
        r, c = divmod(i, ncols)
        if c > 0:
            ax.tick_params(labelleft=False)
            ax.yaxis.get_offset_text().set_visible(False)
            ax.set_ylabel("")
        if i + ncols < n:  # a panel below this one is shown
            ax.tick_params(labelbottom=False)
            ax.set_xlabel("")


@figure("appB_curves", "learning", "Appendix B", needs=(L.CURVES_TABLE,))
def fig_appendix_curves(res: Results) -> Drawn:
    """Appendix B (first plot per run): each run's replicant curves and their mean, one panel per run."""
    d = res.design.sort_values("run")
    fig, axes = _grid(len(d))
    for ax, row in zip(axes.flat, d.itertuples(), strict=False):
        _run_curves(ax, res, row.observations, lw=0.6, mean_lw=1.6, decimate=True)
        ax.set_title(f"run {row.run}: {res.label(row.observations)}", fontsize=9)
        ax.set_xlabel("episode")
        ax.set_ylabel("running avg. reward")
    _common_limits(axes, len(d))
    caption = (
        "Running-average learning curves of every design run: replicants in black, their mean in red (thesis "
        "Appendix B, first plot per run). All panels share both axes, so runs compare directly."
    )
    return Drawn(fig, "Learning curves of all design runs (thesis Appendix B)", caption)


@figure("appB_paths", "learning", "Appendix B", needs=(L.PATHS_TABLE,))
def fig_appendix_paths(res: Results) -> Drawn:
    """Appendix B (second plot per run): each run's test paths with the success area."""
    d = res.design.sort_values("run")
    fig, axes = _grid(len(d))
    su = res.successes()
    su = {} if su is None else dict(zip(su["observations"], zip(su["successes"], su["n_paths"])))
    for ax, row in zip(axes.flat, d.itertuples(), strict=False):
        _draw_paths(ax, _paths_of(res, row.observations), res.test_paths, colour_by_offset=False, lw=0.6, points=150)
        k = su.get(row.observations)
        extra = f" — {int(k[0])}/{int(k[1])} ok" if k else ""
        ax.set_title(f"run {row.run}: {res.label(row.observations)}{extra}", fontsize=9)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    _common_limits(axes, len(d))
    caption = (
        "Test paths of all replicants of every design run from every start offset, with the success area "
        "shaded in green (thesis Appendix B, second plot per run). Panel titles give the number of successful "
        "paths of the run."
    )
    return Drawn(fig, "Test paths of all design runs (thesis Appendix B)", caption)
