"""``hexpipe figures``: every figure of the study (thesis numbering, SPEC §8) as PNG + SVG.

    hexpipe figures --results results/demo --config results/demo/config.yaml --out results/demo/figures

One function per figure (``fig_*`` below); each returns a :class:`Drawn` (the matplotlib figure, a title
and a caption that says what the reader is looking at) and is registered where it is defined, by
``@figure(id, section, thesis, args=..., needs=..., check=...)``: adding a figure touches only this file.
:data:`REGISTRY` is the one list of figures that the figures stage, the report and the tests read.
:func:`plan` decides which registered figures the results directory supports — a figure whose input is
missing (``needs``: no path-following run yet; ``check``: ``transform: none`` so no transformed stage, ...)
is skipped with a printed reason instead of failing the whole stage — and :func:`draw_all` draws them and
writes ``figures.json``, the manifest the report reads: a list of ``{id, title, caption, png, svg,
section, thesis}`` with file names relative to the manifest.

Inputs under ``--results`` (R): ``design/design.parquet``, ``tables/cells.parquet`` and
``analysis/model.json`` are required; ``tables/curves.parquet``, ``tables/paths.parquet``, the other
``analysis/*.parquet`` tables, ``tables/validation.parquet`` and ``follow/*.parquet`` are used when
present. The CPG figures (7–18, 24) need no results: they run the oscillators and the environment.

Every file is written atomically (:func:`hexpipe.atomic.save_figure`); the manifest is written last, so an
interrupted run never leaves a manifest that names a figure that is not there.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from hexpipe import atomic  # noqa: E402
from hexpipe import results as L  # noqa: E402
from hexpipe.observations import label  # noqa: E402

#: Report sections, in the order the report shows them.
SECTIONS = {
    "design": "Design and alias structure",
    "experiment": "Designed experiment results",
    "learning": "Learning curves and test paths",
    "analysis": "Regression analysis",
    "validation": "Predictions and validation",
    "robust": "Robust statistics (beyond the thesis)",
    "cost": "Sensor cost (beyond the thesis)",
    "budget": "How the answer moves with training",
    "deployment": "Path following",
    "cpg": "Central pattern generator and environment",
}

RESPONSE = "final_average_reward"
#: episodes.parquet's dead-unit diagnostics (hexpipe.rl.train.dead_unit_shares) -> legend label
DEAD_UNIT_COLUMNS = {
    "dead_actor_fc1": "actor layer 1",
    "dead_actor_fc2": "actor layer 2",
    "dead_critic_fc1": "critic layer 1",
    "dead_critic_fc2": "critic layer 2",
    "dead_critic_act_fc": "critic action layer",
}
BLUE, RED, GREEN, ORANGE, GREY = "#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#7f7f7f"
MAX_LINE_POINTS = 400  # lines in grids are decimated to at most this many points (PNG/SVG size)

plt.rcParams.update(
    {
        "figure.dpi": 100,
        "axes.grid": True,
        "grid.alpha": 0.3,
        "axes.spines.top": False,
        "axes.spines.right": False,
        "svg.fonttype": "none",  # text stays text: smaller SVGs, searchable
        "legend.fontsize": 8,
        "axes.titlesize": 11,
    }
)


# ----------------------------------------------------------------------------------------------------
# Loading a results directory
# ----------------------------------------------------------------------------------------------------


class Results:
    """A results directory (``results/<preset>``) and its configuration; tables load on first use."""

    def __init__(self, root: str | Path, cfg: dict[str, Any]):
        from hexpipe.doe.design import canonical_observations, design_from_config

        self.root = Path(root)
        self.cfg = cfg
        if not self.root.is_dir():
            raise FileNotFoundError(f"results directory not found: {self.root}")
        self.factors: list[str] = list(cfg["design"]["factors"])
        self.factor_names: dict[str, str] = dict(cfg["design"]["factors"])
        self.design_obj = design_from_config(cfg["design"])
        self._canon = lambda o: canonical_observations(o, self.factors)
        for rel in (L.DESIGN, L.CELLS_TABLE, L.MODEL):
            if not (self.root / rel).is_file():
                raise FileNotFoundError(f"{self.root / rel} not found (run the pipeline up to this stage first)")
        self.model: dict[str, Any] = atomic.read_json(self.root / L.MODEL)
        self.design = pd.read_parquet(self.root / L.DESIGN)
        self.design["observations"] = [self._canon(o) for o in self.design["observations"]]
        self.run_of: dict[str, int] = dict(zip(self.design["observations"], self.design["run"].astype(int)))
        cells = pd.read_parquet(self.root / L.CELLS_TABLE)
        missing = [c for c in ("observations", "replicant", RESPONSE) if c not in cells]
        if missing:
            raise ValueError(f"{self.root / 'tables/cells.parquet'} lacks column(s) {missing}")
        self.cells = self._with_runs(cells)
        self._cache: dict[str, pd.DataFrame | None] = {}

    # -- helpers ---------------------------------------------------------------------------------------
    def _with_runs(self, df: pd.DataFrame) -> pd.DataFrame:
        df = df.copy()
        raw = df["observations"].fillna("").astype(str)
        canon = {o: self._canon(o) for o in raw.unique()}  # per distinct set: path tables have millions of rows
        df["observations"] = raw.map(canon)
        runs = {o: self.run_of.get(o) for o in canon.values()}
        df["run"] = pd.array(df["observations"].map(runs), dtype="Int64")
        return df

    def table(self, rel: str) -> pd.DataFrame | None:
        """``R/<rel>`` as a DataFrame (with a ``run`` column where it has observations), or None."""
        if rel not in self._cache:
            p = self.root / rel
            df = pd.read_parquet(p) if p.is_file() else None
            if df is not None and "observations" in df and "run" not in df:
                df = self._with_runs(df)
            self._cache[rel] = df
        return self._cache[rel]

    def analysis(self, name: str) -> pd.DataFrame | None:
        return self.table(L.analysis_table(name))

    @property
    def curves(self) -> pd.DataFrame | None:
        return self.table(L.CURVES_TABLE)

    @property
    def paths(self) -> pd.DataFrame | None:
        return self.table(L.PATHS_TABLE)

    @property
    def test_paths(self) -> dict[str, Any]:
        """``test_paths`` of the config, with the preset's ``test_seconds`` (if any) as the path length."""
        tp = dict(self.cfg.get("test_paths", {}))
        budget = self.cfg.get("presets", {}).get(self.cfg.get("preset"), {}) or {}
        if budget.get("test_seconds") is not None:
            tp["seconds"] = float(budget["test_seconds"])
        return tp

    @property
    def scale(self) -> float | None:
        s = self.model.get("s")
        return None if self.model.get("transform") == "none" or s is None else float(s)

    def label(self, obs: str) -> str:
        return label(obs)

    def run_label(self, obs: str) -> str:
        run = self.run_of.get(obs)
        return f"run {run} ({self.label(obs)})" if run is not None else f"set {self.label(obs)}"

    def summary(self) -> pd.DataFrame:
        """Per design run: observations, n, mean, se, best_mean, best_se (from the analysis if present)."""
        rs = self.analysis("run_summary")
        if rs is not None:
            rs = rs.copy()
            rs["observations"] = [self._canon(o) for o in rs["observations"]]
            return rs
        from hexpipe.doe.analysis import n_dropped

        trim = int(self.model.get("trim_worst", self.cfg.get("analysis", {}).get("trim_worst", 3)))
        keep = int(self.model.get("trim_min_keep", self.cfg.get("analysis", {}).get("trim_min_keep", 2)))
        rows = []
        for obs, g in self.cells.groupby("observations"):
            y = np.sort(g[RESPONSE].to_numpy(float))
            best = y[n_dropped(len(y), trim, keep) :]
            rows.append(
                {
                    "run": self.run_of.get(obs),
                    "observations": obs,
                    "n": len(y),
                    "mean": y.mean(),
                    "se": y.std(ddof=1) / math.sqrt(len(y)) if len(y) > 1 else np.nan,
                    "best_n": len(best),
                    "best_mean": best.mean(),
                    "best_se": best.std(ddof=1) / math.sqrt(len(best)) if len(best) > 1 else np.nan,
                }
            )
        return pd.DataFrame(rows).sort_values("run").reset_index(drop=True)

    def successes(self) -> pd.DataFrame | None:
        """Per design run: successful test paths and paths tried (None when no cell was evaluated)."""
        c = self.cells
        if "successes" not in c or c["successes"].isna().all():
            return None
        g = c.groupby("observations").agg(successes=("successes", "sum"), n_paths=("n_paths", "sum"))
        g = g.reset_index()
        g["run"] = [self.run_of.get(o) for o in g["observations"]]
        return g.sort_values("run").reset_index(drop=True)


# ----------------------------------------------------------------------------------------------------
# Figure plumbing
# ----------------------------------------------------------------------------------------------------


@dataclass
class Drawn:
    """One drawn figure: the matplotlib figure, its title and a caption for a reader."""

    fig: Any
    title: str
    caption: str


@dataclass(frozen=True)
class Figure:
    """A registered figure: manifest id, report section, thesis reference, the function that draws it and
    the arguments it is drawn with, the results files it needs (paths in :mod:`hexpipe.results`) and an
    optional further check that returns why the results cannot support it (or None)."""

    id: str
    section: str
    thesis: str
    draw: Callable[..., Drawn]
    args: tuple = ()
    needs: tuple[str, ...] = ()
    check: Callable[["Results"], str | None] | None = None


@dataclass(frozen=True)
class Variants:
    """Figures made per row of the results (one residual plot per analysis stage): ``expand(res)`` yields
    ``(id, thesis, args, reason)`` with ``reason`` None when the figure can be drawn."""

    section: str
    draw: Callable[..., Drawn]
    needs: tuple[str, ...]
    expand: Callable[["Results"], list[tuple[str, str, tuple, str | None]]]


#: Every figure of the study, in registration order; :func:`figure` adds to it, :func:`plan` reads it.
REGISTRY: list[Figure | Variants] = []


def figure(
    id: str,
    section: str,
    thesis: str,
    *,
    args: tuple = (),
    needs: tuple[str, ...] = (),
    check: Callable[["Results"], str | None] | None = None,
):
    """Register the decorated ``fig_*`` function as figure ``id`` of report ``section``. Stacked decorators
    register one figure each (drawn with different ``args``), in the order they are written."""
    if section not in SECTIONS:
        raise ValueError(f"figure {id}: unknown section {section!r} (one of {sorted(SECTIONS)})")

    def register(fn: Callable[..., Drawn]) -> Callable[..., Drawn]:
        if any(f.id == id for f in REGISTRY if isinstance(f, Figure)):
            raise ValueError(f"figure {id} is registered twice")
        entry = Figure(id, section, thesis, fn, tuple(args), tuple(needs), check)
        # stacked decorators apply bottom-up: put this one before the function's entries made already
        first = next((i for i, f in enumerate(REGISTRY) if f.draw is fn), len(REGISTRY))
        REGISTRY.insert(first, entry)
        return fn

    return register


def figure_variants(section: str, *, needs: tuple[str, ...], expand):
    """Register the decorated function as a family of figures, one per item ``expand(res)`` yields."""

    def register(fn):
        REGISTRY.append(Variants(section, fn, tuple(needs), expand))
        return fn

    return register


def _needs_successes(res: "Results") -> str | None:
    return None if res.successes() is not None else "no test-path successes in cells.parquet"


def _needs_transformation(res: "Results") -> str | None:
    has = (res.root / L.analysis_table("scale_search")).is_file()
    return None if has and len(res.analysis("scale_search")) else "no transformation (transform: none)"


def _needs_follow(scenario: str):
    def check(res: "Results") -> str | None:
        ok = (res.table(L.FOLLOW_PATHS)["scenario"] == scenario).any()
        return None if ok else "no follow/follow.parquet for this scenario"

    return check


def _residual_figures(res: "Results") -> list[tuple[str, str, tuple, str | None]]:
    present = set(res.analysis("residuals")["stage"])
    out = []
    for row in res.analysis("stages").itertuples():
        fig_nos = STAGE_FIGS.get(row.stage, "—")
        reason = None
        if row.stage not in present:
            reason = "no residuals"
        elif row.df_resid <= 0:
            reason = "saturated model (no residual degrees of freedom)"
        out.append((f"residuals_{row.stage}", f"Figures {fig_nos}", (row.stage, row.label, fig_nos), reason))
    return out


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
    from hexpipe.config import preset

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
    from hexpipe import seeding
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
    check=_needs_successes,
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


# ----------------------------------------------------------------------------------------------------
# The designed experiment (thesis §5.2)
# ----------------------------------------------------------------------------------------------------


@figure("fig31_reward_histogram", "experiment", "Figure 31")
def fig_reward_histogram(res: Results) -> Drawn:
    """Fig. 31: histogram of the final average reward of every design cell."""
    y = res.cells[RESPONSE].to_numpy(float)
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.hist(y, bins=min(30, max(10, len(y) // 8)), color=BLUE, edgecolor="white")
    ax.axvline(np.median(y), color=RED, ls="--", lw=1.2, label=f"median {np.median(y):.0f}")
    ax.axvline(y.mean(), color="k", ls=":", lw=1.2, label=f"mean {y.mean():.0f}")
    ax.set_xlabel("final average reward (–)")
    ax.set_ylabel("number of training cells")
    ax.legend()
    fig.tight_layout()
    from scipy import stats

    skew = float(stats.skew(y)) if len(y) > 2 else float("nan")
    tail = (
        "a long left tail of failed learning runs (negative skew), as in the thesis"
        if skew < -0.5
        else ("no strong left tail" if skew > -0.5 else "")
    )
    caption = (
        f"Final average reward of all {len(y)} training cells ({res.cells['run'].nunique()} runs × "
        f"{res.cells.groupby('run').size().max()} replicants): range {y.min():.0f} to {y.max():.0f}, skewness "
        f"{skew:.2f} — {tail}."
    )
    return Drawn(fig, "Histogram of all final average rewards (thesis Fig. 31)", caption)


def main_effects_of(cells: pd.DataFrame, factors: list[str]) -> pd.DataFrame:
    """Per factor and level ("off", "on": the group's letter absent from or in ``observations``): mean
    final reward of ``cells``, SD, n and SE = SD/√n (thesis Fig. 32; also hexpipe.report.compare)."""
    rows = []
    for f in factors:
        on = cells["observations"].str.contains(f, regex=False).to_numpy()
        for sel, name in ((~on, "off"), (on, "on")):
            y = cells.loc[sel, RESPONSE].to_numpy(float)
            se = y.std(ddof=1) / math.sqrt(len(y)) if len(y) > 1 else np.nan
            rows.append({"factor": f, "level": name, "mean": y.mean(), "sd": y.std(ddof=1), "n": len(y), "se": se})
    return pd.DataFrame(rows)


def main_effects_table(res: Results) -> pd.DataFrame:
    """:func:`main_effects_of` the design cells of a results directory (thesis Fig. 32)."""
    return main_effects_of(res.cells.dropna(subset=["run"]), res.factors)


@figure("fig32_main_effects", "experiment", "Figure 32")
def fig_main_effects(res: Results) -> Drawn:
    """Fig. 32: mean final reward with each factor off and on, standard-error bars."""
    t = main_effects_table(res)
    k = len(res.factors)
    fig, axes = plt.subplots(1, k, figsize=(1.6 * k + 1, 4), sharey=True)
    for ax, f in zip(np.atleast_1d(axes), res.factors, strict=True):
        g = t[t["factor"] == f].set_index("level").loc[["off", "on"]]
        ax.errorbar([0, 1], g["mean"], yerr=g["se"], color=BLUE, marker="o", capsize=5, lw=1.5)
        ax.set_xticks([0, 1], ["off", "on"])
        ax.set_xlim(-0.4, 1.4)
        ax.set_title(f, fontsize=12, fontweight="bold")
        ax.set_xlabel(res.factor_names.get(f, f), fontsize=7)
        ax.axhline(res.cells[RESPONSE].mean(), color=GREY, ls=":", lw=0.8)
    np.atleast_1d(axes)[0].set_ylabel("mean final average reward (–)")
    fig.tight_layout()
    diff = {
        f: float(
            t[(t.factor == f) & (t.level == "on")]["mean"].iloc[0]
            - t[(t.factor == f) & (t.level == "off")]["mean"].iloc[0]
        )
        for f in res.factors
    }
    top = max(diff, key=lambda f: abs(diff[f]))
    neg = [f for f in res.factors if diff[f] < 0]
    caption = (
        "Mean final average reward of all cells with each observation group off and on; bars are ±1 standard "
        f"error (SD/√n, n = {int(t['n'].iloc[0])} cells per level); dotted: the grand mean. Largest effect: {top} "
        f"({res.factor_names.get(top, top)}), {diff[top]:+.1f} from off to on (the thesis found body tilt C "
        f"largest). Groups that lower the mean when switched on: {', '.join(neg) or 'none'}. Main effects alone "
        "ignore interactions; the regression below accounts for them."
    )
    return Drawn(fig, "Main effects of the seven observation groups (thesis Fig. 32)", caption)


@figure("stages_r2", "analysis", "Tables 19, 20, 22, 23", needs=(L.analysis_table("stages"),))
def fig_stage_r2(res: Results) -> Drawn:
    """Tables 19, 20, 22, 23 as a figure: R², adjusted R² and predicted R² of every model stage."""
    st = res.analysis("stages")
    fig, ax = plt.subplots(figsize=(9, 4))
    x = np.arange(len(st))
    for i, (col, lab, c) in enumerate(
        (("r2", "R²", BLUE), ("r2_adj", "adjusted R²", ORANGE), ("r2_pred", "predicted R²", GREEN))
    ):
        v = st[col].to_numpy(float) * 100
        bars = ax.bar(x + (i - 1) * 0.27, np.nan_to_num(v, nan=0.0), width=0.27, color=c, label=lab)
        for b, val in zip(bars, v, strict=True):
            ax.text(
                b.get_x() + b.get_width() / 2,
                max(b.get_height(), 0) + 1,
                "n/a" if not np.isfinite(val) else f"{val:.0f}",
                ha="center",
                fontsize=7,
            )
    import textwrap

    ax.set_xticks(x, [textwrap.fill(lab, 16) for lab in st["label"]], fontsize=8)
    ax.set_ylabel("percent of variance explained (%)")
    ax.set_ylim(min(0, np.nanmin(st[["r2", "r2_adj", "r2_pred"]].to_numpy(float)) * 100 - 5), 105)
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=3)
    fig.tight_layout()
    caption = (
        "R², adjusted R² and predicted R² (PRESS) of each model stage: all replicants, the best replicants of "
        "each run, the transformed response (when used), the reduced model, and the IQM models. The thesis "
        "found trimming the three worst replicants the biggest improvement (35 % → 73 % R²) and the reduced "
        "model the best predicted R² (72 %)."
    )
    return Drawn(fig, "Model fit at each stage of the analysis (thesis Tables 19, 20, 22, 23)", caption)


@figure("scale_search", "analysis", "Equation 23", check=_needs_transformation)
def fig_scale_search(res: Results) -> Drawn:
    """Eq. 23's scale s: R² of the full model on exp(Y/s) against s, and the chosen value."""
    c = res.analysis("scale_search")
    fig, ax = plt.subplots(figsize=(8, 3.8))
    ax.semilogx(c["scale"], c["r2"] * 100, color=BLUE, marker=".", ms=4)
    ch = c[c["chosen"]]
    if len(ch):
        ax.semilogx(ch["scale"], ch["r2"] * 100, "o", color=RED, ms=8, label=f"chosen s = {ch['scale'].iloc[0]:.4g}")
        ax.legend()
    ax.set_xlabel("scale s of the transformation Y' = exp(Y / s)")
    ax.set_ylabel("R² of the full model (%)")
    fig.tight_layout()
    caption = (
        "The response transformation Y' = exp(Y/s) (thesis eq. 23): R² of the full 32-term model on the best "
        "replicants for each scale s of a log grid refined by a bounded search. The thesis found s = 7500 for "
        "its rewards; ours are on a different scale, so s is searched rather than copied."
    )
    return Drawn(fig, "Choosing the transformation scale s", caption)


def _probability_axis(ax, r: np.ndarray):
    """Minitab-style normal probability plot: sorted residuals vs normal percentiles, fitted line."""
    from scipy import stats

    r = np.sort(r)
    n = len(r)
    p = (np.arange(1, n + 1) - 0.3) / (n + 0.4)  # Benard's median ranks (Minitab)
    z = stats.norm.ppf(p)
    ax.plot(r, z, "o", ms=3, color=BLUE)
    sd = r.std(ddof=1) if n > 1 else 1.0
    if sd > 0:
        lo, hi = r.min(), r.max()
        ax.plot([lo, hi], [(lo - r.mean()) / sd, (hi - r.mean()) / sd], color=RED, lw=1.2)
    ticks = [0.1, 1, 5, 10, 20, 30, 50, 70, 80, 90, 95, 99, 99.9]
    lim = max(abs(z[0]), abs(z[-1]), stats.norm.ppf(0.995)) + 0.2
    ax.set_ylim(-lim, lim)
    ax.set_yticks(stats.norm.ppf(np.array(ticks) / 100), [f"{t:g}" for t in ticks])
    ax.set_ylabel("percent")
    ax.set_xlabel("residual")


@figure_variants(
    "analysis", needs=(L.analysis_table("residuals"), L.analysis_table("stages")), expand=_residual_figures
)
def fig_residuals(res: Results, stage: str, label: str, fig_nos: str) -> Drawn:
    """Figs. 33–45: residuals of one model stage vs run order, histogram, normal probability, vs fits."""
    r = res.analysis("residuals")
    r = r[r["stage"] == stage].copy()
    st = res.analysis("stages").set_index("stage").loc[stage]
    resp = str(st.get("response", "Y"))
    fig, axes = plt.subplots(2, 2, figsize=(10, 7))
    ax = axes[0, 0]
    order = r.sort_values(["run", "replicant"]) if r["replicant"].notna().any() else r.sort_values("run")
    ax.plot(order["run"], order["residual"], "o", ms=3, color=BLUE, alpha=0.7)
    ax.axhline(0, color=RED, lw=1)
    ax.set_xlabel("run")
    ax.set_ylabel("residual")
    ax.set_title("(a) versus run order", fontsize=10)
    ax = axes[0, 1]
    from matplotlib.ticker import MaxNLocator

    ax.hist(r["residual"], bins=20, color=BLUE, edgecolor="white")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("residual")
    ax.set_ylabel("frequency")
    ax.set_title("(b) histogram", fontsize=10)
    ax = axes[1, 0]
    _probability_axis(ax, r["residual"].to_numpy(float))
    ax.set_title("(c) normal probability plot", fontsize=10)
    ax = axes[1, 1]
    ax.plot(r["fitted"], r["residual"], "o", ms=3, color=BLUE, alpha=0.7)
    ax.axhline(0, color=RED, lw=1)
    ax.set_xlabel(f"fitted value ({resp})")
    ax.set_ylabel("residual")
    ax.set_title("(d) versus fits", fontsize=10)
    fig.suptitle(f"{label}: residuals of {resp}", fontsize=12)
    fig.tight_layout()
    from scipy import stats

    rr = r["residual"].to_numpy(float)
    skew = float(stats.skew(rr)) if len(rr) > 2 else float("nan")
    caption = (
        f"Residuals of the {label.lower()} ({len(rr)} observations, {int(st['n_terms'])} terms, R² "
        f"{100 * st['r2']:.1f} %): (a) against run number — they should not trend; (b) histogram (20 bins); "
        f"(c) normal probability plot — points on the red line are normally distributed; (d) against the fitted "
        f"values — a horn shape means unequal variance. Skewness {skew:.2f}"
        + (" (a long left tail of outliers)." if skew < -1 else ".")
    )
    return Drawn(fig, f"Residual plots: {label} (thesis Figs. {fig_nos})", caption)


#: thesis figure numbers of each stage's residual plots
STAGE_FIGS = {
    "all_replicants": "33–34",
    "best_k": "36–39",
    "transformed": "40–41",
    "reduced": "42–45",
    "iqm_full": "—",
    "iqm_reduced": "— (beyond the thesis)",
}


def _final_response(res: Results) -> tuple[pd.DataFrame, str]:
    """Per kept cell: run, response of the final model and the ±1 factor levels."""
    r = res.analysis("residuals")
    r = r[r["stage"] == "reduced"][["run", "replicant", "response"]]
    levels = res.design.set_index("run")[res.factors]
    name = f"exp(Y / {res.scale:.4g})" if res.scale is not None else "final average reward"
    return r.join(levels, on="run"), name


@figure("fig46_interactions", "analysis", "Figure 46", needs=(L.analysis_table("residuals"),))
def fig_interactions(res: Results) -> Drawn:
    """Fig. 46: two-factor interaction plots as a lower-triangular matrix; final-model terms on white."""
    data, resp = _final_response(res)
    final_terms = set(res.model.get("terms", []))
    model_terms = set(res.model.get("model_order_terms", []))
    f = res.factors
    k = len(f)
    fig, axes = plt.subplots(
        k - 1, k - 1, figsize=(1.75 * (k - 1) + 1.5, 1.6 * (k - 1) + 0.8), sharex=True, sharey=True, squeeze=False
    )
    ylo, yhi = np.inf, -np.inf
    for i in range(k - 1):  # column: first factor
        for j in range(1, k):  # row: second factor
            ax = axes[j - 1, i]
            if j <= i:
                ax.set_visible(False)
                continue
            a, b = f[i], f[j]
            term = a + b
            for lev, col in ((-1, BLUE), (1, RED)):
                m = [data.loc[(data[a] == la) & (data[b] == lev), "response"].mean() for la in (-1, 1)]
                ax.plot([-1, 1], m, color=col, marker="o", ms=3, lw=1.2)
                ylo, yhi = min(ylo, np.nanmin(m)), max(yhi, np.nanmax(m))
            in_final = term in final_terms
            ax.set_facecolor("white" if in_final else "#d9d9d9")
            ax.grid(False)
            if term not in model_terms:
                alias = [t for t in res.design_obj.alias_chain(term)[1:] if t in model_terms]
                if alias:
                    ax.text(0.5, 0.05, f"= {alias[0]}", transform=ax.transAxes, ha="center", fontsize=6, color="0.3")
            ax.set_xticks([-1, 1], ["off", "on"], fontsize=7)
            ax.tick_params(axis="y", labelsize=6)
            ax.yaxis.get_offset_text().set_fontsize(6)
            if i > 0:  # shared y: the offset (e.g. "1e-5 + 1.0009") only where the tick labels are
                ax.yaxis.get_offset_text().set_visible(False)
            if i == 0:
                ax.set_ylabel(f"{b}", fontsize=11, fontweight="bold", rotation=0, labelpad=12)
            if j == k - 1:
                ax.set_xlabel(f"{a}", fontsize=11, fontweight="bold")
            for s in ax.spines.values():
                s.set_visible(True)
                s.set_color("k" if in_final else "0.6")
    pad = 0.05 * (yhi - ylo if np.isfinite(yhi - ylo) and yhi > ylo else 1.0)
    axes[0, 0].set_ylim(ylo - pad, yhi + pad)
    handles = [
        plt.Line2D([], [], color=BLUE, marker="o", label="second factor off"),
        plt.Line2D([], [], color=RED, marker="o", label="second factor on"),
    ]
    fig.legend(handles=handles, loc="upper right", bbox_to_anchor=(0.98, 0.98))
    fig.supylabel(f"mean {resp} (second factor: row)", fontsize=9)
    fig.supxlabel("level of the first factor (column)", fontsize=9)
    fig.subplots_adjust(left=0.12, right=0.98, bottom=0.1, top=0.95, wspace=0.08, hspace=0.1)
    inter = sorted((t for t in final_terms if len(t) == 2), key=lambda t: (f.index(t[0]), f.index(t[1])))
    higher = sorted(t for t in final_terms if len(t) > 2 and t.isupper())  # not a folded design's Block
    caption = (
        f"Interaction plots of every pair of observation groups: in the panel at column X and row Z, the mean "
        f"response of the final model ({resp}, best replicants) with X off and on, in blue with Z off and in red "
        f"with Z on. Parallel lines mean no interaction. White panels are the two-factor interactions kept in the "
        f"final model ({', '.join(inter) or 'none'}"
        + (f"; it also keeps {', '.join(higher)}" if higher else "")
        + "), grey ones were eliminated; '= XY' marks an interaction the fraction cannot separate from XY."
    )
    return Drawn(fig, "Two-factor interaction matrix (thesis Fig. 46)", caption)


# ----------------------------------------------------------------------------------------------------
# Predictions and validation (thesis §5.4)
# ----------------------------------------------------------------------------------------------------


@figure("predictions_top", "validation", "Table 25", needs=(L.analysis_table("predictions"),))
def fig_predictions(res: Results, n: int = 15) -> Drawn:
    """Table 25 as a figure: the best predicted combinations with their back-transformed 90 % CIs."""
    p = res.analysis("predictions").head(n).iloc[::-1]
    k = int(res.model.get("top_k_count", len(res.model.get("top_k", []))) or 3)
    fig, ax = plt.subplots(figsize=(8, 0.32 * len(p) + 1.5))
    y = np.arange(len(p))
    lo = p["reward_ci_lower"] if "reward_ci_lower" in p else p["reward"]
    hi = p["reward_ci_upper"] if "reward_ci_upper" in p else p["reward"]
    colours = [RED if r <= k else BLUE for r in p["rank"]]
    ax.hlines(y, lo, hi, color=colours, lw=2)
    ax.scatter(p["reward"], y, color=colours, zorder=3)
    if "design_run" in p:
        for yi, (_, row) in zip(y, p.iterrows(), strict=True):
            if not pd.isna(row["design_run"]):
                ax.text(hi.loc[row.name], yi, f"  run {int(row['design_run'])}", va="center", fontsize=7, color=GREY)
    ax.set_yticks(
        y, [f"{int(r)}. {res.label(o)}" for r, o in zip(p["rank"], p["observations"], strict=True)], fontsize=8
    )
    ax.set_xlabel("predicted final average reward (–)")
    fig.tight_layout()
    conf = float(res.model.get("confidence", 0.9))
    caption = (
        f"The {len(p)} best of all {2 ** len(res.factors)} observation combinations predicted by the final model, "
        f"with {100 * conf:.0f} % confidence intervals for the mean, back-transformed to reward units; the top "
        f"{k} (red) are the validation sets (thesis Table 25). Grey labels mark combinations that are design runs."
    )
    return Drawn(fig, "Predicted best observation sets (thesis Table 25)", caption)


@figure("validation_ranking", "validation", "Table 26", needs=(L.VALIDATION,))
def fig_validation(res: Results) -> Drawn:
    """Table 26 as a figure: best-k mean ± SE of every design run and validation set, ranked."""
    v = res.table(L.VALIDATION).iloc[::-1]
    fig, ax = plt.subplots(figsize=(8, 0.25 * len(v) + 1.5))
    y = np.arange(len(v))
    for yi, (_, row) in zip(y, v.iterrows(), strict=True):
        is_sol = not pd.isna(row["solution"])
        c = RED if is_sol else BLUE
        se = 0.0 if pd.isna(row["best_se"]) else row["best_se"]
        ax.errorbar(row["best_mean"], yi, xerr=se, fmt="o", color=c, ms=5 if is_sol else 4, capsize=2)
        if is_sol and np.isfinite(row["predicted_lower"]):
            pi = [row.get("predicted_pi_lower", np.nan), row.get("predicted_pi_upper", np.nan)]
            if np.isfinite(pi).all():  # the run-mean PI for this row's kept count (issue 25)
                ax.plot(pi, [yi + 0.3, yi + 0.3], color="0.6", lw=0.8)
            ax.plot([row["predicted_lower"], row["predicted_upper"]], [yi + 0.3, yi + 0.3], color="k", lw=1.2)
            ax.plot(row["predicted"], yi + 0.3, "D", color="k", ms=3.5)
            if np.isfinite(row.get("mean_model_scale", np.nan)):  # the validation mean on the model's scale
                ax.plot(row["mean_model_scale"], yi + 0.3, "o", mfc="none", color=RED, ms=5)
    labels = [
        f"{int(r)}. {lab} ({res.label(o)})" for r, lab, o in zip(v["rank"], v["label"], v["observations"], strict=True)
    ]
    ax.set_yticks(y, labels, fontsize=7)
    ax.set_xlabel("mean final average reward of the best replicants (–)")
    ax.plot([], [], color="k", marker="D", ms=4, label="model prediction with confidence interval")
    if "predicted_pi_lower" in v:
        ax.plot([], [], color="0.6", lw=0.8, label="run-mean prediction interval")
    if "mean_model_scale" in v:
        ax.plot([], [], "o", mfc="none", color=RED, label="solution's mean on the model's scale, s·ln mean exp(Y/s)")
    ax.plot([], [], "o", color=RED, label="predicted top sets (solutions), ±1 SE")
    ax.plot([], [], "o", color=BLUE, label="other runs, ±1 SE")
    ax.legend(loc="lower right", fontsize=7)
    fig.tight_layout()
    s = v[v["solution"].notna()]
    best_rank = int(s["rank"].min()) if len(s) else None
    caption = (
        "Every design run and validation set ranked by the mean final average reward of its best replicants "
        "(±1 SE); red: the predicted top sets, with the model's prediction and confidence interval in black, "
        "the run-mean prediction interval in grey and the set's mean on the model's scale (open red circle: "
        "what the prediction is compared with) (thesis Table 26). The best predicted set ranks "
        f"{best_rank} of {len(v)}" + (" — the model's prediction is validated." if best_rank == 1 else ".")
    )
    return Drawn(fig, "Validation: ranking of all runs and the predicted sets (thesis Table 26)", caption)


@figure("fig48_reward_vs_success", "validation", "Figure 48", check=_needs_successes)
def fig_reward_vs_success(res: Results) -> Drawn:
    """Fig. 48: per run, mean reward (all and best replicants) and the number of successful test paths."""
    s = res.summary().merge(res.successes()[["observations", "successes", "n_paths"]], on="observations")
    s = s.sort_values(["best_mean", "run"]).reset_index(drop=True)
    fig, ax = plt.subplots(figsize=(10, 4.5))
    x = np.arange(len(s))
    ax.plot(x, s["mean"], color=GREEN, marker="o", ms=3, label="mean final reward, all replicants")
    ax.plot(x, s["best_mean"], color=BLUE, marker="o", ms=3, label="mean final reward, best replicants")
    ax.set_xticks(x, [str(int(r)) for r in s["run"]], fontsize=7)
    ax.set_xlabel("design run (ascending best-replicant mean)")
    ax.set_ylabel("final average reward (–)")
    ax2 = ax.twinx()
    ax2.plot(x, s["successes"], color=ORANGE, marker="s", ms=3, label="successful test paths")
    ax2.set_ylabel(f"successful test paths (of {int(s['n_paths'].max())})", color=ORANGE)
    ax2.spines["right"].set_visible(True)
    ax2.grid(False)
    ax2.set_ylim(bottom=0)
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, loc="upper left")
    fig.tight_layout()
    from scipy import stats

    if s["successes"].nunique() > 1 and s["best_mean"].nunique() > 1:
        rho = stats.spearmanr(s["best_mean"], s["successes"]).statistic
        corr = f"Spearman rank correlation between best-replicant reward and successes: {rho:.2f}"
    else:  # a constant has no rank correlation: say why instead of printing nan
        col, what = ("successes", "number of successful test paths")
        if s["successes"].nunique() > 1:
            col, what = ("best_mean", "best-replicant reward")
        corr = f"No rank correlation: every run has the same {what} ({s[col].iloc[0]:g})"
    caption = (
        "For each design run, sorted by the mean final average reward of its best replicants: that mean (blue), "
        "the mean over all replicants (green, left axis) and the number of its test paths that reached the "
        f"success area (orange, right axis). {corr} — the thesis found the curves follow the same shape, so the "
        "reward measures the behaviour wanted."
    )
    return Drawn(fig, "Reward versus successful test paths across runs (thesis Fig. 48)", caption)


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


# ----------------------------------------------------------------------------------------------------
# Sensor cost (issue 18)
# ----------------------------------------------------------------------------------------------------


def _cost_panel(ax, t: pd.DataFrame, title: str, unit: str) -> None:
    from hexpipe.doe.costs import cheapest_as_good

    has_ci = "reward_ci_lower" in t
    good, bad = t[t["as_good"]], t[~t["as_good"]]
    for d, colour, name in (
        (bad, GREY, "not shown within the margin"),
        (good, BLUE, "as good (MCB within the margin)"),
    ):
        yerr = [d["reward"] - d["reward_ci_lower"], d["reward_ci_upper"] - d["reward"]] if has_ci else None
        ax.errorbar(d["cost"], d["reward"], yerr=yerr, fmt="o", ms=3, color=colour, alpha=0.6, lw=0.6, label=name)
    front = t[t["pareto"]].sort_values("cost")
    ax.step(front["cost"], front["reward"], where="post", color=RED, lw=1.2, label="Pareto front")
    ax.plot(front["cost"], front["reward"], "s", color=RED, ms=4, mfc="none")
    best, cheap = t.loc[t["fit"].idxmax()], cheapest_as_good(t)
    marks = [(best, "best")] + ([(cheap, "cheapest as good")] if cheap is not None else [])
    if "trained" in t:
        ax.plot(t.loc[~t["trained"], "cost"], t.loc[~t["trained"], "reward"], "x", color=GREY, ms=3, lw=0.5,
                label="predicted only (never trained)")  # fmt: skip
    for row, what in marks:
        ax.annotate(
            f"{label(row['observations'])} ({what})",
            (row["cost"], row["reward"]),
            xytext=(6, -14 if what == "best" else 8),
            textcoords="offset points",
            fontsize=8,
            arrowprops={"arrowstyle": "-", "lw": 0.6},
        )
    ax.set_xscale("symlog", linthresh=10)
    ax.set_xlabel(f"sensor cost ({unit})")
    ax.set_ylabel("predicted final average reward")
    ax.set_title(title, fontsize=10)


@figure("costs_pareto", "cost", "beyond the thesis", needs=(L.analysis_table("costs"), L.analysis_table("iqm_costs")))
def fig_costs(res: Results) -> Drawn:
    """Every set's predicted reward (with its interval) against its sensor cost; the Pareto front."""
    t, ti = res.analysis("costs"), res.analysis("iqm_costs")
    doc = res.model.get("costs", {})
    unit = doc.get("model", {}).get("unit", "")
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.8), sharey=False)
    _cost_panel(axes[0], t, "final model (thesis pipeline)", unit)
    _cost_panel(axes[1], ti, "IQM model (beyond the thesis)", unit)
    axes[0].legend(loc="lower right", fontsize=7)
    fig.tight_layout()
    m, q = doc.get("model", {}), doc.get("iqm", {})
    conf = float(res.model.get("confidence", 0.9))

    def named(s: dict, model: str) -> str:
        if "margin" not in s:
            return ""
        if s["cheapest_as_good"] is None:
            return f"{model}: best {label(s['best'])}; no set is certified within the margin. "
        kind = "trained" if s["cheapest_is_trained"] else "predicted only"
        return (
            f"{model}: best {label(s['best'])} ({s['best_cost']:g} {unit}, {s['best_reward']:.0f}); cheapest as good "
            f"{label(s['cheapest_as_good'])} ({kind}; {s['cheapest_cost']:g} {unit}, {s['cheapest_reward']:.0f}, "
            f"MCB lower bound {s['cheapest_lower']:.0f}). "
        )

    rule = (
        f"Blue: sets whose simultaneous {100 * m['confidence']:.0f} % MCB lower bound for their mean minus the best "
        f"other set's is at least −{m['margin']:g} (costs.margin): as good as the best. "
        if "margin" in m
        else ""
    )
    caption = (
        f"All {len(t)} observation sets: predicted final average reward against the cost of their sensors "
        f"(sum of the groups' costs in config costs:), with the model's {100 * conf:.0f} % "
        "confidence interval. Red: the Pareto front (no set costs less and predicts more). "
        + rule
        + "Crosses: sets that are not design runs (never trained). "
        + named(m, "Final model")
        + named(q, "IQM model")
    )
    return Drawn(
        fig, "Predicted reward against sensor cost: the Pareto front and the cheapest set as good as the best", caption
    )


# ----------------------------------------------------------------------------------------------------
# How the answer moves with training (issue 25: the anytime analysis, hexpipe.doe.budgets)
# ----------------------------------------------------------------------------------------------------


def _budget(res: Results, name: str) -> pd.DataFrame:
    return res.table(L.budget_table(name))


@figure("budget_effects", "budget", "beyond the thesis", needs=(L.budget_table("effects"), L.budget_table("changes")))
def fig_budget_effects(res: Results) -> Drawn:
    """Each main effect (all-replicants OLS on Y, reward units) with its interval against the training budget."""
    e, ch = _budget(res, "effects"), _budget(res, "changes").set_index("factor")
    budgets = sorted(e["budget"].unique())
    k = len(res.factors)
    fig, ax = plt.subplots(figsize=(9, 4.8))
    cmap = plt.get_cmap("tab10")
    span = (budgets[-1] - budgets[0]) or 1
    for i, f in enumerate(res.factors):
        g = e[e["factor"] == f].sort_values("budget")
        dx = (i - (k - 1) / 2) * 0.012 * span
        style = "-" if bool(ch.loc[f, "significant"]) else "--"
        ax.errorbar(
            g["budget"] + dx,
            g["effect"],
            yerr=[g["effect"] - g["ci_lower"], g["ci_upper"] - g["effect"]],
            color=cmap(i % 10),
            marker="o",
            ms=4,
            capsize=3,
            lw=1.3,
            ls=style,
            label=f"{f} (change p_holm {ch.loc[f, 'p_holm']:.2g})",
        )
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xticks(budgets)
    ax.set_xlabel("training episodes (budget)")
    ax.set_ylabel("main effect on the final average reward (on − off)")
    ax.legend(fontsize=7, ncol=2, loc="best")
    fig.tight_layout()
    conf = float(e["confidence"].iloc[0])
    changing = ch.index[ch["significant"]].tolist()
    alpha = float(ch["alpha"].iloc[0])
    caption = (
        f"The study re-analysed at {', '.join(map(str, budgets))} episodes from its own learning curves (a cell's "
        "response at e episodes is the mean return of the window ending at e). Each point is a main effect of the "
        f"all-replicants model on the raw reward (2 × coefficient) with its {100 * conf:.0f} % t interval. "
        f"Solid lines: factors whose effect changes with the budget (Hotelling test on each cell's changes between "
        f"budgets, Holm over the factors, α = {alpha:g}): {', '.join(changing) or 'none'}; dashed: no significant "
        "change, which does not show that the effect is stable."
    )
    return Drawn(fig, "Main effects against the training budget", caption)


@figure(
    "budget_terms",
    "budget",
    "beyond the thesis",
    needs=(L.budget_table("terms"), L.budget_table("top_k"), L.budget_table("summary")),
)
def fig_budget_terms(res: Results) -> Drawn:
    """Which terms the final model keeps at each budget (filled: p ≤ α), and the top sets beneath."""
    from hexpipe.doe.budgets import findings

    t, top, s = _budget(res, "terms"), _budget(res, "top_k"), _budget(res, "summary")
    budgets = sorted(s["budget"].unique())
    order = list(dict.fromkeys(t.sort_values(["order", "term"], kind="stable")["term"]))
    fig, ax = plt.subplots(figsize=(1.4 * len(budgets) + 3, 0.3 * len(order) + 2.4))
    for j, b in enumerate(budgets):
        g = t[t["budget"] == b].set_index("term")
        for i, term in enumerate(order):
            if term in g.index:
                sig = bool(g.loc[term, "significant"])
                ax.scatter(j, i, s=90, color=BLUE if sig else "white", edgecolor=BLUE, zorder=3)
        sets = top[top["budget"] == b].sort_values("solution")["observations"]
        ax.text(j, len(order) + 0.4, "\n".join(res.label(o) for o in sets), ha="center", va="top", fontsize=7)
    ax.set_xticks(range(len(budgets)), [str(b) for b in budgets])
    ax.set_yticks(range(len(order)), order, fontsize=8)
    ax.set_ylim(len(order) + 0.4 + 0.5 * len(top["solution"].unique()), -0.7)
    ax.set_xlim(-0.6, len(budgets) - 0.4)
    ax.set_xlabel("training episodes (budget); beneath: the top sets")
    ax.grid(False)
    fig.tight_layout()
    fd = findings(s, t, top, _budget(res, "changes"))
    caption = (
        "The final (reduced) model at each budget: a filled circle is a term with p ≤ α, an open one a term kept "
        "although not significant (main effects always stay; hierarchy keeps parts of kept interactions). "
        f"In every budget's model: {', '.join(fd['always']) or 'none'}; in only some: "
        f"{', '.join(fd['sometimes']) or 'none'}. The top sets "
        + ("are the same at every budget." if fd["top_same"] else f"last changed at {fd['top_since']} episodes.")
    )
    return Drawn(fig, "Final-model terms and top sets at each training budget", caption)


# ----------------------------------------------------------------------------------------------------
# Path following (thesis §5.5)
# ----------------------------------------------------------------------------------------------------


#: a goal line counts as reached when the body comes within this lateral distance of it (m): a quarter of
#: the alternating scenario's 1 m lane spacing, about a third of the body's length
REACHED_M = 0.25


def tracking_table(path: pd.DataFrame, goals: pd.DataFrame) -> pd.DataFrame:
    """Per goal segment the path followed (m, s): its duration, the mean and largest distance of the body
    from that segment's goal line, the signed lateral offset at the segment's end (+ = left of the line's
    direction) and whether the body came within :data:`REACHED_M` of it. Segments never reached have no
    row."""
    rows = []
    for seg, d in path.sort_values("t").groupby("segment", sort=True):
        goal = goals.loc[goals["segment"] == seg].iloc[0]
        c, s_ = math.cos(goal["direction"]), math.sin(goal["direction"])
        lateral = (d["y"] - goal["point_y"]) * c - (d["x"] - goal["point_x"]) * s_
        rows.append({
            "segment": int(seg), "seconds": float(d["t"].iloc[-1] - d["t"].iloc[0]),
            "mean_abs_offset": float(lateral.abs().mean()), "max_abs_offset": float(lateral.abs().max()),
            "final_offset": float(lateral.iloc[-1]), "reached": bool((lateral.abs() <= REACHED_M).any()),
        })  # fmt: skip
    cols = ["segment", "seconds", "mean_abs_offset", "max_abs_offset", "final_offset", "reached"]
    return pd.DataFrame(rows, columns=cols)


def tracking_sentence(track: pd.DataFrame, upper: str, lower_case: bool) -> str:
    """The caption's facts: each segment's mean distance from its goal line and the final offset."""
    if track.empty:
        return "The path has no points."
    names = [(upper[i].lower() if lower_case else upper[i]) for i in track["segment"]]
    per = ", ".join(f"{n} {v:.2f} m" for n, v in zip(names, track["mean_abs_offset"], strict=True))
    last = track.iloc[-1]
    return (
        f"Mean distance from the goal line per segment: {per}; {int(track['reached'].sum())} of {len(track)} "
        f"segments reached (within {REACHED_M:g} m of their line); final lateral offset {last['final_offset']:+.2f} m."
    )


@figure(
    "fig49_follow_alternating",
    "deployment",
    "Figure 49",
    args=("alternating", 49),
    needs=(L.FOLLOW_PATHS, L.FOLLOW_GOALS),
    check=_needs_follow("alternating"),
)
@figure(
    "fig50_follow_sweep",
    "deployment",
    "Figure 50",
    args=("sweep", 50),
    needs=(L.FOLLOW_PATHS, L.FOLLOW_GOALS),
    check=_needs_follow("sweep"),
)
def fig_follow(res: Results, scenario: str, fig_no: int) -> Drawn:
    """Figs. 49–50: the agent's path with the goal lines and the points where the goal switched."""
    path = res.table(L.FOLLOW_PATHS)
    goals = res.table(L.FOLLOW_GOALS)
    p = path[path["scenario"] == scenario].sort_values("t")
    g = goals[goals["scenario"] == scenario].sort_values("segment").reset_index(drop=True)
    fig, ax = plt.subplots(figsize=(9, 5.5) if scenario == "sweep" else (10, 4.5))
    xs = np.concatenate([p["x"], g["point_x"], g["switch_x"].dropna()])
    ys = np.concatenate([p["y"], g["point_y"], g["switch_y"].dropna()])
    mx = 0.08 * max(np.ptp(xs), np.ptp(ys), 1.0)
    cmap = plt.get_cmap("tab10")
    upper = "ABCDEFGHIJKLMNOPQRSTUVWXYZ"
    seen: dict[tuple, int] = {}
    for i, row in g.iterrows():
        key = (round(row["point_x"], 6), round(row["point_y"], 6), round(row["direction"], 6))
        if scenario == "alternating":
            key = (round(row["point_y"], 6), round(row["direction"], 6))
        first = key not in seen
        line_no = seen.setdefault(key, len(seen))
        col = cmap((line_no if scenario == "alternating" else i) % 10)
        if first:
            name = f"goal line {line_no + 1}" if scenario == "alternating" else f"goal {upper[i].lower()}"
            ax.axline(
                (row["point_x"], row["point_y"]),
                (row["point_x"] + math.cos(row["direction"]), row["point_y"] + math.sin(row["direction"])),
                color=col,
                ls="--",
                lw=1.2,
                label=name,
            )
        # thesis Fig. 49 labels every point where a goal was set, the start included (A, C, E: line 1);
        # Fig. 50 labels each switch with the letter of the goal it switches to (b, c, ...)
        show = np.isfinite(row["switch_x"]) and (i > 0 or scenario == "alternating")
        if show:
            ax.plot(
                row["switch_x"],
                row["switch_y"],
                "o",
                color=col if scenario == "sweep" else RED,
                ms=7,
                mec="k",
                zorder=5,
            )
            tag = upper[i] if scenario == "alternating" else upper[i].lower()
            ax.annotate(
                tag,
                (row["switch_x"], row["switch_y"]),
                xytext=(5, 6),
                textcoords="offset points",
                fontsize=9,
                fontweight="bold",
            )
    ax.plot(p["x"], p["y"], color=BLUE, lw=2, label="hexapod body path", zorder=3)
    ax.plot(p["x"].iloc[0], p["y"].iloc[0], "s", color="k", ms=6, label="start", zorder=4)
    ax.set_xlim(xs.min() - mx, xs.max() + mx)
    ax.set_ylim(ys.min() - mx, ys.max() + mx)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="best", fontsize=7)
    fig.tight_layout()
    n_sw = int(g["switch_x"].iloc[1:].notna().sum())
    dur = float(p["t"].iloc[-1]) if len(p) else 0.0
    track = tracking_table(p, g)
    facts = tracking_sentence(track, upper, lower_case=scenario == "sweep")
    if scenario == "alternating":
        lanes = sorted(set(np.round(g["point_y"], 3)))
        # "weaves" only when the body reached at least two successive goal lines of different lanes
        lane_of = dict(zip(g["segment"], np.round(g["point_y"], 3), strict=True))
        reached = [lane_of[int(sg)] for sg in track.loc[track["reached"], "segment"]]
        weaves = any(a != b for a, b in zip(reached, reached[1:], strict=False))
        verdict = (
            "The body reached lines of both lanes in turn: it weaves between them."
            if weaves
            else "It did not reach lines of both lanes in turn, so it does not weave between them."
        )
        caption = (
            "The trained agent follows a goal line that alternates between "
            f"y = {' and y = '.join(f'{v:g} m' for v in lanes)} "
            f"(dashed). Red points mark where a goal was set: A at the start and C, E, … to line 1, B, D, … to "
            f"line 2 ({n_sw} switches, by position along x, in {dur:.0f} s). {facts} {verdict}"
        )  # fmt: skip
        title = f"Path following: alternating goal lines (thesis Fig. {fig_no})"
    else:
        caption = (
            f"A counter-clockwise sweeping turn split into {len(g)} straight goal segments (dashed, in order a, b, …); "
            f"the goal switched {n_sw} times when the body passed the end of its segment (points, coloured like the "
            f"goal they switch to) in {dur:.0f} s. Unlike the thesis, switching is by position along the path, not "
            f"time. {facts}" + ("" if n_sw else " The agent never reached the end of the first segment.")
        )
        title = f"Path following: a sweeping turn as goal segments (thesis Fig. {fig_no})"
    return Drawn(fig, title, caption)


# ----------------------------------------------------------------------------------------------------
# Planning, drawing, manifest
# ----------------------------------------------------------------------------------------------------


def plan(res: Results, cpg: bool = True) -> tuple[list[Figure], list[str]]:
    """The registered figures this results directory supports (in report-section order), and one line
    per figure skipped and why."""
    order = {name: i for i, name in enumerate(SECTIONS)}
    specs: list[Figure] = []
    skipped: list[str] = []
    for entry in sorted(REGISTRY, key=lambda f: order[f.section]):  # stable: registration order within
        if entry.section == "cpg" and not cpg:
            continue
        missing = [rel for rel in entry.needs if not (res.root / rel).is_file()]
        if isinstance(entry, Variants):
            if missing:
                skipped.append(f"{entry.draw.__name__}: no {', '.join(missing)}")
                continue
            for id_, thesis, args, reason in entry.expand(res):
                if reason is None:
                    specs.append(Figure(id_, entry.section, thesis, entry.draw, args))
                else:
                    skipped.append(f"{id_}: {reason}")
            continue
        reason = f"no {', '.join(missing)}" if missing else (entry.check(res) if entry.check else None)
        (skipped.append(f"{entry.id}: {reason}") if reason else specs.append(entry))
    return specs, skipped


def draw_all(res: Results, out: str | Path, cpg: bool = True, verbose: bool = True) -> list[dict[str, Any]]:
    """Draw every planned figure into ``out`` (PNG + SVG) and write ``out/figures.json``; return the manifest."""
    import time

    out = Path(out)
    specs, skipped = plan(res, cpg=cpg)
    manifest = []
    for spec in specs:
        t0 = time.perf_counter()
        drawn = spec.draw(res, *spec.args)
        try:
            png, svg = atomic.save_figure(drawn.fig, out / spec.id)
        finally:
            plt.close(drawn.fig)
        manifest.append(
            {
                "id": spec.id,
                "title": drawn.title,
                "caption": drawn.caption,
                "png": png.name,
                "svg": svg.name,
                "section": spec.section,
                "thesis": spec.thesis,
            }
        )
        if verbose:
            print(f"  {spec.id:28s} {time.perf_counter() - t0:5.1f} s  {drawn.title}")
    for line in skipped:
        print(f"  skipped {line}")
    atomic.write_json(manifest, out / Path(L.MANIFEST).name)
    return manifest


def load_manifest(directory: str | Path) -> list[dict[str, Any]]:
    """Read ``figures.json`` and check every figure it names exists."""
    d = Path(directory)
    p = d / Path(L.MANIFEST).name
    if not p.is_file():
        raise FileNotFoundError(f"figure manifest not found: {p} (run `hexpipe figures` first)")
    manifest = atomic.read_json(p)
    for entry in manifest:
        for key in ("png", "svg"):
            if not (d / entry[key]).is_file():
                raise FileNotFoundError(f"{p} names {entry[key]}, which is missing (rerun `hexpipe figures`)")
    return manifest


def load_results(results: str | Path, config: str | Path | None = None) -> Results:
    """A :class:`Results` for ``results`` with its config (default ``results/config.yaml``)."""
    from hexpipe.config import load_config

    results = Path(results)
    if not results.is_dir():
        raise FileNotFoundError(f"results directory not found: {results}")
    cfg_path = Path(config) if config else results / L.CONFIG
    if not cfg_path.is_file():
        raise FileNotFoundError(f"config not found: {cfg_path}")
    return Results(results, load_config(cfg_path))


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--results", required=True, type=Path, help="results directory (results/<preset>)")
    p.add_argument("--config", type=Path, default=None, help="effective config (default RESULTS/config.yaml)")
    p.add_argument("--out", type=Path, default=None, help="output directory (default RESULTS/figures)")
    p.add_argument("--no-cpg", action="store_true", help="skip the CPG/environment figures (7–18, 24)")


def run(args: argparse.Namespace) -> int:
    import time

    t0 = time.perf_counter()
    res = load_results(args.results, args.config)
    out = args.out or (Path(args.results) / L.FIGURES)
    manifest = draw_all(res, out, cpg=not args.no_cpg)
    print(f"hexpipe figures: {len(manifest)} figures in {time.perf_counter() - t0:.1f} s -> {out}/figures.json")
    return 0


# The thesis's chapter-3 figures and tables (robot, mapping, reward, normalisations, networks; issue 30)
# register themselves here, after the registry exists.
from hexpipe.report import figures_model as _figures_model  # noqa: E402, F401

# rliable-style uncertainty: bootstrap bands on learning curves, a performance profile (issue 29)
from hexpipe.report import figures_uncertainty as _figures_uncertainty  # noqa: E402, F401
