"""Robust statistics beyond the thesis (report section ``robust``): run IQMs against the trimmed means."""

from __future__ import annotations

import numpy as np

from hexpipe import results as L
from hexpipe.report.figures.base import (
    BLUE,
    GREEN,
    RED,
    Drawn,
    figure,
    plt,
)
from hexpipe.report.reader import Results, main_effects_table

# ----------------------------------------------------------------------------------------------------
# Robust statistics (beyond the thesis)
# ----------------------------------------------------------------------------------------------------


@figure("iqm_vs_trimmed_mean", "robust", "beyond the thesis", needs=(L.analysis_table("iqm"),))
def fig_iqm(res: Results) -> Drawn:
    """IQM per run with stratified-bootstrap CIs against the thesis's trimmed (best-k) mean and the mean."""
    iqm = res.analysis("iqm")
    s = res.summary()[["run", "mean", "best_mean"]]
    d = iqm.merge(s, on="run").sort_values(["iqm", "run"]).reset_index(drop=True)
    fac = res.analysis("iqm_factors")
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(13, 4.8), gridspec_kw={"width_ratios": [2.2, 1]})
    x = np.arange(len(d))
    ax.errorbar(
        x,
        d["iqm"],
        yerr=[d["iqm"] - d["iqm_lower"], d["iqm_upper"] - d["iqm"]],
        fmt="o",
        color=BLUE,
        ms=4,
        capsize=2,
        label="IQM with bootstrap CI",
    )
    ax.plot(x, d["best_mean"], "D", color=RED, ms=4, label="mean of the best replicants (thesis)")
    ax.plot(x, d["mean"], "x", color=GREEN, ms=5, label="mean of all replicants")
    ax.set_xticks(x, [str(int(r)) for r in d["run"]], fontsize=7)
    ax.set_xlabel("design run (ascending IQM)")
    ax.set_ylabel("final average reward (–)")
    ax.legend(loc="upper left")
    conf = float(d["confidence"].iloc[0]) if "confidence" in d else 0.95
    if fac is not None:
        me = main_effects_table(res).pivot(index="factor", columns="level", values="mean")
        yy = np.arange(len(fac))
        ax2.errorbar(
            fac["difference"],
            yy,
            xerr=[fac["difference"] - fac["difference_lower"], fac["difference_upper"] - fac["difference"]],
            fmt="o",
            color=BLUE,
            capsize=3,
            label="IQM(on) − IQM(off)",
        )
        ax2.plot(
            (me["on"] - me["off"]).loc[fac["factor"]].to_numpy(), yy, "D", color=RED, ms=4, label="mean(on) − mean(off)"
        )
        ax2.axvline(0, color="k", lw=0.8)
        ax2.set_yticks(yy, [f"{f}: {res.factor_names.get(f, f)}" for f in fac["factor"]], fontsize=7)
        ax2.invert_yaxis()
        ax2.set_xlabel("effect of switching the group on (reward)")
        ax2.legend(loc="lower right", fontsize=7)
    fig.tight_layout()
    width_iqm = float((d["iqm_upper"] - d["iqm_lower"]).median())
    caption = (
        f"Left: interquartile mean (IQM) of each run's replicants with a {100 * conf:.0f} % stratified-bootstrap "
        "percentile interval (rliable's recommendation for few-run RL results), against the thesis's response — "
        "the mean after dropping the worst replicants — and the plain mean. Dropping the worst replicants always "
        "raises the estimate; the IQM trims both tails symmetrically. Median CI width "
        f"{width_iqm:.1f}. Right: robust main effects (IQM of all cells with the group on minus off, bootstrap "
        "stratified by run) next to the plain difference of means."
    )
    return Drawn(fig, "Interquartile mean vs trimmed mean per run, with bootstrap intervals", caption)
