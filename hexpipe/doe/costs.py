"""Sensor costs: every observation set's predicted reward against what its sensors cost (issue 18).

A robot designer pays for sensors, so "the set with the highest predicted reward" is not the whole answer.
Each observation group gets a cost (``costs:`` in the config: money, mass or channel count, in the user's
``unit``); a set costs the sum of its groups' costs (additive: a sensor two groups share, such as one IMU
for C and D, is the user's to split between them). For every one of the 2^k sets this module gives

- ``cost`` and ``pareto``: the set is on the Pareto front when no other set costs no more *and* has a
  higher predicted response (ties in both count as neither dominating);
- ``diff_vs_best`` and ``p_vs_best``: the one-sided test of H0 "this set's mean response is at least the
  best set's" against "it is below": d = ŷ_best − ŷ_set on the model's scale (the transformed one when
  the response was transformed; exp(Y/s) is increasing, so the ordering and the test carry over to the
  reward), SE(d) = √((x_best − x_set)' Cov(b) (x_best − x_set)) with the model's own covariance (so
  the predictions' correlation is accounted for), p = P(T > d / SE(d)) with T ~ t(df_resid), or N(0, 1)
  for a known-variance (IQM) model;
- ``as_good``: p_vs_best ≥ alpha: the data do not show the set to be worse than the best.

:func:`cheapest_as_good` names the cheapest ``as_good`` set (ties: the higher prediction). This is a test
of difference, not of equivalence: "not significantly below" means the experiment could not tell them
apart at level alpha, which a small experiment does easily. The p-value and the predicted difference are
reported beside it so the reader can judge how close "as good" is.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np
import pandas as pd
from scipy import stats

#: when the config has no ``costs:`` block every group costs one: the cost is the number of groups
UNIT_COSTS_NAME = "groups"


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


def cost_table(
    predictions: pd.DataFrame,
    model_matrix_of,
    cov: np.ndarray,
    test_df: float | None,
    costs: Mapping[str, float],
    alpha: float,
) -> pd.DataFrame:
    """``predictions`` (ranked, with ``observations`` and ``fit``) with cost, Pareto front and the test
    against the best set. ``model_matrix_of(levels)`` gives the model's X rows for the predictions' factor
    levels; ``cov`` is Cov(b) in the same term order."""
    out = predictions.copy().reset_index(drop=True)
    out["cost"] = [set_cost(o, costs) for o in out["observations"]]
    out["pareto"] = pareto_front(out["cost"].to_numpy(), out["fit"].to_numpy())
    X = np.asarray(model_matrix_of(out), float)
    best = int(np.argmax(out["fit"].to_numpy()))
    D = X[best][None, :] - X
    diff = float(out["fit"].iloc[best]) - out["fit"].to_numpy()
    se = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", D, cov, D), 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(se > 0, diff / se, 0.0)
    dist = stats.norm if test_df is None else stats.t(test_df)
    out["diff_vs_best"] = diff
    out["se_diff"] = se
    out["p_vs_best"] = np.where(se > 0, dist.sf(t), 1.0)
    out["as_good"] = out["p_vs_best"] >= alpha
    return out


def cheapest_as_good(table: pd.DataFrame) -> pd.Series:
    """The cheapest set the test does not show below the best (ties: the higher prediction)."""
    good = table[table["as_good"]]
    return good.sort_values(["cost", "fit"], ascending=[True, False], kind="stable").iloc[0]


def summary(table: pd.DataFrame, unit: str) -> dict[str, Any]:
    """The numbers the report and model.json state: the best set, the cheapest as good, the front."""
    best = table.loc[table["fit"].idxmax()]
    cheap = cheapest_as_good(table)
    front = table[table["pareto"]].sort_values("cost")
    return {
        "unit": unit,
        "best": str(best["observations"]),
        "best_cost": float(best["cost"]),
        "best_reward": float(best["reward"]),
        "cheapest_as_good": str(cheap["observations"]),
        "cheapest_cost": float(cheap["cost"]),
        "cheapest_reward": float(cheap["reward"]),
        "cheapest_p": float(cheap["p_vs_best"]),
        "n_as_good": int(table["as_good"].sum()),
        "front": front["observations"].tolist(),
    }
