"""``hexpipe budgets``: the anytime analysis — the same study analysed at several training budgets.

Training has the prefix property: a cell's first *e* episodes are exactly a cell trained with budget
*e*. So one study holds every shorter study, and its learning curves (``tables/curves.parquet``) give
each cell's response at any budget without retraining:

- **response at budget e** = the mean return of the episodes in the window ending at *e*, i.e. of
  episodes max(1, e − w + 1) … e with *w* the preset's running-average window — exactly what a cell
  trained for *e* episodes reports as its final average reward (``hexpipe.rl.train`` takes the last
  *w* returns, all of them when *e* < *w*). A budget below the window therefore averages fewer
  episodes, and its summary row says so (``full_window`` false).
- **budgets** (``analysis.budgets``): ``auto`` = the multiples of the window up to the episodes the
  curves hold (at most :data:`AUTO_MAX_POINTS`, evenly strided), plus that full budget if it is not a
  multiple: demo 20, 40, 60; thesis 250, 500, 750, 1000; smoke 3, 6. Multiples of the window never
  share an episode, so the budgets' responses are separate stretches of training. Or a list of episode
  counts, each 1 … the episodes available.

At each budget :func:`hexpipe.doe.analysis.analyze` runs unchanged (its own trimming, s search,
elimination, predictions and cost answer), and the tables below are gathered from its results. The
**budget × factor test** asks whether a factor's main effect changes with the budget. The budgets are
repeated measures of the same cells, so it works on each cell's own changes: with y_ib the response of
cell i at budget b (all replicants, untrimmed, raw reward), d_i = (y_i2 − y_i1, …, y_iB − y_i,B−1) is
regressed on the coded main effects (multivariate OLS, ν = n − k − 1 residual degrees of freedom); a
factor's change is its coefficient row b_f and the test is Hotelling's T² = b_f' Σ̂⁻¹ b_f / c_ff
(Σ̂ = residual SSCP / ν, c_ff = [(X'X)⁻¹]_ff), F = (ν − q + 1)/(ν q)·T² ~ F(q, ν − q + 1), q = B − 1 — a
profile (repeated-measures MANOVA) test of the factor × budget interaction; with two budgets it is the
t test of the paired change. Whatever a cell carries through all budgets (its replicant's luck, a
learn-or-fail outcome) cancels from d_i. The k factors are k tests: Holm's adjustment over them.

Tables (``--out DIR``, Parquet, :data:`hexpipe.results.BUDGET_TABLES`):

- ``responses``: observations, replicant, budget, final_average_reward (per cell and budget);
- ``effects``: per budget and factor, the all-replicants OLS main effect on Y (reward units; effect =
  2·coef, t interval at 1 − α, its p) and the final model's p and significance for that factor;
- ``terms``: per budget, the final (reduced) model's terms, effect, coef, SE, p, significant;
- ``top_k``: per budget, the top sets with predicted reward and confidence interval;
- ``summary``: per budget, the window and the episodes averaged, s, R² / adjusted / predicted (final
  model), S, the final terms, the top sets and the final model's cost answer (every scalar key of
  :func:`hexpipe.doe.costs.summary`, prefixed ``cost_``);
- ``changes``: per factor, the effect at the first and last budget, the change and its SE (from the
  paired first-to-last changes), T², F, its degrees of freedom, p, p_holm, significant.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pandas as pd
from scipy import stats

from hexpipe import results as L
from hexpipe.atomic import write_parquet
from hexpipe.config import load_config, preset
from hexpipe.doe.analysis import RESPONSE, AnalysisResult, analyze
from hexpipe.doe.design import CONSTANT, Design, canonical_observations, design_from_config
from hexpipe.observations import label

#: ``auto`` uses at most this many budgets (multiples of the window, evenly strided)
AUTO_MAX_POINTS = 6


# ----------------------------------------------------------------------------------------------------
# Budgets and responses
# ----------------------------------------------------------------------------------------------------


def resolve_budgets(spec: Any, available: int, window: int) -> list[int]:
    """The episode counts to analyse: ``auto`` (see the module docstring) or an explicit list.

    Refused: a budget that is not a whole number, below 1 or above ``available``, a repeated budget,
    or fewer than two budgets (the test compares budgets)."""
    if available < 1:
        raise ValueError("the curves hold no episodes")
    if spec is None or (isinstance(spec, str) and spec.strip().lower() == "auto"):
        mult = [window * i for i in range(1, available // window + 1)]
        if len(mult) > AUTO_MAX_POINTS:
            stride = math.ceil(len(mult) / AUTO_MAX_POINTS)
            mult = mult[stride - 1 :: stride]
        if not mult:  # the window is longer than the training: half and all of it
            mult = [max(1, available // 2)]
        budgets = sorted(set(mult) | {available})
    else:
        items = spec.split(",") if isinstance(spec, str) else list(spec) if isinstance(spec, (list, tuple)) else None
        if items is None:
            raise ValueError(f"analysis.budgets must be 'auto' or a list of episode counts, got {spec!r}")
        budgets = []
        for item in items:
            try:
                value = float(item)
            except (TypeError, ValueError):
                raise ValueError(f"budget {item!r} is not a number of episodes") from None
            if not value.is_integer():
                raise ValueError(f"budget {item!r} is not a whole number of episodes")
            budgets.append(int(value))
        low = [b for b in budgets if b < 1]
        if low:
            raise ValueError(f"budget {low[0]} is below 1 episode")
        high = [b for b in budgets if b > available]
        if high:
            raise ValueError(f"budget {high[0]} exceeds the {available} episodes every cell's curve holds")
        if len(set(budgets)) != len(budgets):
            raise ValueError(f"budgets {budgets} repeat an episode count")
        budgets = sorted(budgets)
    if len(budgets) < 2:
        raise ValueError(f"the anytime analysis needs at least two budgets, got {budgets}")
    return budgets


def return_matrix(curves: pd.DataFrame, keys: pd.DataFrame, factors: list[str]) -> tuple[np.ndarray, int]:
    """(returns, available): one row per cell of ``keys`` (observations, replicant), the returns of its
    episodes in order; ``available`` = the episodes every cell holds (the shortest curve).

    Refused: a missing column, a cell without a curve, a curve whose episodes are not 0, 1, 2, …"""
    missing = [c for c in ("observations", "replicant", "episode", "return") if c not in curves.columns]
    if missing:
        raise ValueError(f"curves table lacks column(s) {missing}; it has {list(curves.columns)}")
    c = curves[["observations", "replicant", "episode", "return"]].copy()
    c["observations"] = [canonical_observations(o, factors) for o in c["observations"].fillna("")]
    c = c.sort_values(["observations", "replicant", "episode"], kind="stable")
    groups = {k: g for k, g in c.groupby(["observations", "replicant"], sort=False)}
    rows = []
    for obs, rep in zip(keys["observations"], keys["replicant"], strict=True):
        g = groups.get((obs, int(rep)))
        if g is None:
            raise ValueError(f"no learning curve for cell {obs or '(none)'} replicant {rep} in the curves table")
        ep = g["episode"].to_numpy()
        if not np.array_equal(ep, np.arange(len(ep))):
            raise ValueError(f"the curve of cell {obs or '(none)'} replicant {rep} is not episodes 0, 1, 2, …")
        rows.append(g["return"].to_numpy(dtype=float))
    available = min(len(r) for r in rows)
    return np.stack([r[:available] for r in rows]), available


def window_means(returns: np.ndarray, budgets: list[int], window: int) -> np.ndarray:
    """(cells × budgets) response at each budget e: the mean of returns[:, max(0, e − w):e]."""
    return np.stack([returns[:, max(0, e - window) : e].mean(axis=1) for e in budgets], axis=1)


# ----------------------------------------------------------------------------------------------------
# The budget × factor test
# ----------------------------------------------------------------------------------------------------


def change_test(y: np.ndarray, levels: np.ndarray, factors: list[str], alpha: float) -> pd.DataFrame:
    """Does each factor's main effect change across the budgets (columns of ``y``, cells × budgets)?

    Per cell the successive changes d_i = y_i,b+1 − y_ib are regressed on the ±1 ``levels`` (cells ×
    factors) with a constant; per factor Hotelling's T² of its coefficient row with the residual
    covariance, its exact F (module docstring), Holm over the factors. ``change`` = effect at the last
    budget − effect at the first (= 2·coef of y_iB − y_i1), ``se`` its standard error."""
    from statsmodels.stats.multitest import multipletests

    y = np.asarray(y, dtype=float)
    n, n_b = y.shape
    k = levels.shape[1]
    q = n_b - 1
    X = np.column_stack([np.ones(n), np.asarray(levels, dtype=float)])
    nu = n - k - 1
    if q < 1 or nu - q + 1 < 1:
        raise ValueError(f"{n} cells cannot test {k} factors across {n_b} budgets")
    d = np.diff(y, axis=1)
    xtx_inv = np.linalg.inv(X.T @ X)
    b = xtx_inv @ X.T @ d
    resid = d - X @ b
    sigma = resid.T @ resid / nu
    if np.linalg.matrix_rank(sigma) < q:
        raise ValueError("the cells' changes between budgets are collinear (identical or degenerate budgets)")
    sigma_inv = np.linalg.inv(sigma)
    # first-to-last change = sum of the successive changes
    total = d.sum(axis=1)
    bt = xtx_inv @ X.T @ total
    s2_total = float(((total - X @ bt) ** 2).sum() / nu)
    first = xtx_inv @ X.T @ y[:, 0]
    rows = []
    for j, f in enumerate(factors, start=1):
        t2 = float(b[j] @ sigma_inv @ b[j] / xtx_inv[j, j])
        F = (nu - q + 1) / (nu * q) * t2
        rows.append(
            {
                "factor": f,
                "effect_first": 2 * first[j],
                "effect_last": 2 * (first[j] + bt[j]),
                "change": 2 * bt[j],
                "se": 2 * math.sqrt(s2_total * xtx_inv[j, j]),
                "t2": t2,
                "F": F,
                "df1": q,
                "df2": nu - q + 1,
                "p": float(stats.f.sf(F, q, nu - q + 1)),
            }
        )
    out = pd.DataFrame(rows)
    out["p_holm"] = multipletests(out["p"].to_numpy(), method="holm")[1]
    out["significant"] = out["p_holm"] < alpha
    out["alpha"] = alpha
    return out


# ----------------------------------------------------------------------------------------------------
# The analysis at every budget
# ----------------------------------------------------------------------------------------------------


@dataclass
class BudgetAnalysis:
    """The anytime analysis: the budgets, the window, each budget's :class:`AnalysisResult` and the tables."""

    budgets: list[int]
    window: int
    available: int
    results: dict[int, AnalysisResult] = field(default_factory=dict)
    tables: dict[str, pd.DataFrame] = field(default_factory=dict)


def _scalars(doc: Mapping[str, Any], prefix: str) -> dict[str, Any]:
    """The scalar entries of a summary dict (lists as JSON text), keys prefixed; nested dicts skipped."""
    out: dict[str, Any] = {}
    for key, v in doc.items():
        if isinstance(v, (list, tuple)):
            out[prefix + key] = json.dumps(list(v), default=str)
        elif isinstance(v, (str, int, float, bool, np.integer, np.floating, np.bool_)) or v is None:
            out[prefix + key] = v
    return out


def analyze_budgets(
    cells: pd.DataFrame,
    curves: pd.DataFrame,
    cfg: Mapping[str, Any],
    design: Design | None = None,
    budgets: Any = None,
    window: int | None = None,
) -> BudgetAnalysis:
    """Run :func:`analyze` on the cells' responses at each budget and the budget × factor test.

    ``budgets`` defaults to ``cfg['analysis']['budgets']`` (``auto``), ``window`` to the preset's. The
    cells table's own response must equal the curves' at each cell's full budget (its ``episodes``
    column), else the two tables are not from the same study and nothing is computed."""
    design = design or design_from_config(cfg["design"])
    factors = list(design.factors)
    window = int(window if window is not None else preset(cfg)["window"])
    if window < 1:
        raise ValueError(f"window must be at least 1, got {window}")
    for col in ("observations", "replicant", RESPONSE):
        if col not in cells.columns:
            raise ValueError(f"cells table lacks column {col!r}; it has {list(cells.columns)}")
    keys = pd.DataFrame(
        {
            "observations": [canonical_observations(o, factors) for o in cells["observations"].fillna("")],
            "replicant": cells["replicant"].astype("int64").to_numpy(),
        }
    )
    returns, available = return_matrix(curves, keys, factors)
    spec = budgets if budgets is not None else cfg.get("analysis", {}).get("budgets", "auto")
    budgets = resolve_budgets(spec, available, window)
    y = window_means(returns, budgets, window)

    if "episodes" in cells.columns:  # the study's own response at each cell's full budget
        ep = cells["episodes"].to_numpy(dtype=int)
        full = ep == available
        own = window_means(returns, [available], window)[:, 0]
        reported = cells[RESPONSE].to_numpy(dtype=float)
        bad = full & ~np.isclose(own, reported, rtol=1e-9, atol=1e-6)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"cell {keys.observations[i] or '(none)'} replicant {keys.replicant[i]}: its final average "
                f"reward {reported[i]:.6g} is not the mean of its curve's last {window} returns ({own[i]:.6g}); "
                "are the cells and curves tables from the same study, and the window the preset's?"
            )

    out = BudgetAnalysis(budgets, window, available)
    levels = keys.assign(**design_levels(keys["observations"], factors))
    alpha = float(cfg.get("analysis", {}).get("alpha", 0.05))
    resp, eff, terms, top, summ = [], [], [], [], []
    for j, e in enumerate(budgets):
        ce = cells.copy()
        ce[RESPONSE] = y[:, j]
        res = analyze(ce, cfg, design)
        out.results[e] = res
        resp.append(keys.assign(budget=e, **{RESPONSE: y[:, j]}))
        eff.append(_effects(res, e, factors))
        t = res.final.term_table()
        terms.append(t[t["term"] != CONSTANT].drop(columns="stage").assign(budget=e))
        cols = ("solution", "observations", "reward", "reward_ci_lower", "reward_ci_upper", "design_run")
        tk = res.top_k[[c for c in cols if c in res.top_k]]
        top.append(tk.assign(budget=e))
        f, doc = res.final, res.model_document()
        summ.append(
            {
                "budget": e,
                "window": window,
                "averaged": min(e, window),
                "full_window": e >= window,
                "scale": res.scale if res.scale is not None else math.nan,
                "scale_at_bound": res.scale_at_bound,
                "r2": f.r2,
                "r2_adj": f.r2_adj,
                "r2_pred": f.r2_pred,
                "S": f.s,
                "r2_all_replicants": res.fits["all_replicants"].r2,
                "n_terms": len(f.terms) - 1,
                "final_terms": " + ".join(x for x in f.terms if x != CONSTANT),
                "top": ", ".join(label(o) for o in res.top_k["observations"]),
                **_scalars(doc.get("costs", {}).get("model", {}), "cost_"),
            }
        )
    first = ["budget"]
    out.tables = {
        "responses": pd.concat(resp, ignore_index=True)[["observations", "replicant", "budget", RESPONSE]],
        "effects": pd.concat(eff, ignore_index=True),
        "terms": _front(pd.concat(terms, ignore_index=True), first),
        "top_k": _front(pd.concat(top, ignore_index=True), first),
        "summary": pd.DataFrame(summ),
        "changes": change_test(y, levels[factors].to_numpy(), factors, alpha).assign(
            budget_first=budgets[0], budget_last=budgets[-1], budgets=", ".join(map(str, budgets))
        ),
    }
    return out


def design_levels(observations, factors: list[str]) -> dict[str, np.ndarray]:
    return {f: np.array([1 if f in o else -1 for o in observations], dtype="int64") for f in factors}


def _front(df: pd.DataFrame, cols: list[str]) -> pd.DataFrame:
    return df[cols + [c for c in df.columns if c not in cols]].reset_index(drop=True)


def _effects(res: AnalysisResult, budget: int, factors: list[str]) -> pd.DataFrame:
    """Main effects on Y (all replicants, the full model's OLS) with their 1 − α t interval, and the final
    model's p and significance for the same factor."""
    fit = res.fits["all_replicants"]
    t = fit.term_table().set_index("term")
    fin = res.final.term_table().set_index("term")
    alpha = res.settings.alpha
    q = float(stats.t.ppf(1 - alpha / 2, fit.df_resid))
    rows = []
    for f in factors:
        e, se = float(t.loc[f, "effect"]), 2 * float(t.loc[f, "se_coef"])
        rows.append(
            {
                "budget": budget,
                "factor": f,
                "effect": e,
                "se": se,
                "ci_lower": e - q * se,
                "ci_upper": e + q * se,
                "p": float(t.loc[f, "p"]),
                "confidence": 1 - alpha,
                "final_p": float(fin.loc[f, "p"]),
                "final_significant": bool(fin.loc[f, "significant"]),
            }
        )
    return pd.DataFrame(rows)


def findings(summary: pd.DataFrame, terms: pd.DataFrame, top: pd.DataFrame, changes: pd.DataFrame) -> dict[str, Any]:
    """What the report and benchmarks/budget_answer.py say, from the tables alone.

    ``always``/``sometimes``: final-model terms in every / only some budgets' models (in the first
    order they appear); ``top_same``: the top sets (as a set) equal at every budget; ``top1``: the best
    set per budget; ``top_since``/``cost_since``: the first budget from which the top sets / the cost
    answer no longer change up to the last budget (the last budget when they changed there);
    ``changing``: factors whose effect changes with the budget (p_holm < α)."""
    budgets = [int(b) for b in summary["budget"]]
    per = {b: list(g["term"]) for b, g in terms.groupby("budget", sort=True)}
    seen: list[str] = []
    for b in budgets:
        seen += [t for t in per.get(b, []) if t not in seen]
    always = [t for t in seen if all(t in per.get(b, []) for b in budgets)]
    sets = {b: frozenset(g["observations"]) for b, g in top.groupby("budget", sort=True)}
    top1 = {b: str(g.sort_values("solution")["observations"].iloc[0]) for b, g in top.groupby("budget", sort=True)}

    def since(values: list) -> int:
        i = len(values) - 1
        while i > 0 and values[i - 1] == values[-1]:
            i -= 1
        return budgets[i]

    cost = list(summary["cost_cheapest_as_good"]) if "cost_cheapest_as_good" in summary else []
    return {
        "budgets": budgets,
        "always": always,
        "sometimes": [t for t in seen if t not in always],
        "top_same": len({sets[b] for b in budgets}) == 1,
        "top1": top1,
        "top1_same": len(set(top1.values())) == 1,
        "top_since": since([sets[b] for b in budgets]),
        "cost": dict(zip(budgets, cost, strict=True)) if cost else {},
        "cost_since": since(cost) if cost else None,
        "changing": changes.loc[changes["significant"], "factor"].tolist(),
        "below_window": [int(b) for b, full in zip(summary["budget"], summary["full_window"], strict=True) if not full],
    }


def write_tables(analysis: BudgetAnalysis, out: str | Path) -> list[Path]:
    """Write every table as ``OUT/<name>.parquet`` (atomically); the names are the results layout's."""
    out = Path(out)
    if set(analysis.tables) != set(L.BUDGET_TABLES):
        raise RuntimeError(f"budget tables {sorted(analysis.tables)} differ from hexpipe/results.py's BUDGET_TABLES")
    paths = []
    for name in L.BUDGET_TABLES:
        write_parquet(analysis.tables[name], out / f"{name}.parquet")
        paths.append(out / f"{name}.parquet")
    return paths


# ----------------------------------------------------------------------------------------------------
# Command line
# ----------------------------------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cells", required=True, help="cells table (Parquet), as hexpipe collect writes it")
    parser.add_argument("--curves", required=True, help="curves table (Parquet): every cell's episodes")
    parser.add_argument("--config", default=None, help="study configuration (default config/design.yaml)")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--budgets", default=None, help="override analysis.budgets: 'auto' or e.g. 20,40,60")


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    tables = {}
    for name in ("cells", "curves"):
        p = Path(getattr(args, name))
        if not p.is_file():
            raise FileNotFoundError(f"{name} table not found: {p}")
        tables[name] = pd.read_parquet(p)
    a = analyze_budgets(tables["cells"], tables["curves"], cfg, budgets=args.budgets)
    write_tables(a, args.out)
    s, ch = a.tables["summary"], a.tables["changes"]
    for row in s.itertuples():
        print(f"{row.budget:6d} episodes: final model {row.final_terms}; top {row.top}")
    flagged = ch.loc[ch["significant"], "factor"].tolist()
    print(
        f"hexpipe budgets: {len(a.budgets)} budgets {a.budgets} (window {a.window}); effects changing with the "
        f"budget (Holm, alpha {float(ch['alpha'].iloc[0]):g}): {', '.join(flagged) or 'none'} -> {args.out}"
    )
    return 0
