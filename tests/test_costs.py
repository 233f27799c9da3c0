"""Sensor costs (issues 18, 26): the Pareto front, MCB and the cheapest set within the margin of the best."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import optimize, stats
from synthetic import EQ26, STUDY_TABLE, cells_from, run_means

from hexpipe.cli import main
from hexpipe.config import load_config
from hexpipe.doe import analysis as an
from hexpipe.doe import ols
from hexpipe.doe.costs import (
    DEFAULT_MARGIN,
    Rule,
    cheapest_as_good,
    cost_table,
    costs_from_config,
    mcb_bounds,
    mcb_critical_values,
    pareto_front,
    set_cost,
)
from hexpipe.doe.terms import model_matrix, term_column
from hexpipe.doe.transform import back_transform

COSTS = {"A": 900.0, "B": 40.0, "C": 25.0, "D": 10.0, "E": 15.0, "F": 12.0, "G": 900.0}


def test_pareto_front_by_hand():
    cost = np.array([0, 10, 10, 20, 30, 30])
    value = np.array([1.0, 3.0, 2.0, 3.0, 5.0, 5.0])
    # 2 is dominated by 1 (same cost, less); 3 by 1 (costs more, no better); 4 and 5 tie: neither dominates
    assert pareto_front(cost, value).tolist() == [True, True, False, False, True, True]


def test_set_cost_and_config_checks():
    assert set_cost("ACG", COSTS) == 1825.0 and set_cost("", COSTS) == 0.0
    assert costs_from_config({}, list("AB")) == ({"A": 1.0, "B": 1.0}, "groups")
    with pytest.raises(ValueError, match="missing G"):
        costs_from_config({"costs": {"groups": {k: 1 for k in "ABCDEF"}}}, list("ABCDEFG"))
    with pytest.raises(ValueError, match="unknown H"):
        costs_from_config({"costs": {"groups": {**COSTS, "H": 1}}}, list("ABCDEFG"))


@pytest.fixture(scope="module")
def known():
    """Y = 5 C + 1 A + N(0, 0.5), 10 replicants, untransformed, no trimming: A and C matter, nothing else.
    With the margin 0.5 every set lacking A (2 below) or C (10 below) is beyond it."""
    cfg = load_config()
    cfg["analysis"].update(trim_worst=0, transform="none", bootstrap_reps=200)
    cfg["costs"] = {"unit": "USD", "groups": COSTS, "margin": 0.5, "mcb_draws": 4000}
    y = run_means({"1": 0.0, "C": 5.0, "A": 1.0})[:, None] + np.random.default_rng(3).normal(0, 0.5, (32, 10))
    return an.analyze(cells_from(y), cfg)


def test_the_cheapest_set_as_good_as_the_best_needs_both_true_effects(known):
    t = known.costs
    assert len(t) == 128 and t["observations"].is_unique
    best = t.loc[t["fit"].idxmax(), "observations"]
    assert {"A", "C"} <= set(best)
    # every set without A or without C is more than the margin below the best; the others are judged on
    # null effects only
    lacking = ~(t["observations"].str.contains("A") & t["observations"].str.contains("C"))
    assert not t.loc[lacking, "as_good"].any()
    assert (t.loc[lacking, "mcb_upper"] == 0).all()  # ...and each is shown not to be the best
    cheap = cheapest_as_good(t)
    assert {"A", "C"} <= set(cheap["observations"])
    assert cheap["cost"] == t.loc[t["as_good"], "cost"].min()
    # the front: by construction no set on it is beaten by one that costs no more
    front = t[t["pareto"]]
    for row in front.itertuples():
        assert not ((t["cost"] <= row.cost) & (t["fit"] > row.fit)).any()
    assert front.sort_values(["cost", "fit"])["fit"].is_monotonic_increasing  # dearer on the front = better
    assert "" in set(front["observations"])  # no other set costs nothing
    doc = known.model_document()["costs"]["model"]
    assert doc["cheapest_as_good"] == cheap["observations"] and doc["margin"] == 0.5 and doc["method"] == "MCB"
    assert doc["n_as_good"] == int(t["as_good"].sum()) and doc["confidence"] == pytest.approx(0.95)


def test_the_comparison_with_the_best_matches_statsmodels(known):
    """Untransformed, the SE of θ̂_best − θ̂_j is statsmodels' for the contrast x_best − x_j, with Cov(b)
    counting the terms elimination kept κ times (analysis.selection: worst_case)."""
    fit, t = known.final, known.costs
    X = model_matrix(t, fit.terms).to_numpy()
    b = int(t["fit"].idxmax())
    assert fit.selected and not np.allclose(fit.selection_cov(), fit.cov)  # the case the test is about
    for j in (1, 5, 17, 64, 127):
        res = fit.result.t_test((X[b] - X[j])[None, :], cov_p=fit.selection_cov())
        assert t.loc[j, "se_diff"] == pytest.approx(float(np.asarray(res.sd).ravel()[0]), rel=1e-9)
        assert t.loc[j, "diff_vs_best"] == pytest.approx(float(np.asarray(res.effect).ravel()[0]), rel=1e-9)
    assert t.loc[b, "diff_vs_best"] == 0 and t.loc[b, "as_good"]


def test_trained_and_predicted_sets_are_labelled(known):
    t = known.costs
    design_sets = set(known.design.table()["observations"])
    assert t["trained"].sum() == 32 and set(t.loc[t["trained"], "observations"]) == design_sets
    doc = known.model_document()["costs"]["model"]
    trained = cheapest_as_good(t, trained_only=True)
    assert trained["observations"] in design_sets and doc["cheapest_trained"] == trained["observations"]
    assert doc["cheapest_is_trained"] == (doc["cheapest_as_good"] in design_sets)
    assert doc["n_as_good_trained"] == int((t["as_good"] & t["trained"]).sum())
    assert trained["cost"] >= doc["cheapest_cost"]


def test_the_iqm_model_gets_its_own_cost_table(known):
    iq = known.iqm_costs
    assert len(iq) == 128 and iq["trained"].sum() == 32
    assert np.isfinite(iq["mcb_lower"]).all() and (iq["mcb_lower"] <= 0).all() and (iq["mcb_upper"] >= 0).all()
    # a known-variance model: normal critical values, smaller than t's would be but still > 1.645
    assert (iq["mcb_crit"] > 1.645).all()
    lacking_c = ~iq["observations"].str.contains("C")
    assert not iq.loc[lacking_c, "as_good"].any()


def test_same_seed_same_table_other_seed_other_draws(known):
    cfg = load_config()
    cfg["analysis"].update(trim_worst=0, transform="none", bootstrap_reps=200)
    cfg["costs"] = {"unit": "USD", "groups": COSTS, "margin": 0.5, "mcb_draws": 4000}
    again = an.analyze(known.cells.rename(columns={"y": "final_average_reward"}), cfg)
    pd.testing.assert_frame_equal(again.costs, known.costs)
    cfg["base_seed"] = int(cfg["base_seed"]) + 1
    other = an.analyze(known.cells.rename(columns={"y": "final_average_reward"}), cfg)
    assert not np.allclose(other.costs["mcb_crit"], known.costs["mcb_crit"])
    assert np.allclose(other.costs["mcb_crit"], known.costs["mcb_crit"], atol=0.15)  # Monte-Carlo error only


def test_bad_margin_and_draws_are_refused():
    with pytest.raises(ValueError, match="costs.margin"):
        Rule.from_config({"costs": {"groups": COSTS, "margin": -1}}, 0.05, 0)
    with pytest.raises(ValueError, match="mcb_draws"):
        Rule.from_config({"costs": {"groups": COSTS, "mcb_draws": 10}}, 0.05, 0)
    assert Rule.from_config({}, 0.05, 7) == Rule(alpha=0.05, margin=DEFAULT_MARGIN, seed=7)


# ----------------------------------------------------------------------------------------------------
# MCB: the critical value, the bounds, their simultaneous level, the margin's error rates
# ----------------------------------------------------------------------------------------------------


def _dunnett_two(d: float, df: float | None) -> float:
    """P(max(Z1, Z2) − Z0 < d·√2·U) for independent N(0, 1) Z and U = √(χ²_df/df) (1 for df None), by
    integration: E[Φ(Z0 + d√2·U)²]."""
    z = np.linspace(-8, 8, 1601)
    if df is None:
        return float(np.trapezoid(stats.norm.pdf(z) * stats.norm.cdf(z + d * np.sqrt(2)) ** 2, z))
    u = np.linspace(1e-6, 5, 401)
    fu = stats.chi2.pdf(df * u**2, df) * 2 * df * u
    inner = [np.trapezoid(stats.norm.pdf(z) * stats.norm.cdf(z + d * np.sqrt(2) * v) ** 2, z) for v in u]
    return float(np.trapezoid(fu * np.array(inner), u))


def test_mcb_critical_value_is_dunnetts_for_independent_equal_means():
    """Three independent means of equal variance: d is the one-sided Dunnett value for 2 comparisons with
    correlation 1/2 (normal: 1.916, as Dunnett's tables; t(10): 2.151), here integrated exactly."""
    for df, seed in ((None, 0), (10.0, 1)):
        exact = optimize.brentq(lambda d, df=df: _dunnett_two(d, df) - 0.95, 1.0, 4.0)
        d = mcb_critical_values(np.eye(3), np.eye(3), df, 0.05, 100_000, np.random.default_rng(seed))
        assert d == pytest.approx([exact] * 3, abs=0.025), (df, exact, d)
    assert optimize.brentq(lambda d: _dunnett_two(d, None) - 0.95, 1.0, 4.0) == pytest.approx(1.916, abs=1e-3)


def test_mcb_bounds_by_hand():
    theta = np.array([10.0, 8.0, 0.0])
    sigma = np.eye(3)  # SE of every difference sqrt 2
    lo, hi = mcb_bounds(theta, sigma, np.array([2.0, 2.0, 2.0]))
    r2 = np.sqrt(2)
    assert lo == pytest.approx([min(0, 2 - 2 * r2), -2 - 2 * r2, -10 - 2 * r2])
    assert hi == pytest.approx([2 + 2 * r2, max(0, -2 + 2 * r2), 0.0])


STUDY_RUNS, KEPT = 32, 2  # the demo study: 32 runs x 3 replicants, the best 2 of 3 kept
TERMS = ["1", *"ABCDEFG", "BC"]


def _simulate(truth: dict[str, float], sigma: float, reps: int, seed: int, scale: float | None, draws: int):
    """Fit ``TERMS`` at the study's shape to responses from ``truth`` (on the model's scale: Y' when
    ``scale``) ``reps`` times; yield (true θ of all 128 sets, cost table)."""
    levels = STUDY_TABLE.loc[STUDY_TABLE.index.repeat(KEPT)].reset_index(drop=True)
    X = model_matrix(levels, TERMS).to_numpy()
    combos = ols.all_combinations(an.design_from_config(load_config()["design"]))
    X0 = model_matrix(combos, TERMS).to_numpy()
    mean = run_means(truth)
    mu0 = sum(c * term_column(combos, t) for t, c in truth.items())
    theta = mu0 if scale is None else scale * np.log(mu0)
    rng = np.random.default_rng(seed)
    xtx_inv = np.linalg.inv(X.T @ X)
    for r in range(reps):
        y = np.repeat(mean, KEPT) + rng.normal(0, sigma, len(levels))
        b = xtx_inv @ X.T @ y
        s2 = float(((y - X @ b) ** 2).sum() / (len(y) - len(TERMS)))
        pred = combos.assign(fit=X0 @ b, reward=back_transform(X0 @ b, scale))
        table = cost_table(
            pred,
            lambda lv: model_matrix(lv, TERMS).to_numpy(),
            s2 * xtx_inv,
            float(len(y) - len(TERMS)),
            {f: 1.0 for f in "ABCDEFG"},
            Rule(alpha=0.05, margin=MARGIN, draws=draws, seed=seed * 1000 + r),
            scale,
        )
        yield theta, table


MARGIN = 1000.0
# on Y' = exp(Y/7500): the best set has A, B and C on; without A it is 234 below (within the margin);
# without B exactly the margin below (the least favourable case of "beyond"), without C thousands below
_EDGE = 1.22 * (1 - np.exp(-MARGIN / 7500)) / (1 + np.exp(-MARGIN / 7500))  # B's coefficient on Y'
PLANTED = {"1": 1.0, "C": 0.2, "B": float(_EDGE), "A": 0.02}
# the Y' residual SD of a cell: 0.05 is ~290 reward units per kept replicant at the best's level
PLANTED_SIGMA = 0.05


def _covered(theta: np.ndarray, table: pd.DataFrame) -> bool:
    """Whether every set's MCB interval holds θ_i − max_{j≠i} θ_j (θ in the table's row order)."""
    top2 = np.sort(theta)[-2:]
    others_max = np.where(theta == top2[1], top2[0], top2[1])
    gap = theta - others_max
    return bool(((table["mcb_lower"] <= gap + 1e-9) & (gap <= table["mcb_upper"] + 1e-9)).all())


def test_mcb_holds_its_simultaneous_level_untransformed():
    """The linear model at the study's shape (32 runs x 2 kept, 9 terms, df 55): all 128 MCB intervals
    cover θ_i − max_{j≠i} θ_j at once in at least 95 % of 400 simulated studies (theory: ≥ 95 %).
    Untransformed the critical values do not depend on the data (the t ratios are free of S), so they
    are computed once and checked against the cost table's own."""
    truth = {"1": 0.0, "C": 300.0, "B": 100.0, "A": 20.0, "BC": -30.0}
    theta, first = next(_simulate(truth, 400.0, 1, seed=11, scale=None, draws=4000))
    X0 = model_matrix(first, TERMS).to_numpy()
    levels = STUDY_TABLE.loc[STUDY_TABLE.index.repeat(KEPT)].reset_index(drop=True)
    X = model_matrix(levels, TERMS).to_numpy()
    xtx_inv, df = np.linalg.inv(X.T @ X), len(X) - len(TERMS)
    crit = mcb_critical_values(X0, xtx_inv, df, 0.05, 4000, np.random.default_rng([11000, 26]))
    assert crit == pytest.approx(first["mcb_crit"].to_numpy(), abs=1e-4)  # the same draws, S cancels
    rng, hits = np.random.default_rng(12), []
    mean = np.repeat(run_means(truth), KEPT)
    for _ in range(400):
        y = mean + rng.normal(0, 400.0, len(mean))
        b = xtx_inv @ X.T @ y
        s2 = float(((y - X @ b) ** 2).sum() / df)
        lo, hi = mcb_bounds(X0 @ b, s2 * X0 @ xtx_inv @ X0.T, crit)
        hits.append(_covered(theta, pd.DataFrame({"mcb_lower": lo, "mcb_upper": hi})))
    cover = float(np.mean(hits))
    assert cover >= 0.95 - 2.5 * np.sqrt(0.05 * 0.95 / len(hits)), cover


def test_the_margin_on_the_transformed_model_finds_the_near_sets_and_not_the_far():
    """Y' = exp(Y/7500) at the study's shape: a set within the margin of the best (A off: 234 below) is
    found as good in most studies; the sets exactly the margin below (B off) or further are called as good
    — any of them — in at most α of the studies (familywise, at the boundary where the level is tight);
    the simultaneous coverage of the delta-method bounds holds too."""
    runs = list(_simulate(PLANTED, PLANTED_SIGMA, 60, seed=5, scale=7500.0, draws=2000))
    theta = runs[0][0]
    best = theta.max()
    not_within = theta <= best - MARGIN + 1e-6
    obs = runs[0][1]["observations"]
    near, edge = (obs == "BC").to_numpy(), (obs == "AC").to_numpy()
    assert best - theta[near][0] == pytest.approx(7500 * np.log((1.22 + _EDGE) / (1.18 + _EDGE)))
    assert best - theta[edge][0] == pytest.approx(MARGIN)
    found = np.mean([bool(t.loc[near, "as_good"].iloc[0]) for _, t in runs])
    false_claim = np.mean([bool(t.loc[not_within, "as_good"].any()) for _, t in runs])
    cover = np.mean([_covered(th, t) for th, t in runs])
    assert found >= 0.8, found
    assert false_claim <= 0.05 + 2.5 * np.sqrt(0.05 * 0.95 / len(runs)), false_claim
    assert cover >= 0.95 - 2.5 * np.sqrt(0.05 * 0.95 / len(runs)), cover


def test_cli_predict_costs_on_eq26(tmp_path, capsys):
    """Eq. 26 with the default costs and margin and the S (0.1321 on Y') that reproduces Table 25's
    interval: the file's design labels which sets the thesis trained."""
    doc = {"coefficients": EQ26, "s": 7500, "residual_std": 0.1321, "df_resid": 211, "n_obs": 224}
    path = tmp_path / "eq26.json"
    path.write_text(json.dumps(doc))
    out = tmp_path / "costs.csv"
    assert main(["predict", "--coefficients", str(path), "--costs", "config/design.yaml", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "best: ABCD (cost 975" in text and "within 1000 of the best, simultaneous 95 % MCB" in text
    table = pd.read_csv(out, keep_default_na=False)
    assert table["trained"].sum() == 32 and table.set_index("observations").loc["BCDE", "trained"]
    cheap = cheapest_as_good(table)
    assert f"the cheapest {cheap['observations']} (" in text and cheap["cost"] < 975
    trained = cheapest_as_good(table, trained_only=True)
    assert not cheap["trained"] and f"the cheapest trained one {trained['observations']} " in text
    assert table.set_index("observations").loc["BCDE", "pareto"]
    # README and docs/analysis.md state this answer: it must be the one computed
    readme = " ".join((Path(__file__).parents[1] / "README.md").read_text().split())
    n_good, lower = int(table["as_good"].sum()), f"{cheap['mcb_lower']:.0f}".replace("-", "−")
    assert (
        f"{n_good} sets as good, the cheapest {cheap['observations']} at ${cheap['cost']:g}, predicted only, "
        f"MCB lower bound {lower}; the cheapest trained one {trained['observations']}, run 31, at "
        f"${trained['cost']:g}" in readme
    )
    assert not table.set_index("observations").loc["BC", "as_good"]
    # a wider margin certifies more sets; a zero margin only those that could be the best
    assert main(["predict", "--coefficients", str(path), "--costs", "config/design.yaml", "--margin", "2000"]) == 0
    wide = int(capsys.readouterr().out.split("MCB over all 128 sets): ")[1].split(" sets")[0])
    assert wide > int(table["as_good"].sum())
    assert main(["predict", "--coefficients", str(path), "--costs", "config/design.yaml", "--margin", "-5"]) == 2
    assert "costs.margin must be a reward difference >= 0" in capsys.readouterr().err
    bad = copy.deepcopy(doc)
    del bad["residual_std"]
    path.write_text(json.dumps(bad))
    assert main(["predict", "--coefficients", str(path), "--costs", "config/design.yaml"]) == 2
    assert "uncertainty" in capsys.readouterr().err
