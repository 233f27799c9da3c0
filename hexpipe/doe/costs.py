"""Sensor costs: every observation set's predicted reward against what its sensors cost (issues 18, 26).

A robot designer pays for sensors, so "the set with the highest predicted reward" is not the whole answer.
Each observation group gets a cost (``costs:`` in the config: money, mass or channel count, in the user's
``unit``); a set costs the sum of its groups' costs (additive: a sensor two groups share, such as one IMU
for C and D, is the user's to split between them). For every one of the 2^k sets this module gives

- ``cost`` and ``pareto``: the set is on the Pareto front when no other set costs no more *and* has a
  higher predicted response (ties in both count as neither dominating);
- ``trained``: whether the set is a design run (its cells were trained) or only predicted by the model;
- ``mcb_lower`` and ``mcb_upper``: Hsu's simultaneous intervals for multiple comparisons with the best
  (MCB), in reward units, for θ_i − max_{j≠i} θ_j over all 2^k sets, where θ is a set's mean reward on
  the model's own back-transformed scale (θ = s·ln μ' when the model is fitted to Y' = exp(Y/s), θ = μ
  untransformed);
- ``as_good``: ``mcb_lower ≥ −margin``: with simultaneous confidence 1 − α the set's mean reward is
  within ``margin`` (``costs.margin``, reward units) of the best of all the other sets, and so of the
  best set. This is non-inferiority, not "not shown worse": a noisy experiment certifies fewer sets,
  possibly none.

The intervals (Hsu 1996, §4.1, the unbalanced form). With θ̂ the predictions, Σ their covariance and
SE_ij = √(Σ_ii + Σ_jj − 2Σ_ij), let d_j be the 1 − α quantile of max_{l≠j} (e_l − e_j)/SE_jl, e the
estimation error (multivariate t with the model's residual df, or normal for a known-variance model):
the one-sided Dunnett critical value with set j as the control. Then

    mcb_lower_i = min(0, min_{j≠i} (θ̂_i − θ̂_j − d_j·SE_ij)),  mcb_upper_i = max(0, min_{j≠i} (θ̂_i − θ̂_j + d_i·SE_ij))

hold for all i at once with probability ≥ 1 − α (they all hold whenever the true best set's Dunnett
event holds). d_j is computed by a seeded Monte Carlo of e (``draws`` draws; the seed comes from the
config's ``base_seed``). On the transformed model θ̂_i = s·ln ŷ'_i and Σ = J X Cov(b) X' J with
J = diag(s/ŷ'_i) (the delta method); a set with ŷ' ≤ 0 has no reward-scale prediction (it is far below
every other set): it is left out of the comparisons and is not ``as_good``.

:func:`cheapest_as_good` names the cheapest ``as_good`` set (ties: the higher prediction), among all sets
or among the trained ones only; :func:`summary` states both, with the overall one's label.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
import pandas as pd

#: when the config has no ``costs:`` block every group costs one: the cost is the number of groups
UNIT_COSTS_NAME = "groups"
#: the default non-inferiority margin in reward units per episode (docs/decisions.md, "Cost margin")
DEFAULT_MARGIN = 1000.0
#: Monte-Carlo draws for the MCB critical values (0.45 s for 128 sets; the 0.95 quantile to about ±0.02)
DEFAULT_DRAWS = 10000
_SEED_STREAM = 26  # the cost answer's random stream, apart from every other stream of base_seed


@dataclass(frozen=True)
class Rule:
    """How a set is judged as good as the best: level ``alpha`` (simultaneous), ``margin`` in reward
    units, ``draws`` Monte-Carlo draws for the critical values, ``seed`` for them."""

    alpha: float = 0.05
    margin: float = DEFAULT_MARGIN
    draws: int = DEFAULT_DRAWS
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0 < self.alpha < 1:
            raise ValueError(f"alpha must be in (0, 1), got {self.alpha}")
        if not (np.isfinite(self.margin) and self.margin >= 0):
            raise ValueError(f"costs.margin must be a reward difference >= 0, got {self.margin}")
        if int(self.draws) < 1000:
            raise ValueError(f"costs.mcb_draws must be at least 1000, got {self.draws}")

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], alpha: float, seed: int) -> "Rule":
        block = cfg.get("costs") or {}
        return cls(
            alpha=float(alpha),
            margin=float(block.get("margin", DEFAULT_MARGIN)),
            draws=int(block.get("mcb_draws", DEFAULT_DRAWS)),
            seed=int(seed),
        )


def costs_from_config(cfg: Mapping[str, Any], factors: list[str]) -> tuple[dict[str, float], str]:
    """(cost per factor, unit) from the config's ``costs:`` block (``unit``, ``groups``); every factor
    needs a cost; without the block each group costs 1 ("groups")."""
    block = cfg.get("costs")
    if not block:
        return {f: 1.0 for f in factors}, UNIT_COSTS_NAME
    groups = {str(k): float(v) for k, v in block["groups"].items()}
    missing = [f for f in factors if f not in groups]
    extra = [g for g in groups if g not in factors]
    if missing or extra:
        raise ValueError(
            f"costs.groups must give exactly the factors {''.join(factors)}: "
            + ", ".join(
                x
                for x in (
                    f"missing {''.join(missing)}" if missing else "",
                    f"unknown {''.join(extra)}" if extra else "",
                )
                if x
            )
        )
    return groups, str(block.get("unit", ""))


def set_cost(observations: str, costs: Mapping[str, float]) -> float:
    """The cost of an observation set: the sum of its groups' costs."""
    missing = [c for c in observations if c not in costs]
    if missing:
        raise ValueError(f"costs: no cost for observation group(s) {''.join(missing)}")
    return float(sum(costs[c] for c in observations))


def pareto_front(cost: np.ndarray, value: np.ndarray) -> np.ndarray:
    """True where no other point has cost <= and value > (or cost < and value >=)."""
    cost, value = np.asarray(cost, float), np.asarray(value, float)
    le_cost = cost[None, :] <= cost[:, None]  # [i, j]: j costs no more than i
    dominated = (le_cost & (value[None, :] > value[:, None])) | (
        (cost[None, :] < cost[:, None]) & (value[None, :] >= value[:, None])
    )
    return ~dominated.any(axis=1)


def reward_scale(fit: np.ndarray, X: np.ndarray, cov: np.ndarray, scale: float | None):
    """(θ̂, G) with θ̂ the predictions in reward units and Cov(θ̂) = G Cov(b) G': θ̂ = X b, G = X
    untransformed; θ̂ = s·ln ŷ', G = diag(s/ŷ') X (delta method) on Y' = exp(Y/s); NaN where ŷ' ≤ 0."""
    fit, X = np.asarray(fit, float), np.asarray(X, float)
    if scale is None:
        return fit.copy(), X
    pos = fit > 0
    safe = np.where(pos, fit, 1.0)
    theta = np.where(pos, scale * np.log(safe), np.nan)
    return theta, (scale / safe)[:, None] * X


def _pair_se(sigma: np.ndarray) -> np.ndarray:
    d = np.diag(sigma)
    return np.sqrt(np.maximum(d[:, None] + d[None, :] - 2 * sigma, 0.0))


def mcb_critical_values(
    G: np.ndarray, cov: np.ndarray, df: float | None, alpha: float, draws: int, rng: np.random.Generator
) -> np.ndarray:
    """d_j for every set j: the 1 − α quantile of max_{l≠j} (e_l − e_j)/SE_jl, e = G·u, u ~ N(0, Cov(b))
    divided by √(χ²_df/df) (multivariate t; ``df`` None: normal), by Monte Carlo. Pairs with SE 0 (the
    model cannot tell the two sets apart) are left out of the maximum."""
    G = np.asarray(G, float)
    vals, vecs = np.linalg.eigh((np.asarray(cov, float) + np.asarray(cov, float).T) / 2)
    root = vecs * np.sqrt(np.clip(vals, 0.0, None))  # root @ root.T = Cov(b)
    A = (G @ root).astype(np.float64)  # e = A z, z ~ N(0, I)
    se = _pair_se(A @ A.T)
    m = len(G)
    tiny = 1e-12 * max(float(se.max()), 1e-300)
    usable = se > tiny  # False on the diagonal
    inv = np.where(usable, 1.0 / np.where(usable, se, 1.0), 0.0).astype(np.float32)
    mask = np.where(usable, 0.0, -np.inf).astype(np.float32)
    z = rng.standard_normal((int(draws), A.shape[1]))
    e = z @ A.T
    if df is not None:
        e /= np.sqrt(rng.chisquare(float(df), size=int(draws)) / float(df))[:, None]
    e = e.astype(np.float32)
    out = np.empty((int(draws), m), np.float32)
    chunk = max(1, 1_000_000 // max(m * m, 1))
    t = np.empty((chunk, m, m), np.float32)
    for start in range(0, int(draws), chunk):
        ec = e[start : start + chunk]
        tc = t[: len(ec)]
        np.subtract(ec[:, None, :], ec[:, :, None], out=tc)  # [draw, j, l] = e_l − e_j
        tc *= inv
        tc += mask
        tc.max(axis=2, out=out[start : start + len(ec)])
    # a set the model cannot tell from any other has no comparison: its critical value is never used
    return np.quantile(np.where(np.isfinite(out), out, -np.inf).astype(np.float64), 1 - alpha, axis=0)


def mcb_bounds(theta: np.ndarray, sigma: np.ndarray, crit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hsu's constrained MCB bounds for θ_i − max_{j≠i} θ_j from the estimates, their covariance and the
    critical values d: lower min(0, min_j(θ̂_i − θ̂_j − d_j SE_ij)), upper max(0, min_j(θ̂_i − θ̂_j + d_i SE_ij))."""
    theta, crit = np.asarray(theta, float), np.asarray(crit, float)
    se = _pair_se(np.asarray(sigma, float))
    diff = theta[:, None] - theta[None, :]  # [i, j]
    off = ~np.eye(len(theta), dtype=bool)
    low = np.where(off, diff - crit[None, :] * se, np.inf).min(axis=1)
    high = np.where(off, diff + crit[:, None] * se, np.inf).min(axis=1)
    return np.minimum(low, 0.0), np.maximum(high, 0.0)


def cost_table(
    predictions: pd.DataFrame,
    model_matrix_of,
    cov: np.ndarray,
    test_df: float | None,
    costs: Mapping[str, float],
    rule: Rule,
    scale: float | None,
) -> pd.DataFrame:
    """``predictions`` (ranked, with ``observations``, ``fit`` on the model's scale and, where known,
    ``design_run``) with cost, Pareto front, the trained label, the MCB bounds in reward units and the
    ``as_good`` verdict. ``model_matrix_of(levels)`` gives the model's X rows for the predictions' factor
    levels; ``cov`` is Cov(b) in the same term order; ``scale`` the s of Y' = exp(Y/s) (None: Y)."""
    out = predictions.copy().reset_index(drop=True)
    out["cost"] = [set_cost(o, costs) for o in out["observations"]]
    out["pareto"] = pareto_front(out["cost"].to_numpy(), out["fit"].to_numpy())
    if "design_run" in out:
        out["trained"] = out["design_run"].notna().to_numpy(dtype=bool)
    X = np.asarray(model_matrix_of(out), float)
    theta, G = reward_scale(out["fit"].to_numpy(), X, cov, scale)
    ok = np.isfinite(theta)
    rng = np.random.default_rng([int(rule.seed), _SEED_STREAM])
    crit = mcb_critical_values(G[ok], cov, test_df, rule.alpha, rule.draws, rng)
    sigma = G[ok] @ np.asarray(cov, float) @ G[ok].T
    low, high = mcb_bounds(theta[ok], sigma, crit)
    best = int(np.nanargmax(theta))
    se_best = np.full(len(out), np.nan)
    se_best[ok] = _pair_se(sigma)[int(np.flatnonzero(ok).tolist().index(best))]
    out["theta"] = theta
    out["diff_vs_best"] = theta[best] - theta
    out["se_diff"] = se_best
    out["mcb_crit"] = np.full(len(out), np.nan)
    out.loc[ok, "mcb_crit"] = crit
    out["mcb_lower"] = np.full(len(out), np.nan)
    out.loc[ok, "mcb_lower"] = low
    out["mcb_upper"] = np.full(len(out), np.nan)
    out.loc[ok, "mcb_upper"] = high
    out["as_good"] = (out["mcb_lower"] >= -rule.margin).to_numpy(dtype=bool)
    out.attrs["cost_rule"] = {"alpha": rule.alpha, "margin": rule.margin, "draws": rule.draws, "seed": rule.seed}
    return out


def cheapest_as_good(table: pd.DataFrame, trained_only: bool = False) -> pd.Series | None:
    """The cheapest ``as_good`` set (ties: the higher prediction), among the trained sets only when
    ``trained_only``; None when there is none."""
    good = table[table["as_good"]]
    if trained_only:
        good = good[good["trained"]] if "trained" in good else good.iloc[:0]
    if good.empty:
        return None
    return good.sort_values(["cost", "fit"], ascending=[True, False], kind="stable").iloc[0]


def _describe(row: pd.Series | None, prefix: str) -> dict[str, Any]:
    if row is None:
        return {prefix: None, f"{prefix}_cost": None, f"{prefix}_reward": None, f"{prefix}_lower": None}
    return {
        prefix: str(row["observations"]),
        f"{prefix}_cost": float(row["cost"]),
        f"{prefix}_reward": float(row["reward"]),
        f"{prefix}_lower": float(row["mcb_lower"]),
    }


def summary(table: pd.DataFrame, unit: str, rule: Rule | None = None) -> dict[str, Any]:
    """The numbers the report and model.json state: the best set, the cheapest as-good set overall (with
    whether it was trained; ``cheapest_*`` keys) and among the trained sets (``cheapest_trained*``), the
    number as good and the front. ``cheapest_as_good`` is None when no set is certified as good."""
    rule = rule or Rule(**table.attrs.get("cost_rule", {}))
    best = table.loc[table["fit"].idxmax()]
    cheap = cheapest_as_good(table)
    overall = _describe(cheap, "cheapest")
    overall["cheapest_as_good"] = overall.pop("cheapest")
    has_label = "trained" in table
    front = table[table["pareto"]].sort_values("cost")
    return {
        "unit": unit,
        "method": "MCB",
        "margin": float(rule.margin),
        "confidence": 1 - float(rule.alpha),
        "best": str(best["observations"]),
        "best_cost": float(best["cost"]),
        "best_reward": float(best["reward"]),
        "best_trained": bool(best["trained"]) if has_label else None,
        **overall,
        "cheapest_is_trained": (bool(cheap["trained"]) if has_label else None) if cheap is not None else None,
        **_describe(cheapest_as_good(table, trained_only=True) if has_label else None, "cheapest_trained"),
        "n_as_good": int(table["as_good"].sum()),
        "n_as_good_trained": int((table["as_good"] & table["trained"]).sum()) if has_label else None,
        "front": front["observations"].tolist(),
    }


def sentence(summ: Mapping[str, Any], n_sets: int) -> str:
    """The cost answer of a :func:`summary` in one plain-text sentence (``hexpipe predict --costs``)."""

    def name(o: str | None) -> str:
        return "(none)" if o == "" else str(o)

    conf, margin = 100 * summ["confidence"], summ["margin"]
    head = (
        f"best: {name(summ['best'])} (cost {summ['best_cost']:g}, reward {summ['best_reward']:.0f}); "
        f"as good (within {margin:g} of the best, simultaneous {conf:.0f} % MCB over all {n_sets} sets): "
    )
    if summ["cheapest_as_good"] is None:
        return head + "none: the experiment cannot place any set within the margin of the best"
    label = {True: "trained", False: "predicted only, never trained", None: "trained or not: unknown"}
    text = (
        f"{summ['n_as_good']} sets; the cheapest {name(summ['cheapest_as_good'])} "
        f"({label[summ['cheapest_is_trained']]}; cost {summ['cheapest_cost']:g}, reward "
        f"{summ['cheapest_reward']:.0f}, MCB lower bound {summ['cheapest_lower']:.0f})"
    )
    if summ["cheapest_is_trained"] is False:
        trained = summ["cheapest_trained"]
        text += (
            f"; the cheapest trained one {name(trained)} (cost {summ['cheapest_trained_cost']:g}, reward "
            f"{summ['cheapest_trained_reward']:.0f}, MCB lower bound {summ['cheapest_trained_lower']:.0f})"
            if trained is not None
            else "; no trained set is as good"
        )
    return head + text
