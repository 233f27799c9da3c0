"""Main effects read straight from cells (per factor, the mean final reward with its group on and off; thesis
Fig. 32) and whether they change between two scenarios (one least-squares fit over both with factor ×
scenario terms, HC3, Holm): the statistics that :mod:`hexpipe.report.compare` and the report's figures show.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import statsmodels.api as sm
from statsmodels.stats.multitest import multipletests

from hexpipe.doe.analysis import RESPONSE
from hexpipe.doe.design import levels_from_observations


def main_effects_of(cells: pd.DataFrame, factors: list[str]) -> pd.DataFrame:
    """Per factor and level ("off", "on": the group's letter absent from or in ``observations``): mean
    final reward of ``cells``, SD, n and SE = SD/√n (thesis Fig. 32)."""
    rows = []
    for f in factors:
        on = cells["observations"].str.contains(f, regex=False).to_numpy()
        for sel, name in ((~on, "off"), (on, "on")):
            y = cells.loc[sel, RESPONSE].to_numpy(float)
            se = y.std(ddof=1) / math.sqrt(len(y)) if len(y) > 1 else np.nan
            rows.append({"factor": f, "level": name, "mean": y.mean(), "sd": y.std(ddof=1), "n": len(y), "se": se})
    return pd.DataFrame(rows)


def main_effects(cells: pd.DataFrame, factors: list[str]) -> pd.DataFrame:
    """Per factor: mean with the group on and off (:func:`main_effects_of`), their difference and its SE
    √(SE_on² + SE_off²)."""
    t = main_effects_of(cells, factors).pivot(index="factor", columns="level", values=["mean", "se"])
    out = pd.DataFrame({"on": t["mean"]["on"], "off": t["mean"]["off"]}).loc[factors]
    out["effect"] = out["on"] - out["off"]
    out["se"] = np.hypot(t["se"]["on"], t["se"]["off"]).loc[factors]
    return out.reset_index()


def effect_changes(base: pd.DataFrame, other: pd.DataFrame, factors: list[str], alpha: float) -> pd.DataFrame:
    """Whether each factor's main effect differs between two scenarios' cells, with a p-value.

    One least-squares fit on the cells of both: ``y = b0 + Σ b_f x_f + c z + Σ d_f x_f z`` with every
    factor coded x_f = ±1 (group off/on) and z = −1 for ``base``, +1 for ``other``. A factor's main effect
    (mean on − mean off) in a scenario is 2(b_f ± d_f), so the change is 4 d_f and its test is d_f's t
    test. The covariance is heteroscedasticity-robust (HC3), because a scenario can change the cells'
    spread as well as their mean. The k factors are k tests, so ``p_holm`` is Holm's step-down adjustment
    over them and ``significant`` is p_holm < α. Columns: factor, effect_base, effect, change, se, p,
    p_holm, significant, alpha.
    """
    both = pd.concat([base.assign(z=-1.0), other.assign(z=1.0)], ignore_index=True)
    x = levels_from_observations(both["observations"], factors).astype(float)
    cols = {"const": 1.0, **{f: x[f] for f in factors}, "z": both["z"]}
    cols.update({f"{f}:z": x[f] * both["z"] for f in factors})
    fit = sm.OLS(both[RESPONSE].to_numpy(float), pd.DataFrame(cols)).fit(cov_type="HC3", use_t=True)
    b, se, p = fit.params, fit.bse, fit.pvalues
    rows = [
        {
            "factor": f,
            "effect_base": 2 * (b[f] - b[f"{f}:z"]),
            "effect": 2 * (b[f] + b[f"{f}:z"]),
            "change": 4 * b[f"{f}:z"],
            "se": 4 * se[f"{f}:z"],
            "p": float(p[f"{f}:z"]),
        }
        for f in factors
    ]
    out = pd.DataFrame(rows)
    out["p_holm"] = multipletests(out["p"].to_numpy(), method="holm")[1]
    out["significant"] = out["p_holm"] < alpha
    out["alpha"] = alpha
    return out
