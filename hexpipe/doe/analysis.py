"""The designed-experiment analysis (SPEC §7, thesis §5.2–5.4), Minitab-equivalent, on statsmodels OLS.

Input: one row per training cell with ``observations`` (the letters switched on, ``""`` for none),
``replicant`` and ``final_average_reward``; extra columns are carried along and ignored. Cells are
matched to design runs by their observation set. The steps, each a small function below:

1. :func:`run_summary` – per run: mean, SD and standard error over all replicants, and the same for the
   best ``k`` (thesis Table 17).
2. :func:`trim_worst` – drop the ``trim_worst`` lowest replicants of each run (thesis: 3 of 10), never
   leaving fewer than ``trim_min_keep``.
3. :func:`search_scale` – Y' = exp(Y/s): ``s`` fixed, or chosen on a log grid refined by a bounded
   scalar search to maximise R² of the full model; the curve is reported.
4. :func:`fit_model` – OLS in coded ±1 units: effect = 2·coefficient, SE, t, p, VIF; R², adjusted R²,
   predicted R² (PRESS from the hat matrix).
5. :func:`backward_eliminate` – drop the removable term of highest p while that p > α and refit; main
   effects are never removed; a term that is part of a kept higher-order term is not removable
   (hierarchy). Every step is recorded.
6. :func:`stage_table` – R², adjusted R², predicted R² per stage (thesis Tables 19, 20, 22, 23).
7. :func:`prediction_table` – all 2^k combinations from the final model with confidence intervals for
   the mean and prediction intervals for one new cell, back-transformed Y = s·ln(Y'), ranked; the top
   ``top_k`` are the validation sets (thesis Table 25).
8. :func:`iqm_table` / :func:`iqm_factor_table` – interquartile mean per run and per factor level with
   stratified-bootstrap 95 % intervals (:mod:`hexpipe.doe.robust`), and the same model fitted to the run
   IQMs (:func:`fit_known_variance`: OLS with the bootstrap variances as known error variances, z-tests),
   untransformed, reduced by the same rule.

The validation table (thesis Table 26) is :mod:`hexpipe.doe.validation`.

``hexpipe analyze --cells CELLS.parquet --config config/design.yaml --out DIR`` writes into DIR:
``run_summary``, ``stages``, ``terms_<stage>`` for each stage, ``elimination``, ``scale_search``,
``predictions``, ``top_k``, ``iqm``, ``iqm_factors``, ``iqm_predictions``, ``residuals`` (all
``.parquet``) and ``model.json``. Stages: ``all_replicants``, ``best_k``, ``transformed`` (absent when
``transform: none``), ``reduced``, ``iqm_full``, ``iqm_reduced``.

``hexpipe predict --coefficients FILE.json [--scale S|none] [--top N] [--out FILE]`` ranks all
combinations from a coefficient table (a ``model.json`` or a plain ``{"term": coefficient}`` JSON), so a
published model such as thesis eq. 26 can be checked without the data.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
import pandas as pd
import statsmodels.api as sm
from scipy import integrate, optimize, stats

from hexpipe.doe import robust
from hexpipe.doe.costs import Rule as CostRule
from hexpipe.doe.costs import cost_table, costs_from_config
from hexpipe.doe.costs import sentence as cost_sentence
from hexpipe.doe.costs import summary as cost_summary
from hexpipe.doe.design import BLOCK, CONSTANT, Design, canonical_observations, design_from_config

RESPONSE = "final_average_reward"
STAGE_LABELS = {
    "all_replicants": "All replicants model",
    "best_k": "Best {k} replicants model",
    "transformed": "Model using transformed data",
    "reduced": "Final reduced model",
    "iqm_full": "Run IQMs, full model",
    "iqm_reduced": "Run IQMs, reduced model",
}
_CONSTANT_ALIASES = {"1", "i", "constant", "const", "intercept", ""}
_SCALE_GRID_POINTS = 61
_MAX_EXPONENT = 700.0  # exp(700) ~ 1e304: keep Y/s below this so exp cannot overflow


@dataclass(frozen=True)
class Settings:
    """The ``analysis:`` section of the config with its defaults."""

    trim_worst: int = 3
    trim_min_keep: int = 2
    transform: str = "exp"
    scale: float | str = "search"
    scale_bounds: tuple[float, float] = (100.0, 1.0e6)
    alpha: float = 0.05
    confidence: float = 0.90
    top_k: int = 3
    bootstrap_reps: int = 2000
    iqm_confidence: float = 0.95
    budgets: Any = "auto"  # read by hexpipe.doe.budgets (the anytime analysis), not by analyze
    pi_reference: str = "main_effects"  # the run-mean PI's run-mean variance: main_effects | reduced
    selection: str = "worst_case"  # hexpipe's intervals after elimination: worst_case (inflate kept terms) | none
    seed: int = 0

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> "Settings":
        a = dict(cfg.get("analysis", {}))
        if "scale_bounds" in a:
            a["scale_bounds"] = tuple(float(b) for b in a["scale_bounds"])
        s = cls(seed=int(cfg.get("base_seed", 0)), **a)
        if s.pi_reference not in ("main_effects", "reduced"):
            raise ValueError(f"analysis.pi_reference must be main_effects or reduced, got {s.pi_reference!r}")
        if s.selection not in ("worst_case", "none"):
            raise ValueError(f"analysis.selection must be worst_case or none, got {s.selection!r}")
        lo, hi = s.scale_bounds
        if not 0 < lo < hi:
            raise ValueError(f"analysis.scale_bounds must be 0 < low < high, got {list(s.scale_bounds)}")
        return s


# ----------------------------------------------------------------------------------------------------
# Cells
# ----------------------------------------------------------------------------------------------------


def prepare_cells(cells: pd.DataFrame, design: Design) -> pd.DataFrame:
    """Validate the cell table and attach each cell's design run and ±1 factor levels.

    Returns columns ``run, observations, replicant, y`` plus one column per factor, sorted by run then
    replicant. Refused: missing columns, missing rewards, an observation set that is not a design run,
    a design run without cells, and a (run, replicant) pair given twice.
    """
    missing = [c for c in ("observations", "replicant", RESPONSE) if c not in cells.columns]
    if missing:
        raise ValueError(f"cells table lacks column(s) {missing}; it has {list(cells.columns)}")
    table = design.table()
    run_of = dict(zip(table["observations"], table["run"], strict=True))
    obs = [canonical_observations(o, design.factors) for o in cells["observations"]]
    unknown = sorted({o for o in obs if o not in run_of}, key=lambda o: (len(o), o))
    if unknown:
        shown = ", ".join(repr(o) for o in unknown[:8])
        raise ValueError(f"observation set(s) not in the {design.runs}-run design: {shown}")
    y = pd.to_numeric(cells[RESPONSE], errors="coerce").to_numpy(dtype=float)
    if not np.isfinite(y).all():
        bad = [o for o, v in zip(obs, y, strict=True) if not np.isfinite(v)][:8]
        raise ValueError(f"{RESPONSE} missing or not finite for cells of {bad}")
    out = pd.DataFrame(
        {
            "run": [run_of[o] for o in obs],
            "observations": obs,
            "replicant": cells["replicant"].astype("int64").to_numpy(),
            "y": y,
        }
    )
    dup = out.duplicated(["run", "replicant"])
    if dup.any():
        first = out[dup].iloc[0]
        raise ValueError(f"replicant {first.replicant} of run {first.run} ({first.observations!r}) given twice")
    absent = sorted(set(table["run"]) - set(out["run"]))
    if absent:
        names = ", ".join(f"{r} ({table.observations[r - 1]!r})" for r in absent[:8])
        raise ValueError(f"{len(absent)} design run(s) have no cells: {names}")
    levels = table.set_index("run")[list(design.factors) + (["block"] if "block" in table else [])]
    out = out.join(levels, on="run")
    return out.sort_values(["run", "replicant"], kind="stable").reset_index(drop=True)


def n_dropped(n: int, trim_worst: int, min_keep: int) -> int:
    """How many of a run's ``n`` replicants are dropped: ``min(trim_worst, max(n - min_keep, 0))``."""
    return int(min(trim_worst, max(n - min_keep, 0)))


def trim_worst(cells: pd.DataFrame, trim: int, min_keep: int = 2) -> pd.DataFrame:
    """Drop the ``trim`` lowest-reward replicants of each run (ties: the lower replicant id goes first)."""

    def keep(group: pd.DataFrame) -> pd.DataFrame:
        ordered = group.sort_values(["y", "replicant"], kind="stable")
        return ordered.iloc[n_dropped(len(group), trim, min_keep) :]

    parts = [keep(g) for _, g in cells.groupby("run", sort=True)]
    return pd.concat(parts).sort_values(["run", "replicant"], kind="stable").reset_index(drop=True)


def run_summary(cells: pd.DataFrame, design: Design, trim: int, min_keep: int = 2) -> pd.DataFrame:
    """Thesis Table 17 and more: per run n, mean, SD, SE = SD/√n, and the same for the best replicants."""
    kept = trim_worst(cells, trim, min_keep)

    def describe(df: pd.DataFrame, prefix: str) -> pd.DataFrame:
        g = df.groupby("run")["y"]
        out = pd.DataFrame({f"{prefix}n": g.size(), f"{prefix}mean": g.mean(), f"{prefix}sd": g.std(ddof=1)})
        out[f"{prefix}se"] = out[f"{prefix}sd"] / np.sqrt(out[f"{prefix}n"])
        return out

    table = design.table().set_index("run")
    summary = table.join(describe(cells, "")).join(describe(kept, "best_"))
    return summary.reset_index()


# ----------------------------------------------------------------------------------------------------
# Model fitting
# ----------------------------------------------------------------------------------------------------


def block_column(levels: pd.DataFrame) -> np.ndarray:
    """The coded block of a folded design: -1 for the first half, +1 for the fold; 0 (the average of
    the blocks, as a prediction for a new set takes it) where ``levels`` has no ``block``."""
    if "block" not in levels:
        return np.zeros(len(levels))
    return np.where(levels["block"].to_numpy() == 1, -1.0, 1.0)


def term_column(levels: pd.DataFrame, term: str) -> np.ndarray:
    """The coded column of a term: the product of its factors' ±1 levels (ones for the constant)."""
    if term == CONSTANT:
        return np.ones(len(levels))
    if term == BLOCK:
        return block_column(levels)
    return np.prod([levels[c].to_numpy(dtype=float) for c in term], axis=0)


def model_matrix(levels: pd.DataFrame, terms: list[str]) -> pd.DataFrame:
    """Columns of ``terms`` (named by term) for the factor levels in ``levels``."""
    return pd.DataFrame({t: term_column(levels, t) for t in terms}, index=levels.index)


def hat_diagonal(X: np.ndarray) -> np.ndarray:
    """Leverages h_ii = diag(X (X'X)⁻¹ X'), computed as the row sums of Q² from X = QR."""
    q, _ = np.linalg.qr(np.asarray(X, dtype=float))
    return (q**2).sum(axis=1)


@dataclass
class Fit:
    """A least-squares fit of ``response`` on the coded ``terms``.

    ``cov`` is Cov(b); ``sigma2`` the variance of one new observation (for prediction intervals);
    ``test_df`` the Student-t degrees of freedom of tests and intervals (``None``: standard normal).
    ``rows`` says which run (and replicant) each response value belongs to. For cell-level fits
    ``result`` holds statsmodels' OLS results.
    """

    stage: str
    terms: list[str]
    rows: pd.DataFrame
    X: np.ndarray
    response: np.ndarray
    params: np.ndarray
    cov: np.ndarray
    sigma2: float
    test_df: float | None
    alpha: float = 0.05
    result: Any = None

    # -- sizes and fit statistics ---------------------------------------------------------------------
    @property
    def n(self) -> int:
        return len(self.response)

    @property
    def df_resid(self) -> int:
        return self.n - len(self.terms)

    @property
    def fitted(self) -> np.ndarray:
        return self.X @ self.params

    @property
    def resid(self) -> np.ndarray:
        return self.response - self.fitted

    @functools.cached_property
    def hat(self) -> np.ndarray:
        return hat_diagonal(self.X)

    @property
    def sse(self) -> float:
        return float(self.resid @ self.resid)

    @property
    def sst(self) -> float:
        return float(np.sum((self.response - self.response.mean()) ** 2))

    @property
    def r2(self) -> float:
        """R² = 1 − SSE/SST."""
        return 1 - self.sse / self.sst

    @property
    def r2_adj(self) -> float:
        """Adjusted R² = 1 − (1 − R²)(n − 1)/(n − p), p = number of terms incl. the constant."""
        return 1 - (1 - self.r2) * (self.n - 1) / self.df_resid if self.df_resid > 0 else math.nan

    @property
    def press(self) -> float:
        """PRESS = Σ (e_i / (1 − h_ii))², the leave-one-out residual sum of squares."""
        h = self.hat
        if np.any(h > 1 - 1e-10):
            return math.nan
        return float(np.sum((self.resid / (1 - h)) ** 2))

    @property
    def r2_pred(self) -> float:
        """Predicted R² = 1 − PRESS/SST."""
        return 1 - self.press / self.sst

    @property
    def s(self) -> float:
        """S = √sigma2: Minitab's S = √(SSE/(n − p)) for cell-level fits."""
        return math.sqrt(self.sigma2)

    # -- coefficients ---------------------------------------------------------------------------------
    @property
    def coefficients(self) -> dict[str, float]:
        return {t: float(b) for t, b in zip(self.terms, self.params, strict=True)}

    @property
    def se(self) -> np.ndarray:
        return np.sqrt(np.diag(self.cov))

    @property
    def tvalues(self) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.params / self.se

    @property
    def pvalues(self) -> dict[str, float]:
        """Two-sided p = 2·P(T > |t|), T ~ t(test_df) (or N(0, 1) when test_df is None)."""
        dist = stats.norm if self.test_df is None else stats.t(self.test_df)
        p = 2 * dist.sf(np.abs(self.tvalues))
        return {t: float(v) for t, v in zip(self.terms, p, strict=True)}

    def quantile(self, confidence: float) -> float:
        """The (1 + confidence)/2 quantile of the reference distribution."""
        q = (1 + confidence) / 2
        return float(stats.norm.ppf(q) if self.test_df is None else stats.t.ppf(q, self.test_df))

    # -- tables ---------------------------------------------------------------------------------------
    def term_table(self) -> pd.DataFrame:
        """Minitab's coded-coefficients table: term, order, effect (= 2·coef), coef, SE, t, p, VIF.

        VIF_j = [(X'X)⁻¹]_jj · Σ_i (x_ij − x̄_j)²; it is 1 for every term of a balanced orthogonal design.
        """
        xtx_inv = np.linalg.inv(self.X.T @ self.X)
        ss = ((self.X - self.X.mean(axis=0)) ** 2).sum(axis=0)
        p = self.pvalues
        table = pd.DataFrame(
            {
                "stage": self.stage,
                "term": self.terms,
                "order": [0 if t in (CONSTANT, BLOCK) else len(t) for t in self.terms],
                "effect": [
                    math.nan if t in (CONSTANT, BLOCK) else 2 * b for t, b in zip(self.terms, self.params, strict=True)
                ],
                "coef": self.params,
                "se_coef": self.se,
                "t": self.tvalues,
                "p": [p[t] for t in self.terms],
                "vif": [math.nan if t == CONSTANT else xtx_inv[j, j] * ss[j] for j, t in enumerate(self.terms)],
            }
        )
        table["significant"] = table["p"] <= self.alpha
        return table

    def summary(self) -> dict[str, Any]:
        return {
            "stage": self.stage,
            "n_obs": self.n,
            "n_terms": len(self.terms),
            "df_resid": self.df_resid,
            "S": self.s,
            "r2": self.r2,
            "r2_adj": self.r2_adj,
            "r2_pred": self.r2_pred,
            "press": self.press,
        }

    def residual_table(self) -> pd.DataFrame:
        """Per response value: stage, run, replicant (NA for run-level fits), observations, response,
        fitted, residual, leverage."""
        r = self.rows
        replicant = r["replicant"] if "replicant" in r else pd.Series(pd.NA, index=r.index)
        return pd.DataFrame(
            {
                "stage": self.stage,
                "run": r["run"].to_numpy(),
                "replicant": pd.array(replicant.to_numpy(), dtype="Int64"),
                "observations": r["observations"].to_numpy(),
                "response": self.response,
                "fitted": self.fitted,
                "residual": self.resid,
                "leverage": self.hat,
            }
        )

    def interval_frame(self, levels: pd.DataFrame, confidence: float, run_size: int | None = None) -> pd.DataFrame:
        """Fit, SE of fit, confidence interval for the mean and prediction interval at ``levels``; with
        ``run_size`` m also the prediction interval for the mean of a new run of m observations.

        For a cell-level fit the run-mean PI separates pure error from lack of fit
        (:func:`new_run_mean_variance`, :func:`error_components`); for a run-level fit (one estimate per
        run, e.g. the IQM model) it is the plain ``σ²/m + SE_fit²`` of :func:`intervals`."""
        X0 = model_matrix(levels, self.terms).to_numpy()
        frame = intervals(X0, self.params, self.cov, self.sigma2, self.quantile(confidence), run_size)
        if self.run_df is not None:
            frame = self._satterthwaite_intervals(X0, frame, confidence)
        if run_size is not None and self.result is not None:
            comp = self.error_components
            var = new_run_mean_variance(self, levels, run_size)
            q = float(stats.t.ppf((1 + confidence) / 2, comp.df_run_mean_pi))
            fit = frame["fit"].to_numpy()
            frame["pi_mean_lower"] = fit - q * np.sqrt(var)
            frame["pi_mean_upper"] = fit + q * np.sqrt(var)
        return frame

    #: terms that backward elimination tested and kept (:func:`backward_eliminate`; empty for a model fixed in
    #: advance): hexpipe's own intervals inflate their variances by :func:`selection_inflation` (issue 26)
    selected: tuple[str, ...] = ()

    def selection_factor(self, cov: np.ndarray | None = None) -> np.ndarray:
        """Per term, the factor on its variance in ``cov`` (default Cov(b)) after selection: κ of
        :func:`selection_inflation` for the :attr:`selected` terms, at the elimination's threshold c
        expressed in ``cov``'s standard errors (c·SE_test/SE_cov: a term kept at |b| ≥ c·SE_test is
        kept at |b| ≥ c′·SE_cov), 1 for every other term."""
        se_test = np.sqrt(np.diag(self.cov))
        se_cov = se_test if cov is None else np.sqrt(np.diag(np.asarray(cov, float)))
        c = self.quantile(1 - self.alpha)  # the elimination's two-sided α critical value
        return np.array(
            [selection_inflation(c * a / b, self.test_df) if t in self.selected and b > 0 else 1.0
             for t, a, b in zip(self.terms, se_test, se_cov, strict=True)]
        )  # fmt: skip

    def selection_cov(self, cov: np.ndarray | None = None) -> np.ndarray:
        """``cov`` (default Cov(b)) with each selected term's variance times κ (:meth:`selection_factor`)."""
        cov = np.array(self.cov if cov is None else cov, dtype=float)
        return cov + np.diag(np.diag(cov) * (self.selection_factor(cov) - 1.0))

    #: the fit whose residual gives the run-mean variance (:func:`error_components`): None = this fit;
    #: ``analyze`` sets the main-effects model for the reduced model (not shrunk by the elimination)
    pi_reference: "Fit | None" = None
    #: run-level fits with estimated per-run variances (fit_known_variance with ``run_df``): the variances
    #: and their degrees of freedom, for Welch–Satterthwaite intervals
    run_variance: np.ndarray | None = None
    run_df: np.ndarray | None = None

    def _satterthwaite_intervals(self, X0: np.ndarray, frame: pd.DataFrame, confidence: float) -> pd.DataFrame:
        """CI and PI of a run-level fit with estimated per-run variances v_i on df_i degrees of freedom:
        x₀'b = Σ c_i y_i with c = x₀'(X'X)⁻¹X', Var = Σ a_i v_i (CI: a_i = c_i²; PI of a new run's estimate:
        a_i = c_i² + 1/N, the new run's variance taken as mean(v)), each with the Welch–Satterthwaite
        df = (Σ a_i v_i)² / Σ (a_i v_i)²/df_i. A prediction at a design run of the saturated model rests on
        that run's variance alone (df_i), which a pooled df would overstate (issue 26)."""
        L = np.linalg.inv(self.X.T @ self.X) @ self.X.T  # b = L y
        c = X0 @ L
        # after selection a kept term's Var(b_j) = Σ_i L_ji² v_i counts κ_j times (selection_inflation)
        extra = (X0**2 * (self.selection_factor() - 1.0)) @ L**2
        v, d = self.run_variance, self.run_df
        fit = frame["fit"].to_numpy()
        q = (1 + confidence) / 2
        out = frame.copy()
        out["se_fit"] = np.sqrt((c**2 + extra) @ v)
        for name, a in (("ci", c**2 + extra), ("pi", c**2 + extra + 1.0 / len(v))):
            var = a @ v
            df = var**2 / ((a * v) ** 2 / d).sum(axis=1)
            half = stats.t.ppf(q, df) * np.sqrt(var)
            out[f"{name}_lower"], out[f"{name}_upper"] = fit - half, fit + half
        return out

    @functools.cached_property
    def error_components(self) -> "ErrorComponents":
        """Pure error and lack of fit of a cell-level fit (:func:`error_components`)."""
        return error_components(self, self.pi_reference)


@dataclass(frozen=True)
class ErrorComponents:
    """The residual of a cell-level fit split into pure error and lack of fit (on the response's scale).

    Cells of one run share the model's prediction, so SSE = SS_pe + SS_lof with
    SS_pe = Σ_runs Σ_cells (y − ȳ_run)² (df_pe = n − N runs, MS_pe the within-run variance) and
    SS_lof = SSE − SS_pe (df_lof = N − p). With n₀ = (n − Σm_i²/n)/(N − 1) (the run size m when balanced),
    E[MS_lof] = σ²_pe + n₀·σ²_lof. The estimates keep MS_lof/n₀ — the residual variance of the run means
    about the model, which estimates Var(a run's mean) = σ²_lof + σ²_pe/n₀ without assuming anything about
    the within-run spread — and split it: σ²_pe = min(MS_pe, MS_lof), σ²_lof = (MS_lof − σ²_pe)/n₀ ≥ 0.
    At m = n₀ the run-mean PI is then the OLS prediction interval of a fit to the run means (exact, t with
    df_lof, for a balanced design), also when the kept replicants are the best of more (trimming shrinks
    MS_pe, not MS_lof). When the model is saturated in the runs (df_lof = 0) lack of fit is not estimable:
    ``lack_of_fit_var`` is NaN, σ²_pe = MS_pe, and a run-mean PI assumes no lack of fit and, after
    trimming, understates the spread of a new run's kept mean (``lack_of_fit_estimable`` says which).
    """

    pure_error_var: float
    df_pure_error: int
    lack_of_fit_var: float
    df_lack_of_fit: int
    run_size: float
    lack_of_fit_estimable: bool
    within_run_var: float  # MS_pe
    cov_run_mean: np.ndarray  # Cov(b) with both components: σ²_pe(X'X)⁻¹ + σ²_lof(X'X)⁻¹X'ZZ'X(X'X)⁻¹

    @property
    def lof_var_used(self) -> float:
        return self.lack_of_fit_var if self.lack_of_fit_estimable else 0.0

    @property
    def df_run_mean_pi(self) -> float:
        """t degrees of freedom of the run-mean PI: df_lof where lack of fit is estimable, else df_pe."""
        return float(self.df_lack_of_fit if self.lack_of_fit_estimable else self.df_pure_error)

    def document(self) -> dict[str, Any]:
        return {
            "pure_error_var": self.pure_error_var,
            "df_pure_error": self.df_pure_error,
            "lack_of_fit_var": self.lack_of_fit_var if self.lack_of_fit_estimable else None,
            "df_lack_of_fit": self.df_lack_of_fit,
            "lack_of_fit_estimable": self.lack_of_fit_estimable,
            "within_run_var": self.within_run_var,
            "run_size_design": self.run_size,
            "df_run_mean_pi": self.df_run_mean_pi,
        }


def error_components(fit: Fit, reference: Fit | None = None) -> ErrorComponents:
    """Split a cell-level fit's residual into pure error and lack of fit (:class:`ErrorComponents`).

    With ``reference`` (a fit to the same cells and response, e.g. the main-effects model) MS_lof and
    df_lof come from the reference's residual while Cov(b) is the fit's own: a model reduced by backward
    elimination keeps the terms that happen to fit the run means' noise, so its own MS_lof is biased low
    and its run-mean PI under-covers (issue 26; docs/analysis.md, Calibration); the main effects
    are never eliminated, so their residual is not shrunk by the selection (conservative when real
    interactions exist: they count as lack of fit)."""
    run = fit.rows["run"].to_numpy()
    runs, inverse, sizes = np.unique(run, return_inverse=True, return_counts=True)
    y = fit.response
    means = np.bincount(inverse, weights=y) / sizes
    ss_pe = float(np.sum((y - means[inverse]) ** 2))
    ref = reference if reference is not None else fit
    if ref.n != fit.n or not np.allclose(ref.response, y):
        raise ValueError("error_components: the reference fit must use the same cells and response")
    n, n_runs, p = fit.n, len(runs), len(ref.terms)
    df_pe, df_lof = n - n_runs, n_runs - p
    ms_pe = ss_pe / df_pe if df_pe > 0 else fit.sigma2
    n0 = (n - float(np.sum(sizes.astype(float) ** 2)) / n) / (n_runs - 1) if n_runs > 1 else float(sizes[0])
    estimable = df_lof > 0 and df_pe > 0
    if estimable:
        ms_lof = max((ref.sse - ss_pe) / df_lof, 0.0)
        pe = min(ms_pe, ms_lof)
        lof = (ms_lof - pe) / n0
    else:
        pe, lof = ms_pe, math.nan
    xtx_inv = np.linalg.inv(fit.X.T @ fit.X)
    xz = np.zeros((len(fit.terms), n_runs))  # X'Z: per run, the sum of its cells' rows
    for j in range(n_runs):
        xz[:, j] = fit.X[inverse == j].sum(axis=0)
    cov = pe * xtx_inv + (lof if estimable else 0.0) * xtx_inv @ xz @ xz.T @ xtx_inv
    cov = fit.selection_cov(cov)  # the terms elimination kept count κ times (selection_inflation)
    return ErrorComponents(pe, int(df_pe), lof, int(df_lof), float(n0), bool(estimable), float(ms_pe), cov)


@functools.lru_cache(maxsize=1024)
def _selection_inflation(c: float, df: float | None) -> float:
    if df is None:
        return 1.0 + c * float(stats.norm.pdf(c)) / float(stats.norm.sf(c))
    w = stats.chi2(df, scale=1.0 / df)  # σ̂²/σ², independent of b
    lo, hi = w.ppf(1e-10), w.isf(1e-10)

    def kept(u: float) -> float:  # P(|Z| ≥ c√u)/2
        return float(stats.norm.sf(c * np.sqrt(u)))

    def square(u: float) -> float:  # E[Z²; |Z| ≥ c√u]/2
        return c * np.sqrt(u) * float(stats.norm.pdf(c * np.sqrt(u))) + kept(u)

    num = integrate.quad(lambda u: w.pdf(u) * square(u), lo, hi)[0]
    den = integrate.quad(lambda u: w.pdf(u) * kept(u), lo, hi)[0]
    return float(num / den)


def selection_inflation(c: float, df: float | None = None) -> float:
    """κ = E[Z² | |Z| ≥ c·√W], Z = (b − 0)/SE_b ~ N(0, 1), W = σ̂²/σ² ~ χ²_df/df independent of Z
    (W ≡ 1 when ``df`` is None: then κ = 1 + c·φ(c)/(1 − Φ(c)), 5.58 at c = 1.96).

    Backward elimination keeps an interaction when |t| = |b|/SE_b̂ ≥ c (the two-sided α critical value
    of the test's t(df)). For a term whose true coefficient is zero its kept estimate is no longer
    b ~ N(0, Var b) but that draw conditioned on being kept, whose mean square is κ·Var b (5.45 at
    df 64, 5.23 at df 24 for α 0.05). Over the true coefficient μ, E[(b − μ)² | kept] is largest at
    μ = 0 (for an orthogonal design, where each term's t does not depend on which others are kept), so
    κ·Var b bounds the kept term's error whatever its truth: exact for a spurious term, conservative for
    a real one (whose error is ~Var b). When the interval's variance is larger than the test's (the
    run-mean PI under lack of fit, where the cell-level test understates Var b), the same event is
    |b| ≥ c′·SE with c′ = c·SE_test/SE (:meth:`Fit.selection_factor`). hexpipe's intervals after
    elimination (run-mean PI, IQM CI and PI, the MCB cost answer) count it (``analysis.selection:
    worst_case``; issue 26; docs/analysis.md, "Intervals after elimination")."""
    c = round(abs(float(c)), 9)
    return _selection_inflation(c, None if df is None or not math.isfinite(df) else float(df))


def new_run_mean_variance(model: "Fit | Mapping[str, Any]", levels: pd.DataFrame, m: int | float) -> np.ndarray:
    """Var(mean of a new run of ``m`` replicants − its prediction) at each row of ``levels`` (±1 factor
    columns), on the model's response scale: σ²_lof + σ²_pe/m + x₀'Cov(b)x₀, Cov(b) with both error
    components (:class:`ErrorComponents`). ``model`` is a cell-level :class:`Fit` or a ``model.json``
    document (keys ``terms``, ``pure_error_var``, ``lack_of_fit_var``, ``cov_params_run_mean``).

    A power calculation for validation replicants can call it at any m; the run-mean PI in the
    predictions is ŷ ± t·√(this) at m = the kept replicants per run, t with ``df_run_mean_pi`` df.
    Caveat: with trimming, σ²_pe is the spread of the kept (best) replicants, so at an m other than the
    design's kept run size the split is approximate.
    """
    if not m > 0:
        raise ValueError(f"a new run needs at least one replicant, got m = {m}")
    if isinstance(model, Fit):
        comp = model.error_components
        terms, cov, pe, lof = model.terms, comp.cov_run_mean, comp.pure_error_var, comp.lof_var_used
    else:
        missing = [k for k in ("terms", "pure_error_var", "cov_params_run_mean") if k not in model]
        if missing:
            raise ValueError(f"model document lacks {missing} (written by hexpipe analyze since issue 26)")
        terms = [canonical_term(t) for t in model["terms"] if t != BLOCK]  # a block is 0 in a prediction
        cov = _cov_matrix(model["cov_params_run_mean"], terms, None)
        pe = float(model["pure_error_var"])
        lof = model.get("lack_of_fit_var")
        lof = 0.0 if lof is None or not np.isfinite(lof) else float(lof)
    X0 = model_matrix(levels, terms).to_numpy()
    se2 = np.einsum("ij,jk,ik->i", X0, cov, X0)
    return lof + pe / float(m) + se2


def _check_estimable(X: np.ndarray, terms: list[str], stage: str) -> np.ndarray:
    """Refuse a rank-deficient model matrix (from the QR decomposition); return the leverages."""
    q, r = np.linalg.qr(X)
    d = np.abs(np.diag(r))
    if d.size < len(terms) or d.min() <= 1e-9 * max(d.max(), 1.0):
        raise ValueError(f"{stage}: the model's {len(terms)} terms are not estimable from these data")
    return (q**2).sum(axis=1)


def fit_model(cells: pd.DataFrame, terms: list[str], response, stage: str, alpha: float = 0.05) -> Fit:
    """Cell-level OLS (statsmodels) of ``response`` on the coded ``terms``, as Minitab fits it.

    b = (X'X)⁻¹X'y, S² = SSE/(n − p), Cov(b) = S²(X'X)⁻¹, t-tests with n − p degrees of freedom.
    Refused: terms not estimable from the cells, or no residual degrees of freedom.
    """
    X = model_matrix(cells, terms)
    if len(cells) <= len(terms):
        raise ValueError(
            f"{stage}: {len(cells)} cells for {len(terms)} terms leaves no residual degrees of freedom; "
            "more replicants (or a lower model_order, or trim_worst 0) are needed"
        )
    y = np.asarray(response, dtype=float)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # rank deficiency is reported below, in words
        result = sm.OLS(y, X).fit()
    if result.model.rank < len(terms):
        raise ValueError(f"{stage}: the model's {len(terms)} terms are not estimable from these data")
    x = X.to_numpy()
    rows = cells[["run", "replicant", "observations"]].reset_index(drop=True)
    fit = Fit(
        stage, list(terms), rows, x, y, result.params.to_numpy(), result.cov_params().to_numpy(),
        float(result.mse_resid), float(result.df_resid), alpha, result,
    )  # fmt: skip
    fit.hat = np.einsum("ij,ji->i", x, result.model.pinv_wexog)  # h_ii = diag(X X⁺), X⁺ from the same SVD
    return fit


def fit_known_variance(
    runs: pd.DataFrame,
    terms: list[str],
    response,
    variance,
    stage: str,
    alpha: float = 0.05,
    df: float | None = None,
    run_df=None,
) -> Fit:
    """OLS of one estimate per run (e.g. its IQM) whose sampling variances ``variance`` are known.

    b = (X'X)⁻¹X'y with the sandwich Cov(b) = (X'X)⁻¹ X'VX (X'X)⁻¹, V = diag(variance); for a balanced
    ±1 design every coefficient's variance is mean(variance)/N. Tests and intervals use Student's t
    with ``df`` degrees of freedom (the variances are estimated: e.g. Σ(h_i − 1) over the runs), or the
    standard normal when ``df`` is None (variances truly known); ``sigma2`` (for prediction intervals of
    a new run's estimate) is mean(variance). This stays valid when the model is saturated (as many
    terms as runs), so the full model can be tested. With ``run_df`` (each variance's degrees of freedom)
    the CIs and PIs use Welch–Satterthwaite degrees of freedom per prediction (:meth:`Fit.interval_frame`).
    """
    X = model_matrix(runs, terms).to_numpy()
    hat = _check_estimable(X, terms, stage)
    v = np.asarray(variance, dtype=float)
    if not (np.isfinite(v).all() and v.mean() > 0):
        raise ValueError(f"{stage}: the run estimates need positive, finite variances")
    y = np.asarray(response, dtype=float)
    xtx_inv = np.linalg.inv(X.T @ X)
    params = xtx_inv @ X.T @ y
    cov = xtx_inv @ (X.T * v) @ X @ xtx_inv
    rows = runs[["run", "observations"]].reset_index(drop=True)
    if df is not None and not df > 0:
        raise ValueError(f"{stage}: the run estimates' variances have no degrees of freedom (df = {df})")
    fit = Fit(stage, list(terms), rows, X, y, params, cov, float(v.mean()), None if df is None else float(df), alpha)
    fit.hat = hat
    if run_df is not None:
        rd = np.asarray(run_df, dtype=float)
        if rd.shape != v.shape or not (rd > 0).all():
            raise ValueError(f"{stage}: every run estimate needs positive degrees of freedom")
        fit.run_variance, fit.run_df = v, rd
    return fit


def intervals(
    X0: np.ndarray, beta: np.ndarray, cov: np.ndarray, sigma2: float, q: float, run_size: int | None = None
) -> pd.DataFrame:
    """ŷ₀ = x₀'b; SE_fit = √(x₀' Cov(b) x₀); CI = ŷ₀ ± q·SE_fit; PI = ŷ₀ ± q·√(σ² + SE_fit²); with a
    run size m, the prediction interval for the mean of m new observations, ŷ₀ ± q·√(σ²/m + SE_fit²).

    ``q`` is the (1 + confidence)/2 quantile of Student's t with the residual degrees of freedom (or
    of the normal); σ² the variance of one new observation (S² for OLS). The CI is for the model's mean
    response at x₀ (Minitab's "CI", the thesis's Table 25 interval); a validation run's mean of m new
    replicants also carries their own noise, which only the run-mean PI covers.
    """
    fit = X0 @ beta
    se = np.sqrt(np.einsum("ij,jk,ik->i", X0, cov, X0))
    half_pi = q * np.sqrt(sigma2 + se**2)
    out = {
        "fit": fit,
        "se_fit": se,
        "ci_lower": fit - q * se,
        "ci_upper": fit + q * se,
        "pi_lower": fit - half_pi,
        "pi_upper": fit + half_pi,
    }
    if run_size is not None:
        half = q * np.sqrt(sigma2 / int(run_size) + se**2)
        out.update(pi_mean_lower=fit - half, pi_mean_upper=fit + half)
    return pd.DataFrame(out)


# ----------------------------------------------------------------------------------------------------
# Transformation
# ----------------------------------------------------------------------------------------------------


def exp_transform(y, scale: float) -> np.ndarray:
    """Y' = exp(Y / s) (thesis eq. 23, s = 7500 there)."""
    return np.exp(np.asarray(y, dtype=float) / scale)


def back_transform(y_prime, scale: float | None) -> np.ndarray:
    """Y = s·ln(Y'); NaN where Y' ≤ 0 (e.g. a lower interval bound below zero). Identity for None."""
    y_prime = np.asarray(y_prime, dtype=float)
    if scale is None:
        return y_prime
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(y_prime > 0, scale * np.log(np.where(y_prime > 0, y_prime, 1.0)), np.nan)


def r2_of_scale(q: np.ndarray, y: np.ndarray, scale: float) -> float:
    """R² of the full model for Y' = exp(Y/s), given Q of the model matrix's QR decomposition.

    exp(Y/s − c) is used with c = max(Y)/s: R² does not change when Y' is multiplied by a constant, and
    the shift keeps exp from overflowing.
    """
    z = y / scale
    yt = np.exp(z - z.max())
    resid = yt - q @ (q.T @ yt)
    return 1 - float(resid @ resid) / float(((yt - yt.mean()) ** 2).sum())


def profile_loglik_of_scale(q: np.ndarray, y: np.ndarray, scale: float) -> float:
    """Box–Cox-style profile log-likelihood of s for the full model on Y' = exp(Y/s), up to a constant:
    ℓ(s) = −(n/2)·ln SSE(s) + Σ ln |dY'/dY| = −(n/2)·ln SSE(s) + Σ Y/s − n·ln s.

    The Jacobian makes ℓ comparable across s (the likelihood of the *untransformed* Y); ℓ does not change
    when Y' is multiplied by a constant, so exp(Y/s − max Y/s) is used (SSE scaled by exp(−2·max Y/s)).
    """
    z = y / scale
    shift = z.max()
    yt = np.exp(z - shift)
    resid = yt - q @ (q.T @ yt)
    n = len(y)
    sse = float(resid @ resid)
    if sse <= 0:
        return -math.inf
    return -0.5 * n * (math.log(sse) + 2 * shift) + float(z.sum()) - n * math.log(scale)


def search_scale(cells: pd.DataFrame, terms: list[str], bounds: tuple[float, float], criterion: str = "r2"):
    """Choose s in ``bounds`` maximising R² of the full model on exp(Y/s) (``criterion="r2"``, the thesis's
    choice), or its profile log-likelihood with the Jacobian (``"profile"``, :func:`profile_loglik_of_scale`:
    the maximum-likelihood s, which does not reward squeezing within-run outliers).

    A log-spaced grid of ``_SCALE_GRID_POINTS`` values gives the curve; the best grid point is refined
    by a bounded scalar search on log s between its neighbours. The lower bound is raised, if needed, so
    that max(Y)/s stays below 700 (no overflow when the final model is fitted). Returns ``(s, curve)``;
    ``curve`` has columns ``scale, r2, chosen``.
    """
    y = cells["y"].to_numpy(dtype=float)
    lo, hi = bounds
    if y.max() > 0:
        lo = max(lo, y.max() / _MAX_EXPONENT)
    if lo >= hi:
        raise ValueError(f"scale_bounds {list(bounds)} too small for rewards up to {y.max():g}")
    if criterion not in ("r2", "profile"):
        raise ValueError(f"scale criterion must be r2 or profile, got {criterion!r}")
    q, _ = np.linalg.qr(model_matrix(cells, terms).to_numpy())
    objective = r2_of_scale if criterion == "r2" else profile_loglik_of_scale
    grid = np.geomspace(lo, hi, _SCALE_GRID_POINTS)
    value = np.array([objective(q, y, s) for s in grid])
    i = int(np.nanargmax(value))
    a, b = np.log(grid[max(i - 1, 0)]), np.log(grid[min(i + 1, len(grid) - 1)])
    best_s, best_v = float(grid[i]), float(value[i])
    if b > a:
        res = optimize.minimize_scalar(lambda u: -objective(q, y, math.exp(u)), bounds=(a, b), method="bounded")
        if -res.fun > best_v:
            best_s, best_v = math.exp(res.x), float(-res.fun)
    scales = np.append(grid, best_s)
    r2 = value if criterion == "r2" else np.array([r2_of_scale(q, y, v) for v in grid])
    best_r2 = best_v if criterion == "r2" else r2_of_scale(q, y, best_s)
    curve = pd.DataFrame({"scale": scales, "r2": np.append(r2, best_r2)})
    if criterion == "profile":
        curve["profile_loglik"] = np.append(value, best_v)
    curve["chosen"] = False
    curve.loc[len(curve) - 1, "chosen"] = True
    curve = curve.sort_values("scale", kind="stable").drop_duplicates("scale", keep="last")
    return best_s, curve.reset_index(drop=True)


# ----------------------------------------------------------------------------------------------------
# Backward elimination
# ----------------------------------------------------------------------------------------------------


def removable_terms(terms: list[str]) -> list[str]:
    """Terms elimination may drop: interactions (≥ 2 letters) that are not part of another kept term.

    The constant and main effects are never removable; hierarchy keeps every term whose letters are a
    proper subset of a term still in the model (ACE keeps AC, AE and CE).
    """
    fixed = (CONSTANT, BLOCK)  # a folded design's block stays in the model, as Minitab keeps it
    letters = [frozenset(t) for t in terms if t not in fixed]
    return [t for t in terms if len(t) >= 2 and t not in fixed and not any(frozenset(t) < u for u in letters)]


def backward_eliminate(
    fitter: Callable[[list[str]], Fit], terms: list[str], alpha: float, model: str
) -> tuple[Fit, pd.DataFrame]:
    """Repeat: fit; among :func:`removable_terms` take the one of highest p; stop if p ≤ α, else drop it.

    ``fitter(terms)`` refits the model on the same data. Ties in p drop the higher-order, later term.
    Returns the final fit and one row per step (step 0 = the full model): ``model, step, removed,
    p_removed, n_terms, df_resid, S, r2, r2_adj, r2_pred``.
    """
    current = list(terms)
    fit = fitter(current)
    steps = [_step_row(model, 0, None, math.nan, fit)]
    while True:
        candidates = removable_terms(current)
        if not candidates:
            break
        p = fit.pvalues
        worst = max(candidates, key=lambda t: (p[t], len(t), current.index(t)))
        if p[worst] <= alpha:
            break
        current.remove(worst)
        fit = fitter(current)
        steps.append(_step_row(model, len(steps), worst, p[worst], fit))
    fit.selected = tuple(removable_terms(current))  # each passed the test p ≤ α: chosen by the data
    return fit, pd.DataFrame(steps)


def _step_row(model: str, step: int, removed: str | None, p: float, fit: Fit) -> dict[str, Any]:
    s = fit.summary()
    return {
        "model": model,
        "step": step,
        "removed": removed,
        "p_removed": p,
        "n_terms": s["n_terms"],
        "df_resid": s["df_resid"],
        "S": s["S"],
        "r2": s["r2"],
        "r2_adj": s["r2_adj"],
        "r2_pred": s["r2_pred"],
    }


# ----------------------------------------------------------------------------------------------------
# Predictions
# ----------------------------------------------------------------------------------------------------


def all_combinations(design: Design) -> pd.DataFrame:
    """All 2^k factor combinations in standard order, with the design run each one is (or NA)."""
    full = Design.create(design.factors, {}).table().drop(columns="run")
    run_of = dict(zip(design.table()["observations"], design.table()["run"], strict=True))
    full["design_run"] = pd.array([run_of.get(o) for o in full["observations"]], dtype="Int64")
    return full


def rank_predictions(levels: pd.DataFrame, frame: pd.DataFrame, scale: float | None) -> pd.DataFrame:
    """Attach back-transformed reward columns, sort by predicted reward (stable), number the ranks."""
    out = pd.concat([levels.reset_index(drop=True), frame.reset_index(drop=True)], axis=1)
    for col in ("fit", "ci_lower", "ci_upper", "pi_lower", "pi_upper", "pi_mean_lower", "pi_mean_upper"):
        if col in out:
            name = "reward" if col == "fit" else f"reward_{col}"
            out[name] = back_transform(out[col], scale)
    out = out.sort_values("fit", ascending=False, kind="stable").reset_index(drop=True)
    out.insert(0, "rank", np.arange(1, len(out) + 1))
    return out


def prediction_table(
    fit: Fit, design: Design, scale: float | None, confidence: float, run_size: int | None = None
) -> pd.DataFrame:
    """Every combination's predicted response with CI and PI (and, with ``run_size``, the PI of a new run's
    mean of that many kept replicants), back-transformed and ranked (Table 25)."""
    combos = all_combinations(design)
    frame = fit.interval_frame(combos, confidence, run_size)
    return rank_predictions(combos, frame, scale)


def top_k(predictions: pd.DataFrame, k: int) -> pd.DataFrame:
    out = predictions.head(k).copy()
    out.insert(0, "solution", np.arange(1, len(out) + 1))
    return out.reset_index(drop=True)


# ----------------------------------------------------------------------------------------------------
# Robust statistics
# ----------------------------------------------------------------------------------------------------


def iqm_table(cells: pd.DataFrame, design: Design, reps: int, confidence: float, seed: int) -> pd.DataFrame:
    """Per run: IQM of all replicants, its bootstrap percentile interval (one stratum per run) and the
    bootstrap variance ``iqm_var`` (the IQM model's known variance), plus the ±1 factor levels.

    Each run draws from its own stream ``default_rng([seed, 4, run])``, so the table does not depend on
    which other runs are present.

    ``iqm_var`` (issue 26) is the variance the IQM model uses: with n < 4 replicants nothing is trimmed
    (cut = ⌊n/4⌋ = 0), the IQM is the mean, its exact variance s²/n is used (the bootstrap variance,
    ``iqm_boot_var``, is biased low by (n − 1)/n there) and its interval is Student's t,
    mean ± t_{n−1}·s/√n (the percentile bootstrap of 3 values covers about 70 % at 95 %); otherwise the
    bootstrap variance itself (measured: not biased low for a trimmed mean at 10 replicants).
    ``iqm_df`` = h − 1 with h = n − 2·cut the values averaged (Tukey–McLaughlin); the IQM model's t tests
    use Σ iqm_df.
    """
    rows = []
    for run, g in cells.groupby("run", sort=True):
        y = g["y"].to_numpy()
        n = len(y)
        est = robust.iqm_interval([y], reps, confidence, np.random.default_rng([seed, 4, run]))
        cut = n // 4
        if n < 2:
            var = math.nan
        elif cut == 0:
            var = float(np.var(y, ddof=1) / n)
        else:
            # measured (benchmarks/calibration.py, 10 replicants, null): the plain bootstrap variance of a
            # trimmed mean is not biased low — its z tests held 4.0 % at 5 %, and × n/(n − 1) made them 2.9 %
            var = est.variance
        lower, upper = est.lower, est.upper
        if cut == 0 and n >= 2:
            # the IQM is the mean: Student's t interval (a percentile bootstrap of 3 values covers ~70 % at 95 %)
            half = stats.t.ppf((1 + confidence) / 2, n - 1) * math.sqrt(var)
            lower, upper = est.estimate - half, est.estimate + half
        rows.append(
            {
                "run": run,
                "iqm": est.estimate,
                "iqm_lower": lower,
                "iqm_upper": upper,
                "iqm_var": var,
                "iqm_boot_var": est.variance,
                "iqm_df": n - 2 * cut - 1,
            }
        )
    table = design.table().merge(pd.DataFrame(rows), on="run")
    table["confidence"] = confidence
    return table


def iqm_model_df(iqm: pd.DataFrame) -> float:
    """Degrees of freedom of the IQM model's t reference: Σ_runs (h_i − 1) from :func:`iqm_table`.

    Refused when a run has a single replicant (its IQM has no variance to estimate)."""
    if (iqm["iqm_df"] < 1).any() or not np.isfinite(iqm["iqm_var"]).all():
        runs = iqm.loc[iqm["iqm_df"] < 1, "run"].tolist()[:8]
        raise ValueError(f"the IQM model needs at least 2 replicants in every run; run(s) {runs} have fewer")
    return float(iqm["iqm_df"].sum())


def iqm_factor_table(cells: pd.DataFrame, design: Design, reps: int, confidence: float, seed: int) -> pd.DataFrame:
    """Robust main effects: per factor, IQM of all cells with it off and on, and on − off.

    The bootstrap is stratified by run (each run one stratum, as rliable stratifies by task); the off
    and on groups are resampled independently, so the difference's replicates are the differences of
    theirs. The replicates are rescaled about their mean by √(n/(n − 1)) (n replicants per run), the
    within-stratum bootstrap's variance bias (issue 26).
    """
    rows = []
    for j, f in enumerate(design.factors):
        rng = np.random.default_rng([seed, 5, j])
        groups = {}
        for level, name in ((-1, "off"), (1, "on")):
            sub = cells[cells[f] == level]
            strata = [g["y"].to_numpy() for _, g in sub.groupby("run", sort=True)]
            boot = robust.stratified_bootstrap(strata, reps=reps, rng=rng)
            # resampling n values within a stratum spreads a mean by only (n − 1)/n of its variance: with
            # the demo's 3 replicants per run the 95 % interval covered 87 % (issue 26); rescale the
            # replicates about their mean by √(n/(n − 1)), n the (smallest) stratum size
            n_s = min(len(x) for x in strata)
            if n_s > 1:
                boot = boot.mean() + (boot - boot.mean()) * math.sqrt(n_s / (n_s - 1))
            groups[name] = (robust.iqm(sub["y"].to_numpy()), boot)
        row: dict[str, Any] = {"factor": f}
        for name, (point, boot) in groups.items():
            lo, hi = robust.percentile_interval(boot, confidence)
            row.update({f"iqm_{name}": point, f"iqm_{name}_lower": lo, f"iqm_{name}_upper": hi})
        diff = groups["on"][1] - groups["off"][1]
        lo, hi = robust.percentile_interval(diff, confidence)
        row.update({"difference": groups["on"][0] - groups["off"][0], "difference_lower": lo, "difference_upper": hi})
        rows.append(row)
    table = pd.DataFrame(rows)
    table["confidence"] = confidence
    return table


# ----------------------------------------------------------------------------------------------------
# The whole analysis
# ----------------------------------------------------------------------------------------------------


@dataclass
class AnalysisResult:
    """Everything :func:`analyze` computed; each table is a DataFrame a user can inspect."""

    design: Design
    settings: Settings
    terms: list[str]
    cells: pd.DataFrame
    kept: pd.DataFrame
    run_summary: pd.DataFrame
    fits: dict[str, Fit]
    scale: float | None
    scale_curve: pd.DataFrame
    elimination: pd.DataFrame
    predictions: pd.DataFrame
    top_k: pd.DataFrame
    iqm: pd.DataFrame
    iqm_factors: pd.DataFrame
    iqm_predictions: pd.DataFrame
    costs: pd.DataFrame = field(default_factory=pd.DataFrame)
    iqm_costs: pd.DataFrame = field(default_factory=pd.DataFrame)
    cost_unit: str = ""
    cost_rule: CostRule = field(default_factory=CostRule)
    fold: dict = field(default_factory=dict)
    stages: pd.DataFrame = field(default_factory=pd.DataFrame)

    @property
    def final(self) -> Fit:
        return self.fits["reduced"]

    @property
    def scale_at_bound(self) -> bool:
        """Whether the searched s sits on an end of ``scale_bounds`` (the optimum may lie beyond)."""
        if self.scale is None or self.settings.scale not in ("search", "profile") or self.scale_curve.empty:
            return False
        lo, hi = self.scale_curve["scale"].min(), self.scale_curve["scale"].max()
        return bool(np.isclose(self.scale, lo) or np.isclose(self.scale, hi))

    @property
    def residuals(self) -> pd.DataFrame:
        return pd.concat([f.residual_table() for f in self.fits.values()], ignore_index=True)

    def term_tables(self) -> dict[str, pd.DataFrame]:
        return {stage: fit.term_table() for stage, fit in self.fits.items()}

    def tables(self) -> dict[str, pd.DataFrame]:
        """File stem -> table, as :func:`write_outputs` writes them."""
        out = {
            "run_summary": self.run_summary,
            "stages": self.stages,
            "elimination": self.elimination,
            "scale_search": self.scale_curve,
            "predictions": self.predictions,
            "top_k": self.top_k,
            "iqm": self.iqm,
            "iqm_factors": self.iqm_factors,
            "iqm_predictions": self.iqm_predictions,
            "residuals": self.residuals,
            "costs": self.costs,
            "iqm_costs": self.iqm_costs,
        }
        out.update({f"terms_{stage}": t for stage, t in self.term_tables().items()})
        return out

    def model_document(self) -> dict[str, Any]:
        """The content of ``model.json``: the final model and enough to recompute its intervals."""
        f, s = self.final, self.settings
        iqm_fit = self.fits["iqm_reduced"]
        return {
            "factors": list(self.design.factors),
            "generators": dict(self.design.generators),
            "design": self.design.describe(),
            "model_order_terms": self.terms,
            "terms": f.terms,
            "coefficients": f.coefficients,
            "transform": "exp" if self.scale is not None else "none",
            "s": self.scale,
            "scale_at_bound": self.scale_at_bound,
            "alpha": s.alpha,
            "confidence": s.confidence,
            "trim_worst": s.trim_worst,
            "trim_min_keep": s.trim_min_keep,
            "residual_std": f.s,
            "df_resid": f.df_resid,
            "n_obs": f.n,
            "cov_params": {
                a: dict(zip(f.terms, row, strict=True)) for a, row in zip(f.terms, f.cov.tolist(), strict=True)
            },
            # issue 26: the terms elimination chose and Cov(b) with their variances counted κ times
            # (selection_inflation), which the cost answer's MCB uses (hexpipe predict --costs too)
            "selected_terms": list(f.selected),
            "cov_params_selection": {
                a: dict(zip(f.terms, row, strict=True))
                for a, row in zip(f.terms, f.selection_cov().tolist(), strict=True)
            },
            "stages": self.stages.to_dict(orient="records"),
            # issue 26: the residual split into pure error and lack of fit (model's response scale) and
            # Cov(b) with both, for the variance of a new run's mean (new_run_mean_variance)
            **f.error_components.document(),
            "cov_params_run_mean": {
                a: dict(zip(f.terms, row, strict=True))
                for a, row in zip(f.terms, f.error_components.cov_run_mean.tolist(), strict=True)
            },
            "top_k": self.top_k["observations"].tolist(),
            "top_k_reward": self.top_k["reward"].tolist(),
            "fold": self.fold,
            "costs": {
                "model": cost_summary(self.costs, self.cost_unit, self.cost_rule),
                "iqm": cost_summary(self.iqm_costs, self.cost_unit, self.cost_rule),
            },
            "iqm": {
                "terms": iqm_fit.terms,
                "coefficients": iqm_fit.coefficients,
                "top_k": self.iqm_predictions["observations"].head(s.top_k).tolist(),
                "test_df": iqm_fit.test_df,
            },
        }


def stage_table(fits: Mapping[str, Fit], scale: float | None, best_k_label: str) -> pd.DataFrame:
    """One row per model stage: R², adjusted R², predicted R² and the rest of :meth:`Fit.summary`."""
    rows = []
    for stage, fit in fits.items():
        label = STAGE_LABELS[stage].format(k=best_k_label)
        if stage.startswith("iqm"):
            response = "IQM of Y per run"
        elif scale is not None and stage in ("transformed", "reduced"):
            response = f"exp(Y/{scale:.6g})"
        else:
            response = "Y"
        rows.append({"label": label, "response": response, **fit.summary()})
    cols = [
        "stage",
        "label",
        "response",
        "n_obs",
        "n_terms",
        "df_resid",
        "S",
        "r2",
        "r2_adj",
        "r2_pred",
        "press",
    ]
    return pd.DataFrame(rows)[cols]


def choose_scale(kept: pd.DataFrame, terms: list[str], settings: Settings):
    """(s or None, search curve) from ``transform``/``scale``: none, a fixed s, or the R² search."""
    empty = pd.DataFrame({"scale": pd.Series(dtype=float), "r2": pd.Series(dtype=float), "chosen": False})
    if settings.transform == "none" or settings.scale == "none":
        return None, empty.astype({"chosen": bool})
    if settings.scale == "profile":
        return search_scale(kept, terms, settings.scale_bounds, criterion="profile")
    s_search, curve = search_scale(kept, terms, settings.scale_bounds)
    if settings.scale == "search":
        return s_search, curve
    s = float(settings.scale)
    if kept["y"].max() / s > _MAX_EXPONENT:
        raise ValueError(f"scale {s:g} is too small for rewards up to {kept['y'].max():g} (exp overflows)")
    curve["chosen"] = False
    q, _ = np.linalg.qr(model_matrix(kept, terms).to_numpy())
    fixed = pd.DataFrame({"scale": [s], "r2": [r2_of_scale(q, kept["y"].to_numpy(), s)], "chosen": [True]})
    return s, pd.concat([curve, fixed], ignore_index=True).sort_values("scale", kind="stable").reset_index(drop=True)


def analyze(cells: pd.DataFrame, cfg: Mapping[str, Any], design: Design | None = None) -> AnalysisResult:
    """Run SPEC §7 steps 1–6 on a cell table with the ``design:``/``analysis:`` settings of ``cfg``."""
    design = design or design_from_config(cfg["design"])
    settings = Settings.from_config(cfg)
    order = int(cfg["design"].get("model_order", 3))
    terms = design.model_terms(order)
    if design.fold:  # Minitab fits a folded design with its block term
        terms = [terms[0], BLOCK, *terms[1:]]
    raw, cells = cells, prepare_cells(cells, design)
    kept = trim_worst(cells, settings.trim_worst, settings.trim_min_keep)
    a = settings.alpha

    fits: dict[str, Fit] = {
        "all_replicants": fit_model(cells, terms, cells["y"], "all_replicants", a),
        "best_k": fit_model(kept, terms, kept["y"], "best_k", a),
    }
    scale, curve = choose_scale(kept, terms, settings)
    response = exp_transform(kept["y"], scale) if scale is not None else kept["y"].to_numpy()
    if scale is not None:
        fits["transformed"] = fit_model(kept, terms, response, "transformed", a)
    fits["reduced"], steps = backward_eliminate(lambda t: fit_model(kept, t, response, "reduced", a), terms, a, "main")
    if settings.pi_reference == "main_effects":
        # the run-mean PI's variance from the never-eliminated main-effects model (error_components)
        main_terms = [t for t in terms if t in (CONSTANT, BLOCK) or len(t) == 1]
        fits["reduced"].pi_reference = fit_model(kept, main_terms, response, "main_effects", a)

    iqm = iqm_table(cells, design, settings.bootstrap_reps, settings.iqm_confidence, settings.seed)

    iqm_df = iqm_model_df(iqm)

    def fit_iqm(t: list[str], stage: str = "iqm_reduced") -> Fit:
        return fit_known_variance(iqm, t, iqm["iqm"], iqm["iqm_var"], stage, a, df=iqm_df, run_df=iqm["iqm_df"])

    fits["iqm_full"] = fit_iqm(terms, "iqm_full")
    fits["iqm_reduced"], iqm_steps = backward_eliminate(fit_iqm, terms, a, "iqm")
    if settings.selection == "none":  # intervals as if the final models had been fixed in advance
        fits["reduced"].selected = fits["iqm_reduced"].selected = ()

    kept_n = sorted(set(kept.groupby("run").size()))
    # a validation run is scored as the mean of its kept replicants: the run-mean PI uses that many (the
    # fewest kept in any run, so the interval errs wide)
    predictions = prediction_table(fits["reduced"], design, scale, settings.confidence, run_size=kept_n[0])
    result = AnalysisResult(
        design=design,
        settings=settings,
        terms=terms,
        cells=cells,
        kept=kept,
        run_summary=run_summary(cells, design, settings.trim_worst, settings.trim_min_keep),
        fits=fits,
        scale=scale,
        scale_curve=curve,
        elimination=pd.concat([steps, iqm_steps], ignore_index=True),
        predictions=predictions,
        top_k=top_k(predictions, settings.top_k),
        iqm=iqm,
        iqm_factors=iqm_factor_table(cells, design, settings.bootstrap_reps, settings.iqm_confidence, settings.seed),
        iqm_predictions=prediction_table(fits["iqm_reduced"], design, None, settings.confidence),
    )
    result.stages = stage_table(fits, scale, "/".join(str(n) for n in kept_n))
    if design.fold:
        result.fold = fold_document(design, raw, cfg, order, result.final.terms)
    costs, result.cost_unit = costs_from_config(cfg, list(design.factors))
    result.cost_rule = rule = CostRule.from_config(cfg, a, settings.seed)
    result.costs = fit_cost_table(fits["reduced"], result.predictions, costs, rule, scale)
    result.iqm_costs = fit_cost_table(fits["iqm_reduced"], result.iqm_predictions, costs, rule, None)
    return result


def fold_document(design: Design, cells: pd.DataFrame, cfg: Mapping[str, Any], order: int, terms: list[str]) -> dict:
    """What a fold-over changed (issue 18): the two defining relations, the block's words, each alias
    chain of the half in which model terms were aliased with each other and whether the fold separated
    them, and the final model of the half alone beside the combined one."""
    half = design.half
    in_half = set(half.table()["observations"])
    half_result = analyze(cells[cells["observations"].isin(in_half)], cfg, design=half)
    chains = []
    for row in half.alias_table(order).itertuples():
        members = [w for w in row.chain.split(" + ") if w != "I" and len(w) <= order]
        if len(members) < 2:
            continue
        groups: list[list[str]] = []  # the members as the combined design chains them
        for m in members:
            home = next((g for g in groups if design.word(m) in design.alias_chain(g[0])), None)
            if home is None:
                groups.append([m])
            else:
                home.append(m)
        chains.append({"chain": " = ".join(members), "resolved": len(groups) == len(members), "groups": groups})
    return {
        "fold": design.fold,
        "half_relation": " + ".join(["I", *half.defining_relation()]),
        "half_resolution": half.resolution_label(),
        "relation": " + ".join(["I", *design.defining_relation()]),
        "resolution": design.resolution_label(),
        "block_words": design.block_words(),
        "chains": chains,
        "half_terms": half_result.final.terms,
        "terms": list(terms),
        "added_terms": [t for t in terms if t not in half_result.final.terms and t != BLOCK],
        "dropped_terms": [t for t in half_result.final.terms if t not in terms],
    }


def fit_cost_table(
    fit: Fit, predictions: pd.DataFrame, costs: Mapping[str, float], rule: CostRule, scale: float | None
) -> pd.DataFrame:
    """Every set's prediction from ``fit`` against its cost, the Pareto front, which sets were trained,
    and the simultaneous comparison with the best (MCB) judged against ``rule.margin`` in reward units
    (:func:`hexpipe.doe.costs.cost_table`); ``scale`` is the s of the fit's Y' = exp(Y/s) (None: Y)."""
    return cost_table(
        predictions, lambda lv: model_matrix(lv, fit.terms).to_numpy(), fit.selection_cov(), fit.test_df, costs, rule,
        scale,
    )  # fmt: skip


def write_outputs(result: AnalysisResult, out: str | Path) -> list[Path]:
    """Write every table as ``OUT/<name>.parquet`` and ``OUT/model.json`` (atomically); return the paths."""
    from hexpipe import results as layout
    from hexpipe.atomic import write_json, write_parquet

    out = Path(out)
    # the transform actually applied: scale none means none whatever analysis.transform says
    expected = {Path(t).stem for t in layout.analysis_tables("exp" if result.scale is not None else "none")}
    if set(result.tables()) != expected:  # the workflow declares exactly these files (hexpipe/results.py)
        raise RuntimeError(
            f"analysis tables {sorted(result.tables())} differ from the results layout's "
            f"{sorted(expected)}: update hexpipe/results.py"
        )
    paths = []
    for name, table in result.tables().items():
        write_parquet(table, out / f"{name}.parquet")
        paths.append(out / f"{name}.parquet")
    write_json(result.model_document(), out / "model.json")
    return paths + [out / "model.json"]


# ----------------------------------------------------------------------------------------------------
# Predicting from a published coefficient table
# ----------------------------------------------------------------------------------------------------


def canonical_term(name: str, factors: list[str] | None = None) -> str:
    """``"A*C"``, ``"a:c"``, ``"AC"`` -> ``"AC"``; any spelling of the constant -> ``"1"``."""
    text = str(name).strip()
    if text.lower() in _CONSTANT_ALIASES:
        return CONSTANT
    letters = [c for c in text.upper() if c not in " *:·_-"]
    if not all("A" <= c <= "Z" for c in letters) or len(set(letters)) != len(letters):
        raise ValueError(f"term {name!r} is not a product of distinct factor letters")
    if factors is not None:
        unknown = [c for c in letters if c not in factors]
        if unknown:
            raise ValueError(f"term {name!r} uses unknown factor(s) {''.join(unknown)}")
        return "".join(f for f in factors if f in letters)
    return "".join(sorted(letters))


def load_coefficients(path: str | Path) -> dict[str, Any]:
    """Read a coefficient JSON: ``model.json`` (``{"coefficients": {...}, ...}``) or plain ``{term: c}``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"coefficient file not found: {path}")
    from hexpipe.atomic import read_json

    doc = read_json(path)
    if not isinstance(doc, dict):
        raise ValueError(f"{path}: expected a JSON object of term -> coefficient")
    if "coefficients" not in doc:
        doc = {"coefficients": doc}
    if not isinstance(doc["coefficients"], dict) or not doc["coefficients"]:
        raise ValueError(f"{path}: 'coefficients' must be a non-empty object of term -> number")
    return doc


def predict_from_coefficients(
    coefficients: Mapping[str, float],
    factors: list[str] | None = None,
    scale: float | None = None,
    confidence: float | None = None,
    residual_std: float | None = None,
    df_resid: int | None = None,
    n_obs: int | None = None,
    cov_params: Mapping[str, Mapping[str, float]] | None = None,
) -> pd.DataFrame:
    """Rank all 2^k combinations by Ŷ' = Σ coefficient·term, back-transformed Y = s·ln(Ŷ') when s is set.

    Intervals are added when the uncertainty is known: from ``cov_params`` (Cov(b) as
    ``{term: {term: value}}``, as ``model.json`` stores it), or, for a published model that only states
    S, from ``residual_std``, ``df_resid`` and ``n_obs`` assuming an orthogonal, balanced ±1 design
    (Cov(b) = S²/N · I). Both use Student's t with ``df_resid`` degrees of freedom.
    """
    # a folded design's block averages out of a prediction for a new set (block = 0)
    names = [n for n in coefficients if str(n).strip().lower() != BLOCK.lower()]
    if factors is None:
        letters = sorted({c for n in names for c in canonical_term(n)} - {CONSTANT})
        factors = letters
    terms = [canonical_term(n, factors) for n in names]
    if len(set(terms)) != len(terms):
        raise ValueError("a term is given twice (after normalising its spelling)")
    beta = np.array([float(coefficients[n]) for n in names])
    combos = Design.create(factors, {}).table().drop(columns="run")
    X0 = model_matrix(combos, terms).to_numpy()
    cov = None
    if cov_params is not None:
        cov = _cov_matrix(cov_params, terms, factors)
    elif residual_std is not None and n_obs is not None:
        cov = np.eye(len(terms)) * residual_std**2 / n_obs
    if cov is not None and confidence is not None and residual_std is not None and df_resid is not None:
        q = float(stats.t.ppf((1 + confidence) / 2, int(df_resid)))
        frame = intervals(X0, beta, cov, residual_std**2, q)
    else:
        frame = pd.DataFrame({"fit": X0 @ beta})
    ranking = rank_predictions(combos, frame, scale)
    # what a comparison of two predictions needs (hexpipe.doe.costs): the terms, Cov(b) and the t df
    ranking.attrs.update(
        factors=list(factors), terms=terms, cov=cov, test_df=None if df_resid is None else float(df_resid)
    )
    return ranking


def _cov_matrix(cov_params: Mapping[str, Mapping[str, float]], terms: list[str], factors) -> np.ndarray:
    """The covariance matrix in the order of ``terms`` from a ``{term: {term: value}}`` mapping."""

    def keep(name: str) -> bool:
        return str(name).strip().lower() != BLOCK.lower()

    table = {
        canonical_term(a, factors): {canonical_term(b, factors): float(v) for b, v in row.items() if keep(b)}
        for a, row in cov_params.items()
        if keep(a)
    }
    try:
        return np.array([[table[a][b] for b in terms] for a in terms])
    except KeyError as exc:
        raise ValueError(f"cov_params lacks term {exc.args[0]!r}") from None


# ----------------------------------------------------------------------------------------------------
# CLI
# ----------------------------------------------------------------------------------------------------


def add_analyze_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--cells", required=True, help="cells table (Parquet): observations, replicant, final_average_reward"
    )
    parser.add_argument("--config", default=None, help="study configuration (default config/design.yaml)")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument(
        "--scale", default=None, help="override analysis.scale: a number, 'search', 'profile' or 'none'"
    )
    parser.add_argument("--runs", type=int, default=None, help="design with Minitab's default generators")


def run_analyze(args: argparse.Namespace) -> int:
    from hexpipe.config import load_config

    cfg = load_config(args.config)
    if args.scale is not None:
        scale = _parse_scale_option(args.scale, allow_search=True)
        cfg["analysis"] = dict(cfg.get("analysis", {}), scale=scale)
        if scale == "none":  # no transformation, whatever analysis.transform says
            cfg["analysis"]["transform"] = "none"
    design = design_from_config(cfg["design"], runs=args.runs)
    cells_path = Path(args.cells)
    if not cells_path.is_file():
        raise FileNotFoundError(f"cells table not found: {cells_path}")
    result = analyze(pd.read_parquet(cells_path), cfg, design)
    write_outputs(result, args.out)
    _print_stages(result)
    return 0


def _print_stages(result: AnalysisResult) -> None:
    st = result.stages
    for row in st.itertuples():
        fit = "  ".join(f"{name} {_pct(v)}" for name, v in (("R²", row.r2), ("adj", row.r2_adj), ("pred", row.r2_pred)))
        print(f"{row.label:32s} {fit}  ({row.n_terms} terms)")
    if result.scale is not None:
        note = " (at a bound of scale_bounds: exp(Y/s) is then nearly linear or extreme)"
        print(f"scale s = {result.scale:.6g}" + (note if result.scale_at_bound else ""))
    print("final model: " + " + ".join(result.final.terms[1:]))
    print(
        "top sets: "
        + ", ".join(
            f"{o or '(none)'} ({r:.0f})" for o, r in zip(result.top_k.observations, result.top_k.reward, strict=True)
        )
    )


def _pct(value: float) -> str:
    return "      —" if not np.isfinite(value) else f"{value:7.1%}"


def _parse_scale_option(text: str, allow_search: bool = False) -> float | str:
    t = str(text).strip().lower()
    if t == "none" or (allow_search and t in ("search", "profile")):
        return t
    try:
        s = float(t)
    except ValueError:
        raise ValueError(f"--scale must be a positive number{', search' if allow_search else ''} or none") from None
    if not s > 0:
        raise ValueError("--scale must be positive")
    return s


def add_predict_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--coefficients", required=True, help="JSON: model.json or {term: coefficient}")
    parser.add_argument("--scale", default=None, help="back-transform Y = s*ln(Y'): a number, or 'none'")
    parser.add_argument("--top", type=int, default=10, help="rows to print (default 10)")
    parser.add_argument("--factors", default=None, help="factor letters (default: from the JSON or its terms)")
    parser.add_argument("--confidence", type=float, default=None, help="interval level (default: JSON or 0.90)")
    parser.add_argument("--out", default=None, help="write the full ranking (.parquet, .csv or .json)")
    parser.add_argument(
        "--costs",
        default=None,
        help="YAML/JSON with a costs: block (unit, groups, margin), e.g. config/design.yaml: add each set's "
        "cost, the Pareto front and the cheapest set within the margin of the best (simultaneous MCB)",
    )
    parser.add_argument("--alpha", type=float, default=0.05, help="simultaneous level of the MCB bounds (0.05)")
    parser.add_argument(
        "--margin", type=float, default=None, help="reward units a set may lie below the best (default: the file's)"
    )


def run_predict(args: argparse.Namespace) -> int:
    doc = load_coefficients(args.coefficients)
    if args.scale is not None:
        s = _parse_scale_option(args.scale)
        scale = None if s == "none" else float(s)
    else:
        scale = None if doc.get("transform") == "none" else doc.get("s")
    factors = list(args.factors) if args.factors else doc.get("factors")
    confidence = args.confidence if args.confidence is not None else doc.get("confidence", 0.90)
    ranking = predict_from_coefficients(
        doc["coefficients"],
        factors=factors,
        scale=scale,
        confidence=confidence,
        residual_std=doc.get("residual_std"),
        df_resid=doc.get("df_resid"),
        n_obs=doc.get("n_obs"),
        cov_params=doc.get("cov_params"),
    )
    if args.top < 1:
        raise ValueError("--top must be at least 1")
    shown = ranking.head(args.top)
    cols = ["rank", "observations", "fit", "reward"] + [c for c in ("reward_ci_lower", "reward_ci_upper") if c in shown]
    print(shown[cols].assign(observations=shown.observations.replace("", "(none)")).to_string(index=False))
    if args.costs:
        if doc.get("cov_params_selection") is not None:  # the analysis's MCB counts the selection (issue 26)
            ranking.attrs["cov"] = _cov_matrix(doc["cov_params_selection"], ranking.attrs["terms"], factors)
        ranking = _predict_costs(
            ranking, Path(args.costs), factors or ranking.attrs["factors"], args.alpha, args.margin, scale
        )
    if args.out:
        _write_table(ranking, Path(args.out))
    return 0


def _predict_costs(
    ranking: pd.DataFrame,
    path: Path,
    factors: list[str],
    alpha: float,
    margin: float | None = None,
    scale: float | None = None,
) -> pd.DataFrame:
    """``hexpipe predict --costs``: print the Pareto front and the cheapest set within the margin of the
    best. The file's ``design:`` block, when it has one, says which sets were trained (design runs); its
    ``base_seed`` seeds the Monte Carlo of the critical values."""
    from hexpipe.config import read_yaml

    if not path.is_file():
        raise FileNotFoundError(f"costs file not found: {path}")
    if not 0 < alpha < 1:
        raise ValueError(f"--alpha must be in (0, 1), got {alpha}")
    doc = read_yaml(path) or {}
    block = doc.get("costs", doc) if isinstance(doc, dict) else None
    if not isinstance(block, dict) or "groups" not in block:
        raise ValueError(f"{path}: needs a costs: block with groups: {{letter: cost}} (and optionally unit:)")
    if margin is not None:
        block = {**block, "margin": margin}
    costs, unit = costs_from_config({"costs": block}, list(factors))
    rule = CostRule.from_config({"costs": block}, alpha, int(doc.get("base_seed", 0)) if "costs" in doc else 0)
    cov = ranking.attrs.get("cov")
    if cov is None:
        raise ValueError("--costs needs the model's uncertainty: cov_params, or residual_std, df_resid and n_obs")
    terms = ranking.attrs["terms"]
    if isinstance(doc.get("design"), dict) and "design_run" not in ranking:
        design = design_from_config(doc["design"])
        if list(design.factors) == list(factors):
            run_of = dict(zip(design.table()["observations"], design.table()["run"], strict=True))
            ranking = ranking.assign(design_run=pd.array([run_of.get(o) for o in ranking["observations"]], "Int64"))
    table = cost_table(
        ranking, lambda lv: model_matrix(lv, terms).to_numpy(), cov, ranking.attrs["test_df"], costs, rule, scale
    )
    summ = cost_summary(table, unit, rule)
    front = table[table["pareto"]].sort_values("cost")
    cols = ["observations", "cost", "reward", "mcb_lower", "as_good"] + (["trained"] if "trained" in table else [])
    print(f"\nPareto front (cost in {unit or 'the given unit'}; no cheaper set predicts more):")
    print(front[cols].assign(observations=front.observations.replace("", "(none)")).to_string(index=False))
    print("\n" + cost_sentence(summ, len(table)))
    return table


def _write_table(table: pd.DataFrame, path: Path) -> None:
    from hexpipe.atomic import write_json, write_parquet, write_text

    table = table.copy()
    table.attrs = {}  # predict_from_coefficients' model arrays are for this process, not the file
    suffix = path.suffix.lower()
    if suffix == ".parquet":
        write_parquet(table, path)
    elif suffix == ".csv":
        write_text(table.to_csv(index=False), path)
    elif suffix == ".json":
        write_json(json.loads(table.to_json(orient="records")), path)
    else:
        raise ValueError(f"--out must end in .parquet, .csv or .json, got {path.name}")


# default entry points (cli falls back to these names)
add_arguments = add_analyze_arguments
run = run_analyze
