"""Sensor costs (issue 18): the Pareto front and the cheapest set as good as the best, from known models."""

from __future__ import annotations

import copy
import json

import numpy as np
import pandas as pd
import pytest
from scipy import stats
from synthetic import EQ26, cells_from, run_means

from hexpipe.cli import main
from hexpipe.config import load_config
from hexpipe.doe import analysis as an
from hexpipe.doe.costs import cheapest_as_good, costs_from_config, pareto_front, set_cost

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
    """Y = 5 C + 1 A + N(0, 0.5), 10 replicants, untransformed, no trimming: A and C matter, nothing else."""
    cfg = load_config()
    cfg["analysis"].update(trim_worst=0, transform="none", bootstrap_reps=200)
    cfg["costs"] = {"unit": "USD", "groups": COSTS}
    y = run_means({"1": 0.0, "C": 5.0, "A": 1.0})[:, None] + np.random.default_rng(3).normal(0, 0.5, (32, 10))
    return an.analyze(cells_from(y), cfg)


def test_the_cheapest_set_as_good_as_the_best_needs_both_true_effects(known):
    t = known.costs
    assert len(t) == 128 and t["observations"].is_unique
    best = t.loc[t["fit"].idxmax(), "observations"]
    assert {"A", "C"} <= set(best)
    # every set without A or without C is significantly below the best; every other set is judged on
    # null effects only
    lacking = ~(t["observations"].str.contains("A") & t["observations"].str.contains("C"))
    assert not t.loc[lacking, "as_good"].any()
    cheap = cheapest_as_good(t)
    assert {"A", "C"} <= set(cheap["observations"])
    assert cheap["cost"] == t.loc[t["as_good"], "cost"].min()
    # the front: by construction no set on it is beaten by one that costs no more
    front = t[t["pareto"]]
    for row in front.itertuples():
        assert not ((t["cost"] <= row.cost) & (t["fit"] > row.fit)).any()
    assert front.sort_values(["cost", "fit"])["fit"].is_monotonic_increasing  # dearer on the front = better
    assert "" in set(front["observations"])  # no other set costs nothing
    assert known.model_document()["costs"]["model"]["cheapest_as_good"] == cheap["observations"]


def test_the_test_against_the_best_matches_statsmodels(known):
    """p_vs_best is statsmodels' t test of the contrast x_best - x_set, made one-sided."""
    fit, t = known.final, known.costs
    X = an.model_matrix(t, fit.terms).to_numpy()
    b = int(t["fit"].idxmax())
    for j in (1, 5, 17, 64, 127):
        res = fit.result.t_test((X[b] - X[j])[None, :])
        tv = float(np.asarray(res.tvalue).ravel()[0])
        assert t.loc[j, "p_vs_best"] == pytest.approx(stats.t.sf(tv, fit.df_resid), rel=1e-6, abs=1e-12)
    assert t.loc[b, "p_vs_best"] == 1.0 and t.loc[b, "as_good"]


def test_the_iqm_model_gets_its_own_cost_table(known):
    iq = known.iqm_costs
    assert len(iq) == 128 and iq["as_good"].any() and {"A", "C"} <= set(cheapest_as_good(iq)["observations"])


def test_cli_predict_costs_on_eq26(tmp_path, capsys):
    """Eq. 26 with the default costs and the S (0.1321 on Y') that reproduces Table 25's interval."""
    doc = {"coefficients": EQ26, "s": 7500, "residual_std": 0.1321, "df_resid": 211, "n_obs": 224}
    path = tmp_path / "eq26.json"
    path.write_text(json.dumps(doc))
    out = tmp_path / "costs.csv"
    assert main(["predict", "--coefficients", str(path), "--costs", "config/design.yaml", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "best: ABCD (cost 975" in text and "cheapest not significantly below it" in text
    table = pd.read_csv(out, keep_default_na=False)
    cheap = cheapest_as_good(table)
    assert cheap["observations"] in text and cheap["cost"] < 975
    assert table.set_index("observations").loc["BCDE", "pareto"]
    bad = copy.deepcopy(doc)
    del bad["residual_std"]
    path.write_text(json.dumps(bad))
    assert main(["predict", "--coefficients", str(path), "--costs", "config/design.yaml"]) == 2
    assert "uncertainty" in capsys.readouterr().err
